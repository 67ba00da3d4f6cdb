"""identify --method grey --friction (issue 14, item 6) on a closed-loop log of the twin with its friction.

The acceptance run: the MuJoCo twin with the full chain and noise, the motor's Table 6.2 friction ON and the
dead-zone compensation ON (the compensated voltage is the logged u, what the motor got), the Sec. 5.3.1 state
feedback plus the thesis' 12 Hz band-limited excitation at 1 V rms at 1 kHz, 10 s to fit and another 20 s (another
excitation and noise seed) to validate on. The truth is the spec's
friction law (models/friction.py: the twin is built from it): A[3,3] = -(b_visc + (K/R) Ke)/J_bm, B[3] =
(K/R)/J_bm, c_pos, c_neg. The fit starts from a spec with the friction far off (viscous 1.5, c_pos 0.7,
c_neg 2.0 N m), so the result cannot be the start; K/R is held at the datasheet's, as in the friction-free
acceptance test (tests/test_identify.py), so that J_bm follows from B[3].
"""

import pytest

from ballbeam.control.excitation import bandlimited_noise
from ballbeam.control.identify import LoopChain, fit_percent, identify, validate
from ballbeam.models.spec import load_spec

DT = 1e-3
START = {"motor_friction.viscous_N_m_s_per_rad": 1.5, "motor_friction.coulomb_positive_N_m": 0.7,
         "motor_friction.coulomb_negative_N_m": 2.0, "ball.rolling_resistance_coefficient": 0.003}


@pytest.fixture(scope="module")
def runs():
    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import Chain, simulate

    spec = load_spec()
    d = preset(spec, "5.3.1")

    def ctrl():
        return make_controller(d, DT, spec.motor_voltage_limit_V,
                               deadzone=DeadZoneCompensator(polarity=spec.motor_friction.polarity))

    def run(exc_seed, noise_seed, duration_s, chain=Chain()):
        exc = bandlimited_noise(duration_s, DT, cutoff_Hz=12.0, order=8, rms_V=1.0, seed=exc_seed)
        r = simulate(spec, ctrl(), Scenario(duration_s=duration_s, excitation_V=exc), plant="twin", chain=chain,
                     seed=noise_seed)
        assert not r.left_beam
        return r.data
    # 10 s pin the parameters down (against 20 s: A[3,3], B[3] -1.5 % against -1.4 %, the Coulomb levels +0.3 %
    # against +0.5 %, the rolling resistance -13 % against -7 %); the free run that the validation compares with the
    # noiseless twin's needs the 20 s: over the first 10 s of the same log that twin fits x at 83 %, the model at 74 %
    return {"spec": spec, "ctrl": ctrl, "fit": run(1, 11, 10.0), "val": run(2, 12, 20.0),
            "val_truth_noiseless": run(2, 0, 20.0, Chain(noise=False)), "chain": LoopChain.from_spec(spec)}


def test_grey_box_with_friction_on_a_friction_twin_log(runs):
    spec, D = runs["spec"], runs["fit"]
    m, f = spec.motor, spec.motor_friction
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    start = spec.with_values(START)
    res = identify(D["t"], D["u"], D["x"], D["theta"], D["e"], method="grey", spec=start, controller=runs["ctrl"](),
                   chain=runs["chain"], friction=True, fixed={"K_over_R_N_m_per_V": kr})
    J = spec.inertia_total_kg_m2
    a33 = -(f.viscous_N_m_s_per_rad + kr * m.back_emf_V_s_per_rad) / J
    assert res.A[3, 3] == pytest.approx(a33, rel=0.03)          # measured -1.5 %
    assert res.B[3, 0] == pytest.approx(kr / J, rel=0.03)        # measured -1.5 %
    p, se = res.parameters, res.stderr
    # the issue asks 15 %; 5 % here, measured +0.3 % and +0.3 %
    assert p["coulomb_positive_N_m"] == pytest.approx(f.coulomb_positive_N_m, rel=0.05)
    assert p["coulomb_negative_N_m"] == pytest.approx(f.coulomb_negative_N_m, rel=0.05)
    for k in ("coulomb_positive_N_m", "coulomb_negative_N_m", "damping_N_m_s_per_rad", "J_bm_kg_m2"):
        assert 0 < se[k] < 0.1 * p[k], k
    # A[3,3] carries the viscous part: the damping parameter is the viscous friction, not the 4-state b
    assert p["damping_N_m_s_per_rad"] == pytest.approx(f.viscous_N_m_s_per_rad, rel=0.1)
    assert res.parameters["rolling_factor"] == pytest.approx(spec.rolling_factor, rel=0.01)   # measured +0.2 %
    # the ball's rolling resistance on the wires (the twin's tendon frictionloss), from a start 3x off (measured -13 %)
    crr = spec.ball.rolling_resistance_coefficient
    assert p["rolling_resistance_coefficient"] == pytest.approx(crr, rel=0.25), p["rolling_resistance_coefficient"]
    assert se["rolling_resistance_coefficient"] > 0
    # the beam block's free run from the logged u and x, stick-slip included
    assert res.details["beam_decoupled_fit_percent"] > 90
    # closed loop, free run on the validation log, the identified grey box as fitted (control/identify/plant.py)
    V = runs["val"]
    fit, kind, _ = validate(res.A, res.B, V["t"], V["u"], V["x"], V["theta"], V["e"], controller=runs["ctrl"](),
                            chain=runs["chain"], grey=(p, spec))
    assert kind == "closed-loop simulation with the controller and the signal chain (grey box with friction)"
    # a perfect model's free run, the twin itself without noise, gets 73 % / 72 % on this log: the stick-slip
    # under the loop's unmeasured noise sets the ceiling (benchmarks/study_identify_ceiling.py), below the 90 %
    T = runs["val_truth_noiseless"]
    truth = {"x": fit_percent(V["x"], T["x"]), "theta": fit_percent(V["theta"], T["theta"])}
    assert truth["x"] < 90 and truth["theta"] < 90, truth
    # the identified model reaches it: measured 72.8 % / 68.3 % against 72.9 % / 72.2 %
    assert fit["x"] > truth["x"] - 3 and fit["theta"] > truth["theta"] - 6, (fit, truth)
    lin, _, _ = validate(res.A, res.B, V["t"], V["u"], V["x"], V["theta"], V["e"], controller=runs["ctrl"](),
                         chain=runs["chain"])
    assert fit["theta"] > lin["theta"] and fit["x"] > lin["x"], (fit, lin)   # the friction makes it follow


def test_friction_needs_the_grey_box_and_names_its_parameters(runs):
    from ballbeam.control.identify import IdentificationError
    D = runs["fit"]
    n = 3000
    with pytest.raises(IdentificationError, match="friction"):
        identify(D["t"][:n], D["u"][:n], D["x"][:n], D["theta"][:n], D["e"][:n], method="structured", friction=True)
    for k in ("coulomb_positive_N_m", "rolling_resistance_coefficient"):
        with pytest.raises(IdentificationError, match=k):
            identify(D["t"][:n], D["u"][:n], D["x"][:n], D["theta"][:n], D["e"][:n], method="grey", fixed={k: 1e-3})


def test_cli_json_names_the_coulomb_levels_and_write_spec_writes_motor_friction(runs, tmp_path, capsys):
    """The CLI's own part, on the first 3 s of the log (the fit's numbers are the test above's): its options reach
    identify (the same parameters, errors and closed-loop fit as identify with them), the JSON names the Coulomb
    levels, and --write-spec writes the motor_friction fields."""
    import json
    import tomllib

    from ballbeam.models.runlog import write_log
    from ballbeam.tools.cli import main

    log = tmp_path / "run.csv"
    n = 3000
    D = {k: runs["fit"][k][:n] for k in ("t", "u", "x", "theta", "e", "reference")}
    write_log(log, D, {"source": "test"})
    m = runs["spec"].motor
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    ov = tmp_path / "ov" / "spec.toml"
    assert main(["identify", str(log), "--friction", "--chain", "spec", "--controller", "5.3.1", "--deadzone-comp",
                 "on", "--fix", f"K_over_R_N_m_per_V={kr}", "--json", "--write-spec", "--out", str(ov.parent)]) == 0
    out = json.loads(capsys.readouterr().out)
    # --friction, --chain spec, --controller 5.3.1 with --deadzone-comp on and --fix, as identify takes them
    ref = identify(D["t"], D["u"], D["x"], D["theta"], D["e"], method="grey", spec=runs["spec"],
                   controller=runs["ctrl"](), reference=D["reference"], chain=runs["chain"], friction=True,
                   fixed={"K_over_R_N_m_per_V": kr})
    assert out["fit_kind"] == ref.fit_kind
    assert out["parameters"] == pytest.approx(ref.parameters, rel=1e-9)
    assert out["stderr"] == pytest.approx(ref.stderr, rel=1e-9)
    assert out["fit_percent"] == pytest.approx(ref.fit_percent, rel=1e-9)
    for k in ("coulomb_positive_N_m", "coulomb_negative_N_m"):
        assert k in out["parameters"] and out["stderr"][k] > 0, k
    mf = tomllib.loads(ov.read_text())
    assert set(mf["motor_friction"]) == {"viscous_N_m_s_per_rad", "coulomb_positive_N_m", "coulomb_negative_N_m"}
    assert mf["ball"]["rolling_resistance_coefficient"]["value"] == pytest.approx(
        out["parameters"]["rolling_resistance_coefficient"])
    assert "damping_N_m_s_per_rad" not in mf.get("motor", {})
    assert mf["motor_friction"]["coulomb_negative_N_m"]["value"] == pytest.approx(
        out["parameters"]["coulomb_negative_N_m"])
    # the overlay loads, and its friction law is the identified one
    from ballbeam.models.friction import FrictionLaw
    from ballbeam.models.spec import load_spec
    law = FrictionLaw.from_spec(load_spec(ov))
    assert law.coulomb_positive_N_m == pytest.approx(out["parameters"]["coulomb_positive_N_m"])
    # without --friction the grey box writes the 4-state damping, as before (K/R held as above: with it free, J_bm,
    # b and K/R of a linear model of this friction log scale together, to a negative J_bm on some slices)
    ov2 = tmp_path / "ov2" / "spec.toml"
    assert main(["identify", str(log), "--chain", "spec", "--fix", f"K_over_R_N_m_per_V={kr}", "--json", "--write-spec",
                 "--out", str(ov2.parent)]) == 0
    capsys.readouterr()
    t2 = tomllib.loads(ov2.read_text())
    assert "damping_N_m_s_per_rad" in t2["motor"] and "motor_friction" not in t2


# ---- the fit as reported (issue 24, item 5) -------------------------------------------------------------------
# A closed-loop log of a rig with friction whose noise is on the outputs only: the MuJoCo twin of a rig built
# from a spec that differs from the fit's start in every fitted parameter (J_bm +15 %, viscous friction 0.92 ->
# 0.75 N m s/rad, Coulomb levels 1.43/1.32 -> 1.20/1.55 N m, contact depth 5 -> 5.5 mm, rolling resistance
# 0.001 -> 0.002), under the thesis' state feedback on its true state, u = -K x + e (Sec. 5.3.1's Simulink
# loop), e 12 Hz band-limited noise at 2 V rms, 5 s at 1 kHz (the figures below within 0.3 points and 0.2 % of a 10 s
# log's); 1 mm white noise on x and the encoder's
# quantisation on theta, u logged as the motor got it. K/R is the datasheet's on the rig and held there in the
# fit (a known constant, as Ke, M and g: J_bm then follows from B[3]).
RIG_CHANGES = {"motor_friction.viscous_N_m_s_per_rad": 0.75, "motor_friction.coulomb_positive_N_m": 1.20,
               "motor_friction.coulomb_negative_N_m": 1.55, "ball.contact_depth_m": 0.0055,
               "ball.rolling_resistance_coefficient": 0.002}


@pytest.fixture(scope="module")
def state_feedback_log():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _idsim import simulate_plant

    from ballbeam.control.presets import preset
    from ballbeam.twin.mujoco_plant import MujocoPlant

    start = load_spec()
    m = start.motor
    rig = start.with_values({**RIG_CHANGES, "beam.inertia_kg_m2": start.inertia_total_kg_m2 * 1.15 - m.inertia_kg_m2})
    K = preset(start, "5.3.1").K_standard.ravel()
    e = bandlimited_noise(5.0, DT, cutoff_Hz=12.0, order=8, rms_V=2.0, seed=1)
    run = simulate_plant(MujocoPlant(rig, DT), e, DT, K, seed=7)
    return start, rig, K, run


def test_friction_fit_is_the_grey_box_with_friction_and_meets_the_criterion(state_feedback_log):
    start, rig, K, run = state_feedback_log
    m, f = rig.motor, rig.motor_friction
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    for k in ("motor_friction.viscous_N_m_s_per_rad", "motor_friction.coulomb_positive_N_m",
              "motor_friction.coulomb_negative_N_m", "ball.contact_depth_m"):
        sec, name = k.split(".")
        assert getattr(getattr(start, sec), name) != pytest.approx(getattr(getattr(rig, sec), name), rel=0.05), k
    res = identify(run["t"], run["u"], run["x"], run["theta"], run["e"], method="grey", feedback=K, spec=start,
                   friction=True, fixed={"K_over_R_N_m_per_V": kr})
    assert res.fit_kind == "closed-loop simulation of the grey box with friction"
    # measured 95.8 % / 98.8 %; the linear (A, B) by the same simulation 25 % / -97 %
    assert res.fit_percent["x"] >= 90 and res.fit_percent["theta"] >= 90, res.fit_percent
    lin = res.details["fit_linear_percent"]
    assert lin["x"] < res.fit_percent["x"] - 20 and lin["theta"] < res.fit_percent["theta"] - 20, lin
    J = rig.inertia_total_kg_m2
    a33 = -(f.viscous_N_m_s_per_rad + kr * m.back_emf_V_s_per_rad) / J
    assert res.A[3, 3] == pytest.approx(a33, rel=0.03)            # measured +1.2 %
    assert res.B[3, 0] == pytest.approx(kr / J, rel=0.03)          # measured +1.0 %
    assert res.parameters["coulomb_positive_N_m"] == pytest.approx(f.coulomb_positive_N_m, rel=0.15)   # -0.5 %
    assert res.parameters["coulomb_negative_N_m"] == pytest.approx(f.coulomb_negative_N_m, rel=0.15)   # -0.5 %
    assert res.warnings == []
    # the same log identified without friction: the linear grey box's own fit, and it is flagged
    lin_res = identify(run["t"], run["u"], run["x"], run["theta"], run["e"], method="grey", feedback=K, spec=start,
                       fixed={"K_over_R_N_m_per_V": kr})
    assert lin_res.fit_kind == "closed-loop simulation"
    assert min(lin_res.fit_percent.values()) < 50 and lin_res.warnings
