"""Joint maps: which BVH joint is a target at which point of the humanoid.

A joint map is a TOML file (built in: ``maaip/data/jointmaps/{cmu,bandai_namco,generic,maaip}.toml``)::

    name = "cmu"
    description = "CMU mocap (ASF joint names)"
    joint = [
      { name = "lfemur", body = "left_thigh", offset = [0.0, 0.0, 0.0], weight = 1.0, orient = false },
      ...
    ]

``name`` is the BVH joint (matched case-insensitively, after an actor prefix as for marker
labels), ``body`` one of ``maaip.sim.humanoid.BODY_NAMES``, ``offset`` the point in that body's
frame (m), ``weight`` its weight in the fit (default 1), ``orient`` whether the joint's world
orientation is a target too (default false). Orientation targets become three extra points per
joint, at ``offset + L e_k`` on the body, whose targets are the joint position plus
``R_joint C (L e_k)``; the constant rotation C between the BVH joint frame and the body frame
is calibrated per actor from a position-only fit (chordal mean of R_jointᵀ R_body over frames),
so rest-pose conventions (T-pose, Bandai's +X rest pose) never matter.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from maaip.data.markersets import split_label
from maaip.errors import MaaipError, read_toml
from maaip.sim.humanoid import BODY_NAMES

BUILTIN_JOINT_MAPS: tuple[str, ...] = ("cmu", "bandai_namco", "generic", "maaip")
#: Lever arm of the orientation points (m).
ORIENT_LEVER = 0.1


@dataclass(frozen=True)
class JointTarget:
    name: str
    body: str
    offset: tuple[float, float, float]
    weight: float = 1.0
    orient: bool = False


@dataclass(frozen=True)
class JointMap:
    name: str
    description: str
    joints: tuple[JointTarget, ...]


def parse_joint_map(data: dict, source: str) -> JointMap:
    """Validate a parsed joint-map TOML document; errors name ``source``."""
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise MaaipError(f"{source}: joint map needs a string 'name'")
    tables = data.get("joint")
    if not isinstance(tables, list) or not tables:
        raise MaaipError(f"{source}: joint map needs a non-empty 'joint' list")
    joints = []
    for i, t in enumerate(tables):
        where = f"{source}: joint #{i + 1}"
        if not isinstance(t, dict):
            raise MaaipError(f"{where}: must be a table")
        unknown = set(t) - {"name", "body", "offset", "weight", "orient"}
        if unknown:
            raise MaaipError(f"{where}: unknown key(s) {sorted(unknown)}")
        jname, body = t.get("name"), t.get("body")
        if not isinstance(jname, str) or not jname:
            raise MaaipError(f"{where}: needs a string 'name'")
        if body not in BODY_NAMES:
            raise MaaipError(f"{where} ({jname}): body {body!r} is not one of {', '.join(BODY_NAMES)}")
        offset = t.get("offset", [0.0, 0.0, 0.0])
        if not isinstance(offset, list) or len(offset) != 3 or not all(isinstance(v, (int, float)) for v in offset):
            raise MaaipError(f"{where} ({jname}): 'offset' must be three numbers")
        weight = t.get("weight", 1.0)
        if not isinstance(weight, (int, float)) or weight <= 0:
            raise MaaipError(f"{where} ({jname}): 'weight' must be a positive number")
        orient = t.get("orient", False)
        if not isinstance(orient, bool):
            raise MaaipError(f"{where} ({jname}): 'orient' must be true or false")
        joints.append(JointTarget(jname, body, tuple(float(v) for v in offset), float(weight), orient))
    return JointMap(name, str(data.get("description", "")), tuple(joints))


def load_joint_map_file(path: Path | str) -> JointMap:
    path = Path(path)
    return parse_joint_map(read_toml(path, "joint map"), str(path))


@lru_cache(maxsize=1)
def builtin_joint_maps() -> dict[str, JointMap]:
    root = resources.files("maaip.data") / "jointmaps"
    return {n: load_joint_map_file(Path(str(root / f"{n}.toml"))) for n in BUILTIN_JOINT_MAPS}


def load_joint_map(name_or_path: str | Path) -> JointMap:
    maps = builtin_joint_maps()
    if isinstance(name_or_path, str) and name_or_path in maps:
        return maps[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() == ".toml" or path.exists():
        return load_joint_map_file(path)
    raise MaaipError(f"{name_or_path}: not a built-in joint map ({', '.join(maps)}) nor a TOML file")


def match_joints(labels: list[str], jmap: JointMap) -> list[tuple[int, JointTarget]]:
    """(label index, joint target) for every joint of the map found among ``labels``."""
    names = {j.name.lower(): j for j in jmap.joints}
    out, used = [], set()
    for i, label in enumerate(labels):
        hit = split_label(label, set(names))
        if hit is not None and hit[1].lower() not in used:
            used.add(hit[1].lower())
            out.append((i, names[hit[1].lower()]))
    return out


def detect_joint_map(labels: list[str]) -> JointMap:
    """The built-in map matching most labels (ties: the first of BUILTIN_JOINT_MAPS)."""
    best, best_n = None, 0
    for jmap in builtin_joint_maps().values():
        n = len(match_joints(labels, jmap))
        if n > best_n:
            best, best_n = jmap, n
    if best is None or best_n < 6:
        raise MaaipError(f"no joint map fits these BVH joints ({', '.join(labels[:8])}...); "
                         f"write one (see maaip/data/retarget/bvh_map.py)")
    return best


def orientation_offsets(source_rot: np.ndarray, body_rot: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Constant rotations C (J, 3, 3) with R_body ≈ R_source C: projected mean of R_sourceᵀ R_body.

    source_rot, body_rot (T, J, 3, 3); valid (T, J).
    """
    rel = np.einsum("tjki,tjkl->tjil", source_rot, body_rot)  # R_sᵀ R_b
    mean = (rel * valid[..., None, None]).sum(0)
    u, _, vt = np.linalg.svd(mean)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), NaN allowed -> (..., 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(*q.shape[:-1], 3, 3)
