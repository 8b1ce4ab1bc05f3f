"""Train a :class:`~reef_sb3.moe.MixtureOfExperts` in one call: one expert per task.

By default (DDQN or DQN experts) the experts train **batched**: one
:class:`~reef_sb3.moe.BatchedExperts` trainer steps one vectorised env with a sub-env per task
(:func:`reef_sb3.vec_env.make_task_vec_env`, sub-env ``i`` seeded ``seed + i``) and updates all
experts in one batched gradient step. Other algorithms (QR-DQN), or ``batched=False``, train
**sequentially**: expert ``i`` is its own model ``algo(policy, env, seed=seed + i,
**hyperparams)`` on ``Monitor(ContextObservation(gym.make(env_id, context=c)))``, and the
experts take turns.

Either way the experts advance in lock-step chunks of ``chunk_steps`` env steps each, so after
each chunk every expert has taken the same number of steps k and ``on_chunk(moe, k)`` sees the
mixture *at step k*: the MoE's learning curve. The schedules (exploration, learning rate) span
the whole per-expert budget, as in one ``learn(steps_per_expert)`` call.

:func:`compare_sequential_batched` trains both ways with the same seed, budget and
hyperparameters and returns both learning curves (for the statistical comparison of the two).
"""

from __future__ import annotations

import logging
import re
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit

from reef_sb3.moe.batched import BatchedExperts, batched_target
from reef_sb3.moe.mixture import MixtureOfExperts
from reef_sb3.moe.resolve import resolve_algo
from reef_sb3.tasks import TaskSet, as_task_set
from reef_sb3.wrappers import ContextObservation

__all__ = ["compare_sequential_batched", "resolve_algo", "train_experts"]

logger = logging.getLogger(__name__)

DEFAULT_BUFFER_SIZE = 1_000_000
"""SB3's default replay-buffer size (DQN, QR-DQN) [transitions]."""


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
    batched: bool | None = None,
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
    :param seed: expert ``i`` is seeded with ``seed + i`` (its initial network and its env).
    :param on_chunk: called as ``on_chunk(moe, steps_per_policy)`` after each chunk, once all
        experts have reached it; ``steps_per_policy`` is the steps each expert has taken.
    :param tensorboard_log: TensorBoard folder; the batched trainer logs as ``MoE_<n>``,
        sequential expert ``i`` as ``moe_<i>_<task name>``.
    :param verbose: SB3 verbosity.
    :param dispatch: the mixture's dispatch rule (``"nearest"`` or ``"exact"``).
    :param cap_buffer_to_budget: size each replay buffer as
        ``min(hyperparams.get("buffer_size", 1e6), steps_per_expert)`` (off-policy algos): an
        expert never stores more than its budget. False keeps ``buffer_size`` as given.
    :param resume_from: continue these experts (e.g. a loaded checkpoint, with replay buffers
        loaded by the caller) from their ``steps_per_policy`` to ``steps_per_expert``; its
        task list must equal ``tasks``. ``hyperparams`` are then not used to build models.
    :param eval_at_start: also call ``on_chunk(moe, 0)`` before training new experts (the
        untrained mixture: the first point of a learning curve).
    :param batched: True trains with :class:`BatchedExperts` (DDQN and DQN experts only),
        False sequentially; None (default) batched when ``algo`` supports it.
    :return: the mixture; ``moe.steps_per_policy`` and ``moe.total_steps`` give the budgets
        consumed, ``expert.replay_buffer`` each expert's replay buffer. The training envs are
        closed.
    :raises ValueError: a non-positive budget or chunk, ``env_kwargs`` with ``context`` or
        ``tasks``, an unknown algorithm, ``batched=True`` for an algorithm that cannot be
        batched; (from the task set) no tasks or tasks of different context lengths.
    """
    algo_cls = resolve_algo(algo)
    task_list = as_task_set(tasks)
    steps_per_expert, chunk_steps = int(steps_per_expert), int(chunk_steps)
    if steps_per_expert < 1 or chunk_steps < 1:
        raise ValueError(
            f"steps_per_expert and chunk_steps must be >= 1, got {steps_per_expert}, {chunk_steps}"
        )
    env_kwargs = dict(env_kwargs or {})
    clash = sorted({"context", "tasks"} & set(env_kwargs))
    if clash:
        raise ValueError(f"env_kwargs must not set {clash}: each expert's env has its own task")
    can_batch = batched_target(algo_cls) is not None
    if batched is None:
        batched = can_batch
    elif batched and not can_batch:
        raise ValueError(
            f"{algo_cls.__name__} experts cannot be trained batched (DDQN and DQN can); "
            "pass batched=False"
        )
    kwargs = dict(hyperparams or {})
    policy = kwargs.pop("policy", "MlpPolicy")
    if issubclass(algo_cls, OffPolicyAlgorithm) and cap_buffer_to_budget:
        kwargs["buffer_size"] = int(
            min(kwargs.get("buffer_size", DEFAULT_BUFFER_SIZE), steps_per_expert)
        )
    if resume_from is not None and list(resume_from.names) != list(task_list.names):
        raise ValueError(
            f"resume_from has experts {list(resume_from.names)}, the tasks are "
            f"{list(task_list.names)}"
        )
    train = _train_batched if batched else _train_sequential
    return train(
        algo_cls, env_id, task_list, steps_per_expert, policy, kwargs, env_kwargs, chunk_steps,
        seed, on_chunk, tensorboard_log, verbose, dispatch, resume_from, eval_at_start,
    )  # fmt: skip


def _warn_on_overshoot(train_freq: Any, chunk_steps: int, steps_per_expert: int) -> None:
    if (
        train_freq is not None
        and train_freq.unit == TrainFrequencyUnit.STEP
        and (chunk_steps % train_freq.frequency or steps_per_expert % train_freq.frequency)
    ):
        warnings.warn(
            f"chunk_steps={chunk_steps} or steps_per_expert={steps_per_expert} is not a "
            f"multiple of train_freq={train_freq.frequency}; chunks will overshoot slightly",
            stacklevel=3,
        )


def _train_batched(
    algo_cls: type[BaseAlgorithm],
    env_id: str,
    task_list: TaskSet,
    steps_per_expert: int,
    policy: Any,
    kwargs: dict[str, Any],
    env_kwargs: dict[str, Any],
    chunk_steps: int,
    seed: int,
    on_chunk: Callable[[MixtureOfExperts, int], None] | None,
    tensorboard_log: str | None,
    verbose: int,
    dispatch: str,
    resume_from: MixtureOfExperts | None,
    eval_at_start: bool,
) -> MixtureOfExperts:
    from reef_sb3.vec_env import make_task_vec_env

    env = make_task_vec_env(env_id, list(task_list), seed=seed, env_kwargs=env_kwargs)
    try:
        common = {"seed": seed, "verbose": verbose, "tensorboard_log": tensorboard_log}
        if resume_from is None:
            trainer = BatchedExperts(
                policy, env, task_list, expert_algo=algo_cls, dispatch=dispatch, **common, **kwargs
            )
        else:
            trainer = BatchedExperts.from_mixture(resume_from, env=env, **common)
        _warn_on_overshoot(trainer.train_freq, chunk_steps, steps_per_expert)
        done = trainer.num_timesteps
        fresh = done == 0
        if fresh and eval_at_start and on_chunk is not None:
            on_chunk(trainer.mixture, 0)
        while done < steps_per_expert:
            target = min(done + chunk_steps, steps_per_expert)
            if target > trainer.num_timesteps:
                trainer.learn(
                    target - trainer.num_timesteps,
                    callback=_ScheduleOverBudget(steps_per_expert),
                    reset_num_timesteps=fresh,
                )
            fresh = False
            done = target
            logger.info("MoE: %d experts at %d steps each", trainer.n_experts, done)
            if on_chunk is not None:
                on_chunk(trainer.mixture, trainer.mixture.steps_per_policy)
        return trainer.mixture
    finally:
        env.close()


def _train_sequential(
    algo_cls: type[BaseAlgorithm],
    env_id: str,
    task_list: TaskSet,
    steps_per_expert: int,
    policy: Any,
    kwargs: dict[str, Any],
    env_kwargs: dict[str, Any],
    chunk_steps: int,
    seed: int,
    on_chunk: Callable[[MixtureOfExperts, int], None] | None,
    tensorboard_log: str | None,
    verbose: int,
    dispatch: str,
    resume_from: MixtureOfExperts | None,
    eval_at_start: bool,
) -> MixtureOfExperts:
    if tensorboard_log is not None:
        kwargs["tensorboard_log"] = tensorboard_log
    envs = [
        Monitor(ContextObservation(gym.make(env_id, context=task.context, **env_kwargs)))
        for task in task_list
    ]
    try:
        if resume_from is None:
            models: list[BaseAlgorithm] = [
                algo_cls(policy, env, seed=seed + i, verbose=verbose, **kwargs)
                for i, env in enumerate(envs)
            ]
            moe = MixtureOfExperts(list(zip(task_list, models, strict=True)), dispatch=dispatch)
        else:
            moe, models = resume_from, list(resume_from.experts)
            for model, env in zip(models, envs, strict=True):
                model.set_env(env)
        done = moe.steps_per_policy
        _warn_on_overshoot(getattr(models[0], "train_freq", None), chunk_steps, steps_per_expert)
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
    finally:
        for env in envs:
            env.close()


def compare_sequential_batched(
    env_id: str,
    tasks: Any,
    steps_per_expert: int,
    *,
    seed: int = 0,
    hyperparams: Mapping[str, Any] | None = None,
    algo: type[BaseAlgorithm] | str = "ddqn",
    eval_freq: int = 10_000,
    test_tasks: Any = None,
    n_eval_episodes: int = 5,
    env_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train the same mixture sequentially (N separate ``algo.learn``, the old path) and
    batched (:class:`BatchedExperts`), with the same seed, budget and hyperparameters, and
    evaluate both at the same points: the data of a learning-curve comparison over seeds.

    :param env_id: env id, e.g. ``"ReefGrid-Fixed-v0"``.
    :param tasks: the experts' tasks (as :func:`train_experts`).
    :param steps_per_expert: per-policy budget.
    :param seed: training seed of both runs (expert ``i``: ``seed + i``).
    :param hyperparams: the experts' hyperparameters (as :func:`train_experts`).
    :param algo: the expert algorithm (``"ddqn"`` or ``"dqn"``).
    :param eval_freq: steps per policy between evaluations (and one at step 0).
    :param test_tasks: held-out tasks also evaluated, or None.
    :param n_eval_episodes: episodes per task and evaluation.
    :param env_kwargs: env keyword arguments of training and evaluation.
    :return: ``{"sequential": RunResults, "batched": RunResults}`` (methods
        ``moe-sequential``/``moe-batched``; ``timesteps`` (T,), ``returns`` (T, tasks,
        episodes), see :mod:`reef_sb3.evaluation.results`), plus ``"wall_s"``:
        ``{"sequential": s, "batched": s}`` training + evaluation wall time.
    """
    import time

    from reef_sb3.evaluation import MultiTaskEvaluator

    out: dict[str, Any] = {"wall_s": {}}
    for mode in ("sequential", "batched"):
        evaluator = MultiTaskEvaluator(
            env_id,
            tasks,
            test_tasks,
            n_eval_episodes=n_eval_episodes,
            env_kwargs=dict(env_kwargs or {}),
            method=f"moe-{mode}",
            run_seed=seed,
        )
        started = time.perf_counter()
        try:
            train_experts(
                algo,
                env_id,
                tasks,
                steps_per_expert,
                hyperparams=hyperparams,
                env_kwargs=env_kwargs,
                chunk_steps=eval_freq,
                seed=seed,
                on_chunk=lambda moe, steps, ev=evaluator: ev.evaluate(moe, steps),
                eval_at_start=True,
                batched=mode == "batched",
            )
        finally:
            evaluator.close()
        out["wall_s"][mode] = time.perf_counter() - started
        out[mode] = evaluator.results
    return out
