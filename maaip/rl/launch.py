"""From command-line choices to a running Trainer: resolve the configuration (preset, TOML
file, flags, or a run being resumed), read the datasets, pick the run folder.

Resolution order: preset -> ``--config`` TOML -> explicit flags. A resumed run takes the
config and dataset paths of its checkpoint; only ``--iterations`` (the new total) and
``--device`` may change. A continuation (:func:`build_continuation`) starts a new run folder
from another run's last checkpoint with a new control reward.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

from maaip.rl.checkpoint import (LAST, CheckpointError, checkpoint_dir, find_checkpoint, load_checkpoint,
                                  require_trained_datasets)
from maaip.rl.config import ConfigError, TrainConfig, load_toml, preset, to_dict
from maaip.rl.demos import DemonstrationError, Demonstrations, load_demonstrations
from maaip.rl.trainer import Trainer, TrainError, TrainSummary, resolve_resume


@dataclass
class TrainOptions:
    single: str | None = None
    interaction: str | None = None
    interaction_0: str | None = None
    interaction_1: str | None = None
    config: str | None = None
    preset: str | None = None  # None: the cpu preset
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
    config = preset(opts.preset or "cpu")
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


#: What a run folder holds besides its checkpoints' last.pt (written by the Trainer).
RUN_FILES = ("config.toml", "metrics.csv", "checkpoints", "tb")


def refuse_edited_config(run_dir: Path, saved: TrainConfig, used: TrainConfig, snapshot: bool = False) -> None:
    """A resumed run trains on its checkpoint's settings (``saved``, with ``--iterations`` /
    ``--device`` applied: ``used``); its config.toml edited by hand was ignored without a word,
    then overwritten with them. An edit, or a file that no longer parses, is an error. From a
    ``snapshot``, the file may hold a later total of iterations (a resume after it)."""
    path = run_dir / "config.toml"
    if not path.is_file():
        return
    keep = "a resumed run keeps its checkpoint's settings; put config.toml back as it was, or start a new run"
    try:
        on_disk = to_dict(load_toml(path, base=saved))
    except ConfigError as exc:
        raise TrainError(f"{exc} ({keep} with --config)") from None
    before, after = to_dict(saved), to_dict(used)
    edited = [f"{section}.{key} = {value!r} (the checkpoint's: {before[section][key]!r})"
              for section, values in on_disk.items() for key, value in values.items()
              if value not in (before[section][key], after[section][key])
              and not (snapshot and (section, key) == ("run", "iterations"))]
    if edited:
        hint = " (--iterations N sets the new total)" if any(e.startswith("run.iterations") for e in edited) else ""
        raise TrainError(f"{path}: edited since the checkpoint: {'; '.join(edited)}; {keep} with --config "
                         f"{path}{hint}; nothing changed")


def refuse_dropping_progress(snapshot: Path, iteration: int) -> None:
    """Going on from a snapshot rewrites last.pt and cuts metrics.csv after it: refused while the
    run's last.pt still loads and is further on (it would be lost without a word)."""
    last = snapshot.parent / LAST
    if last.resolve() == snapshot.resolve() or not last.is_file():
        return
    try:
        done = int(load_checkpoint(last, mmap=True)["iteration"])
    except CheckpointError:  # cut short or damaged: the snapshot is what is left
        return
    if done > iteration:
        raise TrainError(f"{snapshot}: the run's {last.name} is at iteration {done}, past this snapshot's "
                         f"{iteration}; going on from the snapshot would drop iterations {iteration + 1}-{done} "
                         f"(move {last} away first to do so); nothing changed")


def interaction_paths(opts: TrainOptions) -> list[str]:
    per_fighter = [opts.interaction_0, opts.interaction_1]
    if any(per_fighter):
        if opts.interaction:
            raise TrainError("give either --interaction or --interaction-0/--interaction-1, not both")
        if not all(per_fighter):
            raise TrainError("--interaction-0 and --interaction-1 go together")
        return [opts.interaction_0, opts.interaction_1]
    if not opts.interaction:
        raise TrainError("an interaction dataset is needed (--interaction duo.h5)")
    return [opts.interaction]


def build_trainer(opts: TrainOptions, progress: Callable[[dict], None] | None = None) -> Trainer:
    if opts.resume:
        resume = Path(opts.resume)
        run_dir = resume
        # A resumed run keeps its config.toml: a flag that would change it is refused, not ignored.
        fixed = {"--config": opts.config, "--preset": opts.preset, "--control": opts.control, "--out": opts.out,
                 "--seed": opts.seed, "--disc-loss": opts.disc_loss, "--envs": opts.envs, "--bf16": opts.bf16}
        given = [flag for flag, value in fixed.items() if value is not None]
        if given:
            raise TrainError(f"{', '.join(given)} with --resume {run_dir}: a resumed run keeps the settings in its "
                             "config.toml (only --iterations, --device and the dataset paths may change); "
                             "start a new run with --out for other settings")
        config, state = resolve_resume(resume)  # a file that is no checkpoint is named as such first
        if resume.is_file():  # a snapshot: the run goes on from it (last.pt cut short, say)
            if resume.parent.name != "checkpoints":
                raise TrainError(f"{resume}: --resume takes a run folder, or a snapshot in its checkpoints/ folder")
            run_dir = resume.parent.parent
            refuse_dropping_progress(resume, int(state["iteration"]))
        run = config.run
        done = int(state["iteration"])
        if opts.iterations is not None and opts.iterations <= done:
            # It would train nothing and write the smaller total into config.toml.
            raise TrainError(f"{run_dir}: the run is at iteration {done}, and --iterations is the new total, "
                             f"not a count to add: give more than {done} (--iterations {done + opts.iterations} "
                             f"trains {opts.iterations} more); nothing changed")
        if opts.iterations is not None:
            run = replace(run, iterations=opts.iterations)
        if opts.device is not None:
            run = replace(run, device=opts.device)
        used = replace(config, run=run).validate()
        refuse_edited_config(run_dir, config, used, snapshot=resume.is_file())
        config = used
        sources = state.get("sources") or {}
        single = opts.single or sources.get("single")
        inter = interaction_paths(opts) if (opts.interaction or opts.interaction_0) else sources.get("interaction")
        if not single or not inter:
            raise TrainError(f"{run_dir}: the checkpoint names no datasets; pass --single and --interaction")
        recorded = ([] if opts.single else [single]) + ([] if opts.interaction or opts.interaction_0 else inter)
        require_trained_datasets(recorded, run_dir, "--single / --interaction where it is now")
        demos = load_demonstrations(single, inter)
        return Trainer(config, demos, run_dir, resume_state=state, progress=progress)
    if not opts.single:
        raise TrainError("a single-actor dataset is needed (--single ds.h5)")
    config = resolve_config(opts)
    run_dir = Path(opts.out) if opts.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    if (checkpoint_dir(run_dir) / "last.pt").exists():
        raise TrainError(f"{run_dir}: already holds a run; use --resume {run_dir} or another --out")
    # A run stopped before its first checkpoint leaves these; training into them appended a second
    # history to metrics.csv and left the old run's snapshots beside the new one's.
    stale = [name for name in RUN_FILES if (run_dir / name).exists()]
    if stale:
        raise TrainError(f"{run_dir}: holds {', '.join(stale)} of another run (one that stopped before its "
                         "first checkpoint, or files of yours); nothing written: remove them or give another --out")
    demos = load_demonstrations(opts.single, interaction_paths(opts))
    return Trainer(config, demos, run_dir, progress=progress)


def continuation_config(config: TrainConfig, iteration: int, control: str, extra_iterations: int,
                        control_ramp: int | None = None, reward_options: dict[str, Any] | None = None,
                        keep_every: int | None = None, interaction_statistics: str | None = None,
                        episode_steps: int | None = None,
                        start_separation: tuple[float, float] | None = None) -> TrainConfig:
    """``config`` with ``reward.control`` replaced, the control reward switched on at ``iteration``
    (the checkpoint's) with a linear ramp of ``control_ramp`` iterations (default: the config's
    ``schedule.control_ramp``), and ``run.iterations = iteration + extra_iterations``;
    ``reward_options`` set further ``[reward]`` fields (e.g. ``approach_weight``), ``keep_every``
    sets ``run.keep_every`` (snapshots kept for the run's course). ``interaction_statistics``
    ("mixture" or "demonstrations") sets ``disc.interaction_statistics``; "demonstrations"
    holds from ``iteration`` on, so the switch comes at the continuation's first iteration.
    ``episode_steps`` sets ``run.max_episode_steps`` (e.g. the evaluation's 1200, where the
    checkpoint trained on 300-step episodes). ``start_separation`` (LO, HI) m sets
    ``run.start_separation``, the random starts' fighter distance (e.g. the evaluation's
    within-reach 0.9-1.6 m, where training's default 1-3 m rarely puts the fighters in reach).

    Only the reward, the schedule, the interaction discriminators' input statistics, the
    episodes' length limit and starts, and which snapshots are kept change, so the checkpoint's networks,
    normalisers, discriminators and optimisers fit the new run unchanged; the heading task is
    refused (it adds two policy and value inputs).
    """
    if "heading" in (control, config.reward.control):
        raise TrainError("a continuation cannot switch to or from the heading task (it changes the network inputs)")
    if extra_iterations < 0:
        raise TrainError(f"extra iterations must be >= 0, got {extra_iterations}")
    ramp = config.schedule.control_ramp if control_ramp is None else control_ramp
    if ramp < 0:
        raise TrainError(f"control ramp must be >= 0, got {ramp}")
    run = replace(config.run, iterations=iteration + extra_iterations)
    if keep_every is not None:
        run = replace(run, keep_every=keep_every)
    if episode_steps is not None:
        run = replace(run, max_episode_steps=episode_steps)
    if start_separation is not None:
        run = replace(run, start_separation=list(start_separation))
    disc = config.disc
    if interaction_statistics is not None:
        disc = replace(disc, interaction_statistics=interaction_statistics,
                       interaction_statistics_from=iteration if interaction_statistics == "demonstrations" else 0)
    return replace(
        config,
        run=run,
        disc=disc,
        reward=replace(config.reward, control=control, **(reward_options or {})),
        schedule=replace(config.schedule, control_start=iteration, control_ramp=ramp),
    ).validate()


def build_continuation(source: Path | str, out: Path | str, control: str, extra_iterations: int, *,
                       control_ramp: int | None = None, reward_options: dict[str, Any] | None = None,
                       keep_every: int | None = None, interaction_statistics: str | None = None,
                       episode_steps: int | None = None, start_separation: tuple[float, float] | None = None,
                       demos: Demonstrations | None = None,
                       seed: int | None = None, progress: Callable[[dict], None] | None = None) -> Trainer:
    """A new run in ``out`` initialised from ``source``'s last checkpoint with a new control reward.

    The trainer starts from the checkpoint's complete state (policy, value, normalisers,
    discriminators, optimisers, replay buffers, scene states, RNG streams and iteration count
    ``k``) under :func:`continuation_config`: it trains from iteration ``k`` to
    ``k + extra_iterations``, and its metrics and checkpoints go to ``out``; ``source`` is only
    read. Continuations of one checkpoint with different controls therefore differ only in
    their rewards, and one with ``control="none"`` trains exactly as resuming ``source`` would.
    ``demos`` defaults to the datasets the checkpoint names. ``seed`` draws the continuation's
    random streams afresh (:meth:`Trainer.reseed`, recorded as its ``run.seed``): another training
    sample from the same checkpoint, e.g. to see how much a result owes to the streams.
    """
    config, state = resolve_resume(source)
    out = Path(out)
    if out.resolve() == Path(source).resolve():
        raise TrainError(f"{out}: a continuation needs its own folder (to go on in {source}, use --resume)")
    if (checkpoint_dir(out) / "last.pt").exists():
        raise TrainError(f"{out}: already holds a run; pick another folder")
    config = continuation_config(config, int(state["iteration"]), control, extra_iterations, control_ramp,
                                 reward_options, keep_every, interaction_statistics, episode_steps,
                                 start_separation)
    if seed is not None:
        config = replace(config, run=replace(config.run, seed=seed)).validate()
    if demos is None:
        sources = state.get("sources") or {}
        if not sources.get("single") or not sources.get("interaction"):
            raise TrainError(f"{source}: the checkpoint names no datasets; pass the demonstrations")
        demos = load_demonstrations(sources["single"], sources["interaction"])
    trainer = Trainer(config, demos, out, resume_state=state, progress=progress)
    if seed is not None:
        trainer.reseed(seed)
    return trainer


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


__all__ = ["TrainOptions", "run_training", "build_trainer", "build_continuation", "continuation_config",
           "format_progress", "resolve_config",
           "DemonstrationError", "find_checkpoint"]
