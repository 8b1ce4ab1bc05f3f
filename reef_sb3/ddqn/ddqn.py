"""Double DQN: SB3's DQN with Double-Q targets (van Hasselt et al., 2016), lean on CPU.

SB3's ``DQN`` is vanilla DQN: its target is ``max_a Q_target(s', a)``, which over-estimates.
Double DQN decouples action selection from evaluation: the online network picks
``a* = argmax_a Q(s', a)`` and the target network scores it, ``Q_target(s', a*)``.

cDDQN, the paper's contextual Double DQN, is this class trained on a context-wrapped
multi-task env: ``DDQN("MlpPolicy", ContextObservation(gym.make(env_id, tasks=...)))``.

For small networks one SB3 gradient step is mostly Python and per-op dispatch, plus a host
synchronisation (``loss.item()``) per step. ``DDQN`` does the same arithmetic leaner (the
pieces are in :mod:`reef_sb3.ddqn.lean`); see :meth:`DDQN.train` and :meth:`DDQN.predict`.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer, ReplayBufferSamples
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import (
    MaybeCallback,
    RolloutReturn,
    TrainFreq,
    TrainFrequencyUnit,
)
from stable_baselines3.common.utils import should_collect_more_steps
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.dqn.policies import CnnPolicy, DQNPolicy, MlpPolicy, MultiInputPolicy
from torch import nn
from torch.nn import functional as F

from reef_sb3.ddqn.lean import FusedAdam, MlpQ, ReplaySampler, clip_flat_grad_, clip_grad_norm_

SelfDDQN = TypeVar("SelfDDQN", bound="DDQN")


class DDQN(DQN):
    """Double Deep Q-Network (DDQN).

    Paper: https://arxiv.org/abs/1509.06461

    Takes every argument of :class:`stable_baselines3.DQN` (same defaults, same policies,
    same save/load format); the TD target differs, and so does one thing with several envs:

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
    (see :meth:`train`, :meth:`predict` and :meth:`collect_rollouts`;
    ``bench/speed_learner.py`` measures it against SB3's ``DQN``).

    :param policy: the policy model to use (``"MlpPolicy"``, ``"CnnPolicy"``,
        ``"MultiInputPolicy"``, or a class)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param args: positional arguments of :class:`stable_baselines3.DQN`
    :param kwargs: keyword arguments of :class:`stable_baselines3.DQN`
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }

    def _setup_model(self) -> None:
        super()._setup_model()
        self._lean_parts: _LeanParts | None = None
        self._sampler_cache: tuple | None = None  # (buffer, batch_size, sampler or None)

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

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """``gradient_steps`` Double-DQN updates on batches of ``batch_size`` transitions.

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
        parts = self._parts()
        parts.set_training_mode(True)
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

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        """SB3's ``OffPolicyAlgorithm.collect_rollouts`` (2.9), unchanged but for its switch to
        eval mode, which sets the modules' flags directly (``Module.train`` walks the network
        once per rollout; see ``_LeanParts.set_training_mode``)."""
        self._parts().set_training_mode(False)

        num_collected_steps, num_collected_episodes = 0, 0

        assert isinstance(env, VecEnv), "You must pass a VecEnv"
        assert train_freq.frequency > 0, "Should at least collect one step or episode."

        if env.num_envs > 1:
            assert train_freq.unit == TrainFrequencyUnit.STEP, (
                "You must use only one env when doing episodic training."
            )

        if self.use_sde:
            self.actor.reset_noise(env.num_envs)  # type: ignore[operator]

        callback.on_rollout_start()
        continue_training = True
        while should_collect_more_steps(train_freq, num_collected_steps, num_collected_episodes):
            if (
                self.use_sde
                and self.sde_sample_freq > 0
                and num_collected_steps % self.sde_sample_freq == 0
            ):
                # Sample a new noise matrix
                self.actor.reset_noise(env.num_envs)  # type: ignore[operator]

            # Select action randomly or according to policy
            actions, buffer_actions = self._sample_action(
                learning_starts, action_noise, env.num_envs
            )

            # Rescale and perform action
            new_obs, rewards, dones, infos = env.step(actions)

            self.num_timesteps += env.num_envs
            num_collected_steps += 1

            # Give access to local variables
            callback.update_locals(locals())
            # Only stop training if return value is False, not when it is None.
            if not callback.on_step():
                return RolloutReturn(
                    num_collected_steps * env.num_envs,
                    num_collected_episodes,
                    continue_training=False,
                )

            # Retrieve reward and episode length if using Monitor wrapper
            self._update_info_buffer(infos, dones)

            # Store data in replay buffer (normalized action and unnormalized observation)
            self._store_transition(replay_buffer, buffer_actions, new_obs, rewards, dones, infos)  # type: ignore[arg-type]

            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)

            # For DQN, check if the target network should be updated
            # and update the exploration schedule
            self._on_step()

            for idx, done in enumerate(dones):
                if done:
                    # Update stats
                    num_collected_episodes += 1
                    self._episode_num += 1

                    if action_noise is not None:
                        kwargs = dict(indices=[idx]) if env.num_envs > 1 else {}
                        action_noise.reset(**kwargs)

                    # Log training infos
                    if log_interval is not None and self._episode_num % log_interval == 0:
                        self.dump_logs()
        callback.on_rollout_end()

        return RolloutReturn(
            num_collected_steps * env.num_envs, num_collected_episodes, continue_training
        )

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's ``_store_transition``, without its copy of ``new_obs`` where nothing in it is
        replaced (no VecNormalize, no episode ended: ``replay_buffer.add`` copies anyway)."""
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

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """ε-greedy action(s), as :meth:`stable_baselines3.DQN.predict` (the same random draws).

        The greedy action of a plain-MLP policy on a flat ``Box`` observation ``(d,)`` or
        ``(n, d)`` is computed directly from the layers (the same kernels as
        ``policy.predict``, without its conversions); anything else goes to ``policy.predict``.
        """
        # SB3's draws from NumPy's global RNG, so that seeded runs act as SB3's do.
        if not deterministic and np.random.rand() < self.exploration_rate:  # noqa: NPY002
            if self.policy.is_vectorized_observation(observation):
                if isinstance(observation, dict):
                    n_batch = observation[next(iter(observation.keys()))].shape[0]
                else:
                    n_batch = observation.shape[0]
                action = np.array([self.action_space.sample() for _ in range(n_batch)])
            else:
                action = np.array(self.action_space.sample())
            return action, state
        if state is None and type(observation) is np.ndarray:
            parts = self._lean_parts
            if parts is None or parts.q_net is not self.q_net:
                parts = self._parts()
            greedy = parts.greedy_action(observation)
            if greedy is not None:
                return greedy, state
        return self.policy.predict(observation, state, episode_start, deterministic)

    def learn(
        self: SelfDDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DDQN",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDDQN:
        """SB3's off-policy loop, with ``gradient_steps * n_envs`` updates per rollout (class
        docstring)."""
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        assert self.env is not None, "You must set the environment before calling learn()"
        assert isinstance(self.train_freq, TrainFreq)  # converted in _setup_model()

        while self.num_timesteps < total_timesteps:
            rollout = self.collect_rollouts(
                self.env,
                train_freq=self.train_freq,
                action_noise=self.action_noise,
                callback=callback,
                learning_starts=self.learning_starts,
                replay_buffer=self.replay_buffer,  # type: ignore[arg-type]
                log_interval=log_interval,
            )
            if not rollout.continue_training:
                break
            if self.num_timesteps > 0 and self.num_timesteps > self.learning_starts:
                if self.gradient_steps >= 0:
                    gradient_steps = self.gradient_steps * self.n_envs
                else:
                    gradient_steps = rollout.episode_timesteps
                if gradient_steps > 0:
                    self.train(batch_size=self.batch_size, gradient_steps=gradient_steps)

        callback.on_training_end()
        return self


class _LeanParts:
    """The pieces of a ``DDQN``'s lean update and greedy action, for its current networks and
    optimizer (``DDQN._parts`` rebuilds them when those are replaced).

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
        # SB3's DQNPolicy.set_training_mode(mode) sets `training` on q_net and its modules, and on
        # the policy itself; where no module overrides `train`, set the flags directly.
        modules = [model.policy, *model.q_net.modules()]
        sb3_modes = (
            type(model.policy).set_training_mode is DQNPolicy.set_training_mode
            and type(model.q_net).set_training_mode is BasePolicy.set_training_mode
            and all(type(m).train is nn.Module.train for m in modules)
        )
        # (`training` is an instance attribute: Module.__init__ sets it in the instance dict)
        self._mode_dicts = [vars(m) for m in modules] if sb3_modes else None
        self._zeros: dict[tuple[int, int], th.Tensor] = {}
        on_cpu = all(p.device.type == "cpu" for p in self.clip_params)
        self._greedy_dim = online.weights[0].shape[1] if self.nets is not None and on_cpu else None

    def greedy_action(self, observation: np.ndarray) -> np.ndarray | None:
        """``argmax_a Q(obs, a)`` of the online network, as ``policy.predict`` returns it: shape
        ``(n,)`` for ``(n, d)``, ``()`` for ``(d,)``; ``None`` where this path does not apply
        (not a plain MLP on the CPU, or another shape: ``policy.predict`` then raises)."""
        if (
            self._greedy_dim is None
            or observation.ndim not in (1, 2)
            or observation.shape[-1] != self._greedy_dim
        ):
            return None
        if self.policy.training:  # policy.predict leaves the policy in eval mode
            self.set_training_mode(False)
        # th.inference_mode() is this guard behind a Python context manager (~3 us a call)
        with th._C._InferenceMode(True):
            obs = th.as_tensor(observation)
            actions = self.nets[0].greedy(obs if observation.ndim == 2 else obs.unsqueeze(0))  # type: ignore[index]
        return actions.numpy() if observation.ndim == 2 else actions.numpy().squeeze(axis=0)

    def zeros(self, rows: int, cols: int) -> th.Tensor:
        """A cached zero tensor of shape ``(rows, cols)`` (never written to)."""
        key = (rows, cols)
        if key not in self._zeros:
            dtype, device = self.clip_params[0].dtype, self.clip_params[0].device
            with th.inference_mode(False):
                self._zeros[key] = th.zeros(key, dtype=dtype, device=device)
        return self._zeros[key]

    def set_training_mode(self, mode: bool) -> None:
        """``policy.set_training_mode(mode)``, without its recursive ``Module.train`` calls."""
        if self._mode_dicts is None:
            self.policy.set_training_mode(mode)
            return
        for attributes in self._mode_dicts:
            attributes["training"] = mode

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


__all__ = ["DDQN"]
