"""The paper's evaluation tables: damage (its Table 1) and heading (its Table 2).

Every run is evaluated on the same seeded initial states, with deterministic policy means.
By default these are the environment's random placements (global positions 1-3 m apart and
orientations, drawn from ``seed``; ``separation`` sets another range of distances, e.g. the
recorded sparring's 0.9-1.6 m); with :class:`Starts` from an interaction dataset they are
its paired states instead (both fighters' poses and velocities at seeded frames of the
recorded sparring), i.e. the fighters start mid-bout, as in the data.

Damage: ``episodes`` scenes run for up to ``length`` policy steps. By default an episode
ends at the first fall of either fighter (as in training); with ``on_fall="restart"`` a fall
(or a blow-up) restarts the scene from a fresh start, drawn as training draws them, and the
episode goes on, so that every episode lasts ``length`` steps (the paper's "episodes of
length 1200 each" read literally; the episodes are then paired across runs by their first
start only). Per fighter, the cumulative contact normal force received on head, torso and
pelvis (N) over the episode, and the same dealt to the opponent, averaged over episodes (std
as spread), and the number of episodes in which each fighter was hit at all. These sums are
heavy-tailed (a clinch or a fall onto the opponent adds thousands of newtons in one
episode), so comparisons between runs are best read with :func:`paired_bootstrap_below` on
the per-episode sums. Beside them, how far apart the fighters stayed (horizontal pelvis
distance: its mean over each episode's steps and its minimum, each averaged over the
episodes), since fighters that never close in cannot be hit, and how long the episodes
lasted (a run that falls sooner has less time to be hit).

Heading: each fighter gets a target direction, redrawn as in training; its normalised
task return is the mean per-step heading reward (:func:`maaip.rl.rewards.heading_reward`,
in [0, 1]) over the episode, i.e. the return divided by the episode length.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from maaip.data.takes import atomic_path
from maaip.errors import MaaipError
from maaip.eval.imitation import fighter_distances
from maaip.eval.tables import TableFiles, write_table
from maaip.rl.config import MIN_START_SEPARATION
from maaip.rl.inference import TrainedPolicy, load_policy
from maaip.rl.rewards import HeadingTargets, heading_in_local_frame, heading_reward, root_yaw
from maaip.sim.env import EnvConfig, FightEnv
from maaip.sim.scene import POLICY_HZ


class ReportError(MaaipError):
    """A run that cannot be evaluated as asked."""


#: RunResult.starts of episodes from the environment's random placements.
RANDOM_STARTS = "random placements"
#: Random placements' pelvis-to-pelvis distance range (m) unless given another: training's.
DEFAULT_SEPARATION: tuple[float, float] = EnvConfig().separation
#: Closer than this, the fighters' default poses can touch at the start (training refuses it too).
MIN_SEPARATION = MIN_START_SEPARATION
#: What a fall does to a damage or heading episode: "end" it (as in training), or "restart" the
#: scene from a fresh start and go on to the episode's full length.
ON_FALL = ("end", "restart")


@dataclass
class RunResult:
    """One run's evaluation; lists hold one value per fighter."""

    run: str
    control: str
    episodes: int
    length: int
    received: list[float]
    received_std: list[float]
    dealt: list[float]
    dealt_std: list[float]
    #: the part of ``dealt`` that each fighter's hands applied (punches, not body contact)
    dealt_by_hands: list[float]
    #: falls of each fighter over all episodes (at most one per episode where a fall ends it)
    falls: list[int]
    #: episodes in which each fighter received any damage
    episodes_hit: list[int]
    #: horizontal pelvis distance (m) between the fighters, per episode its mean over the
    #: steps and its minimum (closest approach), both then averaged over the episodes
    distance_m: float
    closest_m: float
    #: per episode and fighter, (episodes, 2): the sums behind the means
    received_per_episode: list[list[float]]
    dealt_per_episode: list[list[float]]
    #: (episodes,): each episode's length in steps, until its end (the first fall, or ``length``;
    #: always ``length`` where falls restart the scene)
    steps_per_episode: list[float]
    #: where the episodes started: "random placements" or the interaction dataset's path
    starts: str = RANDOM_STARTS
    #: what a fall did: "end" the episode or "restart" the scene (one of ON_FALL)
    on_fall: str = "end"
    heading_return: list[float] | None = None
    heading_return_std: list[float] | None = None
    iteration: int = 0
    #: the settings that shaped the run's reward (:meth:`maaip.rl.config.TrainConfig.reward_recipe`):
    #: runs of one control and one recipe are training samples of one reward
    recipe: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {**{k: v for k, v in asdict(self).items() if v is not None}, "bout_steps": self.bout_steps}

    @property
    def bout_steps(self) -> float:
        """The episodes' mean length in steps: the sums are per episode, so a run that falls
        sooner has less time to be hit."""
        return float(np.mean(self.steps_per_episode))

    @property
    def episode_rule(self) -> str:
        """How the episodes ended, in words for table titles."""
        if self.on_fall == "restart":
            return f"a fall restarts the scene, every episode lasts {self.length} steps"
        return "an episode ends at the first fall"

    @property
    def hands_share(self) -> list[float]:
        """Per fighter, the share of the damage dealt that its hands dealt (0 where it dealt none)."""
        return [h / d if d > 0 else 0.0 for h, d in zip(self.dealt_by_hands, self.dealt)]

    @property
    def made_contact(self) -> bool:
        """Whether any fighter received any damage in any episode."""
        return any(self.episodes_hit)


@dataclass(frozen=True)
class Starts:
    """Where evaluation episodes start: paired fighter states qpos (K, 2, 35), qvel (K, 2, 34),
    each episode at one of them drawn with the evaluation seed; ``source`` names them."""

    qpos: np.ndarray
    qvel: np.ndarray
    source: str

    @classmethod
    def from_interaction(cls, path: str | Path) -> Starts:
        """The paired states of every transition of interaction dataset ``path`` (duo.h5)."""
        from maaip.data.datasets import read_interaction

        ds = read_interaction(path)
        if ds.n_transitions == 0:
            raise ReportError(f"{path}: the interaction dataset holds no states to start from")
        return cls(ds.qpos, ds.qvel, str(path))


def parse_separation(text: str) -> tuple[float, float]:
    """``"LO,HI"`` (metres) as checked by :func:`check_separation`."""
    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise ReportError(f"--separation takes two distances in metres, LO,HI (e.g. 0.9,1.6), got {text!r}") from None
    return check_separation((low, high))


def check_separation(separation: tuple[float, float]) -> tuple[float, float]:
    """The range itself, if random placements can be drawn from it (MIN_SEPARATION <= LO <= HI)."""
    low, high = separation
    if not (np.isfinite(low) and np.isfinite(high) and MIN_SEPARATION <= low <= high):
        raise ReportError(f"separation (--separation LO,HI: metres between the fighters' pelvises at the start) "
                          f"needs {MIN_SEPARATION:g} <= LO <= HI, got {low:g},{high:g}")
    return low, high


def random_starts_label(separation: tuple[float, float] | None) -> str:
    """RunResult.starts of random placements: the range is named where it is not training's."""
    if separation is None or tuple(separation) == DEFAULT_SEPARATION:
        return RANDOM_STARTS
    return f"{RANDOM_STARTS} {separation[0]:g}-{separation[1]:g} m apart"


def evaluation_env(episodes: int, length: int, seed: int, starts: Starts | None = None,
                   separation: tuple[float, float] | None = None) -> FightEnv:
    """One scene per episode, reset to the seeded starts (random placements ``separation`` apart,
    training's range unless given, or ``starts``; not both)."""
    _check_starts(starts, separation)
    if starts is None:
        config = EnvConfig(max_steps=length, reference_probability=0.0,
                           separation=DEFAULT_SEPARATION if separation is None else tuple(separation))
        return FightEnv(episodes, seed=seed, config=config)
    env = FightEnv(episodes, seed=seed, config=EnvConfig(max_steps=length, reference_probability=1.0))
    env.set_reference_states(starts.qpos, starts.qvel)
    env.reset()
    return env


def _check_starts(starts: Starts | None, separation: tuple[float, float] | None) -> None:
    if separation is None:
        return
    if starts is not None:
        raise ReportError(f"--separation sets random placements; the episodes start from {starts.source} instead")
    check_separation(separation)


def _load(run: str | Path) -> TrainedPolicy:
    if not Path(run).exists():
        raise ReportError(f"{run}: no such run folder")
    return load_policy(run)


def _episodes(policy: TrainedPolicy, episodes: int, length: int, seed: int, heading: bool,
              starts: Starts | None, on_fall: str, separation: tuple[float, float] | None = None
              ) -> dict[str, np.ndarray]:
    """Run one episode per scene; sums per scene and fighter until its end (its first fall,
    or ``length`` steps where falls restart it)."""
    env = evaluation_env(episodes, length, seed, starts, separation)
    n, f = env.n_envs, env.n_fighters
    targets = None
    if heading:
        resample = policy.config.reward.heading_resample_steps
        targets = HeadingTargets(n, f, resample, np.random.default_rng(seed + 1))
    live = np.ones(n, dtype=bool)
    sums = {k: np.zeros((n, f)) for k in ("received", "dealt", "dealt_by_hands", "heading")}
    steps = np.zeros(n)
    falls = np.zeros((n, f), dtype=np.int64)
    distance = np.zeros(n)
    closest = np.full(n, np.inf)
    for _ in range(length):
        states = env.body_states()  # the state acted on, as in maaip.eval.rollout
        (apart,) = fighter_distances(states.pos[:, :, 0]).T  # the one pair's, per scene
        distance += live * apart
        closest = np.where(live, np.minimum(closest, apart), closest)
        heading_input = None
        if policy.heading and targets is not None:
            yaw = root_yaw(states.quat[:, :, 0])
            heading_input = heading_in_local_frame(targets.directions, yaw)
        actions = policy.act(env.obs, deterministic=True, heading=heading_input)
        result = env.step(actions)
        weight = live[:, None]
        sums["received"] += weight * result.damage.received
        sums["dealt"] += weight * result.damage.dealt
        sums["dealt_by_hands"] += weight * result.damage.dealt_by_hands
        if targets is not None:
            r = heading_reward(targets.directions, result.root_linvel, policy.config.reward.heading_speed,
                               policy.config.reward.heading_error_scale)
            sums["heading"] += weight * r
            targets.step(result.done)
        steps += live
        falls += result.fallen & live[:, None]
        if on_fall == "end":  # else the environment has restarted the scene, and it goes on
            live &= ~result.done
        if not live.any():
            break
    sums["steps"] = steps
    sums["falls"] = falls
    sums["distance"] = distance / np.maximum(steps, 1)
    sums["closest"] = closest
    return sums


def evaluate_runs(runs: list[str | Path], episodes: int = 32, length: int = 1200, seed: int = 0,
                  heading: bool = False, starts: Starts | None = None, on_fall: str = "end",
                  separation: tuple[float, float] | None = None) -> list[RunResult]:
    """Evaluate each run on the same seeded starts (random placements, ``separation`` apart if
    given, or ``starts``); ``heading`` also scores the heading task; ``on_fall`` (one of
    ON_FALL) says whether a fall ends the episode or restarts the scene (a restart draws its
    new start as the first was drawn)."""
    if episodes < 1 or length < 1:
        raise ReportError(f"episodes and length must be at least 1, got {episodes} episodes of {length} steps")
    if on_fall not in ON_FALL:
        raise ReportError(f"on_fall (--on-fall: what a fall does to an episode) must be one of "
                          f"{', '.join(ON_FALL)}, got {on_fall!r}")
    _check_starts(starts, separation)  # before any run is loaded
    first_of: dict[Path, int] = {}
    for k, run in enumerate(runs):  # twice would be a row and a comparison with itself, at twice the time
        first = first_of.setdefault(Path(run).resolve(), k)
        if first != k:
            raise ReportError(f"{run}: given twice (as {runs[first]} too); give each run once")
    policies = [_load(run) for run in runs]  # every run checked before minutes of evaluation
    for run, policy in zip(runs, policies):
        if policy.heading and not heading:
            raise ReportError(f"{run}: trained on the heading task: evaluate it with `maaip report heading`")
    results = []
    for run, policy in zip(runs, policies):
        sums = _episodes(policy, episodes, length, seed, heading, starts, on_fall, separation)
        received, dealt = sums["received"], sums["dealt"]
        result = RunResult(
            run=str(run), control=policy.config.reward.control, episodes=episodes, length=length,
            received=received.mean(0).tolist(), received_std=received.std(0).tolist(),
            dealt=dealt.mean(0).tolist(), dealt_std=dealt.std(0).tolist(),
            dealt_by_hands=sums["dealt_by_hands"].mean(0).tolist(),
            falls=sums["falls"].sum(0).astype(int).tolist(), iteration=policy.iteration,
            recipe=policy.config.reward_recipe(),
            episodes_hit=(received > 0.0).sum(0).astype(int).tolist(),
            distance_m=float(sums["distance"].mean()), closest_m=float(sums["closest"].mean()),
            received_per_episode=received.tolist(), dealt_per_episode=dealt.tolist(),
            steps_per_episode=sums["steps"].tolist(),
            starts=random_starts_label(separation) if starts is None else starts.source, on_fall=on_fall,
        )
        if heading:
            normalised = sums["heading"] / np.maximum(sums["steps"], 1)[:, None]
            result.heading_return = normalised.mean(0).tolist()
            result.heading_return_std = normalised.std(0).tolist()
        results.append(result)
    return results


def paired_bootstrap_below(a: np.ndarray, b: np.ndarray, resamples: int = 2000, seed: int = 0,
                           a_steps: np.ndarray | None = None, b_steps: np.ndarray | None = None) -> float:
    """Share of bootstrap resamples in which mean(a) < mean(b), for per-episode sums on shared starts.

    ``a`` and ``b`` (E,) come from the same E seeded starts, so episodes are resampled as pairs:
    indices i_1..i_E drawn with replacement, then the means of a[i] and b[i] compared. A value
    near 1 says a's mean is below b's beyond what the choice of starts explains; ties (e.g. both
    all zero) count as not below.

    With ``a_steps`` and ``b_steps`` (E,), the episodes' lengths, the rates are compared instead:
    sum_i a[i] / sum_i a_steps[i] against the same for b (damage per step on its feet), so a run
    is not credited for falling sooner and leaving less time to be hit.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
        raise ReportError(f"need two equal-length per-episode series, got shapes {a.shape} and {b.shape}")
    idx = np.random.default_rng(seed).integers(0, len(a), size=(resamples, len(a)))
    if (a_steps is None) != (b_steps is None):
        raise ReportError("rates need both series' episode lengths")
    if a_steps is None:
        return float((a[idx].mean(1) < b[idx].mean(1)).mean())
    a_steps, b_steps = np.asarray(a_steps, dtype=float), np.asarray(b_steps, dtype=float)
    if a_steps.shape != a.shape or b_steps.shape != a.shape or min(a_steps.min(), b_steps.min()) <= 0:
        raise ReportError(f"need positive episode lengths of shape {a.shape}")
    return float((a[idx].sum(1) / a_steps[idx].sum(1) < b[idx].sum(1) / b_steps[idx].sum(1)).mean())


def went_the_papers_way(measure: str, value: float, baseline: float) -> bool:
    """Damage received ("received", damage-min) below the imitation-only baseline, or damage
    dealt ("dealt", damage-max) above it."""
    return value < baseline if measure == "received" else value > baseline


@dataclass(frozen=True)
class Comparison:
    """One fighter of a damage-min or damage-max run against the imitation-only run evaluated on
    the same starts, as the paper reads its Table 1: damage-min's damage received should be below
    imitation's, damage-max's damage dealt above it."""

    run: str
    control: str
    fighter: int
    #: "received" (damage-min) or "dealt" (damage-max)
    measure: str
    #: the mean per episode, or N per minute on their feet where ``per_minute``
    value: float
    baseline: float
    baseline_run: str
    #: paired-bootstrap share of resamples in which the paper's direction holds
    p: float
    #: damage-min only: the P that a run never hit would have (against an imitation run hit in
    #: few episodes, no damage-min run can be below it beyond chance)
    ceiling: float | None = None
    per_minute: bool = False

    @property
    def held(self) -> bool:
        """Whether the means went the paper's way."""
        return went_the_papers_way(self.measure, self.value, self.baseline)

    def describe(self) -> str:
        """E.g. ``fighter 0: damage-min received 131.5 < imitation 256.8``."""
        sign = "<" if self.measure == "received" else ">"
        unit = " N/min" if self.per_minute else ""
        return (f"fighter {self.fighter}: {self.control} {self.measure} {self.value:.1f} {sign} "
                f"imitation {self.baseline:.1f}{unit}")

    def to_dict(self) -> dict[str, Any]:
        return {**{k: v for k, v in asdict(self).items() if v is not None}, "held": self.held}


def compare_to_imitation(results: list[RunResult], per_minute: bool = False) -> list[Comparison]:
    """Each damage-min and damage-max run among ``results`` against each imitation-only one
    (``control`` "none"), per fighter, ordered by fighter, then as the runs are given, then by
    baseline; empty without an imitation-only run. The results must come from one
    :func:`evaluate_runs` call (the same starts), since episodes are paired.

    P is :func:`paired_bootstrap_below` on the per-episode sums; ``per_minute`` compares the
    damage per minute on their feet instead (sum over episodes / their summed lengths), which
    does not credit a run for falling sooner; it is not the paper's measure.
    """
    bases = [r for r in results if r.control == "none"]
    controls = [r for r in results if r.control in CONTROL_MEASURES]

    def steps(r: RunResult) -> np.ndarray | None:
        return np.asarray(r.steps_per_episode, dtype=float) if per_minute else None

    def shown(r: RunResult, measure: str, fighter: int) -> float:
        if not per_minute:
            return float(getattr(r, measure)[fighter])
        return float(_per_episode(r, measure)[:, fighter].sum() / np.sum(r.steps_per_episode) * POLICY_HZ * 60)

    out = []
    for fighter in range(2):
        for r in controls:
            measure = CONTROL_MEASURES[r.control]
            for base in bases:
                _check_paired([r, base])
                if measure == "received":  # below the baseline
                    a, b = r, base
                else:  # above it: the baseline below the run
                    a, b = base, r
                p = paired_bootstrap_below(_per_episode(a, measure)[:, fighter], _per_episode(b, measure)[:, fighter],
                                           a_steps=steps(a), b_steps=steps(b))
                ceiling = None
                if measure == "received":
                    ceiling = paired_bootstrap_below(np.zeros(len(base.steps_per_episode)),
                                                     _per_episode(base, measure)[:, fighter], a_steps=steps(r),
                                                     b_steps=steps(base))
                out.append(Comparison(r.run, r.control, fighter, measure, shown(r, measure, fighter),
                                      shown(base, measure, fighter), base.run, p, ceiling, per_minute))
    return out


#: What each control reward should change, read as the paper reads its Table 1.
CONTROL_MEASURES = {"damage-min": "received", "damage-max": "dealt"}


def _per_episode(r: RunResult, measure: str) -> np.ndarray:
    return np.asarray(getattr(r, f"{measure}_per_episode"), dtype=float)


def _check_paired(results: list[RunResult]) -> None:
    first = results[0]
    for r in results[1:]:
        if len(r.steps_per_episode) != len(first.steps_per_episode):
            raise ReportError(f"{r.run} and {first.run} were evaluated on different episodes")


def pooled_bootstrap_below(a_runs: list[np.ndarray], b_runs: list[np.ndarray], resamples: int = 2000,
                           seed: int = 0) -> float:
    """Share of bootstrap resamples in which group a's pooled mean is below group b's, for
    per-episode sums (E,) of several training samples (runs) per group on shared starts.

    Each resample draws the episode indices i_1..i_E once (shared by every run, so the starts
    stay paired), and then, within each group separately, as many runs as it has, with
    replacement; a group's pooled mean is the mean over its drawn runs of their means over the
    drawn episodes. So P near 1 says a is below b beyond both the choice of starts and which
    training samples were drawn. With two or three runs per group the run level can only
    reshuffle the samples there are: it shows a spread between them, not the whole of it.
    """
    a = np.asarray(a_runs, dtype=float)
    b = np.asarray(b_runs, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or 0 in a.shape or 0 in b.shape:
        raise ReportError(f"need (runs, episodes) series on the same episodes, got shapes {a.shape} and {b.shape}")
    rng = np.random.default_rng(seed)
    episodes = rng.integers(0, a.shape[1], size=(resamples, a.shape[1]))
    a_pick = rng.integers(0, len(a), size=(resamples, len(a)))
    b_pick = rng.integers(0, len(b), size=(resamples, len(b)))
    rows = np.arange(resamples)[:, None]

    def pooled(x: np.ndarray, pick: np.ndarray) -> np.ndarray:
        run_means = x[:, episodes].mean(-1).T  # (resamples, runs): each run's mean over the drawn episodes
        return run_means[rows, pick].mean(1)

    return float((pooled(a, a_pick) < pooled(b, b_pick)).mean())


@dataclass(frozen=True)
class PooledComparison:
    """One fighter of all the runs trained with one control reward (one recipe of it) against
    all the imitation-only ones (of one recipe), as groups of training samples
    (:func:`pooled_bootstrap_below`)."""

    control: str
    fighter: int
    measure: str
    #: the mean over the group's runs of their per-episode means
    value: float
    baseline: float
    runs: list[str]
    baseline_runs: list[str]
    p: float
    #: the two groups' recipes (:meth:`maaip.rl.config.TrainConfig.reward_recipe`)
    recipe: dict[str, float] = field(default_factory=dict)
    baseline_recipe: dict[str, float] = field(default_factory=dict)
    #: the recipe settings that set each group apart from the other groups of its control in
    #: the report, e.g. ``"damage_scale 0.05"``; empty where the report holds one recipe of it
    distinction: str = ""
    baseline_distinction: str = ""

    @property
    def held(self) -> bool:
        return went_the_papers_way(self.measure, self.value, self.baseline)

    def describe(self) -> str:
        """E.g. ``fighter 0: damage-min received 131.5 < imitation 256.8 (3 runs vs 2)``, with
        each side's distinction in brackets where the report holds several recipes of it."""
        sign = "<" if self.measure == "received" else ">"
        runs = f"{len(self.runs)} run{'s' if len(self.runs) > 1 else ''}"
        group = self.control + (f" [{self.distinction}]" if self.distinction else "")
        base = "imitation" + (f" [{self.baseline_distinction}]" if self.baseline_distinction else "")
        return (f"fighter {self.fighter}: {group} {self.measure} {self.value:.1f} {sign} {base} "
                f"{self.baseline:.1f} ({runs} vs {len(self.baseline_runs)})")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "held": self.held}


def recipe_groups(results: list[RunResult]) -> list[tuple[list[RunResult], str]]:
    """The runs of one control reward (all of ``results`` share it) grouped by recipe, in order
    of first appearance, each with its distinction: the settings whose values differ between the
    groups (``"damage_scale 0.05, keep_away_weight 0.5"``; a setting a recipe lacks reads "-"),
    empty where there is one group."""
    groups: dict[tuple, list[RunResult]] = {}
    for r in results:
        groups.setdefault(tuple(sorted(r.recipe.items())), []).append(r)
    recipes = [dict(key) for key in groups]
    keys = sorted({k for recipe in recipes for k in recipe})
    differing = [k for k in keys if len({recipe.get(k) for recipe in recipes}) > 1]
    return [(group, ", ".join(f"{k} {recipe[k]:g}" if k in recipe else f"{k} -" for k in differing))
            for group, recipe in zip(groups.values(), recipes)]


def compare_pooled(results: list[RunResult]) -> list[PooledComparison]:
    """Per control reward, recipe and fighter, its runs pooled against the imitation-only runs
    of each recipe pooled, where one of the two groups holds several training samples (else the
    pair is one of :func:`compare_to_imitation`'s); ordered by fighter, control, then recipe.
    Runs of one control trained under different recipes (e.g. two damage scales) are different
    rewards, not samples of one, and are never pooled together. The results must come from one
    :func:`evaluate_runs` call (the same starts)."""
    bases = recipe_groups([r for r in results if r.control == "none"])
    out = []
    for fighter in range(2):
        for control, measure in CONTROL_MEASURES.items():
            for group, distinction in recipe_groups([r for r in results if r.control == control]):
                for base, base_distinction in bases:
                    if len(base) + len(group) < 3:
                        continue
                    _check_paired(base + group)
                    series = [[_per_episode(r, measure)[:, fighter] for r in g] for g in (group, base)]
                    low, high = series if measure == "received" else series[::-1]
                    means = [float(np.mean([s.mean() for s in g])) for g in series]
                    out.append(PooledComparison(
                        control, fighter, measure, means[0], means[1], [r.run for r in group],
                        [r.run for r in base], pooled_bootstrap_below(low, high), group[0].recipe,
                        base[0].recipe, distinction, base_distinction))
    return out


def report_document(results: list[RunResult], comparisons: Sequence[Comparison] = (),
                    pooled: Sequence[PooledComparison] = ()) -> dict[str, Any]:
    """What ``report damage|heading --json`` prints and ``damage.json`` / ``heading.json`` hold:
    ``{"runs": [...], "comparisons": [...], "pooled": [...]}`` (the last two where there are any)."""
    document: dict[str, Any] = {"runs": [r.to_dict() for r in results]}
    if comparisons:
        document["comparisons"] = [c.to_dict() for c in comparisons]
    if pooled:
        document["pooled"] = [c.to_dict() for c in pooled]
    return document


def run_labels(results: list[RunResult]) -> list[str]:
    """Each run's shortest trailing part of its path that no other run shares (``a/run``,
    ``b/run``), for tables and charts: the folder's name alone read "run" twice."""
    parts = [Path(r.run).parts or (r.run,) for r in results]
    labels = []
    for mine in parts:
        for k in range(1, len(mine) + 1):
            label = "/".join(mine[-k:])
            if sum("/".join(other[-k:]) == label for other in parts) == 1 or k == len(mine):
                break
        labels.append(label)
    return labels


def write_damage_report(results: list[RunResult], out_dir: Path | str,
                        document: dict[str, Any] | None = None) -> TableFiles:
    """damage.{csv,md,json,png} and damage_episodes.csv; the JSON is ``document`` (default:
    :func:`report_document` of the results)."""
    rows = [{"run": r.run, "control": r.control, "received": r.received, "received_std": r.received_std,
             "dealt": r.dealt, "dealt_std": r.dealt_std, "dealt_by_hands": r.dealt_by_hands,
             "falls": list(r.falls), "episodes_hit": list(r.episodes_hit), "distance_m": r.distance_m,
             "closest_m": r.closest_m, "bout_steps": r.bout_steps} for r in results]
    r0 = results[0]
    files = write_table(rows, out_dir, "damage", f"Mean damage received (N), {r0.episodes} episodes x {r0.length} "
                        f"steps from {r0.starts} ({r0.episode_rule})", chart="received", error="received_std",
                        label="run", ylabel="damage received (N)",
                        document=report_document(results) if document is None else document)
    episodes = Path(out_dir) / "damage_episodes.csv"
    with atomic_path(episodes) as tmp:
        tmp.write_text(damage_episodes_csv(results))
    return replace(files, extra=(episodes,))


def damage_episodes_csv(results: list[RunResult]) -> str:
    """The per-episode sums behind the damage table, one row per run and episode (the episodes
    are the same starts for every run, so rows with the same ``episode`` pair up): for readers
    who want their own statistics of these heavy-tailed sums."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["run", "control", "episode", "steps", "received_f0", "received_f1", "dealt_f0", "dealt_f1"])
    for r in results:
        for k, (steps, received, dealt) in enumerate(zip(r.steps_per_episode, r.received_per_episode,
                                                         r.dealt_per_episode)):
            writer.writerow([r.run, r.control, k, int(steps), *(f"{v:.6g}" for v in (*received, *dealt))])
    return out.getvalue()


def write_heading_report(results: list[RunResult], out_dir: Path | str,
                         document: dict[str, Any] | None = None) -> TableFiles:
    """heading.{csv,md,json,png}; the JSON is ``document`` (default: :func:`report_document`)."""
    rows = [{"run": r.run, "control": r.control, "heading_return": r.heading_return or [],
             "heading_return_std": r.heading_return_std or [], "falls": list(r.falls),
             "distance_m": r.distance_m, "closest_m": r.closest_m, "bout_steps": r.bout_steps} for r in results]
    r0 = results[0]
    return write_table(rows, out_dir, "heading", f"Average normalised heading return, {r0.episodes} episodes x "
                       f"{r0.length} steps from {r0.starts} ({r0.episode_rule})", chart="heading_return",
                       error="heading_return_std", label="run", ylabel="normalised return",
                       document=report_document(results) if document is None else document)


def policy_actor(policy: TrainedPolicy) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> actions`` with deterministic means; heading-task policies are asked to keep
    heading straight on (target = their own facing direction), a neutral choice for videos
    and imitation scores."""

    def act(obs: np.ndarray) -> np.ndarray:
        heading = None
        if policy.heading:
            heading = np.zeros((*obs.shape[:-1], 2), dtype=np.float32)
            heading[..., 0] = 1.0
        return policy.act(obs, deterministic=True, heading=heading)

    return act


def rollout_run(run: str | Path, n_envs: int, steps: int, seed: int = 0):
    """A recorded bout of a trained run's policy (:class:`maaip.eval.rollout.RolloutRecord`)."""
    from maaip.eval.rollout import collect_rollout

    policy = _load(run)
    env = evaluation_env(n_envs, max(steps, 1), seed)
    return collect_rollout(policy_actor(policy), n_envs, steps, seed=seed, env=env)
