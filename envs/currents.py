"""The time-varying current of ``ReefAUV-v0`` (docs/design.md#time-varying-currents): its
parameters (:class:`CurrentVariation`, an env argument and a task option) and one episode's
process (:class:`CurrentProcess`), shared by the single and the batched env. Currents are in
the world frame (x east, y north), in m/s.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from reef_sb3.tasks import AUV_MAX_CURRENT as MAX_CURRENT

__all__ = [
    "M2_TIDAL_PERIOD",
    "CurrentProcess",
    "CurrentVariation",
    "finite_number",
    "start_current_process",
]

M2_TIDAL_PERIOD = 44712.0
"""Period of the principal lunar semi-diurnal tide M2, 12.42 h [s]."""


def finite_number(owner: str, name: str, value: Any, unit: str) -> float:
    """``value`` as a finite float, or ``ValueError`` naming ``owner``'s ``name`` and its
    ``unit`` (none if empty)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        unit = f" [{unit}]" if unit else ""
        raise ValueError(f"{owner} {name} must be a finite number{unit}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class CurrentVariation:
    """A current that changes within an episode, around the task's mean (the context's
    current). Its deviation from the mean, of the horizontal components only (world frame,
    m/s; c_z stays the task's), is the sum of two parts, each off at its default:

    - an Ornstein-Uhlenbeck process per component: ``dd = -d / tau dt + sigma sqrt(2 / tau)
      dW``, stationary (``d`` ~ N(0, sigma^2) at reset), decorrelating over ``tau``;
    - a tidal sinusoid ``amplitude * sin(2 pi t / period + phase)``, ``t`` the episode time.

    The env draws it from its own random stream (:class:`CurrentProcess`), holds it through
    each control step, and clips the current it acts with (and shows) to the context bounds
    ``|c_x|, |c_y| <= MAX_CURRENT``. ``ValueError`` on bad parameters, naming the field.

    Examples: ``CurrentVariation(tau=30.0, sigma=0.25)`` (gusty), ``CurrentVariation(
    amplitude=(0.3, 0.0), period=600.0)`` (an east-west tide, shortened to 10 min).
    """

    tau: float = 60.0
    """Time constant of the Ornstein-Uhlenbeck part [s], > 0."""
    sigma: float = 0.0
    """Its stationary standard deviation, per horizontal component [m/s], >= 0 (0: none)."""
    period: float = M2_TIDAL_PERIOD
    """Period of the tidal part [s], > 0 (default M2's 12.42 h)."""
    amplitude: tuple[float, float] = (0.0, 0.0)
    """Its amplitude ``(a_x, a_y)``, world frame [m/s] ((0, 0): none)."""
    phase: float | None = None
    """Its phase at the episode's start [rad]; None: drawn uniformly in [0, 2 pi) per episode."""

    def __post_init__(self) -> None:
        owner = "CurrentVariation"
        checked: dict[str, Any] = {
            "tau": finite_number(owner, "tau", self.tau, "s"),
            "sigma": finite_number(owner, "sigma", self.sigma, "m/s"),
            "period": finite_number(owner, "period", self.period, "s"),
            "phase": self.phase,
        }
        if self.phase is not None:
            checked["phase"] = finite_number(owner, "phase", self.phase, "rad")
        amplitude = self.amplitude
        if not isinstance(amplitude, Sequence | np.ndarray) or len(amplitude) != 2:
            raise ValueError(
                f"{owner} amplitude must be two numbers (a_x, a_y) [m/s], got {self.amplitude!r}"
            )
        checked["amplitude"] = tuple(
            finite_number(owner, f"amplitude[{i}]", a, "m/s") for i, a in enumerate(amplitude)
        )
        for name in ("tau", "period"):
            if checked[name] <= 0.0:
                raise ValueError(f"{owner} {name} must be > 0 [s], got {checked[name]!r}")
        if checked["sigma"] < 0.0:
            raise ValueError(f"{owner} sigma must be >= 0 [m/s], got {checked['sigma']!r}")
        if checked["sigma"] == 0.0 and checked["amplitude"] == (0.0, 0.0):
            raise ValueError(
                f"{owner} changes nothing (sigma = 0 and amplitude = (0, 0)): set one, or pass "
                "current_variation=None for a constant current"
            )
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @classmethod
    def from_option(cls, value: Any) -> CurrentVariation | None:
        """A ``current_variation`` option as given: a :class:`CurrentVariation`, a mapping of
        its fields (YAML, zoo configs), or None (a constant current).

        :raises ValueError: an unknown field or a bad value.
        :raises TypeError: any other type.
        """
        if value is None or isinstance(value, CurrentVariation):
            return value
        if isinstance(value, Mapping):
            valid = [f.name for f in fields(cls)]
            unknown = sorted(set(value) - set(valid))
            if unknown:
                raise ValueError(f"CurrentVariation has no field(s) {unknown}; valid: {valid}")
            return cls(**value)
        raise TypeError(
            "current_variation must be a CurrentVariation, a mapping of its fields or None, "
            f"got {type(value).__name__}"
        )


def _clip_current(value: float) -> float:
    """A horizontal current component [m/s] clipped to +-``MAX_CURRENT``."""
    return min(MAX_CURRENT, max(-MAX_CURRENT, value))


class CurrentProcess:
    """One episode's time-varying current (:class:`CurrentVariation`), stepped once per
    control step.

    It draws from its own generator, which the env spawns at reset from the episode's
    generator (``rng.spawn(1)``; that leaves the episode's own draws, organisms and tasks,
    as with a constant current). Draws, in order: at creation the Ornstein-Uhlenbeck state
    (``normal(0, sigma, 2)``, if ``sigma > 0``) and the tidal phase (``uniform(0, 2 pi)``,
    if tidal and ``phase`` is None); at each :meth:`advance` ``standard_normal(2)`` (if
    ``sigma > 0``). The Ornstein-Uhlenbeck update is exact for the step ``1 / ctrl_freq``.

    :param variation: the parameters.
    :param ctrl_freq: control frequency [Hz].
    :param rng: the process's own generator.
    """

    def __init__(
        self, variation: CurrentVariation, ctrl_freq: int, rng: np.random.Generator
    ) -> None:
        self.variation = variation
        self._ctrl_freq = int(ctrl_freq)
        self._rng = rng
        self._steps = 0
        self._decay = math.exp(-1.0 / (variation.tau * self._ctrl_freq))
        self._kick = variation.sigma * math.sqrt(1.0 - self._decay**2)
        self._ou = [0.0, 0.0]
        if variation.sigma > 0.0:
            self._ou = rng.normal(0.0, variation.sigma, 2).tolist()
        self._tidal = variation.amplitude != (0.0, 0.0)
        self._omega = 2.0 * math.pi / variation.period
        self._phase = 0.0
        if self._tidal:
            phase = variation.phase
            self._phase = float(rng.uniform(0.0, 2.0 * math.pi)) if phase is None else phase

    def advance(self) -> None:
        """Move on by one control step."""
        self._steps += 1
        if self.variation.sigma > 0.0:
            zx, zy = self._rng.standard_normal(2).tolist()
            ox, oy = self._ou
            self._ou = [self._decay * ox + self._kick * zx, self._decay * oy + self._kick * zy]

    def current(self, mean_x: float, mean_y: float) -> tuple[float, float]:
        """The horizontal current now, world frame [m/s]: the task's mean ``(mean_x,
        mean_y)`` plus the deviation, each component clipped to +-``MAX_CURRENT`` (the envs
        show and apply its float32 rounding)."""
        dx, dy = self._ou
        if self._tidal:
            wave = math.sin(self._omega * self._steps / self._ctrl_freq + self._phase)
            ax, ay = self.variation.amplitude
            dx, dy = dx + ax * wave, dy + ay * wave
        return _clip_current(mean_x + dx), _clip_current(mean_y + dy)


def start_current_process(
    variation: CurrentVariation | None, ctrl_freq: int, rng: np.random.Generator
) -> CurrentProcess | None:
    """The current process of a new episode (None for a constant current), on a generator
    spawned from the episode's ``rng``."""
    if variation is None:
        return None
    return CurrentProcess(variation, ctrl_freq, rng.spawn(1)[0])
