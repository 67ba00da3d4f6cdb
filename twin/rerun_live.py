"""Live streaming of a rig run to Rerun: :class:`LiveStreamer`, the loop's side.

The loop pushes each sample into a shared-memory ring (no allocation, no Rerun call in the
loop's thread); a separate process (:mod:`ballbeam.twin.rerun_worker`) reads the ring at
idle priority, steps the twin beside the rig and logs to Rerun. Entity paths and the scene
are :mod:`ballbeam.twin.rerun_scene`'s.
"""

from __future__ import annotations

import math
import time
from typing import Iterable, Sequence


__all__ = ["LiveStreamer"]


_FIELDS = 5          # t, x, theta, u, reference per pushed sample


_now_ns = time.perf_counter_ns     # a system-wide monotonic clock (CLOCK_MONOTONIC, QueryPerformanceCounter)


class LiveStreamer:
    """Stream a running rig (and its twin, in lock step) to Rerun without disturbing the loop.

    The loop calls :meth:`push` once per sample: it writes five floats and the time into a
    shared-memory ring and bumps a counter - no allocation, no lock, no system call, never
    blocks (about a microsecond). A separate *process* (so the loop's interpreter lock is never
    contended), at the lowest scheduling priority once it has started (SCHED_IDLE on Linux: on a
    busy machine the loop wins the CPU; :meth:`start`, before the loop runs, at the normal one),
    reads the ring every ``poll_s``, steps the twin(s) with every sample,
    decimates to ``rate_Hz`` and logs to Rerun. It steps the twins only in the loop's idle
    time, from a push for 60 % of a period: MuJoCo running on the other core while the loop
    computes slowed the virtual rig's computation (its p99 by 20-40 % on the development VM),
    Rerun's logging did not. If the process falls more than the ring behind, the oldest
    samples are dropped (counted in :meth:`close`'s statistics).

    Parameters
    ----------
    spec : RigSpec
        The rig the twin is built from.
    dt_s : float
        Control period (s).
    sink : {"save", "serve", "spawn"}
        Where the stream goes: an .rrd (``save_path``), a web viewer on localhost, the native viewer.
    save_path : str or Path, optional
        The .rrd for ``sink="save"``.
    twins : sequence of {"shadow", "closed-loop"}
        ``shadow``: a twin fed the rig's applied voltage (the gap is model error);
        ``closed-loop``: a twin running ``controller`` on the same reference (the gap is performance).
        The first one is drawn as the ghost and named ``twin/...``; a second goes under its kind's
        name, ``shadow/...`` or ``closed_loop/...`` (signals only). Empty: the rig alone.
    controller : Controller, optional
        A copy of the rig's controller (not reset or stepped by the rig), for ``closed-loop``.
    x0_m, theta0_rad : float, optional
        The twins' initial state; None (default): the rig's first pushed sample (the real ball is
        placed by hand, so its start is known only then).
    rate_Hz : float
        Rows logged per second (plots and poses).
    capacity : int
        Samples the ring holds (a power of two; default 2^16, 65 s at 1 kHz).
    poll_s : float
        How often the process reads the ring (s): the viewer's refresh. Each read costs the
        process a dozen Rerun calls whatever the number of rows, and each burst of twin steps
        slowed the loop's computation on the development VM for a while after it (ten 1 ms
        MuJoCo bursts a second: about 3 % of its median; pure Python bursts: not measurably),
        so fewer, longer reads disturb the loop less.
    web_port, grpc_port : int, optional
        Ports for ``sink="serve"``.
    seed : int
        Noise seed of the closed-loop twin's signal chain.
    resync_s : float
        Put the shadow twin back on the rig's measured state every ``resync_s`` s (0: never), so
        that its gap measures the model's error over that horizon rather than the unstable open
        loop's drift; the state is a quadratic fit over the last ``rate_window_s`` s of samples
        (:func:`~ballbeam.twin.shadow.trailing_state`).
    rate_window_s : float
        The re-sync's fit window (s).
    cpus : iterable of int, optional
        The CPUs the streaming process (all its threads) may run on, e.g. all but the one the
        loop is pinned to (``run_loop(cpu=...)``). Default: the caller's.
    """

    def __init__(self, spec, dt_s: float, *, sink: str = "save", save_path=None, twins: Sequence[str] = ("shadow",),
                 controller=None, x0_m: float | None = None, theta0_rad: float | None = None,
                 rate_Hz: float = 100.0, capacity: int = 1 << 16, poll_s: float = 0.2, web_port: int | None = None,
                 grpc_port: int | None = None, seed: int = 0, resync_s: float = 0.0, rate_window_s: float = 0.3,
                 cpus: Iterable[int] | None = None):
        if sink not in ("save", "serve", "spawn"):
            raise ValueError(f"unknown Rerun sink {sink!r} (save, serve, spawn)")
        if sink == "save" and save_path is None:
            raise ValueError("sink 'save' needs save_path")
        for tw in twins:
            if tw not in ("shadow", "closed-loop"):
                raise ValueError(f"unknown twin {tw!r} (shadow, closed-loop)")
        if "closed-loop" in twins and controller is None:
            raise ValueError("a closed-loop twin needs a copy of the controller")
        if not (math.isfinite(resync_s) and resync_s >= 0):
            raise ValueError(f"resync must be a non-negative time, got {resync_s}")
        if not (math.isfinite(rate_window_s) and rate_window_s > 0):
            raise ValueError(f"the re-sync's rate window must be a positive time, got {rate_window_s}")
        if capacity < 1024 or capacity & (capacity - 1):
            raise ValueError("capacity must be a power of two of at least 1024")
        self.config = {"spec": spec, "dt_s": float(dt_s), "sink": sink, "save_path": None if save_path is None else str(save_path),
                       # the controller's copy only for a closed-loop twin: unpickling it imports the
                       # controllers' modules and python-control (about 4 s) in the worker
                       "twins": tuple(twins), "controller": controller if "closed-loop" in twins else None,
                       "x0_m": None if x0_m is None else float(x0_m),
                       "theta0_rad": None if theta0_rad is None else float(theta0_rad), "rate_Hz": float(rate_Hz), "capacity": int(capacity),
                       "poll_s": float(poll_s), "web_port": web_port, "grpc_port": grpc_port, "seed": int(seed),
                       "resync_s": float(resync_s), "rate_window_s": float(rate_window_s)}
        self.cpus = None if cpus is None else {int(c) for c in cpus}
        if self.cpus is not None and not self.cpus:
            raise ValueError("cpus: at least one CPU")
        self.capacity = int(capacity)
        self._mask = self.capacity - 1
        self._shm = None
        self._proc = None
        self._n = 0
        self._ring = None
        self._head = None
        self.url: str | None = None
        self.stats: dict = {}

    # -- lifecycle
    def start(self, timeout_s: float = 60.0) -> "LiveStreamer":
        """Start the logging process; returns when it has logged the scene and is reading the ring.

        Raises
        ------
        RuntimeError
            If the process fails to start (its error message is passed on).
        """
        import os
        import pickle
        import queue
        import subprocess
        import sys
        import threading
        from multiprocessing import shared_memory

        nbytes = 64 + 8 * _FIELDS * self.capacity
        self._shm = shared_memory.SharedMemory(create=True, size=nbytes)
        buf = self._shm.buf
        buf[:nbytes] = bytes(nbytes)
        self._head = buf[:64].cast("q")            # [0]: samples pushed, [1]: stop request, [2]: last push (ns)
        self._ring = buf[64:nbytes].cast("d")
        # a fresh interpreter (-I: the current folder is not on sys.path, so a checkout's control/
        # cannot shadow python-control), not multiprocessing's spawn: that re-runs the caller's
        # __main__, which breaks scripts without a main guard and code run from stdin
        env = dict(os.environ)
        if self.cpus:
            env["BALLBEAM_STREAM_CPUS"] = ",".join(str(c) for c in sorted(self.cpus))
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-c", "from ballbeam.twin.rerun_worker import _worker_main; _worker_main()"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self._msgs: queue.Queue = queue.Queue()

        def reader(fh, q):
            while True:
                try:
                    q.put(pickle.load(fh))
                except (EOFError, OSError, pickle.UnpicklingError):
                    q.put(None)
                    return

        threading.Thread(target=reader, args=(self._proc.stdout, self._msgs), daemon=True,
                         name="ballbeam-rerun-reader").start()
        try:
            pickle.dump((self._shm.name, self.config), self._proc.stdin)
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            msg = self._msgs.get(timeout=timeout_s)
        except queue.Empty:
            self._abort()
            raise RuntimeError(f"the Rerun streaming process did not start within {timeout_s:g} s") from None
        if msg is None or "error" in msg:
            self._abort()
            why = "it exited" if msg is None else msg["error"]
            raise RuntimeError(f"Rerun streaming process failed to start: {why}")
        self.url = msg.get("url")
        self._n = 0
        return self

    def push(self, t_s: float, x_m: float, theta_rad: float, u_V: float, reference_m: float) -> None:
        """Hand one sample to the streamer (the loop's only call; never blocks, never raises).

        Parameters
        ----------
        t_s : float
            Sample time (s from the start of the run).
        x_m, theta_rad : float
            The rig's measured ball position (m) and beam angle (rad).
        u_V : float
            The voltage applied at the motor for the coming period (V, model sign).
        reference_m : float
            The reference (m).
        """
        ring = self._ring
        if ring is None:
            return
        n = self._n
        b = (n & self._mask) * 5
        ring[b] = t_s
        ring[b + 1] = x_m
        ring[b + 2] = theta_rad
        ring[b + 3] = u_V
        ring[b + 4] = reference_m
        self._n = n + 1
        self._head[0] = n + 1
        self._head[2] = _now_ns()        # when the loop last handed over: its idle time starts

    def close(self, timeout_s: float = 30.0) -> dict:
        """Let the process log what is left, close its sink and end; returns its statistics.

        ``pushed`` samples, ``dropped`` (the ring overran), ``logged`` rows, ``twin_steps``,
        ``resyncs`` of the shadow twin, ``rms``: the RMS of the residuals rig minus the first twin
        over every sample (m, rad, V), ``rms_twins``: the same for every twin, by kind, and the
        process's CPU time (all its threads, user and system): ``cpu_s`` in all, ``cpu_run_s`` from
        when it was ready (s).
        """
        if self._proc is None:
            return self.stats
        import queue
        import subprocess

        self._head[1] = 1
        stats = {}
        try:
            msg = self._msgs.get(timeout=timeout_s)
            stats = msg or {}
        except queue.Empty:
            pass
        try:
            self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            stats["stopped"] = _stop(self._proc, f"did not end within {timeout_s:g} s of the run's end")
        self._release()
        self.stats = {"pushed": self._n, **stats}
        return self.stats

    def report(self) -> list[str]:
        """What the stream left behind, for the user, after :meth:`close`: where it went (the .rrd
        and how to open it, or the viewer) and, per twin, the RMS of the residuals rig minus twin."""
        c = self.config
        lines = []
        if c["sink"] == "save":
            lines.append(f"rerun: saved {c['save_path']} (open it with: rerun {c['save_path']})")
        elif c["sink"] == "serve":
            lines.append(f"rerun: streamed to the web viewer{' at ' + self.url if self.url else ''}")
        else:
            lines.append("rerun: streamed to the native viewer")
        st = self.stats
        labels = {"shadow": "shadow twin", "closed-loop": "closed-loop twin"}
        for kind, r in (st.get("rms_twins") or {}).items():
            if r:
                lines.append(f"rerun: residual rig - {labels.get(kind, kind)} RMS over {st.get('pushed', 0)} samples: "
                             f"x {r['x'] * 1e3:.2f} mm, theta {r['theta'] * 1e3:.2f} mrad, u {r['u']:.3f} V")
        if st.get("dropped"):
            lines.append(f"rerun: {st['dropped']} samples dropped (the streaming process fell behind)")
        if st.get("stopped"):
            lines.append(f"rerun: the streaming process {st['stopped']}; what it had not written is lost")
        return lines

    def _abort(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            _stop(self._proc, "was stopped")
        self._release()

    def _release(self) -> None:
        self._proc = None
        ring, self._ring = self._ring, None
        if ring is not None:
            ring.release()
        if self._head is not None:
            self._head.release()
            self._head = None
        if self._shm is not None:
            try:
                self._shm.close()
            except BufferError:
                pass
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
            self._shm = None

    def __enter__(self) -> "LiveStreamer":
        return self.start() if self._proc is None else self

    def __exit__(self, *exc) -> None:
        self.close()


#: seconds a streaming process gets to end after SIGTERM before it is killed
TERM_GRACE_S = 5.0


def _stop(proc, why: str) -> str:
    """End ``proc``: SIGTERM, then SIGKILL after :data:`TERM_GRACE_S`; what happened, for the report
    (never subprocess.TimeoutExpired: a process that ignores SIGTERM is killed)."""
    import subprocess

    proc.terminate()
    try:
        proc.wait(timeout=TERM_GRACE_S)
        return f"{why} and was terminated"
    except subprocess.TimeoutExpired:
        proc.kill()
        try:
            proc.wait(timeout=TERM_GRACE_S)
        except subprocess.TimeoutExpired:
            return f"{why}, ignored SIGTERM and SIGKILL for {2 * TERM_GRACE_S:g} s, and was left behind (pid {proc.pid})"
        return f"{why}, ignored SIGTERM for {TERM_GRACE_S:g} s and was killed"

