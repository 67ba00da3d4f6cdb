"""The live streamer's worker process: reads the ring :class:`~ballbeam.twin.rerun_live.LiveStreamer`
fills, steps the shadow or closed-loop twin in the loop's idle time and logs rig, twin and
residuals to Rerun (:mod:`ballbeam.twin.rerun_scene`), at idle priority on the CPUs given.
"""

from __future__ import annotations

import time

import numpy as np

from .rerun_live import _FIELDS, _now_ns
from .rerun_scene import (attach_sink, blueprint, log_scene, make_recording, send_poses, send_residuals,
                          send_signals)

__all__ = ["SOURCE_OF_KIND", "LABEL_OF_KIND"]


#: a second twin's entity path prefix, by kind (the first is always ``twin/``)
SOURCE_OF_KIND = {"shadow": "shadow", "closed-loop": "closed_loop"}

#: how each kind of twin is named in legends, view titles and messages
LABEL_OF_KIND = {"shadow": "shadow twin", "closed-loop": "closed-loop twin"}


class _LiveWorker:
    """The logging side of :class:`~ballbeam.twin.rerun_live.LiveStreamer` (runs in its process; testable in-process)."""

    def __init__(self, config: dict, rec=None):
        from ballbeam.models.model import load_model

        from .shadow import ClosedLoopTwin, ShadowTwin

        self.cfg = config
        spec = config["spec"]
        self.dt = dt = config["dt_s"]
        # the twins are built (models compiled, modules imported) before the loop starts, and put
        # on the rig's state at the first sample (the real ball is placed by hand)
        self.twins = []
        for i, kind in enumerate(config["twins"]):
            # the first twin is the ghost and the residuals' reference, under twin/; a second one is
            # named for what it is: shadow/... or closed_loop/...
            src = "twin" if i == 0 else SOURCE_OF_KIND[kind]
            if kind == "shadow":
                tw = ShadowTwin(spec, dt)
            else:
                tw = ClosedLoopTwin(spec, config["controller"], dt, seed=config["seed"])
            self.twins.append((src, kind, tw))
        self.started = False
        resync = float(config.get("resync_s") or 0.0)
        self.resync_every = int(round(resync / dt)) if resync > 0 else 0
        # the samples the trailing fit of a re-sync looks back over (at least 3)
        self.window = max(3, int(round(float(config.get("rate_window_s", 0.3)) / dt)) + 1)
        self.hist = np.empty((0, 3))
        self.sq = np.zeros(3)                            # the first twin's residuals' sum of squares
        self.sq_twins = [np.zeros(3) for _ in self.twins]  # every twin's
        self.nres = 0
        label = LABEL_OF_KIND.get(config["twins"][0] if config["twins"] else "", "twin")
        extra = {src: LABEL_OF_KIND[kind] for src, kind, _ in self.twins[1:]}
        self.rec = rec if rec is not None else make_recording()
        bp = blueprint(twin_label=label, residuals=bool(self.twins), extra=extra)
        self.url = attach_sink(self.rec, config["sink"], save_path=config["save_path"], web_port=config["web_port"],
                               grpc_port=config["grpc_port"], blueprint_=bp) if rec is None else None
        self.pose = log_scene(self.rec, load_model(spec), twin=bool(config["twins"]), twin_label=label, extra=extra)
        self.every = max(1, int(round(1.0 / (config["rate_Hz"] * self.dt))))
        self.k = 0
        self.logged = 0
        self.steps = 0
        self.resyncs = 0
        self._pending: list = []        # (kept rig rows, [kept twin outputs]) stepped, not yet logged

    def _start_twins(self, first_row) -> None:
        c = self.cfg
        x0 = float(first_row[1]) if c["x0_m"] is None else c["x0_m"]
        th0 = float(first_row[2]) if c["theta0_rad"] is None else c["theta0_rad"]
        for _, _, tw in self.twins:
            tw.restart(x0, th0)
        self.started = True

    def advance(self, rows: np.ndarray, may_go=None) -> int:
        """Step the twins through the samples of ``rows`` (n x 5) in order; returns how many.

        ``may_go()``, if given, is asked before each sample and a False stops the stepping there
        (the rest is for a later call). What is stepped waits in a buffer for :meth:`flush`.
        """
        from .shadow import trailing_state

        n = rows.shape[0]
        if n == 0:
            return 0
        if not self.started:
            self._start_twins(rows[0])
        k0, every, w = self.k, self.resync_every, self.window
        outs = [np.empty((n, 3)) for _ in self.twins]
        steps = [(tw.step, kind == "shadow", out) for (_, kind, tw), out in zip(self.twins, outs)]
        u, ref = rows[:, 3].tolist(), rows[:, 4].tolist()
        m = n
        for j in range(n):
            if may_go is not None and not may_go():
                m = j
                break
            k = k0 + j
            if every and k and k % every == 0:
                seg = np.concatenate([self.hist, rows[:j + 1, :3]])[-w:]
                if seg.shape[0] >= 3:
                    for (_, kind, tw) in self.twins:
                        if kind == "shadow":
                            tw.restart(*trailing_state(seg[:, 0], seg[:, 1], seg[:, 2]))
                            self.resyncs += 1
            for step, shadow, out in steps:
                out[j] = step(u[j] if shadow else ref[j])
        if m == 0:
            return 0
        done = rows[:m]
        if every:
            self.hist = np.concatenate([self.hist, done[:, :3]])[-w:]
        if self.twins:
            self.sq += np.sum((done[:, 1:4] - outs[0][:m]) ** 2, axis=0)
            for acc, o in zip(self.sq_twins, outs):
                acc += np.sum((done[:, 1:4] - o[:m]) ** 2, axis=0)
            self.nres += m
        self.steps += m * len(self.twins)
        keep = ((k0 + np.arange(m)) % self.every) == 0
        self.k += m
        self._pending.append((done[keep], [o[:m][keep] for o in outs]))
        return m

    def flush(self) -> None:
        """Log what :meth:`advance` stepped: the rig, the reference, the twins, the poses, the residuals."""
        if not self._pending:
            return
        kept = np.concatenate([p[0] for p in self._pending])
        outs = [np.concatenate([p[1][i] for p in self._pending]) for i in range(len(self.twins))]
        self._pending = []
        t = kept[:, 0]
        if not t.size:
            return
        rig = {"x": kept[:, 1], "theta": kept[:, 2], "u": kept[:, 3]}
        rec, pose = self.rec, self.pose
        send_signals(rec, "rig", t, rig)
        send_signals(rec, "reference", t, {"x": kept[:, 4]})
        send_poses(rec, pose, "rig", t, rig["x"], rig["theta"])
        for i, ((src, _, _), o) in enumerate(zip(self.twins, outs)):
            sig = {"x": o[:, 0], "theta": o[:, 1], "u": o[:, 2]}
            send_signals(rec, src, t, sig)
            if i == 0:
                send_poses(rec, pose, "twin", t, sig["x"], sig["theta"])
                send_residuals(rec, t, {s: rig[s] - sig[s] for s in sig})
        self.logged += int(t.size)

    def process(self, rows: np.ndarray) -> None:
        """Step the twins with every sample of ``rows`` (n x 5) and log every ``every``-th."""
        self.advance(rows)
        self.flush()

    def close(self) -> None:
        self.rec.flush()
        if self.cfg["sink"] == "save":
            self.rec.disconnect()


def _worker_main() -> None:
    """Entry point of the streaming process: read the ring, step the twins, log, until asked to stop.

    Reads ``(shared-memory name, config)`` pickled on stdin; sends pickled messages on its
    stdout (``{"url": ...}`` once ready or ``{"error": ...}``, then the statistics), whose file
    descriptor is moved aside first so that nothing else printed can corrupt them.
    """
    import os
    import pickle
    import signal
    import sys
    from multiprocessing import resource_tracker, shared_memory

    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)                                         # anything printed goes to stderr

    class _Conn:
        def send(self, obj):
            pickle.dump(obj, out)
            out.flush()

    conn = _Conn()
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the loop's business
    except (ValueError, OSError):
        pass
    cpus = os.environ.get("BALLBEAM_STREAM_CPUS")
    if cpus:                                              # off the pinned loop's core (threads inherit it)
        try:
            for tid in _threads():
                os.sched_setaffinity(tid, {int(c) for c in cpus.split(",")})
        except (AttributeError, OSError, ValueError):
            pass
    ppid = os.getppid()
    try:
        shm_name, config = pickle.load(sys.stdin.buffer)
        shm = shared_memory.SharedMemory(name=shm_name)
        try:   # the parent owns the segment: this process must not unlink it at exit (Python < 3.13)
            resource_tracker.unregister(shm._name, "shared_memory")
        except Exception:  # noqa: BLE001
            pass
        cap = config["capacity"]
        head = shm.buf[:64].cast("q")
        ring = np.frombuffer(shm.buf, dtype=np.float64, count=_FIELDS * cap, offset=64).reshape(cap, _FIELDS)
        worker = _LiveWorker(config)
    except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
        conn.send({"error": f"{type(exc).__name__}: {exc}"})
        return
    # the start (imports, the twins' models, the scene) at the normal priority: the loop waits for it and
    # does not run yet, and at idle priority a busy machine held it for a minute and more; every thread
    # there is now, Rerun's included, at idle priority before the loop is told to go (later ones inherit it)
    _lower_priority()
    conn.send({"url": worker.url, "pid": os.getpid()})
    t_ready = os.times()
    cpu_ready = t_ready.user + t_ready.system
    tail = 0
    dropped = 0
    margin = min(4096, cap // 4)
    poll = config["poll_s"]
    dt_ns = int(config["dt_s"] * 1e9)
    # MuJoCo on the other core slows the loop's own computation while they overlap, so the twins
    # step only in the loop's idle time: from a push (the loop's output is out) for 60 % of a
    # period, well before its next tick; if the pushes stop for 20 periods the loop is not
    # running and the twins step freely. Rerun's logging, not MuJoCo, goes on at any time.
    window_ns, idle_ns = int(0.6 * dt_ns), 20 * dt_ns
    nap = min(1e-4, 0.1 * config["dt_s"])

    def in_window() -> bool:
        return _now_ns() - head[2] < window_ns

    pending = np.empty((0, _FIELDS))
    next_read = time.monotonic()
    while True:
        stop = head[1] != 0
        now = time.monotonic()
        if now >= next_read or stop:
            next_read = now + poll
            h = int(head[0])
            if h - tail > cap - margin:            # the ring overran: skip to what is still intact
                skip = h - tail - (cap - margin)
                dropped += skip
                tail += skip
            if h > tail:
                idx = np.arange(tail, h) & (cap - 1)
                pending = np.concatenate([pending, ring[idx]]) if pending.size else ring[idx].copy()
                tail = h
            if pending.shape[0] > cap:             # the twins cannot keep up: drop the oldest
                dropped += pending.shape[0] - cap
                pending = pending[-cap:]
        if pending.shape[0]:
            since = _now_ns() - head[2]
            if stop or since > idle_ns:
                m = worker.advance(pending)
            elif since < window_ns:
                m = worker.advance(pending, may_go=in_window)
            else:
                m = 0
            if m:
                pending = pending[m:]
            if not pending.shape[0]:
                worker.flush()
        if stop and int(head[0]) == tail and not pending.shape[0]:
            break
        if os.getppid() != ppid:                         # the loop's process is gone
            break
        if pending.shape[0]:
            time.sleep(nap)                              # catch the loop's next idle time
        else:
            time.sleep(max(0.0, next_read - time.monotonic()))
    worker.flush()
    worker.close()
    del ring
    head.release()
    shm.close()
    rms, rms_twins = {}, {}
    if worker.nres:
        rms = {s: float(v) for s, v in zip(("x", "theta", "u"), np.sqrt(worker.sq / worker.nres))}
        for (src, kind, _), acc in zip(worker.twins, worker.sq_twins):
            rms_twins[kind] = {s: float(v) for s, v in zip(("x", "theta", "u"), np.sqrt(acc / worker.nres))}
    cpu = os.times()
    conn.send({"dropped": dropped, "logged": worker.logged, "twin_steps": worker.steps, "resyncs": worker.resyncs,
               "rms": rms, "rms_twins": rms_twins,
               "cpu_s": cpu.user + cpu.system, "cpu_run_s": cpu.user + cpu.system - cpu_ready})


def _threads() -> list[int]:
    """This process's threads (Linux: /proc/self/task), else just the calling one (0)."""
    import os
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _lower_priority() -> None:
    """The streaming process yields the CPU to the loop: Linux's SCHED_IDLE (it runs only on a CPU
    nothing else wants), else nice 19 on POSIX, the IDLE priority class on Windows."""
    import os
    import sys
    try:
        if sys.platform.startswith("win"):
            import ctypes
            k32 = ctypes.windll.kernel32
            k32.SetPriorityClass(k32.GetCurrentProcess(), 0x00000040)   # IDLE_PRIORITY_CLASS
            return
        if hasattr(os, "SCHED_IDLE"):
            try:
                for tid in _threads():     # the ones numpy's import started too; later ones inherit it
                    os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
                return
            except OSError:
                pass
        os.nice(19)
    except (OSError, AttributeError, ValueError):
        pass
