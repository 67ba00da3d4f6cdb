"""The MuJoCo twin as a plant: the MJCF rig with its ball rolling on the rails.

The motor is the model's ``<dcmotor>`` driven in volts (its armature current is a MuJoCo
activation state, see models/README.md); a push on the ball is an external force along the
beam (``xfrc_applied``). One :meth:`MujocoPlant.step` runs the physics steps of one
control period with the voltage held; with a computation delay the previous voltage is
held for the first steps.
"""

from __future__ import annotations

import math

import mujoco

from ballbeam.models.spec import RigSpec

from .substeps import delay_substeps

__all__ = ["MujocoPlant"]

_mj_step = mujoco.mj_step


class MujocoPlant:
    """The MJCF rig compiled from a spec, stepped one control period at a time.

    Parameters
    ----------
    spec : RigSpec
    dt_s : float
        Control period (s): a whole number of physics steps.
    friction : bool
        The motor's Coulomb and viscous friction of Table 6.2 (True) or the linear model's
        damping (False).
    inductance : bool
        The armature inductance (True) or the quasi-static current of the 4-state model (the
        inductance made 1 ns, which the dcmotor's exact current update turns into ``I = (V - Ke w)/R``).
    delay_s : float
        Computation delay (a whole number of physics steps).
    physics_dt_s : float, optional
        Physics step (s), a divisor of ``dt_s``; default the spec's ``sampling.physics_dt_s``.
    """

    name = "twin"

    def __init__(self, spec: RigSpec, dt_s: float, *, friction: bool = True, inductance: bool = True,
                 delay_s: float = 0.0, physics_dt_s: float | None = None):
        from ballbeam.models import model as mm

        self._mm = mm
        if not inductance:
            # the dcmotor integrates its current exactly over a step, so L -> 0 is the quasi-static
            # current of the 4-state model, not a stiff equation
            spec = spec.with_values({"motor.inductance_H": 1e-9})
        self.model = mm.load_model(spec, friction=friction, physics_dt_s=physics_dt_s)
        self.data = mujoco.MjData(self.model)
        h = float(self.model.opt.timestep)
        n = dt_s / h
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(f"the control period {dt_s} s is not a whole number of physics steps of {h} s")
        self.n = int(round(n))
        self.dt_s = float(dt_s)
        self.physics_dt_s = h
        self.delay_steps = delay_substeps(delay_s, self.dt_s, self.n)
        self.ix = ix = mm.indices(self.model)
        self.sink_m = mm.contact_sink_m(self.model)
        self.travel_m = spec.limits.ball_travel_m
        # the ball is at an end stop when its centre is within 1 mm of touching the stop's face
        g = ix.stop_geoms[0]
        rb = float(self.model.geom_size[ix.ball_geom, 0])
        self.stop_x_m = float(self.model.geom_pos[g, 0] - self.model.geom_size[g, 0]) - rb - 1e-3
        self.ball_mass_kg = float(self.model.body_mass[self.ix.ball_body])
        self._hq, self._hd = ix.hinge_qpos, ix.hinge_dof
        self._bq, self._bd = ix.ball_qpos, ix.ball_dof
        self._origin = mm.hinge_origin_m(self.model, ix).tolist()
        self._ball_x = mm.ball_x_m
        self._act = ix.actuator
        self.reset()

    def reset(self, x_m: float = 0.0, theta_rad: float = 0.0, x_dot: float = 0.0, theta_dot: float = 0.0) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self._mm.place_ball(self.model, self.data, x_m, theta_rad, x_dot_m_s=x_dot, theta_dot_rad_s=theta_dot,
                            sink_m=self.sink_m)
        self._u_old = 0.0
        self._pushing = False
        self.data.xfrc_applied[:] = 0.0
        # views into the MjData, valid for its lifetime: attribute lookups cost in a 1 kHz loop
        self._qpos, self._ctrl = self.data.qpos, self.data.ctrl
        self._update()
        self.left_beam = abs(x_m) >= self.stop_x_m

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """Advance one control period with ``motor_V`` held; return the new (x m, theta rad)."""
        m, d = self.model, self.data
        ctrl = self._ctrl
        if push_N != 0.0 or self._pushing:
            # along the beam's x axis in the world: (cos th, 0, -sin th)
            th = self._th
            d.xfrc_applied[self.ix.ball_body, 0] = push_N * math.cos(th)
            d.xfrc_applied[self.ix.ball_body, 2] = -push_N * math.sin(th)
            self._pushing = push_N != 0.0
        nd = self.delay_steps
        if nd:
            ctrl[self._act] = self._u_old
            _mj_step(m, d, nd)
        ctrl[self._act] = motor_V
        n = self.n - nd
        if n == 1:
            _mj_step(m, d)       # without nstep: the binding's keyword path costs ~0.4 us a call
        else:
            _mj_step(m, d, n)
        self._u_old = motor_V
        return self._update()

    def _update(self) -> tuple[float, float]:
        """(ball position along the beam m, beam angle rad) from qpos (no mj_forward needed);
        flags the ball at an end stop."""
        q = self._qpos
        th = q.item(self._hq)
        o = self._origin
        bq = self._bq
        x = self._ball_x(th, q.item(bq), q.item(bq + 2), o)
        self._x, self._th = x, th
        if x >= self.stop_x_m or x <= -self.stop_x_m:
            self.left_beam = True
        return x, th

    def observe(self) -> tuple[float, float]:
        """(ball position along the beam m, beam angle rad)."""
        return self._x, self._th

    def full_state(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self._mm.state4(self.model, self.data, self.ix))

    @property
    def current_A(self) -> float:
        return self._mm.motor_current_A(self.model, self.data)
