"""Tasks, task sets and task samplers for contextual multi-task RL (:mod:`reef_sb3.tasks.task`,
the former ``reef_sb3/tasks.py``); every name stays importable from ``reef_sb3.tasks``."""

from reef_sb3.tasks.task import (
    AUV_CONTEXT_DIM,
    AUV_MAX_CURRENT,
    DEFAULT_CURRENT,
    DYNAMIC_CURRENT_VARIATION,
    GRID_COLOURS,
    GRID_CONTEXT_DIM,
    ORGANISM_TYPES,
    CurrentSampler,
    Task,
    TaskSampler,
    TaskSet,
    as_task_set,
    auv_task_set,
    available_task_sets,
    check_finite,
    check_interest_mask,
    current_vector,
    resolve_tasks,
    task_set,
    test_set_for,
    validate_context,
)
from reef_sb3.tasks.task import (
    _CheckedSampler as _CheckedSampler,  # old pickles name reef_sb3.tasks._CheckedSampler
)

__all__ = [
    "AUV_CONTEXT_DIM",
    "AUV_MAX_CURRENT",
    "DEFAULT_CURRENT",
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
    "check_interest_mask",
    "current_vector",
    "resolve_tasks",
    "task_set",
    "test_set_for",
    "validate_context",
]
