"""From command-line choices to a running Trainer: resolve the configuration (preset, TOML
file, flags, or a run being resumed), read the datasets, pick the run folder.

Resolution order: preset -> ``--config`` TOML -> explicit flags. A resumed run takes the
config and dataset paths of its checkpoint; only ``--iterations`` (the new total) and
``--device`` may change.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from maaip.rl.checkpoint import checkpoint_dir, find_checkpoint
from maaip.rl.config import TrainConfig, load_toml, preset
from maaip.rl.demos import DemonstrationError, load_demonstrations
from maaip.rl.trainer import Trainer, TrainError, TrainSummary, resolve_resume


@dataclass
class TrainOptions:
    single: str | None = None
    interaction: str | None = None
    interaction_0: str | None = None
    interaction_1: str | None = None
    config: str | None = None
    preset: str = "cpu"
    control: str | None = None
    out: str | None = None
    resume: str | None = None
    device: str | None = None
    seed: int | None = None
    iterations: int | None = None
    disc_loss: str | None = None
    envs: int | None = None
    bf16: bool | None = None


def resolve_config(opts: TrainOptions) -> TrainConfig:
    config = preset(opts.preset)
    if opts.config:
        config = load_toml(opts.config, base=config)
    run, reward, disc = config.run, config.reward, config.disc
    if opts.device is not None:
        run = replace(run, device=opts.device)
    if opts.seed is not None:
        run = replace(run, seed=opts.seed)
    if opts.iterations is not None:
        run = replace(run, iterations=opts.iterations)
    if opts.envs is not None:
        run = replace(run, n_envs=opts.envs)
    if opts.bf16 is not None:
        run = replace(run, bf16=opts.bf16)
    if opts.control is not None:
        reward = replace(reward, control=opts.control)
    if opts.disc_loss is not None:
        disc = replace(disc, loss=opts.disc_loss)
    return replace(config, run=run, reward=reward, disc=disc).validate()


def interaction_paths(opts: TrainOptions) -> list[str]:
    per_fighter = [opts.interaction_0, opts.interaction_1]
    if any(per_fighter):
        if not all(per_fighter):
            raise TrainError("--interaction-0 and --interaction-1 go together")
        if opts.interaction:
            raise TrainError("give either --interaction or --interaction-0/--interaction-1, not both")
        return [opts.interaction_0, opts.interaction_1]
    if not opts.interaction:
        raise TrainError("an interaction dataset is needed (--interaction duo.h5)")
    return [opts.interaction]


def build_trainer(opts: TrainOptions, progress: Callable[[dict], None] | None = None) -> Trainer:
    if opts.resume:
        run_dir = Path(opts.resume)
        config, state = resolve_resume(run_dir)
        run = config.run
        if opts.iterations is not None:
            run = replace(run, iterations=opts.iterations)
        if opts.device is not None:
            run = replace(run, device=opts.device)
        config = replace(config, run=run).validate()
        sources = state.get("sources") or {}
        single = opts.single or sources.get("single")
        inter = interaction_paths(opts) if (opts.interaction or opts.interaction_0) else sources.get("interaction")
        if not single or not inter:
            raise TrainError(f"{run_dir}: the checkpoint names no datasets; pass --single and --interaction")
        demos = load_demonstrations(single, inter)
        return Trainer(config, demos, run_dir, resume_state=state, progress=progress)
    if not opts.single:
        raise TrainError("a single-actor dataset is needed (--single ds.h5)")
    config = resolve_config(opts)
    run_dir = Path(opts.out) if opts.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    if (checkpoint_dir(run_dir) / "last.pt").exists():
        raise TrainError(f"{run_dir}: already holds a run; use --resume {run_dir} or another --out")
    demos = load_demonstrations(opts.single, interaction_paths(opts))
    return Trainer(config, demos, run_dir, progress=progress)


def format_progress(m: dict) -> str:
    """One progress line per iteration."""
    def f(key: str, fmt: str = ".2f") -> str:
        v = m.get(key)
        return "-" if v is None else format(v, fmt)
    return (f"it {int(m['iteration']):5d}  {f('steps_per_s', ',.0f')} steps/s  "
            f"r {f('reward_total', '.3f')} (M {f('reward_motion', '.2f')} I {f('reward_interaction', '.2f')} "
            f"C {f('reward_control', '.2f')})  ret {f('return_mean', '.1f')}  len {f('episode_length', '.0f')}  "
            f"falls {f('fall_rate')}  D^M {f('dm_acc_demo')}/{f('dm_acc_agent')}  "
            f"D^I0 {f('di0_acc_demo')}/{f('di0_acc_agent')}  D^I1 {f('di1_acc_demo')}/{f('di1_acc_agent')}  "
            f"kl {f('kl', '.3f')}")


def run_training(opts: TrainOptions, progress: Callable[[dict], None] | None = None) -> TrainSummary:
    trainer = build_trainer(opts, progress)
    try:
        return trainer.train()
    finally:
        from maaip.rl import distributed

        distributed.teardown()


__all__ = ["TrainOptions", "run_training", "build_trainer", "format_progress", "resolve_config",
           "DemonstrationError", "find_checkpoint"]
