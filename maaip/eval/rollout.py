"""Record a bout: run any policy in FightEnv and keep what reports and videos need.

    record = collect_rollout(lambda obs: policy.act(obs), n_envs=8, steps=300, seed=0)
    render_states(record.qpos[:, 0], "bout.mp4", damage=record.received[:, 0])   # scene 0
    imitation_report(record.imitation_rollout(), single_ds, duo_ds)

``act`` maps observations (E, F, 274) to actions (E, F, 28) in radians (the layout of
:mod:`maaip.sim.actions`); anything works: a trained policy's deterministic mean, zeros,
random noise. Finished scenes restart as the environment does (fall, time limit, blow-up).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from maaip.eval.imitation import Rollout
from maaip.sim.env import EnvConfig, FightEnv
from maaip.sim.humanoid import N_ACTUATED
from maaip.sim.scene import POLICY_HZ

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class RolloutRecord:
    """T policy steps of E scenes with F fighters.

    qpos (T, E, F, 35), root_pos (T, E, F, 3): the state acted on at step t (render these);
    obs (T, E, F, 274) observations acted on; next_obs (T, E, F, 274) observations of the
    state step t reached; actions (T, E, F, 28); received, dealt (T, E, F) damage (N) of step t;
    fallen (T, E, F); done, blowup (T, E).
    """

    qpos: np.ndarray
    root_pos: np.ndarray
    obs: np.ndarray
    next_obs: np.ndarray
    actions: np.ndarray
    received: np.ndarray
    dealt: np.ndarray
    fallen: np.ndarray
    done: np.ndarray
    blowup: np.ndarray
    rate: float = float(POLICY_HZ)

    def imitation_rollout(self) -> Rollout:
        """The arrays :func:`maaip.eval.imitation.imitation_report` scores."""
        return Rollout(self.obs, self.next_obs, self.done, self.fallen, self.dealt, self.root_pos, self.rate,
                       self.blowup, self.qpos)


def collect_rollout(act: Policy, n_envs: int, steps: int, *, seed: int = 0, config: EnvConfig | None = None,
                    env: FightEnv | None = None) -> RolloutRecord:
    """Run ``act`` for ``steps`` policy steps in ``n_envs`` scenes (a fresh seeded FightEnv unless ``env``)."""
    if steps < 1 or n_envs < 1:
        raise ValueError(f"need at least one scene and one step, got n_envs={n_envs}, steps={steps}")
    env = env if env is not None else FightEnv(n_envs, seed=seed, config=config)
    n, f = env.n_envs, env.n_fighters
    qpos0, _ = env.fighter_states()
    record = RolloutRecord(
        qpos=np.zeros((steps, n, f, qpos0.shape[-1])), root_pos=np.zeros((steps, n, f, 3)),
        obs=np.zeros((steps, n, f, env.obs.shape[-1]), np.float32),
        next_obs=np.zeros((steps, n, f, env.obs.shape[-1]), np.float32),
        actions=np.zeros((steps, n, f, N_ACTUATED)), received=np.zeros((steps, n, f)), dealt=np.zeros((steps, n, f)),
        fallen=np.zeros((steps, n, f), bool), done=np.zeros((steps, n), bool), blowup=np.zeros((steps, n), bool),
    )
    for t in range(steps):
        record.qpos[t] = env.fighter_states()[0]
        record.root_pos[t] = env.body_states().pos[:, :, 0]
        record.obs[t] = env.obs
        actions = np.asarray(act(env.obs.copy()), dtype=np.float64)
        if actions.shape != (n, f, N_ACTUATED):
            raise ValueError(f"the policy returned actions of shape {actions.shape}, expected {(n, f, N_ACTUATED)}")
        record.actions[t] = actions
        result = env.step(actions)
        record.next_obs[t] = result.terminal_obs
        record.received[t] = result.damage.received
        record.dealt[t] = result.damage.dealt
        record.fallen[t] = result.fallen
        record.done[t] = result.done
        record.blowup[t] = result.blowup
    return record
