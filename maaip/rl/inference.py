"""A trained policy for evaluation: ``load_policy(run_dir)`` -> ``TrainedPolicy``.

    policy = load_policy("runs/demo", device="cpu")
    actions = policy.act(obs, fighter_ids, deterministic=True)   # (N, 2, 274) -> (N, 2, 28) radians
    policy.normalizer, policy.mlp, policy.config, policy.iteration

With the heading task, pass ``heading`` (N, 2, 2): each fighter's target direction in its own
heading frame (``maaip.rl.rewards.heading_in_local_frame``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from maaip.rl.checkpoint import load_checkpoint
from maaip.rl.config import TrainConfig, from_dict
from maaip.rl.networks import GaussianPolicy
from maaip.rl.normalizer import RunningNormalizer


@dataclass
class TrainedPolicy:
    policy: GaussianPolicy
    normalizer: RunningNormalizer
    config: TrainConfig
    iteration: int
    heading: bool
    device: torch.device

    @property
    def mlp(self) -> torch.nn.Sequential:
        """The policy MLP: input [normalised obs (274), heading (2, heading task only), one-hot id (2)] -> mu (28)."""
        return self.policy.net

    @property
    def action_scale(self) -> np.ndarray:
        """Radians per normalised action unit (action = scale * mu)."""
        return self.policy.action_scale.cpu().numpy()

    @torch.no_grad()
    def act(self, obs: np.ndarray, fighter_ids: np.ndarray | None = None, deterministic: bool = True,
            heading: np.ndarray | None = None, generator: torch.Generator | None = None) -> np.ndarray:
        """Actions (N, F, 28) in radians for observations (N, F, 274); ids default to 0..F-1."""
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        if obs_t.shape[-1] != self.normalizer.size:
            raise ValueError(f"observations must have {self.normalizer.size} features, got {obs_t.shape}")
        if fighter_ids is None:
            fighter_ids = np.broadcast_to(np.arange(obs_t.shape[-2]), obs_t.shape[:-1])
        ids = torch.as_tensor(np.array(fighter_ids, dtype=np.int64), device=self.device)
        x = self.normalizer(obs_t)
        if self.heading:
            if heading is None:
                raise ValueError("this policy was trained on the heading task: pass heading (N, F, 2)")
            x = torch.cat([x, torch.as_tensor(np.asarray(heading, dtype=np.float32), device=self.device)], dim=-1)
        mu = self.policy.mean(x, ids)
        u = mu if deterministic else self.policy.sample(mu, generator)
        return self.policy.to_action(u).cpu().numpy().astype(np.float64)


def load_policy(run_dir: Path | str, device: str = "cpu") -> TrainedPolicy:
    """The policy of a run folder's last checkpoint (or of a checkpoint file)."""
    state = load_checkpoint(run_dir, map_location=device)
    config = from_dict(state["config"], source=str(run_dir))
    sizes = state["sizes"]
    heading = bool(sizes["heading"])
    obs_size = int(sizes["obs"])
    policy = GaussianPolicy(obs_size + (2 if heading else 0), config.policy.hidden, int(sizes["action"]),
                            config.policy.sigma, state["policy"]["action_scale"], int(sizes["fighters"]))
    policy.load_state_dict(state["policy"])
    normalizer = RunningNormalizer(obs_size)
    normalizer.load_state_dict(state["obs_normalizer"])
    dev = torch.device(device)
    return TrainedPolicy(policy.to(dev).eval(), normalizer.to(dev), config, int(state["iteration"]), heading, dev)
