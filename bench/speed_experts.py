"""Mixture-of-experts training speed: the batched trainer against sequential SB3 learners.

Old path (today's ``train_experts``): one SB3 learner per task, each ``learn`` on its own
``Monitor(ContextObservation(gym.make(env_id, context=c)))``, one after the other. Sequential
learners run one at a time, so their aggregate env steps/s is that of one learner; it is
measured on a few of the N experts. New path: :class:`reef_sb3.moe.BatchedExperts` with all N
experts on one vectorised env (``make_task_vec_env``: the AUVs in one ``ReefAUVVecEnv``), one
batched forward pass to act and one batched update for all.

Both use the paper's expert settings (batch 64, ``train_freq`` 4, one gradient step per
rollout, 2 × 128 MLP on ``ReefAUV-v0``, 2 × 32 on the grid, ``target_update_interval`` 1000)
and are timed over the steps after ``learning_starts``, so gradient steps count; one torch
thread. Rows:

* aggregate env steps/s (all experts together) on ``ReefAUV-v0`` (20 experts, goal ≥ 4× SB3
  ``DQN`` learners, the cost of today's path; ``reef_sb3.DDQN`` learners shown too) and on
  ``ReefGrid-Fixed-v0`` (4 experts);
* one gradient step of 20 × (50 → 128 → 128 → 5) MLPs, batch 64 (Double-DQN target, Huber
  loss, per-expert clipping, Adam): the trainer's stacked ``baddbmm`` step against 20 separate
  SB3-style updates, against the same step with ``torch.func`` (``stack_module_state`` +
  ``functional_call`` + ``vmap``), and fused against foreach Adam.

Usage: ``python bench/speed_experts.py [--quick]``; ``measure(quick)`` returns the rows
(``name``, ``value``, ``unit``, ``reference``, ``ratio``, ``goal``) for
``bench/pipeline_speed.py``.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from torch.func import functional_call, stack_module_state, vmap

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import DDQN, ContextObservation
from reef_sb3.moe import BatchedExperts
from reef_sb3.moe.batched import clip_grad_norm_per_expert
from reef_sb3.tasks import task_set
from reef_sb3.vec_env import make_task_vec_env

ENVS: tuple[tuple[str, str, list[int]], ...] = (
    ("ReefAUV-v0", "reef_auv/train", [128, 128]),
    ("ReefGrid-Fixed-v0", "reef_grid/train", [32, 32]),
)
GRID_SHAPE = (353, [32, 32], 3)
"""The fixed grid's expert networks: observation size, hidden layers, actions."""
STEPS_GOAL = 4.0
"""Aggregate env steps/s of the batched AUV experts over today's sequential SB3 learners."""


def hyperparams(net_arch: list[int], learning_starts: int, steps: int) -> dict[str, Any]:
    """The experts' settings (zoo_configs/moe.yml), with a short warm-up and a small buffer."""
    return {
        "learning_rate": 3e-4,
        "buffer_size": learning_starts + steps,
        "learning_starts": learning_starts,
        "batch_size": 64,
        "train_freq": 4,
        "target_update_interval": 1000,
        "exploration_fraction": 0.1,
        "exploration_final_eps": 0.1,
        "policy_kwargs": {"net_arch": net_arch},
        "device": "cpu",
    }


class _Clock(BaseCallback):
    """Notes the time when ``num_timesteps`` (per expert) reaches ``start``."""

    def __init__(self, start: int) -> None:
        super().__init__()
        self.start = start
        self.started_at: float | None = None

    def _on_step(self) -> bool:
        if self.started_at is None and self.num_timesteps >= self.start:
            self.started_at = time.perf_counter()
        return True


def _timed_learn(model: Any, total: int, start: int) -> float:
    """Seconds of ``model.learn(total)`` after step ``start``."""
    clock = _Clock(start)
    model.learn(total, callback=clock)
    return time.perf_counter() - clock.started_at  # type: ignore[operator]


def sequential_steps_per_second(
    algo: type[DQN], env_id: str, tasks: str, net_arch: list[int], n: int, ls: int, steps: int
) -> float:
    """Aggregate env steps/s of ``n`` separate learners trained one after the other."""
    seconds = 0.0
    for i, task in enumerate(list(task_set(tasks))[:n]):
        env = Monitor(ContextObservation(gym.make(env_id, context=task.context)))
        model = algo("MlpPolicy", env, seed=i, **hyperparams(net_arch, ls, steps))
        seconds += _timed_learn(model, ls + steps, ls)
        env.close()
    return n * steps / seconds


def batched_steps_per_second(
    env_id: str, tasks: str, net_arch: list[int], ls: int, steps: int
) -> tuple[float, int]:
    """Aggregate env steps/s of :class:`BatchedExperts` on all the tasks; and N."""
    task_list = task_set(tasks)
    env = make_task_vec_env(env_id, list(task_list), seed=0)
    model = BatchedExperts("MlpPolicy", env, task_list, seed=0, **hyperparams(net_arch, ls, steps))
    seconds = _timed_learn(model, ls + steps, ls)
    env.close()
    return len(task_list) * steps / seconds, len(task_list)


# -- one gradient step of 20 experts ---------------------------------------------------------
def _gradient_step_seconds(
    n: int = 20,
    batch: int = 64,
    repeats: int = 200,
    shape: tuple[int, list[int], int] = (50, [128, 128], 5),
    ways_wanted: tuple[str, ...] | None = None,
) -> dict[str, float]:
    """Seconds per update of ``n`` experts of ``shape`` (observation size, hidden layers,
    actions; the AUV's 50 → 128 → 128 → 5 by default), five ways (or ``ways_wanted``)."""
    obs_dim, net_arch, n_actions = shape
    rng = np.random.default_rng(0)
    samples = {
        "obs": th.as_tensor(rng.normal(size=(n, batch, obs_dim)), dtype=th.float32),
        "next_obs": th.as_tensor(rng.normal(size=(n, batch, obs_dim)), dtype=th.float32),
        "actions": th.as_tensor(rng.integers(n_actions, size=(n, batch, 1))),
        "rewards": th.as_tensor(rng.normal(size=(n, batch, 1)), dtype=th.float32),
        "dones": th.zeros(n, batch, 1),
    }
    tasks = [[float(i == k) for k in range(n)] for i in range(n)]
    space_env = _BoxEnv(obs_dim, n_actions)
    experts = [
        DDQN("MlpPolicy", space_env, seed=i, buffer_size=1, policy_kwargs={"net_arch": net_arch})
        for i in range(n)
    ]

    def separate() -> None:  # today: one SB3-style update per expert
        for i, model in enumerate(experts):
            obs, next_obs = samples["obs"][i], samples["next_obs"][i]
            with th.no_grad():
                next_a = model.q_net(next_obs).argmax(dim=1, keepdim=True)
                next_q = model.q_net_target(next_obs).gather(1, next_a)
                target = samples["rewards"][i] + (1 - samples["dones"][i]) * 0.99 * next_q
            current = model.q_net(obs).gather(1, samples["actions"][i])
            loss = F.smooth_l1_loss(current, target)
            model.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(model.policy.parameters(), 10)
            model.policy.optimizer.step()

    trainer = _trainer_for(n, obs_dim, n_actions, tasks, net_arch)
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    data = ReplayBufferSamples(
        samples["obs"], samples["actions"], samples["next_obs"], samples["dones"],
        samples["rewards"],
    )  # fmt: skip

    def stacked() -> None:
        trainer.gradient_step(data)

    foreach = copy.deepcopy(trainer)
    defaults = foreach.policy.optimizer.defaults
    foreach.policy.optimizer = th.optim.Adam(
        foreach.q_net.stacked_parameters(),
        lr=defaults["lr"],
        betas=defaults["betas"],
        eps=defaults["eps"],
        foreach=True,
    )

    def stacked_foreach() -> None:
        foreach.gradient_step(data)

    own_step = copy.deepcopy(trainer)
    own_step.policy.optimizer_step = own_step.policy.optimizer.step  # Optimizer.step itself

    def stacked_optimizer_step() -> None:
        own_step.gradient_step(data)

    params, buffers = stack_module_state([e.q_net.q_net for e in experts])
    target_params = {k: v.detach().clone() for k, v in params.items()}
    params = {k: v.detach().clone().requires_grad_() for k, v in params.items()}
    template = copy.deepcopy(experts[0].q_net.q_net).to("meta")
    forward = vmap(lambda p, b, x: functional_call(template, (p, b), (x,)))
    optimizer = th.optim.Adam(list(params.values()), lr=1e-4, fused=True)

    def functional() -> None:
        obs, next_obs = samples["obs"], samples["next_obs"]
        with th.no_grad():
            next_a = forward(params, buffers, next_obs).argmax(dim=2, keepdim=True)
            next_q = forward(target_params, buffers, next_obs).gather(2, next_a)
            target = samples["rewards"] + (1 - samples["dones"]) * 0.99 * next_q
        current = forward(params, buffers, obs).gather(2, samples["actions"])
        losses = F.smooth_l1_loss(current, target, reduction="none").mean(dim=(1, 2))
        optimizer.zero_grad()
        losses.sum().backward()
        clip_grad_norm_per_expert(list(params.values()), 10)
        optimizer.step()

    ways: dict[str, Callable[[], None]] = {
        "separate": separate,
        "stacked": stacked,
        "stacked_foreach": stacked_foreach,
        "stacked_optimizer_step": stacked_optimizer_step,
        "functional": functional,
    }
    if ways_wanted is not None:
        ways = {name: ways[name] for name in ways_wanted}
    best = {name: float("inf") for name in ways}
    for _ in range(3):  # interleaved, best of three: load from other processes hurts all alike
        for name, step in ways.items():
            for _ in range(5):
                step()
            started = time.perf_counter()
            for _ in range(repeats):
                step()
            best[name] = min(best[name], (time.perf_counter() - started) / repeats)
    return best


class _BoxEnv(gym.Env):
    """Only spaces: (obs_dim,) observations in [-10, 10], ``n_actions`` discrete actions."""

    def __init__(self, obs_dim: int, n_actions: int) -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Discrete(n_actions)


def _trainer_for(
    n: int, obs_dim: int, n_actions: int, contexts: list[list[float]], net_arch: list[int]
) -> Any:
    """A :class:`BatchedExperts` of ``n`` experts (``net_arch``) with no env, for its update."""
    from reef_sb3.tasks import Task, TaskSet

    tasks = TaskSet("bench", [Task(f"t{i}", c) for i, c in enumerate(contexts)])
    trainer = BatchedExperts(
        "MlpPolicy", None, tasks, seed=0, buffer_size=1, policy_kwargs={"net_arch": net_arch},
        _init_setup_model=False,
    )  # fmt: skip
    env = _BoxEnv(obs_dim, n_actions)
    trainer.observation_space, trainer.action_space = env.observation_space, env.action_space
    trainer._setup_model()
    trainer.set_logger(configure(None, []))
    return trainer


def _update_row(name: str, seconds: float, reference: float) -> dict[str, Any]:
    """A row of update times [ms] (ratio: the reference's time over the trainer's)."""
    return {
        "name": name,
        "value": seconds * 1e3,
        "unit": "ms",
        "reference": reference * 1e3,
        "ratio": reference / seconds,
        "goal": None,
    }


def measure(quick: bool = False) -> list[dict[str, Any]]:
    """Old path vs new path: aggregate training steps/s per env, and one update of 20 experts.

    :param quick: shorter runs (about 25 s in all instead of about 80 s).
    :return: rows with ``name``, ``value``, ``unit``, ``reference`` (the old path's value in the
        same process), ``ratio`` (speed-up: value / reference for steps/s, reference / value
        for times) and ``goal`` (the ratio wanted, or ``None``).
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        rows = []
        for env_id, tasks, net_arch in ENVS:
            auv = env_id == "ReefAUV-v0"
            ls, steps = (200, 800) if quick else (500, 2500)
            if not auv:
                steps *= 2
            k = 2 if quick else 3  # sequential learners measured (each runs alone anyway)
            batched, n = batched_steps_per_second(env_id, tasks, net_arch, ls, steps)
            dqn = sequential_steps_per_second(DQN, env_id, tasks, net_arch, k, ls, steps)
            arch = "x".join(map(str, net_arch))
            rows.append(
                {
                    "name": f"{n} experts, {env_id} ({arch}): aggregate steps/s vs SB3 DQN",
                    "value": batched,
                    "unit": "steps/s",
                    "reference": dqn,
                    "ratio": batched / dqn,
                    "goal": STEPS_GOAL if auv else None,
                }
            )
            if auv:
                ddqn = sequential_steps_per_second(DDQN, env_id, tasks, net_arch, k, ls, steps)
                rows.append(
                    {
                        "name": f"{n} experts, {env_id} ({arch}): vs reef_sb3.DDQN learners",
                        "value": batched,
                        "unit": "steps/s",
                        "reference": ddqn,
                        "ratio": batched / ddqn,
                        "goal": None,
                    }
                )
        step = _gradient_step_seconds(repeats=50 if quick else 200)
        for name, other in (
            ("20 updates: stacked baddbmm vs 20 separate SB3-style", "separate"),
            ("20 updates: stacked baddbmm vs torch.func vmap", "functional"),
            ("20 updates: stacked, fused Adam vs foreach Adam", "stacked_foreach"),
            ("20 updates: direct fused Adam step vs optimizer.step()", "stacked_optimizer_step"),
        ):
            rows.append(_update_row(name, step["stacked"], step[other]))
        grid = _gradient_step_seconds(
            n=4,
            repeats=200 if quick else 1000,
            shape=GRID_SHAPE,
            ways_wanted=("stacked", "stacked_optimizer_step"),
        )
        rows.append(
            _update_row(
                "4 grid updates (353-32-32-3): direct fused Adam vs optimizer.step()",
                grid["stacked"],
                grid["stacked_optimizer_step"],
            )
        )
        return rows
    finally:
        th.set_num_threads(threads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    args = parser.parse_args()
    rows = measure(quick=args.quick)
    print(f"{'figure':<66} {'new':>9} {'old':>9} {'unit':<8} {'ratio':>6}  goal")
    for row in rows:
        goal = row["goal"]
        verdict = "" if goal is None else ("ok" if row["ratio"] >= goal else "BELOW GOAL")
        goal_text = "" if goal is None else f">= {goal} {verdict}"
        print(
            f"{row['name']:<66} {row['value']:>9,.1f} {row['reference']:>9,.1f} "
            f"{row['unit']:<8} {row['ratio']:>6.2f}  {goal_text}"
        )


if __name__ == "__main__":
    main()
