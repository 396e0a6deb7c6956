"""Actor split: which labels of a capture belong to which person, in which marker set.

Labels are grouped by actor prefix, then each group is matched to a marker set:

1. the C3D ``SUBJECTS:LABEL_PREFIXES`` when the file has them (``Derrick:``, ``boite:``);
2. else the part before the last ``:`` (Vicon ``Subject:Marker``);
3. else an ``_`` prefix whose remainder is a marker name of a candidate set (QTM ``A_HeadL``,
   ``Human1_PELV``); a label whose remainder is no marker name (``A_Extra1``) joins group ``A``
   when that group exists;
4. else no prefix (a single-actor file).

A group whose labels match a marker set (:func:`maaip.data.markersets.detect_markerset`, or the
set forced with ``markerset=``) is an actor. Groups that match no set are *objects* (props such as
``boite:`` in Vicon.c3d) and are left out. When no group matches any set and no set was forced, the
file still ingests: every group that is not a rigid object becomes a *generic* actor (marker set
``GENERIC``, labels as in the file, no segment knowledge); a group is a rigid object when all its
pairwise marker distances vary by less than ``RIGID_OBJECT_STD`` over the take.

Each actor's markers are put in its marker set's order. Markers of the set that the file lacks
(optional ``*In`` markers, or required ones of a partial capture) are *dropped*, not kept as NaN
columns: ``Actor.labels`` lists exactly the markers present, and the missing ones are reported.
Labels of a group that belong to no marker of its set are *extras*: reported and dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from maaip.data.capture import Capture
from maaip.data.markersets import MIN_PRECISION, MarkerSet, builtin_markersets, detect_markerset, split_label
from maaip.data.takes import group_name_problem
from maaip.errors import MaaipError

#: Marker set name of an actor whose labels match no known marker set.
GENERIC = "generic"
#: A label group whose pairwise distances all have a standard deviation below this (m) is a rigid
#: prop, not a person (people bend: some of their marker distances always vary by far more).
RIGID_OBJECT_STD = 0.01
#: Default name of the actor of an unprefixed single-actor file.
DEFAULT_ACTOR = "actor"


class ActorError(MaaipError, ValueError):
    """Labels cannot be assigned to actors as asked; the message names the file."""


@dataclass
class Actor:
    """One person of a capture, with its markers in its marker set's order.

    Attributes:
        name: actor name (the label prefix, a manifest name, or ``"actor"``).
        markerset: the matched set, or None for a generic actor.
        labels: marker names of the present markers (set spelling; file spelling when generic).
        columns: index of each marker in the capture's point columns.
        positions: (T, M, 3) float64 metres, NaN = invalid sample. A view of the capture's array
            when the actor's columns are contiguous and in set order (no copy), else a copy.
        residuals: (T, M) metres or None.
        flags: (T, M) boolean reader flags (e.g. ``int_wrap``).
        missing: markers of the set absent from the file.
        extras: file labels of this actor's group that are not in its set (dropped).
    """

    name: str
    markerset: MarkerSet | None
    labels: list[str]
    columns: list[int]
    positions: np.ndarray
    residuals: np.ndarray | None = None
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    extras: list[str] = field(default_factory=list)

    @property
    def markerset_name(self) -> str:
        return self.markerset.name if self.markerset is not None else GENERIC

    def segments(self) -> dict[str, list[int]]:
        """Segment name -> column indices (into ``labels``) of the present markers; {} when generic."""
        if self.markerset is None:
            return {}
        index = {label: i for i, label in enumerate(self.labels)}
        out: dict[str, list[int]] = {}
        for segment, names in self.markerset.segments().items():
            present = [index[n] for n in names if n in index]
            if present:
                out[segment] = present
        return out


@dataclass
class ActorSplit:
    """The actors of a capture and what was left out."""

    actors: list[Actor]
    objects: list[str]  # prefixes of label groups that are not actors
    unassigned: list[str]  # labels that belong to no actor (objects' labels included)

    def report(self) -> dict:
        """JSON-ready summary for the take report."""
        return {
            "actors": {a.name: {"markerset": a.markerset_name, "markers": len(a.labels),
                                "missing": a.missing, "extras": a.extras} for a in self.actors},
            "objects": self.objects,
            "unassigned_labels": len(self.unassigned),
        }


def _subject_prefixes(capture: Capture) -> list[str]:
    subjects = capture.metadata.get("subjects") or {}
    prefixes = [p for p in subjects.get("label_prefixes", []) if isinstance(p, str) and p.strip()]
    return sorted(prefixes, key=len, reverse=True)  # longest first: "A_B:" before "A_"


def strip_separator(prefix: str) -> str:
    """A label prefix without its trailing separators: how a prefix names a group of labels."""
    return prefix.rstrip(":_- ").strip()


def group_labels(labels: list[str], candidate_names: set[str], subject_prefixes: list[str]) -> dict[str, list[int]]:
    """Prefix -> column indices, by the rules of the module docstring (order of first appearance)."""
    groups: dict[str, list[int]] = {}
    for i, label in enumerate(labels):
        if not label.strip():
            continue
        prefix = None
        for p in subject_prefixes:
            if label.startswith(p):
                prefix = strip_separator(p)
                break
        if prefix is None:
            if ":" in label:
                prefix = label[: label.rindex(":")].strip()
            else:
                hit = split_label(label, candidate_names)
                prefix = hit[0] if hit is not None else ""
        groups.setdefault(prefix, []).append(i)
    # An unmatched "A_Extra1" joins group "A" when that group exists (an extra of that actor).
    for i in list(groups.get("", [])):
        head = labels[i].split("_", 1)[0]
        if "_" in labels[i] and head in groups and head:
            groups[""].remove(i)
            groups[head].append(i)
    if "" in groups and not groups[""]:
        del groups[""]
    return groups


def _marker_name(label: str, prefix: str) -> str:
    """The label without its actor prefix and separator."""
    if prefix and label.startswith(prefix):
        return label[len(prefix):].lstrip(":_")
    return label


def _is_rigid(positions: np.ndarray, max_pairs: int = 64) -> bool:
    """True when every pairwise distance of the (T, M, 3) group stays within RIGID_OBJECT_STD."""
    m = positions.shape[1]
    if m < 2:
        return False
    pairs = [(i, j) for i in range(m) for j in range(i + 1, m)][:max_pairs]
    stride = max(1, positions.shape[0] // 5000)  # a subsample is plenty to see a person bend
    sub = positions[::stride]
    stds = []
    for i, j in pairs:
        d = np.linalg.norm(sub[:, i] - sub[:, j], axis=1)
        d = d[np.isfinite(d)]
        if len(d) >= 2:
            stds.append(float(d.std()))
    return bool(stds) and max(stds) < RIGID_OBJECT_STD


def _columns(array: np.ndarray, idx: np.ndarray | slice) -> np.ndarray:
    """``array[:, idx]``: a view for a slice, else ``np.take`` (several times faster than fancy indexing)."""
    return array[:, idx] if isinstance(idx, slice) else np.take(array, idx, axis=1)


def _build_actor(capture: Capture, name: str, prefix: str, columns: list[int], markerset: MarkerSet | None,
                 residuals: bool = True) -> Actor:
    labels_in = [capture.labels[c] for c in columns]
    if markerset is None:
        order, names, extras, missing = columns, labels_in, [], []
    else:
        canon = {n.lower(): n for n in markerset.names()}
        found: dict[str, int] = {}
        extras = []
        for c, label in zip(columns, labels_in):
            hit = split_label(_marker_name(label, prefix), set(canon))
            key = hit[1].lower() if hit is not None else None
            if key is None or canon[key] in found:
                extras.append(label)
            else:
                found[canon[key]] = c
        names = [n for n in markerset.names() if n in found]
        order = [found[n] for n in names]
        missing = [n for n in markerset.names() if n not in found]
    idx = np.asarray(order, dtype=np.intp)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        idx = slice(int(idx[0]), int(idx[0]) + len(idx))  # a view: no copy of a long capture
    return Actor(
        name=name,
        markerset=markerset,
        labels=list(names),
        columns=list(order),
        positions=_columns(capture.positions, idx),
        residuals=_columns(capture.residuals, idx) if residuals and capture.residuals is not None else None,
        flags={k: _columns(v, idx) for k, v in capture.flags.items()},
        missing=missing,
        extras=extras,
    )


def _actor_name(prefix: str) -> str:
    """A detected label prefix as an actor name that can be one HDF5 group in takes.h5 (a label
    ``Red/1:HeadL`` nested groups, ``.:HeadL`` named the take's own group)."""
    name = prefix.replace("/", "-").replace("\0", "")
    return DEFAULT_ACTOR if group_name_problem(name) else name


def split_actors(
    capture: Capture,
    markerset: MarkerSet | None = None,
    actors: list[tuple[str, str | None]] | None = None,
    residuals: bool = True,
) -> ActorSplit:
    """Split ``capture`` into actors (see the module docstring).

    Args:
        capture: the capture to split.
        markerset: force this set (only groups matching it become actors); None = auto-detect
            among the built-in sets.
        actors: optional ``(name, label prefix)`` pairs from a manifest. With prefixes, exactly the
            groups of those prefixes become the actors, in that order, with those names (a group
            matching no marker set is then a generic actor). Without prefixes, the detected actors
            are renamed in detection order (there must be as many names as actors).
        residuals: copy the residuals into the actors (False saves memory when they are not used).

    Raises:
        ActorError: a forced marker set matches no group, or ``actors`` does not fit the file.
    """
    candidates = {markerset.name: markerset} if markerset is not None else builtin_markersets()
    names_lower = {n.lower() for ms in candidates.values() for n in ms.names()}
    groups = group_labels(capture.labels, names_lower, _subject_prefixes(capture))

    detected: dict[str, MarkerSet | None] = {}
    for prefix, cols in groups.items():
        stripped = [_marker_name(capture.labels[c], prefix) for c in cols]
        match = detect_markerset(stripped, candidates, min_precision=0.0 if markerset is not None else MIN_PRECISION)
        detected[prefix] = match.markerset if match is not None else None

    chosen: list[Actor] = []
    objects: list[str] = []
    if actors and all(prefix is not None for _, prefix in actors):
        for name, prefix in actors:
            key = strip_separator(prefix or "")
            if key not in groups:
                raise ActorError(f"{capture.source}: no labels with actor prefix {prefix!r} "
                                 f"(prefixes: {', '.join(repr(p) for p in groups if p) or 'none'})")
            chosen.append(_build_actor(capture, name, key, groups[key], detected[key], residuals))
        wanted = {strip_separator(p or "") for _, p in actors}
        objects = [p for p in groups if p not in wanted]
    elif any(ms is not None for ms in detected.values()):
        for prefix, ms in detected.items():
            if ms is not None:
                chosen.append(_build_actor(capture, _actor_name(prefix), prefix, groups[prefix], ms, residuals))
            else:
                objects.append(prefix)
    elif markerset is not None:
        raise ActorError(f"{capture.source}: no group of labels matches marker set {markerset.name!r} "
                         f"(groups: {', '.join(repr(p or '(no prefix)') for p in groups) or 'none'})")
    else:
        for prefix, cols in groups.items():
            if len(groups) > 1 and (len(cols) < 2 or _is_rigid(capture.positions[:, cols])):
                objects.append(prefix)
            else:
                chosen.append(_build_actor(capture, _actor_name(prefix), prefix, cols, None, residuals))
    if not chosen:
        raise ActorError(f"{capture.source}: no actor found (every label group is a rigid object)")

    if actors and not all(prefix is not None for _, prefix in actors):
        if len(actors) != len(chosen):
            raise ActorError(f"{capture.source}: {len(actors)} actor names given but the file has "
                             f"{len(chosen)} actors ({', '.join(a.name for a in chosen)})")
        for a, (name, _) in zip(chosen, actors):
            a.name = name
    if len({a.name for a in chosen}) != len(chosen):
        raise ActorError(f"{capture.source}: duplicate actor names {[a.name for a in chosen]}")
    kept = {c for a in chosen for c in a.columns}
    unassigned = [label for i, label in enumerate(capture.labels) if i not in kept]
    return ActorSplit(actors=chosen, objects=objects, unassigned=unassigned)
