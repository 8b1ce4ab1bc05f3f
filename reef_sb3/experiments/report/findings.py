"""The paper's findings (docs/design.md), each checked on one experiment's estimates.

The findings that apply are those of the experiment, looked up by its name in
:data:`FINDINGS` (``minigrid-fixed``, ``minigrid-random``, ``auv``): the ``name`` of the
folder's ``experiment.json``; when there is none (no ``experiment.json``, or one without a
``name`` string), the experiment of :data:`reef_sb3.experiments.specs.EXPERIMENTS` whose env
id *equals* the results files' env id. An experiment that is not in the table (or an env id of
no experiment) gets a placeholder. The memory finding applies to every experiment.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from reef_sb3.experiments.report.loading import CDDQN, MOE, ExperimentData
from reef_sb3.experiments.report.memory import MemoryRow
from reef_sb3.experiments.report.stats import Estimate
from reef_sb3.experiments.specs import EXPERIMENTS

__all__ = ["FINDINGS", "Finding", "PaperExperiment", "check_findings", "experiment_name"]

Curves = dict[str, tuple[np.ndarray, np.ndarray]]
"""``{method: (point (T,), ci (2, T))}`` of one split."""


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings, the check applied, what this run measured, the verdict."""

    claim: str
    check: str
    measured: str
    verdict: str


@dataclass(frozen=True)
class Measured:
    """The estimates the findings are checked on (both methods present).

    :param curves: ``{split: Curves}``.
    :param finals: ``{split: {method: Estimate}}`` at the last evaluation point.
    :param poi: ``{split: P(cDDQN > MoE)}``.
    :param success: ``{split: {method: mean success rate at the last evaluation}}``.
    :param steps: ``{method: (T,) per-policy evaluation steps}``.
    :param s90: ``{method: steps to reach 90 % of its own final train IQM}``.
    :param efficiency: the sample-efficiency measurements, as text.
    """

    curves: dict[str, Curves]
    finals: dict[str, dict[str, Estimate]]
    poi: dict[str, Estimate]
    success: dict[str, dict[str, float]]
    steps: dict[str, np.ndarray]
    s90: dict[str, int]
    efficiency: str

    @property
    def has_test(self) -> bool:
        """Whether the test split was evaluated."""
        return "test" in self.curves

    def drift(self, method: str) -> tuple[Estimate, Estimate]:
        """``method``'s test IQM at the first and at the last evaluation."""
        return _point(self.curves["test"], method, 0), _point(self.curves["test"], method, -1)


@dataclass(frozen=True)
class PaperExperiment:
    """The paper's findings about one experiment.

    :param checks: the experiment's findings, checked on the estimates.
    :param moe_networks: Q-networks of the paper's MoE (``None``: one per train task).
    :param memory_claim: the paper's memory claim (``None``: the generic one).
    """

    checks: Callable[[Measured], list[Finding]]
    moe_networks: int | None = None
    memory_claim: str | None = None


def _steps_to_fraction(curve: np.ndarray, steps: np.ndarray, fraction: float = 0.9) -> int:
    """First evaluation step at which the IQM curve reaches ``fraction`` of its final value
    (``curve[t] >= final - (1 - fraction) * |final|``, so it also works for negative
    returns)."""
    final = float(curve[-1])
    target = final - (1.0 - fraction) * abs(final)
    idx = int(np.flatnonzero(curve >= target - 1e-12)[0])
    return int(steps[idx])


def _compare(a: Estimate, b: Estimate, name_a: str, name_b: str) -> str:
    """Which CI lies above the other, or that they overlap."""
    if a.lower > b.upper:
        return f"{name_a} higher"
    if b.lower > a.upper:
        return f"{name_b} higher"
    return "CIs overlap"


def _directional(result: str, expected: str, opposite: str) -> str:
    """The verdict of a :func:`_compare` result against the expected direction."""
    if result == expected:
        return "agrees"
    if result == opposite:
        return "does not agree"
    return "inconclusive (CIs overlap)"


def _point(curves: Curves, method: str, t: int) -> Estimate:
    """``method``'s curve at evaluation ``t`` as an :class:`Estimate`."""
    point, ci = curves[method]
    return Estimate(float(point[t]), float(ci[0, t]), float(ci[1, t]))


def _minigrid_fixed(m: Measured) -> list[Finding]:
    """Minigrid fixed (paper Fig. 3)."""
    sr = m.success["train"]
    solved = {k: sr[k] >= 0.9 for k in (CDDQN, MOE)}
    findings = [
        Finding(
            "Minigrid fixed: both methods solve the training tasks",
            "mean train success rate (all runs x tasks x episodes) at the last evaluation "
            ">= 0.9 for each method",
            f"cDDQN {sr[CDDQN]:.3f}, MoE {sr[MOE]:.3f}; final train IQM cDDQN "
            f"{m.finals['train'][CDDQN].fmt()}, MoE {m.finals['train'][MOE].fmt()}",
            "agrees" if all(solved.values()) else "does not agree",
        )
    ]
    if m.s90[MOE] < m.s90[CDDQN]:
        verdict = "agrees"
    elif m.s90[MOE] > m.s90[CDDQN]:
        verdict = "does not agree"
    else:
        verdict = "inconclusive (same evaluation point)"
    findings.append(
        Finding(
            "Minigrid fixed: MoE solves the training tasks with fewer steps",
            "steps (per policy) to reach 90 % of the method's own final train IQM; "
            "MoE fewer than cDDQN",
            m.efficiency,
            verdict,
        )
    )
    if not m.has_test:
        return findings
    start, end = m.drift(MOE)
    findings.append(
        Finding(
            "Minigrid fixed: on the test tasks MoE collapses as training goes on",
            "MoE test IQM at the last minus at the first evaluation; agrees if the "
            "end CI lies below the start CI",
            f"MoE test IQM start {start.fmt()}, end {end.fmt()}, change "
            f"{end.value - start.value:+.3g}",
            _directional(_compare(start, end, "start", "end"), "start higher", "end higher"),
        )
    )
    start, end = m.drift(CDDQN)
    findings.append(
        Finding(
            "Minigrid fixed: cDDQN stays near its initial level on the test tasks",
            "cDDQN test IQM at the last minus at the first evaluation; agrees if the "
            "start and end CIs overlap (no detectable change)",
            f"cDDQN test IQM start {start.fmt()}, end {end.fmt()}, change "
            f"{end.value - start.value:+.3g}",
            "agrees" if start.overlaps(end) else "does not agree",
        )
    )
    return findings


def _minigrid_random(m: Measured) -> list[Finding]:
    """Minigrid random (paper Fig. 4)."""
    c, e = m.finals["train"][CDDQN], m.finals["train"][MOE]
    findings = [
        Finding(
            "Minigrid random: MoE slightly better on the training tasks",
            "final train IQM: MoE CI above cDDQN CI; P(cDDQN > MoE) < 0.5",
            f"final train IQM MoE {e.fmt()}, cDDQN {c.fmt()}; P(cDDQN > MoE) "
            f"{m.poi['train'].fmt()}",
            _directional(_compare(e, c, "moe", "cddqn"), "moe higher", "cddqn higher"),
        )
    ]
    if m.has_test:
        c, e = m.finals["test"][CDDQN], m.finals["test"][MOE]
        findings.append(
            Finding(
                "Minigrid random: MoE much worse than cDDQN on the test tasks",
                "final test IQM: cDDQN CI above MoE CI; P(cDDQN > MoE) > 0.5",
                f"final test IQM cDDQN {c.fmt()}, MoE {e.fmt()} (difference "
                f"{c.value - e.value:+.3g}); P(cDDQN > MoE) {m.poi['test'].fmt()}",
                _directional(_compare(c, e, "cddqn", "moe"), "cddqn higher", "moe higher"),
            )
        )
    return findings


def _auv_test_drop(m: Measured) -> Finding:
    """AUV: each method's final test IQM slightly (<= 25 %) below its final train IQM."""
    parts, verdicts = [], []
    for method in (CDDQN, MOE):
        a, b = m.finals["train"][method], m.finals["test"][method]
        rel = (a.value - b.value) / abs(a.value) if a.value else math.inf
        parts.append(
            f"{method}: train {a.fmt()}, test {b.fmt()} (test lower by {rel:.1%} of |train|)"
        )
        if a.overlaps(b):
            verdicts.append("inconclusive (CIs overlap)")
        elif a.lower > b.upper and rel <= 0.25:
            verdicts.append("agrees")
        else:
            verdicts.append("does not agree")
    if all(v == "agrees" for v in verdicts):
        verdict = "agrees"
    elif "does not agree" in verdicts:
        verdict = "does not agree"
    else:
        verdict = "inconclusive (CIs overlap)"
    return Finding(
        "AUV: both methods slightly lower on the test tasks",
        "for each method the final test IQM CI lies below its final train IQM CI, "
        "by at most 25 % of |train IQM|",
        "; ".join(parts),
        verdict,
    )


def _auv(m: Measured) -> list[Finding]:
    """AUV reef survey (paper Fig. 6)."""
    c, e = m.finals["train"][CDDQN], m.finals["train"][MOE]
    budget = int(max(m.steps[CDDQN][-1], m.steps[MOE][-1]))
    gap = abs(m.s90[CDDQN] - m.s90[MOE])
    findings = [
        Finding(
            "AUV: similar asymptotic performance on the training tasks",
            "final train IQM CIs of cDDQN and MoE overlap",
            f"final train IQM cDDQN {c.fmt()}, MoE {e.fmt()}; P(cDDQN > MoE) "
            f"{m.poi['train'].fmt()}",
            "agrees" if c.overlaps(e) else "does not agree",
        ),
        Finding(
            "AUV: similar sample efficiency on the training tasks",
            "steps (per policy) to reach 90 % of the own final train IQM differ by at most "
            "20 % of the per-policy budget",
            m.efficiency + f"; gap {gap:,} = {gap / max(budget, 1):.0%} of {budget:,}",
            "agrees" if gap <= 0.2 * budget else "does not agree",
        ),
    ]
    if m.has_test:
        findings.append(_auv_test_drop(m))
    return findings


FINDINGS: dict[str, PaperExperiment] = {
    "minigrid-fixed": PaperExperiment(_minigrid_fixed),
    "minigrid-random": PaperExperiment(_minigrid_random),
    "auv": PaperExperiment(
        _auv,
        moe_networks=20,
        memory_claim="Memory: the AUV MoE holds 20 Q-networks, cDDQN one (20x smaller)",
    ),
}
"""The paper's findings by experiment name (:data:`reef_sb3.experiments.specs.EXPERIMENTS`)."""


def experiment_name(data: ExperimentData) -> str | None:
    """The experiment whose findings apply: ``experiment.json``'s ``name`` (a non-empty
    string), else the experiment whose env id equals ``data.env_id``, else ``None``."""
    name = data.experiment.get("name") if isinstance(data.experiment, dict) else None
    if isinstance(name, str) and name:
        return name
    by_env = {spec.env_id: spec.name for spec in EXPERIMENTS.values()}
    return by_env.get(data.env_id)


def _memory_finding(
    paper: PaperExperiment | None, n_experts: int, memory: list[MemoryRow]
) -> Finding:
    """The memory claim: the MoE / cDDQN parameter ratio is the number of experts."""
    expected = paper.moe_networks if paper and paper.moe_networks else n_experts
    claim = (
        paper.memory_claim
        if paper and paper.memory_claim
        else f"Memory: the MoE holds one Q-network per train task ({n_experts}), cDDQN one"
    )
    check = (
        f"MoE / cDDQN parameter ratio within 10 % of {expected} (MoE over cDDQN bytes on disk "
        "reported too)"
    )
    rows = {r.method: r for r in memory}
    mc, mm = rows.get(CDDQN), rows.get(MOE)
    if not (mc and mm and mc.parameters and mm.parameters):
        return Finding(claim, check, "model files not available", "inconclusive (no models)")
    ratio = mm.parameters / mc.parameters
    disk = (mm.disk_bytes or 0) / max(mc.disk_bytes or 1, 1)
    return Finding(
        claim,
        check,
        f"parameters cDDQN {mc.parameters:,}, MoE {mm.parameters:,} (ratio {ratio:.2f}); "
        f"bytes on disk cDDQN {mc.disk_bytes:,}, MoE {mm.disk_bytes:,} (ratio {disk:.2f})",
        "agrees" if abs(ratio - expected) <= 0.1 * expected else "does not agree",
    )


def check_findings(
    data: ExperimentData,
    curves: dict[str, Curves],
    finals: dict[str, dict[str, Estimate]],
    poi: dict[str, Estimate],
    success: dict[str, dict[str, float]],
    memory: list[MemoryRow],
) -> list[Finding]:
    """The paper's findings about this experiment (:func:`experiment_name`), each checked on
    its estimates, then the memory finding.

    :param curves: ``{split: {method: (point (T,), ci (2, T))}}``.
    :param finals: ``{split: {method: Estimate}}`` at the last evaluation point.
    :param poi: ``{split: P(cDDQN > MoE)}``.
    :param success: ``{split: {method: mean success rate at the last evaluation}}``.
    :param memory: :func:`~reef_sb3.experiments.report.memory.memory_table` rows.
    """
    if CDDQN not in data.runs or MOE not in data.runs:
        return [
            Finding(
                "cDDQN vs MoE (all findings)",
                "needs runs of both methods",
                f"methods present: {data.methods}",
                "inconclusive (a method is missing)",
            )
        ]
    steps = {k: data.timesteps(k) for k in (CDDQN, MOE)}
    n_experts = data.n_train_tasks(MOE)
    s90 = {k: _steps_to_fraction(curves["train"][k][0], steps[k]) for k in (CDDQN, MOE)}
    efficiency = (
        f"steps to reach 90 % of the method's own final train IQM: cDDQN {s90[CDDQN]:,}, "
        f"MoE {s90[MOE]:,} per policy ({s90[MOE] * n_experts:,} total env steps for "
        f"{n_experts} experts); final train IQM cDDQN {finals['train'][CDDQN].fmt()}, "
        f"MoE {finals['train'][MOE].fmt()}"
    )
    measured = Measured(curves, finals, poi, success, steps, s90, efficiency)
    name = experiment_name(data)
    paper = FINDINGS.get(name) if name is not None else None
    if paper is not None:
        findings = paper.checks(measured)
    elif name is None:
        findings = [
            Finding(
                f"(no paper finding for env id {data.env_id!r})",
                "-",
                efficiency,
                "inconclusive (unknown environment)",
            )
        ]
    else:
        findings = [
            Finding(
                f"(no paper finding for experiment {name!r})",
                "-",
                efficiency,
                "inconclusive (unknown experiment)",
            )
        ]
    return [*findings, _memory_finding(paper, n_experts, memory)]
