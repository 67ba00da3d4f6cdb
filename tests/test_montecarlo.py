"""Monte-Carlo over mujoco.batch: the batch's simulations are the scalar twin's, perturbed."""

import json

import numpy as np
import pytest

from ballbeam.control.deadzone import DeadZoneCompensator
from ballbeam.control.presets import preset
from ballbeam.control.runtime import make_controller
from ballbeam.models.spec import load_spec
from ballbeam.twin.montecarlo import Perturbation, monte_carlo
from ballbeam.twin.scenario import Reference, Scenario
from ballbeam.twin.sim import Chain, simulate

#: the physics step of the bundled spec (sampling.physics_dt_s), every plant's default
PHYSICS_DT_S = load_spec().sampling.physics_dt_s

NONE = Perturbation(0, 0, 0, 0, 0, 0)


@pytest.mark.parametrize("physics_dt_s", [None, 1e-3])
def test_unperturbed_batch_equals_the_scalar_twin(spec, physics_dt_s):
    # with no perturbation and no noise, every simulation of the batch is the scalar twin run, bit for
    # bit: the same signal-chain constants (models.chain), the same physics at the same step (the
    # plants' default, or --physics-dt 0.001), the same controller
    d = preset(spec, "4.4.2")
    res = monte_carlo(spec, d, nsim=3, duration_s=2.0, perturbation=NONE, noise=False, nthread=1, record_every=1,
                      keep_traces=True, physics_dt_s=physics_dt_s)
    assert res.physics_dt_s == (physics_dt_s or PHYSICS_DT_S)
    ctrl = make_controller(d, 1e-3, spec.motor_voltage_limit_V, deadzone=DeadZoneCompensator())
    run = simulate(spec, ctrl, Scenario(duration_s=2.0, reference=Reference(amplitude=0.2)), plant="twin",
                   chain=Chain(noise=False, physics_dt_s=physics_dt_s))
    for k, col in (("x", "x_true"), ("theta", "theta_true"), ("u", "u")):
        for i in range(3):
            assert np.array_equal(res.traces[k][:, i], run.data[col]), (k, i)
    m = run.metrics()
    for k in ("tilt_max_deg", "tilt_min_deg", "rms_voltage_V", "steady_state_error_m"):
        assert np.array_equal(res.metrics[k], np.full(3, m[k])), k


def test_perturbations_are_drawn_and_reproducible(spec):
    d = preset(spec, "4.6")
    a = monte_carlo(spec, d, nsim=6, duration_s=0.3, seed=1)
    b = monte_carlo(spec, d, nsim=6, duration_s=0.3, seed=1)
    for k in a.parameters:
        np.testing.assert_array_equal(a.parameters[k], b.parameters[k])
        assert np.unique(a.parameters[k]).size == 6, k          # each simulation its own value
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    # the drawn spread is the requested one (relative std 0.2 of the damping) within sampling error
    c = monte_carlo(spec, d, nsim=400, duration_s=0.002, seed=2)
    rel = c.parameters["damping_N_m_s_per_rad"] / np.median(c.parameters["damping_N_m_s_per_rad"])
    assert np.std(rel) == pytest.approx(0.2, rel=0.15)


def test_the_friction_draw_scales_both_coulomb_levels(spec):
    # a simulation of the batch with only the friction perturbed is the scalar twin of a spec whose two
    # Coulomb levels (models/friction.py's asymmetric law) are both scaled by that simulation's draw
    d = preset(spec, "4.4.2")
    only = Perturbation(0, 0, 0, 0, 0.3, 0)
    res = monte_carlo(spec, d, nsim=2, duration_s=1.0, perturbation=only, noise=False, nthread=1, record_every=1,
                      keep_traces=True, seed=3)
    f = spec.motor_friction
    for i in range(2):
        cp, cn = res.parameters["coulomb_positive_N_m"][i], res.parameters["coulomb_negative_N_m"][i]
        assert cp / f.coulomb_positive_N_m == pytest.approx(cn / f.coulomb_negative_N_m, rel=1e-12)
        assert cp / f.coulomb_positive_N_m != pytest.approx(1.0, abs=1e-3)
        sp = spec.with_values({"motor_friction.coulomb_positive_N_m": cp, "motor_friction.coulomb_negative_N_m": cn})
        ctrl = make_controller(d, 1e-3, spec.motor_voltage_limit_V, deadzone=DeadZoneCompensator())
        run = simulate(sp, ctrl, Scenario(duration_s=1.0, reference=Reference(amplitude=0.2)), plant="twin",
                       chain=Chain(noise=False))
        np.testing.assert_allclose(res.traces["theta"][:, i], run.data["theta_true"], rtol=0, atol=1e-9)


def test_the_command_reports_its_physics_step(capsys):
    from ballbeam.tools.cli import main

    args = ["montecarlo", "--nsim", "2", "--duration", "0.5", "--no-progress", "--json"]
    assert main(args) == 0 and json.loads(capsys.readouterr().out)["physics_dt_s"] == PHYSICS_DT_S
    assert main(args + ["--physics-dt", "0.0005"]) == 0
    assert json.loads(capsys.readouterr().out)["physics_dt_s"] == 0.0005
    assert main(args + ["--physics-dt", "0.0007"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "divisor of the control period" in err


def test_the_help_prints(capsys):
    # argparse expands % in help texts: a bare one made `ballbeam montecarlo --help` a traceback
    from ballbeam.tools.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["montecarlo", "--help"])
    assert exc.value.code == 0 and "--physics-dt" in capsys.readouterr().out
