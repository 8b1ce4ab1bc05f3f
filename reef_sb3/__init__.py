"""reef-sb3: contextual multi-task RL for autonomous underwater reef monitoring.

Importing the package registers its Gymnasium environments:

* ``ReefAUV-v0``: a PyBullet torpedo AUV searching a reef (:class:`reef_sb3.envs.ReefAUVEnv`);
* ``ReefGrid-Fixed-v0`` and ``ReefGrid-Random-v0``: the Minigrid reef toy with a fixed or a
  random layout (:class:`reef_sb3.envs.ReefGridEnv`).

The public names below are imported on first use, so ``import reef_sb3`` (for example with
rl_zoo3's ``--gym-packages reef_sb3``, or in a vec-env worker) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium

from reef_sb3.version import __version__

ENV_IDS: tuple[str, ...] = ("ReefAUV-v0", "ReefGrid-Fixed-v0", "ReefGrid-Random-v0")

_EXPORTS: dict[str, str] = {
    "ContextObservation": "reef_sb3.wrappers",
    "VecContextObservation": "reef_sb3.wrappers",
    "ReefAUVVecEnv": "reef_sb3.envs.reef_auv_vec",
    "ReefGridVecEnv": "reef_sb3.envs.reef_grid_vec",
    "make_task_vec_env": "reef_sb3.vec_env",
    "seed_each": "reef_sb3.vec_env",
    "CurrentSampler": "reef_sb3.tasks",
    "Task": "reef_sb3.tasks",
    "TaskSet": "reef_sb3.tasks",
    "task_set": "reef_sb3.tasks",
    "DDQN": "reef_sb3.ddqn",
    "MixtureOfExperts": "reef_sb3.moe",
    "BatchedExperts": "reef_sb3.moe",
    "train_experts": "reef_sb3.moe",
    "MultiTaskEvalCallback": "reef_sb3.evaluation",
    "MultiTaskEvaluator": "reef_sb3.evaluation",
    "load_results": "reef_sb3.evaluation",
}


def register_reef_envs() -> None:
    """Register the package's env ids with Gymnasium (idempotent)."""
    specs = {
        "ReefAUV-v0": ("reef_sb3.envs.reef_auv:ReefAUVEnv", {}),
        "ReefGrid-Fixed-v0": ("reef_sb3.envs.reef_grid:ReefGridEnv", {"layout": "fixed"}),
        "ReefGrid-Random-v0": ("reef_sb3.envs.reef_grid:ReefGridEnv", {"layout": "random"}),
    }
    for env_id, (entry_point, kwargs) in specs.items():
        if env_id not in gymnasium.registry:
            # Episode limits are enforced by the envs themselves (their ``max_steps``).
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=kwargs)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'reef_sb3' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


register_reef_envs()

__all__ = ["ENV_IDS", "__version__", "register_reef_envs", *_EXPORTS]
