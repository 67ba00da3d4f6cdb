"""The real-time loop of the hardware bridge (1 kHz on the rig, App. F.3.1).

:func:`run_loop` runs a runtime controller (the same object the twin runs, see
:mod:`ballbeam.control.runtime`) on a :class:`~ballbeam.hardware.board.Board`, with its
options in one frozen :class:`LoopOptions`. Each period is the shared
:class:`~ballbeam.hardware.period.Period` (the one the stepped ticker runs too), whose arithmetic is the
twin's closed-loop period (the signal chain's calibrate and condition steps, docs/physics.md), with the
loop's own timing and I/O around it:

1. :meth:`Period.sense <ballbeam.hardware.period.Period.sense>`: wait for the tick (the
   board's hardware clock or a monotonic clock), read, reload the watchdog, check the
   deadline and a stop request, calibrate, check the readings;
2. ``controller.step(x, theta, reference)`` -> motor volts (plus any excitation);
3. :meth:`Period.actuate <ballbeam.hardware.period.Period.actuate>`: the command over the amplifier's
   gain, the safety layer (ramp, then the chain's limit and filter), the wiring polarity, the write; the
   value really written is what the log records;
4. log the sample (:class:`~ballbeam.models.runlog.RunLogWriter`, flushed at least every
   0.1 s, so a run killed mid-way leaves a readable log up to that moment).

With ``options.level`` (a real BB01's run, :mod:`~ballbeam.hardware.levelling`), the loop's own
periods first level the beam and hold it level while a person places the ball (the ball limit off
until then, every other check on, the watchdog armed); the loop's first sample is the next tick of
the same grid, its soft start blended from the hold's output. Its rows start there.

Before anything touches the board, the run's hard limits are checked
(:func:`~ballbeam.hardware.limits.check_hard_limits`: nothing above the default rig's
limits without ``accept_spec_limits``) and the log path is checked (an existing log is never
replaced without ``overwrite_log``).

Idle time. Between the end of sample ``k`` (output written, row logged) and the wait for tick
``k + 1``, the loop calls ``between_samples()`` on the board and on the controller where they
have one: work that belongs to the run but not to a sample's critical path. The virtual board
advances its simulated plant there (on a real board the plant evolves by itself meanwhile),
and the MPC solves its QP there (:mod:`ballbeam.control.mpc`). Both do that work lazily at
the next ``read``/``step`` when nobody calls the hook, with the same result, so the hook
changes when the work is done, never what it computes. Its time is reported apart
(``idle_p99_us``, ``idle_max_us``); when it runs past the next tick, that sample is late and
counted as such.

Timing. *Lateness* is how long after its tick a sample was served; *computation* the time
from then to the output written (read, checks, controller, safety layer, write: what a real
board's sample takes); the period *overran* when lateness + computation exceeded
``dt`` or whole ticks were missed. On a real board a sample served more than ``deadline_s``
after its tick stops the run (``deadline_missed``), and the monotonic pacer skips missed
ticks; on a virtual board (``board.real_hardware`` False) a missed deadline is counted
(``deadline_misses``) and no tick is skipped. Period jitter is ``|t_k - t_(k-1) - dt|``.

Ways out (docs/rig.md has the table). Normal end, a safety stop, a controller exception,
any exception from the board or its driver, a failed log write (``log_error``: only a row's
write counts as one; any other ``OSError`` is reported as itself), and the stop signals of
:mod:`~ballbeam.hardware.stopping` all go through one ``finally`` that runs the one shutdown
(:func:`~ballbeam.hardware.shutdown.shutdown_board`; a failing step is reported in
``board_errors``) and finishes the log with the stop record, on the loop's own thread. With
signal handling on in the main thread, the loop runs on the supervisor's board thread (every
driver call on it, the board's ``open`` included) and the main thread ends the process within
about a second of a signal even if a driver call hangs (:class:`~ballbeam.hardware.stopping.Supervisor`);
called on a supervisor's board thread already (``rig run``'s), it runs under that one.
"""

from __future__ import annotations

import gc
import math
import time
from typing import Sequence

import numpy as np

from . import calibration as calib
from .board import Board, BoardError
from .limits import HardLimits, check_hard_limits
from .loop_types import ALPHA_AT, LOG_COLUMNS, LoopOptions, LoopResult, alpha_of, log_columns, software_version
from .pacing import BoardPacer, SoftPacer
from .period import Period
from .realtime import WindowsTimer, check_cpu, pin, raise_priority, unpin
from .safety import FLAG_STOPPED, SafetyLayer
from .shutdown import ignore_sigint, run_meta, shutdown_board
from .stopping import Live, current_live, in_main_thread, restore_handlers, supervise

__all__ = ["LoopOptions", "LoopResult", "run_loop", "run_scenario", "LOG_COLUMNS", "software_version", "check_cpu"]

def _pct(values: Sequence[float], q: float) -> float:
    if len(values) == 0:
        return 0.0
    return float(np.percentile(np.asarray(values, dtype=float), q))


def _limits_for(board: Board, spec, o: LoopOptions) -> HardLimits:
    # the watchdog clauses are about a real board's watchdog; a virtual board has none
    return check_hard_limits(spec, watchdog_timeout_s=o.watchdog_timeout_s, accept=o.accept_spec_limits,
                             real_board=bool(getattr(board, "real_hardware", True)))


# --- the loop ----------------------------------------------------------------------------
def run_loop(board: Board, controller, spec, reference_m: Sequence[float], excitation_V: Sequence[float] | None = None,
             options: LoopOptions | None = None) -> LoopResult:
    """Run ``controller`` on ``board`` for ``len(reference_m)`` periods.

    Parameters
    ----------
    board : Board
        Opened here if it is not open yet; written to 0 V and closed on every way out.
    controller : Controller
        ``reset()``, ``step(x_m, theta_rad, reference_m) -> motor V``, ``estimate()``, ``dt_s``.
    spec : RigSpec
    reference_m : sequence of float
        The reference, one value per period; its length is the run's length.
    excitation_V : sequence of float, optional
        Added to the controller's output (motor volts), e.g. for identification.
    options : LoopOptions, optional
        Everything else (default :class:`LoopOptions()`).

    Returns
    -------
    LoopResult

    Raises
    ------
    LimitError
        When the spec or options ask for more than the rig's hard limits (before any side effect).
    LogError
        When the log path cannot be written or exists (before any side effect).
    BoardError
        When the board fails before the first sample (cannot open, zero, start, arm its
        watchdog); later board errors end the run with ``stop_reason == "board_error"``.
    """
    o = options if options is not None else LoopOptions()
    try:
        prep = _prepare(board, controller, spec, reference_m, excitation_V, o)
    except BaseException:
        if board.is_open:     # refused before the run: a board opened by the caller is still closed
            board.safe_close()
        raise
    ref, exc_l, dt, limits = prep
    live = current_live()           # already on a supervisor's board thread (rig run's)
    if live is not None:
        live.real_board = bool(getattr(board, "real_hardware", True))
        return _run(board, controller, spec, ref, exc_l, dt, o, limits, live)
    live = Live()
    live.real_board = bool(getattr(board, "real_hardware", True))

    def target():
        return _run(board, controller, spec, ref, exc_l, dt, o, limits, live)

    if o.handle_signals and in_main_thread():
        return supervise(target, live, grace_s=o.stop_grace_s, hang_s=o.hang_timeout_s)
    return target()


def _prepare(board, controller, spec, reference_m, excitation_V, o: LoopOptions):
    """Every check of a run that needs no board: (reference, excitation, dt, limits)."""
    dt = float(o.dt_s if o.dt_s is not None else controller.dt_s)
    if abs(getattr(controller, "dt_s", dt) - dt) > 1e-12:
        raise ValueError(f"controller sample time {controller.dt_s} s differs from the loop's {dt} s")
    ref = [float(v) for v in reference_m]
    n = len(ref)
    if n < 1:
        raise ValueError("the reference must have at least one sample")
    exc_l = [0.0] * n
    if excitation_V is not None:
        ev = [float(v) for v in excitation_V][:n]
        exc_l[:len(ev)] = ev
    if o.cpu is not None:
        check_cpu(o.cpu)
    limits = _limits_for(board, spec, o)
    if o.safety is not None and o.safety.limit_V > limits.board_command_limit_V:
        from .limits import LimitError
        raise LimitError(f"the safety layer's board limit {o.safety.limit_V:g} V is above the limit in force "
                         f"{limits.board_command_limit_V:g} V")
    if o.safety is not None and o.safety.polarity != int(spec.motor_friction.polarity):
        raise ValueError(f"the safety layer writes with polarity {o.safety.polarity:+d}, the spec's wiring is "
                         f"{int(spec.motor_friction.polarity):+d} (motor_friction.polarity): build it with "
                         f"SafetyLayer(..., polarity={int(spec.motor_friction.polarity)})")
    if o.log_path is not None:
        from ballbeam.models.runlog import check_log_path
        check_log_path(o.log_path, overwrite=o.overwrite_log)
    return ref, exc_l, dt, limits


class _LogWriteFailed(Exception):
    """A row could not be written to the run log (disk full, ...): the run stops with ``log_error``."""


def _run(board: Board, controller, spec, ref, exc_l, dt, o: LoopOptions, limits: HardLimits, live: Live) -> LoopResult:
    n = len(ref)
    spin = float(o.spin_s) if o.spin_s is not None else math.inf   # busy-wait: see LoopOptions.spin_s
    meta = dict(o.meta or {})
    if o.cpu is not None:
        meta["cpu"] = int(o.cpu)
    real = live.real_board
    deadline_s = o.deadline_s
    affinity_was = None
    cal = calib.calibration_from_spec(spec, encoder_sign=o.encoder_sign)
    sl = o.safety if o.safety is not None else SafetyLayer(spec, dt, ramp_s=o.ramp_s, dry_run=o.dry_run,
                                                           low_pass=o.low_pass, polarity=cal.polarity)
    lim = spec.limits
    beam_angle = alpha_of(spec)      # a lever-arm rig's log also carries the beam angle, alpha

    # preallocated columns
    c_t = [0.0] * n
    c_x, c_th, c_cmd, c_b, c_u, c_ai, c_late, c_comp, c_cyc, c_idle = ([0.0] * n for _ in range(10))
    c_cnt = [0] * n
    c_al = [0.0] * n if beam_angle is not None else None
    c_fl = [0] * n
    est_rows: list[list[float]] = []
    starts = [0.0] * n

    beat = live.beat
    writer = None
    pacer = None
    period = None
    watchdog = False
    samples = 0
    stop_reason, stop_detail = "completed", ""
    board_errors: list[str] = []
    prio = "normal"
    gc_was = gc.isenabled()
    t_wall0 = time.perf_counter()
    started = False
    board_info: dict = {}
    est_names: list[str] = []
    failure: BaseException | None = None
    levelling: dict = {}
    k0 = 0

    with WindowsTimer():
        try:
            # --- start: 0 V, the encoder set to its zero count, controller reset ----------------
            if not board.is_open:
                board.open()
            sl.stop(board)
            if o.cpu is not None:
                affinity_was = pin(int(o.cpu))
            if o.zero_encoder:
                board.zero_encoder(calib.zero_counts(cal))
            controller.reset()
            sl.reset()
            est0 = controller.estimate() if hasattr(controller, "estimate") else {}
            est_names = list(est0)
            if o.priority:
                prio = raise_priority()
            want_hw = bool(o.realtime and board.hardware_clock)
            if o.log_path is not None:
                from ballbeam.models.runlog import RunLogWriter
                columns = log_columns(spec) + [f"est_{k}" for k in est_names] + ["flags"]
                m = run_meta(spec, controller, board.info(), cal, sl, dt, n, o.dry_run,
                          "hardware_clock" if want_hw else ("monotonic" if o.realtime else "none"),
                          o.watchdog_timeout_s, deadline_s, prio, meta, limits)
                writer = RunLogWriter(o.log_path, columns, m, flush_every_s=0.1, overwrite=o.overwrite_log)
                writer.open()
                live.log_path = writer.path
            if gc_was:
                # no collection pauses in the loop; what the bring-up left is freed first. The young
                # generations only: a full collection walks every object of the process (0.1-0.3 s
                # in a large one) and frees nothing the disabled collector would miss in the loop
                gc.collect(1)
                gc.disable()
            # last, so that neither expires nor fills its buffer before the first sample; the
            # amplifier is enabled only once the watchdog that disables it again is armed
            if o.watchdog_timeout_s > 0:
                watchdog = bool(board.watchdog_start(float(o.watchdog_timeout_s)))
            board.enable_amplifier()
            if want_hw and board.start_clock(1.0 / dt):
                pacer = BoardPacer(board, dt, o.clock)
            else:
                skip = real if o.skip_missed is None else bool(o.skip_missed)
                pacer = SoftPacer(board, dt, o.clock, o.sleep, spin, o.realtime, skip_missed=skip)
            period = Period(board, pacer, sl, cal, dt_s=dt, deadline_s=deadline_s, real=real, watchdog=watchdog,
                            request=live.request, clock=o.clock)
            board_info = board.info()
            started = True
            n_loop = n
            if o.level is not None:     # a real BB01: level, hold while the ball is placed (hardware/levelling.py)
                from .levelling import level_and_place
                live.set_phase("levelling")
                lv = level_and_place(period, sl, spec, dt, o.level, beat)
                levelling = lv.as_dict()
                k0 = lv.periods           # the pacer's grid goes on: the loop's first tick is the next one
                beat[0] = 0
                if lv.result != "placed":
                    n_loop = 0
                    if sl.reason is None:
                        stop_reason, stop_detail = lv.result, lv.detail
            live.set_phase("running")

            # --- the loop: the shared period (hardware/period.py), its timing and I/O around it ----
            step = controller.step
            estimate = getattr(controller, "estimate", None)
            sense, actuate = period.sense, period.actuate
            trip = sl.trip
            to_motor = calib.board_to_motor
            write_row = writer.write_row if writer is not None else None
            on_sample = o.on_sample
            clock = o.clock
            idle_board = getattr(board, "between_samples", None)
            idle_ctrl = getattr(controller, "between_samples", None)
            idle = idle_board is not None or idle_ctrl is not None
            for k in range(n_loop):
                beat[0] = k
                if k and idle:      # the idle time before tick k (module docstring)
                    t_i = clock()
                    if idle_ctrl is not None and sl.reason is None:
                        try:
                            idle_ctrl()
                        except Exception as e:  # noqa: BLE001 - as a failing step: stop the run safely
                            trip("controller_error", f"{type(e).__name__}: {e}")
                    if idle_board is not None:
                        idle_board()
                    c_idle[k - 1] = (clock() - t_i) * 1e6
                u_cmd = 0.0
                if sense(k + k0):
                    try:
                        u_cmd = step(period.x_m, period.theta_rad, ref[k]) + exc_l[k]
                    except Exception as e:  # noqa: BLE001 - any controller failure stops the run safely
                        trip("controller_error", f"{type(e).__name__}: {e}")
                        u_cmd = 0.0
                sent = actuate(u_cmd)
                x, th, counts, ai = period.x_m, period.theta_rad, period.counts, period.ai_V
                late, comp, flags, t_serv = period.late_s, period.computation_s, period.flags, period.t_served
                if estimate is not None:
                    try:
                        est = estimate()
                        ev = [float(est.get(nm, math.nan)) for nm in est_names]
                    except Exception:  # noqa: BLE001
                        ev = [math.nan] * len(est_names)
                else:
                    ev = []
                u_m = to_motor(cal, sent)
                t_k = k * dt
                c_t[k] = t_k
                c_cmd[k] = u_cmd
                c_b[k] = sent
                c_u[k] = u_m
                c_cnt[k] = counts
                c_ai[k] = ai
                c_x[k] = x
                c_th[k] = th
                if c_al is not None:
                    c_al[k] = beam_angle(th)
                c_late[k] = late * 1e6
                c_comp[k] = comp * 1e6
                c_fl[k] = flags
                est_rows.append(ev)
                starts[k] = t_serv
                samples = k + 1
                if write_row is not None:
                    row = [t_k, ref[k], exc_l[k], u_cmd, sent, u_m, counts, ai, x, th, late * 1e6, comp * 1e6, *ev, flags]
                    if c_al is not None:
                        row.insert(ALPHA_AT, c_al[k])
                    try:
                        write_row(row)
                    except OSError as e:     # the log's own failure, told apart from any other OSError
                        raise _LogWriteFailed(f"{type(e).__name__}: {e}") from None
                if on_sample is not None:
                    try:
                        on_sample(t_k, x, th, u_m, ref[k])
                    except Exception:  # noqa: BLE001 - a viewer must never stop the rig
                        on_sample = None
                c_cyc[k] = (clock() - t_serv) * 1e6
                if sl.reason is not None:
                    break
            if sl.reason is not None:
                stop_reason, stop_detail = sl.reason, sl.detail
        except KeyboardInterrupt:   # only without the supervisor (handle_signals off in the main thread)
            stop_reason, stop_detail = "interrupted", "Ctrl-C"
        except _LogWriteFailed as e:
            stop_reason, stop_detail = "log_error", str(e)
        except BoardError as e:
            if not started:
                failure = e
            elif sl.reason is not None:   # the board failed while stopping for another reason
                stop_reason, stop_detail = sl.reason, f"{sl.detail}; then {e}"
            else:
                stop_reason, stop_detail = "board_error", str(e)
        except Exception as e:  # noqa: BLE001 - whatever else failed, the way out is the same
            if not started:
                failure = e
            stop_reason, stop_detail = "error", f"{type(e).__name__}: {e}"
        finally:
            live.set_phase("stopping")
            prev_int = ignore_sigint()
            try:
                shutdown_board(board, sl, pacer, board_errors)
                if writer is not None:      # finished here, by the thread that writes it
                    if samples and stop_reason != "completed" and c_fl[samples - 1] & FLAG_STOPPED == 0:
                        c_fl[samples - 1] |= FLAG_STOPPED
                    try:
                        if failure is not None:
                            writer.finish("not_started", f"{type(failure).__name__}: {failure}", samples=samples)
                        else:
                            writer.finish(stop_reason, stop_detail, samples=samples,
                                          extra={"board_errors": list(board_errors),
                                                 "overruns": period.overruns if period else 0,
                                                 "deadline_misses": period.deadline_misses if period else 0,
                                                 **({"levelling": levelling} if levelling else {})})
                    except Exception as e:  # noqa: BLE001
                        board_errors.append(f"finish log: {type(e).__name__}: {e}")
            finally:
                restore_handlers(prev_int)
                if gc_was:
                    gc.enable()
                if affinity_was is not None:
                    unpin(affinity_was)
                live.set_phase("done")
    if failure is not None:
        raise failure
    if samples and stop_reason != "completed" and c_fl[samples - 1] & FLAG_STOPPED == 0:
        c_fl[samples - 1] |= FLAG_STOPPED
    wall = time.perf_counter() - t_wall0
    overruns = period.overruns if period else 0
    misses = period.deadline_misses if period else 0

    m = samples
    periods = np.diff(np.asarray(starts[:m])) if m > 1 else np.zeros(0)
    jitter = np.abs(periods - dt) * 1e6
    data = {"t": np.asarray(c_t[:m]), "reference": np.asarray(ref[:m]), "e": np.asarray(exc_l[:m]),
            "command_V": np.asarray(c_cmd[:m]), "board_V": np.asarray(c_b[:m]), "u": np.asarray(c_u[:m]),
            "raw_counts": np.asarray(c_cnt[:m]), "raw_ai_V": np.asarray(c_ai[:m]), "x": np.asarray(c_x[:m]),
            "theta": np.asarray(c_th[:m]), "late_us": np.asarray(c_late[:m]), "computation_us": np.asarray(c_comp[:m]),
            "flags": np.asarray(c_fl[:m], dtype=int)}
    if c_al is not None:
        data["alpha"] = np.asarray(c_al[:m])
    if est_names and est_rows:
        arr = np.asarray(est_rows[:m], dtype=float)
        for i, nm in enumerate(est_names):
            data[f"est_{nm}"] = arr[:, i]
    comp_us = c_comp[:m]
    return LoopResult(
        stop_reason=stop_reason, stop_detail=stop_detail, samples=m, planned_samples=n, dt_s=dt, overruns=overruns,
        pacing=pacer.kind if pacer is not None else "none", watchdog=watchdog, dry_run=bool(o.dry_run),
        period_jitter_p99_us=_pct(jitter, 99), period_jitter_max_us=float(jitter.max()) if jitter.size else 0.0,
        period_mean_us=float(periods.mean() * 1e6) if periods.size else 0.0, lateness_p99_us=_pct(c_late[:m], 99),
        computation_p50_us=_pct(comp_us, 50), computation_p99_us=_pct(comp_us, 99),
        computation_max_us=float(max(comp_us)) if m else 0.0, cycle_p99_us=_pct(c_cyc[:m], 99),
        idle_p99_us=_pct(c_idle[:m - 1], 99) if m > 1 else 0.0,
        idle_max_us=float(max(c_idle[:m - 1])) if m > 1 else 0.0, wall_time_s=wall,
        log_path=str(o.log_path) if o.log_path is not None else None, board=board_info or {"name": board.name},
        board_errors=board_errors, data=data,
        voltage_limit_V=float(getattr(controller, "voltage_limit_V", spec.motor_voltage_limit_V)),
        travel_m=lim.ball_travel_m, left_beam=bool(getattr(board, "left_beam", False)),
        deadline_misses=misses, limits=limits.as_dict(), levelling=levelling)


def run_scenario(board: Board, controller, spec, scenario, options: LoopOptions | None = None) -> LoopResult:
    """:func:`run_loop` for a :class:`~ballbeam.twin.scenario.Scenario` (reference and excitation)."""
    o = options if options is not None else LoopOptions()
    dt = float(o.dt_s or controller.dt_s)
    scenario.validate(spec, dt)
    n = scenario.n_samples(dt)
    t = np.arange(n) * dt
    ref = scenario.reference.sample(t)
    exc = None
    if scenario.excitation_V is not None:
        exc = np.zeros(n)
        ex = np.asarray(scenario.excitation_V, dtype=float)
        exc[:min(n, ex.size)] = ex[:n]
    return run_loop(board, controller, spec, ref, exc, o)
