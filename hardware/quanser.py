"""The Quanser HIL backend: the rig's Q4, or an SRV02 rig's Q2-USB, Q8-USB or QPIDe, through ``quanser.hardware``.

Quanser's Python API is not on PyPI: it comes with QUARC (which drives the Q4 and runs on
Windows) or with the Quanser SDK (USB boards such as the Q2-USB, Q8-USB, QPIDe, on Windows
and Linux), as wheels in the installation's ``python`` folder. It is imported only when a
board is opened, so nothing else in ballbeam needs it; when it is missing, opening raises
:class:`~ballbeam.hardware.board.BoardError` saying how to install it (:data:`INSTALL_HINT`).

Bring-up and shutdown follow the code QUARC generates for a model's *HIL Initialize* block,
which is the same for every card (docs/rig.md has the per-card sources): ``hil_open``,
``hil_watchdog_clear`` (an error other than ``-QERR_HIL_WATCHDOG_CLEAR``, "not supported by
this card", is fatal), the output ranges, 0 V on *every* analog output, the expiry states,
the digital directions and initial levels, 4X quadrature (a refusal is fatal, as it is there),
the encoder's initial count; at the end the task stopped, every output to its final state,
``hil_close``, and no ``watchdog_clear``. Through the Python API (0-based channels; the spec's
are the terminal board's, 1-based):

1. ``HIL()``, ``open(card_type, card_id)``;
2. ``watchdog_clear()``: after a crash the card refuses outputs until the watchdog is cleared;
   ``HILError`` -599 (the card has no such call) is noted, any other is a BoardError;
3. ``set_analog_output_ranges`` of +-``board_ao_range_V`` on every output (a card with fixed
   ranges refuses: noted);
4. ``write_analog`` of 0 V on every analog output;
5. the amplifier's enable lines (``electronics.amplifier_enable_lines``), if any:
   ``set_digital_directions`` as outputs and ``write_digital`` of their *disabling* levels;
6. ``set_encoder_quadrature_mode(enc, 1, [X4])``: the calibration's counts per revolution assume
   4X decoding; a card that refuses would read a quarter of them and never trip the angle limit,
   so the refusal is a BoardError on every card;
7. ``set_encoder_counts`` when the loop zeroes the encoder (the spec's zero angle in counts);
8. when the loop arms the watchdog, last before the first sample: ``watchdog_set_analog_expiration_state``
   0 V for every analog output; ``watchdog_set_digital_expiration_state``: on a Q-series card
   (Q4, Q8, Q8-USB) ``TRISTATE`` for every digital output (Quanser: on the Q8 series the analog
   outputs go to 0 V on expiry only if the digital outputs go tristate too), on the others the
   enable lines' disabling levels; ``watchdog_start(timeout)``; then the enable lines to their
   enabling levels (:meth:`QuanserBoard.enable_amplifier`), so that an expiry disables the
   amplifier again; ``watchdog_reload()`` each period (False once expired);
9. a hardware-clocked reader task (``task_create_reader``, ``task_start`` on ``HARDWARE_CLOCK_0``
   with ``HIL.INFINITE`` samples, ``task_read`` of one sample blocking until the board takes it).

Shutdown (:meth:`QuanserBoard.close`): ``task_stop``, ``task_delete``; the enable lines to their
disabling levels; 0 V on every analog output; then ``watchdog_stop`` only if those writes
succeeded: if one failed, the watchdog stays armed and is left to expire (the card then puts
every output to its 0 V expiry state), which close waits for and says so; an expired watchdog
is not cleared (hil.py: ``watchdog_clear`` "restores the hardware to its state prior to the
watchdog timer expiring"), the next ``open`` clears it; ``close``.

Every HIL call is made from the thread that opened the card: Quanser does not document a card
handle as thread-safe, and a call from another thread is refused here. Every failure of the
driver, ``HILError`` or any other exception, becomes a one-line BoardError. Nothing here is
POSIX-only: QUARC and the Q4 are Windows-only.
"""

from __future__ import annotations

import threading
import time
from array import array
from dataclasses import dataclass

from .board import Board, BoardError

__all__ = ["QuanserBoard", "open_quanser_board", "INSTALL_HINT", "import_quanser", "CARDS", "Card",
           "QUANSER_CARD_TYPES", "SRV02_CARD_TYPES", "CARD_CHANNELS", "HIL_WATCHDOG_CLEAR_NOT_SUPPORTED"]

INSTALL_HINT = (
    "Quanser's Python API (quanser.hardware) is not installed: it ships with QUARC (for the Q4) or the "
    "Quanser SDK, not PyPI; install its wheel into this environment, e.g. on Windows "
    "python -m pip install --upgrade --find-links \"%QUARC_DIR%\\python\" "
    "\"%QUARC_DIR%\\python\\quanser_api-<version>-py2.py3-none-any.whl\" "
    "(Linux SDK: sudo apt-get install python3-quanser-apis); "
    "see https://docs.quanser.com/quarc/documentation/python/installation.html")

#: ``HILError.error_code`` of a card that has no ``watchdog_clear`` (quanser.common.ErrorCode.HIL_WATCHDOG_CLEAR
#: = 599, negated as ``HIL`` raises it): the one error QUARC's generated start-up code lets pass
HIL_WATCHDOG_CLEAR_NOT_SUPPORTED = -599


@dataclass(frozen=True)
class Card:
    """What a card type has (channels counted from 1 on its terminal board)."""

    analog_inputs: int
    analog_outputs: int
    encoders: int
    digital_outputs: int
    #: Quanser's Q8-series rule: analog outputs go to 0 V on expiry only if every digital output goes tristate
    q_series: bool
    source: str


#: card types the bridge knows (a type not listed here is passed to ``HIL.open`` with 4 channels assumed)
CARDS = {
    "q4": Card(4, 4, 4, 16, True, "Q4 data sheet (thesis Table F.3: 4 of each; 16 digital I/O)"),
    "q8": Card(8, 8, 8, 32, True, "Q8 data sheet"),
    "q8_series": Card(8, 8, 8, 32, True, "Q8 data sheet"),
    "q8_usb": Card(8, 8, 8, 8, True, "QUARC-generated Q8-USB model code (8 analog outputs, 8 encoders); "
                                     "hil.py's watchdog example on a q8_usb (analog 0 V, digital tristate)"),
    "q2_usb": Card(2, 2, 2, 8, False, "QUARC-generated Q2-USB model code (2 analog inputs and outputs, 2 encoders, "
                                      "digital outputs 0-7)"),
    "qpid": Card(8, 8, 8, 56, False, "QPIDe data sheet"),
    "qpid_e": Card(8, 8, 8, 56, False, "QUARC-generated QPIDe model code (8 analog outputs, 8 encoders); "
                                       "QPIDe data sheet (56 digital I/O)"),
}
#: Quanser HIL card types known to work through the same API (any other HIL card type string is passed
#: through to ``HIL.open``)
QUANSER_CARD_TYPES = ("q4", "q8", "q8_usb", "q2_usb", "qpid", "qpid_e", "q8_series")
#: (analog inputs, analog outputs, encoders) per card type
CARD_CHANNELS = {k: (c.analog_inputs, c.analog_outputs, c.encoders) for k, c in CARDS.items()}
#: the cards Quanser sells with an SRV02 rig such as the BB01 (``--spec bb01 --board q2_usb``)
SRV02_CARD_TYPES = ("q2_usb", "q8_usb", "qpid_e")


def import_quanser():
    """``quanser.hardware``, imported now; BoardError with :data:`INSTALL_HINT` when missing."""
    try:
        import quanser.hardware as qh  # noqa: PLC0415 - lazy on purpose
    except ImportError:
        raise BoardError(INSTALL_HINT) from None
    return qh


def _lines(mask: int) -> list[int]:
    """0-based line numbers of a mask of 1-based terminal lines (bit k: line k + 1, i.e. API line k)."""
    return [k for k in range(32) if mask >> k & 1]


def _message(exc: Exception) -> str:
    if hasattr(exc, "get_error_message"):
        try:
            msg = exc.get_error_message()
        except Exception:  # noqa: BLE001
            msg = repr(exc)
    else:
        msg = f"{type(exc).__name__}: {exc}"
    return " ".join(str(msg).split())   # one line


class QuanserBoard(Board):
    """A Quanser HIL card wired as the spec says.

    Parameters
    ----------
    spec : RigSpec
        Channel numbers (1-based, terminal board) and the amplifier's enable lines come from
        ``spec.electronics``.
    card_type : str
        HIL card type: ``"q4"`` (the thesis' rig), ``"q2_usb"``, ``"q8_usb"``, ``"qpid_e"``, ...
    card_id : str
        Which card of that type ("0": the first).
    samples_in_buffer : int, optional
        Task buffer size (samples); default one second of samples. If the loop falls this
        far behind the board, ``task_read`` fails and the run stops.
    use_hardware_clock : bool
        Pace the loop by ``Clock.HARDWARE_CLOCK_0`` (if the card refuses, the loop falls back
        to the monotonic clock and says so in the log's metadata).
    n_channels : int, optional
        Analog inputs and encoders ``rig check`` reads; default the card's (:data:`CARDS`),
        4 for a card type not listed there.
    """

    hardware_clock = True

    def __init__(self, spec, card_type: str = "q4", card_id: str = "0", *, samples_in_buffer: int | None = None,
                 use_hardware_clock: bool = True, n_channels: int | None = None):
        e = spec.electronics
        self.card_type = str(card_type)
        self.card_id = str(card_id)
        self.name = f"quanser:{self.card_type}:{self.card_id}"
        card = CARDS.get(self.card_type)
        self.card = card
        for what, field, ch, n in (("analog input", "position_input_channel", e.position_input_channel,
                                    card and card.analog_inputs),
                                   ("analog output", "motor_output_channel", e.motor_output_channel,
                                    card and card.analog_outputs),
                                   ("encoder", "encoder_channel", e.encoder_channel, card and card.encoders)):
            if n is not None and ch > n:
                raise BoardError(f"a {self.card_type} card has {what}s 1 to {n}; the spec's electronics.{field} is {ch} "
                                 f"({spec.source})")
        self.enable_lines = _lines(int(e.amplifier_enable_lines))
        self.enable_levels = [bool(int(e.amplifier_enable_levels) >> k & 1) for k in self.enable_lines]
        if card is not None and self.enable_lines and max(self.enable_lines) >= card.digital_outputs:
            raise BoardError(f"a {self.card_type} card has digital outputs 1 to {card.digital_outputs}; the spec's "
                             f"electronics.amplifier_enable_lines names line {max(self.enable_lines) + 1} ({spec.source})")
        n_ai = card.analog_inputs if card else 4
        n_enc = card.encoders if card else 4
        if n_channels is not None:
            n_ai = n_enc = int(n_channels)
        self.n_ai, self.n_enc = int(n_ai), int(n_enc)
        self.n_ao = card.analog_outputs if card else max(4, e.motor_output_channel)
        self.n_do = card.digital_outputs if card else 0
        self.encoder_channel = e.encoder_channel
        self.analog_input_channel = e.position_input_channel
        self.analog_output_channel = e.motor_output_channel
        self.samples_in_buffer = samples_in_buffer
        self.use_hardware_clock = bool(use_hardware_clock)
        self.hardware_clock = self.use_hardware_clock
        # the API's numbering is 0-based; its buffers are typed (hil.py: channels uint32, volts double,
        # counts int32, digital levels int8, states int32)
        self._enc = array("I", [self.encoder_channel - 1])
        self._ai = array("I", [self.analog_input_channel - 1])
        self._ao = array("I", [self.analog_output_channel - 1])
        self._ao_all = array("I", range(self.n_ao))
        self._ai_buf = array("d", [0.0])
        self._enc_buf = array("i", [0])
        self._ao_buf = array("d", [0.0])
        self._do = array("I", self.enable_lines)
        self.ao_range_V = float(e.board_ao_range_V)
        self._hil = None
        self._qh = None
        self._task = None
        self._watchdog = False
        self._open = False
        self._owner: int | None = None
        self.watchdog_timeout_s = 0.0
        self.ao_ranges_set = False
        self.quadrature_x4 = False
        self.amplifier_enabled = False
        self.notes: list[str] = []

    # --- helpers -----------------------------------------------------------------------
    def _err(self, what: str, exc: Exception) -> BoardError:
        return BoardError(f"{self.card_type} board {self.card_id}: {what}: {_message(exc)}")

    def _call(self, what: str, name: str, *args):
        """``HIL.<name>(*args)`` on the owning thread; any failure is one BoardError."""
        hil = self._hil
        if hil is None:
            raise BoardError(f"{self.card_type} board {self.card_id}: {what}: the card is not open")
        if threading.get_ident() != self._owner:
            raise BoardError(f"{self.card_type} board {self.card_id}: {what} called from a thread other than the "
                             f"one that opened the card")
        try:
            return getattr(hil, name)(*args)
        except BoardError:
            raise
        except Exception as exc:  # noqa: BLE001 - HILError or anything else the driver raises
            raise self._err(what, exc) from None

    def _levels(self, enabling: bool) -> array:
        return array("b", [int(lv if enabling else not lv) for lv in self.enable_levels])

    # --- Board -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the card and bring it up (module docstring, steps 1-6)."""
        qh = import_quanser()
        self._qh = qh
        try:
            hil = qh.HIL()
            hil.open(self.card_type, self.card_id)
        except Exception as exc:  # noqa: BLE001
            raise self._err("cannot open", exc) from None
        self._hil = hil
        self._owner = threading.get_ident()
        self._open = True
        try:
            self._bring_up()
        except BaseException:
            try:
                self.close()
            except BoardError:
                pass
            raise

    def _bring_up(self) -> None:
        qh = self._qh
        try:
            self._hil.watchdog_clear()
        except Exception as exc:  # noqa: BLE001 - only "not supported by this card" may pass, as in QUARC's code
            if getattr(exc, "error_code", None) != HIL_WATCHDOG_CLEAR_NOT_SUPPORTED:
                raise self._err("watchdog_clear", exc) from None
            self.notes.append(f"watchdog_clear not supported by this card ({_message(exc)})")
        n = len(self._ao_all)
        r = float(self.ao_range_V)
        try:
            self._hil.set_analog_output_ranges(self._ao_all, n, array("d", [-r] * n), array("d", [r] * n))
            self.ao_ranges_set = True
        except Exception as exc:  # noqa: BLE001 - cards with fixed ranges refuse
            self.notes.append(f"set_analog_output_ranges refused ({_message(exc)})")
        self._zero_all()
        if self.enable_lines:
            k = len(self._do)
            self._call("set_digital_directions (amplifier enable lines)", "set_digital_directions", None, 0,
                       self._do, k)
            self._call("write_digital (amplifier disabled)", "write_digital", self._do, k, self._levels(False))
        mode = int(getattr(getattr(qh, "EncoderQuadratureMode", None), "X4", 4))
        self._call("set_encoder_quadrature_mode (4X, which the spec's counts per revolution assume)",
                   "set_encoder_quadrature_mode", self._enc, 1, array("i", [mode]))
        self.quadrature_x4 = True

    def read(self) -> tuple[int, float]:
        self._call("read_analog", "read_analog", self._ai, 1, self._ai_buf)
        self._call("read_encoder", "read_encoder", self._enc, 1, self._enc_buf)
        return int(self._enc_buf[0]), float(self._ai_buf[0])

    def write(self, board_V: float) -> float:
        self._ao_buf[0] = float(board_V)
        self._call("write_analog", "write_analog", self._ao, 1, self._ao_buf)
        return self._ao_buf[0]

    def expired(self) -> bool:
        """True when the card says its watchdog has expired (False where it cannot say)."""
        try:
            return bool(self._call("watchdog_is_expired", "watchdog_is_expired"))
        except BoardError:
            return False

    def disarm(self) -> list[str]:
        """The amplifier disabled, 0 V on every analog output, then the watchdog stopped, but only if
        those writes succeeded: otherwise it stays armed to expire (module docstring). Returns the errors."""
        errors: list[str] = []
        if self._hil is None:
            return errors
        if self._watchdog and self.expired():
            self._watchdog = False
            self.amplifier_enabled = False
            self.notes.append("the watchdog had expired: every output is at its expiry state (0 V) and the card "
                              "refuses writes until the next open clears it")
            return errors
        for what, fn in (("disable the amplifier", self.disable_amplifier), ("write 0 V", self._zero_all)):
            try:
                fn()
            except BoardError as exc:
                errors.append(f"{what}: {exc}")
        if not self._watchdog:
            return errors
        if errors:
            self._let_expire(errors)
            return errors
        try:
            self._call("watchdog_stop", "watchdog_stop")
            self._watchdog = False
        except BoardError as exc:
            errors.append(str(exc))
        return errors

    def _zero_all(self) -> None:
        n = len(self._ao_all)
        self._call("write_analog (0 V on every output)", "write_analog", self._ao_all, n, array("d", [0.0] * n))

    def _let_expire(self, errors: list[str]) -> None:
        """0 V could not be written: leave the watchdog armed and wait (at most three timeouts) for it to expire."""
        t_end = time.monotonic() + 3.0 * max(self.watchdog_timeout_s, 1e-3)
        while time.monotonic() < t_end:
            if self.expired():
                break
            time.sleep(min(0.01, self.watchdog_timeout_s / 4))
        done = self.expired()
        self._watchdog = False
        msg = (f"0 V could not be written, so the watchdog was left armed to expire "
               f"({self.watchdog_timeout_s * 1e3:g} ms): ")
        msg += ("it expired, every output is at its 0 V expiry state" if done else
                "the card did not report the expiry; check the amplifier's output")
        errors.append(msg)
        self.notes.append(msg)

    def close(self) -> None:
        """Stop the task, disarm (amplifier disabled, 0 V everywhere, watchdog stopped or left to expire),
        close; each step tried whatever failed."""
        if self._hil is None:
            self._open = False
            return
        errors = []
        try:
            self.stop_clock()
        except BoardError as exc:
            errors.append(str(exc))
        errors += self.disarm()
        try:
            self._call("close", "close")
        except BoardError as exc:
            errors.append(str(exc))
        self._hil = None
        self._open = False
        if errors:
            self.notes.append("close: " + "; ".join(errors))
            raise BoardError("; ".join(errors))

    # --- optional capabilities ----------------------------------------------------------
    def zero_encoder(self, counts: int = 0) -> None:
        self._call("set_encoder_counts", "set_encoder_counts", self._enc, 1, array("i", [int(counts)]))

    def start_clock(self, rate_Hz: float) -> bool:
        """Start a reader task on HARDWARE_CLOCK_0; False (and a note) if the card refuses."""
        if not self.use_hardware_clock:
            return False
        qh = self._qh
        n_buf = int(self.samples_in_buffer or max(2, round(rate_Hz)))
        try:
            task = self._call("task_create_reader", "task_create_reader", n_buf, self._ai, 1, self._enc, 1,
                              None, 0, None, 0)
        except BoardError as exc:
            self.notes.append(f"no hardware-clocked task ({exc})")
            self.hardware_clock = False
            return False
        try:
            self._call("task_start", "task_start", task, qh.Clock.HARDWARE_CLOCK_0, float(rate_Hz), qh.HIL.INFINITE)
        except BoardError as exc:
            try:
                self._call("task_delete", "task_delete", task)
            except BoardError:
                pass
            self.notes.append(f"HARDWARE_CLOCK_0 refused ({exc})")
            self.hardware_clock = False
            return False
        self._task = task
        self.hardware_clock = True
        return True

    def read_clocked(self) -> tuple[int, float]:
        """The next sample of the hardware clock (blocks until the board takes it)."""
        if self._task is None:
            return self.read()
        n = self._call("task_read", "task_read", self._task, 1, self._ai_buf, self._enc_buf, None, None)
        if n is not None and n < 1:
            raise BoardError(f"{self.card_type} board {self.card_id}: task_read returned no sample (task stopped)")
        return int(self._enc_buf[0]), float(self._ai_buf[0])

    def stop_clock(self) -> None:
        task, self._task = self._task, None
        if task is None:
            return
        try:
            self._call("task_stop", "task_stop", task)
        finally:
            self._call("task_delete", "task_delete", task)

    def watchdog_start(self, timeout_s: float) -> bool:
        """Arm the watchdog (module docstring, step 8); BoardError when the card refuses (a run that
        cannot be stopped by the board itself does not start)."""
        qh = self._qh
        n_ao = len(self._ao_all)
        self._call("watchdog_set_analog_expiration_state", "watchdog_set_analog_expiration_state",
                   self._ao_all, n_ao, array("d", [0.0] * n_ao))
        ds = getattr(qh, "DigitalState", None)
        if self.card is not None and self.card.q_series:
            tri = int(getattr(ds, "TRISTATE", 2))
            lines, states = array("I", range(self.n_do)), array("i", [tri] * self.n_do)
        else:
            low, high = int(getattr(ds, "LOW", 0)), int(getattr(ds, "HIGH", 1))
            lines, states = self._do, array("i", [high if not lv else low for lv in self.enable_levels])
        if len(lines):
            self._call("watchdog_set_digital_expiration_state", "watchdog_set_digital_expiration_state",
                       lines, len(lines), states)
        self._call("watchdog_start", "watchdog_start", float(timeout_s))
        self._watchdog = True
        self.watchdog_timeout_s = float(timeout_s)
        return True

    def watchdog_reload(self) -> bool:
        if not self._watchdog:
            return True
        return bool(self._call("watchdog_reload", "watchdog_reload"))

    def watchdog_stop(self) -> None:
        """Stop the watchdog now (what :meth:`disarm` does once 0 V is written)."""
        if self._watchdog:
            self._call("watchdog_stop", "watchdog_stop")
            self._watchdog = False

    def enable_amplifier(self) -> None:
        if self.enable_lines:
            self._call("write_digital (amplifier enabled)", "write_digital", self._do, len(self._do),
                       self._levels(True))
            self.amplifier_enabled = True

    def disable_amplifier(self) -> None:
        if self.enable_lines:
            self.amplifier_enabled = False
            self._call("write_digital (amplifier disabled)", "write_digital", self._do, len(self._do),
                       self._levels(False))

    def read_all(self) -> dict[str, dict[int, float]]:
        """Every analog input and encoder of the card (1-based keys, as on the terminal board)."""
        n_ai, n_enc = self.n_ai, self.n_enc
        ai = array("d", [0.0] * n_ai)
        enc = array("i", [0] * n_enc)
        self._call("read_analog", "read_analog", array("I", range(n_ai)), n_ai, ai)
        self._call("read_encoder", "read_encoder", array("I", range(n_enc)), n_enc, enc)
        return {"encoder_counts": {i + 1: int(enc[i]) for i in range(n_enc)},
                "analog_V": {i + 1: float(ai[i]) for i in range(n_ai)}}

    def info(self) -> dict:
        return {"name": self.name, "card_type": self.card_type, "card_id": self.card_id,
                "hardware_clock": self.hardware_clock and self._task is not None, "watchdog": self._watchdog,
                "analog_output_range_V": self.ao_range_V if self.ao_ranges_set else None,
                "encoder_quadrature": "4X" if self.quadrature_x4 else "unset",
                "encoder_channel": self.encoder_channel, "analog_input_channel": self.analog_input_channel,
                "analog_output_channel": self.analog_output_channel,
                "amplifier_enable_lines": [k + 1 for k in self.enable_lines], "notes": list(self.notes)}


def open_quanser_board(spec, dt_s: float, *, card_type: str = "q4", card_id: str = "0",
                       use_hardware_clock: bool = True, samples_in_buffer: int | None = None,
                       n_channels: int | None = None) -> QuanserBoard:
    """The backend factory of :func:`~ballbeam.hardware.backends.open_board` for a card type."""
    return QuanserBoard(spec, card_type=card_type, card_id=card_id, use_hardware_clock=use_hardware_clock,
                        samples_in_buffer=samples_in_buffer, n_channels=n_channels)
