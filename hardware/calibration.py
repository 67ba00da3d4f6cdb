"""Calibration of the rig's raw signals: counts to radians, volts to metres, volts to volts.

Pure functions over a frozen :class:`Calibration` built from the rig spec (see the
identification issue for where the spec's numbers come from); the conversions themselves
are :mod:`ballbeam.models.convert`, shared with the twin.

- Beam angle: ``theta = encoder_sign * counts * 2 pi / counts_per_rev`` (Table F.1:
  2 pi / (1000 x 100 x 4) rad per count). The loop sets the encoder's count at start to
  :func:`zero_counts`, the spec's ``electronics.encoder_zero_angle_rad`` in counts: 0 on the
  thesis' rig, whose beam is levelled by hand at that moment (Sec. 6.1.2); on a BB01 the count
  of Quanser's ``THETA_OFF`` (-56 deg, config_bb.m) with the servo at rest, so that theta reads
  the servo's angle from there on, as Quanser's model reads it (encoder gain, then that bias).
- Ball position: ``x = L (c - v / (gain supply))`` (eq. 6.1-6.2 with x from mid-beam; c the
  sensor's mid-beam fraction, ``electronics.sensor_centre_fraction``: 1/2, the BB01's 0).
- Motor command: the controller's motor voltage (model sign: positive turns theta
  positive) becomes the board output ``polarity * V / amplifier_gain`` (:func:`motor_to_board`);
  the rig's wiring has ``polarity = -1`` (Table 6.2: positive board volts turn the beam the
  negative way). The loop conditions ``V / amplifier_gain`` in the model's sign, as the twin's
  chain does, and its safety layer writes ``polarity`` times that
  (:meth:`~ballbeam.hardware.safety.SafetyLayer.send`): the same volts, the condition commuting
  with the sign exactly.

The period (:mod:`~ballbeam.hardware.period`) calibrates its readings with the twin chain's own
``calibrate`` step (:attr:`SafetyLayer.steps <ballbeam.hardware.safety.SafetyLayer.steps>`), the
counts times ``encoder_sign``: the same formula as :func:`counts_to_theta_rad` and
:func:`volts_to_x_m` here, bit for bit (``tests/test_period.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ballbeam.models.convert import board_to_motor_V, counts_to_angle_rad, motor_to_board_V, sensor_volts_to_position_m

__all__ = ["Calibration", "calibration_from_spec", "counts_to_theta_rad", "zero_counts", "volts_to_x_m", "motor_to_board",
           "board_to_motor", "encoder_step_limit_counts"]


@dataclass(frozen=True)
class Calibration:
    """The numbers the bridge needs to turn raw signals into SI units and back (SI units)."""

    counts_per_rev: int
    encoder_sign: int
    beam_length_m: float
    sensor_supply_V: float
    sensor_gain: float
    amplifier_gain: float
    amplifier_max_V: float
    polarity: int
    sensor_centre: float = 0.5     # the sensor's mid-beam reading, a fraction of gain x supply (BB01: 0)
    zero_angle_rad: float = 0.0    # the measured angle where the encoder is zeroed (BB01: THETA_OFF)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def calibration_from_spec(spec, *, encoder_sign: int = 1) -> Calibration:
    """The :class:`Calibration` of the rig of ``spec``.

    ``encoder_sign`` is +1 when the encoder counts up as theta grows (the thesis' rig: its
    Table F.1 factor is positive); the spec has no field for it yet.
    """
    if encoder_sign not in (-1, 1):
        raise ValueError(f"encoder_sign must be -1 or +1, got {encoder_sign!r}")
    e = spec.electronics
    return Calibration(counts_per_rev=spec.counts_per_rev, encoder_sign=int(encoder_sign),
                       beam_length_m=spec.beam.length_m, sensor_supply_V=e.sensor_supply_V,
                       sensor_gain=e.sensor_amplifier_gain, amplifier_gain=e.amplifier_gain,
                       amplifier_max_V=e.amplifier_max_V, polarity=int(spec.motor_friction.polarity),
                       sensor_centre=e.sensor_centre_fraction, zero_angle_rad=e.encoder_zero_angle_rad)


def counts_to_theta_rad(cal: Calibration, counts: float) -> float:
    """Beam angle (rad) from encoder counts since the zero."""
    return counts_to_angle_rad(counts, cal.counts_per_rev, cal.encoder_sign)


def zero_counts(cal: Calibration) -> int:
    """The count the encoder is set to at its zero position: the zero angle in counts, to the nearest one."""
    return int(round(cal.zero_angle_rad * cal.counts_per_rev / (2.0 * math.pi) * cal.encoder_sign))


def volts_to_x_m(cal: Calibration, ai_V: float) -> float:
    """Ball position from mid-beam (m) from the position sensor's analog-input volts."""
    return sensor_volts_to_position_m(ai_V, cal.beam_length_m, cal.sensor_supply_V, cal.sensor_gain, cal.sensor_centre)


def motor_to_board(cal: Calibration, motor_V: float) -> float:
    """Board output (V) that puts ``motor_V`` (model sign) on the motor: polarity / gain."""
    return motor_to_board_V(motor_V, cal.amplifier_gain, cal.polarity)


def board_to_motor(cal: Calibration, board_V: float) -> float:
    """Motor voltage (model sign, V) a board output gives: gain, polarity, the amplifier's rail."""
    return board_to_motor_V(board_V, cal.amplifier_gain, cal.amplifier_max_V, cal.polarity)


def encoder_step_limit_counts(spec, dt_s: float, margin: float = 2.0) -> int:
    """Largest encoder change in one period the beam can make, times ``margin``, plus 2 counts.

    The beam cannot turn faster than the motor's maximum output speed (Table C.1: 50 rpm,
    ``spec.motor.max_speed_rad_s``); a larger step between two samples is a glitch (a
    loose connector, a counter reset), not motion.
    """
    per_rad = spec.counts_per_rev / (2.0 * math.pi)
    return int(math.ceil(margin * spec.motor.max_speed_rad_s * dt_s * per_rad)) + 2
