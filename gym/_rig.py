"""The rig env's link to its board: :class:`ballbeam.hardware.tick.Ticker` under the one supervisor, plus the rates.

Every call that touches the board runs on the supervisor's board thread
(:class:`ballbeam.hardware.stopping.Supervisor`, the one ``rig run`` and ``rig check`` use), the
board's ``open`` included: the env hands it whole pieces of work (a step's periods, a reset's
levelling) through :meth:`RigLink.call`, and the main thread waits, so that a read that hangs inside
a step cannot hold a signal (the supervisor ends the process after its grace time; the armed
watchdog zeroes the outputs), and no signal handler touches the board. A stop signal during a
piece of work stops it at its next period; between pieces (the agent computing) the board thread
takes the way out by itself. Either way the board is at 0 V and closed, the log finished by the
thread that writes it, and the program ends with ``SystemExit(128 + signal)``.
"""

from __future__ import annotations

import atexit
import dataclasses
import math

from ._twin import RateFilter

__all__ = ["RigLink"]


class RigLink:
    """A board through :class:`ballbeam.hardware.tick.Ticker` (the loop's period: pacing, read,
    watchdog, deadline, calibration, checks, the safety layer, the log), plus the observation's
    rate filter. The hard limits and the log path are checked before the board is touched.

    A virtual board is re-opened at every :meth:`open` with the episode's seed and ball (one
    board, one ticker and one log over the env's life); a Quanser card is opened once.

    Parameters
    ----------
    spec : RigSpec
    dt_s : float
    board : str
        ``"virtual"`` or a Quanser card type.
    card_id : str
    options : LoopOptions
        The run's options (the one options class of a rig run); ``skip_missed`` is set, so that an
        agent's pause between steps skips ticks (no catch-up burst) on any board.
    """

    def __init__(self, spec, dt_s: float, *, board: str = "virtual", card_id: str = "0", options=None):
        from ballbeam.hardware.limits import check_hard_limits
        from ballbeam.hardware.loop_types import LoopOptions

        self.spec, self.dt_s, self.kind = spec, float(dt_s), board
        self.card_id = card_id
        self.virtual = board == "virtual"
        o = options if options is not None else LoopOptions(realtime=not self.virtual)
        self.options = dataclasses.replace(o, skip_missed=True)
        # refused here, at make time, before any board exists (the Ticker checks again against the board)
        check_hard_limits(spec, watchdog_timeout_s=o.watchdog_timeout_s, accept=o.accept_spec_limits,
                          real_board=not self.virtual)
        if o.log_path is not None:
            from ballbeam.models.runlog import check_log_path
            check_log_path(o.log_path, overwrite=o.overwrite_log)
        self.ticker = None
        self.sup = None
        self._atexit = None
        self.rates = RateFilter(self.dt_s)
        self._rs = None

    # --- the supervisor ---------------------------------------------------------------------
    def _supervisor(self):
        from ballbeam.hardware.stopping import Supervisor, in_main_thread
        if self.sup is None and self.options.handle_signals and in_main_thread():
            o = self.options
            self.sup = Supervisor(grace_s=o.stop_grace_s, hang_s=o.hang_timeout_s, on_idle_request=self._idle_stop,
                                  exit_on_idle_signal=True).start()
            self.sup.live.real_board = not self.virtual
            self._atexit = self._at_exit          # after the supervisor's: atexit runs it first
            atexit.register(self._atexit)
        return self.sup

    def call(self, fn):
        """``fn()`` on the board thread (inline without a supervisor); a stop signal's way out after it."""
        sup = self.sup
        if sup is None or sup.on_board_thread():
            return fn()
        if sup.live.request:
            self._signal_exit()
        out = sup.call(fn)
        if sup.live.request:
            self._signal_exit()
        return out

    def _signal_exit(self):
        req = self.sup.live.request
        self.close(req.get("stop"))
        raise SystemExit(128 + int(req.get("signum", 15)))

    def _idle_stop(self) -> None:
        """On the board thread, a stop signal between pieces of work: 0 V, closed, the log finished."""
        t, self.ticker = self.ticker, None
        if t is not None:
            t.close(self.sup.live.request.get("stop") if self.sup is not None else None)

    def _at_exit(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at exit the way out is tried, nothing more
            pass

    # --- the board ----------------------------------------------------------------------------
    @property
    def board(self):
        return None if self.ticker is None else self.ticker.board

    @property
    def safety(self):
        return self.ticker.safety

    @property
    def late_max_s(self) -> float:
        return 0.0 if self.ticker is None else self.ticker.late_max_s

    def open(self, *, seed: int = 0, x0_m: float = 0.0, friction: bool = True, inductance: bool = True,
             noise: bool = True) -> None:
        """Open the board at 0 V; a virtual board with its twin's ball at rest at ``x0_m`` and its noise from ``seed``."""
        self._supervisor()
        self.call(lambda: self._open(seed, x0_m, friction, inductance, noise))

    def _open(self, seed, x0_m, friction, inductance, noise) -> None:
        from ballbeam.hardware.backends import open_board
        from ballbeam.hardware.tick import Ticker

        if self.ticker is None:
            kw = {}
            if self.virtual:
                from ballbeam.models.chain import Chain
                kw = {"seed": int(seed), "x0_m": float(x0_m),
                      "chain": Chain(friction=friction, inductance=inductance, noise=noise)}
            else:
                kw = {"card_id": self.card_id}
            board = open_board(self.kind, self.spec, dt_s=self.dt_s, **kw)
            live = self.sup.live if self.sup is not None else None
            ticker = Ticker(board, self.spec, self.dt_s, self.options,
                            request=None if live is None else live.request, beat=None if live is None else live.beat)
            try:
                board.open()
                ticker.stop()
            except BaseException:
                board.safe_close()       # 0 V and close whatever opened, then the one-line error
                raise
            self.ticker = ticker
        elif self.virtual:               # the same board object, its twin re-made for the episode
            b = self.ticker.board
            b.close()
            b.seed, b.x0_m = int(seed), float(x0_m)
            b.open()

    def start(self, *, zero_encoder: bool = True) -> None:
        """:meth:`Ticker.start <ballbeam.hardware.tick.Ticker.start>` (0 V, encoder zero, soft start,
        watchdog, amplifier), and the rate filters restart."""
        def go():
            self.ticker.start(zero_encoder=zero_encoder)
            if self.sup is not None:
                self.sup.live.set_phase("running")
            self._rs = None
        self.call(go)

    def observe(self) -> tuple[float, float, float, float]:
        """One period: (x, x_dot, theta, theta_dot), the rates the controllers' filtered differences
        (a tripped or non-finite sample keeps the last rates)."""
        return self.call(self._observe)

    def _observe(self):
        s = self.ticker.tick()
        x, th = s.x_m, s.theta_rad
        if math.isfinite(x) and math.isfinite(th):
            self._rs = self.rates.start(x, th) if self._rs is None else self.rates.step(self._rs, x, th)
        vx, vth = (0.0, 0.0) if self._rs is None else self._rs[:2]
        return x, vx, th, vth

    def send(self, motor_V: float, reference_m: float = math.nan) -> float:
        """The motor volts through the safety layer to the board; returns the board volts written."""
        return self.call(lambda: self.ticker.send(motor_V, reference_m))

    def motor_V(self, board_V: float) -> float:
        return self.ticker.motor_V(board_V) if self.ticker is not None else 0.0

    @property
    def tripped(self) -> str | None:
        return None if self.ticker is None else self.ticker.tripped

    def stop(self) -> None:
        if self.ticker is not None:
            self.call(self.ticker.stop)

    def pause(self) -> list[str]:
        """0 V with the watchdog and clock off, for a wait of any length (:meth:`start` re-arms)."""
        def go():
            if self.sup is not None:
                self.sup.live.set_phase("paused")
            return [] if self.ticker is None else self.ticker.pause()
        return self.call(go)

    def close(self, stop_reason: str | None = None) -> list[str]:
        """0 V and close the board, whatever fails (on the board thread), then end the supervisor; the errors met."""
        def go():
            t, self.ticker = self.ticker, None
            if self.sup is not None:
                self.sup.live.set_phase("stopping")
            return [] if t is None else t.close(stop_reason)
        sup = self.sup
        try:
            errors = go() if sup is None else sup.call(go)
        finally:
            if sup is not None:
                self.sup = None
                sup.close()
                if self._atexit is not None:
                    atexit.unregister(self._atexit)
                    self._atexit = None
        return errors

    def truth(self) -> tuple[float, float] | None:
        """The plant's true (x, theta) on a virtual board, else None (read on the board thread)."""
        p = getattr(self.board, "plant", None)
        return None if p is None else p.observe()
