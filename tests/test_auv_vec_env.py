"""The batched AUV env (``ReefAUVVecEnv``), ``VecContextObservation`` and the vec-env factory:
the same dynamics, observations, rewards, seeding and infos as separate ``ReefAUV-v0`` envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor

import reef_sb3
from reef_sb3 import DDQN, ReefAUVVecEnv, ReefGridVecEnv, VecContextObservation
from reef_sb3.envs import ReefAUVEnv
from reef_sb3.envs.reef_auv_vec import ENGINES
from reef_sb3.envs.torpedo_loads import (
    ACTUATOR_FIELDS,
    fleet_loads,
    substep_loads,
    vehicle_constants,
)
from reef_sb3.envs.torpedo_params import TorpedoParams
from reef_sb3.tasks import Task, task_set
from reef_sb3.vec_env import ExactVecMonitor, make_task_vec_env, seed_each
from reef_sb3.wrappers import ContextObservation

N = 8
# Different currents (up to 1.5 m/s, some pushing the vehicle out) and masks per sub-env.
CONTEXTS = np.array(
    [
        [0.0, 0.0, 0.0, 1, 0, 0, 0],
        [0.5, 0.0, 0.0, 0, 1, 0, 0],
        [0.0, -0.8, 0.0, 0, 0, 1, 0],
        [-1.5, 0.3, 0.0, 0, 0, 0, 1],
        [0.3, 0.3, 0.1, 1, 1, 0, 0],
        [0.0, 1.2, 0.0, 0, 1, 1, 1],
        [-0.4, -0.4, 0.0, 1, 1, 1, 1],
        [1.0, -1.0, -0.05, 1, 0, 1, 0],
    ],
    dtype=np.float32,
)


def singles(env_kwargs: dict, contexts=None, tasks=None) -> DummyVecEnv:
    """N separate ``ReefAUV-v0`` in SB3's ``DummyVecEnv``."""

    def make(i: int):
        def thunk() -> gym.Env:
            if contexts is not None:
                return gym.make("ReefAUV-v0", context=contexts[i], **env_kwargs)
            return gym.make("ReefAUV-v0", tasks=tasks, **env_kwargs)

        return thunk

    return DummyVecEnv([make(i) for i in range(N)])


def base_positions(venv: DummyVecEnv) -> np.ndarray:
    return np.array([env.unwrapped.vehicle.raw_state()[0] for env in venv.envs])


def split_infos(infos: list[dict]) -> tuple[list[dict], list[np.ndarray | None]]:
    terminal = [info.pop("terminal_observation", None) for info in infos]
    return infos, terminal


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(
    "source, env_kwargs",
    [
        ("contexts", {"max_steps": 70}),
        ("task_set", {"max_steps": 60, "organisms_per_type": 3, "detection_radius": 3.0}),
        ("contexts", {"max_steps": 70, "normalize_observation": True}),
    ],
)
def test_eight_batched_vehicles_match_eight_single_envs(source, env_kwargs, engine):
    if source == "contexts":
        ref = singles(env_kwargs, contexts=CONTEXTS)
        vec = ReefAUVVecEnv(N, tasks=list(CONTEXTS), engine=engine, **env_kwargs)
    else:
        ref = singles(env_kwargs, tasks="reef_auv/train")
        vec = ReefAUVVecEnv(N, tasks="reef_auv/train", engine=engine, **env_kwargs)
    ref.seed(123)
    vec.seed(123)
    np.testing.assert_array_equal(vec.reset(), ref.reset())
    for a, b in zip(vec.reset_infos, ref.reset_infos, strict=True):
        assert a == b
    rng = np.random.default_rng(7)
    outcomes = {"success": 0, "failure": 0, "truncated": 0}
    for _ in range(300):
        actions = rng.integers(0, 5, size=N)
        obs_r, rew_r, done_r, infos_r = ref.step(actions)
        obs_v, rew_v, done_v, infos_v = vec.step(actions)
        assert rew_v.dtype == np.float64 and obs_v.dtype == np.float32
        np.testing.assert_allclose(obs_v[:, :2], obs_r[:, :2], rtol=0, atol=1e-6)
        np.testing.assert_allclose(obs_v, obs_r, rtol=0, atol=1e-5)
        np.testing.assert_allclose(vec.vehicle_positions(), base_positions(ref), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(rew_v.astype(np.float32), rew_r)  # DummyVecEnv: float32
        np.testing.assert_array_equal(done_v, done_r)
        infos_r, terminal_r = split_infos(infos_r)
        infos_v, terminal_v = split_infos(infos_v)
        for info_v, info_r, t_v, t_r in zip(infos_v, infos_r, terminal_v, terminal_r, strict=True):
            assert info_v == info_r  # found, is_success, failure_reason, task, truncation, ...
            assert (t_v is None) == (t_r is None)
            if t_r is not None:
                np.testing.assert_allclose(t_v, t_r, rtol=0, atol=1e-5)
                outcomes["success"] += info_r["is_success"]
                outcomes["failure"] += info_r["failure_reason"] == "left_search_area"
                outcomes["truncated"] += info_r["TimeLimit.truncated"]
    for a, b in zip(vec.reset_infos, ref.reset_infos, strict=True):
        assert a == b
    # The run covered every way an episode ends (and so every auto-reset path).
    assert outcomes["failure"] > 0 and outcomes["truncated"] > 0
    if source == "task_set":
        assert outcomes["success"] > 0
    vec.close()
    ref.close()


def test_scalar_and_fleet_load_kernels_agree_bitwise():
    k = vehicle_constants(TorpedoParams(), 20.0, 2.0)
    rng = np.random.default_rng(0)
    m = 16
    state = rng.normal(size=(m, 13))
    state[:, 3:7] /= np.linalg.norm(state[:, 3:7], axis=1, keepdims=True)
    act = rng.normal(size=(m, len(ACTUATOR_FIELDS)))  # the velocity history too
    act[:, :7] *= [20, 0.5, 20, 0.5, 0.5, 0.5, 0.1]
    # Rudder and shaft at rest (state and command) take their own branches.
    act[::4, 1] = act[::4, 3] = 0.0
    act[1::4, 0] = act[1::4, 2] = 0.0
    act_fleet, act_single = act.copy(), act.copy()
    force, torque = np.zeros((m, 3)), np.zeros((m, 3))
    fleet_loads(k, act_fleet, np.arange(m), state, force, torque)
    for j in range(m):
        s = state[j].tolist()
        f, t = substep_loads(k, act_single[j], tuple(s[0:3]), tuple(s[3:7]), tuple(s[7:10]),
                             tuple(s[10:13]))  # fmt: skip
        assert f == tuple(force[j]) and t == tuple(torque[j])
    np.testing.assert_array_equal(act_fleet, act_single)  # the actuator lags advanced alike


def test_each_vehicle_starts_moving_with_its_water_and_a_cross_current_does_not_roll_it():
    contexts = CONTEXTS.copy()
    contexts[0, :3] = (0.0, 2.0, 0.0)  # across the hull (heading east)
    vec = ReefAUVVecEnv(N, tasks=list(contexts), seed=0)
    obs = vec.reset()
    np.testing.assert_allclose(obs[:, 4:6], contexts[:, :2])  # velocity over ground
    for _ in range(10):  # 5 s
        vec.step(np.full(N, 4))  # no-op
        rolls = [pybullet.getEulerFromQuaternion(q)[0] for q in vec.fleet.state[:, 3:7]]
        assert np.degrees(np.abs(rolls)).max() < 2.0
    vec.close()


def test_frozen_sub_envs_are_not_simulated_until_reset():
    env_kwargs = {"max_steps": 40}
    live = ReefAUVVecEnv(N, tasks=list(CONTEXTS), seed=5, **env_kwargs)
    frozen = ReefAUVVecEnv(N, tasks=list(CONTEXTS), seed=5, auto_reset=False, **env_kwargs)
    live.reset()
    frozen.reset()
    rng = np.random.default_rng(1)
    ended = np.zeros(N, dtype=bool)
    final_obs = np.zeros((N, 43), dtype=np.float32)
    final_pos = np.zeros((N, 3))
    for _ in range(45):  # every episode ends by truncation at step 40
        actions = rng.integers(0, 5, size=N)
        obs_l, rew_l, done_l, infos_l = live.step(actions)
        obs_f, rew_f, done_f, infos_f = frozen.step(actions)
        positions = frozen.vehicle_positions()
        for i in range(N):
            if ended[i]:  # frozen: final observation, reward 0, done, final info, no motion
                np.testing.assert_array_equal(obs_f[i], final_obs[i])
                assert rew_f[i] == 0.0 and done_f[i] and infos_f[i]["frozen"]
                assert "terminal_observation" not in infos_f[i]
                np.testing.assert_array_equal(positions[i], final_pos[i])
                continue
            assert rew_f[i] == rew_l[i] and done_f[i] == done_l[i]
            if done_f[i]:  # the final observation is returned, and as terminal_observation
                np.testing.assert_array_equal(obs_f[i], infos_l[i]["terminal_observation"])
                np.testing.assert_array_equal(infos_f[i]["terminal_observation"], obs_f[i])
                ended[i] = True
                final_obs[i], final_pos[i] = obs_f[i], positions[i]
            else:
                np.testing.assert_array_equal(obs_f[i], obs_l[i])
    assert ended.all()
    # After reset() every sub-env plays again, exactly like a fresh single env.
    seed_each(frozen, list(range(100, 100 + N)))
    ref = singles(env_kwargs, contexts=CONTEXTS)
    seed_each(ref, list(range(100, 100 + N)))
    np.testing.assert_array_equal(frozen.reset(), ref.reset())
    for _ in range(10):
        actions = rng.integers(0, 5, size=N)
        np.testing.assert_allclose(frozen.step(actions)[0], ref.step(actions)[0], atol=1e-5)
    frozen.close()
    live.close()
    ref.close()


def test_seed_accepts_an_int_or_one_seed_per_sub_env():
    vec = ReefAUVVecEnv(3, tasks="reef_auv/train")
    assert vec.seed(10) == [10, 11, 12]
    vec.reset()
    assert vec.seed([7, 3, 7]) == [7, 3, 7]
    vec.reset()
    for i, seed in enumerate([7, 3, 7]):
        single = gym.make("ReefAUV-v0", tasks="reef_auv/train").unwrapped
        _, info = single.reset(seed=seed)
        np.testing.assert_array_equal(vec.organisms.positions(i), single.organisms.positions)
        assert vec.reset_infos[i]["task"] == info["task"]
        single.close()
    np.testing.assert_array_equal(vec.organisms.positions(0), vec.organisms.positions(2))
    with pytest.raises(ValueError, match="3 seeds"):
        vec.seed([1, 2])
    with pytest.raises(TypeError, match="integers"):
        vec.seed([1, 2, 2.5])
    vec.close()


@pytest.mark.parametrize("batched", [True, False])
def test_seed_each_seeds_the_next_reset_of_each_sub_env(batched):
    contexts = list(CONTEXTS[:3])
    if batched:
        venv = ReefAUVVecEnv(3, tasks=contexts)
    else:
        venv = DummyVecEnv([lambda c=c: gym.make("ReefAUV-v0", context=c) for c in contexts])
    wrapped = VecMonitor(VecContextObservation(venv))
    seed_each(wrapped, [4, 9, 4])
    obs = wrapped.reset()
    organisms = wrapped.get_attr("organisms") if not batched else None
    if batched:  # same seed, same organisms
        np.testing.assert_array_equal(venv.organisms.positions(0), venv.organisms.positions(2))
    else:
        np.testing.assert_array_equal(organisms[0].positions, organisms[2].positions)
    assert not np.array_equal(obs[0, 43:], obs[2, 43:])  # each keeps its own context
    with pytest.raises(ValueError, match="needs 3 seeds"):
        seed_each(wrapped, [1])
    wrapped.close()


def test_set_options_sets_the_context_of_the_next_reset():
    vec = ReefAUVVecEnv(3, seed=0)
    task = Task("east/red", CONTEXTS[1])
    vec.set_options([{"context": task}, {}, {"context": CONTEXTS[3]}])
    vec.reset()
    contexts = vec.get_attr("context")
    np.testing.assert_array_equal(contexts[0], CONTEXTS[1])
    np.testing.assert_array_equal(contexts[1], [0, 0, 0, 1, 1, 1, 1])  # the default context
    np.testing.assert_array_equal(contexts[2], CONTEXTS[3])
    assert vec.reset_infos[0]["task"] == "east/red" and "task" not in vec.reset_infos[2]
    np.testing.assert_array_equal(vec.fleet.actuators[2, 4:7], CONTEXTS[3, :3])  # the current
    vec.set_options({"contxt": CONTEXTS[0]})
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset()
    vec.close()


def test_get_attr_set_attr_env_method_and_close():
    vec = ReefAUVVecEnv(4, tasks=list(CONTEXTS[:4]), max_steps=33)
    assert vec.get_attr("max_steps") == [33] * 4
    np.testing.assert_array_equal(np.stack(vec.get_attr("context")), CONTEXTS[:4])
    vec.get_attr("context")[0][:] = 9.0  # copies: the env's context is untouched
    np.testing.assert_array_equal(vec.contexts, CONTEXTS[:4])
    vec.set_attr("context", CONTEXTS[5], indices=[1])
    assert vec.env_method("set_context", CONTEXTS[6], indices=2) == [None]
    np.testing.assert_array_equal(vec.get_attr("context", [1, 2]), CONTEXTS[[5, 6]])
    assert vec.env_method("get_wrapper_attr", "max_steps", indices=[0]) == [33]
    assert vec.env_is_wrapped(Monitor) == [False] * 4
    with pytest.raises(AttributeError, match="valid"):
        vec.env_method("render")
    with pytest.raises(AttributeError, match="only 'context'"):
        vec.set_attr("max_steps", 5)
    with pytest.raises(ValueError, match="exceeds"):
        vec.set_attr("context", [9.0, 0, 0, 1, 0, 0, 0])
    assert vec.physics_client_id == -1  # the compiled engine needs no PyBullet client
    vec.close()
    vec.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        vec.reset()
    in_world = ReefAUVVecEnv(2, engine="pybullet")
    client = in_world.physics_client_id
    assert pybullet.isConnected(physicsClientId=client)
    in_world.close()
    assert not pybullet.isConnected(physicsClientId=client) and in_world.physics_client_id == -1
    with pytest.raises(RuntimeError, match="closed"):
        in_world.step(np.zeros(2, dtype=np.int64))


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"n_envs": 0}, ValueError, "positive integer"),
        ({"n_envs": -2}, ValueError, "positive integer"),
        ({"n_envs": 2.0}, ValueError, "positive integer"),
        ({"n_envs": 3, "context": np.zeros((3, 6))}, ValueError, r"context\[0\].*length 7"),
        (
            {"n_envs": 2, "context": [[0, 0, 0, 1, 0, 0, 0], [0, 0, 1, 0, 0, 0]]},
            ValueError,
            "numbers",
        ),
        (
            {"n_envs": 2, "context": np.zeros((3, 7))},
            ValueError,
            r"shape \(7,\) or \(n_envs=2, 7\)",
        ),
        ({"n_envs": 2, "tasks": [CONTEXTS[0], CONTEXTS[1, :6]]}, ValueError, r"tasks\[1\].*7"),
        ({"n_envs": 2, "tasks": [CONTEXTS[0], Task("g", np.ones(6))]}, ValueError, "length 7"),
        ({"n_envs": 3, "tasks": list(CONTEXTS[:2])}, ValueError, "2 entries but n_envs is 3"),
        ({"n_envs": 2, "context": [0, 0, np.nan, 1, 0, 0, 0]}, ValueError, "non-finite"),
        ({"n_envs": 2, "tasks": [CONTEXTS[0], [np.nan, 0, 0, 1, 0, 0, 0]]}, ValueError, "finite"),
        ({"n_envs": 2, "tasks": "reef_auv/nope"}, ValueError, "unknown task set"),
        (
            {"n_envs": 2, "tasks": list(CONTEXTS[:2]), "context": CONTEXTS[0]},
            ValueError,
            "not both",
        ),
        ({"n_envs": 2, "max_step": 10}, TypeError, "unknown argument.*max_steps"),
        ({"n_envs": 2, "pyb_freq": 25}, ValueError, "multiple of ctrl_freq"),
        ({"n_envs": 2, "render_mode": "rgb_array"}, ValueError, "does not render"),
        ({"n_envs": 2, "engine": "bullet"}, ValueError, r"engine must be one of \('numba'"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_error(kwargs, error, message):
    with pytest.raises(error, match=message):
        ReefAUVVecEnv(**kwargs)


def test_the_single_env_shares_the_argument_checks():
    with pytest.raises(TypeError, match=r"ReefAUVEnv got unknown argument\(s\) \['max_step'\]"):
        ReefAUVEnv(max_step=10)
    with pytest.raises(ValueError, match="multiple of ctrl_freq"):
        ReefAUVEnv(pyb_freq=25)


@pytest.mark.parametrize("actions", [[0, 5], [0, -1], [0.0, 1.0], [0, 1, 2], "forward"])
def test_bad_actions_are_rejected(actions):
    vec = ReefAUVVecEnv(2, seed=0)
    vec.reset()
    with pytest.raises(ValueError, match="integers in"):
        vec.step(np.asarray(actions))
    vec.close()


def test_sb3_nan_check_and_ddqn_run_on_the_batched_env():
    tasks = task_set("reef_auv/train")
    venv = VecCheckNan(VecContextObservation(ReefAUVVecEnv(4, tasks=tasks, seed=0)), True)
    model = DDQN(
        "MlpPolicy", venv, learning_starts=64, batch_size=32, buffer_size=2_000,
        policy_kwargs={"net_arch": [16]}, seed=0,
    )  # fmt: skip
    model.learn(400)
    assert model.num_timesteps == 400
    stored = model.replay_buffer.observations[: model.replay_buffer.pos].reshape(-1, 50)
    assert {tuple(c) for c in stored[:, 43:].tolist()} <= {tuple(c) for c in tasks.contexts}
    assert np.isfinite(stored).all() and np.abs(stored[:, :2]).max() > 1.0  # it moved
    venv.close()


# ------------------------------------------------------------------------------------------
# VecContextObservation and make_task_vec_env
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("as_dict", [False, True])
@pytest.mark.parametrize("hide_context", [False, True])
def test_vec_context_observation_equals_context_observation_per_env(as_dict, hide_context):
    kwargs = {"as_dict": as_dict, "hide_context": hide_context}

    def make(wrap: bool):
        def thunk():
            env = gym.make("ReefGrid-Fixed-v0", tasks="reef_grid/train")
            return ContextObservation(env, **kwargs) if wrap else env

        return thunk

    ref = DummyVecEnv([make(True) for _ in range(3)])
    vec = VecContextObservation(DummyVecEnv([make(False) for _ in range(3)]), **kwargs)
    assert vec.observation_space == ref.observation_space
    ref.seed(0)
    vec.seed(0)

    def same(a, b):
        if as_dict:
            assert set(a) == set(b)
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        else:
            np.testing.assert_array_equal(a, b)

    same(vec.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        actions = rng.integers(0, 3, size=3)
        obs_v, rew_v, done_v, infos_v = vec.step(actions)
        obs_r, rew_r, done_r, infos_r = ref.step(actions)
        same(obs_v, obs_r)
        np.testing.assert_array_equal(rew_v, rew_r)
        for info_v, info_r in zip(infos_v, infos_r, strict=True):
            if "terminal_observation" in info_r:  # the ended episode's context, not the next
                same(info_v["terminal_observation"], info_r["terminal_observation"])
                ends += 1
    assert ends > 3


def test_make_task_vec_env_gives_the_batched_env_with_the_dummy_envs_results():
    tasks = [task_set("reef_auv/train")[i] for i in (0, 5, 10, 15)] + [CONTEXTS[3]]
    env_kwargs = {"max_steps": 30}
    batched = make_task_vec_env("ReefAUV-v0", tasks, seed=3, env_kwargs=env_kwargs)
    assert isinstance(batched.unwrapped, ReefAUVVecEnv)
    dummy = make_task_vec_env(
        "ReefAUV-v0", tasks, seed=3, env_kwargs={**env_kwargs, "render_mode": "rgb_array"}
    )
    assert isinstance(dummy, DummyVecEnv)
    assert batched.observation_space == dummy.observation_space
    np.testing.assert_allclose(batched.reset(), dummy.reset(), atol=1e-6)
    rng = np.random.default_rng(2)
    episodes = 0
    for _ in range(70):
        actions = rng.integers(0, 5, size=len(tasks))
        obs_b, rew_b, done_b, infos_b = batched.step(actions)
        obs_d, rew_d, done_d, infos_d = dummy.step(actions)
        np.testing.assert_allclose(obs_b, obs_d, atol=1e-5)
        np.testing.assert_array_equal(done_b, done_d)
        for i, (info_b, info_d) in enumerate(zip(infos_b, infos_d, strict=True)):
            assert info_b.get("task") == info_d.get("task") == getattr(tasks[i], "name", None)
            if done_d[i]:
                assert info_b["episode"]["r"] == info_d["episode"]["r"]
                assert info_b["episode"]["l"] == info_d["episode"]["l"]
                np.testing.assert_allclose(
                    info_b["terminal_observation"], info_d["terminal_observation"], atol=1e-5
                )
                episodes += 1
    assert episodes >= len(tasks)
    grid = make_task_vec_env("ReefGrid-Fixed-v0", task_set("reef_grid/train"), wrapper=None)
    assert isinstance(grid.unwrapped, ReefGridVecEnv) and grid.observation_space.shape == (347,)
    rendering = {"render_mode": "rgb_array"}  # single envs where a batched env cannot render
    assert isinstance(
        make_task_vec_env("ReefGrid-Fixed-v0", [np.eye(6)[0]], env_kwargs=rendering),
        DummyVecEnv,
    )
    with pytest.raises(ValueError, match="must not set"):
        make_task_vec_env("ReefAUV-v0", tasks, env_kwargs={"tasks": "reef_auv/train"})
    with pytest.raises(ValueError, match="at least one task"):
        make_task_vec_env("ReefAUV-v0", [])
    for venv in (batched, dummy, grid):
        venv.close()


def test_one_episode_per_reset_is_monitored_once_per_episode():
    venv = make_task_vec_env(
        "ReefAUV-v0", list(CONTEXTS[:4]), seed=1, env_kwargs={"max_steps": 25}, auto_reset=False
    )
    assert isinstance(venv, ExactVecMonitor)
    venv.reset()
    rewards_seen: list[list[float]] = [[] for _ in range(4)]
    episodes: list[dict] = []
    rng = np.random.default_rng(0)
    for _ in range(40):  # 15 steps after the last episode has ended
        _, rewards, dones, infos = venv.step(rng.integers(0, 5, size=4))
        for i, info in enumerate(infos):
            if not info.get("frozen"):
                rewards_seen[i].append(float(rewards[i]))
            if "episode" in info:
                assert dones[i] and not info.get("frozen")
                episodes.append({"i": i, **info["episode"]})
    assert sorted(e["i"] for e in episodes) == [0, 1, 2, 3]  # each episode reported once
    for e in episodes:
        assert e["r"] == round(sum(rewards_seen[e["i"]]), 6)  # as Monitor sums
        assert e["l"] == len(rewards_seen[e["i"]]) <= 25
    venv.close()


def test_package_exports():
    assert reef_sb3.ReefAUVVecEnv is ReefAUVVecEnv
    assert reef_sb3.make_task_vec_env is make_task_vec_env and reef_sb3.seed_each is seed_each
