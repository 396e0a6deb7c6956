"""Synthetic fighter captures with ground truth (``maaip synth``).

A scripted sparring exchange (and a shadow-boxing take) we author ourselves
(:mod:`~maaip.data.synth.choreography`) is turned into humanoid motion
(:mod:`~maaip.data.synth.motion`), markers of the Qualisys animation set are placed on it by
MuJoCo forward kinematics (:mod:`~maaip.data.synth.markers`), corrupted like an optical
capture of two boxers touching (:mod:`~maaip.data.synth.corruption`) and written as a QTM-like
C3D with the truth beside it (:mod:`~maaip.data.synth.take`).
"""

from maaip.data.synth.corruption import REASONS, CorruptionConfig
from maaip.data.synth.take import (
    SynthError,
    SynthTake,
    Truth,
    clean_markers,
    make_shadow,
    make_spar,
    read_truth,
    synthesize,
    write_take,
)

__all__ = [
    "REASONS",
    "CorruptionConfig",
    "SynthError",
    "SynthTake",
    "Truth",
    "clean_markers",
    "make_shadow",
    "make_spar",
    "read_truth",
    "synthesize",
    "write_take",
]
