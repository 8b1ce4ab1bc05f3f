"""Optuna studies for cDDQN (``--algo ddqn``) and the mixture of experts (``--algo moe``).

``reef-train --algo ddqn|moe --env ENV -optimize --n-trials N`` tunes with rl_zoo3's flags
(``-optimize``, ``--n-trials``, ``--max-total-trials``, ``--n-jobs``, ``--sampler``,
``--pruner``, ``--n-startup-trials``, ``--n-evaluations``, ``--storage``, ``--study-name``,
``--no-optim-plots``); ``-n`` sets the budget of each trial (per expert for the MoE).

**Search space** (:mod:`reef_sb3.zoo.search_space`, registered as
``HYPERPARAMS_SAMPLER["ddqn"]`` and ``["moe"]``, the same for both: for the MoE it is the
experts' shared hyperparameters; ``HYPERPARAMS_CONVERTER`` maps a trial's params back to
hyperparameters, as rl_zoo3's ``--trial-id`` needs):

=========================  ==========================================================
``learning_rate``          log-uniform 1e-5 .. 3e-3
``batch_size``             32, 64, 128, 256
``buffer_size``            1e4, 5e4, 1e5, 5e5, 1e6 (a trial caps it at its budget: a
                           larger buffer never fills, so it trains the same)
``target_update_interval`` log-int 100 .. 10000
``train_freq``             1, 2, 4, 8
``exploration_fraction``   uniform 0.05 .. 0.5
``exploration_final_eps``  uniform 0.01 .. 0.2
``net_width``              32, 64, 128, 256: ``policy_kwargs.net_arch = [w, w]`` (merged
                           over the config's other ``policy_kwargs``)
``gamma``                  0.98, 0.99, 0.995
``n_steps``                1, 3, 5 (n-step returns)
``reward_scale``           0.001, 0.01, 0.1, 1 (``DDQN``'s factor of the stored rewards)
=========================  ==========================================================

Every other key comes from the config (``-conf``) as in a normal run.
A study's first trial is the config's own hyperparameters (the untuned baseline, user attr
``source: config``; see :meth:`TuningMixin._enqueue_config`).

**Objective**: the IQM return over the *training* tasks of the multi-task evaluation (the
task sets of the config's ``MultiTaskEvalCallback``, else ``env_kwargs.tasks`` and the
matching ``.../test`` set; ``--eval-episodes`` episodes per task; eval envs built like the
training env, with its ``env_kwargs`` and wrapper), at the last of
``--n-evaluations`` evaluation points (every ``n_timesteps / n_evaluations`` steps; for the MoE
after each lock-step chunk of that size). Each point is reported to Optuna (step = evaluation
index 1..n) and the trial is pruned there if the pruner says so (``--pruner median|halving``).
The test-task IQM is stored as the trial user attribute ``test_iqm`` (``train_iqm`` too), never
optimised, so the test tasks stay unseen while tuning.

**Storage**: ``--storage`` takes any Optuna RDB URL or a ``.log`` journal file path; default
``sqlite:///<log-folder>/<algo>/<env>_optuna.db``. ``--study-name`` default ``<algo>_<env>``.
Re-running the same command continues the study (``load_if_exists``). The study records
``algo`` and ``env`` as user attributes; a study of another algo/env is refused. ``--seed``
seeds the sampler of a new study; a process that opens a study holding trials reseeds its
sampler at random (Optuna's ``reseed_rng``), so that processes given one ``--seed`` do not
sample the same parameters. SQLite serves several processes on one machine, with one flaw: it
has no ``SELECT ... FOR UPDATE``, so two processes (or ``--n-jobs`` threads) may take the same
queued trial (the config's, a retry) at once (Optuna's FAQ); it is recorded once, and the
slower one stops with an error. Processes on several machines need a database server
(``--storage postgresql://...`` or ``mysql://...``; SQLite's file locks are not reliable on
network file systems), which has neither problem.

**Several processes** share a study through its storage and nothing else: Optuna's
``Study.optimize`` runs the trials (``--n-jobs`` threads in a process; a trial's user attr
``worker`` is the ``host:pid`` that ran it). Without ``--max-total-trials`` each process runs
``--n-trials`` trials (all its threads together). With it,
:class:`~optuna.study.MaxTrialsCallback` stops a process once the study holds that many
*finished* (complete or pruned) trials, and a process that finds them there runs none. The count
is checked after each trial, not under a lock, so the trials started before it was reached run
to their end: with ``P`` processes of ``J`` threads running when the ``T``-th trial finishes,
the study ends with at most ``T + P * J - 1`` finished trials for ``--max-total-trials T``
(exactly ``T`` with one process and one thread).

**Killed processes**: with an RDB storage every running trial records a heartbeat every
``REEF_OPTUNA_HEARTBEAT`` seconds (env var, a whole number, default 10). A trial whose
heartbeat is older than 3 intervals (its process was killed or lost) is marked FAIL when a
process next starts a trial, and :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback`
queues its parameters again (system attrs ``failed_trial`` and ``retry_history``, up to
:data:`MAX_RETRY` times); a queued trial runs before any new sample, so a killed study re-run
with the same command reaches its total without losing the killed trial. A study that reaches
``--max-total-trials`` before a retry runs leaves it queued (WAITING). A live process whose
heartbeat was held up past the grace period finds its trial failed and stops with an error. A
journal (``.log``) storage has no heartbeat: a killed trial stays RUNNING there, not retried.

**Signals**: SIGINT and SIGTERM stop the study: its running trials stop (those of the other
``--n-jobs`` threads at their next env step, or the MoE's at its next chunk), are marked FAIL
and are queued again as above; the report is written and ``reef-train`` exits 0.

**Report** (in ``<log-folder>/<algo>/<study-name>/``): ``best.yml``, the best trial's
hyperparameters merged over the config's entry, keyed by env id (``reef-train -conf best.yml``
trains with it); ``top_trials.md`` (also printed); ``trials.csv`` (Optuna's
``trials_dataframe``); ``param_importances.md``; ``optimization_history.png`` and
``param_importances.png`` when plotly+kaleido or matplotlib is installed (else a message says
the plots were skipped).
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import re
import signal
import socket
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import sqlalchemy.exc
import yaml
from optuna.exceptions import ExperimentalWarning
from optuna.storages import RetryHeartbeatStaleTrialCallback
from optuna.study import MaxTrialsCallback
from optuna.trial import TrialState
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import get_callback_list
from stable_baselines3.common.callbacks import BaseCallback

from reef_sb3.evaluation import MultiTaskEvalCallback, MultiTaskEvaluator
from reef_sb3.evaluation.multitask import wrapper_of
from reef_sb3.tasks import as_task_set, test_set_for
from reef_sb3.wrappers import ContextObservation
from reef_sb3.zoo.algos import ALGOS
from reef_sb3.zoo.search_space import config_params

HEARTBEAT_ENV = "REEF_OPTUNA_HEARTBEAT"
"""Env var: whole seconds between the heartbeats of a running trial (stale after 3)."""
MAX_RETRY = 3
"""How often the parameters of a killed or interrupted trial are queued again."""
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)
"""The trial states that ``--max-total-trials`` counts."""
OPEN_ATTEMPTS = 3
"""Tries at opening an RDB storage: processes creating its tables at once may collide."""


def _config_error(message: str) -> Exception:
    from reef_sb3.zoo.manager import ConfigError  # lazy: manager.py imports this module

    return ConfigError(message)


# -- evaluation during a trial --------------------------------------------------------------
class _TrialEvaluation:
    """Evaluates at the trial's points, reports the train IQM, stores the test IQM."""

    def __init__(self, trial: optuna.Trial, evaluator: MultiTaskEvaluator, points: list[int]):
        self.trial, self.evaluator, self.points = trial, evaluator, points
        self.n_done = 0
        self.pruned = False
        self.value = -math.inf

    def evaluate(self, policy: Any, timesteps: int) -> bool:
        """Evaluate; return False when the trial should be pruned."""
        result = self.evaluator.evaluate(policy, int(timesteps))
        self.n_done += 1
        self.value = float(result["train"]["iqm_return"])
        self.trial.set_user_attr("train_iqm", self.value)
        self.trial.set_user_attr("timesteps", int(timesteps))
        if "test" in result:
            self.trial.set_user_attr("test_iqm", float(result["test"]["iqm_return"]))
        self.trial.report(self.value, self.n_done)
        if self.trial.should_prune():
            self.pruned = True
        return not self.pruned


class _TrialCallback(BaseCallback):
    """Evaluates at the trial's points; raises ``KeyboardInterrupt`` once ``stop`` is set."""

    def __init__(self, evaluation: _TrialEvaluation, stop: threading.Event) -> None:
        super().__init__()
        self.evaluation, self.stop = evaluation, stop

    def _on_step(self) -> bool:
        if self.stop.is_set():
            raise KeyboardInterrupt
        e = self.evaluation
        if e.n_done < len(e.points) and self.num_timesteps >= e.points[e.n_done]:
            return e.evaluate(self.model, self.num_timesteps)
        return True


def _plain(value: Any) -> Any:
    """YAML-safe copy: dicts, lists and numpy scalars to plain Python."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def merge_policy_kwargs(base: Any, net_arch: list[int]) -> Any:
    """The config's ``policy_kwargs`` (a dict or an rl_zoo3 ``"dict(...)"`` string) with
    ``net_arch`` replaced."""
    if base is None:
        return f"dict(net_arch={net_arch!r})"
    if isinstance(base, dict):
        return {**base, "net_arch": list(net_arch)}
    text = str(base)
    if re.search(r"net_arch\s*=", text):
        return re.sub(r"net_arch\s*=\s*\[[^\]]*\]", f"net_arch={net_arch!r}", text, count=1)
    inner = text.strip()[len("dict(") : -1].strip()
    return f"dict(net_arch={net_arch!r}{', ' + inner if inner else ''})"


def best_config(base: dict[str, Any], hyperparams: dict[str, Any]) -> dict[str, Any]:
    """``base`` (a config entry) with the tuned ``hyperparams`` merged over it."""
    config = _plain(copy.deepcopy(dict(base)))
    for key, value in _plain(hyperparams).items():
        if key == "policy_kwargs":
            config[key] = merge_policy_kwargs(config.get(key), value["net_arch"])
        else:
            config[key] = value
    return config


def top_trials_markdown(study: optuna.Study, n: int = 10) -> str:
    """A Markdown table of the ``n`` best complete trials (train IQM, test IQM, params)."""
    trials = sorted(
        (t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE),
        key=lambda t: -(t.value if t.value is not None else -math.inf),
    )[:n]
    names = sorted({k for t in trials for k in t.params})
    header = ["rank", "trial", "train IQM", "test IQM", *names]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def fmt(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    for rank, t in enumerate(trials, 1):
        row = [rank, t.number, t.value, t.user_attrs.get("test_iqm", "")]
        row += [t.params.get(k, "") for k in names]
        lines.append("| " + " | ".join(fmt(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


# -- the mixin ------------------------------------------------------------------------------
class TuningMixin:
    """``ExperimentManager`` methods for Optuna studies of ``ddqn`` and ``moe`` (module
    docstring). Use as ``class ReefExperimentManager(TuningMixin, ExperimentManager)``."""

    # -- rl_zoo3 hooks --------------------------------------------------------------------
    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved = super().read_hyperparameters()  # type: ignore[misc]
        self._tuning_base = copy.deepcopy(dict(saved))
        return hyperparams, saved

    def _create_sampler(self, sampler_method: str) -> optuna.samplers.BaseSampler:
        if sampler_method not in ("random", "tpe", "auto"):
            raise _config_error(f"unknown --sampler {sampler_method!r}: random, tpe or auto")
        try:
            return super()._create_sampler(sampler_method)  # type: ignore[misc]
        except ImportError as error:
            raise _config_error(
                f"--sampler {sampler_method} needs a package that is not installed ({error})"
            ) from error

    def _create_pruner(self, pruner_method: str) -> optuna.pruners.BasePruner:
        if pruner_method not in ("halving", "median", "none"):
            raise _config_error(f"unknown --pruner {pruner_method!r}: halving, median or none")
        return super()._create_pruner(pruner_method)  # type: ignore[misc]

    # -- storage --------------------------------------------------------------------------
    @property
    def tuning_study_name(self) -> str:
        return self.study_name or f"{self.algo}_{self.env_name}"  # type: ignore[attr-defined]

    def _open_storage(self) -> optuna.storages.BaseStorage:
        """The study's storage (module docstring): a journal file, or an RDB storage that
        records heartbeats and queues stale trials again (:meth:`_rdb_storage`)."""
        folder = Path(self.log_folder, self.algo)  # type: ignore[attr-defined]
        folder.mkdir(parents=True, exist_ok=True)
        url = self.storage or f"sqlite:///{folder / f'{self.env_name}_optuna.db'}"  # type: ignore[attr-defined]
        self._storage_url = url
        try:
            heartbeat = int(os.environ.get(HEARTBEAT_ENV, "10"))
        except ValueError:
            heartbeat = 0
        if heartbeat < 1:
            raise _config_error(f"{HEARTBEAT_ENV} must be a whole number of seconds, at least 1")
        try:
            if url.endswith(".log"):
                Path(url).parent.mkdir(parents=True, exist_ok=True)
                return optuna.storages.JournalStorage(
                    optuna.storages.journal.JournalFileBackend(url)
                )
            return self._rdb_storage(url, heartbeat)
        except Exception as error:
            message = str(error).strip().splitlines()[0] if str(error).strip() else ""
            raise _config_error(
                f"cannot open Optuna storage {url!r}: {type(error).__name__}: {message}"
            ) from error

    def _rdb_storage(self, url: str, heartbeat: int) -> optuna.storages.RDBStorage:
        """``RDBStorage(url)`` with heartbeats every ``heartbeat`` s, stale after 3 of them,
        then queued again by ``self._retry``; tried :data:`OPEN_ATTEMPTS` times, since
        processes that create its tables at the same moment collide (a table that exists
        already, a duplicate row)."""
        engine = {"connect_args": {"timeout": 60}} if url.startswith("sqlite:") else {}

        def storage() -> optuna.storages.RDBStorage:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ExperimentalWarning)
                return optuna.storages.RDBStorage(
                    url,
                    engine_kwargs=engine,
                    heartbeat_interval=heartbeat,
                    grace_period=3 * heartbeat,
                    heartbeat_stale_trial_callback=self._retry,
                )

        for attempt in range(1, OPEN_ATTEMPTS):
            try:
                return storage()
            except (sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError):
                time.sleep(0.5 * attempt)
        return storage()

    def _open_study(self) -> optuna.Study:
        """Create or load the study, check its algo/env and queue the config's trial."""
        name = self.tuning_study_name
        study = optuna.create_study(
            storage=self._open_storage(),
            study_name=name,
            sampler=self._create_sampler(self.sampler),  # type: ignore[attr-defined]
            pruner=self._create_pruner(self.pruner),  # type: ignore[attr-defined]
            load_if_exists=True,
            direction="maximize",
        )
        env = self.env_name.gym_id  # type: ignore[attr-defined]
        attrs = study.user_attrs
        if "algo" in attrs or "env" in attrs:
            if (attrs.get("algo"), attrs.get("env")) != (self.algo, env):  # type: ignore[attr-defined]
                raise _config_error(
                    f"study {name!r} in {self._storage_url} belongs to --algo "
                    f"{attrs.get('algo')} --env {attrs.get('env')}, not --algo "
                    f"{self.algo} --env {env}; pick another --study-name"  # type: ignore[attr-defined]
                )
        else:
            import sys

            study.set_user_attr("algo", self.algo)  # type: ignore[attr-defined]
            study.set_user_attr("env", env)
            study.set_user_attr("command", " ".join(sys.orig_argv))
        if study.trials:  # other processes or earlier runs: --seed must not replay their samples
            study.sampler.reseed_rng()
        self._enqueue_config(study)
        return study

    def _enqueue_config(self, study: optuna.Study) -> None:
        """Queue the config's own hyperparameters (:func:`config_params`) as a trial (user
        attr ``source: config``), so that the study holds the untuned baseline and never ends
        below it; not when the study holds one already, waiting, running or finished (a
        failed one is queued again by its retry, or, failed by an error, is replaced here).
        The look and the enqueue are two storage calls (as in Optuna's ``skip_if_exists``):
        two processes opening such a study in the same instant may both queue it."""
        live = (TrialState.WAITING, TrialState.RUNNING, *FINISHED)
        trials = study.get_trials(deepcopy=False, states=live)
        if any(t.user_attrs.get("source") == "config" for t in trials):
            return
        params = config_params(self._hyperparams, int(self.n_timesteps))  # type: ignore[attr-defined]
        study.enqueue_trial(params, user_attrs={"source": "config"})

    # -- objective ------------------------------------------------------------------------
    def _trial_evaluator(self, callbacks: list[BaseCallback]) -> MultiTaskEvaluator:
        """A trial's evaluator: the task sets of the config's ``MultiTaskEvalCallback`` (else
        ``env_kwargs.tasks`` and its ``.../test`` set), ``--eval-episodes`` episodes per
        task, on eval envs built like the training env (its ``env_kwargs`` and wrapper)."""
        env_id = self.env_name.gym_id  # type: ignore[attr-defined]
        env_kwargs = dict(self.env_kwargs or {})  # type: ignore[attr-defined]
        given = [c.evaluator for c in callbacks if isinstance(c, MultiTaskEvalCallback)]
        if given:
            train, test = given[0].task_sets["train"], given[0].task_sets.get("test")
        elif "tasks" in env_kwargs:
            train = as_task_set(env_kwargs["tasks"], "train", "env_kwargs.tasks")
            test = test_set_for(train, env_kwargs["tasks"])
        else:
            raise _config_error(
                f"-optimize needs a MultiTaskEvalCallback in the config or env_kwargs.tasks "
                f"for {self.env_name}"  # type: ignore[attr-defined]
            )
        # the MoE's experts always see ContextObservation (ReefExperimentManager.create_envs)
        wrap = ContextObservation if self.algo == "moe" else self.env_wrapper  # type: ignore[attr-defined]
        wrapper, wrapper_kwargs = wrapper_of(env_id, env_kwargs, wrap)
        for key in ("tasks", "context"):
            env_kwargs.pop(key, None)
        return MultiTaskEvaluator(
            env_id,
            train,
            test,
            n_eval_episodes=self.n_eval_episodes,  # type: ignore[attr-defined]
            env_kwargs=env_kwargs,
            wrapper=wrapper,
            wrapper_kwargs=wrapper_kwargs,
            method=self.algo,  # type: ignore[attr-defined]
        )

    def objective(self, trial: optuna.Trial) -> float:
        """Train with the trial's hyperparameters; return the last train IQM (module
        docstring). The trial's user attr ``worker`` is ``host:pid`` of this process."""
        algo, n_timesteps = self.algo, int(self.n_timesteps)  # type: ignore[attr-defined]
        kwargs = copy.deepcopy(self._hyperparams)  # type: ignore[attr-defined]
        sampled = HYPERPARAMS_SAMPLER[algo](trial, getattr(self, "n_actions", 0), self.n_envs, {})  # type: ignore[attr-defined]
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
        policy_kwargs.update(sampled.pop("policy_kwargs", {}))
        kwargs.update(sampled, policy_kwargs=policy_kwargs)
        # A buffer larger than the budget never fills: cap it (same training, less memory).
        kwargs["buffer_size"] = int(min(kwargs.get("buffer_size", 1_000_000), n_timesteps))
        callbacks = get_callback_list({"callback": self.specified_callbacks})  # type: ignore[attr-defined]
        evaluator = self._trial_evaluator(callbacks)
        callbacks = [c for c in callbacks if not isinstance(c, MultiTaskEvalCallback)]
        n_evals = max(int(self.n_evaluations or 1), 1)  # type: ignore[attr-defined]
        points = [max(round(n_timesteps * k / n_evals), 1) for k in range(1, n_evals + 1)]
        evaluation = _TrialEvaluation(trial, evaluator, points)
        try:
            if algo == "moe":
                self._objective_moe(trial, kwargs, evaluation, n_timesteps, n_evals)
            else:
                self._objective_model(kwargs, callbacks, evaluation, n_timesteps)
        except (AssertionError, ValueError) as error:  # e.g. NaNs: prune, as rl_zoo3 does
            print(f"Trial {trial.number} failed with {error!r}: pruned")
            raise optuna.TrialPruned() from error
        except KeyboardInterrupt:
            self._interrupted.append(trial.number)
            raise
        finally:
            evaluator.close()
        if evaluation.pruned:
            raise optuna.TrialPruned()
        return evaluation.value

    def _objective_model(
        self,
        kwargs: dict[str, Any],
        callbacks: list[BaseCallback],
        evaluation: _TrialEvaluation,
        n_timesteps: int,
    ) -> None:
        env = self.create_envs(self.n_envs, no_log=True)  # type: ignore[attr-defined]
        model = ALGOS[self.algo](  # type: ignore[attr-defined]
            env=env,
            tensorboard_log=None,
            seed=None,
            verbose=self.verbose if self.verbose >= 2 else 0,  # type: ignore[attr-defined]
            device=self.device,  # type: ignore[attr-defined]
            **kwargs,
        )
        try:
            trial_callback = _TrialCallback(evaluation, self._stopping)
            model.learn(n_timesteps, callback=[*callbacks, trial_callback])
            if not evaluation.pruned and evaluation.n_done < len(evaluation.points):
                evaluation.evaluate(model, model.num_timesteps)
        finally:
            env.close()

    def _objective_moe(
        self,
        trial: optuna.Trial,
        kwargs: dict[str, Any],
        evaluation: _TrialEvaluation,
        n_timesteps: int,
        n_evals: int,
    ) -> None:
        from reef_sb3.moe import resolve_algo, train_experts

        env_kwargs = dict(self.env_kwargs or {})  # type: ignore[attr-defined]
        if "tasks" not in env_kwargs:
            raise _config_error(f"--algo moe needs env_kwargs.tasks for {self.env_name}")  # type: ignore[attr-defined]
        tasks = env_kwargs.pop("tasks")
        expert_algo = resolve_algo(kwargs.pop("expert_algo", "ddqn"))
        kwargs.pop("chunk_steps", None)  # chunks are the evaluation points here
        kwargs.setdefault("policy", "MlpPolicy")
        last: list[Any] = []

        def on_chunk(moe: Any, steps_per_policy: int) -> None:
            last[:] = [moe]
            if self._stopping.is_set():
                raise KeyboardInterrupt
            if not evaluation.evaluate(moe, steps_per_policy):
                raise optuna.TrialPruned()

        try:
            train_experts(
                expert_algo,
                self.env_name.gym_id,  # type: ignore[attr-defined]
                tasks,
                steps_per_expert=n_timesteps,
                hyperparams=kwargs,
                env_kwargs=env_kwargs,
                chunk_steps=max(n_timesteps // n_evals, 1),
                seed=int(self.seed) + 1000 * trial.number,  # type: ignore[attr-defined]
                on_chunk=on_chunk,
            )
        finally:
            for moe in last:
                for expert in moe.experts:
                    with contextlib.suppress(Exception):
                        expert.get_env().close()

    # -- the study ------------------------------------------------------------------------
    def hyperparameters_optimization(self) -> None:
        """Run the study (module docstring) and write its report; SIGINT and SIGTERM stop it."""
        if self.algo not in HYPERPARAMS_SAMPLER:  # type: ignore[attr-defined]
            raise _config_error(f"no search space for --algo {self.algo}")  # type: ignore[attr-defined]
        self.tensorboard_log = None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExperimentalWarning)
            self._retry = RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
        self._stopping = threading.Event()
        self._interrupted: list[int] = []
        study = self._open_study()
        print(
            f"Study {study.study_name!r} in {self._storage_url}: sampler {self.sampler}, "  # type: ignore[attr-defined]
            f"pruner {self.pruner}, {self.n_timesteps} steps and {self.n_evaluations} "  # type: ignore[attr-defined]
            f"evaluations per trial; {len(study.trials)} trials so far"
        )

        def on_signal(signum: int, frame: Any) -> None:
            self._stopping.set()  # the trials of the other --n-jobs threads
            raise KeyboardInterrupt

        previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._optimize(study)
        except KeyboardInterrupt:
            for trial in study.get_trials(states=(TrialState.FAIL,)):
                if trial.number in self._interrupted:
                    self._retry(study, trial)
            print(f"Interrupted; trials queued again: {sorted(self._interrupted) or 'none'}")
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        self.write_tuning_report(study)

    def _optimize(self, study: optuna.Study) -> None:
        """``study.optimize`` with ``--n-jobs`` threads, for ``--n-trials`` trials or until
        the study holds ``--max-total-trials`` finished ones (module docstring)."""
        run: dict[str, Any] = {"n_jobs": self.n_jobs, "gc_after_trial": True}  # type: ignore[attr-defined]
        total = self.max_total_trials  # type: ignore[attr-defined]
        if total is None:
            study.optimize(self.objective, n_trials=self.n_trials, **run)  # type: ignore[attr-defined]
            return
        done = len(study.get_trials(deepcopy=False, states=FINISHED))
        if done >= total:
            print(f"The study holds {done} finished trials (--max-total-trials {total})")
            return
        study.optimize(self.objective, callbacks=[MaxTrialsCallback(total, states=FINISHED)], **run)

    def write_tuning_report(self, study: optuna.Study) -> Path | None:
        """Write the report files (module docstring); return ``best.yml``'s path."""
        folder = Path(self.log_folder, self.algo, study.study_name)  # type: ignore[attr-defined]
        folder.mkdir(parents=True, exist_ok=True)
        trials = study.get_trials(deepcopy=False)
        counts = {s.name.lower(): sum(t.state == s for t in trials) for s in TrialState}
        print("Trials: " + ", ".join(f"{n} {k}" for k, n in counts.items() if n))
        study.trials_dataframe().to_csv(folder / "trials.csv", index=False)
        if not counts["complete"]:
            print("No complete trial yet: no best hyperparameters to write")
            return None
        best = study.best_trial
        hyperparams = HYPERPARAMS_CONVERTER[self.algo](best.params)  # type: ignore[attr-defined]
        base = getattr(self, "_tuning_base", {})
        config = {self.env_name.gym_id: best_config(base, hyperparams)}  # type: ignore[attr-defined]
        best_path = folder / "best.yml"
        header = (
            f"# Best trial {best.number} of study {study.study_name!r} ({self._storage_url}): "
            f"train IQM {best.value:.4g}, test IQM {best.user_attrs.get('test_iqm', 'n/a')}\n"
        )
        best_path.write_text(header + yaml.safe_dump(config, sort_keys=False))
        table = top_trials_markdown(study)
        (folder / "top_trials.md").write_text(f"# Top trials of {study.study_name}\n\n{table}")
        print(f"Best trial {best.number}: train IQM {best.value:.4g}")
        print(table)
        print(
            f"Best hyperparameters: {best_path} (reef-train --algo {self.algo} "  # type: ignore[attr-defined]
            f"--env {self.env_name.gym_id} -conf {best_path})"
        )  # type: ignore[attr-defined]
        self._write_importances(study, folder)
        if not self.no_optim_plots:  # type: ignore[attr-defined]
            self._write_plots(study, folder)
        return best_path

    @staticmethod
    def _write_importances(study: optuna.Study, folder: Path) -> None:
        try:
            importances = optuna.importance.get_param_importances(study)
        except Exception as error:
            print(f"Parameter importances skipped: {error}")
            return
        lines = ["| parameter | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in importances.items()]
        (folder / "param_importances.md").write_text("\n".join(lines) + "\n")

    @staticmethod
    def _write_plots(study: optuna.Study, folder: Path) -> None:
        history, importance = folder / "optimization_history.png", folder / "param_importances.png"
        try:
            import kaleido  # noqa: F401
            import plotly  # noqa: F401
            from optuna import visualization as vis

            vis.plot_optimization_history(study).write_image(str(history))
            vis.plot_param_importances(study).write_image(str(importance))
            print(f"Plots: {history}, {importance}")
            return
        except ImportError:
            pass
        except Exception as error:
            print(f"Plots skipped: {error}")
            return
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
            from optuna.visualization import matplotlib as vis_mpl

            vis_mpl.plot_optimization_history(study).figure.savefig(history)
            vis_mpl.plot_param_importances(study).figure.savefig(importance)
            plt.close("all")
            print(f"Plots: {history}, {importance}")
        except ImportError:
            print("Plots skipped: neither plotly+kaleido nor matplotlib is installed")
        except Exception as error:
            print(f"Plots skipped: {error}")


__all__ = [
    "TuningMixin",
    "best_config",
    "merge_policy_kwargs",
    "top_trials_markdown",
]
