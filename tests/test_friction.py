"""The motor's friction law (models/friction.py): its fit to all of Table 6.2, its static band, and
the same law in the MuJoCo twin, the nonlinear plant and the dead-zone compensator."""

import mujoco
import numpy as np
import pytest

from ballbeam.control.deadzone import DeadZoneCompensator, load_table
from ballbeam.models import model as mm
from ballbeam.models.friction import FrictionLaw, fit_table, row_tolerance, table_in_model_sign


def _motor(spec):
    m = spec.motor
    return dict(K=m.torque_constant_N_m_per_A, Ke=m.back_emf_V_s_per_rad, R=m.resistance_ohm)


def test_fit_recomputes_the_spec(spec):
    v, w = table_in_model_sign(load_table(), spec.motor_friction.polarity)
    assert v.size == 57
    law, worst = fit_table(v, w, **_motor(spec))
    f = spec.motor_friction
    # the spec holds the fit rounded to 4 decimals (rig_spec.toml)
    assert law.viscous_N_m_s_per_rad == pytest.approx(f.viscous_N_m_s_per_rad, abs=6e-5)
    assert law.coulomb_positive_N_m == pytest.approx(f.coulomb_positive_N_m, abs=6e-5)
    assert law.coulomb_negative_N_m == pytest.approx(f.coulomb_negative_N_m, abs=6e-5)
    assert worst < 0.86          # measured 0.852: every row within its tolerance with 15 % to spare


def test_every_row_within_tolerance_closed_form(spec):
    # the spec's law against each row, the steady state written out here: K/R (V - Ke w) = b w +- c
    f, m = spec.motor_friction, _motor(spec)
    bt = f.viscous_N_m_s_per_rad + m["K"] * m["Ke"] / m["R"]
    v, w = table_in_model_sign(load_table(), f.polarity)
    for vi, wi in zip(v, w):
        drive = m["K"] / m["R"] * vi
        model = (max(drive - f.coulomb_positive_N_m, 0.0) + min(drive + f.coulomb_negative_N_m, 0.0)) / bt
        assert abs(model - wi) <= max(0.1 * abs(wi), 0.01) * 0.86, vi
    # the table's asymmetry (rig-facts): in the model's sign theta' < 0 starts at a lower voltage
    assert f.coulomb_negative_N_m < f.coulomb_positive_N_m
    assert np.array_equal(row_tolerance([0.0, 0.05, -1.0]), [0.01, 0.01, 0.1])


def test_symmetric_level_plus_bias_is_the_asymmetric_law():
    law = FrictionLaw(1.0, 1.43, 1.32)
    c, t0 = law.symmetric_N_m, law.bias_N_m
    assert -c + t0 == pytest.approx(-law.coulomb_positive_N_m)    # sliding forwards
    assert c + t0 == pytest.approx(law.coulomb_negative_N_m)      # sliding backwards
    assert (-c - t0, c - t0) == pytest.approx(law.static_band_N_m())


@pytest.mark.parametrize("side", [+1, -1])
def test_twin_holds_the_static_band_and_slides_beyond(spec, side):
    # an external torque on the hinge (ball off the beam, motor at 0 V): held just inside the band,
    # it turns the beam just outside it, on each side of the asymmetric band
    model = mm.load_model(spec, friction=True)
    ix = mm.indices(model)
    f = spec.motor_friction
    edge = f.coulomb_positive_N_m if side > 0 else f.coulomb_negative_N_m
    for frac, moves in ((0.98, False), (1.05, True)):
        d = mujoco.MjData(model)
        d.qpos[ix.ball_qpos + 2] = -10.0     # the ball far below, out of contact
        d.qfrc_applied[ix.hinge_dof] = side * frac * edge
        mujoco.mj_step(model, d, 500)
        w = d.qvel[ix.hinge_dof]
        if moves:
            assert side * w > 1e-3, (side, frac, w)
        else:
            # the soft constraint's creep, (1 - d) h tau/J = 1e-4 x 0.25 ms x 22 rad/s^2 = 0.55 urad/s (README;
            # measured 0.54 urad/s, 0.07 urad after 0.125 s)
            assert abs(w) < 1e-6 and abs(d.qpos[ix.hinge_qpos]) < 2e-7, (side, frac, w)


def test_no_creep_at_rest(spec):
    # Done-when (issue 14): a ball at 0.1 m on a level beam at 0 V moves less than 0.5 mm in 10 s
    from ballbeam.twin.mujoco_plant import MujocoPlant

    for crr in (0.0, spec.ball.rolling_resistance_coefficient):
        _creep(spec.with_values({"ball.rolling_resistance_coefficient": crr}))


def _creep(spec):
    from ballbeam.twin.mujoco_plant import MujocoPlant

    p = MujocoPlant(spec, 1e-3, friction=True)
    p.reset(0.1)
    x0, th0 = p.observe()
    for _ in range(10000):
        x, th = p.step(0.0)
    assert abs(x - x0) < 0.1e-3          # measured 0 (the rolling resistance holds it); 0.005 mm without it
    assert abs(th - th0) < 1e-6          # measured 0.09 urad at the 0.25 ms default (0.34 at 1 ms)


def test_compensator_and_law_agree_on_the_table(spec):
    # both read the table the same way round: in the model's sign theta' > 0 has the larger dead zone
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity)
    m, f = _motor(spec), spec.motor_friction
    edge_pos, edge_neg = comp(1e-9), -comp(-1e-9)            # the compensator's jump at 0, model sign
    assert edge_pos > edge_neg
    # each jump is the voltage the table says is the first to turn; the law's breakaway lies within a row
    assert f.coulomb_positive_N_m * m["R"] / m["K"] == pytest.approx(edge_pos, abs=0.2)
    assert f.coulomb_negative_N_m * m["R"] / m["K"] == pytest.approx(edge_neg, abs=0.2)
