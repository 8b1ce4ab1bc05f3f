"""The exported policies as torch modules, ready for ``torch.onnx.export`` and ``torch.jit.script``.

Both take the flat observation of :class:`reef_sb3.ContextObservation`, ``obs`` (batch, width)
float32 with ``width = n_obs + context_dim`` (the context last), and return the greedy action,
(batch,) int64:

- :class:`GreedyQ` -- cDDQN (any DQN-like SB3 model with an MLP ``QNetwork``):
  ``argmax_a Q(obs, a)``;
- :class:`GreedyMixture` -- a :class:`~reef_sb3.moe.MixtureOfExperts`: its ``"nearest"``
  dispatch (:meth:`~reef_sb3.moe.MixtureOfExperts.dispatch_contexts`) and every expert's
  network, stacked, in one module.

Their ``forward`` checks the input's rank, width and dtype (the ``raise`` survives
``torch.jit.script``; in an ONNX graph, whose width is fixed, it is a no-op).
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Sequence

import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.dqn.policies import QNetwork
from torch import nn

__all__ = [
    "ExportError",
    "GreedyMixture",
    "GreedyQ",
    "StackedLinear",
    "check_observation",
    "mlp_head",
    "tensors_sha256",
    "weights_sha256",
]


class ExportError(ValueError):
    """A model, run folder or request that cannot be exported (the message says why)."""


def check_observation(obs: th.Tensor, width: int, layout: str) -> None:
    """Raise ``ValueError`` unless ``obs`` is a (batch, width) float32 tensor.

    :param layout: the expected layout in words, for the message.
    """
    if obs.dim() != 2 or obs.shape[1] != width:
        raise ValueError(
            f"observation of shape {list(obs.shape)}, expected (batch, {width}): {layout}"
        )
    if obs.dtype != th.float32:
        raise ValueError(f"observation of dtype {obs.dtype}, expected float32")


def mlp_head(model: object, what: str = "the model") -> nn.Sequential:
    """The ``Linear``/activation stack of a DQN-like model's ``q_net`` (SB3 ``MlpPolicy``).

    SB3's ``QNetwork.forward`` is ``q_net(flatten(obs.float()))``; on a flat float32
    observation that is the stack alone.

    :raises ExportError: no SB3 ``QNetwork`` with a ``FlattenExtractor`` over a 1-D
        observation, or a head that is not a ``Sequential`` starting with a ``Linear``.
    """
    q_net = getattr(model, "q_net", None)
    if not isinstance(q_net, QNetwork):
        raise ExportError(
            f"{what} ({type(model).__name__}) has no SB3 QNetwork `q_net`; only DQN-like "
            "models (reef_sb3.DDQN, DQN) and mixtures of them can be exported"
        )
    shape = q_net.observation_space.shape
    if not isinstance(q_net.features_extractor, FlattenExtractor) or len(shape or ()) != 1:
        raise ExportError(
            f"{what} needs MlpPolicy on a flat observation, got a "
            f"{type(q_net.features_extractor).__name__} on shape {shape}"
        )
    head = q_net.q_net
    if not isinstance(head, nn.Sequential) or not isinstance(head[0], nn.Linear):
        raise ExportError(f"{what}: q_net.q_net must be a Sequential starting with a Linear")
    return head


class GreedyQ(nn.Module):
    """``obs`` (batch, width) float32 -> ``argmax_a Q(obs, a)`` (batch,) int64.

    :param head: the Q-network's ``Linear``/activation stack (:func:`mlp_head`); copied.
    :param width: the observation width (``n_obs + context_dim``).
    :param layout: the observation layout in words (for the width error).
    """

    def __init__(self, head: nn.Sequential, width: int, layout: str) -> None:
        super().__init__()
        self.q_net = copy.deepcopy(head).cpu().float().eval().requires_grad_(False)
        self.width = int(width)
        self.layout = str(layout)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        check_observation(obs, self.width, self.layout)
        return self.q_net(obs).argmax(dim=1)


class StackedLinear(nn.Module):
    """One ``Linear`` layer of each of ``n_experts`` networks, applied row by row with the
    layer of the row's expert, then the shared activation.

    Buffers: ``weight`` (n_experts, in, out) (each expert's ``Linear.weight`` transposed) and
    ``bias`` (n_experts, 1, out) (zeros for a layer without bias).

    :param layers: the experts' ``Linear`` layers, all of one shape, in expert order.
    :param activation: the module after the layer (``nn.Identity()`` for none); copied.
    """

    def __init__(self, layers: Sequence[nn.Linear], activation: nn.Module) -> None:
        super().__init__()
        weight = th.stack([layer.weight.detach().cpu().float().T for layer in layers])
        bias = th.stack(
            [
                th.zeros(layer.out_features)
                if layer.bias is None
                else layer.bias.detach().cpu().float()
                for layer in layers
            ]
        )
        self.register_buffer("weight", weight.contiguous())
        self.register_buffer("bias", bias[:, None, :].contiguous())
        self.activation = copy.deepcopy(activation)

    def forward(self, x: th.Tensor, experts: th.Tensor) -> th.Tensor:
        """``x`` (batch, 1, in), ``experts`` (batch,) int64 -> (batch, 1, out).

        Memory: one expert's layer per row (``index_select``), so a batch costs its size times
        one expert's parameters; the on-board batch is 1.
        """
        weight = th.index_select(self.weight, 0, experts)
        bias = th.index_select(self.bias, 0, experts)
        return self.activation(th.matmul(x, weight) + bias)


def _layer_groups(head: nn.Sequential) -> list[tuple[nn.Linear, list[nn.Module]]]:
    """``head`` as ``[(Linear, [the modules after it up to the next Linear]), ...]``."""
    groups: list[tuple[nn.Linear, list[nn.Module]]] = []
    for module in head:
        if isinstance(module, nn.Linear):
            groups.append((module, []))
        else:
            groups[-1][1].append(module)
    return groups


def _signature(head: nn.Sequential) -> list[tuple[tuple[int, ...], list[str]]]:
    """Weight shapes and activation types of ``head``, to compare the experts."""
    groups = _layer_groups(head)
    return [(tuple(lin.weight.shape), [type(m).__name__ for m in acts]) for lin, acts in groups]


def _activation(modules: list[nn.Module], where: str) -> nn.Module:
    """The modules between two ``Linear`` layers as one parameter-free module."""
    if any(True for m in modules for _ in m.parameters()):
        raise ExportError(f"{where}: activations with parameters cannot be shared")
    if not modules:
        return nn.Identity()
    return modules[0] if len(modules) == 1 else nn.Sequential(*modules)


class GreedyMixture(nn.Module):
    """A mixture's dispatch and its experts: ``obs`` (batch, width) -> (batch,) int64.

    Dispatch, as :meth:`MixtureOfExperts.dispatch_contexts` under ``"nearest"``: the context
    ``c = obs[:, -context_dim:]`` and the training contexts in float64, Euclidean distances
    (no normalisation), and the first expert (task order) whose distance is within
    ``tie_atol`` of the smallest. Then the chosen expert's greedy action.

    Buffers: ``contexts`` (1, n_experts, context_dim) float64 (the float32 training contexts,
    exactly), and each :class:`StackedLinear`'s ``weight``/``bias``.

    :param contexts: (n_experts, context_dim) training contexts, in task order.
    :param heads: the experts' Q-network stacks (:func:`mlp_head`), in the same order; they
        must share their architecture.
    :param width: the observation width; ``layout``: its layout in words.
    :param tie_atol: distances this close to the smallest count as a tie.
    :raises ExportError: experts of different architectures, or activations with
        parameters.
    """

    def __init__(
        self,
        contexts: np.ndarray,
        heads: Sequence[nn.Sequential],
        width: int,
        layout: str,
        tie_atol: float,
    ) -> None:
        super().__init__()
        first = _signature(heads[0])
        for i, head in enumerate(heads[1:], start=1):
            if _signature(head) != first:
                raise ExportError(
                    f"expert {i} has the layers {_signature(head)}, expert 0 has {first}: "
                    "the experts must share one architecture to be stacked"
                )
        contexts64 = np.asarray(contexts, dtype=np.float32).astype(np.float64)
        self.register_buffer("contexts", th.as_tensor(contexts64)[None].contiguous())
        per_layer = zip(*[_layer_groups(head) for head in heads], strict=True)
        self.layers = nn.ModuleList(
            StackedLinear([lin for lin, _ in group], _activation(group[0][1], f"layer {j}"))
            for j, group in enumerate(per_layer)
        )
        self.context_dim = int(contexts64.shape[1])
        self.width = int(width)
        self.layout = str(layout)
        self.tie_atol = float(tie_atol)

    @th.jit.export
    def dispatch(self, obs: th.Tensor) -> th.Tensor:
        """(batch,) int64: the expert of each row of ``obs`` (batch, width) (kept as a method
        of the TorchScript module, for diagnostics)."""
        context = obs[:, self.width - self.context_dim :].to(th.float64)
        diff = context.unsqueeze(1) - self.contexts  # (batch, n_experts, context_dim)
        distances = th.sqrt((diff * diff).sum(dim=2))
        tied = distances <= distances.min(dim=1, keepdim=True).values + self.tie_atol
        return tied.to(th.int32).argmax(dim=1)  # the first True: the earliest expert

    def forward(self, obs: th.Tensor) -> th.Tensor:
        check_observation(obs, self.width, self.layout)
        experts = self.dispatch(obs)
        x = obs.unsqueeze(1)
        for layer in self.layers:
            x = layer(x, experts)
        return x.squeeze(1).argmax(dim=1)


def weights_sha256(module: nn.Module) -> str:
    """The checksum of an exported policy's weights (hex sha256).

    Over the module's ``state_dict`` sorted by name; for each tensor, the line
    ``"{name}:{numpy dtype str}:{shape as a list}\\n"`` and then its C-order bytes
    (little-endian). The ONNX file holds the same tensors as initializers of the same names
    and the TorchScript file as its ``state_dict``, so it can be checked from either.
    """
    state = module.state_dict()
    return tensors_sha256({name: t.detach().cpu().numpy() for name, t in state.items()})


def tensors_sha256(tensors: dict[str, np.ndarray]) -> str:
    """:func:`weights_sha256` of ``{name: array}``."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        array = array.astype(array.dtype.newbyteorder("<"), copy=False)
        digest.update(f"{name}:{array.dtype.str}:{list(array.shape)}\n".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()
