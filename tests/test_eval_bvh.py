"""BVH export: re-read with our BVH reader, the joints land on the simulator's body origins."""

from __future__ import annotations

import numpy as np
import pytest

from maaip.data.readers.bvh import read_bvh
from maaip.eval.bvh_export import motion_to_bvh, write_bvh
from maaip.sim.humanoid import BODY_NAMES, QVEL_SIZE, joint_ranges, standing_qpos
from maaip.sim.kinematics import body_states_from_motion


def _random_motion(frames: int, seed: int = 0) -> np.ndarray:
    """Poses over each hinge's whole range, any root orientation, wandering root."""
    rng = np.random.default_rng(seed)
    qpos = np.tile(standing_qpos(), (frames, 1))
    ranges = joint_ranges()
    qpos[:, 7:] = rng.uniform(ranges[:, 0], ranges[:, 1], size=(frames, 28))
    qpos[:, :3] += np.cumsum(rng.normal(scale=0.05, size=(frames, 3)), axis=0)
    quat = rng.normal(size=(frames, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return qpos


def test_reread_bvh_recovers_body_origins_within_a_millimetre(tmp_path) -> None:
    qpos = _random_motion(25)
    path = write_bvh(tmp_path / "clip.bvh", qpos, 30.0)
    capture = read_bvh(path)  # units guessed from the body's size: must come out as centimetres
    assert capture.metadata["units"] == "cm"
    assert capture.rate == 30.0 and capture.n_frames == 25
    expected = body_states_from_motion(qpos, np.zeros((len(qpos), QVEL_SIZE))).pos
    got = capture.positions[:, [capture.labels.index(name) for name in BODY_NAMES]]
    assert np.abs(got - expected).max() < 1e-3
    # End Sites (head top, glove tips, toes) come back as <joint>_End, beyond their joints.
    for leaf in ("head", "right_hand", "left_hand", "right_foot", "left_foot"):
        tip = capture.positions[:, capture.labels.index(f"{leaf}_End")]
        assert np.linalg.norm(tip - got[:, BODY_NAMES.index(leaf)], axis=-1).min() > 0.05
    assert [capture.labels[p] for p in capture.parents[1:4]] == ["pelvis", "torso", "head"]


def test_ball_joint_channels_are_the_simulator_hinge_angles() -> None:
    qpos = standing_qpos()[None].copy()
    qpos[0, 7:10] = [0.3, -0.5, 0.7]  # abdomen x, y, z
    values = np.array(motion_to_bvh(qpos, 30.0).splitlines()[-1].split(), dtype=float)
    # Root: 3 positions + 3 rotations, then the torso's Xrotation Zrotation Yrotation.
    np.testing.assert_allclose(values[6:9], np.degrees([0.3, 0.5, 0.7]), atol=1e-5)
    np.testing.assert_allclose(values[3:6], 0.0, atol=1e-6)  # standing upright, facing +x


def test_angles_are_continuous_over_time() -> None:
    frames = 90
    qpos = np.tile(standing_qpos(), (frames, 1))
    yaw = np.linspace(0, 4 * np.pi, frames)  # two full turns on the spot
    qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
    rows = motion_to_bvh(qpos, 30.0).splitlines()[-frames:]
    root_yaw = np.array([float(r.split()[5]) for r in rows])  # Yrotation: about the vertical
    assert np.abs(np.diff(root_yaw)).max() < 10.0
    assert root_yaw[-1] - root_yaw[0] == pytest.approx(720.0, abs=1e-3)


def test_bad_motion_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="qpos must be"):
        write_bvh(tmp_path / "x.bvh", np.zeros((3, 30)), 30.0)
    assert list(tmp_path.iterdir()) == []
