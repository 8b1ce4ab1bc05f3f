"""``reef-experiment report DIR``: aggregate an experiment's results files with rliable.

An experiment folder holds ``DIR/experiment.json`` (optional here) and one results file per
(method, seed) training run, ``DIR/runs/**/results.npz`` (format:
:mod:`reef_sb3.evaluation.results`). The report pools the runs of each method into rliable's
``(num_runs x num_tasks x T)`` score matrices of per-task mean returns
(``RunResults.task_means(split)``), one matrix for the train set and one for the test set, and
writes to ``--out`` (default ``DIR/report``):

=================================  ===========================================================
file                               content
=================================  ===========================================================
``iqm_curves.{png,pdf}``           IQM vs per-policy steps, 95 % stratified-bootstrap CIs
                                   shaded; train and test side by side (paper Fig. 3, 4, 6)
``final_iqm.{png,pdf}``            IQM at the last evaluation point with CIs, per method/set
``probability_of_improvement``     P(cDDQN > MoE) per set with CIs (``.png``/``.pdf``)
``performance_profiles``           rliable performance profiles of the final scores, per set
``summary.md``                     tables (final IQM, probability of improvement, memory) and
                                   the paper's findings (docs/design.md) checked on this run
=================================  ===========================================================

MoE runs store per-policy steps in ``timesteps`` (each of the N experts got that many steps);
the figures' x-axes are per-policy steps and the summary also gives the MoE's total
environment steps (N x per-policy, N = number of train tasks).

The package, one concern per module:

- :mod:`~reef_sb3.experiments.report.loading`: results files discovery and validation,
  :func:`load_experiment`, :class:`ExperimentData`;
- :mod:`~reef_sb3.experiments.report.stats`: the rliable wrappers (IQM, CIs, curves,
  performance profiles, probability of improvement), seeded per call;
- :mod:`~reef_sb3.experiments.report.memory`: the memory table, from the model each run
  recorded in its ``done.json``;
- :mod:`~reef_sb3.experiments.report.findings`: the paper's findings, keyed by experiment name;
- :mod:`~reef_sb3.experiments.report.plots`: the figures;
- :mod:`~reef_sb3.experiments.report.summary`: the markdown of ``summary.md``;
- :mod:`~reef_sb3.experiments.report.command`: :func:`write_report` and the command line.
"""

from reef_sb3.experiments.report.command import build_parser, main, write_report
from reef_sb3.experiments.report.findings import FINDINGS, Finding, check_findings
from reef_sb3.experiments.report.loading import (
    CDDQN,
    MOE,
    SPLITS,
    ExperimentData,
    ReportError,
    discover_results,
    load_experiment,
)
from reef_sb3.experiments.report.memory import MemoryRow, memory_table
from reef_sb3.experiments.report.plots import FIGURE_FORMATS, save_figure
from reef_sb3.experiments.report.stats import (
    Estimate,
    final_iqm,
    interval_estimates,
    iqm_curves,
    performance_profiles,
    probability_of_improvement,
)

__all__ = [
    "CDDQN",
    "FIGURE_FORMATS",
    "FINDINGS",
    "MOE",
    "SPLITS",
    "Estimate",
    "ExperimentData",
    "Finding",
    "MemoryRow",
    "ReportError",
    "build_parser",
    "check_findings",
    "discover_results",
    "final_iqm",
    "interval_estimates",
    "iqm_curves",
    "load_experiment",
    "main",
    "memory_table",
    "performance_profiles",
    "probability_of_improvement",
    "save_figure",
    "write_report",
]
