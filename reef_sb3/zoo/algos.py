"""This package's algorithms, added to rl_zoo3's ``ALGOS`` (the documented way to bring an
external algorithm to the zoo: ``docs/guide/sbx.md``).

``ddqn``: :class:`reef_sb3.DDQN` (cDDQN when the env config draws tasks from a task set);
``moe``: :class:`reef_sb3.moe.BatchedExperts`, one expert per task of ``env_kwargs.tasks``
trained together (steps per expert; the model file is the mixture artefact). rl_zoo3 already
has ``dqn`` and ``qrdqn``.
"""

from __future__ import annotations

from typing import Any

import rl_zoo3
import rl_zoo3.utils

from reef_sb3.ddqn import DDQN
from reef_sb3.moe import BatchedExperts

ALGOS: dict[str, Any] = rl_zoo3.utils.ALGOS
"""rl_zoo3's own dict (every zoo module imports this one object), with ours added."""


def register_algos() -> None:
    """Add ``ddqn`` and ``moe`` to rl_zoo3's ``ALGOS`` (idempotent)."""
    ALGOS["ddqn"] = DDQN
    ALGOS["moe"] = BatchedExperts
    assert rl_zoo3.ALGOS is ALGOS


register_algos()
