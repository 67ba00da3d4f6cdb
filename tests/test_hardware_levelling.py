"""The levelling before a real BB01's run (hardware/levelling.py): its law against a closed-form servo, the
safety layer's ball limit and blended soft start, the confirmation's thread, and the sign check without the
ball on the beam."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import FakeRig, Servo, install, uninstall  # noqa: E402

from ballbeam.hardware.levelling import (LevelOptions, Leveller, Placing, hold_until_level,  # noqa: E402
                                         levelling_gain_V_per_rad, levelling_offset_V)
from ballbeam.hardware.safety import SafetyLayer  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


def _servo_run(lev, theta0, K, u_true, dt, n):
    """The levelling on a first-order servo without lag, stepped exactly: theta' = K (u - u_true)."""
    th, out = theta0, []
    for _ in range(n):
        u = lev.command(th)
        out.append((th, u, lev.target_rad))
        th += K * dt * (u - u_true)
    return out


def test_the_setpoint_moves_to_level_at_its_rate_and_stays(bb01):
    dt = 0.01
    lev = Leveller(bb01, dt)
    th0 = bb01.electronics.encoder_zero_angle_rad          # at rest, -56 deg
    rows = _servo_run(lev, th0, 1.529, levelling_offset_V(bb01), dt, 600)
    targets = [t for _, _, t in rows]
    step = LevelOptions().rate_rad_s * dt
    # closed form: theta0 + (k + 1) step until it reaches 0, then 0
    n0 = math.ceil(abs(th0) / step) - 1
    for k, t in enumerate(targets):
        assert t == pytest.approx(min(0.0, th0 + (k + 1) * step), abs=1e-12)
    assert targets[n0] == 0.0 and targets[n0 - 1] < 0.0


def test_the_integral_finds_the_hold_the_rig_needs_whatever_the_models_sign(bb01):
    """The twin's weight pulls the servo the other way from the rest Quanser zeroes it at (docs/bb01.md): on a
    servo whose hold is the model's with the sign flipped, the law still levels and its integral converges to
    the true hold; the command never leaves its cap and the beam never lags the setpoint by the limit."""
    dt, K = 0.01, 1.529                      # the SRV02's K (d_model_param.m, docs/bb01.md)
    model = levelling_offset_V(bb01)
    for u_true in (model, -model):
        lev = Leveller(bb01, dt)
        rows = _servo_run(lev, bb01.electronics.encoder_zero_angle_rad, K, u_true, dt, 3000)
        assert all(abs(u) <= lev.cap_V for _, u, _ in rows) and lev.cap_V == 0.25 * bb01.motor_voltage_limit_V
        assert not lev.lagging and lev.lag_rad < LevelOptions().max_lag_rad
        assert lev.level and abs(rows[-1][0]) < 1e-9
        assert lev.hold_V == pytest.approx(u_true, abs=1e-9)
    # P alone on the model's own hold: the ramp's lag is the closed form rate / (K k) (the discrete error
    # e' = e (1 - K dt k) + rate dt is monotone); the integral only shortens it
    k = levelling_gain_V_per_rad(bb01)
    lev = Leveller(bb01, dt, LevelOptions(integral_rad_s=0.0))
    assert lev.ki_V_per_rad_s == 0.0
    _servo_run(lev, -0.9, K, model, dt, 3000)
    assert lev.lag_rad == pytest.approx(0.25 / (K * k), rel=1e-9)
    pi = Leveller(bb01, dt)
    _servo_run(pi, -0.9, K, model, dt, 3000)
    assert pi.lag_rad < lev.lag_rad


def test_the_thesis_rig_levels_without_an_integral_or_an_offset():
    spec = load_spec()
    lev = Leveller(spec, 0.001)
    from ballbeam.control.runtime import design_cascade
    assert lev.offset_V == 0.0 and lev.ki_V_per_rad_s == 0.0
    assert lev.k_V_per_rad == pytest.approx(design_cascade(spec, inner_pole_rad_s=10.0).kp_inner)


def test_a_beam_that_does_not_follow_is_lagging_and_the_hold_returns(bb01):
    dt = 0.01
    lev = Leveller(bb01, dt)
    th = bb01.electronics.encoder_zero_angle_rad
    writes = []
    r = hold_until_level(lev, lambda: th, writes.append, max_periods=10_000)   # the servo does not move
    # 15 deg behind a setpoint moving 0.25 rad/s: after 15 deg / 0.25 rad/s = 1.05 s (the period that finds it
    # writes nothing)
    assert r == "lagging" and len(writes) == math.ceil(math.radians(15) / (0.25 * dt)) - 1
    assert hold_until_level(Leveller(bb01, dt), lambda: None, writes.append, max_periods=5) == "tripped"


def test_without_the_ball_limit_every_other_check_still_trips(bb01):
    lim = bb01.lever_arm.servo_angle_limit_rad
    beyond = bb01.limits.ball_travel_m * 1.1
    sl = SafetyLayer(bb01, 0.01)
    sl.ball_limit = False
    assert sl.check(0, 0.0, beyond, 0.0) and sl.reason is None
    assert sl.check(0, 0.0, beyond, 1.01 * lim) is False and sl.reason == "beam_limit"
    sl.reset()
    assert sl.check(0, math.nan, math.nan, 0.0) is False and sl.reason == "nonfinite_measurement"
    sl.reset()
    assert sl.send(type("B", (), {"write": lambda self, v: v})(), math.nan) == 0.0 and sl.reason == "nonfinite_command"
    sl.reset()
    sl.ball_limit = True
    assert sl.check(0, 0.0, beyond, 0.0) is False and sl.reason == "ball_limit"


def test_the_soft_start_after_a_hold_blends_from_the_holds_output(bb01):
    sl = SafetyLayer(bb01, 0.01, ramp_s=0.05, low_pass=False)      # 5 periods
    v0, v = -0.37, 2.0
    sl.restart_ramp(from_V=v0)
    got = [sl.condition(v) for _ in range(7)]
    assert got == pytest.approx([v0 + (v - v0) * (i + 1) / 5 for i in range(5)] + [v, v], abs=1e-15)
    sl.restart_ramp(from_V=v0)
    assert sl.condition(50.0) <= sl.limit_V                         # clipped before the blend, within the limit
    sl.reset()                                                      # a reset ramps from 0 V again
    assert sl.condition(v) == pytest.approx(v / 5)


def _settled(p, timeout_s=10.0):
    """``p`` once its confirmation thread has answered (a test failure, not a hang, if it never does)."""
    import time
    t0 = time.monotonic()
    while p.state is None:
        assert time.monotonic() - t0 < timeout_s, "the confirmation thread never answered"
        time.sleep(0.001)
    return p


def test_the_confirmation_runs_on_its_own_thread():
    import threading
    p = Placing(None)                      # no prompt (--ball-placed): placed at once, on this thread
    p.start()
    assert p.state is True
    main = threading.get_ident()
    seen = []
    p = Placing(lambda: seen.append(threading.get_ident()))
    p.start()
    _settled(p)
    assert p.state is True and seen and seen[0] != main
    p = Placing(lambda: False)
    p.start()
    _settled(p)
    assert p.state is False and p.error is None

    def boom():
        raise EOFError("closed")
    p = Placing(boom)
    p.start()
    _settled(p)
    assert p.state is False and isinstance(p.error, EOFError)


def test_the_sign_check_does_not_need_the_ball_on_the_beam(capsys):
    """A BB01 at rest with its ball at the low end, beyond the travel limit (or a sensor with no ball): the
    sign check's pulse is not stopped by the ball limit (it was), and passes; rig check warns of the ball."""
    rig = FakeRig.card("q2_usb")
    rig.motor = Servo(-1.529 * 0.01 * 4096 / (2 * math.pi), -0.37)     # tests/test_bb01_rig.py's servo
    rig.analog_in[0] = 4.7
    install(rig)
    try:
        from ballbeam.tools.cli import main
        rc = main(["rig", "check", "--spec", "bb01", "--board", "q2_usb", "--samples", "3", "--json"])
    finally:
        uninstall()
    rep = json.loads(capsys.readouterr().out)
    assert rep["sign_check"]["result"] == "pass", rep["sign_check"]
    assert rc == 1 and any("beyond the beam's end" in w for w in rep["warnings"])
    assert rig.writes[-1] == 0.0 and rig.names()[-1] == "close"
