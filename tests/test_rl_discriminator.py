"""Discriminator objective, gradient penalty, rewards, and that it learns to separate."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from maaip.rl.discriminator import Discriminator, disc_reward, discriminator_loss, gradient_penalty


def tiny_disc(in_size: int, hidden: list[int]) -> Discriminator:
    torch.manual_seed(0)
    d = Discriminator(in_size, hidden)
    d.normalizer.update(torch.randn(100, in_size))
    return d


def test_gradient_penalty_linear_network_is_squared_weight_norm() -> None:
    d = tiny_disc(3, [])
    with torch.no_grad():
        d.net[0].weight.copy_(torch.tensor([[1.0, -2.0, 0.5]]))
    x = torch.randn(7, 3)
    assert gradient_penalty(d, x).item() == pytest.approx(1 + 4 + 0.25)


def test_gradient_penalty_one_hidden_layer_by_hand() -> None:
    d = tiny_disc(2, [2])
    with torch.no_grad():
        d.net[0].weight.copy_(torch.tensor([[1.0, 2.0], [-1.0, 1.0]]))
        d.net[0].bias.copy_(torch.tensor([0.0, 0.0]))
        d.net[2].weight.copy_(torch.tensor([[3.0, -1.0]]))
    # x1 = (1, 2): pre-activations (5, 1), both units active -> grad = 3 (1, 2) - (-1, 1) = (4, 5), |g|^2 = 41.
    # x2 = (1, -1): unit 0 pre-act -1 (off), unit 1 pre-act -2 (off) -> grad 0.
    # x3 = (-1, 1): unit 0 pre-act 1 (on), unit 1 pre-act 2 (on) -> 41 again.
    # x4 = (2, -0.5): unit 0 1 (on), unit 1 -2.5 (off) -> grad = (3, 6), |g|^2 = 45.
    x = torch.tensor([[1.0, 2.0], [1.0, -1.0], [-1.0, 1.0], [2.0, -0.5]])
    assert gradient_penalty(d, x).item() == pytest.approx((41 + 0 + 41 + 45) / 4)


def test_loss_terms_add_up() -> None:
    d = tiny_disc(4, [8])
    demo, agent = torch.randn(16, 4), torch.randn(16, 4) + 1
    t = discriminator_loss(d, demo, agent, "gail", w_gp=5.0, logit_reg=0.01, weight_decay=1e-4)
    ld, la = d(demo), d(agent)
    bce = 0.5 * (nn.functional.softplus(-ld).mean() + nn.functional.softplus(la).mean())
    with torch.no_grad():
        wd = sum(float((m.weight ** 2).sum()) for m in d.net if isinstance(m, nn.Linear))
        reg = float((d.net[-1].weight ** 2).sum())
    expected = bce.item() + 5.0 * gradient_penalty(d, d.normalizer(demo)).item() + 0.01 * reg + 1e-4 * wd
    assert t.loss.item() == pytest.approx(expected, rel=1e-5)
    assert float(t.acc_demo) == pytest.approx(float((ld > 0).float().mean()))
    ls = discriminator_loss(d, demo, agent, "lsgan", 0.0, 0.0, 0.0)
    assert ls.loss.item() == pytest.approx((0.5 * (((ld - 1) ** 2).mean() + ((la + 1) ** 2).mean())).item(), rel=1e-5)


def test_reward_formulas() -> None:
    logits = torch.tensor([0.0, 2.0, -3.0, 20.0])
    r = disc_reward(logits, "gail", scale=2.0)
    d = torch.sigmoid(logits)
    assert r[:3].tolist() == pytest.approx((-2 * torch.log(1 - d[:3])).tolist(), rel=1e-5)
    assert float(r[3]) == pytest.approx(-2 * math.log(1e-4))  # clamped at D -> 1
    assert float(disc_reward(torch.tensor(0.0), "gail", 1.0)) == pytest.approx(math.log(2))
    ls = disc_reward(torch.tensor([1.0, -1.0, 3.0, -5.0]), "lsgan", scale=1.0)
    assert ls.tolist() == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert float(disc_reward(torch.tensor(0.0), "lsgan", 1.0)) == pytest.approx(0.75)


@pytest.mark.parametrize("kind", ["gail", "lsgan"])
def test_discriminator_separates_demo_from_shifted_data(kind: str) -> None:
    torch.manual_seed(0)
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(1)
    size = 20
    demo_all = torch.randn(4000, size, generator=gen)
    agent_all = torch.randn(4000, size, generator=gen) + 1.0  # a shift of 1 std in every feature (Bayes accuracy 0.99)
    d = Discriminator(size, [64, 64])
    opt = torch.optim.Adam(d.net.parameters(), lr=1e-3)
    for step in range(150):
        i = torch.randint(0, 4000, (128,), generator=gen)
        demo, agent = demo_all[i], agent_all[i]
        d.normalizer.update(torch.cat([demo, agent]))
        terms = discriminator_loss(d, demo, agent, kind, w_gp=0.1, logit_reg=0.01, weight_decay=1e-4)
        opt.zero_grad()
        terms.loss.backward()
        opt.step()
    test_demo = torch.randn(2000, size, generator=gen)
    test_agent = torch.randn(2000, size, generator=gen) + 1.0
    with torch.no_grad():
        acc = 0.5 * ((d(test_demo) > 0).float().mean() + (d(test_agent) < 0).float().mean())
        r_demo = disc_reward(d(test_demo), kind, 2.0).mean()
        r_agent = disc_reward(d(test_agent), kind, 2.0).mean()
    assert float(acc) > 0.9
    assert float(r_demo) > float(r_agent)  # the reward prefers demonstration-like transitions
