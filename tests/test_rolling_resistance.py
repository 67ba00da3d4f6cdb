"""The ball's rolling resistance on the wires (issue 14, item 5): the same Coulomb law on both plants,
large-signal rolling still the exact equation with it, and the ball held at rest below it."""

import mujoco
import numpy as np
import pytest

from ballbeam.models import model as mm
from ballbeam.twin.plants import NonlinearPlant


def _theory(spec, deg):
    # rf x'' = g sin(theta) - c_rr g while rolling forwards: a constant force c_rr M g (models/build.py)
    g, c = spec.environment.gravity_m_s2, spec.ball.rolling_resistance_coefficient
    return max(g * np.sin(np.radians(deg)) - c * g, 0.0) / spec.rolling_factor


def test_spec_field_and_model(spec):
    m = mm.load_model(spec, friction=True)
    c = spec.ball.rolling_resistance_coefficient
    assert m.tendon_frictionloss[0] == pytest.approx(c * spec.ball.mass_kg * spec.environment.gravity_m_s2, rel=1e-12)
    assert mm.load_model(spec, friction=False).tendon_frictionloss[0] == 0.0
    assert "assumed" in spec.sources["ball.rolling_resistance_coefficient"]


@pytest.mark.parametrize("deg", [0.1, 1.0, 3.0])
def test_twin_rolls_by_the_exact_equation_with_resistance(spec, deg):
    held = mm.hold_beam(mm.load_model(spec, friction=True))
    ix = mm.indices(held)
    d = mujoco.MjData(held)
    a = np.radians(deg)
    mm.place_ball(held, d, -0.3, a)
    ts, xs = [], []
    for _ in range(int(round(1.0 / held.opt.timestep))):     # 1 s at the model's step
        mm.drive_beam(held, d, a, ix=ix)
        mujoco.mj_step(held, d)
        ts.append(d.time)
        xs.append(mm.state4(held, d, ix)[0])
    ts, xs = np.array(ts), np.array(xs)
    sel = ts > 0.3
    acc = 2 * np.polyfit(ts[sel], xs[sel], 2)[0]
    assert acc == pytest.approx(_theory(spec, deg), rel=1e-3)      # measured -0.027 %, as without it
    # and it is not the frictionless one: the resistance is 5-40 % of the drive at these tilts
    assert acc < 0.99 * _theory(spec.with_values({"ball.rolling_resistance_coefficient": 0.0}), deg)


@pytest.mark.parametrize("plant", ["twin", "nonlinear"])
def test_ball_held_below_the_resistance(spec, plant):
    # a tilt of 0.03 deg pulls with g sin = 0.0051 m/s^2 per unit mass, under c_rr g = 0.0098: it holds
    from ballbeam.twin.mujoco_plant import MujocoPlant

    th0 = np.radians(0.03)
    p = MujocoPlant(spec, 1e-3) if plant == "twin" else NonlinearPlant(spec, 1e-3)
    p.reset(0.1, th0)
    x0 = p.observe()[0]
    for _ in range(2000):
        x, th = p.step(0.0)     # the motor's static friction holds the beam at its tilt
    assert abs(x - x0) < 1e-5 and abs(th - th0) < 1e-5


def test_nonlinear_plant_rolls_with_the_same_resistance(spec):
    deg = 1.0
    p = NonlinearPlant(spec, 1e-3)
    p.reset(-0.3, np.radians(deg))
    xs = []
    for _ in range(1000):
        xs.append(p.step(0.0)[0])
    t = np.arange(1, 1001) * 1e-3
    acc = 2 * np.polyfit(t, np.array(xs), 2)[0]
    assert acc == pytest.approx(_theory(spec, deg), rel=2e-3)
