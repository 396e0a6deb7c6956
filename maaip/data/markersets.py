"""Marker sets: which labelled marker sits where on our humanoid, and which set a file uses.

A marker set maps each marker label to a body of :mod:`maaip.sim.humanoid` (``BODY_NAMES``),
a *segment* (a group of markers that move as one rigid piece: the cleaning stage checks that
distances inside a segment stay constant) and a nominal offset in that body's frame, on the skin
of our humanoid in its standing pose (z up, x forward, y left; left markers have y > 0).
Offsets are the marker *centres*, about 1 cm off the geom surface (a 14 mm marker on skin).

Two sets are built in (``maaip/data/markersets/*.toml``): ``qualisys_animation`` (Qualisys
Animation Marker Set, 42 core markers + 8 optional ``*In`` markers) and ``plug_in_gait`` (Vicon
Plug-in Gait full body, 39 markers). A user set is a TOML file with the same schema::

    name = "my_set"                       # required, string
    description = "what it is"            # optional, string

    [[marker]]                            # one table per marker, any order
    name = "HeadL"                        # label as written in the capture (matched case-insensitively)
    body = "head"                         # one of maaip.sim.humanoid.BODY_NAMES
    segment = "head"                      # rigid group name (default: the body); markers sharing it keep their distances
    offset = [-0.018, 0.106, 0.181]       # metres, in the body's frame
    optional = false                      # optional markers may be absent without counting as missing

Detection (:func:`detect_markerset`) compares a file's labels with each set's names,
case-insensitively, after stripping an actor prefix (``Derrick:C7``, ``A_HeadL``). With
``c`` = share of the set's required markers present and ``p`` = share of the labels that belong
to the set, the score is their harmonic mean ``2 c p / (c + p)``; a set matches when
``c >= MIN_COVERAGE`` and ``p >= MIN_PRECISION``, or when ``c >= COMPLETE_COVERAGE`` (nearly all
of the set is there, whatever else the labels hold: a model's virtual points, extra markers).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

from maaip.errors import MaaipError, read_toml
from maaip.sim.humanoid import BODY_NAMES

#: A set matches only when at least this share of its required markers is present...
MIN_COVERAGE = 0.25
#: ...and at least this share of the labels belongs to it.
MIN_PRECISION = 0.5
#: Fewer matched labels than this never identify a set (one ``C7`` says nothing).
MIN_MATCHED = 4
#: A set with at least this share of its required markers present matches whatever else the
#: labels hold (a Plug-in Gait file processed in Nexus carries its 39 markers beside ~60 model
#: bone points and ~50 angle / force outputs, so the precision rule alone refused it).
COMPLETE_COVERAGE = 0.75

BUILTIN_NAMES: tuple[str, ...] = ("qualisys_animation", "plug_in_gait")


@dataclass(frozen=True)
class MarkerDef:
    """One marker: where it sits on the humanoid and which rigid group it belongs to."""

    name: str
    body: str
    segment: str
    offset: tuple[float, float, float]
    optional: bool = False


@dataclass(frozen=True)
class MarkerSet:
    """A named, ordered collection of marker definitions."""

    name: str
    description: str
    markers: tuple[MarkerDef, ...]

    def names(self) -> list[str]:
        return [m.name for m in self.markers]

    def marker(self, name: str) -> MarkerDef:
        """The marker called ``name`` (case-insensitive); KeyError if absent."""
        key = name.lower()
        for m in self.markers:
            if m.name.lower() == key:
                return m
        raise KeyError(f"marker set {self.name!r} has no marker {name!r}")

    def required(self) -> list[MarkerDef]:
        return [m for m in self.markers if not m.optional]

    def segments(self) -> dict[str, list[str]]:
        """Segment name -> marker names, in set order."""
        out: dict[str, list[str]] = {}
        for m in self.markers:
            out.setdefault(m.segment, []).append(m.name)
        return out

    def to_document(self) -> dict:
        """The set as its TOML document (the schema above): what :func:`markerset_from_document`
        reads back, so a takes file can carry the set it was ingested with."""
        return {"name": self.name, "description": self.description,
                "marker": [{"name": m.name, "body": m.body, "segment": m.segment, "offset": list(m.offset),
                            "optional": m.optional} for m in self.markers]}


def _parse(data: dict, source: str) -> MarkerSet:
    """Validate a parsed TOML document; every problem names ``source``."""
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise MaaipError(f"{source}: marker set needs a string 'name'")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise MaaipError(f"{source}: 'description' must be a string")
    tables = data.get("marker")
    if not isinstance(tables, list) or not tables:
        raise MaaipError(f"{source}: marker set needs at least one [[marker]] table")
    markers: list[MarkerDef] = []
    seen: set[str] = set()
    for i, t in enumerate(tables):
        where = f"{source}: marker #{i + 1}"
        if not isinstance(t, dict):
            raise MaaipError(f"{where}: must be a table")
        unknown = set(t) - {"name", "body", "segment", "offset", "optional"}
        if unknown:
            raise MaaipError(f"{where}: unknown key(s) {sorted(unknown)}")
        mname, body, segment = t.get("name"), t.get("body"), t.get("segment", t.get("body"))
        if not isinstance(mname, str) or not mname:
            raise MaaipError(f"{where}: needs a string 'name'")
        where = f"{source}: marker {mname!r}"
        if mname.lower() in seen:
            raise MaaipError(f"{where}: defined twice")
        seen.add(mname.lower())
        if body not in BODY_NAMES:
            raise MaaipError(f"{where}: body {body!r} is not one of {', '.join(BODY_NAMES)}")
        if not isinstance(segment, str) or not segment:
            raise MaaipError(f"{where}: 'segment' must be a non-empty string")
        offset = t.get("offset")
        if (not isinstance(offset, list) or len(offset) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in offset)):
            raise MaaipError(f"{where}: 'offset' must be three numbers [x, y, z] in metres")
        optional = t.get("optional", False)
        if not isinstance(optional, bool):
            raise MaaipError(f"{where}: 'optional' must be true or false")
        markers.append(MarkerDef(mname, body, segment, (float(offset[0]), float(offset[1]), float(offset[2])), optional))
    return MarkerSet(name, description, tuple(markers))


def markerset_from_document(data: dict, source: str) -> MarkerSet:
    """A set from its parsed TOML (or :meth:`MarkerSet.to_document`) document; every problem names ``source``."""
    return _parse(data, source)


def _load_file(path: Path) -> MarkerSet:
    return _parse(read_toml(path, "marker set"), str(path))


@lru_cache(maxsize=1)
def _builtins() -> tuple[MarkerSet, ...]:
    root = resources.files("maaip.data") / "markersets"
    return tuple(_load_file(Path(str(root / f"{n}.toml"))) for n in BUILTIN_NAMES)


def builtin_markersets() -> dict[str, MarkerSet]:
    """The marker sets shipped with maaip, by name."""
    return {ms.name: ms for ms in _builtins()}


def load_markerset(name_or_path: str | Path) -> MarkerSet:
    """A built-in set by name, or a user set from a TOML file; anything else is a MaaipError."""
    builtins = builtin_markersets()
    if isinstance(name_or_path, str) and name_or_path in builtins:
        return builtins[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() == ".toml" or path.exists():
        return _load_file(path)
    raise MaaipError(f"{name_or_path}: not a built-in marker set ({', '.join(builtins)}) nor a TOML file")


def split_label(label: str, names: set[str]) -> tuple[str, str] | None:
    """Split ``label`` into (prefix, marker name) where the name (lower-case) is in ``names``.

    Tries the whole label, then the part after the last ``:`` (Vicon ``Subject:Marker``), then the
    part after each ``_`` from the left (QTM ``A_HeadL``, ``Actor1_HeadL``). None if nothing fits.
    """
    low = label.strip().lower()
    if low in names:
        return "", label.strip()
    if ":" in low:
        cut = low.rindex(":")
        if low[cut + 1:] in names:
            return label.strip()[:cut], label.strip()[cut + 1:]
    for cut, ch in enumerate(low):
        if ch == "_" and low[cut + 1:] in names:
            return label.strip()[:cut], label.strip()[cut + 1:]
    return None


@dataclass
class MarkerSetMatch:
    """How well a list of labels fits one marker set (names in the set's spelling)."""

    markerset: MarkerSet
    matched: list[str]
    extras: list[str]  # labels (as given) that belong to no marker of the set
    missing_required: list[str]
    missing_optional: list[str]
    score: float

    @property
    def coverage(self) -> float:
        n = len(self.markerset.required())
        return (n - len(self.missing_required)) / n if n else 1.0


def match_markerset(labels: list[str], markerset: MarkerSet) -> MarkerSetMatch:
    """Score ``labels`` against one set (no threshold; see :func:`detect_markerset`)."""
    canon = {n.lower(): n for n in markerset.names()}
    matched: list[str] = []
    extras: list[str] = []
    for label in labels:
        hit = split_label(label, set(canon))
        if hit is None or canon[hit[1].lower()] in matched:  # duplicates count once
            extras.append(label)
        else:
            matched.append(canon[hit[1].lower()])
    present = {m.lower() for m in matched}
    missing_required = [m.name for m in markerset.required() if m.name.lower() not in present]
    missing_optional = [m.name for m in markerset.markers if m.optional and m.name.lower() not in present]
    n_req = len(markerset.required())
    coverage = (n_req - len(missing_required)) / n_req if n_req else 1.0
    precision = len(matched) / len(labels) if labels else 0.0
    score = 2 * coverage * precision / (coverage + precision) if coverage + precision > 0 else 0.0
    return MarkerSetMatch(markerset, matched, extras, missing_required, missing_optional, score)


def detect_markerset(labels: list[str], candidates: dict[str, MarkerSet] | None = None,
                     min_precision: float = MIN_PRECISION) -> MarkerSetMatch | None:
    """The best-scoring candidate set for ``labels`` (built-ins by default), or None if none fits.

    Empty labels (C3D padding) are ignored. A candidate fits when at least ``MIN_MATCHED`` labels
    match, ``coverage >= MIN_COVERAGE`` and ``precision >= min_precision`` (module docstring). A
    set the user forced is matched with ``min_precision=0``: it may place a few of many labels
    (the others are then extras), where detection must not take a prop's labels for an actor's.
    """
    labels = [lab for lab in labels if lab.strip()]
    best: MarkerSetMatch | None = None
    for ms in (candidates if candidates is not None else builtin_markersets()).values():
        m = match_markerset(labels, ms)
        precision = len(m.matched) / len(labels) if labels else 0.0
        if len(m.matched) < min(MIN_MATCHED, len(ms.markers)) or m.coverage < MIN_COVERAGE:
            continue
        if precision < min_precision and m.coverage < COMPLETE_COVERAGE:
            continue
        if best is None or m.score > best.score:
            best = m
    return best
