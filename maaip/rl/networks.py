"""Policy and centralised value networks (the paper's "Network Architecture").

Policy pi(a | o, i) = N(mu(o, i), sigma^2 I): a ReLU MLP on the fighter's normalised
observation (+ its heading target when that task is on) and a one-hot fighter id, output
mu in normalised action units u; the environment action is ``scale * u`` radians, where
``scale`` is each component's largest bound magnitude. sigma is fixed (not learned).

Value V(s), s = (o_0, o_1) (+ both heading targets): centralised (CTDE), one output per
fighter because the fighters' rewards differ; it predicts values in the units of the
value-target normaliser.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def mlp(in_size: int, hidden: list[int], out_size: int) -> nn.Sequential:
    """Linear-ReLU stack with a linear output layer."""
    layers: list[nn.Module] = []
    size = in_size
    for width in hidden:
        layers += [nn.Linear(size, width), nn.ReLU()]
        size = width
    layers.append(nn.Linear(size, out_size))
    return nn.Sequential(*layers)


class GaussianPolicy(nn.Module):
    """Shared policy with a fixed diagonal Gaussian; inputs are already normalised."""

    def __init__(self, in_size: int, hidden: list[int], action_size: int, sigma: float,
                 action_scale: torch.Tensor, n_fighters: int = 2) -> None:
        super().__init__()
        self.n_fighters = n_fighters
        self.net = mlp(in_size + n_fighters, hidden, action_size)
        # A small output layer starts every fighter near the rest pose.
        nn.init.uniform_(self.net[-1].weight, -0.01, 0.01)
        nn.init.zeros_(self.net[-1].bias)
        self.register_buffer("log_sigma", torch.full((action_size,), math.log(sigma)))
        self.register_buffer("action_scale", action_scale.clone().float())

    def mean(self, features: torch.Tensor, fighter: torch.Tensor) -> torch.Tensor:
        """mu(o, i) for features (..., in_size) and integer fighter ids (...)."""
        one_hot = nn.functional.one_hot(fighter.long(), self.n_fighters).to(features.dtype)
        return self.net(torch.cat([features, one_hot], dim=-1))

    def log_prob(self, mu: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """log N(u; mu, sigma^2 I) summed over action components."""
        log_sigma = self.log_sigma.to(mu.dtype)
        z = (u - mu) * torch.exp(-log_sigma)
        return (-0.5 * z * z - log_sigma - 0.5 * math.log(2 * math.pi)).sum(-1)

    def sample(self, mu: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        # Drawn on the generator's device (CPU) so runs are reproducible whatever the device.
        noise = torch.randn(mu.shape, generator=generator, dtype=torch.float32).to(mu.device, mu.dtype)
        return mu + noise * torch.exp(self.log_sigma).to(mu.dtype)

    def to_action(self, u: torch.Tensor) -> torch.Tensor:
        """Normalised units -> radians for the environment."""
        return u * self.action_scale.to(u.dtype)


class CentralValue(nn.Module):
    """V(o_0, o_1) -> one value per fighter."""

    def __init__(self, in_size: int, hidden: list[int], n_fighters: int = 2) -> None:
        super().__init__()
        self.net = mlp(in_size, hidden, n_fighters)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state)
