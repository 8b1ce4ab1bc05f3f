"""rl_zoo3's ``ExperimentManager`` with what reef-sb3 runs need on top.

* periodic checkpoints always (10 per run unless ``--save-freq`` says otherwise), with the
  replay buffer, written so that a crash never leaves a broken newest checkpoint (see
  :class:`ReplayCheckpointCallback`); only the newest replay buffer is kept on disk;
* the replay buffer is capped at the run's budget (a larger one never fills);
* SIGINT and SIGTERM stop training at the next step and save a checkpoint
  (``rl_model_<steps>_steps.zip`` and its replay buffer) and ``interrupted.json``; a resumed run
  continues in the same folder, to the same total timesteps, and overwrites nothing;
* the multi-task evaluation callback of the config writes ``results.npz`` and
  ``best_model.zip`` into the run folder;
* hyperparameter keys the algorithm does not accept are rejected with one message;
* ``--algo moe`` is :class:`reef_sb3.moe.BatchedExperts`, driven like any algorithm: its env is
  one sub-env per task of ``env_kwargs.tasks`` (:func:`reef_sb3.vec_env.make_task_vec_env`),
  its steps are per expert, its model file is the mixture artefact;
* ``-optimize`` tunes either method on the train-set IQM (:mod:`reef_sb3.zoo.tuning`).
"""

from __future__ import annotations

import glob
import inspect
import json
import os
import re
import shutil
import signal
from pathlib import Path
from typing import Any

import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from reef_sb3.evaluation import MultiTaskEvalCallback
from reef_sb3.evaluation.multitask import wrapper_of
from reef_sb3.files import write_atomically, write_json_atomically
from reef_sb3.tasks import as_task_set
from reef_sb3.wrappers import ContextObservation
from reef_sb3.zoo.algos import ALGOS
from reef_sb3.zoo.tuning import TuningMixin

MOE_WRAPPER_NAMES: tuple[str, ...] = (
    "reef_sb3.ContextObservation",
    "reef_sb3.wrappers.ContextObservation",
)
"""The ``env_wrapper`` values an ``--algo moe`` config may name (the one it always uses)."""

INTERRUPTED_FILE = "interrupted.json"
"""Written into the run folder when a signal stopped training (steps done, total, signal)."""


class ConfigError(ValueError):
    """A config or command-line problem, reported as one line by ``reef-train``."""


class StopOnSignal(BaseCallback):
    """Ends ``learn`` once :attr:`signal_received` is set (by the handler that
    :class:`ReefExperimentManager` installs for SIGINT and SIGTERM): at the end of the current
    rollout of an off-policy algorithm that trains every ``train_freq`` steps (at most
    ``train_freq - 1`` more steps, so that a resumed run ends exactly at its total), else at
    the next step."""

    def __init__(self) -> None:
        super().__init__()
        self.signal_received: int | None = None

    def _on_step(self) -> bool:
        if self.signal_received is None:
            return True
        freq = getattr(self.model, "train_freq", None)
        if isinstance(freq, TrainFreq) and freq.unit == TrainFrequencyUnit.STEP:
            return self.model.num_timesteps % (freq.frequency * self.model.n_envs) != 0
        return False


def monitor_sizes(run_dir: str) -> dict[str, int]:
    """The size in bytes of each SB3 Monitor file (``*.monitor.csv``) in ``run_dir``: Monitor
    flushes every row, so the size marks the episodes finished so far."""
    return {
        os.path.basename(path): os.path.getsize(path)
        for path in sorted(glob.glob(os.path.join(run_dir, "*.monitor.csv")))
    }


def trim_monitors(zip_path: str) -> list[str]:
    """Cut each Monitor file of checkpoint ``zip_path``'s run back to its size at that
    checkpoint (its manifest's ``monitors``), so that the episodes finished after the
    checkpoint (lost by a crash and played again on resume) are not counted twice. Returns the
    files trimmed; a checkpoint without the record (an older manifest) trims nothing."""
    manifest = checkpoint_manifest(zip_path)
    try:
        sizes = json.loads(Path(manifest).read_text()).get("monitors", {})
    except (OSError, ValueError):
        return []
    trimmed = []
    for name, size in sizes.items():
        path = os.path.join(os.path.dirname(zip_path), name)
        if os.path.exists(path) and os.path.getsize(path) > size:
            os.truncate(path, size)
            trimmed.append(path)
    return trimmed


def checkpoint_manifest(zip_path: str) -> str:
    """The manifest beside checkpoint ``rl_model_<k>_steps.zip``: ``rl_model_<k>_steps.json``."""
    return zip_path[: -len(".zip")] + ".json"


class ReplayCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` with the replay buffer, safe against crashes.

    A checkpoint ``rl_model_<k>_steps`` is written in this order, each file under a temporary
    name and then renamed: the replay buffer, the VecNormalize statistics, a manifest
    ``rl_model_<k>_steps.json`` (each file's name and size, and the size of each Monitor file
    then, so that a resumed run can trim the episodes redone since; see
    :func:`trim_monitors`), and the model zip last. A
    checkpoint whose zip exists is therefore complete unless a file was damaged afterwards,
    which :func:`latest_checkpoint` detects from the manifest's sizes. Only then are the
    older replay buffers deleted (each file is as large as the buffer): the previous
    checkpoints keep their models, and their manifests record the buffer as superseded. In a
    resumed run the buffers from before the resume count as older ones.
    """

    def __init__(self, save_freq: int, save_path: str) -> None:
        super().__init__(
            save_freq,
            save_path,
            name_prefix="rl_model",
            save_replay_buffer=True,
            save_vecnormalize=True,
            verbose=1,
        )
        self._buffers = sorted(glob.glob(os.path.join(save_path, "rl_model_replay_buffer_*.pkl")))

    def save_now(self) -> str:
        """Save replay buffer, VecNormalize, manifest and model now; return the model path."""
        path = self._checkpoint_path(extension="zip")
        files: dict[str, int | None] = {}
        buffer = None
        if getattr(self.model, "replay_buffer", None) is not None:
            buffer = self._checkpoint_path("replay_buffer_", "pkl")
            write_atomically(buffer, self.model.save_replay_buffer)
            files[os.path.basename(buffer)] = os.path.getsize(buffer)
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            stats = self._checkpoint_path("vecnormalize_", "pkl")
            write_atomically(stats, vec_normalize.save)
            files[os.path.basename(stats)] = os.path.getsize(stats)
        manifest = {
            "num_timesteps": int(self.model.num_timesteps),
            "files": files,
            "monitors": monitor_sizes(self.save_path),
        }
        write_json_atomically(checkpoint_manifest(path), manifest)
        write_atomically(path, self.model.save)
        if buffer is not None:
            self.drop_buffers(keep=buffer)
        if self.verbose >= 1:
            print(f"Saving checkpoint to {path}")
        return path

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_now()
        return True

    def drop_buffers(self, keep: str | None = None) -> None:
        """Delete the replay buffers this callback knows of but ``keep`` (the newest, once its
        checkpoint is complete), and mark them superseded in their checkpoints' manifests."""
        for old in self._buffers:
            if old == keep:
                continue
            if os.path.exists(old):
                os.remove(old)
            match = re.search(r"rl_model_replay_buffer_(\d+)_steps\.pkl$", old)
            manifest = (
                os.path.join(self.save_path, f"rl_model_{match.group(1)}_steps.json")
                if match
                else ""
            )
            if os.path.exists(manifest):
                state = json.loads(Path(manifest).read_text())
                if os.path.basename(old) in state["files"]:
                    state["files"][os.path.basename(old)] = None  # superseded, deleted
                    write_json_atomically(manifest, state)
        self._buffers = [keep] if keep else []


def check_config_file(path: str) -> dict[str, Any]:
    """A ``-conf`` YAML file's mapping of env ids to hyperparameters; refuse a file that is
    missing, not YAML, or not a non-empty mapping. (A ``.py`` file or a module name is left to
    rl_zoo3: ``{}``.)"""
    if not path.endswith((".yml", ".yaml")):
        return {}
    if not os.path.isfile(path):
        raise ConfigError(f"config file {path} not found")
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or error
        raise ConfigError(f"config file {path} is not valid YAML: {problem}{where}") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(
            f"config file {path} must be a non-empty mapping of env ids to hyperparameters, "
            f"got {data!r}"
        )
    return data


EXPRESSION_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "monitor_kwargs")
"""Config keys that rl_zoo3 ``eval``s when they are strings."""

CLASS_KEYS = ("policy", "env_wrapper", "vec_env_wrapper", "callback")
"""Config keys that name classes by dotted path (rl_zoo3 imports them)."""


def _class_names(value: Any) -> list[str]:
    """The dotted class names in an rl_zoo3 ``env_wrapper``/``callback`` value: a name, a
    ``{name: kwargs}`` mapping, or a list of either."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [str(name) for name in value]
    if isinstance(value, list):
        return [name for item in value for name in _class_names(item)]
    return []


def check_config_values(hyperparams: dict[str, Any]) -> None:
    """Refuse, naming the key, a config whose Python expressions do not evaluate (as rl_zoo3
    would ``eval`` them) or whose dotted class names do not import."""
    import importlib

    import rl_zoo3.exp_manager

    for key in EXPRESSION_KEYS:
        value = hyperparams.get(key)
        if isinstance(value, str):
            try:
                eval(value, vars(rl_zoo3.exp_manager))  # what rl_zoo3 does next
            except Exception as error:
                raise ConfigError(
                    f"{key} {value!r} is not a Python expression rl_zoo3 can evaluate: {error}"
                ) from None
    for key in CLASS_KEYS:
        for name in _class_names(hyperparams.get(key)):
            if "." not in name:
                continue  # an SB3 policy alias such as MlpPolicy
            module, _, attribute = name.rpartition(".")
            try:
                getattr(importlib.import_module(module), attribute)
            except (ImportError, AttributeError) as error:
                raise ConfigError(f"unknown {key} {name!r}: {error}") from None


class ReefExperimentManager(TuningMixin, ExperimentManager):
    """rl_zoo3's experiment manager for reef-sb3 runs (see the module docstring).

    :param resume_dir: continue the run in this folder (``reef-train --resume``).
    :param args, kwargs: :class:`rl_zoo3.exp_manager.ExperimentManager` arguments.
    """

    def __init__(self, *args: Any, resume_dir: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.resume_dir = resume_dir
        if resume_dir is not None:
            self.save_path = str(resume_dir)
            self.params_path = f"{self.save_path}/{self.env_name}"
        self.stop_on_signal = StopOnSignal()
        self.checkpoint: ReplayCheckpointCallback | None = None

    # -- set-up ---------------------------------------------------------------------------
    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        entry = check_config_file(self.config).get(self.env_name.gym_id)
        if entry is not None and not isinstance(entry, dict):
            raise ConfigError(
                f"{self.config}: the entry {self.env_name.gym_id} must be a mapping of "
                f"hyperparameters, got {entry!r}"
            )
        return super().read_hyperparameters()

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):  # type: ignore[override]
        check_config_values(hyperparams)
        if self.algo == "moe":
            wrapper = hyperparams.get("env_wrapper")
            if wrapper not in (None, *MOE_WRAPPER_NAMES):
                raise ConfigError(
                    f"--algo moe wraps every expert's env in reef_sb3.ContextObservation (its "
                    f"dispatch reads the context); env_wrapper {wrapper!r} is not supported"
                )
        try:
            processed = super()._preprocess_hyperparams(hyperparams)
        except TypeError as error:  # a wrapper or callback built with wrong arguments
            raise ConfigError(
                f"{self.config}: a callback or wrapper cannot be built: {error}"
            ) from None
        self._check_keys(ALGOS[self.algo], processed[0])
        buffer_size = processed[0].get("buffer_size")
        fresh = self.resume_dir is None and not self.trained_agent
        if fresh and isinstance(buffer_size, int) and 0 < self.n_timesteps < buffer_size:
            # A buffer larger than the budget never fills: same training, less memory and disk
            # (for the MoE both count per expert).
            processed[0]["buffer_size"] = int(self.n_timesteps)
        if self.algo == "moe":
            if "tasks" not in self.env_kwargs:
                raise ConfigError(
                    f"--algo moe needs env_kwargs.tasks (the experts' task set) for {self.env_name}"
                )
            if self.n_envs != 1 or self.normalize or self.frame_stack is not None:
                raise ConfigError(
                    "--algo moe runs one env per expert: n_envs, normalize and frame_stack are "
                    "not supported"
                )
        return processed

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """rl_zoo3's envs, except:

        - ``--algo moe``: one sub-env per task of ``env_kwargs.tasks`` (sub-env ``i`` task
          ``i``, seeded ``seed + i``), each in ``ContextObservation``;
        - an env id whose batched env is bitwise its single env (the grid toy,
          :data:`reef_sb3.vec_env.BATCHED_ENVS`), in the default ``DummyVecEnv`` with
          ``ContextObservation`` (with its kwargs) or no wrapper and no other vec-env layer
          (several wrappers, another wrapper or vec env class: rl_zoo3's envs): that batched env
          (:func:`reef_sb3.vec_env.make_batched_vec_env`), the same episodes at a fraction of
          the cost; the episode log is one ``0.monitor.csv`` for all sub-envs (rl_zoo3's name
          for its first env's).
        """
        from reef_sb3.vec_env import batched_env, make_batched_vec_env, make_task_vec_env

        env_kwargs = dict(self.eval_env_kwargs if eval_env else self.env_kwargs)
        if self.algo == "moe":
            tasks = as_task_set(env_kwargs.pop("tasks"))
            return make_task_vec_env(
                self.env_name.gym_id, list(tasks), seed=self.seed, env_kwargs=env_kwargs
            )
        plain = (
            self.vec_env_class is DummyVecEnv
            and not self.vec_env_kwargs
            and self.vec_env_wrapper is None
            and not self.normalize
            and self.frame_stack is None
            and set(self.monitor_kwargs) <= {"info_keywords", "override_existing"}
        )
        kind = batched_env(self.env_name.gym_id, ContextObservation, env_kwargs) if plain else None
        if kind is None or not kind.exact:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        try:
            wrapper, wrapper_kwargs = wrapper_of(self.env_name.gym_id, env_kwargs, self.env_wrapper)
        except (TypeError, ValueError):  # several wrappers, or one that cannot be rebuilt
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        if batched_env(self.env_name.gym_id, wrapper, env_kwargs) is None:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        return make_batched_vec_env(
            self.env_name.gym_id,
            n_envs,
            env_kwargs.pop("tasks", None),
            seed=self.seed,
            env_kwargs=env_kwargs,
            wrapper=wrapper,
            wrapper_kwargs=wrapper_kwargs,
            monitor_file=None if eval_env or no_log else os.path.join(self.save_path, "0"),
            info_keywords=tuple(self.monitor_kwargs.get("info_keywords", ())),
            override_existing=self.monitor_kwargs.get("override_existing", True),
        )

    def _preprocess_action_noise(  # type: ignore[override]
        self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any], env: VecEnv
    ) -> dict[str, Any]:
        """rl_zoo3's, plus (``--algo moe``, training) the experts' tasks for the model, which
        rl_zoo3 builds (or loads) with these keyword arguments."""
        hyperparams = super()._preprocess_action_noise(hyperparams, saved_hyperparams, env)
        if self.algo == "moe" and not self.optimize_hyperparameters:
            hyperparams = {**hyperparams, "tasks": as_task_set(self.env_kwargs["tasks"])}
        return hyperparams

    def _check_keys(self, algo: type, hyperparams: dict[str, Any]) -> None:
        """Reject hyperparameters ``algo``'s constructor does not take, naming them (a
        constructor with ``**kwargs`` also takes its base class's)."""
        accepted: set[str] = set()
        for cls in algo.__mro__:
            if "__init__" not in vars(cls):
                continue
            params = inspect.signature(cls.__init__).parameters.values()
            accepted |= {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
            if not any(p.kind is p.VAR_KEYWORD for p in params):
                break
        accepted -= {"self", "env"}
        unknown = sorted(set(hyperparams) - accepted)
        if unknown:
            raise ConfigError(
                f"unknown hyperparameter(s) {unknown} for {self.algo} on {self.env_name} "
                f"(config: {self.config or 'default'}); {algo.__name__} accepts "
                f"{sorted(accepted)}"
            )

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: Any) -> BaseAlgorithm:
        model = super()._load_pretrained_agent(hyperparams, env)
        # rl_zoo3 looks for replay_buffer.pkl; a checkpoint's buffer is named after its steps.
        match = re.search(r"rl_model_(\d+)_steps\.zip$", self.trained_agent)
        if match:
            folder = os.path.dirname(self.trained_agent)
            buffer = os.path.join(folder, f"rl_model_replay_buffer_{match.group(1)}_steps.pkl")
            if os.path.exists(buffer):
                print(f"Loading replay buffer {buffer}")
                model.load_replay_buffer(buffer)
        return model

    def create_callbacks(self) -> None:
        if self.save_freq <= 0 and not self.optimize_hyperparameters:
            self.save_freq = max(self.n_timesteps // 10, 1)
        save_freq, self.save_freq = self.save_freq, -1  # rl_zoo3 would add its own checkpoints
        super().create_callbacks()
        self.save_freq = save_freq
        resuming = self.resume_dir is not None
        if self.save_freq > 0:
            self.checkpoint = ReplayCheckpointCallback(
                max(self.save_freq // self.n_envs, 1), self.save_path
            )
            self.callbacks.append(self.checkpoint)
        self.callbacks.append(self.stop_on_signal)
        # Append to the monitor file of a resumed run instead of replacing it, from the
        # checkpoint's episodes on.
        self.monitor_kwargs = {"override_existing": not resuming, **self.monitor_kwargs}
        if resuming and self.trained_agent:
            for path in trim_monitors(self.trained_agent):
                print(f"Trimmed {path} back to the episodes of {self.trained_agent}")
        for callback in self.callbacks:
            if isinstance(callback, MultiTaskEvalCallback):
                # eval envs built like the training env: its env_kwargs and env_wrapper (the
                # MoE's experts always see ContextObservation, see create_envs)
                from reef_sb3.wrappers import ContextObservation

                wrap = ContextObservation if self.algo == "moe" else self.env_wrapper
                callback.use_training_env(self.env_name.gym_id, self.env_kwargs, wrap)
                evaluator = callback.evaluator
                if evaluator.writer.path is None:
                    evaluator.attach_results_file(
                        os.path.join(self.save_path, "results.npz"),
                        resume=resuming,
                        run_seed=self.seed,
                    )
                if callback.best_model_save_path is None:
                    callback.best_model_save_path = self.save_path
                if resuming:  # keep the run's evaluation points: none at the resume step
                    callback.eval_at_start = False
                    if evaluator.results.n_evals:
                        callback.best_mean_reward = float(max(evaluator.results.iqm("train")))

    def _save_config(self, saved_hyperparams: dict[str, Any]) -> None:
        if self.resume_dir is None:  # a resumed run keeps the config it was started with
            super()._save_config(saved_hyperparams)

    # -- training -------------------------------------------------------------------------
    def learn(self, model: Any) -> None:  # type: ignore[override]
        previous = {
            sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            if self.resume_dir is None:
                super().learn(model)
            else:
                self._learn_resumed(model)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _learn_resumed(self, model: BaseAlgorithm) -> None:
        """rl_zoo3's ``learn``, counting on from the checkpoint's timesteps to the run's
        original total (``reset_num_timesteps=False``; the zoo always resets)."""
        kwargs: dict[str, Any] = {"callback": self.callbacks, "reset_num_timesteps": False}
        if self.log_interval > -1:
            kwargs["log_interval"] = self.log_interval
        elif self.log_interval < -1:
            kwargs["log_interval"] = None
        try:
            model.learn(self.n_timesteps, **kwargs)
        finally:
            self.callbacks[0].on_training_end()
            assert model.env is not None
            model.env.close()

    def _on_signal(self, signum: int, frame: Any) -> None:
        print(f"Received {signal.Signals(signum).name}: saving a checkpoint and stopping")
        self.stop_on_signal.signal_received = signum

    # -- saving ---------------------------------------------------------------------------
    def save_trained_model(self, model: Any) -> None:  # type: ignore[override]
        signum = self.stop_on_signal.signal_received
        if signum is None:
            keep_buffer = self.save_replay_buffer
            # The MoE's final buffers (N experts' worth) are not kept, as before the batched
            # trainer: the final mixture supersedes its checkpoints' buffers.
            self.save_replay_buffer = keep_buffer and self.algo != "moe"
            try:
                super().save_trained_model(model)
            finally:
                self.save_replay_buffer = keep_buffer
            if keep_buffer and self.checkpoint is not None:
                self.checkpoint.drop_buffers()  # replay_buffer.pkl (or the mixture) supersedes
            interrupted = Path(self.save_path, INTERRUPTED_FILE)
            if interrupted.exists():  # a resumed run that has now finished
                interrupted.unlink()
        else:
            assert self.checkpoint is not None
            self.checkpoint.model = model
            print(f"Saved checkpoint {self.checkpoint.save_now()}")
        if signum is not None:
            state = {
                "num_timesteps": int(model.num_timesteps),
                "total_timesteps": int(self.n_timesteps),
                "signal": signal.Signals(signum).name,
            }
            if self.resume_dir is not None:
                state["resumed_from"] = str(self.trained_agent)
            Path(self.save_path, INTERRUPTED_FILE).write_text(json.dumps(state, indent=2) + "\n")

    @property
    def interrupted(self) -> int | None:
        """The signal number that stopped training, or None."""
        return self.stop_on_signal.signal_received


def finish_from_checkpoint(
    run_dir: str, checkpoint: str, env_name: str, replay_buffer: bool, normalize: bool
) -> None:
    """Give a run stopped after its last checkpoint (at the full budget) but before its final
    save the files of a finished run, from that checkpoint: the model as ``<env_name>.zip``,
    its replay buffer as ``replay_buffer.pkl`` if ``replay_buffer``, its VecNormalize
    statistics as ``<env_name>/vecnormalize.pkl`` if ``normalize`` (rl_zoo3's layout). The
    other buffers go, as at the end of a run, and ``interrupted.json`` goes."""
    stem = checkpoint[: -len("_steps.zip")]
    steps = stem.rsplit("_", 1)[1]
    buffer = os.path.join(run_dir, f"rl_model_replay_buffer_{steps}_steps.pkl")
    if replay_buffer and os.path.exists(buffer):
        os.replace(buffer, os.path.join(run_dir, "replay_buffer.pkl"))
    stats = os.path.join(run_dir, f"rl_model_vecnormalize_{steps}_steps.pkl")
    if normalize and os.path.exists(stats):
        shutil.copyfile(stats, os.path.join(run_dir, env_name, "vecnormalize.pkl"))
    ReplayCheckpointCallback(1, run_dir).drop_buffers()
    write_atomically(
        os.path.join(run_dir, f"{env_name}.zip"), lambda path: shutil.copyfile(checkpoint, path)
    )
    Path(run_dir, INTERRUPTED_FILE).unlink(missing_ok=True)


def checkpoint_problem(zip_path: str) -> str | None:
    """Why checkpoint ``zip_path`` cannot be resumed from, or None if it can: a file its
    manifest lists is missing or of another size (truncated: a crash or a full disk while an
    older version wrote it, or damage since). A checkpoint without a manifest (written before
    manifests) is taken as it is; a replay buffer marked superseded is not needed."""
    manifest = checkpoint_manifest(zip_path)
    if not os.path.exists(manifest):
        return None
    try:
        files = json.loads(Path(manifest).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        return f"unreadable manifest {manifest} ({error})"
    for name, size in files.items():
        path = os.path.join(os.path.dirname(zip_path), name)
        if size is None:
            continue
        if not os.path.exists(path):
            return f"{name} is missing"
        if os.path.getsize(path) != size:
            return f"{name} is truncated or damaged ({os.path.getsize(path)} of {size} bytes)"
    return None


def latest_checkpoint(run_dir: str | os.PathLike[str]) -> tuple[str, int]:
    """The newest complete ``rl_model_<steps>_steps.zip`` in ``run_dir`` and its step count;
    newer checkpoints with a missing or damaged file (:func:`checkpoint_problem`) are skipped
    with a message.

    :raises ConfigError: there is no complete checkpoint.
    """
    found = []
    for path in glob.glob(os.path.join(run_dir, "rl_model_*_steps.zip")):
        match = re.search(r"rl_model_(\d+)_steps\.zip$", path)
        if match:
            found.append((int(match.group(1)), path))
    if not found:
        raise ConfigError(f"no checkpoint rl_model_<steps>_steps.zip in {run_dir} to resume from")
    for steps, path in sorted(found, reverse=True):
        problem = checkpoint_problem(path)
        if problem is None:
            return path, steps
        print(f"Skipping checkpoint {path}: {problem}")
    raise ConfigError(f"no complete checkpoint in {run_dir} to resume from (see above)")
