"""``reef-experiment``: run the paper's experiments and report them.

``reef-experiment run NAME [--preset paper|quick] [overrides]`` trains the grid method x seed
(cDDQN: one ``reef-train --algo ddqn`` per seed; MoE: one ``reef-train --algo moe`` per seed)
into ``--out`` (default ``experiments/<NAME>-<preset>``); re-running it skips finished runs and
resumes or restarts unfinished ones. ``reef-experiment report ...`` is
:func:`reef_sb3.experiments.report.main`; ``reef-experiment generalise DIR ...`` (an AUV
experiment's policies on a grid of currents) is :func:`reef_sb3.experiments.generalise.main`;
``reef-experiment transfer DIR --tasks SET ...`` (an AUV experiment's policies on their training
set and on a set paired with it, e.g. ``reef_auv/dynamic``) is
:func:`reef_sb3.experiments.transfer.main`.

Exit status: 0 all runs done, 1 some runs failed, 2 bad input, 130/143 stopped by SIGINT/SIGTERM
(re-run the command to continue).
"""

from __future__ import annotations

import argparse
import signal
import sys

from reef_sb3.experiments.specs import EXPERIMENTS, METHODS, PRESETS, budget_table


def _seeds(values: list[str]) -> int | list[int]:
    """``--seeds N`` (seeds 0..N-1), or a list: ``--seeds 0 3 7`` / ``--seeds 3,`` /
    ``--seeds 0,1,2``."""
    parts = [p for v in values for p in v.split(",") if p != ""]
    seeds = [int(p) for p in parts]
    if len(values) == 1 and "," not in values[0]:
        return seeds[0]
    return seeds


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (subcommands ``run``, ``report``, ``generalise`` and
    ``transfer``)."""
    parser = argparse.ArgumentParser(
        prog="reef-experiment",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    experiments = "\n".join(f"  {s.name:16} {s.env_id:20} {s.description}"
                            for s in EXPERIMENTS.values())  # fmt: skip
    run = sub.add_parser(
        "run",
        help="train the grid method x seed of an experiment",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train every method with every seed (independent reef-train runs).",
        epilog=(
            f"experiments:\n{experiments}\n\nbudgets per preset (steps per policy: each MoE "
            f"expert gets the budget; eval = steps between evaluations):\n{budget_table()}"
        ),
    )
    run.add_argument("name", choices=sorted(EXPERIMENTS), metavar="NAME",
                     help=f"experiment: {', '.join(EXPERIMENTS)}")  # fmt: skip
    run.add_argument("--preset", choices=PRESETS, default="paper",
                     help="budgets: the paper's, or a quick version (default paper)")  # fmt: skip
    run.add_argument("--steps", type=int, help="steps per policy (overrides the preset)")
    run.add_argument(
        "--seeds", nargs="+", metavar="S",
        help="a number N (seeds 0..N-1) or a list of seeds (0 3 7, or 5, for seed 5 alone)",
    )  # fmt: skip
    run.add_argument("--methods", nargs="+", choices=list(METHODS), help="default: all")
    run.add_argument("--eval-freq", type=int, help="steps per policy between evaluations")
    run.add_argument("--episodes", type=int, help="evaluation episodes per task")
    run.add_argument("--out", help="experiment folder (default experiments/<NAME>-<preset>)")
    run.add_argument("--workers", type=int, default=1, help="local worker processes")
    run.add_argument("--backend", choices=("local", "ray"), default="local",
                     help="local process pool (default) or Ray tasks")  # fmt: skip
    run.add_argument("--address", help="Ray cluster address (--backend ray; default local)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("report", help="aggregate and plot an experiment's results", add_help=False)
    sub.add_parser(
        "generalise",
        help="evaluate an AUV experiment's policies on a grid of currents",
        add_help=False,
    )
    sub.add_parser(
        "transfer",
        help="evaluate an AUV experiment's policies on their training set and a paired set "
        "(e.g. reef_auv/dynamic: time-varying currents)",
        add_help=False,
    )
    return parser


def run_command(args: argparse.Namespace) -> int:
    """``reef-experiment run``."""
    from reef_sb3.experiments.runner import ExperimentError, make_plan, run_plan

    try:
        seeds = _seeds(args.seeds) if args.seeds else None
        plan = make_plan(
            args.name, args.preset, out=args.out, steps=args.steps, seeds=seeds,
            eval_freq=args.eval_freq, episodes=args.episodes, methods=args.methods,
        )  # fmt: skip
        print(
            f"{plan.name} ({plan.preset}): {plan.env_id}, {len(plan.methods)} method(s) x "
            f"{len(plan.seeds)} seed(s), {plan.budget.steps} steps per policy -> {plan.out}"
        )
        outcome = run_plan(
            plan, workers=args.workers, backend=args.backend, address=args.address,
            progress=not args.no_progress,
        )  # fmt: skip
    except (ExperimentError, ValueError) as error:
        print(f"reef-experiment: error: {error}", file=sys.stderr)
        return 2
    states = outcome["results"]
    counts = {s: sum(r["status"] == s for r in states)
              for s in ("skipped", "done", "interrupted", "busy", "failed")}  # fmt: skip
    print(", ".join(f"{n} {s}" for s, n in counts.items() if n) + f" -> {plan.out}/runs")
    if counts["busy"]:
        print(f"{counts['busy']} run(s) taken by another process: left to it", file=sys.stderr)
    if outcome["stopped"] or counts["interrupted"]:
        print("stopped: re-run the same command to continue", file=sys.stderr)
        return 128 + signal.SIGTERM
    return 0 if outcome["complete"] else 1


def main(argv: list[str] | None = None) -> int:
    """Run ``reef-experiment``; return the exit status (see the module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "report":
        try:
            from reef_sb3.experiments.report import main as report_main
        except ImportError as error:
            print(f"reef-experiment: error: report is not available ({error})", file=sys.stderr)
            return 2
        return int(report_main(argv[1:]) or 0)
    if argv and argv[0] == "generalise":
        from reef_sb3.experiments.generalise import main as generalise_main

        return generalise_main(argv[1:])
    if argv and argv[0] == "transfer":
        from reef_sb3.experiments.transfer import main as transfer_main

        return transfer_main(argv[1:])
    args = build_parser().parse_args(argv)
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["build_parser", "main", "run_command"]
