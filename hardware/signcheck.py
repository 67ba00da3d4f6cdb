"""The sign check: before the first closed loop, a short, low open-loop pulse through the safety layer.

A spec whose polarity is the wrong way round for the rig's wiring (``motor_friction.polarity``,
or an encoder counting the other way, ``--encoder-sign``) makes the first closed-loop run positive
feedback. :func:`sign_check` puts a pulse of ``+pulse_V`` then ``-pulse_V`` motor volts (model
sign: positive volts raise theta) on the motor through a :class:`~ballbeam.hardware.tick.Ticker`
(the loop's period, its safety layer's board limit, stop limits and low-pass; no soft start, the
pulse being low already; no ball limit, the ball being off the beam: a BB01's ball at rest would lie
beyond it, and a resistive wire's sensor with no ball reads anything), each for ``pulse_s``, then
0 V for as long, and compares how theta moved: the change during the positive half minus the change
during the negative half must be positive. The difference of the two halves cancels a drift that is not the pulse's (the BB01's
servo sagging under the beam's weight at low volts). Too little motion either way is no answer
(the amplifier off, say): ``no_motion``.

The default pulse is an eighth of the motor's voltage limit (3 V on the thesis' rig, beyond its
1.4 V friction dead zone; 1.25 V on the BB01, against its 0.37 V that holds the beam) for 50 ms
each way; the motion needed is 5 encoder counts or 0.05 deg, whichever is larger. On a mismatch the
way out is 0 V, and :class:`SignCheckError` says in one line which spec field to look at.

The board stays open and is left disarmed (0 V, clock and watchdog off: the ticker's pause), with
the encoder at the count it was set to at the start, so the run that follows keeps that zero.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .board import BoardError
from .loop_types import LoopOptions

__all__ = ["SignCheck", "SignCheckError", "sign_check", "PULSE_FRACTION", "PULSE_S"]

#: the pulse's height, a fraction of the spec's motor voltage limit
PULSE_FRACTION = 0.125
#: each half of the pulse (s)
PULSE_S = 0.05


class SignCheckError(BoardError):
    """The sign check found the spec's polarity the wrong way round (one line, naming the field)."""


@dataclass(frozen=True)
class SignCheck:
    """What the sign check saw (SI units)."""

    result: str                 #: pass, mismatch, no_motion or stopped (the safety layer tripped)
    pulse_V: float              #: the pulse's height in motor volts (model sign)
    rise_rad: float             #: theta's change over the positive half
    fall_rad: float             #: theta's change over the negative half
    needed_rad: float           #: the least net motion that counts as an answer
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.result == "pass"

    @property
    def net_rad(self) -> float:
        return self.rise_rad - self.fall_rad

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["net_rad"] = self.net_rad
        return d

    def message(self, spec) -> str:
        """One line for the user."""
        deg = math.degrees
        if self.result == "pass":
            return (f"sign check passed: +-{self.pulse_V:g} V moved theta {deg(self.rise_rad):+.3f} / "
                    f"{deg(self.fall_rad):+.3f} deg")
        if self.result == "mismatch":
            return (f"sign check failed: a +{self.pulse_V:g} V pulse (model sign: it should raise theta) moved theta "
                    f"{deg(self.rise_rad):+.3f} deg and the -{self.pulse_V:g} V pulse {deg(self.fall_rad):+.3f} deg: "
                    f"motor_friction.polarity ({spec.motor_friction.polarity:+d} in {spec.source}) is the wrong way "
                    f"round for this rig's wiring, or its encoder counts the other way (--encoder-sign); "
                    f"the motor is at 0 V")
        if self.result == "no_motion":
            return (f"sign check: +-{self.pulse_V:g} V moved theta only {deg(self.net_rad):+.4f} deg net (needed "
                    f"{deg(self.needed_rad):.3f}): is the amplifier on? The motor is at 0 V")
        return f"sign check stopped: {self.detail}; the motor is at 0 V"


def sign_check(board, spec, dt_s: float, options: LoopOptions | None = None, *, request: dict | None = None,
               beat: list | None = None, pulse_fraction: float = PULSE_FRACTION, pulse_s: float = PULSE_S,
               zero_encoder: bool = True) -> SignCheck:
    """Pulse the motor both ways and compare theta's motion with the spec's polarity (module docstring).

    ``options`` are the run's (its limits, deadline, watchdog, clock); the check's own are no log and no
    soft start. ``request`` and ``beat`` are the supervisor's (a signal stops the check at its next period).
    """
    from . import calibration as calib
    from .tick import Ticker

    o = options if options is not None else LoopOptions()
    o = dataclasses.replace(o, ramp_s=0.0, log_path=None, dry_run=False)
    t = Ticker(board, spec, dt_s, o, request=request, beat=beat)
    t.safety.ball_limit = False     # the ball is not on the beam yet (docs/rig.md); every other limit holds
    v = float(pulse_fraction) * float(spec.motor_voltage_limit_V)
    n = max(2, int(round(pulse_s / dt_s)))
    needed = max(5 * spec.rad_per_count, math.radians(0.05))
    thetas: list[float] = []
    try:
        t.start(zero_encoder=zero_encoder)
        for u in (0.0, v, -v, 0.0):
            count = 1 if u == 0.0 and not thetas else n
            for _ in range(count):
                s = t.tick()
                t.send(u if s.ok else 0.0)
                if t.tripped:
                    break
            if t.tripped:
                break
            thetas.append(calib.counts_to_theta_rad(t.cal, s.counts) if math.isfinite(s.counts) else math.nan)
    finally:
        errors = t.pause()
    if t.tripped:
        return SignCheck("stopped", v, math.nan, math.nan, needed, f"{t.tripped} ({t.safety.detail})")
    if errors:
        return SignCheck("stopped", v, math.nan, math.nan, needed, "; ".join(errors))
    rise, fall = thetas[1] - thetas[0], thetas[2] - thetas[1]
    net = rise - fall
    if abs(net) < needed:
        return SignCheck("no_motion", v, rise, fall, needed)
    return SignCheck("pass" if net > 0 else "mismatch", v, rise, fall, needed)
