"""The safety layer: the one place every motor command passes through.

:class:`SafetyLayer` stands between the controller and the board. Its :meth:`~SafetyLayer.send`
is the only call in the bridge that writes the motor output, and it returns what was really
written (the LeRobot ``send_action`` convention), so the log records the applied voltage,
not the requested one. What it enforces:

- the board output never leaves +-``board_command_limit_V`` (App. F.4.2: 4.8 V, i.e. 24 V at
  the motor through the UPM-2405's gain of 5), whatever it is asked for;
- a NaN or infinite command writes 0 V and stops the run (``nonfinite_command``);
- a non-finite reading, the beam beyond +-``limits.beam_angle_rad`` (Table 3.1: +-30 deg),
  the ball at or beyond +-``limits.ball_travel_m`` (Table 3.1: 0.35 m) or an encoder step
  larger than the beam can turn in one period stop the run (0 V from then on);
- the command limit and low-pass of App. F.4.2 are the twin's own chain step: the layer holds the rig's
  half of the signal chain, :attr:`~SafetyLayer.steps` (:func:`~ballbeam.models.chain.chain_steps` on
  floats, built once), whose ``condition`` conditions every command and whose ``calibrate`` the period
  (:mod:`~ballbeam.hardware.period`) calibrates every reading with; so a new element of the chain reaches
  the rig as it reaches the twin. A command is conditioned in the model's sign, as the twin's chain
  conditions it, and :meth:`~SafetyLayer.send` writes ``polarity`` times it (the wiring's sign,
  ``motor_friction.polarity``; the condition commutes with it exactly, a symmetric clip and a linear filter);
- a soft start: the command is scaled by a ramp from 0 to 1 over ``ramp_s`` (after a levelling hold,
  :meth:`~SafetyLayer.restart_ramp`, a blend from the hold's output to the command);
- the ball limit is off (:attr:`~SafetyLayer.ball_limit` False) only while the ball is not on the beam
  yet (the sign check, a levelling before the ball is placed: :mod:`~ballbeam.hardware.levelling`);
  every other check stays on;
- dry run: sensors are read and checked, the controller runs, and 0 V is written.

Once tripped, the layer writes 0 V until it is reset; the reason is in :attr:`reason`.
Flag bits of each sample (the log's ``flags`` column) are the ``FLAG_*`` constants.
"""

from __future__ import annotations

import math

from ballbeam.models.chain import SCALAR, Chain, ChainConstants, ChainState, chain_steps

from .calibration import encoder_step_limit_counts

__all__ = ["SafetyLayer", "STOP_REASONS", "FLAG_RAMP", "FLAG_CLIPPED", "FLAG_DRY_RUN", "FLAG_OVERRUN",
           "FLAG_STOPPED", "FLAG_NAMES"]

FLAG_RAMP = 1       #: the soft-start ramp scaled the command
FLAG_CLIPPED = 2    #: the command was beyond the board limit and was clipped
FLAG_DRY_RUN = 4    #: dry run: 0 V written whatever the controller asked
FLAG_OVERRUN = 8    #: this period overran (computation past the next tick, or a tick missed)
FLAG_STOPPED = 16   #: the run stopped at this sample (0 V written)
FLAG_NAMES = {FLAG_RAMP: "ramp", FLAG_CLIPPED: "clipped", FLAG_DRY_RUN: "dry_run", FLAG_OVERRUN: "overrun",
              FLAG_STOPPED: "stopped"}

#: Why a run ends (``LoopResult.stop_reason``).
STOP_REASONS = {
    "completed": "ran for the whole duration",
    "nonfinite_command": "the controller returned NaN or inf",
    "nonfinite_measurement": "a reading was NaN or inf",
    "beam_limit": "the beam passed its angle limit",
    "ball_limit": "the ball reached the end of its travel",
    "encoder_jump": "the encoder count jumped further than the beam can turn in one period",
    "controller_error": "the controller raised an exception",
    "board_error": "the board failed to read or write",
    "deadline_missed": "a period ran past its deadline",
    "watchdog_expired": "the board's watchdog expired",
    "interrupted": "Ctrl-C (SIGINT)",
    "terminated": "SIGTERM",
    "hangup": "SIGHUP: the terminal or SSH connection closed",
    "quit": "SIGQUIT",
    "break": "Ctrl-Break (Windows)",
    "board_hung": "a board call did not return (the process was ended; the watchdog zeroes the output)",
    "log_error": "the run log could not be written (disk full, ...)",
    "error": "an unexpected exception in the loop",
    "not_started": "the board failed before the first sample",
    "not_level": "the levelling before the run did not bring the beam level in its time",
    "not_placed": "the person did not confirm that the ball is placed (standard input closed)",
}


class SafetyLayer:
    """Limits, checks and the command filter between the controller and the board.

    Parameters
    ----------
    spec : RigSpec
    dt_s : float
        Control period (s).
    ramp_s : float
        Soft-start time (s): the command is scaled by ``min(1, t / ramp_s)``; 0 switches it off.
    dry_run : bool
        Write 0 V always.
    low_pass : bool
        The App. F.4.2 command low-pass (corner ``electronics.command_filter_cutoff_Hz``).
    theta_limit_rad, x_limit_m : float, optional
        Stop limits; default the spec's (Table 3.1).
    max_encoder_step_counts : int, optional
        Largest credible encoder change per period; default from the motor's top speed
        (:func:`~ballbeam.hardware.calibration.encoder_step_limit_counts`).
    polarity : int
        The wiring's sign between the command path and the board (``motor_friction.polarity``, as the
        loop and the ticker pass it): :meth:`send` writes ``polarity`` times the conditioned command, and
        :meth:`restart_ramp` takes the board output as written. 1 (the default): what goes in goes out.
    """

    def __init__(self, spec, dt_s: float, *, ramp_s: float = 1.0, dry_run: bool = False, low_pass: bool = True,
                 theta_limit_rad: float | None = None, x_limit_m: float | None = None,
                 max_encoder_step_counts: int | None = None, polarity: int = 1):
        if not (math.isfinite(ramp_s) and ramp_s >= 0):
            raise ValueError(f"ramp_s must be a non-negative number, got {ramp_s!r}")
        if polarity not in (-1, 1):
            raise ValueError(f"polarity must be -1 or +1, got {polarity!r}")
        self.polarity = int(polarity)
        self.limit_V = float(spec.electronics.board_command_limit_V)
        self.dt_s = float(dt_s)
        self.ramp_s = float(ramp_s)
        self.dry_run = bool(dry_run)
        # the angle the encoder measures: the beam's, or on the lever-arm layout the servo's
        self.theta_limit_rad = float(spec.measured_angle_limit_rad if theta_limit_rad is None else theta_limit_rad)
        self.x_limit_m = float(spec.limits.ball_travel_m if x_limit_m is None else x_limit_m)
        self.max_step = int(encoder_step_limit_counts(spec, dt_s) if max_encoder_step_counts is None
                            else max_encoder_step_counts)
        #: the chain's numbers at this period (the command limit on, its low-pass as ``low_pass`` says)
        self.constants = ChainConstants.from_spec(spec, dt_s, Chain(command_filter=low_pass))
        #: the chain's state: ``cmd``, the command filter's output (board V, the model's sign)
        self.chain = ChainState()
        #: the rig's half of the signal chain, the twin's steps: ``calibrate`` and ``condition``
        self.steps = chain_steps(SCALAR, self.constants, self.chain)
        self._condition = self.steps.condition
        self._ramp_n = int(round(self.ramp_s / self.dt_s)) if self.ramp_s > 0 else 0
        #: the ball's travel limit is checked (False only while the ball is not on the beam yet)
        self.ball_limit = True
        self.reset()

    def reset(self) -> None:
        """Untrip, restart the ramp and the filter."""
        self.reason: str | None = None
        self.detail = ""
        self.flags = 0
        self.n_sent = 0
        self.last_sent_V = 0.0
        self._ramp_from_V = 0.0
        self._prev_counts: float | None = None
        self.chain.cmd = 0.0

    def restart_ramp(self, from_V: float = 0.0) -> None:
        """Start the soft start again, blending from ``from_V`` board volts as written (the output a
        levelling hold left on) to the requested command over ``ramp_s``; the filter keeps its state, so
        the output goes on from where it is."""
        self.n_sent = 0
        self._ramp_from_V = self.polarity * float(from_V) if math.isfinite(from_V) else 0.0

    @property
    def tripped(self) -> bool:
        return self.reason is not None

    def trip(self, reason: str, detail: str = "") -> None:
        """Stop: from now on only 0 V goes out. The first reason is kept."""
        if self.reason is None:
            self.reason = reason
            self.detail = detail
            self.chain.cmd = 0.0

    # --- measurements ------------------------------------------------------------------
    def check(self, counts: float, ai_V: float, x_m: float, theta_rad: float) -> bool:
        """Check one sample's readings; trips and returns False on the first fault."""
        fin = math.isfinite
        if not (fin(counts) and fin(ai_V) and fin(x_m) and fin(theta_rad)):
            self.trip("nonfinite_measurement", f"counts={counts!r}, ai_V={ai_V!r}")
            return False
        prev = self._prev_counts
        self._prev_counts = counts
        if prev is not None and abs(counts - prev) > self.max_step:
            self.trip("encoder_jump", f"{prev} -> {counts} counts in one period (at most {self.max_step})")
            return False
        if abs(theta_rad) > self.theta_limit_rad:
            self.trip("beam_limit", f"theta = {math.degrees(theta_rad):+.2f} deg, limit "
                                    f"+-{math.degrees(self.theta_limit_rad):.1f} deg")
            return False
        if abs(x_m) >= self.x_limit_m and self.ball_limit:
            self.trip("ball_limit", f"x = {x_m:+.4f} m, limit +-{self.x_limit_m} m")
            return False
        return True

    # --- commands ----------------------------------------------------------------------
    def condition(self, board_V: float) -> float:
        """The board voltage that may go out for a requested one, both in the command path's sign (the
        model's, where :meth:`send` applies the wiring's polarity); advances ramp and filter.

        Always finite and within +-``limit_V``; 0 once tripped or in a dry run. Sets
        :attr:`flags` for this sample.
        """
        flags = FLAG_DRY_RUN if self.dry_run else 0
        if self.reason is not None:
            self.flags = flags | FLAG_STOPPED
            return 0.0
        if not math.isfinite(board_V):
            self.trip("nonfinite_command", f"requested {board_V!r} V")
            self.flags = flags | FLAG_STOPPED
            return 0.0
        lim = self.limit_V
        if board_V > lim or board_V < -lim:
            flags |= FLAG_CLIPPED
        # Beyond the twin's command path (the chain's condition, the last step here, is the twin's own) the
        # rig's has: the clip flagged for the log (the twin's chain clips without a record); the soft start,
        # which scales the command before the condition (a motor is not stepped from rest; the twin's runs
        # start at rest and are compared with simulate's, so its chain has none), or after a BB01's levelling
        # hold blends from the hold's output (the held beam is not dropped at the hand-over); the trip and
        # the dry run, which put 0 V out whatever was asked.
        n = self.n_sent
        self.n_sent = n + 1
        if n < self._ramp_n:
            f = (n + 1) / self._ramp_n
            v0 = self._ramp_from_V
            board_V = board_V * f if v0 == 0.0 else v0 + (min(lim, max(-lim, board_V)) - v0) * f
            flags |= FLAG_RAMP
        v = self._condition(board_V)
        # belt and braces: the filter's output is a convex mix of clipped values, but the
        # limit must hold even if the filter were changed
        if not (-lim <= v <= lim):
            v = 0.0 if v != v else (lim if v > 0 else -lim)
        self.flags = flags
        return 0.0 if self.dry_run else v

    def send(self, board, board_V: float) -> float:
        """Condition ``board_V`` (the command path's sign), write ``polarity`` times it to ``board``;
        returns the voltage really written."""
        v = self.condition(board_V)
        if v and self.polarity < 0:      # (0 V goes out as +0.0)
            v = -v
        written = board.write(v)
        self.last_sent_V = v
        return v if written is None else float(written)

    def stop(self, board) -> float:
        """Write 0 V now (the way out of every run); returns what was written."""
        self.chain.cmd = 0.0
        written = board.write(0.0)
        self.last_sent_V = 0.0
        return 0.0 if written is None else float(written)
