"""The Quanser HIL backend: the rig's Q4 (or any HIL card) through ``quanser.hardware``.

Quanser's Python API is not on PyPI: it comes with QUARC (which drives the Q4 and runs on
Windows) or with the Quanser SDK (USB boards such as the Q2-USB, Q8-USB, QPIDe, on Windows
and Linux), as wheels in the installation's ``python`` folder. It is imported only when a
board is opened, so nothing else in ballbeam needs it; when it is missing, opening raises
:class:`~ballbeam.hardware.board.BoardError` saying how to install it (:data:`INSTALL_HINT`).

Bring-up, in the order the code QUARC generates for a Q4 model does it (``hil_open("q4",
"0")``, then ``hil_watchdog_clear`` ignoring ``QERR_HIL_WATCHDOG_CLEAR``,
``hil_set_analog_output_ranges``, ``hil_write_analog``,
``hil_watchdog_set_analog_expiration_state`` for all four outputs,
``hil_watchdog_set_digital_expiration_state``, ``hil_set_encoder_quadrature_mode``,
``hil_set_encoder_counts``; sources in docs/rig.md), through the Python API
(channel numbers there are 0-based; the rig spec's are the terminal board's, 1-based):

1. ``HIL()``, ``open(card_type, card_id)``;
2. ``watchdog_clear()``: after a crash the card refuses outputs until the watchdog is
   cleared; "nothing to clear" is not an error;
3. ``set_analog_output_ranges(channels, n, minimums, maximums)``: +-``board_ao_range_V``
   (10 V) on every output (a card with fixed ranges refuses: noted, not an error);
4. ``write_analog(channels, n, volts)``: 0 V on the motor output;
5. ``set_encoder_quadrature_mode(channels, n, [EncoderQuadratureMode.X4])``: 4X decoding, the
   400000 counts/rev of the calibration (on a Q4 a refusal is an error);
6. ``set_encoder_counts``: the encoder zeroed with the beam level (the loop asks);
7. the watchdog (the loop asks, last before the first sample):
   ``watchdog_set_analog_expiration_state`` with 0 V for *every* analog output,
   ``watchdog_set_digital_expiration_state`` with ``DigitalState.TRISTATE`` for every digital
   output on Q-series cards (Quanser: on the Q8 series the analog outputs go to 0 V on
   expiry only if the digital outputs are configured to go tristate too), then
   ``watchdog_start(timeout_s)``; ``watchdog_reload()`` each period (False once expired);
   failure to arm is a :class:`~ballbeam.hardware.board.BoardError`;
8. a hardware-clocked reader task: ``task_create_reader(samples_in_buffer, ai, n_ai, enc,
   n_enc, None, 0, None, 0)``, ``task_start(task, Clock.HARDWARE_CLOCK_0, rate_Hz,
   HIL.INFINITE)`` (runs until ``task_stop``), ``task_read(task, 1, ai_buf, enc_buf, None,
   None)`` blocking until the board's clock takes the next sample; ``task_stop`` and
   ``task_delete`` at the end; then ``watchdog_stop`` (and ``watchdog_clear`` after an
   expiry so that the final 0 V can be written), 0 V, ``close``.

Every HIL call is made from the thread that opened the card (the loop's): Quanser does not
document a card handle as thread-safe. Every failure of the driver, ``HILError`` or any
other exception, becomes a one-line :class:`~ballbeam.hardware.board.BoardError`.

Nothing here is POSIX-only: QUARC and the Q4 are Windows-only.
"""

from __future__ import annotations

from array import array

from .board import Board, BoardError

__all__ = ["QuanserBoard", "INSTALL_HINT", "import_quanser", "CARD_CHANNELS", "SRV02_CARD_TYPES"]

INSTALL_HINT = (
    "Quanser's Python API (quanser.hardware) is not installed: it ships with QUARC (for the Q4) or the "
    "Quanser SDK, not PyPI; install its wheel into this environment, e.g. on Windows "
    "python -m pip install --upgrade --find-links \"%QUARC_DIR%\\python\" "
    "\"%QUARC_DIR%\\python\\quanser_api-<version>-py2.py3-none-any.whl\" "
    "(Linux SDK: sudo apt-get install python3-quanser-apis); "
    "see https://docs.quanser.com/quarc/documentation/python/installation.html")

#: digital outputs per card type whose watchdog needs their expiry state set too (Q-series:
#: Quanser's watchdog documentation for the Q8 series; Q4 data sheet: 16 digital I/O)
DIGITAL_OUTPUTS = {"q4": 16, "q8": 32, "q8_series": 32}
#: (analog inputs, analog outputs, encoders) per card type, Quanser's data sheets (Q4: 4 of each,
#: Table F.3; the Q2-USB of an SRV02 rig: 2 of each); a spec channel beyond them is refused at open,
#: as the card would refuse it at the first read or write
CARD_CHANNELS = {"q4": (4, 4, 4), "q8": (8, 8, 8), "q8_series": (8, 8, 8), "q8_usb": (8, 8, 8), "q2_usb": (2, 2, 2),
                 "qpid": (8, 8, 8), "qpid_e": (8, 8, 8)}
#: analog outputs per card type (every one gets a watchdog expiry state)
ANALOG_OUTPUTS = {card: n[1] for card, n in CARD_CHANNELS.items()}
#: the cards Quanser sells with an SRV02 rig such as the BB01 (``--spec bb01 --board q2_usb``): the
#: Quanser SDK's USB and PCIe cards (QUARC or the SDK, Windows and Linux)
SRV02_CARD_TYPES = ("q2_usb", "q8_usb", "qpid_e")


def import_quanser():
    """``quanser.hardware``, imported now; BoardError with :data:`INSTALL_HINT` when missing."""
    try:
        import quanser.hardware as qh  # noqa: PLC0415 - lazy on purpose
    except ImportError:
        raise BoardError(INSTALL_HINT) from None
    return qh


class QuanserBoard(Board):
    """A Quanser HIL card wired as in App. F.4.1.

    Parameters
    ----------
    spec : RigSpec
        Channel numbers (1-based, terminal board) come from ``spec.electronics``.
    card_type : str
        HIL card type: ``"q4"`` (the rig), ``"q8_usb"``, ``"qpid_e"``, ...
    card_id : str
        Which card of that type ("0": the first).
    samples_in_buffer : int, optional
        Task buffer size (samples); default one second of samples. If the loop falls this
        far behind the board, ``task_read`` fails and the run stops.
    use_hardware_clock : bool
        Pace the loop by ``Clock.HARDWARE_CLOCK_0`` (if the card refuses, the loop falls back
        to the monotonic clock and says so in the log's metadata).
    n_channels : int, optional
        Analog inputs and encoders ``rig check`` reads; default the card's (:data:`CARD_CHANNELS`),
        4 for a card type not listed there.
    """

    hardware_clock = True

    def __init__(self, spec, card_type: str = "q4", card_id: str = "0", *, samples_in_buffer: int | None = None,
                 use_hardware_clock: bool = True, n_channels: int | None = None):
        e = spec.electronics
        self.card_type = str(card_type)
        self.card_id = str(card_id)
        self.name = f"quanser:{self.card_type}:{self.card_id}"
        n_ai, n_ao, n_enc = CARD_CHANNELS.get(self.card_type, (None, None, None))
        for what, field, ch, n in (("analog input", "position_input_channel", e.position_input_channel, n_ai),
                                   ("analog output", "motor_output_channel", e.motor_output_channel, n_ao),
                                   ("encoder", "encoder_channel", e.encoder_channel, n_enc)):
            if n is not None and ch > n:
                raise BoardError(f"a {self.card_type} card has {what}s 1 to {n}; the spec's electronics.{field} is {ch} "
                                 f"({spec.source})")
        if n_channels is not None:
            n_ai = n_enc = int(n_channels)
        self.n_ai, self.n_enc = int(n_ai or 4), int(n_enc or 4)
        self.encoder_channel = e.encoder_channel
        self.analog_input_channel = e.position_input_channel
        self.analog_output_channel = e.motor_output_channel
        self.samples_in_buffer = samples_in_buffer
        self.use_hardware_clock = bool(use_hardware_clock)
        self.hardware_clock = self.use_hardware_clock
        # the API's numbering is 0-based
        self._enc = array("I", [self.encoder_channel - 1])
        self._ai = array("I", [self.analog_input_channel - 1])
        self._ao = array("I", [self.analog_output_channel - 1])
        self._ai_buf = array("d", [0.0])
        self._enc_buf = array("i", [0])
        self._ao_buf = array("d", [0.0])
        self.ao_range_V = float(e.board_ao_range_V)
        self._hil = None
        self._task = None
        self._watchdog = False
        self._open = False
        self.ao_ranges_set = False
        self.quadrature_x4 = False
        self.notes: list[str] = []

    # --- helpers -----------------------------------------------------------------------
    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except BoardError:
            raise
        except Exception as exc:  # noqa: BLE001 - HILError or anything else the driver raises
            raise self._err(what, exc) from None

    def _err(self, what: str, exc: Exception) -> BoardError:
        if hasattr(exc, "get_error_message"):
            try:
                msg = exc.get_error_message()
            except Exception:  # noqa: BLE001
                msg = repr(exc)
        else:
            msg = f"{type(exc).__name__}: {exc}"
        msg = " ".join(str(msg).split())   # one line
        return BoardError(f"{self.card_type} board {self.card_id}: {what}: {msg}")

    # --- Board -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the card and bring it up as QUARC does on a Q4 (module docstring, steps 1-5)."""
        self._qh = import_quanser()
        try:
            hil = self._qh.HIL()
            hil.open(self.card_type, self.card_id)
        except Exception as exc:  # noqa: BLE001
            raise self._err("cannot open", exc) from None
        self._hil = hil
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
        hil, qh = self._hil, self._qh
        try:
            hil.watchdog_clear()   # "nothing to clear" (QERR_HIL_WATCHDOG_CLEAR) is expected
        except Exception as exc:  # noqa: BLE001
            self.notes.append(f"watchdog_clear: {getattr(exc, 'get_error_message', lambda: exc)()}")
        n_ao = ANALOG_OUTPUTS.get(self.card_type, self.analog_output_channel)
        self._ao_all = array("I", range(n_ao))
        r = float(self.ao_range_V)
        try:
            hil.set_analog_output_ranges(self._ao_all, n_ao, array("d", [-r] * n_ao), array("d", [r] * n_ao))
            self.ao_ranges_set = True
        except Exception as exc:  # noqa: BLE001 - cards with fixed ranges refuse
            self.notes.append(f"set_analog_output_ranges refused ({getattr(exc, 'get_error_message', lambda: exc)()})")
        self.write(0.0)
        mode = getattr(getattr(qh, "EncoderQuadratureMode", None), "X4", 4)
        try:
            hil.set_encoder_quadrature_mode(self._enc, 1, array("i", [int(mode)]))
            self.quadrature_x4 = True
        except Exception as exc:  # noqa: BLE001
            if self.card_type == "q4":
                raise self._err("set_encoder_quadrature_mode (4X, needed by the 400000 counts/rev calibration)",
                                exc) from None
            self.notes.append(f"set_encoder_quadrature_mode refused ({getattr(exc, 'get_error_message', lambda: exc)()})")

    def read(self) -> tuple[int, float]:
        hil = self._hil
        self._call("read_analog", hil.read_analog, self._ai, 1, self._ai_buf)
        self._call("read_encoder", hil.read_encoder, self._enc, 1, self._enc_buf)
        return int(self._enc_buf[0]), float(self._ai_buf[0])

    def write(self, board_V: float) -> float:
        if self._hil is None:
            raise BoardError(f"{self.card_type} board {self.card_id}: not open")
        self._ao_buf[0] = float(board_V)
        self._call("write_analog", self._hil.write_analog, self._ao, 1, self._ao_buf)
        return self._ao_buf[0]

    def close(self) -> None:
        """Stop the task and the watchdog, write 0 V, close; each step tried whatever failed."""
        hil = self._hil
        if hil is None:
            self._open = False
            return
        errors = []
        for step in (self.stop_clock, self.watchdog_stop, lambda: self.write(0.0)):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - close whatever happened
                errors.append(str(exc))
        try:
            hil.close()
        except Exception as exc:  # noqa: BLE001
            errors.append(str(self._err("close", exc)))
        self._hil = None
        self._open = False
        if errors:
            self.notes.append("close: " + "; ".join(errors))
            raise BoardError("; ".join(errors))

    # --- optional capabilities ----------------------------------------------------------
    def zero_encoder(self) -> None:
        self._call("set_encoder_counts", self._hil.set_encoder_counts, self._enc, 1, array("i", [0]))

    def start_clock(self, rate_Hz: float) -> bool:
        """Start a reader task on HARDWARE_CLOCK_0; False (and a note) if the card refuses."""
        if not self.use_hardware_clock:
            return False
        hil, qh = self._hil, self._qh
        n_buf = int(self.samples_in_buffer or max(2, round(rate_Hz)))
        try:
            task = hil.task_create_reader(n_buf, self._ai, 1, self._enc, 1, None, 0, None, 0)
        except Exception as exc:  # noqa: BLE001
            self.notes.append(f"no hardware-clocked task ({exc.get_error_message() if hasattr(exc, 'get_error_message') else exc})")
            self.hardware_clock = False
            return False
        try:
            hil.task_start(task, qh.Clock.HARDWARE_CLOCK_0, float(rate_Hz), qh.HIL.INFINITE)
        except Exception as exc:  # noqa: BLE001
            try:
                hil.task_delete(task)
            except Exception:  # noqa: BLE001
                pass
            self.notes.append(f"HARDWARE_CLOCK_0 refused ({exc.get_error_message() if hasattr(exc, 'get_error_message') else exc})")
            self.hardware_clock = False
            return False
        self._task = task
        self.hardware_clock = True
        return True

    def read_clocked(self) -> tuple[int, float]:
        """The next sample of the hardware clock (blocks until the board takes it)."""
        if self._task is None:
            return self.read()
        n = self._call("task_read", self._hil.task_read, self._task, 1, self._ai_buf, self._enc_buf, None, None)
        if n is not None and n < 1:
            raise BoardError(f"{self.card_type} board {self.card_id}: task_read returned no sample (task stopped)")
        return int(self._enc_buf[0]), float(self._ai_buf[0])

    def stop_clock(self) -> None:
        task, self._task = self._task, None
        if task is None:
            return
        try:
            self._call("task_stop", self._hil.task_stop, task)
        finally:
            self._call("task_delete", self._hil.task_delete, task)

    def watchdog_start(self, timeout_s: float) -> bool:
        """Arm the watchdog: 0 V on every analog output (and tristate digital outputs on Q-series
        cards) on expiry; BoardError when the card refuses (a run that cannot be stopped by
        the board itself does not start)."""
        hil, qh = self._hil, self._qh
        n_ao = len(self._ao_all)
        self._call("watchdog_set_analog_expiration_state", hil.watchdog_set_analog_expiration_state,
                   self._ao_all, n_ao, array("d", [0.0] * n_ao))
        n_do = DIGITAL_OUTPUTS.get(self.card_type, 0)
        if n_do:
            tri = int(getattr(getattr(qh, "DigitalState", None), "TRISTATE", 2))
            self._call("watchdog_set_digital_expiration_state", hil.watchdog_set_digital_expiration_state,
                       array("I", range(n_do)), n_do, array("i", [tri] * n_do))
        self._call("watchdog_start", hil.watchdog_start, float(timeout_s))
        self._watchdog = True
        self.watchdog_timeout_s = float(timeout_s)
        return True

    def watchdog_reload(self) -> bool:
        if not self._watchdog:
            return True
        return bool(self._call("watchdog_reload", self._hil.watchdog_reload))

    def watchdog_stop(self) -> None:
        if not self._watchdog:
            return
        self._watchdog = False
        hil = self._hil
        expired = False
        try:
            expired = bool(hil.watchdog_is_expired())
        except Exception:  # noqa: BLE001
            pass
        self._call("watchdog_stop", hil.watchdog_stop)
        if expired:  # an expired watchdog locks the outputs: clear it so 0 V can be written
            self._call("watchdog_clear", hil.watchdog_clear)

    def read_all(self) -> dict[str, dict[int, float]]:
        """Every analog input and encoder of the card (1-based keys, as on the terminal board)."""
        n_ai, n_enc = self.n_ai, self.n_enc
        ai = array("d", [0.0] * n_ai)
        enc = array("i", [0] * n_enc)
        self._call("read_analog", self._hil.read_analog, array("I", range(n_ai)), n_ai, ai)
        self._call("read_encoder", self._hil.read_encoder, array("I", range(n_enc)), n_enc, enc)
        return {"encoder_counts": {i + 1: int(enc[i]) for i in range(n_enc)},
                "analog_V": {i + 1: float(ai[i]) for i in range(n_ai)}}

    def info(self) -> dict:
        return {"name": self.name, "card_type": self.card_type, "card_id": self.card_id,
                "hardware_clock": self.hardware_clock and self._task is not None, "watchdog": self._watchdog,
                "analog_output_range_V": self.ao_range_V if self.ao_ranges_set else None,
                "encoder_quadrature": "4X" if self.quadrature_x4 else "unset",
                "encoder_channel": self.encoder_channel, "analog_input_channel": self.analog_input_channel,
                "analog_output_channel": self.analog_output_channel, "notes": list(self.notes)}
