"""FightEnv: observations, damage, falls, blow-ups, determinism."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from maaip.sim.actions import hinge_angles_to_action
from maaip.sim.env import EnvConfig, FightEnv
from maaip.sim.humanoid import humanoid_model
from maaip.sim.kinematics import body_states_from_motion
from maaip.sim.observations import (
    FULL_SIZE,
    FULL_SPEC,
    SELF_SIZE,
    SELF_SPEC,
    BodyStates,
    heading_frame,
    observe,
    observe_self,
)

HINGES = [humanoid_model().joint(j).name for j in range(1, humanoid_model().njnt)]


def pose(**angles: float) -> np.ndarray:
    hinges = np.zeros(28)
    for name, value in angles.items():
        hinges[HINGES.index(name)] = value
    return hinges


def yaw_quat(yaw: float) -> list[float]:
    return [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


def random_bout_states(steps: int = 20, seed: int = 0) -> tuple[FightEnv, BodyStates]:
    env = FightEnv(4, seed=seed, config=EnvConfig(spacing=1.0, random_start=False))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        env.step(rng.normal(0, 0.2, size=(4, 2, 28)))
    return env, env.body_states()


def test_observation_layout_is_the_papers():
    assert FULL_SIZE == 274 and SELF_SIZE == 223
    assert [(n, s.stop - s.start) for n, s in FULL_SPEC.slices.items()] == [
        ("root_height", 1), ("body_pos", 42), ("body_rot", 90), ("body_linvel", 45), ("body_angvel", 45),
        ("opp_root_pos", 3), ("opp_root_rot", 6), ("opp_root_linvel", 3), ("opp_root_angvel", 3),
        ("opp_key_pos", 18), ("opp_key_linvel", 18),
    ]
    assert SELF_SPEC.hash == SELF_SPEC.hash and len(FULL_SPEC.hash) == 16
    assert SELF_SPEC.hash != FULL_SPEC.hash
    env = FightEnv(2, config=EnvConfig(random_start=False))
    assert env.obs.shape == (2, 2, 274) and env.obs.dtype == np.float32
    # Standing in the default pose: root height is the pelvis height, the opponent 1.5 m ahead.
    obs = env.obs[0, 0]
    assert obs[FULL_SPEC.slices["root_height"]][0] == pytest.approx(0.98, abs=1e-3)
    np.testing.assert_allclose(obs[FULL_SPEC.slices["opp_root_pos"]], [1.5, 0.0, 0.98], atol=1e-3)
    # The opponent faces us: its tangent (x axis) points back along -x of our heading frame.
    np.testing.assert_allclose(obs[FULL_SPEC.slices["opp_root_rot"]][:3], [-1, 0, 0], atol=1e-6)


def test_observation_is_invariant_to_a_common_yaw_and_translation():
    _, states = random_bout_states()
    yaw, shift = 1.1, np.array([2.0, -3.0, 0.0])
    rot = Rotation.from_euler("z", yaw)
    mat = rot.as_matrix()

    def move(s: BodyStates) -> BodyStates:
        q = Rotation.from_quat(s.quat.reshape(-1, 4)[:, [1, 2, 3, 0]])
        q = (rot * q).as_quat()[:, [3, 0, 1, 2]].reshape(s.quat.shape)
        return BodyStates(s.pos @ mat.T + shift, q, s.linvel @ mat.T, s.angvel @ mat.T)

    a = BodyStates(states.pos[:, 0], states.quat[:, 0], states.linvel[:, 0], states.angvel[:, 0])
    b = BodyStates(states.pos[:, 1], states.quat[:, 1], states.linvel[:, 1], states.angvel[:, 1])
    np.testing.assert_allclose(observe(move(a), move(b)), observe(a, b), atol=2e-5)
    # A change of the opponent alone does change the observation.
    assert not np.allclose(observe(a, move(b)), observe(a, b), atol=1e-3)


def test_heading_frame_ignores_pelvis_pitch_and_roll():
    yaw = 0.7
    for pitch, roll in [(0.4, 0.0), (0.0, -0.5), (0.6, 0.3)]:
        tilted = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()[[3, 0, 1, 2]]
        origin, heading = heading_frame(np.array([1.0, 2.0, 0.9]), tilted)
        np.testing.assert_allclose(heading, Rotation.from_euler("z", yaw).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(origin, [1.0, 2.0, 0.0])


def test_swapping_fighters_swaps_self_and_opponent_parts():
    env, _ = random_bout_states(steps=10)
    qpos, qvel = env.fighter_states()
    obs = env.reset_to_states(np.arange(4), qpos, qvel).copy()
    swapped = env.reset_to_states(np.arange(4), qpos[:, ::-1], qvel[:, ::-1])
    np.testing.assert_array_equal(swapped[:, 0], obs[:, 1])
    np.testing.assert_array_equal(swapped[:, 1], obs[:, 0])


def test_dataset_path_and_simulator_path_give_the_same_observations():
    """Observations from (qpos, qvel) via the kinematics helper equal the environment's."""
    env, _ = random_bout_states(steps=15)
    qpos, qvel = env.fighter_states()
    states = [body_states_from_motion(qpos[:, f], qvel[:, f]) for f in range(2)]
    offline = np.stack([observe(states[0], states[1]), observe(states[1], states[0])], axis=1)
    online = env.reset_to_states(np.arange(4), qpos, qvel)
    np.testing.assert_allclose(online, offline, atol=1e-6)
    np.testing.assert_allclose(online[..., :SELF_SIZE], np.stack([observe_self(s) for s in states], axis=1), atol=1e-6)


def _place(env: FightEnv, fighter0: tuple, fighter1: tuple, hinges0=None, hinges1=None) -> None:
    qpos, qvel = env.fighter_states()
    for f, (xy, yaw, hinges) in enumerate([(*fighter0, hinges0), (*fighter1, hinges1)]):
        qpos[:, f, :3] = [xy[0], xy[1], 0.98]
        qpos[:, f, 3:7] = yaw_quat(yaw)
        qpos[:, f, 7:] = 0.0 if hinges is None else hinges
    env.reset_to_states(np.arange(env.n_envs), qpos, np.zeros_like(qvel))


def test_no_damage_with_fighters_three_metres_apart():
    env = FightEnv(2, config=EnvConfig(random_start=False))
    _place(env, ((0, 0), 0.0), ((3.0, 0), np.pi))
    rng = np.random.default_rng(0)
    for _ in range(30):
        result = env.step(rng.normal(0, 0.1, size=(2, 2, 28)))
        assert not result.damage.received.any() and not result.damage.dealt.any()


def test_a_jab_to_the_head_is_damage_received_by_the_opponent_and_dealt_by_the_puncher():
    guard = pose(right_shoulder_x=0.3, right_shoulder_y=-1.9, right_elbow=2.4)
    jab = pose(right_shoulder_x=0.3, right_shoulder_y=-1.9, right_elbow=0.0)
    env = FightEnv(1, config=EnvConfig(random_start=False))
    # Opponent's head just beyond the extended glove (glove at about (0.58, -0.27, 1.53)).
    _place(env, ((0, 0), 0.0), ((0.69, -0.27), np.pi), hinges0=guard)
    action = np.zeros((1, 2, 28))
    action[0, 0] = hinge_angles_to_action(jab)
    head_received = 0.0
    for _ in range(20):
        result = env.step(action)
        np.testing.assert_allclose(result.damage.dealt[:, 0], result.damage.received[:, 1])
        np.testing.assert_allclose(result.damage.dealt[:, 1], result.damage.received[:, 0])
        head_received += result.damage.by_body[0, 1, 0]
        assert result.damage.received[0, 0] == 0.0  # the puncher is not hit
        np.testing.assert_allclose(result.damage.dealt_by_hands, result.damage.dealt)  # all of it by the glove
    assert head_received > 10.0
    assert result.episode_received[0, 1] == pytest.approx(result.episode_dealt[0, 0])
    assert result.episode_received[0, 1] > 10.0


def test_a_body_check_is_dealt_damage_but_not_by_the_hands():
    env = FightEnv(1, config=EnvConfig(random_start=False))
    qpos, qvel = env.fighter_states()
    for f, (x, yaw) in enumerate([(0.0, 0.0), (0.4, np.pi)]):  # face to face, arms down
        qpos[0, f, :3], qpos[0, f, 3:7], qpos[0, f, 7:] = [x, 0.0, 0.98], yaw_quat(yaw), 0.0
    qvel[:] = 0.0
    qvel[0, 1, 0] = -1.0  # fighter 1 walks into fighter 0 at 1 m/s: chest meets chest
    env.reset_to_states(np.arange(1), qpos, qvel)
    dealt = by_hands = np.zeros(2)
    for _ in range(6):
        result = env.step(np.zeros((1, 2, 28)))
        dealt, by_hands = dealt + result.damage.dealt[0], by_hands + result.damage.dealt_by_hands[0]
    assert (dealt > 100.0).all() and (by_hands == 0.0).all()


def test_a_fighter_lying_on_the_floor_ends_the_episode():
    env = FightEnv(2, config=EnvConfig(random_start=False, fall_grace_steps=3))
    qpos, qvel = env.fighter_states()
    qpos[0, 0, :3] = [0.0, 0.0, 0.12]  # on its back
    qpos[0, 0, 3:7] = Rotation.from_euler("y", -np.pi / 2).as_quat()[[3, 0, 1, 2]]
    env.reset_to_states(np.arange(2), qpos, np.zeros_like(qvel))
    ended_at = None
    for step in range(1, 10):
        result = env.step(np.zeros((2, 2, 28)))
        if result.done[0]:
            ended_at = step
            break
        assert not result.done[1]
    assert ended_at == 4  # first step after the grace period
    assert result.terminated[0] and result.fallen[0, 0] and not result.fallen[0, 1]
    assert not result.done[1] and env.falls.tolist() == [1, 0]
    assert result.episode_length[0] == 4 and env.episode_length[0] == 0  # reset afterwards


def test_standing_still_is_stable_and_truncates_at_the_time_limit():
    env = FightEnv(2, config=EnvConfig(random_start=False, max_steps=40))
    for step in range(40):
        result = env.step(np.zeros((2, 2, 28)))
    assert result.truncated.all() and not result.terminated.any()
    assert env.falls.sum() == 0 and env.blowups == 0


def test_nan_in_one_scene_resets_only_that_scene():
    config = EnvConfig(random_start=False)
    env, reference = FightEnv(3, seed=5, config=config), FightEnv(3, seed=5, config=config)
    rng = np.random.default_rng(0)
    actions = [rng.normal(0, 0.2, size=(3, 2, 28)) for _ in range(6)]
    for a in actions[:3]:
        env.step(a)
        reference.step(a)
    env._qpos[1, 10] = np.nan  # corrupt scene 1's physics state
    for k, a in enumerate(actions[3:]):
        result, expected = env.step(a), reference.step(a)
        assert np.isfinite(result.obs).all() and np.isfinite(result.terminal_obs).all()
        np.testing.assert_array_equal(result.obs[[0, 2]], expected.obs[[0, 2]])
        if k == 0:
            assert result.blowup.tolist() == [False, True, False] and result.done[1]
    assert env.blowups == 1 and reference.blowups == 0


def test_blowups_leave_no_mujoco_log_in_the_working_folder(tmp_path, monkeypatch, capfd, caplog) -> None:
    # Left alone MuJoCo appends each warning to ./MUJOCO_LOG.TXT and prints it to stdout.
    monkeypatch.chdir(tmp_path)
    env = FightEnv(4, seed=2, n_threads=2, config=EnvConfig(random_start=False))
    env.step(np.zeros((4, 2, 28)))
    env._qpos[::2, 10] = np.nan
    with caplog.at_level("DEBUG", logger="maaip.sim.mujoco"):
        result = env.step(np.zeros((4, 2, 28)))
    assert result.blowup.tolist() == [True, False, True, False]
    assert list(tmp_path.iterdir()) == []
    assert "unstable" not in capfd.readouterr().out
    assert sum("unstable" in r.getMessage() and r.levelname == "DEBUG" for r in caplog.records) == 2


def test_other_mujoco_warnings_are_logged_once_each(caplog) -> None:
    from maaip.sim.mujoco_messages import log_mujoco_warning

    with caplog.at_level("WARNING", logger="maaip.sim.mujoco"):
        for time in ("0.1000", "0.2000"):
            log_mujoco_warning(f"Pre-allocated constraint buffer is full. Time = {time}.")
    assert [r.getMessage() for r in caplog.records] == [
        "MuJoCo: Pre-allocated constraint buffer is full. Time = 0.1000."]


def test_same_seed_same_trajectories_at_any_thread_count():
    def run(seed: int, threads: int) -> np.ndarray:
        env = FightEnv(4, seed=seed, n_threads=threads)
        rng = np.random.default_rng(seed)
        return np.stack([env.step(rng.normal(0, 0.3, size=(4, 2, 28))).obs for _ in range(40)])

    first = run(3, 1)
    np.testing.assert_array_equal(first, run(3, 2))
    assert not np.array_equal(first, run(4, 1))


def test_reference_state_init_uses_the_given_states():
    env = FightEnv(6, seed=0)
    qpos, qvel = env.fighter_states()
    env.set_reference_states(qpos[:1], qvel[:1], probability=1.0)
    env.reset()
    after, _ = env.fighter_states()
    np.testing.assert_allclose(after, np.broadcast_to(qpos[:1], after.shape))


def test_training_configs_default_starts_are_the_environments() -> None:
    from maaip.rl.config import DEFAULT_START_SEPARATION, RunConfig

    assert EnvConfig().separation == DEFAULT_START_SEPARATION == tuple(RunConfig().start_separation)
