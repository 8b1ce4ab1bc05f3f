"""Physics of the torpedo AUV against expectations (docs/design.md, "Vehicle")."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from reef_sb3.envs import ReefAUVEnv, TorpedoParams
from reef_sb3.envs.reef_auv import MAX_VERTICAL_CURRENT

ALTITUDE = 2.0
FORWARD, RIGHT, LEFT, BACKWARD, NO_OP = range(5)


def rollout(actions, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Observations (len(actions) + 1, 43) and CG heights (len(actions),) of one episode,
    in a search area too large to fail."""
    kwargs.setdefault("failure_distance", 1e4)
    kwargs.setdefault("max_steps", 10_000)
    env = ReefAUVEnv(**kwargs)
    obs, _ = env.reset(seed=0)
    observations, heights = [obs], []
    for action in actions:
        obs, *_ = env.step(action)
        observations.append(obs)
        heights.append(env.vehicle.state()[0][2])
    env.close()
    return np.array(observations), np.array(heights)


def heading(observations: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(observations[:, 3], observations[:, 2]))


@pytest.mark.parametrize("current", [(0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (-0.35, 0.35, 0.0)])
def test_passive_vehicle_drifts_with_the_current(current):
    obs, _ = rollout([NO_OP] * 400, current=current)
    np.testing.assert_allclose(obs[-1, 4:6], current[:2], atol=0.02)
    assert np.linalg.norm(obs[10, 4:6]) > 0.05  # it is carried from the start


def test_forward_and_backward_steady_speeds():
    forward, _ = rollout([FORWARD] * 60)
    backward, _ = rollout([BACKWARD] * 60)
    v_forward = np.linalg.norm(forward[-1, 4:6])
    v_backward = np.linalg.norm(backward[-1, 4:6])
    assert 1.5 <= v_forward <= 2.0  # documented: about 1.8 m/s at 50 % thrust
    assert 0.75 < v_backward / v_forward < 0.87  # reverse thrust de-rated: documented 81 %
    assert forward[-1, 0] > 0 > backward[-1, 0]  # heading east: forward goes +x
    # A steady state: the last 10 s change the speed by under 1 %.
    assert abs(np.linalg.norm(forward[-20, 4:6]) - v_forward) < 0.01 * v_forward


@pytest.mark.parametrize("action, sense", [(RIGHT, -1.0), (LEFT, 1.0)])
def test_turns_have_the_right_sense_and_a_small_diameter(action, sense):
    obs, _ = rollout([FORWARD] * 10 + [action] * 90)
    psi = heading(obs)
    turned = psi[-1] - psi[10]
    assert sense * turned > 2 * math.pi  # more than a full circle in 45 s, right = clockwise
    circle = obs[40:, :2]  # after the transient
    diameter = (circle.max(axis=0) - circle.min(axis=0)).max()
    assert diameter < 8.5  # well under the 10 m search radius (documented: 7.8 m)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_is_kept_under_any_action_sequence(seed):
    actions = np.random.default_rng(seed).integers(0, 5, size=500)
    _, heights = rollout(actions)
    assert np.abs(heights - ALTITUDE).max() < 0.03


def test_depth_is_kept_in_a_sustained_turn_under_current():
    _, heights = rollout([RIGHT] * 500, current=(0.3, -0.4, 0.0))
    assert np.abs(heights - ALTITUDE).max() < 0.03


def test_doubling_pyb_freq_moves_a_trajectory_by_centimetres():
    actions = np.random.default_rng(3).integers(0, 5, size=50)
    coarse, _ = rollout(actions, pyb_freq=20)
    fine, _ = rollout(actions, pyb_freq=40)
    error = np.linalg.norm(coarse[:, :2] - fine[:, :2], axis=1).max()
    assert error < 0.05  # documented tolerance: 5 cm over 50 steps (measured 2.7 cm)
    assert np.linalg.norm(coarse[-1, :2]) > 5.0  # the trajectory really went somewhere


def test_integration_error_is_second_order_against_a_converged_reference():
    actions = np.random.default_rng(0).integers(0, 5, size=200)  # 100 s
    reference, _ = rollout(actions, pyb_freq=400)
    errors = {}
    for freq in (20, 40):
        positions, _ = rollout(actions, pyb_freq=freq)
        errors[freq] = np.linalg.norm(positions[-1, :2] - reference[-1, :2])
    assert errors[20] < 0.25  # documented: 4-23 cm over five such trajectories (this: 15 cm)
    assert errors[40] < errors[20] / 3  # second order: a quarter (first order: a half)
    assert np.linalg.norm(np.diff(reference[:, :2], axis=0), axis=1).sum() > 50.0  # 75 m


@pytest.mark.parametrize(
    "variant, rudder, low, high",
    [
        ({}, 45.0, 7.5, 8.1),  # ours (documented 7.8 m)
        ({"linear_damping_fade": (3, 3, 0, 0, 0, 0)}, 45.0, 9.2, 9.8),  # Fossen's damping
        ({"linear_damping_fade": (3, 3, 0, 0, 0, 0), "fin_cross_flow": 0.0}, 45.0, 16.5, 18.5),
        ({"linear_damping_fade": (3, 3, 0, 0, 0, 0), "fin_cross_flow": 0.0}, 15.0, 35.0, 40.0),
    ],
)
def test_turning_diameter_of_the_vehicle_and_of_fossens_variants(variant, rudder, low, high):
    obs, _ = rollout([FORWARD] * 10 + [RIGHT] * 400, fin_angle_deg=rudder,
                     vehicle=TorpedoParams().replace(**variant))  # fmt: skip
    rate = (heading(obs)[-1] - heading(obs)[-21]) / 10.0  # steady, the last 10 s [rad/s]
    speed = np.linalg.norm(obs[-20:, 4:6], axis=1).mean()
    assert low < 2.0 * speed / abs(rate) < high  # documented in the README's table


def roll_deg(env: ReefAUVEnv) -> float:
    return abs(math.degrees(pybullet.getEulerFromQuaternion(env.vehicle.raw_state()[1])[0]))


@pytest.mark.parametrize("action", [NO_OP, FORWARD])
def test_a_cross_current_does_not_roll_the_vehicle_at_reset(action):
    # Every physics step is a control step here, so the roll is seen at every step.
    env = ReefAUVEnv(current=(0.0, 2.0, 0.0), ctrl_freq=20, failure_distance=1e4)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[4:6], (0.0, 2.0))  # it starts moving with the water
    rolls = [roll_deg(env)]
    for _ in range(100):  # 5 s
        env.step(action)
        rolls.append(roll_deg(env))
    env.close()
    assert max(rolls) < 2.0  # at rest over ground it rolled to 49 deg (55 deg first-order)


def test_in_a_current_the_vehicle_moves_through_the_water_as_in_still_water():
    actions = np.random.default_rng(4).integers(0, 5, size=100)
    still, _ = rollout(actions)
    carried, _ = rollout(actions, current=(1.5, -2.0, 0.0))
    t = still[:, 6:7]
    np.testing.assert_allclose(carried[:, :2] - t * (1.5, -2.0), still[:, :2], atol=1e-4)
    np.testing.assert_allclose(carried[:, 2:4], still[:, 2:4], atol=1e-5)  # the same headings
    assert np.ptp(heading(still)) > 1.0  # it turned


@pytest.mark.parametrize("c_z", [MAX_VERTICAL_CURRENT, -MAX_VERTICAL_CURRENT])
def test_depth_keeping_holds_the_largest_accepted_vertical_current(c_z):
    actions = np.random.default_rng(0).integers(0, 5, size=200)  # 100 s
    _, heights = rollout(actions, current=(0.3, 0.0, c_z))
    offset = heights - ALTITUDE
    assert np.abs(offset).max() < 0.25  # documented: within 20 cm at 0.5 m/s
    assert np.ptp(offset[100:]) < 0.02  # held: no drift over the last 50 s
    assert np.sign(offset[-1]) == np.sign(c_z)  # pushed along the current, not carried off


def test_vehicle_rights_itself_after_a_roll_and_pitch_disturbance():
    env = ReefAUVEnv(failure_distance=1e4)
    env.reset(seed=0)
    body = env.vehicle.body
    tilted = pybullet.getQuaternionFromEuler((0.4, 0.2, 0.0))
    env._client.resetBasePositionAndOrientation(body, (0, 0, ALTITUDE), tilted)
    for _ in range(20):
        env.step(NO_OP)
    _, orn = env._client.getBasePositionAndOrientation(body)
    roll, pitch, _ = pybullet.getEulerFromQuaternion(orn)
    env.close()
    assert abs(roll) < 0.02 and abs(pitch) < 0.02


def test_ten_thousand_random_steps_in_a_strong_current_stay_finite():
    env = ReefAUVEnv(current=(2.0, 0.0, 0.0))
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    episodes = 0
    for action in rng.integers(0, 5, size=10_000):
        obs, reward, terminated, truncated, _ = env.step(action)
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
    env.close()
    assert episodes > 10  # the current carries it out of the search area again and again


def test_two_hundred_envs_release_their_physics_clients():
    ids = []
    for _ in range(200):
        env = ReefAUVEnv()
        env.reset(seed=0)
        env.step(FORWARD)
        ids.append(env.physics_client_id)
        env.close()
        env.close()  # idempotent
    assert all(not pybullet.isConnected(physicsClientId=cid) for cid in set(ids))
    assert env.physics_client_id == -1
