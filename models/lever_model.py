"""Load the lever-arm (BB01) model and read or set its state in the rig's own terms.

The rig's state is ``[x, x_dot, theta, theta_dot]``: the ball along the beam from its centre,
and the servo's load angle (what the encoder measures); the beam angle ``alpha`` follows from
the closed linkage (:func:`solve_linkage`). All lengths are read back from the compiled model,
with their signs: in Quanser's frames (``models.build_lever``) the pivot is at the beam's +x end,
so in the beam's frame its centre is at ``centre_x_m`` = -L/2 and the link's joint at
``beam_end_x_m`` = -L, and the arm's tip at ``arm_tip_x_m`` = -r_arm from the servo's shaft.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .build_lever import build_lever_mjcf
from .mjcf import physics_dt_s_for
from .spec import RigSpec

__all__ = ["load_lever_model", "LeverIndices", "lever_indices", "solve_linkage", "place", "state5", "true_state",
           "contact_sink_m"]


def load_lever_model(spec: RigSpec, *, friction: bool = True, inductance: bool = True,
                     physics_dt_s: float | None = None) -> mujoco.MjModel:
    """Compile the lever-arm model of ``spec`` at ``physics_dt_s`` (default the spec's
    ``sampling.physics_dt_s``, the MJCF's timestep)."""
    xml, _ = build_lever_mjcf(spec, friction=friction, inductance=inductance)
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = physics_dt_s_for(spec, physics_dt_s)
    return model


@dataclass(frozen=True)
class LeverIndices:
    servo_qpos: int
    servo_dof: int
    beam_qpos: int
    beam_dof: int
    link_qpos: int
    link_dof: int
    ball_qpos: int
    ball_dof: int
    ball_body: int
    beam_body: int
    actuator: int
    ball_geom: int
    stop_geoms: tuple[int, int]
    pivot: np.ndarray        # world (x, z) of the beam's pivot
    servo_axis: np.ndarray   # world (x, z) of the servo's shaft
    arm_tip_x_m: float       # the arm's tip (the link's joint) in the arm's frame, along x: -r_arm
    link_m: float
    beam_end_x_m: float      # the link's joint on the beam, in the beam's frame (from the pivot) along x: -L
    centre_x_m: float        # the beam's centre (the ball's x = 0) in the beam's frame along x: -L/2

    @property
    def hinge_dof(self) -> int:
        """The motor's degree of freedom, as :class:`ballbeam.models.model.Indices` names the thesis' hinge:
        here the servo's (its armature Jeq, damping and friction), for code that scales the motor's terms."""
        return self.servo_dof


def lever_indices(model: mujoco.MjModel) -> LeverIndices:
    def jid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)

    def bid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)

    def gid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)

    s, b, lk, ball = jid("servo"), jid("beam_pivot"), jid("link_pivot"), jid("ball")
    beam, arm, link = bid("beam"), bid("arm"), bid("link")
    base = model.body_pos[bid("base")]
    pivot = (base + model.body_pos[beam])[[0, 2]]
    axis = (base + model.body_pos[arm])[[0, 2]]
    end = model.site_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "beam_end")][0]
    bar = gid("bar")
    return LeverIndices(
        servo_qpos=int(model.jnt_qposadr[s]), servo_dof=int(model.jnt_dofadr[s]),
        beam_qpos=int(model.jnt_qposadr[b]), beam_dof=int(model.jnt_dofadr[b]),
        link_qpos=int(model.jnt_qposadr[lk]), link_dof=int(model.jnt_dofadr[lk]),
        ball_qpos=int(model.jnt_qposadr[ball]), ball_dof=int(model.jnt_dofadr[ball]),
        ball_body=bid("ball"), beam_body=beam,
        actuator=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "motor"),
        ball_geom=gid("ball"), stop_geoms=(gid("stop_pos"), gid("stop_neg")),
        pivot=pivot, servo_axis=axis, arm_tip_x_m=float(model.body_pos[link][0]),
        link_m=float(model.site_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "link_top")][2]),
        beam_end_x_m=float(end), centre_x_m=float(model.geom_pos[bar][0]),
    )


def _rot(a, x, z):
    """(x, z) turned about +y by a (MuJoCo's sense: +x towards -z)."""
    c, s = math.cos(a), math.sin(a)
    return x * c + z * s, -x * s + z * c


def solve_linkage(ix: LeverIndices, theta: float) -> tuple[float, float]:
    """(alpha, link angle relative to the arm) that close the loop at servo angle ``theta`` (exact): the arm's
    tip and the beam's end, each turned about its axis from its compiled position (signed lengths, so the
    first-order start ``asin(r sin theta / L)`` holds whichever end the pivot is at)."""
    tx, tz = _rot(theta, ix.arm_tip_x_m, 0.0)
    tip = ix.servo_axis + np.array([tx, tz])
    alpha = math.asin(max(-1.0, min(1.0, ix.arm_tip_x_m * math.sin(theta) / ix.beam_end_x_m)))
    for _ in range(50):            # Newton on |end(alpha) - tip| = link
        ex, ez = _rot(alpha, ix.beam_end_x_m, 0.0)
        d = ix.pivot + np.array([ex, ez]) - tip
        f = d @ d - ix.link_m ** 2
        dd = np.array([-ix.beam_end_x_m * math.sin(alpha), -ix.beam_end_x_m * math.cos(alpha)])
        step = f / (2 * d @ dd)
        alpha -= step
        if abs(step) < 1e-15:
            break
    ex, ez = _rot(alpha, ix.beam_end_x_m, 0.0)
    d = ix.pivot + np.array([ex, ez]) - tip
    # link's z axis turned by theta + phi is d / |d|: (sin(theta+phi), cos(theta+phi))
    phi = math.atan2(d[0], d[1]) - theta
    return alpha, phi


def place(model, data, ix: LeverIndices, x: float, theta: float, x_dot: float = 0.0, theta_dot: float = 0.0,
          voltage: float = 0.0, sink_m: float = 0.0) -> None:
    """Set the rig's state: the linkage closed at ``theta``, the ball rolling without slip at ``x``."""
    alpha, phi = solve_linkage(ix, theta)
    eps = 1e-6
    a_p, p_p = solve_linkage(ix, theta + eps)
    a_m, p_m = solve_linkage(ix, theta - eps)
    da, dp = (a_p - a_m) / (2 * eps), (p_p - p_m) / (2 * eps)
    q = data.qpos
    q[ix.servo_qpos], q[ix.beam_qpos], q[ix.link_qpos] = theta, alpha, phi
    data.qvel[:] = 0.0
    alpha_dot = da * theta_dot
    data.qvel[ix.servo_dof], data.qvel[ix.beam_dof], data.qvel[ix.link_dof] = theta_dot, alpha_dot, dp * theta_dot
    geo_z = float(model.body_pos[ix.ball_body][2]) - (ix.pivot[1])      # ball centre above the pivot axis
    s, z = x + ix.centre_x_m, geo_z - sink_m       # the ball's centre in the beam's frame
    bx, bz = _rot(alpha, s, z)
    q[ix.ball_qpos:ix.ball_qpos + 3] = (ix.pivot[0] + bx, 0.0, ix.pivot[1] + bz)
    q[ix.ball_qpos + 3:ix.ball_qpos + 7] = (1.0, 0.0, 0.0, 0.0)
    a1 = _contact_depth(model, ix)
    vx, vz = _rot(alpha, x_dot, 0.0)
    # beam's rotation about +y at the pivot: v = w x r with w = (0, alpha_dot, 0): (alpha_dot r_z, -alpha_dot r_x)
    data.qvel[ix.ball_dof:ix.ball_dof + 3] = (vx + alpha_dot * bz, 0.0, vz - alpha_dot * bx)
    data.qvel[ix.ball_dof + 3:ix.ball_dof + 6] = (0.0, alpha_dot + x_dot / a1, 0.0)
    data.ctrl[ix.actuator] = voltage
    if model.actuator_actnum[ix.actuator] > 0:
        r, k = model.actuator_gainprm[ix.actuator, :2]
        gear = model.actuator_gear[ix.actuator, 0]
        data.act[int(model.actuator_actadr[ix.actuator])] = (voltage - k * gear * theta_dot) / r
    mujoco.mj_forward(model, data)


def _contact_depth(model, ix) -> float:
    """a1 read back: the ball centre's height over the contact face's plane along its normal."""
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "track_contact_left")
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, model.geom_quat[g])
    n = mat.reshape(3, 3)[:, 2]
    rb = float(model.geom_size[ix.ball_geom, 0])
    return rb * float(n[2])


def true_state(qpos, ix: LeverIndices, xp=np):
    """(ball position from the beam's centre m, servo angle rad, beam angle alpha rad) from ``qpos`` of
    shape (..., nq): ``models.model.ball_x_m`` about the beam's pivot (the ball in the beam's frame), less the
    centre's place there (``centre_x_m``).

    ``xp`` is ``math`` for one rig's floats or ``numpy`` for a batch's arrays (``qpos`` (nsim, nq))."""
    from .model import ball_x_m

    q = qpos
    alpha = q[..., ix.beam_qpos]
    bq = ix.ball_qpos
    x = ball_x_m(alpha, q[..., bq], q[..., bq + 2], (ix.pivot[0], 0.0, ix.pivot[1]), xp) - ix.centre_x_m
    return x, q[..., ix.servo_qpos], alpha


def state5(model, data, ix: LeverIndices) -> np.ndarray:
    """``[x, x_dot, theta, theta_dot, alpha]`` from qpos and qvel."""
    x, theta, alpha = true_state(data.qpos, ix, math)
    alpha_dot = data.qvel[ix.beam_dof]
    p = data.qpos[ix.ball_qpos:ix.ball_qpos + 3]
    v = data.qvel[ix.ball_dof:ix.ball_dof + 3]
    rx, rz = p[0] - ix.pivot[0], p[2] - ix.pivot[1]
    c, s = math.cos(alpha), math.sin(alpha)
    # velocity relative to the rotating beam, along its x axis
    vrx = v[0] - alpha_dot * rz
    vrz = v[2] + alpha_dot * rx
    x_dot = vrx * c - vrz * s
    return np.array([x, x_dot, theta, data.qvel[ix.servo_dof], alpha])


def contact_sink_m(model, ix: LeverIndices | None = None) -> float:
    """How far the ball sinks into its contacts at rest on the level, held beam (m)."""
    ix = lever_indices(model) if ix is None else ix
    data = mujoco.MjData(model)
    place(model, data, ix, 0.0, 0.0)
    z0 = data.qpos[ix.ball_qpos + 2]
    q_hold = data.qpos.copy()
    for _ in range(int(round(0.3 / model.opt.timestep))):
        for a in (ix.servo_qpos, ix.beam_qpos, ix.link_qpos):
            data.qpos[a] = q_hold[a]
        for a in (ix.servo_dof, ix.beam_dof, ix.link_dof):
            data.qvel[a] = 0.0
        data.act[:] = 0.0
        mujoco.mj_step(model, data)
    return float(z0 - data.qpos[ix.ball_qpos + 2])
