"""The environments of reef-sb3 (the top-level ``envs/`` folder, installed as
``reef_sb3.envs``). Physics, organisms and rendering are kept apart from the Gymnasium API.

Names are imported on first use, so the grid toy does not import PyBullet.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "ReefAUVEnv": "reef_sb3.envs.reef_auv",
    "ReefAUVConfig": "reef_sb3.envs.reef_auv",
    "ReefAUVVecEnv": "reef_sb3.envs.reef_auv_vec",
    "validate_auv_context": "reef_sb3.envs.reef_auv",
    "TorpedoAUV": "reef_sb3.envs.torpedo",
    "TorpedoFleet": "reef_sb3.envs.torpedo",
    "NumbaTorpedoFleet": "reef_sb3.envs.torpedo",
    "TorpedoParams": "reef_sb3.envs.torpedo_params",
    "ReefGridEnv": "reef_sb3.envs.reef_grid",
    "ReefGridVecEnv": "reef_sb3.envs.reef_grid_vec",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'reef_sb3.envs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = list(_EXPORTS)
