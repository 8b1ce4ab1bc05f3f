"""Where one seed of a paper experiment spends its time, and what that says of the issue's machine.

One seed of experiment ``NAME`` (both methods, the paper's budget and evaluation protocol, the
committed configs) is run as ``reef-experiment run`` runs it: each method's job
(``reef_sb3.experiments.runner.run_job``) in its own process, the two at once on two cores, one
torch thread each. Each process times, around the package's own methods:

* ``update``: the gradient updates with their replay sampling (``DDQN.train``,
  ``BatchedExperts.train``), and within them the MoE's stacked update alone
  (``BatchedExperts.gradient_step``, ``update_compute``);
* ``evaluation``: the multi-task evaluations (``MultiTaskEvalCallback._evaluate``);
* ``checkpoint``: the checkpoints with their replay buffers (``ReplayCheckpointCallback.save_now``);
* ``rest``: the rest of ``learn`` (env steps, acting, storing, SB3's rollout loop).

The fast-pipeline issue states its wall-time goals for the machine its table was measured on.
This machine is faster, by a factor that depends on the work: two rows of the issue's table
are re-measured here in the same run, its SB3 ``DQN`` training on that day's env (Python and
physics: 852 steps/s on ``ReefAUV-v0``, 1,116 on ``ReefGrid-Fixed-v0``, which stands for both
grids; today's package at ``bench/baseline.py``'s commit, in a subprocess) and its one gradient
step of a 2 × 128 MLP (torch: 1.1 ms; SB3 ``DQN``'s, here). Two projections of the seed onto
the issue's machine follow:

* *uniform*: the whole seed scaled by the ``DQN`` factor (what the README's wall-time table
  uses);
* *by part*: the gradient updates scaled by the gradient-step factor, everything else by the
  ``DQN`` factor. The MoE's stacked update is compute-bound, unlike SB3's single small step,
  so this too is an upper estimate of its part.

Usage: ``python bench/seed_split.py [--experiment auv] [--seed 7] [--steps N]`` (``--steps``:
a shorter budget, the same number of evaluation points; the split is then of that run).
``--keep DIR`` keeps the run and the machine factors measured right after it
(``factors.json``); ``--from DIR`` reports such a run again with its own factors, or with
factors measured now (``--remeasure``; under the load of now, not the run's).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

ISSUE_DQN_STEPS_PER_S = {"ReefAUV-v0": 852.0, "ReefGrid-Fixed-v0": 1116.0}
"""The issue's SB3 ``DQN`` training steps/s (batch 64, ``train_freq`` 4; 2 × 128 on the AUV,
2 × 32 on the grid), by env."""
REFERENCE_ENV = {"auv": "ReefAUV-v0", "minigrid-fixed": "ReefGrid-Fixed-v0",
                 "minigrid-random": "ReefGrid-Fixed-v0"}  # fmt: skip
"""The env of the issue's ``DQN`` row that scales each experiment (the grids: the fixed one)."""
ISSUE_GRADIENT_STEP_S = 1.1e-3
"""The issue's one gradient step of a 2 × 128 MLP, batch 64, Adam, gradient clipping [s]."""
GOAL_HOURS = {"auv": 4.0, "minigrid-fixed": 1.0, "minigrid-random": 6.0}
"""The issue's wall-time goals for all seeds on 2 cores [h]."""
FACTORS_FILE = "factors.json"
"""The machine factors measured right after a kept run (``--keep``), for ``--from``."""

TIMED: tuple[tuple[str, str, str, str], ...] = (
    ("learn", "stable_baselines3.common.off_policy_algorithm", "OffPolicyAlgorithm", "learn"),
    ("update", "reef_sb3.ddqn.ddqn", "DDQN", "train"),
    ("update", "reef_sb3.moe.batched", "BatchedExperts", "train"),
    ("update_compute", "reef_sb3.moe.batched", "BatchedExperts", "gradient_step"),
    ("evaluation", "reef_sb3.evaluation.callback", "MultiTaskEvalCallback", "_evaluate"),
    ("checkpoint", "reef_sb3.zoo.manager", "ReplayCheckpointCallback", "save_now"),
)
"""(part, module, class, method): the methods whose calls are timed (outermost call only)."""


# -- the child: one job with timers -----------------------------------------------------------
def _install_timers(seconds: dict[str, float]) -> None:
    """Wrap each :data:`TIMED` method so that its outermost calls add to ``seconds[part]``."""
    import importlib

    depth: dict[str, int] = defaultdict(int)

    def wrap(part: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if depth[part]:
                return method(*args, **kwargs)
            depth[part] += 1
            started = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                seconds[part] += time.perf_counter() - started
                depth[part] -= 1

        return timed

    for part, module, cls_name, name in TIMED:
        cls = getattr(importlib.import_module(module), cls_name)
        setattr(cls, name, wrap(part, cls.__dict__[name]))


def child(job_json: str, out: str) -> None:
    """Run the job (``runner.run_job``) with the timers; write the parts [s] to ``out``."""
    from reef_sb3.experiments.runner import Job, run_job

    seconds: dict[str, float] = defaultdict(float)
    _install_timers(seconds)
    started = time.perf_counter()
    result = run_job(Job(**json.loads(job_json)))
    seconds["process"] = time.perf_counter() - started
    Path(out).write_text(json.dumps({"result": result, "seconds": seconds}))


# -- the parent -------------------------------------------------------------------------------
def run_seed(name: str, seed: int, steps: int | None, out: Path) -> dict[str, dict[str, float]]:
    """Both methods' jobs of one seed, at once, each in its own timed process."""
    from reef_sb3.experiments.runner import make_plan, prepare

    plan = make_plan(name, preset="paper", out=str(out), steps=steps, seeds=[seed])
    prepare(plan)
    procs = {}
    for job in plan.jobs():
        report = out / f"split_{job.method}.json"
        argv = [sys.executable, __file__, "--child", json.dumps(dataclasses.asdict(job)),
                str(report)]  # fmt: skip
        procs[job.method] = (subprocess.Popen(argv, env={**os.environ, "OMP_NUM_THREADS": "1"}),
                             report)  # fmt: skip
    parts = {}
    for method, (proc, report) in procs.items():
        if proc.wait() != 0:
            raise RuntimeError(f"the {method} job's process failed (exit {proc.returncode})")
        answer = json.loads(report.read_text())
        if answer["result"].get("status") != "done":
            raise RuntimeError(f"the {method} job did not finish: {answer['result']}")
        parts[method] = answer["seconds"]
    return parts


def machine_factors(env_id: str, quick: bool) -> dict[str, float]:
    """This machine against the issue's: SB3 ``DQN`` training on today's ``env_id`` (old
    package, subprocess) and SB3 ``DQN``'s gradient step (2 × 128, batch 64), best of 3."""
    import torch as th
    from baseline import Baseline
    from speed_learner import gradient_step_seconds
    from stable_baselines3 import DQN

    th.set_num_threads(1)
    with Baseline() as old:
        dqn = max(
            old.call("learner", algo="dqn", env_id=env_id, steps=1500 if quick else 4000)
            for _ in range(3)
        )
    steps = 100 if quick else 400
    step = min(
        gradient_step_seconds(DQN, "ReefAUV-v0", "reef_auv/train", [128, 128], steps)
        for _ in range(3)
    )
    return {
        "dqn_steps_per_s": dqn,
        "gradient_step_s": step,
        "rest": dqn / ISSUE_DQN_STEPS_PER_S[env_id],
        "update": ISSUE_GRADIENT_STEP_S / step,
    }


def report(name: str, parts: dict[str, dict[str, float]], factors: dict[str, float]) -> None:
    """Print the split per method and the seed's projections onto the issue's machine."""
    from reef_sb3.experiments.specs import EXPERIMENTS

    env_id = REFERENCE_ENV[name]
    seeds = EXPERIMENTS[name].presets["paper"].seeds
    print(f"\n## one seed of {name}: where the time goes [s]")
    print(f"{'method':8} {'process':>9} {'update':>9} {'(stacked)':>10} {'evaluation':>11} "
          f"{'checkpoint':>11} {'rest':>9}")  # fmt: skip
    here = uniform = by_part = 0.0
    for method, s in parts.items():
        update = s.get("update", 0.0)
        rest = s["process"] - update
        inner = s.get("evaluation", 0.0) + s.get("checkpoint", 0.0)
        print(f"{method:8} {s['process']:9.1f} {update:9.1f} {s.get('update_compute', 0.0):10.1f} "
              f"{s.get('evaluation', 0.0):11.1f} {s.get('checkpoint', 0.0):11.1f} "
              f"{rest - inner:9.1f}")  # fmt: skip
        here += s["process"]
        uniform += s["process"] * factors["rest"]
        by_part += update * factors["update"] + rest * factors["rest"]
    print(
        f"\nthis machine: SB3 DQN on today's {env_id} {factors['dqn_steps_per_s']:,.0f} steps/s "
        f"(issue {ISSUE_DQN_STEPS_PER_S[env_id]:,.0f}: x{factors['rest']:.2f}); "
        f"SB3 DQN gradient step "
        f"{factors['gradient_step_s'] * 1e6:,.0f} us (issue {ISSUE_GRADIENT_STEP_S * 1e6:,.0f}: "
        f"x{factors['update']:.2f})"
    )
    goal = GOAL_HOURS.get(name)
    for label, per_seed in (("here", here), ("issue's machine, uniform", uniform),
                            ("issue's machine, by part", by_part)):  # fmt: skip
        hours = per_seed * seeds / 2 / 3600
        verdict = ""
        if goal is not None:
            verdict = f" (goal <= {goal:g} h: {'met' if hours <= goal else 'missed'})"
        print(f"{label:26} {per_seed:6.0f} s per seed; {seeds} seeds on 2 cores: {hours:.2f} h"
              + verdict)  # fmt: skip


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="auv", help="reef-experiment name")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--steps", type=int, help="steps per policy (default: the paper's)")
    parser.add_argument("--quick", action="store_true", help="shorter machine-factor runs")
    parser.add_argument("--keep", help="keep the experiment folder here (default: a temporary one)")
    parser.add_argument(
        "--from", dest="source", metavar="DIR",
        help="report the split of an earlier run kept with --keep DIR (its split_*.json and "
        "experiment) with the machine factors measured right after it (its factors.json)",
    )  # fmt: skip
    parser.add_argument(
        "--remeasure", action="store_true",
        help="with --from: measure the machine factors now (under today's load, not the run's)",
    )  # fmt: skip
    args = parser.parse_args()
    if args.remeasure and not args.source:
        parser.error("--remeasure goes with --from DIR (a fresh run measures its factors anyway)")
    with tempfile.TemporaryDirectory() as tmp:
        factors = None
        if args.source:
            source = Path(args.source)
            found = sorted(source.glob("split_*.json"))
            if not found:
                parser.error(f"{args.source} holds no split_*.json (run with --keep first)")
            parts = {f.stem[len("split_") :]: json.loads(f.read_text())["seconds"] for f in found}
            args.experiment = json.loads((source / "experiment.json").read_text())["name"]
            if (source / FACTORS_FILE).exists() and not args.remeasure:
                factors = json.loads((source / FACTORS_FILE).read_text())
                print(f"machine factors of the run ({source / FACTORS_FILE}, "
                      f"measured {factors.pop('measured')})")  # fmt: skip
        else:
            parts = run_seed(args.experiment, args.seed, args.steps, Path(args.keep or tmp))
        if factors is None:
            factors = machine_factors(REFERENCE_ENV[args.experiment], args.quick)
            if args.keep and not args.source:
                stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
                Path(args.keep, FACTORS_FILE).write_text(json.dumps({**factors, "measured": stamp}))
        report(args.experiment, parts, factors)


if __name__ == "__main__":
    main()
