"""Child processes for the tests, forked from a warm Python (tests/warm_server.py) instead of started cold.

A test that must run the program in a process of its own (a signal, a hung driver call, kill -9)
paid Python's start and the imports every time (python-control alone is about 4 s of CPU: most of
such a test). ``start(code, cwd=...)`` asks this test process's server, which imported
:data:`PRELOAD` once, to fork a child that runs ``code`` as ``python -c code`` would (see the
server's docstring), and returns a :class:`Child` with the parts of ``subprocess.Popen`` the tests
use. What a fork cannot give is a fresh import state or environment at import time: a test about
imports (a missing extra, the checkout's shadowing, what ``--help`` imports) or about an environment
variable read at import (``MUJOCO_GL``) starts a real interpreter instead.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest

#: the mark of every test that starts warm children: they run on one xdist worker, which starts one server
GROUP = pytest.mark.xdist_group("warm")

#: what the server imports once: what a rig run, the gym's rig env and their fakes import
PRELOAD = ("numpy", "scipy.linalg", "control", "mujoco", "gymnasium", "ballbeam.control.presets",
           "ballbeam.control.runtime", "ballbeam.tools.cli", "ballbeam.models.runlog", "ballbeam.hardware.loop",
           "ballbeam.hardware.levelling", "ballbeam.twin.virtual", "ballbeam.gym", "fake_quanser")

_SERVER = Path(__file__).with_name("warm_server.py")


class _Server:
    def __init__(self):
        self._tmp = tempfile.mkdtemp(prefix="warm-")
        self._proc = subprocess.Popen([sys.executable, "-P", str(_SERVER), *PRELOAD], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, cwd=self._tmp)
        self._cond = threading.Condition()
        self._pids: dict[int, int] = {}           # request id -> pid
        self.returncodes: dict[int, int] = {}    # pid -> returncode, once ended
        self._next = 0
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self._proc.stdout:
            msg = json.loads(line)
            with self._cond:
                if "id" in msg:
                    self._pids[msg["id"]] = msg["pid"]
                    self.returncodes.pop(msg["pid"], None)    # an earlier child's, whose pid came round again
                else:
                    self.returncodes[msg["pid"]] = msg["returncode"]
                self._cond.notify_all()
        with self._cond:                          # the server is gone: nothing more will come
            self._proc.wait()
            self._cond.notify_all()

    def alive(self) -> bool:
        return self._proc.poll() is None

    def fork(self, req: dict, timeout: float = 120.0) -> int:
        with self._cond:
            self._next += 1
            rid = self._next
            self._proc.stdin.write((json.dumps(dict(req, id=rid)) + "\n").encode())
            self._proc.stdin.flush()
            if not self._cond.wait_for(lambda: rid in self._pids or not self.alive(), timeout):
                raise RuntimeError("the warm server did not fork within its time")
            if rid not in self._pids:
                raise RuntimeError(f"the warm server ended with {self._proc.returncode}")
            return self._pids.pop(rid)

    def wait(self, pid: int, timeout: float | None) -> int | None:
        with self._cond:
            self._cond.wait_for(lambda: pid in self.returncodes or not self.alive(), timeout)
            return self.returncodes.get(pid)

    def close(self):
        if self.alive():
            self._proc.stdin.close()
            self._proc.wait(30)
        shutil.rmtree(self._tmp, ignore_errors=True)


_server: _Server | None = None


def _get() -> _Server:
    global _server
    if _server is None or not _server.alive():
        _server = _Server()
        atexit.register(_server.close)
    return _server


class Child:
    """The parts of ``subprocess.Popen`` (text mode, captured output) the tests use, for a forked child."""

    def __init__(self, server: _Server, pid: int, out: str, err: str):
        self._server, self.pid, self._out, self._err = server, pid, out, err
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self._server.returncodes.get(self.pid)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = self._server.wait(self.pid, timeout)
            if self.returncode is None:
                raise subprocess.TimeoutExpired(["<warm child>", str(self.pid)], timeout)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:                  # never a signal to a reaped pid another process may hold
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        self.wait(timeout)
        return (Path(self._out).read_text(errors="replace"), Path(self._err).read_text(errors="replace"))


def start(code: str, cwd, args=(), env: dict | None = None, stdin: int | None = None) -> Child:
    """Fork ``python -c code *args`` in ``cwd`` with ``env`` (default: this process's); ``stdin`` a
    terminal's fd, or None for /dev/null. Its standard output and error are captured for ``communicate``."""
    server = _get()
    fd, out = tempfile.mkstemp(prefix="out-", dir=server._tmp)
    os.close(fd)
    fd, err = tempfile.mkstemp(prefix="err-", dir=server._tmp)
    os.close(fd)
    req = {"code": code, "args": [str(a) for a in args], "cwd": str(cwd), "env": dict(os.environ if env is None else env),
           "stdin": os.devnull if stdin is None else os.ttyname(stdin), "stdout": out, "stderr": err}
    return Child(server, server.fork(req), out, err)


def run(code: str, cwd, timeout: float, args=(), env: dict | None = None) -> subprocess.CompletedProcess:
    """``subprocess.run([python, "-c", code, *args], capture_output=True, text=True, timeout=...)`` on a
    warm child."""
    p = start(code, cwd, args, env)
    try:
        out, err = p.communicate(timeout)
    finally:
        if p.poll() is None:
            p.kill()
    return subprocess.CompletedProcess(["<warm child>"], p.returncode, out, err)
