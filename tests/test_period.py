"""The closed-loop period, once (control/closed_loop.py over models/chain.py's steps): its two backends
agree bit for bit, its calibration is the rig's, and its steps do what the chain's elements are.

Reference numbers: "closed form" (derived here), "Table F.3" (the converters' bits), "eq. 6.1-6.2"
(the position sensor and its calibration).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballbeam.control.closed_loop import period
from ballbeam.models import convert
from ballbeam.models.chain import (IDEAL, NUMPY, SCALAR, BatchChain, Chain, ChainConstants, ChainState,
                                   CommandConditioner, SignalChain, chain_steps)
from ballbeam.models.spec import load_spec

DT = 1e-3


def _pd(x, th, r):
    """A controller that reaches the limits: 120 V/m of error, 30 V/rad of angle."""
    return 120.0 * (r - x) - 30.0 * th


@pytest.mark.parametrize("name", ["thesis", "bb01"])
def test_scalar_and_numpy_periods_agree_bit_for_bit(name):
    """One period's seven columns over 400 periods, on random states, noise and references: each
    simulation of the numpy period is the float period of its own chain (its converters' and encoder's
    resolution, its sensor gain), number for number."""
    spec = load_spec(name)
    dt = 1.0 / spec.sampling.control_rate_Hz
    n, T = 5, 400
    rng = np.random.default_rng(11)
    base = ChainConstants.from_spec(spec, dt, Chain())
    dac = np.array([12, 10, 8, 12, 14])
    adc = np.array([14, 12, 10, 9, 16])
    cpr = np.array([spec.counts_per_rev, 4096, 1000, 2 ** 15, 360])
    gain = np.array([1.0, 1.05, 0.95, 1.0, 1.2])
    consts = base.with_resolution(spec, dac, adc, cpr)
    x = rng.uniform(-0.3, 0.3, (T, n))
    th = rng.uniform(-0.5, 0.5, (T, n))
    pn = rng.standard_normal((T, n)) * 0.05
    an = rng.standard_normal((T, n)) * 1e-3
    ref = rng.uniform(-0.2, 0.2, (T, n))
    exc = rng.standard_normal((T, n)) * 2.0
    exc[7] = np.nan                      # a NaN command goes out as 0 V on both
    st = ChainState(np.zeros(n), np.zeros(n), 0.01)
    batch = period(chain_steps(NUMPY, consts, st, gain), _pd, base.amplifier_gain).run
    scalars = []
    for i in range(n):
        ci = base.with_resolution(spec, int(dac[i]), int(adc[i]), int(cpr[i]))
        si = ChainState(0.0, 0.0, 0.01)
        scalars.append(period(chain_steps(SCALAR, ci, si, float(gain[i])), _pd, base.amplifier_gain).run)
    clipped = 0
    for k in range(T):
        cols = batch(x[k], th[k], pn[k], an[k], ref[k], exc[k])
        for i in range(n):
            one = scalars[i](float(x[k, i]), float(th[k, i]), float(pn[k, i]), float(an[k, i]), float(ref[k, i]),
                             float(exc[k, i]))
            got = [float(c[i]) for c in cols]
            assert np.array_equal(got, [float(v) for v in one], equal_nan=True), (k, i, got, one)
        clipped += int(np.sum(np.abs(cols[4] / base.amplifier_gain) > base.command_limit_V))
    assert clipped > 0                   # the command limit was reached: the comparison covers it
    assert np.isnan(exc[7]).all() and not np.isnan(cols[5]).any()


def test_the_calibration_is_the_rigs():
    """The chain's calibrate step, ChainConstants.calibrate and the hardware bridge's conversions are
    one formula (models.convert.calibrate): the same numbers, bit for bit, on both rigs."""
    from ballbeam.hardware import calibration as hw

    rng = np.random.default_rng(3)
    for name in ("thesis", "bb01"):
        spec = load_spec(name)
        c = ChainConstants.from_spec(spec, DT, Chain())
        cal = hw.calibration_from_spec(spec)
        steps = chain_steps(SCALAR, c, ChainState())
        for counts, ai in zip(rng.integers(-40000, 40000, 50).tolist(), rng.uniform(-10, 10, 50).tolist()):
            x, th = steps.calibrate(counts, ai)
            assert (x, th) == c.calibrate(counts, ai)
            assert x == hw.volts_to_x_m(cal, ai) and th == hw.counts_to_theta_rad(cal, counts)
        # closed form (eq. 6.2): the sensor's mid-beam reading is x = 0, its span's ends x = -+L/2 (thesis)
        L = spec.beam.length_m
        assert c.calibrate(0, c.sensor_centre * c.sensor_gain_V)[0] == pytest.approx(0.0, abs=1e-15)
        assert c.calibrate(0, (c.sensor_centre + 0.5) * c.sensor_gain_V)[0] == pytest.approx(-L / 2, rel=1e-12)


class _PD:
    """:func:`_pd` as a runtime controller (``reset``, ``step``, ``dt_s``)."""

    def __init__(self, dt_s):
        self.dt_s = dt_s

    def reset(self):
        pass

    def step(self, x_m, theta_rad, reference_m):
        return _pd(x_m, theta_rad, reference_m)


def _scripted_board(readings):
    """A board that serves ``readings`` (counts, volts), one a period, and keeps what is written, as written."""
    from ballbeam.hardware.board import Board

    class Scripted(Board):
        name = "scripted"
        real_hardware = False

        def __init__(self):
            self.k, self.writes, self._open = 0, [], False

        def open(self):
            self._open = True

        def read(self):
            self.k += 1
            return readings[self.k - 1]

        def write(self, board_V):
            self.writes.append(board_V)

        def close(self):
            self._open = False

        def zero_encoder(self, counts=0):
            pass

    return Scripted()


def _rig_readings(spec, dt, n, seed):
    """``n`` periods of (counts, analog-input volts) a rig could read, within its limits: the ball within half
    its travel, the measured angle within half its limit, the encoder moving less than it can in a period."""
    from ballbeam.hardware.calibration import encoder_step_limit_counts

    c = ChainConstants.from_spec(spec, dt, Chain())
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.5, 0.5, n) * spec.limits.ball_travel_m
    top = int(0.5 * spec.measured_angle_limit_rad * c.counts_per_rad)
    step = encoder_step_limit_counts(spec, dt) - 1
    counts = np.clip(np.cumsum(rng.integers(-step, step + 1, n)), -top, top)
    return [(int(k), float(c.sensor_gain_V * (c.sensor_centre - xi / c.length_m))) for k, xi in zip(counts, x)]


@pytest.mark.parametrize("name, encoder_sign, low_pass", [("thesis", 1, True), ("thesis", -1, False), ("bb01", 1, True)])
def test_the_rig_loop_and_the_ticker_are_the_period(name, encoder_sign, low_pass):
    """The hardware's period (hardware/period.py, run by ``run_loop`` and by the ``Ticker``) is the closed-loop
    period's ``decide`` (calibrate, control, condition) on the twin's chain steps, number for number: the
    log's x, theta and command are ``decide``'s of the board's readings (the counts times the encoder's sign),
    and the board gets the wiring's polarity times ``decide``'s board volts (both rigs wired -1: the sign is
    exercised). The soft start is off: it is the rig's own (hardware/safety.py)."""
    from ballbeam.hardware.loop import LoopOptions, run_loop
    from ballbeam.hardware.tick import Ticker

    spec = load_spec(name)
    dt = 1.0 / spec.sampling.control_rate_Hz
    n = 300
    reads = _rig_readings(spec, dt, n, seed=7)
    rng = np.random.default_rng(8)
    ref = rng.uniform(-0.5, 0.5, n) * spec.limits.ball_travel_m
    exc = rng.standard_normal(n) * 2.0
    pol = int(spec.motor_friction.polarity)
    assert pol == -1
    opts = LoopOptions(realtime=False, ramp_s=0.0, low_pass=low_pass, handle_signals=False, encoder_sign=encoder_sign,
                       watchdog_timeout_s=0.0)

    def expected():
        c = ChainConstants.from_spec(spec, dt, Chain(command_filter=low_pass))
        decide = period(chain_steps(SCALAR, c, ChainState()), _pd, c.amplifier_gain).decide
        return [decide(encoder_sign * k, v, float(r), float(e)) for (k, v), r, e in zip(reads, ref, exc)]

    want = expected()
    board = _scripted_board(reads)
    r = run_loop(board, _PD(dt), spec, ref, exc, opts)
    assert r.stop_reason == "completed" and r.samples == n
    d = r.data
    limited = 0
    for k, (x, th, u, b) in enumerate(want):
        assert (d["x"][k], d["theta"][k], d["command_V"][k]) == (x, th, u), k
        assert d["board_V"][k] == pol * b == board.writes[k + 1], k      # writes[0]: the start's 0 V
        limited += abs(u / spec.electronics.amplifier_gain) > spec.electronics.board_command_limit_V
    assert limited > 0                   # the command limit was reached: the comparison covers it

    want = expected()                    # a fresh chain state for the ticker
    board = _scripted_board(reads)
    t = Ticker(board, spec, dt, opts)
    t.start(zero_encoder=False)
    for k, (x, th, u, b) in enumerate(want):
        s = t.tick()
        assert s.ok and (s.x_m, s.theta_rad) == (x, th), k
        assert _pd(s.x_m, s.theta_rad, ref[k]) + exc[k] == u
        assert t.send(u, float(ref[k])) == pol * b, k
    assert t.close() == []


def test_the_converters_and_the_encoder_by_closed_form():
    """ADC and DAC (Table F.3: 14 and 12 bits; the Q4's +-10 V ranges): a reading is a whole number of steps within
    half a step of the input, clamped at the top code; the encoder rounds to whole counts from its zero."""
    spec = load_spec()
    c = ChainConstants.from_spec(spec, DT, Chain(noise=False, sensor_filter=False))
    assert c.ai_lsb_V == 20.0 / 2 ** 14 and c.ao_lsb_V == 20.0 / 2 ** 12
    st = ChainState()
    steps = chain_steps(SCALAR, c, st)
    L, g = c.length_m, c.sensor_gain_V
    for x in np.linspace(-0.35, 0.35, 41):
        counts, v = steps.sense(float(x), 0.0, 0.0, 0.0)
        exact = g * (c.sensor_centre - x / L)          # eq. 6.1, no filter, no noise
        assert abs(v - exact) <= c.ai_lsb_V / 2 + 1e-15
        assert v / c.ai_lsb_V == round(v / c.ai_lsb_V)
    for b in (-20.0, -3.3, 0.0, 1e-4, 4.9, 9.999, 20.0):
        out, motor = steps.actuate(b)
        assert out / c.ao_lsb_V == round(out / c.ao_lsb_V)
        assert out <= c.ao_top * c.ao_lsb_V and out >= -(c.ao_top + 1) * c.ao_lsb_V
        if abs(b) < 10.0 - c.ao_lsb_V:
            assert abs(out - b) <= c.ao_lsb_V / 2
        assert motor == max(-c.amplifier_max_V, min(c.amplifier_max_V, out * c.amplifier_gain))
    st.theta_start = 0.2
    rad = 2 * math.pi / spec.counts_per_rev
    assert steps.sense(0.0, 0.2 + 2.4 * rad, 0.0, 0.0)[0] == 2
    assert steps.sense(0.0, 0.2 - 2.6 * rad, 0.0, 0.0)[0] == -3


def test_the_filters_are_first_order_at_their_corners():
    """A step through the sensor filter and the command low-pass: ``y_k = 1 - a^k`` with ``a`` =
    exp(-2 pi fc dt), the ZOH-exact pole of each corner (closed form)."""
    spec = load_spec()
    e = spec.electronics
    c = ChainConstants.from_spec(spec, DT, Chain(adc=False, noise=False, command_limit=False))
    st = ChainState(v_sen=c.sensor_gain_V * c.sensor_centre)       # settled at x = 0
    steps = chain_steps(SCALAR, c, st)
    a_s = math.exp(-2 * math.pi * e.sensor_filter_cutoff_Hz * DT)
    a_c = math.exp(-2 * math.pi * e.command_filter_cutoff_Hz * DT)
    x1 = 0.1
    v0, v1 = c.sensor_gain_V * c.sensor_centre, c.sensor_gain_V * (c.sensor_centre - x1 / c.length_m)
    for k in range(1, 30):
        v = steps.sense(x1, 0.0, 0.0, 0.0)[1]
        assert (v - v0) / (v1 - v0) == pytest.approx(1 - a_s ** k, rel=1e-9)
        assert steps.condition(1.0) == pytest.approx(1 - a_c ** k, rel=1e-9)


def test_the_evaluators_are_the_steps():
    """SignalChain, CommandConditioner and BatchChain hold a state, its steps and the noise: stepped by
    hand they give what their methods give (the noise of a SignalChain is its pre-drawn lists)."""
    spec = load_spec()
    c = ChainConstants.from_spec(spec, DT, Chain())
    sc = SignalChain.from_constants(c, 50, seed=2)
    sc.reset(0.05, 0.01)
    st = ChainState(c.sensor_gain_V * (c.sensor_centre - 0.05 / c.length_m), 0.0, 0.01)
    steps = chain_steps(SCALAR, c, st)
    for k in range(50):
        a = sc.sense(0.05 + 0.001 * k, 0.01 - 0.0001 * k)
        b = steps.sense(0.05 + 0.001 * k, 0.01 - 0.0001 * k, sc.position_noise_V[k], sc.angle_noise_rad[k])
        assert a == b
    cc = CommandConditioner(spec, DT)
    s2 = chain_steps(SCALAR, c, ChainState())
    for u in np.linspace(-8, 8, 33).tolist() + [math.nan, 1.0]:
        assert cc(u) == s2.condition(u)
    bc = BatchChain(c, 3, np.random.default_rng(0))
    bc.reset(np.array([0.0, 0.1, -0.1]))
    assert np.array_equal(bc.v_sen, bc.steps.sensor_V(np.array([0.0, 0.1, -0.1])))
    assert bc.cmd.shape == (3,) and not bc.cmd.any()
    ideal = BatchChain(ChainConstants.from_spec(spec, DT, IDEAL), 3, np.random.default_rng(0))
    assert ideal.position_noise() == 0.0 and ideal.input_noise() == 0.0
