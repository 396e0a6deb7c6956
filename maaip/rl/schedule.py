"""Reward schedule (the paper's "Training"): the motion prior from the start, then the
interaction prior, then the control reward, each switched on with a linear ramp.

factor(it; start, ramp) = 0 for it < start, min(1, (it - start + 1) / ramp) after
(1 from ``start`` on when ramp = 0). The weights used at iteration ``it`` are
(w_M, w_I * f_I(it), w_C * f_C(it)) with the target weights of the configured task.
"""

from __future__ import annotations

from dataclasses import dataclass


def ramp_factor(iteration: int, start: int, ramp: int) -> float:
    if iteration < start:
        return 0.0
    if ramp <= 0:
        return 1.0
    return min(1.0, (iteration - start + 1) / ramp)


@dataclass(frozen=True)
class RewardSchedule:
    w_motion: float
    w_interaction: float
    w_control: float
    interaction_start: int
    interaction_ramp: int
    control_start: int
    control_ramp: int

    def weights(self, iteration: int) -> tuple[float, float, float]:
        """(w_M, w_I, w_C) in effect at ``iteration``."""
        return (
            self.w_motion,
            self.w_interaction * ramp_factor(iteration, self.interaction_start, self.interaction_ramp),
            self.w_control * ramp_factor(iteration, self.control_start, self.control_ramp),
        )
