"""Result tables written four ways: CSV, Markdown, JSON and a PNG grouped bar chart.

    write_table(rows, "reports", "damage", "Mean damage received (N)", chart="received", error="received_std")

``rows`` are dicts with the same keys, one per run. A value is a string, a number, or a list
of numbers with one entry per fighter; such a list becomes the columns ``key (fighter 0)``,
``key (fighter 1)`` … in CSV and Markdown and stays a list in JSON. The chart draws, for each
row (a run, labelled by ``label``), one bar per fighter of the list column ``chart``, with
``error`` (a list column of the same length) as error bars.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maaip.data.takes import atomic_path
from maaip.errors import MaaipError

Value = str | int | float | bool | None | list[float]


class TableError(MaaipError):
    """Rows that cannot be written as a table."""


@dataclass(frozen=True)
class TableFiles:
    csv: Path
    markdown: Path
    json: Path
    png: Path | None
    #: further files written beside the table (e.g. the per-episode sums behind it)
    extra: tuple[Path, ...] = ()

    def paths(self) -> list[Path]:
        return [p for p in (self.csv, self.markdown, self.json, self.png, *self.extra) if p is not None]


def _is_list(value: Any) -> bool:
    return isinstance(value, (list, tuple))


def _check_rows(rows: list[dict[str, Value]]) -> list[str]:
    if not rows:
        raise TableError("a table needs at least one row")
    keys = list(rows[0])
    for k, row in enumerate(rows):
        if list(row) != keys:
            raise TableError(f"row {k} has keys {list(row)}, expected {keys}")
    for key in keys:
        lengths = {len(row[key]) if _is_list(row[key]) else -1 for row in rows}
        if len(lengths) > 1:
            raise TableError(f"column {key!r} mixes scalars and lists or lists of different lengths")
    return keys


def flatten(rows: list[dict[str, Value]]) -> tuple[list[str], list[list[Value]]]:
    """Header and cells with list values spread over ``key (fighter i)`` columns."""
    keys = _check_rows(rows)
    header: list[str] = []
    for key in keys:
        value = rows[0][key]
        header += [f"{key} (fighter {i})" for i in range(len(value))] if _is_list(value) else [key]
    cells = [[v for key in keys for v in (row[key] if _is_list(row[key]) else [row[key]])] for row in rows]
    return header, cells


def format_cell(value: Value, digits: int = 2) -> str:
    """A cell as text: floats to ``digits`` decimals (NaN as '–'), None as ''."""
    if value is None:
        return ""
    if isinstance(value, float):
        return "–" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def to_csv(rows: list[dict[str, Value]]) -> str:
    header, cells = flatten(rows)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for row in cells:
        writer.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v) for v in row])
    return out.getvalue()


def to_markdown(rows: list[dict[str, Value]], title: str = "", digits: int = 2) -> str:
    header, cells = flatten(rows)
    numeric = [all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool) for r in cells)
               for i in range(len(header))]
    lines = [f"**{title}**", ""] if title else []
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join("---:" if n else ":---" for n in numeric) + "|")
    for row in cells:
        lines.append("| " + " | ".join(format_cell(v, digits).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines) + "\n"


def to_json(rows: list[dict[str, Value]], title: str = "") -> str:
    _check_rows(rows)

    def clean(v: Value) -> Any:
        if _is_list(v):
            return [clean(x) for x in v]
        return None if isinstance(v, float) and math.isnan(v) else v

    return json.dumps({"title": title, "rows": [{k: clean(v) for k, v in row.items()} for row in rows]}, indent=2) + "\n"


def _label_key(rows: list[dict[str, Value]], label: str | None) -> str:
    if label is not None:
        if label not in rows[0]:
            raise TableError(f"label column {label!r} is not in the rows")
        return label
    return next((k for k, v in rows[0].items() if isinstance(v, str)), next(iter(rows[0])))


def write_bar_chart(path: Path | str, rows: list[dict[str, Value]], chart: str, *, error: str | None = None,
                    label: str | None = None, title: str = "", ylabel: str = "") -> Path:
    """Grouped bars: one group per row (labelled by ``label``), one bar per fighter of ``chart``."""
    _check_rows(rows)
    for key in (chart, error):
        if key is not None and (key not in rows[0] or not _is_list(rows[0][key])):
            raise TableError(f"chart column {key!r} must be a per-fighter list in every row")
    if error is not None and len(rows[0][error]) != len(rows[0][chart]):  # type: ignore[arg-type]
        raise TableError(f"error column {error!r} must have one entry per fighter like {chart!r}")
    label_key = _label_key(rows, label)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n_fighters = len(rows[0][chart])  # type: ignore[arg-type]
    values = np.array([[np.nan if v is None else v for v in row[chart]] for row in rows], dtype=float)  # type: ignore[union-attr]
    errors = (np.array([[0.0 if v is None else v for v in row[error]] for row in rows], dtype=float)  # type: ignore[union-attr]
              if error is not None else None)
    width = 0.8 / n_fighters
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(4.0, 1.4 * len(rows) + 2.0), 3.6))
    for f in range(n_fighters):
        ax.bar(x + (f - (n_fighters - 1) / 2) * width, values[:, f], width, label=f"fighter {f}",
               yerr=None if errors is None else errors[:, f], capsize=3)
    ax.set_xticks(x, [str(row[label_key]) for row in rows], rotation=15 if len(rows) > 4 else 0)
    ax.set_ylabel(ylabel or chart)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return Path(path)


def write_table(
    rows: list[dict[str, Value]],
    out_dir: Path | str,
    stem: str,
    title: str,
    *,
    chart: str | None = None,
    error: str | None = None,
    label: str | None = None,
    ylabel: str = "",
    digits: int = 2,
    document: dict[str, Any] | None = None,
) -> TableFiles:
    """Write ``stem``.csv, .md, .json and (when there is a list column) .png under ``out_dir``, each atomically.

    ``chart`` defaults to the first per-fighter list column; no list column, no chart. ``document``
    is the .json's content where a report has one of its own (the rows under "title" / "rows" otherwise).
    """
    _check_rows(rows)
    out_dir = Path(out_dir)
    if chart is None:
        chart = next((k for k, v in rows[0].items() if _is_list(v) and k != error), None)
    files = TableFiles(out_dir / f"{stem}.csv", out_dir / f"{stem}.md", out_dir / f"{stem}.json",
                       out_dir / f"{stem}.png" if chart is not None else None)
    for path, text in ((files.csv, to_csv(rows)), (files.markdown, to_markdown(rows, title, digits)),
                       (files.json, to_json(rows, title) if document is None
                        else json.dumps(document, indent=2) + "\n")):
        with atomic_path(path) as tmp:
            tmp.write_text(text)
    if files.png is not None and chart is not None:
        write_bar_chart(files.png, rows, chart, error=error, label=label, title=title, ylabel=ylabel)
    return files


def to_rich(rows: list[dict[str, Value]], title: str = "", digits: int = 2) -> Any:
    """A rich Table of the rows (list values spread over fighter columns), for printing."""
    from rich.table import Table

    header, cells = flatten(rows)
    table = Table(title=title)
    for k, name in enumerate(header):
        numeric = all(isinstance(r[k], (int, float)) and not isinstance(r[k], bool) for r in cells)
        table.add_column(name, justify="right" if numeric else "left")
    for row in cells:
        table.add_row(*(format_cell(v, digits) for v in row))
    return table
