"""Batched forward kinematics of the fighter in torch, and point Jacobians.

The tree is read from the compiled MJCF (:func:`maaip.sim.humanoid.humanoid_model`), so
it is the simulator's humanoid, never a copy. For body ``b`` with parent ``p``::

    R_b = R_p · R0_b · Π_k Rot(a_k, q_k)        x_b = x_p + R_p · t0_b

with (t0_b, R0_b) the body's fixed offset and the product over its hinges in qpos order
(MuJoCo composes a body's joints left to right). All hinges sit at body origins.

Why our own FK and not pytorch-kinematics on :func:`humanoid_urdf`: the retargeting
solver needs, at every Gauss-Newton iteration, the Jacobians of hundreds of points on
all bodies for thousands of frames. pytorch-kinematics only returns link frames (its
Jacobian is for one serial chain); here the analytic Jacobian columns come for free from
the world hinge axes (measured on the shared 2-core machine, float32, one thread: FK of
600 frames ~4-6 ms, the Jacobian of 44 points on them ~7 ms):

    ∂x/∂q_j = a_j × (x − o_j)        (hinge j an ancestor of the point's body)
    ∂x/∂t = I,  ∂x/∂ω = −[x − x_root]×  (root translation t, world rotation increment ω:
                                         R_root ← exp([ω]×) R_root)

``tests/test_fk.py`` checks poses against MuJoCo's own kinematics and pytorch-kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from maaip.sim.humanoid import BODY_NAMES, N_ACTUATED, N_BODIES, humanoid_model

#: Parameters per frame in the solver's tangent space: root translation 3, root rotation 3, hinges.
N_PARAMS = 6 + N_ACTUATED
DTYPE = torch.float64
#: ``mujoco.mjtJoint.mjJNT_HINGE`` (maaip.data does not import mujoco itself).
_MJ_JOINT_HINGE = 3


@dataclass(frozen=True)
class KinematicTree:
    """The fighter's kinematic tree in BODY_NAMES order (index 0 = pelvis, the root).

    parent: (15,) parent index (-1 for the root). offset_pos (15, 3), offset_rot (15, 3, 3):
    body frame in its parent's frame at zero hinge angles. hinge_body (28,): body of each
    hinge. hinge_axis (28, 3): axis in the body's (pre-rotation) frame. ancestors (15, 28):
    True where hinge j moves body b (j belongs to b or to an ancestor of b).
    """

    parent: np.ndarray
    offset_pos: np.ndarray
    offset_rot: np.ndarray
    hinge_body: np.ndarray
    hinge_axis: np.ndarray
    ancestors: np.ndarray
    root_height: float


@lru_cache(maxsize=1)
def kinematic_tree() -> KinematicTree:
    """Read the tree from the compiled model (cached)."""
    model = humanoid_model()
    ids = [model.body(name).id for name in BODY_NAMES]
    index_of = {body_id: k for k, body_id in enumerate(ids)}
    parent = np.array([index_of.get(int(model.body_parentid[i]), -1) for i in ids])
    offset_pos = np.array([model.body_pos[i] for i in ids])
    offset_rot = np.zeros((N_BODIES, 3, 3))
    for k, i in enumerate(ids):
        offset_rot[k] = quat_to_matrix(torch.as_tensor(model.body_quat[i], dtype=DTYPE)).numpy()
    hinge_body, hinge_axis = [], []
    for j in range(1, model.njnt):  # joint 0 is the free root
        if model.jnt_type[j] != _MJ_JOINT_HINGE or np.any(model.jnt_pos[j] != 0):
            raise RuntimeError("fk assumes hinges at body origins after the free root")
        if model.jnt_qposadr[j] != 7 + len(hinge_body):
            raise RuntimeError("fk assumes hinges in qpos order")
        hinge_body.append(index_of[int(model.jnt_bodyid[j])])
        hinge_axis.append(model.jnt_axis[j].copy())
    hinge_body_arr = np.array(hinge_body)
    for k in range(1, N_BODIES):
        if parent[k] >= k:
            raise RuntimeError("fk assumes bodies listed parents first")
    ancestors = np.zeros((N_BODIES, N_ACTUATED), dtype=bool)
    for b in range(N_BODIES):
        chain, node = set(), b
        while node >= 0:
            chain.add(node)
            node = parent[node]
        ancestors[b] = np.isin(hinge_body_arr, list(chain))
    return KinematicTree(parent, offset_pos, offset_rot, hinge_body_arr, np.array(hinge_axis), ancestors,
                         float(model.qpos0[2]))


@dataclass(frozen=True)
class Kinematics:
    """World poses of the 15 bodies and world hinge axes, batched over leading axes.

    pos (..., 15, 3), rot (..., 15, 3, 3) body frames; axis (..., 28, 3) hinge axes in
    world; anchor (..., 28, 3) hinge positions in world (= their body origins).
    """

    pos: torch.Tensor
    rot: torch.Tensor
    axis: torch.Tensor
    anchor: torch.Tensor


def axis_angle_to_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues: Rot(a, θ) = I + sinθ [a]× + (1 − cosθ) [a]×², a unit; (..., 3), (...) -> (..., 3, 3)."""
    k = skew(axis)
    s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    return eye + s * k + (1 - c) * (k @ k)


def skew(v: torch.Tensor) -> torch.Tensor:
    """[v]× (..., 3, 3) with [v]× w = v × w."""
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*v.shape[:-1], 3, 3)


def rotvec_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """exp([ω]×) for (..., 3) rotation vectors, stable at ω = 0."""
    theta = torch.linalg.norm(rotvec, dim=-1)
    small = theta < 1e-8
    safe = torch.where(small, torch.ones_like(theta), theta)
    k = skew(rotvec / safe[..., None])
    s, c = torch.sin(theta)[..., None, None], torch.cos(theta)[..., None, None]
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    full = eye + s * k + (1 - c) * (k @ k)
    return torch.where(small[..., None, None], eye + skew(rotvec), full)


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3)."""
    quat = quat / torch.linalg.norm(quat, dim=-1, keepdim=True)
    w, x, y, z = quat.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*quat.shape[:-1], 3, 3)


def matrix_to_quat(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 4) unit quaternions (w, x, y, z) with w ≥ 0."""
    from scipy.spatial.transform import Rotation

    flat = rot.detach().cpu().numpy().reshape(-1, 3, 3)
    xyzw = Rotation.from_matrix(flat).as_quat()
    wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    wxyz *= np.where(wxyz[:, :1] < 0, -1.0, 1.0)
    return torch.as_tensor(wxyz.reshape(*rot.shape[:-2], 4), dtype=rot.dtype)


def forward_kinematics(root_pos: torch.Tensor, root_rot: torch.Tensor, hinges: torch.Tensor) -> Kinematics:
    """Body poses from the root pose (..., 3), (..., 3, 3) and the 28 hinge angles (..., 28)."""
    tree = kinematic_tree()
    dtype, device = hinges.dtype, hinges.device
    offset_pos = torch.as_tensor(tree.offset_pos, dtype=dtype, device=device)
    offset_rot = torch.as_tensor(tree.offset_rot, dtype=dtype, device=device)
    axes_local = torch.as_tensor(tree.hinge_axis, dtype=dtype, device=device)
    hinge_rot = axis_angle_to_matrix(axes_local.expand(*hinges.shape, 3), hinges)  # (..., 28, 3, 3)
    pos: list[torch.Tensor] = [root_pos]
    rot: list[torch.Tensor] = [root_rot]
    axis: list[torch.Tensor | None] = [None] * N_ACTUATED
    for b in range(1, N_BODIES):
        p = int(tree.parent[b])
        pos.append(pos[p] + (rot[p] @ offset_pos[b, :, None])[..., 0])
        frame = rot[p] @ offset_rot[b]
        for j in np.flatnonzero(tree.hinge_body == b):
            axis[j] = (frame @ axes_local[j, :, None])[..., 0]
            frame = frame @ hinge_rot[..., j, :, :]
        rot.append(frame)
    pos_t, rot_t = torch.stack(pos, dim=-2), torch.stack(rot, dim=-3)
    axis_t = torch.stack(axis, dim=-2)  # type: ignore[arg-type]
    anchor = pos_t[..., torch.as_tensor(tree.hinge_body, device=device), :]
    return Kinematics(pos_t, rot_t, axis_t, anchor)


def body_points(kin: Kinematics, body: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """World positions (..., M, 3) of points with body-frame offsets ``local`` (..., M, 3) on bodies (M,)."""
    return kin.pos[..., body, :] + (kin.rot[..., body, :, :] @ local[..., None])[..., 0]


def point_jacobian(kin: Kinematics, body: torch.Tensor, points: torch.Tensor,
                   scale: torch.Tensor | None = None) -> torch.Tensor:
    """(..., M, 3, 34) Jacobian of world points (..., M, 3) fixed on bodies (M,) — or (..., M), a
    body per frame and point — each point's rows times ``scale`` (..., M) if given (residual
    weights, folded in at no extra cost).

    Columns: root translation (3), root world rotation increment (3), hinges (28). All three
    blocks are one batched product ``[−[x]×  I] · [[0, I, A], [I, [x_root]×, −(a × o)]]``
    (A the world hinge axes, o their anchors), masked to the hinges that move each point:
    translation I, rotation −[x − x_root]×, hinge a × (x − o) = −[x]× a − a × o.
    """
    tree = kinematic_tree()
    lead, n_points = points.shape[:-1], points.shape[-2]
    dtype, device = points.dtype, points.device
    moves = torch.ones(*body.shape, N_PARAMS, dtype=dtype, device=device)
    moves[..., 6:] = torch.as_tensor(tree.ancestors, device=device)[body].to(dtype)
    batch = int(np.prod(points.shape[:-2])) if points.dim() > 2 else 1
    left = torch.empty(batch, n_points, 3, 6, dtype=dtype, device=device)
    left[..., :3] = -skew(points).reshape(batch, n_points, 3, 3)
    left[..., 3:] = torch.eye(3, dtype=dtype, device=device)
    if scale is not None:
        left *= scale.reshape(batch, n_points, 1, 1)
    right = torch.zeros(batch, 6, N_PARAMS, dtype=dtype, device=device)
    right[:, :3, 3:6] = torch.eye(3, dtype=dtype, device=device)
    right[:, :3, 6:] = kin.axis.transpose(-1, -2).reshape(batch, 3, N_ACTUATED)
    right[:, 3:, :3] = torch.eye(3, dtype=dtype, device=device)
    right[:, 3:, 3:6] = skew(kin.pos[..., 0, :]).reshape(batch, 3, 3)
    right[:, 3:, 6:] = -torch.linalg.cross(kin.axis, kin.anchor, dim=-1).transpose(-1, -2).reshape(batch, 3, N_ACTUATED)
    jac = torch.bmm(left.reshape(batch, n_points * 3, 6), right).reshape(*lead, 3, N_PARAMS)
    jac *= moves[..., None, :]
    return jac


def qpos_to_pose(qpos: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(..., 35) MuJoCo qpos -> root_pos (..., 3), root_rot (..., 3, 3), hinges (..., 28)."""
    q = torch.as_tensor(qpos, dtype=DTYPE)
    return q[..., :3], quat_to_matrix(q[..., 3:7]), q[..., 7:]


def pose_to_qpos(root_pos: torch.Tensor, root_rot: torch.Tensor, hinges: torch.Tensor) -> np.ndarray:
    """Inverse of :func:`qpos_to_pose`: (..., 35) float64 qpos with a unit root quaternion (w ≥ 0)."""
    quat = matrix_to_quat(root_rot)
    return torch.cat([root_pos, quat, hinges], dim=-1).detach().cpu().numpy().astype(np.float64)


def forward_kinematics_qpos(qpos: np.ndarray | torch.Tensor) -> Kinematics:
    """:func:`forward_kinematics` of MuJoCo qpos (..., 35)."""
    return forward_kinematics(*qpos_to_pose(qpos))
