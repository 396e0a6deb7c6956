"""Batched damped-least-squares inverse kinematics on chosen hinges of the fighter.

Used by the synthetic choreography to place feet on the floor and gloves on targets. FK and
point Jacobians come from :mod:`maaip.data.fk` (the simulator's tree). One Gauss-Newton step
with damping ``λ`` and a pull ``μ`` toward a reference pose ``q_ref``::

    Δq = (JᵀWJ + (λ + μ) I)⁻¹ (JᵀW e + μ (q_ref − q))

with ``e`` the stacked point errors; after each step the hinges are clamped into their ranges
(shrunk by ``margin``), so every returned pose respects the joint limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from maaip.data.fk import DTYPE, body_points, forward_kinematics, point_jacobian, quat_to_matrix
from maaip.sim.humanoid import BODY_NAMES, joint_groups, joint_ranges

#: Hinge names in qpos[7:] order.
HINGE_NAMES: tuple[str, ...] = tuple(h for g in joint_groups() for h in g.hinge_names)
HINGE_INDEX: dict[str, int] = {name: i for i, name in enumerate(HINGE_NAMES)}
BODY_INDEX: dict[str, int] = {name: i for i, name in enumerate(BODY_NAMES)}
#: Keep solutions this far (rad) inside the joint ranges.
LIMIT_MARGIN = np.radians(1.0)


def hinges(*names: str) -> list[int]:
    """Indices (into the 28 hinges) of the named hinges, or of every hinge of a named group."""
    out: list[int] = []
    for name in names:
        if name in HINGE_INDEX:
            out.append(HINGE_INDEX[name])
            continue
        group = [g for g in joint_groups() if g.name == name]
        if not group:
            raise KeyError(f"no hinge or joint group {name!r}")
        out += [HINGE_INDEX[h] for h in group[0].hinge_names]
    return out


def clamp_hinges(q: np.ndarray, margin: float = LIMIT_MARGIN) -> np.ndarray:
    """Hinge angles (..., 28) clamped into the model's ranges shrunk by ``margin``."""
    rng = joint_ranges()
    return np.clip(q, rng[:, 0] + margin, rng[:, 1] - margin)


@dataclass(frozen=True)
class PointTarget:
    """A point fixed on ``body`` (body-frame ``local`` offset) that should reach ``world`` (N, 3)."""

    body: str
    local: tuple[float, float, float]
    world: np.ndarray
    weight: float = 1.0


def solve_ik(
    qpos: np.ndarray,
    free: list[int],
    targets: list[PointTarget],
    q_ref: np.ndarray | None = None,
    pull: float = 1e-3,
    damping: float = 1e-4,
    iterations: int = 25,
) -> np.ndarray:
    """Move the ``free`` hinges of ``qpos`` (N, 35) so the target points reach their goals.

    Root and all other hinges stay as given. ``q_ref`` (N, 28) or (28,) is the pose the free
    hinges are pulled toward (default: their starting values). Returns a new (N, 35) array.
    """
    qpos = np.array(qpos, dtype=np.float64, copy=True)
    n = qpos.shape[0]
    free_t = torch.as_tensor(free)
    root_pos = torch.as_tensor(qpos[:, :3], dtype=DTYPE)
    root_rot = quat_to_matrix(torch.as_tensor(qpos[:, 3:7], dtype=DTYPE))
    q = torch.as_tensor(qpos[:, 7:], dtype=DTYPE)
    ref = torch.as_tensor(np.array(np.broadcast_to(q_ref if q_ref is not None else qpos[:, 7:], (n, 28))), dtype=DTYPE)
    rng = joint_ranges()
    lo = torch.as_tensor(rng[free, 0] + LIMIT_MARGIN, dtype=DTYPE)
    hi = torch.as_tensor(rng[free, 1] - LIMIT_MARGIN, dtype=DTYPE)
    bodies = torch.as_tensor([BODY_INDEX[t.body] for t in targets])
    local = torch.as_tensor(np.array([t.local for t in targets]), dtype=DTYPE)
    goal = torch.as_tensor(np.stack([np.broadcast_to(t.world, (n, 3)) for t in targets], axis=1), dtype=DTYPE)
    weight = torch.as_tensor(np.repeat([t.weight for t in targets], 3), dtype=DTYPE)
    eye = torch.eye(len(free), dtype=DTYPE)

    for _ in range(iterations):
        kin = forward_kinematics(root_pos, root_rot, q)
        pts = body_points(kin, bodies, local.expand(n, -1, -1))
        err = (goal - pts).reshape(n, -1)
        jac = point_jacobian(kin, bodies, pts)[..., 6 + free_t]  # (N, P, 3, F)
        jac = jac.reshape(n, -1, len(free))
        jtw = jac.transpose(1, 2) * weight
        lhs = jtw @ jac + (damping + pull) * eye
        rhs = (jtw @ err[..., None])[..., 0] + pull * (ref[:, free_t] - q[:, free_t])
        step = torch.linalg.solve(lhs, rhs)
        q[:, free_t] = torch.clamp(q[:, free_t] + step, lo, hi)
    qpos[:, 7:] = q.numpy()
    return qpos


def body_point_positions(qpos: np.ndarray, body: str, local: tuple[float, float, float]) -> np.ndarray:
    """World positions (N, 3) of a point fixed on ``body`` for poses ``qpos`` (N, 35)."""
    q = torch.as_tensor(np.asarray(qpos), dtype=DTYPE)
    kin = forward_kinematics(q[:, :3], quat_to_matrix(q[:, 3:7]), q[:, 7:])
    idx = torch.as_tensor([BODY_INDEX[body]])
    pts = body_points(kin, idx, torch.as_tensor([local], dtype=DTYPE).expand(len(q), -1, -1))
    return pts[:, 0].numpy()
