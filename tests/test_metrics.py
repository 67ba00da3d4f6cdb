"""Run metrics against closed forms: first- and second-order step responses, square waves, zero steps, the hold."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from ballbeam.control.metrics import (HOLD_S, METRIC_NAMES, WORST, reference_kind, reference_steps, run_metrics,
                                      settling_time, step_summary)

DT = 1e-3


def _m(t, ref, x, **kw):
    z = np.zeros_like(t)
    return run_metrics(t, ref, x, z, z, voltage_limit_V=1.0, travel_m=0.35, **kw)


def test_first_order_settling_and_rise_are_tau_ln():
    # x = r (1 - exp(-t/tau)): p % settling at tau ln(1/p); 10-90 % rise tau ln 9
    t = np.arange(0, 20, DT)
    tau, r = 1.3, 0.2
    x = r * (1 - np.exp(-t / tau))
    ref = np.full_like(t, r)
    m = _m(t, ref, x)
    assert m["settling_time_2_s"] == pytest.approx(tau * math.log(50), abs=2 * DT)
    assert m["settling_time_5_s"] == pytest.approx(tau * math.log(20), abs=2 * DT)
    assert m["settling_time_80_s"] == pytest.approx(tau * math.log(5), abs=2 * DT)
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9), abs=2 * DT)
    assert m["overshoot_percent"] == 0.0
    assert m["step_count"] == 1 and m["steps_settled_5"] == 1


def test_second_order_overshoot_and_settling_envelope():
    # wn 2, zeta 0.3: overshoot exp(-zeta pi / sqrt(1 - zeta^2)); the error peaks at t_k = k pi / wd
    zeta, wn, r = 0.3, 2.0, 0.2
    t = np.arange(0, 20, DT)
    _, y = ct.step_response(ct.tf([wn ** 2], [1, 2 * zeta * wn, wn ** 2]), T=t)
    m = _m(t, np.full_like(t, r), r * y)
    assert m["overshoot_percent"] == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-3)
    # the 5 % settling time lies between the last extremum beyond the band and the next one
    wd = wn * math.sqrt(1 - zeta ** 2)
    k = np.arange(1, 40)
    peaks = np.exp(-zeta * wn * k * math.pi / wd)           # |error| / r at the k-th extremum
    last = int(k[peaks > 0.05][-1])
    assert last * math.pi / wd < m["settling_time_5_s"] < (last + 1) * math.pi / wd
    assert m["steady_state_error_m"] == pytest.approx(0.0, abs=1e-6)


def test_settling_must_hold_before_the_end():
    t = np.arange(0, 20, DT)
    ref = np.full_like(t, 0.2)
    x = np.where(t < 19.99, 0.0, 0.2)               # reaches the reference at 19.99 s of 20 s
    assert settling_time(t, x, ref, 0.05) is None
    assert _m(t, ref, x)["steps_settled_5"] == 0
    # entering the band just over HOLD_S before the end counts, just under does not
    for t_in, settled in ((20 - HOLD_S - 0.01, True), (20 - HOLD_S + 0.01, False)):
        x = np.where(t < t_in, 0.0, 0.2)
        ts = settling_time(t, x, ref, 0.05)
        assert (ts is not None) == settled
        if settled:
            assert ts == pytest.approx(t_in, abs=DT)


def test_zero_step_has_no_settling_rise_or_overshoot():
    t = np.arange(0, 5, DT)
    z = np.zeros_like(t)
    m = _m(t, z, 1e-4 * np.sin(t))
    for k in ("settling_time_2_s", "settling_time_5_s", "settling_time_80_s", "rise_time_s", "overshoot_percent"):
        assert m[k] is None, k
    assert m["step_count"] == 0
    # averaged over the last quarter of the 5 s step (shorter than tail_s = 2 s)
    assert m["steady_state_error_m"] == pytest.approx(np.mean(1e-4 * np.sin(t[t >= 3.75 - DT / 2])), rel=1e-6)


def test_square_wave_has_per_step_metrics():
    # a first-order response, tau 0.5 s, to a +-0.1 m square wave of period 8 s: every edge is a step of
    # 0.2 m (the first from 0: 0.1 m), each settling to 5 % in tau ln 20
    tau, period = 0.5, 8.0
    t = np.arange(0, 24, DT)
    ref = np.where((t % period) < period / 2, 0.1, -0.1)
    x = np.empty_like(t)
    x[0] = 0.0
    a = math.exp(-DT / tau)
    for i in range(1, t.size):                      # exact discretisation of dx/dt = (r - x) / tau, r held
        x[i] = a * x[i - 1] + (1 - a) * ref[i - 1]
    m = _m(t, ref, x, per_step=True)
    steps = m["steps"]
    assert [round(s["t_s"], 3) for s in steps] == [0.0, 4.0, 8.0, 12.0, 16.0, 20.0]
    assert [round(s["size_m"], 6) for s in steps] == [0.1, -0.2, 0.2, -0.2, 0.2, -0.2]
    for s in steps:
        assert s["settling_time_5_s"] == pytest.approx(tau * math.log(20), abs=2 * DT)
        assert s["rise_time_s"] == pytest.approx(tau * math.log(9), abs=2 * DT)
        assert s["overshoot_percent"] == pytest.approx(0.0, abs=1e-9)
        assert abs(s["steady_state_error_m"]) < 0.2 * math.exp(-2.0 / tau)   # the error left after 2 s
    assert m["step_count"] == 6 and m["steps_settled_5"] == 6
    assert m["settling_time_5_s"] == pytest.approx(tau * math.log(20), abs=2 * DT)
    assert abs(m["steady_state_error_m"]) < 0.2 * math.exp(-2.0 / tau)   # not the 0.1-0.2 m of a mixed tail
    summ = step_summary(steps)
    assert summ["settling_time_5_s"]["n"] == 6
    assert summ["settling_time_5_s"]["max"] == pytest.approx(tau * math.log(20), abs=2 * DT)


def test_square_wave_too_fast_to_settle_says_so():
    tau, period = 2.0, 2.0                          # 1 s half-periods, far shorter than 3 tau
    t = np.arange(0, 10, DT)
    ref = np.where((t % period) < period / 2, 0.1, -0.1)
    x = np.zeros_like(t)
    a = math.exp(-DT / tau)
    for i in range(1, t.size):
        x[i] = a * x[i - 1] + (1 - a) * ref[i - 1]
    m = _m(t, ref, x)
    assert m["steps_settled_5"] == 0 and m["settling_time_5_s"] is None


def test_steps_of_a_constant_reference_start_from_x0():
    s = reference_steps([0.05, 0.06], [0.2, 0.2])
    assert len(s) == 1 and s[0].before == 0.05 and s[0].after == 0.2


def test_every_metric_has_a_worst_extreme():
    assert set(WORST) == set(METRIC_NAMES) - {"left_beam"} | {"tracking_rms_error_m", "tracking_max_error_m",
                                                               "tracking_lag_s"}
    assert WORST["tilt_min_deg"] == "min" and WORST["tilt_max_deg"] == "max"


def test_montecarlo_prints_the_bad_extreme_of_each_metric(capsys):
    from ballbeam.tools.cli import main
    from ballbeam.tools.cmd_montecarlo import worst

    assert worst("tilt_min_deg", [-1.0, -3.0, np.nan, 2.0]) == -3.0
    assert worst("tilt_max_deg", [-1.0, -3.0, 2.0]) == 2.0
    assert worst("steady_state_error_m", [0.01, -0.02, 0.015]) == -0.02
    assert worst("settling_time_5_s", [np.nan, np.nan]) is None
    # the labels of the table: two short twins have every metric (worst's numbers are checked above)
    assert main(["montecarlo", "--nsim", "2", "--duration", "1", "--workers", "1", "--no-progress"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()[1:]}
    assert " min " in lines["tilt_min_deg"] and " max " not in lines["tilt_min_deg"]
    assert " max " in lines["tilt_max_deg"]
    assert "max |.|" in lines["steady_state_error_m"]


def test_montecarlo_reports_progress_to_the_end(spec):
    from ballbeam.control.presets import preset
    from ballbeam.twin.montecarlo import monte_carlo

    calls = []
    monte_carlo(spec, preset(spec, "4.6"), nsim=2, duration_s=0.5, nthread=1, progress=lambda k, n: calls.append((k, n)))
    done = [k for k, _ in calls]
    assert calls[-1] == (500, 500) and calls[0] == (0, 500)
    assert done == sorted(done) and 90 <= len(calls) <= 110          # about every 1 %


def test_montecarlo_runs_a_saved_design_file_as_its_preset(tmp_path, capsys):
    """A design JSON saved from preset 4.4.2 runs under montecarlo exactly as the preset does (same
    twins, same seed), and a file that is no linear design is one line, exit 2."""
    import json

    from ballbeam.tools.cli import main

    f = tmp_path / "d.json"
    assert main(["design", "--preset", "4.4.2", "--save", str(f)]) == 0
    capsys.readouterr()
    # two 1 s twins: any difference of the gains shows in every figure's last digits
    base = ["montecarlo", "--nsim", "2", "--duration", "1", "--workers", "1", "--no-progress", "--json"]
    assert main([*base, "--controller", "4.4.2"]) == 0
    by_preset = json.loads(capsys.readouterr().out)
    assert main([*base, "--controller", str(f)]) == 0
    by_file = json.loads(capsys.readouterr().out)
    for k in ("controller", "wall_time_s"):
        by_preset.pop(k), by_file.pop(k)
    assert by_file == by_preset
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"structure": "mpc"}))
    assert main([*base, "--controller", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vectorised linear design" in err[0]


# --- metrics by reference kind -------------------------------------------------------------------------

def _ref(kind, t, **kw):
    from ballbeam.twin.scenario import Reference
    return Reference(kind=kind, **kw).sample(t)


def test_reference_kind_steps_or_continuous():
    t = np.arange(0, 30, DT)
    assert reference_kind(_ref("step", t, start_s=1.0)) == "steps"
    assert reference_kind(_ref("square", t, period_s=4.0)) == "steps"
    assert reference_kind(np.tile([0.1, 0.1, -0.1, -0.1], 100)) == "steps"     # each value held 2 samples
    assert reference_kind(np.tile([0.1, -0.1], 100)) == "continuous"           # it moves every sample
    assert reference_kind(_ref("ramp", t, period_s=10.0)) == "continuous"
    assert reference_kind(_ref("sine", t, period_s=10.0)) == "continuous"
    assert reference_kind(np.zeros(5)) == "steps"


def test_a_pure_delay_gives_its_lag():
    # x(t) = r(t - D): the lag is D, between samples too (the error's sum of squares is a parabola in d)
    t = np.arange(0, 30, DT)
    D = 0.2345                                       # 234.5 samples
    m = _m(t, 0.01 * t, 0.01 * (t - D))
    assert m["tracking_lag_s"] == pytest.approx(D, abs=1e-9)
    assert m["tracking_rms_error_m"] == pytest.approx(0.01 * D, rel=1e-9)
    assert m["tracking_max_error_m"] == pytest.approx(0.01 * D, rel=1e-9)
    assert m["tracking_from_s"] == pytest.approx(5.0)
    # the project's ramp (0 to 0.2 m over 10 s, then held), delayed by whole samples
    r = _ref("ramp", t, amplitude=0.2, period_s=10.0)
    k = 300
    x = np.concatenate([np.zeros(k), r[:-k]])
    assert _m(t, r, x)["tracking_lag_s"] == pytest.approx(k * DT, abs=1e-6)   # the hold makes e(d) kinked
    # a lead is a negative lag
    x = np.concatenate([r[k:], np.full(k, r[-1])])
    assert _m(t, r, x)["tracking_lag_s"] == pytest.approx(-k * DT, abs=1e-6)


@pytest.mark.parametrize("gain, phase_deg", [(0.8, -30.0), (1.25, 10.0), (0.5, -150.0)])
def test_a_sine_gives_its_gain_and_phase_back(gain, phase_deg):
    # r = A sin(w t), x = g A sin(w t + phi) + c: gain g, phase phi, lag -phi / w (within half a period)
    period, amp = 10.0, 0.1
    w = 2 * math.pi / period
    t = np.arange(0, 90, DT)
    phi = math.radians(phase_deg)
    r = _ref("sine", t, amplitude=amp, period_s=period)
    x = gain * amp * np.sin(w * t + phi) + 0.003
    m = _m(t, r, x)
    assert m["reference_period_s"] == pytest.approx(period, rel=1e-9)
    assert m["tracking_gain"] == pytest.approx(gain, rel=1e-8)
    assert m["tracking_phase_deg"] == pytest.approx(phase_deg, abs=1e-6)
    assert m["tracking_lag_s"] == pytest.approx(-phi / w, abs=1e-6)
    e = x[t >= 5.0 - DT / 2] - r[t >= 5.0 - DT / 2]
    assert m["tracking_rms_error_m"] == pytest.approx(math.sqrt(np.mean(e ** 2)), rel=1e-12)


def test_a_sine_on_a_delayed_start_and_an_offset():
    # the reference starts moving at start_s: the window counts from there, the phase is the response's
    t = np.arange(0, 60, DT)
    r = _ref("sine", t, amplitude=0.05, offset=0.02, start_s=3.0, period_s=4.0)
    D = 0.4
    x = np.interp(t - D, t, r, left=0.02)
    m = _m(t, r, x)
    assert m["tracking_from_s"] == pytest.approx(8.0, abs=DT)
    assert m["tracking_gain"] == pytest.approx(1.0, rel=1e-6)
    assert m["tracking_phase_deg"] == pytest.approx(-360 * D / 4.0, abs=1e-3)
    assert m["tracking_lag_s"] == pytest.approx(D, abs=1e-6)


@pytest.mark.parametrize("kind, kw", [("step", {}), ("square", {"period_s": 8.0}), ("square", {"period_s": 2 * DT}),
                                      ("square", {"period_s": 0.01}),
                                      ("ramp", {"period_s": 10.0}), ("sine", {"period_s": 10.0}),
                                      ("sine", {"period_s": 0.05})])
def test_no_warning_nan_or_absurd_figure_for_any_kind(kind, kw):
    """The run of the issue (a 0.1 m sine gave an overshoot of 6.5e8 %, a NaN steady-state error and a
    'Mean of empty slice'): every figure present is finite and of the run's own scale, and a figure that
    does not apply to the reference's kind is absent."""
    import warnings

    from ballbeam.control.metrics import STEP_METRIC_NAMES, TRACKING_METRIC_NAMES

    t = np.arange(0, 20, DT)
    r = _ref(kind, t, amplitude=0.1, **kw)
    x = np.empty_like(r)                              # a first-order follower, tau 0.3 s, plus sensor-like noise
    x[0], a = 0.0, math.exp(-DT / 0.3)
    for i in range(1, t.size):
        x[i] = a * x[i - 1] + (1 - a) * r[i - 1]
    x += 1e-4 * np.random.default_rng(0).standard_normal(t.size)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = _m(t, r, x)
    for k, v in m.items():
        if isinstance(v, float):
            assert math.isfinite(v), (k, v)
    if reference_kind(r) == "steps":
        assert not set(TRACKING_METRIC_NAMES) & set(m)
        assert m["overshoot_percent"] < 100 and abs(m["steady_state_error_m"]) < 0.2
    else:
        assert not set(STEP_METRIC_NAMES) & set(m)
        assert 0 < m["tracking_rms_error_m"] <= m["tracking_max_error_m"] < 0.2
        if kind == "sine":
            # the follower's own response at the sine's frequency: (1 - a) z^-1 / (1 - a z^-1), z = e^{j w dt}
            z = np.exp(2j * math.pi / kw["period_s"] * DT)
            h = (1 - a) / z / (1 - a / z)
            assert m["reference_period_s"] == pytest.approx(kw["period_s"], rel=1e-9)
            assert m["tracking_gain"] == pytest.approx(abs(h), rel=5e-3)           # the noise: ~5e-4 rel, 1 sigma
            assert m["tracking_phase_deg"] == pytest.approx(math.degrees(np.angle(h)), abs=0.3)


def test_a_run_inside_the_settling_window_has_no_tracking_figures():
    t = np.arange(0, 4, DT)
    m = _m(t, _ref("sine", t, amplitude=0.1, period_s=2.0), np.zeros_like(t))
    assert not any(k.startswith("tracking_") for k in m) and "overshoot_percent" not in m
    assert m["rms_voltage_V"] == 0.0
