"""The pieces of :class:`reef_sb3.DDQN`'s lean update: the arithmetic of the SB3 code they
replace (bitwise, or to rounding where said), with fewer dispatches.

For the small MLPs of this project (2 × 32, 2 × 128) one SB3 gradient step costs far more in
Python and per-op dispatch than in arithmetic (~1 ms against ~0.1 ms of matrix products).
These helpers do the same arithmetic with fewer dispatches and no host synchronisation:

- :class:`MlpQ`: an SB3 ``QNetwork`` that is a plain MLP (``FlattenExtractor`` on a 1-D
  ``Box``, ``Linear``/``ReLU`` layers), run as bare ``F.linear``/``relu`` calls, with its
  gradient computed by hand (the kernels autograd runs, without the graph: bitwise equal)
  into one flat gradient tensor.
- :func:`clip_grad_norm_`: ``torch.nn.utils.clip_grad_norm_`` (2-norm, foreach) without its
  per-call grouping (bitwise); :func:`clip_flat_grad_` the same on a flat gradient (to
  rounding where it clips).
- :class:`FusedAdam`: one step of an existing ``torch.optim.Adam`` with the fused kernel,
  reading and writing the optimizer's own state (its ``state_dict`` format is unchanged; to
  rounding).
- :class:`ReplaySampler`: ``ReplayBuffer.sample`` and ``NStepReplayBuffer.sample`` (the same
  random draws, the same batch, bitwise; n-step returns by the compiled sums of
  :mod:`reef_sb3.ddqn.n_step`) into preallocated arrays, with observations and next
  observations stacked in one tensor.
- :class:`LeanQPolicy`: a mixin for SB3's DQN policies whose ``set_training_mode`` sets the
  modules' flags directly and whose ``predict`` takes a plain MLP's greedy action from its
  layers.

Each ``of``/``from_*`` constructor returns ``None`` when its fast path does not apply exactly;
the caller then uses SB3's own code.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn
from torch.nn import functional as F
from torch.optim import optimizer as optim_module

from reef_sb3.ddqn.compact import CompactNStepReplayBuffer, CompactReplayBuffer
from reef_sb3.ddqn.n_step import MAX_N_STEPS, discount_tables, n_step_sums

__all__ = [
    "FusedAdam",
    "LeanQPolicy",
    "MlpQ",
    "ReplaySampler",
    "clip_flat_grad_",
    "clip_grad_norm_",
]

_threshold_backward = th.ops.aten.threshold_backward.default


def _has_hooks(module: nn.Module) -> bool:
    return bool(
        module._forward_hooks
        or module._forward_pre_hooks
        or module._backward_hooks
        or module._backward_pre_hooks
    )


class MlpQ:
    """A plain-MLP ``QNetwork`` as its layers: ``obs (batch, d) -> Q (batch, n_actions)``.

    Holds the layers' parameter tensors (not copies): updates of the network, in place or by
    ``load_state_dict``, are seen; replacing a parameter object is not (build a new ``MlpQ``).

    :param weights: the ``Linear`` weights, input layer first, shapes ``(out, in)``.
    :param biases: their biases, shapes ``(out,)``, or ``None`` for a layer without one.
    """

    def __init__(self, weights: list[th.Tensor], biases: list[th.Tensor | None]) -> None:
        self.weights = weights
        self.biases = biases
        pairs = list(zip(weights, biases, strict=True))
        self._hidden, self._out = pairs[:-1], pairs[-1]
        self._flat_grad: th.Tensor | None = None
        self._grad_views: list[th.Tensor] = []
        self.parameters = [
            t for pair in zip(weights, biases, strict=True) for t in pair if t is not None
        ]

    @classmethod
    def from_q_net(cls, q_net: nn.Module) -> MlpQ | None:
        """The ``MlpQ`` of ``q_net``, or ``None`` unless it is exactly such an MLP.

        Exactly: an SB3 ``QNetwork`` with a ``FlattenExtractor`` on a 1-D ``Box`` observation
        space (its preprocessing is then ``obs.float()``), a head of ``Linear`` layers with a
        ``ReLU`` between consecutive ones, and no module hooks.
        """
        if type(q_net) is not QNetwork or type(q_net.features_extractor) is not FlattenExtractor:
            return None
        space = q_net.observation_space
        if not (isinstance(space, spaces.Box) and len(space.shape) == 1):
            return None
        if any(_has_hooks(m) for m in q_net.modules()):
            return None
        layers = list(q_net.q_net)
        linears = layers[0::2]
        if not linears or any(type(m) is not nn.Linear for m in linears):
            return None
        if len(layers) != 2 * len(linears) - 1 or any(type(m) is not nn.ReLU for m in layers[1::2]):
            return None
        return cls([m.weight for m in linears], [m.bias for m in linears])

    def forward(self, obs: th.Tensor, keep_rows: int = 0) -> tuple[th.Tensor, list[th.Tensor]]:
        """Q-values ``(batch, n_actions)`` of ``obs`` ``(batch, d)``, as ``QNetwork.forward``.

        Call under ``th.no_grad()`` or ``th.inference_mode()``. With ``keep_rows = k > 0``,
        also returns the first ``k`` rows of each hidden layer's ReLU output (with the first
        ``k`` observations, what :meth:`backward` needs); else an empty list.
        """
        x = obs if obs.dtype is th.float32 else obs.float()
        hidden = []
        for weight, bias in self._hidden:
            x = th.relu_(F.linear(x, weight, bias))
            if keep_rows:
                hidden.append(x[:keep_rows])
        return F.linear(x, *self._out), hidden

    def greedy(self, obs: th.Tensor) -> th.Tensor:
        """``argmax_a Q(obs, a)``, shape ``(batch,)``, for ``obs`` ``(batch, d)`` (no grad)."""
        x = obs if obs.dtype is th.float32 else obs.float()
        for weight, bias in self._hidden:
            x = th.relu_(F.linear(x, weight, bias))
        return F.linear(x, *self._out).argmax(dim=1)

    def flat_grad(self) -> th.Tensor:
        """One tensor holding every parameter's ``.grad`` (each ``.grad`` a view of it), made
        anew if a ``.grad`` was replaced since. Call outside ``th.inference_mode``, so that
        autograd may still accumulate into the views."""
        if self._flat_grad is None or any(
            p.grad is not g for p, g in zip(self.parameters, self._grad_views, strict=True)
        ):
            first = self.parameters[0]
            flat = th.zeros(
                sum(p.numel() for p in self.parameters), dtype=first.dtype, device=first.device
            )
            views = flat.split([p.numel() for p in self.parameters])
            self._grad_views = [v.view_as(p) for v, p in zip(views, self.parameters, strict=True)]
            for p, g in zip(self.parameters, self._grad_views, strict=True):
                p.grad = g
            self._flat_grad = flat
        return self._flat_grad

    def backward(self, grad_q: th.Tensor, inputs: list[th.Tensor]) -> None:
        """Write ``d loss / d parameter`` into each parameter's ``.grad`` (see :meth:`flat_grad`).

        :param grad_q: ``d loss / d Q``, shape ``(batch, n_actions)``.
        :param inputs: each ``Linear``'s input for the batch: the observations, then the
            hidden ReLU outputs (``forward(..., keep_rows=batch)``).
        """
        grad = grad_q
        for i in range(len(self.weights) - 1, -1, -1):
            x, weight, bias = inputs[i], self.weights[i], self.biases[i]
            th.mm(grad.t(), x, out=weight.grad)
            if bias is not None:
                th.sum(grad, dim=0, out=bias.grad)
            if i > 0:
                # x is the previous layer's ReLU output: autograd's ReLU backward.
                grad = _threshold_backward(grad.mm(weight), x, 0)


def clip_flat_grad_(flat_grad: th.Tensor, max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_`` on gradients held in one tensor, in place, without a
    host synchronisation: ``g *= min(max_norm / (‖g‖₂ + 1e-6), 1)``.

    The factor is computed as torch computes it; only the norm is summed in another order
    (torch takes the norm of the per-tensor norms). So where the gradients are not clipped
    (the factor is 1) the result is bitwise torch's, and where they are, the factor may differ
    from torch's in its last bit.
    """
    total = th.linalg.vector_norm(flat_grad, 2.0)
    flat_grad.mul_(total.add_(1e-6).reciprocal_().mul_(max_norm).clamp_(max=1.0))


def clip_grad_norm_(grads: list[th.Tensor], max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_(params, max_norm)`` on gradients of one device and dtype.

    The same ops: ``total = ‖(‖g‖₂ for g in grads)‖₂``, then every ``g *= min(max_norm /
    (total + 1e-6), 1)``, in place and without a host synchronisation.
    """
    norms = th._foreach_norm(grads, 2.0)
    total = th.linalg.vector_norm(th.stack(norms), 2.0)
    th._foreach_mul_(grads, th.clamp(max_norm / (total + 1e-6), max=1.0))


class FusedAdam:
    """Steps an existing ``torch.optim.Adam`` (or ``AdamW``) with PyTorch's fused kernel.

    The maths is Adam's and the state the optimizer's own (``step``, ``exp_avg``,
    ``exp_avg_sq``, ``max_exp_avg_sq``, created as ``Adam`` would; the ``step`` counts are
    0-d views of one tensor), so ``state_dict`` and ``optimizer.step()`` stay valid; results
    agree with the default (for-loop) kernel to rounding (~1e-9 on the parameters after 50
    steps). It reads the learning rate and the other hyperparameters from the parameter group
    at every step; see :meth:`is_current`.
    """

    def __init__(self, optimizer: th.optim.Adam) -> None:
        self.optimizer = optimizer
        self._param_groups = optimizer.param_groups
        self._state = optimizer.state
        group = optimizer.param_groups[0]
        self.params: list[th.Tensor] = list(group["params"])
        self.group = group
        states = [optimizer.state[p] for p in self.params]
        self._states = states
        for p, state in zip(self.params, states, strict=True):
            if len(state) == 0:  # Adam's lazy initialisation (non-fused, non-capturable)
                state["step"] = th.tensor(0.0, dtype=th.get_default_dtype())
                state["exp_avg"] = th.zeros_like(p, memory_format=th.preserve_format)
                state["exp_avg_sq"] = th.zeros_like(p, memory_format=th.preserve_format)
                if group["amsgrad"]:
                    state["max_exp_avg_sq"] = th.zeros_like(p, memory_format=th.preserve_format)
        self.exp_avgs = [s["exp_avg"] for s in states]
        self.exp_avg_sqs = [s["exp_avg_sq"] for s in states]
        self.max_exp_avg_sqs = [s["max_exp_avg_sq"] for s in states] if group["amsgrad"] else []
        # The step counts become the elements of one tensor (each state's "step" a 0-d view
        # of it, which Adam's own step increments alone): one add_ counts a step for all.
        self._steps = th.stack([s["step"] for s in states])
        self.steps = list(self._steps.unbind(0))
        for state, step in zip(states, self.steps, strict=True):
            state["step"] = step

    @staticmethod
    def applies(optimizer: th.optim.Optimizer) -> bool:
        """Whether the fused step is exactly ``optimizer.step()`` (to rounding).

        It is for an ``Adam``/``AdamW`` with one parameter group of float32/float64 CPU
        tensors, not ``differentiable`` or ``capturable``, with no step hooks and no
        ``grad_scale``/``found_inf``. (On CUDA, ``Adam`` already defaults to its foreach kernel.)
        """
        if not isinstance(optimizer, th.optim.Adam) or len(optimizer.param_groups) != 1:
            return False
        group = optimizer.param_groups[0]
        params = group["params"]
        if group["differentiable"] or group["capturable"] or not params:
            return False
        if optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks:
            return False
        if optim_module._global_optimizer_pre_hooks or optim_module._global_optimizer_post_hooks:
            return False
        if (
            getattr(optimizer, "grad_scale", None) is not None
            or getattr(optimizer, "found_inf", None) is not None
        ):
            return False
        dtype = params[0].dtype
        return dtype in (th.float32, th.float64) and all(
            p.device.type == "cpu" and p.dtype == dtype for p in params
        )

    @classmethod
    def of(cls, optimizer: th.optim.Optimizer) -> FusedAdam | None:
        """A ``FusedAdam`` for ``optimizer``, or ``None`` unless :meth:`applies`."""
        return cls(optimizer) if cls.applies(optimizer) else None  # type: ignore[arg-type]

    def is_current(self, optimizer: th.optim.Optimizer) -> bool:
        """Whether this still steps ``optimizer`` as built (``load_state_dict`` replaces the
        optimizer's state and groups, a parameter's state may have been replaced, and step
        hooks may have been added since)."""
        return (
            optimizer is self.optimizer
            and optimizer.param_groups is self._param_groups
            and optimizer.state is self._state
            and all(self._state.get(p) is s for p, s in zip(self.params, self._states, strict=True))
            and not (optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks)
            and not (
                optim_module._global_optimizer_pre_hooks
                or optim_module._global_optimizer_post_hooks
            )
        )

    def step(self, grads: list[th.Tensor]) -> None:
        """One Adam step with ``grads`` (one per parameter, in the group's order)."""
        group = self.group
        beta1, beta2 = group["betas"]
        self._steps.add_(1)
        fused = th._fused_adamw_ if group["decoupled_weight_decay"] else th._fused_adam_
        fused(
            self.params,
            grads,
            self.exp_avgs,
            self.exp_avg_sqs,
            self.max_exp_avg_sqs,
            self.steps,
            amsgrad=group["amsgrad"],
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
            grad_scale=None,
            found_inf=None,
        )


SAMPLED_BUFFERS: tuple[type[ReplayBuffer], ...] = (
    ReplayBuffer, NStepReplayBuffer, CompactReplayBuffer, CompactNStepReplayBuffer,
)  # fmt: skip
"""The replay buffer classes :class:`ReplaySampler` samples (exactly these, no subclass)."""


class ReplaySampler:
    """``ReplayBuffer.sample(batch_size)`` into preallocated arrays, for a flat ``Box`` buffer
    (SB3's ``ReplayBuffer``, or its ``NStepReplayBuffer`` with n-step returns).

    Draws the same indices from NumPy's global RNG in the same order as SB3
    (``randint(0, upper, batch_size)``, then ``randint(0, n_envs, batch_size)``), so a seeded
    run samples the same batches, and gathers the same rows. The tensors returned share memory
    with the arrays and are overwritten by the next :meth:`sample`.
    """

    def __init__(self, buffer: ReplayBuffer, batch_size: int) -> None:
        self.buffer = buffer
        self.batch_size = batch_size
        n = batch_size
        dim = buffer.observations.shape[-1]
        # samples in the observation space's dtype (a compact buffer stores another)
        self._obs = np.empty((2 * n, dim), dtype=buffer.observation_space.dtype)
        self._stored_obs = (
            None
            if buffer.observations.dtype == self._obs.dtype
            else np.empty((2 * n, dim), dtype=buffer.observations.dtype)
        )
        self._actions = np.empty((n, buffer.actions.shape[-1]), dtype=buffer.actions.dtype)
        self._rewards = np.empty((n, 1), dtype=buffer.rewards.dtype)
        self._bootstrap = np.empty((n, 1), dtype=buffer.dones.dtype)
        self._timeouts = np.empty((n, 1), dtype=buffer.timeouts.dtype)
        self._obs_halves = (self._obs[:n], self._obs[n:])
        obs = th.from_numpy(self._obs)
        self._tensors = (
            obs,
            obs[:n],
            obs[n:],
            *(th.from_numpy(a) for a in (self._actions, self._rewards, self._bootstrap)),
        )
        self._sources: tuple[np.ndarray | None, ...] = (None,) * 6
        self._flat: tuple[np.ndarray, ...] = ()
        self._n_step: tuple[np.ndarray, ...] | None = None
        if isinstance(buffer, NStepReplayBuffer):
            self._n_step = (
                *discount_tables(buffer.gamma, buffer.n_steps),
                np.empty((n, 1), dtype=buffer.rewards.dtype),  # the sampled dones
                np.empty((n, 1), dtype=buffer.rewards.dtype),  # the bootstrap discounts
            )

    @classmethod
    def of(cls, buffer: ReplayBuffer | None, batch_size: int) -> ReplaySampler | None:
        """A sampler for ``buffer``, or ``None`` unless it is a plain SB3 ``ReplayBuffer`` or
        ``NStepReplayBuffer`` or their compact forms (:mod:`reef_sb3.ddqn.compact`; no other
        subclass, nor the HER buffers; ``n_steps`` at most
        :data:`~reef_sb3.ddqn.n_step.MAX_N_STEPS`) on the CPU, of 1-D observations, without
        ``optimize_memory_usage``."""
        if (
            type(buffer) not in SAMPLED_BUFFERS
            or getattr(buffer, "n_steps", 1) > MAX_N_STEPS
            or buffer.optimize_memory_usage
            or th.device(buffer.device).type != "cpu"
        ):
            return None
        if (
            buffer.observations.ndim != 3
            or buffer.next_observations.shape != buffer.observations.shape
            or not all(a.flags.c_contiguous for a in cls._arrays(buffer))
        ):
            return None
        return cls(buffer, batch_size)

    @staticmethod
    def _arrays(buffer: ReplayBuffer) -> tuple[np.ndarray, ...]:
        return (
            buffer.observations,
            buffer.next_observations,
            buffer.actions,
            buffer.rewards,
            buffer.dones,
            buffer.timeouts,
        )

    def _flat_views(self) -> tuple[np.ndarray, ...]:
        """The buffer's arrays as ``(buffer_size * n_envs, ...)`` views (re-made if replaced)."""
        buf, (obs, next_obs, actions, rewards, dones, timeouts) = self.buffer, self._sources
        if not (
            buf.observations is obs
            and buf.next_observations is next_obs
            and buf.actions is actions
            and buf.rewards is rewards
            and buf.dones is dones
            and buf.timeouts is timeouts
        ):
            sources = self._arrays(buf)
            if not all(a.flags.c_contiguous for a in sources):  # reshape would copy
                raise RuntimeError(
                    "the replay buffer's arrays were replaced by non-contiguous ones"
                )
            rows = buf.buffer_size * buf.n_envs
            self._flat = tuple(a.reshape(rows, -1) for a in sources)
            self._sources = sources
        return self._flat

    def sample(self, gamma: float) -> tuple[th.Tensor, ...]:
        """One batch, as SB3's ``_get_samples`` computes it.

        :param gamma: the discount of the bootstrap term.
        :return: ``obs_pair (2 * batch, d)`` (the observations, then the next observations),
            its two halves ``obs`` and ``next_obs`` (views), ``actions (batch, action_dim)``,
            ``rewards (batch, 1)`` and ``bootstrap (batch, 1) = (1 - done) * gamma``, with
            ``done`` the sampled dones that are not time-outs (the factor of ``Q(s', ·)`` in
            SB3's target, computed in float32 as there).
        """
        buf, n = self.buffer, self.batch_size
        upper = buf.buffer_size if buf.full else buf.pos
        if self._n_step is not None:
            return self._sample_n_step(np.random.randint(0, upper, size=n))  # noqa: NPY002
        flat = np.random.randint(0, upper, size=n)  # noqa: NPY002  (SB3's global RNG)
        if buf.n_envs > 1:  # (with one env, SB3's randint(0, 1) draws nothing from the RNG)
            flat = flat * buf.n_envs + np.random.randint(0, high=buf.n_envs, size=(n,))  # noqa: NPY002
        obs, next_obs, actions, rewards, dones, timeouts = self._flat_views()
        self._gather(obs, next_obs, flat, flat)
        actions.take(flat, axis=0, out=self._actions)
        rewards.take(flat, axis=0, out=self._rewards)
        dones.take(flat, axis=0, out=self._bootstrap)
        timeouts.take(flat, axis=0, out=self._timeouts)
        # done = dones * (1 - timeouts); bootstrap = (1 - done) * gamma
        np.subtract(1, self._timeouts, out=self._timeouts)
        np.multiply(self._bootstrap, self._timeouts, out=self._bootstrap)
        np.subtract(1, self._bootstrap, out=self._bootstrap)
        np.multiply(self._bootstrap, gamma, out=self._bootstrap)
        return self._tensors

    def _gather(
        self, obs: np.ndarray, next_obs: np.ndarray, rows: np.ndarray, next_rows: np.ndarray
    ) -> None:
        """The observation rows ``rows`` and next-observation rows ``next_rows`` of the flat
        views into the batch's two halves (through the storage dtype, then cast: exact for
        a compact buffer's integral values)."""
        n = self.batch_size
        if self._stored_obs is None:
            obs.take(rows, axis=0, out=self._obs_halves[0])
            next_obs.take(next_rows, axis=0, out=self._obs_halves[1])
        else:
            obs.take(rows, axis=0, out=self._stored_obs[:n])
            next_obs.take(next_rows, axis=0, out=self._stored_obs[n:])
            np.copyto(self._obs, self._stored_obs)

    def _sample_n_step(self, rows: np.ndarray) -> tuple[th.Tensor, ...]:
        """The n-step batch of ``NStepReplayBuffer._get_samples(rows)``: ``rewards`` are the
        n-step returns and ``bootstrap = (1 - done) * gamma^m`` (``m`` steps summed)."""
        buf = self.buffer
        cols = np.random.randint(0, buf.n_envs, size=rows.shape)  # noqa: NPY002  (as SB3)
        reward_discounts, bootstrap_discounts, dones, discounts = self._n_step  # type: ignore[misc]
        last = np.empty_like(rows)
        n_step_sums(
            rows, cols, (buf.pos - 1) % buf.buffer_size, buf.rewards, buf.dones, buf.timeouts,
            reward_discounts, bootstrap_discounts, last, self._rewards, dones, discounts,
        )  # fmt: skip
        obs, next_obs, actions = self._flat_views()[:3]
        self._gather(obs, next_obs, rows * buf.n_envs + cols, last * buf.n_envs + cols)
        actions.take(rows * buf.n_envs + cols, axis=0, out=self._actions)
        # SB3's target: rewards + (1 - dones) * discounts * Q'
        np.subtract(1, dones, out=self._bootstrap)
        np.multiply(self._bootstrap, discounts, out=self._bootstrap)
        return self._tensors


class LeanQPolicy:
    """Mixin for SB3's DQN policies (before ``DQNPolicy`` or a subclass of it in the bases):
    their ``set_training_mode`` and ``predict``, with less Python per call.

    - ``set_training_mode(mode)`` sets ``training`` on the policy and on every module of
      ``q_net`` (what ``DQNPolicy.set_training_mode`` sets by ``Module.train``; not on
      ``q_net_target``, as there) directly, where no module overrides ``train``;
    - ``predict`` of a NumPy observation ``(d,)`` or ``(n, d)`` by a plain-MLP ``q_net``
      (:meth:`MlpQ.from_q_net`) on the CPU is ``argmax_a Q(obs, a)`` from the layers (the
      kernels of ``QNetwork.forward``), shaped as ``BasePolicy.predict`` returns it: ``()`` or
      ``(n,)`` int64. Other observations (other shapes: ``BasePolicy.predict``'s error) and
      networks go to ``BasePolicy.predict``.

    Which applies is decided for the current ``q_net`` when first needed, and again when
    ``q_net`` is replaced; modules or hooks added inside ``q_net`` later are not seen.
    """

    q_net: QNetwork
    training: bool
    _lean_view: _LeanView | None = None  # (then an instance attribute)

    def _lean(self) -> _LeanView:
        view = self._lean_view
        # (q_net from the module dict: the attribute goes through Module.__getattr__, ~0.7 us)
        if view is None or view.q_net is not self._modules.get("q_net"):  # type: ignore[attr-defined]
            view = self._lean_view = _LeanView(self)  # type: ignore[misc]
        return view

    def set_training_mode(self, mode: bool) -> None:
        """Train (``True``) or eval (``False``) mode, as ``DQNPolicy.set_training_mode``."""
        modules = self._lean().modules
        if modules is None or type(mode) is not bool:  # (Module.train's error for a non-bool)
            super().set_training_mode(mode)  # type: ignore[misc]
            return
        for module in modules:  # `training` is an instance attribute (set by Module.__init__)
            module.__dict__["training"] = mode

    def greedy_net(self, obs_dim: int) -> MlpQ | None:
        """The plain-MLP ``q_net`` (:class:`MlpQ`) whose ``greedy`` is this policy's
        deterministic ``predict`` of NumPy observations ``(n, obs_dim)``, with the policy put in
        eval mode as ``predict`` leaves it; ``None`` where ``predict`` takes another path."""
        view = self._lean()
        if view.greedy is None or view.obs_dim != obs_dim:
            return None
        if self.training:
            self.set_training_mode(False)
        return view.greedy

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action(s) and ``state``, as ``BasePolicy.predict`` (class docstring)."""
        if type(observation) is np.ndarray:
            view = self._lean()
            if view.greedy is not None and (
                observation.ndim in (1, 2) and observation.shape[-1] == view.obs_dim
            ):
                if self.training:  # BasePolicy.predict leaves the policy in eval mode
                    self.set_training_mode(False)
                # th.inference_mode() is this guard behind a Python context manager (~3 us)
                with th._C._InferenceMode(True):
                    obs = th.as_tensor(observation)
                    actions = view.greedy.greedy(obs if observation.ndim == 2 else obs[None])
                actions_np = actions.numpy()
                return (actions_np if observation.ndim == 2 else actions_np.squeeze(0)), state
        return super().predict(observation, state, episode_start, deterministic)  # type: ignore[misc]


class _LeanView:
    """What :class:`LeanQPolicy` needs of a policy's current ``q_net``.

    - ``modules``: the policy and ``q_net``'s modules, whose ``training`` flags
      ``DQNPolicy.set_training_mode`` sets, or ``None`` where that method would do more (the
      policy's next ``set_training_mode`` is not ``DQNPolicy``'s, ``q_net``'s not
      ``BasePolicy``'s, or a module overrides ``train``);
    - ``greedy``: ``q_net`` as :class:`MlpQ` if it is one with its parameters on the CPU, else
      ``None``; ``obs_dim`` its input size.
    """

    def __init__(self, policy: LeanQPolicy) -> None:
        q_net = self.q_net = policy.q_net
        modules = [policy, *q_net.modules()]
        sb3_modes = (
            super(LeanQPolicy, policy).set_training_mode.__func__ is DQNPolicy.set_training_mode
            and type(q_net).set_training_mode is BasePolicy.set_training_mode
            and all(type(m).train is nn.Module.train for m in modules[1:])
        )
        self.modules = modules if sb3_modes else None
        net = MlpQ.from_q_net(q_net)
        on_cpu = net is not None and all(p.device.type == "cpu" for p in net.parameters)
        self.greedy = net if on_cpu else None
        self.obs_dim = net.weights[0].shape[1] if net is not None else 0
