"""Two-actor refinement: no interpenetration of the two humanoids' geoms, real touches kept.

Every geom of the MJCF is a swept sphere here: a capsule is its segment and radius, a sphere a
zero-length segment, a box (the feet) the capsule along its long axis with its smallest half
size as radius. For geoms i of actor A and j of actor B, with closest segment points c_i, c_j,

    depth_ij = r_i + r_j − |c_i − c_j|

and the refinement adds the residual √w_c · max(0, depth_ij − tol_ij − allowance_t) for the
deepest pairs of each frame (``PAIRS_PER_FRAME``; allowance_t is half the frame's depth in the
first solve, so that both actors move, and 0 after), plus √w_a · (q − q_unrefined) on the
hinges (``ANCHOR_WEIGHT``). ``tol`` is 0, except for pairs with a glove (the hand
spheres): those may overlap ``GLOVE_TOLERANCE`` — a punch that lands stays a touch, it is not
pushed off its target, only kept from sinking in. Jacobian (closest points held fixed):
∂depth/∂θ_A = −nᵀ J_A(c_i), n = (c_i − c_j)/|c_i − c_j|. The two actors are refined in turn
(A against the fixed B, then B against the new A), each solve keeping its marker targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from maaip.data.fk import Kinematics, point_jacobian
from maaip.data.retarget.solve import FitSettings, Pose, Solver, Targets
from maaip.sim.humanoid import BODY_NAMES, DAMAGE_BODIES, humanoid_model

GLOVE_TOLERANCE = 0.01  # m
CONTACT_WEIGHT = 200.0
PAIRS_PER_FRAME = 8
#: Frames interpenetrating less than this (m, glove tolerance deducted) are left as they are.
REFINE_DEPTH = 0.005
#: Pull of every hinge towards its unrefined angle (per rad²): the refinement has no smoothness,
#: so without it a limb whose markers are missing in a frame is free to swing out of the overlap
#: through any far configuration (measured: a hand 0.7 m off in 2 of 7,200 noisy actor-frames).
ANCHOR_WEIGHT = 0.1
#: Pairs farther apart than this (m) in every frame of a refinement are not tested in its solve.
CANDIDATE_MARGIN = 0.08
_SPHERE, _CAPSULE, _BOX = 2, 3, 6  # mujoco.mjtGeom values (maaip.data does not import mujoco)


@dataclass(frozen=True)
class SweptSpheres:
    """Geoms as segments: body (G,), ends a, b (G, 3) in the body frame, radius (G,), glove (G,)."""

    body: np.ndarray
    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    glove: np.ndarray
    names: tuple[str, ...]


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@lru_cache(maxsize=1)
def swept_spheres() -> SweptSpheres:
    """The fighter's geoms (from the compiled MJCF) as swept spheres."""
    model = humanoid_model()
    body, a, b, radius, glove, names = [], [], [], [], [], []
    for g in range(model.ngeom):
        bname = model.body(int(model.geom_bodyid[g])).name
        if bname not in BODY_NAMES:
            continue
        pos, rot, size = model.geom_pos[g], _quat_matrix(model.geom_quat[g]), model.geom_size[g]
        kind = int(model.geom_type[g])
        if kind == _SPHERE:
            ends, r = (pos, pos), size[0]
        elif kind == _CAPSULE:
            half = rot @ np.array([0.0, 0.0, size[1]])
            ends, r = (pos - half, pos + half), size[0]
        elif kind == _BOX:
            axis = int(np.argmax(size))
            r = float(np.min(size))
            half = np.zeros(3)
            half[axis] = size[axis] - r
            ends = (pos - rot @ half, pos + rot @ half)
        else:
            raise RuntimeError(f"geom {model.geom(g).name!r}: type {kind} is not a sphere, capsule or box")
        body.append(BODY_NAMES.index(bname))
        a.append(ends[0])
        b.append(ends[1])
        radius.append(r)
        glove.append(bname.endswith("_hand"))
        names.append(model.geom(g).name)
    return SweptSpheres(np.array(body), np.array(a), np.array(b), np.array(radius), np.array(glove), tuple(names))


def world_segments(kin: Kinematics, geoms: SweptSpheres) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., G, 3) world ends of every geom segment."""
    body = torch.as_tensor(geoms.body)
    rot, pos = kin.rot[..., body, :, :], kin.pos[..., body, :]
    a = pos + (rot @ torch.as_tensor(geoms.a, dtype=pos.dtype)[..., None])[..., 0]
    b = pos + (rot @ torch.as_tensor(geoms.b, dtype=pos.dtype)[..., None])[..., 0]
    return a, b


def closest_points(p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Closest points of segments [p1, q1] and [p2, q2] (batched, degenerate segments allowed)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    eps = 1e-10
    denom = a * e - b * b
    s = torch.where(denom > eps, ((b * f - c * e) / denom.clamp_min(eps)).clamp(0, 1), torch.zeros_like(a))
    t = torch.where(e > eps, (b * s + f) / e.clamp_min(eps), torch.zeros_like(a))
    s_lo = torch.where(a > eps, (-c / a.clamp_min(eps)).clamp(0, 1), torch.zeros_like(a))
    s_hi = torch.where(a > eps, ((b - c) / a.clamp_min(eps)).clamp(0, 1), torch.zeros_like(a))
    s = torch.where(t < 0, s_lo, torch.where(t > 1, s_hi, s))
    t = t.clamp(0, 1)
    return p1 + s[..., None] * d1, p2 + t[..., None] * d2


def pair_depths(kin_a: Kinematics, kin_b: Kinematics) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Depth − tolerance (T, G, G) of every geom pair, and the closest points on A and on B."""
    g = len(swept_spheres().body)
    geom_a, geom_b = torch.arange(g).repeat_interleave(g), torch.arange(g).repeat(g)
    depth, ca, cb = listed_pair_depths(kin_a, kin_b, geom_a, geom_b)
    n = depth.shape[0]
    return depth.reshape(n, g, g), ca.reshape(n, g, g, 3), cb.reshape(n, g, g, 3)


def listed_pair_depths(kin_a: Kinematics, kin_b: Kinematics, geom_a: torch.Tensor, geom_b: torch.Tensor,
                       with_tolerance: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`pair_depths` of the P listed pairs (geom_a[p] of A, geom_b[p] of B) only: (T, P), (T, P, 3) x 2;
    ``with_tolerance=False``: the raw depth r_i + r_j − |c_i − c_j|, no glove allowance deducted."""
    geoms = swept_spheres()
    a0, a1 = world_segments(kin_a, geoms)
    b0, b1 = world_segments(kin_b, geoms)
    ca, cb = closest_points(a0[:, geom_a], a1[:, geom_a], b0[:, geom_b], b1[:, geom_b])
    dist = torch.linalg.norm(ca - cb, dim=-1)
    radius = torch.as_tensor(geoms.radius, dtype=dist.dtype)
    depth = radius[geom_a] + radius[geom_b] - dist
    if with_tolerance:
        depth = depth - pair_tolerance(geom_a, geom_b).to(dist.dtype)
    return depth, ca, cb


def pair_tolerance(geom_a: torch.Tensor, geom_b: torch.Tensor) -> torch.Tensor:
    """(P,) overlap (m) allowed to each listed pair: ``GLOVE_TOLERANCE`` where a glove is involved, else 0."""
    glove = torch.as_tensor(swept_spheres().glove)
    return torch.where(glove[geom_a] | glove[geom_b], GLOVE_TOLERANCE, 0.0)


def candidate_pairs(kin_a: Kinematics, kin_b: Kinematics, margin: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Broad phase: the geom pairs (indices into A's and B's geoms) whose bounding spheres come
    closer than ``margin`` in some frame. No other pair is deeper than −margin in any frame."""
    geoms = swept_spheres()
    a0, a1 = world_segments(kin_a, geoms)
    b0, b1 = world_segments(kin_b, geoms)
    bound = torch.as_tensor(np.linalg.norm(geoms.b - geoms.a, axis=1) / 2 + geoms.radius, dtype=a0.dtype)
    gap = torch.cdist((a0 + a1) / 2, (b0 + b1) / 2) - bound[:, None] - bound[None, :]  # (T, G, G)
    geom_a, geom_b = torch.nonzero((gap < margin).any(0), as_tuple=True)
    return geom_a, geom_b


def deepest(kin_a: Kinematics, kin_b: Kinematics, with_tolerance: bool) -> torch.Tensor:
    """(T,) deepest interpenetration (m, ≥ 0) of two posed fighters over the broad phase's pairs;
    ``with_tolerance``: the glove tolerance deducted."""
    geom_a, geom_b = candidate_pairs(kin_a, kin_b)
    if len(geom_a) == 0:
        return torch.zeros(kin_a.pos.shape[0], dtype=kin_a.pos.dtype)
    depth, _, _ = listed_pair_depths(kin_a, kin_b, geom_a, geom_b, with_tolerance)
    return depth.amax(1).clamp_min(0.0)


def penetration(qpos_a: np.ndarray, qpos_b: np.ndarray, with_tolerance: bool = False) -> np.ndarray:
    """(T,) deepest geom interpenetration between two fighters (m, ≥ 0)."""
    from maaip.data.fk import forward_kinematics_qpos

    return deepest(forward_kinematics_qpos(qpos_a), forward_kinematics_qpos(qpos_b), with_tolerance).numpy()


def contact_residuals(other: Kinematics, pairs: tuple[torch.Tensor, torch.Tensor], weight: float = CONTACT_WEIGHT,
                      allowance: torch.Tensor | None = None, anchor: torch.Tensor | None = None):
    """An :data:`~maaip.data.retarget.solve.ExtraResiduals` hook: the deepest of the candidate
    ``pairs`` (:func:`candidate_pairs`) against ``other``; ``allowance`` (T,): depth (m) each
    frame may keep (the share of the correction left to the other actor); ``anchor`` (T, 28):
    hinge angles the pose is pulled towards (``ANCHOR_WEIGHT``)."""
    geoms = swept_spheres()
    sw = float(np.sqrt(weight))
    sa = float(np.sqrt(ANCHOR_WEIGHT))
    geom_a, geom_b = pairs
    geom_body = torch.as_tensor(geoms.body)[geom_a]

    def hook(pose: Pose, kin: Kinematics, need_jac: bool):
        other_cast = Kinematics(*(t.to(kin.pos.dtype) for t in (other.pos, other.rot, other.axis, other.anchor)))
        n_frames, dtype = kin.pos.shape[0], kin.pos.dtype
        r_parts, j_parts = [], []
        if anchor is not None:
            r_parts.append(sa * (pose.hinges - anchor.to(dtype)))
            if need_jac:
                j = torch.zeros(n_frames, 28, 34, dtype=dtype)
                j[:, :, 6:] = sa * torch.eye(28, dtype=dtype)
                j_parts.append(j)
        if len(geom_a):
            depth, ca, cb = listed_pair_depths(kin, other_cast, geom_a, geom_b)
            k = min(PAIRS_PER_FRAME, depth.shape[1])
            top, idx = depth.topk(k, dim=1)
            if allowance is not None:
                top = top - allowance.to(top.dtype)[:, None]
            active = top > 0
            r_parts.append(sw * top.clamp_min(0.0))
            if need_jac:
                frames = torch.arange(n_frames)[:, None]
                pa, pb = ca[frames, idx], cb[frames, idx]  # (T, k, 3)
                normal = pa - pb
                normal = normal / torch.linalg.norm(normal, dim=-1, keepdim=True).clamp_min(1e-9)
                jac = point_jacobian(kin, geom_body[idx], pa)  # (T, k, 3, 34), a body per (frame, point)
                jd = -(normal[..., None] * jac).sum(-2)  # ∂depth/∂θ
                j_parts.append(sw * jd * active[..., None].to(jd.dtype))
        if not r_parts:
            return torch.zeros(n_frames, 0, dtype=dtype), (torch.zeros(n_frames, 0, 34, dtype=dtype) if need_jac else None)
        r = torch.cat(r_parts, dim=1)
        return r, (torch.cat(j_parts, dim=1) if need_jac else None)

    return hook


def pose_penetration(pose_a: Pose, pose_b: Pose, with_tolerance: bool = True) -> torch.Tensor:
    """(T,) deepest interpenetration (m, ≥ 0) of two posed fighters (glove tolerance deducted)."""
    return deepest(pose_a.to(torch.float32).kinematics(), pose_b.to(torch.float32).kinematics(), with_tolerance)


def refine_pair(targets_a: Targets, pose_a: Pose, targets_b: Targets, pose_b: Pose,
                settings: FitSettings, rounds: int = 3, iterations: int = 6, margin: int = 2) -> tuple[Pose, Pose]:
    """Alternate A against fixed B and B against fixed A (module docstring). The first solve
    removes only half of each frame's depth, so that both actors share the correction (and
    its cost in marker residual) instead of A taking all of it.

    Only frames that interpenetrate deeper than ``REFINE_DEPTH``, and ``margin`` frames around
    them, are solved (frames independent there: smoothness is off, the corrections are
    centimetres); after each solve only those frames are checked again. (On the synthetic
    sparring take the first solve takes the deepest frame from 106 mm to 4 mm; chasing the
    last millimetres tripled the refinement's cost.)"""
    free = FitSettings(**{**settings.__dict__, "smooth_root_pos": 0.0, "smooth_root_rot": 0.0, "smooth_hinges": 0.0})
    pose_a, pose_b = pose_a.clone(), pose_b.clone()
    depth = pose_penetration(pose_a, pose_b)
    deep = (depth > REFINE_DEPTH).numpy()
    for round_ in range(rounds):
        for who in (0, 1):
            if not deep.any():
                return pose_a, pose_b
            frames = np.flatnonzero(np.convolve(deep, np.ones(2 * margin + 1), mode="same") > 0)
            idx = torch.as_tensor(frames)
            mover, fixed = (pose_a, pose_b) if who == 0 else (pose_b, pose_a)
            targets = targets_a if who == 0 else targets_b
            fixed_kin = fixed.take(idx).kinematics()
            pairs = candidate_pairs(mover.take(idx).kinematics(), fixed_kin, CANDIDATE_MARGIN)
            share = 0.5 * depth[idx] if round_ == 0 and who == 0 else None
            solver = Solver(free, contact_residuals(fixed_kin, pairs, allowance=share,
                                                    anchor=mover.hinges[idx].clone()))
            moved = solver.solve(targets.subset(frames), mover.take(idx), iterations).pose
            mover.root_pos[idx], mover.root_rot[idx], mover.hinges[idx] = moved.root_pos, moved.root_rot, moved.hinges
            deep[frames] = (pose_penetration(pose_a.take(idx), pose_b.take(idx)) > REFINE_DEPTH).numpy()
    return pose_a, pose_b


def nearest_glove_gap(kin_a: Kinematics, kin_b: Kinematics) -> torch.Tensor:
    """(T,) smallest surface gap (m; negative: overlap) between A's gloves and B's head, torso and
    pelvis geoms (the bodies damage is counted on); no glove allowance deducted."""
    geoms = swept_spheres()
    gloves = np.flatnonzero(geoms.glove)
    targets = np.flatnonzero(np.isin(geoms.body, [BODY_NAMES.index(b) for b in DAMAGE_BODIES]))
    geom_a = torch.as_tensor(np.repeat(gloves, len(targets)))
    geom_b = torch.as_tensor(np.tile(targets, len(gloves)))
    depth, _, _ = listed_pair_depths(kin_a, kin_b, geom_a, geom_b, with_tolerance=False)
    return -depth.amax(1)


def glove_gap(qpos_a: np.ndarray, qpos_b: np.ndarray) -> np.ndarray:
    """(...,) :func:`nearest_glove_gap` of two fighters' qpos (..., 35)."""
    from maaip.data.fk import forward_kinematics_qpos

    lead = np.shape(qpos_a)[:-1]
    kin_a, kin_b = (forward_kinematics_qpos(np.reshape(q, (-1, 35))) for q in (qpos_a, qpos_b))
    return nearest_glove_gap(kin_a, kin_b).numpy().reshape(lead)


__all__ = ["GLOVE_TOLERANCE", "REFINE_DEPTH", "SweptSpheres", "candidate_pairs", "closest_points", "contact_residuals",
           "deepest", "glove_gap", "nearest_glove_gap", "penetration", "pose_penetration", "refine_pair", "swept_spheres"]
