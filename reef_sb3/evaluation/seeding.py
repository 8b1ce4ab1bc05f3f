"""The seed of every evaluation episode.

Episode ``e`` (0-based) of the task named ``task_name``, in an evaluation with seed
``eval_seed``, starts with ``env.reset(seed=s)`` where ::

    s = numpy.random.SeedSequence(
        [eval_seed, zlib.crc32(task_name.encode("utf-8")), e]
    ).generate_state(1, dtype=numpy.uint32)[0]

(:func:`episode_seed`; the string :data:`EPISODE_SEEDING` says the same and is stored in every
results file as ``episode_seeding``). The seed depends on the task's *name*, not on its
position, so adding or removing tasks leaves the other tasks' episodes as they were; and on
nothing else, so an episode is the same whichever batch it is played in. A seeded reset fixes
all of an episode's randomness in ``ReefAUV-v0`` and ``ReefGrid-*`` (organism field, layout),
so a deterministic policy gets the same returns however the episodes are batched.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

__all__ = ["EPISODE_SEEDING", "episode_seed", "episode_seeds"]

EPISODE_SEEDING = (
    "numpy.random.SeedSequence([eval_seed, zlib.crc32(task_name.encode('utf-8')), episode])"
    ".generate_state(1, dtype=numpy.uint32)[0]"
)
"""How the seed of each evaluation episode is derived (see the module docstring)."""


def episode_seed(eval_seed: int, task_name: str, episode: int) -> int:
    """The ``reset`` seed of episode ``episode`` of task ``task_name`` (:data:`EPISODE_SEEDING`).

    :param eval_seed: the evaluation's seed, >= 0.
    :param task_name: the task's name (e.g. ``"north/red"``).
    :param episode: the episode's index within the task, >= 0.
    :return: an integer in ``[0, 2**32)``.
    :raises ValueError: a negative ``eval_seed`` or ``episode``.
    """
    if int(eval_seed) < 0 or int(episode) < 0:
        raise ValueError(
            f"eval_seed and episode must be >= 0, got eval_seed={eval_seed}, episode={episode}"
        )
    entropy = [int(eval_seed), zlib.crc32(str(task_name).encode("utf-8")), int(episode)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])


def episode_seeds(eval_seed: int, task_names: Sequence[str], n_episodes: int) -> np.ndarray:
    """(n_tasks, n_episodes) int64 array of :func:`episode_seed` for every task and episode."""
    return np.array(
        [[episode_seed(eval_seed, name, e) for e in range(int(n_episodes))] for name in task_names],
        dtype=np.int64,
    ).reshape(len(task_names), int(n_episodes))
