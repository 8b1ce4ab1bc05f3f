"""One replay buffer for N experts: SB3's ``ReplayBuffer`` layout with one column per expert
(for :class:`reef_sb3.BatchedExperts`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import (
    ReplayBufferSamples,
)
from stable_baselines3.common.vec_env.vec_normalize import VecNormalize

from reef_sb3.ddqn.compact import CompactStorage
from reef_sb3.ddqn.n_step import MAX_N_STEPS, discount_tables, n_step_sums

__all__ = ["ExpertReplayBuffer"]


class ExpertReplayBuffer(CompactStorage, ReplayBuffer):
    """N experts' replay buffers in one: SB3's ``ReplayBuffer`` storage with one column per
    expert (arrays ``(buffer_size, n_experts, ...)``), filled by one ``add`` per vec-env step
    (column ``i`` is sub-env ``i``, expert ``i``'s env), and sampled per expert.

    :meth:`sample` draws ``batch_size`` indices for each expert, uniformly from that expert's
    filled transitions as SB3's ``ReplayBuffer.sample`` does, and returns
    ``ReplayBufferSamples`` of shape (n_experts, batch_size, ...): row block ``i`` comes from
    column ``i`` only. With ``n_steps > 1`` each sample is an n-step return exactly as SB3's
    ``NStepReplayBuffer`` computes it (``rewards`` the discounted sum, ``discounts``
    ``gamma ** k`` for the ``k`` steps used, ``dones`` and ``next_observations`` at the last
    of them); otherwise ``discounts`` is None (the caller's ``gamma``).

    :param buffer_size: capacity of *each* expert's buffer [transitions].
    :param observation_space: the experts' observation space.
    :param action_space: the experts' action space.
    :param device: torch device of the samples.
    :param n_experts: N, the number of columns.
    :param optimize_memory_usage: SB3's memory-saving layout (next observation = the
        following row); not with ``n_steps > 1``.
    :param handle_timeout_termination: as SB3: a truncated episode (``TimeLimit.truncated``)
        is not a terminal transition.
    :param n_steps: steps of the n-step return (1: one-step transitions).
    :param gamma: discount of the n-step return.
    :param observation_dtype: the dtype observations are *stored* in (default: the observation
        space's). An integer dtype holds observations whose entries are all integers, such as
        the grid's {0, 1} view and context, exactly in less memory (``"uint8"``: a quarter of
        float32; 4 grid experts x 1M transitions take 2.8 GB instead of 11 GB). :meth:`add`
        refuses an observation the dtype cannot hold exactly, and samples come back in the
        observation space's dtype, so training sees the same numbers as with full storage.
    :raises ValueError: ``n_steps < 1``, ``n_experts < 1``, n-step with
        ``optimize_memory_usage``, or an ``observation_dtype`` that is not an integer dtype
        or the space's own.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_experts: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
        observation_dtype: str | np.dtype | None = None,
    ) -> None:
        if int(n_experts) < 1:
            raise ValueError(f"n_experts must be >= 1, got {n_experts}")
        if int(n_steps) < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        if n_steps > 1 and optimize_memory_usage:
            raise ValueError("n-step returns do not support optimize_memory_usage=True (as SB3)")
        self.observation_space = observation_space
        # SB3 divides the size among the envs; each expert gets the whole buffer_size.
        self._init_storage(
            observation_dtype,
            lambda: ReplayBuffer.__init__(
                self,
                int(buffer_size) * int(n_experts),
                observation_space,
                action_space,
                device=device,
                n_envs=int(n_experts),
                optimize_memory_usage=optimize_memory_usage,
                handle_timeout_termination=handle_timeout_termination,
            ),
        )
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)

    @property
    def n_experts(self) -> int:
        """N, the number of experts (columns)."""
        return int(self.n_envs)

    def sample(  # type: ignore[override]
        self,
        batch_size: int,
        env: VecNormalize | None = None,
        rng: np.random.Generator | None = None,
    ) -> ReplayBufferSamples:
        """``batch_size`` transitions per expert, each drawn uniformly from its own column's
        filled rows as SB3's ``ReplayBuffer.sample`` does (class docstring).

        :param rng: the random generator of the indices (default: a fresh one).
        """
        rng = np.random.default_rng() if rng is None else rng
        shape = (self.n_experts, int(batch_size))
        if self.optimize_memory_usage and self.full:  # never the row at pos (SB3)
            batch_inds = (rng.integers(1, self.buffer_size, size=shape) + self.pos) % (
                self.buffer_size
            )
        else:
            upper = self.buffer_size if self.full and not self.optimize_memory_usage else self.pos
            batch_inds = rng.integers(0, upper, size=shape)
        return self._get_samples(batch_inds, env=env)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        """The samples at ``batch_inds`` (n_experts, batch): row ``i`` indexes column ``i``."""
        batch_inds = np.asarray(batch_inds)
        if batch_inds.ndim != 2 or batch_inds.shape[0] != self.n_experts:
            raise ValueError(
                f"batch_inds must have shape ({self.n_experts}, batch), got {batch_inds.shape}"
            )
        if self.n_steps > 1:
            return self._n_step_samples(batch_inds, env)
        column = np.arange(self.n_experts)[:, None]
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, column]
        else:
            next_obs = self.next_observations[batch_inds, column]
        dones = self.dones[batch_inds, column] * (1 - self.timeouts[batch_inds, column])
        data = (
            self._normalize_obs(self.observations[batch_inds, column], env),
            self.actions[batch_inds, column],
            self._normalize_obs(next_obs, env),
            dones[..., None],
            self._normalize_reward(self.rewards[batch_inds, column][..., None], env),
        )
        return ReplayBufferSamples(*(self.to_torch(x, copy=False) for x in data))

    def _n_step_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None
    ) -> ReplayBufferSamples:
        """SB3's ``NStepReplayBuffer._get_samples`` with one env index per expert row: the sums
        by :mod:`reef_sb3.ddqn.n_step`'s compiled pass (bitwise SB3's arithmetic) unless a
        ``VecNormalize`` normalises the rewards before they are summed."""
        if env is None and self.n_steps <= MAX_N_STEPS:
            return self._gathered_n_step_samples(batch_inds)
        column = np.arange(self.n_experts)[:, None]
        # The transition at pos - 1 ends the data: count it as truncated while sampling, so no
        # n-step sum runs on into the oldest transitions (SB3 does the same).
        last_valid_index = self.pos - 1
        original_timeouts = self.timeouts[last_valid_index].copy()
        self.timeouts[last_valid_index] = np.logical_or(
            original_timeouts, np.logical_not(self.dones[last_valid_index])
        )
        try:
            steps = np.arange(self.n_steps)
            indices = (batch_inds[..., None] + steps) % self.buffer_size  # (N, batch, n)
            column3 = column[..., None]
            rewards_seq = self._normalize_reward(self.rewards[indices, column3], env)
            done_or_truncated = np.logical_or(
                self.dones[indices, column3], self.timeouts[indices, column3]
            )
            done_idx = np.where(
                done_or_truncated.any(axis=2), done_or_truncated.argmax(axis=2), self.n_steps - 1
            )
            mask = steps <= done_idx[..., None]
            target_q_discounts = self.gamma ** mask.sum(axis=2, keepdims=True).astype(np.float32)
            discounts = self.gamma ** np.arange(self.n_steps, dtype=np.float32)
            n_step_returns = (rewards_seq * discounts * mask).sum(axis=2, keepdims=True)
            last_indices = (batch_inds + done_idx) % self.buffer_size
            next_obs = self._normalize_obs(self.next_observations[last_indices, column], env)
            next_dones = self.dones[last_indices, column][..., None].astype(np.float32)
            next_timeouts = self.timeouts[last_indices, column][..., None].astype(np.float32)
            final_dones = next_dones * (1.0 - next_timeouts)
        finally:
            self.timeouts[last_valid_index] = original_timeouts
        obs = self._normalize_obs(self.observations[batch_inds, column], env)
        return ReplayBufferSamples(
            observations=self.to_torch(obs, copy=False),
            actions=self.to_torch(self.actions[batch_inds, column], copy=False),
            next_observations=self.to_torch(next_obs, copy=False),
            dones=self.to_torch(final_dones, copy=False),
            rewards=self.to_torch(n_step_returns, copy=False),
            discounts=self.to_torch(target_q_discounts, copy=False),
        )

    def _gathered_n_step_samples(self, batch_inds: np.ndarray) -> ReplayBufferSamples:
        """:meth:`_n_step_samples` without ``VecNormalize``: the sums in one compiled call
        (:func:`~reef_sb3.ddqn.n_step.n_step_sums`), the rows by NumPy's gathers."""
        n, batch = batch_inds.shape
        rows = np.ascontiguousarray(batch_inds, dtype=np.int64).reshape(-1)
        cols = np.repeat(np.arange(n, dtype=np.int64), batch)
        reward_discounts, bootstrap_discounts = discount_tables(self.gamma, self.n_steps)
        last = np.empty_like(rows)
        returns, dones, discounts = (np.empty((n * batch, 1), dtype=np.float32) for _ in range(3))
        n_step_sums(
            rows, cols, (self.pos - 1) % self.buffer_size, self.rewards, self.dones,
            self.timeouts, reward_discounts, bootstrap_discounts, last, returns, dones, discounts,
        )  # fmt: skip
        obs = self._observations(self.observations[rows, cols])
        next_obs = self._observations(self.next_observations[last, cols])
        data = (obs, self.actions[rows, cols], next_obs, dones, returns, discounts)
        return ReplayBufferSamples(
            *(self.to_torch(x.reshape(n, batch, *x.shape[1:]), copy=False) for x in data)
        )

    def expert_buffer(self, index: int) -> ReplayBuffer:
        """Expert ``index``'s own buffer as a plain SB3 ``ReplayBuffer`` (``NStepReplayBuffer``
        with ``n_steps > 1``) with ``n_envs=1`` whose arrays are *views* of column ``index``:
        no copy, it sees every later ``add``. Its ``pos``/``full`` are copies of this buffer's
        at the call (:meth:`BatchedExperts.mixture` refreshes them); pickling it (SB3's
        ``save_replay_buffer``) writes that expert's transitions only. With an integer
        ``observation_dtype`` its observation arrays are of that dtype, and SB3's ``sample``
        returns them so (DQN's policies cast observations to float).

        :raises IndexError: ``index`` outside ``0 .. n_experts - 1``.
        """
        if not 0 <= index < self.n_experts:
            raise IndexError(f"expert index {index} outside 0..{self.n_experts - 1}")
        cls = NStepReplayBuffer if self.n_steps > 1 else ReplayBuffer
        view = cls.__new__(cls)
        state = dict(vars(self))
        for key in self._ARRAYS:
            if isinstance(state.get(key), np.ndarray):
                state[key] = state[key][:, index : index + 1]
        state["n_envs"] = 1
        if self.n_steps == 1:  # a plain ReplayBuffer has no n-step fields
            del state["n_steps"], state["gamma"]
        view.__dict__.update(state)
        return view

    def fill_from(self, buffers: Sequence[ReplayBuffer]) -> None:
        """Copy N single-env SB3 buffers (expert ``i``'s into column ``i``) into this buffer.

        :raises ValueError: a count other than ``n_experts``, or buffers whose size, ``pos``,
            ``full`` or ``n_envs`` differ from this buffer's layout.
        """
        if len(buffers) != self.n_experts:
            raise ValueError(f"got {len(buffers)} replay buffers for {self.n_experts} experts")
        for i, buffer in enumerate(buffers):
            layout = (buffer.buffer_size, buffer.pos, buffer.full, buffer.n_envs)
            first = (buffers[0].buffer_size, buffers[0].pos, buffers[0].full, 1)
            if layout != first or buffer.buffer_size != self.buffer_size:
                raise ValueError(
                    f"replay buffer {i} has (size, pos, full, n_envs) {layout}; the experts' "
                    f"buffers must all be ({self.buffer_size}, {first[1]}, {first[2]}, 1)"
                )
        for key in self._ARRAYS:
            target = getattr(self, key, None)
            if isinstance(target, np.ndarray):
                for i, buffer in enumerate(buffers):
                    source = getattr(buffer, key)[:, 0]
                    if key in ("observations", "next_observations"):
                        source = self._stored(f"expert {i}'s {key}", source)
                    target[:, i] = source
        self.pos, self.full = int(buffers[0].pos), bool(buffers[0].full)
