"""An experiment folder's results files: discovery, validation and grouping by method.

The report reads one results file per (method, seed) training run, ``DIR/runs/**/results.npz``
(format: :mod:`reef_sb3.evaluation.results`), and ``DIR/experiment.json`` when present. Every
file must be of the same env id; the runs of a method must share their task lists and
evaluation steps (runs with fewer evaluations truncate the others, with a note); all methods
must be evaluated on the same tasks.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.evaluation.results import RunResults, load_results

__all__ = [
    "CDDQN",
    "MOE",
    "SPLITS",
    "ExperimentData",
    "ReportError",
    "discover_results",
    "load_experiment",
]

SPLITS: tuple[str, ...] = ("train", "test")
"""The task sets a results file may hold, in report order."""
CDDQN, MOE = "cddqn", "moe"
"""The compared methods' names (the ``method`` field of the results files)."""


class ReportError(ValueError):
    """The experiment folder cannot be reported on (no files, mixed envs, task mismatches)."""


@dataclass
class ExperimentData:
    """All runs of one experiment folder, grouped by method.

    :param directory: the experiment folder.
    :param env_id: the (single) env id of every results file.
    :param runs: ``{method: [RunResults, ...]}`` sorted by seed; methods ordered cDDQN, MoE,
        then the others alphabetically.
    :param paths: ``{method: [results file, ...]}`` in the same order as ``runs``.
    :param experiment: the parsed ``experiment.json`` (empty if absent).
    :param notes: remarks for the summary (e.g. runs truncated to a common length).
    """

    directory: Path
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
        return [s for s in SPLITS if all(s in r[0].splits for r in self.runs.values())]

    def score_matrix(self, method: str, split: str) -> np.ndarray:
        """(runs, tasks, T) per-task mean returns of ``method`` on ``split``."""
        return np.stack([r.task_means(split).T for r in self.runs[method]])

    def n_train_tasks(self, method: str) -> int:
        """Number of train tasks of ``method`` (the MoE's number of experts)."""
        return len(self.task_names(method, "train"))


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
    """cDDQN, MoE, then the other methods alphabetically."""
    first = [m for m in (CDDQN, MOE) if m in methods]
    return first + sorted(m for m in methods if m not in first)


def _load(path: Path) -> RunResults:
    """:func:`load_results`, its errors (which name the file) as :class:`ReportError`."""
    try:
        return load_results(path)
    except (OSError, ValueError) as error:
        raise ReportError(str(error)) from None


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


def _method_runs(
    method: str, items: list[tuple[Path, RunResults]], notes: list[str]
) -> list[tuple[Path, RunResults]]:
    """One method's ``(path, results)`` sorted by seed, checked to share their task lists and
    truncated to a common number of evaluations (noted in ``notes``), whose steps must agree.

    :raises ReportError: different task lists or evaluation steps; a file without evaluations.
    """
    items = sorted(items, key=lambda pr: (pr[1].seed, str(pr[0])))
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
    return items


def _finished(directory: Path, paths: list[Path]) -> tuple[list[Path], list[str]]:
    """``paths`` without those of unfinished runs, and those runs' folders: in a
    ``reef-experiment run`` folder (``runs/<method>/seed_<s>/``), a run is finished once its
    ``done.json`` is written; a partial run's curve would cut every run of its method short.
    Files outside that layout are all kept."""
    kept, unfinished = [], []
    for path in paths:
        parts = path.relative_to(directory).parts
        if len(parts) > 3 and parts[0] == "runs" and parts[2].startswith("seed_"):
            run = directory.joinpath(*parts[:3])
            if not (run / "done.json").is_file():
                unfinished.append(str(run.relative_to(directory)))
                continue
        kept.append(path)
    if not kept:
        raise ReportError(f"no finished run under {directory} (unfinished: {unfinished})")
    return kept, unfinished


def load_experiment(directory: str | Path) -> ExperimentData:
    """Load and validate every results file of an experiment folder.

    Unfinished runs of a ``reef-experiment run`` folder are left out (noted in ``notes``).
    Runs of a method are truncated to their common number of evaluations (noted in
    ``notes``); their evaluation steps must then agree.

    :raises ReportError: no results files; files of different env ids; a method whose files
        have different task lists (names or splits) or evaluation steps; methods whose task
        lists differ from each other.
    """
    directory = Path(directory)
    notes: list[str] = []
    paths, unfinished = _finished(directory, discover_results(directory))
    if unfinished:
        notes.append(
            f"left out, unfinished (no done.json yet): {', '.join(unfinished)}; re-run "
            "`reef-experiment run` to finish them."
        )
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
    runs: dict[str, list[RunResults]] = {}
    run_paths: dict[str, list[Path]] = {}
    for method in _method_order(list(grouped)):
        items = _method_runs(method, grouped[method], notes)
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
    return ExperimentData(directory, env_ids[0], runs, run_paths, experiment, notes)
