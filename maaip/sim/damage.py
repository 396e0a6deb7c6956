"""Damage accounting: contact normal forces that fighters apply to each other's
head, torso and pelvis (the paper's |f_opp→self| and |f_self→opp|).

Forces come from MuJoCo contact sensors (normal component of each matched contact, the
largest ``DAMAGE_SLOTS`` contacts per body pair). The environment reads them once per
policy step, at its last physics substep (as Isaac Gym, the paper's simulator, reports
contact forces): an unbiased sample of the step's mean force, in newtons, whose episode sum
is the paper's cumulative damage. Reading every substep cost a third of the throughput.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maaip.sim.scene import SensorLayout


@dataclass(frozen=True)
class Damage:
    """Damage of one policy step, batched over simulations.

    received: (n, F) N on each fighter's head + torso + pelvis, from all opponents.
    dealt: (n, F) N that each fighter applied to its opponents' head + torso + pelvis.
    by_body: (n, F, 3) received, split over DAMAGE_BODIES (head, torso, pelvis).
    pairwise: (n, F, F) [i, j] = received by i from j.
    dealt_by_hands: (n, F) the part of ``dealt`` that each fighter's hands applied (punches;
        the rest is body contact: clinches, shoulders, hips). Its own sensors keep their own
        largest contacts, so in a pile-up of more than DAMAGE_SLOTS contacts on one body the
        two may differ slightly.
    """

    received: np.ndarray
    dealt: np.ndarray
    by_body: np.ndarray
    pairwise: np.ndarray
    dealt_by_hands: np.ndarray


def _normal_forces(sensordata: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """|normal force| at ``idx`` (any shape, -1 = none), summed over its last axis (the slots)
    and averaged over substeps: (n, S, nsensordata) -> (n, *idx.shape[:-1])."""
    forces = np.abs(sensordata[:, :, np.maximum(idx, 0)])
    return np.where(idx >= 0, forces, 0.0).sum(axis=-1).mean(axis=1)


def damage_from_sensordata(sensordata: np.ndarray, layout: SensorLayout) -> Damage:
    """Damage from sensordata rows of shape (n, substeps, nsensordata) (or (n, nsensordata))."""
    if sensordata.ndim == 2:
        sensordata = sensordata[:, None, :]
    forces = _normal_forces(sensordata, layout.contact_normal)  # (n, F, F, 3)
    pairwise = forces.sum(axis=-1)
    by_hands = _normal_forces(sensordata, layout.strike_normal).sum(axis=(-2, -1))  # (n, F_received, F_dealt)
    return Damage(
        received=pairwise.sum(axis=2),
        dealt=pairwise.sum(axis=1),
        by_body=forces.sum(axis=2),
        pairwise=pairwise,
        dealt_by_hands=by_hands.sum(axis=1),
    )
