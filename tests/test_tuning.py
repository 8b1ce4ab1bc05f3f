"""``reef-train -optimize``: Optuna studies for cDDQN and the MoE (:mod:`reef_sb3.zoo.tuning`)."""

from __future__ import annotations

import importlib.util
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from reef_sb3.zoo.tuning import best_config, merge_policy_kwargs, top_trials_markdown

ENV = "ReefGrid-Fixed-v0"

# Until experiment.py has the integration change, the subprocesses run reef-train with the
# change applied to a private copy of experiment.py (the exact lines the report names).
LAUNCHER = '''
import sys
from pathlib import Path

import reef_sb3.zoo.experiment as experiment
from reef_sb3.zoo.tuning import TuningMixin

if not issubclass(experiment.ReefExperimentManager, TuningMixin):
    source = Path(experiment.__file__).read_text()
    changes = [
        ("from reef_sb3.zoo.algos import ALGOS\\n",
         "from reef_sb3.zoo.algos import ALGOS\\nfrom reef_sb3.zoo.tuning import TuningMixin\\n"),
        ("class ReefExperimentManager(ExperimentManager):",
         "class ReefExperimentManager(TuningMixin, ExperimentManager):"),
        ('        if self.algo != "moe":\\n            return super().setup_experiment()',
         '        if self.algo != "moe" or self.optimize_hyperparameters:\\n'
         '            return super().setup_experiment()'),
    ]
    for old, new in changes:
        assert source.count(old) == 1, old
        source = source.replace(old, new)
    exec(compile(source, experiment.__file__, "exec"), experiment.__dict__)

from reef_sb3.zoo.train import main

sys.exit(main())
'''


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


def command(tmp_path: Path, *args: str) -> list[str]:
    launcher = tmp_path / "launch_reef_train.py"
    launcher.write_text(LAUNCHER)
    return [sys.executable, str(launcher), *args]


def tune_args(config: Path, algo: str = "ddqn", *extra: str) -> list[str]:
    return [
        "--algo", algo, "--env", ENV, "-conf", str(config), "-optimize",
        "--n-evaluations", "2", "--sampler", "random", "--pruner", "none", *extra,
    ]  # fmt: skip


def run(tmp_path: Path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        command(tmp_path, *args),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **(env or {})},
    )


def start(tmp_path: Path, *args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        command(tmp_path, *args),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, **(env or {})},
    )


def load(tmp_path: Path, algo: str = "ddqn") -> optuna.Study:
    url = f"sqlite:///{tmp_path / 'logs' / algo / f'{ENV}_optuna.db'}"
    return optuna.load_study(study_name=f"{algo}_{ENV}", storage=url)


def finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]


@pytest.mark.parametrize(("algo", "steps"), [("ddqn", 300), ("moe", 120)])
def test_a_study_stores_train_and_test_iqm_and_writes_a_trainable_best_config(
    tmp_path, algo, steps
):
    config = write_config(tmp_path, algo, n_timesteps=steps)
    n_trials = 3 if algo == "ddqn" else 2
    done = run(tmp_path, *tune_args(config, algo, "--n-trials", str(n_trials), "--seed", "1"))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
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
    assert "Plots" in done.stdout  # written, or skipped with a message
    best = yaml.safe_load((report / "best.yml").read_text())[ENV]
    params = study.best_trial.params
    assert best["learning_rate"] == pytest.approx(params["learning_rate"])
    assert best["policy_kwargs"] == f"dict(net_arch=[{params['net_width']}, {params['net_width']}])"
    assert best["n_timesteps"] == steps and best["callback"]  # the config's other keys
    # (a small buffer: the sampled one may be 1e6, slow to allocate and checkpoint)
    trained = run(
        tmp_path, "--algo", algo, "--env", ENV, "-conf", str(report / "best.yml"),
        "-params", "buffer_size:1000",
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-3000:]
    assert (tmp_path / "logs" / algo / f"{ENV}_2" / f"{ENV}.zip").is_file()


def test_a_killed_study_continues_to_the_total_when_rerun(tmp_path):
    config = write_config(tmp_path, "ddqn", n_timesteps=1500)
    args = tune_args(config, "ddqn", "--max-total-trials", "3")
    fast = {"REEF_OPTUNA_HEARTBEAT": "0.5"}
    process = start(tmp_path, *args, env=fast)
    deadline = time.time() + 120
    before: list[int] = []
    try:
        while time.time() < deadline and process.poll() is None:
            time.sleep(0.5)
            try:
                study = load(tmp_path)
            except Exception:
                continue
            states = [t.state for t in study.trials]
            if TrialState.COMPLETE in states and states[-1] == TrialState.RUNNING:
                before = [t.number for t in study.trials if t.state == TrialState.COMPLETE]
                break
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    assert before, "no trial completed before the deadline"
    done = run(tmp_path, *args, env=fast)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    print(done.stdout[-1500:])
    study = load(tmp_path)
    assert {t.number for t in study.trials if t.state == TrialState.COMPLETE} >= set(before)
    assert len(finished(study)) == 3
    killed = [t for t in study.trials if t.state == TrialState.FAIL]
    assert len(killed) == 1 and "heartbeat" in killed[0].user_attrs["fail_reason"]
    assert not [t for t in study.trials if t.state == TrialState.RUNNING]


def test_two_processes_sharing_a_storage_finish_one_study(tmp_path):
    config = write_config(tmp_path, "ddqn", n_timesteps=200)
    args = tune_args(config, "ddqn", "--max-total-trials", "4")
    processes = [start(tmp_path, *args, "--seed", str(seed)) for seed in (1, 2)]
    outputs = [p.communicate(timeout=300)[0] for p in processes]
    for process, output in zip(processes, outputs, strict=True):
        assert process.returncode == 0, output[-3000:]
    study = load(tmp_path)
    numbers = [t.number for t in study.trials]
    assert sorted(numbers) == list(range(4))
    assert len(finished(study)) == 4


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sampler", "bogus"], "invalid choice: 'bogus'"),
        (["--pruner", "bogus"], "invalid choice: 'bogus'"),
        (["--storage", "nosuchdb://x/y"], "cannot open Optuna storage 'nosuchdb://x/y'"),
        (["--storage", "sqlite:////no/such/folder/s.db"], "cannot open Optuna storage"),
        (["--study-name", "taken"], "belongs to --algo moe --env ReefAUV-v0"),
        pytest.param(
            ["--sampler", "auto"],
            "--sampler auto needs a package that is not installed",
            marks=pytest.mark.skipif(
                importlib.util.find_spec("optunahub") is not None, reason="optunahub installed"
            ),
        ),
    ],
)
def test_bad_input_stops_with_one_message(tmp_path, args, message):
    config = write_config(tmp_path, "ddqn")
    if "taken" in args:
        url = f"sqlite:///{tmp_path / 'shared.db'}"
        study = optuna.create_study(study_name="taken", storage=url)
        study.set_user_attr("algo", "moe")
        study.set_user_attr("env", "ReefAUV-v0")
        args = [*args, "--storage", url]
    base = tune_args(config, "ddqn", "--n-trials", "1")
    for flag in ("--sampler", "--pruner"):  # the case's value goes last, so it wins
        if flag in args:
            i = base.index(flag)
            del base[i : i + 2]
    done = run(tmp_path, *base, *args)
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    assert message in done.stderr
    errors = [line for line in done.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, done.stderr[-2000:]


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
