"""Pure conversions between the rig's physical quantities and its board's raw signals.

Used by the twin's signal chain (:mod:`ballbeam.models.chain`, which holds the converters) and by the hardware bridge alike, so the twin sees the
numbers the board will see. All functions are pure; their arguments carry their units.

Conventions (rig-facts, Sec. 6.1, App. F):

- Encoder: ``counts_per_rev`` counts per output revolution, zero where the beam was at
  start (levelled by hand); ``theta = sign * counts * 2 pi / counts_per_rev``.
- Position sensor: one rail fed with ``supply_V``; the return reads
  ``(L - X) / L * supply_V`` with ``X = x + L/2`` the distance from the grounded end
  (eq. 6.1), times the sensor amplifier's gain; so ``x = L/2 - v L / (gain supply_V)``.
- Motor command: the board's analog output times the amplifier gain is the motor voltage;
  ``polarity`` maps the model's positive voltage (positive torque on theta) to the wiring.
"""

from __future__ import annotations

import math

__all__ = [
    "counts_to_angle_rad", "angle_to_counts", "sensor_volts_to_position_m", "position_to_sensor_volts",
    "motor_to_board_V", "board_to_motor_V", "clip", "first_order_alpha",
]


def clip(v: float, limit: float) -> float:
    """v limited to [-limit, limit]; NaN comes back as 0.0."""
    if v != v:  # NaN
        return 0.0
    return limit if v > limit else (-limit if v < -limit else v)


def counts_to_angle_rad(counts: int, counts_per_rev: int, sign: int = 1) -> float:
    """Beam angle (rad) from encoder counts (Table F.1: 2 pi / 400000 rad per count)."""
    return sign * counts * (2.0 * math.pi / counts_per_rev)


def angle_to_counts(angle_rad: float, counts_per_rev: int, sign: int = 1) -> int:
    """Encoder counts for a beam angle relative to the start position (rounded to a count)."""
    return int(math.floor(sign * angle_rad * counts_per_rev / (2.0 * math.pi) + 0.5))


def position_to_sensor_volts(x_m: float, length_m: float, supply_V: float, gain: float = 1.0,
                             centre: float = 0.5) -> float:
    """Sensor voltage for a ball at ``x_m`` from mid-beam (eq. 6.1 with X = x + L/2); ``centre``: the
    reading at mid-beam as a fraction of ``gain supply_V`` (``electronics.sensor_centre_fraction``:
    1/2 on the thesis' divider, 0 on the BB01)."""
    return gain * supply_V * (centre - x_m / length_m)


def sensor_volts_to_position_m(v: float, length_m: float, supply_V: float, gain: float = 1.0,
                               centre: float = 0.5) -> float:
    """Ball position from mid-beam (m) from the sensor voltage (eq. 6.2 with X = x + L/2); ``centre``
    as in :func:`position_to_sensor_volts`."""
    return length_m * (centre - v / (gain * supply_V))


def motor_to_board_V(motor_V: float, amplifier_gain: float, polarity: int = 1) -> float:
    """The board output that makes the amplifier put ``motor_V`` (model sign) on the motor."""
    return polarity * motor_V / amplifier_gain


def board_to_motor_V(board_V: float, amplifier_gain: float, amplifier_max_V: float, polarity: int = 1) -> float:
    """The motor voltage (model sign) for a board output: gain, then the amplifier's rail."""
    return clip(polarity * board_V * amplifier_gain, amplifier_max_V)


def first_order_alpha(cutoff_Hz: float, dt_s: float) -> float:
    """Coefficient a of the ZOH-exact first-order low-pass ``y += (1 - a) (u - y)``."""
    return math.exp(-2.0 * math.pi * cutoff_Hz * dt_s)
