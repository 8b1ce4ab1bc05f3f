"""The report's statistics: thin wrappers around rliable.

Every number comes from :func:`rliable.library.get_interval_estimates` /
:func:`rliable.library.create_performance_profile` (no hand-written bootstrap). rliable draws
its bootstrap indices from numpy's *global* RNG (its ``random_state`` argument does not make
results reproducible), so :func:`interval_estimates` seeds ``np.random.seed(seed)`` before
each call, one call per method (or pair) and quantity. Aggregate: the IQM over runs x tasks
(``rliable.metrics.aggregate_iqm``); CIs: 95 % stratified bootstrap (percentile).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "Estimate",
    "final_iqm",
    "interval_estimates",
    "iqm_curves",
    "performance_profiles",
    "probability_of_improvement",
]


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % CI (``lower``, ``upper``)."""

    value: float
    lower: float
    upper: float

    def overlaps(self, other: Estimate) -> bool:
        """Whether the two CIs overlap."""
        return self.lower <= other.upper and other.lower <= self.upper

    def fmt(self, digits: int = 3) -> str:
        """``value [lower, upper]``."""
        return f"{self.value:.{digits}g} [{self.lower:.{digits}g}, {self.upper:.{digits}g}]"


def interval_estimates(
    score_dict: dict[str, Any],
    func: Callable[..., np.ndarray],
    reps: int,
    seed: int,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``rly.get_interval_estimates`` one key at a time, with ``np.random.seed(seed)`` before
    each call, so every key's CI is reproducible and equals a direct rliable call on that key
    alone after the same seeding.

    :return: ``({key: point (k,)}, {key: interval (2, k)})``.
    """
    from rliable import library as rly

    points: dict[str, np.ndarray] = {}
    intervals: dict[str, np.ndarray] = {}
    for key, scores in score_dict.items():
        np.random.seed(seed)  # noqa: NPY002 - rliable draws from the global RNG
        point, interval = rly.get_interval_estimates({key: scores}, func, reps=reps)
        points[key] = np.asarray(point[key], dtype=np.float64).reshape(-1)
        intervals[key] = np.asarray(interval[key], dtype=np.float64).reshape(2, -1)
    return points, intervals


def _iqm_final(scores: np.ndarray) -> np.ndarray:
    """(1,) IQM of a ``(runs, tasks)`` matrix."""
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores)])


def final_iqm(matrices: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, Estimate]:
    """IQM with 95 % CI of each ``(runs, tasks)`` matrix (rliable, seeded per key)."""
    points, intervals = interval_estimates(matrices, _iqm_final, reps, seed)
    return {
        k: Estimate(float(points[k][0]), float(intervals[k][0, 0]), float(intervals[k][1, 0]))
        for k in matrices
    }


def iqm_curves(
    matrices: dict[str, np.ndarray], reps: int, seed: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """IQM at every evaluation point of each ``(runs, tasks, T)`` matrix with 95 % CIs.

    :return: ``({key: (T,)}, {key: (2, T)})``.
    """
    from rliable import metrics

    def func(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s[..., t]) for t in range(s.shape[-1])])

    return interval_estimates(matrices, func, reps, seed)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int, seed: int, label: str = "x,y"
) -> Estimate:
    """P(X > Y) (rliable's Mann-Whitney per task, averaged) with a 95 % CI from
    ``get_interval_estimates`` in its tuple form (``StratifiedIndependentBootstrap``)."""
    from rliable import metrics

    def func(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([metrics.probability_of_improvement(a, b)])

    points, intervals = interval_estimates({label: (x, y)}, func, reps, seed)
    return Estimate(
        float(points[label][0]), float(intervals[label][0, 0]), float(intervals[label][1, 0])
    )


def performance_profiles(
    matrices: dict[str, np.ndarray], reps: int, seed: int, n_tau: int = 101
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``rly.create_performance_profile`` of the ``(runs, tasks)`` final scores on a common
    grid of thresholds spanning all methods' scores (seeded before the call).

    :return: ``(tau_list, profiles, profile_cis)``.
    """
    from rliable import library as rly

    values = np.concatenate([m.ravel() for m in matrices.values()])
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        hi = lo + 1.0
    tau = np.linspace(lo, hi, n_tau)
    np.random.seed(seed)  # noqa: NPY002 - rliable draws from the global RNG
    profiles, cis = rly.create_performance_profile(matrices, tau, reps=reps)
    return tau, profiles, cis
