"""Generate the MJCF model of a lever-arm rig (``layout = "lever_arm"``, Quanser's BB01 on an SRV02).

:func:`build_lever_mjcf` is what :func:`ballbeam.models.build.build_mjcf` returns for such a spec.
The frames are Quanser's measured ones, so that a controller, its polarity, the encoder's zero and
the sensor's calibration hold on the model as on a real BB01:

- world x along the level beam, z up, every hinge axis +y; a positive rotation about +y sends +x
  down and -x up;
- the beam is pivoted at its +x end (x = +L/2); a servo arm of radius ``lever_arm.arm_radius_m`` on
  the SRV02's output gear lifts its -x end through a coupling link; the loop servo -> arm -> link ->
  beam is closed by a ``connect`` equality;
- the arm points from the servo's shaft towards -x, so a positive servo angle theta raises the arm's
  tip, the link and the beam's -x end: the beam angle alpha > 0 and gravity rolls the ball towards +x,
  as EE222's model has it (ball_and_beam_dynamics.m:19, ``x'' = a sin(theta) - ...`` with
  ``a = 5 g r_arm / (7 L) > 0``; its ``-b theta'^2 cos^2`` term is the centrifugal pull away from a
  pivot at +L/2). ``L sin(alpha) = r sin(theta)`` to first order in the link's tilt;
- gravity turns the servo the negative way, to rest at and beyond Quanser's ``THETA_MIN`` = -56 deg
  (config_bb.m:41, ``THETA_OFF`` = -56 deg at :39, the angle at rest where the encoder is zeroed):
  the beam's -x end low, the ball at the -x end, where the sensor reads ``x = K_BS V`` with
  ``K_BS = -L/10`` (config_bb.m:45), positive volts.

The ball's position ``x`` is measured along the beam from its centre (the sensor's zero,
config_bb.m:45), so the pivot is at x = +L/2. Numbers and sources: models/README.md, "BB01".
"""

from __future__ import annotations

import math

from .friction import FrictionLaw
from .mjcf import contact_defaults, contact_face, physics_dt_s_for
from .mjcf import fmt as _g, lookat as _lookat, quat_x as _quat_x, vec as _v
from .spec import RigSpec

__all__ = ["LeverGeometry", "lever_geometry", "beam_angle_rad", "build_lever_mjcf", "servo_constants", "EQUALITY_SOLREF"]

#: the connect equality that closes the loop: 2 ms critically damped, as stiff as the ball's contacts
EQUALITY_SOLREF = (0.002, 1.0)


class LeverGeometry:
    """Lengths of the lever-arm model from a spec (m): the beam's frame has its origin on the pivot axis,
    world x of the pivot ``pivot_x`` = +L/2; the beam runs from there towards -x (its centre at
    ``centre_x`` = -L/2 and its lifted end at ``end_x`` = -L in the beam's frame)."""

    def __init__(self, spec: RigSpec):
        b, ball, la, st = spec.beam, spec.ball, spec.lever_arm, spec.structure
        self.length = b.length_m
        self.pivot_x = self.length / 2                       # world x of the pivot: the beam's +x end
        self.centre_x = -self.length / 2                     # the beam's centre in its frame (x = 0, the sensor's zero)
        self.end_x = -self.length                            # the lifted end in the beam's frame (world x = -L/2)
        self.bar_half_height = b.channel_height_m / 2
        self.contact_y = spec.rail_half_spacing_m            # sqrt(Rb^2 - a1^2)
        self.contact_z = self.bar_half_height                # the track's contact plane: the bar's top face
        self.ball_z = self.contact_z + ball.contact_depth_m  # ball centre above the pivot axis
        self.rail_radius = b.rail_diameter_m / 2
        rb, a1, rr = ball.radius_m, ball.contact_depth_m, self.rail_radius
        # each rail's centre on the line from the ball centre through its contact, rr beyond it
        self.rail_y = self.contact_y * (rb + rr) / rb
        self.rail_z = self.ball_z - a1 * (rb + rr) / rb
        self.pivot_height = st.pivot_height_m
        self.lever_y = b.channel_width_m / 2 + st.shaft_length_m   # lateral plane of arm and link
        self.arm = la.arm_radius_m
        self.link = la.link_length_m
        # servo axis: below the beam's lifted -x end by the link's length, towards the pivot by the arm's
        # radius (the arm points from the shaft towards -x, its tip under the beam's end at theta = 0)
        self.servo_x = self.pivot_x + self.end_x + self.arm
        self.servo_z = self.pivot_height - self.link

    @property
    def contact_normal_angle(self) -> float:
        return math.atan2(self.contact_y, self.ball_z - self.contact_z)


def lever_geometry(spec: RigSpec) -> LeverGeometry:
    return LeverGeometry(spec)


def beam_angle_rad(geo: LeverGeometry, theta_rad: float) -> float:
    """The beam angle alpha (rad) the closed linkage gives at servo angle ``theta_rad``, in closed form (no
    MuJoCo). A turn by ``a`` about +y takes (x, z) to (x cos a + z sin a, -x sin a + z cos a), so the arm's tip
    (the arm pointing -x) is ``T = S + r (-cos theta, sin theta)`` from the servo's shaft ``S``, and the beam's
    lifted end ``E = P + L (-cos a, sin a)`` from the pivot ``P``. The link joins them: ``|E - T| = link``, i.e.
    ``|D - L (cos a, -sin a)| = link`` with ``D = P - T``, i.e. ``Dx cos a - Dz sin a = k``,
    ``k = (|D|^2 + L^2 - link^2) / (2 L)``; with ``Dx cos a - Dz sin a = |D| cos(a + atan2(Dz, Dx))``,
    ``a = -atan2(Dz, Dx) +- acos(k / |D|)``: the branch through alpha = 0 at theta = 0 (there D = (L, link)
    and k = L, so the + root of ``acos(L / |D|) = atan2(link, L)``).
    What a rig's log derives its ``alpha`` from (the SRV02's encoder measures theta only)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    tx, tz = geo.servo_x - geo.arm * c, geo.servo_z + geo.arm * s
    dx, dz = geo.pivot_x - tx, geo.pivot_height - tz
    d = geo.length
    k = (dx * dx + dz * dz + d * d - geo.link ** 2) / (2 * d)
    r = math.hypot(dx, dz)
    a = math.acos(max(-1.0, min(1.0, k / r))) - math.atan2(dz, dx)
    return math.remainder(a, 2 * math.pi)


def servo_constants(spec: RigSpec) -> dict[str, float]:
    """The SRV02's constants at the load (Quanser's model, setup/d_model_param.m:28-34 formulas).

    ``Am``: torque per volt at stall, eta_g eta_m kt Kg / Rm (N m/V); ``Bv``: damping with the
    back-EMF, Beq + eta_g eta_m kt km Kg^2 / Rm (N m s/rad); ``Jeq``: motor inertia at the load plus
    the gears' (kg m^2); ``K``, ``tau``: the first-order servo Am/Bv, Jeq/Bv (unloaded).
    """
    m, la = spec.motor, spec.lever_arm
    eta = la.gearbox_efficiency * la.motor_efficiency
    am = eta * m.torque_constant_N_m_per_A * m.gear_ratio / m.resistance_ohm
    bv = m.damping_N_m_s_per_rad + eta * m.torque_constant_N_m_per_A * m.back_emf_V_s_per_rad * m.gear_ratio ** 2 / m.resistance_ohm
    jeq = m.inertia_kg_m2 + la.gear_inertia_kg_m2
    return {"Am": am, "Bv": bv, "Jeq": jeq, "K": am / bv, "tau": jeq / bv, "eta": eta}


def build_lever_mjcf(spec: RigSpec, *, friction: bool = True, inductance: bool = True) -> tuple[str, dict[str, bytes]]:
    """The MJCF text of a lever-arm rig (no mesh files: every geom is a primitive)."""
    if spec.layout != "lever_arm" or spec.lever_arm is None:
        raise ValueError("build_lever_mjcf needs a spec with layout = \"lever_arm\"")
    geo = LeverGeometry(spec)
    m, mf, b, ball, la, st = spec.motor, spec.motor_friction, spec.beam, spec.ball, spec.lever_arm, spec.structure
    g = spec.environment.gravity_m_s2
    L, H = geo.length, geo.pivot_height
    rb, mb = ball.radius_m, ball.mass_kg
    sc = servo_constants(spec)
    eta = sc["eta"]
    kt, ke, gear = m.torque_constant_N_m_per_A, m.back_emf_V_s_per_rad, m.gear_ratio
    # dcmotor's single constant K = Ke at the motor; the efficiencies scale the torque only
    # (Quanser: torque eta_g eta_m kt Kg I, back-EMF km Kg w): with R' = R Ke / (eta Kt), L' = L Ke / (eta Kt)
    # and I' = I eta Kt / Ke, torque gear K I' and L' dI'/dt + R' I' = V - gear K w are exact.
    k_motor = ke
    r_model = m.resistance_ohm * ke / (eta * kt)
    l_model = m.inductance_H * ke / (eta * kt)
    damping = mf.viscous_N_m_s_per_rad if friction else m.damping_N_m_s_per_rad
    law = FrictionLaw.from_spec(spec, friction)
    if law.bias_N_m != 0.0:
        raise ValueError("the lever-arm model has no asymmetric Coulomb friction yet (coulomb_positive_N_m must "
                         "equal coulomb_negative_N_m)")
    frictionloss = law.symmetric_N_m
    v_max = spec.motor_voltage_limit_V
    w, h = b.channel_width_m, b.channel_height_m
    # beam: uniform about its pivot as the spec says: J_pivot = inertia_kg_m2, COM at L/2 on the axis
    iyy_com = b.inertia_kg_m2 - b.mass_kg * (L / 2) ** 2
    if not iyy_com > 0:
        raise ValueError("beam.inertia_kg_m2 must exceed m (L/2)^2 for a beam pivoted at its end")
    ixx = b.mass_kg * (w * w + h * h) / 12
    i_ball = spec.ball_inertia_kg_m2
    phi = geo.contact_normal_angle
    face_t, face_w, stop_t = 1.0e-3, 3.0e-3, 5.0e-3
    cap_r = 0.003
    y = geo.lever_y
    arm_inertia = la.arm_mass_kg * geo.arm ** 2 / 3

    xc, xe = geo.centre_x, geo.end_x           # the beam's centre and lifted end in its frame (-L/2, -L)

    def face(side: int) -> str:
        return contact_face("track_contact", side, phi, geo.contact_y, geo.contact_z, x=xc, half_length=L / 2,
                            thickness=face_t, width=face_w)

    def rail(side: int) -> str:
        name = "rail_left" if side > 0 else "rail_right"
        yy = side * geo.rail_y
        return (f'<geom name="{name}" class="rail" fromto="{_v(xe, yy, geo.rail_z, 0, yy, geo.rail_z)}" '
                f'size="{_g(geo.rail_radius)}"/>')

    stop_hz = (geo.ball_z + b.stop_height_m) / 2

    xml = f"""<!-- A lever-arm ball and beam (Quanser BB01 on an SRV02 servo), generated by ballbeam.models.build_lever
     from the spec {spec.source.rsplit('/', 1)[-1]}. Do not edit. Every number and its source: README.md, "BB01".
     Lengths m, masses kg, angles rad, time s, volts V. -->
<mujoco model="ballbeam_lever_arm">
  <compiler angle="radian" autolimits="true"/>

  <!-- the thesis rig's contact settings (implicitfast, elliptic cones), validated again for this track, at
       the spec's physics step (sampling.physics_dt_s) -->
  <option timestep="{_g(physics_dt_s_for(spec))}" integrator="implicitfast" cone="elliptic" gravity="{_v(0, 0, -g)}"/>

  <default>
    <default class="bb01">
      <geom contype="0" conaffinity="0"/>
      <joint damping="0" armature="0" frictionloss="0"/>
      <equality solref="{_v(*EQUALITY_SOLREF)}"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
        <default class="rail">
          <geom type="capsule" material="steel"/>
        </default>
      </default>
      <default class="lever">
        <geom type="capsule" group="2" contype="0" conaffinity="0" size="{_g(cap_r)}" material="aluminium"/>
      </default>
{contact_defaults("track_contact")}
    </default>
  </default>

  <asset>
    <material name="aluminium" rgba="0.78 0.79 0.81 1" specular="0.9" shininess="0.7" reflectance="0.15"/>
    <material name="anodised" rgba="0.15 0.2 0.45 1" specular="0.5" shininess="0.4"/>
    <material name="steel" rgba="0.82 0.83 0.85 1" specular="1" shininess="1" reflectance="0.4"/>
    <material name="motor_black" rgba="0.08 0.08 0.09 1" specular="0.4" shininess="0.5"/>
  </asset>

  <worldbody>
    <body name="base" childclass="bb01">
      <geom name="base_plate" class="visual" type="box" material="anodised"
            size="{_v(st.base_length_m / 2, st.base_width_m / 2, st.base_thickness_m / 2)}" pos="{_v(0, 0, st.base_thickness_m / 2)}"/>
      <geom name="pivot_post" class="visual" type="box" material="anodised"
            size="{_v(st.support_thickness_m / 2, st.support_thickness_m / 2, (H - st.base_thickness_m) / 2)}"
            pos="{_v(geo.pivot_x, -w, (H + st.base_thickness_m) / 2)}"/>
      <geom name="servo_housing" class="visual" type="cylinder" material="motor_black"
            size="{_v(st.motor_diameter_m / 2, st.motor_length_m / 2)}"
            pos="{_v(geo.servo_x, y + 0.01 + st.motor_length_m / 2, geo.servo_z)}" quat="{_quat_x(math.pi / 2)}"/>

      <!-- the beam, pivoted at its +x end (x = +L/2 = {_g(geo.pivot_x)}) and running towards -x, as Quanser's frames
           have it (THETA_OFF, config_bb.m:39; ball_and_beam_dynamics.m:19); mass {_g(b.mass_kg)}, J about the pivot
           {_g(b.inertia_kg_m2)} (spec), so Iyy about the COM = J - m (L/2)^2 = {_g(iyy_com)} -->
      <body name="beam" pos="{_v(geo.pivot_x, 0, H)}">
        <inertial pos="{_v(xc, 0, 0)}" mass="{_g(b.mass_kg)}" diaginertia="{_v(ixx, iyy_com, iyy_com)}"/>
        <joint name="beam_pivot" type="hinge" axis="0 1 0"/>
        <geom name="bar" class="visual" type="box" material="aluminium" size="{_v(L / 2, w / 2, h / 2)}" pos="{_v(xc, 0, 0)}"/>
        <!-- the track: rails of d = {_g(b.rail_diameter_m)}, the ball's contacts at y = +-sqrt(Rb^2 - a1^2) =
             +-{_g(geo.contact_y)} on the bar's top face (z = {_g(geo.contact_z)}); rolling factor 1 + 2/5 (Rb/a1)^2 =
             {_g(spec.rolling_factor)} -->
        {rail(1)}
        {rail(-1)}
        <!-- invisible V-groove: faces tangent to the ball at its contacts, normals {_g(phi)} rad from vertical -->
        {face(1)}
        {face(-1)}
        <geom name="stop_neg" class="stop" size="{_v(stop_t / 2, w / 2, stop_hz)}" pos="{_v(xe - stop_t / 2, 0, stop_hz)}"/>
        <geom name="stop_pos" class="stop" size="{_v(stop_t / 2, w / 2, stop_hz)}" pos="{_v(stop_t / 2, 0, stop_hz)}"/>
        <!-- where the link joins the beam: its lifted -x end -->
        <site name="beam_end" pos="{_v(xe, y, 0)}" size="0.003" group="5"/>
      </body>

      <!-- the SRV02 output shaft, {_g(geo.link)} (link) below the beam's -x end and r_arm = {_g(geo.arm)} towards the
           pivot; the arm points -x, so positive theta raises its tip; armature Jeq = Kg^2 Jm eta_g + Jg =
           {_g(sc['Jeq'])} (config_servo.m:155), damping Beq -->
      <body name="arm" pos="{_v(geo.servo_x, y, geo.servo_z)}">
        <inertial pos="{_v(-geo.arm / 2, 0, 0)}" mass="{_g(la.arm_mass_kg)}" diaginertia="{_v(1e-9, arm_inertia, arm_inertia)}"/>
        <joint name="servo" type="hinge" axis="0 1 0" armature="{_g(sc['Jeq'])}" damping="{_g(damping)}" frictionloss="{_g(frictionloss)}"/>
        <geom name="arm" class="lever" fromto="{_v(0, 0, 0, -geo.arm, 0, 0)}"/>
        <body name="link" pos="{_v(-geo.arm, 0, 0)}">
          <inertial pos="{_v(0, 0, geo.link / 2)}" mass="{_g(la.link_mass_kg)}"
                    diaginertia="{_v(la.link_mass_kg * geo.link ** 2 / 12, la.link_mass_kg * geo.link ** 2 / 12, 1e-9)}"/>
          <joint name="link_pivot" type="hinge" axis="0 1 0"/>
          <geom name="link" class="lever" fromto="{_v(0, 0, 0, 0, 0, geo.link)}"/>
          <site name="link_top" pos="{_v(0, 0, geo.link)}" size="0.003" group="5"/>
        </body>
      </body>
    </body>

    <!-- the ball: Rb {_g(rb)}, {_g(mb)} kg (config_bb.m:33-35), inertia 2/5 m Rb^2 = {_g(i_ball)} (config_bb.m:37);
         on the track its centre is {_g(geo.ball_z)} above the pivot axis -->
    <body name="ball" pos="{_v(0, 0, H + geo.ball_z)}" childclass="bb01">
      <freejoint name="ball"/>
      <inertial pos="0 0 0" mass="{_g(mb)}" diaginertia="{_v(i_ball, i_ball, i_ball)}"/>
      <geom name="ball" class="ball" size="{_g(rb)}"/>
      <camera name="ball_track" mode="track" pos="{_v(0.0, -0.3, 0.1)}" xyaxes="{_lookat((0.0, -0.3, 0.1), (0, 0, 0))}" fovy="40"/>
    </body>
  </worldbody>

  <equality>
    <!-- closes the loop: the link's top on the beam's lifted end (world x = -L/2, z = pivot height at theta = 0) -->
    <connect name="link_to_beam" class="bb01" body1="link" body2="beam" anchor="{_v(0, 0, geo.link)}"/>
  </equality>

  <contact>
    <exclude body1="base" body2="beam"/>
  </contact>

  <actuator>
    <!-- SRV02 in volts: gear Kg = {_g(gear)}; K = km = {_g(k_motor)} at the motor; the efficiencies
         eta_g eta_m = {_g(eta)} folded into R' = R km/(eta kt) = {_g(r_model)} and L' = L km/(eta kt) = {_g(l_model)}:
         torque eta kt Kg I and back-EMF km Kg w at the load, exactly. ctrlrange: motor_voltage_limit_V -->
    <dcmotor name="motor" joint="servo" gear="{_g(gear)}" motorconst="{_v(k_motor, k_motor)}" resistance="{_g(r_model)}"
             {f'inductance="{_v(l_model, 0)}" ' if inductance else ''}ctrlrange="{_v(-v_max, v_max)}"/>
  </actuator>

  <sensor>
    <jointpos name="servo_angle" joint="servo"/>
    <jointvel name="servo_rate" joint="servo"/>
    <jointpos name="beam_angle" joint="beam_pivot"/>
    <jointvel name="beam_rate" joint="beam_pivot"/>
    <!-- the ball's centre in the beam's frame: [0] is x - L/2, along the beam from the pivot (negative on the beam) -->
    <framepos name="ball_position" objtype="body" objname="ball" reftype="body" refname="beam"/>
    <jointactuatorfrc name="motor_torque" joint="servo"/>
  </sensor>
</mujoco>
"""
    return xml, {}
