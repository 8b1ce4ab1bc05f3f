"""Environment throughput under random actions, as ratios against reference envs measured in
the same process.

* ``ReefAUV-v0`` against Gymnasium's ``CartPole-v1`` (goal: ratio >= 0.15);
* ``ReefGrid-Random-v0`` against Minigrid's ``MiniGrid-Empty-8x8-v0`` (goal: ratio >= 1.0).

Usage: ``python bench/env_speed.py [--steps N] [--repeats K]`` (or ``make bench``).
Each figure is the best of ``--repeats`` timed runs of ``--steps`` steps (resets included).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import reef_sb3  # noqa: F401  (registers the envs)

PAIRS: tuple[tuple[str, str, float], ...] = (
    ("ReefAUV-v0", "CartPole-v1", 0.15),
    ("ReefGrid-Random-v0", "MiniGrid-Empty-8x8-v0", 1.0),
)


def steps_per_second(env_id: str, steps: int, repeats: int, seed: int = 0) -> float:
    """Best-of-``repeats`` steps/s of ``gym.make(env_id)`` under uniformly random actions."""
    if env_id.startswith("MiniGrid"):
        import minigrid  # noqa: F401  (registers MiniGrid-* ids)
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.action_space.n, size=steps)
    env.reset(seed=seed)
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'env':<22} {'steps/s':>10}   {'reference':<22} {'steps/s':>10}   ratio  goal")
    for env_id, reference, goal in PAIRS:
        ours = steps_per_second(env_id, args.steps, args.repeats)
        ref = steps_per_second(reference, args.steps, args.repeats)
        ratio = ours / ref
        verdict = "ok" if ratio >= goal else "BELOW GOAL"
        print(
            f"{env_id:<22} {ours:>10.0f}   {reference:<22} {ref:>10.0f}   {ratio:5.2f}  "
            f">= {goal} {verdict}"
        )
        if env_id == "ReefAUV-v0":
            real_time = ours / 2.0  # the AUV acts at 2 Hz: each step is 0.5 s simulated
            print(f"{'':<22} ReefAUV-v0 runs {real_time:,.0f}x real time")


if __name__ == "__main__":
    main()
