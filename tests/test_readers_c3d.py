"""C3D reader: every real file, the encodings matrix, residuals, units, labels, events, subjects,
up axis, integer wrap, header/parameter disagreements, the ezc3d fallback and bad inputs."""

from __future__ import annotations

import os
import struct
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from maaip.data.capture import CaptureError
from maaip.data.readers import c3d as c3d_module
from maaip.data.readers import read_capture, read_c3d
from maaip.data.readers.c3d import int_wrap_flags
from timeouts import deadline




# ---------------------------------------------------------------------------------------------
# A minimal, independent C3D writer (Intel processor) for synthetic edge cases.


def _param_entry(group_id: int, name: str, kind: int, dims: list[int], data: bytes) -> bytes:
    body = struct.pack("<bB", kind, len(dims)) + bytes(dims) + data + b"\x00"  # no description
    head = struct.pack("<bb", len(name), group_id) + name.encode()
    return head + struct.pack("<h", len(body) + 2) + body


def _group_entry(group_id: int, name: str) -> bytes:
    body = b"\x00"
    return struct.pack("<bb", len(name), -group_id) + name.encode() + struct.pack("<h", len(body) + 2) + body


def _chars(values: list[str]) -> tuple[int, list[int], bytes]:
    width = max(1, max((len(v) for v in values), default=0))
    return -1, [width, len(values)], b"".join(v.ljust(width).encode() for v in values)


def _ints(values: list[int]) -> tuple[int, list[int], bytes]:
    return 2, [len(values)], struct.pack(f"<{len(values)}h", *values)


def _floats(values: np.ndarray) -> tuple[int, list[int], bytes]:
    arr = np.asarray(values, dtype="<f4")
    dims = list(arr.shape[::-1])  # C3D is column-major: first dimension varies fastest
    return 4, dims, arr.tobytes()


def write_c3d(
    path: Path,
    xyz: np.ndarray,
    *,
    labels: list[str] | None = None,
    fourth: np.ndarray | None = None,
    scale: float = -0.1,
    rate: float = 100.0,
    units: str = "mm",
    first_frame: int = 1,
    y_screen: str | None = None,
    events: list[tuple[str, float, str]] | None = None,
    subjects: tuple[list[str], list[str]] | None = None,
    header_rate: float | None = None,
    header_scale: float | None = None,
    point_lists: dict[str, list[str]] | None = None,
) -> Path:
    """Write (T, M, 3) points. ``fourth`` is the raw 4th word (residual byte | camera byte << 8,
    negative = invalid); scale < 0 stores floats, > 0 int16 quanta of |scale|."""
    n_frames, n_points, _ = xyz.shape
    labels = labels or [f"M{i:03d}" for i in range(n_points)]
    if fourth is None:
        fourth = np.full((n_frames, n_points), 2 | (3 << 8), dtype=np.int64)
    groups = {1: "POINT", 2: "TRIAL", 3: "EVENT", 4: "SUBJECTS"}
    params: list[tuple[int, str, tuple[int, list[int], bytes]]] = [
        (1, "USED", _ints([n_points])),
        (1, "SCALE", (4, [], struct.pack("<f", scale))),
        (1, "RATE", (4, [], struct.pack("<f", rate))),
        # POINT:FRAMES is an unsigned 16-bit count; longer takes add POINT:LONG_FRAMES (float).
        (1, "FRAMES", (2, [1], struct.pack("<H", min(n_frames, 65535)))),
        (1, "UNITS", _chars([units])),
        (1, "DESCRIPTIONS", _chars(labels[:255])),
    ]
    if n_frames > 65535:
        params.append((1, "LONG_FRAMES", (4, [1], struct.pack("<f", n_frames))))
    for start in range(0, n_points, 255):
        key = "LABELS" if start == 0 else f"LABELS{start // 255 + 1}"
        params.append((1, key, _chars(labels[start:start + 255])))
    if y_screen is not None:
        params += [(1, "X_SCREEN", _chars(["+X"])), (1, "Y_SCREEN", _chars([y_screen]))]
    for key, names in (point_lists or {}).items():  # POINT:ANGLES, FORCES... (a model's outputs)
        params.append((1, key, _chars(names)))
    if events:
        times = np.array([[0.0, e[1]] for e in events])  # (N, 2): minutes, seconds
        params += [(3, "USED", _ints([len(events)])), (3, "LABELS", _chars([e[0] for e in events])),
                   (3, "CONTEXTS", _chars([e[2] for e in events])), (3, "TIMES", _floats(times))]
    if subjects:
        params += [(4, "USED", _ints([len(subjects[0])])), (4, "NAMES", _chars(subjects[0])),
                   (4, "LABEL_PREFIXES", _chars(subjects[1]))]
    section = b"".join(_group_entry(g, n) for g, n in groups.items())
    section += b"".join(_param_entry(g, name, *spec) for g, name, spec in params)
    n_blocks = (4 + len(section) + 2 + 511) // 512
    section = struct.pack("<BBBB", 1, 0x50, n_blocks, 84) + section
    section = section.ljust(512 * n_blocks, b"\x00")
    data_block = 2 + n_blocks

    header = bytearray(512)
    header[0], header[1] = 2, 0x50
    last_frame = min(first_frame + n_frames - 1, 65535)  # the header's frame numbers are 16-bit
    struct.pack_into("<HHHHH", header, 2, n_points, 0, first_frame, last_frame, 10)
    struct.pack_into("<f", header, 12, scale if header_scale is None else header_scale)
    struct.pack_into("<HH", header, 16, data_block, 0)
    struct.pack_into("<f", header, 20, rate if header_rate is None else header_rate)

    if scale < 0:
        words = np.concatenate([xyz, fourth[..., None].astype(np.float64)], axis=2).astype("<f4")
    else:
        quanta = np.round(xyz / scale).astype(np.int64)
        quanta = (quanta + 32768) % 65536 - 32768  # int16 storage wraps around
        words = np.concatenate([quanta, fourth[..., None]], axis=2).astype("<i2")
    data = words.tobytes()
    data = data.ljust(-(-len(data) // 512) * 512, b"\x00")
    path.write_bytes(bytes(header) + section + data)
    return path


def _walk_points(n_frames: int, n_points: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.uniform([-500, -500, 100], [500, 500, 1800], size=(n_points, 3))
    t = np.arange(n_frames)[:, None, None] / 100.0
    return base[None] + 50.0 * np.sin(2 * np.pi * 0.7 * t + np.arange(3))


# ---------------------------------------------------------------------------------------------
# Real files


def _c3d_files(root: Path) -> list[Path]:
    return sorted(p for p in (root / "c3d").rglob("*") if p.suffix.lower() == ".c3d")


@pytest.mark.shared
def test_every_real_c3d_reads_or_fails_cleanly(shared_data: Path) -> None:
    files = _c3d_files(shared_data)
    assert len(files) >= 20
    for path in files:
        with deadline(20):
            if path.parent.name == "bad":
                with pytest.raises(CaptureError) as info:
                    read_capture(path)
                message = str(info.value)
                assert message.startswith(str(path)) and "\n" not in message
                continue
            capture = read_capture(path)
        assert capture.format == "c3d" and capture.source == str(path)
        assert capture.n_frames > 0 and capture.n_points > 0
        assert len(set(capture.labels)) == capture.n_points
        assert capture.rate > 0
        assert capture.valid.any()
        assert capture.flags["int_wrap"].shape == capture.valid.shape
        # Invalid samples are NaN in every coordinate and in the residual.
        assert np.isnan(capture.positions[~capture.valid]).all()
        if capture.residuals is not None:
            assert np.isnan(capture.residuals[~capture.valid]).all()
            assert (capture.residuals[capture.valid] >= 0).all()
        # Metres: real captures span less than 20 m; no exact (0, 0, 0) sample survives.
        assert np.nanmax(np.abs(capture.positions)) < 20.0
        assert not (capture.positions == 0.0).all(axis=2).any()


@pytest.mark.shared
def test_qtm_labels_given_to_several_parts_are_joined(shared_data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """duplicate_labels.c3d (QTM): 12 labels name 2-5 points each, never two valid at one frame.
    Read, each is one marker whose samples are its parts' samples (it was 48 points with
    'TEMPD_2'-like names, 26 % valid; the markers hold 57 % of their frames)."""
    path = shared_data / "c3d" / "qualisys" / "duplicate_labels.c3d"
    joined = read_c3d(path)
    with monkeypatch.context() as patch:
        patch.setattr(c3d_module, "join_label_fragments", lambda capture: capture)
        parts = read_c3d(path)
    assert parts.n_points == 48 and joined.n_points == 22 and len(joined.metadata["joined_labels"]) == 12
    assert not any("_" in label[-2:] for label in joined.labels) and "duplicate_labels" not in joined.metadata
    for label, count in joined.metadata["joined_labels"].items():
        columns = [parts.labels.index(label)] + [parts.labels.index(f"{label}_{k}") for k in range(2, count + 1)]
        union = np.nansum(np.where(parts.valid[:, columns, None], parts.positions[:, columns], 0.0), axis=1)
        seen = parts.valid[:, columns].any(axis=1)
        mine = joined.labels.index(label)
        np.testing.assert_array_equal(joined.valid[:, mine], seen)
        np.testing.assert_array_equal(joined.positions[seen, mine], union[seen])
    assert joined.valid.mean() == pytest.approx(0.571, abs=0.001) and parts.valid.mean() < 0.27


def _encoding_groups(shared_data: Path) -> dict[str, list[Path]]:
    folder = shared_data / "c3d" / "encodings"
    return {
        "Eb015": sorted(folder.glob("Eb015*.c3d")),
        "trial36": sorted(folder.glob("*_int.c3d")) + sorted(folder.glob("*_real.c3d")),
    }


@pytest.mark.shared
def test_encodings_matrix_agrees_within_the_scale_quantum(shared_data: Path) -> None:
    groups = _encoding_groups(shared_data)
    assert sum(len(v) for v in groups.values()) == 12
    for name, files in groups.items():
        assert len(files) == 6, name
        captures = [read_c3d(p) for p in files]
        assert {c.metadata["processor"] for c in captures} == {"intel", "dec", "mips"}
        assert {c.metadata["storage"] for c in captures} == {"int", "float"}
        reference = captures[0]
        quantum_m = abs(reference.metadata["scale"]) * 1e-3  # POINT:SCALE is in mm here
        for path, capture in zip(files, captures):
            assert capture.labels == reference.labels, path.name
            assert capture.rate == reference.rate and capture.n_frames == reference.n_frames
            np.testing.assert_array_equal(capture.valid, reference.valid, err_msg=path.name)
            diff = np.abs(capture.positions - reference.positions)[reference.valid]
            # pc_int and sgi_int differ from the real-valued files by one quantum at 59 values
            # (the writer truncated instead of rounding); nothing differs by more.
            assert diff.max() <= quantum_m * (1 + 1e-6), (path.name, diff.max(), quantum_m)
            # Same events at the same times (dec_int's header lists one event fewer: the file's doing).
            times = dict(max(captures, key=lambda c: len(c.events)).events)
            assert len(capture.events) >= len(reference.events) - 1 and capture.events
            for label, t in capture.events:
                assert t == pytest.approx(times[label], abs=1e-4), (path.name, label)
        # The comparison is not vacuous: the trial moves by far more than a quantum.
        assert np.nanmax(np.nanstd(reference.positions, axis=0)) > 100 * quantum_m


@pytest.mark.shared
def test_vectorised_decode_matches_pyc3d_read_frames(shared_data: Path) -> None:
    """Our numpy decode of the point block equals py-c3d's own per-frame decode."""
    for path in _c3d_files(shared_data):
        if path.parent.name == "bad":
            continue
        size = path.stat().st_size
        processor = c3d_module._precheck(str(path), size)
        endian = ">" if processor == 86 else "<"
        with open(path, "rb") as handle:
            reader = c3d_module._PyC3DReader(handle)
            declared = c3d_module._declared_frames(reader, endian)
            layout = c3d_module._choose_layout(str(path), reader, declared, size, [])
            n_frames = c3d_module._frames_in_file(str(path), handle, reader, layout, declared, size, [])
            reader.frames_to_read = n_frames
            xyz, residual = reader.read_points(n_frames, layout, str(path))
            with _no_warnings_check():
                frames = [f[:, :4].astype(np.float64) for _, f, _ in
                          reader.read_frames(copy=True, analog_transform=False, check_nan=True)]
        reference = np.stack(frames)
        assert reference.shape[:2] == xyz.shape[:2], path.name
        valid = reference[..., 3] >= 0
        np.testing.assert_array_equal(residual >= 0, valid, err_msg=path.name)
        np.testing.assert_allclose(xyz[valid], reference[..., :3][valid], rtol=1e-6, atol=1e-4,
                                   err_msg=path.name)
        np.testing.assert_allclose(residual[valid], reference[..., 3][valid], rtol=1e-6, atol=1e-6)


@contextmanager
def _no_warnings_check() -> Iterator[None]:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


@pytest.mark.shared
def test_qualisys_residuals_in_millimetre_range(shared_data: Path) -> None:
    capture = read_c3d(shared_data / "c3d" / "qualisys" / "Qualisys.c3d")
    assert capture.metadata["manufacturer"] and "qualisys" in capture.metadata["manufacturer"].lower()
    residuals = capture.residuals[capture.valid]
    assert residuals.size > 0
    assert residuals.min() >= 0.0 and residuals.max() <= 0.005  # 0-5 mm, in metres
    assert residuals.max() > 0.001 and np.median(residuals) > 0.0  # not ezc3d's all-zero output
    assert capture.rate == 200.0 and capture.n_frames == 340 and capture.n_points == 55
    # Z-up (Y_SCREEN is "-Z" in QTM files, and +Z is up): gait markers between floor and ~1.8 m.
    z = capture.positions[..., 2]
    assert np.nanmin(z) > -0.05 and 1.0 < np.nanmax(z) < 2.0
    # EVENTS: gait events, within the capture, as seconds from its first sample.
    assert len(capture.events) >= 4
    duration = capture.n_frames / capture.rate
    assert all(0.0 <= t <= duration for _, t in capture.events)
    assert {label for label, _ in capture.events} >= {"LHS", "RHS"}


@pytest.mark.shared
def test_units_mm_and_m_files(shared_data: Path) -> None:
    tennis = read_c3d(shared_data / "c3d" / "two_actors" / "kinematics_tennis_serve_2players.c3d")
    vicon = read_c3d(shared_data / "c3d" / "vicon" / "Vicon.c3d")
    assert tennis.metadata["units"] == "m" and vicon.metadata["units"] == "mm"
    for capture in (tennis, vicon):
        z = capture.positions[..., 2]
        assert np.nanmin(z) > -0.1 and 0.5 < np.nanmax(z) < 2.6  # people, in metres, z-up
    # Overriding the unit scales the data.
    as_mm = read_c3d(shared_data / "c3d" / "two_actors" / "kinematics_tennis_serve_2players.c3d", units="mm")
    np.testing.assert_allclose(as_mm.positions, tennis.positions * 1e-3, equal_nan=True)


@pytest.mark.shared
def test_subjects_group_kept_for_the_actor_splitter(shared_data: Path) -> None:
    capture = read_c3d(shared_data / "c3d" / "vicon" / "Vicon.c3d")
    subjects = capture.metadata["subjects"]
    assert subjects["names"] == ["boite", "Daphnee"]
    assert subjects["label_prefixes"] == ["boite:", "Daphnee:"]
    assert any(label.startswith("Daphnee:") for label in capture.labels)


# ---------------------------------------------------------------------------------------------
# Synthetic edge cases


def test_units_parameter_m_vs_mm(tmp_path: Path) -> None:
    xyz_mm = _walk_points(50, 4)
    a = read_c3d(write_c3d(tmp_path / "mm.c3d", xyz_mm, units="mm"))
    b = read_c3d(write_c3d(tmp_path / "m.c3d", xyz_mm / 1000.0, units="m", scale=-0.001))
    np.testing.assert_allclose(a.positions, xyz_mm / 1000.0, rtol=1e-6)
    np.testing.assert_allclose(b.positions, a.positions, rtol=1e-6)
    assert a.metadata["units"] == "mm" and b.metadata["units"] == "m"


def test_labels2_extends_labels_beyond_255(tmp_path: Path) -> None:
    labels = [f"P{i:03d}" for i in range(300)]
    capture = read_c3d(write_c3d(tmp_path / "many.c3d", _walk_points(5, 300), labels=labels))
    assert capture.labels == labels


def test_a_label_given_to_several_trajectory_parts_is_one_marker(tmp_path: Path) -> None:
    """QTM writes a point per labelled part: "LHand" split in two parts that are never seen at
    once and meet where the marker was is one trajectory; "RHand" seen twice at once is two
    markers, as is "Head" whose second part starts 40 cm from where the first ended (40 m/s)."""
    truth = _walk_points(20, 3)
    xyz = np.full((20, 6, 3), np.nan)
    fourth = np.full((20, 6), -1, dtype=np.int64)  # negative: invalid
    parts = {0: range(0, 8), 1: range(10, 20),   # LHand, 2 frames missing between its parts
             2: range(0, 12), 3: range(8, 20),    # RHand twice at frames 8-11
             4: range(0, 10), 5: range(10, 20)}   # Head, second part 40 cm away
    for column, frames in parts.items():
        xyz[list(frames), column] = truth[list(frames), column // 2]
        fourth[list(frames), column] = (column + 1) | (3 << 8)
    xyz[10:, 5] += [400.0, 0.0, 0.0]
    labels = ["LHand", "LHand", "RHand", "RHand", "Head", "Head"]
    capture = read_c3d(write_c3d(tmp_path / "parts.c3d", xyz, labels=labels, fourth=fourth))
    assert capture.labels == ["LHand", "RHand", "RHand_2", "Head", "Head_2"]
    hand = capture.positions[:, 0]
    frames = [*range(8), *range(10, 20)]
    np.testing.assert_allclose(hand[frames], truth[frames, 0] / 1000.0, atol=1e-6)
    assert np.isnan(hand[8:10]).all()
    np.testing.assert_allclose(capture.residuals[frames, 0] / 0.1e-3, [1] * 8 + [2] * 10)  # each part's own
    assert capture.metadata["joined_labels"] == {"LHand": 2}
    assert capture.metadata["duplicate_labels"] == {"RHand": [1, 2], "Head": [3, 4]}  # columns of the result
    assert capture.flags["int_wrap"].shape == (20, 5)
    assert any("1 label given to several trajectory parts: each joined" in n for n in capture.metadata["notes"])


def test_a_c3d_without_points_is_not_marker_data(tmp_path: Path) -> None:
    """An analog-only C3D (a force-plate trial) reads as NotMarkerData, which ingest skips in a
    folder (tests/test_ingest.py), naming what the file lacks."""
    from maaip.data.capture import NotMarkerData

    with pytest.raises(NotMarkerData, match="C3D holds no 3D points .*analog or force-plate data only"):
        read_c3d(write_c3d(tmp_path / "plates.c3d", np.zeros((5, 0, 3))))


@pytest.mark.parametrize("reader", ["py-c3d", "ezc3d"])
def test_a_models_outputs_stored_as_points_are_not_markers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           reader: str) -> None:
    """Plug-in Gait writes its angles, forces, moments and powers as points that POINT:ANGLES...
    name; read as markers they were degrees and newtons in millimetres, and 4 such points on 3
    markers made the set's share of the labels too small to detect it."""
    if reader == "ezc3d":
        monkeypatch.setattr(c3d_module, "_read_pyc3d", _failing_pyc3d)
    labels = ["Pat:LKNE", "Pat:LANK", "Pat:LHEE", "Pat:LKneeAngles", "Pat:LHipAngles", "Pat:LKneeMoment",
              "Pat:LHipPower"]
    capture = read_c3d(write_c3d(tmp_path / "pig.c3d", _walk_points(10, 7), labels=labels, point_lists={
        "ANGLES": ["Pat:LKneeAngles", "Pat:LHipAngles"], "MOMENTS": ["Pat:LKneeMoment"], "POWERS": ["Pat:LHipPower"]}))
    assert capture.metadata["reader"] == reader
    assert capture.labels == ["Pat:LKNE", "Pat:LANK", "Pat:LHEE"] and capture.n_points == 3
    np.testing.assert_allclose(capture.positions, _walk_points(10, 7)[:, :3] / 1000.0, rtol=1e-6)
    assert capture.flags["int_wrap"].shape == (10, 3)
    assert ("4 modelled outputs left out (angles, forces, moments, powers: not marker positions; "
            "Pat:LKneeAngles, Pat:LHipAngles, Pat:LKneeMoment, ...)") in capture.metadata["notes"]


def test_invalid_samples_and_residuals_in_metres(tmp_path: Path) -> None:
    xyz = _walk_points(10, 4)
    fourth = np.full((10, 4), 5 | (7 << 8), dtype=np.int64)  # residual byte 5, camera mask 7
    fourth[2, 0] = -1  # negative residual word: invalid
    xyz[3, 1] = np.nan  # NaN coordinate: invalid
    xyz[4, 2] = 0.0  # exactly (0, 0, 0): invalid
    xyz[5, 3, 0] = 0.0  # one zero coordinate is a real value
    capture = read_c3d(write_c3d(tmp_path / "gaps.c3d", xyz, fourth=fourth, scale=-0.1))
    invalid = {(2, 0), (3, 1), (4, 2)}
    for t in range(10):
        for m in range(4):
            assert capture.valid[t, m] == ((t, m) not in invalid)
            if (t, m) in invalid:
                assert np.isnan(capture.residuals[t, m]) and np.isnan(capture.positions[t, m]).all()
            else:
                assert capture.residuals[t, m] == pytest.approx(5 * 0.1e-3)  # byte x |scale| mm, in m


def test_events_and_first_frame(tmp_path: Path) -> None:
    # C3D event times count from frame 1 of the recording; this capture starts at frame 101.
    path = write_c3d(tmp_path / "ev.c3d", _walk_points(200, 3), rate=100.0, first_frame=101,
                     events=[("Foot Off", 2.25, "Right"), ("Foot Strike", 1.5, "Left")])
    capture = read_c3d(path)
    assert capture.first_frame == 101
    assert capture.events == [("Foot Strike", pytest.approx(0.5)), ("Foot Off", pytest.approx(1.25))]
    assert capture.metadata["event_contexts"] == ["Left", "Right"]  # aligned with the sorted events
    assert capture.metadata["event_times_file"] == pytest.approx([1.5, 2.25])


def test_subjects_group_synthetic(tmp_path: Path) -> None:
    labels = ["A:HeadL", "A:HeadR", "B:HeadL", "B:HeadR"]
    path = write_c3d(tmp_path / "subj.c3d", _walk_points(5, 4), labels=labels,
                     subjects=(["A", "B"], ["A:", "B:"]))
    capture = read_c3d(path)
    assert capture.metadata["subjects"] == {"names": ["A", "B"], "label_prefixes": ["A:", "B:"]}


def test_y_screen_y_up_is_turned_to_z_up(tmp_path: Path) -> None:
    xyz = _walk_points(20, 5)
    y_up = np.stack([xyz[..., 0], xyz[..., 2], -xyz[..., 1]], axis=-1)  # file y = world z
    capture = read_c3d(write_c3d(tmp_path / "yup.c3d", y_up, y_screen="+Y"))
    np.testing.assert_allclose(capture.positions, xyz / 1000.0, rtol=1e-5, atol=1e-6)
    assert capture.metadata["up_axis"] == "y"
    z_up = read_c3d(write_c3d(tmp_path / "zup.c3d", xyz, y_screen="+Z"))
    np.testing.assert_allclose(z_up.positions, xyz / 1000.0, rtol=1e-5, atol=1e-6)
    forced = read_c3d(tmp_path / "yup.c3d", up_axis="z")
    np.testing.assert_allclose(forced.positions, y_up / 1000.0, rtol=1e-5, atol=1e-6)


def test_integer_wrap_is_flagged(tmp_path: Path) -> None:
    n = 60
    xyz = np.tile(np.array([[1000.0, 200.0, 900.0], [-400.0, 300.0, 1200.0]]), (n, 1, 1))
    xyz[:, 0, 0] = np.linspace(3260.0, 3290.0, n)  # crosses 32767 x 0.1 mm = 3276.7 mm
    capture = read_c3d(write_c3d(tmp_path / "wrap.c3d", xyz, scale=0.1))
    assert capture.metadata["storage"] == "int"
    crossed = xyz[:, 0, 0] > 3276.7
    np.testing.assert_array_equal(capture.flags["int_wrap"][:, 0], crossed)
    assert not capture.flags["int_wrap"][:, 1].any()
    # The stored value jumped by about 2 x 32767 x scale.
    jump = np.abs(np.diff(capture.positions[:, 0, 0])).max()
    assert jump == pytest.approx(2 * 32767 * 0.1e-3, rel=0.01)


def test_int_wrap_flags_wrap_back_and_gaps() -> None:
    scale = 1.0
    x = np.array([0.0, 30000, -32000, -31000, 32000, 31000, 30000])[:, None]
    xyz = np.concatenate([x, np.zeros_like(x), np.ones_like(x)], axis=1)[:, None, :]
    invalid = np.zeros((7, 1), dtype=bool)
    flags = int_wrap_flags(xyz, invalid, scale)[:, 0]
    np.testing.assert_array_equal(flags, [False, False, True, True, False, False, False])
    invalid[3] = True  # a gap ends the run: the next run starts unwrapped
    flags = int_wrap_flags(xyz, invalid, scale)[:, 0]
    np.testing.assert_array_equal(flags, [False, False, True, False, False, False, False])


def test_take_longer_than_65535_frames(tmp_path: Path) -> None:
    xyz = _walk_points(70000, 2)
    capture = read_c3d(write_c3d(tmp_path / "long.c3d", xyz, rate=200.0))
    assert capture.n_frames == 70000
    np.testing.assert_allclose(capture.positions[-1], xyz[-1] / 1000.0, rtol=1e-6)


def test_header_parameter_disagreement_is_tolerated(tmp_path: Path) -> None:
    xyz = _walk_points(30, 3)
    good = read_c3d(write_c3d(tmp_path / "good.c3d", xyz))
    odd = read_c3d(write_c3d(tmp_path / "odd.c3d", xyz, header_rate=60.0, header_scale=-1.0))
    np.testing.assert_array_equal(odd.positions, good.positions)
    assert odd.rate == 100.0  # POINT:RATE wins
    notes = " ".join(odd.metadata["notes"])
    assert "frame rate" in notes and "scale factor" in notes


@pytest.mark.shared
def test_real_file_with_disagreeing_header(tmp_path: Path, shared_data: Path) -> None:
    source = (shared_data / "c3d" / "encodings" / "pc_real.c3d").read_bytes()
    patched = bytearray(source)
    struct.pack_into("<f", patched, 20, 123.0)  # header frame rate
    path = tmp_path / "pc_real_patched.c3d"
    path.write_bytes(bytes(patched))
    reference = read_c3d(shared_data / "c3d" / "encodings" / "pc_real.c3d")
    capture = read_c3d(path)
    assert capture.metadata["reader"] == "py-c3d"
    np.testing.assert_array_equal(capture.positions, reference.positions)
    assert capture.rate == reference.rate == 50.0


# ---------------------------------------------------------------------------------------------
# ezc3d fallback, isolated in a subprocess


@pytest.mark.shared
def test_ezc3d_worker_matches_pyc3d(shared_data: Path) -> None:
    path = shared_data / "c3d" / "qualisys" / "Qualisys.c3d"
    size = path.stat().st_size
    raw = c3d_module._read_ezc3d(str(path), size, c3d_module._precheck(str(path), size))
    capture = c3d_module._to_capture(raw, str(path), None, None, None)
    reference = read_c3d(path)
    assert capture.metadata["reader"] == "ezc3d" and capture.residuals is None  # its residuals are wrong
    assert capture.labels == reference.labels and capture.first_frame == reference.first_frame
    np.testing.assert_allclose(capture.positions, reference.positions, atol=1e-6, equal_nan=True)
    assert [e[0] for e in capture.events] == [e[0] for e in reference.events]
    np.testing.assert_allclose([e[1] for e in capture.events], [e[1] for e in reference.events], atol=1e-5)


def _failing_pyc3d(*args: object) -> None:
    raise ValueError("forced py-c3d failure")


def test_fallback_is_used_when_pyc3d_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    xyz = _walk_points(20, 3)
    path = write_c3d(tmp_path / "f.c3d", xyz, labels=["A", "B", "C"])
    monkeypatch.setattr(c3d_module, "_read_pyc3d", _failing_pyc3d)
    capture = read_c3d(path)
    assert capture.metadata["reader"] == "ezc3d"
    assert capture.labels == ["A", "B", "C"]
    np.testing.assert_allclose(capture.positions, xyz / 1000.0, rtol=1e-5)
    assert any("forced py-c3d failure" in note for note in capture.metadata["notes"])


@pytest.mark.parametrize("behaviour, expected", [
    ("import os, signal; os.kill(os.getpid(), signal.SIGSEGV)", "crashed (SIGSEGV)"),
    ("import time; time.sleep(60)", "timed out"),
    ("import sys; print('boom', file=sys.stderr); sys.exit(3)", "ezc3d: boom"),
])
def test_worker_crash_or_hang_is_a_clean_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               behaviour: str, expected: str) -> None:
    worker = tmp_path / "worker.py"
    worker.write_text(behaviour + "\n")
    path = write_c3d(tmp_path / "w.c3d", _walk_points(5, 2))
    monkeypatch.setattr(c3d_module, "_read_pyc3d", _failing_pyc3d)
    monkeypatch.setattr(c3d_module, "_WORKER_SCRIPT", worker)
    monkeypatch.setattr(c3d_module, "WORKER_BASE_TIMEOUT_S", 1.0)
    started = time.monotonic()
    with deadline(10), pytest.raises(CaptureError) as info:
        read_c3d(path)
    assert time.monotonic() - started < 5
    message = str(info.value)
    assert message.startswith(str(path)) and expected in message and "\n" not in message


# ---------------------------------------------------------------------------------------------
# Bad inputs: clean CaptureError within seconds, never a hang or a crash


@pytest.mark.shared
def test_truncated_real_c3d_at_many_offsets(tmp_path: Path, shared_data: Path) -> None:
    source_path = shared_data / "c3d" / "qualisys" / "Qualisys.c3d"
    source = source_path.read_bytes()
    full = read_c3d(source_path)
    offsets = sorted(set(np.linspace(0, len(source) - 1, 48).astype(int).tolist()
                         + [1, 4, 511, 512, 515, 1024, 2000, 5000]))
    path = tmp_path / "truncated.c3d"
    errors = 0
    for offset in offsets:
        path.write_bytes(source[:offset])
        started = time.monotonic()
        with deadline(10):
            try:
                capture = read_c3d(path)
            except CaptureError as exc:
                message = str(exc)
                assert message.startswith(str(path)) and "\n" not in message, message
                errors += 1
            else:
                # Only a cut in the final zero padding, or exactly on a frame boundary, reads:
                # the complete frames before it, a short read flagged in the notes.
                assert capture.n_frames <= full.n_frames
                if capture.n_frames < full.n_frames:
                    assert any("declared frames" in note for note in capture.metadata["notes"])
                else:
                    assert source[offset:].strip(b"\x00") == b"", offset
                np.testing.assert_array_equal(capture.positions, full.positions[:capture.n_frames])
        assert time.monotonic() - started < 5, offset
    assert errors >= len(offsets) - 2


def test_zero_length_and_garbage_c3d(tmp_path: Path) -> None:
    empty = tmp_path / "empty.c3d"
    empty.write_bytes(b"")
    rng = np.random.default_rng(7)
    cases = [empty]
    for i in range(6):
        data = bytearray(rng.integers(0, 256, 4096 * (i + 1), dtype=np.uint8).tobytes())
        if i >= 2:  # past our magic-byte check, so the libraries see it
            data[0], data[1], data[512 + 2], data[512 + 3] = 2, 0x50, 2, 84
        if i >= 4:
            struct.pack_into("<H", data, 16, 4)  # plausible data block
        path = tmp_path / f"garbage{i}.c3d"
        path.write_bytes(bytes(data))
        cases.append(path)
    text = tmp_path / "text.C3D"
    text.write_text("this is not a motion capture\n" * 40)
    cases.append(text)
    for path in cases:
        started = time.monotonic()
        with deadline(15), pytest.raises(CaptureError) as info:
            read_capture(path)
        assert time.monotonic() - started < 10
        message = str(info.value)
        assert message.startswith(str(path)) and "\n" not in message


@pytest.mark.shared
def test_bad_parameter_section_in_a_subprocess(shared_data: Path) -> None:
    """The file that segfaults ezc3d: the reader survives, and so does a fresh interpreter."""
    import subprocess

    path = shared_data / "c3d" / "bad" / "bad_parameter_section.c3d"
    code = ("import sys\nfrom maaip.data.readers import read_c3d\nfrom maaip.data.capture import CaptureError\n"
            "try:\n    read_c3d(sys.argv[1])\nexcept CaptureError as e:\n    print('CLEAN', e)\n")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("CLEAN " + str(path))
