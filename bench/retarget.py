"""Retargeting accuracy and speed against plain per-frame IK, on synthetic truth.

Ground truth: a ``maaip synth`` sparring take (two fighters, known qpos at 200 Hz), sampled at
30 Hz; markers by forward kinematics at the Qualisys Animation set's nominal offsets (what the
synthesiser does). Two conditions: clean markers, and markers with 3 mm Gaussian noise per
axis plus gaps (10 % of the samples missing, in runs of 1-8 frames).

Solvers on the same clips, in the same run:

* ``batched``: :func:`maaip.data.retarget.retarget_take` (calibration, multi-start warm start,
  batched Levenberg-Marquardt over all frames, floor, two-actor refinement);
* ``per-frame IK``: :func:`maaip.sim.ik.per_frame_ik`, MuJoCo Jacobian damped least squares one
  frame at a time, warm-started from the previous frame (frame 0 from the truth's root and the
  rest pose, known marker offsets, no floor or scale to estimate: all of which favour the
  baseline); it runs on the first ``--baseline-frames`` frames (default: all). Set
  OPENBLAS_NUM_THREADS=1 on a shared machine, or its 34 x 34 solves thrash.

Printed per solver and condition: mean and max marker RMSE (mm, against the *clean* markers),
joint-angle error (deg, mean over hinges and frames), root error (mm), foot penetration (mm,
max), actor-frames/s (torch on ``--threads`` threads; the machine has 2 cores; both solvers warmed
up on a short clip first, the batched one timed as the median of ``--repeats`` runs). Goals: >= 1000
actor-frames/s; marker RMSE <= 10 mm clean, <= 20 mm noisy; joint error <= 5 deg. The last
line is the speed ratio batched / per-frame IK.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from maaip.data.fk import body_points, forward_kinematics_qpos
from maaip.data.markersets import load_markerset
from maaip.data.retarget import RetargetSettings, retarget_take
from maaip.data.retarget.contact import penetration
from maaip.data.retarget.solve import foot_penetration, Pose
from maaip.data.synth.take import make_spar
from maaip.data.takes import ActorTake, Clip, Take
from maaip.sim.humanoid import BODY_NAMES, standing_qpos
from maaip.sim.ik import per_frame_ik

RATE = 30.0


def truth_motion(seconds: float, seed: int) -> np.ndarray:
    """(2, T, 35) sparring qpos at 30 Hz."""
    spar = make_spar(seconds, seed=seed)
    frames = np.round(np.arange(0, (spar.n_frames - 1) / spar.rate, 1 / RATE) * spar.rate).astype(int)
    return spar.qpos[:, frames]


def markers(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ms = load_markerset("qualisys_animation")
    body = np.array([BODY_NAMES.index(m.body) for m in ms.markers])
    local = np.array([m.offset for m in ms.markers])
    pos = body_points(forward_kinematics_qpos(qpos), torch.as_tensor(body), torch.as_tensor(local)).numpy()
    return body, local, pos


def corrupt(pos: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    out = pos + rng.normal(0.0, 0.003, pos.shape)
    n_frames, n_markers = pos.shape[:2]
    missing = np.zeros((n_frames, n_markers), dtype=bool)
    while missing.mean() < 0.10:
        m, t, length = rng.integers(n_markers), rng.integers(n_frames), rng.integers(1, 9)
        missing[t:t + length, m] = True
    out[missing] = np.nan
    return out


def scores(qpos: np.ndarray, truth: np.ndarray, body: np.ndarray, local: np.ndarray, clean: np.ndarray) -> dict:
    fitted = body_points(forward_kinematics_qpos(qpos), torch.as_tensor(body), torch.as_tensor(local)).numpy()
    rmse = 1000 * np.sqrt(((fitted - clean) ** 2).sum(-1).mean(1))
    return {"rmse_mean": float(rmse.mean()), "rmse_max": float(rmse.max()),
            "joint_deg": float(np.degrees(np.abs(qpos[:, 7:] - truth[:, 7:])).mean()),
            "root_mm": float(1000 * np.linalg.norm(qpos[:, :3] - truth[:, :3], axis=1).mean()),
            "foot_mm": float(1000 * foot_penetration(Pose.from_qpos(qpos)).max())}


def bench_take(positions: list[np.ndarray], names: list[str]) -> Take:
    """A two-actor take of marker positions (T, M, 3) per actor, already at 30 Hz."""
    return Take("bench", ["bench"], [""], "synthetic", "markers", RATE, RATE, "qualisys_animation",
                {a: ActorTake([f"{a}_{n}" for n in names], "qualisys_animation", [Clip(p.astype(np.float32), 0.0, RATE)])
                 for a, p in zip("AB", positions)})


def warm_up(body: np.ndarray, local: np.ndarray, pos: np.ndarray, truth0: np.ndarray, names: list[str],
            threads: int) -> None:
    """One short untimed run of each solver: first calls build caches and torch/MuJoCo state."""
    retarget_take(bench_take([pos, pos + np.array([1.5, 0.0, 0.0])], names), RetargetSettings(threads=threads))
    init = standing_qpos()
    init[:7] = truth0[:7]
    per_frame_ik(body, local, pos, init)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--baseline-frames", type=int, default=100000, help="frames per actor for the baseline")
    parser.add_argument("--no-contact", action="store_true", help="skip the two-actor refinement")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs of the batched solver (median)")
    args = parser.parse_args()
    truth = truth_motion(args.seconds, args.seed)
    n_actors, n_frames = truth.shape[:2]
    body, local, clean = zip(*(markers(q) for q in truth))
    rng = np.random.default_rng(args.seed)
    conditions = {"clean": list(clean), "noisy": [corrupt(c, rng) for c in clean]}
    names = load_markerset("qualisys_animation").names()
    print(f"truth: synthetic sparring take, {n_actors} actors x {n_frames} frames at {RATE:g} Hz; "
          f"torch threads {args.threads}")
    print(f"{'solver':14s} {'data':6s} {'RMSE mean':>10s} {'RMSE max':>9s} {'joint deg':>10s} {'root mm':>8s} "
          f"{'foot mm':>8s} {'frames/s':>9s}")
    rates = {}
    warm_up(body[0], local[0], clean[0][:30], truth[0, 0], names, args.threads)
    for cond, pos in conditions.items():
        take = bench_take(pos, names)
        settings = RetargetSettings(threads=args.threads, contact=not args.no_contact)
        seconds = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = retarget_take(take, settings)
            seconds.append(time.perf_counter() - t0)
        rate = n_actors * n_frames / float(np.median(seconds))
        rates.setdefault("batched", []).append(rate)
        fits = [result.actors[a][0].qpos for a in "AB"]
        s = [scores(q, t, b, lo, c) for q, t, b, lo, c in zip(fits, truth, body, local, clean)]
        pen = 1000 * penetration(fits[0], fits[1]).max()
        print(f"{'batched':14s} {cond:6s} {np.mean([x['rmse_mean'] for x in s]):10.2f} "
              f"{max(x['rmse_max'] for x in s):9.1f} {np.mean([x['joint_deg'] for x in s]):10.2f} "
              f"{np.mean([x['root_mm'] for x in s]):8.1f} {max(x['foot_mm'] for x in s):8.1f} {rate:9.0f}"
              f"   (scale {result.scale:.3f}, floor {1000 * (result.floor or 0.0):+.1f} mm, max interpenetration {pen:.0f} mm)")
        # baseline: per-frame IK on the first frames of each actor
        nb = min(args.baseline_frames, n_frames)
        s_base, t_base = [], 0.0
        for a in range(n_actors):
            init = standing_qpos()
            init[:7] = truth[a, 0, :7]
            t0 = time.perf_counter()
            q = per_frame_ik(body[a], local[a], pos[a][:nb], init)
            t_base += time.perf_counter() - t0
            s_base.append(scores(q, truth[a, :nb], body[a], local[a], clean[a][:nb]))
        base_rate = n_actors * nb / t_base
        rates.setdefault("ik", []).append(base_rate)
        print(f"{'per-frame IK':14s} {cond:6s} {np.mean([x['rmse_mean'] for x in s_base]):10.2f} "
              f"{max(x['rmse_max'] for x in s_base):9.1f} {np.mean([x['joint_deg'] for x in s_base]):10.2f} "
              f"{np.mean([x['root_mm'] for x in s_base]):8.1f} {max(x['foot_mm'] for x in s_base):8.1f} "
              f"{base_rate:9.0f}   (first {nb} frames)")
    print(f"speed ratio batched / per-frame IK: {np.mean(rates['batched']) / np.mean(rates['ik']):.1f}")


if __name__ == "__main__":
    main()
