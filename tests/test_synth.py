"""maaip synth: scripted fighters, markers by FK, corruption with ground truth, QTM-like C3D."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from maaip.cli import app
from maaip.data.c3d_writer import C3DWriteError, write_c3d
from maaip.data.fk import body_points, forward_kinematics_qpos
from maaip.data.markersets import detect_markerset, load_markerset
from maaip.data.readers import read_capture
from maaip.data.synth import REASONS, SynthError, clean_markers, make_shadow, make_spar, read_truth, write_take
from maaip.data.synth.corruption import FLY, MISSING, SWAP
from maaip.data.synth.motion import foot_sole_heights
from maaip.errors import MaaipError
from maaip.sim.humanoid import BODY_NAMES, joint_ranges

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "raw_mocap"
#: The committed sample's generator settings (raw_mocap/README.md says the same).
SAMPLE_ARGS = {"seconds": 15.0, "shadow_seconds": 8.0, "seed": 0}


@pytest.fixture(scope="module")
def spar():
    return make_spar(10.0, seed=3)


@pytest.fixture(scope="module")
def shadow():
    return make_shadow(5.0, seed=3)


@pytest.fixture(scope="module")
def written(spar, tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    return write_take(spar, out)


def test_markers_sit_at_their_nominal_offsets(spar, shadow):
    """Clean markers equal body pose * offset, with poses from our torch FK (independent of MuJoCo)."""
    for take in (spar, shadow):
        for a in range(len(take.actors)):
            kin = forward_kinematics_qpos(take.qpos[a])
            cols = np.flatnonzero(take.actor_of_marker == a)
            bodies = torch.as_tensor([BODY_NAMES.index(take.marker_body[c]) for c in cols])
            local = torch.as_tensor(take.marker_offset[cols]).expand(take.n_frames, -1, -1)
            expected = body_points(kin, bodies, local).numpy()
            np.testing.assert_allclose(take.clean[:, cols], expected, atol=1e-9)
        ms = load_markerset("qualisys_animation")
        for c in range(len(take.labels)):
            m = ms.marker(take.marker_name[c])
            assert take.marker_body[c] == m.body and tuple(take.marker_offset[c]) == m.offset


def test_labels_follow_the_qualisys_animation_set(spar, shadow):
    ms = load_markerset("qualisys_animation")
    required = [m.name for m in ms.required()]
    assert len(spar.labels) == 88 and spar.actors == ["A", "B"]
    for prefix in ("A", "B"):
        names = [lab[2:] for lab in spar.labels if lab.startswith(prefix + "_")]
        assert len(names) == 44 and set(required) <= set(names)
        assert set(names) - set(required) == {"LHandIn", "RHandIn"}
        assert names == [m for m in ms.names() if m in names]  # the set's order
    assert len(shadow.labels) == 46 and shadow.actors == [""]
    assert set(required) <= set(shadow.labels)
    match = detect_markerset(shadow.labels)
    assert match is not None and match.markerset.name == "qualisys_animation" and not match.missing_required


def test_motion_is_plausible(spar, shadow):
    rng = joint_ranges()
    for take in (spar, shadow):
        hinges = take.qpos[..., 7:]
        assert (hinges >= rng[:, 0] - 1e-6).all() and (hinges <= rng[:, 1] + 1e-6).all()
        assert np.allclose(np.linalg.norm(take.qpos[..., 3:7], axis=-1), 1.0, atol=1e-6)
        for a in range(len(take.actors)):
            soles = foot_sole_heights(take.qpos[a])  # (T, foot, corner)
            assert soles.min() > -0.001, "a foot goes through the floor"
            # The front edge of each sole (corners 2, 3) rests on the floor most of the time.
            assert ((soles[:, :, 2:] < 0.002).all(axis=2).mean(axis=0) > 0.5).all()
            # pelvis stays at a crouched standing height, speed stays human (< 4 m/s)
            root = take.qpos[a, :, :3]
            assert 0.75 < root[:, 2].min() and root[:, 2].max() < 1.0
            assert (np.linalg.norm(np.diff(root, axis=0), axis=1) * take.rate).max() < 4.0
    # The fighters start 3.2-4 m apart and approach to punching range.
    dist = np.linalg.norm(spar.qpos[0, :, :2] - spar.qpos[1, :, :2], axis=1)
    assert 3.0 < dist[0] < 4.1 and dist.min() < 1.2
    punches = [e for e in spar.events if e["action"] == "punch"]
    assert {p["kind"] for p in punches} <= {"jab", "cross", "hook"} and len(punches) >= 3
    assert any(p["landed"] for p in punches)
    assert spar.contact.any() and not shadow.contact.any()


def test_planted_feet_do_not_slide(spar):
    """Where a sole corner rests on the floor in consecutive frames it moves < 0.5 mm per frame."""
    corners = [(0.16, 0.045, -0.07), (0.16, -0.045, -0.07)]  # front sole edge: the pivot
    for a in range(2):
        kin = forward_kinematics_qpos(spar.qpos[a])
        for body in ("left_foot", "right_foot"):
            idx = torch.as_tensor([BODY_NAMES.index(body)] * 2)
            local = torch.as_tensor(corners, dtype=torch.float64).expand(spar.n_frames, -1, -1)
            pts = body_points(kin, idx, local).numpy()
            for p in pts.transpose(1, 0, 2):
                resting = (p[1:, 2] < 0.002) & (p[:-1, 2] < 0.002)
                step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
                assert resting.mean() > 0.5 and step[resting].max() < 5e-4


def test_corruption_codes_match_the_samples(spar, shadow):
    for take in (spar, shadow):
        codes = take.codes
        missing = np.isin(codes, MISSING)
        assert np.array_equal(missing, np.isnan(take.observed).any(axis=2))
        assert np.array_equal(missing, np.isnan(take.residuals))
        err = np.linalg.norm(take.observed - take.clean, axis=2)
        good = codes == 0
        sigma = take.config.noise_std
        assert np.nanmax(err[good]) < 6 * sigma
        assert abs(np.std((take.observed - take.clean)[good]) / sigma - 1.0) < 0.05
        r = take.residuals[good]
        assert 0.0005 - 1e-9 <= r.min() and r.max() <= 0.003 + 1e-9
        summary = take.summary()
        for k, name in enumerate(REASONS[1:], start=1):
            assert summary["corrupted"][name] == int((codes == k).sum())
        assert (codes == 1).sum() > 0  # occlusion gaps exist in every take
    wrong = (spar.codes == FLY) | (spar.codes == SWAP)
    assert wrong.sum() > 0 and np.isnan(spar.observed).any()
    assert err_min(spar, wrong) >= 0.03  # a flying or swapped sample is far off the truth
    # swapped samples sit on a marker of the other fighter
    for b in spar.bursts:
        if b["mode"] == "contact_swap":
            f, m = b["frame"], b["marker"]
            others = spar.actor_of_marker != spar.actor_of_marker[m]
            d = np.linalg.norm(spar.clean[f, others] - spar.observed[f, m], axis=1)
            assert d.min() < 0.005


def err_min(take, mask):
    return float(np.linalg.norm(take.observed - take.clean, axis=2)[mask].min())


def test_c3d_round_trips_through_our_reader(spar, written):
    c3d_path, _ = written
    cap = read_capture(c3d_path)
    assert cap.labels == spar.labels and cap.rate == 200.0 and cap.n_frames == spar.n_frames
    assert cap.metadata["units"] == "mm" and cap.metadata["storage"] == "float"
    assert cap.metadata["up_axis"] == "z" and cap.metadata["residuals_reliable"]
    assert np.array_equal(np.isnan(cap.positions), np.isnan(spar.observed))
    np.testing.assert_allclose(cap.positions, spar.observed, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(cap.residuals, spar.residuals, atol=1e-9, equal_nan=True)


def test_truth_file_is_consistent(spar, written):
    c3d_path, truth_path = written
    truth = read_truth(truth_path)
    assert truth.labels == spar.labels and truth.actors == ["A", "B"] and truth.rate == 200.0
    assert truth.qpos.shape == (2, spar.n_frames, 35)
    assert np.array_equal(truth.qpos, spar.qpos) and np.array_equal(truth.codes, spar.codes)
    assert truth.reasons == list(REASONS) and np.array_equal(truth.contact, spar.contact)
    np.testing.assert_allclose(clean_markers(truth), spar.clean, atol=1e-12)
    assert any(e["action"] == "punch" for e in truth.events) and truth.bursts == spar.bursts
    bad = c3d_path.with_name("bad.truth.npz")
    bad.write_bytes(b"garbage")
    with pytest.raises(SynthError, match="bad.truth.npz"):
        read_truth(bad)


@pytest.mark.slow
def test_generation_is_deterministic():
    a, b = make_spar(8.0, seed=11), make_spar(8.0, seed=11)
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.codes, b.codes)
    assert np.array_equal(a.observed, b.observed, equal_nan=True) and a.bursts == b.bursts
    c, d = make_shadow(4.0, seed=11), make_shadow(4.0, seed=12)
    assert not np.allclose(c.qpos, d.qpos)


def test_c3d_writer_edge_cases(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(5, 300, 3)) + 2.0  # > 255 points: labels continue in POINT:LABELS2
    labels = [f"P{i}" for i in range(300)]
    write_c3d(tmp_path / "many.c3d", pos, labels, 100.0)
    cap = read_capture(tmp_path / "many.c3d")
    assert cap.labels == labels and cap.rate == 100.0
    np.testing.assert_allclose(cap.positions, pos, atol=1e-6)
    with pytest.raises(C3DWriteError, match="labels"):
        write_c3d(tmp_path / "x.c3d", pos, labels[:3], 100.0)
    with pytest.raises(C3DWriteError, match="residuals"):
        write_c3d(tmp_path / "x.c3d", pos, labels, 100.0, residuals=np.full((5, 300), 0.02))
    assert not (tmp_path / "x.c3d").exists()


def test_cli_writes_takes_and_rejects_bad_settings(tmp_path, monkeypatch):
    runner = CliRunner()
    result = runner.invoke(app, ["synth", "-o", str(tmp_path / "out"), "--seconds", "6", "--shadow-seconds", "4",
                                 "--json"])
    assert result.exit_code == 0, result.output
    takes = json.loads(result.stdout)["takes"]
    assert [t["name"] for t in takes] == ["spar", "shadow"]
    for t in takes:
        assert Path(t["c3d"]).is_file() and Path(t["truth"]).is_file()
    monkeypatch.chdir(tmp_path)  # where an empty -o would write
    empty = runner.invoke(app, ["synth", "-o", "", "--seconds", "6", "--shadow-seconds", "4"])
    assert empty.exit_code == 2 and "-o: give a folder for the takes (it was empty)" in empty.stderr
    bad = runner.invoke(app, ["synth", "-o", str(tmp_path / "bad"), "--seconds", "2"])
    assert bad.exit_code == 2 and "error:" in bad.output and "--seconds" in bad.output
    assert not (tmp_path / "bad").exists()
    (tmp_path / "file").write_text("x")
    clash = runner.invoke(app, ["synth", "-o", str(tmp_path / "file"), "--seconds", "6", "--shadow-seconds", "4"])
    assert clash.exit_code == 2 and "not a folder" in clash.output
    # a folder that holds a capture of the same name: left as it is unless --force
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "spar.c3d").write_bytes(b"the user's own recording")
    kept = runner.invoke(app, ["synth", "-o", str(mine), "--seconds", "6", "--shadow-seconds", "4"])
    assert kept.exit_code == 2, kept.output
    assert f"{mine / 'spar.c3d'}: already exists; nothing written (--force replaces" in " ".join(kept.stderr.split())
    assert (mine / "spar.c3d").read_bytes() == b"the user's own recording" and len(list(mine.iterdir())) == 1
    again = runner.invoke(app, ["synth", "-o", str(tmp_path / "out"), "--seconds", "6", "--shadow-seconds", "4",
                                "--force", "--json"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["takes"] == takes  # same seed, same files


def test_the_four_files_are_written_as_one_set(tmp_path, monkeypatch):
    """A Ctrl-C (or a failure) after the first take left a new spar.c3d beside the old truth
    and shadow files, and a half-made folder that the next run refused without --force."""
    import maaip.data.synth.take as take_module
    from maaip.data.synth import synthesize

    synthesize(tmp_path, seconds=6, shadow_seconds=4)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    write_take = take_module.write_take

    def interrupted(take, folder):
        if take.name == "shadow":
            raise KeyboardInterrupt
        return write_take(take, folder)

    monkeypatch.setattr(take_module, "write_take", interrupted)
    with pytest.raises(KeyboardInterrupt):
        synthesize(tmp_path, seconds=6, shadow_seconds=4, seed=9, overwrite=True)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    monkeypatch.setattr(take_module, "write_take", write_take)
    (tmp_path / "shadow.c3d").unlink()
    (tmp_path / "shadow.c3d").mkdir()  # a folder where a file goes: refused before anything is written
    with pytest.raises(MaaipError, match="shadow.c3d: cannot write: it is a folder, not a file"):
        synthesize(tmp_path, seconds=6, shadow_seconds=4, seed=9, overwrite=True)
    assert (tmp_path / "spar.c3d").read_bytes() == before["spar.c3d"]


def _detection(c3d_path: Path, truth_path: Path) -> dict[str, float]:
    from maaip.data.ingest import sample_masks

    truth = read_truth(truth_path)
    masks = sample_masks(c3d_path)
    assert masks.labels == truth.labels
    codes = truth.codes
    missing = np.isin(codes, MISSING)
    wrong = (codes == FLY) | (codes == SWAP)
    # A corrupted sample is caught when a detector flags it or it is missing in the file (a gap).
    caught = masks.flagged | missing
    return {"corrupted": float(caught[codes > 0].mean()),
            "wrong_flagged": float(masks.flagged[wrong].mean()) if wrong.any() else 1.0,
            "clean_removed": float(masks.removed[codes == 0].mean()), "n_wrong": int(wrong.sum())}


@pytest.mark.skipif(not (SAMPLE / "spar.c3d").is_file(), reason="raw_mocap sample not generated")
def test_ingest_catches_injected_corruption_in_the_sample():
    """synth -> ingest: >= 95 % of the injected corrupted samples caught, < 5 % of clean ones removed.

    Missing samples (gaps, vanished markers) count as caught: the cleaner sees them as gaps. The
    samples with a wrong position (flying, swapped) must be flagged by a detector, also >= 95 %.
    """
    score = _detection(SAMPLE / "spar.c3d", SAMPLE / "spar.truth.npz")
    assert score["n_wrong"] > 20
    assert score["corrupted"] >= 0.95 and score["wrong_flagged"] >= 0.95
    assert score["clean_removed"] < 0.05
    shadow = _detection(SAMPLE / "shadow.c3d", SAMPLE / "shadow.truth.npz")
    assert shadow["corrupted"] >= 0.95 and shadow["clean_removed"] < 0.05


def test_ingest_catches_injected_corruption_in_a_fresh_take(spar, written):
    score = _detection(*written)
    assert score["corrupted"] >= 0.95 and score["clean_removed"] < 0.05


@pytest.mark.slow
@pytest.mark.skipif(not (SAMPLE / "spar.c3d").is_file(), reason="raw_mocap sample not generated")
def test_committed_sample_is_what_maaip_synth_writes(tmp_path):
    from maaip.data.synth import synthesize

    synthesize(tmp_path, **SAMPLE_ARGS)
    for name in ("spar", "shadow"):
        mine, committed = read_truth(tmp_path / f"{name}.truth.npz"), read_truth(SAMPLE / f"{name}.truth.npz")
        assert np.array_equal(mine.codes, committed.codes) and mine.labels == committed.labels
        np.testing.assert_allclose(mine.qpos, committed.qpos, atol=1e-5)
        a, b = read_capture(tmp_path / f"{name}.c3d"), read_capture(SAMPLE / f"{name}.c3d")
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-5, equal_nan=True)
