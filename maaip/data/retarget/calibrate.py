"""Per-actor calibration: size relative to the humanoid, floor height, marker offsets.

* Scale. Distances between two targets that no joint of the humanoid can change (points on one
  body, or a point and the next joint centre...) are *segment lengths*. They are found by
  sampling random poses within the joint limits and keeping target pairs whose model distance
  varies by less than ``INVARIANT_CV`` (coefficient of variation) and exceeds ``MIN_SEGMENT``.
  The actor's scale is the median over those pairs of model length / measured length, each
  measured length being the median over well-tracked frames. A take's world scale is the
  geometric mean of its actors' scales, so both fighters keep their spacing and reach relations.
* Floor. Marker takes: a low percentile over the calibration fits' frames of the lowest foot-sole
  corner (:func:`floor_from_pose`). Joint takes (no calibration fit): a target on a foot stands
  ``h`` above the sole in the standing pose; with the foot flat, ``z − h / s`` is the floor
  height, larger whenever the foot is lifted, so the floor is a low percentile of it.
* Offsets. After a fit of well-tracked frames, each marker's mean position in its body's frame
  replaces its nominal offset (moved at most ``MAX_OFFSET_SHIFT``); two rounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from maaip.data.fk import DTYPE, body_points, forward_kinematics
from maaip.data.retarget.solve import (
    FitSettings,
    Pose,
    Solver,
    Targets,
    foot_corners,
    initial_pose,
    screened_multistart,
)
from maaip.sim.humanoid import BODY_NAMES, joint_ranges, standing_qpos

INVARIANT_CV = 0.02
MIN_SEGMENT = 0.08  # m
MAX_OFFSET_SHIFT = 0.08  # m (real placements differ: thigh and shin markers by several cm)
FLOOR_PERCENTILE = 3.0  # marker heights (feet are lifted most of a take: a low percentile)
#: Fitted soles: one of a fighter's feet is down nearly all the time, so the lowest sole corner
#: of a frame is on the floor in most frames; a quartile rather than a low percentile keeps
#: marker noise (a few mm per frame, both ways) from biasing the floor low.
POSE_FLOOR_PERCENTILE = 25.0
N_POSE_SAMPLES = 256
N_CALIBRATION_FRAMES = 60


@dataclass
class Calibration:
    """What calibration found for one actor (lengths in the source's metres)."""

    scale: float  # humanoid length / actor length (median over segments)
    n_segments: int
    offsets: np.ndarray | None = None  # (M, 3) refined body-frame offsets (humanoid metres)


def segment_pairs(body: np.ndarray, local: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Target pairs (P, 2) whose distance no pose changes, and their model lengths (P,)."""
    body, local = np.asarray(body, dtype=np.int64), np.asarray(local, dtype=np.float64)
    return _segment_pairs(body.tobytes(), local.tobytes(), len(body), seed)


@lru_cache(maxsize=16)  # every actor with the same marker set asks the same question
def _segment_pairs(body_bytes: bytes, local_bytes: bytes, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    body = np.frombuffer(body_bytes, dtype=np.int64).copy()
    local = np.frombuffer(local_bytes, dtype=np.float64).reshape(n, 3).copy()
    rng = np.random.default_rng(seed)
    lo, hi = joint_ranges().T
    hinges = torch.as_tensor(rng.uniform(lo, hi, (N_POSE_SAMPLES, 28)), dtype=DTYPE)
    kin = forward_kinematics(torch.zeros(N_POSE_SAMPLES, 3, dtype=DTYPE),
                             torch.eye(3, dtype=DTYPE).expand(N_POSE_SAMPLES, 3, 3), hinges)
    pts = body_points(kin, torch.as_tensor(body), torch.as_tensor(local, dtype=DTYPE)).numpy()
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)  # (S, M, M)
    mean, std = d.mean(0), d.std(0)
    i, j = np.triu_indices(len(body), 1)
    keep = (mean[i, j] > MIN_SEGMENT) & (std[i, j] < INVARIANT_CV * mean[i, j])
    pairs, lengths = np.stack([i[keep], j[keep]], axis=1), mean[i, j][keep]
    pairs.flags.writeable = lengths.flags.writeable = False  # cached: shared by every caller
    return pairs, lengths


def well_tracked(valid: np.ndarray, limit: int = N_CALIBRATION_FRAMES) -> np.ndarray:
    """Indices of up to ``limit`` frames with the most valid targets, spread over the take."""
    count = valid.sum(1)
    if count.max() == 0:
        return np.zeros(0, dtype=int)
    good = np.flatnonzero(count >= max(3, np.percentile(count, 50)))
    if len(good) > limit:
        good = good[np.linspace(0, len(good) - 1, limit).round().astype(int)]
    return good


def estimate_scale(positions: np.ndarray, body: np.ndarray, local: np.ndarray) -> Calibration:
    """Actor scale from segment lengths (module docstring); positions (T, M, 3), NaN = missing."""
    pairs, model_len = segment_pairs(body, local)
    valid = np.isfinite(positions).all(-1)
    frames = well_tracked(valid, 2000)
    ratios = []
    for (i, j), length in zip(pairs, model_len):
        both = frames[valid[frames, i] & valid[frames, j]]
        if len(both) < 1:
            continue
        measured = np.median(np.linalg.norm(positions[both, i] - positions[both, j], axis=-1))
        if measured > 1e-6:
            ratios.append(length / measured)
    if not ratios:
        raise ValueError("no segment of the humanoid is measured by the targets; cannot estimate the scale")
    return Calibration(float(np.median(ratios)), len(ratios))


def target_heights(body: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(M,) height of each target above the soles in the standing pose (NaN off the feet)."""
    qpos = torch.as_tensor(standing_qpos(), dtype=DTYPE)
    from maaip.data.fk import quat_to_matrix

    kin = forward_kinematics(qpos[None, :3], quat_to_matrix(qpos[None, 3:7]), qpos[None, 7:])
    z = body_points(kin, torch.as_tensor(body), torch.as_tensor(local, dtype=DTYPE))[0, :, 2].numpy()
    fb, fl = foot_corners()
    sole = float(body_points(kin, fb, fl)[0, :, 2].min())
    feet = np.isin(body, [BODY_NAMES.index("right_foot"), BODY_NAMES.index("left_foot")])
    return np.where(feet, z - sole, np.nan)


def estimate_floor(positions: np.ndarray, body: np.ndarray, local: np.ndarray, scale: float) -> float | None:
    """Floor height (source metres) from the foot targets, or None if no foot is tracked."""
    h = target_heights(body, local)
    feet = np.flatnonzero(np.isfinite(h))
    if len(feet) == 0:
        return None
    est = positions[:, feet, 2] - h[feet] / scale
    est = est[np.isfinite(est)]
    return float(np.percentile(est, FLOOR_PERCENTILE)) if len(est) else None


def refine_offsets(targets: Targets, nominal: np.ndarray, settings: FitSettings, rounds: int = 2,
                   frames: np.ndarray | None = None) -> tuple[np.ndarray, float | None]:
    """Refined body-frame offsets (M, 3) from fits of well-tracked frames (module docstring),
    and the floor height seen by those fits (:func:`floor_from_pose`; None without frames)."""
    valid = (targets.weight > 0).numpy()
    if frames is None:
        frames = well_tracked(valid)
    if len(frames) == 0:
        return nominal.copy(), None
    sub = targets.subset(frames)
    free = Solver(FitSettings(**{**settings.__dict__, "smooth_root_pos": 0.0, "smooth_root_rot": 0.0,
                                 "smooth_hinges": 0.0}))
    offsets = nominal.copy()
    pose: Pose | None = None
    for _ in range(rounds):
        sub = Targets(sub.body, torch.as_tensor(offsets), sub.position, sub.weight)
        start = initial_pose(sub) if pose is None else pose
        if pose is None:
            start = screened_multistart(free, sub, start)
        pose = free.solve(sub, start, 20).pose
        kin = pose.kinematics()
        b = sub.body
        rel = sub.position - kin.pos[:, b]  # (F, M, 3)
        local = (kin.rot[:, b].transpose(-1, -2) @ rel[..., None])[..., 0].numpy()
        w = sub.weight.numpy()
        has = w.sum(0) > 0
        mean = (local * w[..., None]).sum(0) / np.maximum(w.sum(0), 1e-12)[:, None]
        shift = mean - nominal
        norm = np.linalg.norm(shift, axis=1, keepdims=True)
        shift = np.where(norm > MAX_OFFSET_SHIFT, shift * MAX_OFFSET_SHIFT / np.maximum(norm, 1e-12), shift)
        offsets = np.where(has[:, None], nominal + shift, nominal)
    return offsets, floor_from_pose(pose)


def floor_from_pose(pose: Pose) -> float:
    """Floor height under fitted poses: a low percentile over frames of the lowest sole corner
    (robust to feet that are rarely flat, which the marker-height estimate is not)."""
    body, local = foot_corners()
    z = body_points(pose.kinematics(), body, local)[..., 2].amin(1).numpy()
    return float(np.percentile(z, POSE_FLOOR_PERCENTILE))
