"""Read one C3D with ezc3d in a separate, memory-capped process; write the points to an .npz.

Run as ``python -I _ezc3d_worker.py <file.c3d> <out.npz> <address-space limit in bytes>``.
This is the fallback behind py-c3d (see ``c3d.py``). ezc3d is native code: on a corrupt parameter
section it can segfault, or allocate without bound (measured: 6 GB in 6 s on c3d.org sample 18), so it
never runs inside the caller's process. The limit turns runaway allocation into a clean failure,
and the caller adds a wall-clock timeout. The script imports only numpy and ezc3d (not maaip), to
start fast.

Exit status 0: ``out.npz`` holds ``xyz`` (T, M, 3) and ``residual`` (T, M) in file units (residual
< 0 = invalid), ``labels`` and ``meta`` (a JSON string). Any other status: the last stderr line says why.
"""

from __future__ import annotations

import json
import resource
import sys
from typing import Any


def _values(group: dict[str, Any], key: str) -> list[Any]:
    """A parameter's values as a flat list ([] when absent)."""
    entry = group.get(key)
    if not isinstance(entry, dict) or "value" not in entry:
        return []
    value = entry["value"]
    if isinstance(value, (list, tuple)):
        return list(value)
    try:
        return [v for v in value.ravel().tolist()]
    except AttributeError:
        return [value]


def _first(group: dict[str, Any], key: str, default: Any = None) -> Any:
    values = _values(group, key)
    return values[0] if values else default


def _read(source: str) -> tuple[Any, Any, list[str], dict[str, Any]]:
    import numpy as np
    import ezc3d

    c3d = ezc3d.c3d(source)
    params = c3d["parameters"]
    point = params.get("POINT", {})
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)  # (4, M, T)
    xyz = np.ascontiguousarray(points[:3].transpose(2, 1, 0))
    residual = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)
    residual = np.ascontiguousarray(residual.reshape(-1, residual.shape[-1]).T[:, : xyz.shape[1]])

    labels: list[str] = []
    for key in ["LABELS"] + [f"LABELS{i}" for i in range(2, 256)]:
        if key not in point:
            break
        labels += [str(v) for v in _values(point, key)]

    header = c3d["header"]["points"]
    meta: dict[str, Any] = {
        "rate": float(_first(point, "RATE", header["frame_rate"])),
        # ezc3d reports the header frame numbers 0-based; C3D (and py-c3d) number them from 1.
        "first_frame": int(header["first_frame"]) + 1,
        "frames_declared": int(header["last_frame"]) - int(header["first_frame"]) + 1,
        "units": str(_first(point, "UNITS", "")),
        "scale": float(_first(point, "SCALE", -1.0)),
        "x_screen": _first(point, "X_SCREEN"),
        "y_screen": _first(point, "Y_SCREEN"),
        "manufacturer": {k.lower(): " ".join(str(v) for v in _values(params.get("MANUFACTURER", {}), k))
                         for k in ("COMPANY", "SOFTWARE", "VERSION_LABEL")
                         if _values(params.get("MANUFACTURER", {}), k)},
        "subjects": None,
        "events": [],
        # as c3d.MODELLED_GROUPS (this script runs isolated, without maaip on its path)
        "modelled": [str(v).strip() for key in ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")
                     for v in _values(point, key)],
    }
    subjects = params.get("SUBJECTS")
    if subjects:
        meta["subjects"] = {"names": [str(v).strip() for v in _values(subjects, "NAMES")],
                            "label_prefixes": [str(v).strip() for v in _values(subjects, "LABEL_PREFIXES")]}
    event = params.get("EVENT")
    if event:
        ev_labels = [str(v).strip() for v in _values(event, "LABELS")]
        contexts = [str(v).strip() for v in _values(event, "CONTEXTS")]
        times = np.asarray(event.get("TIMES", {}).get("value", []), dtype=np.float64)
        if times.ndim == 2 and times.shape[0] == 2:
            seconds = 60.0 * times[0] + times[1]
        else:
            seconds = times.ravel()
        for i, (label, t) in enumerate(zip(ev_labels, seconds.tolist())):
            meta["events"].append([label, float(t), contexts[i] if i < len(contexts) else ""])
    if not meta["events"]:
        # No EVENT group: the header's event block (blank labels are unused slots).
        block = c3d["header"].get("events", {})
        for label, t in zip(block.get("events_label", ()), block.get("events_time", ())):
            if str(label).strip():
                meta["events"].append([str(label).strip(), float(t), ""])
    return xyz, residual, labels, meta


def main(argv: list[str]) -> int:
    """Entry point; returns the exit status."""
    if len(argv) != 4:
        print("usage: _ezc3d_worker.py FILE.c3d OUT.npz MEMORY_LIMIT_BYTES", file=sys.stderr)
        return 2
    source, out, limit = argv[1], argv[2], int(argv[3])
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        xyz, residual, labels, meta = _read(source)
        import numpy as np

        np.savez(out, xyz=xyz, residual=residual, labels=np.asarray(labels, dtype=str),
                 meta=np.asarray(json.dumps(meta)))
    except MemoryError:
        print("ezc3d ran out of its memory budget (corrupt sizes?)", file=sys.stderr)
        return 3
    except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
        print(f"{type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
