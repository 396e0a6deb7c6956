"""Scene building: N fighters (copies of the humanoid) on a floor, in one MjModel.

Names are prefixed per fighter (``f0/pelvis``, ``f1/right_hand`` …). Contacts between
fighters are on; MuJoCo's parent filter keeps neighbouring bodies of one fighter from
colliding. The builder also adds the sensors the environment reads, and records where
each value lies in ``sensordata`` so that observation, damage and fall checks are plain
numpy gathers over a batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from maaip.sim.humanoid import (
    BODY_NAMES,
    DAMAGE_BODIES,
    FOOT_BODIES,
    N_ACTUATED,
    N_BODIES,
    QPOS_SIZE,
    QVEL_SIZE,
    STRIKING_BODIES,
    humanoid_path,
)

PHYSICS_HZ = 120
POLICY_HZ = 30
SUBSTEPS = PHYSICS_HZ // POLICY_HZ
#: Contact slots read per damage sensor (largest forces first).
DAMAGE_SLOTS = 4
FLOOR_NAME = "floor"
_FIGHTER_TINTS = ((0.25, 0.4, 0.8, 1.0), (0.8, 0.55, 0.2, 1.0), (0.3, 0.7, 0.35, 1.0), (0.6, 0.3, 0.7, 1.0))
NON_FOOT_BODIES: tuple[str, ...] = tuple(b for b in BODY_NAMES if b not in FOOT_BODIES)


def fighter_prefix(index: int) -> str:
    return f"f{index}/"


@dataclass(frozen=True)
class SensorLayout:
    """Indices into ``sensordata`` (one row per simulation).

    Attributes:
        body_pos: (F, 15, 3) world positions of body frames.
        body_quat: (F, 15, 4) world orientations (w, x, y, z).
        body_linvel: (F, 15, 3) world linear velocities of body frame origins.
        body_angvel: (F, 15, 3) world angular velocities.
        contact_normal: (F, F, 3, SLOTS) normal force of the contacts between fighter i's
            damage body k and any body of fighter j (zero where i == j or no contact).
        strike_normal: (F, F, 3, H, SLOTS) the same, from fighter j's striking body h only
            (STRIKING_BODIES: its hands); -1 where i == j.
        floor_found: (F, 13) number of contacts between each non-foot body and the floor.
    """

    body_pos: np.ndarray
    body_quat: np.ndarray
    body_linvel: np.ndarray
    body_angvel: np.ndarray
    contact_normal: np.ndarray
    floor_found: np.ndarray
    strike_normal: np.ndarray


@dataclass(frozen=True)
class Scene:
    """A compiled multi-fighter model and the index maps to read it."""

    model: mujoco.MjModel
    n_fighters: int
    qpos_index: np.ndarray  # (F, 35) into qpos
    qvel_index: np.ndarray  # (F, 34) into qvel
    ctrl_index: np.ndarray  # (F, 28) into ctrl
    body_ids: np.ndarray  # (F, 15) body ids in BODY_NAMES order
    sensors: SensorLayout
    floor_geom: int

    @property
    def substeps(self) -> int:
        return SUBSTEPS

    def default_qpos(self) -> np.ndarray:
        return self.model.qpos0.copy()


def _add_body_state_sensors(spec: mujoco.MjSpec, prefix: str) -> None:
    for body in BODY_NAMES:
        name = prefix + body
        for kind, tag in (
            (mujoco.mjtSensor.mjSENS_FRAMEPOS, "pos"),
            (mujoco.mjtSensor.mjSENS_FRAMEQUAT, "quat"),
            (mujoco.mjtSensor.mjSENS_FRAMELINVEL, "linvel"),
            (mujoco.mjtSensor.mjSENS_FRAMEANGVEL, "angvel"),
        ):
            spec.add_sensor(name=f"{name}:{tag}", type=kind, objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=name)


def _sensor_slice(model: mujoco.MjModel, name: str) -> np.ndarray:
    sensor = model.sensor(name)
    return np.arange(sensor.adr[0], sensor.adr[0] + sensor.dim[0])


def _body_state_layout(model: mujoco.MjModel, prefixes: list[str]) -> tuple[np.ndarray, ...]:
    out = []
    for tag in ("pos", "quat", "linvel", "angvel"):
        out.append(np.array([[_sensor_slice(model, f"{p}{b}:{tag}") for b in BODY_NAMES] for p in prefixes]))
    return tuple(out)


def body_state_model() -> tuple[mujoco.MjModel, tuple[np.ndarray, ...]]:
    """A single-fighter model with the same body-state sensors the scene has.

    Used to compute body states of retargeted motion with exactly the simulator's
    definitions (see :func:`maaip.sim.kinematics.body_states_from_motion`).
    """
    spec = mujoco.MjSpec.from_file(str(humanoid_path()))
    _add_body_state_sensors(spec, "")
    model = spec.compile()
    return model, _body_state_layout(model, [""])


def build_scene(n_fighters: int = 2, spacing: float = 1.5) -> Scene:
    """Compile ``n_fighters`` fighters on a floor.

    By default fighters stand on a circle of diameter ``spacing`` (two fighters: on the
    x axis, ``spacing`` apart), each facing the centre.
    """
    if n_fighters < 1:
        raise ValueError("a scene needs at least one fighter")
    spec = mujoco.MjSpec()
    spec.modelname = f"maaip_bout_{n_fighters}"
    # Physics options come from the asset, so the humanoid file stays their one source.
    asset = mujoco.MjSpec.from_file(str(humanoid_path()))
    spec.option.timestep = asset.option.timestep
    spec.option.integrator = asset.option.integrator
    if round(1.0 / asset.option.timestep) != PHYSICS_HZ:
        raise RuntimeError(f"humanoid.xml timestep {asset.option.timestep} is not 1/{PHYSICS_HZ} s")
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    world = spec.worldbody
    world.add_geom(
        name=FLOOR_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
        rgba=[0.55, 0.58, 0.6, 1], friction=[1.0, 0.05, 0.01],
    )
    world.add_light(pos=[0, 0, 6], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    # Visual only: a sky for rendered videos (no effect on physics).
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.62, 0.72, 0.82], rgb2=[0.1, 0.12, 0.16], width=256, height=256)

    prefixes = [fighter_prefix(i) for i in range(n_fighters)]
    for i, prefix in enumerate(prefixes):
        fighter = mujoco.MjSpec.from_file(str(humanoid_path()))
        tint = _FIGHTER_TINTS[i % len(_FIGHTER_TINTS)]
        for geom in fighter.geoms:
            if geom.classname.name != "glove":
                geom.rgba = list(tint)
        angle = np.pi + 2 * np.pi * i / n_fighters if n_fighters > 1 else 0.0
        radius = spacing / 2 if n_fighters > 1 else 0.0
        pos = [radius * np.cos(angle), radius * np.sin(angle), 0.0]
        yaw = angle + np.pi  # face the centre
        frame = world.add_frame(pos=pos, quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        spec.attach(fighter, prefix=prefix, frame=frame)

    for prefix in prefixes:
        _add_body_state_sensors(spec, prefix)
    # Damage: normal forces on i's head/torso/pelvis from anything of fighter j.
    for i, p_self in enumerate(prefixes):
        for j, p_opp in enumerate(prefixes):
            if i == j:
                continue
            for body in DAMAGE_BODIES:
                spec.add_sensor(
                    name=f"damage:{p_self}{body}<-{p_opp}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_BODY, objname=p_self + body,
                    reftype=mujoco.mjtObj.mjOBJ_XBODY, refname=p_opp + "pelvis",
                    intprm=[3, 2, DAMAGE_SLOTS],  # data = found|force, reduce = maxforce
                )
                for hand in STRIKING_BODIES:
                    spec.add_sensor(
                        name=f"strike:{p_self}{body}<-{p_opp}{hand}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=p_self + body,
                        reftype=mujoco.mjtObj.mjOBJ_BODY, refname=p_opp + hand,
                        intprm=[3, 2, DAMAGE_SLOTS],
                    )
    for prefix in prefixes:
        for body in NON_FOOT_BODIES:
            spec.add_sensor(
                name=f"floor:{prefix}{body}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                objtype=mujoco.mjtObj.mjOBJ_BODY, objname=prefix + body,
                reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=FLOOR_NAME,
                intprm=[1, 0, 1],  # data = found
            )
    model = spec.compile()
    return Scene(
        model=model,
        n_fighters=n_fighters,
        qpos_index=np.array([_joint_block(model, p, "qpos") for p in prefixes]),
        qvel_index=np.array([_joint_block(model, p, "qvel") for p in prefixes]),
        ctrl_index=np.array([[model.actuator(p + model_name).id for model_name in _actuator_names()] for p in prefixes]),
        body_ids=np.array([[model.body(p + b).id for b in BODY_NAMES] for p in prefixes]),
        sensors=_sensor_layout(model, prefixes),
        floor_geom=model.geom(FLOOR_NAME).id,
    )


def _actuator_names() -> list[str]:
    from maaip.sim.humanoid import humanoid_model

    base = humanoid_model()
    return [base.actuator(a).name for a in range(base.nu)]


def _joint_block(model: mujoco.MjModel, prefix: str, kind: str) -> np.ndarray:
    root = model.joint(prefix + "root")
    if kind == "qpos":
        start, size = root.qposadr[0], QPOS_SIZE
    else:
        start, size = root.dofadr[0], QVEL_SIZE
    index = np.arange(start, start + size)
    # A fighter's coordinates are contiguous because attach keeps its tree together.
    last_joint = model.joint(prefix + "left_ankle_z")
    last = (last_joint.qposadr if kind == "qpos" else last_joint.dofadr)[0]
    if last != index[-1]:
        raise RuntimeError(f"fighter {prefix} has non-contiguous {kind}")
    return index


def _sensor_layout(model: mujoco.MjModel, prefixes: list[str]) -> SensorLayout:
    n = len(prefixes)
    pos, quat, linvel, angvel = _body_state_layout(model, prefixes)
    # Sensors of i == j do not exist: point them at a column that is always zero is not
    # possible, so mark them -1 and let readers mask them.
    normal = -np.ones((n, n, len(DAMAGE_BODIES), DAMAGE_SLOTS), dtype=np.int64)
    strike = -np.ones((n, n, len(DAMAGE_BODIES), len(STRIKING_BODIES), DAMAGE_SLOTS), dtype=np.int64)
    for i, p_self in enumerate(prefixes):
        for j, p_opp in enumerate(prefixes):
            if i == j:
                continue
            for k, body in enumerate(DAMAGE_BODIES):
                cols = _sensor_slice(model, f"damage:{p_self}{body}<-{p_opp}").reshape(DAMAGE_SLOTS, 4)
                normal[i, j, k] = cols[:, 1]  # slot = (found, fn, ft1, ft2)
                for h, hand in enumerate(STRIKING_BODIES):
                    cols = _sensor_slice(model, f"strike:{p_self}{body}<-{p_opp}{hand}").reshape(DAMAGE_SLOTS, 4)
                    strike[i, j, k, h] = cols[:, 1]
    floor = np.array([[_sensor_slice(model, f"floor:{p}{b}")[0] for b in NON_FOOT_BODIES] for p in prefixes])
    return SensorLayout(pos, quat, linvel, angvel, normal, floor, strike)


assert N_BODIES == 15 and N_ACTUATED == 28
