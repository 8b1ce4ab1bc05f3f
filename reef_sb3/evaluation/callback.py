"""The multi-task evaluation as an SB3 callback: :class:`MultiTaskEvalCallback` runs a
:class:`~reef_sb3.evaluation.multitask.MultiTaskEvaluator` every ``eval_freq`` steps (logger
keys in :mod:`reef_sb3.evaluation.multitask`)."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EventCallback

from reef_sb3.evaluation.multitask import ENV_SETTINGS, MultiTaskEvaluator, wrapper_of

__all__ = ["MultiTaskEvalCallback"]


class MultiTaskEvalCallback(EventCallback):
    """Evaluate ``self.model`` on every train and test task during ``learn`` (cf. SB3's
    ``EvalCallback``, whose fixed ``eval/mean_reward`` key cannot tell tasks apart).

    Whenever ``num_timesteps`` passes a multiple of ``eval_freq`` (the model's step count: all
    envs together for an SB3 algorithm, steps per policy for a mixture-of-experts trainer; so a
    resumed run keeps the same evaluation points), and at the start of training if
    ``eval_at_start`` (step ``num_timesteps``, 0 for a fresh model), it runs
    :meth:`MultiTaskEvaluator.evaluate` with the model's logger (keys in the module docstring)
    and appends a row to the evaluator's results file. An evaluation at a step not after the
    file's last row (e.g. the start of a resumed run) is skipped. The model may be any
    algorithm-like object with ``num_timesteps``, ``logger``, ``save`` and SB3's ``predict``.

    The eval envs should be built like the training env; :meth:`use_training_env` makes them so
    (``reef-train`` calls it with the run's ``env_kwargs`` and ``env_wrapper``).

    :param evaluator: the evaluator; or None and give its arguments as ``evaluator_kwargs``
        (e.g. from an rl_zoo3 YAML ``callback:`` entry).
    :param eval_freq: evaluate every ``eval_freq`` steps of the model (<= 0: never, except at
        start).
    :param eval_at_start: also evaluate in ``_on_training_start``.
    :param best_model_save_path: folder to save ``best_model.zip`` in whenever the train IQM
        return improves.
    :param callback_on_new_best: called when the train IQM improves (``best_mean_reward`` is
        the best train IQM, so SB3's ``StopTrainingOnRewardThreshold`` works).
    :param callback_after_eval: called after every evaluation (e.g.
        ``StopTrainingOnNoModelImprovement``).
    :param verbose: 1 prints a summary line per evaluation.
    :param evaluator_kwargs: :class:`MultiTaskEvaluator` arguments when ``evaluator`` is None.
    """

    def __init__(
        self,
        evaluator: MultiTaskEvaluator | None = None,
        eval_freq: int = 10_000,
        eval_at_start: bool = True,
        best_model_save_path: str | os.PathLike[str] | None = None,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        verbose: int = 1,
        **evaluator_kwargs: Any,
    ) -> None:
        super().__init__(callback_after_eval, verbose=verbose)
        if evaluator is None:
            evaluator = MultiTaskEvaluator(**evaluator_kwargs)
            self._given_env_settings = frozenset(ENV_SETTINGS) & set(evaluator_kwargs)
        elif evaluator_kwargs:
            raise TypeError(
                f"give either an evaluator or its arguments, not both: {sorted(evaluator_kwargs)}"
            )
        else:
            self._given_env_settings = frozenset(ENV_SETTINGS)
        if isinstance(eval_freq, bool) or not (int(eval_freq) == eval_freq and eval_freq > 0):
            raise ValueError(f"eval_freq must be a positive number of steps, got {eval_freq!r}")
        self.evaluator = evaluator
        self.eval_freq = int(eval_freq)
        self.eval_at_start = bool(eval_at_start)
        self.best_model_save_path = best_model_save_path
        self.callback_on_new_best = callback_on_new_best
        if callback_on_new_best is not None:
            callback_on_new_best.parent = self
        self.best_mean_reward = -np.inf
        self.last_mean_reward = -np.inf
        self.last_result: dict[str, Any] | None = None
        self._last_timesteps = 0

    def use_training_env(
        self,
        env_id: str,
        env_kwargs: Mapping[str, Any] | None,
        env_wrapper: Callable[[gym.Env], gym.Env] | None,
    ) -> None:
        """Evaluate on envs built like the training env: ``env_kwargs`` less ``tasks`` and
        ``context``, and the wrapper that ``env_wrapper`` applies (read by :func:`wrapper_of`;
        e.g. rl_zoo3's ``ExperimentManager.env_kwargs`` and ``.env_wrapper``).

        Evaluator settings the user gave (``env_kwargs``, ``wrapper``, ``wrapper_kwargs`` in the
        callback's arguments; all three for an ``evaluator`` passed in) must agree with the
        training env's (see :meth:`MultiTaskEvaluator.use_training_env`).

        :raises ValueError: ``env_id`` is not the evaluator's, or a given setting disagrees.
        """
        if str(env_id) != self.evaluator.env_id:
            raise ValueError(
                f"MultiTaskEvalCallback evaluates {self.evaluator.env_id} but the training env "
                f"is {env_id}: its settings cannot be carried over"
            )
        wrapper, wrapper_kwargs = wrapper_of(env_id, env_kwargs, env_wrapper)
        self.evaluator.use_training_env(
            env_kwargs, wrapper, wrapper_kwargs, given=self._given_env_settings
        )

    def _init_callback(self) -> None:
        vec_normalize = getattr(self.model, "get_vec_normalize_env", None)
        if callable(vec_normalize) and vec_normalize() is not None:
            raise ValueError(
                "MultiTaskEvalCallback does not support VecNormalize yet: its eval envs would "
                "see unnormalised observations"
            )
        if self.best_model_save_path is not None:
            os.makedirs(self.best_model_save_path, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)
        self._last_timesteps = int(self.model.num_timesteps)

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._last_timesteps = int(self.num_timesteps)
        if self.eval_at_start:
            self._evaluate()

    def _on_step(self) -> bool:
        steps, previous = int(self.num_timesteps), self._last_timesteps
        self._last_timesteps = steps
        if self.eval_freq > 0 and steps // self.eval_freq > previous // self.eval_freq:
            return self._evaluate()
        return True

    def _evaluate(self) -> bool:
        last = self.evaluator.last_timestep
        if last is not None and self.num_timesteps <= last:
            if self.verbose >= 1:
                print(f"Skipping evaluation at {self.num_timesteps}: results already hold {last}")
            return True
        verbose = self.evaluator.verbose
        self.evaluator.verbose = max(verbose, self.verbose)
        try:
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
            result = self.evaluator.evaluate(self.model, self.num_timesteps, logger=self.logger)
        finally:
            self.evaluator.verbose = verbose
        self.last_result = result
        self.last_mean_reward = result["train"]["iqm_return"]

        continue_training = True
        if self.last_mean_reward > self.best_mean_reward:
            self.best_mean_reward = self.last_mean_reward
            if self.verbose >= 1:
                print(f"New best train IQM return: {self.best_mean_reward:.2f}")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training
