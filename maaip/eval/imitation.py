"""A discriminator-free imitation score: how much do rollouts look like the motion data?

Pure functions on transition arrays (rows = transitions, columns = features such as
[o_t, o_t+1]). Features are standardised with the dataset's statistics,
z = (x - mean_data) / max(std_data, STD_FLOOR), so every feature counts about equally in
distances; the floor (0.01 in feature units: m, m/s, rad/s, unit-vector components) keeps a
feature that is almost constant in the data from turning tiny differences into huge distances.

1. Nearest-neighbour ratio. Split the dataset into halves A and B by blocks of ``segment``
   consecutive transitions of a clip (a random frame split would pair each frame with its
   neighbour a thirtieth of a second away and make the data look closer to itself than any
   new motion could be). With d(x, A) = min_{a in A} ||z(x) - z(a)||,

       ratio = mean_{r in rollout} d(r, A) / mean_{b in B} d(b, A)

   1.0: rollouts are as close to the data as held-out data is; larger is worse.
2. Classifier two-sample test: a fresh MLP is trained to tell rollout (label 1) from dataset
   (label 0) transitions, on equal numbers of each; its accuracy on held-out samples is the
   score. 0.5: indistinguishable; 1.0: always told apart. Far from the data (early in
   training) the MLP separates every policy perfectly, so two finer readings come with it:
   the held-out log-loss (nats; ln 2 = 0.693 at chance, lower = told apart more
   confidently) and a linear probe: logistic regression on the projections onto the
   dataset's ``probe_components`` (8) principal components (of the standardised features).
   On all ~450 features any two samples of a few thousand are linearly separable
   (dimension > samples / 2), so only the low-dimensional probe stays graded: measured on
   the bundled sample, it read 0.997 for an untrained policy and 0.83-0.84 for trained
   ones, where the MLP read 1.0 for all three.
3. Coverage: every rollout transition votes for the clip of its nearest dataset transition;
   a rollout segment (``segment`` consecutive steps of one fighter in one episode) goes to
   the clip most of its transitions voted for; coverage = distinct clips won / clips in the
   dataset. Mode collapse (the policy always doing the same thing) shows as low coverage
   even when 1. and 2. look fine. It is bounded by segments / clips: roll out enough. Motion
   far from all the data is nearest to some clip too, so in the report only segments whose
   median nearest distance is within ``coverage_radius`` (3) times the data's own mean
   distance (score 1's denominator) may win a clip.

Engagement helpers: falls per minute, mean horizontal distance between fighters, hits per
minute (a hit = a step where the damage a fighter deals rises above a threshold after a step
below it, so a long push counts once) and punches thrown per minute, for the rollout and for
the interaction data alike (a punch = a step where a hand reaches more than ``PUNCH_REACH_M``
ahead of the pelvis, in the fighter's heading frame, after a step where neither did). A policy
that keeps its guard and never throws reads well on the three scores above, since guard
frames are most of the data; the punch rate and the mean hand speed (also beside the data's)
show it. Punches landed per minute, for both too: a step where a fighter's glove comes within
``LANDED_GAP_M`` of the opponent's head, torso or pelvis geoms (the bodies damage is counted
on) after a step where it was not, judged from the fighters' poses alone, so that the motion
data, which has no forces, is measured the same way. Thrown and landed are counted apart (hooks
and short punches land without reaching ``PUNCH_REACH_M``), so landed can exceed thrown; the
CLI's table calls landed "gloves on target" for that reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

if TYPE_CHECKING:
    from maaip.data.datasets import InteractionDataset, SingleDataset

_CHUNK = 2048
STD_FLOOR = 0.01
#: A hand this far (m) ahead of the pelvis is thrown: guard holds it at ~0.3 m, a punch reaches ~0.6 m.
PUNCH_REACH_M = 0.5
#: A glove this close (m) to the opponent's head, torso or pelvis surface has landed.
LANDED_GAP_M = 0.01


# ---------------------------------------------------------------------------- features
def standardizer(reference: np.ndarray, floor: float = STD_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (at least ``floor``) of reference (N, D), float64."""
    reference = np.asarray(reference, dtype=np.float64)
    return reference.mean(axis=0), np.maximum(reference.std(axis=0), floor)


def _check(name: str, x: np.ndarray, width: int | None = None) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"{name} must be a non-empty (N, D) array, got shape {x.shape}")
    if width is not None and x.shape[1] != width:
        raise ValueError(f"{name} has {x.shape[1]} features, expected {width}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return x


def nearest(queries: np.ndarray, reference: np.ndarray, chunk: int = _CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """Euclidean distance (N,) from each query row to its nearest reference row, and that row's index.

    Brute force in float32 chunks (|q|^2 + |r|^2 - 2 q.r): k-d trees do not help in hundreds of dimensions.
    """
    ref = torch.as_tensor(np.asarray(reference, dtype=np.float32))
    ref_sq = (ref * ref).sum(dim=1)
    dist = np.empty(len(queries))
    index = np.empty(len(queries), dtype=np.int64)
    with torch.no_grad():
        for start in range(0, len(queries), chunk):
            q = torch.as_tensor(np.asarray(queries[start:start + chunk], dtype=np.float32))
            d2 = (q * q).sum(dim=1, keepdim=True) + ref_sq[None] - 2.0 * q @ ref.T
            best, arg = d2.min(dim=1)
            dist[start:start + len(q)] = best.clamp_min(0.0).sqrt().numpy()
            index[start:start + len(q)] = arg.numpy()
    return dist, index


def block_ids(n: int, clip_index: np.ndarray | None, segment: int) -> np.ndarray:
    """(n,) id of each transition's block: ``segment`` consecutive transitions of one clip."""
    if clip_index is None:
        return np.arange(n) // max(segment, 1)
    clip_index = np.asarray(clip_index)
    if clip_index.shape != (n,):
        raise ValueError(f"clip_index must be ({n},), got {clip_index.shape}")
    # Position inside the clip: rank among the clip's rows, in file order.
    order = np.argsort(clip_index, kind="stable")
    sorted_clips = clip_index[order]
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_clips)) + 1]
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    _, ids = np.unique(np.stack([clip_index, position // max(segment, 1)], axis=1), axis=0, return_inverse=True)
    return ids.ravel()


def split_halves(n: int, clip_index: np.ndarray | None = None, segment: int = 30, seed: int = 0) -> np.ndarray:
    """(n,) True for half A, False for half B: blocks (see :func:`block_ids`) shuffled and dealt alternately."""
    ids = block_ids(n, clip_index, segment)
    n_blocks = int(ids.max()) + 1
    if n_blocks < 2:
        raise ValueError("the dataset needs at least two blocks of transitions to be split in halves")
    perm = np.random.default_rng(seed).permutation(n_blocks)
    in_a = np.zeros(n_blocks, dtype=bool)
    in_a[perm[::2]] = True
    return in_a[ids]


def _subsample(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= limit else np.sort(rng.choice(n, size=limit, replace=False))


# ---------------------------------------------------------------------------- 1. nearest neighbours
@dataclass(frozen=True)
class NearestNeighbourScore:
    ratio: float  # rollout_distance / data_distance; 1.0 = as close as the data is to itself
    rollout_distance: float  # mean standardised distance of rollout transitions to half A
    data_distance: float  # mean standardised distance of half B to half A
    n_reference: int
    n_rollout: int
    n_data: int


def nearest_neighbour_ratio(
    rollout: np.ndarray,
    dataset: np.ndarray,
    clip_index: np.ndarray | None = None,
    *,
    segment: int = 30,
    max_reference: int = 8192,
    max_queries: int = 4096,
    seed: int = 0,
) -> NearestNeighbourScore:
    """Score 1 of the module doc on rollout (N, D) and dataset (M, D) transitions."""
    dataset = _check("dataset", dataset)
    rollout = _check("rollout", rollout, dataset.shape[1])
    rng = np.random.default_rng(seed)
    mean, std = standardizer(dataset)
    in_a = split_halves(len(dataset), clip_index, segment, seed)
    half_a, half_b = dataset[in_a], dataset[~in_a]
    ref = (half_a[_subsample(len(half_a), max_reference, rng)] - mean) / std
    data_q = (half_b[_subsample(len(half_b), max_queries, rng)] - mean) / std
    roll_q = (rollout[_subsample(len(rollout), max_queries, rng)] - mean) / std
    d_data = float(nearest(data_q, ref)[0].mean())
    d_roll = float(nearest(roll_q, ref)[0].mean())
    ratio = d_roll / d_data if d_data > 0 else (1.0 if d_roll == 0 else float("inf"))
    return NearestNeighbourScore(ratio, d_roll, d_data, len(ref), len(roll_q), len(data_q))


# ---------------------------------------------------------------------------- 2. classifier
@dataclass(frozen=True)
class ClassifierScore:
    accuracy: float  # held-out accuracy; 0.5 = indistinguishable
    n_train: int
    n_test: int
    log_loss: float = float("nan")  # held-out binary cross-entropy (nats); ln 2 = chance
    linear_accuracy: float = float("nan")  # logistic regression on the data's principal components
    linear_log_loss: float = float("nan")


def classifier_accuracy(
    rollout: np.ndarray,
    dataset: np.ndarray,
    *,
    hidden: int = 32,
    epochs: int = 150,
    learning_rate: float = 1e-2,
    weight_decay: float = 1e-4,
    test_fraction: float = 0.3,
    max_samples: int = 2048,
    probe_components: int = 8,
    seed: int = 0,
) -> ClassifierScore:
    """Score 2 of the module doc: a 2-hidden-layer MLP (ReLU), full-batch Adam, BCE loss, and
    the linear probe on the dataset's first ``probe_components`` principal components.

    n = min(len(rollout), len(dataset), max_samples) samples are drawn from each side; a
    stratified ``test_fraction`` of them is held out; inputs are standardised with the
    training samples' statistics.
    """
    dataset = _check("dataset", dataset)
    rollout = _check("rollout", rollout, dataset.shape[1])
    rng = np.random.default_rng(seed)
    n = min(len(rollout), len(dataset), max_samples)
    n_test = max(int(round(n * test_fraction)), 1)
    if n - n_test < 1:
        raise ValueError("need at least two transitions on each side to train and test a classifier")
    sides = [x[rng.choice(len(x), size=n, replace=False)] for x in (dataset, rollout)]
    train = np.concatenate([s[n_test:] for s in sides])
    test = np.concatenate([s[:n_test] for s in sides])
    y_train = np.r_[np.zeros(n - n_test), np.ones(n - n_test)]
    y_test = np.r_[np.zeros(n_test), np.ones(n_test)]
    mean, std = standardizer(train)
    x_train = torch.as_tensor((train - mean) / std, dtype=torch.float32)
    x_test = torch.as_tensor((test - mean) / std, dtype=torch.float32)
    t_train = torch.as_tensor(y_train, dtype=torch.float32)
    threads = torch.get_num_threads()
    # Small matrices: one thread is as fast, and immune to other processes holding the cores.
    torch.set_num_threads(1)
    d_mean, d_std = standardizer(dataset)
    basis = principal_axes((dataset - d_mean) / d_std, probe_components)
    p_train, p_test = (((x - d_mean) / d_std) @ basis for x in (train, test))
    p_mean, p_std = standardizer(p_train)
    p_train_t = torch.as_tensor((p_train - p_mean) / p_std, dtype=torch.float32)
    p_test_t = torch.as_tensor((p_test - p_mean) / p_std, dtype=torch.float32)
    try:
        mlp = _train_and_test(x_train, t_train, x_test, y_test, hidden, epochs, learning_rate, weight_decay, seed)
        linear = _train_and_test(p_train_t, t_train, p_test_t, y_test, 0, epochs, learning_rate, weight_decay, seed)
    finally:
        torch.set_num_threads(threads)
    return ClassifierScore(mlp[0], len(x_train), len(x_test), mlp[1], linear[0], linear[1])


def principal_axes(z: np.ndarray, k: int, max_rows: int = 20000) -> np.ndarray:
    """(D, k') the first k' = min(k, D) principal axes of the (standardised) rows z (N, D)."""
    rows = z if len(z) <= max_rows else z[np.linspace(0, len(z) - 1, max_rows).astype(int)]
    _, _, vt = np.linalg.svd(rows - rows.mean(0), full_matrices=False)
    return vt[:min(k, vt.shape[0])].T


def _train_and_test(x_train: torch.Tensor, t_train: torch.Tensor, x_test: torch.Tensor, y_test: np.ndarray,
                    hidden: int, epochs: int, learning_rate: float, weight_decay: float, seed: int
                    ) -> tuple[float, float]:
    """Held-out accuracy and log-loss of a classifier fitted full-batch (hidden 0: logistic regression)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        if hidden > 0:
            net = torch.nn.Sequential(
                torch.nn.Linear(x_train.shape[1], hidden), torch.nn.ReLU(),
                torch.nn.Linear(hidden, hidden), torch.nn.ReLU(),
                torch.nn.Linear(hidden, 1),
            )
        else:
            net = torch.nn.Sequential(torch.nn.Linear(x_train.shape[1], 1))
        optimiser = torch.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
        loss_fn = torch.nn.BCEWithLogitsLoss()
        for _ in range(epochs):
            optimiser.zero_grad()
            loss = loss_fn(net(x_train).squeeze(1), t_train)
            loss.backward()
            optimiser.step()
        with torch.no_grad():
            logits = net(x_test).squeeze(1)
            held_out = float(loss_fn(logits, torch.as_tensor(y_test, dtype=torch.float32)))
            predicted = (logits > 0).numpy()
    return float((predicted == y_test.astype(bool)).mean()), held_out


# ---------------------------------------------------------------------------- 3. coverage
@dataclass(frozen=True)
class CoverageScore:
    coverage: float  # clips_won / n_clips
    clips_won: int
    n_clips: int
    n_segments: int
    segments_per_clip: list[int] = field(default_factory=list)
    n_voting: int = 0  # segments close enough to the data to win a clip


def coverage(
    rollout: np.ndarray,
    rollout_segments: np.ndarray,
    dataset: np.ndarray,
    clip_index: np.ndarray,
    *,
    n_clips: int | None = None,
    max_distance: float | None = None,
    max_reference: int = 16384,
) -> CoverageScore:
    """Score 3 of the module doc. ``rollout_segments`` (N,) labels each rollout row's segment.

    The reference is the whole dataset, thinned by a common stride when larger than
    ``max_reference`` (a stride, not a random draw, so short clips keep their share).
    ``max_distance``: segments whose median standardised nearest distance exceeds it win no clip.
    """
    dataset = _check("dataset", dataset)
    rollout = _check("rollout", rollout, dataset.shape[1])
    clip_index = np.asarray(clip_index, dtype=np.int64)
    rollout_segments = np.asarray(rollout_segments)
    if clip_index.shape != (len(dataset),) or rollout_segments.shape != (len(rollout),):
        raise ValueError("clip_index and rollout_segments must label every row of dataset and rollout")
    n_clips = int(n_clips if n_clips is not None else clip_index.max() + 1)
    mean, std = standardizer(dataset)
    stride = max(int(np.ceil(len(dataset) / max_reference)), 1)
    ref_rows = np.arange(0, len(dataset), stride)
    distance, nearest_row = nearest((rollout - mean) / std, (dataset[ref_rows] - mean) / std)
    votes = clip_index[ref_rows[nearest_row]]
    _, segment = np.unique(rollout_segments, return_inverse=True)
    segment = segment.ravel()
    n_segments = int(segment.max()) + 1
    tally = np.zeros((n_segments, n_clips), dtype=np.int64)
    np.add.at(tally, (segment, votes), 1)
    winners = tally.argmax(axis=1)
    if max_distance is not None:
        order = np.argsort(segment, kind="stable")
        groups = np.split(distance[order], np.flatnonzero(np.diff(segment[order])) + 1)
        close = np.array([np.median(g) <= max_distance for g in groups])
        winners = winners[close]
    per_clip = np.bincount(winners, minlength=n_clips)
    won = int((per_clip > 0).sum())
    return CoverageScore(won / n_clips, won, n_clips, n_segments, per_clip.tolist(), int(len(winners)))


def rollout_segment_ids(done: np.ndarray, segment: int = 30) -> np.ndarray:
    """(T, E) segment id of each step of E environments run for T steps.

    A segment is ``segment`` consecutive steps of one environment inside one episode; step t
    with done[t] = True is the last step of its episode.
    """
    done = np.asarray(done, dtype=bool)
    if done.ndim != 2:
        raise ValueError(f"done must be (T, E), got {done.shape}")
    steps, envs = done.shape
    episode = np.cumsum(np.vstack([np.zeros((1, envs), dtype=np.int64), done[:-1].astype(np.int64)]), axis=0)
    # Step inside the episode: t minus the step where the episode began.
    t = np.broadcast_to(np.arange(steps)[:, None], done.shape)
    began = np.where(np.vstack([np.ones((1, envs), dtype=bool), done[:-1]]), t, 0)
    began = np.maximum.accumulate(began, axis=0)
    chunk = (t - began) // max(segment, 1)
    env = np.broadcast_to(np.arange(envs)[None], done.shape)
    _, ids = np.unique(np.stack([env.ravel(), episode.ravel(), chunk.ravel()], axis=1), axis=0, return_inverse=True)
    return ids.reshape(done.shape)


# ---------------------------------------------------------------------------- engagement
def falls_per_minute(fallen: np.ndarray, rate: float) -> np.ndarray:
    """(F,) falls per simulated minute of each fighter; fallen (T, E, F) bool, ``rate`` steps/s.

    falls_f = sum_{t,e} fallen[t, e, f] / (T E / rate / 60).
    """
    fallen = np.asarray(fallen, dtype=bool)
    minutes = fallen.shape[0] * fallen.shape[1] / rate / 60.0
    return fallen.sum(axis=(0, 1)) / minutes


def fighter_distances(root_pos: np.ndarray) -> np.ndarray:
    """(..., P) horizontal pelvis distance (m) of each of the P fighter pairs; root_pos (..., F, 3)."""
    xy = np.asarray(root_pos, dtype=np.float64)[..., :2]
    n = xy.shape[-2]
    if n < 2:
        raise ValueError("engagement needs at least two fighters")
    return np.stack([np.linalg.norm(xy[..., i, :] - xy[..., j, :], axis=-1)
                     for i in range(n) for j in range(i + 1, n)], axis=-1)


def mean_fighter_distance(root_pos: np.ndarray) -> float:
    """Mean horizontal pelvis distance (m) over all steps and fighter pairs; root_pos (T, E, F, 3)."""
    return float(fighter_distances(root_pos).mean())


def hits_per_minute(dealt: np.ndarray, rate: float, threshold: float = 10.0,
                    done: np.ndarray | None = None) -> np.ndarray:
    """(F,) hits landed per simulated minute by each fighter; dealt (T, E, F) damage dealt per step (N).

    hit[t] = dealt[t] > threshold and not dealt[t-1] > threshold (t-1 in the same episode;
    ``done`` (T, E) marks episode ends, after which the previous step counts as no contact).
    """
    dealt = np.asarray(dealt, dtype=np.float64)
    return onsets_per_minute(dealt > threshold, rate, done)


def onsets_per_minute(active: np.ndarray, rate: float, done: np.ndarray | None = None) -> np.ndarray:
    """(F,) steps per simulated minute where ``active`` (T, E, F) turns on: active[t] and not
    active[t-1] (t-1 in the same episode; ``done`` (T, E) marks episode ends)."""
    active = np.asarray(active, dtype=bool)
    before = np.zeros_like(active)
    before[1:] = active[:-1]
    if done is not None:
        before[1:] &= ~np.asarray(done, dtype=bool)[:-1, :, None]
    minutes = active.shape[0] * active.shape[1] / rate / 60.0
    return (active & ~before).sum(axis=(0, 1)) / minutes


_HANDS = ("right_hand", "left_hand")


def _body_vector(obs: np.ndarray, block: str, body: str) -> np.ndarray:
    """(..., 3) one body's vector of a self-observation block (``body_pos`` holds the 14 non-root
    bodies, ``body_linvel`` all 15, both in BODY_NAMES order) from observations (..., >= 223)."""
    from maaip.sim.humanoid import BODY_NAMES
    from maaip.sim.observations import SELF_SPEC

    index = BODY_NAMES.index(body) - (1 if block == "body_pos" else 0)
    start = SELF_SPEC.slices[block].start + 3 * index
    return obs[..., start:start + 3]


def hand_reach(obs: np.ndarray) -> np.ndarray:
    """(...,) how far (m) the farther-forward hand is ahead of the pelvis: the larger x of the two
    hands' positions in the observer's heading frame, read from observations (..., >= 223)."""
    return np.maximum(*(_body_vector(obs, "body_pos", hand)[..., 0] for hand in _HANDS))


def hand_speed(obs: np.ndarray) -> np.ndarray:
    """(...,) mean speed (m/s) of the two hands, read from observations (..., >= 223): the
    hands' linear velocities are world velocities expressed in the heading frame, so their
    norms are the world speeds."""
    speeds = [np.linalg.norm(_body_vector(obs, "body_linvel", hand), axis=-1) for hand in _HANDS]
    return (speeds[0] + speeds[1]) / 2


def mean_hand_speed(obs: np.ndarray) -> np.ndarray:
    """(F,) each fighter's mean hand speed (m/s) over all steps; obs (..., F, >= 223)."""
    speed = hand_speed(np.asarray(obs))
    return speed.reshape(-1, speed.shape[-1]).mean(axis=0)


def punches_per_minute(obs: np.ndarray, rate: float, done: np.ndarray | None = None,
                       reach: float = PUNCH_REACH_M) -> np.ndarray:
    """(F,) punches thrown per minute; obs (T, E, F, >= 223), ``done`` (T, E) as in :func:`hits_per_minute`."""
    return onsets_per_minute(hand_reach(obs) > reach, rate, done)


def dataset_punches_per_minute(interaction: InteractionDataset, reach: float = PUNCH_REACH_M) -> np.ndarray:
    """(F,) punches per minute in an interaction dataset, each clip counted on its own."""
    obs = np.moveaxis(interaction.obs, 0, 1)[:, None]  # (N, 1, F, 274)
    return punches_per_minute(obs, interaction.pairs[0][0].rate, _clip_ends(interaction), reach)


def _clip_ends(interaction: InteractionDataset) -> np.ndarray:
    """(N, 1) ``done`` of a dataset read as one scene: True at the last transition of each clip."""
    clip = np.asarray(interaction.clip_index)
    return np.append(clip[1:] != clip[:-1], True)[:, None]


def landed(qpos: np.ndarray, gap: float = LANDED_GAP_M) -> np.ndarray:
    """(..., 2) bool: fighter f's glove is within ``gap`` (m) of the other fighter's head, torso or
    pelvis; qpos (..., 2, 35) of the two fighters of a scene."""
    from maaip.data.fk import forward_kinematics_qpos
    from maaip.data.retarget.contact import nearest_glove_gap

    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.shape[-2] != 2:
        raise ValueError(f"landed punches need the two fighters' qpos (..., 2, 35), got {qpos.shape}")
    kin_a, kin_b = (forward_kinematics_qpos(qpos[..., f, :].reshape(-1, 35)) for f in (0, 1))  # each posed once
    gaps = torch.stack([nearest_glove_gap(kin_a, kin_b), nearest_glove_gap(kin_b, kin_a)], dim=-1).numpy()
    return gaps.reshape(*qpos.shape[:-2], 2) < gap


def landed_per_minute(qpos: np.ndarray, rate: float, done: np.ndarray | None = None,
                      gap: float = LANDED_GAP_M) -> np.ndarray:
    """(F,) punches landed per minute; qpos (T, E, 2, 35), ``done`` (T, E) as in :func:`hits_per_minute`."""
    return onsets_per_minute(landed(qpos, gap), rate, done)


def dataset_landed_per_minute(interaction: InteractionDataset, gap: float = LANDED_GAP_M) -> np.ndarray:
    """(F,) punches landed per minute in an interaction dataset's paired states, each clip on its own."""
    return landed_per_minute(np.asarray(interaction.qpos)[:, None], interaction.pairs[0][0].rate,
                             _clip_ends(interaction), gap)


# ---------------------------------------------------------------------------- the report
@dataclass
class Rollout:
    """What a policy rollout of E scenes x T policy steps records (F fighters per scene).

    obs: (T, E, F, 274) observations acted on at step t; next_obs: (T, E, F, 274) the
    observations of the state step t reached (the env's ``terminal_obs``); done, blowup: (T, E);
    fallen: (T, E, F); dealt: (T, E, F) damage dealt per step (N); root_pos: (T, E, F, 3)
    world pelvis positions at step t; rate: policy steps per second.
    """

    obs: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    fallen: np.ndarray
    dealt: np.ndarray
    root_pos: np.ndarray
    rate: float
    blowup: np.ndarray | None = None
    #: (T, E, F, 35) the fighters' qpos at step t (for the landed punches; None: not counted).
    qpos: np.ndarray | None = None


@dataclass(frozen=True)
class PriorScore:
    """The three scores against one dataset (the single-motion or the interaction data)."""

    nearest_neighbour: NearestNeighbourScore
    classifier: ClassifierScore
    coverage: CoverageScore


@dataclass(frozen=True)
class ImitationReport:
    single: PriorScore | None
    interaction: PriorScore | None
    falls_per_minute: list[float]
    mean_distance_m: float
    #: the same in the interaction data's paired states (None without it)
    data_mean_distance_m: float | None
    hits_per_minute: list[float]
    #: Punches thrown per minute by each fighter, and in the interaction data (empty without it).
    punches_per_minute: list[float]
    data_punches_per_minute: list[float]
    #: Mean hand speed (m/s) of each fighter, and in the interaction data: "it just stands there" shows here.
    hand_speed_m_s: list[float]
    data_hand_speed_m_s: list[float]
    #: Punches landed per minute by each fighter, and in the interaction data (empty: not counted).
    landed_per_minute: list[float]
    data_landed_per_minute: list[float]
    steps: int
    envs: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def prior_score(rollout: np.ndarray, segments: np.ndarray, dataset: np.ndarray, clip_index: np.ndarray,
                n_clips: int, seed: int = 0, segment: int = 30, coverage_radius: float = 3.0) -> PriorScore:
    """The three scores of rollout transitions against one dataset's transitions."""
    nn = nearest_neighbour_ratio(rollout, dataset, clip_index, segment=segment, seed=seed)
    return PriorScore(
        nn,
        classifier_accuracy(rollout, dataset, seed=seed),
        coverage(rollout, segments, dataset, clip_index, n_clips=n_clips,
                 max_distance=coverage_radius * nn.data_distance),
    )


def imitation_report(rollout: Rollout, single: SingleDataset | None = None, interaction: InteractionDataset | None = None,
                     *, seed: int = 0, segment: int = 30, hit_threshold: float = 10.0) -> ImitationReport:
    """Scores of a rollout against a SingleDataset (transitions (o_self_t, o_self_t+1) per fighter)
    and an InteractionDataset ((o_t, o_self_t+1) per fighter), plus engagement numbers."""
    from maaip.sim.observations import SELF_SIZE

    steps, envs, n_fighters = rollout.obs.shape[:3]
    keep = np.ones((steps, envs), dtype=bool) if rollout.blowup is None else ~np.asarray(rollout.blowup, bool)
    seg = rollout_segment_ids(rollout.done, segment)
    # One segment per fighter: id * F + f.
    seg_f = (seg[..., None] * n_fighters + np.arange(n_fighters))[keep].ravel()

    def rows(x: np.ndarray) -> np.ndarray:
        return x[keep].reshape(-1, x.shape[-1])

    single_score = interaction_score = None
    if single is not None:
        roll = np.concatenate([rows(rollout.obs[..., :SELF_SIZE]), rows(rollout.next_obs[..., :SELF_SIZE])], axis=1)
        data = np.concatenate([single.obs, single.next_obs], axis=1)
        single_score = prior_score(roll, seg_f, data, single.clip_index, len(single.clips), seed, segment)
    if interaction is not None:
        roll = np.concatenate([rows(rollout.obs), rows(rollout.next_obs[..., :SELF_SIZE])], axis=1)
        data = np.concatenate([np.concatenate([interaction.obs[i], interaction.next_self_obs[i]], axis=1)
                               for i in range(interaction.obs.shape[0])])
        clips = np.tile(interaction.clip_index, interaction.obs.shape[0])
        interaction_score = prior_score(roll, seg_f, data, clips, len(interaction.pairs), seed, segment)
    return ImitationReport(
        single=single_score,
        interaction=interaction_score,
        falls_per_minute=falls_per_minute(rollout.fallen, rollout.rate).tolist(),
        mean_distance_m=mean_fighter_distance(rollout.root_pos),
        data_mean_distance_m=(None if interaction is None
                              else mean_fighter_distance(np.asarray(interaction.qpos)[:, None, :, :3])),
        hits_per_minute=hits_per_minute(rollout.dealt, rollout.rate, hit_threshold, rollout.done).tolist(),
        punches_per_minute=punches_per_minute(rollout.obs, rollout.rate, rollout.done).tolist(),
        data_punches_per_minute=[] if interaction is None else dataset_punches_per_minute(interaction).tolist(),
        hand_speed_m_s=mean_hand_speed(rollout.obs[keep]).tolist(),
        data_hand_speed_m_s=[] if interaction is None else mean_hand_speed(np.moveaxis(interaction.obs, 0, 1)).tolist(),
        landed_per_minute=[] if rollout.qpos is None else landed_per_minute(rollout.qpos, rollout.rate, rollout.done).tolist(),
        data_landed_per_minute=[] if interaction is None else dataset_landed_per_minute(interaction).tolist(),
        steps=steps,
        envs=envs,
    )


def trained_datasets(run: Path) -> tuple[str | None, str | None]:
    """The single-actor and (shared) interaction dataset a run was trained on, from its checkpoint."""
    from maaip.rl.checkpoint import load_checkpoint

    sources = load_checkpoint(run, mmap=True).get("sources") or {}  # the rollout loads the networks
    interaction = sources.get("interaction") or []
    return sources.get("single"), (interaction[0] if len(interaction) == 1 else None)


def report_imitation_run(run: Path | str, single: Path | str | None = None, interaction: Path | str | None = None,
                         *, envs: int = 8, steps: int = 300, seed: int = 0) -> ImitationReport:
    """The imitation report of a trained run (``maaip report imitation``): ``envs`` seeded scenes of
    ``steps`` policy steps with deterministic means, scored against both datasets (by default the
    ones the run was trained on)."""
    from maaip.errors import MaaipError
    from maaip.eval.clips import dataset_kind

    run = Path(run)
    if not run.is_dir():
        raise MaaipError(f"{run}: no such run folder")
    if single is None or interaction is None:
        from maaip.rl.checkpoint import require_trained_datasets

        trained_single, trained_interaction = trained_datasets(run)
        single = single if single is not None else trained_single
        interaction = interaction if interaction is not None else trained_interaction
        for path, flag in ((single, "--single"), (interaction, "--interaction")):
            if path is None:
                why = ("was trained on one interaction dataset per fighter" if flag == "--interaction"
                       else "names no single-actor dataset")
                raise MaaipError(f"{run}: its checkpoint {why}; pass {flag} (the dataset to score against)")
            require_trained_datasets([path], run, flag)
    for path, expected in ((single, "single"), (interaction, "interaction")):
        kind = dataset_kind(path)
        if kind != expected:
            article = "an" if kind[0] in "aeiou" else "a"  # "an single dataset" read wrong
            raise MaaipError(f"{path}: is {article} {kind} dataset, expected the {expected} one "
                             f"(--single ds.h5 --interaction duo.h5)")
    from maaip.data.datasets import read_interaction, read_single, require_policy_rate
    from maaip.eval.reports import rollout_run

    single_ds, interaction_ds = read_single(single), read_interaction(interaction)
    require_policy_rate(single, single_ds.clips)
    require_policy_rate(interaction, [clip for pair in interaction_ds.pairs for clip in pair])
    record = rollout_run(run, n_envs=envs, steps=steps, seed=seed)
    return imitation_report(record.imitation_rollout(), single_ds, interaction_ds)
