"""The envs' contexts: their layouts, constants, and the checks the envs share.

A *task*'s context ``c`` is a 1-D float32 vector (:class:`reef_sb3.tasks.Task`); the envs read
it at reset and :class:`reef_sb3.ContextObservation` appends it to the observation.

Context layouts:

- ``reef_auv`` (7,): ``(c_x, c_y, c_z, o_red, o_blue, o_green, o_black)``; current in the world
  frame [m/s] (x east, y north, z up), then a {0,1} mask of the organism types of interest.
- ``reef_grid`` (6,): {0,1} mask over the colours in the paper's order
  ``(red, blue, green, yellow, purple, grey)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = [
    "AUV_CONTEXT_DIM",
    "AUV_MAX_CURRENT",
    "DEFAULT_CURRENT",
    "DYNAMIC_CURRENT_VARIATION",
    "GRID_COLOURS",
    "GRID_CONTEXT_DIM",
    "ORGANISM_TYPES",
    "check_finite",
    "check_interest_mask",
    "validate_context",
]

ORGANISM_TYPES: tuple[str, ...] = ("red", "blue", "green", "black")
"""Organism types of the AUV task, in context order (``c[3:7]``)."""

GRID_COLOURS: tuple[str, ...] = ("red", "blue", "green", "yellow", "purple", "grey")
"""Colours of the Minigrid toy, in the paper's one-hot order (not Minigrid's ``COLOR_TO_IDX``)."""

AUV_CONTEXT_DIM = 7
"""Length of the AUV context: current (3,) [m/s] + organism mask (4,)."""

GRID_CONTEXT_DIM = 6
"""Length of the Minigrid context: one-hot/mask over :data:`GRID_COLOURS`."""

AUV_MAX_CURRENT = 5.0
"""Largest horizontal current component |c_x|, |c_y| [m/s] that ``ReefAUV-v0`` accepts (the
vehicle makes about 1.8 m/s); ``reef_sb3.envs.reef_auv_task.MAX_CURRENT``."""

DEFAULT_CURRENT = 0.5
"""Current magnitude of the paper's AUV task sets [m/s] (docs/design.md, "AUV task")."""

DYNAMIC_CURRENT_VARIATION: Mapping[str, float] = MappingProxyType({"tau": 30.0, "sigma": 0.25})
"""The current variation of ``reef_auv/dynamic`` (fields of
``reef_sb3.envs.currents.CurrentVariation``): an Ornstein-Uhlenbeck deviation of each
horizontal component around the task's mean, time constant 30 s, stationary std 0.25 m/s."""


# --------------------------------------------------------------------------------------------
# Validation helpers shared by the envs
# --------------------------------------------------------------------------------------------
def check_finite(context: np.ndarray, name: str = "context") -> None:
    """Raise ``ValueError`` if ``context`` holds NaN or +-inf.

    :param context: array of any shape.
    :param name: what to call it in the message (e.g. the task name).
    """
    arr = np.asarray(context, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr.ravel())).tolist()
        raise ValueError(f"{name} has non-finite entries at indices {bad}: {arr.tolist()}")


def validate_context(
    context: Any, context_dim: int | None = None, name: str = "context"
) -> np.ndarray:
    """Convert ``context`` to a finite 1-D float32 array, optionally of length ``context_dim``.

    :param context: array-like of numbers.
    :param context_dim: the expected length, or None to accept any non-zero length.
    :param name: what to call it in error messages (e.g. the task name).
    :return: a new (context_dim,) float32 array.
    :raises ValueError: not numeric, not 1-D, empty, of the wrong length, or not finite.
    """
    try:
        arr = np.array(context, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 1-D sequence of numbers, got {context!r}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D vector, got shape {arr.shape}")
    if context_dim is not None and arr.shape[0] != context_dim:
        raise ValueError(
            f"{name} has a context of length {arr.shape[0]}, expected length {context_dim}"
        )
    check_finite(arr, name)
    return arr


def check_interest_mask(mask: np.ndarray, names: Sequence[str], what: str) -> None:
    """Raise ``ValueError`` unless ``mask`` (one entry per name in ``names``) is 0 or 1 per
    entry with at least one 1; ``what`` names the items, e.g. ``"organism type"``."""
    if not np.all((mask == 0.0) | (mask == 1.0)):
        raise ValueError(
            f"context {what} mask must be 0 or 1 per entry over {list(names)}, got {mask.tolist()}"
        )
    if not mask.any():
        raise ValueError(
            f"context has no {what} of interest (mask {mask.tolist()} over {list(names)}): "
            "at least one entry must be 1"
        )
