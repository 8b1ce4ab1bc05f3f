"""The ``ReefAUV-v0`` task, shared by the single env (:mod:`reef_sb3.envs.reef_auv`) and the
batched one (:mod:`reef_sb3.envs.reef_auv_vec`), so both follow the same rules: the constants,
the context and task checks, the spaces, :class:`ReefAUVConfig` and the compiled
observation/reward kernels (docs/design.md#auv-task). The time-varying current is
:mod:`reef_sb3.envs.currents`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from numba import njit

from reef_sb3.envs.currents import CurrentVariation, finite_number
from reef_sb3.envs.organisms import TYPE_NAMES, detect_into
from reef_sb3.envs.torpedo_params import TorpedoParams
from reef_sb3.tasks import AUV_CONTEXT_DIM as CONTEXT_DIM
from reef_sb3.tasks import AUV_MAX_CURRENT as MAX_CURRENT
from reef_sb3.tasks import Task, TaskSet, check_interest_mask, validate_context

# CONTEXT_DIM (7, reef_sb3.tasks.AUV_CONTEXT_DIM): context c = (c_c, c_o), the water current
# (3, world frame, m/s) and the organism-type mask (4). MAX_CURRENT (5 m/s,
# reef_sb3.tasks.AUV_MAX_CURRENT) bounds |c_x| and |c_y|.
MAX_VERTICAL_CURRENT = 0.5
"""Largest accepted vertical current |c_z| [m/s]. The depth keeping's heave force (60 N at
most) meets the heave drag of the held vehicle at 0.56 m/s; beyond that the current carries
the vehicle off (4 m in 100 s at 0.6 m/s, 144 m at 2 m/s). At 0.5 m/s it holds the set
altitude within 20 cm (``bench/auv_physics.py``). The limit is the default vehicle's."""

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
OBSERVATION_DIM = 43
SPEED_SCALE = 2.0
"""Speed [m/s] that ``normalize_observation`` divides velocities by (the vehicle makes about
1.8 m/s at full thrust)."""

FAILURE_REASONS: tuple[str, ...] = ("", "left_search_area")
"""``info["failure_reason"]`` by failure code (0: none)."""


def validate_auv_context(context: Any) -> np.ndarray:
    """Return ``context`` as a float32 array of shape (7,), or raise ``ValueError`` naming the
    problem: not 7 finite numbers (:func:`reef_sb3.tasks.validate_context`), a horizontal
    current component beyond :data:`MAX_CURRENT`, a vertical one beyond
    :data:`MAX_VERTICAL_CURRENT`, a mask entry other than 0 or 1, or no organism type of
    interest."""
    c = validate_context(context, CONTEXT_DIM, name="ReefAUV-v0 context (c_x, c_y, c_z, mask)")
    current, mask = c[:3], c[3:]
    if np.any(np.abs(current[:2]) > MAX_CURRENT):
        raise ValueError(
            f"context current {current.tolist()} exceeds +-{MAX_CURRENT} m/s horizontally"
        )
    if abs(current[2]) > MAX_VERTICAL_CURRENT:
        raise ValueError(
            f"context vertical current c_z = {float(current[2]):g} m/s exceeds "
            f"+-{MAX_VERTICAL_CURRENT} m/s, the most the vehicle's depth keeping holds "
            "(MAX_VERTICAL_CURRENT)"
        )
    check_interest_mask(mask, TYPE_NAMES, "organism type")
    return c


def check_task_contexts(tasks: Any) -> None:
    """Validate every context and env option of a finite task set
    (:func:`validate_auv_context`, :func:`task_variation`), so a bad task stops the env's
    construction rather than the episode that draws it; a sampler's draws are checked as they
    are drawn.

    :param tasks: what :func:`reef_sb3.tasks.resolve_tasks` returned (a ``TaskSet``, another
        sampler, or None).
    :raises ValueError: a task's context or option is invalid; the message names the task.
    """
    if isinstance(tasks, TaskSet):
        for task in tasks:
            try:
                validate_auv_context(task.context)
                task_variation(task.options, None)
            except ValueError as exc:
                raise ValueError(f"task {task.name!r}: {exc}") from exc


def initial_context(
    context: Any,
    current: Sequence[float] = (0.0, 0.0, 0.0),
    organism_mask: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
) -> np.ndarray:
    """The validated (7,) context from ``context=`` or from ``current=`` and
    ``organism_mask=`` (the two ways to give it; both at once raise ``ValueError``)."""
    if context is None:
        return validate_auv_context((*current, *organism_mask))
    if tuple(current) != (0.0, 0.0, 0.0) or tuple(organism_mask) != (1.0, 1.0, 1.0, 1.0):
        raise ValueError("give either context= or current=/organism_mask=, not both")
    return validate_auv_context(context)


class EpisodeTask(NamedTuple):
    """What a ``reset`` of ``ReefAUV-v0`` was given or drew (:func:`episode_task`)."""

    context: Any
    """The episode's context (a (7,) vector, unchecked), or None: keep the last one."""
    name: str | None
    """The task's name (``info["task"]``), or None for a bare vector or no task."""
    options: Mapping[str, Any] | None
    """The task's env options (:attr:`reef_sb3.tasks.Task.options`; ``{}`` for a bare
    vector), or None: keep the last task's."""


def episode_task(
    options: dict[str, Any] | None, tasks: Any, rng: np.random.Generator
) -> EpisodeTask:
    """The task of a new episode, as ``ReefAUV-v0``'s ``reset`` picks it:
    ``options["context"]`` (a vector or a :class:`~reef_sb3.tasks.Task`), else a draw from
    ``tasks`` (a sampler, or None) with ``rng``, else none (keep the context and options).

    :raises ValueError: an option other than ``"context"``.
    """
    options = options or {}
    unknown = sorted(set(options) - {"context"})
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid: ['context']")
    if "context" in options:
        given = options["context"]
        if isinstance(given, Task):
            return EpisodeTask(given.context, given.name, given.options)
        return EpisodeTask(given, None, {})
    if tasks is not None:
        task = tasks.sample(rng)
        return EpisodeTask(task.context, task.name, task.options)
    return EpisodeTask(None, None, None)


TASK_OPTIONS: tuple[str, ...] = ("current_variation",)
"""The env options a task may carry (:attr:`reef_sb3.tasks.Task.options`)."""


def task_variation(
    options: Mapping[str, Any], default: CurrentVariation | None
) -> CurrentVariation | None:
    """The current variation of a task's episodes: its ``"current_variation"`` option where
    it has one, else ``default`` (the env's ``current_variation``).

    :raises ValueError: an option ``ReefAUV-v0`` does not know (valid: :data:`TASK_OPTIONS`),
        or a bad ``current_variation``.
    """
    unknown = sorted(set(options) - set(TASK_OPTIONS))
    if unknown:
        raise ValueError(
            f"unknown task option(s) {unknown} for ReefAUV-v0; valid: {list(TASK_OPTIONS)}"
        )
    if "current_variation" in options:
        return CurrentVariation.from_option(options["current_variation"])
    return default


CONTEXT_SPACE = spaces.Box(
    np.array([-MAX_CURRENT] * 2 + [-MAX_VERTICAL_CURRENT] + [0.0] * 4, dtype=np.float32),
    np.array([MAX_CURRENT] * 2 + [MAX_VERTICAL_CURRENT] + [1.0] * 4, dtype=np.float32),
)
"""Bounds of the (7,) context: horizontal current within +-:data:`MAX_CURRENT` m/s, vertical
within +-:data:`MAX_VERTICAL_CURRENT` m/s, mask in [0, 1]."""


_FINITE_FIELDS: dict[str, str] = {
    "area_distance": "m",
    "area_radius": "m",
    "detection_radius": "m",
    "failure_distance": "m",
    "reward_success": "",
    "reward_fail": "",
    "reward_new": "",
    "step_penalty": "",
    "thrust_fraction": "",
    "fin_angle_deg": "deg",
    "altitude": "m",
    "start_heading_deg": "deg",
}
"""The real-valued fields of :class:`ReefAUVConfig` and their units ("": none)."""


def _positive_int(name: str, value: Any, unit: str) -> int:
    """``value`` as an int, or ``ValueError`` unless it is a positive integer (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
        raise ValueError(f"{name} must be a positive integer [{unit}], got {value!r}")
    return int(value)


def _organism_counts(value: Any) -> np.ndarray:
    """(4,) int64 organisms per type from one integer or 4, each >= 1, else ``ValueError``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu" or arr.shape not in ((), (4,)) or np.any(arr < 1):
        raise ValueError(
            "organisms_per_type must be one integer >= 1 or four of them (one per type, "
            f"{list(TYPE_NAMES)}), got {value!r}"
        )
    return np.broadcast_to(arr.astype(np.int64), (4,)).copy()


@dataclass(frozen=True, eq=False)
class ReefAUVConfig:
    """Every constant of ``ReefAUV-v0`` but the task and the rendering, checked on creation
    (``ValueError`` naming the problem). :class:`ReefAUVEnv` and the batched
    :class:`~reef_sb3.envs.reef_auv_vec.ReefAUVVecEnv` take these fields as keyword
    arguments. Distances in m, angles in deg, frequencies in Hz.
    """

    organisms_per_type: int | Sequence[int] = 125
    """Organisms of each type (one integer or 4), each >= 1."""
    area_distance: float = 5.0
    """Distance of each type's area centre from the start [m]."""
    area_bearings_deg: Sequence[float] = (45.0, 135.0, 225.0, 315.0)
    """Bearing of each type's area centre, counter-clockwise from world +x [deg] (4)."""
    area_radius: float = 3.0
    """Radius of each type's disc-shaped area [m]."""
    detection_radius: float = 2.0
    """``d_max`` [m]: from ``altitude`` the detector sees the seabed disc of this radius
    around the point below the vehicle; it sees organisms within the 3-D distance
    ``sqrt(d_max**2 + altitude**2)`` of the CG (:mod:`reef_sb3.envs.organisms`)."""
    failure_distance: float = 10.0
    """Distance from the start that ends the episode with ``reward_fail`` [m]."""
    reward_success: float = 1000.0
    """Reward for having detected every organism of interest."""
    reward_fail: float = -1000.0
    """Reward for leaving the search disc."""
    reward_new: float = 1.0
    """Reward for a newly detected organism of interest (shared out over the types)."""
    step_penalty: float = 0.1
    """Subtracted from every other step's reward."""
    max_steps: int = 500
    """Steps after which the episode is truncated."""
    ctrl_freq: int = 2
    """Control frequency [Hz] (one action per ``1 / ctrl_freq`` s)."""
    pyb_freq: int = 20
    """Physics frequency [Hz], a multiple of ``ctrl_freq``. The integration is second order:
    at 20 Hz a 100 s random trajectory ends within about 25 cm of the converged one, at 40 Hz
    within 7 cm, at twice the cost per step (``bench/auv_physics.py``)."""
    thrust_fraction: float = 0.5
    """Thrust of the forward, turn and (negated) backward actions, fraction of the maximum,
    in [0, 1]."""
    fin_angle_deg: float = 45.0
    """Rudder angle of the turn actions [deg]."""
    altitude: float = 2.0
    """Height of the CG above the seabed that depth keeping holds [m], > 0."""
    start_heading_deg: float = 0.0
    """Heading at the start, counter-clockwise from world +x [deg]."""
    vehicle: TorpedoParams | None = None
    """Vehicle parameters (``None``: :class:`~reef_sb3.envs.torpedo_params.TorpedoParams()`)."""
    normalize_observation: bool = False
    """Divide each observation block by a fixed scale (:attr:`observation_scale`) so that
    every entry is of order one: the same state, in other units. ``False``: raw SI values."""
    current_variation: CurrentVariation | Mapping[str, Any] | None = None
    """The current's variation within an episode (:class:`CurrentVariation`, or a mapping of
    its fields); None: constant. A task's own ``current_variation`` option takes its place
    (:func:`task_variation`)."""

    counts: np.ndarray = field(init=False, repr=False)
    """(4,) int64 organisms per type (derived)."""
    area_centres: np.ndarray = field(init=False, repr=False)
    """(4, 2) area centres relative to the start, world frame [m] (derived)."""
    substeps: int = field(init=False, repr=False)
    """Physics steps per control step (derived)."""
    start_heading: float = field(init=False, repr=False)
    """Start heading [rad] (derived)."""
    vehicle_params: TorpedoParams = field(init=False, repr=False)
    """The vehicle parameters in use (derived)."""
    action_table: tuple[tuple[float, float], ...] = field(init=False, repr=False)
    """(thrust fraction, rudder angle [deg]) of each action, by index (derived)."""
    observation_scale: np.ndarray = field(init=False, repr=False)
    """(43,) float32 factors of the observation with ``normalize_observation`` (derived):
    ``x`` by ``1 / failure_distance``, ``v`` by ``1 / SPEED_SCALE``, ``t`` by ``1 /`` the
    episode's duration (``max_steps / ctrl_freq``), ``l`` and ``n`` by ``1 /`` the type's
    organism count (fractions of the type, as ``p`` is); ``r`` and ``p`` by 1."""
    reward_params: np.ndarray = field(init=False, repr=False)
    """(5,) float64 ``(reward_success, reward_fail, reward_new, step_penalty,
    failure_distance)`` as the reward kernel reads them (derived)."""

    def __post_init__(self) -> None:
        self._check_numbers()
        counts = _organism_counts(self.organisms_per_type)
        if self.vehicle is not None and not isinstance(self.vehicle, TorpedoParams):
            raise TypeError(f"vehicle must be a TorpedoParams, got {type(self.vehicle).__name__}")
        variation = CurrentVariation.from_option(self.current_variation)
        bearings = np.radians(np.asarray(self.area_bearings_deg, dtype=np.float64))
        centres = self.area_distance * np.stack([np.cos(bearings), np.sin(bearings)], axis=1)
        per_type = 1.0 / np.repeat(counts, 4)
        scale = np.concatenate(
            [
                np.full(2, 1.0 / self.failure_distance),
                np.ones(2),
                np.full(2, 1.0 / SPEED_SCALE),
                [self.ctrl_freq / self.max_steps],
                np.ones(4),
                per_type,
                per_type,
            ]
        )
        derived = {
            "current_variation": variation,
            "counts": counts,
            "observation_scale": scale.astype(np.float32),
            "area_centres": centres,
            "substeps": int(self.pyb_freq) // int(self.ctrl_freq),
            "start_heading": math.radians(self.start_heading_deg),
            "vehicle_params": self.vehicle or TorpedoParams(),
            # (thrust fraction, rudder angle in deg) per action; positive rudder turns right.
            "action_table": (
                (float(self.thrust_fraction), 0.0),
                (float(self.thrust_fraction), float(self.fin_angle_deg)),
                (float(self.thrust_fraction), -float(self.fin_angle_deg)),
                (-float(self.thrust_fraction), 0.0),
                (0.0, 0.0),
            ),
            # read by the reward kernel, in the order of `_outcome`
            "reward_params": np.array(
                [
                    self.reward_success,
                    self.reward_fail,
                    self.reward_new,
                    self.step_penalty,
                    self.failure_distance,
                ],
                dtype=np.float64,
            ),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def _check_numbers(self) -> None:
        """``ValueError`` naming the first bad number: frequencies and ``max_steps`` positive
        integers (``pyb_freq`` a multiple of ``ctrl_freq``), every other number finite,
        lengths positive, ``thrust_fraction`` in [0, 1]."""
        ctrl = _positive_int("ctrl_freq", self.ctrl_freq, "Hz")
        pyb = _positive_int("pyb_freq", self.pyb_freq, "Hz")
        if pyb % ctrl != 0:
            raise ValueError(f"pyb_freq ({pyb} Hz) must be a multiple of ctrl_freq ({ctrl} Hz)")
        _positive_int("max_steps", self.max_steps, "steps")
        owner = "ReefAUVConfig"
        for name in _FINITE_FIELDS:
            finite_number(owner, name, getattr(self, name), _FINITE_FIELDS[name])
        if len(self.area_bearings_deg) != 4:
            raise ValueError("area_bearings_deg needs one bearing per type, 4 in all")
        for i, bearing in enumerate(self.area_bearings_deg):
            finite_number(owner, f"area_bearings_deg[{i}]", bearing, "deg")
        for name in ("detection_radius", "failure_distance", "altitude"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0 [m], got {getattr(self, name)!r}")
        for name in ("area_distance", "area_radius"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0 [m], got {getattr(self, name)!r}")
        if not 0.0 <= self.thrust_fraction <= 1.0:
            raise ValueError(
                f"thrust_fraction must be in [0, 1] (a fraction of the maximum thrust), got "
                f"{self.thrust_fraction!r}"
            )

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any], owner: str) -> ReefAUVConfig:
        """Build from keyword arguments; an unknown name raises a ``TypeError`` that lists the
        valid ones (``owner`` names the caller in the message)."""
        valid = [f.name for f in fields(cls) if f.init]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise TypeError(f"{owner} got unknown argument(s) {unknown}; valid: {valid}")
        return cls(**kwargs)

    def observation_space(self) -> spaces.Box:
        """The ``Box(43,)`` float32 observation space (:data:`OBSERVATION_LAYOUT`)."""
        # x never gets further than one step (< 10 m) past the failure distance; speeds are
        # bounded by the vehicle's (~2 m/s) plus the largest current.
        x_max = self.failure_distance + 10.0
        v_max = 2.0 * MAX_CURRENT
        t_max = self.max_steps / self.ctrl_freq
        n_max = np.repeat(self.counts, 4).astype(np.float32)
        low = np.concatenate([[-x_max, -x_max, -1, -1, -v_max, -v_max, 0], np.zeros(4 + 32)])
        high = np.concatenate([[x_max, x_max, 1, 1, v_max, v_max, t_max], np.ones(4), n_max, n_max])
        return spaces.Box(
            self.observation(low.astype(np.float32)), self.observation(high.astype(np.float32))
        )

    def observation(self, obs: np.ndarray) -> np.ndarray:
        """A new float32 array: ``obs`` (..., 43) in raw SI values, scaled by
        :attr:`observation_scale` with ``normalize_observation``, else copied."""
        if self.normalize_observation:
            return obs * self.observation_scale
        return obs.copy()


# ----------------------------------------------------------------------------------------
# Observation and reward kernels (numba; shared with the batched env)
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def _observe(
    x: float, y: float, z: float,
    qx: float, qy: float, qz: float, qw: float,
    vx: float, vy: float,
    t: float,
    ox: np.ndarray, oy: np.ndarray, types: np.ndarray, found: np.ndarray,
    found_per_type: np.ndarray, counts: np.ndarray, denominator: np.ndarray,
    mask: np.ndarray, range_sq: float, obs: np.ndarray,
) -> tuple[int, int, float]:  # fmt: skip
    """Write one vehicle's observation (43,) into ``obs`` and run the detector.

    :param x: ``x, y``: position relative to the start [m] (world axes).
    :param z: height above the seabed [m] (world z).
    :param qx: ``qx, qy, qz, qw``: body-to-world quaternion.
    :param vx: ``vx, vy``: horizontal velocity over ground, world frame [m/s].
    :param t: time since reset [s].
    :param ox: ``ox, oy, types, found, found_per_type``: the organisms (relative to the
        start) as in :func:`~reef_sb3.envs.organisms.detect_into`; detections update them.
    :param counts: ``counts, denominator``: (4,) organisms per type and ``max(counts, 1)``.
    :param mask: (4,) bool, the types of interest.
    :return: (found of interest before, after the detection, distance from the start [m] of
        the float32 observation, as the termination test uses it).
    """
    before = 0
    for k in range(4):
        if mask[k]:
            before += found_per_type[k]
    heading = math.atan2(2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qy * qy + qz * qz))
    cos_h = math.cos(heading)
    sin_h = math.sin(heading)
    obs[0] = x
    obs[1] = y
    obs[2] = cos_h
    obs[3] = sin_h
    obs[4] = vx
    obs[5] = vy
    obs[6] = t
    detect_into(
        ox, oy, types, found, found_per_type, x, y, z, cos_h, sin_h, range_sq,
        obs[11:27], obs[27:43],
    )  # fmt: skip
    after = 0
    for k in range(4):
        obs[7 + k] = (counts[k] - found_per_type[k]) / denominator[k]
        if mask[k]:
            after += found_per_type[k]
    return before, after, math.hypot(np.float64(obs[0]), np.float64(obs[1]))


@njit(cache=True)
def _outcome(
    before: int, after: int, total: int, n_interest: int, distance: float, rp: np.ndarray
) -> tuple[float, bool, int]:
    """(reward, terminated, failure code) of a step; ``rp`` is
    :attr:`ReefAUVConfig.reward_params`, failure codes index :data:`FAILURE_REASONS`."""
    if after == total:  # p . c_o = 0
        return rp[0], True, 0
    if distance >= rp[4]:
        return rp[1], True, 1
    return (after - before) / n_interest * rp[2] - rp[3], False, 0


@njit(cache=True)
def observe_vehicle(
    pos: tuple[float, float, float],
    orn: tuple[float, float, float, float],
    lin: tuple[float, float, float],
    t: float,
    ox: np.ndarray, oy: np.ndarray, types: np.ndarray, found: np.ndarray,
    found_per_type: np.ndarray, counts: np.ndarray, denominator: np.ndarray,
    mask: np.ndarray, range_sq: float, total: int, n_interest: int, rp: np.ndarray,
    obs: np.ndarray,
) -> tuple[float, bool, int, int, float]:  # fmt: skip
    """:func:`_observe` and :func:`_outcome` of the single env (start at the world origin),
    from PyBullet's tuples: (reward, terminated, failure code, found of interest, distance
    from the start [m])."""
    before, after, distance = _observe(
        pos[0], pos[1], pos[2], orn[0], orn[1], orn[2], orn[3], lin[0], lin[1], t,
        ox, oy, types, found, found_per_type, counts, denominator, mask, range_sq, obs,
    )  # fmt: skip
    reward, terminated, failure = _outcome(before, after, total, n_interest, distance, rp)
    return reward, terminated, failure, after, distance
