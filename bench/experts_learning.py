"""Do the batched experts learn like the sequential ones? Fixed-grid learning curves over seeds.

For each seed, :func:`reef_sb3.moe.training.compare_sequential_batched` trains the mixture of
experts on ``ReefGrid-Fixed-v0`` twice with the same seed, budget and hyperparameters (those of
``zoo_configs/quick/moe.yml``, one expert per task of its ``env_kwargs.tasks``): sequentially
(N separate SB3 ``DDQN.learn`` in lock-step, the old path) and batched
(:class:`reef_sb3.moe.BatchedExperts`, the default), evaluating both every ``--eval-freq``
steps per expert (and at step 0) on the train and test tasks.

At every evaluation point the script computes, per path and split, the IQM over (seeds x
tasks) of the per-task mean returns with its 95 % stratified-bootstrap CI, with rliable exactly
as ``reef-experiment report`` does (:func:`reef_sb3.experiments.report.iqm_curves`:
``rliable.library.get_interval_estimates``, numpy's global RNG seeded before each call), and
checks whether the two paths' CIs overlap (issue 10, part 3).

Outputs in ``--out`` (default ``docs/results/batched_experts/``):

- ``moe-sequential_seed<s>.npz``, ``moe-batched_seed<s>.npz``: each run's raw
  :class:`~reef_sb3.evaluation.results.RunResults` (:func:`save_results` format);
- ``runs.json``: the settings, the hyperparameters used, the command and each run's wall time
  (training + evaluation) [s];
- ``summary.md``: one table per split (step, sequential IQM [CI], batched IQM [CI], overlap),
  the settings and the wall times;
- ``curves.png``: the IQM curves with their CI bands, train and test.

Usage::

    python bench/experts_learning.py [--seeds 5] [--steps 30000] [--eval-freq 5000]
        [--episodes 10] [--reps 2000] [--out DIR]
    python bench/experts_learning.py --report-only [--reps 2000] [--out DIR]

``--report-only`` rebuilds ``summary.md`` and ``curves.png`` from ``runs.json`` and the
``.npz`` files. One torch thread.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml

import reef_sb3  # noqa: F401  (registers the envs)
from reef_sb3.evaluation.results import RunResults, load_results, save_results
from reef_sb3.experiments.report import Estimate, iqm_curves
from reef_sb3.moe.training import compare_sequential_batched
from reef_sb3.zoo_configs import CONFIG_DIR

ENV_ID = "ReefGrid-Fixed-v0"
ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = CONFIG_DIR / "quick" / "moe.yml"
DEFAULT_OUT = ROOT / "docs" / "results" / "batched_experts"
TEST_TASKS = "reef_grid/test"
PATHS: tuple[str, ...] = ("sequential", "batched")
SPLITS: tuple[str, ...] = ("train", "test")
BOOTSTRAP_SEED = 0
"""numpy global seed set before each rliable call (as ``reef-experiment report``)."""
NOT_HYPERPARAMS = ("expert_algo", "n_timesteps", "env_kwargs", "callback", "env_wrapper")
"""Keys of a zoo MoE entry that are not expert hyperparameters."""


def load_config(path: Path, env_id: str = ENV_ID) -> tuple[str, str, dict[str, Any], dict]:
    """The expert algorithm, training tasks, hyperparameters and other env kwargs of the
    zoo MoE entry ``env_id`` of ``path``.

    ``policy_kwargs`` given as a string (rl_zoo3's ``"dict(net_arch=[64, 64])"``) is
    evaluated as rl_zoo3 does, with only ``dict`` available.

    :raises KeyError: ``env_id`` is not in the file, or its entry has no
        ``env_kwargs.tasks``.
    """
    with open(path) as f:
        config = yaml.safe_load(f) or {}
    if env_id not in config:
        raise KeyError(f"{env_id} is not in {path} (found {sorted(config)})")
    entry = dict(config[env_id])
    env_kwargs = dict(entry.get("env_kwargs") or {})
    if "tasks" not in env_kwargs:
        raise KeyError(f"{path}: {env_id} has no env_kwargs.tasks (the experts' tasks)")
    tasks = env_kwargs.pop("tasks")
    algo = str(entry.get("expert_algo", "ddqn"))
    hyperparams = {k: v for k, v in entry.items() if k not in NOT_HYPERPARAMS}
    if isinstance(hyperparams.get("policy_kwargs"), str):
        hyperparams["policy_kwargs"] = eval(  # noqa: S307 - rl_zoo3's convention, own file
            hyperparams["policy_kwargs"], {"__builtins__": {}}, {"dict": dict}
        )
    return algo, tasks, hyperparams, env_kwargs


def run_path(out: Path, path: str, seed: int) -> Path:
    """The results file of ``path`` (``"sequential"``/``"batched"``) at ``seed``."""
    return out / f"moe-{path}_seed{seed}.npz"


SETTINGS = (
    "env_id", "config", "algo", "train_tasks", "test_tasks", "hyperparams", "env_kwargs",
    "steps_per_expert", "eval_freq", "n_eval_episodes",
)  # fmt: skip
"""The ``runs.json`` keys that must match for a finished seed to be kept."""


def train(args: argparse.Namespace, command: str) -> None:
    """Train and evaluate both paths for every seed 0..S-1; write the ``.npz`` files and
    ``runs.json`` after each seed. Seeds that ``runs.json`` already lists with the same
    settings (:data:`SETTINGS`) and whose files exist are kept, not trained again (so
    ``--seeds 10`` after ``--seeds 5`` trains seeds 5..9); other settings start afresh."""
    algo, tasks, hyperparams, env_kwargs = load_config(args.config)
    args.out.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "env_id": ENV_ID,
        "config": _shown_path(args.config),
        "algo": algo,
        "train_tasks": tasks,
        "test_tasks": TEST_TASKS,
        "hyperparams": hyperparams,
        "env_kwargs": env_kwargs,
        "steps_per_expert": args.steps,
        "eval_freq": args.eval_freq,
        "n_eval_episodes": args.episodes,
        "commands": [],
        "seeds": [],
        "wall_s": {},
    }
    meta_path = args.out / "runs.json"
    if meta_path.is_file():
        old = json.loads(meta_path.read_text())
        if all(old.get(k) == meta[k] for k in SETTINGS):
            kept = [
                s
                for s in old["seeds"]
                if s < args.seeds and all(run_path(args.out, p, s).is_file() for p in PATHS)
            ]
            meta["commands"] = list(old.get("commands", []))
            meta["seeds"] = kept
            meta["wall_s"] = {str(s): old["wall_s"][str(s)] for s in kept}
            if kept:
                print(f"keeping finished seeds {kept} of {meta_path}", flush=True)
    meta["commands"].append(command)
    for seed in range(args.seeds):
        if seed in meta["seeds"]:
            continue
        started = time.perf_counter()
        out = compare_sequential_batched(
            ENV_ID,
            tasks,
            args.steps,
            seed=seed,
            hyperparams=hyperparams,
            algo=algo,
            eval_freq=args.eval_freq,
            test_tasks=TEST_TASKS,
            n_eval_episodes=args.episodes,
            env_kwargs=env_kwargs,
        )
        for path in PATHS:
            save_results(run_path(args.out, path, seed), out[path])
        meta["seeds"] = sorted([*meta["seeds"], seed])
        meta["wall_s"][str(seed)] = {p: float(out["wall_s"][p]) for p in PATHS}
        meta_path.write_text(json.dumps(meta, indent=2) + "\n")
        walls = ", ".join(f"{p} {out['wall_s'][p]:.0f} s" for p in PATHS)
        print(f"seed {seed}: {walls} ({time.perf_counter() - started:.0f} s)", flush=True)


def _shown_path(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def load_runs(out: Path) -> tuple[dict[str, Any], dict[str, list[RunResults]]]:
    """``runs.json`` and the seeds' results per path (the seeds it lists, in order).

    :raises FileNotFoundError: no ``runs.json`` or a missing results file.
    :raises ValueError: runs whose evaluation steps or tasks differ.
    """
    meta_path = out / "runs.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} not found: train first (without --report-only)")
    meta = json.loads(meta_path.read_text())
    if not meta["seeds"]:
        raise ValueError(f"{meta_path} lists no finished seed")
    runs = {p: [load_results(run_path(out, p, s)) for s in meta["seeds"]] for p in PATHS}
    first = runs[PATHS[0]][0]
    for path, results in runs.items():
        for r in results:
            if not np.array_equal(r.timesteps, first.timesteps) or list(r.task_names) != list(
                first.task_names
            ):
                raise ValueError(
                    f"{path} seed {r.seed} has other evaluation steps or tasks than "
                    f"{PATHS[0]} seed {first.seed}"
                )
    return meta, runs


def curves(runs: dict[str, list[RunResults]], reps: int) -> dict[str, dict[str, list[Estimate]]]:
    """``{split: {path: [Estimate per evaluation]}}``: the IQM over (seeds x tasks) of the
    per-task mean returns and its 95 % stratified-bootstrap CI (rliable, ``reps`` samples)."""
    out: dict[str, dict[str, list[Estimate]]] = {}
    for split in SPLITS:
        matrices = {
            path: np.stack([r.task_means(split).T for r in results])  # (seeds, tasks, T)
            for path, results in runs.items()
        }
        points, intervals = iqm_curves(matrices, reps, BOOTSTRAP_SEED)
        out[split] = {
            path: [
                Estimate(float(v), float(lo), float(hi))
                for v, lo, hi in zip(
                    points[path], intervals[path][0], intervals[path][1], strict=True
                )
            ]
            for path in matrices
        }
    return out


def disjoint_points(
    estimates: dict[str, dict[str, list[Estimate]]], steps: np.ndarray
) -> list[tuple[str, int]]:
    """(split, step) of every evaluation where the sequential and batched CIs do not overlap."""
    return [
        (split, int(steps[t]))
        for split, per_path in estimates.items()
        for t, (a, b) in enumerate(zip(per_path["sequential"], per_path["batched"], strict=True))
        if not a.overlaps(b)
    ]


def fmt(estimate: Estimate) -> str:
    """``value [lower, upper]`` with one decimal (returns are of order 1000)."""
    return f"{estimate.value:.1f} [{estimate.lower:.1f}, {estimate.upper:.1f}]"


def verdict(disjoint: list[tuple[str, int]]) -> str:
    """One line: all points overlap, or which do not."""
    if not disjoint:
        return "all evaluation points overlap (train and test)"
    return "CIs do NOT overlap at " + ", ".join(f"{s} step {t}" for s, t in disjoint)


def plot(estimates: dict[str, dict[str, list[Estimate]]], steps: np.ndarray, path: Path) -> None:
    """IQM curves with CI bands, train and test side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(estimates), figsize=(6 * len(estimates), 4.2), squeeze=False)
    for ax, (split, per_path) in zip(axes[0], estimates.items(), strict=True):
        for name, est in per_path.items():
            value = [e.value for e in est]
            line = ax.plot(steps, value, lw=2, marker="o", ms=3, label=name)[0]
            ax.fill_between(
                steps, [e.lower for e in est], [e.upper for e in est],
                color=line.get_color(), alpha=0.2,
            )  # fmt: skip
        ax.set_title(f"{ENV_ID}: {split} tasks")
        ax.set_xlabel("steps per expert")
        ax.set_ylabel("IQM of per-task mean return")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.savefig(path, bbox_inches="tight", dpi=150)
    plt.close(fig)


def summary(
    meta: dict[str, Any],
    runs: dict[str, list[RunResults]],
    estimates: dict[str, dict[str, list[Estimate]]],
    reps: int,
    report_command: str,
) -> str:
    """The Markdown summary (tables per split, settings, wall times, commands)."""
    steps = runs[PATHS[0]][0].timesteps
    disjoint = disjoint_points(estimates, steps)
    first = runs[PATHS[0]][0]
    lines = [
        "# Batched vs sequential MoE experts: fixed-grid learning curves",
        "",
        f"**Verdict: {verdict(disjoint)}.**",
        "",
        f"Mixture of {len(first.names('train'))} {meta['algo'].upper()} experts on "
        f"`{meta['env_id']}` (train tasks `{meta['train_tasks']}`: "
        f"{', '.join(first.names('train'))}; test tasks `{meta['test_tasks']}`: "
        f"{', '.join(first.names('test'))}), trained by "
        "`reef_sb3.moe.training.compare_sequential_batched` once sequentially (N separate SB3 "
        "`DDQN.learn` in lock-step, the old path) and once batched (`BatchedExperts`, the "
        "default) with the same seed, budget and hyperparameters.",
        "",
        f"- seeds: {', '.join(str(s) for s in meta['seeds'])} ({len(meta['seeds'])})",
        f"- budget: {meta['steps_per_expert']} steps per expert; evaluation at step 0 and every "
        f"{meta['eval_freq']} steps per expert, {meta['n_eval_episodes']} deterministic "
        "episodes per task (episode seeds from evaluation seed 0)",
        f"- hyperparameters: `{meta['config']}` (`{meta['env_id']}` entry; `buffer_size` capped "
        f"to the budget by `train_experts`): `{json.dumps(meta['hyperparams'])}`",
        f"- statistic: IQM over (seeds x tasks) of the per-task mean return, 95 % "
        f"stratified-bootstrap CI, rliable `get_interval_estimates` with {reps} repetitions "
        f"(`reef_sb3.experiments.report.iqm_curves`, numpy seed {BOOTSTRAP_SEED}); overlap: "
        "the two CIs intersect",
        "",
    ]
    for split in SPLITS:
        lines += [
            f"## {split} tasks",
            "",
            "| step | sequential IQM [95 % CI] | batched IQM [95 % CI] | overlap |",
            "|---:|---|---|:---:|",
        ]
        seq, bat = estimates[split]["sequential"], estimates[split]["batched"]
        for t, (a, b) in enumerate(zip(seq, bat, strict=True)):
            lines.append(
                f"| {int(steps[t])} | {fmt(a)} | {fmt(b)} | {'yes' if a.overlaps(b) else 'no'} |"
            )
        lines.append("")
    lines += [
        "## Wall time (training + evaluation, one torch thread, shared 2-core machine)",
        "",
        "| seed | sequential [s] | batched [s] |",
        "|---:|---:|---:|",
    ]
    totals = dict.fromkeys(PATHS, 0.0)
    for seed in meta["seeds"]:
        wall = meta["wall_s"][str(seed)]
        lines.append(f"| {seed} | {wall['sequential']:.0f} | {wall['batched']:.0f} |")
        for p in PATHS:
            totals[p] += wall[p]
    lines += [
        f"| all | {totals['sequential']:.0f} | {totals['batched']:.0f} |",
        "",
        "![IQM curves](curves.png)",
        "",
        "Made by:",
        "",
        "```bash",
        *meta["commands"],
        report_command,
        "```",
        "",
    ]
    return "\n".join(lines)


def report(args: argparse.Namespace) -> list[tuple[str, int]]:
    """Write ``summary.md`` and ``curves.png`` from the saved runs; print the verdict.

    :return: the (split, step) points whose CIs do not overlap.
    """
    meta, runs = load_runs(args.out)
    estimates = curves(runs, args.reps)
    steps = runs[PATHS[0]][0].timesteps
    plot(estimates, steps, args.out / "curves.png")
    report_command = "python bench/experts_learning.py --report-only " + shlex.join(
        ["--reps", str(args.reps), "--out", _shown_path(args.out)]
    )
    (args.out / "summary.md").write_text(summary(meta, runs, estimates, args.reps, report_command))
    for split in SPLITS:
        print(f"{split}: step  sequential IQM [CI]  batched IQM [CI]")
        for t, (a, b) in enumerate(
            zip(estimates[split]["sequential"], estimates[split]["batched"], strict=True)
        ):
            mark = "" if a.overlaps(b) else "  <- no overlap"
            print(f"  {int(steps[t]):>7}  {fmt(a)}  {fmt(b)}{mark}")
    disjoint = disjoint_points(estimates, steps)
    print(f"verdict ({len(meta['seeds'])} seeds): {verdict(disjoint)}")
    print(f"wrote {args.out / 'summary.md'} and {args.out / 'curves.png'}")
    return disjoint


def _positive(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return number


def build_parser() -> argparse.ArgumentParser:
    """The command-line arguments."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=_positive, default=5, help="seeds 0..S-1 (default 5)")
    parser.add_argument("--steps", type=_positive, default=30_000, help="steps per expert")
    parser.add_argument("--eval-freq", type=_positive, default=5_000, help="steps per expert")
    parser.add_argument("--episodes", type=_positive, default=10, help="episodes per task")
    parser.add_argument("--reps", type=_positive, default=2_000, help="bootstrap repetitions")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="zoo MoE config")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    parser.add_argument(
        "--report-only", action="store_true", help="only rebuild the summary from saved runs"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Train (unless ``--report-only``) and report; exit status 0 either way."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    th.set_num_threads(1)
    if not args.report_only:
        train(args, f"python bench/experts_learning.py {shlex.join(argv)}".rstrip())
    report(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
