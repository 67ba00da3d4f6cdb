"""The loop's options and result, and the run log's columns (:mod:`~ballbeam.hardware.loop` runs it)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .safety import SafetyLayer

__all__ = ["LoopOptions", "LoopResult", "LOG_COLUMNS", "log_columns", "alpha_of", "ALPHA_AT", "software_version"]

#: Columns of the bridge's run log before the controller's ``est_*`` states and the flags.
LOG_COLUMNS = ("t", "reference", "e", "command_V", "board_V", "u", "raw_counts", "raw_ai_V", "x", "theta",
               "late_us", "computation_us")
#: where a lever-arm rig's log puts ``alpha``, the beam angle (right after ``theta``, the servo's)
ALPHA_AT = LOG_COLUMNS.index("theta") + 1


def log_columns(spec) -> list[str]:
    """The log's columns before the ``est_*`` states and the flags: :data:`LOG_COLUMNS`, and on a
    lever-arm rig (``--spec bb01``) ``alpha`` after ``theta`` (the encoder reads the servo's angle)."""
    cols = list(LOG_COLUMNS)
    if alpha_of(spec) is not None:
        cols.insert(ALPHA_AT, "alpha")
    return cols


def alpha_of(spec):
    """``theta_rad -> alpha_rad``, the beam angle the linkage gives at a servo angle, on a lever-arm
    rig (closed form, ``models.build_lever.beam_angle_rad``); None where the beam is on the shaft."""
    if getattr(spec, "layout", "direct") != "lever_arm":
        return None
    from functools import partial

    from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
    return partial(beam_angle_rad, lever_geometry(spec))


def software_version() -> str:
    try:
        from importlib.metadata import version
        return version("ballbeam")
    except Exception:  # noqa: BLE001
        return "unknown"


@dataclass(frozen=True)
class LoopOptions:
    """How a board is run, by :func:`~ballbeam.hardware.loop.run_loop` or one period at a time by
    :class:`~ballbeam.hardware.tick.Ticker` (the Gymnasium rig env's): the one options class of a rig
    run (SI units; every field has the rig's default).

    Attributes
    ----------
    dt_s : float, optional
        Control period; default the controller's.
    log_path : str or Path, optional
        Where the run log goes (CSV + ``.meta.json`` sidecar); none written if None.
    overwrite_log : bool
        Replace an existing log at ``log_path`` (refused otherwise, before anything runs).
    meta : mapping, optional
        Extra metadata for the log (controller, gains, ...).
    dry_run : bool
        Read, check and compute, but write 0 V.
    ramp_s : float
        Soft start (s), see :class:`~ballbeam.hardware.safety.SafetyLayer`.
    low_pass : bool
        The App. F.4.2 command low-pass.
    realtime : bool
        Pace the loop; False runs a virtual board as fast as it goes (tests).
    deadline_s : float
        On a real board, a sample served later than this after its tick stops the run
        (default 20 periods); on a virtual one it is counted.
    watchdog_timeout_s : float
        The board's watchdog timeout; 0 leaves it off (on a real board only with
        ``accept_spec_limits``, as is anything above 0.1 s).
    accept_spec_limits : bool
        The acknowledgement that a spec widening the rig's hard limits, or the watchdog
        settings above, are meant (:func:`~ballbeam.hardware.limits.check_hard_limits`).
    spin_s : float, optional
        How long before a tick the monotonic pacer stops sleeping and spins. Default: the
        whole period, i.e. busy-wait (one core at 100 %).
    clock, sleep : callables
        Time source (s) and sleep, injectable for tests.
    handle_signals : bool
        Stop cleanly on every stop signal (:data:`~ballbeam.hardware.stopping.STOP_SIGNALS`); from
        the main thread this runs the board's work on the supervisor's board thread, so that a hung
        driver call cannot hold the process (:mod:`~ballbeam.hardware.stopping`).
    stop_grace_s : float
        How long after a signal the loop may take to end before the process is ended.
    hang_timeout_s : float, optional
        A real board's call that has not returned for this long while running ends the
        process (None: never). Only with ``handle_signals`` from the main thread, which wakes
        every ``hang_timeout_s / 4`` to check (on any board; with None only for a signal or
        the loop's end: :func:`~ballbeam.hardware.stopping.supervise`).
    priority : bool
        Ask the OS for a real-time priority for the loop's thread (best effort; logged).
    encoder_sign : int
        See :func:`~ballbeam.hardware.calibration.calibration_from_spec`.
    safety : SafetyLayer, optional
        A preconfigured safety layer (its limits may only be tighter than the spec's).
    on_sample : callable, optional
        Called once per sample with ``(t_s, x_m, theta_rad, u_motor_V, reference_m)`` after the
        sample is written and logged; it must not block. If it raises it is dropped.
    cpu : int, optional
        Pin the loop's thread to this CPU for the run (Linux; logged).
    level : LevelStart, optional
        Level the beam before the first sample and hold it level while a person places the ball
        (:func:`~ballbeam.hardware.levelling.level_and_place`: a real BB01's start, ``rig run``'s
        choice by :func:`~ballbeam.hardware.levelling.levels_before_run`); None starts the loop at once.
    zero_encoder : bool
        Set the encoder to its zero count (:func:`~ballbeam.hardware.calibration.zero_counts`) at the
        start; False keeps the count as it is (after the sign check, which set it).
    skip_missed : bool, optional
        The monotonic pacer skips whole ticks that were missed (None: on a real board only; True
        keeps a paced virtual board on the clock's grid after a pause, as the Gymnasium env does).
    """

    dt_s: float | None = None
    log_path: str | Path | None = None
    overwrite_log: bool = False
    meta: Mapping[str, Any] | None = None
    dry_run: bool = False
    ramp_s: float = 1.0
    low_pass: bool = True
    realtime: bool = True
    deadline_s: float = 0.02
    watchdog_timeout_s: float = 0.1
    accept_spec_limits: bool = False
    spin_s: float | None = None
    clock: Callable[[], float] = time.perf_counter
    sleep: Callable[[float], None] = time.sleep
    handle_signals: bool = True
    stop_grace_s: float = 1.0
    hang_timeout_s: float | None = 1.0
    priority: bool = False
    encoder_sign: int = 1
    safety: SafetyLayer | None = None
    on_sample: Callable[[float, float, float, float, float], None] | None = None
    cpu: int | None = None
    skip_missed: bool | None = None
    zero_encoder: bool = True
    level: Any = None            # hardware.levelling.LevelStart

    def __post_init__(self):
        def pos(name, v, zero_ok=False):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
                raise ValueError(f"{name} must be a {'non-negative' if zero_ok else 'positive'} finite number, got {v!r}")
        if self.dt_s is not None:
            pos("dt_s", self.dt_s)
        pos("deadline_s", self.deadline_s)
        pos("ramp_s", self.ramp_s, zero_ok=True)
        pos("watchdog_timeout_s", self.watchdog_timeout_s, zero_ok=True)
        pos("stop_grace_s", self.stop_grace_s)
        if self.hang_timeout_s is not None:
            pos("hang_timeout_s", self.hang_timeout_s)
        if self.spin_s is not None:
            pos("spin_s", self.spin_s, zero_ok=True)
        if self.encoder_sign not in (-1, 1):
            raise ValueError(f"encoder_sign must be -1 or +1, got {self.encoder_sign!r}")


@dataclass
class LoopResult:
    """What a run of :func:`run_loop` did (SI units unless the name says otherwise)."""

    stop_reason: str
    stop_detail: str
    samples: int
    planned_samples: int
    dt_s: float
    overruns: int
    pacing: str
    watchdog: bool
    dry_run: bool
    period_jitter_p99_us: float
    period_jitter_max_us: float
    period_mean_us: float
    lateness_p99_us: float
    computation_p50_us: float
    computation_p99_us: float
    computation_max_us: float
    cycle_p99_us: float
    wall_time_s: float
    log_path: str | None
    board: dict
    board_errors: list[str] = field(default_factory=list)
    data: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    voltage_limit_V: float = 24.0
    travel_m: float = 0.35
    left_beam: bool = False
    deadline_misses: int = 0
    limits: dict = field(default_factory=dict)
    idle_p99_us: float = 0.0    # the board's and controller's work in the loop's idle time (hardware/loop.py)
    idle_max_us: float = 0.0
    levelling: dict = field(default_factory=dict)   # the levelled start's outcome (hardware.levelling.LevelOutcome)

    @property
    def completed(self) -> bool:
        return self.stop_reason == "completed"

    def metrics(self) -> dict:
        """The run's control metrics as ``ballbeam simulate`` reports them (measured x, theta)."""
        d = self.data
        if self.samples < 2 or "t" not in d:
            return {}
        from ballbeam.control.metrics import run_metrics
        return run_metrics(d["t"], d["reference"], d["x"], d["theta"], d["u"], voltage_limit_V=self.voltage_limit_V,
                           travel_m=self.travel_m, left_beam=self.left_beam)

    def timing(self) -> dict:
        return {"samples": self.samples, "planned_samples": self.planned_samples, "overruns": self.overruns,
                "period_jitter_p99_us": self.period_jitter_p99_us, "period_jitter_max_us": self.period_jitter_max_us,
                "period_mean_us": self.period_mean_us, "lateness_p99_us": self.lateness_p99_us,
                "computation_p50_us": self.computation_p50_us, "computation_p99_us": self.computation_p99_us,
                "computation_max_us": self.computation_max_us, "cycle_p99_us": self.cycle_p99_us,
                "idle_p99_us": self.idle_p99_us, "idle_max_us": self.idle_max_us,
                "deadline_misses": self.deadline_misses, "pacing": self.pacing, "watchdog": self.watchdog,
                "wall_time_s": self.wall_time_s}

    def summary(self) -> dict:
        """Metrics, timing and the stop reason as one JSON-able dict."""
        out = dict(self.metrics())
        out.update(self.timing())
        out.update({"stop_reason": self.stop_reason, "stop_detail": self.stop_detail, "dry_run": self.dry_run,
                    "log": self.log_path, "board": self.board.get("name"), "board_errors": list(self.board_errors)})
        if self.levelling:
            out["levelling"] = dict(self.levelling)
        return out
