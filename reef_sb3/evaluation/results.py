"""Per-run evaluation results: one ``.npz`` file per training run, appended after each evaluation.

The file is what later analysis aggregates over runs with rliable, so it keeps the raw
per-episode outcomes, not only means. Arrays (``T`` evaluations, ``N`` tasks, ``E`` episodes
per task and evaluation, ``d`` context length):

=================  ============  ===============================================================
key                shape, dtype  meaning
=================  ============  ===============================================================
``format_version`` () int64      :data:`FORMAT_VERSION` (currently 2)
``timesteps``      (T,) int64    training steps at each evaluation, strictly increasing
``returns``        (T, N, E) f8  undiscounted episode returns (as SB3's ``Monitor`` counts them)
``successes``      (T, N, E) b1  ``info["is_success"]`` at the end of each episode
``lengths``        (T, N, E) i8  episode lengths [steps]
``wall_time``      (T,) f8       Unix time [s] at which each row was appended
``task_names``     (N,) str      task names, e.g. ``"north/red"`` (unique within a split)
``task_sets``      (N,) str      split of each task: ``"train"`` or ``"test"``
``contexts``       (N, d) f4     each task's context vector
``seed``           () int64      the training run's seed (the rliable "run")
``eval_seed``      () int64      seed of the evaluation episodes
``episode_seeding`` () str       how each episode's ``reset`` seed follows from ``eval_seed``,
                                 the task name and the episode index (see below)
``method``         () str        e.g. ``"cddqn"``, ``"moe"``
``env_id``         () str        e.g. ``"ReefGrid-Fixed-v0"``
=================  ============  ===============================================================

Strings are stored as numpy unicode arrays, so ``np.load(path)`` works without
``allow_pickle``. Task order is the evaluator's: all train tasks, then all test tasks.

Episode seeds (format 2): episode ``e`` of task ``task_name`` starts with
``reset(seed=numpy.random.SeedSequence([eval_seed, zlib.crc32(task_name.encode("utf-8")),
e]).generate_state(1, dtype=numpy.uint32)[0])``, the string
:data:`~reef_sb3.evaluation.seeding.EPISODE_SEEDING` stored as ``episode_seeding``; so every
evaluation of a run plays the same episodes, whatever the batch size. Format 1 files (no
``episode_seeding``; read as :data:`LEGACY_EPISODE_SEEDING`) seeded one env per task with
``eval_seed`` and played its episodes in a row.

Writing rules (:class:`ResultsWriter`):

- every append rewrites the whole file atomically (a temporary file in the same folder, then
  ``os.replace``), so a crash leaves the previous complete file, never a partial one;
- an existing file is never replaced silently: opening it raises ``FileExistsError`` unless
  ``resume=True`` (load its rows and append after them; task list, episode count, contexts,
  env id, method, seeds and episode seeding must match, else ``ValueError``) or
  ``overwrite=True`` (start empty; the old file is replaced at the first append);
- rows must come with strictly increasing ``timesteps`` and the writer's exact shapes.

For rliable: ``RunResults.task_means(split)[t]`` is one run's row of the
``(num_runs x num_tasks)`` score matrix at evaluation ``t``; stack it over runs (files).
``RunResults.scores(split)`` keeps the episodes: ``(T, n_tasks_in_split, E)``.
"""

from __future__ import annotations

import os
import time
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.stats import trim_mean

from reef_sb3.evaluation.seeding import EPISODE_SEEDING
from reef_sb3.files import write_atomically

__all__ = [
    "FORMAT_VERSION",
    "LEGACY_EPISODE_SEEDING",
    "ResultsWriter",
    "RunResults",
    "iqm",
    "load_results",
    "save_results",
]

FORMAT_VERSION = 2
"""Version of the results file format; bump it on any incompatible change (2: per-episode
seeds, ``episode_seeding``)."""

LEGACY_EPISODE_SEEDING = (
    "sequential: one env per task, reset with seed=eval_seed before its first episode, "
    "episodes played in a row (results format 1)"
)
"""``episode_seeding`` of a format 1 file, which does not store it."""

Metric = Literal["returns", "successes", "lengths"]


def iqm(scores: Any) -> float:
    """Interquartile mean of all values in ``scores`` (any shape, pooled).

    ``scipy.stats.trim_mean(scores, 0.25, axis=None)``, which is what
    ``rliable.metrics.aggregate_iqm`` computes: drop ``int(0.25 * n)`` values at each end of the
    sorted values, average the rest.

    :param scores: array-like of numbers, e.g. (n_tasks, n_episodes) returns.
    :return: the IQM; NaN for an empty input.
    """
    values = np.asarray(scores, dtype=np.float64).ravel()
    if values.size == 0:
        return float("nan")
    return float(trim_mean(values, 0.25, axis=None))


@dataclass(frozen=True)
class RunResults:
    """The contents of one results file (format in the module docstring).

    :param timesteps: (T,) int64 training steps of each evaluation.
    :param returns: (T, N, E) float64 episode returns.
    :param successes: (T, N, E) bool episode successes.
    :param lengths: (T, N, E) int64 episode lengths [steps].
    :param task_names: (N,) str task names.
    :param task_sets: (N,) str split of each task (``"train"``/``"test"``).
    :param contexts: (N, d) float32 task contexts.
    :param seed: the training run's seed.
    :param method: method name, e.g. ``"cddqn"``.
    :param env_id: Gymnasium env id.
    :param eval_seed: seed of the evaluation episodes.
    :param wall_time: (T,) float64 Unix time of each evaluation [s].
    :param format_version: :data:`FORMAT_VERSION` of the file.
    :param episode_seeding: how the episode seeds follow from ``eval_seed`` (module docstring).
    """

    timesteps: np.ndarray
    returns: np.ndarray
    successes: np.ndarray
    lengths: np.ndarray
    task_names: np.ndarray
    task_sets: np.ndarray
    contexts: np.ndarray
    seed: int
    method: str
    env_id: str
    eval_seed: int = 0
    wall_time: np.ndarray | None = None
    format_version: int = FORMAT_VERSION
    episode_seeding: str = EPISODE_SEEDING

    def __post_init__(self) -> None:
        n_evals = self.timesteps.shape[0]
        n_tasks = self.task_names.shape[0]
        for key in ("returns", "successes", "lengths"):
            arr = getattr(self, key)
            if arr.ndim != 3 or arr.shape[:2] != (n_evals, n_tasks):
                raise ValueError(
                    f"{key} has shape {arr.shape}, expected ({n_evals}, {n_tasks}, n_episodes)"
                )
        if not (self.returns.shape == self.successes.shape == self.lengths.shape):
            raise ValueError("returns, successes and lengths must have the same shape")
        if self.task_sets.shape != (n_tasks,) or self.contexts.shape[0] != n_tasks:
            raise ValueError(
                f"task_sets {self.task_sets.shape} and contexts {self.contexts.shape} must have "
                f"{n_tasks} rows, like task_names"
            )
        if self.wall_time is not None and self.wall_time.shape != (n_evals,):
            raise ValueError(f"wall_time has shape {self.wall_time.shape}, expected ({n_evals},)")

    # -- sizes ----------------------------------------------------------------------------
    @property
    def n_evals(self) -> int:
        """Number of evaluations T."""
        return int(self.timesteps.shape[0])

    @property
    def n_tasks(self) -> int:
        """Number of tasks N (all splits)."""
        return int(self.task_names.shape[0])

    @property
    def n_episodes(self) -> int:
        """Episodes per task and evaluation E."""
        return int(self.returns.shape[2])

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits present, in file order (e.g. ``("train", "test")``)."""
        return tuple(dict.fromkeys(str(s) for s in self.task_sets))

    # -- selections -----------------------------------------------------------------------
    def task_indices(self, split: str | None = None) -> np.ndarray:
        """(n,) int indices of the tasks of ``split`` (all tasks if None).

        :raises KeyError: no task has that split.
        """
        if split is None:
            return np.arange(self.n_tasks)
        idx = np.flatnonzero(self.task_sets == split)
        if idx.size == 0:
            raise KeyError(f"no task in split {split!r}; splits: {list(self.splits)}")
        return idx

    def names(self, split: str | None = None) -> list[str]:
        """Task names of ``split`` (all if None), in file order."""
        return [str(n) for n in self.task_names[self.task_indices(split)]]

    def scores(self, split: str | None = None, metric: Metric = "returns") -> np.ndarray:
        """(T, n_tasks_in_split, E) float64 per-episode scores of ``split``.

        :param split: ``"train"``, ``"test"`` or None (all tasks).
        :param metric: ``"returns"``, ``"successes"`` (0/1) or ``"lengths"``.
        """
        if metric not in ("returns", "successes", "lengths"):
            raise ValueError(f"metric must be 'returns', 'successes' or 'lengths', got {metric!r}")
        arr = getattr(self, metric)[:, self.task_indices(split), :]
        return arr.astype(np.float64)

    def task_means(self, split: str | None = None, metric: Metric = "returns") -> np.ndarray:
        """(T, n_tasks_in_split) per-task mean over episodes; row ``t`` is this run's row of
        rliable's ``(num_runs x num_tasks)`` score matrix at evaluation ``t``."""
        return self.scores(split, metric).mean(axis=2)

    def iqm(self, split: str | None = None, metric: Metric = "returns") -> np.ndarray:
        """(T,) IQM over tasks x episodes of ``split`` at each evaluation (see :func:`iqm`)."""
        scores = self.scores(split, metric)
        return np.array([iqm(row) for row in scores], dtype=np.float64)

    # -- (de)serialisation ----------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The ``{key: array}`` mapping stored in the ``.npz`` file."""
        wall_time = self.wall_time
        if wall_time is None:
            wall_time = np.full(self.n_evals, np.nan)
        return {
            "format_version": np.asarray(self.format_version, dtype=np.int64),
            "timesteps": np.asarray(self.timesteps, dtype=np.int64),
            "returns": np.asarray(self.returns, dtype=np.float64),
            "successes": np.asarray(self.successes, dtype=bool),
            "lengths": np.asarray(self.lengths, dtype=np.int64),
            "wall_time": np.asarray(wall_time, dtype=np.float64),
            "task_names": np.asarray(self.task_names, dtype=str),
            "task_sets": np.asarray(self.task_sets, dtype=str),
            "contexts": np.asarray(self.contexts, dtype=np.float32),
            "seed": np.asarray(self.seed, dtype=np.int64),
            "eval_seed": np.asarray(self.eval_seed, dtype=np.int64),
            "episode_seeding": np.asarray(self.episode_seeding, dtype=str),
            "method": np.asarray(self.method, dtype=str),
            "env_id": np.asarray(self.env_id, dtype=str),
        }


def save_results(path: str | os.PathLike[str], results: RunResults) -> None:
    """Write ``results`` to ``path`` atomically (:func:`reef_sb3.files.write_atomically`);
    creates the folder if needed."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:  # a file object: np.savez would append .npz to the name
            np.savez(fh, **results.to_arrays())

    write_atomically(path, write)


def load_results(path: str | os.PathLike[str]) -> RunResults:
    """Read a results file written by :class:`ResultsWriter`.

    :raises FileNotFoundError: no file at ``path``.
    :raises ValueError: a file that is not a readable ``.npz`` (damaged, cut short), a missing
        key, inconsistent shapes, or a newer format version; the message names ``path``.
    """
    try:
        return _read_results(path)
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        if isinstance(error, FileNotFoundError):
            raise
        raise ValueError(f"{path} is not a readable results file (damaged?): {error}") from None
    except ValueError as error:
        if str(path) in str(error):
            raise
        raise ValueError(f"{path} is not a readable results file (damaged?): {error}") from None


def _read_results(path: str | os.PathLike[str]) -> RunResults:
    """:func:`load_results` without its translation of read errors."""
    with np.load(Path(path), allow_pickle=False) as data:
        missing = [
            k
            for k in ("format_version", "timesteps", "returns", "successes", "lengths")
            + ("task_names", "task_sets", "contexts", "seed", "method", "env_id")
            if k not in data.files
        ]
        if missing:
            raise ValueError(f"{path} is not a reef-sb3 results file: missing keys {missing}")
        version = int(data["format_version"])
        if version > FORMAT_VERSION:
            raise ValueError(
                f"{path} has results format version {version}; this reef-sb3 reads up to "
                f"{FORMAT_VERSION}: upgrade reef-sb3"
            )
        n_evals = data["timesteps"].shape[0]
        return RunResults(
            timesteps=data["timesteps"].astype(np.int64),
            returns=data["returns"].astype(np.float64),
            successes=data["successes"].astype(bool),
            lengths=data["lengths"].astype(np.int64),
            task_names=data["task_names"].astype(str),
            task_sets=data["task_sets"].astype(str),
            contexts=data["contexts"].astype(np.float32),
            seed=int(data["seed"]),
            method=str(data["method"]),
            env_id=str(data["env_id"]),
            eval_seed=int(data["eval_seed"]) if "eval_seed" in data.files else 0,
            wall_time=(
                data["wall_time"].astype(np.float64)
                if "wall_time" in data.files
                else np.full(n_evals, np.nan)
            ),
            format_version=version,
            episode_seeding=(
                str(data["episode_seeding"])
                if "episode_seeding" in data.files
                else LEGACY_EPISODE_SEEDING
            ),
        )


class ResultsWriter:
    """Accumulates evaluation rows for one run and rewrites its results file after each.

    :param path: the ``.npz`` file, or None to keep the rows in memory only.
    :param task_names: (N,) task names, in the order of the rows' task axis.
    :param task_sets: (N,) split of each task (``"train"``/``"test"``).
    :param contexts: (N, d) task contexts.
    :param n_episodes: episodes per task and evaluation E.
    :param seed: the training run's seed.
    :param method: method name, e.g. ``"cddqn"``.
    :param env_id: Gymnasium env id.
    :param eval_seed: seed of the evaluation episodes.
    :param episode_seeding: how the episode seeds follow from ``eval_seed`` (module docstring).
    :param resume: if ``path`` exists, load its rows and append after them.
    :param overwrite: if ``path`` exists, start empty and replace it at the first append.
    :raises FileExistsError: ``path`` exists and neither ``resume`` nor ``overwrite`` is set.
    :raises ValueError: ``resume`` on a file with other tasks, episode count, contexts, env id,
        method, seeds or episode seeding; both ``resume`` and ``overwrite``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        task_names: Sequence[str],
        task_sets: Sequence[str],
        contexts: Any,
        n_episodes: int,
        seed: int = 0,
        method: str = "",
        env_id: str = "",
        eval_seed: int = 0,
        resume: bool = False,
        overwrite: bool = False,
        episode_seeding: str = EPISODE_SEEDING,
    ) -> None:
        if resume and overwrite:
            raise ValueError("give at most one of resume=True and overwrite=True")
        self.path = None if path is None else Path(path)
        self.task_names = np.asarray(list(task_names), dtype=str)
        self.task_sets = np.asarray(list(task_sets), dtype=str)
        self.contexts = np.asarray(contexts, dtype=np.float32)
        n_tasks = self.task_names.shape[0]
        if n_tasks == 0 or self.task_sets.shape != (n_tasks,):
            raise ValueError("task_names and task_sets must be non-empty and of equal length")
        if self.contexts.ndim != 2 or self.contexts.shape[0] != n_tasks:
            raise ValueError(f"contexts must be ({n_tasks}, d), got {self.contexts.shape}")
        if int(n_episodes) < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        self.n_episodes = int(n_episodes)
        self.seed, self.eval_seed = int(seed), int(eval_seed)
        self.method, self.env_id = str(method), str(env_id)
        self.episode_seeding = str(episode_seeding)

        self._timesteps: list[int] = []
        self._returns: list[np.ndarray] = []
        self._successes: list[np.ndarray] = []
        self._lengths: list[np.ndarray] = []
        self._wall_time: list[float] = []
        if self.path is not None and self.path.exists():
            if resume:
                self._load_previous(load_results(self.path))
            elif not overwrite:
                raise FileExistsError(
                    f"results file {self.path} already exists; pass resume=True to append to "
                    "it, overwrite=True to replace it, or choose another results_path"
                )

    def _load_previous(self, old: RunResults) -> None:
        problems = []
        if old.task_names.tolist() != self.task_names.tolist():
            problems.append(f"task_names {old.task_names.tolist()} != {self.task_names.tolist()}")
        if old.task_sets.tolist() != self.task_sets.tolist():
            problems.append(f"task_sets {old.task_sets.tolist()} != {self.task_sets.tolist()}")
        if old.n_episodes != self.n_episodes:
            problems.append(f"n_episodes {old.n_episodes} != {self.n_episodes}")
        if old.contexts.shape != self.contexts.shape or not np.allclose(
            old.contexts, self.contexts
        ):
            problems.append("contexts differ")
        for key in ("env_id", "method", "seed", "eval_seed", "episode_seeding"):
            if getattr(old, key) != getattr(self, key):
                problems.append(f"{key} {getattr(old, key)!r} != {getattr(self, key)!r}")
        if problems:
            raise ValueError(
                f"cannot resume {self.path}: the file was written for another setup ("
                + "; ".join(problems)
                + "); use overwrite=True or another results_path"
            )
        self._timesteps = [int(t) for t in old.timesteps]
        self._returns = list(old.returns)
        self._successes = list(old.successes)
        self._lengths = list(old.lengths)
        wall = old.wall_time if old.wall_time is not None else np.full(old.n_evals, np.nan)
        self._wall_time = [float(w) for w in wall]

    @property
    def n_evals(self) -> int:
        """Number of rows so far (including resumed ones)."""
        return len(self._timesteps)

    @property
    def last_timestep(self) -> int | None:
        """``timesteps`` of the last row, or None before the first."""
        return self._timesteps[-1] if self._timesteps else None

    def append(
        self,
        timesteps: int,
        returns: Any,
        successes: Any,
        lengths: Any,
        wall_time: float | None = None,
    ) -> RunResults:
        """Add one evaluation row and rewrite the file (if any) atomically.

        :param timesteps: training steps at this evaluation; larger than the last row's.
        :param returns: (N, E) episode returns.
        :param successes: (N, E) episode successes.
        :param lengths: (N, E) episode lengths.
        :param wall_time: Unix time [s]; default now.
        :return: all rows so far.
        :raises ValueError: a wrong shape or a timestep not after the last one.
        """
        shape = (self.task_names.shape[0], self.n_episodes)
        rows = {}
        for key, value, dtype in (
            ("returns", returns, np.float64),
            ("successes", successes, bool),
            ("lengths", lengths, np.int64),
        ):
            arr = np.asarray(value, dtype=dtype)
            if arr.shape != shape:
                raise ValueError(
                    f"{key} has shape {arr.shape}, but this results file holds "
                    f"(n_tasks, n_episodes) = {shape} per evaluation (tasks "
                    f"{self.task_names.tolist()})"
                )
            rows[key] = arr
        if self._timesteps and int(timesteps) <= self._timesteps[-1]:
            raise ValueError(
                f"timesteps must increase: got {int(timesteps)} after {self._timesteps[-1]}"
            )
        self._timesteps.append(int(timesteps))
        self._returns.append(rows["returns"])
        self._successes.append(rows["successes"])
        self._lengths.append(rows["lengths"])
        self._wall_time.append(time.time() if wall_time is None else float(wall_time))
        results = self.results
        if self.path is not None:
            save_results(self.path, results)
        return results

    @property
    def results(self) -> RunResults:
        """All rows so far as a :class:`RunResults`."""
        n_tasks = self.task_names.shape[0]
        empty = (0, n_tasks, self.n_episodes)

        def stack(rows: list[np.ndarray], dtype: Any) -> np.ndarray:
            return np.stack(rows).astype(dtype) if rows else np.zeros(empty, dtype=dtype)

        return RunResults(
            timesteps=np.asarray(self._timesteps, dtype=np.int64),
            returns=stack(self._returns, np.float64),
            successes=stack(self._successes, bool),
            lengths=stack(self._lengths, np.int64),
            task_names=self.task_names.copy(),
            task_sets=self.task_sets.copy(),
            contexts=self.contexts.copy(),
            seed=self.seed,
            method=self.method,
            env_id=self.env_id,
            eval_seed=self.eval_seed,
            wall_time=np.asarray(self._wall_time, dtype=np.float64),
            episode_seeding=self.episode_seeding,
        )
