"""The AUV's tasks: currents as contexts.

- :func:`current_vector` -- the (3,) world-frame current of a speed and a compass bearing.
- :class:`CurrentSampler` -- the continuous CMDP of the AUV task: currents drawn from ranges.
- :func:`auv_task_set` -- the built-in AUV sets (:mod:`reef_sb3.tasks.builtin`) at another
  current magnitude.

Contexts are (7,): ``(c_x, c_y, c_z, o_red, o_blue, o_green, o_black)``
(:mod:`reef_sb3.tasks.contexts`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from reef_sb3.tasks.builtin import task_set
from reef_sb3.tasks.contexts import (
    AUV_CONTEXT_DIM,
    AUV_MAX_CURRENT,
    DEFAULT_CURRENT,
    ORGANISM_TYPES,
    validate_context,
)
from reef_sb3.tasks.task import Task, TaskSet

__all__ = ["CurrentSampler", "auv_task_set", "current_vector"]


# --------------------------------------------------------------------------------------------
# Continuous CMDP sampler for the AUV
# --------------------------------------------------------------------------------------------
def _organism_mask(spec: str | Sequence[float]) -> tuple[np.ndarray, str]:
    """(4,) {0,1} mask and a name for an organism spec: a type, ``"all"``, ``"red+blue"``,
    or a mask of 4 numbers."""
    if isinstance(spec, str):
        parts = list(ORGANISM_TYPES) if spec == "all" else spec.split("+")
        unknown = [p for p in parts if p not in ORGANISM_TYPES]
        if unknown:
            raise ValueError(
                f"unknown organism type(s) {unknown}; valid: {list(ORGANISM_TYPES)} or 'all'"
            )
        mask = np.array([float(t in parts) for t in ORGANISM_TYPES], dtype=np.float32)
    else:
        mask = validate_context(spec, len(ORGANISM_TYPES), name="organism mask")
        if not np.all((mask == 0.0) | (mask == 1.0)):
            raise ValueError(f"an organism mask must be 0/1, got {mask.tolist()}")
    if not mask.any():
        raise ValueError("an organism spec must name at least one type of interest")
    chosen = [t for t, m in zip(ORGANISM_TYPES, mask, strict=True) if m]
    name = "all" if len(chosen) == len(ORGANISM_TYPES) else "+".join(chosen)
    return mask, name


def _as_range(value: float | Sequence[float], what: str) -> tuple[float, float]:
    if isinstance(value, int | float):
        lo = hi = float(value)
    else:
        if len(value) != 2:
            raise ValueError(f"{what} must be a number or a (low, high) pair, got {value!r}")
        lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{what} must be finite with low <= high, got ({lo}, {hi})")
    return lo, hi


def current_vector(magnitude: float, bearing_deg: float) -> np.ndarray:
    """(3,) world-frame current [m/s] flowing towards compass ``bearing_deg`` (0 = north = +y,
    90 = east = +x), horizontal (c_z = 0)."""
    rad = math.radians(bearing_deg)
    # round away the 1e-17 residues of sin/cos at the cardinal bearings (east -> c_y = 0 exactly)
    c_x = round(magnitude * math.sin(rad), 12)
    c_y = round(magnitude * math.cos(rad), 12)
    return np.array([c_x, c_y, 0.0], dtype=np.float32)


class CurrentSampler:
    """Continuous task distribution of the AUV reef task: random currents, chosen organisms.

    Each :meth:`sample` draws, in this order, a current bearing uniform in ``direction_deg``,
    a magnitude uniform in ``magnitude``, and one entry of ``organisms`` uniformly.

    :param magnitude: current speed [m/s], a number (fixed) or a ``(low, high)`` range,
        within [0, :data:`AUV_MAX_CURRENT`] (so that every direction gives a current the env
        takes).
    :param direction_deg: compass bearing the current flows *towards* [deg] (0 = north = +y,
        90 = east = +x, clockwise), a number or a ``(low, high)`` range.
    :param organisms: the organism-of-interest part of the context. A string (``"red"``,
        ``"all"``, ``"red+blue"``) or a 4-number mask fixes it; a list of such entries is drawn
        from uniformly. Default: one of the four types.

    Task names describe the draw, e.g. ``"current(0.42m/s@37deg)/red"``; contexts are (7,):
    ``(c_x, c_y, 0, o_red, o_blue, o_green, o_black)``.
    """

    context_dim: int = AUV_CONTEXT_DIM

    def __init__(
        self,
        magnitude: float | Sequence[float] = (0.0, DEFAULT_CURRENT),
        direction_deg: float | Sequence[float] = (0.0, 360.0),
        organisms: str | Sequence[str | Sequence[float]] = ORGANISM_TYPES,
    ) -> None:
        self.magnitude = _as_range(magnitude, "magnitude")
        if self.magnitude[0] < 0.0:
            raise ValueError(f"magnitude must be >= 0 m/s, got {self.magnitude}")
        if self.magnitude[1] > AUV_MAX_CURRENT:
            raise ValueError(
                f"magnitude must be <= {AUV_MAX_CURRENT} m/s, the largest horizontal current "
                f"component ReefAUV-v0 takes, got {self.magnitude}"
            )
        self.direction_deg = _as_range(direction_deg, "direction_deg")
        if isinstance(organisms, str) or (
            len(organisms) > 0 and all(isinstance(x, int | float) for x in organisms)
        ):
            choices: list[str | Sequence[float]] = [organisms]  # type: ignore[list-item]
        else:
            choices = list(organisms)
        if not choices:
            raise ValueError("organisms must give at least one choice")
        self._organisms = [_organism_mask(spec) for spec in choices]

    def sample(self, rng: np.random.Generator) -> Task:
        """Draw one task: (7,) context ``(current [m/s] (3,), organism mask (4,))``."""
        bearing = float(rng.uniform(*self.direction_deg)) % 360.0
        speed = float(rng.uniform(*self.magnitude))
        mask, org_name = self._organisms[int(rng.integers(len(self._organisms)))]
        context = np.concatenate([current_vector(speed, bearing), mask])
        return Task(f"current({speed:.2f}m/s@{bearing:.0f}deg)/{org_name}", context)

    def __repr__(self) -> str:
        orgs = [name for _, name in self._organisms]
        return (
            f"CurrentSampler(magnitude={self.magnitude}, direction_deg={self.direction_deg}, "
            f"organisms={orgs})"
        )


# --------------------------------------------------------------------------------------------
# The built-in AUV sets at any current magnitude
# --------------------------------------------------------------------------------------------
def auv_task_set(split: str = "train", magnitude: float = DEFAULT_CURRENT) -> TaskSet:
    """The built-in AUV task set ``reef_auv/<split>`` (its YAML file, the one copy: ``train``,
    ``test`` or ``dynamic``) with every non-zero horizontal current rescaled to ``magnitude``
    [m/s], its direction kept (the files hold the paper's 0.5 m/s).

    - ``"train"`` (20): currents {north, east, south, west, none} x one type of interest;
    - ``"test"`` (17): currents {north_east, south_east, north_west, south_west} x one type,
      plus no current with all four types (``"none/all"``);
    - ``"dynamic"`` (20, ours): the train tasks, names and mean currents, with the current
      varying within each episode (option ``current_variation`` =
      :data:`DYNAMIC_CURRENT_VARIATION`).

    Names are ``"<current>/<type>"``; N = +y, E = +x.

    :raises ValueError: an unknown split, a ``magnitude`` that is negative or above
        :data:`AUV_MAX_CURRENT`.
    """
    if split not in ("train", "test", "dynamic"):
        raise ValueError(f"split must be 'train', 'test' or 'dynamic', got {split!r}")
    if not 0.0 <= float(magnitude) <= AUV_MAX_CURRENT:
        raise ValueError(f"magnitude must be in [0, {AUV_MAX_CURRENT}] m/s, got {magnitude!r}")
    base = task_set(f"reef_auv/{split}")
    if magnitude == DEFAULT_CURRENT:
        return base
    tasks = []
    for task in base:
        context = task.context.copy()
        speed = float(np.hypot(*context[:2]))
        if speed > 0:
            context[:2] *= magnitude / speed
        tasks.append(Task(task.name, context, task.options))
    return TaskSet(base.name, tasks, description=base.description)
