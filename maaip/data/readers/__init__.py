"""Readers for raw captures: C3D, Qualisys QTM TSV and BVH, all returning a :class:`Capture`.

Every reader returns positions in metres in a right-handed, z-up world and raises
:class:`~maaip.data.capture.CaptureError` (message: ``"<path>: <problem>"``, one line) on any
failure, including library crashes and corrupt input.

The small helpers below (units, up-axis rotations, error wrapping) are shared by the three readers;
they are defined before the reader modules are imported so those modules can import them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from maaip.data.capture import Capture, CaptureError
from maaip.errors import counted, one_line

#: Length of one file unit in metres. "cmu" is the CMU ASF length unit: ``length 0.45`` in the
#: ASF means one unit = 1/0.45 inch = 0.05644 m.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}
_UNIT_ALIASES = {"in": "inch", "inches": "inch", "meter": "m", "meters": "m", "metre": "m",
                 "metres": "m", "millimeter": "mm", "millimeters": "mm", "centimeter": "cm",
                 "centimeters": "cm"}

# Proper rotations (det +1) taking the named file axis to world +Z. "y" is +90 deg about X:
# (x, y, z) -> (x, -z, y); "x" is -90 deg about Y: (x, y, z) -> (-z, y, x). Signed variants map
# the negative axis up (e.g. "-z" is 180 deg about X).
_UP_ROTATIONS: dict[str, np.ndarray] = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "-z": np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
}


#: How a user gives a capture the rate its file lacks (the readers' ``rate=`` argument).
RATE_HINT = "its rate in a captures.toml beside it ([defaults] rate = 30.0; schema in maaip/data/manifest.py)"

#: Slowest capture rate taken (Hz); a slower one is a typo, usually a frame time (1/120 s = 0.00833).
MIN_CAPTURE_RATE = 1.0


def rate_problem(value: float) -> str | None:
    """Why ``value`` is no capture rate in Hz (below :data:`MIN_CAPTURE_RATE`), or None."""
    if value >= MIN_CAPTURE_RATE:
        return None
    return (f"{value:g} Hz is below {MIN_CAPTURE_RATE:g} Hz; a rate is frames per second, and {value:g} looks "
            f"like a frame time in seconds (1/{value:g} = {1.0 / value:.6g} Hz)")


def normalize_units(units: str, source: str = "") -> str:
    """Return the canonical unit name ("m", "cm", "mm", "inch", "cmu") or raise CaptureError."""
    key = units.strip().lower()
    key = _UNIT_ALIASES.get(key, key)
    if key not in UNIT_SCALES:
        raise CaptureError(f"{source}: unknown length unit {units!r} (expected one of {sorted(UNIT_SCALES)})")
    return key


def normalize_up_axis(up_axis: str, source: str = "") -> str:
    """Return the canonical up-axis name ("x", "y", "z", "-x", "-y", "-z") or raise CaptureError."""
    key = up_axis.strip().lower().lstrip("+")
    if key not in _UP_ROTATIONS:
        raise CaptureError(f"{source}: unknown up axis {up_axis!r} (expected x, y or z, optionally signed)")
    return key


def up_rotation(up_axis: str) -> np.ndarray:
    """(3, 3) proper rotation taking the file's ``up_axis`` to world +Z (identity for "z")."""
    return _UP_ROTATIONS[normalize_up_axis(up_axis)].copy()


def rotate_points(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Apply ``rotation`` to the last axis of ``points`` (NaN stays NaN)."""
    if np.array_equal(rotation, np.eye(3)):
        return points
    return points @ rotation.T


def unique_labels(labels: list[str]) -> tuple[list[str], dict[str, list[int]]]:
    """Make labels unique by suffixing repeats with _2, _3... (the first keeps its name).

    Returns the new labels and, for each repeated label, the indices where it occurred.
    """
    seen: set[str] = set()
    out: list[str] = []
    repeats: dict[str, list[int]] = {}
    counts: dict[str, int] = {}
    for i, label in enumerate(labels):
        if label in seen:
            repeats.setdefault(label, [labels.index(label)]).append(i)
            n = counts.get(label, 1)
            candidate = label
            while candidate in seen:
                n += 1
                candidate = f"{label}_{n}"
            counts[label] = n
            label = candidate
        seen.add(label)
        out.append(label)
    return out, repeats


#: Fastest a marker may seem to travel across the join of two fragments of one label (m/s; a
#: glove peaks near 10 m/s in a punch). A faster join is two markers, and they are kept apart.
FRAGMENT_JOIN_MAX_SPEED = 15.0


def join_label_fragments(capture: Capture) -> Capture:
    """Join the points that share a label into one trajectory where they are pieces of one marker.

    QTM writes one point per labelled trajectory part, so a marker whose label was given to
    several parts comes out as several points of one name (``unique_labels`` makes them
    ``T8``, ``T8_2``, ...), each valid where the others are missing. The points of one label are
    joined into its first when no two are valid at one frame and every hand-over from one to
    the next (last valid sample of one, first of the next) is no faster than
    :data:`FRAGMENT_JOIN_MAX_SPEED`; otherwise (two markers given one name) they stay apart.
    Positions, residuals and flags move together; ``metadata["joined_labels"]`` counts the
    points joined into each label, ``metadata["duplicate_labels"]`` keeps those left apart, and
    ``metadata["notes"]`` says both.
    """
    repeats: dict[str, list[int]] = capture.metadata.get("duplicate_labels") or {}
    if not repeats:
        return capture
    valid = capture.valid
    times = np.asarray(capture.timestamps, dtype=np.float64)
    joined: dict[str, int] = {}
    for label, columns in repeats.items():
        seen = valid[:, columns]
        if (seen.sum(axis=1) > 1).any():
            continue  # seen twice at once: two markers
        frames = np.flatnonzero(seen.any(axis=1))
        owner = np.asarray(columns)[seen[frames].argmax(axis=1)]  # the point valid at each such frame
        change = np.flatnonzero(owner[1:] != owner[:-1])
        a, b = frames[change], frames[change + 1]
        step = np.linalg.norm(capture.positions[b, owner[change + 1]] - capture.positions[a, owner[change]], axis=-1)
        if not (step > FRAGMENT_JOIN_MAX_SPEED * (times[b] - times[a])).any():
            joined[label] = len(columns)
    positions = capture.positions.copy() if joined else capture.positions
    residuals = None if capture.residuals is None or not joined else capture.residuals.copy()
    flags = {name: mask.copy() for name, mask in capture.flags.items()} if joined else capture.flags
    for label in joined:
        first, *rest = repeats[label]
        for column in rest:
            here = valid[:, column]
            positions[here, first] = positions[here, column]
            if residuals is not None:
                residuals[here, first] = residuals[here, column]
            for mask in flags.values():
                mask[:, first] |= mask[:, column]
    dropped = {c for label in joined for c in repeats[label][1:]}
    keep = [i for i in range(capture.n_points) if i not in dropped]
    renumbered = {old: new for new, old in enumerate(keep)}
    apart = {label: [renumbered[c] for c in columns] for label, columns in repeats.items() if label not in joined}
    metadata = {key: value for key, value in capture.metadata.items() if key != "duplicate_labels"}
    metadata["notes"] = list(metadata.get("notes", []))
    if joined:
        metadata["joined_labels"] = joined
        metadata["notes"].append(f"{counted(len(joined), 'label')} given to several trajectory parts: each joined "
                                 f"into one trajectory ({len(dropped)} points fewer)")
    if apart:
        metadata["duplicate_labels"] = apart
        metadata["notes"].append(
            f"{len(apart)} duplicated labels made unique with _2, _3... suffixes" if not joined else
            f"{counted(len(apart), 'label')} given to two markers at once (or a jump between parts) kept apart, "
            "made unique with _2, _3... suffixes")
    if not joined:
        return replace(capture, metadata=metadata)
    return Capture(positions=positions[:, keep], labels=[capture.labels[i] for i in keep], rate=capture.rate,
                   source=capture.source, format=capture.format, first_frame=capture.first_frame,
                   residuals=None if residuals is None else residuals[:, keep], timestamps=capture.timestamps,
                   events=capture.events, metadata=metadata,
                   flags={name: mask[:, keep] for name, mask in flags.items()})


@contextmanager
def wrap_errors(source: str, what: str) -> Iterator[None]:
    """Turn any non-CaptureError exception into ``CaptureError("<source>: cannot read <what>: ...")``."""
    try:
        yield
    except CaptureError:
        raise
    except MemoryError as exc:
        raise CaptureError(f"{source}: cannot read {what}: out of memory (corrupt sizes?)") from exc
    except Exception as exc:  # noqa: BLE001 - every library failure must become a CaptureError
        raise CaptureError(f"{source}: cannot read {what}: {type(exc).__name__}: {one_line(exc)}") from exc


# Reader modules import the helpers above, so they come after them.
from maaip.data.readers.bvh import read_bvh  # noqa: E402
from maaip.data.readers.c3d import read_c3d  # noqa: E402
from maaip.data.readers.tsv import read_tsv  # noqa: E402

_READERS: dict[str, Callable[..., Capture]] = {".c3d": read_c3d, ".tsv": read_tsv, ".bvh": read_bvh}


def read_capture(
    path: str | os.PathLike[str],
    *,
    up_axis: str | None = None,
    units: str | None = None,
    rate: float | None = None,
    null_string: str = "NULL",
) -> Capture:
    """Read a C3D, QTM TSV or BVH file (chosen by extension, case-insensitive) into a Capture.

    Always filled: ``positions`` (T, M, 3) metres, z-up, NaN = invalid; ``labels`` (unique);
    ``rate``; ``timestamps``; ``source``; ``format``; ``first_frame``; ``metadata`` (at least
    ``units_used``, ``up_axis``, ``notes``). C3D adds ``residuals`` (metres; None when read by the
    ezc3d fallback, whose residuals are wrong), ``events``, ``flags["int_wrap"]`` and, with a
    SUBJECTS group, ``metadata["subjects"] = {"names": [...], "label_prefixes": [...]}``. TSV adds
    ``events`` (EVENT lines) and timestamps from its Time column (unless ``rate`` is given). BVH
    adds ``orientations`` (T, J, 4, w x y z, world) and ``parents``; its points are the joints and
    End Sites (named ``<parent>_End``) in hierarchy order, parents before children.

    Args:
        path: the capture file.
        up_axis: override the file's vertical axis ("x", "y", "z"; "-y" etc. also accepted).
        units: override the file's length unit ("m", "cm", "mm", "inch", "cmu").
        rate: override the file's sample rate in Hz.
        null_string: TSV only: the token that marks a missing value.

    Raises:
        CaptureError: unknown extension, or the reader failed.
    """
    suffix = Path(path).suffix.lower()
    reader = _READERS.get(suffix)
    if reader is None:
        raise CaptureError(f"{path}: unsupported capture format {suffix or '(no extension)'!r} "
                           f"(expected .c3d, .tsv or .bvh)")
    if reader is read_tsv:
        return read_tsv(path, up_axis=up_axis, units=units, rate=rate, null_string=null_string)
    return reader(path, up_axis=up_axis, units=units, rate=rate)


__all__ = [
    "Capture",
    "CaptureError",
    "MIN_CAPTURE_RATE",
    "RATE_HINT",
    "UNIT_SCALES",
    "join_label_fragments",
    "normalize_units",
    "normalize_up_axis",
    "rate_problem",
    "read_bvh",
    "read_c3d",
    "read_capture",
    "read_tsv",
    "rotate_points",
    "unique_labels",
    "up_rotation",
]
