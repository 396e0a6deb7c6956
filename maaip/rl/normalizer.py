"""Running mean / standard deviation of a feature vector (observations, discriminator inputs,
value targets), kept as module buffers so that checkpoints carry it.

Batches are merged with Chan et al.'s parallel update: for counts n_a, n_b, means m_a, m_b and
summed squared deviations M_a, M_b, n = n_a + n_b, m = m_a + (m_b - m_a) n_b / n,
M = M_a + M_b + (m_b - m_a)^2 n_a n_b / n. Under torch.distributed the batch moments of all
ranks are summed first, so every rank keeps the same statistics.
"""

from __future__ import annotations

import torch
from torch import nn

from maaip.rl import distributed as dist_utils


class RunningNormalizer(nn.Module):
    """x -> clip((x - mean) / sqrt(var + eps), -clip, clip), statistics updated on demand."""

    def __init__(self, size: int, clip: float = 5.0, eps: float = 1e-5) -> None:
        super().__init__()
        self.size = size
        self.clip = clip
        self.eps = eps
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(size, dtype=torch.float64))

    @property
    def var(self) -> torch.Tensor:
        return self.m2 / self.count.clamp_min(1.0)

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var + self.eps)

    @torch.no_grad()
    def reset(self) -> None:
        """Forget everything merged so far (count 0)."""
        self.count.zero_()
        self.mean.zero_()
        self.m2.zero_()

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch (..., size) into the running statistics (all ranks' batches when distributed)."""
        x = x.reshape(-1, self.size).to(torch.float64)
        moments = torch.cat([torch.tensor([float(len(x))], dtype=torch.float64, device=x.device),
                             x.sum(0), (x * x).sum(0)])
        moments = dist_utils.all_reduce_sum(moments)
        n_b = moments[0]
        if n_b <= 0:
            return
        mean_b = moments[1 : 1 + self.size] / n_b
        m2_b = (moments[1 + self.size :] - n_b * mean_b * mean_b).clamp_min(0.0)
        n_a = self.count
        n = n_a + n_b
        delta = mean_b - self.mean
        self.mean += delta * n_b / n
        self.m2 += m2_b + delta * delta * n_a * n_b / n
        self.count.copy_(n)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = self.mean.to(x.dtype)
        std = self.std.to(x.dtype)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def denormalize(self, y: torch.Tensor) -> torch.Tensor:
        """Inverse of the (unclipped) normalisation: y * std + mean."""
        return y * self.std.to(y.dtype) + self.mean.to(y.dtype)
