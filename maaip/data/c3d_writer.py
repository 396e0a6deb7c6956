"""Write marker trajectories as a C3D file the way Qualisys QTM does (float storage, mm).

Built on py-c3d's :class:`c3d.Writer` for the header and parameter section; only the frame
data are written by us, in one vectorised pass (py-c3d's own loop is per frame and leaves the
coordinates of an invalid sample at the previous frame's value; we write zeros there).

Conventions (C3D standard, as QTM writes them):

* ``POINT:SCALE`` < 0 means float32 storage. Coordinates are in ``POINT:UNITS`` (``mm``).
* The fourth word of each point holds the residual: its low byte is ``residual / |SCALE|``
  (rounded, 0..255), its high byte a camera mask; a negative word (-1) marks an invalid sample.
  So residuals are quantised to ``|SCALE|`` and capped at ``255 |SCALE|``: with the default
  ``scale = -0.05`` (mm), 0.05 mm steps up to 12.75 mm.
* ``POINT:X_SCREEN = +X``, ``POINT:Y_SCREEN = +Z``: the world is z-up.
* More than 255 points: labels continue in ``POINT:LABELS2``, ``LABELS3``...
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import c3d as pyc3d
import numpy as np

from maaip.data.takes import atomic_path
from maaip.errors import MaaipError

#: Residual quantum in mm (the float-storage POINT:SCALE magnitude).
DEFAULT_RESIDUAL_QUANTUM_MM = 0.05
_LABELS_PER_PARAM = 255


class C3DWriteError(MaaipError):
    """Marker data cannot be written as C3D."""


class _VectorWriter(pyc3d.Writer):
    """py-c3d Writer whose frame section is written from arrays in one pass."""

    def __init__(self, words: np.ndarray, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._words = words  # (T, M, 4) float32, already encoded

    def _write_frames(self, handle) -> None:  # type: ignore[override]
        assert handle.tell() == 512 * (int(self._header.data_block) - 1)
        handle.write(np.ascontiguousarray(self._words, dtype="<f4").tobytes())
        self._pad_block(handle)


def residual_quantum_m(quantum_mm: float = DEFAULT_RESIDUAL_QUANTUM_MM) -> float:
    """The residual step a file written with ``quantum_mm`` stores, in metres (as read back)."""
    return float(np.float32(quantum_mm)) * 1e-3


def write_c3d(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    labels: list[str],
    rate: float,
    residuals: np.ndarray | None = None,
    *,
    residual_quantum_mm: float = DEFAULT_RESIDUAL_QUANTUM_MM,
    first_frame: int = 1,
    software: str = "maaip synth",
) -> None:
    """Write ``positions`` (T, M, 3) in metres (NaN = invalid sample) as a float C3D in mm.

    Args:
        path: the .c3d file, written atomically (temporary file, then rename).
        positions: (T, M, 3) metres, z-up; a sample with any NaN coordinate is written invalid.
        labels: M point labels (each at most 255 characters... in practice 30 like QTM).
        rate: point rate in Hz.
        residuals: (T, M) metres, or None (residual 0). NaN residual also marks a sample invalid.
            Stored quantised to ``residual_quantum_mm`` (see the module docstring).
        residual_quantum_mm: the magnitude of the float ``POINT:SCALE``.
        first_frame: 1-based number of the first frame.
        software: written to ``MANUFACTURER:SOFTWARE``.

    Raises:
        C3DWriteError: inconsistent shapes or labels, a non-positive rate or quantum.
    """
    positions = np.asarray(positions, dtype=np.float64)
    where = str(path)
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[0] < 1 or positions.shape[1] < 1:
        raise C3DWriteError(f"{where}: positions must be (T>=1, M>=1, 3), got {positions.shape}")
    n_frames, n_points, _ = positions.shape
    if len(labels) != n_points:
        raise C3DWriteError(f"{where}: {len(labels)} labels for {n_points} points")
    if not (np.isfinite(rate) and rate > 0):
        raise C3DWriteError(f"{where}: point rate must be positive, got {rate!r}")
    if not residual_quantum_mm > 0:
        raise C3DWriteError(f"{where}: residual quantum must be positive, got {residual_quantum_mm!r}")
    if residuals is None:
        residuals = np.zeros((n_frames, n_points))
    residuals = np.asarray(residuals, dtype=np.float64)
    if residuals.shape != (n_frames, n_points):
        raise C3DWriteError(f"{where}: residuals must be {(n_frames, n_points)}, got {residuals.shape}")

    invalid = ~np.isfinite(positions).all(axis=2) | ~np.isfinite(residuals)
    words = np.zeros((n_frames, n_points, 4), dtype=np.float32)
    mm = np.where(invalid[..., None], 0.0, positions * 1000.0)
    words[..., :3] = mm
    # An exactly-zero valid sample would read back as invalid (the (0,0,0) convention).
    if (~invalid & (words[..., :3] == 0).all(axis=2)).any():
        raise C3DWriteError(f"{where}: a valid sample lies exactly at (0, 0, 0), which C3D reads as invalid")
    quantum = float(np.float32(residual_quantum_mm))
    steps = np.rint(np.where(invalid, 0.0, residuals * 1000.0) / quantum)
    if (steps < 0).any() or (steps > 255).any():
        raise C3DWriteError(f"{where}: residuals must lie in 0..{255 * quantum:.2f} mm for quantum {quantum} mm")
    words[..., 3] = np.where(invalid, -1.0, steps)

    writer = _VectorWriter(words, point_rate=float(rate), point_scale=-float(residual_quantum_mm),
                           point_units="mm  ")
    # py-c3d's write() reads the point count from its first frame; the data come from `words`.
    writer.add_frames((np.zeros((n_points, 5), dtype=np.float32), np.zeros((0, 0), dtype=np.float32)))
    writer._frames = [writer._frames[0]] * n_frames
    chunks = [labels[i:i + _LABELS_PER_PARAM] for i in range(0, n_points, _LABELS_PER_PARAM)]
    writer.set_point_labels(chunks[0])
    # py-c3d would write one DESCRIPTIONS entry per point, and a dimension is one byte (<= 255).
    writer.point_group.add_str("DESCRIPTIONS", "Channel descriptions.", " " * len(chunks[0]), 1, len(chunks[0]))
    for k, chunk in enumerate(chunks[1:], start=2):
        text, width = pyc3d.Writer.pack_labels(chunk)
        writer.point_group.add_str(f"LABELS{k}", "Point labels.", text, width, len(chunk))
    writer.set_screen_axis("+X", "+Z")
    writer.set_start_frame(int(first_frame))
    manufacturer = writer.get_create("MANUFACTURER")
    manufacturer.add_str("COMPANY", "Company", "maaip", len("maaip"))
    manufacturer.add_str("SOFTWARE", "Software", software, len(software))
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as handle, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found")  # none is intended
        writer.write(handle)
