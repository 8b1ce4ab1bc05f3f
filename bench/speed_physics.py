"""Speed of the AUV physics, single and batched, as ratios measured in the same process.

* ``ReefAUV-v0``: one ``step`` (random actions, resets included) against its PyBullet floor,
  the bare calls of its ten physics steps on one body (``getBasePositionAndOrientation``,
  ``getBaseVelocity``, ``applyExternalForce``, ``applyExternalTorque``, ``stepSimulation``).
  Goal: <= 2.5x.
* ``ReefAUVVecEnv`` at N = 20: env steps per second against 20 ``ReefAUV-v0`` in SB3's
  ``DummyVecEnv`` (``make_vec_env("ReefAUV-v0", 20)``, with its ``Monitor``). Goal: >= 3x.
  The default engine (``"numba"``: PyBullet's rigid-body step reproduced in a compiled
  kernel) and ``engine="pybullet"`` (20 bodies in one PyBullet world), each also against the
  PyBullet floor of 20 bodies in one world (the bare calls above, per body).
* ``ReefAUVVecEnv`` at N = 100 and N = 500: env steps per second against N = 20's.

The variants of a figure run in turns and each figure is the best of its repeats, so load
from other processes hurts both sides alike.

Usage: ``python bench/speed_physics.py [--quick]``; ``measure(quick)`` returns the rows
(``name``, ``value``, ``unit``, ``reference``, ``ratio``, ``goal``) for
``bench/pipeline_speed.py``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pybullet
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.envs import ReefAUVEnv, ReefAUVVecEnv

SINGLE_GOAL = 2.5
BATCHED_GOAL = 3.0
TASKS = "reef_auv/train"


def _best(runs: dict[str, Callable[[], float]], repeats: int) -> dict[str, float]:
    """Run each timing function ``repeats`` times, in turns; the best (smallest) of each."""
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(repeats):
        for name, run in runs.items():
            best[name] = min(best[name], run())
    return best


def _floor(client_id: int, bodies: list[int], substeps: int, steps: int) -> Callable[[], float]:
    """Seconds per control step of the bare PyBullet calls of ``substeps`` physics steps on
    ``bodies`` in one world (constant loads)."""
    get_pose = pybullet.getBasePositionAndOrientation
    get_velocity = pybullet.getBaseVelocity
    apply_force = pybullet.applyExternalForce
    apply_torque = pybullet.applyExternalTorque
    step = pybullet.stepSimulation
    world = pybullet.WORLD_FRAME
    force, torque = (1.0, 0.0, 0.0), (0.0, 0.0, 0.1)

    def run() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            for _ in range(substeps):
                for body in bodies:
                    pos, _ = get_pose(body, client_id)
                    get_velocity(body, client_id)
                    apply_force(body, -1, force, pos, world, client_id)
                    apply_torque(body, -1, torque, world, client_id)
                step(client_id)
        return (time.perf_counter() - start) / steps

    return run


def _single_step(env: ReefAUVEnv, steps: int) -> Callable[[], float]:
    """Seconds per ``env.step`` under random actions (resets included)."""
    actions = np.random.default_rng(0).integers(0, 5, size=steps).tolist()

    def run() -> float:
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return (time.perf_counter() - start) / steps

    return run


def _vec_step(venv: VecEnv, steps: int) -> Callable[[], float]:
    """Seconds per env step (one sub-env's step) of ``venv`` under random actions."""
    actions = np.random.default_rng(0).integers(0, 5, size=(steps, venv.num_envs))

    def run() -> float:
        start = time.perf_counter()
        for action in actions:
            venv.step(action)
        return (time.perf_counter() - start) / (steps * venv.num_envs)

    return run


def measure(quick: bool = False) -> list[dict[str, Any]]:
    """The figures as rows: ``name``, ``value``, ``unit``, ``reference``, ``ratio``, ``goal``."""
    repeats = 3 if quick else 5
    scale = 1 if quick else 4
    rows: list[dict[str, Any]] = []

    # --- the single env against its PyBullet floor ---------------------------------------
    env = ReefAUVEnv(tasks=TASKS)
    env.reset(seed=0)
    floor_env = ReefAUVEnv()  # its own world: the env's bodies move on undisturbed
    floor_env.reset(seed=0)
    single = _best(
        {
            "env": _single_step(env, 500 * scale),
            "floor": _floor(
                floor_env.physics_client_id, [floor_env.vehicle.body], env.substeps, 500 * scale
            ),
        },
        repeats,
    )
    env.close()
    floor_env.close()
    ratio = single["env"] / single["floor"]
    rows.append({
        "name": "ReefAUV-v0 step",
        "value": single["env"] * 1e6, "unit": "us",
        "reference": f"PyBullet floor {single['floor'] * 1e6:.1f} us (10 physics steps, 1 body)",
        "ratio": ratio, "goal": f"<= {SINGLE_GOAL} ({'ok' if ratio <= SINGLE_GOAL else 'MISSED'})",
    })  # fmt: skip

    # --- N = 20 batched against 20 single envs in a DummyVecEnv ----------------------------
    n = 20
    dummy = make_vec_env("ReefAUV-v0", n, seed=0, env_kwargs={"tasks": TASKS})
    dummy.reset()
    batched = ReefAUVVecEnv(n, tasks=TASKS, seed=0)
    batched.reset()
    in_world = ReefAUVVecEnv(n, tasks=TASKS, seed=0, engine="pybullet")
    in_world.reset()
    floor_fleet = ReefAUVVecEnv(n, engine="pybullet")
    floor_fleet.reset()
    vec = _best(
        {
            "batched": _vec_step(batched, 50 * scale),
            "in_world": _vec_step(in_world, 50 * scale),
            "dummy": _vec_step(dummy, 50 * scale),
            "floor": _floor(
                floor_fleet.physics_client_id, floor_fleet.fleet.bodies, floor_fleet.substeps,
                50 * scale,
            ),
        },
        repeats,
    )  # fmt: skip
    floor_fleet.close()
    in_world.close()
    dummy.close()
    vec["floor"] /= n
    for key, label in (("batched", ""), ("in_world", " (pybullet)")):
        ratio = vec["dummy"] / vec[key]
        rows.append({
            "name": f"ReefAUVVecEnv{label} N={n} env steps/s",
            "value": 1.0 / vec[key], "unit": "steps/s",
            "reference": f"DummyVecEnv of {n} ReefAUV-v0: {1.0 / vec['dummy']:,.0f} steps/s",
            "ratio": ratio,
            "goal": f">= {BATCHED_GOAL} ({'ok' if ratio >= BATCHED_GOAL else 'MISSED'})"
            if key == "batched" else "",
        })  # fmt: skip
    for key, label in (("batched", ""), ("in_world", " (pybullet)")):
        rows.append({
            "name": f"ReefAUVVecEnv{label} N={n} step per env",
            "value": vec[key] * 1e6, "unit": "us",
            "reference": f"PyBullet floor {vec['floor'] * 1e6:.1f} us per env "
            f"({n} bodies, 1 world)",
            "ratio": vec[key] / vec["floor"], "goal": "",
        })  # fmt: skip

    # --- large N against N = 20 ---------------------------------------------------------------
    for big in (100, 500):
        large = ReefAUVVecEnv(big, tasks=TASKS, seed=0)
        large.reset()
        steps = max(4, (1000 * scale) // big)
        times = _best({"large": _vec_step(large, steps), "n20": _vec_step(batched, 50 * scale)},
                      repeats)  # fmt: skip
        large.close()
        rows.append({
            "name": f"ReefAUVVecEnv N={big} env steps/s",
            "value": 1.0 / times["large"], "unit": "steps/s",
            "reference": f"N={n}: {1.0 / times['n20']:,.0f} steps/s",
            "ratio": times["n20"] / times["large"], "goal": "",
        })  # fmt: skip
    batched.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args()
    rows = measure(quick=args.quick)
    print(f"{'figure':<36} {'value':>10} {'unit':<8} {'ratio':>6}  goal | reference")
    for row in rows:
        tail = " | ".join(x for x in (row["goal"], row["reference"]) if x)
        print(
            f"{row['name']:<36} {row['value']:>10,.1f} {row['unit']:<8} {row['ratio']:6.2f}  {tail}"
        )


if __name__ == "__main__":
    main()
