"""The MAAIP training loop (the paper's Algorithm 1).

Per iteration:
1. roll out ``horizon`` policy steps in every scene with the shared policy (both fighters);
2. merge the rollout (and as many demonstrations) into each discriminator's input
   statistics, score every transition with the motion prior D^M(o_self_t, o_self_t+1) and
   the fighter's interaction prior D^I_i(o_t, o_self_t+1), add the control reward, weight
   them by the schedule: r = w_M r_M + w_I r_I + w_C r_C;
3. update D^M and each D^I_i on demonstrations vs. fresh + replayed agent transitions;
4. merge the rollout into the observation statistics, then the MAPPO update of the policy
   and the centralised value (GAE / TD(lambda));
5. log, checkpoint.

The last transition of an episode uses the state the episode ended in (never the reset
state); scenes whose physics blew up are dropped from every loss. At the end of every
iteration each scene is re-seated on its own current state (``reset_to_states``), which
clears the solver's warm start: a run resumed from a checkpoint then steps exactly as the
uninterrupted run does.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from maaip.errors import MaaipError
from maaip.rl import distributed as dist_utils
from maaip.rl.checkpoint import FORMAT as CHECKPOINT_FORMAT
from maaip.rl.checkpoint import rank_state_path, read_rank_state, save_checkpoint, write_rank_state
from maaip.rl.config import TrainConfig, from_dict, save_toml, to_dict
from maaip.rl.demos import FULL_SIZE, SELF_SIZE, Demonstrations
from maaip.rl.discriminator import Discriminator, discriminator_loss, disc_reward
from maaip.rl.logging import DISC_TERMS, RunLogger
from maaip.rl.mappo import MAPPO, PPOBatch, bootstrap_values, gae
from maaip.rl.networks import CentralValue, GaussianPolicy
from maaip.rl.normalizer import RunningNormalizer
from maaip.rl.replay import ReplayBuffer
from maaip.rl.rewards import (OPPONENT_XY, ROOT_HEIGHT, ROOT_VELOCITY_XY, HeadingTargets, damage_max_control,
                              damage_min_control, heading_in_local_frame, heading_reward, root_yaw)
from maaip.rl.schedule import RewardSchedule
from maaip.threads import available_cores, torch_threads

N_FIGHTERS = 2
ACTION_SIZE = 28
DISC_NAMES = ("dm", "di0", "di1")


class TrainError(MaaipError):
    """Training cannot start or continue."""


@dataclass
class TrainSummary:
    run_dir: Path
    iterations: int
    interrupted: bool
    last_metrics: dict[str, float] = field(default_factory=dict)
    #: False on the non-zero ranks of a torchrun job (they print nothing).
    is_main: bool = True


def _seed_for(seed: int, rank: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, rank, stream]).generate_state(1)[0])


class Trainer:
    """Owns the environment, the networks and their optimisers; ``train()`` runs the loop."""

    def __init__(self, config: TrainConfig, demos: Demonstrations, run_dir: Path | str,
                 resume_state: dict | None = None, progress: Callable[[dict], None] | None = None) -> None:
        from maaip.sim.actions import action_bounds
        from maaip.sim.env import EnvConfig, FightEnv
        from maaip.sim.observations import FULL_SIZE as SIM_FULL, FULL_SPEC, SELF_SIZE as SIM_SELF

        assert (SIM_FULL, SIM_SELF) == (FULL_SIZE, SELF_SIZE)
        assert (FULL_SPEC.slices["root_height"].start, FULL_SPEC.slices["opp_root_pos"].start,
                FULL_SPEC.slices["body_linvel"].start) == (ROOT_HEIGHT, OPPONENT_XY.start, ROOT_VELOCITY_XY.start)
        self.config = config.validate()
        cfg = self.config
        self.demos = demos
        self.run_dir = Path(run_dir)
        self.progress = progress
        self.device = torch.device(cfg.run.device)
        if cfg.run.device.startswith("cuda") and not torch.cuda.is_available():
            raise TrainError("--device cuda asked for, but torch sees no CUDA device")
        self.dist = dist_utils.setup(cfg.run.device)
        if cfg.run.torch_threads > 0:
            torch.set_num_threads(cfg.run.torch_threads)
        self.update_threads = cfg.run.update_threads or max(1, available_cores() // self.dist.local_world_size)
        rank = self.dist.rank

        self.heading = cfg.reward.control == "heading"
        extra = 2 if self.heading else 0
        low, high = action_bounds()
        scale = torch.as_tensor(np.maximum(np.abs(low), np.abs(high)), dtype=torch.float32)

        torch.manual_seed(cfg.run.seed)  # identical initial networks on every rank
        self.obs_normalizer = RunningNormalizer(FULL_SIZE).to(self.device)
        self.policy = GaussianPolicy(FULL_SIZE + extra, cfg.policy.hidden, ACTION_SIZE, cfg.policy.sigma, scale).to(self.device)
        self.value = CentralValue(N_FIGHTERS * (FULL_SIZE + extra), cfg.value.hidden).to(self.device)
        self.value_normalizer = RunningNormalizer(1, clip=1e6).to(self.device)
        self.discs = [Discriminator(2 * SELF_SIZE, cfg.disc.hidden).to(self.device),
                      Discriminator(FULL_SIZE + SELF_SIZE, cfg.disc.hidden).to(self.device),
                      Discriminator(FULL_SIZE + SELF_SIZE, cfg.disc.hidden).to(self.device)]
        self.disc_optimizers = [torch.optim.Adam(d.net.parameters(), lr=cfg.disc.lr) for d in self.discs]
        self.ppo = MAPPO(self.policy, self.value, self.value_normalizer, cfg.ppo, cfg.policy.lr, cfg.value.lr,
                         cfg.value.normalize, bf16=cfg.run.bf16, device=cfg.run.device)
        self.replays = [ReplayBuffer(cfg.disc.replay_size, d.in_size, cfg.disc.replay_keep_probability, cfg.run.device)
                        for d in self.discs]
        self.demo_tensors = [demos.single.to(self.device), demos.interaction[0].to(self.device),
                             demos.interaction[1].to(self.device)]
        # Start the normalisers on the demonstrations, so the very first rewards and actions see sane inputs.
        for disc, data in zip(self.discs, self.demo_tensors):
            disc.normalizer.update(data)
        self._interaction_statistics_set = False
        self.obs_normalizer.update(torch.cat([d[:, :FULL_SIZE] for d in self.demo_tensors[1:]]))
        dist_utils.broadcast_parameters([self.policy, self.value, *self.discs])

        self.generator = torch.Generator().manual_seed(_seed_for(cfg.run.seed, rank, 1))
        self.rng = np.random.default_rng(_seed_for(cfg.run.seed, rank, 2))
        env_config = EnvConfig(max_steps=cfg.run.max_episode_steps, reference_probability=cfg.run.rsi_probability,
                               separation=tuple(cfg.run.start_separation))
        self.env = FightEnv(cfg.run.n_envs, seed=_seed_for(cfg.run.seed, rank, 3), config=env_config,
                            n_threads=cfg.run.physics_threads)
        if demos.ref_qpos is not None and len(demos.ref_qpos) and cfg.run.rsi_probability > 0:
            self.env.set_reference_states(demos.ref_qpos, demos.ref_qvel, cfg.run.rsi_probability)
            self.env.reset()
        self.targets = HeadingTargets(cfg.run.n_envs, N_FIGHTERS, cfg.reward.heading_resample_steps, self.rng)
        w_m, w_i, w_c = cfg.weights()
        s = cfg.schedule
        self.schedule = RewardSchedule(w_m, w_i, w_c, s.interaction_start, s.interaction_ramp, s.control_start, s.control_ramp)
        self.iteration = 0
        self.agent_steps = 0
        self.episode_return = np.zeros((cfg.run.n_envs, N_FIGHTERS))
        self._stop_signal: int | None = None
        if resume_state is not None:
            self._load_state(resume_state)
        self.logger = RunLogger(self.run_dir, enabled=self.dist.is_main)
        if resume_state is not None:
            self.logger.truncate_after(self.iteration - 1)
        if self.dist.is_main and resume_state is None:
            save_toml(self.run_dir / "config.toml", cfg)  # a resumed run's: with its next checkpoint

    # ------------------------------------------------------------ features
    def _heading_inputs(self) -> np.ndarray:
        """(n, F, 2) each fighter's target direction in its own heading frame."""
        qpos, _ = self.env.fighter_states()
        return heading_in_local_frame(self.targets.directions, root_yaw(qpos[..., 3:7]))

    def _policy_features(self, obs: torch.Tensor, heading: torch.Tensor | None) -> torch.Tensor:
        x = self.obs_normalizer(obs)
        return torch.cat([x, heading], dim=-1) if heading is not None else x

    def _value_state(self, features: torch.Tensor) -> torch.Tensor:
        """(..., F, in) per-fighter normalised features -> (..., F * in) centralised state."""
        return features.reshape(*features.shape[:-2], -1)

    # ------------------------------------------------------------- rollout
    @torch.no_grad()
    def _rollout(self) -> dict:
        cfg, env, dev = self.config, self.env, self.device
        T, n = cfg.run.horizon, cfg.run.n_envs
        buf = {
            "obs": torch.zeros((T, n, N_FIGHTERS, FULL_SIZE)),
            "terminal_obs": torch.zeros((T, n, N_FIGHTERS, FULL_SIZE)),
            "u": torch.zeros((T, n, N_FIGHTERS, ACTION_SIZE)),
            "heading": torch.zeros((T, n, N_FIGHTERS, 2)),
            "received": np.zeros((T, n, N_FIGHTERS)), "dealt": np.zeros((T, n, N_FIGHTERS)),
            "dealt_by_hands": np.zeros((T, n, N_FIGHTERS)),
            "control": np.zeros((T, n, N_FIGHTERS)),
            "terminated": np.zeros((T, n), dtype=bool), "truncated": np.zeros((T, n), dtype=bool),
            "blowup": np.zeros((T, n), dtype=bool), "fallen": np.zeros((T, n, N_FIGHTERS), dtype=bool),
        }
        ended = {"length": [], "return": [], "fell": [], "received": [], "dealt": []}
        buf["done_ids"] = []
        fighter_ids = torch.arange(N_FIGHTERS, device=dev).expand(n, N_FIGHTERS)
        t_env = t_policy = 0.0
        distance = 0.0
        for t in range(T):
            t0 = time.perf_counter()
            obs = torch.from_numpy(env.obs.copy())
            heading = torch.from_numpy(self._heading_inputs().astype(np.float32)) if self.heading else None
            # fp32 here even with bf16 on: casts cost more than they save on a batch of 2 n rows.
            mu = self.policy.mean(self._policy_features(obs.to(dev), None if heading is None else heading.to(dev)),
                                  fighter_ids)
            u = self.policy.sample(mu, self.generator)
            actions = self.policy.to_action(u).cpu().numpy()
            t1 = time.perf_counter()
            result = env.step(actions)
            t2 = time.perf_counter()
            t_env += t2 - t1
            buf["obs"][t] = obs
            buf["terminal_obs"][t] = torch.from_numpy(result.terminal_obs)
            buf["u"][t] = u.cpu()
            if heading is not None:
                buf["heading"][t] = heading
            buf["received"][t] = result.damage.received
            buf["dealt"][t] = result.damage.dealt
            buf["dealt_by_hands"][t] = result.damage.dealt_by_hands
            buf["terminated"][t] = result.terminated
            buf["truncated"][t] = result.truncated
            buf["blowup"][t] = result.blowup
            buf["fallen"][t] = result.fallen
            if cfg.reward.control == "damage-min":
                buf["control"][t] = damage_min_control(cfg.reward, result.damage.received, result.terminal_obs)
            elif cfg.reward.control == "damage-max":
                buf["control"][t] = damage_max_control(cfg.reward, result.damage.dealt, result.terminal_obs)
            elif cfg.reward.control == "heading":
                buf["control"][t] = heading_reward(self.targets.directions, result.root_linvel,
                                                   cfg.reward.heading_speed, cfg.reward.heading_error_scale)
                self.targets.step(result.done)
            distance += float(np.linalg.norm(result.terminal_obs[..., OPPONENT_XY], axis=-1).mean())
            done = result.done
            for i in np.flatnonzero(done & ~result.blowup):
                ended["length"].append(result.episode_length[i])
                ended["fell"].append(bool(result.terminated[i]))
                ended["received"].append(result.episode_received[i].mean())
                ended["dealt"].append(result.episode_dealt[i].mean())
            buf["done_ids"].append(np.flatnonzero(done & ~result.blowup))
            t_policy += t1 - t0
        buf["last_obs"] = torch.from_numpy(env.obs.copy())
        buf["last_heading"] = (torch.from_numpy(self._heading_inputs().astype(np.float32)) if self.heading
                               else torch.zeros((n, N_FIGHTERS, 2)))
        buf["ended"] = ended
        buf["distance"] = distance / T
        buf["time_env"], buf["time_policy"] = t_env, t_policy
        return buf

    # ------------------------------------------------------------- rewards
    @torch.no_grad()
    def _disc_inputs(self, buf: dict) -> list[torch.Tensor]:
        """(T, n, F, ·) agent inputs of D^M (both fighters) and D^I_i (fighter i)."""
        next_self = buf["terminal_obs"][..., :SELF_SIZE]
        motion = torch.cat([buf["obs"][..., :SELF_SIZE], next_self], dim=-1)
        interaction = torch.cat([buf["obs"], next_self], dim=-1)
        return [motion, interaction[:, :, 0], interaction[:, :, 1]]

    @torch.no_grad()
    def _style_rewards(self, inputs: list[torch.Tensor]) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        kind, scale = cfg.disc.loss, cfg.disc.reward_scale
        r_m = disc_reward(self.discs[0](inputs[0].to(self.device)), kind, scale).cpu().numpy()
        r_i = np.stack([disc_reward(self.discs[k + 1](inputs[k + 1].to(self.device)), kind, scale).cpu().numpy()
                        for k in range(N_FIGHTERS)], axis=-1)
        return r_m, r_i

    # ------------------------------------------------- discriminator update
    def _hold_interaction_statistics(self) -> bool:
        """Whether D^I_0 and D^I_1 hold the interaction data's own input statistics this iteration
        (``interaction_statistics = "demonstrations"``, from ``interaction_statistics_from`` on);
        at the first such iteration of a process, sets them to the data's statistics alone.

        The data's statistics depend on the data only, so setting them again after a resume changes
        nothing, and a run switched at iteration K resumes exactly.
        """
        cfg = self.config.disc
        if cfg.interaction_statistics != "demonstrations" or self.iteration < cfg.interaction_statistics_from:
            return False
        if not self._interaction_statistics_set:
            for disc, demo in zip(self.discs[1:], self.demo_tensors[1:]):  # D^I_0, D^I_1
                disc.normalizer.reset()
                disc.normalizer.update(demo)
            self._interaction_statistics_set = True
        return True

    @torch.no_grad()
    def _update_disc_normalizers(self, agent_inputs: list[torch.Tensor], keep: torch.Tensor) -> None:
        """Merge this rollout's agent inputs and as many random demonstrations into each
        discriminator's input statistics (a balanced mixture), before scoring them; the
        interaction discriminators skip this while they hold their data statistics."""
        fixed_interaction = self._hold_interaction_statistics()
        for k, (disc, demo) in enumerate(zip(self.discs, self.demo_tensors)):
            if k > 0 and fixed_interaction:  # discs[1:] are D^I_0, D^I_1
                continue
            agent = agent_inputs[k][keep].reshape(-1, disc.in_size).to(self.device)
            picks = torch.randint(0, len(demo), (len(agent),), generator=self.generator).to(demo.device)
            disc.normalizer.update(torch.cat([agent, demo[picks]]))

    def _update_discriminators(self, agent_inputs: list[torch.Tensor], keep: torch.Tensor) -> dict[str, float]:
        cfg = self.config.disc
        out: dict[str, float] = {}
        fresh_sets = [agent_inputs[k][keep].reshape(-1, self.discs[k].in_size).to(self.device) for k in range(3)]
        for name, disc, opt, replay, demo, fresh in zip(DISC_NAMES, self.discs, self.disc_optimizers, self.replays,
                                                        self.demo_tensors, fresh_sets):
            sums = {t: 0.0 for t in DISC_TERMS if t != "reward"}
            steps = 0
            # Every rank must take the same number of steps (each one all-reduces gradients).
            skip = dist_utils.any_rank(len(fresh) == 0)
            for _ in range(0 if skip else cfg.updates_per_iteration):
                k = cfg.minibatch
                n_replay = int(round(k * cfg.replay_fraction)) if len(replay) else 0
                demo_batch = demo[torch.randint(0, len(demo), (k,), generator=self.generator).to(demo.device)]
                parts = [fresh[torch.randint(0, len(fresh), (k - n_replay,), generator=self.generator).to(fresh.device)]]
                if n_replay:
                    parts.append(replay.sample(n_replay, self.generator))
                agent_batch = torch.cat(parts).to(self.device)
                terms = discriminator_loss(disc, demo_batch, agent_batch, cfg.loss, cfg.w_gp, cfg.logit_reg,
                                           cfg.weight_decay)
                if dist_utils.any_rank(not bool(torch.isfinite(terms.loss))):
                    self.ppo.nan_skips += 1
                    continue
                opt.zero_grad(set_to_none=True)
                terms.loss.backward()
                dist_utils.average_gradients([disc])
                opt.step()
                steps += 1
                for t in sums:
                    sums[t] += float(getattr(terms, "task" if t == "loss" else t))
            for t, v in sums.items():
                out[f"{name}_{t}"] = v / max(1, steps)
            if len(fresh):
                replay.insert(fresh, self.generator)
        return out

    # ---------------------------------------------------------- iteration
    def _iteration(self) -> dict[str, float]:
        cfg = self.config
        start = time.perf_counter()
        buf = self._rollout()
        T, n = cfg.run.horizon, cfg.run.n_envs

        # The physics is idle until the next rollout: the networks may take every core.
        with torch_threads(self.update_threads):
            keep = torch.from_numpy(~buf["blowup"])  # (T, n)
            t0 = time.perf_counter()
            inputs = self._disc_inputs(buf)
            self._update_disc_normalizers(inputs, keep)
            r_m, r_i = self._style_rewards(inputs)
            w_m, w_i, w_c = self.schedule.weights(self.iteration)
            reward = w_m * r_m + w_i * r_i + w_c * buf["control"]
            t_disc_reward = time.perf_counter() - t0

            # Episode returns of the weighted reward, per fighter stream.
            for t in range(T):
                self.episode_return += reward[t]
                done = buf["terminated"][t] | buf["truncated"][t] | buf["blowup"][t]
                ids = buf["done_ids"][t]
                buf["ended"]["return"].extend(self.episode_return[ids].mean(axis=1).tolist())
                self.episode_return[done] = 0.0

            t0 = time.perf_counter()
            disc_stats = self._update_discriminators(inputs, keep)
            t_disc_update = time.perf_counter() - t0

            t0 = time.perf_counter()
            # The observation statistics take this rollout in before the update; the batch's old
            # log-probabilities are recomputed with them, so every PPO ratio starts at exactly 1.
            self.obs_normalizer.update(buf["obs"][keep].to(self.device))
            batch = self._ppo_batch(buf, torch.from_numpy(reward.astype(np.float32)), keep)
            ppo_stats = self.ppo.update(batch, self.generator)
            t_ppo = time.perf_counter() - t0

        self.agent_steps += T * n * N_FIGHTERS * self.dist.world_size
        total = time.perf_counter() - start
        ended = buf["ended"]
        n_ended = len(ended["length"])
        mean = lambda xs: float(np.mean(xs)) if len(xs) else None  # noqa: E731
        metrics: dict[str, float | None] = {
            "iteration": self.iteration, "agent_steps": self.agent_steps,
            "steps_per_s": T * n * N_FIGHTERS / total,
            "reward_total": float(reward[keep.numpy()].mean()), "reward_motion": float(r_m[keep.numpy()].mean()),
            "reward_interaction": float(r_i[keep.numpy()].mean()),
            "reward_control": float(buf["control"][keep.numpy()].mean()) if cfg.reward.control != "none" else None,
            "w_motion": w_m, "w_interaction": w_i, "w_control": w_c,
            "return_mean": mean(ended["return"]), "episode_length": mean(ended["length"]),
            "episodes": float(n_ended), "fall_rate": mean(ended["fell"]), "blowups": float(buf["blowup"].sum()),
            "damage_received": float(buf["received"].mean()), "damage_dealt": float(buf["dealt"].mean()),
            "damage_dealt_by_hands": float(buf["dealt_by_hands"].mean()),
            "fighter_distance": buf["distance"],
            "dm_reward": float(r_m[keep.numpy()].mean()), "di0_reward": float(r_i[..., 0][keep.numpy()].mean()),
            "di1_reward": float(r_i[..., 1][keep.numpy()].mean()),
            **disc_stats, **ppo_stats, "nan_skips": float(self.ppo.nan_skips),
            "rank_param_spread": dist_utils.parameter_spread([self.policy, self.value, *self.discs]),
            "time_env": buf["time_env"], "time_policy": buf["time_policy"], "time_disc_reward": t_disc_reward,
            "time_ppo": t_ppo, "time_disc_update": t_disc_update, "time_total": total,
        }
        return self._reduce_metrics(metrics)

    def _reduce_metrics(self, metrics: dict) -> dict:
        """Average metrics over ranks (sums for counts); a metric absent on a rank is left out there."""
        if not dist_utils.active():
            return metrics
        keys = sorted(k for k in metrics if k not in ("iteration", "agent_steps", "rank_param_spread"))
        values = torch.tensor([[0.0 if metrics[k] is None else float(metrics[k]), 0.0 if metrics[k] is None else 1.0]
                               for k in keys], dtype=torch.float64)
        values = dist_utils.all_reduce_sum(values)
        summed = ("episodes", "blowups", "steps_per_s")
        out = dict(metrics)
        for k, (v, c) in zip(keys, values.tolist()):
            out[k] = None if c == 0 else (v if k in summed else v / c)
        return out

    def _ppo_batch(self, buf: dict, reward: torch.Tensor, keep: torch.Tensor) -> PPOBatch:
        cfg = self.config
        dev = self.device
        T, n = cfg.run.horizon, cfg.run.n_envs
        heading = buf["heading"] if self.heading else None
        with torch.no_grad():
            feats = self._policy_features(buf["obs"].to(dev), None if heading is None else heading.to(dev))
            term_feats = self._policy_features(buf["terminal_obs"].to(dev), None if heading is None else heading.to(dev))
            last_feats = self._policy_features(buf["last_obs"].to(dev), buf["last_heading"].to(dev) if self.heading else None)
            states = self._value_state(feats)                      # (T, n, F*in)
            values = self.ppo.values(states)                       # (T, n, F)
            term_values = self.ppo.values(self._value_state(term_feats))
            last_values = self.ppo.values(self._value_state(last_feats))  # (n, F)
            next_values = torch.cat([values[1:], last_values[None]], dim=0)
            truncated = torch.from_numpy(buf["truncated"]).to(dev)
            terminated = torch.from_numpy(buf["terminated"]).to(dev)
            blowup = torch.from_numpy(buf["blowup"]).to(dev)
            fell = torch.from_numpy(buf["fallen"]).to(dev) if cfg.ppo.bootstrap_at_opponent_fall else None
            next_values = bootstrap_values(next_values, term_values, truncated, terminated, blowup, fell)
            done = truncated | terminated | blowup
            advantages, returns = gae(reward.to(dev), values, next_values, done, cfg.ppo.gamma, cfg.ppo.lam)
        keep = keep.to(dev)
        fighter = torch.arange(N_FIGHTERS, device=dev).expand(T, n, N_FIGHTERS)
        state_per_fighter = states[:, :, None, :].expand(T, n, N_FIGHTERS, states.shape[-1])
        policy_features = feats[keep].reshape(-1, feats.shape[-1])
        fighter = fighter[keep].reshape(-1)
        u = buf["u"].to(dev)[keep].reshape(-1, ACTION_SIZE)
        with torch.no_grad():
            with self.ppo.autocast():
                mu = self.policy.mean(policy_features, fighter).float()
            log_prob = self.policy.log_prob(mu, u)
        return PPOBatch(
            policy_features=policy_features,
            fighter=fighter,
            value_state=state_per_fighter[keep].reshape(-1, states.shape[-1]),
            u=u,
            log_prob=log_prob.float(),
            advantages=advantages[keep].reshape(-1),
            returns=returns[keep].reshape(-1),
        )

    # --------------------------------------------------------------- state
    def rank_state(self) -> dict:
        """What differs between ranks: RNG streams, scenes, episode counters, replay buffers."""
        qpos, qvel = self.env.fighter_states()
        return {
            "replays": [r.state_dict() for r in self.replays],
            "rng": {"torch_generator": self.generator.get_state(), "torch_global": torch.get_rng_state(),
                    "numpy": self.rng.bit_generator.state, "env": self.env.rng.bit_generator.state},
            "env": {"qpos": qpos, "qvel": qvel, "episode_length": self.env.episode_length.copy(),
                    "episode_received": self.env.episode_received.copy(), "episode_dealt": self.env.episode_dealt.copy(),
                    "falls": self.env.falls.copy(), "blowups": self.env.blowups},
            "episode_return": self.episode_return.copy(), "heading_directions": self.targets.directions.copy(),
        }

    def state_dict(self) -> dict:
        """The full state: what all ranks share, and this rank's :meth:`rank_state` (rank 0's in last.pt)."""
        return {
            "format": CHECKPOINT_FORMAT, "version": 1,
            "config": to_dict(self.config), "iteration": self.iteration, "agent_steps": self.agent_steps,
            "world_size": self.dist.world_size, "sources": self.demos.sources,
            "sizes": {"obs": FULL_SIZE, "self": SELF_SIZE, "action": ACTION_SIZE, "fighters": N_FIGHTERS,
                      "heading": self.heading},
            "policy": self.policy.state_dict(), "value": self.value.state_dict(),
            "obs_normalizer": self.obs_normalizer.state_dict(), "value_normalizer": self.value_normalizer.state_dict(),
            "discs": [d.state_dict() for d in self.discs],
            "disc_optimizers": [o.state_dict() for o in self.disc_optimizers],
            "ppo": self.ppo.state_dict(), **self.rank_state(),
        }

    def _load_state(self, state: dict) -> None:
        if state.get("format") != CHECKPOINT_FORMAT:
            raise TrainError("not a maaip training checkpoint")
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.obs_normalizer.load_state_dict(state["obs_normalizer"])
        self.value_normalizer.load_state_dict(state["value_normalizer"])
        for d, s in zip(self.discs, state["discs"]):
            d.load_state_dict(s)
        for o, s in zip(self.disc_optimizers, state["disc_optimizers"]):
            o.load_state_dict(s)
        self.ppo.load_state_dict(state["ppo"])
        self.iteration = int(state["iteration"])
        self.agent_steps = int(state["agent_steps"])
        local = state if self.dist.rank == 0 else read_rank_state(self.run_dir, self.dist.rank, self.iteration)
        exact = state.get("world_size", 1) == self.dist.world_size and local is not None
        if not dist_utils.all_ranks(exact):
            # Another rank count, or a rank's shard missing / from another iteration: fresh streams
            # and scenes per rank (the networks and the iteration still continue).
            if self.dist.is_main:
                written = state.get("world_size", 1)
                why = (f"the checkpoint was written by {written} rank(s), this run has {self.dist.world_size}"
                       if written != self.dist.world_size else
                       f"a rank's shard ({rank_state_path(self.run_dir, 1).name} and up) is missing or from another iteration")
                print(f"resume: {why}; every rank continues with fresh random streams and scenes "
                      f"(not an exact continuation)", flush=True)
            self.generator.manual_seed(_seed_for(self.config.run.seed + self.iteration, self.dist.rank, 1))
            fresh = np.random.default_rng(_seed_for(self.config.run.seed + self.iteration, self.dist.rank, 2))
            self.rng.bit_generator.state = fresh.bit_generator.state
            if self.dist.rank == 0:  # rank 0's replay buffers are as good a start as any
                self._load_replays(state["replays"])
            return
        assert local is not None
        self._load_replays(local["replays"])
        self.episode_return = local["episode_return"].copy()
        self.targets.directions = local["heading_directions"].copy()
        self.generator.set_state(local["rng"]["torch_generator"])
        torch.set_rng_state(local["rng"]["torch_global"])
        self.rng.bit_generator.state = local["rng"]["numpy"]
        self.env.rng.bit_generator.state = local["rng"]["env"]
        env = local["env"]
        self._reseat(env["qpos"], env["qvel"], env["episode_length"], env["episode_received"], env["episode_dealt"])
        self.env.falls[:] = env["falls"]
        self.env.blowups = int(env["blowups"])

    def reseed(self, seed: int) -> None:
        """Draw every random stream afresh from ``seed`` (action sampling, minibatches, replay
        picks, resets), keeping the networks, normalisers, optimisers, replay buffers and scenes.

        A continuation built this way is another training sample from the same checkpoint, where
        the default one continues the checkpoint's own streams exactly.
        """
        rank = self.dist.rank
        torch.manual_seed(_seed_for(seed, rank, 0))
        self.generator.manual_seed(_seed_for(seed, rank, 1))
        # In place: the heading targets and the environment hold these generators.
        self.rng.bit_generator.state = np.random.default_rng(_seed_for(seed, rank, 2)).bit_generator.state
        self.env.rng.bit_generator.state = np.random.default_rng(_seed_for(seed, rank, 3)).bit_generator.state

    def _load_replays(self, states: list | None) -> None:
        for r, s in zip(self.replays, states or [None] * len(self.replays)):
            if s is not None:
                r.load_state_dict(s)

    def _reseat(self, qpos: np.ndarray, qvel: np.ndarray, length: np.ndarray, received: np.ndarray,
                dealt: np.ndarray) -> None:
        """Put every scene on the given fighter states, keeping its episode counters."""
        self.env.reset_to_states(np.arange(self.env.n_envs), qpos, qvel)
        self.env.episode_length[:] = length
        self.env.episode_received[:] = received
        self.env.episode_dealt[:] = dealt

    def _reseat_current(self) -> None:
        qpos, qvel = self.env.fighter_states()
        self._reseat(qpos, qvel, self.env.episode_length.copy(), self.env.episode_received.copy(),
                     self.env.episode_dealt.copy())

    def save(self, periodic: bool) -> Path | None:
        """Every rank > 0 writes its :meth:`rank_state` shard, then rank 0 the full checkpoint
        (a collective: all ranks call it). Returns last.pt's path on rank 0."""
        if self.dist.world_size > 1:
            if not self.dist.is_main:
                write_rank_state(self.run_dir, self.dist.rank, self.iteration, self.rank_state())
            dist_utils.barrier()  # shards complete before last.pt names their iteration
        if not self.dist.is_main:
            return None
        run = self.config.run
        last = save_checkpoint(self.run_dir, self.state_dict(), self.iteration, periodic, run.keep_checkpoints,
                               run.keep_every)
        # config.toml says what last.pt holds: written at a resume's start, a session killed before
        # its first checkpoint left a file that the next --resume took for the user's edit.
        save_toml(self.run_dir / "config.toml", self.config)
        return last

    # ---------------------------------------------------------------- loop
    def _on_signal(self, signum: int, _frame: object) -> None:
        self._stop_signal = signum

    def request_stop(self) -> None:
        """Finish the current iteration, save a checkpoint and return (as on SIGINT / SIGTERM)."""
        self._stop_signal = 0

    def train(self, iterations: int | None = None) -> TrainSummary:
        """Run until ``iterations`` (default: config.run.iterations) iterations are done in total."""
        total = self.config.run.iterations if iterations is None else iterations
        handlers = {}
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self._on_signal)
        except ValueError:  # not the main thread: no signal handling
            pass
        metrics: dict = {}
        interrupted = False
        saved_at = -1
        try:
            while self.iteration < total:
                metrics = self._iteration()
                self.iteration += 1
                self._reseat_current()
                if self.dist.is_main:
                    self.logger.log(metrics)
                    if self.progress is not None:
                        self.progress(metrics)
                stop = dist_utils.any_rank(self._stop_signal is not None)
                if self.iteration % self.config.run.checkpoint_every == 0 or stop:
                    self.save(periodic=self.iteration % self.config.run.checkpoint_every == 0)
                    saved_at = self.iteration
                if stop:
                    interrupted = True
                    break
            if saved_at != self.iteration:
                self.save(periodic=False)
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
            self.logger.close()
        return TrainSummary(self.run_dir, self.iteration, interrupted, metrics, self.dist.is_main)


def resolve_resume(run_dir: Path | str) -> tuple[TrainConfig, dict]:
    """The config and state of a run folder's last checkpoint (or of a checkpoint file, a snapshot)."""
    from maaip.rl.checkpoint import load_checkpoint

    state = load_checkpoint(run_dir)
    return from_dict(state["config"], source=str(run_dir)), state

