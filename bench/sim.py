"""FightEnv speed against raw physics stepping of the same scene batch.

Prints policy steps/s of FightEnv (random actions; observations, damage and falls
computed) and of bare ``mujoco.batch.Batch.step(nstep=4)`` on the same model with the same
kind of actions, measured alternately in one run; the figure (last line) is their ratio.
Goal: >= 0.8 at N = 256 on 2 cores.

Physics cost depends on the state (fighters lying on the floor or tangled make more
contacts), so the raw baseline simulates the same states: each raw round starts from the
environment's current states, and a scene whose pelvis drops below the fall height restarts
from an initial state drawn as the environment draws them.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from mujoco.batch import Batch

from maaip.sim.actions import action_bounds, action_to_hinge_targets
from maaip.sim.env import FightEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=60, help="policy steps per timed round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args()

    env = FightEnv(args.envs, seed=0, n_threads=args.threads)
    raw = Batch(env.model, nsim=args.envs, nthread=args.threads, persistent=True)
    raw.reset()
    raw_ctrl = raw.bind("ctrl")
    raw_qpos = raw.bind("qpos")
    raw_qvel = raw.bind("qvel")
    qpos_index, qvel_index = env.scene.qpos_index, env.scene.qvel_index
    root_z = env.scene.qpos_index[:, 2]
    rng = np.random.default_rng(0)
    low, high = action_bounds()
    scale = 0.2 * np.maximum(np.abs(low), np.abs(high))
    ctrl_index = env.scene.ctrl_index

    def random_actions() -> np.ndarray:
        return rng.normal(size=(args.envs, 2, 28)) * scale

    def time_env() -> float:
        start = time.perf_counter()
        for _ in range(args.steps):
            env.step(random_actions())
        return args.envs * args.steps / (time.perf_counter() - start)

    raw_resets = [0]

    def restart(ids: np.ndarray) -> None:
        raw.reset(ids)
        qpos, qvel = env.initial_states(len(ids))
        for f in range(2):
            raw_qpos[ids[:, None], qpos_index[f]] = qpos[:, f]
            raw_qvel[ids[:, None], qvel_index[f]] = qvel[:, f]

    def time_raw() -> float:
        raw_qpos[:], raw_qvel[:] = env.batch.bind("qpos"), env.batch.bind("qvel")
        start = time.perf_counter()
        for _ in range(args.steps):
            targets = action_to_hinge_targets(random_actions())
            for f in range(2):
                raw_ctrl[:, ctrl_index[f]] = targets[:, f]
            raw.step(nstep=env.scene.substeps)
            fallen = np.flatnonzero((raw_qpos[:, root_z] < env.config.fall_pelvis_height).any(axis=1))
            if fallen.size:
                restart(fallen)
                raw_resets[0] += fallen.size
        return args.envs * args.steps / (time.perf_counter() - start)

    time_env(), time_raw()  # warm-up
    env_rates, raw_rates = [], []
    for _ in range(args.rounds):
        env_rates.append(time_env())
        raw_rates.append(time_raw())
    env_rate, raw_rate = statistics.median(env_rates), statistics.median(raw_rates)
    print(f"scenes: {args.envs}, policy steps per round: {args.steps}, rounds: {args.rounds}")
    print(f"FightEnv:          {env_rate:10,.0f} scene policy steps/s  ({env_rate * 4:,.0f} physics steps/s)")
    print(f"raw batch physics: {raw_rate:10,.0f} scene policy steps/s  ({raw_rate * 4:,.0f} physics steps/s)")
    print(f"FightEnv falls {env.falls.tolist()}, blow-ups {env.blowups}; raw scene resets {raw_resets[0]}")
    print(f"ratio FightEnv / raw physics: {env_rate / raw_rate:.3f}")


if __name__ == "__main__":
    main()
