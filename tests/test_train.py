"""``reef-train`` on rl_zoo3: run folders, TensorBoard, interruption and resume, bad input."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import reef_sb3.zoo  # noqa: F401  (registers ddqn and moe with rl_zoo3)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import load_results
from reef_sb3.moe import MixtureOfExperts

REPO = Path(__file__).resolve().parents[1]
ENV = "ReefGrid-Fixed-v0"

EXPERT = {
    "policy": "MlpPolicy",
    "policy_kwargs": "dict(net_arch=[32])",
    "env_kwargs": {"tasks": "reef_grid/train"},
    "learning_starts": 100,
    "buffer_size": 5000,
}


def evaluation(method: str, **extra) -> list:
    kwargs = {
        "env_id": ENV,
        "train_tasks": "reef_grid/train",
        "test_tasks": "reef_grid/test",
        "n_eval_episodes": 1,
        "method": method,
        **extra,
    }
    return [{"reef_sb3.MultiTaskEvalCallback": kwargs}]


def write_config(tmp_path: Path, algo: str, **changes) -> Path:
    if algo == "moe":
        config = {**EXPERT, "expert_algo": "ddqn", "n_timesteps": 320}
        config["callback"] = evaluation("moe", eval_freq=160)  # steps per expert
    else:
        config = {**EXPERT, "env_wrapper": "reef_sb3.ContextObservation", "n_timesteps": 300}
        config["callback"] = evaluation("cddqn", eval_freq=150)
    config.update(changes)
    path = tmp_path / f"{algo}.yml"
    path.write_text(yaml.safe_dump({ENV: config}))
    return path


def reef_train(
    tmp_path: Path, *args: str, wait: bool = True
) -> subprocess.CompletedProcess | subprocess.Popen:
    command = [sys.executable, "-m", "reef_sb3.train", *args]
    if wait:
        return subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    return subprocess.Popen(
        command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def scalar_tags(tb_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for event_file in tb_dir.rglob("events.out.tfevents.*"):
        accumulator = EventAccumulator(str(event_file.parent), size_guidance={"scalars": 0})
        accumulator.Reload()
        tags |= set(accumulator.Tags()["scalars"])
    return tags


TWO_WRAPPERS = [
    "reef_sb3.ContextObservation",
    {"gymnasium.wrappers.ClipReward": {"min_reward": -1000.0, "max_reward": 1000.0}},
]


@pytest.mark.parametrize(
    "vec_env, wrappers, batched",
    [("dummy", None, True), ("subproc", None, False), ("dummy", TWO_WRAPPERS, False)],
)
def test_cddqn_trains_the_grid_on_its_batched_env_unless_told_otherwise(
    tmp_path, vec_env, wrappers, batched
):
    """rl_zoo3's default DummyVecEnv of grid envs becomes the bitwise-equal ReefGridVecEnv:
    one monitor file for both sub-envs; another vec env class, or wrappers it cannot stand
    for, keep rl_zoo3's envs."""
    changes = {} if wrappers is None else {"env_wrapper": wrappers, "callback": []}
    config = write_config(tmp_path, "ddqn", **changes)
    done = reef_train(
        tmp_path, "--algo", "ddqn", "--env", ENV, "-conf", str(config), "--seed", "3",
        "--vec-env", vec_env, "-params", "n_envs:2",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "logs" / "ddqn" / f"{ENV}_1"
    monitors = sorted(p.name for p in run.glob("*.monitor.csv"))
    if batched:
        assert monitors == ["0.monitor.csv"]
        header = json.loads((run / "0.monitor.csv").read_text().splitlines()[0][1:])
        assert header["env_id"] == ENV
    else:
        assert monitors == ["0.monitor.csv", "1.monitor.csv"]
    assert sum(len(monitor_steps(run / m)) for m in monitors) >= 2  # episodes logged


@pytest.mark.parametrize("algo", ["ddqn", "moe"])
def test_reef_train_creates_the_run_folder_tensorboard_and_a_loadable_model(tmp_path, algo):
    config = write_config(tmp_path, algo)
    done = reef_train(
        tmp_path, "--algo", algo, "--env", ENV, "-conf", str(config), "-tb", "tb", "--seed", "3"
    )
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "logs" / algo / f"{ENV}_1"
    assert (run / ENV / "config.yml").is_file() and (run / ENV / "args.yml").is_file()
    results = load_results(run / "results.npz")
    assert results.returns.shape[1:] == (6, 1) and str(results.method) in ("cddqn", "moe")
    tags = scalar_tags(tmp_path / "tb")
    assert {
        "eval/train/red/mean_return",
        "eval/test/blue/success_rate",
        "eval/test/iqm_return",
    } <= tags
    if algo == "ddqn":
        model = DDQN.load(run / f"{ENV}.zip")
        assert model.num_timesteps == 300 and "train/loss" in tags
        assert model.buffer_size == 300  # the config's 5000 capped at the budget
        assert (run / "best_model.zip").is_file() and list(run.glob("rl_model_*_steps.zip"))
        assert results.timesteps.tolist() == [0, 150, 300]
    else:
        moe = MixtureOfExperts.load(run / f"{ENV}.zip")
        assert moe.n_experts == 4 and moe.steps_per_policy == 320
        assert {expert.buffer_size for expert in moe.experts} == {320}  # capped per expert
        assert all(isinstance(expert, DDQN) for expert in moe.experts)
        assert results.timesteps.tolist() == [0, 160, 320]  # the untrained mixture first
        assert (run / "best_model.zip").is_file() and list(run.glob("rl_model_*_steps.zip"))
        assert "train/loss" in tags and not (run / "replay_buffer.pkl").exists()


def test_sigterm_saves_a_checkpoint_and_resume_reaches_the_total(tmp_path):
    config = write_config(
        tmp_path, "ddqn", n_timesteps=4000, callback=evaluation("cddqn", eval_freq=1000)
    )
    process = reef_train(
        tmp_path,
        "--algo",
        "ddqn",
        "--env",
        ENV,
        "-conf",
        str(config),
        "--save-freq",
        "500",
        wait=False,
    )
    run = tmp_path / "logs" / "ddqn" / f"{ENV}_1"
    deadline = time.time() + 240
    while not list(run.glob("rl_model_1000_steps.zip")) and time.time() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGTERM, output[-3000:]
    assert not (run / f"{ENV}.zip").exists()  # not mistaken for a finished run
    interrupted = yaml.safe_load((run / "interrupted.json").read_text())
    steps = interrupted["num_timesteps"]
    assert 1000 <= steps < 4000 and interrupted["signal"] == "SIGTERM"
    assert (run / f"rl_model_replay_buffer_{steps}_steps.pkl").is_file()
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    rows_before = load_results(run / "results.npz").timesteps.tolist()

    resumed = reef_train(tmp_path, "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    model = DDQN.load(run / f"{ENV}.zip")
    assert model.num_timesteps == 4000
    model.load_replay_buffer(run / "replay_buffer.pkl")
    # The buffer continued, it did not restart (from scratch it would hold 4000 - steps). SB3
    # drops the transition of the step on which a callback stops training: one in all.
    assert model.replay_buffer.size() == 4000 - 1
    appended = {"results.npz", "0.monitor.csv", "best_model.zip"}
    for path, content in before.items():
        if path.name == f"rl_model_replay_buffer_{steps}_steps.pkl":
            assert not path.exists()  # superseded by the final buffer, deleted
        elif path.name == "interrupted.json":
            assert not path.exists()  # the run has finished
        elif path.suffix == ".json" and path.name.startswith("rl_model_"):
            # a checkpoint's manifest: only its superseded buffer is marked deleted
            old, new = json.loads(content), json.loads(path.read_text())
            assert new["num_timesteps"] == old["num_timesteps"]
            assert set(new["files"]) == set(old["files"]) and None in new["files"].values()
        elif path.name not in appended:
            assert path.read_bytes() == content, f"{path} was overwritten"
    assert (run / "0.monitor.csv").read_bytes().startswith(before[run / "0.monitor.csv"])
    rows_after = load_results(run / "results.npz").timesteps.tolist()
    assert rows_after[: len(rows_before)] == rows_before and rows_after[-1] == 4000
    # a finished run is not trained again
    again = reef_train(tmp_path, "--resume", str(run))
    assert again.returncode == 0 and "has finished" in again.stdout
    assert DDQN.load(run / f"{ENV}.zip").num_timesteps == 4000


def monitor_steps(path: Path) -> list[int]:
    """The episode lengths of an SB3 Monitor file."""
    lines = path.read_text().splitlines()[2:]  # the JSON header and the column names
    return [int(line.split(",")[1]) for line in lines]


def test_a_run_killed_after_a_checkpoint_resumes_without_counting_episodes_twice(tmp_path):
    config = write_config(
        tmp_path, "ddqn", n_timesteps=4000, callback=evaluation("cddqn", eval_freq=2000)
    )
    process = reef_train(
        tmp_path, "--algo", "ddqn", "--env", ENV, "-conf", str(config), "--save-freq", "1000",
        wait=False,
    )  # fmt: skip
    run = tmp_path / "logs" / "ddqn" / f"{ENV}_1"
    manifest, monitor = run / "rl_model_1000_steps.json", run / "0.monitor.csv"
    deadline = time.time() + 240
    while not (run / "rl_model_1000_steps.zip").exists() and time.time() < deadline:
        time.sleep(0.05)
    recorded = json.loads(manifest.read_text())["monitors"]["0.monitor.csv"]
    # episodes finished after the checkpoint, then a kill before the next one (no handler runs)
    while monitor.stat().st_size <= recorded + 40 and time.time() < deadline:
        time.sleep(0.01)
    process.kill()
    process.communicate(timeout=60)
    assert not (run / "rl_model_2000_steps.zip").exists(), "killed too late for this test"
    at_kill = monitor_steps(monitor)
    assert sum(at_kill) > 1000  # the steps the resume plays again

    resumed = reef_train(tmp_path, "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"Trimmed {monitor}" in resumed.stdout
    assert DDQN.load(run / f"{ENV}.zip").num_timesteps == 4000
    lengths = monitor_steps(monitor)
    totals = itertools.accumulate(at_kill)
    before = [n for n, total in zip(at_kill, totals, strict=True) if total <= 1000]
    assert lengths[: len(before)] == before  # the checkpoint's episodes are kept
    assert sum(lengths) <= 4000  # and none is counted twice


def test_a_run_stopped_after_its_last_checkpoint_is_finished_from_it(tmp_path):
    config = write_config(tmp_path, "ddqn")  # 300 steps
    done = reef_train(tmp_path, "--algo", "ddqn", "--env", ENV, "-conf", str(config),
                      "--save-freq", "150")  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "logs" / "ddqn" / f"{ENV}_1"
    (run / f"{ENV}.zip").unlink()  # as if killed between the last checkpoint and the save
    (run / "interrupted.json").write_text("{}")
    resumed = reef_train(tmp_path, "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "had reached its 300 steps: finished from" in resumed.stdout
    assert (run / f"{ENV}.zip").read_bytes() == (run / "rl_model_300_steps.zip").read_bytes()
    assert not (run / "interrupted.json").exists()
    assert DDQN.load(run / f"{ENV}.zip").num_timesteps == 300


def test_defaults_come_first_so_abbreviated_and_repeated_flags_win():
    from reef_sb3.zoo.train import CONFIG_DIR, with_defaults, zoo_parser

    argv = with_defaults(["--algo", "ddqn", "--num-thr", "4", "--eval-fr", "5000", "--seed", "1"])
    args = zoo_parser().parse_args([*argv, "--seed", "2"])
    assert (args.num_threads, args.eval_freq, args.seed) == (4, 5000, 2)
    assert args.conf_file == str(CONFIG_DIR / "ddqn.yml") and args.save_replay_buffer
    assert args.gym_packages == ["reef_sb3"]
    own = zoo_parser().parse_args(with_defaults(["--algo", "ddqn", "-conf", "mine.yml"]))
    assert own.conf_file == "mine.yml"  # the user's config, not the package's
    assert "-conf" not in with_defaults(["--algo", "ppo"])  # no zoo_configs/ppo.yml


def test_resume_rebuilds_every_flag_of_the_original_run():
    from reef_sb3.zoo.train import RESUME_SKIPS, args_to_argv, zoo_parser

    original = [
        "--algo", "ddqn", "--env", ENV, "--log-interval", "7", "--n-eval-envs", "3",
        "--eval-env-kwargs", "tasks:'reef_grid/test'", "--uuid", "-params", "gamma:0.9",
        "learning_rate:0.001", "--env-kwargs", "max_steps:50", "--gym-packages", "reef_sb3",
        "--num-threads", "1", "--eval-freq", "-1", "-f", "somewhere", "--seed", "3",
        "--truncate-last-trajectory", "", "-tags", "a", "b", "--save-replay-buffer",
    ]  # fmt: skip
    args = vars(zoo_parser().parse_args(original))
    again = vars(zoo_parser().parse_args(args_to_argv(args, zoo_parser())))
    assert {k: v for k, v in again.items() if k not in RESUME_SKIPS} == {
        k: v for k, v in args.items() if k not in RESUME_SKIPS
    }
    assert again["log_interval"] == 7 and again["uuid"] and not again["truncate_last_trajectory"]


def test_checkpoints_are_complete_or_skipped_and_old_buffers_go(tmp_path, capsys):
    import gymnasium as gym

    from reef_sb3.zoo.manager import ReplayCheckpointCallback, latest_checkpoint

    model = DDQN("MlpPolicy", gym.make("CartPole-v1"), learning_starts=50, buffer_size=1000)
    callback = ReplayCheckpointCallback(100, str(tmp_path))
    model.learn(300, callback=callback)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [
        "rl_model_100_steps.json",
        "rl_model_100_steps.zip",
        "rl_model_200_steps.json",
        "rl_model_200_steps.zip",
        "rl_model_300_steps.json",
        "rl_model_300_steps.zip",
        "rl_model_replay_buffer_300_steps.pkl",
    ]  # fmt: skip  (no .tmp left; only the newest buffer)
    manifest = json.loads((tmp_path / "rl_model_300_steps.json").read_text())
    buffer = tmp_path / "rl_model_replay_buffer_300_steps.pkl"
    assert manifest["files"] == {buffer.name: buffer.stat().st_size}
    assert json.loads((tmp_path / "rl_model_200_steps.json").read_text())["files"] == {
        "rl_model_replay_buffer_200_steps.pkl": None  # superseded
    }
    assert latest_checkpoint(tmp_path) == (str(tmp_path / "rl_model_300_steps.zip"), 300)
    # a buffer cut short (a crash of an older writer, a full disk): skipped, with a message
    with open(buffer, "r+b") as f:
        f.truncate(buffer.stat().st_size // 2)
    assert latest_checkpoint(tmp_path) == (str(tmp_path / "rl_model_200_steps.zip"), 200)
    assert "rl_model_replay_buffer_300_steps.pkl is truncated or damaged" in capsys.readouterr().out
    buffer.unlink()
    assert latest_checkpoint(tmp_path)[1] == 200
    assert "rl_model_replay_buffer_300_steps.pkl is missing" in capsys.readouterr().out


def test_an_interrupted_mixture_of_experts_resumes_from_its_checkpoint(tmp_path):
    config = write_config(tmp_path, "moe", n_timesteps=640)  # evaluations every 160 steps
    process = reef_train(
        tmp_path, "--algo", "moe", "--env", ENV, "-conf", str(config), "--save-freq", "160",
        wait=False,
    )  # fmt: skip
    run = tmp_path / "logs" / "moe" / f"{ENV}_1"
    deadline = time.time() + 240
    while not (run / "rl_model_160_steps.zip").exists() and time.time() < deadline:
        time.sleep(0.1)
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGTERM, output[-3000:]
    steps = yaml.safe_load((run / "interrupted.json").read_text())["num_timesteps"]
    # stopped at the end of a rollout (train_freq 4 steps per expert), before the budget
    assert 160 <= steps < 640 and steps % 4 == 0 and not (run / f"{ENV}.zip").exists()
    assert MixtureOfExperts.load(run / f"rl_model_{steps}_steps.zip").steps_per_policy == steps
    assert (run / f"rl_model_replay_buffer_{steps}_steps.pkl").is_file()

    resumed = reef_train(tmp_path, "--resume", str(run))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"Loading replay buffer {run / f'rl_model_replay_buffer_{steps}_steps.pkl'}" in (
        resumed.stdout
    )
    moe = MixtureOfExperts.load(run / f"{ENV}.zip")
    assert moe.steps_per_policy == 640 and moe.total_steps == 4 * 640
    # the counters went on from the checkpoint: an update after every rollout past
    # learning_starts (100), but for the one the signal cut short
    assert moe.experts[0]._n_updates == (640 - 100) // 4 - 1
    assert load_results(run / "results.npz").timesteps.tolist() == [0, 160, 320, 480, 640]
    assert (run / f"rl_model_{steps}_steps.zip").is_file()  # the checkpoint is kept
    # The final mixture supersedes every buffer, those from before the resume too: none is
    # left, and the checkpoints' manifests say so.
    assert not list(run.glob("rl_model_replay_buffer_*"))
    manifest = json.loads((run / f"rl_model_{steps}_steps.json").read_text())
    assert manifest["files"] == {f"rl_model_replay_buffer_{steps}_steps.pkl": None}


@pytest.mark.parametrize(
    "args, message",
    [
        (["--algo", "nope", "--env", ENV], "invalid choice: 'nope'"),
        (["--algo", "ddqn", "--env", "ReefGrid-Fixd-v0"], "not found in gym registry"),
        (
            ["--algo", "ddqn", "--env", ENV, "--env-kwargs", "tasks:'reef_grid/nope'"],
            "reef_grid/train",
        ),
        (
            ["--algo", "ddqn", "--env", ENV, "-params", "learning_rat:0.1"],
            "unknown hyperparameter(s) ['learning_rat']",
        ),
        (  # rl_zoo3 would silently train the config's budget
            ["--algo", "ddqn", "--env", ENV, "-n", "-5"],
            "-n/--n-timesteps must be a positive number of steps, got -5",
        ),
        (["--algo", "ddqn", "--env", ENV, "-n", "0"], "must be a positive number of steps, got 0"),
        (  # DDQN's own keyword (its base DQN's are accepted too) is checked by DDQN
            ["--algo", "ddqn", "--env", ENV, "-params", "reward_scale:-1"],
            "reward_scale must be a finite number > 0, got -1",
        ),
        (  # the lock-step chunks are gone: the callback's eval_freq gives the curve's points
            ["--algo", "moe", "--env", ENV, "-params", "chunk_steps:100"],
            "unknown hyperparameter(s) ['chunk_steps'] for moe",
        ),
    ],
)
def test_bad_input_stops_with_one_clear_message(tmp_path, args, message):
    config = write_config(tmp_path, "ddqn")
    done = reef_train(tmp_path, *args, "-conf", str(config))
    assert done.returncode == 2
    assert message in done.stderr
    assert "Traceback" not in done.stderr


def test_a_model_for_another_observation_size_is_refused(tmp_path):
    import gymnasium as gym

    unwrapped = DDQN("MlpPolicy", gym.make(ENV), learning_starts=10)  # no context: 347 inputs
    unwrapped.save(tmp_path / "other.zip")
    config = write_config(tmp_path, "ddqn")
    done = reef_train(
        tmp_path,
        "--algo",
        "ddqn",
        "--env",
        ENV,
        "-conf",
        str(config),
        "-i",
        str(tmp_path / "other.zip"),
    )
    assert done.returncode == 2 and "Observation spaces do not match" in done.stderr


def test_rl_zoo3s_own_train_runs_the_zoo_config(tmp_path):
    from stable_baselines3 import DQN

    command = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "dqn", "--env", "ReefAUV-v0",
        "--gym-packages", "reef_sb3", "-conf", str(REPO / "zoo_configs" / "dqn.yml"),
        "-n", "300", "--eval-freq", "-1", "--num-threads", "1", "-params", "learning_starts:100",
        "-f", str(tmp_path),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr[-3000:]
    model = DQN.load(tmp_path / "dqn" / "ReefAUV-v0_1" / "ReefAUV-v0.zip")
    assert model.observation_space.shape == (43 + 7,) and model.num_timesteps == 300
