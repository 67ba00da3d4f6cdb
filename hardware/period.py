"""One period of the 1 kHz loop on a board: the one implementation that the loop and the ticker share.

:func:`~ballbeam.hardware.loop.run_loop` (a controller run to the end) and
:class:`~ballbeam.hardware.tick.Ticker` (periods handed one by one to a caller, the Gymnasium
rig env) both run their periods through a :class:`Period`, and only the timing and I/O around
it are theirs (the loop's columns and idle time, the ticker's log rows). A period is:

1. :meth:`Period.sense`: wait for tick ``k`` (the pacer: the board's hardware clock, or a
   monotonic clock), read the encoder counts and the sensor volts, reload the board's watchdog,
   check the deadline (a real board: a sample served more than ``deadline_s`` after its tick stops
   the run; a virtual one counts it), see a stop request (a signal), calibrate to metres and
   radians (:mod:`~ballbeam.hardware.calibration`) and check them
   (:meth:`SafetyLayer.check <ballbeam.hardware.safety.SafetyLayer.check>`). Any failure of the
   board (a read, the watchdog's reload) trips the safety layer (``board_error``);
2. the caller's control: the command in motor volts (model sign);
3. :meth:`Period.actuate`: motor volts -> board volts with the wiring polarity
   (:func:`~ballbeam.hardware.calibration.motor_to_board`) -> the safety layer (limit, low-pass,
   soft start; 0 V once tripped) -> the board. A failed write trips the safety layer too. The
   period's flags (the safety layer's, plus ``overrun`` when lateness + computation exceeded
   ``dt`` or ticks were missed) and its computation time are kept for the caller's log.

The results of a period are attributes (``counts``, ``ai_V``, ``x_m``, ``theta_rad``, ``late_s``,
``missed``, ``t_served``, ``sent_V``, ``flags``, ``computation_s``), so that a 1 kHz loop allocates
nothing per period. A later step can put the shared calibrate-control-condition core between 1
and 3 without touching the timing and I/O on either side.
"""

from __future__ import annotations

import math

from . import calibration as calib
from .board import BoardError
from .safety import FLAG_OVERRUN

__all__ = ["Period"]

_to_x, _to_th, _to_board = calib.volts_to_x_m, calib.counts_to_theta_rad, calib.motor_to_board


def _detail(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, BoardError) else f"{type(exc).__name__}: {exc}"


class Period:
    """Sense and actuate one period of a board (module docstring).

    Parameters
    ----------
    board : Board
    pacer : SoftPacer or BoardPacer
    safety : SafetyLayer
    cal : Calibration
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
        # bound once: the 1 kHz path looks nothing up by name
        self._wait, self._read, self._reload = pacer.wait, pacer.read, board.watchdog_reload
        self._trip, self._check, self._send = safety.trip, safety.check, safety.send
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
        sl, cal = self.safety, self.cal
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
        x = _to_x(cal, ai)
        th = _to_th(cal, counts)
        ok = self._check(counts, ai, x, th) and sl.reason is None
        self.t_served, self.late_s, self.missed = t_serv, late, missed
        self.counts, self.ai_V, self.x_m, self.theta_rad, self.ok = counts, ai, x, th, ok
        return ok

    def actuate(self, motor_V: float) -> float:
        """The command through the safety layer to the board; the board volts really written."""
        sl = self.safety
        try:
            sent = self._send(self.board, _to_board(self.cal, motor_V))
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
