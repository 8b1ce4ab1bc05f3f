"""The Minigrid reef toy (envs/reef_grid.py): rules, layouts, observations, solvability."""

from __future__ import annotations

import pickle
import time
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
from minigrid.core.constants import IDX_TO_COLOR, OBJECT_TO_IDX
from minigrid.minigrid_env import MiniGridEnv

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.envs.reef_grid import AREAS, FIXED_LAYOUT, ReefGridEnv
from reef_sb3.tasks import GRID_COLOURS, task_set

LEFT, RIGHT, FORWARD = 0, 1, 2
DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))
LETTERS = {"r": "red", "b": "blue", "g": "green", "y": "yellow", "p": "purple", "e": "grey"}


def rollout(env, actions):
    """Run ``actions``; return the list of (reward, terminated, truncated, info)."""
    out = []
    for a in actions:
        _, r, term, trunc, info = env.step(a)
        out.append((r, term, trunc, info))
        if term or trunc:
            break
    return out


# ------------------------------------------------------------------------------------------
# A shortest-path (BFS) agent
# ------------------------------------------------------------------------------------------
def plan(env: ReefGridEnv) -> list[int] | None:
    """Fewest actions from the agent's state to a forward move that ends next to a ball of
    interest: BFS over (x, y, dir), every wall and ball an obstacle."""
    grid = env.grid
    interest = {c for c, m in zip(GRID_COLOURS, env.context, strict=True) if m}

    def cell(x, y):
        return grid.get(x, y) if 0 <= x < grid.width and 0 <= y < grid.height else "out"

    def is_target(x, y):
        obj = cell(x, y)
        return obj not in (None, "out") and obj.type == "ball" and obj.color in interest

    start = (*env.agent_pos, env.agent_dir)
    prev: dict = {start: None}
    queue = deque([start])
    while queue:
        state = queue.popleft()
        x, y, d = state
        for a in (FORWARD, LEFT, RIGHT):
            if a == LEFT:
                nxt = (x, y, (d - 1) % 4)
            elif a == RIGHT:
                nxt = (x, y, (d + 1) % 4)
            else:
                nx, ny = x + DIRS[d][0], y + DIRS[d][1]
                if cell(nx, ny) is not None:
                    continue
                nxt = (nx, ny, d)
            if nxt in prev:
                continue
            prev[nxt] = (state, a)
            if a == FORWARD and any(is_target(nxt[0] + dx, nxt[1] + dy) for dx, dy in DIRS):
                path = []
                while prev[nxt] is not None:
                    nxt, act = prev[nxt]
                    path.append(act)
                return path[::-1]
            queue.append(nxt)
    return None


def solve(env: ReefGridEnv) -> tuple[float, int, dict]:
    """Greedy BFS agent: repeatedly walk to the nearest ball of interest. (return, steps, info)"""
    total, steps, info = 0.0, 0, {}
    while True:
        path = plan(env)
        assert path is not None, "no ball of interest is reachable"
        for a in path:
            _, r, term, trunc, info = env.step(a)
            total += float(r)
            steps += 1
            assert info["failure_reason"] == "", info
            if term or trunc:
                return total, steps, info


@pytest.mark.parametrize("colour", GRID_COLOURS)
def test_bfs_agent_solves_fixed_layout(colour):
    env = gym.make("ReefGrid-Fixed-v0", context=colour)
    env.reset(seed=0)
    total, steps, info = solve(env.unwrapped)
    assert info["is_success"] and info["found"] == 5
    assert steps <= 20 < env.unwrapped.max_steps
    # 1000 for the last ball, 10 for each earlier find (several can fall in one step)
    assert 1000.0 < total <= 1040.0 and (total - 1000.0) % 10.0 == 0.0


def test_bfs_agent_solves_random_layouts():
    env = ReefGridEnv(layout="random", tasks="reef_grid/train")
    for seed in range(20):
        env.reset(seed=seed)
        _, steps, info = solve(env)
        assert info["is_success"] and steps < env.max_steps


# ------------------------------------------------------------------------------------------
# Rules, on hand-built layouts
# ------------------------------------------------------------------------------------------
ROW_OF_FIVE = (
    "WWWWWWWW",
    "W.rrrrrW",  # five red balls at x = 2..6, y = 1
    "W......W",
    "W^..b..W",  # agent at (1, 3) facing up; a blue ball at (4, 3)
    "WWWWWWWW",
)


def test_finds_pay_once_and_the_last_one_terminates():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red")
    _, info = env.reset(seed=0)
    assert info["n_targets"] == 5 and info["found"] == 0
    steps = rollout(env, [FORWARD, RIGHT, FORWARD, FORWARD, FORWARD, FORWARD, FORWARD])
    rewards = [s[0] for s in steps]
    # (1,2): nothing adjacent; turn; then (2,2)..(6,2) each next to one red ball
    assert rewards == [0.0, 0.0, 10.0, 10.0, 10.0, 10.0, 1000.0]
    assert [s[3]["found"] for s in steps] == [0, 0, 1, 2, 3, 4, 5]
    assert [s[1] for s in steps] == [False] * 6 + [True]
    assert steps[-1][3]["is_success"] and steps[-1][3]["failure_reason"] == ""
    assert env.ball_positions()["red"] == []  # collected: removed from the grid
    assert env.grid.get(2, 1) is None


def test_ball_counts_once_even_when_revisited():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red")
    env.reset(seed=0)
    steps = rollout(env, [FORWARD, RIGHT, FORWARD, LEFT, LEFT, FORWARD, LEFT, LEFT, FORWARD])
    # found (2,1) from (2,2); back to (1,2); forward again to (2,2): nothing new
    assert [s[0] for s in steps] == [0, 0, 10, 0, 0, 0, 0, 0, 0]
    assert steps[-1][3]["found"] == 1 and env.ball_positions()["red"][0] == (3, 1)


def test_two_balls_in_one_step_pay_twice():
    layout = ("WWWWWW", "W.r..W", "Wr...W", "W.^..W", "W...rW", "WWWWWW")
    env = ReefGridEnv(layout=layout, context="red")
    env.reset(seed=0)
    ((r, term, _, info),) = rollout(env, [FORWARD])  # (2, 2) touches (2, 1) and (1, 2)
    assert (r, term, info["found"]) == (20.0, False, 2)


def test_wall_collision_fails():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red")
    env.reset(seed=0)
    steps = rollout(env, [LEFT, FORWARD])
    assert [s[0] for s in steps] == [0.0, -1000.0]
    assert steps[-1][1] and not steps[-1][2]
    assert steps[-1][3]["failure_reason"] == "wall" and not steps[-1][3]["is_success"]
    assert env.agent_pos == (1, 3)  # did not move into the wall


def test_wrong_colour_collision_fails_but_passing_it_does_not():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red")
    env.reset(seed=0)
    # (2,3) then (3,3): now next to the blue ball at (4,3) -- harmless
    steps = rollout(env, [RIGHT, FORWARD, FORWARD])
    assert [s[0] for s in steps] == [0.0, 0.0, 0.0] and not any(s[1] for s in steps)
    ((r, term, _, info),) = rollout(env, [FORWARD])  # into the blue ball
    assert (r, term, info["failure_reason"]) == (-1000.0, True, "wrong_organism")
    assert env.ball_positions()["blue"] == [(4, 3)]


def test_same_ball_is_a_target_for_its_own_colour():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="blue")
    env.reset(seed=0)
    steps = rollout(env, [RIGHT, FORWARD, FORWARD])  # to (3,3), next to the blue ball
    assert steps[-1][0] == 1000.0 and steps[-1][1] and steps[-1][3]["is_success"]


def test_bumping_into_a_ball_of_interest_collects_it():
    # only a hand-made layout can start the agent next to a ball: it is not found at reset,
    # and a forward move into it collects it without moving
    env = ReefGridEnv(layout=("WWWWW", "W.r.W", "W.^.W", "W..rW", "WWWWW"), context="red")
    _, info = env.reset(seed=0)
    assert info["found"] == 0
    ((r, term, _, info),) = rollout(env, [FORWARD])
    assert (r, term, info["found"], info["failure_reason"]) == (10.0, False, 1, "")
    assert env.agent_pos == (2, 2) and env.ball_positions()["red"] == [(3, 3)]


def test_multi_colour_context_needs_all_of_them():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red+blue")
    _, info = env.reset(seed=0)
    assert info["n_targets"] == 6 and info["task"] == "red+blue"
    steps = rollout(env, [RIGHT, FORWARD, FORWARD])  # the blue one first: not the last
    assert steps[-1][0] == 10.0 and not steps[-1][1]


def test_truncation_at_max_steps():
    env = ReefGridEnv(layout="fixed", max_steps=12)
    env.reset(seed=0)
    steps = rollout(env, [LEFT] * 20)
    assert len(steps) == 12 and steps[-1][2] and not steps[-1][1]
    assert all(s[0] == 0.0 for s in steps)


def test_turning_changes_only_direction():
    env = ReefGridEnv(layout="fixed")
    env.reset(seed=0)
    assert env.agent_pos == (6, 6) and env.agent_dir == 3
    env.step(RIGHT)
    assert env.agent_dir == 0 and env.agent_pos == (6, 6)
    env.step(LEFT)
    env.step(LEFT)
    assert env.agent_dir == 2 and env.agent_pos == (6, 6)


# ------------------------------------------------------------------------------------------
# Layouts
# ------------------------------------------------------------------------------------------
def test_fixed_layout_picture_matches_areas():
    assert len(FIXED_LAYOUT) == 13 and {len(r) for r in FIXED_LAYOUT} == {13}
    for y, row in enumerate(FIXED_LAYOUT):
        for x, ch in enumerate(row):
            if ch in LETTERS:
                x0, y0, w, h = AREAS[LETTERS[ch]]
                assert x0 <= x < x0 + w and y0 <= y < y0 + h, (ch, x, y)
    assert all("".join(FIXED_LAYOUT).count(ch) == 5 for ch in LETTERS)


def test_fixed_layout_is_identical_at_every_reset():
    env = gym.make("ReefGrid-Fixed-v0")
    first = None
    for seed in [0, 1, 2, None, None, 123]:
        env.reset(seed=seed)
        picture = env.unwrapped.layout_picture()
        first = first or picture
        assert picture == first == list(FIXED_LAYOUT)
    env.reset(options={"context": "blue"})
    steps = rollout(env, [FORWARD, FORWARD])  # (6, 4) touches the blue balls at (5, 4), (7, 4)
    assert steps[-1][3]["found"] == 2
    env.reset()
    assert env.unwrapped.layout_picture() == list(FIXED_LAYOUT)


def test_random_layout_differs_by_seed_and_stays_in_areas():
    env = gym.make("ReefGrid-Random-v0")
    pictures = {}
    for seed in range(6):
        env.reset(seed=seed)
        base = env.unwrapped
        balls = base.ball_positions()
        for colour, cells in balls.items():
            assert len(cells) == 5, colour
            x0, y0, w, h = AREAS[colour]
            assert all(x0 <= x < x0 + w and y0 <= y < y0 + h for x, y in cells), colour
        assert base.agent_pos == (6, 6) and base.agent_dir == 3
        pictures[seed] = tuple(base.layout_picture())
    assert len(set(pictures.values())) == 6  # every seed its own layout
    env.reset(seed=3)
    assert tuple(env.unwrapped.layout_picture()) == pictures[3]
    env.reset()  # no seed: the layout changes from episode to episode
    assert tuple(env.unwrapped.layout_picture()) != pictures[3]


def test_random_layout_is_uniform_over_each_area():
    env = ReefGridEnv(layout="random")
    counts = np.zeros((13, 13))
    n = 600
    env.reset(seed=0)
    for _ in range(n):
        env.reset()
        for x, y in env.ball_positions()["purple"]:
            counts[x, y] += 1
    x0, y0, w, h = AREAS["purple"]
    area = counts[x0 : x0 + w, y0 : y0 + h]
    assert area.sum() == 5 * n
    # each of the 12 cells holds a ball with probability 5/12
    expected, sd = n * 5 / 12, np.sqrt(n * (5 / 12) * (7 / 12))
    assert np.all(np.abs(area - expected) < 5 * sd), area


# ------------------------------------------------------------------------------------------
# Observation
# ------------------------------------------------------------------------------------------
def minigrid_reference_obs(env: ReefGridEnv) -> np.ndarray:
    """The documented encoding, computed from Minigrid's own ``gen_obs()['image']``."""
    image = MiniGridEnv.gen_obs(env)["image"]
    view = env.agent_view_size
    out = np.zeros((view, view, 7), np.float32)
    for i in range(view):
        for j in range(view):
            obj, colour, _ = image[i, j]
            if obj == OBJECT_TO_IDX["wall"]:
                out[i, j, 0] = 1.0
            elif obj == OBJECT_TO_IDX["ball"]:
                out[i, j, 1 + GRID_COLOURS.index(IDX_TO_COLOR[colour])] = 1.0
            else:
                assert obj == OBJECT_TO_IDX["empty"]
    return np.concatenate([out.ravel(), np.eye(4, dtype=np.float32)[env.agent_dir]])


@pytest.mark.parametrize("layout, view", [("fixed", 7), ("random", 7), ("random", 5)])
def test_fast_observation_equals_minigrid_encoding(layout, view):
    env = ReefGridEnv(layout=layout, agent_view_size=view, tasks="reef_grid/train")
    assert env.observation_space.shape == (view * view * 7 + 4,)
    rng = np.random.default_rng(0)
    checked = 0
    for episode in range(30):
        obs, _ = env.reset(seed=episode)
        np.testing.assert_array_equal(obs, minigrid_reference_obs(env))
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(int(rng.integers(3)))
            np.testing.assert_array_equal(obs, minigrid_reference_obs(env))
            assert obs in env.observation_space
            checked += 1
            done = term or trunc
    assert checked > 200


def test_observation_sees_ball_ahead():
    env = ReefGridEnv(layout=ROW_OF_FIVE, context="red")
    obs, _ = env.reset(seed=0)
    image = obs[:-4].reshape(7, 7, 7)
    # facing up from (1, 3): (vx, vy) = (3, 6) is the agent, the red ball (2, 1) is 2 ahead and
    # 1 to the right -> (4, 4); the wall column x = 0 is 1 to the left -> vx = 2
    assert image[4, 4, 1 + GRID_COLOURS.index("red")] == 1.0
    assert image[2, :, 0].tolist()[-4:] == [1.0, 1.0, 1.0, 1.0]
    assert image[3, 6].sum() == 0.0
    np.testing.assert_array_equal(obs[-4:], [0, 0, 0, 1])


# ------------------------------------------------------------------------------------------
# Context and tasks
# ------------------------------------------------------------------------------------------
def test_context_arguments_and_precedence():
    env = ReefGridEnv(context="green")
    np.testing.assert_array_equal(env.context, np.eye(6)[2])
    assert env.context_space.shape == (6,) and env.context in env.context_space
    _, info = env.reset(seed=0, options={"context": [0, 0, 0, 0, 1, 0]})
    assert info["task"] == "purple" and env.context[4] == 1.0
    _, info = env.reset()  # the options context persists
    assert info["task"] == "purple"
    tasks = task_set("reef_grid/test")
    env = ReefGridEnv(tasks="reef_grid/train")
    _, info = env.reset(seed=0, options={"context": tasks.get("blue")})
    assert info["task"] == "blue"  # options beat tasks
    _, info = env.reset()
    assert info["task"] in task_set("reef_grid/train").names
    env.context[0] = 7.0  # a copy: cannot be changed from outside
    assert env.context.max() == 1.0


@pytest.mark.parametrize(
    "context, match",
    [
        ([1, 0, 0, 0, 0], "length 5, expected length 6"),
        ([1, 0, 0, 0, 0, 0, 0], "length 7, expected length 6"),
        ([np.nan, 0, 0, 0, 0, 1], "non-finite"),
        ([np.inf, 0, 0, 0, 0, 1], "non-finite"),
        ([0, 0, 0, 0, 0, 0], "no colour of interest"),
        ([0.5, 0, 0, 0, 0, 0], "0 or 1"),
        ("pink", "unknown colour.*'red', 'blue', 'green', 'yellow', 'purple', 'grey'"),
        ("red+black", "unknown colour"),
    ],
)
def test_bad_contexts_raise(context, match):
    with pytest.raises(ValueError, match=match):
        ReefGridEnv(context=context)
    env = ReefGridEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"context": context})


def test_bad_tasks_raise():
    with pytest.raises(ValueError, match=r"task 'north/red' has a context of length 7.*length 6"):
        gym.make("ReefGrid-Fixed-v0", tasks="reef_auv/train")
    with pytest.raises(ValueError, match="no colour of interest"):
        ReefGridEnv(tasks={"nothing": [0, 0, 0, 0, 0, 0]})
    with pytest.raises(ValueError, match="valid names"):
        ReefGridEnv(tasks="reef_grid/validation")


def test_bad_construction_and_actions_raise():
    with pytest.raises(ValueError, match="layout"):
        ReefGridEnv(layout="maze")
    with pytest.raises(ValueError, match="unknown layout character"):
        ReefGridEnv(layout=("WWW", "WxW", "WWW"))
    with pytest.raises(ValueError, match="no ball of the colours of interest"):
        ReefGridEnv(layout=ROW_OF_FIVE, context="green").reset(seed=0)
    with pytest.raises(TypeError, match="see_through_walls"):
        ReefGridEnv(see_through_walls=False)
    env = ReefGridEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(3)


# ------------------------------------------------------------------------------------------
# Rendering, pickling, speed
# ------------------------------------------------------------------------------------------
def test_rgb_render_shows_collection():
    env = ReefGridEnv(
        layout=ROW_OF_FIVE, context="red", render_mode="rgb_array", tile_size=8, highlight=False
    )
    env.reset(seed=0)
    before = env.render()
    assert before.shape == (5 * 8, 8 * 8, 3) and before.dtype == np.uint8
    rollout(env, [FORWARD, RIGHT, FORWARD])  # collects the red ball at (2, 1)
    after = env.render()
    tile = (slice(8, 16), slice(16, 24))  # rows of y = 1, columns of x = 2
    red = np.array([255, 0, 0])
    assert (before[tile] == red).all(axis=-1).any() and not (after[tile] == red).all(axis=-1).any()


def test_pickle_round_trip_keeps_state():
    env = ReefGridEnv(layout="random", tasks="reef_grid/train")
    env.reset(seed=5)
    env.step(FORWARD)
    clone = pickle.loads(pickle.dumps(env))
    for a in [RIGHT, FORWARD, FORWARD, LEFT, FORWARD]:
        a1, a2 = env.step(a), clone.step(a)
        np.testing.assert_array_equal(a1[0], a2[0])
        assert a1[1:] == a2[1:]


def _steps_per_second(env_id: str, n: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 3, n)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - start)


def test_random_layout_steps_faster_than_minigrid_empty():
    """Speed goal: ReefGrid-Random-v0 >= MiniGrid-Empty-8x8-v0 steps/s (random actions, with
    resets). Measured ~7x; the test asks for 1x."""
    import minigrid  # noqa: F401  (registers MiniGrid-*)

    empty = _steps_per_second("MiniGrid-Empty-8x8-v0", 2000)
    reef = _steps_per_second("ReefGrid-Random-v0", 2000)
    assert reef >= empty, (reef, empty)
