"""Capture inputs: expand files and folders into takes, honouring optional ``captures.toml`` manifests.

A *take* is what ingest turns into one entry of ``takes.h5``: one capture file, or two BVH files of
one two-person recording (one actor per file, sharing one timeline). Without a manifest every
capture file (``.c3d``, ``.tsv``, ``.bvh``, any letter case) is a take of its own. A manifest
groups files, names takes and actors, and overrides what the files say or lack.

Manifest schema (``captures.toml``, every key optional unless marked *required*)::

    version = 1                       # schema version; only 1 exists

    [defaults]                        # for the takes below AND for the capture files of this
    units = "mm"                      #   folder tree that no take names (one take per file)
    up_axis = "z"
    markerset = "qualisys_animation"
    rate = 200.0
    null_string = "NULL"
    time_range = [0.0, inf]

    [[take]]
    name = "sparring_01"              # required; unique; no "/", not "." or ".." (it names an HDF5 group)
    files = ["18_01.bvh", "19_01.bvh"]  # required; relative to this manifest; one format;
                                      #   several files only for BVH (one actor per file)
    actors = ["A", "B"]               # BVH: one name per file, in file order (default: file stems)
                                      # C3D/TSV: label prefixes, e.g. ["Derrick:", "Viktor:"]
                                      #   (actor name = prefix without trailing ":_- "; one
                                      #   actor per prefix; actor names follow take names' rules)
    # actors = { Derrick = "Derrick:", Viktor = "Viktor:" }   # explicit name -> label prefix
    # actors = { A = "18_01.bvh", B = "19_01.bvh" }           # BVH: explicit name -> file
    markerset = "plug_in_gait"        # a built-in name, or a .toml path relative to the manifest
    up_axis = "y"                     # the files' vertical axis: x, y, z (optionally signed)
    units = "cmu"                     # m, cm, mm, inch or cmu (CMU ASF units, 0.0564 m)
    rate = 120.0                      # sample rate in Hz (frames per second, at least 1), overriding the file's
    time_range = [0.5, 12.0]          # [start_s, end_s] to keep, seconds from the first sample;
                                      #   end_s may be inf (to the end)
    null_string = "NULL"              # TSV only: the token written for a missing coordinate

Unknown keys are errors (a typo must not be silently ignored); so are missing files, files of an
unsupported format, a file named by two takes, and repeated take names. Every error is a
:class:`ManifestError` naming the manifest and the problem.

Discovery rules (:func:`discover_inputs`): folders are walked recursively in sorted order (hidden
folders skipped), files are kept by extension. A file belongs to the take that names it in the
nearest ``captures.toml`` of its folder or an ancestor folder (the whole take is then included,
with all its files); other files become one take each, with the ``[defaults]`` of the nearest
manifest. A ``captures.toml`` met in a walked folder, or given as an input, contributes all its
takes (listed before the folder's other files), even takes whose files lie elsewhere. A file given explicitly
is always included, whatever its extension (reading it will say if it is unsupported). Names of
single-file takes: the path relative to the input folder without extension, ``/`` replaced by
``-`` (the stem for a file given explicitly); a clash gets ``-<format>`` then ``-2``, ``-3``...
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from maaip.data.actors import strip_separator
from maaip.data.markersets import BUILTIN_NAMES
from maaip.data.readers import normalize_units, normalize_up_axis, rate_problem
from maaip.data.takes import group_name_problem
from maaip.errors import MaaipError, read_toml

MANIFEST_NAME = "captures.toml"
#: Capture formats by (lower-case) file extension.
CAPTURE_EXTENSIONS: dict[str, str] = {".c3d": "c3d", ".tsv": "tsv", ".bvh": "bvh"}
MANIFEST_VERSION = 1

_OPTION_KEYS = {"markerset", "up_axis", "units", "rate", "time_range", "null_string"}
_TAKE_KEYS = {"name", "files", "actors"} | _OPTION_KEYS
_TOP_KEYS = {"version", "defaults", "take"}


class ManifestError(MaaipError):
    """A ``captures.toml`` is malformed; the message names the file and the problem."""


@dataclass(frozen=True)
class ActorSpec:
    """One actor of a take, as the manifest names it.

    Attributes:
        name: the actor's name in the output.
        prefix: marker files: the label prefix selecting this actor's markers (e.g. ``"Derrick:"``).
        file: BVH takes: the file holding this actor.
    """

    name: str
    prefix: str | None = None
    file: Path | None = None


@dataclass(frozen=True)
class TakeSpec:
    """One take to ingest: its files and what to assume about them (None = from the file / auto).

    Attributes:
        name: take name (unique in one discovery).
        files: capture files (one, or one per actor for BVH pairs), in manifest order.
        format: "c3d", "tsv" or "bvh" (another extension only for a file given explicitly).
        actors: actors named by the manifest; empty = detect automatically.
        markerset: built-in marker set name, or the resolved path of a user TOML.
        up_axis, units, rate, null_string: reader overrides (see :meth:`reader_options`).
        time_range: (start_s, end_s) to keep, from the first sample; end_s may be inf.
        manifest: the captures.toml it came from (None when no manifest applied).
        found_in_folder: met while walking a folder (not named by the user or a manifest).
    """

    name: str
    files: tuple[Path, ...]
    format: str
    actors: tuple[ActorSpec, ...] = ()
    markerset: str | None = None
    up_axis: str | None = None
    units: str | None = None
    rate: float | None = None
    time_range: tuple[float, float] | None = None
    null_string: str | None = None
    manifest: Path | None = None
    found_in_folder: bool = False

    def reader_options(self) -> dict[str, Any]:
        """Keyword arguments for :func:`maaip.data.readers.read_capture` (only those set)."""
        options: dict[str, Any] = {}
        for key in ("up_axis", "units", "rate"):
            value = getattr(self, key)
            if value is not None:
                options[key] = value
        if self.null_string is not None and self.format == "tsv":
            options["null_string"] = self.null_string
        return options


@dataclass
class _Manifest:
    path: Path
    defaults: dict[str, Any]
    takes: list[TakeSpec]
    by_file: dict[Path, TakeSpec] = field(default_factory=dict)  # resolved file -> take


# ---------------------------------------------------------------------------------------------
# Parsing one manifest


def _fail(path: Path, where: str, problem: str) -> ManifestError:
    return ManifestError(f"{path}: {where + ': ' if where else ''}{problem}")


def _options(raw: dict[str, Any], path: Path, where: str) -> dict[str, Any]:
    """Validate and normalise the option keys present in ``raw``."""
    out: dict[str, Any] = {}
    for key in _OPTION_KEYS & raw.keys():
        value = raw[key]
        if key == "markerset":
            if not isinstance(value, str) or not value.strip():
                raise _fail(path, where, "markerset must be a marker set name or a .toml path")
            if value in BUILTIN_NAMES:
                out[key] = value
            elif value.lower().endswith(".toml") or "/" in value or os.sep in value:
                target = path.parent / value
                if not target.is_file():
                    raise _fail(path, where, f"markerset file {value!r} does not exist")
                out[key] = str(target)
            else:
                raise _fail(path, where, f"unknown markerset {value!r} (built-in: {', '.join(BUILTIN_NAMES)}; "
                                         f"or a .toml path)")
        elif key in ("up_axis", "units"):
            if not isinstance(value, str):
                raise _fail(path, where, f"{key} must be a string, got {value!r}")
            normalize = normalize_up_axis if key == "up_axis" else normalize_units
            try:
                out[key] = normalize(value)
            except MaaipError as exc:
                raise _fail(path, where, str(exc).lstrip(": ")) from None
        elif key == "rate":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value > 0):
                raise _fail(path, where, f"rate must be a positive number of Hz, got {value!r}")
            problem = rate_problem(float(value))
            if problem:  # rate = 0.0083333 once wrote a 1 GB file, rate = 1e-9 asked for 65 TiB
                raise _fail(path, where, f"rate {problem}")
            out[key] = float(value)
        elif key == "time_range":
            if (not isinstance(value, list) or len(value) != 2
                    or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
                raise _fail(path, where, f"time_range must be [start_s, end_s], got {value!r}")
            start, end = float(value[0]), float(value[1])
            if not (math.isfinite(start) and start >= 0 and end > start) or math.isnan(end):
                raise _fail(path, where, f"time_range needs 0 <= start_s < end_s, got {value!r}")
            out[key] = (start, end)
        elif key == "null_string":
            if not isinstance(value, str):
                raise _fail(path, where, f"null_string must be a string, got {value!r}")
            out[key] = value
    return out


def _actor_name_from_prefix(prefix: str) -> str:
    return prefix.rstrip(":_- ") or prefix


def _checked(actors: tuple[ActorSpec, ...], path: Path, where: str) -> tuple[ActorSpec, ...]:
    """``actors`` if each name can be an HDF5 group and no two take the same labels."""
    for actor in actors:
        problem = group_name_problem(actor.name)
        if problem:
            raise _fail(path, where, f"actor {actor.name!r}: actor names {problem} (each actor is one HDF5 group "
                                     "in takes.h5)")
    taken: dict[str, ActorSpec] = {}
    for actor in actors:
        if actor.prefix is None:
            continue
        other = taken.setdefault(strip_separator(actor.prefix), actor)
        if other is not actor:  # both would get every label and no frame would survive cleaning
            labels = repr(actor.prefix) if actor.prefix == other.prefix else f"{other.prefix!r} and {actor.prefix!r}"
            raise _fail(path, where, f"actors {other.name!r} and {actor.name!r} both take the labels {labels} "
                                     "(give each actor its own label prefix)")
    return actors


def _actors(raw: Any, files: tuple[Path, ...], fmt: str, path: Path, where: str) -> tuple[ActorSpec, ...]:
    return _checked(_parse_actors(raw, files, fmt, path, where), path, where)


def _parse_actors(raw: Any, files: tuple[Path, ...], fmt: str, path: Path, where: str) -> tuple[ActorSpec, ...]:
    if raw is None:
        if fmt == "bvh" and len(files) > 1:
            return tuple(ActorSpec(name=f.stem, file=f) for f in files)
        return ()
    if isinstance(raw, list):
        if not all(isinstance(v, str) and v.strip() for v in raw) or not raw:
            raise _fail(path, where, "actors must be a non-empty list of strings")
        if len(set(raw)) != len(raw):
            raise _fail(path, where, f"actors repeat a name: {raw!r}")
        if fmt == "bvh":
            if len(raw) != len(files):
                raise _fail(path, where, f"BVH takes need one actor name per file: {len(raw)} names "
                                         f"for {len(files)} files")
            return tuple(ActorSpec(name=n, file=f) for n, f in zip(raw, files))
        return tuple(ActorSpec(name=_actor_name_from_prefix(p), prefix=p) for p in raw)
    if isinstance(raw, dict):
        if not raw or not all(isinstance(v, str) and v for v in raw.values()):
            raise _fail(path, where, "actors table must map actor names to strings")
        if fmt == "bvh":
            by_name = {f.name: f for f in files}
            out = []
            for name, file_name in raw.items():
                if file_name not in by_name:
                    raise _fail(path, where, f"actor {name!r}: {file_name!r} is not one of the take's files")
                out.append(ActorSpec(name=name, file=by_name[file_name]))
            if len({a.file for a in out}) != len(out) or len(out) != len(files):
                raise _fail(path, where, "BVH takes need exactly one actor per file")
            return tuple(out)
        return tuple(ActorSpec(name=name, prefix=prefix) for name, prefix in raw.items())
    raise _fail(path, where, f"actors must be a list or a table, got {type(raw).__name__}")


def _parse_take(raw: Any, index: int, defaults: dict[str, Any], path: Path) -> TakeSpec:
    where = f"take {index + 1}"
    if not isinstance(raw, dict):
        raise _fail(path, where, "each [[take]] must be a table")
    name = raw.get("name")
    if isinstance(name, str) and name.strip():
        where = f"take {name!r}"
    unknown = sorted(raw.keys() - _TAKE_KEYS)
    if unknown:
        raise _fail(path, where, f"unknown key(s) {', '.join(unknown)} (allowed: {', '.join(sorted(_TAKE_KEYS))})")
    if not isinstance(name, str) or not name.strip():
        raise _fail(path, where, "missing 'name' (a non-empty string)")
    problem = group_name_problem(name)
    if problem:  # "." made h5py fail with "name already exists", "a/b" nested groups
        raise _fail(path, where, f"take names {problem} (each take is one HDF5 group in takes.h5)")
    names = raw.get("files")
    if not isinstance(names, list) or not names or not all(isinstance(f, str) and f for f in names):
        raise _fail(path, where, "'files' must be a non-empty list of file names")
    files: list[Path] = []
    formats: set[str] = set()
    for file_name in names:
        file = path.parent / file_name
        fmt = CAPTURE_EXTENSIONS.get(file.suffix.lower())
        if fmt is None:
            raise _fail(path, where, f"{file_name!r}: unsupported capture format (expected .c3d, .tsv or .bvh)")
        if not file.is_file():
            raise _fail(path, where, f"file {file_name!r} does not exist")
        if any(f.resolve() == file.resolve() for f in files):
            raise _fail(path, where, f"file {file_name!r} is listed twice")
        files.append(file)
        formats.add(fmt)
    if len(formats) > 1:
        raise _fail(path, where, f"files mix formats ({', '.join(sorted(formats))}); one take is one format")
    fmt = formats.pop()
    if fmt != "bvh" and len(files) > 1:
        raise _fail(path, where, f"a {fmt.upper()} take is one file (several files per take are only "
                                 f"supported for BVH, one actor per file)")
    options = {**defaults, **_options(raw, path, where)}
    return TakeSpec(name=name, files=tuple(files), format=fmt,
                    actors=_actors(raw.get("actors"), tuple(files), fmt, path, where),
                    manifest=path, **options)


def _parse_manifest(path: Path) -> _Manifest:
    data = read_toml(path, "manifest", ManifestError)
    unknown = sorted(data.keys() - _TOP_KEYS)
    if unknown:
        raise _fail(path, "", f"unknown key(s) {', '.join(unknown)} (allowed: version, [defaults], [[take]])")
    version = data.get("version", MANIFEST_VERSION)
    if version != MANIFEST_VERSION:
        raise _fail(path, "", f"unsupported manifest version {version!r} (this maaip reads {MANIFEST_VERSION})")
    raw_defaults = data.get("defaults", {})
    if not isinstance(raw_defaults, dict):
        raise _fail(path, "defaults", "[defaults] must be a table")
    unknown = sorted(raw_defaults.keys() - _OPTION_KEYS)
    if unknown:
        raise _fail(path, "defaults", f"unknown key(s) {', '.join(unknown)} "
                                      f"(allowed: {', '.join(sorted(_OPTION_KEYS))})")
    defaults = _options(raw_defaults, path, "defaults")
    raw_takes = data.get("take", [])
    if not isinstance(raw_takes, list):
        raise _fail(path, "", "takes must be written as [[take]] tables")
    manifest = _Manifest(path=path, defaults=defaults, takes=[])
    for index, raw in enumerate(raw_takes):
        take = _parse_take(raw, index, defaults, path)
        if any(t.name == take.name for t in manifest.takes):
            raise _fail(path, f"take {take.name!r}", "name used by an earlier take")
        for file in take.files:
            key = file.resolve()
            if key in manifest.by_file:
                raise _fail(path, f"take {take.name!r}",
                            f"{file.name!r} already belongs to take {manifest.by_file[key].name!r}")
            manifest.by_file[key] = take
        manifest.takes.append(take)
    return manifest


def load_manifest(path: str | os.PathLike[str]) -> list[TakeSpec]:
    """Parse one ``captures.toml`` into its takes (paths resolved relative to it).

    Raises:
        ManifestError: unreadable TOML, unknown keys, bad values, missing files (file + problem).
    """
    return list(_parse_manifest(Path(path)).takes)


# ---------------------------------------------------------------------------------------------
# Discovery


class _Discovery:
    """Expands inputs to takes; caches manifests by folder."""

    def __init__(self) -> None:
        self._manifests: dict[Path, _Manifest | None] = {}
        self.takes: list[TakeSpec] = []
        self._auto: set[int] = set()  # indices of takes named by us (may be renamed on a clash)
        self._claimed: dict[Path, int] = {}  # resolved file -> index in self.takes
        self._emitted: dict[tuple[Path, str], int] = {}  # (manifest, take name) -> index

    def manifest_in(self, folder: Path) -> _Manifest | None:
        key = folder.resolve()
        if key not in self._manifests:
            candidate = folder / MANIFEST_NAME
            self._manifests[key] = _parse_manifest(candidate) if candidate.is_file() else None
        return self._manifests[key]

    def chain(self, folder: Path) -> list[_Manifest]:
        """Manifests of ``folder`` and its ancestors, nearest first."""
        out = []
        current = folder.resolve()
        while True:
            manifest = self.manifest_in(current)
            if manifest is not None:
                out.append(manifest)
            if current.parent == current:
                return out
            current = current.parent

    def add_manifest_take(self, manifest: _Manifest, take: TakeSpec) -> None:
        key = (manifest.path.resolve(), take.name)
        if key in self._emitted:
            return
        self._emitted[key] = len(self.takes)
        for file in take.files:
            self._claimed[file.resolve()] = len(self.takes)
        self.takes.append(take)

    def add_file(self, file: Path, name: str, found_in_folder: bool = False) -> None:
        resolved = file.resolve()
        if resolved in self._claimed:
            return
        chain = self.chain(file.parent)
        for manifest in chain:
            take = manifest.by_file.get(resolved)
            if take is not None:
                self.add_manifest_take(manifest, take)
                return
        defaults = chain[0].defaults if chain else {}
        fmt = CAPTURE_EXTENSIONS.get(file.suffix.lower(), file.suffix.lower().lstrip(".") or "unknown")
        take = TakeSpec(name=name, files=(file,), format=fmt, manifest=chain[0].path if chain else None,
                        found_in_folder=found_in_folder, **defaults)
        self._claimed[resolved] = len(self.takes)
        self._auto.add(len(self.takes))
        self.takes.append(take)

    def add_folder(self, top: Path) -> None:
        for folder, dirs, files in os.walk(top):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            base = Path(folder)
            manifest = self.manifest_in(base) if (base / MANIFEST_NAME).is_file() else None
            if manifest is not None:  # its takes, wherever their files are, then the other files
                for take in manifest.takes:
                    self.add_manifest_take(manifest, take)
            for file_name in sorted(files):
                file = base / file_name
                if file.suffix.lower() in CAPTURE_EXTENSIONS:
                    relative = file.relative_to(top).with_suffix("")
                    self.add_file(file, "-".join(relative.parts), found_in_folder=True)

    def finish(self) -> list[TakeSpec]:
        # Names chosen by users must be unique; ours give way.
        owners: dict[str, TakeSpec] = {}
        for index, take in enumerate(self.takes):
            if index in self._auto:
                continue
            other = owners.get(take.name)
            if other is not None:
                raise ManifestError(f"{take.manifest}: take {take.name!r}: name also used in {other.manifest}")
            owners[take.name] = take
        counts: dict[str, int] = {}
        for take in self.takes:
            counts[take.name] = counts.get(take.name, 0) + 1
        used = set(owners)
        out = list(self.takes)
        for index in sorted(self._auto):
            take = out[index]
            name = take.name
            if group_name_problem(name):  # a file named "..c3d": its stem "." cannot name a group
                name = take.format
            elif counts[name] > 1 or name in owners:
                name = f"{name}-{take.format}"
            candidate, n = name, 1
            while candidate in used:
                n += 1
                candidate = f"{name}-{n}"
            used.add(candidate)
            out[index] = replace(take, name=candidate)
        return out


def discover_inputs(paths: list[Path]) -> list[TakeSpec]:
    """Expand files, folders (recursively) and manifests into takes, in input order.

    Args:
        paths: capture files, folders, or ``captures.toml`` files.

    Raises:
        MaaipError: a path does not exist.
        ManifestError: a manifest met on the way is malformed, or two takes share a name.
    """
    discovery = _Discovery()
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise MaaipError(f"{path}: no such file or folder")
        if path.is_dir():
            discovery.add_folder(path)
        elif path.name == MANIFEST_NAME:
            manifest = discovery.manifest_in(path.parent)
            assert manifest is not None
            for take in manifest.takes:
                discovery.add_manifest_take(manifest, take)
        else:
            discovery.add_file(path, path.stem)
    return discovery.finish()


__all__ = [
    "ActorSpec",
    "CAPTURE_EXTENSIONS",
    "MANIFEST_NAME",
    "ManifestError",
    "TakeSpec",
    "discover_inputs",
    "load_manifest",
]
