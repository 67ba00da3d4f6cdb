"""The rig env's link to its board: :class:`ballbeam.hardware.tick.Ticker` plus the observation's rates."""

from __future__ import annotations

import math

from ._twin import RateFilter

__all__ = ["RigLink", "levelling_gain_V_per_rad", "levelling_offset_V"]


class RigLink:
    """A board through :class:`ballbeam.hardware.tick.Ticker` (the loop's period: pacing, read,
    watchdog, deadline, calibration, checks, the safety layer, the log), plus the observation's
    rate filter. The hard limits and the log path are checked before the board is touched.

    A virtual board is re-opened at every :meth:`open` with the episode's seed and ball (one
    board, one ticker and one log over the env's life); a Quanser card is opened once.
    """

    def __init__(self, spec, dt_s: float, *, board: str = "virtual", realtime: bool | None = None,
                 ramp_s: float = 1.0, card_id: str = "0", encoder_sign: int = 1, deadline_s: float = 0.02,
                 watchdog_timeout_s: float = 0.1, accept_spec_limits: bool = False, log_path=None,
                 overwrite_log: bool = False, meta: dict | None = None):
        from ballbeam.hardware.limits import check_hard_limits
        from ballbeam.hardware.tick import TickOptions

        self.spec, self.dt_s, self.kind = spec, float(dt_s), board
        self.card_id = card_id
        self.virtual = board == "virtual"
        realtime = (not self.virtual) if realtime is None else bool(realtime)
        # skip_missed: a pause of the agent between steps skips ticks (no catch-up burst), on any board
        self.tick_options = TickOptions(ramp_s=ramp_s, realtime=realtime, deadline_s=deadline_s, skip_missed=True,
                                        watchdog_timeout_s=watchdog_timeout_s, accept_spec_limits=accept_spec_limits,
                                        encoder_sign=encoder_sign, log_path=log_path, overwrite_log=overwrite_log,
                                        meta=meta)
        # refused here, at make time, before any board exists (the Ticker checks again against the board)
        check_hard_limits(spec, watchdog_timeout_s=watchdog_timeout_s, accept=accept_spec_limits,
                          real_board=not self.virtual)
        if log_path is not None:
            from ballbeam.models.runlog import check_log_path
            check_log_path(log_path, overwrite=overwrite_log)
        self.ticker = None
        self.rates = RateFilter(self.dt_s)
        self._rs = None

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
        from ballbeam.hardware.board import open_board
        from ballbeam.hardware.tick import Ticker

        if self.ticker is None:
            kw = {}
            if self.virtual:
                import ballbeam.twin.virtual  # noqa: F401 - registers the "virtual" backend
                from ballbeam.models.chain import Chain
                kw = {"seed": int(seed), "x0_m": float(x0_m),
                      "chain": Chain(friction=friction, inductance=inductance, noise=noise)}
            board = open_board(self.kind, self.spec, dt_s=self.dt_s, card_id=self.card_id, **kw)
            ticker = Ticker(board, self.spec, self.dt_s, self.tick_options)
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
        watchdog), and the rate filters restart."""
        self.ticker.start(zero_encoder=zero_encoder)
        self._rs = None

    def observe(self) -> tuple[float, float, float, float]:
        """One period: (x, x_dot, theta, theta_dot), the rates the controllers' filtered differences
        (a tripped or non-finite sample keeps the last rates)."""
        s = self.ticker.tick()
        x, th = s.x_m, s.theta_rad
        if math.isfinite(x) and math.isfinite(th):
            self._rs = self.rates.start(x, th) if self._rs is None else self.rates.step(self._rs, x, th)
        vx, vth = (0.0, 0.0) if self._rs is None else self._rs[:2]
        return x, vx, th, vth

    def send(self, motor_V: float, reference_m: float = math.nan) -> float:
        """The motor volts through the safety layer to the board; returns the board volts written."""
        return self.ticker.send(motor_V, reference_m)

    def motor_V(self, board_V: float) -> float:
        return self.ticker.motor_V(board_V) if self.ticker is not None else 0.0

    def request_stop(self, reason: str) -> None:
        if self.ticker is not None:
            self.ticker.request_stop(reason)

    @property
    def tripped(self) -> str | None:
        return None if self.ticker is None else self.ticker.tripped

    def stop(self) -> None:
        if self.ticker is not None:
            self.ticker.stop()

    def pause(self) -> list[str]:
        """0 V with the watchdog and clock off, for a wait of any length (:meth:`start` re-arms)."""
        return [] if self.ticker is None else self.ticker.pause()

    def close(self, stop_reason: str | None = None) -> list[str]:
        """0 V and close the board, whatever fails; the errors met."""
        t, self.ticker = self.ticker, None
        return [] if t is None else t.close(stop_reason)

    def truth(self) -> tuple[float, float] | None:
        """The plant's true (x, theta) on a virtual board, else None."""
        p = getattr(self.board, "plant", None)
        return None if p is None else p.observe()


def levelling_gain_V_per_rad(spec) -> float:
    """The gain that holds the beam level between rig episodes: the PID cascade's inner
    beam-angle P loop (``control.runtime.design_cascade``, its slow pole at 10 rad/s); on a lever-arm
    spec the same pole on the servo row of its model (``control.lever_arm.physical_model``)."""
    from ballbeam.control.runtime import angle_loop_gain, design_cascade
    if spec.layout == "lever_arm":
        from ballbeam.control.lever_arm import physical_model
        lm = physical_model(spec)
        return float(angle_loop_gain(lm.A[3, 3], lm.B[3, 0], LEVEL_POLE_RAD_S))
    return float(design_cascade(spec, inner_pole_rad_s=LEVEL_POLE_RAD_S).kp_inner)


def levelling_offset_V(spec) -> float:
    """The motor voltage that holds the level beam with nothing moving: 0 on the thesis' balanced beam,
    gravity's torque through the lever on a lever-arm rig (``control.lever_arm.hold_voltage_V``)."""
    if spec.layout == "lever_arm":
        from ballbeam.control.lever_arm import hold_voltage_V
        return float(hold_voltage_V(spec))
    return 0.0


#: the levelling loop's slow pole (rad/s): the cascade's inner loop's default
LEVEL_POLE_RAD_S = 10.0
