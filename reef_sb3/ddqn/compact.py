"""Replay buffers that store integral observations in an integer dtype, and pickle only the
rows written so far.

:class:`CompactReplayBuffer` and :class:`CompactNStepReplayBuffer` are SB3's ``ReplayBuffer``
and ``NStepReplayBuffer`` with :class:`CompactStorage`: the grid's {0, 1} views and contexts
stored as ``uint8`` take a quarter of float32's memory, exactly, and a checkpoint at step k of
a budget-sized buffer writes k rows, not the budget's zeros. ``DDQN`` picks them itself when
``replay_buffer_kwargs`` names an ``observation_dtype``.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.vec_env.vec_normalize import VecNormalize

try:
    import psutil
except ImportError:  # as SB3: no memory check without psutil
    psutil = None

__all__ = ["CompactNStepReplayBuffer", "CompactReplayBuffer", "CompactStorage", "storage_dtype"]

SB3_MEMORY_WARNING = (
    "This system does not have apparently enough memory to store the complete replay buffer"
)
"""The start of SB3's ``ReplayBuffer`` memory warning (:class:`CompactStorage` words its own
alike, counted in the storage dtype)."""


def storage_dtype(dtype: str | np.dtype | None, space: spaces.Space) -> np.dtype | None:
    """The integer storage dtype for ``observation_dtype``, or None to store in the space's.

    :raises ValueError: not a numpy dtype, or neither an integer dtype nor the space's own.
    """
    if dtype is None:
        return None
    try:
        storage = np.dtype(dtype)
    except TypeError:
        raise ValueError(f"observation_dtype {dtype!r} is not a numpy dtype") from None
    if storage == space.dtype:
        return None
    if not np.issubdtype(storage, np.integer):
        raise ValueError(
            f"observation_dtype must be an integer dtype (it stores integral observations "
            f"exactly) or the observation space's {space.dtype}, got {storage}"
        )
    return storage


class CompactStorage:
    """Mixin for SB3's ``ReplayBuffer`` and its subclasses (before them in the bases).

    - ``observation_dtype``: the dtype observations are *stored* in (default: the observation
      space's). An integer dtype holds observations whose entries are all integers exactly in
      less memory; ``add`` refuses an observation it cannot hold exactly, and samples come
      back in the observation space's dtype (cast before SB3's ``_normalize_obs``), so
      training sees the same numbers as with full storage.
    - Pickling (SB3's ``save_replay_buffer``) writes only the rows written so far, as views
      (no copy: a checkpoint needs no second buffer's worth of memory); unpickling pads them
      back to ``buffer_size``.

    Its ``__init__`` takes the base class's arguments and ``observation_dtype``; a subclass
    with its own ``__init__`` calls :meth:`_init_storage` around the base class's.
    """

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "observations", "next_observations", "actions", "rewards", "dones", "timeouts",
    )  # fmt: skip

    observation_space: spaces.Space
    observations: np.ndarray
    next_observations: np.ndarray | None
    buffer_size: int
    n_envs: int
    obs_shape: tuple[int, ...]
    pos: int
    full: bool

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *args: Any,
        observation_dtype: str | np.dtype | None = None,
        **kwargs: Any,
    ) -> None:
        self.observation_space = observation_space
        base = super()
        self._init_storage(
            observation_dtype,
            lambda: base.__init__(buffer_size, observation_space, action_space, *args, **kwargs),
        )

    def _init_storage(self, observation_dtype: Any, init: Any) -> None:
        """Run the base class's ``init()`` (SB3's memory warning silenced where the storage
        dtype differs: it counts the space's dtype), then re-allocate the observation arrays
        in the storage dtype and check the memory in it."""
        storage = storage_dtype(observation_dtype, self.observation_space)
        with warnings.catch_warnings():
            if storage is not None:
                warnings.filterwarnings("ignore", message=SB3_MEMORY_WARNING)
            init()
        self._storage_dtype = storage
        if storage is not None:
            shape = (self.buffer_size, self.n_envs, *self.obs_shape)
            self.observations = np.zeros(shape, dtype=storage)
            if self.next_observations is not None:
                self.next_observations = np.zeros(shape, dtype=storage)
            self._check_memory()

    def _check_memory(self) -> None:
        """SB3's warning when the buffer's arrays exceed the available memory, counted as SB3
        counts them (observations, next observations, actions, rewards, dones) but in the
        storage dtype."""
        if psutil is None:
            return
        names = ("observations", "next_observations", "actions", "rewards", "dones")
        arrays = [getattr(self, key, None) for key in names]
        nbytes = sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
        available = psutil.virtual_memory().available
        if nbytes > available:
            warnings.warn(
                f"{SB3_MEMORY_WARNING} {nbytes / 1e9:.2f}GB > {available / 1e9:.2f}GB",
                stacklevel=3,
            )

    def _stored(self, name: str, values: np.ndarray) -> np.ndarray:
        """``values`` in the storage dtype; refuses values it cannot hold exactly (a silent
        cast would change them)."""
        if self._storage_dtype is None:
            return values
        values = np.asarray(values)
        with np.errstate(invalid="ignore"):  # NaN, inf, out of range: cast to some integer
            stored = values.astype(self._storage_dtype)
        exact = stored == values  # an exact value survives the cast; no other value does
        if not exact.all():
            info = np.iinfo(self._storage_dtype)
            bad = values[~exact].flat[0].item()
            raise ValueError(
                f"{name} holds {bad!r}, which the replay buffer's observation_dtype "
                f"{self._storage_dtype} cannot store exactly (integers in [{info.min}, "
                f"{info.max}] only); store these observations in the space's dtype "
                "(no observation_dtype)"
            )
        return stored

    def _observations(self, values: np.ndarray) -> np.ndarray:
        """Stored observations back in the observation space's dtype."""
        if self._storage_dtype is None:
            return values
        return values.astype(self.observation_space.dtype)

    def _normalize_obs(self, obs: Any, env: VecNormalize | None = None) -> Any:
        return super()._normalize_obs(self._observations(obs), env)  # type: ignore[misc]

    def add(self, obs: Any, next_obs: Any, *args: Any, **kwargs: Any) -> None:
        """The base class's ``add``, first refusing observations the storage dtype cannot hold
        exactly."""
        obs, next_obs = self._stored("obs", obs), self._stored("next_obs", next_obs)
        super().add(obs, next_obs, *args, **kwargs)  # type: ignore[misc]

    def __getstate__(self) -> dict[str, Any]:
        """Pickle only the rows written so far (leading rows of a C-contiguous array are
        contiguous views, which pickle protocol 5 writes without a copy)."""
        state = dict(vars(self))
        if not self.full:
            for key in self._ARRAYS:
                if isinstance(state.get(key), np.ndarray):
                    state[key] = state[key][: self.pos]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickle, padding the rows of a buffer that was not full back to ``buffer_size``."""
        self.__dict__.update(state)
        self.__dict__.setdefault("_storage_dtype", None)  # a buffer pickled before the option
        for key in self._ARRAYS:
            array = getattr(self, key, None)
            if isinstance(array, np.ndarray) and array.shape[0] != self.buffer_size:
                padded = np.zeros((self.buffer_size, *array.shape[1:]), dtype=array.dtype)
                padded[: array.shape[0]] = array
                setattr(self, key, padded)


class CompactReplayBuffer(CompactStorage, ReplayBuffer):
    """SB3's ``ReplayBuffer`` with :class:`CompactStorage`.

    :param observation_dtype: the storage dtype of the observations (e.g. ``"uint8"``), or
        None for the observation space's; the other parameters are ``ReplayBuffer``'s.
    :raises ValueError: an ``observation_dtype`` that is not an integer dtype or the space's.
    """


class CompactNStepReplayBuffer(CompactStorage, NStepReplayBuffer):
    """SB3's ``NStepReplayBuffer`` with :class:`CompactStorage`.

    :param observation_dtype: the storage dtype of the observations (e.g. ``"uint8"``), or
        None for the observation space's; the other parameters are ``NStepReplayBuffer``'s
        (``n_steps``, ``gamma``).
    :raises ValueError: an ``observation_dtype`` that is not an integer dtype or the space's.
    """
