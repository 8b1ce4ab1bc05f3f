"""``reef-train -optimize``: Optuna studies for cDDQN and the MoE (:mod:`reef_sb3.zoo.tuning`)."""

from __future__ import annotations

import importlib.util
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna
import pandas as pd
import pytest
import yaml
from optuna.trial import TrialState

from reef_sb3.zoo.tuning import (
    FINISHED,
    HEARTBEAT_ENV,
    best_config,
    merge_policy_kwargs,
    top_trials_markdown,
)

ENV = "ReefGrid-Fixed-v0"
TRIAL_STEPS = 1500
"""Steps of a trial in the tests with several processes or threads (a few seconds)."""


def write_config(tmp_path: Path, algo: str, n_timesteps: int = 300) -> Path:
    callback = {
        "env_id": ENV,
        "train_tasks": "reef_grid/train",
        "test_tasks": "reef_grid/test",
        "n_eval_episodes": 1,
        "method": "moe" if algo == "moe" else "cddqn",
    }
    config = {
        "policy": "MlpPolicy",
        "policy_kwargs": "dict(net_arch=[32])",
        "env_kwargs": {"tasks": "reef_grid/train"},
        "learning_starts": 50,
        "learning_rate": 5e-4,
        "buffer_size": 5000,
        "n_timesteps": n_timesteps,
        "callback": [{"reef_sb3.MultiTaskEvalCallback": callback}],
    }
    if algo == "moe":
        config.update(expert_algo="ddqn")
    else:
        config.update(env_wrapper="reef_sb3.ContextObservation")
        callback["eval_freq"] = 150
    path = tmp_path / f"{algo}.yml"
    path.write_text(yaml.safe_dump({ENV: config}))
    return path


def tune_args(config: Path, algo: str = "ddqn", *extra: str) -> list[str]:
    return [
        "--algo", algo, "--env", ENV, "-conf", str(config), "-optimize",
        "--n-evaluations", "2", "--sampler", "random", "--pruner", "none", *extra,
    ]  # fmt: skip


def tune(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    """``reef-train ARGS`` in this process, in ``tmp_path``; the exit status."""
    from reef_sb3.zoo.train import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main sets it for rl_zoo3's parser
    try:
        return main(list(args))
    except SystemExit as exit_:  # argparse's errors
        return int(exit_.code or 0)


def start(tmp_path: Path, name: str, *args: str) -> subprocess.Popen:
    """``python -m reef_sb3.train ARGS`` in ``tmp_path``, heartbeats every second; its output
    in ``tmp_path/<name>.log``."""
    with open(tmp_path / f"{name}.log", "w") as log:
        return subprocess.Popen(
            [sys.executable, "-m", "reef_sb3.train", *args],
            cwd=tmp_path,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, HEARTBEAT_ENV: "1"},
        )


def load(tmp_path: Path, algo: str = "ddqn") -> optuna.Study:
    url = f"sqlite:///{tmp_path / 'logs' / algo / f'{ENV}_optuna.db'}"
    return optuna.load_study(study_name=f"{algo}_{ENV}", storage=url)


def finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return study.get_trials(states=FINISHED)


def wait_for(
    condition: Callable[[], Any], what: str, processes: tuple[subprocess.Popen, ...] = ()
) -> Any:
    """Poll ``condition`` (errors count as false, e.g. a database not yet made) for up to
    two minutes, while ``processes`` run, until it returns something true; that value."""
    deadline = time.time() + 120
    while time.time() < deadline and all(p.poll() is None for p in processes):
        try:
            value = condition()
        except Exception:
            value = None
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"no {what}: {[p.poll() for p in processes]} (exit statuses)")


def running(study: optuna.Study) -> dict[int, optuna.trial.FrozenTrial]:
    """The running trials by the pid of the process that runs them (user attr ``worker``)."""
    trials = study.get_trials(states=(TrialState.RUNNING,))
    return {
        int(t.user_attrs["worker"].rsplit(":", 1)[1]): t for t in trials if "worker" in t.user_attrs
    }


@pytest.mark.parametrize(("algo", "steps"), [("ddqn", 300), ("moe", 120)])
def test_a_study_stores_train_and_test_iqm_and_writes_a_trainable_best_config(
    tmp_path, monkeypatch, capsys, algo, steps
):
    config = write_config(tmp_path, algo, n_timesteps=steps)
    n_trials = 3 if algo == "ddqn" else 2
    args = tune_args(config, algo, "--n-trials", str(n_trials), "--seed", "1")
    assert tune(tmp_path, monkeypatch, *args) == 0, capsys.readouterr().err[-3000:]
    out = capsys.readouterr().out
    study = load(tmp_path, algo)
    assert study.user_attrs["algo"] == algo and study.user_attrs["env"] == ENV
    assert len(study.trials) == n_trials
    for trial in study.trials:
        assert trial.state == TrialState.COMPLETE
        assert math.isfinite(trial.value) and trial.value == trial.user_attrs["train_iqm"]
        assert math.isfinite(trial.user_attrs["test_iqm"])
        assert sorted(trial.intermediate_values) == [1, 2]
        assert {"learning_rate", "net_width", "train_freq"} <= set(trial.params)
    # the first trial is the config's own hyperparameters (DQN's defaults where it is silent)
    first = study.trials[0]
    assert first.user_attrs["source"] == "config"
    assert first.params["learning_rate"] == 5e-4  # rl_zoo3's constant schedule, read back
    assert first.params["batch_size"] == 32
    assert first.params["n_steps"] == 1 and first.params["reward_scale"] == 1.0
    assert [t.user_attrs.get("source") for t in study.trials[1:]] == [None] * (n_trials - 1)
    report = tmp_path / "logs" / algo / f"{algo}_{ENV}"
    table = (report / "top_trials.md").read_text()
    assert "test IQM" in table and table.count("\n") == n_trials + 4
    assert "Plots" in out  # written, or skipped with a message
    rows = pd.read_csv(report / "trials.csv")  # Optuna's trials_dataframe
    assert list(rows["number"]) == list(range(n_trials)) and set(rows["state"]) == {"COMPLETE"}
    assert rows["user_attrs_test_iqm"].notna().all()
    best = yaml.safe_load((report / "best.yml").read_text())[ENV]
    params = study.best_trial.params
    assert best["learning_rate"] == pytest.approx(params["learning_rate"])
    assert best["policy_kwargs"] == f"dict(net_arch=[{params['net_width']}, {params['net_width']}])"
    assert best["n_timesteps"] == steps and best["callback"]  # the config's other keys
    # (a small buffer: the sampled one may be 1e6, slow to allocate and checkpoint)
    trained = tune(
        tmp_path, monkeypatch, "--algo", algo, "--env", ENV, "-conf", str(report / "best.yml"),
        "-params", "buffer_size:1000",
    )  # fmt: skip
    assert trained == 0, capsys.readouterr().err[-3000:]
    assert (tmp_path / "logs" / algo / f"{ENV}_2" / f"{ENV}.zip").is_file()


def test_two_processes_share_a_study_and_the_killed_ones_trial_is_retried(
    tmp_path, monkeypatch, capsys
):
    # Trials long enough (a few seconds even with the lean learner on a fast machine) that a
    # half-done trial of the first process is seen before the second has run out of trials.
    config = write_config(tmp_path, "ddqn", n_timesteps=4 * TRIAL_STEPS)
    # The study and its config trial first: with SQLite two processes may both take a queued
    # trial (Optuna's FAQ: no SELECT ... FOR UPDATE), so none is queued when they start.
    assert tune(tmp_path, monkeypatch, *tune_args(config, "ddqn", "--n-trials", "1")) == 0
    total = 8  # room for the retry however many trials finish before the kill
    args = [*tune_args(config, "ddqn", "--max-total-trials", str(total)), "--no-optim-plots"]
    # one --seed: a process that opens a study with trials reseeds its sampler
    processes = (start(tmp_path, "first", *args, "--seed", "1"),
                 start(tmp_path, "second", *args, "--seed", "1"))  # fmt: skip
    first, second = processes
    study = load(tmp_path)
    try:  # the first's trial evaluated once (its heartbeat recorded long since), not twice
        both = wait_for(
            lambda: (
                (r := running(study)).keys() >= {first.pid, second.pid}
                and r[first.pid].intermediate_values
                and r
            ),
            "half-done trial in the first process and a trial in the second",
            processes,
        )
        first.send_signal(signal.SIGKILL)
        first.wait()
        killed = study.trials[both[first.pid].number]
        assert killed.state == TrialState.RUNNING
        done_before = len(finished(study))
        # Hold the second past the grace period (3 heartbeats), so that whatever the speed of
        # the machine the next trial it starts finds the killed trial stale.
        second.send_signal(signal.SIGSTOP)
        time.sleep(5)
        second.send_signal(signal.SIGCONT)
        second.wait(timeout=240)
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
            process.wait()
    output = (tmp_path / "second.log").read_text()
    assert second.returncode == 0, output[-3000:]
    assert done_before <= total - 2, f"{done_before} trials finished at the kill: too many"
    study = load(tmp_path)
    trials = study.trials
    summary = f"{done_before} finished at the kill; {[(t.number, t.state.name) for t in trials]}"
    assert trials[killed.number].state == TrialState.FAIL, summary  # by its heartbeat
    retries = [t for t in trials if t.system_attrs.get("failed_trial") == killed.number]
    assert len(retries) == 1, summary
    retry = retries[0]
    assert retry.system_attrs["retry_history"] == [killed.number]
    assert retry.state in FINISHED and retry.params == killed.params
    assert retry.user_attrs["worker"].endswith(f":{second.pid}")
    # the killed trial is not counted; the study may overshoot by (2 processes x 1 job - 1)
    assert total <= len(finished(study)) <= total + 1
    assert [t.number for t in trials if t.state == TrialState.FAIL] == [killed.number]
    assert not study.get_trials(states=(TrialState.RUNNING, TrialState.WAITING))
    others = [t for t in trials if t is not retry]
    sampled = [tuple(sorted(t.params.items())) for t in others]
    assert len(set(sampled)) == len(sampled)  # no trial run twice but the retry
    assert [t.user_attrs.get("source") for t in others].count("config") == 1
    capsys.readouterr()
    assert tune(tmp_path, monkeypatch, *args) == 0  # a finished study: no trial runs
    assert f"--max-total-trials {total}" in capsys.readouterr().out
    assert len(load(tmp_path).trials) == len(trials)


def test_a_signal_stops_the_study_and_queues_its_running_trials_again(tmp_path, monkeypatch):
    config = write_config(tmp_path, "ddqn", n_timesteps=TRIAL_STEPS)
    # the config trial first, so that the two threads take no queued trial (SQLite, see above)
    assert tune(tmp_path, monkeypatch, *tune_args(config, "ddqn", "--n-trials", "1")) == 0
    sent: list[int] = []

    def fresh_running() -> list[int]:  # running trials not evaluated yet: far from their end
        trials = load(tmp_path).get_trials(states=(TrialState.RUNNING,))
        return sorted(t.number for t in trials if not t.intermediate_values)

    def send_sigterm_when_two_trials_run() -> None:
        two = wait_for(lambda: len(n := fresh_running()) == 2 and n, "two fresh running trials")
        sent.extend(two)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=send_sigterm_when_two_trials_run, daemon=True)
    thread.start()
    args = tune_args(config, "ddqn", "--n-trials", "6", "--n-jobs", "2")
    assert tune(tmp_path, monkeypatch, *args) == 0
    thread.join()
    study = load(tmp_path)
    interrupted = [t.number for t in study.get_trials(states=(TrialState.FAIL,))]
    assert sent and interrupted == sent
    queued = study.get_trials(states=(TrialState.WAITING,))
    assert sorted(t.system_attrs["failed_trial"] for t in queued) == interrupted
    assert (tmp_path / "logs" / "ddqn" / f"ddqn_{ENV}" / "trials.csv").is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sampler", "bogus"], "invalid choice: 'bogus'"),
        (["--pruner", "bogus"], "invalid choice: 'bogus'"),
        (["--storage", "nosuchdb://x/y"], "cannot open Optuna storage 'nosuchdb://x/y'"),
        (["--storage", "sqlite:////no/such/folder/s.db"], "cannot open Optuna storage"),
        (["--study-name", "taken"], "belongs to --algo moe --env ReefAUV-v0"),
        ([f"{HEARTBEAT_ENV}=0.5"], f"{HEARTBEAT_ENV} must be a whole number of seconds"),
        pytest.param(
            ["--sampler", "auto"],
            "--sampler auto needs a package that is not installed",
            marks=pytest.mark.skipif(
                importlib.util.find_spec("optunahub") is not None, reason="optunahub installed"
            ),
        ),
    ],
)
def test_bad_input_stops_with_one_message(tmp_path, monkeypatch, capsys, args, message):
    config = write_config(tmp_path, "ddqn")
    if "taken" in args:
        url = f"sqlite:///{tmp_path / 'shared.db'}"
        study = optuna.create_study(study_name="taken", storage=url)
        study.set_user_attr("algo", "moe")
        study.set_user_attr("env", "ReefAUV-v0")
        args = [*args, "--storage", url]
    if args[0].startswith(HEARTBEAT_ENV):
        monkeypatch.setenv(HEARTBEAT_ENV, args.pop().split("=")[1])
    base = tune_args(config, "ddqn", "--n-trials", "1")
    for flag in ("--sampler", "--pruner"):  # the case's value goes last, so it wins
        if flag in args:
            i = base.index(flag)
            del base[i : i + 2]
    status = tune(tmp_path, monkeypatch, *base, *args)
    err = capsys.readouterr().err
    assert status == 2, err[-2000:]
    assert message in err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1, err[-2000:]


def test_config_params_map_a_config_onto_the_search_space():
    from reef_sb3.zoo.search_space import config_params

    config = {"learning_rate": 3e-4, "buffer_size": 250_000, "n_steps": 3, "reward_scale": 0.01,
              "policy_kwargs": {"net_arch": [128, 128]}, "exploration_final_eps": 0.5}  # fmt: skip
    params = config_params(config, n_timesteps=250_000)
    assert params["learning_rate"] == 3e-4 and params["n_steps"] == 3
    assert params["reward_scale"] == 0.01 and params["net_width"] == 128
    assert params["buffer_size"] == 500_000  # the smallest choice that holds the whole budget
    assert params["batch_size"] == 32 and params["gamma"] == 0.99  # DQN's defaults
    assert "exploration_final_eps" not in params  # outside the space: left to the sampler
    assert config_params({"buffer_size": 20_000}, 10**6)["buffer_size"] == 50_000
    assert config_params({"learning_rate": lambda progress: 1e-3}, 100)["learning_rate"] == 1e-3
    assert "learning_rate" not in config_params({"learning_rate": lambda p: p * 1e-3}, 100)


def test_best_config_merges_tuned_keys_over_the_config():
    base = {"policy_kwargs": "dict(net_arch=[32], activation_fn=nn.ReLU)", "gamma": 0.99}
    tuned = {"learning_rate": 1e-4, "policy_kwargs": {"net_arch": [64, 64]}}
    merged = best_config(base, tuned)
    assert merged == {
        "policy_kwargs": "dict(net_arch=[64, 64], activation_fn=nn.ReLU)",
        "gamma": 0.99,
        "learning_rate": 1e-4,
    }
    assert merge_policy_kwargs("dict(activation_fn=nn.Tanh)", [8]) == (
        "dict(net_arch=[8], activation_fn=nn.Tanh)"
    )
    assert merge_policy_kwargs(None, [8, 8]) == "dict(net_arch=[8, 8])"
    study = optuna.create_study(direction="maximize")
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    assert top_trials_markdown(study).count("\n") == 5


def test_a_trial_reports_each_evaluation_and_is_pruned_below_the_median():
    from reef_sb3.zoo.tuning import _TrialEvaluation

    class Evaluator:
        def __init__(self, value: float) -> None:
            self.value = value

        def evaluate(self, policy, timesteps):
            return {"train": {"iqm_return": self.value}, "test": {"iqm_return": -self.value}}

    pruner = optuna.pruners.MedianPruner(n_startup_trials=1, n_warmup_steps=0)
    study = optuna.create_study(direction="maximize", pruner=pruner)
    good = _TrialEvaluation(study.ask(), Evaluator(5.0), [10, 20])
    assert good.evaluate(None, 10) and good.evaluate(None, 20)
    study.tell(good.trial, good.value)
    bad = _TrialEvaluation(study.ask(), Evaluator(1.0), [10, 20])
    assert not bad.evaluate(None, 10) and bad.pruned
    assert bad.trial.user_attrs["test_iqm"] == -1.0
    assert study.trials[0].intermediate_values == {1: 5.0, 2: 5.0}
