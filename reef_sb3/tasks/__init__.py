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

The package, one concern per module (every name below is imported from ``reef_sb3.tasks``):

- :mod:`~reef_sb3.tasks.contexts`: the context layouts of ``reef_auv`` (7,) and ``reef_grid``
  (6,) and their constants (:data:`ORGANISM_TYPES`, :data:`GRID_COLOURS`,
  :data:`AUV_CONTEXT_DIM`, :data:`GRID_CONTEXT_DIM`, :data:`AUV_MAX_CURRENT`,
  :data:`DEFAULT_CURRENT`, :data:`DYNAMIC_CURRENT_VARIATION`), and the checks the envs share
  (:func:`check_finite`, :func:`validate_context`, :func:`check_interest_mask`);
- :mod:`~reef_sb3.tasks.task`: :class:`Task`, :class:`TaskSampler`, :class:`TaskSet` and the
  YAML format of a task set;
- :mod:`~reef_sb3.tasks.auv`: the AUV's currents as tasks (:func:`current_vector`,
  :class:`CurrentSampler`, :func:`auv_task_set`);
- :mod:`~reef_sb3.tasks.builtin`: the built-in sets (:func:`available_task_sets`,
  :func:`task_set`);
- :mod:`~reef_sb3.tasks.resolve`: what callers pass as tasks, resolved (:func:`resolve_tasks`,
  :func:`as_task_set`, :func:`test_set_for`).

Objects pickled before the package existed name their classes ``reef_sb3.tasks.<name>``
(``Task``, ``TaskSet``, ``CurrentSampler``, ``_CheckedSampler``); those names stay here, so they
still load.
"""

from reef_sb3.tasks.auv import CurrentSampler, auv_task_set, current_vector
from reef_sb3.tasks.builtin import available_task_sets, task_set
from reef_sb3.tasks.contexts import (
    AUV_CONTEXT_DIM,
    AUV_MAX_CURRENT,
    DEFAULT_CURRENT,
    DYNAMIC_CURRENT_VARIATION,
    GRID_COLOURS,
    GRID_CONTEXT_DIM,
    ORGANISM_TYPES,
    check_finite,
    check_interest_mask,
    validate_context,
)
from reef_sb3.tasks.resolve import (
    _CheckedSampler as _CheckedSampler,  # old pickles name reef_sb3.tasks._CheckedSampler
)
from reef_sb3.tasks.resolve import as_task_set, resolve_tasks, test_set_for
from reef_sb3.tasks.task import Task, TaskSampler, TaskSet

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
