"""The one in-memory model of a raw capture, whatever file it came from.

Every reader (C3D, QTM TSV, BVH) returns a :class:`Capture`; every later stage
(marker sets, actor split, cleaning, resampling) reads and returns one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maaip.errors import MaaipError


class CaptureError(MaaipError, ValueError):
    """A capture file cannot be read; the message names the file and the problem."""


class NotMarkerData(CaptureError):
    """A readable file of another kind of data than trajectories (a QTM 6D, analog or force
    export beside the 3D one): ingest skips it when it meets it in a folder."""


@dataclass
class Capture:
    """Marker (or joint) trajectories of one recording, in metres, world z-up.

    Attributes:
        positions: (T, M, 3) float64 positions in metres; NaN marks an invalid sample.
        labels: M point labels, as written in the file (actor prefixes kept).
        rate: sample rate in Hz.
        first_frame: index of the first frame in the recording system's numbering.
        residuals: (T, M) per-sample residual in metres where the format has one, else None.
            NaN where the sample is invalid.
        timestamps: (T,) seconds from the first sample; defaults to arange(T) / rate.
        events: (label, time in s) pairs found in the file.
        source: path of the file it came from.
        format: "c3d", "tsv" or "bvh".
        metadata: anything else worth keeping (manufacturer, units in the file, subjects...).
        flags: named (T, M) boolean masks raised by readers (e.g. "int_wrap").
        orientations: BVH only: (T, M, 4) joint world orientations as quaternions (w, x, y, z).
        parents: BVH only: parent index of each joint (-1 for the root).
    """

    positions: np.ndarray
    labels: list[str]
    rate: float
    source: str = ""
    format: str = ""
    first_frame: int = 0
    residuals: np.ndarray | None = None
    timestamps: np.ndarray | None = None
    events: list[tuple[str, float]] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    orientations: np.ndarray | None = None
    parents: list[int] | None = None

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise CaptureError(f"{self.source}: positions must be (T, M, 3), got {self.positions.shape}")
        if len(self.labels) != self.positions.shape[1]:
            raise CaptureError(f"{self.source}: {len(self.labels)} labels for {self.positions.shape[1]} points")
        if self.timestamps is None:
            self.timestamps = np.arange(self.n_frames) / float(self.rate)

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.positions.shape[1])

    @property
    def valid(self) -> np.ndarray:
        """(T, M) True where the sample is usable."""
        return np.isfinite(self.positions).all(axis=2)
