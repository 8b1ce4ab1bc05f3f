"""Training speed of ``reef_sb3.DDQN`` against SB3's ``DQN``, measured in the same process.

For each env, both learners get the same settings (the zoo's cDDQN hyperparameters: batch 64,
``train_freq`` 4, one gradient step per rollout, ``learning_starts`` 1000), one env as users
call it (``DDQN("MlpPolicy", env)``), one torch thread:

* ``ReefGrid-Fixed-v0`` context-wrapped (``reef_grid/train``), a 2 × 32 MLP;
* ``ReefAUV-v0`` context-wrapped (``reef_auv/train``), a 2 × 128 MLP.

Figures: training env steps per second after ``learning_starts`` (rollouts and updates, the
update-to-data ratio 1/4 for both), the time of one gradient step (``train(k, 64)`` on a
filled buffer, divided by ``k``) and of one greedy action (``predict(obs,
deterministic=True)``). Goal: DDQN ≥ 2× DQN in steps/s on both envs. Runs of the two learners
alternate and each figure is the best of its repeats, so load from other processes hurts both
alike.

Usage: ``python bench/speed_learner.py [--quick]``; ``measure(quick)`` returns the rows
(``name``, ``value``, ``unit``, ``reference``, ``ratio``, ``goal``) for ``bench/pipeline_speed.py``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import DDQN, ContextObservation

ENVS: tuple[tuple[str, str, list[int]], ...] = (
    ("ReefGrid-Fixed-v0", "reef_grid/train", [32, 32]),
    ("ReefAUV-v0", "reef_auv/train", [128, 128]),
)
LEARNING_STARTS = 1000
STEPS_GOAL = 2.0


def make_env(env_id: str, tasks: str) -> gym.Env:
    """The context-wrapped multi-task env that cDDQN trains on."""
    return ContextObservation(gym.make(env_id, tasks=tasks))


def make_model(
    algo: type[DQN], env_id: str, tasks: str, net_arch: list[int], total: int, seed: int = 0
) -> DQN:
    """``algo("MlpPolicy", env)`` with the zoo's cDDQN settings, on CPU."""
    return algo(
        "MlpPolicy",
        make_env(env_id, tasks),
        learning_rate=3e-4,
        buffer_size=max(total, 10_000),
        learning_starts=LEARNING_STARTS,
        batch_size=64,
        train_freq=4,
        target_update_interval=1000,
        exploration_fraction=0.1,
        exploration_final_eps=0.1,
        policy_kwargs={"net_arch": net_arch},
        seed=seed,
        device="cpu",
    )


class _Clock(BaseCallback):
    """Notes the time when ``num_timesteps`` reaches ``start``."""

    def __init__(self, start: int) -> None:
        super().__init__()
        self.start = start
        self.started_at: float | None = None

    def _on_step(self) -> bool:
        if self.started_at is None and self.num_timesteps >= self.start:
            self.started_at = time.perf_counter()
        return True


def training_steps_per_second(
    algo: type[DQN], env_id: str, tasks: str, net_arch: list[int], steps: int
) -> float:
    """Env steps/s of ``algo.learn`` over the ``steps`` steps after ``learning_starts``."""
    total = LEARNING_STARTS + steps
    model = make_model(algo, env_id, tasks, net_arch, total)
    clock = _Clock(LEARNING_STARTS)
    model.learn(total, callback=clock)
    elapsed = time.perf_counter() - clock.started_at  # type: ignore[operator]
    model.env.close()  # type: ignore[union-attr]
    return (model.num_timesteps - LEARNING_STARTS) / elapsed


def gradient_step_seconds(
    algo: type[DQN], env_id: str, tasks: str, net_arch: list[int], steps: int
) -> float:
    """Seconds per gradient step of ``model.train(steps, 64)`` on a buffer of 2000 transitions."""
    model = make_model(algo, env_id, tasks, net_arch, 10_000)
    model.set_logger(configure(None, []))
    env = model.env
    obs = env.reset()  # type: ignore[union-attr]
    rng = np.random.default_rng(0)
    for _ in range(2000):
        action = rng.integers(model.action_space.n, size=1)  # type: ignore[attr-defined]
        next_obs, reward, done, info = env.step(action)  # type: ignore[union-attr]
        model.replay_buffer.add(obs, next_obs, action, reward, done, info)  # type: ignore[union-attr]
        obs = next_obs
    model.train(gradient_steps=50, batch_size=64)  # warm-up
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=64)
    elapsed = time.perf_counter() - start
    env.close()  # type: ignore[union-attr]
    return elapsed / steps


def greedy_action_seconds(
    algo: type[DQN], env_id: str, tasks: str, net_arch: list[int], calls: int
) -> float:
    """Seconds per ``model.predict(obs, deterministic=True)`` of one (vectorised) observation."""
    model = make_model(algo, env_id, tasks, net_arch, 10_000)
    obs = model.env.reset()  # type: ignore[union-attr]
    for _ in range(100):
        model.predict(obs, deterministic=True)
    start = time.perf_counter()
    for _ in range(calls):
        model.predict(obs, deterministic=True)
    elapsed = time.perf_counter() - start
    model.env.close()  # type: ignore[union-attr]
    return elapsed / calls


def measure(quick: bool = False) -> list[dict[str, Any]]:
    """SB3 ``DQN`` vs ``DDQN`` per env: training steps/s, and the time of one gradient step and
    of one greedy action.

    :param quick: fewer steps and repeats (about 10 s in all instead of about a minute).
    :return: rows with ``name``, ``value`` (DDQN's), ``unit``, ``reference`` (SB3 ``DQN``'s
        value in the same process, as text), ``ratio`` (the speed-up: value / reference for
        steps/s, reference / value for times) and ``goal`` (text; empty where there is none).
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        repeats = 1 if quick else 3
        rows = []
        for env_id, tasks, net_arch in ENVS:
            grid = env_id.startswith("ReefGrid")
            steps = (3000 if grid else 1500) if quick else (12_000 if grid else 5000)
            grad_steps, calls = (300, 2000) if quick else (1000, 10_000)
            sps = {DQN: 0.0, DDQN: 0.0}
            step_s = {DQN: float("inf"), DDQN: float("inf")}
            act_s = {DQN: float("inf"), DDQN: float("inf")}
            for _ in range(repeats):  # alternate the two learners; keep each one's best
                for algo in (DQN, DDQN):
                    sps[algo] = max(
                        sps[algo], training_steps_per_second(algo, env_id, tasks, net_arch, steps)
                    )
                    step_s[algo] = min(
                        step_s[algo],
                        gradient_step_seconds(algo, env_id, tasks, net_arch, grad_steps),
                    )
                    act_s[algo] = min(
                        act_s[algo], greedy_action_seconds(algo, env_id, tasks, net_arch, calls)
                    )
            arch = "x".join(map(str, net_arch))
            ratio = sps[DDQN] / sps[DQN]
            rows.append(
                {
                    "name": f"DDQN training, {env_id} ({arch}), 1 env",
                    "value": sps[DDQN],
                    "unit": "steps/s",
                    "reference": f"SB3 DQN {sps[DQN]:,.0f} steps/s",
                    "ratio": ratio,
                    "goal": f">= {STEPS_GOAL:g}x ({'met' if ratio >= STEPS_GOAL else 'NOT met'})",
                }
            )
            rows.append(
                {
                    "name": f"DDQN gradient step, batch 64 ({arch})",
                    "value": step_s[DDQN] * 1e6,
                    "unit": "us",
                    "reference": f"SB3 DQN {step_s[DQN] * 1e6:,.0f} us",
                    "ratio": step_s[DQN] / step_s[DDQN],
                    "goal": "",
                }
            )
            rows.append(
                {
                    "name": f"DDQN greedy action, 1 observation ({arch})",
                    "value": act_s[DDQN] * 1e6,
                    "unit": "us",
                    "reference": f"SB3 DQN {act_s[DQN] * 1e6:,.1f} us",
                    "ratio": act_s[DQN] / act_s[DDQN],
                    "goal": "",
                }
            )
        return rows
    finally:
        th.set_num_threads(threads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args()
    print(f"{'figure':<48} {'DDQN':>10} {'unit':<8} {'ratio':>6}  reference; goal")
    for row in measure(quick=args.quick):
        tail = "; ".join(x for x in (row["reference"], row["goal"]) if x)
        figure = f"{row['name']:<48} {row['value']:>10,.1f} {row['unit']:<8}"
        print(f"{figure} {row['ratio']:>6.2f}  {tail}")


if __name__ == "__main__":
    main()
