"""Observation wrappers that show the task context to the policy."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["ContextObservation"]


class ContextObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Append the env's task context ``c`` to every observation (the cDDQN input).

    The context is read from ``env.unwrapped.context`` at *every* observation, so it follows
    the per-episode task changes that the env makes at reset (``tasks=`` or
    ``options["context"]``). Its bounds come from ``env.unwrapped.context_space`` (a
    ``Box``) when the env has one, else ``(-inf, inf)``.

    Shapes, with ``o`` the env's observation and ``d`` the context length
    (7 for ``ReefAUV-v0``, 6 for ``ReefGrid-*``):

    - ``as_dict=False`` (default, ``MlpPolicy``): a flat float32 ``Box`` of shape
      ``(n_obs + d,)`` holding ``concat(o, c)``; ``o`` must be a 1-D ``Box``
      (43 + 7 = 50 for the AUV, 347 + 6 = 353 for the grid).
    - ``as_dict=True`` (``MultiInputPolicy``): ``Dict({"observation": o, "context": c})`` with
      ``c`` a (d,) float32 ``Box``. If ``o`` is already a ``Dict``, ``"context"`` is added to it.

    :param env: an env (possibly wrapped) whose ``unwrapped`` has a ``context`` attribute.
    :param as_dict: return the dict form instead of the flat concatenation.
    :param hide_context: replace ``c`` by zeros (the no-context ablation); the shapes stay the
        same, so models and configs are interchangeable.

    rl_zoo3: ``env_wrapper: reef_sb3.ContextObservation``, or with arguments
    ``env_wrapper: [{reef_sb3.ContextObservation: {as_dict: true}}]``.
    """

    def __init__(self, env: gym.Env, as_dict: bool = False, hide_context: bool = False) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, as_dict=as_dict, hide_context=hide_context)
        gym.ObservationWrapper.__init__(self, env)
        self.as_dict = bool(as_dict)
        self.hide_context = bool(hide_context)

        base = env.unwrapped
        if not hasattr(base, "context"):
            raise TypeError(
                f"{type(base).__name__} has no `context` attribute; ContextObservation needs an "
                "env that exposes its task context (e.g. ReefAUV-v0, ReefGrid-*)"
            )
        context = np.asarray(base.context, dtype=np.float32)
        if context.ndim != 1:
            raise ValueError(f"env.context must be 1-D, got shape {context.shape}")
        self.context_dim = int(context.shape[0])
        self.context_space = self._context_space(getattr(base, "context_space", None))

        obs_space = env.observation_space
        if self.as_dict:
            if isinstance(obs_space, spaces.Dict):
                if "context" in obs_space.spaces:
                    raise ValueError("the observation space already has a 'context' key")
                self.observation_space = spaces.Dict(
                    {**obs_space.spaces, "context": self.context_space}
                )
            else:
                self.observation_space = spaces.Dict(
                    {"observation": obs_space, "context": self.context_space}
                )
        else:
            if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
                raise TypeError(
                    "the flat form needs a 1-D Box observation space, got "
                    f"{obs_space}; use as_dict=True (MultiInputPolicy) instead"
                )
            self.observation_space = spaces.Box(
                low=np.concatenate([obs_space.low.astype(np.float32), self.context_space.low]),
                high=np.concatenate([obs_space.high.astype(np.float32), self.context_space.high]),
                dtype=np.float32,
            )

    def _context_space(self, env_space: Any) -> spaces.Box:
        shape = (self.context_dim,)
        if isinstance(env_space, spaces.Box):
            if env_space.shape != shape:
                raise ValueError(
                    f"env.context_space has shape {env_space.shape} but env.context has {shape}"
                )
            low = env_space.low.astype(np.float32)
            high = env_space.high.astype(np.float32)
        else:
            low = np.full(shape, -np.inf, dtype=np.float32)
            high = np.full(shape, np.inf, dtype=np.float32)
        if self.hide_context:  # the zeros must lie inside the space
            low, high = np.minimum(low, 0.0), np.maximum(high, 0.0)
        return spaces.Box(low, high, shape, dtype=np.float32)

    @property
    def context(self) -> np.ndarray:
        """(d,) float32: the context the policy sees now (zeros if ``hide_context``)."""
        if self.hide_context:
            return np.zeros(self.context_dim, dtype=np.float32)
        context = np.asarray(self.env.unwrapped.context, dtype=np.float32)
        if context.shape != (self.context_dim,):
            raise ValueError(
                f"env.context changed shape from ({self.context_dim},) to {context.shape}"
            )
        return context.copy()

    def observation(self, observation: Any) -> Any:
        """``concat(o, c)`` as float32 (flat form) or ``{"observation": o, "context": c}``."""
        context = self.context
        if self.as_dict:
            if isinstance(observation, dict):
                return {**observation, "context": context}
            return {"observation": observation, "context": context}
        return np.concatenate([np.asarray(observation, dtype=np.float32), context])
