"""The rig's signal chain between the plant and the board: its constants once, its arithmetic once.

:class:`ChainConstants` holds every number of the chain (converter steps and top codes,
the first-order filter coefficients, the sensor's volts per metre, the encoder's counts per
radian, the amplifier's gain and rail, the noise levels), derived once from the spec and
the control period. :func:`chain_steps` writes the chain's arithmetic once, over a backend
(:data:`SCALAR`: plain floats, one sample at a time, for the 1 kHz loop; :data:`NUMPY`: arrays,
one element per simulation, for a batch), as four steps of the closed-loop period
(:func:`ballbeam.control.closed_loop.period` composes them with the controller):

- ``sense(x, theta, position noise, angle noise) -> (counts, analog-input volts)``: the position
  sensor ``v = gain (c - x / L)`` (eq. 6.1, ``c`` the spec's ``electronics.sensor_centre_fraction``:
  the thesis' divider 1/2, the BB01 0, so ``x = -L/gain v``, config_bb.m's K_BS) plus its noise,
  its first-order low-pass and the ADC; the encoder ``round((theta - theta at start + noise)
  counts/rad)``;
- ``calibrate(counts, volts) -> (x, theta)``: :func:`ballbeam.models.convert.calibrate`;
- ``condition(board volts) -> board volts``: the command limit (NaN -> 0 V) and low-pass (App. F.4.2);
- ``actuate(board volts) -> (board output, motor volts)``: the DAC and the amplifier ``clip(b gain, rail)``.

A converter (ADC/DAC) clips to its range, rounds to the nearest code and clamps at the top code
(b bits: codes -2^(b-1) .. 2^(b-1)-1); a filter is ``y = a y + (1 - a) u`` with ``a`` from
:func:`~ballbeam.models.convert.first_order_alpha`. The chain's state (the two filters, the
encoder's zero) is a :class:`ChainState`, floats or arrays.

Three evaluators hold a state, its steps and the noise: :class:`SignalChain` (one rig, noise
pre-drawn from one seed so a run is reproducible bit for bit: the twin's, the virtual board's),
:class:`CommandConditioner` (the command path alone, on floats) and
:class:`BatchChain` (a batch, noise drawn per period: Monte Carlo, the robustness studies).
:class:`Chain` says which elements are on.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Callable, NamedTuple

import numpy as np

from ballbeam.models.convert import calibrate, first_order_alpha
from ballbeam.models.convert import clip as clip_nan_to_zero
from ballbeam.models.spec import RigSpec

__all__ = ["Chain", "IDEAL", "ChainConstants", "ChainState", "ChainSteps", "chain_steps", "SCALAR", "NUMPY",
           "SignalChain", "CommandConditioner", "BatchChain", "noise_tracks"]


@dataclass(frozen=True)
class Chain:
    """Which elements of the rig's signal chain are simulated (all on: the rig as built)."""

    dac: bool = True               #: 12-bit board output (Table F.3)
    command_limit: bool = True     #: +-4.8 V board command limit (App. F.4.2)
    command_filter: bool = True    #: first-order command low-pass (App. F.4.2)
    amplifier_limit: bool = True   #: the UPM-2405's 24 V rail (Table F.2)
    friction: bool = True          #: the motor's Coulomb friction, i.e. its dead zone (Table 6.2)
    inductance: bool = True        #: armature inductance (Table C.1)
    sensor_filter: bool = True     #: the position sensor's analog low-pass (Fig. 6.2)
    adc: bool = True               #: 14-bit analog input (Table F.3)
    encoder: bool = True           #: encoder quantisation, 400000 counts/rev (Sec. 6.1.2)
    noise: bool = True             #: position and input noise at spec.noise levels
    delay_s: float = 0.0           #: computation delay between sampling and output (s)
    physics_dt_s: float | None = None  #: physics step of the twin and nonlinear plants (s); None: the default

    def describe(self) -> dict:
        return asdict(self)


#: A chain with every element off: the controller sees the true state, exactly.
IDEAL = Chain(dac=False, command_limit=False, command_filter=False, amplifier_limit=False, friction=False,
              inductance=False, sensor_filter=False, adc=False, encoder=False, noise=False)


@dataclass(frozen=True)
class ChainConstants:
    """Every number of the signal chain at one control period, for the elements of a :class:`Chain`.

    An element switched off has its neutral value: a filter coefficient 0, a limit inf;
    the converters and the encoder say whether they quantise (``adc``, ``dac``, ``encoder``).
    """

    length_m: float            #: beam length L (the sensor's span)
    sensor_gain_V: float       #: sensor amplifier gain x supply: volts for the whole span
    sensor_alpha: float        #: sensor low-pass coefficient at dt (0: off)
    adc: bool
    ai_range_V: float
    ai_lsb_V: float
    ai_top: int                #: the analog input's top code
    encoder: bool
    counts_per_rad: float
    rad_per_count: float
    command_limit_V: float     #: board command limit (inf: off)
    command_alpha: float       #: command low-pass coefficient at dt (0: off)
    dac: bool
    ao_range_V: float
    ao_lsb_V: float
    ao_top: int                #: the analog output's top code
    amplifier_gain: float
    amplifier_max_V: float     #: the amplifier's rail (inf: off)
    position_noise_V: float    #: std of the sensor noise at the analog input (0: off)
    angle_noise_rad: float
    input_noise_V: float       #: std of the noise on the motor voltage (0: off)
    sensor_centre: float = 0.5  #: the sensor's reading at the beam's centre, a fraction of sensor_gain_V

    def with_resolution(self, spec: RigSpec, dac_bits, adc_bits, counts_per_rev) -> "ChainConstants":
        """These constants with the converters' bits and the encoder's counts per revolution given
        (ints, or numpy arrays of them, one per simulation); the converters' ranges stay the spec's.
        The robustness study's ``quantisation`` family and the Gymnasium randomisation use it, for the
        chain and its calibration alike (software calibrated for the coarser resolution)."""
        e = spec.electronics
        return replace(self, ao_lsb_V=2 * e.board_ao_range_V / 2.0 ** dac_bits, ao_top=2 ** (dac_bits - 1) - 1,
                       ai_lsb_V=2 * e.board_ai_range_V / 2.0 ** adc_bits, ai_top=2 ** (adc_bits - 1) - 1,
                       counts_per_rad=counts_per_rev / (2 * np.pi), rad_per_count=2.0 * np.pi / counts_per_rev)

    @classmethod
    def from_spec(cls, spec: RigSpec, dt_s: float, chain: Chain = Chain()) -> "ChainConstants":
        e, nz = spec.electronics, spec.noise
        L = spec.beam.length_m
        gain = e.sensor_amplifier_gain * e.sensor_supply_V
        cpr = spec.counts_per_rev
        noise = chain.noise
        return cls(
            length_m=L, sensor_gain_V=gain, sensor_centre=e.sensor_centre_fraction,
            sensor_alpha=first_order_alpha(e.sensor_filter_cutoff_Hz, dt_s) if chain.sensor_filter else 0.0,
            adc=chain.adc, ai_range_V=e.board_ai_range_V, ai_lsb_V=2 * e.board_ai_range_V / (1 << e.board_ai_bits),
            ai_top=(1 << (e.board_ai_bits - 1)) - 1,
            encoder=chain.encoder, counts_per_rad=cpr / (2 * math.pi), rad_per_count=2.0 * math.pi / cpr,
            command_limit_V=e.board_command_limit_V if chain.command_limit else math.inf,
            command_alpha=first_order_alpha(e.command_filter_cutoff_Hz, dt_s) if chain.command_filter else 0.0,
            dac=chain.dac, ao_range_V=e.board_ao_range_V, ao_lsb_V=2 * e.board_ao_range_V / (1 << e.board_ao_bits),
            ao_top=(1 << (e.board_ao_bits - 1)) - 1,
            amplifier_gain=e.amplifier_gain,
            amplifier_max_V=e.amplifier_max_V if chain.amplifier_limit else math.inf,
            position_noise_V=nz.position_std_m * gain / L if noise else 0.0,
            angle_noise_rad=nz.angle_std_rad if noise else 0.0,
            input_noise_V=nz.input_std_V if noise else 0.0)

    def calibrate(self, counts, ai_V):
        """(ball position m, beam angle rad) from (encoder counts, analog-input volts):
        :func:`ballbeam.models.convert.calibrate` on these constants, for floats or arrays alike."""
        return calibrate(self.length_m, self.sensor_gain_V, self.sensor_centre, self.rad_per_count, counts, ai_V)


class _Scalar:
    """The chain's primitive operations on plain floats (the 1 kHz loop)."""

    floor = staticmethod(math.floor)

    @staticmethod
    def clip(v: float, limit: float) -> float:
        return limit if v > limit else (-limit if v < -limit else v)

    #: ``clip``, and NaN -> 0: :func:`ballbeam.models.convert.clip`, the hardware bridge's
    limit = staticmethod(clip_nan_to_zero)

    @staticmethod
    def quantise(v: float, range_V: float, lsb_V: float, top: int) -> float:
        """A converter: ``min(floor(clip(v) / lsb + 0.5), top) lsb``."""
        v = range_V if v > range_V else (-range_V if v < -range_V else v)
        code = math.floor(v / lsb_V + 0.5)
        return (top if code > top else code) * lsb_V


class _Numpy:
    """The same operations on numpy arrays, one element per simulation (a batch)."""

    floor = staticmethod(np.floor)

    @staticmethod
    def clip(v, limit):
        return np.minimum(np.maximum(v, -limit), limit)

    @staticmethod
    def limit(v, limit):
        b = np.minimum(np.maximum(v, -limit), limit)
        np.copyto(b, 0.0, where=b != b)
        return b

    @staticmethod
    def quantise(v, range_V, lsb_V, top):
        out = np.maximum(v, -range_V)
        np.minimum(out, range_V, out=out)
        out /= lsb_V
        out += 0.5
        np.floor(out, out=out)
        np.minimum(out, top, out=out)
        out *= lsb_V
        return out


#: The backends of :func:`chain_steps`: plain floats, and numpy arrays over a batch.
SCALAR = _Scalar()
NUMPY = _Numpy()


class ChainState:
    """The chain's state: the sensor filter's output ``v_sen`` (V), the command filter's ``cmd`` (board V)
    and the angle the encoder was zeroed at, ``theta_start`` (rad); floats, or arrays over a batch."""

    __slots__ = ("v_sen", "cmd", "theta_start")

    def __init__(self, v_sen=0.0, cmd=0.0, theta_start=0.0):
        self.v_sen, self.cmd, self.theta_start = v_sen, cmd, theta_start


class ChainSteps(NamedTuple):
    """The chain's arithmetic on one backend, constants and state (:func:`chain_steps`)."""

    #: (x_m, theta_rad, position_noise_V, angle_noise_rad) -> (counts, ai_V); the sensor filter advances
    sense: Callable
    calibrate: Callable   #: (counts, ai_V) -> (x_m, theta_rad)
    condition: Callable   #: (board_V) -> board_V, limited and low-passed; the command filter advances
    actuate: Callable     #: (board_V) -> (board output V after the DAC, motor V after the amplifier)
    sensor_V: Callable    #: (x_m) -> the position sensor's volts for a ball at x_m (noise-free, unfiltered)


def chain_steps(xp, c: ChainConstants, st: ChainState, sensor_gain_factor=1.0) -> ChainSteps:
    """The signal chain of ``c`` on the backend ``xp`` (:data:`SCALAR` or :data:`NUMPY`), its state in ``st``.

    ``sensor_gain_factor``: the plant's position sensor relative to the nominal one (a float, or one
    per simulation); the calibration keeps the nominal gain (``c.sensor_gain_V``), and the noise is the
    caller's (the nominal sensor's). The constants are read once, here: each step is a closure over
    them, so the 1 kHz loop pays no attribute lookups for them. This is the one place of the chain's
    arithmetic: a new element of the chain goes here (and its numbers into :class:`ChainConstants`),
    and reaches the twin, the batch studies, the gym and the rig's loop alike (the rig's safety layer
    holds these steps on floats: :mod:`ballbeam.hardware.safety`).
    """
    L, centre, gain_V = c.length_m, c.sensor_centre, c.sensor_gain_V * sensor_gain_factor
    a_sen, b_sen = c.sensor_alpha, 1.0 - c.sensor_alpha
    adc, ai_range, ai_lsb, ai_top = c.adc, c.ai_range_V, c.ai_lsb_V, c.ai_top
    encoder, per_rad = c.encoder, c.counts_per_rad
    lim, a_cmd, b_cmd = c.command_limit_V, c.command_alpha, 1.0 - c.command_alpha
    dac, ao_range, ao_lsb, ao_top = c.dac, c.ao_range_V, c.ao_lsb_V, c.ao_top
    amp, amp_max = c.amplifier_gain, c.amplifier_max_V
    floor, clip, limit, quantise = xp.floor, xp.clip, xp.limit, xp.quantise

    def sensor_V(x_m):
        return gain_V * (centre - x_m / L)

    def sense(x_m, theta_rad, position_noise_V, angle_noise_rad):
        vs = st.v_sen = a_sen * st.v_sen + b_sen * (sensor_V(x_m) + position_noise_V)
        if adc:
            vs = quantise(vs, ai_range, ai_lsb, ai_top)
        counts = (theta_rad - st.theta_start + angle_noise_rad) * per_rad
        if encoder:
            counts = floor(counts + 0.5)
        return counts, vs

    def condition(board_V):
        b = st.cmd = a_cmd * st.cmd + b_cmd * limit(board_V, lim)
        return b

    def actuate(board_V):
        b = quantise(board_V, ao_range, ao_lsb, ao_top) if dac else board_V
        return b, clip(b * amp, amp_max)

    return ChainSteps(sense, partial(calibrate, L, c.sensor_gain_V, centre, c.rad_per_count), condition, actuate,
                      sensor_V)


class CommandConditioner(ChainState):
    """Board command limit and first-order low-pass on the command (App. F.4.2): the chain's
    ``condition`` step on floats (:func:`chain_steps`).

    ``__call__(board_V)`` returns the conditioned board voltage; NaN becomes 0 V.
    """

    __slots__ = ("limit_V", "alpha", "_condition")

    def __init__(self, spec: RigSpec, dt_s: float, *, limit: bool = True, low_pass: bool = True):
        self._setup(ChainConstants.from_spec(spec, dt_s, Chain(command_limit=limit, command_filter=low_pass)))

    @classmethod
    def from_constants(cls, c: ChainConstants) -> "CommandConditioner":
        self = cls.__new__(cls)
        self._setup(c)
        return self

    def _setup(self, c: ChainConstants) -> None:
        ChainState.__init__(self)
        self.limit_V = c.command_limit_V
        self.alpha = c.command_alpha
        self._condition = chain_steps(SCALAR, c, self).condition

    @property
    def state(self) -> float:
        """The filter's output now (board V)."""
        return self.cmd

    def reset(self) -> None:
        self.cmd = 0.0

    def __call__(self, board_V: float) -> float:
        return self._condition(board_V)


def noise_tracks(c: ChainConstants, n: int, seed: int):
    """The noise of ``n`` samples drawn from ``seed``, one array at a time, in the order drawn: the position
    sensor's at the analog input (V), the encoder angle's (rad), the motor input's (V). One rig's draws:
    :class:`SignalChain` holds them as lists for its 1 kHz loop (each array converted and freed before the
    next is drawn), the gym's batch twin as rows of arrays (each sub-env the single env's noise)."""
    rng = np.random.default_rng(seed)
    for std in (c.position_noise_V, c.angle_noise_rad, c.input_noise_V):
        yield rng.standard_normal(n) * std


class SignalChain(ChainState):
    """Plant truth -> board readings, and board output -> motor voltage, one sample at a time
    (:func:`chain_steps` on floats), with the noise of every sample drawn up front.

    The command path's state is this chain's too: :attr:`steps` ``.condition`` is the rig's
    command limit and low-pass (:func:`ballbeam.control.closed_loop.period` steps them all).

    Parameters
    ----------
    spec : RigSpec
    dt_s : float
        Control period (the sensor filter is discretised at it).
    n : int
        Number of samples to pre-draw noise for.
    seed : int
    dac, amplifier_limit, sensor_filter, adc, encoder, noise : bool
        Which elements are on.
    """

    def __init__(self, spec: RigSpec, dt_s: float, n: int, seed: int = 0, *, dac: bool = True,
                 amplifier_limit: bool = True, sensor_filter: bool = True, adc: bool = True,
                 encoder: bool = True, noise: bool = True):
        c = ChainConstants.from_spec(spec, dt_s, Chain(dac=dac, amplifier_limit=amplifier_limit,
                                                       sensor_filter=sensor_filter, adc=adc, encoder=encoder,
                                                       noise=noise))
        self._setup(c, n, seed)

    @classmethod
    def from_constants(cls, c: ChainConstants, n: int, seed: int = 0, *,
                       sensor_gain_factor: float = 1.0) -> "SignalChain":
        """The chain of ``c`` (its converters, filters, encoder and noise levels), noise for ``n`` samples;
        ``sensor_gain_factor``: the plant's position sensor relative to the nominal one (:func:`chain_steps`)."""
        self = cls.__new__(cls)
        self._setup(c, n, seed, sensor_gain_factor)
        return self

    def _setup(self, c: ChainConstants, n: int, seed: int, sensor_gain_factor: float = 1.0) -> None:
        ChainState.__init__(self)
        self.constants = c
        self.steps = chain_steps(SCALAR, c, self, sensor_gain_factor)
        if c.position_noise_V or c.angle_noise_rad or c.input_noise_V:
            self._pos_noise, self._ang_noise, self._in_noise = [a.tolist() for a in noise_tracks(c, n, seed)]
        else:
            self._pos_noise = self._ang_noise = self._in_noise = [0.0] * n
        self.n = n
        self.k = 0

    def reset(self, x0_m: float = 0.0, theta0_rad: float = 0.0) -> None:
        """Start: the sensor filter settled at the ball's position, the command filter at 0 V, the encoder
        at zero (where the beam is now, Sec. 6.1.2), the noise at its first sample."""
        self.k = 0
        self.v_sen = self.steps.sensor_V(x0_m)
        self.cmd = 0.0
        self.theta_start = theta0_rad

    def sense(self, x_m: float, theta_rad: float) -> tuple[int, float]:
        """(encoder counts, analog-input volts) for the true position and angle; advances the sample."""
        k = self.k
        self.k = k + 1
        return self.steps.sense(x_m, theta_rad, self._pos_noise[k], self._ang_noise[k])

    def actuate(self, board_V: float) -> tuple[float, float]:
        """(board output after the converter, motor voltage) for a board command."""
        return self.steps.actuate(board_V)

    def input_noise(self) -> float:
        """The input noise (V) of the sample :meth:`sense` read last."""
        return self._in_noise[self.k - 1]

    @property
    def input_noise_V(self) -> list[float]:
        """The input noise of every sample (V), as drawn at construction."""
        return self._in_noise

    @property
    def position_noise_V(self) -> list[float]:
        """The position sensor's noise of every sample at the analog input (V), as drawn at construction."""
        return self._pos_noise

    @property
    def angle_noise_rad(self) -> list[float]:
        """The angle noise of every sample (rad), as drawn at construction."""
        return self._ang_noise


class BatchChain(ChainState):
    """The signal chain of ``nsim`` simulations (:func:`chain_steps` on numpy arrays, one element per
    simulation), with noise drawn period by period from ``rng``.

    Parameters
    ----------
    constants : ChainConstants
        Its arrays (``with_resolution``) give each simulation its own converters and encoder.
    nsim : int
    rng : numpy.random.Generator
        Draws the position noise in :meth:`position_noise` and the input noise in :meth:`input_noise`
        (anything with ``standard_normal(n)``); the encoder has no noise here.
    sensor_gain_factor : float or (nsim,) array
        Each simulation's sensor gain relative to the nominal one (its calibration keeps the
        nominal); the noise is the nominal sensor's.
    """

    def __init__(self, constants: ChainConstants, nsim: int, rng: np.random.Generator, sensor_gain_factor=1.0):
        ChainState.__init__(self)
        self.c = constants
        self.nsim = int(nsim)
        self.rng = rng
        self.steps = chain_steps(NUMPY, constants, self, np.asarray(sensor_gain_factor, dtype=float))
        self.reset()

    def reset(self, x0_m=0.0) -> None:
        """The sensor filter settled at ``x0_m``, the command filter at 0 V, the encoder at zero."""
        self.v_sen = self.steps.sensor_V(x0_m) * np.ones(self.nsim)
        self.cmd = np.zeros(self.nsim)
        self.theta_start = 0.0

    def position_noise(self) -> np.ndarray | float:
        """The position sensor's noise at the analog input of this period (V)."""
        c = self.c
        return self.rng.standard_normal(self.nsim) * c.position_noise_V if c.position_noise_V else 0.0

    def input_noise(self) -> np.ndarray | float:
        """The noise on the motor voltage of this period (V)."""
        c = self.c
        return self.rng.standard_normal(self.nsim) * c.input_noise_V if c.input_noise_V else 0.0
