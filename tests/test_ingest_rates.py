"""Ingest's rates: an output rate (--rate) or capture rate below 1 Hz is refused as the frame time
it usually is, and an output rate far above the capture's is refused before it runs for minutes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from maaip.cli import app
from maaip.data.c3d_writer import write_c3d
from maaip.data.ingest import MAX_UPSAMPLING, IngestConfig, IngestError, ingest, ingest_take
from maaip.data.manifest import ManifestError, TakeSpec
from maaip.data.takes import read_takes

runner = CliRunner()


def _tsv(path: Path, seconds: float = 1.5, rate: float = 100.0) -> Path:
    """Two smoothly moving markers (mm), Frame and Time columns."""
    rows = []
    for k in range(int(seconds * rate)):
        t = k / rate
        rows.append(f"{k + 1}\t{t:.5f}\t" + "\t".join(f"{100 + 50 * np.sin(t) + c:.3f}" for c in range(6)))
    path.write_text(f"NO_OF_MARKERS\t2\nFREQUENCY\t{rate:g}\nMARKER_NAMES\tA\tB\n" + "\n".join(rows) + "\n")
    return path


def _error_line(result) -> str:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


@pytest.mark.parametrize("rate, hint", [
    ("1e-9", "output rate 1e-09 Hz is below 1 Hz; a rate is frames per second"),  # a LinAlgError
    ("0.0083333", "output rate 0.0083333 Hz is below 1 Hz; a rate is frames per second, and 0.0083333 looks like "
                  "a frame time in seconds (1/0.0083333 = 120 Hz)"),
])
def test_cli_refuses_an_output_rate_below_one_hz(tmp_path: Path, rate: str, hint: str) -> None:
    source, out = _tsv(tmp_path / "take.tsv"), tmp_path / "r.h5"
    result = runner.invoke(app, ["ingest", str(source), "-o", str(out), "--rate", rate])
    assert _error_line(result).startswith(f"error: {hint}")
    assert not out.exists()


def test_library_refuses_an_output_rate_below_one_hz(tmp_path: Path) -> None:
    source = _tsv(tmp_path / "take.tsv")
    config = IngestConfig(rate_out=0.5)
    with pytest.raises(IngestError, match="output rate 0.5 Hz is below 1 Hz"):
        ingest([source], tmp_path / "r.h5", config)
    with pytest.raises(IngestError, match="output rate 0.5 Hz is below 1 Hz"):
        ingest_take(TakeSpec(name="take", files=(source,), format="tsv"), config)
    assert not (tmp_path / "r.h5").exists()
    ingest([source], tmp_path / "one.h5", IngestConfig(rate_out=1.0))  # 1 Hz is a rate
    assert read_takes(tmp_path / "one.h5")[0].rate_out == 1.0


def test_an_output_rate_far_above_the_capture_is_refused(tmp_path: Path) -> None:
    # --rate 1e6 on a 200 Hz capture ran for over two minutes.
    source, out = _tsv(tmp_path / "take.tsv"), tmp_path / "r.h5"
    result = runner.invoke(app, ["ingest", str(source), "-o", str(out), "--rate", "1e6"])
    assert result.exit_code == 2
    assert (f"error: {source.as_posix()}: output rate 1e+06 Hz is over 10 times the capture's 100 Hz (interpolated "
            "that far up, the clips would be invented motion); give --rate 1000 or less") in result.stderr
    assert not out.exists()
    result = ingest([source], out, IngestConfig(rate_out=MAX_UPSAMPLING * 100.0))
    assert not result.errors and read_takes(out)[0].rate_out == 1000.0


def test_a_manifest_rate_below_one_hz_writes_nothing(tmp_path: Path) -> None:
    # rate = 1e-9 asked for 65 TiB; a Frame Time typed as the rate wrote a 1 GB file.
    _tsv(tmp_path / "take.tsv")
    (tmp_path / "captures.toml").write_text("[[take]]\nname = 't'\nfiles = ['take.tsv']\nrate = 1e-9\n")
    out = tmp_path / "out" / "r.h5"
    with pytest.raises(ManifestError, match=r"captures.toml: take 't': rate 1e-09 Hz is below 1 Hz"):
        ingest([tmp_path], out)
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out)])
    assert "frames per second" in _error_line(result)
    assert not out.exists()


def test_a_capture_rate_below_one_hz_in_a_c3d_header_is_refused(tmp_path: Path) -> None:
    t = np.arange(20) / 20.0
    positions = np.stack([np.stack([t, t + 0.1 * m, np.ones_like(t)], -1) for m in range(3)], 1)
    path = tmp_path / "slow.c3d"
    write_c3d(path, positions, ["A", "B", "C"], rate=0.5)
    with pytest.raises(IngestError) as info:
        ingest_take(TakeSpec(name="slow", files=(path,), format="c3d"))
    assert str(info.value) == (f"{path.as_posix()}: capture rate 0.5 Hz is below 1 Hz; a rate is frames per second, "
                               "and 0.5 looks like a frame time in seconds (1/0.5 = 2 Hz)")
