"""identify --method grey --friction (issue 14, item 6) on a closed-loop log of the twin with its friction.

The acceptance run: the MuJoCo twin with the full chain and noise, the motor's Table 6.2 friction ON and the
dead-zone compensation ON (the compensated voltage is the logged u, what the motor got), the Sec. 5.3.1 state
feedback plus the thesis' 12 Hz band-limited excitation at 1 V rms, 20 s at 1 kHz. The truth is the spec's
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

    def run(exc_seed, noise_seed, chain=Chain()):
        exc = bandlimited_noise(20.0, DT, cutoff_Hz=12.0, order=8, rms_V=1.0, seed=exc_seed)
        r = simulate(spec, ctrl(), Scenario(duration_s=20.0, excitation_V=exc), plant="twin", chain=chain,
                     seed=noise_seed)
        assert not r.left_beam
        return r.data
    return {"spec": spec, "ctrl": ctrl, "fit": run(1, 11), "val": run(2, 12),
            "val_truth_noiseless": run(2, 0, Chain(noise=False)), "chain": LoopChain.from_spec(spec)}


def test_grey_box_with_friction_on_a_friction_twin_log(runs):
    spec, D = runs["spec"], runs["fit"]
    m, f = spec.motor, spec.motor_friction
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    start = spec.with_values(START)
    res = identify(D["t"], D["u"], D["x"], D["theta"], D["e"], method="grey", spec=start, controller=runs["ctrl"](),
                   chain=runs["chain"], friction=True, fixed={"K_over_R_N_m_per_V": kr})
    J = spec.inertia_total_kg_m2
    a33 = -(f.viscous_N_m_s_per_rad + kr * m.back_emf_V_s_per_rad) / J
    assert res.A[3, 3] == pytest.approx(a33, rel=0.03)          # measured -1.4 %
    assert res.B[3, 0] == pytest.approx(kr / J, rel=0.03)        # measured -1.3 %
    p, se = res.parameters, res.stderr
    # the issue asks 15 %; 5 % here, measured +0.5 % and +0.6 %
    assert p["coulomb_positive_N_m"] == pytest.approx(f.coulomb_positive_N_m, rel=0.05)
    assert p["coulomb_negative_N_m"] == pytest.approx(f.coulomb_negative_N_m, rel=0.05)
    for k in ("coulomb_positive_N_m", "coulomb_negative_N_m", "damping_N_m_s_per_rad", "J_bm_kg_m2"):
        assert 0 < se[k] < 0.1 * p[k], k
    # A[3,3] carries the viscous part: the damping parameter is the viscous friction, not the 4-state b
    assert p["damping_N_m_s_per_rad"] == pytest.approx(f.viscous_N_m_s_per_rad, rel=0.1)
    assert res.parameters["rolling_factor"] == pytest.approx(spec.rolling_factor, rel=0.01)   # measured -0.1 %
    # the ball's rolling resistance on the wires (the twin's tendon frictionloss), from a start 3x off
    crr = spec.ball.rolling_resistance_coefficient
    assert p["rolling_resistance_coefficient"] == pytest.approx(crr, rel=0.25), p["rolling_resistance_coefficient"]
    assert se["rolling_resistance_coefficient"] > 0
    # the beam block's free run from the logged u and x, stick-slip included
    assert res.details["beam_decoupled_fit_percent"] > 90
    # closed loop, free run on the validation log, the identified grey box as fitted (control/identify/plant.py)
    V = runs["val"]
    fit, kind, _ = validate(res.A, res.B, V["t"], V["u"], V["x"], V["theta"], V["e"], controller=runs["ctrl"](),
                            chain=runs["chain"], grey=(p, spec))
    assert kind == "closed-loop simulation with the controller and the signal chain"
    # a perfect model's free run, the twin itself without noise, gets 73 % / 72 % on this log: the stick-slip
    # under the loop's unmeasured noise sets the ceiling (benchmarks/study_identify_ceiling.py), below the 90 %
    T = runs["val_truth_noiseless"]
    truth = {"x": fit_percent(V["x"], T["x"]), "theta": fit_percent(V["theta"], T["theta"])}
    assert truth["x"] < 90 and truth["theta"] < 90, truth
    # the identified model reaches it: measured 74.8 % / 68.2 % against 72.9 % / 72.2 %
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
    import json
    import tomllib

    from ballbeam.models.runlog import write_log
    from ballbeam.tools.cli import main

    log = tmp_path / "run.csv"
    D = runs["fit"]
    write_log(log, {k: D[k] for k in ("t", "u", "x", "theta", "e", "reference")}, {"source": "test"})
    m = runs["spec"].motor
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    ov = tmp_path / "ov.toml"
    assert main(["identify", str(log), "--friction", "--chain", "spec", "--controller", "5.3.1", "--deadzone-comp",
                 "on", "--fix", f"K_over_R_N_m_per_V={kr}", "--json", "--write-spec", str(ov)]) == 0
    out = json.loads(capsys.readouterr().out)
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
    # without --friction the grey box writes the 4-state damping, as before
    ov2 = tmp_path / "ov2.toml"
    assert main(["identify", str(log), "--chain", "spec", "--json", "--write-spec", str(ov2)]) == 0
    capsys.readouterr()
    t2 = tomllib.loads(ov2.read_text())
    assert "damping_N_m_s_per_rad" in t2["motor"] and "motor_friction" not in t2
