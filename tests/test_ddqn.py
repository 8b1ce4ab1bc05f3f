"""Double-DQN targets, SB3 compatibility and save/load of ``reef_sb3.DDQN``."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBufferSamples

from reef_sb3.ddqn import DDQN


class FixedQ(th.nn.Module):
    """A Q-network whose output for row ``i`` of a batch is ``table[i]``."""

    def __init__(self, table: list[list[float]]) -> None:
        super().__init__()
        self.table = th.tensor(table)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.table[: obs.shape[0]]


def hand_built_batch(discounts: th.Tensor | None = None) -> ReplayBufferSamples:
    return ReplayBufferSamples(
        observations=th.zeros(3, 4),
        actions=th.zeros(3, 1, dtype=th.long),
        next_observations=th.zeros(3, 4),
        dones=th.tensor([[0.0], [0.0], [1.0]]),
        rewards=th.tensor([[1.0], [-0.5], [2.0]]),
        discounts=discounts,
    )


@pytest.fixture
def model_with_fixed_networks():
    model = DDQN("MlpPolicy", "CartPole-v1", gamma=0.9, learning_starts=0)
    # The online network prefers action 1 where the target network prefers action 0.
    model.q_net = FixedQ([[0.0, 1.0], [5.0, 0.0], [0.0, 3.0]])
    model.q_net_target = FixedQ([[10.0, 2.0], [4.0, 8.0], [7.0, 1.0]])
    return model


def test_target_is_the_double_dqn_formula(model_with_fixed_networks):
    target = model_with_fixed_networks.compute_target(hand_built_batch())
    # y = r + (1 - done) * gamma * Q_target(s', argmax_a Q_online(s', a))
    expected = th.tensor([[1.0 + 0.9 * 2.0], [-0.5 + 0.9 * 4.0], [2.0]])
    th.testing.assert_close(target, expected)
    # SB3's DQN would use max_a Q_target(s', a) instead:
    vanilla = th.tensor([[1.0 + 0.9 * 10.0], [-0.5 + 0.9 * 8.0], [2.0]])
    assert not th.allclose(target, vanilla)


def test_target_uses_the_n_step_discounts(model_with_fixed_networks):
    discounts = th.tensor([[0.9**3], [0.9], [0.9**3]])
    target = model_with_fixed_networks.compute_target(hand_built_batch(discounts))
    expected = th.tensor([[1.0 + 0.9**3 * 2.0], [-0.5 + 0.9 * 4.0], [2.0]])
    th.testing.assert_close(target, expected)


def test_trains_differently_from_sb3_dqn_on_the_same_data():
    kwargs = dict(learning_starts=100, buffer_size=2000, train_freq=4, seed=3, device="cpu")
    ddqn = DDQN("MlpPolicy", "CartPole-v1", **kwargs).learn(600)
    dqn = DQN("MlpPolicy", "CartPole-v1", **kwargs).learn(600)
    ours = th.nn.utils.parameters_to_vector(ddqn.q_net.parameters())
    theirs = th.nn.utils.parameters_to_vector(dqn.q_net.parameters())
    assert ddqn._n_updates == dqn._n_updates > 0
    assert not th.allclose(ours, theirs)  # same seed, same data, other targets


def test_accepts_every_dqn_argument_and_keeps_the_policy_aliases():
    model = DDQN(
        "MlpPolicy",
        "CartPole-v1",
        learning_rate=1e-3,
        buffer_size=500,
        learning_starts=10,
        batch_size=16,
        tau=0.5,
        gamma=0.95,
        train_freq=(2, "step"),
        gradient_steps=2,
        target_update_interval=20,
        exploration_fraction=0.5,
        exploration_initial_eps=0.9,
        exploration_final_eps=0.1,
        max_grad_norm=5,
        n_steps=2,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    assert set(DDQN.policy_aliases) == {"MlpPolicy", "CnnPolicy", "MultiInputPolicy"}
    model.learn(200)
    assert model._n_updates > 0 and model.n_steps == 2


def test_save_load_round_trips(tmp_path):
    model = DDQN("MlpPolicy", "CartPole-v1", learning_starts=50, buffer_size=500, seed=1)
    model.learn(300)
    model.save(tmp_path / "ddqn")
    loaded = DDQN.load(tmp_path / "ddqn")
    assert type(loaded) is DDQN
    for a, b in zip(model.q_net.parameters(), loaded.q_net.parameters(), strict=True):
        th.testing.assert_close(a, b)
    obs = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


def test_reward_scale_scales_what_the_learner_stores_not_what_the_env_reports(tmp_path):
    model = DDQN("MlpPolicy", "CartPole-v1", learning_starts=50, buffer_size=500, seed=1,
                 reward_scale=0.01)  # fmt: skip
    model.learn(200)
    stored = model.replay_buffer.rewards[: model.replay_buffer.size()]
    np.testing.assert_allclose(stored, 0.01)  # CartPole pays 1 per step
    assert all(info["r"] >= 8 for info in model.ep_info_buffer)  # Monitor: unscaled returns
    model.save(tmp_path / "scaled")
    assert DDQN.load(tmp_path / "scaled").reward_scale == 0.01


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "abc", True])
def test_bad_reward_scales_are_rejected(bad):
    with pytest.raises(ValueError, match="reward_scale must be a finite number > 0"):
        DDQN("MlpPolicy", "CartPole-v1", reward_scale=bad)


def test_reward_scale_and_vec_normalize_do_not_mix():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env("CartPole-v1"))
    with pytest.raises(ValueError, match="cannot be used with a VecNormalize env"):
        DDQN("MlpPolicy", env, reward_scale=0.1)
    DDQN("MlpPolicy", env)  # the default scale is fine


def test_a_saved_n_step_model_loads_without_sb3s_custom_buffer_warning(tmp_path):
    import warnings

    import gymnasium as gym
    from stable_baselines3.common.buffers import NStepReplayBuffer

    model = DDQN("MlpPolicy", "CartPole-v1", n_steps=3, learning_starts=10, buffer_size=200)
    model.learn(50)
    model.save(tmp_path / "nstep")
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*n_steps.*")
        loaded = DDQN.load(tmp_path / "nstep", env=gym.make("CartPole-v1"))
    assert loaded.n_steps == 3 and loaded.replay_buffer_class is NStepReplayBuffer
    assert loaded.replay_buffer_kwargs["n_steps"] == 3 and isinstance(
        loaded.replay_buffer, NStepReplayBuffer
    )
