"""Expert algorithms and task sets of a mixture of experts, from names, paths or objects."""

from __future__ import annotations

from stable_baselines3.common.base_class import BaseAlgorithm

from reef_sb3.moe.artefact import algo_class, algo_name, allowed_names

__all__ = ["resolve_algo"]


def resolve_algo(algo: type[BaseAlgorithm] | str) -> type[BaseAlgorithm]:
    """An expert's SB3 algorithm class from a class, a name of the experts' allow-list
    (:data:`reef_sb3.moe.EXPERT_ALGOS`, e.g. ``"ddqn"``, ``"dqn"``, ``"qrdqn"``, and the
    classes added with :func:`reef_sb3.moe.register_expert_algo`) or the dotted path of an
    allowed class: the one table a mixture is trained and saved with.

    :raises ValueError: an unknown name, something that is not an SB3 algorithm class, or a
        class outside the allow-list (a mixture of it could not be saved).
    """
    if isinstance(algo, str):
        name = algo.lower() if algo.lower() in allowed_names() else algo
        return algo_class(name, "expert_algo")
    if not (isinstance(algo, type) and issubclass(algo, BaseAlgorithm)):
        raise ValueError(f"algo must be an SB3 algorithm class or name, got {algo!r}")
    try:
        algo_name(algo, f"expert_algo {algo.__name__}")
    except TypeError as error:
        raise ValueError(str(error)) from None
    return algo
