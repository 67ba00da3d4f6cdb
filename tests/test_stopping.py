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
