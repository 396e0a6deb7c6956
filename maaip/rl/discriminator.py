"""Adversarial priors: the motion discriminator D^M on (o_self_t, o_self_t+1) and the
interaction discriminators D^I_i on (o_t, o_self_t+1), their losses and rewards.

Each discriminator owns a running normaliser of its input x; the network maps the
normalised input x' to a logit l(x'), D = sigmoid(l).

GAIL (the paper's eq. 6/7, AMP-family regularisers):
    L = 1/2 [BCE(l(x'_demo), 1) + BCE(l(x'_agent), 0)]
        + w_gp * E_demo ||d l / d x'||^2          (gradient penalty on the demonstrations)
        + c_logit * ||W_out||^2                   (logit regularisation, output layer weights)
        + c_wd * sum ||W||^2                      (weight decay, all weight matrices)
    reward r = -log(max(1 - D, 1e-4)) * reward_scale.
LSGAN (the paper's ablation, targets +1 / -1 on the raw output l):
    L = 1/2 [E_demo (l - 1)^2 + E_agent (l + 1)^2] + the same regularisers,
    reward r = max(0, 1 - 0.25 (l - 1)^2) * reward_scale.
The gradient penalty differentiates the logit (as AMP does), not the sigmoid.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from maaip.rl.networks import mlp
from maaip.rl.normalizer import RunningNormalizer


class Discriminator(nn.Module):
    """Input normaliser + MLP -> one logit per sample."""

    def __init__(self, in_size: int, hidden: list[int]) -> None:
        super().__init__()
        self.in_size = in_size
        self.normalizer = RunningNormalizer(in_size)
        self.net = mlp(in_size, hidden, 1)
        nn.init.uniform_(self.net[-1].weight, -1.0, 1.0)  # AMP-style wide logit layer start
        nn.init.zeros_(self.net[-1].bias)

    def logits_normalized(self, x_norm: torch.Tensor) -> torch.Tensor:
        return self.net(x_norm).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits_normalized(self.normalizer(x))

    def output_weight(self) -> torch.Tensor:
        return self.net[-1].weight

    def weight_matrices(self) -> list[torch.Tensor]:
        return [m.weight for m in self.net if isinstance(m, nn.Linear)]


@dataclass(frozen=True)
class DiscLossTerms:
    loss: torch.Tensor
    task: torch.Tensor
    grad_penalty: torch.Tensor
    logit_reg: torch.Tensor
    weight_decay: torch.Tensor
    acc_demo: torch.Tensor
    acc_agent: torch.Tensor
    logit_demo: torch.Tensor
    logit_agent: torch.Tensor


def gradient_penalty(disc: Discriminator, demo_norm: torch.Tensor) -> torch.Tensor:
    """E_demo ||d l(x') / d x'||^2 on normalised demonstration inputs."""
    x = demo_norm.detach().requires_grad_(True)
    logits = disc.logits_normalized(x)
    (grad,) = torch.autograd.grad(logits.sum(), x, create_graph=True)
    return (grad * grad).sum(-1).mean()


def discriminator_loss(disc: Discriminator, demo: torch.Tensor, agent: torch.Tensor, kind: str,
                       w_gp: float, logit_reg: float, weight_decay: float) -> DiscLossTerms:
    """The full discriminator objective for raw (un-normalised) demo and agent inputs."""
    demo_norm = disc.normalizer(demo)
    agent_norm = disc.normalizer(agent)
    logit_demo = disc.logits_normalized(demo_norm)
    logit_agent = disc.logits_normalized(agent_norm)
    if kind == "gail":
        task = 0.5 * (F.binary_cross_entropy_with_logits(logit_demo, torch.ones_like(logit_demo))
                      + F.binary_cross_entropy_with_logits(logit_agent, torch.zeros_like(logit_agent)))
    elif kind == "lsgan":
        task = 0.5 * (((logit_demo - 1.0) ** 2).mean() + ((logit_agent + 1.0) ** 2).mean())
    else:
        raise ValueError(f"unknown discriminator loss {kind!r}")
    gp = gradient_penalty(disc, demo_norm)
    reg = (disc.output_weight() ** 2).sum()
    wd = sum((w ** 2).sum() for w in disc.weight_matrices())
    loss = task + w_gp * gp + logit_reg * reg + weight_decay * wd
    with torch.no_grad():
        acc_demo = (logit_demo > 0).float().mean()
        acc_agent = (logit_agent < 0).float().mean()
    return DiscLossTerms(loss, task.detach(), gp.detach(), reg.detach(), torch.as_tensor(wd).detach(),
                         acc_demo, acc_agent, logit_demo.detach().mean(), logit_agent.detach().mean())


def disc_reward(logits: torch.Tensor, kind: str, scale: float) -> torch.Tensor:
    """Style reward from discriminator logits (see the module docstring)."""
    if kind == "gail":
        prob = torch.sigmoid(logits)
        return -torch.log(torch.clamp(1.0 - prob, min=1e-4)) * scale
    if kind == "lsgan":
        return torch.clamp(1.0 - 0.25 * (logits - 1.0) ** 2, min=0.0) * scale
    raise ValueError(f"unknown discriminator loss {kind!r}")
