"""Sliding mode: the surface (closed form), reaching the boundary layer, no chatter, the twin step."""

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ballbeam.control.linear import PHYSICAL, matrices
from ballbeam.control.sliding_mode import SMCDesign, sliding_surface


def test_surface_puts_the_sliding_motion_and_the_layer_at_their_poles(spec):
    A, B, _, _ = matrices(spec, PHYSICAL)
    d = SMCDesign(sliding_poles=(-1.0, -2.0, -3.0), eta_V=3.0, layer_rate_rad_s=20.0)
    S = sliding_surface(A, B, d.sliding_poles)
    assert (S @ B).item() == pytest.approx(1.0, abs=1e-12)
    # inside the layer du = -(S A + eta/phi S) e: a linear loop with the sliding poles and -eta/phi
    Kin = S @ A + (d.eta_V / d.phi) * S
    e = np.sort(np.linalg.eigvals(A - B @ Kin).real)
    assert np.allclose(e, [-20.0, -3.0, -2.0, -1.0], rtol=1e-8)


def test_sliding_variable_reaches_its_layer_in_finite_time_and_stays(spec):
    """Nonlinear model, a constant matched disturbance delta < eta: |s| <= phi by (|s0| - phi)/(eta - delta)."""
    A, B, _, _ = matrices(spec, PHYSICAL)
    a30, a33, b3 = A[3, 0], A[3, 3], B[3, 0]
    g, rf = spec.environment.gravity_m_s2, spec.rolling_factor
    d = SMCDesign(layer_rate_rad_s=100.0)              # phi = 0.03 V s
    c = d.build(spec, 1e-3, 24.0)
    delta, r = 1.0, 0.1
    x0 = [0.0, 0.0, 0.15, 1.5]

    def rhs(t, s):
        x, xd, th, thd = s
        V = c.law(x, xd, th, thd, r, 0.0) + delta
        thdd = a30 * x * math.cos(th) + a33 * thd + b3 * V
        return [xd, (g * math.sin(th) + x * thd * thd) / rf, thd, thdd]

    T = 3.0
    sol = solve_ivp(rhs, (0.0, T), x0, t_eval=np.linspace(0, T, 3001), rtol=1e-9, atol=1e-12, max_step=1e-3)
    assert sol.success
    s = np.array([(c.law(*sol.y[:, i], r), c.s)[1] for i in range(sol.t.size)])
    V = np.array([c.law(*sol.y[:, i], r) for i in range(sol.t.size)]) + delta
    s0 = s[0]
    assert abs(s0) > 3 * c.phi                           # starts well outside the layer
    inside = np.flatnonzero(np.abs(s) <= c.phi)
    t_reach = sol.t[inside[0]]
    # the model's nonlinearity adds mu = s' - (delta - eta sat(s/phi)) (sin, cos, x theta'^2)
    S = np.array(c.S)
    sdot = np.array([S @ rhs(0.0, sol.y[:, i]) for i in range(sol.t.size)])
    mu = sdot - (delta - d.eta_V * np.clip(s / c.phi, -1.0, 1.0))
    mu_max = np.max(np.abs(mu[: inside[0] + 1]))
    assert mu_max < 0.2 * (d.eta_V - delta)
    bound = (abs(s0) - c.phi) / (d.eta_V - delta - mu_max)
    assert 0.8 * bound < t_reach <= bound + sol.t[1]      # measured: 0.98 of the bound (1 ms grid)
    assert np.all(np.abs(s[inside[0]:]) <= c.phi * (1 + 1e-6))
    assert np.max(np.abs(V)) < c.voltage_limit_V        # the law never needed the limit


def _total_variation(run, from_s):
    """The command's total variation per second from ``from_s`` to the end (V/s)."""
    u = run.data["u"]
    t = run.data["t"]
    tail = t >= from_s
    return float(np.sum(np.abs(np.diff(u[tail]))) / (t[-1] + t[1] - t[0] - from_s))


def test_boundary_layer_stops_the_dead_zone_chatter(spec):
    """On the twin (dead zone, friction, noise), the layer cuts the command's variation tenfold and more."""
    from ballbeam.control.deadzone import DeadZoneCompensator
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    # the 3 s after the 4 s approach (the sign law chatters from the start; over 7 to 14 s runs the ratio
    # is 14x to 19x whatever the length)
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity)
    sc = Scenario(duration_s=7.0, reference=Reference(kind="step", amplitude=0.2))
    tv = {}
    for name, rate in (("layer", SMCDesign().layer_rate_rad_s), ("sign", 1e6)):
        c = SMCDesign(layer_rate_rad_s=rate).build(spec, 1e-3, 24.0, deadzone=comp)
        tv[name] = _total_variation(simulate(spec, c, sc, plant="twin"), 4.0)
    assert tv["sign"] > 10.0 * tv["layer"]             # measured: 17x (2419 vs 140 V/s)


def test_default_smc_settles_the_0_3_m_step_on_the_twin(capsys):
    from ballbeam.models.spec import load_spec
    from ballbeam.tools.cli import main

    spec = load_spec()
    assert main(["simulate", "--controller", "sliding-mode", "--reference", "0.3", "--duration", "6", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    e = spec.electronics
    # measured: 3.69 s; 6 s leaves the 1 s hold of the settling test after the 5 s asked
    assert m["settling_time_5_s"] is not None and m["settling_time_5_s"] <= 5.0
    assert m["peak_voltage_V"] / e.amplifier_gain <= e.board_command_limit_V + 1e-9
    assert not m["left_beam"]


@pytest.mark.parametrize("name", ["mpc", "feedback-linearisation", "sliding-mode"])
def test_disturbance_estimate_makes_tracking_offset_free(spec, name):
    """A constant 1 V input disturbance on the exact ZOH model: the observer finds it, no offset remains."""
    if name == "mpc":
        pytest.importorskip("osqp", reason="the mpc extra (osqp) is not installed")
    from ballbeam.control.design import discretize
    from ballbeam.control.nonlinear_design import make_nonlinear_controller

    dt = 1e-3
    c, _ = make_nonlinear_controller(name, spec, dt, 24.0)
    A, B, _, _ = matrices(spec, PHYSICAL)
    Ad, Bd = discretize(A, B, dt)
    delta, r = 1.0, 0.1
    x = np.zeros(4)
    for _ in range(15000):
        u = c.step(x[0], x[2], r)
        x = Ad @ x + Bd[:, 0] * (u + delta)
    assert abs(x[0] - r) < 2e-8                               # measured: 1.5e-9 (mpc), 4e-11, 3e-12
    assert c.estimate()["disturbance_V"] == pytest.approx(delta, abs=1e-9)   # measured: 2.4e-11
