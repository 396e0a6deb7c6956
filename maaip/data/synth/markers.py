"""Markers on the simulated fighter: body poses from MuJoCo, markers at their nominal offsets.

For marker m on body b with offset o_m (body frame, from the marker set TOML)::

    x_m(t) = p_b(t) + R_b(t) o_m

with (p_b, R_b) the body frame pose that :func:`maaip.sim.kinematics.body_states_from_motion`
reads from MuJoCo's own kinematics of the MJCF.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from maaip.data.markersets import MarkerDef, MarkerSet, load_markerset
from maaip.sim.humanoid import BODY_NAMES, QVEL_SIZE
from maaip.sim.kinematics import body_states_from_motion

MARKERSET = "qualisys_animation"
#: Optional markers added to the 42 core ones: 44 per fighter in sparring, 46 (the paper's
#: count) in shadow boxing.
SPAR_OPTIONAL: tuple[str, ...] = ("LHandIn", "RHandIn")
SHADOW_OPTIONAL: tuple[str, ...] = ("LHandIn", "RHandIn", "LElbowIn", "RElbowIn")


def marker_layout(optional: tuple[str, ...], markerset: MarkerSet | None = None) -> list[MarkerDef]:
    """The set's required markers plus the named optional ones, in the set's order."""
    ms = markerset or load_markerset(MARKERSET)
    wanted = {o.lower() for o in optional}
    unknown = wanted - {m.name.lower() for m in ms.markers if m.optional}
    if unknown:
        raise ValueError(f"not optional markers of {ms.name}: {sorted(unknown)}")
    return [m for m in ms.markers if not m.optional or m.name.lower() in wanted]


#: Frames per MuJoCo batch (one MjData per frame, ~10 kB each).
CHUNK = 4096


def place_markers(qpos: np.ndarray, markers: list[MarkerDef]) -> np.ndarray:
    """(T, M, 3) marker positions (m) on a fighter moving with qpos (T, 35)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    index = np.array([BODY_NAMES.index(m.body) for m in markers])
    offsets = np.array([m.offset for m in markers])
    out = np.empty((len(qpos), len(markers), 3))
    for start in range(0, len(qpos), CHUNK):
        q = qpos[start:start + CHUNK]
        states = body_states_from_motion(q, np.zeros((len(q), QVEL_SIZE)))
        quat = states.quat[:, index].reshape(-1, 4)  # (w, x, y, z)
        rot = Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_matrix().reshape(len(q), len(markers), 3, 3)
        out[start:start + len(q)] = states.pos[:, index] + np.einsum("tmij,mj->tmi", rot, offsets)
    return out
