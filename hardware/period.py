"""One period of the 1 kHz loop on a board: the one implementation that the loop and the ticker share.

:func:`~ballbeam.hardware.loop.run_loop` (a controller run to the end) and
:class:`~ballbeam.hardware.tick.Ticker` (periods handed one by one to a caller, the Gymnasium
rig env) both run their periods through a :class:`Period`. Its arithmetic is the closed-loop period's
(:func:`ballbeam.control.closed_loop.period`, docs/physics.md): the steps of the twin's signal chain
(:func:`ballbeam.models.chain.chain_steps` on floats, built once by the safety layer, its
:attr:`~ballbeam.hardware.safety.SafetyLayer.steps`), composed in ``decide``'s order, calibrate ->
control -> ``condition(motor V / amplifier gain)``; so a new element of the chain is one edit that
reaches the rig as it reaches the twin, the batch studies and the gym. What is the board's own is
the timing, the I/O and the safety around that arithmetic:

1. :meth:`Period.sense`: wait for tick ``k`` (the pacer: the board's hardware clock, or a
   monotonic clock), read the encoder counts and the sensor volts, reload the board's watchdog,
   check the deadline (a real board: a sample served more than ``deadline_s`` after its tick stops
   the run; a virtual one counts it), see a stop request (a signal), calibrate to metres and
   radians (the chain's ``calibrate``, :func:`ballbeam.models.convert.calibrate`, of the counts times
   the encoder's sign) and check them
   (:meth:`SafetyLayer.check <ballbeam.hardware.safety.SafetyLayer.check>`). Any failure of the
   board (a read, the watchdog's reload) trips the safety layer (``board_error``);
2. the caller's control: the command in motor volts (model sign), ``controller.step`` or an agent's
   action; it runs only on a period whose readings passed;
3. :meth:`Period.actuate`: motor volts over the amplifier's gain -> the safety layer (its soft start,
   then the chain's ``condition``: limit and low-pass; 0 V once tripped) -> the wiring's polarity ->
   the board. A failed write trips the safety layer too. The period's flags (the safety layer's, plus
   ``overrun`` when lateness + computation exceeded ``dt`` or ticks were missed) and its computation
   time are kept for the caller's log.

``decide`` itself is not called: the safety check sits between its calibrate and its control, the soft
start between its division and its condition, and the ticker's caller brings its own command (as the
Gymnasium twins step the same chain steps with the agent in the controller's place).
``tests/test_period.py`` checks that a run of the loop is ``decide``'s numbers, bit for bit.

The results of a period are attributes (``counts``, ``ai_V``, ``x_m``, ``theta_rad``, ``late_s``,
``missed``, ``t_served``, ``sent_V``, ``flags``, ``computation_s``), so that a 1 kHz loop allocates
nothing per period.
"""

from __future__ import annotations

import math

from .board import BoardError
from .safety import FLAG_OVERRUN

__all__ = ["Period"]


def _detail(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, BoardError) else f"{type(exc).__name__}: {exc}"


class Period:
    """Sense and actuate one period of a board (module docstring).

    Parameters
    ----------
    board : Board
    pacer : SoftPacer or BoardPacer
    safety : SafetyLayer
        Its :attr:`~ballbeam.hardware.safety.SafetyLayer.steps` calibrate the readings and condition the
        command; its polarity must be the calibration's.
    cal : Calibration
        The encoder's sign (the counts are calibrated times it).
    dt_s, deadline_s : float
    real : bool
        A real board: a missed deadline trips; a virtual one counts it (:attr:`deadline_misses`).
    watchdog : bool
        Reload the board's watchdog every period.
    request : dict
        The stop request a signal handler fills in (:class:`~ballbeam.hardware.stopping.Live`).
    clock : callable
        The time source (s).
    """

    def __init__(self, board, pacer, safety, cal, *, dt_s: float, deadline_s: float, real: bool, watchdog: bool,
                 request: dict, clock):
        self.board, self.pacer, self.safety, self.cal = board, pacer, safety, cal
        self.dt_s, self.deadline_s, self.real, self.watchdog = float(dt_s), float(deadline_s), bool(real), watchdog
        self.request, self.clock = request, clock
        if safety.polarity != cal.polarity:
            raise ValueError(f"the safety layer writes with polarity {safety.polarity:+d}, the calibration's is "
                             f"{cal.polarity:+d}")
        # bound once: the 1 kHz path looks nothing up by name
        self._wait, self._read, self._reload = pacer.wait, pacer.read, board.watchdog_reload
        self._trip, self._check, self._send = safety.trip, safety.check, safety.send
        self._calibrate, self._sign = safety.steps.calibrate, cal.encoder_sign
        self._amp = safety.constants.amplifier_gain
        self.deadline_misses = 0
        self.overruns = 0
        self.late_max_s = 0.0
        self.counts = self.ai_V = self.x_m = self.theta_rad = 0.0
        self.late_s = self.t_served = self.sent_V = self.computation_s = 0.0
        self.missed = 0
        self.flags = 0
        self.ok = False

    def sense(self, k: int) -> bool:
        """Wait for tick ``k``, read, reload the watchdog, check the deadline and a stop request, calibrate,
        check the readings; True when they passed and nothing has tripped."""
        sl = self.safety
        trip = self._trip
        t_serv, late, missed = self._wait(k)
        try:
            counts, ai = self._read()
        except Exception as exc:  # noqa: BLE001 - any failure of the board stops the motor
            trip("board_error", _detail(exc))
            counts, ai = math.nan, math.nan
        if self.watchdog and sl.reason is None:
            try:
                if not self._reload():
                    trip("watchdog_expired", f"at sample {k}")
            except Exception as exc:  # noqa: BLE001
                trip("board_error", f"watchdog reload: {_detail(exc)}")
        if late > self.deadline_s:
            if self.real:
                trip("deadline_missed", f"sample {k} served {late * 1e3:.2f} ms after its tick "
                                        f"(deadline {self.deadline_s * 1e3:.2f} ms)")
            else:
                self.deadline_misses += 1
        if late > self.late_max_s:
            self.late_max_s = late
        req = self.request
        if req:
            trip(req["stop"], "signal received")
        x, th = self._calibrate(self._sign * counts, ai)
        ok = self._check(counts, ai, x, th) and sl.reason is None
        self.t_served, self.late_s, self.missed = t_serv, late, missed
        self.counts, self.ai_V, self.x_m, self.theta_rad, self.ok = counts, ai, x, th, ok
        return ok

    def actuate(self, motor_V: float) -> float:
        """The command (motor V, model sign) over the amplifier's gain through the safety layer to the board;
        the board volts really written."""
        sl = self.safety
        try:
            sent = self._send(self.board, motor_V / self._amp)
        except Exception as exc:  # noqa: BLE001 - a failed write stops the run (the way out writes 0 V again)
            sl.trip("board_error", _detail(exc))
            sent = 0.0
        comp = self.clock() - self.t_served
        flags = sl.flags
        missed = self.missed
        if missed or self.late_s + comp > self.dt_s:
            flags |= FLAG_OVERRUN
            self.overruns += missed if missed else 1
        self.sent_V, self.flags, self.computation_s = sent, flags, comp
        return sent
