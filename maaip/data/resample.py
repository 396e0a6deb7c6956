"""Resampling of one clip to the output rate (default 30 Hz), anti-aliased, never across a split.

Positions: when the output rate is below the source rate (else no filter), a zero-phase low-pass (Butterworth of
order ``FILTER_ORDER`` run forwards and backwards with :func:`scipy.signal.sosfiltfilt`, so the gain
is ``|H(f)|^2 = 1 / (1 + (f / f_c)^(2n))`` and there is no delay) with cutoff
``f_c = cutoff_fraction * rate_out / 2``; then the filtered signal is evaluated at the exact times
``t_k = t_0 + k / rate_out`` (``k = 0, 1, ...`` while ``t_k`` <= the clip's last timestamp) with
Catmull-Rom cubic convolution (exact for cubics away from the ends; linear on the last interval).

A marker column with NaN (a gap too long to fill on a non-key marker) is processed run by run:
each run of data is filtered on its own and output samples that need a missing source sample are NaN.

Filtering and interpolation run in float32 on values relative to each column's first sample (or
median): ~0.1 micrometre of precision on coordinates of a few metres, at half the cost of float64.

Rotations (BVH joint orientations, quaternions ``(w, x, y, z)``) are made sign-continuous, low-passed
component-wise with the same filter, renormalised, then interpolated with
:class:`scipy.spatial.transform.Slerp`.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation, Slerp

from maaip.errors import MaaipError

FILTER_ORDER = 4
#: Cutoff as a share of the output Nyquist frequency.
CUTOFF_FRACTION = 0.8
#: Periods of the cutoff frequency the filter runs into an odd extension at each end of a clip.
EDGE_PERIODS = 3.0
_COLUMNS_PER_BLOCK = 48  # bounds the filter's temporary memory


def output_times(timestamps: np.ndarray, rate_out: float) -> np.ndarray:
    """``t_0 + k / rate_out`` for every k with the time inside the clip (1e-9 s tolerance)."""
    t0, t1 = float(timestamps[0]), float(timestamps[-1])
    n = int(np.floor((t1 - t0) * rate_out + 1e-9)) + 1
    return t0 + np.arange(n) / rate_out


def lowpass_sos(rate_in: float, rate_out: float, cutoff_fraction: float = CUTOFF_FRACTION) -> np.ndarray | None:
    """Second-order sections of the anti-alias filter, or None when no filtering is needed."""
    cutoff = cutoff_fraction * rate_out / 2.0
    if rate_out >= rate_in or cutoff >= 0.999 * rate_in / 2.0:
        return None  # no rate reduction: nothing can alias
    return butter(FILTER_ORDER, cutoff, btype="low", fs=rate_in, output="sos")


def edge_padding(rate_in: float, rate_out: float, cutoff_fraction: float = CUTOFF_FRACTION) -> int:
    """Samples of odd extension the filter gets at each end of a clip: ``EDGE_PERIODS`` periods
    of its cutoff. scipy's default (``3 (2 n_sections + 1)`` = 15 samples) is too short for the
    filter to settle at high capture rates: a clip's first and last frames came out 1.6 mm off
    at 200 Hz, 30 mm at 1000 Hz (a 1 Hz, 30 cm swing); with it, under 0.2 mm (tests/test_resample.py)."""
    return int(np.ceil(EDGE_PERIODS * rate_in / (cutoff_fraction * rate_out / 2.0)))


def _filter_block(block: np.ndarray, sos: np.ndarray | None, padlen: int) -> np.ndarray:
    """Zero-phase filter of a (C, T) block along T, ``padlen`` samples of odd extension at each end
    (fewer in a shorter run); columns holding NaN are filtered run by run.

    The block's dtype is kept (the caller passes float32 values relative to a per-column offset:
    ~0.1 micrometre of precision on a few metres, half the time and memory of float64).
    """
    if sos is None or block.shape[1] < 2:
        return block
    finite = np.isfinite(block)
    full = finite.all(axis=1)
    sos = sos.astype(block.dtype)
    whole = min(padlen, block.shape[1] - 1)
    if full.all():
        return sosfiltfilt(sos, block, axis=1, padlen=whole)
    out = np.full(block.shape, np.nan, dtype=block.dtype)
    if full.any():
        out[full] = sosfiltfilt(sos, block[full], axis=1, padlen=whole)
    for c in np.flatnonzero(~full):
        col = finite[c]
        edges = np.flatnonzero(np.diff(np.concatenate(([0], col.astype(np.int8), [0]))))
        for s, e in edges.reshape(-1, 2):
            seg = block[c, s:e]
            out[c, s:e] = sosfiltfilt(sos, seg, padlen=min(padlen, len(seg) - 1)) if len(seg) > 1 else seg
    return out


def _cubic_weights(u: np.ndarray) -> np.ndarray:
    """(N, 4) Catmull-Rom weights of samples i-1, i, i+1, i+2 at fraction u of [i, i+1]."""
    u2, u3 = u * u, u * u * u
    return np.stack([
        -0.5 * u3 + u2 - 0.5 * u,
        1.5 * u3 - 2.5 * u2 + 1.0,
        -1.5 * u3 + 2.0 * u2 + 0.5 * u,
        0.5 * u3 - 0.5 * u2,
    ], axis=1)


def _interpolate(block: np.ndarray, timestamps: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Catmull-Rom interpolation of a (C, T) block at ``times`` -> (C, N) (NaN propagates from used samples)."""
    t = len(timestamps)
    if t == 1:
        return np.repeat(block[:, :1], len(times), axis=1)
    i = np.clip(np.searchsorted(timestamps, times, side="right") - 1, 0, t - 2)
    u = (times - timestamps[i]) / (timestamps[i + 1] - timestamps[i])
    w = _cubic_weights(u)
    # At the ends the outer neighbour is missing: fall back to linear weights there.
    ends = (i == 0) | (i >= t - 2)
    w[ends] = np.stack([np.zeros(ends.sum()), 1 - u[ends], u[ends], np.zeros(ends.sum())], axis=1)
    idx = np.stack([np.clip(i - 1, 0, t - 1), i, i + 1, np.clip(i + 2, 0, t - 1)], axis=1)
    out = np.zeros((block.shape[0], len(times)), dtype=block.dtype)
    w = w.astype(block.dtype)
    for k in range(4):
        used = w[:, k] != 0
        # 0 * NaN must not poison a sample whose weight is exactly zero.
        term = np.where(used[None, :], block[:, idx[:, k]], 0.0)
        out += w[None, :, k] * term
    return out


def resample_positions(positions: np.ndarray, timestamps: np.ndarray, rate_out: float,
                       rate_in: float | None = None, cutoff_fraction: float = CUTOFF_FRACTION
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Resample a clip's (T, M, 3) positions; returns ((N, M, 3) float32, (N,) output times)."""
    if rate_out <= 0:
        raise MaaipError(f"output rate must be positive, got {rate_out}")
    timestamps = np.asarray(timestamps, dtype=np.float64)
    if len(timestamps) != positions.shape[0] or len(timestamps) == 0:
        raise ValueError("resample_positions: one timestamp per frame needed")
    if rate_in is None:
        rate_in = (len(timestamps) - 1) / (timestamps[-1] - timestamps[0]) if len(timestamps) > 1 else rate_out
    times = output_times(timestamps, rate_out)
    sos = lowpass_sos(rate_in, rate_out, cutoff_fraction)
    padlen = edge_padding(rate_in, rate_out, cutoff_fraction)
    t, m, _ = positions.shape
    flat = positions.reshape(t, m * 3)
    out = np.empty((m * 3, len(times)), dtype=np.float32)
    for c in range(0, m * 3, _COLUMNS_PER_BLOCK):
        cols = flat[:, c:c + _COLUMNS_PER_BLOCK]
        # Work relative to each column's median: float32 then loses nothing that matters.
        offset = cols[0].copy()
        if np.isnan(offset).any():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column: offset 0
                offset = np.nan_to_num(np.nanmedian(cols, axis=0))
        block = np.ascontiguousarray((cols - offset).T, dtype=np.float32)
        filtered = _filter_block(block, sos, padlen)
        out[c:c + _COLUMNS_PER_BLOCK] = _interpolate(filtered, timestamps, times) + offset[:, None]
    return np.ascontiguousarray(out.T).reshape(len(times), m, 3), times


def resample_rotations(quaternions: np.ndarray, timestamps: np.ndarray, rate_out: float,
                       rate_in: float | None = None, cutoff_fraction: float = CUTOFF_FRACTION) -> np.ndarray:
    """Resample (T, J, 4) unit quaternions (w, x, y, z) to (N, J, 4) float32 with slerp."""
    timestamps = np.asarray(timestamps, dtype=np.float64)
    q = np.array(quaternions, dtype=np.float64)
    t, j, _ = q.shape
    if rate_in is None:
        rate_in = (t - 1) / (timestamps[-1] - timestamps[0]) if t > 1 else rate_out
    times = output_times(timestamps, rate_out)
    # Sign continuity: q and -q are one rotation; pick the sign closest to the previous sample.
    for k in range(1, t):
        flip = np.einsum("jc,jc->j", q[k], q[k - 1]) < 0
        q[k, flip] *= -1
    sos = lowpass_sos(rate_in, rate_out, cutoff_fraction)
    if sos is not None and t > 1:
        padlen = edge_padding(rate_in, rate_out, cutoff_fraction)
        block = np.ascontiguousarray(q.reshape(t, j * 4).T)
        q = _filter_block(block, sos, padlen).T.reshape(t, j, 4).astype(np.float64)
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    out = np.empty((len(times), j, 4), dtype=np.float32)
    for k in range(j):
        if t == 1:
            out[:, k] = q[0, k]
            continue
        rot = Rotation.from_quat(q[:, k][:, [1, 2, 3, 0]])  # scipy's order is (x, y, z, w)
        xyzw = Slerp(timestamps, rot)(np.clip(times, timestamps[0], timestamps[-1])).as_quat()
        out[:, k] = xyzw[:, [3, 0, 1, 2]]
    return out
