"""Every stop signal, and a hung driver call, against the fake Q4 in a child process.

Each case runs ``ballbeam rig run --board q4`` (or ``rig check``) in a child process on the fake
driver (tests/fake_quanser.py, paced at 1 kHz), sends the signal once the log has rows (or the
board is in use before the loop took it over), and checks states, not timings: the exit status
(128 + the signal), the log (plain CSV, readable, rows up to the stop) and its sidecar's stop
record, and, where the process could still run its way out, that every output ended at 0 V, the
card was closed last, and nothing beyond +-4.8 V was written. With a hung read the process ends
(the child's timeout is only a fail-safe) without making another HIL call; the armed
watchdog (0 V expiry states, 100 ms) is then what zeroes the output, and the log records that the
run was abandoned. The children are forked from a warm Python (tests/warm.py) that has the
imports done: a child is the program's process from ``main`` on, without the 4-5 s of CPU that
starting Python and importing python-control cost each one.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ballbeam.models.runlog import read_log

sys.path.insert(0, str(Path(__file__).parent))
import warm  # noqa: E402

pytestmark = [pytest.mark.skipif(sys.platform.startswith("win"), reason="POSIX signal delivery"), warm.GROUP]

TESTS = Path(__file__).parent

SCRIPT = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests!r})
    import fake_quanser as fq
    rig = fq.FakeRig(pace=True)
    rig.motor = None             # the encoder stands still: the run goes on until the signal
    rig.stall = {stall}
    {setup}
    fq.install(rig)
    from ballbeam.tools.cli import main
    rc = main({argv!r})
    print("RIG " + json.dumps({{"writes_max": max(abs(v) for v in rig.writes), "last": rig.writes[-1],
                               "outputs": sorted(set(rig.analog_out.values())), "closed": rig.closed,
                               "last_call": rig.names()[-1], "threads": len(rig.threads)}}))
    sys.exit(rc)
""")
RUN = ["rig", "run", "--board", "q4", "--duration", "20", "--ramp", "0", "--deadline-ms", "1000", "--skip-sign-check"]


def _start(tmp_path, stall=None, argv=None, setup="", stdin=None):
    log = tmp_path / "run" / "run.csv"
    argv = (argv or RUN) + (["--out", str(log.parent)] if argv is None else [])
    code = SCRIPT.format(tests=str(TESTS), stall=repr(stall or {}), argv=argv, setup=setup)
    return warm.start(code, cwd=tmp_path, stdin=stdin), log


def _rows(log: Path) -> int:
    try:
        return max(0, log.read_text().count("\n") - 1)
    except FileNotFoundError:
        return 0


def _wait_rows(p, log, n, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and p.poll() is None:
        if _rows(log) >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"the run did not reach {n} rows: {p.communicate()[0][-600:] if p.poll() is not None else ''}")


def _finish(p, timeout=10.0):
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
    return out, err


def _rig(out):
    return json.loads(next(line for line in out.splitlines() if line.startswith("RIG "))[4:])


def _safe(rig):
    """Every output at 0 V, nothing beyond the board limit written, the card closed last, by one thread."""
    assert rig["last"] == 0.0 and rig["outputs"] == [0.0] and rig["writes_max"] <= 4.8
    assert rig["closed"] == 1 and rig["last_call"] == "close" and rig["threads"] == 1


@pytest.mark.parametrize("name,reason", [("SIGINT", "interrupted"), ("SIGTERM", "terminated"), ("SIGHUP", "hangup"),
                                         ("SIGQUIT", "quit"), ("SIGUSR1", "user_signal_1"),
                                         ("SIGUSR2", "user_signal_2"), ("SIGALRM", "alarm"),
                                         ("SIGPIPE", "broken_pipe")])
def test_signal_stops_at_zero_volts_with_the_board_closed(tmp_path, name, reason):
    sig = getattr(signal, name)
    p, log = _start(tmp_path)
    _wait_rows(p, log, 300)
    p.send_signal(sig)
    out, err = _finish(p)
    assert p.returncode == 128 + sig, err
    assert "Traceback" not in err
    _safe(_rig(out))
    meta, data = read_log(log)
    assert meta["run_end"]["stop_reason"] == reason and meta["run_end"]["samples"] == len(data["t"])
    assert data["board_V"][-1] == 0.0 and len(data["t"]) >= 300


MARK = """
_orig = fq.HIL.{method}
def _marked(self, *a, _n=[0]):
    _n[0] += 1
    if _n[0] == {after}:
        open({mark!r}, "w").close()
    return _orig(self, *a)
fq.HIL.{method} = _marked
"""


def _wait_file(p, path, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and p.poll() is None:
        if path.exists():
            return
        time.sleep(0.01)
    raise AssertionError(f"{path.name} did not appear: {p.communicate()[1][-600:] if p.poll() is not None else ''}")


def test_a_signal_during_rig_check_reads_ends_at_zero_volts_with_the_board_closed(tmp_path):
    """rig check --samples 100000: the board is open and read, with no loop yet; SIGTERM there ends it at
    0 V with the card closed (it used to kill the process with the card open)."""
    mark = tmp_path / "reading"
    p, _ = _start(tmp_path, argv=["rig", "check", "--board", "q4", "--samples", "100000", "--skip-sign-check"],
                  setup=MARK.format(method="read_analog", after=200, mark=str(mark)))
    _wait_file(p, mark)
    p.send_signal(signal.SIGTERM)
    out, err = _finish(p)
    assert p.returncode == 143 and "Traceback" not in err, err
    _safe(_rig(out))


def test_a_signal_during_the_sign_check_before_the_loop_ends_at_zero_volts(tmp_path):
    """rig run's sign check pulses the motor after the board opens and before the loop takes it over:
    SIGUSR1 there ends the run at 0 V with the card closed, and no log is started."""
    mark = tmp_path / "pulsing"
    setup = "rig.motor = (0, -100.0)\n" + MARK.format(method="task_read", after=20, mark=str(mark))
    argv = ["rig", "run", "--board", "q4", "--duration", "20", "--ramp", "0", "--deadline-ms", "1000",
            "--out", str(tmp_path / "never")]
    p, _ = _start(tmp_path, argv=argv, setup=setup)
    _wait_file(p, mark)
    p.send_signal(signal.SIGUSR1)
    out, err = _finish(p)
    assert p.returncode == 128 + signal.SIGUSR1 and "Traceback" not in err, err
    assert "before the run started" in err
    _safe(_rig(out))
    assert not (tmp_path / "never").exists()


def test_hung_read_cannot_hold_sigterm(tmp_path):
    hung = tmp_path / "hung"
    p, log = _start(tmp_path, stall={400: 3600.0}, setup=f"rig.stall_mark = {str(hung)!r}")   # read 400 never returns
    _wait_file(p, hung)        # the loop is blocked in that read now, however loaded the machine
    p.send_signal(signal.SIGTERM)
    out, err = _finish(p)
    assert p.returncode == 143, err
    assert "watchdog" in err and "Traceback" not in err and len(err.strip().splitlines()) == 2   # limits + this
    meta, data = read_log(log)
    assert meta["run_end"]["stop_reason"] == "terminated" and meta["run_end"]["abandoned"] is True
    # the guarantee that is left: the watchdog was armed, 100 ms, 0 V on expiry (test_hardware_quanser)
    assert meta["limits_in_force"]["watchdog_timeout_s"] == 0.1
    assert 300 <= len(data["t"]) <= 400


def test_hung_read_without_a_signal_ends_the_process(tmp_path):
    p, log = _start(tmp_path, stall={300: 3600.0})
    _wait_rows(p, log, 200)
    out, err = _finish(p, timeout=10.0)
    assert p.returncode == 3, err
    meta, data = read_log(log)
    assert meta["run_end"]["stop_reason"] == "board_hung" and len(data["t"]) <= 300


def test_kill_9_leaves_a_readable_csv_and_no_stop_record(tmp_path):
    import csv
    p, log = _start(tmp_path)
    _wait_rows(p, log, 300)
    p.kill()
    _finish(p)
    meta, data = read_log(log)
    assert meta["run_end"] is None and len(data["t"]) >= 200
    with open(log, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][0] == "t" and all(len(r) == len(rows[0]) for r in rows[1:-1])


# --- a real BB01's start: the levelling and the wait for the ball (hardware/levelling.py) -------------
BB01_SETUP = """
rig = fq.FakeRig.card("q2_usb", pace=True)
rig.motor = fq.Servo(-1.529 * 0.01 * 4096 / (2 * 3.141592653589793), -0.37)   # tests/test_bb01_rig.py's
rig.analog_in[0] = 4.7                          # the ball at the low end, beyond the 0.19 m travel limit
"""
#: the prompt patched to mark the moment the person is asked (it then reads the terminal as ever)
PROMPT_MARK = """
import ballbeam.hardware.levelling as _lv
_ask = _lv.ask_on_terminal
def _marked_ask(prompt):
    {then}
    open({mark!r}, "w").close()
    return _ask(prompt)
_lv.ask_on_terminal = _marked_ask
"""
BB01_RUN = ["rig", "run", "--spec", "bb01", "--board", "q2_usb", "--duration", "20", "--reference", "0.0",
            "--deadline-ms", "1000"]          # a stop by signal, not by a loaded host's late tick


def _sidecar(log: Path) -> dict:
    """The sidecar of a run that logged no row (the CSV has its header only; read_log refuses it)."""
    from ballbeam.models.runlog import meta_path
    assert log.read_text().count("\n") == 1
    return json.loads(meta_path(log).read_text(encoding="utf-8"))


def _terminal():
    """A pseudo-terminal for the child's standard input: (the master end to keep open, the child's end)."""
    import pty
    return pty.openpty()


def test_a_signal_while_a_bb01_levels_ends_at_zero_volts_with_the_board_closed(tmp_path):
    mark = tmp_path / "levelling"
    log = tmp_path / "lv" / "run.csv"
    setup = BB01_SETUP + MARK.format(method="task_read", after=100, mark=str(mark))   # the sign check reads 16
    p, _ = _start(tmp_path, argv=BB01_RUN + ["--ball-placed", "--out", str(log.parent)], setup=setup)
    _wait_file(p, mark)
    p.send_signal(signal.SIGTERM)
    out, err = _finish(p)
    assert p.returncode == 143 and "Traceback" not in err, err
    _safe(_rig(out))
    end = _sidecar(log)["run_end"]
    assert end["stop_reason"] == "terminated" and end["samples"] == 0
    lv = end["levelling"]
    # stopped on its way up: the servo between rest (-56 deg) and level, the levelling's output on until then
    assert lv["result"] == "tripped" and -0.97 < lv["theta_rad"] < -0.1 and lv["board_V"] != 0.0


def test_ctrl_c_while_waiting_for_the_ball_ends_at_zero_volts_with_the_board_closed(tmp_path):
    """The beam held level on the terminal's prompt (the watchdog reloaded meanwhile); Ctrl-C there stops
    the hold at its next period: 0 V, the card closed, no loop run."""
    mark = tmp_path / "asked"
    log = tmp_path / "wait" / "run.csv"
    master, child = _terminal()
    try:
        p, _ = _start(tmp_path, argv=BB01_RUN + ["--out", str(log.parent)], stdin=child,
                      setup=BB01_SETUP + PROMPT_MARK.format(then="pass", mark=str(mark)))
        os.close(child)
        _wait_file(p, mark)
        time.sleep(0.3)             # the person takes a while
        p.send_signal(signal.SIGINT)
        out, err = _finish(p)
    finally:
        os.close(master)
    assert p.returncode == 130 and "Traceback" not in err, err
    assert "the beam is level" in err and "place the ball" in err
    _safe(_rig(out))
    end = _sidecar(log)["run_end"]
    assert end["stop_reason"] == "interrupted" and end["samples"] == 0
    lv = end["levelling"]
    assert lv["result"] == "tripped" and lv["wait_s"] >= 0.3 and abs(lv["theta_rad"]) < 0.0175
    assert lv["board_V"] == pytest.approx(-0.37, abs=0.05)     # holding the beam's weight until the signal


def test_a_read_that_hangs_while_waiting_for_the_ball_ends_the_process(tmp_path):
    """A hung driver call during the wait is watched as during the loop: the process ends (exit 3) with no
    further driver call, the card's armed watchdog zeroing the outputs; the sidecar records it."""
    mark = tmp_path / "asked"
    log = tmp_path / "hang" / "run.csv"
    master, child = _terminal()
    try:
        p, _ = _start(tmp_path, argv=BB01_RUN + ["--out", str(log.parent)], stdin=child,
                      setup=BB01_SETUP + PROMPT_MARK.format(then="rig.stall = {rig.samples + 30: 3600.0}",
                                                            mark=str(mark)))
        os.close(child)
        _wait_file(p, mark)
        out, err = _finish(p, timeout=20.0)
    finally:
        os.close(master)
    assert p.returncode == 3, err
    assert "watchdog" in err and "Traceback" not in err
    meta = _sidecar(log)
    end = meta["run_end"]
    assert end["stop_reason"] == "board_hung" and end["abandoned"] is True and end["samples"] == 0
    assert "while levelling" in end["stop_detail"]
    assert meta["limits_in_force"]["watchdog_timeout_s"] == 0.1
