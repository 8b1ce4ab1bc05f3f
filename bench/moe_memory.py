"""Peak memory of the paper's 20-expert ``ReefAUV-v0`` MoE: measured on a short run, projected
to the full 20 x 250k-step run (goal: <= 4 GB).

Each expert is a DDQN (net_arch [128, 128]) with its own env and a replay buffer sized for the
full per-expert budget (250k transitions). NumPy allocates those buffers lazily (untouched
zero pages are not resident), so a short run measures everything *but* the buffer memory that
the full run would fill; the projection adds it back from the buffer arrays' actual
``nbytes``::

    projected peak = measured peak RSS - buffer bytes filled now + buffer bytes when full

Usage: ``python bench/moe_memory.py [--steps-per-expert N] [--buffer-size B] [--threads T]``.
The defaults run in about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections import defaultdict

import numpy as np
import torch as th

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.ddqn import DDQN
from reef_sb3.moe import MixtureOfExperts, train_experts

GOAL_BYTES = 4 * 10**9
"""Goal for the full run's peak resident memory [bytes] (4 GB)."""

GB = 10**9


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far [bytes] (Linux ``ru_maxrss`` is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def current_rss_bytes() -> int:
    """Current resident set size [bytes], from ``/proc/self/status`` (0 if unavailable)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def buffer_arrays(moe: MixtureOfExperts) -> tuple[dict[str, int], float]:
    """Total ``nbytes`` per replay-buffer array name over all experts, and the bytes written so
    far (each buffer's filled fraction times its size)."""
    per_array: dict[str, int] = defaultdict(int)
    filled = 0.0
    for model in moe.experts:
        buffer = model.replay_buffer
        fraction = 1.0 if buffer.full else buffer.pos / buffer.buffer_size
        for name, value in vars(buffer).items():
            if isinstance(value, np.ndarray):
                per_array[name] += value.nbytes
                filled += fraction * value.nbytes
    return dict(per_array), filled


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps-per-expert", type=int, default=2_000)
    parser.add_argument("--buffer-size", type=int, default=250_000, help="per expert")
    parser.add_argument("--chunk-steps", type=int, default=1_000)
    parser.add_argument("--learning-starts", type=int, default=500)
    parser.add_argument("--tasks", default="reef_auv/train")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (tiny nets)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    rss_start = current_rss_bytes()
    chunks: list[tuple[int, int, float]] = []
    start = time.perf_counter()

    def on_chunk(moe: MixtureOfExperts, steps: int) -> None:
        chunks.append((steps, current_rss_bytes(), time.perf_counter() - start))

    moe = train_experts(
        DDQN,
        "ReefAUV-v0",
        args.tasks,
        steps_per_expert=args.steps_per_expert,
        hyperparams={
            "buffer_size": args.buffer_size,
            "learning_starts": args.learning_starts,
            "policy_kwargs": {"net_arch": [128, 128]},
        },
        chunk_steps=args.chunk_steps,
        on_chunk=on_chunk,
        cap_buffer_to_budget=False,  # size the buffers for the full run, not this short one
    )
    elapsed = time.perf_counter() - start
    peak = peak_rss_bytes()
    per_array, filled = buffer_arrays(moe)
    full = sum(per_array.values())
    projected = peak - filled + full
    buffer = moe.experts[0].replay_buffer
    obs_dim = int(np.prod(buffer.obs_shape))

    print(
        f"MoE: {moe.n_experts} x DDQN [128, 128] on ReefAUV-v0 ({args.tasks}), obs ({obs_dim},) "
        f"{buffer.observations.dtype}, buffer {args.buffer_size:,} per expert "
        f"(optimize_memory_usage={buffer.optimize_memory_usage})"
    )
    print(
        f"trained {moe.steps_per_policy:,} steps per expert ({moe.total_steps:,} in total) in "
        f"{elapsed:.1f} s; {moe.parameter_count():,} Q-network parameters"
    )
    print(f"RSS after imports          {rss_start / GB:8.3f} GB")
    for steps, rss, t in chunks:
        print(f"RSS at {steps:>7,} steps/expert {rss / GB:8.3f} GB   ({t:6.1f} s)")
    print(f"peak RSS (ru_maxrss)       {peak / GB:8.3f} GB")
    print("replay buffers, all experts (allocated nbytes):")
    for name, nbytes in sorted(per_array.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<20} {nbytes / GB:8.3f} GB")
    print(f"  {'total':<20} {full / GB:8.3f} GB   (resident now ~{filled / GB:.3f} GB filled)")
    formula = moe.n_experts * args.buffer_size * (2 * obs_dim * 4 + 8 + 3 * 4)
    print(
        f"  check: n x B x (2 x obs_dim x 4 + 8 + 3 x 4) = {formula / GB:.3f} GB "
        "(obs + next_obs float32, int64 action, float32 reward/done/timeout)"
    )
    verdict = "ok" if projected <= GOAL_BYTES else "ABOVE GOAL"
    print(
        f"projected peak for {moe.n_experts} x {args.buffer_size:,}: {projected / GB:.3f} GB "
        f"(goal <= {GOAL_BYTES / GB:.0f} GB: {verdict})"
    )


if __name__ == "__main__":
    main()
