"""The paper's Minigrid reef toy (docs/design.md): collect the organisms of the colours of
interest."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Ball, Wall
from minigrid.minigrid_env import MiniGridEnv

from reef_sb3.envs.checks import discrete_action
from reef_sb3.tasks import (
    GRID_COLOURS,
    GRID_CONTEXT_DIM,
    Task,
    check_interest_mask,
    resolve_tasks,
    validate_context,
)

__all__ = ["FIXED_LAYOUT", "ReefGridEnv", "context_from_colours"]

# Cell codes of the internal numpy grid (``ReefGridEnv._cells``).
EMPTY = 0
WALL = 1
BALL0 = 2  # code of a ball of colour GRID_COLOURS[k] is BALL0 + k

_LETTER_TO_COLOUR = {
    "r": "red",
    "b": "blue",
    "g": "green",
    "y": "yellow",
    "p": "purple",
    "e": "grey",
}
_COLOUR_TO_LETTER = {c: k for k, c in _LETTER_TO_COLOUR.items()}
_AGENT_DIRS = {">": 0, "v": 1, "<": 2, "^": 3}  # Minigrid: 0 +x (right), 1 +y (down), 2 -x, 3 -y
_DIR_VEC = ((1, 0), (0, 1), (-1, 0), (0, -1))

FIXED_LAYOUT: tuple[str, ...] = (
    # x: 0 wall | 1-3 area | 4 lane | 5-7 area | 8 lane | 9-11 area | 12 wall
    "WWWWWWWWWWWWW",  # y = 0
    "Wr.r..b..g.gW",  # y = 1   top areas (y 1-4): red | blue | green
    "W.r..b.b....W",
    "Wr.......gg.W",
    "W..r.b.b...gW",  # y = 4
    "W...........W",  # y = 5   free band (y 5-7)
    "W.....^.....W",  # y = 6   agent start (6, 6), facing up
    "W...........W",
    "Wy....p....eW",  # y = 8   bottom areas (y 8-11): yellow | purple | grey
    "W..y.p...e..W",
    "Wy.....p..e.W",
    "Wy.y.p.p.e.eW",  # y = 11
    "WWWWWWWWWWWWW",  # y = 12
)
"""The fixed layout (x to the right, y down, as Minigrid draws it). Legend: ``W`` wall, ``.``
empty, ``r b g y p e`` a red, blue, green, yellow, purple, grey (gr*e*y) ball; ``^ > v <`` the
agent start and direction. Five balls per colour, each colour inside its own 3 x 4 area."""

AREAS: dict[str, tuple[int, int, int, int]] = {
    "red": (1, 1, 3, 4),
    "blue": (5, 1, 3, 4),
    "green": (9, 1, 3, 4),
    "yellow": (1, 8, 3, 4),
    "purple": (5, 8, 3, 4),
    "grey": (9, 8, 3, 4),
}
"""Each colour's area ``(x0, y0, width, height)`` [cells] in the 13 x 13 grid: where the fixed
layout puts its balls and where the random layout draws them from."""


def context_from_colours(colours: str | Sequence[str]) -> np.ndarray:
    """(6,) float32 mask over :data:`~reef_sb3.tasks.GRID_COLOURS` for colour name(s).

    :param colours: ``"red"``, ``"red+blue"`` or ``["red", "blue"]``.
    :raises ValueError: an unknown colour (the message lists the valid ones) or none given.
    """
    names = colours.split("+") if isinstance(colours, str) else list(colours)
    unknown = [c for c in names if c not in GRID_COLOURS]
    if unknown:
        raise ValueError(f"unknown colour(s) {unknown}; valid colours: {list(GRID_COLOURS)}")
    if not names:
        raise ValueError("give at least one colour of interest")
    return np.array([float(c in names) for c in GRID_COLOURS], dtype=np.float32)


def _parse_layout(picture: Sequence[str]) -> tuple[list[str], tuple[int, int] | None, int | None]:
    rows = [str(r) for r in picture]
    if len(rows) < 3 or len({len(r) for r in rows}) != 1 or len(rows[0]) < 3:
        raise ValueError("a layout picture must be >= 3 rows of equal length >= 3")
    start, start_dir = None, None
    for y, row in enumerate(rows):
        for x, ch in enumerate(row):
            if ch in _AGENT_DIRS:
                if start is not None:
                    raise ValueError("a layout picture may mark only one agent start")
                start, start_dir = (x, y), _AGENT_DIRS[ch]
            elif ch not in "W. " and ch not in _LETTER_TO_COLOUR:
                raise ValueError(
                    f"unknown layout character {ch!r} at (x={x}, y={y}); legend: 'W' wall, "
                    f"'.' empty, {_LETTER_TO_COLOUR} balls, {list(_AGENT_DIRS)} agent"
                )
    return rows, start, start_dir


class ReefGridEnv(MiniGridEnv):
    """
    ## Description

    The paper's Minigrid reef toy. Organisms are coloured balls, five of each of six colours,
    every colour inside its own 3 x 4 area of a 13 x 13 grid (11 x 11 inside the walls). The
    context says which colour(s) are of interest. The agent must move next to every ball of
    interest (which counts it as found and collects it: it disappears) without running into a
    wall or a ball of another colour.

    Layouts: ``layout="fixed"`` places the balls as in :data:`FIXED_LAYOUT` at every reset;
    ``layout="random"`` draws each colour's balls uniformly (without repeats) from its area
    (:data:`AREAS`) at every reset, with ``self.np_random``. A picture (sequence of strings,
    legend at :data:`FIXED_LAYOUT`) gives a hand-made layout of any size. The agent starts at
    the centre (6, 6) facing up, next to no area.

    ## Mission Space

    "find the {colour} organisms" (not part of the observation: the context is).

    ## Action Space

    | Num | Name    | Action       |
    |-----|---------|--------------|
    | 0   | left    | Turn left    |
    | 1   | right   | Turn right   |
    | 2   | forward | Move forward |

    (Minigrid's own numbering, restricted to its first three actions.)

    ## Observation Encoding

    A flat float32 ``Box(0, 1, (V*V*7 + 4,))``; with the default ``agent_view_size`` V = 7
    that is (347,). The first V*V*7 entries are the agent's V x V view, C-ordered as
    ``(vx, vy, channel)`` exactly like Minigrid's ``obs["image"]`` (``vx`` left to right
    across the view, ``vy`` from the farthest row, 0, to the agent's row, V-1; the agent sits at
    ``(V // 2, V - 1)``). Channel 0 is "wall", channels 1-6 "ball of colour k" in the paper's
    order (red, blue, green, yellow, purple, grey); an empty cell is all zeros. Walls do not
    block the view (``see_through_walls=True``; the only walls are the border, and Minigrid
    shows cells outside the grid as walls). The last 4 entries one-hot the direction
    (0 right/+x, 1 down/+y, 2 left/-x, 3 up/-y). Wrap with
    :class:`reef_sb3.ContextObservation` to append the (6,) context.

    ## Context

    ``c`` in {0, 1}^6 over (red, blue, green, yellow, purple, grey); at least one 1. Give it as
    ``context=`` (a vector or a colour name such as ``"red"`` / ``"red+blue"``), per episode
    with ``reset(options={"context": ...})`` (also a :class:`~reef_sb3.tasks.Task`), or let
    ``tasks=`` (a task-set name such as ``"reef_grid/train"``, a ``TaskSet``, a sampler...)
    draw one at every reset; ``info["task"]`` names it. Precedence at reset:
    ``options["context"]``, then ``tasks``, then the current context.

    ## Rewards

    - ``find_reward`` (default 10) per ball of interest found by a forward move (the agent
      ends the move next to it, 4-neighbourhood) -- or bumped into, which only a hand-made
      layout allows;
    - ``success_reward`` (default +1000) instead, on the move that finds the last one;
    - ``fail_reward`` (default -1000) for moving into a wall or a ball of another colour.

    With five balls of interest the best return is 4 * 10 + 1000 = 1040. No step penalty.

    ## Termination

    1. Success: every ball of interest is found (``info["is_success"]``).
    2. Failure: a forward move into a wall or a wrong ball (``info["failure_reason"]`` is
       ``"wall"`` or ``"wrong_organism"``; ``""`` otherwise).
    3. Truncation at ``max_steps`` (default 100; a greedy BFS agent needs <= 17 steps).

    ## Registered Configurations

    - ``ReefGrid-Fixed-v0`` (``layout="fixed"``)
    - ``ReefGrid-Random-v0`` (``layout="random"``)
    """

    SIZE: ClassVar[int] = 13
    """Side of the default layouts [cells], walls included."""
    AGENT_START: ClassVar[tuple[int, int]] = (6, 6)
    AGENT_START_DIR: ClassVar[int] = 3
    N_ACTIONS: ClassVar[int] = 3
    ACTION_NAMES: ClassVar[tuple[str, ...]] = ("left", "right", "forward")
    N_CHANNELS: ClassVar[int] = 1 + len(GRID_COLOURS)

    def __init__(
        self,
        layout: str | Sequence[str] = "fixed",
        context: Any = "red",
        tasks: Any = None,
        find_reward: float = 10.0,
        success_reward: float = 1000.0,
        fail_reward: float = -1000.0,
        balls_per_colour: int = 5,
        max_steps: int = 100,
        agent_view_size: int = 7,
        agent_start_pos: tuple[int, int] | None = None,
        agent_start_dir: int | None = None,
        **kwargs: Any,
    ) -> None:
        """
        :param layout: ``"fixed"``, ``"random"``, or a picture (sequence of equal-length strings;
            legend at :data:`FIXED_LAYOUT`), which is used as a fixed layout.
        :param context: initial (6,) context or colour name(s); see the class docstring.
        :param tasks: task source drawn from at every reset (``resolve_tasks``), or None.
        :param find_reward: reward per ball of interest found.
        :param success_reward: reward of the step that finds the last ball of interest.
        :param fail_reward: reward of running into a wall or a ball of another colour.
        :param balls_per_colour: balls of each colour in the random layout (1..12).
        :param max_steps: truncation limit [steps].
        :param agent_view_size: side V of the agent's view (odd, >= 3).
        :param agent_start_pos: start cell (x, y); default the picture's marker or (6, 6).
        :param agent_start_dir: start direction (0 right, 1 down, 2 left, 3 up); default up.
        :param kwargs: passed on to ``MiniGridEnv`` (``render_mode``, ``tile_size``, ...).
        """
        for bad in ("grid_size", "width", "height", "see_through_walls", "mission_space"):
            if bad in kwargs:
                raise TypeError(f"ReefGridEnv sets {bad!r} itself; give a layout picture instead")
        if isinstance(layout, str):
            if layout not in ("fixed", "random"):
                raise ValueError(f"layout must be 'fixed', 'random' or a picture, got {layout!r}")
            self.layout = layout
            picture = FIXED_LAYOUT
        else:
            self.layout = "custom"
            picture = tuple(layout)
        self._picture, pic_start, pic_dir = _parse_layout(picture)
        if self.layout == "random":
            # the random layout draws every ball itself: keep only walls and the agent marker
            self._picture = [
                "".join("." if ch in _LETTER_TO_COLOUR else ch for ch in row)
                for row in self._picture
            ]
            if not 1 <= int(balls_per_colour) <= min(w * h for _, _, w, h in AREAS.values()):
                raise ValueError(f"balls_per_colour must be in 1..12, got {balls_per_colour}")
        self.balls_per_colour = int(balls_per_colour)
        self.agent_start_pos = tuple(
            agent_start_pos if agent_start_pos is not None else (pic_start or self.AGENT_START)
        )
        self.agent_start_dir = int(
            agent_start_dir
            if agent_start_dir is not None
            else (pic_dir if pic_dir is not None else self.AGENT_START_DIR)
        )
        if self.agent_start_dir not in range(4):
            raise ValueError(f"agent_start_dir must be 0..3, got {agent_start_dir}")
        self.find_reward = float(find_reward)
        self.success_reward = float(success_reward)
        self.fail_reward = float(fail_reward)

        super().__init__(
            mission_space=MissionSpace(
                mission_func=self._gen_mission, ordered_placeholders=[list(GRID_COLOURS)]
            ),
            width=len(self._picture[0]),
            height=len(self._picture),
            max_steps=int(max_steps),
            see_through_walls=True,
            agent_view_size=agent_view_size,
            **kwargs,
        )
        sx, sy = self.agent_start_pos
        inside = 0 <= sx < self.width and 0 <= sy < self.height
        if not inside or self._picture[sy][sx] not in ". " + "".join(_AGENT_DIRS):
            raise ValueError(f"agent start {self.agent_start_pos} is not an empty cell")

        self.action_space = spaces.Discrete(self.N_ACTIONS)
        view = self.agent_view_size
        self._n_image = view * view * self.N_CHANNELS
        self.observation_space = spaces.Box(0.0, 1.0, (self._n_image + 4,), dtype=np.float32)
        self.context_space = spaces.Box(0.0, 1.0, (GRID_CONTEXT_DIM,), dtype=np.float32)
        self.reward_range = (self.fail_reward, max(self.success_reward, self.find_reward))

        # cell code -> (7,) channel one-hot (row 0 = empty = all zeros)
        self._code_onehot = np.eye(self.N_CHANNELS + 1, dtype=np.float32)[:, 1:]
        self._dir_onehot = np.eye(4, dtype=np.float32)
        # view gather offsets per direction: world = agent + fwd * (V-1-vy) + right * (vx - V//2)
        self._pad = view - 1
        vx, vy = np.meshgrid(np.arange(view), np.arange(view), indexing="ij")
        self._view_x, self._view_y = [], []
        for dx, dy in _DIR_VEC:
            rx, ry = -dy, dx
            ahead, side = view - 1 - vy, vx - view // 2
            self._view_x.append(self._pad + dx * ahead + rx * side)
            self._view_y.append(self._pad + dy * ahead + ry * side)
        self._cells = np.full(
            (self.width + 2 * self._pad, self.height + 2 * self._pad), WALL, dtype=np.int8
        )

        self._tasks = resolve_tasks(tasks, context_dim=GRID_CONTEXT_DIM)
        for task in self._tasks if isinstance(self._tasks, Sequence) else ():
            self._parse_context(task.context, name=f"task {task.name!r}")
        self._set_context(context)
        self._found = 0
        self._n_targets = 0
        self._success = False
        self._reset_done = False

    # ----------------------------------------------------------------------------------------
    # Context
    # ----------------------------------------------------------------------------------------
    @property
    def context(self) -> np.ndarray:
        """(6,) float32 copy of the current context (mask over red, blue, green, yellow,
        purple, grey)."""
        return self._context.copy()

    @property
    def task_name(self) -> str:
        """Name of the current task (the sampled task's, else the colours of interest)."""
        return self._task_name

    @staticmethod
    def _parse_context(value: Any, name: str = "context") -> np.ndarray:
        """Validate a context: a colour name, colour names, or a (6,) 0/1 vector with >= one 1."""
        is_names = isinstance(value, Sequence) and all(isinstance(v, str) for v in value)
        if isinstance(value, str) or (is_names and len(value) > 0):
            return context_from_colours(value)
        ctx = validate_context(value, GRID_CONTEXT_DIM, name=name)
        check_interest_mask(ctx, GRID_COLOURS, "colour")
        return ctx

    def _set_context(self, value: Any, name: str | None = None) -> None:
        if isinstance(value, Task):
            value, name = value.context, name or value.name
        self._context = self._parse_context(value)
        colours = [c for c, m in zip(GRID_COLOURS, self._context, strict=True) if m]
        self._task_name = name or "+".join(colours)
        # is_target[code]: is a cell of this code a ball of interest?
        self._is_target = [False, False] + [bool(m) for m in self._context]
        self.mission = self._gen_mission("+".join(colours))

    @staticmethod
    def _gen_mission(colour: str) -> str:
        return f"find the {colour} organisms"

    # ----------------------------------------------------------------------------------------
    # Layout
    # ----------------------------------------------------------------------------------------
    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        for y, row in enumerate(self._picture):
            for x, ch in enumerate(row):
                if ch == "W":
                    self.grid.set(x, y, Wall())
                elif ch in _LETTER_TO_COLOUR:
                    self.put_obj(Ball(_LETTER_TO_COLOUR[ch]), x, y)
        if self.layout == "random":
            for colour in GRID_COLOURS:
                x0, y0, w, h = AREAS[colour]
                cells = self.np_random.choice(w * h, size=self.balls_per_colour, replace=False)
                for k in sorted(int(i) for i in cells):
                    self.put_obj(Ball(colour), x0 + k % w, y0 + k // w)
        self.agent_pos = self.agent_start_pos
        self.agent_dir = self.agent_start_dir

    def _sync_cells(self) -> None:
        """Rebuild the numpy cell codes from ``self.grid`` (after ``_gen_grid``)."""
        pad = self._pad
        self._cells.fill(WALL)
        inner = self._cells[pad : pad + self.width, pad : pad + self.height]
        inner.fill(EMPTY)
        for idx, obj in enumerate(self.grid.grid):
            if obj is None:
                continue
            x, y = idx % self.width, idx // self.width
            if obj.type == "wall":
                inner[x, y] = WALL
            elif obj.type == "ball" and obj.color in GRID_COLOURS:
                inner[x, y] = BALL0 + GRID_COLOURS.index(obj.color)
            else:
                raise ValueError(f"ReefGridEnv supports walls and balls only, got {obj.type}")

    # ----------------------------------------------------------------------------------------
    # Gymnasium API
    # ----------------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset; draws the task (if ``tasks``) and then the layout (if random) from
        ``self.np_random``.

        :param options: ``{"context": vector | colour name(s) | Task}`` fixes this episode's
            context (it stays the env's context until changed).
        :return: ``(obs (347,) float32, info)``; info has ``task``, ``found``, ``n_targets``.
        """
        gym.Env.reset(self, seed=seed)
        unknown = sorted(set(options or {}) - {"context"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: ['context']")
        if options and options.get("context") is not None:
            self._set_context(options["context"])
        elif self._tasks is not None:
            task = self._tasks.sample(self.np_random)
            self._set_context(task.context, name=task.name)

        self.agent_pos, self.agent_dir = (-1, -1), -1
        self._gen_grid(self.width, self.height)
        self.agent_pos = tuple(int(v) for v in self.agent_pos)
        self.agent_dir = int(self.agent_dir)
        self.carrying = None
        self.step_count = 0
        self._sync_cells()
        pad = self._pad
        ax, ay = self.agent_pos
        if self._cells[ax + pad, ay + pad] != EMPTY:
            raise ValueError(f"the agent starts on an occupied cell {self.agent_pos}")
        self._n_targets = int(np.asarray(self._is_target)[self._cells].sum())
        if self._n_targets == 0:
            raise ValueError(f"the layout has no ball of the colours of interest ({self.mission})")
        self._found = 0
        self._success = False
        self._reset_done = True
        if self.render_mode == "human":
            self.render()
        return self._obs(), self._info("")

    def step(
        self, action: int | np.integer
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """One step: 0 turn left, 1 turn right, 2 forward (see the class docstring).

        :raises gymnasium.error.ResetNeeded: before the first ``reset``.
        :raises ValueError: an action that is not an integer in [0, 3) (a bool, a float, a
            string, 3).
        """
        if not self._reset_done:
            raise ResetNeeded("ReefGridEnv.step() called before reset(): call reset() first")
        a = discrete_action(action, self.ACTION_NAMES, "ReefGrid")
        self.step_count += 1
        reward, terminated, failure, found = 0.0, False, "", 0
        cells, pad, is_target = self._cells, self._pad, self._is_target

        if a == 0:
            self.agent_dir = (self.agent_dir - 1) % 4
        elif a == 1:
            self.agent_dir = (self.agent_dir + 1) % 4
        else:
            ax, ay = self.agent_pos
            dx, dy = _DIR_VEC[self.agent_dir]
            fx, fy = ax + dx, ay + dy
            code = int(cells[fx + pad, fy + pad])
            if code == EMPTY:
                self.agent_pos = (fx, fy)
                for nx, ny in ((fx + 1, fy), (fx - 1, fy), (fx, fy + 1), (fx, fy - 1)):
                    if is_target[int(cells[nx + pad, ny + pad])]:
                        self._collect(nx, ny)
                        found += 1
            elif is_target[code]:  # bumped into a ball of interest: collect it, stay put
                self._collect(fx, fy)
                found = 1
            else:
                failure = "wall" if code == WALL else "wrong_organism"
                reward, terminated = self.fail_reward, True

        if found:
            self._found += found
            if self._found >= self._n_targets:
                self._success = True
                reward, terminated = self.success_reward, True
            else:
                reward = self.find_reward * found
        truncated = not terminated and self.step_count >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, terminated, truncated, self._info(failure)

    def _collect(self, x: int, y: int) -> None:
        self._cells[x + self._pad, y + self._pad] = EMPTY
        self.grid.set(x, y, None)

    def _obs(self) -> np.ndarray:
        """(V*V*7 + 4,) float32: the one-hot view and the one-hot direction."""
        d = self.agent_dir
        ax, ay = self.agent_pos
        codes = self._cells[self._view_x[d] + ax, self._view_y[d] + ay]
        obs = np.empty(self._n_image + 4, dtype=np.float32)
        obs[: self._n_image] = self._code_onehot[codes].ravel()
        obs[self._n_image :] = self._dir_onehot[d]
        return obs

    def _info(self, failure: str) -> dict[str, Any]:
        return {
            "task": self._task_name,
            "found": self._found,
            "n_targets": self._n_targets,
            "is_success": self._success,
            "failure_reason": failure,
        }

    # ----------------------------------------------------------------------------------------
    # Helpers
    # ----------------------------------------------------------------------------------------
    def ball_positions(self) -> dict[str, list[tuple[int, int]]]:
        """Current ball cells ``{colour: [(x, y), ...]}`` (every colour, sorted by (y, x))."""
        pad = self._pad
        inner = self._cells[pad : pad + self.width, pad : pad + self.height]
        out: dict[str, list[tuple[int, int]]] = {}
        for k, colour in enumerate(GRID_COLOURS):
            xs, ys = np.nonzero(inner == BALL0 + k)
            out[colour] = sorted(zip(xs.tolist(), ys.tolist(), strict=True), key=lambda p: p[::-1])
        return out

    def layout_picture(self) -> list[str]:
        """The current grid as a layout picture (legend at :data:`FIXED_LAYOUT`)."""
        pad = self._pad
        inner = self._cells[pad : pad + self.width, pad : pad + self.height]
        chars = {EMPTY: ".", WALL: "W"}
        chars.update({BALL0 + k: _COLOUR_TO_LETTER[c] for k, c in enumerate(GRID_COLOURS)})
        rows = [[chars[int(inner[x, y])] for x in range(self.width)] for y in range(self.height)]
        ax, ay = self.agent_pos
        rows[ay][ax] = ">v<^"[self.agent_dir]
        return ["".join(r) for r in rows]
