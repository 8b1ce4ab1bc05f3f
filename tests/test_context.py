"""Env checkers, the ContextObservation wrapper and per-episode task sampling."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.tasks import GRID_COLOURS, task_set
from reef_sb3.wrappers import ContextObservation

GRID_IDS = ["ReefGrid-Fixed-v0", "ReefGrid-Random-v0"]
AUV_ID = "ReefAUV-v0"  # the PyBullet AUV env (envs/reef_auv.py); its cases carry "auv" in the id
TASKS = {"ReefGrid-Fixed-v0": "reef_grid/train", "ReefGrid-Random-v0": "reef_grid/train"}
TASKS[AUV_ID] = "reef_auv/train"
WRAPPINGS = {"raw": None, "flat": {}, "dict": {"as_dict": True}}

# A warning that does not indicate a problem: gymnasium's checker prefers unwrapped envs.
BENIGN = ("is different from the unwrapped version",)


def make(env_id: str, wrapping: dict | None, **kwargs) -> gym.Env:
    env = gym.make(env_id, **kwargs)
    return env if wrapping is None else ContextObservation(env, **wrapping)


CASES = [
    pytest.param(env_id, name, id=f"{'auv' if env_id == AUV_ID else 'grid'}-{env_id}-{name}")
    for env_id in [*GRID_IDS, AUV_ID]
    for name in WRAPPINGS
]


@pytest.mark.parametrize("env_id, wrapping", CASES)
def test_env_checkers_pass(env_id, wrapping):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make(env_id, WRAPPINGS[wrapping], tasks=TASKS[env_id])
        gym_check_env(
            env if WRAPPINGS[wrapping] is not None else env.unwrapped, skip_render_check=True
        )
        sb3_check_env(make(env_id, WRAPPINGS[wrapping]), warn=True)
    problems = [str(w.message) for w in caught if not any(b in str(w.message) for b in BENIGN)]
    assert problems == []


# ------------------------------------------------------------------------------------------
# ContextObservation
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", [*GRID_IDS, pytest.param(AUV_ID, id="auv")])
def test_flat_wrapper_is_concat_of_obs_and_context(env_id):
    base = gym.make(env_id, tasks=TASKS[env_id])
    env = ContextObservation(base)
    n_obs = base.observation_space.shape[0]
    d = base.unwrapped.context_space.shape[0]
    assert env.observation_space.shape == (n_obs + d,)
    np.testing.assert_array_equal(
        env.observation_space.low,
        np.concatenate([base.observation_space.low, base.unwrapped.context_space.low]),
    )
    np.testing.assert_array_equal(
        env.observation_space.high,
        np.concatenate([base.observation_space.high, base.unwrapped.context_space.high]),
    )
    seen = set()
    for episode in range(6):
        obs, info = env.reset(seed=episode)
        assert obs.dtype == np.float32 and obs in env.observation_space
        context = base.unwrapped.context
        np.testing.assert_array_equal(obs[n_obs:], context)
        seen.add(tuple(context.tolist()))
        assert info["task"] in task_set(TASKS[env_id]).names
        np.testing.assert_array_equal(context, task_set(TASKS[env_id]).get(info["task"]).context)
        step_obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(step_obs[n_obs:], context)
    assert len(seen) > 1  # the appended part follows the per-episode task


@pytest.mark.parametrize("env_id", [*GRID_IDS, pytest.param(AUV_ID, id="auv")])
def test_flat_wrapper_equals_unwrapped_obs_plus_context(env_id):
    raw = gym.make(env_id, tasks=TASKS[env_id])
    wrapped = ContextObservation(gym.make(env_id, tasks=TASKS[env_id]))
    rng = np.random.default_rng(0)
    n_actions = raw.action_space.n
    for episode in range(3):
        o_raw, i_raw = raw.reset(seed=episode)
        o_wrap, i_wrap = wrapped.reset(seed=episode)
        assert i_raw["task"] == i_wrap["task"]
        np.testing.assert_array_equal(o_wrap, np.concatenate([o_raw, raw.unwrapped.context]))
        for _ in range(10):
            a = int(rng.integers(n_actions))
            o_raw, r_raw, term, trunc, _ = raw.step(a)
            o_wrap, r_wrap, *_ = wrapped.step(a)
            assert r_raw == r_wrap
            np.testing.assert_array_equal(o_wrap, np.concatenate([o_raw, raw.unwrapped.context]))
            if term or trunc:
                break


@pytest.mark.parametrize("env_id", [*GRID_IDS, pytest.param(AUV_ID, id="auv")])
def test_dict_wrapper(env_id):
    env = ContextObservation(gym.make(env_id), as_dict=True)
    assert isinstance(env.observation_space, spaces.Dict)
    assert set(env.observation_space.spaces) == {"observation", "context"}
    assert env.observation_space["context"] == env.unwrapped.context_space
    obs, _ = env.reset(seed=0, options={"context": _other_context(env_id)})
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs["context"], _other_context(env_id))
    assert obs["observation"].shape == env.unwrapped.observation_space.shape


def _other_context(env_id: str) -> np.ndarray:
    if env_id == AUV_ID:
        return np.array([0.1, -0.2, 0.0, 0, 1, 0, 0], dtype=np.float32)
    return np.eye(6, dtype=np.float32)[GRID_COLOURS.index("purple")]


@pytest.mark.parametrize("as_dict", [False, True])
def test_hide_context_zeros_it(as_dict):
    env = ContextObservation(
        gym.make("ReefGrid-Fixed-v0", tasks="reef_grid/train"), as_dict=as_dict, hide_context=True
    )
    plain = ContextObservation(
        gym.make("ReefGrid-Fixed-v0", tasks="reef_grid/train"), as_dict=as_dict
    )
    assert env.observation_space == plain.observation_space  # same shapes: models interchange
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        ref, _ = plain.reset(seed=seed)
        assert env.unwrapped.context.any()  # the env still has its task...
        if as_dict:
            np.testing.assert_array_equal(obs["context"], np.zeros(6))
            np.testing.assert_array_equal(obs["observation"], ref["observation"])
        else:
            np.testing.assert_array_equal(obs[-6:], np.zeros(6))  # ...the policy does not see it
            np.testing.assert_array_equal(obs[:-6], ref[:-6])
        assert obs in env.observation_space


class _NoSpaceEnv(gym.Env):
    """A minimal env with a context but no ``context_space``."""

    observation_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, with_context: bool = True):
        if with_context:
            self.context = np.array([2.0, -3.0], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.ones(3, np.float32), 0.0, False, False, {}


def test_wrapper_without_context_space_uses_unbounded_context():
    env = ContextObservation(_NoSpaceEnv())
    np.testing.assert_array_equal(env.observation_space.low, [-1, -1, -1, -np.inf, -np.inf])
    np.testing.assert_array_equal(env.observation_space.high, [1, 1, 1, np.inf, np.inf])
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, [0, 0, 0, 2, -3])
    env.unwrapped.context = np.array([5.0, 6.0], dtype=np.float32)  # read at every observation
    obs, *_ = env.step(0)
    np.testing.assert_array_equal(obs, [1, 1, 1, 5, 6])


def test_wrapper_errors():
    with pytest.raises(TypeError, match="no `context` attribute"):
        ContextObservation(_NoSpaceEnv(with_context=False))
    image_env = gym.make("ReefGrid-Fixed-v0")
    image_env.observation_space = spaces.Box(0, 1, (7, 7, 7), np.float32)
    with pytest.raises(TypeError, match="as_dict=True"):
        ContextObservation(image_env)


def test_wrapper_records_kwargs_for_make():
    env = ContextObservation(gym.make("ReefGrid-Fixed-v0"), as_dict=True)
    assert env.spec.additional_wrappers[-1].kwargs == {"as_dict": True, "hide_context": False}
    remade = gym.make(env.spec)
    assert isinstance(remade.observation_space, spaces.Dict)


# ------------------------------------------------------------------------------------------
# Task sampling through gym.make(..., tasks=...)
# ------------------------------------------------------------------------------------------
def task_sequence(env: gym.Env, seed: int, n: int) -> list[str]:
    names = [env.reset(seed=seed)[1]["task"]]
    names += [env.reset()[1]["task"] for _ in range(n - 1)]
    return names


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_task_sampler_visits_every_task_reproducibly(env_id):
    env = gym.make(env_id, tasks="reef_grid/train")
    seq0 = task_sequence(env, seed=0, n=40)
    assert set(seq0) == set(task_set("reef_grid/train").names)
    assert task_sequence(gym.make(env_id, tasks="reef_grid/train"), seed=0, n=40) == seq0
    assert task_sequence(env, seed=1, n=40) != seq0
    # the env's context is the reported task's
    _, info = env.reset(seed=2)
    np.testing.assert_array_equal(
        env.unwrapped.context, task_set("reef_grid/train").get(info["task"]).context
    )


def test_auv_task_sampler_reports_task():
    """ReefAUV-v0 (the other env) draws from its task set and reports it in info["task"]."""
    env = ContextObservation(gym.make(AUV_ID, tasks="reef_auv/test"))
    names = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        task = task_set("reef_auv/test").get(info["task"])
        np.testing.assert_array_equal(obs[-7:], task.context)
        names.add(info["task"])
    assert len(names) > 3
