"""Body states of a fighter from its generalized coordinates, with the simulator's own
definitions (the same MuJoCo frame sensors the environment reads)."""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco.batch import Batch

from maaip.sim.humanoid import QPOS_SIZE, QVEL_SIZE, humanoid_model
from maaip.sim.observations import BodyStates
from maaip.sim.scene import body_state_model


def body_states_from_motion(qpos: np.ndarray, qvel: np.ndarray, n_threads: int = 0) -> BodyStates:
    """(T, 35) qpos and (T, 34) qvel of one fighter -> BodyStates with leading axis T."""
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != QPOS_SIZE or qvel.shape != (qpos.shape[0], QVEL_SIZE):
        raise ValueError(f"expected qpos (T, {QPOS_SIZE}) and qvel (T, {QVEL_SIZE}), got {qpos.shape} and {qvel.shape}")
    model, (pos_i, quat_i, lin_i, ang_i) = body_state_model()
    batch = Batch(model, nsim=len(qpos), nthread=n_threads)
    data = batch.bind("sensordata")  # bind before the call: outputs are filled by calls
    batch.bind("qpos")[:] = qpos
    batch.bind("qvel")[:] = qvel
    batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
    return BodyStates(
        pos=data[:, pos_i[0]], quat=data[:, quat_i[0]], linvel=data[:, lin_i[0]], angvel=data[:, ang_i[0]]
    )


def motion_qvel(qpos: np.ndarray, rate: float) -> np.ndarray:
    """(T, 35) qpos sampled at ``rate`` Hz -> (T, 34) qvel, with MuJoCo's own differences.

    Central differences ``mj_differentiatePos(q[t-1], q[t+1]) / (2 dt)`` inside the clip and
    one-sided ones at its ends, so the root's angular velocity is in MuJoCo's convention
    (body frame of the free joint) and hinge rates match what the simulator integrates.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != QPOS_SIZE:
        raise ValueError(f"expected qpos (T, {QPOS_SIZE}), got {qpos.shape}")
    if rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    n = len(qpos)
    qvel = np.zeros((n, QVEL_SIZE))
    if n < 2:
        return qvel
    model = humanoid_model()
    dt = 1.0 / rate
    for t in range(n):
        before, after = max(t - 1, 0), min(t + 1, n - 1)
        mujoco.mj_differentiatePos(model, qvel[t], (after - before) * dt, qpos[before], qpos[after])
    return qvel
