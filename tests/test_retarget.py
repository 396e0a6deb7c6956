"""Retargeting: known joint angles from synthetic markers, real captures, BVH bone directions,
two-actor interpenetration, the takes -> datasets command."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from maaip.data.fk import body_points, forward_kinematics_qpos
from maaip.data.markersets import MarkerDef, load_markerset
from maaip.data.retarget import RetargetError, RetargetSettings, retarget_take, retarget_takes
from maaip.data.retarget.contact import penetration
from maaip.data.retarget.pipeline import actor_targets, bone_direction_errors, target_tree
from maaip.data.retarget.solve import Pose, Targets, kabsch, point_errors
from maaip.data.takes import ActorTake, Clip, Take, write_takes
from maaip.sim.humanoid import BODY_NAMES, joint_ranges

RATE = 30.0


# synthetic ground truth ----------------------------------------------------------------------
def sway_motion(n: int, seed: int = 0, x: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """(n, 35) smooth motion: every hinge swings inside its range, the root walks and turns."""
    rng = np.random.default_rng(seed)
    lo, hi = joint_ranges().T
    t = np.arange(n) / RATE
    mid = lo + (hi - lo) * rng.uniform(0.35, 0.65, 28)
    amp = (hi - lo) * rng.uniform(0.05, 0.2, 28)
    q = np.clip(mid + amp * np.sin(2 * np.pi * rng.uniform(0.3, 1.2, 28) * t[:, None] + rng.uniform(0, 6, 28)), lo, hi)
    q[:, [0, 2, 3, 5]] *= 0.5  # keep the spine and neck near upright
    qpos = np.zeros((n, 35))
    qpos[:, 7:] = q
    heading = yaw + 0.4 * t
    qpos[:, 0], qpos[:, 1], qpos[:, 2] = x + 0.2 * np.sin(t), 0.1 * t, 1.2
    qpos[:, 3], qpos[:, 6] = np.cos(heading / 2), np.sin(heading / 2)
    return qpos


def markers_of(qpos: np.ndarray, markerset: str = "qualisys_animation") -> tuple[list[str], np.ndarray]:
    """Labels and (T, M, 3) marker positions at the set's nominal offsets (FK)."""
    ms = load_markerset(markerset)
    body = torch.as_tensor([BODY_NAMES.index(m.body) for m in ms.markers])
    local = torch.as_tensor(np.array([m.offset for m in ms.markers]))
    return ms.names(), body_points(forward_kinematics_qpos(qpos), body, local).numpy()


def marker_take(name: str, actors: dict[str, np.ndarray], markerset: str = "qualisys_animation") -> Take:
    out = {}
    for actor, pos in actors.items():
        labels = load_markerset(markerset).names()
        out[actor] = ActorTake([f"{actor}_{n}" for n in labels], markerset, [Clip(pos.astype(np.float32), 0.0, RATE)])
    return Take(name, [f"{name}.c3d"], ["0" * 64], "c3d", "markers", RATE, RATE, markerset, out)


def drop_feet_to_floor(qpos: np.ndarray) -> np.ndarray:
    """Shift the motion vertically so the soles rest on z = 0: the floor is the level the
    lowest sole corner reaches in the lowest quarter of frames (these motions never stand flat,
    so "the floor" is defined as the calibration defines it)."""
    from maaip.data.retarget.calibrate import POSE_FLOOR_PERCENTILE
    from maaip.data.retarget.solve import foot_corners

    body, local = foot_corners()
    z = body_points(forward_kinematics_qpos(qpos), body, local)[..., 2].numpy()
    out = qpos.copy()
    out[:, 2] -= np.percentile(z.min(1), POSE_FLOOR_PERCENTILE)
    return out


def hinge_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs(a[:, 7:] - b[:, 7:]))


# tests: solver -------------------------------------------------------------------------------
def test_kabsch_recovers_a_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    local = rng.normal(0, 0.1, (5, 3))
    from scipy.spatial.transform import Rotation

    rot = Rotation.random(4, random_state=1).as_matrix()
    t = rng.normal(0, 1, (4, 3))
    world = np.einsum("tij,kj->tki", rot, local) + t[:, None]
    weight = np.ones((4, 5))
    weight[2, :2] = 0.0
    world[2, :2] = np.nan
    r_fit, t_fit, ok = kabsch(local, world, weight)
    assert ok.all()
    np.testing.assert_allclose(r_fit, rot, atol=1e-9)
    np.testing.assert_allclose(t_fit, t, atol=1e-9)


@pytest.mark.slow
def test_recovers_known_joint_angles_from_clean_markers() -> None:
    truth = drop_feet_to_floor(sway_motion(90, seed=3))
    _, pos = markers_of(truth)
    result = retarget_take(marker_take("sway", {"A": pos}))
    assert abs(result.scale - 1.0) < 0.02
    assert abs(result.floor) < 0.01
    fit = result.actors["A"][0]
    err = hinge_error_deg(fit.qpos, truth)
    assert err.mean() <= 5.0, err.mean(0)
    assert fit.errors["marker_rmse_mm"] <= 10.0
    assert np.linalg.norm(fit.qpos[:, :3] - truth[:, :3], axis=1).mean() < 0.02
    assert fit.errors["foot_penetration_mm"] < 10.0


def test_missing_markers_have_no_weight_and_noise_stays_bounded() -> None:
    truth = drop_feet_to_floor(sway_motion(60, seed=5))
    _, pos = markers_of(truth)
    rng = np.random.default_rng(0)
    noisy = pos + rng.normal(0, 0.003, pos.shape)
    gaps = rng.random(pos.shape[:2]) < 0.1
    noisy[gaps] = np.nan
    settings = RetargetSettings(keyframe_step=3)
    fit = retarget_take(marker_take("noisy", {"A": noisy}), settings).actors["A"][0]
    assert np.isfinite(fit.qpos).all()
    assert fit.errors["marker_rmse_mm"] <= 20.0
    # against the clean truth markers, not only the noisy targets
    clean = Targets.make(fit.targets.body.numpy(), fit.targets.local.numpy(), pos)
    rmse = 1000 * np.sqrt(np.nanmean(point_errors(Pose.from_qpos(fit.qpos), clean).numpy() ** 2))
    assert rmse <= 20.0
    assert hinge_error_deg(fit.qpos, truth).mean() <= 6.0


def test_unknown_markers_and_empty_actors_are_clear_errors() -> None:
    take = marker_take("bad", {"A": np.full((5, 50, 3), np.nan)})
    with pytest.raises(RetargetError, match="bad"):
        retarget_take(take)
    other = marker_take("odd", {"A": np.zeros((5, 50, 3))})
    other.actors["A"].labels = [f"X{i}" for i in range(50)]
    with pytest.raises(RetargetError, match="only 0 labels"):
        retarget_take(other)


def without_markers(take: Take, keep: Callable[[MarkerDef], bool]) -> Take:
    """The take with only the actor's markers that ``keep`` accepts."""
    ms = {m.name: m for m in load_markerset(take.markerset).markers}
    actor = take.actors["A"]
    cols = [i for i, label in enumerate(actor.labels) if keep(ms[label.split("_", 1)[1]])]
    actor.labels = [actor.labels[i] for i in cols]
    actor.clips = [Clip(c.positions[:, cols], c.t0, c.rate) for c in actor.clips]
    return take


def test_targets_the_fit_cannot_place_are_clear_errors() -> None:
    """An upper-body capture (no leg markers) and a pelvis with two markers are refused before
    any fit, naming what is missing, instead of a solver error or limp legs."""
    names, pos = markers_of(sway_motion(5))
    upper = without_markers(marker_take("upper", {"A": pos}), lambda m: not m.body.endswith(("thigh", "shin", "foot")))
    with pytest.raises(RetargetError, match=r"take 'upper', actor 'A': no markers on the right and left legs "
                                            r"\(qualisys_animation puts .*\); the fit needs each leg tracked"):
        retarget_take(upper)
    pelvis = [m.name for m in load_markerset("qualisys_animation").markers if m.body == "pelvis"]
    assert len(pelvis) > 2
    two = without_markers(marker_take("two", {"A": pos}), lambda m: m.body != "pelvis" or m.name in pelvis[:2])
    with pytest.raises(RetargetError, match=rf"only 2 of its markers are rigid with the pelvis \({pelvis[0]}, "
                                            rf"{pelvis[1]}\); the root fit needs 3 \(qualisys_animation puts "
                                            rf"{', '.join(pelvis[2:])} there\)"):
        retarget_take(two)


def test_a_take_that_cannot_be_fitted_is_skipped_and_the_others_written(tmp_path: Path) -> None:
    """As ingest skips a bad file: the upper-body take is named on stderr, the good one is
    written (its dataset lists only it as a source), exit 2."""
    from typer.testing import CliRunner

    from maaip.cli import app
    from maaip.data.datasets import read_single

    _, pos = markers_of(sway_motion(6))
    good = marker_take("good", {"A": pos})
    upper = without_markers(marker_take("upper", {"A": pos}), lambda m: not m.body.endswith(("thigh", "shin", "foot")))
    path, ds, duo = tmp_path / "takes.h5", tmp_path / "ds.h5", tmp_path / "duo.h5"
    write_takes(path, [upper, good])
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(ds), "--interaction", str(duo)])
    assert res.exit_code == 2, res.output
    assert "takes.h5: take 'upper', actor 'A': no markers on the right and left legs" in " ".join(res.stderr.split())
    assert "wrote 1 clip, 5 transitions to" in res.stdout
    single = read_single(ds)
    assert [c.take for c in single.clips] == ["good"] and [s["take"] for s in single.attrs["sources"]] == ["good"]
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(ds), "--interaction", str(duo), "--json"])
    assert res.exit_code == 2
    (error,) = json.loads(res.stdout)["errors"]
    assert error["take"] == "upper" and "no markers on the right and left legs" in error["error"]


def test_the_fit_table_names_every_take_whole_on_an_80_column_terminal(tmp_path: Path) -> None:
    """Take names of one session often differ only at the end: the table folds them instead of
    cutting them to the same 'session_2026_12_…' (as it did at 80 columns)."""
    from typer.testing import CliRunner

    from maaip.cli import app

    _, pos = markers_of(sway_motion(6))
    names = ["session_2026_12_04_shadow_boxing_take_a", "session_2026_12_04_shadow_boxing_take_b"]
    path = tmp_path / "takes.h5"
    write_takes(path, [marker_take(name, {"A": pos}) for name in names])
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(tmp_path / "ds.h5"),
                                   "--interaction", str(tmp_path / "duo.h5")], env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    assert "…" not in res.stdout
    rows = [line.split() for line in res.stdout.splitlines() if line.split()[:1] and line.split()[0].startswith("session")]
    assert len(rows) == 2  # one row each; the rest of each name folds onto the next lines
    folded = "".join(word for line in res.stdout.splitlines() for word in line.split()[:1])
    assert all(name in folded for name in names)


def test_an_unwritable_dataset_path_is_refused_before_fitting(tmp_path: Path) -> None:
    """``--interaction`` naming a folder (or a path under a file) is refused before anything is
    fitted or written: the user's ds.h5 was replaced first and the command failed after."""
    from typer.testing import CliRunner

    from maaip.cli import app

    _, pos = markers_of(sway_motion(6))
    path = tmp_path / "takes.h5"
    write_takes(path, [marker_take("take", {"A": pos})])
    single = tmp_path / "ds.h5"
    single.write_bytes(b"the user's earlier dataset")
    (tmp_path / "folder.h5").mkdir()
    (tmp_path / "afile").write_text("")
    for interaction, problem in ((tmp_path / "folder.h5", "it is a folder, not a file"),
                                 (tmp_path / "afile" / "duo.h5", f"{tmp_path / 'afile'} is a file, not a folder")):
        res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(single), "--interaction",
                                       str(interaction), "--also-single"])
        assert res.exit_code == 2 and res.stderr.strip() == f"error: {interaction}: cannot write: {problem}"
        assert single.read_bytes() == b"the user's earlier dataset"


def test_one_take_that_cannot_be_fitted_is_one_error_line(tmp_path: Path) -> None:
    """Its error, then "no take could be retargeted; nothing written": two lines for one problem."""
    from typer.testing import CliRunner

    from maaip.cli import app

    _, pos = markers_of(sway_motion(6))
    take = marker_take("take", {"A": pos})
    take.actors["A"].markerset = take.markerset = "generic"  # labels that match no marker set
    take.actors["A"].definition = None
    write_takes(tmp_path / "takes.h5", [take])
    res = CliRunner().invoke(app, ["retarget", str(tmp_path / "takes.h5"), "--single", str(tmp_path / "ds.h5"),
                                   "--interaction", str(tmp_path / "duo.h5")])
    assert res.exit_code == 2 and len(res.stderr.splitlines()) == 1, res.output
    assert res.stderr.startswith(f"error: {tmp_path / 'takes.h5'}: take 'take', actor 'A': its labels")
    assert not (tmp_path / "ds.h5").exists()


def test_the_fit_report_names_the_point_fitted_worst(tmp_path: Path) -> None:
    """A label put on the wrong marker (RElbowOut tracking the left elbow) raises the clip's RMSE
    a little; the report names the culprit, with its own RMS error, in --json and the table, and
    --json's per-take calibration shows the offsets moved far from the set's (they were not in
    --json at all)."""
    from typer.testing import CliRunner

    from maaip.cli import app

    labels, pos = markers_of(sway_motion(30))
    right = pos.copy()
    pos[:, labels.index("RElbowOut")] = pos[:, labels.index("LElbowOut")]
    path = tmp_path / "takes.h5"
    write_takes(path, [marker_take("mislabelled", {"A": pos})])
    write_takes(tmp_path / "right.h5", [marker_take("right", {"A": right})])
    res = CliRunner().invoke(app, ["retarget", str(tmp_path / "right.h5"), "--single", str(tmp_path / "ds.h5"),
                                   "--interaction", str(tmp_path / "duo.h5"), "--json"])
    assert json.loads(res.stdout)["takes"][0]["offset_shift_mm"]["A"]["mean"] < 2
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(tmp_path / "ds.h5"),
                                   "--interaction", str(tmp_path / "duo.h5"), "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    (clip,) = report["clips"]
    assert clip["worst_point"] == "RElbowOut"
    # Calibration moves the set's offsets to fit (up to 80 mm): a slip drags the arm's far from them.
    shift = report["takes"][0]["offset_shift_mm"]["A"]
    assert shift["mean"] > 10 and shift["max"] == pytest.approx(80.0) and shift["max_at"].startswith("R")
    assert clip["worst_point_rmse_mm"] > 3 * clip["marker_rmse_mm"] and clip["worst_point_rmse_mm"] > 100
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(tmp_path / "ds.h5"),
                                   "--interaction", str(tmp_path / "duo.h5")], env={"COLUMNS": "120"})
    assert f"RElbowOut {clip['worst_point_rmse_mm']:.1f}" in res.stdout


def test_a_damaged_takes_file_is_one_line_and_inspect_counts_a_take_once(tmp_path: Path) -> None:
    """A takes file with a damaged chunk, a missing attribute or positions that do not match its
    labels ended in a traceback; and inspect counted a two-actor take's clips and time per actor
    (a 6-frame take read 12 frames, 2 clips, where its own row said 1)."""
    from typer.testing import CliRunner

    from maaip.cli import app
    from maaip.data.takes import read_takes
    from maaip.errors import MaaipError
    from test_datasets import damage_first_chunk

    _, pos = markers_of(sway_motion(6))
    path = tmp_path / "takes.h5"
    write_takes(path, [marker_take("take", {"A": pos, "B": pos})])
    res = CliRunner().invoke(app, ["inspect", str(path), "--json"])
    summary = json.loads(res.stdout)
    assert (summary["clips"], summary["frames"], summary["seconds"]) == (1, 6, pytest.approx(6 / RATE))
    assert summary["takes"][0]["clips"] == 1

    damage_first_chunk(path, "takes/take/A/clip_000/positions")
    for args in (["inspect", str(path)], ["retarget", str(path), "--single", str(tmp_path / "ds.h5"),
                                          "--interaction", str(tmp_path / "duo.h5")]):
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert res.stderr.startswith(f"error: {path}: damaged takes file (") and len(res.stderr.splitlines()) == 1
    for change, problem in ((lambda g: g.attrs.__delitem__("actors"), r"damaged takes file \(.*'actors'"),
                            (lambda g: g["A"].attrs.__setitem__("labels", "[\"one\"]"),
                             r"take take actor A clip_000: positions \(6, \d+, 3\) do not match 1 labels")):
        write_takes(path, [marker_take("take", {"A": pos, "B": pos})])
        with h5py.File(path, "r+") as h5:
            change(h5["takes/take"])
        with pytest.raises(MaaipError, match=f"{path}: {problem}"):
            read_takes(path)


def test_inspect_lists_a_takes_files_takes_as_a_table(tmp_path: Path) -> None:
    """One row per take (name, format, actors, rate, clips); it was one JSON blob wrapped over
    the cell, where a take's name could only be found by reading the braces."""
    from typer.testing import CliRunner

    from maaip.cli import app

    _, pos = markers_of(sway_motion(6))
    path = tmp_path / "takes.h5"
    write_takes(path, [marker_take("shadow_a", {"A": pos}), marker_take("spar_b", {"A": pos, "B": pos})])
    res = CliRunner().invoke(app, ["inspect", str(path)], env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    lines = [line.replace("│", " ").split() for line in res.stdout.splitlines()]
    assert ["takes", "2", "(below)"] in lines
    assert ["name", "format", "actors", "rate", "clips"] in lines
    assert ["shadow_a", "c3d", "A", "30.0", "1"] in lines and ["spar_b", "c3d", "A,", "B", "30.0", "1"] in lines
    assert "{" not in res.stdout


@pytest.mark.shared
def test_an_upper_body_capture_is_refused_by_the_command(shared_data: Path, tmp_path: Path) -> None:
    """The 23-marker C3D carries Plug-in Gait's upper body only: retarget says so in one line
    naming the file (it used to end in the solver's traceback), exit 2, nothing written."""
    from typer.testing import CliRunner

    from maaip.cli import app

    runner = CliRunner()
    takes, ds, duo = tmp_path / "takes.h5", tmp_path / "ds.h5", tmp_path / "duo.h5"
    source = shared_data / "c3d" / "other" / "dec_int_23markers.c3d"
    assert runner.invoke(app, ["ingest", str(source), "-o", str(takes)]).exit_code == 0
    res = runner.invoke(app, ["retarget", str(takes), "--single", str(ds), "--interaction", str(duo),
                              "--also-single"])
    assert res.exit_code == 2, res.output
    assert "takes.h5: take 'dec_int_23markers', actor 'actor': no markers on the right and left legs" in res.output
    assert "RTHI" in res.output and "Traceback" not in res.output
    assert not ds.exists() and not duo.exists()


@pytest.mark.shared
def test_an_actor_no_marker_set_fits_is_named_by_ingest_and_retarget(shared_data: Path, tmp_path: Path) -> None:
    """Vicon's shoulder-study C3D matches neither built-in set: ingest keeps it as a generic actor
    and says so; retarget explains that nothing places its labels (it used to report that a marker
    set called 'generic' does not exist)."""
    from typer.testing import CliRunner

    from maaip.cli import app

    runner = CliRunner()
    takes, ds, duo = tmp_path / "takes.h5", tmp_path / "ds.h5", tmp_path / "duo.h5"
    res = runner.invoke(app, ["ingest", str(shared_data / "c3d" / "vicon" / "Vicon.c3d"), "-o", str(takes)])
    assert res.exit_code == 0, res.output
    assert "the labels of Daphnee match no marker set" in " ".join(res.stderr.split())
    res = runner.invoke(app, ["retarget", str(takes), "--single", str(ds), "--interaction", str(duo)])
    assert res.exit_code == 2, res.output
    message = " ".join(res.output.split())
    assert "takes.h5: take 'Vicon', actor 'Daphnee': its labels (Daphnee:ASISr," in message
    assert "match no marker set (qualisys_animation, plug_in_gait)" in message and "--markerset FILE.toml" in message
    assert not ds.exists() and not duo.exists()
    res = runner.invoke(app, ["retarget", str(tmp_path / "none.h5"), "--single", str(ds), "--interaction", str(duo)])
    assert res.exit_code == 2 and "none.h5: no such file" in res.output and "Traceback" not in res.output


# two actors ---------------------------------------------------------------------------------
def two_fighters(n: int = 45) -> tuple[np.ndarray, np.ndarray]:
    """Two fighters 0.55 m apart, facing each other, throwing straight arms into each other."""
    t = np.arange(n) / RATE
    out = []
    for x, yaw, phase in ((0.0, 0.0, 0.0), (0.55, np.pi, 1.3)):
        q = np.zeros((n, 35))
        q[:, 0], q[:, 2] = x, 0.98
        q[:, 3], q[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
        reach = 0.5 - 0.5 * np.cos(2 * np.pi * 0.8 * t + phase)  # 0..1
        for start in (6, 10):  # right and left shoulder: arm raised forward
            q[:, 7 + start + 1] = -np.radians(95) * reach
        q[:, 7 + 9] = q[:, 7 + 13] = np.radians(10)
        out.append(drop_feet_to_floor(q))
    return out[0], out[1]


@pytest.mark.slow
def test_two_actor_refinement_removes_interpenetration() -> None:
    qa, qb = two_fighters()
    assert penetration(qa, qb).max() > 0.04  # the truth itself interpenetrates: the test has teeth
    _, pa = markers_of(qa)
    _, pb = markers_of(qb)
    result = retarget_take(marker_take("spar", {"A": pa, "B": pb}))
    fa, fb = result.actors["A"][0], result.actors["B"][0]
    assert penetration(fa.qpos, fb.qpos).max() <= 0.02
    assert result.info["penetration_before_mm"] > 40.0
    for f in (fa, fb):
        assert f.errors["marker_rmse_mm"] < 40.0  # markers partly disagree with a contact-free pose


def test_broad_phase_keeps_every_interpenetrating_pair() -> None:
    from maaip.data.retarget.contact import GLOVE_TOLERANCE, candidate_pairs, pair_depths, swept_spheres

    qa, qb = two_fighters()
    kin_a, kin_b = forward_kinematics_qpos(qa), forward_kinematics_qpos(qb)
    depth, _, _ = pair_depths(kin_a, kin_b)  # every pair, narrow phase
    glove = torch.as_tensor(swept_spheres().glove)
    raw = depth + torch.where(glove[:, None] | glove[None, :], GLOVE_TOLERANCE, 0.0).to(depth.dtype)
    geom_a, geom_b = candidate_pairs(kin_a, kin_b)
    kept = torch.zeros_like(raw[0], dtype=torch.bool)
    kept[geom_a, geom_b] = True
    assert bool((raw > 0).any()) and bool(kept.any()) and not bool(kept.all())  # it prunes, and has work
    assert not bool(((raw > 0) & ~kept).any())
    np.testing.assert_array_equal(penetration(qa, qb), raw.flatten(1).amax(1).clamp_min(0.0).numpy())


# real captures ------------------------------------------------------------------------------
def capture_take(path: Path, markerset: str, step: int = 1, stop: int | None = None,
                 actors: tuple[str, ...] = ()) -> Take:
    from maaip.data.readers import read_capture

    cap = read_capture(path)
    pos = cap.positions[:stop:step].astype(np.float32)
    ori = None if cap.orientations is None else cap.orientations[:stop:step].astype(np.float32)
    rate = cap.rate / step
    groups = {a: [i for i, lab in enumerate(cap.labels) if lab.startswith(f"{a}:")] for a in actors} or \
        {"A": list(range(len(cap.labels)))}
    kind = "joints" if cap.format == "bvh" else "markers"
    acts = {a: ActorTake([cap.labels[i] for i in idx], markerset,
                         [Clip(pos[:, idx], 0.0, rate, None if ori is None else ori[:, idx])], cap.parents)
            for a, idx in groups.items()}
    return Take(path.stem, [str(path)], ["0" * 64], cap.format, kind, cap.rate, rate, markerset, acts)


@pytest.mark.shared
def test_real_qualisys_tsv_retargets_within_30mm(shared_data: Path) -> None:
    take = capture_take(shared_data / "tsv" / "qtm_animation_markerset_44.tsv", "qualisys_animation")
    fit = retarget_take(take).actors["A"][0]
    assert len(fit.qpos) == 50
    assert fit.errors["marker_rmse_mm"] <= 30.0
    assert fit.errors["foot_penetration_mm"] <= 20.0


@pytest.mark.shared
@pytest.mark.slow
def test_real_two_actor_c3d_gives_two_plug_in_gait_fits(shared_data: Path) -> None:
    path = shared_data / "c3d" / "two_actors" / "kinematics_tennis_serve_2players.c3d"
    take = capture_take(path, "plug_in_gait", step=5, stop=400, actors=("Derrick", "Viktor"))
    result = retarget_take(take)
    assert set(result.actors) == {"Derrick", "Viktor"}
    assert result.info["sources"] == {"Derrick": "plug_in_gait", "Viktor": "plug_in_gait"}
    roots = {a: fits[0].qpos[:, :3] for a, fits in result.actors.items()}
    for fits in result.actors.values():
        assert fits[0].errors["marker_rmse_mm"] <= 30.0
        assert np.isfinite(fits[0].qpos).all()
    # two people ~2.9 m apart (times the world scale), each standing on the floor
    gap = np.linalg.norm(roots["Derrick"][:, :2] - roots["Viktor"][:, :2], axis=1).mean()
    assert 1.5 < gap < 4.0
    assert all(0.7 < r[:, 2].mean() < 1.2 for r in roots.values())


def bvh_files(root: Path) -> list[Path]:
    return sorted((root / "bvh").rglob("*.bvh"))


@pytest.mark.shared
@pytest.mark.slow
def test_bvh_limbs_point_the_same_way_as_the_source(shared_data: Path) -> None:
    files = bvh_files(shared_data)
    assert files
    families = set()
    for path in files:
        from maaip.data.readers import read_capture

        step = max(1, int(round(read_capture(path).rate / 30.0)))  # whole take at ~30 Hz, as ingest gives it
        take = capture_take(path, "", step=step)
        result = retarget_take(take)
        actor = take.actors["A"]
        at = actor_targets(take, "A", actor, RetargetSettings())
        families.add(at.source)
        errors = bone_direction_errors(Pose.from_qpos(result.actors["A"][0].qpos),
                                       actor.clips[0].positions[:, at.columns].astype(float),
                                       target_tree(at, actor.parents), at.body, at.local)
        means = {at.names[j]: float(np.nanmean(e)) for j, e in errors.items()}
        assert len(means) >= 8, (path.name, means)  # knees, ankles, toes, elbows, wrists, head at least
        assert np.mean(list(means.values())) <= 10.0, (path.name, means)
        assert max(means.values()) <= 20.0, (path.name, means)
    assert {"cmu", "bandai_namco"} <= families


# takes.h5 -> clips, and the command ---------------------------------------------------------
@pytest.fixture
def small_takes(tmp_path: Path) -> Path:
    qa, qb = two_fighters(20)
    _, pa = markers_of(qa)
    _, pb = markers_of(qb)
    _, ps = markers_of(drop_feet_to_floor(sway_motion(20, seed=1)))
    path = tmp_path / "takes.h5"
    single = marker_take("shadow", {"S": ps})
    single.actors = {"S": ActorTake(load_markerset("qualisys_animation").names(), "qualisys_animation",
                                    single.actors["S"].clips)}
    write_takes(path, [single, marker_take("spar", {"A": pa, "B": pb})])
    return path


@pytest.mark.slow
def test_retarget_takes_splits_single_and_interaction(small_takes: Path) -> None:
    single, pairs, report = retarget_takes(small_takes, also_single=True, agents=("B", "A"))
    assert [c.actor for c in single] == ["S", "B", "A"]
    assert len(pairs) == 1 and (pairs[0][0].actor, pairs[0][1].actor) == ("B", "A")
    assert pairs[0][0].qpos.shape == (20, 35) and pairs[0][0].qvel.shape == (20, 34)
    assert {c["take"] for c in report["clips"]} == {"shadow", "spar"}
    assert all(c["marker_rmse_mm"] < 40 for c in report["clips"])
    with pytest.raises(RetargetError, match="--agents"):
        retarget_takes(small_takes, agents=("A", "C"))


@pytest.mark.slow
def test_retarget_command_writes_both_datasets(small_takes: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from maaip.cli import app
    from maaip.data.datasets import read_interaction, read_single

    ds, duo = tmp_path / "ds.h5", tmp_path / "duo.h5"
    res = CliRunner().invoke(app, ["retarget", str(small_takes), "--single", str(ds), "--interaction", str(duo),
                                   "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["single"] == {"clips": 1, "transitions": 19}
    assert out["interaction"] == {"clips": 1, "transitions": 19}
    assert {"take", "actor", "frames", "marker_rmse_mm", "max_error_mm", "foot_penetration_mm"} <= set(out["clips"][0])
    assert len(read_single(ds).clips) == 1
    assert read_interaction(duo).qpos.shape == (19, 2, 35)
    bad = CliRunner().invoke(app, ["retarget", str(tmp_path / "missing.h5"), "--json"])
    assert bad.exit_code == 2 and "missing.h5" in bad.output


def test_retarget_refuses_takes_with_nothing_to_fit(tmp_path: Path) -> None:
    """A takes file whose every clip ingest dropped (a 3-frame capture) is an error, not two
    silently missing datasets: exit 2, one line naming the file, nothing written."""
    from typer.testing import CliRunner

    from maaip.cli import app

    take = marker_take("tiny", {"A": np.zeros((1, 44, 3))})
    take.actors["A"].clips = []
    path = tmp_path / "takes.h5"
    write_takes(path, [take])
    with pytest.raises(RetargetError, match="nothing to retarget"):
        retarget_takes(path)
    ds, duo = tmp_path / "ds.h5", tmp_path / "duo.h5"
    res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(ds), "--interaction", str(duo)])
    assert res.exit_code == 2
    assert "takes.h5: nothing to retarget" in res.output and "Traceback" not in res.output
    assert not ds.exists() and not duo.exists()
    # outputs that would replace the takes file, or each other, are refused before any fit
    before = path.read_bytes()
    checkpoint = tmp_path / "last.pt"
    checkpoint.write_bytes(b"hours of training")
    for single, interaction, message in ((path, duo, "takes.h5: is also an input of this command"),
                                         (ds, ds, "ds.h5: is given for two outputs"),
                                         (checkpoint, duo, "last.pt: a dataset is HDF5; name it *.h5"),
                                         (ds, checkpoint, "last.pt: a dataset is HDF5; name it *.h5")):
        res = CliRunner().invoke(app, ["retarget", str(path), "--single", str(single), "--interaction",
                                       str(interaction)])
        assert res.exit_code == 2 and message in " ".join(res.output.split()), res.output
    assert path.read_bytes() == before and not ds.exists() and not duo.exists()
    assert checkpoint.read_bytes() == b"hours of training"


@pytest.mark.slow
def test_synth_ingest_retarget_recovers_the_truth(tmp_path: Path) -> None:
    """maaip synth (clean markers) -> maaip ingest -> retarget: the known joint angles come back."""
    from maaip.data.ingest import ingest
    from maaip.data.synth.corruption import CorruptionConfig
    from maaip.data.synth.take import make_shadow, write_take
    from maaip.data.takes import read_takes

    quiet = CorruptionConfig(noise_std=0.0, short_gap_rate=0.0, long_gaps_per_actor=0.0, burst_probability=0.0)
    synth = make_shadow(4.0, seed=2, config=quiet)
    c3d, _ = write_take(synth, tmp_path)
    takes_path = tmp_path / "takes.h5"
    result = ingest([c3d], takes_path)
    assert not result.errors
    take = read_takes(takes_path)[0]
    fits = retarget_take(take).actors
    (actor, clips), = fits.items()
    errs = []
    for clip, fit in zip(take.actors[actor].clips, clips):
        times = clip.t0 + np.arange(fit.qpos.shape[0]) / clip.rate
        truth = synth.qpos[0, np.clip(np.round(times * synth.rate).astype(int), 0, synth.n_frames - 1)]
        errs.append(hinge_error_deg(fit.qpos, truth))
        assert fit.errors["marker_rmse_mm"] <= 10.0
    assert np.concatenate(errs).mean() <= 5.0


def test_an_exported_bvh_retargets_back_to_its_motion(tmp_path: Path) -> None:
    """`maaip export-bvh` -> ingest -> retarget gives the motion back (an animator's round trip
    through Blender). The shadow-boxing guard, elbows bent ~130 deg, is what a rest-pose start gets
    wrong with one target per body: the warm start used to leave the hands 30 cm off."""
    from maaip.data.ingest import ingest
    from maaip.data.synth.take import make_shadow
    from maaip.data.takes import read_takes
    from maaip.eval.bvh_export import write_bvh

    synth = make_shadow(4.0, seed=2)
    qpos = synth.qpos[0, :: int(round(synth.rate / RATE))].astype(float)
    write_bvh(tmp_path / "shadow.bvh", qpos, RATE)
    result = ingest([tmp_path / "shadow.bvh"], tmp_path / "takes.h5")
    assert not result.errors
    take = read_takes(tmp_path / "takes.h5")[0]
    fit = retarget_take(take)
    (clip,) = fit.actors["actor"]
    assert actor_targets(take, "actor", take.actors["actor"], RetargetSettings()).source == "maaip"
    assert clip.qpos.shape == qpos.shape
    expected = forward_kinematics_qpos(qpos).pos.numpy()
    got = forward_kinematics_qpos(clip.qpos).pos.numpy()
    error = np.linalg.norm(got - expected, axis=-1)  # (T, 15) body origins
    assert error.max() < 0.015, np.round(error.max(0) * 1000, 1)
    assert hinge_error_deg(clip.qpos, qpos).mean() < 2.0
    assert fit.info["offset_shift_mm"] == {}  # a joint map's offsets are not calibrated: nothing to say
