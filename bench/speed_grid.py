"""Speed of the batched grid env, as ratios measured in the same process.

``ReefGridVecEnv`` (N grids in numpy arrays, one compiled call per step), monitored and
context-wrapped as the training and evaluation code builds it
(:func:`reef_sb3.vec_env.make_batched_vec_env`), against what that code built before: N
``Monitor(ContextObservation(gym.make("ReefGrid-*")))`` in SB3's ``DummyVecEnv``. Both play
the same episodes (``tests/test_grid_vec_env.py``). Sizes: N = 1 (cDDQN's training env), N = 4
(the MoE's four experts) and N = 150 (one evaluation: 6 tasks x 25 episodes), on the fixed and
the random layout, random actions (mostly forward, so episodes end and resets count).

The two variants run in turns and each figure is the best of its repeats, so load from other
processes hurts both sides alike.

Usage: ``python bench/speed_grid.py [--quick]``; ``measure(quick)`` returns the rows for
``bench/pipeline_speed.py``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.vec_env import make_batched_vec_env
from reef_sb3.wrappers import ContextObservation

TASKS = "reef_grid/train"
SIZES = (1, 4, 150)


def _steps_per_second(venv: VecEnv, steps: int) -> Callable[[], float]:
    """Env steps per second of ``venv`` (all sub-envs) under mostly-forward random actions."""
    rng = np.random.default_rng(0)
    actions = np.where(
        rng.random((steps, venv.num_envs)) < 0.6, 2, rng.integers(0, 2, (steps, venv.num_envs))
    )
    venv.reset()

    def run() -> float:
        start = time.perf_counter()
        for a in actions:
            venv.step(a)
        return steps * venv.num_envs / (time.perf_counter() - start)

    return run


def measure(quick: bool = False) -> list[dict[str, Any]]:
    """Rows ``name, value, unit, reference, ratio`` for each layout and size."""
    repeats = 2 if quick else 5
    rows: list[dict[str, Any]] = []
    for env_id in ("ReefGrid-Fixed-v0", "ReefGrid-Random-v0"):
        for n in SIZES:
            steps = max(200, (2000 if quick else 10000) // n)
            single = make_vec_env(
                env_id, n_envs=n, seed=0, env_kwargs={"tasks": TASKS},
                wrapper_class=ContextObservation,
            )  # fmt: skip
            batched = make_batched_vec_env(env_id, n, TASKS, seed=0)
            runs = {
                "single": _steps_per_second(single, steps),
                "batched": _steps_per_second(batched, steps),
            }
            best = dict.fromkeys(runs, 0.0)
            for _ in range(repeats):
                for name, run in runs.items():
                    best[name] = max(best[name], run())
            rows.append(
                {
                    "name": f"{env_id} ReefGridVecEnv N={n}",
                    "value": best["batched"],
                    "unit": "steps/s",
                    "reference": f"DummyVecEnv of {n} single envs: {best['single']:,.0f} steps/s",
                    "ratio": best["batched"] / best["single"],
                }
            )
            single.close()
            batched.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from pipeline_speed import print_rows

    print_rows("Batched grid env", measure(args.quick))


if __name__ == "__main__":
    main()
