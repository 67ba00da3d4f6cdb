"""Hard limits: the part of the rig's safety case that no spec, overlay or option may widen silently.

The built-in spec of the same rig holds the ceiling of every limit the safety layer enforces:
``models/rig_spec.toml`` (``thesis``) for a spec of the direct layout, ``models/bb01_spec.toml``
(``bb01``) for one of the lever-arm layout (:attr:`~ballbeam.models.spec.RigSpec.builtin_name`).
For the thesis' rig:

===============================  ===========  =========================================
limit                            default      source (rig spec)
===============================  ===========  =========================================
electronics.board_command_limit_V  4.8 V      App. F.4.2: 4.8 V x gain 5 = 24 V
limits.beam_angle_rad            pi/6 rad     Table 3.1: +-30 deg
limits.ball_travel_m             0.35 m       Table 3.1
motor.rated_voltage_V            24 V         Table C.1
electronics.amplifier_max_V      24 V         Table F.2
electronics.amplifier_max_current_A 5 A       Table F.2
motor.peak_current_A             2.1 A        Table C.1
===============================  ===========  =========================================

For the BB01 (``bb01_spec.toml``): board 10 V x gain 1 = the 10 V of the EE222 saturation,
beam 2.8 deg (the servo's 56 deg through the lever), ball 0.19 m, the VoltPAQ's 24 V and 4 A,
and the servo's load angle (what its encoder measures) ``lever_arm.servo_angle_limit_rad``, 56 deg.

A spec or option may lower any of them freely. Raising one beyond the built-in spec's value
needs ``accept=True`` (``ballbeam rig run --accept-spec-limits``). Even then the board limit
times the amplifier gain may not exceed the motor's rated voltage nor the amplifier's rail,
each the lower of the built-in spec's and the spec's, with the gain taken as the larger of the
built-in rig's and the spec's: an overlay that lowers the gain, or raises the rated voltage
and the rail with the board limit, cannot open a loophole.

The calibration is part of the same case (:data:`CALIBRATION_FIELDS`): the stop limits are
enforced in raw units (encoder counts, sensor volts, counts per period), computed from the
encoder's lines and decoding, the gear ratio, the sensor's calibration, the encoder's zero and
the motor's top speed. An overlay that changed one of them would move the stops on the real
rig while the log still said the limits held (``encoder_lines = 10000`` on the thesis' rig lets
the beam turn 104 deg while the log says 10.4 deg), so *changing* one, either way, needs the
acknowledgement too.

The watchdog is part of the same case: a timeout of 0 (no watchdog) or above
:data:`MAX_WATCHDOG_S` needs the acknowledgement too.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ballbeam.models.spec import SpecError

__all__ = ["LimitError", "HardLimits", "check_hard_limits", "ceiling_spec", "MAX_WATCHDOG_S", "CEILING_FIELDS",
           "LEVER_CEILING_FIELDS", "CALIBRATION_FIELDS"]

#: the longest watchdog timeout allowed without the acknowledgement (s): the issue's 0.1 s, i.e.
#: 100 periods at 1 kHz, within which the board puts its outputs to 0 V by itself
MAX_WATCHDOG_S = 0.1

#: fields whose default-spec value is a ceiling (section.field)
CEILING_FIELDS = ("electronics.board_command_limit_V", "limits.beam_angle_rad", "limits.ball_travel_m",
                  "motor.rated_voltage_V", "electronics.amplifier_max_V", "electronics.amplifier_max_current_A",
                  "motor.peak_current_A")
#: the lever-arm layout's further ceilings: the servo's load angle, which its encoder measures
LEVER_CEILING_FIELDS = ("lever_arm.servo_angle_limit_rad",)
#: fields the stop limits are computed from in raw units (calibration.py, safety.py): changing one
#: either way needs the acknowledgement
CALIBRATION_FIELDS = ("motor.encoder_lines", "motor.encoder_decoding", "motor.gear_ratio", "motor.max_speed_rad_s",
                      "electronics.encoder_zero_angle_rad", "electronics.sensor_supply_V",
                      "electronics.sensor_amplifier_gain", "electronics.sensor_centre_fraction", "beam.length_m")


class LimitError(SpecError):
    """A spec or option asks for more than the rig's hard limits allow (one line, exit 2)."""


@dataclass(frozen=True)
class HardLimits:
    """The limits in force for one run (SI units), as printed before it and logged with it."""

    board_command_limit_V: float
    motor_command_limit_V: float     # board limit x the larger amplifier gain
    beam_angle_rad: float
    ball_travel_m: float
    motor_rated_voltage_V: float
    watchdog_timeout_s: float
    accepted: bool                   # --accept-spec-limits was given
    widened: tuple[str, ...]         # fields above the built-in spec's, and calibration changed (accepted only)
    ceiling: str = "thesis"          # the built-in spec whose values are the ceilings
    servo_angle_rad: float | None = None   # lever-arm layout: the servo's load-angle limit (the encoder's)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["widened"] = list(self.widened)
        return d

    def describe(self) -> str:
        wd = f"{self.watchdog_timeout_s * 1e3:g} ms" if self.watchdog_timeout_s > 0 else "OFF"
        servo = "" if self.servo_angle_rad is None else f"servo +-{math.degrees(self.servo_angle_rad):.1f} deg, "
        s = (f"limits in force: board +-{self.board_command_limit_V:g} V (motor +-{self.motor_command_limit_V:g} V), "
             f"{servo}beam +-{math.degrees(self.beam_angle_rad):.1f} deg, ball +-{self.ball_travel_m:g} m, watchdog {wd}")
        if self.widened:
            s += f"; WIDENED with --accept-spec-limits: {', '.join(self.widened)}"
        return s


def _get(spec, dotted: str) -> float:
    sec, name = dotted.split(".")
    return float(getattr(getattr(spec, sec), name))


def ceiling_spec(spec):
    """The built-in spec of the same rig as ``spec`` (its layout's, :attr:`RigSpec.builtin_name`): the ceilings."""
    from ballbeam.models.spec import load_spec
    return load_spec(spec.builtin_name)


def check_hard_limits(spec, *, watchdog_timeout_s: float, accept: bool = False, default=None,
                      real_board: bool = True) -> HardLimits:
    """The :class:`HardLimits` of a run of ``spec``; :class:`LimitError` when it asks for too much.

    Parameters
    ----------
    spec : RigSpec
    watchdog_timeout_s : float
        The board watchdog's timeout (0: none).
    accept : bool
        The user's acknowledgement (``--accept-spec-limits``) that widened limits are meant.
    default : RigSpec, optional
        The spec whose values are the ceilings; default the built-in spec of the same rig
        (:func:`ceiling_spec`: ``thesis`` for the direct layout, ``bb01`` for the lever-arm one).
    real_board : bool
        False for a simulated board, which has no watchdog: the watchdog clauses do not apply.
    """
    if default is None:
        default = ceiling_spec(spec)
    if default.layout != spec.layout:
        raise LimitError(f"{spec.source}: a {spec.layout} rig's limits cannot be checked against the "
                         f"{default.layout} rig's ({default.source})")
    wd = float(watchdog_timeout_s)
    if not (math.isfinite(wd) and wd >= 0):
        raise LimitError(f"watchdog timeout must be a non-negative number of seconds, got {watchdog_timeout_s!r}")
    widened = []
    lever = spec.layout == "lever_arm"
    for f in CEILING_FIELDS + (LEVER_CEILING_FIELDS if lever else ()):
        v, ceiling = _get(spec, f), _get(default, f)
        if v > ceiling * (1 + 1e-12):
            widened.append(f"{f} {v:g} > {ceiling:g}")
    if widened and not accept:
        raise LimitError(f"the spec widens the rig's hard limits ({'; '.join(widened)}); lower them, or give "
                         f"--accept-spec-limits if the rig really allows it")
    changed = []
    for f in CALIBRATION_FIELDS:
        v, built = _get(spec, f), _get(default, f)
        if abs(v - built) > 1e-12 * max(abs(v), abs(built), 1e-300):
            changed.append(f"{f} {v:g} (built-in {built:g})")
    if changed and not accept:
        raise LimitError(f"the spec changes the calibration the stop limits are computed from ({'; '.join(changed)}); "
                         f"a real rig would then stop elsewhere than the log says: give --accept-spec-limits if this "
                         f"calibration is the rig's")
    widened += changed
    if wd == 0 and not accept and real_board:
        raise LimitError("--watchdog-ms 0 runs without the board's watchdog: give --accept-spec-limits to mean it")
    if wd > MAX_WATCHDOG_S and not accept and real_board:
        raise LimitError(f"a watchdog timeout of {wd * 1e3:g} ms is longer than {MAX_WATCHDOG_S * 1e3:g} ms: "
                         f"give --accept-spec-limits to mean it")
    e, d = spec.electronics, default.electronics
    gain = max(float(d.amplifier_gain), float(e.amplifier_gain))
    board = float(e.board_command_limit_V)
    rated = min(float(spec.motor.rated_voltage_V), float(default.motor.rated_voltage_V), float(e.amplifier_max_V),
                float(d.amplifier_max_V))
    if board * gain > rated * (1 + 1e-12):
        raise LimitError(f"board limit {board:g} V x amplifier gain {gain:g} = {board * gain:g} V is above the motor's "
                         f"rated {rated:g} V (the lower of the built-in {default.builtin_name} spec's and this spec's "
                         f"rating and rail, with the larger gain), even with --accept-spec-limits")
    return HardLimits(board_command_limit_V=board, motor_command_limit_V=board * gain,
                      beam_angle_rad=float(spec.limits.beam_angle_rad), ball_travel_m=float(spec.limits.ball_travel_m),
                      motor_rated_voltage_V=float(spec.motor.rated_voltage_V), watchdog_timeout_s=wd,
                      accepted=bool(accept), widened=tuple(widened), ceiling=getattr(default, "builtin_name", "thesis"),
                      servo_angle_rad=float(spec.lever_arm.servo_angle_limit_rad) if lever else None)
