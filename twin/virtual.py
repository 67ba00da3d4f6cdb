"""The virtual rig: a plant of the twin behind the :class:`~ballbeam.hardware.board.Board` interface.

The board sees what the Q4 sees on the rig: encoder counts from zero at start and the
position sensor's volts through its filter and the 14-bit converter
(:meth:`~ballbeam.models.chain.SignalChain.sense`); its analog output goes through the 12-bit
converter and the amplifier (gain 5, 24 V rail, :meth:`~ballbeam.models.chain.SignalChain.actuate`)
and the rig's wiring polarity (``motor_friction.polarity``: on the rig positive board volts
turn the beam the negative way), so the bridge must undo the polarity as it must on the rig.

Time: one control period passes between two :meth:`VirtualBoard.read` calls. The plant
advances over that period with the last written output held (zero-order hold, plus the
chain's input noise), then the sensors are sampled. The loop reads, computes and writes,
as the rig does, so the output written after sample k drives the plant from k to k+1:
the same order as :func:`ballbeam.twin.sim.simulate`, which the virtual rig reproduces.

When the plant advances. The real loop calls :meth:`VirtualBoard.between_samples` in its
idle time, after sample k's output is written and before it waits for tick k + 1
(:mod:`ballbeam.hardware.loop`): the plant advances there, as a real plant evolves while the
host waits, so the loop's computation window (read, controller, write) holds only what a
real board's does: sampling the sensors and the converter, not the MuJoCo steps. A caller
that does not call it (the stepped tick, the Gymnasium environment, tests) gets the same
advance lazily at the next :meth:`~VirtualBoard.read`. Either way the plant takes the same
steps with the same held voltage, push and noise, so a run's trajectory is the same
(``tests/test_hardware_virtual.py`` checks it bit for bit). A write after
:meth:`~VirtualBoard.between_samples` and before the next read would come too late for that
period; the loop makes none (its hook is the last thing before the wait).
The software side of the command path (limit and low-pass) is the safety layer's, not
the board's. The plant behind the chain is :class:`~ballbeam.control.closed_loop.ChainedPlant`,
the plant half of the closed-loop step that :func:`~ballbeam.twin.sim.simulate` takes.

The board's own options are one frozen :class:`VirtualOptions` (what ``rig run --plant``,
``--seed``, ``--x0`` and ``--push`` set); :func:`open_virtual_board` is the ``"virtual"``
backend that :func:`ballbeam.hardware.backends.open_board` finds by name
(:data:`~ballbeam.hardware.backends.BUILTIN_BACKENDS`), importing this module only then:
hardware does not import twin.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

from ballbeam.control.closed_loop import ChainedPlant
from ballbeam.hardware.board import Board, BoardError

__all__ = ["VirtualBoard", "VirtualOptions", "open_virtual_board"]


@dataclass(frozen=True)
class VirtualOptions:
    """The virtual board's own options (see :class:`VirtualBoard`)."""

    plant: Any = "twin"
    chain: Any = None
    seed: int = 0
    x0_m: float = 0.0
    theta0_rad: float = 0.0
    push: Any = None
    noise_samples: int = 1 << 16
    wiring_polarity: int | None = None


class VirtualBoard(Board):
    """The twin (or the nonlinear or linear model) wired like the rig.

    Parameters
    ----------
    spec : RigSpec
    dt_s : float
        Control period (s): the time one read advances.
    plant : "twin", "nonlinear", "linear" or a plant object
        Built by :func:`ballbeam.twin.sim.make_plant` for a name.
    chain : Chain, optional
        Which elements of the signal chain are on (default: all, the rig as built).
    seed : int
        Seed of the chain's noise.
    x0_m, theta0_rad : float
        The ball's position and the beam's angle when the board opens.
    push : Push, optional
        A push on the ball along the beam at its time.
    noise_samples : int
        Noise is pre-drawn for this many samples and then repeats.
    wiring_polarity : int, optional
        How the virtual rig is wired: +1 when positive board volts raise theta. Default the
        built-in spec's of the rig (``motor_friction.polarity`` of ``thesis`` or ``bb01``): the rig as
        built, whatever an overlay claims, so that an overlay with the polarity the wrong way round
        fails the sign check here as it would on the rig.
    """

    name = "virtual"
    hardware_clock = False
    real_hardware = False   # simulated: missed deadlines are counted, not fatal (hardware/loop.py)

    def __init__(self, spec, dt_s: float, *, plant: str | object = "twin", chain=None, seed: int = 0,
                 x0_m: float = 0.0, theta0_rad: float = 0.0, push=None, noise_samples: int = 1 << 16,
                 wiring_polarity: int | None = None):
        from ballbeam.twin.sim import Chain
        if isinstance(plant, str) and plant not in ("twin", "nonlinear", "linear"):
            raise BoardError(f"virtual board: plant {plant!r}: twin, nonlinear or linear (or a plant object)")
        self.spec = spec
        self.dt_s = float(dt_s)
        self.chain = chain if chain is not None else Chain()
        self.plant_kind = plant
        self.seed = int(seed)
        self.x0_m, self.theta0_rad = float(x0_m), float(theta0_rad)
        self.push = push
        self.noise_samples = int(noise_samples)
        e = spec.electronics
        self.encoder_channel = e.encoder_channel
        self.analog_input_channel = e.position_input_channel
        self.analog_output_channel = e.motor_output_channel
        if wiring_polarity is None:
            wiring_polarity = _built_polarity(spec.builtin_name)
        if wiring_polarity not in (-1, 1):
            raise BoardError(f"virtual board: wiring_polarity must be -1 or +1, got {wiring_polarity!r}")
        self.polarity = int(wiring_polarity)
        self.plant = None
        self._open = False

    # --- Board -------------------------------------------------------------------------
    def open(self) -> None:
        from ballbeam.twin.sim import make_plant
        c = self.chain
        if isinstance(self.plant_kind, str):
            try:
                self.plant = make_plant(self.plant_kind, self.spec, self.dt_s, c)
            except ModuleNotFoundError as exc:
                raise BoardError(f"virtual board: the {self.plant_kind} plant is not available ({exc}); "
                                 f"use --plant nonlinear") from None
        else:
            self.plant = self.plant_kind
        self.plant_name = getattr(self.plant, "name", type(self.plant).__name__)
        self.rig = ChainedPlant(self.spec, self.plant, self.dt_s, c, self.seed, self.noise_samples)
        self.sc = self.rig.sc
        self.rig.reset(self.x0_m, self.theta0_rad)
        self.k = 0               # samples read
        self._owed = False       # the plant has not yet advanced over the period after the last read
        self.motor_V = 0.0       # held motor voltage (model sign)
        self.board_V = 0.0       # held board output after the converter
        self._push = None
        if self.push is not None:
            p = self.push
            k0 = int(round(p.time_s / self.dt_s))
            self._push = (k0, k0 + max(1, int(round(p.duration_s / self.dt_s))), float(p.force_N))
        self._open = True

    def _check_open(self) -> None:
        if not self._open:
            raise BoardError("virtual board: not open")

    def _advance(self) -> None:
        """The plant over the period after sample ``k - 1``, with the output held since it."""
        push = 0.0
        pu = self._push
        if pu is not None and pu[0] <= self.k - 1 < pu[1]:
            push = pu[2]
        self.rig.advance(self.motor_V, push)
        self._owed = False

    def between_samples(self) -> None:
        """Advance the plant over the period after the last read now (the loop's idle time)."""
        if self._open and self._owed:
            self._advance()

    def read(self) -> tuple[int, float]:
        """Sample the sensors, after advancing the plant one period if that is still owed."""
        self._check_open()
        if self._owed:
            self._advance()
        self.k += 1
        self._owed = True
        return self.rig.sense()

    def write(self, board_V: float) -> float:
        """Hold ``board_V`` (after the 12-bit converter) until the next read; returns it."""
        self._check_open()
        v = float(board_V)
        if v != v:
            raise BoardError("virtual board: NaN written to the analog output")
        b, u = self.rig.actuate(v)
        self.board_V = b
        self.motor_V = self.polarity * u
        return b

    def close(self) -> None:
        if self._open:
            self.motor_V = 0.0
            self.board_V = 0.0
        self._open = False

    def zero_encoder(self, counts: int = 0) -> None:
        """The encoder's count set: with 0, zero at the present angle (a beam levelled by hand, Sec. 6.1.2:
        reading zero there even if it is not level). A nonzero count is a rig zeroed at rest to the count of
        its rest angle (Quanser's ``THETA_OFF`` on the BB01, ``electronics.encoder_zero_angle_rad``): the
        virtual rig's rest is at that count's angle exactly, so its encoder reads the twin's true angle
        on the grid through 0, wherever the scenario has placed the twin since."""
        self._check_open()
        self.sc.theta_start = self.plant.observe()[1] if int(counts) == 0 else 0.0

    def info(self) -> dict:
        return {"name": self.name, "hardware_clock": False, "plant": getattr(self, "plant_name", str(self.plant_kind)),
                "seed": self.seed, "chain": self.chain.describe(), "polarity": self.polarity,
                "encoder_channel": self.encoder_channel, "analog_input_channel": self.analog_input_channel,
                "analog_output_channel": self.analog_output_channel}

    # --- the twin's truth, for tests and benchmarks ------------------------------------------
    def truth(self) -> tuple[float, float]:
        """(true ball position m, true beam angle rad) now."""
        self._check_open()
        return self.plant.observe()

    @property
    def left_beam(self) -> bool:
        return bool(getattr(self.plant, "left_beam", False))


@functools.lru_cache(maxsize=None)
def _built_polarity(name: str) -> int:
    from ballbeam.models.spec import load_spec
    return int(load_spec(name).motor_friction.polarity)


def open_virtual_board(spec, dt_s: float, options: VirtualOptions | None = None, **overrides) -> VirtualBoard:
    """The ``"virtual"`` backend of :func:`~ballbeam.hardware.backends.open_board`: its options as a
    :class:`VirtualOptions` and/or field overrides (an unknown one is a one-line BoardError)."""
    o = options if options is not None else VirtualOptions()
    try:
        o = dataclasses.replace(o, **overrides)
    except TypeError as exc:
        raise BoardError(f"virtual board: {exc}") from None
    return VirtualBoard(spec, dt_s, **{f.name: getattr(o, f.name) for f in dataclasses.fields(o)})
