"""Actor and critic MLPs of goal-conditioned DDPG (baselines' ActorCritic, max action 1).

actor:  π(x) = tanh(MLP([ô, ĝ]))              x = normalized observation ô and goal ĝ
critic: Q(x, a) = MLP([ô, ĝ, a])               (ReLU hidden layers, linear output)
"""

from __future__ import annotations

import torch
from torch import nn

from pher_learner_node.config import NetworkConfig
from pher_learner_node.episode import EpisodeDims


def mlp(inputs: int, network: NetworkConfig, outputs: int) -> nn.Sequential:
    """``hidden_layers`` ReLU layers of ``hidden_size`` units, then a linear layer."""
    layers: list[nn.Module] = []
    width = inputs
    for _ in range(network.hidden_layers):
        layers += [nn.Linear(width, network.hidden_size), nn.ReLU()]
        width = network.hidden_size
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy ``π(ô, ĝ) ∈ [-1, 1]^action``."""

    def __init__(self, dims: EpisodeDims, network: NetworkConfig) -> None:
        super().__init__()
        self.net = mlp(dims.observation + dims.goal, network, dims.action)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(inputs))


class Critic(nn.Module):
    """Action value ``Q(ô, ĝ, a)``, one scalar per row."""

    def __init__(self, dims: EpisodeDims, network: NetworkConfig) -> None:
        super().__init__()
        self.net = mlp(dims.observation + dims.goal + dims.action, network, 1)

    def forward(self, inputs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        output: torch.Tensor = self.net(torch.cat([inputs, action], dim=-1))
        return output.squeeze(-1)
