"""The one way out of a board, for every driver of one (the loop, :mod:`~ballbeam.hardware.loop`; the
stepped ticker, :mod:`~ballbeam.hardware.tick`, which the Gymnasium rig env drives; ``rig check``):
0 V through the safety layer, the board's clock stopped, the board disarmed (amplifier disabled,
0 V on every output, the watchdog stopped, or left armed to expire where a 0 V write failed) and
closed, each step tried whatever the others did; Ctrl-C ignored meanwhile; and the run's metadata
for its log."""

from __future__ import annotations

import platform
import sys

from .board import Board
from .loop_types import software_version
from .safety import SafetyLayer
from .stopping import in_main_thread, restore_handlers

__all__ = ["ignore_sigint", "restore_handlers", "shutdown_board", "disarm", "run_meta"]


def ignore_sigint() -> dict:
    """Ignore Ctrl-C while the outputs are zeroed and the board closed (main thread, no supervisor)."""
    if not in_main_thread():
        return {}
    import signal
    try:
        return {signal.SIGINT: signal.signal(signal.SIGINT, signal.SIG_IGN)}
    except (ValueError, OSError):
        return {}


def _attempt(errors: list[str], what: str, fn) -> bool:
    for _ in range(2):  # once more if Ctrl-C lands in the middle
        try:
            fn()
            return True
        except KeyboardInterrupt:
            continue
        except Exception as e:  # noqa: BLE001
            errors.append(f"{what}: {type(e).__name__}: {e}")
            return False
    return False


def disarm(board: Board, sl: SafetyLayer | None, pacer, errors: list[str]) -> None:
    """0 V, the clock stopped, the amplifier disabled, 0 V again, and the watchdog stopped only if the
    0 V writes succeeded (else it stays armed to expire, and the errors say so); the board stays open.
    A board with a ``disarm`` of its own (a Quanser card: every output, and the wait for the expiry)
    does the last three its way."""
    ok = _attempt(errors, "write 0 V", (lambda: sl.stop(board)) if sl is not None else (lambda: board.write(0.0)))
    if pacer is not None:
        _attempt(errors, "stop clock", pacer.stop)
    own = getattr(board, "disarm", None)
    if own is not None:
        errors.extend(own())
        return
    _attempt(errors, "disable the amplifier", board.disable_amplifier)
    ok = _attempt(errors, "write 0 V", lambda: board.write(0.0)) or ok
    if ok:
        _attempt(errors, "stop watchdog", board.watchdog_stop)
    else:
        errors.append("0 V could not be written: the watchdog is left armed to expire")


def shutdown_board(board: Board, sl: SafetyLayer | None, pacer, errors: list[str]) -> None:
    """The way out: :func:`disarm`, then close (0 V once more first); a failed close is reported."""
    disarm(board, sl, pacer, errors)
    for err in board.safe_close():
        errors.append(f"close: {err}")


def run_meta(spec, controller, board_info, cal, sl, dt, n, dry_run, pacing, wd_timeout, deadline_s, prio,
          extra, limits) -> dict:
    import dataclasses
    import datetime
    sections = {s: dataclasses.asdict(getattr(spec, s)) for s in
                ("environment", "ball", "beam", "motor", "motor_friction", "electronics", "limits", "sampling")}
    m = {
        "source": "rig" if not str(board_info.get("name", "")).startswith("virtual") else "virtual_rig",
        "board": board_info,
        "software": {"ballbeam": software_version(), "python": sys.version.split()[0], "platform": platform.platform()},
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "dt_s": dt,
        "planned_samples": n,
        "dry_run": bool(dry_run),
        "pacing_requested": pacing,
        "watchdog_timeout_s": float(wd_timeout or 0.0),
        "deadline_s": deadline_s,
        "priority": prio,
        "calibration": cal.as_dict(),
        "safety": {"board_limit_V": sl.limit_V, "theta_limit_rad": sl.theta_limit_rad, "x_limit_m": sl.x_limit_m,
                   "max_encoder_step_counts": sl.max_step, "ramp_s": sl.ramp_s, "dry_run": sl.dry_run},
        "controller_class": type(controller).__name__,
        "voltage_limit_V": float(getattr(controller, "voltage_limit_V", spec.motor_voltage_limit_V)),
        "travel_m": spec.limits.ball_travel_m,
        "spec": spec.source,
        "spec_values": sections,
        "flags": {"1": "ramp", "2": "clipped", "4": "dry_run", "8": "overrun", "16": "stopped"},
        "limits_in_force": limits.as_dict(),
    }
    if extra:
        m.update(extra)
    return m
