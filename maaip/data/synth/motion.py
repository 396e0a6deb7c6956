"""Turn a :class:`~maaip.data.synth.choreography.Script` into humanoid qpos (F, T, 35).

1. Footwork: a step planner keeps each foot planted (fixed position and yaw on the floor)
   until its place in the stance frame (the script's stance centre and heading) has moved more
   than ``STEP_TRIGGER`` away, then steps it there (at most ``MAX_STEP``) along a
   minimum-jerk path with a 5 cm lift, one foot at a time.
2. The body follows the feet: the pelvis is placed midway between them (smoothed), so it
   flows through the steps instead of leaving a leg behind.
3. Upper body and root offsets: posture keyframes interpolated with a monotone cubic (PCHIP:
   C1, no overshoot, so keyframes inside the joint ranges give a trajectory inside them).
4. Punches: at each punch's peak keyframe the punching arm (shoulder 3 + elbow) is solved by
   damped least squares so the glove centre reaches the target: the opponent's head sphere or
   chest (where it is at the aim time), 1.5 cm deep, or a virtual opponent 0.95 m ahead in
   shadow boxing. A target out of reach leaves the arm extended toward it (a miss).
5. Legs: closed-form IK for the foot poses (:func:`leg_ik`). Planted feet pivot about the
   front edge of the sole: the rear heel is always a little raised, and a heel rises further
   when the leg would otherwise be out of reach or out of ankle range, so a planted foot
   neither slides nor goes through the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from maaip.data.fk import DTYPE, body_points, forward_kinematics, quat_to_matrix
from maaip.data.synth import poses as P
from maaip.data.synth.choreography import LEAD_FOOT, REAR_FOOT, Script, _curve
from maaip.data.synth.ik import BODY_INDEX, PointTarget, body_point_positions, solve_ik
from maaip.sim.humanoid import joint_ranges

#: Ankle (foot body origin) height when the foot is flat: the sole is 7 cm below it.
ANKLE_HEIGHT = 0.0702
SOLE_DEPTH = 0.07
STEP_TRIGGER = 0.05  # m (+ 0.25 m per rad of yaw) before a foot steps
STEP_S = 0.2
MAX_STEP = 0.28  # m, longest step (the goal is cut back toward the planted position)
STEP_LIFT = 0.05
STEP_GAP_S = 0.03
PENETRATION = 0.015
ARM_REACH = 0.58  # m, shoulder to glove centre with the elbow almost straight (0.28 + 0.27 + 0.06)
SHADOW_TARGET = {"head": 1.40, "body": 1.15}
SHADOW_DISTANCE = 0.95


@dataclass
class FootTrack:
    """Per frame: ankle position (T, 3), yaw (T,), and whether the foot is planted (T,)."""

    pos: np.ndarray
    yaw: np.ndarray
    planted: np.ndarray


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _foot_goal(center: np.ndarray, heading: np.ndarray, place: tuple[float, float, float]
               ) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(heading), np.sin(heading)
    x, y, yaw = place
    return np.stack([center[..., 0] + c * x - s * y, center[..., 1] + s * x + c * y], axis=-1), heading + yaw


def plan_feet(center: np.ndarray, heading: np.ndarray, rate: float) -> tuple[FootTrack, FootTrack]:
    """Lead (left) and rear (right) foot tracks for a stance centre (T, 2) and heading (T,)."""
    n = len(center)
    goals = [_foot_goal(center, heading, LEAD_FOOT), _foot_goal(center, heading, REAR_FOOT)]
    plant_xy = [g[0][0].copy() for g in goals]
    plant_yaw = [float(g[1][0]) for g in goals]
    pos = [np.zeros((n, 3)), np.zeros((n, 3))]
    yaw = [np.zeros(n), np.zeros(n)]
    planted = [np.ones(n, dtype=bool), np.ones(n, dtype=bool)]
    step_frames = int(round(STEP_S * rate))
    gap = int(round(STEP_GAP_S * rate))
    k = 0
    ready = 0
    while k < n:
        if k >= ready:
            ahead = min(k + step_frames, n - 1)
            errors = []
            for f in range(2):
                dxy = np.linalg.norm(goals[f][0][ahead] - plant_xy[f])
                dyaw = abs((goals[f][1][ahead] - plant_yaw[f] + np.pi) % (2 * np.pi) - np.pi)
                errors.append(dxy + 0.25 * dyaw)
            f = int(np.argmax(errors))
            if errors[f] > STEP_TRIGGER and k + step_frames < n:
                start_xy, start_yaw = plant_xy[f].copy(), plant_yaw[f]
                goal_xy, goal_yaw = goals[f][0][ahead].copy(), float(goals[f][1][ahead])
                length = np.linalg.norm(goal_xy - start_xy)
                if length > MAX_STEP:
                    goal_xy = start_xy + (goal_xy - start_xy) * (MAX_STEP / length)
                goal_yaw = start_yaw + ((goal_yaw - start_yaw + np.pi) % (2 * np.pi) - np.pi)
                s = np.arange(1, step_frames + 1) / step_frames
                m = _min_jerk(s)
                sl = slice(k + 1, k + 1 + step_frames)
                pos[f][sl, :2] = start_xy + (goal_xy - start_xy) * m[:, None]
                pos[f][sl, 2] = ANKLE_HEIGHT + STEP_LIFT * np.sin(np.pi * s)
                yaw[f][sl] = start_yaw + (goal_yaw - start_yaw) * m
                planted[f][sl] = False
                planted[f][k + step_frames] = True
                other = 1 - f
                pos[other][k:k + 1 + step_frames, :2] = plant_xy[other]
                pos[other][k:k + 1 + step_frames, 2] = ANKLE_HEIGHT
                yaw[other][k:k + 1 + step_frames] = plant_yaw[other]
                pos[f][k, :2], pos[f][k, 2], yaw[f][k] = start_xy, ANKLE_HEIGHT, start_yaw
                plant_xy[f], plant_yaw[f] = goal_xy, goal_yaw
                k += step_frames + 1
                ready = k + gap
                continue
        for f in range(2):
            pos[f][k, :2], pos[f][k, 2], yaw[f][k] = plant_xy[f], ANKLE_HEIGHT, plant_yaw[f]
        k += 1
    return FootTrack(pos[0], yaw[0], planted[0]), FootTrack(pos[1], yaw[1], planted[1])


def solve_legs(qpos: np.ndarray, lead: FootTrack, rear: FootTrack) -> np.ndarray:
    """qpos (T, 35) with both legs solved for the foot tracks (left = lead, right = rear).

    A foot whose ankle would be out of the leg's reach (hip-ankle distance > ``REACH``)
    raises its heel, pivoting about the front edge of the sole, as a boxer's rear heel does
    in a cross (the rear heel is always a little raised); the pitch is smoothed in time.
    """
    out = qpos.copy()
    root_rot = Rotation.from_quat(qpos[:, [4, 5, 6, 3]]).as_matrix()
    root_pos = _within_reach(qpos[:, :3], root_rot, lead, rear)
    out[:, :3] = root_pos
    for side, track in (("left", lead), ("right", rear)):
        hip = root_pos + root_rot @ _tree().offset_pos[BODY_INDEX[f"{side}_thigh"]]
        pitch = _heel_pitch(hip, track, REAR_HEEL_PITCH if side == "right" else 0.0)
        pivot = track.pos + np.einsum("tij,j->ti", rot_z(track.yaw), _TOE_EDGE)
        for attempt in range(2):
            rot = Rotation.from_euler("ZY", np.stack([track.yaw, pitch], axis=1)).as_matrix()
            ankle = pivot - np.einsum("tij,j->ti", rot, _TOE_EDGE)
            angles = leg_ik(root_pos, root_rot, side, ankle, rot, clamp=attempt == 1)
            if attempt == 0:
                # A deep crouch can ask the ankle for more dorsiflexion than it has: lift the heel
                # by the shortfall instead (pitch reduces the dorsiflexion one-for-one).
                ankle_y = P.LEG_HINGES[side][5]
                lowest = joint_ranges()[ankle_y, 0] + np.radians(1.0)
                short = np.clip(lowest - angles[:, 5], 0.0, None)
                pitch = np.minimum(pitch + _smooth_bump(short), MAX_HEEL_PITCH)
        out[:, 7 + np.array(P.LEG_HINGES[side])] = angles
    return out


def _within_reach(root_pos: np.ndarray, root_rot: np.ndarray, lead: FootTrack, rear: FootTrack) -> np.ndarray:
    """Root positions moved (smoothly) toward any foot that is further than ``ROOT_REACH`` from
    its hip, horizontally: the body follows a long step instead of the leg overstretching (a
    rear leg left behind raises its heel instead, see :func:`solve_legs`)."""
    from scipy.ndimage import gaussian_filter1d

    pos = root_pos.copy()
    for _ in range(4):
        shift = np.zeros_like(pos)
        for side, track in (("left", lead), ("right", rear)):
            hip = pos + root_rot @ _tree().offset_pos[BODY_INDEX[f"{side}_thigh"]]
            v = track.pos - hip
            d = np.linalg.norm(v, axis=1, keepdims=True)
            shift[:, :2] += (np.clip(d - ROOT_REACH, 0.0, None) * v / d)[:, :2]
        if not shift.any():
            break
        pos += gaussian_filter1d(shift * 1.5, sigma=3.0, axis=0, mode="nearest")
    return pos


def _smooth_bump(x: np.ndarray) -> np.ndarray:
    """A smooth envelope at least as large as ``x`` around its peaks (max filter, then Gaussian)."""
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d

    return gaussian_filter1d(maximum_filter1d(x, size=25, mode="nearest"), sigma=4.0, mode="nearest") * 1.3


def _tree():
    from maaip.data.fk import kinematic_tree

    return kinematic_tree()


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(angle[:, None] * axis[None]).as_matrix()


def leg_ik(root_pos: np.ndarray, root_rot: np.ndarray, side: str, ankle: np.ndarray, foot_rot: np.ndarray,
           clamp: bool = True) -> np.ndarray:
    """Closed-form leg IK: hip (x, y, z), knee, ankle (x, y, z) angles (T, 7) that put the foot
    body at ``ankle`` (T, 3) with orientation ``foot_rot`` (T, 3, 3).

    Knee flexion θ from the hip-ankle distance d: d² = L1² + L2² + 2 L1 L2 cos θ. The one
    redundant DoF (swivel about the hip-ankle line) is fixed by keeping the knee in the plane of
    that line and the foot's forward axis. Hip and ankle angles are intrinsic XYZ Euler angles
    of the remaining rotations (MuJoCo applies a body's hinges x, y, z in order). With ``clamp``
    the angles are clamped into the joint ranges.
    """
    tree = _tree()
    thigh, shin, foot = (BODY_INDEX[f"{side}_{b}"] for b in ("thigh", "shin", "foot"))
    knee_j = P.LEG_HINGES[side][3]
    l1 = float(np.linalg.norm(tree.offset_pos[shin]))
    l2 = float(np.linalg.norm(tree.offset_pos[foot]))
    hip = root_pos + root_rot @ tree.offset_pos[thigh]
    v = ankle - hip
    d = np.clip(np.linalg.norm(v, axis=1), abs(l1 - l2) + 1e-6, l1 + l2 - 1e-9)
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    knee = np.arccos(np.clip((d**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0))
    alpha = np.arccos(np.clip((l1**2 + d**2 - l2**2) / (2 * l1 * d), -1.0, 1.0))
    fwd = foot_rot[:, :, 0]
    w = fwd - np.sum(fwd * u, axis=1, keepdims=True) * u
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    thigh_dir = np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * w
    z_t = -thigh_dir
    x_t = -np.sin(alpha)[:, None] * u + np.cos(alpha)[:, None] * w
    y_t = np.cross(z_t, x_t)
    r_thigh = np.stack([x_t, y_t, z_t], axis=2)
    hip_local = np.einsum("ji,tjk->tik", tree.offset_rot[thigh], np.einsum("tji,tjk->tik", root_rot, r_thigh))
    hip_angles = Rotation.from_matrix(hip_local).as_euler("XYZ")
    r_shin = r_thigh @ tree.offset_rot[shin] @ _axis_rotation(tree.hinge_axis[knee_j], knee)
    ankle_local = np.einsum("tji,tjk->tik", r_shin @ tree.offset_rot[foot], foot_rot)
    ankle_angles = Rotation.from_matrix(ankle_local).as_euler("XYZ")
    angles = np.concatenate([hip_angles, knee[:, None], ankle_angles], axis=1)
    if not clamp:
        return angles
    rng = joint_ranges()[P.LEG_HINGES[side]]
    return np.clip(angles, rng[:, 0], rng[:, 1])


#: Boxers stand on the ball of the rear foot.
REAR_HEEL_PITCH = np.radians(15.0)
REACH = 0.85  # m, hip to ankle (thigh 0.44 + shin 0.43, knee nearly straight)
ROOT_REACH = 0.83  # m, beyond this the pelvis follows the foot
MAX_HEEL_PITCH = np.radians(40.0)
_TOE_EDGE = np.array([0.16, 0.0, -SOLE_DEPTH])  # front-bottom edge of the sole, foot frame


def rot_z(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((len(yaw), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def _heel_pitch(hip: np.ndarray, track: FootTrack, minimum: float) -> np.ndarray:
    """Smallest heel-raise pitch (T,), at least ``minimum``, that brings the ankle within reach."""
    grid = np.linspace(minimum, MAX_HEEL_PITCH, 41)
    rz = rot_z(track.yaw)
    pivot = track.pos + np.einsum("tij,j->ti", rz, _TOE_EDGE)
    best = np.full(len(hip), MAX_HEEL_PITCH)
    found = np.zeros(len(hip), dtype=bool)
    for phi in grid:
        ry = Rotation.from_euler("Y", phi).as_matrix()
        ankle = pivot - np.einsum("tij,j->ti", rz, ry @ _TOE_EDGE)
        ok = ~found & (np.linalg.norm(ankle - hip, axis=1) <= REACH)
        best[ok] = phi
        found |= ok
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d

    widened = maximum_filter1d(best, size=21, mode="nearest")
    return np.minimum(gaussian_filter1d(widened, sigma=4.0, mode="nearest"), MAX_HEEL_PITCH)


def _posture_track(keys: list[tuple[float, np.ndarray]], times: np.ndarray) -> np.ndarray:
    return _curve([(t, *p) for t, p in keys], times)


def _target_point(script: Script, pre: list[np.ndarray], body: np.ndarray, punch, frame_aim: int) -> np.ndarray:
    if punch.opponent is None:
        c = body[punch.actor, frame_aim]
        psi = script.heading[punch.actor, frame_aim]
        return np.array([c[0] + SHADOW_DISTANCE * np.cos(psi), c[1] + SHADOW_DISTANCE * np.sin(psi),
                         SHADOW_TARGET[punch.target]])
    q = pre[punch.opponent][frame_aim:frame_aim + 1]
    if punch.target == "head":
        return body_point_positions(q, "head", P.HEAD_LOCAL)[0]
    return body_point_positions(q, "torso", P.CHEST_LOCAL)[0]


def _solve_punches(script: Script, pre: list[np.ndarray], body: np.ndarray) -> None:
    """Fill each punch's peak keyframes with the arm solved toward its target."""
    rate = script.rate
    for punch in script.punches:
        fs = script.fighters[punch.actor]
        k_peak = int(round(punch.t_peak * rate))
        k_aim = int(round(punch.aim_time * rate))
        peak_post = fs.keys[punch.key_index][1]
        q = P.qpos_from_posture(body[punch.actor, k_peak:k_peak + 1],
                                script.heading[punch.actor, k_peak:k_peak + 1], peak_post[None])
        side = P.PUNCHES[punch.kind]["hand"]
        shoulder = body_point_positions(q, f"{side}_upper_arm", (0.0, 0.0, 0.0))[0]
        point = _target_point(script, pre, body, punch, k_aim)
        radius = 0.0 if punch.opponent is None else (P.HEAD_RADIUS if punch.target == "head" else P.CHEST_RADIUS)
        u = point - shoulder
        u /= np.linalg.norm(u)
        goal = point - u * (radius + P.GLOVE_RADIUS - PENETRATION) if radius else point
        # Out of reach: aim at the nearest reachable point on the line, so the arm extends
        # straight toward the target instead of contorting.
        if np.linalg.norm(goal - shoulder) > ARM_REACH:
            goal = shoulder + ARM_REACH * (goal - shoulder) / np.linalg.norm(goal - shoulder)
        solved = solve_ik(q, P.ARM_HINGES[side], [PointTarget(f"{side}_hand", P.GLOVE_LOCAL, goal[None])],
                          q_ref=q[0, 7:], pull=3e-3, iterations=40)
        arm = np.array(P.ARM_HINGES[side])
        for idx in (punch.key_index, punch.key_index + 1):
            fs.keys[idx][1][arm] = solved[0, 7 + arm]


def render(script: Script) -> np.ndarray:
    """(F, T, 35) qpos of every fighter of ``script`` (punch keyframes are filled in place)."""
    times = script.times
    n_f = len(script.fighters)
    feet = [plan_feet(script.center[f], script.heading[f], script.rate) for f in range(n_f)]
    body = np.stack([body_center(lead, rear, script.heading[f], script.rate) for f, (lead, rear) in enumerate(feet)])
    pre = [P.qpos_from_posture(body[f], script.heading[f], _posture_track(fs.keys, times),
                               bounce=script.bounce[f]) for f, fs in enumerate(script.fighters)]
    _solve_punches(script, pre, body)
    out = np.zeros((n_f, script.n_frames, 35))
    for f, fs in enumerate(script.fighters):
        qpos = P.qpos_from_posture(body[f], script.heading[f], _posture_track(fs.keys, times),
                                   bounce=script.bounce[f])
        out[f] = solve_legs(qpos, *feet[f])
    return out


def body_center(lead: FootTrack, rear: FootTrack, heading: np.ndarray, rate: float) -> np.ndarray:
    """Stance centre (T, 2) the body actually has: midway between the feet (less their nominal
    mean offset), smoothed (Gaussian, σ = 60 ms) so the pelvis flows through the steps."""
    from scipy.ndimage import gaussian_filter1d

    off = 0.5 * (np.array(LEAD_FOOT[:2]) + np.array(REAR_FOOT[:2]))
    c, s = np.cos(heading), np.sin(heading)
    mid = 0.5 * (lead.pos[:, :2] + rear.pos[:, :2])
    center = mid - np.stack([c * off[0] - s * off[1], s * off[0] + c * off[1]], axis=1)
    return gaussian_filter1d(center, sigma=0.06 * rate, axis=0, mode="nearest")


# ------------------------------------------------------------------------------------------
# Geometry checks on rendered motion (used for contact and for the tests).

#: Spheres approximating each fighter for contact tests: (body, local centre, radius).
CONTACT_SPHERES: tuple[tuple[str, tuple[float, float, float], float], ...] = (
    ("head", P.HEAD_LOCAL, P.HEAD_RADIUS),
    ("torso", (0.0, -0.06, 0.22), 0.11), ("torso", (0.0, 0.06, 0.22), 0.11), ("torso", (0.0, 0.0, 0.05), 0.085),
    ("pelvis", (0.0, 0.0, 0.0), 0.095),
    ("right_hand", P.GLOVE_LOCAL, P.GLOVE_RADIUS), ("left_hand", P.GLOVE_LOCAL, P.GLOVE_RADIUS),
    ("right_lower_arm", (0.0, 0.0, -0.06), 0.038), ("right_lower_arm", (0.0, 0.0, -0.17), 0.038),
    ("left_lower_arm", (0.0, 0.0, -0.06), 0.038), ("left_lower_arm", (0.0, 0.0, -0.17), 0.038),
    ("right_upper_arm", (0.0, 0.0, -0.13), 0.045), ("left_upper_arm", (0.0, 0.0, -0.13), 0.045),
)
STRIKING = {"right_hand", "left_hand", "right_lower_arm", "left_lower_arm"}


def sphere_centres(qpos: np.ndarray) -> np.ndarray:
    """(T, S, 3) world centres of :data:`CONTACT_SPHERES` for qpos (T, 35)."""
    q = torch.as_tensor(qpos, dtype=DTYPE)
    kin = forward_kinematics(q[:, :3], quat_to_matrix(q[:, 3:7]), q[:, 7:])
    bodies = torch.as_tensor([BODY_INDEX[b] for b, _, _ in CONTACT_SPHERES])
    local = torch.as_tensor([c for _, c, _ in CONTACT_SPHERES], dtype=DTYPE)
    return body_points(kin, bodies, local.expand(len(q), -1, -1)).numpy()


@dataclass
class Contacts:
    """Per frame: whether the fighters touch (T,), the contact point (T, 3; NaN if none) and
    the (body of A, body of B) pair with the deepest overlap."""

    touching: np.ndarray
    point: np.ndarray
    bodies: list[tuple[str, str] | None]
    speed: np.ndarray  # (T,) m/s, closing speed of the touching spheres (0 where none)


def contacts(qpos_a: np.ndarray, qpos_b: np.ndarray, slack: float = 0.005, chunk: int = 8192) -> Contacts:
    """Sphere-model contacts between two fighters where at least one side is a glove or forearm."""
    ca, cb = sphere_centres(qpos_a), sphere_centres(qpos_b)
    radii = np.array([r for _, _, r in CONTACT_SPHERES])
    striking = np.array([b in STRIKING for b, _, _ in CONTACT_SPHERES])
    n_s = len(radii)
    best = np.zeros(len(ca), dtype=np.int64)
    depth = np.zeros(len(ca))
    for start in range(0, len(ca), chunk):  # (chunk, S, S, 3) temporaries stay small
        sl = slice(start, start + chunk)
        gap = np.linalg.norm(ca[sl, :, None] - cb[sl, None, :], axis=-1) - (radii[:, None] + radii[None, :])
        gap[:, ~striking[:, None] & ~striking[None, :]] = np.inf
        flat = gap.reshape(len(gap), -1)
        best[sl] = flat.argmin(axis=1)
        depth[sl] = flat[np.arange(len(flat)), best[sl]]
    touching = depth <= slack
    ia, ib = np.unravel_index(best, (n_s, n_s))
    point = np.full((len(ca), 3), np.nan)
    w = radii[ia] / (radii[ia] + radii[ib])
    mid = ca[np.arange(len(ca)), ia] + w[:, None] * (cb[np.arange(len(cb)), ib] - ca[np.arange(len(ca)), ia])
    point[touching] = mid[touching]
    names = [(CONTACT_SPHERES[a][0], CONTACT_SPHERES[b][0]) if t else None for a, b, t in zip(ia, ib, touching)]
    rate_dt = np.zeros(len(ca))
    frames = np.arange(1, len(ca))
    rel_now = cb[frames, ib[1:]] - ca[frames, ia[1:]]
    rel_before = cb[frames - 1, ib[1:]] - ca[frames - 1, ia[1:]]
    rate_dt[1:] = np.linalg.norm(rel_now - rel_before, axis=1)  # m per frame
    return Contacts(touching, point, names, np.where(touching, rate_dt, 0.0))


def foot_sole_heights(qpos: np.ndarray) -> np.ndarray:
    """(T, 2, 4) heights of the sole corners of the left and right foot boxes (heel corners
    first, then the front edge)."""
    corners = [(x, y, -SOLE_DEPTH) for x in (-0.06, 0.16) for y in (-0.045, 0.045)]
    q = torch.as_tensor(np.asarray(qpos), dtype=DTYPE)
    kin = forward_kinematics(q[:, :3], quat_to_matrix(q[:, 3:7]), q[:, 7:])
    bodies = torch.as_tensor([BODY_INDEX[b] for b in ("left_foot", "right_foot") for _ in corners])
    local = torch.as_tensor(corners * 2, dtype=DTYPE).expand(len(q), -1, -1)
    return body_points(kin, bodies, local).numpy()[..., 2].reshape(len(q), 2, 4)
