"""Expert algorithms and task sets of a mixture of experts, from names, paths or objects."""

from __future__ import annotations

import importlib
import os
from collections.abc import Mapping, Sequence
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from reef_sb3.tasks import Task, TaskSet, available_task_sets, task_set

__all__ = ["ALGOS", "finite_tasks", "resolve_algo"]

ALGOS: dict[str, str] = {
    "ddqn": "reef_sb3.ddqn.DDQN",  # Double DQN (this package)
    "dqn": "stable_baselines3.DQN",  # SB3's vanilla DQN
    "qrdqn": "sb3_contrib.QRDQN",  # sb3-contrib's quantile-regression DQN
}
"""Algorithm names accepted by :func:`resolve_algo` (lower case), and their class paths."""


def resolve_algo(algo: type[BaseAlgorithm] | str) -> type[BaseAlgorithm]:
    """An SB3 algorithm class from a class, a name in :data:`ALGOS`, or a dotted class path.

    :raises ValueError: an unknown name, or something that is not an SB3 algorithm class.
    """
    if isinstance(algo, str):
        path = ALGOS.get(algo.lower(), algo)
        module_name, _, attr = path.rpartition(".")
        if not module_name:
            raise ValueError(
                f"unknown algorithm {algo!r}; valid names: {sorted(ALGOS)} (or a dotted path)"
            )
        try:
            algo = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(
                f"unknown algorithm {path!r} ({exc}); valid names: {sorted(ALGOS)}"
            ) from exc
    if not (isinstance(algo, type) and issubclass(algo, BaseAlgorithm)):
        raise ValueError(f"algo must be an SB3 algorithm class or name, got {algo!r}")
    return algo


def finite_tasks(tasks: Any) -> TaskSet:
    """A :class:`TaskSet` from a set name, YAML path, TaskSet, Task, list of Task or mapping.

    :raises ValueError: an empty set, or tasks of different context lengths (from
        :class:`TaskSet`).
    :raises TypeError: anything else (e.g. a sampler such as ``CurrentSampler``).
    """
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, str | os.PathLike):
        name = os.fspath(tasks)
        return task_set(name) if name in available_task_sets() else TaskSet.from_yaml(name)
    if isinstance(tasks, Task):
        return TaskSet(tasks.name, [tasks])
    if isinstance(tasks, Mapping):
        return TaskSet.from_dict(tasks)
    if isinstance(tasks, Sequence):
        return TaskSet("custom", list(tasks))
    raise TypeError(
        "a mixture needs a finite task set (a set name, YAML path, TaskSet, list of Task or "
        f"mapping), got {type(tasks).__name__}"
    )
