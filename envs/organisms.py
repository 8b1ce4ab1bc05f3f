"""Organisms on the reef floor and the oracle detector.

The organisms are plain numpy data, never PyBullet bodies (as bodies they would make every
physics step about 30x slower). Positions are in the world frame (x east, y north) [m].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

TYPE_NAMES: tuple[str, ...] = ("red", "blue", "green", "black")
"""Organism types, in the order of the context's organism mask c_o and of ``p``."""

QUADRANT_NAMES: tuple[str, ...] = ("front_right", "front_left", "back_right", "back_left")
"""Body-frame quadrants of the detector: front is body x >= 0, left is body y > 0."""


class OrganismField:
    """The organisms of one episode: positions, types, and which have been detected.

    :param counts: number of organisms of each type, shape (4,).
    :param area_centres: centre of each type's area, world frame relative to the start, shape
        (4, 2) [m].
    :param area_radius: radius of each type's (disc-shaped) area [m].
    :param detection_radius: the detector's range ``d_max``, horizontal distance [m].
    """

    def __init__(
        self,
        counts: Sequence[int],
        area_centres: np.ndarray,
        area_radius: float,
        detection_radius: float,
    ) -> None:
        self.counts = np.asarray(counts, dtype=np.int64)
        self.types = np.repeat(np.arange(len(self.counts)), self.counts)
        self.area_centres = np.asarray(area_centres, dtype=np.float64)
        self.area_radius = float(area_radius)
        self.detection_radius = float(detection_radius)
        self._range_sq = self.detection_radius**2
        n = int(self.counts.sum())
        self.found = np.zeros(n, dtype=bool)
        self.found_per_type = np.zeros(len(self.counts), dtype=np.int64)
        self.place(np.zeros((n, 2)))
        self._remaining_denominator = np.maximum(self.counts, 1).astype(np.float64)

    def sample(self, rng: np.random.Generator, origin: np.ndarray) -> None:
        """Draw every organism uniformly from its type's disc (``origin`` + centre), world
        frame [m], and mark all as undetected."""
        n = len(self.types)
        radius = self.area_radius * np.sqrt(rng.random(n))
        angle = rng.uniform(0.0, 2.0 * np.pi, n)
        centres = self.area_centres[self.types] + origin
        self.place(centres + np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1))

    def place(self, positions: np.ndarray) -> None:
        """Put the organisms at ``positions``, world frame, shape (n, 2) [m], in type order
        (as :attr:`types`), and mark all as undetected."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(self.types), 2):
            raise ValueError(
                f"positions must have shape ({len(self.types)}, 2), got {positions.shape}"
            )
        self.positions = positions
        self._x = np.ascontiguousarray(positions[:, 0])
        self._y = np.ascontiguousarray(positions[:, 1])
        self.reset_detections()

    def reset_detections(self) -> None:
        """Mark every organism as undetected."""
        self.found[:] = False
        self.found_per_type[:] = 0

    def remaining_fraction(self) -> np.ndarray:
        """``p``: fraction of each type still undetected, shape (4,), in [0, 1] (0 for a type
        with no organisms)."""
        return (self.counts - self.found_per_type) / self._remaining_denominator

    def detect(self, position: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """Run the oracle detector at the vehicle's pose and mark what it sees as found.

        :param position: vehicle position, world frame, shape (2,) [m].
        :param heading: vehicle heading, counter-clockwise from world +x [rad].
        :return: ``(l, n)``, each shape (16,) int: organisms within ``d_max`` (``l``) and those
            among them seen for the first time (``n``), indexed ``type * 4 + quadrant`` with
            the quadrants of :data:`QUADRANT_NAMES`.
        """
        dx = self._x - position[0]
        dy = self._y - position[1]
        visible = np.flatnonzero(dx * dx + dy * dy <= self._range_sq)
        n_bins = 4 * len(self.counts)
        if visible.size == 0:
            empty = np.zeros(n_bins, dtype=np.int64)
            return empty, empty.copy()
        dx, dy = dx[visible], dy[visible]
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        behind = (cos_h * dx + sin_h * dy) < 0.0  # body x < 0
        left = (cos_h * dy - sin_h * dx) > 0.0  # body y > 0
        types = self.types[visible]
        bins = types * 4 + 2 * behind + left
        new = ~self.found[visible]
        self.found[visible] = True
        self.found_per_type += np.bincount(types[new], minlength=len(self.counts))
        return (
            np.bincount(bins, minlength=n_bins),
            np.bincount(bins[new], minlength=n_bins),
        )
