"""Control rewards (the paper's "damage" and "target heading" tasks), in numpy.

damage-min: r = exp(-w |f_opp->self|), |f| the contact normal force (N) that the opponent
    applies to the fighter's head, torso and pelvis in this step.
    Optional, not in the paper (``RewardConfig.keep_away_weight`` b > 0): a keep-away term,
        r = (1 - b) r_damage + b r_keep,  r_keep = exp(-k max(0, R - |d|)^2),
    d the opponent's root from the fighter's on the floor and R ``keep_away_reach``: the damage
    reward is 1 whenever nothing touches the fighter, so it says nothing until a blow lands.
    With ``keep_away_min_height`` h > 0, r_keep counts only while the fighter's pelvis is at
    least h m up (else 0): leaning or falling back gains distance too, and should not pay.
    Optional, not in the paper (``RewardConfig.retreat_weight`` c > 0): a retreat term, the
    approach term's mirror,
        r = (1 - b - c) r_damage + b r_keep + c r_retreat,
        r_retreat = exp(-k max(0, v* + d . v_xy)^2) within ``retreat_reach`` of the opponent, 1 beyond,
    d the unit direction to the opponent's root and v_xy the fighter's root velocity: a velocity
    to earn where r_keep is a distance to hold, so a fighter held in a clinch is told to step back.
    Optional, not in the paper (``RewardConfig.damage_min_penalty``): pay r - 1 instead, 0 while
    nothing is wrong: r is 1 on almost every step, and with falls ending episodes a reward that
    is 1 whatever the fighter does pays for staying up, which an imitation-only twin is not paid.
damage-max: r = 1 - exp(-w |f_self->opp|), the force the fighter applies to the opponent's.
    Optional, not in the paper (``RewardConfig.approach_weight`` a > 0): an approach term,
        r = (1 - a) r_damage + a r_approach,  r_approach = exp(-k max(0, v* - d . v_xy)^2),
    d the unit direction to the opponent's root and v_xy the fighter's root velocity, or 1
    within ``approach_reach`` of it: the damage reward alone does not teach a policy to step in.
heading: the paper's formula exp(-w (d* . v)) is garbled (it would reward moving *against*
    d*); we use the AMP heading reward form instead, with target speed v*:
        r = exp(-k * max(0, v* - d* . v_xy)^2),
    d* the fighter's unit target direction on the floor (world frame), v_xy its pelvis velocity.
    Moving along d* at v* or faster gives 1. The policy sees d* in its heading frame
    (``heading_in_local_frame``); targets are redrawn uniformly at episode starts and with
    probability 1 / resample_steps at every step.
"""

from __future__ import annotations

import numpy as np

from maaip.rl.config import RewardConfig

#: Where the approach term reads a full observation (maaip.sim.observations.FULL_SPEC; the
#: trainer checks it): the opponent's root x, y and the fighter's own root velocity x, y, both
#: in the fighter's heading frame; the keep-away term reads the fighter's pelvis height.
ROOT_HEIGHT = 0
OPPONENT_XY = slice(223, 225)
ROOT_VELOCITY_XY = slice(133, 135)


def damage_min_reward(received: np.ndarray, scale: float) -> np.ndarray:
    return np.exp(-scale * np.abs(received))


def damage_max_reward(dealt: np.ndarray, scale: float) -> np.ndarray:
    return 1.0 - np.exp(-scale * np.abs(dealt))


def approach_reward(opponent_xy: np.ndarray, root_vel_xy: np.ndarray, speed: float, error_scale: float,
                    reach: float) -> np.ndarray:
    """Reward for closing in: opponent_xy (..., 2) the opponent's root and root_vel_xy (..., 2)
    the fighter's root velocity, both in the fighter's heading frame -> (...).

    exp(-k max(0, v* - d . v)^2), d the unit direction to the opponent; 1 within ``reach`` m.
    """
    distance = np.linalg.norm(opponent_xy, axis=-1)
    towards = opponent_xy / np.maximum(distance, 1e-6)[..., None]
    err = np.maximum(speed - (towards * root_vel_xy).sum(-1), 0.0)
    return np.where(distance <= reach, 1.0, np.exp(-error_scale * err * err))


def keep_away_reward(opponent_xy: np.ndarray, reach: float, error_scale: float) -> np.ndarray:
    """Reward for keeping the opponent out of reach: opponent_xy (..., 2) its root in the
    fighter's heading frame -> (...).

    exp(-k max(0, R - |d|)^2): 1 at ``reach`` m (root to root) or further, falling as it closes in.
    """
    short = np.maximum(reach - np.linalg.norm(opponent_xy, axis=-1), 0.0)
    return np.exp(-error_scale * short * short)


def retreat_reward(opponent_xy: np.ndarray, root_vel_xy: np.ndarray, speed: float, error_scale: float,
                   reach: float) -> np.ndarray:
    """Reward for backing off from a close opponent: opponent_xy (..., 2) its root and root_vel_xy
    (..., 2) the fighter's root velocity, both in the fighter's heading frame -> (...).

    exp(-k max(0, v* + d . v)^2), d the unit direction to the opponent (-d . v: the speed away);
    1 beyond ``reach`` m.
    """
    distance = np.linalg.norm(opponent_xy, axis=-1)
    towards = opponent_xy / np.maximum(distance, 1e-6)[..., None]
    err = np.maximum(speed + (towards * root_vel_xy).sum(-1), 0.0)
    return np.where(distance > reach, 1.0, np.exp(-error_scale * err * err))


def damage_min_control(reward: RewardConfig, received: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """The damage-min r^C of one step with ``reward``'s keep-away and retreat terms (minus 1 in the
    penalty form): received (n, F) N, next_obs (n, F, 274) the observations of the state reached -> (n, F)."""
    damage = damage_min_reward(received, reward.damage_scale)
    b, c = reward.keep_away_weight, reward.retreat_weight
    r = (1 - b - c) * damage
    if b > 0:
        keep = keep_away_reward(next_obs[..., OPPONENT_XY], reward.keep_away_reach, reward.keep_away_error_scale)
        if reward.keep_away_min_height > 0:
            keep = np.where(next_obs[..., ROOT_HEIGHT] >= reward.keep_away_min_height, keep, 0.0)
        r = r + b * keep
    if c > 0:
        r = r + c * retreat_reward(next_obs[..., OPPONENT_XY], next_obs[..., ROOT_VELOCITY_XY], reward.retreat_speed,
                                   reward.retreat_error_scale, reward.retreat_reach)
    return r - 1.0 if reward.damage_min_penalty else r


def damage_max_control(reward: RewardConfig, dealt: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """The damage-max r^C of one step with ``reward``'s approach term: dealt (n, F) N, next_obs
    (n, F, 274) the observations of the state reached -> (n, F)."""
    r = damage_max_reward(dealt, reward.damage_scale)
    a = reward.approach_weight
    if a > 0:
        approach = approach_reward(next_obs[..., OPPONENT_XY], next_obs[..., ROOT_VELOCITY_XY], reward.approach_speed,
                                   reward.approach_error_scale, reward.approach_reach)
        r = (1 - a) * r + a * approach
    return r


def heading_reward(target_dir: np.ndarray, root_linvel: np.ndarray, speed: float, error_scale: float) -> np.ndarray:
    """target_dir (..., 2) unit world directions, root_linvel (..., 3) m/s -> (...) reward."""
    along = (target_dir * root_linvel[..., :2]).sum(-1)
    err = np.maximum(speed - along, 0.0)
    return np.exp(-error_scale * err * err)


def root_yaw(root_quat: np.ndarray) -> np.ndarray:
    """Yaw of the pelvis x axis on the floor, from (..., 4) quaternions (w, x, y, z)."""
    w, x, y, z = (root_quat[..., k] for k in range(4))
    return np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))


def heading_in_local_frame(target_dir: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World unit directions (..., 2) expressed in the fighter's heading frame: R(-yaw) d."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = target_dir[..., 0], target_dir[..., 1]
    return np.stack([c * dx + s * dy, c * dy - s * dx], axis=-1)


class HeadingTargets:
    """Per-fighter target directions (n, F, 2), redrawn at resets and at random times."""

    def __init__(self, n_envs: int, n_fighters: int, resample_steps: int, rng: np.random.Generator) -> None:
        self.rng = rng
        self.resample_steps = max(1, resample_steps)
        self.directions = np.zeros((n_envs, n_fighters, 2))
        self.redraw(np.ones((n_envs, n_fighters), dtype=bool))

    def redraw(self, mask: np.ndarray) -> None:
        angles = self.rng.uniform(-np.pi, np.pi, size=mask.shape)
        fresh = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        self.directions = np.where(mask[..., None], fresh, self.directions)

    def step(self, done: np.ndarray) -> None:
        """After an env step: redraw for finished episodes and at random times."""
        mask = self.rng.random(self.directions.shape[:2]) < 1.0 / self.resample_steps
        mask |= done[:, None]
        self.redraw(mask)
