"""``ReefAUV-v0``: a torpedo AUV searching a reef for organisms of interest (docs/design.md).

Gymnasium API only; the task's rules (constants, checks, spaces, config, observation/reward
kernels) are in :mod:`reef_sb3.envs.reef_auv_task`, shared with the batched env
:class:`reef_sb3.envs.reef_auv_vec.ReefAUVVecEnv`; the vehicle physics is in
:mod:`reef_sb3.envs.torpedo`, the organisms and the detector in
:mod:`reef_sb3.envs.organisms`, the picture in :mod:`reef_sb3.envs.reef_render`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from pybullet_utils.bullet_client import BulletClient

from reef_sb3.envs.checks import discrete_action
from reef_sb3.envs.currents import CurrentProcess, CurrentVariation, start_current_process
from reef_sb3.envs.organisms import QUADRANT_NAMES, TYPE_NAMES, OrganismField
from reef_sb3.envs.reef_auv_task import (
    ACTIONS,
    CONTEXT_DIM,
    CONTEXT_SPACE,
    FAILURE_REASONS,
    MAX_CURRENT,
    MAX_VERTICAL_CURRENT,
    OBSERVATION_DIM,
    OBSERVATION_LAYOUT,
    ReefAUVConfig,
    check_task_contexts,
    episode_task,
    initial_context,
    observe_vehicle,
    task_variation,
    validate_auv_context,
)
from reef_sb3.envs.torpedo import TorpedoAUV
from reef_sb3.envs.torpedo_loads import actuator_command
from reef_sb3.tasks import resolve_tasks


class ReefAUVEnv(gym.Env[np.ndarray, np.int64]):
    """A torpedo AUV over a reef floor with organisms of four types, under a water current.

    ## Description
    The vehicle starts at the origin, ``altitude`` above a flat seabed, heading
    ``start_heading_deg``, level and moving with the water: its velocity over ground is the
    horizontal current (so the first steps do not drag it sideways and roll it). Each type of
    organism lives in its own disc-shaped area; the task (context) says which types are of
    interest and what the current is. An oracle detector reports organisms within
    ``detection_radius`` in four body-frame quadrants.

    ## Action space
    ``Discrete(5)``, each held for ``1 / ctrl_freq`` s (0.5 s):

    | 0 forward | 1 turn right | 2 turn left | 3 backward | 4 no-op |

    forward: thrust +``thrust_fraction`` of max, fins neutral; turn right/left: rudder at
    +-``fin_angle_deg`` (clockwise / counter-clockwise seen from above) with the same thrust;
    backward: thrust -``thrust_fraction`` (reverse thrust de-rated, see ``TorpedoParams``);
    no-op: no thrust, fins neutral.

    ## Observation space
    ``Box(43,)`` float32 (raw SI values; divided by fixed scales with
    ``normalize_observation=True``, see :attr:`ReefAUVConfig.observation_scale`), blocks in
    :data:`OBSERVATION_LAYOUT` order: ``x`` (2) position
    relative to the start, world frame [m]; ``r`` (2) heading ``(cos psi, sin psi)``; ``v`` (2)
    velocity over ground, world frame [m/s]; ``t`` (1) time [s]; ``p`` (4) fraction of each
    type undetected; ``l`` (16) organisms in range and ``n`` (16) newly detected ones, both
    indexed ``type * 4 + quadrant`` (types red, blue, green, black; quadrants front-right,
    front-left, back-right, back-left).

    ## Context
    ``c = (c_x, c_y, c_z, o_red, o_blue, o_green, o_black)``: current in the world frame
    [m/s] (|c_x|, |c_y| <= :data:`MAX_CURRENT`, |c_z| <= :data:`MAX_VERTICAL_CURRENT`, what
    depth keeping holds) and the 0/1 mask of types of interest. Given as ``context=`` or as
    ``current=`` and ``organism_mask=``; changed per episode with
    ``reset(options={"context": c})``; drawn per episode from a task set with ``tasks=``
    (``info["task"]`` names the task; a set's contexts and options are all checked at
    construction).

    ## Time-varying current
    With ``current_variation=CurrentVariation(...)`` (or a task's ``current_variation``
    option) the current varies within the episode around the task's (its mean): it is drawn
    at reset and after every step from a generator spawned from the episode's, held through
    the next control step, and clipped to the bounds above. :attr:`context` is the current
    acting now (so :class:`reef_sb3.ContextObservation` shows it), :attr:`task_context` the
    task's; ``info["context"]`` repeats the present context (7 floats) in such episodes. A
    change of the current carries the vehicle with the water (docs/design.md).

    ## Rewards
    ``reward_success`` (+1000) when every organism of interest has been detected;
    ``reward_fail`` (-1000) when the vehicle is ``failure_distance`` (10 m) or more from the
    start; otherwise ``(n_type . c_o / |c_o|_1) * reward_new - step_penalty``.

    ## Episode end
    Terminated on success or failure; truncated after ``max_steps`` (500) steps. ``step``
    before the first ``reset`` raises ``gymnasium.error.ResetNeeded``.

    ## Arguments
    ``context``, ``tasks``, ``current``, ``organism_mask`` (above), ``render_mode``
    (``"rgb_array"`` or ``"human"``), ``render_size`` [px], and every field of
    :class:`ReefAUVConfig` as a keyword (``max_steps=``, ``vehicle=TorpedoParams(...)``, ...).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}

    def __init__(
        self,
        context: Sequence[float] | np.ndarray | None = None,
        *,
        tasks: Any = None,
        current: Sequence[float] = (0.0, 0.0, 0.0),
        organism_mask: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
        render_mode: str | None = None,
        render_size: int = 512,
        **config: Any,
    ) -> None:
        self._context = initial_context(context, current, organism_mask)
        cfg = ReefAUVConfig.from_kwargs(config, "ReefAUVEnv")
        self.config = cfg
        """The env's constants (:class:`ReefAUVConfig`)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}"
            )
        self._tasks = resolve_tasks(tasks, context_dim=CONTEXT_DIM)
        check_task_contexts(self._tasks)
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.ctrl_freq = int(cfg.ctrl_freq)
        self.pyb_freq = int(cfg.pyb_freq)
        self.substeps = cfg.substeps
        self.max_steps = int(cfg.max_steps)
        self.failure_distance = float(cfg.failure_distance)
        self.start_heading = cfg.start_heading
        self.start = np.zeros(2)
        self.organisms = OrganismField(
            cfg.counts, cfg.area_centres, cfg.area_radius, cfg.detection_radius, cfg.altitude
        )
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = cfg.observation_space()
        self.context_space = CONTEXT_SPACE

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
            self._client, cfg.vehicle_params, self.pyb_freq, cfg.altitude, visual=human
        )
        # Actuator commands (shaft speed [rev/s], rudder angle [rad]) per action.
        self._commands = [
            np.array(actuator_command(self.vehicle.constants, *pair)) for pair in cfg.action_table
        ]
        self._viewer = None
        self._track: list[tuple[float, float]] = []
        self._steps = 0
        self._task_name: str | None = None
        self._found_of_interest = 0
        self._distance = 0.0
        self._variation: CurrentVariation | None = cfg.current_variation
        self._process: CurrentProcess | None = None
        self._needs_reset = True
        self.set_context(self._context)
        self._obs = np.zeros(OBSERVATION_DIM, dtype=np.float32)

    # --- context ---------------------------------------------------------------------------
    @property
    def context(self) -> np.ndarray:
        """The context now, float32 (7,): the current acting on the vehicle (world frame,
        m/s; with a current variation, its present value) then the organism mask."""
        return self._context.copy()

    @property
    def task_context(self) -> np.ndarray:
        """The task's context, float32 (7,): as :attr:`context`, with the task's (mean)
        current."""
        return self._task_context.copy()

    def set_context(self, context: Sequence[float] | np.ndarray) -> None:
        """Change the task's context; takes effect at once (normally call it between
        episodes; a varying current goes on around the new mean)."""
        self._task_context = validate_auv_context(context)
        self._mask = self._task_context[3:] > 0
        self._n_interest = int(self._mask.sum())
        self._total_of_interest = int(self.organisms.counts[self._mask].sum())
        self._update_current(carry=False)

    def _update_current(self, carry: bool) -> None:
        """Set :attr:`context` from the task's and the current process, and give the vehicle
        its current, carrying it with the water if ``carry``."""
        context = self._task_context.copy()
        if self._process is not None:
            context[:2] = self._process.current(*context[:2].tolist())
        self._context = context
        current = tuple(context[:3].tolist())
        if carry:
            self.vehicle.change_current(current)
        else:
            self.vehicle.set_current(current)

    # --- Gymnasium API ---------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        task = episode_task(options, self._tasks, self.np_random)
        if task.options is not None:
            self._variation = task_variation(task.options, self.config.current_variation)
        self._process = None
        if task.context is not None:
            self.set_context(task.context)
        self._task_name = task.name
        self.organisms.sample(self.np_random, self.start)
        self._process = start_current_process(self._variation, self.ctrl_freq, self.np_random)
        self._update_current(carry=False)
        self.vehicle.reset(self.start, self.start_heading)
        self._steps = 0
        self._track = []
        self._needs_reset = False
        self._observe()
        return self.config.observation(self._obs), self._info(0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._client is None:
            raise RuntimeError("step() called on a closed ReefAUVEnv")
        if self._needs_reset:
            raise ResetNeeded("ReefAUVEnv.step() called before reset(): call reset() first")
        self.vehicle.actuators[2:4] = self._commands[discrete_action(action, ACTIONS, "ReefAUV-v0")]
        self.vehicle.advance(self.substeps)
        self._steps += 1
        if self._process is not None:
            self._process.advance()
            self._update_current(carry=True)
        reward, terminated, failure = self._observe()
        truncated = not terminated and self._steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        obs = self.config.observation(self._obs)
        return obs, reward, terminated, truncated, self._info(failure)

    def _observe(self) -> tuple[float, bool, int]:
        """Fill ``self._obs`` at the vehicle's state and run the detector; return the step's
        (reward, terminated, failure code)."""
        pos, orn, lin, _ = self.vehicle.raw_state()
        f = self.organisms
        reward, terminated, failure, self._found_of_interest, self._distance = observe_vehicle(
            pos, orn, lin, self._steps / self.ctrl_freq,
            f.x, f.y, f.types, f.found, f.found_per_type, f.counts, f.remaining_denominator,
            self._mask, f.range_sq, self._total_of_interest, self._n_interest,
            self.config.reward_params, self._obs,
        )  # fmt: skip
        if self.render_mode is not None:
            self._track.append((float(pos[0]), float(pos[1])))
        return reward, terminated, failure

    def _info(self, failure: int) -> dict[str, Any]:
        found_of_interest = self._found_of_interest
        info: dict[str, Any] = {
            "found": dict(zip(TYPE_NAMES, self.organisms.found_per_type.tolist(), strict=True)),
            "found_of_interest": found_of_interest,
            "is_success": found_of_interest == self._total_of_interest,
            "failure_reason": FAILURE_REASONS[failure],
            "distance_from_start": self._distance,
        }
        if self._task_name is not None:
            info["task"] = self._task_name
        if self._process is not None:
            info["context"] = tuple(self._context.tolist())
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
    "CONTEXT_SPACE",
    "FAILURE_REASONS",
    "MAX_CURRENT",
    "MAX_VERTICAL_CURRENT",
    "OBSERVATION_DIM",
    "OBSERVATION_LAYOUT",
    "QUADRANT_NAMES",
    "TYPE_NAMES",
    "CurrentVariation",
    "ReefAUVConfig",
    "ReefAUVEnv",
    "check_task_contexts",
    "episode_task",
    "initial_context",
    "validate_auv_context",
]
