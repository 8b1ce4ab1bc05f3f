"""Evaluate a policy on every task of a train and a test set, log it, and keep the results.

- :class:`MultiTaskEvaluator` -- works with anything that has SB3's ``predict`` (a ``DDQN``, a
  ``MixtureOfExperts``, a scripted policy): one cached, seeded eval env per task, SB3's
  ``evaluate_policy`` on each, per-task means and per-split IQM, optional SB3 ``Logger``
  output and an appended results file (:mod:`reef_sb3.evaluation.results`).
- :class:`MultiTaskEvalCallback` -- the evaluator as an SB3 callback (like ``EvalCallback``):
  every ``eval_freq`` calls, and once at the start, it evaluates ``self.model`` and logs to
  the model's logger (so ``tensorboard_log=`` runs show the curves).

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

import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EventCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.type_aliases import PolicyPredictor
from stable_baselines3.common.vec_env import DummyVecEnv

from reef_sb3.evaluation.results import ResultsWriter, RunResults, iqm
from reef_sb3.tasks import Task, TaskSet, available_task_sets, task_set
from reef_sb3.wrappers import ContextObservation

__all__ = ["MultiTaskEvalCallback", "MultiTaskEvaluator", "tag_name"]

TaskSetLike = TaskSet | str | os.PathLike | Sequence[Task] | Mapping[str, Sequence[float]]
"""A built-in set name (``"reef_grid/train"``), a YAML path, a :class:`TaskSet`, a list of
:class:`Task` or a ``{name: context}`` mapping."""

SPLITS: tuple[str, str] = ("train", "test")


def tag_name(task_name: str) -> str:
    """The logger/TensorBoard form of a task name: ``/`` -> ``-``, whitespace -> ``_``."""
    return "_".join(task_name.replace("/", "-").split())


def _as_task_set(tasks: TaskSetLike, split: str) -> TaskSet:
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, str | os.PathLike):
        text = os.fspath(tasks)
        if text in available_task_sets():
            return task_set(text)
        if os.path.isfile(text):
            return TaskSet.from_yaml(text)
        raise ValueError(
            f"unknown {split} task set {text!r}; valid names: {available_task_sets()} "
            "(or a path to a YAML file)"
        )
    if isinstance(tasks, Mapping):
        return TaskSet.from_dict(tasks, default_name=split)
    if isinstance(tasks, Sequence) and all(isinstance(t, Task) for t in tasks):
        return TaskSet(split, list(tasks))
    raise TypeError(
        f"{split}_tasks must be a finite task set (a name, a YAML path, a TaskSet, a list of "
        f"Task or a mapping); got {type(tasks).__name__}. Samplers such as CurrentSampler "
        "cannot be evaluated task by task: build a TaskSet of the contexts to evaluate."
    )


class MultiTaskEvaluator:
    """Evaluate a policy on each task of a train set and a test set.

    For every task an eval env ``Monitor(wrapper(gym.make(env_id, context=task.context,
    **env_kwargs), **wrapper_kwargs))`` is built once (on first use) in a one-env
    ``DummyVecEnv``. Before each evaluation every env is reseeded with ``seed``, so each call
    plays the same episodes (and every task the same seeded sequence of layouts / organism
    fields: tasks differ only by their context). Episodes are played by SB3's
    ``evaluate_policy(..., return_episode_rewards=True)``; success is ``info["is_success"]``
    at each episode's end.

    :param env_id: a registered env id that accepts ``context=`` (e.g. ``"ReefGrid-Fixed-v0"``).
    :param train_tasks: the training tasks (see :data:`TaskSetLike`).
    :param test_tasks: the held-out tasks, or None to evaluate the train set only.
    :param n_eval_episodes: episodes per task and evaluation (the paper: 25).
    :param env_kwargs: extra ``gym.make`` kwargs (not ``context`` nor ``tasks``).
    :param wrapper: called on each env before ``Monitor`` (default :class:`ContextObservation`,
        what cDDQN sees); None for the bare env.
    :param wrapper_kwargs: kwargs of ``wrapper``, e.g. ``{"hide_context": True}``.
    :param deterministic: greedy actions (``predict(..., deterministic=True)``).
    :param seed: seed of the evaluation episodes.
    :param results_path: the run's ``.npz`` results file, appended after every evaluation; None
        keeps the rows in memory only (:attr:`results`).
    :param method: method name stored in the file (e.g. ``"cddqn"``, ``"moe"``).
    :param run_seed: the training run's seed, stored in the file.
    :param resume: append to an existing ``results_path`` (see :class:`ResultsWriter`).
    :param overwrite: replace an existing ``results_path``.
    :param verbose: 1 prints one summary line per evaluation.
    :raises FileExistsError: ``results_path`` exists and neither ``resume`` nor ``overwrite``.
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
        self.n_eval_episodes = int(n_eval_episodes)
        self.wrapper = wrapper
        self.wrapper_kwargs = dict(wrapper_kwargs or {})
        self.deterministic = bool(deterministic)
        self.seed = int(seed)
        self.verbose = int(verbose)

        self.task_sets: dict[str, TaskSet] = {"train": _as_task_set(train_tasks, "train")}
        if test_tasks is not None:
            self.task_sets["test"] = _as_task_set(test_tasks, "test")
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
        )
        self._envs: dict[int, DummyVecEnv] = {}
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
    def make_env(self, task: Task) -> gym.Env:
        """The eval env of one task: ``Monitor(wrapper(gym.make(env_id, context=...)))``."""
        env = gym.make(self.env_id, context=task.context, **self.env_kwargs)
        if self.wrapper is not None:
            env = self.wrapper(env, **self.wrapper_kwargs)
        return Monitor(env)

    def _env(self, index: int) -> DummyVecEnv:
        if index not in self._envs:
            env = self.make_env(self.tasks[index][1])
            self._envs[index] = DummyVecEnv([lambda env=env: env])
        return self._envs[index]

    def close(self) -> None:
        """Close the cached eval envs (they are rebuilt if :meth:`evaluate` is called again)."""
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    # -- evaluation -----------------------------------------------------------------------
    def evaluate_task(
        self, policy: PolicyPredictor, index: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Play ``n_eval_episodes`` seeded episodes of task ``self.tasks[index]``.

        :return: ``(returns (E,) float64, successes (E,) bool, lengths (E,) int64)``.
        """
        env = self._env(index)
        env.seed(self.seed)  # applied at evaluate_policy's first reset
        successes: list[bool] = []

        def record_success(locals_: dict[str, Any], _globals: dict[str, Any]) -> None:
            info = locals_["info"]
            # count exactly the episodes evaluate_policy counts (Monitor's "episode" key)
            if locals_["done"] and "episode" in info:
                if "is_success" not in info and not self._warned_no_success:
                    warnings.warn(
                        f"{self.env_id} sets no info['is_success']; success rates read 0",
                        stacklevel=2,
                    )
                    self._warned_no_success = True
                successes.append(bool(info.get("is_success", False)))

        returns, lengths = evaluate_policy(
            policy,
            env,
            n_eval_episodes=self.n_eval_episodes,
            deterministic=self.deterministic,
            return_episode_rewards=True,
            callback=record_success,
        )
        return (
            np.asarray(returns, dtype=np.float64),
            np.asarray(successes, dtype=bool),
            np.asarray(lengths, dtype=np.int64),
        )

    def evaluate(
        self, policy: PolicyPredictor, timesteps: int, logger: Logger | None = None
    ) -> dict[str, Any]:
        """Evaluate ``policy`` on every task, append a results row, log and dump.

        :param policy: anything with SB3's ``predict(obs, state, episode_start, deterministic)``.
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
        n_tasks = len(self.tasks)
        returns = np.zeros((n_tasks, self.n_eval_episodes), dtype=np.float64)
        successes = np.zeros((n_tasks, self.n_eval_episodes), dtype=bool)
        lengths = np.zeros((n_tasks, self.n_eval_episodes), dtype=np.int64)
        for i in range(n_tasks):
            returns[i], successes[i], lengths[i] = self.evaluate_task(policy, i)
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


class MultiTaskEvalCallback(EventCallback):
    """Evaluate ``self.model`` on every train and test task during ``learn`` (cf. SB3's
    ``EvalCallback``, whose fixed ``eval/mean_reward`` key cannot tell tasks apart).

    Whenever ``num_timesteps`` reaches a multiple of ``eval_freq`` (in environment steps, all
    envs together; so a resumed run keeps the same evaluation points), and at the start of
    training if ``eval_at_start`` (step ``num_timesteps``, 0 for a fresh model), it runs
    :meth:`MultiTaskEvaluator.evaluate` with the model's logger (keys in the module docstring)
    and appends a row to the evaluator's results file. An evaluation at a step not after the
    file's last row (e.g. the start of a resumed run) is skipped.

    :param evaluator: the evaluator; or None and give its arguments as ``evaluator_kwargs``
        (e.g. from an rl_zoo3 YAML ``callback:`` entry).
    :param eval_freq: evaluate every ``eval_freq`` environment steps (<= 0: never, except at
        start).
    :param eval_at_start: also evaluate in ``_on_training_start``.
    :param best_model_save_path: folder to save ``best_model.zip`` in whenever the train IQM
        return improves.
    :param callback_on_new_best: called when the train IQM improves (``best_mean_reward`` is
        the best train IQM, so SB3's ``StopTrainingOnRewardThreshold`` works).
    :param callback_after_eval: called after every evaluation (e.g.
        ``StopTrainingOnNoModelImprovement``).
    :param verbose: 1 prints a summary line per evaluation.
    :param evaluator_kwargs: :class:`MultiTaskEvaluator` arguments when ``evaluator`` is None.
    """

    def __init__(
        self,
        evaluator: MultiTaskEvaluator | None = None,
        eval_freq: int = 10_000,
        eval_at_start: bool = True,
        best_model_save_path: str | os.PathLike[str] | None = None,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        verbose: int = 1,
        **evaluator_kwargs: Any,
    ) -> None:
        super().__init__(callback_after_eval, verbose=verbose)
        if evaluator is None:
            evaluator = MultiTaskEvaluator(**evaluator_kwargs)
        elif evaluator_kwargs:
            raise TypeError(
                f"give either an evaluator or its arguments, not both: {sorted(evaluator_kwargs)}"
            )
        self.evaluator = evaluator
        self.eval_freq = int(eval_freq)
        self.eval_at_start = bool(eval_at_start)
        self.best_model_save_path = best_model_save_path
        self.callback_on_new_best = callback_on_new_best
        if callback_on_new_best is not None:
            callback_on_new_best.parent = self
        self.best_mean_reward = -np.inf
        self.last_mean_reward = -np.inf
        self.last_result: dict[str, Any] | None = None

    def _init_callback(self) -> None:
        if self.model.get_vec_normalize_env() is not None:
            raise ValueError(
                "MultiTaskEvalCallback does not support VecNormalize yet: its eval envs would "
                "see unnormalised observations"
            )
        if self.best_model_save_path is not None:
            os.makedirs(self.best_model_save_path, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def _on_training_start(self) -> None:
        super()._on_training_start()
        if self.eval_at_start:
            self._evaluate()

    def _on_step(self) -> bool:
        steps, previous = self.num_timesteps, self.num_timesteps - self.model.n_envs
        if self.eval_freq > 0 and steps // self.eval_freq > previous // self.eval_freq:
            return self._evaluate()
        return True

    def _evaluate(self) -> bool:
        last = self.evaluator.last_timestep
        if last is not None and self.num_timesteps <= last:
            if self.verbose >= 1:
                print(f"Skipping evaluation at {self.num_timesteps}: results already hold {last}")
            return True
        verbose = self.evaluator.verbose
        self.evaluator.verbose = max(verbose, self.verbose)
        try:
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
            result = self.evaluator.evaluate(self.model, self.num_timesteps, logger=self.logger)
        finally:
            self.evaluator.verbose = verbose
        self.last_result = result
        self.last_mean_reward = result["train"]["iqm_return"]

        continue_training = True
        if self.last_mean_reward > self.best_mean_reward:
            self.best_mean_reward = self.last_mean_reward
            if self.verbose >= 1:
                print(f"New best train IQM return: {self.best_mean_reward:.2f}")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training
