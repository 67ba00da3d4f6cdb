"""identify --method ball (control/identify/ball.py): the ball row from the beam angle, open or closed loop.

Closed forms first (the discretisation against scipy's matrix exponential, the predictor gain against scipy's
Riccati solver, the lfilter predictor against a plain loop), then the estimate: on a 10 Hz log of a ball under a
PD loop (tests/_idsim.simulate_ball: the truth is known), its standard error against the spread over eight
segments; on the MuJoCo twin's log resampled to 0.1 s by import-log, the twin's rolling factor (the spec's);
a log with its output shuffled in time flagged, never a clean answer; the CLI's JSON and spec overlay; and the
public PID trials where BALLBEAM_PUBLIC_LOGS has them.
"""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg

sys.path.insert(0, str(Path(__file__).parent))
from _idsim import simulate_ball  # noqa: E402

from ballbeam.control.identify.ball import (BallOptions, _discrete, _gain, _run, ball_predictions,  # noqa: E402
                                            identify_ball)
from ballbeam.models.runlog import read_log, write_log  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402

K_TRUE, C_TRUE, A0_TRUE = 4.0, 0.1, 0.01


@pytest.fixture(scope="module")
def ball_log():
    """480 s of the PD loop logged at 10 Hz, 1 mm noise, 0.15 mm and 0.01 deg quantisation."""
    return simulate_ball(K_TRUE, 480.0, c=C_TRUE, alpha0=A0_TRUE, seed=1)


@pytest.fixture(scope="module")
def clean_fit(ball_log):
    """identify_ball with its defaults on the log's first 600 samples (60 s), computed once for the module."""
    d = ball_log
    return identify_ball(d["t"][:600], d["x"][:600], d["alpha"][:600])


# ---- closed forms ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("k,c,p,dt", [(5.0, 0.5, 0.0, 0.1), (4.0, 0.0, 0.0, 0.02), (4.0, -2.0, 0.0, 0.1),
                                      (5.0, 30.0, 0.0, 0.1), (3.0, 0.7, 2.0, 0.1)])
def test_discretisation_is_the_matrix_exponential(k, c, p, dt):
    Ad, G0, G1, Q = _discrete(k, c, p, dt)
    A = np.array([[0.0, 1.0], [-p, -c]])
    M = np.zeros((4, 4))
    M[:2, :2], M[1, 2], M[2, 3] = A * dt, k * dt, 1.0
    E = linalg.expm(M)     # first-order hold: u_k + (u_k+1 - u_k) s/dt
    np.testing.assert_allclose(Ad, E[:2, :2], atol=1e-14)
    np.testing.assert_allclose(G1, E[:2, 3], atol=1e-14)
    np.testing.assert_allclose(G0, E[:2, 2] - E[:2, 3], atol=1e-14)
    # white unit acceleration noise: Q = int_0^dt e^{A s} e1 e1' e^{A' s} ds, by Simpson's rule
    from scipy.integrate import simpson
    s = np.linspace(0.0, dt, 81)
    V = np.array([linalg.expm(A * si)[:, 1] for si in s])
    Qn = simpson(V[:, :, None] * V[:, None, :], x=s, axis=0)
    np.testing.assert_allclose(Q, Qn, rtol=1e-5, atol=1e-13)


@pytest.mark.parametrize("ratio,dt", [(1e3, 0.1), (1e5, 0.02), (1e-2, 1e-3), (1e-6, 0.1)])
def test_predictor_gain_solves_the_riccati_equation(ratio, dt):
    Ad, _, _, Q = _discrete(5.0, 0.5, 0.0, dt)
    C = np.array([[1.0, 0.0]])
    P = linalg.solve_discrete_are(Ad.T, C.T, ratio * Q, np.array([[1.0]]))
    K, S = _gain(Ad, Q, ratio)
    np.testing.assert_allclose(K, (Ad @ P @ C.T).ravel() / (P[0, 0] + 1.0), rtol=1e-8)
    assert S == pytest.approx(P[0, 0] + 1.0, rel=1e-10)


def test_the_filtered_predictor_is_the_recursion():
    Ad, G0, G1, Q = _discrete(5.0, 0.3, 0.0, 0.02)
    K, _ = _gain(Ad, Q, 100.0)
    rng = np.random.default_rng(0)
    u, y = rng.standard_normal(60), rng.standard_normal(60)
    W = np.outer(u[:-1], G0) + np.outer(u[1:], G1)
    S, H, E = _run(Ad, W, K, y)
    s, h, F = np.zeros(2), np.array([1.0, 0.0]), Ad - np.outer(K, [1.0, 0.0])
    for i in range(60):
        np.testing.assert_allclose(S[i], s, atol=1e-12)
        np.testing.assert_allclose(H[i], h, atol=1e-12)
        assert E[i] == pytest.approx(y[i] - s[0], abs=1e-12)
        if i < 59:
            s = Ad @ s + W[i] + K * (y[i] - s[0])
        h = h @ F
    # 1-step predictions are the predictor's own; k steps run the model on the measured angle
    p3 = ball_predictions(S, Ad, W, 3)
    assert np.isnan(p3[:2]).all()
    assert p3[10] == pytest.approx((Ad @ (Ad @ S[8] + W[8]) + W[9])[0], abs=1e-12)


# ---- the estimate ---------------------------------------------------------------------------------------------
def test_ball_gain_and_a_credible_standard_error_on_a_closed_loop_log(ball_log):
    """Eight 60 s segments: each estimate within 4 of its standard errors of the truth's neighbourhood, and the
    spread of the eight is what their standard errors say (measured: spread 0.071, mean error 0.067)."""
    d = ball_log
    n = len(d["t"]) // 8
    ks, ses = [], []
    for i in range(8):
        sl = slice(i * n, (i + 1) * n)
        r = identify_ball(d["t"][sl] - d["t"][sl][0], d["x"][sl], d["alpha"][sl],
                          options=BallOptions(validate_fraction=0.0, position_term="off"), checks=False)
        ks.append(r.ball_gain)
        ses.append(r.stderr["ball_gain_m_s2_per_rad"])
    ks, ses = np.array(ks), np.array(ses)
    spread, se = float(np.std(ks, ddof=1)), float(np.mean(ses))
    # the ratio of a sample std over 8 to the truth is within 0.55-1.45 at 95 %: 0.5-2 says the error is credible
    assert 0.5 < spread / se < 2.0, (spread, se, ks)
    # the gain: the 10 Hz log's aliasing of the beam's servo motion biases it by a few percent (measured +2.7 %
    # mean; 1.0 % with a 200 ms servo), the noise by its standard error
    assert abs(ks.mean() / K_TRUE - 1) < 0.04, ks
    assert np.all(np.abs(ks - K_TRUE) < 4 * ses + 0.04 * K_TRUE), (ks, ses)


def test_clean_log_gives_no_warning_and_held_out_predictions(clean_fit):
    r = clean_fit
    assert r.warnings == [], r.warnings
    assert r.n_estimation == 300 and r.n_validation == 300
    assert r.prediction_fit_pct["10"] > 80 and r.prediction_fit_pct["10"] > r.baseline_fit_pct["10"] + 20
    assert r.parameters["angle_offset_rad"] == pytest.approx(A0_TRUE, abs=3e-3)
    assert r.parameters["rolling_factor"] == pytest.approx(9.81 / r.ball_gain)


def test_shuffled_output_is_never_a_clean_answer(ball_log):
    d = ball_log
    n = 600
    x = d["x"][:n].copy()
    np.random.default_rng(5).shuffle(x)
    r = identify_ball(d["t"][:n], x, d["alpha"][:n])
    assert r.warnings, r.parameters
    joined = " ".join(r.warnings)
    assert "does not predict" in joined or "ignores the beam angle" in joined, r.warnings


def test_the_twin_rolling_factor_from_a_lab_like_log(tmp_path):
    """The MuJoCo twin under the 4.4.2 controller tracking a 0.1 m square wave (its 1 mm sensor noise, 14-bit
    converter and encoder), its log resampled by import-log to a 10 Hz logger's 0.1 s: the twin's rolling
    factor (the spec's, 1 + 2/5 (Rb/a1)^2) within 3 % (measured -0.1 %). 32 s, four periods: over 24 s the
    predictor's errors are not white (a warning)."""
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    spec = load_spec()
    run = simulate(spec, make_controller(preset(spec, "4.4.2"), 1e-3, spec.motor_voltage_limit_V),
                   Scenario(duration_s=32.0, reference=Reference(kind="square", amplitude=0.1, period_s=8.0)),
                   plant="twin", seed=5)
    # what a lab's logger has: time, position and angle
    log = write_log(tmp_path / "twin.csv", {k: run.data[k] for k in ("t", "x", "theta")}, run.meta, required=("t", "x"))
    assert main(["import-log", str(log), "--out", str(tmp_path / "lab"), "--resample-dt", "0.1"]) == 0
    meta, data = read_log(tmp_path / "lab" / "run.csv", require=("t", "x", "theta"))
    assert meta["source"] == "imported" and meta["dt_s"] == 0.1
    r = identify_ball(data["t"], data["x"], data["theta"], g=spec.environment.gravity_m_s2)
    rf, se = r.parameters["rolling_factor"], r.stderr["rolling_factor"]
    assert rf == pytest.approx(spec.rolling_factor, rel=0.03), (rf, se)
    assert 0 < se < 0.03 * rf
    assert r.warnings == [], r.warnings


def test_bad_ball_input_is_refused():
    from ballbeam.control.identify import IdentificationError
    t = np.arange(100) * 0.1
    with pytest.raises(IdentificationError, match="constant"):
        identify_ball(t, np.sin(t), np.zeros(100))
    with pytest.raises(IdentificationError, match="uneven"):
        identify_ball(t ** 1.1, np.sin(t), np.cos(t))
    with pytest.raises(IdentificationError, match="too few"):
        identify_ball(t[:30], np.sin(t[:30]), np.cos(t[:30]))
    with pytest.raises(IdentificationError, match="validate-fraction"):
        identify_ball(t, np.sin(t), np.cos(t), options=BallOptions(validate_fraction=0.95))


# ---- the CLI ----------------------------------------------------------------------------------------------------
def test_cli_ball_json_and_the_spec_overlay(ball_log, clean_fit, tmp_path, capsys):
    d = ball_log
    n = 600
    log = tmp_path / "lab.csv"
    write_log(log, {"t": d["t"][:n], "x": d["x"][:n], "beam_angle": d["alpha"][:n]},
              {"source": "imported", "chain": None, "chain_applies": False}, required=("t", "x"))
    # an imported log's rig is not the thesis rig: no overlay on the default spec
    ov = tmp_path / "rig" / "spec.toml"
    assert main(["identify", str(log), "--method", "ball", "--write-spec", "--out", str(ov.parent)]) == 2
    assert "--spec" in capsys.readouterr().err and not ov.exists()
    assert main(["identify", str(log), "--method", "ball", "--spec", "thesis", "--write-spec", "--out", str(ov.parent),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("ball_gain_m_s2_per_rad", "ball_gain_stderr_m_s2_per_rad", "rolling_factor", "angle_offset_rad",
                "delay_s", "prediction_fit_pct", "warnings"):
        assert key in out, key
    assert set(out["prediction_fit_pct"]) == {"1", "10", "20"} and out["warnings"] == []
    assert out["n_samples"] == n and out["rate_Hz"] == pytest.approx(10.0) and out["duration_s"] == pytest.approx(59.9)
    # the fit is identify_ball's with its defaults (the thesis spec's g is its default's)
    r = clean_fit
    assert out["ball_gain_m_s2_per_rad"] == pytest.approx(r.ball_gain, rel=1e-9)
    assert out["ball_gain_stderr_m_s2_per_rad"] == pytest.approx(r.stderr["ball_gain_m_s2_per_rad"], rel=1e-9)
    assert out["prediction_fit_pct"] == pytest.approx(r.prediction_fit_pct, rel=1e-9)
    assert load_spec(ov).rolling_factor == pytest.approx(out["rolling_factor"], rel=1e-12)
    # the human-readable output names the log's length and the held-out fit (on the log's first 300 samples)
    short = tmp_path / "short.csv"
    write_log(short, {"t": d["t"][:300], "x": d["x"][:300], "beam_angle": d["alpha"][:300]},
              {"source": "imported", "chain": None, "chain_applies": False}, required=("t", "x"))
    assert main(["identify", str(short), "--method", "ball"]) == 0
    text = capsys.readouterr().out
    assert "300 samples at 10 Hz, 29.900 s of log" in text and "10-step" in text


def test_cli_ball_refuses_what_it_does_not_use(ball_log, tmp_path, capsys):
    d = ball_log
    log = tmp_path / "lab.csv"
    write_log(log, {"t": d["t"][:300], "x": d["x"][:300], "beam_angle": d["alpha"][:300]}, {}, required=("t", "x"))
    for extra in (["--feedback", "1,2,3,4"], ["--chain", "spec"], ["--validate-fraction", "0.95"]):
        assert main(["identify", str(log), "--method", "ball", *extra]) == 2
        assert capsys.readouterr().err.count("\n") == 1, extra


# ---- the public PID trials, where they are here -------------------------------------------------------------
@pytest.mark.parametrize("trial", ["PID_trial_11", "PID_trial_12"])
def test_the_yasiru_pid_trials_give_a_rolling_factor_with_its_error_and_their_warnings(trial, tmp_path, capsys):
    public = os.environ.get("BALLBEAM_PUBLIC_LOGS")
    src = Path(public or "", "yasiru", "experiment_b", f"{trial}.csv")
    if not public or not src.exists():
        pytest.skip("BALLBEAM_PUBLIC_LOGS does not hold yasiru/experiment_b (docs/identification.md)")
    out = tmp_path / trial
    assert main(["import-log", str(src), "--out", str(out), "--map", "t=time_rel,x=x,beam_angle=theta"]) == 0
    capsys.readouterr()
    assert main(["identify", str(out / "run.csv"), "--method", "ball", "--json"]) == 0
    cap = capsys.readouterr()
    r = json.loads(cap.out)
    rf, se = r["rolling_factor"], r["rolling_factor_stderr"]
    # measured 1.78 +- 0.15 and 1.59 +- 0.13: a 25 mm steel ball in the acrylic V-groove
    assert 1.4 < rf < 2.2 and 0 < se < 0.25 and math.isfinite(r["prediction_fit_pct"]["10"])
    # the ball sticks in the groove (it rests at 1-2 deg of tilt): flagged, on stderr too
    assert any("static friction" in w for w in r["warnings"]), r["warnings"]
    assert all(w in cap.err for w in r["warnings"])
