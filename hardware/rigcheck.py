"""``rig check``: read every input channel of a board a number of times and say what it sees.

:func:`check_board` opens the board (it runs on the supervisor's board thread, as every
driver of a board does), writes 0 V to the motor output, takes the readings (a stop signal ends
them at the next one), then, unless told not to, runs the sign check
(:func:`~ballbeam.hardware.signcheck.sign_check`), and closes the board by the one shutdown
(a failed close is a :class:`~ballbeam.hardware.board.BoardError`); :func:`check_report` turns
the readings into the report (statistics per channel, the calibrated beam angle and ball
position of the rig's channels, and warnings).
"""

from __future__ import annotations

import math

import numpy as np

from . import calibration as calib

__all__ = ["check_board", "check_report", "channel_stats"]


def channel_stats(v) -> dict:
    v = np.asarray(v, dtype=float)
    return {"mean": float(np.mean(v)), "std": float(np.std(v)), "min": float(np.min(v)), "max": float(np.max(v))}


def check_board(board, spec, samples: int, *, sign: bool = True, options=None, live=None) -> dict:
    """Open ``board``, write 0 V, read every channel ``samples`` times, the sign check (``sign``), close;
    the report (``interrupted``: the stop reason of a signal that ended it early). ``live`` is the
    supervisor's (:class:`~ballbeam.hardware.stopping.Live`: its stop request, beat and phase)."""
    from .board import BoardError
    from .shutdown import shutdown_board
    from .stopping import Live

    reads: list[dict] = []
    live = live if live is not None else Live()
    request, beat = live.request, live.beat
    report_extra: dict = {}
    errors: list[str] = []
    written = 0.0
    info: dict = {}
    try:
        if not board.is_open:
            board.open()
        live.set_phase("running")      # the supervisor's hang check covers the readings and the pulse
        written = board.write(0.0)
        for k in range(int(samples)):
            if request:
                report_extra["interrupted"] = request.get("stop", "interrupted")
                break
            beat[0] = k
            reads.append(board.read_all())
        if sign and not request:
            from .signcheck import sign_check
            dt = 1.0 / spec.sampling.control_rate_Hz
            sc = sign_check(board, spec, dt, options, request=request, beat=beat)
            report_extra["sign_check"] = sc.as_dict()
            report_extra["sign_check_message"] = sc.message(spec)
            if request:
                report_extra["interrupted"] = request.get("stop", "interrupted")
        info = board.info()
        live.set_phase("stopping")
    except BaseException:
        if board.is_open:
            shutdown_board(board, None, None, [])   # the error in flight is the one to report
        raise
    shutdown_board(board, None, None, errors)
    if errors:
        raise BoardError(f"{board.name}: closing failed: {'; '.join(errors)}")
    if not reads:
        return {"board": info, "samples": 0, "warnings": [], **report_extra}
    report = check_report(reads, spec, written, info)
    report.update(report_extra)
    sc = report_extra.get("sign_check")
    if sc is not None and sc["result"] != "pass":
        report["warnings"].append(report_extra["sign_check_message"])
    return report


def check_report(reads: list[dict], spec, written_V: float, info: dict) -> dict:
    """The report of ``rig check`` for readings ``reads`` (each as :meth:`Board.read_all` returns)."""
    e = spec.electronics
    cal = calib.calibration_from_spec(spec)
    enc = {ch: np.array([r["encoder_counts"][ch] for r in reads], dtype=float) for ch in reads[0]["encoder_counts"]}
    ai = {ch: np.array([r["analog_V"][ch] for r in reads], dtype=float) for ch in reads[0]["analog_V"]}
    report: dict = {"board": info, "samples": len(reads), "motor_output_channel": e.motor_output_channel,
                    "motor_output_V": written_V,
                    "encoder_counts": {str(c): channel_stats(v) for c, v in enc.items()},
                    "analog_V": {str(c): channel_stats(v) for c, v in ai.items()}, "warnings": []}
    w = report["warnings"]
    if e.encoder_channel in enc:
        th = calib.counts_to_theta_rad(cal, float(enc[e.encoder_channel].mean()))
        report["theta_deg"] = math.degrees(th)
        if spec.layout == "lever_arm":     # the servo's angle; the beam's follows through the linkage
            from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
            report["alpha_deg"] = math.degrees(beam_angle_rad(lever_geometry(spec), th))
        lim = spec.measured_angle_limit_rad    # the beam's, or the lever-arm servo's
        if abs(th) > lim:
            what = "servo angle" if spec.layout == "lever_arm" else "beam angle"
            w.append(f"{what} {math.degrees(th):+.1f} deg is beyond the +-{math.degrees(lim):.0f} deg limit "
                     f"({'lever_arm.servo_angle_limit_rad' if spec.layout == 'lever_arm' else 'Table 3.1'})")
    else:
        w.append(f"no encoder channel {e.encoder_channel} on this board")
    if e.position_input_channel in ai:
        v = ai[e.position_input_channel]
        if not np.all(np.isfinite(v)):
            w.append("the position input reads NaN")
        else:
            x = calib.volts_to_x_m(cal, float(v.mean()))
            report["x_m"] = x
            report["x_noise_std_m"] = float(np.std([calib.volts_to_x_m(cal, float(s)) for s in v]))
            if abs(x) >= spec.limits.ball_travel_m:
                w.append(f"the position input reads {v.mean():.3f} V, i.e. x = {x:+.3f} m, at or beyond the beam's "
                         f"end: is the sensor wired to analog input {e.position_input_channel} and fed "
                         f"{e.sensor_supply_V} V?")
    else:
        w.append(f"no analog input {e.position_input_channel} on this board")
    return report
