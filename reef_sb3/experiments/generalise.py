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
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.evaluation.results import ResultsWriter, load_results
from reef_sb3.experiments.cli import _seeds
from reef_sb3.experiments.report import CDDQN, MOE, Estimate, final_iqm, interval_estimates
from reef_sb3.experiments.report.memory import recorded_model
from reef_sb3.experiments.runner import DONE_FILE, EXPERIMENT_FILE
from reef_sb3.experiments.specs import METHODS
from reef_sb3.tasks import (
    AUV_MAX_CURRENT,
    ORGANISM_TYPES,
    Task,
    TaskSet,
    as_task_set,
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

ENV_ID = "ReefAUV-v0"
EVAL_SEED = 0
"""Seed of the evaluation episodes (:mod:`reef_sb3.evaluation.seeding`), the same for every run."""
CONTEXT_ATOL = 1e-6
"""Per-entry tolerance [m/s] for a grid current to count as a training current."""
DIFFERENCE = f"{CDDQN}-{MOE}"
"""Key of the difference cDDQN − MoE in the estimates and ``cells.csv``."""


class GeneraliseError(ValueError):
    """Bad input: printed as one line, exit status 2."""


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
@dataclass(frozen=True)
class RunRef:
    """A finished training run.

    :param method: ``cddqn`` or ``moe``.
    :param seed: its training seed.
    :param run_dir: reef-train's run folder (holds ``ReefAUV-v0.zip``).
    """

    method: str
    seed: int
    run_dir: Path

    @property
    def stem(self) -> str:
        """``<method>_seed_<s>``, the name of its results file."""
        return f"{self.method}_seed_{self.seed}"


def check_experiment(directory: Path) -> None:
    """Check that ``DIR/experiment.json`` describes an experiment on ``ReefAUV-v0``.

    :raises GeneraliseError: no such file, bad JSON, or another env.
    """
    path = directory / EXPERIMENT_FILE
    if not path.is_file():
        raise GeneraliseError(
            f"{directory} is not an experiment folder (no {EXPERIMENT_FILE}); make one with "
            "reef-experiment run auv"
        )
    try:
        experiment = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GeneraliseError(f"{path} is not valid JSON ({exc})") from None
    env_id = experiment.get("env_id")
    if env_id != ENV_ID:
        raise GeneraliseError(
            f"{directory} is an experiment on {env_id}, not {ENV_ID}: generalise evaluates "
            "the AUV task's currents"
        )


def find_runs(
    directory: Path, methods: Sequence[str] | None, seeds: Sequence[int] | None
) -> list[RunRef]:
    """The finished runs of ``methods`` (default all) and ``seeds`` (default all), cDDQN
    first, by seed: those with a ``runs/<method>/seed_<s>/done.json``, whose recorded run
    folder is looked up as the report's memory table does
    (:func:`~reef_sb3.experiments.report.memory.recorded_model`).

    :raises GeneraliseError: none found, or a ``done.json`` that cannot be read.
    """
    chosen = [m for m in METHODS if methods is None or m in methods]
    refs = []
    for method in chosen:
        for done in (directory / "runs" / method).glob(f"seed_*/{DONE_FILE}"):
            seed = int(done.parent.name.removeprefix("seed_"))
            if seeds is not None and seed not in seeds:
                continue
            try:
                model = recorded_model(directory, method, seed, ENV_ID)
            except ValueError as exc:
                raise GeneraliseError(str(exc)) from None
            refs.append(RunRef(method, seed, Path(model).parent))
    if not refs:
        which = f"methods {chosen}" + ("" if seeds is None else f", seeds {list(seeds)}")
        raise GeneraliseError(
            f"no finished runs under {directory / 'runs'} ({which}): a run is finished once "
            "runs/<method>/seed_<s>/done.json exists (reef-experiment run auv)"
        )
    return sorted(refs, key=lambda r: (chosen.index(r.method), r.seed))


def open_run(run: RunRef) -> tuple[str, str, Any]:
    """The run's algorithm, model file and env settings, found as ``reef-enjoy --run-dir``
    finds them (:func:`reef_sb3.zoo.enjoy_run.find_run`, :func:`~reef_sb3.zoo.enjoy_run.run_env`:
    ``config.yml``'s ``env_kwargs`` and ``env_wrapper``; always ``ContextObservation`` for the
    MoE).

    :return: ``(algo, model path, RunEnv)``.
    :raises GeneraliseError: no run or model there, another algorithm than the method's, a
        VecNormalize run.
    """
    from reef_sb3.zoo.enjoy import build_parser
    from reef_sb3.zoo.enjoy_run import EnjoyError, find_run, run_env

    try:
        args = build_parser().parse_args(["--run-dir", str(run.run_dir)])
        algo, model_path, log_path, env_name = find_run(args)
        if algo != METHODS[run.method]:
            raise EnjoyError(f"{run.run_dir} was trained with --algo {algo}, not {run.method}")
        settings = run_env(algo, model_path, log_path, env_name, None)
    except EnjoyError as exc:
        raise GeneraliseError(f"{run.method} seed {run.seed}: {exc}") from None
    if settings.vecnormalize is not None:
        raise GeneraliseError(f"{run.method} seed {run.seed}: VecNormalize runs are not supported")
    return algo, model_path, settings


def training_set(run: RunRef) -> TaskSet:
    """The run's training task set (its ``env_kwargs["tasks"]``, :func:`open_run`).

    :raises GeneraliseError: a training set that cannot be read or is not a finite set.
    """
    tasks = open_run(run)[2].tasks
    try:
        return as_task_set(tasks, what=f"{run.stem}'s training tasks")
    except (TypeError, ValueError) as exc:
        raise GeneraliseError(f"{exc}; the training tasks must be a finite task set") from None


def training_contexts(runs: Sequence[RunRef]) -> np.ndarray:
    """(n, 7) distinct contexts of the runs' training task sets (:func:`training_set`).

    :raises GeneraliseError: a training set that cannot be read or is not a finite set.
    """
    return np.unique(np.concatenate([training_set(run).contexts for run in runs]), axis=0)


def is_training(contexts: np.ndarray, train: np.ndarray) -> np.ndarray:
    """(n,) whether each row of ``contexts`` (n, d) is one of ``train`` (k, d)."""
    close = np.abs(contexts[:, None, :] - train[None, :, :]) <= CONTEXT_ATOL
    return close.all(axis=2).any(axis=1)


# -- evaluation -----------------------------------------------------------------------------
@dataclass(frozen=True)
class EvalJob:
    """One run to evaluate on some tasks (everything a worker process needs).

    :param run: the run.
    :param task_sets: one or two task sets, played as the evaluator's train and test tasks:
        its task order is the first set's then the second's, and tasks of the two sets that
        share a name share their episodes' seeds (:mod:`reef_sb3.evaluation.seeding`).
    :param splits: the split label of each task in that order, written to the results file.
    :param episodes: episodes per task.
    :param path: the results file to write.
    """

    run: RunRef
    task_sets: tuple[TaskSet, ...] = field(repr=False)
    splits: tuple[str, ...] = field(repr=False)
    episodes: int
    path: Path

    @property
    def task_names(self) -> list[str]:
        """The tasks' names, in the results file's order."""
        return [name for tasks in self.task_sets for name in tasks.names]


def grid_job(
    run: RunRef, grid: CurrentGrid, train: np.ndarray, episodes: int, path: Path
) -> EvalJob:
    """The job of ``run`` on ``grid``: split ``train`` for the tasks whose context is one of
    ``train`` ((k, 7) training contexts), else ``test``."""
    tasks = grid.task_set()
    splits = np.where(is_training(tasks.contexts, train), "train", "test")
    return EvalJob(run, (tasks,), tuple(splits.tolist()), episodes, path)


def _evaluator(task_sets: tuple[TaskSet, ...], episodes: int, settings: Any) -> Any:
    """The batched evaluator of ``task_sets`` (train tasks, and test tasks if two) on envs
    built like the run's (``settings``: its ``RunEnv``); the wrapper class is read back from
    the run's wrapper callable."""
    from reef_sb3.evaluation import MultiTaskEvaluator
    from reef_sb3.evaluation.multitask import wrapper_of

    wrapper, wrapper_kwargs = wrapper_of(ENV_ID, settings.env_kwargs, settings.wrapper)
    return MultiTaskEvaluator(
        ENV_ID, *task_sets, n_eval_episodes=episodes, env_kwargs=settings.env_kwargs,
        wrapper=wrapper, wrapper_kwargs=wrapper_kwargs, seed=EVAL_SEED,
    )  # fmt: skip


def evaluate_job(job: EvalJob) -> float:
    """Play ``job``'s run on every task of the job and write its results file; return the
    wall time [s].

    :raises GeneraliseError: the run cannot be found or loaded (:func:`open_run`).
    """
    import torch

    from reef_sb3.zoo.enjoy_run import EnjoyError, load_model

    torch.set_num_threads(1)
    started = time.time()
    algo, model_path, settings = open_run(job.run)
    try:
        model = load_model(algo, model_path, device="cpu")
    except EnjoyError as exc:
        raise GeneraliseError(f"{job.run.method} seed {job.run.seed}: {exc}") from None
    evaluator = _evaluator(job.task_sets, job.episodes, settings)
    try:
        returns, successes, lengths = evaluator.play(model)
    finally:
        evaluator.close()
    writer = ResultsWriter(
        job.path, task_names=evaluator.task_names, task_sets=job.splits,
        contexts=evaluator.contexts, n_episodes=job.episodes, seed=job.run.seed,
        method=job.run.method, env_id=ENV_ID, eval_seed=EVAL_SEED,
    )  # fmt: skip
    steps = getattr(model, "steps_per_policy", getattr(model, "num_timesteps", 0))
    writer.append(int(steps), returns, successes, lengths)
    return time.time() - started


def check_existing(job: EvalJob) -> None:
    """Check that ``job.path`` holds this job's evaluation of this run.

    :raises GeneraliseError: it was written for other tasks, splits, episodes or another run.
    """
    old = load_results(job.path)
    expected = (job.task_names, list(job.splits), job.episodes, job.run.method, job.run.seed)
    found = (
        old.task_names.tolist(), old.task_sets.tolist(), old.n_episodes, old.method, old.seed
    )  # fmt: skip
    if found != expected or old.eval_seed != EVAL_SEED:
        raise GeneraliseError(
            f"{job.path} holds another evaluation ({old.method} seed {old.seed}, "
            f"{old.n_tasks} tasks x {old.n_episodes} episodes; this one: "
            f"{len(job.splits)} x {job.episodes}); pass another --out or delete it"
        )


def evaluate_runs(jobs: Sequence[EvalJob], workers: int = 1) -> None:
    """Evaluate the jobs whose results file is missing (in-process, or in ``workers`` spawned
    processes); print one line per run.

    :raises GeneraliseError: an existing file of another evaluation (:func:`check_existing`).
    """
    todo = []
    for job in jobs:
        if job.path.is_file():
            check_existing(job)
            print(f"{job.run.stem}: already evaluated ({job.path})")
        else:
            todo.append(job)

    def report(job: EvalJob, seconds: float) -> None:
        print(
            f"{job.run.stem}: {len(job.splits)} tasks x {job.episodes} episodes in "
            f"{seconds:.0f} s "
            f"-> {job.path}",
            flush=True,
        )

    if workers <= 1 or len(todo) <= 1:
        for job in todo:
            report(job, evaluate_job(job))
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=context) as pool:
        for job, seconds in zip(todo, pool.map(evaluate_job, todo), strict=True):
            report(job, seconds)


# -- analysis -------------------------------------------------------------------------------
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


def iqm_difference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(1,) IQM(x) − IQM(y) of two ``(runs x tasks)`` matrices (rliable ``aggregate_iqm``)."""
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)])


def iqm_differences(
    pairs: Mapping[str, tuple[np.ndarray, np.ndarray]], reps: int, seed: int = 0
) -> dict[str, Estimate]:
    """IQM(x) − IQM(y) with a 95 % CI (rliable's stratified bootstrap of both ``(runs x tasks)``
    matrices, independently) for each ``key: (x, y)``."""
    points, intervals = interval_estimates(dict(pairs), iqm_difference, reps, seed)
    return {
        k: Estimate(float(points[k][0]), float(intervals[k][0, 0]), float(intervals[k][1, 0]))
        for k in pairs
    }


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


def seed_list(values: list[str] | None) -> list[int] | None:
    """``--seeds`` as a list (:func:`reef_sb3.experiments.cli._seeds`: ``N`` is seeds
    ``0..N-1``), or None (every finished run)."""
    if values is None:
        return None
    seeds = _seeds(values)
    return list(range(seeds)) if isinstance(seeds, int) else seeds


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
