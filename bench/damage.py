"""The paper's damage experiment (its Table 1) at ``cpu``-preset scale.

From the bundled sample (``raw_mocap/`` -> ``maaip ingest`` -> ``maaip retarget --also-single``;
a fresh, longer synthetic sample with ``--synth-seconds S``: the 15 s bundled one holds only
450 interaction transitions and a handful of landed punches; or datasets given with
``--single`` / ``--interaction``) it trains one imitation-only run for
``--iterations`` N, then three continuations of its last checkpoint for ``--extra`` M
iterations each (:func:`maaip.rl.launch.build_continuation`: the same networks, normalisers,
discriminators, optimisers, scene states and random streams): imitation only, damage-min and
damage-max, the control reward ramping in over ``--control-ramp`` iterations from iteration N.
The three are evaluated with :func:`maaip.eval.reports.evaluate_runs` on the same seeded starts
(``--episodes`` x ``--length``, deterministic means) and the damage table is printed and written
(``damage.csv/.md/.json/.png`` in ``--out``).

The figure (last line) is whether the paper's direction holds: per fighter, damage received
by the damage-min run below the imitation run's, and damage dealt by the damage-max run above
it (4 comparisons), and how many of them hold beyond the choice of starts: a paired bootstrap
over the shared episodes (:func:`maaip.eval.reports.paired_bootstrap_below`) puts P >= 0.95 on
them. The per-episode sums are heavy-tailed (most episodes without contact, a few clinches with
thousands of newtons), so the default is 256 episodes rather than the paper's 32: at 32, single
episodes decided the comparisons. Before the figure, the same four comparisons per minute on
their feet (the sums over the summed episode lengths, bootstrapped alike): an episode ends at
the first fall, so a run that falls less has more time to be hit. They are a reading aid, not
the paper's measure, and the figure does not use them.
Damage-min's lines also print the P that a run never hit would have had: against an imitation
run hit in few of the episodes, no damage-min can be below it beyond chance.

Damage-min takes the paper's weights (w_M 0.1, w_I 0.4, w_C 0.5) unless
``--damage-min-weights M,I,C`` sets them: ``0.2,0.8,0.5`` keeps the imitation run's weights
and adds the control reward on top, instead of halving imitation for a reward that is near 1
whenever nothing touches the fighter. The damage-max continuation takes the paper's reward
unless ``--approach-weight A`` gives a share A of it to closing in on the opponent
(``maaip.rl.rewards``; not in the paper: at this scale the paper's reward alone did not make
the fighters step in), and damage-min's unless ``--keep-away-weight B`` gives a share B of it
to keeping the opponent beyond ``--keep-away-reach R`` m (default 1.0; not in the paper either: the
paper's reward is 1 whenever nothing touches the fighter, so it says nothing until a blow lands),
paid only while the fighter's pelvis is at least ``--keep-away-min-height H`` m up (default 0:
always; leaning or falling back gains distance too). ``--retreat-weight C`` gives a share C of
damage-min's reward to backing off (at 0.5 m/s) while the opponent is within 1 m, the approach
term's mirror (not in the paper). ``--damage-min-penalty`` pays damage-min's reward minus 1 (0 while
untouched; not in the paper). ``--damage-min-scale W`` sets damage-min's
w in exp(-w |f|) (default: the config's 0.005, under which a fighter leaning on the other with
15 N for a whole episode keeps 0.93 of the reward, yet piles up ~18,000 N of damage). The table's ``hands``
column is the share of the damage dealt that the hands dealt (punches, not body contact).

``--course K`` keeps every K-th iteration's snapshot of the continuations and, before the
final table, prints the comparisons at each of them (and writes ``course.json``): whether the
direction holds over the continuations' course, or only at their last checkpoint.

``--reference-starts`` starts the evaluation episodes from the paired states of the
interaction dataset the runs trained on (mid-bout, as recorded) rather than from random
placements 1-3 m apart and randomly turned, from which imitation-only fighters rarely touch:
damage-min can only be below an imitation baseline that gets hit.

``--separation LO,HI`` draws the random placements LO-HI m apart (pelvis to pelvis) instead of
training's 1-3 m, e.g. ``0.9,1.6``, the range the recorded sparring keeps for 90 % of its frames:
still random positions and headings, as the paper's, but within reach of each other.

``--on-fall restart`` evaluates episodes that all last ``--length`` steps: a fall restarts the
scene from a fresh start (as in training) instead of ending the episode. The paper's "episodes of
length 1200 each" may mean either; the per-minute lines are then the per-episode ones, and are
not printed.

``--interaction-statistics demonstrations`` switches all three continuations' interaction
discriminators to the interaction data's own input statistics at their first iteration
(``[disc] interaction_statistics``; the twin included, so the three still differ only in their
rewards): under them the opponent's distance counts in the data's spread, and continued
imitation runs kept the data's range where the mixture's drifted apart.

``--train-separation LO,HI`` trains the continuations (all alike) with their random starts LO-HI m
apart instead of the checkpoint's (training's default 1-3 m; ``[run] start_separation``), e.g.
``0.9,1.6`` to learn the rewards where ``--separation 0.9,1.6`` evaluates them: from 1-3 m the
fighters are seldom within reach, where damage-min's shaping terms speak.

``--episode-steps S`` trains the continuations on episodes of up to S steps (the checkpoint's
limit otherwise: the ``cpu`` preset's 300, where the evaluation runs 1200). ``--from-continuations
DIR`` trains no new continuations of an imitation run: it goes on with the three that an earlier
bench run left in DIR, each with its own reward, for ``--extra`` iterations into ``--work``
(e.g. with ``--episode-steps 1200``), and evaluates those (the reward options are refused there:
the rewards are the source runs').

``--continuation-seed S`` draws the continuations' random streams afresh from S
(:meth:`maaip.rl.trainer.Trainer.reseed`; all three alike, so they still differ only in their
rewards): another training sample of the same comparison from the same imitation checkpoint.

``--samples K`` trains K training samples of the three continuations, sample k's streams drawn
from the continuation seed (or 0) + k (sample 0: as without ``--samples``; sample k's runs in
``WORK/sample<k>``): two samples of one recipe differ more than the starts do, so one sample's
figure says little about the reward. Each sample's four comparisons are printed, and the figure
pools the samples (:func:`maaip.eval.reports.compare_pooled`: each reward's K runs against the K
imitation-only runs, a bootstrap over the runs and the episodes); the per-minute lines and
``--course`` are for one sample. ``--evaluate-only`` finds the samples in ``--work``.

``--imitation-run DIR`` skips the shared run and continues an existing imitation-only run (its
datasets as its checkpoint names them, unless given); ``--evaluate-only --work DIR`` trains
nothing and evaluates the continuations of an earlier run again (e.g. with more episodes or
another seed). Training runs one process at a time; smoke size:
``--iterations 2 --extra 2 --episodes 2 --length 20``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from maaip.data.takes import atomic_path
from maaip.errors import MaaipError
from maaip.eval.reports import (ON_FALL, Comparison, PooledComparison, ReportError, RunResult, Starts,
                                 compare_pooled, compare_to_imitation, evaluate_runs, parse_separation,
                                 random_starts_label, write_damage_report)
from maaip.rl.checkpoint import checkpoint_dir, snapshot_iteration
from maaip.rl.config import cpu_preset, load_toml
from maaip.rl.demos import load_demonstrations
from maaip.rl.launch import build_continuation, continuation_config
from maaip.rl.trainer import Trainer, resolve_resume

CONTROLS = ("none", "damage-min", "damage-max")
ROOT = Path(__file__).resolve().parent.parent


def prepare_datasets(work: Path, raw: Path) -> tuple[Path, Path]:
    """ingest + retarget the raw sample into ``work`` with the CLI; returns (ds.h5, duo.h5)."""
    takes, single, duo = work / "takes.h5", work / "ds.h5", work / "duo.h5"
    for args in (["ingest", str(raw), "-o", str(takes)],
                 ["retarget", str(takes), "--single", str(single), "--interaction", str(duo), "--also-single"]):
        subprocess.run([sys.executable, "-m", "maaip", *args], check=True, stdout=subprocess.DEVNULL)
    return single, duo


def progress_printer(label: str, every: int):
    def show(m: dict) -> None:
        it = int(m["iteration"])
        if it % every == 0:
            c = m.get("reward_control")
            print(f"  [{label}] it {it:4d}  {m['time_total']:.2f} s/it  r_M {m['reward_motion']:.3f}  "
                  f"r_I {m['reward_interaction']:.3f}  r_C {'-' if c is None else f'{c:.3f}'}  "
                  f"w_C {m['w_control']:.2f}  len {m['episode_length'] or float('nan'):.0f}  "
                  f"recv {m['damage_received']:.2f}  dealt {m['damage_dealt']:.2f}", flush=True)
    return show


def print_table(results: list[RunResult], labels: list[str] | None = None) -> None:
    r0 = results[0]
    labels = labels or [r.control for r in results]
    print(f"\nMean cumulative damage (N) per episode, {r0.episodes} seeded episodes x up to {r0.length} steps "
          f"from {r0.starts} (mean ± std; {r0.episode_rule})")
    width = max(12, *(len(label) + 2 for label in labels))
    header = f"{'control':<{width}}" + "".join(f"{h:>20}" for h in ("f0 received", "f1 received", "f0 dealt", "f1 dealt")) \
        + f"{'hands f0/f1':>13}{'hit f0/f1':>12}{'falls f0/f1':>14}{'apart m':>12}{'steps':>7}"
    print(header)
    for r, label in zip(results, labels):
        cells = [f"{m:.1f} ± {s:.1f}" for m, s in zip(r.received + r.dealt, r.received_std + r.dealt_std)]
        hit, hands = r.episodes_hit, r.hands_share
        print(f"{label:<{width}}" + "".join(f"{c:>20}" for c in cells) + f"{hands[0]:>8.2f}/{hands[1]:<4.2f}"
              f"{hit[0]:>7}/{hit[1]:<4}{r.falls[0]:>9}/{r.falls[1]:<4}{r.distance_m:>6.2f}/{r.closest_m:.2f}"
              f"{r.bout_steps:>7.0f}")
    print("(hands: share of the damage dealt that the hands dealt; hit: episodes in which the fighter "
          "received any damage; falls: how often the fighter fell; apart: the fighters' distance, per episode "
          "its mean/its minimum, averaged; steps: the episodes' mean length, shorter where a fall ended one)")


def training_starts(run: Path) -> Starts:
    """The paired states of the interaction dataset that ``run``'s checkpoint names (one dataset)."""
    sources = resolve_resume(run)[1].get("sources") or {}
    interaction = sources.get("interaction") or []
    if len(interaction) != 1:
        raise SystemExit(f"{run}: --reference-starts needs a run trained on one interaction dataset, "
                         f"its checkpoint names {len(interaction)}")
    return Starts.from_interaction(interaction[0])


def direction(results: list[RunResult], per_minute: bool = False) -> list[Comparison]:
    """The paper's four comparisons (:func:`maaip.eval.reports.compare_to_imitation`: damage-min
    received < imitation received, damage-max dealt > imitation dealt, fighter 0's two, then
    fighter 1's), each with its paired-bootstrap P over the shared episodes; ``per_minute``
    compares the damage per minute on their feet instead (not the paper's measure)."""
    by = {r.control: r for r in results}
    return compare_to_imitation([by["none"], by["damage-min"], by["damage-max"]], per_minute=per_minute)


def print_checks(checks: list[Comparison] | list[PooledComparison]) -> None:
    for c in checks:
        ceiling = "" if getattr(c, "ceiling", None) is None else f"; a run never hit: {c.ceiling:.3f}"
        print(f"  {'yes' if c.held else 'NO '}  {c.describe()}  (bootstrap P {c.p:.3f}{ceiling})")


def course_snapshots(runs: list[Path], every: int) -> list[list[Path]]:
    """Per iteration that all three continuations kept a snapshot of (multiples of ``every``
    before their final iteration, whose policy the final table evaluates), the three files."""
    final = min(load_toml(run / "config.toml").run.iterations for run in runs)
    snapshots = [{snapshot_iteration(p): p for p in checkpoint_dir(run).glob("iter_*.pt")} for run in runs]
    kept = [{it: p for it, p in s.items() if it % every == 0 and it < final} for s in snapshots]
    common = sorted(set.intersection(*(set(k) for k in kept)))
    return [[k[it] for k in kept] for it in common]


def evaluate_course(runs: list[Path], every: int, episodes: int, length: int, seed: int, out: Path,
                    starts: Starts | None = None, on_fall: str = "end",
                    separation: tuple[float, float] | None = None) -> None:
    """The four comparisons at each kept snapshot of the continuations' course."""
    rows = []
    start = load_toml(runs[0] / "config.toml").schedule.control_start  # where the continuations began
    for snapshots in course_snapshots(runs, every):
        results = evaluate_runs(snapshots, episodes=episodes, length=length, seed=seed, starts=starts,
                                on_fall=on_fall, separation=separation)
        checks = direction(results)
        by = {r.control: r for r in results}
        rows.append({"iteration": results[0].iteration, "continued": results[0].iteration - start,
                     "held": sum(c.held for c in checks), "sure": sum(c.p >= 0.95 for c in checks),
                     "P": [round(c.p, 3) for c in checks],
                     "received": {c: by[c].received for c in ("none", "damage-min")},
                     "dealt": {c: by[c].dealt for c in ("none", "damage-max")}})
    if not rows:
        print(f"course: no snapshots at multiples of {every} iterations before the last checkpoint")
        return
    print(f"\ncourse (snapshots every {every} iterations, the same starts): P of damage-min received < imitation "
          "and damage-max dealt > imitation, per fighter")
    print(f"{'iteration':>16}  {'min recv f0/f1':>15}  {'none recv':>15}  {'max dealt':>15}  {'none dealt':>15}"
          f"  {'P f0 min/max':>13}  {'P f1 min/max':>13}  held  sure")

    def pair(v: list[float]) -> str:
        return f"{v[0]:.1f}/{v[1]:.1f}"

    for r in rows:
        p = r["P"]
        print(f"{r['iteration']:>8} (+{r['continued']:>4})  {pair(r['received']['damage-min']):>15}  "
              f"{pair(r['received']['none']):>15}  "
              f"{pair(r['dealt']['damage-max']):>15}  {pair(r['dealt']['none']):>15}  {p[0]:>6.3f}/{p[1]:<6.3f}"
              f"  {p[2]:>6.3f}/{p[3]:<6.3f}  {r['held']:>3}/4  {r['sure']:>2}/4")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "course.json") as tmp:
        tmp.write_text(json.dumps({"every": every, "episodes": episodes, "length": length, "seed": seed,
                                   "on_fall": on_fall,
                                   "starts": random_starts_label(separation) if starts is None else starts.source,
                                   "course": rows}, indent=1))


def sample_folder(work: Path, sample: int) -> Path:
    """Where training sample ``sample``'s three continuations lie: sample 0's in ``work`` itself
    (as with one sample), sample k's in ``work/sample<k>``."""
    return work if sample == 0 else work / f"sample{sample}"


def sample_seeds(first: int | None, samples: int) -> list[int | None]:
    """The random streams of each training sample: sample 0's from ``--continuation-seed``
    (None: the checkpoint's own), sample k's from that seed (or 0) + k."""
    return [first] + [(first or 0) + k for k in range(1, samples)]


def saved_samples(work: Path) -> list[list[Path]]:
    """The continuations an earlier bench run left in ``work``, per training sample (sample 0's
    folders whether or not they are there, so that a missing one is named)."""
    samples = [[work / f"cont-{c}" for c in CONTROLS]]
    while sample_folder(work, len(samples)).is_dir():
        samples.append([sample_folder(work, len(samples)) / f"cont-{c}" for c in CONTROLS])
    return samples


def train_continuations(work: Path, timings: dict[str, float], seeds: list[int | None],
                        build: Callable[[str, Path, int | None], Trainer]) -> list[list[Path]]:
    """Per training sample k (one per seed in ``seeds``), train ``build(control, folder /
    "cont-<control>", seeds[k])`` for each control in turn (one process at a time; ``folder``:
    :func:`sample_folder`); their wall times go into ``timings``. Returns the runs per sample."""
    samples = []
    for k, seed in enumerate(seeds):
        runs = []
        for control in CONTROLS:
            t = time.perf_counter()
            run = sample_folder(work, k) / f"cont-{control}"
            build(control, run, seed).train()
            timings[control if len(seeds) == 1 else f"{control} s{k}"] = time.perf_counter() - t
            runs.append(run)
        samples.append(runs)
    return samples


def evaluate_and_report(samples: list[list[Path]], args: argparse.Namespace, work: Path,
                        timings: dict[str, float]) -> None:
    """Evaluate the continuations (per training sample the three) on shared starts (``args``'
    episodes, length, seed, starts, separation and fall rule), write the table to ``args.out``
    (default ``work/reports``), print it and the figure (after the course at every
    ``args.course``-th iteration's snapshot, when it is > 0; one sample only). With several
    samples, each sample's comparisons are printed and the figure pools them
    (:func:`maaip.eval.reports.compare_pooled`)."""
    episodes, length, seed, course, on_fall = args.episodes, args.length, args.seed, args.course, args.on_fall
    out = args.out or work / "reports"
    runs = [run for sample in samples for run in sample]
    starts = training_starts(runs[0]) if args.reference_starts else None
    if course:
        t = time.perf_counter()
        evaluate_course(runs, course, episodes, length, seed, out, starts, on_fall, args.separation)
        timings["course"] = time.perf_counter() - t
    t = time.perf_counter()
    results = evaluate_runs(runs, episodes=episodes, length=length, seed=seed, starts=starts, on_fall=on_fall,
                            separation=args.separation)
    timings["evaluation"] = time.perf_counter() - t
    print("wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()))
    files = write_damage_report(results, out)
    several = len(samples) > 1
    per_sample = [results[k:k + len(CONTROLS)] for k in range(0, len(results), len(CONTROLS))]
    print_table(results, [f"{r.control} s{k}" for k, sample in enumerate(per_sample) for r in sample]
                if several else None)
    print("wrote " + ", ".join(str(p) for p in files.paths()))
    if on_fall == "end" and not several:  # where falls restart, every episode is as long, and rates say nothing more
        rates = direction(results, per_minute=True)
        print("per minute on their feet (not the paper's measure; the sums are per episode, and a run that falls "
              "sooner has less time to be hit):")
        print_checks(rates)
        print(f"  {sum(c.held for c in rates)}/4 hold, {sum(c.p >= 0.95 for c in rates)}/4 with P >= 0.95")
    for k, sample in enumerate(per_sample):
        print(f"per episode (the paper's measure; {results[0].episode_rule})" +
              (f", training sample {k} ({sample_folder(work, k)}):" if several else ":"))
        checks = direction(sample)
        print_checks(checks)
    if several:
        checks = compare_pooled(results)
        print(f"pooled over the {len(samples)} training samples (each reward's runs against the imitation-only "
              "runs; P: bootstrap over the runs and the episodes):")
        print_checks(checks)
    held = sum(c.held for c in checks)
    sure = sum(c.p >= 0.95 for c in checks)
    print(f"paper's direction (damage-min < imitation < damage-max){' pooled' if several else ''}: {held}/4 "
          f"comparisons hold, {sure}/4 with bootstrap P >= 0.95 "
          f"({'holds for both fighters' if sure == 4 else 'does not hold'})")


def weights(text: str) -> tuple[float, float, float]:
    """``--damage-min-weights``: three non-negative numbers, comma-separated."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(v >= 0 for v in values):  # also refuses nan
        raise argparse.ArgumentTypeError(f"expected three non-negative weights M,I,C, got {text!r}")
    return values


def separation(text: str) -> tuple[float, float]:
    """``--separation``: LO,HI metres, as ``maaip report damage --separation`` takes them."""
    try:
        return parse_separation(text)
    except ReportError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work", type=Path, default=None, help="folder for datasets and runs (default: a temp folder)")
    parser.add_argument("--raw", type=Path, default=ROOT / "raw_mocap", help="raw captures to ingest")
    parser.add_argument("--synth-seconds", type=float, default=None,
                        help="ingest a fresh synthetic sample of this many seconds of sparring (and a third as much "
                             "shadow boxing, seed --synth-seed) instead of --raw")
    parser.add_argument("--synth-seed", type=int, default=1)
    parser.add_argument("--single", type=Path, default=None, help="single-actor dataset (skips ingest/retarget)")
    parser.add_argument("--interaction", type=Path, default=None, help="interaction dataset (with --single)")
    parser.add_argument("--imitation-run", type=Path, default=None,
                        help="continue this trained imitation-only run instead of training one")
    parser.add_argument("--iterations", type=int, default=120, help="N: iterations of the shared imitation run")
    parser.add_argument("--extra", type=int, default=60, help="M: iterations of each continuation")
    parser.add_argument("--control-ramp", type=int, default=None,
                        help="iterations over which the control reward ramps in (default: min(preset's, M/2))")
    parser.add_argument("--envs", type=int, default=None, help="override the preset's environment count")
    parser.add_argument("--approach-weight", type=float, default=0.0,
                        help="share of the damage-max reward that pays for closing in (0: the paper's reward)")
    parser.add_argument("--keep-away-weight", type=float, default=0.0,
                        help="share of the damage-min reward that pays for keeping the opponent out of reach "
                             "(0: the paper's reward)")
    parser.add_argument("--retreat-weight", type=float, default=0.0, metavar="C",
                        help="damage-min: share C of a retreat term (back off at 0.5 m/s within 1 m of the "
                             "opponent; not in the paper)")
    parser.add_argument("--damage-min-penalty", action="store_true",
                        help="damage-min: pay its reward minus 1, 0 while untouched (not in the paper; the "
                             "paper's form is 1 on almost every step, a bonus for staying up)")
    parser.add_argument("--keep-away-reach", type=float, default=None, metavar="R",
                        help="with --keep-away-weight: the distance (m, pelvis to pelvis) from which keeping away "
                             "pays in full (default: the config's 1.0)")
    parser.add_argument("--keep-away-min-height", type=float, default=None, metavar="H",
                        help="with --keep-away-weight: keeping away pays only while the fighter's pelvis is at least "
                             "H m up (default: the config's 0, always)")
    parser.add_argument("--damage-min-scale", type=float, default=None, metavar="W",
                        help="damage-min's w in exp(-w |f|), f in N (default: the config's 0.005)")
    parser.add_argument("--damage-min-weights", type=weights, default=None, metavar="M,I,C",
                        help="damage-min's reward weights w_M,w_I,w_C (default: the paper's 0.1,0.4,0.5, which halve "
                             "the imitation weights of the imitation run's 0.2,0.8)")
    parser.add_argument("--interaction-statistics", choices=("mixture", "demonstrations"), default=None,
                        help="the interaction discriminators' input statistics in all three continuations, "
                             "switched at their first iteration (default: the imitation run's)")
    parser.add_argument("--episode-steps", type=int, default=None, metavar="S",
                        help="the continuations' training episodes last up to S steps (default: the checkpoint's)")
    parser.add_argument("--train-separation", type=separation, default=None, metavar="LO,HI",
                        help="the continuations' random training starts LO-HI m apart (default: the checkpoint's)")
    parser.add_argument("--from-continuations", type=Path, default=None, metavar="DIR",
                        help="go on with the three continuations in DIR (each with its own reward) instead of "
                             "continuing an imitation run")
    parser.add_argument("--continuation-seed", type=int, default=None, metavar="S",
                        help="the continuations draw fresh random streams from S (another training sample from "
                             "the same checkpoint; default: they continue the checkpoint's own streams)")
    parser.add_argument("--samples", type=int, default=1, metavar="K",
                        help="train K training samples of the three continuations (sample k's streams from the "
                             "continuation seed, or 0, + k) and pool them in the figure")
    parser.add_argument("--episodes", type=int, default=256,
                        help="seeded evaluation episodes per run (the paper: 32; see above for why more)")
    parser.add_argument("--length", type=int, default=1200)
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (the same starts for every run)")
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: WORK/reports)")
    parser.add_argument("--print-every", type=int, default=10)
    parser.add_argument("--course", type=int, default=0, metavar="K",
                        help="keep every K-th iteration's snapshot of the continuations (a multiple of the "
                             "checkpoint interval) and evaluate the comparisons at each")
    parser.add_argument("--reference-starts", action="store_true",
                        help="start the evaluation episodes from the interaction dataset's paired states (mid-bout, "
                             "as recorded) instead of random placements 1-3 m apart")
    parser.add_argument("--separation", type=separation, default=None, metavar="LO,HI",
                        help="random placements LO-HI m apart, pelvis to pelvis (default 1,3, as in training)")
    parser.add_argument("--on-fall", choices=ON_FALL, default="end",
                        help="what a fall does to an evaluation episode: end it (as in training), or restart the "
                             "scene so that every episode lasts --length steps")
    parser.add_argument("--evaluate-only", action="store_true",
                        help="train nothing: evaluate the continuations an earlier run left in --work")
    args = parser.parse_args()
    if (args.single is None) != (args.interaction is None):
        parser.error("--single and --interaction go together")
    if args.keep_away_weight == 0.0 and (args.keep_away_reach is not None or args.keep_away_min_height is not None):
        parser.error("--keep-away-reach and --keep-away-min-height shape the keep-away term: give --keep-away-weight")
    if args.separation is not None and args.reference_starts:
        parser.error("--separation sets random placements; --reference-starts starts from the data instead")
    interval = cpu_preset().run.checkpoint_every  # an --imitation-run's own is checked below
    if args.course < 0 or (args.imitation_run is None and args.course % interval):
        parser.error(f"--course must be a multiple of the checkpoint interval ({interval}), got {args.course}")
    if args.samples < 1:
        parser.error(f"--samples must be >= 1, got {args.samples}")
    if args.samples > 1 and args.course:
        parser.error("--course follows one training sample: drop it or --samples")
    if args.samples > 1 and (args.evaluate_only or args.from_continuations is not None):
        parser.error("--evaluate-only and --from-continuations take the samples an earlier run left: drop --samples")
    if args.evaluate_only:
        if args.work is None:
            parser.error("--evaluate-only needs --work, the folder of an earlier bench run")
        samples = saved_samples(args.work)
        missing = [str(r) for runs in samples for r in runs if not r.is_dir()]
        if missing:
            parser.error(f"--evaluate-only: no continuation in {', '.join(missing)}")
        if len(samples) > 1 and args.course:
            parser.error(f"--course follows one training sample; {args.work} holds {len(samples)}")
        evaluate_and_report(samples, args, args.work, {})
        return
    if args.from_continuations is not None:
        if args.work is None:
            parser.error("--from-continuations needs --work, a new folder for the continued runs")
        reward_flags = {"--approach-weight": args.approach_weight != 0.0,
                        "--keep-away-weight": args.keep_away_weight != 0.0,
                        "--keep-away-reach": args.keep_away_reach is not None,
                        "--keep-away-min-height": args.keep_away_min_height is not None,
                        "--retreat-weight": args.retreat_weight != 0.0,
                        "--damage-min-penalty": args.damage_min_penalty,
                        "--damage-min-scale": args.damage_min_scale is not None,
                        "--damage-min-weights": args.damage_min_weights is not None,
                        "--control-ramp": args.control_ramp is not None,
                        "--interaction-statistics": args.interaction_statistics is not None,
                        "--imitation-run": args.imitation_run is not None}
        given = [flag for flag, set_ in reward_flags.items() if set_]
        if given:
            parser.error(f"--from-continuations keeps the rewards and statistics of the runs in "
                         f"{args.from_continuations}; drop {', '.join(given)}")
        timings: dict[str, float] = {}
        # Ramp 0: the control reward is already at full weight in the source.
        samples = train_continuations(args.work, timings, [args.continuation_seed], lambda control, run, seed: (
            build_continuation(args.from_continuations / f"cont-{control}", run, control, args.extra, control_ramp=0,
                               keep_every=args.course or None, episode_steps=args.episode_steps,
                               start_separation=args.train_separation, seed=seed,
                               progress=progress_printer(control, args.print_every))))
        evaluate_and_report(samples, args, args.work, timings)
        return

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if args.single is not None:
            demos = load_demonstrations(args.single, [args.interaction])
        elif args.imitation_run is not None:
            demos = None  # the datasets its checkpoint names
        else:
            raw = args.raw
            if args.synth_seconds is not None:
                raw = work / "raw"
                subprocess.run([sys.executable, "-m", "maaip", "synth", "-o", str(raw), "--seconds",
                                str(args.synth_seconds), "--shadow-seconds", str(max(4.0, args.synth_seconds / 3)),
                                "--seed", str(args.synth_seed), "--force"], check=True, stdout=subprocess.DEVNULL)
            single, duo = prepare_datasets(work, raw)
            print(f"datasets: {single}, {duo} ({time.perf_counter() - t0:.0f} s)")
            demos = load_demonstrations(single, [duo])

        config = cpu_preset()
        config.run.iterations = args.iterations
        if args.envs:
            config.run.n_envs = args.envs
        config = config.validate()
        ramp = args.control_ramp if args.control_ramp is not None else min(config.schedule.control_ramp,
                                                                           max(1, args.extra // 2))
        timings = {}
        if args.imitation_run is not None:
            imitation = args.imitation_run
            source = resolve_resume(imitation)[1]
            if source["config"]["reward"]["control"] != "none":
                parser.error(f"{imitation} was trained with control {source['config']['reward']['control']!r}, "
                             "not imitation only")
            print(f"continuing {imitation} (iteration {source['iteration']}): {3 * args.samples} continuations x {args.extra} "
                  f"(control ramp {ramp})", flush=True)
            interval = source["config"]["run"]["checkpoint_every"]
            del source
            if args.course % interval:
                parser.error(f"--course must be a multiple of {imitation}'s checkpoint interval ({interval}), "
                             f"got {args.course}")
        else:
            print(f"cpu preset, {config.run.n_envs} envs x horizon {config.run.horizon}; imitation run "
                  f"{args.iterations} iterations, then {3 * args.samples} continuations x {args.extra} (control ramp {ramp})", flush=True)
            t = time.perf_counter()
            imitation = work / "imitation"
            Trainer(config, demos, imitation, progress=progress_printer("imitation", args.print_every)).train()
            timings["imitation"] = time.perf_counter() - t
        options_of = {"none": None, "damage-max": {"approach_weight": args.approach_weight},
                      "damage-min": {"keep_away_weight": args.keep_away_weight}}
        print("damage-max: " + (f"with approach weight {args.approach_weight}" if args.approach_weight
                                else "the paper's reward"))
        print("damage-min: " + (f"with keep-away weight {args.keep_away_weight}" if args.keep_away_weight
                                else "the paper's reward"))
        if args.retreat_weight:
            options_of["damage-min"]["retreat_weight"] = args.retreat_weight
            print(f"damage-min: with retreat weight {args.retreat_weight}")
        if args.damage_min_penalty:
            options_of["damage-min"]["damage_min_penalty"] = True
            print("damage-min: in the penalty form (its reward minus 1)")
        for key in ("keep_away_reach", "keep_away_min_height"):
            value = getattr(args, key)
            if value is not None:
                options_of["damage-min"][key] = value
                print(f"damage-min: {key} {value}")
        if args.damage_min_scale is not None:
            options_of["damage-min"]["damage_scale"] = args.damage_min_scale
            print(f"damage-min: damage scale w {args.damage_min_scale}")
        if args.damage_min_weights is not None:
            w_motion, w_interaction, w_control = args.damage_min_weights
            options_of["damage-min"] |= {"w_motion_control": w_motion, "w_interaction_control": w_interaction,
                                         "w_control": w_control}
            print(f"damage-min: weights w_M {w_motion}, w_I {w_interaction}, w_C {w_control}")
        for control, options in options_of.items():  # refuse bad reward flags before any training
            try:
                continuation_config(config, args.iterations, control, args.extra, reward_options=options,
                                    start_separation=args.train_separation)
            except MaaipError as err:
                parser.error(str(err))
        seeds = sample_seeds(args.continuation_seed, args.samples)
        if args.samples > 1:
            print(f"{args.samples} training samples, random streams " + ", ".join(
                "the checkpoint's own" if seed is None else f"from seed {seed}" for seed in seeds))
        elif args.continuation_seed is not None:
            print(f"continuations: fresh random streams from seed {args.continuation_seed}")
        if args.interaction_statistics is not None:
            print(f"interaction discriminators: {args.interaction_statistics} statistics from the continuations' "
                  "first iteration")
        if args.train_separation is not None:
            print("continuations: random training starts {:g}-{:g} m apart".format(*args.train_separation))
        samples = train_continuations(work, timings, seeds, lambda control, run, seed: build_continuation(
            imitation, run, control, args.extra, control_ramp=ramp, reward_options=options_of.get(control),
            keep_every=args.course or None, interaction_statistics=args.interaction_statistics,
            episode_steps=args.episode_steps, start_separation=args.train_separation, demos=demos, seed=seed,
            progress=progress_printer(control, args.print_every)))
        evaluate_and_report(samples, args, work, timings)


if __name__ == "__main__":
    main()
