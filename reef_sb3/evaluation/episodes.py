"""Evaluation episodes played many at a time in one vectorised env.

:func:`play_episodes` plays exactly one episode in each sub-env of a vectorised env: it seeds
sub-env ``i`` with ``seeds[i]``, resets, and steps until every episode has ended, with one
batched ``policy.predict`` per step over the episodes still running. The env must not
restart a finished sub-env (:class:`SingleEpisodeVecEnv`, or ``ReefAUVVecEnv`` with
``auto_reset=False``); an env that does restart them gives the same outcomes, but plays on for
nothing. An episode's return and length are ``info["episode"]`` (SB3's ``Monitor`` /
``VecMonitor``) at the step where it ends, or, without it, the float64 sum of the rewards the
vectorised env returned and the number of steps; its success is ``info["is_success"]`` at that
step. The seeds come from :mod:`reef_sb3.evaluation.seeding`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.type_aliases import PolicyPredictor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from reef_sb3.vec_env import seed_each

__all__ = ["Episodes", "SingleEpisodeVecEnv", "play_episodes"]


class SingleEpisodeVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` without the automatic reset: each ``reset()`` starts one episode
    per sub-env, and a sub-env whose episode has ended stays *frozen* until the next
    ``reset()``: it is not stepped (its action is ignored), its observation stays the terminal
    one, and each further step returns reward 0, ``done=True`` and an empty ``info``.

    The step where an episode ends returns the sub-env's own ``info`` (``info["episode"]``
    from ``Monitor``, ``info["is_success"]``, ``info["TimeLimit.truncated"]``) and, as the
    observation, the terminal observation. Seeding (``seed``, :func:`reef_sb3.vec_env.seed_each`)
    is ``DummyVecEnv``'s.

    :param env_fns: one function per sub-env that builds it.
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        self.finished = np.zeros(self.num_envs, dtype=bool)
        """(num_envs,) bool: the sub-envs whose episode has ended since the last reset."""

    def reset(self) -> VecEnvObs:
        obs = super().reset()
        self.finished[:] = False
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        infos: list[dict[str, Any]] = []
        for i, env in enumerate(self.envs):
            if self.finished[i]:
                self.buf_rews[i], self.buf_dones[i] = 0.0, True
                infos.append({})
                continue
            obs, reward, terminated, truncated, info = env.step(self.actions[i])
            done = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            self.buf_rews[i], self.buf_dones[i] = reward, done
            self.finished[i] = done
            self._save_obs(i, obs)
            infos.append(info)
        self.buf_infos = infos
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(infos)


class Episodes(NamedTuple):
    """The outcome of one episode per sub-env, in sub-env order.

    :param returns: (n,) float64 episode returns (see the module docstring).
    :param successes: (n,) bool ``info["is_success"]`` at each episode's end (False if absent).
    :param lengths: (n,) int64 episode lengths [steps].
    :param success_reported: (n,) bool, whether the env set ``info["is_success"]``.
    """

    returns: np.ndarray
    successes: np.ndarray
    lengths: np.ndarray
    success_reported: np.ndarray


def _rows(obs: VecEnvObs, idx: np.ndarray) -> VecEnvObs:
    if isinstance(obs, dict):
        return {key: value[idx] for key, value in obs.items()}
    if isinstance(obs, tuple):
        raise TypeError("tuple observation spaces are not supported by the batched evaluator")
    return obs[idx]


def play_episodes(
    policy: PolicyPredictor,
    venv: VecEnv,
    seeds: Sequence[int],
    deterministic: bool = True,
) -> Episodes:
    """Play one seeded episode in every sub-env of ``venv`` at once.

    Sub-env ``i`` is reset with seed ``seeds[i]``; then, until every episode has ended, the
    observations of the running episodes go to one ``policy.predict(obs, state=None,
    episode_start=..., deterministic=deterministic)`` call (``episode_start`` True at the first
    step) and ``venv`` is stepped with the actions (a finished sub-env gets its last action
    again, which a frozen sub-env ignores).

    :param policy: anything with SB3's ``predict`` that returns one action per observation and
        no recurrent state.
    :param venv: a vectorised env, best one that does not restart finished sub-envs (see the
        module docstring).
    :param seeds: one ``reset`` seed per sub-env.
    :param deterministic: passed to ``predict``.
    :return: the :class:`Episodes` of the sub-envs.
    :raises TypeError: ``predict`` returned a recurrent state.
    :raises ValueError: ``predict`` returned the wrong number of actions.
    """
    n = venv.num_envs
    seed_each(venv, seeds)
    obs = venv.reset()
    returns = np.zeros(n, dtype=np.float64)  # running sums until info["episode"] says
    lengths = np.zeros(n, dtype=np.int64)
    successes = np.zeros(n, dtype=bool)
    reported = np.zeros(n, dtype=bool)
    running = np.ones(n, dtype=bool)
    actions: np.ndarray | None = None
    first = True
    while running.any():
        idx = np.flatnonzero(running)
        batch = obs if idx.size == n else _rows(obs, idx)
        predicted, state = policy.predict(
            batch,
            state=None,
            episode_start=np.full(idx.size, first),
            deterministic=deterministic,
        )
        if state is not None:
            raise TypeError(
                f"{type(policy).__name__}.predict returned a recurrent state; the batched "
                "evaluator plays feed-forward policies only"
            )
        predicted = np.asarray(predicted)
        if predicted.ndim == 0 or predicted.shape[0] != idx.size:
            raise ValueError(
                f"{type(policy).__name__}.predict returned actions of shape {predicted.shape} "
                f"for {idx.size} observations"
            )
        if actions is None:
            actions = predicted.copy()
        else:
            actions[idx] = predicted
        first = False
        obs, rewards, dones, infos = venv.step(actions)
        returns[idx] += rewards[idx]
        lengths[idx] += 1
        for i in idx[dones[idx]]:
            info = infos[i]
            if "episode" in info:
                returns[i] = float(info["episode"]["r"])
                lengths[i] = int(info["episode"]["l"])
            reported[i] = "is_success" in info
            successes[i] = bool(info.get("is_success", False))
            running[i] = False
    return Episodes(returns, successes, lengths, reported)
