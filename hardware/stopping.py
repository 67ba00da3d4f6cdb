"""Ways out of a run: stop signals, and a supervisor that a hung driver call cannot hold.

Every HIL call stays on ONE thread (Quanser documents no thread safety for a card handle):
the loop's. When the loop is started from the main thread with signal handling on,
:func:`supervise` runs it on a worker thread and the main thread waits on it, so that:

- SIGINT, SIGTERM, SIGHUP, SIGQUIT (and SIGBREAK, i.e. Ctrl-Break, on Windows) only *request*
  a stop: the loop sees the request at its next sample and goes out through its normal
  shutdown (0 V, clock and watchdog off, board closed, log finished);
- if the loop has not ended ``grace_s`` after the request (its thread is blocked inside a
  driver call), or a real board's call has not returned for ``hang_s`` while running, the
  main thread records the stop in the log's sidecar, flushes what it can, prints one line
  and ends the process with ``os._exit`` (128 + the signal's number after a signal, 3 for a
  hang). It makes no HIL call itself: the board's watchdog, armed with 0 V expiry states and
  a timeout of at most 0.1 s, is what puts the outputs to 0 V, and the driver releases the
  card when the process ends.

How the main thread waits. It does not poll: it blocks in ``select`` on one end of a socket
pair, and is woken by a byte on it, written either by the interpreter's C-level signal
handler (``signal.set_wakeup_fd``: a signal wakes it at once, whichever thread the OS
delivered it to) or by the worker thread as it ends. Each wake-up takes the GIL from the
loop's thread, which costs the loop a thread switch; so besides those two, the main thread
wakes only for the hang check, every ``hang_s / 4`` (4 times a second by default; the check
that used to run at 10 Hz), on a virtual board as on a real one so that the virtual rig's
timing includes the same supervision, and never when ``hang_s`` is None. A hung call is
then seen between ``hang_s`` and ``1.5 hang_s`` after it started.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import sys
import threading
import time

__all__ = ["STOP_SIGNALS", "Live", "install_stop_handlers", "restore_handlers", "supervise", "in_main_thread",
           "EXIT_HUNG"]

#: signal name -> the run's stop reason
STOP_SIGNALS = {"SIGINT": "interrupted", "SIGTERM": "terminated", "SIGHUP": "hangup", "SIGQUIT": "quit",
                "SIGBREAK": "break"}

#: exit status when the process is ended because a board call hung without a signal
EXIT_HUNG = 3


def in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class Live:
    """What the loop's thread and the supervisor share (plain attributes: the GIL orders them)."""

    def __init__(self):
        self.request: dict = {}        # {"stop": reason, "signum": n, "at": monotonic time}
        self.beat = [0]                # the loop writes its sample index here each period
        self.phase = "starting"        # starting, running, stopping, done
        self.phase_at = time.monotonic()
        self.writer = None             # the run log's writer, once open
        self.real_board = True

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.phase_at = time.monotonic()


def install_stop_handlers(live: Live) -> dict:
    """Turn every stop signal into a stop request; returns the previous handlers (main thread only)."""
    prev: dict = {}
    if not in_main_thread():
        return prev

    def handler(signum, frame):  # noqa: ARG001
        if not live.request:
            try:
                name = signal.Signals(signum).name
            except ValueError:
                name = str(signum)
            live.request.update({"stop": STOP_SIGNALS.get(name, "terminated"), "signum": int(signum),
                                 "at": time.monotonic()})

    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is None:
            continue
        try:
            prev[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):
            pass
    return prev


def restore_handlers(prev: dict) -> None:
    for sig, h in prev.items():
        try:
            signal.signal(sig, h if h is not None else signal.SIG_DFL)
        except (ValueError, OSError, TypeError):
            pass


def _abandon(live: Live, reason: str, detail: str, status: int) -> None:
    """The loop's thread is stuck in a driver call: record, flush, one line, end the process."""
    w = live.writer
    if w is not None:
        try:
            w.finish(reason, detail, extra={"abandoned": True})
        except Exception:  # noqa: BLE001 - nothing more can be done for the log
            pass
    try:
        sys.stderr.write(f"ballbeam rig: {detail}; the process ends now, the board's watchdog zeroes the output\n")
        sys.stderr.flush()
        sys.stdout.flush()
    except Exception:  # noqa: BLE001
        pass
    os._exit(status)


def _wakeup_pair():
    """(reader, writer, previous wakeup fd): a socket pair whose writer the C signal handler writes to."""
    r, w = socket.socketpair()
    r.setblocking(False)
    w.setblocking(False)
    try:
        prev = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    except (ValueError, OSError):   # refused: then timed wake-ups (every 0.25 s at most) see a request
        prev = None
    return r, w, prev


def _drain(sock) -> None:
    try:
        while sock.recv(512):
            pass
    except (BlockingIOError, InterruptedError, OSError):
        pass


def supervise(target, live: Live, *, grace_s: float = 1.0, hang_s: float | None = 1.0):
    """Run ``target()`` on a worker thread; the main thread handles signals and hung calls.

    The main thread sleeps until a signal arrives, the worker ends, or the next hang check is
    due (module docstring). Returns what ``target`` returned, or raises what it raised.
    """
    box: dict = {}
    check_s = hang_s / 4.0 if hang_s is not None else None
    prev = install_stop_handlers(live)
    rsock, wsock, prev_fd = _wakeup_pair()
    if prev_fd is None and check_s is None:
        check_s = 0.25
    elif prev_fd is None:
        check_s = min(check_s, 0.25)

    def work():
        try:
            box["result"] = target()
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            box["error"] = exc
        finally:
            box["done"] = True       # before the wake-up: the thread is still alive for a moment after it
            try:
                wsock.send(b"\0")    # wake the main thread: the loop has ended
            except OSError:
                pass

    worker = threading.Thread(target=work, name="ballbeam-loop", daemon=True)
    try:
        worker.start()
        last_beat, last_change = live.beat[0], time.monotonic()
        while "done" not in box:
            req = live.request
            timeout = check_s
            if req:
                left = max(0.0, req["at"] + grace_s - time.monotonic())
                timeout = left if timeout is None else min(timeout, left)
            try:
                select.select([rsock], [], [], timeout)
            except InterruptedError:
                pass
            _drain(rsock)
            if "done" in box:
                break
            now = time.monotonic()
            req = live.request
            if req and now - req["at"] > grace_s:
                _abandon(live, req["stop"], f"{req['stop']}: the board's thread did not return within {grace_s:g} s "
                                            f"of the signal (phase {live.phase})", 128 + req.get("signum", 15))
            b = live.beat[0]
            if b != last_beat or live.phase != "running":
                last_beat, last_change = b, now
            elif hang_s is not None and live.real_board and not req and now - last_change > hang_s:
                _abandon(live, "board_hung", f"a board call did not return for {hang_s:g} s at sample {b}", EXIT_HUNG)
            if live.phase == "stopping" and hang_s is not None and live.real_board and now - live.phase_at > 2 * hang_s + 1:
                _abandon(live, "board_hung", f"stopping the board did not finish within {2 * hang_s + 1:g} s", EXIT_HUNG)
        worker.join()
    finally:
        if prev_fd is not None:
            try:
                signal.set_wakeup_fd(prev_fd)
            except (ValueError, OSError):
                pass
        restore_handlers(prev)
        rsock.close()
        wsock.close()
    if "error" in box:
        raise box["error"]
    return box.get("result")
