"""Tasks and finite task sets of a contextual MDP.

A *task* is a name plus a context vector ``c`` (1-D, float32; layouts in
:mod:`reef_sb3.tasks.contexts`). The envs read ``c`` at reset;
:class:`reef_sb3.ContextObservation` appends it to the observation.

- :class:`Task` -- one task: ``Task("north/red", [0, 0.5, 0, 1, 0, 0, 0])``, optionally with
  env options that come with it (``options={"current_variation": {...}}``, read by the env at
  each episode of the task).
- :class:`TaskSet` -- a finite set sampled uniformly per episode (the paper's train/test sets).
- :class:`TaskSampler` -- what the envs need: anything with ``.sample(rng) -> Task``.

YAML format of a task set (``TaskSet.from_yaml``)::

    name: reef_grid/train
    description: optional free text
    options: {}          # optional: env options of every task (see Task.options)
    tasks:
      red:   [1, 0, 0, 0, 0, 0]
      green: [0, 0, 1, 0, 0, 0]
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol, overload, runtime_checkable

import numpy as np

from reef_sb3.tasks.contexts import validate_context

__all__ = ["Task", "TaskSampler", "TaskSet"]


# --------------------------------------------------------------------------------------------
# Task
# --------------------------------------------------------------------------------------------
def _frozen(value: Any) -> Any:
    """A hashable stand-in for an option value: mappings as sorted item tuples, sequences
    and arrays as tuples, anything else as it is."""
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _frozen(v)) for k, v in value.items()))
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    return value


def _plain(value: Any) -> Any:
    """An option value as plain YAML data: mappings as dicts, dataclasses as dicts of their
    fields, tuples as lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """One task of a contextual MDP: a name, its context vector, and env options.

    :param name: a readable, unique name within its set, e.g. ``"north/red"``.
    :param context: (d,) context vector; stored as a read-only float32 array. Must be finite.
    :param options: env options that come with the task, ``{option name: value}`` (read-only
        once made): the env applies them to every episode of this task, over its own
        settings. ``ReefAUV-v0`` knows ``"current_variation"`` (a
        ``reef_sb3.envs.currents.CurrentVariation``, a mapping of its fields, or None
        for a constant current) and rejects any other name when it is built.

    Tasks compare and hash by ``(name, context values, options)``, so they can be dict keys.
    """

    name: str
    context: np.ndarray
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a task name must be a non-empty string, got {self.name!r}")
        arr = validate_context(self.context, None, name=f"task {self.name!r}")
        arr.flags.writeable = False
        object.__setattr__(self, "context", arr)
        if not isinstance(self.options, Mapping) or not all(
            isinstance(k, str) for k in self.options
        ):
            raise TypeError(
                f"task {self.name!r}: options must be a mapping of option names, got "
                f"{self.options!r}"
            )
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    def __getstate__(self) -> dict[str, Any]:
        return {"name": self.name, "context": self.context, "options": dict(self.options)}

    def __setstate__(self, state: dict[str, Any]) -> None:  # pickle, copy.deepcopy
        context = np.array(state["context"], dtype=np.float32)
        context.flags.writeable = False
        object.__setattr__(self, "name", state["name"])
        object.__setattr__(self, "context", context)
        object.__setattr__(self, "options", MappingProxyType(dict(state.get("options", {}))))

    @property
    def context_dim(self) -> int:
        """Length of the context vector."""
        return int(self.context.shape[0])

    def _key(self) -> tuple[str, tuple[float, ...], Any]:
        return self.name, tuple(self.context.tolist()), _frozen(self.options)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Task):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        options = f", options={dict(self.options)!r}" if self.options else ""
        return f"Task({self.name!r}, {self.context.tolist()}{options})"


@runtime_checkable
class TaskSampler(Protocol):
    """Anything that draws a :class:`Task` from a numpy ``Generator`` (what the envs need)."""

    def sample(self, rng: np.random.Generator) -> Task:  # pragma: no cover - protocol
        ...


# --------------------------------------------------------------------------------------------
# TaskSet
# --------------------------------------------------------------------------------------------
class TaskSet(Sequence[Task]):
    """A finite, ordered, non-empty set of tasks with one context length.

    :param name: name of the set, e.g. ``"reef_grid/train"``.
    :param tasks: a sequence of :class:`Task`, or a mapping ``{task_name: context_list}``.
    :param description: optional free text (kept from YAML files).
    :param options: env options of every task (:attr:`Task.options`), under each task's own
        (a task's own value of an option wins).
    :raises ValueError: empty, duplicate task names, or contexts of different lengths.

    ``sample(rng)`` draws uniformly (what multi-task training uses). Index by position
    (``ts[0]``) or look up by name (``ts.get("red")``); ``ts.contexts`` is (n_tasks, d).
    """

    def __init__(
        self,
        name: str,
        tasks: Sequence[Task] | Mapping[str, Sequence[float]],
        description: str = "",
        options: Mapping[str, Any] | None = None,
    ) -> None:
        if isinstance(tasks, Mapping):
            task_list = [Task(str(k), v) for k, v in tasks.items()]
        else:
            task_list = [t if isinstance(t, Task) else Task(*t) for t in tasks]
        if options:
            task_list = [Task(t.name, t.context, {**options, **t.options}) for t in task_list]
        if not task_list:
            raise ValueError(f"task set {name!r} is empty: give at least one task")
        names = [t.name for t in task_list]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"task set {name!r} has duplicate task names: {dupes}")
        dims = {t.context_dim for t in task_list}
        if len(dims) > 1:
            lengths = {t.name: t.context_dim for t in task_list}
            raise ValueError(f"task set {name!r} mixes context lengths: {lengths}")
        self.name = str(name)
        self.description = str(description)
        self._tasks: tuple[Task, ...] = tuple(task_list)
        self._by_name = {t.name: t for t in task_list}

    # -- Sequence protocol ---------------------------------------------------------------
    @overload
    def __getitem__(self, index: int) -> Task: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[Task]: ...

    def __getitem__(self, index: int | slice) -> Task | Sequence[Task]:
        return self._tasks[index]

    def __len__(self) -> int:
        return len(self._tasks)

    def __iter__(self) -> Iterator[Task]:
        return iter(self._tasks)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TaskSet):
            return NotImplemented
        return self.name == other.name and self._tasks == other._tasks

    def __hash__(self) -> int:
        return hash((self.name, self._tasks))

    def __repr__(self) -> str:
        return f"TaskSet({self.name!r}, {len(self)} tasks: {list(self.names)})"

    # -- accessors ----------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """Task names, in order."""
        return tuple(t.name for t in self._tasks)

    @property
    def context_dim(self) -> int:
        """Length of every task's context."""
        return self._tasks[0].context_dim

    @property
    def contexts(self) -> np.ndarray:
        """(n_tasks, context_dim) float32 array of the contexts, in order."""
        return np.stack([t.context for t in self._tasks]).astype(np.float32)

    def get(self, name: str) -> Task:
        """The task called ``name``; raises ``KeyError`` listing the valid names."""
        try:
            return self._by_name[name]
        except KeyError:
            valid = list(self.names)
            raise KeyError(f"no task {name!r} in {self.name!r}; tasks: {valid}") from None

    def sample(self, rng: np.random.Generator) -> Task:
        """Draw one task uniformly at random with ``rng`` (one ``rng.integers`` call)."""
        return self._tasks[int(rng.integers(len(self._tasks)))]

    # -- (de)serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The YAML-ready form ``{"name", "description", "options", "tasks": {name:
        [floats]}}`` (``options`` only where the tasks have some).

        :raises ValueError: the tasks have different options (the format has one block per
            set).
        """
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        options = {_frozen(t.options) for t in self._tasks}
        if len(options) > 1:
            raise ValueError(
                f"task set {self.name!r}: its tasks have different options, but a task-set "
                "file holds one options block for all its tasks"
            )
        if self._tasks[0].options:
            out["options"] = _plain(self._tasks[0].options)
        out["tasks"] = {t.name: [float(x) for x in t.context.tolist()] for t in self._tasks}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], default_name: str = "custom") -> TaskSet:
        """Build from ``{"name": ..., "options": {...}, "tasks": {name: context}}`` (name,
        description and options optional) or a bare ``{name: context}``."""
        if "tasks" in data:
            return cls(
                str(data.get("name", default_name)),
                data["tasks"] or {},
                description=str(data.get("description", "")),
                options=data.get("options") or None,
            )
        return cls(default_name, data)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> TaskSet:
        """Load a task set from a YAML file (format in the module docstring)."""
        import yaml

        path = Path(path)
        with path.open(encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
        if not isinstance(data, Mapping):
            raise ValueError(f"{path}: a task-set file must hold a mapping, got {type(data)}")
        return cls.from_dict(data, default_name=path.stem)

    def to_yaml(self, path: str | os.PathLike[str]) -> None:
        """Write the set to ``path`` in the format :meth:`from_yaml` reads."""
        import yaml

        with Path(path).open("w", encoding="utf-8") as fh:
            yaml.safe_dump(self.to_dict(), fh, sort_keys=False, default_flow_style=None)
