"""``reef-experiment transfer DIR --tasks SET``: play an AUV experiment's trained runs on their
training task set and on another set paired with it, task by task, and compare; e.g. the
training tasks with a time-varying current, ``--tasks reef_auv/dynamic``.

``DIR`` is a folder written by ``reef-experiment run auv``. Its finished runs are found, loaded
and played as ``reef-experiment generalise`` does (:mod:`reef_sb3.experiments.generalise`:
:func:`~reef_sb3.experiments.generalise.find_runs`, :class:`~.generalise.EvalJob`,
:func:`~.generalise.evaluate_runs`): greedy actions in the batched
:class:`~reef_sb3.evaluation.MultiTaskEvaluator` on envs built like the run's. Each run plays
its training set (``train``, e.g. ``reef_auv/train``: constant currents) and the ``--tasks``
set (``test``), ``--episodes`` episodes per task, in one evaluation.

**Pairing.** ``SET`` must hold the training set's task names (any order; it is played in the
training set's). The evaluator seeds episode ``e`` of a task from ``(0, the task's name, e)``
(:mod:`reef_sb3.evaluation.seeding`), so episode ``e`` of ``north/red`` starts from the same
reset seed in both sets: the same vehicle start and organism field (a time-varying current
draws from a generator spawned from the episode's, ``reef_sb3.envs.currents``). The two sets
differ only in what the tasks' contexts and options say (``reef_auv/dynamic``: the same mean
currents, option ``current_variation``: an Ornstein-Uhlenbeck drift, tau 30 s, sigma 0.25 m/s).

Files, in ``--out`` (default ``DIR/transfer-<set name, / as ->``):

============================  ===============================================================
``<method>_seed_<s>.npz``     one row per run (:mod:`reef_sb3.evaluation.results` format):
                              the training set's tasks (split ``train``), then the set's
                              (split ``test``), same names; a run whose file exists is not
                              evaluated again, so re-running the command redoes the analysis
``tasks.yaml``                the evaluated set as played (contexts and options); a re-run
                              with another set of the same name is refused
``transfer_iqm.{png,pdf}``    IQM [95 % CI] per method and set, the drop per method, and
                              per task the point IQM on the training set against the set's
``tasks.csv``                 per method and task: point IQMs over runs and success rates
``summary.md``                per method: IQM [95 % CI] on each set, the drop (set −
                              training set) with a paired CI, success rates; cDDQN − MoE per
                              set; per task point IQMs
============================  ===============================================================

Scores as in the report: a task's score is its mean return over episodes; a set is the
``(runs x tasks)`` matrix of a method, its IQM (``rliable.metrics.aggregate_iqm``) with a 95 %
stratified-bootstrap CI (:func:`~reef_sb3.experiments.report.final_iqm`). The drop is
IQM(set) − IQM(training set) of the same runs and tasks, its CI from rliable's
``StratifiedBootstrap`` of both matrices with shared indices (:func:`paired_difference`).
cDDQN − MoE per set is :func:`~.generalise.iqm_differences` (independent runs).

Exit status: 0 done; 2 bad input (one line on stderr: not an AUV experiment folder, no
finished runs, runs trained on different sets, an unknown ``--tasks``, a set of another env or
context length, one whose task names are not the training set's, the training set itself, a
results file or ``tasks.yaml`` of another evaluation in ``--out``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from reef_sb3.evaluation.results import load_results
from reef_sb3.experiments.replay import (
    DIFFERENCE,
    ENV_ID,
    EVAL_SEED,
    EvalJob,
    GeneraliseError,
    RunRef,
    check_experiment,
    evaluate_runs,
    find_runs,
    iqm_difference,
    iqm_differences,
    seed_list,
    training_set,
)
from reef_sb3.experiments.report import CDDQN, MOE, Estimate, final_iqm, save_figure
from reef_sb3.experiments.specs import METHODS
from reef_sb3.tasks import AUV_CONTEXT_DIM, ORGANISM_TYPES, TaskSet, as_task_set

__all__ = [
    "SPLITS",
    "Transfer",
    "TransferPlan",
    "analyse",
    "build_parser",
    "common_training_set",
    "main",
    "paired_difference",
    "paired_set",
    "plan_transfer",
    "write_report",
]

SPLITS = ("train", "test")
"""Split labels in the results files: the training set's tasks, the ``--tasks`` set's."""
DROP = "drop"
"""Key of IQM(set) − IQM(training set) in :attr:`Transfer.estimates`."""
SHORT = {CDDQN: "cDDQN", MOE: "MoE", DIFFERENCE: "cDDQN − MoE"}
"""Display names of the methods and of their difference."""
TASKS_FILE = "tasks.yaml"
"""The evaluated set as played, in ``--out`` (checked on a re-run)."""


# -- the two task sets ----------------------------------------------------------------------
def common_training_set(runs: Sequence[RunRef]) -> TaskSet:
    """The one training set of ``runs`` (:func:`~.generalise.training_set`).

    :raises GeneraliseError: one that cannot be read, or runs trained on different tasks.
    """
    sets = {run.stem: training_set(run) for run in runs}
    first = next(iter(sets.values()))
    others = [stem for stem, tasks in sets.items() if tuple(tasks) != tuple(first)]
    if others:
        raise GeneraliseError(
            f"the runs trained on different task sets ({runs[0].stem}: {first.name}; other "
            f"tasks: {others}): transfer pairs every run with one training set; choose runs "
            "with --methods and --seeds"
        )
    return first


def paired_set(spec: str, train: TaskSet) -> TaskSet:
    """The task set ``spec`` (a built-in name or a YAML path) in ``train``'s task order.

    :raises GeneraliseError: an unknown set, contexts of another length than ``ReefAUV-v0``'s
        7, a context or option the env refuses, task names other than ``train``'s, or the
        same tasks as ``train`` (contexts and options).
    """
    from reef_sb3.envs.reef_auv_task import check_task_contexts

    try:
        other = as_task_set(spec, what="--tasks")
    except (TypeError, ValueError, yaml.YAMLError) as exc:
        raise GeneraliseError(str(exc)) from None
    if other.context_dim != AUV_CONTEXT_DIM:
        raise GeneraliseError(
            f"--tasks {spec} has contexts of length {other.context_dim}, not {ENV_ID}'s "
            f"{AUV_CONTEXT_DIM} (current (3,), organism mask (4,)): a task set of another env"
        )
    try:
        check_task_contexts(other)
    except ValueError as exc:
        raise GeneraliseError(f"--tasks {spec} is no {ENV_ID} task set: {exc}") from None
    missing = [n for n in train.names if n not in other.names]
    extra = [n for n in other.names if n not in train.names]
    if missing or extra:
        raise GeneraliseError(
            f"--tasks {spec} does not pair with the runs' training set {train.name}: it needs "
            f"the same task names (episodes are seeded by name); missing {missing}, not in "
            f"{train.name}: {extra}"
        )
    paired = TaskSet(other.name, [other.get(n) for n in train.names], other.description)
    if tuple(paired) == tuple(train):
        raise GeneraliseError(
            f"--tasks {spec} has the tasks of the runs' training set {train.name} (contexts "
            "and options): nothing to compare"
        )
    return paired


@dataclass(frozen=True)
class TransferPlan:
    """What the command evaluates.

    :param jobs: one per run, cDDQN first, by seed.
    :param train: the runs' training set.
    :param other: the ``--tasks`` set, in ``train``'s task order.
    :param out: the output folder.
    """

    jobs: list[EvalJob]
    train: TaskSet
    other: TaskSet
    out: Path


def plan_transfer(args: argparse.Namespace) -> TransferPlan:
    """The plan of the parsed arguments.

    :raises GeneraliseError: any bad input (see the module docstring).
    """
    if args.episodes < 1:
        raise GeneraliseError(f"--episodes must be >= 1, got {args.episodes}")
    if args.reps < 1:
        raise GeneraliseError(f"--reps must be >= 1, got {args.reps}")
    check_experiment(args.dir)
    runs = find_runs(args.dir, args.methods, seed_list(args.seeds))
    train = common_training_set(runs)
    other = paired_set(args.tasks, train)
    slug = other.name.replace("/", "-")
    out = args.dir / f"transfer-{slug}" if args.out is None else args.out
    splits = (SPLITS[0],) * len(train) + (SPLITS[1],) * len(other)
    jobs = [
        EvalJob(run, (train, other), splits, args.episodes, out / f"{run.stem}.npz") for run in runs
    ]
    return TransferPlan(jobs, train, other, out)


def record_tasks(plan: TransferPlan) -> None:
    """Write ``OUT/tasks.yaml`` (the evaluated set), or check the one there.

    :raises GeneraliseError: the file there holds another set (e.g. other options).
    """
    path = plan.out / TASKS_FILE
    if path.is_file():
        if TaskSet.from_yaml(path) != plan.other:
            raise GeneraliseError(
                f"{path} holds another version of {plan.other.name} (contexts or options "
                "differ): pass another --out or delete the folder's files"
            )
        return
    plan.other.to_yaml(path)


# -- analysis -------------------------------------------------------------------------------
def paired_difference(x: np.ndarray, y: np.ndarray, reps: int, seed: int = 0) -> Estimate:
    """IQM(x) − IQM(y) of two ``(runs x tasks)`` matrices of the same runs and tasks (row ``i``
    one run, column ``j`` one task in both), with a 95 % percentile CI from rliable's
    ``StratifiedBootstrap`` of both matrices with shared indices: a draw of run ``i`` for
    task ``j`` takes that run's scores of the task in both, so the CI is the paired one.
    numpy's global seed is set to ``seed`` first (rliable draws from it).
    """
    from rliable.library import StratifiedBootstrap

    np.random.seed(seed)  # noqa: NPY002 - rliable draws from the global RNG
    bootstrap = StratifiedBootstrap(x, y)
    interval = bootstrap.conf_int(iqm_difference, reps=reps, size=0.95, method="percentile")
    return Estimate(float(iqm_difference(x, y)[0]), float(interval[0, 0]), float(interval[1, 0]))


@dataclass
class Transfer:
    """Every number of the report.

    :param plan: the plan.
    :param seeds: ``{method: [seed, ...]}``.
    :param returns: ``{method: {split: (runs, tasks)}}`` per-task mean returns, task order as
        ``plan.train`` in both splits.
    :param successes: the same for success rates.
    :param estimates: ``{method: {split or DROP: Estimate}}``, and ``{DIFFERENCE: {split:
        Estimate}}`` when both methods are there.
    :param reps: bootstrap repetitions.
    """

    plan: TransferPlan
    seeds: dict[str, list[int]]
    returns: dict[str, dict[str, np.ndarray]]
    successes: dict[str, dict[str, np.ndarray]]
    estimates: dict[str, dict[str, Estimate]]
    reps: int

    @property
    def methods(self) -> list[str]:
        """The methods, cDDQN first."""
        return list(self.returns)

    def task_points(self, method: str, split: str) -> np.ndarray:
        """(tasks,) point IQM over runs of each task."""
        from rliable import metrics

        scores = self.returns[method][split]
        return np.array(
            [metrics.aggregate_iqm(scores[:, j : j + 1]) for j in range(scores.shape[1])]
        )


def analyse(plan: TransferPlan, reps: int = 5000) -> Transfer:
    """The estimates of the plan's results files (their last row)."""
    seeds: dict[str, list[int]] = {}
    lists: dict[str, dict[str, dict[str, list[np.ndarray]]]] = {"returns": {}, "successes": {}}
    for job in plan.jobs:
        results = load_results(job.path)
        seeds.setdefault(job.run.method, []).append(job.run.seed)
        for metric, by_method in lists.items():
            for split in SPLITS:
                row = results.task_means(split, metric=metric)[-1]  # type: ignore[arg-type]
                by_method.setdefault(job.run.method, {}).setdefault(split, []).append(row)
    returns, successes = (
        {m: {s: np.stack(rows) for s, rows in splits.items()} for m, splits in lists[k].items()}
        for k in ("returns", "successes")
    )
    estimates: dict[str, dict[str, Estimate]] = {}
    for method, scores in returns.items():
        estimates[method] = final_iqm(dict(scores), reps, 0)
        estimates[method][DROP] = paired_difference(scores["test"], scores["train"], reps)
    if CDDQN in returns and MOE in returns:
        pairs = {s: (returns[CDDQN][s], returns[MOE][s]) for s in SPLITS}
        estimates[DIFFERENCE] = iqm_differences(pairs, reps)
    return Transfer(plan, seeds, returns, successes, estimates, reps)


# -- report ---------------------------------------------------------------------------------
def plot_transfer(t: Transfer, out: Path) -> list[Path]:
    """``transfer_iqm``: IQM [95 % CI] per method on each set, the drop per method, and each
    task's point IQM on the training set (x) against the other set (y)."""
    import matplotlib.pyplot as plt

    names = {split: s.name for split, s in zip(SPLITS, (t.plan.train, t.plan.other), strict=True)}
    colours = {CDDQN: "tab:blue", MOE: "tab:orange"}
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), gridspec_kw={"width_ratios": [3, 2, 3]})
    rows = [(m, s) for m in t.methods for s in SPLITS]
    for i, (method, split) in enumerate(rows):
        e = t.estimates[method][split]
        hatch = "" if split == "train" else "//"
        axes[0].barh(i, e.upper - e.lower, left=e.lower, height=0.6, color=colours[method],
                     alpha=0.5, hatch=hatch)  # fmt: skip
        axes[0].vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
    axes[0].set_yticks(range(len(rows)), [f"{SHORT[m]}, {names[s]}" for m, s in rows])
    axes[0].invert_yaxis()
    axes[0].set_xlabel("IQM of per-task mean return (95 % CI)")
    axes[0].set_title("IQM per method and task set")
    for i, method in enumerate(t.methods):
        e = t.estimates[method][DROP]
        axes[1].barh(i, e.upper - e.lower, left=e.lower, height=0.6, color=colours[method],
                     alpha=0.5)  # fmt: skip
        axes[1].vlines(e.value, i - 0.3, i + 0.3, color="k", lw=2)
    axes[1].axvline(0.0, color="grey", lw=1)
    axes[1].set_yticks(range(len(t.methods)), [SHORT[m] for m in t.methods])
    axes[1].invert_yaxis()
    axes[1].set_xlabel("IQM difference (paired 95 % CI)")
    axes[1].set_title(f"drop: {names['test']} − {names['train']}")
    for method in t.methods:
        x, y = t.task_points(method, "train"), t.task_points(method, "test")
        axes[2].scatter(x, y, s=28, color=colours[method], alpha=0.8, label=SHORT[method])
    low, high = axes[2].get_xlim()
    low, high = min(low, axes[2].get_ylim()[0]), max(high, axes[2].get_ylim()[1])
    axes[2].plot([low, high], [low, high], color="grey", lw=1, ls="--")
    axes[2].set_xlim(low, high)
    axes[2].set_ylim(low, high)
    axes[2].set_xlabel(f"{names['train']}: task IQM over runs")
    axes[2].set_ylabel(f"{names['test']}: task IQM over runs")
    axes[2].set_title("per task (below the diagonal: worse)")
    axes[2].legend()
    for ax in axes[:2]:
        ax.use_sticky_edges = False  # pad the bars' ends too
        ax.margins(x=0.06)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, out, "transfer_iqm")


def _organism(context: np.ndarray) -> str:
    """The organism types of interest of a (7,) context, ``+``-joined."""
    return "+".join(o for o, m in zip(ORGANISM_TYPES, context[3:], strict=True) if m)


def write_tasks_csv(t: Transfer, path: Path) -> None:
    """``tasks.csv``: per method and task, the mean current [m/s] (world frame, x east, y
    north), the organism types of interest, the point IQM over runs on each set and its drop,
    and the mean success rates."""
    train, other = t.plan.train, t.plan.other
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["method", "task", "c_x_mps", "c_y_mps", "organism", "iqm_train",
                      "iqm_test", "drop", "success_train", "success_test"])  # fmt: skip
        for method in t.methods:
            points = {s: t.task_points(method, s) for s in SPLITS}
            rates = {s: t.successes[method][s].mean(axis=0) for s in SPLITS}
            for j, task in enumerate(train):
                c = other[j].context
                out.writerow([
                    method, task.name, f"{c[0]:g}", f"{c[1]:g}", _organism(c),
                    f"{points['train'][j]:.6g}", f"{points['test'][j]:.6g}",
                    f"{points['test'][j] - points['train'][j]:.6g}",
                    f"{rates['train'][j]:.6g}", f"{rates['test'][j]:.6g}",
                ])  # fmt: skip


def _describe(tasks: TaskSet) -> str:
    options = dict(tasks[0].options) if len({repr(dict(t.options)) for t in tasks}) == 1 else {}
    shown = ", ".join(f"`{k}` {v}" for k, v in options.items()) or "none (a constant current)"
    return f"`{tasks.name}` ({len(tasks)} tasks; options: {shown}): {tasks.description}"


def _summary_lines(t: Transfer, directory: Path) -> list[str]:
    train, other = t.plan.train.name, t.plan.other.name
    episodes = t.plan.jobs[0].episodes
    lines = [
        f"# Transfer from `{train}` to `{other}`: {directory}",
        "",
        f"- env id: `{ENV_ID}`; runs: " + "; ".join(f"{m} seeds {s}" for m, s in t.seeds.items()),
        f"- training set: {_describe(t.plan.train)}",
        f"- evaluated set: {_describe(t.plan.other)}",
        f"- {episodes} episode(s) per task and set, greedy actions, episode seed {EVAL_SEED}. "
        "Paired: the sets have the same task names and episode e of a task starts from the "
        "reset seed of (episode seed, task name, e) in both, so the same start and organism "
        "field; a time-varying current draws from a generator spawned from the episode's",
        "- score: a task's mean return over its episodes; IQM over runs x tasks (rliable "
        "`aggregate_iqm`), 95 % stratified-bootstrap CIs (percentile), "
        f"{t.reps} reps, numpy global seed 0 before each; drop = IQM({other}) − IQM({train}) "
        "of the same runs and tasks, CI from the bootstrap of both with shared indices "
        "(paired); cDDQN − MoE: the IQMs' difference, independent runs",
        "",
        "## Per method",
        "",
        f"| method | runs | {train} IQM [95 % CI] | {other} IQM [95 % CI] | drop [95 % CI] | "
        f"tasks lower / higher | {train} success | {other} success |",
        "|---" * 8 + "|",
    ]
    for method in t.methods:
        e = t.estimates[method]
        drops = t.task_points(method, "test") - t.task_points(method, "train")
        rates = [f"{t.successes[method][s].mean():.3f}" for s in SPLITS]
        lines.append(
            f"| {SHORT[method]} | {len(t.seeds[method])} | {e['train'].fmt()} | "
            f"{e['test'].fmt()} | {e[DROP].fmt()} | {int((drops < 0).sum())} / "
            f"{int((drops > 0).sum())} | {rates[0]} | {rates[1]} |"
        )
    if DIFFERENCE in t.estimates:
        e = t.estimates[DIFFERENCE]
        lines.append(f"| {SHORT[DIFFERENCE]} | | {e['train'].fmt()} | {e['test'].fmt()} | | | | |")
    lines += [
        "",
        "Tasks lower / higher: tasks whose point IQM over runs is lower / higher on "
        f"`{other}`; success: mean success rate over runs x tasks x episodes.",
        "",
        "## Per task (point IQM over runs)",
        "",
        "| task | "
        + " | ".join(f"{SHORT[m]} {s}" for m in t.methods for s in (train, other))
        + " |",
        "|---" * (1 + 2 * len(t.methods)) + "|",
    ]
    points = {(m, s): t.task_points(m, s) for m in t.methods for s in SPLITS}
    for j, name in enumerate(t.plan.train.names):
        values = [f"{points[m, s][j]:.3g}" for m in t.methods for s in SPLITS]
        lines.append(f"| {name} | " + " | ".join(values) + " |")
    stems = [f"`{m}_seed_{s}.npz`" for m, seeds in t.seeds.items() for s in seeds]
    lines += [
        "",
        "## Files",
        "",
        "- `transfer_iqm.png`, `.pdf`; `tasks.csv` (per method and task); "
        f"`{TASKS_FILE}` (the evaluated set)",
        f"- results files (`reef_sb3.evaluation` format; split `train`: {train}, `test`: "
        f"{other}): {', '.join(stems)}",
    ]
    return lines


def write_report(t: Transfer, directory: Path) -> Path:
    """Write the figure, ``tasks.csv`` and ``summary.md`` into the plan's folder; return the
    summary."""
    out = t.plan.out
    plot_transfer(t, out)
    write_tasks_csv(t, out / "tasks.csv")
    summary = out / "summary.md"
    summary.write_text("\n".join(_summary_lines(t, directory)) + "\n")
    return summary


# -- command line ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``reef-experiment transfer`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="reef-experiment transfer",
        description="Play an AUV experiment's final cDDQN and MoE policies on their training "
        "set and on another set with the same task names (e.g. reef_auv/dynamic: the "
        "training tasks with a time-varying current), paired episode by episode; rliable "
        "IQM per method and set and the drop between them.",
    )
    parser.add_argument("dir", metavar="DIR", type=Path, help="experiment folder (run auv)")
    parser.add_argument("--tasks", required=True, metavar="SET",
                        help="a built-in task set (e.g. reef_auv/dynamic) or a YAML file, with "
                        "the training set's task names")  # fmt: skip
    parser.add_argument("--episodes", type=int, default=25,
                        help="episodes per task and set (default 25)")  # fmt: skip
    parser.add_argument("--seeds", nargs="+", metavar="S",
                        help="a number N (seeds 0..N-1) or a list; default: every finished "
                        "run")  # fmt: skip
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), help="default: both")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--out", type=Path,
                        help="output folder (default DIR/transfer-<set name, / as ->)")  # fmt: skip
    parser.add_argument("--reps", type=int, default=5000,
                        help="bootstrap repetitions (default 5000)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``reef-experiment transfer``; return the exit status (see the module
    docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    args = build_parser().parse_args(argv)
    started = time.time()
    try:
        plan = plan_transfer(args)
        plan.out.mkdir(parents=True, exist_ok=True)
        record_tasks(plan)
        print(
            f"{len(plan.jobs)} run(s) x ({plan.train.name} + {plan.other.name}) x "
            f"{len(plan.train)} tasks -> {plan.out}"
        )
        evaluate_runs(plan.jobs, args.workers)
        transfer = analyse(plan, args.reps)
    except GeneraliseError as exc:
        print(f"reef-experiment transfer: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    summary = write_report(transfer, args.dir)
    print(f"report written: {summary} ({time.time() - started:.0f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
