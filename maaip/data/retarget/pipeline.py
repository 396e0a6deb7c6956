"""Retarget the actors of a take to the humanoid: calibrate, fit every clip, refine pairs.

For one take (all of its actors together):

1. targets per actor: marker labels through the actor's marker set (nominal offsets), or BVH
   joints through a joint map (:mod:`maaip.data.retarget.bvh_map`);
2. scale per actor from segment lengths; the take's world scale s is their geometric mean;
   floor height z_f from the foot targets; every target becomes y' = s (y − z_f e_z), so the
   fitted humanoid stands on the simulator's floor (z = 0) at the humanoid's size;
3. marker offsets refined on well-tracked frames (:mod:`maaip.data.retarget.calibrate`);
4. each clip fitted (:func:`maaip.data.retarget.solve.fit`). BVH takes: joint targets are first
   rebuilt with the humanoid's bone lengths along the source bones (:func:`proportion_targets`),
   then re-hung from the fitted parents for ``bvh_rounds`` fits (:func:`reanchored_targets`),
   so bones point like the source's; joints with ``orient = true`` add orientation targets;
5. two actors: their synchronous clips refined together against interpenetration
   (:mod:`maaip.data.retarget.contact`).

Errors are distances in the humanoid's (scaled) world: ``marker_rmse_mm`` is the root mean
square over all valid target samples of the clip, ``max_error_mm`` the largest,
``foot_penetration_mm`` the deepest foot-sole point below the floor.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from maaip.data.fk import DTYPE
from maaip.data.actors import GENERIC
from maaip.data.markersets import BUILTIN_NAMES, MarkerSet, load_markerset, split_label
from maaip.data.retarget import calibrate
from maaip.data.retarget.bvh_map import (
    ORIENT_LEVER,
    detect_joint_map,
    load_joint_map,
    match_joints,
    orientation_offsets,
    quat_wxyz_to_matrix,
)
from maaip.data.retarget.solve import (FitSettings, Pose, Solver, Targets, fit, foot_penetration, point_errors,
                                      root_pelvis_points)
from maaip.data.takes import ActorTake, Take
from maaip.errors import MaaipError
from maaip.sim.humanoid import BODY_NAMES
from maaip.threads import available_cores, torch_threads

if TYPE_CHECKING:
    from maaip.data.datasets import MotionClip


class RetargetError(MaaipError):
    """A take cannot be retargeted (no usable targets, unknown marker set...)."""


@dataclass(frozen=True)
class RetargetSettings:
    fit: FitSettings = field(default_factory=FitSettings)
    keyframe_step: int = 8
    refine_offsets: bool = True
    orientation_weight: float = 0.3
    #: Joint map for BVH takes (built-in name or TOML path); None = detected from the joint names.
    joint_map: str | None = None
    contact: bool = True
    #: Torch threads while fitting. The batches are small enough (34 x 34 blocks, a few thousand
    #: frames) that one thread is as fast as two on a quiet machine and far faster on a busy one.
    threads: int = 1
    #: Actors of a take fitted at once, one per thread (0: one per core).
    actor_workers: int = 0
    #: BVH: rebuild joint targets with the humanoid's bone lengths (:func:`proportion_targets`).
    bvh_proportions: bool = True
    #: BVH: fit → re-anchor rounds (:func:`reanchored_targets`).
    bvh_rounds: int = 2

    def to_dict(self) -> dict:
        return {"keyframe_step": self.keyframe_step, "refine_offsets": self.refine_offsets,
                "orientation_weight": self.orientation_weight, "joint_map": self.joint_map,
                "contact": self.contact, "threads": self.threads, "actor_workers": self.actor_workers,
                "bvh_proportions": self.bvh_proportions, "fit": dict(self.fit.__dict__)}


@dataclass
class ActorTargets:
    """One actor's targets: columns ``columns`` of its clips' positions (M of them)."""

    actor: str
    kind: str
    names: list[str]
    columns: np.ndarray
    body: np.ndarray
    local: np.ndarray
    weight: np.ndarray
    orient: np.ndarray  # (M,) bool: joint orientation is a target too (joints only)
    source: str  # marker set or joint map name
    markerset: MarkerSet | None = None  # marker takes: the set, which names the markers a body could have


@dataclass
class ClipFit:
    """The fit of one actor's clip."""

    take: str
    actor: str
    clip: int
    rate: float
    qpos: np.ndarray
    errors: dict[str, float]
    targets: Targets | None = None  # scaled world targets (positions only), for checks
    target_names: list[str] | None = None  # the marker or joint label of each target point


def offset_shift_mm(offsets: np.ndarray, at: ActorTargets) -> dict[str, Any]:
    """Mean and largest move (mm) of the calibrated offsets from the marker set's, and where
    (an actor has at least 3 targets: fewer is refused before calibration)."""
    shift = 1000 * np.linalg.norm(np.asarray(offsets) - at.local, axis=1)
    k = int(np.argmax(shift))
    return {"mean": float(shift.mean()), "max": float(shift[k]), "max_at": at.names[k]}


def worst_point(clip_fit: ClipFit) -> tuple[str, float] | None:
    """The target point (marker or joint) the clip's fit follows worst, and its RMS error (mm).

    A mislabelled or swapped marker stands out here long before it shows in the clip's RMSE.
    """
    if clip_fit.targets is None or clip_fit.target_names is None:
        return None
    err = point_errors(Pose.from_qpos(clip_fit.qpos), clip_fit.targets).numpy()
    seen = np.isfinite(err).any(axis=0)
    if not seen.any():
        return None
    rms = np.full(err.shape[1], -1.0)
    rms[seen] = np.sqrt(np.nanmean(err[:, seen] ** 2, axis=0))
    k = int(np.argmax(rms))
    return clip_fit.target_names[k], float(1000 * rms[k])


@dataclass
class TakeFit:
    take: str
    scale: float
    floor: float | None
    actors: dict[str, list[ClipFit]]
    info: dict = field(default_factory=dict)


def actor_targets(take: Take, actor_name: str, actor: ActorTake, settings: RetargetSettings) -> ActorTargets:
    """Map an actor's labels to humanoid points (markers via the marker set, joints via a joint map)."""
    where = f"take {take.name!r}, actor {actor_name!r}"
    if take.kind == "markers":
        if (actor.markerset or take.markerset) == GENERIC:
            shown = ", ".join(actor.labels[:4]) + (", ..." if len(actor.labels) > 4 else "")
            raise RetargetError(f"{where}: its labels ({shown}) match no marker set ({', '.join(BUILTIN_NAMES)}), "
                                "so nothing says where they sit on the humanoid; ingest it with --markerset "
                                "FILE.toml (schema in maaip/data/markersets.py)")
        try:
            mset = actor.definition or load_markerset(actor.markerset or take.markerset)
        except MaaipError as exc:
            raise RetargetError(f"{where}: {exc}") from None
        canon = {m.name.lower(): m for m in mset.markers}
        cols, names, body, local = [], [], [], []
        for i, label in enumerate(actor.labels):
            hit = split_label(label, set(canon))
            if hit is None or canon[hit[1].lower()].name in names:
                continue
            m = canon[hit[1].lower()]
            cols.append(i)
            names.append(m.name)
            body.append(BODY_NAMES.index(m.body))
            local.append(m.offset)
        n = len(cols)
        return ActorTargets(actor_name, "markers", names, np.array(cols, dtype=int), np.array(body, dtype=int),
                            np.array(local, dtype=float).reshape(-1, 3), np.ones(n), np.zeros(n, dtype=bool),
                            mset.name, mset)
    if take.kind == "joints":
        jmap = load_joint_map(settings.joint_map) if settings.joint_map else detect_joint_map(actor.labels)
        hits = match_joints(actor.labels, jmap)
        if len(hits) < 6:
            raise RetargetError(f"{where}: joint map {jmap.name!r} matches only {len(hits)} joints")
        return ActorTargets(actor_name, "joints", [j.name for _, j in hits], np.array([i for i, _ in hits]),
                            np.array([BODY_NAMES.index(j.body) for _, j in hits]),
                            np.array([j.offset for _, j in hits], dtype=float),
                            np.array([j.weight for _, j in hits]), np.array([j.orient for _, j in hits]),
                            jmap.name)
    raise RetargetError(f"{where}: unknown take kind {take.kind!r} (expected 'markers' or 'joints')")


#: The humanoid's legs, each of which needs a target: a leg without one would hang at its rest pose.
LEGS = {side: tuple(BODY_NAMES.index(f"{side}_{part}") for part in ("thigh", "shin", "foot"))
        for side in ("right", "left")}


def check_coverage(at: ActorTargets, where: str) -> None:
    """Refuse targets the fit cannot place: the root needs three points rigid with the pelvis
    (a Kabsch fit), and each leg at least one target (an upper-body capture would leave the
    fighter's legs limp). A marker take's error names the set's markers that are missing."""
    what = "markers" if at.kind == "markers" else "joints"
    mset = at.markerset

    def absent(bodies: tuple[int, ...]) -> str:
        if mset is None:
            return ""
        names = [m.name for b in bodies for m in mset.markers if BODY_NAMES.index(m.body) == b
                 and m.name not in at.names]
        return f" ({mset.name} puts {', '.join(names)} there)" if names else ""

    bare = [side for side, bodies in LEGS.items() if not set(bodies) & set(at.body.tolist())]
    if bare:
        legs = " and ".join(bare) + (" legs" if len(bare) > 1 else " leg")
        bodies = tuple(b for side in bare for b in LEGS[side])
        raise RetargetError(f"{where}: no {what} on the {legs}{absent(bodies)}; the fit needs each leg "
                            "tracked (an upper-body capture cannot drive a standing fighter)")
    pelvis, _ = root_pelvis_points(at.body, at.local)
    if len(pelvis) < 3:
        have = ", ".join(at.names[i] for i in pelvis) or "none"
        raise RetargetError(f"{where}: only {len(pelvis)} of its {what} are rigid with the pelvis ({have}); "
                            f"the root fit needs 3{absent((BODY_NAMES.index('pelvis'),))}")


def clip_errors(pose: Pose, targets: Targets, floor: float | None) -> dict[str, float]:
    err = point_errors(pose, targets).numpy()
    valid = np.isfinite(err)
    if not valid.any():
        return {"marker_rmse_mm": float("nan"), "max_error_mm": float("nan"), "foot_penetration_mm": 0.0}
    pen = float(foot_penetration(pose, 0.0).max()) if floor is not None else 0.0
    return {"marker_rmse_mm": float(1000 * np.sqrt(np.mean(err[valid] ** 2))),
            "max_error_mm": float(1000 * err[valid].max()), "foot_penetration_mm": 1000 * pen}


def _positions(actor: ActorTake, at: ActorTargets) -> list[np.ndarray]:
    return [np.asarray(c.positions, dtype=np.float64)[:, at.columns] for c in actor.clips]


def orientation_targets(pose: Pose, at: ActorTargets, targets: Targets, orientations: np.ndarray,
                        weight: float) -> Targets:
    """Add three orientation points per ``orient`` joint (:mod:`maaip.data.retarget.bvh_map`)."""
    idx = np.flatnonzero(at.orient)
    if len(idx) == 0:
        return targets
    kin = pose.kinematics()
    r_src = quat_wxyz_to_matrix(orientations)  # (T, J, 3, 3)
    r_body = kin.rot[:, at.body[idx]].numpy()
    valid = np.isfinite(r_src).all((-1, -2)) & (targets.weight[:, idx].numpy() > 0)
    r_src = np.where(valid[..., None, None], r_src, np.eye(3))
    c = orientation_offsets(r_src, r_body, valid)  # (J, 3, 3)
    lever = ORIENT_LEVER * np.eye(3)
    body = [targets.body.numpy()]
    local = [targets.local.numpy()]
    pos = [targets.position.numpy()]
    w = [targets.weight.numpy()]
    base = targets.position[:, idx].numpy()  # (T, J, 3)
    for k in range(3):
        body.append(at.body[idx])
        local.append(at.local[idx] + lever[k])
        # target = joint target + R_src C (L e_k)
        pos.append(base + np.einsum("tjab,jb->tja", r_src, c @ lever[k]))
        w.append(np.where(valid, weight * at.weight[idx], 0.0))
    return Targets(torch.as_tensor(np.concatenate(body)), torch.as_tensor(np.concatenate(local)),
                   torch.as_tensor(np.concatenate(pos, axis=1)), torch.as_tensor(np.concatenate(w, axis=1)))


def target_tree(at: ActorTargets, parents: list[int] | None) -> np.ndarray:
    """(M,) index of each joint target's nearest mapped BVH ancestor (−1: none)."""
    out = np.full(len(at.columns), -1)
    if parents is None:
        return out
    where = {int(c): m for m, c in enumerate(at.columns)}
    for m, c in enumerate(at.columns):
        node = parents[int(c)]
        while node >= 0 and node not in where:
            node = parents[node]
        out[m] = where.get(node, -1)
    return out


def proportion_targets(positions: np.ndarray, tree: np.ndarray, body: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Re-build joint targets (T, M, 3) with the humanoid's bone lengths along the source's bones.

    A BVH skeleton has its own proportions, so its joint positions cannot all be met by the
    humanoid; rebuilt from the root with ``y'_j = y'_p + L_pj (y_j − y_p) / |y_j − y_p|`` (L the
    humanoid's standing-pose distance between the two points) they can, and every bone keeps
    its source direction — which is what a retarget of a skeleton must preserve.
    """
    from maaip.data.fk import body_points, forward_kinematics_qpos
    from maaip.sim.humanoid import standing_qpos

    kin = forward_kinematics_qpos(standing_qpos()[None])
    model = body_points(kin, torch.as_tensor(body), torch.as_tensor(local, dtype=DTYPE))[0].numpy()
    out = positions.copy()
    done = tree < 0
    while not done.all():
        ready = np.flatnonzero(~done & done[np.maximum(tree, 0)] & (tree >= 0))
        if len(ready) == 0:
            raise RetargetError("joint targets form a cycle")
        for j in ready:
            p = tree[j]
            bone = positions[:, j] - positions[:, p]
            norm = np.linalg.norm(bone, axis=-1, keepdims=True)
            length = np.linalg.norm(model[j] - model[p])
            unit = np.where(norm > 1e-9, bone / np.maximum(norm, 1e-12), 0.0)
            out[:, j] = np.where(norm > 1e-9, out[:, p] + length * unit, out[:, p] + (model[j] - model[p]))
            done[j] = True
    return out


def rigid_to_parent(tree: np.ndarray, body: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(M,) True for "bones" (target and its tree parent) whose direction cannot be copied.

    A bone lies in one body of the humanoid when both points are fixed in it (same body, or the
    child is the origin, the joint centre, of a child body). A body holding one bone (upper
    arm: shoulder → elbow) turns to point it anywhere; a body holding several (the torso:
    spine → chest, chest → neck, chest → each shoulder) cannot match all the source's
    directions, so those bones are left to the fit (orientation targets, limbs); so are bones
    in a body without a joint of its own (the hands: the humanoid has no wrist)."""
    from maaip.data.fk import kinematic_tree

    kt = kinematic_tree()
    frame = np.full(len(tree), -1)
    for j, p in enumerate(tree):
        if p < 0:
            continue
        if body[j] == body[p]:
            frame[j] = body[p]
        elif kt.parent[body[j]] == body[p] and np.allclose(local[j], 0.0):
            frame[j] = body[p]
        elif np.allclose(local[j], 0.0) and np.allclose(local[p], 0.0) and kt.parent[body[j]] == kt.parent[body[p]]:
            frame[j] = kt.parent[body[j]]  # two joint centres on one parent (hip to hip)
    counts = np.bincount(frame[frame >= 0], minlength=len(kt.parent))
    has_hinges = np.isin(np.arange(len(kt.parent)), kt.hinge_body) | (np.arange(len(kt.parent)) == 0)
    fixed = (counts[np.maximum(frame, 0)] > 1) | ~has_hinges[np.maximum(frame, 0)]  # hands: no wrist joint
    return (tree >= 0) & (frame >= 0) & fixed


def reanchored_targets(pose: Pose, source: np.ndarray, tree: np.ndarray, body: np.ndarray,
                       local: np.ndarray) -> np.ndarray:
    """Joint targets hung from the *fitted* parent points: ``y'_j = x_p + L_pj u_j`` with u_j the
    source bone direction; a target rigid with its parent is put where the fit has it.

    Iterating fit → re-anchor makes every bone of the humanoid point along its source bone even
    where the skeletons' proportions differ (a short source clavicle no longer drags the arm)."""
    from maaip.data.fk import body_points

    fitted = body_points(pose.kinematics(), torch.as_tensor(body), torch.as_tensor(local, dtype=DTYPE)).numpy()
    rigid = rigid_to_parent(tree, body, local)
    out = fitted.copy()
    for j, p in enumerate(tree):
        if p < 0 or rigid[j]:
            out[:, j] = source[:, j] if p < 0 else fitted[:, j]
            continue
        bone = source[:, j] - source[:, p]
        norm = np.linalg.norm(bone, axis=-1, keepdims=True)
        length = np.linalg.norm(fitted[:, j] - fitted[:, p], axis=-1, keepdims=True)
        out[:, j] = np.where(norm > 1e-9, fitted[:, p] + length * bone / np.maximum(norm, 1e-12), fitted[:, j])
    return np.where(np.isfinite(source), out, np.nan)


def bone_direction_errors(pose: Pose, source: np.ndarray, tree: np.ndarray, body: np.ndarray,
                          local: np.ndarray) -> dict[int, np.ndarray]:
    """Per non-rigid bone (child target index -> (T,) degrees): angle between the humanoid's
    bone (fitted child point − fitted parent point) and the source's (NaN where missing)."""
    from maaip.data.fk import body_points

    fitted = body_points(pose.kinematics(), torch.as_tensor(body), torch.as_tensor(local, dtype=DTYPE)).numpy()
    rigid = rigid_to_parent(tree, body, local)
    out = {}
    for j, p in enumerate(tree):
        if p < 0 or rigid[j]:
            continue
        a, b = fitted[:, j] - fitted[:, p], source[:, j] - source[:, p]
        cos = (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
        out[j] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def _map_actors(function: Callable[[str], Any], names: list[str], workers: int) -> list[Any]:
    """``function`` over the actors of a take, the actors in parallel threads when there are cores.

    The actors' fits are independent, and the solver is many small torch ops on one intra-op
    thread each (more threads per op were slower); torch releases the GIL inside its ops, so
    two actors on two threads use both cores.
    """
    workers = min(len(names), workers if workers > 0 else available_cores())
    if workers <= 1:
        return [function(n) for n in names]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(function, names))


def retarget_take(take: Take, settings: RetargetSettings | None = None) -> TakeFit:
    """Fit every clip of every actor of ``take`` (module docstring)."""
    settings = settings or RetargetSettings()
    with torch_threads(settings.threads):
        return _retarget_take(take, settings)


def _retarget_take(take: Take, settings: RetargetSettings) -> TakeFit:
    # actors without a clip (ingest dropped all their frames) have nothing to fit
    prepared = {name: actor_targets(take, name, actor, settings) for name, actor in take.actors.items()
                if any(c.n_frames > 0 for c in actor.clips)}
    if not prepared:
        return TakeFit(take.name, 1.0, None, {}, {"skipped": "no clip with frames"})
    for name, at in prepared.items():
        if len(at.columns) < 3:
            raise RetargetError(f"take {take.name!r}, actor {name!r}: only {len(at.columns)} labels map to "
                                f"the humanoid ({at.source})")
        check_coverage(at, f"take {take.name!r}, actor {name!r}")
    positions = {name: _positions(take.actors[name], at) for name, at in prepared.items()}
    scales = {}
    for name, at in prepared.items():
        stacked = np.concatenate(positions[name]) if positions[name] else np.zeros((0, len(at.columns), 3))
        try:
            scales[name] = calibrate.estimate_scale(stacked, at.body, at.local).scale
        except ValueError as exc:
            raise RetargetError(f"take {take.name!r}, actor {name!r}: {exc}") from None
    world_scale = float(np.exp(np.mean(np.log(list(scales.values())))))
    # floor: marker actors from their calibration fits (which also refine the offsets)
    def calibrate_actor(name: str) -> tuple[np.ndarray, float | None]:
        at = prepared[name]
        local = at.local
        stacked = world_scale * np.concatenate(positions[name])
        floor_seen = None
        if settings.refine_offsets and at.kind == "markers":
            local, floor_seen = calibrate.refine_offsets(Targets.make(at.body, at.local, stacked, at.weight),
                                                         at.local, FitSettings(**{**settings.fit.__dict__,
                                                                                  "floor": None}))
        if floor_seen is None:
            floor_seen = calibrate.estimate_floor(stacked, at.body, at.local, 1.0)
        return local, floor_seen

    calibrated = dict(zip(prepared, _map_actors(calibrate_actor, list(prepared), settings.actor_workers)))
    offsets = {name: local for name, (local, _) in calibrated.items()}
    floors = [f for _, f in calibrated.values() if f is not None]
    floor = float(np.median(floors)) if floors else None  # in scaled metres
    fit_settings = settings.fit if floor is not None else FitSettings(**{**settings.fit.__dict__, "floor": None})
    shift = np.array([0.0, 0.0, floor if floor is not None else 0.0])
    def fit_actor(name: str) -> list[ClipFit]:
        at = prepared[name]
        actor = take.actors[name]
        scaled = [world_scale * p - shift for p in positions[name]]
        tree = target_tree(at, actor.parents) if at.kind == "joints" else None
        fits = []
        for k, (clip, pos) in enumerate(zip(actor.clips, scaled)):
            if tree is not None and settings.bvh_proportions:
                pos = proportion_targets(pos, tree, at.body, at.local)
            targets = Targets.make(at.body, offsets[name], pos, at.weight)
            if (targets.weight > 0).sum() == 0:
                raise RetargetError(f"take {take.name!r}, actor {name!r}, clip {k}: no valid target sample")
            result = fit(targets, fit_settings, keyframe_step=settings.keyframe_step)
            pose = result.pose
            if tree is not None and settings.bvh_proportions:
                source = scaled[k]
                for _ in range(settings.bvh_rounds):
                    pos = reanchored_targets(pose, source, tree, at.body, at.local)
                    targets = Targets.make(at.body, offsets[name], pos, at.weight)
                    pose = Solver(fit_settings).solve(targets, pose, 12).pose
            if at.kind == "joints" and at.orient.any() and clip.orientations is not None:
                full = orientation_targets(pose, at, targets, clip.orientations[:, at.columns][:, at.orient],
                                           settings.orientation_weight)
                pose = Solver(fit_settings).solve(full, pose).pose
            fits.append(ClipFit(take.name, name, k, clip.rate, pose.qpos(), clip_errors(pose, targets, floor),
                                targets, list(at.names)))
        return fits

    out = dict(zip(prepared, _map_actors(fit_actor, list(prepared), settings.actor_workers)))
    info: dict = {"actor_scales": scales, "sources": {n: a.source for n, a in prepared.items()},
                  # how far calibration moved each actor's points from the set's offsets (mm, humanoid scale)
                  "offset_shift_mm": {n: offset_shift_mm(offsets[n], at) for n, at in prepared.items()
                                      if at.kind == "markers"}}  # joint maps' offsets are not calibrated
    if settings.contact and len(out) == 2:
        info["penetration_before_mm"], info["penetration_after_mm"] = _refine_pairs(out, fit_settings, floor)
    source_floor = None if floor is None else floor / world_scale
    return TakeFit(take.name, world_scale, source_floor, out, info)


def _refine_pairs(out: dict[str, list[ClipFit]], fit_settings: FitSettings, floor: float | None
                  ) -> tuple[float, float]:
    """Two-actor interpenetration refinement of every synchronous clip pair (in place)."""
    from maaip.data.retarget.contact import penetration, refine_pair

    fits_a, fits_b = out.values()
    before, after = 0.0, 0.0
    for fa, fb in zip(fits_a, fits_b):
        if len(fa.qpos) != len(fb.qpos) or fa.targets is None or fb.targets is None:
            continue
        before = max(before, float(penetration(fa.qpos, fb.qpos).max()))
        pa, pb = refine_pair(fa.targets, Pose.from_qpos(fa.qpos), fb.targets, Pose.from_qpos(fb.qpos), fit_settings)
        fa.qpos, fb.qpos = pa.qpos(), pb.qpos()
        fa.errors, fb.errors = clip_errors(pa, fa.targets, floor), clip_errors(pb, fb.targets, floor)
        after = max(after, float(penetration(fa.qpos, fb.qpos).max()))
    return 1000 * before, 1000 * after


def retarget_takes(takes_path: str | Path, *, also_single: bool = False, agents: tuple[str, str] | None = None,
                   settings: RetargetSettings | None = None,
                   progress: Callable[[int, int, str], None] | None = None,
                   ) -> tuple[list[MotionClip], list[tuple[MotionClip, MotionClip]], dict[str, Any]]:
    """Retarget every take of a ``takes.h5``.

    Returns the single-actor clips (actors of one-actor takes, and with ``also_single`` those of
    two-actor takes too), the interaction pairs (synchronous clips of two-actor takes, fighter 0
    first: ``agents`` names the actors of fighters 0 and 1, default the take's actor order) and a
    report ``{"clips": [{take, actor, clip, frames, marker_rmse_mm, max_error_mm,
    foot_penetration_mm, worst_point, worst_point_rmse_mm}], "takes": [...], "sources": [...],
    "settings": {...}}`` (:func:`worst_point`: the marker or joint fitted worst, its RMS error).
    ``progress(done, total, label)`` is called before each take (label: the take) and after each
    take's clips (done counts actor clips). Takes with more than two actors go to the single set.
    A take that cannot be fitted is skipped, as ingest skips a bad file: its error goes to
    ``report["errors"]`` (``[{take, error}]``) and the other takes go on (``sources`` lists only
    the takes retargeted). Raises :class:`RetargetError` when no take fails and still neither a
    single clip nor a pair comes out, or when a take does not have the actors ``agents`` names.
    """
    from maaip.data.datasets import MotionClip
    from maaip.data.takes import read_takes

    settings = settings or RetargetSettings()
    takes = read_takes(takes_path)
    single: list[MotionClip] = []
    pairs: list[tuple[MotionClip, MotionClip]] = []
    report: dict[str, Any] = {"clips": [], "takes": [], "settings": settings.to_dict(),
                              "sources": [{"take": t.name, "files": t.sources, "sha256": t.sha256} for t in takes],
                              "errors": []}
    total = sum(len(a.clips) for t in takes for a in t.actors.values())
    done = 0
    for take in takes:
        if progress is not None:
            progress(done, total, take.name)
        if agents is not None and len(take.actors) == 2 and set(agents) != set(take.actors):
            raise RetargetError(f"{takes_path}: take {take.name!r} has actors {', '.join(take.actors)}, "
                                f"not {', '.join(agents)} (--agents)")
        try:
            if not take.actors:
                raise RetargetError(f"take {take.name!r} has no actor")
            result = retarget_take(take, settings)
        except RetargetError as exc:
            report["errors"].append({"take": take.name, "error": f"{takes_path}: {exc}"})
            continue
        clips: dict[str, list[MotionClip]] = {}
        for actor, fits in result.actors.items():
            clips[actor] = []
            for f in fits:
                if len(f.qpos) < 2:
                    continue  # a one-frame clip has no transition
                clips[actor].append(MotionClip(name=f"{take.name}/clip{f.clip:03d}/{actor}", take=take.name,
                                               actor=actor, rate=f.rate, qpos=f.qpos, qvel=None, errors=f.errors))
                worst = worst_point(f)
                report["clips"].append({"take": take.name, "actor": actor, "clip": f.clip, "frames": len(f.qpos),
                                        **{k: round(float(v), 3) for k, v in f.errors.items()},
                                        "worst_point": None if worst is None else worst[0],
                                        "worst_point_rmse_mm": None if worst is None else round(worst[1], 3)})
                done += 1
                if progress is not None:
                    progress(done, total, take.name)
        report["takes"].append({"take": take.name, "actors": list(take.actors), "scale": result.scale,
                                "floor": result.floor, **result.info})
        if len(take.actors) == 2:
            order = list(agents) if agents is not None else list(take.actors)
            a, b = clips.get(order[0], []), clips.get(order[1], [])
            by_clip = {c.name.split("/")[-2]: c for c in b}
            for ca in a:
                cb = by_clip.get(ca.name.split("/")[-2])
                if cb is not None and cb.n_frames == ca.n_frames:
                    pairs.append((ca, cb))
            if also_single:
                single.extend(a + b)
        else:
            for actor_clips in clips.values():
                single.extend(actor_clips)
    failed = {e["take"] for e in report["errors"]}
    report["sources"] = [src for src in report["sources"] if src["take"] not in failed]
    if not single and not pairs and not report["errors"]:
        # Writing two empty datasets would only fail later, in train, far from the cause.
        why = ("no take has a clip of two or more frames (ingest's 'removed' column says why)" if not report["clips"]
               else "the two-actor takes' clips do not pair up and --also-single is off")
        raise RetargetError(f"{takes_path}: nothing to retarget: {why}; nothing written")
    return single, pairs, report
