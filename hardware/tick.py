"""One period of the 1 kHz loop at a time, for a caller that steps the rig itself (a Gymnasium env).

:func:`~ballbeam.hardware.loop.run_loop` owns its loop: it is handed a controller and a
reference and runs them to the end. :class:`Ticker` gives the same periods one by one to a
caller that computes the command itself between them. Both run the one period of
:class:`~ballbeam.hardware.period.Period`; the ticker's own part is the timing and I/O around it:

1. :meth:`Ticker.tick`: :meth:`Period.sense <ballbeam.hardware.period.Period.sense>` (wait,
   read, watchdog, deadline, a stop request, calibrate, check); a trip writes 0 V at once;
2. :meth:`Ticker.send`: :meth:`Period.actuate <ballbeam.hardware.period.Period.actuate>`
   (the amplifier's gain, the safety layer and its chain step, the polarity, the board), and the
   period's row to the run log
   (:class:`~ballbeam.models.runlog.RunLogWriter`) if one was asked for.

Its options are the loop's :class:`~ballbeam.hardware.loop_types.LoopOptions` (the one options
class of a rig run). Before anything touches the board the constructor checks the hard limits
(:func:`~ballbeam.hardware.limits.check_hard_limits`, as ``rig run`` does) and the log path
(never replaced without ``overwrite_log``). :meth:`Ticker.start` brings the board up as the loop
does (0 V, the encoder set to its zero count, soft start restarted, the watchdog armed last, the
amplifier enabled after it); :meth:`Ticker.close` goes out by the one shutdown
(:func:`~ballbeam.hardware.shutdown.shutdown_board`), then writes the log's stop record on the
calling thread, which is the one that writes its rows (the supervisor's board thread, for the env).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import calibration as calib
from .limits import HardLimits, check_hard_limits
from .loop_types import ALPHA_AT, LoopOptions, alpha_of, log_columns
from .pacing import BoardPacer, SoftPacer
from .period import Period
from .safety import FLAG_STOPPED, SafetyLayer

__all__ = ["Sample", "Ticker"]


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
    options : LoopOptions, optional
        The fields of a loop that a stepped run has: ``ramp_s``, ``low_pass``, ``realtime``,
        ``deadline_s``, ``watchdog_timeout_s``, ``accept_spec_limits``, ``spin_s``,
        ``skip_missed``, ``encoder_sign``, ``log_path``, ``overwrite_log``, ``meta``, ``clock``,
        ``sleep`` (the others are the loop's own).
    request : dict, optional
        The stop request a signal handler fills in (the supervisor's :class:`~ballbeam.hardware.stopping.Live`);
        default a dict of its own, filled by :meth:`request_stop`.
    beat : list, optional
        Where the ticker writes its period's index (the supervisor's hang check).

    Raises
    ------
    LimitError
        The spec or options ask for more than the hard limits (nothing touched yet).
    LogError
        The log path exists or cannot be written (nothing touched yet).
    """

    def __init__(self, board, spec, dt_s: float, options: LoopOptions | None = None, *, request: dict | None = None,
                 beat: list | None = None):
        o = options if options is not None else LoopOptions()
        self.board, self.spec, self.dt_s, self.options = board, spec, float(dt_s), o
        self.real = bool(getattr(board, "real_hardware", True))
        self.limits: HardLimits = check_hard_limits(spec, watchdog_timeout_s=o.watchdog_timeout_s,
                                                    accept=o.accept_spec_limits, real_board=self.real)
        if o.log_path is not None:
            from ballbeam.models.runlog import check_log_path
            check_log_path(o.log_path, overwrite=o.overwrite_log)
        self.cal = calib.calibration_from_spec(spec, encoder_sign=o.encoder_sign)
        self.safety = SafetyLayer(spec, self.dt_s, ramp_s=o.ramp_s, low_pass=o.low_pass, polarity=self.cal.polarity)
        self.request = request if request is not None else {}
        self.beat = beat if beat is not None else [0]
        self.watchdog = False
        self.writer = None
        self.pacer = None
        self.period: Period | None = None
        self.k = 0                   # periods served since the board came up (the log's clock)
        self.rows = 0                # rows logged (a period whose command was sent)
        self._k_run = 0              # periods since the last start (the pacer's grid)
        self._misses_before = 0      # deadline misses of earlier periods objects (a start makes a new one)
        self._late_before = 0.0
        self._last: Sample | None = None
        self._closed = False
        self._alpha = alpha_of(spec)

    @property
    def deadline_misses(self) -> int:
        return self._misses_before + (self.period.deadline_misses if self.period is not None else 0)

    @property
    def late_max_s(self) -> float:
        return max(self._late_before, self.period.late_max_s if self.period is not None else 0.0)

    # --- bring-up ---------------------------------------------------------------------------
    def start(self, *, zero_encoder: bool = True) -> None:
        """0 V, the encoder set to its zero count (the beam level, or an SRV02 at rest), the safety layer
        reset (its soft start), the log opened and the watchdog armed (last, as the loop does), then the
        amplifier enabled; the pacer's grid restarts, so a pause before this call is not a missed deadline."""
        b, o = self.board, self.options
        if self._closed:
            raise RuntimeError("the ticker is closed")
        if not b.is_open:
            b.open()
        self.safety.stop(b)
        if zero_encoder:
            b.zero_encoder(calib.zero_counts(self.cal))
        self.safety.reset()       # a stop request is kept: a signal's asks for the end, not a restart
        if o.log_path is not None and self.writer is None:
            self._open_log()
        if o.watchdog_timeout_s > 0 and not self.watchdog:
            self.watchdog = bool(b.watchdog_start(float(o.watchdog_timeout_s)))
        b.enable_amplifier()
        if self.pacer is not None:
            self.pacer.stop()
        if o.realtime and b.hardware_clock and b.start_clock(1.0 / self.dt_s):
            self.pacer = BoardPacer(b, self.dt_s, o.clock)
        else:
            skip = self.real if o.skip_missed is None else bool(o.skip_missed)
            self.pacer = SoftPacer(b, self.dt_s, o.clock, o.sleep, math.inf if o.spin_s is None else float(o.spin_s),
                                   o.realtime, skip_missed=skip)
        if self.period is not None:
            self._misses_before += self.period.deadline_misses
            self._late_before = max(self._late_before, self.period.late_max_s)
        self.period = Period(b, self.pacer, self.safety, self.cal, dt_s=self.dt_s, deadline_s=o.deadline_s,
                             real=self.real, watchdog=self.watchdog, request=self.request, clock=o.clock)
        self._k_run = 0

    def _open_log(self) -> None:
        from ballbeam.models.runlog import RunLogWriter

        from .shutdown import run_meta
        o = self.options
        pacing = "hardware_clock" if (o.realtime and self.board.hardware_clock) else \
            ("monotonic" if o.realtime else "none")
        extra = {"controller": "stepped (hardware.tick.Ticker)", **dict(o.meta or {})}
        m = run_meta(self.spec, self, self.board.info(), self.cal, self.safety, self.dt_s, 0, False, pacing,
                     o.watchdog_timeout_s, o.deadline_s, "normal", extra, self.limits)
        self.writer = RunLogWriter(o.log_path, log_columns(self.spec) + ["flags"], m, flush_every_s=0.1,
                                   overwrite=o.overwrite_log)
        self.writer.open()

    # --- one period ---------------------------------------------------------------------------
    def request_stop(self, reason: str = "terminated") -> None:
        """Stop at the next period (a stop request, as a signal's handler makes one: it touches no board)."""
        if not self.request:
            self.request.update({"stop": reason})

    def tick(self) -> Sample:
        """Wait for the period's tick, read and check; 0 V at once on any trip."""
        p = self.period
        k = self.k
        self.beat[0] = k
        ok = p.sense(self._k_run)
        if not ok:
            self.stop()
        self._k_run += 1
        self.k = k + 1
        self._last = s = Sample(k, p.counts, p.ai_V, p.x_m, p.theta_rad, p.late_s, ok)
        return s

    def send(self, motor_V: float, reference_m: float = math.nan) -> float:
        """Motor volts through the safety layer to the board (0 V once tripped); returns the board
        volts really written, and logs the period's row."""
        p, sl = self.period, self.safety
        sent = p.actuate(motor_V)
        if sl.reason is not None:
            self.stop()
        w = self.writer
        if w is not None and self._last is not None:
            s = self._last
            flags = p.flags | (FLAG_STOPPED if sl.reason is not None else 0)
            row = [s.k * self.dt_s, reference_m, 0.0, motor_V, sent, self.motor_V(sent), s.counts, s.ai_V,
                   s.x_m, s.theta_rad, s.late_s * 1e6, p.computation_s * 1e6, flags]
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
        """For a wait of unbounded length (a person placing the ball): the one disarm of
        :func:`~ballbeam.hardware.shutdown.disarm` (0 V, clock stopped, amplifier disabled, watchdog
        stopped or left to expire), the board open; :meth:`start` arms them again. Returns the errors met."""
        from .shutdown import disarm
        errors: list[str] = []
        disarm(self.board, self.safety, self.pacer, errors)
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
        """The one way out (:func:`~ballbeam.hardware.shutdown.shutdown_board`), then the log's stop record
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
