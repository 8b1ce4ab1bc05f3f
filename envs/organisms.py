"""Organisms on the reef floor and the oracle detector.

The organisms are plain numpy data, never PyBullet bodies (as bodies they would make every
physics step about 30x slower). They lie on the seabed (world z = 0); their positions are
(x east, y north) in the world frame [m].

The detector is a sphere around the vehicle's CG: it sees an organism within the 3-D distance
``sqrt(d_max**2 + h**2)``, ``d_max`` the detection radius and ``h`` the altitude that depth
keeping holds. At that altitude it sees the seabed disc of radius ``d_max`` around the point
below the vehicle; a vehicle carried far from the seabed (or through it: there is no contact)
sees nothing.

:class:`OrganismField` holds one episode's organisms (``ReefAUV-v0``); :class:`OrganismFields`
holds N of them as (N, n) arrays (:class:`reef_sb3.envs.reef_auv_vec.ReefAUVVecEnv`). Both
draw with :func:`draw_positions` and detect with the compiled kernel :func:`detect_into`, so a
field of the batch and a single field behave identically for the same random generator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from reef_sb3.tasks import ORGANISM_TYPES as TYPE_NAMES  # noqa: F401  (used by the AUV envs)

# TYPE_NAMES: the organism types (reef_sb3.tasks.ORGANISM_TYPES), in the order of the context's
# organism mask c_o and of p.

QUADRANT_NAMES: tuple[str, ...] = ("front_right", "front_left", "back_right", "back_left")
"""Body-frame quadrants of the detector: front is body x >= 0, left is body y > 0."""


def draw_positions(
    rng: np.random.Generator,
    types: np.ndarray,
    area_centres: np.ndarray,
    area_radius: float,
    origin: np.ndarray,
) -> np.ndarray:
    """Draw organisms uniformly from their type's disc (``origin`` + centre), world frame [m].

    Uses ``rng`` in a fixed order: ``random(n)`` (radii), then ``uniform(0, 2 pi, n)``
    (angles). :return: (n, 2) positions, in the order of ``types`` (n,).
    """
    n = len(types)
    radius = area_radius * np.sqrt(rng.random(n))
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    centres = area_centres[types] + origin
    return centres + np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1)


@njit(cache=True)
def detect_into(
    ox: np.ndarray,
    oy: np.ndarray,
    types: np.ndarray,
    found: np.ndarray,
    found_per_type: np.ndarray,
    x: float,
    y: float,
    z: float,
    cos_h: float,
    sin_h: float,
    range_sq: float,
    seen: np.ndarray,
    new: np.ndarray,
) -> None:
    """The oracle detector at one vehicle pose; marks what it sees as found.

    :param ox: ``ox, oy`` (n,): organism positions on the seabed [m], world axes, same origin
        as ``x, y``.
    :param types: (n,) organism types (int).
    :param found: (n,) bool, updated in place.
    :param found_per_type: (n_types,) int counts of found organisms, updated in place.
    :param x: ``x, y``: vehicle (CG) position [m], world axes.
    :param z: height of the vehicle's CG above the seabed [m] (world z).
    :param cos_h: ``cos_h, sin_h``: cosine and sine of the heading (counter-clockwise from x).
    :param range_sq: square of the detector's 3-D range [m^2] (:attr:`OrganismField.range_sq`).
    :param seen: (4 n_types,) output, zeroed first: organisms within ``d_max`` (``l``).
    :param new: (4 n_types,) output, zeroed first: those seen for the first time (``n``);
        both indexed ``type * 4 + quadrant`` (:data:`QUADRANT_NAMES`).
    """
    seen[:] = 0
    new[:] = 0
    horizontal_sq = range_sq - z * z  # the seabed disc within the 3-D range
    for m in range(ox.shape[0]):
        dx = ox[m] - x
        dy = oy[m] - y
        if dx * dx + dy * dy <= horizontal_sq:
            behind = 2 if (cos_h * dx + sin_h * dy) < 0.0 else 0  # body x < 0
            left = 1 if (cos_h * dy - sin_h * dx) > 0.0 else 0  # body y > 0
            kind = types[m]
            b = kind * 4 + behind + left
            seen[b] += 1
            if not found[m]:
                found[m] = True
                found_per_type[kind] += 1
                new[b] += 1


class _OrganismLayout:
    """What every organism field shares: the counts and types, the areas and the detector's
    range (see :class:`OrganismField` for the parameters)."""

    def __init__(
        self,
        counts: Sequence[int],
        area_centres: np.ndarray,
        area_radius: float,
        detection_radius: float,
        altitude: float,
    ) -> None:
        self.counts = np.asarray(counts, dtype=np.int64)
        self.types = np.repeat(np.arange(len(self.counts)), self.counts)
        self.area_centres = np.asarray(area_centres, dtype=np.float64)
        self.area_radius = float(area_radius)
        self.detection_radius = float(detection_radius)
        self.range_sq = self.detection_radius**2 + float(altitude) ** 2
        """Square of the detector's 3-D range [m^2]: ``d_max**2 + altitude**2``."""
        self.remaining_denominator = np.maximum(self.counts, 1).astype(np.float64)


class OrganismField(_OrganismLayout):
    """The organisms of one episode: positions, types, and which have been detected.

    :param counts: number of organisms of each type, shape (4,).
    :param area_centres: centre of each type's area, world frame relative to the start, shape
        (4, 2) [m].
    :param area_radius: radius of each type's (disc-shaped) area [m].
    :param detection_radius: ``d_max``, the radius of the seabed disc the detector sees from
        ``altitude`` [m] (module docstring).
    :param altitude: height of the vehicle's CG above the seabed that depth keeping holds [m].
    """

    def __init__(
        self,
        counts: Sequence[int],
        area_centres: np.ndarray,
        area_radius: float,
        detection_radius: float,
        altitude: float,
    ) -> None:
        super().__init__(counts, area_centres, area_radius, detection_radius, altitude)
        n = len(self.types)
        self.found = np.zeros(n, dtype=bool)
        self.found_per_type = np.zeros(len(self.counts), dtype=np.int64)
        self.place(np.zeros((n, 2)))

    def sample(self, rng: np.random.Generator, origin: np.ndarray) -> None:
        """Draw every organism uniformly from its type's disc (``origin`` + centre), world
        frame [m] (:func:`draw_positions`), and mark all as undetected."""
        self.place(draw_positions(rng, self.types, self.area_centres, self.area_radius, origin))

    def place(self, positions: np.ndarray) -> None:
        """Put the organisms at ``positions``, world frame, shape (n, 2) [m], in type order
        (as :attr:`types`), and mark all as undetected."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(self.types), 2):
            raise ValueError(
                f"positions must have shape ({len(self.types)}, 2), got {positions.shape}"
            )
        self.positions = positions
        self.x = np.ascontiguousarray(positions[:, 0])
        self.y = np.ascontiguousarray(positions[:, 1])
        self.reset_detections()

    def reset_detections(self) -> None:
        """Mark every organism as undetected."""
        self.found[:] = False
        self.found_per_type[:] = 0

    def remaining_fraction(self) -> np.ndarray:
        """``p``: fraction of each type still undetected, shape (4,), in [0, 1] (0 for a type
        with no organisms)."""
        return (self.counts - self.found_per_type) / self.remaining_denominator

    def detect(self, position: Sequence[float], heading: float) -> tuple[np.ndarray, np.ndarray]:
        """Run the oracle detector at the vehicle's pose and mark what it sees as found.

        :param position: vehicle (CG) position (x, y, z), world frame [m], z the height above
            the seabed.
        :param heading: vehicle heading, counter-clockwise from world +x [rad].
        :return: ``(l, n)``, each shape (16,) int: organisms in range (``l``) and those among
            them seen for the first time (``n``), indexed ``type * 4 + quadrant`` with the
            quadrants of :data:`QUADRANT_NAMES`.
        """
        n_bins = 4 * len(self.counts)
        seen = np.zeros(n_bins, dtype=np.int64)
        new = np.zeros(n_bins, dtype=np.int64)
        x, y, z = (float(v) for v in position)
        detect_into(
            self.x, self.y, self.types, self.found, self.found_per_type, x, y, z,
            float(np.cos(heading)), float(np.sin(heading)), self.range_sq, seen, new,
        )  # fmt: skip
        return seen, new


class OrganismFields(_OrganismLayout):
    """The organisms of N episodes at once, for N vehicles: (N, n) arrays, positions relative
    to each vehicle's start [m] (world axes).

    Row ``i`` drawn with :meth:`sample` from a generator holds exactly what
    :meth:`OrganismField.sample` draws from the same generator (with origin 0).

    :param n_fields: N.
    :param counts: number of organisms of each type, shape (4,) (the same for every field).
    :param area_centres: (4, 2) centre of each type's area relative to the start [m].
    :param area_radius: radius of each type's area [m].
    :param detection_radius: ``d_max`` [m], as :class:`OrganismField`'s.
    :param altitude: the vehicles' set altitude [m], as :class:`OrganismField`'s.
    """

    def __init__(
        self,
        n_fields: int,
        counts: Sequence[int],
        area_centres: np.ndarray,
        area_radius: float,
        detection_radius: float,
        altitude: float,
    ) -> None:
        super().__init__(counts, area_centres, area_radius, detection_radius, altitude)
        n = len(self.types)
        self.x = np.zeros((n_fields, n))
        self.y = np.zeros((n_fields, n))
        self.found = np.zeros((n_fields, n), dtype=bool)
        self.found_per_type = np.zeros((n_fields, len(self.counts)), dtype=np.int64)
        self._origin = np.zeros(2)

    def sample(self, i: int, rng: np.random.Generator) -> None:
        """Draw field ``i`` (:func:`draw_positions`, relative to the start) and mark all its
        organisms as undetected."""
        positions = draw_positions(
            rng, self.types, self.area_centres, self.area_radius, self._origin
        )
        self.x[i] = positions[:, 0]
        self.y[i] = positions[:, 1]
        self.found[i] = False
        self.found_per_type[i] = 0

    def positions(self, i: int) -> np.ndarray:
        """(n, 2) organism positions of field ``i`` relative to its start [m]."""
        return np.stack([self.x[i], self.y[i]], axis=1)
