"""The environments of reef-sb3 (the top-level ``envs/`` folder, installed as
``reef_sb3.envs``). Physics, organisms and rendering are kept apart from the Gymnasium API."""

from reef_sb3.envs.reef_auv import ReefAUVEnv, validate_context
from reef_sb3.envs.torpedo import TorpedoAUV
from reef_sb3.envs.torpedo_params import TorpedoParams

__all__ = ["ReefAUVEnv", "TorpedoAUV", "TorpedoParams", "validate_context"]
