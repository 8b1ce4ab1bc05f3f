"""The report's figures (matplotlib), each saved as ``<stem>.{png,pdf}``.

=================================  ===========================================================
stem                               content
=================================  ===========================================================
``iqm_curves``                     IQM vs per-policy steps, 95 % CIs shaded; train and test
                                   side by side (paper Fig. 3, 4, 6)
``final_iqm``                      IQM at the last evaluation point with CIs, per method/set
``probability_of_improvement``     P(cDDQN > MoE) per set with CIs
``performance_profiles``           rliable performance profiles of the final scores, per set
=================================  ===========================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.experiments.report.loading import ExperimentData
from reef_sb3.experiments.report.stats import Estimate

__all__ = [
    "FIGURE_FORMATS",
    "plot_curves",
    "plot_final",
    "plot_poi",
    "plot_profiles",
    "save_figure",
]

FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf")
"""The file formats each figure is saved in."""


def save_figure(fig: Any, out: Path, stem: str) -> list[Path]:
    """Save ``fig`` as ``out/<stem>.<ext>`` for each of :data:`FIGURE_FORMATS`, close it.

    :return: the written paths.
    """
    import matplotlib.pyplot as plt

    paths = []
    for ext in FIGURE_FORMATS:
        path = out / f"{stem}.{ext}"
        fig.savefig(path, bbox_inches="tight", dpi=150)
        paths.append(path)
    plt.close(fig)
    return paths


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    """One colour of matplotlib's cycle per method."""
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {m: cycle[i % len(cycle)] for i, m in enumerate(methods)}


def plot_curves(
    data: ExperimentData,
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]],
    out: Path,
) -> list[Path]:
    """``iqm_curves``: ``{split: {method: (point (T,), ci (2, T))}}``, one panel per split."""
    import matplotlib.pyplot as plt

    splits = list(curves)
    colors = _colors(data.methods)
    fig, axes = plt.subplots(1, len(splits), figsize=(6 * len(splits), 4.2), squeeze=False)
    for ax, split in zip(axes[0], splits, strict=True):
        for method in data.methods:
            point, ci = curves[split][method]
            x = data.timesteps(method)
            ax.plot(x, point, color=colors[method], lw=2, label=method)
            ax.fill_between(x, ci[0], ci[1], color=colors[method], alpha=0.2)
        ax.set_title(f"{data.env_id}: {split} tasks")
        ax.set_xlabel("steps per policy (MoE: per expert)")
        ax.set_ylabel("IQM of per-task mean return")
        ax.grid(alpha=0.3)
        ax.legend()
    return save_figure(fig, out, "iqm_curves")


def plot_final(
    data: ExperimentData, finals: dict[str, dict[str, Estimate]], out: Path
) -> list[Path]:
    """``final_iqm``: ``{split: {method: Estimate}}``, one panel per split."""
    import matplotlib.pyplot as plt

    colors = _colors(data.methods)
    splits = list(finals)
    fig, axes = plt.subplots(1, len(splits), figsize=(5 * len(splits), 2.8), squeeze=False)
    for ax, split in zip(axes[0], splits, strict=True):
        for i, method in enumerate(data.methods):
            e = finals[split][method]
            ax.barh(i, e.upper - e.lower, left=e.lower, height=0.6, color=colors[method], alpha=0.6)
            ax.vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
        ax.set_yticks(range(len(data.methods)), data.methods)
        ax.set_title(f"final IQM, {split} tasks")
        ax.set_xlabel("IQM of per-task mean return (95 % CI)")
        ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, out, "final_iqm")


def plot_poi(poi: dict[str, Estimate], out: Path) -> list[Path]:
    """``probability_of_improvement``: ``{split: P(cDDQN > MoE)}``, one bar per split."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 0.9 + 0.6 * len(poi)))
    for i, e in enumerate(poi.values()):
        ax.barh(i, e.upper - e.lower, left=e.lower, height=0.6, alpha=0.6)
        ax.vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
    ax.axvline(0.5, color="grey", ls="--")
    ax.set_yticks(range(len(poi)), [f"{s} tasks" for s in poi])
    ax.set_xlim(0, 1)
    ax.set_xlabel("P(cDDQN > MoE) (95 % CI)")
    return save_figure(fig, out, "probability_of_improvement")


def plot_profiles(
    profiles: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]],
    methods: Sequence[str],
    out: Path,
) -> list[Path]:
    """``performance_profiles``: ``{split: (tau, profiles, cis)}`` of
    :func:`~reef_sb3.experiments.report.stats.performance_profiles`, one panel per split."""
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    colors = _colors(methods)
    fig, axes = plt.subplots(1, len(profiles), figsize=(6 * len(profiles), 4), squeeze=False)
    for ax, (split, (tau, prof, cis)) in zip(axes[0], profiles.items(), strict=True):
        plot_utils.plot_performance_profiles(
            prof,
            tau,
            performance_profile_cis=cis,
            colors=colors,
            xlabel=r"per-task mean return ($\tau$)",
            ax=ax,
        )
        ax.set_title(f"performance profile, {split} tasks (final)")
        ax.legend([plt.Line2D([], [], color=colors[m]) for m in methods], methods)
    return save_figure(fig, out, "performance_profiles")
