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
    """

    received: np.ndarray
    dealt: np.ndarray
    by_body: np.ndarray
    pairwise: np.ndarray


def damage_from_sensordata(sensordata: np.ndarray, layout: SensorLayout) -> Damage:
    """Damage from sensordata rows of shape (n, substeps, nsensordata) (or (n, nsensordata))."""
    if sensordata.ndim == 2:
        sensordata = sensordata[:, None, :]
    idx = layout.contact_normal  # (F, F, 3, slots), -1 where i == j
    forces = np.abs(sensordata[:, :, np.maximum(idx, 0)])  # (n, S, F, F, 3, slots)
    forces = np.where(idx >= 0, forces, 0.0).sum(axis=-1).mean(axis=1)  # (n, F, F, 3)
    pairwise = forces.sum(axis=-1)
    return Damage(
        received=pairwise.sum(axis=2),
        dealt=pairwise.sum(axis=1),
        by_body=forces.sum(axis=2),
        pairwise=pairwise,
    )
