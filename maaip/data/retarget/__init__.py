"""Retargeting: fit the simulation humanoid to each actor of a take (both fighters together).

Modules: :mod:`~maaip.data.retarget.solve` (batched Levenberg-Marquardt over all frames of a
clip), :mod:`~maaip.data.retarget.calibrate` (scale, floor, marker offsets),
:mod:`~maaip.data.retarget.bvh_map` (BVH joint maps), :mod:`~maaip.data.retarget.contact`
(two-actor interpenetration), :mod:`~maaip.data.retarget.pipeline` (takes -> clips).
"""

from maaip.data.retarget.pipeline import (
    ClipFit,
    RetargetError,
    RetargetSettings,
    TakeFit,
    retarget_take,
    retarget_takes,
)

__all__ = ["ClipFit", "RetargetError", "RetargetSettings", "TakeFit", "retarget_take", "retarget_takes"]
