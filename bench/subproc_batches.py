"""Would a worker process per core help a batched env? N sub-envs in one process against the
same N split over two worker processes (each a batched env of N/2, stepped over pipes as SB3's
``SubprocVecEnv`` steps its envs), in the same run.

Each step sends every worker its actions and receives its observations, rewards, dones and
infos (pickled, as ``SubprocVecEnv`` does); the main process joins them. Random actions, the
envs built by :func:`reef_sb3.vec_env.make_batched_vec_env` (context-wrapped, monitored).
Ratio: one process's time per step over the two workers' (> 1: the workers are faster).

Usage: ``python bench/subproc_batches.py [--quick]`` (a 2-core machine: two workers use both).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from typing import Any

import numpy as np

CASES = (("ReefAUV-v0", 20), ("ReefAUV-v0", 200), ("ReefAUV-v0", 800),
         ("ReefGrid-Fixed-v0", 150), ("ReefGrid-Fixed-v0", 600))  # fmt: skip


def _make(env_id: str, n: int, seed: int) -> Any:
    import reef_sb3  # noqa: F401  (registers the envs)
    from reef_sb3.vec_env import make_batched_vec_env

    tasks = "reef_auv/train" if env_id == "ReefAUV-v0" else "reef_grid/train"
    return make_batched_vec_env(env_id, n, tasks, seed=seed)


def _worker(remote: Any, env_id: str, n: int, seed: int) -> None:
    venv = _make(env_id, n, seed)
    venv.reset()
    while True:
        command, actions = remote.recv()
        if command != "step":
            break
        remote.send(venv.step(actions))


def measure(env_id: str, n: int, steps: int, repeats: int) -> dict[str, float]:
    """Seconds per step of ``n`` sub-envs in one process and split over two workers."""
    actions = np.random.default_rng(0).integers(0, 5 if env_id == "ReefAUV-v0" else 3, (steps, n))
    single = _make(env_id, n, 0)
    single.reset()
    ctx = mp.get_context("forkserver")
    pipes, processes = [], []
    for w in range(2):
        parent, child = ctx.Pipe()
        process = ctx.Process(target=_worker, args=(child, env_id, n // 2, w * n // 2), daemon=True)
        process.start()
        pipes.append(parent)
        processes.append(process)

    def one() -> float:
        start = time.perf_counter()
        for a in actions:
            single.step(a)
        return (time.perf_counter() - start) / steps

    def two() -> float:
        start = time.perf_counter()
        for a in actions:
            for w, pipe in enumerate(pipes):
                pipe.send(("step", a[w * n // 2 : (w + 1) * n // 2]))
            results = [pipe.recv() for pipe in pipes]
            np.concatenate([r[0] for r in results])
            [info for r in results for info in r[3]]
        return (time.perf_counter() - start) / steps

    two()  # warm-up: the workers' compiled kernels
    best = {"one": float("inf"), "two": float("inf")}
    for _ in range(repeats):
        best["one"] = min(best["one"], one())
        best["two"] = min(best["two"], two())
    for pipe in pipes:
        pipe.send(("close", None))
    for process in processes:
        process.join()
    single.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args()
    steps, repeats = (100, 2) if args.quick else (300, 3)
    print(f"{'env, N':<26} {'one process':>14} {'two workers':>14} {'ratio':>7}")
    for env_id, n in CASES:
        best = measure(env_id, n, steps, repeats)
        print(
            f"{env_id + f' N={n}':<26} {best['one'] * 1e6:>11.0f} us {best['two'] * 1e6:>11.0f} us "
            f"{best['one'] / best['two']:>7.2f}"
        )


if __name__ == "__main__":
    main()
