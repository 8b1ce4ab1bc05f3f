"""The fast multi-task pipeline's figures: old path and new path side by side, in one process.

Each part prints its figures as ratios against a reference run in the same process (the
machines are shared and noisy; an absolute figure alone proves little):

* ``physics``  -- ``bench/speed_physics.py``: the single ``ReefAUV-v0`` step against its PyBullet
  floor, and ``ReefAUVVecEnv`` (N vehicles stepped together, by the compiled kernel or in one
  PyBullet world) against N ``ReefAUV-v0`` in a ``DummyVecEnv``;
* ``grid``     -- ``bench/speed_grid.py``: ``ReefGridVecEnv`` (N grids stepped together)
  against N single ``ReefGrid-*`` envs in a ``DummyVecEnv``, at cDDQN's, the MoE's and one
  evaluation's N;
* ``learner``  -- ``bench/speed_learner.py``: the lean ``reef_sb3.DDQN`` against SB3's ``DQN``
  at the same update-to-data ratio;
* ``eval``     -- ``bench/speed_eval.py``: the batched ``MultiTaskEvaluator`` against one
  episode at a time with SB3's ``evaluate_policy``;
* ``experts``  -- ``bench/speed_experts.py``: the batched mixture-of-experts trainer against
  sequential SB3 learners;
* ``today``    -- ``bench/baseline.py``: today's package (commit ``f07d6d2``, before this
  work, in a subprocess) against the new one: the single env, the AUV evaluation protocol, 20
  AUV experts and the cDDQN learner (the parts above run their old path on the new env);
* ``experiment`` -- the wall time of one seed of a paper experiment (both methods, the paper's
  evaluation protocol), measured on a fraction of the budget and extrapolated (see
  :func:`experiment_estimate`).

Usage: ``python bench/pipeline_speed.py [--quick] [--parts physics learner ...]``
(``make bench`` runs it with the other benchmarks).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

PARTS: dict[str, str] = {
    "physics": "speed_physics",
    "grid": "speed_grid",
    "learner": "speed_learner",
    "eval": "speed_eval",
    "experts": "speed_experts",
    "today": "baseline",
}
"""Part name -> benchmark module in ``bench/`` (each has ``measure(quick) -> list[dict]``)."""


def print_rows(title: str, rows: list[dict[str, Any]]) -> None:
    """Print benchmark rows (keys ``name``, ``value``, ``unit``, ``reference``, ``ratio``,
    ``goal``) as one table."""
    print(f"\n## {title}")
    print(f"{'figure':<58} {'value':>12} {'unit':<10} {'ratio':>7}  goal / reference")
    for row in rows:
        ratio = row.get("ratio")
        ratio_text = f"{ratio:7.2f}" if isinstance(ratio, int | float) else f"{'':7}"
        value = row.get("value")
        value_text = f"{value:12,.1f}" if isinstance(value, int | float) else f"{value!s:>12}"
        goal = row.get("goal") or ""
        reference = row.get("reference") or ""
        tail = " | ".join(str(x) for x in (goal, reference) if x)
        print(f"{row['name']:<58} {value_text} {row.get('unit', ''):<10} {ratio_text}  {tail}")


def _run_experiment(name: str, out: Path, steps: int, eval_freq: int, episodes: int) -> float:
    """Run one seed of experiment ``name`` (both methods, one worker) and return its wall time
    [s] (the sum of the runs' own wall times, from their ``done.json``)."""
    from reef_sb3.experiments.runner import make_plan, run_plan

    plan = make_plan(
        name, preset="paper", out=str(out), steps=steps, seeds=[0], eval_freq=eval_freq,
        episodes=episodes,
    )  # fmt: skip
    start = time.perf_counter()
    run_plan(plan, workers=1, progress=False)
    wall = time.perf_counter() - start
    done = [json.loads(p.read_text()) for p in out.glob("runs/*/seed_0/done.json")]
    return sum(float(d.get("wall_s", 0.0)) for d in done) or wall


def experiment_estimate(name: str, fractions: tuple[int, int], quick: bool) -> list[dict]:
    """Wall time of one seed of experiment ``name`` at the paper's budget, extrapolated.

    One seed (cDDQN and the MoE) is run twice at ``1/k`` of the paper's steps per policy for
    each ``k`` in ``fractions``, with the paper's evaluation protocol (the same number of
    evaluation points, every task, the paper's episodes per task). The wall time is fitted as
    ``T = a + b * steps`` (``a``: the evaluations and set-up, ``b``: training per step per
    policy) and extrapolated to the full budget. The evaluations' cost is that of policies
    trained on the short budgets, which play shorter or longer episodes than fully trained ones:
    the figure is an estimate, not a measurement of the full run. On the grid experiments it
    understated the measured full runs 3-4x (README, wall-time table): the short runs' small
    replay buffers stay in the CPU caches, they ran alone rather than two at a time, and
    their policies end episodes sooner.
    """
    from reef_sb3.experiments.specs import EXPERIMENTS

    paper = EXPERIMENTS[name].presets["paper"]
    points = paper.steps // paper.eval_freq
    episodes = 3 if quick else paper.episodes
    samples: list[tuple[int, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in fractions:
            steps = paper.steps // k
            eval_freq = max(steps // points, 1)
            wall = _run_experiment(name, Path(tmp, f"k{k}"), steps, eval_freq, episodes)
            samples.append((steps, wall))
    (s1, t1), (s2, t2) = samples
    slope = (t2 - t1) / (s2 - s1)
    full = t1 + slope * (paper.steps - s1)
    seeds = paper.seeds
    rows = [
        {"name": f"{name}: 1 seed at {s} steps/policy (measured)", "value": t, "unit": "s"}
        for s, t in samples
    ]
    rows.append(
        {
            "name": f"{name}: 1 seed at {paper.steps} steps/policy (extrapolated)",
            "value": full,
            "unit": "s",
        }
    )
    rows.append(
        {
            "name": f"{name}: {seeds} seeds on 2 cores (extrapolated)",
            "value": full * seeds / 2 / 3600,
            "unit": "h",
            "reference": f"{episodes} episodes/task" + (" (quick, not 25)" if quick else ""),
        }
    )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (noisier figures)")
    parser.add_argument(
        "--parts", nargs="+", default=[*PARTS, "experiment"], choices=[*PARTS, "experiment"]
    )
    parser.add_argument(
        "--experiment", default="auv", help="experiment to extrapolate (reef-experiment name)"
    )
    parser.add_argument(
        "--fractions", nargs=2, type=int, metavar=("K1", "K2"),
        help="run the experiment at 1/K1 and 1/K2 of its budget (default 20 10; quick 80 40)",
    )  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for part in args.parts:
        if part == "experiment":
            fractions = tuple(args.fractions or ((80, 40) if args.quick else (20, 10)))
            print_rows(
                f"experiment ({args.experiment})",
                experiment_estimate(args.experiment, fractions, args.quick),
            )
            continue
        module = importlib.import_module(PARTS[part])
        print_rows(part, module.measure(quick=args.quick))


if __name__ == "__main__":
    main()
