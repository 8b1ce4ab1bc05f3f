"""Double DQN: SB3's DQN with Double-Q targets (van Hasselt et al., 2016).

SB3's ``DQN`` is vanilla DQN: its target is ``max_a Q_target(s', a)``, which over-estimates.
Double DQN decouples action selection from evaluation: the online network picks
``a* = argmax_a Q(s', a)`` and the target network scores it, ``Q_target(s', a*)``.

cDDQN, the paper's contextual Double DQN, is this class trained on a context-wrapped
multi-task env: ``DDQN("MlpPolicy", ContextObservation(gym.make(env_id, tasks=...)))``.
"""

from __future__ import annotations

from typing import ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBufferSamples
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.dqn.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from torch.nn import functional as F

SelfDDQN = TypeVar("SelfDDQN", bound="DDQN")


class DDQN(DQN):
    """Double Deep Q-Network (DDQN).

    Paper: https://arxiv.org/abs/1509.06461

    Takes every argument of :class:`stable_baselines3.DQN` (same defaults, same policies,
    same save/load format); only the TD target differs. Override :meth:`compute_target` to
    change the target alone.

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

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            td_target = self.compute_target(replay_data)

            # Current Q-value estimates of the actions taken: (batch_size, 1)
            current_q_values = th.gather(
                self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long()
            )
            # Huber loss (less sensitive to outliers)
            loss = F.smooth_l1_loss(current_q_values, td_target)
            losses.append(loss.item())

            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))

    def learn(
        self: SelfDDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DDQN",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDDQN:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


__all__ = ["DDQN"]
