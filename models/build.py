"""Generate the MJCF model of the rig (``ballbeam.xml``, ``scene.xml``, ``assets/*``) from a rig spec.

:func:`build_mjcf` turns any :class:`~ballbeam.models.spec.RigSpec` (the thesis' rig, a
perturbed copy for Monte-Carlo, an identified spec) into the text of the MJCF model and a
dict of its mesh files; :func:`build_scene` gives the scene that includes it. :func:`main`
(``ballbeam regenerate-models``) writes the committed files beside this module. The output
is deterministic (fixed float formatting, no time stamps) so a test can regenerate it and
compare byte for byte.

Frames and conventions (see README.md): world x along the beam, the hinge axis is +y and
passes through mid-beam at ``structure.pivot_height_m``; hinge qpos = theta; a positive
rotation about +y sends the +x end down, so gravity rolls the ball towards +x for theta > 0.
In the beam's frame (origin on the hinge axis) the channel's mid-height is on the axis, and
all heights below are measured from it. Positive actuator input (volts) gives positive
torque about +y (the real rig's wiring polarity is the hardware layer's business).
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build_lever import build_lever_mjcf
from .friction import FrictionLaw
from .mjcf import FRICTION_SOLIMP, contact_defaults, contact_face, friction_solref, physics_dt_s_for
from .mjcf import fmt as _g, lookat as _lookat, quat_x as _quat_x, vec as _v
from .spec import RigSpec, load_spec

__all__ = ["Geometry", "geometry", "build_mjcf", "build_scene", "build_all", "write_models", "main",
           "MODEL_FILE", "LEVER_MODEL_FILE", "SCENE_FILE", "ASSET_DIR", "HOLD_ARMATURE_KG_M2"]

MODEL_FILE = "ballbeam.xml"
#: the lever-arm layout's model file (Quanser's BB01, ``--spec bb01``): no scene, no meshes
LEVER_MODEL_FILE = "bb01.xml"
SCENE_FILE = "scene.xml"
ASSET_DIR = "assets"

#: distance of the rolling-resistance tendon's anchor from the pivot, beyond the beam's -x end (m)
ROLLING_ANCHOR_X_M = 1.0
#: armature used by :func:`ballbeam.models.model.hold_beam` to make the beam a prescribed body
HOLD_ARMATURE_KG_M2 = 1.0e4


@dataclass(frozen=True)
class Geometry:
    """Every length the model uses, derived from a spec (m, beam frame unless noted)."""

    half_length: float          # half the beam length; the end stops' inner faces are here
    channel_floor_z: float      # outer bottom of the U-channel
    ridge_top_z: float          # top of the polycarbonate insert's two ridges, on which the wires lie
    wire_radius: float
    wire_y: float               # lateral position of each wire's centre
    wire_z: float               # height of each wire's centre
    contact_y: float            # sqrt(Rb^2 - a1^2): lateral position of each contact point
    contact_z: float            # height of the contact plane (ball centre - a1)
    ball_z: float               # height of the ball centre above the hinge axis (ball resting on the rails)
    slot_half_width: float      # the insert's groove under the ball
    slot_bottom_z: float
    channel_inner_half_width: float
    motor_y0: float             # world y of the gearbox flange (= front of the support plate)

    @property
    def contact_normal_angle(self) -> float:
        """Angle of each contact normal from the beam's z axis, asin(contact_y / Rb) (rad)."""
        return math.atan2(self.contact_y, self.ball_z - self.contact_z)


def geometry(spec: RigSpec) -> Geometry:
    """The model's lengths from the spec (see the README's table for the sources)."""
    b, ball, st = spec.beam, spec.ball, spec.structure
    rb, a1 = ball.radius_m, ball.contact_depth_m
    rw = b.rail_diameter_m / 2
    c = spec.rail_half_spacing_m
    floor = -b.channel_height_m / 2          # hinge axis at the channel's mid-height (assumed)
    ridge = floor + b.channel_wall_m + b.insert_height_m
    wire_z = ridge + rw
    # the ball touches each wire on the line from its centre to the wire's centre, Rb from its centre:
    # the contact is a1 below and c beside the ball centre, the wire's centre (Rb + rw)/Rb as far.
    ball_z = wire_z + (rb + rw) * a1 / rb
    wire_y = (rb + rw) * c / rb
    inner = b.channel_width_m / 2 - b.channel_wall_m
    return Geometry(
        half_length=b.length_m / 2,
        channel_floor_z=floor,
        ridge_top_z=ridge,
        wire_radius=rw,
        wire_y=wire_y,
        wire_z=wire_z,
        contact_y=c,
        contact_z=ball_z - a1,
        ball_z=ball_z,
        slot_half_width=min(c, inner - 0.5e-3),
        slot_bottom_z=max(ball_z - rb - 1.0e-3, floor + b.channel_wall_m + 0.5e-3),
        channel_inner_half_width=inner,
        motor_y0=b.channel_width_m / 2 + st.shaft_length_m,
    )


# --- meshes --------------------------------------------------------------------------------

def _extrude(polygon, length: float, axis: str, offset: float = 0.0):
    """Extrude a shapely polygon drawn in (u, v) along ``axis`` ('x': (u, v) = (y, z); 'y': (u, v) = (x, z)).

    The mesh runs from ``offset - length/2`` to ``offset + length/2`` along the axis.
    """
    import trimesh

    mesh = trimesh.creation.extrude_polygon(polygon, length, engine="earcut")
    u, v, w = mesh.vertices.T
    w = w - length / 2 + offset
    if axis == "x":      # (u, v, w) -> (y, z, x): a cyclic permutation, winding kept
        verts = np.column_stack([w, u, v])
        faces = mesh.faces
    else:                # (u, v, w) -> (x, z, y): an odd permutation, flip the winding
        verts = np.column_stack([u, w, v])
        faces = mesh.faces[:, ::-1]
    return verts, faces


def _obj(verts: np.ndarray, faces: np.ndarray, name: str) -> bytes:
    """Wavefront OBJ text with fixed formatting (deterministic bytes)."""
    out = io.StringIO()
    out.write(f"# {name}: generated by ballbeam.models.build from the rig spec; do not edit\n")
    for x, y, z in verts:
        out.write(f"v {x:.9f} {y:.9f} {z:.9f}\n")
    for a, b_, c in faces:
        out.write(f"f {a + 1} {b_ + 1} {c + 1}\n")
    return out.getvalue().replace("-0.000000000", "0.000000000").encode("ascii")


def _meshes(spec: RigSpec, geo: Geometry) -> dict[str, bytes]:
    from shapely.geometry import Polygon, Point

    b, st = spec.beam, spec.structure
    w2, t, h = b.channel_width_m / 2, b.channel_wall_m, b.channel_height_m
    z0 = geo.channel_floor_z
    channel = Polygon([(-w2, z0), (w2, z0), (w2, z0 + h), (w2 - t, z0 + h), (w2 - t, z0 + t),
                       (-w2 + t, z0 + t), (-w2 + t, z0 + h), (-w2, z0 + h)])
    i2, zi, zr = geo.channel_inner_half_width, z0 + t, geo.ridge_top_z
    s2, zs = geo.slot_half_width, geo.slot_bottom_z
    insert = Polygon([(-i2, zi), (i2, zi), (i2, zr), (s2, zr), (s2, zs), (-s2, zs), (-s2, zr), (-i2, zr)])
    # support plate: upright, normal along y, from the base plate's top to above the shaft, with
    # a bore for the gearbox output; drawn in (x, z) world coordinates
    top = st.pivot_height_m + st.motor_diameter_m
    half_w = st.motor_diameter_m
    support = Polygon([(-half_w, st.base_thickness_m), (half_w, st.base_thickness_m), (half_w, top), (-half_w, top)])
    support = support.difference(Point(0.0, st.pivot_height_m).buffer(st.motor_diameter_m / 5, 32))
    out = {}
    for name, poly, length, axis, off in (
            ("channel.obj", channel, b.length_m, "x", 0.0),
            ("insert.obj", insert, b.length_m, "x", 0.0),
            ("support.obj", support, st.support_thickness_m, "y", geo.motor_y0 + st.support_thickness_m / 2)):
        verts, faces = _extrude(poly, length, axis, off)
        out[name] = _obj(verts, faces, name)
    return out


# --- MJCF -------------------------------------------------------------------------------------

def build_mjcf(spec: RigSpec, *, friction: bool = True) -> tuple[str, dict[str, bytes]]:
    """The MJCF text of the rig and its mesh files.

    Parameters
    ----------
    spec : RigSpec
        Any rig spec; every number of the model is derived from it.
    friction : bool
        True: the motor's Table 6.2 friction (joint Coulomb ``frictionloss`` plus the fitted
        viscous damping ``motor_friction.viscous_N_m_s_per_rad``), the rig as measured.
        False: no Coulomb friction and the damping ``motor.damping_N_m_s_per_rad`` of the
        linear model, so that the model linearises to ``control.linear.matrices``.

    Returns
    -------
    xml : str
        The model (references its meshes as ``assets/<name>`` relative to its own file).
    assets : dict of str to bytes
        Mesh file name -> contents.
    """
    if spec.layout == "lever_arm":     # Quanser's BB01 layout: its own generator
        return build_lever_mjcf(spec, friction=friction)
    geo = geometry(spec)
    h = physics_dt_s_for(spec)
    m, mf, b, ball, st = spec.motor, spec.motor_friction, spec.beam, spec.ball, spec.structure
    g = spec.environment.gravity_m_s2
    rb, mb = ball.radius_m, ball.mass_kg
    L = b.length_m
    kt, ke, r_ohm, l_h, gear = (m.torque_constant_N_m_per_A, m.back_emf_V_s_per_rad, m.resistance_ohm,
                               m.inductance_H, m.gear_ratio)
    # dcmotor has one constant K = sqrt(Kt Ke) for torque and back-EMF. With K = Ke / gear at the
    # motor, R' = R Ke/Kt and L' = L Ke/Kt, torque = gear K I' and the circuit L' dI'/dt + R' I' =
    # V - gear K w reproduce Kt I and L dI/dt + R I = V - Ke w exactly, with I' = I Kt/Ke.
    k_motor = ke / gear
    r_model = r_ohm * ke / kt
    l_model = l_h * ke / kt
    damping = mf.viscous_N_m_s_per_rad if friction else m.damping_N_m_s_per_rad
    law = FrictionLaw.from_spec(spec, friction)
    frictionloss = law.symmetric_N_m
    # the asymmetric part of the Coulomb friction as a constant torque tau_0 = -(c_pos - c_neg)/2 at the
    # output: the dcmotor's cogging term with 0 poles, amplitude sin(phase) = tau_0/gear at the motor
    bias_motor = law.bias_N_m / gear
    c_rr = ball.rolling_resistance_coefficient
    f_rr = c_rr * mb * g if friction else 0.0
    v_max = spec.motor_voltage_limit_V
    # beam inertia: Iyy measured about the hinge; Ixx of the cross-section as a solid block, Izz =
    # Iyy (a long thin beam); the COM on the hinge axis (a balanced beam, as the linear model has it)
    ixx = b.mass_kg * (b.channel_width_m ** 2 + b.channel_height_m ** 2) / 12
    iyy = b.inertia_kg_m2
    izz = iyy
    i_ball = spec.ball_inertia_kg_m2
    phi = geo.contact_normal_angle
    face_t = 1.0e-3          # thickness of the invisible contact faces
    face_w = 3.0e-3          # their width across the beam
    stop_t = 5.0e-3
    stop_z0 = geo.channel_floor_z
    stop_z1 = geo.ridge_top_z + b.stop_height_m
    stop_hz = (stop_z1 - stop_z0) / 2
    stop_cz = (stop_z1 + stop_z0) / 2
    shaft_r = st.motor_diameter_m / 8
    y_flange = geo.motor_y0
    y_back = y_flange + st.support_thickness_m
    base_y = y_back - st.base_width_m / 2 + st.motor_length_m / 2
    pivot = st.pivot_height_m

    def face(side: int) -> str:
        return contact_face("rail_contact", side, phi, geo.contact_y, geo.contact_z, x=0.0, half_length=L / 2,
                            thickness=face_t, width=face_w)

    def wire(side: int) -> str:
        name = "wire_left" if side > 0 else "wire_right"
        y = side * geo.wire_y
        return (f'<geom name="{name}" class="wire" fromto="{_v(-L / 2, y, geo.wire_z, L / 2, y, geo.wire_z)}" '
                f'size="{_g(geo.wire_radius)}"/>')

    def stop(side: int) -> str:
        name = "stop_pos" if side > 0 else "stop_neg"
        x = side * (geo.half_length + stop_t / 2)
        return (f'<geom name="{name}" class="stop" size="{_v(stop_t / 2, b.channel_width_m / 2, stop_hz)}" '
                f'pos="{_v(x, 0.0, stop_cz)}"/>')

    xml = f"""<!-- The ball-and-beam rig of the thesis (Ch. 2.4, App. C, D), generated by ballbeam.models.build
     from {Path(spec.source).name}. Do not edit: run `ballbeam regenerate-models`. Every number and its
     source: README.md. Lengths m, masses kg, angles rad, time s, volts V. -->
<mujoco model="ballbeam">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>

  <!-- the spec's physics step (sampling.physics_dt_s), implicitfast, elliptic cones: the settings that roll
       right (README, "Contact") -->
  <option timestep="{_g(h)}" integrator="implicitfast" cone="elliptic" gravity="{_v(0, 0, -g)}"/>

  <default>
    <default class="ballbeam">
      <geom contype="0" conaffinity="0"/>
      <joint damping="0" armature="0" frictionloss="0"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
        <default class="wire">
          <geom type="capsule" material="nichrome"/>
        </default>
      </default>
{contact_defaults("rail_contact")}
    </default>
  </default>

  <asset>
    <material name="aluminium" rgba="0.78 0.79 0.81 1" specular="0.9" shininess="0.7" reflectance="0.15"/>
    <material name="anodised" rgba="0.62 0.64 0.67 1" specular="0.5" shininess="0.4"/>
    <material name="polycarbonate" rgba="0.86 0.9 0.95 0.55" specular="0.9" shininess="0.9"/>
    <material name="steel" rgba="0.82 0.83 0.85 1" specular="1" shininess="1" reflectance="0.4"/>
    <material name="nichrome" rgba="0.85 0.5 0.25 1" specular="0.9" shininess="0.8"/>
    <material name="motor_black" rgba="0.08 0.08 0.09 1" specular="0.4" shininess="0.5"/>
    <mesh name="channel" file="channel.obj" inertia="exact"/>
    <mesh name="insert" file="insert.obj" inertia="exact"/>
    <mesh name="support" file="support.obj" inertia="exact"/>
  </asset>

  <worldbody>
    <!-- the static frame: base and support plates (12 mm aluminium, Ch. 2.4), the motor housing -->
    <body name="base" childclass="ballbeam">
      <geom name="base_plate" class="visual" type="box" material="anodised"
            size="{_v(st.base_length_m / 2, st.base_width_m / 2, st.base_thickness_m / 2)}"
            pos="{_v(0, base_y, st.base_thickness_m / 2)}"/>
      <geom name="support_plate" class="visual" type="mesh" mesh="support" material="anodised"/>
      <geom name="motor_housing" class="visual" type="cylinder" material="motor_black" size="{_v(st.motor_diameter_m / 2, st.motor_length_m / 2)}"
            pos="{_v(0, y_back + st.motor_length_m / 2, pivot)}" quat="{_quat_x(math.pi / 2)}"/>
      <!-- the beam on the motor's output shaft; hinge axis +y through mid-beam (pivot_height_m) -->
      <body name="beam" pos="{_v(0, 0, pivot)}">
        <!-- J_beam = {_g(iyy)} about the hinge (Table 3.1, pendulum test), mass {_g(b.mass_kg)} (Table 6.1),
             COM on the axis; Ixx of the cross-section, Izz = Iyy -->
        <inertial pos="0 0 0" mass="{_g(b.mass_kg)}" diaginertia="{_v(ixx, iyy, izz)}"/>
        <!-- armature: J_motor at the output (Table C.1); damping {'Table 6.2 fit' if friction else 'b, Sec. 6.2.2'};
             frictionloss: {'the symmetric part (c_pos + c_neg)/2 of the Coulomb friction at the output (Table 6.2 fit; the' if friction else 'off'}
             {'asymmetric part is the motor cogging term below); ' if friction else ''}solreffriction 2 physics steps and the largest
             impedance: a deadbeat stick that holds the beam at rest below breakaway -->
        <joint name="hinge" type="hinge" axis="0 1 0" armature="{_g(m.inertia_kg_m2)}" damping="{_g(damping)}"
               frictionloss="{_g(frictionloss)}" solreffriction="{_v(*friction_solref(h))}"
               solimpfriction="{_v(*FRICTION_SOLIMP)}"/>
        <geom name="channel" class="visual" type="mesh" mesh="channel" material="aluminium"/>
        <geom name="insert" class="visual" type="mesh" mesh="insert" material="polycarbonate"/>
        <!-- the link from the gearbox flange to the beam (Fig. D.9); its mass is in the beam's inertial -->
        <geom name="shaft" class="visual" type="cylinder" material="aluminium" size="{_v(shaft_r, (y_flange - b.channel_width_m / 2) / 2)}"
              pos="{_v(0, (y_flange + b.channel_width_m / 2) / 2, 0)}" quat="{_quat_x(math.pi / 2)}"/>
        <geom name="link" class="visual" type="box" material="aluminium" size="{_v(0.02, 0.004, b.channel_height_m / 2)}"
              pos="{_v(0, b.channel_width_m / 2 + 0.004, 0)}"/>
        <!-- nichrome wires, d = {_g(b.rail_diameter_m)} (Ch. 2.4), centres at y = +-(Rb + rw) c / Rb = +-{_g(geo.wire_y)},
             z = {_g(geo.wire_z)}, on the insert's ridges (top z = {_g(geo.ridge_top_z)}) -->
        {wire(1)}
        {wire(-1)}
        <!-- invisible V-groove: two faces tangent to the ball at the contact points (y = +-sqrt(Rb^2 - a1^2)
             = +-{_g(geo.contact_y)}, z = ball centre - a1 = {_g(geo.contact_z)}), normals {_g(phi)} rad from vertical -->
        {face(1)}
        {face(-1)}
        <!-- end stops: inner faces at x = +-L/2 = +-{_g(geo.half_length)} -->
        {stop(1)}
        {stop(-1)}
        <site name="beam_frame" pos="0 0 0" size="0.002" group="5"/>
        <!-- anchor of the rolling-resistance tendon: on the beam's axis of travel at the ball centre's height,
             beyond the -x end, so the tendon from it to the ball's centre runs along the beam -->
        <site name="rolling_anchor" pos="{_v(-ROLLING_ANCHOR_X_M, 0, geo.ball_z)}" size="0.002" group="5"/>
      </body>
    </body>

    <!-- the ball: 20 mm stainless steel (Table 3.1), free joint, inertia 2/5 m Rb^2 = {_g(i_ball)};
         resting on the rails its centre is {_g(geo.ball_z)} above the hinge axis -->
    <body name="ball" pos="{_v(0, 0, pivot + geo.ball_z)}" childclass="ballbeam">
      <freejoint name="ball"/>
      <inertial pos="0 0 0" mass="{_g(mb)}" diaginertia="{_v(i_ball, i_ball, i_ball)}"/>
      <geom name="ball" class="ball" size="{_g(rb)}"/>
      <site name="ball_centre" pos="0 0 0" size="0.002" group="5"/>
      <!-- follows the ball at a fixed offset in the world (mode track), looking at it -->
      <camera name="ball_track" mode="track" pos="{_v(0.0, -0.28, 0.09)}" xyaxes="{_lookat((0.0, -0.28, 0.09), (0, 0, 0))}" fovy="40"/>
    </body>
  </worldbody>

  <tendon>
    <!-- the ball's rolling resistance on the wires (ball.rolling_resistance_coefficient{' ' + _g(c_rr) if friction else ', off'}): a Coulomb force
         c_rr M g = {_g(f_rr)} N along the beam on the ball's centre, its reaction on the beam, as the tendon's frictionloss
         (a constraint: it holds the ball at rest below it); the same deadbeat solreffriction and impedance as the hinge;
         helper geometry, not on the rig: group 5 (hidden by default, as the helper sites), so no camera draws it -->
    <spatial name="rolling_resistance" frictionloss="{_g(f_rr)}" solreffriction="{_v(*friction_solref(h))}"
             solimpfriction="{_v(*FRICTION_SOLIMP)}" group="5">
      <site site="rolling_anchor"/>
      <site site="ball_centre"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- geared DC motor driven in volts (Table C.1): K = Ke/gear = {_g(k_motor)} at the motor, R' = R Ke/Kt =
         {_g(r_model)}, L' = L Ke/Kt = {_g(l_model)} (L'/R' = L/R = {_g(l_h / r_ohm)} s); at the output this is
         torque Kt I, back-EMF Ke w exactly, with the model's current I' = I Kt/Ke. ctrlrange: motor_voltage_limit_V.
         cogging "A 0 pi/2" (0 poles) is a constant torque A = tau_0/gear = -(c_pos - c_neg)/(2 gear): with the hinge's
         symmetric frictionloss it makes the Coulomb levels c_pos = {_g(law.coulomb_positive_N_m)} (theta' > 0) and
         c_neg = {_g(law.coulomb_negative_N_m)} (theta' < 0), and the static band [-c_neg, c_pos] (ballbeam.models.friction) -->
    <dcmotor name="motor" joint="hinge" gear="{_g(gear)}" motorconst="{_v(k_motor, k_motor)}" resistance="{_g(r_model)}"
             inductance="{_v(l_model, 0)}" cogging="{_v(bias_motor, 0, math.pi / 2)}" ctrlrange="{_v(-v_max, v_max)}"/>
  </actuator>

  <sensor>
    <jointpos name="beam_angle" joint="hinge"/>
    <jointvel name="beam_rate" joint="hinge"/>
    <!-- the ball's centre in the beam's frame: [0] is x along the beam, 0 at the pivot -->
    <framepos name="ball_position" objtype="body" objname="ball" reftype="body" refname="beam"/>
    <jointactuatorfrc name="motor_torque" joint="hinge"/>
  </sensor>
</mujoco>
"""
    return xml, _meshes(spec, geo)


def build_scene(spec: RigSpec) -> str:
    """The scene: includes ``ballbeam.xml``; floor, lights, sky, named cameras, a reference marker.

    Cameras: ``front`` (square on, +x to the right), ``three_quarter`` and ``top``; the model
    itself has ``ball_track`` (follows the ball). The mocap body ``reference`` carries the marker of the reference
    position; :func:`ballbeam.models.model.set_reference_marker` moves it.
    """
    geo = geometry(spec)
    pivot = spec.structure.pivot_height_m
    L = spec.beam.length_m
    tgt = (0.0, 0.0, pivot)
    front = (0.0, -1.0, pivot + 0.2)
    tq = (0.48, -0.62, pivot + 0.55)
    return f"""<!-- The rig in a scene, generated by ballbeam.models.build; do not edit. -->
<mujoco model="ballbeam scene">
  <include file="{MODEL_FILE}"/>

  <statistic center="{_v(0, 0, pivot)}" extent="{_g(0.6 * L)}"/>

  <visual>
    <headlight diffuse="0.3 0.3 0.3" ambient="0.18 0.18 0.2" specular="0.05 0.05 0.05"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-90" elevation="-15" offwidth="1920" offheight="1080"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.42 0.6 0.8" rgb2="0.05 0.07 0.1" width="512" height="3072"/>
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.26 0.27 0.29" rgb2="0.2 0.21 0.23"
             markrgb="0.55 0.55 0.55" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="8 8" reflectance="0.1"/>
    <material name="reference" rgba="0.1 0.85 0.3 0.6" emission="0.4"/>
  </asset>

  <worldbody>
    <light name="key" pos="{_v(0.6, -0.9, 1.6)}" dir="{_v(-0.35, 0.5, -0.8)}" directional="false" castshadow="true"
           diffuse="0.65 0.64 0.6" specular="0.4 0.4 0.4" cutoff="60" exponent="2"/>
    <light name="fill" pos="{_v(-0.8, -0.6, 1.2)}" dir="{_v(0.5, 0.4, -0.75)}" directional="true" castshadow="false" diffuse="0.22 0.24 0.28" specular="0.1 0.1 0.1"/>
    <!-- the floor touches the ball only if it falls off the beam -->
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="0" conaffinity="1" condim="3"/>
    <!-- front: 11 deg above the beam, so that the ball shows over the channel's near wall; three_quarter:
         35 deg above, closer -->
    <camera name="front" pos="{_v(*front)}" xyaxes="{_lookat(front, tgt)}" fovy="40"/>
    <camera name="three_quarter" pos="{_v(*tq)}" xyaxes="{_lookat(tq, tgt)}" fovy="40"/>
    <camera name="top" pos="{_v(0, 0, pivot + 1.0)}" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <!-- the reference position: a mocap marker above the beam, moved by set_reference_marker -->
    <body name="reference" mocap="true" pos="{_v(0, 0, pivot + geo.ball_z + 0.02)}">
      <geom name="reference_marker" type="sphere" size="0.005" material="reference" contype="0" conaffinity="0" group="1"/>
      <geom name="reference_pointer" type="cylinder" size="0.001 0.01" pos="0 0 -0.012" material="reference"
            contype="0" conaffinity="0" group="1"/>
      <site name="reference" size="0.002" group="5"/>
    </body>
  </worldbody>

</mujoco>
"""


def build_all(spec: RigSpec) -> dict[str, bytes]:
    """Every generated file: relative path -> bytes (the model with friction on, the scene, the meshes;
    for a lever-arm spec its one model file, :data:`LEVER_MODEL_FILE`)."""
    xml, assets = build_mjcf(spec, friction=True)
    if spec.layout == "lever_arm":
        return {LEVER_MODEL_FILE: xml.encode("utf-8")}
    out = {MODEL_FILE: xml.encode("utf-8"), SCENE_FILE: build_scene(spec).encode("utf-8")}
    for name, data in sorted(assets.items()):
        out[f"{ASSET_DIR}/{name}"] = data
    return out


def write_models(directory: str | Path, spec: RigSpec | None = None) -> list[Path]:
    """Write every generated file under ``directory``; returns their paths."""
    spec = load_spec() if spec is None else spec
    directory = Path(directory)
    written = []
    for rel, data in build_all(spec).items():
        p = directory / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        written.append(p)
    return written


def main(argv: list[str] | None = None) -> int:
    """Regenerate the committed model files beside this module (or under ``--out``)."""
    ap = argparse.ArgumentParser(prog="python -m ballbeam.models.build", description=main.__doc__)
    ap.add_argument("--spec", default=None, help="rig spec file (default: the bundled spec)")
    ap.add_argument("--out", default=None, help="output directory (default: the models package)")
    args = ap.parse_args(argv)
    spec = load_spec(args.spec)
    out = Path(args.out) if args.out else Path(__file__).resolve().parent
    for p in write_models(out, spec):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
