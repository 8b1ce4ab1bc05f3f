"""Batched multi-task evaluation against the evaluator it replaced, in the same process.

The paper's AUV protocol: every task of ``reef_auv/train`` and ``reef_auv/test`` (37) x 25
episodes, for

* an untrained cDDQN (``DDQN``, 2 x 128, seed 0; its greedy episodes are mostly short), and
* a scripted policy that circles (always "turn right"; it stays in the search area, so its
  episodes run to the 500-step limit),

played two ways:

* **old** -- the evaluator before batching, kept here as the reference (:func:`old_evaluate`):
  one cached one-env ``DummyVecEnv`` per task, seeded with the evaluation seed, and SB3's
  ``evaluate_policy`` playing the task's episodes one after the other;
* **new** -- :class:`reef_sb3.evaluation.MultiTaskEvaluator` (default batch: every episode of
  the protocol at once, all vehicles in one ``ReefAUVVecEnv``, one ``predict`` per step).

One more row times the MoE's share of such a step: one ``MixtureOfExperts.predict`` of 256
observations over 20 experts, against the same actions by every row's dispatch and each
expert's own ``predict`` (:func:`mixture_predict`).

Both are timed per evaluation with their envs already built (an evaluator builds them once
per run and keeps them); the new path's first evaluation, which builds its vectorised env, is
reported on its own row. The fixed-grid protocol (6 tasks x 25, untrained cDDQN 2 x 32) is
shown for comparison. ``quick=True`` plays fewer episodes per task (old: 1, new: 3) of every
task and extrapolates linearly to 25, which is conservative for the new path (a larger batch
costs less per episode); the rows say so.

Usage: ``python bench/speed_eval.py [--quick]`` (also part ``eval`` of
``bench/pipeline_speed.py``).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.ddqn import DDQN
from reef_sb3.evaluation import MultiTaskEvaluator
from reef_sb3.tasks import Task, task_set
from reef_sb3.wrappers import ContextObservation

PAPER_EPISODES = 25
"""Episodes per task of the paper's protocol."""

GOAL = ">= 5x faster than old"


class Circle:
    """A scripted policy (SB3's ``predict``) that always turns right: it circles near the
    start (7.8 m turn diameter, inside the 10 m search radius) until the step limit."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        return np.ones(len(observation), dtype=np.int64), None


def old_evaluate(
    policy: Any, envs: list[DummyVecEnv], n_episodes: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """The evaluator before batching, for one evaluation: for each task's one-env
    ``DummyVecEnv`` (see :func:`old_envs`), ``env.seed(seed)`` then SB3's
    ``evaluate_policy(n_eval_episodes=n_episodes)``, success from ``info["is_success"]``.

    :return: ``(returns (n_tasks, n_episodes), lengths (n_tasks, n_episodes))``.
    """
    returns, lengths, successes = [], [], []

    def record(locals_: dict[str, Any], _globals: dict[str, Any]) -> None:
        if locals_["done"] and "episode" in locals_["info"]:
            successes.append(bool(locals_["info"].get("is_success", False)))

    for env in envs:
        env.seed(seed)
        r, n = evaluate_policy(
            policy, env, n_eval_episodes=n_episodes, deterministic=True,
            return_episode_rewards=True, callback=record,
        )  # fmt: skip
        returns.append(r)
        lengths.append(n)
    return np.asarray(returns, dtype=np.float64), np.asarray(lengths, dtype=np.int64)


def old_envs(env_id: str, tasks: list[Task]) -> list[DummyVecEnv]:
    """The old evaluator's envs: ``DummyVecEnv([Monitor(ContextObservation(gym.make(env_id,
    context=c)))])`` per task."""

    def make(task: Task) -> DummyVecEnv:
        env = Monitor(ContextObservation(gym.make(env_id, context=task.context)))
        return DummyVecEnv([lambda: env])

    return [make(task) for task in tasks]


def _timed(fn: Any) -> tuple[float, Any]:
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def compare(
    label: str,
    env_id: str,
    splits: tuple[str, str],
    policy: Any,
    episodes_old: int,
    episodes_new: int,
    repeats: int = 1,
) -> list[dict[str, Any]]:
    """Time one evaluation of ``policy`` on every task of ``splits``, old path and new path,
    each extrapolated linearly to :data:`PAPER_EPISODES` episodes per task where it played
    fewer. Both are warmed up first, then timed ``repeats`` times, alternating, and the
    fastest of each kept (the machine is shared: the minimum is the least disturbed).
    Returns benchmark rows."""
    tasks = [t for split in splits for t in task_set(split)]
    n_tasks = len(tasks)
    envs = old_envs(env_id, tasks)
    evaluator = MultiTaskEvaluator(env_id, splits[0], splits[1], n_eval_episodes=episodes_new)
    old_evaluate(policy, envs[:1], 1)  # warm-up: first calls of torch and the env kernels
    build_s, _ = _timed(lambda: evaluator.evaluate(policy, timesteps=0))
    old_times, new_times = [], []
    for r in range(repeats):
        elapsed, (_, old_lengths) = _timed(lambda: old_evaluate(policy, envs, episodes_old))
        old_times.append(elapsed)
        elapsed, result = _timed(lambda r=r: evaluator.evaluate(policy, timesteps=r + 1))
        new_times.append(elapsed)
    for env in envs:
        env.close()
    evaluator.close()
    old_s, new_s = min(old_times), min(new_times)
    old_steps, new_steps = int(old_lengths.sum()), int(result["lengths"].sum())
    old_per_step, new_per_step = 1e6 * old_s / old_steps, 1e6 * new_s / new_steps
    old_s *= PAPER_EPISODES / episodes_old
    new_s *= PAPER_EPISODES / episodes_new

    protocol = f"{n_tasks} tasks x {PAPER_EPISODES} episodes"

    def played(n: int) -> str:
        how = "measured" if n == PAPER_EPISODES else f"extrapolated from {n} episodes/task"
        return f"{protocol}, {how}, best of {repeats}"

    return [
        {
            "name": f"{label}: old (evaluate_policy per task)",
            "value": old_s,
            "unit": "s/eval",
            "reference": f"{played(episodes_old)}; mean length {old_lengths.mean():.0f} steps, "
            f"{old_per_step:.0f} us/step",
        },
        {
            "name": f"{label}: new (batched, {evaluator.effective_batch_size} at once)",
            "value": new_s,
            "unit": "s/eval",
            "reference": f"{played(episodes_new)}; mean length "
            f"{result['lengths'].mean():.0f} steps, {new_per_step:.0f} us/episode step",
            "ratio": old_s / new_s,
            "goal": GOAL if env_id == "ReefAUV-v0" else "",
        },
        {
            "name": f"{label}: new, first evaluation (builds the envs)",
            "value": build_s,
            "unit": "s",
            "reference": f"{n_tasks} tasks x {episodes_new} episodes, not extrapolated",
        },
    ]


def physics_floor(n_envs: int = 222, steps: int = 30) -> dict[str, Any]:
    """``ReefAUVVecEnv`` with every vehicle running (circling), per vehicle and step: the
    physics the new path cannot go below, against one ``ReefAUV-v0`` step."""
    from reef_sb3.envs.reef_auv_vec import ReefAUVVecEnv

    single = gym.make("ReefAUV-v0", context=(0.0, 0.0, 0.0, 1, 0, 0, 0))
    single.reset(seed=0)
    venv = ReefAUVVecEnv(n_envs, context=(0.0, 0.0, 0.0, 1, 0, 0, 0), seed=0)
    venv.reset()
    turn = np.ones(n_envs, dtype=np.int64)
    for _ in range(3):
        venv.step(turn)
        single.step(1)
    batched_s, _ = _timed(lambda: [venv.step(turn) for _ in range(steps)])
    single_s, _ = _timed(lambda: [single.step(1) for _ in range(steps * 10)])
    venv.close()
    single.close()
    batched_us, single_us = 1e6 * batched_s / (steps * n_envs), 1e6 * single_s / (steps * 10)
    return {
        "name": f"ReefAUVVecEnv, {n_envs} vehicles running: physics per vehicle-step",
        "value": batched_us,
        "unit": "us",
        "reference": f"one ReefAUV-v0 step: {single_us:.0f} us (ratio: single / batched)",
        "ratio": single_us / batched_us,
    }


def mixture_predict(batch: int = 256, repeats: int = 300) -> dict[str, Any]:
    """One batched ``MixtureOfExperts.predict`` of the AUV protocol (20 untrained 2 x 128
    ``DDQN`` experts, ``batch`` observations whose contexts are drawn from the 37 tasks), as
    the evaluator calls it every step: each distinct context dispatched once and each lean
    expert's network on its rows (new) against every row's dispatch and each expert's own
    ``predict`` on its rows (old: the path before, and the one other experts take). Equal
    actions are asserted."""
    from reef_sb3.moe import MixtureOfExperts

    train, test = task_set("reef_auv/train"), task_set("reef_auv/test")
    env = ContextObservation(gym.make("ReefAUV-v0", tasks="reef_auv/train"))
    net = {"net_arch": [128, 128]}
    experts = [
        (task, DDQN("MlpPolicy", env, policy_kwargs=net, buffer_size=1, seed=i))
        for i, task in enumerate(train)
    ]
    env.close()
    mixture = MixtureOfExperts(experts)
    rng = np.random.default_rng(0)
    contexts = np.stack([t.context for t in [*train, *test]])
    obs = np.concatenate(
        [rng.normal(size=(batch, 43)), contexts[rng.integers(len(contexts), size=batch)]], axis=1
    ).astype(np.float32)
    indices = mixture.dispatch_contexts(obs[:, -contexts.shape[1] :])

    def old() -> np.ndarray:  # every row's distances (no grouping of equal contexts), predict
        every_row = mixture._dispatch_rows(obs[:, -contexts.shape[1] :].astype(np.float64))
        return mixture._expert_actions(obs, every_row, None, True)

    def new() -> np.ndarray:
        return mixture.predict(obs, deterministic=True)[0]

    np.testing.assert_array_equal(old(), new())
    old_s, new_s = [], []
    for _ in range(3):  # alternating, best of each
        old_s.append(_timed(lambda: [old() for _ in range(repeats)])[0] / repeats)
        new_s.append(_timed(lambda: [new() for _ in range(repeats)])[0] / repeats)
    return {
        "name": f"AUV MoE predict, {batch} observations, 20 experts",
        "value": 1e6 * min(new_s),
        "unit": "us",
        "reference": f"every row dispatched, each expert's predict on its rows "
        f"({len(np.unique(indices))} experts called): {1e6 * min(old_s):.0f} us; equal actions",
        "ratio": min(old_s) / min(new_s),
    }


def _ddqn(env_id: str, tasks: str, net_arch: list[int]) -> DDQN:
    env = ContextObservation(gym.make(env_id, tasks=tasks))
    model = DDQN("MlpPolicy", env, policy_kwargs={"net_arch": net_arch}, buffer_size=1, seed=0)
    env.close()
    return model


def measure(quick: bool = False) -> list[dict[str, Any]]:
    """Benchmark rows (``name``, ``value``, ``unit``, ``reference``, ``ratio``, ``goal``):
    old and new path per protocol and policy; ``ratio`` is old time / new time."""
    torch.set_num_threads(1)
    old_episodes, new_episodes = (1, 3) if quick else (PAPER_EPISODES, PAPER_EPISODES)
    repeats = 3 if quick else 1
    auv = ("reef_auv/train", "reef_auv/test")
    grid = ("reef_grid/train", "reef_grid/test")
    cddqn = _ddqn("ReefAUV-v0", auv[0], [128, 128])
    rows: list[dict[str, Any]] = []
    rows += compare(
        "AUV, untrained cDDQN 2x128", "ReefAUV-v0", auv, cddqn, old_episodes, new_episodes,
        repeats,
    )  # fmt: skip
    rows += compare(
        "AUV, circling (long episodes)", "ReefAUV-v0", auv, Circle(), old_episodes,
        new_episodes, repeats,
    )  # fmt: skip
    rows += compare(
        "fixed grid, untrained cDDQN 2x32", "ReefGrid-Fixed-v0", grid,
        _ddqn("ReefGrid-Fixed-v0", grid[0], [32, 32]), PAPER_EPISODES, PAPER_EPISODES, repeats,
    )  # fmt: skip
    rows.append(physics_floor())
    rows.append(mixture_predict())
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer episodes, extrapolated")
    args = parser.parse_args()
    from pipeline_speed import print_rows

    print_rows("batched multi-task evaluation", measure(quick=args.quick))


if __name__ == "__main__":
    main()
