"""Our batched torch FK and point Jacobians against MuJoCo, finite differences, pytorch-kinematics."""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from maaip.data.fk import (
    N_PARAMS,
    Kinematics,
    body_points,
    forward_kinematics,
    forward_kinematics_qpos,
    point_jacobian,
    pose_to_qpos,
    qpos_to_pose,
    rotvec_to_matrix,
)
from maaip.sim.humanoid import BODY_NAMES, humanoid_model, humanoid_urdf, joint_ranges


def random_qpos(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = joint_ranges().T
    qpos = np.zeros((n, 35))
    qpos[:, :3] = rng.normal(0, 1, (n, 3))
    quat = rng.normal(0, 1, (n, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] = rng.uniform(lo, hi, (n, 28))
    return qpos


def test_fk_matches_mujoco_body_poses() -> None:
    model = humanoid_model()
    data = mujoco.MjData(model)
    qpos = random_qpos(16)
    kin = forward_kinematics_qpos(qpos)
    ids = [model.body(n).id for n in BODY_NAMES]
    for t in range(len(qpos)):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(kin.pos[t].numpy(), data.xpos[ids], atol=1e-10)
        np.testing.assert_allclose(kin.rot[t].numpy(), data.xmat[ids].reshape(-1, 3, 3), atol=1e-10)
        # hinge axes in world, as MuJoCo computes them
        np.testing.assert_allclose(kin.axis[t].numpy(), data.xaxis[1:], atol=1e-10)


def test_point_jacobian_matches_mujoco_and_finite_differences() -> None:
    model = humanoid_model()
    data = mujoco.MjData(model)
    qpos = random_qpos(3, seed=1)
    body = torch.tensor([0, 2, 5, 8, 11, 14])
    local = torch.tensor(np.random.default_rng(2).normal(0, 0.05, (6, 3)))
    root_pos, root_rot, hinges = qpos_to_pose(qpos)
    kin = forward_kinematics(root_pos, root_rot, hinges)
    pts = body_points(kin, body, local)
    jac = point_jacobian(kin, body, pts)
    assert jac.shape == (3, 6, 3, N_PARAMS)
    eps = 1e-6
    for k in range(N_PARAMS):
        step = torch.zeros(3, N_PARAMS, dtype=torch.float64)
        step[:, k] = eps
        moved = forward_kinematics(root_pos + step[:, :3], rotvec_to_matrix(step[:, 3:6]) @ root_rot,
                                   hinges + step[:, 6:])
        numeric = (body_points(moved, body, local) - pts) / eps
        np.testing.assert_allclose(jac[..., k].numpy(), numeric.numpy(), atol=1e-5)
    # hinge columns equal MuJoCo's translational Jacobian (its dofs 6.. are the hinges)
    jacp = np.zeros((3, model.nv))
    data.qpos[:] = qpos[0]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    for m in range(6):
        mujoco.mj_jac(model, data, jacp, None, pts[0, m].numpy(), model.body(BODY_NAMES[int(body[m])]).id)
        np.testing.assert_allclose(jac[0, m, :, 6:].numpy(), jacp[:, 6:], atol=1e-9)


def test_point_jacobian_takes_a_body_per_frame_and_point() -> None:
    qpos = random_qpos(4, seed=3)
    kin = forward_kinematics_qpos(qpos)
    rng = np.random.default_rng(4)
    body = torch.as_tensor(rng.integers(0, len(BODY_NAMES), (4, 5)))  # (T, k): differs per frame
    local = torch.as_tensor(rng.normal(0, 0.05, (5, 3)))
    pts = kin.pos[torch.arange(4)[:, None], body] + (kin.rot[torch.arange(4)[:, None], body] @ local[..., None])[..., 0]
    jac = point_jacobian(kin, body, pts)
    for t in range(4):
        for m in range(5):
            one = point_jacobian(Kinematics(kin.pos[t:t + 1], kin.rot[t:t + 1], kin.axis[t:t + 1],
                                            kin.anchor[t:t + 1]), body[t, m:m + 1], pts[t:t + 1, m:m + 1])
            np.testing.assert_allclose(jac[t, m].numpy(), one[0, 0].numpy(), atol=1e-12)


def test_qpos_round_trip() -> None:
    qpos = random_qpos(8, seed=3)
    qpos[:, 3:7] *= np.where(qpos[:, 3:4] < 0, -1.0, 1.0)  # w >= 0, as pose_to_qpos writes it
    np.testing.assert_allclose(pose_to_qpos(*qpos_to_pose(qpos)), qpos, atol=1e-12)


def test_fk_matches_pytorch_kinematics_on_the_urdf() -> None:
    import pytorch_kinematics as pk

    chain = pk.build_chain_from_urdf(humanoid_urdf().encode()).to(dtype=torch.float64)
    qpos = random_qpos(8, seed=4)
    qpos[:, :3] = 0.0
    qpos[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    names = chain.get_joint_parameter_names()
    model = humanoid_model()
    order = [names.index(model.joint(j).name) for j in range(1, model.njnt)]
    q = torch.zeros(8, len(names), dtype=torch.float64)
    q[:, order] = torch.as_tensor(qpos[:, 7:])
    frames = chain.forward_kinematics(q)
    kin = forward_kinematics_qpos(qpos)  # root at the origin, unrotated: the URDF's root link frame
    for b, name in enumerate(BODY_NAMES):
        mat = frames[name].get_matrix()
        np.testing.assert_allclose(mat[:, :3, 3].numpy(), kin.pos[:, b].numpy(), atol=1e-6)
        np.testing.assert_allclose(mat[:, :3, :3].numpy(), kin.rot[:, b].numpy(), atol=1e-6)
