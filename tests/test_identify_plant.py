"""The grey box with the friction as a plant (control/identify/plant.py): the closed-loop fit's model of
``identify --friction``, checked against closed forms: static friction holds, and without friction and at small
signals it is the linear grey box."""

import numpy as np
import pytest

from ballbeam.control.identify import grey_entries
from ballbeam.control.identify.plant import GreyPlant
from ballbeam.control.identify.simulation import _ZohPlant
from ballbeam.models.spec import load_spec

DT = 1e-3


def _params(spec, **kw):
    m, f = spec.motor, spec.motor_friction
    p = {"rolling_factor": spec.rolling_factor, "J_bm_kg_m2": spec.inertia_total_kg_m2,
         "damping_N_m_s_per_rad": f.viscous_N_m_s_per_rad, "K_over_R_N_m_per_V": m.torque_constant_N_m_per_A / m.resistance_ohm,
         "coupling_length_m": 0.0139, "coulomb_positive_N_m": f.coulomb_positive_N_m,
         "coulomb_negative_N_m": f.coulomb_negative_N_m, "rolling_resistance_coefficient": 1e-3}
    p.update(kw)
    return p


def test_static_friction_holds_the_beam_and_the_ball_at_rest():
    spec = load_spec()
    p = _params(spec)
    kr = p["K_over_R_N_m_per_V"]
    for v in (0.99 * p["coulomb_positive_N_m"] / kr, -0.99 * p["coulomb_negative_N_m"] / kr):
        plant = GreyPlant(p, spec, DT)
        ys = [plant.step(v) for _ in range(2000)]
        # the current's 0.34 ms rise against the friction held over each sample moves the shaft a little at first;
        # then it rests exactly (no creep), and the ball with it
        assert abs(ys[-1][1]) < 2e-6 and abs(ys[-1][1] - ys[100][1]) < 1e-13 and ys[-1][0] == 0.0, (v, ys[100], ys[-1])
    # just beyond the band the shaft turns, the way the torque pushes
    plant = GreyPlant(p, spec, DT)
    for _ in range(200):
        _, th = plant.step(1.02 * p["coulomb_positive_N_m"] / kr)
    assert th > 0
    # a ball on a level beam: the rolling resistance holds it (c_rr g per unit mass against no drive)
    plant = GreyPlant(p, spec, DT, x0=[0.1, 0.0, 0.0, 0.0])
    for _ in range(1000):
        x, _ = plant.step(0.0)
    assert x == 0.1


def test_without_friction_and_at_small_signals_it_is_the_linear_grey_box():
    spec = load_spec().with_values({"motor.inductance_H": 1e-9})   # ~ the linear model's quasi-static current
    p = _params(spec, coulomb_positive_N_m=0.0, coulomb_negative_N_m=0.0, rolling_resistance_coefficient=0.0)
    ent = grey_entries(p, spec)
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    B = np.zeros(4)
    for k, v in ent.items():
        i, j = int(k[2]), (int(k[4]) if k[0] == "A" else None)
        if j is None:
            B[i] = v
        else:
            A[i, j] = v
    lin, grey = _ZohPlant(A, B, DT), GreyPlant(p, spec, DT)
    rng = np.random.default_rng(0)
    u = np.repeat(rng.standard_normal(50) * 1e-3, 10)       # 0.5 s of small steps: micro-radians, micro-metres
    yl = np.array([lin.step(v) for v in u])
    yg = np.array([grey.step(v) for v in u])
    # the beam row is exact (measured 4e-6 of the swing); the ball row is semi-implicit Euler at the sample
    # against the exact map, O(dt) (measured 0.6 %)
    for o, rel in ((0, 0.01), (1, 1e-4)):
        scale = np.abs(yl[:, o]).max()
        assert scale > 0
        assert np.abs(yg[:, o] - yl[:, o]).max() < rel * scale, o
