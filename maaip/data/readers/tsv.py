"""Qualisys QTM 3D TSV reader (our own parser).

Layout: ``KEY<TAB>value...`` header lines (NO_OF_FRAMES, FREQUENCY, MARKER_NAMES, EVENT... ;
unknown keys are kept in metadata), then an optional column-name row (``Frame Time X1 Y1 Z1``
or ``Name X  Name Y ...``), then one row per frame: optional Frame and Time columns followed by
X Y Z per marker, in millimetres unless ``units`` says otherwise. Missing samples are zero
triplets or the ``null_string`` token (both become NaN). Line ends may be LF or CRLF; trailing
tabs are ignored. When NO_OF_FRAMES disagrees with the rows, the rows win (noted in metadata).
QTM's global frame is z-up; ``up_axis`` rotates other setups to z-up.
"""

from __future__ import annotations

import io
import os
import re
import warnings
from typing import Any

import numpy as np

from maaip.data.capture import Capture, CaptureError, NotMarkerData
from maaip.data.readers import (
    MIN_CAPTURE_RATE,
    RATE_HINT,
    UNIT_SCALES,
    join_label_fragments,
    normalize_units,
    normalize_up_axis,
    rotate_points,
    unique_labels,
    up_rotation,
    wrap_errors,
)
from maaip.errors import counted

_KEY = re.compile(r"[A-Z][A-Z0-9_]*")
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _fields(line: str) -> list[str]:
    """Tab-separated fields, stripped, without the empty ones a trailing tab leaves."""
    fields = [f.strip() for f in line.rstrip("\r\n").split("\t")]
    while fields and fields[-1] == "":
        fields.pop()
    return fields


def _is_data(first: str, null_string: str) -> bool:
    return bool(_NUMBER.fullmatch(first)) or first == null_string or first.lower() == "nan"


def _decode(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # QTM on Windows may write marker names in cp1252


def _number(text: str, what: str, source: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise CaptureError(f"{source}: {what} is not a number: {text!r}") from None


def _lead_columns(columns: list[str] | None, first_row: list[str], n_markers: int,
                  source: str) -> list[str]:
    """Names of the non-coordinate columns in front of the XYZ triplets (Frame, Time).

    From the column-name row when there is one, else from the first data row's field count
    (allowing one trailing empty field: a trailing tab).
    """
    if columns is not None:
        n_lead = len(columns) - 3 * n_markers
        if 0 <= n_lead <= 2:
            return [c.strip().lower() for c in columns[:n_lead]]
    counts = [len(first_row) - 3 * n_markers]
    if first_row and first_row[-1].strip() == "":
        counts.insert(0, counts[0] - 1)  # a trailing tab first; else an empty null string
    for n_lead in counts:
        if n_lead == 0:
            return []
        if n_lead == 2:
            return ["frame", "time"]
        if n_lead == 1:
            # One leading column: an integer count is a frame number, anything else a time.
            return ["frame"] if re.fullmatch(r"\d+", first_row[0].strip()) else ["time"]
    raise CaptureError(f"{source}: first data row has {len(first_row)} fields, expected {3 * n_markers} "
                       f"(3 x {n_markers} markers), optionally plus Frame and Time columns")


def _fit_row(fields: list[str], width: int) -> list[str] | None:
    """The row cut to ``width`` fields when only empty fields (trailing tabs) are extra, else None."""
    if len(fields) == width:
        return fields
    if len(fields) > width and all(f.strip() == "" for f in fields[width:]):
        return fields[:width]
    return None


def read_tsv(
    path: str | os.PathLike[str],
    *,
    up_axis: str | None = None,
    units: str | None = None,
    rate: float | None = None,
    null_string: str = "NULL",
) -> Capture:
    """Read a QTM 3D TSV export into a z-up, metre Capture.

    Args:
        path: the .tsv file.
        up_axis: the file's vertical axis (QTM's default is z).
        units: the file's length unit (QTM TSV is mm unless told otherwise).
        rate: sample rate in Hz, overriding FREQUENCY.
        null_string: the token QTM writes for a missing coordinate.

    Raises:
        CaptureError: missing header keys, unreadable numbers, or a row with the wrong number of fields.
    """
    source = str(path)
    with wrap_errors(source, "QTM TSV"):
        with open(source, "rb") as handle:
            text = _decode(handle.read())
        return _parse(text, source, up_axis, units, rate, null_string)


def _fast_table(body: str, width: int, null_string: str) -> np.ndarray | None:
    """The data rows parsed by numpy's C reader, or None when the slow, checking path must decide.

    Handles LF/CRLF, one trailing tab per row and a non-empty null string; anything unusual (empty
    fields, rows of another width, stray text) returns None.
    """
    text = body.replace("\r", "")
    text = text.replace("\t\n", "\n")
    if text.endswith("\t"):
        text = text[:-1]
    if null_string and null_string in text:
        text = re.sub(rf"(?<![^\t\n]){re.escape(null_string)}(?![^\t\n])", "nan", text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data" is handled by the caller
            table = np.loadtxt(io.StringIO(text), delimiter="\t", comments=None, ndmin=2, dtype=np.float64)
    except ValueError:
        return None
    if table.ndim != 2 or table.shape[1] != width or table.shape[0] == 0:
        return None
    return table


def _slow_table(body: str, first_line: int, width: int, lead: list[str], n_markers: int,
                null_string: str, source: str) -> np.ndarray:
    """Row-by-row parse with precise errors (line numbers); also takes empty null strings."""
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for offset, line in enumerate(body.split("\n")):
        if not line.strip():
            continue
        number = first_line + offset
        # Not _fields(): with an empty null string, trailing empty fields are data.
        fitted = _fit_row([f.strip() for f in line.rstrip("\r").split("\t")], width)
        if fitted is None:
            count = len(line.rstrip("\r").split("\t"))
            raise CaptureError(f"{source}: line {number}: {count} fields, expected {width} "
                               f"({len(lead)} leading + 3 x {n_markers} markers)")
        rows.append(fitted)
        row_lines.append(number)
    missing = {null_string, "", "nan", "NaN"}
    cleaned = [["nan" if f in missing else f for f in fields] for fields in rows]
    try:
        return np.array(cleaned, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        for fields, number in zip(cleaned, row_lines):
            for field in fields:
                try:
                    float(field)
                except ValueError:
                    raise CaptureError(f"{source}: line {number}: not a number: {field!r}") from None
        raise


#: A Time step longer than this many frame periods skips frames (QTM writes every frame).
_MAX_STEP_PERIODS = 2.5
#: Most frames the Time column may skip in all, as a multiple of the rows (each becomes a NaN frame).
_MAX_SKIPPED_SHARE = 10


def _row_line(body: str, first_line: int, row: int) -> int:
    """The file line of data row ``row`` (0-based; blank lines are no rows, as in both table parsers)."""
    for offset, line in enumerate(body.split("\n")):
        if line.strip():
            if row == 0:
                return first_line + offset
            row -= 1
    return first_line


def _timeline(times: np.ndarray, positions: np.ndarray, rate: float, from_header: bool, body: str,
              first_line: int, source: str, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Positions and timestamps from the Time column; the frames a forward jump skips come back as
    gaps (NaN), so cleaning fills or cuts them as any gap instead of resampling inventing motion."""
    step = np.diff(times)
    back = np.flatnonzero(~(step > 0))
    if back.size:  # a row before its predecessor: frames out of order or two files pasted together
        k = int(back[0]) + 1
        raise CaptureError(f"{source}: line {_row_line(body, first_line, k)}: Time {times[k]:g} s is not after the "
                           f"row before's {times[k - 1]:g} s (the Time column must increase)")
    period = 1.0 / rate
    if from_header and len(step) and abs(float(np.median(step)) / period - 1.0) > 0.1:
        median = float(np.median(step))  # else every row would look like a jump, or none would
        raise CaptureError(f"{source}: the Time column steps {median:g} s a row ({1.0 / median:.6g} Hz) but "
                           f"FREQUENCY says {rate:g} Hz; give {RATE_HINT}")
    jumps = np.flatnonzero(step > _MAX_STEP_PERIODS * period)
    if not jumps.size:
        return positions, times - times[0]
    missing = np.rint(step[jumps] * rate).astype(np.int64) - 1  # >= 2: a jump is > 2.5 periods
    first = int(jumps[0]) + 1
    where = f"line {_row_line(body, first_line, first)}: Time {times[first - 1]:g} -> {times[first]:g} s"
    if missing.sum() > _MAX_SKIPPED_SHARE * len(times):  # a broken Time column, not dropped frames (and memory)
        raise CaptureError(f"{source}: {where}: the Time column skips {int(missing.sum())} frames in "
                           f"{counted(len(jumps), 'jump')}, over {_MAX_SKIPPED_SHARE} times the {len(times)} rows "
                           "it holds")
    counts = np.ones(len(times), dtype=np.int64)
    counts[jumps] += missing
    index = np.cumsum(counts) - counts  # each row's frame on the filled timeline
    filled = np.full((int(index[-1]) + 1,) + positions.shape[1:], np.nan)
    filled[index] = positions
    notes.append(f"the Time column skips {counted(int(missing.sum()), 'frame')} in {counted(len(jumps), 'jump')} "
                 f"({'first ' if len(jumps) > 1 else ''}at {where}): kept as gaps, which cleaning fills or cuts")
    return filled, np.interp(np.arange(len(filled)), index, times - times[0])


#: DATA_INCLUDED values of QTM's other TSV exports, and what they hold.
_COMPANION_DATA = {"6D": "6DOF rigid-body", "ANALOG": "analog", "FORCE": "force-plate", "SKELETON": "skeleton",
                   "EYE TRACKER": "eye-tracker", "GAZE VECTOR": "gaze-vector"}
#: Header keys that only those exports have (when DATA_INCLUDED is absent).
_COMPANION_KEYS = {"NO_OF_BODIES": "6DOF rigid-body", "BODY_NAMES": "6DOF rigid-body", "NO_OF_CHANNELS": "analog",
                   "CHANNEL_NAMES": "analog", "TOTAL_NO_OF_SAMPLES": "analog", "FORCE_PLATE_TYPE": "force-plate",
                   "NO_OF_SKELETONS": "skeleton"}


def _companion_kind(header: dict[str, list[str]]) -> str | None:
    """What a QTM TSV that is not a 3D export holds ("6DOF rigid-body", "analog"...), else None."""
    included = " ".join(header.get("DATA_INCLUDED", [])).strip().upper()
    if included and included != "3D":
        return _COMPANION_DATA.get(included, f"DATA_INCLUDED {included}")
    if not included and "MARKER_NAMES" not in header:
        return next((kind for key, kind in _COMPANION_KEYS.items() if key in header), None)
    return None


def _parse(text: str, source: str, up_axis: str | None, units: str | None, rate: float | None,
           null_string: str) -> Capture:
    header: dict[str, list[str]] = {}
    event_lines: list[tuple[int, list[str]]] = []
    columns: list[str] | None = None
    # Header lines one by one up to the first data row (the body is left as one string: a long
    # take has hundreds of thousands of rows).
    position, number, data_offset, data_line = 0, 0, len(text), 0
    while position < len(text):
        end = text.find("\n", position)
        end = len(text) if end < 0 else end
        number += 1
        fields = _fields(text[position:end])
        if fields:
            key = fields[0]
            if _is_data(key, null_string):
                data_offset, data_line = position, number
                break
            if _KEY.fullmatch(key) and key not in ("FRAME", "TIME"):
                if key == "EVENT":
                    event_lines.append((number, fields[1:]))
                else:
                    header[key] = fields[1:]
            else:
                columns = fields  # the column-name row (Frame, Time, "HeadL X"...)
        position = end + 1

    companion = _companion_kind(header)
    if companion is not None:
        raise NotMarkerData(f"{source}: a QTM {companion} export, not 3D marker trajectories (QTM writes it "
                            "beside the 3D .tsv of a take)")
    names = header.get("MARKER_NAMES")
    if not names:
        if columns is None:
            raise CaptureError(f"{source}: no MARKER_NAMES line and no column-name row")
        names = [c[:-2] for c in columns if c.endswith(" X")]
        if not names:
            raise CaptureError(f"{source}: no MARKER_NAMES line, and the column row names no 'X' columns")
    included = " ".join(header.get("DATA_INCLUDED", ["3D"])).upper()
    notes: list[str] = []
    n_markers = len(names)
    declared_markers = header.get("NO_OF_MARKERS")
    if declared_markers and declared_markers[0] != str(n_markers):
        notes.append(f"NO_OF_MARKERS says {declared_markers[0]}, MARKER_NAMES lists {n_markers}")

    body = text[data_offset:]
    if not body.strip():
        raise CaptureError(f"{source}: no data rows")
    first_row = body.split("\n", 1)[0].rstrip("\r")
    lead = _lead_columns(columns, [f.strip() for f in first_row.split("\t")], n_markers, source)
    width = len(lead) + 3 * n_markers
    table = _fast_table(body, width, null_string)
    if table is None:
        table = _slow_table(body, data_line, width, lead, n_markers, null_string, source)
    n_rows = table.shape[0]

    frame_col = table[:, lead.index("frame")] if "frame" in lead else None
    time_col = table[:, lead.index("time")] if "time" in lead else None
    xyz = table[:, len(lead):].reshape(n_rows, n_markers, 3)
    xyz[(xyz == 0.0).all(axis=2)] = np.nan  # QTM writes gaps as 0 0 0

    unit = normalize_units(units if units is not None else "mm", source)
    positions = xyz * UNIT_SCALES[unit]
    up = normalize_up_axis(up_axis, source) if up_axis is not None else "z"
    positions = rotate_points(positions, up_rotation(up))

    file_rate = float(_number(header["FREQUENCY"][0], "FREQUENCY", source)) if header.get("FREQUENCY") else None
    if rate is not None:
        used_rate = float(rate)
    elif file_rate is not None:
        used_rate = file_rate
    elif time_col is not None and len(time_col) > 1:
        used_rate = 1.0 / float(np.median(np.diff(time_col)))
        notes.append("no FREQUENCY: rate estimated from the Time column")
    else:
        raise CaptureError(f"{source}: no FREQUENCY in the header; give {RATE_HINT}")
    if not (np.isfinite(used_rate) and used_rate > 0):
        raise CaptureError(f"{source}: unusable sample rate {used_rate!r}; give {RATE_HINT}")
    if rate is None and used_rate < MIN_CAPTURE_RATE:
        if file_rate is not None:
            raise CaptureError(f"{source}: FREQUENCY {header['FREQUENCY'][0]} is below {MIN_CAPTURE_RATE:g} Hz; it is "
                               f"frames per second, and {file_rate:g} looks like a frame time (1/{file_rate:g} = "
                               f"{1.0 / file_rate:.6g} Hz); give {RATE_HINT}")
        raise CaptureError(f"{source}: the Time column steps {1.0 / used_rate:g} s a row, below "
                           f"{MIN_CAPTURE_RATE:g} frame per second (is it in seconds?); give {RATE_HINT}")

    first_frame = int(frame_col[0]) if frame_col is not None and np.isfinite(frame_col[0]) else 1
    timestamps = None
    if rate is None and time_col is not None and np.isfinite(time_col).all():
        positions, timestamps = _timeline(time_col, positions, used_rate, file_rate is not None, body, data_line,
                                          source, notes)

    events: list[tuple[str, float]] = []
    for number, fields in event_lines:
        # EVENT<TAB>name<TAB>frame<TAB>time; the frame number is exact, the time is a fallback.
        if len(fields) < 2:
            raise CaptureError(f"{source}: line {number}: EVENT needs a name and a frame number")
        if _NUMBER.fullmatch(fields[1]):
            seconds = (float(fields[1]) - first_frame) / used_rate
        elif len(fields) >= 3:
            start = float(time_col[0]) if time_col is not None else 0.0
            seconds = _number(fields[2], f"line {number}: EVENT time", source) - start
        else:
            raise CaptureError(f"{source}: line {number}: EVENT frame is not a number: {fields[1]!r}")
        events.append((fields[0], float(seconds)))
    events.sort(key=lambda item: item[1])

    declared_frames = None
    if header.get("NO_OF_FRAMES"):
        declared_frames = int(_number(header["NO_OF_FRAMES"][0], "NO_OF_FRAMES", source))
        if declared_frames != n_rows:
            notes.append(f"NO_OF_FRAMES says {declared_frames}, the file has {n_rows} data rows (rows used)")

    labels, repeats = unique_labels([n.strip() for n in names])
    types = header.get("TRAJECTORY_TYPES", [])
    metadata: dict[str, Any] = {
        "units": None,
        "units_used": unit,
        "up_axis": up,
        "frequency": file_rate,
        "frames_declared": declared_frames,
        "frames_read": n_rows,
        "cameras": int(header["NO_OF_CAMERAS"][0]) if header.get("NO_OF_CAMERAS", [""])[0].isdigit() else None,
        "description": " ".join(header.get("DESCRIPTION", [])) or None,
        "time_stamp": header.get("TIME_STAMP"),
        "data_included": included or None,
        "trajectory_types": dict(zip(labels, types)) if types else None,
        "columns": lead,
        "header": {k: v for k, v in header.items() if k != "MARKER_NAMES"},
        "notes": notes,
    }
    if repeats:
        metadata["duplicate_labels"] = repeats
    return join_label_fragments(Capture(positions=positions, labels=labels, rate=used_rate, source=source,
                                        format="tsv", first_frame=first_frame, timestamps=timestamps,
                                        events=events, metadata=metadata))
