"""Plain per-frame inverse kinematics with MuJoCo's Jacobians: the retargeting baseline.

One frame at a time, warm-started from the previous frame's solution, damped least squares
(Levenberg-Marquardt with a fixed damping) on the stacked point residuals::

    δ = Jᵀ (J Jᵀ + λ² I)⁻¹ e,   qpos ← qpos ⊕ δ (mj_integratePos),  hinges clamped to limits

with J the 3M x 34 translational Jacobian of the marker points (mj_jac). This is what common
retargeting tools do; ``bench/retarget.py`` compares it with the batched solver of
:mod:`maaip.data.retarget.solve`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from maaip.sim.humanoid import BODY_NAMES, humanoid_model


def per_frame_ik(body: np.ndarray, local: np.ndarray, positions: np.ndarray, init: np.ndarray,
                 iterations: int = 20, damping: float = 0.05, tolerance: float = 1e-6) -> np.ndarray:
    """(T, 35) qpos fitting points ``local`` (M, 3) on bodies ``body`` (M,) (indices into
    BODY_NAMES) to ``positions`` (T, M, 3) (NaN = missing); ``init`` (35,) starts frame 0."""
    model = humanoid_model()
    data = mujoco.MjData(model)
    ids = np.array([model.body(BODY_NAMES[b]).id for b in body])
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    jacp = np.zeros((3, model.nv))
    q = np.asarray(init, dtype=np.float64).copy()
    out = np.zeros((len(positions), model.nq))
    for t, target in enumerate(positions):
        valid = np.flatnonzero(np.isfinite(target).all(1))
        for _ in range(iterations):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            points = data.xpos[ids[valid]] + np.einsum("mij,mj->mi", data.xmat[ids[valid]].reshape(-1, 3, 3),
                                                       local[valid])
            err = (target[valid] - points).ravel()
            jac = np.zeros((3 * len(valid), model.nv))
            for k, m in enumerate(valid):
                mujoco.mj_jac(model, data, jacp, None, points[k], ids[m])
                jac[3 * k:3 * k + 3] = jacp
            # Jᵀ (J Jᵀ + λ² I)⁻¹ e = (JᵀJ + λ² I)⁻¹ Jᵀ e: the 34 x 34 form is the cheaper one
            step = np.linalg.solve(jac.T @ jac + damping ** 2 * np.eye(model.nv), jac.T @ err)
            mujoco.mj_integratePos(model, q, step, 1.0)
            q[7:] = np.clip(q[7:], lo, hi)
            if np.linalg.norm(step) < tolerance:
                break
        out[t] = q
    return out
