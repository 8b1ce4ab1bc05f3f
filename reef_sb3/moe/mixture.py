"""Mixture of Experts (MoE): one SB3 model per training task, dispatched by context.

The paper's baseline. Each expert is an SB3 model trained only on its own task (on the
context-wrapped env, so it sees the full observation, context included). At run time the
mixture reads the context from the observation and hands the observation to one expert:

- flat observations (:class:`reef_sb3.ContextObservation` default): the context is the *last*
  ``context_dim`` entries, ``c = obs[..., -context_dim:]``;
- dict observations (``ContextObservation(as_dict=True)``): ``c = obs["context"]``.

The gating is hard: :meth:`MixtureOfExperts.gating_weights` is a (batch, n_experts) one-hot
matrix, and ``last_expert_indices`` (batch,) says which expert answered each row.

Artefact (:meth:`MixtureOfExperts.save`): one zip file holding ``manifest.json``, its checksum
``manifest.sha256`` and one SB3 zip per expert (``experts/000.zip``, ``experts/001.zip``, ...).
See :data:`FORMAT_VERSION` and the ``save`` docstring for the manifest fields. Loading checks
the checksums and the experts' algorithms (:data:`EXPERT_ALGOS`) before it unpickles anything.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.utils import is_vectorized_observation

from reef_sb3.ddqn.lean import LeanQPolicy, MlpQ
from reef_sb3.moe.artefact import (
    EXPERT_ALGOS,
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    MANIFEST_CHECKSUM,
    MoEFormatError,
    algo_class,
    algo_name,
    artefact_path,
    checksum_line,
    load_expert,
    open_artefact,
    raise_if_mixture,
    register_expert_algo,
    verified_expert,
    verified_manifest,
    write_artefact,
)
from reef_sb3.tasks import Task, validate_context
from reef_sb3.version import __version__

__all__ = [
    "EXACT_ATOL",
    "EXPERT_ALGOS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "TIE_ATOL",
    "DispatchRule",
    "Expert",
    "MixtureOfExperts",
    "MoEFormatError",
    "raise_if_mixture",
    "register_expert_algo",
]

TIE_ATOL = 1e-6
"""Two Euclidean distances closer than this count as a tie under ``"nearest"`` (contexts are
float32, whose rounding is ~1e-7 at the scale of the built-in contexts)."""

EXACT_ATOL = 1e-6
"""Per-entry tolerance for a context to count as a training context under ``"exact"``."""


class DispatchRule(str, Enum):  # noqa: UP042  (StrEnum needs 3.11; setup.cfg allows 3.10)
    """How an observation's context picks an expert (string-valued, so YAML can name it)."""

    NEAREST = "nearest"  # Euclidean-nearest training context; ties -> earliest expert
    EXACT = "exact"  # training contexts only (within EXACT_ATOL); an unseen one raises ValueError


@runtime_checkable
class Expert(Protocol):
    """What the mixture needs of an expert: SB3's ``predict``. SB3 models (``BaseAlgorithm``)
    also give ``observation_space``/``action_space`` (checked), ``save`` and ``policy``."""

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:  # pragma: no cover - protocol
        ...


def _parse_rule(dispatch: DispatchRule | str) -> DispatchRule:
    try:
        return DispatchRule(dispatch)
    except ValueError:
        valid = [r.value for r in DispatchRule]
        raise ValueError(f"unknown dispatch rule {dispatch!r}; valid rules: {valid}") from None


def _space_shape(space: spaces.Space | None) -> Any:
    """JSON-ready shape of an observation space: a list, or ``{key: list}`` for a Dict."""
    if space is None:
        return None
    if isinstance(space, spaces.Dict):
        return {key: _space_shape(sub) for key, sub in space.spaces.items()}
    return list(space.shape) if space.shape is not None else None


class MixtureOfExperts:
    """Hard-gated mixture of per-task experts with SB3's ``predict`` API.

    :param experts: ``[(context, model), ...]``, one per training task, in task order (the
        order breaks ties). ``context`` is a (context_dim,) vector or a
        :class:`~reef_sb3.tasks.Task` (its name is then the default expert name); ``model`` is
        an SB3 model (or anything with SB3's ``predict``) trained on that task's
        context-wrapped env.
    :param dispatch: ``"nearest"`` (default) or ``"exact"``, see :class:`DispatchRule`.
    :param names: one unique name per expert (default: the tasks' names, else
        ``"expert_0"``, ...).
    :raises ValueError: empty ``experts``; contexts of different lengths, non-finite or
        duplicated; an unknown dispatch rule; names of the wrong number or duplicated; experts
        whose observation or action spaces differ; an observation space without room for the
        context (flat ``Box`` shorter than ``context_dim``, or a ``Dict`` without a
        ``"context"`` entry of shape (context_dim,)); a context outside the bounds that the
        observation space gives its last ``context_dim`` entries.

    Attributes: ``experts`` (tuple), ``names`` (tuple of str), ``contexts``
    ((n_experts, context_dim) float32, read-only), ``context_dim``, ``observation_space`` and
    ``action_space`` (the experts', or None for duck-typed experts), ``last_expert_indices``
    ((batch,) int64 after each :meth:`predict`, None before), ``trainer_kwargs`` (a JSON
    object of the trainer's settings that the experts' own files do not hold, e.g.
    :class:`reef_sb3.BatchedExperts`' ``{"replay_buffer_kwargs": {"observation_dtype":
    "uint8"}}``; saved in the manifest, empty by default).
    """

    def __init__(
        self,
        experts: Sequence[tuple[Any, Expert]],
        dispatch: DispatchRule | str = DispatchRule.NEAREST,
        names: Sequence[str] | None = None,
    ) -> None:
        experts = list(experts)
        if not experts:
            raise ValueError("a MixtureOfExperts needs at least one (context, model) pair")
        contexts, models, task_names = [], [], []
        for i, item in enumerate(experts):
            if not (isinstance(item, Sequence) and len(item) == 2):
                raise ValueError(f"experts[{i}] must be a (context, model) pair, got {item!r}")
            context, model = item
            if isinstance(context, Task):
                task_names.append(context.name)
                context = context.context
            else:
                task_names.append(None)
            contexts.append(validate_context(context, None, name=f"context of expert {i}"))
            if not callable(getattr(model, "predict", None)):
                raise TypeError(f"expert {i} ({type(model).__name__}) has no predict() method")
            models.append(model)

        lengths = sorted({c.shape[0] for c in contexts})
        if len(lengths) > 1:
            per_expert = [int(c.shape[0]) for c in contexts]
            raise ValueError(f"expert contexts have different lengths: {per_expert}")
        self.context_dim: int = lengths[0]
        self._contexts = np.stack(contexts).astype(np.float32)
        self._contexts.flags.writeable = False

        if names is None:
            names = [n if n is not None else f"expert_{i}" for i, n in enumerate(task_names)]
        names = [str(n) for n in names]
        if len(names) != len(models):
            raise ValueError(f"got {len(names)} names for {len(models)} experts")
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"expert names must be unique; repeated: {dupes}")
        self.names: tuple[str, ...] = tuple(names)
        self.experts: tuple[Expert, ...] = tuple(models)

        for i in range(len(contexts)):
            for j in range(i):
                if np.array_equal(self._contexts[i], self._contexts[j]):
                    raise ValueError(
                        f"experts {self.names[j]!r} and {self.names[i]!r} share the context "
                        f"{self._contexts[i].tolist()}; the second would never be called"
                    )

        self._dispatch = _parse_rule(dispatch)
        self.observation_space, self.action_space = self._check_spaces()
        self.last_expert_indices: np.ndarray | None = None
        self.trainer_kwargs: dict[str, Any] = {}

    # -- construction checks --------------------------------------------------------------
    def _check_spaces(self) -> tuple[spaces.Space | None, spaces.Space | None]:
        obs_spaces = [getattr(m, "observation_space", None) for m in self.experts]
        act_spaces = [getattr(m, "action_space", None) for m in self.experts]
        for what, found in (("observation", obs_spaces), ("action", act_spaces)):
            known = [(i, s) for i, s in enumerate(found) if s is not None]
            for i, space in known[1:]:
                if space != known[0][1]:
                    raise ValueError(
                        f"all experts must share one {what} space; expert {self.names[i]!r} "
                        f"has {space}, expert {self.names[known[0][0]]!r} has {known[0][1]}"
                    )
        obs_space = next((s for s in obs_spaces if s is not None), None)
        act_space = next((s for s in act_spaces if s is not None), None)
        d = self.context_dim
        if isinstance(obs_space, spaces.Dict):
            ctx_space = obs_space.spaces.get("context")
            if not isinstance(ctx_space, spaces.Box) or ctx_space.shape != (d,):
                raise ValueError(
                    "dict observations must hold a 'context' Box of shape "
                    f"({d},) (ContextObservation(as_dict=True)); got {ctx_space}"
                )
            low, high = ctx_space.low, ctx_space.high
        elif isinstance(obs_space, spaces.Box):
            if len(obs_space.shape) != 1:
                raise ValueError(
                    f"flat observations must be 1-D, got shape {obs_space.shape}; use "
                    "ContextObservation(as_dict=True) for other observations"
                )
            if obs_space.shape[0] < d:
                raise ValueError(
                    f"the experts' observations have {obs_space.shape[0]} entries, shorter "
                    f"than the context of length {d}"
                )
            low, high = obs_space.low[-d:], obs_space.high[-d:]
        elif obs_space is None:
            return None, act_space
        else:
            raise ValueError(
                f"unsupported observation space {obs_space}: need a 1-D Box (context last) or "
                "a Dict with a 'context' key"
            )
        outside = ~np.all((self._contexts >= low) & (self._contexts <= high), axis=1)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"context {self._contexts[i].tolist()} of expert {self.names[i]!r} lies outside "
                f"the observation space's bounds for the context entries ({low.tolist()} .. "
                f"{high.tolist()}); is context_dim={d} right?"
            )
        return obs_space, act_space

    # -- accessors --------------------------------------------------------------------------
    @property
    def n_experts(self) -> int:
        """Number of experts."""
        return len(self.experts)

    def __len__(self) -> int:
        return len(self.experts)

    @property
    def contexts(self) -> np.ndarray:
        """(n_experts, context_dim) float32, read-only: the training contexts, in task order."""
        return self._contexts

    @property
    def dispatch(self) -> str:
        """The dispatch rule's name (``"nearest"`` or ``"exact"``); assignable."""
        return self._dispatch.value

    @dispatch.setter
    def dispatch(self, value: DispatchRule | str) -> None:
        self._dispatch = _parse_rule(value)

    @property
    def policy_steps(self) -> np.ndarray:
        """(n_experts,) int64: each expert's environment steps so far (SB3 ``num_timesteps``)."""
        return np.array([int(getattr(m, "num_timesteps", 0)) for m in self.experts], np.int64)

    @property
    def steps_per_policy(self) -> int:
        """Per-policy budget consumed: the fewest steps any expert has taken (after
        :func:`~reef_sb3.moe.train_experts` all experts have taken the same number)."""
        return int(self.policy_steps.min())

    @property
    def total_steps(self) -> int:
        """Environment steps consumed by the whole mixture: the sum over experts."""
        return int(self.policy_steps.sum())

    def __repr__(self) -> str:
        return (
            f"MixtureOfExperts({self.n_experts} experts, context_dim={self.context_dim}, "
            f"dispatch={self.dispatch!r}, steps_per_policy={self.steps_per_policy})"
        )

    # -- dispatch ---------------------------------------------------------------------------
    def _as_batch(self, observation: Any) -> tuple[Any, np.ndarray, bool]:
        """Split an observation into (batched observation, (batch, d) contexts, vectorized).

        The batched observation is an (batch, obs_dim) array, or a dict of (batch, ...) arrays.
        """
        d = self.context_dim
        space = self.observation_space
        if isinstance(observation, Mapping):
            if "context" not in observation:
                raise ValueError(
                    "a dict observation needs a 'context' key (ContextObservation(as_dict=True))"
                    f"; got keys {sorted(observation)}"
                )
            obs = {k: np.asarray(v) for k, v in observation.items()}
            context = obs["context"]
            if context.ndim == 0 or context.shape[-1] != d:
                raise ValueError(
                    f"observation['context'] has shape {context.shape}; expected (..., {d})"
                )
            if space is not None:
                vectorized = is_vectorized_observation(obs, space)
            else:
                vectorized = context.ndim == 2
            if not vectorized:
                obs = {k: v[None] for k, v in obs.items()}
            return obs, obs["context"].reshape(-1, d), vectorized

        obs = np.asarray(observation)
        if obs.ndim == 0 or obs.ndim > 2:
            raise ValueError(
                f"flat observations must have shape (obs_dim,) or (batch, obs_dim), got {obs.shape}"
            )
        if obs.shape[-1] < d:
            raise ValueError(
                f"the observation has {obs.shape[-1]} entries, shorter than the context of "
                f"length {d}"
            )
        if isinstance(space, spaces.Dict):
            raise ValueError("the experts take dict observations, got an array")
        vectorized = is_vectorized_observation(obs, space) if space is not None else obs.ndim == 2
        if not vectorized:
            obs = obs[None]
        return obs, obs[:, -d:], vectorized

    def dispatch_contexts(self, contexts: Any) -> np.ndarray:
        """Expert index for each context under the current dispatch rule.

        :param contexts: (context_dim,) or (batch, context_dim) contexts.
        :return: (batch,) int64 expert indices ((1,) for a single context).
        :raises ValueError: wrong length, non-finite entries, or (``"exact"``) an unseen
            context; the message gives the context and the known ones.
        """
        ctx = np.asarray(contexts, dtype=np.float64)
        if ctx.ndim == 1:
            ctx = ctx[None]
        if ctx.ndim != 2 or ctx.shape[1] != self.context_dim:
            raise ValueError(
                f"contexts must have shape ({self.context_dim},) or (batch, "
                f"{self.context_dim}), got {np.shape(contexts)}"
            )
        if not np.all(np.isfinite(ctx)):
            raise ValueError(f"contexts hold non-finite entries: {ctx.tolist()}")
        if ctx.shape[0] > 1:  # a batch holds few distinct contexts (one per task): each once
            rows = np.ascontiguousarray(ctx).view(np.dtype((np.void, 8 * ctx.shape[1])))[:, 0]
            distinct, inverse = np.unique(rows, return_inverse=True)
            if distinct.shape[0] < ctx.shape[0]:
                indices = self._dispatch_rows(distinct.view(np.float64).reshape(-1, ctx.shape[1]))
                return indices[inverse]  # (an unseen context raised with its own values)
        return self._dispatch_rows(ctx)

    def _dispatch_rows(self, ctx: np.ndarray) -> np.ndarray:
        """:meth:`dispatch_contexts` of checked (batch, context_dim) float64 contexts."""
        diff = ctx[:, None, :] - self._contexts.astype(np.float64)[None]  # (batch, n_experts, d)
        if self._dispatch is DispatchRule.EXACT:
            match = np.all(np.abs(diff) <= EXACT_ATOL, axis=-1)  # (batch, n_experts)
            unseen = ~match.any(axis=1)
            if unseen.any():
                known = dict(zip(self.names, self._contexts.tolist(), strict=True))
                raise ValueError(
                    f"dispatch='exact': no expert for the context "
                    f"{ctx[int(np.flatnonzero(unseen)[0])].tolist()}; training contexts: "
                    f"{known}. Use dispatch='nearest' to send unseen contexts to the nearest "
                    "expert"
                )
            return match.argmax(axis=1).astype(np.int64)
        distances = np.sqrt(np.square(diff).sum(axis=-1))  # (batch, n_experts)
        tied = distances <= distances.min(axis=1, keepdims=True) + TIE_ATOL
        return tied.argmax(axis=1).astype(np.int64)  # first True: earliest in task order

    def dispatch_indices(self, observation: Any) -> np.ndarray:
        """Which expert would answer each observation.

        :param observation: one observation or a batch, as for :meth:`predict`.
        :return: (batch,) int64 expert indices ((1,) for a single observation).
        """
        _, contexts, _ = self._as_batch(observation)
        return self.dispatch_contexts(contexts)

    def gating_weights(self, observation: Any) -> np.ndarray:
        """The (hard) gate as weights: (batch, n_experts) float32 one-hot rows."""
        indices = self.dispatch_indices(observation)
        weights = np.zeros((indices.shape[0], self.n_experts), dtype=np.float32)
        weights[np.arange(indices.shape[0]), indices] = 1.0
        return weights

    # -- acting -----------------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions from the expert each observation's context selects (SB3's signature).

        Rows are grouped by expert, so each expert is called once per batch with the full
        observations (context included) of its rows. For ``deterministic=True`` and experts
        that are SB3 ``DQN``s (``reef_sb3.DDQN`` included) with a lean plain-MLP policy
        (:meth:`reef_sb3.ddqn.lean.LeanQPolicy.greedy_net`) and flat observations, each
        expert's network runs on its rows directly: the argmax its ``predict`` returns, from
        the same kernels on the same rows, without ``predict``'s per-call work (the batched
        evaluator calls this every step with up to hundreds of rows over 20 experts).

        :param observation: (obs_dim,) or (batch, obs_dim) array (context in the last
            ``context_dim`` entries), or a dict with a ``"context"`` entry (batched or not).
        :param state: ignored (the experts are feed-forward); kept for SB3 compatibility.
        :param episode_start: optional (batch,) flags, passed row-wise to the experts.
        :param deterministic: passed to the experts (``False``: DQN's epsilon-greedy).
        :return: ``(actions, None)``: actions of shape (batch, *action_shape), or the unbatched
            shape for a single observation (a 0-d array for ``Discrete``, as ``DQN.predict``).
        """
        obs, contexts, vectorized = self._as_batch(observation)
        indices = self.dispatch_contexts(contexts)
        nets = self._greedy_nets(obs) if deterministic else None
        if nets is not None:
            actions = self._greedy_actions(obs, indices, nets)
        else:
            actions = self._expert_actions(obs, indices, episode_start, deterministic)
        self.last_expert_indices = indices
        if not vectorized:
            actions = actions.squeeze(axis=0)
        return actions, None

    def _greedy_nets(self, obs: Any) -> list[MlpQ] | None:
        """Each expert's :meth:`LeanQPolicy.greedy_net` where every expert's deterministic
        ``predict`` of the flat observations ``obs`` is its argmax (SB3 ``DQN.predict`` of a
        lean plain-MLP policy); else None."""
        if type(obs) is not np.ndarray:
            return None
        nets = []
        for expert in self.experts:
            policy = getattr(expert, "policy", None)
            predict = getattr(getattr(expert, "predict", None), "__func__", None)
            if predict is not DQN.predict or not isinstance(policy, LeanQPolicy):
                return None
            net = policy.greedy_net(obs.shape[1])
            if net is None:
                return None
            nets.append(net)
        return nets

    @staticmethod
    def _groups(indices: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """``(expert, rows)`` for each expert in ``indices`` (batch,), in expert order, its
        rows ascending (as ``np.flatnonzero(indices == expert)``)."""
        order = np.argsort(indices, kind="stable")
        starts = np.flatnonzero(np.diff(indices[order], prepend=-1))
        return [(int(indices[rows[0]]), rows) for rows in np.split(order, starts[1:])]

    def _greedy_actions(
        self, obs: np.ndarray, indices: np.ndarray, nets: Sequence[MlpQ]
    ) -> np.ndarray:
        """(batch,) int64 greedy actions, each expert's network on its rows of ``obs`` (batch,
        d): the rows and kernels of the experts' own ``predict``, without its per-call work."""
        actions = np.empty(indices.shape[0], dtype=np.int64)
        with th._C._InferenceMode(True):  # th.inference_mode() without its context manager
            for expert_index, rows in self._groups(indices):
                actions[rows] = nets[expert_index].greedy(th.as_tensor(obs[rows])).numpy()
        return actions

    def _expert_actions(
        self,
        obs: Any,
        indices: np.ndarray,
        episode_start: np.ndarray | None,
        deterministic: bool,
    ) -> np.ndarray:
        """(batch, *action_shape) actions from each expert's ``predict`` on its rows."""
        starts = None if episode_start is None else np.asarray(episode_start).reshape(-1)
        actions: np.ndarray | None = None
        for expert_index, rows in self._groups(indices):
            if isinstance(obs, dict):
                rows_obs: Any = {k: v[rows] for k, v in obs.items()}
            else:
                rows_obs = obs[rows]
            rows_actions, _ = self.experts[expert_index].predict(
                rows_obs,
                state=None,
                episode_start=None if starts is None else starts[rows],
                deterministic=deterministic,
            )
            rows_actions = np.asarray(rows_actions)
            if actions is None:
                actions = np.empty((indices.shape[0], *rows_actions.shape[1:]), rows_actions.dtype)
            actions[rows] = rows_actions
        assert actions is not None  # indices is never empty
        return actions

    # -- size -------------------------------------------------------------------------------
    def parameter_count(self, include_target: bool = False) -> int:
        """Number of policy parameters summed over the experts.

        By default only the networks that act are counted (DQN/DDQN: ``q_net``; QR-DQN:
        ``quantile_net``): every parameter of ``model.policy`` except the target copies (the
        sub-modules whose name ends in ``_target``). That is the paper's comparison of N
        Q-networks against cDDQN's one.

        :param include_target: also count the target networks (what a checkpoint stores).
        :raises TypeError: an expert has no torch ``policy``.
        """
        total = 0
        for name, model in zip(self.names, self.experts, strict=True):
            policy = getattr(model, "policy", None)
            if policy is None or not hasattr(policy, "named_parameters"):
                raise TypeError(f"expert {name!r} has no torch policy to count")
            for param_name, param in policy.named_parameters():
                if include_target or not param_name.split(".")[0].endswith("_target"):
                    total += int(param.numel())
        return total

    def buffer_nbytes(self) -> int:
        """Bytes allocated by the experts' replay buffers (sum of their arrays' ``nbytes``;
        0 for experts without one). NumPy allocates them lazily, so resident memory reaches
        this only once the buffers are full."""
        total = 0
        for model in self.experts:
            buffer = getattr(model, "replay_buffer", None)
            if buffer is None:
                continue
            for value in vars(buffer).values():
                if isinstance(value, np.ndarray):
                    total += value.nbytes
                elif isinstance(value, dict):
                    total += sum(v.nbytes for v in value.values() if isinstance(v, np.ndarray))
        return total

    @staticmethod
    def disk_size_bytes(path: str | os.PathLike[str]) -> int:
        """Size on disk of a saved mixture (the zip file) [bytes]."""
        return os.path.getsize(artefact_path(path, must_exist=True))

    # -- save / load ------------------------------------------------------------------------
    def manifest(self) -> dict[str, Any]:
        """The JSON manifest that :meth:`save` writes (without the per-file checksums).

        :raises TypeError: an expert's class is not in the allow-list (:data:`EXPERT_ALGOS`,
            :func:`register_expert_algo`).
        """
        entries = []
        for i, (name, model) in enumerate(zip(self.names, self.experts, strict=True)):
            entries.append(
                {
                    "name": name,
                    "context": [float(x) for x in self._contexts[i].tolist()],
                    "algo": algo_name(type(model), f"expert {name!r}"),
                    "file": f"experts/{i:03d}.zip",
                    "num_timesteps": int(getattr(model, "num_timesteps", 0)),
                }
            )
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "reef_sb3_version": __version__,
            "dispatch": self.dispatch,
            "context_dim": self.context_dim,
            "observation_shape": _space_shape(self.observation_space),
            "steps_per_policy": self.steps_per_policy,
            "total_steps": self.total_steps,
            **({"trainer_kwargs": self.trainer_kwargs} if self.trainer_kwargs else {}),
            "experts": entries,
        }

    def save(self, path: str | os.PathLike[str], overwrite: bool = True) -> Path:
        """Write the mixture to one zip file (``.zip`` is appended when ``path`` has no suffix).

        Layout (format version 2)::

            manifest.json       {"format": "reef_sb3.moe", "format_version": 2,
                                 "reef_sb3_version", "dispatch", "context_dim",
                                 "observation_shape", "steps_per_policy", "total_steps",
                                 "trainer_kwargs" (only when not empty),
                                 "experts": [{"name", "context", "algo" (a name in
                                              EXPERT_ALGOS, e.g. "ddqn"), "file",
                                              "num_timesteps", "sha256"}, ...]}
            manifest.sha256     "<sha256 of manifest.json's bytes>  manifest.json\\n"
                                (``sha256sum -c`` reads it after unzipping)
            experts/000.zip     the first expert, as written by SB3's model.save()
            experts/001.zip     ...

        :meth:`load` checks both kinds of checksum and the algorithm names before it
        unpickles anything (see SECURITY.md for what that does and does not protect).

        The file is written to a temporary file beside ``path`` and then renamed over it, so
        an interrupted save never leaves a partial artefact nor destroys the previous one.
        Replay buffers and envs are not saved (as with SB3's ``save``).

        :param path: target file.
        :param overwrite: replace an existing file (default, as SB3); if False raise
            ``FileExistsError`` instead.
        :return: the path written; :meth:`disk_size_bytes` gives its size.
        :raises TypeError: an expert is not an SB3 model (has no ``save``), or its class is
            not in the allow-list (:func:`register_expert_algo`).
        """
        target = artefact_path(path)
        if target.exists() and not overwrite:
            raise FileExistsError(f"{target} exists; pass overwrite=True to replace it")
        for name, model in zip(self.names, self.experts, strict=True):
            if not isinstance(model, BaseAlgorithm):
                raise TypeError(f"expert {name!r} is not an SB3 model; only those can be saved")
        manifest = self.manifest()
        blobs = []
        for model, entry in zip(self.experts, manifest["experts"], strict=True):
            buffer = io.BytesIO()
            model.save(buffer)
            data = buffer.getvalue()
            entry["sha256"] = hashlib.sha256(data).hexdigest()
            blobs.append((entry["file"], data))
        raw = json.dumps(manifest, indent=2).encode("utf-8")
        blobs[:0] = [(MANIFEST, raw), (MANIFEST_CHECKSUM, checksum_line(raw))]
        write_artefact(target, blobs)
        return target

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        device: str = "auto",
        custom_objects: dict[str, Any] | None = None,
        allow_unverified: bool = False,
    ) -> MixtureOfExperts:
        """Restore a mixture written by :meth:`save`.

        Before any expert is unpickled, the whole artefact is checked: ``manifest.json``
        against ``manifest.sha256``, every expert's algorithm against the allow-list
        (:data:`EXPERT_ALGOS` and :func:`register_expert_algo`; nothing named by the file is
        imported), and every expert file against its ``sha256`` in the manifest. The experts
        are SB3 zips, which unpickle code as SB3's ``load`` does: load only trusted files
        (SECURITY.md).

        :param path: the zip file (``.zip`` may be left off, as with SB3).
        :param device: torch device for every expert (``"auto"``, ``"cpu"``, ``"cuda"``).
        :param custom_objects: passed to each expert's SB3 ``load``.
        :param allow_unverified: accept an artefact *without* checksums (format version 1,
            saved before reef_sb3 wrote ``manifest.sha256``), for a file you trust; re-save it
            (``MixtureOfExperts.load(path, allow_unverified=True).save(path)``) to add them.
            A checksum that is present must still match, and the allow-list still applies.
        :raises FileNotFoundError: no file at ``path``.
        :raises MoEFormatError: (a ``ValueError``) not a zip file, or a truncated one; no
            checksums (unless ``allow_unverified``) or a checksum that does not match; a
            missing, unreadable or invalid manifest (bad JSON, unknown format or a newer
            version, missing fields, contexts of a length other than ``context_dim`` or of
            different lengths, an unknown dispatch rule, an algorithm outside the
            allow-list); a missing expert file or one that SB3 cannot load; experts whose
            observation space differs from the manifest's ``observation_shape`` or cannot
            hold the context.
        """
        target = artefact_path(path, must_exist=True)
        with open_artefact(target) as archive:
            manifest = verified_manifest(archive, target, allow_unverified)
            try:
                _parse_rule(manifest["dispatch"])
            except ValueError as exc:
                raise MoEFormatError(f"{target}: {MANIFEST}: {exc}") from None
            experts = []
            for i, entry in enumerate(manifest["experts"]):
                where = f"{target}: expert {i} ({entry['name']!r}) file {entry['file']!r}"
                algo = algo_class(entry["algo"], where)
                experts.append((where, algo, verified_expert(archive, entry, target, where)))
        models = [
            load_expert(algo, data, where, device, custom_objects) for where, algo, data in experts
        ]
        return cls._from_manifest(manifest, models, target)

    @classmethod
    def _from_manifest(
        cls, manifest: dict[str, Any], models: list[BaseAlgorithm], target: Path
    ) -> MixtureOfExperts:
        """The mixture of the loaded ``models``, checked against their ``manifest``."""
        expected = manifest.get("observation_shape")
        for i, model in enumerate(models):
            shape = _space_shape(model.observation_space)
            if expected is not None and shape != expected:
                raise MoEFormatError(
                    f"{target}: manifest observation_shape {expected} does not match expert "
                    f"{i}'s observation space {shape}"
                )
        try:
            pairs = zip(manifest["experts"], models, strict=True)
            mixture = cls(
                [(entry["context"], model) for entry, model in pairs],
                dispatch=manifest["dispatch"],
                names=[entry["name"] for entry in manifest["experts"]],
            )
        except ValueError as exc:
            raise MoEFormatError(f"{target}: the manifest does not fit its experts: {exc}") from exc
        mixture.trainer_kwargs = manifest.get("trainer_kwargs", {})
        return mixture
