"""rl_zoo3 integration: this package's algorithms in rl_zoo3's ``ALGOS``, and the
``reef-train`` / ``reef-enjoy`` commands built on rl_zoo3's experiment manager."""

from reef_sb3.zoo.algos import ALGOS, register_algos

__all__ = ["ALGOS", "register_algos"]
