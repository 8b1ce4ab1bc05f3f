"""N expert Q-networks as one stacked network: weights (N, in, out), batched with
``torch.baddbmm``, and per-expert gradient clipping (for :class:`reef_sb3.BatchedExperts`)."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

from reef_sb3.ddqn import DDQN
from reef_sb3.ddqn.lean import FusedAdam

__all__ = ["StackedQNetwork", "StackedQPolicy", "batched_target", "clip_grad_norm_per_expert"]


def batched_target(algo: type) -> str | None:
    """The TD target the batched trainer computes for expert class ``algo``.

    :return: ``"double"`` for :class:`reef_sb3.DDQN` (and subclasses that keep its
        ``compute_target``), ``"max"`` for SB3's ``DQN`` (and subclasses that keep its
        ``train``), None for anything else (e.g. QR-DQN), which cannot be batched.
    """
    if not isinstance(algo, type):
        return None
    if issubclass(algo, DDQN):
        return "double" if algo.compute_target is DDQN.compute_target else None
    if issubclass(algo, DQN):
        return "max" if algo.train is DQN.train else None
    return None


def clip_grad_norm_per_expert(parameters: Sequence[th.Tensor], max_norm: float) -> th.Tensor:
    """SB3's ``clip_grad_norm_(expert.parameters(), max_norm)`` for each expert at once.

    :param parameters: stacked parameters whose first dimension is the expert (with ``.grad``).
    :param max_norm: largest allowed L2 norm of one expert's whole gradient.
    :return: (N,) the experts' gradient norms before clipping.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    norms = th.stack([th.linalg.vector_norm(g, dim=tuple(range(1, g.dim()))) for g in grads])
    total = th.linalg.vector_norm(norms, dim=0)  # (N,), as torch: the norm of the norms
    coef = th.clamp(max_norm / (total + 1e-6), max=1.0)
    for g in grads:
        g.mul_(coef.view(-1, *([1] * (g.dim() - 1))))
    return total


# --------------------------------------------------------------------------------------------
# Stacked networks
# --------------------------------------------------------------------------------------------
def _mlp_layers(q_net: nn.Module, name: str) -> tuple[list[nn.Linear], nn.Module | None]:
    """The linear layers and the activation of an SB3 ``QNetwork`` MLP on flat inputs.

    :raises ValueError: another features extractor or an MLP of another shape.
    """
    if not isinstance(getattr(q_net, "features_extractor", None), FlattenExtractor):
        raise ValueError(
            f"{name}: batched experts need SB3's MlpPolicy on flat observations (a "
            f"FlattenExtractor), got {type(getattr(q_net, 'features_extractor', None)).__name__}"
        )
    modules = list(q_net.q_net)
    linears, activations = modules[0::2], modules[1::2]
    if (
        not all(isinstance(m, nn.Linear) and m.bias is not None for m in linears)
        or len(activations) != len(linears) - 1
        or len({type(a) for a in activations}) > 1
    ):
        raise ValueError(
            f"{name}: batched experts need an MLP of biased Linear layers with one activation "
            f"type between them (SB3's create_mlp), got {q_net.q_net}"
        )
    return linears, (activations[0] if activations else None)


class StackedQNetwork(nn.Module):
    """N MLP Q-networks of one architecture, evaluated together with batched matmuls.

    Layer ``l`` of expert ``i`` is ``weights[l][i]`` (in_l, out_l) (the transpose of its
    ``nn.Linear.weight``) and ``biases[l][i]`` (1, out_l). :meth:`forward` maps observations
    (N, batch, obs_dim) to Q-values (N, batch, n_actions): row block ``i`` goes through
    expert ``i``.

    :param weights: per layer, (N, in, out) tensors.
    :param biases: per layer, (N, 1, out) tensors.
    :param activation: the element-wise activation between layers (None for one layer).
    """

    def __init__(
        self,
        weights: Sequence[th.Tensor],
        biases: Sequence[th.Tensor],
        activation: nn.Module | None,
    ) -> None:
        super().__init__()
        self.weights = nn.ParameterList([nn.Parameter(w) for w in weights])
        self.biases = nn.ParameterList([nn.Parameter(b) for b in biases])
        self.activation = activation
        # The same Parameter objects as a plain tuple: indexing a ParameterList costs more
        # than the forward pass of one observation per expert (load_state_dict and .to()
        # update the parameters in place, so the tuple stays theirs).
        self._layers = tuple(zip(self.weights, self.biases, strict=True))

    @classmethod
    def from_q_nets(cls, q_nets: Sequence[nn.Module]) -> StackedQNetwork:
        """Stack copies of SB3 ``QNetwork`` parameters (all of one architecture)."""
        layers = [_mlp_layers(q, f"expert {i}") for i, q in enumerate(q_nets)]
        shapes = [[tuple(lin.weight.shape) for lin in linears] for linears, _ in layers]
        if any(s != shapes[0] for s in shapes):
            raise ValueError(f"the experts' Q-networks differ in shape: {shapes}")
        with th.no_grad():
            weights = [
                th.stack([linears[j].weight.t() for linears, _ in layers]).contiguous()
                for j in range(len(shapes[0]))
            ]
            biases = [
                th.stack([linears[j].bias[None] for linears, _ in layers]).contiguous()
                for j in range(len(shapes[0]))
            ]
        return cls(weights, biases, copy.deepcopy(layers[0][1]))

    @property
    def n_experts(self) -> int:
        """N, the number of stacked networks."""
        return int(self.weights[0].shape[0])

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """Q-values (N, batch, n_actions) of observations (N, batch, obs_dim)."""
        x = obs
        last = len(self._layers) - 1
        for j, (w, b) in enumerate(self._layers):
            x = th.baddbmm(b, x, w)
            if j < last and self.activation is not None:
                x = self.activation(x)
        return x

    def expert_tensors(self, index: int, tensors: Sequence[th.Tensor]) -> list[th.Tensor]:
        """Expert ``index``'s slices of per-parameter stacked tensors (parameters, or Adam
        moments of the same shapes), in its ``q_net.parameters()`` order and layout."""
        out = []
        for j, tensor in enumerate(tensors):
            piece = tensor[index]
            out.append(piece.t() if j % 2 == 0 else piece[0])
        return out

    def stacked_parameters(self) -> list[nn.Parameter]:
        """The parameters in an expert's ``q_net.parameters()`` order: W0, b0, W1, b1, ..."""
        out: list[nn.Parameter] = []
        for w, b in zip(self.weights, self.biases, strict=True):
            out += [w, b]
        return out

    @th.no_grad()
    def copy_to(self, q_nets: Sequence[nn.Module]) -> None:
        """Write expert ``i``'s parameters into ``q_nets[i]`` (SB3 ``QNetwork``)."""
        stacked = self.stacked_parameters()
        for i, q_net in enumerate(q_nets):
            for param, value in zip(
                q_net.parameters(), self.expert_tensors(i, stacked), strict=True
            ):
                param.copy_(value)


class StackedQPolicy(nn.Module):
    """What ``BatchedExperts.policy`` holds: the stacked online and target networks and the
    Adam optimizer over the online network's stacked parameters.

    :param q_net: online networks.
    :param q_net_target: target networks (same shapes).
    :param optimizer_kwargs: ``torch.optim.Adam`` arguments (``lr``, ``betas``, ``eps``,
        ``weight_decay``, ``amsgrad``), those of the experts' own optimizers.
    """

    def __init__(
        self,
        q_net: StackedQNetwork,
        q_net_target: StackedQNetwork,
        optimizer_kwargs: dict[str, Any],
    ) -> None:
        super().__init__()
        self.q_net = q_net
        self.q_net_target = q_net_target
        self.q_net_target.requires_grad_(False)
        params = q_net.stacked_parameters()
        self.optimizer: th.optim.Optimizer
        try:  # one fused kernel for all parameters: about 2.5x faster than foreach on CPU
            self.optimizer = th.optim.Adam(params, fused=True, **optimizer_kwargs)
        except RuntimeError:  # a device without fused Adam
            self.optimizer = th.optim.Adam(params, **optimizer_kwargs)
        self._fused: FusedAdam | None = None

    def optimizer_step(self) -> None:
        """``self.optimizer.step()`` with the parameters' ``.grad``: while the optimizer is a
        fused ``Adam`` (as built here) that :class:`reef_sb3.ddqn.lean.FusedAdam` applies to
        (CPU, no step hooks, the same state), its fused kernel called directly -- the kernel
        ``Adam(fused=True).step()`` calls, on the same tensors, so bitwise the same step,
        without ``Optimizer.step``'s per-call work (about 50 us, a tenth of a grid MoE update).
        Any other optimizer (also one assigned to ``self.optimizer``) takes its own ``step``."""
        fused = self._fused
        if fused is None or not fused.is_current(self.optimizer):
            fused_adam = self.optimizer.param_groups[0].get("fused") is True
            fused = self._fused = FusedAdam.of(self.optimizer) if fused_adam else None
        if fused is None or any(p.grad is None for p in fused.params):
            self.optimizer.step()
        else:
            fused.step([p.grad for p in fused.params])  # type: ignore[arg-type]

    def set_training_mode(self, mode: bool) -> None:
        """Train (True) or eval (False) mode, as SB3's ``BasePolicy.set_training_mode``
        (``Module.train``): ``training`` set on the policy and each of its modules directly
        where none overrides ``train`` (it is called twice per rollout, and ``Module.train``
        walks the module tree)."""
        children = tuple(self._modules.values())
        cached = self.__dict__.get("_plain_modules")
        if cached is None or cached[0] != children:  # listed again if a network is replaced
            listed = list(self.modules())
            plain = all(type(m).train is nn.Module.train for m in listed)
            cached = self.__dict__["_plain_modules"] = (children, listed if plain else [])
        modules = cached[1]
        if not modules or type(mode) is not bool:
            self.train(mode)
            return
        for module in modules:
            module.__dict__["training"] = mode


# --------------------------------------------------------------------------------------------
# Replay buffer
# --------------------------------------------------------------------------------------------
