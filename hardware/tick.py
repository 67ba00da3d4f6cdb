"""One period of the 1 kHz loop at a time, for a caller that steps the rig itself (a Gymnasium env).

:func:`~ballbeam.hardware.loop.run_loop` owns its loop: it is handed a controller and a
reference and runs them to the end. :class:`Ticker` gives the same periods one by one to a
caller that computes the command itself between them, with the same pieces and the same
order as the loop's period (hardware/loop.py):

1. :meth:`Ticker.tick`: wait for the period's tick (:mod:`~ballbeam.hardware.pacing`: the
   board's hardware clock or a monotonic clock), read, reload the board's watchdog, check the
   deadline (a real board: a sample served more than ``deadline_s`` after its tick stops the
   run; a virtual one counts it), see a stop request (a signal), calibrate
   (:mod:`~ballbeam.hardware.calibration`) and check the readings
   (:meth:`SafetyLayer.check <ballbeam.hardware.safety.SafetyLayer.check>`); a trip writes 0 V
   at once;
2. :meth:`Ticker.send`: motor volts -> board volts with the wiring polarity -> the safety layer
   (limit, low-pass, soft start; 0 V once tripped) -> the board; the sample's row goes to the
   run log (:class:`~ballbeam.models.runlog.RunLogWriter`) if one was asked for.

Before anything touches the board the constructor checks the hard limits
(:func:`~ballbeam.hardware.limits.check_hard_limits`, as ``rig run`` does: a spec widening
them, or a watchdog off or longer than 0.1 s on a real board, needs ``accept_spec_limits``)
and the log path (never replaced without ``overwrite_log``). :meth:`Ticker.start` brings the
board up as the loop does (0 V, encoder zeroed, soft start restarted, the watchdog armed
last); :meth:`Ticker.close` goes out as the loop does (0 V, clock and watchdog off, 0 V,
close; then the log's stop record), each step tried whatever the others did.

The loop itself does not use this class: its per-period code is measured and stays inlined.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from . import calibration as calib
from .limits import HardLimits, check_hard_limits
from .pacing import BoardPacer, SoftPacer
from .safety import FLAG_OVERRUN, FLAG_STOPPED, SafetyLayer
from .loop_types import ALPHA_AT, alpha_of, log_columns

__all__ = ["TickOptions", "Sample", "Ticker"]


@dataclass(frozen=True)
class TickOptions:
    """How a :class:`Ticker` runs its board (the defaults are :class:`~ballbeam.hardware.loop.LoopOptions`').

    ramp_s : soft start at every :meth:`Ticker.start` (s)
    low_pass : the App. F.4.2 command low-pass
    realtime : pace every period (False: a virtual board as fast as it goes)
    hardware_clock : pace by the board's clock where it has one (else a monotonic clock)
    deadline_s : on a real board, a sample served later than this after its tick stops the run
    watchdog_timeout_s : the board's watchdog (0: off; on a real board only with ``accept_spec_limits``)
    accept_spec_limits : the acknowledgement of widened hard limits (``rig run --accept-spec-limits``)
    spin_s : how long before a tick the monotonic pacer stops sleeping and spins (None: the whole period)
    skip_missed : the monotonic pacer skips whole ticks that were missed (None: on a real board only,
        as the loop does; True keeps a paced virtual board on the clock's grid after a pause)
    encoder_sign : see :func:`~ballbeam.hardware.calibration.calibration_from_spec`
    log_path, overwrite_log, meta : the run log (CSV + ``.meta.json``) and extra metadata
    clock, sleep : time source and sleep (tests)
    """

    ramp_s: float = 1.0
    low_pass: bool = True
    realtime: bool = True
    hardware_clock: bool = True
    deadline_s: float = 0.02
    watchdog_timeout_s: float = 0.1
    accept_spec_limits: bool = False
    spin_s: float | None = None
    skip_missed: bool | None = None
    encoder_sign: int = 1
    log_path: str | Path | None = None
    overwrite_log: bool = False
    meta: Mapping[str, Any] | None = None
    clock: Callable[[], float] = time.perf_counter
    sleep: Callable[[float], None] = time.sleep

    def __post_init__(self):
        for name in ("ramp_s", "deadline_s", "watchdog_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 and (v > 0 or name != "deadline_s")):
                raise ValueError(f"{name} must be a {'positive' if name == 'deadline_s' else 'non-negative'} "
                                 f"finite number, got {v!r}")
        if self.encoder_sign not in (-1, 1):
            raise ValueError(f"encoder_sign must be -1 or +1, got {self.encoder_sign!r}")


@dataclass(frozen=True)
class Sample:
    """One period's readings: raw, calibrated, and how late the period was served."""

    k: int
    counts: float
    ai_V: float
    x_m: float
    theta_rad: float
    late_s: float
    ok: bool            #: the readings passed the safety checks and nothing has tripped


class Ticker:
    """A board, its safety layer, calibration, pacer, watchdog and log, one period at a time.

    Parameters
    ----------
    board : Board
        Opened by :meth:`start` if it is not open yet; 0 V and closed by :meth:`close`.
    spec : RigSpec
    dt_s : float
        Control period (s).
    options : TickOptions, optional

    Raises
    ------
    LimitError
        The spec or options ask for more than the hard limits (nothing touched yet).
    LogError
        The log path exists or cannot be written (nothing touched yet).
    """

    def __init__(self, board, spec, dt_s: float, options: TickOptions | None = None):
        o = options if options is not None else TickOptions()
        self.board, self.spec, self.dt_s, self.options = board, spec, float(dt_s), o
        self.real = bool(getattr(board, "real_hardware", True))
        self.limits: HardLimits = check_hard_limits(spec, watchdog_timeout_s=o.watchdog_timeout_s,
                                                    accept=o.accept_spec_limits, real_board=self.real)
        if o.log_path is not None:
            from ballbeam.models.runlog import check_log_path
            check_log_path(o.log_path, overwrite=o.overwrite_log)
        self.cal = calib.calibration_from_spec(spec, encoder_sign=o.encoder_sign)
        self.safety = SafetyLayer(spec, self.dt_s, ramp_s=o.ramp_s, low_pass=o.low_pass)
        self.watchdog = False
        self.writer = None
        self.pacer = None
        self.k = 0                   # periods served since the board came up (the log's clock)
        self.rows = 0                # rows logged (a period whose command was sent)
        self._k_run = 0              # periods since the last start (the pacer's grid)
        self.deadline_misses = 0
        self.late_max_s = 0.0
        self._request: str | None = None
        self._last: Sample | None = None
        self._t_served = 0.0
        self._closed = False

    # --- bring-up ---------------------------------------------------------------------------
    def start(self, *, zero_encoder: bool = True) -> None:
        """0 V, the encoder zeroed (the beam level), the safety layer reset (its soft start), the
        log opened and the watchdog armed (last, as the loop does) the first time; the pacer's
        grid restarts, so a pause before this call is not a missed deadline."""
        b, o = self.board, self.options
        if self._closed:
            raise RuntimeError("the ticker is closed")
        if not b.is_open:
            b.open()
        self.safety.stop(b)
        if zero_encoder:
            b.zero_encoder()
        self.safety.reset()
        self._request = None
        if o.log_path is not None and self.writer is None:
            self._open_log()
        if o.watchdog_timeout_s > 0 and not self.watchdog:
            self.watchdog = bool(b.watchdog_start(float(o.watchdog_timeout_s)))
        if self.pacer is not None:
            self.pacer.stop()
        want_hw = bool(o.realtime and o.hardware_clock and b.hardware_clock)
        if want_hw and b.start_clock(1.0 / self.dt_s):
            self.pacer = BoardPacer(b, self.dt_s, o.clock)
        else:
            self.pacer = SoftPacer(b, self.dt_s, o.clock, o.sleep, math.inf if o.spin_s is None else float(o.spin_s),
                                   o.realtime, skip_missed=self.real if o.skip_missed is None else o.skip_missed)
        self._k_run = 0

    def _open_log(self) -> None:
        from ballbeam.models.runlog import RunLogWriter

        from .shutdown import run_meta
        o = self.options
        pacing = "hardware_clock" if (o.realtime and o.hardware_clock and self.board.hardware_clock) else \
            ("monotonic" if o.realtime else "none")
        extra = {"controller": "stepped (hardware.tick.Ticker)", **dict(o.meta or {})}
        m = run_meta(self.spec, self, self.board.info(), self.cal, self.safety, self.dt_s, 0, False, pacing,
                  o.watchdog_timeout_s, o.deadline_s, "normal", extra, self.limits)
        self._alpha = alpha_of(self.spec)
        self.writer = RunLogWriter(o.log_path, log_columns(self.spec) + ["flags"], m, flush_every_s=0.1,
                                   overwrite=o.overwrite_log)
        self.writer.open()

    # --- one period ---------------------------------------------------------------------------
    def request_stop(self, reason: str = "terminated") -> None:
        """Stop at the next period (what a signal handler calls: it touches no board)."""
        if self._request is None:
            self._request = reason

    def tick(self) -> Sample:
        """Wait for the period's tick, read and check; 0 V at once on any trip."""
        b, sl = self.board, self.safety
        t_serv, late, missed = self.pacer.wait(self._k_run)
        self._t_served = t_serv
        self._missed = missed
        k = self.k
        try:
            counts, ai = self.pacer.read()
        except Exception as exc:  # noqa: BLE001 - any board failure stops the motor
            sl.trip("board_error", f"{type(exc).__name__}: {exc}")
            counts, ai = math.nan, math.nan
        if self.watchdog and sl.reason is None:
            try:
                if not b.watchdog_reload():
                    sl.trip("watchdog_expired", f"at sample {k}")
            except Exception as exc:  # noqa: BLE001
                sl.trip("board_error", f"watchdog reload: {type(exc).__name__}: {exc}")
        if late > self.options.deadline_s:
            if self.real:
                sl.trip("deadline_missed", f"sample {k} served {late * 1e3:.2f} ms after its tick "
                                           f"(deadline {self.options.deadline_s * 1e3:.2f} ms)")
            else:
                self.deadline_misses += 1
        if self._request is not None:
            sl.trip(self._request, "signal received")
        self.late_max_s = max(self.late_max_s, late)
        x = calib.volts_to_x_m(self.cal, ai)
        th = calib.counts_to_theta_rad(self.cal, counts)
        ok = sl.check(counts, ai, x, th) and sl.reason is None
        if not ok:
            self.stop()
        self._k_run += 1
        self.k = k + 1
        self._last = s = Sample(k, counts, ai, x, th, late, ok)
        return s

    def send(self, motor_V: float, reference_m: float = math.nan) -> float:
        """Motor volts through the safety layer to the board (0 V once tripped); returns the board
        volts really written, and logs the period's row."""
        b, sl = self.board, self.safety
        try:
            sent = sl.send(b, calib.motor_to_board(self.cal, motor_V))
        except Exception as exc:  # noqa: BLE001 - a failed write stops the run
            sl.trip("board_error", f"{type(exc).__name__}: {exc}")
            self.stop()
            sent = 0.0
        w = self.writer
        if w is not None and self._last is not None:
            s = self._last
            comp = self.options.clock() - self._t_served
            flags = sl.flags
            if self._missed or s.late_s + comp > self.dt_s:
                flags |= FLAG_OVERRUN
            if sl.reason is not None:
                flags |= FLAG_STOPPED
            row = [s.k * self.dt_s, reference_m, 0.0, motor_V, sent, self.motor_V(sent), s.counts, s.ai_V,
                   s.x_m, s.theta_rad, s.late_s * 1e6, comp * 1e6, flags]
            if self._alpha is not None:
                row.insert(ALPHA_AT, self._alpha(s.theta_rad))
            w.write_row(row)
            self.rows += 1
        return sent

    def motor_V(self, board_V: float) -> float:
        """The motor volts of a board voltage (the wiring polarity undone)."""
        return calib.board_to_motor(self.cal, board_V)

    @property
    def tripped(self) -> str | None:
        return self.safety.reason

    # --- ways out -----------------------------------------------------------------------------
    def pause(self) -> list[str]:
        """For a wait of unbounded length (a person placing the ball): 0 V, the board's clock and
        watchdog off, the board open; :meth:`start` arms them again. Returns the errors met."""
        errors: list[str] = []
        b = self.board
        for what, fn in (("write 0 V", lambda: self.safety.stop(b)),
                         ("stop clock", self.pacer.stop if self.pacer is not None else (lambda: None)),
                         ("stop watchdog", b.watchdog_stop if self.watchdog else (lambda: None)),
                         ("write 0 V", lambda: self.safety.stop(b))):
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - every step is tried
                errors.append(f"{what}: {type(exc).__name__}: {exc}")
        self.pacer = None
        self.watchdog = False
        return errors

    def stop(self) -> None:
        """0 V now (the board stays open); errors are swallowed: :meth:`close` tries again."""
        try:
            self.safety.stop(self.board)
        except Exception:  # noqa: BLE001
            pass

    def close(self, stop_reason: str | None = None, stop_detail: str = "") -> list[str]:
        """The loop's way out: 0 V, clock and watchdog off, 0 V and close, then the log's stop record
        (``stop_reason`` default: the safety layer's, or ``completed``). Returns the errors met."""
        if self._closed:
            return []
        self._closed = True
        from .shutdown import shutdown_board
        errors: list[str] = []
        sl = self.safety
        shutdown_board(self.board, sl, self.pacer, errors)
        self.watchdog = False
        w, self.writer = self.writer, None
        if w is not None:
            reason = stop_reason or sl.reason or "completed"
            try:
                w.finish(reason, stop_detail or sl.detail, samples=self.rows,
                         extra={"board_errors": list(errors), "deadline_misses": self.deadline_misses})
            except Exception as exc:  # noqa: BLE001
                errors.append(f"finish log: {type(exc).__name__}: {exc}")
        return errors
