"""Multi-task evaluation: per-task returns and success, per-split IQM, results files.

See :mod:`reef_sb3.evaluation.multitask` (evaluator, callback, logger keys) and
:mod:`reef_sb3.evaluation.results` (the ``.npz`` results format).
"""

from reef_sb3.evaluation.multitask import MultiTaskEvalCallback, MultiTaskEvaluator, tag_name
from reef_sb3.evaluation.results import (
    FORMAT_VERSION,
    ResultsWriter,
    RunResults,
    iqm,
    load_results,
    save_results,
)

__all__ = [
    "FORMAT_VERSION",
    "MultiTaskEvalCallback",
    "MultiTaskEvaluator",
    "ResultsWriter",
    "RunResults",
    "iqm",
    "load_results",
    "save_results",
    "tag_name",
]
