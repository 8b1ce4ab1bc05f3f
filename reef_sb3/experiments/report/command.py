"""``reef-experiment report DIR``: every estimate of an experiment folder, its figures and its
``summary.md`` (:func:`write_report`), and the command line (:func:`main`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from reef_sb3.experiments.report.findings import check_findings
from reef_sb3.experiments.report.loading import CDDQN, MOE, ReportError, load_experiment
from reef_sb3.experiments.report.memory import memory_table
from reef_sb3.experiments.report.plots import plot_curves, plot_final, plot_poi, plot_profiles
from reef_sb3.experiments.report.stats import (
    Estimate,
    final_iqm,
    iqm_curves,
    performance_profiles,
    probability_of_improvement,
)
from reef_sb3.experiments.report.summary import summary_text

__all__ = ["build_parser", "main", "write_report"]


def write_report(
    directory: str | Path,
    out: str | Path | None = None,
    reps: int = 50_000,
    seed: int = 0,
    curve_reps: int | None = None,
    poi_reps: int | None = None,
) -> Path:
    """Compute every estimate, write the figures and ``summary.md`` to ``out``.

    :param directory: the experiment folder.
    :param out: output folder (default ``directory/report``); created if needed.
    :param reps: bootstrap repetitions of the final IQM and performance profiles (and, unless
        given separately, of the curves and the probability of improvement).
    :param seed: numpy global RNG seed set before each rliable call.
    :param curve_reps: repetitions of the learning-curve CIs (default ``reps``).
    :param poi_reps: repetitions of the probability-of-improvement CIs (default ``reps``).
    :return: the path of ``summary.md``.
    :raises ReportError: see :func:`load_experiment`; ``reps`` < 1.
    """
    import matplotlib

    matplotlib.use("Agg")
    if (
        reps < 1
        or (curve_reps is not None and curve_reps < 1)
        or (poi_reps is not None and poi_reps < 1)
    ):
        raise ReportError("bootstrap repetitions must be >= 1")
    curve_reps = reps if curve_reps is None else curve_reps
    poi_reps = reps if poi_reps is None else poi_reps
    directory = Path(directory)
    data = load_experiment(directory)
    out = directory / "report" if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)

    splits = data.splits()
    matrices = {s: {m: data.score_matrix(m, s) for m in data.methods} for s in splits}
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    finals: dict[str, dict[str, Estimate]] = {}
    profiles = {}
    poi: dict[str, Estimate] = {}
    success: dict[str, dict[str, float]] = {}
    for split in splits:
        pts, cis = iqm_curves(matrices[split], curve_reps, seed)
        curves[split] = {m: (pts[m], cis[m]) for m in data.methods}
        last = {m: mat[..., -1] for m, mat in matrices[split].items()}
        finals[split] = final_iqm(last, reps, seed)
        profiles[split] = performance_profiles(last, reps, seed)
        if CDDQN in last and MOE in last:
            poi[split] = probability_of_improvement(
                last[CDDQN], last[MOE], poi_reps, seed, label=f"{CDDQN},{MOE}"
            )
        success[split] = {
            m: float(np.mean([r.scores(split, "successes")[-1].mean() for r in data.runs[m]]))
            for m in data.methods
        }
    memory = memory_table(data)
    findings = check_findings(data, curves, finals, poi, success, memory)

    figures = plot_curves(data, curves, out)
    figures += plot_final(data, finals, out)
    if poi:
        figures += plot_poi(poi, out)
    figures += plot_profiles(profiles, data.methods, out)

    summary = out / "summary.md"
    summary.write_text(
        summary_text(
            data,
            splits,
            finals,
            poi,
            success,
            memory,
            findings,
            figures,
            out,
            reps=reps,
            curve_reps=curve_reps,
            poi_reps=poi_reps,
            seed=seed,
        )
    )
    return summary


def build_parser() -> argparse.ArgumentParser:
    """The ``reef-experiment report`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="reef-experiment report",
        description="Aggregate an experiment folder's results files with rliable: IQM curves, "
        "final IQM, probability of improvement, performance profiles, memory, findings.",
    )
    parser.add_argument("dir", metavar="DIR", type=Path, help="experiment folder")
    parser.add_argument(
        "--reps", type=int, default=50_000, help="bootstrap repetitions (default 50000)"
    )
    parser.add_argument(
        "--curve-reps",
        type=int,
        default=None,
        help="repetitions of the learning-curve CIs (default: --reps; ~T times slower per rep)",
    )
    parser.add_argument(
        "--poi-reps",
        type=int,
        default=None,
        help="repetitions of the probability-of-improvement CIs (default: --reps)",
    )
    parser.add_argument("--out", type=Path, default=None, help="output folder (default DIR/report)")
    parser.add_argument(
        "--seed", type=int, default=0, help="numpy global RNG seed before each rliable call"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``reef-experiment report DIR [--reps N] [--out PATH] [--seed S]``.

    :return: 0 on success, 2 on a :class:`ReportError` (message on stderr).
    """
    args = build_parser().parse_args(argv)
    try:
        summary = write_report(
            args.dir,
            out=args.out,
            reps=args.reps,
            seed=args.seed,
            curve_reps=args.curve_reps,
            poi_reps=args.poi_reps,
        )
    except ReportError as exc:
        print(f"reef-experiment report: error: {exc}", file=sys.stderr)
        return 2
    print(f"report written: {summary}")
    return 0
