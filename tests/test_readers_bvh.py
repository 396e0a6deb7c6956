"""BVH reader: forward kinematics against an independent parser + scipy rotations, the format's
edge cases, units and axes, and bad inputs (never a hang)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from maaip.data.capture import CaptureError
from maaip.data.readers import UNIT_SCALES, read_bvh, read_capture
from timeouts import deadline




# ---------------------------------------------------------------------------------------------
# Independent reference: a line-based parser and scipy rotations (no code shared with the reader)


def reference_fk(text: str) -> tuple[list[str], list[int], np.ndarray, list[Rotation]]:
    """Joint names (End Sites as '<parent>_End'), parents, (T, J, 3) positions and per-joint world
    rotations, all in file units and file axes."""
    lines = [line.strip() for line in text.replace("\r", "\n").split("\n") if line.strip()]
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    pending: int | None = None
    i = 0
    while not lines[i].startswith("MOTION"):
        words = lines[i].split()
        if words[0] in ("ROOT", "JOINT"):
            names.append(" ".join(words[1:]))
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append([])
            pending = len(names) - 1
        elif words[0] == "End":
            names.append(names[stack[-1]] + "_End")
            parents.append(stack[-1])
            offsets.append(np.zeros(3))
            channels.append([])
            pending = len(names) - 1
        elif words[0] == "{":
            stack.append(pending)
        elif words[0] == "}":
            stack.pop()
        elif words[0] == "OFFSET":
            offsets[stack[-1]] = np.array([float(v) for v in words[1:4]])
        elif words[0] == "CHANNELS":
            channels[stack[-1]] = words[2:2 + int(words[1])]
        i += 1
    n_frames = int(lines[i + 1].split(":")[1])
    numbers = np.array(" ".join(lines[i + 3:]).split(), dtype=float)
    motion = numbers.reshape(n_frames, -1)

    positions = np.zeros((n_frames, len(names), 3))
    rotations: list[Rotation] = []
    column = 0
    for j, chans in enumerate(channels):
        translation = np.tile(offsets[j], (n_frames, 1))
        axes, angles = "", []
        for channel in chans:
            if channel.endswith("position"):
                translation[:, "XYZ".index(channel[0])] = motion[:, column]
            else:
                axes += channel[0]
                angles.append(motion[:, column])
            column += 1
        local = Rotation.from_euler(axes, np.stack(angles, 1), degrees=True) if axes else \
            Rotation.identity(n_frames)
        if parents[j] < 0:
            positions[:, j] = translation
            rotations.append(local)
        else:
            parent = rotations[parents[j]]
            positions[:, j] = positions[:, parents[j]] + parent.apply(translation)
            rotations.append(parent * local)
    return names, parents, positions, rotations


def assert_matches_reference(path: Path, units: str | None = None) -> None:
    capture = read_bvh(path, units=units)
    names, parents, positions, rotations = reference_fk(path.read_text())
    assert capture.labels == names and capture.parents == parents
    metres = UNIT_SCALES[capture.metadata["units"]]
    y_up_to_z_up = Rotation.from_euler("x", 90, degrees=True)
    expected = y_up_to_z_up.apply(positions.reshape(-1, 3)).reshape(positions.shape) * metres
    np.testing.assert_allclose(capture.positions, expected, atol=1e-9 + 1e-9 * np.abs(expected).max())
    for j, rotation in enumerate(rotations):
        quat = (y_up_to_z_up * rotation).as_quat()  # scalar last
        wxyz = np.concatenate([quat[:, 3:], quat[:, :3]], axis=1)
        dots = np.abs(np.sum(wxyz * capture.orientations[:, j], axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9, err_msg=names[j])


def _real_bvh_files(root: Path) -> list[Path]:
    return sorted(p for p in (root / "bvh").rglob("*") if p.suffix.lower() == ".bvh")


@pytest.mark.shared
def test_fk_matches_scipy_on_every_real_bvh(shared_data: Path) -> None:
    files = _real_bvh_files(shared_data)
    assert len(files) >= 5 and any(p.parent.name.startswith("cmu_pair") for p in files)
    for path in files:
        assert_matches_reference(path)


@pytest.mark.shared
def test_real_bvh_units_axes_and_rates(shared_data: Path) -> None:
    cmu = read_bvh(shared_data / "bvh" / "cmu_18_01.bvh")
    bandai = read_bvh(shared_data / "bvh" / "bandai_punch_normal_001.bvh")
    pair = read_bvh(shared_data / "bvh" / "cmu_pair_18_01_19_01" / "18_01.bvh")
    assert cmu.metadata["units"] == "cmu" and bandai.metadata["units"] == "cm"
    assert cmu.rate == 30.0 and bandai.rate == 30.0 and pair.rate == 120.0  # as the files say
    assert cmu.n_points == 38 and cmu.metadata["end_sites"]  # 31 joints + 7 End Sites
    assert len(cmu.metadata["end_sites"]) == 7
    for capture in (cmu, bandai, pair):
        z = capture.positions[..., 2]
        assert -0.1 < z.min() < 0.15  # feet near the floor, z-up
        assert 1.2 < np.median(z.max(axis=1)) < 2.0  # a person's height in metres
        assert capture.format == "bvh"
        np.testing.assert_allclose(np.linalg.norm(capture.orientations, axis=-1), 1.0, atol=1e-12)
    # The same take in two conversions: 18_01 frame k+1 (after the T-pose) is cmu_18_01 frame k.
    assert pair.n_frames == cmu.n_frames + 1
    np.testing.assert_allclose(pair.positions[1:], cmu.positions, atol=1e-12)
    # Override of the unit guess.
    as_cm = read_bvh(shared_data / "bvh" / "cmu_18_01.bvh", units="cm")
    np.testing.assert_allclose(as_cm.positions, cmu.positions * 0.01 / UNIT_SCALES["cmu"], rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Synthetic edge cases

EDGE = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 0 0
\t\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 1.5e1 0
\t\t\t}
\t\t}
\t}
\tJOINT LeftLeg
\t{
\t\tOFFSET 5 -2E+0 0
\t\tCHANNELS 2 Zrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -80 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: .0333
"""
# 6 + 3 + 6 + 2 = 17 channels per frame; rows wrapped across lines, scientific notation.
EDGE_MOTION = """1 90 2 0 0 0
  0 0 0 0 12 0 0 0 0 0 0
10 95 -3 30 -20 45 5 -5 10 0 20 0 1e1 -2.5e1 3.5E+1 15 -30
20 100 -6 60 -40 90 10 -10 20
0 30 0 20 -20 70 30 -60
"""


def _write(tmp_path: Path, name: str, text: str, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_edge_cases_match_the_reference(tmp_path: Path, newline: str) -> None:
    path = _write(tmp_path, "edge.bvh", EDGE + EDGE_MOTION, newline)
    capture = read_bvh(path, units="cm")
    assert capture.labels == ["Hips", "Spine", "Head", "Head_End", "LeftLeg", "LeftLeg_End"]
    assert capture.parents == [-1, 0, 1, 2, 0, 4]
    assert capture.n_frames == 3
    assert capture.rate == 30.0  # .0333 s
    assert capture.metadata["channels"]["Head"] == ["Xposition", "Yposition", "Zposition",
                                                    "Yrotation", "Zrotation", "Xrotation"]
    assert_matches_reference(path, units="cm")


def test_position_channels_replace_offset_and_rotation_order(tmp_path: Path) -> None:
    capture = read_bvh(_write(tmp_path, "edge.bvh", EDGE + EDGE_MOTION), units="m")
    # Frame 0: root at (1, 90, 2) (y-up) -> z-up (1, -2, 90); Spine 10 above; the Head's position
    # channels (0, 12, 0) replace its zero OFFSET: 12 above the Spine; Head_End 15 above that.
    np.testing.assert_allclose(capture.positions[0, 0], [1, -2, 90], atol=1e-12)
    np.testing.assert_allclose(capture.positions[0, 1], [1, -2, 100], atol=1e-12)
    np.testing.assert_allclose(capture.positions[0, 2], [1, -2, 112], atol=1e-12)
    np.testing.assert_allclose(capture.positions[0, 3], [1, -2, 127], atol=1e-12)
    # Frame 2: root Zrotation 60 then Xrotation -40 then Yrotation 90 (R = Rz Rx Ry): the Spine
    # OFFSET (0, 10, 0) in the world is Rz(60) Rx(-40) Ry(90) (0, 10, 0), then y-up -> z-up.
    r = Rotation.from_euler("ZXY", [60, -40, 90], degrees=True)
    spine = np.array([20, 100, -6]) + r.apply([0, 10, 0])
    np.testing.assert_allclose(capture.positions[2, 1], [spine[0], -spine[2], spine[1]], atol=1e-9)


def test_frame_time_forms(tmp_path: Path) -> None:
    for text, rate in [(".0333", 30.0), ("0.0083333", 120.0), ("8.333333e-03", 120.0), ("0.0334", 1 / 0.0334)]:
        path = _write(tmp_path, "ft.bvh", EDGE.replace(".0333", text) + EDGE_MOTION)
        assert read_bvh(path).rate == pytest.approx(rate, rel=1e-12)
    assert read_bvh(path, rate=25.0).rate == 25.0


def test_unit_guess_from_body_size(tmp_path: Path) -> None:
    # A 1.7 m figure (hips 0.9 m up, head 0.8 m above) written in cm, mm, m, inches.
    for unit, scale in [("cm", 100.0), ("mm", 1000.0), ("m", 1.0), ("inch", 1 / 0.0254)]:
        text = f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  JOINT Head
  {{
    OFFSET 0 {0.8 * scale} 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {{
      OFFSET 0 0 0
    }}
  }}
  JOINT Foot
  {{
    OFFSET 0 {-0.9 * scale} 0
    CHANNELS 3 Zrotation Xrotation Yrotation
  }}
}}
MOTION
Frames: 2
Frame Time: 0.01
0 {0.9 * scale} 0 0 0 0 0 0 0
0 {0.9 * scale} 0 0 0 0 0 0 0
"""
        capture = read_bvh(_write(tmp_path, f"{unit}.bvh", text))
        assert capture.metadata["units"] == unit and capture.metadata["units_source"] == "guess"
        assert capture.positions[..., 2].max() == pytest.approx(1.7)


# ---------------------------------------------------------------------------------------------
# Bad inputs: clean errors within seconds


def test_frames_exceeding_rows_is_a_clean_error_not_a_hang(tmp_path: Path) -> None:
    path = _write(tmp_path, "short.bvh", EDGE.replace("Frames: 3", "Frames: 1000000") + EDGE_MOTION)
    started = time.monotonic()
    with deadline(5), pytest.raises(CaptureError, match="Frames 1000000") as info:
        read_bvh(path)
    assert time.monotonic() - started < 2
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)
    fewer = _write(tmp_path, "long.bvh", EDGE.replace("Frames: 3", "Frames: 2") + EDGE_MOTION)
    with pytest.raises(CaptureError, match="expected Frames 2"):
        read_bvh(fewer)


@pytest.mark.parametrize("text, match", [
    ("", "unexpected end"),
    ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n", "OFFSET"),
    (EDGE.replace("CHANNELS 2", "CHANNELS 7"), "CHANNELS count"),
    (EDGE.replace("Zrotation Xrotation\n", "Zrotation Wrotation\n"), "unsupported channel"),
    (EDGE.replace("MOTION", "}\nMOTION"), "unbalanced"),
    (EDGE + EDGE_MOTION.replace("-2.5e1", "oops"), "not a number"),
    ("MOTION\nFrames: 1\n", "HIERARCHY"),
    (EDGE.replace("Frames: 3", "Frames: -3") + EDGE_MOTION, "Frames"),
])
def test_malformed_is_a_clean_error(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, "bad.bvh", text)
    with deadline(5), pytest.raises(CaptureError, match=match) as info:
        read_capture(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


@pytest.mark.parametrize("old, new, line, where", [
    ("30 -20 45 5", "30 -20 nan 5", 3, "frame 2 of 3: Hips Yrotation is 'nan'"),  # a rotation: resample crashed
    ("20 100 -6", "inf 100 -6", 4, "frame 3 of 3: Hips Xposition is 'inf'"),  # a root position: a RuntimeWarning
    ("70 30 -60", "70 1e999 -60", 5, "frame 3 of 3: LeftLeg Zrotation is '1e999'"),  # overflows to inf
])
def test_non_finite_channel_value_names_line_and_frame(tmp_path: Path, old: str, new: str, line: int,
                                                       where: str) -> None:
    path = _write(tmp_path, "nan.bvh", EDGE + EDGE_MOTION.replace(old, new))
    with pytest.raises(CaptureError) as info:
        read_capture(path)
    message = str(info.value)
    assert message == f"{path}: line {EDGE.count(chr(10)) + line}: {where}, not a finite number"


def test_non_finite_header_numbers_are_clean_errors(tmp_path: Path) -> None:
    for old, new, match in [("OFFSET 0.0 10 0", "OFFSET 0.0 nan 0", "OFFSET: expected a finite number, got 'nan'"),
                            ("Frame Time: .0333", "Frame Time: inf", "Frame Time: expected a finite number"),
                            ("Frames: 3", "Frames: nan", "Frames: expected a finite number")]:
        path = _write(tmp_path, "bad.bvh", EDGE.replace(old, new) + EDGE_MOTION)
        with pytest.raises(CaptureError, match=match) as info:
            read_bvh(path)
        assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_frame_time_below_one_hz_is_refused(tmp_path: Path) -> None:
    # "Frame Time: 120" (the rate typed in) gave 0.00833 Hz: 0.0083 s per frame of invented timeline.
    path = _write(tmp_path, "slow.bvh", EDGE.replace("Frame Time: .0333", "Frame Time: 120") + EDGE_MOTION)
    with pytest.raises(CaptureError, match=r"Frame Time 120 s is 0.00833 frames per second, below 1 Hz.*"
                                           r"120 Hz would be Frame Time 0.00833333") as info:
        read_bvh(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)
    assert read_bvh(path, rate=120.0).rate == 120.0  # a rate given (a manifest's) wins
    assert read_bvh(_write(tmp_path, "one.bvh", EDGE.replace(".0333", "1") + EDGE_MOTION)).rate == 1.0


@pytest.mark.shared
def test_truncated_real_bvh_at_many_offsets(tmp_path: Path, shared_data: Path) -> None:
    source_path = shared_data / "bvh" / "cmu_18_01.bvh"
    source = source_path.read_bytes()
    full = read_bvh(source_path)
    path = tmp_path / "truncated.bvh"
    offsets = sorted(set(np.linspace(0, len(source) - 1, 60).astype(int).tolist()))
    errors = 0
    for offset in offsets:
        path.write_bytes(source[:offset])
        started = time.monotonic()
        with deadline(5):
            try:
                capture = read_bvh(path)
            except CaptureError as exc:
                assert str(exc).startswith(str(path)) and "\n" not in str(exc)
                errors += 1
            else:  # only a cut inside the very last number keeps the value count
                assert capture.n_frames == full.n_frames
        assert time.monotonic() - started < 2
    assert errors >= len(offsets) - 1


def test_garbage_bytes_named_bvh(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / "garbage.BVH"
    path.write_bytes(rng.integers(0, 256, 30000, dtype=np.uint8).tobytes())
    with deadline(5), pytest.raises(CaptureError) as info:
        read_capture(path)
    assert str(info.value).startswith(str(path))
