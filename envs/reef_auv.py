"""``ReefAUV-v0``: a torpedo AUV searching a reef for organisms of interest (SPEC section 2).

Gymnasium API only; the vehicle physics is in :mod:`reef_sb3.envs.torpedo`, the organisms
and the detector in :mod:`reef_sb3.envs.organisms`, the picture in
:mod:`reef_sb3.envs.reef_render`.
"""

from __future__ import annotations

import math
import operator
import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet
from gymnasium import spaces
from pybullet_utils.bullet_client import BulletClient

from reef_sb3.envs.organisms import QUADRANT_NAMES, TYPE_NAMES, OrganismField
from reef_sb3.envs.torpedo import TorpedoAUV
from reef_sb3.envs.torpedo_params import TorpedoParams
from reef_sb3.tasks import check_interest_mask, resolve_tasks, validate_context

CONTEXT_DIM = 7
"""Context ``c = (c_c, c_o)``: water current (3, world frame, m/s), organism-type mask (4)."""
MAX_CURRENT = 5.0
"""Largest accepted current component [m/s] (the vehicle makes about 1.8 m/s)."""

ACTIONS: tuple[str, ...] = ("forward", "turn_right", "turn_left", "backward", "no_op")
"""Names of the ``Discrete(5)`` actions, by index."""

OBSERVATION_LAYOUT: tuple[tuple[str, int], ...] = (
    ("x", 2),  # position relative to the start, world frame [m]
    ("r", 2),  # heading (cos psi, sin psi), psi counter-clockwise from world +x
    ("v", 2),  # horizontal velocity over ground, world frame [m/s]
    ("t", 1),  # time since reset [s]
    ("p", 4),  # fraction of each type still undetected
    ("l", 16),  # organisms within d_max, type * 4 + quadrant
    ("n", 16),  # organisms detected for the first time this step, same layout
)
"""Name and size of each observation block, in order (43 entries)."""


def validate_auv_context(context: Any) -> np.ndarray:
    """Return ``context`` as a float32 array of shape (7,), or raise ``ValueError`` naming the
    problem: not 7 finite numbers (:func:`reef_sb3.tasks.validate_context`), a current
    component beyond ``MAX_CURRENT``, a mask entry other than 0 or 1, or no organism type of
    interest."""
    c = validate_context(context, CONTEXT_DIM, name="ReefAUV-v0 context (c_x, c_y, c_z, mask)")
    current, mask = c[:3], c[3:]
    if np.any(np.abs(current) > MAX_CURRENT):
        raise ValueError(f"context current {current.tolist()} exceeds +-{MAX_CURRENT} m/s")
    check_interest_mask(mask, TYPE_NAMES, "organism type")
    return c


class ReefAUVEnv(gym.Env[np.ndarray, np.int64]):
    """A torpedo AUV over a reef floor with organisms of four types, under a water current.

    ## Description
    The vehicle starts at rest at the origin, ``altitude`` above a flat seabed, heading
    ``start_heading_deg``. Each type of organism lives in its own disc-shaped area; the task
    (context) says which types are of interest and what the current is. An oracle detector
    reports organisms within ``detection_radius`` in four body-frame quadrants.

    ## Action space
    ``Discrete(5)``, each held for ``1 / ctrl_freq`` s (0.5 s):

    | 0 forward | 1 turn right | 2 turn left | 3 backward | 4 no-op |

    forward: thrust +``thrust_fraction`` of max, fins neutral; turn right/left: rudder at
    +-``fin_angle_deg`` (clockwise / counter-clockwise seen from above) with the same thrust;
    backward: thrust -``thrust_fraction`` (reverse thrust de-rated, see ``TorpedoParams``);
    no-op: no thrust, fins neutral.

    ## Observation space
    ``Box(43,)`` float32 (raw SI values, not normalised), blocks in
    :data:`OBSERVATION_LAYOUT` order: ``x`` (2) position
    relative to the start, world frame [m]; ``r`` (2) heading ``(cos psi, sin psi)``; ``v`` (2)
    velocity over ground, world frame [m/s]; ``t`` (1) time [s]; ``p`` (4) fraction of each
    type undetected; ``l`` (16) organisms in range and ``n`` (16) newly detected ones, both
    indexed ``type * 4 + quadrant`` (types red, blue, green, black; quadrants front-right,
    front-left, back-right, back-left).

    ## Context
    ``c = (c_x, c_y, c_z, o_red, o_blue, o_green, o_black)``: current in the world frame
    [m/s] and the 0/1 mask of types of interest. Given as ``context=`` or as ``current=`` and
    ``organism_mask=``; changed per episode with ``reset(options={"context": c})``; drawn per
    episode from a task set with ``tasks=`` (``info["task"]`` names the task).

    ## Rewards
    ``reward_success`` (+1000) when every organism of interest has been detected;
    ``reward_fail`` (-1000) when the vehicle is ``failure_distance`` (10 m) or more from the
    start; otherwise ``(n_type . c_o / |c_o|_1) * reward_new - step_penalty``.

    ## Episode end
    Terminated on success or failure; truncated after ``max_steps`` (500) steps.

    :param physics_client: ``None`` for a private PyBullet client (the default).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}

    def __init__(
        self,
        context: Sequence[float] | np.ndarray | None = None,
        *,
        tasks: Any = None,
        current: Sequence[float] = (0.0, 0.0, 0.0),
        organism_mask: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
        organisms_per_type: int | Sequence[int] = 125,
        area_distance: float = 5.0,
        area_bearings_deg: Sequence[float] = (45.0, 135.0, 225.0, 315.0),
        area_radius: float = 3.0,
        detection_radius: float = 2.0,
        failure_distance: float = 10.0,
        reward_success: float = 1000.0,
        reward_fail: float = -1000.0,
        reward_new: float = 1.0,
        step_penalty: float = 0.1,
        max_steps: int = 500,
        ctrl_freq: int = 2,
        pyb_freq: int = 20,
        thrust_fraction: float = 0.5,
        fin_angle_deg: float = 45.0,
        altitude: float = 2.0,
        start_heading_deg: float = 0.0,
        vehicle: TorpedoParams | None = None,
        render_mode: str | None = None,
        render_size: int = 512,
    ) -> None:
        if context is None:
            context = (*current, *organism_mask)
        elif tuple(current) != (0.0, 0.0, 0.0) or tuple(organism_mask) != (1.0, 1.0, 1.0, 1.0):
            raise ValueError("give either context= or current=/organism_mask=, not both")
        self._context = validate_auv_context(context)
        if pyb_freq % ctrl_freq != 0 or pyb_freq <= 0 or ctrl_freq <= 0:
            raise ValueError(
                f"pyb_freq ({pyb_freq} Hz) must be a positive multiple of ctrl_freq "
                f"({ctrl_freq} Hz)"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}"
            )
        counts = np.broadcast_to(np.asarray(organisms_per_type, dtype=np.int64), (4,))
        if np.any(counts < 0):
            raise ValueError(f"organisms_per_type must be >= 0, got {organisms_per_type!r}")
        if not (0.0 < detection_radius and 0.0 < failure_distance and max_steps > 0):
            raise ValueError("detection_radius, failure_distance and max_steps must be > 0")
        if len(area_bearings_deg) != 4:
            raise ValueError("area_bearings_deg needs one bearing per type, 4 in all")

        self._tasks = resolve_tasks(tasks, context_dim=CONTEXT_DIM)
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.ctrl_freq = int(ctrl_freq)
        self.pyb_freq = int(pyb_freq)
        self.substeps = self.pyb_freq // self.ctrl_freq
        self.max_steps = int(max_steps)
        self.failure_distance = float(failure_distance)
        self.reward_success = float(reward_success)
        self.reward_fail = float(reward_fail)
        self.reward_new = float(reward_new)
        self.step_penalty = float(step_penalty)
        self.thrust_fraction = float(thrust_fraction)
        self.fin_angle_deg = float(fin_angle_deg)
        self.start_heading = math.radians(start_heading_deg)
        self.start = np.zeros(2)
        bearings = np.radians(np.asarray(area_bearings_deg, dtype=np.float64))
        centres = area_distance * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
        self.organisms = OrganismField(counts, centres, area_radius, detection_radius)
        # (thrust fraction, rudder angle in deg) per action; positive rudder turns right.
        self._action_table = (
            (self.thrust_fraction, 0.0),
            (self.thrust_fraction, self.fin_angle_deg),
            (self.thrust_fraction, -self.fin_angle_deg),
            (-self.thrust_fraction, 0.0),
            (0.0, 0.0),
        )

        self.action_space = spaces.Discrete(len(ACTIONS))
        # x never gets further than one step (< 10 m) past the failure distance; speeds are
        # bounded by the vehicle's (~2 m/s) plus the largest current.
        x_max = self.failure_distance + 10.0
        v_max = 2.0 * MAX_CURRENT
        t_max = self.max_steps / self.ctrl_freq
        n_max = np.repeat(counts, 4).astype(np.float32)
        low = np.concatenate([[-x_max, -x_max, -1, -1, -v_max, -v_max, 0], np.zeros(4 + 32)])
        high = np.concatenate([[x_max, x_max, 1, 1, v_max, v_max, t_max], np.ones(4), n_max, n_max])
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32))
        self.context_space = spaces.Box(
            np.array([-MAX_CURRENT] * 3 + [0.0] * 4, dtype=np.float32),
            np.array([MAX_CURRENT] * 3 + [1.0] * 4, dtype=np.float32),
        )

        human = render_mode == "human"
        if human and not os.environ.get("DISPLAY"):
            gym.logger.warn(
                "render_mode='human' opens PyBullet's GUI, which needs a display (DISPLAY is "
                "not set): running without a window; use render_mode='rgb_array' for images"
            )
            human = False
        self._gui = human
        self._client: BulletClient | None = BulletClient(
            connection_mode=pybullet.GUI if human else pybullet.DIRECT
        )
        self.vehicle = TorpedoAUV(
            self._client, vehicle or TorpedoParams(), self.pyb_freq, altitude, visual=human
        )
        self._viewer = None
        self._track: list[tuple[float, float]] = []
        self._steps = 0
        self._task_name: str | None = None
        self.set_context(self._context)
        self._obs = np.zeros(43, dtype=np.float32)

    # --- context ---------------------------------------------------------------------------
    @property
    def context(self) -> np.ndarray:
        """The current task context, float32 (7,): current (world, m/s) then organism mask."""
        return self._context.copy()

    def set_context(self, context: Sequence[float] | np.ndarray) -> None:
        """Change the context; takes effect at once (normally call it between episodes)."""
        self._context = validate_auv_context(context)
        self.vehicle.set_current(tuple(float(x) for x in self._context[:3]))
        self._interest = [k for k in range(4) if self._context[3 + k] > 0]
        self._total_of_interest = int(sum(self.organisms.counts[k] for k in self._interest))

    # --- Gymnasium API ---------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        unknown = sorted(set(options) - {"context"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: ['context']")
        task_name = None
        if "context" in options:  # a context vector or a Task
            context = options["context"]
            task_name = getattr(context, "name", None)
            self.set_context(getattr(context, "context", context))
        elif self._tasks is not None:
            task = self._tasks.sample(self.np_random)
            self.set_context(task.context)
            task_name = task.name
        self._task_name = task_name
        self.organisms.sample(self.np_random, self.start)
        self.vehicle.reset(self.start, self.start_heading)
        self._steps = 0
        self._track = []
        obs = self._observe()
        return obs, self._info(failure="")

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._client is None:
            raise RuntimeError("step() called on a closed ReefAUVEnv")
        try:  # ints, numpy integer scalars and 0-d integer arrays
            index = operator.index(action)
        except TypeError:
            index = -1
        if not 0 <= index < len(ACTIONS):
            raise ValueError(
                f"invalid action {action!r}: ReefAUV-v0 takes an integer in "
                f"[0, {len(ACTIONS)}) ({', '.join(ACTIONS)})"
            )
        thrust, rudder = self._action_table[index]
        self.vehicle.command(thrust, rudder)
        self.vehicle.advance(self.substeps)
        self._steps += 1
        found_before = self._found_of_interest()
        obs = self._observe()

        found = self._found_of_interest()
        failure = ""
        if found == self._total_of_interest:  # p . c_o = 0
            reward, terminated = self.reward_success, True
        elif math.hypot(float(obs[0]), float(obs[1])) >= self.failure_distance:
            reward, terminated, failure = self.reward_fail, True, "left_search_area"
        else:
            new = found - found_before  # n_type . c_o
            reward = new / len(self._interest) * self.reward_new - self.step_penalty
            terminated = False
        truncated = not terminated and self._steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), terminated, truncated, self._info(failure)

    def _found_of_interest(self) -> int:
        found = self.organisms.found_per_type
        return sum(int(found[k]) for k in self._interest)

    def _observe(self) -> np.ndarray:
        pos, heading, lin, _ = self.vehicle.state()
        xy = np.array(pos[:2])
        seen, new = self.organisms.detect(xy, heading)
        obs = self._obs
        obs[0:2] = xy - self.start
        obs[2] = math.cos(heading)
        obs[3] = math.sin(heading)
        obs[4:6] = lin[:2]
        obs[6] = self._steps / self.ctrl_freq
        obs[7:11] = self.organisms.remaining_fraction()
        obs[11:27] = seen
        obs[27:43] = new
        if self.render_mode is not None:
            self._track.append((float(pos[0]), float(pos[1])))
        return obs.copy()

    def _info(self, failure: str) -> dict[str, Any]:
        found = self.organisms.found_per_type.tolist()
        found_of_interest = sum(found[k] for k in self._interest)
        info: dict[str, Any] = {
            "found": dict(zip(TYPE_NAMES, found, strict=True)),
            "found_of_interest": found_of_interest,
            "is_success": found_of_interest == self._total_of_interest,
            "failure_reason": failure,
            "distance_from_start": math.hypot(float(self._obs[0]), float(self._obs[1])),
        }
        if self._task_name is not None:
            info["task"] = self._task_name
        return info

    # --- rendering and lifetime ------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """``rgb_array``: a top-down picture, (render_size, render_size, 3) uint8.
        ``human``: updates PyBullet's GUI camera and organism markers."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from reef_sb3.envs.reef_render import draw_top_down, update_gui

        if self.render_mode == "rgb_array":
            return draw_top_down(self, self.render_size)
        if self._gui:
            self._viewer = update_gui(self, self._viewer)
        return None

    def close(self) -> None:
        """Release the PyBullet client (idempotent)."""
        if self._client is not None:
            self._client.disconnect()
            self._client._client = -1  # BulletClient.__del__ must not disconnect again
            self._client = None
        super().close()

    @property
    def physics_client_id(self) -> int:
        """The PyBullet client id, or -1 once closed."""
        return -1 if self._client is None else self._client._client


__all__ = [
    "ACTIONS",
    "CONTEXT_DIM",
    "OBSERVATION_LAYOUT",
    "QUADRANT_NAMES",
    "TYPE_NAMES",
    "ReefAUVEnv",
    "validate_auv_context",
]
