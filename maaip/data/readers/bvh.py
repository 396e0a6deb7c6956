"""BVH reader (our own token-stream parser) with vectorised forward kinematics.

The whole file is one whitespace-separated token stream, so CRLF, tabs, ``Frame Time: .0333``,
scientific notation and motion rows wrapped across lines all parse the same way; the motion
section must hold exactly Frames x channels numbers (anything else is a CaptureError, never a
wait for data that is not there).

Conventions:

* Rotations: each joint's rotation is the product of its rotation channels in the order listed,
  e.g. ``Zrotation Xrotation Yrotation`` gives R = Rz @ Rx @ Ry (intrinsic), in degrees.
* Translations: a joint's local translation is its OFFSET, except that position channels (on the
  root, and on any joint as in the Bandai-Namco files) replace the matching OFFSET component.
* World pose: R_world = R_world(parent) @ R_local, p = p(parent) + R_world(parent) @ t_local.
* End Sites are kept as extra points named ``<parent>_End`` (with the parent's orientation): they
  are the head top, finger and toe tips that retargeting needs as targets.
* BVH is y-up: positions and orientations are turned to z-up by +90 deg about X,
  (x, y, z) -> (x, -z, y) (see :func:`~maaip.data.readers.up_rotation`). Orientations map the
  joint's own (file) axes to the z-up world: q_world = q_C * q_file.
* Units: ``units`` if given, else guessed from the body's size in file units: the median over
  frames of the largest side of the joints' bounding box (stature when standing, body length
  when lying, about the span in a T-pose, so it hardly depends on the pose); the unit among
  m / cm / mm / inch / CMU ASF units that brings it nearest, in log scale, to 1.6 m.
* Rate: 1 / Frame Time, snapped to an integer rate when the written frame time is that rate
  rounded (:func:`rate_from_frame_time`), unless ``rate`` is given.
* Two BVH files of one two-person take are two captures here; the manifest pairs them.
"""

from __future__ import annotations

import math
import os
from decimal import Decimal, InvalidOperation
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maaip.data.capture import Capture, CaptureError
from maaip.data.readers import (
    MIN_CAPTURE_RATE,
    RATE_HINT,
    UNIT_SCALES,
    normalize_units,
    normalize_up_axis,
    unique_labels,
    up_rotation,
    wrap_errors,
)

_CHANNELS = {
    "xposition": "Xposition", "yposition": "Yposition", "zposition": "Zposition",
    "xrotation": "Xrotation", "yrotation": "Yrotation", "zrotation": "Zrotation",
}
_KEYWORDS = {"ROOT", "JOINT", "End", "OFFSET", "CHANNELS", "{", "}", "MOTION"}
#: Typical body size (largest joint bounding-box side, End Sites included), to guess the unit.
_REFERENCE_SIZE_M = 1.6


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: list[str] = field(default_factory=list)
    end_site: bool = False


class _Tokens:
    """Cursor over the file's tokens with bounds-checked reads."""

    def __init__(self, tokens: list[str], source: str) -> None:
        self.tokens = tokens
        self.i = 0
        self.source = source

    def next(self, what: str) -> str:
        if self.i >= len(self.tokens):
            raise CaptureError(f"{self.source}: unexpected end of file while reading {what}")
        token = self.tokens[self.i]
        self.i += 1
        return token

    def number(self, what: str) -> float:
        token = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise CaptureError(f"{self.source}: {what}: expected a number, got {token!r}") from None
        if not math.isfinite(value):  # float() takes "nan" and "inf"
            raise CaptureError(f"{self.source}: {what}: expected a finite number, got {token!r}")
        return value

    def name_until_brace(self, what: str) -> str:
        """Joint names may contain spaces: everything up to the opening brace."""
        parts = []
        while True:
            token = self.next(what)
            if token == "{":
                return " ".join(parts)
            if token in _KEYWORDS or len(parts) > 32:
                raise CaptureError(f"{self.source}: {what}: expected '{{', got {token!r}")
            parts.append(token)


def _parse_hierarchy(tokens: _Tokens) -> list[_Joint]:
    source = tokens.source
    if tokens.next("HIERARCHY").upper() != "HIERARCHY":
        raise CaptureError(f"{source}: not a BVH file (does not start with HIERARCHY)")
    joints: list[_Joint] = []
    stack: list[int] = []
    while True:
        token = tokens.next("the hierarchy")
        if token in ("ROOT", "JOINT"):
            if (token == "ROOT") != (not stack):
                raise CaptureError(f"{source}: {token} {'inside' if stack else 'outside'} a joint block")
            name = tokens.name_until_brace(f"{token} name")
            joints.append(_Joint(name or f"joint{len(joints)}", stack[-1] if stack else -1))
            stack.append(len(joints) - 1)
        elif token == "End":
            if not stack:
                raise CaptureError(f"{source}: End Site outside a joint block")
            tokens.name_until_brace("End Site")  # usually just "Site"
            joints.append(_Joint(f"{joints[stack[-1]].name}_End", stack[-1], end_site=True))
            stack.append(len(joints) - 1)
        elif token == "OFFSET":
            if not stack:
                raise CaptureError(f"{source}: OFFSET outside a joint block")
            joints[stack[-1]].offset = np.array([tokens.number("OFFSET") for _ in range(3)])
        elif token == "CHANNELS":
            if not stack:
                raise CaptureError(f"{source}: CHANNELS outside a joint block")
            count = tokens.number("CHANNELS count")
            if count != int(count) or not 0 <= count <= 6:
                raise CaptureError(f"{source}: CHANNELS count must be 0..6, got {count}")
            channels = []
            for _ in range(int(count)):
                channel = tokens.next("CHANNELS")
                if channel.lower() not in _CHANNELS:
                    raise CaptureError(f"{source}: unsupported channel {channel!r} on {joints[stack[-1]].name}")
                channels.append(_CHANNELS[channel.lower()])
            joints[stack[-1]].channels = channels
        elif token == "}":
            if not stack:
                raise CaptureError(f"{source}: unbalanced '}}' in the hierarchy")
            stack.pop()
        elif token == "MOTION":
            if stack:
                raise CaptureError(f"{source}: MOTION before joint {joints[stack[-1]].name!r} was closed")
            break
        else:
            raise CaptureError(f"{source}: unexpected token {token!r} in the hierarchy")
    if not joints:
        raise CaptureError(f"{source}: hierarchy has no joints")
    return joints


def _parse_motion_header(tokens: _Tokens) -> tuple[int, float, str]:
    """``Frames: N`` and ``Frame Time: dt`` (tolerating a detached colon)."""
    source = tokens.source

    def keyword(*words: str) -> None:
        for word in words:
            token = tokens.next("the MOTION header")
            if token.rstrip(":").lower() != word.lower():
                raise CaptureError(f"{source}: expected {' '.join(words)!r} after MOTION, got {token!r}")
            if not token.endswith(":") and word == words[-1]:
                if tokens.i < len(tokens.tokens) and tokens.tokens[tokens.i] == ":":
                    tokens.i += 1

    keyword("Frames")
    frames = tokens.number("Frames")
    if frames != int(frames) or frames < 0:
        raise CaptureError(f"{source}: Frames must be a whole number, got {frames}")
    keyword("Frame", "Time")
    frame_time = tokens.number("Frame Time")
    return int(frames), frame_time, tokens.tokens[tokens.i - 1]


def _elemental(axis: str, degrees: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices about one axis."""
    angle = np.radians(degrees)
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quaternion(matrices: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z), w >= 0."""
    m = matrices
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Shepperd: pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 for a well-conditioned division.
    candidates = np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    best = np.argmax(candidates, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    for case in range(4):
        sel = best == case
        if not sel.any():
            continue
        ms = m[sel]
        if case == 0:
            r = np.sqrt(1.0 + ms[:, 0, 0] + ms[:, 1, 1] + ms[:, 2, 2])
            qs = np.stack([0.5 * r, (ms[:, 2, 1] - ms[:, 1, 2]) / (2 * r),
                           (ms[:, 0, 2] - ms[:, 2, 0]) / (2 * r), (ms[:, 1, 0] - ms[:, 0, 1]) / (2 * r)], -1)
        elif case == 1:
            r = np.sqrt(1.0 + ms[:, 0, 0] - ms[:, 1, 1] - ms[:, 2, 2])
            qs = np.stack([(ms[:, 2, 1] - ms[:, 1, 2]) / (2 * r), 0.5 * r,
                           (ms[:, 0, 1] + ms[:, 1, 0]) / (2 * r), (ms[:, 0, 2] + ms[:, 2, 0]) / (2 * r)], -1)
        elif case == 2:
            r = np.sqrt(1.0 - ms[:, 0, 0] + ms[:, 1, 1] - ms[:, 2, 2])
            qs = np.stack([(ms[:, 0, 2] - ms[:, 2, 0]) / (2 * r), (ms[:, 0, 1] + ms[:, 1, 0]) / (2 * r),
                           0.5 * r, (ms[:, 1, 2] + ms[:, 2, 1]) / (2 * r)], -1)
        else:
            r = np.sqrt(1.0 - ms[:, 0, 0] - ms[:, 1, 1] + ms[:, 2, 2])
            qs = np.stack([(ms[:, 1, 0] - ms[:, 0, 1]) / (2 * r), (ms[:, 0, 2] + ms[:, 2, 0]) / (2 * r),
                           (ms[:, 1, 2] + ms[:, 2, 1]) / (2 * r), 0.5 * r], -1)
        q[sel] = qs
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[q[..., 0] < 0] *= -1.0
    return q


def forward_kinematics(joints: list[_Joint], motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (T, J, 3) and rotation matrices (T, J, 3, 3) in file units and axes.

    Vectorised over frames; the loop runs over joints (parents come before children in a BVH).
    """
    n_frames = motion.shape[0]
    positions = np.empty((n_frames, len(joints), 3))
    rotations = np.empty((n_frames, len(joints), 3, 3))
    column = 0
    for j, joint in enumerate(joints):
        translation = np.broadcast_to(joint.offset, (n_frames, 3)).copy()
        rotation = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for channel in joint.channels:
            values = motion[:, column]
            column += 1
            axis = channel[0]
            if channel.endswith("position"):
                translation[:, "XYZ".index(axis)] = values
            else:
                rotation = rotation @ _elemental(axis, values)
        if joint.parent < 0:
            positions[:, j] = translation
            rotations[:, j] = rotation
        else:
            parent_rotation = rotations[:, joint.parent]
            positions[:, j] = positions[:, joint.parent] + np.einsum("tij,tj->ti", parent_rotation, translation)
            rotations[:, j] = parent_rotation @ rotation
    return positions, rotations


def rate_from_frame_time(text: str) -> float:
    """1 / Frame Time, snapped to an integer rate n when 1/n rounds to the frame time as written.

    Exporters round the frame time: ``0.033333``, ``.0333`` and ``3.333333e-02`` all mean 30 Hz,
    ``.0083333`` means 120 Hz. A rate n is taken when |1/n - frame time| is within half a unit of
    the last written digit; otherwise the plain reciprocal is kept. Exact integer rates let
    resampling land on exact k / rate timestamps.
    """
    frame_time = float(text)
    rate = 1.0 / frame_time
    nearest = round(rate)
    try:
        half_unit = 0.5 * 10.0 ** int(Decimal(text).as_tuple().exponent)
    except (InvalidOperation, TypeError, ValueError):
        half_unit = 0.0
    if nearest > 0 and abs(1.0 / nearest - frame_time) <= half_unit * (1 + 1e-9):
        return float(nearest)
    return rate


def guess_units(size: float) -> str:
    """Unit whose scale brings ``size`` (file units) nearest, in log scale, to 1.6 m."""
    if not (np.isfinite(size) and size > 0):
        return "m"
    return min(UNIT_SCALES, key=lambda u: abs(math.log(size * UNIT_SCALES[u] / _REFERENCE_SIZE_M)))


def body_size(positions: np.ndarray) -> float:
    """Median over frames of the largest side of the (T, J, 3) points' bounding box."""
    return float(np.median(np.ptp(positions, axis=1).max(axis=1)))


def read_bvh(
    path: str | os.PathLike[str],
    *,
    up_axis: str | None = None,
    units: str | None = None,
    rate: float | None = None,
) -> Capture:
    """Read a BVH file into a z-up, metre Capture of joint (and End Site) world positions.

    Args:
        path: the .bvh file.
        up_axis: the file's vertical axis (BVH convention: "y").
        units: the file's length unit ("m", "cm", "mm", "inch", "cmu"); guessed when None.
        rate: sample rate in Hz, overriding 1 / Frame Time.

    Returns:
        A Capture with positions (T, J, 3), orientations (T, J, 4) as (w, x, y, z), parents, and
        metadata: channel layout, offsets (metres, joint-local axes), rest pose, units guess.

    Raises:
        CaptureError: malformed hierarchy, bad numbers, or a motion section whose value count is
            not Frames x channels.
    """
    source = str(path)
    with wrap_errors(source, "BVH"):
        with open(source, "rb") as handle:
            raw = handle.read()
        text = raw.decode("utf-8", errors="replace")
        tokens = _Tokens(text.split(), source)
        joints = _parse_hierarchy(tokens)
        n_frames, frame_time, frame_time_text = _parse_motion_header(tokens)
        n_channels = sum(len(j.channels) for j in joints)
        values = tokens.tokens[tokens.i:]
        expected = n_frames * n_channels
        if len(values) != expected:
            have = f"{len(values) / n_channels:.2f} frames' worth" if n_channels else "values"
            raise CaptureError(f"{source}: MOTION holds {len(values)} values ({have}), expected "
                               f"Frames {n_frames} x {n_channels} channels = {expected}")
        if n_frames == 0:
            raise CaptureError(f"{source}: BVH has no motion frames (Frames: 0)")
        try:
            motion = np.array(values, dtype=np.float64).reshape(n_frames, n_channels)
        except ValueError:
            bad = next(v for v in values if not _is_float(v))
            raise CaptureError(f"{source}: MOTION value is not a number: {bad!r}") from None
        finite = np.isfinite(motion)
        if not finite.all():  # NaN rotations break resampling later, NaN positions cleaning
            _non_finite(text, tokens.i, values, finite, joints, source)

        positions, rotations = forward_kinematics(joints, motion)
        up = normalize_up_axis(up_axis, source) if up_axis is not None else "y"
        vertical = {"x": 0, "y": 1, "z": 2}[up.lstrip("-")]
        height = float(np.median(np.ptp(positions[:, :, vertical], axis=1)))
        size = body_size(positions)
        if units is not None:
            unit, unit_source = normalize_units(units, source), "argument"
        else:
            unit, unit_source = guess_units(size), "guess"
        metres = UNIT_SCALES[unit]

        to_world = up_rotation(up)
        positions = positions @ to_world.T * metres
        orientations = matrix_to_quaternion(to_world @ rotations)

        # Rest pose: OFFSETs only, no channels.
        rest, _ = forward_kinematics([_Joint(j.name, j.parent, j.offset, [], j.end_site) for j in joints],
                                     np.zeros((1, 0)))
        rest = rest[0] @ to_world.T * metres

        if rate is not None:
            used_rate = float(rate)
        elif frame_time > 0:
            used_rate = rate_from_frame_time(frame_time_text)
            if used_rate < MIN_CAPTURE_RATE:  # "Frame Time: 120": a rate typed as the frame time
                raise CaptureError(f"{source}: Frame Time {frame_time_text} s is {used_rate:.3g} frames per second, "
                                   f"below {MIN_CAPTURE_RATE:g} Hz; Frame Time is seconds per frame ({frame_time:g} "
                                   f"Hz would be Frame Time {1.0 / frame_time:.6g}), or give {RATE_HINT}")
        else:
            raise CaptureError(f"{source}: Frame Time is {frame_time}; give {RATE_HINT}")
        if not (np.isfinite(used_rate) and used_rate > 0):
            raise CaptureError(f"{source}: unusable sample rate {used_rate!r}")

        labels, repeats = unique_labels([j.name for j in joints])
        metadata: dict[str, Any] = {
            "channels": {label: list(j.channels) for label, j in zip(labels, joints) if not j.end_site},
            "channel_layout": [(label, list(j.channels)) for label, j in zip(labels, joints)],
            "n_channels": n_channels,
            "offsets": np.stack([j.offset for j in joints]) * metres,
            "rest_positions": rest,
            "end_sites": [i for i, j in enumerate(joints) if j.end_site],
            "frame_time": frame_time,
            "frames_declared": n_frames,
            "units": unit,
            "units_used": unit,
            "units_source": unit_source,
            "size_file_units": size,
            "height_file_units": height,
            "height_m": height * metres,
            "up_axis": up,
            "notes": [],
        }
        if repeats:
            metadata["duplicate_labels"] = repeats
            metadata["notes"].append(f"{len(repeats)} duplicated joint names made unique with _2, _3...")
        return Capture(positions=positions, labels=labels, rate=used_rate, source=source, format="bvh",
                       first_frame=0, metadata=metadata, orientations=orientations,
                       parents=[j.parent for j in joints])


def _non_finite(text: str, first_value: int, values: list[str], finite: np.ndarray, joints: list[_Joint],
                source: str) -> None:
    """Raise the CaptureError for the first non-finite MOTION value: its line, frame and channel."""
    frame, column = (int(i) for i in np.argwhere(~finite)[0])
    index = frame * finite.shape[1] + column
    token = first_value + index  # in the file's token stream
    line, seen = 0, 0
    for line, content in enumerate(text.split("\n"), start=1):  # a token never spans a newline
        seen += len(content.split())
        if seen > token:
            break
    channels = [(j.name, c) for j in joints for c in j.channels]
    joint, channel = channels[column]
    raise CaptureError(f"{source}: line {line}: frame {frame + 1} of {finite.shape[0]}: {joint} {channel} is "
                       f"{values[index]!r}, not a finite number")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
