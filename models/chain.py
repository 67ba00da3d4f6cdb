"""The rig's signal chain between the plant and the board: its constants once, two evaluators.

:class:`ChainConstants` holds every number of the chain (converter steps and top codes,
the first-order filter coefficients, the sensor's volts per metre, the encoder's counts per
radian, the amplifier's gain and rail, the noise levels), derived once from the spec and
the control period. Two thin evaluators do the same arithmetic on them:

- :class:`SignalChain` and :class:`CommandConditioner`: plain floats, one sample at a time,
  for the 1 kHz loop (the twin's, the virtual board's, the rig's command path);
- :class:`BatchChain`: numpy arrays, one column per simulation (Monte Carlo).

The arithmetic each does: ADC/DAC = clip to the range, round to the nearest code, clamp at
the top code (a converter of b bits has codes -2^(b-1) .. 2^(b-1)-1); filters
``y = a y + (1 - a) u`` with ``a`` from :func:`~ballbeam.models.convert.first_order_alpha`;
position sensor ``v = gain (c - x / L)`` with ``c`` the spec's
``electronics.sensor_centre_fraction`` (the thesis' divider, eq. 6.1: 1/2; the BB01: 0, so
``x = -L/gain v``, config_bb.m's K_BS); encoder ``round(theta counts/rad)``;
amplifier ``clip(b gain, rail)``. Calibration back to metres and radians is
:mod:`ballbeam.models.convert` (:meth:`ChainConstants.calibrate` writes it with the
constants hoisted).

:class:`Chain` says which elements are on; noise is pre-drawn from one seed so a run is
reproducible bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ballbeam.models.convert import first_order_alpha
from ballbeam.models.spec import RigSpec

__all__ = ["Chain", "IDEAL", "ChainConstants", "SignalChain", "CommandConditioner", "BatchChain"]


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
        """(ball position m, beam angle rad) from (encoder counts, analog-input volts): the
        calibration of :mod:`ballbeam.models.convert`, for floats or arrays alike."""
        return self.length_m * (self.sensor_centre - ai_V / self.sensor_gain_V), counts * self.rad_per_count


class CommandConditioner:
    """Board command limit and first-order low-pass on the command (App. F.4.2).

    ``__call__(board_V)`` returns the conditioned board voltage; NaN becomes 0 V.
    """

    def __init__(self, spec: RigSpec, dt_s: float, *, limit: bool = True, low_pass: bool = True):
        self._setup(ChainConstants.from_spec(spec, dt_s, Chain(command_limit=limit, command_filter=low_pass)))

    @classmethod
    def from_constants(cls, c: ChainConstants) -> "CommandConditioner":
        self = cls.__new__(cls)
        self._setup(c)
        return self

    def _setup(self, c: ChainConstants) -> None:
        self.limit_V = c.command_limit_V
        self.alpha = c.command_alpha
        self.state = 0.0

    def reset(self) -> None:
        self.state = 0.0

    def __call__(self, board_V: float) -> float:
        lim = self.limit_V
        b = lim if board_V > lim else (-lim if board_V < -lim else board_V)
        if b != b:
            b = 0.0
        a = self.alpha
        self.state = a * self.state + (1.0 - a) * b
        return self.state


class SignalChain:
    """Plant truth -> board readings, and board output -> motor voltage.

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
    def from_constants(cls, c: ChainConstants, n: int, seed: int = 0) -> "SignalChain":
        """The chain of ``c`` (its converters, filter, encoder and noise levels), noise for ``n`` samples."""
        self = cls.__new__(cls)
        self._setup(c, n, seed)
        return self

    def _setup(self, c: ChainConstants, n: int, seed: int) -> None:
        noise = bool(c.position_noise_V or c.angle_noise_rad or c.input_noise_V)
        self.constants = c
        self.L = c.length_m
        self.gain_s = c.sensor_gain_V
        self.centre = c.sensor_centre
        self.amp = c.amplifier_gain
        self.amp_max = c.amplifier_max_V
        self.ao_lsb, self.ai_lsb = c.ao_lsb_V, c.ai_lsb_V
        self.ao_rng, self.ai_rng = c.ao_range_V, c.ai_range_V
        self.ao_top, self.ai_top = c.ao_top, c.ai_top
        self.a_sen = c.sensor_alpha
        self.counts_per_rad = c.counts_per_rad
        self.dac, self.adc, self.encoder = c.dac, c.adc, c.encoder
        rng = np.random.default_rng(seed)
        if noise:
            self._pos_noise = (rng.standard_normal(n) * c.position_noise_V).tolist()
            self._ang_noise = (rng.standard_normal(n) * c.angle_noise_rad).tolist()
            self._in_noise = (rng.standard_normal(n) * c.input_noise_V).tolist()
        else:
            self._pos_noise = self._ang_noise = self._in_noise = [0.0] * n
        self.n = n
        self.k = 0
        self.v_sen = 0.0
        self.theta_start = 0.0

    def reset(self, x0_m: float = 0.0, theta0_rad: float = 0.0) -> None:
        """Start: the sensor filter settled at the ball's position, the encoder at zero."""
        self.k = 0
        self.v_sen = self.gain_s * (self.centre - x0_m / self.L)
        self.theta_start = theta0_rad   # the encoder reads zero at start (Sec. 6.1.2)

    def sense(self, x_m: float, theta_rad: float) -> tuple[int, float]:
        """(encoder counts, analog-input volts) for the true position and angle; advances the sample."""
        k = self.k
        self.k = k + 1
        v = self.gain_s * (self.centre - x_m / self.L) + self._pos_noise[k]
        a = self.a_sen
        vs = a * self.v_sen + (1.0 - a) * v
        self.v_sen = vs
        if self.adc:
            r = self.ai_rng
            vc = r if vs > r else (-r if vs < -r else vs)
            code = math.floor(vc / self.ai_lsb + 0.5)
            vs = (self.ai_top if code > self.ai_top else code) * self.ai_lsb
        dth = theta_rad - self.theta_start + self._ang_noise[k]
        if self.encoder:
            counts = math.floor(dth * self.counts_per_rad + 0.5)
        else:
            counts = dth * self.counts_per_rad   # an ideal encoder: fractional counts
        return counts, vs

    def actuate(self, board_V: float) -> tuple[float, float]:
        """(board output after the 12-bit converter, motor voltage) for a board command."""
        b = board_V
        if self.dac:
            r = self.ao_rng
            bc = r if b > r else (-r if b < -r else b)
            code = math.floor(bc / self.ao_lsb + 0.5)
            b = (self.ao_top if code > self.ao_top else code) * self.ao_lsb
        u = b * self.amp
        m = self.amp_max
        u = m if u > m else (-m if u < -m else u)
        return b, u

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


class BatchChain:
    """The signal chain of :class:`SignalChain` and :class:`CommandConditioner` on numpy arrays,
    one element per simulation, with noise drawn sample by sample from ``rng``.

    The same arithmetic as the scalar evaluators, written in place on buffers of the chain (no
    temporaries a tick): the arrays :meth:`sense` and :meth:`actuate` return are those buffers,
    valid until the next call.

    Parameters
    ----------
    constants : ChainConstants
    nsim : int
    rng : numpy.random.Generator
        Draws the position noise in :meth:`sense` and the input noise in :meth:`input_noise`
        (anything with ``standard_normal(n)``).
    sensor_gain_factor : float or (nsim,) array
        Each simulation's sensor gain relative to the nominal one (its calibration keeps the
        nominal); the noise is the nominal sensor's.
    """

    def __init__(self, constants: ChainConstants, nsim: int, rng: np.random.Generator, sensor_gain_factor=1.0):
        self.c = constants
        self.nsim = n = int(nsim)
        self.rng = rng
        self.gain_V = constants.sensor_gain_V * np.asarray(sensor_gain_factor, dtype=float)
        self._v, self._nz, self._ai, self._counts = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        self._b, self._bo, self._u = np.empty(n), np.empty(n), np.empty(n)
        self.reset()

    def reset(self, x0_m: float = 0.0) -> None:
        """The sensor filter settled at ``x0_m``, the command filter at 0 V, the encoder at zero."""
        c = self.c
        self.v_sen = self.gain_V * (c.sensor_centre - x0_m / c.length_m) * np.ones(self.nsim)
        self.state = np.zeros(self.nsim)

    def sense(self, x_m: np.ndarray, theta_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(encoder counts, analog-input volts) for the true positions and angles (the encoder
        zeroed at theta = 0; no angle noise)."""
        c = self.c
        v = self._v
        np.divide(x_m, c.length_m, out=v)           # gain (centre - x / L)
        np.subtract(c.sensor_centre, v, out=v)
        np.multiply(self.gain_V, v, out=v)
        if c.position_noise_V:
            v += np.multiply(self.rng.standard_normal(self.nsim), c.position_noise_V, out=self._nz)
        a = c.sensor_alpha
        vs = self.v_sen * a                          # a v_sen + (1 - a) v
        vs += np.multiply(v, 1 - a, out=v)
        self.v_sen = vs
        if c.adc:
            ai = self._ai
            _quantise(vs, c.ai_range_V, c.ai_lsb_V, c.ai_top, ai)
            vs = ai
        counts = np.multiply(theta_rad, c.counts_per_rad, out=self._counts)
        if c.encoder:
            counts += 0.5
            np.floor(counts, out=counts)
        return counts, vs

    def condition(self, board_V: np.ndarray) -> np.ndarray:
        """The command limit and low-pass (:class:`CommandConditioner`); NaN becomes 0 V."""
        c = self.c
        b = self._b
        np.maximum(board_V, -c.command_limit_V, out=b)   # clip
        np.minimum(b, c.command_limit_V, out=b)
        np.copyto(b, 0.0, where=b != b)
        a = c.command_alpha
        st = self.state * a                              # a state + (1 - a) b
        st += np.multiply(b, 1 - a, out=b)
        self.state = st
        return st

    def actuate(self, board_V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(board output after the converter, motor voltage) for board commands."""
        c = self.c
        b = board_V
        if c.dac:
            b = _quantise(b, c.ao_range_V, c.ao_lsb_V, c.ao_top, self._bo)
        u = np.multiply(b, c.amplifier_gain, out=self._u)
        np.maximum(u, -c.amplifier_max_V, out=u)
        np.minimum(u, c.amplifier_max_V, out=u)
        return b, u

    def input_noise(self) -> np.ndarray | float:
        """The noise on the motor voltage of this sample (V)."""
        c = self.c
        return self.rng.standard_normal(self.nsim) * c.input_noise_V if c.input_noise_V else 0.0


def _quantise(v, range_V, lsb_V, top, out):
    """A converter: clip to the range, round to the nearest code, clamp at the top code, back to volts
    (``min(floor(clip(v) / lsb + 0.5), top) lsb``), into ``out``."""
    np.maximum(v, -range_V, out=out)
    np.minimum(out, range_V, out=out)
    out /= lsb_V
    out += 0.5
    np.floor(out, out=out)
    np.minimum(out, top, out=out)
    out *= lsb_V
    return out
