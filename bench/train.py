"""Training throughput of the ``cpu`` preset and where the time goes.

Runs a few iterations of the trainer (demonstrations: short random bouts, which is all a speed
measurement needs) and reports agent-steps/s with the time split per phase (environment =
physics + observations, policy inference, discriminator rewards, discriminator update, PPO
update). In the same run it measures the standalone cost of the same work: FightEnv stepping
from the trainer's own scene states (physics, observations, damage, falls, resets; with raw
mujoco.batch physics and the observation function alone as sub-rows), and the same network passes (policy inference, discriminator scoring, discriminator and PPO
forward + backward + optimiser steps at the same batch sizes). The figure (last line) is the
training overhead: trainer time / sum of standalone compute - 1. Goal: <= 0.25.

The same run first trains with the updates on one torch thread (``run.update_threads = 1``, the
rollout's count) as the baseline, and prints the preset's speed-up over it: the updates run
while the physics is idle, so on 2 cores they can take both.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import numpy as np
import torch
from mujoco.batch import Batch

from maaip.rl.config import TrainConfig, cpu_preset
from maaip.rl.demos import Demonstrations, from_arrays
from maaip.rl.discriminator import disc_reward, discriminator_loss
from maaip.rl.mappo import bound_loss
from maaip.rl.trainer import Trainer
from maaip.sim.actions import action_to_hinge_targets
from maaip.sim.env import EnvConfig, FightEnv
from maaip.sim.observations import BodyStates, observe
from maaip.threads import torch_threads

PHASES = ("time_env", "time_policy", "time_disc_reward", "time_disc_update", "time_ppo")


def random_demos(seed: int = 0, steps: int = 60, n: int = 16):
    env = FightEnv(n, seed=seed, config=EnvConfig(random_start=False))
    rng = np.random.default_rng(seed)
    obs, nxt, qp, qv = [], [], [], []
    for _ in range(steps):
        q, v = env.fighter_states()
        qp.append(q), qv.append(v), obs.append(env.obs.copy())
        r = env.step(rng.normal(0, 0.1, (n, 2, 28)))
        nxt.append(r.terminal_obs[..., :223])
    obs, nxt = np.concatenate(obs), np.concatenate(nxt)
    return from_arrays(obs.reshape(-1, 274)[:, :223], nxt.reshape(-1, 223), [obs[:, 0], obs[:, 1]],
                       [nxt[:, 0], nxt[:, 1]], np.concatenate(qp), np.concatenate(qv))


def standalone_env(trainer: Trainer, steps: int) -> float:
    """Seconds for ``steps`` FightEnv steps from the trainer's current scene states, with
    actions drawn like the early policy's (rest pose + the policy's noise)."""
    env = trainer.env
    twin = FightEnv(env.n_envs, seed=1, config=env.config, n_threads=trainer.config.run.physics_threads)
    if env._reference is not None:
        twin.set_reference_states(*env._reference)
    qpos, qvel = env.fighter_states()
    twin.reset_to_states(np.arange(env.n_envs), qpos, qvel)
    rng = np.random.default_rng(0)
    scale = trainer.policy.action_scale.numpy() * trainer.config.policy.sigma
    start = time.perf_counter()
    for _ in range(steps):
        twin.step(rng.normal(size=(env.n_envs, 2, 28)) * scale)
    return time.perf_counter() - start


def standalone_physics(trainer: Trainer, steps: int) -> tuple[float, float]:
    """Seconds for ``steps`` policy steps of raw physics, and of observations, on the same scenes."""
    env = trainer.env
    raw = Batch(env.model, nsim=env.n_envs, nthread=trainer.config.run.physics_threads, persistent=True)
    raw.reset()
    ctrl = raw.bind("ctrl")
    rng = np.random.default_rng(0)
    scale = trainer.policy.action_scale.numpy()
    start = time.perf_counter()
    for _ in range(steps):
        targets = action_to_hinge_targets(rng.normal(0, 0.05, (env.n_envs, 2, 28)) * scale)
        for f in range(2):
            ctrl[:, env.scene.ctrl_index[f]] = targets[:, f]
        raw.step(nstep=env.scene.substeps)
    physics = time.perf_counter() - start
    states = env.body_states()
    opp = BodyStates(pos=states.pos[:, ::-1], quat=states.quat[:, ::-1], linvel=states.linvel[:, ::-1],
                     angvel=states.angvel[:, ::-1])
    start = time.perf_counter()
    for _ in range(steps):
        observe(states, opp)
    return physics, time.perf_counter() - start


def standalone_networks(trainer: Trainer) -> dict[str, float]:
    """Seconds of the same network passes one iteration makes, on random inputs."""
    cfg = trainer.config
    T, n, F = cfg.run.horizon, cfg.run.n_envs, 2
    g = torch.Generator().manual_seed(0)
    out = {}
    obs = torch.randn(n, F, 274)
    ids = torch.arange(F).expand(n, F)
    with torch.no_grad():
        start = time.perf_counter()
        for _ in range(T):
            mu = trainer.policy.mean(trainer.obs_normalizer(obs), ids)
            u = trainer.policy.sample(mu, g)
            trainer.policy.log_prob(mu, u)
        out["time_policy"] = time.perf_counter() - start
    with torch_threads(trainer.update_threads):  # as the trainer runs them
        out.update(standalone_updates(trainer, g))
    return out


def standalone_updates(trainer: Trainer, g: torch.Generator) -> dict[str, float]:
    """Seconds of one iteration's discriminator scoring and updates and PPO update."""
    cfg = trainer.config
    T, n, F = cfg.run.horizon, cfg.run.n_envs, 2
    out = {}
    with torch.no_grad():
        start = time.perf_counter()
        disc_reward(trainer.discs[0](torch.randn(T, n, F, 446)), "gail", 2.0)
        for k in (1, 2):
            disc_reward(trainer.discs[k](torch.randn(T, n, 497)), "gail", 2.0)
        out["time_disc_reward"] = time.perf_counter() - start
    # Copies, so the trainer's own networks and optimisers are untouched.
    import copy

    discs = [copy.deepcopy(d) for d in trainer.discs]
    opts = [torch.optim.Adam(d.net.parameters(), lr=1e-5) for d in discs]
    k = cfg.disc.minibatch
    start = time.perf_counter()
    for d, opt in zip(discs, opts):
        for _ in range(cfg.disc.updates_per_iteration):
            x_demo, x_agent = torch.randn(k, d.in_size), torch.randn(k, d.in_size)
            d.normalizer.update(torch.cat([x_demo, x_agent]))
            terms = discriminator_loss(d, x_demo, x_agent, "gail", 5.0, 0.01, 1e-4)
            opt.zero_grad()
            terms.loss.backward()
            opt.step()
    out["time_disc_update"] = time.perf_counter() - start
    policy, value = copy.deepcopy(trainer.policy), copy.deepcopy(trainer.value)
    popt, vopt = torch.optim.Adam(policy.parameters()), torch.optim.Adam(value.parameters())
    m = T * n * F
    mb = m // cfg.ppo.minibatches
    feats, state = torch.randn(mb, 274), torch.randn(mb, 548)
    fid = torch.randint(0, 2, (mb,), generator=g)
    u_old = torch.randn(mb, 28)
    start = time.perf_counter()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.run.bf16):
        # Batch preparation passes: values of the states, terminal states and last states, and
        # the old log-probabilities under the updated observation statistics.
        for rows in (T * n, T * n, n):
            value(torch.randn(rows, 548))
        policy.mean(torch.randn(m, 274), torch.randint(0, 2, (m,), generator=g))
    for _ in range(cfg.ppo.epochs * cfg.ppo.minibatches):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.run.bf16):
            mu = policy.mean(feats, fid).float()
            v = value(state).float().gather(1, fid[:, None])
        ratio = torch.exp(policy.log_prob(mu, u_old) - policy.log_prob(mu.detach(), u_old))
        loss = -ratio.mean() + (v ** 2).mean() + bound_loss(mu, 1.0)
        popt.zero_grad(), vopt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        torch.nn.utils.clip_grad_norm_(value.parameters(), 1.0)
        popt.step(), vopt.step()
    out["time_ppo"] = time.perf_counter() - start
    return out


def train(config: TrainConfig, demos: Demonstrations) -> tuple[list[dict], Trainer]:
    """Train ``config`` on ``demos``; the iterations' metrics after the warm-up one."""
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, demos, tmp, progress=rows.append)
        trainer.train()
    return rows[1:], trainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--iterations", type=int, default=5, help="timed iterations (after one warm-up)")
    parser.add_argument("--envs", type=int, default=None, help="override the preset's environment count")
    parser.add_argument("--bf16", action="store_true")
    args = parser.parse_args()
    config = cpu_preset()
    if args.envs:
        config.run.n_envs = args.envs
    config.run.bf16 = args.bf16
    config.run.iterations = args.iterations + 1
    config.run.checkpoint_every = 10**9
    demos = random_demos()
    baseline_rows, _ = train(replace(config, run=replace(config.run, update_threads=1)), demos)
    rows, trainer = train(config, demos)
    T, n = config.run.horizon, config.run.n_envs
    steps = T * len(rows)
    total = sum(r["time_total"] for r in rows)
    split = {p: sum(r[p] for r in rows) for p in PHASES}
    env_alone = standalone_env(trainer, steps)
    physics, obs = standalone_physics(trainer, steps)
    nets = {k: v * len(rows) for k, v in standalone_networks(trainer).items()}
    rollout_threads = torch.get_num_threads()
    print(f"cpu preset: {n} envs x 2 fighters, horizon {T}, policy {config.policy.hidden}, "
          f"disc minibatch {config.disc.minibatch}, torch threads {rollout_threads} in rollouts and "
          f"{trainer.update_threads} in updates, bf16 {args.bf16}")
    print(f"training: {2 * steps * n / total:,.0f} agent-steps/s over {len(rows)} iterations ({total:.2f} s)")
    print(f"{'phase':<18}{'trainer s':>10}{'share':>8}{'standalone s':>14}")
    standalone = {"time_env": env_alone, **nets}
    for p in PHASES:
        print(f"{p[5:]:<18}{split[p]:>10.3f}{split[p] / total:>8.1%}{standalone[p]:>14.3f}")
    print(f"{'  raw physics':<18}{'':>10}{'':>8}{physics:>14.3f}   (mujoco.batch from a standing start)")
    print(f"{'  observations':<18}{'':>10}{'':>8}{obs:>14.3f}   (observe() on the same body states)")
    other = total - sum(split.values())
    print(f"{'other':<18}{other:>10.3f}{other / total:>8.1%}")
    baseline = sum(r["time_total"] for r in baseline_rows)
    print(f"updates on 1 torch thread (baseline, same run): {2 * steps * n / baseline:,.0f} agent-steps/s; "
          f"speed-up {baseline / total:.2f}x with {trainer.update_threads}")
    compute = sum(standalone.values())
    print(f"standalone compute {compute:.3f} s, trainer {total:.3f} s")
    print(f"training overhead vs standalone compute: {total / compute - 1:+.1%} (goal <= +25%)")


if __name__ == "__main__":
    main()
