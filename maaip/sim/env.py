"""FightEnv: N two-fighter scenes stepped together on MuJoCo's threaded batch.

One policy step (30 Hz) = ``SUBSTEPS`` physics steps (120 Hz) with constant PD targets.
The environment never raises on unstable physics and never returns NaN: a scene whose
state goes non-finite, whose joint speeds explode, or in which MuJoCo raised a
bad-state warning (MuJoCo then silently resets it) is reset and counted as a blow-up.
Finished scenes (fall, time limit, blow-up) are reset automatically; the step result
carries both the observation that ended the episode and the fresh one.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco.batch import Batch

from maaip.sim.actions import action_to_hinge_targets
from maaip.sim.damage import Damage, damage_from_sensordata
from maaip.sim.humanoid import FOOT_BODIES, N_ACTUATED, QPOS_SIZE, QVEL_SIZE
from maaip.sim.observations import BodyStates, FULL_SIZE, observe
from maaip.sim.scene import NON_FOOT_BODIES, SUBSTEPS, Scene, build_scene

_BAD_STATE_WARNINGS = [
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
]


@dataclass(frozen=True)
class EnvConfig:
    """Episode rules. Heights in metres, durations in policy steps (30 Hz)."""

    spacing: float = 1.5
    max_steps: int = 300
    #: A non-foot body touching the floor with its origin below this height is a fall.
    fall_height: float = 0.3
    #: Also a fall: pelvis below this height.
    fall_pelvis_height: float = 0.35
    #: Falls are ignored during the first steps of an episode (settling after a reset).
    fall_grace_steps: int = 5
    #: Hinge speeds above this (rad/s) mean the integration blew up.
    max_joint_speed: float = 100.0
    #: False: every episode starts from the scene's default placement (facing, ``spacing`` apart).
    random_start: bool = True
    #: Random resets: fighters' centre within ±area_half_size, distance and yaw ranges.
    area_half_size: float = 1.0
    separation: tuple[float, float] = (1.0, 3.0)
    random_yaw: bool = True
    #: Probability that a reset uses a reference state (when reference states are set).
    reference_probability: float = 0.5


@dataclass(frozen=True)
class StepResult:
    """What one policy step returns; F = fighters per scene (2).

    obs: (n, F, 274) observations to act on next (fresh episode where ``done``).
    terminal_obs: (n, F, 274) observations of the state this step reached, before any
        reset (for the last transition of an episode); equal to ``obs`` where not done.
    damage: this step's damage (N), per fighter.
    root_linvel: (n, F, 3) world pelvis velocities of the reached state.
    fallen: (n, F) fighters that fell in this step.
    terminated: (n,) episode ended by a fall. truncated: (n,) by the time limit.
    blowup: (n,) the scene's physics blew up and it was reset (drop that transition).
    done: terminated | truncated | blowup.
    episode_length, episode_received, episode_dealt: totals of the episode that this step
        belongs to (read them where ``done``).
    """

    obs: np.ndarray
    terminal_obs: np.ndarray
    damage: Damage
    root_linvel: np.ndarray
    fallen: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    blowup: np.ndarray
    done: np.ndarray
    episode_length: np.ndarray
    episode_received: np.ndarray
    episode_dealt: np.ndarray


class FightEnv:
    """Batched two-fighter bouts. Actions are (n, F, 28) in the layout of maaip.sim.actions."""

    def __init__(
        self,
        n_envs: int,
        *,
        seed: int = 0,
        config: EnvConfig | None = None,
        n_fighters: int = 2,
        n_threads: int = 0,
    ) -> None:
        self.config = config or EnvConfig()
        self.scene: Scene = build_scene(n_fighters, self.config.spacing)
        self.model = self.scene.model
        self.n_envs = n_envs
        self.n_fighters = n_fighters
        self.rng = np.random.default_rng(seed)
        self.batch = Batch(self.model, nsim=n_envs, nthread=n_threads, persistent=True)
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        self._sensordata = self.batch.bind("sensordata")
        self._reference: tuple[np.ndarray, np.ndarray] | None = None
        layout = self.scene.sensors
        self._non_foot_pos = layout.body_pos[:, [self._body_index(b) for b in NON_FOOT_BODIES], 2]
        self.blowups = 0
        self.falls = np.zeros(n_fighters, dtype=np.int64)
        self.episode_length = np.zeros(n_envs, dtype=np.int64)
        self.episode_received = np.zeros((n_envs, n_fighters))
        self.episode_dealt = np.zeros((n_envs, n_fighters))
        self.obs = np.zeros((n_envs, n_fighters, FULL_SIZE), dtype=np.float32)
        self.reset()

    @staticmethod
    def _body_index(body: str) -> int:
        from maaip.sim.humanoid import BODY_NAMES

        return BODY_NAMES.index(body)

    # ----------------------------------------------------------------- resets
    def set_reference_states(self, qpos: np.ndarray, qvel: np.ndarray, probability: float | None = None) -> None:
        """Paired fighter states to start episodes from: qpos (K, F, 35), qvel (K, F, 34)."""
        qpos = np.asarray(qpos, dtype=np.float64)
        qvel = np.asarray(qvel, dtype=np.float64)
        if qpos.shape[1:] != (self.n_fighters, QPOS_SIZE) or qvel.shape != (len(qpos), self.n_fighters, QVEL_SIZE):
            raise ValueError(f"reference states must be (K, {self.n_fighters}, 35) and (K, {self.n_fighters}, 34)")
        self._reference = (qpos, qvel)
        if probability is not None:
            self.config = EnvConfig(**{**self.config.__dict__, "reference_probability": probability})

    def reset(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes in scenes ``ids`` (all by default); returns all observations."""
        ids = np.arange(self.n_envs) if ids is None else np.asarray(ids, dtype=np.int64)
        if len(ids) == 0:
            return self.obs
        qpos, qvel = self.initial_states(len(ids))
        return self.reset_to_states(ids, qpos, qvel)

    def reset_to_states(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Set scenes ``ids`` to fighter states qpos (k, F, 35), qvel (k, F, 34)."""
        ids = np.asarray(ids, dtype=np.int64)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        full_qpos = self._qpos[ids].copy()
        full_qvel = self._qvel[ids].copy()
        for f in range(self.n_fighters):
            full_qpos[:, self.scene.qpos_index[f]] = qpos[:, f]
            full_qvel[:, self.scene.qvel_index[f]] = qvel[:, f]
            self._ctrl[ids[:, None], self.scene.ctrl_index[f]] = qpos[:, f, 7:]  # hold the pose
        self._qpos[ids] = full_qpos
        self._qvel[ids] = full_qvel
        self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_VEL)
        self.episode_length[ids] = 0
        self.episode_received[ids] = 0.0
        self.episode_dealt[ids] = 0.0
        self.obs[ids] = self._observe(self._sensordata[ids])
        return self.obs

    def initial_states(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``k`` episode starts, qpos (k, F, 35) and qvel (k, F, 34): a reference state
        with probability ``reference_probability``, else the default pose, randomly placed."""
        cfg = self.config
        qpos = np.zeros((k, self.n_fighters, QPOS_SIZE))
        qvel = np.zeros((k, self.n_fighters, QVEL_SIZE))
        qpos[:] = self.model.qpos0[self.scene.qpos_index]
        if cfg.random_start:
            self._randomise_placement(qpos)
        if self._reference is not None:
            use_ref = self.rng.random(k) < cfg.reference_probability
            if use_ref.any():
                pick = self.rng.integers(0, len(self._reference[0]), size=int(use_ref.sum()))
                qpos[use_ref] = self._reference[0][pick]
                qvel[use_ref] = self._reference[1][pick]
        return qpos, qvel

    def _randomise_placement(self, qpos: np.ndarray) -> None:
        """Random global positions and headings, in place on qpos (k, F, 35)."""
        cfg = self.config
        k = len(qpos)
        centre = self.rng.uniform(-cfg.area_half_size, cfg.area_half_size, size=(k, 2))
        distance = self.rng.uniform(*cfg.separation, size=k)
        direction = self.rng.uniform(-np.pi, np.pi, size=k)
        for f in range(self.n_fighters):
            angle = direction + 2 * np.pi * f / self.n_fighters
            qpos[:, f, 0] = centre[:, 0] + 0.5 * distance * np.cos(angle)
            qpos[:, f, 1] = centre[:, 1] + 0.5 * distance * np.sin(angle)
            if cfg.random_yaw:
                yaw = self.rng.uniform(-np.pi, np.pi, size=k)
            else:
                yaw = angle + np.pi  # face the centre
            qpos[:, f, 3] = np.cos(yaw / 2)
            qpos[:, f, 6] = np.sin(yaw / 2)

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.n_envs, self.n_fighters, N_ACTUATED):
            raise ValueError(f"actions must be ({self.n_envs}, {self.n_fighters}, {N_ACTUATED}), got {actions.shape}")
        actions = np.nan_to_num(actions, nan=0.0, posinf=0.0, neginf=0.0)
        targets = action_to_hinge_targets(actions)
        for f in range(self.n_fighters):
            self._ctrl[:, self.scene.ctrl_index[f]] = targets[:, f]

        warnings_before = self.batch.warning[:, _BAD_STATE_WARNINGS, 0].sum(axis=1)
        # Stage VEL at the new state makes body-state sensors current for the observation;
        # a persistent batch starts its next step from it, so it costs nothing extra.
        self.batch.step(nstep=SUBSTEPS, stage=mujoco.mjtStage.mjSTAGE_VEL)
        warned = self.batch.warning[:, _BAD_STATE_WARNINGS, 0].sum(axis=1) > warnings_before

        blowup = warned | ~np.isfinite(self._sensordata).all(axis=1) | ~np.isfinite(self._qvel).all(axis=1)
        hinge_speed = np.abs(self._qvel[:, self.scene.qvel_index[:, 6:].ravel()])
        blowup |= ~(hinge_speed <= self.config.max_joint_speed).all(axis=1)

        sensordata = np.where(blowup[:, None], 0.0, self._sensordata)
        damage = damage_from_sensordata(sensordata, self.scene.sensors)
        obs = self._observe(sensordata)
        fallen = self._fallen(sensordata) & (self.episode_length[:, None] + 1 > self.config.fall_grace_steps)
        fallen &= ~blowup[:, None]
        root_linvel = sensordata[:, self.scene.sensors.body_linvel[:, 0]]

        self.episode_length += 1
        self.episode_received += damage.received
        self.episode_dealt += damage.dealt
        terminated = fallen.any(axis=1)
        truncated = (self.episode_length >= self.config.max_steps) & ~terminated & ~blowup
        done = terminated | truncated | blowup
        self.falls += fallen.sum(axis=0)
        self.blowups += int(blowup.sum())

        result_lengths = self.episode_length.copy()
        result_received = self.episode_received.copy()
        result_dealt = self.episode_dealt.copy()
        self.obs = obs
        terminal_obs = obs.copy()
        done_ids = np.flatnonzero(done)
        if len(done_ids):
            self.reset(done_ids)
            terminal_obs[blowup] = self.obs[blowup]  # nothing meaningful to keep
        return StepResult(
            obs=self.obs.copy(), terminal_obs=terminal_obs, damage=damage, root_linvel=root_linvel,
            fallen=fallen, terminated=terminated, truncated=truncated, blowup=blowup, done=done,
            episode_length=result_lengths, episode_received=result_received, episode_dealt=result_dealt,
        )

    # ---------------------------------------------------------------- reading
    def body_states(self, sensordata: np.ndarray | None = None) -> BodyStates:
        """(n, F, 15, …) world body states of the current state."""
        data = self._sensordata if sensordata is None else sensordata
        layout = self.scene.sensors
        return BodyStates(
            pos=data[:, layout.body_pos], quat=data[:, layout.body_quat],
            linvel=data[:, layout.body_linvel], angvel=data[:, layout.body_angvel],
        )

    def fighter_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Current qpos (n, F, 35) and qvel (n, F, 34) of every fighter."""
        return self._qpos[:, self.scene.qpos_index].copy(), self._qvel[:, self.scene.qvel_index].copy()

    def _opponents(self, states: BodyStates) -> np.ndarray:
        """Index of each fighter's opponent: the other one, or the nearest for F > 2."""
        if self.n_fighters == 2:
            return np.broadcast_to(np.array([1, 0]), (states.pos.shape[0], 2))
        root = states.pos[:, :, 0, :2]
        dist = np.linalg.norm(root[:, :, None] - root[:, None], axis=-1)
        dist[:, np.arange(self.n_fighters), np.arange(self.n_fighters)] = np.inf
        return dist.argmin(axis=2)

    def _observe(self, sensordata: np.ndarray) -> np.ndarray:
        states = self.body_states(sensordata)
        opp = self._opponents(states)
        rows = np.arange(len(sensordata))[:, None]
        opponent = BodyStates(
            pos=states.pos[rows, opp], quat=states.quat[rows, opp],
            linvel=states.linvel[rows, opp], angvel=states.angvel[rows, opp],
        )
        return observe(states, opponent)

    def _fallen(self, sensordata: np.ndarray) -> np.ndarray:
        layout = self.scene.sensors
        touching = sensordata[:, layout.floor_found] > 0  # (n, F, 13)
        low = sensordata[:, self._non_foot_pos] < self.config.fall_height
        pelvis_low = sensordata[:, layout.body_pos[:, 0, 2]] < self.config.fall_pelvis_height
        return (touching & low).any(axis=2) | pelvis_low


assert set(FOOT_BODIES).isdisjoint(NON_FOOT_BODIES)
