"""Double DQN: SB3's DQN with Double-Q targets (van Hasselt et al., 2016), lean on CPU.

SB3's ``DQN`` is vanilla DQN: its target is ``max_a Q_target(s', a)``, which over-estimates.
Double DQN decouples action selection from evaluation: the online network picks
``a* = argmax_a Q(s', a)`` and the target network scores it, ``Q_target(s', a*)``.

cDDQN, the paper's contextual Double DQN, is this class trained on a context-wrapped
multi-task env: ``DDQN("MlpPolicy", ContextObservation(gym.make(env_id, tasks=...)))``.

For small networks one SB3 gradient step is mostly Python and per-op dispatch, plus a host
synchronisation (``loss.item()``) per step. ``DDQN`` does the same arithmetic leaner (the
pieces are in :mod:`reef_sb3.ddqn.lean`); see :meth:`DDQN.train` and :class:`DDQNPolicy`.
"""

from __future__ import annotations

import io
import math
import pathlib
import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer, ReplayBufferSamples
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.dqn import policies as dqn_policies
from torch.nn import functional as F

from reef_sb3.ddqn.compact import CompactNStepReplayBuffer, CompactReplayBuffer
from reef_sb3.ddqn.lean import (
    FusedAdam,
    LeanQPolicy,
    MlpQ,
    ReplaySampler,
    clip_flat_grad_,
    clip_grad_norm_,
)

SelfDDQN = TypeVar("SelfDDQN", bound="DDQN")


class DDQNPolicy(LeanQPolicy, dqn_policies.DQNPolicy):
    """SB3's ``DQNPolicy`` (``MlpPolicy``), with :class:`~reef_sb3.ddqn.lean.LeanQPolicy`'s
    cheaper ``set_training_mode`` and greedy ``predict`` (the same results)."""


class CnnPolicy(LeanQPolicy, dqn_policies.CnnPolicy):
    """SB3's DQN ``CnnPolicy``, with :class:`~reef_sb3.ddqn.lean.LeanQPolicy`'s mode switch."""


class MultiInputPolicy(LeanQPolicy, dqn_policies.MultiInputPolicy):
    """SB3's DQN ``MultiInputPolicy``, with :class:`~reef_sb3.ddqn.lean.LeanQPolicy`'s mode
    switch."""


MlpPolicy = DDQNPolicy

# SB3's own classes (passed as classes, or read from a DDQN saved before it had its policies)
_LEAN_POLICIES: dict[type[BasePolicy], type[BasePolicy]] = {
    dqn_policies.DQNPolicy: DDQNPolicy,
    dqn_policies.CnnPolicy: CnnPolicy,
    dqn_policies.MultiInputPolicy: MultiInputPolicy,
}


class DDQN(DQN):
    """Double Deep Q-Network (DDQN).

    Paper: https://arxiv.org/abs/1509.06461

    Takes every argument of :class:`stable_baselines3.DQN` (same defaults, SB3's policies and
    save format); the TD target differs, and so does one thing with several envs:

    - **Target**: ``r + (1 - done) * discount * Q_target(s', argmax_a Q(s', a))``. Override
      :meth:`compute_target` to change the target alone.
    - **n_envs > 1**: SB3 counts ``train_freq`` in steps of the vectorised env, so a rollout
      holds ``train_freq * n_envs`` transitions; SB3's ``DQN`` then does ``gradient_steps``
      updates, dividing the update-to-data ratio by ``n_envs``. ``DDQN`` does
      ``gradient_steps * n_envs`` (``gradient_steps=-1`` stays one update per transition), so
      the ratio is ``gradient_steps / train_freq`` updates per transition whatever ``n_envs``.
      The target-network interval, ``learning_starts`` and the exploration schedule count
      transitions, as in SB3.

    The update, the greedy action and the rollout cost less than SB3's, with the same
    arithmetic and the same random draws, so a seeded run samples and acts as SB3's code would
    (see :meth:`train`, :class:`DDQNPolicy` and :meth:`_store_transition`;
    ``bench/speed_learner.py`` measures it against SB3's ``DQN``).

    - **replay_buffer_kwargs={"observation_dtype": "uint8"}** (with no ``replay_buffer_class``)
      stores integral observations, such as the grid's {0, 1} views and contexts, in that
      integer dtype: SB3's buffer with :class:`~reef_sb3.ddqn.compact.CompactStorage`
      (:class:`~reef_sb3.ddqn.compact.CompactReplayBuffer`, or the n-step one with
      ``n_steps > 1``), a quarter of float32's memory, the same samples, and checkpoints of
      the rows written so far.
    - **reward_scale**: the rewards stored in the replay buffer are the env's times
      ``reward_scale`` (default 1: unchanged), so the Q-values and TD errors are in scaled
      units while the env, its ``Monitor`` and every evaluation keep the task's own rewards.
      The greedy policy of a scaled task is the same; what changes is how the Huber loss
      (quadratic only for TD errors below 1) and ``max_grad_norm`` treat the errors. On
      ``ReefAUV-v0`` (terminal rewards of +-1000) the zoo config uses 0.01 (README).

    :param policy: the policy model to use (``"MlpPolicy"``, ``"CnnPolicy"``,
        ``"MultiInputPolicy"``, or a class). The names are SB3's DQN policies with
        :class:`~reef_sb3.ddqn.lean.LeanQPolicy` mixed in (:class:`DDQNPolicy` and the
        others: the same networks and state dict); SB3's classes themselves, passed or read
        from an older save, are replaced by these.
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param args: positional arguments of :class:`stable_baselines3.DQN`
    :param reward_scale: factor of the rewards the learner stores (above); finite, > 0.
    :param kwargs: keyword arguments of :class:`stable_baselines3.DQN`
    :raises ValueError: ``reward_scale`` not a finite number > 0, or other than 1 with a
        ``VecNormalize`` env (which stores the unnormalised reward itself: scale with its
        ``norm_reward`` or with ``reward_scale``, not both).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }

    def __init__(self, *args: Any, reward_scale: float = 1.0, **kwargs: Any) -> None:
        self.reward_scale = check_reward_scale(reward_scale)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        check_hyperparameters(self)
        if self.reward_scale != 1.0 and self._vec_normalize_env is not None:
            raise ValueError(
                f"reward_scale={self.reward_scale:g} cannot be used with a VecNormalize env: "
                "it stores the unnormalised reward; scale with its norm_reward instead"
            )
        self.policy_class = _LEAN_POLICIES.get(self.policy_class, self.policy_class)
        kwargs = self.replay_buffer_kwargs
        if (
            self.n_steps > 1
            and self.replay_buffer_class in (NStepReplayBuffer, CompactNStepReplayBuffer)
            and kwargs.get("n_steps") == self.n_steps
            and kwargs.get("gamma") == self.gamma
        ):
            # The n-step buffer chosen when the model was built (a loaded model): choose it
            # again, rather than let SB3 warn that a custom buffer ignores n_steps.
            self.replay_buffer_class = None
            self.replay_buffer_kwargs = kwargs = {
                k: v for k, v in kwargs.items() if k not in ("n_steps", "gamma")
            }
        if self.replay_buffer_class is None and "observation_dtype" in kwargs:
            if not isinstance(self.observation_space, spaces.Box):
                raise ValueError(
                    "replay_buffer_kwargs observation_dtype needs a Box observation space, got "
                    f"{type(self.observation_space).__name__}"
                )
            if self.n_steps > 1:
                self.replay_buffer_class = CompactNStepReplayBuffer
                self.replay_buffer_kwargs = {**kwargs, "n_steps": self.n_steps, "gamma": self.gamma}
            else:
                self.replay_buffer_class = CompactReplayBuffer
        with warnings.catch_warnings():
            if self.replay_buffer_class is CompactNStepReplayBuffer:  # set up with n_steps
                warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because")
            super()._setup_model()
        self._lean_parts: _LeanParts | None = None
        self._sampler_cache: tuple | None = None  # (buffer, batch_size, sampler or None)

    @classmethod
    def load(
        cls: type[SelfDDQN],
        path: str | pathlib.Path | io.BufferedIOBase,
        *args: Any,
        **kwargs: Any,
    ) -> SelfDDQN:
        """SB3's ``load``; a mixture-of-experts artefact is refused with a pointer to
        :meth:`reef_sb3.MixtureOfExperts.load` (SB3 would fail with "No data found").

        :raises reef_sb3.moe.MoEFormatError: ``path`` is a mixture artefact.
        """
        from reef_sb3.moe.artefact import raise_if_mixture  # reef_sb3.moe imports this module

        raise_if_mixture(path, cls.__name__)
        return super().load(path, *args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_lean_parts", "_sampler_cache"]

    def compute_target(self, replay_data: ReplayBufferSamples) -> th.Tensor:
        """Double-DQN TD target, shape (batch_size, 1).

        ``y = r + (1 - done) * discount * Q_target(s', argmax_a Q_online(s', a))``, where
        ``discount`` is the n-step buffer's ``discounts`` (``gamma ** n`` unless the episode
        ended earlier) or ``gamma``.
        """
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        with th.no_grad():
            # The online network chooses the greedy next action ...
            next_actions = self.q_net(replay_data.next_observations).argmax(dim=1, keepdim=True)
            # ... and the target network evaluates it: (batch_size, 1).
            next_q_values = th.gather(
                self.q_net_target(replay_data.next_observations), dim=1, index=next_actions
            )
            return replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values

    def _parts(self) -> _LeanParts:
        """What the lean update needs, rebuilt when the networks or the optimizer change."""
        parts = self._lean_parts
        if parts is None or not parts.is_current(self):
            parts = self._lean_parts = _LeanParts(self)
        return parts

    def _sampler(self, batch_size: int) -> ReplaySampler | None:
        cache = self._sampler_cache
        if cache is None or cache[0] is not self.replay_buffer or cache[1] != batch_size:
            sampler = ReplaySampler.of(self.replay_buffer, batch_size)
            self._sampler_cache = cache = (self.replay_buffer, batch_size, sampler)
        return cache[2]

    def learn(
        self: SelfDDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DDQN",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDDQN:
        """SB3's ``learn``; TensorBoard runs are named ``DDQN`` by default."""
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Double-DQN updates on batches of ``batch_size`` transitions: ``gradient_steps *
        n_envs`` of them, or ``gradient_steps`` where the model's ``gradient_steps`` is -1.

        ``gradient_steps`` is what SB3's ``learn`` passes after each rollout: the model's
        ``gradient_steps``, which ``DDQN`` counts per env (class docstring), or, with
        ``gradient_steps=-1``, the rollout's transitions of all envs.

        Each update is SB3's: sample the replay buffer, Huber loss between ``Q(s, a)`` and
        :meth:`compute_target`, gradients clipped to a total 2-norm of ``max_grad_norm``, one
        optimizer step. What differs is the cost:

        - no host synchronisation per update: ``train/loss`` (the mean Huber loss over the
          call's updates) is read once per call;
        - a plain-MLP ``MlpPolicy`` (the default network) runs as bare ``F.linear``/``relu``
          calls with a hand-written backward (the kernels autograd runs, so the gradients are
          bitwise autograd's), into one flat gradient tensor: one forward of the online network
          over ``cat(obs, next_obs)`` gives ``Q(s, ·)`` and the greedy ``a*``, the target
          network one more. Its clipping takes the norm of the flat gradient (equal to torch's
          norm of per-tensor norms to rounding: where clipping applies, the factor may differ
          in its last bit). This path is taken unless :meth:`compute_target` is overridden;
          other networks use autograd, and ``clip_grad_norm_``'s ops without its grouping;
        - an ``Adam`` optimizer is stepped with PyTorch's fused CPU kernel on its own state
          (equal to the default kernel to rounding, ~1e-9 after 50 steps); other optimizers
          step as usual;
        - a plain ``ReplayBuffer`` of flat observations on the CPU is sampled with the same
          random draws, into preallocated arrays (other buffers, and ``VecNormalize``, use
          ``replay_buffer.sample``).
        """
        if self.gradient_steps >= 0:
            gradient_steps *= self.n_envs
        parts = self._parts()
        self.policy.set_training_mode(True)
        optimizer = self.policy.optimizer
        self._update_learning_rate(optimizer)
        if parts.nets is not None and type(self).compute_target is DDQN.compute_target:
            loss = self._train_mlp(parts, gradient_steps, batch_size)
        else:
            loss = self._train_autograd(parts, gradient_steps, batch_size)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if gradient_steps > 0:
            self.logger.record("train/loss", loss)

    @staticmethod
    def _mean_loss(parts: _LeanParts, errors: list[th.Tensor]) -> float:
        """The mean Huber loss of TD errors ``(batch_size, 1)`` (one read of the device)."""
        if not errors:
            return float("nan")
        error = errors[0] if len(errors) == 1 else th.cat(errors)
        # F.smooth_l1_loss(error, 0) (reduction "mean", beta 1) without its Python-level checks
        return th._C._nn.smooth_l1_loss(error, parts.zeros(error.shape[0], 1), 1, 1.0).item()

    def _train_mlp(self, parts: _LeanParts, gradient_steps: int, batch_size: int) -> float:
        """The updates of :meth:`train` for plain-MLP networks (hand-written backward).

        :return: the mean Huber loss of the updates.
        """
        online, target = parts.nets  # type: ignore[misc]
        flat_grad = online.flat_grad()
        # SB3 clips over every policy parameter that has a gradient: usually q_net's alone.
        flat_clip = all(p.grad is None for p in parts.other_params)
        fused = parts.fused
        fused_grads = [p.grad for p in fused.params] if fused is not None else []
        if fused is not None and any(g is None for g in fused_grads):
            fused = None
        sampler = self._sampler(batch_size) if self._vec_normalize_env is None else None
        errors = []
        with th.inference_mode():
            for _ in range(gradient_steps):
                if sampler is not None:
                    batch = sampler.sample(self.gamma)
                else:
                    data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
                    discounts = data.discounts if data.discounts is not None else self.gamma
                    obs_pair = th.cat((data.observations, data.next_observations))
                    bootstrap = (1 - data.dones) * discounts
                    batch = (obs_pair, *obs_pair.chunk(2), data.actions, data.rewards, bootstrap)
                errors.append(self._mlp_gradients(online, target, *batch))
                if flat_clip:
                    clip_flat_grad_(flat_grad, self.max_grad_norm)
                else:
                    self._clip(parts)
                if fused is not None:
                    fused.step(fused_grads)  # type: ignore[arg-type]
                else:
                    with th.inference_mode(False):  # (a lazily built state is a normal tensor)
                        self.policy.optimizer.step()
            return self._mean_loss(parts, errors)

    def _mlp_gradients(
        self,
        online: MlpQ,
        target: MlpQ,
        obs_pair: th.Tensor,
        obs: th.Tensor,
        next_obs: th.Tensor,
        actions: th.Tensor,
        rewards: th.Tensor,
        bootstrap: th.Tensor,
    ) -> th.Tensor:
        """Write the Huber loss's gradient into ``online``'s ``.grad`` (under inference mode).

        :param obs_pair: ``cat(obs, next_obs)``, shape (2n, d); ``obs`` and ``next_obs`` are
            its halves.
        :param actions: (n, 1); ``rewards``: (n, 1); ``bootstrap``: (n, 1), ``(1 - done) *
            discount``, the factor of the target network's value in the TD target.
        :return: the TD errors ``Q(s, a) - y``, shape (n, 1).
        """
        if obs_pair.dtype is not th.float32:  # QNetwork's preprocessing of a Box: obs.float()
            obs_pair = obs_pair.float()
            obs, next_obs = obs_pair.chunk(2)
        if actions.dtype is not th.int64:
            actions = actions.long()
        n = obs.shape[0]
        q_values, hidden = online.forward(obs_pair, keep_rows=n)  # (2n, n_actions)
        q_values, next_online_q = q_values.chunk(2)
        # The online network picks a* = argmax_a Q(s', a), the target network scores it.
        next_actions = next_online_q.argmax(dim=1, keepdim=True)
        next_q_values = th.gather(target.forward(next_obs)[0], dim=1, index=next_actions)
        td_target = rewards + bootstrap * next_q_values
        error = th.gather(q_values, dim=1, index=actions) - td_target
        # d loss / d Q(s, a) of the mean Huber loss (beta = 1), scattered to the actions taken.
        grad_current = error.clamp(-1.0, 1.0).mul_(1.0 / n)
        zeros = self._lean_parts.zeros(n, q_values.shape[1])  # type: ignore[union-attr]
        online.backward(th.scatter(zeros, 1, actions, grad_current), [obs, *hidden])
        return error

    def _train_autograd(self, parts: _LeanParts, gradient_steps: int, batch_size: int) -> float:
        """The updates of :meth:`train` for any other network (autograd), or where
        :meth:`compute_target` is overridden. :return: the mean Huber loss of the updates."""
        fused = parts.fused
        errors = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            errors.append(self._autograd_gradients(replay_data, parts.zero_params))
            with th.no_grad():
                self._clip(parts)
                fused_grads = [p.grad for p in fused.params] if fused is not None else []
                stepped = fused is not None and all(g is not None for g in fused_grads)
                if stepped:
                    fused.step(fused_grads)  # type: ignore[union-attr, arg-type]
            if not stepped:
                self.policy.optimizer.step()
        with th.no_grad():
            return self._mean_loss(parts, errors)

    def _clip(self, parts: _LeanParts) -> None:
        """SB3's ``clip_grad_norm_(policy.parameters(), max_grad_norm)``, in place."""
        if parts.one_kind:
            grads = [p.grad for p in parts.clip_params if p.grad is not None]
            if grads:
                clip_grad_norm_(grads, self.max_grad_norm)
        else:
            th.nn.utils.clip_grad_norm_(parts.clip_params, self.max_grad_norm)

    def _autograd_gradients(
        self, replay_data: ReplayBufferSamples, zero_params: list[th.Tensor]
    ) -> th.Tensor:
        """The Huber loss's gradient by autograd, into ``.grad`` (``zero_grad(set_to_none=True)``
        first). :return: the TD errors ``Q(s, a) - y``, shape (batch_size, 1), detached."""
        td_target = self.compute_target(replay_data)
        current_q_values = th.gather(
            self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long()
        )
        loss = F.smooth_l1_loss(current_q_values, td_target)
        for p in zero_params:
            p.grad = None
        loss.backward()
        return (current_q_values - td_target).detach()

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's ``_store_transition`` of ``reward * reward_scale``, without its copy of
        ``new_obs`` where nothing in it is replaced (no VecNormalize, no episode ended:
        ``replay_buffer.add`` copies anyway)."""
        if self.reward_scale != 1.0:
            reward = reward * self.reward_scale
        if (
            self._vec_normalize_env is not None
            or not isinstance(new_obs, np.ndarray)
            or dones.any()
        ):
            super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
            return
        self._last_original_obs = self._last_obs
        replay_buffer.add(self._last_original_obs, new_obs, buffer_action, reward, dones, infos)  # type: ignore[arg-type]
        self._last_obs = new_obs


_RANGES: dict[str, tuple[float, float]] = {
    "buffer_size": (1, math.inf),
    "batch_size": (1, math.inf),
    "learning_starts": (0, math.inf),
    "target_update_interval": (1, math.inf),
    "n_steps": (1, math.inf),
    "gamma": (0.0, 1.0),
    "tau": (0.0, 1.0),
    "exploration_fraction": (0.0, 1.0),
    "exploration_initial_eps": (0.0, 1.0),
    "exploration_final_eps": (0.0, 1.0),
}
"""The values SB3's DQN takes without a word but cannot learn with: each hyperparameter's
closed range (SB3 would, e.g., build a one-transition buffer for ``buffer_size=-10``)."""


def check_hyperparameters(model: Any) -> None:
    """Refuse hyperparameters of ``model`` (a DQN) outside :data:`_RANGES`, or a
    ``gradient_steps`` of 0 or below -1, with a message naming the parameter."""
    for name, (low, high) in _RANGES.items():
        value = getattr(model, name, None)
        if value is None:
            continue
        number = float(value)
        if isinstance(value, bool) or not (math.isfinite(number) and low <= number <= high):
            bounds = f">= {low:g}" if high == math.inf else f"in [{low:g}, {high:g}]"
            raise ValueError(f"{name} must be {bounds}, got {value!r}")
    steps = getattr(model, "gradient_steps", 1)
    if steps == 0 or steps < -1:
        raise ValueError(f"gradient_steps must be >= 1 or -1 (as many as env steps), got {steps}")


def check_reward_scale(reward_scale: Any) -> float:
    """``reward_scale`` as a float, or ``ValueError`` unless it is a finite number > 0."""
    try:
        value = float(reward_scale)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(reward_scale, bool) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale!r}")
    return value


class _LeanParts:
    """The pieces of a ``DDQN``'s lean update, for its current networks and optimizer
    (``DDQN._parts`` rebuilds them when those are replaced).

    - ``nets``: the online and target networks as :class:`MlpQ`, or ``None`` unless both are
      plain MLPs (checked when built: module hooks added later are not seen);
    - ``clip_params``: the policy's parameters (what SB3 clips), ``other_params`` those not in
      the online MLP, ``zero_params`` the optimizer's (what ``zero_grad`` clears), and
      ``one_kind`` whether they share one device and dtype;
    - ``fused``: the :class:`FusedAdam` step of the optimizer, or ``None``.
    """

    def __init__(self, model: DDQN) -> None:
        self.policy, self.q_net, self.q_net_target = model.policy, model.q_net, model.q_net_target
        online, target = MlpQ.from_q_net(model.q_net), MlpQ.from_q_net(model.q_net_target)
        self.nets = (online, target) if online is not None and target is not None else None
        optimizer = self.optimizer = model.policy.optimizer
        self.param_groups = optimizer.param_groups
        self.clip_params = list(model.policy.parameters())
        self.zero_params = [p for group in optimizer.param_groups for p in group["params"]]
        self.one_kind = len({(p.device, p.dtype) for p in self.clip_params}) == 1
        online_ids = {id(p) for p in online.parameters} if self.nets is not None else set()
        self.other_params = [p for p in self.clip_params if id(p) not in online_ids]
        self.fused = FusedAdam.of(optimizer)
        self._zeros: dict[tuple[int, int], th.Tensor] = {}

    def zeros(self, rows: int, cols: int) -> th.Tensor:
        """A cached zero tensor of shape ``(rows, cols)`` (never written to)."""
        key = (rows, cols)
        if key not in self._zeros:
            dtype, device = self.clip_params[0].dtype, self.clip_params[0].device
            with th.inference_mode(False):
                self._zeros[key] = th.zeros(key, dtype=dtype, device=device)
        return self._zeros[key]

    def is_current(self, model: DDQN) -> bool:
        optimizer = model.policy.optimizer
        return (
            model.policy is self.policy
            and model.q_net is self.q_net
            and model.q_net_target is self.q_net_target
            and optimizer is self.optimizer
            and optimizer.param_groups is self.param_groups
            and (
                self.fused.is_current(optimizer)
                if self.fused is not None
                else not FusedAdam.applies(optimizer)
            )
        )


__all__ = ["DDQN", "CnnPolicy", "DDQNPolicy", "MlpPolicy", "MultiInputPolicy"]
