"""The run that ``reef-enjoy`` plays: its folder and model file, the model, the run's env.

The folders are rl_zoo3's (``logs/<algo>/<env>_<n>/``), found with rl_zoo3's own helpers
(``get_latest_run_id``, ``get_model_path``, ``get_wrapper_class``); ``args.yml`` and
``config.yml`` are read with :func:`reef_sb3.safe_yaml.load_run_yaml` (rl_zoo3's reader
builds any tagged Python object). ``reef-export`` and ``reef-experiment generalise`` find and
load their models with :func:`find_run` and :func:`load_model` too.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
from huggingface_sb3 import EnvironmentName
from rl_zoo3.utils import get_latest_run_id, get_model_path, get_wrapper_class
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from reef_sb3.moe import MixtureOfExperts
from reef_sb3.safe_yaml import load_run_yaml
from reef_sb3.zoo.algos import ALGOS

__all__ = ["EnjoyError", "RunEnv", "find_run", "load_model", "model_tag", "run_env"]

CHECKPOINT = re.compile(r"rl_model_(\d+)_steps\.zip")
"""The file name of a checkpoint model (SB3's ``CheckpointCallback``, rl_zoo3's lookup)."""

# what rl_zoo3's enjoy passes as custom_objects on Python >= 3.8, with or without
# --custom-objects (schedules are not needed to act)
_CUSTOM_OBJECTS: dict[str, Any] = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
}

_UNSUPPORTED = ("frame_stack", "vec_env_wrapper")
"""``config.yml`` keys whose env layers the per-task eval envs do not rebuild."""


class EnjoyError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def _read_run_yaml(path: str) -> dict[str, Any]:
    """A run's ``args.yml`` or ``config.yml``, read safely (:func:`load_run_yaml`).

    :raises EnjoyError: a refused tag, malformed YAML or an unreadable file.
    """
    try:
        return load_run_yaml(path)
    except (ValueError, OSError) as exc:
        raise EnjoyError(str(exc)) from None


def _saved_hyperparams(stats_path: str) -> dict[str, Any]:
    """The run's ``<stats_path>/config.yml`` as rl_zoo3's ``get_saved_hyperparams`` gives it
    (``normalize`` False unless set; without a ``config.yml``, whether ``obs_rms.pkl`` exists),
    but read safely and with no ``normalize`` string evaluated.

    :raises EnjoyError: see :func:`_read_run_yaml`.
    """
    config_path = os.path.join(stats_path, "config.yml")
    if not os.path.isfile(config_path):
        return {"normalize": os.path.isfile(os.path.join(stats_path, "obs_rms.pkl"))}
    hyperparams = _read_run_yaml(config_path)
    hyperparams.setdefault("normalize", False)
    return hyperparams


def _infer_env_name(run_dir: str) -> EnvironmentName:
    """The env of a run folder: its single ``<env>/args.yml``."""
    found = sorted(glob.glob(os.path.join(glob.escape(run_dir), "*", "args.yml")))
    if len(found) != 1:
        where = os.path.join(run_dir, "*", "args.yml")
        raise EnjoyError(
            f"cannot tell the env of {run_dir}: found {len(found)} files {where}; pass --env"
        )
    env = _read_run_yaml(found[0]).get("env") or Path(found[0]).parent.name
    return EnvironmentName(str(env))


def find_run(args: argparse.Namespace) -> tuple[str, str, str, EnvironmentName]:
    """Resolve ``(algo, model_path, log_path, env_name)`` from the parsed arguments.

    Reads ``run_dir``, ``algo``, ``env``, ``load_best``, ``load_checkpoint``,
    ``load_last_checkpoint`` and, without ``run_dir``, ``folder`` and ``exp_id``; the model is
    rl_zoo3's ``get_model_path`` choice (``load_best`` first, then ``load_checkpoint``, then
    ``load_last_checkpoint``, else ``<env>.zip``).

    :raises EnjoyError: no such run folder or model file (the message says where it looked),
        or ``--algo`` disagrees with the run's ``args.yml``.
    """
    if args.run_dir is not None:
        run_dir = os.path.normpath(args.run_dir)
        if not os.path.isdir(run_dir):
            raise EnjoyError(f"no run found: {run_dir} is not a folder")
        env_name = args.env if args.env is not None else _infer_env_name(run_dir)
        args_path = os.path.join(run_dir, env_name, "args.yml")
        run_algo = _read_run_yaml(args_path).get("algo") if os.path.isfile(args_path) else None
        if args.algo is not None and run_algo is not None and args.algo != run_algo:
            raise EnjoyError(f"--algo {args.algo} but {args_path} says algo {run_algo}")
        algo = args.algo or run_algo
        if algo is None:
            raise EnjoyError(f"no {args_path} to read the algorithm from; pass --algo")
        if algo not in ALGOS:
            raise EnjoyError(f"unknown algo {algo!r} in {args_path}; known: {sorted(ALGOS)}")
        # rl_zoo3's exp_id < 0 form reads <folder>/<algo> as the run folder itself
        folder, name = os.path.split(run_dir)
        lookup = (-1, folder, name)
    else:
        if args.algo is None or args.env is None:
            raise EnjoyError("pass --algo and --env (or --run-dir)")
        algo, env_name = args.algo, args.env
        exp_id = args.exp_id
        if exp_id == 0:
            exp_id = get_latest_run_id(os.path.join(args.folder, algo), env_name)
            if exp_id == 0:
                pattern = os.path.join(args.folder, algo, f"{env_name}_<N>")
                raise EnjoyError(f"no run found: no folder {pattern}")
        lookup = (exp_id, args.folder, algo)
    try:
        _, model_path, log_path = get_model_path(
            *lookup,
            env_name,
            load_best=args.load_best,
            load_checkpoint=args.load_checkpoint,
            load_last_checkpoint=args.load_last_checkpoint,
        )
    except (AssertionError, ValueError) as exc:
        raise EnjoyError(f"no run found: {exc}") from None
    return algo, model_path, log_path, env_name


def model_tag(model_path: str) -> str:
    """Which model of its run a file is, in rl_zoo3's words: ``"best"``
    (``best_model.zip``), ``"checkpoint-<steps>"`` (``rl_model_<steps>_steps.zip``) or
    ``"final"`` (``<env>.zip``)."""
    name = os.path.basename(model_path)
    if name == "best_model.zip":
        return "best"
    match = CHECKPOINT.fullmatch(name)
    return f"checkpoint-{match[1]}" if match else "final"


def load_model(algo: str, model_path: str, device: str = "auto") -> Any:
    """``ALGOS[algo].load(model_path)`` (``moe``: :meth:`MixtureOfExperts.load`) with
    rl_zoo3's custom objects and, for off-policy models, a 1-transition replay buffer (as
    rl_zoo3's enjoy; as a custom object it also reaches the experts of a mixture).

    :raises EnjoyError: the file cannot be loaded by that class.
    """
    cls = ALGOS[algo]
    custom = dict(_CUSTOM_OBJECTS)
    try:
        if algo == "moe":  # the trainer's model file is the mixture artefact
            return MixtureOfExperts.load(
                model_path, device=device, custom_objects={**custom, "buffer_size": 1}
            )
        kwargs: dict[str, Any] = {}
        if isinstance(cls, type) and issubclass(cls, OffPolicyAlgorithm):
            kwargs["buffer_size"] = 1
        return cls.load(model_path, device=device, custom_objects=custom, **kwargs)
    except Exception as exc:  # SB3 and the MoE loader raise many kinds on a wrong file
        message = " ".join(str(exc).split())
        raise EnjoyError(f"cannot load {model_path} as {algo}: {message}") from None


@dataclasses.dataclass(frozen=True)
class RunEnv:
    """How the run built its env, for the per-task eval envs.

    :param env_kwargs: ``gym.make`` kwargs less ``tasks`` and ``context``.
    :param tasks: ``env_kwargs["tasks"]`` (the training task set; None if absent).
    :param wrapper: the run's ``env_wrapper`` callable, or None.
    :param wrapper_name: its ``config.yml`` entry, for messages.
    :param config_path: the run's ``<env>/config.yml``.
    :param vecnormalize: the VecNormalize statistics to normalise with, or None.
    """

    env_kwargs: dict[str, Any]
    tasks: Any
    wrapper: Callable[[gym.Env], gym.Env] | None
    wrapper_name: Any
    config_path: str
    vecnormalize: str | None


def _vecnormalize_path(log_path: str, stats_path: str, model_path: str) -> str:
    """The VecNormalize statistics of the model: a checkpoint's own
    (``rl_model_vecnormalize_<steps>_steps.pkl``) where it has them, else rl_zoo3's
    ``<env>/vecnormalize.pkl``.

    :raises EnjoyError: neither file exists.
    """
    match = CHECKPOINT.fullmatch(os.path.basename(model_path))
    if match:
        own = os.path.join(log_path, f"rl_model_vecnormalize_{match[1]}_steps.pkl")
        if os.path.isfile(own):
            return own
    path = os.path.join(stats_path, "vecnormalize.pkl")
    if not os.path.isfile(path):
        raise EnjoyError(f"VecNormalize stats {path} not found (the run normalises with them)")
    return path


def run_env(
    algo: str,
    model_path: str,
    log_path: str,
    env_name: EnvironmentName,
    cli_env_kwargs: Mapping[str, Any] | None,
) -> RunEnv:
    """The run's env settings: ``env_kwargs`` from ``config.yml``, then ``args.yml`` (if set),
    then ``cli_env_kwargs`` (rl_zoo3's precedence); its ``env_wrapper`` (``moe``: always
    :class:`~reef_sb3.wrappers.ContextObservation`, which ``train_experts`` wraps each
    expert's env in); its VecNormalize statistics when ``config.yml`` sets ``normalize``.

    :raises EnjoyError: a ``frame_stack`` or ``vec_env_wrapper`` run, a bad ``env_wrapper``,
        missing VecNormalize statistics, an unreadable YAML file.
    """
    stats_path = os.path.join(log_path, env_name)
    config_path = os.path.join(stats_path, "config.yml")
    hyperparams = _saved_hyperparams(stats_path)
    for key in _UNSUPPORTED:
        if hyperparams.get(key):
            raise EnjoyError(f"{config_path}: {key} is not supported by reef-enjoy")
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    args_path = os.path.join(stats_path, "args.yml")
    if os.path.isfile(args_path):
        saved_args = _read_run_yaml(args_path)
        if saved_args.get("env_kwargs") is not None:
            env_kwargs = dict(saved_args["env_kwargs"])
    env_kwargs.update(cli_env_kwargs or {})
    tasks = env_kwargs.pop("tasks", None)
    env_kwargs.pop("context", None)
    if algo == "moe":
        hyperparams.setdefault("env_wrapper", "reef_sb3.wrappers.ContextObservation")
    try:
        wrapper = get_wrapper_class(hyperparams)
    except (ImportError, AttributeError, ValueError) as exc:
        raise EnjoyError(f"{config_path}: bad env_wrapper: {exc}") from None
    vecnormalize = None
    if hyperparams.get("normalize"):
        vecnormalize = _vecnormalize_path(log_path, stats_path, model_path)
    return RunEnv(
        env_kwargs, tasks, wrapper, hyperparams.get("env_wrapper"), config_path, vecnormalize
    )
