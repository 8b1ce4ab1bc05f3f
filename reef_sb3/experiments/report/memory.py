"""The memory table: parameters and bytes on disk of each method's final model.

The model of a run is the one the run recorded: ``reef-experiment run`` writes
``runs/<method>/seed_<s>/done.json`` when a run finishes (:mod:`reef_sb3.experiments.runner`),
whose ``run_dir`` is reef-train's run folder; the final model is ``<run_dir>/<env_id>.zip``
(cDDQN: a ``reef_sb3.DDQN``; MoE: a ``MixtureOfExperts``). Nothing else in the folder is
looked at: a run without a record, or whose recorded model is missing or does not load, is
named in the row's note, and a method none of whose runs has a usable record is not
available.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from reef_sb3.experiments.report.loading import MOE, ExperimentData
from reef_sb3.experiments.runner import DONE_FILE

__all__ = ["MemoryRow", "memory_table", "recorded_model"]

MAX_PROBLEMS = 3
"""Problems (unloadable or missing recorded models) named in a row's note, at most."""


@dataclass(frozen=True)
class MemoryRow:
    """Memory of one method's final policy (``None`` where no model file was found).

    :param note: the runs without a usable record (why the method is not available when no
        run has one); empty when every run has one.
    """

    method: str
    parameters: int | None
    disk_bytes: int | None
    model_path: Path | None
    note: str = ""


def _run_dir(seed_dir: Path, recorded: str) -> Path:
    """The run folder a ``done.json`` in ``seed_dir`` records, in this experiment folder.

    The runner records ``<out>/runs/<method>/seed_<s>/<algo>/<env>_<n>``, ``<out>`` as given
    to ``reef-experiment run`` (often relative to its working directory); the part below the
    run's own folder (``runs/<method>/seed_<s>``, where ``done.json`` lies) is taken relative
    to ``seed_dir``, so the record holds wherever the experiment folder now is and wherever
    the report runs from. A recorded path that does not pass through the run's folder is used
    as written.
    """
    parts = Path(recorded).parts
    anchor = seed_dir.parts[-3:]
    for i in range(len(parts) - len(anchor), -1, -1):
        if parts[i : i + len(anchor)] == anchor:
            return seed_dir.joinpath(*parts[i + len(anchor) :])
    return Path(recorded)


def recorded_model(directory: Path, method: str, seed: int, env_id: str) -> Path | None:
    """The final model recorded by run ``seed`` of ``method`` under ``directory``:
    ``<run_dir>/<env_id>.zip``, ``run_dir`` from ``runs/<method>/seed_<seed>/done.json``
    (whether the file exists is the caller's check).

    :return: the model's path; ``None`` when the run has no ``done.json``.
    :raises ValueError: the record cannot be read or holds no ``run_dir``.
    """
    seed_dir = directory / "runs" / method / f"seed_{seed}"
    record = seed_dir / DONE_FILE
    if not record.is_file():
        return None
    name = record.relative_to(directory)
    try:
        state = json.loads(record.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{name} unreadable ({type(exc).__name__})") from None
    run_dir = state.get("run_dir") if isinstance(state, dict) else None
    if not isinstance(run_dir, str) or not run_dir:
        raise ValueError(f"{name} records no run_dir")
    return _run_dir(seed_dir, run_dir) / f"{env_id}.zip"


def _measure(method: str, path: Path) -> tuple[int, int]:
    """``(parameters, bytes on disk)`` of the model at ``path``."""
    if method == MOE:
        from reef_sb3.moe import MixtureOfExperts

        mixture = MixtureOfExperts.load(path, device="cpu")
        return int(mixture.parameter_count()), int(MixtureOfExperts.disk_size_bytes(path))
    from reef_sb3 import DDQN

    model = DDQN.load(path, device="cpu")
    return int(sum(p.numel() for p in model.q_net.parameters())), int(path.stat().st_size)


def _row(data: ExperimentData, method: str) -> MemoryRow:
    """The memory of ``method``: its first run (by seed) whose recorded model loads."""
    seeds = list(dict.fromkeys(r.seed for r in data.runs[method]))
    unrecorded: list[int] = []
    problems: list[str] = []
    measured: tuple[int, int, Path] | None = None
    for seed in seeds:
        try:
            model = recorded_model(data.directory, method, seed, data.env_id)
        except ValueError as exc:
            problems.append(f"seed {seed}: {exc}")
            continue
        if model is None:
            unrecorded.append(seed)
            continue
        if measured is not None:
            continue
        if not model.is_file():
            problems.append(f"seed {seed}: recorded model {model} is missing")
            continue
        try:
            params, size = _measure(method, model)
        except Exception as exc:  # noqa: BLE001 - an unloadable model is reported, not fatal
            problems.append(f"seed {seed}: {model.name}: {type(exc).__name__}")
            continue
        measured = (params, size, model)
    parts = []
    if unrecorded:
        listed = ", ".join(str(s) for s in unrecorded)
        parts.append(f"no run record (runs/{method}/seed_<s>/{DONE_FILE}) for seed(s) {listed}")
    parts += problems[:MAX_PROBLEMS]
    if measured is None:
        return MemoryRow(method, None, None, None, "; ".join(parts))
    return MemoryRow(method, *measured, note="; ".join(parts))


def memory_table(data: ExperimentData) -> list[MemoryRow]:
    """Parameters and bytes on disk of each method's final model, the model each run
    recorded (:func:`recorded_model`), measured on the first run (by seed) whose recorded
    model loads. cDDQN: ``q_net`` parameters of ``reef_sb3.DDQN.load``; MoE:
    ``MixtureOfExperts.parameter_count()`` and ``disk_size_bytes``."""
    return [_row(data, method) for method in data.methods]
