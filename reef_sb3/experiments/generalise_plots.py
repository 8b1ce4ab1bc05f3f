"""The figures of ``reef-experiment generalise`` (:mod:`reef_sb3.experiments.generalise`).

Each panel is a polar heatmap of the grid of currents: the angle is the current's direction
drawn as on a map seen from above (north = world +y up, east = world +x right; the compass
bearing the water flows towards, clockwise from north), the radius its magnitude [m/s] (one ring
per magnitude; still water is the central disc), the colour the IQM of the cell. Circles mark the
training currents; the dashed circle separates interpolation (inside: magnitudes up to the
largest training one) from extrapolation (outside).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reef_sb3.experiments.generalise import DIFFERENCE
from reef_sb3.experiments.report import save_figure
from reef_sb3.tasks import ORGANISM_TYPES

if TYPE_CHECKING:
    from reef_sb3.experiments.generalise import Analysis, CurrentGrid

__all__ = ["plot_by_type", "plot_polar", "ring_edges"]

WEDGE_DEG = 3.0
"""Largest angle [deg] of one drawn quad: wider cells are split so that arcs look round."""
SHORT = {"cddqn": "cDDQN", "moe": "MoE", DIFFERENCE: "cDDQN − MoE"}
TITLES = {**SHORT, DIFFERENCE: "cDDQN − MoE  (> 0: cDDQN better)"}


def ring_edges(magnitudes: tuple[float, ...]) -> np.ndarray:
    """(k + 1,) radii [m/s] between the rings of ``k`` sorted magnitudes: midpoints, the
    first ring from 0 when a magnitude is 0, the outer edge half a gap beyond the last."""
    m = np.asarray(magnitudes, dtype=np.float64)
    if m.size == 1:
        half = 0.25 if m[0] == 0.0 else m[0] / 2
        return np.array([max(m[0] - half, 0.0), m[0] + half])
    gaps = np.diff(m)
    lower = max(m[0] - gaps[0] / 2, 0.0)
    return np.concatenate([[lower], m[:-1] + gaps / 2, [m[-1] + gaps[-1] / 2]])


def _draw_cells(ax: Any, grid: CurrentGrid, values: np.ndarray, cmap: str, norm: Any) -> Any:
    """Draw one ring per magnitude (a disc for still water) coloured by ``values`` (cells)."""
    edges = ring_edges(grid.magnitudes)
    directions = np.asarray(grid.directions_deg)
    step = 360.0 / len(directions)
    magnitude = np.array([c.magnitude for c in grid.cells])
    mesh = None
    for k, m in enumerate(grid.magnitudes):
        ring = values[magnitude == m]
        width = 360.0 if m == 0.0 else step
        split = max(1, math.ceil(width / WEDGE_DEG))
        colours = np.repeat(ring, split)[None, :]
        count = colours.shape[1]
        first = 0.0 if m == 0.0 else -step / 2
        theta = np.radians(first + np.arange(count + 1) * width / split)
        mesh = ax.pcolormesh(theta, edges[k : k + 2], colours, cmap=cmap, norm=norm)
    return mesh


def _decorate(ax: Any, analysis: Analysis, title: str) -> None:
    """Compass orientation, ticks, title, training currents, the interpolation boundary."""
    grid = analysis.grid
    edges = ring_edges(grid.magnitudes)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_xticks(np.radians([0, 90, 180, 270]), ["N", "E", "S", "W"])
    ax.set_ylim(0.0, edges[-1])
    labels = [f"{m:g}" for m in grid.magnitudes[:-1]] + [f"{grid.magnitudes[-1]:g} m/s"]
    ax.set_yticks(list(grid.magnitudes), labels, fontsize=7)
    for label in ax.get_yticklabels():
        label.set_bbox({"facecolor": "white", "alpha": 0.7, "linewidth": 0, "pad": 1})
    ax.set_rlabel_position(112.5)
    ax.grid(alpha=0.35)
    _mark_training(ax, analysis)
    ax.set_title(title, pad=14, fontsize=10)


def _mark_training(ax: Any, analysis: Analysis) -> None:
    """Circles on the training currents; the dashed interpolation boundary."""
    grid = analysis.grid
    edges = ring_edges(grid.magnitudes)
    train = [c for c, t in zip(grid.cells, analysis.train_cells, strict=True) if t]
    ax.scatter(
        np.radians([c.direction_deg for c in train]), [c.magnitude for c in train],
        s=42, facecolors="white", edgecolors="black", linewidths=1.2, zorder=3,
    )  # fmt: skip
    inside = [k for k, m in enumerate(grid.magnitudes) if m <= analysis.threshold + 1e-9]
    if inside and inside[-1] + 1 < len(grid.magnitudes):
        circle = np.linspace(0.0, 2 * np.pi, 361)
        ax.plot(circle, np.full_like(circle, edges[inside[-1] + 1]), "k--", lw=1.2, zorder=3)


def _norms(panels: dict[str, np.ndarray]) -> dict[str, Any]:
    """A shared colour scale for the methods, a symmetric one for the difference."""
    from matplotlib.colors import Normalize

    methods = [v for k, v in panels.items() if k != DIFFERENCE]
    low = float(min(np.nanmin(v) for v in methods))
    high = float(max(np.nanmax(v) for v in methods))
    shared = Normalize(low, high if high > low else low + 1.0)
    norms = {k: shared for k in panels}
    if DIFFERENCE in panels:
        span = float(np.nanmax(np.abs(panels[DIFFERENCE]))) or 1.0
        norms[DIFFERENCE] = Normalize(-span, span)
    return norms


def _label(key: str) -> str:
    return "IQM difference" if key == DIFFERENCE else "IQM"


def _cmap(key: str) -> str:
    return "RdBu" if key == DIFFERENCE else "viridis"


def _figure(rows: int, cols: int) -> tuple[Any, np.ndarray]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        rows, cols, figsize=(4.6 * cols, 4.0 * rows + 0.6), squeeze=False,
        subplot_kw={"projection": "polar"}, layout="constrained",
    )  # fmt: skip
    return fig, axes


def _legend_text(analysis: Analysis) -> str:
    return (
        "colour: IQM of per-task mean return over seeds × tasks; angle: direction the water "
        "flows towards (north up); radius: |c| [m/s]; ○ training currents; dashed: "
        f"|c| = {analysis.threshold:g} m/s boundary (interpolation inside)"
    )


def plot_polar(analysis: Analysis, out: Path) -> list[Path]:
    """``polar_iqm.{png,pdf}``: one panel per method and cDDQN − MoE, the four organism types
    together (the cells' IQMs)."""
    panels = {k: np.array([e.value for e in v]) for k, v in analysis.cells.items()}
    norms = _norms(panels)
    fig, axes = _figure(1, len(panels))
    for ax, (key, values) in zip(axes[0], panels.items(), strict=True):
        mesh = _draw_cells(ax, analysis.grid, values, _cmap(key), norms[key])
        _decorate(ax, analysis, TITLES.get(key, key))
        fig.colorbar(mesh, ax=ax, shrink=0.7, pad=0.12, label=_label(key))
    fig.suptitle(_legend_text(analysis), fontsize=8)
    return save_figure(fig, out, "polar_iqm")


def plot_by_type(analysis: Analysis, out: Path) -> list[Path]:
    """``polar_iqm_by_type.{png,pdf}``: one row per organism type of interest, one column per
    method and cDDQN − MoE (point IQMs over seeds)."""
    panels = analysis.by_type
    norms = _norms(panels)
    fig, axes = _figure(len(ORGANISM_TYPES), len(panels))
    for t, organism in enumerate(ORGANISM_TYPES):
        for ax, (key, values) in zip(axes[t], panels.items(), strict=True):
            mesh = _draw_cells(ax, analysis.grid, values[:, t], _cmap(key), norms[key])
            _decorate(ax, analysis, f"{SHORT.get(key, key)}: {organism}")
            fig.colorbar(mesh, ax=ax, shrink=0.7, pad=0.12, label=_label(key))
    fig.suptitle(_legend_text(analysis), fontsize=9)
    return save_figure(fig, out, "polar_iqm_by_type")
