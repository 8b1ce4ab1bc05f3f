"""Time-varying currents of ``ReefAUV-v0`` and ``ReefAUVVecEnv`` (``current_variation``), and
the ``reef_auv/dynamic`` task set."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import ContextObservation, MultiTaskEvaluator, ReefAUVVecEnv, VecContextObservation
from reef_sb3.envs import ReefAUVEnv
from reef_sb3.envs.currents import CurrentProcess, CurrentVariation
from reef_sb3.envs.reef_auv import MAX_CURRENT
from reef_sb3.tasks import (
    DYNAMIC_CURRENT_VARIATION,
    Task,
    TaskSet,
    available_task_sets,
    task_set,
)

GUSTY = CurrentVariation(tau=20.0, sigma=0.3)
TIDAL = CurrentVariation(amplitude=(0.4, -0.2), period=30.0)
BOTH = CurrentVariation(tau=10.0, sigma=0.2, amplitude=(0.0, 0.5), period=60.0, phase=1.0)
EAST_RED = (0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
NO_OP = 4


def current_history(seed: int, steps: int = 30, **kwargs) -> np.ndarray:
    """The context's current after reset and after each step, (steps + 1, 3)."""
    env = ReefAUVEnv(context=EAST_RED, current_variation=GUSTY, **kwargs)
    env.reset(seed=seed)
    rows = [env.context[:3]]
    for k in range(steps):
        env.step(k % 5)
        rows.append(env.context[:3])
    env.close()
    return np.array(rows)


def test_the_same_seed_gives_the_same_current_history_and_other_seeds_differ():
    first, again, other = current_history(1), current_history(1), current_history(2)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other, atol=1e-3)
    assert np.ptp(first[:, 0]) > 0.05 and np.all(first[:, 2] == 0.0)  # it varies, c_z kept


def test_the_variation_leaves_the_episode_draws_as_with_a_constant_current():
    constant = ReefAUVEnv(tasks="reef_auv/train")
    varied = ReefAUVEnv(tasks="reef_auv/train", current_variation=GUSTY)
    for seed in (3, None, None):  # a seeded reset, then two more episodes of its generator
        _, info_c = constant.reset(seed=seed)
        _, info_v = varied.reset(seed=seed)
        assert info_c["task"] == info_v["task"]
        np.testing.assert_array_equal(constant.organisms.positions, varied.organisms.positions)
        np.testing.assert_array_equal(varied.task_context, constant.context)
        assert "context" not in info_c and not np.array_equal(varied.context, constant.context)
    constant.close()
    varied.close()


@pytest.mark.parametrize("variation", [GUSTY, TIDAL, BOTH])
def test_the_context_shows_the_current_acting_on_the_vehicle(variation):
    env = ContextObservation(
        ReefAUVEnv(context=EAST_RED, current_variation=variation, failure_distance=1e3)
    )
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    for k in range(25):
        acting = base.vehicle.actuators[4:7]  # what the load kernel reads
        assert tuple(obs[43:46].astype(np.float64)) == tuple(acting) == base.vehicle.current
        assert info["context"] == tuple(obs[43:].tolist())
        assert base.context_space.contains(base.context)
        obs, _, _, _, info = env.step(k % 5)
    env.close()


def test_the_batched_context_shows_each_vehicles_current():
    vec = ReefAUVVecEnv(3, tasks="reef_auv/dynamic", seed=5)
    venv = VecContextObservation(vec)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        np.testing.assert_array_equal(obs[:, 43:46].astype(np.float64), vec.fleet.actuators[:, 4:7])
        obs, *_ = venv.step(rng.integers(0, 5, size=3))
    assert not np.array_equal(vec.contexts, vec.task_contexts)
    venv.close()


def test_the_current_is_clipped_to_the_context_bounds():
    env = ReefAUVEnv(
        context=(4.8, -4.9, 0.3, 1, 0, 0, 0),
        current_variation=CurrentVariation(tau=5.0, sigma=1.0),
        failure_distance=1e3,
    )
    env.reset(seed=0)
    currents = [env.context[:3]]
    for _ in range(60):
        env.step(NO_OP)
        currents.append(env.context[:3])
    currents = np.array(currents)
    assert np.abs(currents[:, :2]).max() == np.float32(MAX_CURRENT)  # reached, and held there
    assert np.all(currents[:, 2] == np.float32(0.3))
    env.close()


def test_the_process_has_the_documented_statistics():
    ou = CurrentProcess(CurrentVariation(tau=5.0, sigma=0.2), 2, np.random.default_rng(0))
    samples = []
    for _ in range(40_000):
        samples.append(ou.current(0.0, 0.0))
        ou.advance()
    samples = np.array(samples, dtype=np.float64)
    np.testing.assert_allclose(samples.std(axis=0), 0.2, rtol=0.05)
    lag1 = [np.corrcoef(samples[:-1, j], samples[1:, j])[0, 1] for j in range(2)]
    np.testing.assert_allclose(lag1, math.exp(-0.5 / 5.0), atol=0.01)  # exp(-dt / tau)
    tide = CurrentProcess(
        CurrentVariation(amplitude=(0.3, 0.1), period=10.0, phase=0.5), 2, np.random.default_rng(1)
    )
    for k in range(30):
        t = k / 2
        wave = math.sin(0.2 * math.pi * t + 0.5)
        np.testing.assert_allclose(tide.current(0.5, 0.0), (0.5 + 0.3 * wave, 0.1 * wave))
        tide.advance()


def test_a_change_of_current_carries_the_vehicle_with_the_water():
    """Through the water the vehicle moves as in still water (a neutrally buoyant body in a
    uniformly changing flow); over ground it adds the water's displacement."""
    actions = [0] * 6 + [2] * 8 + [3] * 4 + [NO_OP] * 6 + [1] * 8
    still = ReefAUVEnv(context=(0, 0, 0, 1, 0, 0, 0), failure_distance=1e3)
    varied = ReefAUVEnv(context=EAST_RED, current_variation=BOTH, failure_distance=1e3)
    still.reset(seed=0)
    varied.reset(seed=0)
    drift = np.zeros(2)
    dt = 1.0 / varied.ctrl_freq
    for action in actions:
        drift += np.array(varied.vehicle.current[:2]) * dt
        obs_s, *_ = still.step(action)
        obs_v, *_ = varied.step(action)
        pos_s = np.array(still.vehicle.raw_state()[0])
        pos_v = np.array(varied.vehicle.raw_state()[0])
        np.testing.assert_allclose(pos_v[:2] - drift, pos_s[:2], atol=1e-6)
        np.testing.assert_allclose(pos_v[2], pos_s[2], atol=1e-6)  # depth keeping alike
        # velocity over ground = velocity through the water + the current now
        np.testing.assert_allclose(obs_v[4:6], obs_s[4:6] + varied.context[:2], atol=1e-5)
    assert np.abs(drift - np.array([0.5, 0.0]) * dt * len(actions)).max() > 0.1  # it varied
    still.close()
    varied.close()


@pytest.mark.parametrize("variation", [GUSTY, BOTH])
def test_gymnasium_and_sb3_env_checkers_pass_with_a_varying_current(variation):
    env = ReefAUVEnv(tasks="reef_auv/train", current_variation=variation)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    env.close()


def singles(tasks, env_kwargs: dict) -> DummyVecEnv:
    """One ``ContextObservation(ReefAUV-v0)`` per task in SB3's ``DummyVecEnv``."""

    def make(task):
        return lambda: ContextObservation(gym.make("ReefAUV-v0", tasks=task, **env_kwargs))

    return DummyVecEnv([make(task) for task in tasks])


def test_the_batched_env_matches_single_envs_step_by_step_with_a_varying_current():
    dynamic = task_set("reef_auv/dynamic")
    tasks = [
        dynamic[0],
        dynamic[7],
        Task("tide", EAST_RED, {"current_variation": TIDAL}),
        Task("both/blue", (0, -0.3, 0.1, 0, 1, 0, 0), {"current_variation": BOTH}),
    ]
    env_kwargs = {"max_steps": 40, "organisms_per_type": 20}
    ref = singles(tasks, env_kwargs)
    batched = ReefAUVVecEnv(len(tasks), tasks=tasks, **env_kwargs)
    vec = VecContextObservation(batched)
    ref.seed(11)
    vec.seed(11)
    np.testing.assert_array_equal(vec.reset(), ref.reset())
    assert batched.reset_infos == ref.reset_infos
    rng = np.random.default_rng(4)
    ends = 0
    for _ in range(130):
        actions = rng.integers(0, 5, size=len(tasks))
        obs_r, rew_r, done_r, infos_r = ref.step(actions)
        obs_v, rew_v, done_v, infos_v = vec.step(actions)
        np.testing.assert_allclose(obs_v, obs_r, rtol=0, atol=1e-5)
        np.testing.assert_array_equal(obs_v[:, 43:], obs_r[:, 43:])  # the contexts exactly
        np.testing.assert_array_equal(rew_v.astype(np.float32), rew_r)
        np.testing.assert_array_equal(done_v, done_r)
        for info_v, info_r in zip(infos_v, infos_r, strict=True):
            terminal_v = info_v.pop("terminal_observation", None)
            terminal_r = info_r.pop("terminal_observation", None)
            # float32 positions may differ in the last bit (the fleet's start offsets)
            distance = info_v.pop("distance_from_start")
            assert distance == pytest.approx(info_r.pop("distance_from_start"), abs=1e-6)
            assert info_v == info_r  # the present context (info["context"]) included
            if terminal_r is not None:  # it shows the ended episode's last current
                np.testing.assert_allclose(terminal_v, terminal_r, rtol=0, atol=1e-5)
                np.testing.assert_array_equal(terminal_v[43:], terminal_r[43:])
                assert tuple(terminal_r[43:].tolist()) == info_r["context"]
                ends += 1
    assert ends >= 2 * len(tasks)
    vec.close()
    ref.close()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"tau": -1.0, "sigma": 0.1}, r"tau must be > 0 \[s\], got -1.0"),
        ({"tau": 0.0, "sigma": 0.1}, r"tau must be > 0 \[s\]"),
        ({"tau": float("nan"), "sigma": 0.1}, r"tau must be a finite number \[s\], got nan"),
        ({"sigma": -0.2}, r"sigma must be >= 0 \[m/s\], got -0.2"),
        ({"sigma": float("nan")}, r"sigma must be a finite number \[m/s\]"),
        ({"sigma": True}, r"sigma must be a finite number \[m/s\], got True"),
        ({"amplitude": (0.1, 0.0), "period": -600.0}, r"period must be > 0 \[s\]"),
        ({"amplitude": (0.1, 0.0), "period": float("inf")}, r"period must be a finite number"),
        ({"amplitude": (0.1, float("nan"))}, r"amplitude\[1\] must be a finite number \[m/s\]"),
        ({"amplitude": (0.1, 0.0, 0.0)}, r"amplitude must be two numbers \(a_x, a_y\)"),
        ({"amplitude": (0.1, 0.0), "phase": float("nan")}, r"phase must be a finite number"),
        ({}, r"changes nothing.*current_variation=None"),
        ({"tau": "30", "sigma": 0.1}, r"tau must be a finite number \[s\], got '30'"),
    ],
)
def test_bad_variation_parameters_are_rejected_with_a_clear_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CurrentVariation(**kwargs)
    with pytest.raises(ValueError, match=message):
        ReefAUVEnv(current_variation=kwargs)  # as a mapping (YAML, zoo configs)


def test_bad_task_options_stop_the_env_at_construction():
    bad_field = TaskSet("s", [Task("a", EAST_RED, {"current_variation": {"tua": 3.0}})])
    unknown = TaskSet("s", [Task("a", EAST_RED), Task("b", EAST_RED, {"currents": None})])
    bad_value = Task("c", EAST_RED, {"current_variation": {"sigma": -1.0}})
    makers = (lambda tasks: ReefAUVEnv(tasks=tasks), lambda tasks: ReefAUVVecEnv(2, tasks=tasks))
    for make in makers:
        with pytest.raises(ValueError, match=r"task 'a'.*no field\(s\) \['tua'\]"):
            make(bad_field)
        with pytest.raises(ValueError, match=r"task 'b'.*unknown task option.*current_variation"):
            make(unknown)
    with pytest.raises(ValueError, match=r"tasks\[1\].*task 'c'.*sigma must be >= 0"):
        ReefAUVVecEnv(2, tasks=[EAST_RED, bad_value])
    with pytest.raises(TypeError, match="current_variation must be a CurrentVariation"):
        ReefAUVEnv(current_variation=0.3)


def test_a_task_option_overrides_the_envs_variation_for_its_episodes():
    steady = Task("steady", EAST_RED, {"current_variation": None})
    env = ReefAUVEnv(context=EAST_RED, current_variation=GUSTY)
    _, info = env.reset(seed=0, options={"context": steady})
    env.step(NO_OP)
    np.testing.assert_array_equal(env.context, env.task_context)
    assert "context" not in info
    env.reset(options={"context": EAST_RED})  # a bare vector: the env's own variation again
    env.step(NO_OP)
    assert not np.array_equal(env.context, env.task_context)
    env.close()


def test_the_dynamic_task_set_is_the_train_set_with_the_variation():
    dynamic, train = task_set("reef_auv/dynamic"), task_set("reef_auv/train")
    assert "reef_auv/dynamic" in available_task_sets()
    assert dynamic.names == train.names and np.array_equal(dynamic.contexts, train.contexts)
    assert all(t.options == {"current_variation": dict(DYNAMIC_CURRENT_VARIATION)} for t in dynamic)
    assert dynamic[0] != train[0] and len({dynamic[0], train[0]}) == 2  # options count


def test_task_set_options_round_trip_through_yaml(tmp_path):
    ts = TaskSet("mine", {"a": EAST_RED, "b": EAST_RED}, options={"current_variation": TIDAL})
    path = tmp_path / "mine.yaml"
    ts.to_yaml(path)
    loaded = TaskSet.from_yaml(path)
    assert CurrentVariation.from_option(loaded[1].options["current_variation"]) == TIDAL
    assert pickle.loads(pickle.dumps(ts)) == ts and copy.deepcopy(ts[0]) == ts[0]
    mixed = TaskSet("mixed", [Task("a", EAST_RED), Task("b", EAST_RED, {"x": 1})])
    with pytest.raises(ValueError, match="different options"):
        mixed.to_dict()


def test_the_evaluator_plays_the_dynamic_set_with_varying_currents():
    evaluator = MultiTaskEvaluator(
        "ReefAUV-v0", "reef_auv/dynamic", n_eval_episodes=1, env_kwargs={"max_steps": 6}
    )
    assert evaluator.batched and evaluator.task_names == list(task_set("reef_auv/train").names)
    venv = evaluator.make_vec_env(list(task_set("reef_auv/dynamic"))[:2])
    obs = venv.reset()
    first = obs[:, 43:].copy()
    obs, *_ = venv.step(np.zeros(2, dtype=np.int64))
    assert not np.array_equal(obs[:, 43:], first)  # the context shown varies within the episode
    venv.close()
    evaluator.close()
