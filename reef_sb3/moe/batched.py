"""Train the N experts of a mixture together: one vectorised env, batched acting and updates.

:class:`BatchedExperts` is an SB3 algorithm (an ``OffPolicyAlgorithm``) that trains one
DQN-family expert per task, as N separate SB3 ``DDQN`` (or ``DQN``) models would, with the same
hyperparameters and semantics, but in one process and in lock-step:

- **one env per expert** in one ``VecEnv``: sub-env ``i`` runs task ``i`` (for example
  :func:`reef_sb3.vec_env.make_task_vec_env`, which steps all ``ReefAUV-v0`` vehicles
  together in a ``ReefAUVVecEnv``);
- **one batched forward pass to act**: every expert's Q-network is evaluated on its own
  sub-env's observation at once, then each expert is epsilon-greedy with its own draw;
- **one batched gradient step** for all N experts: their parameters are stacked
  (:class:`StackedQNetwork`, weights (N, in, out), biases (N, 1, out)) and evaluated with
  ``torch.baddbmm``; the loss is the sum of the N experts' Huber losses, so each expert gets
  exactly its own gradient; each expert's gradient norm is clipped to ``max_grad_norm`` on its
  own (SB3's ``clip_grad_norm_`` per expert); one ``torch.optim.Adam`` over the stacked
  tensors is N Adams (Adam is element-wise and the experts step together). For ReLU networks
  the backward pass is written out (autograd's kernels without its graph: bitwise autograd's
  gradients, :meth:`BatchedExperts._relu_gradients`). On one CPU thread
  this takes 4.2 ms for 20 × (50 → 128 → 128 → 5) MLPs at batch 64, against 5.9 ms with
  ``torch.func`` (``stack_module_state`` + ``functional_call`` + ``vmap``) and 22.8 ms for
  20 separate SB3 updates (``bench/speed_experts.py``); fused Adam is 1.2× foreach Adam;
- **one stacked replay buffer** (:class:`ExpertReplayBuffer`, SB3's ``ReplayBuffer`` layout
  with one column per expert) that samples each expert's batch from that expert's column only,
  with SB3's one-step or n-step semantics.

Each expert keeps its own replay buffer (its column, also exposed as a zero-copy SB3 buffer on
``expert.replay_buffer``), exploration schedule, target network (copied every
``target_update_interval`` of its steps), ``learning_starts``, ``train_freq``,
``gradient_steps`` and learning-rate schedule. The experts take their steps together, so
their step counters are equal and kept once (``num_timesteps``, ``_n_calls``). Exploration
and replay sampling draw from the trainer's NumPy generator :attr:`BatchedExperts.rng`
(seeded with ``seed``).

**Steps are per expert.** ``learn(total_timesteps)`` gives *each* expert ``total_timesteps``
env steps (the mixture consumes ``n_experts`` times as many), ``num_timesteps`` counts the
steps of one expert, and ``n_envs`` is 1 (one env per policy): SB3 callbacks that count
``num_timesteps`` (evaluation every ``eval_freq`` steps, checkpoints every ``save_freq``
calls) therefore count steps per policy, the x axis of the MoE's learning curves.

The result is a :class:`~reef_sb3.moe.MixtureOfExperts` of N plain SB3 models
(:attr:`BatchedExperts.mixture`); :meth:`BatchedExperts.save` writes the mixture artefact,
whose experts each load with ``DDQN.load`` (optimizer state included), and
:meth:`BatchedExperts.load` continues training from it.
"""

from __future__ import annotations

import copy
import io
import pathlib
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import (
    GymEnv,
    MaybeCallback,
    ReplayBufferSamples,
    RolloutReturn,
    Schedule,
    TrainFreq,
    TrainFrequencyUnit,
)
from stable_baselines3.common.utils import LinearSchedule, polyak_update, should_collect_more_steps
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.vec_normalize import VecNormalize
from stable_baselines3.dqn.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from torch.nn import functional as F

from reef_sb3.ddqn.ddqn import DDQN, check_reward_scale
from reef_sb3.moe.expert_buffer import ExpertReplayBuffer
from reef_sb3.moe.mixture import MixtureOfExperts
from reef_sb3.moe.resolve import resolve_algo
from reef_sb3.moe.stacked import (
    StackedQNetwork,
    StackedQPolicy,
    batched_target,
    clip_grad_norm_per_expert,
)
from reef_sb3.tasks import Task, TaskSet, as_task_set

__all__ = [
    "BatchedExperts",
    "ExpertReplayBuffer",
    "StackedQNetwork",
    "batched_target",
    "clip_grad_norm_per_expert",
]

SelfBatchedExperts = TypeVar("SelfBatchedExperts", bound="BatchedExperts")

CONTEXT_ATOL = 1e-6
"""Tolerance of the check that sub-env ``i``'s observations end with task ``i``'s context."""


class _PolicyStepsProgressBar(ProgressBarCallback):
    """SB3's progress bar counting steps per policy (one per vec-env step)."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


# --------------------------------------------------------------------------------------------
# The trainer
# --------------------------------------------------------------------------------------------
_EXPERT_HYPERPARAMETERS: tuple[str, ...] = (
    "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
    "train_freq", "gradient_steps", "replay_buffer_class", "replay_buffer_kwargs",
    "optimize_memory_usage", "n_steps", "target_update_interval", "exploration_fraction",
    "exploration_initial_eps", "exploration_final_eps", "max_grad_norm", "policy_kwargs",
)  # fmt: skip
"""``DQN`` constructor arguments that every expert shares with the trainer."""


class BatchedExperts(OffPolicyAlgorithm):
    """One DQN-family expert per task, trained together (see the module docstring).

    Takes ``DQN``'s arguments (same defaults and meaning, for *each* expert) plus:

    :param policy: the experts' policy: ``"MlpPolicy"`` (or SB3's DQN ``MlpPolicy`` class);
        observations must be flat (``ContextObservation``'s default).
    :param env: a ``VecEnv`` whose sub-env ``i`` runs ``tasks[i]`` (checked at the first
        reset: its observations must end with that task's context), or an env id, made into
        one with :func:`reef_sb3.vec_env.make_task_vec_env` (seeded with ``seed``); None only
        to build the model from saved experts (:meth:`from_mixture`; then :meth:`set_env`).
    :param tasks: the experts' tasks, one per sub-env, in order: a task-set name, YAML path,
        ``TaskSet``, list of ``Task`` or mapping.
    :param expert_algo: the experts' class or name: ``"ddqn"`` (default; Double-DQN targets,
        :meth:`reef_sb3.DDQN.compute_target`) or ``"dqn"`` (SB3's max target). QR-DQN and
        other algorithms train sequentially: ``train_experts(..., batched=False)``.
    :param dispatch: the mixture's dispatch rule, ``"nearest"`` or ``"exact"``.
    :param reward_scale: factor of the rewards the experts store (:class:`reef_sb3.DDQN`'s
        ``reward_scale``; > 0, default 1); other than 1 needs ``DDQN`` experts.
    :param replay_buffer_kwargs: extra arguments of the stacked
        :class:`~reef_sb3.moe.expert_buffer.ExpertReplayBuffer`: ``n_steps`` (with
        ``replay_buffer_class=NStepReplayBuffer``) and ``observation_dtype``, e.g. ``"uint8"``
        to store integral observations (the grid's) exactly in a quarter of float32's memory.
        The experts that :meth:`save` writes stay plain SB3 (without ``observation_dtype``);
        the artefact's manifest records it (``trainer_kwargs``), and :meth:`load` builds the
        same storage again unless given other ``replay_buffer_kwargs``. A pickled buffer
        (:meth:`load_replay_buffer`) keeps its own storage.
    :param seed: seeds the trainer (sampling, exploration) and the envs (sub-env ``i`` with
        ``seed + i``); expert ``i`` is built with ``seed + i``, so its initial network is the
        one ``expert_algo(policy, env, seed=seed + i)`` would have.

    ``learning_rate`` and the exploration schedule are functions of the progress of each
    expert through its budget (``learn``'s ``total_timesteps``, per expert), as in SB3.

    :raises ValueError: no tasks or tasks of mixed context lengths; a sub-env count other than
        the number of tasks; an expert algorithm that cannot be batched; a policy other than an
        MLP on flat observations or an optimizer other than Adam; ``train_freq`` in episodes;
        a replay buffer class other than SB3's ``ReplayBuffer``/``NStepReplayBuffer``;
        non-positive ``buffer_size``, ``batch_size``, ``target_update_interval`` or
        ``train_freq``, negative ``learning_starts``.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: StackedQPolicy  # type: ignore[assignment]
    replay_buffer: ExpertReplayBuffer  # type: ignore[assignment]

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str | None,
        tasks: Any,
        expert_algo: type[DQN] | str = "ddqn",
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 10_000,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        dispatch: str = "nearest",
        reward_scale: float = 1.0,
        _init_setup_model: bool = True,
    ) -> None:
        self.task_set: TaskSet = as_task_set(tasks)
        self.expert_class: type[DQN] = resolve_algo(expert_algo)  # type: ignore[assignment]
        self.reward_scale = check_reward_scale(reward_scale)
        if self.reward_scale != 1.0 and not issubclass(self.expert_class, DDQN):
            raise ValueError(
                f"reward_scale={self.reward_scale:g} needs DDQN experts (expert_algo='ddqn'); "
                f"{self.expert_class.__name__} has no reward_scale"
            )
        self._target_kind = batched_target(self.expert_class)
        if self._target_kind is None:
            raise ValueError(
                f"expert_algo {self.expert_class.__name__} cannot be trained batched: "
                "supported are reef_sb3.DDQN ('ddqn') and SB3's DQN ('dqn'); train other "
                "experts (e.g. QR-DQN) with train_experts(..., batched=False)"
            )
        if replay_buffer_class not in (None, ReplayBuffer, NStepReplayBuffer):
            raise ValueError(
                "batched experts store transitions in SB3's ReplayBuffer or NStepReplayBuffer "
                f"layout; replay_buffer_class={replay_buffer_class!r} is not supported"
            )
        for key, value, low in (
            ("buffer_size", buffer_size, 1),
            ("batch_size", batch_size, 1),
            ("target_update_interval", target_update_interval, 1),
            ("learning_starts", learning_starts, 0),
        ):
            if int(value) < low:
                raise ValueError(f"{key} must be >= {low}, got {value}")
        if isinstance(env, str):
            from reef_sb3.vec_env import make_task_vec_env

            env = make_task_vec_env(env, list(self.task_set), seed=seed)
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=None,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Discrete,),
            support_multi_env=True,
        )
        if self.env is not None:
            self._check_env(self.env)
        self.n_envs = 1  # one env per policy: num_timesteps counts steps per expert
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_fraction = exploration_fraction
        self.target_update_interval = target_update_interval
        self.max_grad_norm = max_grad_norm
        self.dispatch = dispatch
        self._n_calls = 0
        self.exploration_rate = 0.0
        self._synced_at: tuple[int, int, int] | None = None
        if _init_setup_model:
            self._setup_model()

    # -- set-up ---------------------------------------------------------------------------
    @property
    def n_experts(self) -> int:
        """N, the number of experts (= tasks = sub-envs)."""
        return len(self.task_set)

    def _check_env(self, env: VecEnv) -> None:
        if env.num_envs != self.n_experts:
            raise ValueError(
                f"the env has {env.num_envs} sub-envs for {self.n_experts} tasks; batched "
                "experts need one sub-env per task, sub-env i running task i "
                "(reef_sb3.vec_env.make_task_vec_env)"
            )
        space = env.observation_space
        if not (isinstance(space, spaces.Box) and len(space.shape) == 1):
            raise ValueError(
                f"batched experts need flat Box observations (ContextObservation without "
                f"as_dict) and MlpPolicy, got {space}"
            )
        if space.shape[0] < self.task_set[0].context_dim:
            raise ValueError(
                f"observations have {space.shape[0]} entries, fewer than the tasks' context "
                f"length {self.task_set[0].context_dim}"
            )
        if any(isinstance(w, VecNormalize) for w in _wrappers(env)):
            raise ValueError("batched experts do not support VecNormalize")

    def _expert_kwargs(self) -> dict[str, Any]:
        """The ``DQN`` keyword arguments each expert is built with: the trainer's."""
        kwargs = {key: copy.deepcopy(getattr(self, key)) for key in _EXPERT_HYPERPARAMETERS}
        kwargs["stats_window_size"] = self._stats_window_size
        if issubclass(self.expert_class, DDQN):
            kwargs["reward_scale"] = self.reward_scale
        return kwargs

    def _make_expert(self, index: int) -> DQN:
        """Expert ``index`` as ``expert_algo(policy, env, seed=seed + index, ...)`` would be
        (same initial network), with no env and the replay buffer view of its column."""
        seed = None if self.seed is None else int(self.seed) + index
        expert = self.expert_class(
            self.policy_class,
            None,
            seed=seed,
            device=self.device,
            _init_setup_model=False,
            **self._expert_kwargs(),
        )
        expert.observation_space, expert.action_space, expert.n_envs = (
            self.observation_space,
            self.action_space,
            1,
        )
        expert.replay_buffer = self.replay_buffer.expert_buffer(index)
        expert._setup_model()
        # SB3 records the buffer class it picked; keep the choice, so that loading the saved
        # expert picks it again (instead of warning that n_steps is ignored).
        expert.replay_buffer_class = self.replay_buffer_class
        # observation_dtype is the stacked buffer's (SB3's ReplayBuffer has no such argument).
        expert.replay_buffer_kwargs = {
            k: copy.deepcopy(v)
            for k, v in self.replay_buffer_kwargs.items()
            if k != "observation_dtype"
        }
        return expert

    def _setup_model(self, experts: Sequence[DQN] | None = None) -> None:
        """Build the buffer, the experts (or adopt ``experts``), the stacked networks, Adam
        and the mixture, then seed the trainer."""
        self._setup_lr_schedule()
        self._convert_train_freq()
        assert isinstance(self.train_freq, TrainFreq)
        if self.train_freq.unit != TrainFrequencyUnit.STEP or self.train_freq.frequency < 1:
            raise ValueError(
                "batched experts train every train_freq steps of every expert: train_freq must "
                f"be a positive number of steps, got {self.train_freq}"
            )
        self.exploration_schedule = LinearSchedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )
        kwargs = dict(self.replay_buffer_kwargs)
        n_steps = self.n_steps
        if self.replay_buffer_class is NStepReplayBuffer:
            n_steps = int(kwargs.pop("n_steps", 3))
            kwargs.pop("gamma", None)
        elif self.replay_buffer_class is ReplayBuffer:
            n_steps = 1
        self.replay_buffer = ExpertReplayBuffer(
            self.buffer_size,
            self.observation_space,
            self.action_space,
            device=self.device,
            n_experts=self.n_experts,
            optimize_memory_usage=self.optimize_memory_usage,
            n_steps=n_steps,
            gamma=self.gamma,
            **kwargs,
        )
        if experts is None:
            experts = [self._make_expert(i) for i in range(self.n_experts)]
        else:
            experts = list(experts)
            buffers = [getattr(e, "replay_buffer", None) for e in experts]
            if all(b is not None and b.size() > 0 for b in buffers):
                self.replay_buffer.fill_from(buffers)  # type: ignore[arg-type]
            for i, expert in enumerate(experts):
                expert.replay_buffer = self.replay_buffer.expert_buffer(i)
        self.experts: list[DQN] = experts
        optimizer = experts[0].policy.optimizer
        if type(optimizer) is not th.optim.Adam:
            raise ValueError(
                f"batched experts implement Adam (DQN's default), got {type(optimizer).__name__}"
            )
        defaults = optimizer.defaults
        if defaults.get("maximize") or defaults.get("decoupled_weight_decay"):
            raise ValueError("batched experts support plain Adam (no maximize, no AdamW)")
        optimizer_kwargs = {
            "lr": self.lr_schedule(1),
            **{k: defaults[k] for k in ("betas", "eps", "weight_decay", "amsgrad")},
        }
        self.policy = StackedQPolicy(
            StackedQNetwork.from_q_nets([e.q_net for e in experts]).to(self.device),
            StackedQNetwork.from_q_nets([e.q_net_target for e in experts]).to(self.device),
            optimizer_kwargs,
        )
        self.q_net, self.q_net_target = self.policy.q_net, self.policy.q_net_target
        self._load_optimizer_state(experts)
        self._mixture = MixtureOfExperts(
            list(zip(self.task_set, experts, strict=True)), dispatch=self.dispatch
        )
        self._synced_at = None
        self.set_random_seed(self.seed)

    def _load_optimizer_state(self, experts: Sequence[DQN]) -> None:
        """Stack the experts' Adam state (a loaded or resumed mixture) into the trainer's."""
        per_expert = [
            [e.policy.optimizer.state.get(p) for p in e.q_net.parameters()] for e in experts
        ]
        flat = [state for states in per_expert for state in states]
        if not any(flat):
            return  # fresh experts
        if not all(flat):
            raise ValueError("some experts have optimizer state and some have none")
        steps = sorted({float(state["step"]) for state in flat})
        if len(steps) > 1:
            raise ValueError(f"the experts' Adam step counts differ: {steps}")
        for j, param in enumerate(self.q_net.stacked_parameters()):
            state = {"step": th.tensor(steps[0], dtype=th.float32, device=param.device)}
            for key in per_expert[0][j]:
                if key != "step":
                    pieces = [states[j][key].to(param.device) for states in per_expert]
                    stacked = [p.t() if j % 2 == 0 else p[None] for p in pieces]
                    state[key] = th.stack(stacked).contiguous()
            self.policy.optimizer.state[param] = state

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's seeding (torch, NumPy, the action space, the env: sub-env ``i`` gets
        ``seed + i``) plus :attr:`rng`, the trainer's generator for exploration and replay
        sampling."""
        super().set_random_seed(seed)
        self.rng = np.random.default_rng(seed)

    # -- env ------------------------------------------------------------------------------
    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Use ``env`` (sub-env ``i`` running task ``i``) from now on; ``n_envs`` stays 1.

        :raises ValueError: a sub-env count other than the number of tasks, other spaces.
        """
        env = self._wrap_env(env, self.verbose)
        self._check_env(env)
        if env.observation_space != self.observation_space or env.action_space != self.action_space:
            raise ValueError(
                f"the env's spaces ({env.observation_space}, {env.action_space}) differ from "
                f"the experts' ({self.observation_space}, {self.action_space})"
            )
        if force_reset:
            self._last_obs = None
        self.env = env

    def _check_task_order(self, obs: np.ndarray) -> None:
        d = self.task_set[0].context_dim
        contexts = np.stack([t.context for t in self.task_set])
        wrong = np.flatnonzero(~np.all(np.abs(obs[:, -d:] - contexts) <= CONTEXT_ATOL, axis=1))
        if wrong.size:
            i = int(wrong[0])
            raise ValueError(
                f"sub-env {i} shows the context {obs[i, -d:].tolist()}, but expert {i} is "
                f"task {self.task_set[i].name!r} with context {contexts[i].tolist()}: sub-env i "
                "must run task i, with the context visible (ContextObservation)"
            )

    # -- training -------------------------------------------------------------------------
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        if int(total_timesteps) < 1:
            raise ValueError(
                f"total_timesteps (steps per expert) must be >= 1, got {total_timesteps}"
            )
        total, callback = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._check_task_order(np.asarray(self._last_obs))
        return total, callback

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """SB3's, with progress bars counting steps per policy."""
        callback = super()._init_callback(callback, progress_bar)
        stack = [callback]
        while stack:
            item = stack.pop()
            if type(item) is ProgressBarCallback:
                item.__class__ = _PolicyStepsProgressBar
            if isinstance(item, CallbackList):
                stack.extend(item.callbacks)
        return callback

    def learn(
        self: SelfBatchedExperts,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MoE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfBatchedExperts:
        """Train every expert for ``total_timesteps`` env steps of its own (steps per policy;
        the mixture takes ``n_experts`` times as many). Callbacks see ``num_timesteps`` in
        steps per policy, and ``self.predict`` is the mixture's.

        :raises ValueError: ``total_timesteps < 1``; sub-env observations whose context is not
            their task's.
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _greedy_actions(self, obs: np.ndarray) -> np.ndarray:
        """(N,) each expert's greedy action on its own sub-env's observation (N, obs_dim)."""
        with th.no_grad():
            q = self.q_net(th.as_tensor(obs, dtype=th.float32, device=self.device)[:, None])
        return q.argmax(dim=2)[:, 0].cpu().numpy()

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each expert's action: uniform before ``learning_starts``, then epsilon-greedy
        (its own draw against ``exploration_rate``) on one batched forward pass."""
        n, n_actions = self.n_experts, int(self.action_space.n)  # type: ignore[attr-defined]
        if self.num_timesteps < learning_starts:
            actions = self.rng.integers(n_actions, size=n)
        else:
            actions = self._greedy_actions(self._last_obs)  # type: ignore[arg-type]
            explore = self.rng.random(n) < self.exploration_rate
            if explore.any():
                actions[explore] = self.rng.integers(n_actions, size=int(explore.sum()))
        return actions, actions

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: Any = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        """SB3's ``collect_rollouts`` for N experts stepping together: one vec-env step is one
        step of every expert, so ``num_timesteps`` grows by 1 per step, and the rollout
        (``train_freq`` steps) and its ``RolloutReturn`` count steps per expert."""
        self.policy.set_training_mode(False)
        num_collected_steps, num_collected_episodes = 0, 0
        callback.on_rollout_start()
        continue_training = True
        while should_collect_more_steps(train_freq, num_collected_steps, num_collected_episodes):
            actions, buffer_actions = self._sample_action(learning_starts)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += 1
            num_collected_steps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(num_collected_steps, num_collected_episodes, False)
            self._update_info_buffer(infos, dones)
            if self.reward_scale != 1.0:
                rewards = rewards * self.reward_scale
            self._store_transition(replay_buffer, buffer_actions, new_obs, rewards, dones, infos)  # type: ignore[arg-type]
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._on_step()
            for done in dones:
                if done:
                    num_collected_episodes += 1
                    self._episode_num += 1
                    if log_interval is not None and self._episode_num % log_interval == 0:
                        self.dump_logs()
        callback.on_rollout_end()
        return RolloutReturn(num_collected_steps, num_collected_episodes, continue_training)

    def _on_step(self) -> None:
        """After each step: the experts' hard (or Polyak) target update every
        ``target_update_interval`` of their steps, and their exploration rate."""
        self._n_calls += 1
        if self._n_calls % self.target_update_interval == 0:
            polyak_update(self.q_net.parameters(), self.q_net_target.parameters(), self.tau)
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def td_target(self, replay_data: ReplayBufferSamples) -> th.Tensor:
        """TD targets (N, batch, 1) of stacked samples: ``r + (1 - done) * discount *
        Q_target(s', a')`` with ``a' = argmax_a Q_online(s', a)`` for DDQN experts (as
        :meth:`reef_sb3.DDQN.compute_target`) or the target network's max for DQN experts;
        ``discount`` is the n-step buffer's ``discounts`` or ``gamma``."""
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        with th.no_grad():
            next_q_target = self.q_net_target(replay_data.next_observations)
            if self._target_kind == "double":
                next_actions = self.q_net(replay_data.next_observations).argmax(dim=2, keepdim=True)
                next_q = th.gather(next_q_target, dim=2, index=next_actions)
            else:
                next_q = next_q_target.max(dim=2, keepdim=True).values
            return replay_data.rewards + (1 - replay_data.dones) * discounts * next_q

    def gradient_step(self, replay_data: ReplayBufferSamples) -> th.Tensor:
        """One update of every expert on its own (batch,) rows of ``replay_data`` (N, batch):
        Huber loss against :meth:`td_target`, backward, per-expert gradient clipping, Adam.

        For ReLU networks (SB3's default) the backward pass is written out
        (:meth:`_relu_gradients`): the kernels autograd runs, without building its graph, so
        the gradients are bitwise autograd's; other activations use autograd.

        :return: (N,) the experts' losses (detached).
        """
        target = self.td_target(replay_data)
        actions = replay_data.actions.long()
        params = self.q_net.stacked_parameters()
        if type(self.q_net.activation) is th.nn.ReLU:
            losses, grads = self._relu_gradients(replay_data.observations, actions, target)
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad
        else:
            current = th.gather(self.q_net(replay_data.observations), 2, actions)
            losses = F.smooth_l1_loss(current, target, reduction="none").mean(dim=(1, 2))
            self.policy.optimizer.zero_grad()
            losses.sum().backward()  # the experts share no parameters: each its own gradient
            losses = losses.detach()
        clip_grad_norm_per_expert(params, self.max_grad_norm)
        self.policy.optimizer_step()
        return losses

    @th.no_grad()
    def _relu_gradients(
        self, obs: th.Tensor, actions: th.Tensor, target: th.Tensor
    ) -> tuple[th.Tensor, list[th.Tensor]]:
        """The experts' Huber losses (N,) on ``obs`` (N, batch, d), ``actions`` (N, batch, 1)
        and ``target`` (N, batch, 1), and the gradients of their sum with respect to
        :meth:`StackedQNetwork.stacked_parameters`, as autograd computes them: the forward
        pass keeping each layer's output, then, from the loss back, ``mean``'s and
        ``smooth_l1_loss``'s backward, ``gather``'s (a scatter-add into zeros), and for each
        ``baddbmm`` layer its bias (sum over the batch), weight (``x^T g``) and input
        (``g W^T``, through ReLU's ``threshold_backward`` on its output) gradients."""
        layers = self.q_net._layers
        last = len(layers) - 1
        outputs = [obs]
        x = obs
        for j, (weight, bias) in enumerate(layers):
            x = th.baddbmm(bias, x, weight)
            if j < last:
                x = th.relu(x)
            outputs.append(x)
        current = th.gather(x, 2, actions)
        losses = F.smooth_l1_loss(current, target, reduction="none").mean(dim=(1, 2))
        n = current.shape[0]
        grad_loss = th.ones(n, dtype=current.dtype).view(n, 1, 1).expand(current.shape)
        grad_loss = grad_loss / (current.shape[1] * current.shape[2])
        grad = th.zeros_like(x).scatter_add_(
            2, actions, th.ops.aten.smooth_l1_loss_backward(grad_loss, current, target, 0, 1.0)
        )
        grads: list[th.Tensor] = []
        for j in range(last, -1, -1):
            weight, _ = layers[j]
            grads += [grad.sum(1, keepdim=True), outputs[j].transpose(1, 2).bmm(grad)]
            if j:
                grad = th.ops.aten.threshold_backward(
                    grad.bmm(weight.transpose(1, 2)), outputs[j], 0
                )
        grads.reverse()  # W0, b0, W1, b1, ...
        return losses, grads

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """``gradient_steps`` batched updates of all experts (``DQN.train`` for each)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = [
            self.gradient_step(
                self.replay_buffer.sample(batch_size, env=self._vec_normalize_env, rng=self.rng)
            )
            for _ in range(gradient_steps)
        ]
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(th.stack(losses).mean()))

    # -- the mixture ----------------------------------------------------------------------
    def _sync_experts(self, optimizer_state: bool = False) -> None:
        """Write the trainer's state into the N SB3 experts: networks, counters, learning
        rate, replay-buffer positions, last observations, and optionally Adam's moments."""
        self.q_net.copy_to([e.q_net for e in self.experts])
        self.q_net_target.copy_to([e.q_net_target for e in self.experts])
        lr = self.policy.optimizer.param_groups[0]["lr"]
        for i, expert in enumerate(self.experts):
            for key in ("num_timesteps", "_n_calls", "_n_updates", "_episode_num",
                        "exploration_rate", "_current_progress_remaining", "_total_timesteps",
                        "_num_timesteps_at_start"):  # fmt: skip
                setattr(expert, key, getattr(self, key))
            for group in expert.policy.optimizer.param_groups:
                group["lr"] = lr
            buffer = expert.replay_buffer
            assert buffer is not None
            buffer.pos, buffer.full = self.replay_buffer.pos, self.replay_buffer.full
            if isinstance(self._last_obs, np.ndarray):
                expert._last_obs = self._last_obs[i : i + 1].copy()  # type: ignore[assignment]
            if self._last_episode_starts is not None:
                expert._last_episode_starts = self._last_episode_starts[i : i + 1].copy()
        if optimizer_state:
            self._save_optimizer_state()
        self._synced_at = self._sync_stamp()

    def _save_optimizer_state(self) -> None:
        """Write each expert's slices of the stacked Adam state into its own optimizer."""
        stacked = self.q_net.stacked_parameters()
        states = [self.policy.optimizer.state.get(p) for p in stacked]
        if any(s is None for s in states):
            return  # never stepped
        keys = [k for k in states[0] if k != "step"]
        for i, expert in enumerate(self.experts):
            moments = {k: self.q_net.expert_tensors(i, [s[k] for s in states]) for k in keys}  # type: ignore[index]
            for j, param in enumerate(expert.q_net.parameters()):
                state = {"step": states[j]["step"].detach().clone().cpu()}  # type: ignore[index]
                state.update({k: moments[k][j].detach().clone().contiguous() for k in keys})
                expert.policy.optimizer.state[param] = state

    def _sync_stamp(self) -> tuple[int, int, int]:
        """Changes whenever the trainer's state does: a step, its ``_on_step``, an update."""
        return self.num_timesteps, self._n_calls, self._n_updates

    @property
    def mixture(self) -> MixtureOfExperts:
        """The experts as a :class:`MixtureOfExperts` of SB3 models, up to date with the
        trainer (networks, counters, replay-buffer views); the same object on every call."""
        if self._synced_at != self._sync_stamp():
            self._sync_experts()
        return self._mixture

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The mixture's ``predict``: each observation goes to the expert its context picks."""
        return self.mixture.predict(observation, state, episode_start, deterministic)

    # -- save / load ----------------------------------------------------------------------
    def save(  # type: ignore[override]
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Any = None,
        include: Any = None,
    ) -> None:
        """Write the mixture artefact (:meth:`MixtureOfExperts.save`; ``.zip`` is appended when
        ``path`` has no suffix): N SB3 expert zips with their networks, Adam state and
        counters. Replay buffers are not included: :meth:`save_replay_buffer`.

        :param exclude: unused (SB3's signature): every expert is saved whole.
        :param include: unused (SB3's signature).
        """
        if not isinstance(path, str | pathlib.Path):
            raise TypeError(f"BatchedExperts.save needs a file path, got {type(path).__name__}")
        self._sync_experts(optimizer_state=True)
        dtype = self.replay_buffer_kwargs.get("observation_dtype")
        self._mixture.trainer_kwargs = (
            {"replay_buffer_kwargs": {"observation_dtype": np.dtype(dtype).name}}
            if dtype is not None
            else {}
        )
        self._mixture.save(path)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfBatchedExperts],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfBatchedExperts:
        """Continue training a saved mixture (:meth:`save`, or any mixture of DDQN/DQN
        experts): :meth:`MixtureOfExperts.load` and then :meth:`from_mixture`.

        :param kwargs: hyperparameters to change, as SB3's ``load`` (``tasks`` and
            ``expert_algo``, if given, must match the artefact).
        """
        if not isinstance(path, str | pathlib.Path):
            raise TypeError(f"BatchedExperts.load needs a file path, got {type(path).__name__}")
        mixture = MixtureOfExperts.load(path, device=device, custom_objects=custom_objects)
        return cls.from_mixture(mixture, env=env, device=device, **kwargs)

    @classmethod
    def from_mixture(
        cls: type[SelfBatchedExperts],
        mixture: MixtureOfExperts,
        env: GymEnv | None = None,
        **kwargs: Any,
    ) -> SelfBatchedExperts:
        """A trainer that continues ``mixture``'s experts (they become the trainer's experts):
        their networks, target networks, Adam moments and step counters, and their replay
        buffers when every expert has a non-empty one. Hyperparameters come from the experts
        (they must agree), overridden by ``kwargs``.

        :raises ValueError: experts of different classes, hyperparameters, step counts or
            network shapes; ``tasks``/``expert_algo``/``policy_kwargs`` in ``kwargs`` that do
            not match the mixture.
        """
        experts = list(mixture.experts)
        algo = type(experts[0])
        if any(type(e) is not algo for e in experts):
            raise ValueError(
                f"the experts have different classes: {sorted({type(e).__name__ for e in experts})}"
            )
        tasks = TaskSet(
            "mixture", [Task(n, c) for n, c in zip(mixture.names, mixture.contexts, strict=True)]
        )
        given_tasks = kwargs.pop("tasks", None)
        if given_tasks is not None and list(as_task_set(given_tasks)) != list(tasks):
            raise ValueError(
                f"the mixture's experts are {list(tasks.names)}, the given tasks are "
                f"{list(as_task_set(given_tasks).names)}"
            )
        given_algo = kwargs.pop("expert_algo", None)
        if given_algo is not None and resolve_algo(given_algo) is not algo:
            raise ValueError(f"the mixture's experts are {algo.__name__}, not {given_algo!r}")
        given_policy_kwargs = kwargs.pop("policy_kwargs", None)
        if given_policy_kwargs is not None and given_policy_kwargs != experts[0].policy_kwargs:
            raise ValueError(
                f"the policy_kwargs {given_policy_kwargs} differ from the experts' "
                f"{experts[0].policy_kwargs}"
            )
        kwargs.pop("policy", None)
        hyperparams: dict[str, Any] = {}
        for key in _EXPERT_HYPERPARAMETERS:
            values = [getattr(e, key) for e in experts]
            simple = all(isinstance(v, int | float | str | tuple | type(None)) for v in values)
            if simple and any(v != values[0] for v in values):
                raise ValueError(f"the experts' {key} differ: {values}")
            hyperparams[key] = copy.deepcopy(values[0])
        hyperparams["stats_window_size"] = experts[0]._stats_window_size
        scales = [float(getattr(e, "reward_scale", 1.0)) for e in experts]
        if any(v != scales[0] for v in scales):
            raise ValueError(f"the experts' reward_scale differ: {scales}")
        hyperparams["reward_scale"] = scales[0]
        # SB3 fills in the buffer class it picked (and n-step kwargs): back to the choice.
        if hyperparams["replay_buffer_class"] in (ReplayBuffer, NStepReplayBuffer):
            buffer_kwargs = dict(hyperparams["replay_buffer_kwargs"])
            if hyperparams["replay_buffer_class"] is NStepReplayBuffer:
                hyperparams["n_steps"] = int(buffer_kwargs.pop("n_steps", 3))
                buffer_kwargs.pop("gamma", None)
            hyperparams["replay_buffer_class"] = None
            hyperparams["replay_buffer_kwargs"] = buffer_kwargs
        saved = mixture.trainer_kwargs.get("replay_buffer_kwargs", {})  # what save recorded
        if not isinstance(saved, dict):
            raise ValueError(f"the mixture's trainer_kwargs.replay_buffer_kwargs: {saved!r}")
        hyperparams["replay_buffer_kwargs"] = {**hyperparams["replay_buffer_kwargs"], **saved}
        counts = {int(e.num_timesteps) for e in experts}
        if len(counts) != 1:
            raise ValueError(f"the experts have taken different numbers of steps: {sorted(counts)}")
        hyperparams.update(kwargs)
        trainer = cls(
            experts[0].policy_class,
            env,
            tasks,
            expert_algo=algo,
            dispatch=mixture.dispatch,
            _init_setup_model=False,
            **hyperparams,
        )
        if trainer.env is None:
            trainer.observation_space = experts[0].observation_space
            trainer.action_space = experts[0].action_space
        for key in ("num_timesteps", "_n_calls", "_n_updates", "_episode_num", "exploration_rate",
                    "_current_progress_remaining", "_total_timesteps"):  # fmt: skip
            setattr(trainer, key, getattr(experts[0], key))
        trainer._setup_model(experts=experts)
        return trainer

    def load_replay_buffer(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        truncate_last_traj: bool = True,
    ) -> None:
        """Load the stacked buffer written by :meth:`save_replay_buffer` (a checkpoint's).

        :raises ValueError: the file holds another kind of buffer or another expert count.
        """
        super().load_replay_buffer(path, truncate_last_traj)
        buffer = self.replay_buffer
        if not isinstance(buffer, ExpertReplayBuffer) or buffer.n_experts != self.n_experts:
            raise ValueError(
                f"{path} does not hold the replay buffers of {self.n_experts} batched experts "
                f"(found {type(buffer).__name__})"
            )
        for i, expert in enumerate(self.experts):
            expert.replay_buffer = buffer.expert_buffer(i)
        self._synced_at = None


def _wrappers(env: VecEnv) -> list[VecEnv]:
    """``env`` and every ``VecEnv`` it wraps."""
    out = [env]
    while hasattr(out[-1], "venv"):
        out.append(out[-1].venv)
    return out
