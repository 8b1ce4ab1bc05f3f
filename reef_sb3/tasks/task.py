"""Tasks, task sets and task samplers for contextual multi-task RL.

A *task* is a name plus a context vector ``c`` (1-D, float32). The envs read ``c`` at reset;
:class:`reef_sb3.ContextObservation` appends it to the observation.

- :class:`Task` -- one task: ``Task("north/red", [0, 0.5, 0, 1, 0, 0, 0])``, optionally with
  env options that come with it (``options={"current_variation": {...}}``, read by the env at
  each episode of the task).
- :class:`TaskSet` -- a finite set sampled uniformly per episode (the paper's train/test sets).
- :class:`CurrentSampler` -- the continuous CMDP of the AUV task: currents drawn from ranges.
- :func:`task_set` -- the built-in sets, stored as YAML in ``reef_sb3/task_sets/``.
- :func:`resolve_tasks` -- what the envs call on their ``tasks=`` argument.

Context layouts:

- ``reef_auv`` (7,): ``(c_x, c_y, c_z, o_red, o_blue, o_green, o_black)``; current in the world
  frame [m/s] (x east, y north, z up), then a {0,1} mask of the organism types of interest.
- ``reef_grid`` (6,): {0,1} mask over the colours in the paper's order
  ``(red, blue, green, yellow, purple, grey)``.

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
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from functools import cache, lru_cache
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol, overload, runtime_checkable

import numpy as np

__all__ = [
    "AUV_CONTEXT_DIM",
    "AUV_MAX_CURRENT",
    "DYNAMIC_CURRENT_VARIATION",
    "GRID_COLOURS",
    "GRID_CONTEXT_DIM",
    "ORGANISM_TYPES",
    "CurrentSampler",
    "Task",
    "TaskSampler",
    "TaskSet",
    "as_task_set",
    "auv_task_set",
    "available_task_sets",
    "check_finite",
    "resolve_tasks",
    "task_set",
    "test_set_for",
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

_TASK_SET_DIR = "task_sets"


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


# --------------------------------------------------------------------------------------------
# Continuous CMDP sampler for the AUV
# --------------------------------------------------------------------------------------------
def _organism_mask(spec: str | Sequence[float]) -> tuple[np.ndarray, str]:
    """(4,) {0,1} mask and a name for an organism spec: a type, ``"all"``, ``"red+blue"``,
    or a mask of 4 numbers."""
    if isinstance(spec, str):
        parts = list(ORGANISM_TYPES) if spec == "all" else spec.split("+")
        unknown = [p for p in parts if p not in ORGANISM_TYPES]
        if unknown:
            raise ValueError(
                f"unknown organism type(s) {unknown}; valid: {list(ORGANISM_TYPES)} or 'all'"
            )
        mask = np.array([float(t in parts) for t in ORGANISM_TYPES], dtype=np.float32)
    else:
        mask = validate_context(spec, len(ORGANISM_TYPES), name="organism mask")
        if not np.all((mask == 0.0) | (mask == 1.0)):
            raise ValueError(f"an organism mask must be 0/1, got {mask.tolist()}")
    if not mask.any():
        raise ValueError("an organism spec must name at least one type of interest")
    chosen = [t for t, m in zip(ORGANISM_TYPES, mask, strict=True) if m]
    name = "all" if len(chosen) == len(ORGANISM_TYPES) else "+".join(chosen)
    return mask, name


def _as_range(value: float | Sequence[float], what: str) -> tuple[float, float]:
    if isinstance(value, int | float):
        lo = hi = float(value)
    else:
        if len(value) != 2:
            raise ValueError(f"{what} must be a number or a (low, high) pair, got {value!r}")
        lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{what} must be finite with low <= high, got ({lo}, {hi})")
    return lo, hi


def current_vector(magnitude: float, bearing_deg: float) -> np.ndarray:
    """(3,) world-frame current [m/s] flowing towards compass ``bearing_deg`` (0 = north = +y,
    90 = east = +x), horizontal (c_z = 0)."""
    rad = math.radians(bearing_deg)
    # round away the 1e-17 residues of sin/cos at the cardinal bearings (east -> c_y = 0 exactly)
    c_x = round(magnitude * math.sin(rad), 12)
    c_y = round(magnitude * math.cos(rad), 12)
    return np.array([c_x, c_y, 0.0], dtype=np.float32)


class CurrentSampler:
    """Continuous task distribution of the AUV reef task: random currents, chosen organisms.

    Each :meth:`sample` draws, in this order, a current bearing uniform in ``direction_deg``,
    a magnitude uniform in ``magnitude``, and one entry of ``organisms`` uniformly.

    :param magnitude: current speed [m/s], a number (fixed) or a ``(low, high)`` range,
        within [0, :data:`AUV_MAX_CURRENT`] (so that every direction gives a current the env
        takes).
    :param direction_deg: compass bearing the current flows *towards* [deg] (0 = north = +y,
        90 = east = +x, clockwise), a number or a ``(low, high)`` range.
    :param organisms: the organism-of-interest part of the context. A string (``"red"``,
        ``"all"``, ``"red+blue"``) or a 4-number mask fixes it; a list of such entries is drawn
        from uniformly. Default: one of the four types.

    Task names describe the draw, e.g. ``"current(0.42m/s@37deg)/red"``; contexts are (7,):
    ``(c_x, c_y, 0, o_red, o_blue, o_green, o_black)``.
    """

    context_dim: int = AUV_CONTEXT_DIM

    def __init__(
        self,
        magnitude: float | Sequence[float] = (0.0, DEFAULT_CURRENT),
        direction_deg: float | Sequence[float] = (0.0, 360.0),
        organisms: str | Sequence[str | Sequence[float]] = ORGANISM_TYPES,
    ) -> None:
        self.magnitude = _as_range(magnitude, "magnitude")
        if self.magnitude[0] < 0.0:
            raise ValueError(f"magnitude must be >= 0 m/s, got {self.magnitude}")
        if self.magnitude[1] > AUV_MAX_CURRENT:
            raise ValueError(
                f"magnitude must be <= {AUV_MAX_CURRENT} m/s, the largest horizontal current "
                f"component ReefAUV-v0 takes, got {self.magnitude}"
            )
        self.direction_deg = _as_range(direction_deg, "direction_deg")
        if isinstance(organisms, str) or (
            len(organisms) > 0 and all(isinstance(x, int | float) for x in organisms)
        ):
            choices: list[str | Sequence[float]] = [organisms]  # type: ignore[list-item]
        else:
            choices = list(organisms)
        if not choices:
            raise ValueError("organisms must give at least one choice")
        self._organisms = [_organism_mask(spec) for spec in choices]

    def sample(self, rng: np.random.Generator) -> Task:
        """Draw one task: (7,) context ``(current [m/s] (3,), organism mask (4,))``."""
        bearing = float(rng.uniform(*self.direction_deg)) % 360.0
        speed = float(rng.uniform(*self.magnitude))
        mask, org_name = self._organisms[int(rng.integers(len(self._organisms)))]
        context = np.concatenate([current_vector(speed, bearing), mask])
        return Task(f"current({speed:.2f}m/s@{bearing:.0f}deg)/{org_name}", context)

    def __repr__(self) -> str:
        orgs = [name for _, name in self._organisms]
        return (
            f"CurrentSampler(magnitude={self.magnitude}, direction_deg={self.direction_deg}, "
            f"organisms={orgs})"
        )


# --------------------------------------------------------------------------------------------
# Built-in task sets
# --------------------------------------------------------------------------------------------
def auv_task_set(split: str = "train", magnitude: float = DEFAULT_CURRENT) -> TaskSet:
    """The built-in AUV task set ``reef_auv/<split>`` (its YAML file, the one copy: ``train``,
    ``test`` or ``dynamic``) with every non-zero horizontal current rescaled to ``magnitude``
    [m/s], its direction kept (the files hold the paper's 0.5 m/s).

    - ``"train"`` (20): currents {north, east, south, west, none} x one type of interest;
    - ``"test"`` (17): currents {north_east, south_east, north_west, south_west} x one type,
      plus no current with all four types (``"none/all"``);
    - ``"dynamic"`` (20, ours): the train tasks, names and mean currents, with the current
      varying within each episode (option ``current_variation`` =
      :data:`DYNAMIC_CURRENT_VARIATION`).

    Names are ``"<current>/<type>"``; N = +y, E = +x.

    :raises ValueError: an unknown split, a ``magnitude`` that is negative or above
        :data:`AUV_MAX_CURRENT`.
    """
    if split not in ("train", "test", "dynamic"):
        raise ValueError(f"split must be 'train', 'test' or 'dynamic', got {split!r}")
    if not 0.0 <= float(magnitude) <= AUV_MAX_CURRENT:
        raise ValueError(f"magnitude must be in [0, {AUV_MAX_CURRENT}] m/s, got {magnitude!r}")
    base = task_set(f"reef_auv/{split}")
    if magnitude == DEFAULT_CURRENT:
        return base
    tasks = []
    for task in base:
        context = task.context.copy()
        speed = float(np.hypot(*context[:2]))
        if speed > 0:
            context[:2] *= magnitude / speed
        tasks.append(Task(task.name, context, task.options))
    return TaskSet(base.name, tasks, description=base.description)


@lru_cache(maxsize=1)
def _builtin_files() -> dict[str, Any]:
    root = resources.files("reef_sb3") / _TASK_SET_DIR
    found: dict[str, Any] = {}
    for group in root.iterdir():
        if not group.is_dir():
            continue
        for item in group.iterdir():
            if item.name.endswith((".yaml", ".yml")):
                found[f"{group.name}/{item.name.rsplit('.', 1)[0]}"] = item
    return dict(sorted(found.items()))


def available_task_sets() -> list[str]:
    """Names of the built-in task sets, e.g. ``["reef_auv/test", "reef_auv/train", ...]``."""
    return list(_builtin_files())


@cache
def _load_builtin(name: str) -> TaskSet:
    import yaml

    with _builtin_files()[name].open("r", encoding="utf-8") as fh:
        ts = TaskSet.from_dict(yaml.safe_load(fh), default_name=name)
    if ts.name != name:
        raise ValueError(f"built-in task set file {name!r} declares name {ts.name!r}")
    return ts


def task_set(name: str) -> TaskSet:
    """A built-in task set by name (see :func:`available_task_sets`).

    :raises ValueError: unknown name; the message lists the valid names.
    """
    if name not in _builtin_files():
        raise ValueError(
            f"unknown task set {name!r}; valid names: {available_task_sets()} "
            "(or pass a path to a YAML file)"
        )
    return _load_builtin(name)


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
