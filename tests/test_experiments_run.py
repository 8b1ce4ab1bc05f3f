"""``reef-experiment run``: the grid method x seed, its folder, interruption and re-runs, Ray."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from reef_sb3.evaluation import load_results
from reef_sb3.experiments import make_plan, run_plan
from reef_sb3.experiments.cli import _seeds

ENV = "ReefGrid-Fixed-v0"
TINY = ["--steps", "300", "--seeds", "2", "--eval-freq", "150", "--episodes", "1"]


def cli(*args: str, wait: bool = True) -> subprocess.CompletedProcess | subprocess.Popen:
    command = [sys.executable, "-m", "reef_sb3.experiments", *args, "--no-progress"]
    if wait:
        return subprocess.run(command, capture_output=True, text=True, timeout=300)
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def results_files(out: Path) -> dict[tuple[str, int], Path]:
    found = {}
    for path in sorted(out.glob("runs/**/results.npz")):
        results = load_results(path)
        key = (str(results.method), int(results.seed))
        assert key not in found, f"two results files for {key}"
        found[key] = path
    return found


@pytest.fixture(scope="module")
def pool_grid(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("experiment") / "pool"
    done = cli("run", "minigrid-fixed", *TINY, "--workers", "2", "--out", str(out))
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return out


def test_tiny_grid_writes_a_results_file_per_method_and_seed(pool_grid):
    files = results_files(pool_grid)
    assert set(files) == {("cddqn", 0), ("cddqn", 1), ("moe", 0), ("moe", 1)}
    for (method, seed), path in files.items():
        results = load_results(path)
        assert results.returns.shape[1:] == (6, 1)  # 4 train + 2 test tasks, 1 episode
        assert results.env_id == ENV and set(results.splits) == {"train", "test"}
        if method == "cddqn":
            assert results.timesteps.tolist() == [0, 150, 300]
        else:  # the untrained mixture, then one row per eval interval (steps per expert)
            steps = results.timesteps.tolist()
            assert len(steps) == 3 and steps[0] == 0 and steps[-1] == 300
        root = pool_grid / "runs" / method / f"seed_{seed}"
        state = json.loads((root / "done.json").read_text())
        assert state["seed"] == seed and Path(state["results"]) == path
        # a finished run keeps its models and results, not its replay buffers
        assert not list(root.glob("**/*replay_buffer*.pkl"))
        assert state["replay_buffers_deleted_bytes"] >= 0
    description = json.loads((pool_grid / "experiment.json").read_text())
    assert description["name"] == "minigrid-fixed" and description["preset"] == "paper"
    assert description["seeds"] == [0, 1] and description["methods"] == ["cddqn", "moe"]
    assert description["configs"]["cddqn"]["n_timesteps"] == 300
    moe_eval = description["configs"]["moe"]["callback"][0]["reef_sb3.MultiTaskEvalCallback"]
    assert moe_eval["eval_freq"] == 150
    # a different experiment or preset into the same folder is refused, and nothing is run
    for other in (["minigrid-random", *TINY], ["minigrid-fixed", "--preset", "quick"]):
        refused = cli("run", *other, "--out", str(pool_grid))
        assert refused.returncode == 2 and "holds another experiment" in refused.stderr
    assert json.loads((pool_grid / "experiment.json").read_text())["name"] == "minigrid-fixed"


def test_sigterm_mid_grid_then_rerun_skips_finished_runs_and_resumes_the_rest(tmp_path):
    out = tmp_path / "interrupted"
    args = "run minigrid-fixed --steps 3000 --eval-freq 1000 --episodes 1 --seeds 2".split()
    args += ["--methods", "cddqn", "--workers", "1", "--out", str(out)]
    process = cli(*args, wait=False)
    first, second = out / "runs/cddqn/seed_0", out / "runs/cddqn/seed_1"
    deadline = time.time() + 180
    while not list(second.glob("ddqn/*/rl_model_1000_steps.zip")) and time.time() < deadline:
        assert process.poll() is None, process.stdout.read()[-3000:]
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    log = process.communicate(timeout=120)[0]
    assert process.returncode == 143, log[-3000:]
    assert (first / "done.json").is_file() and not (second / "done.json").exists()
    finished = {p: p.read_bytes() for p in first.rglob("*") if p.is_file()}

    again = cli(*args)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-3000:]
    assert "1 skipped, 1 done" in again.stdout
    assert {p: p.read_bytes() for p in first.rglob("*") if p.is_file()} == finished
    assert "Resuming" in (second / "train.log").read_text()
    state = json.loads((second / "done.json").read_text())
    assert state["attempts"] == 2 and state["wall_s_total"] > state["wall_s"]  # both parts
    for path in results_files(out).values():
        # every evaluation point is there, and only those: a resumed run keeps the grid
        assert load_results(path).timesteps.tolist() == [0, 1000, 2000, 3000]

    # a finished run whose done.json is lost is recognised by its final model, not retrained
    (second / "done.json").unlink()
    results = next(second.glob("ddqn/*/results.npz"))
    before = results.read_bytes()
    third = cli(*args)
    assert third.returncode == 0 and (second / "done.json").is_file(), third.stderr[-3000:]
    assert results.read_bytes() == before
    assert json.loads((second / "done.json").read_text())["how"] == "final model found"


def test_an_interrupted_mixture_of_experts_run_is_resumed_not_redone(tmp_path):
    out = tmp_path / "moe"
    args = "run minigrid-fixed --steps 1200 --eval-freq 400 --episodes 1 --seeds 1".split()
    args += ["--methods", "moe", "--workers", "1", "--out", str(out)]
    process = cli(*args, wait=False)
    root = out / "runs/moe/seed_0"
    deadline = time.time() + 180
    while not list(root.glob("moe/*/rl_model_*_steps.zip")) and time.time() < deadline:
        assert process.poll() is None, process.stdout.read()[-3000:]
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    log = process.communicate(timeout=120)[0]
    assert process.returncode == 143, log[-3000:]
    steps = json.loads(next(root.glob("moe/*/interrupted.json")).read_text())["num_timesteps"]
    assert 0 < steps < 1200

    again = cli(*args)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-3000:]
    assert "1 done" in again.stdout and not (out / "partial").exists()
    assert f"({steps} of 1200 steps done)" in (root / "train.log").read_text()
    assert json.loads((root / "done.json").read_text())["how"] == "resumed"
    results = load_results(results_files(out)[("moe", 0)])
    assert results.timesteps.tolist() == [0, 400, 800, 1200]


def test_an_unfinished_run_without_checkpoint_is_moved_aside_and_redone(tmp_path):
    plan = make_plan("minigrid-fixed", out=tmp_path, steps=300, seeds=[0], eval_freq=150,
                     episodes=1, methods=["moe"])  # fmt: skip
    partial = tmp_path / "runs/moe/seed_0/moe" / f"{ENV}_1"
    partial.mkdir(parents=True)
    (partial / "moe_150_steps.zip").write_text("partial")
    outcome = run_plan(plan, progress=False)
    assert outcome["complete"] and outcome["results"][0]["status"] == "done"
    moved = tmp_path / "partial/moe/seed_0.1/moe" / f"{ENV}_1" / "moe_150_steps.zip"
    assert moved.read_text() == "partial"
    assert set(results_files(tmp_path)) == {("moe", 0)}  # the moved run is not under runs/


def test_seed_and_budget_flags():
    assert _seeds(["3"]) == 3 and _seeds(["0", "4"]) == [0, 4] and _seeds(["5,"]) == [5]
    plan = make_plan("auv", "quick", seeds=[2, 1])
    assert plan.seeds == [1, 2] and plan.env_id == "ReefAUV-v0"
    assert plan.configs["cddqn"]["policy_kwargs"] == "dict(net_arch=[128, 128])"
    moe_eval = plan.configs["moe"]["callback"][0]["reef_sb3.MultiTaskEvalCallback"]
    assert moe_eval["eval_freq"] == plan.budget.eval_freq == 5000
    assert {job.save_freq for job in plan.jobs()} == {5000}  # 10k steps: one per evaluation
    # paper budgets: about five checkpoints per run, on evaluation points
    assert {job.save_freq for job in make_plan("auv").jobs()} == {50_000}
    assert {job.save_freq for job in make_plan("minigrid-fixed").jobs()} == {200_000}
    from reef_sb3.experiments.runner import ExperimentError

    for kwargs, flag in (({"steps": 0}, "--steps"), ({"eval_freq": 0}, "--eval-freq"),
                         ({"episodes": 0}, "--episodes"), ({"steps": -5}, "--steps")):  # fmt: skip
        with pytest.raises(ExperimentError, match=f"{flag} must be positive, got"):
            make_plan("auv", "quick", **kwargs)  # a zero is an error, not the preset's value
    paper = make_plan("minigrid-random")
    assert paper.budget.steps == 5_000_000 and len(paper.seeds) == 10
    callback = paper.configs["cddqn"]["callback"][0]["reef_sb3.MultiTaskEvalCallback"]
    assert callback["n_eval_episodes"] == 25 and callback["eval_freq"] == 100_000


def test_ray_backend_gives_the_same_results_as_the_process_pool(pool_grid, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray (the optional 'ray' extra) is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        plan = make_plan("minigrid-fixed", out=tmp_path / "ray", steps=300, seeds=2,
                         eval_freq=150, episodes=1)  # fmt: skip
        outcome = run_plan(plan, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert outcome["complete"], outcome
    pool, via_ray = results_files(pool_grid), results_files(tmp_path / "ray")
    assert set(via_ray) == set(pool)
    for key, path in pool.items():
        a, b = load_results(path), load_results(via_ray[key])
        np.testing.assert_array_equal(a.timesteps, b.timesteps)
        np.testing.assert_array_equal(a.returns, b.returns)
        np.testing.assert_array_equal(a.successes, b.successes)


def test_marking_a_run_done_deletes_its_replay_buffers_only(tmp_path):
    from reef_sb3.experiments.runner import Job, _mark_done

    job = Job("moe", 0, ENV, "c.yml", str(tmp_path / "seed_0"), str(tmp_path), 100, 50)
    run = tmp_path / "seed_0" / "moe" / f"{ENV}_1"
    run.mkdir(parents=True)
    for name in ("replay_buffer.pkl", "rl_model_replay_buffer_50_steps.pkl"):
        (run / name).write_bytes(b"x" * 1000)
    (run / f"{ENV}.zip").write_bytes(b"model")
    state = _mark_done(job, run, time.time(), "test")
    assert state["replay_buffers_deleted_bytes"] == 2000
    assert sorted(p.name for p in run.iterdir()) == [f"{ENV}.zip"]


def test_a_run_locked_by_another_process_is_left_to_it(tmp_path):
    import fcntl

    from reef_sb3.experiments.runner import Job, run_job

    job = Job("cddqn", 0, ENV, "c.yml", str(tmp_path / "runs" / "cddqn" / "seed_0"),
              str(tmp_path), 100, 50)  # fmt: skip
    lock_path = tmp_path / "runs" / "cddqn" / ".seed_0.lock"
    lock_path.parent.mkdir(parents=True)
    with open(lock_path, "a") as held:  # as the worker of another reef-experiment holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert run_job(job)["status"] == "busy"
    assert not Path(job.root).exists()  # nothing was started, moved or resumed


def _worker_pid(job) -> dict:
    """A stand-in run (module level: spawned workers import it): the process it ran in."""
    import os

    return {"method": job.method, "seed": job.seed, "status": "done", "pid": os.getpid()}


def test_every_run_gets_a_fresh_worker_process(tmp_path):
    # a worker that goes on after a run keeps that run's memory (GBs of replay buffer)
    from reef_sb3.experiments.runner import Job, _run_local

    jobs = [Job("cddqn", s, ENV, "c.yml", str(tmp_path / f"seed_{s}"), str(tmp_path), 100, 50)
            for s in range(4)]  # fmt: skip
    states: list[dict] = []
    assert _run_local(jobs, 2, states.append, run=_worker_pid)
    assert sorted(s["seed"] for s in states) == list(range(4))
    pids = [s["pid"] for s in states]
    assert len(set(pids)) == 4, pids  # two workers, four runs: no worker ran two
