"""The observation and action spaces, with their bounds derived from the rig spec.

Observation ``[x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s), float64:

- ``x``: what the 14-bit analog input can represent through the calibration (a little more
  than the beam's length: the converter's span over the sensor's);
- ``theta``: +-pi/2 (an episode terminates at the beam limit, 30 deg, long before; on a lever-arm
  spec theta is the servo's angle, which stops at its 56 deg);
- the rates: the span of their measurement over one inner period, ``span / dt``: the filtered
  differences are convex mixes of one-period differences over ``dt``, so they cannot leave it.

Action: motor volts in +-``spec.motor_voltage_limit_V`` (24 V: the board's 4.8 V limit times
the amplifier's gain); the chain applies the limit as the rig does, so larger values are cut.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

__all__ = ["observation_bounds", "observation_space", "action_space"]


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


def action_space(v_max: float) -> spaces.Box:
    return spaces.Box(low=-v_max, high=v_max, shape=(1,), dtype=np.float64)
