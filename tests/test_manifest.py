"""captures.toml manifests and input discovery."""

from __future__ import annotations

from pathlib import Path

import pytest

from maaip.data.manifest import ActorSpec, ManifestError, TakeSpec, discover_inputs, load_manifest
from maaip.data.readers import read_capture
from maaip.errors import MaaipError


def _touch(root: Path, *names: str) -> None:
    for name in names:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")


def _manifest(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "captures.toml"
    path.write_text(text)
    return path


def test_no_manifest_one_take_per_file_by_extension(tmp_path: Path) -> None:
    _touch(tmp_path, "a.c3d", "sub/b.TSV", "sub/deeper/c.BvH", "notes.txt", ".hidden/x.c3d")
    takes = discover_inputs([tmp_path])
    assert [(t.name, t.format) for t in takes] == [("a", "c3d"), ("sub-b", "tsv"), ("sub-deeper-c", "bvh")]
    assert all(len(t.files) == 1 and t.manifest is None and t.actors == () for t in takes)
    assert takes[1].files[0] == tmp_path / "sub" / "b.TSV"
    assert takes[0].reader_options() == {}


def test_manifest_groups_a_bvh_pair_and_sets_options(tmp_path: Path) -> None:
    _touch(tmp_path, "pair/18_01.bvh", "pair/19_01.bvh", "solo.c3d", "other.tsv", "sets/mine.toml")
    manifest = _manifest(tmp_path, """
version = 1
[defaults]
units = "MM"
null_string = "-"

[[take]]
name = "walk_shake"
files = ["pair/18_01.bvh", "pair/19_01.bvh"]
actors = ["A", "B"]
units = "cmu"
up_axis = "+y"
rate = 30
time_range = [0.0333, inf]

[[take]]
name = "solo"
files = ["solo.c3d"]
actors = ["Derrick:", "Viktor_"]
markerset = "sets/mine.toml"
time_range = [1, 2.5]
""")
    takes = discover_inputs([tmp_path])
    by_name = {t.name: t for t in takes}
    assert set(by_name) == {"walk_shake", "solo", "other"}
    pair = by_name["walk_shake"]
    assert pair.format == "bvh" and pair.files == (tmp_path / "pair/18_01.bvh", tmp_path / "pair/19_01.bvh")
    assert pair.actors == (ActorSpec("A", file=pair.files[0]), ActorSpec("B", file=pair.files[1]))
    assert (pair.units, pair.up_axis, pair.rate) == ("cmu", "y", 30.0)
    assert pair.time_range == (0.0333, float("inf"))
    assert pair.manifest == manifest
    assert pair.reader_options() == {"up_axis": "y", "units": "cmu", "rate": 30.0}  # no null_string: not TSV
    solo = by_name["solo"]
    assert solo.actors == (ActorSpec("Derrick", prefix="Derrick:"), ActorSpec("Viktor", prefix="Viktor_"))
    assert solo.markerset == str(tmp_path / "sets/mine.toml") and solo.units == "mm"
    assert solo.time_range == (1.0, 2.5)
    # A file no take names: one take, with the manifest's defaults.
    other = by_name["other"]
    assert other.units == "mm" and other.null_string == "-" and other.manifest == manifest
    assert other.reader_options() == {"units": "mm", "null_string": "-"}
    assert load_manifest(manifest) == [pair, solo]


def test_actor_tables_and_default_pair_names(tmp_path: Path) -> None:
    _touch(tmp_path, "p1.bvh", "p2.bvh", "m.c3d", "q1.bvh", "q2.bvh")
    manifest = _manifest(tmp_path, """
[[take]]
name = "pair"
files = ["p1.bvh", "p2.bvh"]
actors = { blue = "p2.bvh", red = "p1.bvh" }

[[take]]
name = "markers"
files = ["m.c3d"]
actors = { Derrick = "Derrick:", Viktor = "Viktor:" }
markerset = "plug_in_gait"

[[take]]
name = "unnamed_pair"
files = ["q1.bvh", "q2.bvh"]
""")
    pair, markers, unnamed = load_manifest(manifest)
    assert pair.actors == (ActorSpec("blue", file=tmp_path / "p2.bvh"), ActorSpec("red", file=tmp_path / "p1.bvh"))
    assert markers.actors == (ActorSpec("Derrick", prefix="Derrick:"), ActorSpec("Viktor", prefix="Viktor:"))
    assert markers.markerset == "plug_in_gait"
    assert [a.name for a in unnamed.actors] == ["q1", "q2"]


@pytest.mark.parametrize("text, problem", [
    ("[[take]\nname = 1", "invalid TOML"),
    ("colour = 1", "unknown key(s) colour"),
    ("[defaults]\nname = 'x'", "defaults: unknown key(s) name"),
    ("version = 2", "unsupported manifest version 2"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nfile = 'x'", "take 'a': unknown key(s) file"),
    ("[[take]]\nfiles = ['a.c3d']", "take 1: missing 'name'"),
    ("[[take]]\nname = 'x/y'\nfiles = ['a.c3d']", "may not contain '/'"),
    # "." and ".." name no HDF5 group of their own: h5py failed with "name already exists".
    ("[[take]]\nname = '.'\nfiles = ['a.c3d']", "take '.': take names may not be '.'"),
    ("[[take]]\nname = '..'\nfiles = ['a.c3d']", "take '..': take names may not be '..'"),
    ('[[take]]\nname = "a\\u0000b"\nfiles = ["a.c3d"]', "may not contain a NUL"),  # HDF5 cuts it to "a"
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = { '.' = 'D:' }", "take 'a': actor '.': actor names may not be '.'"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = { 'D/1' = 'D:' }", "actor 'D/1': actor names may not contain '/'"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = { ' ' = 'D:' }", "actor ' ': actor names may not be empty"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = ['Derrick/B:']", "actor 'Derrick/B': actor names may not"),
    ("[[take]]\nname = 'a'\nfiles = ['p1.bvh', 'p2.bvh']\nactors = ['A', '..']", "actor '..': actor names may not"),
    ("[[take]]\nname = 'a'\nfiles = ['p1.bvh', 'p2.bvh']\nactors = { 'x/y' = 'p1.bvh', B = 'p2.bvh' }",
     "actor 'x/y': actor names may not contain '/'"),
    # Two actors on one label prefix: both took every label and cleaning dropped every frame.
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = { D1 = 'Derrick:', D2 = 'Derrick:' }",
     "take 'a': actors 'D1' and 'D2' both take the labels 'Derrick:'"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = ['Derrick:', 'Derrick_']",
     "actors 'Derrick' and 'Derrick' both take the labels 'Derrick:' and 'Derrick_'"),
    ("[[take]]\nname = 'a'", "'files' must be a non-empty list"),
    ("[[take]]\nname = 'a'\nfiles = ['missing.c3d']", "file 'missing.c3d' does not exist"),
    ("[[take]]\nname = 'a'\nfiles = ['notes.txt']", "unsupported capture format"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d', 'p1.bvh']", "files mix formats"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d', 'b.c3d']", "a C3D take is one file"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\n[[take]]\nname = 'a'\nfiles = ['b.c3d']", "name used by an earlier"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\n[[take]]\nname = 'b'\nfiles = ['a.c3d']", "already belongs to take 'a'"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\ntime_range = [3, 1]", "time_range needs 0 <= start_s < end_s"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\ntime_range = [1]", "time_range must be [start_s, end_s]"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nrate = -5", "rate must be a positive number"),
    # A BVH Frame Time typed as the rate wrote a 1 GB file; rate = 1e-9 asked for 65 TiB.
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nrate = 0.0083333",
     "take 'a': rate 0.0083333 Hz is below 1 Hz; a rate is frames per second, and 0.0083333 looks like a frame "
     "time in seconds (1/0.0083333 = 120 Hz)"),
    ("[defaults]\nrate = 1e-9", "defaults: rate 1e-09 Hz is below 1 Hz"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nunits = 'furlong'", "unknown length unit"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nup_axis = 'w'", "unknown up axis"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nmarkerset = 'nope'", "unknown markerset 'nope'"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nmarkerset = 'nope.toml'", "markerset file 'nope.toml' does not exist"),
    ("[[take]]\nname = 'a'\nfiles = ['p1.bvh', 'p2.bvh']\nactors = ['A']", "one actor name per file"),
    ("[[take]]\nname = 'a'\nfiles = ['p1.bvh', 'p2.bvh']\nactors = {A = 'x.bvh', B = 'p2.bvh'}",
     "'x.bvh' is not one of the take's files"),
    ("[[take]]\nname = 'a'\nfiles = ['a.c3d']\nactors = 'A'", "actors must be a list or a table"),
    ("take = 3", "takes must be written as [[take]]"),
])
def test_malformed_manifest_names_file_and_problem(tmp_path: Path, text: str, problem: str) -> None:
    _touch(tmp_path, "a.c3d", "b.c3d", "p1.bvh", "p2.bvh", "notes.txt")
    path = _manifest(tmp_path, text)
    for call in (lambda: load_manifest(path), lambda: discover_inputs([tmp_path])):
        with pytest.raises(ManifestError) as info:
            call()
        message = str(info.value)
        assert message.startswith(str(path)) and problem in message and "\n" not in message, message
        assert isinstance(info.value, MaaipError)


def test_actors_on_distinct_prefixes_and_a_rate_of_one_hz_are_fine(tmp_path: Path) -> None:
    _touch(tmp_path, "a.c3d")
    path = _manifest(tmp_path, "[[take]]\nname = '.a'\nfiles = ['a.c3d']\nrate = 1\n"
                               "actors = { D1 = 'Derrick:', D2 = 'Derrick2:' }\n")
    (take,) = load_manifest(path)
    assert take.name == ".a" and take.rate == 1.0 and [a.prefix for a in take.actors] == ["Derrick:", "Derrick2:"]


def test_a_file_whose_stem_names_no_group_gets_a_usable_take_name(tmp_path: Path) -> None:
    # "..c3d" has the stem "." (and "." relative to its folder): no HDF5 group can be named that.
    _touch(tmp_path, "..c3d", "b.c3d")
    assert [t.name for t in discover_inputs([tmp_path])] == ["c3d", "b"]
    assert [t.name for t in discover_inputs([tmp_path / "..c3d"])] == ["c3d"]


def test_explicit_file_brings_its_whole_take(tmp_path: Path) -> None:
    _touch(tmp_path, "a.bvh", "b.bvh", "c.bvh", "readme.md")
    manifest = _manifest(tmp_path, "[[take]]\nname = 'ab'\nfiles = ['a.bvh', 'b.bvh']\nactors = ['A', 'B']\n")
    takes = discover_inputs([tmp_path / "b.bvh", tmp_path / "c.bvh", tmp_path / "a.bvh"])
    assert [t.name for t in takes] == ["ab", "c"]
    assert takes[0].files == (tmp_path / "a.bvh", tmp_path / "b.bvh")
    # A manifest given as an input: its takes only.
    assert [t.name for t in discover_inputs([manifest])] == ["ab"]
    # Folder and files together: nothing twice.
    assert [t.name for t in discover_inputs([tmp_path, tmp_path / "a.bvh"])] == ["ab", "c"]
    # An explicitly named file of another format is kept (reading it will say why it is unsupported).
    (odd,) = discover_inputs([tmp_path / "readme.md"])
    assert odd.format == "md"
    with pytest.raises(MaaipError, match="unsupported capture format '.md'"):
        read_capture(odd.files[0])
    with pytest.raises(MaaipError, match="no such file or folder"):
        discover_inputs([tmp_path / "missing"])


def test_nested_manifests_nearest_wins(tmp_path: Path) -> None:
    _touch(tmp_path, "top.tsv", "sub/x.tsv", "sub/y.tsv")
    _manifest(tmp_path, "[defaults]\nunits = 'cm'\n")
    _manifest(tmp_path / "sub", "[defaults]\nunits = 'm'\n[[take]]\nname = 'the_x'\nfiles = ['x.tsv']\nrate = 50\n")
    takes = {t.name: t for t in discover_inputs([tmp_path])}
    assert set(takes) == {"top", "the_x", "sub-y"}
    assert takes["top"].units == "cm" and takes["sub-y"].units == "m"
    assert takes["the_x"].units == "m" and takes["the_x"].rate == 50.0
    # Walking only the subfolder still finds the manifests above it for defaults.
    assert {t.name: t.units for t in discover_inputs([tmp_path / "sub"])} == {"the_x": "m", "y": "m"}


def test_malformed_manifest_deep_in_a_folder_fails_discovery(tmp_path: Path) -> None:
    _touch(tmp_path, "a.c3d", "deep/down/b.c3d")
    bad = _manifest(tmp_path / "deep" / "down", "[[take]]\nname = 'b'\nfiles = ['b.c3d', 'gone.c3d']\n")
    with pytest.raises(ManifestError, match="gone.c3d") as info:
        discover_inputs([tmp_path])
    assert str(info.value).startswith(str(bad))


def test_name_clashes(tmp_path: Path) -> None:
    _touch(tmp_path, "a.c3d", "a.tsv", "run/b.c3d", "run-b.c3d", "s/t.c3d")
    takes = [t.name for t in discover_inputs([tmp_path])]
    assert sorted(takes) == sorted(["a-c3d", "a-tsv", "run-b-c3d", "run-b-c3d-2", "s-t"])
    assert len(set(takes)) == len(takes)
    # A user's name wins over ours; two users' names clash loudly.
    _manifest(tmp_path / "s", "[[take]]\nname = 'a-c3d'\nfiles = ['t.c3d']\n")
    takes = {t.name: t for t in discover_inputs([tmp_path])}
    assert takes["a-c3d"].files == (tmp_path / "s" / "t.c3d",)
    assert len(takes) == 5
    _touch(tmp_path, "q/z.c3d")
    _manifest(tmp_path / "q", "[[take]]\nname = 'a-c3d'\nfiles = ['z.c3d']\n")
    with pytest.raises(ManifestError, match="name also used in"):
        discover_inputs([tmp_path])


@pytest.mark.shared
def test_real_bvh_pair_through_a_manifest(tmp_path: Path, shared_data: Path) -> None:
    folder = shared_data / "bvh" / "cmu_pair_18_01_19_01"
    _manifest(tmp_path, f"""
[[take]]
name = "cmu_18_19_walk_shake"
files = ["{folder / '18_01.bvh'}", "{folder / '19_01.bvh'}"]
actors = ["subject18", "subject19"]
rate = 30
time_range = [0.0334, inf]   # frame 0 is the converter's T-pose
""")
    (take,) = discover_inputs([tmp_path])
    assert isinstance(take, TakeSpec) and take.format == "bvh" and len(take.files) == 2
    captures = [read_capture(actor.file, **take.reader_options()) for actor in take.actors]
    assert [c.rate for c in captures] == [30.0, 30.0]
    assert captures[0].n_frames == captures[1].n_frames == 304  # one shared timeline
