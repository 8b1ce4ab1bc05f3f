"""Replaying an AUV experiment's trained runs on other tasks, shared by ``reef-experiment
generalise`` (a grid of currents) and ``reef-experiment transfer`` (a same-named task set):
finding each finished run (its ``done.json``) and its final model, evaluation jobs with the
batched :class:`~reef_sb3.evaluation.MultiTaskEvaluator` writing resumable results files, and
the cDDQN − MoE IQM differences.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reef_sb3.evaluation.results import ResultsWriter, load_results
from reef_sb3.experiments.cli import _seeds
from reef_sb3.experiments.report import CDDQN, MOE, Estimate, interval_estimates
from reef_sb3.experiments.report.memory import recorded_model
from reef_sb3.experiments.runner import DONE_FILE, EXPERIMENT_FILE
from reef_sb3.experiments.specs import METHODS
from reef_sb3.tasks import (
    TaskSet,
    as_task_set,
)

__all__ = [
    "DIFFERENCE",
    "CONTEXT_ATOL",
    "ENV_ID",
    "EVAL_SEED",
    "EvalJob",
    "GeneraliseError",
    "RunRef",
    "check_existing",
    "check_experiment",
    "evaluate_job",
    "evaluate_runs",
    "find_runs",
    "iqm_difference",
    "iqm_differences",
    "is_training",
    "open_run",
    "seed_list",
    "training_contexts",
    "training_set",
]

ENV_ID = "ReefAUV-v0"
DIFFERENCE = f"{CDDQN}-{MOE}"
"""Key of the difference cDDQN − MoE in the estimates and ``cells.csv``."""
EVAL_SEED = 0
"""Seed of the evaluation episodes (:mod:`reef_sb3.evaluation.seeding`), the same for every run."""
CONTEXT_ATOL = 1e-6
"""Per-entry tolerance [m/s] for a grid current to count as a training current."""


class GeneraliseError(ValueError):
    """Bad input: printed as one line, exit status 2."""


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


def seed_list(values: list[str] | None) -> list[int] | None:
    """``--seeds`` as a list (:func:`reef_sb3.experiments.cli._seeds`: ``N`` is seeds
    ``0..N-1``), or None (every finished run)."""
    if values is None:
        return None
    seeds = _seeds(values)
    return list(range(seeds)) if isinstance(seeds, int) else seeds
