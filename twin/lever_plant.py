"""The lever-arm MuJoCo twin (``layout = "lever_arm"``, Quanser's BB01) as a plant.

The same plant protocol as :class:`~ballbeam.twin.mujoco_plant.MujocoPlant`: ``reset(x, theta)``,
``observe() -> (x, theta)``, ``step(motor_V, push_N) -> (x, theta)``, ``left_beam``, ``name``;
so :func:`ballbeam.twin.sim.simulate` runs it through the one closed-loop step and the rig's
signal chain. Here ``theta`` is the servo's load angle (what the SRV02's encoder measures), not
the beam's: :meth:`extras` gives the beam angle ``alpha`` (the run log's ``alpha`` column).
"""

from __future__ import annotations

import math

import mujoco

from ballbeam.models import lever_model as lm
from ballbeam.models.spec import RigSpec

from .substeps import delay_substeps

__all__ = ["LeverPlant", "end_stop_x_m"]


def end_stop_x_m(model, ix) -> float:
    """The ball position (m from the beam's centre) at which the ball counts as at an end stop: its
    centre within 1 mm of touching the stop's face (this plant's and the batched lever rig's): the +x stop's
    inner face in the beam's frame, less the centre's place there (the stops are symmetric about it)."""
    g = ix.stop_geoms[0]
    return float(model.geom_pos[g, 0] - model.geom_size[g, 0]) - ix.centre_x_m \
        - float(model.geom_size[ix.ball_geom, 0]) - 1e-3


class LeverPlant:
    """The lever-arm MJCF rig compiled from a spec, stepped one control period at a time.

    Parameters
    ----------
    spec : RigSpec
        A ``layout = "lever_arm"`` spec.
    dt_s : float
        Control period (s): a whole number of physics steps.
    friction, inductance : bool
        The servo's friction and the armature inductance (False: the quasi-static current).
    delay_s : float
        Computation delay (a whole number of physics steps).
    physics_dt_s : float, optional
        Physics step (s), a divisor of ``dt_s``; default the spec's ``sampling.physics_dt_s`` (the BB01's 1 ms).
    """

    name = "twin"
    extra_names = ("alpha",)

    def __init__(self, spec: RigSpec, dt_s: float, *, friction: bool = True, inductance: bool = True,
                 delay_s: float = 0.0, physics_dt_s: float | None = None):
        if spec.layout != "lever_arm":
            raise ValueError(f"{spec.source}: LeverPlant needs a lever-arm spec (layout = {spec.layout!r})")
        self.model = m = lm.load_lever_model(spec, friction=friction, inductance=inductance, physics_dt_s=physics_dt_s)
        self.data = mujoco.MjData(m)
        h = float(m.opt.timestep)
        n = dt_s / h
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(f"the control period {dt_s} s is not a whole number of physics steps of {h} s")
        self.n = int(round(n))
        self.dt_s = float(dt_s)
        self.physics_dt_s = h      # the spec's unless the run asks for another (--physics-dt)
        self.delay_steps = delay_substeps(delay_s, self.dt_s, self.n)
        self.ix = ix = lm.lever_indices(m)
        self.sink_m = lm.contact_sink_m(m, ix)
        self.stop_x_m = end_stop_x_m(m, ix)
        self.reset()

    def reset(self, x_m: float = 0.0, theta_rad: float = 0.0) -> None:
        """At rest: the linkage closed at servo angle ``theta_rad``, the ball at ``x_m`` from the beam's centre."""
        mujoco.mj_resetData(self.model, self.data)
        lm.place(self.model, self.data, self.ix, x_m, theta_rad, voltage=0.0, sink_m=self.sink_m)
        self._u_old = 0.0
        self._pushing = False
        self.left_beam = False
        self._update()

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """Advance one control period with ``motor_V`` held; return the new (x m, servo angle rad)."""
        m, d, ix = self.model, self.data, self.ix
        if push_N != 0.0 or self._pushing:
            a = self._alpha          # along the beam's x axis in the world: (cos alpha, 0, -sin alpha)
            d.xfrc_applied[ix.ball_body, 0] = push_N * math.cos(a)
            d.xfrc_applied[ix.ball_body, 2] = -push_N * math.sin(a)
            self._pushing = push_N != 0.0
        nd = self.delay_steps
        if nd:
            d.ctrl[ix.actuator] = self._u_old
            mujoco.mj_step(m, d, nd)
        d.ctrl[ix.actuator] = motor_V
        mujoco.mj_step(m, d, self.n - nd)
        self._u_old = motor_V
        return self._update()

    def _update(self) -> tuple[float, float]:
        s = lm.state5(self.model, self.data, self.ix)
        self._x, self._th, self._alpha = float(s[0]), float(s[2]), float(s[4])
        if abs(self._x) >= self.stop_x_m:
            self.left_beam = True
        return self._x, self._th

    def observe(self) -> tuple[float, float]:
        """(ball position from the beam's centre m, servo load angle rad)."""
        return self._x, self._th

    def extras(self) -> tuple[float]:
        """The values of :attr:`extra_names` now: the beam angle alpha (rad)."""
        return (self._alpha,)

    def full_state(self) -> tuple[float, float, float, float]:
        """``(x, x_dot, theta, theta_dot)``, theta the servo's angle."""
        s = lm.state5(self.model, self.data, self.ix)
        return float(s[0]), float(s[1]), float(s[2]), float(s[3])
