"""Two-actor refinement: no interpenetration of the two humanoids' geoms, real touches kept.

Every geom of the MJCF is a swept sphere here: a capsule is its segment and radius, a sphere a
zero-length segment, a box (the feet) the capsule along its long axis with its smallest half
size as radius. For geoms i of actor A and j of actor B, with closest segment points c_i, c_j,

    depth_ij = r_i + r_j − |c_i − c_j|

and the refinement adds the residual √w_c · max(0, depth_ij − tol_ij) for the deepest pairs of
each frame (``PAIRS_PER_FRAME``). ``tol`` is 0, except for pairs with a glove (the hand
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
from maaip.sim.humanoid import BODY_NAMES, humanoid_model

GLOVE_TOLERANCE = 0.01  # m
CONTACT_WEIGHT = 200.0
PAIRS_PER_FRAME = 8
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
    geoms = swept_spheres()
    a0, a1 = world_segments(kin_a, geoms)
    b0, b1 = world_segments(kin_b, geoms)
    ca, cb = closest_points(a0[:, :, None], a1[:, :, None], b0[:, None], b1[:, None])
    dist = torch.linalg.norm(ca - cb, dim=-1)
    radius = torch.as_tensor(geoms.radius, dtype=dist.dtype)
    glove = torch.as_tensor(geoms.glove)
    tol = torch.where(glove[:, None] | glove[None, :], GLOVE_TOLERANCE, 0.0).to(dist.dtype)
    return radius[:, None] + radius[None, :] - dist - tol, ca, cb


def penetration(qpos_a: np.ndarray, qpos_b: np.ndarray, with_tolerance: bool = False) -> np.ndarray:
    """(T,) deepest geom interpenetration between two fighters (m, ≥ 0)."""
    from maaip.data.fk import forward_kinematics_qpos

    depth, _, _ = pair_depths(forward_kinematics_qpos(qpos_a), forward_kinematics_qpos(qpos_b))
    if not with_tolerance:
        geoms = swept_spheres()
        glove = torch.as_tensor(geoms.glove)
        depth = depth + torch.where(glove[:, None] | glove[None, :], GLOVE_TOLERANCE, 0.0).to(depth.dtype)
    return depth.flatten(1).amax(1).clamp_min(0.0).numpy()


def contact_residuals(other: Kinematics, weight: float = CONTACT_WEIGHT):
    """An :data:`~maaip.data.retarget.solve.ExtraResiduals` hook: the deepest pairs against ``other``."""
    geoms = swept_spheres()
    sw = float(np.sqrt(weight))

    def hook(pose: Pose, kin: Kinematics, need_jac: bool):
        other_cast = Kinematics(*(t.to(kin.pos.dtype) for t in (other.pos, other.rot, other.axis, other.anchor)))
        depth, ca, cb = pair_depths(kin, other_cast)
        n_frames, g = depth.shape[0], depth.shape[1]
        k = min(PAIRS_PER_FRAME, g * g)
        top, idx = depth.flatten(1).topk(k, dim=1)
        active = top > 0
        r = sw * top.clamp_min(0.0)
        if not need_jac:
            return r, None
        ia, ib = idx // g, idx % g
        frames = torch.arange(n_frames)[:, None]
        pa, pb = ca[frames, ia, ib], cb[frames, ia, ib]  # (T, k, 3)
        normal = pa - pb
        normal = normal / torch.linalg.norm(normal, dim=-1, keepdim=True).clamp_min(1e-9)
        body = torch.as_tensor(geoms.body)[ia]  # (T, k) — point_jacobian takes one body per point
        jac = _jacobian_varying_bodies(kin, body, pa)  # (T, k, 3, 34)
        jd = -(normal[..., None] * jac).sum(-2)  # ∂depth/∂θ
        return r, sw * jd * active[..., None].to(jd.dtype)

    return hook


def _jacobian_varying_bodies(kin: Kinematics, body: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """point_jacobian with a body per (frame, point): (T, k) bodies, (T, k, 3) points."""
    n_frames, k = body.shape
    out = torch.zeros(n_frames, k, 3, 34, dtype=points.dtype)
    for b in torch.unique(body).tolist():
        mask = body == b
        if mask.any():
            full = point_jacobian(kin, torch.full((k,), b, dtype=torch.long), points)
            out = torch.where(mask[..., None, None], full, out)
    return out


def pose_penetration(pose_a: Pose, pose_b: Pose, with_tolerance: bool = True) -> torch.Tensor:
    """(T,) deepest interpenetration (m, ≥ 0) of two posed fighters (glove tolerance deducted)."""
    depth, _, _ = pair_depths(pose_a.to(torch.float32).kinematics(), pose_b.to(torch.float32).kinematics())
    if not with_tolerance:
        glove = torch.as_tensor(swept_spheres().glove)
        depth = depth + torch.where(glove[:, None] | glove[None, :], GLOVE_TOLERANCE, 0.0).to(depth.dtype)
    return depth.flatten(1).amax(1).clamp_min(0.0)


def refine_pair(targets_a: Targets, pose_a: Pose, targets_b: Targets, pose_b: Pose,
                settings: FitSettings, rounds: int = 3, iterations: int = 6, margin: int = 2) -> tuple[Pose, Pose]:
    """Alternate A against fixed B and B against fixed A (module docstring).

    Only frames that interpenetrate, and ``margin`` frames around them, are solved (frames
    independent there: smoothness is off, the corrections are centimetres); after each solve
    only those frames are checked again."""
    free = FitSettings(**{**settings.__dict__, "smooth_root_pos": 0.0, "smooth_root_rot": 0.0, "smooth_hinges": 0.0})
    pose_a, pose_b = pose_a.clone(), pose_b.clone()
    deep = (pose_penetration(pose_a, pose_b) > 0).numpy()
    for _ in range(rounds):
        for who in (0, 1):
            if not deep.any():
                return pose_a, pose_b
            frames = np.flatnonzero(np.convolve(deep, np.ones(2 * margin + 1), mode="same") > 0)
            idx = torch.as_tensor(frames)
            mover, fixed = (pose_a, pose_b) if who == 0 else (pose_b, pose_a)
            targets = targets_a if who == 0 else targets_b
            solver = Solver(free, contact_residuals(fixed.take(idx).kinematics()))
            moved = solver.solve(targets.subset(frames), mover.take(idx), iterations).pose
            mover.root_pos[idx], mover.root_rot[idx], mover.hinges[idx] = moved.root_pos, moved.root_rot, moved.hinges
            deep[frames] = (pose_penetration(pose_a.take(idx), pose_b.take(idx)) > 0).numpy()
    return pose_a, pose_b


__all__ = ["GLOVE_TOLERANCE", "SweptSpheres", "closest_points", "contact_residuals", "penetration",
           "pose_penetration", "refine_pair", "swept_spheres"]
