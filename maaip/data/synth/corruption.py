"""What an optical system does to clean marker trajectories, with the ground truth of it.

Every sample gets a reason code (:data:`REASONS`); code 0 is a good sample: the true position
plus sensor noise (isotropic Gaussian, ``noise_std`` per axis) with a residual drawn around a
per-marker level in ``residual_range``. The corrupted kinds:

* ``gap_short`` / ``gap_long``: occlusion, the sample is missing (invalid). Short gaps last
  up to ``short_gap_max`` frames (QTM would fill them); long ones 150-500 ms, on the medial
  (``*In``) markers of hands, elbows, knees and ankles that the limbs hide.
* Contact-loss bursts, at the moments the fighters touch (glove or forearm against the other
  fighter). With ``burst_probability`` a burst hits 1-4 markers near the contact point (on
  gloves, forearms, chest, head) for ``burst_frames`` frames; each marker in it either
  ``contact_vanish`` (missing), ``contact_fly`` (knocked away: moves off at 15-40 m/s for a
  few frames, then missing) or ``contact_swap`` (the tracker follows the nearest marker of the
  other fighter, at least ``swap_min_distance`` away throughout, instead).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

REASONS: tuple[str, ...] = ("clean", "gap_short", "gap_long", "contact_vanish", "contact_fly", "contact_swap")
CLEAN, GAP_SHORT, GAP_LONG, VANISH, FLY, SWAP = range(len(REASONS))
#: Reasons whose samples are missing in the file (the rest carry a wrong position).
MISSING = (GAP_SHORT, GAP_LONG, VANISH)

#: Marker names (without actor prefix) that occlusion hits more often...
OCCLUDED = ("LWristIn", "RWristIn", "LHandIn", "RHandIn", "LElbowIn", "RElbowIn", "LForefootIn", "RForefootIn",
            "Chest", "LKneeIn", "RKneeIn", "LAnkleIn", "RAnkleIn")
#: ...and the medial markers, hidden between the arms or legs, that long gaps hit.
LONG_OCCLUDED = ("LHandIn", "RHandIn", "LElbowIn", "RElbowIn", "LKneeIn", "RKneeIn", "LAnkleIn", "RAnkleIn")
#: Bodies whose markers a contact can knock off.
CONTACT_BODIES = ("left_hand", "right_hand", "left_lower_arm", "right_lower_arm", "torso", "head")


@dataclass(frozen=True)
class CorruptionConfig:
    noise_std: float = 0.0005  # m per axis
    residual_range: tuple[float, float] = (0.0005, 0.003)  # m, good samples
    short_gap_rate: float = 0.02  # gaps per marker per second (x3 on OCCLUDED markers)
    short_gap_max: int = 10  # frames (50 ms at 200 Hz)
    long_gaps_per_actor: float = 1.0  # expected long gaps per actor per 20 s
    long_gap_frames: tuple[int, int] = (30, 100)
    burst_probability: float = 0.7
    burst_markers: tuple[int, int] = (1, 4)
    burst_frames: tuple[int, int] = (3, 12)
    burst_radius: float = 0.2  # m from the contact point
    fly_speed: tuple[float, float] = (15.0, 40.0)  # m/s
    fly_frames: tuple[int, int] = (2, 5)
    swap_min_distance: float = 0.04  # m
    min_impact_speed: float = 1.5  # m/s

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Corrupted:
    """observed (T, M, 3) m, NaN = missing; residuals (T, M) m, NaN = missing; codes (T, M)."""

    observed: np.ndarray
    residuals: np.ndarray
    codes: np.ndarray
    bursts: list[dict]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of True in a 1-D mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def corrupt(
    clean: np.ndarray,
    names: list[str],
    actor_of: np.ndarray,
    marker_body: list[str],
    rate: float,
    rng: np.random.Generator,
    config: CorruptionConfig = CorruptionConfig(),
    touching: np.ndarray | None = None,
    contact_point: np.ndarray | None = None,
    residual_quantum: float = 0.0,
    impact_speed: np.ndarray | None = None,
) -> Corrupted:
    """Corrupt clean trajectories (T, M, 3) of markers called ``names`` (no actor prefix).

    ``touching`` (T,) and ``contact_point`` (T, 3) come from the contact model (two fighters);
    without them there are no contact-loss bursts. ``impact_speed`` (T,) m/s: a touch can knock
    markers off only when, during its first frames, the bodies close faster than
    ``min_impact_speed`` (a glove resting on a guard does not). Residuals are rounded to
    ``residual_quantum`` (the file's residual step) when it is positive.
    """
    n_frames, n_markers, _ = clean.shape
    cfg = config
    codes = np.zeros((n_frames, n_markers), dtype=np.uint8)
    observed = clean + rng.normal(0.0, cfg.noise_std, clean.shape)
    seconds = n_frames / rate
    occluded = np.array([n in OCCLUDED for n in names])

    # Occlusion: short gaps everywhere, long ones on the occluded markers.
    for m in range(n_markers):
        lam = cfg.short_gap_rate * seconds * (3.0 if occluded[m] else 1.0)
        for _ in range(rng.poisson(lam)):
            length = int(rng.integers(2, cfg.short_gap_max + 1))
            start = int(rng.integers(0, max(n_frames - length, 1)))
            codes[start:start + length, m] = GAP_SHORT
    candidates = np.flatnonzero([n in LONG_OCCLUDED for n in names])
    for actor in np.unique(actor_of):
        mine = candidates[actor_of[candidates] == actor]
        if not len(mine):
            continue
        for _ in range(rng.poisson(cfg.long_gaps_per_actor * seconds / 20.0)):
            m = int(rng.choice(mine))
            length = int(rng.integers(cfg.long_gap_frames[0], cfg.long_gap_frames[1] + 1))
            start = int(rng.integers(0, max(n_frames - length, 1)))
            codes[start:start + length, m] = GAP_LONG
    # A short gap that now touches a long one merges into it: recode runs by their length.
    for m in range(n_markers):
        for a, b in _runs(codes[:, m] > 0):
            codes[a:b, m] = GAP_SHORT if b - a <= cfg.short_gap_max else GAP_LONG

    # Contact-loss bursts.
    bursts: list[dict] = []
    if touching is not None and contact_point is not None and len(np.unique(actor_of)) > 1:
        eligible = np.array([b in CONTACT_BODIES for b in marker_body])
        for onset, end in _runs(touching):
            if impact_speed is not None and impact_speed[onset:min(end, onset + 5)].max() < cfg.min_impact_speed:
                continue
            if rng.random() >= cfg.burst_probability:
                continue
            near = np.linalg.norm(clean[onset] - contact_point[onset], axis=1) <= cfg.burst_radius
            pool = np.flatnonzero(near & eligible)
            if not len(pool):
                continue
            k = int(rng.integers(cfg.burst_markers[0], cfg.burst_markers[1] + 1))
            chosen = rng.choice(pool, size=min(k, len(pool)), replace=False)
            start = max(0, onset + int(rng.integers(-2, 3)))
            for m in chosen:
                length = int(rng.integers(cfg.burst_frames[0], cfg.burst_frames[1] + 1))
                stop = min(n_frames, start + length)
                if stop <= start:
                    continue
                mode = rng.choice([VANISH, FLY, SWAP], p=[0.35, 0.4, 0.25])
                others = np.flatnonzero(actor_of != actor_of[m])
                if mode == SWAP:
                    # The tracker locks onto a real, visible marker of the other fighter.
                    dist = np.linalg.norm(clean[start:stop, others] - clean[start:stop, m:m + 1], axis=2).min(axis=0)
                    visible = (codes[start:stop, others] == CLEAN).all(axis=0) & ~np.isin(others, chosen)
                    ok = (dist >= cfg.swap_min_distance) & visible
                    if not ok.any():
                        mode = VANISH
                    else:
                        partner = int(others[ok][np.argmin(dist[ok])])
                        observed[start:stop, m] = clean[start:stop, partner] + rng.normal(
                            0.0, cfg.noise_std, (stop - start, 3))
                if mode == FLY:
                    away = clean[start, m] - contact_point[onset]
                    direction = away / max(np.linalg.norm(away), 1e-9) + rng.normal(0.0, 0.5, 3)
                    direction /= np.linalg.norm(direction)
                    speed = rng.uniform(*cfg.fly_speed)
                    n_fly = min(int(rng.integers(cfg.fly_frames[0], cfg.fly_frames[1] + 1)), stop - start)
                    steps = np.arange(1, n_fly + 1)[:, None] / rate
                    observed[start:start + n_fly, m] = clean[start, m] + speed * steps * direction
                    codes[start:start + n_fly, m] = FLY
                    codes[start + n_fly:stop, m] = VANISH
                else:
                    codes[start:stop, m] = mode
                bursts.append({"frame": int(start), "marker": int(m), "mode": REASONS[int(mode)],
                               "frames": int(stop - start)})

    lo, hi = cfg.residual_range
    level = rng.uniform(lo + 0.2 * (hi - lo), lo + 0.5 * (hi - lo), n_markers)
    residuals = np.clip(level * np.exp(rng.normal(0.0, 0.25, (n_frames, n_markers))), lo, hi)
    wrong = (codes == FLY) | (codes == SWAP)
    residuals[wrong] = rng.uniform(0.5 * (lo + hi), 1.3 * hi, int(wrong.sum()))
    if residual_quantum > 0:
        residuals = np.maximum(np.rint(residuals / residual_quantum), 1) * residual_quantum
    missing = np.isin(codes, MISSING)
    observed[missing] = np.nan
    residuals[missing] = np.nan
    return Corrupted(observed, residuals, codes, bursts)
