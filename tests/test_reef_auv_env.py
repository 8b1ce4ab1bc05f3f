"""Gymnasium API, rewards, termination, determinism and input checks of ``ReefAUV-v0``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import ReefAUVVecEnv
from reef_sb3.envs import ReefAUVEnv
from reef_sb3.envs.reef_auv import MAX_CURRENT, MAX_VERTICAL_CURRENT
from reef_sb3.tasks import CurrentSampler, Task, TaskSet, task_set

FORWARD, RIGHT, LEFT, BACKWARD, NO_OP = range(5)
RED_ONLY = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_and_sb3_check_env_pass(render_mode):
    env = gym.make("ReefAUV-v0", render_mode=render_mode)
    gym_check_env(env.unwrapped, skip_render_check=render_mode is None)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_observation_has_43_documented_entries():
    env = gym.make("ReefAUV-v0")
    obs, info = env.reset(seed=0)
    assert obs.shape == (43,) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[:7], [0, 0, 1, 0, 0, 0, 0])  # at start, heading east
    np.testing.assert_array_equal(obs[7:11], [1, 1, 1, 1])  # nothing found yet
    assert set(info) >= {"found", "is_success", "failure_reason", "distance_from_start"}
    env.close()


def test_normalized_observation_is_the_raw_one_in_units_of_order_one():
    kwargs = {"context": (0.5, 0.0, 0.0, 1, 0, 0, 0), "organisms_per_type": 40, "max_steps": 120}
    raw, scaled = ReefAUVEnv(**kwargs), ReefAUVEnv(normalize_observation=True, **kwargs)
    rng = np.random.default_rng(3)
    obs_r, _ = raw.reset(seed=5)
    obs_s, _ = scaled.reset(seed=5)
    largest = np.zeros(43)
    for _ in range(400):
        action = int(rng.integers(5))
        obs_r, rew_r, term_r, trunc_r, _ = raw.step(action)
        obs_s, rew_s, term_s, trunc_s, _ = scaled.step(action)
        # x / 10 m, v / 2 m/s, t / 60 s, counts / 40 organisms; the dynamics untouched
        scale = np.array([0.1, 0.1, 1, 1, 0.5, 0.5, 1 / 60] + [1] * 4 + [1 / 40] * 32)
        np.testing.assert_allclose(obs_s, obs_r * scale, rtol=1e-6, atol=1e-7)
        assert (rew_s, term_s, trunc_s) == (rew_r, term_r, trunc_r)
        assert scaled.observation_space.contains(obs_s)
        largest = np.maximum(largest, np.abs(obs_s))
        if term_r or trunc_r:
            raw.reset()
            scaled.reset()
    assert largest.max() <= 1.5 and largest[0] > 0.5 and largest[4] > 0.2  # order one, not raw
    raw.close()
    scaled.close()


def small_env(context=RED_ONLY, counts=(2, 1, 1, 1), **kwargs) -> ReefAUVEnv:
    """An env whose organisms are placed by hand after ``reset`` (far away by default)."""
    env = ReefAUVEnv(context=context, organisms_per_type=counts, **kwargs)
    env.reset(seed=0)
    env.organisms.place(np.full((sum(counts), 2), 50.0))
    return env


def test_new_organism_of_interest_pays_its_share_once():
    env = small_env()
    positions = env.organisms.positions.copy()
    positions[0] = (1.0, 0.5)  # a red one ahead and to the left
    env.organisms.place(positions)
    obs, reward, terminated, _, info = env.step(NO_OP)
    assert reward == pytest.approx(1.0 / 1.0 * 1.0 - 0.1)
    assert not terminated and info["found"]["red"] == 1
    red, front_left = 0, 1
    assert obs[11 + 4 * red + front_left] == 1 and obs[27 + 4 * red + front_left] == 1
    assert obs[7] == pytest.approx(0.5)  # half the reds remain
    obs, reward, *_ = env.step(NO_OP)  # still in range, no longer new
    assert reward == pytest.approx(-0.1)
    assert obs[11 + front_left] == 1 and obs[27 + front_left] == 0
    env.close()


def test_reward_is_normalised_by_the_number_of_types_of_interest():
    env = small_env(context=(0, 0, 0, 1, 1, 0, 0))
    positions = env.organisms.positions.copy()
    positions[0] = (-1.0, -0.5)  # red, back right
    env.organisms.place(positions)
    obs, reward, *_ = env.step(NO_OP)
    assert reward == pytest.approx(1 / 2 - 0.1)
    assert obs[11 + 2] == 1  # red, back-right quadrant
    env.close()


def test_organism_not_of_interest_pays_nothing():
    env = small_env()
    positions = env.organisms.positions.copy()
    positions[2] = (0.5, 0.0)  # the blue one
    env.organisms.place(positions)
    obs, reward, terminated, _, info = env.step(NO_OP)
    assert reward == pytest.approx(-0.1) and not terminated
    assert info["found"]["blue"] == 1 and info["found_of_interest"] == 0
    assert obs[8] == 0.0  # no blue one remains
    env.close()


def test_finding_every_organism_of_interest_pays_success_and_terminates():
    env = small_env()
    positions = env.organisms.positions.copy()
    positions[0:2] = [(0.5, 0.0), (0.0, 0.5)]
    env.organisms.place(positions)
    _, reward, terminated, truncated, info = env.step(NO_OP)
    assert reward == 1000.0 and terminated and not truncated
    assert info["is_success"] and info["failure_reason"] == ""
    env.close()


def test_leaving_the_search_disc_fails_and_terminates():
    env = small_env(failure_distance=1.5)
    rewards, infos = [], []
    for _ in range(10):
        _, reward, terminated, _, info = env.step(FORWARD)
        rewards.append(reward)
        infos.append(info)
        if terminated:
            break
    assert terminated and rewards[-1] == -1000.0
    assert all(r == pytest.approx(-0.1) for r in rewards[:-1])
    assert infos[-1]["failure_reason"] == "left_search_area"
    assert infos[-1]["distance_from_start"] >= 1.5 and not infos[-1]["is_success"]
    env.close()


def test_episode_is_truncated_after_max_steps():
    env = small_env(max_steps=7)
    flags = [env.step(NO_OP)[2:4] for _ in range(7)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])
    env.close()


def trajectory(seed: int, actions) -> np.ndarray:
    env = gym.make("ReefAUV-v0")
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(action)
        out.append(obs)
        if terminated or truncated:
            break
    env.close()
    return np.array(out)


def test_same_seed_and_actions_give_identical_observations_different_seeds_differ():
    actions = [FORWARD] * 4 + [LEFT] * 6 + [FORWARD] * 6 + [RIGHT] * 4
    first, again, other = trajectory(1, actions), trajectory(1, actions), trajectory(2, actions)
    np.testing.assert_array_equal(first, again)
    assert first.shape != other.shape or not np.array_equal(first, other)
    assert first[:, 11:].sum() > 0  # the detector saw something: the seed matters


def test_organisms_are_drawn_inside_their_areas():
    env = ReefAUVEnv()
    env.reset(seed=5)
    field = env.organisms
    distance = np.linalg.norm(field.positions - field.area_centres[field.types], axis=1)
    assert distance.max() <= 3.0 and len(field.positions) == 500
    assert np.bincount(field.types).tolist() == [125] * 4
    env.close()


def test_reset_option_changes_the_context_and_the_current():
    env = ReefAUVEnv()
    env.reset(seed=0, options={"context": (0.0, 0.5, 0.0, 0, 1, 0, 0)})
    np.testing.assert_array_equal(env.context, np.float32([0, 0.5, 0, 0, 1, 0, 0]))
    assert env.vehicle.current == (0.0, 0.5, 0.0)
    env.reset()  # the context persists
    assert env.context[1] == np.float32(0.5)
    task = task_set("reef_auv/test")[0]
    _, info = env.reset(options={"context": task})
    np.testing.assert_array_equal(env.context, task.context)
    assert info["task"] == task.name
    env.close()


@pytest.mark.parametrize(
    "context, message",
    [
        ((0, 0, 0, 1, 0, 0), "length 7"),
        ((0, 0, np.nan, 1, 0, 0, 0), "non-finite"),
        ((np.inf, 0, 0, 1, 0, 0, 0), "non-finite"),
        ((0, 0, 0, 0, 0, 0, 0), "no organism type of interest"),
        ((0, 0, 0, 0.5, 0, 0, 0), "0 or 1"),
        ((9.0, 0, 0, 1, 0, 0, 0), "exceeds"),
        ((0, -5.5, 0, 1, 0, 0, 0), "exceeds"),
        ((0, 0, 0.6, 1, 0, 0, 0), r"vertical current c_z = 0.6 m/s exceeds \+-0.5 m/s"),
        ((0, 0, -2.0, 1, 0, 0, 0), "depth keeping holds"),
    ],
)
def test_bad_contexts_are_rejected_with_a_clear_error(context, message):
    with pytest.raises(ValueError, match=message):
        ReefAUVEnv(context=context)
    env = ReefAUVEnv()
    with pytest.raises(ValueError, match=message):
        env.reset(options={"context": context})
    env.close()


def test_the_context_space_bounds_the_currents_as_the_checks_do():
    env = ReefAUVEnv()
    high = (MAX_CURRENT, MAX_CURRENT, MAX_VERTICAL_CURRENT, 1, 1, 1, 1)
    np.testing.assert_array_equal(env.context_space.high, np.float32(high))
    np.testing.assert_array_equal(env.context_space.low[:3], np.float32(high[:3]) * -1)
    ReefAUVEnv(context=(0, 0, MAX_VERTICAL_CURRENT, 1, 0, 0, 0)).close()  # the limit holds
    env.close()


class UpwellingSampler:
    """A task sampler whose draws carry a vertical current the vehicle cannot hold."""

    def sample(self, rng: np.random.Generator) -> Task:
        return Task("upwelling/red", (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0))


def test_bad_vertical_currents_in_task_sets_and_samplers_are_rejected():
    bad = TaskSet("bad", [Task("none/red", RED_ONLY), Task("up/red", (0, 0, 0.8, 1, 0, 0, 0))])
    for make in (lambda: ReefAUVEnv(tasks=bad), lambda: ReefAUVVecEnv(2, tasks=bad)):
        with pytest.raises(ValueError, match=r"task 'up/red'.*vertical current"):
            make()  # at construction, before any episode draws it
    with pytest.raises(ValueError, match=r"task 'up/red'.*vertical current"):
        ReefAUVEnv(tasks={"none/red": RED_ONLY, "up/red": (0, 0, 0.8, 1, 0, 0, 0)})
    with pytest.raises(ValueError, match=r"tasks\[1\].*vertical current"):
        ReefAUVVecEnv(2, tasks=[RED_ONLY, (0, 0, -0.8, 1, 0, 0, 0)])
    with pytest.raises(ValueError, match="vertical current"):
        ReefAUVVecEnv(2, context=(0, 0, 0.8, 1, 0, 0, 0))
    env = ReefAUVEnv(tasks=UpwellingSampler())  # a sampler's draws are checked as drawn
    with pytest.raises(ValueError, match="vertical current c_z = 1 m/s"):
        env.reset(seed=0)
    env.close()
    vec = ReefAUVVecEnv(2, tasks=UpwellingSampler())
    with pytest.raises(ValueError, match="vertical current"):
        vec.reset()
    vec.close()
    vec = ReefAUVVecEnv(2, seed=0)
    vec.set_options({"context": (0, 0, 0.8, 1, 0, 0, 0)})
    with pytest.raises(ValueError, match="vertical current"):
        vec.reset()
    vec.close()


@pytest.mark.parametrize("action", [5, -1, 2.5, "forward", np.array([0, 1])])
def test_actions_outside_the_space_are_rejected(action):
    env = ReefAUVEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="invalid action"):
        env.step(action)
    env.close()


def step_reset(action: Any) -> None:
    """Step a freshly reset env with ``action``."""
    env = ReefAUVEnv()
    try:
        env.reset(seed=0)
        env.step(action)
    finally:
        env.close()


def step_unreset(make: Callable[[], Any], action: Any) -> None:
    """Step a new env (single or batched) that was never reset."""
    env = make()
    try:
        env.step(action)
    finally:
        env.close()


FAST = TaskSet("fast", [Task("none/red", RED_ONLY), Task("fast/red", (9.0, 0, 0, 1, 0, 0, 0))])

# (what is called, the error, its message): the bad-input campaign, one row per case.
BAD_INPUT: dict[str, tuple[Callable[[], Any], type[Exception], str]] = {
    "bool action": (lambda: step_reset(True), ValueError, "True: a bool is not an action"),
    "numpy bool action": (lambda: step_reset(np.True_), ValueError, "a bool is not an action"),
    "float action": (lambda: step_reset(2.5), ValueError, r"2.5: not an integer \(float\)"),
    "str action": (lambda: step_reset("2"), ValueError, r"'2': not an integer \(str\)"),
    "float32 action": (
        lambda: step_reset(np.float32(1.9)),
        ValueError,
        r"not an integer \(float32\)",
    ),
    "action out of range": (lambda: step_reset(5), ValueError, r"5: out of range.*\[0, 5\)"),
    "step before reset": (
        lambda: step_unreset(ReefAUVEnv, 0),
        ResetNeeded,
        r"ReefAUVEnv.step\(\) called before reset\(\)",
    ),
    "batched step before reset": (
        lambda: step_unreset(lambda: ReefAUVVecEnv(2), np.zeros(2, dtype=np.int64)),
        ResetNeeded,
        r"step_wait\(\) called before reset\(\)",
    ),
    "ctrl_freq 0": (
        lambda: ReefAUVEnv(ctrl_freq=0),
        ValueError,
        r"ctrl_freq must be a positive integer \[Hz\], got 0",
    ),
    "ctrl_freq negative": (lambda: ReefAUVEnv(ctrl_freq=-2), ValueError, "got -2"),
    "ctrl_freq not an integer": (lambda: ReefAUVEnv(ctrl_freq=2.5), ValueError, "got 2.5"),
    "pyb_freq 0": (lambda: ReefAUVEnv(pyb_freq=0), ValueError, "pyb_freq must be a positive"),
    "pyb_freq negative": (lambda: ReefAUVEnv(pyb_freq=-20), ValueError, "got -20"),
    "pyb_freq not a multiple": (
        lambda: ReefAUVEnv(pyb_freq=25),
        ValueError,
        r"pyb_freq \(25 Hz\) must be a multiple of ctrl_freq \(2 Hz\)",
    ),
    "batched ctrl_freq 0": (lambda: ReefAUVVecEnv(2, ctrl_freq=0), ValueError, "ctrl_freq"),
    "max_steps 0": (lambda: ReefAUVEnv(max_steps=0), ValueError, "max_steps must be a positive"),
    "no organisms": (
        lambda: ReefAUVEnv(organisms_per_type=0),
        ValueError,
        r"organisms_per_type must be one integer >= 1 or four of them .* got 0",
    ),
    "a type without organisms": (
        lambda: ReefAUVVecEnv(2, organisms_per_type=(3, 0, 3, 3)),
        ValueError,
        "organisms_per_type must be one integer >= 1",
    ),
    "fractional organisms": (
        lambda: ReefAUVEnv(organisms_per_type=2.5),
        ValueError,
        "organisms_per_type",
    ),
    "NaN reward": (
        lambda: ReefAUVEnv(reward_new=float("nan")),
        ValueError,
        "reward_new must be a finite number, got nan",
    ),
    "infinite success reward": (
        lambda: ReefAUVVecEnv(2, reward_success=float("inf")),
        ValueError,
        "reward_success must be a finite number",
    ),
    "NaN step penalty": (
        lambda: ReefAUVEnv(step_penalty=float("nan")),
        ValueError,
        "step_penalty must be a finite number",
    ),
    "thrust above 1": (
        lambda: ReefAUVEnv(thrust_fraction=1.5),
        ValueError,
        r"thrust_fraction must be in \[0, 1\].*got 1.5",
    ),
    "negative thrust": (
        lambda: ReefAUVVecEnv(2, thrust_fraction=-0.1),
        ValueError,
        r"thrust_fraction must be in \[0, 1\]",
    ),
    "altitude below the seabed": (
        lambda: ReefAUVEnv(altitude=-40.0),
        ValueError,
        r"altitude must be > 0 \[m\], got -40.0",
    ),
    "NaN detection radius": (
        lambda: ReefAUVEnv(detection_radius=float("nan")),
        ValueError,
        r"detection_radius must be a finite number \[m\]",
    ),
    "bad task set, at construction": (
        lambda: ReefAUVEnv(tasks=FAST),
        ValueError,
        r"task 'fast/red': context current .* exceeds \+-5.0 m/s",
    ),
    "bad task set, batched, at construction": (
        lambda: ReefAUVVecEnv(2, tasks=FAST),
        ValueError,
        r"task 'fast/red'.*exceeds",
    ),
    "sampler magnitude beyond the env's": (
        lambda: CurrentSampler(magnitude=(0.0, 6.0)),
        ValueError,
        r"magnitude must be <= 5.0 m/s, the largest horizontal current component",
    ),
    "fixed sampler magnitude beyond the env's": (
        lambda: CurrentSampler(magnitude=7.5),
        ValueError,
        r"magnitude must be <= 5.0 m/s",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_raises_one_clear_error(case):
    call, error, message = BAD_INPUT[case]
    with pytest.raises(error, match=message):
        call()


def test_detection_uses_the_3d_distance_to_the_seabed():
    """From the set altitude the detector sees the seabed disc of radius d_max; a vehicle
    far above or below the seabed sees nothing."""
    env = small_env(counts=(1, 1, 1, 1))
    heading_east = (0.0, 0.0, 0.0, 1.0)
    body, client = env.vehicle.body, env._client
    height = env.vehicle.raw_state()[0][2]
    inside = np.sqrt(2.0**2 + 2.0**2 - height**2) - 0.01  # the footprint at this height
    env.organisms.place([(inside, 0.0), (inside + 0.02, 0.0), (50, 50), (50, 50)])
    seen = env.organisms.detect((0.0, 0.0, height), 0.0)[0]
    assert seen[0] == 1 and seen[4:].sum() == 0  # red (front-right) seen, blue just outside
    env.organisms.place([(0.5, 0.0), (50, 50), (50, 50), (50, 50)])
    client.resetBasePositionAndOrientation(body, (0.0, 0.0, -40.0), heading_east)
    _, reward, terminated, _, info = env.step(NO_OP)
    assert info["found"]["red"] == 0 and reward == pytest.approx(-0.1) and not terminated
    client.resetBasePositionAndOrientation(body, (0.0, 0.0, 2.0), heading_east)
    _, reward, terminated, _, info = env.step(NO_OP)
    assert info["found"]["red"] == 1  # back at its altitude it finds it
    env.close()


def test_other_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="multiple of ctrl_freq"):
        ReefAUVEnv(pyb_freq=25)
    with pytest.raises(ValueError, match="render_mode"):
        ReefAUVEnv(render_mode="rgb")
    with pytest.raises(ValueError, match="unknown reset option"):
        ReefAUVEnv().reset(options={"contxt": RED_ONLY})
    with pytest.raises(ValueError, match="not both"):
        ReefAUVEnv(context=RED_ONLY, current=(0.5, 0, 0))


def test_rgb_array_render_draws_the_episode():
    env = ReefAUVEnv(render_mode="rgb_array", render_size=256)
    env.reset(seed=0)
    first = env.render()
    for _ in range(6):
        env.step(LEFT)
    later = env.render()
    assert first.shape == (256, 256, 3) and first.dtype == np.uint8
    assert (first != later).any(axis=2).sum() > 50  # the vehicle moved and left a track
    env.close()


def test_no_render_mode_records_no_track():
    env = ReefAUVEnv()
    env.reset(seed=0)
    env.step(FORWARD)
    assert env._track == []
    env.close()


def test_human_render_without_a_display_warns_and_runs_headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.warns(UserWarning, match="DISPLAY"):
        env = ReefAUVEnv(render_mode="human")
    env.reset(seed=0)
    assert env.render() is None and not env._gui
    env.close()
