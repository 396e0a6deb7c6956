"""Retargeted motion as BVH, so animators can check it in Blender (or any DCC tool).

Skeleton: the simulation humanoid's 15 bodies, named as ``BODY_NAMES`` (pelvis is ROOT), in
the MJCF's tree; a joint sits at its body's origin and its OFFSET is the body position in its
parent (``body_pos``). Leaf bodies (head, hands, feet) end in an End Site at the tip of their
largest geom (head top, glove tip, toe), so tools draw bones of the right length. ``maaip ingest``
reads the file back (joint map ``maaip``, ``maaip/data/jointmaps/maaip.toml``).

Axes and units: BVH's usual Y-up, centimetres (Blender's importer defaults). The simulator is
Z-up, x forward; a world vector maps to file axes by C^T with C = [[1,0,0],[0,0,-1],[0,1,0]]
(file -> world, +90 deg about X): (x, y, z)_world -> (x, z, -y)_file.

Channels: root ``Xposition Yposition Zposition Xrotation Zrotation Yrotation``, every other
joint ``Xrotation Zrotation Yrotation`` (degrees; R = Rx Rz Ry, intrinsic, as BVH readers compose
them). With R_w(j) a body's world orientation (from the simulator's frame sensors), the file
rotation of joint j is L(j) = C^T R_w(parent)^T R_w(j) C (root: C^T R_w(root) C). Because the
MJCF's ball joints are hinges about the body's x, y, z (R = Rx Ry Rz) and world y is file -z,
these channels are the simulator's hinge angles (x, -y, z) whenever |y| < 90 deg. Angles are
unwrapped over time (adding 360 deg leaves a rotation unchanged) so curves stay continuous.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from maaip.data.takes import atomic_path
from maaip.errors import require_suffix
from maaip.sim.humanoid import BODY_NAMES, QPOS_SIZE, QVEL_SIZE, humanoid_model
from maaip.sim.kinematics import body_states_from_motion

#: File axes -> world axes (Y-up file to Z-up world).
FILE_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
CENTIMETRES = 100.0
EULER_ORDER = "XZY"  # scipy intrinsic: R = Rx @ Rz @ Ry
ROOT_CHANNELS = "Xposition Yposition Zposition Xrotation Zrotation Yrotation"
JOINT_CHANNELS = "Xrotation Zrotation Yrotation"


@dataclass(frozen=True)
class Skeleton:
    """Joint names, parent indices, offsets (J, 3) m in parent body axes, End Site offsets per leaf."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray]


def _geom_tip(model, body_id: int) -> np.ndarray | None:  # noqa: ANN001  (mujoco.MjModel)
    """The far end (body frame) of the body's largest geom, seen from the body origin."""
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body_id]
    if not geoms:
        return None
    g = max(geoms, key=lambda k: float(np.prod(model.geom_size[k][model.geom_size[k] > 0])))
    centre = model.geom_pos[g]
    rot = Rotation.from_quat(model.geom_quat[g][[1, 2, 3, 0]]).as_matrix()
    size = model.geom_size[g]
    kind = int(model.geom_type[g])
    from mujoco import mjtGeom

    if kind == mjtGeom.mjGEOM_BOX:
        axis = int(np.argmax(size))
        direction = rot[:, axis] * np.sign(rot[:, axis] @ centre or 1.0)
        return centre + size[axis] * direction
    norm = np.linalg.norm(centre)
    direction = centre / norm if norm > 1e-9 else rot[:, 2]
    reach = size[0] + (size[1] if kind in (mjtGeom.mjGEOM_CAPSULE, mjtGeom.mjGEOM_CYLINDER) else 0.0)
    return centre + reach * direction


def humanoid_skeleton() -> Skeleton:
    """The BVH skeleton of the simulation humanoid (BODY_NAMES order, which is the MJCF's tree order)."""
    model = humanoid_model()
    ids = [model.body(name).id for name in BODY_NAMES]
    parents = []
    for body_id in ids:
        parent = int(model.body_parentid[body_id])
        parents.append(ids.index(parent) if parent in ids else -1)
    if parents[0] != -1 or any(p >= j for j, p in enumerate(parents[1:], 1)):
        raise RuntimeError("BODY_NAMES must list the humanoid's bodies parents first, pelvis as root")
    offsets = np.array([model.body_pos[b] if p >= 0 else np.zeros(3) for b, p in zip(ids, parents)])
    leaves = [j for j in range(len(ids)) if j not in parents]
    end_sites = {j: tip for j in leaves if (tip := _geom_tip(model, ids[j])) is not None}
    return Skeleton(tuple(BODY_NAMES), tuple(parents), offsets, end_sites)


def _to_file(v: np.ndarray) -> np.ndarray:
    return v @ FILE_TO_WORLD  # row vectors: (C^T v^T)^T


def motion_to_bvh(qpos: np.ndarray, rate: float) -> str:
    """BVH text of one fighter's motion qpos (T, 35) sampled at ``rate`` Hz (see the module doc)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != QPOS_SIZE or len(qpos) == 0:
        raise ValueError(f"qpos must be (T >= 1, {QPOS_SIZE}), got {qpos.shape}")
    if not rate > 0:
        raise ValueError(f"rate must be positive, got {rate}")
    skeleton = humanoid_skeleton()
    states = body_states_from_motion(qpos, np.zeros((len(qpos), QVEL_SIZE)))
    world = Rotation.from_quat(states.quat[..., [1, 2, 3, 0]].reshape(-1, 4)).as_matrix().reshape(len(qpos), -1, 3, 3)
    c = FILE_TO_WORLD
    local = np.empty_like(world)
    for j, p in enumerate(skeleton.parents):
        relative = world[:, j] if p < 0 else np.swapaxes(world[:, p], -1, -2) @ world[:, j]
        local[:, j] = c.T @ relative @ c
    angles = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler(EULER_ORDER, degrees=True)
    angles = np.unwrap(angles.reshape(len(qpos), -1, 3), period=360.0, axis=0)
    root = _to_file(states.pos[:, 0]) * CENTIMETRES

    lines = ["HIERARCHY"]
    children: dict[int, list[int]] = {j: [] for j in range(len(skeleton.names))}
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(j)

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.6f}" for x in v)

    def write_joint(j: int, depth: int) -> None:
        pad = "  " * depth
        if skeleton.parents[j] < 0:
            lines.append(f"{pad}ROOT {skeleton.names[j]}")
        else:
            lines.append(f"{pad}JOINT {skeleton.names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {fmt(_to_file(skeleton.offsets[j]) * CENTIMETRES)}")
        channels = ROOT_CHANNELS if skeleton.parents[j] < 0 else JOINT_CHANNELS
        lines.append(f"{pad}  CHANNELS {len(channels.split())} {channels}")
        for child in children[j]:
            write_joint(child, depth + 1)
        if j in skeleton.end_sites:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {fmt(_to_file(skeleton.end_sites[j]) * CENTIMETRES)}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    write_joint(0, 0)
    # Channel values in the hierarchy's (depth-first) joint order.
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for child in children[j]:
            visit(child)

    visit(0)
    lines += ["MOTION", f"Frames: {len(qpos)}", f"Frame Time: {1.0 / rate:.8f}"]
    per_frame = np.concatenate([root[:, None, :], angles[:, order]], axis=1).reshape(len(qpos), -1)
    lines += [fmt(row) for row in per_frame]
    return "\n".join(lines) + "\n"


def write_bvh(path: Path | str, qpos: np.ndarray, rate: float) -> Path:
    """Write ``motion_to_bvh(qpos, rate)`` to ``path`` atomically."""
    text = motion_to_bvh(qpos, rate)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


@dataclass(frozen=True)
class BvhSummary:
    output: str
    clip: str
    fighter: int
    frames: int
    rate: float


def export_bvh(dataset: Path | str, output: Path | str, clip: str | None = None, fighter: int | None = None) -> BvhSummary:
    """Export one fighter of a ds.h5 clip / duo.h5 pair as BVH (``fighter``: 0 or 1, duo.h5 only)."""
    from maaip.eval.clips import fighter_of, select_motion

    require_suffix(output, ".bvh", "the clip is exported as BVH")  # so never one of the .h5 inputs
    motion = select_motion(dataset, clip)
    f = fighter_of(motion, clip, fighter)
    write_bvh(output, motion.qpos[:, f], motion.rate)
    return BvhSummary(str(output), motion.names[f], f, len(motion.qpos), motion.rate)
