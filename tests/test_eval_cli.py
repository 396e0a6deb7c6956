"""`maaip render`, `maaip export-bvh` and `maaip report curves|imitation` as a user runs them."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from maaip.cli import app
from maaip.data.datasets import MotionClip, build_interaction, build_single, write_interaction, write_single
from maaip.sim.humanoid import BODY_NAMES, QVEL_SIZE, joint_ranges
from maaip.sim.kinematics import body_states_from_motion
from maaip.sim.scene import build_scene

runner = CliRunner()
RATE = 30.0


def _motion(frames: int, phase: float, qpos0: np.ndarray) -> np.ndarray:
    """Every hinge swinging through a third of its range, the root walking forward."""
    t = np.arange(frames)[:, None] / RATE
    qpos = np.tile(qpos0, (frames, 1))
    lo, hi = joint_ranges().T
    qpos[:, 7:] = (lo + hi) / 2 + 0.3 * (hi - lo) / 2 * np.sin(2 * np.pi * 0.7 * t + phase + np.arange(28))
    qpos[:, 0] += 0.2 * t[:, 0]
    return qpos


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> dict[str, object]:
    root = tmp_path_factory.mktemp("eval_data")
    scene = build_scene()
    qpos0 = scene.default_qpos()[scene.qpos_index]
    pair = tuple(MotionClip(name=f"spar/clip000/{'AB'[f]}", take="spar", actor="AB"[f], rate=RATE,
                            qpos=_motion(12, 1.3 * f, qpos0[f])) for f in (0, 1))
    singles = [MotionClip(name=f"solo/{k}", take="solo", actor="A", rate=RATE, qpos=_motion(10, k, qpos0[0]))
               for k in range(2)]
    write_single(root / "ds.h5", build_single(singles))
    write_interaction(root / "duo.h5", build_interaction([pair]))
    return {"root": root, "ds": root / "ds.h5", "duo": root / "duo.h5", "pair": pair, "singles": singles}


def test_render_a_pair_and_a_single_clip(datasets, tmp_path) -> None:
    out = tmp_path / "frames"
    result = runner.invoke(app, ["render", str(datasets["duo"]), "--clip", "spar/clip000", "-o", str(out),
                                 "--width", "160", "--height", "120", "--frames", "2"])
    assert result.exit_code == 0, result.output
    assert "spar/clip000/A + spar/clip000/B" in result.stdout and "2 frames" in result.stdout
    assert len(list(out.glob("frame_*.png"))) == 2
    # 15 fps from a 30 Hz clip: every other frame, so playback stays real-time (10 frames -> 5).
    result = runner.invoke(app, ["render", str(datasets["ds"]), "--clip", "1", "-o", str(tmp_path / "solo.mp4"),
                                 "--width", "160", "--height", "120", "--fps", "15"])
    assert result.exit_code == 0, result.output
    assert "solo/1" in result.stdout and "5 frames at 15 fps, 1 fighter" in result.stdout
    assert (tmp_path / "solo.mp4").stat().st_size > 0


def test_png_frames_replace_an_earlier_render_but_never_a_folder_of_the_users(datasets, tmp_path) -> None:
    frames = tmp_path / "frames"
    args = ["render", str(datasets["duo"]), "--width", "64", "--height", "48", "-o", str(frames)]
    assert runner.invoke(app, [*args, "--frames", "3"]).exit_code == 0
    result = runner.invoke(app, [*args, "--frames", "1"])  # an earlier render is replaced whole
    assert result.exit_code == 0 and "1 frame at 30 fps" in result.stdout, result.output
    assert sorted(p.name for p in frames.iterdir()) == ["frame_00000.png"]
    # `-o` naming a folder of the user's (a run, the captures) used to delete what it held.
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "metrics.csv").write_text("iteration\n0\n")
    result = runner.invoke(app, ["render", str(datasets["duo"]), "--width", "64", "--height", "48", "-o", str(run)])
    assert result.exit_code == 2, result.output
    assert (f"{run}: is a folder that holds other files than rendered frames (checkpoints …); nothing written"
            in " ".join(result.stderr.split()))
    assert sorted(p.name for p in run.iterdir()) == ["checkpoints", "metrics.csv"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary folder left


def test_render_errors_are_one_line_exit_2(datasets, tmp_path) -> None:
    cases = [
        (["render", str(tmp_path), "-o", str(tmp_path / "a.mp4")], "checkpoints/last.pt: no checkpoint found"),
        (["render", str(datasets["ds"]), "--clip", "nope", "-o", str(tmp_path / "a.mp4")], "no clip named 'nope' (clips: solo/0, solo/1)"),
        (["render", str(datasets["ds"]), "--clip", "7", "-o", str(tmp_path / "a.mp4")], "clip index 7 is out of range"),
        (["render", str(tmp_path / "none.h5"), "-o", str(tmp_path / "a.mp4")], "no such file"),
        (["render", str(tmp_path), "--clip", "spar/clip000", "-o", str(tmp_path / "a.mp4")],
         "a run folder has no clips (--clip picks one of a ds.h5 or duo.h5)"),  # it was ignored
        (["render", str(datasets["duo"]), "--frames", "0", "-o", str(tmp_path / "a.mp4")],
         "--frames must be at least 1, got 0"),  # it used to render one frame anyway
        (["render", str(datasets["duo"]), "--fps", "0", "-o", str(tmp_path / "a.mp4")], "--fps must be a positive number"),
        (["render", str(datasets["duo"]), "--fps", "inf", "-o", str(tmp_path / "a.mp4")],
         "--fps must be a positive number, got inf"),  # an OverflowError traceback
        (["render", str(datasets["duo"]), "--width", "0", "-o", str(tmp_path / "a.mp4")],
         "frame size must be even, at least 16 x 16 and at most 8192 x 8192, got 0 x 480"),
        (["render", str(datasets["duo"]), "--width", "16384", "--height", "16384", "-o", str(tmp_path / "a.mp4")],
         "got 16384 x 16384"),  # mujoco.FatalError: Offscreen framebuffer is not complete
    ]
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert message in " ".join(result.stderr.split()), result.stderr
        assert "Traceback" not in result.output and "Warning" not in result.output, result.output
    assert not (tmp_path / "a.mp4").exists()


def test_png_frames_never_replace_the_folder_the_command_runs_in(datasets, tmp_path, monkeypatch) -> None:
    """`render -o .` in an empty folder moved that folder into a hidden one beside it (a
    traceback: "Device or resource busy"), and `-o ../sub/` from inside sub moved sub away and
    left its temporary folder behind."""
    here = tmp_path / "work" / "sub"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    for output in (".", "../sub/", ".."):
        result = runner.invoke(app, ["render", str(datasets["ds"]), "-o", output, "--frames", "2",
                                     "--width", "32", "--height", "32"])
        assert result.exit_code == 2 and "is the folder this command runs in" in result.stderr, result.output
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["work", "work/sub"]


def test_export_bvh_of_either_fighter_recovers_its_joints(datasets, tmp_path) -> None:
    from maaip.data.readers.bvh import read_bvh

    for args, fighter in ((["--clip", "spar/clip000/B"], 1), (["--clip", "0", "--fighter", "0"], 0)):
        out = tmp_path / f"f{fighter}.bvh"
        result = runner.invoke(app, ["export-bvh", str(datasets["duo"]), *args, "-o", str(out)])
        assert result.exit_code == 0, result.output
        assert f"(fighter {fighter})" in result.stdout
        clip = datasets["pair"][fighter]
        expected = body_states_from_motion(clip.qpos, np.zeros((clip.n_frames, QVEL_SIZE))).pos
        capture = read_bvh(out)
        got = capture.positions[:, [capture.labels.index(n) for n in BODY_NAMES]]
        assert np.abs(got - expected).max() < 1e-3
    result = runner.invoke(app, ["export-bvh", str(datasets["ds"]), "--fighter", "1", "-o", str(tmp_path / "x.bvh")])
    assert result.exit_code == 2 and "--fighter 1 is not in 0" in result.stderr
    # A clip naming one fighter and --fighter the other: it exported --fighter's without a word.
    result = runner.invoke(app, ["export-bvh", str(datasets["duo"]), "--clip", "spar/clip000/B", "--fighter", "0",
                                 "-o", str(tmp_path / "x.bvh")])
    assert result.exit_code == 2 and "--clip spar/clip000/B is fighter 1, not --fighter 0" in result.stderr
    assert not (tmp_path / "x.bvh").exists()
    result = runner.invoke(app, ["export-bvh", str(datasets["root"] / "ds.h5"), "-o", str(tmp_path / "s.bvh")])
    assert result.exit_code == 0 and "solo/0" in result.stdout
    before = datasets["ds"].read_bytes()
    # Any name used to be taken: `-o ds.h5` replaced a dataset (this one, or another) with BVH.
    for source in ("ds", "duo"):
        result = runner.invoke(app, ["export-bvh", str(datasets[source]), "-o", str(datasets["ds"])])
        assert result.exit_code == 2
        assert "ds.h5: the clip is exported as BVH; name it *.bvh" in " ".join(result.stderr.split())
        assert datasets["ds"].read_bytes() == before
    result = runner.invoke(app, ["export-bvh", str(datasets["duo"]), "-o", str(tmp_path / "UPPER.BVH")])
    assert result.exit_code == 0, result.output


def test_report_curves_and_imitation(datasets, tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_text("iteration,return_mean,fall_rate\n0,0.1,0.5\n1,0.3,0.4\n2,0.4,0.2\n")
    result = runner.invoke(app, ["report", "curves", str(run), "-o", str(tmp_path / "c.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "c.png").stat().st_size > 0 and "returns and rewards (1)" in result.stdout
    result = runner.invoke(app, ["report", "curves", str(run), "--columns", "kl", "-o", str(tmp_path / "d.png")])
    assert result.exit_code == 2 and "no column 'kl'" in result.stderr
    result = runner.invoke(app, ["report", "curves", str(run), "-o", str(run / "metrics.csv")])
    assert result.exit_code == 2 and "learning curves are drawn as PNG; name it *.png" in " ".join(result.stderr.split())

    result = runner.invoke(app, ["report", "imitation", str(run), "--single", str(datasets["ds"]),
                                 "--interaction", str(datasets["duo"])])
    assert result.exit_code == 2 and "no checkpoint found" in result.stderr  # a folder that holds no run
    result = runner.invoke(app, ["report", "imitation", str(run), "--single", str(datasets["duo"]),
                                 "--interaction", str(datasets["duo"])])
    assert result.exit_code == 2 and "expected the single one" in result.stderr


def test_datasets_at_another_rate_than_the_policy_are_refused_for_imitation(datasets, tmp_path) -> None:
    # `ingest --rate 60` makes 60 Hz clips: their transitions span half a policy step.
    qpos0 = build_scene().default_qpos()[build_scene().qpos_index]
    pair = tuple(MotionClip(name=f"spar/clip000/{'AB'[f]}", take="spar", actor="AB"[f], rate=60.0,
                            qpos=_motion(12, f, qpos0[f])) for f in (0, 1))
    write_single(tmp_path / "ds60.h5", build_single(list(pair)))
    write_interaction(tmp_path / "duo60.h5", build_interaction([pair]))
    expected = "its clips are at 60 Hz, but the fighters act at 30 Hz"
    result = runner.invoke(app, ["train", "--single", str(tmp_path / "ds60.h5"), "--interaction",
                                 str(datasets["duo"]), "--preset", "cpu", "--out", str(tmp_path / "run")])
    assert result.exit_code == 2 and f"ds60.h5: {expected}" in result.stderr, result.output
    assert not (tmp_path / "run").exists()
    (tmp_path / "empty_run").mkdir()
    result = runner.invoke(app, ["report", "imitation", str(tmp_path / "empty_run"), "--single", str(datasets["ds"]),
                                 "--interaction", str(tmp_path / "duo60.h5")])
    assert result.exit_code == 2 and f"duo60.h5: {expected}" in result.stderr, result.output
    # Rendering and BVH export take any rate.
    result = runner.invoke(app, ["export-bvh", str(tmp_path / "duo60.h5"), "--clip", "spar/clip000/A",
                                 "-o", str(tmp_path / "a.bvh")])
    assert result.exit_code == 0, result.output


def test_a_dataset_given_where_a_run_goes_is_named(datasets, tmp_path) -> None:
    for args in (["export", str(datasets["ds"]), "-o", str(tmp_path / "f.onnx")],
                 ["train", "--resume", str(datasets["duo"])]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        assert "an HDF5 file (a dataset?), not a checkpoint (give a run folder or its checkpoints/*.pt)" \
            in " ".join(result.stderr.split())
        assert "Traceback" not in result.output
    assert not (tmp_path / "f.onnx").exists()


def test_a_foreign_or_truncated_checkpoint_is_named(tmp_path) -> None:
    """A torch file maaip did not write (a model's state_dict) ended in KeyError: 'config'; a
    checkpoint cut short read "[Errno 22] Invalid argument". Both are one line now, exit 2."""
    import torch

    from maaip.rl.checkpoint import FORMAT

    torch.save(torch.nn.Linear(2, 2).state_dict(), tmp_path / "model.pt")
    run = tmp_path / "run" / "checkpoints"
    run.mkdir(parents=True)
    torch.save({"format": FORMAT, "policy": torch.zeros(100_000)}, run / "last.pt")
    whole = (run / "last.pt").read_bytes()
    (run / "last.pt").write_bytes(whole[: len(whole) // 2])
    cases = [(tmp_path / "model.pt", "model.pt: a torch file, but not a checkpoint that maaip train wrote"),
             (tmp_path / "run", f"last.pt: the checkpoint is truncated or corrupt ({len(whole) // 2} bytes; "
                                "a copy cut short?)")]
    for path, expected in cases:
        for args in (["export", str(path), "-o", str(tmp_path / "f.onnx")], ["train", "--resume", str(path)],
                     ["report", "damage", str(path), "--episodes", "1", "--length", "5"]):
            result = runner.invoke(app, args)
            assert result.exit_code == 2, (args, result.output)
            message = " ".join(result.stderr.split())
            assert expected in message and "Traceback" not in result.output, (args, message)
    torch.save({"format": FORMAT}, run / "iter_000040.pt")
    result = runner.invoke(app, ["export", str(tmp_path / "run"), "-o", str(tmp_path / "f.onnx")])
    assert f"its newest snapshot {run / 'iter_000040.pt'} may still load" in " ".join(result.stderr.split())
    assert not (tmp_path / "f.onnx").exists()


def test_a_folder_given_where_a_file_goes_is_named(datasets, tmp_path) -> None:
    """It used to read 'no such file' for a folder that is plainly there."""
    folder = str(datasets["root"])
    for args in (["inspect", folder], ["export-bvh", folder, "-o", str(tmp_path / "c.bvh")],
                 ["retarget", folder, "--single", str(tmp_path / "a.h5"), "--interaction", str(tmp_path / "b.h5")],
                 ["train", "--single", folder, "--interaction", str(datasets["duo"]), "--out", str(tmp_path / "r")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert f"{folder}: is a folder, not a file" in " ".join(result.stderr.split()), (args, result.stderr)
    assert list(tmp_path.iterdir()) == []
