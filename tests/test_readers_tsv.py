"""QTM TSV reader: the real exports, the format's optional parts, and bad inputs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from maaip.data.capture import CaptureError
from maaip.data.ingest import ingest_take
from maaip.data.manifest import TakeSpec
from maaip.data.readers import read_capture, read_tsv
from timeouts import deadline



ANIMATION_44 = (
    "HeadL HeadTop HeadR HeadFront "
    "LShoulderTop LShoulderBack LArm LElbowOut LWristOut LWristIn LHandOut LHandIn "
    "RShoulderTop RShoulderBack RArm RElbowOut RWristOut RWristIn RHandOut RHandIn "
    "Chest SpineTop BackL BackR WaistLFront WaistLBack WaistRBack WaistRFront "
    "LThigh LKneeOut LShin LAnkleOut LHeelBack LForefootOut LToeTip LForefootIn "
    "RThigh RKneeOut RShin RAnkleOut RHeelBack RForefootOut RToeTip RForefootIn"
).split()


@pytest.mark.shared
def test_every_real_tsv_reads(shared_data: Path) -> None:
    files = sorted(p for p in (shared_data / "tsv").rglob("*") if p.suffix.lower() == ".tsv")
    assert files
    for path in files:
        capture = read_capture(path)
        assert capture.format == "tsv" and capture.n_frames > 0 and capture.rate > 0
        assert capture.valid.any()
        assert np.nanmax(np.abs(capture.positions)) < 20.0  # metres
        assert np.isnan(capture.positions[~capture.valid]).all()


@pytest.mark.shared
def test_qtm_animation_export(shared_data: Path) -> None:
    path = shared_data / "tsv" / "qtm_animation_markerset_44.tsv"
    capture = read_tsv(path)
    assert sorted(capture.labels) == sorted(ANIMATION_44) and len(capture.labels) == 44
    assert capture.rate == 200.0
    # NO_OF_FRAMES says 15756; the file was trimmed: the rows win, and the note says so.
    text = path.read_text()
    n_rows = sum(1 for line in text.splitlines() if line[:1].isdigit())
    assert capture.n_frames == n_rows < 15756
    assert capture.metadata["frames_declared"] == 15756
    assert any("15756" in note for note in capture.metadata["notes"])
    # Zero triplets are gaps: RWristIn frames 1-4.
    rwristin = capture.labels.index("RWristIn")
    assert not capture.valid[:4, rwristin].any() and capture.valid[4:, rwristin].all()
    assert capture.valid[:, capture.labels.index("HeadL")].all()
    # Millimetres -> metres; the first HeadL sample is (-362.231, 146.565, 1193.163) mm.
    np.testing.assert_allclose(capture.positions[0, capture.labels.index("HeadL")],
                               [-0.362231, 0.146565, 1.193163])
    # Frame and Time columns: timestamps from the Time column.
    np.testing.assert_allclose(capture.timestamps, np.arange(capture.n_frames) * 0.005, atol=1e-9)
    assert capture.first_frame == 1
    assert capture.metadata["trajectory_types"]["HeadL"] == "Measured"


def _write(tmp_path: Path, name: str, text: str, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


MINIMAL_HEADER = "NO_OF_FRAMES\t3\nNO_OF_MARKERS\t2\nFREQUENCY\t100\nMARKER_NAMES\tA\tB\n"
ROWS = [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [1.5, 2.5, 3.5, 4.5, 5.5, 6.5], [2.0, 3.0, 4.0, 5.0, 6.0, 7.0]]


def _rows(lead: bool = False, trailing_tab: bool = False) -> str:
    out = []
    for i, row in enumerate(ROWS):
        fields = ([str(i + 1), f"{i * 0.01:.5f}"] if lead else []) + [f"{v:.3f}" for v in row]
        out.append("\t".join(fields) + ("\t" if trailing_tab else ""))
    return "\n".join(out) + "\n"


def _expected() -> np.ndarray:
    return np.array(ROWS).reshape(3, 2, 3) / 1000.0


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
@pytest.mark.parametrize("lead", [False, True])
@pytest.mark.parametrize("trailing_tab", [False, True])
@pytest.mark.parametrize("column_row", [False, True])
def test_optional_parts(tmp_path: Path, newline: str, lead: bool, trailing_tab: bool, column_row: bool) -> None:
    columns = ""
    if column_row:
        columns = "\t".join((["Frame", "Time"] if lead else []) + ["A X", "A Y", "A Z", "B X", "B Y", "B Z"])
        columns += "\t\n" if trailing_tab else "\n"
    path = _write(tmp_path, "t.tsv", MINIMAL_HEADER + columns + _rows(lead, trailing_tab), newline)
    capture = read_tsv(path)
    assert capture.labels == ["A", "B"] and capture.rate == 100.0
    np.testing.assert_allclose(capture.positions, _expected())
    assert capture.metadata["columns"] == (["frame", "time"] if lead else [])


def test_tolerant_header_and_events(tmp_path: Path) -> None:
    # No FILE_VERSION, unknown keys, EVENT lines (name, frame, time), NO_OF_FRAMES disagreeing.
    header = ("NO_OF_FRAMES\t99\nNO_OF_CAMERAS\t8\nNO_OF_MARKERS\t2\nFREQUENCY\t100\n"
              "SOME_FUTURE_KEY\tx\ty\nEVENT\tPunch\t2\t0.010\nEVENT\tStart\t1\t0.000\n"
              "DATA_INCLUDED\t3D\nMARKER_NAMES\tA\tB\t\n")
    capture = read_tsv(_write(tmp_path, "h.tsv", header + _rows(lead=True)))
    assert capture.n_frames == 3
    assert capture.events == [("Start", 0.0), ("Punch", pytest.approx(0.01))]
    assert capture.metadata["header"]["SOME_FUTURE_KEY"] == ["x", "y"]
    assert capture.metadata["cameras"] == 8
    assert any("99" in note for note in capture.metadata["notes"])


def test_only_a_time_column_and_rate_from_it(tmp_path: Path) -> None:
    rows = "".join(f"{i / 50:.4f}\t" + "\t".join(f"{v:.3f}" for v in row) + "\n" for i, row in enumerate(ROWS))
    header = "NO_OF_MARKERS\t2\nMARKER_NAMES\tA\tB\n"  # no FREQUENCY: estimated from Time
    capture = read_tsv(_write(tmp_path, "time.tsv", header + rows))
    assert capture.metadata["columns"] == ["time"]
    assert capture.rate == pytest.approx(50.0)
    np.testing.assert_allclose(capture.positions, _expected())
    with pytest.raises(CaptureError, match="FREQUENCY"):
        read_tsv(_write(tmp_path, "norate.tsv", header + _rows()))
    assert read_tsv(tmp_path / "norate.tsv", rate=120.0).rate == 120.0


def test_gaps_zero_triplets_and_null_strings(tmp_path: Path) -> None:
    text = MINIMAL_HEADER + "1\t2\t3\t0\t0\t0\nNULL\tNULL\tNULL\t4\t5\t6\n0\t0\t7\t1\t1\t1\n"
    capture = read_tsv(_write(tmp_path, "gaps.tsv", text))
    np.testing.assert_array_equal(capture.valid, [[True, False], [False, True], [True, True]])
    assert capture.positions[2, 0, 2] == pytest.approx(0.007)  # a partial zero is data
    custom = read_tsv(_write(tmp_path, "dash.tsv", text.replace("NULL", "-")), null_string="-")
    np.testing.assert_array_equal(custom.valid, capture.valid)
    with pytest.raises(CaptureError, match="not a number"):
        read_tsv(tmp_path / "dash.tsv")  # "-" is not the default null string


def test_a_marker_named_twice_in_parts_is_one_trajectory(tmp_path: Path) -> None:
    """QTM's TSV export too can name two columns alike: parts of one marker (never both seen)
    become one, A and its part 'A_2' no longer read as two markers."""
    header = "NO_OF_FRAMES\t3\nNO_OF_MARKERS\t2\nFREQUENCY\t100\nMARKER_NAMES\tA\tA\n"
    text = header + "1\t2\t3\t0\t0\t0\n1.5\t2.5\t3.5\t0\t0\t0\n0\t0\t0\t2\t3\t4\n"
    capture = read_tsv(_write(tmp_path, "parts.tsv", text))
    assert capture.labels == ["A"] and capture.metadata["joined_labels"] == {"A": 2}
    np.testing.assert_allclose(capture.positions[:, 0], [[0.001, 0.002, 0.003], [0.0015, 0.0025, 0.0035],
                                                         [0.002, 0.003, 0.004]])


def test_empty_null_string_keeps_trailing_gaps(tmp_path: Path) -> None:
    text = MINIMAL_HEADER + "1\t2\t3\t\t\t\n1\t2\t3\t4\t5\t6\t\n\t\t\t4\t5\t6\n"
    capture = read_tsv(_write(tmp_path, "empty_null.tsv", text), null_string="")
    np.testing.assert_array_equal(capture.valid, [[True, False], [True, True], [False, True]])


def test_units_and_up_axis_overrides(tmp_path: Path) -> None:
    path = _write(tmp_path, "u.tsv", MINIMAL_HEADER + _rows())
    metres = read_tsv(path, units="m")
    np.testing.assert_allclose(metres.positions, _expected() * 1000.0)
    y_up = read_tsv(path, up_axis="y")
    expected = _expected()
    np.testing.assert_allclose(y_up.positions, np.stack([expected[..., 0], -expected[..., 2], expected[..., 1]], -1))


@pytest.mark.parametrize("text, match", [
    ("", "no MARKER_NAMES"),
    (MINIMAL_HEADER, "no data rows"),
    (MINIMAL_HEADER + "1\t2\t3\t4\t5\n", "fields"),
    (MINIMAL_HEADER + "1\t2\t3\t4\t5\t6\n1\t2\t3\n", "line 6"),
    (MINIMAL_HEADER + "1\t2\t3\t4\tfive\t6\n", "not a number"),
    ("NO_OF_FRAMES\t1\nMARKER_NAMES\tA\nFREQUENCY\tfast\n1\t2\t3\n", "FREQUENCY"),
])
def test_malformed_is_a_clean_error(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, "bad.tsv", text)
    with pytest.raises(CaptureError, match=match) as info:
        read_tsv(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def _timed(times: list[float], header: str = MINIMAL_HEADER) -> str:
    """A TSV with Frame and Time columns at ``times``; markers A and B move smoothly (mm)."""
    rows = [f"{k + 1}\t{t:.5f}\t" + "\t".join(f"{100 + 10 * t + c:.3f}" for c in range(6))
            for k, t in enumerate(times)]
    return header + "\n".join(rows) + "\n"


@pytest.mark.parametrize("times, line, problem", [
    ([0.0, 0.01, 0.02, 0.005, 0.03], 8, "Time 0.005 s is not after the row before's 0.02 s"),  # steps back
    ([0.0, 0.01, 0.01, 0.02], 7, "Time 0.01 s is not after the row before's 0.01 s"),  # a row twice
])
def test_time_that_does_not_increase_names_the_line(tmp_path: Path, times: list[float], line: int,
                                                    problem: str) -> None:
    # It was trusted: resampling ran over a take that went back in time.
    path = _write(tmp_path, "back.tsv", _timed(times))
    with pytest.raises(CaptureError) as info:
        read_tsv(path)
    assert str(info.value) == f"{path}: line {line}: {problem} (the Time column must increase)"
    assert read_tsv(path, rate=100.0).n_frames == len(times)  # a rate given: the Time column is not used


def test_a_forward_jump_in_time_is_a_gap_not_invented_motion(tmp_path: Path) -> None:
    # 100 Hz: 0.05 s after 0.02 s skips 4 frames; they come back as NaN frames at their times.
    capture = read_tsv(_write(tmp_path, "jump.tsv", _timed([0.0, 0.01, 0.02, 0.07, 0.08, 0.09])))
    assert capture.n_frames == 10 and capture.metadata["frames_read"] == 6
    np.testing.assert_allclose(capture.timestamps, np.arange(10) * 0.01, atol=1e-12)
    np.testing.assert_array_equal(capture.valid.any(axis=1), [True] * 3 + [False] * 4 + [True] * 3)
    np.testing.assert_allclose(capture.positions[3 + 4, 0], [0.1007, 0.1017, 0.1027])
    assert ("the Time column skips 4 frames in 1 jump (at line 8: Time 0.02 -> 0.07 s): kept as gaps, which "
            "cleaning fills or cuts") in capture.metadata["notes"]
    # A late frame (2.4 periods) is no jump.
    assert read_tsv(_write(tmp_path, "late.tsv", _timed([0.0, 0.01, 0.034, 0.044]))).n_frames == 4


def test_a_jump_is_cut_by_cleaning_at_ingest(tmp_path: Path) -> None:
    # 2.5 s at 100 Hz, 100 frames (1 s) missing after 1.24 s: two clips, not one across 1 s of invented motion.
    times = [k / 100 for k in range(125)] + [2.25 + k / 100 for k in range(125)]
    path = _write(tmp_path, "take.tsv", _timed(times))
    done = ingest_take(TakeSpec(name="take", files=(path,), format="tsv"))
    assert done.summary.clips == 2 and done.summary.removed["long_gap"] == 100
    assert [round(c.t0, 2) for c in done.take.actors["actor"].clips] == [0.0, 2.25]


def test_broken_time_columns_and_slow_rates_are_clean_errors(tmp_path: Path) -> None:
    cases = [
        # 3 s missing from 0.04 s of rows: a broken Time column, not a few dropped frames
        (_timed([0.0, 0.01, 0.02, 0.03, 3.0]), "line 9: Time 0.03 -> 3 s: the Time column skips 296 frames in "
                                                "1 jump, over 10 times the 5 rows it holds"),
        (_timed([0.0, 0.005, 0.01]), "the Time column steps 0.005 s a row (200 Hz) but FREQUENCY says 100 Hz"),
        (_timed([0.0, 0.005], MINIMAL_HEADER.replace("FREQUENCY\t100", "FREQUENCY\t0.005")),
         "FREQUENCY 0.005 is below 1 Hz; it is frames per second, and 0.005 looks like a frame time "
         "(1/0.005 = 200 Hz)"),
        (_timed([0.0, 5.0, 10.0], "NO_OF_MARKERS\t2\nMARKER_NAMES\tA\tB\n"),  # milliseconds, no FREQUENCY
         "the Time column steps 5 s a row, below 1 frame per second"),
    ]
    for text, problem in cases:
        path = _write(tmp_path, "bad.tsv", text)
        with pytest.raises(CaptureError) as info:
            read_tsv(path)
        message = str(info.value)
        assert message.startswith(f"{path}: {problem}") and "\n" not in message, message


def test_garbage_bytes(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    for i in range(4):
        path = tmp_path / f"garbage{i}.tsv"
        path.write_bytes(rng.integers(0, 256, 5000 * (i + 1), dtype=np.uint8).tobytes())
        started = time.monotonic()
        with deadline(5), pytest.raises(CaptureError) as info:
            read_capture(path)
        assert time.monotonic() - started < 5
        assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


@pytest.mark.shared
def test_truncated_real_tsv_at_many_offsets(tmp_path: Path, shared_data: Path) -> None:
    source_path = shared_data / "tsv" / "qtm_animation_markerset_44.tsv"
    source = source_path.read_bytes()
    full = read_tsv(source_path)
    path = tmp_path / "truncated.tsv"
    errors = 0
    offsets = sorted(set(np.linspace(0, len(source) - 1, 80).astype(int).tolist()))
    for offset in offsets:
        path.write_bytes(source[:offset])
        started = time.monotonic()
        try:
            with deadline(5):
                capture = read_tsv(path)
        except CaptureError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)
            errors += 1
        else:
            # A cut at a line end (or inside a row's last number) leaves whole rows: a prefix of the
            # full capture, except possibly that last number.
            n = capture.n_frames
            assert 0 < n <= full.n_frames
            np.testing.assert_array_equal(capture.positions[:n - 1], full.positions[:n - 1])
            np.testing.assert_array_equal(capture.positions[n - 1].ravel()[:-1], full.positions[n - 1].ravel()[:-1])
        assert time.monotonic() - started < 5
    assert errors >= len(offsets) * 0.8  # most cuts fall inside a row


@pytest.mark.shared
def test_fast_and_checking_parsers_agree(shared_data: Path) -> None:
    from maaip.data.readers import tsv

    text = (shared_data / "tsv" / "qtm_animation_markerset_44.tsv").read_text()
    body = text[text.index("\n1\t") + 1:]
    width = 2 + 3 * 44
    fast = tsv._fast_table(body, width, "NULL")
    slow = tsv._slow_table(body, 1, width, ["frame", "time"], 44, "NULL", "x.tsv")
    assert fast is not None and fast.shape == (50, width)
    np.testing.assert_array_equal(fast, slow)
    # With null strings and CRLF too.
    crlf = body.replace("\n", "\r\n").replace("-362.231", "NULL")
    fast = tsv._fast_table(crlf, width, "NULL")
    slow = tsv._slow_table(crlf, 1, width, ["frame", "time"], 44, "NULL", "x.tsv")
    assert fast is not None and np.isnan(fast[0, 2])
    np.testing.assert_array_equal(fast, slow)
    # Rows of another width are left to the checking parser (which names the line).
    assert tsv._fast_table(body.replace("\t0.00500\t", "\t"), width, "NULL") is None
