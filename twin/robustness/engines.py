"""Engines that run a study's chunks: ``local`` (this process) and ``ray`` (Ray tasks).

Both take the same list of :class:`~.chunk.ChunkTask` and return the rows of every chunk;
a simulation's row does not depend on the engine (see :mod:`.chunk`).

local
    The chunks one after the other, each a ``mujoco.batch`` of ``workers`` threads.
ray
    One Ray task per chunk (``num_cpus=1``, a one-thread batch each), ``max_retries`` retries
    when the worker process dies (Ray resubmits the whole chunk, whose rows then come back
    once: a chunk's rows are its return value, never written on the way). Without an
    address it starts a local Ray instance with ``workers`` CPUs and stops it at the end;
    with one it joins that cluster (``ray start --head`` on the head node, ``ray start
    --address HEAD:6379`` on the others, or ``ray up cluster.yaml``).
"""

from __future__ import annotations

import os
import pickle
import time
from dataclasses import replace

from .chunk import ChunkTask, run_chunk

__all__ = ["EngineError", "check_ray", "check_address", "run_local", "run_ray", "KILL_MARKER_ENV", "RAY_HINT"]

#: For the retry test: a path; the first Ray task to find no file there makes it and kills its worker.
KILL_MARKER_ENV = "BALLBEAM_ROBUSTNESS_KILL_MARKER"
RAY_HINT = "the ray engine needs Ray: pip install 'ballbeam[ray]' (or pip install 'ray[default]>=2.9')"


class EngineError(RuntimeError):
    """An engine that cannot start (Ray missing, a cluster that cannot be reached)."""


def run_local(tasks: list[ChunkTask], workers: int, progress=None) -> tuple[list[list[dict]], dict]:
    """The rows of each task, run here on ``workers`` batch threads; and timing figures."""
    out = []
    total = sum(t.nsim for t in tasks)
    done = 0
    t0 = time.perf_counter()
    for t in tasks:
        out.append(run_chunk(replace(t, nthread=workers)))
        done += t.nsim
        if progress is not None:
            progress(done, total)
    return out, {"startup_s": 0.0, "run_s": time.perf_counter() - t0}


def check_ray(address: str | None = None) -> None:
    """What the ray engine needs, before any work: Ray installed (:data:`RAY_HINT`) and, where
    ``address`` is given, a cluster answering there (:func:`check_address`); EngineError otherwise."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise EngineError(RAY_HINT) from None
    if address:
        check_address(address)


def check_address(address: str, timeout_s: float = 3.0) -> None:
    """Raise :class:`EngineError` unless ``address`` (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``)
    answers a TCP connection within ``timeout_s`` (Ray itself retries an unreachable head for
    minutes)."""
    import socket

    if address == "auto":
        return            # Ray finds the running cluster itself, or says at once that there is none
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise EngineError(f"--address {address!r}: expected HOST:PORT (the head's GCS port, 6379 by default), "
                          f"ray://HOST:PORT or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s) as sock:
            grpc = _answers_http2(sock, timeout_s)
    except OSError as exc:
        raise EngineError(f"--address {address}: no Ray head answers there ({exc.strerror or exc}); "
                          f"start one with `ray start --head`") from None
    if not grpc:      # Ray would retry its GCS there for minutes, logging a line every few seconds
        raise EngineError(f"--address {address}: something answers there, but not a Ray head (no gRPC reply); "
                          f"give the head's GCS port (6379 by default), or start one with `ray start --head`")


#: An HTTP/2 client's connection preface and an empty SETTINGS frame (RFC 9113, sec. 3.4 and 6.5)
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _answers_http2(sock, timeout_s: float) -> bool:
    """Whether the server on ``sock`` speaks HTTP/2, as Ray's GCS (a gRPC server) does: its first frame
    after the client's preface is a SETTINGS frame (type 4). An HTTP/1 server, a plain TCP service or a
    port that accepts and stays silent does not."""
    sock.settimeout(timeout_s)
    try:
        sock.sendall(_H2_PREFACE)
        head = b""
        while len(head) < 9:
            chunk = sock.recv(9 - len(head))
            if not chunk:
                return False
            head += chunk
    except OSError:
        return False
    return head[3] == 4


def _quiet_ray() -> None:
    """Ray's Python INFO lines off the terminal (``Connecting to existing Ray cluster ...``): a failure is the
    one EngineError line; Ray's logs stay in its session folder. A level the user set is kept. (Its C++ core
    warns only while it retries an unreachable GCS, which :func:`check_address` refuses first.)"""
    import logging

    log = logging.getLogger("ray")
    if log.level == logging.NOTSET:
        log.setLevel(logging.ERROR)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise EngineError(RAY_HINT) from None
    return ray


def run_ray(tasks: list[ChunkTask], workers: int, address: str | None = None, *, max_retries: int = 3,
            progress=None) -> tuple[list[list[dict]], dict]:
    """The rows of each task, each a Ray task; and timing figures (start-up apart from the run)."""
    ray = _import_ray()
    marker = os.environ.get(KILL_MARKER_ENV) or None
    t0 = time.perf_counter()
    started = False
    if address:
        check_address(address)
    try:
        if ray.is_initialized():
            pass          # a connection this process already holds (a notebook, the tests' cluster)
        elif address:
            _quiet_ray()
            ray.init(address=address, log_to_driver=False, include_dashboard=False, logging_level="ERROR")
        else:
            _quiet_ray()
            ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False, configure_logging=False)
            started = True
    except Exception as exc:   # Ray raises ConnectionError, ValueError, RuntimeError... for a bad cluster
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise EngineError(f"cannot start or join Ray{f' at {address}' if address else ''}: {msg}") from None
    try:
        from .ray_task import run_pickled_chunk

        remote = ray.remote(num_cpus=1, max_retries=max_retries)(run_pickled_chunk)
        t1 = time.perf_counter()
        startup = t1 - t0
        refs = [remote.remote(pickle.dumps(replace(t, nthread=1, kill_marker=marker))) for t in tasks]
        index = {r: i for i, r in enumerate(refs)}
        out: list = [None] * len(refs)
        pending = list(refs)
        total = sum(t.nsim for t in tasks)
        done = 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                i = index[r]
                out[i] = ray.get(r)
                done += tasks[i].nsim
            if progress is not None:
                progress(done, total)
        return out, {"startup_s": startup, "run_s": time.perf_counter() - t1}
    finally:
        if started:
            ray.shutdown()
