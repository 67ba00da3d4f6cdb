"""The MPC: agreement with the unconstrained discrete LQR, constraint satisfaction, the twin step."""

import json
import math
import sys

import control as ct
import numpy as np
import pytest
from scipy.signal import cont2discrete

pytest.importorskip("osqp", reason="the mpc extra (osqp) is not installed")

from ballbeam.control.linear import PHYSICAL, matrices  # noqa: E402
from ballbeam.control.mpc import MPC, MPCDesign, MPCProblem  # noqa: E402


def _independent_model(spec, Ts):
    """The physical model discretised by scipy (not the project's c2d path)."""
    A, B, _, _ = matrices(spec, PHYSICAL)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), Ts, method="zoh")
    return Ad, Bd


def _tight(**kw):
    return MPCDesign(eps=1e-8, max_iter=20000, time_limit_s=None, **kw)


def _converged(**kw):
    """Solved to 1e-5 with room to get there: on the closed loops below every solve ends "solved" (those
    where the constraints bind in up to 13k iterations); at _tight's 1e-8 most of those stopped at the
    20000-iteration cap instead (OSQP at a fixed rho), for the same tilt and inputs to 2e-4 of the limits."""
    return MPCDesign(eps=1e-5, max_iter=20000, time_limit_s=None, **kw)


def test_unconstrained_moves_are_the_discrete_lqr(spec):
    d = _tight()
    pb = MPCProblem(d, spec, 1e-3, spec.motor_voltage_limit_V)
    Ad, Bd = _independent_model(spec, pb.Ts)
    K, _, _ = ct.dlqr(Ad, Bd, np.diag(d.Q), np.array([[d.R]]))
    rng = np.random.default_rng(1)
    for _ in range(10):
        r = rng.uniform(-0.1, 0.1)
        dh = rng.normal(size=4) * np.array([0.02, 0.02, 0.01, 0.02])
        u, ok, z = pb.solve(dh, r)
        assert ok
        u_lqr = -a30_b3(spec) * r - float(K[0] @ dh)
        # no constraint near binding: the input far inside its limit, the slacks zero
        assert abs(u) < 0.5 * pb.u_limit_V and abs(z[pb.isl]) < 1e-6 and abs(z[pb.isl + 1]) < 1e-6
        assert u == pytest.approx(u_lqr, abs=1e-5 * max(1.0, abs(u_lqr)))   # measured: 2e-6 (OSQP eps 1e-8)


def a30_b3(spec):
    A, B, _, _ = matrices(spec, PHYSICAL)
    return A[3, 0] / B[3, 0]


def _closed_loop(pb, d0, r, steps, law):
    """Run the exact discrete model under ``law(state) -> u``; return states and inputs."""
    Ad, Bd = _independent_model(pb.spec, pb.Ts)
    xe = np.array([r, 0.0, 0.0, 0.0])
    x = xe + np.asarray(d0, dtype=float)
    xs, us = [x.copy()], []
    for _ in range(steps):
        u = law(x - xe, r)
        us.append(u)
        x = Ad @ x + Bd[:, 0] * u
        xs.append(x.copy())
    return np.array(xs), np.array(us)


def test_input_limit_holds_where_the_lqr_exceeds_it(spec):
    """A 0.6 m error: the LQR asks for more than the board can give; the MPC never does."""
    pb = MPCProblem(_converged(Q=(200.0, 1.0, 10.0, 1.0), R=0.01), spec, 1e-3, spec.motor_voltage_limit_V)
    U = spec.electronics.board_command_limit_V * spec.electronics.amplifier_gain
    assert pb.u_limit_V == pytest.approx(U)
    d0, r = (-0.6, 0.0, 0.0, 0.0), 0.3
    assert abs(pb.lqr_move(d0, r)) > 1.5 * U          # the constraint binds
    xs, us = _closed_loop(pb, d0, r, 150, lambda dh, r: pb.solve(dh, r)[0])
    assert np.all(np.abs(us) <= U * (1 + 1e-6))      # measured: 4e-9 over
    assert np.max(np.abs(us)) > 0.99 * U              # and it is used
    assert abs(xs[-1, 0] - r) < 0.01                  # still gets there


def test_soft_tilt_limit_holds_where_the_lqr_breaks_it(spec):
    """With a 3 deg tilt limit the LQR's closed loop tilts beyond it; the MPC's stays within."""
    lim = math.radians(3.0)
    pb = MPCProblem(_converged(theta_limit_rad=lim), spec, 1e-3, spec.motor_voltage_limit_V)
    d0, r = (-0.3, 0.0, 0.0, 0.0), 0.3
    xs_l, _ = _closed_loop(pb, d0, r, 300, lambda dh, r: min(max(pb.lqr_move(dh, r), -pb.u_limit_V), pb.u_limit_V))
    assert np.max(np.abs(xs_l[:, 2])) > 1.2 * lim
    slacks = []

    def law(dh, r):
        u, ok, z = pb.solve(dh, r)
        assert ok
        slacks.append(z[pb.isl])
        return u
    xs, _ = _closed_loop(pb, d0, r, 300, law)
    # the sampled tilt honours the limit to within the solver's tolerance (slack zero); between
    # samples the continuous tilt may overshoot it a little (ZOH): check the samples
    assert np.max(np.abs(xs[:, 2])) <= lim * (1 + 1e-3)    # measured: 2.9e-4 over
    assert max(slacks) < 1e-4                                # measured: 4e-8
    assert abs(xs[-1, 0] - r) < 0.01


def test_missing_osqp_is_a_one_line_hint(spec, monkeypatch):
    from ballbeam.control.nonlinear_design import make_nonlinear_controller
    from ballbeam.control.presets import DesignError

    monkeypatch.setitem(sys.modules, "osqp", None)
    with pytest.raises(DesignError, match=r"pip install 'ballbeam\[mpc\]'"):
        make_nonlinear_controller("mpc", spec, 1e-3, 24.0)


def test_runtime_holds_between_solves_and_rejects_nan(spec):
    from ballbeam.control.runtime import MeasurementError

    c = MPCDesign().build(spec, 1e-3, 24.0)
    assert isinstance(c, MPC) and c.problem.hold == 20
    us = [c.step(0.0, 0.0, 0.1) for _ in range(41)]
    # asked for at samples 0 and 20, each move is applied from the next sample for 20 samples
    assert us[0] == 0.0 and len(set(us[1:21])) == 1 and len(set(us[21:41])) == 1 and us[1] != us[21]
    assert c.solves == 2
    with pytest.raises(MeasurementError):
        c.step(float("nan"), 0.0, 0.1)
    c.reset()
    assert c.solves == 0


def test_applied_move_is_the_lqr_of_the_predicted_state(spec):
    """Where nothing binds, the move applied from sample k+1 is the discrete LQR's of the model's
    prediction of the state at k+1 (the state at k, the held move, one loop period: scipy's zoh)."""
    dt = 1e-3
    d = _tight()
    c = MPC(MPCProblem(d, spec, dt, spec.motor_voltage_limit_V))
    pb = c.problem
    Ad, Bd = _independent_model(spec, pb.Ts)
    K, _, _ = ct.dlqr(Ad, Bd, np.diag(d.Q), np.array([[d.R]]))
    A1, B1 = _independent_model(spec, dt)
    rng = np.random.default_rng(2)
    r = 0.05
    for _ in range(5):
        x, th = r + rng.uniform(-0.02, 0.02), rng.uniform(-0.01, 0.01)
        c.reset()
        u_held = c.step(x, th, r)              # sample 0: asks for a solve, holds 0 V meanwhile
        assert u_held == 0.0 and c.solves == 0
        c.between_samples()
        assert c.solves == 1
        # the observer starts at rest with no disturbance: the state at 0 is (x - r, 0, theta, 0)
        d0 = np.array([x - r, 0.0, th, 0.0])
        u_ss = -a30_b3(spec) * r
        d1 = A1 @ d0 + B1[:, 0] * (u_held - u_ss)
        u_lqr = u_ss - float(K[0] @ d1)
        assert abs(u_lqr) < 0.5 * pb.u_limit_V
        assert c.u_lin == pytest.approx(u_lqr, abs=1e-5 * max(1.0, abs(u_lqr)))


def test_solving_in_the_idle_time_changes_nothing(spec):
    """between_samples (the rig loop's idle time) and the lazy solve at the next step: the same moves."""
    ref = [0.0] * 30 + [0.2] * 70 + [0.25 + 0.001 * k for k in range(60)]
    x = 0.01 * np.sin(np.arange(len(ref)) / 7.0)
    th = 0.005 * np.cos(np.arange(len(ref)) / 5.0)
    runs = []
    for idle in (False, True):
        c = MPCDesign().build(spec, 1e-3, spec.motor_voltage_limit_V)
        us = []
        for k, r in enumerate(ref):
            us.append(c.step(float(x[k]), float(th[k]), r))
            if idle:
                c.between_samples()
        runs.append((us, c.solves))
    assert runs[0][0] == runs[1][0]
    # the ramp asks for a solve every sample; only the idle run solves the last sample's too
    assert runs[0][1] > 60 and runs[1][1] == runs[0][1] + 1


def test_design_save_and_load_roundtrip(tmp_path, capsys):
    from ballbeam.tools.cli import main

    f = tmp_path / "m.json"
    assert main(["design", "--structure", "mpc", "--horizon", "12", "--Q", "5,1,10,1", "--R", "0.1",
                 "--save", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["horizon"] == 12 and json.loads(f.read_text())["Q"] == [5.0, 1.0, 10.0, 1.0]
    from ballbeam.control.nonlinear_design import load_nonlinear_design
    assert load_nonlinear_design(f) == MPCDesign(horizon=12, Q=(5.0, 1.0, 10.0, 1.0), R=0.1)
    assert main(["design", "--structure", "mpc", "--eta", "3"]) == 2
    assert "takes no --eta" in capsys.readouterr().err


def test_default_mpc_settles_the_0_3_m_step_on_the_twin(capsys):
    from ballbeam.models.spec import load_spec
    from ballbeam.tools.cli import main

    spec = load_spec()
    assert main(["simulate", "--controller", "mpc", "--reference", "0.3", "--duration", "5", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    e = spec.electronics
    # measured: 2.17 s (README); 5 s leaves the 1 s hold of the settling test after the 3 s asked
    assert m["settling_time_5_s"] is not None and m["settling_time_5_s"] <= 3.0
    assert m["peak_voltage_V"] / e.amplifier_gain <= e.board_command_limit_V + 1e-9
    assert not m["left_beam"]


def test_soft_tilt_limit_holds_on_the_twin(tmp_path, capsys):
    """0.6 m step (-0.3 to 0.3 m) on the twin with a 3 deg tilt limit: the tilt stays at it (within 3 %)."""
    from ballbeam.tools.cli import main

    f = tmp_path / "tilt3.json"
    f.write_text(json.dumps({"structure": "mpc", "theta_limit_rad": math.radians(3.0)}))
    # the tilt peaks in the first second: 2 s of the free MPC; the limited one settles at 2.95 s and holds to 5 s
    args = ["simulate", "--reference", "0.3", "--x0", "-0.3", "--json", "--controller"]
    assert main([*args, "mpc", "--duration", "2"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert main([*args, str(f), "--duration", "5"]) == 0
    lim = json.loads(capsys.readouterr().out)
    assert max(abs(free["tilt_min_deg"]), free["tilt_max_deg"]) > 2.5 * 3.0     # unconstrained: 9.6 deg
    assert max(abs(lim["tilt_min_deg"]), lim["tilt_max_deg"]) <= 3.0 * 1.03    # measured: 3.07 deg
    assert lim["settling_time_5_s"] is not None and not lim["left_beam"]
