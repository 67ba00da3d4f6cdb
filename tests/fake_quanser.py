"""A fake of Quanser's ``quanser.hardware`` module for the bridge's tests, refusing what a card would.

It mirrors the part of the API the bridge uses, with the signatures of Quanser's ``hil.py``
(``method(channels, num_channels, buffer)``, 0-based channels, buffers filled in place,
``task_read`` returning the number of samples read, ``watchdog_reload`` returning False
once expired), records every call with its arguments (and the thread that made it) in
:attr:`FakeRig.calls`, and lets a test inject faults.

The readings come from a :class:`FakeRig`: ``encoder`` and ``analog_in`` (0-based channel ->
value), changed per sample by ``script(rig, sample_index)``; faults in ``fail`` (method name
-> a set of call indices, counted per method from 0, or ``"always"``) raise ``HILError``;
``raise_on`` (method name -> (call index, exception)) raises any exception there (e.g.
``KeyboardInterrupt``); ``stall`` (sample index -> seconds) makes ``task_read`` block that
long (3600: a read that never returns in a test's lifetime), and creates the file ``stall_mark``
(a path, when set) as it starts to block, so that a test knows the read is hung. ``motor`` (an output and counts per
volt per sample, signed: the rig's wiring) turns that output's volts into encoder motion at each
clocked sample, for the sign check; a Q4 rig has the thesis' by default (output 0, -100: positive
board volts turn the beam the negative way, Table 6.2), the SRV02 cards none (a test gives one),
and ``motor = None`` makes the encoder stand still whatever is written. ``motor`` may instead be a
:class:`Servo`: an SRV02 that carries a BB01's beam, whose weight pulls it back to rest, the arm
down, where it stops (a test of the levelling before a BB01's run).

It refuses what a card refuses (hil.py's documentation, and the cards' channel counts), so that
the tests fail where the card would:

- a card has the channels of its type (:data:`FakeRig.CARDS`: analog inputs and outputs,
  encoders, digital outputs); a channel it has not is refused, and ``open`` of another card type
  than the rig's finds no card;
- every call on a closed handle is refused (hil.py passes a NULL card to the driver);
- channel arrays must be ``array('I')`` (or uint32), analog buffers ``array('d')``, counts and
  states ``array('i')``, digital levels ``array('b')``, each ``num_channels`` long (hil.py hands
  them to the driver with ``ffi.from_buffer`` of those C types: any other is read as garbage on a
  card, and is refused here);
- quadrature modes the card lacks (``quadrature_modes``) are refused; the mode scales what
  ``read_encoder`` returns: the ``encoder`` values are 4X counts, power-up ``X1``;
- a digital line is written only once it is an output (``set_digital_directions``);
- card state lives in the :class:`FakeRig`, not in the handle, so it survives ``close`` and a
  new ``open`` as the card's does: an expired watchdog keeps the outputs locked (every write
  raises) until ``watchdog_clear``, which with nothing to clear does nothing (hil.py); a card
  without a watchdog raises -599 there (``HIL_WATCHDOG_CLEAR``: not supported), the one error
  QUARC's start-up code lets pass;
- expiry states are all-or-nothing on a Q-series card (``q_series``): an analog expiry
  state for fewer than all outputs is refused, and ``watchdog_start`` is refused unless every
  analog output has one and every digital output goes tristate (hil.py: on the Q8 series the
  analog outputs go to 0 V on expiry only if the digital outputs go tristate);
- the watchdog expires when ``watchdog_timing`` is on and no reload came within the timeout
  (checked at every call and by ``tick_watchdog()``, also after ``close``: the card's timer runs
  on): the outputs take their expiry states (recorded in ``expiries``) and lock;
- ``task_read`` of a stopped task returns 0 samples (hil.py), of a deleted one is refused;
  analog output ranges beyond +-10 V are refused.

``install(rig)`` puts the module into ``sys.modules`` (the ``fake_quanser`` fixture of the
tests does it and removes it afterwards).
"""

from __future__ import annotations

import sys
import threading
import time
import types
from array import array
from enum import IntEnum

import numpy as np


class HILError(Exception):
    """Fake of quanser.hardware.HILError: an error code (negative, as HIL raises it) and a message."""

    def __init__(self, error_code: int = -1, message: str | None = None):
        super().__init__(error_code)
        self.error_code = error_code
        self._message = message or f"fake HIL error {error_code}"

    def get_error_message(self) -> str:
        return self._message


class EncoderQuadratureMode(IntEnum):
    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


class DigitalState(IntEnum):
    LOW = 0
    HIGH = 1
    TRISTATE = 2
    NO_CHANGE = 3


class Clock(IntEnum):
    SYSTEM_CLOCK_4 = -4
    SYSTEM_CLOCK_3 = -3
    SYSTEM_CLOCK_2 = -2
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0
    HARDWARE_CLOCK_1 = 1


class Servo:
    """An SRV02 carrying a BB01's beam, as the fake's motor: each clocked sample the load shaft turns by
    ``counts_per_V`` (4X counts per board volt per sample, signed: the wiring) times the output's volts
    less ``hold_V``, the board volts that hold the beam's weight (so at 0 V the weight turns it back),
    and it stops at rest, the arm down, the way the weight pulls: it starts there. Fractions of a count
    are kept, so a low voltage moves it slowly rather than not at all. It moves encoder ``encoder``."""

    def __init__(self, counts_per_V: float, hold_V: float, *, output: int = 0, encoder: int = 0):
        self.counts_per_V, self.hold_V, self.output, self.encoder = float(counts_per_V), float(hold_V), output, encoder
        self.down = -1.0 if -counts_per_V * hold_V < 0 else 1.0   # the way the weight turns the shaft at 0 V
        self.above_rest = 0.0              # counts from rest, against the weight (>= 0)
        self._whole = 0                    # whole counts applied to the encoder so far

    def step(self, rig: "FakeRig") -> None:
        v = rig.analog_out.get(self.output, 0.0)
        up = -self.down * self.counts_per_V * (v - self.hold_V)
        self.above_rest = max(0.0, self.above_rest + up)
        whole = int(self.above_rest)
        rig.encoder[self.encoder] += int(-self.down) * (whole - self._whole)
        self._whole = whole


#: the array typecodes (and numpy dtypes) of hil.py's C buffers
_TYPES = {"I": ("I", np.uint32), "d": ("d", np.float64), "i": ("i", np.int32), "b": ("b", np.int8)}


class FakeRig:
    """State, scripted readings, faults and the call record shared by every fake ``HIL``."""

    #: (analog inputs, analog outputs, encoders, digital outputs, Q-series watchdog rules) of card types
    CARDS = {"q4": (4, 4, 4, 16, True), "q8_usb": (8, 8, 8, 8, True), "q2_usb": (2, 2, 2, 8, False),
             "qpid_e": (8, 8, 8, 56, False)}

    @classmethod
    def card(cls, card_type: str, **kw) -> "FakeRig":
        """A rig of ``card_type``'s channels (:data:`CARDS`); ``open`` of another type finds no card."""
        rig = cls(card_type=card_type, **kw)
        if card_type != "q4":     # an SRV02 rig's sensor reads 0 V at mid-beam (the BB01's K_BS, config_bb.m)
            rig.analog_in = {c: 0.0 for c in range(rig.n_ai)}
        return rig

    def __init__(self, *, card_type: str | None = None, pace: bool = False, watchdog_supported: bool = True,
                 hardware_clock_supported: bool = True, watchdog_timing: bool = False):
        self.card_type = card_type   # None: any card type opens, with a Q4's channels
        n_ai, n_ao, n_enc, n_do, q = self.CARDS[card_type or "q4"]
        self.n_ai, self.n_ao, self.n_enc, self.n_do, self.q_series = n_ai, n_ao, n_enc, n_do, q
        self.calls: list[tuple[str, tuple]] = []
        self.threads: set[int] = set()
        self.counts: dict[str, int] = {}
        self.encoder = {c: 0 for c in range(n_enc)}
        self.analog_in = {c: 4.5 for c in range(n_ai)}   # 4.5 V: the thesis' ball mid-beam (eq. 6.1)
        self.analog_out: dict[int, float] = {}
        self.writes: list[float] = []                      # every value written to any analog output
        self.digital_out: dict[int, int] = {}
        self.digital_outputs: set[int] = set()             # lines configured as outputs
        self.script = None
        # (0-based output, counts per volt per sample): the thesis' wiring on a Q4 rig, none on the others
        self.motor: tuple[int, float] | None = (0, -100.0) if (card_type or "q4") == "q4" else None
        self.fail: dict[str, object] = {}
        self.raise_on: dict[str, tuple[int, BaseException]] = {}
        self.stall: dict[int, float] = {}
        self.stall_mark: str | None = None
        self.pace = pace
        self.watchdog_supported = watchdog_supported
        self.hardware_clock_supported = hardware_clock_supported
        self.quadrature_modes = {EncoderQuadratureMode.NONE, EncoderQuadratureMode.X1, EncoderQuadratureMode.X2,
                                 EncoderQuadratureMode.X4}
        self.watchdog_expired = False
        self.analog_expiry: dict[int, float] = {}
        self.digital_expiry: dict[int, int] = {}
        self.encoder_mode = {c: EncoderQuadratureMode.X1 for c in range(n_enc)}
        self.ao_ranges: dict[int, tuple[float, float]] = {}
        self.watchdog_timing = watchdog_timing
        self.watchdog_running = False
        self.watchdog_timeout = None
        self._last_reload = None
        self.expiries: list[dict[int, float]] = []
        self.is_open = False
        self.closed = 0
        self.samples = 0
        self.tasks: dict[int, str] = {}                    # id -> "created", "running", "stopped", "deleted"
        self._t_next = None
        self._period = None

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def tick_watchdog(self) -> None:
        """Expire the watchdog if its timeout has passed since the last reload (``watchdog_timing``)."""
        if (self.watchdog_timing and self.watchdog_running and not self.watchdog_expired
                and time.perf_counter() - self._last_reload > self.watchdog_timeout):
            self.expire()

    def expire(self) -> None:
        """The watchdog expires: outputs to their expiry states, then locked until cleared."""
        self.watchdog_expired = True
        self.watchdog_running = False
        for ch, v in self.analog_expiry.items():
            self.analog_out[ch] = v
        for ch, st in self.digital_expiry.items():
            self.digital_out[ch] = st
        self.expiries.append(dict(self.analog_expiry))

    def _enter(self, name: str, args: tuple) -> None:
        self.tick_watchdog()
        self.calls.append((name, args))
        self.threads.add(threading.get_ident())
        i = self.counts.get(name, 0)
        self.counts[name] = i + 1
        f = self.fail.get(name)
        if f == "always" or (isinstance(f, (set, list, tuple, range)) and i in f):
            raise HILError(-1000, f"fake {name} failure")
        r = self.raise_on.get(name)
        if r is not None and r[0] == i:
            raise r[1]

    def _encoder_read(self, ch: int) -> int:
        return int(self.encoder[ch] * int(self.encoder_mode.get(ch, 1)) // 4)

    def _sample(self) -> None:
        if self.script is not None:
            self.script(self, self.samples)
        if isinstance(self.motor, Servo):
            self.motor.step(self)
        elif self.motor is not None:
            ao, k = self.motor
            for c in self.encoder:
                self.encoder[c] += int(round(k * self.analog_out.get(ao, 0.0)))
        self.samples += 1


def _lst(a):
    return None if a is None else [v for v in a]


def _typed(what: str, a, code: str, n: int) -> None:
    """Refuse a buffer of the wrong C type or length, as a card would misread it."""
    tc, dt = _TYPES[code]
    ok = (isinstance(a, array) and a.typecode == tc) or (isinstance(a, np.ndarray) and a.dtype == dt)
    if not ok:
        got = a.typecode if isinstance(a, array) else getattr(a, "dtype", type(a).__name__)
        raise HILError(-2, f"{what}: a buffer of C type {tc!r} is needed, got {got!r}")
    if len(a) < n:
        raise HILError(-3, f"{what}: {n} elements needed, the buffer has {len(a)}")


class HIL:
    """Fake of quanser.hardware.HIL; every call lands in the :class:`FakeRig`'s record."""

    rig: FakeRig = None  # set by install()
    INFINITE = -1        # task_start: run until task_stop

    def __init__(self, card_type=None, card_identifier=None):
        self._card = None
        if card_type is not None or card_identifier is not None:
            self.open(card_type, card_identifier)

    def _r(self, name, *args):
        self.rig._enter(name, tuple(_lst(a) if hasattr(a, "__len__") and not isinstance(a, str) else a for a in args))

    def _need_open(self):
        if self._card is None:
            raise HILError(-1, "invalid card handle: the card is not open")

    def _channels(self, what, channels, num_channels, n):
        _typed(f"{what} channels", channels, "I", num_channels)
        for i in range(num_channels):
            if not 0 <= channels[i] < n:
                raise HILError(-1400, f"{what} channel {channels[i]} does not exist on this card ({n} channels)")

    def open(self, card_type, card_identifier):
        self._r("open", card_type, card_identifier)
        if self.rig.card_type is not None and card_type != self.rig.card_type:
            raise HILError(-1300, f"no {card_type} card {card_identifier} found")
        self._card = object()
        self.rig.is_open = True

    def close(self):
        self._r("close")
        if self._card is None:
            return                      # hil.py: close of a closed card does nothing
        self._card = None
        self.rig.is_open = False
        self.rig.closed += 1

    def is_valid(self):
        return self._card is not None

    def set_encoder_counts(self, channels, num_channels, counts):
        self._r("set_encoder_counts", channels, num_channels, counts)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        _typed("counts", counts, "i", num_channels)
        for i in range(num_channels):
            ch = channels[i]
            self.rig.encoder[ch] = counts[i] * 4 // int(self.rig.encoder_mode.get(ch, 1))

    def read_analog(self, channels, num_channels, buffer):
        self._r("read_analog", channels, num_channels)
        self._need_open()
        self._channels("analog input", channels, num_channels, self.rig.n_ai)
        _typed("analog buffer", buffer, "d", num_channels)
        for i in range(num_channels):
            buffer[i] = self.rig.analog_in[channels[i]]

    def read_encoder(self, channels, num_channels, buffer):
        self._r("read_encoder", channels, num_channels)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        _typed("encoder buffer", buffer, "i", num_channels)
        for i in range(num_channels):
            buffer[i] = self.rig._encoder_read(channels[i])

    def write_analog(self, channels, num_channels, buffer):
        self._r("write_analog", channels, num_channels, buffer)
        self._need_open()
        self._channels("analog output", channels, num_channels, self.rig.n_ao)
        _typed("analog buffer", buffer, "d", num_channels)
        if self.rig.watchdog_expired:
            raise HILError(-1100, "watchdog expired: outputs locked")
        for i in range(num_channels):
            self.rig.analog_out[channels[i]] = buffer[i]
            self.rig.writes.append(float(buffer[i]))

    def set_digital_directions(self, input_channels, num_input_channels, output_channels, num_output_channels):
        self._r("set_digital_directions", input_channels, num_input_channels, output_channels, num_output_channels)
        self._need_open()
        if num_input_channels:
            self._channels("digital input", input_channels, num_input_channels, self.rig.n_do)
        if num_output_channels:
            self._channels("digital output", output_channels, num_output_channels, self.rig.n_do)
        for i in range(num_output_channels):
            self.rig.digital_outputs.add(output_channels[i])

    def write_digital(self, channels, num_channels, buffer):
        self._r("write_digital", channels, num_channels, buffer)
        self._need_open()
        self._channels("digital output", channels, num_channels, self.rig.n_do)
        _typed("digital buffer", buffer, "b", num_channels)
        if self.rig.watchdog_expired:
            raise HILError(-1100, "watchdog expired: outputs locked")
        for i in range(num_channels):
            if channels[i] not in self.rig.digital_outputs:
                raise HILError(-1401, f"digital line {channels[i]} is not configured as an output")
            self.rig.digital_out[channels[i]] = int(buffer[i])

    # tasks
    def task_create_reader(self, samples_in_buffer, analog_channels, num_analog_channels, encoder_channels,
                           num_encoder_channels, digital_lines, num_digital_lines, other_channels, num_other_channels):
        self._r("task_create_reader", samples_in_buffer, analog_channels, num_analog_channels, encoder_channels,
                num_encoder_channels, digital_lines, num_digital_lines, other_channels, num_other_channels)
        self._need_open()
        if not self.rig.hardware_clock_supported:
            raise HILError(-2000, "no task support")
        self._channels("analog input", analog_channels, num_analog_channels, self.rig.n_ai)
        self._channels("encoder", encoder_channels, num_encoder_channels, self.rig.n_enc)
        tid = len(self.rig.tasks) + 1
        self.rig.tasks[tid] = "created"
        return {"id": tid, "ai": list(analog_channels), "enc": list(encoder_channels)}

    def _task(self, task):
        st = self.rig.tasks.get(task["id"]) if isinstance(task, dict) else None
        if st is None or st == "deleted":
            raise HILError(-105, "invalid task handle")
        return st

    def task_start(self, task, clock, frequency, num_samples):
        self._r("task_start", task, clock, frequency, num_samples)
        self._need_open()
        self._task(task)
        self.rig.tasks[task["id"]] = "running"
        self.rig._period = 1.0 / frequency
        self.rig._t_next = time.perf_counter()

    def task_read(self, task, num_samples, analog_buffer, encoder_buffer, digital_buffer, other_buffer):
        self._r("task_read", task, num_samples, digital_buffer, other_buffer)
        self._need_open()
        if self._task(task) != "running":
            return 0                     # hil.py: fewer samples (0) once the task is stopped
        rig = self.rig
        _typed("analog buffer", analog_buffer, "d", num_samples * len(task["ai"]))
        _typed("encoder buffer", encoder_buffer, "i", num_samples * len(task["enc"]))
        stall = rig.stall.get(rig.samples)
        if stall:
            if rig.stall_mark:
                open(rig.stall_mark, "w").close()
            time.sleep(stall)
        if rig.pace and rig._t_next is not None:
            rig._t_next += rig._period
            while time.perf_counter() < rig._t_next:
                pass
        rig._sample()
        for i, ch in enumerate(task["ai"]):
            analog_buffer[i] = rig.analog_in[ch]
        for i, ch in enumerate(task["enc"]):
            encoder_buffer[i] = rig._encoder_read(ch)
        return num_samples

    def task_stop(self, task):
        self._r("task_stop", task)
        self._need_open()
        self._task(task)
        self.rig.tasks[task["id"]] = "stopped"

    def task_delete(self, task):
        self._r("task_delete", task)
        self._need_open()
        self._task(task)
        self.rig.tasks[task["id"]] = "deleted"

    def set_encoder_quadrature_mode(self, channels, num_channels, modes):
        self._r("set_encoder_quadrature_mode", channels, num_channels, modes)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        _typed("quadrature modes", modes, "i", num_channels)
        for i in range(num_channels):
            m = EncoderQuadratureMode(int(modes[i]))
            if m not in self.rig.quadrature_modes:
                raise HILError(-1500, f"quadrature mode {m.name} is not supported by this card")
        for i in range(num_channels):
            self.rig.encoder_mode[channels[i]] = EncoderQuadratureMode(int(modes[i]))

    def set_analog_output_ranges(self, channels, num_channels, minimums, maximums):
        self._r("set_analog_output_ranges", channels, num_channels, minimums, maximums)
        self._need_open()
        self._channels("analog output", channels, num_channels, self.rig.n_ao)
        _typed("minimums", minimums, "d", num_channels)
        _typed("maximums", maximums, "d", num_channels)
        for i in range(num_channels):
            if not (-10.0 <= minimums[i] < maximums[i] <= 10.0):
                raise HILError(-1200, f"analog output range {minimums[i]}..{maximums[i]} V not supported")
        for i in range(num_channels):
            self.rig.ao_ranges[channels[i]] = (float(minimums[i]), float(maximums[i]))

    # watchdog
    def _need_watchdog(self):
        if not self.rig.watchdog_supported:
            raise HILError(-3000, "watchdog not supported")

    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages):
        self._r("watchdog_set_analog_expiration_state", channels, num_channels, voltages)
        self._need_open()
        self._need_watchdog()
        rig = self.rig
        self._channels("analog output", channels, num_channels, rig.n_ao)
        _typed("voltages", voltages, "d", num_channels)
        if rig.q_series and set(channels[i] for i in range(num_channels)) != set(range(rig.n_ao)):
            raise HILError(-3001, "expiration states must be set for every analog output on this card")
        for i in range(num_channels):
            rig.analog_expiry[channels[i]] = float(voltages[i])

    def watchdog_set_digital_expiration_state(self, channels, num_channels, states):
        self._r("watchdog_set_digital_expiration_state", channels, num_channels, states)
        self._need_open()
        self._need_watchdog()
        rig = self.rig
        self._channels("digital output", channels, num_channels, rig.n_do)
        _typed("states", states, "i", num_channels)
        for i in range(num_channels):
            DigitalState(int(states[i]))
            rig.digital_expiry[channels[i]] = int(states[i])

    def watchdog_start(self, timeout):
        self._r("watchdog_start", timeout)
        self._need_open()
        self._need_watchdog()
        rig = self.rig
        if rig.q_series:
            if set(rig.analog_expiry) != set(range(rig.n_ao)):
                raise HILError(-3002, "analog expiration states not configured for every output")
            if any(rig.digital_expiry.get(c) != DigitalState.TRISTATE for c in range(rig.n_do)):
                raise HILError(-3003, "digital outputs must go tristate for the analog outputs to reset")
        if not timeout > 0:
            raise HILError(-3004, f"invalid watchdog timeout {timeout}")
        rig.watchdog_running = True
        rig.watchdog_timeout = float(timeout)
        rig._last_reload = time.perf_counter()

    def watchdog_reload(self):
        self._r("watchdog_reload")
        self._need_open()
        rig = self.rig
        if rig.watchdog_expired:
            return False
        rig._last_reload = time.perf_counter()
        return True

    def watchdog_is_expired(self):
        self._r("watchdog_is_expired")
        self._need_open()
        return self.rig.watchdog_expired

    def watchdog_stop(self):
        self._r("watchdog_stop")
        self._need_open()
        self.rig.watchdog_running = False

    def watchdog_clear(self):
        self._r("watchdog_clear")
        self._need_open()
        if not self.rig.watchdog_supported:
            raise HILError(-599, "the hil_watchdog_clear function is not supported by this particular card")
        self.rig.watchdog_expired = False    # nothing to clear: nothing happens


def install(rig: FakeRig) -> types.ModuleType:
    """Put fake ``quanser`` and ``quanser.hardware`` modules wired to ``rig`` into sys.modules."""
    HIL.rig = rig
    pkg = types.ModuleType("quanser")
    pkg.__path__ = []
    hw = types.ModuleType("quanser.hardware")
    hw.HIL, hw.HILError, hw.Clock = HIL, HILError, Clock
    hw.EncoderQuadratureMode, hw.DigitalState = EncoderQuadratureMode, DigitalState
    pkg.hardware = hw
    sys.modules["quanser"] = pkg
    sys.modules["quanser.hardware"] = hw
    return hw


def uninstall() -> None:
    for name in ("quanser.hardware", "quanser"):
        sys.modules.pop(name, None)
    HIL.rig = None


try:
    import pytest

    @pytest.fixture
    def fake_quanser():
        """A :class:`FakeRig` (a Q4) with the fake ``quanser.hardware`` installed for the test."""
        rig = FakeRig()
        install(rig)
        try:
            yield rig
        finally:
            uninstall()
except ImportError:  # pragma: no cover - the fake is usable without pytest
    pass
