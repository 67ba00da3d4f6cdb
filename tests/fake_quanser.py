"""A fake of Quanser's ``quanser.hardware`` module for the bridge's tests.

It mirrors the part of the API the bridge uses, with the documented signatures
(``method(channels, num_channels, buffer)``, 0-based channels, buffers filled in place,
``task_read`` returning the number of samples read, ``watchdog_reload`` returning False
once expired), records every call with its arguments in :attr:`FakeRig.calls`, and lets a
test inject faults.

The readings come from a :class:`FakeRig`: ``encoder`` and ``analog_in`` (0-based channel ->
value), changed per sample by ``script(rig, sample_index)``; faults in ``fail`` (method name
-> a set of call indices, counted per method from 0, or ``"always"``) raise ``HILError``;
``raise_on`` (method name -> (call index, exception)) raises any exception there (e.g.
``KeyboardInterrupt``); ``stall`` (sample index -> seconds) makes ``task_read`` block that
long (3600: a read that never returns in a test's lifetime).

It refuses what a Q4 refuses, so that the tests fail where the card would:

- card state lives in the :class:`FakeRig`, not in the handle, so it survives ``close`` and
  a new ``open`` as the card's does: an expired watchdog keeps the outputs locked (every
  ``write_analog`` raises) until ``watchdog_clear``; ``watchdog_clear`` with nothing to clear
  raises (QUARC's ``QERR_HIL_WATCHDOG_CLEAR``, which Quanser's generated start-up code ignores);
- expiry states are all-or-nothing on a Q-series card (``q_series``): an analog expiry
  state for fewer than all ``n_ao`` outputs is refused, and ``watchdog_start`` is refused
  unless every analog output has one and every digital output goes tristate (Quanser's
  watchdog documentation: on the Q8 series the analog outputs go to 0 V on expiry only if
  the digital outputs are configured to go tristate);
- the watchdog expires when ``watchdog_timing`` is on and no reload came within the
  timeout: the outputs take their expiry states (recorded in ``expiries``) and lock;
- a card has the channels of its type (``FakeRig.card``: a Q2-USB two analog inputs, two
  outputs, two encoders, as on Quanser's data sheets): a read or write of a channel it has not
  is refused, and ``open`` of another card type than the rig's finds no card;
- the encoder's quadrature mode (``encoder_mode``, power-up ``X1``) scales what
  ``read_encoder`` returns: the ``encoder`` values are 4X counts, so a backend that does not
  set 4X reads a quarter of them; analog output ranges are tracked (``ao_ranges``) and
  ranges beyond +-10 V are refused.

``install(rig)`` puts the module into ``sys.modules`` (the ``fake_quanser`` fixture of the
tests does it and removes it afterwards).
"""

from __future__ import annotations

import sys
import time
import types
from enum import IntEnum


class HILError(Exception):
    """Fake of quanser.hardware.HILError: an error code and a message."""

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


class FakeRig:
    """State, scripted readings, faults and the call record shared by every fake ``HIL``."""

    #: (analog inputs, analog outputs, encoders, digital outputs, Q-series watchdog rules) of card types
    CARDS = {"q4": (4, 4, 4, 16, True), "q8_usb": (8, 8, 8, 8, False), "q2_usb": (2, 2, 2, 8, False),
             "qpid_e": (8, 8, 8, 56, False)}

    @classmethod
    def card(cls, card_type: str, **kw) -> "FakeRig":
        """A rig of ``card_type``'s channels (:data:`CARDS`); ``open`` of another type finds no card."""
        n_ai, n_ao, n_enc, n_do, q = cls.CARDS[card_type]
        rig = cls(n_channels=max(n_ai, n_enc), n_ao=n_ao, n_do=n_do, q_series=q, **kw)
        rig.card_type, rig.n_ai, rig.n_enc = card_type, n_ai, n_enc
        rig.analog_in = {c: 0.0 for c in range(n_ai)}
        rig.encoder = {c: 0 for c in range(n_enc)}
        rig.encoder_mode = {c: EncoderQuadratureMode.X1 for c in range(n_enc)}
        return rig

    def __init__(self, *, n_channels: int = 4, pace: bool = False, watchdog_supported: bool = True,
                 hardware_clock_supported: bool = True, n_ao: int = 4, n_do: int = 16, q_series: bool = True,
                 watchdog_timing: bool = False):
        self.card_type = None        # any card type opens (FakeRig.card sets one)
        self.n_ai = self.n_enc = n_channels
        self.calls: list[tuple[str, tuple]] = []
        self.counts: dict[str, int] = {}
        self.encoder = {c: 0 for c in range(n_channels)}
        self.analog_in = {c: 4.5 for c in range(n_channels)}   # 4.5 V: the ball mid-beam (eq. 6.1)
        self.analog_out: dict[int, float] = {}
        self.writes: list[float] = []                           # every value written to any analog output
        self.script = None
        self.fail: dict[str, object] = {}
        self.raise_on: dict[str, tuple[int, BaseException]] = {}
        self.stall: dict[int, float] = {}
        self.pace = pace
        self.watchdog_supported = watchdog_supported
        self.hardware_clock_supported = hardware_clock_supported
        self.watchdog_expired = False
        self.n_ao, self.n_do, self.q_series = n_ao, n_do, q_series
        self.analog_expiry: dict[int, float] = {}
        self.digital_expiry: dict[int, int] = {}
        self.encoder_mode = {c: EncoderQuadratureMode.X1 for c in range(n_channels)}
        self.ao_ranges: dict[int, tuple[float, float]] = {}
        self.watchdog_timing = watchdog_timing
        self.watchdog_running = False
        self.watchdog_timeout = None
        self._last_reload = None
        self.expiries: list[dict[int, float]] = []
        self.is_open = False
        self.closed = 0
        self.samples = 0
        self._t_next = None
        self._period = None

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def _tick_watchdog(self) -> None:
        if (self.watchdog_timing and self.watchdog_running and not self.watchdog_expired
                and time.perf_counter() - self._last_reload > self.watchdog_timeout):
            self.expire()

    def expire(self) -> None:
        """The watchdog expires: outputs to their expiry states, then locked until cleared."""
        self.watchdog_expired = True
        for ch, v in self.analog_expiry.items():
            self.analog_out[ch] = v
        self.expiries.append(dict(self.analog_expiry))

    def _enter(self, name: str, args: tuple) -> None:
        self._tick_watchdog()
        self.calls.append((name, args))
        i = self.counts.get(name, 0)
        self.counts[name] = i + 1
        f = self.fail.get(name)
        if f == "always" or (isinstance(f, (set, list, tuple)) and i in f):
            raise HILError(-1000, f"fake {name} failure")
        r = self.raise_on.get(name)
        if r is not None and r[0] == i:
            raise r[1]

    def _encoder_read(self, ch: int) -> int:
        return int(self.encoder[ch] * int(self.encoder_mode.get(ch, 1)) // 4)

    def _sample(self) -> None:
        if self.script is not None:
            self.script(self, self.samples)
        self.samples += 1


def _lst(a):
    return None if a is None else [v for v in a]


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

    def open(self, card_type, card_identifier):
        self._r("open", card_type, card_identifier)
        if self.rig.card_type is not None and card_type != self.rig.card_type:
            raise HILError(-1300, f"no {card_type} card {card_identifier} found")
        self._card = object()
        self.rig.is_open = True

    def close(self):
        self._r("close")
        self._card = None
        self.rig.is_open = False
        self.rig.closed += 1

    def is_valid(self):
        return self._card is not None

    def _need_open(self):
        if self._card is None:
            raise HILError(-1, "card not open")

    def _channels(self, what, channels, num_channels, n):
        for i in range(num_channels):
            if not 0 <= channels[i] < n:
                raise HILError(-1400, f"{what} channel {channels[i]} does not exist on this card ({n} channels)")

    def set_encoder_counts(self, channels, num_channels, counts):
        self._r("set_encoder_counts", channels, num_channels, counts)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        for i in range(num_channels):
            self.rig.encoder[channels[i]] = counts[i]

    def read_analog(self, channels, num_channels, buffer):
        self._r("read_analog", channels, num_channels)
        self._need_open()
        self._channels("analog input", channels, num_channels, self.rig.n_ai)
        for i in range(num_channels):
            buffer[i] = self.rig.analog_in[channels[i]]

    def read_encoder(self, channels, num_channels, buffer):
        self._r("read_encoder", channels, num_channels)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        for i in range(num_channels):
            buffer[i] = self.rig._encoder_read(channels[i])

    def write_analog(self, channels, num_channels, buffer):
        self._r("write_analog", channels, num_channels, buffer)
        self._need_open()
        self._channels("analog output", channels, num_channels, self.rig.n_ao)
        if self.rig.watchdog_expired:
            raise HILError(-1100, "watchdog expired: outputs locked")
        for i in range(num_channels):
            self.rig.analog_out[channels[i]] = buffer[i]
            self.rig.writes.append(float(buffer[i]))

    # tasks
    def task_create_reader(self, samples_in_buffer, analog_channels, num_analog_channels, encoder_channels,
                           num_encoder_channels, digital_lines, num_digital_lines, other_channels, num_other_channels):
        self._r("task_create_reader", samples_in_buffer, analog_channels, num_analog_channels, encoder_channels,
                num_encoder_channels, digital_lines, num_digital_lines, other_channels, num_other_channels)
        if not self.rig.hardware_clock_supported:
            raise HILError(-2000, "no task support")
        self._channels("analog input", analog_channels, num_analog_channels, self.rig.n_ai)
        self._channels("encoder", encoder_channels, num_encoder_channels, self.rig.n_enc)
        return {"ai": list(analog_channels), "enc": list(encoder_channels)}

    def task_start(self, task, clock, frequency, num_samples):
        self._r("task_start", task, clock, frequency, num_samples)
        self.rig._period = 1.0 / frequency
        self.rig._t_next = time.perf_counter()

    def task_read(self, task, num_samples, analog_buffer, encoder_buffer, digital_buffer, other_buffer):
        self._r("task_read", task, num_samples, digital_buffer, other_buffer)
        rig = self.rig
        stall = rig.stall.get(rig.samples)
        if stall:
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

    def task_delete(self, task):
        self._r("task_delete", task)

    def set_encoder_quadrature_mode(self, channels, num_channels, modes):
        self._r("set_encoder_quadrature_mode", channels, num_channels, modes)
        self._need_open()
        self._channels("encoder", channels, num_channels, self.rig.n_enc)
        for i in range(num_channels):
            self.rig.encoder_mode[channels[i]] = EncoderQuadratureMode(int(modes[i]))

    def set_analog_output_ranges(self, channels, num_channels, minimums, maximums):
        self._r("set_analog_output_ranges", channels, num_channels, minimums, maximums)
        self._need_open()
        self._channels("analog output", channels, num_channels, self.rig.n_ao)
        for i in range(num_channels):
            if not (-10.0 <= minimums[i] < maximums[i] <= 10.0):
                raise HILError(-1200, f"analog output range {minimums[i]}..{maximums[i]} V not supported")
        for i in range(num_channels):
            self.rig.ao_ranges[channels[i]] = (float(minimums[i]), float(maximums[i]))

    # watchdog
    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages):
        self._r("watchdog_set_analog_expiration_state", channels, num_channels, voltages)
        self._need_open()
        rig = self.rig
        if not rig.watchdog_supported:
            raise HILError(-3000, "watchdog not supported")
        if rig.q_series and set(channels[i] for i in range(num_channels)) != set(range(rig.n_ao)):
            raise HILError(-3001, "expiration states must be set for every analog output on this card")
        for i in range(num_channels):
            rig.analog_expiry[channels[i]] = float(voltages[i])

    def watchdog_set_digital_expiration_state(self, channels, num_channels, states):
        self._r("watchdog_set_digital_expiration_state", channels, num_channels, states)
        self._need_open()
        rig = self.rig
        if not rig.watchdog_supported:
            raise HILError(-3000, "watchdog not supported")
        for i in range(num_channels):
            rig.digital_expiry[channels[i]] = int(states[i])

    def watchdog_start(self, timeout):
        self._r("watchdog_start", timeout)
        self._need_open()
        rig = self.rig
        if not rig.watchdog_supported:
            raise HILError(-3000, "watchdog not supported")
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
        rig = self.rig
        if rig.watchdog_expired:
            return False
        rig._last_reload = time.perf_counter()
        return True

    def watchdog_is_expired(self):
        self._r("watchdog_is_expired")
        return self.rig.watchdog_expired

    def watchdog_stop(self):
        self._r("watchdog_stop")
        self.rig.watchdog_running = False

    def watchdog_clear(self):
        self._r("watchdog_clear")
        if not self.rig.watchdog_expired:
            raise HILError(-1101, "the watchdog has not expired: nothing to clear")
        self.rig.watchdog_expired = False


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
        """A :class:`FakeRig` with the fake ``quanser.hardware`` installed for the test."""
        rig = FakeRig()
        install(rig)
        try:
            yield rig
        finally:
            uninstall()
except ImportError:  # pragma: no cover - the fake is usable without pytest
    pass
