"""Result tables: CSV, Markdown, JSON and a PNG bar chart from the same rows."""

from __future__ import annotations

import csv
import json
import math

import pytest

from maaip.eval.tables import TableError, flatten, to_markdown, write_table

ROWS = [
    {"run": "imitation", "control": "none", "received": [120.5, 98.25], "received_std": [10.0, 8.0], "episodes": 32},
    {"run": "damage-max", "control": "max", "received": [410.0, 380.0], "received_std": [30.0, float("nan")], "episodes": 32},
]


def test_four_files_say_the_same_thing(tmp_path) -> None:
    files = write_table(ROWS, tmp_path / "out", "damage", "Mean damage received (N)", error="received_std")
    assert [p.name for p in files.paths()] == ["damage.csv", "damage.md", "damage.json", "damage.png"]
    with files.csv.open() as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0]) == ["run", "control", "received (fighter 0)", "received (fighter 1)",
                              "received_std (fighter 0)", "received_std (fighter 1)", "episodes"]
    assert float(table[1]["received (fighter 1)"]) == 380.0 and table[0]["episodes"] == "32"
    markdown = files.markdown.read_text().splitlines()
    assert markdown[0] == "**Mean damage received (N)**"
    assert markdown[2].startswith("| run | control | received (fighter 0)")
    assert markdown[3] == "|:---|:---|---:|---:|---:|---:|---:|"
    assert markdown[4] == "| imitation | none | 120.50 | 98.25 | 10.00 | 8.00 | 32 |"
    assert "| – |" in markdown[5]  # NaN
    payload = json.loads(files.json.read_text())
    assert payload["title"] == "Mean damage received (N)"
    assert payload["rows"][1]["received"] == [410.0, 380.0] and payload["rows"][1]["received_std"][1] is None

    import imageio.v3 as iio

    image = iio.imread(files.png)
    assert image.ndim == 3 and image.std() > 5
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_rows_without_lists_have_no_chart(tmp_path) -> None:
    files = write_table([{"run": "a", "score": 1.0}], tmp_path, "t", "T")
    assert files.png is None and not (tmp_path / "t.png").exists()
    assert flatten([{"run": "a", "score": 1.0}]) == (["run", "score"], [["a", 1.0]])


def test_inconsistent_rows_are_refused(tmp_path) -> None:
    with pytest.raises(TableError, match="keys"):
        write_table([{"a": 1}, {"b": 2}], tmp_path, "t", "T")
    with pytest.raises(TableError, match="mixes"):
        to_markdown([{"a": [1.0, 2.0]}, {"a": 3.0}])
    with pytest.raises(TableError, match="at least one row"):
        write_table([], tmp_path, "t", "T")
    assert list(tmp_path.iterdir()) == []
    assert math.isnan(ROWS[1]["received_std"][1])  # inputs untouched
