"""The built-in task sets, stored as YAML in ``reef_sb3/task_sets/<group>/<split>.yaml``
(package data, ``setup.cfg``'s ``[options.package_data]``), found with
``importlib.resources`` under the ``reef_sb3`` package, so from a wheel too.

- :func:`available_task_sets` -- their names, e.g. ``"reef_grid/train"``;
- :func:`task_set` -- one by name (loaded once, then cached).

File format: :mod:`reef_sb3.tasks.task`.
"""

from __future__ import annotations

from functools import cache, lru_cache
from importlib import resources
from typing import Any

from reef_sb3.tasks.task import TaskSet

__all__ = ["available_task_sets", "task_set"]

_TASK_SET_DIR = "task_sets"
"""The built-in sets' folder, relative to the ``reef_sb3`` package (not to this module)."""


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
