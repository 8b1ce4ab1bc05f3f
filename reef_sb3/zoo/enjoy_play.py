"""``reef-enjoy``'s rollouts: rounds of seeded episodes on every task, and their summary.

A *round* is one episode of every task; episode ``e`` of a task is reset with
:func:`~reef_sb3.evaluation.seeding.episode_seed` ``(seed, task name, e)``, the seeds of the
training evaluation (:class:`~reef_sb3.evaluation.MultiTaskEvaluator`), and played by
:func:`~reef_sb3.evaluation.episodes.play_episodes` in the evaluator's eval envs. Rounds are
played until ``max_rounds`` are done or, with a step budget, until the rounds played have
spent ``budget`` env steps in all (the round that reaches it is kept whole, so every task has
the same number of whole episodes), whichever comes first.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.type_aliases import PolicyPredictor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from tqdm import tqdm

from reef_sb3.evaluation.episodes import play_episodes
from reef_sb3.evaluation.results import iqm
from reef_sb3.evaluation.seeding import episode_seed
from reef_sb3.zoo.enjoy_run import EnjoyError
from reef_sb3.zoo.video import VecFrameRecorder

__all__ = ["Rollouts", "format_table", "normalized", "play_rounds", "summarize"]


@dataclasses.dataclass(frozen=True)
class Rollouts:
    """The episodes of :func:`play_rounds`, ``N`` tasks x ``R`` rounds.

    :param returns: (N, R) float64 episode returns.
    :param successes: (N, R) bool ``info["is_success"]`` at each episode's end.
    :param lengths: (N, R) int64 episode lengths [steps].
    :param times: (R,) seconds from ``started`` to the end of each round's batch.
    :param started: Unix time [s] of the start.
    :param frames: per task, the recorded frames of its episodes in order (empty lists
        without a recorder).
    """

    returns: np.ndarray
    successes: np.ndarray
    lengths: np.ndarray
    times: np.ndarray
    started: float
    frames: list[list[np.ndarray]]


class _NormalizedReturns(VecEnvWrapper):
    """Drop ``info["episode"]`` (``Monitor``'s return of the raw rewards), so that
    :func:`play_episodes` sums the rewards this env returns: VecNormalize's normalised ones."""

    def reset(self) -> VecEnvObs:
        """Reset the wrapped env."""
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        """Step the wrapped env; its infos lose ``"episode"``."""
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            info.pop("episode", None)
        return obs, rewards, dones, infos


def normalized(venv: VecEnv, stats_path: str, norm_reward: bool) -> VecEnv:
    """``venv`` normalised with a run's VecNormalize statistics, frozen (``training=False``):
    observations as the model saw them in training; rewards too if ``norm_reward`` (rl_zoo3's
    ``--norm-reward``), and then the returns are sums of the normalised rewards.

    :raises EnjoyError: the file cannot be loaded, or its observation shape is not the env's.
    """
    try:
        stats = VecNormalize.load(stats_path, venv)
    except Exception as exc:  # unpickling raises many kinds; a shape mismatch AssertionError
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot use the VecNormalize stats {stats_path}: {message}") from None
    stats.training = False
    stats.norm_reward = bool(norm_reward)
    return _NormalizedReturns(stats) if norm_reward else stats


def play_rounds(
    policy: PolicyPredictor,
    venv: VecEnv,
    task_names: Sequence[str],
    *,
    seed: int,
    deterministic: bool,
    max_rounds: int | None,
    budget: int | None,
    n_envs: int = 1,
    recorder: VecFrameRecorder | None = None,
    max_frames: int = 0,
    progress: bool = False,
) -> Rollouts:
    """Play rounds of seeded episodes (see the module docstring), ``n_envs`` rounds at once.

    :param venv: ``n_envs * N`` sub-envs that play one episode per ``reset()``; sub-env
        ``k * N + t`` plays task ``t`` (of ``task_names``) in the ``k``-th round of a batch.
    :param max_rounds: the most rounds, or None for no limit.
    :param budget: the env steps after which no round is started, or None for no budget;
        ``max_rounds`` and ``budget`` are not both None.
    :param recorder: the :class:`VecFrameRecorder` in ``venv``'s stack, to keep frames.
    :param max_frames: with a recorder, the most frames kept per task.
    :param progress: show a tqdm progress bar (episodes, or steps with a budget).
    """
    n = len(task_names)
    if budget is not None:
        bar = tqdm(total=budget, unit="step", disable=not progress)
    elif max_rounds is not None:
        bar = tqdm(total=max_rounds * n, unit="episode", disable=not progress)
    else:
        raise ValueError("play_rounds needs max_rounds or budget")
    rounds: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    times: list[float] = []
    frames: list[list[np.ndarray]] = [[] for _ in range(n)]
    steps = 0

    def more() -> bool:
        return (max_rounds is None or len(rounds) < max_rounds) and (
            budget is None or steps < budget
        )

    started, clock = time.time(), time.perf_counter()
    try:
        while more():
            first = len(rounds)
            seeds = [
                episode_seed(seed, name, first + k) for k in range(n_envs) for name in task_names
            ]
            if recorder is not None:
                recorder.limits = [
                    max_frames - len(frames[t]) for _ in range(n_envs) for t in range(n)
                ]
            played = play_episodes(policy, venv, seeds, deterministic)
            now = time.perf_counter() - clock
            for k in range(n_envs):
                if not more():
                    break
                part = slice(k * n, (k + 1) * n)
                rounds.append((played.returns[part], played.successes[part], played.lengths[part]))
                times.append(now)
                steps += int(played.lengths[part].sum())
                bar.update(min(steps, budget) - bar.n if budget is not None else n)
                if recorder is not None:
                    for t in range(n):
                        frames[t] += recorder.frames[k * n + t][: max_frames - len(frames[t])]
    finally:
        bar.close()
    returns, successes, lengths = (np.stack(column, axis=1) for column in zip(*rounds, strict=True))
    return Rollouts(returns, successes, lengths, np.asarray(times), started, frames)


def summarize(
    task_names: Sequence[str], task_splits: Sequence[str], rollouts: Rollouts, timesteps: int
) -> dict[str, Any]:
    """The rollouts as :meth:`MultiTaskEvaluator.evaluate` gives an evaluation: ``timesteps``,
    ``task_names``, ``task_sets`` (the splits), ``returns``/``successes``/``lengths`` (N, R)
    and, per split present, ``iqm_return``, ``mean_return``, ``success_rate`` (over tasks x
    episodes) and ``tasks`` (per task ``mean_return``, ``std_return``, ``success_rate``,
    ``mean_length``)."""
    out: dict[str, Any] = {
        "timesteps": int(timesteps),
        "task_names": list(task_names),
        "task_sets": list(task_splits),
        "returns": rollouts.returns,
        "successes": rollouts.successes,
        "lengths": rollouts.lengths,
    }
    splits = np.asarray(task_splits)
    for split in ("train", "test"):
        idx = np.flatnonzero(splits == split)
        if idx.size == 0:
            continue
        returns, successes = rollouts.returns[idx], rollouts.successes[idx]
        out[split] = {
            "iqm_return": iqm(returns),
            "mean_return": float(returns.mean()),
            "success_rate": float(successes.mean()),
            "tasks": {
                task_names[i]: {
                    "mean_return": float(rollouts.returns[i].mean()),
                    "std_return": float(rollouts.returns[i].std()),
                    "success_rate": float(rollouts.successes[i].mean()),
                    "mean_length": float(rollouts.lengths[i].mean()),
                }
                for i in idx
            },
        }
    return out


def format_table(result: dict[str, Any]) -> str:
    """The per-task table and the per-split means of a :func:`summarize` result."""
    names = result["task_names"]
    width = max([4, *(len(n) for n in names)])
    lines = [f"{'task':<{width}}  split  mean_return  +/-      std  success  episodes"]
    for i, (name, split) in enumerate(zip(names, result["task_sets"], strict=True)):
        returns = result["returns"][i]
        success = 100.0 * float(result["successes"][i].mean())
        lines.append(
            f"{name:<{width}}  {split:<5}  {returns.mean():11.2f}  +/- {returns.std():8.2f}"
            f"  {success:6.1f}%  {returns.size:8d}"
        )
    lines += ["", "split  tasks  mean_return  iqm_return  success"]
    for split in ("train", "test"):
        if split in result:
            s = result[split]
            lines.append(
                f"{split:<5}  {len(s['tasks']):5d}  {s['mean_return']:11.2f}  "
                f"{s['iqm_return']:10.2f}  {100.0 * s['success_rate']:6.1f}%"
            )
    return "\n".join(lines)


def write_reward_log(
    folder: str,
    stems: Sequence[str],
    result: dict[str, Any],
    rollouts: Rollouts,
    env_id: str,
) -> dict[str, str]:
    """rl_zoo3's ``--reward-log``: one SB3 ``Monitor`` file per task,
    ``<folder>/<stem>.monitor.csv`` (``r``, ``l``, ``t``, ``is_success``; ``t`` is when the
    episode's batch ended), readable with ``stable_baselines3.common.monitor.load_results``.

    :return: ``{task name: file path}``.
    """
    paths: dict[str, str] = {}
    for i, (name, split) in enumerate(zip(result["task_names"], result["task_sets"], strict=True)):
        header = {"t_start": rollouts.started, "env_id": env_id, "task": name, "split": split}
        writer = ResultsWriter(
            os.path.join(folder, stems[i]), header=header, extra_keys=("is_success",)
        )
        try:
            for e in range(rollouts.returns.shape[1]):
                writer.write_row(
                    {
                        "r": round(float(rollouts.returns[i, e]), 6),
                        "l": int(rollouts.lengths[i, e]),
                        "t": round(float(rollouts.times[e]), 6),
                        "is_success": bool(rollouts.successes[i, e]),
                    }
                )
        finally:
            writer.close()
        paths[name] = writer.file_handler.name
    return paths
