"""Tests of ``reef-experiment report`` (:mod:`reef_sb3.experiments.report`) on hand-made
results files: 2 methods x 3 seeds x (4 train + 2 test tasks) x 3 evaluation points."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from reef_sb3.evaluation.results import ResultsWriter, load_results
from reef_sb3.experiments import report

rly = pytest.importorskip("rliable.library")
metrics = pytest.importorskip("rliable.metrics")

REPS = 200
SEED = 7
TRAIN = ["north/red", "north/blue", "south/red", "south/blue"]
TEST = ["east/red", "east/blue"]
STEPS = [1_000, 2_000, 3_000]
N_EPISODES = 5


def _means(method: str, seed: int) -> np.ndarray:
    """(T, 6) hand-made per-task mean returns: MoE learns the train tasks fast and collapses
    on test; cDDQN learns slower and stays flat on test."""
    rng = np.random.default_rng(100 * seed + (1 if method == "moe" else 0))
    if method == "moe":
        train = np.array([0.5, 0.95, 0.97])
        test = np.array([0.6, 0.3, 0.05])
    else:
        train = np.array([0.2, 0.6, 0.96])
        test = np.array([0.4, 0.41, 0.4])
    out = np.empty((3, 6))
    out[:, :4] = train[:, None] + rng.uniform(-0.01, 0.01, (3, 4))
    out[:, 4:] = test[:, None] + rng.uniform(-0.01, 0.01, (3, 2))
    return out


def _write_run(
    path: Path,
    method: str,
    seed: int,
    env_id: str = "ReefGrid-Fixed-v0",
    train: list[str] | None = None,
) -> Path:
    train = TRAIN if train is None else train
    names = train + TEST
    writer = ResultsWriter(
        path,
        task_names=names,
        task_sets=["train"] * len(train) + ["test"] * len(TEST),
        contexts=np.eye(len(names), dtype=np.float32),
        n_episodes=N_EPISODES,
        seed=seed,
        method=method,
        env_id=env_id,
    )
    means = _means(method, seed)[:, : len(names)]
    offsets = np.linspace(-0.02, 0.02, N_EPISODES)
    for t, step in enumerate(STEPS):
        returns = means[t][:, None] + offsets[None, :]
        successes = returns > 0.9
        writer.append(step, returns, successes, np.full(returns.shape, 10))
    return path


@pytest.fixture()
def experiment(tmp_path: Path) -> Path:
    for method in ("cddqn", "moe"):
        for seed in range(3):
            _write_run(tmp_path / "runs" / method / f"seed{seed}" / "results.npz", method, seed)
    return tmp_path


def test_load_experiment_groups_runs(experiment: Path) -> None:
    data = report.load_experiment(experiment)
    assert data.env_id == "ReefGrid-Fixed-v0"
    assert data.methods == ["cddqn", "moe"]
    assert [r.seed for r in data.runs["moe"]] == [0, 1, 2]
    assert data.score_matrix("cddqn", "train").shape == (3, 4, 3)
    assert data.score_matrix("moe", "test").shape == (3, 2, 3)


def test_final_iqm_equals_direct_rliable_call(experiment: Path) -> None:
    data = report.load_experiment(experiment)
    final = data.score_matrix("moe", "train")[..., -1]
    expected_scores = np.stack([load_results(p).task_means("train")[-1] for p in data.paths["moe"]])
    np.testing.assert_array_equal(final, expected_scores)

    ours = report.final_iqm({"moe": final}, REPS, SEED)["moe"]
    np.random.seed(SEED)  # noqa: NPY002
    point, ci = rly.get_interval_estimates(
        {"moe": final}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=REPS
    )
    assert ours.value == pytest.approx(float(point["moe"][0]), abs=0)
    assert ours.lower == pytest.approx(float(ci["moe"][0, 0]), abs=0)
    assert ours.upper == pytest.approx(float(ci["moe"][1, 0]), abs=0)
    assert ours.lower < ours.value < ours.upper  # a real interval, not a degenerate one


def test_curves_and_poi_equal_direct_rliable_call(experiment: Path) -> None:
    data = report.load_experiment(experiment)
    mat = data.score_matrix("cddqn", "test")
    points, cis = report.iqm_curves({"cddqn": mat}, REPS, SEED)
    np.random.seed(SEED)  # noqa: NPY002
    p_ref, ci_ref = rly.get_interval_estimates(
        {"cddqn": mat},
        lambda s: np.array([metrics.aggregate_iqm(s[..., t]) for t in range(s.shape[-1])]),
        reps=REPS,
    )
    np.testing.assert_array_equal(points["cddqn"], p_ref["cddqn"])
    np.testing.assert_array_equal(cis["cddqn"], ci_ref["cddqn"])

    x = data.score_matrix("cddqn", "test")[..., -1]
    y = data.score_matrix("moe", "test")[..., -1]
    ours = report.probability_of_improvement(x, y, REPS, SEED)
    np.random.seed(SEED)  # noqa: NPY002
    p_ref, ci_ref = rly.get_interval_estimates(
        {"x,y": (x, y)}, metrics.probability_of_improvement, reps=REPS
    )
    assert ours.value == pytest.approx(float(p_ref["x,y"]), abs=0)
    assert ours.lower == pytest.approx(float(np.ravel(ci_ref["x,y"])[0]), abs=0)
    assert ours.value == 1.0  # cDDQN beats MoE on every test task of every run pair


def test_report_is_reproducible_and_seed_matters(experiment: Path) -> None:
    data = report.load_experiment(experiment)
    final = data.score_matrix("moe", "train")[..., -1]
    a = report.final_iqm({"moe": final}, REPS, SEED)["moe"]
    np.random.seed(12345)  # noqa: NPY002 - global state in between must not matter
    b = report.final_iqm({"moe": final}, REPS, SEED)["moe"]
    assert a == b


def test_main_writes_files_and_findings(experiment: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    rc = report.main([str(experiment), "--reps", str(REPS), "--seed", str(SEED), "--out", str(out)])
    assert rc == 0
    for stem in ("iqm_curves", "final_iqm", "probability_of_improvement", "performance_profiles"):
        for ext in ("png", "pdf"):
            path = out / f"{stem}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path
    text = (out / "summary.md").read_text()
    # the final IQM in the summary is the one rliable gives directly
    data = report.load_experiment(experiment)
    est = report.final_iqm({"moe": data.score_matrix("moe", "train")[..., -1]}, REPS, SEED)
    assert f"| moe | train | {est['moe'].fmt()} |" in text
    # MoE total environment steps: 4 experts x 3,000
    assert "4 experts x 3,000 = 12,000" in text
    # findings of Minigrid fixed, with numbers and verdicts
    assert "### Minigrid fixed: MoE solves the training tasks with fewer steps" in text
    assert "cDDQN 3,000, MoE 2,000 per policy" in text
    block = text.split("### Minigrid fixed: MoE solves the training tasks with fewer steps")[1]
    assert block.split("###")[0].strip().endswith("**agrees**")
    collapse = text.split("### Minigrid fixed: on the test tasks MoE collapses")[1].split("###")[0]
    assert "**agrees**" in collapse and "change -0.5" in collapse
    assert "not available" in text  # no model files in this hand-made experiment
    # same seed, same report
    out2 = tmp_path / "out2"
    assert (
        report.main([str(experiment), "--reps", str(REPS), "--seed", str(SEED), "--out", str(out2)])
        == 0
    )
    assert (out2 / "summary.md").read_text().replace(str(out2), "") == text.replace(str(out), "")


def test_default_out_is_dir_report(experiment: Path) -> None:
    assert report.main([str(experiment), "--reps", "50"]) == 0
    assert (experiment / "report" / "summary.md").is_file()


def test_findings_that_do_not_agree_are_reported(tmp_path: Path) -> None:
    # swap the methods' data: now "cddqn" is the fast learner that collapses on test
    for method, as_method in (("cddqn", "moe"), ("moe", "cddqn")):
        for seed in range(3):
            path = tmp_path / "runs" / method / str(seed) / "results.npz"
            _write_run(path, as_method, seed)
            r = load_results(path)
            from dataclasses import replace

            from reef_sb3.evaluation.results import save_results

            save_results(path, replace(r, method=method))
    summary = report.write_report(tmp_path, reps=REPS, seed=SEED)
    text = summary.read_text()
    block = text.split("MoE solves the training tasks with fewer steps")[1].split("###")[0]
    assert "**does not agree**" in block


def test_error_no_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs").mkdir()
    with pytest.raises(report.ReportError, match="no results files"):
        report.load_experiment(tmp_path)
    assert report.main([str(tmp_path), "--reps", "10"]) == 2
    assert "no results files" in capsys.readouterr().err


def test_error_mixed_env_ids(experiment: Path) -> None:
    _write_run(experiment / "runs" / "moe" / "seed9" / "results.npz", "moe", 9, env_id="ReefAUV-v0")
    with pytest.raises(report.ReportError, match="mixed env ids.*ReefAUV-v0"):
        report.load_experiment(experiment)


def test_error_method_with_different_task_lists(experiment: Path) -> None:
    _write_run(
        experiment / "runs" / "cddqn" / "seed9" / "results.npz",
        "cddqn",
        9,
        train=TRAIN[:3] + ["west/red"],
    )
    with pytest.raises(report.ReportError, match="'cddqn' has results files with different task"):
        report.load_experiment(experiment)


def _small_ddqn(width: int = 8) -> Any:
    from reef_sb3 import DDQN

    return DDQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [width]}, device="cpu")


def _record(seed_dir: Path, run_dir: str) -> None:
    """``seed_dir/done.json`` as the runner writes it (only the fields the report reads and
    a few others)."""
    seed_dir.mkdir(parents=True, exist_ok=True)
    state = {"method": seed_dir.parent.name, "run_dir": run_dir, "results": f"{run_dir}/r.npz"}
    (seed_dir / "done.json").write_text(json.dumps(state))


def test_memory_table_reads_the_recorded_models(tmp_path: Path) -> None:
    """The runner's layout, ``runs/<method>/seed_<s>/<algo>/<env>_1/``; the models measured are
    those ``done.json`` records (as written by ``reef-experiment run --out elsewhere/exp`` from
    another directory, or with an absolute path where the folder has been moved since), never
    a decoy model elsewhere in the folder; runs without a usable record are named."""
    from reef_sb3.moe import MixtureOfExperts

    env = "ReefGrid-Fixed-v0"
    exp = tmp_path / "exp"
    run_dirs = {}
    for method, algo in (("cddqn", "ddqn"), ("moe", "moe")):
        for seed in range(3):
            run_dir = exp / "runs" / method / f"seed_{seed}" / algo / f"{env}_1"
            _write_run(run_dir / "results.npz", method, seed, env)
            run_dirs[method, seed] = run_dir
    # cDDQN seed 0: no record, a (decoy) model next to its results, the first one rglob finds
    _small_ddqn(16).save(run_dirs["cddqn", 0] / f"{env}.zip")
    # cDDQN seed 1: recorded (relative to the runner's working directory), plus a decoy above
    _record(exp / "runs/cddqn/seed_1", f"elsewhere/exp/runs/cddqn/seed_1/ddqn/{env}_1")
    cddqn = _small_ddqn(8)
    cddqn.save(run_dirs["cddqn", 1] / f"{env}.zip")
    _small_ddqn(16).save(exp / "runs/cddqn/seed_1" / f"{env}.zip")
    _record(exp / "runs/cddqn/seed_2", str(run_dirs["cddqn", 2]))  # recorded, not needed
    # MoE seed 0: the record names a run folder without a model; a decoy mixture in its folder
    _record(exp / "runs/moe/seed_0", f"{exp}/runs/moe/seed_0/moe/{env}_2")
    MixtureOfExperts([([float(i)], _small_ddqn()) for i in range(3)]).save(
        run_dirs["moe", 0] / f"{env}.zip"
    )
    # MoE seed 1: recorded with the absolute path of a folder since moved; seed 2: no record
    _record(exp / "runs/moe/seed_1", f"/old/place/exp/runs/moe/seed_1/moe/{env}_1")
    moe_path = run_dirs["moe", 1] / f"{env}.zip"
    MixtureOfExperts([([float(i)], _small_ddqn()) for i in range(4)]).save(moe_path)

    data = report.load_experiment(exp)
    rows = {r.method: r for r in report.memory_table(data)}
    n_cddqn = sum(p.numel() for p in cddqn.q_net.parameters())
    assert n_cddqn == 4 * 8 + 8 + 8 * 2 + 2
    assert rows["cddqn"].model_path == run_dirs["cddqn", 1] / f"{env}.zip"
    assert rows["cddqn"].parameters == n_cddqn
    assert rows["cddqn"].disk_bytes == rows["cddqn"].model_path.stat().st_size
    # the runs without a record are unfinished: left out of the report, and said so
    unfinished = "left out, unfinished (no done.json yet): runs/cddqn/seed_0, runs/moe/seed_2"
    assert any(note.startswith(unfinished) for note in data.notes), data.notes
    assert [r.seed for r in data.runs["cddqn"]] == [1, 2]
    assert [r.seed for r in data.runs["moe"]] == [0, 1]
    assert "no run record" not in rows["cddqn"].note
    assert rows["moe"].model_path == moe_path
    assert rows["moe"].parameters == 4 * n_cddqn
    assert rows["moe"].disk_bytes == MixtureOfExperts.disk_size_bytes(moe_path)
    assert f"seed 0: recorded model {exp}/runs/moe/seed_0/moe/{env}_2/{env}.zip" in rows["moe"].note

    summary = report.write_report(exp, reps=50, seed=SEED).read_text()
    assert f"| moe | {4 * n_cddqn:,} (4.00x cDDQN) |" in summary
    assert unfinished in summary
    block = summary.split("### Memory:")[1].split("###")[0]
    assert "ratio 4.00" in block and "**agrees**" in block


def test_memory_table_without_records_measures_nothing(experiment: Path) -> None:
    _small_ddqn().save(experiment / "runs" / "cddqn" / "seed0" / "ReefGrid-Fixed-v0.zip")
    data = report.load_experiment(experiment)
    rows = {r.method: r for r in report.memory_table(data)}
    assert rows["cddqn"] == report.MemoryRow(
        "cddqn",
        None,
        None,
        None,
        "no run record (runs/cddqn/seed_<s>/done.json) for seed(s) 0, 1, 2",
    )
    summary = report.write_report(experiment, reps=20, seed=SEED).read_text()
    assert "| cddqn | not available | not available | - |" in summary
    assert "- moe: no run record (runs/moe/seed_<s>/done.json) for seed(s) 0, 1, 2" in summary
    assert "model files not available" in summary.split("### Memory:")[1]


@pytest.mark.parametrize(
    ("env_id", "claim", "verdict"),
    [
        ("ReefGrid-Random-v0", "Minigrid random: MoE slightly better on the training", "agrees"),
        ("ReefGrid-Random-v0", "Minigrid random: MoE much worse than cDDQN on the test", "agrees"),
        ("ReefAUV-v0", "AUV: similar asymptotic performance", "does not agree"),
        ("ReefAUV-v0", "AUV: both methods slightly lower on the test", "does not agree"),
    ],
)
def test_findings_are_picked_by_env_id(
    tmp_path: Path, env_id: str, claim: str, verdict: str
) -> None:
    for method in ("cddqn", "moe"):
        for seed in range(3):
            _write_run(tmp_path / "runs" / method / str(seed) / "results.npz", method, seed, env_id)
    text = report.write_report(tmp_path, reps=50, curve_reps=50, poi_reps=50, seed=SEED).read_text()
    assert "Minigrid fixed" not in text
    block = text.split(f"### {claim}")[1].split("###")[0]
    assert f"**{verdict}**" in block
    assert "measured:" in block and any(ch.isdigit() for ch in block.split("measured:")[1])


def _experiment_on(tmp_path: Path, env_id: str, manifest: dict[str, Any] | None) -> Path:
    for method in ("cddqn", "moe"):
        for seed in range(3):
            _write_run(tmp_path / "runs" / method / str(seed) / "results.npz", method, seed, env_id)
    if manifest is not None:
        (tmp_path / "experiment.json").write_text(json.dumps(manifest))
    return tmp_path


@pytest.mark.parametrize(
    ("env_id", "name", "claims", "absent"),
    [
        (
            "ReefGrid-Fixed-v0",
            "auv",
            ["AUV: similar asymptotic performance", "Memory: the AUV MoE holds 20 Q-networks"],
            "Minigrid",
        ),
        (
            "ReefAUV-Random-v0",
            "minigrid-fixed",
            ["Minigrid fixed: MoE solves", "Memory: the MoE holds one Q-network per train task"],
            "AUV",
        ),
    ],
)
def test_findings_are_keyed_by_experiment_name(
    tmp_path: Path, env_id: str, name: str, claims: list[str], absent: str
) -> None:
    """experiment.json's name picks the findings, whatever the env id's substrings say."""
    directory = _experiment_on(tmp_path, env_id, {"name": name, "preset": "quick"})
    text = report.write_report(directory, reps=20, seed=SEED).read_text()
    findings = text.split("## The paper's findings")[1]
    for claim in claims:
        assert f"### {claim}" in findings
    assert f"### {absent}" not in findings


@pytest.mark.parametrize(
    ("env_id", "manifest", "claim"),
    [
        ("ReefGrid-Fixed-v0", None, "### Minigrid fixed: MoE solves"),
        ("ReefAUV-v0", {"preset": "quick"}, "### AUV: similar asymptotic performance"),
        ("MyReefAUV-Fixed-v0", None, "### (no paper finding for env id 'MyReefAUV-Fixed-v0')"),
        ("ReefAUV-v0", {"name": "auv-night"}, "### (no paper finding for experiment 'auv-night')"),
    ],
)
def test_findings_without_a_known_name(
    tmp_path: Path, env_id: str, manifest: dict[str, Any] | None, claim: str
) -> None:
    """No name: the experiment whose env id is the results' env id exactly; an env id of no
    experiment, or a name not in the table, gets no paper finding (only the memory one)."""
    data = report.load_experiment(_experiment_on(tmp_path, env_id, manifest))
    splits = data.splits()
    matrices = {s: {m: data.score_matrix(m, s) for m in data.methods} for s in splits}
    curves = {}
    finals = {}
    for split in splits:
        points, cis = report.iqm_curves(matrices[split], 10, SEED)
        curves[split] = {m: (points[m], cis[m]) for m in data.methods}
        finals[split] = report.final_iqm({m: v[..., -1] for m, v in matrices[split].items()}, 10, 0)
    poi = {s: report.Estimate(0.5, 0.4, 0.6) for s in splits}
    success = {s: dict.fromkeys(data.methods, 1.0) for s in splits}
    findings = report.check_findings(data, curves, finals, poi, success, [])
    text = "\n".join(f"### {f.claim}" for f in findings)
    assert claim in text
    assert findings[-1].claim.startswith("Memory:")
    if "no paper finding" in claim:
        assert len(findings) == 2 and findings[0].verdict.startswith("inconclusive (unknown")


@pytest.mark.parametrize(
    "module", ["loading", "stats", "memory", "findings", "plots", "summary", "command"]
)
def test_each_submodule_is_importable(module: str) -> None:
    """Each submodule imports, documents itself and defines the functions and classes it
    exports; the package re-exports the former module's names."""
    mod = importlib.import_module(f"reef_sb3.experiments.report.{module}")
    assert mod.__doc__ and mod.__all__
    for name in mod.__all__:
        obj = getattr(mod, name)
        if callable(obj):  # defined here, not re-exported from a sibling
            assert obj.__module__ == mod.__name__, name
    former = ["CDDQN", "MOE", "Estimate", "final_iqm", "interval_estimates", "iqm_curves", "main"]
    assert all(hasattr(report, name) for name in [*report.__all__, *former])
