"""The observation and action spaces, with their bounds derived from the rig spec.

Observation ``[x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s), float64:

- ``x``: what the 14-bit analog input can represent through the calibration (a little more
  than the beam's length: the converter's span over the sensor's);
- ``theta``: +-pi/2 (an episode terminates at the beam limit, 30 deg, long before; on a lever-arm
  spec theta is the servo's angle, which stops at its 56 deg);
- the rates: the span of their measurement over one inner period, ``span / dt``: the filtered
  differences are convex mixes of one-period differences over ``dt``, so they cannot leave it.

Action ``[a]``, float32, normalised to [-1, 1]: the motor volts over the scale ``v_max``,
``spec.motor_voltage_limit_V`` (the board's limit times the amplifier's gain: 4.8 V x 5 = 24 V on the
thesis' rig, 10 V x 1 on Quanser's BB01), which every env holds as ``env.unwrapped.v_max``. Every env
(the twin, its vector form, the rig) turns an action into volts the same way, :func:`action_volts`
(``a * v_max`` in float64), and a designed controller's volts into an action by :func:`action_from_volts`
(``V / v_max`` in float64: the round trip gives the volts back within one unit in the last place, 4e-15 V,
far below the 12-bit output's step, so a policy that hands over float64 actions drives the plant exactly
as the controller's own volts would; a float32 action moves them by up to 7e-7 V). The chain applies
the board's limit as the rig does, so an action beyond +-1 is cut there.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

__all__ = ["observation_bounds", "observation_space", "action_space", "action_volts", "action_from_volts"]


def observation_bounds(spec, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    e = spec.electronics
    L = spec.beam.length_m
    gs = e.sensor_amplifier_gain * e.sensor_supply_V
    lsb = 2 * e.board_ai_range_V / (1 << e.board_ai_bits)
    top = ((1 << (e.board_ai_bits - 1)) - 1) * lsb
    c = e.sensor_centre_fraction          # the sensor's mid-beam reading (1/2 of its span; the BB01's 0 V)
    x_lo, x_hi = L * (c - top / gs), L * (c + e.board_ai_range_V / gs)
    span = x_hi - x_lo
    high = np.array([x_hi, span / dt_s, math.pi / 2, math.pi / dt_s])
    low = np.array([x_lo, -span / dt_s, -math.pi / 2, -math.pi / dt_s])
    return low, high


def observation_space(spec, dt_s: float) -> spaces.Box:
    low, high = observation_bounds(spec, dt_s)
    return spaces.Box(low=low, high=high, dtype=np.float64)


def action_space() -> spaces.Box:
    """``Box(-1, 1, (1,), float32)``: volts over ``v_max`` (module docstring)."""
    return spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)


def action_volts(action, v_max: float) -> np.ndarray:
    """The motor volts of an action (any shape; float64): ``action * v_max``."""
    return np.asarray(action, dtype=np.float64) * float(v_max)


def action_from_volts(volts, v_max: float) -> np.ndarray:
    """The action of motor volts (float64, so that :func:`action_volts` gives the volts back): ``volts / v_max``."""
    return np.asarray(volts, dtype=np.float64) / float(v_max)
