"""BatchedExperts: N experts trained together equal N separate SB3 learners; save, load, errors."""

from __future__ import annotations

import copy
import io
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.ddqn import DDQN
from reef_sb3.moe import BatchedExperts, MixtureOfExperts
from reef_sb3.tasks import task_set
from reef_sb3.vec_env import make_task_vec_env
from reef_sb3.wrappers import ContextObservation

GRID_ID = "ReefGrid-Fixed-v0"
TASKS = task_set("reef_grid/train")


def grid_env(seed: int = 0, tasks: Any = TASKS) -> Any:
    return make_task_vec_env(GRID_ID, list(tasks), seed=seed)


def silent(model: Any) -> Any:
    model.set_logger(configure(None, []))
    return model


# ------------------------------------------------------------------------------------------
# One batched update = N separate DDQN/DQN updates
# ------------------------------------------------------------------------------------------
def reference_update(model: DQN, data: Any, double: bool) -> None:
    """Today's ``DDQN.train`` / SB3 ``DQN.train`` body for one sampled batch."""
    if double:
        target = model.compute_target(data)
    else:
        with th.no_grad():
            discounts = data.discounts if data.discounts is not None else model.gamma
            next_q = model.q_net_target(data.next_observations).max(dim=1).values[:, None]
            target = data.rewards + (1 - data.dones) * discounts * next_q
    current = th.gather(model.q_net(data.observations), dim=1, index=data.actions.long())
    loss = F.smooth_l1_loss(current, target)
    model.policy.optimizer.zero_grad()
    loss.backward()
    th.nn.utils.clip_grad_norm_(model.policy.parameters(), model.max_grad_norm)
    model.policy.optimizer.step()


class AutogradReLU(th.nn.ReLU):
    """ReLU under another class: ``BatchedExperts.gradient_step`` then takes autograd's path."""


@pytest.mark.parametrize(("algo", "n_steps"), [(DDQN, 3), (DQN, 1)])
def test_written_out_backward_is_bitwise_autograds(algo, n_steps):
    """The ReLU update's hand-written backward against autograd on the same batches: equal
    losses, parameters and Adam moments after 25 updates (target copies, clipping)."""
    hyper = {"buffer_size": 300, "batch_size": 24, "n_steps": n_steps, "gamma": 0.9,
             "target_update_interval": 7, "max_grad_norm": 0.3, "seed": 3,
             "policy_kwargs": {"net_arch": [16, 8]}}  # fmt: skip
    lean, ref = (
        silent(BatchedExperts("MlpPolicy", grid_env(), TASKS, expert_algo=algo, **hyper))
        for _ in range(2)
    )
    ref.q_net.activation = AutogradReLU()
    ref.q_net_target.activation = AutogradReLU()
    rng = np.random.default_rng(1)
    n, dim = lean.n_experts, lean.observation_space.shape[0]
    for _ in range(400):  # more than a buffer: wrap-around
        obs, next_obs = (rng.integers(0, 2, size=(n, dim)).astype(np.float32) for _ in range(2))
        actions, rewards = rng.integers(3, size=n), rng.normal(size=n).astype(np.float32)
        dones = rng.random(n) < 0.1
        infos = [{"TimeLimit.truncated": bool(d and rng.random() < 0.5)} for d in dones]
        for model in (lean, ref):
            model.replay_buffer.add(obs, next_obs, actions, rewards, dones, infos)
    for step in range(25):
        data = lean.replay_buffer._get_samples(rng.integers(300, size=(n, 24)))
        assert th.equal(lean.gradient_step(data), ref.gradient_step(data)), step
        lean._on_step()
        ref._on_step()
    for model in (lean, ref):
        assert all(p.grad is not None for p in model.q_net.stacked_parameters())
    states = lean.policy.optimizer.state, ref.policy.optimizer.state
    pairs = zip(lean.q_net.stacked_parameters(), ref.q_net.stacked_parameters(), strict=True)
    for p, q in pairs:
        assert th.equal(p, q) and th.equal(p.grad, q.grad)
        assert th.equal(states[0][p]["exp_avg_sq"], states[1][q]["exp_avg_sq"])
    targets = lean.q_net_target.stacked_parameters(), ref.q_net_target.stacked_parameters()
    for p, q in zip(*targets, strict=True):
        assert th.equal(p, q)


def test_the_direct_fused_adam_step_is_bitwise_optimizer_step_and_follows_its_state():
    """``StackedQPolicy.optimizer_step`` calls Adam's fused kernel itself: bitwise the same
    parameters and moments as ``optimizer.step()`` over 30 steps; a step hook is honoured (the
    optimizer's own step is taken, the hook runs), after ``load_state_dict`` the step
    continues from the loaded state, not the one it was built on, and another optimizer takes
    its own step."""
    hyper = {"learning_rate": 3e-3, "seed": 5, "policy_kwargs": {"net_arch": [8, 8]}}
    direct, plain = (silent(BatchedExperts("MlpPolicy", grid_env(), TASKS, **hyper)) for _ in "ab")
    rng = th.Generator().manual_seed(0)

    def step(model: BatchedExperts, grads: list[th.Tensor], own: bool) -> None:
        for p, g in zip(model.q_net.stacked_parameters(), grads, strict=True):
            p.grad = g.clone()
        model.policy.optimizer.step() if own else model.policy.optimizer_step()

    def same(a: BatchedExperts, b: BatchedExperts) -> bool:
        pairs = zip(a.q_net.stacked_parameters(), b.q_net.stacked_parameters(), strict=True)
        sa, sb = a.policy.optimizer.state, b.policy.optimizer.state
        return all(
            th.equal(p, q) and all(th.equal(sa[p][k], sb[q][k]) for k in sb[q]) for p, q in pairs
        )

    def grads() -> list[th.Tensor]:
        return [th.randn(p.shape, generator=rng) for p in direct.q_net.stacked_parameters()]

    for _ in range(30):
        g = grads()
        step(direct, g, own=False)
        step(plain, g, own=True)
    assert same(direct, plain) and direct.policy._fused is not None

    calls = []
    handle = direct.policy.optimizer.register_step_post_hook(lambda *_: calls.append(1))
    g = grads()
    step(direct, g, own=False)
    step(plain, g, own=True)
    assert calls == [1] and same(direct, plain)
    handle.remove()

    # Load the plain trainer's state into the direct one's optimizer: new state objects.
    pairs = zip(direct.q_net.stacked_parameters(), plain.q_net.stacked_parameters(), strict=True)
    with th.no_grad():
        for p, q in pairs:
            p.copy_(q)
    saved = copy.deepcopy(plain.policy.optimizer.state_dict())  # tensors of its own
    direct.policy.optimizer.load_state_dict(saved)
    for _ in range(3):
        g = grads()
        step(direct, g, own=False)
        step(plain, g, own=True)
    assert same(direct, plain)

    # An optimizer that is not a fused Adam takes its own step (its kernels round otherwise).
    params = direct.q_net.stacked_parameters()
    direct.policy.optimizer = th.optim.Adam(params, lr=3e-3, foreach=True)
    step(direct, grads(), own=False)
    assert direct.policy._fused is None and len(direct.policy.optimizer.state) == len(params)


@pytest.mark.parametrize(("algo", "n_steps"), [(DDQN, 3), (DQN, 1)])
def test_batched_updates_equal_separate_updates_on_the_same_batches(algo, n_steps):
    n, size, batch, k_updates = len(TASKS), 120, 16, 12
    hyper = {
        "learning_rate": lambda progress: 2e-3 * progress,  # a schedule, applied per update
        "buffer_size": size,
        "batch_size": batch,
        "n_steps": n_steps,
        "gamma": 0.9,
        "target_update_interval": 5,
        "max_grad_norm": 0.5,  # small enough to clip
        "policy_kwargs": {"net_arch": [16, 16]},
    }
    trainer = silent(BatchedExperts("MlpPolicy", grid_env(), TASKS, expert_algo=algo, seed=7,
                                    **hyper))  # fmt: skip
    references = [
        silent(
            algo(
                "MlpPolicy",
                Monitor(ContextObservation(gym.make(GRID_ID, context=t.context))),
                seed=7 + i,
                **hyper,
            )
        )  # fmt: skip
        for i, t in enumerate(TASKS)
    ]
    for expert, reference in zip(trainer.experts, references, strict=True):  # same start
        for p, q in zip(expert.policy.parameters(), reference.policy.parameters(), strict=True):
            assert th.equal(p, q)

    # 1.5 buffers of random transitions with terminations and truncations (wrap-around).
    rng = np.random.default_rng(0)
    dim = trainer.observation_space.shape[0]
    for _ in range(size + size // 2):
        obs = rng.normal(size=(n, dim)).astype(np.float32)
        next_obs = rng.normal(size=(n, dim)).astype(np.float32)
        actions, rewards = rng.integers(3, size=n), rng.normal(size=n).astype(np.float32)
        dones = rng.random(n) < 0.15
        infos = [{"TimeLimit.truncated": bool(d and rng.random() < 0.5)} for d in dones]
        trainer.replay_buffer.add(obs, next_obs, actions, rewards, dones, infos)
        for i, reference in enumerate(references):
            row = slice(i, i + 1)
            reference.replay_buffer.add(
                obs[row], next_obs[row], actions[row], rewards[row], dones[row], infos[row]
            )

    for step in range(k_updates):
        inds = rng.integers(size, size=(n, batch))
        stacked = trainer.replay_buffer._get_samples(inds)
        progress = 1 - step / k_updates
        for model in (trainer, *references):
            model._current_progress_remaining = progress
            model._update_learning_rate(model.policy.optimizer)
        trainer.gradient_step(stacked)
        trainer._on_step()  # target copy every 5 calls
        for i, reference in enumerate(references):
            data = reference.replay_buffer._get_samples(inds[i])
            for field in data._fields:  # the stacked buffer samples SB3's transitions
                a, b = getattr(stacked, field), getattr(data, field)
                assert (a is None) == (b is None), field
                if a is not None:
                    assert th.equal(a[i], b), field
            reference_update(reference, data, double=algo is DDQN)
            reference._on_step()

    state = trainer.policy.optimizer.state
    online, target = trainer.q_net.stacked_parameters(), trainer.q_net_target.stacked_parameters()
    for i, reference in enumerate(references):
        pairs = [
            (trainer.q_net.expert_tensors(i, online), reference.q_net.parameters()),
            (trainer.q_net.expert_tensors(i, target), reference.q_net_target.parameters()),
        ]
        for ours, theirs in pairs:
            for a, b in zip(ours, theirs, strict=True):
                th.testing.assert_close(a, b, atol=1e-5, rtol=0)
        moments = trainer.q_net.expert_tensors(i, [state[p]["exp_avg"] for p in online])
        reference_state = reference.policy.optimizer.state
        for a, p in zip(moments, reference.q_net.parameters(), strict=True):
            th.testing.assert_close(a, reference_state[p]["exp_avg"], atol=1e-6, rtol=0)
    # the networks moved and the targets were copied, so the comparison has teeth
    fresh, trained = algo("MlpPolicy", references[0].env, seed=7, **hyper), references[0]
    pairs = zip(fresh.q_net.parameters(), trained.q_net.parameters(), strict=True)
    assert max(float((a - b).abs().max().detach()) for a, b in pairs) > 1e-3
    pairs = zip(fresh.q_net_target.parameters(), trained.q_net_target.parameters(), strict=True)
    assert not all(th.equal(a, b) for a, b in pairs)


# ------------------------------------------------------------------------------------------
# Learning, save and load
# ------------------------------------------------------------------------------------------
LEARN_STEPS = 10_000
LEARN_HYPERPARAMS = {
    "policy_kwargs": {"net_arch": [64, 64]},
    "learning_rate": 1e-3,
    "learning_starts": 500,
    "batch_size": 64,
    "target_update_interval": 250,
    "exploration_fraction": 0.3,
    "n_steps": 3,
    "buffer_size": LEARN_STEPS,
}


@pytest.fixture(scope="module")
def learned() -> tuple[BatchedExperts, float, float]:
    """The four fixed-grid experts after 10k steps each, and the train-set mean return of the
    mixture before and after (3 episodes per task)."""
    from reef_sb3.evaluation import MultiTaskEvaluator

    trainer = BatchedExperts("MlpPolicy", grid_env(), TASKS, seed=0, **LEARN_HYPERPARAMS)
    evaluator = MultiTaskEvaluator(GRID_ID, TASKS, n_eval_episodes=3)
    before = evaluator.evaluate(trainer, 0)["train"]["mean_return"]
    trainer.learn(LEARN_STEPS)
    after = evaluator.evaluate(trainer, LEARN_STEPS)["train"]["mean_return"]
    evaluator.close()
    return trainer, before, after


def test_batched_experts_learn_the_fixed_grid(learned):
    trainer, before, after = learned
    print(f"fixed grid, 4 experts x {LEARN_STEPS} steps: mean return {before} -> {after}")
    assert before <= 0  # the untrained mixture wanders or collides
    assert after >= 250  # 1040 solves a task; 250 means at least one solved
    assert trainer.num_timesteps == LEARN_STEPS and trainer.mixture.total_steps == 4 * LEARN_STEPS
    assert trainer._n_updates == (LEARN_STEPS - 500) // 4  # one update per rollout past 500


def test_saved_experts_load_as_plain_ddqn_and_act_as_the_trainer(learned, tmp_path):
    trainer, _, _ = learned
    path = tmp_path / "moe.zip"
    trainer.save(path)
    obs = grid_env(seed=5).reset()  # (4, 353): sub-env i shows task i
    loaded = []
    with zipfile.ZipFile(path) as archive:
        for i in range(len(TASKS)):
            expert = DDQN.load(io.BytesIO(archive.read(f"experts/{i:03d}.zip")), device="cpu")
            loaded.append(expert)
            assert expert.num_timesteps == LEARN_STEPS and expert.n_steps == 3
            ours = trainer.q_net.expert_tensors(i, trainer.q_net.stacked_parameters())
            for a, b in zip(ours, expert.q_net.parameters(), strict=True):
                assert th.equal(a, b)
            state = trainer.policy.optimizer.state
            moments = [state[p]["exp_avg_sq"] for p in trainer.q_net.stacked_parameters()]
            first = next(iter(expert.q_net.parameters()))
            assert th.equal(trainer.q_net.expert_tensors(i, moments)[0],
                            expert.policy.optimizer.state[first]["exp_avg_sq"])  # fmt: skip
    actions, _ = trainer.predict(obs, deterministic=True)
    singles = [int(e.predict(obs[i], deterministic=True)[0]) for i, e in enumerate(loaded)]
    np.testing.assert_array_equal(actions, singles)
    np.testing.assert_array_equal(actions, trainer._greedy_actions(obs))  # the acting network
    mixture = MixtureOfExperts.load(path)
    np.testing.assert_array_equal(mixture.predict(obs, deterministic=True)[0], actions)
    assert mixture.names == TASKS.names


def test_a_loaded_trainer_continues_with_its_replay_buffer(learned, tmp_path):
    trainer, _, _ = learned
    trainer.save(tmp_path / "ckpt.zip")
    trainer.save_replay_buffer(tmp_path / "buffer.pkl")
    resumed = BatchedExperts.load(tmp_path / "ckpt.zip", env=grid_env(seed=3), tasks=TASKS)
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    for column in range(len(TASKS)):  # each expert's buffer is its own column
        np.testing.assert_array_equal(
            resumed.experts[column].replay_buffer.observations[:, 0],
            trainer.replay_buffer.observations[:, column],
        )
    assert resumed.num_timesteps == LEARN_STEPS and resumed.exploration_rate == 0.05
    resumed.learn(100, reset_num_timesteps=False)
    assert resumed.num_timesteps == LEARN_STEPS + 100
    assert resumed._n_updates == trainer._n_updates + 25
    step = next(iter(resumed.policy.optimizer.state.values()))["step"]
    assert int(step) == resumed._n_updates  # Adam's own count went on too
    assert resumed.replay_buffer.full and resumed.replay_buffer.pos == 100
    with pytest.raises(ValueError, match="experts are .*'red'.*given tasks are"):
        BatchedExperts.load(tmp_path / "ckpt.zip", tasks="reef_grid/test")


def test_the_trainer_drives_sb3_callbacks_in_steps_per_expert(tmp_path):
    from stable_baselines3.common.callbacks import CheckpointCallback

    from reef_sb3.evaluation import MultiTaskEvalCallback

    evaluation = MultiTaskEvalCallback(env_id=GRID_ID, train_tasks=TASKS, n_eval_episodes=1,
                                       eval_freq=100, verbose=0)  # fmt: skip
    checkpoints = CheckpointCallback(100, str(tmp_path), name_prefix="rl_model")
    trainer = BatchedExperts("MlpPolicy", grid_env(), TASKS, learning_starts=50,
                             policy_kwargs={"net_arch": [16]})  # fmt: skip
    trainer.learn(300, callback=[evaluation, checkpoints])
    assert evaluation.evaluator.results.timesteps.tolist() == [0, 100, 200, 300]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "rl_model_100_steps.zip", "rl_model_200_steps.zip", "rl_model_300_steps.zip",
    ]  # fmt: skip
    assert MixtureOfExperts.load(tmp_path / "rl_model_200_steps.zip").steps_per_policy == 200


def test_train_experts_trains_batched_by_default_and_qrdqn_sequentially():
    from sb3_contrib import QRDQN

    from reef_sb3.moe import train_experts

    two = {"red": [1, 0, 0, 0, 0, 0], "grey": [0, 0, 0, 0, 0, 1]}
    kwargs = {"learning_starts": 32, "policy_kwargs": {"net_arch": [16]}}
    ddqn = train_experts("ddqn", GRID_ID, two, 64, hyperparams=kwargs, chunk_steps=32)
    assert [type(e) for e in ddqn.experts] == [DDQN, DDQN]
    assert all(e.get_env() is None for e in ddqn.experts)  # trained by one BatchedExperts
    qr = train_experts("qrdqn", GRID_ID, two, 64, hyperparams=kwargs, chunk_steps=32)
    assert all(isinstance(e, QRDQN) for e in qr.experts)
    with pytest.raises(ValueError, match="QRDQN experts cannot be trained batched"):
        train_experts("qrdqn", GRID_ID, two, 64, hyperparams=kwargs, batched=True)


# ------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("tasks", "kwargs", "error", "match"),
    [
        ({}, {}, ValueError, "is empty"),
        ({"a": [1, 0, 0, 0, 0, 0], "b": [0, 1, 0]}, {}, ValueError, "mixes context lengths"),
        (TASKS, {"expert_algo": "ppo2"}, ValueError, "unknown algorithm 'ppo2'"),
        (TASKS, {"expert_algo": "qrdqn"}, ValueError, "QRDQN cannot be trained batched"),
        (TASKS, {"train_freq": (1, "episode")}, ValueError, "positive number of steps"),
        (TASKS, {"batch_size": 0}, ValueError, "batch_size must be >= 1"),
        (TASKS, {"policy_kwargs": {"optimizer_class": th.optim.SGD}}, ValueError, "Adam"),
        (task_set("reef_grid/test"), {}, ValueError, "2 tasks"),
        (TASKS, {"reward_scale": 0.0}, ValueError, "reward_scale must be a finite number > 0"),
        (TASKS, {"expert_algo": "dqn", "reward_scale": 0.5}, ValueError, "needs DDQN experts"),
    ],
)
def test_bad_arguments_raise_clear_errors(tasks, kwargs, error, match):
    with pytest.raises(error, match=match):
        BatchedExperts("MlpPolicy", grid_env(), tasks, **kwargs)


def test_sub_envs_must_run_their_own_tasks_and_budgets_must_be_positive():
    shuffled = [TASKS[1], TASKS[0], TASKS[2], TASKS[3]]
    trainer = BatchedExperts("MlpPolicy", grid_env(tasks=shuffled), TASKS)
    with pytest.raises(ValueError, match="sub-env 0 shows the context .* task 'red'"):
        trainer.learn(10)
    with pytest.raises(ValueError, match="total_timesteps .* must be >= 1, got 0"):
        BatchedExperts("MlpPolicy", grid_env(), TASKS).learn(0)
    dict_env = make_task_vec_env(GRID_ID, list(TASKS), wrapper_kwargs={"as_dict": True})
    with pytest.raises(ValueError, match="flat Box observations"):
        BatchedExperts("MultiInputPolicy", dict_env, TASKS)


def test_a_partly_filled_buffer_pickles_only_its_rows(tmp_path):
    trainer = BatchedExperts("MlpPolicy", grid_env(), TASKS, buffer_size=5000, learning_starts=50,
                             policy_kwargs={"net_arch": [16]})  # fmt: skip
    trainer.learn(200)
    state = trainer.replay_buffer.__getstate__()  # what pickle writes: views, not copies
    assert state["observations"].shape[0] == 200
    assert np.shares_memory(state["observations"], trainer.replay_buffer.observations)
    trainer.save_replay_buffer(tmp_path / "buffer.pkl")
    row_bytes = trainer.replay_buffer.observations[0].nbytes * 2  # obs and next obs
    assert (tmp_path / "buffer.pkl").stat().st_size < 250 * row_bytes  # 200 rows, not 5000
    other = BatchedExperts("MlpPolicy", grid_env(), TASKS, buffer_size=5000)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert other.replay_buffer.observations.shape == trainer.replay_buffer.observations.shape
    np.testing.assert_array_equal(other.replay_buffer.observations,
                                  trainer.replay_buffer.observations)  # fmt: skip
    assert other.replay_buffer.pos == 200 and other.experts[2].replay_buffer.size() == 200


def test_compare_sequential_batched_returns_both_learning_curves():
    from reef_sb3.moe import compare_sequential_batched

    two = {"red": [1, 0, 0, 0, 0, 0], "grey": [0, 0, 0, 0, 0, 1]}
    curves = compare_sequential_batched(
        GRID_ID, two, 200, seed=1, eval_freq=100, n_eval_episodes=2,
        hyperparams={"learning_starts": 50, "policy_kwargs": {"net_arch": [16]}},
    )  # fmt: skip
    for mode in ("sequential", "batched"):
        results = curves[mode]
        assert results.timesteps.tolist() == [0, 100, 200]
        assert results.returns.shape == (3, 2, 2) and str(results.method) == f"moe-{mode}"
        assert curves["wall_s"][mode] > 0
    # the same seed gives the same untrained experts: the first evaluation agrees
    np.testing.assert_array_equal(curves["sequential"].returns[0], curves["batched"].returns[0])


def test_reward_scale_scales_the_stored_rewards_and_passes_to_the_experts(tmp_path):
    kwargs = {"buffer_size": 500, "learning_starts": 50, "policy_kwargs": {"net_arch": [16]}}
    plain = BatchedExperts("MlpPolicy", grid_env(), TASKS, seed=3, **kwargs)
    scaled = BatchedExperts("MlpPolicy", grid_env(), TASKS, seed=3, reward_scale=0.1, **kwargs)
    plain.learn(40)  # before learning_starts: the same actions, so the same rewards
    scaled.learn(40)
    rows = slice(0, 40)
    assert np.any(plain.replay_buffer.rewards[rows] != 0)
    np.testing.assert_allclose(scaled.replay_buffer.rewards[rows],
                               plain.replay_buffer.rewards[rows] * 0.1, rtol=1e-6)  # fmt: skip
    assert {e.reward_scale for e in scaled.experts} == {0.1}
    scaled.save(tmp_path / "moe")
    again = BatchedExperts.from_mixture(MixtureOfExperts.load(tmp_path / "moe"), grid_env())
    assert again.reward_scale == 0.1


def test_uint8_observation_storage_trains_exactly_as_float32_in_a_quarter_of_the_memory(
    tmp_path,
):
    kwargs = {"buffer_size": 400, "learning_starts": 50, "policy_kwargs": {"net_arch": [16]}}
    full = BatchedExperts("MlpPolicy", grid_env(), TASKS, seed=4, **kwargs)
    uint8 = {"observation_dtype": "uint8"}
    compact = BatchedExperts(
        "MlpPolicy", grid_env(), TASKS, seed=4, replay_buffer_kwargs=uint8, **kwargs
    )
    full.learn(600)  # the buffer wraps: every row was overwritten once
    compact.learn(600)
    for name in ("observations", "next_observations"):
        stored, reference = getattr(compact.replay_buffer, name), getattr(full.replay_buffer, name)
        assert stored.dtype == np.uint8 and stored.nbytes * 4 == reference.nbytes
        np.testing.assert_array_equal(stored, reference)
    sample = compact.replay_buffer.sample(8, rng=np.random.default_rng(0))
    assert sample.observations.dtype == th.float32 == sample.next_observations.dtype
    for a, b in zip(compact.q_net.stacked_parameters(), full.q_net.stacked_parameters(),
                    strict=True):  # fmt: skip
        assert th.equal(a, b)  # the same samples, so bitwise the same updates
    # a checkpoint keeps the storage; the saved experts are plain DDQN (no such argument)
    compact.save(tmp_path / "moe.zip")
    compact.save_replay_buffer(tmp_path / "buffer.pkl")
    resumed = BatchedExperts.load(tmp_path / "moe.zip", env=grid_env(seed=1), tasks=TASKS)
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    assert resumed.replay_buffer.observations.dtype == np.uint8
    resumed.learn(20, reset_num_timesteps=False)
    # the manifest records the storage: loading alone builds it again, unless overridden
    recorded = {"replay_buffer_kwargs": {"observation_dtype": "uint8"}}
    assert MixtureOfExperts.load(tmp_path / "moe.zip").trainer_kwargs == recorded
    fresh = BatchedExperts.load(tmp_path / "moe.zip", env=grid_env(seed=1))
    assert fresh.replay_buffer.observations.dtype == np.uint8
    fresh.save(tmp_path / "again.zip")
    assert MixtureOfExperts.load(tmp_path / "again.zip").trainer_kwargs == recorded
    wide = BatchedExperts.load(tmp_path / "moe.zip", env=grid_env(seed=1), replay_buffer_kwargs={})
    assert wide.replay_buffer.observations.dtype == np.float32
    with zipfile.ZipFile(tmp_path / "moe.zip") as archive:
        saved = io.BytesIO(archive.read("experts/000.zip"))
    expert = DDQN.load(saved, env=grid_env(tasks=TASKS[:1]))
    assert "observation_dtype" not in expert.replay_buffer_kwargs
    expert.learn(60)  # its own float32 buffer
    # an expert's view of the compact buffer trains on its own too (obs cast to float)
    view_expert = compact.experts[1]
    view_expert.set_env(grid_env(tasks=TASKS[1:2]))
    view_expert.learn(20, reset_num_timesteps=False)


def test_integer_observation_storage_refuses_what_it_cannot_hold_exactly():
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from reef_sb3.moe.expert_buffer import ExpertReplayBuffer

    space, actions = spaces.Box(0, 1, (3,), np.float32), spaces.Discrete(2)
    buffer = ExpertReplayBuffer(10, space, actions, device="cpu", n_experts=2,
                                observation_dtype="uint8")  # fmt: skip
    ok = np.array([[0, 1, 1], [1, 0, 0]], np.float32)
    step = (np.zeros((2, 1)), np.zeros(2), np.zeros(2), [{}, {}])
    buffer.add(ok, ok, *step)
    for bad in (0.5, np.nan, 300.0, -1.0):
        obs = ok.copy()
        obs[1, 2] = bad
        with pytest.raises(ValueError, match="observation_dtype uint8 cannot store"):
            buffer.add(ok, obs, *step)
    assert buffer.pos == 1  # nothing of a refused transition was stored
    singles = [ReplayBuffer(10, space, actions, device="cpu") for _ in range(2)]
    for single, value in zip(singles, (1.0, 0.25), strict=True):  # expert 1's is not integral
        single.add(ok[:1] * value, ok[:1], np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    with pytest.raises(ValueError, match="expert 1's observations holds 0.25"):
        buffer.fill_from(singles)
    for dtype, match in (("float16", "integer dtype"), ("no-such-type", "not a numpy dtype")):
        with pytest.raises(ValueError, match=match):
            ExpertReplayBuffer(10, space, actions, device="cpu", observation_dtype=dtype)
    plain = ExpertReplayBuffer(10, space, actions, device="cpu", observation_dtype="float32")
    assert plain.observations.dtype == np.float32  # the space's own dtype: plain storage


def test_memory_warning_counts_the_storage_dtype(monkeypatch):
    """SB3 warns when a buffer exceeds the available memory, counting float32 observations:
    an integer-storage buffer warns on its own bytes instead (no false alarm, and a real one
    with the real figure)."""
    import warnings
    from types import SimpleNamespace

    import psutil
    from gymnasium import spaces

    from reef_sb3.moe.expert_buffer import ExpertReplayBuffer

    space, actions = spaces.Box(0, 1, (100,), np.float32), spaces.Discrete(2)
    kwargs = {"device": "cpu", "n_experts": 2, "observation_dtype": "uint8"}
    small = ExpertReplayBuffer(1000, space, actions, **kwargs)
    uint8_bytes = sum(a.nbytes for a in (small.observations, small.next_observations,
                                         small.actions, small.rewards, small.dones))  # fmt: skip
    float32_bytes = uint8_bytes + 3 * (small.observations.nbytes + small.next_observations.nbytes)

    def available(n_bytes: int) -> None:
        monkeypatch.setattr(psutil, "virtual_memory", lambda: SimpleNamespace(available=n_bytes))

    available((uint8_bytes + float32_bytes) // 2)  # enough for uint8, not for float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ExpertReplayBuffer(1000, space, actions, **kwargs)
    with pytest.warns(UserWarning, match="enough memory"):
        ExpertReplayBuffer(1000, space, actions, device="cpu", n_experts=2)
    available(uint8_bytes - 1)
    with pytest.warns(UserWarning, match=f"{uint8_bytes / 1e9:.2f}GB > "):
        ExpertReplayBuffer(1000, space, actions, **kwargs)


def test_set_training_mode_sets_every_module_as_module_train_does():
    model = BatchedExperts("MlpPolicy", grid_env(), TASKS, buffer_size=100)
    policy = model.policy
    for mode in (True, False, True):
        policy.set_training_mode(mode)
        assert all(m.training is mode for m in policy.modules())
    # a network replaced later is listed again; a module with its own train() gets Module.train
    calls = []

    class Counting(th.nn.Module):
        def train(self, mode: bool = True):
            calls.append(mode)
            return super().train(mode)

    policy.extra = Counting()  # a new child of the policy: listed again, with its own train()
    policy.set_training_mode(False)
    assert calls == [False] and not policy.extra.training
    policy.set_training_mode(True)
    assert calls == [False, True] and all(m.training for m in policy.modules())
