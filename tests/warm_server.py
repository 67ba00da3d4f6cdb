"""The warm Python that forks the tests' child processes (tests/warm.py is its client).

Run as ``python -P warm_server.py MODULE ...``: it imports the modules once, then reads requests,
one JSON line each on its standard input, and forks a child for each. It answers on its standard
output, one JSON line each: ``{"id": N, "pid": P}`` once forked, ``{"pid": P, "returncode": R}``
once that child has ended (R as ``subprocess.Popen.returncode``: the exit status, or minus the
signal). At the end of its input it kills the children that are left and exits.

A child leaves the server's loop and becomes what ``python -c CODE`` would be in its place: the
request's working folder, environment and standard streams (files, or a terminal by its path),
``sys.argv == ["-c", *args]``, a fresh ``__main__``, and the interpreter's own way out (a traceback and
exit 1, ``SystemExit``'s status, the non-daemon threads joined, atexit), because CODE runs at the
script's top level after the loop has returned. The server sets no signal handler and starts no
thread, so the child starts with the dispositions a new interpreter sets. The preloaded objects are
frozen out of the cyclic collector (``gc.freeze``, made for servers that fork): without it every
child's collections and exit touched the whole heap and copied it page by page (about 1 s a child).
"""

from __future__ import annotations

import importlib
import json
import os
import select
import signal
import sys
import types


def _send(msg: dict) -> None:
    os.write(1, (json.dumps(msg) + "\n").encode())


def _reap(children: set) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            children.clear()
            return
        if pid == 0:
            return
        children.discard(pid)
        _send({"pid": pid, "returncode": os.waitstatus_to_exitcode(status)})


def serve() -> dict | None:
    """The server's loop: None at the end of the input, or a request (in the child that runs it)."""
    children: set[int] = set()
    buf = b""
    while True:
        ready, _, _ = select.select([0], [], [], 0.01 if children else None)
        _reap(children)
        if not ready:
            continue
        chunk = os.read(0, 65536)
        if not chunk:
            for pid in children:
                os.kill(pid, signal.SIGKILL)
            return None
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            req = json.loads(line)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                return req
            children.add(pid)
            _send({"id": req["id"], "pid": pid})


def become(req: dict) -> dict:
    """Turn this forked child into the request's process; its globals for the code."""
    tty = req["stdin"] != os.devnull         # a terminal's end, opened as openpty opens it (read and write)
    flags = {0: (os.O_RDWR if tty else os.O_RDONLY) | os.O_NOCTTY, 1: os.O_WRONLY | os.O_TRUNC,
             2: os.O_WRONLY | os.O_TRUNC}
    for fd, path in enumerate((req["stdin"], req["stdout"], req["stderr"])):
        new = os.open(path, flags[fd])
        os.dup2(new, fd)
        os.close(new)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    sys.argv = ["-c", *req["args"]]
    sys.path.insert(0, "")                   # as python -c puts the working folder first
    main = types.ModuleType("__main__")
    main.__dict__["__builtins__"] = __builtins__
    sys.modules["__main__"] = main
    return main.__dict__


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))     # the tests' fakes
    for name in sys.argv[1:]:
        importlib.import_module(name)
    import gc
    gc.freeze()
    request = serve()
    if request is not None:
        exec(compile(request["code"], "<string>", "exec"), become(request))
