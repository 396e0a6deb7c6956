"""A bout with scripted (random or zero) actions: a quick check of the simulator."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from maaip.sim.actions import action_bounds
from maaip.sim.env import EnvConfig, FightEnv
from maaip.sim.scene import POLICY_HZ


#: Closest start (m, pelvis to pelvis): nearer, the default poses overlap and the first step
#: reads hundreds of kN of "damage" (as rl.config.MIN_START_SEPARATION for training's starts).
MIN_SPACING = 0.6
#: Longest bout (simulated seconds): a speed check, not a job that runs until killed.
MAX_SECONDS = 3600.0


@dataclass(frozen=True)
class BoutSummary:
    envs: int
    seconds: float
    policy_steps: int
    steps_per_s: float
    physics_steps_per_s: float
    falls: list[int]
    blowups: int
    episodes: int
    damage_received: list[float]
    damage_dealt: list[float]

    def to_dict(self) -> dict:
        return asdict(self)


def run_bout(
    envs: int = 16, seconds: float = 5.0, actions: str = "random", action_scale: float = 0.3,
    seed: int = 0, spacing: float = 1.5, n_threads: int = 0,
) -> BoutSummary:
    """Step ``envs`` scenes for ``seconds`` of simulated time.

    ``actions``: "random" (Gaussian around the rest pose, std = ``action_scale`` times each
    component's bound) or "zero" (hold the rest pose). Damage sums are over all scenes.
    """
    if actions not in ("random", "zero"):
        raise ValueError(f"actions must be 'random' or 'zero', got {actions!r}")
    if envs < 1:
        raise ValueError(f"--envs must be >= 1, got {envs}")
    if not 0 < seconds <= MAX_SECONDS:
        raise ValueError(f"--seconds must be > 0 and at most {MAX_SECONDS:g}, got {seconds:g}")
    if not (math.isfinite(spacing) and spacing >= MIN_SPACING):
        raise ValueError(f"--spacing must be a distance in metres, {MIN_SPACING:g} or more (closer, the fighters "
                         f"overlap at the start), got {spacing:g}")
    env = FightEnv(envs, seed=seed, config=EnvConfig(spacing=spacing, random_start=False), n_threads=n_threads)
    rng = np.random.default_rng(seed + 1)
    low, high = action_bounds()
    scale = action_scale * np.maximum(np.abs(low), np.abs(high))
    steps = max(1, int(round(seconds * POLICY_HZ)))
    received = np.zeros(env.n_fighters)
    dealt = np.zeros(env.n_fighters)
    episodes = 0
    start = time.perf_counter()
    for _ in range(steps):
        if actions == "random":
            act = rng.normal(size=(envs, env.n_fighters, scale.size)) * scale
        else:
            act = np.zeros((envs, env.n_fighters, scale.size))
        result = env.step(act)
        received += result.damage.received.sum(axis=0)
        dealt += result.damage.dealt.sum(axis=0)
        episodes += int(result.done.sum())
    elapsed = time.perf_counter() - start
    return BoutSummary(
        envs=envs, seconds=steps / POLICY_HZ, policy_steps=steps,
        steps_per_s=envs * steps / elapsed,
        physics_steps_per_s=envs * steps * env.scene.substeps / elapsed,
        falls=env.falls.tolist(), blowups=env.blowups, episodes=episodes,
        damage_received=received.round(3).tolist(), damage_dealt=dealt.round(3).tolist(),
    )
