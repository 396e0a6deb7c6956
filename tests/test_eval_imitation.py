"""Imitation scores on synthetic transitions: same distribution ~1.0 / ~0.5 / full coverage,
shifted clearly worse, mode collapse visible in coverage; engagement helpers by hand."""

from __future__ import annotations

import numpy as np
import pytest

from maaip.eval.imitation import (
    LANDED_GAP_M, PUNCH_REACH_M, Rollout, block_ids, classifier_accuracy, coverage, dataset_landed_per_minute,
    dataset_punches_per_minute, falls_per_minute, hand_reach, hand_speed, hits_per_minute, imitation_report, landed,
    landed_per_minute, mean_fighter_distance, mean_hand_speed, nearest_neighbour_ratio, punches_per_minute, rollout_segment_ids,
    split_halves,
)

CLIPS, PER_CLIP, DIM, SEGMENT = 8, 240, 16, 30


@pytest.fixture(scope="module")
def modes() -> np.ndarray:
    return np.random.default_rng(0).normal(scale=3.0, size=(CLIPS, DIM))


def _draw(modes: np.ndarray, clips, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """PER_CLIP samples around each listed clip's mode (one clip = one motion style)."""
    rng = np.random.default_rng(seed)
    clips = np.asarray(clips)
    x = np.concatenate([modes[k] + rng.normal(size=(PER_CLIP, DIM)) for k in clips])
    return x, np.repeat(clips, PER_CLIP)


@pytest.fixture(scope="module")
def data(modes):
    return _draw(modes, np.arange(CLIPS), seed=1)


def _scores(rollout: np.ndarray, data) -> tuple[float, float, float]:
    x, clip_index = data
    segments = np.arange(len(rollout)) // SEGMENT
    return (nearest_neighbour_ratio(rollout, x, clip_index).ratio,
            classifier_accuracy(rollout, x).accuracy,
            coverage(rollout, segments, x, clip_index).coverage)


def test_rollouts_like_the_data_score_one_half_and_full_coverage(modes, data) -> None:
    same, _ = _draw(modes, np.arange(CLIPS), seed=2)
    ratio, accuracy, covered = _scores(same, data)
    assert ratio == pytest.approx(1.0, abs=0.08)
    assert accuracy == pytest.approx(0.5, abs=0.07)
    assert covered == 1.0


def test_shifted_rollouts_score_clearly_worse(modes, data) -> None:
    same, _ = _draw(modes, np.arange(CLIPS), seed=2)
    ratio, accuracy, _ = _scores(same + 1.0, data)
    assert ratio > 1.2
    assert accuracy > 0.9


def test_finer_classifier_readings_order_policies_the_mlp_cannot(modes, data) -> None:
    x, _ = data
    same, _ = _draw(modes, np.arange(CLIPS), seed=2)
    far, farther = (classifier_accuracy(same + shift, x) for shift in (3.0, 6.0))
    assert far.accuracy == farther.accuracy == 1.0  # the MLP is saturated on both...
    assert farther.log_loss < far.log_loss < np.log(2)  # ...its held-out log-loss is not
    near = classifier_accuracy(same, x)
    assert near.linear_accuracy == pytest.approx(0.5, abs=0.07)
    assert classifier_accuracy(same + 0.3, x).linear_accuracy > near.linear_accuracy + 0.1


def test_mode_collapse_shows_in_coverage(modes, data) -> None:
    collapsed, _ = _draw(modes, [0, 1] * (CLIPS // 2), seed=3)  # only two of eight styles
    x, clip_index = data
    score = coverage(collapsed, np.arange(len(collapsed)) // SEGMENT, x, clip_index)
    assert score.coverage == 2 / CLIPS and score.clips_won == 2
    assert score.segments_per_clip[2:] == [0] * (CLIPS - 2) and sum(score.segments_per_clip) == score.n_segments
    # Each transition is still realistic: the nearest-neighbour ratio alone would not tell.
    assert nearest_neighbour_ratio(collapsed, x, clip_index).ratio < 1.1


def test_motion_far_from_all_data_wins_no_clip_in_the_report(modes, data) -> None:
    from maaip.eval.imitation import prior_score

    x, clip_index = data
    same, _ = _draw(modes, np.arange(CLIPS), seed=2)
    segments = np.arange(len(same)) // SEGMENT
    assert coverage(same + 20.0, segments, x, clip_index).coverage > 0  # nearest to something anyway
    far = prior_score(same + 20.0, segments, x, clip_index, CLIPS)
    assert far.coverage.coverage == 0.0 and far.coverage.n_voting == 0
    near = prior_score(same, segments, x, clip_index, CLIPS)
    assert near.coverage.coverage == 1.0 and near.coverage.n_voting == near.coverage.n_segments


def test_halves_are_made_of_whole_blocks_of_a_clip() -> None:
    clip_index = np.repeat([0, 1, 2], [70, 50, 40])
    ids = block_ids(len(clip_index), clip_index, 30)
    assert len(np.unique(ids)) == 3 + 2 + 2  # 70 -> 30+30+10, 50 -> 30+20, 40 -> 30+10
    in_a = split_halves(len(clip_index), clip_index, 30, seed=4)
    for block in np.unique(ids):
        assert len(np.unique(in_a[ids == block])) == 1
    assert 0 < in_a.sum() < len(in_a)


def test_segments_restart_with_each_episode() -> None:
    done = np.zeros((7, 2), dtype=bool)
    done[2, 0] = True  # env 0: episode of steps 0..2, then 3..6
    ids = rollout_segment_ids(done, segment=3)
    assert len({ids[0, 0], ids[1, 0], ids[2, 0]}) == 1
    assert ids[3, 0] != ids[2, 0] and ids[3, 0] == ids[5, 0] != ids[6, 0]
    assert ids[0, 1] == ids[2, 1] != ids[3, 1] and not set(ids[:, 0]) & set(ids[:, 1])


def test_engagement_helpers_count_by_hand() -> None:
    steps, rate = 60, 30.0  # two seconds, one env
    fallen = np.zeros((steps, 1, 2), dtype=bool)
    fallen[10, 0, 1] = True
    np.testing.assert_allclose(falls_per_minute(fallen, rate), [0.0, 30.0])  # 1 fall in 2 s
    dealt = np.zeros((steps, 1, 2))
    dealt[5:9, 0, 0] = 200.0  # one long contact: one hit
    dealt[20, 0, 0] = 200.0
    dealt[30, 0, 1] = 5.0  # below the threshold
    np.testing.assert_allclose(hits_per_minute(dealt, rate, threshold=10.0), [60.0, 0.0])
    root = np.zeros((steps, 1, 2, 3))
    root[:, 0, 1, :2] = [3.0, 4.0]
    root[:, 0, 1, 2] = 9.0  # height does not count
    assert mean_fighter_distance(root) == pytest.approx(5.0)


def test_punch_rate_counts_hand_extensions_by_hand() -> None:
    from types import SimpleNamespace

    from maaip.sim.humanoid import BODY_NAMES
    from maaip.sim.observations import FULL_SIZE, SELF_SPEC

    def hand_x(hand: str) -> int:
        return SELF_SPEC.slices["body_pos"].start + 3 * (BODY_NAMES.index(hand) - 1)

    steps, rate = 60, 30.0
    obs = np.zeros((steps, 1, 2, FULL_SIZE), np.float32)
    obs[..., hand_x("right_hand")] = obs[..., hand_x("left_hand")] = 0.3  # guard
    obs[5:9, 0, 0, hand_x("right_hand")] = 0.6  # a jab held for 4 steps: one punch
    obs[8:11, 0, 0, hand_x("left_hand")] = 0.6  # the other hand before the first is back: still one
    obs[20, 0, 0, hand_x("left_hand")] = 0.6
    obs[30, 0, 1, hand_x("right_hand")] = PUNCH_REACH_M - 0.05  # short of the reach
    obs[31, 0, 1, hand_x("left_hand") + 1] = 0.9  # sideways, not forward
    assert hand_reach(obs)[6, 0, 0] == pytest.approx(0.6)
    np.testing.assert_allclose(punches_per_minute(obs, rate), [60.0, 0.0])
    done = np.zeros((steps, 1), bool)
    done[6] = True  # a new episode starting extended counts as a new punch
    np.testing.assert_allclose(punches_per_minute(obs, rate, done), [90.0, 0.0])

    # The dataset's clips are episodes: (F, N, 274) with clip_index (N,).
    clip = SimpleNamespace(rate=rate)
    duo = SimpleNamespace(obs=np.moveaxis(obs[:, 0], 1, 0), clip_index=np.repeat([0, 1], [7, steps - 7]),
                          pairs=[(clip, clip)] * 2)
    np.testing.assert_allclose(dataset_punches_per_minute(duo), [90.0, 0.0])


def test_hand_reach_reads_the_simulated_hands() -> None:
    """hand_reach on env observations = the hands' forward offset from the pelvis in its heading frame."""
    from maaip.sim.env import FightEnv
    from maaip.sim.humanoid import BODY_NAMES
    from maaip.sim.observations import heading_frame

    env = FightEnv(3, seed=2)
    qpos, qvel = env.initial_states(3)
    qpos[..., 7:] += np.random.default_rng(0).uniform(-0.8, 0.8, qpos[..., 7:].shape)  # arms anywhere
    env.reset_to_states(np.arange(3), qpos, qvel)
    states = env.body_states()

    hands = states.pos[:, :, [BODY_NAMES.index("right_hand"), BODY_NAMES.index("left_hand")]]
    origin, rotation = heading_frame(states.pos[:, :, 0], states.quat[:, :, 0])
    local = np.einsum("efji,efhj->efhi", rotation, hands - origin[:, :, None])
    np.testing.assert_allclose(hand_reach(env.obs), local[..., 0].max(axis=-1), atol=1e-5)


def test_hand_speed_is_the_simulated_hands_world_speed() -> None:
    from maaip.sim.env import FightEnv
    from maaip.sim.humanoid import BODY_NAMES

    env = FightEnv(3, seed=2)
    qpos, qvel = env.initial_states(3)
    rng = np.random.default_rng(1)
    qpos[..., 7:] += rng.uniform(-0.8, 0.8, qpos[..., 7:].shape)
    qvel[...] = rng.normal(scale=2.0, size=qvel.shape)  # every body moving, the root spinning too
    env.reset_to_states(np.arange(3), qpos, qvel)
    hands = env.body_states().linvel[:, :, [BODY_NAMES.index("right_hand"), BODY_NAMES.index("left_hand")]]
    expected = np.linalg.norm(hands, axis=-1).mean(axis=-1)
    assert expected.min() > 0.5
    np.testing.assert_allclose(hand_speed(env.obs), expected, rtol=1e-5)
    np.testing.assert_allclose(mean_hand_speed(env.obs[None]), expected.mean(axis=0), rtol=1e-5)


def _facing_pair(k: int, seed: int) -> np.ndarray:
    """(k, 2, 35) two fighters in the default pose facing each other 0.3-0.9 m apart, arms anywhere."""
    from maaip.sim.scene import build_scene

    scene = build_scene(2)
    rng = np.random.default_rng(seed)
    qpos = np.repeat(scene.model.qpos0[scene.qpos_index][None], k, axis=0)
    qpos[:, 0, :2] = 0.0
    qpos[:, 1, 0], qpos[:, 1, 1] = rng.uniform(0.3, 0.9, k), rng.uniform(-0.2, 0.2, k)
    qpos[:, 0, 3:7] = [1.0, 0.0, 0.0, 0.0]
    qpos[:, 1, 3:7] = [0.0, 0.0, 0.0, 1.0]  # yaw pi: facing fighter 0
    qpos[..., 7:] += rng.uniform(-1.0, 1.0, qpos[..., 7:].shape)
    return qpos


def test_glove_gap_is_mujocos_distance_to_the_opponents_head_torso_and_pelvis() -> None:
    """The pose-only landed-punch test against MuJoCo's own geom distances in the simulator's scene."""
    import mujoco

    from maaip.data.retarget.contact import glove_gap
    from maaip.sim.humanoid import DAMAGE_BODIES
    from maaip.sim.scene import build_scene, fighter_prefix

    scene = build_scene(2)
    model, data = scene.model, mujoco.MjData(scene.model)

    def geoms(fighter: int, bodies) -> list[int]:
        names = {fighter_prefix(fighter) + b for b in bodies}
        return [g for g in range(model.ngeom) if model.body(int(model.geom_bodyid[g])).name in names]

    gloves, targets = geoms(0, ("right_hand", "left_hand")), geoms(1, DAMAGE_BODIES)
    qpos = _facing_pair(40, seed=3)
    expected = []
    fromto = np.zeros(6)
    for q in qpos:
        for f in range(2):
            data.qpos[scene.qpos_index[f]] = q[f]
        mujoco.mj_forward(model, data)
        expected.append(min(mujoco.mj_geomDistance(model, data, g, t, 2.0, fromto) for g in gloves for t in targets))
    expected = np.array(expected)
    assert (expected < LANDED_GAP_M).any() and (expected > 0.1).any()  # touches and misses both tested
    np.testing.assert_allclose(glove_gap(qpos[:, 0], qpos[:, 1]), expected, atol=1e-6)
    np.testing.assert_array_equal(landed(qpos)[:, 0], expected < LANDED_GAP_M)  # landed reads the same gaps


def test_landed_punches_count_touch_onsets_in_rollouts_and_clips() -> None:
    from types import SimpleNamespace

    qpos = _facing_pair(40, seed=3)
    touching = landed(qpos)
    steps = 60
    apart = qpos[~touching[:, 0] & ~touching[:, 1]][0]
    hit = qpos[touching[:, 0]][0]
    track = np.repeat(apart[None], steps, axis=0)
    track[10:14] = hit  # one punch held on for 4 steps
    track[30] = hit
    rollout_qpos = track[:, None]  # (T, E=1, 2, 35)
    rate = 30.0
    expected_0 = 2 / (steps / rate / 60)
    assert landed_per_minute(rollout_qpos, rate)[0] == pytest.approx(expected_0)
    done = np.zeros((steps, 1), bool)
    done[11] = True  # an episode starting in contact is a new touch
    assert landed_per_minute(rollout_qpos, rate, done)[0] == pytest.approx(1.5 * expected_0)
    clip = SimpleNamespace(rate=rate)
    duo = SimpleNamespace(qpos=track, clip_index=np.repeat([0, 1], [12, steps - 12]), pairs=[(clip, clip)] * 2)
    assert dataset_landed_per_minute(duo)[0] == pytest.approx(1.5 * expected_0)
    with pytest.raises(ValueError, match="two fighters"):
        landed(qpos[:, :1])


def test_report_scores_rollout_arrays_against_both_datasets(modes) -> None:
    """The plumbing from env-shaped rollout arrays to per-prior transitions (tiny feature sizes are
    not allowed: the report slices the real 223 / 274 observation layout)."""
    from types import SimpleNamespace

    from maaip.sim.observations import FULL_SIZE, SELF_SIZE

    rng = np.random.default_rng(5)
    steps, envs = 40, 3
    obs = rng.normal(size=(steps, envs, 2, FULL_SIZE)).astype(np.float32)
    next_obs = rng.normal(size=(steps, envs, 2, FULL_SIZE)).astype(np.float32)
    n = 200
    single = SimpleNamespace(obs=rng.normal(size=(n, SELF_SIZE)), next_obs=rng.normal(size=(n, SELF_SIZE)),
                             clip_index=np.repeat([0, 1], n // 2), clips=[None, None])
    clip = SimpleNamespace(rate=30.0)
    duo = SimpleNamespace(obs=rng.normal(size=(2, n, FULL_SIZE)), next_self_obs=rng.normal(size=(2, n, SELF_SIZE)),
                          clip_index=np.repeat([0, 1, 2, 3], n // 4), pairs=[(clip, clip)] * 4,
                          qpos=_facing_pair(n, seed=4))
    done = np.zeros((steps, envs), dtype=bool)
    done[19] = True
    rollout = Rollout(obs, next_obs, done, np.zeros((steps, envs, 2), bool), np.zeros((steps, envs, 2)),
                      np.zeros((steps, envs, 2, 3)) + [[0, 0, 0], [1, 0, 0]], 30.0)
    assert imitation_report(rollout, single, duo, segment=10).landed_per_minute == []  # no poses: not counted
    rollout.qpos = _facing_pair(steps * envs, seed=5).reshape(steps, envs, 2, 35)
    report = imitation_report(rollout, single, duo, segment=10)
    assert report.single.coverage.n_clips == 2 and report.interaction.coverage.n_clips == 4
    assert report.single.coverage.n_segments == envs * 2 * 2 * 2  # envs x episodes x chunks x fighters
    assert report.single.nearest_neighbour.n_rollout == steps * envs * 2
    assert report.mean_distance_m == pytest.approx(1.0)
    # Beside it, the data's own (it had none): the pairs stand 0.3-0.9 m apart.
    np.testing.assert_allclose(report.data_mean_distance_m, np.hypot(*duo.qpos[:, 1, :2].T).mean())
    assert report.to_dict()["interaction"]["classifier"]["n_test"] > 0
    assert len(report.punches_per_minute) == 2 and len(report.data_punches_per_minute) == 2
    np.testing.assert_allclose(report.landed_per_minute, landed_per_minute(rollout.qpos, 30.0, done))
    assert len(report.data_landed_per_minute) == 2 and min(report.landed_per_minute) > 0
    np.testing.assert_allclose(report.hand_speed_m_s, mean_hand_speed(obs))
    np.testing.assert_allclose(report.data_hand_speed_m_s, mean_hand_speed(np.moveaxis(duo.obs, 0, 1)))


def test_report_imitation_defaults_to_the_runs_datasets_or_says_why_not(tmp_path) -> None:
    """Without --single / --interaction the run's own datasets are scored against (checked in
    test_eval_reports); a run trained on one interaction dataset per fighter, or whose dataset
    moved, says which flag to give."""
    import torch

    from maaip.errors import MaaipError
    from maaip.eval.imitation import report_imitation_run
    from maaip.rl.checkpoint import FORMAT

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (tmp_path / "ds.h5").write_bytes(b"")
    sources = {"single": str(tmp_path / "ds.h5"), "interaction": [str(tmp_path / "a.h5"), str(tmp_path / "b.h5")]}
    torch.save({"format": FORMAT, "sources": sources}, run / "checkpoints" / "last.pt")
    with pytest.raises(MaaipError, match=r"was trained on one interaction dataset per fighter; pass --interaction"):
        report_imitation_run(run)
    sources["interaction"] = [str(tmp_path / "moved.h5")]
    torch.save({"format": FORMAT, "sources": sources}, run / "checkpoints" / "last.pt")
    with pytest.raises(MaaipError, match=r"moved.h5: no such file \(a dataset .*run was trained on\); if it moved, "
                                         r"pass --interaction"):
        report_imitation_run(run)
