"""The SimpleFlight actor and critic networks.

Actor: LayerNorm(obs) -> [Linear -> ELU -> LayerNorm] x len(hidden) -> Linear(4) = mean;
the deterministic action is tanh(mean) in [-1, 1]^4. ``log_std`` is the
exploration noise of training (a state-independent Gaussian on the mean).
Critic: the same body on the critic observation with a scalar value head.
"""

import torch
from torch import nn


def mlp_body(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """[Linear -> ELU -> LayerNorm] per hidden width (SimpleFlight's MLP with layer norm)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ELU(), nn.LayerNorm(h)]
        d = h
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Observation (B, obs_dim) -> action (B, act_dim) in [-1, 1]."""

    def __init__(self, obs_dim: int = 42, hidden: tuple[int, ...] = (256, 256, 256), act_dim: int = 4):
        super().__init__()
        self.input_norm = nn.LayerNorm(obs_dim)
        self.body = mlp_body(obs_dim, hidden)
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Parameter(torch.zeros(act_dim))

    def pre_tanh_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """The Gaussian mean before the tanh squashing."""
        return self.mean(self.body(self.input_norm(obs)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action tanh(mean)."""
        return torch.tanh(self.pre_tanh_mean(obs))


class Critic(nn.Module):
    """Critic observation (B, obs_dim) -> value (B, 1)."""

    def __init__(self, obs_dim: int = 46, hidden: tuple[int, ...] = (256, 256, 256)):
        super().__init__()
        self.input_norm = nn.LayerNorm(obs_dim)
        self.body = mlp_body(obs_dim, hidden)
        self.value = nn.Linear(hidden[-1], 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.value(self.body(self.input_norm(obs)))
