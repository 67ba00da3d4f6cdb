"""The grey box with the friction as a plant: the model ``identify --friction`` fits, for its closed-loop fit.

The free-run fit of a closed-loop log re-simulates the whole loop (the run's controller, the signal chain, the
logged reference and excitation) with the identified plant. With the friction that plant is the grey box's
model as it was fitted, not its linearisation:

* the beam row of :mod:`~ballbeam.control.identify.friction` (:class:`~.friction.BeamRow`: the exact
  zero-order-hold map over a sample with the armature's L/R lag, the Coulomb torque as an implicit constraint),
  driven by ``M g x cos(theta)`` of the ball at the sample's start, as in its fit;
* the ball row in the exact form the ball block is fitted in, ``rf x'' = g sin(theta) + x theta'^2 - c theta''
  - c_rr g sign(x')``, with ``theta''`` the beam's mean acceleration over the sample and the rolling resistance as
  an implicit constraint (as much as stops the ball within the sample, at most ``c_rr g``), semi-implicit Euler
  at the sample (the ball's time scales are 100x longer).

Left linear, a 20 s free run on a log whose beam swings to 20 deg loses several points of fit to ``sin(theta)``,
``x theta'^2`` and the rolling resistance it does not have, though the parameters are right.
"""

from __future__ import annotations

import math
from typing import Mapping

from .friction import BeamRow, _constants

__all__ = ["GreyPlant"]


class GreyPlant:
    """The identified grey box with its friction, stepped one control period at a time (a plant of
    :class:`~ballbeam.control.closed_loop.ChainedPlant`).

    ``parameters``: the grey box's (``IdentificationResult.parameters`` of ``identify --friction``);
    ``spec``: the known constants (g, M, Ke, L/R); ``x0``: (x, x', theta, theta') at the start.
    """

    def __init__(self, parameters: Mapping[str, float], spec, dt_s: float, x0=None):
        p = dict(parameters)
        k = _constants(spec)
        self.dt = float(dt_s)
        self.row = BeamRow(p, k, self.dt)
        self.g = k["g"]
        self.rf = float(p["rolling_factor"])
        self.c = float(p.get("coupling_length_m", 0.0))
        self.crr_g = float(p.get("rolling_resistance_coefficient", 0.0)) * self.g
        self.x0 = [0.0] * 4 if x0 is None else [float(v) for v in x0]
        self._th, self._w = [0.0], [0.0]
        self.reset()

    def reset(self, *_ignored) -> None:
        x, xd, th, w = self.x0
        self.x, self.xd = x, xd
        self.beam = self.row.initial(th, w, 0.0)

    def observe(self) -> tuple[float, float]:
        return self.x, self.beam[0]

    def step(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        th0, w0 = self.beam[0], self.beam[1]
        x, xd, dt = self.x, self.xd, self.dt
        self.beam = self.row.run(self.beam, [motor_V], [x * math.cos(th0)], self._th, self._w)
        th, w = self.beam[0], self.beam[1]
        acc = self.g * math.sin(th) + x * w * w - self.c * (w - w0) / dt
        if self.crr_g > 0.0:
            stop = self.rf * xd / dt + acc
            acc -= self.crr_g if stop > self.crr_g else (-self.crr_g if stop < -self.crr_g else stop)
        xd += dt * acc / self.rf
        self.x, self.xd = x + dt * xd, xd
        return self.x, th
