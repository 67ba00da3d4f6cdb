"""The supervisor's wait (hardware/stopping.py): no polling, woken by a signal or the loop's end.

The end-to-end ways out (each signal, a hung driver call, kill -9) are tests/test_signals.py;
these check how the main thread waits: every wake-up takes the GIL from the loop's thread.
"""

import os
import signal
import sys
import time

import pytest

from ballbeam.hardware import stopping
from ballbeam.hardware.stopping import Live, supervise


@pytest.fixture
def wakes(monkeypatch):
    """Counts the supervisor's returns from select (its wake-ups)."""
    calls = []
    real = stopping.select.select

    def counting(*a, **kw):
        out = real(*a, **kw)
        calls.append(a[3] if len(a) > 3 else kw.get("timeout"))
        return out

    monkeypatch.setattr(stopping.select, "select", counting)
    return calls


def test_supervisor_wakes_only_for_the_hang_check(wakes):
    live = Live()
    hang_s = 1.0
    assert supervise(lambda: time.sleep(1.0) or "done", live, hang_s=hang_s) == "done"
    # every hang_s / 4 while the loop runs, and once at its end (a 10 Hz poll would be 10)
    assert 1 <= len(wakes) <= 1.0 / (hang_s / 4) + 2
    assert all(t == hang_s / 4 for t in wakes)


def test_without_a_hang_check_only_the_loops_end_wakes_it(wakes):
    assert supervise(lambda: time.sleep(0.5) or 7, Live(), hang_s=None) == 7
    assert wakes == [None]


def test_supervisor_reraises_the_loops_exception(wakes):
    def boom():
        raise RuntimeError("x")
    with pytest.raises(RuntimeError, match="x"):
        supervise(boom, Live(), hang_s=None)
    assert wakes in ([], [None])     # it may end before the main thread waits at all


@pytest.mark.skipif(sys.platform.startswith("win"), reason="POSIX signal delivery")
def test_a_signal_wakes_the_waiting_main_thread(wakes):
    """With no timed wake-up at all (hang_s None), the stop request still reaches the loop:
    the signal's own wake-up (set_wakeup_fd) lets the main thread run the handler."""
    live = Live()

    def target():
        time.sleep(0.2)     # the main thread is asleep in select with no timeout by now
        os.kill(os.getpid(), signal.SIGTERM)
        t0 = time.monotonic()
        while not live.request and time.monotonic() - t0 < 10.0:    # a fail-safe, not a timing check
            time.sleep(0.001)
        return dict(live.request)

    before = signal.getsignal(signal.SIGTERM)
    fd_before = signal.set_wakeup_fd(-1)
    signal.set_wakeup_fd(fd_before)
    req = supervise(target, live, grace_s=30.0, hang_s=None)
    assert req["stop"] == "terminated" and req["signum"] == signal.SIGTERM
    assert wakes and wakes[0] is None       # it slept with no timeout until the signal woke it
    assert signal.getsignal(signal.SIGTERM) == before
    assert signal.set_wakeup_fd(fd_before) == fd_before    # the previous wake-up fd is back


# --- one way to stop ------------------------------------------------------------------------------
def test_one_restore_handlers_and_one_shutdown():
    """restore_handlers and the 0 V-and-close sequence exist once (they were declared three times)."""
    from ballbeam.hardware import shutdown
    from ballbeam.hardware.tick import Ticker
    assert shutdown.restore_handlers is stopping.restore_handlers
    import inspect
    src = inspect.getsource(Ticker)
    assert "shutdown_board" in src and "watchdog_stop" not in src       # the ticker goes out by the one sequence


def test_an_abandoned_run_records_its_end_in_the_sidecar_only(tmp_path):
    """The main thread, giving up on a board thread stuck in a driver call, writes the stop record to
    the sidecar and leaves the CSV, which the board thread owns, alone (it used to finish the writer)."""
    from ballbeam.models.runlog import RunLogWriter, read_log
    log = tmp_path / "a.csv"
    w = RunLogWriter(log, ["t", "x", "theta", "u"], {"who": "test"}, flush_every_s=0.0)
    w.open()
    w.write_row([0.0, 0.1, 0.0, 1.0])
    live = Live()
    live.log_path = log
    live.beat[0] = 1
    before = log.read_bytes()
    stopping._record_abandon(live, "terminated", "stuck")
    assert log.read_bytes() == before and w._fh is not None and not w._fh.closed   # the CSV untouched
    w.write_row([0.001, 0.1, 0.0, 1.0])                   # the owner may still write
    meta, data = read_log(log)
    assert meta["run_end"]["stop_reason"] == "terminated" and meta["run_end"]["abandoned"] is True
    w.close()


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_the_supervisor_blocks_the_other_signals_while_it_runs():
    """SIGTSTP, SIGVTALRM, ... (default: stop or end the process with the output on) are blocked on the
    board thread and the main thread while a board is driven, and delivered after."""
    def blocked():
        return signal.pthread_sigmask(signal.SIG_BLOCK, [])
    before = blocked()
    seen = supervise(blocked, Live(), hang_s=None)
    assert signal.SIGTSTP in seen and signal.SIGVTALRM in seen and signal.SIGTERM not in seen
    assert blocked() == before


def test_a_failed_cpu_pin_is_not_a_log_failure(monkeypatch, tmp_path):
    """loop.py treated any OSError as the log's: a refused CPU pin was reported as 'cannot write the log'."""
    import numpy as np

    from ballbeam.hardware import loop
    from ballbeam.control.open_loop import ConstantVoltage
    from ballbeam.hardware.loop import LoopOptions, run_loop
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.virtual import VirtualBoard

    def refuse(cpu):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(loop, "pin", refuse)
    monkeypatch.setattr(loop, "check_cpu", lambda cpu: {0})
    spec = load_spec()

    with pytest.raises(PermissionError, match="not permitted") as ei:
        run_loop(VirtualBoard(spec, 1e-3, plant="nonlinear"), ConstantVoltage(0.0, 1e-3, 24.0), spec, np.zeros(5),
                 options=LoopOptions(realtime=False, handle_signals=False, cpu=0, log_path=tmp_path / "p.csv"))
    assert "log" not in str(ei.value)


def test_a_log_write_that_fails_mid_run_is_a_log_error(monkeypatch, tmp_path):
    import numpy as np

    from ballbeam.control.open_loop import ConstantVoltage
    from ballbeam.hardware.loop import LoopOptions, run_loop
    from ballbeam.models import runlog
    from ballbeam.models.spec import load_spec
    from ballbeam.twin.virtual import VirtualBoard

    real = runlog.RunLogWriter.write_row

    def full(self, row):
        if self.rows >= 20:
            raise OSError(28, "No space left on device")
        real(self, row)
    monkeypatch.setattr(runlog.RunLogWriter, "write_row", full)
    spec = load_spec()

    b = VirtualBoard(spec, 1e-3, plant="nonlinear")
    r = run_loop(b, ConstantVoltage(0.0, 1e-3, 24.0), spec, np.zeros(100),
                 options=LoopOptions(realtime=False, handle_signals=False, log_path=tmp_path / "f.csv"))
    assert r.stop_reason == "log_error" and "No space left" in r.stop_detail and r.samples == 21
    assert not b.is_open and b.board_V == 0.0
