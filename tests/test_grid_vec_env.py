"""ReefGridVecEnv: N grid episodes stepped together, bitwise N ReefGridEnv in a DummyVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import reef_sb3
from reef_sb3 import DDQN, ReefGridVecEnv
from reef_sb3.envs.reef_grid import ReefGridEnv
from reef_sb3.evaluation import SingleEpisodeVecEnv, play_episodes
from reef_sb3.tasks import GRID_COLOURS, Task, task_set
from reef_sb3.vec_env import (
    BATCHED_ENVS,
    ExactVecMonitor,
    batched_env,
    make_batched_vec_env,
    make_task_vec_env,
)
from reef_sb3.wrappers import ContextObservation

BUMP_LAYOUT = (
    "WWWWWWW",
    "W.r.b.W",
    "W.....W",
    "W.^r..W",
    "W..g..W",
    "WWWWWWW",
)
"""A hand-made layout where a forward move can bump into a ball of interest."""

GRID = "ReefGrid-Random-v0"
ALL_COLOURS = {c: np.eye(6)[k].tolist() for k, c in enumerate(GRID_COLOURS)}
"""Six one-colour tasks."""


def singles(n: int, env_kwargs: dict, contexts: list | None = None) -> DummyVecEnv:
    """N ReefGridEnv in a DummyVecEnv: the reference."""

    def make(i: int):
        kwargs = dict(env_kwargs)
        if contexts is not None:
            entry = contexts[i]
            if isinstance(entry, Task):
                kwargs.update(context=entry.context, tasks=entry)
            else:
                kwargs["context"] = entry
        return lambda: ReefGridEnv(**kwargs)

    return DummyVecEnv([make(i) for i in range(n)])


def assert_same_step(batched: tuple, single: tuple) -> int:
    """The two step returns are equal (observations bitwise); the number of episodes ended."""
    for got, want in zip(batched[:3], single[:3], strict=True):
        np.testing.assert_array_equal(got, want)
    for info_b, info_s in zip(batched[3], single[3], strict=True):
        terminal_b = info_b.pop("terminal_observation", None)
        terminal_s = info_s.pop("terminal_observation", None)
        assert (terminal_b is None) == (terminal_s is None)
        if terminal_s is not None:
            np.testing.assert_array_equal(terminal_b, terminal_s)
        assert info_b == info_s
    return int(batched[2].sum())


@pytest.mark.parametrize(
    "env_kwargs, tasks",
    [
        ({"layout": "fixed"}, "reef_grid/train"),
        ({"layout": "random"}, "reef_grid/train"),
        ({"layout": "random", "balls_per_colour": 3, "max_steps": 25}, "reef_grid/test"),
        ({"layout": "fixed", "agent_view_size": 5, "find_reward": 3.0}, ALL_COLOURS),
        ({"layout": BUMP_LAYOUT, "fail_reward": -7.0}, {"red": [1, 0, 0, 0, 0, 0]}),
    ],
)
def test_eight_batched_grids_match_eight_single_envs(env_kwargs, tasks):
    n = 8
    batched = ReefGridVecEnv(n, tasks=tasks, seed=11, **env_kwargs)
    single = singles(n, {**env_kwargs, "tasks": tasks})
    single.seed(11)
    np.testing.assert_array_equal(batched.reset(), single.reset())
    assert batched.reset_infos == single.reset_infos
    assert batched.observation_space == single.observation_space
    assert batched.action_space == single.action_space
    rng = np.random.default_rng(0)
    episodes, outcomes = 0, set()
    for _ in range(1500):
        actions = np.where(rng.random(n) < 0.6, 2, rng.integers(0, 2, n))
        step_b, step_s = batched.step(actions), single.step(actions)
        outcomes |= {
            (i["failure_reason"], i["is_success"], i["TimeLimit.truncated"]) for i in step_s[3]
        }
        episodes += assert_same_step(step_b, step_s)
        assert batched.reset_infos == single.reset_infos
    assert episodes > 100
    # wall and wrong-ball failures, successes (random actions rarely succeed on the big grids)
    assert {("wall", False, False), ("", False, False)} <= outcomes
    if isinstance(env_kwargs["layout"], tuple):
        assert ("", True, False) in outcomes
    batched.close()


def test_one_task_per_sub_env_and_options_match_single_envs():
    tasks = [task_set("reef_grid/train")[1], np.eye(6)[4], "yellow", task_set("reef_grid/test")[0]]
    batched = ReefGridVecEnv(4, tasks=tasks, seed=3, layout="random")
    single = singles(4, {"layout": "random"}, tasks)
    single.seed(3)
    np.testing.assert_array_equal(batched.reset(), single.reset())
    assert [i["task"] for i in batched.reset_infos] == [
        tasks[0].name,
        "purple",
        "yellow",
        tasks[3].name,
    ]
    np.testing.assert_array_equal(np.stack(batched.get_attr("context")), single.get_attr("context"))
    rng = np.random.default_rng(1)
    for step in range(400):
        if step == 200:  # the next resets of sub-envs 0 and 2 take a context of the options
            for venv in (batched, single):
                venv.set_options(
                    [{"context": "grey"}, {}, {"context": Task("g", [0, 0, 1, 0, 0, 0])}, {}]
                )
                venv.seed(5)
            np.testing.assert_array_equal(batched.reset(), single.reset())
            assert [i["task"] for i in batched.reset_infos] == [
                "grey",
                "purple",
                "g",
                tasks[3].name,
            ]
        actions = np.where(rng.random(4) < 0.6, 2, rng.integers(0, 2, 4))
        assert_same_step(batched.step(actions), single.step(actions))
    assert batched.get_attr("task_name") == [i["task"] for i in batched.reset_infos]


def test_seeds_fix_the_random_layouts_and_tasks():
    venv = ReefGridVecEnv(3, tasks=ALL_COLOURS, layout="random")
    venv.seed([4, 4, 9])
    first = venv.reset()
    np.testing.assert_array_equal(first[0], first[1])  # one seed, one layout and task
    venv.seed([4, 9, 9])
    again = venv.reset()
    np.testing.assert_array_equal(again[0], first[0])
    np.testing.assert_array_equal(again[2], first[2])
    with pytest.raises(ValueError, match="needs 3 seeds"):
        venv.seed([1, 2])


def test_frozen_sub_envs_repeat_their_end_and_evaluate_as_single_episode_envs():
    tasks = [Task(c, np.eye(6)[k]) for k, c in enumerate(("red", "blue", "green", "yellow"))]
    venv = make_task_vec_env(
        "ReefGrid-Random-v0", tasks, env_kwargs={"max_steps": 30}, auto_reset=False
    )
    assert isinstance(venv, ExactVecMonitor) and isinstance(venv.unwrapped, ReefGridVecEnv)
    seeds = [3, 4, 5, 6]
    venv.unwrapped.seed(seeds)
    venv.reset()
    rng = np.random.default_rng(0)
    ended_at: dict[int, tuple] = {}
    for step in range(40):
        obs, rewards, dones, infos = venv.step(rng.integers(0, 3, 4))
        for i in range(4):
            if i in ended_at:
                assert dones[i] and rewards[i] == 0.0 and infos[i]["frozen"]
                np.testing.assert_array_equal(obs[i], ended_at[i][0])
                assert "episode" not in infos[i] and "terminal_observation" not in infos[i]
            elif dones[i]:
                assert "episode" in infos[i] and "terminal_observation" in infos[i]
                ended_at[i] = (obs[i].copy(), step)
    assert len(ended_at) == 4

    class Hashed:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            codes = (obs[:, :-6] * np.arange(obs.shape[1] - 6)).sum(axis=1).astype(np.int64)
            return np.array([0, 1, 2, 2, 2])[codes % 5], None  # mostly forward

    single = SingleEpisodeVecEnv(
        [
            lambda t=t: Monitor(
                ContextObservation(gym.make(GRID, context=t.context, tasks=t, max_steps=30))
            )
            for t in tasks
        ]
    )
    got, want = play_episodes(Hashed(), venv, seeds), play_episodes(Hashed(), single, seeds)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(set(want.lengths.tolist())) > 1


def test_attributes_methods_and_the_context_wrapper():
    venv = ReefGridVecEnv(3, context=["red", "blue+green", np.eye(6)[5]])
    assert [c.tolist() for c in venv.get_attr("context")] == [
        np.eye(6)[0].tolist(),
        [0, 1, 1, 0, 0, 0],
        np.eye(6)[5].tolist(),
    ]
    venv.env_method("set_context", "yellow", indices=[1])
    venv.set_attr("context", [0, 0, 0, 0, 1, 0], indices=2)
    assert venv.get_attr("task_name") == ["red", "yellow", "purple"]
    assert venv.get_attr("max_steps") == [100] * 3
    assert len({id(g) for g in venv.get_attr("np_random")}) == 3
    assert venv.env_is_wrapped(ContextObservation) == [False] * 3
    with pytest.raises(AttributeError, match="no method 'render'"):
        venv.env_method("render")
    with pytest.raises(AttributeError, match="only 'context'"):
        venv.set_attr("max_steps", 5)
    wrapped = reef_sb3.VecContextObservation(venv)
    obs = wrapped.reset()
    assert obs.shape == (3, 347 + 6)
    np.testing.assert_array_equal(obs[:, -6:], np.stack(venv.get_attr("context")))


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"n_envs": 0}, ValueError, "n_envs must be a positive integer"),
        ({"n_envs": True}, ValueError, "n_envs must be a positive integer"),
        ({"n_envs": 2.0}, ValueError, "n_envs must be a positive integer"),
        ({"n_envs": 2, "tasks": ["red"]}, ValueError, "tasks has 1 entries but n_envs is 2"),
        ({"n_envs": 2, "tasks": ["red", [1, 0, 0]]}, ValueError, r"tasks\[1\]: .*length"),
        ({"n_envs": 2, "tasks": ["red", [0] * 6]}, ValueError, r"tasks\[1\]: .*colour"),
        ({"n_envs": 2, "tasks": ["red", "pink"]}, ValueError, r"tasks\[1\]: unknown colour"),
        ({"n_envs": 2, "tasks": ["red", "blue"], "context": "red"}, ValueError, "either"),
        ({"n_envs": 2, "context": [[1, 0, 0, 0, 0, 0]]}, ValueError, "n_envs=2 of them"),
        ({"n_envs": 2, "context": [1, 0, float("nan"), 0, 0, 0]}, ValueError, "NaN|finite"),
        ({"n_envs": 1, "tasks": "reef_grid/nope"}, ValueError, "unknown task set"),
        ({"n_envs": 1, "render_mode": "rgb_array"}, ValueError, "does not render"),
        ({"n_envs": 1, "layout": "spiral"}, ValueError, "layout must be"),
        ({"n_envs": 1, "grid_size": 9}, TypeError, "sets 'grid_size' itself"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_error(kwargs, error, message):
    with pytest.raises(error, match=message):
        ReefGridVecEnv(**kwargs)


def test_bad_steps_and_a_layout_without_balls_of_interest():
    venv = ReefGridVecEnv(2)
    with pytest.raises(ResetNeeded, match="before reset"):
        venv.step(np.array([0, 1]))
    venv.reset()
    for actions in ([0, 3], [0.0, 1.0], [0, 1, 2]):
        with pytest.raises(ValueError, match="actions|invalid action"):
            venv.step(np.array(actions))
    lonely = ReefGridVecEnv(1, context="blue", layout=("WWWW", "W^rW", "WWWW"))
    with pytest.raises(ValueError, match="no ball of the colours of interest"):
        lonely.reset()
    venv.close()
    with pytest.raises(RuntimeError, match="closed"):
        venv.reset()


def test_exact_vec_monitor_reports_monitors_episodes_however_long_and_once_when_frozen():
    """Episodes of up to 150 steps (more than the monitor's first 64 columns of rewards) over
    400 steps with auto-reset, then one episode each with frozen sub-envs stepped on: every
    ``info["episode"]`` is what SB3's ``Monitor`` around each single env reports."""
    kwargs = {"max_steps": 150}
    contexts = [np.eye(6)[k] for k in range(3)]
    batched = make_batched_vec_env("ReefGrid-Random-v0", 3, contexts, seed=4, env_kwargs=kwargs)
    single = DummyVecEnv(
        [
            lambda c=c: Monitor(ContextObservation(gym.make(GRID, context=c, **kwargs)))
            for c in contexts
        ]
    )
    single.seed(4)  # sub-env i: seed 4 + i, as the batched env's
    batched.reset(), single.reset()
    rng = np.random.default_rng(5)
    reported = {"batched": [], "single": []}
    for _ in range(400):
        actions = rng.choice(3, size=3, p=[0.48, 0.48, 0.04])  # mostly turning: long episodes
        for name, venv in (("batched", batched), ("single", single)):
            *_, infos = venv.step(actions)
            reported[name] += [(i, info["episode"]["r"], info["episode"]["l"])
                               for i, info in enumerate(infos) if "episode" in info]  # fmt: skip
    assert reported["batched"] == reported["single"]
    assert max(length for *_, length in reported["single"]) > 64

    frozen = make_task_vec_env(GRID, contexts, seed=4, env_kwargs=kwargs, auto_reset=False)
    frozen.reset()
    episodes = []
    for _ in range(600):  # every episode ends within 150 steps, then the sub-env is frozen
        *_, infos = frozen.step(np.full(3, 2))
        episodes += [info["episode"]["l"] for info in infos if "episode" in info]
    assert len(episodes) == 3 and all(1 <= length <= 150 for length in episodes)
    assert frozen._rewards.shape[1] <= 256  # frozen steps do not grow the reward rows


def test_batched_env_table_and_factory():
    assert batched_env("ReefGrid-Fixed-v0", ContextObservation, {}).exact
    assert not batched_env("ReefAUV-v0", None, {}).exact
    assert batched_env("ReefGrid-Fixed-v0", ContextObservation, {"render_mode": "human"}) is None
    assert batched_env("CartPole-v1", None, {}) is None
    assert set(BATCHED_ENVS) == set(reef_sb3.ENV_IDS)
    venv = make_batched_vec_env("ReefGrid-Random-v0", 2, "reef_grid/train", seed=0)
    assert venv.unwrapped.layout == "random" and venv.observation_space.shape == (353,)
    with pytest.raises(ValueError, match="no batched env for CartPole-v1"):
        make_batched_vec_env("CartPole-v1", 2)
    assert reef_sb3.ReefGridVecEnv is ReefGridVecEnv is reef_sb3.envs.ReefGridVecEnv


def test_ddqn_trains_bitwise_the_same_on_the_batched_env_and_on_single_envs():
    """What reef-train's switch to the batched grid env relies on: the same model."""
    env_kwargs = {"tasks": "reef_grid/train"}
    hyper = dict(
        learning_starts=300, train_freq=4, target_update_interval=200, buffer_size=5000,
        policy_kwargs={"net_arch": [16]}, seed=2, exploration_fraction=0.5,
    )  # fmt: skip
    single = make_vec_env(
        "ReefGrid-Random-v0", n_envs=2, seed=2, env_kwargs=env_kwargs,
        wrapper_class=ContextObservation,
    )  # fmt: skip
    batched = make_batched_vec_env("ReefGrid-Random-v0", 2, "reef_grid/train", seed=2)
    models = [DDQN("MlpPolicy", env, **hyper).learn(3000) for env in (single, batched)]
    for p, q in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        assert torch_equal(p, q)
    lengths = [m.ep_info_buffer for m in models]
    assert [e["r"] for e in lengths[0]] == [e["r"] for e in lengths[1]]
    assert len(lengths[0]) > 20


def torch_equal(a, b) -> bool:
    return bool((a == b).all().item())
