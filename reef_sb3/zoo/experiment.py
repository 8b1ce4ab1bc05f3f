"""rl_zoo3's ``ExperimentManager`` with what reef-sb3 runs need on top.

* periodic checkpoints always (10 per run unless ``--save-freq`` says otherwise), with the
  replay buffer; only the newest replay buffer is kept on disk;
* SIGINT and SIGTERM stop training at the next step and save a checkpoint
  (``rl_model_<steps>_steps.zip`` and its replay buffer) and ``interrupted.json``; a resumed run
  continues in the same folder, to the same total timesteps, and overwrites nothing;
* the multi-task evaluation callback of the config writes ``results.npz`` and
  ``best_model.zip`` into the run folder;
* hyperparameter keys the algorithm does not accept are rejected with one message;
* ``--algo moe`` trains a mixture of experts (:func:`reef_sb3.moe.train_experts`): rl_zoo3
  reads and saves its config and lays out its run folder; this class trains and saves it;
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

from reef_sb3.evaluation import MultiTaskEvalCallback
from reef_sb3.moe import MixtureOfExperts, resolve_algo, train_experts
from reef_sb3.zoo.algos import ALGOS
from reef_sb3.zoo.tuning import TuningMixin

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


class ReplayCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` with the replay buffer. Each buffer file is as large as
    the buffer, so of the buffers this callback writes only the newest is kept (model
    checkpoints are all kept, and so are files from before a resume)."""

    def __init__(self, save_freq: int, save_path: str) -> None:
        super().__init__(
            save_freq,
            save_path,
            name_prefix="rl_model",
            save_replay_buffer=True,
            save_vecnormalize=True,
            verbose=1,
        )
        self._buffers: list[str] = []

    def save_now(self) -> str:
        """Save model, replay buffer and VecNormalize now; return the model path."""
        path = self._checkpoint_path(extension="zip")
        self.model.save(path)
        if getattr(self.model, "replay_buffer", None) is not None:
            buffer = self._checkpoint_path("replay_buffer_", "pkl")
            self.model.save_replay_buffer(buffer)
            for old in self._buffers:
                if old != buffer and os.path.exists(old):
                    os.remove(old)
            self._buffers = [buffer]
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            vec_normalize.save(self._checkpoint_path("vecnormalize_", "pkl"))
        if self.verbose >= 1:
            print(f"Saving checkpoint to {path}")
        return path

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_now()
        return True

    def drop_buffers(self) -> None:
        """Delete the replay buffers this callback wrote (once a newer one is saved)."""
        for old in self._buffers:
            if os.path.exists(old):
                os.remove(old)
        self._buffers = []


@dataclass
class MoERun:
    """What ``setup_experiment`` returns for ``--algo moe``: the mixture to train, as
    ``train_experts`` arguments; ``rl_zoo3.train`` then calls ``learn`` and
    ``save_trained_model`` with it as it would with a model."""

    expert_algo: type[BaseAlgorithm]
    tasks: Any
    hyperparams: dict[str, Any]
    env_kwargs: dict[str, Any]
    chunk_steps: int
    resume_path: str | None = None
    moe: MixtureOfExperts | None = None
    steps_per_policy: int = 0
    callbacks: list[BaseCallback] = field(default_factory=list)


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
    def setup_experiment(self) -> tuple[Any, dict[str, Any]] | None:
        if self.algo != "moe" or self.optimize_hyperparameters:
            return super().setup_experiment()
        unprocessed, saved_hyperparams = self.read_hyperparameters()
        hyperparams, _, self.callbacks, _ = self._preprocess_hyperparams(unprocessed)
        env_kwargs = dict(self.env_kwargs)
        if "tasks" not in env_kwargs:
            raise ConfigError(
                f"--algo moe needs env_kwargs.tasks (the experts' task set) for {self.env_name}"
            )
        tasks = env_kwargs.pop("tasks")
        expert_algo = resolve_algo(hyperparams.pop("expert_algo", "ddqn"))
        chunk_steps = int(hyperparams.pop("chunk_steps", 10_000))
        self._check_keys(expert_algo, hyperparams)
        self.create_log_folder()
        self.create_callbacks()
        self._save_config(saved_hyperparams)
        run = MoERun(expert_algo, tasks, hyperparams, env_kwargs, chunk_steps)
        if self.continue_training:  # -i / --resume: a mixture checkpoint
            run.resume_path = self.trained_agent
        run.callbacks = self.callbacks
        return run, saved_hyperparams

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]):  # type: ignore[override]
        processed = super()._preprocess_hyperparams(hyperparams)
        if self.algo != "moe":
            self._check_keys(ALGOS[self.algo], processed[0])
        return processed

    def _check_keys(self, algo: type, hyperparams: dict[str, Any]) -> None:
        """Reject hyperparameters ``algo``'s constructor does not take, naming them."""
        accepted = set(inspect.signature(algo.__init__).parameters) - {"self", "env"}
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
        if self.save_freq > 0 and self.algo != "moe":
            self.checkpoint = ReplayCheckpointCallback(
                max(self.save_freq // self.n_envs, 1), self.save_path
            )
            self.callbacks.append(self.checkpoint)
        self.callbacks.append(self.stop_on_signal)
        # Append to the monitor file of a resumed run instead of replacing it.
        self.monitor_kwargs = {"override_existing": not resuming, **self.monitor_kwargs}
        for callback in self.callbacks:
            if isinstance(callback, MultiTaskEvalCallback):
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
            if isinstance(model, MoERun):
                self._learn_moe(model)
            elif self.resume_dir is None:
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

    def _learn_moe(self, run: MoERun) -> None:
        """Train the mixture in lock-step chunks; after each chunk evaluate it, save a
        checkpoint (``rl_model_<steps>_steps.zip``, the mixture artefact, and the experts'
        newest replay buffers in ``rl_model_replay_buffers_<steps>_steps/``), and stop there
        if a signal came."""
        logger = None
        if self.tensorboard_log:
            logger = configure(
                os.path.join(self.tensorboard_log, f"MoE_{os.path.basename(self.save_path)}"),
                ["tensorboard"],
            )
        evaluators = [c.evaluator for c in run.callbacks if isinstance(c, MultiTaskEvalCallback)]
        resume_from, budget = None, self.n_timesteps
        if run.resume_path is not None:
            resume_from = MixtureOfExperts.load(run.resume_path)
            buffers = _moe_buffer_folder(run.resume_path)
            for i, expert in enumerate(resume_from.experts):
                buffer = os.path.join(buffers, f"expert_{i:02d}.pkl")
                if os.path.exists(buffer):
                    expert.load_replay_buffer(buffer)
            budget = resume_from.steps_per_policy + self.n_timesteps
        written: list[str] = []

        def on_chunk(moe: MixtureOfExperts, steps_per_policy: int) -> None:
            run.moe, run.steps_per_policy = moe, steps_per_policy
            for evaluator in evaluators:
                evaluator.evaluate(moe, steps_per_policy, logger=logger)
            if steps_per_policy > 0:  # not the untrained mixture
                written.append(self._save_moe_checkpoint(moe, steps_per_policy, written))
            if self.stop_on_signal.signal_received is not None:
                raise KeyboardInterrupt

        hyperparams = {"policy": "MlpPolicy", **run.hyperparams}
        try:
            run.moe = train_experts(
                run.expert_algo,
                self.env_name.gym_id,
                run.tasks,
                steps_per_expert=budget,
                hyperparams=hyperparams,
                env_kwargs=run.env_kwargs,
                chunk_steps=run.chunk_steps,
                seed=self.seed,
                on_chunk=on_chunk,
                tensorboard_log=self.tensorboard_log or None,
                verbose=self.verbose,
                resume_from=resume_from,
                eval_at_start=bool(evaluators),
            )
            run.steps_per_policy = run.moe.steps_per_policy
            for folder in written:  # the final model supersedes the checkpoints' buffers
                shutil.rmtree(folder, ignore_errors=True)
        except KeyboardInterrupt:
            self.stop_on_signal.signal_received = self.stop_on_signal.signal_received or 2
        finally:
            if logger is not None:
                logger.close()

    def _save_moe_checkpoint(
        self, moe: MixtureOfExperts, steps: int, previous: list[str]
    ) -> str:
        """Save the mixture and its experts' replay buffers; drop this run's older buffers.
        Return the buffer folder."""
        path = os.path.join(self.save_path, f"rl_model_{steps}_steps.zip")
        moe.save(path, overwrite=False)
        folder = _moe_buffer_folder(path)
        os.makedirs(folder, exist_ok=True)
        for i, expert in enumerate(moe.experts):
            if getattr(expert, "replay_buffer", None) is not None:
                expert.save_replay_buffer(os.path.join(folder, f"expert_{i:02d}.pkl"))
        for old in previous:
            shutil.rmtree(old, ignore_errors=True)
        previous.clear()
        print(f"Saved mixture checkpoint {path}")
        return folder

    # -- saving ---------------------------------------------------------------------------
    def save_trained_model(self, model: Any) -> None:  # type: ignore[override]
        signum = self.stop_on_signal.signal_received
        if isinstance(model, MoERun):
            if model.moe is None:
                return
            if signum is None:  # else the chunk's checkpoint is the newest state
                path = model.moe.save(os.path.join(self.save_path, f"{self.env_name}.zip"))
                print(f"Saved the mixture of experts to {path}")
        elif signum is None:
            super().save_trained_model(model)
            if self.save_replay_buffer and self.checkpoint is not None:
                self.checkpoint.drop_buffers()  # replay_buffer.pkl supersedes them
        else:
            assert self.checkpoint is not None
            self.checkpoint.model = model
            print(f"Saved checkpoint {self.checkpoint.save_now()}")
        if signum is not None:
            steps = model.steps_per_policy if isinstance(model, MoERun) else model.num_timesteps
            state = {
                "num_timesteps": int(steps),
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


def _moe_buffer_folder(checkpoint: str) -> str:
    """``rl_model_<k>_steps.zip`` -> ``rl_model_replay_buffers_<k>_steps/`` beside it."""
    return re.sub(r"rl_model_(\d+)_steps\.zip$", r"rl_model_replay_buffers_\1_steps", checkpoint)


def latest_checkpoint(run_dir: str | os.PathLike[str]) -> tuple[str, int]:
    """The newest ``rl_model_<steps>_steps.zip`` in ``run_dir`` and its step count.

    :raises ConfigError: there is none.
    """
    found = []
    for path in glob.glob(os.path.join(run_dir, "rl_model_*_steps.zip")):
        match = re.search(r"rl_model_(\d+)_steps\.zip$", path)
        if match:
            found.append((int(match.group(1)), path))
    if not found:
        raise ConfigError(f"no checkpoint rl_model_<steps>_steps.zip in {run_dir} to resume from")
    steps, path = max(found)
    return path, steps
