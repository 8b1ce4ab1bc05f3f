"""Bad input, tried as a hostile user would: every case stops with one clear message naming
the problem (the API raises; the ``reef-*`` commands print one line and exit with status 2).

One table per surface: the Python API, ``reef-train``, ``reef-experiment``. The AUV envs'
own cases are in ``tests/test_reef_auv_env.py``, the loaders' in ``tests/test_security.py``.
"""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium.error import ResetNeeded

from reef_sb3 import DDQN, ContextObservation
from reef_sb3.envs.reef_grid import ReefGridEnv
from reef_sb3.evaluation import MultiTaskEvalCallback, MultiTaskEvaluator, load_results
from reef_sb3.experiments import make_plan, run_plan
from reef_sb3.moe import MixtureOfExperts
from reef_sb3.tasks import CurrentSampler, Task, TaskSet, task_set

GRID = "ReefGrid-Fixed-v0"
RED = [1, 0, 0, 0, 0, 0]


def grid_after_reset() -> ReefGridEnv:
    env = ReefGridEnv()
    env.reset(seed=0)
    return env


def ddqn(**kwargs):
    return DDQN("MlpPolicy", "CartPole-v1", **kwargs)


def write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# (id, call(tmp_path), exception type, message regex)
API_CASES = [
    # task sets and contexts
    ("unknown task set", lambda t: task_set("reef_grid/nope"), ValueError,
     r"unknown task set 'reef_grid/nope'; valid names: \['reef_auv/"),
    ("empty task name", lambda t: Task("", RED), ValueError, "non-empty string"),
    ("NaN in a task", lambda t: Task("a", [np.nan, 0, 0, 0, 0, 1]), ValueError,
     "task 'a' has non-finite entries at indices \\[0\\]"),
    ("empty task set", lambda t: TaskSet("x", []), ValueError, "task set 'x' is empty"),
    ("duplicate task names", lambda t: TaskSet("x", [Task("a", RED), Task("a", RED)]),
     ValueError, r"duplicate task names: \['a'\]"),
    ("mixed context lengths", lambda t: TaskSet("x", [Task("a", RED), Task("b", [1, 0])]),
     ValueError, "mixes context lengths"),
    ("negative current", lambda t: CurrentSampler(magnitude=-1), ValueError, ">= 0 m/s"),
    ("NaN current", lambda t: CurrentSampler(magnitude=float("nan")), ValueError, "finite"),
    # the AUV env's contexts (its other cases: tests/test_reef_auv_env.py)
    ("AUV context too short", lambda t: gym.make("ReefAUV-v0", context=(0, 0, 0, 1)),
     ValueError, "length 4, expected length 7"),
    ("AUV context NaN", lambda t: gym.make("ReefAUV-v0", context=(np.nan, 0, 0, 1, 0, 0, 0)),
     ValueError, "non-finite entries at indices \\[0\\]"),
    ("AUV no organism of interest", lambda t: gym.make("ReefAUV-v0", context=(0,) * 7),
     ValueError, "no organism type of interest"),
    ("AUV vertical current", lambda t: gym.make("ReefAUV-v0", context=(0, 0, 2, 1, 0, 0, 0)),
     ValueError, "c_z = 2 m/s exceeds"),
    ("AUV unknown task set", lambda t: gym.make("ReefAUV-v0", tasks="reef_auv/nope"),
     ValueError, "unknown task set 'reef_auv/nope'"),
    ("AUV given grid tasks", lambda t: gym.make("ReefAUV-v0", tasks="reef_grid/train"),
     ValueError, "context of length 6, but the env expects length 7"),
    # the grid env
    ("grid given AUV tasks", lambda t: gym.make(GRID, tasks="reef_auv/train"), ValueError,
     "context of length 7, but the env expects length 6"),
    ("grid context too short", lambda t: ReefGridEnv(context=[1, 0]), ValueError,
     "length 2, expected length 6"),
    ("grid unknown colour", lambda t: ReefGridEnv(context="pink"), ValueError,
     "unknown colour"),
    ("grid no colour of interest", lambda t: ReefGridEnv(context=[0] * 6), ValueError,
     "no colour of interest"),
    ("grid unknown layout", lambda t: ReefGridEnv(layout="maze"), ValueError, "layout"),
    ("grid step before reset", lambda t: ReefGridEnv().step(0), ResetNeeded,
     r"step\(\) called before reset\(\)"),
    ("grid bool action", lambda t: grid_after_reset().step(True), ValueError,
     r"a bool is not an action; ReefGrid takes an integer in \[0, 3\) \(0 left, 1 right"),
    ("grid float action", lambda t: grid_after_reset().step(2.5), ValueError,
     r"invalid action 2.5: not an integer \(float\)"),
    ("grid numpy float action", lambda t: grid_after_reset().step(np.float32(1.9)), ValueError,
     r"not an integer \(float32\)"),
    ("grid string action", lambda t: grid_after_reset().step("2"), ValueError,
     r"invalid action '2': not an integer \(str\)"),
    ("grid action out of range", lambda t: grid_after_reset().step(3), ValueError,
     r"invalid action 3: out of range; ReefGrid takes .*2 forward"),
    ("grid unknown reset option", lambda t: ReefGridEnv().reset(options={"contxt": RED}),
     ValueError, r"unknown reset option\(s\) \['contxt'\]"),
    # DDQN: values SB3's DQN would take silently
    ("reward_scale 0", lambda t: ddqn(reward_scale=0), ValueError,
     "reward_scale must be a finite number > 0, got 0"),
    ("buffer_size -10", lambda t: ddqn(buffer_size=-10), ValueError,
     "buffer_size must be >= 1, got -10"),
    ("buffer_size 0", lambda t: ddqn(buffer_size=0), ValueError, "buffer_size must be >= 1"),
    ("gamma 2", lambda t: ddqn(gamma=2), ValueError, r"gamma must be in \[0, 1\], got 2"),
    ("n_steps 0", lambda t: ddqn(n_steps=0), ValueError, "n_steps must be >= 1, got 0"),
    ("batch_size 0", lambda t: ddqn(batch_size=0), ValueError, "batch_size must be >= 1"),
    ("target_update_interval 0", lambda t: ddqn(target_update_interval=0), ValueError,
     "target_update_interval must be >= 1"),
    ("final epsilon 1.5", lambda t: ddqn(exploration_final_eps=1.5), ValueError,
     r"exploration_final_eps must be in \[0, 1\]"),
    ("learning_starts -1", lambda t: ddqn(learning_starts=-1), ValueError,
     "learning_starts must be >= 0"),
    ("gradient_steps 0", lambda t: ddqn(gradient_steps=0), ValueError,
     "gradient_steps must be >= 1 or -1"),
    ("NaN learning rate", lambda t: ddqn(learning_rate=float("nan")), ValueError,
     "Invalid learning rate: nan"),
    ("continuous actions", lambda t: DDQN("MlpPolicy", "Pendulum-v1"), AssertionError,
     "only supports .*Discrete"),
    # evaluation
    ("eval_freq -3", lambda t: MultiTaskEvalCallback(
        env_id=GRID, train_tasks="reef_grid/train", eval_freq=-3), ValueError,
     "eval_freq must be a positive number of steps, got -3"),
    ("eval_freq 0", lambda t: MultiTaskEvalCallback(
        env_id=GRID, train_tasks="reef_grid/train", eval_freq=0), ValueError,
     "eval_freq must be a positive number of steps, got 0"),
    ("evaluation episodes -1", lambda t: MultiTaskEvaluator(
        GRID, "reef_grid/train", n_eval_episodes=-1), ValueError,
     "n_eval_episodes must be >= 1, got -1"),
    ("results file missing", lambda t: load_results(t / "none.npz"), FileNotFoundError,
     "none.npz"),
    ("results file damaged", lambda t: load_results(write(t / "bad.npz", b"garbage")),
     ValueError, "bad.npz is not a readable results file"),
    ("results file cut short", lambda t: load_results(write(t / "cut.npz", b"PK\x03\x04xx")),
     ValueError, "cut.npz is not a readable results file"),
    ("results file of other arrays", lambda t: load_results(_other_npz(t)), ValueError,
     "other.npz is not a reef-sb3 results file: missing keys"),
    ("context wrapper on an env without context", lambda t: ContextObservation(
        gym.make("CartPole-v1")), TypeError, "has no `context` attribute"),
    # the mixture of experts
    ("mixture file missing", lambda t: MixtureOfExperts.load(t / "none.zip"), FileNotFoundError,
     "no saved mixture at"),
    ("mixture of no experts", lambda t: MixtureOfExperts([], []), ValueError,
     "at least one"),
    # experiments
    ("unknown experiment", lambda t: make_plan("minigrid", out=t), ValueError,
     "unknown experiment 'minigrid'"),
    ("unknown preset", lambda t: make_plan("auv", "fast", out=t), ValueError,
     "has no preset 'fast'"),
    ("no seeds", lambda t: make_plan("auv", "quick", out=t, seeds=[]), ValueError,
     "no seeds to run"),
    ("no workers", lambda t: run_plan(make_plan("auv", "quick", out=t), workers=0), ValueError,
     "--workers must be a whole number >= 1, got 0"),
]  # fmt: skip


def _other_npz(tmp_path: Path) -> Path:
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    return tmp_path / "other.npz"


@pytest.mark.parametrize(
    "call, error, message", [case[1:] for case in API_CASES], ids=[c[0] for c in API_CASES]
)
def test_the_api_refuses_bad_input_naming_the_problem(tmp_path, call, error, message):
    with pytest.raises(error, match=message):
        call(tmp_path)


# ------------------------------------------------------------------------------------------
# reef-train: one line on stderr, status 2
# ------------------------------------------------------------------------------------------
GOOD = {
    "n_timesteps": 200,
    "policy": "MlpPolicy",
    "env_wrapper": "reef_sb3.ContextObservation",
    "env_kwargs": {"tasks": "reef_grid/train"},
    "learning_starts": 50,
}


def config(**changes) -> str:
    return yaml.safe_dump({GRID: {**GOOD, **changes}})


EVALUATION_WITHOUT_TASKS = [{"reef_sb3.MultiTaskEvalCallback": {"env_id": GRID}}]

# (id, config file text or None for none written, extra flags, message)
TRAIN_CASES = [
    ("malformed config", "ReefGrid-Fixed-v0:\n  n_timesteps: [200\n", [],
     "conf.yml is not valid YAML: expected ',' or ']'"),
    ("empty config", "", [], "conf.yml must be a non-empty mapping of env ids"),
    ("missing config", None, [], "config file .*conf.yml not found"),
    ("config entry not a mapping", "ReefGrid-Fixed-v0: 5\n", [],
     "the entry ReefGrid-Fixed-v0 must be a mapping of hyperparameters, got 5"),
    ("env not in config", yaml.safe_dump({"CartPole-v1": GOOD}), [],
     "Hyperparameters not found for ddqn-ReefGrid-Fixed-v0"),
    ("unknown env_wrapper", config(env_wrapper="reef_sb3.NoSuchWrapper"), [],
     "unknown env_wrapper 'reef_sb3.NoSuchWrapper'"),
    ("unknown callback", config(callback=["reef_sb3.NoSuchCallback"]), [],
     "unknown callback 'reef_sb3.NoSuchCallback'"),
    ("callback missing train_tasks", config(callback=EVALUATION_WITHOUT_TASKS), [],
     "a callback or wrapper cannot be built: .*'train_tasks'"),
    ("malformed policy_kwargs", config(policy_kwargs="dict(net_arch=[32,"), [],
     "policy_kwargs 'dict\\(net_arch=\\[32,' is not a Python expression"),
    ("buffer_size -10 in the config", config(buffer_size=-10), [],
     "buffer_size must be >= 1, got -10"),
    ("unknown hyperparameter", config(), ["-params", "learning_rat:0.1"],
     r"unknown hyperparameter\(s\) \['learning_rat'\]"),
    ("-params not an expression", config(), ["-params", "learning_rate:abc"],
     "learning_rate:abc: the value is not a Python expression"),
    ("--env-kwargs not an expression", config(), ["--env-kwargs", "tasks:["],
     "tasks:\\[: the value is not a Python expression"),
    ("unknown task set in --env-kwargs", config(), ["--env-kwargs", "tasks:'reef_grid/nope'"],
     "unknown task set 'reef_grid/nope'"),
    ("-n -5", config(), ["-n", "-5"], "must be a positive number of steps, got -5"),
    ("-n 0", config(), ["-n", "0"], "must be a positive number of steps, got 0"),
    ("abbreviated -n 0", config(), ["--n-time", "0"], "must be a positive number of steps"),
    ("a file given as -f", config(), ["-f", "afile"], "cannot write afile.*Not a directory"),
    ("resume of no run", config(), ["--resume", "nowhere"],
     "nowhere is not a reef-train run folder"),
]  # fmt: skip


@pytest.mark.parametrize(
    "text, flags, message", [case[1:] for case in TRAIN_CASES], ids=[c[0] for c in TRAIN_CASES]
)
def test_reef_train_stops_with_one_line(tmp_path, monkeypatch, capsys, text, flags, message):
    from reef_sb3.zoo.train import main

    monkeypatch.chdir(tmp_path)
    if text is not None:
        write(tmp_path / "conf.yml", text)
    (tmp_path / "afile").write_text("")
    argv = ["--algo", "ddqn", "--env", GRID, "-conf", str(tmp_path / "conf.yml")]
    if "-f" not in flags:
        argv += ["-f", "logs"]
    assert main([*argv, *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("reef-train: error: "), err
    assert re.search(message, err[0]), err[0]


# ------------------------------------------------------------------------------------------
# reef-experiment
# ------------------------------------------------------------------------------------------
EXPERIMENT_CASES = [
    ("--steps 0", ["run", "auv", "--steps", "0"], "--steps must be"),
    ("--eval-freq 0", ["run", "auv", "--eval-freq", "0"], "--eval-freq must be"),
    ("--episodes 0", ["run", "auv", "--episodes", "0"], "--episodes must be"),
    ("negative seed count", ["run", "auv", "--seeds", "-1"], "no seeds to run"),
    ("--workers 0", ["run", "auv", "--preset", "quick", "--workers", "0"],
     "--workers must be a whole number >= 1, got 0"),
    ("report of no folder", ["report", "{tmp}/none"], "none is not a directory"),
    ("report of a damaged results file", ["report", "{tmp}/damaged"],
     "results.npz is not a readable results file"),
    ("report of unfinished runs only", ["report", "{tmp}/unfinished"],
     "no finished run under"),
]  # fmt: skip


@pytest.mark.parametrize(
    "argv, message", [case[1:] for case in EXPERIMENT_CASES], ids=[c[0] for c in EXPERIMENT_CASES]
)
def test_reef_experiment_stops_with_one_line(tmp_path, capsys, argv, message):
    from reef_sb3.experiments.cli import main

    write(tmp_path / "damaged/runs/cddqn/seed_0/results.npz", b"garbage")
    write(tmp_path / "damaged/runs/cddqn/seed_0/done.json", "{}")  # a finished run
    write(tmp_path / "unfinished/runs/cddqn/seed_0/results.npz", b"partial")  # no done.json
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if argv[0] == "run":
        argv += ["--out", str(tmp_path / "out"), "--no-progress"]
    assert main(argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "error: " in err[0] and message in err[0], err
    assert not list((tmp_path / "out").glob("runs/*/*")), "nothing may run"
