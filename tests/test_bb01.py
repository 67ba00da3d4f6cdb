"""The second rig by spec: Quanser's BB01 on an SRV02 (lever-arm layout), end to end."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ballbeam.control import lever_arm as la
from ballbeam.models import lever_model as lm
from ballbeam.models.build import build_mjcf
from ballbeam.models.spec import SpecError, load_spec
from ballbeam.twin import ee222


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


def test_builtin_names_and_layout(bb01):
    assert bb01.layout == "lever_arm" and bb01.lever_arm is not None
    assert load_spec("thesis") == load_spec()
    assert load_spec().layout == "direct" and load_spec().lever_arm is None
    # Quanser's numbers, each with its source (config_bb.m / config_servo.m)
    assert bb01.beam.length_m == pytest.approx(16.75 * 0.0254)
    assert bb01.lever_arm.arm_radius_m == pytest.approx(0.0254)
    assert bb01.motor.gear_ratio == 70 and bb01.counts_per_rev == 4096
    assert math.degrees(bb01.lever_arm.servo_angle_limit_rad) == pytest.approx(56.0)
    for dotted in ("beam.length_m", "motor.resistance_ohm", "lever_arm.gearbox_efficiency", "ball.mass_kg"):
        assert bb01.sources[dotted]
    # the servo's first-order constants from the electrics (d_model_param.m with config_servo.m's numbers and
    # no tachometer, TACH_OPTION = 'NO' in setup_simulink_experiment.m): K = 1.529 rad/s/V, tau = 21.1 ms
    # (tests/test_hardware_bringup.py recomputes both from the files' constants)
    from ballbeam.models.build_lever import servo_constants
    sc = servo_constants(bb01)
    assert sc["K"] == pytest.approx(1.5286, abs=1e-4) and sc["tau"] == pytest.approx(0.02110, abs=1e-5)


def test_bad_layout_is_one_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[overlay]\nbase = "bb01"\n\n[lever_arm]\narm_radius_m = -1\n')
    with pytest.raises(SpecError, match="lever_arm.arm_radius_m"):
        load_spec(p)
    p.write_text('[overlay]\nbase = "default"\n\n[lever_arm]\narm_radius_m = 1\n')
    with pytest.raises(SpecError, match="needs layout"):
        load_spec(p)


def test_model_compiles_and_runs_without_warning(bb01):
    xml, assets = build_mjcf(bb01)
    assert assets == {}
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.neq == 1 and m.nu == 1
    ix = lm.lever_indices(m)
    d = mujoco.MjData(m)
    lm.place(m, d, ix, 0.0, 0.0, voltage=la.hold_voltage_V(bb01))
    rng = np.random.default_rng(0)
    for _ in range(3000):
        d.ctrl[0] = la.hold_voltage_V(bb01) + 0.3 * rng.standard_normal()
        mujoco.mj_step(m, d)
    assert not np.any(d.warning.number)
    # the loop stays closed: alpha follows the exact linkage of theta within the equality's softness
    alpha_exact, _ = lm.solve_linkage(ix, float(d.qpos[ix.servo_qpos]))
    assert abs(d.qpos[ix.beam_qpos] - alpha_exact) < 5e-4


@pytest.mark.parametrize("theta", [0.3, 0.8])
def test_rolling_against_theory(bb01, theta):
    """Held beam: x'' = g sin(alpha) / (1 + 2/5 (Rb/a1)^2), within 0.5 %."""
    m = lm.load_lever_model(bb01, friction=False)
    ix = lm.lever_indices(m)
    d = mujoco.MjData(m)
    lm.place(m, d, ix, -0.1, theta, sink_m=lm.contact_sink_m(m, ix))
    q = d.qpos.copy()
    t, x = [], []
    for _ in range(600):
        for a in (ix.servo_qpos, ix.beam_qpos, ix.link_qpos):
            d.qpos[a] = q[a]
        for a in (ix.servo_dof, ix.beam_dof, ix.link_dof):
            d.qvel[a] = 0.0
        mujoco.mj_step(m, d)
        t.append(d.time)
        x.append(lm.state5(m, d, ix)[0])
    acc = 2 * np.polyfit(t, x, 2)[0]
    exact = bb01.environment.gravity_m_s2 * math.sin(q[ix.beam_qpos]) / bb01.rolling_factor
    assert acc == pytest.approx(exact, rel=0.005)


def test_linearisation_against_the_analytic_model(bb01):
    from ballbeam.twin.lever_validate import lever_report
    rep = lever_report(bb01)
    e = rep["entry_errors"]
    # the entries that set the dynamics: ball gain, servo pole and gain, the ball's weight on the servo
    for k in ("[1,2]", "[3,3]", "[3,4]", "[3,0]", "[1,4]", "[1,3]"):
        assert e[k] < 0.02, (k, e[k])
    assert e["[1,0]"] < 0.025


def test_ee222_score_closed_form():
    t = np.arange(0, 90.0001, 0.01)
    p_ref = 0.04 * np.sin(2 * np.pi * t / 10)
    p = p_ref + 0.001                           # a constant 1 mm error
    u = np.full_like(t, 2.0)
    s = ee222.ee222_score(t, p, np.zeros_like(t), p_ref, u)
    n, span = t.size, t[-1] - t[0]
    assert s["ee222_tracking_cost"] == pytest.approx(1800 * n * 1e-6 * 0.01 / span)
    assert s["ee222_energy_cost"] == pytest.approx(5 * n * 4.0 * 0.01 / span)
    assert not s["ee222_safety_violation"]
    theta = np.zeros_like(t)
    theta[500] = math.radians(61)
    assert ee222.ee222_score(t, p, theta, p_ref, u)["ee222_safety_violation"]
    assert s["ee222_complete"] and s["ee222_score"] == pytest.approx(s["ee222_tracking_cost"] + s["ee222_energy_cost"])
    short = ee222.ee222_score(t[:100], p[:100], theta[:100], p_ref[:100], u[:100])   # 1 s of the course's 90 s
    assert not short["ee222_complete"] and "ee222_score" not in short
    assert short["ee222_tracking_cost"] == pytest.approx(1800 * 100 * 1e-6 * 0.01 / (t[99] - t[0]))


def _lqr(bb01, reference=None, name="lqr"):
    from ballbeam.control.construct import ControllerOptions, build_controller
    return build_controller(name, bb01, 1.0 / bb01.sampling.control_rate_Hz,
                            ControllerOptions(voltage_limit_V=bb01.motor_voltage_limit_V, reference=reference))


def test_lqr_tracks_the_ee222_sine(bb01):
    """20 s (two periods) of the EE222 sine on the MuJoCo twin through twin.sim.simulate, the one closed-loop
    step and the full chain (the 90 s run is the README's command)."""
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import simulate
    ctrl, desc = _lqr(bb01, ee222.EE222_REFERENCE)
    r = simulate(bb01, ctrl, Scenario(duration_s=20.0, reference=ee222.EE222_REFERENCE))
    m = ee222.ee222_metrics(r)
    assert m["rms_error_m"] < 0.010 and not r.left_beam and desc["feedforward"]
    d = r.data
    assert np.max(np.abs(d["theta_true"])) < math.radians(60) and np.max(np.abs(d["u"])) <= bb01.motor_voltage_limit_V
    # the beam angle the log carries follows the lever: alpha ~ (r/L) theta
    n = bb01.lever_arm.arm_radius_m / bb01.beam.length_m
    assert np.max(np.abs(d["alpha"] - n * d["theta_true"])) < 2e-3
    # the controller saw the chain's readings: the encoder's 2 pi/4096 steps and the 12-bit input's
    np.testing.assert_array_equal(d["theta"], d["raw_counts"] * (2 * math.pi / 4096))
    lsb = 2 * bb01.electronics.board_ai_range_V / 2 ** bb01.electronics.board_ai_bits
    np.testing.assert_allclose(d["raw_ai_V"] / lsb, np.round(d["raw_ai_V"] / lsb), atol=1e-9)
    # the feedforward is what tracks the sine: without it the same LQR lags
    ctrl0, _ = _lqr(bb01, None)
    r0 = simulate(bb01, ctrl0, Scenario(duration_s=20.0, reference=ee222.EE222_REFERENCE))
    assert ee222.ee222_metrics(r0)["rms_error_m"] > 2 * m["rms_error_m"]      # measured: 12.2 mm against 1.85


def test_bb01_sensor_calibration_is_k_bs(bb01):
    """config_bb.m:45: x = K_BS V, K_BS = -L/10 m/V, 0 V at the centre; the chain senses and calibrates so."""
    from ballbeam.models.chain import IDEAL, ChainConstants, SignalChain
    c = ChainConstants.from_spec(bb01, 0.01, IDEAL)
    sc = SignalChain.from_constants(c, 4)
    L = bb01.beam.length_m
    for x in (-0.15, 0.0, 0.1):
        sc.reset(x)
        counts, v = sc.sense(x, 0.3)
        assert v == pytest.approx(x / (-L / 10), abs=1e-12)
        xm, th = c.calibrate(counts, v)
        assert xm == pytest.approx(x, abs=1e-12) and th == pytest.approx(0.3, abs=1e-12)
    assert c.counts_per_rad == pytest.approx(4096 / (2 * math.pi))
    # the thesis' divider (eq. 6.1) reads half its span at the centre
    assert ChainConstants.from_spec(load_spec(), 0.001).sensor_centre == 0.5


def test_lever_plant_protocol(bb01):
    from ballbeam.twin.lever_plant import LeverPlant
    from ballbeam.twin.sim import make_plant
    from ballbeam.models.chain import Chain
    p = make_plant("twin", bb01, 0.01, Chain())
    assert isinstance(p, LeverPlant) and p.name == "twin"
    p.reset(0.05, 0.0)
    x, th = p.observe()
    assert x == pytest.approx(0.05, abs=1e-6) and th == 0.0 and not p.left_beam
    hold = la.hold_voltage_V(bb01)
    for _ in range(20):
        x1, th1 = p.step(hold + 1.0)
    assert th1 > 0.01              # positive volts raise theta (the spec's polarity)
    (alpha,) = p.extras()
    assert alpha == pytest.approx(bb01.lever_arm.arm_radius_m / bb01.beam.length_m * th1, rel=0.02)


def test_lever_controller_by_name(bb01):
    from ballbeam.control.construct import ControllerOptions, build_controller
    from ballbeam.control.presets import DesignError
    ctrl, desc = _lqr(bb01)
    assert isinstance(ctrl, la.LeverController) and desc["name"] == "lqr" and ctrl.dt_s == 0.01
    with pytest.raises(DesignError, match="lqr, lqr-ee222"):   # a thesis preset is refused, naming what is there
        _lqr(bb01, name="4.6")
    with pytest.raises(DesignError, match="direct-drive"):
        _lqr(bb01, name="pid")
    assert _lqr(bb01, name="lqr-ee222")[1]["model"] == "ee222"
    ctrl.reset()
    u = ctrl.step(0.0, 0.0, 0.0)
    assert u == pytest.approx(la.hold_voltage_V(bb01), abs=0.05) and set(ctrl.estimate()) == {"x", "x_dot", "theta", "theta_dot"}
    with pytest.raises(DesignError):
        build_controller("lqr", load_spec(), 0.001, ControllerOptions(voltage_limit_V=24.0))
    with pytest.raises(DesignError):
        _lqr(bb01, name="5.3.1")


def test_cli_simulate_bb01(capsys):
    from ballbeam.tools.cli import main
    assert main(["simulate", "--spec", "bb01", "--reference-kind", "sine", "--reference", "0.04", "--period", "10",
                 "--duration", "12", "--json"]) == 0
    import json
    out = json.loads(capsys.readouterr().out)
    assert out["rms_error_m"] < 0.010
    assert main(["simulate", "--spec", "bb01", "--plant", "linear"]) == 2


def test_cli_log_carries_theta_and_alpha(tmp_path):
    from ballbeam.models.runlog import read_log
    from ballbeam.tools.cli import main
    assert main(["simulate", "--spec", "bb01", "--duration", "0.5", "--reference", "0.05", "--out", str(tmp_path)]) == 0
    meta, data = read_log(tmp_path / "run.csv")
    assert meta["layout"] == "lever_arm"
    for col in ("t", "x", "theta", "alpha", "u", "reference"):
        assert col in data


@pytest.mark.parametrize("cmd", [["motor-curve"]])
def test_commands_without_the_layout_say_so_in_one_line(cmd, capsys):
    from ballbeam.tools.cli import main
    assert main([*cmd, "--spec", "bb01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lever_arm layout" in err[0]


def test_cli_validate_linearisation_bb01(capsys):
    import json
    from ballbeam.tools.cli import main
    assert main(["validate-linearisation", "--spec", "bb01", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["entry_errors"]["[1,2]"] < 0.02


def test_a_design_on_ee222s_model_loses_the_ball(bb01):
    """EE222's simplified servo (K = 10 rad/s/V, tau = 0.1 s) is 6.5 times the SRV02's gain from its electrics:
    an LQR designed on it does not hold the ball on the twin; a run whose ball leaves scores inf, whatever
    its length (12 s of the course's reference: the ball is past the travel at 8.8 s)."""
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import simulate
    ctrl, _ = _lqr(bb01, ee222.EE222_REFERENCE, name="lqr-ee222")
    r = simulate(bb01, ctrl, Scenario(duration_s=12.0, reference=ee222.ee222_scenario().reference))
    m = ee222.ee222_metrics(r)
    assert r.left_beam and math.isinf(m["ee222_score"]) and not m["ee222_complete"]


def test_every_bb01_number_names_its_source(bb01):
    import dataclasses
    sections = ["environment", "ball", "beam", "structure", "motor", "motor_friction", "electronics", "limits",
                "noise", "sampling", "calibration", "lever_arm"]
    for s in sections:
        for f in dataclasses.fields(getattr(bb01, s)):
            src = bb01.sources.get(f"{s}.{f.name}", "")
            assert src, f"{s}.{f.name} has no source"
            # a number is either Quanser's / EE222's (file:line, or QUARC-generated model code), derived, assumed
            # or unused
            assert any(k in src for k in (".m:", "QUARC-generated", "derived", "assumed", "unused")), (s, f.name, src)


def test_analytic_model_is_mujocos_rigid_chain(bb01):
    """The analytic model's mass matrix and gravity Jacobian in (x, theta) against MuJoCo's own (mj_fullM,
    qfrc_bias) through the closed linkage and rolling kinematics (T = dq/d(x, theta) from place())."""
    m = lm.load_lever_model(bb01, friction=False)
    ix = lm.lever_indices(m)
    d = mujoco.MjData(m)
    t = la._terms(bb01)

    def reduced(x, th):
        T = np.zeros((m.nv, 2))
        lm.place(m, d, ix, x, th, x_dot=1.0)
        T[:, 0] = d.qvel
        lm.place(m, d, ix, x, th, theta_dot=1.0)
        T[:, 1] = d.qvel
        lm.place(m, d, ix, x, th)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        return T.T @ M @ T, T.T @ (-d.qfrc_bias)

    M, _ = reduced(0.0, 0.0)
    M_an = np.array([[t["f"] * t["mb"], t["c1"] * t["n"] * t["mb"]], [t["n"] * t["mb"] * t["c1"], t["J"]]])
    np.testing.assert_allclose(M, M_an, rtol=1e-3)
    e = 1e-5
    dQ_dx = (reduced(e, 0.0)[1] - reduced(-e, 0.0)[1]) / (2 * e)
    dQ_dth = (reduced(0.0, e)[1] - reduced(0.0, -e)[1]) / (2 * e)
    assert dQ_dx[1] == pytest.approx(t["n"] * t["mb"] * t["g"], rel=1e-4)
    assert dQ_dth[0] == pytest.approx(t["mb"] * t["g"] * t["n"], rel=1e-4)
    # the static torque the hold voltage balances
    assert reduced(0.0, 0.0)[1][1] == pytest.approx(-la.hold_voltage_V(bb01) * t["Am"], rel=1e-4)


def test_cli_chain_and_scenario_flags_act_on_the_lever_twin(capsys):
    """The lever-arm twin takes the thesis rig's scenario and chain flags (one chain, one step)."""
    import json
    from ballbeam.tools.cli import main
    base = ["simulate", "--spec", "bb01", "--reference", "0.0", "--json"]
    assert main([*base, "--duration", "2"]) == 0                      # the push at 1 s
    still = json.loads(capsys.readouterr().out)
    assert main([*base, "--duration", "2", "--push", "1,0.05,0.05"]) == 0
    pushed = json.loads(capsys.readouterr().out)
    assert pushed["rms_error_m"] > 2 * still["rms_error_m"]          # measured: 7.1 mm against 0.16 mm
    for extra in (["--delay", "0.001"], ["--no-friction"], ["--ideal"], ["--no-noise", "--no-adc"]):
        assert main([*base, "--duration", "1", *extra]) == 0
        assert json.loads(capsys.readouterr().out)["rms_error_m"] < 5e-4      # measured: 0.11 to 0.13 mm


def _gl_problem():
    from ballbeam.twin.gl import check_gl
    return check_gl()


@pytest.mark.skipif(bool(_gl_problem()), reason="no offscreen OpenGL")
def test_render_bb01_poses_the_linkage(tmp_path, capsys):
    """render --spec bb01 simulates through twin.sim.simulate and poses the lever-arm model from (x, servo angle)."""
    from ballbeam.tools.cli import main
    from ballbeam.twin.render import OffscreenRenderer
    out = tmp_path / "bb01.mp4"
    assert main(["render", "--spec", "bb01", "--duration", "0.5", "--reference", "0.05", "--size", "320x180",
                 "--fps", "10", "--save", str(out), "--no-progress"]) == 0
    assert out.stat().st_size > 0 and "5 frames" in capsys.readouterr().out
    from ballbeam.models.model import load_model
    bb01 = load_spec("bb01")
    model = load_model(bb01, scene=True)
    with OffscreenRenderer(model, 64, 64) as r:
        d = mujoco.MjData(model)
        r.pose(d, 0.05, 0.3, 0.02, 0.0)
        lm_ix = lm.lever_indices(model)
        assert d.qpos[lm_ix.servo_qpos] == 0.3
        alpha, _ = lm.solve_linkage(lm_ix, 0.3)
        assert d.qpos[lm_ix.beam_qpos] == pytest.approx(alpha)
        assert lm.state5(model, d, lm_ix)[0] == pytest.approx(0.05, abs=1e-4)


# --- Quanser's measured frames: the weight, the rest and the ball at rest (docs/bb01.md, "Frames") ---------
def _reduced_forces(m, d, ix, x, th, voltage=0.0):
    """(T, T^T qfrc_actuator, T^T -qfrc_bias) at (x, theta) at rest: MuJoCo's generalised forces in (x, theta)
    through the closed linkage and the rolling kinematics (T = dq/d(x, theta) from place())."""
    T = np.zeros((m.nv, 2))
    lm.place(m, d, ix, x, th, x_dot=1.0)
    T[:, 0] = d.qvel
    lm.place(m, d, ix, x, th, theta_dot=1.0)
    T[:, 1] = d.qvel
    lm.place(m, d, ix, x, th, voltage=voltage)
    return T, T.T @ d.qfrc_actuator, T.T @ (-d.qfrc_bias)


def test_hold_voltage_is_positive_and_the_compiled_models_held_torque(bb01):
    """In Quanser's frames the beam's weight turns the servo the negative way (its rest is THETA_MIN = -56 deg,
    config_bb.m:39-41, and x'' = a sin(theta) with a > 0, ball_and_beam_dynamics.m:19): the level beam needs
    positive volts, and hold_voltage_V is the compiled model's own gravity torque through the linkage
    (qfrc_bias) over its own stall torque per volt (the dcmotor's qfrc_actuator at 1 V, at rest)."""
    m = lm.load_lever_model(bb01, friction=False)
    ix = lm.lever_indices(m)
    d = mujoco.MjData(m)
    hold = la.hold_voltage_V(bb01)
    assert hold > 0
    _, act, grav = _reduced_forces(m, d, ix, 0.0, 0.0, voltage=1.0)
    am = act[1]                                   # N m per volt at the servo, read back from the compiled dcmotor
    assert act[0] == 0.0
    from ballbeam.models.build_lever import servo_constants
    assert am == pytest.approx(servo_constants(bb01)["Am"], rel=1e-9)   # eta_g eta_m kt Kg / Rm, d_model_param.m
    assert grav[1] < 0                            # the weight pulls theta negative, towards THETA_MIN
    assert hold == pytest.approx(-grav[1] / am, rel=1e-8)            # measured 5e-10
    # held: at u0 the net torque on the servo is nil (the ball at the centre feels no force along the level beam)
    _, act0, grav0 = _reduced_forces(m, d, ix, 0.0, 0.0, voltage=hold)
    assert abs(act0[1] + grav0[1]) < 1e-8 * abs(grav0[1]) and abs(grav0[0]) < 1e-9


def _weight_potential_J(spec, theta_rad, x_m):
    """The weight's potential energy (J, up to a constant) at servo angle theta with the ball at x, from the
    closed-form linkage (models.build_lever.beam_angle_rad) and the spec's masses, no MuJoCo: a turn by a about
    +y takes (x, z) to (x cos a + z sin a, -x sin a + z cos a); the pivot at +L/2, the beam and arm towards -x."""
    from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
    geo = lever_geometry(spec)
    L, H, r = geo.length, geo.pivot_height, geo.arm
    a = beam_angle_rad(geo, theta_rad)
    tip_z = geo.servo_z + r * math.sin(theta_rad)
    end_z = H + L * math.sin(a)                           # the beam's -x end, L from the pivot
    s = x_m - L / 2                                       # the ball's centre along the beam from the pivot
    z = {"beam": H + L / 2 * math.sin(a), "ball": H - s * math.sin(a) + geo.ball_z * math.cos(a),
         "arm": geo.servo_z + r / 2 * math.sin(theta_rad), "link": (tip_z + end_z) / 2}
    mass = {"beam": spec.beam.mass_kg, "ball": spec.ball.mass_kg, "arm": spec.lever_arm.arm_mass_kg,
            "link": spec.lever_arm.link_mass_kg}
    return spec.environment.gravity_m_s2 * sum(mass[k] * z[k] for k in z)


def test_at_0v_the_twin_rests_on_quanser_s_negative_side_with_the_ball_at_the_minus_x_end(bb01):
    """Released level at 0 V, the twin does what Quanser's frames say a BB01 at rest does: the servo settles at or
    beyond THETA_MIN = -56 deg (config_bb.m:41; THETA_OFF = -56 deg, :39, is where the encoder is zeroed at rest;
    the model has no stop there, so it turns on to where the weight's potential is least, closed form), and the
    ball rolls towards -x, to the -x stop at x = -(L/2 - Rb), where the sensor reads x / K_BS = +4.70 V with
    K_BS = -L/10 m/V (config_bb.m:45): tests/test_bb01_rig.py's ball at rest on a Quanser rig."""
    from scipy.optimize import minimize_scalar
    from ballbeam.models.chain import IDEAL, ChainConstants, SignalChain
    from ballbeam.twin.lever_plant import LeverPlant
    p = LeverPlant(bb01, 0.01)
    p.reset(0.0, 0.0)
    xs, ths = [], []
    for _ in range(2000):                          # 20 s
        x, th = p.step(0.0)
        xs.append(x)
        ths.append(th)
    # the servo falls from the first period; the ball, after 20 um the other way as the beam starts to turn
    # (the ball row's c1 n theta'' term), rolls to -x
    assert ths[0] < 0 and max(xs) < 1e-4 and xs[100] < -1e-3
    assert not np.any(p.data.warning.number)
    L, rb = bb01.beam.length_m, bb01.ball.radius_m
    x_rest = -(L / 2 - rb)
    assert x == pytest.approx(x_rest, abs=2e-6)           # pressed 0.3 um into the stop
    theta_min = -bb01.lever_arm.servo_angle_limit_rad
    assert math.degrees(theta_min) == pytest.approx(-56.0) and bb01.electronics.encoder_zero_angle_rad == theta_min
    assert th <= theta_min
    best = minimize_scalar(lambda t: _weight_potential_J(bb01, t, x_rest), bounds=(-math.pi, 0.0), method="bounded",
                           options={"xatol": 1e-9})
    assert math.degrees(th) == pytest.approx(math.degrees(best.x), abs=0.02)    # -108.52 deg; measured 0.004
    assert abs(p.full_state()[3]) < 2e-4                                         # settled: 5e-5 rad/s left
    # the sensor: x = K_BS V, K_BS = -L/10 m/V
    c = ChainConstants.from_spec(bb01, 0.01, IDEAL)
    sc = SignalChain.from_constants(c, 4)
    sc.reset(x)
    counts, volts = sc.sense(x, th)
    k_bs = -L / 10
    assert volts == pytest.approx(x / k_bs, abs=1e-12) and volts == pytest.approx((L / 2 - rb) / (L / 10), abs=5e-5)
    assert volts == pytest.approx(4.70, abs=0.005) and c.calibrate(counts, volts)[0] == pytest.approx(x, abs=1e-12)
