"""``reef-experiment generalise`` and ``transfer``: a tiny trained AUV experiment on a grid of
currents and on ``reef_auv/dynamic`` paired with its training set, the results files, the
figures and summaries consistent with them, the paired episodes, re-runs, and the errors."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from rliable import metrics

from reef_sb3.evaluation import MultiTaskEvaluator, load_results
from reef_sb3.evaluation.seeding import EPISODE_SEEDING, episode_seeds
from reef_sb3.experiments.cli import main
from reef_sb3.experiments.generalise import iqm_differences
from reef_sb3.experiments.runner import make_plan, prepare, run_job
from reef_sb3.experiments.transfer import paired_difference
from reef_sb3.tasks import TaskSet, task_set

# 0.5 m/s and 1 m/s towards N, E, S, W, and still water: 9 cells x 4 types
GRID = ["--magnitudes", "0", "0.5", "1", "--directions-step", "90", "--episodes", "1"]
FAST = ["--reps", "200", "--cell-reps", "50"]
TYPES = ("red", "blue", "green", "black")


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    """Two seeds of cDDQN and of the MoE, 200 steps per policy (no learning: the policies are
    their initial networks), trained through the runner in this process."""
    out = tmp_path_factory.mktemp("generalise") / "auv"
    plan = make_plan("auv", "quick", out=out, steps=200, seeds=2, eval_freq=200, episodes=1)
    prepare(plan)
    for job in plan.jobs():
        assert run_job(job)["status"] == "done", (Path(job.root) / "train.log").read_text()
    return out


@pytest.fixture(scope="module")
def generalised(experiment) -> Path:
    status = main(["generalise", str(experiment), *GRID, *FAST, "--workers", "2"])
    assert status == 0
    return experiment / "generalise-full"


def cell_of(context: np.ndarray) -> tuple[float, float]:
    """(magnitude [m/s], compass bearing [deg]) of a context's current, rounded."""
    magnitude = round(math.hypot(context[0], context[1]), 4)
    bearing = round(math.degrees(math.atan2(context[0], context[1])) % 360.0, 2) % 360.0
    return magnitude, bearing if magnitude else 0.0


def per_cell(files: list[Path]) -> dict[tuple[float, float], np.ndarray]:
    """{cell: (runs, 4 types) per-task mean returns}, recomputed from the results files."""
    runs = [load_results(p) for p in files]
    cells: dict[tuple[float, float], list[list[float]]] = {}
    for r in runs:
        means = r.task_means()[-1]
        by_cell: dict[tuple[float, float], list[float]] = {}
        for context, mean in zip(r.contexts, means, strict=True):
            by_cell.setdefault(cell_of(context), []).append(float(mean))
        for cell, values in by_cell.items():
            cells.setdefault(cell, []).append(values)
    return {cell: np.array(values) for cell, values in cells.items()}


def approx3(value: float) -> object:
    """``value`` as the summary prints it (3 significant digits)."""
    return pytest.approx(value, rel=5e-3, abs=0.01)


def summary_value(summary: str, region: str, column: int) -> float:
    """The point value of ``column`` (0: cDDQN, 1: MoE, 2: difference) in ``region``'s row."""
    row = next(line for line in summary.splitlines() if line.startswith(f"| {region}"))
    return float(row.split("|")[3 + column].split("[")[0])


def test_results_files_hold_the_grid(generalised):
    files = sorted(generalised.glob("*.npz"))
    assert [p.name for p in files] == [
        f"{m}_seed_{s}.npz" for m in ("cddqn", "moe") for s in (0, 1)
    ]
    for path in files:
        r = load_results(path)
        assert r.env_id == "ReefAUV-v0" and r.returns.shape == (1, 36, 1)
        assert r.timesteps.tolist() == [200]
        cells = [cell_of(c) for c in r.contexts[::4]]
        assert cells == [(0.0, 0.0)] + [(m, b) for m in (0.5, 1.0) for b in (0, 90, 180, 270)]
        assert np.array_equal(r.contexts[:4, 3:], np.eye(4))  # one type of interest each
        east = r.contexts[r.task_names.tolist().index("0.5mps@90deg/red")]
        assert np.allclose(east[:3], [0.5, 0.0, 0.0])  # flowing towards east = world +x
        # the training contexts (still water, 0.5 m/s towards N/E/S/W) are the "train" split
        assert r.names("train") == [n for n in r.task_names if n.startswith(("still", "0.5"))]


def test_figures_and_summary_agree_with_the_results_files(generalised):
    for stem in ("polar_iqm", "polar_iqm_by_type"):
        for ext in ("png", "pdf"):
            assert (generalised / f"{stem}.{ext}").stat().st_size > 10_000
    scores = {m: per_cell(sorted(generalised.glob(f"{m}_seed_*.npz"))) for m in ("cddqn", "moe")}
    with (generalised / "cells.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 9 * 5  # (cddqn, moe, difference) x cells x (all + 4 types)
    for row in rows:
        cell = (float(row["magnitude_mps"]), float(row["direction_deg"]))
        iqm = float(row["iqm"])
        if row["key"] == "cddqn-moe":
            expected = [metrics.aggregate_iqm(_select(scores[m][cell], row)) for m in scores]
            assert iqm == pytest.approx(expected[0] - expected[1], rel=1e-5, abs=1e-3)
        else:
            expected = metrics.aggregate_iqm(_select(scores[row["key"]][cell], row))
            assert iqm == pytest.approx(expected, rel=1e-5, abs=1e-3)
        if row["organism"] == "all":
            assert float(row["ci_low"]) <= float(row["ci_high"])
    summary = (generalised / "summary.md").read_text()
    regions = {"interpolation": lambda m: m <= 0.5, "extrapolation": lambda m: m > 0.5}
    for name, inside in regions.items():
        values = []
        for column, method in enumerate(scores):
            region = np.concatenate([v for c, v in scores[method].items() if inside(c[0])], 1)
            values.append(metrics.aggregate_iqm(region))
            assert summary_value(summary, name, column) == approx3(values[-1])
        assert summary_value(summary, name, 2) == approx3(values[0] - values[1])
    assert "| training currents | 5 |" in summary and "| interpolation (≤ 0.5 m/s) | 5 |" in summary
    assert "9 cells (still water is one cell" in summary


def _select(matrix: np.ndarray, row: dict[str, str]) -> np.ndarray:
    """The (runs, types) matrix of a cell, or its column for one type."""
    if row["organism"] == "all":
        return matrix
    t = TYPES.index(row["organism"])
    return matrix[:, t : t + 1]


def test_a_rerun_skips_evaluated_runs_and_refuses_another_grid(generalised, experiment, capsys):
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in generalised.glob("*.npz")}
    redo = generalised / "moe_seed_1.npz"
    redo.unlink()  # evaluated again, in this process: the same episodes, the same returns
    assert main(["generalise", str(experiment), *GRID, *FAST, "--seeds", "0", "1"]) == 0
    out = capsys.readouterr().out
    assert out.count("already evaluated") == 3 and "moe_seed_1: 36 tasks x 1 episodes" in out
    assert {p.name: p.read_bytes() for p in generalised.glob("*.npz") if p != redo} == {
        k: v for k, v in before.items() if k != redo.name
    }
    with np.load(redo) as new, np.load(io.BytesIO(before[redo.name])) as old:
        assert np.array_equal(new["returns"], old["returns"])
    assert main(["generalise", str(experiment), *GRID[:-1], "2", *FAST]) == 2
    assert "holds another evaluation" in capsys.readouterr().err


def error(capsys, *argv: str) -> str:
    """The one-line error of a command that must exit with status 2."""
    capsys.readouterr()
    assert main(["generalise", *argv]) == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith("reef-experiment generalise: error: ") and "\n" not in message
    return message


def test_bad_input_is_one_line_and_exit_status_2(experiment, tmp_path, capsys):
    assert "not an experiment folder" in error(capsys, str(tmp_path))
    grid = tmp_path / "grid"
    grid.mkdir()
    (grid / "experiment.json").write_text(json.dumps({"env_id": "ReefGrid-Fixed-v0"}))
    assert "on ReefGrid-Fixed-v0, not ReefAUV-v0" in error(capsys, str(grid))
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "experiment.json").write_text((experiment / "experiment.json").read_text())
    assert "no finished runs" in error(capsys, str(empty))
    assert "no finished runs" in error(capsys, str(experiment), "--seeds", "7,")
    for bad in ("-0.5", "5.5"):
        message = error(capsys, str(experiment), "--magnitudes", "0", bad)
        assert re.search(r"must lie in \[0, 5\] m/s .* got \[-?[0-9.]+\]", message)
    assert "divisor of 360" in error(capsys, str(experiment), "--directions-step", "7")
    assert "--episodes must be >= 1" in error(capsys, str(experiment), "--episodes", "0")


# -- reef-experiment transfer: the training set and a paired set ------------------------------
DYNAMIC = ["--tasks", "reef_auv/dynamic", "--episodes", "2", "--reps", "200"]


@pytest.fixture(scope="module")
def transferred(experiment) -> Path:
    assert main(["transfer", str(experiment), *DYNAMIC, "--workers", "2"]) == 0
    return experiment / "transfer-reef_auv-dynamic"


def table_row(summary: str, label: str) -> list[str]:
    """The cells of the summary's table row that starts with ``label``."""
    row = next(line for line in summary.splitlines() if line.startswith(f"| {label} |"))
    return [cell.strip() for cell in row.strip("|").split("|")]


def point(cell: str) -> float:
    """The point value of a ``value [low, high]`` cell."""
    return float(cell.split("[")[0])


def test_transfer_summary_agrees_with_the_results_files(transferred):
    train, dynamic = task_set("reef_auv/train"), task_set("reef_auv/dynamic")
    assert TaskSet.from_yaml(transferred / "tasks.yaml") == dynamic
    for ext in ("png", "pdf"):
        assert (transferred / f"transfer_iqm.{ext}").stat().st_size > 10_000
    summary = (transferred / "summary.md").read_text()
    scores = {}
    for method, label in (("cddqn", "cDDQN"), ("moe", "MoE")):
        runs = [load_results(transferred / f"{method}_seed_{s}.npz") for s in (0, 1)]
        for r in runs:
            assert r.returns.shape == (1, 40, 2)
            assert r.names("train") == r.names("test") == list(train.names)
            assert np.array_equal(r.contexts[:20], r.contexts[20:])  # same mean currents
        scores[method] = {
            s: np.stack([r.task_means(s)[-1] for r in runs]) for s in ("train", "test")
        }
        cells = table_row(summary, label)
        constant, varying = (metrics.aggregate_iqm(scores[method][s]) for s in ("train", "test"))
        assert cells[1] == "2"
        assert point(cells[2]) == approx3(constant) and point(cells[3]) == approx3(varying)
        assert point(cells[4]) == approx3(varying - constant)
        for cell in cells[2:5]:
            low, high = (float(x) for x in cell.split("[")[1].rstrip("]").split(","))
            assert low <= point(cell) <= high
        rates = [np.mean([r.scores(s, "successes") for r in runs]) for s in ("train", "test")]
        assert [float(c) for c in cells[6:8]] == pytest.approx(rates, abs=5e-4)
    difference = table_row(summary, "cDDQN − MoE")
    for column, split in ((2, "train"), (3, "test")):
        iqms = [metrics.aggregate_iqm(scores[m][split]) for m in ("cddqn", "moe")]
        assert point(difference[column]) == approx3(iqms[0] - iqms[1])
    with (transferred / "tasks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 20
    for row in rows:
        j = train.names.index(row["task"])
        for split in ("train", "test"):
            expected = metrics.aggregate_iqm(scores[row["method"]][split][:, j : j + 1])
            assert float(row[f"iqm_{split}"]) == pytest.approx(expected, rel=1e-5, abs=1e-3)


def test_transfer_pairs_episodes_by_seed_and_organisms(transferred):
    r = load_results(transferred / "moe_seed_0.npz")
    seeds = {
        s: episode_seeds(int(r.eval_seed), r.names(s), r.n_episodes) for s in ("train", "test")
    }
    assert r.episode_seeding == EPISODE_SEEDING and np.array_equal(seeds["train"], seeds["test"])
    # the evaluator's envs: episode 0 of north/red in both sets, side by side in one batch
    train, dynamic = task_set("reef_auv/train"), task_set("reef_auv/dynamic")
    evaluator = MultiTaskEvaluator("ReefAUV-v0", train, dynamic, n_eval_episodes=1)
    pair = [train.get("north/red"), dynamic.get("north/red")]
    venv = evaluator.make_vec_env(pair)
    seed = int(evaluator.episode_seeds[train.names.index("north/red"), 0])
    assert seed == int(evaluator.episode_seeds[20 + dynamic.names.index("north/red"), 0])
    venv.seed([seed, seed])
    venv.reset()
    fields = venv.unwrapped.organisms
    assert np.array_equal(fields.x[0], fields.x[1]) and np.array_equal(fields.y[0], fields.y[1])
    for _ in range(5):
        venv.step(np.zeros(2, dtype=np.int64))
    constant, varying = venv.get_attr("context")
    assert np.allclose(constant[:3], [0.0, 0.5, 0.0]) and not np.allclose(varying[:2], [0.0, 0.5])
    venv.close()


def test_transfer_rerun_and_bad_input(transferred, experiment, tmp_path, capsys):
    capsys.readouterr()
    assert main(["transfer", str(experiment), *DYNAMIC]) == 0
    assert capsys.readouterr().out.count("already evaluated") == 4

    def transfer_error(*argv: str) -> str:
        capsys.readouterr()
        assert main(["transfer", str(experiment), *argv]) == 2
        message = capsys.readouterr().err.strip()
        assert message.startswith("reef-experiment transfer: error: ") and "\n" not in message
        return message

    assert "unknown task set 'nope' for --tasks" in transfer_error("--tasks", "nope")
    assert "contexts of length 6, not ReefAUV-v0's 7" in transfer_error(
        "--tasks", "reef_grid/train"
    )
    assert "does not pair with the runs' training set" in transfer_error("--tasks", "reef_auv/test")
    assert "nothing to compare" in transfer_error("--tasks", "reef_auv/train")
    stronger = task_set("reef_auv/dynamic").to_dict()
    stronger["options"]["current_variation"]["sigma"] = 0.5
    path = tmp_path / "dynamic.yaml"
    path.write_text(yaml.safe_dump(stronger))
    assert "holds another version of reef_auv/dynamic" in transfer_error("--tasks", str(path))
    assert "--episodes must be >= 1" in transfer_error("--tasks", str(path), "--episodes", "0")


def test_paired_difference_bootstraps_the_pairs():
    rng = np.random.default_rng(0)
    y = rng.normal(0.0, 100.0, (5, 20))
    e = paired_difference(y + 10.0, y, reps=200)  # every paired resample differs by 10
    assert (e.value, e.lower, e.upper) == pytest.approx((10.0, 10.0, 10.0))
    loose = iqm_differences({"d": (y + 10.0, y)}, reps=200)["d"]  # independent: wide
    assert loose.upper - loose.lower > 20.0
