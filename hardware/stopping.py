"""One way to stop: a supervisor that owns the board's thread, the stop signals and hung calls.

Every driver call of a board, its ``open`` and bring-up included, is made on ONE thread, the
supervisor's *board thread* (Quanser documents no thread safety for a card handle). Whoever drives
a board, ``rig run``, ``rig check`` or the Gymnasium rig env, hands its work to
:meth:`Supervisor.call`, which runs it there while the main thread waits, so that:

- every catchable stop signal (:data:`STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1,
  SIGUSR2, SIGALRM, SIGPIPE, and SIGBREAK on Windows) only *requests* a stop: its handler
  records the request and wakes the board thread, and touches no board. The board's work sees
  the request at its next period (or the board thread sees it while idle) and goes out through
  the one shutdown (:func:`~ballbeam.hardware.shutdown.shutdown_board`: 0 V, the clock, the
  amplifier and the watchdog off, the board closed, the log finished by its writer's thread);
  the other signals that would end or stop the process (:data:`BLOCKED_SIGNALS`) are blocked
  while the supervisor runs and delivered after it;
- the handlers are installed before the board is opened, so there is no window between the
  board opening and the loop taking over;
- if the work has not ended ``grace_s`` after the request (the board thread is blocked inside a
  driver call), or a real board's call has not returned for ``hang_s`` while running, the main
  thread records the stop in the log's sidecar (it writes the sidecar file only, never the CSV
  the board thread owns), prints one line and ends the process with ``os._exit`` (128 + the
  signal's number after a signal, :data:`EXIT_HUNG` for a hang). It makes no driver call: the
  board's watchdog, armed with 0 V expiry states and a timeout of at most 0.1 s, is what puts the
  outputs to 0 V, and the driver releases the card when the process ends.

How the main thread waits. It does not poll: it blocks in ``select`` on one end of a socket
pair, woken by a byte on it, written either by the interpreter's C-level signal handler
(``signal.set_wakeup_fd``: a signal wakes it at once, whichever thread the OS delivered it to)
or by the board thread as its work ends. Each wake-up takes the GIL from the board thread, so
besides those two the main thread wakes only for the hang check, every ``hang_s / 4``, and
never when ``hang_s`` is None. A hung call is then seen between ``hang_s`` and ``1.5 hang_s``
after it started. The board thread, between pieces of work, blocks in ``recv`` on its own
socket pair (a piece of work, a stop request or the end each write a byte to it).

Without a supervisor (from a thread other than the main one, or with signal handling off) the
work runs on the caller's thread, which is then the one thread.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import signal
import socket
import sys
import threading
import time
from typing import Any, Callable

__all__ = ["STOP_SIGNALS", "BLOCKED_SIGNALS", "Live", "Supervisor", "supervise", "install_stop_handlers",
           "restore_handlers", "in_main_thread", "current_live", "signal_exit_status", "EXIT_HUNG"]

#: signal name -> the run's stop reason
STOP_SIGNALS = {"SIGINT": "interrupted", "SIGTERM": "terminated", "SIGHUP": "hangup", "SIGQUIT": "quit",
                "SIGBREAK": "break", "SIGUSR1": "user_signal_1", "SIGUSR2": "user_signal_2", "SIGALRM": "alarm",
                "SIGPIPE": "broken_pipe"}
#: signals whose default action ends or stops the process, blocked while a board is driven (delivered
#: after it is closed); SIGKILL and SIGSTOP cannot be, the synchronous faults (SIGSEGV, ...) must not be
BLOCKED_SIGNALS = ("SIGTSTP", "SIGTTIN", "SIGTTOU", "SIGVTALRM", "SIGPROF", "SIGXCPU", "SIGXFSZ", "SIGIO",
                   "SIGPOLL", "SIGPWR", "SIGSYS", "SIGTRAP", "SIGSTKFLT", "SIGEMT", "SIGLOST")

#: the phases in which the board thread serves periods, each of which writes its index to the beat: a
#: real board's call that does not return there for ``hang_s`` ends the process (``levelling``: a real
#: BB01's hold before its loop, hardware/levelling.py)
WATCHED_PHASES = ("running", "levelling")

#: exit status when the process is ended because a board call hung without a signal
EXIT_HUNG = 3

_local = threading.local()


def in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def current_live() -> "Live | None":
    """The :class:`Live` of the supervisor whose board thread this is (None on any other thread)."""
    sup = getattr(_local, "supervisor", None)
    return None if sup is None else sup.live


def signal_exit_status(reason: str) -> int | None:
    """128 + the number of the signal whose stop reason is ``reason`` (None for no signal's)."""
    for name, r in STOP_SIGNALS.items():
        if r == reason and hasattr(signal, name):
            return 128 + int(getattr(signal, name))
    return None


class Live:
    """What the board thread and the supervisor share (plain attributes: the GIL orders them)."""

    def __init__(self):
        self.request: dict = {}        # {"stop": reason, "signum": n, "at": monotonic time}
        self.beat = [0]                # the board's work writes its period's index here
        self.phase = "starting"        # starting, levelling, running, paused, stopping, done
        self.phase_at = time.monotonic()
        self.log_path = None           # the run log being written, once open (for an abandoned run's record)
        self.real_board = True

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.phase_at = time.monotonic()


def install_stop_handlers(live: Live, on_signal: Callable[[int], None] | None = None) -> dict:
    """Turn every stop signal into a stop request (main thread only); returns the previous handlers."""
    prev: dict = {}
    if not in_main_thread():
        return prev

    def handler(signum, frame):  # noqa: ARG001 - touches no board: records, then wakes the board thread
        if not live.request:
            try:
                name = signal.Signals(signum).name
            except ValueError:
                name = str(signum)
            live.request.update({"stop": STOP_SIGNALS.get(name, "terminated"), "signum": int(signum),
                                 "at": time.monotonic()})
        if on_signal is not None:
            on_signal(signum)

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
    """Put back the handlers :func:`install_stop_handlers` (or :func:`~ballbeam.hardware.shutdown.ignore_sigint`) replaced."""
    for sig, h in prev.items():
        try:
            signal.signal(sig, h if h is not None else signal.SIG_DFL)
        except (ValueError, OSError, TypeError):
            pass


def _blockable() -> set:
    out = set()
    for name in BLOCKED_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            out.add(sig)
    lo, hi = getattr(signal, "SIGRTMIN", None), getattr(signal, "SIGRTMAX", None)
    if lo is not None and hi is not None:
        out.update(range(int(lo), int(hi) + 1))
    return out


def _record_abandon(live: Live, reason: str, detail: str) -> None:
    """The stop record of an abandoned run, in the log's sidecar only (the CSV is the board thread's)."""
    if live.log_path is None:
        return
    try:
        from ballbeam.models.runlog import atomic_write_text, meta_path
        mp = meta_path(live.log_path)
        doc = json.loads(mp.read_text(encoding="utf-8"))
        if doc.get("run_end") is None:
            import datetime
            doc["run_end"] = {"stop_reason": reason, "stop_detail": detail, "abandoned": True,
                              "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
                              "samples": 0 if live.phase == "levelling" else int(live.beat[0])}
            atomic_write_text(mp, json.dumps(doc, sort_keys=True, indent=1) + "\n")
    except Exception:  # noqa: BLE001 - nothing more can be done for the log
        pass


def _abandon(live: Live, reason: str, detail: str, status: int) -> None:
    """The board thread is stuck in a driver call: record, one line, end the process."""
    _record_abandon(live, reason, detail)
    try:
        sys.stderr.write(f"ballbeam rig: {detail}; the process ends now, the board's watchdog zeroes the output\n")
        sys.stderr.flush()
        sys.stdout.flush()
    except Exception:  # noqa: BLE001
        pass
    os._exit(status)


def _drain(sock) -> None:
    try:
        while sock.recv(512):
            pass
    except (BlockingIOError, InterruptedError, OSError):
        pass


_QUIT = object()


class Supervisor:
    """The board thread, the stop signals and the hang check (module docstring).

    Parameters
    ----------
    grace_s : float
        How long after a stop signal the board's work may take to end before the process is ended.
    hang_s : float, optional
        A real board's call that has not returned for this long while running ends the process
        (None: never).
    live : Live, optional
        Shared state; a new one by default.
    on_idle_request : callable, optional
        Run on the board thread when a stop request arrives while no work is running (the
        Gymnasium env's way out between steps: 0 V and close).
    exit_on_idle_signal : bool
        A stop signal that arrives while the main thread is not waiting on work raises
        ``SystemExit(128 + signal)`` there (after the idle request has been handed to the board
        thread), so that a program driving a board ends as the signal asks. Off for the CLI,
        whose main thread is always waiting.
    """

    def __init__(self, *, grace_s: float = 1.0, hang_s: float | None = 1.0, live: Live | None = None,
                 on_idle_request: Callable[[], Any] | None = None, exit_on_idle_signal: bool = False):
        self.live = live if live is not None else Live()
        self.grace_s = float(grace_s)
        self.hang_s = hang_s
        self.on_idle_request = on_idle_request
        self.exit_on_idle_signal = bool(exit_on_idle_signal)
        self.active = False          # a board thread runs (False: work runs inline on the caller's thread)
        self._thread: threading.Thread | None = None
        self._job = None
        self._box: dict = {}
        self._in_call = False
        self._idle_done = False
        self._prev: dict = {}
        self._prev_fd = None
        self._prev_mask = None
        self._atexit = None

    # --- life -----------------------------------------------------------------------------
    def start(self) -> "Supervisor":
        """Install the handlers, block the other signals, start the board thread (main thread only;
        elsewhere the supervisor runs work inline)."""
        if self.active or not in_main_thread():
            return self
        self._mr, self._mw = socket.socketpair()     # the main thread's wake-ups
        self._jr, self._jw = socket.socketpair()     # the board thread's
        for s in (self._mr, self._mw, self._jw):
            s.setblocking(False)
        try:
            self._prev_fd = signal.set_wakeup_fd(self._mw.fileno(), warn_on_full_buffer=False)
            self._wakeup = True
        except (ValueError, OSError):   # refused: then timed wake-ups (every 0.25 s at most) see a request
            self._wakeup = False
        self._prev = install_stop_handlers(self.live, self._on_signal)
        if hasattr(signal, "pthread_sigmask"):
            try:
                self._prev_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _blockable())
            except (ValueError, OSError):
                self._prev_mask = None
        self._thread = threading.Thread(target=self._serve, name="ballbeam-board", daemon=True)
        self._thread.start()           # it inherits the blocked mask
        self.active = True
        self._atexit = self._at_exit
        atexit.register(self._atexit)
        return self

    def close(self) -> None:
        """End the board thread (after its work), restore the handlers, the wake-up fd and the mask."""
        if not self.active:
            return
        self.active = False
        self._job = _QUIT
        self._kick()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=max(2.0 * self.grace_s, 1.0))
        if self._atexit is not None:
            atexit.unregister(self._atexit)
            self._atexit = None
        if self._wakeup:
            try:
                signal.set_wakeup_fd(self._prev_fd if self._prev_fd is not None else -1)
            except (ValueError, OSError):
                pass
        restore_handlers(self._prev)
        self._prev = {}
        if self._prev_mask is not None:
            try:
                signal.pthread_sigmask(signal.SIG_SETMASK, self._prev_mask)
            except (ValueError, OSError):
                pass
        for s in (self._mr, self._mw, self._jr, self._jw):
            s.close()

    def __enter__(self) -> "Supervisor":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _at_exit(self) -> None:
        """At interpreter exit (a SystemExit from a signal, say): let the board thread finish its way out."""
        if self.active and self.live.request and self.on_idle_request is not None and not self._idle_done:
            self._kick()
            t_end = time.monotonic() + self.grace_s
            while not self._idle_done and time.monotonic() < t_end:
                time.sleep(0.005)
        self.close()

    # --- signals --------------------------------------------------------------------------
    def _kick(self) -> None:
        try:
            self._jw.send(b"\0")
        except OSError:
            pass

    def _on_signal(self, signum: int) -> None:
        """Called by the handler after it recorded the request: wake the board thread (a socket
        write, no lock), and between pieces of work end the program as the signal asks."""
        self._kick()
        if self.exit_on_idle_signal and not self._in_call:
            raise SystemExit(128 + int(signum))

    # --- the board thread -----------------------------------------------------------------
    def _serve(self) -> None:
        _local.supervisor = self
        while True:
            try:
                self._jr.recv(512)
            except OSError:
                return
            job, self._job = self._job, None
            if job is _QUIT:
                return
            if job is not None:
                self._run(job)
            elif self.live.request and self.on_idle_request is not None and not self._idle_done:
                try:
                    self.on_idle_request()
                except Exception:  # noqa: BLE001 - the way out is tried; its errors are the work's to report
                    pass
                finally:
                    self._idle_done = True

    def _run(self, job) -> None:
        box = self._box
        try:
            box["result"] = job()
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            box["error"] = exc
        finally:
            box["done"] = True        # before the wake-up: the thread is still alive for a moment after it
            try:
                self._mw.send(b"\0")
            except OSError:
                pass

    # --- work -----------------------------------------------------------------------------
    def on_board_thread(self) -> bool:
        return self._thread is not None and threading.current_thread() is self._thread

    def call(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn()`` on the board thread and wait for it (module docstring); its result, or what it raised."""
        if not self.active or threading.current_thread() is self._thread:
            return fn()
        live, hang_s = self.live, self.hang_s
        check_s = hang_s / 4.0 if hang_s is not None else None
        if not self._wakeup:
            check_s = 0.25 if check_s is None else min(check_s, 0.25)
        box = self._box = {}
        self._in_call = True
        try:
            self._job = fn
            self._kick()
            last_beat, last_change = live.beat[0], time.monotonic()
            while "done" not in box:
                req = live.request
                timeout = check_s
                if req:
                    left = max(0.0, req["at"] + self.grace_s - time.monotonic())
                    timeout = left if timeout is None else min(timeout, left)
                try:
                    select.select([self._mr], [], [], timeout)
                except InterruptedError:
                    pass
                _drain(self._mr)
                if "done" in box:
                    break
                now = time.monotonic()
                req = live.request
                if req and now - req["at"] > self.grace_s:
                    _abandon(live, req["stop"], f"{req['stop']}: the board's thread did not return within "
                                                f"{self.grace_s:g} s of the signal (phase {live.phase})",
                             128 + req.get("signum", 15))
                b = live.beat[0]
                if b != last_beat or live.phase not in WATCHED_PHASES:
                    last_beat, last_change = b, now
                elif hang_s is not None and live.real_board and not req and now - last_change > hang_s:
                    where = f"at sample {b}" if live.phase == "running" else f"while {live.phase} (period {b})"
                    _abandon(live, "board_hung", f"a board call did not return for {hang_s:g} s {where}", EXIT_HUNG)
                if (live.phase == "stopping" and hang_s is not None and live.real_board
                        and now - live.phase_at > 2 * hang_s + 1):
                    _abandon(live, "board_hung", f"stopping the board did not finish within {2 * hang_s + 1:g} s",
                             EXIT_HUNG)
        finally:
            self._in_call = False
        if "error" in box:
            raise box["error"]
        return box.get("result")


def supervise(target: Callable[[], Any], live: Live, *, grace_s: float = 1.0, hang_s: float | None = 1.0):
    """Run ``target()`` under a :class:`Supervisor` of its own (main thread); what it returned or raised."""
    with Supervisor(grace_s=grace_s, hang_s=hang_s, live=live) as sup:
        return sup.call(target)
