"""The scripted exchanges: who stands where, who throws what, who blocks or slips.

A :class:`Script` holds, for each fighter, the stance centre (T, 2) and heading (T,) at every
frame, a list of posture keyframes (see :mod:`maaip.data.synth.poses`) and the punches it
throws. Keyframe times lie on the frame grid. Everything is drawn from one seeded generator,
so a (seconds, seed) pair always gives the same script.

Sparring (:func:`spar_script`), following the paper's protocol ("the opponents started far
away from each other"): the fighters stand 3.2-4 m apart, approach in guard to ~1.5 m, then
alternate beats: circling (the pair turns about its midpoint), exchanges (the attacker steps
in to ~1 m and throws a 1-3 punch combination of jabs, crosses and hooks at head or body; the
defender blocks, slips or takes it; sometimes counters), and pauses. Shadow boxing
(:func:`shadow_script`): one fighter moving about the floor and punching at a virtual opponent
0.95 m ahead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from maaip.data.synth import poses as P

RATE = 200.0
#: Foot placements in the heading frame (x forward, y left) and their yaw (orthodox stance).
LEAD_FOOT = (0.20, 0.11, np.radians(-12.0))
REAR_FOOT = (-0.22, -0.13, np.radians(-45.0))
#: Punch timing (s): extension per kind, hold at full extension, retraction.
EXTEND_S = {"jab": 0.12, "cross": 0.14, "hook": 0.16}
HOLD_S = 0.03
RETRACT_S = 0.17
PUNCH_CADENCE_S = 0.36
COMBOS: tuple[list[str], ...] = (["jab"], ["jab", "cross"], ["jab", "jab", "cross"], ["jab", "cross", "hook"],
                                 ["cross", "hook"], ["hook"], ["cross"])


@dataclass
class Punch:
    """One punch: thrown by ``actor`` at ``target`` ("head"/"body") of ``opponent`` (None in shadow)."""

    actor: int
    kind: str
    t_start: float
    t_peak: float
    t_end: float
    target: str
    opponent: int | None
    reaction: str = "none"  # of the opponent: "block", "slip", "none"
    aim_time: float = 0.0  # when the attacker reads where the target is (before a slip moves it)
    key_index: int = -1  # index of the peak keyframe in the attacker's keys
    landed: bool = False  # filled after the motion is built

    def to_dict(self) -> dict:
        return {"actor": self.actor, "kind": self.kind, "t_start": round(self.t_start, 4),
                "t_peak": round(self.t_peak, 4), "t_end": round(self.t_end, 4), "target": self.target,
                "reaction": self.reaction, "landed": bool(self.landed)}


@dataclass
class FighterScript:
    guard: np.ndarray
    keys: list[tuple[float, np.ndarray]] = field(default_factory=list)
    busy: list[tuple[float, float]] = field(default_factory=list)  # action intervals

    def add(self, t: float, post: np.ndarray) -> int:
        self.keys.append((t, np.array(post)))
        return len(self.keys) - 1


@dataclass
class Script:
    name: str
    rate: float
    n_frames: int
    center: np.ndarray  # (F, T, 2)
    heading: np.ndarray  # (F, T)
    fighters: list[FighterScript]
    punches: list[Punch]
    bounce: np.ndarray  # (F, T) m, vertical bob of the root
    events: list[dict] = field(default_factory=list)

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.rate


def _snap(t: float, rate: float = RATE) -> float:
    return round(t * rate) / rate


def _style(rng: np.random.Generator) -> np.ndarray:
    """Small per-fighter posture differences (degrees-scale hinge and cm-scale root)."""
    style = np.zeros(P.POSTURE_SIZE)
    style[:6] = np.radians(rng.normal(0.0, 2.0, 6))
    style[P.HEIGHT] = rng.uniform(-0.015, 0.01)
    return style


def _guard_for(rng: np.random.Generator) -> np.ndarray:
    lead = (0.24 + rng.uniform(-0.03, 0.03), 0.05 + rng.uniform(-0.02, 0.02), -0.10 + rng.uniform(-0.03, 0.03))
    rear = (0.15 + rng.uniform(-0.02, 0.02), -0.07 + rng.uniform(-0.02, 0.01), -0.12 + rng.uniform(-0.03, 0.03))
    return P.guard(_style(rng), lead, rear)


def _add_punch(script_punches: list[Punch], fs: FighterScript, actor: int, kind: str, t0: float,
               target: str, opponent: int | None) -> Punch:
    t_start = _snap(t0)
    t_peak = _snap(t_start + EXTEND_S[kind])
    t_end = _snap(t_peak + HOLD_S + RETRACT_S)
    peak = P.punch_start(fs.guard, kind)
    fs.add(t_start, fs.guard)
    idx = fs.add(t_peak, peak)
    fs.add(_snap(t_peak + HOLD_S), peak)
    fs.add(t_end, fs.guard)
    fs.busy.append((t_start, t_end))
    punch = Punch(actor, kind, t_start, t_peak, t_end, target, opponent, aim_time=t_peak, key_index=idx)
    script_punches.append(punch)
    return punch


def _add_reaction(fs: FighterScript, punch: Punch, reaction: str) -> None:
    tp = punch.t_peak
    punch.reaction = reaction
    if reaction == "block":
        pose = P.block()
        pose[:6] = fs.guard[:6] + (pose[:6] - P.torso_base()[:6])
        for t, post in ((tp - 0.15, fs.guard), (tp - 0.05, pose), (tp + 0.06, pose), (tp + 0.16, fs.guard)):
            fs.add(_snap(t), post)
    elif reaction == "slip":
        side = "right" if punch.kind in ("jab", "hook") else "left"  # slip outside the punching arm
        pose = P.slip(fs.guard, side)
        for t, post in ((tp - 0.16, fs.guard), (tp - 0.03, pose), (tp + 0.04, pose), (tp + 0.16, fs.guard)):
            fs.add(_snap(t), post)
        punch.aim_time = _snap(tp - 0.14)  # aimed where the head was before the slip
    else:
        pose = P.hit_reaction(fs.guard) if punch.target == "head" else fs.guard
        for t, post in ((tp, fs.guard), (tp + 0.07, pose), (tp + 0.16, fs.guard)):
            fs.add(_snap(t), post)
    fs.busy.append((_snap(tp - 0.16), _snap(tp + 0.16)))


def _fill_idle(fs: FighterScript, duration: float, rng: np.random.Generator) -> None:
    """Guard keyframes with small variations wherever the fighter is not acting."""
    t = 0.0
    while t < duration:
        free = all(not (a - 0.1 <= t <= b + 0.1) for a, b in fs.busy)
        if free:
            post = fs.guard.copy()
            post[6:14] += np.radians(rng.normal(0.0, 2.5, 8))
            post[:3] += np.radians(rng.normal(0.0, 1.5, 3))
            post[P.FWD] += rng.normal(0.0, 0.01)
            fs.add(_snap(t), P.posture(post))
        t += rng.uniform(0.35, 0.7)
    if all(not (a - 0.1 <= duration <= b + 0.1) for a, b in fs.busy):
        fs.add(_snap(duration), fs.guard)


def _curve(keys: list[tuple[float, ...]], times: np.ndarray) -> np.ndarray:
    """Monotone (no overshoot) C1 interpolation through (t, values...) keys, held at the ends."""
    keys = sorted(keys, key=lambda k: k[0])
    t = np.array([k[0] for k in keys])
    v = np.array([k[1:] for k in keys], dtype=np.float64)
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    t, v = t[keep], v[keep]
    if len(t) == 1:
        return np.repeat(v, len(times), axis=0)
    return PchipInterpolator(t, v, axis=0, extrapolate=False)(np.clip(times, t[0], t[-1]))


def _bounce(rng: np.random.Generator, times: np.ndarray, start: float) -> np.ndarray:
    """Boxer's bob: ~1 cm at ~1.8 Hz, faded in after ``start``."""
    freq = rng.uniform(1.6, 2.0)
    phase = rng.uniform(0, 2 * np.pi)
    fade = np.clip((times - start) / 0.5, 0.0, 1.0)
    return 0.008 * fade * np.sin(2 * np.pi * freq * times + phase)


def spar_script(seconds: float = 20.0, seed: int = 0, rate: float = RATE) -> Script:
    """A two-fighter sparring exchange of ``seconds`` (at least 6 s)."""
    if seconds < 6.0:
        raise ValueError(f"a sparring take needs at least 6 s, got {seconds}")
    rng = np.random.default_rng(seed)
    n_frames = int(round(seconds * rate)) + 1
    duration = (n_frames - 1) / rate
    times = np.arange(n_frames) / rate
    fighters = [FighterScript(_guard_for(rng)), FighterScript(_guard_for(rng))]
    punches: list[Punch] = []
    events: list[dict] = []

    d0 = rng.uniform(3.2, 4.0)
    theta = rng.uniform(-np.pi, np.pi)
    mid = np.zeros(2)
    layout: list[tuple[float, float, float, float, float]] = [(0.0, d0, theta, *mid)]
    t = _snap(rng.uniform(0.3, 0.6))
    layout.append((t, d0, theta, *mid))
    approach = (d0 - 1.55) / rng.uniform(0.7, 0.9)
    t = _snap(t + approach)
    d = 1.55
    layout.append((t, d, theta, *mid))
    events.append({"t": 0.0, "action": "approach", "distance": round(d0, 3), "until": t})
    fighting_from = t

    while t < duration - 1.6:
        beat = rng.choice(["circle", "exchange", "pause"], p=[0.3, 0.55, 0.15])
        combo = COMBOS[rng.integers(len(COMBOS))]
        # Step in, punches (and room for a counter), step out: an exchange that would not end
        # before the take does becomes a pause.
        if beat == "exchange" and t + 1.2 + PUNCH_CADENCE_S * (len(combo) + 1) > duration - 0.3:
            beat = "pause"
        if beat == "circle":
            dur = rng.uniform(1.0, 1.6)
            theta += rng.choice([-1, 1]) * rng.uniform(0.35, 0.7)
            d = float(np.clip(d + rng.uniform(-0.1, 0.1), 1.35, 1.7))
            mid = np.clip(mid + rng.uniform(-0.25, 0.25, 2), -1.0, 1.0)
            t_end = _snap(t + dur)
            layout.append((t_end, d, theta, *mid))
            events.append({"t": t, "action": "circle", "until": t_end})
            t = t_end
            continue
        if beat == "pause":
            t_end = _snap(t + rng.uniform(0.5, 1.0))
            d = float(np.clip(d + rng.uniform(-0.08, 0.08), 1.35, 1.7))
            layout.append((t_end, d, theta, *mid))
            events.append({"t": t, "action": "pause", "until": t_end})
            t = t_end
            continue
        attacker = int(rng.integers(2))
        defender = 1 - attacker
        d_hit = rng.uniform(0.86, 0.94)
        # Only the attacker steps in (and back out): the midpoint moves toward the defender.
        axis = np.array([np.cos(theta), np.sin(theta)]) * (1.0 if attacker == 0 else -1.0)
        mid_hit = mid + 0.5 * (d - d_hit) * axis
        t_in = _snap(t + 0.4)
        layout.append((t_in, d_hit, theta, *mid_hit))
        tp = t + 0.4
        for kind in combo:
            target = "head" if kind == "hook" or rng.random() < 0.75 else "body"
            punch = _add_punch(punches, fighters[attacker], attacker, kind, tp, target, defender)
            reaction = rng.choice(["block", "slip", "none"], p=[0.35, 0.25, 0.4]) if target == "head" else \
                rng.choice(["block", "none"], p=[0.3, 0.7])
            _add_reaction(fighters[defender], punch, str(reaction))
            tp = punch.t_end + 0.02
        if rng.random() < 0.35:  # counter
            kind = str(rng.choice(["cross", "hook"]))
            punch = _add_punch(punches, fighters[defender], defender, kind, tp + 0.17, "head", attacker)
            reaction = rng.choice(["block", "slip", "none"], p=[0.5, 0.3, 0.2])
            _add_reaction(fighters[attacker], punch, str(reaction))
            tp = punch.t_end + 0.02
        t_hold = _snap(max(tp, t_in + 0.05))
        layout.append((t_hold, d_hit, theta, *mid_hit))
        d = rng.uniform(1.4, 1.6)
        mid = mid_hit - 0.5 * (d - d_hit) * axis
        t = _snap(t_hold + 0.5)
        layout.append((t, d, theta, *mid))
        events.append({"t": round(t_in - 0.3, 4), "action": "exchange", "attacker": attacker, "combo": combo,
                       "until": t})
    layout.append((duration, d, theta, *mid))

    lay = _curve(layout, times)  # (T, 4): distance, angle, midpoint
    axis = np.stack([np.cos(lay[:, 1]), np.sin(lay[:, 1])], axis=1)
    center = np.stack([lay[:, 2:] - 0.5 * lay[:, :1] * axis, lay[:, 2:] + 0.5 * lay[:, :1] * axis])
    heading = np.stack([lay[:, 1], lay[:, 1] + np.pi])
    for fs in fighters:
        _fill_idle(fs, duration, rng)
    bounce = np.stack([_bounce(rng, times, fighting_from) for _ in fighters])
    return Script("spar", rate, n_frames, center, heading, fighters, punches, bounce, events)


def shadow_script(seconds: float = 10.0, seed: int = 0, rate: float = RATE) -> Script:
    """One fighter shadow boxing for ``seconds`` (at least 4 s)."""
    if seconds < 4.0:
        raise ValueError(f"a shadow-boxing take needs at least 4 s, got {seconds}")
    rng = np.random.default_rng(seed + 7919)
    n_frames = int(round(seconds * rate)) + 1
    duration = (n_frames - 1) / rate
    times = np.arange(n_frames) / rate
    fs = FighterScript(_guard_for(rng))
    punches: list[Punch] = []
    events: list[dict] = []
    pos = np.zeros(2)
    psi = rng.uniform(-np.pi, np.pi)
    path = [(0.0, *pos, psi)]
    t = _snap(rng.uniform(0.3, 0.6))
    path.append((t, *pos, psi))
    while t < duration - 1.4:
        beat = rng.choice(["move", "combo", "defend"], p=[0.3, 0.5, 0.2])
        if beat == "move":
            dur = rng.uniform(0.8, 1.4)
            step = rng.uniform(-0.4, 0.4, 2)
            pos = np.clip(pos + step, -1.2, 1.2)
            psi += rng.uniform(-0.6, 0.6)
            t_end = _snap(t + dur)
            path.append((t_end, *pos, psi))
            events.append({"t": t, "action": "footwork", "until": t_end})
            t = t_end
            continue
        if beat == "defend":
            for _ in range(int(rng.integers(1, 3))):
                ghost = Punch(-1, "jab", t, _snap(t + 0.2), _snap(t + 0.36), "head", None)
                reaction = str(rng.choice(["block", "slip"]))
                _add_reaction(fs, ghost, reaction)
                events.append({"t": t, "action": reaction, "until": ghost.t_end})
                t = _snap(t + 0.4)
            path.append((t, *pos, psi))
            continue
        combo = [["jab"], ["jab", "cross"], ["jab", "jab", "cross"], ["jab", "cross", "hook"], ["cross", "hook"]][
            rng.integers(5)]
        if t + PUNCH_CADENCE_S * len(combo) + 0.3 > duration - 0.3:
            break
        tp = t + 0.05
        for kind in combo:
            punch = _add_punch(punches, fs, 0, kind, tp, "head" if rng.random() < 0.8 else "body", None)
            tp = punch.t_end + 0.02
        events.append({"t": t, "action": "combo", "combo": combo, "until": tp})
        t = _snap(tp + 0.1)
        path.append((t, *pos, psi))
    path.append((duration, *pos, psi))
    lay = _curve(path, times)
    _fill_idle(fs, duration, rng)
    bounce = _bounce(rng, times, 0.5)[None]
    return Script("shadow", rate, n_frames, lay[None, :, :2], lay[None, :, 2], [fs], punches, bounce, events)
