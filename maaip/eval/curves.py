"""Learning curves of a training run, from ``RUN/metrics.csv`` (one row per iteration).

The CSV needs an ``iteration`` column; every other column is numeric (an empty cell is a
missing value: the line joins the values around it; a column with no value is left out).
By default the columns are grouped into subplots by what they measure, so that a subplot's
lines share a scale (first matching group wins; groups with no column are left out):

    returns and rewards    return | reward
    episode length         episode_length
    falls                  fall | blowup
    discriminators         accuracy | acc | disc | logit
    losses                 loss
    damage                 damage
    fighter distance       distance

``columns`` instead plots exactly the given columns, one subplot each.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from maaip.data.takes import atomic_path
from maaip.errors import MaaipError, one_line, require_suffix

DEFAULT_GROUPS: tuple[tuple[str, str], ...] = (
    # First: time_disc_reward / time_disc_update (seconds) fell in the reward and discriminator
    # panels, squashing the accuracies' 0..1 under a 7 s axis.
    ("time per iteration (s)", r"^time_"),
    ("returns and rewards", r"return|reward"),
    ("episode length", r"episode_length"),
    ("falls", r"fall|blowup"),
    ("discriminators", r"accuracy|(^|_)acc(_|$)|disc|logit"),
    ("losses", r"loss"),
    ("damage", r"damage"),
    ("fighter distance", r"distance"),
)


class CurvesError(MaaipError):
    """The run's metrics cannot be read or plotted."""


def read_metrics_csv(path: Path | str) -> dict[str, np.ndarray]:
    """Columns of a metrics CSV as float arrays (empty cell -> NaN), ``iteration`` first."""
    path = Path(path)
    if not path.is_file():
        raise CurvesError(f"{path}: no such file (a run folder holds metrics.csv once training has logged)")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:  # -sig: a spreadsheet's BOM
            reader = csv.reader(fh)
            header = next(reader, None)
            if not header:
                raise CurvesError(f"{path}: empty CSV")
            header = [h.strip() for h in header]
            if "iteration" not in header:
                raise CurvesError(f"{path}: no 'iteration' column (columns: {', '.join(header[:8])})")
            rows = [r for r in reader if r]
    # A binary file (``report curves ds.h5``) is not text: its decode error was a traceback.
    except UnicodeDecodeError:
        raise CurvesError(f"{path}: not a metrics CSV (binary, not text); give a run folder or its "
                          "metrics.csv") from None
    except csv.Error as exc:
        raise CurvesError(f"{path}: not a metrics CSV ({one_line(exc)})") from None
    except OSError as exc:
        raise CurvesError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not rows:
        raise CurvesError(f"{path}: no rows yet")
    columns: dict[str, np.ndarray] = {}
    for k, name in enumerate(header):
        values = np.full(len(rows), np.nan)
        for i, row in enumerate(rows):
            cell = row[k].strip() if k < len(row) else ""
            if cell == "":
                continue
            try:
                values[i] = float(cell)
            except ValueError:
                raise CurvesError(f"{path}: line {i + 2}, column {name!r}: {cell!r} is not a number") from None
        columns[name] = values
    return {"iteration": columns.pop("iteration"), **columns}


def group_columns(names: list[str], columns: list[str] | None = None) -> list[tuple[str, list[str]]]:
    """Subplots as (title, column names): ``columns`` one per subplot, else DEFAULT_GROUPS."""
    if columns:
        return [(c, [c]) for c in columns]
    taken: set[str] = set()
    groups = []
    for title, pattern in DEFAULT_GROUPS:
        members = [n for n in names if n != "iteration" and n not in taken and re.search(pattern, n)]
        taken.update(members)
        if members:
            groups.append((title, members))
    return groups


def plot_curves(run: Path | str, output: Path | str, columns: list[str] | None = None) -> list[tuple[str, list[str]]]:
    """Plot RUN/metrics.csv (or a CSV path) to ``output`` (PNG, written atomically); returns the subplots."""
    run = Path(run)
    csv_path = run / "metrics.csv" if run.is_dir() else run
    data = read_metrics_csv(csv_path)
    if columns:
        missing = [c for c in columns if c not in data]
        if missing:
            raise CurvesError(f"{csv_path}: no column {', '.join(map(repr, missing))} "
                              f"(columns: {', '.join(list(data)[:12])}{' …' if len(data) > 12 else ''})")
    # Columns with no value at all say nothing: leave them out.
    names = [n for n in data if n == "iteration" or np.isfinite(data[n]).any()]
    groups = group_columns(names, columns)
    if not groups:
        raise CurvesError(f"{csv_path}: no column matches the default groups; pass --columns a,b,c")
    output = require_suffix(output, ".png", "learning curves are drawn as PNG", CurvesError)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_cols = 2 if len(groups) > 1 else 1
    n_rows = math.ceil(len(groups) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(6.0 * n_cols, 3.2 * n_rows), squeeze=False)
    x = data["iteration"]
    for ax, (title, members) in zip(axes.ravel(), groups):
        for name in members:
            y = data[name]
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], label=name, linewidth=1.2, marker="." if ok.sum() < 30 else None)
        ax.set_title(title)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes.ravel()[len(groups):]:
        ax.set_visible(False)
    fig.suptitle(str(run), fontsize=9)
    fig.tight_layout()
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return groups
