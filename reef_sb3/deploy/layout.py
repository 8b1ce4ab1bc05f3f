"""The input layout of an exported policy: which entry of the flat observation is what.

The input is what :class:`reef_sb3.ContextObservation` gives: ``concat(o, c)``, float32, with
the env's observation ``o`` (``n_obs`` entries, in blocks) and then the context ``c``
(``context_dim`` entries). :func:`describe_env` reads it from the env itself; the built-in envs
get named blocks with units, any other env one block ``"observation"``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # (the on-board loader imports this module: no gymnasium needed there)
    import gymnasium as gym

__all__ = ["Layout", "describe_env"]


@dataclass(frozen=True)
class Layout:
    """The flat input of a policy.

    :param env_id: the env's id (``None`` for an env not made by ``gym.make``).
    :param observation: the env's blocks, ``[{"name", "start", "size", "unit"}, ...]``.
    :param context: the context entries, ``[{"name", "index", "unit"}, ...]``; ``index`` counts
        from the start of the flat input (so the first is ``n_obs``).
    :param actions: the action names by index, or ``None`` where unknown.
    :param observation_scale: (n_obs,) the factors the env multiplied the raw observation by
        (``ReefAUV-v0`` with ``normalize_observation``), else ``None``.
    """

    env_id: str | None
    observation: list[dict[str, Any]]
    context: list[dict[str, Any]]
    actions: list[str] | None
    observation_scale: list[float] | None

    @classmethod
    def from_metadata(cls, metadata: dict[str, Any]) -> Layout:
        """The layout recorded in an exported file's metadata (:meth:`to_json`)."""
        return cls(
            metadata.get("env_id"),
            metadata["observation_layout"],
            metadata["context_layout"],
            metadata.get("actions"),
            metadata.get("observation_scale"),
        )

    @property
    def n_obs(self) -> int:
        """Entries of the env's observation."""
        return sum(block["size"] for block in self.observation)

    @property
    def width(self) -> int:
        """Entries of the flat input: ``n_obs + context_dim``."""
        return self.n_obs + len(self.context)

    def describe(self) -> str:
        """The layout in one line, for error messages, e.g. ``353 = ReefGrid-Fixed-v0
        observation view(343) direction(4) + context (o_red, ...)``."""
        blocks = " ".join(f"{b['name']}({b['size']})" for b in self.observation)
        names = ", ".join(entry["name"] for entry in self.context)
        return f"{self.width} = {self.env_id or 'env'} observation {blocks} + context ({names})"

    def entry_name(self, index: int) -> str:
        """The name of entry ``index`` of the flat input, e.g. ``"v[1]"`` or ``"c_y"``."""
        for block in self.observation:
            if block["start"] <= index < block["start"] + block["size"]:
                return f"{block['name']}[{index - block['start']}]"
        return self.context[index - self.n_obs]["name"]

    def to_json(self) -> dict[str, Any]:
        """The metadata fields ``observation_layout``, ``context_layout``, ``actions`` and
        ``observation_scale``."""
        return {
            "observation_layout": self.observation,
            "context_layout": self.context,
            "actions": self.actions,
            "observation_scale": self.observation_scale,
        }


_Blocks = list[tuple[str, int, str]]
_Description = tuple[_Blocks, list[tuple[str, str]], list[str] | None, list[float] | None]

_AUV_UNITS = {
    "x": "m, position relative to the start, world frame (x east, y north)",
    "r": "1, heading (cos psi, sin psi)",
    "v": "m/s, velocity over ground, world frame",
    "t": "s, time since reset",
    "p": "1, fraction of each type (red, blue, green, black) not yet detected",
    "l": "count, organisms within d_max, index type * 4 + quadrant (FR, FL, BR, BL)",
    "n": "count, organisms first detected this step, index type * 4 + quadrant",
}


def _auv(base: Any) -> _Description:
    """``ReefAUV-v0``: the 43 entries of ``OBSERVATION_LAYOUT``, the (7,) context."""
    from reef_sb3.envs.reef_auv_task import ACTIONS, OBSERVATION_LAYOUT
    from reef_sb3.tasks import ORGANISM_TYPES

    config = base.config
    blocks = [(name, size, _AUV_UNITS[name]) for name, size in OBSERVATION_LAYOUT]
    context = [(f"c_{axis}", "m/s, water current, world frame") for axis in "xyz"]
    context += [(f"o_{kind}", "0/1, type of interest") for kind in ORGANISM_TYPES]
    scale = config.observation_scale.tolist() if config.normalize_observation else None
    return blocks, context, list(ACTIONS), scale


def _grid(base: Any) -> _Description:
    """``ReefGrid-*``: the agent's view and direction, the (6,) colour mask."""
    from reef_sb3.tasks import GRID_COLOURS

    view = int(base.agent_view_size)
    blocks = [
        ("view", view * view * int(base.N_CHANNELS), "0/1, (vx, vy, channel) in C order"),
        ("direction", 4, "0/1, one-hot (right, down, left, up)"),
    ]
    context = [(f"o_{colour}", "0/1, colour of interest") for colour in GRID_COLOURS]
    return blocks, context, ["left", "right", "forward"], None


_DESCRIBERS: dict[str, Callable[[Any], _Description]] = {
    "ReefAUV-v0": _auv,
    "ReefGrid-Fixed-v0": _grid,
    "ReefGrid-Random-v0": _grid,
}


def describe_env(env: gym.Env, n_obs: int, context_dim: int) -> Layout:
    """The layout of ``env``'s flat context observation.

    :param env: the env (wrapped or not) whose ``unwrapped`` gives the observation.
    :param n_obs: entries of the env's own observation; ``context_dim``: of the context.
    """
    env_id = env.spec.id if env.spec is not None else None
    describer = _DESCRIBERS.get(env_id or "")
    if describer is not None:
        blocks, context, actions, scale = describer(env.unwrapped)
    else:
        blocks = [("observation", n_obs, "")]
        context = [(f"c_{i}", "") for i in range(context_dim)]
        actions, scale = None, None
    observation, start = [], 0
    for name, size, unit in blocks:
        observation.append({"name": name, "start": start, "size": size, "unit": unit})
        start += size
    entries = [
        {"name": name, "index": start + i, "unit": unit} for i, (name, unit) in enumerate(context)
    ]
    return Layout(env_id, observation, entries, actions, scale)
