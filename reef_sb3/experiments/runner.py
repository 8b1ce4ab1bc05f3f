"""Run an experiment: a grid of independent ``reef-train`` runs (method x seed).

Folder layout of an experiment ``<out>``::

    <out>/experiment.json                 name, preset, env, budgets, seeds, methods, configs
    <out>/configs/<method>.yml            the resolved zoo config of each method (env id key)
    <out>/runs/<method>/seed_<s>/         one run: reef-train's ``-f`` folder
        done.json                         written once the run finished
        train.log                         the run's stdout and stderr
        <algo>/<env>_1/                   reef-train's run folder
            results.npz                   learning curves (reef_sb3.evaluation format)
            <env>.zip                     final model (cDDQN) or mixture (MoE)
            rl_model_<k>_steps.zip        checkpoints (CHECKPOINTS_PER_RUN of them)
    <out>/partial/<method>/seed_<s>.<n>/  unfinished runs moved aside (never deleted)

cDDQN: one ``reef-train --algo ddqn`` per seed. MoE: one ``reef-train --algo moe`` per seed
(the experts trained together in one process, batched; steps and evaluation points per
expert).

Re-running skips finished runs (``done.json``, or the final model present) and redoes
unfinished ones: a run with a checkpoint is resumed (``reef-train --resume``), any other
unfinished run is moved to ``<out>/partial/`` and started again. A finished run's replay
buffers (``*replay_buffer*.pkl``, gigabytes at the paper's budgets, of no use once the run is
done) are deleted when ``done.json`` is written.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from reef_sb3.experiments.specs import (
    EXPERIMENTS,
    METHODS,
    Budget,
    resolve_config,
)
from reef_sb3.files import write_json_atomically

CHECKPOINTS_PER_RUN = 5
"""About how many checkpoints a run writes: every ``CHECKPOINTS_PER_RUN``-th of the budget,
rounded to a whole number of evaluation intervals (at least one). Each checkpoint of a paper
run writes its replay buffer (up to 1.7 GB for the AUV MoE), so one per evaluation would cost
minutes per run; a crash loses at most a fifth of a run."""
DONE_FILE = "done.json"
"""Marker written into a run's folder when it finished."""
ATTEMPTS_FILE = "attempts.json"
"""A run's earlier attempts that stopped unfinished (their wall times count in ``done.json``)."""
EXPERIMENT_FILE = "experiment.json"
"""The experiment's description, written at the start into ``<out>``."""


class ExperimentError(ValueError):
    """A problem with the command line or the experiment folder (one message)."""


@dataclass(frozen=True)
class Job:
    """One run of the grid.

    :param method: ``cddqn`` or ``moe``.
    :param seed: training seed.
    :param env_id: env id.
    :param config: path of the resolved zoo config.
    :param root: the run's folder (reef-train's ``-f``).
    :param out: the experiment folder.
    :param steps: steps per policy.
    :param save_freq: checkpoint frequency [steps per policy].
    """

    method: str
    seed: int
    env_id: str
    config: str
    root: str
    out: str
    steps: int
    save_freq: int

    @property
    def algo(self) -> str:
        """The ``reef-train --algo``."""
        return METHODS[self.method]


@dataclass
class Plan:
    """A resolved experiment.

    :param name: experiment name.
    :param preset: preset name.
    :param env_id: env id.
    :param budget: the budgets after overrides.
    :param seeds: the seeds.
    :param methods: the methods.
    :param configs: resolved config per method.
    :param out: the experiment folder.
    """

    name: str
    preset: str
    env_id: str
    budget: Budget
    seeds: list[int]
    methods: list[str]
    configs: dict[str, dict[str, Any]]
    out: Path

    def description(self) -> dict[str, Any]:
        """What ``experiment.json`` holds."""
        return {
            "name": self.name,
            "preset": self.preset,
            "env_id": self.env_id,
            "budget": asdict(self.budget),
            "steps_per_policy": self.budget.steps,
            "seeds": list(self.seeds),
            "methods": list(self.methods),
            "configs": self.configs,
        }

    def jobs(self) -> list[Job]:
        """The grid, method-major."""
        save_freq = checkpoint_interval(self.budget.steps, self.budget.eval_freq)
        return [
            Job(
                method,
                seed,
                self.env_id,
                str(self.out / "configs" / f"{method}.yml"),
                str(self.out / "runs" / method / f"seed_{seed}"),
                str(self.out),
                self.budget.steps,
                save_freq,
            )
            for method in self.methods
            for seed in self.seeds
        ]


def checkpoint_interval(steps: int, eval_freq: int) -> int:
    """Steps per policy between checkpoints (:data:`CHECKPOINTS_PER_RUN`): a multiple of
    ``eval_freq`` (>= 1), so checkpoints fall on evaluation points."""
    eval_freq = max(int(eval_freq), 1)
    return eval_freq * max(1, round(int(steps) / CHECKPOINTS_PER_RUN / eval_freq))


def make_plan(
    name: str,
    preset: str = "paper",
    *,
    out: str | os.PathLike[str] | None = None,
    steps: int | None = None,
    seeds: int | Iterable[int] | None = None,
    eval_freq: int | None = None,
    episodes: int | None = None,
    methods: Iterable[str] | None = None,
) -> Plan:
    """Resolve experiment ``name`` under ``preset`` with the given overrides."""
    if name not in EXPERIMENTS:
        raise ExperimentError(f"unknown experiment {name!r}; choose from {sorted(EXPERIMENTS)}")
    spec = EXPERIMENTS[name]
    if preset not in spec.presets:
        raise ExperimentError(f"{name} has no preset {preset!r}; choose {sorted(spec.presets)}")
    base = spec.presets[preset]
    if isinstance(seeds, int):
        seed_list = list(range(seeds))
    elif seeds is None:
        seed_list = list(range(base.seeds))
    else:
        seed_list = sorted({int(s) for s in seeds})
    if not seed_list:
        raise ExperimentError("no seeds to run")
    steps = int(base.steps if steps is None else steps)
    budget = Budget(
        steps, len(seed_list),
        int(min(base.eval_freq, steps) if eval_freq is None else eval_freq),
        int(base.episodes if episodes is None else episodes),
    )  # fmt: skip
    for flag, value in (
        ("--steps", budget.steps), ("--eval-freq", budget.eval_freq),
        ("--episodes", budget.episodes),
    ):  # fmt: skip
        if value <= 0:
            raise ExperimentError(f"{flag} must be positive, got {value}")
    method_list = list(methods or METHODS)
    unknown = sorted(set(method_list) - set(METHODS))
    if unknown:
        raise ExperimentError(f"unknown method(s) {unknown}; choose from {sorted(METHODS)}")
    configs = {m: resolve_config(m, spec.env_id, preset, budget) for m in method_list}
    folder = Path(out) if out is not None else Path("experiments") / f"{name}-{preset}"
    return Plan(name, preset, spec.env_id, budget, seed_list, method_list, configs, folder)


def prepare(plan: Plan) -> None:
    """Create ``plan.out`` with ``experiment.json`` and the configs, or check that the existing
    folder holds the same experiment (seeds may be added; anything else must match).

    :raises ExperimentError: the folder holds a different experiment, preset or settings.
    """
    plan.out.mkdir(parents=True, exist_ok=True)
    path = plan.out / EXPERIMENT_FILE
    new = plan.description()
    if path.exists():
        old = json.loads(path.read_text())
        for key in ("name", "preset", "env_id", "budget", "configs"):
            if key == "budget":
                differs = {k: v for k, v in old[key].items() if k != "seeds"} != {
                    k: v for k, v in new[key].items() if k != "seeds"
                }
            elif key == "configs":
                differs = any(m in old[key] and old[key][m] != new[key][m] for m in new[key])
            else:
                differs = old[key] != new[key]
            if differs:
                raise ExperimentError(
                    f"{plan.out} holds another experiment ({key}: {old[key]!r}, asked for "
                    f"{new[key]!r}); use another --out"
                )
        new["seeds"] = sorted(set(old["seeds"]) | set(new["seeds"]))
        new["methods"] = [m for m in METHODS if m in set(old["methods"]) | set(new["methods"])]
        new["configs"] = {**old["configs"], **new["configs"]}
        new["budget"]["seeds"] = len(new["seeds"])
        new["created"] = old.get("created")
    else:
        new["created"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    write_json_atomically(path, new)
    (plan.out / "configs").mkdir(exist_ok=True)
    for method, config in plan.configs.items():
        (plan.out / "configs" / f"{method}.yml").write_text(
            yaml.safe_dump({plan.env_id: config}, sort_keys=False)
        )


# -- one run (in the worker) ----------------------------------------------------------------
def _run_dirs(job: Job) -> list[Path]:
    return sorted(Path(job.root, job.algo).glob(f"{job.env_id}_*"))


def _move_aside(job: Job) -> str:
    dest_dir = Path(job.out, "partial", job.method)
    dest_dir.mkdir(parents=True, exist_ok=True)
    n = 1
    while (dest_dir / f"seed_{job.seed}.{n}").exists():
        n += 1
    dest = dest_dir / f"seed_{job.seed}.{n}"
    shutil.move(job.root, dest)
    return str(dest)


def _attempts(job: Job) -> list[dict[str, Any]]:
    """The run's earlier attempts that did not finish (``attempts.json``: start, wall time,
    status), oldest first."""
    path = Path(job.root, ATTEMPTS_FILE)
    return json.loads(path.read_text()) if path.is_file() else []


def _record_attempt(job: Job, started: float, status: str) -> None:
    """Add an attempt that stopped without finishing to ``attempts.json``."""
    attempt = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
        "wall_s": round(time.time() - started, 1),
        "status": status,
    }
    write_json_atomically(Path(job.root, ATTEMPTS_FILE), [*_attempts(job), attempt])


def _mark_done(job: Job, run_dir: Path, started: float, how: str) -> dict[str, Any]:
    """Write ``done.json``: ``wall_s`` of this attempt, ``wall_s_total`` with the earlier
    ones (:func:`_attempts`), after deleting the run's replay buffers."""
    earlier = _attempts(job)
    freed = 0
    for buffer in sorted(run_dir.glob("*replay_buffer*.pkl")):
        freed += buffer.stat().st_size
        buffer.unlink()
    state = {
        "method": job.method,
        "seed": job.seed,
        "env_id": job.env_id,
        "steps_per_policy": job.steps,
        "run_dir": str(run_dir),
        "results": str(run_dir / "results.npz"),
        "how": how,
        "wall_s": round(time.time() - started, 1),
        "wall_s_total": round(time.time() - started + sum(a["wall_s"] for a in earlier), 1),
        "attempts": len(earlier) + 1,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "replay_buffers_deleted_bytes": freed,
    }
    write_json_atomically(Path(job.root, DONE_FILE), state)
    return {**state, "status": "done"}


def is_done(job: Job) -> bool:
    """Whether ``job`` finished (``done.json`` present)."""
    return Path(job.root, DONE_FILE).is_file()


_STOP: list[int] = []
"""Signals a local worker received outside reef-train's own handler (see :func:`_worker_init`)."""


def run_job(job: Job) -> dict[str, Any]:
    """Run (or skip, resume, restart) one run of the grid in this process; return its state:
    ``status`` is ``skipped``, ``done``, ``interrupted`` (exit 130/143), ``busy`` (another
    process is running it: two commands on one experiment folder never run the same run) or
    ``failed``. The run is locked (``fcntl.flock`` on ``runs/<method>/.seed_<s>.lock``) while
    this process has it."""
    import fcntl

    base = {"method": job.method, "seed": job.seed}
    if is_done(job):
        return {**base, "status": "skipped"}
    lock_path = Path(job.out, "runs", job.method, f".seed_{job.seed}.lock")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return {**base, "status": "busy"}
        return _run_locked(job, base)


def _run_locked(job: Job, base: dict[str, Any]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    started = time.time()
    if is_done(job):  # finished by another process while this one waited for it
        return {**base, "status": "skipped"}
    if _STOP:
        return {**base, "status": "interrupted"}
    runs = _run_dirs(job)
    finished = [r for r in runs if (r / f"{job.env_id}.zip").is_file()]
    if finished:  # stopped between saving the model and writing done.json
        return _mark_done(job, finished[-1], started, "final model found")
    argv: list[str]
    how = "from scratch"
    if len(runs) == 1 and list(runs[0].glob("rl_model_*_steps.zip")):
        argv = ["--resume", str(runs[0])]
        how = "resumed"
    else:
        if Path(job.root).exists():
            moved = _move_aside(job)
            how = f"from scratch (partial run moved to {moved})"
        argv = [
            "--algo", job.algo, "--env", job.env_id, "-conf", job.config,
            "-f", job.root, "--seed", str(job.seed), "-n", str(job.steps),
            "--save-freq", str(job.save_freq), "--num-threads", "1",
        ]  # fmt: skip
    Path(job.root).mkdir(parents=True, exist_ok=True)
    from reef_sb3.zoo.train import main as reef_train

    with open(Path(job.root, "train.log"), "a") as log:
        log.write(f"\n=== reef-train {' '.join(argv)} ({how})\n")
        log.flush()
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                status = reef_train(argv)
            except SystemExit as error:  # argparse inside rl_zoo3
                status = int(error.code or 0) if not isinstance(error.code, str) else 2
            except Exception as error:  # noqa: BLE001  (reported, the grid goes on)
                import traceback

                traceback.print_exc()
                return {**base, "status": "failed", "error": repr(error)}
    if status == 0:
        runs = _run_dirs(job)
        if runs and (runs[-1] / f"{job.env_id}.zip").is_file():
            return _mark_done(job, runs[-1], started, how)
        return {**base, "status": "failed", "error": "reef-train left no final model"}
    if status in (130, 143):
        _STOP.append(status - 128)  # the signal reached reef-train: this worker starts no more
        _record_attempt(job, started, "interrupted")
        return {**base, "status": "interrupted"}
    _record_attempt(job, started, "failed")
    return {**base, "status": "failed", "error": f"reef-train exit status {status}"}


# -- backends -------------------------------------------------------------------------------
def _worker_init() -> None:
    """Local workers: one torch thread; SIGINT/SIGTERM outside training only set a flag (the
    worker then starts no new run; inside ``learn`` reef-train's handler saves a checkpoint),
    so that a signal never kills a worker while it writes files. On Linux a worker also gets
    SIGTERM when the process that started it dies (``prctl(PR_SET_PDEATHSIG)``), so that a
    killed ``reef-experiment`` leaves no worker running the rest of the grid on its own."""
    import torch

    torch.set_num_threads(1)
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG

    def on_signal(signum: int, frame: Any) -> None:
        _STOP.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


def _run_local(
    jobs: list[Job],
    workers: int,
    on_result: Callable[[dict[str, Any]], None],
    run: Callable[[Job], dict[str, Any]] = run_job,
) -> bool:
    """Run ``jobs`` (``run(job)`` each) in at most ``workers`` spawned processes at a time, a
    fresh process per run; False when stopped by a signal.

    A fresh process per run, because a run's memory is not given back to the system when it
    ends in a process that goes on: the fixed grid's cDDQN worker held 10.8 GB after four
    1M-step runs (about 2.8 GB of replay buffer each), and a MoE worker 13.4 GB in its second
    run; two such workers made a 24 GB machine swap itself to a standstill. (Python 3.11's
    ``max_tasks_per_child`` deadlocks for values above 1, cpython#115634; 1 is safe.)
    """
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    stopped: list[int] = []
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_worker_init,
        max_tasks_per_child=1,
    )

    def forward() -> None:
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            with contextlib.suppress(OSError):
                os.kill(process.pid, signal.SIGTERM)

    def on_signal(signum: int, frame: Any) -> None:
        stopped.append(signum)
        print(
            f"\nReceived {signal.Signals(signum).name}: stopping the runs (they save a "
            "checkpoint); re-run the same command to continue",
            file=sys.stderr,
        )
        for future in futures:
            future.cancel()
        forward()

    futures = {executor.submit(run, job): job for job in jobs}
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            if stopped:  # a run may have been setting up when the signal came: tell it again
                forward()
            for future in done:
                job = futures[future]
                if future.cancelled():
                    continue
                try:
                    on_result(future.result())
                except (BrokenProcessPool, KeyboardInterrupt):
                    on_result({"method": job.method, "seed": job.seed, "status": "interrupted"})
                except Exception as error:  # noqa: BLE001  (reported, the grid goes on)
                    on_result({"method": job.method, "seed": job.seed, "status": "failed",
                               "error": repr(error)})  # fmt: skip
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        executor.shutdown(wait=True, cancel_futures=True)
    return not stopped


def _run_ray(
    jobs: list[Job], address: str | None, on_result: Callable[[dict[str, Any]], None]
) -> bool:
    """Run ``jobs`` as Ray tasks (one CPU each) on the cluster at ``address`` (or a local
    one, or the one already initialised)."""
    try:
        import ray
    except ImportError as error:
        raise ExperimentError(
            "--backend ray needs Ray, an optional extra: pip install 'reef-sb3[ray]' "
            f"(or pip install 'ray[default]'); {error}"
        ) from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    # max_calls=1: a fresh worker process per run (memory, as in _run_local)
    remote = ray.remote(num_cpus=1, max_retries=0, max_calls=1)(run_job)
    refs = {remote.remote(job): job for job in jobs}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    on_result(ray.get(ref))
                except ray.exceptions.RayError as error:
                    job = refs[ref]
                    on_result({"method": job.method, "seed": job.seed, "status": "failed",
                               "error": str(error).splitlines()[0]})  # fmt: skip
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        return False
    return True


def run_plan(
    plan: Plan,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Prepare ``plan.out`` and run the runs of the grid that are not done yet.

    :returns: ``{"results": [state per run], "complete": bool, "stopped": bool}``.
    :raises ExperimentError: ``workers`` below 1, an unknown ``backend``.
    """
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ExperimentError(f"--workers must be a whole number >= 1, got {workers!r}")
    if backend not in ("local", "ray"):
        raise ExperimentError(f"unknown backend {backend!r}; valid: 'local', 'ray'")
    prepare(plan)
    jobs = plan.jobs()
    todo = [job for job in jobs if not is_done(job)]
    states: list[dict[str, Any]] = [
        {"method": j.method, "seed": j.seed, "status": "skipped"} for j in jobs if is_done(j)
    ]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), initial=len(states), desc=plan.name, unit="run")

    def on_result(state: dict[str, Any]) -> None:
        states.append(state)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{state['method']} seed {state['seed']}: {state['status']}")
        if state["status"] == "failed":
            print(
                f"\n{state['method']} seed {state['seed']} failed: {state.get('error')} "
                f"(see {Path(plan.out, 'runs', state['method'], 'seed_' + str(state['seed']))}"
                "/train.log)",
                file=sys.stderr,
            )

    try:
        if not todo:
            finished = True
        elif backend == "ray":
            finished = _run_ray(todo, address, on_result)
        elif backend == "local":
            finished = _run_local(todo, max(1, min(workers, len(todo))), on_result)
        else:
            raise ExperimentError(f"unknown backend {backend!r}")
    finally:
        if bar is not None:
            bar.close()
    complete = all(is_done(job) for job in jobs)
    return {"results": states, "complete": complete, "stopped": not finished}


__all__ = [
    "DONE_FILE",
    "EXPERIMENT_FILE",
    "ExperimentError",
    "Job",
    "Plan",
    "is_done",
    "make_plan",
    "prepare",
    "run_job",
    "run_plan",
]
