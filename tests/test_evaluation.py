"""Multi-task evaluation: known returns per task, seeding, IQM, results files, callback + TB."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.logger import KVWriter, Logger

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import (
    EPISODE_SEEDING,
    FORMAT_VERSION,
    LEGACY_EPISODE_SEEDING,
    MultiTaskEvalCallback,
    MultiTaskEvaluator,
    ResultsWriter,
    episode_seeds,
    iqm,
    load_results,
    tag_name,
)
from reef_sb3.tasks import Task, TaskSet, task_set
from reef_sb3.wrappers import ContextObservation

LEFT, FORWARD = 0, 2
TRAIN, TEST = "reef_grid/train", "reef_grid/test"


class FixedAction:
    """A policy with SB3's ``predict`` signature that always plays ``action``."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        return np.full(len(observation), self.action), None


class RecordingPolicy(FixedAction):
    """Turns left forever and keeps every observation it is shown."""

    def __init__(self) -> None:
        super().__init__(LEFT)
        self.seen: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.seen.append(np.array(observation, copy=True))
        return super().predict(observation, state, episode_start, deterministic)


class CaptureFormat(KVWriter):
    """An SB3 logger output that keeps what was written: [(values, excluded, step)]."""

    def __init__(self) -> None:
        self.dumps: list[tuple[dict[str, Any], dict[str, Any], int]] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append((dict(key_values), dict(key_excluded), step))


# --------------------------------------------------------------------------------------------
# IQM
# --------------------------------------------------------------------------------------------
def test_iqm_is_the_interquartile_mean_not_the_mean():
    scores = np.array([[0.0, 1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 1000.0]])
    # 8 values: drop int(0.25 * 8) = 2 at each end of [0 1 2 3 4 5 6 1000] -> mean(2, 3, 4, 5)
    assert iqm(scores) == pytest.approx(3.5)
    assert scores.mean() == pytest.approx(127.625)
    assert iqm([7.0]) == 7.0
    assert np.isnan(iqm([]))


# --------------------------------------------------------------------------------------------
# The evaluator
# --------------------------------------------------------------------------------------------
def test_fixed_action_policies_give_the_known_return_of_each_task():
    evaluator = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, TEST, n_eval_episodes=3)
    assert evaluator.task_names == ["red", "green", "yellow", "grey", "blue", "purple"]
    assert evaluator.task_splits == ["train"] * 4 + ["test"] * 2

    # Forward from the start (6, 6) facing up: step 2 ends at (6, 4) next to the blue balls
    # (5, 4), (7, 4); step 4 ends at (6, 2) next to (5, 2), (7, 2), (6, 1); step 5 would run
    # into the blue ball (6, 1). So blue: 2 x 10, then the last three found: +1000, in 4
    # steps; every other colour: -1000 (a wrong organism) on step 5.
    result = evaluator.evaluate(FixedAction(FORWARD), timesteps=0)
    for name in ("red", "green", "yellow", "grey"):
        stats = result["train"]["tasks"][name]
        assert stats == {
            "mean_return": -1000.0,
            "std_return": 0.0,
            "success_rate": 0.0,
            "mean_length": 5.0,
        }
    assert result["test"]["tasks"]["blue"] == {
        "mean_return": 1020.0,
        "std_return": 0.0,
        "success_rate": 1.0,
        "mean_length": 4.0,
    }
    assert result["test"]["tasks"]["purple"]["mean_return"] == -1000.0
    np.testing.assert_array_equal(result["returns"][4], [1020.0] * 3)
    np.testing.assert_array_equal(result["successes"][4], [True] * 3)
    assert result["train"]["iqm_return"] == -1000.0
    # test: [-1000 x 3, 1020 x 3] -> drop one at each end -> mean of 2 x -1000 and 2 x 1020
    assert result["test"]["iqm_return"] == pytest.approx(10.0)
    assert result["test"]["success_rate"] == pytest.approx(0.5)

    # Turning forever never collides and never finds anything: truncated at 100 steps.
    result = evaluator.evaluate(FixedAction(LEFT), timesteps=1)
    np.testing.assert_array_equal(result["returns"], np.zeros((6, 3)))
    np.testing.assert_array_equal(result["lengths"], np.full((6, 3), 100))
    assert not result["successes"].any()
    assert evaluator.results.timesteps.tolist() == [0, 1]
    evaluator.close()


def test_logger_keys_per_task_and_per_split():
    blue, purple = task_set(TEST)
    named = TaskSet("named", [Task("deep/blue", blue.context), Task("deep/purple", purple.context)])
    evaluator = MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, named, n_eval_episodes=2)
    capture = CaptureFormat()
    result = evaluator.evaluate(FixedAction(FORWARD), timesteps=123, logger=Logger(None, [capture]))

    (values, excluded, step), *rest = capture.dumps
    assert not rest and step == 123
    assert tag_name("deep/blue") == "deep-blue"
    expected = {f"eval/{s}/{k}" for s in ("train", "test") for k in ("iqm_return", "mean_return")}
    expected |= {f"eval/{s}/success_rate" for s in ("train", "test")}
    for split, names in (
        ("train", ["red", "green", "yellow", "grey"]),
        ("test", ["deep-blue", "deep-purple"]),
    ):
        expected |= {
            f"eval/{split}/{n}/{k}" for n in names for k in ("mean_return", "success_rate")
        }
    assert set(values) == expected
    assert values["eval/test/deep-blue/mean_return"] == 1020.0
    assert values["eval/test/deep-purple/success_rate"] == 0.0
    assert values["eval/test/iqm_return"] == result["test"]["iqm_return"]
    # the per-task keys stay out of the console table, the aggregates do not
    assert "stdout" in excluded["eval/train/red/mean_return"]
    assert "stdout" not in excluded["eval/train/iqm_return"]


def test_same_seed_gives_the_same_episodes_every_call():
    def observations(evaluator: MultiTaskEvaluator) -> np.ndarray:
        """(tasks, episodes, steps, obs) observations of an evaluation that turns left: by
        default one round (episode e of every task) at a time, 100 steps each."""
        policy = RecordingPolicy()
        last = evaluator.last_timestep
        evaluator.evaluate(policy, timesteps=0 if last is None else last + 1)
        seen = np.stack(policy.seen)  # (rounds * 100, tasks, obs)
        return seen.reshape(2, 100, 2, -1).transpose(2, 0, 1, 3)

    kwargs = {"n_eval_episodes": 2}
    first = MultiTaskEvaluator("ReefGrid-Random-v0", TEST, seed=3, **kwargs)
    a = observations(first)
    b = observations(MultiTaskEvaluator("ReefGrid-Random-v0", TEST, seed=3, **kwargs))
    np.testing.assert_array_equal(a, b)
    # every evaluation plays the same episodes again
    np.testing.assert_array_equal(a, observations(first))
    c = observations(MultiTaskEvaluator("ReefGrid-Random-v0", TEST, seed=4, **kwargs))
    assert a.shape == c.shape == (2, 2, 100, 353)
    assert not np.array_equal(a, c)
    # the two episodes of one task are different random layouts, and so are two tasks' first
    # episodes (each (task, episode) has its own seed)
    assert not np.array_equal(a[0, 0, :, :-6], a[0, 1, :, :-6])
    assert not np.array_equal(a[0, 0, :, :-6], a[1, 0, :, :-6])
    # the seeds are the documented ones, and tasks with these names get them in any set
    np.testing.assert_array_equal(first.episode_seeds, episode_seeds(3, ["blue", "purple"], 2))


def test_evaluator_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="must not set 'tasks'"):
        MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, env_kwargs={"tasks": TRAIN})
    with pytest.raises(ValueError, match="unknown task set .reef_grid/nope. for train_tasks"):
        MultiTaskEvaluator("ReefGrid-Fixed-v0", "reef_grid/nope")
    clash = [Task("a/b", [1, 0, 0, 0, 0, 0]), Task("a-b", [0, 0, 1, 0, 0, 0])]
    with pytest.raises(ValueError, match="collide"):
        MultiTaskEvaluator("ReefGrid-Fixed-v0", clash)
    path = tmp_path / "results.npz"
    path.write_bytes(b"earlier run")
    with pytest.raises(FileExistsError, match="resume=True"):
        MultiTaskEvaluator("ReefGrid-Fixed-v0", TRAIN, results_path=path)
    assert path.read_bytes() == b"earlier run"


# --------------------------------------------------------------------------------------------
# Results files
# --------------------------------------------------------------------------------------------
NAMES = ["red", "green", "blue"]
SETS = ["train", "train", "test"]
CONTEXTS = np.eye(3, 6, dtype=np.float32)


def make_writer(path, **kwargs) -> ResultsWriter:
    args: dict[str, Any] = {
        "task_names": NAMES,
        "task_sets": SETS,
        "contexts": CONTEXTS,
        "n_episodes": 2,
        "seed": 7,
        "method": "cddqn",
        "env_id": "ReefGrid-Fixed-v0",
    }
    args.update(kwargs)
    return ResultsWriter(path, **args)


def row(value: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    returns = np.full((3, 2), value)
    returns[2, 1] = -value
    return returns, returns > 0, np.full((3, 2), 10)


def test_results_file_format_and_helpers(tmp_path):
    path = tmp_path / "run" / "results.npz"
    writer = make_writer(path)
    writer.append(0, *row(1.0))
    writer.append(50, *row(2.0))

    with np.load(path) as raw:  # no pickle needed
        assert set(raw.files) == {
            "format_version", "timesteps", "returns", "successes", "lengths", "wall_time",
            "task_names", "task_sets", "contexts", "seed", "eval_seed", "episode_seeding",
            "method", "env_id",
        }  # fmt: skip
        assert raw["returns"].dtype == np.float64 and raw["successes"].dtype == bool
        assert str(raw["episode_seeding"]) == EPISODE_SEEDING
    res = load_results(path)
    assert res.format_version == FORMAT_VERSION == 2
    assert res.episode_seeding == EPISODE_SEEDING
    assert (res.n_evals, res.n_tasks, res.n_episodes) == (2, 3, 2)
    assert res.timesteps.tolist() == [0, 50]
    assert res.task_names.tolist() == NAMES and res.task_sets.tolist() == SETS
    assert res.splits == ("train", "test")
    assert (res.seed, res.method, res.env_id) == (7, "cddqn", "ReefGrid-Fixed-v0")
    np.testing.assert_array_equal(res.contexts, CONTEXTS)
    assert res.scores("train").shape == (2, 2, 2)
    assert res.scores("test").shape == (2, 1, 2)
    assert res.names("test") == ["blue"]
    np.testing.assert_array_equal(res.task_means("test"), [[0.0], [0.0]])
    np.testing.assert_array_equal(res.task_means("train", "successes"), np.ones((2, 2)))
    np.testing.assert_allclose(res.iqm("train"), [1.0, 2.0])
    with pytest.raises(KeyError, match="splits"):
        res.scores("valid")
    assert sorted(os.listdir(path.parent)) == ["results.npz"]  # no temporary files left


def test_appending_keeps_earlier_rows_and_checks_the_setup(tmp_path):
    path = tmp_path / "results.npz"
    writer = make_writer(path)
    writer.append(0, *row(1.0))
    writer.append(100, *row(2.0))

    with pytest.raises(FileExistsError, match="already exists"):
        make_writer(path)
    resumed = make_writer(path, resume=True)
    assert resumed.last_timestep == 100
    resumed.append(200, *row(3.0))
    res = load_results(path)
    assert res.timesteps.tolist() == [0, 100, 200]
    np.testing.assert_array_equal(res.returns[:, 0, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(res.returns[1], row(2.0)[0])

    with pytest.raises(ValueError, match="task_names"):
        make_writer(path, resume=True, task_names=["red", "green", "purple"])
    with pytest.raises(ValueError, match="n_episodes 2 != 3"):
        make_writer(path, resume=True, n_episodes=3)
    with pytest.raises(ValueError, match="seed"):
        make_writer(path, resume=True, seed=8)
    with pytest.raises(ValueError, match=r"\(n_tasks, n_episodes\) = \(3, 2\)"):
        resumed.append(300, np.zeros((2, 2)), np.zeros((2, 2), bool), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="must increase"):
        resumed.append(200, *row(4.0))
    assert load_results(path).n_evals == 3  # the failed appends wrote nothing

    with pytest.raises(ValueError, match="episode_seeding"):
        make_writer(path, resume=True, episode_seeding=LEGACY_EPISODE_SEEDING)

    replaced = make_writer(path, overwrite=True)
    assert load_results(path).n_evals == 3  # replaced only at the first append
    replaced.append(5, *row(9.0))
    assert load_results(path).timesteps.tolist() == [5]


def test_format_1_files_load_and_refuse_to_be_resumed(tmp_path):
    path = tmp_path / "results.npz"
    make_writer(path).append(0, *row(1.0))
    with np.load(path) as raw:  # a format 1 file: no episode_seeding key
        arrays = {k: raw[k] for k in raw.files if k != "episode_seeding"}
    arrays["format_version"] = np.asarray(1)
    np.savez(path, **arrays)
    old = load_results(path)
    assert (old.format_version, old.episode_seeding) == (1, LEGACY_EPISODE_SEEDING)
    np.testing.assert_array_equal(old.returns[0], row(1.0)[0])
    # its episodes were seeded another way: appending today's would mix two protocols
    with pytest.raises(ValueError, match="episode_seeding"):
        make_writer(path, resume=True)


# --------------------------------------------------------------------------------------------
# The callback during learn(), with TensorBoard
# --------------------------------------------------------------------------------------------
def test_callback_writes_results_file_and_tensorboard_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    env = ContextObservation(gym.make("ReefGrid-Fixed-v0", tasks=TRAIN))
    model = DDQN(
        "MlpPolicy",
        env,
        learning_starts=100,
        buffer_size=1_000,
        batch_size=32,
        policy_kwargs={"net_arch": [32]},
        tensorboard_log=str(tmp_path / "tb"),
        seed=0,
    )
    results_path = tmp_path / "results.npz"
    callback = MultiTaskEvalCallback(
        eval_freq=100,
        best_model_save_path=str(tmp_path / "best"),
        verbose=0,
        env_id="ReefGrid-Fixed-v0",
        train_tasks=TRAIN,
        test_tasks=TEST,
        n_eval_episodes=2,
        results_path=results_path,
        method="cddqn",
        run_seed=0,
    )
    model.learn(300, callback=callback)

    res = load_results(results_path)
    assert res.timesteps.tolist() == [0, 100, 200, 300]  # at start, then every 100 calls
    assert res.returns.shape == res.successes.shape == res.lengths.shape == (4, 6, 2)
    assert res.names("train") == ["red", "green", "yellow", "grey"]
    assert res.names("test") == ["blue", "purple"]
    assert res.contexts.shape == (6, 6)
    assert (res.method, res.env_id, res.seed) == ("cddqn", "ReefGrid-Fixed-v0", 0)
    assert (tmp_path / "best" / "best_model.zip").is_file()

    # the evaluator's per-task means are the file's
    last = callback.last_result
    for split in ("train", "test"):
        means = [last[split]["tasks"][n]["mean_return"] for n in res.names(split)]
        np.testing.assert_allclose(means, res.task_means(split)[-1])
        assert last[split]["iqm_return"] == pytest.approx(res.iqm(split)[-1])

    (event_dir,) = {p.parent for p in (tmp_path / "tb").rglob("events.out.tfevents.*")}
    acc = EventAccumulator(str(event_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])

    def scalars(tag: str) -> tuple[list[int], np.ndarray]:
        assert tag in tags, f"{tag} not in {sorted(tags)}"
        events = acc.Scalars(tag)
        return [e.step for e in events], np.array([e.value for e in events])

    for split in ("train", "test"):
        task_means = res.task_means(split)
        success = res.task_means(split, "successes")
        for k, name in enumerate(res.names(split)):
            steps, values = scalars(f"eval/{split}/{name}/mean_return")
            assert steps == res.timesteps.tolist()
            np.testing.assert_allclose(values, task_means[:, k], rtol=1e-6)
            steps, values = scalars(f"eval/{split}/{name}/success_rate")
            assert steps == res.timesteps.tolist()
            np.testing.assert_allclose(values, success[:, k], rtol=1e-6)
        steps, values = scalars(f"eval/{split}/iqm_return")
        assert steps == res.timesteps.tolist()
        np.testing.assert_allclose(values, res.iqm(split), rtol=1e-6)
