"""The ``maaip`` command line: parse, call the library, print. No logic lives here."""

from __future__ import annotations

import json
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from maaip.errors import MaaipError

app = typer.Typer(
    help="Motion capture of fighters -> clean datasets -> two physics-based fighters (MAAIP).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)


@app.callback()
def _root() -> None:
    """maaip: ingest -> retarget -> train -> report."""


def fail(message: str) -> None:
    """Print one error line and exit 2 (bad input)."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


@app.command()
def simulate(
    envs: Annotated[int, typer.Option(help="Number of scenes stepped together.")] = 16,
    seconds: Annotated[float, typer.Option(help="Simulated seconds per scene.")] = 5.0,
    actions: Annotated[str, typer.Option(help="random or zero.")] = "random",
    action_scale: Annotated[float, typer.Option(help="Std of random actions, as a share of each joint's bound.")] = 0.3,
    spacing: Annotated[float, typer.Option(help="Distance between the fighters at start (m).")] = 1.5,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    threads: Annotated[int, typer.Option(help="Physics threads (0: all cores).")] = 0,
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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
