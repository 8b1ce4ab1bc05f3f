"""Print the vehicle figures the README quotes: steady speeds, turn rate and diameter,
depth keeping, drift with a current, and the effect of doubling ``pyb_freq``.

Usage: ``python bench/auv_physics.py``. All figures are from ``ReefAUV-v0`` defaults
(50 % thrust, 45 deg rudder, 20 Hz physics, 2 Hz control) in a search area made too large
to end the episode.
"""

from __future__ import annotations

import numpy as np

from reef_sb3.envs import ReefAUVEnv

FORWARD, RIGHT, LEFT, BACKWARD, NO_OP = range(5)


def rollout(actions, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Observations (n + 1, 43) and CG heights (n,) [m] for the action sequence."""
    env = ReefAUVEnv(failure_distance=1e4, max_steps=10_000, **kwargs)
    obs, _ = env.reset(seed=0)
    observations, heights = [obs], []
    for action in actions:
        obs, *_ = env.step(action)
        observations.append(obs)
        heights.append(env.vehicle.state()[0][2])
    env.close()
    return np.array(observations), np.array(heights) - env.vehicle.altitude


def main() -> None:
    forward, _ = rollout([FORWARD] * 60)
    backward, _ = rollout([BACKWARD] * 60)
    print(f"steady speed ahead  (50 % thrust): {np.linalg.norm(forward[-1, 4:6]):.2f} m/s")
    print(f"steady speed astern (50 % thrust): {np.linalg.norm(backward[-1, 4:6]):.2f} m/s")
    turn, _ = rollout([FORWARD] * 10 + [RIGHT] * 90)
    psi = np.unwrap(np.arctan2(turn[:, 3], turn[:, 2]))
    rate = np.degrees(psi[-1] - psi[-41]) / 20.0
    diameter = (turn[40:, :2].max(axis=0) - turn[40:, :2].min(axis=0)).max()
    print(
        f"turn right: {rate:.1f} deg/s (clockwise), diameter {diameter:.1f} m, "
        f"speed {np.linalg.norm(turn[-1, 4:6]):.2f} m/s"
    )
    worst = 0.0
    for seed in range(3):
        actions = np.random.default_rng(seed).integers(0, 5, size=500)
        _, heights = rollout(actions)
        worst = max(worst, float(np.abs(heights).max()))
    print(f"depth keeping: worst |z - set point| over 3 x 500 random steps: {100 * worst:.1f} cm")
    drift, _ = rollout([NO_OP] * 400, current=(0.5, 0.0, 0.0))
    print(f"passive in a 0.5 m/s current (along the hull): {drift[-1, 4]:.3f} m/s after 200 s")
    actions = np.random.default_rng(3).integers(0, 5, size=50)
    for freq in (10, 20, 40):
        coarse, _ = rollout(actions, pyb_freq=freq)
        fine, _ = rollout(actions, pyb_freq=2 * freq)
        error = np.linalg.norm(coarse[:, :2] - fine[:, :2], axis=1).max()
        print(
            f"pyb_freq {freq} -> {2 * freq} Hz: a 50-step random trajectory moves "
            f"{100 * error:.1f} cm at most"
        )


if __name__ == "__main__":
    main()
