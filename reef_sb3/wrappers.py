"""Observation wrappers that show the task context to the policy.

- :class:`ContextObservation` -- a Gymnasium wrapper of one env;
- :class:`VecContextObservation` -- the same for a whole SB3 ``VecEnv`` (e.g. the batched
  :class:`reef_sb3.ReefAUVVecEnv`), with exactly the same observations and spaces.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvObs,
    VecEnvStepReturn,
    VecEnvWrapper,
)

from reef_sb3.envs.batched import BatchedVecEnv

__all__ = ["ContextObservation", "VecContextObservation"]


def context_observation_spaces(
    obs_space: spaces.Space, context: Any, env_context_space: Any, as_dict: bool, hide: bool
) -> tuple[spaces.Space, spaces.Box]:
    """(observation space, context space) of :class:`ContextObservation`'s forms.

    :param obs_space: the env's observation space.
    :param context: the env's context now (1-D; gives its length ``d``).
    :param env_context_space: the env's ``context_space`` (a (d,) ``Box``) or None, for the
        context's bounds (else ``(-inf, inf)``; widened to hold 0 if ``hide``).
    :raises ValueError: a context that is not 1-D, a ``context_space`` of another shape, an
        observation ``Dict`` that already has a ``"context"`` key.
    :raises TypeError: the flat form of an observation space that is not a 1-D ``Box``.
    """
    context = np.asarray(context, dtype=np.float32)
    if context.ndim != 1:
        raise ValueError(f"env.context must be 1-D, got shape {context.shape}")
    shape = context.shape
    if isinstance(env_context_space, spaces.Box):
        if env_context_space.shape != shape:
            raise ValueError(
                f"env.context_space has shape {env_context_space.shape} but env.context has {shape}"
            )
        low = env_context_space.low.astype(np.float32)
        high = env_context_space.high.astype(np.float32)
    else:
        low = np.full(shape, -np.inf, dtype=np.float32)
        high = np.full(shape, np.inf, dtype=np.float32)
    if hide:  # the zeros must lie inside the space
        low, high = np.minimum(low, 0.0), np.maximum(high, 0.0)
    context_space = spaces.Box(low, high, shape, dtype=np.float32)

    if as_dict:
        if isinstance(obs_space, spaces.Dict):
            if "context" in obs_space.spaces:
                raise ValueError("the observation space already has a 'context' key")
            return spaces.Dict({**obs_space.spaces, "context": context_space}), context_space
        return spaces.Dict({"observation": obs_space, "context": context_space}), context_space
    if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
        raise TypeError(
            f"the flat form needs a 1-D Box observation space, got {obs_space}; use "
            "as_dict=True (MultiInputPolicy) instead"
        )
    flat = spaces.Box(
        low=np.concatenate([obs_space.low.astype(np.float32), context_space.low]),
        high=np.concatenate([obs_space.high.astype(np.float32), context_space.high]),
        dtype=np.float32,
    )
    return flat, context_space


class ContextObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Append the env's task context ``c`` to every observation (the cDDQN input).

    The context is read from ``env.unwrapped.context`` at *every* observation, so it follows
    the per-episode task changes that the env makes at reset (``tasks=`` or
    ``options["context"]``) and a context that changes within the episode (``ReefAUV-v0``
    with a ``current_variation``: the current acting now). Its bounds come from
    ``env.unwrapped.context_space`` (a ``Box``) when the env has one, else ``(-inf, inf)``.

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
        self.observation_space, self.context_space = context_observation_spaces(
            env.observation_space,
            base.context,
            getattr(base, "context_space", None),
            self.as_dict,
            self.hide_context,
        )
        self.context_dim = int(self.context_space.shape[0])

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
        return _join(observation, self.context, self.as_dict)


def _join(observation: Any, context: np.ndarray, as_dict: bool) -> Any:
    """``concat(o, c)`` along the last axis (float32), or the dict form; works for one
    observation ((n,), (d,)) and for a batch ((N, n), (N, d))."""
    if as_dict:
        if isinstance(observation, dict):
            return {**observation, "context": context}
        return {"observation": observation, "context": context}
    return np.concatenate([np.asarray(observation, dtype=np.float32), context], axis=-1)


class VecContextObservation(VecEnvWrapper):
    """:class:`ContextObservation` for a whole ``VecEnv``: the same observations (flat
    ``concat(o, c)``, the dict form, or zeros for ``c``) and the same spaces.

    The contexts are read with ``venv.get_attr("context")`` (one (d,) vector per sub-env)
    before each step and after it: an episode's ``info["terminal_observation"]`` carries the
    context of the episode that ended (the one its env reports in ``info["context"]`` at its
    last step where it reports one, as ``ReefAUV-v0`` does when its current varies within the
    episode; else the one before the step), the observation returned (the new episode's
    first, after an automatic reset) the context now. The bounds come from
    ``venv.get_attr("context_space")`` where the sub-envs have one.

    Wrap the bare sub-envs: ``VecContextObservation(DummyVecEnv([...gym.make(...)]))`` gives
    what ``DummyVecEnv([ContextObservation(gym.make(...))])`` gives; so does
    ``VecContextObservation(ReefAUVVecEnv(...))``.

    :param venv: a ``VecEnv`` whose sub-envs have a ``context`` attribute.
    :param as_dict: the dict form (``MultiInputPolicy``) instead of the flat one.
    :param hide_context: replace ``c`` by zeros (the no-context ablation).
    """

    def __init__(self, venv: VecEnv, as_dict: bool = False, hide_context: bool = False) -> None:
        self.as_dict = bool(as_dict)
        self.hide_context = bool(hide_context)
        try:
            contexts = venv.get_attr("context")
        except AttributeError as exc:
            raise TypeError(
                "the sub-envs have no `context` attribute; VecContextObservation needs envs "
                "that expose their task context (e.g. ReefAUV-v0, ReefGrid-*)"
            ) from exc
        try:
            env_context_space = venv.get_attr("context_space", indices=[0])[0]
        except AttributeError:
            env_context_space = None
        observation_space, self.context_space = context_observation_spaces(
            venv.observation_space, contexts[0], env_context_space, self.as_dict, self.hide_context
        )
        self.context_dim = int(self.context_space.shape[0])
        super().__init__(venv, observation_space=observation_space)
        self._before: np.ndarray | None = None
        # a batched env holds its contexts as one (N, d) array: read it directly
        self._batched = venv if isinstance(venv, BatchedVecEnv) else None

    def contexts(self) -> np.ndarray:
        """(N, d) float32: the contexts the policy sees now (zeros if ``hide_context``)."""
        if self.hide_context:
            return np.zeros((self.num_envs, self.context_dim), dtype=np.float32)
        if self._batched is not None:
            contexts = self._batched.contexts
        else:
            contexts = np.asarray(self.venv.get_attr("context"), dtype=np.float32)
        if contexts.shape != (self.num_envs, self.context_dim):
            raise ValueError(
                f"the sub-envs' contexts have shape {contexts.shape}, expected "
                f"({self.num_envs}, {self.context_dim})"
            )
        return contexts

    def _terminal_context(self, info: dict[str, Any], before: np.ndarray) -> np.ndarray:
        """(d,) float32: the context an ended episode's terminal observation shows."""
        if self.hide_context or "context" not in info:
            return before.copy()
        return np.asarray(info["context"], dtype=np.float32)

    def reset(self) -> VecEnvObs:
        return _join(self.venv.reset(), self.contexts(), self.as_dict)

    def step_async(self, actions: np.ndarray) -> None:
        self._before = self.contexts()
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        before = self._before if self._before is not None else self.contexts()
        for i, info in enumerate(infos):
            terminal = info.get("terminal_observation")
            if terminal is not None:
                info["terminal_observation"] = _join(
                    terminal, self._terminal_context(info, before[i]), self.as_dict
                )
        return _join(obs, self.contexts(), self.as_dict), rewards, dones, infos
