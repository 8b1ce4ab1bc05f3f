"""Vectorised envs with one fixed task per sub-env, and per-sub-env seeding.

- :func:`make_task_vec_env` -- one sub-env per task, episode-monitored, context-wrapped;
  the package's env ids get their batched env (:data:`BATCHED_ENVS`: all sub-envs stepped
  together), every other env id a ``DummyVecEnv`` of single envs.
- :func:`make_batched_vec_env` -- the batched env of a package env id, monitored and
  context-wrapped as ``make_vec_env`` would wrap its single envs (what ``reef-train`` trains
  the grid toy on).
- :func:`seed_each` -- seed sub-env ``i`` with ``seeds[i]`` at the next ``reset()``.
- :class:`ExactVecMonitor` -- SB3's ``VecMonitor`` with ``Monitor``'s arithmetic.

Both follow SB3's conventions: ``venv.seed(s)`` seeds sub-env ``i`` with ``s + i`` at the next
``reset()``; ``info["episode"]`` (``{"r", "l", "t"}``) appears at the end of every episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator
from numpy.typing import ArrayLike
from stable_baselines3.common.monitor import Monitor, ResultsWriter
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from reef_sb3.envs.batched import per_env_seeds
from reef_sb3.tasks import Task
from reef_sb3.wrappers import ContextObservation, VecContextObservation

__all__ = [
    "BATCHED_ENVS",
    "BatchedEnv",
    "ExactVecMonitor",
    "batched_env",
    "make_batched_vec_env",
    "make_task_vec_env",
    "seed_each",
]


class BatchedEnv(NamedTuple):
    """The batched ``VecEnv`` of an env id.

    :param entry_point: ``"module:Class"``, called as ``Class(n_envs, tasks=..., seed=...,
        auto_reset=..., **gym_kwargs)`` with the env id's registered kwargs under the user's.
    :param exact: whether its sub-envs are bitwise the single env (then ``reef-train`` trains
        on it); otherwise equal to round-off (the same dynamics, other last bits).
    """

    entry_point: str
    exact: bool


BATCHED_ENVS: dict[str, BatchedEnv] = {
    "ReefAUV-v0": BatchedEnv("reef_sb3.envs.reef_auv_vec:ReefAUVVecEnv", exact=False),
    "ReefGrid-Fixed-v0": BatchedEnv("reef_sb3.envs.reef_grid_vec:ReefGridVecEnv", exact=True),
    "ReefGrid-Random-v0": BatchedEnv("reef_sb3.envs.reef_grid_vec:ReefGridVecEnv", exact=True),
}
"""Env id -> its batched env: N sub-envs stepped together, with the dynamics, observations,
rewards, infos and seeding of N single envs in a ``DummyVecEnv``. ``ReefAUV-v0``'s
(:class:`reef_sb3.ReefAUVVecEnv`) integrates with a compiled copy of PyBullet's step (equal to
round-off), the grids' (:class:`reef_sb3.ReefGridVecEnv`) are bitwise the single env."""


def batched_env(
    env_id: str, wrapper: Callable[..., gym.Env] | None, env_kwargs: dict[str, Any] | None
) -> BatchedEnv | None:
    """The batched env that can stand for single ``env_id`` envs in ``wrapper`` (``None`` or
    :class:`~reef_sb3.wrappers.ContextObservation`, whose vectorised form is
    :class:`~reef_sb3.wrappers.VecContextObservation`), without rendering; else None."""
    if wrapper not in (None, ContextObservation):
        return None
    if (env_kwargs or {}).get("render_mode") is not None:
        return None
    return BATCHED_ENVS.get(env_id)


def make_batched_vec_env(
    env_id: str,
    n_envs: int,
    tasks: Any = None,
    *,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    wrapper: Callable[..., gym.Env] | None = ContextObservation,
    wrapper_kwargs: dict[str, Any] | None = None,
    auto_reset: bool = True,
    monitor_file: str | None = None,
    info_keywords: tuple[str, ...] = (),
    override_existing: bool = True,
) -> VecEnv:
    """``env_id``'s batched env (:data:`BATCHED_ENVS`) with ``n_envs`` sub-envs, in
    :class:`~reef_sb3.wrappers.VecContextObservation` (if ``wrapper``) and
    :class:`ExactVecMonitor`: what ``DummyVecEnv([Monitor(wrapper(gym.make(env_id,
    tasks=tasks, **env_kwargs)))] * n_envs)`` gives, seeded ``seed + i``.

    :param tasks: the batched env's ``tasks=``: a shared source (a task-set name, ...) or one
        task or context per sub-env.
    :param monitor_file: ``info_keywords``, ``override_existing``: :class:`ExactVecMonitor`'s
        ``filename`` (one CSV for all sub-envs) and options.
    :raises ValueError: no batched env for ``env_id`` with this wrapper (see
        :func:`batched_env`).
    """
    kind = batched_env(env_id, wrapper, env_kwargs)
    if kind is None:
        raise ValueError(
            f"no batched env for {env_id} with wrapper {wrapper!r} and env_kwargs {env_kwargs}; "
            f"batched env ids: {sorted(BATCHED_ENVS)} (wrapper ContextObservation or None, "
            "no render_mode)"
        )
    kwargs = {**gym.spec(env_id).kwargs, **dict(env_kwargs or {})}
    venv: VecEnv = load_env_creator(kind.entry_point)(
        n_envs, tasks=tasks, seed=seed, auto_reset=auto_reset, **kwargs
    )
    venv.spec = gym.spec(env_id)
    if seed is not None:
        venv.action_space.seed(seed)  # as make_vec_env seeds its first env's action space
    if wrapper is not None:
        venv = VecContextObservation(venv, **dict(wrapper_kwargs or {}))
    return ExactVecMonitor(venv, monitor_file, info_keywords, override_existing)


def make_task_vec_env(
    env_id: str,
    tasks: Sequence[Task | ArrayLike],
    *,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    wrapper: Callable[..., gym.Env] | None = ContextObservation,
    wrapper_kwargs: dict[str, Any] | None = None,
    auto_reset: bool = True,
) -> VecEnv:
    """A vectorised env with one sub-env per entry of ``tasks``, each fixed to its task.

    :param env_id: a registered env id (``ReefAUV-v0``, ``ReefGrid-Fixed-v0``, ...).
    :param tasks: one entry per sub-env: a :class:`~reef_sb3.tasks.Task` (the sub-env keeps its
        context and reports its name as ``info["task"]``) or a context vector.
    :param seed: sub-env ``i`` is seeded with ``seed + i`` at the first ``reset()`` (SB3's
        convention); ``None`` leaves them unseeded.
    :param env_kwargs: constructor arguments of every sub-env, except ``context``/``tasks``
        (set from ``tasks``).
    :param wrapper: observation wrapper of each sub-env, called as
        ``wrapper(env, **wrapper_kwargs)``; default the flat
        :class:`~reef_sb3.wrappers.ContextObservation`, ``None`` for the bare env.
    :param wrapper_kwargs: keyword arguments of ``wrapper``.
    :param auto_reset: ``True``: SB3's automatic reset (``info["terminal_observation"]``).
        ``False``: each ``reset()`` plays one episode per sub-env; a sub-env whose episode has
        ended is frozen (not stepped; reward 0 and ``done`` True) until the next ``reset()``
        (``ReefAUVVecEnv(auto_reset=False)``, else
        :class:`~reef_sb3.evaluation.episodes.SingleEpisodeVecEnv`). Read an episode's
        ``info["episode"]`` at the step it ends, the first ``done``.
    :return: an SB3 ``VecEnv`` whose sub-envs are episode-monitored (``info["episode"]``).
        For the package's env ids with ``wrapper`` ``ContextObservation`` or ``None`` (and no
        ``render_mode``) it is their batched env (:func:`make_batched_vec_env`:
        :class:`reef_sb3.ReefAUVVecEnv` or :class:`reef_sb3.ReefGridVecEnv` in
        :class:`~reef_sb3.wrappers.VecContextObservation` and :class:`ExactVecMonitor`), with
        the same dynamics, observations and seeding as single envs; otherwise a
        ``DummyVecEnv`` of ``Monitor(wrapper(gym.make(env_id, ...)))``.
    :raises ValueError: no tasks, or ``env_kwargs`` holding ``context``/``tasks``.
    """
    tasks = list(tasks)
    if not tasks:
        raise ValueError("make_task_vec_env needs at least one task (one per sub-env)")
    env_kwargs = dict(env_kwargs or {})
    wrapper_kwargs = dict(wrapper_kwargs or {})
    clash = sorted({"context", "tasks"} & set(env_kwargs))
    if clash:
        raise ValueError(f"env_kwargs must not set {clash}: each sub-env's task comes from tasks=")
    if wrapper is not None and not callable(wrapper):
        raise TypeError(f"wrapper must be callable or None, got {wrapper!r}")

    if batched_env(env_id, wrapper, env_kwargs) is not None:
        return make_batched_vec_env(
            env_id,
            len(tasks),
            tasks,
            seed=seed,
            env_kwargs=env_kwargs,
            wrapper=wrapper,
            wrapper_kwargs=wrapper_kwargs,
            auto_reset=auto_reset,
        )

    def make(task: Task | ArrayLike) -> Callable[[], gym.Env]:
        def thunk() -> gym.Env:
            if isinstance(task, Task):  # a one-task set: same context, reports info["task"]
                env = gym.make(env_id, context=task.context, tasks=task, **env_kwargs)
            else:
                env = gym.make(env_id, context=np.asarray(task), **env_kwargs)
            if wrapper is not None:
                env = wrapper(env, **wrapper_kwargs)
            return Monitor(env)

        return thunk

    if auto_reset:
        venv = DummyVecEnv([make(task) for task in tasks])
    else:
        from reef_sb3.evaluation.episodes import SingleEpisodeVecEnv

        venv = SingleEpisodeVecEnv([make(task) for task in tasks])
    if seed is not None:
        venv.seed(seed)
    return venv


class ExactVecMonitor(VecMonitor):
    """SB3's ``VecMonitor`` with the arithmetic of SB3's ``Monitor``, so a vectorised env's
    ``info["episode"]`` equals what ``Monitor`` around each sub-env reports.

    ``VecMonitor`` sums the rewards in float32; this sums the rewards the env returns (the
    float64 ones of :class:`reef_sb3.ReefAUVVecEnv`) as ``Monitor`` does (``sum`` of the
    episode's rewards as Python floats, ``"r"`` rounded to 6 decimals, ``"l"`` an int). Steps
    of sub-envs frozen at the end of their episode (``info["frozen"]``, ``auto_reset=False``)
    are not counted: each episode is reported once, at the step it ends.

    :param override_existing: as ``Monitor``'s: ``False`` appends to an existing ``filename``
        (a resumed run), ``True`` starts it anew.
    """

    def __init__(
        self,
        venv: VecEnv,
        filename: str | None = None,
        info_keywords: tuple[str, ...] = (),
        override_existing: bool = True,
    ) -> None:
        super().__init__(venv, None, info_keywords)
        if filename:  # VecMonitor's writer, and Monitor's choice to append to a file
            env_id = venv.spec.id if getattr(venv, "spec", None) is not None else None
            self.results_writer = ResultsWriter(
                filename,
                header={"t_start": self.t_start, "env_id": str(env_id)},
                extra_keys=info_keywords,
                override_existing=override_existing,
            )
        # Row i holds sub-env i's rewards of its running episode, in its first _lengths[i]
        # entries (the columns double when full): one vectorised write per step instead of a
        # Python list append per sub-env.
        self._rewards = np.zeros((self.num_envs, 64), dtype=np.float64)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._rows = np.arange(self.num_envs)
        self._frozen = np.zeros(self.num_envs, dtype=bool)  # until the next reset()

    def reset(self) -> VecEnvObs:
        self._lengths[:] = 0
        self._frozen[:] = False
        return super().reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._lengths.max() >= self._rewards.shape[1]:
            self._rewards = np.concatenate([self._rewards, np.zeros_like(self._rewards)], axis=1)
        # A frozen sub-env's reward (0) is written too, over one cell, and never reported (it
        # comes after its episode's end; the next reset() starts its row anew).
        self._rewards[self._rows, self._lengths] = rewards
        self._lengths += ~self._frozen
        new_infos = list(infos)
        for i in np.flatnonzero(dones & ~self._frozen).tolist():
            if infos[i].get("frozen"):
                self._frozen[i] = True
                continue
            info = dict(infos[i])
            length = int(self._lengths[i])
            episode_info = {  # Monitor's sum() of the episode's rewards as Python floats
                "r": round(sum(self._rewards[i, :length].tolist()), 6),
                "l": length,
                "t": round(time.time() - self.t_start, 6),
            }
            for key in self.info_keywords:
                episode_info[key] = info[key]
            info["episode"] = episode_info
            self.episode_count += 1
            self._lengths[i] = 0
            if self.results_writer:
                self.results_writer.write_row(episode_info)
            new_infos[i] = info
        return obs, rewards, dones, new_infos


def seed_each(venv: VecEnv, seeds: Sequence[int]) -> None:
    """Make the next ``reset()`` of ``venv`` seed sub-env ``i`` with ``seeds[i]``.

    Works through any stack of ``VecEnvWrapper`` for SB3's ``DummyVecEnv``/``SubprocVecEnv``
    (which keep the pending seeds in ``_seeds``) and for :class:`reef_sb3.ReefAUVVecEnv`.

    :param venv: a (possibly wrapped) ``VecEnv``.
    :param seeds: one integer per sub-env.
    :raises ValueError: ``len(seeds) != venv.num_envs``.
    :raises TypeError: a seed that is not an integer.
    """
    checked_seeds = per_env_seeds(seeds, venv.num_envs, "seed_each")
    base = venv
    while isinstance(base, VecEnvWrapper):
        base = base.venv
    base._seeds = checked_seeds
