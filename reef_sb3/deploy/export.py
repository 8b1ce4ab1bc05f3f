"""Export a greedy policy to one ONNX or TorchScript file, with its metadata.

:func:`export_policy` writes the policy of a cDDQN (:class:`reef_sb3.DDQN`, or any DQN-like
SB3 model with ``MlpPolicy``) or of a :class:`~reef_sb3.moe.MixtureOfExperts` as one file:

- input ``obs``: (batch, n_obs + context_dim) float32, what :class:`reef_sb3.ContextObservation`
  gives; output ``action``: (batch,) int64, the greedy action (SB3's
  ``predict(deterministic=True)``);
- the metadata (a JSON object, :data:`METADATA_KEY`) inside the file -- ONNX: the model's
  ``metadata_props``; TorchScript: the extra file ``reef_sb3.json`` -- and beside it, in
  ``<file>.json`` (that copy adds ``file_sha256``, the sha256 of the finished file). The
  format's names are in :mod:`reef_sb3.deploy.fileformat`.

ONNX export uses ``torch.onnx.export(..., dynamo=True)`` (opset :data:`OPSET`): the legacy
exporter gives graphs as small (plus ``Constant`` nodes) but is deprecated. onnx and
onnxscript are imported only here (``pip install reef-sb3[deploy]``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch as th
from gymnasium import spaces
from torch import nn

from reef_sb3.deploy.fileformat import (
    EXTRA_FILE,
    FORMAT_NAME,
    FORMAT_VERSION,
    FORMATS,
    INPUT_NAME,
    METADATA_KEY,
    OUTPUT_NAME,
    is_torchscript,
    read_metadata,
    require,
)
from reef_sb3.deploy.graph import (
    ExportError,
    GreedyMixture,
    GreedyQ,
    mlp_head,
    tensors_sha256,
    weights_sha256,
)
from reef_sb3.deploy.layout import Layout, describe_env
from reef_sb3.moe.mixture import TIE_ATOL, DispatchRule, MixtureOfExperts
from reef_sb3.tasks import TaskSet, resolve_tasks
from reef_sb3.version import __version__
from reef_sb3.wrappers import ContextObservation

__all__ = [
    "OPSET",
    "build_metadata",
    "export_policy",
    "file_weights_sha256",
    "policy_module",
]

OPSET = 18
"""ONNX opset of the exported graphs."""
_IGNORED_ENV_KWARGS = ("tasks", "context", "render_mode")


# --------------------------------------------------------------------------------------------
# The policy as a module
# --------------------------------------------------------------------------------------------
def policy_module(model: Any, layout: Layout) -> nn.Module:
    """The greedy policy of ``model`` as a :class:`GreedyQ` or :class:`GreedyMixture`.

    :raises ExportError: a model that is not DQN-like, a mixture whose dispatch is
        ``"exact"`` (a graph cannot raise on unseen contexts) or whose experts differ.
    """
    if not isinstance(model, MixtureOfExperts):
        return GreedyQ(mlp_head(model), layout.width, layout.describe()).eval()
    if model.dispatch != DispatchRule.NEAREST.value:
        raise ExportError(
            f"a mixture with dispatch={model.dispatch!r} cannot be exported (the graph cannot "
            "refuse unseen contexts); set mixture.dispatch = 'nearest'"
        )
    pairs = zip(model.names, model.experts, strict=True)
    heads = [mlp_head(expert, f"expert {name!r}") for name, expert in pairs]
    module = GreedyMixture(model.contexts, heads, layout.width, layout.describe(), TIE_ATOL)
    return module.eval()


def _context_wrapper(env: gym.Env) -> ContextObservation:
    """The flat :class:`ContextObservation` that gives ``env``'s observation."""
    inner: gym.Env = env
    while not isinstance(inner, ContextObservation):
        if not isinstance(inner, gym.Wrapper):
            raise ExportError(
                f"the env {env} has no ContextObservation wrapper: reef-export exports "
                "policies on the context-wrapped observation (env_wrapper: "
                "reef_sb3.ContextObservation)"
            )
        inner = inner.env
    if inner.as_dict or inner.observation_space != env.observation_space:
        raise ExportError(
            f"the env's observation {env.observation_space} is not ContextObservation's flat "
            "form (as_dict=False, no wrapper that changes it outside)"
        )
    return inner


def _check_spaces(model: Any, env: gym.Env) -> None:
    """The model acts on ``env``: the same observation space and a ``Discrete`` action."""
    model_space = model.observation_space
    if model_space != env.observation_space:
        raise ExportError(
            f"the model's observation space {model_space} does not match the env's "
            f"{env.observation_space}: was it trained with other env_kwargs or wrappers?"
        )
    if not isinstance(model.action_space, spaces.Discrete):
        raise ExportError(f"only Discrete actions can be exported, got {model.action_space}")


# --------------------------------------------------------------------------------------------
# Metadata
# --------------------------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    """``value`` if JSON can hold it, else its ``repr``."""
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)
    return value


def _train_tasks(model: Any, env: gym.Env, context_dim: int) -> dict[str, Any] | None:
    """``{"name", "tasks": [{"name", "context"}]}``: the mixture's experts, or the finite task
    set the env draws from (``tasks=``); ``{"sampler": repr}`` for a sampler; else None."""
    if isinstance(model, MixtureOfExperts):
        pairs = zip(model.names, model.contexts, strict=True)
        return {"name": "experts", "tasks": [{"name": n, "context": c.tolist()} for n, c in pairs]}
    tasks = env.spec.kwargs.get("tasks") if env.spec is not None else None
    sampler = resolve_tasks(tasks, context_dim)
    if sampler is None:
        return None
    if not isinstance(sampler, TaskSet):
        return {"sampler": repr(tasks)}
    entries = [{"name": t.name, "context": t.context.tolist()} for t in sampler]
    return {"name": sampler.name, "tasks": entries}


def _model_facts(model: Any) -> dict[str, Any]:
    """``algo``, ``model_class``, ``n_parameters`` (the acting networks: ``q_net``, summed
    over the experts), ``num_timesteps`` (per expert for a mixture) and ``dispatch``."""
    if isinstance(model, MixtureOfExperts):
        cls = type(model.experts[0])
        return {
            "algo": "moe",
            "model_class": f"{cls.__module__}.{cls.__qualname__} x {model.n_experts}",
            "n_parameters": model.parameter_count(),
            "num_timesteps": model.steps_per_policy,
            "dispatch": {
                "rule": "nearest",
                "distance": "Euclidean over the context entries, float64, not normalised",
                "tie_atol": TIE_ATOL,
                "ties": "the earliest expert in train_tasks order",
            },
        }
    cls = type(model)
    return {
        "algo": cls.__name__.lower(),
        "model_class": f"{cls.__module__}.{cls.__qualname__}",
        "n_parameters": sum(p.numel() for p in model.q_net.parameters()),
        "num_timesteps": int(getattr(model, "num_timesteps", 0)),
        "dispatch": None,
    }


def build_metadata(
    model: Any, env: gym.Env, layout: Layout, module: nn.Module, source: str | None
) -> dict[str, Any]:
    """The metadata written with the file (fields: ``docs/deploy.md``)."""
    hide_context = _context_wrapper(env).hide_context
    kwargs = dict(env.spec.kwargs) if env.spec is not None else {}
    env_kwargs = {k: _jsonable(v) for k, v in kwargs.items() if k not in _IGNORED_ENV_KWARGS}
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "reef_sb3_version": __version__,
        **_model_facts(model),
        "env_id": layout.env_id,
        "env_kwargs": env_kwargs,
        "context_wrapper": {"class": "reef_sb3.ContextObservation", "hide_context": hide_context},
        "input": {"name": INPUT_NAME, "dtype": "float32", "shape": ["batch", layout.width]},
        "output": {"name": OUTPUT_NAME, "dtype": "int64", "shape": ["batch"]},
        **layout.to_json(),
        "train_tasks": _train_tasks(model, env, len(layout.context)),
        "source": source,
        "weight_tensors": sorted(module.state_dict()),
        "weights_sha256": weights_sha256(module),
    }


# --------------------------------------------------------------------------------------------
# Writers and reader
# --------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet_exporter() -> Iterator[None]:
    """Silence torch.onnx's warnings and its log lines (e.g. about torchvision)."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _write_onnx(module: nn.Module, path: Path, text: str) -> None:
    """The ONNX file: dynamic batch axis, opset :data:`OPSET`, metadata in ``metadata_props``."""
    onnx = require("onnx")
    require("onnxscript")
    example = th.zeros(2, module.width)  # batch 2: torch.export specialises a batch of 1
    with _quiet_exporter():
        program = th.onnx.export(
            module,
            (example,),
            dynamo=True,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_shapes={"obs": {0: th.export.Dim("batch")}},
            opset_version=OPSET,
            verbose=False,
        )
    proto = program.model_proto
    graph = proto.graph
    for item in [*graph.node, *graph.input, *graph.output, *graph.value_info, *graph.initializer]:
        del item.metadata_props[:]  # the exporter's per-node notes: stack traces, local paths
    proto.metadata_props.add(key=METADATA_KEY, value=text)
    onnx.checker.check_model(proto)
    onnx.save(proto, os.fspath(path))


def _write_torchscript(module: nn.Module, path: Path, text: str) -> None:
    """The TorchScript file (``torch.jit.script``), metadata in the extra file. (torch 2.13
    marks TorchScript deprecated in favour of ``torch.export``; its files still load.)"""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        th.jit.save(th.jit.script(module), os.fspath(path), _extra_files={EXTRA_FILE: text})


_WRITERS = {"onnx": _write_onnx, "torchscript": _write_torchscript}


def export_policy(
    model: Any,
    env: gym.Env,
    path: str | os.PathLike[str],
    fmt: str = "onnx",
    source: str | None = None,
) -> dict[str, Any]:
    """Write ``model``'s greedy policy on ``env``'s observation to ``path`` and
    ``<path>.json``.

    :param model: a DQN-like SB3 model (``MlpPolicy``) or a
        :class:`~reef_sb3.moe.MixtureOfExperts` of them, trained on ``env``'s observation.
    :param env: the env the policy acts in, wrapped by a flat :class:`ContextObservation`
        (made by ``gym.make``, so that its id and kwargs go into the metadata).
    :param path: the file to write (its folder is created).
    :param fmt: ``"onnx"`` or ``"torchscript"`` (:data:`FORMATS`).
    :param source: where the model came from (its file), for the metadata.
    :return: the metadata as written into ``<path>.json``.
    :raises ExportError: an unknown format, a model or env that cannot be exported (message).
    :raises ImportError: onnx or onnxscript missing for ``fmt="onnx"``.
    """
    if fmt not in _WRITERS:
        raise ExportError(f"unknown format {fmt!r}; valid formats: {sorted(FORMATS)}")
    wrapper = _context_wrapper(env)
    _check_spaces(model, env)
    width = int(env.observation_space.shape[0])
    layout = describe_env(env, width - wrapper.context_dim, wrapper.context_dim)
    if layout.width != width:
        raise ExportError(f"the layout {layout.describe()} does not fill the {width} entries")
    module = policy_module(model, layout)
    metadata = build_metadata(model, env, layout, module, source)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _WRITERS[fmt](module, path, json.dumps(metadata, separators=(",", ":")))
    metadata["file_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    Path(f"{path}.json").write_text(json.dumps(metadata, indent=1) + "\n")
    return metadata


def file_weights_sha256(path: str | os.PathLike[str]) -> str:
    """The weights checksum recomputed from an exported file: over its tensors named in the
    metadata's ``weight_tensors`` (ONNX: initializers, needs the ``onnx`` package; TorchScript:
    its ``state_dict``); equal to the metadata's ``weights_sha256`` for an intact file."""
    names = read_metadata(path)["weight_tensors"]
    if is_torchscript(path):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            state = th.jit.load(os.fspath(path), map_location="cpu").state_dict()
        tensors = {name: t.numpy() for name, t in state.items()}
    else:
        from onnx import numpy_helper

        graph = require("onnx").load(os.fspath(path)).graph
        tensors = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    return tensors_sha256({name: tensors[name] for name in names if name in tensors})
