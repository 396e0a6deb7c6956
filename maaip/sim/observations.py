"""The one definition of a fighter's observation (the paper's 274 features).

Both the dataset builder (on retargeted motion) and the environment (on simulated
states) call :func:`observe` / :func:`observe_self` on plain, batched arrays of body
states, so demonstrations and rollouts speak the same language.

Everything is expressed in the observer's *heading frame*: origin on the floor under its
pelvis, x along the pelvis' facing direction projected on the floor, z up. The heading
ignores pelvis pitch and roll: yaw = atan2(R_pelvis[1, 0], R_pelvis[0, 0]).

Self (223): root height 1 | positions of the 14 non-root bodies 42 | rotations of all 15
bodies as tangent (body x axis) and normal (body z axis) 90 | linear velocities 45 |
angular velocities 45.
Opponent (51): root position 3 | root tangent and normal 6 | root linear velocity 3 |
root angular velocity 3 | positions of head, torso, hands, feet 18 | their linear
velocities 18.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from maaip.sim.humanoid import BODY_NAMES, KEY_BODIES, N_BODIES

OBSERVATION_VERSION = 1
_KEY_INDEX = np.array([BODY_NAMES.index(b) for b in KEY_BODIES])


@dataclass(frozen=True)
class BodyStates:
    """World-frame states of the 15 bodies of one fighter, batched over leading axes.

    pos (..., 15, 3) m; quat (..., 15, 4) unit quaternions (w, x, y, z); linvel (..., 15, 3)
    m/s of each body frame origin; angvel (..., 15, 3) rad/s. Body order: BODY_NAMES.
    """

    pos: np.ndarray
    quat: np.ndarray
    linvel: np.ndarray
    angvel: np.ndarray

    def __post_init__(self) -> None:
        for name in ("pos", "quat", "linvel", "angvel"):
            arr = getattr(self, name)
            if arr.shape[-2] != N_BODIES:
                raise ValueError(f"BodyStates.{name} must have {N_BODIES} bodies, got shape {arr.shape}")


@dataclass(frozen=True)
class ObservationSpec:
    """Named feature blocks of an observation vector, in order."""

    name: str
    fields: tuple[tuple[str, int], ...]

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for field_name, size in self.fields:
            out[field_name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        return sum(size for _, size in self.fields)

    def describe(self) -> dict:
        """Everything the features depend on; the hash is computed from this."""
        return {
            "name": self.name,
            "version": OBSERVATION_VERSION,
            "fields": [list(f) for f in self.fields],
            "bodies": list(BODY_NAMES),
            "key_bodies": list(KEY_BODIES),
            "frame": "heading: origin under pelvis, x = pelvis x axis on floor, z up",
            "rotation": "tangent = body x axis, normal = body z axis, in heading frame",
        }

    @cached_property
    def hash(self) -> str:
        """Stable short hash stored in datasets to refuse stale ones."""
        blob = json.dumps(self.describe(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


SELF_SPEC = ObservationSpec(
    "self",
    (("root_height", 1), ("body_pos", 3 * (N_BODIES - 1)), ("body_rot", 6 * N_BODIES),
     ("body_linvel", 3 * N_BODIES), ("body_angvel", 3 * N_BODIES)),
)
OPPONENT_SPEC = ObservationSpec(
    "opponent",
    (("opp_root_pos", 3), ("opp_root_rot", 6), ("opp_root_linvel", 3), ("opp_root_angvel", 3),
     ("opp_key_pos", 3 * len(KEY_BODIES)), ("opp_key_linvel", 3 * len(KEY_BODIES))),
)
FULL_SPEC = ObservationSpec("full", SELF_SPEC.fields + OPPONENT_SPEC.fields)
SELF_SIZE = SELF_SPEC.size  # 223
FULL_SIZE = FULL_SPEC.size  # 274


def heading_frame(root_pos: np.ndarray, root_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin (..., 3) and world-from-heading rotation (..., 3, 3) of a fighter.

    The heading rotation is a pure yaw, so pelvis pitch and roll never leak into it.
    """
    c, s = _heading_cos_sin(root_quat)
    zero, one = np.zeros_like(c), np.ones_like(c)
    heading = np.stack([c, -s, zero, s, c, zero, zero, zero, one], axis=-1).reshape(*c.shape, 3, 3)
    origin = root_pos * np.array([1.0, 1.0, 0.0])
    return origin, heading


def _heading_cos_sin(root_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of yaw = atan2(R[1, 0], R[0, 0]), the pelvis x axis on the floor."""
    x_axis = _body_axes(root_quat)[0]
    yaw = np.arctan2(x_axis[..., 1], x_axis[..., 0])
    return np.cos(yaw), np.sin(yaw)


def _body_axes(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World x and z axes (columns 0 and 2 of R) of (..., 4) quaternions (w, x, y, z)."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    x_axis = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)
    z_axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return x_axis, z_axis


def _to_frame(vectors: np.ndarray, cos_sin: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Express world vectors (..., K, 3) in a heading frame given by its yaw: Hᵀ v.

    Hᵀ = [[c, s, 0], [-s, c, 0], [0, 0, 1]]; written out because a yaw is all it is.
    """
    c, s = cos_sin[0][..., None], cos_sin[1][..., None]
    vx, vy = vectors[..., 0], vectors[..., 1]
    return np.stack([c * vx + s * vy, c * vy - s * vx, vectors[..., 2]], axis=-1)


def _tan_norm(quat: np.ndarray, cos_sin: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(..., K, 4) world orientations -> (..., K, 6) tangent and normal in the heading frame."""
    x_axis, z_axis = _body_axes(quat)
    return np.concatenate([_to_frame(x_axis, cos_sin), _to_frame(z_axis, cos_sin)], axis=-1)


def _self_features(states: BodyStates, origin: np.ndarray, heading: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    lead = states.pos.shape[:-2]
    local_pos = _to_frame(states.pos[..., 1:, :] - origin[..., None, :], heading)
    parts = [
        states.pos[..., 0, 2:3],
        local_pos.reshape(*lead, -1),
        _tan_norm(states.quat, heading).reshape(*lead, -1),
        _to_frame(states.linvel, heading).reshape(*lead, -1),
        _to_frame(states.angvel, heading).reshape(*lead, -1),
    ]
    return np.concatenate(parts, axis=-1)


def _frame_of(states: BodyStates) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    return states.pos[..., 0, :] * np.array([1.0, 1.0, 0.0]), _heading_cos_sin(states.quat[..., 0, :])


def observe_self(states: BodyStates) -> np.ndarray:
    """(..., 223) float32 self observation o_self."""
    origin, heading = _frame_of(states)
    return _self_features(states, origin, heading).astype(np.float32)


def observe(self_states: BodyStates, opponent: BodyStates) -> np.ndarray:
    """(..., 274) float32 full observation o = [o_self, o_opp] of ``self_states``' fighter."""
    origin, heading = _frame_of(self_states)
    lead = self_states.pos.shape[:-2]
    opp_root = opponent.pos[..., 0:1, :] - origin[..., None, :]
    key_pos = opponent.pos[..., _KEY_INDEX, :] - origin[..., None, :]
    opp_parts = [
        _to_frame(opp_root, heading).reshape(*lead, 3),
        _tan_norm(opponent.quat[..., 0:1, :], heading).reshape(*lead, 6),
        _to_frame(opponent.linvel[..., 0:1, :], heading).reshape(*lead, 3),
        _to_frame(opponent.angvel[..., 0:1, :], heading).reshape(*lead, 3),
        _to_frame(key_pos, heading).reshape(*lead, -1),
        _to_frame(opponent.linvel[..., _KEY_INDEX, :], heading).reshape(*lead, -1),
    ]
    full = np.concatenate([_self_features(self_states, origin, heading), *opp_parts], axis=-1)
    return full.astype(np.float32)
