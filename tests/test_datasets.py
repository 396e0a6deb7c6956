"""Datasets speak the simulator's language, round-trip, and refuse stale or corrupt files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from maaip.data.datasets import (
    DatasetError, MotionClip, build_interaction, build_single, read_interaction, read_single,
    write_datasets, write_interaction, write_single,
)
from maaip.sim.env import FightEnv
from maaip.sim.humanoid import humanoid_model
from maaip.sim.kinematics import motion_qvel
from maaip.sim.observations import FULL_SIZE, SELF_SIZE
from maaip.sim.scene import build_scene

RATE = 30.0


def _swaying_motion(n_frames: int, phase: float, qpos0: np.ndarray) -> np.ndarray:
    """Standing pose with every hinge swinging gently, the root drifting and turning."""
    t = np.arange(n_frames)[:, None] / RATE
    qpos = np.tile(qpos0, (n_frames, 1))
    lo, hi = humanoid_model().jnt_range[1:].T
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    qpos[:, 7:] = centre + 0.3 * half * np.sin(2 * np.pi * 0.7 * t + phase + np.arange(28))
    qpos[:, 0] += 0.2 * t[:, 0]
    yaw0 = 2 * np.arctan2(qpos0[6], qpos0[3])
    yaw = yaw0 + 0.3 * np.sin(t[:, 0] + phase)
    qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6] = np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)
    return qpos


@pytest.fixture(scope="module")
def pair() -> tuple[MotionClip, MotionClip]:
    scene = build_scene()
    qpos0 = scene.default_qpos()[scene.qpos_index]
    return tuple(  # type: ignore[return-value]
        MotionClip(name=f"sway/{f}", take="sway", actor="AB"[f], rate=RATE,
                   qpos=_swaying_motion(40, 1.3 * f, qpos0[f]), errors={"marker_rmse_mm": 3.0})
        for f in (0, 1)
    )


def test_qvel_is_the_derivative_of_qpos_in_mujoco_conventions(pair) -> None:
    clip = pair[0]
    hinge_rate = np.gradient(clip.qpos[:, 7:], 1 / RATE, axis=0)
    assert np.allclose(clip.qvel[1:-1, 6:], hinge_rate[1:-1], atol=1e-9)
    assert np.allclose(clip.qvel[1:-1, :3], np.gradient(clip.qpos[:, :3], 1 / RATE, axis=0)[1:-1], atol=1e-9)
    # Root angular velocity is in the body frame: a pure yaw gives only a z component.
    assert np.abs(clip.qvel[:, 3:5]).max() < 1e-9 and np.abs(clip.qvel[:, 5]).max() > 0.05


def test_interaction_dataset_frames_observe_the_same_in_the_environment(pair) -> None:
    ds = build_interaction([pair])
    assert ds.obs.shape == (2, 39, FULL_SIZE) and ds.next_self_obs.shape == (2, 39, SELF_SIZE)
    frames = np.array([0, 17, 38])
    env = FightEnv(len(frames), seed=0, n_threads=1)
    obs = env.reset_to_states(np.arange(len(frames)), ds.qpos[frames], ds.qvel[frames])
    np.testing.assert_allclose(obs, ds.obs[:, frames].transpose(1, 0, 2), atol=2e-5)
    # The stored next self-observation is the self part of the next frame's observation.
    np.testing.assert_allclose(ds.next_self_obs[:, :-1], ds.obs[:, 1:, :SELF_SIZE], atol=1e-6)


def test_single_and_interaction_round_trip(tmp_path, pair) -> None:
    single = build_single(list(pair), attrs={"sources": ["sway.c3d"]})
    write_single(tmp_path / "ds.h5", single)
    back = read_single(tmp_path / "ds.h5")
    assert back.n_transitions == 2 * 39 and len(back.clips) == 2
    np.testing.assert_array_equal(back.obs, single.obs)
    np.testing.assert_array_equal(back.clip_index, single.clip_index)
    assert back.clips[1].errors == {"marker_rmse_mm": 3.0} and back.attrs["sources"] == ["sway.c3d"]
    np.testing.assert_array_equal(back.clips[0].qpos, pair[0].qpos)

    duo = build_interaction([pair])
    write_interaction(tmp_path / "duo.h5", duo)
    back_duo = read_interaction(tmp_path / "duo.h5")
    np.testing.assert_array_equal(back_duo.obs, duo.obs)
    np.testing.assert_array_equal(back_duo.qpos, duo.qpos)
    assert back_duo.attrs["fighters"] == [["A", "B"]]
    with pytest.raises(DatasetError, match="expected 'maaip.single'"):
        read_single(tmp_path / "duo.h5")


def test_stale_spec_hash_and_nan_are_refused(tmp_path, pair) -> None:
    path = tmp_path / "ds.h5"
    write_single(path, build_single([pair[0]]))
    with h5py.File(path, "r+") as h5:
        h5.attrs["obs_spec_hash"] = "0123456789abcdef"
    with pytest.raises(DatasetError, match="observation spec 0123456789abcdef does not match"):
        read_single(path)

    write_single(path, build_single([pair[0]]))
    with h5py.File(path, "r+") as h5:
        h5["transitions/obs"][3, 5] = np.nan
    with pytest.raises(DatasetError, match="NaN"):
        read_single(path)


def damage_first_chunk(path, dataset: str) -> None:
    """Overwrite the start of ``dataset``'s first stored (gzip) chunk, as a bad copy or disk would."""
    with h5py.File(path, "r") as h5:
        offset = h5[dataset].id.get_chunk_info(0).byte_offset
    with open(path, "r+b") as handle:
        handle.seek(offset)
        handle.write(b"\xff" * 64)


def test_a_damaged_or_malformed_dataset_is_one_line_naming_what(tmp_path, pair) -> None:
    """Files that open but are damaged inside ended in tracebacks (OSError from h5py, KeyError,
    ZeroDivisionError in inspect) or passed as valid (a pair whose fighters differ in length)."""
    path = tmp_path / "ds.h5"
    write_single(path, build_single([pair[0]]))
    damage_first_chunk(path, "transitions/obs")
    with pytest.raises(DatasetError, match=r"ds.h5: /transitions/obs cannot be read, the file is damaged \("):
        read_single(path)

    for attr, value, problem in (("rate", 0.0, "has rate 0.0, not a positive number"),
                                 ("rate", "abc", "has rate 'abc', not a positive number"),
                                 ("name", None, "has no 'name' attribute")):
        write_single(path, build_single([pair[0]]))
        with h5py.File(path, "r+") as h5:
            if value is None:
                del h5["clips/0000"].attrs[attr]
            else:
                h5["clips/0000"].attrs[attr] = value
        with pytest.raises(DatasetError, match=f"ds.h5: /clips/0000 {problem}"):
            read_single(path)
    write_single(path, build_single([pair[0]]))
    with h5py.File(path, "r+") as h5:
        del h5["transitions"]
    with pytest.raises(DatasetError, match=r"ds.h5: damaged dataset \(.*'transitions' doesn't exist"):
        read_single(path)

    duo = tmp_path / "duo.h5"
    write_interaction(duo, build_interaction([pair]))
    with h5py.File(duo, "r+") as h5:
        for key in ("qpos", "qvel"):
            short = h5[f"pairs/0000/fighter1/{key}"][:10]
            del h5[f"pairs/0000/fighter1/{key}"]
            h5[f"pairs/0000/fighter1/{key}"] = short
    with pytest.raises(DatasetError, match="duo.h5: pair 0000: fighter0 has 40 frames, fighter1 10"):
        read_interaction(duo)


def test_a_failed_write_leaves_no_file_and_keeps_the_old_one(tmp_path, pair, monkeypatch) -> None:
    path = tmp_path / "ds.h5"
    write_single(path, build_single([pair[0]]))
    before = path.read_bytes()
    import maaip.data.datasets as datasets

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(datasets, "_write_clip", broken)
    with pytest.raises(RuntimeError):
        write_single(path, build_single([pair[0]]))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.h5"]
    with pytest.raises(RuntimeError):
        write_single(tmp_path / "new.h5", build_single([pair[0]]))
    assert not (tmp_path / "new.h5").exists()


def test_a_retargets_two_datasets_are_renamed_into_place_together(tmp_path, pair, monkeypatch) -> None:
    """A failure while the second file is written keeps both earlier files: ds.h5 was renamed
    into place before duo.h5 was written, so a failed (or interrupted) retarget left a new
    single-actor set beside the old interaction set."""
    import maaip.data.datasets as datasets

    single, duo = tmp_path / "ds.h5", tmp_path / "duo.h5"
    write_datasets(single=(single, build_single([pair[0]])), interaction=(duo, build_interaction([pair])))
    before = single.read_bytes(), duo.read_bytes()

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(datasets, "_fill_interaction", broken)
    with pytest.raises(KeyboardInterrupt):
        write_datasets(single=(single, build_single(list(pair))), interaction=(duo, build_interaction([pair])))
    assert (single.read_bytes(), duo.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.h5", "duo.h5"]


def test_motion_qvel_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError):
        motion_qvel(np.zeros((4, 30)), RATE)


def test_inspect_describes_valid_files_and_rejects_tampered_ones(tmp_path, pair) -> None:
    import json

    from typer.testing import CliRunner

    from maaip.cli import app

    write_interaction(tmp_path / "duo.h5", build_interaction([pair]))
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "duo.h5"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["kind"] == "interaction" and summary["obs_spec_matches"] is True
    # A pair's 40 frames are 40 frames of sparring (they read 80, twice the time, as each fighter was counted).
    assert (summary["clips"], summary["frames"], summary["transitions"]) == (1, 40, 39)
    assert summary["seconds"] == pytest.approx(40 / RATE)
    assert summary["rate"] == [RATE]  # train needs the policy's 30 Hz: the user can check it here
    assert summary["fit_errors"]["marker_rmse_mm"] == {"mean": 3.0, "max": 3.0}

    with h5py.File(tmp_path / "duo.h5", "r+") as h5:
        h5.attrs["obs_spec_hash"] = "ffffffffffffffff"
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "duo.h5")])
    assert result.exit_code == 2 and "does not match" in result.output and "Traceback" not in result.output
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "junk.h5")])
    assert result.exit_code == 2 and "junk.h5" in result.output
    # A run (or its checkpoint) is not a data file; the error says where a run's facts are.
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    (tmp_path / "run" / "checkpoints" / "last.pt").write_bytes(b"")
    for path, what in ((tmp_path / "run", "a training run"),
                       (tmp_path / "run" / "checkpoints" / "last.pt", "a training checkpoint")):
        result = CliRunner().invoke(app, ["inspect", str(path)])
        assert result.exit_code == 2
        assert f"{path}: {what}, not a data file; inspect reads takes.h5, ds.h5 and duo.h5" in " ".join(result.stderr.split())


def test_inspect_table_rounds_figures_that_json_keeps_whole() -> None:
    from maaip.cli import readable_figures

    errors = {"marker_rmse_mm": {"mean": 19.447292666829682, "max": 203.7352423470704}, "clips": [3, 0.123456]}
    assert readable_figures(errors) == {"marker_rmse_mm": {"mean": 19.45, "max": 203.7}, "clips": [3, 0.1235]}
    assert readable_figures("ee6eba9b") == "ee6eba9b" and readable_figures(True) is True
