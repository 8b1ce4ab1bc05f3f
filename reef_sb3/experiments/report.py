"""``reef-experiment report DIR``: aggregate an experiment's results files with rliable.

An experiment folder holds ``DIR/experiment.json`` (optional here) and one results file per
(method, seed) training run, ``DIR/runs/**/results.npz`` (format:
:mod:`reef_sb3.evaluation.results`). The report pools the runs of each method into rliable's
``(num_runs x num_tasks x T)`` score matrices of per-task mean returns
(``RunResults.task_means(split)``), one matrix for the train set and one for the test set, and
writes to ``--out`` (default ``DIR/report``):

=================================  ===========================================================
file                               content
=================================  ===========================================================
``iqm_curves.{png,pdf}``           IQM vs per-policy steps, 95 % stratified-bootstrap CIs
                                   shaded; train and test side by side (paper Fig. 3, 4, 6)
``final_iqm.{png,pdf}``            IQM at the last evaluation point with CIs, per method/set
``probability_of_improvement``     P(cDDQN > MoE) per set with CIs (``.png``/``.pdf``)
``performance_profiles``           rliable performance profiles of the final scores, per set
``summary.md``                     tables (final IQM, probability of improvement, memory) and
                                   the paper's findings (docs/design.md) checked on this run
=================================  ===========================================================

Every number comes from :func:`rliable.library.get_interval_estimates` /
:func:`rliable.library.create_performance_profile` (no hand-written bootstrap). rliable draws
its bootstrap indices from numpy's *global* RNG (its ``random_state`` argument does not make
results reproducible), so :func:`interval_estimates` seeds ``np.random.seed(seed)`` before
each call, one call per method (or pair) and quantity.

MoE runs store per-policy steps in ``timesteps`` (each of the N experts got that many steps);
the figures' x-axes are per-policy steps and the summary also gives the MoE's total
environment steps (N x per-policy, N = number of train tasks).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.evaluation.results import RunResults, load_results

__all__ = [
    "Estimate",
    "ExperimentData",
    "MemoryRow",
    "ReportError",
    "build_parser",
    "discover_results",
    "final_iqm",
    "interval_estimates",
    "iqm_curves",
    "load_experiment",
    "main",
    "memory_table",
    "probability_of_improvement",
    "write_report",
]

SPLITS: tuple[str, ...] = ("train", "test")
CDDQN, MOE = "cddqn", "moe"
FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf")


class ReportError(ValueError):
    """The experiment folder cannot be reported on (no files, mixed envs, task mismatches)."""


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % CI (``lower``, ``upper``)."""

    value: float
    lower: float
    upper: float

    def overlaps(self, other: Estimate) -> bool:
        """Whether the two CIs overlap."""
        return self.lower <= other.upper and other.lower <= self.upper

    def fmt(self, digits: int = 3) -> str:
        """``value [lower, upper]``."""
        return f"{self.value:.{digits}g} [{self.lower:.{digits}g}, {self.upper:.{digits}g}]"


@dataclass
class ExperimentData:
    """All runs of one experiment folder, grouped by method.

    :param env_id: the (single) env id of every results file.
    :param runs: ``{method: [RunResults, ...]}`` sorted by seed; methods ordered cDDQN, MoE,
        then the others alphabetically.
    :param paths: ``{method: [results file, ...]}`` in the same order as ``runs``.
    :param experiment: the parsed ``experiment.json`` (empty if absent).
    :param notes: remarks for the summary (e.g. runs truncated to a common length).
    """

    env_id: str
    runs: dict[str, list[RunResults]]
    paths: dict[str, list[Path]]
    experiment: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        """Method names in report order."""
        return list(self.runs)

    def timesteps(self, method: str) -> np.ndarray:
        """(T,) per-policy steps of ``method``'s evaluations (common to its runs)."""
        return self.runs[method][0].timesteps

    def task_names(self, method: str, split: str) -> list[str]:
        """Task names of ``split`` for ``method``."""
        return self.runs[method][0].names(split)

    def splits(self) -> list[str]:
        """The splits present in every method (train first, then test)."""
        present = [s for s in SPLITS if all(s in r[0].splits for r in self.runs.values())]
        return present

    def score_matrix(self, method: str, split: str) -> np.ndarray:
        """(runs, tasks, T) per-task mean returns of ``method`` on ``split``."""
        return np.stack([r.task_means(split).T for r in self.runs[method]])

    def n_train_tasks(self, method: str) -> int:
        """Number of train tasks of ``method`` (the MoE's number of experts)."""
        return len(self.task_names(method, "train"))


@dataclass(frozen=True)
class MemoryRow:
    """Memory of one method's final policy (``None`` where no model file was found)."""

    method: str
    parameters: int | None
    disk_bytes: int | None
    model_path: Path | None
    note: str = ""


# -- loading --------------------------------------------------------------------------------
def discover_results(directory: str | Path) -> list[Path]:
    """Results files of an experiment: ``DIR/runs/**/results.npz`` (or ``DIR/**/results.npz``
    when there is no ``runs`` folder), sorted.

    :raises ReportError: ``directory`` does not exist or holds no results file.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ReportError(f"{directory} is not a directory")
    root = directory / "runs" if (directory / "runs").is_dir() else directory
    paths = sorted(p for p in root.rglob("results.npz") if p.is_file())
    if not paths:
        raise ReportError(
            f"no results files (results.npz) under {root}; run the experiment first "
            "(each training run writes runs/<method>/<seed>/results.npz)"
        )
    return paths


def _method_order(methods: Sequence[str]) -> list[str]:
    first = [m for m in (CDDQN, MOE) if m in methods]
    return first + sorted(m for m in methods if m not in first)


def _load(path: Path) -> RunResults:
    """:func:`load_results`, its errors (which name the file) as :class:`ReportError`."""
    try:
        return load_results(path)
    except (OSError, ValueError) as error:
        raise ReportError(str(error)) from None


def load_experiment(directory: str | Path) -> ExperimentData:
    """Load and validate every results file of an experiment folder.

    Runs of a method are truncated to their common number of evaluations (noted in
    ``notes``); their evaluation steps must then agree.

    :raises ReportError: no results files; files of different env ids; a method whose files
        have different task lists (names or splits) or evaluation steps; methods whose task
        lists differ from each other.
    """
    directory = Path(directory)
    paths = discover_results(directory)
    loaded = [(p, _load(p)) for p in paths]
    env_ids = sorted({r.env_id for _, r in loaded})
    if len(env_ids) != 1:
        by_env = {e: [str(p) for p, r in loaded if r.env_id == e] for e in env_ids}
        raise ReportError(
            f"results files under {directory} are of mixed env ids {env_ids}; report one "
            f"environment per experiment folder. Files per env id: {by_env}"
        )
    grouped: dict[str, list[tuple[Path, RunResults]]] = {}
    for p, r in loaded:
        grouped.setdefault(r.method, []).append((p, r))
    notes: list[str] = []
    runs: dict[str, list[RunResults]] = {}
    run_paths: dict[str, list[Path]] = {}
    for method in _method_order(list(grouped)):
        items = sorted(grouped[method], key=lambda pr: (pr[1].seed, str(pr[0])))
        p0, r0 = items[0]
        tasks0 = list(zip(r0.task_names.tolist(), r0.task_sets.tolist(), strict=True))
        for p, r in items[1:]:
            tasks = list(zip(r.task_names.tolist(), r.task_sets.tolist(), strict=True))
            if tasks != tasks0:
                raise ReportError(
                    f"method {method!r} has results files with different task lists: "
                    f"{p0} has {tasks0}, {p} has {tasks}"
                )
        n_min = min(r.n_evals for _, r in items)
        if n_min == 0:
            empty = [str(p) for p, r in items if r.n_evals == 0]
            raise ReportError(f"method {method!r} has results files without evaluations: {empty}")
        if any(r.n_evals != n_min for _, r in items):
            lengths = {str(p): r.n_evals for p, r in items}
            notes.append(
                f"{method}: runs have different numbers of evaluations {lengths}; all are "
                f"truncated to the first {n_min}."
            )
            items = [(p, _truncate(r, n_min)) for p, r in items]
        for p, r in items[1:]:
            if not np.array_equal(r.timesteps, items[0][1].timesteps):
                raise ReportError(
                    f"method {method!r}: {p} was evaluated at steps {r.timesteps.tolist()}, "
                    f"{items[0][0]} at {items[0][1].timesteps.tolist()}"
                )
        runs[method] = [r for _, r in items]
        run_paths[method] = [p for p, _ in items]
    methods = list(runs)
    for split in SPLITS:
        names = {m: runs[m][0].names(split) if split in runs[m][0].splits else [] for m in methods}
        if len({tuple(v) for v in names.values()}) > 1:
            raise ReportError(
                f"methods were evaluated on different {split} task lists: {names}; the "
                "comparison needs the same tasks for every method"
            )
    if "train" not in runs[methods[0]][0].splits:
        raise ReportError("the results files hold no 'train' tasks")
    experiment: dict[str, Any] = {}
    manifest = directory / "experiment.json"
    if manifest.is_file():
        try:
            experiment = json.loads(manifest.read_text())
        except json.JSONDecodeError as exc:
            notes.append(f"experiment.json could not be parsed ({exc}); ignored.")
    return ExperimentData(env_ids[0], runs, run_paths, experiment, notes)


def _truncate(r: RunResults, n: int) -> RunResults:
    """``r`` with its first ``n`` evaluations only."""
    return replace(
        r,
        timesteps=r.timesteps[:n],
        returns=r.returns[:n],
        successes=r.successes[:n],
        lengths=r.lengths[:n],
        wall_time=None if r.wall_time is None else r.wall_time[:n],
    )


# -- rliable --------------------------------------------------------------------------------
def interval_estimates(
    score_dict: dict[str, Any],
    func: Callable[..., np.ndarray],
    reps: int,
    seed: int,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``rly.get_interval_estimates`` one key at a time, with ``np.random.seed(seed)`` before
    each call, so every key's CI is reproducible and equals a direct rliable call on that key
    alone after the same seeding.

    :return: ``({key: point (k,)}, {key: interval (2, k)})``.
    """
    from rliable import library as rly

    points: dict[str, np.ndarray] = {}
    intervals: dict[str, np.ndarray] = {}
    for key, scores in score_dict.items():
        np.random.seed(seed)  # noqa: NPY002 - rliable draws from the global RNG
        point, interval = rly.get_interval_estimates({key: scores}, func, reps=reps)
        points[key] = np.asarray(point[key], dtype=np.float64).reshape(-1)
        intervals[key] = np.asarray(interval[key], dtype=np.float64).reshape(2, -1)
    return points, intervals


def _iqm_final(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores)])


def final_iqm(matrices: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, Estimate]:
    """IQM with 95 % CI of each ``(runs, tasks)`` matrix (rliable, seeded per key)."""
    points, intervals = interval_estimates(matrices, _iqm_final, reps, seed)
    return {
        k: Estimate(float(points[k][0]), float(intervals[k][0, 0]), float(intervals[k][1, 0]))
        for k in matrices
    }


def iqm_curves(
    matrices: dict[str, np.ndarray], reps: int, seed: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """IQM at every evaluation point of each ``(runs, tasks, T)`` matrix with 95 % CIs.

    :return: ``({key: (T,)}, {key: (2, T)})``.
    """
    from rliable import metrics

    def func(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(s[..., t]) for t in range(s.shape[-1])])

    return interval_estimates(matrices, func, reps, seed)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int, seed: int, label: str = "x,y"
) -> Estimate:
    """P(X > Y) (rliable's Mann-Whitney per task, averaged) with a 95 % CI from
    ``get_interval_estimates`` in its tuple form (``StratifiedIndependentBootstrap``)."""
    from rliable import metrics

    def func(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([metrics.probability_of_improvement(a, b)])

    points, intervals = interval_estimates({label: (x, y)}, func, reps, seed)
    return Estimate(
        float(points[label][0]), float(intervals[label][0, 0]), float(intervals[label][1, 0])
    )


def performance_profiles(
    matrices: dict[str, np.ndarray], reps: int, seed: int, n_tau: int = 101
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``rly.create_performance_profile`` of the ``(runs, tasks)`` final scores on a common
    grid of thresholds spanning all methods' scores (seeded before the call).

    :return: ``(tau_list, profiles, profile_cis)``.
    """
    from rliable import library as rly

    values = np.concatenate([m.ravel() for m in matrices.values()])
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        hi = lo + 1.0
    tau = np.linspace(lo, hi, n_tau)
    np.random.seed(seed)  # noqa: NPY002 - rliable draws from the global RNG
    profiles, cis = rly.create_performance_profile(matrices, tau, reps=reps)
    return tau, profiles, cis


# -- memory ---------------------------------------------------------------------------------
def _model_candidates(results_path: Path, env_id: str) -> list[Path]:
    folder = results_path.parent
    zips = sorted(p for p in folder.rglob("*.zip") if p.is_file())
    exact = [p for p in zips if p.name == f"{env_id}.zip"]
    exact.sort(key=lambda p: len(p.relative_to(folder).parts))
    others = [p for p in zips if p not in exact]
    return exact + others


def _measure(method: str, path: Path) -> tuple[int, int]:
    if method == MOE:
        from reef_sb3.moe import MixtureOfExperts

        mixture = MixtureOfExperts.load(path, device="cpu")
        return int(mixture.parameter_count()), int(MixtureOfExperts.disk_size_bytes(path))
    from reef_sb3 import DDQN

    model = DDQN.load(path, device="cpu")
    return int(sum(p.numel() for p in model.q_net.parameters())), int(path.stat().st_size)


def memory_table(data: ExperimentData) -> list[MemoryRow]:
    """Parameters and bytes on disk of each method's final model (the first run whose folder
    holds one: ``<env_id>.zip`` next to or below its ``results.npz``, else any loadable
    ``.zip``). cDDQN: ``q_net`` parameters of ``reef_sb3.DDQN.load``; MoE:
    ``MixtureOfExperts.parameter_count()`` and ``disk_size_bytes``."""
    rows = []
    for method in data.methods:
        row = MemoryRow(method, None, None, None, "not available (no model file found)")
        errors: list[str] = []
        for results_path in data.paths[method]:
            for candidate in _model_candidates(results_path, data.env_id):
                try:
                    params, size = _measure(method, candidate)
                except Exception as exc:  # noqa: BLE001 - any unloadable zip is skipped
                    errors.append(f"{candidate.name}: {type(exc).__name__}")
                    continue
                row = MemoryRow(method, params, size, candidate)
                break
            if row.parameters is not None:
                break
        if row.parameters is None and errors:
            row = MemoryRow(
                method, None, None, None, "not available (" + "; ".join(errors[:3]) + ")"
            )
        rows.append(row)
    return rows


# -- findings -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Finding:
    """One of the paper's findings, the check applied, what this run measured, the verdict."""

    claim: str
    check: str
    measured: str
    verdict: str


def _steps_to_fraction(curve: np.ndarray, steps: np.ndarray, fraction: float = 0.9) -> int:
    """First evaluation step at which the IQM curve reaches ``fraction`` of its final value
    (``curve[t] >= final - (1 - fraction) * |final|``, so it also works for negative
    returns)."""
    final = float(curve[-1])
    target = final - (1.0 - fraction) * abs(final)
    idx = int(np.flatnonzero(curve >= target - 1e-12)[0])
    return int(steps[idx])


def _compare(a: Estimate, b: Estimate, name_a: str, name_b: str) -> str:
    if a.lower > b.upper:
        return f"{name_a} higher"
    if b.lower > a.upper:
        return f"{name_b} higher"
    return "CIs overlap"


def _directional(result: str, expected: str, opposite: str) -> str:
    if result == expected:
        return "agrees"
    if result == opposite:
        return "does not agree"
    return "inconclusive (CIs overlap)"


def _point(curves: dict[str, tuple[np.ndarray, np.ndarray]], method: str, t: int) -> Estimate:
    point, ci = curves[method]
    return Estimate(float(point[t]), float(ci[0, t]), float(ci[1, t]))


def check_findings(
    data: ExperimentData,
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]],
    finals: dict[str, dict[str, Estimate]],
    poi: dict[str, Estimate],
    success: dict[str, dict[str, float]],
    memory: list[MemoryRow],
) -> list[Finding]:
    """The paper's findings (docs/design.md) that apply to ``data.env_id``, each checked on
    this run.

    :param curves: ``{split: {method: (point (T,), ci (2, T))}}``.
    :param finals: ``{split: {method: Estimate}}`` at the last evaluation point.
    :param poi: ``{split: P(cDDQN > MoE)}``.
    :param success: ``{split: {method: mean success rate at the last evaluation}}``.
    :param memory: :func:`memory_table` rows.
    """
    if CDDQN not in data.runs or MOE not in data.runs:
        return [
            Finding(
                "cDDQN vs MoE (all findings)",
                "needs runs of both methods",
                f"methods present: {data.methods}",
                "inconclusive (a method is missing)",
            )
        ]
    env = data.env_id.lower()
    findings: list[Finding] = []
    has_test = "test" in curves
    steps = {m: data.timesteps(m) for m in (CDDQN, MOE)}
    n_experts = data.n_train_tasks(MOE)
    tr = curves["train"]
    s90 = {m: _steps_to_fraction(tr[m][0], steps[m]) for m in (CDDQN, MOE)}
    eff_measured = (
        f"steps to reach 90 % of the method's own final train IQM: cDDQN {s90[CDDQN]:,}, "
        f"MoE {s90[MOE]:,} per policy ({s90[MOE] * n_experts:,} total env steps for "
        f"{n_experts} experts); final train IQM cDDQN {finals['train'][CDDQN].fmt()}, "
        f"MoE {finals['train'][MOE].fmt()}"
    )

    def drift(method: str) -> tuple[Estimate, Estimate]:
        te = curves["test"]
        return _point(te, method, 0), _point(te, method, -1)

    if "fixed" in env:
        sr = success["train"]
        solved = {m: sr[m] >= 0.9 for m in (CDDQN, MOE)}
        findings.append(
            Finding(
                "Minigrid fixed: both methods solve the training tasks",
                "mean train success rate (all runs x tasks x episodes) at the last evaluation "
                ">= 0.9 for each method",
                f"cDDQN {sr[CDDQN]:.3f}, MoE {sr[MOE]:.3f}; final train IQM cDDQN "
                f"{finals['train'][CDDQN].fmt()}, MoE {finals['train'][MOE].fmt()}",
                "agrees" if all(solved.values()) else "does not agree",
            )
        )
        if s90[MOE] < s90[CDDQN]:
            verdict = "agrees"
        elif s90[MOE] > s90[CDDQN]:
            verdict = "does not agree"
        else:
            verdict = "inconclusive (same evaluation point)"
        findings.append(
            Finding(
                "Minigrid fixed: MoE solves the training tasks with fewer steps",
                "steps (per policy) to reach 90 % of the method's own final train IQM; "
                "MoE fewer than cDDQN",
                eff_measured,
                verdict,
            )
        )
        if has_test:
            start, end = drift(MOE)
            findings.append(
                Finding(
                    "Minigrid fixed: on the test tasks MoE collapses as training goes on",
                    "MoE test IQM at the last minus at the first evaluation; agrees if the "
                    "end CI lies below the start CI",
                    f"MoE test IQM start {start.fmt()}, end {end.fmt()}, change "
                    f"{end.value - start.value:+.3g}",
                    _directional(
                        _compare(start, end, "start", "end"), "start higher", "end higher"
                    ),
                )
            )
            start, end = drift(CDDQN)
            findings.append(
                Finding(
                    "Minigrid fixed: cDDQN stays near its initial level on the test tasks",
                    "cDDQN test IQM at the last minus at the first evaluation; agrees if the "
                    "start and end CIs overlap (no detectable change)",
                    f"cDDQN test IQM start {start.fmt()}, end {end.fmt()}, change "
                    f"{end.value - start.value:+.3g}",
                    "agrees" if start.overlaps(end) else "does not agree",
                )
            )
    elif "random" in env:
        c, m = finals["train"][CDDQN], finals["train"][MOE]
        findings.append(
            Finding(
                "Minigrid random: MoE slightly better on the training tasks",
                "final train IQM: MoE CI above cDDQN CI; P(cDDQN > MoE) < 0.5",
                f"final train IQM MoE {m.fmt()}, cDDQN {c.fmt()}; P(cDDQN > MoE) "
                f"{poi['train'].fmt()}",
                _directional(_compare(m, c, "moe", "cddqn"), "moe higher", "cddqn higher"),
            )
        )
        if has_test:
            c, m = finals["test"][CDDQN], finals["test"][MOE]
            findings.append(
                Finding(
                    "Minigrid random: MoE much worse than cDDQN on the test tasks",
                    "final test IQM: cDDQN CI above MoE CI; P(cDDQN > MoE) > 0.5",
                    f"final test IQM cDDQN {c.fmt()}, MoE {m.fmt()} (difference "
                    f"{c.value - m.value:+.3g}); P(cDDQN > MoE) {poi['test'].fmt()}",
                    _directional(_compare(c, m, "cddqn", "moe"), "cddqn higher", "moe higher"),
                )
            )
    elif "auv" in env:
        c, m = finals["train"][CDDQN], finals["train"][MOE]
        findings.append(
            Finding(
                "AUV: similar asymptotic performance on the training tasks",
                "final train IQM CIs of cDDQN and MoE overlap",
                f"final train IQM cDDQN {c.fmt()}, MoE {m.fmt()}; P(cDDQN > MoE) "
                f"{poi['train'].fmt()}",
                "agrees" if c.overlaps(m) else "does not agree",
            )
        )
        budget = int(max(steps[CDDQN][-1], steps[MOE][-1]))
        gap = abs(s90[CDDQN] - s90[MOE])
        findings.append(
            Finding(
                "AUV: similar sample efficiency on the training tasks",
                "steps (per policy) to reach 90 % of the own final train IQM differ by at most "
                "20 % of the per-policy budget",
                eff_measured + f"; gap {gap:,} = {gap / max(budget, 1):.0%} of {budget:,}",
                "agrees" if gap <= 0.2 * budget else "does not agree",
            )
        )
        if has_test:
            parts, verdicts = [], []
            for method in (CDDQN, MOE):
                a, b = finals["train"][method], finals["test"][method]
                rel = (a.value - b.value) / abs(a.value) if a.value else math.inf
                parts.append(
                    f"{method}: train {a.fmt()}, test {b.fmt()} (test lower by {rel:.1%} of "
                    "|train|)"
                )
                if a.overlaps(b):
                    verdicts.append("inconclusive (CIs overlap)")
                elif a.lower > b.upper and rel <= 0.25:
                    verdicts.append("agrees")
                else:
                    verdicts.append("does not agree")
            if all(v == "agrees" for v in verdicts):
                verdict = "agrees"
            elif "does not agree" in verdicts:
                verdict = "does not agree"
            else:
                verdict = "inconclusive (CIs overlap)"
            findings.append(
                Finding(
                    "AUV: both methods slightly lower on the test tasks",
                    "for each method the final test IQM CI lies below its final train IQM CI, "
                    "by at most 25 % of |train IQM|",
                    "; ".join(parts),
                    verdict,
                )
            )
    else:
        findings.append(
            Finding(
                f"(no paper finding for env id {data.env_id!r})",
                "-",
                eff_measured,
                "inconclusive (unknown environment)",
            )
        )
    rows = {r.method: r for r in memory}
    mc, mm = rows.get(CDDQN), rows.get(MOE)
    claim = (
        "Memory: the AUV MoE holds 20 Q-networks, cDDQN one (20x smaller)"
        if "auv" in env
        else f"Memory: the MoE holds one Q-network per train task ({n_experts}), cDDQN one"
    )
    expected = 20 if "auv" in env else n_experts
    check = (
        f"MoE / cDDQN parameter ratio within 10 % of {expected} (MoE over cDDQN bytes on disk "
        "reported too)"
    )
    if mc and mm and mc.parameters and mm.parameters:
        ratio = mm.parameters / mc.parameters
        disk = (mm.disk_bytes or 0) / max(mc.disk_bytes or 1, 1)
        findings.append(
            Finding(
                claim,
                check,
                f"parameters cDDQN {mc.parameters:,}, MoE {mm.parameters:,} (ratio {ratio:.2f}); "
                f"bytes on disk cDDQN {mc.disk_bytes:,}, MoE {mm.disk_bytes:,} "
                f"(ratio {disk:.2f})",
                "agrees" if abs(ratio - expected) <= 0.1 * expected else "does not agree",
            )
        )
    else:
        findings.append(
            Finding(claim, check, "model files not available", "inconclusive (no models)")
        )
    return findings


# -- figures --------------------------------------------------------------------------------
def _save(fig: Any, out: Path, stem: str) -> list[Path]:
    import matplotlib.pyplot as plt

    paths = []
    for ext in FIGURE_FORMATS:
        path = out / f"{stem}.{ext}"
        fig.savefig(path, bbox_inches="tight", dpi=150)
        paths.append(path)
    plt.close(fig)
    return paths


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {m: cycle[i % len(cycle)] for i, m in enumerate(methods)}


def _plot_curves(
    data: ExperimentData,
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]],
    out: Path,
) -> list[Path]:
    import matplotlib.pyplot as plt

    splits = list(curves)
    colors = _colors(data.methods)
    fig, axes = plt.subplots(1, len(splits), figsize=(6 * len(splits), 4.2), squeeze=False)
    for ax, split in zip(axes[0], splits, strict=True):
        for method in data.methods:
            point, ci = curves[split][method]
            x = data.timesteps(method)
            ax.plot(x, point, color=colors[method], lw=2, label=method)
            ax.fill_between(x, ci[0], ci[1], color=colors[method], alpha=0.2)
        ax.set_title(f"{data.env_id}: {split} tasks")
        ax.set_xlabel("steps per policy (MoE: per expert)")
        ax.set_ylabel("IQM of per-task mean return")
        ax.grid(alpha=0.3)
        ax.legend()
    return _save(fig, out, "iqm_curves")


def _plot_final(
    data: ExperimentData, finals: dict[str, dict[str, Estimate]], out: Path
) -> list[Path]:
    import matplotlib.pyplot as plt

    colors = _colors(data.methods)
    splits = list(finals)
    fig, axes = plt.subplots(1, len(splits), figsize=(5 * len(splits), 2.8), squeeze=False)
    for ax, split in zip(axes[0], splits, strict=True):
        for i, method in enumerate(data.methods):
            e = finals[split][method]
            ax.barh(i, e.upper - e.lower, left=e.lower, height=0.6, color=colors[method], alpha=0.6)
            ax.vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
        ax.set_yticks(range(len(data.methods)), data.methods)
        ax.set_title(f"final IQM, {split} tasks")
        ax.set_xlabel("IQM of per-task mean return (95 % CI)")
        ax.grid(axis="x", alpha=0.3)
    return _save(fig, out, "final_iqm")


def _plot_poi(poi: dict[str, Estimate], out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 0.9 + 0.6 * len(poi)))
    for i, e in enumerate(poi.values()):
        ax.barh(i, e.upper - e.lower, left=e.lower, height=0.6, alpha=0.6)
        ax.vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
    ax.axvline(0.5, color="grey", ls="--")
    ax.set_yticks(range(len(poi)), [f"{s} tasks" for s in poi])
    ax.set_xlim(0, 1)
    ax.set_xlabel("P(cDDQN > MoE) (95 % CI)")
    return _save(fig, out, "probability_of_improvement")


def _plot_profiles(
    profiles: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]],
    methods: Sequence[str],
    out: Path,
) -> list[Path]:
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    colors = _colors(methods)
    fig, axes = plt.subplots(1, len(profiles), figsize=(6 * len(profiles), 4), squeeze=False)
    for ax, (split, (tau, prof, cis)) in zip(axes[0], profiles.items(), strict=True):
        plot_utils.plot_performance_profiles(
            prof,
            tau,
            performance_profile_cis=cis,
            colors=colors,
            xlabel=r"per-task mean return ($\tau$)",
            ax=ax,
        )
        ax.set_title(f"performance profile, {split} tasks (final)")
        ax.legend([plt.Line2D([], [], color=colors[m]) for m in methods], methods)
    return _save(fig, out, "performance_profiles")


# -- report ---------------------------------------------------------------------------------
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

    figures = _plot_curves(data, curves, out)
    figures += _plot_final(data, finals, out)
    if poi:
        figures += _plot_poi(poi, out)
    figures += _plot_profiles(profiles, data.methods, out)

    summary = out / "summary.md"
    summary.write_text(
        _summary_text(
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


def _summary_text(
    data: ExperimentData,
    splits: list[str],
    finals: dict[str, dict[str, Estimate]],
    poi: dict[str, Estimate],
    success: dict[str, dict[str, float]],
    memory: list[MemoryRow],
    findings: list[Finding],
    figures: list[Path],
    out: Path,
    *,
    reps: int,
    curve_reps: int,
    poi_reps: int,
    seed: int,
) -> str:
    name = data.experiment.get("name", "") if isinstance(data.experiment, dict) else ""
    lines = [f"# Experiment report: {name or data.env_id}", ""]
    lines += [
        f"- env id: `{data.env_id}`",
        f"- methods: {', '.join(data.methods)}",
    ]
    for m in data.methods:
        seeds = [r.seed for r in data.runs[m]]
        steps = data.timesteps(m)
        n_train = data.n_train_tasks(m)
        n_test = len(data.task_names(m, "test")) if "test" in splits else 0
        total = ""
        if m == MOE:
            total = (
                f"; total environment steps = {n_train} experts x {int(steps[-1]):,} = "
                f"{n_train * int(steps[-1]):,}"
            )
        lines.append(
            f"- {m}: {len(seeds)} runs (seeds {seeds}), {n_train} train + {n_test} test tasks, "
            f"{len(steps)} evaluations, last at {int(steps[-1]):,} steps per policy{total}"
        )
    lines += [
        f"- scores: per-task mean undiscounted return (over each evaluation's episodes); "
        f"aggregate: IQM over runs x tasks (rliable `aggregate_iqm`), 95 % stratified-bootstrap "
        f"CIs (percentile), reps: final IQM/profiles {reps}, curves {curve_reps}, probability "
        f"of improvement {poi_reps}; numpy global seed {seed} before each rliable call",
    ]
    if data.experiment:
        lines.append(f"- experiment.json: `{json.dumps(data.experiment, sort_keys=True)}`")
    lines += [f"- note: {n}" for n in data.notes]

    lines += ["", "## Final performance (last evaluation point)", ""]
    lines += ["| method | set | IQM [95 % CI] | mean success rate |", "|---|---|---|---|"]
    for split in splits:
        for m in data.methods:
            lines.append(f"| {m} | {split} | {finals[split][m].fmt()} | {success[split][m]:.3f} |")
    if poi:
        lines += ["", "## Probability of improvement P(cDDQN > MoE)", ""]
        lines += ["| set | P [95 % CI] |", "|---|---|"]
        lines += [f"| {s} | {e.fmt()} |" for s, e in poi.items()]

    lines += ["", "## Memory (final policy)", ""]
    lines += ["| method | parameters | bytes on disk | model file |", "|---|---|---|---|"]
    base = {r.method: r for r in memory}.get(CDDQN)
    for r in memory:
        if r.parameters is None:
            lines.append(f"| {r.method} | {r.note} | {r.note} | - |")
            continue
        ratio = ""
        if base and base.parameters and r.method != CDDQN:
            ratio = f" ({r.parameters / base.parameters:.2f}x cDDQN)"
        dratio = ""
        if base and base.disk_bytes and r.method != CDDQN and r.disk_bytes:
            dratio = f" ({r.disk_bytes / base.disk_bytes:.2f}x cDDQN)"
        lines.append(
            f"| {r.method} | {r.parameters:,}{ratio} | {r.disk_bytes:,}{dratio} | "
            f"`{r.model_path}` |"
        )
    lines += [
        "",
        "Parameters: cDDQN `q_net` parameters; MoE `MixtureOfExperts.parameter_count()` "
        "(acting networks of all experts, no target networks).",
    ]

    lines += ["", "## The paper's findings (docs/design.md) on this run", ""]
    for f in findings:
        lines += [
            f"### {f.claim}",
            "",
            f"- check: {f.check}",
            f"- measured: {f.measured}",
            f"- verdict: **{f.verdict}**",
            "",
        ]
    lines += ["## Figures", ""]
    lines += [f"- `{p.relative_to(out)}`" for p in figures]
    return "\n".join(lines) + "\n"


# -- CLI ------------------------------------------------------------------------------------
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
