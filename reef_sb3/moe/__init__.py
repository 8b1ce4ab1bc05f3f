"""Mixture of Experts: one SB3 model per training task, dispatched by the observation's context."""

from reef_sb3.moe.mixture import DispatchRule, MixtureOfExperts, MoEFormatError
from reef_sb3.moe.training import ALGOS, resolve_algo, train_experts

__all__ = [
    "ALGOS",
    "DispatchRule",
    "MixtureOfExperts",
    "MoEFormatError",
    "resolve_algo",
    "train_experts",
]
