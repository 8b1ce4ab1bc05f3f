"""Input checks shared by the reef envs."""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["discrete_action"]


def discrete_action(action: Any, names: Sequence[str], env: str) -> int:
    """The index of one ``Discrete(len(names))`` action: an integer in ``[0, len(names))`` (a
    Python or numpy integer, or a 0-d integer array; ``operator.index``), else ``ValueError``
    naming the problem (a bool, a number that is not an integer, a string, an array, or out of
    range) and the env's actions, ``names`` by index."""
    listed = ", ".join(f"{i} {name}" for i, name in enumerate(names))
    valid = f"{env} takes an integer in [0, {len(names)}) ({listed})"
    if isinstance(action, bool | np.bool_):
        raise ValueError(f"invalid action {action!r}: a bool is not an action; {valid}")
    try:
        index = operator.index(action)
    except TypeError:
        kind = type(action).__name__
        raise ValueError(f"invalid action {action!r}: not an integer ({kind}); {valid}") from None
    if not 0 <= index < len(names):
        raise ValueError(f"invalid action {action!r}: out of range; {valid}")
    return index
