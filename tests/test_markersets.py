"""Marker sets: definitions sit on the humanoid's skin, detection picks the right set."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from maaip.data.markersets import (
    MarkerSet,
    builtin_markersets,
    detect_markerset,
    load_markerset,
    split_label,
)
from maaip.errors import MaaipError
from maaip.sim.humanoid import BODY_NAMES, humanoid_model

QTM_44 = (
    "HeadL HeadTop HeadR HeadFront LShoulderTop LShoulderBack LArm LElbowOut LWristOut LWristIn LHandOut "
    "LHandIn RShoulderTop RShoulderBack RArm RElbowOut RWristOut RWristIn RHandOut RHandIn Chest SpineTop "
    "BackL BackR WaistLFront WaistLBack WaistRBack WaistRFront LThigh LKneeOut LShin LAnkleOut LHeelBack "
    "LForefootOut LToeTip LForefootIn RThigh RKneeOut RShin RAnkleOut RHeelBack RForefootOut RToeTip RForefootIn"
).split()
PIG_39 = (
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAK LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA RELB RFRM RWRA "
    "RWRB RFIN LASI RASI LPSI RPSI LTHI LKNE LTIB LANK LHEE LTOE RTHI RKNE RTIB RANK RHEE RTOE"
).split()


def _geom_distance(model: mujoco.MjModel, geom: int, point_in_body: np.ndarray) -> float:
    """Signed distance from a point (body frame) to a sphere, capsule or box geom's surface."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    x = rot.reshape(3, 3).T @ (point_in_body - model.geom_pos[geom])
    size = model.geom_size[geom]
    kind = model.geom_type[geom]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(np.linalg.norm(x) - size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # segment along the geom's z, half-length size[1]
        return float(np.linalg.norm(x - [0.0, 0.0, np.clip(x[2], -size[1], size[1])]) - size[0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        q = np.abs(x) - size
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
    raise AssertionError(f"unexpected geom type {kind}")


def _world_position(model: mujoco.MjModel, data: mujoco.MjData, body: str, offset) -> np.ndarray:
    b = model.body(body).id
    return data.xpos[b] + data.xmat[b].reshape(3, 3) @ np.asarray(offset)


@pytest.mark.parametrize("name", ["qualisys_animation", "plug_in_gait"])
def test_markers_sit_on_the_skin_of_their_body(name: str) -> None:
    model = humanoid_model()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # standing pose
    ms = builtin_markersets()[name]
    for m in ms.markers:
        assert m.body in BODY_NAMES, m
        body = model.body(m.body).id
        own = min(_geom_distance(model, g, np.asarray(m.offset)) for g in range(model.ngeom) if model.geom_bodyid[g] == body)
        # Outside its own body's geoms (a marker sits on the skin), at most 3 cm off it.
        assert 0.003 < own < 0.03, f"{m.name} on {m.body}: {own * 100:.1f} cm from its surface"
        # Not buried in any other body either.
        world = _world_position(model, data, m.body, m.offset)
        for g in range(model.ngeom):
            gb = model.geom_bodyid[g]
            local = data.xmat[gb].reshape(3, 3).T @ (world - data.xpos[gb])
            assert _geom_distance(model, g, local) > 0.0, f"{m.name} is inside geom {model.geom(g).name}"
        # Left markers on the +y side, right ones on -y.
        side = "left" if m.body.startswith("left") or m.segment.startswith("left") else (
            "right" if m.body.startswith("right") or m.segment.startswith("right") else "centre")
        if side == "left":
            assert world[1] > 0.005, m.name
        elif side == "right":
            assert world[1] < -0.005, m.name


def test_builtin_sets_have_the_documented_markers() -> None:
    sets = builtin_markersets()
    qtm = sets["qualisys_animation"]
    assert len(qtm.required()) == 42 and len(qtm.markers) == 50
    assert set(QTM_44) <= set(qtm.names())
    assert sorted(m.name for m in qtm.markers if m.optional) == sorted(
        "LHandIn RHandIn LElbowIn RElbowIn LKneeIn RKneeIn LAnkleIn RAnkleIn".split())
    pig = sets["plug_in_gait"]
    assert pig.names() == PIG_39 or sorted(pig.names()) == sorted(PIG_39)
    assert not any(m.optional for m in pig.markers)
    for ms in sets.values():
        segments = ms.segments()
        assert sum(len(v) for v in segments.values()) == len(ms.markers)
        assert len(segments["head"]) == 4 and len(segments["pelvis"]) == 4
        assert ms.marker(ms.names()[0].lower()).name == ms.names()[0]
    # Mirror symmetry of the QTM set's L/R pairs (y flips; other coordinates may differ by design).
    for m in qtm.markers:
        if m.name.startswith("L") and "R" + m.name[1:] in qtm.names():
            r = qtm.marker("R" + m.name[1:])
            assert r.body == m.body.replace("left", "right")
            assert np.isclose(r.offset[1], -m.offset[1]), m.name


def test_detects_qtm_animation_set_from_44_labels() -> None:
    match = detect_markerset(QTM_44)
    assert match is not None and match.markerset.name == "qualisys_animation"
    assert match.missing_required == [] and match.extras == []
    assert sorted(match.missing_optional) == sorted("LElbowIn RElbowIn LKneeIn RKneeIn LAnkleIn RAnkleIn".split())
    assert match.score == pytest.approx(1.0)
    # Case does not matter.
    assert detect_markerset([label.upper() for label in QTM_44]).markerset.name == "qualisys_animation"


@pytest.mark.parametrize("prefix", ["", "Derrick:", "A_", "Human1_"])
def test_detects_plug_in_gait_with_and_without_prefix(prefix: str) -> None:
    match = detect_markerset([prefix + n for n in PIG_39])
    assert match is not None and match.markerset.name == "plug_in_gait"
    assert len(match.matched) == 39 and match.missing_required == []


def test_partial_and_foreign_label_sets() -> None:
    # 18 of 23 upper-body PiG labels (the dec_int_23markers file): still PiG, with markers missing.
    upper = "LFHD RFHD LSHO RSHO CLAV LELB LUPA1 RELB LASI ASI RWRA LWRA RPALA1 LWRB LBHD RBHD RUPA1 RWRB T10 RASI LPALA1 STRN C7"
    match = detect_markerset(upper.split())
    assert match is not None and match.markerset.name == "plug_in_gait" and "LTOE" in match.missing_required
    assert detect_markerset([f"Marker_{i}" for i in range(1, 55)]) is None
    assert detect_markerset(["L_IAS", "L_IPS", "R_IPS", "R_IAS", "SNJ", "SXS", "TV8", "CV7"]) is None
    assert detect_markerset(["C7", "T8", "FRM", "ACG"]) is None  # one shared name says nothing
    assert detect_markerset([]) is None
    assert split_label("Derrick:C7", {"c7"}) == ("Derrick", "C7")
    assert split_label("L_IAS", {"c7"}) is None


def test_a_complete_set_matches_beside_a_models_virtual_points() -> None:
    """A Nexus-processed Plug-in Gait file: the 39 markers beside the model's bone points
    (PELO, LFEA...) and outputs: 39 of 115 labels, under half, so the set was not detected and
    the actor could not be retargeted. Nearly all of a set present is that set; a few of its
    names among many others still are not."""
    pig = load_markerset("plug_in_gait").names()
    bones = [f"{seg}{axis}" for seg in ("PEL", "LFE", "RFE", "LTI", "RTI", "LFO", "RFO", "LTO", "RTO", "TRX",
                                        "HED", "LCL", "RCL", "LHU", "RHU", "LRA", "RRA", "LHN", "RHN")
             for axis in "OALP"]
    match = detect_markerset(pig + bones)
    assert match is not None and match.markerset.name == "plug_in_gait" and len(match.matched) == 39
    assert detect_markerset(pig[:8] + bones) is None


def test_user_toml_and_errors(tmp_path) -> None:
    good = tmp_path / "mine.toml"
    good.write_text(
        'name = "mine"\ndescription = "two markers"\n'
        '[[marker]]\nname = "A"\nbody = "head"\nsegment = "head"\noffset = [0, 0, 0.26]\n'
        '[[marker]]\nname = "B"\nbody = "pelvis"\noffset = [0.1, 0, 0]\noptional = true\n'
    )
    ms = load_markerset(good)
    assert isinstance(ms, MarkerSet) and ms.names() == ["A", "B"] and ms.marker("b").segment == "pelvis"
    assert load_markerset("plug_in_gait").name == "plug_in_gait"
    assert detect_markerset(["A", "B"], {"mine": ms}).markerset is ms
    bad_cases = {
        "syntax.toml": "name = \n",
        "body.toml": 'name = "x"\n[[marker]]\nname = "A"\nbody = "tail"\noffset = [0, 0, 0]\n',
        "offset.toml": 'name = "x"\n[[marker]]\nname = "A"\nbody = "head"\noffset = [0, 0]\n',
        "empty.toml": 'name = "x"\n',
    }
    for fname, text in bad_cases.items():
        path = tmp_path / fname
        path.write_text(text)
        with pytest.raises(MaaipError, match=fname):
            load_markerset(path)
    with pytest.raises(MaaipError, match="missing.toml"):
        load_markerset(tmp_path / "missing.toml")
    with pytest.raises(MaaipError, match="no_such_set"):
        load_markerset("no_such_set")


@pytest.mark.shared
def test_real_qtm_tsv_detects_animation_set(shared_data) -> None:
    from maaip.data.readers import read_capture

    capture = read_capture(shared_data / "tsv" / "qtm_animation_markerset_44.tsv")
    assert len(capture.labels) == 44
    match = detect_markerset(capture.labels)
    assert match is not None and match.markerset.name == "qualisys_animation" and not match.missing_required
