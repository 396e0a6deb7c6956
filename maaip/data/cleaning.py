"""Cleaning of one take: flying-marker detection, gap filling, contact-loss frames, clips.

All actors of a take are cleaned together (they share frames; swaps are between actors).

Per-sample detectors (each yields a (T, M) mask per actor; their union is ``flagged``):

* ``int_wrap`` — the reader's integer wrap-around flags.
* ``speed`` — a flying-marker burst: a jump out followed within ``max_burst_s`` by a jump back in
  roughly the opposite direction (cosine < ``-0.3``), or by the start/end of a gap (a marker
  knocked away in a few fast steps, then lost); the samples between the two are flagged. A step
  ``D(t) = p(t+1) - p(t)`` is a jump when its speed ``|D(t)| * rate > max_speed`` or when it
  differs from both neighbouring steps by more than ``max_jump_accel / rate^2`` (1500 m/s^2:
  3.75 cm at 200 Hz; a glove stopping on impact changes its step on one side only, a jump on
  both). See :func:`jump_edges`.
* ``rigidity`` — for each pair (i, j) of markers of one rigid segment, ``d_ij(t) = |p_i - p_j|``
  against its take median ``m_ij``: the pair is violated when ``|d_ij(t) - m_ij| > tol_ij`` with
  ``tol_ij = max(rigidity_tolerance, rigidity_spread_factor * 1.4826 * MAD_ij)``, MAD being the
  take's median absolute deviation of ``d_ij``. Rigid pairs get the fixed tolerance; pairs that skin
  motion bends (Plug-in-Gait's upper-arm wand against the elbow, the thorax in a tennis serve: 3-4 cm
  in real captures) get a wider one, learnt from the take (rare flying samples barely move a MAD).
  A violated run is cut where ``d_ij`` changes by at least ``rigidity_jump * rigidity_tolerance``
  from one frame to the next; only the pieces with a jump (or a gap, or the take's end) at both
  ends count: a flying or swapped marker jumps out and back, while skin stretching during a tennis
  serve bends the Plug-in-Gait upper-arm pair by 4 cm over a fifth of a second. Distances only see
  the part of a displacement along the pairs (a pelvis marker lifted 6 cm changes its horizontal
  pairs by < 1 cm); the jump test of ``speed`` covers the rest when the displacement is sudden.
  A marker with >= 2 valid partners is flagged when more than half of its pairs are violated (the
  outlier breaks all its pairs, the others only the one with the outlier). With one valid partner
  the culprit is the marker with the larger discontinuity at the start and end of the violated run,
  ``|p(s) - 2 p(s-1) + p(s-2)| + |p(e-1) - 2 p(e) + p(e+1)|`` (a smooth motion has a tiny second
  difference, a label jump does not); when neither stands out (ratio < 2) both are flagged.
* ``swap`` — a marker of one actor closer than ``coincidence_distance`` to a marker of another actor
  (two real markers cannot overlap: their centres are a marker diameter apart). Of the two coinciding
  markers the one with the larger rigidity deviation is flagged (both when tied). A sample flagged by
  another detector while within ``swap_distance`` of the other actor is reported as a swap too.

Flagged runs are widened by ``flag_margin_s`` and become gaps. Gaps of at most ``max_gap_s`` with
valid samples on both sides are filled with the cubic through two samples on each side (fewer
samples: lower degree). Remaining gaps of a marker whose segment has >= 3 other markers seen are
rebuilt from them as a rigid body (:func:`fill_rigid`, any length; ``rigid_fill``). A frame where
the *key* markers of an actor fail is dropped for every actor (the actors stay synchronous):
``contact_loss`` when a detector caused it (widened by ``contact_margin_s``), ``long_gap`` for an
occlusion. Key markers fail (``contact_rule``):

* ``"body"`` (default): when some humanoid body loses all its key markers (the body can no longer be
  fitted; a glove with one marker left still can);
* ``"marker"``: as soon as one key marker has no data.

Joint takes (BVH) are not screened by these detectors, but a converter's reference pose is dropped
(:func:`leading_reference_frames`): MotionBuilder-style conversions put a T-pose in front of the motion.

The remaining runs of frames are clips; clips shorter than ``min_clip_s`` are dropped
(``short_clip``). Samples still missing in kept frames stay NaN (no data) in the output.

Key markers default to every present marker (optional ones included: a glove's ``HandIn`` keeps the
hand fittable when ``HandOut`` flies); ``CleaningConfig.key_markers`` restricts them by name. The
markers of a generic actor (no marker set) are each their own "body".
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from maaip.data.actors import Actor

#: Detector names, in the priority used when one sample is flagged by several.
DETECTORS: tuple[str, ...] = ("int_wrap", "swap", "speed", "rigidity")
#: Frame removal reasons of the take report.
FRAME_REASONS: tuple[str, ...] = ("contact_loss", "long_gap", "short_clip")
_OPPOSITE_COSINE = -0.3
_CULPRIT_RATIO = 2.0
_CHUNK = 16384  # frames per block in memory-hungry loops


@dataclass(frozen=True)
class CleaningConfig:
    """Every threshold of the cleaning stage (recorded in takes.h5 with the report)."""

    max_speed: float = 15.0  # m/s; human markers stay below (punch gloves reach 6-13 m/s)
    max_jump_accel: float = 1500.0  # m/s^2; a step differing from both neighbours by > this / rate^2 is a jump
    max_burst_s: float = 0.5  # a jump out and a jump back within this are one flying burst
    rigidity_tolerance: float = 0.03  # m, deviation of an intra-segment distance from its take median
    rigidity_spread_factor: float = 5.0  # wider tolerance for pairs whose distance varies (robust sigmas)
    rigidity_jump: float = 0.5  # a violation counts only with a frame-to-frame jump >= this * tolerance
    coincidence_distance: float = 0.012  # m, closer than a marker diameter: one of the two is a swap
    swap_distance: float = 0.04  # m, a flagged sample this close to the other actor is a swap
    flag_margin_s: float = 0.01  # flagged runs widened by this on each side
    max_gap_s: float = 0.05  # longer gaps are not filled
    contact_margin_s: float = 0.025  # contact-loss frames widened by this on each side
    min_clip_s: float = 1.0  # shorter clips are discarded
    key_markers: tuple[str, ...] | None = None  # None: every present marker
    contact_rule: str = "body"  # "body": a body loses all its key markers; "marker": any key marker
    rigid_fill: bool = True  # rebuild markers of 4+-marker segments from the others (any gap length)
    detect: bool = True  # False: gaps only (BVH joints)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["key_markers"] = list(self.key_markers) if self.key_markers is not None else None
        return d


@dataclass
class CleanedActor:
    """One actor after cleaning, still at the source rate and over all frames of the take."""

    name: str
    labels: list[str]
    positions: np.ndarray  # (T, M, 3): flagged samples removed, short gaps filled
    flagged: np.ndarray  # (T, M) bool: removed by a detector (after widening)
    reasons: dict[str, np.ndarray]  # detector -> (T, M) bool, before widening
    filled: np.ndarray  # (T, M) bool: sample synthesised by the gap fill
    key: np.ndarray  # (M,) bool: key markers


@dataclass
class CleaningResult:
    """The cleaned actors, the frames kept and the report of one take."""

    actors: list[CleanedActor]
    rate: float
    keep: np.ndarray  # (T,) bool, frames inside kept clips
    clips: list[tuple[int, int]]  # [start, stop) frame ranges of the kept clips
    frames_removed: dict[str, int]  # FRAME_REASONS -> frames
    samples_flagged: dict[str, int]  # DETECTORS -> samples (each sample counted once, by priority)
    config: CleaningConfig

    def removed(self, actor: int) -> np.ndarray:
        """(T, M) True where actor ``actor``'s recorded sample does not reach the output as recorded:
        flagged by a detector, or its frame is not in a kept clip."""
        a = self.actors[actor]
        return a.flagged | ~self.keep[:, None]

    def report(self) -> dict[str, Any]:
        return {
            "frames_in": int(self.keep.shape[0]),
            "frames_kept": int(self.keep.sum()),
            "removed": dict(self.frames_removed),
            "flagged_samples": dict(self.samples_flagged),
            "filled_samples": int(sum(int(a.filled.sum()) for a in self.actors)),
            "clips": [[int(s), int(e)] for s, e in self.clips],
        }


# ---------------------------------------------------------------------------- helpers

def runs(mask: np.ndarray) -> np.ndarray:
    """(K, 2) [start, stop) of the runs of True in a 1-D boolean array."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return edges.reshape(-1, 2)


def dilate(mask: np.ndarray, width: int) -> np.ndarray:
    """Widen runs of True by ``width`` samples on each side along axis 0."""
    if width <= 0 or not mask.any():
        return mask.copy()
    count = np.cumsum(np.concatenate([np.zeros((1, *mask.shape[1:]), dtype=np.int64),
                                      mask.astype(np.int64)]), axis=0)
    t = mask.shape[0]
    hi = np.minimum(np.arange(t) + width + 1, t)
    lo = np.maximum(np.arange(t) - width, 0)
    return (count[hi] - count[lo]) > 0


def valid_mask(positions: np.ndarray) -> np.ndarray:
    """(T, M) True where all three coordinates are finite (x + y + z: one cheap pass, no (T, M, 3) temporary)."""
    return np.isfinite(positions[..., 0] + positions[..., 1] + positions[..., 2])


def jump_edges(positions: np.ndarray, rate: float, max_speed: float, max_jump: float) -> np.ndarray:
    """(T-1, M) True on the step t -> t+1 of a marker that is a jump (NaN steps: False).

    With ``D(t) = p(t+1) - p(t)``, a step is a jump when its speed ``|D(t)| * rate > max_speed``, or
    when it differs by more than ``max_jump`` (m) from both neighbouring steps,
    ``min(|D(t) - D(t-1)|, |D(t) - D(t+1)|) > max_jump``: a smooth motion changes its step by
    ``a / rate^2`` at most, a label jump by the jump itself, on both sides.
    """
    t, m, _ = positions.shape
    edge = np.zeros((max(t - 1, 0), m), dtype=bool)
    for s in range(0, t - 1, _CHUNK):
        e = min(s + _CHUNK, t - 1)
        lo, hi = max(s - 1, 0), min(e + 1, t - 1)  # steps lo..hi-1 (one more on each side)
        step = positions[lo + 1:hi + 1] - positions[lo:hi]
        a, b = s - lo, s - lo + (e - s)
        cur = step[a:b]
        with np.errstate(invalid="ignore"):
            fast = np.einsum("tmk,tmk->tm", cur, cur) > (max_speed / rate) ** 2
            prev = step[a - 1:b - 1] if a >= 1 else np.concatenate([np.full((1, m, 3), np.nan), step[:b - 1]])
            nxt = step[a + 1:b + 1] if b + 1 <= len(step) else np.concatenate([step[a + 1:], np.full((1, m, 3), np.nan)])
            dp, dn = cur - prev, cur - nxt
            before = np.einsum("tmk,tmk->tm", dp, dp)
            after = np.einsum("tmk,tmk->tm", dn, dn)
            # A missing neighbour step (take edge or gap) does not veto: the other side decides.
            before = np.where(np.isnan(before), after, before)
            after = np.where(np.isnan(after), before, after)
            jump = np.minimum(before, after) > max_jump ** 2
        edge[s:e] = fast | jump
    return edge


# ---------------------------------------------------------------------------- detectors

def speed_flags(positions: np.ndarray, rate: float, config: CleaningConfig,
                valid: np.ndarray | None = None) -> np.ndarray:
    """(T, M) samples between a jump out and a jump back (module docstring)."""
    t, m, _ = positions.shape
    flags = np.zeros((t, m), dtype=bool)
    if t < 3:
        return flags
    edge = jump_edges(positions, rate, config.max_speed, config.max_jump_accel / rate**2)
    valid = valid_mask(positions) if valid is None else valid
    max_burst = max(1, int(round(config.max_burst_s * rate)))
    for k in np.flatnonzero(edge.any(axis=0)):
        e = np.flatnonzero(edge[:, k])
        p = positions[:, k]
        i = 0
        while i < len(e):
            a = e[i]
            # A return jump soon after, in the opposite direction: a burst a+1..b.
            if i + 1 < len(e) and e[i + 1] - a <= max_burst:
                b = e[i + 1]
                out, back = p[a + 1] - p[a], p[b + 1] - p[b]
                cos = np.dot(out, back) / (np.linalg.norm(out) * np.linalg.norm(back) + 1e-12)
                if cos < _OPPOSITE_COSINE:
                    flags[a + 1:b + 1, k] = True
                    i += 2
                    continue
            # A jump out followed by a gap within the burst length (the marker flies off, maybe in
            # several fast steps, and is then lost)...
            after = valid[a + 1:a + 1 + max_burst + 1, k]
            if not after.all():
                stop = a + 1 + int(np.argmin(after))
                flags[a + 1:stop, k] = True
                i = int(np.searchsorted(e, stop))
                continue
            # ...or a gap shortly before a jump back in.
            before = valid[max(0, a + 1 - max_burst - 1):a + 1, k][::-1]
            prev = e[i - 1] if i > 0 else -1
            if not before.all():
                start = a + 1 - int(np.argmin(before))
                if start > prev + 1:
                    flags[start:a + 1, k] = True
            i += 1
    return flags


def _second_difference(p: np.ndarray, s: int, e: int) -> float:
    """Discontinuity of one marker's (T, 3) trajectory at the edges of run [s, e) (0 when unknown)."""
    total = 0.0
    t = len(p)
    if s >= 2:
        d = p[s] - 2 * p[s - 1] + p[s - 2]
        total += float(np.linalg.norm(d)) if np.isfinite(d).all() else 0.0
    if e + 1 < t and e >= 1:
        d = p[e - 1] - 2 * p[e] + p[e + 1]
        total += float(np.linalg.norm(d)) if np.isfinite(d).all() else 0.0
    return total


@dataclass
class RigidityScore:
    """Largest intra-segment pair deviation of a sample (m; +inf for a marker without valid partner),
    evaluated only where asked (the swap detector needs it at a few coinciding samples)."""

    dev: np.ndarray  # (T, P) |d_ij - m_ij|, NaN where the pair is not measured
    incidence: np.ndarray  # (P, M) 1 where marker m is in pair p

    def __call__(self, frames: np.ndarray, markers: np.ndarray) -> np.ndarray:
        out = np.full(len(frames), np.inf)
        if self.dev.shape[1] == 0:
            return out
        rows = self.dev[frames]  # (K, P)
        member = self.incidence[:, markers].T > 0  # (K, P)
        best = np.where(member & np.isfinite(rows), rows, -np.inf).max(axis=1)
        return np.where(np.isfinite(best), best, np.inf)

    @staticmethod
    def none(m: int, t: int = 0) -> "RigidityScore":
        return RigidityScore(np.zeros((t, 0)), np.zeros((0, m), dtype=np.float32))


def _abrupt_runs(d: np.ndarray, viol: np.ndarray, jump: float) -> np.ndarray:
    """Keep the parts of the violated runs that a flying marker explains: pieces between two jumps.

    A violated run is cut at every frame-to-frame change of ``d`` of at least ``jump``; a piece is
    kept when both its ends are "hard": a jump, a gap, or the take's start or end. A flying or
    swapped marker jumps out and back (or is lost); skin stretching over a joint drifts in and out
    smoothly, and a spike during such a drift keeps only the spike.
    """
    t = len(d)
    keep = np.zeros_like(viol)
    with np.errstate(invalid="ignore"):
        step = np.abs(np.diff(d))
        hard_step = ~(step < jump)  # a jump, or NaN next to a gap
    for s, e in runs(viol):
        cuts = [int(c) for c in s + 1 + np.flatnonzero(hard_step[s:e - 1])]
        bounds = [int(s), *cuts, int(e)]
        left_hard = s == 0 or bool(hard_step[s - 1])
        right_hard = e == t or bool(hard_step[e - 1])
        for k in range(len(bounds) - 1):
            lo_hard = left_hard if k == 0 else True
            hi_hard = right_hard if k == len(bounds) - 2 else True
            if lo_hard and hi_hard:
                keep[bounds[k]:bounds[k + 1]] = True
    return keep


def rigidity_flags(positions: np.ndarray, segments: dict[str, list[int]], config: CleaningConfig
                   ) -> tuple[np.ndarray, RigidityScore]:
    """(T, M) flags and the deviation score of the samples (see the module docstring for the rule)."""
    t, m, _ = positions.shape
    flags = np.zeros((t, m), dtype=bool)
    pairs = [(i, j) for cols in segments.values() for a, i in enumerate(cols) for j in cols[a + 1:]]
    if not pairs or t == 0:
        return flags, RigidityScore.none(m, t)
    first = np.array([i for i, _ in pairs])
    second = np.array([j for _, j in pairs])
    d = np.empty((t, len(pairs)), dtype=np.float32)  # float32: 0.03 um at 1 m, half the memory traffic
    for s in range(0, t, _CHUNK):  # frame blocks: contiguous memory, small temporaries
        block = positions[s:s + _CHUNK]
        diff = np.take(block, first, axis=1) - np.take(block, second, axis=1)
        d[s:s + _CHUNK] = np.sqrt(np.einsum("tpk,tpk->tp", diff, diff))
    ok = np.isfinite(d)
    tol = config.rigidity_tolerance
    stride = max(1, t // 20000)  # the median of a subsample is as good and much cheaper
    median = np.full(len(pairs), np.nan)
    threshold = np.full(len(pairs), np.inf)
    for p in range(len(pairs)):
        col, good = d[::stride, p], ok[::stride, p]
        sample = col[good] if good.sum() >= 2 else d[ok[:, p], p]
        if len(sample) < 2:
            continue
        median[p] = np.median(sample)
        spread = 1.4826 * float(np.median(np.abs(sample - median[p])))
        threshold[p] = max(tol, config.rigidity_spread_factor * spread)
    dev = np.abs(d - median.astype(np.float32))
    with np.errstate(invalid="ignore"):
        viol = dev > threshold.astype(np.float32)  # NaN (unmeasured) compares False
    for p in np.flatnonzero(viol.any(axis=0)):
        viol[:, p] = _abrupt_runs(d[:, p], viol[:, p], config.rigidity_jump * tol)
    usable = ok & np.isfinite(median)
    incidence = np.zeros((len(pairs), m), dtype=np.float32)
    incidence[np.arange(len(pairs)), first] = 1.0
    incidence[np.arange(len(pairs)), second] = 1.0
    n_valid = usable.astype(np.float32) @ incidence
    n_viol = viol.astype(np.float32) @ incidence
    flags |= (n_valid >= 2) & (n_viol * 2 > n_valid)
    # One valid partner: decide by the discontinuity at the edges of the violated run.
    for p in np.flatnonzero(viol.any(axis=0)):
        i, j = int(first[p]), int(second[p])
        single = viol[:, p] & ((n_valid[:, i] == 1) | (n_valid[:, j] == 1))
        for s, e in runs(single):
            di = _second_difference(positions[:, i], s, e)
            dj = _second_difference(positions[:, j], s, e)
            if di > _CULPRIT_RATIO * dj:
                flags[s:e, i] = True
            elif dj > _CULPRIT_RATIO * di:
                flags[s:e, j] = True
            else:
                flags[s:e, i] = True
                flags[s:e, j] = True
    return flags, RigidityScore(dev, incidence)


def _bounding_boxes(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) per-frame min and max over an actor's valid markers (NaN for a frame without any)."""
    # Reducing over the last axis of each coordinate's (T, M) view is several times faster than
    # over the middle axis of (T, M, 3); min/max give NaN when a marker is missing, so those
    # (usually few) frames are redone with the NaN-skipping reductions.
    lo = np.stack([positions[:, :, k].min(axis=1) for k in range(3)], axis=1)
    hi = np.stack([positions[:, :, k].max(axis=1) for k in range(3)], axis=1)
    bad = np.flatnonzero(np.isnan(lo).any(axis=1))
    for s in range(0, len(bad), 4096):
        f = bad[s:s + 4096]
        lo[f] = np.fmin.reduce(positions[f], axis=1)
        hi[f] = np.fmax.reduce(positions[f], axis=1)
    return lo, hi


def _nearest_pair(a: np.ndarray, b: np.ndarray, boxes_a, boxes_b, reach: float):
    """Distance to and index of the nearest marker of the other actor, for both actors.

    Only frames where the two actors' bounding boxes come within ``reach`` are computed (others: inf).
    Returns ``(dist_a, idx_a, dist_b, idx_b)`` with shapes (T, Ma) and (T, Mb).
    """
    t = a.shape[0]
    dist_a, idx_a = np.full((t, a.shape[1]), np.inf), np.zeros((t, a.shape[1]), dtype=np.intp)
    dist_b, idx_b = np.full((t, b.shape[1]), np.inf), np.zeros((t, b.shape[1]), dtype=np.intp)
    (lo_a, hi_a), (lo_b, hi_b) = boxes_a, boxes_b
    close = ((lo_a <= hi_b + reach) & (lo_b <= hi_a + reach)).all(axis=1)  # NaN (no marker): False
    frames = np.flatnonzero(close)
    for s in range(0, len(frames), 512):
        f = frames[s:s + 512]
        diff = a[f][:, :, None, :] - b[f][:, None, :, :]
        d = np.sqrt(np.einsum("tijk,tijk->tij", diff, diff))
        d[~np.isfinite(d)] = np.inf
        idx_a[f] = np.argmin(d, axis=2)
        dist_a[f] = np.take_along_axis(d, idx_a[f][:, :, None], axis=2)[:, :, 0]
        idx_b[f] = np.argmin(d, axis=1)
        dist_b[f] = np.take_along_axis(d, idx_b[f][:, None, :], axis=1)[:, 0, :]
    return dist_a, idx_a, dist_b, idx_b


def swap_flags(positions: list[np.ndarray], scores: list[RigidityScore], config: CleaningConfig
               ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per actor: (coinciding-marker flags, within-swap-distance mask). See the module docstring."""
    n = len(positions)
    flags = [np.zeros(p.shape[:2], dtype=bool) for p in positions]
    near = [np.zeros(p.shape[:2], dtype=bool) for p in positions]
    boxes = [_bounding_boxes(p) for p in positions]
    for x in range(n):
        for y in range(x + 1, n):
            dx, ix, dy, iy = _nearest_pair(positions[x], positions[y], boxes[x], boxes[y], config.swap_distance)
            for me, other, dist, idx in ((x, y, dx, ix), (y, x, dy, iy)):
                near[me] |= dist < config.swap_distance
                coincide = dist < config.coincidence_distance
                if coincide.any():
                    tt, mm = np.nonzero(coincide)
                    mine = scores[me](tt, mm)
                    theirs = scores[other](tt, idx[tt, mm])
                    pick = mine >= theirs
                    flags[me][tt[pick], mm[pick]] = True
    return flags, near


# ---------------------------------------------------------------------------- gap fill

def fill_short_gaps(positions: np.ndarray, max_gap: int, missing: np.ndarray | None = None) -> np.ndarray:
    """Fill, in place, gaps of at most ``max_gap`` samples bounded by data on both sides.

    The fill is the polynomial through up to two valid samples on each side (a cubic with four),
    evaluated at the missing frames. Returns the (T, M) mask of filled samples.
    """
    t, m, _ = positions.shape
    filled = np.zeros((t, m), dtype=bool)
    if max_gap < 1:
        return filled
    missing = ~valid_mask(positions) if missing is None else missing
    for k in np.flatnonzero(missing.any(axis=0)):
        col = missing[:, k]
        for s, e in runs(col):
            if s == 0 or e == t or e - s > max_gap:
                continue
            left = [i for i in (s - 2, s - 1) if i >= 0 and not col[i]]
            right = [i for i in (e, e + 1) if i < t and not col[i]]
            known = np.asarray(left + right)
            xs = known.astype(np.float64)
            ys = positions[known, k]
            target = np.arange(s, e, dtype=np.float64)
            # Lagrange form of the interpolating polynomial through the known samples.
            weights = np.ones((len(target), len(xs)))
            for a in range(len(xs)):
                for b in range(len(xs)):
                    if a != b:
                        weights[:, a] *= (target - xs[b]) / (xs[a] - xs[b])
            positions[s:e, k] = weights @ ys
            filled[s:e, k] = True
    return filled


def fill_rigid(positions: np.ndarray, segments: dict[str, list[int]], valid: np.ndarray) -> np.ndarray:
    """Fill, in place, samples of a marker missing while the >= 3 other markers of its segment are seen.

    The segment's shape is taken from a reference frame where all its markers are seen (the frame
    whose pair distances are closest to their take medians); at each frame to fill, the rigid motion
    ``(R, x)`` taking the other markers from the reference to the frame (least squares, Kabsch:
    SVD of their cross-covariance) carries the missing marker's reference position. Any gap length.
    Returns the (T, M) mask of filled samples; ``valid`` is updated.
    """
    filled = np.zeros(valid.shape, dtype=bool)
    for cols in segments.values():
        if len(cols) < 4:
            continue
        cols = np.asarray(cols)
        seg_valid = valid[:, cols]
        complete = np.flatnonzero(seg_valid.all(axis=1))
        if len(complete) == 0:
            continue
        sample = complete[:: max(1, len(complete) // 2000)]
        shape = positions[sample][:, cols]  # (S, k, 3)
        dist = np.linalg.norm(shape[:, :, None] - shape[:, None, :], axis=3)
        ref_frame = sample[int(np.argmin(np.abs(dist - np.median(dist, axis=0)).sum(axis=(1, 2))))]
        reference = positions[ref_frame, cols]  # (k, 3)
        for a in range(len(cols)):
            others = np.delete(np.arange(len(cols)), a)
            frames = np.flatnonzero(~seg_valid[:, a] & seg_valid[:, others].all(axis=1))
            if len(frames) == 0:
                continue
            src = reference[others]  # (k-1, 3)
            dst = positions[frames][:, cols[others]]  # (F, k-1, 3)
            src_c, dst_c = src.mean(axis=0), dst.mean(axis=1)
            h = np.einsum("ki,fkj->fij", src - src_c, dst - dst_c[:, None])
            u, _, vt = np.linalg.svd(h)
            sign = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", vt.transpose(0, 2, 1), u.transpose(0, 2, 1))))
            vt[:, 2] *= sign[:, None]  # a proper rotation, no reflection
            rot = np.einsum("fij,fjk->fik", vt.transpose(0, 2, 1), u.transpose(0, 2, 1))
            positions[frames, cols[a]] = np.einsum("fij,j->fi", rot, reference[a] - src_c) + dst_c
            filled[frames, cols[a]] = True
            valid[frames, cols[a]] = True
    return filled


# ---------------------------------------------------------------------------- the stage

#: A leading pose is a reference pose when some joint leaves it by more than this (m, relative to
#: the root) in one frame...
REFERENCE_JUMP_M = 0.25
#: ...and by this many times the next frame's step and the clip's median step.
REFERENCE_JUMP_RATIO = 10.0
#: Reference poses are looked for among this many leading frames only.
MAX_REFERENCE_FRAMES = 5


def leading_reference_frames(positions: list[np.ndarray], root: int = 0) -> tuple[int, float]:
    """How many leading frames of joint trajectories are a reference pose, and the jump out of it (m).

    ``positions``: one (T, J, 3) array per file of a take (one timeline). With the step
    ``s_k = max_j |r_j(k+1) - r_j(k)|`` of the root-relative joints ``r_j = p_j - p_root``, frames
    ``0..k`` are a reference pose when ``s_k > REFERENCE_JUMP_M``, ``s_k > REFERENCE_JUMP_RATIO``
    times both ``s_k+1`` and the median step, and the frames before ``k`` hold still (each step
    below the median): a T-pose held, then a jump into the motion that goes on smoothly. A fast
    punch moves a glove 0.3 m a frame at 30 Hz too, but over several frames, not one.
    """
    frames, jump = 0, 0.0
    for p in positions:
        if len(p) < 4:  # three steps at least: one out of the pose, the next, a median
            continue
        rel = p - p[:, root : root + 1]
        steps = np.nanmax(np.linalg.norm(np.diff(rel, axis=0), axis=-1), axis=1)
        median = float(np.nanmedian(steps))
        for k in range(min(MAX_REFERENCE_FRAMES, len(steps) - 1)):
            big = steps[k] > max(REFERENCE_JUMP_M, REFERENCE_JUMP_RATIO * max(steps[k + 1], median))
            if big:
                if k + 1 > frames:
                    frames, jump = k + 1, float(steps[k])
                break
            if steps[k] > median:
                break
    return frames, jump


def _key_mask(actor: Actor, config: CleaningConfig) -> np.ndarray:
    if config.key_markers is not None:
        wanted = {n.lower() for n in config.key_markers}
        return np.array([label.lower() in wanted for label in actor.labels], dtype=bool)
    return np.ones(len(actor.labels), dtype=bool)


def _key_groups(actor: Actor, key: np.ndarray) -> list[np.ndarray]:
    """Column groups of key markers per humanoid body (one group per marker for a generic actor)."""
    if actor.markerset is None:
        return [np.array([i]) for i in np.flatnonzero(key)]
    groups: dict[str, list[int]] = {}
    for i in np.flatnonzero(key):
        groups.setdefault(actor.markerset.marker(actor.labels[i]).body, []).append(int(i))
    return [np.array(v) for v in groups.values()]


def _frames(seconds: float, rate: float) -> int:
    return int(round(seconds * rate))


def clean_take(actors: list[Actor], rate: float, config: CleaningConfig | None = None) -> CleaningResult:
    """Clean the actors of one take together (module docstring). Actor positions are modified in place."""
    config = config or CleaningConfig()
    if not actors:
        raise ValueError("clean_take needs at least one actor")
    t = actors[0].positions.shape[0]
    reasons: list[dict[str, np.ndarray]] = []
    scores: list[RigidityScore] = []
    valids: list[np.ndarray] = []
    for a in actors:
        r: dict[str, np.ndarray] = {}
        shape = a.positions.shape[:2]
        valid = valid_mask(a.positions)
        if (~valid & np.isfinite(a.positions[..., 0])).any():
            a.positions[~valid] = np.nan  # a sample with one NaN coordinate is no sample
        valids.append(valid)
        r["int_wrap"] = a.flags.get("int_wrap", np.zeros(shape, dtype=bool)).astype(bool)
        if config.detect:
            r["speed"] = speed_flags(a.positions, rate, config, valid)
            r["rigidity"], score = rigidity_flags(a.positions, a.segments(), config)
        else:
            r["speed"] = np.zeros(shape, dtype=bool)
            r["rigidity"], score = np.zeros(shape, dtype=bool), RigidityScore.none(shape[1], shape[0])
        reasons.append(r)
        scores.append(score)
    if config.detect and len(actors) > 1:
        coincide, near = swap_flags([a.positions for a in actors], scores, config)
        for r, c, n in zip(reasons, coincide, near):
            others = r["int_wrap"] | r["speed"] | r["rigidity"]
            r["swap"] = c | (n & others)
    else:
        for r, a in zip(reasons, actors):
            r["swap"] = np.zeros(a.positions.shape[:2], dtype=bool)

    samples_flagged = {d: 0 for d in DETECTORS}
    cleaned: list[CleanedActor] = []
    margin = _frames(config.flag_margin_s, rate)
    max_gap = _frames(config.max_gap_s, rate)
    contact = np.zeros(t, dtype=bool)
    occluded = np.zeros(t, dtype=bool)
    for a, r, valid in zip(actors, reasons, valids):
        seen = np.zeros(a.positions.shape[:2], dtype=bool)
        for d in DETECTORS:
            samples_flagged[d] += int((r[d] & ~seen).sum())
            seen |= r[d]
        flagged = dilate(seen, margin) & valid if seen.any() else seen
        if flagged.any():
            a.positions[flagged] = np.nan
            valid &= ~flagged
        filled = fill_short_gaps(a.positions, max_gap, ~valid)
        valid |= filled
        if config.rigid_fill:
            filled |= fill_rigid(a.positions, a.segments(), valid)
        key = _key_mask(a, config)
        if config.contact_rule == "marker":
            groups = [np.array([i]) for i in np.flatnonzero(key)]
        elif config.contact_rule == "body":
            groups = _key_groups(a, key)
        else:
            raise ValueError(f"contact_rule must be 'body' or 'marker', got {config.contact_rule!r}")
        for cols in groups:
            lost = ~valid[:, cols].any(axis=1)
            occluded |= lost
            contact |= lost & flagged[:, cols].any(axis=1)
        cleaned.append(CleanedActor(a.name, list(a.labels), a.positions, flagged, r, filled, key))

    contact = dilate(contact, _frames(config.contact_margin_s, rate))
    occluded &= ~contact
    drop = contact | occluded
    keep = ~drop
    clips: list[tuple[int, int]] = []
    short = 0
    min_clip = max(1, _frames(config.min_clip_s, rate))
    for s, e in runs(keep):
        if e - s >= min_clip:
            clips.append((int(s), int(e)))
        else:
            keep[s:e] = False
            short += int(e - s)
    frames_removed = {"contact_loss": int(contact.sum()), "long_gap": int(occluded.sum()), "short_clip": short}
    return CleaningResult(cleaned, float(rate), keep, clips, frames_removed, samples_flagged, config)
