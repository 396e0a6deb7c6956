"""Training configuration: typed sections, the ``cpu`` and ``paper`` presets, TOML load/save.

A run's resolved configuration is written as ``config.toml`` in its folder; a TOML file given
with ``--config`` overrides the preset section by section (unknown keys are refused).
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from maaip.errors import MaaipError, read_toml

CONTROL_TASKS = ("none", "damage-min", "damage-max", "heading")
DISC_LOSSES = ("gail", "lsgan")
DISC_STATISTICS = ("mixture", "demonstrations")
#: The reward weights of RewardConfig (imitation-only, then with a control task).
REWARD_WEIGHTS = ("w_motion", "w_interaction", "w_motion_control", "w_interaction_control", "w_control")


#: Random starts' fighter distance range (m): ``maaip.sim.env.EnvConfig``'s default (a test
#: holds the two equal; importing the sim here would import mujoco).
DEFAULT_START_SEPARATION = (1.0, 3.0)
#: Closer than this, two randomly turned fighters' default poses can touch at the start
#: (at 0.4 m, 17 of 256 scenes already received damage in their first step; at 0.5 m none).
MIN_START_SEPARATION = 0.6


class ConfigError(MaaipError):
    """A configuration file or value is invalid."""


@dataclass
class RunConfig:
    iterations: int = 1000
    n_envs: int = 32
    #: Policy steps per environment per iteration.
    horizon: int = 32
    seed: int = 0
    device: str = "cpu"
    #: bf16 autocast of the PPO update's policy and value passes (fp32 weights, losses, rollout inference).
    bf16: bool = False
    #: torch intra-op threads (0: leave torch's default); physics threads (0: all cores).
    torch_threads: int = 0
    physics_threads: int = 0
    #: torch threads for the discriminator and PPO updates, which run while the physics is idle
    #: (0: this process's share of the cores, i.e. cores / processes on this machine).
    update_threads: int = 0
    checkpoint_every: int = 50
    #: Periodic checkpoints kept besides ``last`` (0: keep all).
    keep_checkpoints: int = 5
    #: Snapshots at multiples of this many iterations are kept beyond ``keep_checkpoints``
    #: (0: none), e.g. to evaluate a run's course; a multiple of ``checkpoint_every``.
    keep_every: int = 0
    #: Probability that an episode starts from a paired state of the interaction dataset.
    rsi_probability: float = 0.5
    max_episode_steps: int = 300
    #: The other starts' fighter distance range (m, pelvis to pelvis; random positions and
    #: headings), e.g. [0.9, 1.6] to train where the evaluation's within-reach starts are.
    start_separation: list[float] = field(default_factory=lambda: list(DEFAULT_START_SEPARATION))


@dataclass
class PolicyConfig:
    hidden: list[int] = field(default_factory=lambda: [1024, 1024, 512])
    #: Fixed std of the Gaussian, in normalised action units (action = scale * u).
    sigma: float = 0.055
    lr: float = 2e-5


@dataclass
class ValueConfig:
    hidden: list[int] = field(default_factory=lambda: [1024, 1024, 512])
    lr: float = 2e-5
    #: Running mean/std of the TD(lambda) targets; the network predicts normalised values.
    normalize: bool = True


@dataclass
class DiscConfig:
    hidden: list[int] = field(default_factory=lambda: [1024, 1024, 512])
    loss: str = "gail"
    lr: float = 1e-5
    w_gp: float = 5.0
    logit_reg: float = 0.01
    weight_decay: float = 1e-4
    #: Demo samples per discriminator step (the same number of agent samples).
    minibatch: int = 4096
    updates_per_iteration: int = 8
    #: Share of the agent half of a minibatch drawn from the replay buffer (the rest is fresh).
    replay_fraction: float = 0.5
    replay_size: int = 200_000
    replay_keep_probability: float = 0.01
    reward_scale: float = 2.0
    #: Input statistics of the interaction discriminators: "mixture" (agent and demonstration
    #: samples in equal parts, updated every iteration) or "demonstrations" (the interaction
    #: data's own, fixed). Fixed data statistics measure the opponent's place in the data's own
    #: spread (about 0.4 m), not in the agents' (about 0.8 m), so distance counts for more.
    interaction_statistics: str = "mixture"
    #: Under "demonstrations", the iteration from which they hold (the mixture before it): the
    #: data's statistics help once the policy moves like the data, not from scratch.
    interaction_statistics_from: int = 0


@dataclass
class RewardConfig:
    control: str = "none"
    #: Weights with imitation only, and with a control reward (the paper's defaults).
    w_motion: float = 0.2
    w_interaction: float = 0.8
    w_motion_control: float = 0.1
    w_interaction_control: float = 0.4
    w_control: float = 0.5
    #: damage rewards: exp(-w |f|) and 1 - exp(-w |f|), f in newtons (the paper gives no w). At
    #: 0.005 a steady 15 N lean still pays 0.93 of the damage-min reward.
    damage_scale: float = 0.005
    #: damage-max only, not in the paper: share a of an approach term, r^C = (1 - a) r_damage
    #: + a r_approach, r_approach = exp(-approach_error_scale max(0, v* - d_opp . v_xy)^2)
    #: beyond approach_reach (m, root to root), 1 within it (rewards.py). 0 = off.
    approach_weight: float = 0.0
    approach_speed: float = 0.5
    approach_error_scale: float = 4.0
    approach_reach: float = 1.0
    #: damage-min only, not in the paper: share b of a keep-away term, r^C = (1 - b) r_damage
    #: + b r_keep, r_keep = exp(-keep_away_error_scale max(0, keep_away_reach - d)^2), d the
    #: distance (m, root to root) to the opponent (rewards.py). 0 = off.
    keep_away_weight: float = 0.0
    keep_away_reach: float = 1.0
    keep_away_error_scale: float = 4.0
    #: r_keep counts only while the fighter's pelvis is at least this high (m); 0 = always.
    keep_away_min_height: float = 0.0
    #: damage-min only, not in the paper: share c of a retreat term, r^C = (1 - b - c) r_damage
    #: + b r_keep + c r_retreat, r_retreat = exp(-retreat_error_scale max(0, v* + d_opp . v_xy)^2)
    #: within retreat_reach (m, root to root), 1 beyond it: backing off at v* m/s while the
    #: opponent is close (the approach term's mirror; rewards.py). 0 = off.
    retreat_weight: float = 0.0
    retreat_speed: float = 0.5
    retreat_error_scale: float = 4.0
    retreat_reach: float = 1.0
    #: damage-min only, not in the paper: pay r^C - 1 (0 while untouched, down to -1 under a
    #: blow). The paper's r^C is 1 on almost every step, so with falls ending episodes it is
    #: mostly a bonus for staying up that an imitation-only twin lacks; the penalty form differs
    #: from the twin's reward only where damage is received.
    damage_min_penalty: bool = False
    #: heading reward: exp(-heading_error_scale * max(0, v* - d*.v)^2), v* in m/s.
    heading_speed: float = 1.0
    heading_error_scale: float = 0.25
    #: A fighter's target direction is redrawn with probability 1/heading_resample_steps per step.
    heading_resample_steps: int = 150


@dataclass
class ScheduleConfig:
    """Iterations at which the interaction and control rewards switch on, and ramp lengths."""

    interaction_start: int = 1000
    interaction_ramp: int = 500
    control_start: int = 3000
    control_ramp: int = 1000


@dataclass
class PPOConfig:
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    epochs: int = 5
    minibatches: int = 4
    max_grad_norm: float = 1.0
    value_coef: float = 2.5
    bound_coef: float = 10.0
    #: Soft bound on the normalised action mean u (|u| <= bound).
    action_bound: float = 1.0
    #: Adaptive policy learning rate (0: constant): after an iteration whose mean KL exceeds
    #: 2 x kl_target the rate is divided by 1.5, below kl_target / 2 multiplied by 1.5 (within lr_bounds).
    kl_target: float = 0.0
    lr_bounds: list[float] = field(default_factory=lambda: [1e-6, 1e-3])
    #: When one fighter falls, the other's value is bootstrapped (its episode was cut short, as by
    #: a time limit); False: the fall is terminal for both (a knock-down costs the puncher its future).
    bootstrap_at_opponent_fall: bool = True


@dataclass
class TrainConfig:
    run: RunConfig = field(default_factory=RunConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)
    disc: DiscConfig = field(default_factory=DiscConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def validate(self) -> "TrainConfig":
        # TOML has nan and inf (`gamma = nan` trained on, learning nothing): every number is checked
        # here once, so the range checks below need not repeat it.
        for section in fields(self):
            part = getattr(self, section.name)
            for option in fields(part):
                value = getattr(part, option.name)
                if any(isinstance(v, float) and not math.isfinite(v)
                       for v in (value if isinstance(value, (list, tuple)) else [value])):
                    raise ConfigError(f"{section.name}.{option.name} must be a finite number, got {value!r}")
        if self.reward.control not in CONTROL_TASKS:
            raise ConfigError(f"reward.control must be one of {', '.join(CONTROL_TASKS)}, got {self.reward.control!r}")
        if self.disc.interaction_statistics not in DISC_STATISTICS:
            raise ConfigError(f"disc.interaction_statistics must be one of {', '.join(DISC_STATISTICS)}, "
                              f"got {self.disc.interaction_statistics!r}")
        if self.disc.interaction_statistics_from < 0:
            raise ConfigError("disc.interaction_statistics_from must be >= 0")
        if self.disc.interaction_statistics_from > 0 and self.disc.interaction_statistics != "demonstrations":
            raise ConfigError("disc.interaction_statistics_from only applies with "
                              "disc.interaction_statistics = \"demonstrations\"; set both or neither")
        if self.disc.loss not in DISC_LOSSES:
            raise ConfigError(f"disc.loss must be one of {', '.join(DISC_LOSSES)}, got {self.disc.loss!r}")
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.run.device):  # torch's own error is a traceback
            raise ConfigError(f"run.device must be cpu, cuda or cuda:N, got {self.run.device!r}")
        for name, value, least in (("n_envs", self.run.n_envs, 1), ("horizon", self.run.horizon, 1),
                                   ("iterations", self.run.iterations, 0), ("seed", self.run.seed, 0)):
            if value < least:
                raise ConfigError(f"run.{name} must be >= {least}, got {value}")
        if self.run.max_episode_steps < 1:
            raise ConfigError(f"run.max_episode_steps must be >= 1, got {self.run.max_episode_steps}")
        if min(self.run.torch_threads, self.run.physics_threads, self.run.update_threads) < 0:
            raise ConfigError("run.torch_threads, run.physics_threads and run.update_threads must be >= 0")
        if self.run.checkpoint_every < 1 or self.run.keep_checkpoints < 0:
            raise ConfigError("run.checkpoint_every must be >= 1 and run.keep_checkpoints >= 0")
        if self.run.keep_every < 0 or self.run.keep_every % self.run.checkpoint_every:
            raise ConfigError(f"run.keep_every must be 0 or a multiple of run.checkpoint_every "
                              f"({self.run.checkpoint_every}), got {self.run.keep_every}")
        if self.ppo.minibatches < 1 or self.ppo.epochs < 1:
            raise ConfigError("ppo.minibatches and ppo.epochs must be >= 1")
        if not 0.0 <= self.run.rsi_probability <= 1.0:
            raise ConfigError("run.rsi_probability must be in [0, 1]")
        separation = self.run.start_separation
        if not (len(separation) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                             for v in separation)
                and MIN_START_SEPARATION <= separation[0] <= separation[1]):
            raise ConfigError(f"run.start_separation must be two finite distances "
                              f"{MIN_START_SEPARATION:g} <= LO <= HI (m), got {separation!r}")
        self.run.start_separation = [float(v) for v in separation]
        weights = {k: getattr(self.reward, k) for k in REWARD_WEIGHTS}
        bad = [f"reward.{k} = {v}" for k, v in weights.items() if not v >= 0.0]
        if bad:
            raise ConfigError(f"reward weights must be finite and >= 0, got {', '.join(bad)}")
        if not 0.0 <= self.reward.approach_weight <= 1.0:
            raise ConfigError("reward.approach_weight must be in [0, 1]")
        if not 0.0 <= self.reward.keep_away_weight <= 1.0:
            raise ConfigError("reward.keep_away_weight must be in [0, 1]")
        if not 0.0 <= self.reward.retreat_weight <= 1.0 - self.reward.keep_away_weight:
            raise ConfigError(f"reward.retreat_weight must be in [0, 1 - keep_away_weight], got "
                              f"{self.reward.retreat_weight} (keep_away_weight {self.reward.keep_away_weight})")
        # Options that switch on a term of one control's reward; under another control they would do nothing.
        for key, owner in (("approach_weight", "damage-max"), ("keep_away_weight", "damage-min"),
                           ("retreat_weight", "damage-min"), ("damage_min_penalty", "damage-min")):
            value = getattr(self.reward, key)
            if value and self.reward.control != owner:
                off = "false" if isinstance(value, bool) else "0"
                raise ConfigError(f"reward.{key} is part of the {owner} reward only (control is "
                                  f"{self.reward.control!r}); set it to {off}")
        for key in ("damage_scale", "keep_away_reach", "keep_away_error_scale", "retreat_speed",
                    "retreat_error_scale", "retreat_reach"):
            value = getattr(self.reward, key)
            if not value > 0.0:
                raise ConfigError(f"reward.{key} must be finite and > 0, got {value}")
        if not self.reward.keep_away_min_height >= 0.0:
            raise ConfigError(f"reward.keep_away_min_height must be finite and >= 0, got "
                              f"{self.reward.keep_away_min_height}")
        self._validate_training()
        return self

    def _validate_training(self) -> None:
        """Ranges of the network, optimiser, discriminator, PPO and schedule options: values out of
        them crashed deep in torch (a negative sigma, learning rate or replay size) or trained nonsense."""
        p, v, d, r, s, o = self.policy, self.value, self.disc, self.reward, self.schedule, self.ppo
        for key, hidden in (("policy.hidden", p.hidden), ("value.hidden", v.hidden), ("disc.hidden", d.hidden)):
            if not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in hidden):
                raise ConfigError(f"{key} must be layer widths >= 1, got {hidden!r}")
        positive = {"policy.lr": p.lr, "value.lr": v.lr, "disc.lr": d.lr, "policy.sigma": p.sigma,
                    "disc.reward_scale": d.reward_scale, "ppo.clip": o.clip, "ppo.max_grad_norm": o.max_grad_norm,
                    "ppo.action_bound": o.action_bound}
        for key, value in positive.items():
            if not value > 0:
                raise ConfigError(f"{key} must be > 0, got {value}")
        at_least = {"disc.w_gp": (d.w_gp, 0), "disc.logit_reg": (d.logit_reg, 0),
                    "disc.weight_decay": (d.weight_decay, 0), "disc.minibatch": (d.minibatch, 1),
                    "disc.updates_per_iteration": (d.updates_per_iteration, 0), "disc.replay_size": (d.replay_size, 1),
                    "ppo.value_coef": (o.value_coef, 0), "ppo.bound_coef": (o.bound_coef, 0),
                    "ppo.kl_target": (o.kl_target, 0), "reward.heading_resample_steps": (r.heading_resample_steps, 1),
                    # A zero error scale is a constant term (a test's approach-only reward); below it, exp grows.
                    **{f"reward.{k}": (getattr(r, k), 0) for k in ("approach_speed", "approach_error_scale",
                                                                    "approach_reach", "heading_speed",
                                                                    "heading_error_scale")},
                    **{f"schedule.{f.name}": (getattr(s, f.name), 0) for f in fields(s)}}
        for key, (value, least) in at_least.items():
            if not value >= least:
                raise ConfigError(f"{key} must be >= {least}, got {value}")
        unit = {"disc.replay_fraction": d.replay_fraction, "disc.replay_keep_probability": d.replay_keep_probability,
                "ppo.gamma": o.gamma, "ppo.lam": o.lam}
        for key, value in unit.items():
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{key} must be in [0, 1], got {value}")
        bounds = o.lr_bounds
        if not (len(bounds) == 2 and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)
                and 0 < bounds[0] <= bounds[1]):
            raise ConfigError(f"ppo.lr_bounds must be two learning rates 0 < LO <= HI, got {bounds!r}")

    def weights(self) -> tuple[float, float, float]:
        """Target (w_motion, w_interaction, w_control) for the configured control task."""
        r = self.reward
        if r.control == "none":
            return r.w_motion, r.w_interaction, 0.0
        return r.w_motion_control, r.w_interaction_control, r.w_control

    def reward_recipe(self) -> dict[str, float]:
        """The settings that shape the configured control's reward, and nothing else: its target
        weights, the options its terms read (an approach or keep-away term's only while its weight
        is > 0) and, with a control reward, when it switches on and ramps in. Two runs with equal
        recipes differ only in their random streams (or their training's length): training samples
        of one reward, which a report may pool; other settings (e.g. damage-max's approach options
        in a damage-min run) cannot change the reward and are left out. Random starts at another
        than the default separation (``run.start_separation``) are part of it too, as
        ``start_separation_lo`` / ``_hi``: they decide in which states the reward is learned."""
        r, s = self.reward, self.schedule
        w_motion, w_interaction, w_control = self.weights()
        recipe: dict[str, float] = {"w_motion": w_motion, "w_interaction": w_interaction}
        if tuple(self.run.start_separation) != DEFAULT_START_SEPARATION:
            recipe.update(start_separation_lo=self.run.start_separation[0],
                          start_separation_hi=self.run.start_separation[1])
        if r.control == "none":
            return recipe
        recipe.update(w_control=w_control, control_start=s.control_start, control_ramp=s.control_ramp)
        if r.control == "heading":
            recipe.update(heading_speed=r.heading_speed, heading_error_scale=r.heading_error_scale,
                          heading_resample_steps=r.heading_resample_steps)
            return recipe
        recipe["damage_scale"] = r.damage_scale
        if r.control == "damage-max":
            recipe["approach_weight"] = r.approach_weight
            if r.approach_weight > 0.0:
                recipe.update(approach_speed=r.approach_speed, approach_error_scale=r.approach_error_scale,
                              approach_reach=r.approach_reach)
        else:
            recipe["keep_away_weight"] = r.keep_away_weight
            if r.keep_away_weight > 0.0:
                recipe.update(keep_away_reach=r.keep_away_reach, keep_away_error_scale=r.keep_away_error_scale,
                              keep_away_min_height=r.keep_away_min_height)
            recipe["retreat_weight"] = r.retreat_weight
            if r.retreat_weight > 0.0:
                recipe.update(retreat_speed=r.retreat_speed, retreat_error_scale=r.retreat_error_scale,
                              retreat_reach=r.retreat_reach)
            if r.damage_min_penalty:  # absent when off, so earlier runs keep their recipes
                recipe["damage_min_penalty"] = 1.0
        return recipe


def paper_preset() -> TrainConfig:
    """The paper's networks and AMP-family defaults (2048 envs x 2 fighters); meant for a GPU."""
    return TrainConfig(run=RunConfig(n_envs=2048, horizon=32, iterations=30_000, checkpoint_every=500)).validate()


def cpu_preset() -> TrainConfig:
    """Small networks and batches that learn visibly within minutes on 2 CPU cores."""
    return TrainConfig(
        # One torch thread during rollouts: torch's OpenMP workers and MuJoCo's physics threads
        # fight over 2 cores (measured: 7x slower iterations with 2 + 2 threads). The updates,
        # which run while the physics is idle, take every core (update_threads = 0).
        run=RunConfig(n_envs=32, horizon=32, iterations=300, checkpoint_every=25, torch_threads=1),
        policy=PolicyConfig(hidden=[256, 128], sigma=0.055, lr=3e-4),
        value=ValueConfig(hidden=[256, 128], lr=3e-4),
        # Replay sized to the smaller batches: ~2k agent transitions per iteration, refreshed in ~50 iterations.
        disc=DiscConfig(hidden=[256, 128], lr=2e-5, minibatch=512, updates_per_iteration=4, replay_size=10_000,
                        replay_keep_probability=0.1),
        schedule=ScheduleConfig(interaction_start=10, interaction_ramp=20, control_start=60, control_ramp=40),
        ppo=PPOConfig(epochs=4, minibatches=4, kl_target=0.02),
    ).validate()


PRESETS = {"cpu": cpu_preset, "paper": paper_preset}


def preset(name: str) -> TrainConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (choose {', '.join(PRESETS)})")
    return PRESETS[name]()


def to_dict(config: TrainConfig) -> dict[str, dict[str, Any]]:
    return asdict(config)


def from_dict(data: dict[str, Any], base: TrainConfig | None = None, source: str = "config") -> TrainConfig:
    """Override ``base`` (default: TrainConfig()) with the sections of ``data``."""
    config = base if base is not None else TrainConfig()
    updates = {}
    known = {f.name: f for f in fields(config)}
    for section, values in data.items():
        if section not in known:
            raise ConfigError(f"{source}: unknown section [{section}]{_did_you_mean(section, known, '[{}]')}")
        if not isinstance(values, dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
        current = getattr(config, section)
        allowed = {f.name: f for f in fields(current)}
        checked = {}
        for key, value in values.items():
            if key not in allowed:
                elsewhere = [f"{other}.{key}" for other in known if other != section
                             and key in {f.name for f in fields(getattr(config, other))}]
                hint = (f" (it is {elsewhere[0]})" if elsewhere
                        else _did_you_mean(key, allowed, f"{section}.{{}}"))
                raise ConfigError(f"{source}: unknown key {section}.{key}{hint}")
            expected = type(getattr(current, key))
            if expected is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
                raise ConfigError(f"{source}: {section}.{key} must be {expected.__name__}, got {value!r}")
            if expected is list:
                # The element type is the default's (hidden: int; lr_bounds, start_separation: float);
                # torch's own error on ``hidden = [64, "a"]`` is a traceback.
                item = type(allowed[key].default_factory()[0])
                if item is float:
                    value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
                if not all(isinstance(v, item) and not isinstance(v, bool) for v in value):
                    raise ConfigError(f"{source}: {section}.{key} must be a list of {item.__name__}, got {value!r}")
            checked[key] = value
        updates[section] = replace(current, **checked)
    try:
        return replace(config, **updates).validate()
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _did_you_mean(name: str, choices: Any, form: str) -> str:
    """`` (did you mean X?)`` for the closest of ``choices`` to a mistyped ``name``, else ``""``."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {form.format(close[0])}?)" if close else ""


def load_toml(path: Path | str, base: TrainConfig | None = None) -> TrainConfig:
    path = Path(path)
    return from_dict(read_toml(path, "config file", ConfigError), base, source=str(path))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def dumps_toml(config: TrainConfig) -> str:
    lines = []
    for section, values in to_dict(config).items():
        lines.append(f"[{section}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in values.items())
        lines.append("")
    return "\n".join(lines)


def save_toml(path: Path | str, config: TrainConfig) -> None:
    from maaip.data.takes import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(dumps_toml(config))

