"""Batched multi-task evaluation: per-episode seeds, batch-size independence, equivalence with
one episode at a time under SB3's ``evaluate_policy``, the eval envs of the training run."""

from __future__ import annotations

import argparse
import zlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import (
    MultiTaskEvalCallback,
    MultiTaskEvaluator,
    SingleEpisodeVecEnv,
    episode_seed,
    episode_seeds,
    play_episodes,
    wrapper_of,
)
from reef_sb3.evaluation.multitask import BATCHED_BATCH_SIZE
from reef_sb3.moe import MixtureOfExperts
from reef_sb3.tasks import Task, task_set
from reef_sb3.wrappers import ContextObservation

GRID = "ReefGrid-Random-v0"
TRAIN, TEST = "reef_grid/train", "reef_grid/test"
LEFT, RIGHT, FORWARD = 0, 1, 2


class ObsHashPolicy:
    """A deterministic policy whose action depends on the whole observation (so any change of
    layout or organism field shows in the returns), from ``h = floor(sum_i i * obs_i)``:
    ``h % n_actions``, or on the grid (``grid=True``) forward unless ``h % 5 == 0`` (then
    ``h % 2``, a turn), which ends episodes after varied numbers of steps."""

    def __init__(self, n_actions: int, grid: bool = False) -> None:
        self.n_actions, self.grid = n_actions, grid
        self.batch_sizes: list[int] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        obs = np.asarray(observation, dtype=np.float64)
        self.batch_sizes.append(obs.shape[0])
        h = np.floor(obs @ np.arange(1.0, obs.shape[1] + 1.0)).astype(np.int64)
        if self.grid:
            return np.where(h % 5 == 0, h % 2, FORWARD), None
        return h % self.n_actions, None


class FixedAction:
    """Always plays ``action``."""

    def __init__(self, action: int) -> None:
        self.action = action
        self.seen: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.seen.append(np.array(observation, copy=True))
        return np.full(len(observation), self.action), None


class Unrecorded(gym.ObservationWrapper):
    """A wrapper that does not record its constructor arguments."""

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation


def old_way(
    policy: Any,
    env_id: str,
    task: Task,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[float, bool, int]:
    """One episode as the evaluator played them before batching: SB3's ``evaluate_policy`` on a
    one-env ``DummyVecEnv`` of ``Monitor(ContextObservation(gym.make(env_id, context=c)))``,
    seeded with ``seed``. Returns ``(return, success, length)``."""
    env = gym.make(env_id, context=task.context, **(env_kwargs or {}))
    venv = DummyVecEnv([lambda: Monitor(ContextObservation(env))])
    venv.seed(seed)
    successes: list[bool] = []

    def record(locals_: dict[str, Any], _globals: dict[str, Any]) -> None:
        if locals_["done"] and "episode" in locals_["info"]:
            successes.append(bool(locals_["info"].get("is_success", False)))

    returns, lengths = evaluate_policy(
        policy, venv, n_eval_episodes=1, deterministic=True, return_episode_rewards=True,
        callback=record,
    )  # fmt: skip
    venv.close()
    return float(returns[0]), successes[0], int(lengths[0])


def old_results(evaluator: MultiTaskEvaluator, policy: Any) -> tuple[np.ndarray, ...]:
    """(returns, successes, lengths) (N, E) of :func:`old_way` for each of the evaluator's
    episodes, with the evaluator's episode seeds."""
    shape = evaluator.episode_seeds.shape
    returns, successes, lengths = np.zeros(shape), np.zeros(shape, bool), np.zeros(shape, int)
    for t, (_, task) in enumerate(evaluator.tasks):
        for e in range(shape[1]):
            seed = int(evaluator.episode_seeds[t, e])
            out = old_way(policy, evaluator.env_id, task, seed, evaluator.env_kwargs)
            returns[t, e], successes[t, e], lengths[t, e] = out
    return returns, successes, lengths


# --------------------------------------------------------------------------------------------
# Episode seeds
# --------------------------------------------------------------------------------------------
def test_episode_seeds_follow_the_documented_formula_and_the_task_name():
    expected = np.random.SeedSequence([7, zlib.crc32(b"north/red"), 3]).generate_state(1)[0]
    assert episode_seed(7, "north/red", 3) == int(expected)
    seeds = episode_seeds(7, ["a", "b", "c"], 4)
    assert seeds.shape == (3, 4) and seeds.dtype == np.int64
    assert len(set(seeds.ravel().tolist())) == 12  # every episode its own seed
    # by name, not position: adding or reordering tasks leaves the other tasks' seeds alone
    np.testing.assert_array_equal(episode_seeds(7, ["c", "x", "a"], 4)[[0, 2]], seeds[[2, 0]])
    assert not np.array_equal(episode_seeds(8, ["a"], 4), seeds[:1])
    with pytest.raises(ValueError, match="eval_seed and episode must be >= 0"):
        episode_seed(-1, "a", 0)
    with pytest.raises(ValueError, match="seed must be >= 0"):
        MultiTaskEvaluator(GRID, TRAIN, seed=-1)
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        MultiTaskEvaluator(GRID, TRAIN, batch_size=0)


def test_batches_are_rounds_of_every_task():
    evaluator = MultiTaskEvaluator(GRID, TRAIN, TEST, n_eval_episodes=5)  # 6 tasks
    assert evaluator.batched and evaluator.effective_batch_size == BATCHED_BATCH_SIZE
    single = MultiTaskEvaluator(
        GRID, TRAIN, TEST, n_eval_episodes=5, env_kwargs={"render_mode": "rgb_array"}
    )
    assert not single.batched
    assert single.effective_batch_size == 6  # single envs: one round at a time by default

    def layout(batch_size: int) -> list[list[tuple[int, int]]]:
        evaluator.batch_size = batch_size
        return [[tuple(r) for r in b.tolist()] for b in evaluator.batches()]

    for size in (1, 4, 6, 13, 30, 100):
        batches = layout(size)
        pairs = [p for b in batches for p in b]
        assert sorted(pairs) == [(t, e) for t in range(6) for e in range(5)], size
        assert max(len(b) for b in batches) <= size
    assert layout(13) == [[(t, e) for e in (0, 1) for t in range(6)]] * 1 + [
        [(t, e) for e in (2, 3) for t in range(6)],
        [(t, 4) for t in range(6)],
    ]
    assert layout(4)[:2] == [[(0, 0), (1, 0), (2, 0), (3, 0)], [(4, 0), (5, 0)]]
    # distinct task layouts (one cached vec env each) stay few
    assert len({tuple(t for t, _ in b) for b in layout(13)}) == 2
    assert len({tuple(t for t, _ in b) for b in layout(4)}) == 2


# --------------------------------------------------------------------------------------------
# Batch-size independence and equivalence with one episode at a time
# --------------------------------------------------------------------------------------------
def test_grid_results_do_not_depend_on_the_batch_size_and_match_evaluate_policy():
    policy = ObsHashPolicy(3, grid=True)
    results = {}
    for batch_size in (None, 18, 4, 1):
        evaluator = MultiTaskEvaluator(
            GRID, TRAIN, TEST, n_eval_episodes=3, seed=5, batch_size=batch_size
        )
        out = evaluator.evaluate(policy, timesteps=0)
        results[batch_size] = (out["returns"], out["successes"], out["lengths"])
        evaluator.close()
    reference = results[1]
    assert len(set(reference[2].ravel().tolist())) > 5  # episodes of varied lengths
    assert len(set(reference[0].ravel().tolist())) > 3 and reference[1].any()  # and outcomes
    for batch_size, got in results.items():
        for a, b in zip(got, reference, strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"batch_size={batch_size}")

    # the same episodes as SB3's evaluate_policy, one episode per seeded one-env DummyVecEnv
    old = old_results(evaluator, policy)
    for a, b in zip(reference, old, strict=True):
        np.testing.assert_array_equal(a, b)


def test_one_batched_predict_per_step_for_the_running_episodes():
    policy = ObsHashPolicy(3, grid=True)
    evaluator = MultiTaskEvaluator(GRID, TRAIN, TEST, n_eval_episodes=3, batch_size=18)
    lengths = evaluator.evaluate(policy, timesteps=0)["lengths"].ravel()
    # step k: one call with the episodes longer than k
    expected = [int((lengths > k).sum()) for k in range(lengths.max())]
    assert policy.batch_sizes == expected
    assert policy.batch_sizes[0] == 18 and policy.batch_sizes[-1] < 18


def test_a_mixture_of_experts_is_evaluated_batched_like_one_episode_at_a_time():
    actions = (FORWARD, LEFT, RIGHT, FORWARD)
    experts = [(task, FixedAction(a)) for task, a in zip(task_set(TRAIN), actions, strict=True)]
    moe = MixtureOfExperts(experts)
    evaluator = MultiTaskEvaluator(
        "ReefGrid-Fixed-v0", TRAIN, TEST, n_eval_episodes=2, batch_size=12
    )
    out = evaluator.evaluate(moe, timesteps=0)
    # blue (test) goes to the nearest expert, red's (forward): 2 x 10 + 1000
    assert out["test"]["tasks"]["blue"]["mean_return"] == 1020.0
    assert out["train"]["tasks"]["green"]["mean_return"] == 0.0  # turns left until truncated
    old = old_results(evaluator, moe)
    for a, b in zip((out["returns"], out["successes"], out["lengths"]), old, strict=True):
        np.testing.assert_array_equal(a, b)


def test_single_episode_vec_env_freezes_finished_sub_envs():
    task = task_set(TRAIN)[0]
    venv = SingleEpisodeVecEnv(
        [lambda: Monitor(ContextObservation(gym.make("ReefGrid-Fixed-v0", context=task.context)))]
        * 2
    )
    venv.seed(0)
    obs = venv.reset()
    # sub-env 0 runs forward into a wrong ball (step 5); sub-env 1 turns left (100 steps)
    for step in range(1, 8):
        obs, rewards, dones, infos = venv.step(np.array([FORWARD, LEFT]))
        if step == 5:
            assert dones[0] and infos[0]["episode"]["l"] == 5 and rewards[0] == -1000.0
            terminal = obs[0].copy()
        if step > 5:
            assert dones[0] and rewards[0] == 0.0 and infos[0] == {}
            np.testing.assert_array_equal(obs[0], terminal)
    assert not dones[1]
    assert venv.envs[0].get_total_steps() == 5 and venv.envs[1].get_total_steps() == 7
    venv.reset()  # a reset starts every sub-env again
    _, _, dones, _ = venv.step(np.array([FORWARD, LEFT]))
    assert not dones.any() and venv.envs[0].get_total_steps() == 6


def test_play_episodes_rejects_recurrent_policies_and_wrong_action_counts():
    task = task_set(TRAIN)[0]
    venv = SingleEpisodeVecEnv(
        [lambda: Monitor(ContextObservation(gym.make("ReefGrid-Fixed-v0", context=task.context)))]
        * 2
    )

    class Recurrent(FixedAction):
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            return super().predict(observation)[0], (np.zeros((1, 2, 4)),)

    class OneAction(FixedAction):
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            return np.array([LEFT]), None

    with pytest.raises(TypeError, match="recurrent state"):
        play_episodes(Recurrent(LEFT), venv, [0, 1])
    with pytest.raises(ValueError, match=r"shape \(1,\) for 2 observations"):
        play_episodes(OneAction(LEFT), venv, [0, 1])


# --------------------------------------------------------------------------------------------
# The eval envs of the training run
# --------------------------------------------------------------------------------------------
def test_use_training_env_takes_the_training_settings_and_rejects_disagreeing_ones():
    evaluator = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, env_kwargs={"render_mode": None})
    evaluator.use_training_env(
        {"tasks": TRAIN, "max_steps": 7}, ContextObservation, {"hide_context": True},
        given=("env_kwargs",),
    )  # fmt: skip
    assert evaluator.env_kwargs == {"max_steps": 7, "render_mode": None}
    assert evaluator.wrapper is ContextObservation
    assert evaluator.wrapper_kwargs == {"hide_context": True}

    bad = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, env_kwargs={"max_steps": 50})
    with pytest.raises(
        ValueError, match=r"env_kwargs\['max_steps'\] = 50 but the training env has 7"
    ):
        bad.use_training_env({"max_steps": 7}, ContextObservation, {})
    shown = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, wrapper_kwargs={"hide_context": False})
    with pytest.raises(ValueError, match=r"wrapper_kwargs\['hide_context'\] = False"):
        shown.use_training_env({}, ContextObservation, {"hide_context": True})
    bare = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN)
    with pytest.raises(
        ValueError, match="wrapper .*ContextObservation.* but the training env has None"
    ):
        bare.use_training_env({}, None, {})
    # not given: the training env's bare observations
    bare.use_training_env({}, None, {}, given=())
    assert bare.wrapper is None
    assert bare.make_env(bare.tasks[0][1]).observation_space.shape == (347,)

    # rl_zoo3's env_wrapper is a function: read back as the class and its kwargs
    def zoo_wrapper(env: gym.Env) -> gym.Env:
        return ContextObservation(env, hide_context=True)

    assert wrapper_of("ReefGrid-Fixed-v0", {"tasks": TRAIN}, zoo_wrapper) == (
        ContextObservation, {"as_dict": False, "hide_context": True},
    )  # fmt: skip
    assert wrapper_of("ReefGrid-Fixed-v0", {}, None) == (None, {})
    with pytest.raises(TypeError, match="does not record its constructor arguments"):
        wrapper_of("ReefGrid-Fixed-v0", {}, Unrecorded)
    callback = MultiTaskEvalCallback(env_id="ReefGrid-Fixed-v0", train_tasks=TRAIN)
    with pytest.raises(ValueError, match="evaluates ReefGrid-Fixed-v0 but the training env is"):
        callback.use_training_env("ReefGrid-Random-v0", {}, ContextObservation)


def write_run_config(tmp_path, callback: dict[str, Any]) -> str:
    env = "ReefGrid-Fixed-v0"
    config = {
        env: {
            "n_timesteps": 100,
            "policy": "MlpPolicy",
            "policy_kwargs": "dict(net_arch=[8])",
            "env_wrapper": [{"reef_sb3.ContextObservation": {"hide_context": True}}],
            "env_kwargs": {"tasks": TRAIN, "max_steps": 7},
            "learning_starts": 10,
            "buffer_size": 100,
            "callback": [{"reef_sb3.MultiTaskEvalCallback": callback}],
        }
    }
    path = tmp_path / "ddqn.yml"
    path.write_text(yaml.safe_dump(config))
    return str(path)


def test_reef_train_evaluates_with_the_training_wrapper_and_env_kwargs(tmp_path):
    from reef_sb3.zoo.manager import ReefExperimentManager

    callback_kwargs = {"env_id": "ReefGrid-Fixed-v0", "train_tasks": TRAIN, "test_tasks": TEST}
    config = write_run_config(tmp_path, {**callback_kwargs, "n_eval_episodes": 2})
    manager = ReefExperimentManager(
        argparse.Namespace(), "ddqn", "ReefGrid-Fixed-v0", str(tmp_path / "logs"),
        config=config, eval_freq=-1, verbose=0,
    )  # fmt: skip
    manager.setup_experiment()
    (callback,) = [c for c in manager.callbacks if isinstance(c, MultiTaskEvalCallback)]
    policy = FixedAction(LEFT)  # turning never ends an episode: truncated at max_steps
    result = callback.evaluator.evaluate(policy, timesteps=0)
    np.testing.assert_array_equal(result["lengths"], np.full((6, 2), 7))
    seen = np.concatenate(policy.seen)
    assert seen.shape == (7 * 2 * 6, 353) and not seen[:, -6:].any()  # contexts hidden

    # a callback setting that contradicts the training run stops reef-train with a message
    config = write_run_config(tmp_path, {**callback_kwargs, "env_kwargs": {"max_steps": 100}})
    manager = ReefExperimentManager(
        argparse.Namespace(), "ddqn", "ReefGrid-Fixed-v0", str(tmp_path / "logs2"),
        config=config, eval_freq=-1, verbose=0,
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"env_kwargs\['max_steps'\] = 100 but the training"):
        manager.setup_experiment()


# --------------------------------------------------------------------------------------------
# The callback with an algorithm-like trainer (steps per policy, several envs)
# --------------------------------------------------------------------------------------------
class PerPolicyTrainer:
    """Stands for a mixture-of-experts trainer: ``num_timesteps`` counts steps per policy while
    ``n_envs`` experts step together; it has ``predict``, ``logger``, ``save``, ``get_env``."""

    n_envs = 4

    def __init__(self) -> None:
        self.num_timesteps = 0
        self.logger = Logger(None, [])
        self.saved: list[str] = []

    def get_env(self) -> None:
        return None

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full(len(observation), LEFT), None

    def save(self, path: str) -> None:
        self.saved.append(str(path))

    def learn(self, total_timesteps: int, callback: MultiTaskEvalCallback) -> None:
        callback.init_callback(self)  # type: ignore[arg-type]
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            self.num_timesteps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                break
        callback.on_training_end()


def test_callback_evaluates_an_algorithm_like_trainer_at_its_steps_per_policy(tmp_path):
    callback = MultiTaskEvalCallback(
        eval_freq=10, verbose=0, env_id="ReefGrid-Fixed-v0", train_tasks=TRAIN,
        n_eval_episodes=1, env_kwargs={"max_steps": 3}, best_model_save_path=str(tmp_path),
    )  # fmt: skip
    trainer = PerPolicyTrainer()
    trainer.learn(35, callback)
    assert callback.evaluator.results.timesteps.tolist() == [0, 10, 20, 30]
    assert trainer.saved == [str(tmp_path / "best_model")]  # the first evaluation is the best


# --------------------------------------------------------------------------------------------
# ReefAUV-v0: the batched vec env
# --------------------------------------------------------------------------------------------
AUV_TASKS = {
    "north/red": [0.0, 0.5, 0.0, 1, 0, 0, 0],
    "east/blue": [0.5, 0.0, 0.0, 0, 1, 0, 0],
    "none/all": [0.0, 0.0, 0.0, 1, 1, 1, 1],
}


def test_auv_batched_results_match_one_at_a_time_and_evaluate_policy():
    env = ContextObservation(gym.make("ReefAUV-v0", tasks="reef_auv/train"))
    model = DDQN("MlpPolicy", env, policy_kwargs={"net_arch": [32]}, buffer_size=1, seed=3)
    env.close()
    kwargs = {"n_eval_episodes": 2, "env_kwargs": {"max_steps": 25}, "seed": 11}
    batched = MultiTaskEvaluator("ReefAUV-v0", AUV_TASKS, **kwargs)
    assert batched.batched and [len(b) for b in batched.batches()] == [6]  # one world
    single = MultiTaskEvaluator("ReefAUV-v0", AUV_TASKS, batch_size=1, **kwargs)
    for policy in (model, ObsHashPolicy(5)):
        a = batched.evaluate(policy, timesteps=len(batched.results.timesteps))
        b = single.evaluate(policy, timesteps=len(single.results.timesteps))
        for key in ("returns", "successes", "lengths"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        # and the same as evaluate_policy, episode by episode (ExactVecMonitor sums as Monitor)
        old = old_results(batched, policy)
        for got, expected in zip((a["returns"], a["successes"], a["lengths"]), old, strict=True):
            np.testing.assert_array_equal(got, expected)
    assert len(set(a["lengths"].ravel().tolist())) > 1
    batched.close()
    single.close()
