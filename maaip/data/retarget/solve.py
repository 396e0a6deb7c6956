"""Batched Levenberg-Marquardt fit of the humanoid to point targets, all frames of a clip at once.

Unknowns per frame t: root position p_t, root rotation R_t (updated on the left,
R_t <- exp([ω]x) R_t) and the 28 hinge angles q_t; 34 tangent parameters. The cost is

    E = ½ Σ_t Σ_m w_tm ||x_m(θ_t) − y_tm||²                 point targets (w = 0: missing)
      + ½ w_f Σ_t Σ_c min(z_c(θ_t) − z_floor, 0)²           foot corners never below the floor
      + ½ Σ_t Σ_k s_k ||a_tk||²,  a_t = v_t − v_{t−1}        temporal smoothness (accelerations;
                                                             v_t = θ_{t+1} ⊖ θ_t, rotations by log)
      + ½ ρ Σ_t ||q_t||²                                    a weak pull to the rest pose (unobserved DoF)
      + extra residuals (two-actor interpenetration, :mod:`maaip.data.retarget.contact`)

subject to the model's joint limits (projected: hinges clamped after each step).

The data terms are per frame, so the Gauss-Newton matrix is block diagonal (34 x 34 per frame,
solved batched with ``torch.linalg.solve``). The smoothness term couples neighbouring frames; its
Hessian s·DᵀD (D the second difference) has absolute row sums ≤ 16 s, so adding 16 s I to every
diagonal block majorises it and the Jacobi-style block update (neighbours held at the current
iterate) still decreases the total cost. Each frame keeps its own Marquardt damping λ_t and
accepts its step only when its (majorised) cost drops.

Warm start (:func:`fit`): the root of every frame from a Kabsch fit of the pelvis-rigid targets;
the hinges from keyframes (every ``keyframe_step``-th frame) solved from the rest pose, those
with a badly fitting limb re-solved from ten seeds per limb (:func:`screened_multistart`: a
shoulder or hip started at rest can settle in the wrong Euler basin), then interpolated.
Solved in float32 (one torch thread is the fastest on 2 shared cores).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from maaip.data.fk import (
    DTYPE,
    N_PARAMS,
    Kinematics,
    body_points,
    forward_kinematics,
    point_jacobian,
    pose_to_qpos,
    qpos_to_pose,
    rotvec_to_matrix,
)
from maaip.sim.humanoid import BODY_NAMES, humanoid_model, joint_ranges

#: Foot soles: the four bottom corners of each foot box (body frame), from the MJCF geoms.
FOOT_NAMES: tuple[str, ...] = ("right_foot", "left_foot")

#: A frame whose cost (½ Σ r², m²) drops by less than this per iteration has converged.
ABS_TOLERANCE = 1e-8

#: Extra residual hook: (pose, kinematics, need_jacobian) -> r (T, K), J (T, K, 34) or None.
ExtraResiduals = Callable[["Pose", Kinematics, bool], tuple[torch.Tensor, torch.Tensor | None]]


@dataclass
class Pose:
    """Humanoid poses of T frames: root_pos (T, 3), root_rot (T, 3, 3), hinges (T, 28), float64."""

    root_pos: torch.Tensor
    root_rot: torch.Tensor
    hinges: torch.Tensor

    @classmethod
    def from_qpos(cls, qpos: np.ndarray) -> Pose:
        p, r, h = qpos_to_pose(np.asarray(qpos, dtype=np.float64))
        return cls(p.clone(), r.clone(), h.clone())

    def qpos(self) -> np.ndarray:
        """(T, 35) MuJoCo qpos."""
        return pose_to_qpos(self.root_pos, self.root_rot, self.hinges)

    def kinematics(self) -> Kinematics:
        return forward_kinematics(self.root_pos, self.root_rot, self.hinges)

    def clone(self) -> Pose:
        return Pose(self.root_pos.clone(), self.root_rot.clone(), self.hinges.clone())

    def to(self, dtype: torch.dtype) -> Pose:
        return Pose(self.root_pos.to(dtype), self.root_rot.to(dtype), self.hinges.to(dtype))

    def take(self, frames: torch.Tensor) -> Pose:
        return Pose(self.root_pos[frames], self.root_rot[frames], self.hinges[frames])

    def __len__(self) -> int:
        return int(self.hinges.shape[0])


@dataclass
class Targets:
    """Point targets: point m sits on body ``body[m]`` at body-frame offset ``local[m]``.

    position (T, M, 3) world targets (0 where missing), weight (T, M) (0 where missing).
    """

    body: torch.Tensor
    local: torch.Tensor
    position: torch.Tensor
    weight: torch.Tensor

    @classmethod
    def make(cls, body: np.ndarray, local: np.ndarray, position: np.ndarray,
             weight: np.ndarray | None = None) -> Targets:
        """Build from numpy; NaN targets get weight 0. ``weight`` is (M,) or (T, M)."""
        position = np.asarray(position, dtype=np.float64)
        valid = np.isfinite(position).all(axis=-1)
        w = np.ones(valid.shape) if weight is None else np.broadcast_to(np.asarray(weight, float), valid.shape)
        w = np.where(valid, w, 0.0)
        return cls(torch.as_tensor(np.asarray(body), dtype=torch.long),
                   torch.as_tensor(np.asarray(local, dtype=np.float64)),
                   torch.as_tensor(np.where(valid[..., None], position, 0.0)),
                   torch.as_tensor(w))

    def subset(self, frames: torch.Tensor | np.ndarray) -> Targets:
        frames = torch.as_tensor(frames)
        return Targets(self.body, self.local, self.position[frames], self.weight[frames])

    def to(self, dtype: torch.dtype) -> Targets:
        return Targets(self.body, self.local.to(dtype), self.position.to(dtype), self.weight.to(dtype))


@dataclass(frozen=True)
class FitSettings:
    """Weights of the cost (module docstring); units: targets in m, angles in rad."""

    iterations: int = 30
    #: Smoothness weights s_k on accelerations (per frame², at 30 Hz): root position, root rotation, hinges.
    smooth_root_pos: float = 0.03
    smooth_root_rot: float = 0.002
    smooth_hinges: float = 0.001
    rest: float = 1e-4
    floor_weight: float = 30.0
    #: Floor height (after the world normalisation it is 0); None disables the floor constraint.
    floor: float | None = 0.0
    damping: float = 1e-3
    #: A frame has converged when an undamped step improves its cost by less than this share.
    #: (3e-3 instead of 1e-4 halves the fit's time on the synthetic bench; mean marker RMSE
    #: moved by 0.03 mm and joint error by 0.04 deg.)
    tolerance: float = 3e-3

    def smooth_vector(self, dtype: torch.dtype = DTYPE) -> torch.Tensor:
        return torch.as_tensor([self.smooth_root_pos] * 3 + [self.smooth_root_rot] * 3 + [self.smooth_hinges] * 28,
                               dtype=dtype)


@dataclass
class FitResult:
    pose: Pose
    iterations: int
    cost: torch.Tensor  # (T,) final data cost per frame
    history: list[float] = field(default_factory=list)


def foot_corners() -> tuple[torch.Tensor, torch.Tensor]:
    """Body indices (8,) and body-frame offsets (8, 3) of the foot boxes' bottom corners."""
    model = humanoid_model()
    bodies, points = [], []
    for name in FOOT_NAMES:
        gid = next(g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(name).id)
        centre, half = model.geom_pos[gid], model.geom_size[gid]
        for sx in (-1, 1):
            for sy in (-1, 1):
                bodies.append(BODY_NAMES.index(name))
                points.append(centre + np.array([sx * half[0], sy * half[1], -half[2]]))
    return torch.as_tensor(bodies), torch.as_tensor(np.array(points), dtype=DTYPE)


def matrix_to_rotvec(rot: torch.Tensor) -> torch.Tensor:
    """log of (..., 3, 3) rotations as rotation vectors (angles < π)."""
    trace = rot[..., 0, 0] + rot[..., 1, 1] + rot[..., 2, 2]
    cos = ((trace - 1) / 2).clamp(-1.0, 1.0)
    angle = torch.acos(cos)
    vee = torch.stack([rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0],
                       rot[..., 1, 0] - rot[..., 0, 1]], dim=-1) / 2  # = sinθ · axis
    sin = torch.sin(angle)
    factor = torch.where(sin > 1e-6, angle / sin.clamp_min(1e-12), torch.ones_like(angle))
    return vee * factor[..., None]


def tangent_velocity(pose: Pose) -> torch.Tensor:
    """(T−1, 34) frame-to-frame differences θ_{t+1} ⊖ θ_t in the solver's tangent space."""
    dp = pose.root_pos[1:] - pose.root_pos[:-1]
    dr = matrix_to_rotvec(pose.root_rot[1:] @ pose.root_rot[:-1].transpose(-1, -2))
    dq = pose.hinges[1:] - pose.hinges[:-1]
    return torch.cat([dp, dr, dq], dim=-1)


def smoothness_gradient(pose: Pose, s: torch.Tensor) -> torch.Tensor:
    """(T, 34) gradient of ½ Σ s ||a_t||² w.r.t. each frame's tangent update (neighbours fixed)."""
    n, dtype = len(pose), pose.hinges.dtype
    if n < 3 or not bool((s > 0).any()):
        return torch.zeros(n, N_PARAMS, dtype=dtype)
    v = tangent_velocity(pose)
    a = torch.zeros(n + 2, N_PARAMS, dtype=dtype)
    a[2:n] = v[1:] - v[:-1]  # a_t for t = 1..n-2 stored at t+1
    # ∂a_{t-1}/∂θ_t = +1, ∂a_t/∂θ_t = −2, ∂a_{t+1}/∂θ_t = +1
    return s * (a[0:n] - 2 * a[1:n + 1] + a[2:n + 2])


class Solver:
    """Fits a :class:`Pose` to :class:`Targets` (module docstring)."""

    def __init__(self, settings: FitSettings | None = None, extra: ExtraResiduals | None = None,
                 dtype: torch.dtype = torch.float32):
        self.settings = settings or FitSettings()
        self.extra = extra
        self.dtype = dtype
        ranges = torch.as_tensor(joint_ranges(), dtype=dtype)
        self.lower, self.upper = ranges[:, 0], ranges[:, 1]
        self.foot_body, foot_local = foot_corners()
        self.foot_local = foot_local.to(dtype)

    # residuals ----------------------------------------------------------------------------
    def residuals(self, pose: Pose, targets: Targets, need_jac: bool, kin: Kinematics | None = None
                  ) -> tuple[list[torch.Tensor], list[torch.Tensor | None]]:
        """Per-frame residual blocks r (T, K_i) and, if asked, their Jacobians (T, K_i, 34).

        The rest-pose block has Jacobian None (identity on the hinges, added in closed form).
        ``kin``: the pose's kinematics when already computed.
        """
        kin = pose.kinematics() if kin is None else kin
        st = self.settings
        pts = body_points(kin, targets.body, targets.local)
        sw = targets.weight.sqrt()[..., None]
        r_list = [(sw * (pts - targets.position)).flatten(1)]
        j_list = []
        if need_jac:
            j_list.append(point_jacobian(kin, targets.body, pts, sw[..., 0]).flatten(1, 2))
        if st.floor is not None:
            corners = body_points(kin, self.foot_body, self.foot_local)
            below = (corners[..., 2] - st.floor).clamp(max=0.0)
            r_list.append(np.sqrt(st.floor_weight) * below)
            if need_jac:
                jz = point_jacobian(kin, self.foot_body, corners)[..., 2, :]
                j_list.append(np.sqrt(st.floor_weight) * jz * (below < 0).to(jz.dtype)[..., None])
        if st.rest > 0:  # the rest-pose pull, a plain quadratic, is added in closed form
            r_list.append(np.sqrt(st.rest) * pose.hinges)
            if need_jac:
                j_list.append(None)
        if self.extra is not None:
            r_e, j_e = self.extra(pose, kin, need_jac)
            r_list.append(r_e)
            if need_jac:
                j_list.append(j_e)
        return r_list, j_list

    def cost(self, pose: Pose, targets: Targets, kin: Kinematics | None = None) -> torch.Tensor:
        r_list, _ = self.residuals(pose, targets, False, kin)
        return 0.5 * sum((r * r).sum(1) for r in r_list)

    def normal_equations(self, pose: Pose, targets: Targets, kin: Kinematics | None = None
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-frame cost (T,), JᵀJ (T, 34, 34) and Jᵀr (T, 34) of the per-frame terms."""
        r_list, j_list = self.residuals(pose, targets, True, kin)
        cost = 0.5 * sum((r * r).sum(1) for r in r_list)
        dtype = pose.hinges.dtype
        blocks = [(r, jac) for r, jac in zip(r_list, j_list) if jac is not None]
        h = torch.zeros(len(pose), N_PARAMS, N_PARAMS, dtype=dtype)
        g = torch.zeros(len(pose), N_PARAMS, dtype=dtype)
        for r, jac in blocks:
            jt = jac.transpose(1, 2)
            h.baddbmm_(jt, jac)
            g += (jt @ r[..., None])[..., 0]
        if len(blocks) < len(r_list):  # the rest-pose pull: identity Jacobian on the hinges
            h[:, 6:, 6:] += self.settings.rest * torch.eye(28, dtype=dtype)
            g[:, 6:] += self.settings.rest * pose.hinges
        return cost, h, g

    def apply(self, pose: Pose, step: torch.Tensor) -> Pose:
        """θ ⊕ δ with hinges clamped to their limits."""
        hinges = torch.minimum(torch.maximum(pose.hinges + step[:, 6:], self.lower), self.upper)
        return Pose(pose.root_pos + step[:, :3], rotvec_to_matrix(step[:, 3:6]) @ pose.root_rot, hinges)

    def limb_errors(self, pose: Pose, targets: Targets) -> torch.Tensor:
        """(T, L) weighted squared point residuals of each limb of :func:`limbs`."""
        pts = body_points(pose.kinematics(), targets.body, targets.local)
        sq = targets.weight * ((pts - targets.position) ** 2).sum(-1)  # (T, M)
        out = []
        for bodies, _ in limbs():
            mask = torch.as_tensor(np.isin(targets.body.numpy(), bodies), dtype=sq.dtype)
            out.append((sq * mask).sum(1))
        return torch.stack(out, dim=1)

    # the solve ----------------------------------------------------------------------------
    def solve(self, targets: Targets, init: Pose, iterations: int | None = None) -> FitResult:
        """Levenberg-Marquardt from ``init``. Frames that have converged (relative gain below
        ``tolerance``, or damping grown past 1e4) drop out of later iterations, so the cost
        follows the frames still moving (all frames stay in when an ``extra`` hook is set,
        since hooks see whole clips)."""
        st = self.settings
        targets = targets.to(self.dtype)
        pose = init.to(self.dtype)
        pose.hinges = torch.minimum(torch.maximum(pose.hinges, self.lower), self.upper)
        n = len(pose)
        s = st.smooth_vector(self.dtype)
        majorant = 16.0 * s
        lam = torch.full((n,), st.damping, dtype=self.dtype)
        active = torch.ones(n, dtype=torch.bool)
        history: list[float] = []
        kin = pose.kinematics()
        cost, h, g = self.normal_equations(pose, targets, kin)  # of the active frames (all here)
        cost_all = cost.clone()
        idx = torch.arange(n)
        it = 0
        for it in range(1, (iterations or st.iterations) + 1):
            g_s = smoothness_gradient(pose, s)[idx]
            g = g + g_s
            lam_a = lam[idx]
            diag = torch.diagonal(h, dim1=1, dim2=2)
            h_damped = h + torch.diag_embed(majorant + lam_a[:, None] * (diag + 1e-6))
            chol, info = torch.linalg.cholesky_ex(h_damped)
            if bool((info > 0).any()):  # not positive definite in float32: fall back to LU
                step = -torch.linalg.solve(h_damped, g[..., None])[..., 0]
            else:
                step = -torch.cholesky_solve(g[..., None], chol)[..., 0]
            current = pose.take(idx)
            sub_targets = targets.subset(idx)
            candidate = self.apply(current, step)
            applied = step.clone()
            applied[:, 6:] = candidate.hinges - current.hinges  # what the clamp left of the step
            kin_new = candidate.kinematics()
            cost_new = self.cost(candidate, sub_targets, kin_new)
            smooth_change = (g_s * applied).sum(1) + 0.5 * (majorant * applied * applied).sum(1)
            gain_t = cost - cost_new - smooth_change
            accept = gain_t > 0
            lam[idx] = torch.where(accept, (lam_a * 0.3).clamp_min(1e-7), (lam_a * 10.0).clamp_max(1e8))
            a1 = accept[:, None]
            pose.root_pos[idx] = torch.where(a1, candidate.root_pos, current.root_pos)
            pose.root_rot[idx] = torch.where(a1[..., None], candidate.root_rot, current.root_rot)
            pose.hinges[idx] = torch.where(a1, candidate.hinges, current.hinges)
            for full, new_part in zip((kin.pos, kin.rot, kin.axis, kin.anchor),
                                      (kin_new.pos, kin_new.rot, kin_new.axis, kin_new.anchor)):
                full[idx] = torch.where(accept.reshape(-1, *[1] * (new_part.dim() - 1)), new_part, full[idx])
            cost_all[idx] = torch.where(accept, cost_new, cost)
            gain = float((gain_t * accept).sum())
            total = float(cost_all.sum())
            history.append(total)
            if self.extra is None:
                # a tiny gain counts only from an undamped step (a heavily damped one is tiny too)
                done = (accept & (gain_t <= st.tolerance * cost + ABS_TOLERANCE) & (lam[idx] <= 1e-2)) \
                    | (~accept & (lam[idx] >= 1e6))
                active[idx[done]] = False
                if not bool(active.any()):
                    break
                idx = torch.nonzero(active)[:, 0]
            elif gain <= st.tolerance * max(total, 1e-12) and it > 3:
                break
            sub_kin = Kinematics(kin.pos[idx], kin.rot[idx], kin.axis[idx], kin.anchor[idx])
            cost, h, g = self.normal_equations(pose.take(idx), targets.subset(idx), sub_kin)
        cost = cost_all
        pose.root_rot = orthonormalize(pose.root_rot)
        return FitResult(pose.to(DTYPE), it, cost.to(DTYPE), history)


def orthonormalize(rot: torch.Tensor) -> torch.Tensor:
    """Nearest rotations (SVD) of (..., 3, 3) matrices (float32 drift after many updates)."""
    u, _, vt = torch.linalg.svd(rot)
    return u @ vt


def kabsch(local: np.ndarray, world: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted rigid fits world ≈ R local + t per frame.

    local (K, 3), world (T, K, 3), weight (T, K) (0 = missing). Returns R (T, 3, 3), t (T, 3) and
    ok (T,) — False where fewer than 3 points had weight (those frames copy the nearest good one).
    """
    world = np.where(np.isfinite(world), world, 0.0)
    w = weight / np.maximum(weight.sum(1, keepdims=True), 1e-12)
    mu_l = np.einsum("tk,kd->td", w, local)
    mu_w = np.einsum("tk,tkd->td", w, world)
    cov = np.einsum("tk,tki,tkj->tij", w, world - mu_w[:, None], local[None] - mu_l[:, None])
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    fix = np.ones((len(world), 3))
    fix[:, 2] = d
    rot = (u * fix[:, None, :]) @ vt
    t = mu_w - np.einsum("tij,tj->ti", rot, mu_l)
    ok = (weight > 0).sum(1) >= 3
    if not ok.any():
        raise ValueError("no frame has three pelvis points for the rigid root fit")
    if not ok.all():  # nearest good frame
        good = np.flatnonzero(ok)
        nearest = good[np.abs(np.arange(len(ok))[:, None] - good[None]).argmin(1)]
        rot, t = rot[nearest], t[nearest]
    return rot, t, ok


def root_pelvis_points(body: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of targets (on bodies ``body`` at offsets ``local``) rigid with the pelvis, and
    their pelvis-frame offsets (K, 3).

    A point on the pelvis, or the origin of a body attached to the pelvis (hip and waist joint
    centres do not move against the pelvis).
    """
    from maaip.data.fk import kinematic_tree

    tree = kinematic_tree()
    idx, pts = [], []
    for m, (b, loc) in enumerate(zip(np.asarray(body).tolist(), np.asarray(local))):
        if b == 0:
            idx.append(m)
            pts.append(loc)
        elif tree.parent[b] == 0 and np.allclose(loc, 0.0):
            idx.append(m)
            pts.append(tree.offset_pos[b])
    return np.array(idx, dtype=int), np.array(pts).reshape(-1, 3)


def initial_pose(targets: Targets) -> Pose:
    """Root from a Kabsch fit of the pelvis-rigid targets, hinges at zero (the rest pose)."""
    idx, local = root_pelvis_points(targets.body.numpy(), targets.local.numpy())
    if len(idx) < 3:
        raise ValueError(f"only {len(idx)} targets are rigid with the pelvis; the root fit needs 3")
    world = targets.position[:, idx].numpy()
    weight = targets.weight[:, idx].numpy()
    rot, t, _ = kabsch(local, world, weight)
    n = len(world)
    return Pose(torch.as_tensor(t), torch.as_tensor(rot), torch.zeros(n, 28, dtype=DTYPE))


def point_errors(pose: Pose, targets: Targets) -> torch.Tensor:
    """(T, M) distances between fitted points and targets (NaN where weight 0)."""
    pts = body_points(pose.kinematics(), targets.body, targets.local)
    d = torch.linalg.norm(pts - targets.position, dim=-1)
    return torch.where(targets.weight > 0, d, torch.full_like(d, float("nan")))


def foot_penetration(pose: Pose, floor: float = 0.0) -> torch.Tensor:
    """(T,) deepest foot-sole corner below the floor (m, ≥ 0)."""
    body, local = foot_corners()
    z = body_points(pose.kinematics(), body, local)[..., 2]
    return (floor - z).clamp_min(0.0).amax(1)


__all__ = ["FitResult", "FitSettings", "Pose", "Solver", "Targets", "foot_penetration", "initial_pose",
           "kabsch", "point_errors"]


# multi-start warm start -------------------------------------------------------------------------
#: Seeds (degrees) for each left limb's 3-DoF root joint and its 1-DoF hinge; the right limbs use
#: the mirror image (x and z negated). Shoulders and hips are the joints where a rest-pose start
#: falls into the wrong Euler basin (e.g. an arm raised forward and out converges to a twisted one).
ARM_SEEDS_DEG = ((0, 0, 0, 20), (80, 0, 0, 20), (0, -80, 0, 90), (80, -80, 0, 60), (60, -60, 60, 100),
                 (60, -60, -60, 100), (150, 0, 0, 20), (30, -140, 0, 60), (20, 30, 0, 30))
LEG_SEEDS_DEG = ((0, 0, 0, 10), (0, -90, 0, 90), (30, -60, 30, 60), (30, -60, -30, 60), (0, -120, 0, 120),
                 (0, 20, 0, 20), (40, 0, 0, 10), (10, -40, 0, 30), (-10, -20, 0, 60))


def limbs() -> list[tuple[list[int], list[int]]]:
    """(body indices, hinge indices) of the four limbs: right arm, left arm, right leg, left leg."""
    from maaip.sim.humanoid import joint_groups

    groups = {g.name: g for g in joint_groups()}
    out = []
    for side in ("right", "left"):
        for segs, joints in ((("upper_arm", "lower_arm", "hand"), ("shoulder", "elbow")),
                             (("thigh", "shin", "foot"), ("hip", "knee"))):
            bodies = [BODY_NAMES.index(f"{side}_{b}") for b in segs]
            hinges = [i for j in joints for g in [groups[f"{side}_{j}"]] for i in range(g.start, g.start + g.dof)]
            out.append((bodies, hinges))
    return [out[0], out[2], out[1], out[3]]


def seed_hinges(base: torch.Tensor) -> torch.Tensor:
    """(S, T, 28) copies of ``base`` (T, 28) with every limb set to seed s (seed 0 = base)."""
    n_seeds = max(len(ARM_SEEDS_DEG), len(LEG_SEEDS_DEG)) + 1
    out = base[None].repeat(n_seeds, 1, 1)
    for limb, (_, hinges) in enumerate(limbs()):
        table = ARM_SEEDS_DEG if limb < 2 else LEG_SEEDS_DEG
        mirror = np.array([-1.0, 1.0, -1.0, 1.0]) if limb % 2 == 0 else np.ones(4)  # right side mirrored
        for s in range(1, n_seeds):
            values = np.radians(np.array(table[(s - 1) % len(table)], dtype=float)) * mirror
            out[s, :, hinges] = torch.as_tensor(values, dtype=base.dtype)
    return out


def multistart(solver: Solver, targets: Targets, init: Pose, iterations: int = 6) -> Pose:
    """Solve every frame from each seed of :func:`seed_hinges` (no smoothness: frames are
    independent here) and keep, per frame and limb, the seed whose limb points fit best."""
    n = len(init)
    seeds = seed_hinges(init.hinges.to(solver.dtype))
    n_seeds = seeds.shape[0]
    batch = Pose(init.root_pos.repeat(n_seeds, 1), init.root_rot.repeat(n_seeds, 1, 1), seeds.reshape(-1, 28))
    tiled = Targets(targets.body, targets.local, targets.position.repeat(n_seeds, 1, 1),
                    targets.weight.repeat(n_seeds, 1))
    free = Solver(FitSettings(**{**solver.settings.__dict__, "smooth_root_pos": 0.0, "smooth_root_rot": 0.0,
                                 "smooth_hinges": 0.0}), None, solver.dtype)
    fitted = free.solve(tiled, batch, iterations).pose.to(solver.dtype)
    limb_err = free.limb_errors(fitted, tiled.to(solver.dtype)).reshape(n_seeds, n, -1)  # (S, T, L)
    total = free.cost(fitted, tiled.to(solver.dtype)).reshape(n_seeds, n)
    best_total = total.argmin(0)  # (T,)
    frames = torch.arange(n)
    flat = lambda k: k * n + frames  # noqa: E731 - index of (seed k, frame t) in the batch
    hinges = fitted.hinges[flat(best_total)].clone()
    all_hinges = fitted.hinges.reshape(n_seeds, n, 28)
    for limb, (_, idx) in enumerate(limbs()):
        best = limb_err[:, :, limb].argmin(0)
        hinges[:, idx] = all_hinges[best, frames][:, idx]
    return Pose(fitted.root_pos[flat(best_total)], fitted.root_rot[flat(best_total)], hinges).to(DTYPE)


#: A limb fits "well" below this RMS point residual (m).
LIMB_OK = 0.015


def screened_multistart(solver: Solver, targets: Targets, init: Pose, iterations: int = 6) -> Pose:
    """Solve from ``init``; re-solve from every seed (:func:`multistart`) the frames where a limb
    fits worse than ``LIMB_OK`` RMS: most marker frames converge from the rest pose, and the
    seeds cost ten solves each.

    The bar is absolute: a clip whose frames mostly start in the wrong basin (a boxing guard
    given as BVH joint centres, one point per body) must not set it. The seeds start from
    ``init``, not from the first solve, where a limb in the wrong basin has dragged the trunk
    along. Each limb then comes from its own best seed and the trunk from the best seed overall,
    so the frames are solved once more from that mix, and keep the first solve where it is
    still better.
    """
    free = Solver(FitSettings(**{**solver.settings.__dict__, "smooth_root_pos": 0.0, "smooth_root_rot": 0.0,
                                 "smooth_hinges": 0.0}), None, solver.dtype)
    first = free.solve(targets, init, iterations).pose
    t32 = targets.to(solver.dtype)
    err = free.limb_errors(first.to(solver.dtype), t32)  # (T, L) weighted squared sums
    weights = torch.stack([(t32.weight * torch.as_tensor(np.isin(t32.body.numpy(), bodies), dtype=t32.weight.dtype)
                            ).sum(1) for bodies, _ in limbs()], dim=1)
    rms = (err / weights.clamp_min(1e-9)).sqrt()
    bad = np.flatnonzero(((rms > LIMB_OK) & (weights > 0)).any(1).numpy())
    if len(bad) == 0:
        return first
    idx = torch.as_tensor(bad)
    subset = targets.subset(bad)
    redone = free.solve(subset, multistart(solver, subset, init.take(idx), iterations), iterations).pose
    subset = subset.to(solver.dtype)
    before = first.take(idx).to(solver.dtype)
    won = torch.nonzero(free.cost(redone.to(solver.dtype), subset) < free.cost(before, subset)).flatten()
    out = first.clone()
    frames = idx[won]
    out.root_pos[frames], out.root_rot[frames], out.hinges[frames] = (redone.root_pos[won], redone.root_rot[won],
                                                                      redone.hinges[won])
    return out


def interpolate_hinges(keys: np.ndarray, key_hinges: torch.Tensor, n: int) -> torch.Tensor:
    """Linear interpolation of (K, 28) hinge angles at frame indices ``keys`` onto 0..n-1."""
    kh = key_hinges.numpy()
    out = np.stack([np.interp(np.arange(n), keys, kh[:, j]) for j in range(kh.shape[1])], axis=1)
    return torch.as_tensor(out, dtype=key_hinges.dtype)


def fit(targets: Targets, settings: FitSettings | None = None, init: Pose | None = None,
        keyframe_step: int = 4, extra: ExtraResiduals | None = None) -> FitResult:
    """Full fit of one clip: Kabsch root + multi-start on every ``keyframe_step``-th frame,
    interpolated to all frames as the warm start, then the joint batched solve."""
    solver = Solver(settings, extra)
    start = init if init is not None else initial_pose(targets)
    n = len(start)
    if keyframe_step > 0:
        keys = np.unique(np.r_[np.arange(0, n, keyframe_step), n - 1])
        key_pose = screened_multistart(solver, targets.subset(keys), start.take(torch.as_tensor(keys)))
        start = Pose(start.root_pos, start.root_rot, interpolate_hinges(keys, key_pose.hinges, n))
    return solver.solve(targets, start)
