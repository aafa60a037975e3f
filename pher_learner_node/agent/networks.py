"""Actor and critic MLPs of goal-conditioned DDPG (baselines' ActorCritic, max action 1).

actor:  π(x) = tanh(MLP([ô, ĝ]))              x = normalized observation ô and goal ĝ
critic: Q(x, a) = MLP([ô, ĝ, a])               (ReLU hidden layers, linear output)

A hidden layer is ``h = relu(z)``, ``z = h_prev Wᵀ + b``, or with ``network.layer_norm``
``h = relu(LN(z))``, ``LN(z) = γ ⊙ (z - mean(z)) / sqrt(var(z) + ε) + β`` over the layer's units
(a :class:`NormLayer`, float32 statistics; mrl's layer-normed MLPs). The last layer of each MLP is
an :class:`OutputLayer`: float32 even inside a bf16 autocast region (``ddpg.matmul_precision =
bf16``), so Q and π are formed and accumulated in float32.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from pher_learner_node.agent.actor_tensors import LAYER_NORM_EPS
from pher_learner_node.config import NetworkConfig
from pher_learner_node.episode import EpisodeDims


class OutputLayer(nn.Linear):
    """``y = x Wᵀ + b`` in float32 whatever the autocast state: ``x`` is cast up (a no-op for
    float32 input) and autocast is off inside. Same parameters and state-dict keys as nn.Linear.

    Why: the output layers are N = 1 (critic) and N = action (actor) GEMMs, which run ~2.6x slower
    in bf16 than in fp32 on an AMX Xeon (1024×256×1: 10 against 26 GFLOP/s, torch 2.13, 2 threads), and
    they form Q ∈ [-1/(1-γ), 0] and π, where bf16's 8-bit mantissa would quantize Q to steps of ~0.1-0.25.
    """

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        with torch.autocast("cpu", enabled=False):
            return super().forward(inputs.float())


class NormLayer(nn.LayerNorm):
    """LayerNorm over the last dimension in float32 whatever the autocast state: ``x`` is cast up (a
    no-op for float32 input), autocast is off inside, and the output is float32 (the ReLU after it
    runs in float32; the next hidden Linear casts it back to bf16 under autocast). Same parameters
    and state-dict keys as nn.LayerNorm, ε = ``LAYER_NORM_EPS``.

    Why: a bf16 mean and variance over 256-512 units would carry 8-bit rounding into every unit.
    """

    def __init__(self, width: int) -> None:
        super().__init__(width, eps=LAYER_NORM_EPS)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        with torch.autocast("cpu", enabled=False):
            return super().forward(inputs.float())


def mlp(inputs: int, network: NetworkConfig, outputs: int) -> nn.Sequential:
    """``hidden_layers`` ReLU layers of ``hidden_size`` units (Linear, ReLU; or Linear, NormLayer, ReLU
    with ``network.layer_norm``), then a float32 :class:`OutputLayer`."""
    layers: list[nn.Module] = []
    width = inputs
    for _ in range(network.hidden_layers):
        norm: list[nn.Module] = [NormLayer(network.hidden_size)] if network.layer_norm else []
        layers += [nn.Linear(width, network.hidden_size), *norm, nn.ReLU()]
        width = network.hidden_size
    layers.append(OutputLayer(width, outputs))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy ``π(ô, ĝ) ∈ [-1, 1]^action``."""

    def __init__(self, dims: EpisodeDims, network: NetworkConfig) -> None:
        super().__init__()
        self.net = mlp(dims.observation + dims.goal, network, dims.action)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(inputs))


def actor_weight_tensors(actor: Actor) -> dict[str, npt.NDArray[np.generic]]:
    """The actor's parameters as float32 numpy copies, named ``actor.<state-dict key>`` (the names of
    :mod:`pher_learner_node.agent.actor_tensors`)."""
    return {
        f"actor.{name}": value.detach().numpy().astype(np.float32, copy=True)
        for name, value in actor.state_dict().items()
    }


class Critic(nn.Module):
    """Action value ``Q(ô, ĝ, a)``, one scalar per row."""

    def __init__(self, dims: EpisodeDims, network: NetworkConfig) -> None:
        super().__init__()
        self.net = mlp(dims.observation + dims.goal + dims.action, network, 1)

    def forward(self, inputs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        output: torch.Tensor = self.net(torch.cat([inputs, action], dim=-1))
        return output.squeeze(-1)
