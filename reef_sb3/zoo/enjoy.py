"""``reef-enjoy``: roll out a trained run on every task of a task set; per-task table, videos.

``reef-enjoy`` takes every flag of rl_zoo3's ``enjoy`` (its own parser, taken from
:func:`rl_zoo3.enjoy.enjoy`) with rl_zoo3's meaning, and reads the same run folders
(``logs/<algo>/<env>_<n>/``, see :mod:`reef_sb3.zoo.enjoy_run`). A run here is a contextual
multi-task agent, so instead of one env it plays seeded episodes of *each task*, in *rounds*
(one episode of every task), in the eval envs and with the episode seeds of the training
evaluation (:class:`~reef_sb3.evaluation.MultiTaskEvaluator`), and prints one row per task
plus per-split means::

    reef-enjoy --algo ddqn --env ReefGrid-Fixed-v0 -f logs --episodes-per-task 10
    reef-enjoy --algo ddqn --env ReefGrid-Fixed-v0 -n 5000 --stochastic --progress
    reef-enjoy --algo moe --env ReefGrid-Fixed-v0 --load-best --task red --record
    reef-enjoy --run-dir logs/ddqn/ReefGrid-Fixed-v0_3 --tasks reef_grid/test

rl_zoo3's flags, as they apply here:

- ``--algo``, ``--env``, ``-f/--folder``, ``--exp-id``, ``--load-best``,
  ``--load-checkpoint N``, ``--load-last-checkpoint``: rl_zoo3's run and model lookup
  (``get_model_path``: ``--load-best`` wins over ``--load-checkpoint``, which wins over
  ``--load-last-checkpoint``). Defaults that differ: ``-f logs``, and no default ``--algo``
  or ``--env`` (``--run-dir`` can give both).
- ``-n/--n-timesteps N``: a step budget. Rounds are played until the rounds played have spent
  ``N`` env steps in all, over all tasks; the round that reaches ``N`` is played whole, so
  every task has the same number of whole episodes. Without ``-n`` (the default),
  ``--episodes-per-task`` rounds (default 10); with both, whichever ends first.
- ``--deterministic`` / ``--stochastic``: rl_zoo3's rule, deterministic (greedy) actions
  unless ``--stochastic`` (which wins if both are given) samples them; DQN-family models
  (``ddqn``, ``dqn``, ``qrdqn``, a ``moe`` of them) then act epsilon-greedily with their
  ``exploration_rate``. rl_zoo3's exception, stochastic by default on Atari and MiniGrid
  envs, never applies: those take no task context.
- ``--seed``: the episode seeds and the draws of ``--stochastic`` (default 0).
- ``--n-envs K``: ``K`` sub-envs per task, ``K`` rounds played at once (default 1); with
  deterministic actions the results do not depend on it.
- ``--no-render``: accepted; reef-enjoy never opens a window (rl_zoo3 renders by default). It
  renders off-screen frames only for ``--record``, and still does with ``--no-render`` (as
  rl_zoo3's ``record_video``).
- ``--env-kwargs k:v``: env kwargs over the run's (``config.yml``, then ``args.yml``, then
  these: rl_zoo3's precedence); ``tasks`` and ``context`` are set per task.
- ``--norm-reward``: with a VecNormalize run, rewards are normalised with the run's frozen
  statistics too, and the returns are sums of normalised rewards (rl_zoo3's help; rl_zoo3
  2.9's ``create_test_env`` resets ``norm_reward`` after loading the statistics). A
  VecNormalize run's observations are always normalised, with a checkpoint's own statistics
  (``rl_model_vecnormalize_<N>_steps.pkl``) where it has them, else ``<env>/vecnormalize.pkl``.
  Without VecNormalize, ``--norm-reward`` changes nothing (as in rl_zoo3).
- ``--custom-objects``: accepted; rl_zoo3's custom objects (the schedules as constants) are
  passed to ``load`` always, as rl_zoo3 does on Python >= 3.8.
- ``-P/--progress``: a tqdm bar over the episodes (over the steps with ``-n``).
- ``--reward-log DIR``: one SB3 ``Monitor`` file per task, ``DIR/<task>-<model>.monitor.csv``.
- ``--verbose 0``: only the table; 1 (default) also says what is loaded, played and written.
- ``--gym-packages``, ``--device``: rl_zoo3's; ``--num-threads`` defaults to 1 (small
  networks on a few cores are faster with one torch thread; -1 keeps torch's).

reef-enjoy's own flags: ``--run-dir`` (a run folder, instead of ``-f``/``--exp-id``),
``--tasks SET_OR_YAML...`` and ``--task NAME`` (see :mod:`reef_sb3.zoo.enjoy_tasks`),
``--episodes-per-task E``, and the videos: ``--record`` writes one video per task of the
episodes played (at most ``--video-length`` frames, default 1000) to
``<run>/videos/<task>-<model>.mp4`` (or ``-o DIR``; ``--video-format gif`` for an animated
GIF), where ``<model>`` is ``final``, ``best`` or ``checkpoint-<steps>``, so that the videos
of one run's models never overwrite each other; ``/`` in task names becomes ``-``. Videos are
written with imageio (MP4: H.264 through ``imageio-ffmpeg``; GIF: Pillow).

Output (stdout)::

    task    split  mean_return  +/-      std  success  episodes
    red     train        12.50  +/-     1.20    50.0%        10
    ...
    split  tasks  mean_return  iqm_return  success
    train      4        11.20       11.00    45.0%

Errors (no run, unknown task or set, an observation size that does not match the env, a bad
flag, ...) are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import gymnasium as gym
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv

from reef_sb3.evaluation import MultiTaskEvaluator, tag_name
from reef_sb3.moe import MixtureOfExperts
from reef_sb3.tasks import Task
from reef_sb3.zoo.enjoy_play import (
    format_table,
    normalized,
    play_rounds,
    summarize,
    write_reward_log,
)
from reef_sb3.zoo.enjoy_run import EnjoyError, RunEnv, find_run, load_model, model_tag, run_env
from reef_sb3.zoo.enjoy_run import _infer_env_name as _infer_env_name  # deploy/run.py
from reef_sb3.zoo.enjoy_run import _saved_hyperparams as _saved_hyperparams  # deploy, tests
from reef_sb3.zoo.enjoy_tasks import select_tasks
from reef_sb3.zoo.parsers import parser_of
from reef_sb3.zoo.video import VIDEO_FORMATS, VecFrameRecorder, write_video

__all__ = ["EnjoyError", "build_parser", "enjoy", "find_run", "load_model", "main"]

PROG = "reef-enjoy"

DEFAULT_EPISODES = 10
"""Episodes per task without ``-n`` or ``--episodes-per-task``."""

# rl_zoo3 flags whose help says how they apply to per-task rollouts (see the module docstring)
_HELP = {
    "--env": "env id (default: the single <env>/args.yml of --run-dir)",
    "--folder": "log folder (default: logs)",
    "--algo": "algorithm of the run (default: the args.yml of --run-dir)",
    "--n-timesteps": "step budget N: play rounds (one episode of each task) until the rounds "
    "played have spent N env steps over all tasks (default: no budget)",
    "--num-threads": "torch threads (default 1: faster for these small nets; -1 keeps torch's)",
    "--n-envs": "sub-envs per task: rounds played at once (default: 1)",
    "--verbose": "0: the table only; 1: also what is loaded, played and written (default: 1)",
    "--no-render": "accepted: reef-enjoy never opens a window (it renders for --record only)",
    "--deterministic": "greedy actions (the default)",
    "--stochastic": "sample actions (epsilon-greedy for DQN-family models); wins over "
    "--deterministic",
    "--norm-reward": "a VecNormalize run's returns as sums of normalised rewards",
    "--seed": "seed of the episodes and of stochastic actions (default: 0)",
    "--reward-log": "folder for one SB3 Monitor file per task (<task>-<model>.monitor.csv)",
    "--custom-objects": "accepted: rl_zoo3's custom objects are always passed to load (as "
    "rl_zoo3 does on Python >= 3.8)",
    "--progress": "a tqdm progress bar over the episodes (over the steps with -n)",
}


def zoo_enjoy_parser() -> argparse.ArgumentParser:
    """rl_zoo3's own ``enjoy`` parser (:func:`reef_sb3.zoo.parsers.parser_of`): every flag,
    with its defaults and actions. ``--algo``'s choices are rl_zoo3's ``ALGOS``, ``ddqn`` and
    ``moe`` included (:mod:`reef_sb3.zoo.algos`)."""
    import rl_zoo3.enjoy

    return parser_of(rl_zoo3.enjoy.enjoy)


def build_parser() -> argparse.ArgumentParser:
    """The ``reef-enjoy`` parser: :func:`zoo_enjoy_parser` with reef-enjoy's defaults and help
    (see :data:`_HELP`), one-line errors, and reef-enjoy's own flags."""
    parser = zoo_enjoy_parser()
    parser.prog = PROG
    parser.description = (
        "Roll out a trained reef-sb3 / rl_zoo3 run on each task of a task set: per-task "
        "returns, videos. rl_zoo3 enjoy's flags keep their meaning (python -m pydoc "
        "reef_sb3.zoo.enjoy says how they apply to per-task rollouts)."
    )

    def error(message: str) -> NoReturn:
        parser.exit(2, f"{PROG}: error: {message} (see {PROG} --help)\n")

    parser.error = error  # type: ignore[method-assign]
    parser.set_defaults(env=None, folder="logs", algo=None, n_timesteps=None, num_threads=1)
    flags = parser._option_string_actions
    for flag, text in _HELP.items():
        flags[flag].help = text

    own = parser.add_argument_group("reef-enjoy's own flags: the run, tasks, episodes, videos")
    own.add_argument(
        "--run-dir", default=None, help="a run folder; overrides the --folder/--exp-id lookup"
    )
    own.add_argument(
        "--tasks",
        nargs="+",
        metavar="SET_OR_YAML",
        default=None,
        help="task sets to play (built-in names or YAML paths); default: the run's training "
        "set plus the matching test set",
    )
    own.add_argument(
        "--task", action="append", metavar="NAME", default=None, help="play only this task "
        "(repeatable)"
    )  # fmt: skip
    own.add_argument(
        "--episodes-per-task",
        type=int,
        default=None,
        metavar="E",
        help=f"at most E episodes per task (default: {DEFAULT_EPISODES} without -n, no limit "
        "with -n)",
    )
    own.add_argument(
        "--record",
        action="store_true",
        help="write one video per task: <run>/videos/<task>-<model>.<format>, <model> final, "
        "best or checkpoint-<steps>",
    )
    own.add_argument(
        "--video-format",
        choices=VIDEO_FORMATS,
        default=VIDEO_FORMATS[0],
        help=f"video file format (default: {VIDEO_FORMATS[0]})",
    )
    own.add_argument(
        "--video-length",
        type=int,
        default=1000,
        metavar="FRAMES",
        help="at most this many frames per task's video (default: 1000)",
    )
    own.add_argument(
        "-o", "--output-folder", default=None, help="video folder (default: <run>/videos)"
    )
    return parser


# --------------------------------------------------------------------------------------------
def _check_numbers(args: argparse.Namespace) -> None:
    """:raises EnjoyError: a count below 1 or a negative seed."""
    for flag, value in (
        ("-n/--n-timesteps", args.n_timesteps),
        ("--episodes-per-task", args.episodes_per_task),
        ("--n-envs", args.n_envs),
        ("--video-length", args.video_length),
    ):
        if value is not None and value < 1:
            raise EnjoyError(f"{flag} must be >= 1, got {value}")
    if args.seed < 0:
        raise EnjoyError(f"--seed must be >= 0, got {args.seed}")


def _shape(space: Any) -> Any:
    """A space's shape (for a ``Dict`` space, ``{key: shape}``)."""
    if isinstance(space, gym.spaces.Dict):
        return {k: _shape(v) for k, v in space.spaces.items()}
    return getattr(space, "shape", None)


def _eval_envs(
    env_id: str,
    by_split: dict[str, list[Task]],
    env_kwargs: dict[str, Any],
    run: RunEnv,
    model: Any,
    model_path: str,
) -> tuple[MultiTaskEvaluator, float]:
    """The evaluator whose eval envs are played, checked against the model, and the env's
    ``render_fps``.

    :raises EnjoyError: the env cannot be built, or its spaces are not the model's.
    """
    splits = [s for s in ("train", "test") if by_split[s]]
    second = by_split[splits[1]] if len(splits) > 1 else None
    try:
        # only its eval envs are used (play_rounds draws the episodes): one episode is enough
        evaluator = MultiTaskEvaluator(
            env_id, by_split[splits[0]], second, n_eval_episodes=1, env_kwargs=env_kwargs,
            wrapper=run.wrapper,
        )  # fmt: skip
        probe = evaluator.make_env(evaluator.tasks[0][1])
        env_space, env_actions = probe.observation_space, probe.action_space
        render_fps = float(probe.metadata.get("render_fps") or 30)
        probe.close()
    except (ValueError, TypeError) as exc:
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot build the eval env {env_id}: {message}") from None
    model_space = getattr(model, "observation_space", None)
    if model_space is not None and _shape(model_space) != _shape(env_space):
        how = (
            f"wrapped by {run.wrapper_name!r} from {run.config_path}"
            if run.wrapper_name
            else "unwrapped"
        )
        raise EnjoyError(
            f"the model's observation shape {_shape(model_space)} does not match the env's "
            f"{_shape(env_space)} ({env_id}, {how}): was {model_path} trained on a differently "
            "wrapped env?"
        )
    model_actions = getattr(model, "action_space", None)
    if model_actions is not None and model_actions != env_actions:
        raise EnjoyError(
            f"the model's action space {model_actions} does not match the env's "
            f"{env_actions} ({env_id})"
        )
    return evaluator, render_fps


def _stems(names: Sequence[str], splits: Sequence[str], tag: str) -> list[str]:
    """File stems ``<task>-<model>`` (``<task>-<split>-<model>`` for a name in both splits)."""
    stems = [tag_name(n) for n in names]
    return [
        f"{s}-{tag}" if stems.count(s) == 1 else f"{s}-{split}-{tag}"
        for s, split in zip(stems, splits, strict=True)
    ]


def enjoy(args: argparse.Namespace) -> dict[str, Any]:
    """Run ``reef-enjoy`` on parsed arguments (see :func:`main`).

    :raises EnjoyError: any user-facing error.
    """
    import importlib

    import torch

    _check_numbers(args)
    say: Callable[..., None] = print if args.verbose >= 1 else (lambda *_: None)
    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    for module in args.gym_packages:
        importlib.import_module(module)

    algo, model_path, log_path, env_name = find_run(args)
    env_id = env_name.gym_id
    if env_id not in gym.registry:
        raise EnjoyError(f"env {env_id!r} is not registered (add --gym-packages?)")
    run = run_env(algo, model_path, log_path, env_name, args.env_kwargs)
    say(f"Loading {model_path}")
    model = load_model(algo, model_path, device=args.device)
    by_split = select_tasks(args, run.tasks, model, run.config_path)
    tasks = [(split, task) for split in ("train", "test") for task in by_split[split]]
    names, splits = [t.name for _, t in tasks], [s for s, _ in tasks]

    env_kwargs = dict(run.env_kwargs, render_mode="rgb_array") if args.record else run.env_kwargs
    evaluator, render_fps = _eval_envs(env_id, by_split, env_kwargs, run, model, model_path)
    venv: VecEnv = evaluator.make_vec_env([t for _ in range(args.n_envs) for _, t in tasks])
    recorder = None
    if args.record:
        venv = recorder = VecFrameRecorder(venv)
    if run.vecnormalize is not None:
        say(f"Normalising with {run.vecnormalize}")
        try:
            venv = normalized(venv, run.vecnormalize, args.norm_reward)
        except EnjoyError:
            venv.close()
            raise

    max_rounds = args.episodes_per_task
    if max_rounds is None and args.n_timesteps is None:
        max_rounds = DEFAULT_EPISODES
    deterministic = not args.stochastic
    limits = [f"{max_rounds} episodes per task"] if max_rounds is not None else []
    limits += [f"{args.n_timesteps} steps"] if args.n_timesteps is not None else []
    say(
        f"Playing {algo} on {env_id}: {len(tasks)} tasks, at most {' or '.join(limits)}, "
        f"{'deterministic' if deterministic else 'stochastic'}, seed {args.seed}"
    )
    # stochastic actions: numpy/torch draws, and each model's action space (epsilon-greedy)
    set_random_seed(args.seed)
    for member in model.experts if isinstance(model, MixtureOfExperts) else (model,):
        if callable(getattr(member, "set_random_seed", None)):
            member.set_random_seed(args.seed)
    try:
        rollouts = play_rounds(
            model, venv, names, seed=args.seed, deterministic=deterministic,
            max_rounds=max_rounds, budget=args.n_timesteps, n_envs=args.n_envs,
            recorder=recorder, max_frames=args.video_length, progress=args.progress,
        )  # fmt: skip
    finally:
        venv.close()
    timesteps = int(
        model.steps_per_policy
        if isinstance(model, MixtureOfExperts)
        else getattr(model, "num_timesteps", 0)
    )
    result = summarize(names, splits, rollouts, timesteps)
    print(format_table(result))
    env_steps = int(rollouts.lengths.sum())
    say(f"Played {rollouts.returns.shape[1]} episodes per task, {env_steps} env steps")

    tag = model_tag(model_path)
    stems = _stems(names, splits, tag)
    videos: dict[str, str] = {}
    if args.record:
        video_dir = Path(args.output_folder or Path(log_path) / "videos")
        for name, stem, frames in zip(names, stems, rollouts.frames, strict=True):
            if not frames:
                raise EnjoyError(f"{env_id} returned no rgb_array frames for task {name!r}")
            path = write_video(
                frames, video_dir / f"{stem}.{args.video_format}", render_fps, args.video_format
            )
            videos[name] = str(path)
            say(f"Saved video of {name} ({len(frames)} frames): {path}")
    reward_logs: dict[str, str] = {}
    if args.reward_log:
        reward_logs = write_reward_log(args.reward_log, stems, result, rollouts, env_id)
        say(f"Saved the episodes' rewards to {args.reward_log}")

    result.update(
        algo=algo,
        env_id=env_id,
        model_path=model_path,
        model=tag,
        run_dir=log_path,
        n_episodes=int(rollouts.returns.shape[1]),
        n_timesteps=args.n_timesteps,
        env_steps=env_steps,
        deterministic=deterministic,
        seed=args.seed,
        videos=videos,
        reward_logs=reward_logs,
    )
    return result


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse ``argv`` (default ``sys.argv[1:]``), roll out, print the table; return the results.

    The result is :func:`~reef_sb3.zoo.enjoy_play.summarize`'s dict, the layout of
    :meth:`MultiTaskEvaluator.evaluate` (``timesteps``: the model's training steps;
    ``task_names``, ``task_sets``; ``returns`` / ``successes`` / ``lengths`` of shape
    (n_tasks, n_episodes); per split ``iqm_return``, ``mean_return``, ``success_rate`` and
    ``tasks``), plus ``algo``, ``env_id``, ``model_path``, ``model`` (``final``, ``best`` or
    ``checkpoint-<steps>``), ``run_dir``, ``n_episodes`` (played per task), ``n_timesteps``
    (the ``-n`` budget or None), ``env_steps`` (played in all), ``deterministic``, ``seed``,
    ``videos`` (``{task name: video path}``) and ``reward_logs`` (``{task name: Monitor
    file}``).

    Errors exit with code 2 and a one-line message on stderr. Use
    :func:`reef_sb3.enjoy.main` as a console script: it returns None, whereas a returned dict
    would become ``sys.exit``'s message.
    """
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    try:
        return enjoy(args)
    except EnjoyError as exc:
        parser.exit(2, f"{PROG}: error: {' '.join(str(exc).split())}\n")
