"""What callers pass as tasks, turned into task sets and samplers.

- :func:`resolve_tasks` -- what the envs call on their ``tasks=`` argument.
- :func:`as_task_set` -- the one converter of "anything finite" to a
  :class:`~reef_sb3.tasks.TaskSet`.
- :func:`test_set_for` -- the one train -> test set mapper.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.tasks.builtin import _builtin_files, available_task_sets, task_set
from reef_sb3.tasks.task import Task, TaskSampler, TaskSet

__all__ = ["as_task_set", "resolve_tasks", "test_set_for"]


# --------------------------------------------------------------------------------------------
# What envs call on their `tasks=` argument
# --------------------------------------------------------------------------------------------
class _CheckedSampler:
    """Wraps a sampler of unknown output and checks each task's context length."""

    def __init__(self, sampler: TaskSampler, context_dim: int) -> None:
        self.sampler = sampler
        self.context_dim = context_dim

    def sample(self, rng: np.random.Generator) -> Task:
        task = self.sampler.sample(rng)
        if not isinstance(task, Task):
            raise TypeError(f"{self.sampler!r}.sample() must return a Task, got {type(task)}")
        _check_dim(task, self.context_dim)
        return task

    def __repr__(self) -> str:
        return f"_CheckedSampler({self.sampler!r}, context_dim={self.context_dim})"


def _check_dim(task: Task, context_dim: int) -> None:
    if task.context_dim != context_dim:
        raise ValueError(
            f"task {task.name!r} has a context of length {task.context_dim}, "
            f"but the env expects length {context_dim}"
        )


def as_task_set(tasks: Any, name: str = "custom", what: str = "tasks") -> TaskSet:
    """The one converter of "anything finite" to a :class:`TaskSet`: a TaskSet (as it is), a
    built-in set's name, the path of a task-set YAML file, a :class:`Task`, a mapping
    (:meth:`TaskSet.from_dict`, ``name`` the default name) or a list of tasks.

    :param name: the set's name when ``tasks`` gives none (a mapping, a list).
    :param what: what ``tasks`` is, for the messages (e.g. ``"train_tasks"``).
    :raises ValueError: an unknown set name or missing file (with the valid names), an empty
        set, tasks of different context lengths.
    :raises TypeError: anything else, e.g. a sampler such as :class:`CurrentSampler` (it has
        no finite list of tasks to train one expert each or to evaluate one by one).
    """
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, str | os.PathLike):
        text = os.fspath(tasks)
        if text in available_task_sets():
            return task_set(text)
        if os.path.isfile(text):
            return TaskSet.from_yaml(text)
        raise ValueError(
            f"unknown task set {text!r} for {what}; valid names: {available_task_sets()} "
            "(or a path to a YAML file)"
        )
    if isinstance(tasks, Task):
        return TaskSet(tasks.name, [tasks])
    if isinstance(tasks, Mapping):
        return TaskSet.from_dict(tasks, default_name=name)
    if isinstance(tasks, Sequence):
        return TaskSet(name, list(tasks))
    raise TypeError(
        f"{what} must be a finite task set (a name, a YAML path, a TaskSet, a Task, a list of "
        f"Task or a mapping); got {type(tasks).__name__}. Samplers such as CurrentSampler have "
        "no finite list of tasks: build a TaskSet of the contexts instead."
    )


def test_set_for(train: TaskSet, source: Any = None) -> TaskSet | None:
    """The one train -> test set mapper: the held-out set that goes with a training set, or
    None.

    ``<group>/train`` -> ``<group>/test`` among the built-in sets (also when ``train`` has the
    contexts of a built-in ``*/train`` set, to within 1e-6 per entry); for a YAML file
    ``.../train.yaml`` or ``..._train.yaml`` (``source``), the sibling file with ``train``
    replaced by ``test``.
    """
    builtins = available_task_sets()
    names = [train.name]
    names += [
        n
        for n in builtins
        if n.endswith("/train")
        and len(task_set(n)) == len(train)
        and np.allclose(task_set(n).contexts, train.contexts, atol=1e-6)
    ]
    for name in names:
        if name.endswith("/train") and f"{name[: -len('train')]}test" in builtins:
            return task_set(f"{name[: -len('train')]}test")
    if isinstance(source, str | os.PathLike) and os.path.isfile(source):
        path = Path(source)
        if "train" in path.stem:
            sibling = path.with_name(path.stem.replace("train", "test") + path.suffix)
            if sibling.is_file():
                return TaskSet.from_yaml(sibling)
    return None


def resolve_tasks(tasks: Any, context_dim: int) -> TaskSampler | None:
    """Turn an env's ``tasks=`` argument into an object with ``.sample(rng) -> Task``.

    :param tasks: one of
        - ``None`` -> ``None`` (the env keeps its fixed context);
        - a built-in set name (``"reef_grid/train"``) or a path to a YAML task-set file;
        - a :class:`TaskSet`, a :class:`Task`, a list of :class:`Task`, or a mapping
          ``{task_name: context}`` (or the YAML-style ``{"name", "tasks"}`` mapping);
        - any object with ``.sample(rng) -> Task`` (e.g. :class:`CurrentSampler`).
    :param context_dim: the context length the env expects.
    :return: a :class:`TaskSet` (finite inputs, every task checked now) or a sampler whose
        draws are checked at sampling time; ``None`` for ``None``.
    :raises ValueError: a task's context has the wrong length (the message names the task, its
        length and the expected one), an unknown set name, or an empty set.
    """
    if tasks is None:
        return None
    if isinstance(tasks, str | os.PathLike):
        text = os.fspath(tasks)
        if text in _builtin_files():
            resolved: Any = task_set(text)
        elif text.endswith((".yaml", ".yml")) or os.path.isfile(text):
            resolved = TaskSet.from_yaml(text)
        else:
            raise ValueError(
                f"unknown task set {text!r}; valid names: {available_task_sets()} "
                "(or pass a path to a YAML file)"
            )
    elif isinstance(tasks, TaskSet):
        resolved = tasks
    elif isinstance(tasks, Task):
        resolved = TaskSet(tasks.name, [tasks])
    elif isinstance(tasks, Mapping):
        resolved = TaskSet.from_dict(tasks)
    elif isinstance(tasks, TaskSampler) and not isinstance(tasks, Sequence):
        dim = getattr(tasks, "context_dim", None)
        if dim is not None and int(dim) != context_dim:
            raise ValueError(
                f"task sampler {tasks!r} draws contexts of length {dim}, "
                f"but the env expects length {context_dim}"
            )
        return _CheckedSampler(tasks, context_dim)
    elif isinstance(tasks, Sequence):
        resolved = TaskSet("custom", list(tasks))
    else:
        raise TypeError(
            "tasks must be None, a task-set name, a YAML path, a TaskSet, a list of Task, a "
            f"mapping, or an object with .sample(rng); got {type(tasks).__name__}"
        )
    for task in resolved:
        _check_dim(task, context_dim)
    return resolved
