"""Train a :class:`~reef_sb3.moe.MixtureOfExperts` in one call: one expert per task, lock-step.

Each expert gets its own env, ``Monitor(ContextObservation(gym.make(env_id, context=c)))``,
its own model ``algo(policy, env, seed=seed + i, **hyperparams)`` and the same per-expert
budget. The experts train round-robin in chunks of ``chunk_steps`` env steps, so after each
chunk every expert has taken the same number of steps k and ``on_chunk(moe, k)`` sees the
mixture *at step k*: the MoE's learning curve. SB3's schedules (exploration, learning rate)
still span the whole per-expert budget, as in one ``learn(steps_per_expert)`` call.
"""

from __future__ import annotations

import importlib
import logging
import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit

from reef_sb3.moe.mixture import MixtureOfExperts
from reef_sb3.tasks import Task, TaskSet, available_task_sets, task_set
from reef_sb3.wrappers import ContextObservation

__all__ = ["ALGOS", "resolve_algo", "train_experts"]

logger = logging.getLogger(__name__)

ALGOS: dict[str, str] = {
    "ddqn": "reef_sb3.ddqn.DDQN",  # Double DQN (this package)
    "dqn": "stable_baselines3.DQN",  # SB3's vanilla DQN
    "qrdqn": "sb3_contrib.QRDQN",  # sb3-contrib's quantile-regression DQN
}
"""Algorithm names accepted by :func:`resolve_algo` (lower case), and their class paths."""

DEFAULT_BUFFER_SIZE = 1_000_000
"""SB3's default replay-buffer size (DQN, QR-DQN) [transitions]."""


def resolve_algo(algo: type[BaseAlgorithm] | str) -> type[BaseAlgorithm]:
    """An SB3 algorithm class from a class, a name in :data:`ALGOS`, or a dotted class path.

    :raises ValueError: an unknown name, or something that is not an SB3 algorithm class.
    """
    if isinstance(algo, str):
        path = ALGOS.get(algo.lower(), algo)
        module_name, _, attr = path.rpartition(".")
        if not module_name:
            raise ValueError(
                f"unknown algorithm {algo!r}; valid names: {sorted(ALGOS)} (or a dotted path)"
            )
        try:
            algo = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(
                f"unknown algorithm {path!r} ({exc}); valid names: {sorted(ALGOS)}"
            ) from exc
    if not (isinstance(algo, type) and issubclass(algo, BaseAlgorithm)):
        raise ValueError(f"algo must be an SB3 algorithm class or name, got {algo!r}")
    return algo


def _finite_tasks(tasks: Any) -> TaskSet:
    """A :class:`TaskSet` from a set name, YAML path, TaskSet, Task, list or mapping."""
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, str | os.PathLike):
        name = os.fspath(tasks)
        return task_set(name) if name in available_task_sets() else TaskSet.from_yaml(name)
    if isinstance(tasks, Task):
        return TaskSet(tasks.name, [tasks])
    if isinstance(tasks, Mapping):
        return TaskSet.from_dict(tasks)
    if isinstance(tasks, Sequence):
        return TaskSet("custom", list(tasks))
    raise TypeError(
        "a mixture needs a finite task set (a set name, YAML path, TaskSet, list of Task or "
        f"mapping), got {type(tasks).__name__}"
    )


class _ScheduleOverBudget(BaseCallback):
    """Make SB3's schedules span the whole budget across chunked ``learn()`` calls.

    ``learn(n, reset_num_timesteps=False)`` sets ``_total_timesteps`` to the end of the
    *chunk*, so the exploration and learning-rate schedules would finish within the first
    chunk. This callback resets it to the full per-expert budget at the start of each call.
    """

    def __init__(self, budget: int) -> None:
        super().__init__()
        self.budget = budget

    def _on_training_start(self) -> None:
        self.model._total_timesteps = max(self.budget, self.model.num_timesteps)
        self.model._update_current_progress_remaining(
            self.model.num_timesteps, self.model._total_timesteps
        )

    def _on_step(self) -> bool:
        return True


def _log_name(index: int, name: str) -> str:
    return f"moe_{index:02d}_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def train_experts(
    algo: type[BaseAlgorithm] | str,
    env_id: str,
    tasks: Any,
    steps_per_expert: int,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    chunk_steps: int = 10_000,
    seed: int = 0,
    on_chunk: Callable[[MixtureOfExperts, int], None] | None = None,
    tensorboard_log: str | None = None,
    verbose: int = 0,
    dispatch: str = "nearest",
    cap_buffer_to_budget: bool = True,
    resume_from: MixtureOfExperts | None = None,
    eval_at_start: bool = False,
) -> MixtureOfExperts:
    """Train one expert per task, in lock-step chunks, and return their mixture.

    :param algo: SB3 algorithm class (``DDQN``, ``DQN``, ``QRDQN``, ...) or name
        (``"ddqn"``, ``"dqn"``, ``"qrdqn"``), see :func:`resolve_algo`.
    :param env_id: registered env id (``"ReefAUV-v0"``, ``"ReefGrid-Fixed-v0"``, ...); it must
        take a ``context=`` keyword.
    :param tasks: the training tasks, one expert each, in order: a task-set name
        (``"reef_auv/train"``), a YAML path, a ``TaskSet``, a list of ``Task`` or a mapping.
    :param steps_per_expert: env steps for *each* expert (the per-policy budget; the mixture
        consumes ``len(tasks)`` times as many).
    :param hyperparams: keyword arguments of ``algo`` (e.g. ``{"learning_starts": 1000,
        "policy_kwargs": {"net_arch": [128, 128]}}``); a ``"policy"`` key picks the policy
        (default ``"MlpPolicy"``).
    :param env_kwargs: extra keyword arguments of ``gym.make`` (not ``context``/``tasks``).
    :param chunk_steps: env steps per expert between two ``on_chunk`` calls. SB3 collects in
        multiples of ``train_freq``, so pick a multiple of it; otherwise a chunk may overshoot
        by up to ``train_freq - 1`` steps (equally for all experts).
    :param seed: expert ``i`` is seeded with ``seed + i`` (model and env).
    :param on_chunk: called as ``on_chunk(moe, steps_per_policy)`` after each chunk, once all
        experts have reached it; ``steps_per_policy`` is the steps each expert has taken.
    :param tensorboard_log: TensorBoard folder; expert ``i`` logs as ``moe_<i>_<task name>``.
    :param verbose: SB3 verbosity of each model.
    :param dispatch: the mixture's dispatch rule (``"nearest"`` or ``"exact"``).
    :param cap_buffer_to_budget: size each replay buffer as
        ``min(hyperparams.get("buffer_size", 1e6), steps_per_expert)`` (off-policy algos): an
        expert never stores more than its budget. False keeps ``buffer_size`` as given.
    :param resume_from: continue these experts (e.g. a loaded checkpoint, replay buffers
        loaded by the caller) from their ``steps_per_policy`` to ``steps_per_expert``; its
        task list must equal ``tasks``. ``hyperparams`` are then not used to build models.
    :param eval_at_start: also call ``on_chunk(moe, 0)`` before training new experts (the
        untrained mixture: the first point of a learning curve).
    :return: the mixture; ``moe.steps_per_policy`` and ``moe.total_steps`` give the budgets
        consumed, ``moe.experts[i].get_env()`` each expert's training env.
    :raises ValueError: a non-positive budget or chunk, ``env_kwargs`` with ``context`` or
        ``tasks``, an unknown algorithm.
    """
    algo_cls = resolve_algo(algo)
    task_list = _finite_tasks(tasks)
    steps_per_expert, chunk_steps = int(steps_per_expert), int(chunk_steps)
    if steps_per_expert < 1 or chunk_steps < 1:
        raise ValueError(
            f"steps_per_expert and chunk_steps must be >= 1, got {steps_per_expert}, {chunk_steps}"
        )
    env_kwargs = dict(env_kwargs or {})
    clash = sorted({"context", "tasks"} & set(env_kwargs))
    if clash:
        raise ValueError(f"env_kwargs must not set {clash}: each expert's env has its own task")
    kwargs = dict(hyperparams or {})
    policy = kwargs.pop("policy", "MlpPolicy")
    if issubclass(algo_cls, OffPolicyAlgorithm) and cap_buffer_to_budget:
        kwargs["buffer_size"] = int(
            min(kwargs.get("buffer_size", DEFAULT_BUFFER_SIZE), steps_per_expert)
        )
    if tensorboard_log is not None:
        kwargs["tensorboard_log"] = tensorboard_log

    envs = [
        Monitor(ContextObservation(gym.make(env_id, context=task.context, **env_kwargs)))
        for task in task_list
    ]
    if resume_from is None:
        models: list[BaseAlgorithm] = [
            algo_cls(policy, env, seed=seed + i, verbose=verbose, **kwargs)
            for i, env in enumerate(envs)
        ]
        moe = MixtureOfExperts(list(zip(task_list, models, strict=True)), dispatch=dispatch)
        done = 0
    else:
        if list(resume_from.names) != [task.name for task in task_list]:
            raise ValueError(
                f"resume_from has experts {list(resume_from.names)}, the tasks are "
                f"{[task.name for task in task_list]}"
            )
        moe, models = resume_from, list(resume_from.experts)
        for model, env in zip(models, envs, strict=True):
            model.set_env(env)
        done = moe.steps_per_policy

    train_freq = getattr(models[0], "train_freq", None)
    if (
        train_freq is not None
        and train_freq.unit == TrainFrequencyUnit.STEP
        and (chunk_steps % train_freq.frequency or steps_per_expert % train_freq.frequency)
    ):
        warnings.warn(
            f"chunk_steps={chunk_steps} or steps_per_expert={steps_per_expert} is not a "
            f"multiple of train_freq={train_freq.frequency}; chunks will overshoot slightly",
            stacklevel=2,
        )

    fresh = done == 0
    if fresh and eval_at_start and on_chunk is not None:
        on_chunk(moe, 0)
    while done < steps_per_expert:
        target = min(done + chunk_steps, steps_per_expert)
        for i, (name, model) in enumerate(zip(moe.names, models, strict=True)):
            remaining = target - model.num_timesteps
            if remaining > 0:
                model.learn(
                    remaining,
                    callback=_ScheduleOverBudget(steps_per_expert),
                    reset_num_timesteps=fresh,
                    tb_log_name=_log_name(i, name),
                )
        fresh = False
        done = target
        logger.info("MoE: %d experts at %d steps each", moe.n_experts, moe.steps_per_policy)
        if on_chunk is not None:
            on_chunk(moe, moe.steps_per_policy)
    return moe
