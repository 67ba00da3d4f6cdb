"""Load the MJCF model of the rig and read or set its state in the rig's own terms.

:func:`load_model` compiles the model from a rig spec (the default spec gives the committed
``ballbeam.xml``); the other functions translate between MuJoCo's state (a hinge and a free
ball) and the rig's ``[x, x_dot, theta, theta_dot]``: the ball's position along the beam, the
beam angle, and their rates. :func:`hold_beam` and :func:`drive_beam` turn the beam into a
prescribed body (for the rolling tests and the open-loop sweep of validate-linearisation).

All numbers are read back from the compiled model (sensors, geoms, actuator parameters),
never retyped, so these helpers work for any spec.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .build import HOLD_ARMATURE_KG_M2, MODEL_FILE, SCENE_FILE, build_mjcf, build_scene
from .mjcf import friction_solref, physics_dt_s_for
from .spec import RigSpec, load_spec

__all__ = ["load_model", "model_path", "RigIndices", "indices", "place_ball", "contact_sink_m", "rest_height_m",
           "hinge_origin_m", "ball_x_m",
           "ball_position_m", "ball_velocity_m_s", "beam_angle_rad", "beam_rate_rad_s", "state4",
           "motor_current_A", "motor_torque_N_m", "ball_contacts", "hold_beam", "drive_beam",
           "set_reference_marker"]


def model_path(scene: bool = False) -> Path:
    """Path of the committed ``ballbeam.xml`` (or ``scene.xml``)."""
    return Path(__file__).resolve().parent / (SCENE_FILE if scene else MODEL_FILE)


def load_model(spec: RigSpec | None = None, *, scene: bool = False, friction: bool = True,
               physics_dt_s: float | None = None) -> mujoco.MjModel:
    """Compile the rig's model from a spec.

    Parameters
    ----------
    spec : RigSpec, optional
        ``None``: the bundled spec, which gives the same model as the committed ``ballbeam.xml``.
    scene : bool
        Also the floor, lights, sky, cameras and the reference marker of ``scene.xml``.
    friction : bool
        True: the motor's Coulomb and viscous friction of Table 6.2 (the rig as measured).
        False: no Coulomb friction and the linear model's damping b (what the linear model is).
    physics_dt_s : float, optional
        The physics step (s); default the spec's ``sampling.physics_dt_s``, which the MJCF's
        ``<option timestep>`` is. The friction constraints' ``solreffriction`` (the hinge's and the
        rolling resistance's) follow it: 2 steps.

    Returns
    -------
    mujoco.MjModel
    """
    spec = load_spec() if spec is None else spec
    xml, meshes = build_mjcf(spec, friction=friction)
    assets = {f"assets/{k}": v for k, v in meshes.items()}
    if scene:
        assets[MODEL_FILE] = xml.encode("utf-8")
        model = mujoco.MjModel.from_xml_string(build_scene(spec), assets)
    else:
        model = mujoco.MjModel.from_xml_string(xml, assets)
    # the step exactly (the MJCF holds it to 12 digits), and the friction's time constant, 2 physics steps
    # (a deadbeat stick, mjcf.friction_solref), for it
    h = physics_dt_s_for(spec, physics_dt_s)
    model.opt.timestep = h
    dof = int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "hinge")])
    model.dof_solref[dof] = friction_solref(h)
    model.tendon_solref_fri[:] = friction_solref(h)
    return model


@dataclass(frozen=True)
class RigIndices:
    """Where the rig's parts are in a compiled model."""

    hinge_joint: int
    hinge_qpos: int
    hinge_dof: int
    ball_joint: int
    ball_qpos: int          # first of 7: position (3), quaternion (4)
    ball_dof: int           # first of 6: linear velocity (world), angular velocity (body frame)
    ball_body: int
    beam_body: int
    actuator: int
    motor_act: int          # the dcmotor's current state (I' = I Kt/Ke, see README)
    sensor_beam_angle: int  # sensordata addresses
    sensor_beam_rate: int
    sensor_ball_position: int
    sensor_motor_torque: int
    ball_geom: int
    rail_geoms: tuple[int, int]
    stop_geoms: tuple[int, int]


def indices(model: mujoco.MjModel) -> RigIndices:
    """The :class:`RigIndices` of a compiled rig model."""
    def jid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)

    def sadr(n):
        return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, n)])

    def gid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)

    h, b = jid("hinge"), jid("ball")
    act = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "motor")
    return RigIndices(
        hinge_joint=h, hinge_qpos=int(model.jnt_qposadr[h]), hinge_dof=int(model.jnt_dofadr[h]),
        ball_joint=b, ball_qpos=int(model.jnt_qposadr[b]), ball_dof=int(model.jnt_dofadr[b]),
        ball_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "ball"),
        beam_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "beam"),
        actuator=act, motor_act=int(model.actuator_actadr[act]),
        sensor_beam_angle=sadr("beam_angle"), sensor_beam_rate=sadr("beam_rate"),
        sensor_ball_position=sadr("ball_position"), sensor_motor_torque=sadr("motor_torque"),
        ball_geom=gid("ball"), rail_geoms=(gid("rail_contact_left"), gid("rail_contact_right")),
        stop_geoms=(gid("stop_pos"), gid("stop_neg")),
    )


def rest_height_m(model: mujoco.MjModel, ix: RigIndices) -> tuple[float, float]:
    """Geometric height of the ball centre above the hinge axis on the rails, and the contact depth a1.

    Read back from the contact face (its top plane) and the ball's radius: the centre is on the
    beam's mid-plane, Rb from the face along its normal.
    """
    rb = float(model.geom_size[ix.ball_geom, 0])
    g = ix.rail_geoms[0]
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, model.geom_quat[g])
    n = mat.reshape(3, 3)[:, 2]                                   # face normal, beam frame
    top = model.geom_pos[g] + n * model.geom_size[g, 2]           # a point of the top face
    z = top[2] + (rb + n[1] * top[1]) / n[2]                      # n . ((0, 0, z) - top) = Rb
    return float(z), float(rb * n[2])


def contact_sink_m(model: mujoco.MjModel) -> float:
    """How far the ball sinks into its soft contacts at rest on the level beam (m, along the beam's z).

    Found by letting the ball settle on a held, level beam (about 0.3 s of model time).
    """
    ix = indices(model)
    data = mujoco.MjData(model)
    z0, _ = rest_height_m(model, ix)
    _set(model, data, ix, 0.0, 0.0, 0.0, 0.0, 0.0, z0)
    for _ in range(int(round(0.3 / model.opt.timestep))):
        data.qpos[ix.hinge_qpos] = 0.0
        data.qvel[ix.hinge_dof] = 0.0
        data.act[:] = 0.0
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    z = float(data.sensordata[ix.sensor_ball_position + 2])
    return z0 - z


def _set(model, data, ix, x, theta, x_dot, theta_dot, voltage, z):
    q = data.qpos
    q[ix.hinge_qpos] = theta
    data.qvel[:] = 0.0
    data.qvel[ix.hinge_dof] = theta_dot
    mujoco.mj_kinematics(model, data)
    # hinge origin in the world, and the beam's rotation about +y by theta
    origin = hinge_origin_m(model, ix)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    r = np.array([x, 0.0, z])
    q[ix.ball_qpos:ix.ball_qpos + 3] = origin + rot @ r
    q[ix.ball_qpos + 3:ix.ball_qpos + 7] = (1.0, 0.0, 0.0, 0.0)
    # rolling without slip: ball centre velocity = beam velocity at r plus x_dot along the beam;
    # angular velocity theta_dot + x_dot / a1 about y (world = body frame: identity quaternion)
    _, a1 = rest_height_m(model, ix)
    w = np.array([0.0, theta_dot, 0.0])
    v = rot @ np.array([x_dot, 0.0, 0.0]) + np.cross(w, rot @ r)
    data.qvel[ix.ball_dof:ix.ball_dof + 3] = v
    data.qvel[ix.ball_dof + 3:ix.ball_dof + 6] = (0.0, theta_dot + x_dot / a1, 0.0)
    data.ctrl[ix.actuator] = voltage
    if model.actuator_actnum[ix.actuator] > 0:
        data.act[ix.motor_act] = _quasi_steady_current(model, ix, voltage, theta_dot)
    mujoco.mj_forward(model, data)


def _parent_pos(model, body: int) -> np.ndarray:
    p = np.zeros(3)
    b = int(model.body_parentid[body])
    while b > 0:
        p += model.body_pos[b]
        b = int(model.body_parentid[b])
    return p


def hinge_origin_m(model: mujoco.MjModel, ix: RigIndices | None = None) -> np.ndarray:
    """The hinge axis' point at mid-beam in the world (m): the beam body's position through its parents."""
    ix = indices(model) if ix is None else ix
    return model.body_pos[ix.beam_body] + _parent_pos(model, ix.beam_body)


def ball_x_m(theta_rad, px_m, pz_m, origin, xp=math):
    """The ball's position along the beam (m) from its centre's world x and z (``qpos``) and the
    beam angle: the offset from the hinge ``origin`` turned into the beam's frame.

    ``xp`` is ``math`` for floats (the 1 kHz twin) or ``numpy`` for arrays (the batch).
    """
    return xp.cos(theta_rad) * (px_m - origin[0]) - xp.sin(theta_rad) * (pz_m - origin[2])


def _quasi_steady_current(model, ix, voltage, theta_dot) -> float:
    """The dcmotor's current state with dI/dt = 0: (V - gear K w) / R' (model units, see README)."""
    r_model, k = model.actuator_gainprm[ix.actuator, :2]
    gear = model.actuator_gear[ix.actuator, 0]
    return float((voltage - gear * k * theta_dot) / r_model)


def place_ball(model: mujoco.MjModel, data: mujoco.MjData, x_m: float, theta_rad: float = 0.0, *,
               x_dot_m_s: float = 0.0, theta_dot_rad_s: float = 0.0, voltage_V: float = 0.0,
               sink_m: float | None = None) -> None:
    """Set the rig's state: ball at ``x_m`` on the beam, resting in its contacts, rolling without slip.

    The beam is at ``theta_rad`` turning at ``theta_dot_rad_s``; the ball rolls at ``x_dot_m_s``
    along the beam; the motor's current is at its quasi-steady value for ``voltage_V`` (which
    is also written to ``ctrl``). Everything else is zeroed; ``mj_forward`` is called.

    Parameters
    ----------
    sink_m : float, optional
        The ball's sink into the soft contacts; ``None`` computes it (:func:`contact_sink_m`),
        pass a value to save that cost in loops.
    """
    ix = indices(model)
    z0, _ = rest_height_m(model, ix)
    sink = contact_sink_m(model) if sink_m is None else float(sink_m)
    data.qpos[:] = model.qpos0
    data.act[:] = 0.0
    data.qfrc_applied[:] = 0.0
    _set(model, data, ix, float(x_m), float(theta_rad), float(x_dot_m_s), float(theta_dot_rad_s),
         float(voltage_V), z0 - sink * np.cos(theta_rad))


def ball_position_m(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The ball's position x along the beam (m), 0 at the pivot (sensor ``ball_position``)."""
    return float(data.sensordata[indices(model).sensor_ball_position])


def _ball_rel(model, data, ix):
    """Ball centre position and velocity in the beam frame (velocity relative to the turning beam)."""
    rot = data.xmat[ix.beam_body].reshape(3, 3)
    o = data.xpos[ix.beam_body]
    p = data.qpos[ix.ball_qpos:ix.ball_qpos + 3]
    v = data.qvel[ix.ball_dof:ix.ball_dof + 3]
    w = rot @ (model.jnt_axis[ix.hinge_joint] * data.qvel[ix.hinge_dof])
    r = p - o
    return rot.T @ r, rot.T @ (v - np.cross(w, r))


def ball_velocity_m_s(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The ball's velocity along the beam, relative to the beam (m/s)."""
    return float(_ball_rel(model, data, indices(model))[1][0])


def beam_angle_rad(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The beam angle theta (rad), sensor ``beam_angle``."""
    return float(data.sensordata[indices(model).sensor_beam_angle])


def beam_rate_rad_s(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The beam rate theta_dot (rad/s), sensor ``beam_rate``."""
    return float(data.sensordata[indices(model).sensor_beam_rate])


def state4(model: mujoco.MjModel, data: mujoco.MjData, ix: RigIndices | None = None) -> np.ndarray:
    """``[x, x_dot, theta, theta_dot]`` of the rig from MuJoCo's state (m, m/s, rad, rad/s).

    Computed from qpos/qvel (no ``mj_forward`` needed after a step).
    """
    ix = indices(model) if ix is None else ix
    q, v = data.qpos, data.qvel
    theta, td = q.item(ix.hinge_qpos), v.item(ix.hinge_dof)
    o = hinge_origin_m(model, ix)
    px, pz = q.item(ix.ball_qpos), q.item(ix.ball_qpos + 2)
    # the ball's velocity relative to the beam turning at w = (0, td, 0) about the hinge: v - w x r, whose
    # x and z parts are these (scalar arithmetic: numpy's cross of 3-vectors cost ~70 us a call)
    vx = v.item(ix.ball_dof) - td * (pz - o[2])
    vz = v.item(ix.ball_dof + 2) + td * (px - o[0])
    # both into the beam's frame by the one rotation of ball_x_m (the relative velocity has no origin)
    return np.array([ball_x_m(theta, px, pz, o), ball_x_m(theta, vx, vz, (0.0, 0.0, 0.0)), theta, td])


def motor_current_A(model: mujoco.MjModel, data: mujoco.MjData, spec: RigSpec | None = None) -> float:
    """The armature current I (A).

    The dcmotor's state is I' = I Kt/Ke (README, "Actuator"); its torque gear K I' = Kt I, so
    I = act gear K / Kt with Kt from ``spec`` (the spec the model was built from; default spec).
    """
    spec = load_spec() if spec is None else spec
    ix = indices(model)
    k = model.actuator_gainprm[ix.actuator, 1] * model.actuator_gear[ix.actuator, 0]
    return float(data.act[ix.motor_act]) * k / spec.motor.torque_constant_N_m_per_A


def motor_torque_N_m(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The motor's torque at the output shaft (N m), sensor ``motor_torque``."""
    return float(data.sensordata[indices(model).sensor_motor_torque])


def ball_contacts(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    """Normal force (N) of the ball on each contact geom in contact now: {geom name: force}."""
    ix = indices(model)
    out = {}
    f = np.zeros(6)
    for i in range(data.ncon):
        con = data.contact[i]
        if ix.ball_geom not in (con.geom1, con.geom2):
            continue
        other = con.geom2 if con.geom1 == ix.ball_geom else con.geom1
        mujoco.mj_contactForce(model, data, i, f)
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other)
        out[name] = f.copy()
    return out


def hold_beam(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` whose beam is a prescribed body: see :func:`drive_beam`.

    The hinge gets an armature of 1e4 kg m^2 (the ball's reaction, about 0.1 N m, then moves it
    by 1e-5 rad/s^2), no damping or friction, and the actuators are disabled.
    """
    import copy

    held = copy.deepcopy(model)
    ix = indices(held)
    held.dof_armature[ix.hinge_dof] = HOLD_ARMATURE_KG_M2
    held.dof_damping[ix.hinge_dof] = 0.0
    held.dof_frictionloss[ix.hinge_dof] = 0.0
    held.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    # MuJoCo 4 caches the diagonal inertia at qpos0 (dof_M0); recompute the model's constants
    mujoco.mj_setConst(held, mujoco.MjData(held))
    return held


def drive_beam(model: mujoco.MjModel, data: mujoco.MjData, theta_rad: float, theta_dot_rad_s: float = 0.0,
               theta_ddot_rad_s2: float = 0.0, *, ix: RigIndices | None = None) -> None:
    """Make a :func:`hold_beam` model's beam follow ``theta(t)``: sets ``qfrc_applied`` on the hinge.

    Feedforward of the prescribed acceleration plus a stiff PD (40 rad/s, critically damped) on
    the armature; call before each ``mj_step`` with the trajectory at ``data.time``.
    """
    ix = indices(model) if ix is None else ix
    j = HOLD_ARMATURE_KG_M2
    wn = 40.0
    e = theta_rad - data.qpos[ix.hinge_qpos]
    ed = theta_dot_rad_s - data.qvel[ix.hinge_dof]
    data.qfrc_applied[ix.hinge_dof] = j * (theta_ddot_rad_s2 + wn * wn * e + 2 * wn * ed)


def set_reference_marker(model: mujoco.MjModel, data: mujoco.MjData, x_ref_m: float) -> None:
    """Move the scene's ``reference`` mocap marker to ``x_ref_m`` along the beam, above the ball's path."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "reference")
    if body < 0 or model.body_mocapid[body] < 0:
        raise ValueError("the model has no 'reference' mocap body: load it with scene=True")
    ix = indices(model)
    rot = data.xmat[ix.beam_body].reshape(3, 3)
    z0, _ = rest_height_m(model, ix)
    data.mocap_pos[model.body_mocapid[body]] = data.xpos[ix.beam_body] + rot @ np.array([x_ref_m, 0.0, z0 + 0.02])
