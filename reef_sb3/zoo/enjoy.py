"""``reef-enjoy``: roll out a trained run on every task of a task set, per-task table and GIFs.

rl_zoo3's ``enjoy`` plays one env for ``-n`` *steps* and prints one pooled return; here a run
is a contextual multi-task agent, so ``reef-enjoy`` plays ``-n`` seeded *episodes on each task*
(with :class:`~reef_sb3.evaluation.MultiTaskEvaluator`, the evaluator used during training)
and prints one row per task plus per-split means. It reads the same run folders as rl_zoo3
(``logs/<algo>/<env>_<n>/``) with rl_zoo3's own helpers (``get_latest_run_id``,
``get_model_path``, ``get_wrapper_class``); its ``args.yml`` and ``config.yml`` are read with
:func:`reef_sb3.safe_yaml.load_run_yaml` (rl_zoo3's reader builds any tagged Python object)::

    python -m reef_sb3.enjoy --algo ddqn --env ReefGrid-Fixed-v0 -f logs -n 10
    python -m reef_sb3.enjoy --algo moe --env ReefGrid-Fixed-v0 --task red --record
    python -m reef_sb3.enjoy --run-dir logs/ddqn/ReefGrid-Fixed-v0_3 --tasks reef_grid/test

What is played:

- the model: ``<run>/<env>.zip`` (``--load-best``: ``best_model.zip``, ``--load-checkpoint N``:
  ``rl_model_N_steps.zip``, ``--load-last-checkpoint``), loaded with ``ALGOS[algo].load``
  (``moe``: :meth:`MixtureOfExperts.load`), with a 1-transition replay buffer;
- the env: ``gym.make(env, context=task.context, **env_kwargs)`` wrapped by the run's
  ``env_wrapper`` (``<run>/<env>/config.yml``), ``env_kwargs`` from ``config.yml``, then
  ``args.yml``, then ``--env-kwargs`` (rl_zoo3's precedence), less ``tasks``/``context``;
- the tasks: ``--tasks`` (set names or YAML paths), or by default the run's training set
  (``env_kwargs["tasks"]`` of the config; for ``moe`` the experts' tasks) plus the matching
  test set (``reef_grid/train`` -> ``reef_grid/test``) when there is one; ``--task NAME``
  keeps only the named tasks.

A task's *split* is ``train`` if its context is one the run trained on (the config's task
set, or the MoE's experts) and ``test`` otherwise.

Output (stdout)::

    task    split  mean_return  +/-     std  success  episodes
    red     train        12.50  +/-    1.20    50.0%        10
    ...
    split   tasks  mean_return  iqm_return  success
    train       4        11.20       11.00    45.0%

``--record`` writes one animated GIF per task (``rgb_array`` frames of the episodes played,
at most ``--video-length`` frames) to ``<run>/videos/<task>.gif`` (or ``-o DIR``), ``/`` in
task names replaced by ``-``. GIF via Pillow: SB3's ``VecVideoRecorder`` and Gymnasium's
``RecordVideo`` both need moviepy, which is not a dependency.

Errors (no run, unknown task or set, an observation size that does not match the env, ...)
are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from huggingface_sb3 import EnvironmentName
from rl_zoo3.utils import (
    StoreDict,
    get_latest_run_id,
    get_model_path,
    get_wrapper_class,
)
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed

from reef_sb3.evaluation import MultiTaskEvaluator, tag_name
from reef_sb3.moe import MixtureOfExperts
from reef_sb3.safe_yaml import load_run_yaml
from reef_sb3.tasks import Task, TaskSet, available_task_sets, task_set
from reef_sb3.zoo.algos import ALGOS

__all__ = ["EnjoyError", "FrameRecorder", "build_parser", "main", "write_gif"]

PROG = "reef-enjoy"

CONTEXT_ATOL = 1e-6
"""Per-entry tolerance for a task's context to count as a training context."""

# what rl_zoo3's enjoy passes as custom_objects (schedules are not needed to act), plus a
# 1-transition replay buffer: rl_zoo3 passes ``buffer_size=1`` to ``load`` for the same reason;
# as a custom object it also reaches the experts of a mixture
_CUSTOM_OBJECTS: dict[str, Any] = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
}


class EnjoyError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``reef-enjoy`` argument parser (flags follow rl_zoo3's ``enjoy`` where they exist)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Roll out a trained reef-sb3 / rl_zoo3 run on each task of a task set.",
    )
    parser.add_argument(
        "--algo",
        choices=sorted(ALGOS),
        default=None,
        help="algorithm of the run (required unless --run-dir, whose args.yml gives it)",
    )
    parser.add_argument(
        "--env",
        type=EnvironmentName,
        default=None,
        help="env id (required unless --run-dir holds a single <env>/args.yml)",
    )
    parser.add_argument("-f", "--folder", default="logs", help="log folder (default: logs)")
    parser.add_argument(
        "--exp-id",
        type=int,
        default=0,
        help="run id N of <folder>/<algo>/<env>_N (0: latest; -1: <folder>/<algo> itself)",
    )
    parser.add_argument(
        "--run-dir", default=None, help="a run folder; overrides the --folder/--exp-id lookup"
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--load-best", action="store_true", help="load best_model.zip")
    which.add_argument(
        "--load-checkpoint",
        type=int,
        metavar="STEPS",
        help="load rl_model_<STEPS>_steps.zip",
    )
    which.add_argument(
        "--load-last-checkpoint", action="store_true", help="load the latest checkpoint"
    )
    parser.add_argument(
        "--tasks",
        nargs="+",
        metavar="SET_OR_YAML",
        default=None,
        help="task sets to play (built-in names or YAML paths); default: the run's training "
        "set plus the matching test set",
    )
    parser.add_argument(
        "--task",
        action="append",
        metavar="NAME",
        default=None,
        help="play only this task (repeatable)",
    )
    parser.add_argument(
        "-n", "--n-episodes", type=int, default=10, help="episodes per task (default: 10)"
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--deterministic",
        dest="deterministic",
        action="store_true",
        default=True,
        help="greedy actions (default)",
    )
    mode.add_argument(
        "--stochastic", dest="deterministic", action="store_false", help="sampled actions"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes (default: 0)")
    parser.add_argument("--record", action="store_true", help="write one GIF per task")
    parser.add_argument(
        "--video-length",
        type=int,
        default=1000,
        metavar="STEPS",
        help="at most this many frames per task's GIF (default: 1000)",
    )
    parser.add_argument(
        "-o", "--output-folder", default=None, help="video folder (default: <run>/videos)"
    )
    parser.add_argument(
        "--env-kwargs",
        type=str,
        nargs="+",
        action=StoreDict,
        default=None,
        help="extra env kwargs, rl_zoo3 style (key:value, value eval'ed)",
    )
    parser.add_argument(
        "--gym-packages", nargs="+", default=[], help="modules to import to register envs"
    )
    parser.add_argument("--device", default="auto", help="torch device (default: auto)")
    parser.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch threads (default 1: faster for these small nets; -1 keeps torch's)",
    )
    return parser


# --------------------------------------------------------------------------------------------
# Run lookup and loading
# --------------------------------------------------------------------------------------------


def _read_run_yaml(path: str) -> dict[str, Any]:
    """A run's ``args.yml`` or ``config.yml``, read safely (:func:`load_run_yaml`).

    :raises EnjoyError: a refused tag, malformed YAML or an unreadable file.
    """
    try:
        return load_run_yaml(path)
    except (ValueError, OSError) as exc:
        raise EnjoyError(str(exc)) from None


def _saved_hyperparams(stats_path: str) -> dict[str, Any]:
    """The run's ``<stats_path>/config.yml`` as rl_zoo3's ``get_saved_hyperparams`` gives it
    (``normalize`` False unless set; without a ``config.yml``, whether ``obs_rms.pkl`` exists),
    but read safely and with no ``normalize`` string evaluated.

    :raises EnjoyError: see :func:`_read_run_yaml`.
    """
    config_path = os.path.join(stats_path, "config.yml")
    if not os.path.isfile(config_path):
        return {"normalize": os.path.isfile(os.path.join(stats_path, "obs_rms.pkl"))}
    hyperparams = _read_run_yaml(config_path)
    hyperparams.setdefault("normalize", False)
    return hyperparams


def _infer_env_name(run_dir: str) -> EnvironmentName:
    """The env of a run folder: its single ``<env>/args.yml``."""
    found = sorted(glob.glob(os.path.join(glob.escape(run_dir), "*", "args.yml")))
    if len(found) != 1:
        where = os.path.join(run_dir, "*", "args.yml")
        raise EnjoyError(
            f"cannot tell the env of {run_dir}: found {len(found)} files {where}; pass --env"
        )
    env = _read_run_yaml(found[0]).get("env") or Path(found[0]).parent.name
    return EnvironmentName(str(env))


def find_run(args: argparse.Namespace) -> tuple[str, str, str, EnvironmentName]:
    """Resolve ``(algo, model_path, log_path, env_name)`` from the parsed arguments.

    :raises EnjoyError: no such run folder or model file (the message says where it looked),
        or ``--algo`` disagrees with the run's ``args.yml``.
    """
    if args.run_dir is not None:
        run_dir = os.path.normpath(args.run_dir)
        if not os.path.isdir(run_dir):
            raise EnjoyError(f"no run found: {run_dir} is not a folder")
        env_name = args.env if args.env is not None else _infer_env_name(run_dir)
        args_path = os.path.join(run_dir, env_name, "args.yml")
        run_algo = _read_run_yaml(args_path).get("algo") if os.path.isfile(args_path) else None
        if args.algo is not None and run_algo is not None and args.algo != run_algo:
            raise EnjoyError(f"--algo {args.algo} but {args_path} says algo {run_algo}")
        algo = args.algo or run_algo
        if algo is None:
            raise EnjoyError(f"no {args_path} to read the algorithm from; pass --algo")
        if algo not in ALGOS:
            raise EnjoyError(f"unknown algo {algo!r} in {args_path}; known: {sorted(ALGOS)}")
        # rl_zoo3's exp_id < 0 form reads <folder>/<algo> as the run folder itself
        folder, name = os.path.split(run_dir)
        lookup = (-1, folder, name)
    else:
        if args.algo is None or args.env is None:
            raise EnjoyError("pass --algo and --env (or --run-dir)")
        algo, env_name = args.algo, args.env
        exp_id = args.exp_id
        if exp_id == 0:
            exp_id = get_latest_run_id(os.path.join(args.folder, algo), env_name)
            if exp_id == 0:
                pattern = os.path.join(args.folder, algo, f"{env_name}_<N>")
                raise EnjoyError(f"no run found: no folder {pattern}")
        lookup = (exp_id, args.folder, algo)
    try:
        _, model_path, log_path = get_model_path(
            *lookup,
            env_name,
            load_best=args.load_best,
            load_checkpoint=args.load_checkpoint,
            load_last_checkpoint=args.load_last_checkpoint,
        )
    except (AssertionError, ValueError) as exc:
        raise EnjoyError(f"no run found: {exc}") from None
    return algo, model_path, log_path, env_name


def load_model(algo: str, model_path: str, device: str = "auto") -> Any:
    """``ALGOS[algo].load(model_path)`` (``moe``: :meth:`MixtureOfExperts.load`), with a
    1-transition replay buffer for off-policy models.

    :raises EnjoyError: the file cannot be loaded by that class.
    """
    cls = ALGOS[algo]
    custom = dict(_CUSTOM_OBJECTS)
    try:
        if algo == "moe":  # the trainer's model file is the mixture artefact
            return MixtureOfExperts.load(
                model_path, device=device, custom_objects={**custom, "buffer_size": 1}
            )
        kwargs: dict[str, Any] = {}
        if isinstance(cls, type) and issubclass(cls, OffPolicyAlgorithm):
            kwargs["buffer_size"] = 1
        return cls.load(model_path, device=device, custom_objects=custom, **kwargs)
    except Exception as exc:  # SB3 and the MoE loader raise many kinds on a wrong file
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot load {model_path} as {algo}: {message}") from None


# --------------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------------
def _as_finite_set(tasks: Any, where: str) -> TaskSet | None:
    """A TaskSet from a config's ``tasks`` value, or None when it is not a finite set."""
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, Task):
        return TaskSet(tasks.name, [tasks])
    try:
        if isinstance(tasks, str | os.PathLike):
            return _named_set(os.fspath(tasks))
        if isinstance(tasks, dict):
            return TaskSet.from_dict(tasks, default_name="train")
        if isinstance(tasks, list | tuple) and all(isinstance(t, Task) for t in tasks):
            return TaskSet("train", list(tasks))
    except (ValueError, OSError, EnjoyError) as exc:
        raise EnjoyError(f"cannot read the task set {tasks!r} of {where}: {exc}") from None
    return None  # a sampler (e.g. CurrentSampler): no finite set to play


def _named_set(name: str) -> TaskSet:
    """A built-in set by name, or a YAML task-set file."""
    if name in available_task_sets():
        return task_set(name)
    if os.path.isfile(name):
        try:
            return TaskSet.from_yaml(name)
        except (ValueError, TypeError, yaml.YAMLError) as exc:
            message = " ".join(str(exc).split())
            raise EnjoyError(f"cannot read task set {name}: {message}") from None
    raise EnjoyError(
        f"unknown task set {name!r}; valid names: {available_task_sets()} (or a YAML path)"
    )


def matching_test_set(train: TaskSet, source: Any = None) -> TaskSet | None:
    """The held-out set that goes with a training set, or None.

    ``<group>/train`` -> ``<group>/test`` among the built-in sets (also when ``train`` has the
    contexts of a built-in ``*/train`` set); for a YAML file ``.../train.yaml`` or
    ``..._train.yaml``, the sibling file with ``train`` replaced by ``test``.
    """
    builtins = available_task_sets()
    names = [train.name]
    names += [
        n
        for n in builtins
        if n.endswith("/train")
        and len(task_set(n)) == len(train)
        and np.allclose(task_set(n).contexts, train.contexts, atol=CONTEXT_ATOL)
    ]
    for name in names:
        if name.endswith("/train") and f"{name[: -len('train')]}test" in builtins:
            return task_set(f"{name[: -len('train')]}test")
    if isinstance(source, str | os.PathLike) and os.path.isfile(source):
        path = Path(source)
        if "train" in path.stem:
            sibling = path.with_name(path.stem.replace("train", "test") + path.suffix)
            if sibling.is_file():
                return _named_set(str(sibling))
    return None


def _is_trained(task: Task, contexts: np.ndarray | None) -> bool:
    if contexts is None or contexts.shape[-1] != task.context_dim:
        return False
    return bool(np.any(np.all(np.abs(contexts - task.context) <= CONTEXT_ATOL, axis=1)))


def select_tasks(
    args: argparse.Namespace,
    config_tasks: Any,
    model: Any,
    where: str,
) -> tuple[dict[str, list[Task]], np.ndarray | None]:
    """The tasks to play, by split, and the run's training contexts (None if unknown).

    :param config_tasks: ``env_kwargs["tasks"]`` of the run's config (None if absent).
    :param model: the loaded model (a mixture's experts are its training tasks).
    :param where: the config file, for messages.
    :raises EnjoyError: no tasks to default to, an unknown set, an unknown ``--task``.
    """
    train_set = _as_finite_set(config_tasks, where) if config_tasks is not None else None
    if isinstance(model, MixtureOfExperts):
        experts = TaskSet(
            train_set.name if train_set is not None else "moe",
            [Task(n, c) for n, c in zip(model.names, model.contexts, strict=True)],
        )
        train_contexts: np.ndarray | None = experts.contexts
        if train_set is None:
            train_set = experts
    else:
        train_contexts = train_set.contexts if train_set is not None else None

    if args.tasks is not None:
        sets = [_named_set(name) for name in args.tasks]
    elif train_set is not None:
        sets = [train_set]
        test_set = matching_test_set(train_set, config_tasks)
        if test_set is not None:
            sets.append(test_set)
    else:
        raise EnjoyError(
            f"{where} names no finite task set (env_kwargs['tasks'] is {config_tasks!r}); "
            f"pass --tasks (e.g. one of {available_task_sets()}) or --task"
        )

    chosen: list[Task] = []
    for ts in sets:
        chosen += [t for t in ts if t not in chosen]
    if args.task is not None:
        valid = [t.name for t in chosen]
        unknown = [n for n in args.task if n not in valid]
        if unknown:
            set_names = [ts.name for ts in sets]
            raise EnjoyError(f"unknown task {unknown[0]!r} in {set_names}; valid tasks: {valid}")
        chosen = [t for t in chosen if t.name in args.task]

    by_split: dict[str, list[Task]] = {"train": [], "test": []}
    for t in chosen:
        by_split["train" if _is_trained(t, train_contexts) else "test"].append(t)
    return by_split, train_contexts


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------
class FrameRecorder(gym.Wrapper):
    """Keep the ``rgb_array`` frame after each reset and step, up to ``max_frames`` frames.

    Frames are kept per episode; :meth:`frames` leaves out an episode that never stepped (the
    reset a ``DummyVecEnv`` makes after the last episode).

    :param env: an env made with ``render_mode="rgb_array"``.
    :param max_frames: the most frames kept.
    """

    def __init__(self, env: gym.Env, max_frames: int) -> None:
        super().__init__(env)
        self.max_frames = int(max_frames)
        self._episodes: list[tuple[list[np.ndarray], list[int]]] = []
        self._n_frames = 0

    def _capture(self) -> None:
        if self._episodes and self._n_frames < self.max_frames:
            frame = self.env.render()
            if frame is not None:
                self._episodes[-1][0].append(np.asarray(frame, dtype=np.uint8))
                self._n_frames += 1

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the env and keep its first frame."""
        out = self.env.reset(**kwargs)
        self._episodes.append(([], [0]))
        self._capture()
        return out

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env and keep the frame."""
        out = self.env.step(action)
        if self._episodes:
            self._episodes[-1][1][0] += 1
        self._capture()
        return out

    def frames(self) -> list[np.ndarray]:
        """The kept frames of every episode that took at least one step, in order."""
        return [f for frames, steps in self._episodes if steps[0] > 0 for f in frames]


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float) -> Path:
    """Write ``frames`` ((H, W, 3) uint8) as a looping animated GIF with Pillow.

    :raises ValueError: no frames.
    """
    from PIL import Image

    if not frames:
        raise ValueError(f"no frames to write to {path}")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    duration = max(int(round(1000.0 / max(float(fps), 1e-3))), 10)
    images[0].save(target, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return target


class _RecordingEvaluator(MultiTaskEvaluator):
    """A :class:`MultiTaskEvaluator` whose eval envs keep their frames."""

    def __init__(self, *args: Any, max_frames: int, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.max_frames = int(max_frames)
        self.recorders: dict[int, FrameRecorder] = {}

    def make_env(self, task: Task) -> gym.Env:
        recorder = FrameRecorder(super().make_env(task), self.max_frames)
        self.recorders[id(task)] = recorder
        return recorder


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------
def format_table(result: dict[str, Any]) -> str:
    """The per-task table and the per-split means of a :func:`main` result."""
    names = result["task_names"]
    width = max([4, *(len(n) for n in names)])
    lines = [
        f"{'task':<{width}}  split  mean_return  +/-      std  success  episodes",
    ]
    for i, (name, split) in enumerate(zip(names, result["task_sets"], strict=True)):
        returns = result["returns"][i]
        success = 100.0 * float(result["successes"][i].mean())
        lines.append(
            f"{name:<{width}}  {split:<5}  {returns.mean():11.2f}  +/- {returns.std():8.2f}"
            f"  {success:6.1f}%  {returns.size:8d}"
        )
    lines.append("")
    lines.append("split  tasks  mean_return  iqm_return  success")
    for split in ("train", "test"):
        if split in result:
            s = result[split]
            lines.append(
                f"{split:<5}  {len(s['tasks']):5d}  {s['mean_return']:11.2f}  "
                f"{s['iqm_return']:10.2f}  {100.0 * s['success_rate']:6.1f}%"
            )
    return "\n".join(lines)


def _shape(space: Any) -> Any:
    if isinstance(space, gym.spaces.Dict):
        return {k: _shape(v) for k, v in space.spaces.items()}
    return getattr(space, "shape", None)


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------
def enjoy(args: argparse.Namespace) -> dict[str, Any]:
    """Run ``reef-enjoy`` on parsed arguments (see :func:`main`).

    :raises EnjoyError: any user-facing error.
    """
    import importlib

    import torch

    if args.n_episodes < 1:
        raise EnjoyError(f"-n must be >= 1, got {args.n_episodes}")
    if args.video_length < 1:
        raise EnjoyError(f"--video-length must be >= 1, got {args.video_length}")
    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    for module in args.gym_packages:
        importlib.import_module(module)

    algo, model_path, log_path, env_name = find_run(args)
    env_id = env_name.gym_id
    if env_id not in gym.registry:
        raise EnjoyError(f"env {env_id!r} is not registered (add --gym-packages?)")

    stats_path = os.path.join(log_path, env_name)
    config_path = os.path.join(stats_path, "config.yml")
    hyperparams = _saved_hyperparams(stats_path)
    if hyperparams.get("normalize"):
        raise EnjoyError(f"{config_path}: VecNormalize runs are not supported by reef-enjoy")
    for key in ("frame_stack", "vec_env_wrapper"):
        if hyperparams.get(key):
            raise EnjoyError(f"{config_path}: {key} is not supported by reef-enjoy")
    # rl_zoo3's precedence: config.yml, then args.yml (if set), then the command line
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    args_path = os.path.join(stats_path, "args.yml")
    if os.path.isfile(args_path):
        saved_args = _read_run_yaml(args_path)
        if saved_args.get("env_kwargs") is not None:
            env_kwargs = dict(saved_args["env_kwargs"])
    env_kwargs.update(args.env_kwargs or {})
    config_tasks = env_kwargs.pop("tasks", None)
    env_kwargs.pop("context", None)
    if algo == "moe":  # train_experts always wraps each expert's env in ContextObservation
        hyperparams.setdefault("env_wrapper", "reef_sb3.wrappers.ContextObservation")
    try:
        wrapper = get_wrapper_class(hyperparams)
    except (ImportError, AttributeError, ValueError) as exc:
        raise EnjoyError(f"{config_path}: bad env_wrapper: {exc}") from None
    wrapper_name = hyperparams.get("env_wrapper")

    print(f"Loading {model_path}")
    model = load_model(algo, model_path, device=args.device)
    by_split, _ = select_tasks(args, config_tasks, model, config_path)

    splits = [s for s in ("train", "test") if by_split[s]]
    if args.record:
        env_kwargs["render_mode"] = "rgb_array"
    eval_kwargs: dict[str, Any] = dict(
        n_eval_episodes=args.n_episodes,
        env_kwargs=env_kwargs,
        wrapper=wrapper,
        deterministic=args.deterministic,
        seed=args.seed,
        method=algo,
    )
    second = by_split[splits[1]] if len(splits) > 1 else None
    try:
        if args.record:
            evaluator: MultiTaskEvaluator = _RecordingEvaluator(
                env_id, by_split[splits[0]], second, max_frames=args.video_length, **eval_kwargs
            )
        else:
            evaluator = MultiTaskEvaluator(env_id, by_split[splits[0]], second, **eval_kwargs)
        # the env the model will see, checked against the model before any episode
        probe = evaluator.make_env(evaluator.tasks[0][1])
        env_space, env_action_space = probe.observation_space, probe.action_space
        render_fps = float(probe.metadata.get("render_fps") or 30)
        probe.close()
    except (ValueError, TypeError) as exc:
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot build the eval env {env_id}: {message}") from None
    if isinstance(evaluator, _RecordingEvaluator):
        evaluator.recorders.clear()

    model_space = getattr(model, "observation_space", None)
    if model_space is not None and _shape(model_space) != _shape(env_space):
        how = f"wrapped by {wrapper_name!r} from {config_path}" if wrapper_name else "unwrapped"
        raise EnjoyError(
            f"the model's observation shape {_shape(model_space)} does not match the env's "
            f"{_shape(env_space)} ({env_id}, {how}): was {model_path} trained on a differently "
            "wrapped env?"
        )
    model_actions = getattr(model, "action_space", None)
    if model_actions is not None and model_actions != env_action_space:
        raise EnjoyError(
            f"the model's action space {model_actions} does not match the env's "
            f"{env_action_space} ({env_id})"
        )

    timesteps = int(
        model.steps_per_policy
        if isinstance(model, MixtureOfExperts)
        else getattr(model, "num_timesteps", 0)
    )
    print(
        f"Playing {algo} on {env_id}: {len(evaluator.tasks)} tasks x {args.n_episodes} "
        f"episodes, {'deterministic' if args.deterministic else 'stochastic'}, seed {args.seed}"
    )
    # stochastic actions: numpy/torch draws, and each model's action space (epsilon-greedy)
    set_random_seed(args.seed)
    for member in model.experts if isinstance(model, MixtureOfExperts) else (model,):
        if callable(getattr(member, "set_random_seed", None)):
            member.set_random_seed(args.seed)
    try:
        result = evaluator.evaluate(model, timesteps)
    finally:
        frames_by_task: list[list[np.ndarray]] = []
        if isinstance(evaluator, _RecordingEvaluator):
            frames_by_task = [
                evaluator.recorders[id(task)].frames()
                for _, task in evaluator.tasks
                if id(task) in evaluator.recorders
            ]
        evaluator.close()
    if splits == ["test"]:  # the evaluator's first set is always called "train"
        result["test"] = result.pop("train")
        result["task_sets"] = ["test"] * len(result["task_names"])

    print(format_table(result))

    videos: dict[str, str] = {}
    if args.record:
        video_dir = Path(args.output_folder or os.path.join(log_path, "videos"))
        names, task_splits = result["task_names"], result["task_sets"]
        stems = [tag_name(n) for n in names]
        for i, (name, split) in enumerate(zip(names, task_splits, strict=True)):
            stem = stems[i] if stems.count(stems[i]) == 1 else f"{stems[i]}-{split}"
            frames = frames_by_task[i]
            if not frames:
                raise EnjoyError(f"{env_id} returned no rgb_array frames for task {name!r}")
            path = write_gif(frames, video_dir / f"{stem}.gif", render_fps)
            videos[name] = str(path)
            print(f"Saved video of {name} ({len(frames)} frames): {path}")

    result.update(
        algo=algo,
        env_id=env_id,
        model_path=model_path,
        run_dir=log_path,
        n_episodes=args.n_episodes,
        deterministic=args.deterministic,
        seed=args.seed,
        videos=videos,
    )
    return result


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse ``argv`` (default ``sys.argv[1:]``), roll out, print the table; return the results.

    The result is :meth:`MultiTaskEvaluator.evaluate`'s dict (``task_names``, ``task_sets``,
    ``returns`` / ``successes`` / ``lengths`` of shape (n_tasks, n_episodes), and per split
    ``iqm_return``, ``mean_return``, ``success_rate`` and ``tasks``), plus ``algo``,
    ``env_id``, ``model_path``, ``run_dir``, ``n_episodes``, ``deterministic``, ``seed`` and
    ``videos`` (``{task name: GIF path}``).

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
