"""What the batched envs (:class:`~reef_sb3.envs.reef_auv_vec.ReefAUVVecEnv`,
:class:`~reef_sb3.envs.reef_grid_vec.ReefGridVecEnv`) share: SB3's ``VecEnv`` API for N
episodes held in arrays, with per-sub-env generators, contexts and seeds as N single envs in a
``DummyVecEnv`` have them."""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from reef_sb3.tasks import Task, TaskSampler

__all__ = ["BatchedVecEnv", "check_n_envs", "checked", "per_env_seeds", "per_env_tasks"]


def check_n_envs(n_envs: Any) -> int:
    """``n_envs`` as an int, or ``ValueError`` unless it is a positive integer."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs <= 0:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    return int(n_envs)


def checked(check: Any, value: Any, name: str) -> Any:
    """``check(value)``, with ``name`` in front of any ``ValueError`` message."""
    try:
        return check(value)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from exc


def per_env_seeds(seeds: Sequence[Any], n: int, caller: str) -> list[int]:
    """``seeds`` as N Python ints, one per sub-env.

    :raises ValueError: not ``n`` of them (the message names ``caller``).
    :raises TypeError: one that is not an integer (a bool is not).
    """
    seeds = list(seeds)
    if len(seeds) != n:
        raise ValueError(f"{caller} needs {n} seeds (one per sub-env), got {len(seeds)}")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int | np.integer):
            raise TypeError(f"seeds must be integers, got {s!r}")
    return [int(s) for s in seeds]


def per_env_tasks(
    n: int,
    tasks: Sequence[Any],
    validate: Callable[[Any], np.ndarray],
    one_task_set: Callable[[Task], TaskSampler | None],
) -> tuple[list[np.ndarray], list[TaskSampler | None]]:
    """One task per sub-env, as a ``DummyVecEnv`` of single envs made with ``context=c`` or
    ``context=task.context, tasks=task``.

    :param tasks: N entries: a :class:`~reef_sb3.tasks.Task` (the sub-env draws it from the
        one-task set ``one_task_set(task)`` at every reset, as the single env's ``tasks=task``,
        and reports its name) or a context (kept; no task name).
    :param validate: the env's context check, returning the (d,) float32 context.
    :return: ``(contexts, samplers)``, N of each (``None`` for a bare context).
    :raises ValueError: ``len(tasks) != n``, or a bad entry (the message names its index).
    """
    if len(tasks) != n:
        raise ValueError(
            f"tasks has {len(tasks)} entries but n_envs is {n}: give one task or context "
            "per sub-env (or a TaskSet / task-set name to share one set)"
        )
    contexts: list[np.ndarray] = []
    samplers: list[TaskSampler | None] = []
    for i, entry in enumerate(tasks):
        if isinstance(entry, Task):
            contexts.append(checked(validate, entry.context, f"tasks[{i}]"))
            samplers.append(checked(one_task_set, entry, f"tasks[{i}]"))
        else:
            contexts.append(checked(validate, entry, f"tasks[{i}]"))
            samplers.append(None)
    return contexts, samplers


class BatchedVecEnv(VecEnv):
    """An SB3 ``VecEnv`` whose N sub-envs live in arrays of one object.

    Sub-env ``i`` has its own generator (``gymnasium.utils.seeding.np_random``, as a
    Gymnasium env's ``np_random``: seeded at a :meth:`reset` after :meth:`seed`, else drawn
    at random on first use) and its own context. Subclasses keep the contexts in
    ``_contexts`` (N, d) and ``_task_contexts`` (N, d) float32 arrays and define
    ``set_context(context, indices)``, ``reset``, ``step_async``/``step_wait`` and ``close``.

    Per sub-env attributes for :meth:`get_attr`: ``context`` (the one acting now),
    ``task_context`` and ``np_random``; every other attribute of this object is shared.
    :meth:`set_attr` sets ``context``; :meth:`env_method` calls ``set_context(context)`` and
    ``get_wrapper_attr(name)``.
    """

    _contexts: np.ndarray
    _task_contexts: np.ndarray
    _closed: bool
    _needs_reset: bool
    _actions: np.ndarray | None
    _ended: np.ndarray
    _active: np.ndarray
    spec: EnvSpec | None = None
    """The registered spec of the env id whose single envs this stands for (set by
    :func:`reef_sb3.vec_env.make_batched_vec_env`; SB3's ``VecMonitor`` logs its id), or None."""

    def __init__(self, n_envs: int, observation_space: Any, action_space: Any) -> None:
        self._rngs: list[np.random.Generator | None] = [None] * n_envs
        super().__init__(n_envs, observation_space, action_space)

    @abstractmethod
    def set_context(self, context: Any, indices: VecEnvIndices = None) -> None:
        """Set the task context of the sub-envs ``indices`` (all by default)."""

    # --- seeding ----------------------------------------------------------------------------
    def seed(self, seed: int | Sequence[int] | None = None) -> Sequence[int | None]:
        """Seed sub-env ``i`` at the next ``reset`` with ``seed + i`` (an int, SB3's
        convention; ``None`` draws one) or with ``seed[i]`` (a sequence of N ints).

        :return: the N seeds.
        """
        if seed is None or (isinstance(seed, int | np.integer) and not isinstance(seed, bool)):
            return super().seed(None if seed is None else int(seed))
        self._seeds = per_env_seeds(seed, self.num_envs, "seed")
        return self._seeds

    def _rng(self, i: int, seed: int | None = None) -> np.random.Generator:
        """Sub-env ``i``'s generator; a new one from ``seed`` if given (``Env.reset(seed=)``),
        else, as Gymnasium's ``Env.np_random``, one with a random seed on first use."""
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
        elif self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    # --- attributes and methods ----------------------------------------------------------------
    @property
    def contexts(self) -> np.ndarray:
        """(N, d) float32 copy of every sub-env's context now (the single env's ``context``)."""
        return self._contexts.copy()

    @property
    def task_contexts(self) -> np.ndarray:
        """(N, d) float32 copy of every sub-env's task context."""
        return self._task_contexts.copy()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per sub-env ``context`` and ``task_context`` ((d,) float32 copies) and
        ``np_random``; any other attribute is shared by all sub-envs (``AttributeError`` if
        there is none)."""
        idx = list(self._get_indices(indices))
        if attr_name == "context":
            return list(self._contexts[idx].copy())
        if attr_name == "task_context":
            return list(self._task_contexts[idx].copy())
        if attr_name == "np_random":
            return [self._rng(i) for i in idx]
        value = getattr(self, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Only ``context`` can be set (per sub-env, as ``set_context``)."""
        if attr_name != "context":
            raise AttributeError(
                f"{type(self).__name__} can set only 'context' per sub-env, not {attr_name!r}"
            )
        self.set_context(value, indices)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a sub-env method: ``set_context(context)`` or ``get_wrapper_attr(name)``."""
        idx = list(self._get_indices(indices))
        if method_name == "set_context":
            self.set_context(*method_args, indices=idx, **method_kwargs)
            return [None] * len(idx)
        if method_name == "get_wrapper_attr":
            return self.get_attr(*method_args, indices=idx, **method_kwargs)
        raise AttributeError(
            f"{type(self).__name__} sub-envs have no method {method_name!r}; valid: "
            "['set_context', 'get_wrapper_attr']"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """The sub-envs are not Gymnasium envs, so no wrapper: all ``False``."""
        return [False] * len(self._get_indices(indices))

    # --- reset and step -------------------------------------------------------------------------
    @abstractmethod
    def _reset_one(self, i: int, seed: int | None, options: dict[str, Any] | None) -> None:
        """Reset sub-env ``i`` (its single env's ``reset(seed=seed, options=options)`` up to
        the observation)."""

    def _reset_all(self) -> np.ndarray:
        """Reset every sub-env with the seeds of :meth:`seed` and the options of
        ``set_options`` (used once, as SB3's ``DummyVecEnv``), un-freezing frozen ones;
        return the indices of all sub-envs, to observe."""
        if self._closed:
            raise RuntimeError(f"reset() called on a closed {type(self).__name__}")
        for i in range(self.num_envs):
            self._reset_one(i, self._seeds[i], self._options[i])
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        self._ended[:] = False
        self._active = np.arange(self.num_envs)
        return self._active

    def _pending_actions(self) -> np.ndarray:
        """The actions of ``step_async``, once ``step_wait`` may run: not closed, reset since
        built, ``step_async`` called (else the error that says which)."""
        name = type(self).__name__
        if self._closed:
            raise RuntimeError(f"step() called on a closed {name}")
        if self._needs_reset:
            raise ResetNeeded(f"{name}.step_wait() called before reset(): call reset() first")
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        return actions

    def _check_actions(self, actions: Any, names: Sequence[str], env: str) -> np.ndarray:
        """(N,) int64 actions, or ``ValueError`` naming ``env``'s actions ``names``."""
        a = np.asarray(actions)
        if a.size != self.num_envs or a.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be {self.num_envs} integers in [0, {len(names)}) "
                f"({', '.join(names)}), got {actions!r}"
            )
        a = a.reshape(self.num_envs).astype(np.int64, copy=False)
        if a.min() < 0 or a.max() >= len(names):
            raise ValueError(
                f"invalid action in {a.tolist()}: {env} takes integers in "
                f"[0, {len(names)}) ({', '.join(names)})"
            )
        return a
