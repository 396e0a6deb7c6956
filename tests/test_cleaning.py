"""Cleaning: flying-marker detectors on synthetic corruptions, gap fill, contact loss, clips."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from maaip.data.actors import Actor, split_actors
from maaip.data.capture import Capture
from maaip.data.cleaning import CleaningConfig, clean_take, dilate, fill_short_gaps, runs
from maaip.data.markersets import builtin_markersets

RATE = 200.0
QTM = builtin_markersets()["qualisys_animation"]
# Rest-pose body origins (m) of a standing person; markers sit at their set offsets from them.
ORIGINS = {
    "pelvis": (0, 0, 0.95), "torso": (0, 0, 1.1), "head": (0, 0, 1.5),
    "left_upper_arm": (0, 0.2, 1.4), "left_lower_arm": (0, 0.2, 1.12), "left_hand": (0, 0.2, 0.88),
    "right_upper_arm": (0, -0.2, 1.4), "right_lower_arm": (0, -0.2, 1.12), "right_hand": (0, -0.2, 0.88),
    "left_thigh": (0, 0.1, 0.9), "left_shin": (0, 0.1, 0.5), "left_foot": (0, 0.1, 0.08),
    "right_thigh": (0, -0.1, 0.9), "right_shin": (0, -0.1, 0.5), "right_foot": (0, -0.1, 0.08),
}


def fighters(seconds: float = 6.0, seed: int = 0, apart: float = 0.7) -> tuple[Capture, list[Actor]]:
    """Two rigid-bodied QTM fighters (44 markers each) on smooth paths, 0.5 mm noise, 200 Hz."""
    rng = np.random.default_rng(seed)
    names = [m.name for m in QTM.markers if not m.name.endswith(("ElbowIn", "KneeIn", "AnkleIn"))]
    local = np.array([np.add(ORIGINS[QTM.marker(n).body], QTM.marker(n).offset) for n in names])
    t = np.arange(int(seconds * RATE)) / RATE
    blocks = []
    for k, facing in enumerate((0.0, np.pi)):
        yaw = facing + 0.4 * np.sin(2 * np.pi * 0.3 * t + k)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x = c * local[:, 0] - s * local[:, 1] + (k * apart + 0.1 * np.sin(2 * np.pi * 0.5 * t))[:, None]
        y = s * local[:, 0] + c * local[:, 1] + 0.1 * np.cos(2 * np.pi * 0.4 * t)[:, None]
        z = np.broadcast_to(local[:, 2], x.shape) + 0.03 * np.sin(2 * np.pi * 1.1 * t)[:, None]
        blocks.append(np.stack([x, y, z], axis=2))
    positions = np.concatenate(blocks, axis=1) + rng.normal(scale=0.0005, size=(len(t), 2 * len(names), 3))
    labels = [f"A_{n}" for n in names] + [f"B_{n}" for n in names]
    capture = Capture(positions=positions, labels=labels, rate=RATE, source="synthetic.c3d")
    return capture, split_actors(capture).actors


def col(actor: Actor, name: str) -> int:
    return actor.labels.index(name)


def test_clean_capture_flags_nothing_and_keeps_one_clip() -> None:
    _, actors = fighters()
    result = clean_take(actors, RATE)
    assert not any(a.flagged.any() for a in result.actors)
    assert result.clips == [(0, 1200)] and result.keep.all()
    assert result.frames_removed == {"contact_loss": 0, "long_gap": 0, "short_clip": 0}


def test_flying_burst_is_flagged_on_the_flying_marker_only() -> None:
    _, actors = fighters()
    a = actors[0]
    k = col(a, "LHandOut")
    truth = a.positions.copy()
    a.positions[300:330, k] += [0.12, 0.05, -0.08]
    result = clean_take(actors, RATE)
    ca = result.actors[0]
    assert ca.flagged[300:330, k].all()
    assert ca.reasons["speed"][300:330, k].all()
    # The partner on the same segment is not blamed; a couple of margin samples at most elsewhere.
    assert not ca.flagged[:, col(a, "LHandIn")].any()
    assert ca.flagged.sum() <= 30 + 2 * 2
    # LHandIn still sees the hand: no frame is dropped, the burst stays a gap (too long to fill).
    assert result.keep.all() and np.isnan(ca.positions[300:330, k]).all()
    assert np.allclose(ca.positions[:290, k], truth[:290, k])


def test_short_burst_is_filled_from_its_neighbours() -> None:
    _, actors = fighters()
    a = actors[1]
    k = col(a, "RWristOut")
    truth = a.positions[:, k].copy()
    a.positions[500:504, k] += [0.0, 0.09, 0.06]
    result = clean_take(actors, RATE)
    ca = result.actors[1]
    assert ca.flagged[500:504, k].all() and ca.filled[500:504, k].all()
    assert np.abs(ca.positions[498:506, k] - truth[498:506]).max() < 0.003


def test_swap_to_the_other_actor_blames_the_swapped_marker() -> None:
    _, actors = fighters(apart=0.5)
    a, b = actors
    k, chest = col(a, "RHandOut"), col(b, "Chest")
    a.positions[700:720, k] = b.positions[700:720, chest]
    result = clean_take(actors, RATE)
    assert result.actors[0].reasons["swap"][700:720, k].all()
    assert not result.actors[1].flagged[:, chest].any()
    assert result.samples_flagged["swap"] >= 20


def test_integer_wrap_flags_are_used() -> None:
    _, actors = fighters()
    a = actors[0]
    wrap = np.zeros(a.positions.shape[:2], dtype=bool)
    wrap[100, 3] = True
    a.flags["int_wrap"] = wrap
    result = clean_take(actors, RATE)
    assert result.actors[0].reasons["int_wrap"][100, 3] and result.actors[0].flagged[100, 3]
    assert result.samples_flagged["int_wrap"] == 1


def test_contact_loss_drops_both_actors_with_a_margin_and_splits_clips() -> None:
    _, actors = fighters(seconds=8.0)
    a = actors[0]
    # The whole head flies off for 0.2 s: the head body cannot be fitted any more.
    for name in ("HeadL", "HeadTop", "HeadR", "HeadFront"):
        a.positions[800:840, col(a, name)] += [0.0, 0.0, 0.25]
    config = CleaningConfig()
    result = clean_take(actors, RATE, config)
    # Flagged samples are widened by the flag margin, then contact-loss frames by the contact margin.
    margin = round(config.flag_margin_s * RATE) + round(config.contact_margin_s * RATE)
    assert not result.keep[800 - margin:840 + margin].any()
    assert result.keep[: 800 - margin].all() and result.keep[840 + margin:].all()
    assert result.frames_removed["contact_loss"] == 40 + 2 * margin
    assert result.clips == [(0, 800 - margin), (840 + margin, 1600)]
    # Frames are dropped for both actors: the removed mask covers actor B too.
    assert result.removed(1)[820].all()


def test_long_occlusion_splits_and_short_clips_are_discarded() -> None:
    _, actors = fighters(seconds=5.0)
    b = actors[1]
    k = col(b, "LShin")  # the only marker of the left shin
    b.positions[150:300, k] = np.nan  # 0.75 s gap: too long to fill
    b.positions[500:505, k] = np.nan  # 25 ms: filled
    result = clean_take(actors, RATE)
    assert result.frames_removed["long_gap"] == 150
    assert result.frames_removed["short_clip"] == 150  # frames 0-149: 0.75 s < 1 s
    assert result.clips == [(300, 1000)]
    assert result.actors[1].filled[500:505, k].all()
    with_marker_rule = clean_take(fighters(seconds=5.0)[1], RATE, replace(CleaningConfig(), contact_rule="marker"))
    assert with_marker_rule.clips == [(0, 1000)]


def test_detection_rate_on_many_random_corruptions() -> None:
    """Bursts of 5-40 samples, 5-25 cm off, on gloves, forearms and chest: >= 95 % flagged,
    < 5 % of clean samples removed (the bar the synthetic-capture test holds ingest to)."""
    rng = np.random.default_rng(7)
    _, actors = fighters(seconds=30.0)
    corrupt = [np.zeros(a.positions.shape[:2], dtype=bool) for a in actors]
    targets = ["LHandOut", "RHandOut", "LHandIn", "RHandIn", "LWristOut", "RWristIn", "Chest", "SpineTop"]
    for _ in range(60):
        w = int(rng.integers(0, 2))
        k = col(actors[w], targets[int(rng.integers(0, len(targets)))])
        s = int(rng.integers(10, 6000 - 50))
        n = int(rng.integers(5, 41))
        if corrupt[w][s - 8:s + n + 8, k].any():
            continue
        direction = rng.normal(size=3)
        actors[w].positions[s:s + n, k] += direction / np.linalg.norm(direction) * rng.uniform(0.05, 0.25)
        corrupt[w][s:s + n, k] = True
    result = clean_take(actors, RATE)
    hit = sum(int((result.removed(i) & c).sum()) for i, c in enumerate(corrupt))
    total = sum(int(c.sum()) for c in corrupt)
    false = sum(int((result.removed(i) & ~c).sum()) for i, c in enumerate(corrupt))
    clean = sum(int((~c).sum()) for c in corrupt)
    assert total > 800
    assert hit / total >= 0.95, f"{hit}/{total} corrupted samples removed"
    assert false / clean < 0.05, f"{false}/{clean} clean samples removed"


def test_fill_is_the_cubic_through_the_neighbours() -> None:
    t = np.arange(30, dtype=float)
    p = np.zeros((30, 1, 3))
    p[:, 0, 0] = 0.001 * t**3 - 0.02 * t**2 + t  # a cubic: filled exactly
    p[:, 0, 1] = np.sin(t / 5)
    truth = p.copy()
    p[10:15, 0] = np.nan
    p[0:2, 0] = np.nan  # at the start: nothing to interpolate from, left alone
    p[20:29, 0] = np.nan  # longer than the limit
    filled = fill_short_gaps(p, max_gap=6)
    assert filled[10:15, 0].all() and not filled[0:2, 0].any() and not filled[20:29, 0].any()
    assert np.allclose(p[10:15, 0, 0], truth[10:15, 0, 0], atol=1e-9)
    assert np.abs(p[10:15, 0, 1] - truth[10:15, 0, 1]).max() < 0.01


def test_helpers() -> None:
    mask = np.array([0, 1, 1, 0, 0, 1, 0], dtype=bool)
    assert runs(mask).tolist() == [[1, 3], [5, 6]]
    assert dilate(mask, 1).tolist() == [True, True, True, True, True, True, True]
    assert dilate(np.array([0, 0, 0, 1, 0, 0, 0], dtype=bool), 1).astype(int).tolist() == [0, 0, 1, 1, 1, 0, 0]
    with pytest.raises(ValueError):
        clean_take([], RATE)
    assert CleaningConfig().to_dict()["max_speed"] == 15.0


def test_rigid_fill_rebuilds_a_head_marker_from_the_other_three() -> None:
    _, actors = fighters(seconds=4.0)
    a = actors[0]
    k = col(a, "HeadTop")
    truth = a.positions[:, k].copy()
    a.positions[100:400, k] = np.nan  # 1.5 s: far too long for the cubic
    result = clean_take(actors, RATE)
    ca = result.actors[0]
    assert ca.filled[100:400, k].all() and result.keep.all()
    assert np.abs(ca.positions[100:400, k] - truth[100:400]).max() < 0.005  # noise-level error
    _, again = fighters(seconds=4.0)
    again[0].positions[100:400, k] = np.nan
    off = clean_take(again, RATE, replace(CleaningConfig(), rigid_fill=False))
    assert not off.actors[0].filled[100:400, k].any() and np.isnan(off.actors[0].positions[100:400, k]).all()


def test_rigidity_alone_blames_the_marker_that_left_its_segment() -> None:
    _, actors = fighters(seconds=4.0)
    a = actors[0]
    no_speed = replace(CleaningConfig(), max_speed=1e9, max_jump_accel=1e12)  # rigidity only
    # Pelvis (4 markers): the outlier breaks all its 3 pairs, the others only 1 of 3. (Distances
    # only see displacements with a component along the pairs: here away from the pelvis centre.)
    k = col(a, "WaistLFront")
    centre = a.positions[200, [col(a, n) for n in ("WaistLBack", "WaistRBack", "WaistRFront")]].mean(axis=0)
    away = a.positions[200, k] - centre
    a.positions[200:260, k] += 0.08 * away / np.linalg.norm(away)
    # Forearm (2 markers): the culprit is the one with the discontinuity.
    w = col(a, "RWristOut")
    pair = a.positions[400, col(a, "RWristIn")] - a.positions[400, w]
    a.positions[400:450, w] -= 0.06 * pair / np.linalg.norm(pair)  # 6 cm further from its partner
    # Skin-like drift of 4 cm in and out over 0.5 s on the other forearm: not a flying marker.
    drift = col(a, "LWristOut")
    a.positions[500:600, drift, 2] += 0.04 * np.sin(np.linspace(0, np.pi, 100))
    result = clean_take(actors, RATE, no_speed)
    ca = result.actors[0]
    assert ca.reasons["rigidity"][200:260, k].all() and ca.reasons["rigidity"][400:450, w].all()
    blamed = {ca.labels[i] for i in np.flatnonzero(ca.reasons["rigidity"].any(axis=0))}
    assert blamed == {"WaistLFront", "RWristOut"}


def test_a_reference_pose_in_front_of_a_joint_motion_is_found() -> None:
    """A T-pose held for one or two frames, then a jump into a smooth motion, is found; a motion
    that starts with a fast punch (0.3 m a frame at 30 Hz, over several frames) is not."""
    from maaip.data.cleaning import leading_reference_frames

    t = np.arange(60)[:, None] / 30.0
    motion = np.zeros((60, 3, 3))
    motion[:, 0] = np.c_[0.3 * t, 0 * t, 0.9 + 0 * t]                       # root walks
    motion[:, 1] = motion[:, 0] + np.c_[0.2 + 0.1 * np.sin(3 * t), 0.2 + 0 * t, 0.3 + 0 * t]  # a guard
    motion[:, 2] = motion[:, 0] + [0.0, -0.2, -0.5]
    t_pose = motion[:1].copy()
    t_pose[0, 1] = t_pose[0, 0] + [0.0, 0.8, 0.5]                            # the arm out sideways
    assert leading_reference_frames([motion]) == (0, 0.0)
    frames, jump = leading_reference_frames([np.concatenate([t_pose, motion])])
    assert frames == 1 and jump == pytest.approx(np.linalg.norm([0.2, -0.6, -0.2]), abs=0.01)
    assert leading_reference_frames([np.concatenate([t_pose, t_pose, motion])])[0] == 2
    assert leading_reference_frames([motion, np.concatenate([t_pose, motion])[:60]])[0] == 1  # a take's files
    punch = motion.copy()
    punch[:4, 1, 0] += np.array([0.9, 0.6, 0.3, 0.0])                         # glove retracting 0.3 m/frame
    assert leading_reference_frames([punch])[0] == 0
