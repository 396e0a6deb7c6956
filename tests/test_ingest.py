"""`maaip ingest` end to end: real files, synthetic two-fighter C3D, errors, manifests, JSON."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from maaip.cli import app
from maaip.data.c3d_writer import write_c3d
from maaip.data.ingest import IngestConfig, ingest, sample_masks
from maaip.data.takes import read_takes
from test_cleaning import fighters  # the synthetic two-fighter generator of the cleaning tests
from test_readers_c3d import write_c3d as write_raw_c3d  # writes what our writer refuses (no points)

runner = CliRunner()
TAKE_KEYS = {"name", "source", "format", "actors", "rate_in", "rate_out", "frames_in", "frames_out", "clips", "removed",
             "flagged", "filled", "unmapped", "notes"}


def _synthetic_c3d(path: Path, seconds: float = 4.0, burst: bool = True) -> np.ndarray:
    capture, _ = fighters(seconds=seconds)
    positions = capture.positions.copy()
    if burst:  # A's LHandOut flies 15 cm off for 60 ms
        k = capture.labels.index("A_LHandOut")
        positions[300:312, k] += [0.0, 0.15, 0.0]
    write_c3d(path, positions, capture.labels, 200.0)
    return positions


def test_cli_json_on_a_synthetic_two_fighter_capture(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "spar.c3d")
    out = tmp_path / "takes.h5"
    result = runner.invoke(app, ["ingest", str(tmp_path / "spar.c3d"), "-o", str(out), "--json", "--max-gap-ms", "80"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)  # exactly one JSON object on stdout
    assert set(report) == {"takes", "errors", "skipped"} and report["errors"] == report["skipped"] == []
    (take,) = report["takes"]
    assert set(take) == TAKE_KEYS
    assert take["actors"] == ["A", "B"] and take["format"] == "c3d" and take["unmapped"] == []
    assert take["rate_in"] == 200.0 and take["rate_out"] == 30.0
    assert take["frames_in"] == 800 and take["clips"] == 1 and take["frames_out"] == 120
    (stored,) = read_takes(out)
    assert stored.kind == "markers" and stored.markerset == "qualisys_animation"
    clip = stored.actors["A"].clips[0]
    assert clip.positions.shape == (120, 44, 3) and clip.rate == 30.0 and clip.t0 == 0.0
    assert stored.report["flagged_samples"]["speed"] >= 12
    # What the flying-marker rules did reaches the user (the table read "none": no frame was removed).
    assert take["flagged"] == stored.report["flagged_samples"] and take["filled"] == stored.report["filled_samples"]
    table = runner.invoke(app, ["ingest", str(tmp_path / "spar.c3d"), "-o", str(out), "--max-gap-ms", "80"],
                          env={"COLUMNS": "200"})
    assert f"speed {take['flagged']['speed']}" in table.stdout
    assert stored.report["thresholds"]["max_gap_s"] == pytest.approx(0.08)
    with h5py.File(out) as h5:
        assert json.loads(h5.attrs["settings"])["cleaning"]["max_gap_s"] == pytest.approx(0.08)
    # Synchronous clips for both actors.
    assert [c.n_frames for c in stored.actors["B"].clips] == [120]


def test_table_output_and_options(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "spar.c3d", burst=False)
    out = tmp_path / "t.h5"
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out), "--rate", "25", "--markerset", "qualisys_animation"])
    assert result.exit_code == 0, result.output
    assert "spar" in result.stdout and "wrote 1 take to" in result.stdout
    assert read_takes(out)[0].rate_out == 25.0
    assert "note: clips at 25 Hz: maaip train and report imitation need 30 Hz ones" in " ".join(result.stderr.split())
    bad = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(tmp_path / "x.h5"), "--markerset", "nope"])
    assert bad.exit_code == 2 and "nope" in bad.stderr and not (tmp_path / "x.h5").exists()


def test_a_capture_slower_than_the_output_rate_is_named_as_interpolated(tmp_path: Path) -> None:
    capture, _ = fighters(seconds=4.0)
    write_c3d(tmp_path / "slow.c3d", capture.positions[::10], capture.labels, 20.0)
    result = runner.invoke(app, ["ingest", str(tmp_path / "slow.c3d"), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    stderr = " ".join(result.stderr.split())
    assert "was captured at 20 Hz, below 30 Hz: its clips are interpolated up" in stderr
    # --json and the takes file say it too (only the table's notes did).
    as_json = runner.invoke(app, ["ingest", str(tmp_path / "slow.c3d"), "-o", str(tmp_path / "t.h5"), "--json"])
    (take,) = json.loads(as_json.stdout)["takes"]
    assert any("interpolated up" in note for note in take["notes"])
    assert any("interpolated up" in note for note in read_takes(tmp_path / "t.h5")[0].report["notes"])
    assert "maaip train" not in stderr  # 30 Hz out: nothing to say about the rate for training
    fast = runner.invoke(app, ["ingest", str(tmp_path / "slow.c3d"), "-o", str(tmp_path / "t2.h5"), "--rate", "20"])
    assert fast.exit_code == 0 and "interpolated" not in fast.stderr


def test_unreadable_file_is_skipped_and_exit_2_after_writing_the_others(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "good.c3d", burst=False)
    (tmp_path / "garbage.c3d").write_bytes(b"\x00not a c3d file at all" * 40)
    out = tmp_path / "takes.h5"
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out), "--json"])
    assert result.exit_code == 2
    report = json.loads(result.stdout)
    assert [t["name"] for t in report["takes"]] == ["good"]
    assert len(report["errors"]) == 1 and report["errors"][0]["source"].endswith("garbage.c3d")
    assert "garbage.c3d" in report["errors"][0]["error"]
    assert "garbage.c3d" in result.stderr and "Traceback" not in result.stderr
    assert out.exists() and [t.name for t in read_takes(out)] == ["good"]


def test_nothing_readable_writes_nothing(tmp_path: Path) -> None:
    (tmp_path / "empty.c3d").write_bytes(b"")
    (tmp_path / "junk.tsv").write_text("this is\tnot\na qtm file\n")
    out = tmp_path / "takes.h5"
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out)])
    assert result.exit_code == 2
    assert "empty.c3d" in result.stderr and "junk.tsv" in result.stderr
    assert not out.exists() and not list(tmp_path.glob(".takes.h5*"))
    missing = runner.invoke(app, ["ingest", str(tmp_path / "nowhere"), "-o", str(out)])
    assert missing.exit_code == 2 and "nowhere" in missing.stderr
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no capture here")
    empty = runner.invoke(app, ["ingest", str(tmp_path / "empty"), "-o", str(out)])
    assert empty.exit_code == 2, empty.output  # it used to exit 0 saying nothing
    assert "empty: no capture file (.c3d, .tsv, .bvh) in it; nothing written" in " ".join(empty.stderr.split())
    assert not out.exists()


def test_bad_options_and_bracketed_paths(tmp_path: Path) -> None:
    """A negative --max-gap-ms is refused; a folder named with [brackets] is printed as it is
    (rich would read '[ird]' as markup and drop it)."""
    folder = tmp_path / "we[ird]"
    folder.mkdir()
    _synthetic_c3d(folder / "spar.c3d", burst=False)
    out = folder / "t.h5"
    for args, message in ((["--max-gap-ms", "-1"], "the longest gap to fill must be a finite 0 ms or more, got -1 ms"),
                          (["--max-gap-ms", "nan"], "got nan ms"),  # nan passed the check, then crashed
                          (["--rate", "nan"], "output rate must be positive, got nan")):
        bad = runner.invoke(app, ["ingest", str(folder), "-o", str(out), *args])
        assert bad.exit_code == 2 and message in " ".join(bad.stderr.split()), bad.output
        assert "Traceback" not in bad.output
    assert not out.exists()
    result = runner.invoke(app, ["ingest", str(folder), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote 1 take to {out}" in " ".join(result.stdout.split())


def test_sample_masks_score_a_known_corruption(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "spar.c3d")
    masks = sample_masks(tmp_path / "spar.c3d")
    k = masks.labels.index("A_LHandOut")
    assert masks.flagged[300:312, k].all()
    assert masks.flagged.sum() <= 12 + 4  # the burst plus its margin
    assert masks.removed[300:312, k].all() and masks.keep.all()
    assert masks.actor_columns["A"][0] == masks.labels.index("A_HeadL")


@pytest.mark.shared
def test_real_files_ingest_or_fail_cleanly(shared_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "takes.h5"
    result = ingest([shared_data / "c3d", shared_data / "tsv"], out)
    errors = {Path(e["source"]).name for e in result.errors}
    files = sorted(p for p in [*(shared_data / "c3d").rglob("*"), *(shared_data / "tsv").rglob("*")]
                   if p.suffix.lower() in (".c3d", ".tsv"))
    assert errors == {p.name for p in files if p.parent.name == "bad"}
    assert all("bad_parameter_section.c3d" in e["error"] for e in result.errors)
    assert len(result.takes) == len(files) - len(errors)
    takes = {t.name: t for t in read_takes(out)}
    tennis = takes["two_actors-kinematics_tennis_serve_2players"]
    assert list(tennis.actors) == ["Derrick", "Viktor"] and tennis.markerset == "plug_in_gait"
    assert all(len(a.labels) == 39 for a in tennis.actors.values())
    assert tennis.rate_in == 50.0 and sum(c.n_frames for c in tennis.actors["Derrick"].clips) > 250
    assert takes["vicon-Vicon"].report["split"]["objects"] == ["boite"]
    tsv = takes["qtm_animation_markerset_44"]
    assert tsv.markerset == "qualisys_animation" and len(tsv.actors["actor"].labels) == 44
    # The 44-marker export is only 0.25 s long: ingested, but no clip reaches 1 s.
    assert tsv.report["removed"]["short_clip"] + tsv.report["removed"]["long_gap"] == 50


@pytest.mark.shared
def test_a_capture_too_short_for_a_clip_is_named(shared_data: Path, tmp_path: Path) -> None:
    """The 3-frame QTM export is read and written, but the command says it kept nothing to fit."""
    small = shared_data / "tsv" / "qtm_small_3markers.tsv"
    result = runner.invoke(app, ["ingest", str(small), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    assert "qtm_small_3markers" in result.stderr and "kept no clip of its 3 frames" in result.stderr


@pytest.mark.shared
def test_what_a_reader_notices_in_a_file_reaches_the_user(shared_data: Path, tmp_path: Path) -> None:
    """A header that overstates the frames, a C3D cut short, labels joined: the readers noted
    them, and ingest dropped the notes (nothing on the terminal, nothing in --json)."""
    files = [shared_data / "tsv" / "qtm_animation_markerset_44.tsv", shared_data / "c3d" / "other" / "Optotrak.c3d",
             shared_data / "c3d" / "qualisys" / "duplicate_labels.c3d"]
    result = runner.invoke(app, ["ingest", *map(str, files), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    stderr = " ".join(result.stderr.split())
    assert "note: qtm_animation_markerset_44 (" in stderr
    assert "qtm_animation_markerset_44.tsv): NO_OF_FRAMES says 15756, the file has 50 data rows" in stderr
    assert "Optotrak.c3d): file holds 29 of 1149 declared frames" in stderr
    assert "duplicate_labels.c3d): 12 labels given to several trajectory parts: each joined" in stderr
    result = runner.invoke(app, ["ingest", str(files[1]), "-o", str(tmp_path / "t.h5"), "--json"])
    (take,) = json.loads(result.stdout)["takes"]
    assert take["notes"][0] == "file holds 29 of 1149 declared frames"  # then what became of its 29 frames
    assert take["notes"][1] == "kept no clip of its 29 frames; retarget has nothing to fit in it"
    (written,) = read_takes(tmp_path / "t.h5")
    assert written.report["notes"] == take["notes"]


@pytest.mark.shared
def test_a_marker_set_the_user_forces_may_place_a_few_of_many_labels(shared_data: Path, tmp_path: Path) -> None:
    """Vicon's shoulder study labels 43 markers on Daphnee; a set of the user's that places 9 of
    them was refused ("no group of labels matches"), since detection wants half the labels in
    the set. Forced, the set takes its 9 and ingest names the 34 it leaves out."""
    markers = [("ASISr", "pelvis"), ("ASISl", "pelvis"), ("PSISr", "pelvis"), ("PSISl", "pelvis"),
               ("STER", "torso"), ("T1", "torso"), ("T10", "torso"), ("EPICl", "right_lower_arm"),
               ("WRIST", "right_hand")]
    toml = 'name = "shoulder_study"\n' + "".join(
        f'[[marker]]\nname = "{name}"\nbody = "{body}"\noffset = [0.0, 0.0, 0.0]\n' for name, body in markers)
    (tmp_path / "shoulder.toml").write_text(toml)
    result = runner.invoke(app, ["ingest", str(shared_data / "c3d" / "vicon" / "Vicon.c3d"), "--markerset",
                                 str(tmp_path / "shoulder.toml"), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    assert ("34 labels of Daphnee are not in marker set shoulder_study and are left out (Daphnee:STERr,"
            in " ".join(result.stderr.split()))
    (take,) = read_takes(tmp_path / "t.h5")
    actor = take.actors["Daphnee"]
    assert actor.markerset == "shoulder_study" and actor.labels == [name for name, _ in markers]
    assert take.report["split"]["objects"] == ["boite"]


@pytest.mark.shared
def test_bvh_pair_from_a_manifest_is_one_two_actor_take(shared_data: Path, tmp_path: Path) -> None:
    pair = shared_data / "bvh" / "cmu_pair_18_01_19_01"
    for name in ("18_01.bvh", "19_01.bvh"):
        shutil.copy(pair / name, tmp_path / name)  # a temporary folder, not the repository
    (tmp_path / "captures.toml").write_text(
        'version = 1\n[[take]]\nname = "handshake"\nfiles = ["18_01.bvh", "19_01.bvh"]\n'
        'actors = ["A", "B"]\nrate = 30.0\ntime_range = [0.1, inf]\n')
    out = tmp_path / "takes.h5"
    result = ingest([tmp_path], out, IngestConfig(rate_out=15.0))
    assert result.errors == [] and [t.name for t in result.takes] == ["handshake"]
    (take,) = read_takes(out)
    assert take.kind == "joints" and take.format == "bvh" and list(take.actors) == ["A", "B"]
    assert take.report["removed"]["time_range"] == 3
    a = take.actors["A"]
    assert a.parents is not None and a.parents[0] == -1 and len(a.labels) == 38
    clip = a.clips[0]
    assert clip.orientations.shape == (*clip.positions.shape[:2], 4) and clip.rate == 15.0
    assert np.allclose(np.linalg.norm(clip.orientations, axis=2), 1.0, atol=1e-4)
    assert clip.t0 == pytest.approx(0.1, abs=1 / 30)
    assert [c.n_frames for c in take.actors["B"].clips] == [c.n_frames for c in a.clips]


@pytest.mark.shared
def test_a_converters_t_pose_in_front_of_a_bvh_motion_is_left_out(shared_data: Path, tmp_path: Path) -> None:
    """The cgspeed conversions of CMU 18_01 / 19_01 start with a T-pose (a hand 1.1 m from where
    the motion's first frame holds it). It went into the clip, and the anti-alias filter smeared
    it over the first output frames (the fit's worst error there, 53 mm, was twice the rest's).
    The other conversion of 18_01 (cmu_18_01.bvh, no T-pose) loses nothing."""
    pair = shared_data / "bvh" / "cmu_pair_18_01_19_01"
    (tmp_path / "captures.toml").write_text(
        f'version = 1\n[[take]]\nname = "handshake"\nfiles = ["{pair / "18_01.bvh"}", "{pair / "19_01.bvh"}"]\n'
        'actors = ["A", "B"]\nrate = 30.0\n')
    result = runner.invoke(app, ["ingest", str(tmp_path / "captures.toml"), str(shared_data / "bvh" / "cmu_18_01.bvh"),
                                 "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    assert ("frame 1 of the motion is a reference pose (a joint jumps 1.12 m out of it in one frame"
            in " ".join(result.stderr.split()))
    takes = {take.name: take for take in read_takes(tmp_path / "t.h5")}
    handshake, other = takes["handshake"], takes["cmu_18_01"]
    assert handshake.report["removed"]["reference_pose"] == 1 and "reference_pose" not in other.report["removed"]
    clip = handshake.actors["A"].clips[0]
    assert clip.n_frames == 303 and clip.t0 == pytest.approx(1 / 30)
    # The same motion as the other conversion, frame for frame (it lacks the T-pose).
    np.testing.assert_allclose(clip.positions[:, 0], other.actors["actor"].clips[0].positions[:, 0], atol=2e-3)


QTM_6D = ("NO_OF_FRAMES\t2\nNO_OF_CAMERAS\t8\nNO_OF_BODIES\t1\nFREQUENCY\t100\nNO_OF_ANALOG\t0\n"
          "DESCRIPTION\t--\nDATA_INCLUDED\t6D\nBODY_NAMES\tglove\nFrame\tTime\tX\tY\tZ\tRoll\tPitch\tYaw\tResidual\n"
          "1\t0.000\t1\t2\t3\t0\t0\t0\t0.5\n2\t0.010\t1\t2\t3\t0\t0\t0\t0.5\n")
QTM_ANALOG = ("TOTAL_NO_OF_SAMPLES\t2\nNO_OF_CHANNELS\t2\nFREQUENCY\t1000\nCHANNEL_NAMES\tEMG1\tEMG2\n"
              "SAMPLE\tTIME\tEMG1\tEMG2\n1\t0.000\t0.1\t0.2\n2\t0.001\t0.1\t0.2\n")


def test_qtms_other_tsv_exports_in_a_folder_are_skipped(tmp_path: Path) -> None:
    """QTM writes take_6d.tsv (rigid bodies) and take_a.tsv (analog) beside take.tsv, and a lab's
    folder may hold a force-plate C3D without points: ingesting the folder made each an error
    and the run exit 2. Met in a folder, they are skipped with a note;
    named on the command line, one is still an error; a folder of nothing else writes nothing."""
    (tmp_path / "take.tsv").write_text("NO_OF_FRAMES\t3\nNO_OF_MARKERS\t1\nFREQUENCY\t100\nMARKER_NAMES\tA\n"
                                        "1\t2\t3\n1\t2\t3\n1\t2\t3\n")
    (tmp_path / "take_6d.tsv").write_text(QTM_6D)
    (tmp_path / "take_a.tsv").write_text(QTM_ANALOG)
    write_raw_c3d(tmp_path / "plates.c3d", np.zeros((5, 0, 3)))  # no points: an analog-only C3D
    out = tmp_path / "out" / "t.h5"
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    stderr = " ".join(result.stderr.split())
    assert "take_6d.tsv: a QTM 6DOF rigid-body export, not 3D marker trajectories" in stderr and "error" not in stderr
    assert "take_a.tsv: a QTM analog export, not 3D marker trajectories" in stderr
    assert "plates.c3d: C3D holds no 3D points" in stderr
    assert [t.name for t in read_takes(out)] == ["take"]
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(out), "--json"])
    assert [s["source"] for s in json.loads(result.stdout)["skipped"]] == [
        (tmp_path / name).as_posix() for name in ("plates.c3d", "take_6d.tsv", "take_a.tsv")]
    result = runner.invoke(app, ["ingest", str(tmp_path / "take_6d.tsv"), "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 2 and "error: " in result.stderr and "6DOF rigid-body export" in result.stderr
    (tmp_path / "take.tsv").unlink()
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 2, result.output
    assert "no file there holds marker or joint trajectories; nothing written" in " ".join(result.stderr.split())
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.shared
def test_a_file_without_a_usable_rate_says_how_to_give_it(shared_data: Path, tmp_path: Path) -> None:
    """'Frame Time: 0' said "pass rate=" (the reader's Python argument); the user's way is a
    manifest beside the file, and with the one the message shows, the file ingests."""
    text = (shared_data / "bvh" / "cmu_18_01.bvh").read_text()
    (tmp_path / "walk.bvh").write_text("\n".join("Frame Time: 0" if line.startswith("Frame Time:") else line
                                                for line in text.splitlines()) + "\n")
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 2
    message = " ".join(result.stderr.split())
    assert "walk.bvh: Frame Time is 0.0; give its rate in a captures.toml beside it ([defaults] rate = 30.0;" in message
    (tmp_path / "captures.toml").write_text("version = 1\n[defaults]\nrate = 30.0\n")
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 0, result.output
    (take,) = read_takes(tmp_path / "t.h5")
    assert take.rate_in == 30.0 and take.actors["actor"].clips[0].n_frames == 303


def test_manifest_names_and_selects_marker_actors(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "spar.c3d", burst=False)
    (tmp_path / "captures.toml").write_text(
        'version = 1\n[[take]]\nname = "bout"\nfiles = ["spar.c3d"]\nactors = { blue = "B_", red = "A_" }\n'
        'markerset = "qualisys_animation"\ntime_range = [1.0, 3.5]\n')
    out = tmp_path / "takes.h5"
    result = ingest([tmp_path], out)
    assert result.errors == [] and [t.name for t in result.takes] == ["bout"]
    (take,) = read_takes(out)
    assert list(take.actors) == ["blue", "red"]
    assert take.report["removed"]["time_range"] == 800 - 501  # frames 200..700 kept (1.0 s to 3.5 s)
    assert take.actors["red"].clips[0].t0 == pytest.approx(1.0)
    assert take.actors["red"].clips[0].n_frames == 76  # 2.5 s at 30 Hz, both ends included


def _markerset_toml(document: dict) -> str:
    lines = [f"name = {json.dumps(document['name'])}", f"description = {json.dumps(document['description'])}"]
    for m in document["marker"]:
        lines += ["[[marker]]", f"name = {json.dumps(m['name'])}", f"body = {json.dumps(m['body'])}",
                  f"segment = {json.dumps(m['segment'])}", f"offset = {json.dumps(m['offset'])}",
                  f"optional = {str(m['optional']).lower()}"]
    return "\n".join(lines) + "\n"


def test_a_users_marker_set_travels_in_the_takes_file(tmp_path: Path) -> None:
    """`ingest --markerset lab.toml` stored the set's name only: retarget then looked for a
    built-in of that name and failed every take ("lab_set: not a built-in marker set"), and a
    user's edit of a built-in set kept its name and silently got the built-in offsets."""
    from maaip.data.markersets import load_markerset
    from maaip.data.retarget import RetargetSettings
    from maaip.data.retarget.pipeline import actor_targets

    _synthetic_c3d(tmp_path / "spar.c3d", burst=False, seconds=2.0)
    builtin = load_markerset("qualisys_animation").to_document()
    renamed = dict(builtin, name="lab_set")
    edited = dict(builtin, marker=[dict(m, offset=[v + 0.01 for v in m["offset"]]) for m in builtin["marker"]])
    for document in (renamed, edited):
        toml = tmp_path / "sets" / "lab.toml"
        toml.parent.mkdir(exist_ok=True)
        toml.write_text(_markerset_toml(document))
        out = tmp_path / "takes.h5"
        result = runner.invoke(app, ["ingest", str(tmp_path / "spar.c3d"), "-o", str(out), "--markerset", str(toml)])
        assert result.exit_code == 0, result.output
        toml.unlink()  # retarget needs the takes file only
        (take,) = read_takes(out)
        assert take.actors["A"].definition.to_document() == document
        targets = actor_targets(take, "A", take.actors["A"], RetargetSettings())
        offsets = {m["name"]: m["offset"] for m in document["marker"]}
        np.testing.assert_allclose(targets.local, [offsets[n] for n in targets.names])
        result = runner.invoke(app, ["retarget", str(out), "--single", str(tmp_path / "ds.h5"),
                                     "--interaction", str(tmp_path / "duo.h5"), "--json"])
        assert result.exit_code == 0, result.output
        assert json.loads(result.stdout)["interaction"]["clips"] == 1


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed Ctrl-C
def test_a_stop_signal_during_a_write_never_renames_it_into_place(tmp_path: Path) -> None:
    """Ctrl-C often lands while h5py runs a weakref callback, where Python swallows the
    KeyboardInterrupt ("Exception ignored in ..."): ingest went on, replaced the user's takes
    file and exited 0. And `kill` (SIGTERM) ended the process on the spot, leaving the
    temporary file beside the output."""
    import signal
    import subprocess
    import sys
    import weakref

    from maaip.data.takes import atomic_path

    target = tmp_path / "takes.h5"
    target.write_text("the user's file")

    class Anything:
        pass

    thing = Anything()

    def callback(ref: object) -> None:  # the signal's handler runs here, and its exception is dropped
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(10_000))

    ref = weakref.ref(thing, callback)
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("half a new file")
            del thing
    assert ref() is None and target.read_text() == "the user's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["takes.h5"]

    script = ("import sys, time\nfrom maaip.data.takes import atomic_path\n"
              f"with atomic_path({str(target)!r}) as tmp:\n"
              "    tmp.write_text('half a new file'); print('writing', flush=True)\n"
              # short sleeps: a signal that lands on a worker thread (numpy's) does not end the main's sleep
              "    for _ in range(1200): time.sleep(0.05)\n")
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "writing"
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=30) == 128 + signal.SIGTERM
    assert target.read_text() == "the user's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["takes.h5"]


def test_one_bad_file_is_one_error_line(tmp_path: Path) -> None:
    """A single unreadable capture printed its error and then "no input could be read; nothing
    written": two lines for one problem. With several inputs the summary line stays."""
    (tmp_path / "a.c3d").write_bytes(b"junk")
    result = runner.invoke(app, ["ingest", str(tmp_path / "a.c3d"), "-o", str(tmp_path / "t.h5")])
    assert result.exit_code == 2 and result.stderr.splitlines() == [
        f"error: {tmp_path / 'a.c3d'}: not a C3D file: 4 bytes, shorter than the 512-byte header"]
    (tmp_path / "b.c3d").write_bytes(b"junk")
    result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(tmp_path / "t.h5")])
    lines = result.stderr.splitlines()
    assert result.exit_code == 2 and len(lines) == 3 and lines[-1] == "error: no input could be read; nothing written"
    assert not (tmp_path / "t.h5").exists()


def test_unwritable_output_is_a_clean_error(tmp_path: Path) -> None:
    _synthetic_c3d(tmp_path / "spar.c3d", burst=False)
    (tmp_path / "out.h5").mkdir()  # a folder where the takes file goes
    result = runner.invoke(app, ["ingest", str(tmp_path / "spar.c3d"), "-o", str(tmp_path / "out.h5")])
    assert result.exit_code == 2 and "cannot write" in result.stderr and "Traceback" not in result.stderr
    assert list((tmp_path / "out.h5").iterdir()) == []


def test_an_output_that_is_an_input_is_refused(tmp_path: Path) -> None:
    """`-o spar.c3d` used to replace the capture with the takes file."""
    capture = tmp_path / "spar.c3d"
    _synthetic_c3d(capture, burst=False)
    before = capture.read_bytes()
    for output in (capture, tmp_path / "." / "spar.c3d"):
        result = runner.invoke(app, ["ingest", str(tmp_path), "-o", str(output)])
        assert result.exit_code == 2, result.output
        assert f"{output}: is also an input of this command; nothing written" in " ".join(result.stderr.split())
    assert capture.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["spar.c3d"]
    named_like_a_capture = runner.invoke(app, ["ingest", str(capture), "-o", str(tmp_path / "takes.c3d")])
    assert named_like_a_capture.exit_code == 2
    assert ("takes.c3d: the takes file is HDF5; name it *.h5 (nothing written)"
            in " ".join(named_like_a_capture.stderr.split()))
    assert not (tmp_path / "takes.c3d").exists()
    # Any other name used to be taken: `-o RUN/checkpoints/last.pt` replaced a checkpoint.
    checkpoint = tmp_path / "last.pt"
    checkpoint.write_bytes(b"hours of training")
    result = runner.invoke(app, ["ingest", str(capture), "-o", str(checkpoint)])
    assert result.exit_code == 2 and "last.pt: the takes file is HDF5; name it *.h5" in " ".join(result.stderr.split())
    assert checkpoint.read_bytes() == b"hours of training"
    assert runner.invoke(app, ["ingest", str(capture), "-o", str(tmp_path / "takes.HDF5")]).exit_code == 0


@pytest.mark.shared
def test_a_markerset_given_for_bvh_only_is_named_as_unused(shared_data: Path, tmp_path: Path) -> None:
    bvh = shared_data / "bvh" / "cmu_18_01.bvh"
    result = runner.invoke(app, ["ingest", str(bvh), "-o", str(tmp_path / "t.h5"), "--markerset", "plug_in_gait"])
    assert result.exit_code == 0, result.output
    assert "note: --markerset plug_in_gait was not used: BVH takes hold joints" in " ".join(result.stderr.split())
    plain = runner.invoke(app, ["ingest", str(bvh), "-o", str(tmp_path / "t2.h5")])
    assert plain.exit_code == 0 and "--markerset" not in plain.stderr
