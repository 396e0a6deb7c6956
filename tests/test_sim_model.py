"""The fighter model: structure, proportions, PD tracking, and the FK-readable variant."""

import mujoco
import numpy as np
import pytest
import torch

from maaip.sim.actions import (
    action_to_hinge_targets,
    euler_xyz_to_matrix,
    hinge_angles_to_action,
    rotvec_to_matrix,
)
from maaip.sim.humanoid import BODY_NAMES, humanoid_model, humanoid_path, humanoid_urdf, joint_groups
from maaip.sim.scene import build_scene


def test_fighter_has_15_bodies_28_actuators_and_human_proportions():
    scene = build_scene()
    model = scene.model
    assert model.nu == 2 * 28
    for prefix in ("f0/", "f1/"):
        names = [model.body(i).name for i in range(model.nbody) if model.body(i).name.startswith(prefix)]
        assert sorted(names) == sorted(prefix + b for b in BODY_NAMES)
        assert sum(model.actuator(i).name.startswith(prefix) for i in range(model.nu)) == 28
    single = humanoid_model()
    mass = single.body_subtreemass[1]
    assert 45.0 <= mass <= 55.0
    data = mujoco.MjData(single)
    mujoco.mj_forward(single, data)
    head_top = data.geom("head").xpos[2] + single.geom("head").size[0]
    feet_bottom = min(data.geom(f).xpos[2] - single.geom(f).size[2] for f in ("right_foot", "left_foot"))
    assert 1.6 <= head_top - feet_bottom <= 1.7
    assert abs(feet_bottom) < 1e-6  # the default pose stands on the floor
    # No passive springs: PD lives in the actuators.
    assert np.all(single.jnt_stiffness == 0)
    assert single.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert round(1 / single.opt.timestep) == 120


def test_default_pose_has_no_self_contact():
    model = humanoid_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.ncon == 0


def test_pd_servos_track_targets_with_the_pelvis_held():
    spec = mujoco.MjSpec.from_file(str(humanoid_path()))
    spec.delete(spec.joint("root"))  # test-only weld of the pelvis to the world
    model = spec.compile()
    # Isolate the servos from self-collisions (random targets can drive a glove into a thigh).
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    low, high = model.jnt_range.T
    for _ in range(10):
        mujoco.mj_resetData(model, data)
        target = rng.uniform(0.5 * low, 0.5 * high)
        data.ctrl[:] = target
        for _ in range(int(0.5 / model.opt.timestep)):
            mujoco.mj_step(model, data)
        assert np.abs(data.qpos - target).max() < 0.05


def test_exp_map_actions_become_the_exact_hinge_rotation():
    rng = np.random.default_rng(1)
    action = rng.normal(0.0, 0.6, size=(64, 28))
    hinges = action_to_hinge_targets(action, clip=False)
    for group in joint_groups():
        sl = slice(group.start, group.start + group.dof)
        if group.dof == 3:
            np.testing.assert_allclose(euler_xyz_to_matrix(hinges[:, sl]), rotvec_to_matrix(action[:, sl]), atol=1e-12)
        else:
            np.testing.assert_array_equal(hinges[:, sl], action[:, sl])
    np.testing.assert_allclose(action_to_hinge_targets(hinge_angles_to_action(hinges), clip=False), hinges, atol=1e-9)


def test_exp_map_matches_mujoco_hinge_chain():
    """Three hinges x, y, z in one body give the rotation of the exponential map."""
    model = humanoid_model()
    data = mujoco.MjData(model)
    action = np.zeros(28)
    group = next(g for g in joint_groups() if g.name == "right_shoulder")
    action[group.start : group.start + 3] = [0.3, -0.7, 0.4]
    data.qpos[7:] = action_to_hinge_targets(action)
    mujoco.mj_kinematics(model, data)
    parent = data.body("torso").xmat.reshape(3, 3)
    local = parent.T @ data.body("right_upper_arm").xmat.reshape(3, 3)
    np.testing.assert_allclose(local, rotvec_to_matrix(np.array([0.3, -0.7, 0.4])), atol=1e-9)


def test_pytorch_kinematics_reads_the_generated_urdf_and_matches_mujoco():
    import pytorch_kinematics as pk

    chain = pk.build_chain_from_urdf(humanoid_urdf()).to(dtype=torch.float64)
    model = humanoid_model()
    data = mujoco.MjData(model)
    assert chain.get_joint_parameter_names() == [model.joint(j).name for j in range(1, model.njnt)]
    rng = np.random.default_rng(2)
    q = rng.uniform(model.jnt_range[1:, 0], model.jnt_range[1:, 1], size=(4, 28))
    frames = chain.forward_kinematics(torch.from_numpy(q))
    for k in range(len(q)):
        data.qpos[:] = model.qpos0
        data.qpos[:3] = 0.0
        data.qpos[7:] = q[k]
        mujoco.mj_kinematics(model, data)
        for body in BODY_NAMES:
            transform = frames[body].get_matrix()[k].numpy()
            # pytorch-kinematics parses the URDF in float32: agreement to a micrometre.
            np.testing.assert_allclose(transform[:3, 3], data.body(body).xpos, atol=1e-6)
            np.testing.assert_allclose(transform[:3, :3], data.body(body).xmat.reshape(3, 3), atol=1e-6)


@pytest.mark.parametrize("n_fighters", [2, 3])
def test_scene_places_fighters_facing_each_other(n_fighters):
    scene = build_scene(n_fighters, spacing=1.5)
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    roots = data.xpos[scene.body_ids[:, 0]]
    centre = roots.mean(axis=0)
    for f in range(n_fighters):
        facing = data.xmat[scene.body_ids[f, 0]].reshape(3, 3)[:, 0]
        to_centre = (centre - roots[f])[:2]
        assert np.dot(facing[:2], to_centre / np.linalg.norm(to_centre)) > 0.999
    if n_fighters == 2:
        assert np.linalg.norm(roots[0] - roots[1]) == pytest.approx(1.5)
    # Standing still, the only contacts are feet on the floor.
    touching = {scene.model.geom(c.geom2).name.split("/")[1] for c in data.contact}
    assert touching == {"right_foot", "left_foot"}
    assert all(c.geom1 == scene.floor_geom for c in data.contact)
