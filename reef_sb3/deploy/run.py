"""Export from an rl_zoo3-style run folder, as written by ``reef-train``.

A run folder ``logs/<algo>/<env>_<n>/`` holds the model (``<env>.zip``, ``best_model.zip``,
``rl_model_<N>_steps.zip``; for ``moe`` the mixture artefact) and ``<env>/config.yml`` and
``args.yml``. The folder and the model are found with ``reef-enjoy``'s helpers
(:func:`reef_sb3.zoo.enjoy.find_run`, :func:`~reef_sb3.zoo.enjoy.load_model`); the env is
rebuilt as ``reef-enjoy`` rebuilds it:

- ``env_kwargs``: ``config.yml``'s, replaced by ``args.yml``'s where that is set (rl_zoo3's
  precedence; e.g. ``normalize_observation: true``, a fixed scale inside the env that needs
  nothing at run time; ``tasks`` gives the metadata's ``train_tasks``);
- the wrapper: ``config.yml``'s ``env_wrapper`` (the zoo configs: ``reef_sb3.ContextObservation``),
  which must give ContextObservation's flat observation; for ``moe`` (whose experts are always
  trained on that wrapper) and for a model file without a run config, ContextObservation.

VecNormalize runs (``normalize`` in ``config.yml``, or a ``vecnormalize.pkl``) are refused:
their running mean and variance are not baked into the graph (no zoo config uses them).
"""

from __future__ import annotations

import argparse
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
from huggingface_sb3 import EnvironmentName
from rl_zoo3.utils import get_wrapper_class

from reef_sb3.deploy.export import export_policy
from reef_sb3.deploy.fileformat import FORMATS
from reef_sb3.deploy.graph import ExportError
from reef_sb3.moe import MixtureOfExperts
from reef_sb3.zoo.enjoy import (
    EnjoyError,
    _infer_env_name,
    _saved_hyperparams,
    find_run,
    load_model,
)
from reef_sb3.zoo.train import load_run_yaml

__all__ = ["export_run", "find_model", "load_run"]

_CONTEXT_WRAPPER = "reef_sb3.wrappers.ContextObservation"
_UNSUPPORTED = ("frame_stack", "vec_env_wrapper")


def _args_yml(stats_path: str) -> dict[str, Any]:
    """``<stats_path>/args.yml`` (read safely), or ``{}`` if there is none.

    :raises ExportError: a refused YAML tag, malformed YAML.
    """
    path = os.path.join(stats_path, "args.yml")
    try:
        return load_run_yaml(path) if os.path.isfile(path) else {}
    except (ValueError, OSError) as exc:
        raise ExportError(str(exc)) from None


def _algo_of_file(model_path: str, stats_path: str) -> str:
    """A model file's algorithm: its run's ``args.yml``, else ``moe`` for a mixture artefact
    (a zip with ``manifest.json``) and ``ddqn`` for any other.

    :raises ExportError: the file is not a zip (so no SB3 model nor mixture).
    """
    algo = _args_yml(stats_path).get("algo")
    if algo:
        return str(algo)
    if not zipfile.is_zipfile(model_path):
        raise ExportError(f"{model_path} is not a model file (an SB3 or mixture zip)")
    with zipfile.ZipFile(model_path) as archive:
        return "moe" if "manifest.json" in archive.namelist() else "ddqn"


def find_model(
    path: str | os.PathLike[str],
    env: str | None = None,
    algo: str | None = None,
    load_best: bool = False,
    load_checkpoint: int | None = None,
    load_last_checkpoint: bool = False,
) -> tuple[str, str, str, EnvironmentName]:
    """``(algo, model_path, run_dir, env_name)`` of a run folder or of a model file.

    :param path: a run folder (its model chosen as rl_zoo3 does: the final ``<env>.zip``, or
        ``load_best``/``load_checkpoint``/``load_last_checkpoint``), or a model file (its
        folder is taken for the run folder, if it is one).
    :param env: the env id, where the run has no single ``<env>/args.yml``.
    :param algo: the algorithm, where ``args.yml`` does not say.
    :raises ExportError: no model (the message says where it looked), no env to read.
    """
    target = os.path.normpath(os.fspath(path))
    try:
        if not os.path.isfile(target):
            lookup = argparse.Namespace(
                run_dir=target,
                env=EnvironmentName(env) if env else None,
                algo=algo,
                load_best=load_best,
                load_checkpoint=load_checkpoint,
                load_last_checkpoint=load_last_checkpoint,
            )
            return find_run(lookup)
        run_dir = os.path.dirname(target) or "."
        env_name = EnvironmentName(env) if env else _infer_env_name(run_dir)
    except EnjoyError as exc:
        raise ExportError(str(exc)) from None
    algo = algo or _algo_of_file(target, os.path.join(run_dir, env_name))
    return algo, target, run_dir, env_name


def _run_config(algo: str, stats_path: str) -> tuple[dict[str, Any], Any]:
    """The run's ``env_kwargs`` (rl_zoo3's precedence) and its env wrapper (or None).

    :raises ExportError: a VecNormalize, frame-stack or vec-env-wrapper run; a bad wrapper.
    """
    config_path = os.path.join(stats_path, "config.yml")
    try:
        hyperparams = _saved_hyperparams(stats_path)
    except EnjoyError as exc:
        raise ExportError(str(exc)) from None
    if hyperparams.get("normalize") or os.path.isfile(os.path.join(stats_path, "vecnormalize.pkl")):
        raise ExportError(
            f"{stats_path}: the run normalises observations with VecNormalize, whose running "
            "statistics reef-export does not bake into the graph; export a run without it"
        )
    for key in _UNSUPPORTED:
        if hyperparams.get(key):
            raise ExportError(f"{config_path}: {key} runs cannot be exported")
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    saved_args = _args_yml(stats_path)
    if saved_args.get("env_kwargs") is not None:
        env_kwargs = dict(saved_args["env_kwargs"])
    env_kwargs.pop("context", None)
    if algo == "moe" or not os.path.isfile(config_path):
        hyperparams.setdefault("env_wrapper", _CONTEXT_WRAPPER)
    try:
        return env_kwargs, get_wrapper_class(hyperparams)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ExportError(f"{config_path}: bad env_wrapper: {exc}") from None


def _load_model(algo: str, model_path: str, allow_unverified: bool) -> Any:
    """The model, on the CPU, loaded as ``reef-enjoy`` loads it; ``allow_unverified`` also
    accepts a mixture artefact without checksums (format 1, for a file you trust).

    :raises ExportError: the file cannot be loaded as ``algo``.
    """
    try:
        if algo == "moe" and allow_unverified:
            custom = {"buffer_size": 1}
            return MixtureOfExperts.load(
                model_path, device="cpu", custom_objects=custom, allow_unverified=True
            )
        return load_model(algo, model_path, device="cpu")
    except (EnjoyError, ValueError) as exc:
        message = " ".join(str(exc).split())
        if "allow_unverified" in message:
            message += " (reef-export: --allow-unverified)"
        raise ExportError(message) from None


def load_run(
    path: str | os.PathLike[str], allow_unverified: bool = False, **lookup: Any
) -> tuple[Any, gym.Env, str]:
    """The model of a run folder (or model file) and the env it acts in.

    :param path: see :func:`find_model`; ``lookup``: its other arguments.
    :param allow_unverified: accept a mixture artefact without checksums (format 1).
    :return: ``(model, env, model_path)``: the env made as in training (``gym.make`` with the
        run's ``env_kwargs``, then its wrapper); close it when done.
    :raises ExportError: a bad run folder or model (the message names it).
    """
    algo, model_path, run_dir, env_name = find_model(path, **lookup)
    env_kwargs, wrapper = _run_config(algo, os.path.join(run_dir, env_name))
    env_id = env_name.gym_id
    if env_id not in gym.registry:
        raise ExportError(f"env {env_id!r} is not registered")
    model = _load_model(algo, model_path, allow_unverified)
    try:
        env = gym.make(env_id, **env_kwargs)
        return model, (wrapper(env) if wrapper is not None else env), model_path
    except (TypeError, ValueError) as exc:
        message = " ".join(str(exc).split())
        raise ExportError(
            f"cannot build {env_id} with env_kwargs {env_kwargs}: {message}"
        ) from None


def export_run(
    path: str | os.PathLike[str],
    fmt: str = "onnx",
    output: str | os.PathLike[str] | None = None,
    **lookup: Any,
) -> tuple[Path, dict[str, Any]]:
    """Export the policy of a run folder (or model file) to one file.

    :param path: see :func:`find_model`; ``lookup``: the other arguments of :func:`load_run`.
    :param fmt: ``"onnx"`` or ``"torchscript"``.
    :param output: the file to write; default: the model's path with the format's suffix
        (``.onnx``, ``.pt``), e.g. ``<run>/<env>.onnx``.
    :return: the file written (``<file>.json`` beside it) and its metadata.
    :raises ExportError: a bad run folder, model or format (the message names it).
    """
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r}; valid formats: {sorted(FORMATS)}")
    model, env, model_path = load_run(path, **lookup)
    target = Path(output) if output is not None else Path(model_path).with_suffix(FORMATS[fmt])
    try:
        return target, export_policy(model, env, target, fmt, source=model_path)
    finally:
        env.close()
