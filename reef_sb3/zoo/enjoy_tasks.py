"""The tasks that ``reef-enjoy`` plays, and each task's split.

``--tasks`` (set names or YAML paths), or by default the run's training set (``env_kwargs
["tasks"]`` of its config; for ``moe`` the experts' tasks) plus the matching test set
(``reef_grid/train`` -> ``reef_grid/test``) when there is one; ``--task NAME`` keeps only the
named tasks. A task's *split* is ``train`` if its context is one the run trained on (the
config's task set, or the MoE's experts) and ``test`` otherwise.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import yaml

from reef_sb3.moe import MixtureOfExperts
from reef_sb3.tasks import Task, TaskSet, as_task_set, available_task_sets, test_set_for
from reef_sb3.zoo.enjoy_run import EnjoyError

__all__ = ["CONTEXT_ATOL", "select_tasks"]

CONTEXT_ATOL = 1e-6
"""Per-entry tolerance for a task's context to count as a training context."""


def _as_finite_set(tasks: Any, where: str) -> TaskSet | None:
    """A TaskSet from a config's ``tasks`` value (:func:`reef_sb3.tasks.as_task_set`), or None
    when it is not a finite set (a sampler such as ``CurrentSampler``: nothing to play)."""
    try:
        return as_task_set(tasks, "train", f"the tasks of {where}")
    except TypeError:
        return None
    except (ValueError, OSError, yaml.YAMLError) as exc:
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot read the task set {tasks!r} of {where}: {message}") from None


def _named_set(name: str) -> TaskSet:
    """A built-in set by name, or a YAML task-set file (``--tasks``)."""
    try:
        return as_task_set(name, what="--tasks")
    except (ValueError, OSError, yaml.YAMLError) as exc:
        raise EnjoyError(" ".join(str(exc).split())) from None


def _is_trained(task: Task, contexts: np.ndarray | None) -> bool:
    """Whether ``task``'s context is one of ``contexts`` (within :data:`CONTEXT_ATOL`)."""
    if contexts is None or contexts.shape[-1] != task.context_dim:
        return False
    return bool(np.any(np.all(np.abs(contexts - task.context) <= CONTEXT_ATOL, axis=1)))


def select_tasks(
    args: argparse.Namespace,
    config_tasks: Any,
    model: Any,
    where: str,
) -> dict[str, list[Task]]:
    """The tasks to play, by split: ``{"train": [...], "test": [...]}``.

    :param args: reads ``tasks`` (set names or YAML paths, or None) and ``task`` (names to
        keep, or None).
    :param config_tasks: ``env_kwargs["tasks"]`` of the run's config (None if absent).
    :param model: the loaded model (a mixture's experts are its training tasks).
    :param where: the config file, for messages.
    :raises EnjoyError: no tasks to default to, an unknown set, an unknown ``--task``.
    """
    train_set = _as_finite_set(config_tasks, where) if config_tasks is not None else None
    if isinstance(model, MixtureOfExperts):
        experts = TaskSet(
            train_set.name if train_set is not None else "moe",
            [Task(n, c) for n, c in zip(model.names, model.contexts, strict=True)],
        )
        train_contexts: np.ndarray | None = experts.contexts
        if train_set is None:
            train_set = experts
    else:
        train_contexts = train_set.contexts if train_set is not None else None

    if args.tasks is not None:
        sets = [_named_set(name) for name in args.tasks]
    elif train_set is not None:
        sets = [train_set]
        test_set = test_set_for(train_set, config_tasks)
        if test_set is not None:
            sets.append(test_set)
    else:
        raise EnjoyError(
            f"{where} names no finite task set (env_kwargs['tasks'] is {config_tasks!r}); "
            f"pass --tasks (e.g. one of {available_task_sets()}) or --task"
        )

    chosen: list[Task] = []
    for ts in sets:
        chosen += [t for t in ts if t not in chosen]
    if args.task is not None:
        valid = [t.name for t in chosen]
        unknown = [n for n in args.task if n not in valid]
        if unknown:
            set_names = [ts.name for ts in sets]
            raise EnjoyError(f"unknown task {unknown[0]!r} in {set_names}; valid tasks: {valid}")
        chosen = [t for t in chosen if t.name in args.task]

    by_split: dict[str, list[Task]] = {"train": [], "test": []}
    for t in chosen:
        by_split["train" if _is_trained(t, train_contexts) else "test"].append(t)
    return by_split
