"""Multi-task evaluation: per-task returns and success, per-split IQM, results files.

See :mod:`reef_sb3.evaluation.multitask` (evaluator, logger keys),
:mod:`reef_sb3.evaluation.callback` (the evaluator as an SB3 callback),
:mod:`reef_sb3.evaluation.episodes` (batched episodes), :mod:`reef_sb3.evaluation.seeding`
(the seed of each episode) and :mod:`reef_sb3.evaluation.results` (the ``.npz`` results
format).
"""

from reef_sb3.evaluation.callback import MultiTaskEvalCallback
from reef_sb3.evaluation.episodes import Episodes, SingleEpisodeVecEnv, play_episodes
from reef_sb3.evaluation.multitask import MultiTaskEvaluator, tag_name, wrapper_of
from reef_sb3.evaluation.results import (
    FORMAT_VERSION,
    LEGACY_EPISODE_SEEDING,
    ResultsWriter,
    RunResults,
    iqm,
    load_results,
    save_results,
)
from reef_sb3.evaluation.seeding import EPISODE_SEEDING, episode_seed, episode_seeds

__all__ = [
    "EPISODE_SEEDING",
    "FORMAT_VERSION",
    "LEGACY_EPISODE_SEEDING",
    "Episodes",
    "MultiTaskEvalCallback",
    "MultiTaskEvaluator",
    "ResultsWriter",
    "RunResults",
    "SingleEpisodeVecEnv",
    "episode_seed",
    "episode_seeds",
    "iqm",
    "load_results",
    "play_episodes",
    "save_results",
    "tag_name",
    "wrapper_of",
]
