"""The paper's experiments (docs/design.md) as grids of ``reef-train`` runs, and their presets.

An experiment trains every method (cDDQN, MoE) with every seed on one environment and evaluates
the train and test task sets during training. Hyperparameters, budgets and evaluation settings
come from the zoo configs keyed by env id (``zoo_configs/ddqn.yml`` and ``zoo_configs/moe.yml``
for the ``paper`` preset); command-line flags override them.

=================  ====================  ======  ============  ==========  ========
experiment         env id / preset       steps   seeds         eval every  episodes
=================  ====================  ======  ============  ==========  ========
minigrid-fixed     ReefGrid-Fixed-v0     1M      10            20k         25
                   quick                 50k     3             10k         5
minigrid-random    ReefGrid-Random-v0    5M      10            100k        25
                   quick                 50k     3             10k         5
auv                ReefAUV-v0            250k    20            12.5k       25
                   quick                 10k     2             5k          2
=================  ====================  ======  ============  ==========  ========

"steps" is the budget per policy: the cDDQN policy, and each MoE expert (docs/design.md: the MoE
therefore uses N x the environment steps, N = number of training tasks: 4 on the grid, 20 on
the AUV). The ``quick`` presets use the settings of ``zoo_configs/quick/*.yml`` (50k steps,
n-step returns n=3, learning rate 1e-3, 64x64 nets on the grid) so that a quick experiment
finishes in at most ~15 minutes on 2 cores. Measured, ``minigrid-fixed --preset quick
--workers 2`` on a 2-core box running one other job: 3.5 min wall (367 CPU-s; a cDDQN run
~40 s, an MoE run ~85 s). ``minigrid-random`` and ``auv`` quick
are sized by the same rule but not measured yet. The AUV quick preset keeps the paper's 2x128
net and applies the same quick hyperparameters.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from reef_sb3.zoo_configs import CONFIG_DIR

METHODS: dict[str, str] = {"cddqn": "ddqn", "moe": "moe"}
"""Method name (the ``method`` field of the results files) -> ``reef-train --algo``."""

PRESETS = ("paper", "quick")
"""Preset names: the paper's budgets, or a small version of each experiment."""

QUICK_KEYS = (
    "learning_rate", "n_steps", "target_update_interval", "exploration_fraction",
    "exploration_final_eps", "learning_starts",
)  # fmt: skip
"""The hyperparameters of ``zoo_configs/quick/ddqn.yml``'s ``ReefGrid-Fixed-v0`` entry that a
quick preset applies to the paper config of an env with no entry in ``zoo_configs/quick/``."""


def quick_hyperparams() -> dict[str, Any]:
    """:data:`QUICK_KEYS` as the quick cDDQN config sets them (the one copy of them)."""
    quick = _load(CONFIG_DIR / "quick" / "ddqn.yml")["ReefGrid-Fixed-v0"]
    return {key: quick[key] for key in QUICK_KEYS}


@dataclass(frozen=True)
class Budget:
    """The budgets of one preset of an experiment.

    :param steps: environment steps per policy (cDDQN policy, each MoE expert).
    :param seeds: number of seeds (0 .. seeds-1).
    :param eval_freq: steps per policy between evaluations.
    :param episodes: evaluation episodes per task.
    """

    steps: int
    seeds: int
    eval_freq: int
    episodes: int


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of the paper.

    :param name: the experiment's name (``reef-experiment run NAME``).
    :param env_id: the Gymnasium env id (the key of the zoo configs).
    :param presets: budgets per preset name.
    :param description: one line for ``--help``.
    """

    name: str
    env_id: str
    presets: dict[str, Budget] = field(default_factory=dict)
    description: str = ""


EXPERIMENTS: dict[str, ExperimentSpec] = {
    "minigrid-fixed": ExperimentSpec(
        "minigrid-fixed",
        "ReefGrid-Fixed-v0",
        {"paper": Budget(1_000_000, 10, 20_000, 25), "quick": Budget(50_000, 3, 10_000, 5)},
        "Minigrid reef, fixed layout (paper Fig. 3)",
    ),
    "minigrid-random": ExperimentSpec(
        "minigrid-random",
        "ReefGrid-Random-v0",
        {"paper": Budget(5_000_000, 10, 100_000, 25), "quick": Budget(50_000, 3, 10_000, 5)},
        "Minigrid reef, random layout (paper Fig. 4)",
    ),
    "auv": ExperimentSpec(
        "auv",
        "ReefAUV-v0",
        {"paper": Budget(250_000, 20, 12_500, 25), "quick": Budget(10_000, 2, 5_000, 2)},
        "AUV reef survey, 20 tasks (paper Fig. 6)",
    ),
}
"""The experiments by name."""


def budget_table() -> str:
    """The presets' budgets as a plain-text table (for ``--help``)."""
    lines = [f"{'experiment':16} {'preset':7} {'steps':>9} {'seeds':>5} {'eval':>7} {'eps':>4}"]
    for spec in EXPERIMENTS.values():
        for preset, b in spec.presets.items():
            lines.append(
                f"{spec.name:16} {preset:7} {b.steps:>9} {b.seeds:>5} {b.eval_freq:>7} "
                f"{b.episodes:>4}"
            )
    return "\n".join(lines)


def _load(path: Path) -> dict[str, Any]:
    with open(path) as f:
        return yaml.safe_load(f) or {}


def base_config(method: str, env_id: str, preset: str) -> dict[str, Any]:
    """The zoo config entry of ``method`` for ``env_id`` under ``preset`` (a deep copy).

    ``paper``: ``zoo_configs/<algo>.yml``. ``quick``: ``zoo_configs/quick/<algo>.yml`` when it
    has ``env_id``, else the paper entry with :func:`quick_hyperparams`.
    """
    algo = METHODS[method]
    paper = _load(CONFIG_DIR / f"{algo}.yml")
    if env_id not in paper:
        raise KeyError(f"{env_id} is not in {CONFIG_DIR / f'{algo}.yml'}")
    if preset == "paper":
        return copy.deepcopy(paper[env_id])
    quick = _load(CONFIG_DIR / "quick" / f"{algo}.yml")
    if env_id in quick:
        return copy.deepcopy(quick[env_id])
    return {**copy.deepcopy(paper[env_id]), **quick_hyperparams()}


def resolve_config(method: str, env_id: str, preset: str, budget: Budget) -> dict[str, Any]:
    """The config a run of ``method`` uses: :func:`base_config` with ``budget`` applied
    (``n_timesteps``, the evaluation callback's ``eval_freq`` and ``n_eval_episodes``, a
    replay buffer no larger than the budget; all per policy, so per expert for the MoE)."""
    config = base_config(method, env_id, preset)
    config["n_timesteps"] = int(budget.steps)
    config["buffer_size"] = min(int(config.get("buffer_size", budget.steps)), int(budget.steps))
    for entry in config.get("callback", []) or []:
        if isinstance(entry, dict) and "reef_sb3.MultiTaskEvalCallback" in entry:
            kwargs = entry["reef_sb3.MultiTaskEvalCallback"]
            kwargs["n_eval_episodes"] = int(budget.episodes)
            kwargs["method"] = method
            kwargs["eval_freq"] = int(budget.eval_freq)
    return config


__all__ = [
    "EXPERIMENTS",
    "METHODS",
    "PRESETS",
    "QUICK_KEYS",
    "quick_hyperparams",
    "Budget",
    "ExperimentSpec",
    "base_config",
    "budget_table",
    "resolve_config",
]
