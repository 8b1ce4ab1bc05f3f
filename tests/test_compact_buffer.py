"""Compact replay buffers: integral observations stored in an integer dtype, the same training."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3 import DDQN
from reef_sb3.ddqn.compact import CompactNStepReplayBuffer, CompactReplayBuffer
from reef_sb3.ddqn.lean import ReplaySampler
from reef_sb3.vec_env import make_batched_vec_env

HYPER = dict(
    learning_starts=300, train_freq=4, buffer_size=4000, policy_kwargs={"net_arch": [16]},
    target_update_interval=250, seed=2,
)  # fmt: skip


def grid_model(n_steps: int = 1, n_envs: int = 1, **buffer_kwargs) -> DDQN:
    env = make_batched_vec_env("ReefGrid-Random-v0", n_envs, "reef_grid/train", seed=2)
    return DDQN("MlpPolicy", env, n_steps=n_steps, replay_buffer_kwargs=buffer_kwargs, **HYPER)


@pytest.mark.parametrize("n_steps, n_envs", [(1, 1), (1, 2), (3, 1), (4, 2)])
def test_uint8_storage_trains_bitwise_like_float32_storage(n_steps, n_envs):
    plain = grid_model(n_steps, n_envs).learn(2500)
    compact = grid_model(n_steps, n_envs, observation_dtype="uint8").learn(2500)
    kind = CompactNStepReplayBuffer if n_steps > 1 else CompactReplayBuffer
    assert type(compact.replay_buffer) is kind
    assert type(plain.replay_buffer) is (NStepReplayBuffer if n_steps > 1 else ReplayBuffer)
    assert compact.replay_buffer.observations.dtype == np.uint8
    assert compact.replay_buffer.observations.nbytes * 4 == plain.replay_buffer.observations.nbytes
    assert compact._sampler(64) is not None  # the lean sampler, not SB3's sampling
    for p, q in zip(plain.policy.parameters(), compact.policy.parameters(), strict=True):
        assert th.equal(p, q)
    np.testing.assert_array_equal(
        compact.replay_buffer.observations, plain.replay_buffer.observations
    )


def test_sb3_sampling_returns_the_space_dtype():
    model = grid_model(observation_dtype="uint8").learn(800)
    data = model.replay_buffer.sample(16)
    assert data.observations.dtype == data.next_observations.dtype == th.float32
    assert set(th.unique(data.observations).tolist()) == {0.0, 1.0}


def test_checkpoints_hold_the_rows_written_and_load_back(tmp_path):
    model = grid_model(observation_dtype="uint8").learn(1000)
    buffer = model.replay_buffer
    written = pickle.dumps(buffer, protocol=5)
    assert len(written) < 0.3 * (buffer.observations.nbytes + buffer.next_observations.nbytes)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = DDQN.load(tmp_path / "model", env=model.env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    again = loaded.replay_buffer
    assert (
        type(again) is CompactReplayBuffer and again.observations.shape == buffer.observations.shape
    )
    for key in ("observations", "next_observations", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(again, key), getattr(buffer, key))
    assert loaded.replay_buffer_kwargs == {"observation_dtype": "uint8"}


def test_a_loaded_n_step_model_chooses_its_buffer_again_without_warning(tmp_path, recwarn):
    model = grid_model(n_steps=3, observation_dtype="uint8")
    model.save(tmp_path / "model")
    loaded = DDQN.load(tmp_path / "model")
    assert type(loaded.replay_buffer) is CompactNStepReplayBuffer
    assert loaded.replay_buffer.n_steps == 3
    assert not [w for w in recwarn if "n_steps" in str(w.message)]


def test_bad_storage_is_refused_with_a_clear_error():
    box = spaces.Box(0, 1, (4,), np.float32)
    buffer = CompactReplayBuffer(10, box, spaces.Discrete(2), observation_dtype="uint8")
    with pytest.raises(ValueError, match=r"holds 0\.5, which .* uint8 cannot store exactly"):
        buffer.add(
            np.full((1, 4), 0.5, np.float32), np.zeros((1, 4), np.float32), np.zeros(1),
            np.zeros(1), np.zeros(1), [{}],
        )  # fmt: skip
    with pytest.raises(ValueError, match="must be an integer dtype"):
        CompactReplayBuffer(10, box, spaces.Discrete(2), observation_dtype="float16")
    with pytest.raises(ValueError, match="not a numpy dtype"):
        CompactReplayBuffer(10, box, spaces.Discrete(2), observation_dtype="bytes9000")
    plain = CompactReplayBuffer(10, box, spaces.Discrete(2), observation_dtype="float32")
    assert plain.observations.dtype == np.float32  # the space's own: plain storage
    dict_env = reef_sb3.VecContextObservation(
        make_batched_vec_env("ReefGrid-Fixed-v0", 1, wrapper=None).venv, as_dict=True
    )
    with pytest.raises(ValueError, match="observation_dtype needs a Box observation space"):
        DDQN("MultiInputPolicy", dict_env, replay_buffer_kwargs={"observation_dtype": "uint8"})
    assert ReplaySampler.of(plain, 8) is not None
