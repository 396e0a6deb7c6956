"""Boxing postures of the fighter: guard, block, slip, punch styles, as posture vectors.

A *posture* is what the choreography keyframes: the 14 upper-body hinges (abdomen, neck,
both arms; ``qpos[7:21]``) followed by root offsets in the fighter's heading frame
(x toward the opponent, y to the left, z up)::

    [h_0 .. h_13, forward (m), lateral (m), height (m), yaw (rad), pitch (rad)]

The root of a fighter whose stance centre is ``c`` and heading ``ψ`` is placed at
``c + Rz(ψ)(forward, lateral) + (STANCE_HEIGHT + height) ẑ`` with orientation
``Rz(ψ + BASE_YAW + yaw) Ry(BASE_PITCH + pitch)``: an orthodox stance, the body turned
30° to the right (left shoulder toward the opponent) and leaning slightly forward.

Guard and block arm angles are solved once by IK in the canonical frame (ψ = 0, c = 0), so
they are defined by where the gloves should be relative to the head, not by hand-tuned angles.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from maaip.data.synth.ik import HINGE_INDEX, PointTarget, body_point_positions, clamp_hinges, hinges, solve_ik
from maaip.sim.humanoid import standing_qpos

N_UPPER = 14  # abdomen 3, neck 3, right arm 4, left arm 4: qpos[7:21]
POSTURE_SIZE = N_UPPER + 5
FWD, LAT, HEIGHT, YAW, PITCH = range(N_UPPER, POSTURE_SIZE)

STANCE_HEIGHT = 0.90  # pelvis height in stance (standing: 0.98), knees bent
BASE_YAW = np.radians(-30.0)
BASE_PITCH = np.radians(5.0)
#: Glove centre in the hand's frame (the glove geom's position).
GLOVE_LOCAL = (0.0, 0.0, -0.06)
GLOVE_RADIUS = 0.065
HEAD_LOCAL = (0.0, 0.0, 0.14)
HEAD_RADIUS = 0.105
#: Centre of the chest capsule in the torso frame, and the capsule's radius.
CHEST_LOCAL = (0.0, 0.0, 0.22)
CHEST_RADIUS = 0.11

ARM_HINGES = {"left": hinges("left_shoulder", "left_elbow"), "right": hinges("right_shoulder", "right_elbow")}
LEG_HINGES = {"left": hinges("left_hip", "left_knee", "left_ankle"),
              "right": hinges("right_hip", "right_knee", "right_ankle")}


def posture(base: np.ndarray | None = None, root: dict[str, float] | None = None, **degrees: float) -> np.ndarray:
    """A posture vector: ``base`` (default zeros) with hinges set in degrees and root offsets
    (``forward``, ``lateral``, ``height`` in m; ``yaw``, ``pitch`` in degrees)."""
    out = np.zeros(POSTURE_SIZE) if base is None else np.array(base, dtype=np.float64)
    for name, value in degrees.items():
        out[HINGE_INDEX[name]] = np.radians(value)
    for key, value in (root or {}).items():
        slot = {"forward": FWD, "lateral": LAT, "height": HEIGHT, "yaw": YAW, "pitch": PITCH}[key]
        out[slot] = np.radians(value) if key in ("yaw", "pitch") else value
    out[:N_UPPER] = clamp_hinges(np.concatenate([out[:N_UPPER], np.zeros(28 - N_UPPER)]))[:N_UPPER]
    return out


def root_pose(center: np.ndarray, heading: np.ndarray, post: np.ndarray, bounce: np.ndarray | float = 0.0
              ) -> tuple[np.ndarray, np.ndarray]:
    """Root position (N, 3) and quaternion (N, 4, w first) from stance centres (N, 2),
    headings (N,) and postures (N, POSTURE_SIZE)."""
    center = np.atleast_2d(center)
    heading = np.atleast_1d(heading)
    post = np.atleast_2d(post)
    c, s = np.cos(heading), np.sin(heading)
    fwd, lat = post[:, FWD], post[:, LAT]
    pos = np.stack([center[:, 0] + c * fwd - s * lat, center[:, 1] + s * fwd + c * lat,
                    STANCE_HEIGHT + post[:, HEIGHT] + bounce], axis=1)
    yaw = heading + BASE_YAW + post[:, YAW]
    pitch = BASE_PITCH + post[:, PITCH]
    xyzw = Rotation.from_euler("ZY", np.stack([yaw, pitch], axis=1)).as_quat()
    return pos, np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def qpos_from_posture(center: np.ndarray, heading: np.ndarray, post: np.ndarray,
                      legs: np.ndarray | None = None, bounce: np.ndarray | float = 0.0) -> np.ndarray:
    """(N, 35) qpos: root from the posture, upper body from it, legs from ``legs`` (N, 14) or
    the stance prior."""
    post = np.atleast_2d(post)
    n = len(post)
    qpos = np.repeat(standing_qpos()[None], n, axis=0)
    qpos[:, :3], qpos[:, 3:7] = root_pose(center, heading, post, bounce)
    qpos[:, 7:7 + N_UPPER] = post[:, :N_UPPER]
    qpos[:, 7 + N_UPPER:] = stance_legs() if legs is None else legs
    return qpos


@lru_cache(maxsize=1)
def stance_legs() -> np.ndarray:
    """Leg hinges (14) of a knees-bent stance: the IK prior for footwork."""
    p = np.zeros(28)
    for side in ("right", "left"):
        p[HINGE_INDEX[f"{side}_hip_y"]] = np.radians(-22)
        p[HINGE_INDEX[f"{side}_knee"]] = np.radians(40)
        p[HINGE_INDEX[f"{side}_ankle_y"]] = np.radians(-18)
    return p[N_UPPER:]


def torso_base(style: np.ndarray | None = None) -> np.ndarray:
    """Spine and head of the guard: bent forward, torso and head turned back to the opponent."""
    base = posture(abdomen_y=10, abdomen_z=14, neck_y=-10, neck_z=16)
    if style is not None:
        base = base + style
    return base


def _solve_gloves(base: np.ndarray, left: tuple[float, float, float], right: tuple[float, float, float],
                  prior: dict[str, float]) -> np.ndarray:
    """Arm hinges of ``base`` solved so the gloves sit at ``left``/``right`` (heading frame,
    relative to the head centre) in the canonical frame."""
    start = posture(base, **prior)
    qpos = qpos_from_posture(np.zeros((1, 2)), np.zeros(1), start[None])
    head = body_point_positions(qpos, "head", HEAD_LOCAL)[0]
    free = ARM_HINGES["left"] + ARM_HINGES["right"]
    targets = [PointTarget("left_hand", GLOVE_LOCAL, head + np.asarray(left)),
               PointTarget("right_hand", GLOVE_LOCAL, head + np.asarray(right))]
    solved = solve_ik(qpos, free, targets, q_ref=qpos[0, 7:], pull=2e-3, iterations=40)
    out = start.copy()
    out[:N_UPPER] = solved[0, 7:7 + N_UPPER]
    return out


_ARMS_FLEXED = dict(left_shoulder_y=-50, left_elbow=120, left_shoulder_x=-10, left_shoulder_z=20,
                    right_shoulder_y=-50, right_elbow=120, right_shoulder_x=10, right_shoulder_z=-20)


def guard(style: np.ndarray | None = None, lead: tuple[float, float, float] = (0.24, 0.05, -0.10),
          rear: tuple[float, float, float] = (0.15, -0.07, -0.12)) -> np.ndarray:
    """Guard: lead (left) glove in front of the chin, rear glove at the right cheek, elbows in."""
    return _solve_gloves(torso_base(style), lead, rear, _ARMS_FLEXED)


def block() -> np.ndarray:
    """High block: both gloves against the forehead and cheeks, chin tucked, slight crouch."""
    return _block().copy()


@lru_cache(maxsize=1)
def _block() -> np.ndarray:
    base = posture(torso_base(), root={"height": -0.02}, abdomen_y=16, neck_y=-4)
    return _solve_gloves(base, (0.12, 0.075, 0.01), (0.11, -0.075, 0.0), _ARMS_FLEXED)


def slip(guard_posture: np.ndarray, side: str) -> np.ndarray:
    """Slip: bend the torso sideways (``right`` or ``left``), dip and turn; arms keep the guard."""
    sign = 1.0 if side == "right" else -1.0
    out = guard_posture.copy()
    out[HINGE_INDEX["abdomen_x"]] += np.radians(16) * sign
    out[HINGE_INDEX["abdomen_y"]] += np.radians(8)
    out[HINGE_INDEX["abdomen_z"]] -= np.radians(8) * sign
    out[HEIGHT] -= 0.05
    out[LAT] -= 0.05 * sign
    return posture(out)


def hit_reaction(guard_posture: np.ndarray) -> np.ndarray:
    """The head snaps back and the body gives a little after a punch lands."""
    out = guard_posture.copy()
    out[HINGE_INDEX["neck_y"]] -= np.radians(14)
    out[HINGE_INDEX["abdomen_y"]] -= np.radians(5)
    out[FWD] -= 0.03
    return posture(out)


#: Per punch: arm, torso and root changes at full extension, and the arm the IK is pulled toward.
PUNCHES: dict[str, dict] = {
    "jab": {"hand": "left", "torso": dict(abdomen_z=-10.0), "root": dict(forward=0.05, yaw=-6.0),
            "arm": dict(left_shoulder_y=-85, left_elbow=10, left_shoulder_x=-5, left_shoulder_z=40)},
    "cross": {"hand": "right", "torso": dict(abdomen_z=24.0, abdomen_y=4.0), "root": dict(forward=0.07, yaw=16.0),
              "arm": dict(right_shoulder_y=-85, right_elbow=10, right_shoulder_x=5, right_shoulder_z=-40)},
    "hook": {"hand": "left", "torso": dict(abdomen_z=-22.0, abdomen_x=-4.0), "root": dict(forward=0.02, yaw=-14.0),
             "arm": dict(left_shoulder_y=-20, left_elbow=95, left_shoulder_x=80, left_shoulder_z=80)},
}


def punch_start(guard_posture: np.ndarray, kind: str) -> np.ndarray:
    """The posture at full extension before the arm is solved: guard + torso and root changes,
    arm at the style's prior."""
    spec = PUNCHES[kind]
    out = guard_posture.copy()
    for name, value in spec["torso"].items():
        out[HINGE_INDEX[name]] += np.radians(value)
    for key, value in spec["root"].items():
        slot = {"forward": FWD, "lateral": LAT, "height": HEIGHT, "yaw": YAW, "pitch": PITCH}[key]
        out[slot] += np.radians(value) if key in ("yaw", "pitch") else value
    return posture(out, **spec["arm"])
