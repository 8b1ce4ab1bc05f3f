"""``reef_sb3.DDQN``'s lean update and rollout against the plain SB3-style code they replace."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from stable_baselines3.dqn import policies as dqn_policies
from torch.nn import functional as F

from reef_sb3.ddqn import DDQN
from reef_sb3.ddqn.ddqn import DDQNPolicy, MultiInputPolicy
from reef_sb3.ddqn.lean import FusedAdam, MlpQ, ReplaySampler

ATOL = 1e-6


def seed_global(seed: int) -> None:
    """Seed NumPy's global RNG, which SB3's replay buffers and ε-greedy draw from."""
    np.random.seed(seed)  # noqa: NPY002 - SB3 draws from the global RNG


def global_draw() -> int:
    """One draw from NumPy's global RNG (to compare how far two runs have advanced it)."""
    return int(np.random.randint(1 << 30))  # noqa: NPY002 - SB3 draws from the global RNG


class RandomBoxEnv(gym.Env):
    """Random observations ``Box(obs_dim,)``, ``Discrete(n_actions)``; ends (terminated) with
    probability 0.05 per step and is truncated after 30 steps, so batches hold both kinds."""

    def __init__(self, obs_dim: int = 7, n_actions: int = 4, as_dict: bool = False) -> None:
        box = spaces.Box(-2.0, 2.0, (obs_dim,), np.float32)
        self.observation_space = (
            spaces.Dict({"observation": box, "context": spaces.Box(0.0, 1.0, (2,), np.float32)})
            if as_dict
            else box
        )
        self.action_space = spaces.Discrete(n_actions)
        self._obs_dim = obs_dim
        self._t = 0

    def _obs(self) -> Any:
        box = self.np_random.uniform(-2.0, 2.0, self._obs_dim).astype(np.float32)
        if isinstance(self.observation_space, spaces.Dict):
            return {"observation": box, "context": self.np_random.random(2).astype(np.float32)}
        return box

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict]:
        self._t += 1
        reward = float(self.np_random.normal()) * 3.0 + float(action)
        terminated = bool(self.np_random.random() < 0.05)
        return self._obs(), reward, terminated, self._t >= 30, {}


def make(
    algo: type[DQN] = DDQN,
    as_dict: bool = False,
    n_envs: int = 1,
    vec_normalize: bool = False,
    **kwargs: Any,
) -> DQN:
    env = DummyVecEnv([lambda: RandomBoxEnv(as_dict=as_dict)] * n_envs)
    if vec_normalize:
        env = VecNormalize(env)
    settings: dict[str, Any] = dict(
        learning_rate=1e-3,
        buffer_size=2000,
        learning_starts=200,
        batch_size=64,
        train_freq=4,
        target_update_interval=100,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    settings.update(kwargs)
    model = algo("MultiInputPolicy" if as_dict else "MlpPolicy", env, **settings)
    model.set_logger(configure(None, []))
    return model


def fill(model: DQN, steps: int = 600, seed: int = 1) -> None:
    """Random-action transitions into the replay buffer, the same for every model."""
    env = model.env
    env.seed(seed)
    rng = np.random.default_rng(seed)
    model._last_obs = env.reset()
    model._last_original_obs = (
        env.get_original_obs() if isinstance(env, VecNormalize) else model._last_obs
    )
    for _ in range(steps):  # (_store_transition moves _last_obs and _last_original_obs on)
        action = rng.integers(model.action_space.n, size=env.num_envs)
        next_obs, reward, done, infos = env.step(action)
        model._store_transition(model.replay_buffer, action, next_obs, reward, done, infos)


def reference_train(model: DQN, gradient_steps: int, batch_size: int) -> float:
    """The plain Double-DQN update (DDQN's ``train`` before it was made lean)."""
    model.policy.set_training_mode(True)
    model._update_learning_rate(model.policy.optimizer)
    losses = []
    for _ in range(gradient_steps):
        replay_data = model.replay_buffer.sample(batch_size, env=model._vec_normalize_env)
        discounts = replay_data.discounts if replay_data.discounts is not None else model.gamma
        with th.no_grad():
            next_actions = model.q_net(replay_data.next_observations).argmax(dim=1, keepdim=True)
            next_q_values = th.gather(
                model.q_net_target(replay_data.next_observations), dim=1, index=next_actions
            )
            td_target = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values
        current_q_values = th.gather(
            model.q_net(replay_data.observations), dim=1, index=replay_data.actions.long()
        )
        loss = F.smooth_l1_loss(current_q_values, td_target)
        losses.append(loss.item())
        model.policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(model.policy.parameters(), model.max_grad_norm)
        model.policy.optimizer.step()
    model._n_updates += gradient_steps
    return float(np.mean(losses))


def assert_same_parameters(a: DQN, b: DQN, atol: float = ATOL) -> None:
    for (name, p), q in zip(a.policy.named_parameters(), b.policy.parameters(), strict=True):
        th.testing.assert_close(p, q, atol=atol, rtol=0, msg=name)


def assert_same_adam_state(a: DQN, b: DQN) -> None:
    state_a, state_b = a.policy.optimizer.state_dict(), b.policy.optimizer.state_dict()
    assert state_a["param_groups"] == state_b["param_groups"]
    for key, entry in state_a["state"].items():
        for name, value in entry.items():
            th.testing.assert_close(value, state_b["state"][key][name], atol=ATOL, rtol=0)


def lean_and_reference(
    k: int, gradient_steps: int = 1, batch_size: int = 64, **kwargs: Any
) -> tuple[DQN, DQN]:
    """Two equal models, ``k`` train calls each on the same batches: lean, then reference
    (``gradient_steps * n_envs`` updates a call: DDQN's per-env count)."""
    lean, ref = make(**kwargs), make(**kwargs)
    fill(lean)
    fill(ref)
    assert_same_parameters(lean, ref, atol=0)
    for call in range(k):
        seed_global(call)
        lean.train(gradient_steps, batch_size)
        seed_global(call)
        reference_train(ref, gradient_steps * ref.n_envs, batch_size)
    return lean, ref


@pytest.mark.parametrize(
    "kwargs",
    [
        {},  # one-step targets, plain buffer: sampled straight into the lean arrays
        {"n_steps": 3},  # NStepReplayBuffer: discounts = gamma ** k
        {"max_grad_norm": 0.05},  # every update clipped
        {"batch_size": 48, "gradient_steps": 3},  # a batch that is not a power of two
        {"n_envs": 3},
        {"vec_normalize": True},  # batches normalised by the VecNormalize statistics
        {"as_dict": True},  # MultiInputPolicy: the autograd path
        {"policy_kwargs": {"net_arch": [16], "activation_fn": th.nn.Tanh}},  # autograd path
    ],
    ids=["plain", "n_steps", "clipped", "batch48", "n_envs", "vec_normalize", "dict_obs", "tanh"],
)
def test_lean_update_matches_the_reference_update(kwargs):
    kwargs = dict(kwargs)
    train_args = {k: kwargs.pop(k) for k in ("batch_size", "gradient_steps") if k in kwargs}
    lean, ref = lean_and_reference(50, **train_args, **kwargs)
    changed = [
        (p - q).abs().max().item()
        for p, q in zip(lean.policy.parameters(), make(**kwargs).policy.parameters(), strict=True)
    ]
    assert max(changed) > 1e-3  # the updates did something
    assert_same_parameters(lean, ref)
    assert_same_adam_state(lean, ref)
    updates = 50 * train_args.get("gradient_steps", 1) * kwargs.get("n_envs", 1)
    assert lean._n_updates == ref._n_updates == updates


def test_the_optimizer_state_stays_adams_own():
    # 25 lean updates, then 25 by the reference (plain optimizer.step()) on the same model,
    # equal 50 reference updates: the fused step leaves Adam a state it can go on from.
    lean, ref = lean_and_reference(25)
    for call in range(25, 50):
        seed_global(call)
        reference_train(lean, 1, 64)
        seed_global(call)
        reference_train(ref, 1, 64)
    assert_same_parameters(lean, ref)
    assert_same_adam_state(lean, ref)
    assert all(s["step"].item() == 50 for s in lean.policy.optimizer.state.values())


def test_lean_paths_are_taken_where_they_apply():
    model = make()
    parts = model._parts()
    assert parts.nets is not None and parts.fused is not None
    assert ReplaySampler.of(model.replay_buffer, 64) is not None
    assert MlpQ.from_q_net(make(as_dict=True).q_net) is None
    assert ReplaySampler.of(make(n_steps=3).replay_buffer, 64) is not None
    sgd = make(policy_kwargs={"net_arch": [8], "optimizer_class": th.optim.SGD})
    assert FusedAdam.of(sgd.policy.optimizer) is None


def test_the_fused_step_is_not_current_once_a_parameters_state_is_replaced():
    model = make()
    optimizer = model.policy.optimizer
    fused = FusedAdam(optimizer)
    assert fused.is_current(optimizer)
    first = fused.params[0]
    optimizer.state[first] = dict(optimizer.state[first])  # a new state object, same values
    assert not fused.is_current(optimizer)


def test_overridden_target_and_sgd_use_the_plain_path():
    class Vanilla(DDQN):  # SB3's DQN target: max_a Q_target(s', a)
        def compute_target(self, replay_data):
            with th.no_grad():
                next_q = self.q_net_target(replay_data.next_observations).max(dim=1, keepdim=True)[
                    0
                ]
                return replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_q

    sgd = {"policy_kwargs": {"net_arch": [32, 32], "optimizer_class": th.optim.SGD}}
    for algo, kwargs, reference in ((Vanilla, {}, DQN), (DDQN, sgd, None)):
        lean, ref = make(algo, **kwargs), make(reference or algo, **kwargs)
        fill(lean)
        fill(ref)
        for call in range(20):
            seed_global(call)
            lean.train(1, 64)
            seed_global(call)
            if reference is None:
                reference_train(ref, 1, 64)
            else:
                ref.train(1, 64)
        assert_same_parameters(lean, ref)


def assert_same_batch(lean: tuple[th.Tensor, ...], data: Any, bootstrap: th.Tensor) -> None:
    """A ``ReplaySampler`` batch equals SB3's samples ``data``, bitwise (``bootstrap``: the
    factor of Q(s', .) SB3's target applies)."""
    obs, _, _, actions, rewards, lean_bootstrap = lean
    th.testing.assert_close(
        obs, th.cat((data.observations, data.next_observations)), atol=0, rtol=0
    )
    th.testing.assert_close(actions, data.actions, atol=0, rtol=0)
    th.testing.assert_close(rewards, data.rewards, atol=0, rtol=0)
    th.testing.assert_close(lean_bootstrap, bootstrap, atol=0, rtol=0)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_sampler_draws_the_batches_of_replay_buffer_sample(n_envs):
    model = make(n_envs=n_envs)
    fill(model, steps=300)
    buffer = model.replay_buffer
    sampler = ReplaySampler.of(buffer, 32)
    seed_global(5)
    lean = sampler.sample(gamma=0.9)
    after_lean = global_draw()
    seed_global(5)
    data = ReplayBuffer.sample(buffer, 32)
    assert after_lean == global_draw()  # the same draws from NumPy's global RNG
    assert_same_batch(lean, data, (1 - data.dones) * 0.9)
    assert data.dones.sum() > 0  # terminations were sampled


def test_training_logs_the_mean_loss_once_per_call():
    lean, ref = make(), make()
    fill(lean)
    fill(ref)
    seed_global(0)
    lean.train(4, 64)
    seed_global(0)
    expected = reference_train(ref, 4, 64)
    assert lean.logger.name_to_value["train/loss"] == pytest.approx(expected, rel=1e-5)
    assert lean.logger.name_to_value["train/n_updates"] == 4


@pytest.mark.parametrize("deterministic", [True, False])
def test_lean_predict_picks_the_actions_of_sb3_predict(deterministic):
    lean, ref = make(), make(DQN)
    ref.policy.load_state_dict(lean.policy.state_dict())
    lean.exploration_rate = ref.exploration_rate = 0.3
    rng = np.random.default_rng(0)
    batch = rng.normal(size=(256, 7)).astype(np.float32)
    for obs in (batch, batch[0], batch[:1], batch.astype(np.float64)):
        seed_global(3)
        lean.action_space.seed(3)
        ours, _ = lean.predict(obs, deterministic=deterministic)
        seed_global(3)
        ref.action_space.seed(3)
        theirs, _ = DQN.predict(ref, obs, deterministic=deterministic)
        assert ours.shape == theirs.shape and ours.dtype == theirs.dtype
        np.testing.assert_array_equal(ours, theirs)
    with pytest.raises(ValueError):  # bad shapes still get SB3's error
        lean.predict(batch[:, :5], deterministic=True)


def test_modes_are_sb3s_in_predict_and_train():
    model = make()
    fill(model, steps=100)
    model.train(1, 64)
    assert model.policy.training and all(m.training for m in model.q_net.modules())
    model.predict(np.zeros(7, np.float32), deterministic=True)  # policy.predict sets eval mode
    assert not model.policy.training and not any(m.training for m in model.q_net.modules())
    assert not any(m.training for m in model.q_net_target.modules())
    model.policy.set_training_mode(True)  # SB3's: the target network stays in eval mode
    assert all(m.training for m in model.q_net.modules())
    assert not any(m.training for m in model.q_net_target.modules())
    with pytest.raises(ValueError, match="boolean"):  # Module.train's error
        model.policy.set_training_mode(1)


class CountingFlatten(FlattenExtractor):
    """SB3's ``FlattenExtractor`` that counts its ``train`` calls."""

    calls = 0

    def train(self, mode: bool = True) -> CountingFlatten:
        CountingFlatten.calls += 1
        return super().train(mode)


def test_modules_that_override_train_get_sb3s_mode_switch():
    model = make(policy_kwargs={"net_arch": [8], "features_extractor_class": CountingFlatten})
    before = CountingFlatten.calls
    model.policy.set_training_mode(False)
    assert CountingFlatten.calls == before + 1 and not model.q_net.features_extractor.training
    obs = np.zeros((3, 7), np.float32)
    model.policy.set_training_mode(True)
    actions, _ = model.predict(obs, deterministic=True)  # SB3's predict: not an exact MlpQ
    assert CountingFlatten.calls == before + 3 and not model.policy.training
    assert actions.shape == (3,)


def test_policies_are_sb3s_dqn_policies_and_old_saves_load(tmp_path):
    model, dict_model = make(), make(as_dict=True)
    assert type(model.policy) is DDQNPolicy and type(dict_model.policy) is MultiInputPolicy
    assert isinstance(model.policy, dqn_policies.DQNPolicy)
    assert isinstance(dict_model.policy, dqn_policies.MultiInputPolicy)
    # SB3's own class, given or read from an older save (an SB3 DQN zip is one), is replaced.
    assert type(DDQN(dqn_policies.MlpPolicy, model.env, device="cpu").policy) is DDQNPolicy
    sb3 = make(DQN)
    sb3.learn(300)
    sb3.save(tmp_path / "dqn")
    loaded = DDQN.load(tmp_path / "dqn", device="cpu")
    assert type(loaded.policy) is DDQNPolicy
    assert_same_parameters(loaded, sb3, atol=0)
    obs = np.random.default_rng(0).normal(size=(64, 7)).astype(np.float32)
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], sb3.predict(obs, deterministic=True)[0]
    )


class PlainPolicy(dqn_policies.DQNPolicy):
    """SB3's ``DQNPolicy`` unchanged (``DDQN`` replaces only SB3's own classes)."""


class PlainMultiInputPolicy(dqn_policies.MultiInputPolicy):
    """SB3's ``MultiInputPolicy`` unchanged."""


class ReferenceDDQN(DDQN):
    """``DDQN`` with the plain update, SB3's policies and SB3's ``_store_transition``."""

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": PlainPolicy,
        "MultiInputPolicy": PlainMultiInputPolicy,
    }

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if self.gradient_steps >= 0:  # DDQN's count: gradient_steps per env
            gradient_steps *= self.n_envs
        reference_train(self, gradient_steps, batch_size)

    _store_transition = DQN._store_transition


@pytest.mark.parametrize(
    ("n_envs", "as_dict"), [(1, False), (2, False), (1, True)], ids=["1env", "2envs", "dict"]
)
def test_learn_matches_sb3_style_training_end_to_end(n_envs, as_dict):
    # (making a model seeds NumPy's global RNG: make and train one at a time)
    lean = make(n_envs=n_envs, as_dict=as_dict).learn(1500)
    ref = make(ReferenceDDQN, n_envs=n_envs, as_dict=as_dict).learn(1500)
    assert type(ref.policy) in (PlainPolicy, PlainMultiInputPolicy)
    assert lean.num_timesteps == ref.num_timesteps and lean._n_updates == ref._n_updates > 250
    np.testing.assert_array_equal(lean.replay_buffer.actions, ref.replay_buffer.actions)
    obs, ref_obs = lean.replay_buffer.observations, ref.replay_buffer.observations
    for ours, theirs in [(obs[k], ref_obs[k]) for k in obs] if as_dict else [(obs, ref_obs)]:
        np.testing.assert_array_equal(ours, theirs)
    assert_same_parameters(lean, ref, atol=1e-5)
    assert lean._episode_num == ref._episode_num > 0


def test_more_envs_keep_the_update_to_data_ratio():
    kwargs = dict(learning_starts=0, train_freq=4, gradient_steps=1)
    for n_envs in (1, 3):
        ddqn = make(n_envs=n_envs, **kwargs).learn(1200)
        dqn = make(DQN, n_envs=n_envs, **kwargs).learn(1200)
        rollouts = dqn._n_updates  # SB3: one update per rollout of 4 * n_envs transitions
        assert ddqn._n_updates == rollouts * n_envs
        assert ddqn._n_updates / ddqn.num_timesteps == pytest.approx(1 / 4, rel=0.02)
    # gradient_steps=-1: SB3 passes the rollout's transitions (all envs), one update each.
    ddqn = make(n_envs=3, learning_starts=0, train_freq=2, gradient_steps=-1).learn(300)
    assert ddqn._n_updates == ddqn.num_timesteps == 300
    ddqn.train(5, 64)
    assert ddqn._n_updates == 305


def test_save_load_and_replay_buffer_round_trip(tmp_path):
    model = make()
    model.learn(700)
    model.save(tmp_path / "ddqn")
    model.save_replay_buffer(tmp_path / "buffer")
    assert DQN.load(tmp_path / "ddqn").q_net is not None  # a plain SB3 zip
    loaded = DDQN.load(tmp_path / "ddqn", env=model.env)
    loaded.set_logger(configure(None, []))
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert_same_parameters(loaded, model, atol=0)
    assert_same_adam_state(loaded, model)
    # Training on goes on from the loaded optimizer state and buffer, as the reference does.
    ref = ReferenceDDQN.load(tmp_path / "ddqn", env=model.env)
    ref.set_logger(configure(None, []))
    ref.load_replay_buffer(tmp_path / "buffer")
    for call in range(10):
        seed_global(call)
        loaded.train(1, 64)
        seed_global(call)
        ref.train(1, 64)
    assert_same_parameters(loaded, ref)


@pytest.mark.parametrize(
    "n_envs, n_steps, steps, full",
    [(1, 3, 300, False), (2, 5, 300, True), (3, 4, 700, True), (1, 12, 700, True)],
)
def test_n_step_sampler_draws_the_batches_of_n_step_buffer_sample(n_envs, n_steps, steps, full):
    """SB3's NStepReplayBuffer.sample, bitwise: n-step returns (n = 12: NumPy's pairwise sum),
    bootstrap discounts, next observations and dones, across terminations, time-outs, the
    pos - 1 row and, in a full buffer (500 rows shared by the envs), the wrap-around."""
    model = make(n_envs=n_envs, n_steps=n_steps, gamma=0.93, buffer_size=500)
    fill(model, steps=steps)
    buffer = model.replay_buffer
    assert type(buffer) is NStepReplayBuffer and buffer.full == full
    rng = np.random.default_rng(n_steps)
    buffer.rewards[:] = rng.normal(0.0, 10.0, buffer.rewards.shape).astype(np.float32)
    sampler = ReplaySampler.of(buffer, 256)
    for seed in range(10):
        seed_global(seed)
        lean = sampler.sample(gamma=model.gamma)
        after_lean = global_draw()
        seed_global(seed)
        data = buffer.sample(256)
        assert after_lean == global_draw()  # the same draws from NumPy's global RNG
        assert_same_batch(lean, data, (1 - data.dones) * data.discounts)
    # the batches held shortened sums (a termination or time-out within n steps)
    assert (data.discounts > model.gamma**n_steps + 1e-6).any() and data.dones.sum() > 0
