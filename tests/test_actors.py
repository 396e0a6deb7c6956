"""Actor split: prefixes, SUBJECTS, props that are not people, marker set order, real files."""

from __future__ import annotations

import numpy as np
import pytest

from maaip.data.actors import GENERIC, ActorError, split_actors
from maaip.data.capture import Capture
from maaip.data.markersets import builtin_markersets, load_markerset

QTM = builtin_markersets()["qualisys_animation"]
PIG = builtin_markersets()["plug_in_gait"]


def _capture(labels: list[str], frames: int = 50, seed: int = 0, metadata: dict | None = None) -> Capture:
    rng = np.random.default_rng(seed)
    # People bend: every marker wanders on its own (a few cm), so no group looks rigid.
    positions = rng.normal(size=(1, len(labels), 3)) + np.cumsum(rng.normal(scale=0.01, size=(frames, len(labels), 3)), axis=0)
    return Capture(positions=positions, labels=labels, rate=100.0, source="mem.c3d", metadata=metadata or {})


def test_two_qtm_actors_with_underscore_prefixes_in_set_order() -> None:
    core = [m.name for m in QTM.required()]
    shuffled = list(reversed(core))
    labels = [f"A_{n}" for n in shuffled] + [f"B_{n}" for n in core] + ["A_Extra1"]
    capture = _capture(labels)
    split = split_actors(capture)
    assert [a.name for a in split.actors] == ["A", "B"]
    a, b = split.actors
    assert a.markerset.name == b.markerset.name == "qualisys_animation"
    # Set order, whatever the file order; absent optional markers are dropped and reported.
    assert a.labels == core and b.labels == core
    assert sorted(a.missing) == sorted(m.name for m in QTM.markers if m.optional)
    assert a.extras == ["A_Extra1"]
    i = labels.index("A_HeadTop")
    assert np.array_equal(a.positions[:, a.labels.index("HeadTop")], capture.positions[:, i])
    assert split.unassigned == ["A_Extra1"]


def test_colon_prefixes_subjects_and_props() -> None:
    person = [f"Derrick:{n}" for n in PIG.names()]
    box = [f"box:corner{i}" for i in range(6)]
    capture = _capture(person + box)
    split = split_actors(capture)
    assert [a.name for a in split.actors] == ["Derrick"] and split.objects == ["box"]
    assert len(split.actors[0].labels) == 39
    # SUBJECTS prefixes win over the colon rule (here a prefix without any separator rule).
    subj = _capture([f"P1 {n}" for n in PIG.names()],
                    metadata={"subjects": {"names": ["P1"], "label_prefixes": ["P1 "]}})
    assert [a.name for a in split_actors(subj).actors] == ["P1"]


def test_a_detected_actor_name_can_be_an_hdf5_group(tmp_path) -> None:
    """A subject named "Red/1" made nested groups in takes.h5 (retarget then found no pair),
    one named "." the take's own group (an h5py traceback)."""
    from maaip.data.takes import ActorTake, Clip, Take, read_takes, write_takes

    for subject, name in (("Red/1", "Red-1"), (".", "actor")):
        capture = _capture([f"{subject}:{n}" for n in PIG.names()])
        (actor,) = split_actors(capture).actors
        assert actor.name == name
        clip = Clip(actor.positions.astype(np.float32), 0.0, 100.0)
        write_takes(tmp_path / "t.h5", [Take("t", ["mem.c3d"], ["0" * 64], "c3d", "markers", 100.0, 100.0,
                                             PIG.name, {actor.name: ActorTake(actor.labels, PIG.name, [clip])})])
        assert list(read_takes(tmp_path / "t.h5")[0].actors) == [name]


def test_generic_fallback_skips_rigid_props() -> None:
    t = 60
    rng = np.random.default_rng(1)
    cloud = rng.normal(size=(5, 3))
    shift = np.cumsum(rng.normal(scale=0.01, size=(t, 1, 3)), axis=0)
    prop = cloud[None] + shift  # moves, but as one rigid piece
    person = _capture([f"Daphnee:M{i}" for i in range(8)], frames=t)
    positions = np.concatenate([prop, person.positions], axis=1)
    labels = [f"boite:c{i}" for i in range(5)] + person.labels
    split = split_actors(Capture(positions=positions, labels=labels, rate=100.0, source="mem.c3d"))
    assert [a.name for a in split.actors] == ["Daphnee"] and split.objects == ["boite"]
    assert split.actors[0].markerset is None and split.actors[0].markerset_name == GENERIC
    assert split.actors[0].labels == [f"Daphnee:M{i}" for i in range(8)]  # file spelling and order
    # A single unprefixed foreign set is one generic actor.
    single = split_actors(_capture([f"Marker_{i}" for i in range(10)]))
    assert [a.name for a in single.actors] == ["actor"] and single.actors[0].markerset is None


def test_forced_markerset_and_manifest_actors() -> None:
    labels = [f"Human1:{n}" for n in PIG.names()] + [f"Human2:{n}" for n in PIG.names()]
    capture = _capture(labels)
    with pytest.raises(ActorError, match="mem.c3d.*qualisys_animation"):
        split_actors(capture, load_markerset("qualisys_animation"))
    assert len(split_actors(capture, load_markerset("plug_in_gait")).actors) == 2
    picked = split_actors(capture, actors=[("second", "Human2:")])
    assert [a.name for a in picked.actors] == ["second"] and picked.objects == ["Human1"]
    assert picked.actors[0].columns == list(range(39, 78))
    renamed = split_actors(capture, actors=[("red", None), ("blue", None)])
    assert [a.name for a in renamed.actors] == ["red", "blue"]
    with pytest.raises(ActorError, match="no labels with actor prefix"):
        split_actors(capture, actors=[("x", "Nobody:")])
    with pytest.raises(ActorError, match="3 actor names"):
        split_actors(capture, actors=[("a", None), ("b", None), ("c", None)])


@pytest.mark.shared
def test_real_two_actor_tennis_file(shared_data) -> None:
    from maaip.data.readers import read_capture

    capture = read_capture(shared_data / "c3d" / "two_actors" / "kinematics_tennis_serve_2players.c3d")
    split = split_actors(capture)
    assert [a.name for a in split.actors] == ["Derrick", "Viktor"]
    for actor in split.actors:
        assert actor.markerset.name == "plug_in_gait" and len(actor.labels) == 39 and not actor.missing
        assert actor.positions.shape == (599, 39, 3)
    # The two serves are ~2.9 m apart.
    gap = np.nanmean(split.actors[0].positions[:, :, :2], axis=(0, 1)) - np.nanmean(split.actors[1].positions[:, :, :2], axis=(0, 1))
    assert 2.0 < np.linalg.norm(gap) < 4.0


@pytest.mark.shared
def test_real_vicon_box_is_not_an_actor(shared_data) -> None:
    from maaip.data.readers import read_capture

    capture = read_capture(shared_data / "c3d" / "vicon" / "Vicon.c3d")
    split = split_actors(capture)
    assert "boite" in split.objects
    assert [a.name for a in split.actors] == ["Daphnee"]
    assert not any(label.startswith("boite:") for a in split.actors for label in a.labels)
