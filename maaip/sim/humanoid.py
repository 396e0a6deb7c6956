"""The fighter model: its asset file, body and joint layout, and an FK-readable variant.

The MJCF in ``assets/humanoid.xml`` is the single source of the humanoid. Everything else
(the body order used by observations, the action layout, the URDF that
pytorch-kinematics reads) is derived from the compiled model, never written twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

#: Bodies in observation order (the AMP humanoid's order); pelvis is the root.
BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head",
    "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_arm", "left_lower_arm", "left_hand",
    "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
)
N_BODIES = len(BODY_NAMES)
FOOT_BODIES: tuple[str, ...] = ("right_foot", "left_foot")
#: Bodies whose contact with the opponent counts as damage (the paper: head, torso, pelvis).
DAMAGE_BODIES: tuple[str, ...] = ("head", "torso", "pelvis")
#: Bodies that strike (punches): damage dealt with them is also counted on its own.
STRIKING_BODIES: tuple[str, ...] = ("right_hand", "left_hand")
#: Opponent bodies whose positions and velocities a fighter observes.
KEY_BODIES: tuple[str, ...] = ("head", "torso", "right_hand", "left_hand", "right_foot", "left_foot")

N_ACTUATED = 28
QPOS_SIZE = 35  # 7 (free root) + 28 hinges
QVEL_SIZE = 34  # 6 + 28


def humanoid_path() -> Path:
    """Path of the fighter's MJCF asset."""
    return Path(str(resources.files("maaip.sim") / "assets" / "humanoid.xml"))


@lru_cache(maxsize=1)
def humanoid_model() -> mujoco.MjModel:
    """The compiled single-fighter model (no floor); cached, treat as read-only."""
    return mujoco.MjModel.from_xml_path(str(humanoid_path()))


@dataclass(frozen=True)
class JointGroup:
    """One anatomical joint: a 3-DoF ball made of three hinges (x, y, z) or a 1-DoF hinge."""

    name: str
    hinge_names: tuple[str, ...]
    #: Index of the first hinge in the 28-vector of actuated coordinates.
    start: int

    @property
    def dof(self) -> int:
        return len(self.hinge_names)


@lru_cache(maxsize=1)
def joint_groups() -> tuple[JointGroup, ...]:
    """Actuated joints grouped per body, in actuator order, read from the model."""
    model = humanoid_model()
    groups: list[JointGroup] = []
    start = 0
    for body_id in range(2, model.nbody):  # 0 world, 1 pelvis (free joint only)
        jnt_ids = range(model.body_jntadr[body_id], model.body_jntadr[body_id] + model.body_jntnum[body_id])
        names = tuple(model.joint(j).name for j in jnt_ids)
        if not names:
            continue
        group_name = names[0].rsplit("_", 1)[0] if len(names) == 3 else names[0]
        groups.append(JointGroup(group_name, names, start))
        start += len(names)
    if start != N_ACTUATED:
        raise RuntimeError(f"humanoid has {start} actuated hinges, expected {N_ACTUATED}")
    actuator_joints = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    if actuator_joints != [h for g in groups for h in g.hinge_names]:
        raise RuntimeError("actuators must follow the kinematic tree's hinge order")
    return tuple(groups)


def joint_ranges() -> np.ndarray:
    """(28, 2) hinge ranges in radians, in actuator order."""
    model = humanoid_model()
    return model.jnt_range[1:].copy()


def standing_qpos() -> np.ndarray:
    """Default pose: standing upright at the origin, facing +x, all hinges at zero."""
    return humanoid_model().qpos0.copy()


def humanoid_urdf() -> str:
    """A URDF that is kinematically identical to the MJCF, for pytorch-kinematics.

    pytorch-kinematics 0.10 reads only one hinge per MJCF body and its MJCF loader fails
    under mujoco 4, so each MuJoCo body becomes a link and each of its hinges a revolute
    joint, with massless intermediate links ``<body>__<hinge>`` between consecutive
    hinges. Link frames equal MuJoCo's body frames; joint order equals qpos[7:].
    """
    model = humanoid_model()
    lines = ['<?xml version="1.0"?>', '<robot name="maaip_fighter">']
    for body_id in range(1, model.nbody):
        lines.append(f'  <link name="{model.body(body_id).name}"/>')
    for body_id in range(2, model.nbody):
        body = model.body(body_id)
        parent = model.body(model.body_parentid[body_id]).name
        pos = " ".join(f"{v:.17g}" for v in model.body_pos[body_id])
        rpy = " ".join(f"{v:.17g}" for v in _quat_to_rpy(model.body_quat[body_id]))
        hinge_ids = list(range(model.body_jntadr[body_id], model.body_jntadr[body_id] + model.body_jntnum[body_id]))
        if not hinge_ids:
            lines.append(f'  <joint name="{body.name}__fixed" type="fixed">')
            lines.append(f'    <parent link="{parent}"/><child link="{body.name}"/>')
            lines.append(f'    <origin xyz="{pos}" rpy="{rpy}"/>')
            lines.append("  </joint>")
            continue
        prev = parent
        for k, jid in enumerate(hinge_ids):
            joint = model.joint(jid)
            child = body.name if k == len(hinge_ids) - 1 else f"{body.name}__{joint.name}"
            if child != body.name:
                lines.append(f'  <link name="{child}"/>')
            origin = f'xyz="{pos}" rpy="{rpy}"' if k == 0 else 'xyz="0 0 0" rpy="0 0 0"'
            axis = " ".join(f"{v:.17g}" for v in model.jnt_axis[jid])
            lo, hi = model.jnt_range[jid]
            lines.append(f'  <joint name="{joint.name}" type="revolute">')
            lines.append(f'    <parent link="{prev}"/><child link="{child}"/>')
            lines.append(f'    <origin {origin}/><axis xyz="{axis}"/>')
            lines.append(f'    <limit lower="{lo:.17g}" upper="{hi:.17g}" effort="1000" velocity="100"/>')
            lines.append("  </joint>")
            prev = child
    lines.append("</robot>")
    return "\n".join(lines)


def _quat_to_rpy(quat_wxyz: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy (extrinsic x-y-z) of a unit quaternion."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = quat_wxyz
    roll, pitch, yaw = Rotation.from_quat([x, y, z, w]).as_euler("xyz")
    return float(roll), float(pitch), float(yaw)
