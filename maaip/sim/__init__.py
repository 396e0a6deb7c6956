"""The simulation: the humanoid, two-fighter scenes, the batched environment, observations.

The only package (with rendering) that imports MuJoCo; importing it routes MuJoCo's warnings
to logging (see :mod:`maaip.sim.mujoco_messages`).
"""

from maaip.sim.mujoco_messages import route_mujoco_warnings

route_mujoco_warnings()
