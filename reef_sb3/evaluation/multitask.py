"""Evaluate a policy on every task of a train and a test set, log it, and keep the results.

- :class:`MultiTaskEvaluator` -- works with anything that has SB3's ``predict`` (a ``DDQN``, a
  ``MixtureOfExperts``, a scripted policy): plays all tasks x episodes together in vectorised
  envs (at most ``batch_size`` episodes at once, one batched ``predict`` per step for the
  episodes still running), each episode from its own seed (:mod:`reef_sb3.evaluation.seeding`),
  so the results do not depend on the batch size; per-task means and per-split IQM, optional
  SB3 ``Logger`` output and an appended results file (:mod:`reef_sb3.evaluation.results`).
- :class:`~reef_sb3.evaluation.callback.MultiTaskEvalCallback` -- the evaluator as an SB3
  callback (like ``EvalCallback``): every ``eval_freq`` steps, and once at the start, it
  evaluates ``self.model`` and logs to the model's logger (so ``tensorboard_log=`` runs show
  the curves). Under ``reef-train`` it builds its eval envs like the run's training env
  (``MultiTaskEvalCallback.use_training_env``).

TensorBoard / logger keys, with ``<split>`` = ``train`` or ``test`` and ``<task>`` the task
name with ``/`` replaced by ``-`` and whitespace by ``_`` (``north/red`` -> ``north-red``),
so each task is one tag in the ``eval`` group rather than a nested path:

- ``eval/<split>/<task>/mean_return``, ``eval/<split>/<task>/success_rate`` (not printed to
  stdout or ``log.txt``: with 37 AUV tasks the table would be long; they go to TensorBoard,
  CSV and JSON);
- ``eval/<split>/iqm_return`` (IQM over tasks x episodes), ``eval/<split>/mean_return``,
  ``eval/<split>/success_rate`` (pooled over tasks x episodes).

The logger is dumped at step ``timesteps`` after each evaluation.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.type_aliases import PolicyPredictor
from stable_baselines3.common.vec_env import VecEnv

from reef_sb3.evaluation.episodes import SingleEpisodeVecEnv, play_episodes
from reef_sb3.evaluation.results import ResultsWriter, RunResults, iqm
from reef_sb3.evaluation.seeding import EPISODE_SEEDING, episode_seeds
from reef_sb3.tasks import Task, TaskSet, as_task_set
from reef_sb3.vec_env import batched_env
from reef_sb3.wrappers import ContextObservation

__all__ = ["MultiTaskEvaluator", "tag_name", "wrapper_of"]

TaskSetLike = TaskSet | str | os.PathLike | Sequence[Task] | Mapping[str, Sequence[float]]
"""A built-in set name (``"reef_grid/train"``), a YAML path, a :class:`TaskSet`, a list of
:class:`Task` or a ``{name: context}`` mapping."""

SPLITS: tuple[str, str] = ("train", "test")

ENV_SETTINGS: tuple[str, str, str] = ("env_kwargs", "wrapper", "wrapper_kwargs")
"""The evaluator arguments that say how its envs are built."""

BATCHED_BATCH_SIZE = 256
"""Default ``batch_size`` with a batched env. Measured with ``ReefAUV-v0``'s on the paper's
protocol (37 tasks x 25 episodes, a policy that circles until the step limit): 256 vehicles
at a time evaluate 1.3x faster than all 925 at once (frozen sub-envs still return an info each
step; with the former PyBullet engine, 111 to 370 evaluated equally fast and 925 1.7x slower).
The grids' protocol (6 tasks x 25 episodes) fits in one batch."""


def tag_name(task_name: str) -> str:
    """The logger/TensorBoard form of a task name: ``/`` -> ``-``, whitespace -> ``_``."""
    return "_".join(task_name.replace("/", "-").split())


def _same(a: Any, b: Any) -> bool:
    """``a == b`` for settings values, arrays included."""
    try:
        return bool(a == b)
    except ValueError:  # arrays: elementwise comparison
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def wrapper_of(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None,
    env_wrapper: Callable[[gym.Env], gym.Env] | None,
) -> tuple[type[gym.Wrapper] | None, dict[str, Any]]:
    """The wrapper class and its kwargs that ``env_wrapper`` applies (e.g. rl_zoo3's
    ``env_wrapper`` callable of a run, built from its YAML ``env_wrapper:`` entry).

    ``env_wrapper`` is applied to a probe ``gym.make(env_id, **env_kwargs)``, and what it added
    is read from the probe's ``spec.additional_wrappers``; SB3's ``Monitor`` layers are left out
    (the evaluator adds its own).

    :param env_id: the training env id.
    :param env_kwargs: the training env's ``gym.make`` kwargs.
    :param env_wrapper: a callable ``env -> wrapped env`` (a wrapper class, rl_zoo3's wrapper
        function), or None.
    :return: ``(None, {})`` for no wrapper, else ``(wrapper class, its constructor kwargs)``.
    :raises TypeError: a wrapper that does not record its constructor arguments
        (``gymnasium.utils.RecordConstructorArgs``), so that it cannot be rebuilt.
    :raises ValueError: more than one wrapper (the evaluator rebuilds one).
    """
    if env_wrapper is None:
        return None, {}
    probe = wrapped = gym.make(env_id, **dict(env_kwargs or {}))
    own = len(probe.spec.additional_wrappers) if probe.spec is not None else 0
    try:
        wrapped = env_wrapper(probe)
        spec = wrapped.spec
        added = [] if spec is None else list(spec.additional_wrappers[own:])
    finally:
        wrapped.close()
    layers = [w for w in added if w.entry_point != f"{Monitor.__module__}:{Monitor.__name__}"]
    for layer in layers:
        if layer.kwargs is None:
            raise TypeError(
                f"the training env wrapper {layer.name} ({layer.entry_point}) does not record its "
                "constructor arguments (gymnasium.utils.RecordConstructorArgs), so the evaluator "
                "cannot build its eval envs the same way"
            )
    if len(layers) > 1:
        raise ValueError(
            "the evaluator builds its eval envs with one wrapper, but the training env has "
            f"{len(layers)}: {[layer.name for layer in layers]}"
        )
    if not layers:
        return None, {}
    return load_env_creator(layers[0].entry_point), dict(layers[0].kwargs)


class MultiTaskEvaluator:
    """Evaluate a policy on each task of a train set and a test set.

    Each evaluation plays ``n_eval_episodes`` episodes of every task. Episode ``e`` of task
    ``t`` starts from ``reset(seed=episode_seeds[t, e])``, a seed derived from ``seed``, the
    task's name and ``e`` (:data:`~reef_sb3.evaluation.seeding.EPISODE_SEEDING`): every
    evaluation plays the same episodes, and each episode is the same whichever batch it is
    played in, so with a deterministic policy the results do not depend on ``batch_size``.

    Batches: the episodes are played ``batch_size`` at a time, one sub-env per episode in one
    vectorised env, with one ``policy.predict`` per step for all the episodes still running
    (:func:`~reef_sb3.evaluation.episodes.play_episodes`). A batch holds whole *rounds*
    (episode ``e`` of every task), ``batch_size // n_tasks`` of them; a ``batch_size`` below
    the number of tasks splits each round into slices of ``batch_size`` tasks. The vectorised
    envs are built once per distinct batch layout and kept (at most ``max(n_tasks, 2 *
    batch_size)`` sub-envs in all) until :meth:`close`.

    The eval envs: for the package's env ids with ``wrapper`` :class:`ContextObservation` (or
    None) and no ``render_mode``, :func:`reef_sb3.vec_env.make_task_vec_env`, a batch's
    episodes stepped together (``ReefAUVVecEnv``, ``ReefGridVecEnv``, ``auto_reset=False``:
    finished episodes are frozen and free); otherwise a
    :class:`~reef_sb3.evaluation.episodes.SingleEpisodeVecEnv` of :meth:`make_env`,
    ``Monitor(wrapper(gym.make(env_id, context=task.context, **env_kwargs),
    **wrapper_kwargs))``.
    Returns and lengths are ``info["episode"]`` of SB3's ``Monitor`` (or of
    :class:`~reef_sb3.vec_env.ExactVecMonitor`, the same arithmetic), success is
    ``info["is_success"]`` at each episode's end: what SB3's ``evaluate_policy`` reports.

    :param env_id: a registered env id that accepts ``context=`` (e.g. ``"ReefGrid-Fixed-v0"``).
    :param train_tasks: the training tasks (see :data:`TaskSetLike`).
    :param test_tasks: the held-out tasks, or None to evaluate the train set only.
    :param n_eval_episodes: episodes per task and evaluation (the paper: 25).
    :param env_kwargs: extra ``gym.make`` kwargs (not ``context`` nor ``tasks``).
    :param wrapper: called on each env before ``Monitor`` (default :class:`ContextObservation`,
        what cDDQN sees); None for the bare env.
    :param wrapper_kwargs: kwargs of ``wrapper``, e.g. ``{"hide_context": True}``.
    :param deterministic: greedy actions (``predict(..., deterministic=True)``).
    :param seed: seed of the evaluation episodes, >= 0.
    :param batch_size: the most episodes played at once (sub-envs of one vectorised env).
        None: :data:`BATCHED_BATCH_SIZE` for a batched env, else ``n_tasks``
        (one env per task at a time, as much memory as playing task by task).
    :param results_path: the run's ``.npz`` results file, appended after every evaluation; None
        keeps the rows in memory only (:attr:`results`).
    :param method: method name stored in the file (e.g. ``"cddqn"``, ``"moe"``).
    :param run_seed: the training run's seed, stored in the file.
    :param resume: append to an existing ``results_path`` (see :class:`ResultsWriter`).
    :param overwrite: replace an existing ``results_path``.
    :param verbose: 1 prints one summary line per evaluation.
    :raises FileExistsError: ``results_path`` exists and neither ``resume`` nor ``overwrite``.
    :raises ValueError: ``env_kwargs`` with ``context``/``tasks``, ``n_eval_episodes`` or
        ``batch_size`` < 1, a negative ``seed``, an unknown task set, train and test contexts
        of different lengths, task names that collide as logger tags.

    Attributes: ``episode_seeds`` ((n_tasks, n_eval_episodes) int64, the reset seed of each
    episode, task order as :attr:`task_names`).
    """

    def __init__(
        self,
        env_id: str,
        train_tasks: TaskSetLike,
        test_tasks: TaskSetLike | None = None,
        n_eval_episodes: int = 25,
        env_kwargs: dict[str, Any] | None = None,
        wrapper: Callable[..., gym.Env] | None = ContextObservation,
        wrapper_kwargs: dict[str, Any] | None = None,
        deterministic: bool = True,
        seed: int = 0,
        batch_size: int | None = None,
        results_path: str | os.PathLike[str] | None = None,
        method: str = "cddqn",
        run_seed: int = 0,
        resume: bool = False,
        overwrite: bool = False,
        verbose: int = 0,
    ) -> None:
        self.env_id = str(env_id)
        self.env_kwargs = dict(env_kwargs or {})
        for bad in ("context", "tasks"):
            if bad in self.env_kwargs:
                raise ValueError(
                    f"env_kwargs must not set {bad!r}: the evaluator fixes each eval env's "
                    "context to one task"
                )
        if int(n_eval_episodes) < 1:
            raise ValueError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}")
        if batch_size is not None and int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1 (or None), got {batch_size}")
        if int(seed) < 0:
            raise ValueError(f"seed must be >= 0 (it seeds numpy's SeedSequence), got {seed}")
        self.n_eval_episodes = int(n_eval_episodes)
        self.wrapper = wrapper
        self.wrapper_kwargs = dict(wrapper_kwargs or {})
        self.deterministic = bool(deterministic)
        self.seed = int(seed)
        self.batch_size = None if batch_size is None else int(batch_size)
        self.verbose = int(verbose)

        self.task_sets: dict[str, TaskSet] = {
            "train": as_task_set(train_tasks, "train", "train_tasks")
        }
        if test_tasks is not None:
            self.task_sets["test"] = as_task_set(test_tasks, "test", "test_tasks")
        # flat task list: every train task, then every test task
        self.tasks: list[tuple[str, Task]] = [
            (split, task) for split, ts in self.task_sets.items() for task in ts
        ]
        dims = {task.context_dim for _, task in self.tasks}
        if len(dims) != 1:
            raise ValueError(f"train and test tasks have different context lengths: {dims}")
        for split, ts in self.task_sets.items():
            tags = [tag_name(n) for n in ts.names]
            clashes = sorted({t for t in tags if tags.count(t) > 1})
            if clashes:
                raise ValueError(f"{split} task names collide as logger tags: {clashes}")
        self.episode_seeds = episode_seeds(self.seed, self.task_names, self.n_eval_episodes)

        self.writer = ResultsWriter(
            results_path,
            task_names=self.task_names,
            task_sets=self.task_splits,
            contexts=self.contexts,
            n_episodes=self.n_eval_episodes,
            seed=run_seed,
            method=method,
            env_id=self.env_id,
            eval_seed=self.seed,
            resume=resume,
            overwrite=overwrite,
            episode_seeding=EPISODE_SEEDING,
        )
        self._envs: dict[tuple[int, ...], VecEnv] = {}
        self._warned_no_success = False

    def attach_results_file(
        self,
        path: str | os.PathLike[str],
        *,
        resume: bool = False,
        run_seed: int | None = None,
        method: str | None = None,
    ) -> None:
        """Write results to ``path`` from now on, for evaluators made before their run folder
        existed (``reef-train`` gives each rl_zoo3 run its ``results.npz``). Keeps the seed and
        method unless given; refuses once rows exist in memory.

        :raises RuntimeError: the evaluator already holds evaluations.
        :raises FileExistsError: ``path`` exists and ``resume`` is False.
        """
        old = self.writer
        if old.last_timestep is not None:
            raise RuntimeError("attach_results_file() must come before the first evaluation")
        self.writer = ResultsWriter(
            path,
            task_names=old.task_names,
            task_sets=old.task_sets,
            contexts=old.contexts,
            n_episodes=old.n_episodes,
            seed=old.seed if run_seed is None else run_seed,
            method=old.method if method is None else method,
            env_id=old.env_id,
            eval_seed=old.eval_seed,
            resume=resume,
            episode_seeding=old.episode_seeding,
        )

    # -- task metadata --------------------------------------------------------------------
    @property
    def task_names(self) -> list[str]:
        """(N,) task names, train tasks first (the order of every per-task array)."""
        return [task.name for _, task in self.tasks]

    @property
    def task_splits(self) -> list[str]:
        """(N,) split (``"train"``/``"test"``) of each task."""
        return [split for split, _ in self.tasks]

    @property
    def contexts(self) -> np.ndarray:
        """(N, d) float32 contexts of the tasks."""
        return np.stack([task.context for _, task in self.tasks]).astype(np.float32)

    @property
    def results(self) -> RunResults:
        """Every evaluation so far (including rows of a resumed file)."""
        return self.writer.results

    @property
    def last_timestep(self) -> int | None:
        """``timesteps`` of the last evaluation, or None."""
        return self.writer.last_timestep

    # -- envs -----------------------------------------------------------------------------
    def use_training_env(
        self,
        env_kwargs: Mapping[str, Any] | None,
        wrapper: Callable[..., gym.Env] | None,
        wrapper_kwargs: Mapping[str, Any] | None = None,
        *,
        given: Collection[str] = ENV_SETTINGS,
    ) -> None:
        """Build the eval envs like the training env: its ``env_kwargs`` (less ``tasks`` and
        ``context``), its wrapper and the wrapper's kwargs.

        The evaluator's own settings named in ``given`` (of :data:`ENV_SETTINGS`) were chosen
        by the user and are kept where they agree with the training env: the same wrapper,
        and no key of ``env_kwargs`` or ``wrapper_kwargs`` with a different value (keys the
        training env does not set stay, e.g. ``render_mode``). Settings not in ``given`` are
        the training env's. Envs already built are closed.

        :param env_kwargs: the training env's ``gym.make`` kwargs.
        :param wrapper: the training env's wrapper class (see :func:`wrapper_of`), or None.
        :param wrapper_kwargs: its constructor kwargs.
        :param given: which of the evaluator's settings the user gave.
        :raises ValueError: a given setting disagrees with the training env (named, with both
            values).
        """
        unknown = sorted(set(given) - set(ENV_SETTINGS))
        if unknown:
            raise ValueError(f"given names unknown settings {unknown}; valid: {ENV_SETTINGS}")
        train_env = {
            k: v for k, v in dict(env_kwargs or {}).items() if k not in ("tasks", "context")
        }
        train_wrapper = dict(wrapper_kwargs or {})
        own_env = self.env_kwargs if "env_kwargs" in given else {}
        own_wrapper = self.wrapper_kwargs if "wrapper_kwargs" in given else {}
        problems = [
            f"env_kwargs[{k!r}] = {own_env[k]!r} but the training env has {train_env[k]!r}"
            for k in sorted(set(own_env) & set(train_env))
            if not _same(own_env[k], train_env[k])
        ]
        if "wrapper" in given and self.wrapper is not wrapper:
            problems.append(f"wrapper {self.wrapper!r} but the training env has {wrapper!r}")
        problems += [
            f"wrapper_kwargs[{k!r}] = {own_wrapper[k]!r} but the training env has "
            f"{train_wrapper[k]!r}"
            for k in sorted(set(own_wrapper) & set(train_wrapper))
            if not _same(own_wrapper[k], train_wrapper[k])
        ]
        merged_wrapper = {**train_wrapper, **own_wrapper}
        if wrapper is None and merged_wrapper:
            problems.append(f"wrapper_kwargs {merged_wrapper} but the training env has no wrapper")
        if problems:
            raise ValueError(
                f"the evaluator of {self.env_id} would build its envs unlike the training env: "
                + "; ".join(problems)
                + ". Leave these settings out to evaluate on the training env's, or make them "
                "agree"
            )
        self.close()
        self.env_kwargs = {**train_env, **own_env}
        self.wrapper = wrapper
        self.wrapper_kwargs = merged_wrapper

    @property
    def batched(self) -> bool:
        """Whether the eval envs are a batched env (``ReefAUVVecEnv``, ``ReefGridVecEnv``; see
        the class docstring)."""
        return batched_env(self.env_id, self.wrapper, self.env_kwargs) is not None

    @property
    def effective_batch_size(self) -> int:
        """``batch_size``, or its default (see the class docstring)."""
        if self.batch_size is not None:
            return self.batch_size
        return BATCHED_BATCH_SIZE if self.batched else len(self.tasks)

    def batches(self) -> list[np.ndarray]:
        """The evaluation's batches, in playing order: each a (B, 2) int array of
        ``(task index, episode index)`` rows, one per sub-env (see the class docstring)."""
        n_tasks, n_episodes = len(self.tasks), self.n_eval_episodes
        size = self.effective_batch_size
        tasks = np.arange(n_tasks)
        out = []
        if size >= n_tasks:
            rounds = min(size // n_tasks, n_episodes)
            for first in range(0, n_episodes, rounds):
                episodes = np.arange(first, min(first + rounds, n_episodes))
                out.append(np.stack(np.meshgrid(tasks, episodes), axis=-1).reshape(-1, 2))
        else:
            for episode in range(n_episodes):
                for first in range(0, n_tasks, size):
                    part = tasks[first : first + size]
                    out.append(np.stack([part, np.full(part.size, episode)], axis=1))
        return out

    def make_env(self, task: Task) -> gym.Env:
        """The eval env of one task: ``Monitor(wrapper(gym.make(env_id, tasks=task)))`` (the
        task's context and its env options, e.g. a time-varying current)."""
        env = gym.make(self.env_id, context=task.context, tasks=task, **self.env_kwargs)
        if self.wrapper is not None:
            env = self.wrapper(env, **self.wrapper_kwargs)
        return Monitor(env)

    def make_vec_env(self, tasks: Sequence[Task]) -> VecEnv:
        """A vectorised env with one sub-env per entry of ``tasks`` that plays one episode per
        ``reset()`` (see the class docstring)."""
        if self.batched:
            from reef_sb3.vec_env import make_task_vec_env

            return make_task_vec_env(
                self.env_id,
                list(tasks),
                env_kwargs=self.env_kwargs,
                wrapper=self.wrapper,
                wrapper_kwargs=self.wrapper_kwargs,
                auto_reset=False,
            )
        return SingleEpisodeVecEnv([functools.partial(self.make_env, task) for task in tasks])

    def _vec_env(self, task_indices: np.ndarray) -> VecEnv:
        key = tuple(int(i) for i in task_indices)
        if key not in self._envs:
            self._envs[key] = self.make_vec_env([self.tasks[i][1] for i in key])
        return self._envs[key]

    def close(self) -> None:
        """Close the cached eval envs (they are rebuilt if :meth:`evaluate` is called again)."""
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    # -- evaluation -----------------------------------------------------------------------
    def play(self, policy: PolicyPredictor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Play every task's ``n_eval_episodes`` seeded episodes (no results row, no logging).

        :return: ``(returns (N, E) float64, successes (N, E) bool, lengths (N, E) int64)``.
        """
        shape = (len(self.tasks), self.n_eval_episodes)
        returns = np.zeros(shape, dtype=np.float64)
        successes = np.zeros(shape, dtype=bool)
        lengths = np.zeros(shape, dtype=np.int64)
        for batch in self.batches():
            t, e = batch[:, 0], batch[:, 1]
            seeds = [int(s) for s in self.episode_seeds[t, e]]
            played = play_episodes(policy, self._vec_env(t), seeds, self.deterministic)
            returns[t, e], successes[t, e], lengths[t, e] = played[:3]
            if not played.success_reported.all() and not self._warned_no_success:
                warnings.warn(
                    f"{self.env_id} sets no info['is_success']; success rates read 0",
                    stacklevel=2,
                )
                self._warned_no_success = True
        return returns, successes, lengths

    def evaluate(
        self, policy: PolicyPredictor, timesteps: int, logger: Logger | None = None
    ) -> dict[str, Any]:
        """Evaluate ``policy`` on every task, append a results row, log and dump.

        :param policy: anything with SB3's ``predict(obs, state, episode_start, deterministic)``
            that takes a batch of observations and keeps no recurrent state.
        :param timesteps: training steps so far (the x axis; must increase between calls when
            a results file is kept).
        :param logger: an SB3 ``Logger`` to record the keys of the module docstring into; it
            is dumped at step ``timesteps``.
        :return: ``{"timesteps": int, "task_names": [N], "task_sets": [N], "returns": (N, E),
            "successes": (N, E), "lengths": (N, E), "train": summary, "test": summary}`` where
            a summary is ``{"iqm_return", "mean_return", "success_rate": float, "tasks":
            {task_name: {"mean_return", "std_return", "success_rate", "mean_length"}}}``
            (``"test"`` only with a test set).
        """
        returns, successes, lengths = self.play(policy)
        self.writer.append(timesteps, returns, successes, lengths)

        out: dict[str, Any] = {
            "timesteps": int(timesteps),
            "task_names": self.task_names,
            "task_sets": self.task_splits,
            "returns": returns,
            "successes": successes,
            "lengths": lengths,
        }
        splits = np.asarray(self.task_splits)
        for split in self.task_sets:
            idx = np.flatnonzero(splits == split)
            out[split] = {
                "iqm_return": iqm(returns[idx]),
                "mean_return": float(returns[idx].mean()),
                "success_rate": float(successes[idx].mean()),
                "tasks": {
                    self.tasks[i][1].name: {
                        "mean_return": float(returns[i].mean()),
                        "std_return": float(returns[i].std()),
                        "success_rate": float(successes[i].mean()),
                        "mean_length": float(lengths[i].mean()),
                    }
                    for i in idx
                },
            }
        if self.verbose >= 1:
            parts = [
                f"{s} IQM {out[s]['iqm_return']:.2f}, success {100 * out[s]['success_rate']:.0f}%"
                for s in self.task_sets
            ]
            print(f"Eval num_timesteps={int(timesteps)}: " + "; ".join(parts))
        if logger is not None:
            self.record(out, logger)
            logger.dump(step=int(timesteps))
        return out

    def record(self, result: Mapping[str, Any], logger: Logger) -> None:
        """Record an :meth:`evaluate` result into ``logger`` (keys in the module docstring)."""
        for split in self.task_sets:
            summary = result[split]
            for name, stats in summary["tasks"].items():
                prefix = f"eval/{split}/{tag_name(name)}"
                for key in ("mean_return", "success_rate"):
                    logger.record(f"{prefix}/{key}", stats[key], exclude=("stdout", "log"))
            for key in ("iqm_return", "mean_return", "success_rate"):
                logger.record(f"eval/{split}/{key}", summary[key])

    def on_chunk_hook(self, logger: Logger | None = None) -> Callable[[Any, int], None]:
        """A ``MixtureOfExperts`` trainer hook ``on_chunk(moe, steps_per_policy)`` that
        evaluates the MoE with ``timesteps=steps_per_policy``."""

        def on_chunk(moe: Any, steps_per_policy: int) -> None:
            self.evaluate(moe, int(steps_per_policy), logger=logger)

        return on_chunk
