"""Physics of the torpedo AUV against expectations (SPEC section 2, issue 2)."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from reef_sb3.envs import ReefAUVEnv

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
    assert 0.5 < v_backward < v_forward  # reverse thrust is de-rated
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
    assert error < 0.12  # documented tolerance: 12 cm over 50 steps (measured 8.9 cm)
    assert np.linalg.norm(coarse[-1, :2]) > 5.0  # the trajectory really went somewhere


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
