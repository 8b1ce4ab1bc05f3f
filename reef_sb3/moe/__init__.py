"""Mixture of Experts: one SB3 model per training task, dispatched by the observation's context.

:class:`MixtureOfExperts` is the mixture (dispatch, save/load); :class:`BatchedExperts` trains
its DDQN/DQN experts together (``reef-train --algo moe``); :func:`train_experts` trains one in
a call, batched or sequentially.
"""

from reef_sb3.moe.artefact import EXPERT_ALGOS, register_expert_algo
from reef_sb3.moe.batched import BatchedExperts, ExpertReplayBuffer, StackedQNetwork
from reef_sb3.moe.mixture import DispatchRule, MixtureOfExperts, MoEFormatError
from reef_sb3.moe.resolve import resolve_algo
from reef_sb3.moe.training import compare_sequential_batched, train_experts

__all__ = [
    "EXPERT_ALGOS",
    "BatchedExperts",
    "DispatchRule",
    "ExpertReplayBuffer",
    "MixtureOfExperts",
    "MoEFormatError",
    "StackedQNetwork",
    "compare_sequential_batched",
    "register_expert_algo",
    "resolve_algo",
    "train_experts",
]
