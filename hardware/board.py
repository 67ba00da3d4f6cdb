"""The board interface of the hardware bridge: small enough to fake.

A board is what the real-time loop talks to: it opens, reads the raw signals (encoder
counts and analog-input volts), writes the analog output (volts at the board, before the
amplifier) and closes. The backends (:mod:`~ballbeam.hardware.backends` finds them by name):

- :class:`ballbeam.hardware.quanser.QuanserBoard`: a Quanser HIL card (the rig's Q4, or a
  Q2-USB, Q8-USB, QPIDe, ...) via Quanser's Python API ``quanser.hardware``;
- :class:`ballbeam.twin.virtual.VirtualBoard`: the twin behind the same interface, with
  the board's converters and the amplifier, so the bridge runs end to end without a rig.

Optional capabilities have safe defaults, so a fake need only implement the four calls:
a board whose ``hardware_clock`` is False is paced by the loop's monotonic clock; one
whose ``watchdog_start`` returns False relies on the loop's deadline alone.

Channel numbers are those printed on the terminal board, 1-based (App. F.4.1: encoder 4,
analog input 1, analog output 1); a backend converts them to its API's numbering.

Every failure of a board is a :class:`BoardError` (the CLI prints it as one line and exits
with code 2 when it happens before a run starts).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

__all__ = ["BoardError", "Board"]


class BoardError(Exception):
    """A board cannot be opened, read or written: the message is one line saying why."""


class Board(ABC):
    """One data-acquisition board as the real-time loop sees it.

    Use as a context manager: ``with board:`` opens it, and on every way out writes 0 V to
    its outputs and closes it (:meth:`safe_close`).
    """

    #: a short name for logs and reports
    name: str = "board"
    #: True when :meth:`start_clock` / :meth:`read_clocked` pace the loop by the board's clock
    hardware_clock: bool = False
    #: True for a board wired to a motor: a missed deadline stops the run, a hung call ends the
    #: process, the watchdog clauses of the hard limits apply. A simulated board sets it False.
    real_hardware: bool = True

    # --- the four calls every board has ---------------------------------------------
    @abstractmethod
    def open(self) -> None:
        """Connect to the board; every output is 0 V afterwards."""

    @abstractmethod
    def read(self) -> tuple[int, float]:
        """(encoder counts, analog-input volts) of the rig's channels, read now."""

    @abstractmethod
    def write(self, board_V: float) -> float:
        """Write the motor output (board volts, before the amplifier); returns what was written."""

    @abstractmethod
    def close(self) -> None:
        """Disconnect. Safe to call more than once and on a board that never opened."""

    # --- optional capabilities, with defaults a fake need not override -------------------
    @property
    def is_open(self) -> bool:
        return bool(getattr(self, "_open", False))

    def zero_encoder(self, counts: int = 0) -> None:
        """Set the encoder's count to ``counts`` where the shaft stands now: 0 with the beam
        levelled by hand (Sec. 6.1.2), Quanser's ``THETA_OFF`` in counts with an SRV02 at rest
        (:func:`~ballbeam.hardware.calibration.zero_counts`)."""
        raise BoardError(f"{self.name}: this board cannot zero its encoder")

    def start_clock(self, rate_Hz: float) -> bool:
        """Start sampling on the board's own clock at ``rate_Hz``; False where it has none."""
        return False

    def read_clocked(self) -> tuple[int, float]:
        """Block until the next sample of the board's clock; (counts, volts) of that sample."""
        return self.read()

    def stop_clock(self) -> None:
        """Stop the clocked sampling started by :meth:`start_clock` (no-op where none)."""

    def watchdog_start(self, timeout_s: float) -> bool:
        """Arm the board's watchdog (outputs to 0 V on expiry); False where it has none."""
        return False

    def watchdog_reload(self) -> bool:
        """Reload the watchdog; False when it had already expired."""
        return True

    def watchdog_stop(self) -> None:
        """Disarm the watchdog (no-op where none)."""

    def enable_amplifier(self) -> None:
        """Drive the amplifier's enable lines to their enabling levels (no-op where none). The loop
        calls it after the watchdog is armed, whose expiry disables them again."""

    def disable_amplifier(self) -> None:
        """Drive the amplifier's enable lines to their disabling levels (no-op where none)."""

    def read_all(self) -> dict[str, dict[int, float]]:
        """Every input channel the board has, keyed by terminal-board (1-based) number."""
        counts, volts = self.read()
        return {"encoder_counts": {getattr(self, "encoder_channel", 0): counts},
                "analog_V": {getattr(self, "analog_input_channel", 0): volts}}

    def info(self) -> dict[str, Any]:
        """What the run log's metadata records about this board."""
        return {"name": self.name, "hardware_clock": self.hardware_clock}

    # --- context manager: 0 V and close on every way out ------------------------------
    def __enter__(self) -> "Board":
        if not self.is_open:
            self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        errors = self.safe_close()
        if errors and exc_type is None:
            raise BoardError(f"{self.name}: closing failed: {'; '.join(errors)}")

    def safe_close(self) -> list[str]:
        """Write 0 V and close, whatever fails; returns the errors met (empty if none). A board that
        shuts itself down its own way (a Quanser card: every output to 0 V, the amplifier disabled,
        the watchdog left to expire where a 0 V write failed) does it in :meth:`close`."""
        errors: list[str] = []
        steps = ((lambda: self.write(0.0)), self.close) if self.is_open else (self.close,)
        for step in steps:
            try:
                step()
            except Exception as e:  # noqa: BLE001 - the board must be closed whatever happened
                errors.append(f"{type(e).__name__}: {e}")
        return errors
