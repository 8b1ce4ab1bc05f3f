"""Print the vehicle figures the README quotes: steady speeds, the turn and its diameter next
to Fossen's model variants, depth keeping and the vertical currents it holds, the roll at
reset in a cross current, the drift with a current, and the integration error of each
physics rate against a converged reference, with its cost.

Usage: ``python bench/auv_physics.py [--fossen PATH]``. All figures are from ``ReefAUV-v0``
defaults (50 % thrust, 45 deg rudder, 20 Hz physics, 2 Hz control) in a search area made too
large to end the episode. ``--fossen PATH`` (the ``src`` folder of a checkout of
cybergalactic/PythonVehicleSimulator, which needs matplotlib) also runs Fossen's own
``remus100.py`` through the same turns.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import numpy as np
import pybullet

from reef_sb3.envs import ReefAUVEnv, TorpedoParams

FORWARD, RIGHT, LEFT, BACKWARD, NO_OP = range(5)
SHAFT_50 = 1525.0 * math.sqrt(0.5)  # [rpm]: 50 % of the maximum thrust, as the env commands


def make_env(**kwargs) -> ReefAUVEnv:
    """A ``ReefAUV-v0`` whose search area never ends the episode."""
    return ReefAUVEnv(failure_distance=1e5, max_steps=1_000_000, **kwargs)


def rollout(actions: Sequence[int], **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Observations (n + 1, 43) and CG heights above the set point (n,) [m]."""
    env = make_env(**kwargs)
    obs, _ = env.reset(seed=0)
    observations, heights = [obs], []
    for action in actions:
        obs, *_ = env.step(action)
        observations.append(obs)
        heights.append(env.vehicle.raw_state()[0][2] - env.vehicle.altitude)
    env.close()
    return np.array(observations, dtype=np.float64), np.array(heights)


def steady_turn(turn_steps: int = 600, **kwargs) -> dict[str, float]:
    """Steady right turn after 5 s ahead and ``turn_steps`` control steps of rudder: rate
    [deg/s], speed [m/s], diameter 2 U / |r| [m], roll [deg], and the inflow angle at the
    rudder, atan((v + x_f r) / u) [deg], that the fin model ignores (body frame, through the
    water)."""
    env = make_env(**kwargs)
    env.reset(seed=0)
    headings = []
    for action in [FORWARD] * 10 + [RIGHT] * turn_steps:
        obs, *_ = env.step(action)
        headings.append(math.atan2(obs[3], obs[2]))
    _, orn, lin, ang = env.vehicle.raw_state()
    fin_x = env.vehicle.params.fin_x
    env.close()
    rot = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
    u, v, _ = rot.T @ np.array(lin)  # no current here: through the water = over ground
    r = (rot.T @ np.array(ang))[2]
    psi = np.unwrap(headings)
    rate = (psi[-1] - psi[-21]) / 10.0  # the last 10 s [rad/s]
    speed = math.hypot(u, v)
    roll = pybullet.getEulerFromQuaternion(orn)[0]
    return {
        "rate": math.degrees(rate),
        "speed": speed,
        "diameter": 2.0 * speed / abs(rate),
        "roll": math.degrees(roll),
        "inflow": math.degrees(math.atan2(v + fin_x * r, u)),
    }


def fossen_turn(src: str, rudder_deg: float, dt: float = 0.02) -> dict[str, float]:
    """Fossen's own remus100.py (his Euler step, ``dt``), 50 % thrust (1078 rpm), 100 s
    ahead then 300 s at ``rudder_deg`` with his rudder limit raised to it: rate, speed and
    diameter as :func:`steady_turn`."""
    sys.path.insert(0, src)
    from python_vehicle_simulator.lib.gnc import attitudeEuler
    from python_vehicle_simulator.vehicles.remus100 import remus100

    vehicle = remus100()
    vehicle.deltaMax_r = math.radians(max(rudder_deg, 15.0))
    eta, nu, u_actual = np.zeros(6), np.zeros(6), np.zeros(3)
    ahead = int(100 / dt)
    for i in range(ahead + int(300 / dt)):
        rudder = math.radians(rudder_deg) if i >= ahead else 0.0
        control = np.array([rudder, 0.0, SHAFT_50])
        nu, u_actual = vehicle.dynamics(eta, nu, u_actual, control, dt)
        eta = attitudeEuler(eta, nu, dt)
    speed = math.hypot(nu[0], nu[1])
    return {"rate": math.degrees(nu[5]), "speed": speed, "diameter": 2 * speed / abs(nu[5])}


def turning_table(fossen_src: str | None) -> None:
    base = TorpedoParams()
    no_yaw_fade = base.replace(linear_damping_fade=(3.0, 3.0, 0.0, 0.0, 0.0, 0.0))
    fossen_ca = no_yaw_fade.replace(added_mass_coriolis_forces=False)
    linear = fossen_ca.replace(fin_cross_flow=0.0)
    rows = [
        ("ours: low-AR fin lift, yaw fade, Kirchhoff C_A forces", base, 45.0),
        ("ours without the yaw fade (Fossen's damping)", no_yaw_fade, 45.0),
        ("  ... and Fossen's C_A (forces zeroed)", fossen_ca, 45.0),
        ("  ... and Fossen's linear lift, taken to 45 deg", linear, 45.0),
        ("  ... and Fossen's linear lift at his 15 deg limit", linear, 15.0),
    ]
    print("\nsteady turn at 50 % thrust (diameter = 2 U / r):")
    print(f"  {'model':54s} rudder   rate     speed  diameter")
    for name, params, rudder in rows:
        t = steady_turn(vehicle=params, fin_angle_deg=rudder)
        print(
            f"  {name:54s} {rudder:4.0f} deg {-t['rate']:5.1f} deg/s {t['speed']:.2f} m/s"
            f" {t['diameter']:6.1f} m"
        )
    if fossen_src:
        for rudder in (45.0, 15.0):
            t = fossen_turn(fossen_src, rudder)
            name = f"Fossen's own remus100.py (50 Hz Euler), limit {rudder:.0f} deg"
            print(
                f"  {name:54s} {rudder:4.0f} deg {t['rate']:5.1f} deg/s {t['speed']:.2f} m/s"
                f" {t['diameter']:6.1f} m"
            )
    t = steady_turn()
    print(
        f"  ours in the turn: roll {t['roll']:.1f} deg; the inflow at the rudder is turned by "
        f"{t['inflow']:.1f} deg (v + x_f r over u), which the fins ignore"
    )


def roll_at_reset(current: Sequence[float], action: int, at_rest: bool) -> float:
    """Largest |roll| [deg] over the first 10 s after reset in ``current``, holding
    ``action``; ``at_rest`` starts at rest over ground instead of moving with the water."""
    env = make_env(current=tuple(current))
    env.reset(seed=0)
    vehicle = env.vehicle
    if at_rest:
        env._client.resetBaseVelocity(vehicle.body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        vehicle.actuators[7:13] = 0.0
    worst = 0.0
    vehicle.actuators[2:4] = env._commands[action]
    for _ in range(10 * env.pyb_freq):
        vehicle.advance(1)
        roll = pybullet.getEulerFromQuaternion(vehicle.raw_state()[1])[0]
        worst = max(worst, abs(math.degrees(roll)))
    env.close()
    return worst


def vertical_current(c_z: float, actions: Sequence[int]) -> tuple[float, float]:
    """(largest, last) height above the set point [m] over the actions in a vertical current
    ``c_z`` [m/s], set on the vehicle past the env's context check."""
    env = make_env()
    env.reset(seed=0)
    env.vehicle.set_current((0.0, 0.0, c_z))
    heights = []
    for action in actions:
        env.step(action)
        heights.append(env.vehicle.raw_state()[0][2] - env.vehicle.altitude)
    env.close()
    return float(np.abs(heights).max()), float(heights[-1])


def integration_error() -> None:
    seeds = range(5)
    reference_freq = 400
    print(
        "\nintegration error: 100 s random trajectories (200 actions, seeds 0-4), end point "
        f"and largest distance from the {reference_freq} Hz one [cm]; cost of an env step:"
    )
    trajectories = {}
    for freq in (20, 40, 50, 100, reference_freq, 2 * reference_freq):
        trajectories[freq] = [
            rollout(np.random.default_rng(s).integers(0, 5, size=200), pyb_freq=freq)[0][:, :2]
            for s in seeds
        ]
    costs = {}
    for freq in (20, 40, 50, 100):
        env = make_env(pyb_freq=freq)
        env.reset(seed=0)
        actions = np.random.default_rng(0).integers(0, 5, size=2000).tolist()
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        costs[freq] = (time.perf_counter() - start) / len(actions) * 1e6
        env.close()
    ref = trajectories[reference_freq]
    path = np.mean([np.linalg.norm(np.diff(t, axis=0), axis=1).sum() for t in ref])
    for freq in (20, 40, 50, 100, 2 * reference_freq):
        gaps = [np.linalg.norm(a - b, axis=1) for a, b in zip(trajectories[freq], ref, strict=True)]
        ends = ", ".join(f"{100 * g[-1]:.1f}" for g in gaps)
        worst = max(100 * g.max() for g in gaps)
        cost = (
            f"{costs[freq]:5.0f} us/step ({costs[freq] / costs[20]:.2f}x)" if freq in costs else ""
        )
        print(f"  {freq:4d} Hz: ends {ends}; at most {worst:5.1f}   {cost}")
    print(f"  (mean path length {path:.0f} m)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fossen", metavar="PATH", help="PythonVehicleSimulator's src folder")
    args = parser.parse_args()

    forward, _ = rollout([FORWARD] * 60)
    backward, _ = rollout([BACKWARD] * 60)
    ahead, astern = np.linalg.norm(forward[-1, 4:6]), np.linalg.norm(backward[-1, 4:6])
    print(f"steady speed ahead  (50 % thrust): {ahead:.2f} m/s")
    print(f"steady speed astern (50 % thrust): {astern:.2f} m/s ({100 * astern / ahead:.0f} %)")
    turn, _ = rollout([FORWARD] * 10 + [RIGHT] * 90)
    circle = turn[40:, :2]
    print(
        "turn right, 45 s: diameter of the track "
        f"{(circle.max(axis=0) - circle.min(axis=0)).max():.1f} m"
    )
    turning_table(args.fossen)

    worst = 0.0
    for seed in range(3):
        _, heights = rollout(np.random.default_rng(seed).integers(0, 5, size=500))
        worst = max(worst, float(np.abs(heights).max()))
    print(f"\ndepth keeping: worst |z - set point| over 3 x 500 random steps: {100 * worst:.1f} cm")
    print("vertical current c_z, 100 s (no-op / random actions): largest and last height off")
    random_actions = np.random.default_rng(0).integers(0, 5, size=200)
    for c_z in (0.3, 0.5, 0.55, 0.6, 2.0):
        idle = vertical_current(c_z, [NO_OP] * 200)
        moving = vertical_current(c_z, random_actions)
        print(
            f"  {c_z:4.2f} m/s: {idle[0]:7.2f} / {idle[1]:7.2f} m   {moving[0]:7.2f} / "
            f"{moving[1]:7.2f} m"
        )

    print("roll at reset, largest over the first 10 s, cross current (no-op / turning right):")
    for speed in (0.0, 0.5, 2.0, 5.0):
        current = (0.0, speed, 0.0)
        moving = [roll_at_reset(current, a, False) for a in (NO_OP, RIGHT)]
        at_rest = [roll_at_reset(current, a, True) for a in (NO_OP, RIGHT)]
        print(
            f"  {speed:.1f} m/s: moving with the water {moving[0]:.2f} / {moving[1]:.2f} deg;"
            f" at rest over ground {at_rest[0]:.1f} / {at_rest[1]:.1f} deg"
        )
    drift, _ = rollout([NO_OP] * 400, current=(0.5, 0.0, 0.0))
    print(f"passive in a 0.5 m/s current (along the hull): {drift[-1, 4]:.3f} m/s after 200 s")

    integration_error()
    actions = np.random.default_rng(3).integers(0, 5, size=50)
    coarse, _ = rollout(actions, pyb_freq=20)
    fine, _ = rollout(actions, pyb_freq=40)
    error = np.linalg.norm(coarse[:, :2] - fine[:, :2], axis=1).max()
    print(f"pyb_freq 20 -> 40 Hz: a 50-step random trajectory moves {100 * error:.1f} cm at most")


if __name__ == "__main__":
    main()
