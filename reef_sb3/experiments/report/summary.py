"""The report's ``summary.md``: the experiment, the final-performance, probability-of-
improvement and memory tables, the paper's findings checked on this run, the figures."""

from __future__ import annotations

import json
from pathlib import Path

from reef_sb3.experiments.report.findings import Finding
from reef_sb3.experiments.report.loading import CDDQN, MOE, ExperimentData
from reef_sb3.experiments.report.memory import MemoryRow
from reef_sb3.experiments.report.stats import Estimate
from reef_sb3.experiments.runner import DONE_FILE

__all__ = ["summary_text"]


def _header(
    data: ExperimentData, splits: list[str], *, reps: int, curve_reps: int, poi_reps: int, seed: int
) -> list[str]:
    """Title, env id, methods and their runs, how scores are aggregated, notes."""
    name = data.experiment.get("name", "") if isinstance(data.experiment, dict) else ""
    lines = [f"# Experiment report: {name or data.env_id}", ""]
    lines += [
        f"- env id: `{data.env_id}`",
        f"- methods: {', '.join(data.methods)}",
    ]
    for m in data.methods:
        seeds = [r.seed for r in data.runs[m]]
        steps = data.timesteps(m)
        n_train = data.n_train_tasks(m)
        n_test = len(data.task_names(m, "test")) if "test" in splits else 0
        total = ""
        if m == MOE:
            total = (
                f"; total environment steps = {n_train} experts x {int(steps[-1]):,} = "
                f"{n_train * int(steps[-1]):,}"
            )
        lines.append(
            f"- {m}: {len(seeds)} runs (seeds {seeds}), {n_train} train + {n_test} test tasks, "
            f"{len(steps)} evaluations, last at {int(steps[-1]):,} steps per policy{total}"
        )
    lines += [
        f"- scores: per-task mean undiscounted return (over each evaluation's episodes); "
        f"aggregate: IQM over runs x tasks (rliable `aggregate_iqm`), 95 % stratified-bootstrap "
        f"CIs (percentile), reps: final IQM/profiles {reps}, curves {curve_reps}, probability "
        f"of improvement {poi_reps}; numpy global seed {seed} before each rliable call",
    ]
    if data.experiment:
        lines.append(f"- experiment.json: `{json.dumps(data.experiment, sort_keys=True)}`")
    lines += [f"- note: {n}" for n in data.notes]
    return lines


def _performance(
    data: ExperimentData,
    splits: list[str],
    finals: dict[str, dict[str, Estimate]],
    poi: dict[str, Estimate],
    success: dict[str, dict[str, float]],
) -> list[str]:
    """The final-performance table and, with both methods, the probability of improvement."""
    lines = ["", "## Final performance (last evaluation point)", ""]
    lines += ["| method | set | IQM [95 % CI] | mean success rate |", "|---|---|---|---|"]
    for split in splits:
        for m in data.methods:
            lines.append(f"| {m} | {split} | {finals[split][m].fmt()} | {success[split][m]:.3f} |")
    if poi:
        lines += ["", "## Probability of improvement P(cDDQN > MoE)", ""]
        lines += ["| set | P [95 % CI] |", "|---|---|"]
        lines += [f"| {s} | {e.fmt()} |" for s, e in poi.items()]
    return lines


def _memory(memory: list[MemoryRow]) -> list[str]:
    """The memory table, then which runs have no usable record of their model (if any)."""
    lines = ["", "## Memory (final policy)", ""]
    lines += ["| method | parameters | bytes on disk | model file |", "|---|---|---|---|"]
    base = {r.method: r for r in memory}.get(CDDQN)
    for r in memory:
        if r.parameters is None:
            lines.append(f"| {r.method} | not available | not available | - |")
            continue
        ratio = ""
        if base and base.parameters and r.method != CDDQN:
            ratio = f" ({r.parameters / base.parameters:.2f}x cDDQN)"
        dratio = ""
        if base and base.disk_bytes and r.method != CDDQN and r.disk_bytes:
            dratio = f" ({r.disk_bytes / base.disk_bytes:.2f}x cDDQN)"
        lines.append(
            f"| {r.method} | {r.parameters:,}{ratio} | {r.disk_bytes:,}{dratio} | "
            f"`{r.model_path}` |"
        )
    lines += [
        "",
        "Parameters: cDDQN `q_net` parameters; MoE `MixtureOfExperts.parameter_count()` "
        "(acting networks of all experts, no target networks).",
    ]
    notes = [f"- {r.method}: {r.note}" for r in memory if r.note]
    if notes:
        lines += [
            "",
            "Model files are those the runs recorded (`<run_dir>/<env id>.zip`, `run_dir` from "
            f"`runs/<method>/seed_<s>/{DONE_FILE}`); runs without a usable record:",
            *notes,
        ]
    return lines


def _findings(findings: list[Finding]) -> list[str]:
    """One section per finding: claim, check, measured, verdict."""
    lines = ["", "## The paper's findings (docs/design.md) on this run", ""]
    for f in findings:
        lines += [
            f"### {f.claim}",
            "",
            f"- check: {f.check}",
            f"- measured: {f.measured}",
            f"- verdict: **{f.verdict}**",
            "",
        ]
    return lines


def summary_text(
    data: ExperimentData,
    splits: list[str],
    finals: dict[str, dict[str, Estimate]],
    poi: dict[str, Estimate],
    success: dict[str, dict[str, float]],
    memory: list[MemoryRow],
    findings: list[Finding],
    figures: list[Path],
    out: Path,
    *,
    reps: int,
    curve_reps: int,
    poi_reps: int,
    seed: int,
) -> str:
    """The markdown of ``summary.md`` (figures listed relative to ``out``).

    :param splits: the splits reported (train, then test when present).
    :param finals: ``{split: {method: Estimate}}`` at the last evaluation point.
    :param poi: ``{split: P(cDDQN > MoE)}`` (empty without both methods).
    :param success: ``{split: {method: mean success rate at the last evaluation}}``.
    :param reps: see :func:`~reef_sb3.experiments.report.command.write_report`; also
        ``curve_reps``, ``poi_reps``, ``seed``.
    """
    lines = _header(data, splits, reps=reps, curve_reps=curve_reps, poi_reps=poi_reps, seed=seed)
    lines += _performance(data, splits, finals, poi, success)
    lines += _memory(memory)
    lines += _findings(findings)
    lines += ["## Figures", ""]
    lines += [f"- `{p.relative_to(out)}`" for p in figures]
    return "\n".join(lines) + "\n"
