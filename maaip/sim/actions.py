"""Action layout: the paper's exponential-map targets and their exact hinge equivalents.

A fighter's action is 28 numbers, one block per anatomical joint in actuator order
(abdomen 3, neck 3, right shoulder 3, right elbow 1, left shoulder 3, left elbow 1,
right hip 3, right knee 1, right ankle 3, left hip 3, left knee 1, left ankle 3):

* 3-DoF joints: an exponential map q ∈ R³ (rotation axis q/|q|, angle |q| in radians)
  of the joint's target rotation relative to its rest orientation;
* 1-DoF joints (elbows, knees): the target angle θ in radians.

No offset or scale is applied: a zero action is the standing rest pose. A ball joint is
three hinges x, y, z (R = Rx(a) Ry(b) Rz(c)), so the exponential map is converted to
intrinsic XYZ Euler angles, which are exactly the three hinge targets, then clipped to the
hinge ranges (the position servos' control ranges).
"""

from __future__ import annotations

import numpy as np

from maaip.sim.humanoid import N_ACTUATED, joint_groups, joint_ranges


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, batched: (..., 3) axis·angle -> (..., 3, 3).

    R = I + sin θ K + (1 − cos θ) K², K the cross-product matrix of the unit axis.
    """
    theta = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    small = theta < 1e-9
    axis = np.where(small, 0.0, rotvec / np.where(small, 1.0, theta))
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(*rotvec.shape[:-1], 3, 3)
    s = np.sin(theta)[..., None]
    c = np.cos(theta)[..., None]
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + s * k + (1.0 - c) * (k @ k)


def matrix_to_euler_xyz(rot: np.ndarray) -> np.ndarray:
    """Intrinsic XYZ angles (a, b, c) with R = Rx(a) Ry(b) Rz(c), batched (..., 3, 3) -> (..., 3).

    From R[0, 2] = sin b, R[1, 2] = −sin a cos b, R[2, 2] = cos a cos b,
    R[0, 1] = −cos b sin c, R[0, 0] = cos b cos c.
    """
    b = np.arcsin(np.clip(rot[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-rot[..., 1, 2], rot[..., 2, 2])
    c = np.arctan2(-rot[..., 0, 1], rot[..., 0, 0])
    return np.stack([a, b, c], axis=-1)


def euler_xyz_to_matrix(angles: np.ndarray) -> np.ndarray:
    """R = Rx(a) Ry(b) Rz(c), batched (..., 3) -> (..., 3, 3)."""
    a, b, c = angles[..., 0], angles[..., 1], angles[..., 2]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    row0 = np.stack([cb * cc, -cb * sc, sb], axis=-1)
    row1 = np.stack([ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb], axis=-1)
    row2 = np.stack([sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb], axis=-1)
    return np.stack([row0, row1, row2], axis=-2)


def matrix_to_rotvec(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotvec_to_matrix`, batched; uses scipy for the θ ≈ π branch."""
    from scipy.spatial.transform import Rotation

    flat = rot.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(*rot.shape[:-2], 3)


def action_to_hinge_targets(action: np.ndarray, clip: bool = True) -> np.ndarray:
    """(..., 28) actions -> (..., 28) hinge position targets in radians (actuator order)."""
    action = np.asarray(action, dtype=np.float64)
    if action.shape[-1] != N_ACTUATED:
        raise ValueError(f"action must have {N_ACTUATED} components, got {action.shape[-1]}")
    targets = np.empty_like(action)
    for group in joint_groups():
        block = action[..., group.start : group.start + group.dof]
        if group.dof == 3:
            targets[..., group.start : group.start + 3] = matrix_to_euler_xyz(rotvec_to_matrix(block))
        else:
            targets[..., group.start] = block[..., 0]
    if clip:
        ranges = joint_ranges()
        targets = np.clip(targets, ranges[:, 0], ranges[:, 1])
    return targets


def hinge_angles_to_action(hinges: np.ndarray) -> np.ndarray:
    """(..., 28) hinge angles -> (..., 28) actions that reproduce them (the inverse map)."""
    hinges = np.asarray(hinges, dtype=np.float64)
    action = np.empty_like(hinges)
    for group in joint_groups():
        block = hinges[..., group.start : group.start + group.dof]
        if group.dof == 3:
            action[..., group.start : group.start + 3] = matrix_to_rotvec(euler_xyz_to_matrix(block))
        else:
            action[..., group.start] = block[..., 0]
    return action


def action_bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) per action component, for a policy's bound loss.

    Exp-map components are bounded by the largest hinge range magnitude of their joint;
    1-DoF components by their hinge range.
    """
    ranges = joint_ranges()
    low = ranges[:, 0].copy()
    high = ranges[:, 1].copy()
    for group in joint_groups():
        if group.dof == 3:
            sl = slice(group.start, group.start + 3)
            reach = float(np.abs(ranges[sl]).max())
            low[sl], high[sl] = -reach, reach
    return low, high
