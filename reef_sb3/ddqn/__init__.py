from reef_sb3.ddqn.ddqn import DDQN

__all__ = ["DDQN"]
