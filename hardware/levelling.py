"""Levelling: bring the beam to level and hold it there through the safety layer, before the ball is on it.

A BB01's encoder is zeroed where Quanser's code zeroes it, at rest with the arm down
(``electronics.encoder_zero_angle_rad``, ``THETA_OFF`` = -56 deg), where its beam tilts and a ball
on it lies at the low end, beyond the 0.19 m travel limit. So a real BB01's run levels first
(:func:`levels_before_run`), and the ball is placed on the level beam and confirmed by the person
before the closed loop starts. The Gymnasium rig env holds the beam level between episodes with the
same law. The pieces, each shared by ``rig run`` (:func:`~ballbeam.hardware.loop.run_loop`) and the
rig env (:mod:`ballbeam.gym.rig`):

- :class:`Leveller`, the law (motor volts, model sign): a setpoint that moves from where the beam
  is to level at ``rate_rad_s`` (the levelling's soft start: the beam rises gently, however far
  from level it starts), a P loop on it (the PID cascade's inner beam-angle gain,
  :func:`levelling_gain_V_per_rad`, its pole at 10 rad/s), the voltage that holds the level beam
  (:func:`levelling_offset_V`: gravity through the lever, 0 on the thesis' balanced beam) and on a
  lever-arm rig an integral (its zero at ``integral_rad_s``) that finds the voltage the rig really
  needs, whatever the model says; the command capped at ``command_fraction`` of the motor's
  voltage limit (the integral held while capped). It counts as level once the setpoint is level
  and the beam within ``tolerance_rad`` for ``hold_s``;
- :func:`hold_until_level` and :func:`hold_while_placing`, the periods of the hold: each reads
  one period (the board's read, the watchdog reloaded, every check of the safety layer) and
  writes the law's command through the safety layer; the second runs until a person confirms
  that the ball is placed (:class:`Placing`: the confirmation runs on a thread of its own, so the
  board's thread keeps holding and reloading the watchdog, and the supervisor's main thread keeps
  watching the signals and hung calls);
- :func:`level_and_place`, ``rig run``'s sequence on the loop's own period: the ball limit off
  (the ball is not on the beam yet; every other limit on), level, hold while the person places the
  ball, then the ball limit on and the loop's soft start restarted from the hold's output.

Every way out is the caller's one shutdown: the safety layer trips on a stop signal at the next
period, on any limit, on a board error; the levelling then returns and the caller goes out at 0 V
with the board closed.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

__all__ = ["LevelOptions", "LevelStart", "Leveller", "Placing", "LevelOutcome", "levelling_gain_V_per_rad",
           "levelling_offset_V", "levels_before_run", "holds_while_placing", "hold_until_level",
           "hold_while_placing", "level_and_place", "ask_on_terminal", "LEVEL_POLE_RAD_S"]

#: the levelling loop's slow pole (rad/s): the PID cascade's inner loop's default
LEVEL_POLE_RAD_S = 10.0


def levelling_gain_V_per_rad(spec) -> float:
    """The P gain of the levelling hold (motor volts per radian): the PID cascade's inner beam-angle
    P loop (``control.runtime.design_cascade``, its slow pole at :data:`LEVEL_POLE_RAD_S`); on a
    lever-arm spec the same pole on the servo row of its model (``control.lever_arm.physical_model``)."""
    from ballbeam.control.runtime import angle_loop_gain, design_cascade
    if spec.layout == "lever_arm":
        from ballbeam.control.lever_arm import physical_model
        lm = physical_model(spec)
        return float(angle_loop_gain(lm.A[3, 3], lm.B[3, 0], LEVEL_POLE_RAD_S))
    return float(design_cascade(spec, inner_pole_rad_s=LEVEL_POLE_RAD_S).kp_inner)


def levelling_offset_V(spec) -> float:
    """The motor voltage that holds the level beam with nothing moving, by the model: 0 on the thesis'
    balanced beam, gravity's torque through the lever on a lever-arm rig (``control.lever_arm.hold_voltage_V``)."""
    if spec.layout == "lever_arm":
        from ballbeam.control.lever_arm import hold_voltage_V
        return float(hold_voltage_V(spec))
    return 0.0


def levels_before_run(spec, real_board: bool) -> bool:
    """Whether ``rig run`` levels the beam and waits for the ball before its closed loop: on a real
    board of a lever-arm rig (a BB01, whose encoder is zeroed at rest with the beam tilted and the
    ball, if on it, at the low end). The virtual board's plant starts level with its ball where the
    scenario puts it (``rig run`` reproduces ``simulate`` there, sample for sample); the thesis'
    beam is levelled by hand before the run and its encoder zeroed there (Sec. 6.1.2)."""
    return bool(real_board) and getattr(spec, "layout", "direct") == "lever_arm"


def holds_while_placing(spec) -> bool:
    """Whether the beam is held level (the watchdog reloaded every period) while a person places the
    ball, rather than left at 0 V with the watchdog off: on a lever-arm rig, whose beam falls back to
    rest at 0 V (the ball placed then would roll to the low end, and the loop would start by lifting
    the beam under it); the thesis' balanced beam stays where it is at 0 V."""
    return getattr(spec, "layout", "direct") == "lever_arm"


@dataclass(frozen=True)
class LevelOptions:
    """The levelling hold's settings (SI units).

    rate_rad_s : how fast the setpoint moves from where the beam is to level (a BB01 at rest: 56 deg
        in 3.9 s)
    tolerance_rad : the beam counts as level within this of the level angle (the encoder's 0)
    hold_s : ... for this long
    timeout_s : a beam not level this long after the start stops the run (``not_level``)
    max_lag_rad : a beam this far behind the moving setpoint on its way to level stops it too (it is not
        following: the amplifier off, the polarity the wrong way round with the sign check skipped, the
        beam blocked); the law's own lag is the model's hold error over its gain (8 deg on a BB01 whose
        hold is the model's the wrong way round) until the integral has found it
    integral_rad_s : the integral's zero on a lever-arm rig (the thesis' beam has none: nothing steady
        to hold, and an integral would hunt against the motor's friction)
    command_fraction : the command's cap, a fraction of the motor's voltage limit
    """

    rate_rad_s: float = 0.25
    tolerance_rad: float = math.radians(1.0)
    hold_s: float = 0.3
    timeout_s: float = 20.0
    max_lag_rad: float = math.radians(15.0)
    integral_rad_s: float = 1.0
    command_fraction: float = 0.25

    def __post_init__(self):
        for name in ("rate_rad_s", "tolerance_rad", "hold_s", "timeout_s", "max_lag_rad", "command_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if not (math.isfinite(self.integral_rad_s) and self.integral_rad_s >= 0):
            raise ValueError(f"integral_rad_s must be non-negative, got {self.integral_rad_s!r}")
        if self.command_fraction > 1:
            raise ValueError(f"command_fraction must be at most 1, got {self.command_fraction!r}")


@dataclass(frozen=True)
class LevelStart:
    """``rig run``'s levelled start (:attr:`LoopOptions.level <ballbeam.hardware.loop_types.LoopOptions.level>`).

    options : the hold's settings
    placing : called on a thread of its own once the beam is level; returns when the ball is placed
        (True, or None) or the person gave up (False: the run stops, ``not_placed``). None: the ball
        is where it should be already (``rig run --ball-placed``), the loop starts once level.
    say : gets the lines for the person (the beam is level, and what it holds); None: silent
    """

    options: LevelOptions = LevelOptions()
    placing: Callable[[], object] | None = None
    say: Callable[[str], None] | None = None


class Leveller:
    """The levelling law (module docstring), motor volts in the model's sign (positive raises theta)."""

    def __init__(self, spec, dt_s: float, options: LevelOptions | None = None):
        o = options if options is not None else LevelOptions()
        self.options, self.dt_s = o, float(dt_s)
        self.k_V_per_rad = levelling_gain_V_per_rad(spec)
        self.offset_V = levelling_offset_V(spec)
        wi = o.integral_rad_s if spec.layout == "lever_arm" else 0.0
        self.ki_V_per_rad_s = self.k_V_per_rad * wi
        self.cap_V = o.command_fraction * float(spec.motor_voltage_limit_V)
        self.step_rad = o.rate_rad_s * self.dt_s
        self.n_hold = max(1, int(round(o.hold_s / self.dt_s)))
        self.reset()

    def reset(self) -> None:
        """The setpoint starts again where the next reading puts the beam; the integral at the model's hold."""
        self.target_rad: float | None = None
        self.hold_V = self.offset_V
        self.level_run = 0
        self.lag_rad = 0.0                 # the largest lag behind the setpoint since the reset

    @property
    def lagging(self) -> bool:
        """The beam has fallen further behind the setpoint than ``max_lag_rad``."""
        return self.lag_rad > self.options.max_lag_rad

    @property
    def level(self) -> bool:
        """The setpoint is level and the beam has been within tolerance of it for ``hold_s``."""
        return self.target_rad == 0.0 and self.level_run >= self.n_hold

    def command(self, theta_rad: float) -> float:
        """The motor volts for this period's reading (0 for a non-finite one); advances the setpoint,
        the integral and the level count."""
        if not math.isfinite(theta_rad):
            self.level_run = 0
            return 0.0
        t = theta_rad if self.target_rad is None else self.target_rad
        t = 0.0 if abs(t) <= self.step_rad else t - math.copysign(self.step_rad, t)
        self.target_rad = t
        self.level_run = self.level_run + 1 if (t == 0.0 and abs(theta_rad) <= self.options.tolerance_rad) else 0
        e = t - theta_rad
        if abs(e) > self.lag_rad:
            self.lag_rad = abs(e)
        u = self.hold_V + self.k_V_per_rad * e
        cap = self.cap_V
        if -cap < u < cap or (u > 0) != (e > 0):     # no wind-up while capped
            self.hold_V += self.ki_V_per_rad_s * self.dt_s * e
        return min(cap, max(-cap, u))


class Placing:
    """A person's confirmation that the ball is placed, run on a thread of its own (module docstring)."""

    def __init__(self, confirm: Callable[[], object] | None):
        self.confirm = confirm
        self.state: bool | None = None        # None: waiting; True: placed; False: given up
        self.error: BaseException | None = None
        self.t_start = self.t_end = None

    def start(self) -> None:
        self.t_start = time.monotonic()
        if self.confirm is None:
            self._done(True)
            return

        def run():
            try:
                self._done(self.confirm() is not False)
            except BaseException as exc:  # noqa: BLE001 - a failing prompt is a refusal, reported by the caller
                self.error = exc
                self._done(False)
        threading.Thread(target=run, name="ballbeam-placing", daemon=True).start()

    def _done(self, ok: bool) -> None:
        self.t_end = time.monotonic()
        self.state = ok

    @property
    def wait_s(self) -> float:
        if self.t_start is None:
            return 0.0
        return (self.t_end if self.t_end is not None else time.monotonic()) - self.t_start


def hold_until_level(leveller: Leveller, read: Callable[[], float | None], write: Callable[[float], object], *,
                     min_periods: int = 0, max_periods: int, until: Callable[[], bool] | None = None,
                     first: float | None = None) -> str:
    """Hold the beam by the law until it is level, ``min_periods`` periods have been read, and ``until()``
    (when given) says so too. ``read()`` serves one period and returns its theta (None once the safety
    layer has tripped); ``write(motor_V)`` sends the command through the safety layer. It starts with a
    read (or with ``first``, the theta of a period read already and not yet written) and ends, when level,
    with one (that period keeps the previous command). Returns ``level``, ``tripped``, ``lagging`` (the
    beam is not following: :attr:`Leveller.lagging`) or ``timeout`` (after ``max_periods`` periods)."""
    th = read() if first is None else first
    n = 1
    while True:
        if th is None:
            return "tripped"
        u = leveller.command(th)
        if leveller.lagging:
            return "lagging"
        if n >= min_periods and leveller.level and (until is None or until()):
            return "level"
        if n >= max_periods:
            return "timeout"
        write(u)
        th = read()
        n += 1


def hold_while_placing(leveller: Leveller, read, write, placing: Placing, *, first: float | None = None) -> str:
    """Hold the beam level while the person places the ball (no time limit: a stop signal, a limit or a
    board error ends it); ``read``, ``write`` and ``first`` as :func:`hold_until_level`'s. Returns
    ``placed``, ``not_placed`` or ``tripped``."""
    placing.start()
    th = read() if first is None else first
    while True:
        if th is None:
            return "tripped"
        st = placing.state
        if st is not None:
            return "placed" if st else "not_placed"
        write(leveller.command(th))
        th = read()


@dataclass(frozen=True)
class LevelOutcome:
    """What :func:`level_and_place` did (SI units)."""

    result: str            #: placed, not_level, not_placed or tripped
    periods: int           #: periods served (the loop's pacer goes on from there)
    level_s: float | None  #: from the start to level (periods x dt; None: never level)
    wait_s: float          #: the person's time to place the ball (the host's clock)
    theta_rad: float       #: the beam's angle at the end
    hold_V: float          #: the motor volts holding it there (the integral: the rig's, not the model's)
    model_hold_V: float    #: the model's (:func:`levelling_offset_V`)
    board_V: float         #: the last output written
    detail: str = ""

    def as_dict(self) -> dict:
        import dataclasses
        return dataclasses.asdict(self)


def level_and_place(period, safety, spec, dt_s: float, start: LevelStart, beat: list) -> LevelOutcome:
    """``rig run``'s levelled start on the loop's :class:`~ballbeam.hardware.period.Period`: the ball
    limit off, level, hold while the ball is placed, then the ball limit on and the soft start restarted
    from the hold's output (module docstring)."""
    lev = Leveller(spec, dt_s, start.options)
    o = start.options
    k = [0]
    t_level = [None]

    def read():
        i = k[0]
        beat[0] = i
        ok = period.sense(i)
        k[0] = i + 1
        return period.theta_rad if ok else None

    def write(u):
        period.actuate(u)

    safety.ball_limit = False
    result, detail = "tripped", ""
    placing = Placing(start.placing)
    try:
        r = hold_until_level(lev, read, write, max_periods=int(math.ceil(o.timeout_s / dt_s)))
        if r == "level":
            t_level[0] = k[0] * dt_s           # the board's periods: its own clock
            if start.say is not None:
                start.say(f"the beam is level (theta {math.degrees(period.theta_rad):+.2f} deg, holding "
                          f"{lev.hold_V:+.2f} V at the motor after {t_level[0]:.1f} s)")
            result = hold_while_placing(lev, read, write, placing, first=period.theta_rad)
            if result == "not_placed":
                detail = ("the ball was not placed: " + (f"{type(placing.error).__name__}: {placing.error}"
                                                        if placing.error is not None else "standard input closed"))
        elif r == "timeout":
            result = "not_level"
            detail = (f"the beam did not come level within {o.timeout_s:g} s (theta "
                      f"{math.degrees(period.theta_rad):+.2f} deg, tolerance {math.degrees(o.tolerance_rad):g} deg)")
        elif r == "lagging":
            result = "not_level"
            detail = (f"the beam is not following the levelling: theta {math.degrees(period.theta_rad):+.2f} deg, "
                      f"{math.degrees(lev.lag_rad):.1f} deg behind its setpoint (at most "
                      f"{math.degrees(o.max_lag_rad):g}): is the amplifier on, motor_friction.polarity right "
                      f"({spec.motor_friction.polarity:+d}; the sign check tells), the beam free?")
    finally:
        if result == "placed" and safety.reason is None:
            safety.ball_limit = True
            safety.restart_ramp(from_V=period.sent_V)
    return LevelOutcome(result, k[0], t_level[0], placing.wait_s,
                        float(period.theta_rad), float(lev.hold_V), float(lev.offset_V), float(period.sent_V), detail)


def ask_on_terminal(prompt: str) -> bool:
    """Print ``prompt`` on stderr, wait for Enter on standard input (what was typed before is dropped);
    False on end of file (Ctrl-D): the person gave up."""
    try:
        if sys.stdin.isatty():
            import termios
            termios.tcflush(sys.stdin.fileno(), termios.TCIFLUSH)
    except (ImportError, OSError, ValueError, AttributeError):
        pass
    sys.stderr.write(prompt)
    sys.stderr.flush()
    line = sys.stdin.readline()
    return line != ""
