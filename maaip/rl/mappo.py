"""Multi-agent PPO (MAPPO) on the shared policy and the centralised value.

Advantages: GAE(lambda) per fighter stream,
    delta_t = r_t + gamma V'_t - V(s_t),  A_t = delta_t + gamma lambda (1 - done_t) A_t+1,
where V'_t = V(s_t+1) inside an episode, V(terminal state) after a time-limit truncation and
0 after the fighter's own fall (see :func:`bootstrap_values`). Value targets are the TD(lambda)
returns R_t = A_t + V(s_t).

Loss per minibatch (advantages normalised over the batch):
    L = -E min(rho A, clip(rho, 1 - eps, 1 + eps) A) + c_v E (V_norm(s) - R_norm)^2
        + c_b E sum_k [max(0, mu_k - b)^2 + max(0, -b - mu_k)^2],
rho = pi(u | o) / pi_old(u | o), V_norm / R_norm in units of the value-target normaliser,
mu the normalised action mean and b the soft action bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from maaip.rl import distributed as dist_utils
from maaip.rl.config import PPOConfig
from maaip.rl.networks import CentralValue, GaussianPolicy
from maaip.rl.normalizer import RunningNormalizer


def bootstrap_values(next_values: torch.Tensor, terminal_values: torch.Tensor, truncated: torch.Tensor,
                     terminated: torch.Tensor, blowup: torch.Tensor, fell: torch.Tensor | None = None
                     ) -> torch.Tensor:
    """V'_t of every fighter stream, (T, n, F), from V(s_t+1) ``next_values`` and V(terminal state)
    ``terminal_values`` (T, n, F), the scene flags ``truncated``, ``terminated`` (by a fall) and
    ``blowup`` (T, n), and which fighters fell, ``fell`` (T, n, F):

        V'_t = 0                   if fighter f fell at t, or the scene blew up
             = V(terminal state)   if the scene ended otherwise (time limit; the opponent's fall)
             = V(s_t+1)            inside the episode.

    A fall ends the scene for both fighters, but only the one that fell reached a terminal
    state: for the other, it is the end of the recording, as a time limit is. Without
    ``fell``, a fall is terminal for both fighters (a fighter then learns that a
    knocked-down opponent costs it its future reward).
    """
    ended = truncated[..., None]
    if fell is None:
        final = (terminated | blowup)[..., None].expand_as(next_values)
    else:
        ended = ended | (terminated[..., None] & ~fell)
        final = fell | blowup[..., None]
    out = torch.where(ended, terminal_values, next_values)
    return torch.where(final, torch.zeros_like(out), out)


def gae(rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE advantages and TD(lambda) returns; tensors (T, ...) with ``dones`` broadcastable."""
    dones = dones.to(rewards.dtype)
    while dones.dim() < rewards.dim():
        dones = dones.unsqueeze(-1)
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(len(rewards) - 1, -1, -1):
        delta = rewards[t] + gamma * next_values[t] - values[t]
        running = delta + gamma * lam * (1.0 - dones[t]) * running
        advantages[t] = running
    return advantages, advantages + values


@dataclass
class PPOBatch:
    """Flattened fighter-stream samples (M = kept steps x fighters)."""

    policy_features: torch.Tensor  # (M, in) normalised policy inputs (without the id)
    fighter: torch.Tensor          # (M,) fighter ids
    value_state: torch.Tensor      # (M, in_v) normalised centralised state
    u: torch.Tensor                # (M, 28) sampled normalised actions
    log_prob: torch.Tensor         # (M,)
    advantages: torch.Tensor       # (M,)
    returns: torch.Tensor          # (M,) TD(lambda) targets (raw units)

    def __len__(self) -> int:
        return len(self.u)


def bound_loss(mu: torch.Tensor, bound: float) -> torch.Tensor:
    return (torch.clamp(mu - bound, min=0.0) ** 2 + torch.clamp(-bound - mu, min=0.0) ** 2).sum(-1).mean()


class MAPPO:
    """PPO updates of the shared policy and the centralised value."""

    def __init__(self, policy: GaussianPolicy, value: CentralValue, value_normalizer: RunningNormalizer,
                 config: PPOConfig, policy_lr: float, value_lr: float, normalize_value: bool,
                 bf16: bool = False, device: str = "cpu") -> None:
        self.policy = policy
        self.value = value
        self.value_normalizer = value_normalizer
        self.config = config
        self.normalize_value = normalize_value
        self.bf16 = bf16
        self.device_type = "cuda" if device.startswith("cuda") else "cpu"
        self.policy_optimizer = torch.optim.Adam(policy.parameters(), lr=policy_lr)
        self.value_optimizer = torch.optim.Adam(value.parameters(), lr=value_lr)
        self.nan_skips = 0

    def autocast(self):
        return torch.autocast(self.device_type, dtype=torch.bfloat16, enabled=self.bf16)

    def values(self, state_norm: torch.Tensor) -> torch.Tensor:
        """V(s) in raw reward units, (..., F)."""
        with self.autocast():
            out = self.value(state_norm)
        out = out.float()
        return self.value_normalizer.denormalize(out) if self.normalize_value else out

    def update(self, batch: PPOBatch, generator: torch.Generator) -> dict[str, float]:
        cfg = self.config
        if self.normalize_value:
            self.value_normalizer.update(batch.returns.reshape(-1, 1))
        adv = batch.advantages
        stats = dist_utils.all_reduce_sum(torch.stack([torch.tensor(float(len(adv))), adv.sum().cpu(), (adv * adv).sum().cpu()]).double())
        mean = stats[1] / stats[0]
        std = torch.sqrt(torch.clamp(stats[2] / stats[0] - mean * mean, min=0.0)) + 1e-8
        adv = ((adv - mean.float()) / std.float())
        if self.normalize_value:
            target = (batch.returns - self.value_normalizer.mean.float()) / self.value_normalizer.std.float()
        else:
            target = batch.returns
        sums = {"policy_loss": 0.0, "value_loss": 0.0, "bound_loss": 0.0, "kl": 0.0, "clip_frac": 0.0,
                "grad_norm_policy": 0.0, "grad_norm_value": 0.0}
        n_updates = 0
        size = len(batch)
        mb = max(1, size // cfg.minibatches)
        for _ in range(cfg.epochs):
            perm = torch.randperm(size, generator=generator)
            for k in range(cfg.minibatches):
                idx = perm[k * mb : (k + 1) * mb].to(batch.u.device)
                with self.autocast():
                    mu = self.policy.mean(batch.policy_features[idx], batch.fighter[idx]).float()
                    v = self.value(batch.value_state[idx]).float()
                v = v.gather(1, batch.fighter[idx].long().unsqueeze(1)).squeeze(1)
                logp = self.policy.log_prob(mu, batch.u[idx])
                log_ratio = logp - batch.log_prob[idx]
                ratio = torch.exp(log_ratio)
                a = adv[idx]
                surrogate = torch.min(ratio * a, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * a)
                policy_loss = -surrogate.mean()
                value_loss = ((v - target[idx]) ** 2).mean()
                b_loss = bound_loss(mu, cfg.action_bound)
                loss = policy_loss + cfg.value_coef * value_loss + cfg.bound_coef * b_loss
                if dist_utils.any_rank(not bool(torch.isfinite(loss))):
                    self.nan_skips += 1
                    continue
                self.policy_optimizer.zero_grad(set_to_none=True)
                self.value_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                dist_utils.average_gradients([self.policy, self.value])
                gp = nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
                gv = nn.utils.clip_grad_norm_(self.value.parameters(), cfg.max_grad_norm)
                if dist_utils.any_rank(not (math.isfinite(float(gp)) and math.isfinite(float(gv)))):
                    self.nan_skips += 1
                    continue
                self.policy_optimizer.step()
                self.value_optimizer.step()
                with torch.no_grad():
                    sums["policy_loss"] += float(policy_loss)
                    sums["value_loss"] += float(value_loss)
                    sums["bound_loss"] += float(b_loss)
                    sums["kl"] += float(((ratio - 1) - log_ratio).mean())
                    sums["clip_frac"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    sums["grad_norm_policy"] += float(gp)
                    sums["grad_norm_value"] += float(gv)
                n_updates += 1
        out = {k: v / max(1, n_updates) for k, v in sums.items()}
        out["ppo_updates"] = float(n_updates)
        if cfg.kl_target > 0 and n_updates:
            self._adapt_lr(dist_utils.all_reduce_mean(torch.tensor(out["kl"])).item())
        out["policy_lr"] = self.policy_optimizer.param_groups[0]["lr"]
        return out

    def _adapt_lr(self, kl: float) -> None:
        """rl_games-style adaptive rate: keep the mean KL of an update near kl_target."""
        lo, hi = self.config.lr_bounds
        for group in self.policy_optimizer.param_groups:
            if kl > 2.0 * self.config.kl_target:
                group["lr"] = max(group["lr"] / 1.5, lo)
            elif kl < 0.5 * self.config.kl_target:
                group["lr"] = min(group["lr"] * 1.5, hi)

    def state_dict(self) -> dict:
        return {"policy_optimizer": self.policy_optimizer.state_dict(),
                "value_optimizer": self.value_optimizer.state_dict(), "nan_skips": self.nan_skips}

    def load_state_dict(self, state: dict) -> None:
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        self.value_optimizer.load_state_dict(state["value_optimizer"])
        self.nan_skips = int(state["nan_skips"])
