"""``reef-experiment generalise DIR``: evaluate an AUV experiment's trained runs on a grid of
currents and compare how cDDQN and the MoE generalise over them.

``DIR`` is a folder written by ``reef-experiment run auv`` (:mod:`reef_sb3.experiments.runner`):
``DIR/experiment.json`` and one ``DIR/runs/<method>/seed_<s>/done.json`` per finished run. The
final model of each run (``<run>/ReefAUV-v0.zip``, the run folder its ``done.json`` records)
is found and loaded as ``reef-enjoy --run-dir`` does (:func:`reef_sb3.zoo.enjoy_run.find_run`,
:func:`~reef_sb3.zoo.enjoy_run.load_model`) and played greedily, on envs built like the run's
(:func:`~reef_sb3.zoo.enjoy_run.run_env`), by the batched
:class:`~reef_sb3.evaluation.MultiTaskEvaluator` (the vehicles of a batch in one
``ReefAUVVecEnv`` world) on every task of the grid:

- **current** (world frame, m/s, horizontal): magnitude ``m`` in ``--magnitudes`` and direction
  ``b`` every ``--directions-step`` degrees from 0; ``b`` is the compass bearing the water flows
  *towards*, clockwise from north (world +y): 0 = north (+y), 90 = east (+x), so the current is
  ``(m sin b, m cos b, 0)`` (:func:`reef_sb3.tasks.current_vector`, the convention of the
  built-in task sets' names). Magnitude 0 has no direction: it is one cell, evaluated once, not
  once per direction.
- **organism type of interest**: each of the four one-hot masks (red, blue, green, black).

A *cell* is one current; it holds four *tasks* (one per type), each played ``--episodes``
episodes (the evaluator's per-episode seeds, seed 0: every run plays the same episodes).

Files, in ``--out`` (default ``DIR/generalise-<preset>``):

================================  ===========================================================
``<method>_seed_<s>.npz``         one row holding every grid task's episodes, per run, in the
                                  :mod:`reef_sb3.evaluation.results` format (split ``train``
                                  for a task whose context is a training context, else
                                  ``test``); a run whose file exists is not evaluated again,
                                  so re-running the command redoes only the analysis
``polar_iqm.{png,pdf}``           polar heatmaps of the cells' IQMs, one panel per method and
                                  one of cDDQN − MoE (:mod:`.generalise_plots`)
``polar_iqm_by_type.{png,pdf}``   the same per organism type (point IQMs)
``cells.csv``                     per cell: IQM and 95 % CI of each method and of the
                                  difference over the four types, and each type's point IQM
``summary.md``                    IQM [95 % CI] per method and of cDDQN − MoE on the training
                                  currents, on the interpolation region (|c| <= the largest
                                  training magnitude, 0.5 m/s, still water included), on the
                                  extrapolation region (stronger currents) and per magnitude
================================  ===========================================================

Scores and aggregation are the report's (:mod:`reef_sb3.experiments.report`): a task's score is
its mean return over episodes; a set of tasks is the ``(runs x tasks)`` matrix over seeds, its
IQM (``rliable.metrics.aggregate_iqm``) with a 95 % stratified-bootstrap CI from
:func:`~reef_sb3.experiments.report.final_iqm` (numpy's global seed set before each call). The
difference cDDQN − MoE is IQM(cDDQN) − IQM(MoE) with a CI from the same bootstrap over both
methods' runs (:func:`~reef_sb3.experiments.report.interval_estimates` in its tuple form). Each
task weighs the same, so in a region the still-water cell counts as one direction of one ring.

Exit status: 0 done; 2 bad input (one line on stderr: not an experiment folder, an experiment
not on ``ReefAUV-v0``, no finished runs, bad magnitudes or direction step, a results file of
another grid in ``--out``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reef_sb3.evaluation.results import load_results
from reef_sb3.experiments.replay import (
    CONTEXT_ATOL,
    DIFFERENCE,
    ENV_ID,
    EVAL_SEED,
    EvalJob,
    GeneraliseError,
    RunRef,
    check_experiment,
    evaluate_job,
    evaluate_runs,
    find_runs,
    iqm_difference,
    iqm_differences,
    is_training,
    open_run,
    seed_list,
    training_contexts,
    training_set,
)
from reef_sb3.experiments.report import CDDQN, MOE, Estimate, final_iqm
from reef_sb3.experiments.specs import METHODS
from reef_sb3.tasks import (
    AUV_MAX_CURRENT,
    ORGANISM_TYPES,
    Task,
    TaskSet,
    current_vector,
)

__all__ = [
    "PRESETS",
    "Analysis",
    "Cell",
    "CurrentGrid",
    "EvalJob",
    "GeneraliseError",
    "GridPreset",
    "RunRef",
    "analyse",
    "build_parser",
    "evaluate_job",
    "evaluate_runs",
    "find_runs",
    "grid_job",
    "iqm_difference",
    "iqm_differences",
    "main",
    "open_run",
    "seed_list",
    "training_contexts",
    "training_set",
    "write_report",
]


@dataclass(frozen=True)
class GridPreset:
    """Default grid and budget of a preset.

    :param directions_step: degrees between directions.
    :param magnitudes: current magnitudes [m/s].
    :param episodes: episodes per task (per cell and organism type).
    """

    directions_step: float
    magnitudes: tuple[float, ...]
    episodes: int


PRESETS: dict[str, GridPreset] = {
    "quick": GridPreset(45.0, (0.0, 0.5, 1.0), 2),
    "full": GridPreset(15.0, (0.0, 0.25, 0.5, 0.75, 1.0), 15),
}
"""``--preset``: ``quick`` (17 cells, 2 episodes: minutes) and ``full`` (97 cells)."""


# -- the grid -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One current of the grid.

    :param magnitude: speed of the water [m/s].
    :param direction_deg: compass bearing it flows towards [deg] (0 = north = world +y,
        90 = east = world +x); 0 when ``magnitude`` is 0.
    """

    magnitude: float
    direction_deg: float

    @property
    def name(self) -> str:
        """``"still"`` or e.g. ``"0.5mps@45deg"``."""
        if self.magnitude == 0.0:
            return "still"
        return f"{self.magnitude:g}mps@{self.direction_deg:g}deg"

    @property
    def current(self) -> np.ndarray:
        """(3,) float32 world-frame current [m/s]."""
        return current_vector(self.magnitude, self.direction_deg)


@dataclass(frozen=True)
class CurrentGrid:
    """Currents x organism types to evaluate.

    :param magnitudes: sorted distinct magnitudes [m/s] in ``[0, AUV_MAX_CURRENT]``.
    :param directions_deg: compass bearings [deg] (see :class:`Cell`), ``0, step, 2 step, ...``.
    """

    magnitudes: tuple[float, ...]
    directions_deg: tuple[float, ...]

    @classmethod
    def build(cls, magnitudes: Sequence[float], directions_step: float) -> CurrentGrid:
        """The grid of ``magnitudes`` [m/s] and directions every ``directions_step`` degrees.

        :raises GeneraliseError: no magnitude, a negative one or one above the env's bound
            (:data:`~reef_sb3.tasks.AUV_MAX_CURRENT`, per component; direction 0 puts the whole
            magnitude on world y), or a step that is not positive or does not divide 360.
        """
        values = sorted({float(m) for m in magnitudes})
        if not values:
            raise GeneraliseError("--magnitudes needs at least one value")
        bad = [m for m in values if not 0.0 <= m <= AUV_MAX_CURRENT]
        if bad:
            raise GeneraliseError(
                f"--magnitudes must lie in [0, {AUV_MAX_CURRENT:g}] m/s (ReefAUV-v0's bound on a "
                f"current component), got {bad}"
            )
        step = float(directions_step)
        count = 360.0 / step if step > 0 else 0.0
        if not (step > 0 and abs(count - round(count)) < 1e-9):
            raise GeneraliseError(
                f"--directions-step must be a positive divisor of 360 degrees, got {step:g}"
            )
        return cls(tuple(values), tuple(step * k for k in range(round(count))))

    @property
    def cells(self) -> tuple[Cell, ...]:
        """The currents, by magnitude then direction; magnitude 0 once."""
        return tuple(
            cell
            for m in self.magnitudes
            for cell in (
                [Cell(0.0, 0.0)] if m == 0.0 else [Cell(m, d) for d in self.directions_deg]
            )
        )

    def task_set(self) -> TaskSet:
        """The grid's tasks, ``"<cell>/<type>"``, cell-major then :data:`ORGANISM_TYPES`;
        contexts ``(c_x, c_y, 0, one-hot type)``."""
        masks = np.eye(len(ORGANISM_TYPES), dtype=np.float32)
        tasks = [
            Task(f"{cell.name}/{organism}", np.concatenate([cell.current, mask]))
            for cell in self.cells
            for organism, mask in zip(ORGANISM_TYPES, masks, strict=True)
        ]
        return TaskSet("generalise/grid", tasks)


# -- the experiment -------------------------------------------------------------------------
def grid_job(
    run: RunRef, grid: CurrentGrid, train: np.ndarray, episodes: int, path: Path
) -> EvalJob:
    """The job of ``run`` on ``grid``: split ``train`` for the tasks whose context is one of
    ``train`` ((k, 7) training contexts), else ``test``."""
    tasks = grid.task_set()
    splits = np.where(is_training(tasks.contexts, train), "train", "test")
    return EvalJob(run, (tasks,), tuple(splits.tolist()), episodes, path)


@dataclass
class Analysis:
    """Every estimate of the report.

    :param grid: the grid.
    :param seeds: ``{method: [seed, ...]}``.
    :param returns: ``{method: (runs, cells, types)}`` per-task mean returns.
    :param successes: ``{method: (runs, cells, types)}`` per-task success rates.
    :param cells: ``{method or DIFFERENCE: [Estimate per cell]}`` over the four types.
    :param by_type: ``{method or DIFFERENCE: (cells, types)}`` point IQMs per type.
    :param regions: ``{region: {method or DIFFERENCE: Estimate}}``.
    :param region_cells: ``{region: (cells,) bool mask}``.
    :param train_cells: (cells,) bool, the cells that are training currents.
    :param threshold: the largest training current magnitude [m/s].
    :param reps: bootstrap repetitions of the regions; ``cell_reps``: of the cells.
    """

    grid: CurrentGrid
    seeds: dict[str, list[int]]
    returns: dict[str, np.ndarray]
    successes: dict[str, np.ndarray]
    cells: dict[str, list[Estimate]]
    by_type: dict[str, np.ndarray]
    regions: dict[str, dict[str, Estimate]]
    region_cells: dict[str, np.ndarray]
    train_cells: np.ndarray
    threshold: float
    reps: int
    cell_reps: int

    @property
    def methods(self) -> list[str]:
        """The methods, cDDQN first."""
        return list(self.returns)

    @property
    def compared(self) -> bool:
        """Whether both cDDQN and the MoE are present (then the difference is estimated)."""
        return CDDQN in self.returns and MOE in self.returns


def _region_masks(grid: CurrentGrid, train_cells: np.ndarray, threshold: float) -> dict:
    magnitude = np.array([c.magnitude for c in grid.cells])
    masks = {
        "training currents": train_cells,
        f"interpolation (≤ {threshold:g} m/s)": magnitude <= threshold + CONTEXT_ATOL,
        f"extrapolation (> {threshold:g} m/s)": magnitude > threshold + CONTEXT_ATOL,
    }
    masks.update({f"magnitude {m:g} m/s": magnitude == m for m in grid.magnitudes})
    return {name: mask for name, mask in masks.items() if mask.any()}


def _estimates(matrices: dict[str, np.ndarray], compared: bool, reps: int) -> dict[str, Estimate]:
    """IQM per method of the ``(runs x tasks)`` matrices and, if ``compared``, cDDQN − MoE."""
    out = final_iqm(matrices, reps, 0)
    if compared:
        pair = {DIFFERENCE: (matrices[CDDQN], matrices[MOE])}
        out[DIFFERENCE] = iqm_differences(pair, reps)[DIFFERENCE]
    return out


def _cell_estimates(
    returns: Mapping[str, np.ndarray], compared: bool, reps: int
) -> dict[str, list[Estimate]]:
    """``{method or DIFFERENCE: [Estimate per cell]}`` of the ``(runs, cells, types)`` scores."""
    cells: dict[str, list[Estimate]] = {}
    for i in range(next(iter(returns.values())).shape[1]):
        matrices = {m: r[:, i, :] for m, r in returns.items()}
        for key, estimate in _estimates(matrices, compared, reps).items():
            cells.setdefault(key, []).append(estimate)
    return cells


def _type_points(returns: Mapping[str, np.ndarray], compared: bool) -> dict[str, np.ndarray]:
    """``{method or DIFFERENCE: (cells, types)}`` point IQMs over runs of each task."""
    from rliable import metrics

    points = {
        m: np.array([[metrics.aggregate_iqm(r[:, i, t : t + 1]) for t in range(r.shape[2])]
                     for i in range(r.shape[1])])
        for m, r in returns.items()
    }  # fmt: skip
    if compared:
        points[DIFFERENCE] = points[CDDQN] - points[MOE]
    return points


def load_scores(
    paths: Mapping[str, Sequence[Path]], grid: CurrentGrid
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per-task mean returns and success rates ``{method: (runs, cells, types)}`` of the
    results files (last row of each)."""
    shape = (len(grid.cells), len(ORGANISM_TYPES))
    returns, successes = {}, {}
    for method, files in paths.items():
        loaded = [load_results(p) for p in files]
        returns[method] = np.stack([r.task_means()[-1].reshape(shape) for r in loaded])
        successes[method] = np.stack(
            [r.task_means(metric="successes")[-1].reshape(shape) for r in loaded]
        )
    return returns, successes


def analyse(
    jobs: Sequence[EvalJob],
    grid: CurrentGrid,
    train: np.ndarray,
    reps: int = 5000,
    cell_reps: int = 1000,
) -> Analysis:
    """The estimates of the jobs' results files.

    :param grid: the jobs' grid.
    :param train: (k, 7) training contexts.
    :param reps: bootstrap repetitions of the regions' estimates.
    :param cell_reps: bootstrap repetitions of each cell's estimates.
    """
    paths: dict[str, list[Path]] = {}
    seeds: dict[str, list[int]] = {}
    for job in jobs:
        paths.setdefault(job.run.method, []).append(job.path)
        seeds.setdefault(job.run.method, []).append(job.run.seed)
    returns, successes = load_scores(paths, grid)
    compared = CDDQN in returns and MOE in returns
    currents = np.stack([c.current for c in grid.cells])
    train_currents = np.unique(train[:, :3], axis=0)
    train_cells = is_training(currents, train_currents)
    threshold = float(np.linalg.norm(train_currents, axis=1).max())

    cells = _cell_estimates(returns, compared, cell_reps)
    by_type = _type_points(returns, compared)
    masks = _region_masks(grid, train_cells, threshold)
    regions = {
        name: _estimates(
            {m: r[:, mask, :].reshape(r.shape[0], -1) for m, r in returns.items()},
            compared, reps,
        )
        for name, mask in masks.items()
    }  # fmt: skip
    return Analysis(
        grid, seeds, returns, successes, cells, by_type, regions, masks, train_cells,
        threshold, reps, cell_reps,
    )  # fmt: skip


# -- report ---------------------------------------------------------------------------------
def write_cells_csv(analysis: Analysis, path: Path) -> None:
    """``cells.csv``: one row per (key, organism, cell); ``organism`` is ``all`` (the four
    types, IQM with CI) or a type (point IQM, no CI); ``key`` a method or ``cddqn-moe``."""
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(
            ["key", "organism", "magnitude_mps", "direction_deg", "training_current", "iqm",
             "ci_low", "ci_high", "mean_success"]
        )  # fmt: skip
        for key, estimates in analysis.cells.items():
            success = analysis.successes.get(key)
            for i, (cell, e) in enumerate(zip(analysis.grid.cells, estimates, strict=True)):
                rate = "" if success is None else f"{success[:, i, :].mean():.6g}"
                row = [cell.magnitude, cell.direction_deg, int(analysis.train_cells[i])]
                out.writerow([key, "all", *row, f"{e.value:.6g}", f"{e.lower:.6g}",
                              f"{e.upper:.6g}", rate])  # fmt: skip
                for t, organism in enumerate(ORGANISM_TYPES):
                    rate = "" if success is None else f"{success[:, i, t].mean():.6g}"
                    point = f"{analysis.by_type[key][i, t]:.6g}"
                    out.writerow([key, organism, *row, point, "", "", rate])


def _header_lines(analysis: Analysis, directory: Path, episodes: int) -> list[str]:
    grid = analysis.grid
    step = 360.0 / len(grid.directions_deg)
    train = [c.name for c, t in zip(grid.cells, analysis.train_cells, strict=True) if t]
    return [
        f"# Generalisation over currents: {directory}",
        "",
        f"- env id: `{ENV_ID}`; runs: "
        + "; ".join(f"{m} seeds {s}" for m, s in analysis.seeds.items()),
        f"- grid: magnitudes {list(grid.magnitudes)} m/s x {len(grid.directions_deg)} directions "
        f"(every {step:g} deg) = {len(grid.cells)} cells (still water is one cell, not one per "
        f"direction) x {len(ORGANISM_TYPES)} organism types = "
        f"{len(grid.cells) * len(ORGANISM_TYPES)} tasks; {episodes} episode(s) per task, greedy "
        f"actions, episode seed {EVAL_SEED}",
        "- current: world frame, horizontal; direction = compass bearing the water flows "
        "towards, clockwise from north (0 = north = +y, 90 = east = +x)",
        f"- training currents: {', '.join(train) or 'none on the grid'}; interpolation: |c| <= "
        f"{analysis.threshold:g} m/s (the largest training magnitude), extrapolation: stronger",
        "- score: a task's mean return over its episodes; IQM over runs x tasks (rliable "
        "`aggregate_iqm`), 95 % stratified-bootstrap CIs (percentile), "
        f"{analysis.reps} reps (regions), {analysis.cell_reps} reps (cells, `cells.csv`), numpy "
        "global seed 0 before each rliable call; cDDQN − MoE: the IQMs' difference, its CI from "
        "the same bootstrap of both methods' runs",
    ]


def _region_table(analysis: Analysis) -> list[str]:
    """The regions' table: IQM per method, the difference, the cells whose difference CI
    excludes 0, mean success rates."""
    keys = analysis.methods + ([DIFFERENCE] if analysis.compared else [])
    heads = [f"{k} IQM [95 % CI]" for k in analysis.methods]
    if analysis.compared:
        heads += ["cDDQN − MoE [95 % CI]", "cells cDDQN / MoE better"]
    heads += [f"{m} success" for m in analysis.methods]
    lines = ["| region | cells | " + " | ".join(heads) + " |", "|---" * (2 + len(heads)) + "|"]
    for region, estimates in analysis.regions.items():
        mask = analysis.region_cells[region]
        row = [region, str(int(mask.sum()))] + [estimates[k].fmt() for k in keys]
        if analysis.compared:
            diffs = [e for e, m in zip(analysis.cells[DIFFERENCE], mask, strict=True) if m]
            row.append(f"{sum(e.lower > 0 for e in diffs)} / {sum(e.upper < 0 for e in diffs)}")
        row += [f"{analysis.successes[m][:, mask, :].mean():.3f}" for m in analysis.methods]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def write_report(analysis: Analysis, directory: Path, out: Path, episodes: int) -> Path:
    """Write the figures, ``cells.csv`` and ``summary.md`` into ``out``; return the summary."""
    from reef_sb3.experiments.generalise_plots import plot_by_type, plot_polar

    figures = plot_polar(analysis, out) + plot_by_type(analysis, out)
    write_cells_csv(analysis, out / "cells.csv")
    lines = _header_lines(analysis, directory, episodes) + ["", "## Regions", ""]
    lines += _region_table(analysis)
    lines += [
        "",
        "Cells cDDQN / MoE better: cells whose cDDQN − MoE CI lies above / below 0; success: "
        "mean success rate over runs x tasks x episodes.",
        "",
        "## Files",
        "",
    ]
    lines += [f"- `{p.name}`" for p in figures]
    lines += ["- `cells.csv` (every cell; `organism` all: IQM with CI, a type: point IQM)"]
    stems = [f"`{m}_seed_{s}.npz`" for m, seeds in analysis.seeds.items() for s in seeds]
    lines += [f"- results files (`reef_sb3.evaluation` format): {', '.join(stems)}"]
    summary = out / "summary.md"
    summary.write_text("\n".join(lines) + "\n")
    return summary


# -- command line ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``reef-experiment generalise`` argument parser."""
    presets = "; ".join(
        f"{name}: every {p.directions_step:g} deg, magnitudes {list(p.magnitudes)}, "
        f"{p.episodes} episodes" for name, p in PRESETS.items()
    )  # fmt: skip
    parser = argparse.ArgumentParser(
        prog="reef-experiment generalise",
        description="Evaluate an AUV experiment's final cDDQN and MoE policies on a grid of "
        "currents (magnitude x direction) x organism types; rliable IQM per cell, polar "
        "heatmaps, interpolation vs extrapolation summary. Direction: compass bearing the "
        "water flows towards (0 = north = world +y, 90 = east = world +x).",
        epilog=f"presets: {presets}",
    )
    parser.add_argument("dir", metavar="DIR", type=Path, help="experiment folder (run auv)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full",
                        help="grid and episodes (default full)")  # fmt: skip
    parser.add_argument("--episodes", type=int, help="episodes per task (cell x organism type)")
    parser.add_argument("--magnitudes", type=float, nargs="+", metavar="M",
                        help="current magnitudes [m/s]")  # fmt: skip
    parser.add_argument("--directions-step", type=float, metavar="DEG",
                        help="degrees between directions (a divisor of 360)")  # fmt: skip
    parser.add_argument("--seeds", nargs="+", metavar="S",
                        help="a number N (seeds 0..N-1) or a list; default: every finished "
                        "run")  # fmt: skip
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), help="default: both")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--out", type=Path, help="output folder (default DIR/generalise-<preset>)")
    parser.add_argument("--reps", type=int, default=5000,
                        help="bootstrap repetitions of the regions (default 5000)")  # fmt: skip
    parser.add_argument("--cell-reps", type=int, default=1000,
                        help="bootstrap repetitions of each cell (default 1000)")  # fmt: skip
    return parser


def plan_jobs(
    args: argparse.Namespace,
) -> tuple[list[EvalJob], CurrentGrid, np.ndarray, Path]:
    """The jobs, grid, training contexts and output folder of the parsed arguments.

    :raises GeneraliseError: any bad input (see the module docstring).
    """
    preset = PRESETS[args.preset]
    episodes = preset.episodes if args.episodes is None else args.episodes
    if episodes < 1:
        raise GeneraliseError(f"--episodes must be >= 1, got {episodes}")
    if args.reps < 1 or args.cell_reps < 1:
        raise GeneraliseError("--reps and --cell-reps must be >= 1")
    grid = CurrentGrid.build(
        preset.magnitudes if args.magnitudes is None else args.magnitudes,
        preset.directions_step if args.directions_step is None else args.directions_step,
    )
    check_experiment(args.dir)
    runs = find_runs(args.dir, args.methods, seed_list(args.seeds))
    train = training_contexts(runs)
    out = args.dir / f"generalise-{args.preset}" if args.out is None else args.out
    jobs = [grid_job(r, grid, train, episodes, out / f"{r.stem}.npz") for r in runs]
    return jobs, grid, train, out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``reef-experiment generalise``; return the exit status (see the module
    docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    args = build_parser().parse_args(argv)
    started = time.time()
    try:
        jobs, grid, train, out = plan_jobs(args)
        out.mkdir(parents=True, exist_ok=True)
        cells = len(grid.cells)
        print(f"{len(jobs)} run(s) x {cells} cells x {len(ORGANISM_TYPES)} types -> {out}")
        evaluate_runs(jobs, args.workers)
        analysis = analyse(jobs, grid, train, args.reps, args.cell_reps)
    except GeneraliseError as exc:
        print(f"reef-experiment generalise: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    summary = write_report(analysis, args.dir, out, jobs[0].episodes)
    print(f"report written: {summary} ({time.time() - started:.0f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
