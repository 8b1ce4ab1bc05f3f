"""The paper's experiments as grids of ``reef-train`` runs: ``reef-experiment run NAME``
(:mod:`reef_sb3.experiments.cli`); specs and presets in :mod:`reef_sb3.experiments.specs`,
the runner and the folder layout in :mod:`reef_sb3.experiments.runner`."""

from reef_sb3.experiments.runner import ExperimentError, Job, Plan, make_plan, run_job, run_plan
from reef_sb3.experiments.specs import EXPERIMENTS, METHODS, PRESETS, Budget, ExperimentSpec

__all__ = [
    "EXPERIMENTS",
    "METHODS",
    "PRESETS",
    "Budget",
    "ExperimentError",
    "ExperimentSpec",
    "Job",
    "Plan",
    "make_plan",
    "run_job",
    "run_plan",
]
