"""``ReefGridVecEnv``: N ``ReefGrid-*`` episodes stepped together.

An SB3 ``VecEnv`` with the same grids, observations, rewards, seeding and infos as N separate
:class:`~reef_sb3.envs.reef_grid.ReefGridEnv` in a ``DummyVecEnv`` (tested equal, episode
for episode), without Minigrid's per-cell objects: each sub-env's grid is a row of one numpy
array of cell codes, and the moves, collections, rewards and views of every sub-env are one
compiled call per step (:func:`step_grids`, :func:`observe_grids`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from reef_sb3.envs.batched import BatchedVecEnv, check_n_envs, per_env_tasks
from reef_sb3.envs.reef_grid import (
    _DIR_VEC,
    _LETTER_TO_COLOUR,
    AREAS,
    BALL0,
    EMPTY,
    WALL,
    ReefGridEnv,
)
from reef_sb3.tasks import GRID_COLOURS, GRID_CONTEXT_DIM, Task, TaskSampler, resolve_tasks

__all__ = ["ReefGridVecEnv", "observe_grids", "step_grids"]

FAILURE_REASONS: tuple[str, ...] = ("", "wall", "wrong_organism")
"""``info["failure_reason"]`` by the failure code of :func:`step_grids`."""

_DIRECTIONS = np.array(_DIR_VEC, dtype=np.int64)


@njit(cache=True)
def step_grids(
    index: np.ndarray,
    actions: np.ndarray,
    cells: np.ndarray,
    pos: np.ndarray,
    dirs: np.ndarray,
    steps: np.ndarray,
    found: np.ndarray,
    n_targets: np.ndarray,
    is_target: np.ndarray,
    directions: np.ndarray,
    pad: int,
    find_reward: float,
    success_reward: float,
    fail_reward: float,
    rewards: np.ndarray,
    terminated: np.ndarray,
    failures: np.ndarray,
    success: np.ndarray,
) -> None:
    """One step of the sub-envs ``index`` (M,), as ``ReefGridEnv.step``.

    :param actions: (N,) 0 turn left, 1 turn right, 2 forward.
    :param cells: (N, W + 2 pad, H + 2 pad) int8 cell codes (``EMPTY``, ``WALL``,
        ``BALL0 + k``) indexed ``[i, x + pad, y + pad]``, updated in place (a found ball's cell
        becomes ``EMPTY``).
    :param pos: (N, 2) agent cell (x, y); ``dirs`` (N,) its direction (0 +x, 1 +y, 2 -x,
        3 -y); ``steps``, ``found`` (N,) steps and balls of interest found this episode: all
        updated in place.
    :param n_targets: (N,) balls of interest at the reset; ``is_target`` (N, 2 + 6) bool: is a
        cell of this code a ball of interest?
    :param directions: (4, 2) the cell step (dx, dy) of each direction.
    :param rewards: ``rewards, terminated, failures, success`` (N,): outputs, entries
        ``index`` written (``failures`` by :data:`FAILURE_REASONS`).
    """
    for j in range(index.shape[0]):
        i = index[j]
        steps[i] += 1
        reward = 0.0
        term = False
        failure = 0
        got = 0
        a = actions[i]
        if a == 0:
            dirs[i] = (dirs[i] + 3) % 4
        elif a == 1:
            dirs[i] = (dirs[i] + 1) % 4
        else:
            fx = pos[i, 0] + directions[dirs[i], 0]
            fy = pos[i, 1] + directions[dirs[i], 1]
            code = cells[i, fx + pad, fy + pad]
            if code == EMPTY:
                pos[i, 0] = fx
                pos[i, 1] = fy
                for k in range(4):  # (+x, -x, +y, -y), ReefGridEnv's order
                    nx = fx + (1 if k == 0 else -1 if k == 1 else 0)
                    ny = fy + (1 if k == 2 else -1 if k == 3 else 0)
                    if is_target[i, cells[i, nx + pad, ny + pad]]:
                        cells[i, nx + pad, ny + pad] = EMPTY
                        got += 1
            elif is_target[i, code]:  # bumped into a ball of interest: collect it, stay put
                cells[i, fx + pad, fy + pad] = EMPTY
                got = 1
            else:
                failure = 1 if code == WALL else 2
                reward = fail_reward
                term = True
        if got:
            found[i] += got
            if found[i] >= n_targets[i]:
                success[i] = True
                reward = success_reward
                term = True
            else:
                reward = find_reward * got
        rewards[i] = reward
        terminated[i] = term
        failures[i] = failure


@njit(cache=True)
def observe_grids(
    index: np.ndarray,
    cells: np.ndarray,
    pos: np.ndarray,
    dirs: np.ndarray,
    view_x: np.ndarray,
    view_y: np.ndarray,
    obs: np.ndarray,
) -> None:
    """The observations of the sub-envs ``index`` (M,), as ``ReefGridEnv``'s.

    :param view_x: ``view_x, view_y`` (4, V, V): per direction, the padded cell of each view
        cell ``(vx, vy)`` relative to the agent's cell.
    :param obs: (N, V * V * 7 + 4) float32, rows ``index`` written: the view one-hot by cell
        code (channel ``code - 1``; ``EMPTY`` all zeros), C-ordered ``(vx, vy, channel)``,
        then the one-hot direction.
    """
    view = view_x.shape[1]
    n_channels = (obs.shape[1] - 4) // (view * view)
    for j in range(index.shape[0]):
        i = index[j]
        d = dirs[i]
        ax = pos[i, 0]
        ay = pos[i, 1]
        row = obs[i]
        row[:] = 0.0
        for vx in range(view):
            for vy in range(view):
                code = cells[i, view_x[d, vx, vy] + ax, view_y[d, vx, vy] + ay]
                if code != EMPTY:
                    row[(vx * view + vy) * n_channels + code - 1] = 1.0
        row[view * view * n_channels + d] = 1.0


class ReefGridVecEnv(BatchedVecEnv):
    """``n_envs`` ``ReefGrid-*`` episodes stepped together, as an SB3 ``VecEnv``.

    Sub-env ``i`` behaves exactly like ``ReefGridEnv(layout=layout, **env_kwargs)`` in a
    ``DummyVecEnv``: same grids, observations (``Box(V*V*7 + 4,)`` float32), rewards,
    terminations, truncations and infos (``task``, ``found``, ``n_targets``, ``is_success``,
    ``failure_reason`` and SB3's ``TimeLimit.truncated``), and the same draws: sub-env ``i``
    seeded with ``s`` draws the tasks and random layouts of ``ReefGridEnv.reset(seed=s)`` (its
    own generator, used in the same order). Stepping before the first :meth:`reset` raises
    ``gymnasium.error.ResetNeeded``. It does not render (use ``ReefGrid-*`` for pictures).

    :param n_envs: number of sub-envs N (>= 1).
    :param tasks: where each sub-env's task comes from:

        - ``None``: the fixed ``context``;
        - one task source shared by all, drawn per episode per sub-env from the sub-env's
          generator, as ``ReefGridEnv``'s ``tasks=``: a task-set name, a YAML path, a
          :class:`~reef_sb3.tasks.TaskSet`, a mapping, or a sampler;
        - a list, tuple or array of length N: sub-env ``i`` keeps ``tasks[i]``, a
          :class:`~reef_sb3.tasks.Task` (its name is ``info["task"]``), a (6,) context or a
          colour name such as ``"red+blue"``.
    :param context: the first context (with ``tasks=None``, the fixed one): one (6,) mask or
        colour name (``"red+blue"`` for several) for all, or N of them (an (N, 6) array, or a
        list of masks and names); default ``"red"``.
    :param seed: sub-env ``i`` is seeded with ``seed + i`` at the first :meth:`reset`.
    :param auto_reset: ``True`` (SB3's convention): a sub-env whose episode ends is reset at
        once; its last observation is ``info["terminal_observation"]``. ``False``: it is
        frozen instead (not stepped; its final observation, reward 0, ``done`` True and its
        final info with ``"frozen": True`` until the next :meth:`reset`), as
        :class:`~reef_sb3.envs.reef_auv_vec.ReefAUVVecEnv`'s.
    :param layout: ``"fixed"``, ``"random"`` or a picture, as ``ReefGridEnv``'s.
    :param render_mode: only ``None``.
    :param env_kwargs: every other argument of ``ReefGridEnv`` (``find_reward``,
        ``max_steps``, ``agent_view_size``, ``balls_per_colour``, ...), checked as it checks
        them.

    Per sub-env attributes for :meth:`get_attr`: ``context`` ((6,) float32), ``task_context``
    (the same), ``np_random`` and ``task_name``; :meth:`env_method` calls
    ``set_context(context)`` and ``get_wrapper_attr(name)``; :meth:`set_options` takes
    ``{"context": c}`` per sub-env for the next :meth:`reset`, as ``DummyVecEnv`` does.
    """

    def __init__(
        self,
        n_envs: int,
        tasks: Any = None,
        context: Any = None,
        seed: int | Sequence[int] | None = None,
        *,
        auto_reset: bool = True,
        layout: str | Sequence[str] = "fixed",
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        n = check_n_envs(n_envs)
        if render_mode is not None:
            raise ValueError(
                f"ReefGridVecEnv does not render (render_mode={render_mode!r}); use ReefGrid-*"
            )
        # One single env checks every argument and holds the constants: the layout picture,
        # the start, the rewards, the view's gather offsets.
        self.template = ReefGridEnv(layout=layout, **env_kwargs)
        """A ``ReefGridEnv`` with this env's arguments (never stepped): its constants."""
        t = self.template
        self.layout = t.layout
        self.render_mode = None
        self.auto_reset = bool(auto_reset)
        self.max_steps = int(t.max_steps)
        self.context_space = t.context_space

        self._samplers: list[TaskSampler | None]
        if isinstance(tasks, list | tuple | np.ndarray):
            if context is not None:
                raise ValueError("give either a task per sub-env (tasks=[...]) or context=")
            contexts, self._samplers = per_env_tasks(
                n, tasks, ReefGridEnv._parse_context, self._one_task_set
            )
            names: list[str | None] = [
                task.name if isinstance(task, Task) else None for task in tasks
            ]
        else:
            shared = resolve_tasks(tasks, context_dim=GRID_CONTEXT_DIM)
            self._check_set(shared, "tasks")
            self._samplers = [shared] * n
            contexts, names = self._initial_contexts(n, context), [None] * n

        self._pad = t._pad
        self._base_cells = _picture_cells(t._picture, self._pad)
        self._view_x = np.stack(t._view_x).astype(np.int64)
        self._view_y = np.stack(t._view_y).astype(np.int64)
        self._cells = np.repeat(self._base_cells[None], n, axis=0)
        self._pos = np.zeros((n, 2), dtype=np.int64)
        self._dirs = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._found = np.zeros(n, dtype=np.int64)
        self._n_targets = np.zeros(n, dtype=np.int64)
        self._success = np.zeros(n, dtype=bool)
        self._failures = np.zeros(n, dtype=np.int64)
        self._contexts = np.zeros((n, GRID_CONTEXT_DIM), dtype=np.float32)
        self._task_contexts = self._contexts  # the grid's context does not vary in an episode
        self._is_target = np.zeros((n, BALL0 + len(GRID_COLOURS)), dtype=bool)
        self._task_names = [""] * n
        for i, (c, name) in enumerate(zip(contexts, names, strict=True)):
            self._set_context(i, c, name)
        self._obs = np.zeros((n, t.observation_space.shape[0]), dtype=np.float32)
        self._ended = np.zeros(n, dtype=bool)
        self._frozen_infos: list[dict[str, Any]] = [{} for _ in range(n)]
        self._active = np.arange(n)
        self._actions: np.ndarray | None = None
        self._needs_reset = True
        self._closed = False
        super().__init__(n, t.observation_space, t.action_space)
        if seed is not None:
            self.seed(seed)

    # --- construction helpers ----------------------------------------------------------------
    @staticmethod
    def _check_set(sampler: TaskSampler | None, name: str) -> None:
        """Every context of a finite task set checked now, as ``ReefGridEnv`` does."""
        for task in sampler if isinstance(sampler, Sequence) else ():
            ReefGridEnv._parse_context(task.context, name=f"{name}: task {task.name!r}")

    @staticmethod
    def _one_task_set(task: Task) -> TaskSampler | None:
        sampler = resolve_tasks(task, context_dim=GRID_CONTEXT_DIM)
        ReefGridVecEnv._check_set(sampler, "tasks")
        return sampler

    @staticmethod
    def _initial_contexts(n: int, context: Any) -> list[np.ndarray]:
        if context is None:
            return [ReefGridEnv._parse_context("red")] * n
        per_env = isinstance(context, np.ndarray) and context.ndim == 2
        if isinstance(context, list | tuple):
            per_env = bool(context) and all(
                isinstance(row, str | list | tuple | np.ndarray) for row in context
            )
        if not per_env:
            return [ReefGridEnv._parse_context(context)] * n
        rows = list(context)
        if len(rows) != n:
            raise ValueError(
                f"context must be one (6,) context or colour name (several colours: "
                f"'red+blue'), or n_envs={n} of them; got {len(rows)}"
            )
        return [ReefGridEnv._parse_context(row, name=f"context[{i}]") for i, row in enumerate(rows)]

    # --- contexts -----------------------------------------------------------------------------
    @property
    def task_names(self) -> list[str]:
        """Each sub-env's task name now (``ReefGridEnv.task_name``)."""
        return list(self._task_names)

    def _set_context(self, i: int, value: Any, name: str | None = None) -> None:
        """``ReefGridEnv._set_context`` for sub-env ``i``."""
        if isinstance(value, Task):
            value, name = value.context, name or value.name
        context = ReefGridEnv._parse_context(value)
        self._contexts[i] = context
        self._is_target[i, BALL0:] = context > 0
        self._task_names[i] = name or "+".join(
            c for c, m in zip(GRID_COLOURS, context, strict=True) if m
        )

    def set_context(self, context: Any, indices: VecEnvIndices = None) -> None:
        """Set the context of the sub-envs ``indices`` (all by default) for their next episode
        (``ReefGridEnv.reset(options={"context": ...})`` does it at a reset)."""
        for i in self._get_indices(indices):
            self._set_context(i, context)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """:class:`~reef_sb3.envs.batched.BatchedVecEnv`'s, and ``task_name`` per sub-env."""
        if attr_name == "task_name":
            return [self._task_names[i] for i in self._get_indices(indices)]
        return super().get_attr(attr_name, indices)

    # --- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every sub-env (un-freezing frozen ones), with the seeds of :meth:`seed` and
        the options of :meth:`set_options` if given; return the (N, V*V*7 + 4) observations."""
        index = self._reset_all()
        observe_grids(
            index, self._cells, self._pos, self._dirs, self._view_x, self._view_y, self._obs
        )
        self.reset_infos = self._infos(list(range(self.num_envs)), failures=False)
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._check_actions(actions, ReefGridEnv.ACTION_NAMES, "ReefGrid")

    def step_wait(self) -> VecEnvStepReturn:
        actions = self._pending_actions()
        index, t = self._active, self.template
        n = self.num_envs
        rewards = np.zeros(n, dtype=np.float32)
        terminated = np.zeros(n, dtype=bool)
        step_grids(
            index, actions, self._cells, self._pos, self._dirs, self._steps, self._found,
            self._n_targets, self._is_target, _DIRECTIONS, self._pad, t.find_reward,
            t.success_reward, t.fail_reward, rewards, terminated, self._failures, self._success,
        )  # fmt: skip
        observe_grids(
            index, self._cells, self._pos, self._dirs, self._view_x, self._view_y, self._obs
        )
        ended = self._ended
        truncated = ~terminated & (self._steps >= self.max_steps) & ~ended
        dones = terminated | truncated | ended
        truncated_list = truncated.tolist()
        infos = self._infos(list(range(n)), failures=True)
        for i, frozen in enumerate(ended.tolist()):
            if frozen:
                infos[i] = dict(self._frozen_infos[i])
            else:
                infos[i]["TimeLimit.truncated"] = truncated_list[i]
        finished = np.flatnonzero(dones & ~ended)
        for i in finished.tolist():
            infos[i]["terminal_observation"] = self._obs[i].copy()
        if len(finished):
            if self.auto_reset:
                for i in finished.tolist():
                    self._reset_one(i, None, {})
                observe_grids(
                    finished, self._cells, self._pos, self._dirs, self._view_x, self._view_y,
                    self._obs,
                )  # fmt: skip
                done_list = finished.tolist()
                for i, info in zip(done_list, self._infos(done_list, False), strict=True):
                    self.reset_infos[i] = info
            else:
                for i in finished.tolist():
                    frozen_info = {k: v for k, v in infos[i].items() if k != "terminal_observation"}
                    frozen_info["frozen"] = True
                    self._frozen_infos[i] = frozen_info
                self._ended = dones
                self._active = np.flatnonzero(~self._ended)
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        """Close the template env (idempotent); the env cannot step again."""
        self._closed = True
        self.template.close()

    # --- internals -------------------------------------------------------------------------------
    def _reset_one(self, i: int, seed: int | None, options: dict[str, Any] | None) -> None:
        """``ReefGridEnv.reset`` for sub-env ``i`` before its observation, in its order."""
        rng = self._rng(i, seed)
        unknown = sorted(set(options or {}) - {"context"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: ['context']")
        if options and options.get("context") is not None:
            self._set_context(i, options["context"])
        elif self._samplers[i] is not None:
            task = self._samplers[i].sample(rng)
            self._set_context(i, task.context, name=task.name)
        t, pad = self.template, self._pad
        cells = self._cells[i]
        cells[:] = self._base_cells
        if self.layout == "random":
            inner = cells[pad:, pad:]
            for k, colour in enumerate(GRID_COLOURS):
                x0, y0, w, h = AREAS[colour]
                drawn = rng.choice(w * h, size=t.balls_per_colour, replace=False)
                for c in sorted(int(v) for v in drawn):
                    inner[x0 + c % w, y0 + c // w] = BALL0 + k
        ax, ay = t.agent_start_pos
        if cells[ax + pad, ay + pad] != EMPTY:
            raise ValueError(f"the agent starts on an occupied cell {t.agent_start_pos}")
        self._n_targets[i] = int(self._is_target[i][cells].sum())
        if self._n_targets[i] == 0:
            colours = "+".join(c for c, m in zip(GRID_COLOURS, self._contexts[i], strict=True) if m)
            raise ValueError(
                f"the layout has no ball of the colours of interest (find the {colours} organisms)"
            )
        self._pos[i] = t.agent_start_pos
        self._dirs[i] = t.agent_start_dir
        self._steps[i] = 0
        self._found[i] = 0
        self._success[i] = False
        self._failures[i] = 0

    def _infos(self, index: list[int], failures: bool) -> list[dict[str, Any]]:
        """``ReefGridEnv``'s infos of the sub-envs ``index``: this step's failure reasons if
        ``failures``, else none (a reset). The arrays are read as lists once, not per entry."""
        found, targets = self._found.tolist(), self._n_targets.tolist()
        success, codes = self._success.tolist(), self._failures.tolist()
        names = self._task_names
        return [
            {
                "task": names[i],
                "found": found[i],
                "n_targets": targets[i],
                "is_success": success[i],
                "failure_reason": FAILURE_REASONS[codes[i] if failures else 0],
            }
            for i in index
        ]


def _picture_cells(picture: Sequence[str], pad: int) -> np.ndarray:
    """(W + 2 pad, H + 2 pad) int8 cell codes of a layout picture (legend at
    :data:`~reef_sb3.envs.reef_grid.FIXED_LAYOUT`), ``WALL`` outside it; the agent marker is
    an empty cell."""
    width, height = len(picture[0]), len(picture)
    cells = np.full((width + 2 * pad, height + 2 * pad), WALL, dtype=np.int8)
    for y, row in enumerate(picture):
        for x, ch in enumerate(row):
            if ch == "W":
                code = WALL
            elif ch in _LETTER_TO_COLOUR:
                code = BALL0 + GRID_COLOURS.index(_LETTER_TO_COLOUR[ch])
            else:
                code = EMPTY
            cells[x + pad, y + pad] = code
    return cells
