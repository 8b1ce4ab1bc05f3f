"""reef-enjoy: rl_zoo3's enjoy flags, run lookup, per-task table, videos, one-line errors.

The run folders are real: a DDQN run trained by rl_zoo3's own ``train()`` (``logs/ddqn/
<env>_1``), a copy of it (``_2``) whose final model is edited to always move forward, and a
MoE run laid out as rl_zoo3 lays out its runs. Untrained grid agents mostly turn on the spot
(return 0 on every task), so the edited models give task-dependent returns with known values:
moving forward from the start of the fixed layout finds every blue ball (+1020) and runs
into a wall or a wrong ball on every other task (-1000). A copy of the edited run normalises
with VecNormalize statistics that divide rewards by 100.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Any
from unittest import mock

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.monitor import load_results
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import reef_sb3.zoo  # noqa: F401  (adds ddqn/moe to rl_zoo3's ALGOS)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import MultiTaskEvaluator
from reef_sb3.moe import MixtureOfExperts, train_experts
from reef_sb3.tasks import task_set
from reef_sb3.wrappers import ContextObservation
from reef_sb3.zoo.enjoy import build_parser, main, zoo_enjoy_parser
from reef_sb3.zoo.enjoy_run import run_env

ENV = "ReefGrid-Fixed-v0"
EP = "--episodes-per-task"
TRAIN = list(task_set("reef_grid/train").names)  # red, green, yellow, grey
TEST = list(task_set("reef_grid/test").names)  # blue, purple
LEFT, FORWARD = 0, 2
FORWARD_RETURNS = {"red": -1000.0, "green": -1000.0, "yellow": -1000.0, "grey": -1000.0,
                   "blue": 1020.0, "purple": -1000.0}  # fmt: skip
CONFIG = {
    "env_kwargs": {"tasks": "reef_grid/train"},
    "env_wrapper": "reef_sb3.ContextObservation",
    "learning_starts": 50,
    "n_timesteps": 300,
    "policy": "MlpPolicy",
    "policy_kwargs": "dict(net_arch=[32])",
}
ROW = re.compile(
    r"^(?P<task>\S+)\s+(?P<split>train|test)\s+(?P<mean>-?\d+\.\d+)\s+\+/-\s+(?P<std>\d+\.\d+)"
    r"\s+(?P<success>\d+\.\d)%\s+(?P<episodes>\d+)$"
)


def _force_action(model: Any, action: int) -> None:
    """Make an SB3 DQN-family model's greedy action always ``action``."""
    last = model.q_net.q_net[-1]
    with th.no_grad():
        last.weight.zero_()
        last.bias.copy_(th.nn.functional.one_hot(th.tensor(action), last.out_features).float())


def _write_run_yml(folder: Path, algo: str, config: dict[str, Any], seed: int = 0) -> None:
    """``<run>/<env>/config.yml`` and ``args.yml`` as rl_zoo3 writes them (OrderedDicts)."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "config.yml", "w") as fh:
        yaml.dump(OrderedDict(sorted(config.items())), fh)
    args = {"algo": algo, "env": ENV, "env_kwargs": None, "seed": seed, "n_timesteps": 200}
    with open(folder / "args.yml", "w") as fh:
        yaml.dump(OrderedDict(sorted(args.items())), fh)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The run folders (see the module docstring) under one ``logs`` folder."""
    root = tmp_path_factory.mktemp("enjoy")
    logs = root / "logs"
    conf = root / "conf.yml"
    conf.write_text(yaml.safe_dump({ENV: CONFIG}))
    from rl_zoo3.train import train

    argv = ["train", "--algo", "ddqn", "--env", ENV, "--gym-packages", "reef_sb3", "-f",
            str(logs), "-conf", str(conf), "--eval-freq", "-1", "--save-freq", "100",
            "--seed", "0", "--verbose", "0"]  # fmt: skip
    with mock.patch.object(sys, "argv", argv):
        train()
    ddqn_1 = logs / "ddqn" / f"{ENV}_1"
    assert (ddqn_1 / f"{ENV}.zip").is_file() and (ddqn_1 / ENV / "config.yml").is_file()

    ddqn_2 = logs / "ddqn" / f"{ENV}_2"
    shutil.copytree(ddqn_1, ddqn_2)
    model = DDQN.load(ddqn_2 / f"{ENV}.zip")
    _force_action(model, FORWARD)
    model.exploration_rate = 0.5  # what --stochastic acts with (epsilon-greedy)
    model.save(ddqn_2 / f"{ENV}.zip")

    moe_run = logs / "moe" / f"{ENV}_1"
    moe = train_experts(
        "ddqn", ENV, "reef_grid/train", steps_per_expert=200, chunk_steps=200,
        hyperparams={"learning_starts": 50, "policy_kwargs": {"net_arch": [32]}},
    )  # fmt: skip
    _force_action(moe.experts[0], FORWARD)  # red; blue and purple tie -> the first expert
    for expert in moe.experts[1:]:
        _force_action(expert, LEFT)
    moe.save(moe_run / f"{ENV}.zip")
    _write_run_yml(moe_run / ENV, "moe", CONFIG)

    # trained without the context wrapper, in a run whose config says it had one
    bare = root / "bare_run"
    bare.mkdir()
    DDQN("MlpPolicy", gym.make(ENV), buffer_size=10, seed=0).save(bare / f"{ENV}.zip")
    _write_run_yml(bare / ENV, "ddqn", CONFIG)

    # the forward model in a VecNormalize run whose statistics divide rewards by 100
    norm = root / "norm_run"
    shutil.copytree(ddqn_2, norm)
    _write_run_yml(norm / ENV, "ddqn", {**CONFIG, "normalize": True})
    stats = VecNormalize(DummyVecEnv([lambda: ContextObservation(gym.make(ENV))]),
                         clip_reward=1e9)  # fmt: skip
    stats.ret_rms.var = np.array(100.0**2 - stats.epsilon)
    stats.save(norm / ENV / "vecnormalize.pkl")
    return {"root": root, "logs": logs, "ddqn_1": ddqn_1, "ddqn_2": ddqn_2, "moe": moe_run,
            "bare": bare, "norm": norm}  # fmt: skip


def _rows(text: str) -> dict[str, dict[str, Any]]:
    rows = {}
    for line in text.splitlines():
        m = ROW.match(line.strip())
        if m:
            rows[m["task"]] = {
                "split": m["split"],
                "mean": float(m["mean"]),
                "success": float(m["success"]),
                "episodes": int(m["episodes"]),
            }
    return rows


def _evaluator_result(model: Any, n: int, seed: int = 0) -> dict[str, Any]:
    evaluator = MultiTaskEvaluator(
        ENV, "reef_grid/train", "reef_grid/test", n_eval_episodes=n, seed=seed
    )
    try:
        return evaluator.evaluate(model, 0)
    finally:
        evaluator.close()


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("reef-enjoy: error: ") and "\n" not in err, err
    return err


# --------------------------------------------------------------------------------------------
ZOO_ARGV = ["--env", ENV, "-f", "elsewhere", "--algo", "ddqn", "-n", "123", "--num-threads",
            "2", "--n-envs", "3", "--exp-id", "4", "--verbose", "0", "--no-render",
            "--deterministic", "--device", "cpu", "--load-best", "--load-checkpoint", "5",
            "--load-last-checkpoint", "--stochastic", "--norm-reward", "--seed", "6",
            "--reward-log", "rewards", "--gym-packages", "reef_sb3", "--env-kwargs",
            "max_steps:50", "--custom-objects", "--progress"]  # fmt: skip


def test_rl_zoo3_enjoy_flags_keep_their_meaning() -> None:
    ours, zoo = build_parser(), zoo_enjoy_parser()
    # every flag of rl_zoo3's enjoy, with rl_zoo3's destination, arity, type and choices
    for flag, action in zoo._option_string_actions.items():
        mine = ours._option_string_actions[flag]
        assert (mine.dest, mine.nargs, mine.type, mine.const, mine.choices) == (
            action.dest,
            action.nargs,
            action.type,
            action.const,
            action.choices,
        ), flag
        assert isinstance(mine, type(action)), flag
    assert {"ddqn", "moe", "dqn", "qrdqn"} <= set(ours._option_string_actions["--algo"].choices)

    # each flag given: parsed as rl_zoo3 parses it
    theirs, mine = vars(zoo.parse_args(ZOO_ARGV)), vars(ours.parse_args(ZOO_ARGV))
    assert {key: mine[key] for key in theirs} == theirs
    assert mine["n_timesteps"] == 123 and mine["no_render"] and mine["norm_reward"]
    assert mine["env_kwargs"] == {"max_steps": 50} and mine["custom_objects"] and mine["progress"]
    assert ours.parse_args(["--n-timesteps", "7", "-P"]).n_timesteps == 7

    # none given: rl_zoo3's defaults, but for these
    theirs, mine = vars(zoo.parse_args([])), vars(ours.parse_args([]))
    changed = {key for key in theirs if mine[key] != theirs[key]}
    assert changed == {"env", "folder", "algo", "n_timesteps", "num_threads"}
    assert (mine["folder"], mine["n_timesteps"], mine["num_threads"]) == ("logs", None, 1)
    assert mine["episodes_per_task"] is None and mine["video_format"] == "mp4"


def test_bad_flags_are_one_line_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert "--bogus" in _error(capsys, ["--bogus"])
    err = _error(capsys, ["--env-kwargs", "max_steps:fifty"])
    assert "max_steps:fifty" in err and "not a Python expression" in err
    assert "--video-format" in _error(capsys, ["--video-format", "avi"])


# --------------------------------------------------------------------------------------------
def test_latest_ddqn_run_prints_every_task(
    runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    result = main(["--algo", "ddqn", "--env", ENV, "-f", str(runs["logs"]), EP, "2"])
    out = capsys.readouterr().out
    assert Path(result["run_dir"]) == runs["ddqn_2"]  # exp-id 0: the latest run
    assert result["task_names"] == TRAIN + TEST
    assert result["task_sets"] == ["train"] * 4 + ["test"] * 2
    rows = _rows(out)
    assert list(rows) == TRAIN + TEST
    for i, name in enumerate(TRAIN + TEST):
        assert result["returns"][i].tolist() == [FORWARD_RETURNS[name]] * 2
        assert rows[name]["mean"] == FORWARD_RETURNS[name]
        assert rows[name]["split"] == result["task_sets"][i]
        assert rows[name]["episodes"] == 2
    assert rows["blue"]["success"] == 100.0 and rows["red"]["success"] == 0.0
    assert result["test"]["mean_return"] == pytest.approx(10.0)  # (1020 - 1000) / 2
    assert re.search(r"^test\s+2\s+10\.00\s", out, re.M), out
    assert re.search(r"^train\s+4\s+-1000\.00\s", out, re.M), out

    expected = _evaluator_result(DDQN.load(runs["ddqn_2"] / f"{ENV}.zip"), 2)
    np.testing.assert_array_equal(result["returns"], expected["returns"])
    np.testing.assert_array_equal(result["successes"], expected["successes"])


def test_exp_id_checkpoints_and_unchanged_rl_zoo3_model(
    runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["--algo", "ddqn", "--env", ENV, "-f", str(runs["logs"]), "--exp-id", "1"]
    result = main([*base, EP, "2"])
    assert Path(result["run_dir"]) == runs["ddqn_1"] and result["timesteps"] == 300
    expected = _evaluator_result(DDQN.load(runs["ddqn_1"] / f"{ENV}.zip"), 2)
    np.testing.assert_array_equal(result["returns"], expected["returns"])
    np.testing.assert_array_equal(result["lengths"], expected["lengths"])

    result = main([*base, "--load-checkpoint", "100", "--task", "red", EP, "1"])
    assert Path(result["model_path"]).name == "rl_model_100_steps.zip"
    assert result["timesteps"] == 100 and result["task_names"] == ["red"]
    result = main([*base, "--load-last-checkpoint", "--task", "red", EP, "1"])
    assert Path(result["model_path"]).name == "rl_model_300_steps.zip"
    capsys.readouterr()
    err = _error(capsys, [*base, "--load-best"])
    assert "best_model.zip" in err


def test_moe_run_dir_record_mp4(runs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    video_dir = runs["root"] / "videos_out"
    argv = ["--run-dir", str(runs["moe"]), EP, "2", "--task", "red", "--task", "blue",
            "--task", "green", "--record", "--video-length", "30",
            "-o", str(video_dir)]  # fmt: skip
    result = main(argv)
    out = capsys.readouterr().out
    assert result["algo"] == "moe"  # from the run's args.yml
    assert result["task_names"] == ["red", "green", "blue"]
    assert result["task_sets"] == ["train", "train", "test"]
    # red and blue go to the forward expert, green to a left-turning one
    assert result["returns"].tolist() == [[-1000.0] * 2, [0.0] * 2, [1020.0] * 2]
    assert _rows(out)["blue"]["mean"] == 1020.0

    # MP4 (H.264) through imageio, read back: a frame at each reset and step of the episodes
    # played (blue: 2 episodes of 4 steps), at most --video-length (green)
    assert set(result["videos"]) == {"red", "green", "blue"}
    frames = {}
    for name, path in result["videos"].items():
        assert Path(path) == video_dir / f"{name}-final.mp4" and str(path) in out
        frames[name] = iio.imread(path, plugin="FFMPEG")
        assert re.search(rf"{name} \({len(frames[name])} frames\)", out), out
        assert frames[name].shape[1:] == (416, 416, 3) and frames[name].dtype == np.uint8
    assert len(frames["blue"]) == 10 and len(frames["green"]) == 30
    assert not np.array_equal(frames["blue"][0], frames["blue"][3])  # the agent moves

    # recording changes nothing about the episodes; default video folder is <run>/videos
    expected = _evaluator_result(MixtureOfExperts.load(runs["moe"] / f"{ENV}.zip"), 2)
    idx = [expected["task_names"].index(n) for n in result["task_names"]]
    np.testing.assert_array_equal(result["returns"], expected["returns"][idx])
    main(["--algo", "moe", "--env", ENV, "-f", str(runs["logs"]), "--task", "purple", EP, "1",
          "--record", "--video-length", "3"])  # fmt: skip
    assert len(iio.imread(runs["moe"] / "videos" / "purple-final.mp4", plugin="FFMPEG")) == 3


def test_each_model_its_own_video_and_gif_on_request(runs: dict[str, Path], tmp_path: Path) -> None:
    base = ["--run-dir", str(runs["ddqn_1"]), "--task", "red", EP, "1", "--record",
            "--video-length", "5", "-o", str(tmp_path), "--verbose", "0"]  # fmt: skip
    final = Path(main(base)["videos"]["red"])
    assert final == tmp_path / "red-final.mp4"
    first = final.read_bytes()
    checkpoint = main([*base, "--load-checkpoint", "100"])
    last = main([*base, "--load-last-checkpoint"])
    assert checkpoint["model"] == "checkpoint-100" and last["model"] == "checkpoint-300"
    assert Path(checkpoint["videos"]["red"]) == tmp_path / "red-checkpoint-100.mp4"
    assert Path(last["videos"]["red"]) == tmp_path / "red-checkpoint-300.mp4"
    assert final.read_bytes() == first  # not overwritten by the other models' videos

    # an animated GIF on request: the forward expert's 2 episodes on blue, 5 frames each
    gif = main(["--run-dir", str(runs["moe"]), "--task", "blue", EP, "2", "--record",
                "--video-format", "gif", "-o", str(tmp_path), "--verbose", "0"])  # fmt: skip
    assert Path(gif["videos"]["blue"]) == tmp_path / "blue-final.gif"
    assert iio.imread(gif["videos"]["blue"], plugin="pillow").shape == (10, 416, 416, 3)


def test_subprocess_moe_all_tasks(runs: dict[str, Path]) -> None:
    cmd = [sys.executable, "-m", "reef_sb3.enjoy", "--algo", "moe", "--env", ENV,
           "-f", str(runs["logs"]), EP, "1"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = _rows(proc.stdout)
    moe_returns = {"red": -1000.0, "green": 0.0, "yellow": 0.0, "grey": 0.0, "blue": 1020.0,
                   "purple": -1000.0}  # fmt: skip
    assert {name: row["mean"] for name, row in rows.items()} == moe_returns
    assert [rows[n]["split"] for n in TRAIN + TEST] == ["train"] * 4 + ["test"] * 2


def test_task_sets_and_splits(runs: dict[str, Path], tmp_path: Path) -> None:
    base = ["--run-dir", str(runs["ddqn_2"]), EP, "1"]
    result = main([*base, "--tasks", "reef_grid/test"])
    assert result["task_names"] == TEST and result["task_sets"] == ["test", "test"]
    assert "train" not in result and result["test"]["mean_return"] == pytest.approx(10.0)

    custom = tmp_path / "mine.yaml"
    custom.write_text("name: mine\ntasks:\n  blue: [0, 1, 0, 0, 0, 0]\n  red: [1, 0, 0, 0, 0, 0]\n")
    result = main([*base, "--tasks", str(custom)])
    assert result["task_names"] == ["red", "blue"]  # train tasks first
    assert result["task_sets"] == ["train", "test"]  # red's context is a training context
    assert result["returns"][:, 0].tolist() == [-1000.0, 1020.0]


def test_stochastic_is_seeded(runs: dict[str, Path]) -> None:
    # the forward model with epsilon = 0.5: half the actions are random
    base = ["--run-dir", str(runs["ddqn_2"]), EP, "3", "--stochastic"]
    first, again, other = (main([*base, "--seed", s]) for s in ("4", "4", "5"))
    assert first["deterministic"] is False
    np.testing.assert_array_equal(first["lengths"], again["lengths"])
    np.testing.assert_array_equal(first["returns"], again["returns"])
    assert not np.array_equal(first["lengths"], other["lengths"])
    assert not np.all(first["lengths"] == first["lengths"][0, 0])  # not the greedy 4-5 steps


def test_n_is_a_step_budget_over_all_tasks(runs: dict[str, Path]) -> None:
    base = ["--run-dir", str(runs["ddqn_2"]), "--verbose", "0"]
    full = main([*base, EP, "4"])
    spent = np.cumsum(full["lengths"].sum(axis=0))  # env steps after each round
    assert full["n_timesteps"] is None and full["env_steps"] == spent[-1]
    for budget in (1, int(spent[0]), int(spent[0]) + 1, int(spent[2])):
        result = main([*base, "-n", str(budget)])
        rounds = int(np.searchsorted(spent, budget)) + 1  # the first to reach the budget
        assert result["n_episodes"] == rounds and result["env_steps"] == spent[rounds - 1]
        assert result["n_timesteps"] == budget and result["lengths"].shape == (6, rounds)
        np.testing.assert_array_equal(result["returns"], full["returns"][:, :rounds])
    # with --episodes-per-task too: whichever comes first
    assert main([*base, "-n", "100000", EP, "2"])["n_episodes"] == 2
    assert main([*base, "--n-timesteps", "1", EP, "3"])["n_episodes"] == 1


def test_rl_zoo3_flags_run(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--algo", "ddqn", "--env", ENV, "-f", str(runs["logs"]), "--exp-id", "2", EP, "3",
            "--no-render", "--custom-objects", "--deterministic", "--device", "cpu",
            "--num-threads", "1", "--gym-packages", "reef_sb3", "--n-envs", "2", "--verbose",
            "0", "--progress", "--reward-log", str(tmp_path)]  # fmt: skip
    result = main(argv)
    captured = capsys.readouterr()
    assert Path(result["run_dir"]) == runs["ddqn_2"] and result["deterministic"] is True
    # 2 sub-envs per task: the same seeded episodes as the evaluator plays
    expected = _evaluator_result(DDQN.load(runs["ddqn_2"] / f"{ENV}.zip"), 3)
    np.testing.assert_array_equal(result["returns"], expected["returns"])
    np.testing.assert_array_equal(result["lengths"], expected["lengths"])
    # --verbose 0: the table only; --progress: tqdm's bar on stderr
    lines = [line for line in captured.out.splitlines() if line.strip()]
    assert len(lines) == 1 + 6 + 1 + 2 and lines[0].startswith("task")
    assert "18/18" in captured.err and "episode" in captured.err
    # --reward-log: one Monitor file per task, as SB3 reads them
    assert set(result["reward_logs"]) == set(TRAIN + TEST)
    assert len(load_results(str(tmp_path))) == 6 * 3
    for i, name in enumerate(result["task_names"]):
        path = Path(result["reward_logs"][name])
        assert path == tmp_path / f"{name}-final.monitor.csv"
        rows = [line.split(",") for line in path.read_text().splitlines()[2:]]
        assert [float(r[0]) for r in rows] == result["returns"][i].tolist()
        assert [int(r[1]) for r in rows] == result["lengths"][i].tolist()


def test_deterministic_unless_stochastic(runs: dict[str, Path]) -> None:
    base = ["--run-dir", str(runs["ddqn_2"]), EP, "2", "--verbose", "0"]
    assert main(base)["deterministic"] is True
    # rl_zoo3: --stochastic wins over --deterministic
    assert main([*base, "--deterministic", "--stochastic"])["deterministic"] is False


def test_vecnormalize_run_and_norm_reward(runs: dict[str, Path], tmp_path: Path) -> None:
    base = ["--run-dir", str(runs["norm"]), EP, "1", "--verbose", "0"]
    raw = main(base)
    assert raw["returns"][:, 0].tolist() == [FORWARD_RETURNS[n] for n in TRAIN + TEST]
    scaled = main([*base, "--norm-reward"])  # the rewards divided by 100, then summed
    np.testing.assert_allclose(scaled["returns"], raw["returns"] / 100.0, rtol=1e-5)
    np.testing.assert_array_equal(scaled["lengths"], raw["lengths"])

    # a checkpoint's own statistics, where it has them
    own = runs["norm"] / "rl_model_vecnormalize_100_steps.pkl"
    shutil.copyfile(runs["norm"] / ENV / "vecnormalize.pkl", own)
    checkpoint = str(runs["norm"] / "rl_model_100_steps.zip")
    assert run_env("ddqn", checkpoint, str(runs["norm"]), ENV, None).vecnormalize == str(own)
    own.unlink()
    final = str(runs["norm"] / ENV / "vecnormalize.pkl")
    assert run_env("ddqn", checkpoint, str(runs["norm"]), ENV, None).vecnormalize == final


def test_errors_are_one_line(runs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    empty = runs["root"] / "empty_logs"
    empty.mkdir()
    err = _error(capsys, ["--algo", "ddqn", "--env", ENV, "-f", str(empty)])
    assert "no run found" in err and str(empty / "ddqn" / f"{ENV}_<N>") in err
    err = _error(capsys, ["--run-dir", str(empty / "nope")])
    assert "no run found" in err and str(empty / "nope") in err

    err = _error(capsys, ["--run-dir", str(runs["moe"]), "--task", "magenta"])
    assert "'magenta'" in err
    assert all(f"'{name}'" in err for name in TRAIN + TEST)  # the valid names

    err = _error(capsys, ["--run-dir", str(runs["moe"]), "--tasks", "reef_grid/nope"])
    assert "reef_grid/nope" in err and "reef_grid/train" in err

    err = _error(capsys, ["--run-dir", str(runs["bare"])])
    assert "(347,)" in err and "(353,)" in err and "ContextObservation" in err

    err = _error(capsys, ["--run-dir", str(runs["moe"]), "--algo", "ddqn"])
    assert "moe" in err

    for flag in ("-n", EP, "--n-envs", "--video-length"):
        err = _error(capsys, ["--run-dir", str(runs["moe"]), flag, "0"])
        assert flag in err and ">= 1" in err

    no_stats = runs["root"] / "no_stats"
    shutil.copytree(runs["norm"], no_stats)
    (no_stats / ENV / "vecnormalize.pkl").unlink()
    err = _error(capsys, ["--run-dir", str(no_stats)])
    assert str(no_stats / ENV / "vecnormalize.pkl") in err and "not found" in err
