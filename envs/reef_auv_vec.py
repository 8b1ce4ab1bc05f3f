"""``ReefAUVVecEnv``: N ``ReefAUV-v0`` episodes stepped together.

An SB3 ``VecEnv`` with the same dynamics, observations, rewards, seeding and infos as N
separate :class:`~reef_sb3.envs.reef_auv.ReefAUVEnv` in a ``DummyVecEnv`` (tested to 1e-6 m),
at a fraction of the cost. By default (``engine="numba"``) the loads and PyBullet's
rigid-body step, reproduced, of every vehicle and every physics step of a control step are
one compiled call (:func:`~reef_sb3.envs.torpedo_loads.fleet_integrate`); with
``engine="pybullet"`` the vehicles are bodies of one PyBullet world, their loads one
compiled call per physics step (:func:`~reef_sb3.envs.torpedo_loads.fleet_loads`). The
detector, observations and rewards of every vehicle are one compiled call per step
(:func:`observe_fleet`), all through the kernels the single env uses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pybullet
from gymnasium import spaces
from numba import njit
from pybullet_utils.bullet_client import BulletClient
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from reef_sb3.envs.batched import BatchedVecEnv, check_n_envs, checked, per_env_tasks
from reef_sb3.envs.currents import CurrentProcess, CurrentVariation, start_current_process
from reef_sb3.envs.organisms import TYPE_NAMES, OrganismFields
from reef_sb3.envs.reef_auv_task import (
    ACTIONS,
    CONTEXT_DIM,
    CONTEXT_SPACE,
    FAILURE_REASONS,
    OBSERVATION_DIM,
    ReefAUVConfig,
    _observe,
    _outcome,
    check_task_contexts,
    episode_task,
    initial_context,
    task_variation,
    validate_auv_context,
)
from reef_sb3.envs.torpedo import NumbaTorpedoFleet, TorpedoFleet
from reef_sb3.envs.torpedo_loads import actuator_command
from reef_sb3.tasks import Task, TaskSampler, resolve_tasks

__all__ = ["ENGINES", "ReefAUVVecEnv", "observe_fleet"]

ENGINES: tuple[str, ...] = ("numba", "pybullet")
"""How :class:`ReefAUVVecEnv` integrates its vehicles: ``"numba"``, Bullet's rigid-body step
reproduced in a compiled kernel for all vehicles at once
(:class:`~reef_sb3.envs.torpedo.NumbaTorpedoFleet`), or ``"pybullet"``, one body per vehicle
in one PyBullet world (:class:`~reef_sb3.envs.torpedo.TorpedoFleet`). The same trajectories
to round-off."""


@njit(cache=True)
def observe_fleet(
    index: np.ndarray,
    state: np.ndarray,
    origins: np.ndarray,
    steps: np.ndarray,
    ctrl_freq: int,
    ox: np.ndarray,
    oy: np.ndarray,
    types: np.ndarray,
    found: np.ndarray,
    found_per_type: np.ndarray,
    counts: np.ndarray,
    denominator: np.ndarray,
    masks: np.ndarray,
    range_sq: float,
    totals: np.ndarray,
    n_interest: np.ndarray,
    rp: np.ndarray,
    obs: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    failures: np.ndarray,
    found_of_interest: np.ndarray,
    distance: np.ndarray,
) -> None:
    """Observation, detection, reward and termination of the sub-envs ``index`` (M,).

    The same :func:`~reef_sb3.envs.reef_auv_task._observe` and
    :func:`~reef_sb3.envs.reef_auv_task._outcome` as the single env, vehicle by vehicle.

    :param state: (M, 13) rigid-body states in the order of ``index``
        (:data:`~reef_sb3.envs.torpedo_loads.STATE_FIELDS`), world frame.
    :param origins: (N, 2) world position of each sub-env's start [m].
    :param steps: (N,) steps since each reset (the time is ``steps / ctrl_freq`` s).
    :param ox: ``ox, oy, found`` (N, n) and ``found_per_type`` (N, 4): the organisms
        (:class:`~reef_sb3.envs.organisms.OrganismFields`), updated in place.
    :param masks: (N, 4) bool types of interest; ``totals``, ``n_interest`` (N,) their
        organism and type counts.
    :param obs: (N, 43) float32, rows ``index`` written.
    :param rewards: ``rewards, terminated, failures, found_of_interest, distance`` (N,):
        outputs, entries ``index`` written.
    """
    for j in range(index.shape[0]):
        i = index[j]
        s = state[j]
        before, after, dist = _observe(
            s[0] - origins[i, 0], s[1] - origins[i, 1], s[2], s[3], s[4], s[5], s[6], s[7],
            s[8], steps[i] / ctrl_freq, ox[i], oy[i], types, found[i], found_per_type[i], counts,
            denominator, masks[i], range_sq, obs[i],
        )  # fmt: skip
        reward, term, failure = _outcome(before, after, totals[i], n_interest[i], dist, rp)
        rewards[i] = reward
        terminated[i] = term
        failures[i] = failure
        found_of_interest[i] = after
        distance[i] = dist


def _lane_spacing(failure_distance: float) -> float:
    """Distance between neighbouring start points [m]: a power of two (exact offsets) with
    room for two vehicles that each stay within ``failure_distance`` + 10 m of their start."""
    return float(2 ** max(5, math.ceil(math.log2(2.0 * (failure_distance + 10.0)))))


class ReefAUVVecEnv(BatchedVecEnv):
    """``n_envs`` ``ReefAUV-v0`` episodes stepped together, as an SB3 ``VecEnv``.

    Sub-env ``i`` behaves exactly like ``ReefAUVEnv(**env_kwargs)`` in a ``DummyVecEnv``:
    same dynamics, observations (``Box(43,)`` float32), rewards (the env's float64, where
    ``DummyVecEnv`` stores float32), terminations,
    truncations and infos (``found``, ``found_of_interest``, ``is_success``,
    ``failure_reason``, ``distance_from_start``, ``task`` where a task is named, and SB3's
    ``TimeLimit.truncated``), and the same draws: sub-env ``i`` seeded with ``s`` draws the
    organisms, tasks and time-varying currents of ``ReefAUVEnv.reset(seed=s)`` (its own
    generator, ``gymnasium.utils.seeding.np_random(s)``, used in the same order). Stepping
    before the first :meth:`reset` raises ``gymnasium.error.ResetNeeded``.

    Vehicles do not touch (with ``engine="pybullet"`` each is one body without collision
    shape); each starts at its own point (:attr:`origins`, tens of metres apart) and
    observations are relative to it.

    :param n_envs: number of sub-envs N (>= 1).
    :param tasks: where each sub-env's task comes from:

        - ``None``: the fixed ``context``;
        - one task source shared by all, drawn per episode per sub-env from the sub-env's
          generator, as ``ReefAUV-v0``'s ``tasks=``: a task-set name, a YAML path, a
          :class:`~reef_sb3.tasks.TaskSet`, a mapping, or a sampler such as
          :class:`~reef_sb3.tasks.CurrentSampler`;
        - a list, tuple or array of length N: sub-env ``i`` keeps ``tasks[i]``, a
          :class:`~reef_sb3.tasks.Task` (its name is ``info["task"]``) or a (7,) context.
    :param context: with ``tasks=None`` (or a shared source, as the first context): one (7,)
        context for all or an (N, 7) array; default ``current=``/``organism_mask=``'s.
    :param seed: sub-env ``i`` is seeded with ``seed + i`` at the first :meth:`reset`.
    :param auto_reset: ``True`` (SB3's convention): a sub-env whose episode ends is reset at
        once; its last observation is ``info["terminal_observation"]``. ``False``: it is
        frozen instead: no longer simulated (no loads, no integration; with PyBullet its body
        sleeps), it returns its final observation, reward 0, ``done`` True and its final info with
        ``"frozen": True`` until the next :meth:`reset`, so finished episodes cost nothing
        (batched evaluation). The step an episode ends still carries
        ``terminal_observation``. SB3's ``VecMonitor`` would count every frozen step as an
        episode; :class:`reef_sb3.vec_env.ExactVecMonitor` skips them.
    :param current: ``current, organism_mask``: the context's two parts, instead of
        ``context``.
    :param render_mode: only ``None`` (use ``ReefAUV-v0`` to render).
    :param engine: how the vehicles are integrated (:data:`ENGINES`): ``"numba"`` (default),
        PyBullet's rigid-body step reproduced in one compiled call for all vehicles and
        physics steps; ``"pybullet"``, one body per vehicle in one PyBullet world. Both
        follow ``ReefAUV-v0``'s trajectories to round-off; ``"numba"`` is several times
        faster.
    :param config: every field of :class:`~reef_sb3.envs.reef_auv_task.ReefAUVConfig`
        (``organisms_per_type``, ``detection_radius``, ``max_steps``, ``pyb_freq``,
        ``ctrl_freq``, ``thrust_fraction``, ``vehicle=TorpedoParams(...)``, ...), checked
        as ``ReefAUVEnv`` checks them.

    Per sub-env attributes for :meth:`get_attr`/:meth:`set_attr`: ``context`` ((7,) float32,
    the present one: with a current variation, the current acting now), ``task_context``
    and ``np_random`` (get only); every other attribute of this object is shared.
    :meth:`env_method` calls ``set_context(context)`` and ``get_wrapper_attr(name)``.
    :meth:`set_options` takes ``{"context": c}`` (a vector or a Task) per sub-env, applied
    at the next :meth:`reset`, as ``DummyVecEnv`` does.
    """

    def __init__(
        self,
        n_envs: int,
        tasks: Any = None,
        context: Any = None,
        seed: int | Sequence[int] | None = None,
        *,
        auto_reset: bool = True,
        current: Sequence[float] = (0.0, 0.0, 0.0),
        organism_mask: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
        render_mode: str | None = None,
        engine: str = "numba",
        **config: Any,
    ) -> None:
        n = check_n_envs(n_envs)
        if render_mode is not None:
            raise ValueError(
                f"ReefAUVVecEnv does not render (render_mode={render_mode!r}); use ReefAUV-v0"
            )
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        cfg = ReefAUVConfig.from_kwargs(config, "ReefAUVVecEnv")
        self.config = cfg
        """The constants of every sub-env (:class:`~reef_sb3.envs.reef_auv_task.ReefAUVConfig`)."""
        self.render_mode = None
        self.auto_reset = bool(auto_reset)
        self.max_steps = int(cfg.max_steps)
        self.ctrl_freq = int(cfg.ctrl_freq)
        self.pyb_freq = int(cfg.pyb_freq)
        self.substeps = cfg.substeps
        self.context_space = CONTEXT_SPACE

        self._samplers: list[TaskSampler | None]
        if isinstance(tasks, list | tuple | np.ndarray):
            contexts, self._samplers = ReefAUVVecEnv._per_env_tasks(
                n, tasks, context, current, organism_mask
            )
        else:
            shared = resolve_tasks(tasks, context_dim=CONTEXT_DIM)
            check_task_contexts(shared)
            self._samplers = [shared] * n
            contexts = self._initial_contexts(n, context, current, organism_mask)

        self.organisms = OrganismFields(
            n, cfg.counts, cfg.area_centres, cfg.area_radius, cfg.detection_radius, cfg.altitude
        )
        spacing = _lane_spacing(cfg.failure_distance)
        columns = math.ceil(math.sqrt(n))
        lanes = np.arange(n)
        self.origins = spacing * np.stack([lanes % columns, lanes // columns], axis=1).astype(
            np.float64
        )
        """(N, 2) world position of each sub-env's start [m]."""
        self.engine = engine
        """``"numba"`` or ``"pybullet"``: how the vehicles are integrated."""
        self._client: BulletClient | None = None
        self.fleet: NumbaTorpedoFleet | TorpedoFleet
        if engine == "pybullet":
            self._client = BulletClient(connection_mode=pybullet.DIRECT)
            self.fleet = TorpedoFleet(
                self._client, cfg.vehicle_params, self.pyb_freq, cfg.altitude, self.origins
            )
        else:
            self.fleet = NumbaTorpedoFleet(
                cfg.vehicle_params, self.pyb_freq, cfg.altitude, self.origins
            )
        self._closed = False
        # Actuator commands (shaft speed [rev/s], rudder angle [rad]) per action, as the
        # single env computes them.
        self._commands = np.array(
            [actuator_command(self.fleet.constants, *pair) for pair in cfg.action_table]
        )

        self._contexts = np.zeros((n, CONTEXT_DIM), dtype=np.float32)
        self._task_contexts = np.zeros((n, CONTEXT_DIM), dtype=np.float32)
        self._masks = np.zeros((n, 4), dtype=bool)
        self._totals = np.zeros(n, dtype=np.int64)
        self._n_interest = np.zeros(n, dtype=np.int64)
        self._variations: list[CurrentVariation | None] = [cfg.current_variation] * n
        self._processes: list[CurrentProcess | None] = [None] * n
        self._needs_reset = True
        for i, c in enumerate(contexts):
            self._set_context(i, c)
        self._task_names: list[str | None] = [None] * n
        self._steps = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros((n, OBSERVATION_DIM), dtype=np.float32)
        self._found_of_interest = np.zeros(n, dtype=np.int64)
        self._distance = np.zeros(n)
        self._failures = np.zeros(n, dtype=np.int64)
        self._ended = np.zeros(n, dtype=bool)
        self._frozen_infos: list[dict[str, Any]] = [{} for _ in range(n)]
        self._active = np.arange(n)
        self._actions: np.ndarray | None = None
        super().__init__(n, cfg.observation_space(), spaces.Discrete(len(ACTIONS)))
        if seed is not None:
            self.seed(seed)

    # --- construction helpers ----------------------------------------------------------------
    @staticmethod
    def _initial_contexts(
        n: int, context: Any, current: Sequence[float], organism_mask: Sequence[float]
    ) -> list[np.ndarray]:
        if context is None:
            return [initial_context(None, current, organism_mask)] * n
        if tuple(current) != (0.0, 0.0, 0.0) or tuple(organism_mask) != (1.0, 1.0, 1.0, 1.0):
            raise ValueError("give either context= or current=/organism_mask=, not both")
        try:
            array = np.asarray(context, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"context must be numbers, got {context!r}") from exc
        if array.ndim == 1:
            return [validate_auv_context(array)] * n
        if array.ndim != 2 or array.shape[0] != n:
            raise ValueError(
                f"context must have shape ({CONTEXT_DIM},) or (n_envs={n}, {CONTEXT_DIM}), "
                f"got {array.shape}"
            )
        return [checked(validate_auv_context, row, f"context[{i}]") for i, row in enumerate(array)]

    @staticmethod
    def _per_env_tasks(
        n: int,
        tasks: Sequence[Any],
        context: Any,
        current: Sequence[float],
        organism_mask: Sequence[float],
    ) -> tuple[list[np.ndarray], list[TaskSampler | None]]:
        if context is not None or tuple(current) != (0.0, 0.0, 0.0):
            raise ValueError("give either a task per sub-env (tasks=[...]) or context=, not both")
        if tuple(organism_mask) != (1.0, 1.0, 1.0, 1.0):
            raise ValueError("give either a task per sub-env (tasks=[...]) or organism_mask=")

        def one_task_set(task: Task) -> TaskSampler | None:
            sampler = resolve_tasks(task, context_dim=CONTEXT_DIM)
            check_task_contexts(sampler)
            return sampler

        return per_env_tasks(n, tasks, validate_auv_context, one_task_set)

    # --- contexts -------------------------------------------------------------------------
    def _set_context(self, i: int, context: Any) -> None:
        c = validate_auv_context(context)
        self._task_contexts[i] = c
        self._masks[i] = c[3:] > 0
        self._totals[i] = int(self.organisms.counts[self._masks[i]].sum())
        self._n_interest[i] = int(self._masks[i].sum())
        self._update_current(i, carry=False)

    def _update_current(self, i: int, carry: bool) -> None:
        """Sub-env ``i``'s context now from its task's and its current process, and its
        vehicle's current (carried with the water if ``carry``), as ``ReefAUVEnv``'s."""
        context = self._contexts[i]
        context[:] = self._task_contexts[i]
        process = self._processes[i]
        if process is not None:
            context[:2] = process.current(*context[:2].tolist())
        current = context[:3].tolist()
        if carry:
            self.fleet.change_current(i, current)
        else:
            self.fleet.actuators[i, 4:7] = current

    def set_context(self, context: Any, indices: VecEnvIndices = None) -> None:
        """Set the task context of the sub-envs ``indices`` (all by default); takes effect at
        once (normally call it between episodes), as ``ReefAUVEnv.set_context``."""
        for i in self._get_indices(indices):
            self._set_context(i, context)

    # --- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every sub-env (un-freezing frozen ones), with the seeds of :meth:`seed` and
        the options of :meth:`set_options` if given; return the (N, 43) observations."""
        if not self._closed:
            self.fleet.wake()
        self.reset_infos = self._observe_reset(self._reset_all())
        return self.config.observation(self._obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._check_actions(actions, ACTIONS, "ReefAUV-v0")

    def step_wait(self) -> VecEnvStepReturn:
        actions = self._pending_actions()
        index = self._active
        ended = self._ended.copy()
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        if len(index):
            self.fleet.actuators[index, 2:4] = self._commands[actions[index]]
            state = self.fleet.advance(self.substeps, index)
            self._steps[index] += 1
            if self._vary_currents(index):
                state = self.fleet.state[index]
            self._observe(index, state, rewards, terminated, self._failures)
        truncated = ~terminated & (self._steps >= self.max_steps) & ~ended
        dones = terminated | truncated | ended
        infos = self._infos(range(self.num_envs), truncated.tolist(), ended)
        finished = np.flatnonzero(dones & ~ended)
        for i in finished.tolist():
            infos[i]["terminal_observation"] = self.config.observation(self._obs[i])
        if len(finished):
            if self.auto_reset:
                for i in finished.tolist():
                    self._reset_one(i, None, {})
                for i, info in zip(finished.tolist(), self._observe_reset(finished), strict=True):
                    self.reset_infos[i] = info
            else:
                for i in finished.tolist():
                    frozen = {k: v for k, v in infos[i].items() if k != "terminal_observation"}
                    frozen["frozen"] = True
                    self._frozen_infos[i] = frozen
                    self.fleet.freeze(i)
                self._ended[finished] = True
                self._active = np.flatnonzero(~self._ended)
        return self.config.observation(self._obs), rewards, dones, infos

    def close(self) -> None:
        """Release the PyBullet client, if any (idempotent); the env cannot step again."""
        self._closed = True
        if self._client is not None:
            self._client.disconnect()
            self._client._client = -1  # BulletClient.__del__ must not disconnect again
            self._client = None

    @property
    def physics_client_id(self) -> int:
        """The PyBullet client id with ``engine="pybullet"``, else (or once closed) -1."""
        return -1 if self._client is None else self._client._client

    # --- internals -------------------------------------------------------------------------------
    def _reset_one(self, i: int, seed: int | None, options: dict[str, Any] | None) -> None:
        """Sub-env ``i``'s part of ``ReefAUVEnv.reset`` before the observation, in its order."""
        rng = self._rng(i, seed)
        task = episode_task(options, self._samplers[i], rng)
        if task.options is not None:
            self._variations[i] = task_variation(task.options, self.config.current_variation)
        self._processes[i] = None
        if task.context is not None:
            self._set_context(i, task.context)
        self._task_names[i] = task.name
        self.organisms.sample(i, rng)
        self._processes[i] = start_current_process(self._variations[i], self.ctrl_freq, rng)
        self._update_current(i, carry=False)
        self.fleet.reset(i, self.origins[i], self.config.start_heading)
        self._steps[i] = 0

    def _vary_currents(self, index: np.ndarray) -> bool:
        """Step the current processes of the sub-envs ``index`` that have one, carrying their
        vehicles with the water (:attr:`fleet`'s ``state`` follows); whether any did."""
        varied = False
        for i in index.tolist():
            process = self._processes[i]
            if process is not None:
                process.advance()
                self._update_current(i, carry=True)
                varied = True
        return varied

    def _observe(
        self,
        index: np.ndarray,
        state: np.ndarray,
        rewards: np.ndarray,
        terminated: np.ndarray,
        failures: np.ndarray,
    ) -> None:
        f = self.organisms
        observe_fleet(
            index, state, self.origins, self._steps, self.ctrl_freq,
            f.x, f.y, f.types, f.found, f.found_per_type, f.counts, f.remaining_denominator,
            self._masks, f.range_sq, self._totals, self._n_interest, self.config.reward_params,
            self._obs, rewards, terminated, failures, self._found_of_interest, self._distance,
        )  # fmt: skip

    def _observe_reset(self, index: np.ndarray) -> list[dict[str, Any]]:
        """Read the just-reset sub-envs ``index``, write their first observations, and return
        their reset infos (no failure)."""
        n = self.num_envs
        self._observe(
            index, self.fleet.read(index), np.zeros(n), np.zeros(n, dtype=bool), self._failures
        )
        self._failures[index] = 0
        return self._infos(index.tolist(), None, None)

    def _infos(
        self, index: Iterable[int], truncated: list[bool] | None, ended: np.ndarray | None
    ) -> list[dict[str, Any]]:
        """Infos of the sub-envs ``index`` (``ReefAUVEnv``'s keys; with ``truncated``, also
        SB3's ``TimeLimit.truncated``); frozen sub-envs (``ended``) repeat their final info."""
        found = self.organisms.found_per_type.tolist()
        found_of_interest = self._found_of_interest.tolist()
        distance = self._distance.tolist()
        failures = self._failures.tolist()
        totals = self._totals.tolist()
        names = self._task_names
        processes = self._processes
        reasons = FAILURE_REASONS
        frozen = ended.tolist() if ended is not None else None
        infos: list[dict[str, Any]] = []
        for i in index:
            if frozen is not None and frozen[i]:
                infos.append(dict(self._frozen_infos[i]))
                continue
            info: dict[str, Any] = {
                "found": dict(zip(TYPE_NAMES, found[i], strict=True)),
                "found_of_interest": found_of_interest[i],
                "is_success": found_of_interest[i] == totals[i],
                "failure_reason": reasons[failures[i]],
                "distance_from_start": distance[i],
            }
            if names[i] is not None:
                info["task"] = names[i]
            if processes[i] is not None:
                info["context"] = tuple(self._contexts[i].tolist())
            if truncated is not None:
                info["TimeLimit.truncated"] = truncated[i]
            infos.append(info)
        return infos

    def vehicle_positions(self) -> np.ndarray:
        """(N, 3) PyBullet base (CG) positions relative to each sub-env's start [m] (x, y;
        z is the height above the seabed), read now."""
        state = self.fleet.read(np.arange(self.num_envs))
        out = state[:, :3].copy()
        out[:, :2] -= self.origins
        return out
