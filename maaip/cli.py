"""The ``maaip`` command line: parse, call the library, print. No logic lives here."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from maaip.errors import MaaipError, counted

if TYPE_CHECKING:
    from rich.progress import Progress

app = typer.Typer(
    help="Motion capture of fighters -> clean datasets -> two physics-based fighters (MAAIP).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
# No markup: what we print holds the user's paths, labels and TOML keys, which may hold [brackets].
console = Console(markup=False)
err_console = Console(stderr=True, markup=False)


def _print_version(asked: bool) -> None:
    if asked:
        from importlib.metadata import version

        typer.echo(f"maaip {version('maaip')}")
        raise typer.Exit()


def _require_usable_gl() -> None:
    """Before a command imports mujoco: a MUJOCO_GL it does not know ends that import in a traceback."""
    from maaip.gl import setting_problem

    problem = setting_problem()
    if problem:
        fail(problem)


@app.callback()
def _root(
    ctx: typer.Context,
    version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                          help="Print maaip's version and exit.")] = False,
) -> None:
    """maaip: ingest -> retarget -> train -> report."""
    if ctx.invoked_subcommand != "report":  # the report group decides per report (curves needs no mujoco)
        _require_usable_gl()


def _progress(as_json: bool) -> Progress:
    """A transient progress bar on stderr; none for --json or when stderr is no terminal (it left a blank line)."""
    from rich.progress import Progress

    return Progress(console=err_console, transient=True, disable=as_json or not err_console.is_terminal)


def say(label: str, message: str) -> None:
    """One ``error:`` or ``note:`` line on stderr, the label coloured."""
    style = "bold red" if label == "error" else "yellow"
    err_console.print(Text.assemble((f"{label}:", style), " ", message), highlight=False, soft_wrap=True)


def fail(message: str) -> None:
    """Print one error line and exit 2 (bad input)."""
    say("error", message)
    raise typer.Exit(2)


@app.command(rich_help_panel="Pipeline")
def ingest(
    paths: Annotated[list[str], typer.Argument(help="Capture files or folders (.c3d, .tsv, .bvh; captures.toml).")],
    output: Annotated[str, typer.Option("-o", "--output", help="takes.h5 to write.")] = "takes.h5",
    markerset: Annotated[Optional[str], typer.Option(help="Marker set name or TOML file (default: detect).")] = None,
    rate: Annotated[float, typer.Option(help="Output rate (Hz); train needs the policy's 30 Hz.")] = 30.0,
    max_gap_ms: Annotated[float, typer.Option(help="Longest gap filled (ms); longer gaps split clips.")] = 50.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Read captures, split actors, drop contact-loss frames, fill short gaps, resample, write takes.h5."""
    from dataclasses import replace

    from maaip.data.cleaning import CleaningConfig
    from maaip.data.ingest import IngestConfig, ingest as run_ingest

    config = IngestConfig(rate_out=rate, markerset=markerset,
                          cleaning=replace(CleaningConfig(), max_gap_s=max_gap_ms / 1000.0))
    tables: list[Table] = []
    with _progress(as_json) as progress:
        task = progress.add_task("ingest", total=None)

        def on_start(index: int, total: int, name: str) -> None:
            progress.update(task, total=total, completed=index, description=f"ingest {name}")

        def on_done(summary, error) -> None:
            progress.advance(task)
            if error is not None:
                say("error", error["error"])
            elif summary is not None and not as_json:  # (neither: a file skipped, said below)
                table = Table(title=f"{summary.name} ({summary.format}, {summary.source})")
                for column in ("actors", "frames in", "frames out", "clips", "removed (frames)",
                               "flagged (samples)", "filled"):
                    table.add_column(column, overflow="fold")
                removed = ", ".join(f"{k} {v}" for k, v in summary.removed.items() if v) or "none"
                flagged = ", ".join(f"{k} {v}" for k, v in summary.flagged.items() if v) or "none"
                table.add_row(", ".join(summary.actors), f"{summary.frames_in} @ {summary.rate_in:g} Hz",
                              f"{summary.frames_out} @ {summary.rate_out:g} Hz", str(summary.clips), removed,
                              flagged, str(summary.filled))
                tables.append(table)

        try:
            result = run_ingest(paths, output, config, on_start, on_done)
        except MaaipError as exc:
            progress.stop()
            fail(str(exc))
    for table in tables:  # after the progress bar (on stderr) is gone
        console.print(table)
    if as_json:
        typer.echo(json.dumps(result.to_dict()))
    else:
        for skipped in result.skipped:
            say("note", f"{skipped['why']}: skipped")
        for summary in result.takes:
            for note in summary.notes:  # what the file says or lacks, and what became of the take
                say("note", f"{summary.name} ({summary.source}): {note}")
        from maaip.sim.scene import POLICY_HZ

        if rate != POLICY_HZ and result.takes:
            say("note", f"clips at {rate:g} Hz: maaip train and report imitation need {POLICY_HZ} Hz ones (the "
                        "fighters' policy rate); render and export-bvh take any rate")
        if markerset is not None and result.takes and all(t.format == "bvh" for t in result.takes):
            say("note", f"--markerset {markerset} was not used: BVH takes hold joints, not markers "
                        "(retarget maps them through a joint map)")
        if result.output is not None:
            console.print(f"wrote {counted(len(result.takes), 'take')} to {result.output}", soft_wrap=True)
    if result.errors:
        if result.output is None and not as_json and (len(result.errors) > 1 or result.skipped):
            say("error", "no input could be read; nothing written")  # one bad file's line says it all
        raise typer.Exit(2)


@app.command(rich_help_panel="Pipeline")
def retarget(
    takes: Annotated[str, typer.Argument(help="takes.h5 written by maaip ingest.")],
    single: Annotated[str, typer.Option("--single", help="Single-actor dataset to write.")] = "ds.h5",
    interaction: Annotated[str, typer.Option("--interaction", help="Two-actor interaction dataset to write.")] = "duo.h5",
    also_single: Annotated[bool, typer.Option("--also-single", help="Add each actor of two-actor takes to the single-actor set.")] = False,
    agents: Annotated[Optional[str], typer.Option("--agents", help="Actors of fighter 0 and 1, e.g. A,B.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Fit the simulation humanoid to every actor of every take; write the HDF5 training datasets."""
    from maaip.data.datasets import build_interaction, build_single, check_dataset_outputs, write_datasets
    from maaip.data.retarget import retarget_takes

    pair = None
    if agents is not None:
        names = [a.strip() for a in agents.split(",")]
        if len(names) != 2 or not all(names) or names[0] == names[1]:
            fail(f"--agents {agents!r}: give two different actor names, e.g. A,B")
        pair = (names[0], names[1])
    try:
        check_dataset_outputs(single, interaction, takes)
        with _progress(as_json) as progress:
            task = progress.add_task("retarget", total=None)

            def on_progress(done: int, total: int, label: str) -> None:
                progress.update(task, total=total, completed=done, description=f"retarget {label}")

            clips, pairs, report = retarget_takes(takes, also_single=also_single, agents=pair, progress=on_progress)
        attrs = {"sources": report["sources"], "settings": report["settings"]}
        summary = {"clips": report["clips"], "takes": report["takes"], "single": {"clips": 0, "transitions": 0},
                   "interaction": {"clips": 0, "transitions": 0}, "errors": report["errors"]}
        ds = build_single(clips, attrs) if clips else None
        duo = build_interaction(pairs, attrs) if pairs else None
        write_datasets(single=None if ds is None else (single, ds),
                       interaction=None if duo is None else (interaction, duo))
        if ds is not None:
            summary["single"] = {"clips": len(ds.clips), "transitions": ds.n_transitions}
        if duo is not None:
            summary["interaction"] = {"clips": len(duo.pairs), "transitions": duo.n_transitions}
    except MaaipError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(summary))
        if report["errors"]:
            raise typer.Exit(2)
        return
    for error in report["errors"]:  # takes skipped, as ingest skips a bad file
        say("error", error["error"])
    if not clips and not pairs:
        if len(report["errors"]) == 1:  # its line says it all
            raise typer.Exit(2)
        fail(f"{takes}: no take could be retargeted; nothing written")
    table = Table(title=f"retarget: {takes} (errors in mm)", box=box.SIMPLE_HEAD, pad_edge=False)
    for column in ("take", "actor"):  # folded, not cut: take names often differ only at the end
        table.add_column(column, overflow="fold")
    for column in ("clip", "frames", "RMSE", "max", "feet\nbelow\nfloor"):
        table.add_column(column, justify="right", no_wrap=True)
    table.add_column("worst\npoint\nRMSE", overflow="fold")  # a mislabelled marker shows here first
    for c in report["clips"]:
        worst = "-" if c["worst_point"] is None else f"{c['worst_point']} {c['worst_point_rmse_mm']:.1f}"
        table.add_row(c["take"], c["actor"], str(c["clip"]), str(c["frames"]), f"{c['marker_rmse_mm']:.1f}",
                      f"{c['max_error_mm']:.1f}", f"{c['foot_penetration_mm']:.1f}", worst)
    console.print(table)
    for key, path in (("single", single), ("interaction", interaction)):
        if summary[key]["clips"]:
            console.print(f"wrote {counted(summary[key]['clips'], 'clip')}, "
                          f"{summary[key]['transitions']} transitions to {path}")
        else:
            missing = {"single": "no single-actor clips (--also-single adds the actors of two-actor takes)",
                       "interaction": "no two-actor pair of clips"}[key]
            console.print(f"{missing}: {path} not written")
    if report["errors"]:
        raise typer.Exit(2)


@app.command(rich_help_panel="Pipeline")
def train(
    single: Annotated[Optional[str], typer.Option(help="Single-actor dataset ds.h5 (motion prior).")] = None,
    interaction: Annotated[Optional[str], typer.Option(help="Interaction dataset duo.h5 (both fighters).")] = None,
    interaction_0: Annotated[Optional[str], typer.Option("--interaction-0", help="Interaction dataset of fighter 0.")] = None,
    interaction_1: Annotated[Optional[str], typer.Option("--interaction-1", help="Interaction dataset of fighter 1.")] = None,
    config: Annotated[Optional[str], typer.Option(help="TOML file overriding the preset.")] = None,
    preset: Annotated[Optional[str], typer.Option(help="cpu (the default) or paper.")] = None,
    control: Annotated[Optional[str], typer.Option(help="none, damage-min, damage-max or heading.")] = None,
    out: Annotated[Optional[str], typer.Option(help="Run folder (default runs/DATE-TIME).")] = None,
    resume: Annotated[Optional[str], typer.Option(help="Run folder to continue from its last checkpoint.")] = None,
    device: Annotated[Optional[str], typer.Option(help="cpu or cuda.")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Random seed.", min=0)] = None,
    iterations: Annotated[Optional[int], typer.Option(help="Total iterations (a resumed run continues up to it).")] = None,
    disc_loss: Annotated[Optional[str], typer.Option("--disc-loss", help="gail or lsgan.")] = None,
    envs: Annotated[Optional[int], typer.Option(help="Environments per process.")] = None,
    bf16: Annotated[Optional[bool], typer.Option("--bf16/--no-bf16", help="bf16 autocast of policy/value passes.")] = None,
) -> None:
    """Train the two fighters: motion prior + per-fighter interaction priors + MAPPO (MAAIP)."""
    from maaip.rl.launch import TrainOptions, format_progress, run_training

    opts = TrainOptions(single=single, interaction=interaction, interaction_0=interaction_0,
                        interaction_1=interaction_1, config=config, preset=preset, control=control, out=out,
                        resume=resume, device=device, seed=seed, iterations=iterations, disc_loss=disc_loss,
                        envs=envs, bf16=bf16)
    try:
        summary = run_training(opts, progress=lambda m: console.print(format_progress(m), highlight=False, soft_wrap=True))
    except MaaipError as exc:
        fail(str(exc))
    if not summary.is_main:
        return
    state = "interrupted, checkpoint saved" if summary.interrupted else "done"
    console.print(f"{summary.run_dir}: {counted(summary.iterations, 'iteration')} ({state})", highlight=False,
                  soft_wrap=True)


@app.command(rich_help_panel="Results")
def render(
    source: Annotated[str, typer.Argument(help="A ds.h5 / duo.h5 dataset, or a trained RUN folder (a seeded bout of its policy).")],
    output: Annotated[str, typer.Option("-o", "--output", help="bout.mp4, or a folder (no suffix) for PNG frames.")],
    clip: Annotated[Optional[str], typer.Option(help="Clip name or index (duo.h5: either fighter's clip or the pair's prefix).")] = None,
    fps: Annotated[Optional[float], typer.Option(help="Frames per second (default: the clip's rate); playback stays real-time.")] = None,
    width: Annotated[int, typer.Option(help="Frame width (even).")] = 640,
    height: Annotated[int, typer.Option(help="Frame height (even).")] = 480,
    frames: Annotated[Optional[int], typer.Option(help="Render at most this many frames.")] = None,
    shadows: Annotated[bool, typer.Option(help="Cast shadows (about 3x slower with software OpenGL).")] = False,
) -> None:
    """Render a dataset clip or pair, or a bout of a trained run's policy, headlessly (mp4 or PNG frames)."""
    from maaip.eval.render import render_source

    try:
        summary = render_source(source, output, clip=clip, fps=fps, width=width, height=height, max_frames=frames,
                                shadows=shadows)
    except MaaipError as exc:
        fail(str(exc))
    console.print(f"wrote {summary.output}: {summary.label}, {counted(summary.frames, 'frame')} at {summary.fps:g} fps, "
                  f"{counted(summary.fighters, 'fighter')}", highlight=False)


@app.command("export-bvh", rich_help_panel="Results")
def export_bvh(
    dataset: Annotated[str, typer.Argument(help="A ds.h5 or duo.h5 dataset.")],
    output: Annotated[str, typer.Option("-o", "--output", help="The .bvh file to write.")],
    clip: Annotated[Optional[str], typer.Option(help="Clip name or index (default: the first).")] = None,
    fighter: Annotated[Optional[int], typer.Option(help="duo.h5: fighter 0 or 1 (default: the one --clip names, else 0).")] = None,
) -> None:
    """Export a retargeted clip as BVH (Y-up, centimetres, the humanoid's 15 joints) for Blender."""
    from maaip.eval.bvh_export import export_bvh as run_export

    try:
        summary = run_export(dataset, output, clip=clip, fighter=fighter)
    except MaaipError as exc:
        fail(str(exc))
    console.print(f"wrote {summary.output}: {summary.clip} (fighter {summary.fighter}), {counted(summary.frames, 'frame')} "
                  f"at {summary.rate:g} Hz", highlight=False)


report_app = typer.Typer(help="Reports on trained runs: damage, heading, imitation, curves.", no_args_is_help=True)
app.add_typer(report_app, name="report", rich_help_panel="Results")


@report_app.callback()
def _report(ctx: typer.Context) -> None:
    if ctx.invoked_subcommand != "curves":
        _require_usable_gl()


@report_app.command("curves")
def report_curves(
    run: Annotated[str, typer.Argument(help="A run folder (with metrics.csv) or a metrics CSV file.")],
    output: Annotated[str, typer.Option("-o", "--output", help="The PNG to write.")] = "curves.png",
    columns: Annotated[Optional[str], typer.Option(help="Comma-separated columns to plot (default: grouped by kind).")] = None,
) -> None:
    """Plot a run's learning curves from its metrics.csv."""
    from maaip.eval.curves import plot_curves

    names = [c.strip() for c in columns.split(",") if c.strip()] if columns else None
    try:
        groups = plot_curves(run, output, names)
    except MaaipError as exc:
        fail(str(exc))
    console.print(f"wrote {output}: " + "; ".join(f"{title} ({len(cols)})" for title, cols in groups), highlight=False)


@report_app.command("imitation")
def report_imitation(
    run: Annotated[str, typer.Argument(help="A trained run folder.")],
    single: Annotated[Optional[str], typer.Option(help="The single-actor dataset (default: the run's).")] = None,
    interaction: Annotated[Optional[str], typer.Option(help="The interaction dataset (default: the run's).")] = None,
    envs: Annotated[int, typer.Option(help="Seeded scenes rolled out.", min=1)] = 8,
    steps: Annotated[int, typer.Option(help="Policy steps per scene.", min=1)] = 300,
    seed: Annotated[int, typer.Option(help="Seed of the scenes.", min=0)] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Discriminator-free imitation scores of a run's rollouts against the datasets."""
    from maaip.eval.imitation import report_imitation_run

    try:
        report = report_imitation_run(run, single, interaction, envs=envs, steps=steps, seed=seed)
    except MaaipError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(report.to_dict()))
        return
    _print_imitation(report, run)


def _print_imitation(report, run: str) -> None:
    scores = Table(title=f"imitation of {run} ({report.envs} scenes x {report.steps} steps)")
    for column in ("score", "single-actor data", "interaction data"):
        scores.add_column(column, justify="left" if column == "score" else "right")
    priors = (report.single, report.interaction)
    rows = (("nearest-neighbour ratio (1 = data)", lambda p: f"{p.nearest_neighbour.ratio:.2f}"),
            ("classifier accuracy (0.5 = data)", lambda p: f"{p.classifier.accuracy:.3f}"),
            ("linear-probe accuracy", lambda p: f"{p.classifier.linear_accuracy:.3f}"),
            ("clip coverage", lambda p: f"{p.coverage.clips_won} of {p.coverage.n_clips}"))
    for label, cell in rows:
        scores.add_row(label, *("-" if p is None else cell(p) for p in priors))
    console.print(scores)
    data_distance = "" if report.data_mean_distance_m is None else f"; the data {report.data_mean_distance_m:.2f} m"
    engagement = Table(title=f"engagement (fighters {report.mean_distance_m:.2f} m apart on average{data_distance})",
                       caption="thrown: a hand 0.5 m ahead of the pelvis; on target: a glove within 1 cm of "
                               "the opponent's head, torso or pelvis. Counted apart: hooks and short "
                               "punches reach the target without counting as thrown.",
                       caption_justify="left")
    for column in ("per fighter", "f0", "f1", "data f0", "data f1"):
        engagement.add_column(column, justify="left" if column == "per fighter" else "right")
    for label, rollout, data in (("falls / min", report.falls_per_minute, []),
                                 ("hits / min (> 10 N)", report.hits_per_minute, []),
                                 ("hand speed (m/s)", report.hand_speed_m_s, report.data_hand_speed_m_s),
                                 ("punches thrown / min", report.punches_per_minute, report.data_punches_per_minute),
                                 ("gloves on target / min", report.landed_per_minute, report.data_landed_per_minute)):
        cells = [f"{v:.2f}" for v in rollout] or ["-", "-"]
        engagement.add_row(label, *cells, *([f"{v:.2f}" for v in data] or ["-", "-"]))
    console.print(engagement)


def _figure(value: float | int) -> str:
    """A table figure: about four significant digits (1659 N, 137.7 N, 0.35), so a row of
    fighter pairs fits 80 columns when damages run into the thousands."""
    if not isinstance(value, float):
        return str(value)
    return f"{value:.2f}" if abs(value) < 100 else f"{value:.1f}" if abs(value) < 1000 else f"{value:.0f}"


def _print_results(results: list, labels: list[str], columns: list[tuple[str, str]], title: str,
                   caption: str | None = None) -> None:
    """One row per run (``labels``: the runs' names, told apart); each cell holds fighter 0's and
    fighter 1's values, so 80 columns suffice."""
    table = Table(title=title, caption=caption, box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("run", overflow="fold", min_width=min(max(map(len, labels)), 12))  # never squeezed away
    table.add_column("control", no_wrap=True)
    for _, header in columns:
        table.add_column(f"{header}\nf0 / f1", justify="right", no_wrap=True)
    for r, label in zip(results, labels):
        table.add_row(label, r.control, *(" / ".join(map(_figure, getattr(r, key))) for key, _ in columns))
    console.print(table)


#: `report damage` and `report heading`: where the seeded episodes start.
StartsFrom = Annotated[Optional[str], typer.Option(
    "--starts-from", help="Start the episodes from this interaction dataset's paired states (duo.h5: "
                          "mid-bout, as recorded) instead of random placements.")]


#: `report damage` and `report heading`: how far apart random placements put the fighters.
Separation = Annotated[Optional[str], typer.Option(
    "--separation", metavar="LO,HI", help="Random placements' distance between the fighters' pelvises, in "
                                          "metres (default 1,3, as in training; the recorded sparring keeps "
                                          "about 0.9,1.6).")]


#: `report damage` and `report heading`: what a fall does to an episode.
OnFall = Annotated[str, typer.Option(
    "--on-fall", help="end: a fall ends the episode (as in training); restart: the scene restarts from a "
                      "fresh start and the episode goes on, so every episode lasts --length steps.")]


def _evaluate(runs: list[str], episodes: int, length: int, seed: int, out: str, as_json: bool, heading: bool,
              starts_from: Optional[str], on_fall: str, separation: Optional[str]) -> None:
    from maaip.data.takes import check_writable
    from maaip.eval.reports import (Starts, compare_pooled, compare_to_imitation, evaluate_runs, parse_separation,
                                    report_document, run_labels, write_damage_report, write_heading_report)

    try:
        check_writable(out, folder=True)  # before minutes of evaluation, not after
        placement = parse_separation(separation) if separation else None
        starts = Starts.from_interaction(starts_from) if starts_from else None
        results = evaluate_runs(runs, episodes=episodes, length=length, seed=seed, heading=heading, starts=starts,
                                on_fall=on_fall, separation=placement)
        comparisons = [] if heading else compare_to_imitation(results)
        pooled = [] if heading else compare_pooled(results)
        document = report_document(results, comparisons, pooled)
        files = (write_heading_report if heading else write_damage_report)(results, out, document)
    except MaaipError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(document))
        return
    falls = "falls: how often the fighter fell " + (
        "(each restarts the scene)" if on_fall == "restart" else "(a fall ends the episode)")
    labels = run_labels(results)
    label_of = {r.run: label for r, label in zip(results, labels)}
    if heading:
        _print_results(results, labels, [("heading_return", "return"), ("falls", "falls")],
                       f"Average normalised heading return ({episodes} episodes x {length} steps "
                       f"from {results[0].starts})", caption=falls)
        for r in results:
            if r.control != "heading":
                say("note", f"{r.run} was trained with control {r.control!r}, not on the heading task: its policy "
                            "never sees the target, so its return is a baseline, not a result")
    else:
        _print_results(results, labels, [("received", "recv"), ("dealt", "dealt"), ("hands_share", "hands"),
                                 ("episodes_hit", "hit"), ("falls", "falls")],
                       f"Mean cumulative damage in N ({episodes} episodes x {length} steps "
                       f"from {results[0].starts})",
                       caption="hands: share of the damage dealt by the hands (punches)\n"
                               "hit: episodes in which the fighter received any damage\n" + falls)
    for r, label in zip(results, labels):  # the heading task should keep the interaction: how far apart shows it
        console.print(f"{label}: fighters {r.distance_m:.2f} m apart on average, "
                      f"{r.closest_m:.2f} m at the closest; bouts of {r.bout_steps:.0f} steps", highlight=False)
    if comparisons:
        baselines = list(dict.fromkeys(c.baseline_run for c in comparisons))
        console.print(f"against the imitation-only run{'s' if len(baselines) > 1 else ''} "
                      f"{', '.join(baselines)} on the same starts (the paper: damage-min receives less, damage-max "
                      "deals more); P: paired bootstrap over the episodes, near 1 = beyond the choice of starts:",
                      highlight=False)
        for c in comparisons:
            ceiling = "" if c.ceiling is None else f"; a run never hit: {c.ceiling:.3f}"
            against = f" vs {label_of[c.baseline_run]}" if len(baselines) > 1 else ""
            console.print(f"  {'yes' if c.held else 'no '}  {c.describe()}  ({label_of[c.run]}{against}, "
                          f"P {c.p:.3f}{ceiling})", highlight=False)
    if pooled:
        console.print("pooled over training samples (the runs of one control reward and recipe against the "
                      "imitation-only ones); P: bootstrap over the runs and the episodes:", highlight=False)
        for c in pooled:
            console.print(f"  {'yes' if c.held else 'no '}  {c.describe()}  (P {c.p:.3f})", highlight=False)
    if not heading:
        if not any(r.made_contact for r in results):
            console.print("no fighter touched the other in any episode: these policies do not engage yet "
                          "(`maaip report imitation` shows punches thrown and gloves on target per minute)",
                          highlight=False)
    console.print("wrote " + ", ".join(str(p) for p in files.paths()), highlight=False, soft_wrap=True)


@report_app.command("damage")
def report_damage(
    runs: Annotated[list[str], typer.Argument(help="Trained run folders.")],
    episodes: Annotated[int, typer.Option(help="Seeded episodes per run (the paper: 32).")] = 32,
    length: Annotated[int, typer.Option(help="Policy steps per episode (the paper: 1200).")] = 1200,
    seed: Annotated[int, typer.Option(help="Seed of the initial states (the same for every run).", min=0)] = 0,
    out: Annotated[str, typer.Option(help="Folder for damage.csv/.md/.json/.png.")] = "reports",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    starts_from: StartsFrom = None,
    on_fall: OnFall = "end",
    separation: Separation = None,
) -> None:
    """Damage received and dealt per fighter (the paper's Table 1)."""
    _evaluate(runs, episodes, length, seed, out, as_json, heading=False, starts_from=starts_from, on_fall=on_fall,
              separation=separation)


@report_app.command("heading")
def report_heading(
    runs: Annotated[list[str], typer.Argument(help="Trained run folders.")],
    episodes: Annotated[int, typer.Option(help="Seeded episodes per run (the paper: 32).")] = 32,
    length: Annotated[int, typer.Option(help="Policy steps per episode (the paper: 500).")] = 500,
    seed: Annotated[int, typer.Option(help="Seed of the initial states and targets.", min=0)] = 0,
    out: Annotated[str, typer.Option(help="Folder for heading.csv/.md/.json/.png.")] = "reports",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    starts_from: StartsFrom = None,
    on_fall: OnFall = "end",
    separation: Separation = None,
) -> None:
    """Average normalised heading return per fighter (the paper's Table 2)."""
    _evaluate(runs, episodes, length, seed, out, as_json, heading=True, starts_from=starts_from, on_fall=on_fall,
              separation=separation)


@app.command(rich_help_panel="Results")
def export(
    run: Annotated[str, typer.Argument(help="A trained run folder.")],
    output: Annotated[str, typer.Option("-o", "--output", help="The .onnx file to write.")] = "fighter.onnx",
) -> None:
    """Export the run's policy (observation normalisation included) as ONNX for game engines."""
    from maaip.eval.onnx_export import export_onnx

    try:
        exported = export_onnx(run, output)
    except MaaipError as exc:
        fail(str(exc))
    console.print(f"wrote {exported.path}: {exported.signature()}", highlight=False, soft_wrap=True)


@app.command(rich_help_panel="Tools")
def synth(
    output: Annotated[str, typer.Option("-o", "--output", help="Folder for the .c3d files and their truth.")],
    seconds: Annotated[float, typer.Option(help="Length of the two-fighter sparring take (s, >= 6).")] = 20.0,
    shadow_seconds: Annotated[float, typer.Option(help="Length of the shadow-boxing take (s, >= 4).")] = 10.0,
    seed: Annotated[int, typer.Option(help="Random seed (same seed, same files).", min=0)] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace spar.c3d, shadow.c3d and their truth "
                                                        "if the folder has them.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Write synthetic Qualisys captures (sparring + shadow boxing, 200 Hz C3D) with ground truth."""
    from maaip.data.synth import synthesize

    try:
        takes = synthesize(output, seconds, shadow_seconds, seed, overwrite=force)
    except MaaipError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps({"takes": takes}))
        return
    table = Table(title=f"synthetic captures (seed {seed})")
    for column in ("take", "actors x markers", "frames", "corrupted samples", "landed punches"):
        table.add_column(column)
    for take in takes:
        corrupted = "\n".join(f"{k} {v}" for k, v in take["corrupted"].items() if v) or "none"
        table.add_row(take["name"], f"{take['actors']} x {take['markers'] // take['actors']}",
                      f"{take['frames']} @ {take['rate']:g} Hz", corrupted,
                      f"{take['punches_landed']} of {take['punches']}")
    console.print(table)
    for take in takes:
        console.print(f"wrote {take['c3d']} and {take['truth']} ({take['bytes'] / 1e6:.1f} MB)", highlight=False)


@app.command(rich_help_panel="Tools")
def simulate(
    envs: Annotated[int, typer.Option(help="Number of scenes stepped together.")] = 16,
    seconds: Annotated[float, typer.Option(help="Simulated seconds per scene.")] = 5.0,
    actions: Annotated[str, typer.Option(help="random or zero.")] = "random",
    action_scale: Annotated[float, typer.Option(help="Std of random actions, as a share of each joint's bound.", min=0.0)] = 0.3,
    spacing: Annotated[float, typer.Option(help="Distance between the fighters at start (m).")] = 1.5,
    seed: Annotated[int, typer.Option(help="Random seed.", min=0)] = 0,
    threads: Annotated[int, typer.Option(help="Physics threads (0: all cores).", min=0)] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Run a bout with random (or zero) actions and report speed, falls, blow-ups and damage."""
    from maaip.sim.bout import run_bout

    try:
        summary = run_bout(envs, seconds, actions, action_scale, seed, spacing, threads)
    except (MaaipError, ValueError) as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(summary.to_dict()))
        return
    table = Table(title=f"bout: {summary.envs} scenes x {summary.seconds:.1f} s ({actions} actions)")
    table.add_column("")
    table.add_column("fighter 0", justify="right")
    table.add_column("fighter 1", justify="right")
    table.add_row("falls", *map(str, summary.falls[:2]))
    table.add_row("damage received (N)", *(f"{v:.1f}" for v in summary.damage_received[:2]))
    table.add_row("damage dealt (N)", *(f"{v:.1f}" for v in summary.damage_dealt[:2]))
    console.print(table)
    console.print(
        f"{summary.steps_per_s:,.0f} scene policy steps/s ({summary.physics_steps_per_s:,.0f} physics steps/s), "
        f"{summary.episodes} episodes ended, {summary.blowups} blow-ups"
    )


@app.command(rich_help_panel="Tools")
def inspect(
    file: Annotated[str, typer.Argument(help="A takes.h5, ds.h5 or duo.h5 written by maaip.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Describe and validate a maaip file: kind, schema, observation spec, clips, fit errors."""
    from maaip.data.inspect import inspect_file

    try:
        summary = inspect_file(file)
    except MaaipError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(summary))
        return
    table = Table(title=f"{summary['file']} ({summary['kind']})", show_header=False)
    listed = []
    for key, value in summary.items():
        if key not in ("file", "kind"):
            value = readable_figures(value)
            records = records_table(key, value)
            if records is not None:  # a table of its own below, at the full width
                listed.append(records)
                table.add_row(key, f"{len(value)} (below)")
            else:
                table.add_row(key, json.dumps(value) if isinstance(value, (dict, list)) else str(value))
    console.print(table)
    for records in listed:
        console.print(records)


def records_table(title: str, value: Any) -> Table | None:
    """A list of records that share their keys (a takes file's takes) as a table, a row each; else None."""
    if not (isinstance(value, list) and value and all(isinstance(v, dict) for v in value)):
        return None
    keys = list(value[0])
    if any(list(v) != keys for v in value):
        return None
    table = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False)
    for key in keys:
        numeric = all(isinstance(v[key], (int, float)) for v in value)
        table.add_column(key, justify="right" if numeric else "left", overflow="fold")
    for record in value:
        table.add_row(*(", ".join(map(str, v)) if isinstance(v, list) else str(v) for v in record.values()))
    return table


def readable_figures(value: Any) -> Any:
    """``value`` with every float cut to four significant digits, for the table (``--json`` keeps them all)."""
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, dict):
        return {k: readable_figures(v) for k, v in value.items()}
    if isinstance(value, list):
        return [readable_figures(v) for v in value]
    return value


def main() -> None:
    app()


if __name__ == "__main__":
    main()
