"""C3D reader: py-c3d first, ezc3d (in a separate, capped process) as the fallback.

Why two libraries (measured on the files in ``shared/data/c3d``):

* py-c3d 0.6.0 decodes every processor type (Intel, DEC, SGI/MIPS big-endian) and reads residuals
  correctly, but its ``first_frame`` raises TypeError under numpy >= 2.4, it asserts that the
  header and the parameters agree, and it decodes frame by frame in Python. Our subclass
  (``_PyC3DReader``) fixes the frame range, records disagreements instead of asserting (the
  parameters win, unless only the header's frame layout fits the data section), and decodes the
  point block with numpy (checked against py-c3d's own decode by a test).
* ezc3d 1.7.2 is more lenient, but reports residual 0 for every valid point of QTM float files,
  refuses big-endian files, and on a corrupt parameter section it can allocate without bound or
  segfault. It therefore only runs in a subprocess (``_ezc3d_worker.py``) under a memory cap and a
  timeout, when py-c3d failed; a crash there is a CaptureError here, and its residuals are dropped.

Our own structural pre-check (header, parameter section, data section sizes) runs first, so empty,
foreign and truncated files fail fast with a precise message. A file that ends exactly on a frame
boundary (or in zero padding) before its declared frame count is read as far as it goes, with a
note (``Optotrak.c3d`` is such a file); one that ends inside a frame is an error.

Conventions of the result: positions in metres (``POINT:UNITS``; "mm" when absent). A sample is
invalid (NaN position and NaN residual) when its residual word is negative, any coordinate is NaN,
or it is exactly (0, 0, 0). Residuals are the C3D residual byte times ``|POINT:SCALE|`` (the
standard's definition, also for float storage), in metres. Integer storage: a coordinate jumping
by more than 32767 quanta between consecutive valid frames has wrapped around; the samples beyond
the wrap are flagged in ``flags["int_wrap"]`` (kept, not removed: cleaning decides). Labels:
``POINT:LABELS`` then ``LABELS2``, ``LABELS3``...; blank ones become ``point<i>``; points that share a label
are joined into one where they are parts of one marker's trajectory (:func:`join_label_fragments`),
else made unique with ``_2``, ``_3`` suffixes. Event times (EVENT group, else the header's event block) are seconds from
the first sample of the returned capture (C3D event times count from frame 1 of the recording).
``first_frame`` is the header's 1-based frame number. The SUBJECTS group (names, label prefixes) is
kept in ``metadata["subjects"]``. The world is z-up: C3D files are z-up by convention; when
``POINT:Y_SCREEN`` names another axis (x or y) as screen-up, the data are rotated with
:func:`~maaip.data.readers.up_rotation`. The sign of Y_SCREEN is ignored because QTM writes ``-Z``
for data whose +Z is up (Qualisys.c3d); X_SCREEN is recorded but does not change the up axis.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import c3d as pyc3d
import numpy as np

from maaip.data.capture import Capture, CaptureError, NotMarkerData
from maaip.data.readers import (
    RATE_HINT,
    UNIT_SCALES,
    join_label_fragments,
    normalize_units,
    normalize_up_axis,
    one_line,
    rotate_points,
    unique_labels,
    up_rotation,
    wrap_errors,
)
from maaip.errors import counted

_WORKER_SCRIPT = Path(__file__).with_name("_ezc3d_worker.py")
#: Worker wall-clock budget: a fixed start-up allowance plus time proportional to the file size.
WORKER_BASE_TIMEOUT_S = 6.0
WORKER_BYTES_PER_S = 20e6
#: Worker address-space cap: enough for numpy + ezc3d plus generous room per byte of file.
WORKER_BASE_MEMORY = 1 << 30
WORKER_MEMORY_PER_BYTE = 64

_PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}
_INT16_HALF_SPAN = 32767


#: POINT parameters that list a model's outputs stored as points (the C3D standard's groups).
MODELLED_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


@dataclass
class _RawC3D:
    """What either library gives us, still in file units and file axes."""

    xyz: np.ndarray  # (T, M, 3)
    residual: np.ndarray  # (T, M); negative = invalid sample
    labels: list[str]
    rate: float
    first_frame: int
    units: str
    scale: float
    processor: str
    frames_declared: int
    reader: str
    x_screen: str | None = None
    y_screen: str | None = None
    manufacturer: dict[str, str] = field(default_factory=dict)
    subjects: dict[str, list[str]] | None = None
    events: list[tuple[str, float, str]] = field(default_factory=list)  # (label, s from frame 1, context)
    notes: list[str] = field(default_factory=list)
    residuals_reliable: bool = True
    modelled: list[str] = field(default_factory=list)  # labels of POINT:ANGLES, FORCES... (not markers)


class _FallbackError(Exception):
    """The ezc3d worker failed; the message says how."""


# --------------------------------------------------------------------------------------------
# Structural pre-check (our own, 512-byte header + 4 parameter bytes): cheap and library-free,
# so empty, foreign or truncated-before-data files never reach either library.


def _precheck(path: str, size: int) -> int:
    """Validate the C3D skeleton; return the processor code (84 Intel, 85 DEC, 86 MIPS)."""
    if size == 0:
        raise CaptureError(f"{path}: empty file (0 bytes)")
    if size < 512:
        raise CaptureError(f"{path}: not a C3D file: {size} bytes, shorter than the 512-byte header")
    with open(path, "rb") as handle:
        header = handle.read(512)
        if header[1] != 0x50:
            raise CaptureError(f"{path}: not a C3D file (byte 2 is 0x{header[1]:02x}, expected 0x50)")
        param_start = (max(header[0], 1) - 1) * 512
        handle.seek(param_start)
        param_head = handle.read(4)
    if len(param_head) < 4:
        raise CaptureError(f"{path}: truncated C3D: file ends before the parameter section")
    processor = param_head[3]
    if processor not in _PROCESSORS:
        raise CaptureError(f"{path}: corrupt C3D: unknown processor type {processor} (expected 84, 85 or 86)")
    endian = ">" if processor == 86 else "<"
    data_block = struct.unpack(endian + "H", header[16:18])[0]
    param_end = param_start + 512 * param_head[2]
    if size < param_end:
        raise CaptureError(f"{path}: truncated C3D: parameter section incomplete "
                           f"({size} bytes, section ends at {param_end})")
    if data_block == 0 or size < (data_block - 1) * 512:
        raise CaptureError(f"{path}: truncated C3D: file ends before the data section "
                           f"(block {data_block}, {size} bytes)")
    return processor


# --------------------------------------------------------------------------------------------
# py-c3d path


@dataclass(frozen=True)
class _Layout:
    """How one frame of the data section is laid out."""

    points: int  # 3D points per frame
    analog_words: int  # analog samples per frame (all channels)
    is_float: bool
    scale: float  # |POINT:SCALE|, the integer quantum (also the residual unit)

    @property
    def word_bytes(self) -> int:
        return 4 if self.is_float else 2

    @property
    def frame_bytes(self) -> int:
        return (4 * self.points + self.analog_words) * self.word_bytes


class _PyC3DReader(pyc3d.Reader):
    """py-c3d Reader for the header and parameters, with our frame range and a vectorised decode.

    * py-c3d's ``first_frame`` property raises TypeError under numpy >= 2.4 (uint16 overflow) and
      scales the high word of TRIAL:ACTUAL_START_FIELD by 65535 instead of 65536; its
      ``last_frame`` mixes a frame count with frame numbers (it reads 671 frames from a 670-frame
      file whose header starts at 0). Both are overridden (``read_frames`` iterates over them).
    * ``_check_metadata`` asserts that header and parameters agree (point count, scale, rates,
      analog count); real files disagree, so we record the disagreements instead and pick the
      frame layout that fits the data section (parameters first, as the standard says).
    * ``read_points`` decodes the whole point block with numpy, in chunks, exactly as py-c3d's
      per-frame ``read_frames`` does (a test checks they agree), about 30x faster.
    """

    frames_to_read: int = 0

    def __init__(self, handle: Any) -> None:
        self.disagreements: list[str] = []
        super().__init__(handle)

    @property
    def first_frame(self) -> int:  # type: ignore[override]
        return int(self.header.first_frame)

    @property
    def last_frame(self) -> int:  # type: ignore[override]
        return int(self.header.first_frame) + self.frames_to_read - 1

    def _check_metadata(self) -> None:
        header = self._header
        pairs = [
            ("point count", lambda: int(header.point_count), lambda: int(self.point_used), "POINT:USED"),
            ("scale factor", lambda: float(header.scale_factor), lambda: float(self.point_scale), "POINT:SCALE"),
            ("frame rate", lambda: float(header.frame_rate), lambda: float(self.point_rate), "POINT:RATE"),
        ]
        for what, from_header, from_params, key in pairs:
            try:
                a, b = from_header(), from_params()
            except Exception as exc:  # noqa: BLE001 - an unreadable parameter is itself a finding
                self.disagreements.append(f"{key} unreadable ({type(exc).__name__})")
                continue
            if a != b and not (np.isnan(a) and np.isnan(b)):
                self.disagreements.append(f"header {what} {a:g} != {key} {b:g}")
        try:
            start = int(self.get_uint16("POINT:DATA_START"))
        except Exception:  # noqa: BLE001 - optional parameter
            start = None
        if start is not None and start != int(header.data_block):
            self.disagreements.append(f"header data block {int(header.data_block)} != POINT:DATA_START {start} "
                                      f"(header used)")

    def layouts(self) -> list[_Layout]:
        """Candidate frame layouts, the parameters' first, then the header's (deduplicated)."""
        header = self._header
        candidates: list[_Layout] = []
        try:
            rate = float(self.point_rate)
            per_frame = float(self.analog_rate) / rate if rate > 0 else 0.0
            analog_used = int(self.analog_used)
            analog = analog_used * int(round(per_frame)) if analog_used > 0 and per_frame > 0 else 0
            scale = float(self.point_scale)
            candidates.append(_Layout(int(self.point_used), analog, scale < 0, abs(scale)))
        except Exception:  # noqa: BLE001 - unusable parameters: the header alone decides
            pass
        scale = float(header.scale_factor)
        if np.isfinite(scale) and scale != 0:
            candidates.append(_Layout(int(header.point_count), int(header.analog_count), scale < 0, abs(scale)))
        unique: list[_Layout] = []
        for layout in candidates:
            if layout not in unique and layout.points > 0 and np.isfinite(layout.scale) and layout.scale > 0:
                unique.append(layout)
        return unique

    def read_points(self, n_frames: int, layout: _Layout, source: str) -> tuple[np.ndarray, np.ndarray]:
        """(T, M, 3) coordinates in file units and (T, M) residuals (-1 = invalid sample).

        The fourth word of a point holds the residual byte (low) and the camera mask (high); it
        is negative for an invalid sample. Float files store that word as a float holding the
        integer. residual = byte x |POINT:SCALE| (the standard's definition).
        """
        n_points = layout.points
        point_bytes = 4 * n_points * layout.word_bytes
        frame_bytes = layout.frame_bytes
        xyz = np.empty((n_frames, n_points, 3), dtype=np.float64)
        residual = np.empty((n_frames, n_points), dtype=np.float64)
        dtypes = self._dtypes
        self._handle.seek((int(self._header.data_block) - 1) * 512)
        chunk = max(1, (8 << 20) // frame_bytes)  # ~8 MB of file per step bounds the peak memory
        for start in range(0, n_frames, chunk):
            count = min(chunk, n_frames - start)
            buffer = self._handle.read(count * frame_bytes)
            if len(buffer) < count * frame_bytes:
                raise CaptureError(f"{source}: truncated C3D: data end inside frame "
                                   f"{start + len(buffer) // frame_bytes + 1}")
            block = np.frombuffer(buffer, dtype=np.uint8).reshape(count, frame_bytes)[:, :point_bytes]
            block = np.ascontiguousarray(block)
            if layout.is_float:
                if dtypes.is_dec:
                    words = pyc3d.c3d.DEC_to_IEEE_BYTES(block.tobytes())
                else:
                    words = block.view(dtypes.float32).ravel()
                words = words.reshape(count, n_points, 4)
                fourth = words[..., 3].astype(np.float64)
                last = np.where(np.isfinite(fourth), np.clip(fourth, -2.0**31, 2.0**31 - 1), -1.0)
                last = last.astype(np.int64)
                xyz[start:start + count] = words[..., :3]
            else:
                words = block.view(dtypes.int16).reshape(count, n_points, 4)
                last = words[..., 3].astype(np.int64)
                np.multiply(words[..., :3], layout.scale, out=xyz[start:start + count])
            res = (last & 0xFF) * layout.scale
            bad = (last < 0) | ~np.isfinite(xyz[start:start + count]).all(axis=2)
            res[bad] = -1.0
            residual[start:start + count] = res
        return xyz, residual


def _param_strings(param: Any) -> list[str]:
    """A character parameter as a list of stripped strings (column-major C3D layout)."""
    if param is None or param.bytes_per_element != -1 or not param.dimensions:
        return []
    raw = bytes(param.bytes)
    width = int(param.dimensions[0])
    count = int(np.prod(param.dimensions[1:])) if len(param.dimensions) > 1 else 1
    out = []
    for i in range(count):
        chunk = raw[i * width:(i + 1) * width]
        try:
            text = chunk.decode("utf-8")
        except UnicodeDecodeError:
            text = chunk.decode("latin-1")
        out.append(text.replace("\x00", " ").strip())
    return out


def _param_ints(param: Any, endian: str) -> list[int]:
    """An integer parameter as a flat list (honouring the file's byte order)."""
    if param is None or param.bytes_per_element not in (1, 2, 4):
        return []
    size = param.bytes_per_element
    dtype = np.dtype({1: "i1", 2: "i2", 4: "i4"}[size]).newbyteorder(endian)
    raw = bytes(param.bytes)
    return np.frombuffer(raw[: len(raw) // size * size], dtype=dtype).astype(np.int64).tolist()


def _param_floats(param: Any) -> np.ndarray:
    """A float parameter as an array (py-c3d converts DEC floats)."""
    if param is None or param.bytes_per_element not in (4, 8) or not param.bytes:
        return np.zeros(0)
    if not param.dimensions:
        return np.atleast_1d(np.float64(param.float_value))
    return np.asarray(param.float_array, dtype=np.float64)


def _two_words(param: Any, endian: str) -> int | None:
    """TRIAL:ACTUAL_*_FIELD: a 32-bit frame number stored as two 16-bit words (low first)."""
    if param is None or param.bytes_per_element != 2 or len(param.bytes) < 4:
        return None
    low, high = np.frombuffer(bytes(param.bytes[:4]), dtype=np.dtype("u2").newbyteorder(endian))
    return int(low) + int(high) * 65536


def _declared_frames(reader: pyc3d.Reader, endian: str) -> int:
    """Frame count the file claims: the largest of header and parameter counts (>65535 frames
    and Phasespace files only have the right count in the parameters)."""
    header = reader.header
    counts = [int(header.last_frame) - int(header.first_frame) + 1]
    start = _two_words(reader.get("TRIAL:ACTUAL_START_FIELD"), endian)
    end = _two_words(reader.get("TRIAL:ACTUAL_END_FIELD"), endian)
    if start is not None and end is not None and end >= start:
        counts.append(end - start + 1)
    for key in ("POINT:LONG_FRAMES", "POINT:FRAMES"):
        param = reader.get(key)
        if param is None:
            continue
        if param.bytes_per_element == 4:
            values = _param_floats(param)
        else:
            values = np.asarray(_param_ints(param, endian), dtype=np.float64)
            if param.bytes_per_element == 2:
                values = values % 65536  # POINT:FRAMES is an unsigned 16-bit count
        if values.size and np.isfinite(values[0]):
            counts.append(int(values[0]))
    return max(counts)


def _choose_layout(path: str, reader: _PyC3DReader, declared: int, size: int,
                   notes: list[str]) -> _Layout:
    """The first candidate layout whose frames fit the data section (else the parameters')."""
    layouts = reader.layouts()
    if not layouts:
        raise NotMarkerData(f"{path}: C3D holds no 3D points (POINT:USED and header point count are 0; "
                            "analog or force-plate data only)")
    data_start = (int(reader.header.data_block) - 1) * 512
    for layout in layouts:
        if (size - data_start) // layout.frame_bytes >= declared:
            if layout is not layouts[0]:
                notes.append(f"frame layout from the header ({layout.points} points, "
                             f"{layout.analog_words} analog words): the parameters' does not fit the data")
            return layout
    return layouts[0]


def _frames_in_file(path: str, handle: Any, reader: pyc3d.Reader, layout: _Layout, declared: int,
                    size: int, notes: list[str]) -> int:
    """How many frames to read; raise when the data section ends inside a frame."""
    frame_bytes = layout.frame_bytes
    data_start = (int(reader.header.data_block) - 1) * 512
    available = max(size - data_start, 0) // frame_bytes
    if declared <= 0:
        raise CaptureError(f"{path}: C3D holds no frames (header frames "
                           f"{reader.header.first_frame}..{reader.header.last_frame})")
    if available >= declared:
        return declared
    tail_start = data_start + available * frame_bytes
    handle.seek(tail_start)
    tail = handle.read(frame_bytes)
    if tail.strip(b"\x00"):
        raise CaptureError(f"{path}: truncated C3D: data end inside frame {available + 1} "
                           f"of {declared} declared")
    if available == 0:
        raise CaptureError(f"{path}: truncated C3D: no complete frame of {declared} declared")
    # Ends on a frame boundary (or in zero padding): a short but consistent file (e.g. Optotrak.c3d).
    notes.append(f"file holds {available} of {declared} declared frames")
    return available


def _point_rate(reader: pyc3d.Reader) -> float:
    """POINT:RATE, else the header's frame rate when the parameter is missing or unusable."""
    for value in (lambda: reader.point_rate, lambda: reader.header.frame_rate):
        try:
            rate = float(value())
        except Exception:  # noqa: BLE001 - try the next source
            continue
        if np.isfinite(rate) and rate > 0:
            return rate
    return float("nan")


def _read_pyc3d(path: str, size: int, processor: int) -> _RawC3D:
    endian = ">" if processor == 86 else "<"
    with open(path, "rb") as handle, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reader = _PyC3DReader(handle)
        notes: list[str] = list(reader.disagreements)
        declared = _declared_frames(reader, endian)
        layout = _choose_layout(path, reader, declared, size, notes)
        n_frames = _frames_in_file(path, handle, reader, layout, declared, size, notes)
        reader.frames_to_read = n_frames
        xyz, residual = reader.read_points(n_frames, layout, path)

        labels: list[str] = []
        for key in ["LABELS"] + [f"LABELS{i}" for i in range(2, 256)]:
            param = reader.get(f"POINT:{key}")
            if param is None:
                break
            labels += _param_strings(param)

        point_group = reader.get("POINT")
        units = _param_strings(point_group.get("UNITS")) if point_group is not None else []
        x_screen = _param_strings(reader.get("POINT:X_SCREEN"))
        y_screen = _param_strings(reader.get("POINT:Y_SCREEN"))
        manufacturer = {}
        for key in ("COMPANY", "SOFTWARE", "VERSION_LABEL"):
            text = " ".join(_param_strings(reader.get(f"MANUFACTURER:{key}")))
            if text:
                manufacturer[key.lower()] = text
        version = _param_ints(reader.get("MANUFACTURER:VERSION"), endian)
        if version and "version_label" not in manufacturer:
            manufacturer["version_label"] = ".".join(str(v) for v in version)

        modelled = [label for key in MODELLED_GROUPS for label in _param_strings(reader.get(f"POINT:{key}"))]

        subjects = None
        if reader.get("SUBJECTS") is not None:
            subjects = {"names": _param_strings(reader.get("SUBJECTS:NAMES")),
                        "label_prefixes": _param_strings(reader.get("SUBJECTS:LABEL_PREFIXES"))}

        events = _events_pyc3d(reader, endian)
        raw = _RawC3D(
            xyz=xyz, residual=residual, labels=labels, rate=_point_rate(reader),
            first_frame=int(reader.header.first_frame), units=units[0] if units else "",
            scale=-layout.scale if layout.is_float else layout.scale, processor=_PROCESSORS[processor],
            frames_declared=declared,
            reader="py-c3d", x_screen=x_screen[0] if x_screen else None,
            y_screen=y_screen[0] if y_screen else None, manufacturer=manufacturer, subjects=subjects,
            events=events, notes=notes, modelled=modelled,
        )
    # Analog data are ignored, so py-c3d's analog complaints are noise.
    raw.notes += sorted({one_line(w.message) for w in caught if "analog" not in str(w.message).lower()})
    return raw


def _events_pyc3d(reader: pyc3d.Reader, endian: str) -> list[tuple[str, float, str]]:
    """EVENT group (labels, TIMES as minutes + seconds), else the header's event block."""
    labels = _param_strings(reader.get("EVENT:LABELS"))
    if labels:
        used = _param_ints(reader.get("EVENT:USED"), endian)
        n = min(used[0], len(labels)) if used else len(labels)
        times = _param_floats(reader.get("EVENT:TIMES"))
        seconds = 60.0 * times[:, 0] + times[:, 1] if times.ndim == 2 and times.shape[1] == 2 else times.ravel()
        contexts = _param_strings(reader.get("EVENT:CONTEXTS"))
        return [(labels[i], float(seconds[i]), contexts[i] if i < len(contexts) else "")
                for i in range(min(n, seconds.size))]
    return [(str(label).strip(), float(t), "") for t, label in reader.header.events if str(label).strip()]


# --------------------------------------------------------------------------------------------
# ezc3d path (subprocess)


def _read_ezc3d(path: str, size: int, processor: int) -> _RawC3D:
    timeout = WORKER_BASE_TIMEOUT_S + size / WORKER_BYTES_PER_S
    memory = WORKER_BASE_MEMORY + WORKER_MEMORY_PER_BYTE * size
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="maaip_ezc3d_") as tmp:
        out = Path(tmp) / "points.npz"
        command = [sys.executable, "-I", str(_WORKER_SCRIPT), os.path.abspath(path), str(out), str(memory)]
        try:
            done = subprocess.run(command, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                  timeout=timeout, env=env, check=False)
        except subprocess.TimeoutExpired:
            raise _FallbackError(f"ezc3d worker timed out after {timeout:.0f} s") from None
        if done.returncode < 0:
            try:
                name = signal.Signals(-done.returncode).name
            except ValueError:
                name = f"signal {-done.returncode}"
            raise _FallbackError(f"ezc3d worker crashed ({name})")
        if done.returncode != 0:
            lines = [line for line in done.stderr.splitlines() if line.strip()]
            reason = lines[-1] if lines else f"exit status {done.returncode}"
            raise _FallbackError(f"ezc3d: {one_line(reason)}")
        with np.load(out, allow_pickle=False) as data:
            xyz = np.array(data["xyz"], dtype=np.float64)
            residual = np.array(data["residual"], dtype=np.float64)
            labels = [str(v) for v in data["labels"].tolist()]
            meta = json.loads(str(data["meta"]))
    if xyz.ndim != 3 or xyz.shape[0] == 0 or xyz.shape[1] == 0:
        raise _FallbackError(f"ezc3d found no point frames (shape {xyz.shape})")
    raw = _RawC3D(
        xyz=xyz, residual=residual, labels=[label.strip() for label in labels], rate=float(meta["rate"]),
        first_frame=int(meta["first_frame"]), units=str(meta["units"]).strip(), scale=float(meta["scale"]),
        processor=_PROCESSORS[processor], frames_declared=int(meta["frames_declared"]), reader="ezc3d",
        x_screen=meta.get("x_screen"), y_screen=meta.get("y_screen"),
        manufacturer=meta.get("manufacturer") or {}, subjects=meta.get("subjects"),
        events=[(str(e[0]), float(e[1]), str(e[2])) for e in meta.get("events", [])],
        modelled=[str(v) for v in meta.get("modelled", [])],
    )
    # ezc3d 1.7.2 residuals are wrong: 0 for every valid point of float files, and for integer
    # files it takes the camera byte (measured on pc_int.c3d: 63 where the residual byte is 5).
    raw.residuals_reliable = False
    return raw


# --------------------------------------------------------------------------------------------
# Shared post-processing


def int_wrap_flags(xyz: np.ndarray, invalid: np.ndarray, scale_mag: float) -> np.ndarray:
    """(T, M) samples of integer-stored data that lie on the wrong side of an int16 wrap-around.

    A coordinate that changes by more than half the int16 span (32767 quanta) between two
    consecutive valid frames can only have wrapped (the true jump is then ~2 x 32767 x scale the
    other way). Within each run of consecutive valid frames we count the wraps (+1 when the value
    drops, -1 when it climbs) and flag the samples where that count is non-zero, i.e. from a wrap
    until the matching wrap back; the first sample of a run is taken as unwrapped.
    """
    n_frames, n_points, _ = xyz.shape
    flags = np.zeros((n_frames, n_points), dtype=bool)
    if n_frames < 2 or not scale_mag > 0:
        return flags
    half = _INT16_HALF_SPAN * scale_mag
    consecutive = ~invalid[1:] & ~invalid[:-1]  # (T-1, M)
    # Wrap steps as int8, in chunks of frames: a long take would need several full-size
    # float temporaries otherwise.
    wraps = np.zeros((n_frames - 1, n_points, 3), dtype=np.int8)
    chunk = 8192
    for start in range(0, n_frames - 1, chunk):
        stop = min(start + chunk, n_frames - 1)
        step = xyz[start + 1:stop + 1] - xyz[start:stop]
        block = (step < -half).astype(np.int8) - (step > half).astype(np.int8)
        block[~consecutive[start:stop]] = 0
        wraps[start:stop] = block
    for m in np.flatnonzero(wraps.any(axis=(0, 2))):
        count = np.concatenate([np.zeros((1, 3), dtype=np.int64), np.cumsum(wraps[:, m], axis=0)])
        # Reset the count at the start of every run of valid frames.
        run_start = np.ones(n_frames, dtype=bool)
        run_start[1:] = ~consecutive[:, m]
        start_index = np.maximum.accumulate(np.where(run_start, np.arange(n_frames), 0))
        flags[:, m] = ((count - count[start_index]) != 0).any(axis=1) & ~invalid[:, m]
    return flags


def _screen_up(y_screen: str | None) -> str | None:
    """Axis letter ("x", "y", "z") that POINT:Y_SCREEN names as screen-up, sign ignored."""
    if not y_screen:
        return None
    text = y_screen.strip().lower()
    return text[-1] if text and text[-1] in "xyz" else None


def _drop_modelled(raw: _RawC3D) -> None:
    """Leave out the points that POINT:ANGLES, FORCES, MOMENTS, POWERS, SCALARS or REACTIONS name
    (in place): a biomechanical model's outputs (Plug-in Gait's ``LKneeAngles``...), stored as
    points but holding degrees or newtons, not marker positions."""
    names = {label.strip() for label in raw.modelled if label.strip()}
    if not names:
        return
    n_points = raw.xyz.shape[1]
    labels = [label.strip() for label in raw.labels[:n_points]]
    drop = [i for i, label in enumerate(labels) if label in names]
    if not drop:
        return
    keep = sorted(set(range(n_points)) - set(drop))
    raw.xyz, raw.residual = raw.xyz[:, keep], raw.residual[:, keep]
    raw.labels = [raw.labels[i] for i in keep if i < len(raw.labels)]
    shown = ", ".join(labels[i] for i in drop[:3]) + (", ..." if len(drop) > 3 else "")
    raw.notes.append(f"{counted(len(drop), 'modelled output')} left out (angles, forces, moments, powers: not "
                     f"marker positions; {shown})")


def _to_capture(raw: _RawC3D, path: str, up_axis: str | None, units: str | None,
                rate: float | None) -> Capture:
    _drop_modelled(raw)
    n_frames, n_points, _ = raw.xyz.shape
    labels = list(raw.labels[:n_points])
    filled = [i for i in range(n_points) if i >= len(labels) or not labels[i]]
    labels += [""] * (n_points - len(labels))
    for i in filled:
        labels[i] = f"point{i + 1}"
    labels, repeats = unique_labels(labels)

    file_units = raw.units.strip().split()[0] if raw.units.strip() else ""
    unit = normalize_units(units if units is not None else (file_units or "mm"), path)
    metres = UNIT_SCALES[unit]

    xyz = raw.xyz
    invalid = (raw.residual < 0) | ~np.isfinite(xyz).all(axis=2) | (xyz == 0.0).all(axis=2)
    storage = "float" if raw.scale < 0 else "int"
    flags: dict[str, np.ndarray] = {}
    if storage == "int":
        flags["int_wrap"] = int_wrap_flags(xyz, invalid, abs(raw.scale))
    else:
        flags["int_wrap"] = np.zeros((n_frames, n_points), dtype=bool)

    # In place: the raw arrays are ours, and a long take is hundreds of MB.
    positions = xyz
    if metres != 1.0:
        positions *= metres
    positions[invalid] = np.nan
    residuals: np.ndarray | None = raw.residual
    if metres != 1.0:
        residuals *= metres
    residuals[invalid] = np.nan
    if not raw.residuals_reliable:
        residuals = None  # better none than ezc3d's all-zero residuals of float files

    if up_axis is not None:
        up, up_source = normalize_up_axis(up_axis, path), "argument"
    elif _screen_up(raw.y_screen) in ("x", "y"):
        up, up_source = _screen_up(raw.y_screen), "POINT:Y_SCREEN"
    else:
        up, up_source = "z", "C3D convention" if raw.y_screen is None else "POINT:Y_SCREEN"
    positions = rotate_points(positions, up_rotation(up))

    file_rate = raw.rate
    used_rate = float(rate) if rate is not None else file_rate
    if not (np.isfinite(used_rate) and used_rate > 0):
        raise CaptureError(f"{path}: C3D has no usable point rate ({file_rate!r}); give {RATE_HINT}")
    raw_events = sorted(raw.events, key=lambda item: item[1])  # metadata lists stay aligned with events
    events = []
    for label, seconds, context in raw_events:
        # C3D event times count from frame 1 of the recording; ours from the first sample.
        sample = seconds * file_rate - (raw.first_frame - 1) if file_rate > 0 else seconds * used_rate
        events.append((label, float(sample / used_rate)))

    metadata: dict[str, Any] = {
        "reader": raw.reader,
        "manufacturer": raw.manufacturer.get("company"),
        "software": raw.manufacturer.get("software"),
        "software_version": raw.manufacturer.get("version_label"),
        "units": file_units or None,
        "units_used": unit,
        "processor": raw.processor,
        "storage": storage,
        "scale": raw.scale,
        "point_rate": file_rate,
        "frames_declared": raw.frames_declared,
        "x_screen": raw.x_screen,
        "y_screen": raw.y_screen,
        "up_axis": up,
        "up_axis_source": up_source,
        "event_contexts": [context for _, _, context in raw_events],  # aligned with Capture.events
        "event_times_file": [seconds for _, seconds, _ in raw_events],
        "residuals_reliable": raw.residuals_reliable,
        "notes": list(raw.notes),
    }
    if raw.subjects is not None:
        metadata["subjects"] = raw.subjects
    if repeats:
        metadata["duplicate_labels"] = repeats
    if filled:
        metadata["unlabeled_points"] = filled
    return Capture(positions=positions, labels=labels, rate=used_rate, source=path, format="c3d",
                   first_frame=raw.first_frame, residuals=residuals, events=events, metadata=metadata,
                   flags=flags)


def read_c3d(
    path: str | os.PathLike[str],
    *,
    up_axis: str | None = None,
    units: str | None = None,
    rate: float | None = None,
) -> Capture:
    """Read a C3D file's 3D points (analog data are ignored) into a z-up, metre Capture.

    Args:
        path: the .c3d file.
        up_axis: the file's vertical axis, overriding POINT:Y_SCREEN and the z-up default.
        units: the file's length unit, overriding POINT:UNITS ("mm" when absent).
        rate: sample rate in Hz, overriding POINT:RATE.

    Raises:
        CaptureError: the file is empty, foreign, truncated or corrupt, or both libraries fail.
    """
    source = str(path)
    with wrap_errors(source, "C3D"):
        size = os.path.getsize(source)
        processor = _precheck(source, size)
        try:
            raw = _read_pyc3d(source, size, processor)
        except CaptureError:
            raise
        except Exception as first:  # noqa: BLE001 - py-c3d rejected the file: try ezc3d
            primary = f"{type(first).__name__}: {one_line(first)}"
            try:
                raw = _read_ezc3d(source, size, processor)
            except _FallbackError as second:
                raise CaptureError(f"{source}: cannot read C3D: py-c3d: {primary}; {second}") from None
            raw.notes.append(f"py-c3d rejected the file ({primary}); read with ezc3d")
        return join_label_fragments(_to_capture(raw, source, up_axis, units, rate))
