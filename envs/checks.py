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
    if isinstance(action, bool | np.bool_):
        raise ValueError(
            f"invalid action {action!r}: a bool is not an action; {_valid(names, env)}"
        )
    try:
        index = operator.index(action)
    except TypeError:
        kind = type(action).__name__
        raise ValueError(
            f"invalid action {action!r}: not an integer ({kind}); {_valid(names, env)}"
        ) from None
    if not 0 <= index < len(names):
        raise ValueError(f"invalid action {action!r}: out of range; {_valid(names, env)}")
    return index


def _valid(names: Sequence[str], env: str) -> str:
    """What ``env`` takes, for the messages (built only on an error: this check runs at every
    env step)."""
    listed = ", ".join(f"{i} {name}" for i, name in enumerate(names))
    return f"{env} takes an integer in [0, {len(names)}) ({listed})"
