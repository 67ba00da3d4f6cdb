"""``ballbeam rig``: run a controller on the rig (or the virtual rig), check the board.

``rig run`` runs the same runtime controller the twin runs, at 1 kHz, through the safety
layer (+-4.8 V at the board, NaN -> 0 V and stop, angle and travel limits, soft start,
command low-pass, deadline, watchdog) and logs every sample. ``rig check`` opens the
board, reads every input channel, writes 0 V and reports what it saw. Neither touches a
board before all arguments are parsed; ``--help`` never does.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ._args import add_controller_args, add_spec_arg

_BOARD_HELP = ("'virtual' (the twin behind the board interface) or a Quanser HIL card type: q4 (the thesis' rig), "
               "q2_usb, q8_usb or qpid_e (an SRV02 rig such as --spec bb01), ...")


def _add_board_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("board")
    g.add_argument("--board", default="virtual", metavar="KIND", help=_BOARD_HELP + " (default virtual)")
    g.add_argument("--card-id", default="0", help="Quanser card identifier (default 0: the first card of its type)")
    g.add_argument("--plant", choices=["twin", "nonlinear", "linear"], default="twin",
                   help="virtual board: the plant behind it (default the MuJoCo twin)")
    g.add_argument("--no-hardware-clock", action="store_true",
                   help="Quanser board: pace by the host's monotonic clock instead of the board's")
    g.add_argument("--skip-sign-check", action="store_true",
                   help="skip the sign check (a short, low open-loop pulse each way through the safety layer that "
                        "confirms the encoder moves the way motor_friction.polarity says) before the run or after "
                        "the readings (default: run it; a dry run never pulses)")


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    from .cmd_simulate import add_scenario_args

    p = sub.add_parser(name, help="run a controller on the rig or the virtual rig; check the board",
                       description="The hardware bridge: the twin's controller on the Quanser Q4 rig (App. F) "
                                   "or on the virtual rig, with the safety layer in the way of every command.")
    rs = p.add_subparsers(dest="rig_command", metavar="{run,check}")
    r = rs.add_parser("run", help="run a controller at 1 kHz through the safety layer, logging every sample",
                      description="Run a controller on the board. Safety, from the spec (at most its built-in "
                                  "rig's without --accept-spec-limits): the board output stays within "
                                  "+-4.8 V (App. F.4.2; bb01: 10 V); NaN/inf commands, readings beyond +-30 deg or "
                                  "+-0.35 m (Table 3.1; bb01: the servo's 56 deg, 0.19 m), encoder jumps, a missed deadline (on a real board), a board error, "
                                  "Ctrl-C or SIGTERM write 0 V and stop. Level the beam by hand before "
                                  "starting: the encoder is zeroed at start (Sec. 6.1.2). A BB01 on a board "
                                  "(--spec bb01 --board q2_usb, ...) is zeroed at rest instead, as Quanser's code "
                                  "does: after the sign check the run levels its beam, holds it level while "
                                  "you place the ball and press Enter, then starts the loop (docs/bb01.md).")
    add_controller_args(r)
    _add_board_args(r)
    add_scenario_args(r)
    s = r.add_argument_group("safety and timing")
    s.add_argument("--dry-run", action="store_true", help="read the sensors and run the controller, write 0 V")
    s.add_argument("--ramp", type=float, default=1.0, help="soft start: ramp the command over this many s (default 1)")
    s.add_argument("--deadline-ms", type=float, default=20.0,
                   help="a sample served later than this after its tick stops a real board's run; on the "
                        "virtual board it is counted (deadline_misses) and the run goes on (default 20 ms)")
    s.add_argument("--watchdog-ms", type=float, default=100.0,
                   help="board watchdog timeout (outputs to 0 V if the loop stalls); 0 (off) or above 100 ms "
                        "needs --accept-spec-limits (default 100 ms)")
    s.add_argument("--accept-spec-limits", action="store_true",
                   help="allow a spec that widens the rig's hard limits (board command limit, beam angle, travel, "
                        "amplifier and motor ratings) beyond the default rig's, and the watchdog settings above; "
                        "board limit x amplifier gain stays within the motor's rated voltage (default off)")
    s.add_argument("--priority", action="store_true", help="ask the OS for a real-time priority (best effort)")
    s.add_argument("--cpu", type=int, default=None, metavar="N",
                   help="pin the loop to CPU N (Linux) and a --rerun stream to the others; default not pinned")
    s.add_argument("--encoder-sign", type=int, choices=[-1, 1], default=1,
                   help="+1 if the encoder counts up as the beam tilts positive (default)")
    s.add_argument("--ball-placed", action="store_true",
                   help="a BB01 on a board: the ball is on the beam where the run should start, so once the "
                        "beam is level the loop starts without waiting for Enter (needed when standard input "
                        "is not a terminal; a ball not within the travel limit stops the loop's first sample); "
                        "default off: wait for Enter")
    r.add_argument("--out", metavar="DIR", default=None,
                   help="folder to write the run into: DIR/run.csv (the run log), DIR/run.meta.json (its metadata) "
                        "and, with --rerun save, DIR/run.rrd; a new or empty one (--overwrite: a non-empty one) "
                        "(default: a new out/rig-run-<UTC time>/)")
    r.add_argument("--overwrite", action="store_true",
                   help="write into a non-empty --out, replacing its run.csv, run.meta.json and run.rrd "
                        "(default: refuse)")
    r.add_argument("--no-log", action="store_true",
                   help="write no run log (DIR/run.csv and its sidecar); --rerun save still writes DIR/run.rrd")
    r.add_argument("--json", action="store_true", help="print the run's metrics and timing as one JSON object")
    v = r.add_argument_group("live view (Rerun)")
    v.add_argument("--rerun", nargs="?", const="save", choices=["save", "serve", "spawn"], default=None,
                   help="stream the rig and its twin to Rerun: save (DIR/run.rrd; --rerun alone), serve (web viewer "
                        "on localhost), spawn (native viewer) (default: no stream)")
    v.add_argument("--rerun-twin", choices=["shadow", "closed-loop", "both", "none"], default="shadow",
                   help="shadow: the twin fed the rig's voltage (model error); closed-loop: the twin running the "
                        "same controller and reference (performance); both: the shadow twin as the ghost (twin/...) "
                        "and the closed-loop twin's signals beside it (closed_loop/...)")
    v.add_argument("--rerun-rate", type=float, default=100.0, help="rows per second streamed (default 100)")
    v.add_argument("--rerun-resync", type=float, default=0.0, metavar="S",
                   help="put the shadow twin back on the rig's measured state every S seconds (a fit over the last "
                        "0.3 s), so its gap is the model's error over that horizon, not the unstable open loop's "
                        "drift; default 0, never")
    add_spec_arg(r)

    c = rs.add_parser("check", help="open the board, read every channel, write 0 V, check the sign, report",
                      description="Open the board, read every input channel a number of times, write 0 V to the "
                                  "motor output and report what it sees (with the calibrated ball position and "
                                  "beam angle of the rig's channels); then the sign check (a short, low pulse each "
                                  "way: with the amplifier switched off give --skip-sign-check).")
    _add_board_args(c)
    c.add_argument("--samples", type=int, default=100, help="readings to take, 1 to 100000 (default 100)")
    c.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_spec_arg(c)
    return p


def run(args) -> int:
    cmd = getattr(args, "rig_command", None)
    if cmd == "run":
        return _run(args)
    if cmd == "check":
        return _check(args)
    from .cli import UserError
    raise UserError("rig needs a subcommand: run or check")


def _open(args, spec, dt, *, scenario=None, chain=None):
    """The board of ``--board`` (not opened), with its backend's own options."""
    from ballbeam.hardware.backends import open_board
    from ballbeam.hardware.board import BoardError

    if args.board == "virtual":
        kw = {"plant": args.plant}
        if scenario is not None:
            kw.update(x0_m=scenario.x0_m, push=scenario.push, seed=getattr(args, "seed", 0), chain=chain)
        return open_board("virtual", spec, dt_s=dt, **kw)
    if scenario is not None:
        if scenario.push is not None:
            raise BoardError("--push works on the virtual board only: push the real ball by hand")
        if scenario.x0_m != 0.0:
            raise BoardError("--x0 works on the virtual board only: place the real ball by hand")
    return open_board(args.board, spec, dt_s=dt, card_id=args.card_id,
                      use_hardware_clock=not args.no_hardware_clock)


def _supervisor():
    """The one supervisor of a board's driver (hardware/stopping.py), with the loop's default grace and hang times."""
    from ballbeam.hardware.loop import LoopOptions
    from ballbeam.hardware.stopping import Supervisor
    o = LoopOptions()
    return Supervisor(grace_s=o.stop_grace_s, hang_s=o.hang_timeout_s)


def _stopped_before(reason: str) -> int:
    """A stop signal before the run took the board over: the board is closed at 0 V; 128 + its number."""
    from ballbeam.hardware.stopping import signal_exit_status
    print(f"ballbeam rig: {reason} before the run started; the board is closed at 0 V", file=sys.stderr)
    return signal_exit_status(reason) or 1


def run_folder(args) -> str | None:
    """The folder ``rig run`` writes (DIR/run.csv, DIR/run.meta.json, DIR/run.rrd): ``--out``, or a new
    ``out/rig-run-<UTC time>/`` (:func:`~ballbeam.tools._args.default_out_path`); None where nothing is written
    (``--no-log`` without ``--rerun save``)."""
    if args.no_log and args.rerun != "save":
        return None
    from ._args import default_out_path
    return args.out or default_out_path("rig-run")


def _validate_run(args, spec, dt):
    """Every check of ``rig run`` that needs no board and builds nothing heavy."""
    from ballbeam.hardware.limits import check_hard_limits
    from ballbeam.models.runlog import check_log_path

    from . import _validate as V
    from .cli import UserError

    if args.no_command_limit or args.no_command_filter:
        raise UserError("the board's command limit and low-pass are part of the safety layer and stay on")
    if args.delay:
        raise UserError("--delay is a simulation option; the rig has its own delay")
    if args.board != "virtual" and getattr(args, "physics_dt", None) is not None:   # it would do nothing there
        raise UserError("--physics-dt is the virtual board's physics step; a real board has its own physics")
    V.number("--ramp", args.ramp, lo=0.0, hi=60.0, why="the soft start, s")
    V.number("--deadline-ms", args.deadline_ms, lo=0.0, lo_open=True, hi=1000.0,
             why="a sample later than this stops the run; above 1 s the ball is long gone")
    V.number("--watchdog-ms", args.watchdog_ms, lo=0.0, hi=10000.0, why="the board's watchdog timeout")
    V.rate_Hz("control rate (1/--dt)", 1.0 / dt)
    if args.rerun:
        V.number("--rerun-rate", args.rerun_rate, lo=0.0, lo_open=True, hi=1e4, why="rows per second streamed")
        V.number("--rerun-resync", args.rerun_resync, lo=0.0, hi=V.MAX_DURATION_S, why="s")
    limits = check_hard_limits(spec, watchdog_timeout_s=args.watchdog_ms / 1e3, accept=args.accept_spec_limits,
                               real_board=args.board != "virtual")
    if _levels(args, spec, args.board != "virtual") and not args.ball_placed and not _stdin_is_terminal():
        raise UserError("a BB01 on a board levels its beam, then waits for Enter once you have placed the ball, "
                        "and standard input is not a terminal: run it from one, or give --ball-placed if the ball "
                        "is already where the run should start")
    from pathlib import Path
    folder = run_folder(args)
    if folder is None and args.out:
        raise UserError("--out: --no-log without --rerun save writes nothing there; drop --out or --no-log")
    log = rrd = None
    if folder is not None:
        V.check_output_dir(folder, "--out", overwrite=args.overwrite)      # the one check: no clobbering
        if not args.no_log:
            log = str(Path(folder) / "run.csv")
            check_log_path(log, overwrite=args.overwrite)
        if args.rerun == "save":
            rrd = str(Path(folder) / "run.rrd")
            V.check_output_file(rrd, "--out", overwrite=args.overwrite)
    return limits, log, rrd


def _levels(args, spec, real_board: bool) -> bool:
    """Whether this run levels the beam and waits for the ball before its loop (a real BB01's run; a dry run
    writes 0 V and levels nothing)."""
    from ballbeam.hardware.levelling import levels_before_run
    return levels_before_run(spec, real_board) and not args.dry_run


def _stdin_is_terminal() -> bool:
    try:
        return bool(sys.stdin is not None and sys.stdin.isatty())
    except (AttributeError, ValueError, OSError):
        return False


PLACE_PROMPT = ("place the ball on the beam at its centre, then press Enter (Ctrl-C stops at 0 V; Ctrl-D gives "
                "up) ")


def _level_start(args, board):
    """The levelled start of a real BB01's run (hardware/levelling.py): the prompt on the terminal, or none
    with --ball-placed."""
    from ballbeam.hardware.levelling import LevelStart, ask_on_terminal

    def say(line):
        print(f"{board.name}: {line}", file=sys.stderr, flush=True)

    if args.ball_placed:
        return LevelStart(placing=None, say=lambda line: say(f"{line}; --ball-placed: the loop starts"))
    return LevelStart(placing=lambda: ask_on_terminal(f"{board.name}: {PLACE_PROMPT}"), say=say)


def _run(args) -> int:
    from ballbeam.hardware.loop import LoopOptions, run_scenario
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.scenario import ScenarioError

    from . import _validate as V
    from ._args import controller_from_args
    from .cli import UserError
    from .cmd_simulate import scenario_from_args

    V.check_args(args)
    spec = load_spec(args.spec)
    if args.dt is not None:
        V.number("--dt", args.dt, lo=1.0 / V.MAX_RATE_HZ, hi=1.0 / V.MIN_RATE_HZ, why="s, the control period")
    dt = args.dt if args.dt is not None else 1.0 / spec.sampling.control_rate_Hz
    limits, log, rrd = _validate_run(args, spec, dt)
    sc, chain = scenario_from_args(args, spec, dt)
    V.samples_budget(sc.duration_s, dt, what="the run", bytes_per_sample=V.RIG_BYTES_PER_SAMPLE)
    vlim = args.voltage_limit if args.voltage_limit is not None else spec.motor_voltage_limit_V
    if not (math.isfinite(vlim) and vlim > 0):
        raise ScenarioError(f"--voltage-limit must be positive, got {vlim}")
    others = None
    if args.cpu is not None:
        from ballbeam.hardware.realtime import check_cpu
        try:
            others = sorted(check_cpu(args.cpu) - {args.cpu}) or None
        except ValueError as exc:
            raise UserError(f"--cpu: {exc}") from None
    ctrl, desc = controller_from_args(args, spec, dt, vlim)
    if rrd is not None:                  # every check is done: the --out folder the recording goes into
        from pathlib import Path
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
    streamer = _start_streamer(args, spec, dt, ctrl, rrd, others)   # before any board: no window with one open
    try:
        with _supervisor() as sup:
            push = None if streamer is None else streamer.push
            out = sup.call(lambda: _run_board(args, spec, dt, sc, chain, ctrl, desc, limits, log, sup.live, push))
    finally:
        if streamer is not None:
            _close_streamer(args, streamer)
    if isinstance(out, str):          # a stop signal before the loop took the board over
        return _stopped_before(out)
    return _report_run(args, out)


def _start_streamer(args, spec, dt, ctrl, rrd, others):
    if not args.rerun:
        return None
    import copy

    from ballbeam.twin.rerun_live import LiveStreamer

    from .cli import UserError
    twins = {"shadow": ("shadow",), "closed-loop": ("closed-loop",), "both": ("shadow", "closed-loop"),
             "none": ()}[args.rerun_twin]
    try:
        streamer = LiveStreamer(spec, dt, sink=args.rerun, save_path=rrd, twins=twins,
                                controller=copy.deepcopy(ctrl), rate_Hz=args.rerun_rate,
                                resync_s=args.rerun_resync, cpus=others).start()
    except (RuntimeError, ValueError, OSError) as exc:
        raise UserError(f"--rerun: {exc}") from None
    if streamer.url:
        print(f"live view at {streamer.url}", file=sys.stderr)
    return streamer


def _close_streamer(args, streamer) -> None:
    if args.rerun == "serve":
        import time
        print("run over; the web viewer stays up until Ctrl-C", file=sys.stderr)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    streamer.close()
    for line in streamer.report():
        print(line, file=sys.stderr)


def _run_board(args, spec, dt, sc, chain, ctrl, desc, limits, log, live, on_sample):
    """On the supervisor's board thread: open, the sign check, the run. A str: the stop reason of a
    signal that came before the loop took the board over (the board then closed at 0 V)."""
    import dataclasses

    from ballbeam.hardware.loop import LoopOptions, run_scenario
    from ballbeam.hardware.signcheck import SignCheckError, sign_check

    board = _open(args, spec, dt, scenario=sc, chain=chain)
    live.real_board = bool(getattr(board, "real_hardware", True))
    meta = {"controller": desc, "controller_name": args.controller,
            "scenario": {"duration_s": sc.duration_s, "reference_kind": args.reference_kind,
                         "reference": args.reference, "x0_m": sc.x0_m,
                         "excitation": sc.excitation_V is not None}}
    opts = LoopOptions(dt_s=dt, log_path=log, overwrite_log=args.overwrite, meta=meta, dry_run=args.dry_run,
                       ramp_s=args.ramp, deadline_s=args.deadline_ms / 1e3,
                       watchdog_timeout_s=args.watchdog_ms / 1e3, accept_spec_limits=args.accept_spec_limits,
                       priority=args.priority, encoder_sign=args.encoder_sign, cpu=args.cpu)
    try:
        board.open()      # here, so that a board that cannot be opened is one line before the limits line
        if live.request:
            board.safe_close()
            return live.request["stop"]
        print(f"{board.name}: {limits.describe()}", file=sys.stderr)
        signed = not (args.skip_sign_check or args.dry_run)
        if signed:
            live.set_phase("running")          # the supervisor's hang check covers the pulse's periods
            check = sign_check(board, spec, dt, opts, request=live.request, beat=live.beat)
            live.set_phase("starting")
            if live.request:
                board.safe_close()
                return live.request["stop"]
            if not check.ok:
                board.safe_close()
                raise SignCheckError(check.message(spec))
            print(check.message(spec), file=sys.stderr)
        level = _level_start(args, board) if _levels(args, spec, live.real_board) else None
        opts = dataclasses.replace(opts, zero_encoder=not signed, on_sample=on_sample, level=level)
        return run_scenario(board, ctrl, spec, sc, opts)
    except BaseException:
        board.safe_close()   # whatever ended us before the loop took the board over: 0 V, closed
        raise


def _report_run(args, res) -> int:
    from ballbeam.hardware.stopping import signal_exit_status
    summ = res.summary()
    if args.json:
        print(json.dumps({"controller": args.controller, **summ}, default=_jsonable))
    else:
        what = "dry run" if args.dry_run else "run"
        print(f"{args.controller} on {res.board.get('name', args.board)}: {what} of {res.samples}/{res.planned_samples} "
              f"samples, stop: {res.stop_reason}{' (' + res.stop_detail + ')' if res.stop_detail else ''}")
        for k, v in summ.items():
            if k in ("stop_reason", "stop_detail", "board", "levelling"):
                continue
            print(f"  {k:24s} {v:10.4f}" if isinstance(v, float) else f"  {k:24s} {v!s:>10}")
        lv = res.levelling
        if lv:
            when = (f"level in {lv['level_s']:.1f} s, the ball placed {lv['wait_s']:.1f} s later"
                    if lv["level_s"] is not None else "never level")
            print(f"  levelling: {lv['result']} after {lv['periods']} periods ({when}; theta "
                  f"{math.degrees(lv['theta_rad']):+.2f} deg, held by {lv['hold_V']:+.2f} V at the motor, the "
                  f"model's {lv['model_hold_V']:+.2f} V)")
    if res.deadline_misses:
        print(f"{res.deadline_misses} of {res.samples} samples were served more than {args.deadline_ms:g} ms late "
              f"(--deadline-ms): counted, not fatal, on the virtual board; every sample was run and logged. "
              f"A real board stops at the first.", file=sys.stderr)
    if res.board_errors:
        print(f"ballbeam rig: error: stopping the board: {'; '.join(res.board_errors)}", file=sys.stderr)
        return 1
    if res.completed:
        return 0
    return signal_exit_status(res.stop_reason) or 1


def _jsonable(o):
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


def _check(args) -> int:
    from ballbeam.hardware.rigcheck import check_board
    from ballbeam.models.spec import load_spec

    from . import _validate as V

    V.integer("--samples", args.samples, lo=1, hi=100_000, why="readings kept in memory")
    spec = load_spec(args.spec)
    dt = 1.0 / spec.sampling.control_rate_Hz

    def job(live):
        board = _open(args, spec, dt)
        live.real_board = bool(getattr(board, "real_hardware", True))
        return check_board(board, spec, args.samples, sign=not args.skip_sign_check, live=live)

    with _supervisor() as sup:
        report = sup.call(lambda: job(sup.live))
    if "interrupted" in report:
        return _stopped_before(report["interrupted"])
    sc = report.get("sign_check")
    if sc is not None and sc["result"] == "mismatch":
        from ballbeam.hardware.signcheck import SignCheckError
        raise SignCheckError(report["sign_check_message"])
    e = spec.electronics
    w = report["warnings"]
    info = report["board"]
    if args.json:
        print(json.dumps(report, default=_jsonable))
    else:
        print(f"board {info.get('name')}: {args.samples} readings, motor output {e.motor_output_channel} at "
              f"{report['motor_output_V']:g} V")
        for c, s in report["encoder_counts"].items():
            mark = "  <- beam encoder" if int(c) == e.encoder_channel else ""
            print(f"  encoder {c}: {s['mean']:12.1f} counts (min {s['min']:g}, max {s['max']:g}){mark}")
        for c, s in report["analog_V"].items():
            mark = "  <- ball position sensor" if int(c) == e.position_input_channel else ""
            print(f"  analog input {c}: {s['mean']:8.4f} V (std {s['std']:.4f}){mark}")
        if "theta_deg" in report:
            print(f"  beam angle {report['theta_deg']:+.3f} deg, ball at {report.get('x_m', float('nan')):+.4f} m")
        if sc is not None and sc["result"] == "pass":
            print(f"  {report['sign_check_message']}")
        for msg in w:
            print(f"  warning: {msg}", file=sys.stderr)
    return 1 if w else 0
