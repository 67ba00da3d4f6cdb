"""The MJCF model of the rig: generation, loading, rolling, the motor, and a random-input smoke run.

Reference numbers name their source: "closed form" (derived in the test or models/README.md),
"rig-facts" (shared/reference/rig-facts.md), "thesis <section>".
"""

import json
import os

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ballbeam.models import build
from ballbeam.models import model as mm


@pytest.fixture(scope="module")
def model_nf(spec):
    return mm.load_model(spec, friction=False)


@pytest.fixture(scope="module")
def held(model_nf):
    return mm.hold_beam(model_nf)


def test_committed_files_match_a_regeneration(tmp_path, spec):
    build.write_models(tmp_path, spec)
    committed = mm.model_path().parent
    for rel in build.build_all(spec):
        assert (tmp_path / rel).read_bytes() == (committed / rel).read_bytes(), (
            f"models/{rel} differs from a regeneration: run `ballbeam regenerate-models`")


def test_generation_is_deterministic(spec, tmp_path):
    # the same files from two other processes (other hash seeds, another working directory): no
    # dict or set order, clock or path leaks into the MJCF
    import hashlib
    import subprocess
    import sys

    here = {rel: hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()
            for rel, text in build.build_all(spec).items()}
    code = ("import hashlib, json\nfrom ballbeam.models import build\nfrom ballbeam.models.spec import load_spec\n"
            "print(json.dumps({r: hashlib.sha256(t.encode() if isinstance(t, str) else t).hexdigest() "
            "for r, t in build.build_all(load_spec()).items()}))")
    for seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", code], cwd=str(tmp_path), capture_output=True, text=True,
                             env={**os.environ, "PYTHONHASHSEED": seed}, timeout=120)
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout) == here


def test_loads_from_any_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for scene in (False, True):
        m = mujoco.MjModel.from_xml_path(str(mm.model_path(scene)))
        assert m.nu == 1 and m.nq == 8          # hinge + free ball
    assert os.getcwd() == str(tmp_path)


def test_load_model_is_the_committed_file(spec):
    a = mujoco.MjModel.from_xml_path(str(mm.model_path()))
    b = mm.load_model(spec)
    for f in ("dof_armature", "dof_damping", "dof_frictionloss", "geom_pos", "geom_size", "geom_quat",
              "body_mass", "body_inertia", "actuator_gainprm", "actuator_dynprm", "actuator_gear",
              "actuator_ctrlrange", "opt.timestep"):
        obj_a, obj_b = a, b
        for part in f.split("."):
            obj_a, obj_b = getattr(obj_a, part), getattr(obj_b, part)
        np.testing.assert_array_equal(obj_a, obj_b, err_msg=f)


def test_scene_has_cameras_and_marker(spec):
    m = mm.load_model(spec, scene=True)
    names = {m.camera(i).name for i in range(m.ncam)}
    assert {"front", "three_quarter", "top", "ball_track"} <= names
    d = mujoco.MjData(m)
    mm.place_ball(m, d, 0.0, 0.1)
    mm.set_reference_marker(m, d, 0.2)
    mujoco.mj_forward(m, d)
    ref = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "reference")]
    beam = d.xmat[mm.indices(m).beam_body].reshape(3, 3)
    along = beam.T @ (ref - d.xpos[mm.indices(m).beam_body])
    assert along[0] == pytest.approx(0.2, abs=1e-12)


def test_numbers_come_from_the_spec(spec, model_nf):
    ix = mm.indices(model_nf)
    # closed form: J_beam + J_motor (thesis eq. 3.9) about the hinge
    d = mujoco.MjData(model_nf)
    mujoco.mj_forward(model_nf, d)
    M = np.zeros((model_nf.nv, model_nf.nv))
    mujoco.mj_fullM(model_nf, d, M)
    assert M[ix.hinge_dof, ix.hinge_dof] == pytest.approx(spec.inertia_total_kg_m2, rel=1e-12)
    assert model_nf.body_mass[ix.ball_body] == spec.ball.mass_kg
    # closed form: 2/5 m Rb^2, a solid sphere
    np.testing.assert_allclose(model_nf.body_inertia[ix.ball_body], spec.ball_inertia_kg_m2, rtol=1e-12)
    assert model_nf.dof_damping[ix.hinge_dof] == spec.motor.damping_N_m_s_per_rad
    fr = mm.load_model(spec, friction=True)
    assert fr.dof_damping[ix.hinge_dof] == spec.motor_friction.viscous_N_m_s_per_rad
    mf = spec.motor_friction
    # the symmetric part of the Coulomb friction in frictionloss, the asymmetric part a constant motor torque
    assert fr.dof_frictionloss[ix.hinge_dof] == pytest.approx(0.5 * (mf.coulomb_positive_N_m + mf.coulomb_negative_N_m),
                                                             rel=1e-12)
    d = mujoco.MjData(fr)
    mujoco.mj_forward(fr, d)
    assert d.qfrc_actuator[ix.hinge_dof] == pytest.approx(-0.5 * (mf.coulomb_positive_N_m - mf.coulomb_negative_N_m),
                                                          rel=1e-9)
    # the geometry the rolling rests on: a1 and sqrt(Rb^2 - a1^2) (rig-facts, Table 3.1)
    z, a1 = mm.rest_height_m(model_nf, ix)
    assert a1 == pytest.approx(spec.ball.contact_depth_m, abs=1e-10)


def test_a_perturbed_spec_builds(spec):
    s2 = spec.with_values({"ball.radius_m": 0.0125, "beam.inertia_kg_m2": 0.025, "motor.inductance_H": 0.002})
    m = mm.load_model(s2)
    ix = mm.indices(m)
    assert m.geom_size[ix.ball_geom, 0] == 0.0125
    assert mm.rest_height_m(m, ix)[1] == pytest.approx(s2.ball.contact_depth_m, abs=1e-10)


def _cross(a, b):
    """a x b of two 3-vectors (np.cross costs ~40 us a call, most of a step's bookkeeping here)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _contact_slip(model, data, ix):
    """Largest speed of the ball's surface at a contact relative to the beam there (m/s)."""
    worst = 0.0
    v6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if ix.ball_geom not in (c.geom1, c.geom2):
            continue
        p = c.pos
        vb = data.qvel[ix.ball_dof:ix.ball_dof + 3]
        wb = data.xmat[ix.ball_body].reshape(3, 3) @ data.qvel[ix.ball_dof + 3:ix.ball_dof + 6]
        v_ball = vb + _cross(wb, p - data.xpos[ix.ball_body])
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, ix.beam_body, v6, 0)
        o = data.xpos[ix.beam_body]
        v_beam = v6[3:] + _cross(v6[:3], p - o)
        worst = max(worst, float(np.linalg.norm(v_ball - v_beam)))
    return worst


def _ball_normals(model, data, ball_geom):
    """The normal force (N) of each contact of the ball now (mm.ball_contacts' numbers, without its
    name lookups: the driven run below asks 12000 times)."""
    f = np.zeros(6)
    out = []
    for i in range(data.ncon):
        c = data.contact[i]
        if ball_geom in (c.geom1, c.geom2):
            mujoco.mj_contactForce(model, data, i, f)
            out.append(float(f[0]))
    return out


def _along_beam(model, ix, qpos):
    """(ball position along the beam m, beam angle rad) of recorded qpos rows (mm.ball_x_m over numpy)."""
    q = np.asarray(qpos)
    th = q[:, ix.hinge_qpos]
    return mm.ball_x_m(th, q[:, ix.ball_qpos], q[:, ix.ball_qpos + 2], mm.hinge_origin_m(model, ix), xp=np), th


@pytest.mark.parametrize("deg", [1, 2, 5, 10, 20])
def test_rolling_acceleration_on_a_held_beam(spec, held, deg):
    # closed form: x'' = g sin(theta) / (1 + 2/5 (Rb/a1)^2) (thesis eq. 3.5 with b1 = 0)
    ix = mm.indices(held)
    sink = mm.contact_sink_m(held)
    d = mujoco.MjData(held)
    th = np.radians(deg)
    mm.place_ball(held, d, -0.2, th, sink_m=sink)
    n = int(0.25 / held.opt.timestep)
    t, q, z, slip, normals = [], [], [], [], []
    for _ in range(n):
        mm.drive_beam(held, d, th, ix=ix)
        mujoco.mj_step(held, d)
        t.append(d.time)
        q.append(d.qpos.copy())
        # the ball centre's height in the beam's frame (mm._ball_rel's position, without its velocity)
        rot = d.xmat[ix.beam_body].reshape(3, 3)
        z.append(rot[:, 2] @ (d.qpos[ix.ball_qpos:ix.ball_qpos + 3] - d.xpos[ix.beam_body]))
        slip.append(_contact_slip(held, d, ix))
        normals.append([f[0] for f in mm.ball_contacts(held, d).values()])
    x = _along_beam(held, ix, q)[0]
    assert x[-1] == pytest.approx(mm.state4(held, d, ix)[0], abs=1e-15)
    assert z[-1] == pytest.approx(mm._ball_rel(held, d, ix)[0][2], abs=1e-15)
    acc = 2 * np.polyfit(t, x, 2)[0]
    exact = spec.environment.gravity_m_s2 * np.sin(th) / spec.rolling_factor
    assert acc == pytest.approx(exact, rel=0.005)
    assert all(len(f) == 2 and min(f) > 0 for f in normals), "the ball must touch both rails throughout"
    assert np.ptp(z) < 1e-6, "no bounce: the ball's height on the beam stays within 1 um"
    # rolling, not sliding: the surface speed at the contacts is tiny against the ball's speed
    assert max(slip) < 1e-3 * max(1.0, abs(np.gradient(x, t)[-1])), max(slip)


def test_driven_beam_tracks_the_exact_rolling_equation(spec, held):
    # closed form (README, "Rolling"): (1 + 2/5 (Rb/a1)^2) x'' = g sin th + x th'^2 - (d + 2/5 Rb^2/a1) th''
    # with d the ball centre's height above the hinge axis; beam driven at 0.2 sin(10 t): 2 rad/s peak
    from scipy.interpolate import CubicSpline

    ix = mm.indices(held)
    sink = mm.contact_sink_m(held)
    g, rb, a1 = spec.environment.gravity_m_s2, spec.ball.radius_m, spec.ball.contact_depth_m
    zb = mm.rest_height_m(held, ix)[0] - sink
    amp, w = 0.2, 10.0
    x0, v0 = -0.12, -(g * amp) / (spec.rolling_factor * w) + 0.08
    d = mujoco.MjData(held)
    mm.place_ball(held, d, x0, 0.0, theta_dot_rad_s=amp * w, x_dot_m_s=v0, sink_m=sink)
    ts, qs, ok = [0.0], [d.qpos.copy()], True
    for _ in range(int(3.0 / held.opt.timestep)):
        t = d.time
        mm.drive_beam(held, d, amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t), ix=ix)
        mujoco.mj_step(held, d)
        ts.append(d.time)
        qs.append(d.qpos.copy())
        f = _ball_normals(held, d, ix.ball_geom)
        ok &= len(f) == 2 and min(f) > 0
    assert ok, "the ball must stay on both rails"
    ts = np.array(ts)
    xs, ths = _along_beam(held, ix, qs)
    assert xs[0] == pytest.approx(x0, abs=1e-12) and xs[-1] == pytest.approx(mm.state4(held, d, ix)[0], abs=1e-15)
    th = CubicSpline(ts, ths)
    th1, th2 = th.derivative(), th.derivative(2)
    assert np.max(np.abs(th1(ts))) == pytest.approx(2.0, rel=0.01)

    knots, c = th.x, th.c             # the spline's cubic on each interval, for theta and its derivatives

    def rhs(t, y):
        i = min(max(int(np.searchsorted(knots, t)) - 1, 0), knots.size - 2)
        h = t - knots[i]
        c0, c1, c2, c3 = c[:, i]
        p0, p1, p2 = ((c0 * h + c1) * h + c2) * h + c3, (3 * c0 * h + 2 * c1) * h + c2, 6 * c0 * h + 2 * c1
        return [y[1], (g * np.sin(p0) + y[0] * p1 ** 2 - (zb + 0.4 * rb * rb / a1) * p2) / spec.rolling_factor]

    probe = np.linspace(0.0, ts[-1], 7)
    np.testing.assert_allclose([rhs(t, [0.1, 0.0])[1] for t in probe],
                               (g * np.sin(th(probe)) + 0.1 * th1(probe) ** 2 - (zb + 0.4 * rb * rb / a1) * th2(probe))
                               / spec.rolling_factor, rtol=1e-12, atol=1e-12)

    sol = solve_ivp(rhs, (0, ts[-1]), [x0, v0], t_eval=ts, rtol=1e-10, atol=1e-12)
    err = xs - sol.y[0]
    assert np.ptp(xs) > 0.05
    # measured 0.30 mm RMS over 3 s at the 0.25 ms step, 0.17 mm at 1 ms (the soft contacts shorten the
    # rolling radius by ~1 um)
    assert np.sqrt(np.mean(err ** 2)) < 0.5e-3


def _motor_only(model):
    """The model with gravity and contacts off: the beam is the motor's load, the ball floats."""
    import copy
    m = copy.deepcopy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


@pytest.mark.parametrize("step_s, tol", [(1e-4, 0.005), (1e-3, 0.03)])
def test_actuator_against_the_motor_equations(spec, model_nf, step_s, tol):
    # independent solution (closed form, exact for a held voltage) of L dI/dt + R I = V - Ke w, J_bm w' = Kt I - b w (thesis eq. 3.11-3.13).
    # At a 1 ms step the 0.34 ms electrical mode is integrated exactly over each step but
    # with the speed of the step's start, so the speed leads by up to ~2 % of its range; at 0.1 ms, 0.35 %.
    m = _motor_only(model_nf)
    m.opt.timestep = step_s
    ix = mm.indices(m)
    mo = spec.motor
    kt, ke, r, ind, b, j = (mo.torque_constant_N_m_per_A, mo.back_emf_V_s_per_rad, mo.resistance_ohm,
                            mo.inductance_H, mo.damping_N_m_s_per_rad, spec.inertia_total_kg_m2)

    def volts(t):
        return 10.0 if t < 0.05 else -6.0 + 4.0 * np.sin(60.0 * t)

    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ts, I, tau, w = [0.0], [0.0], [0.0], [0.0]
    dt = m.opt.timestep
    for _ in range(int(0.15 / dt)):
        d.ctrl[ix.actuator] = volts(d.time)
        mujoco.mj_step(m, d)
        ts.append(d.time)
        I.append(mm.motor_current_A(m, d, spec))
        w.append(d.qvel[ix.hinge_dof])
        mujoco.mj_forward(m, d)
        tau.append(mm.motor_torque_N_m(m, d))
    ts = np.array(ts)

    # exact solution of the linear ODE with the voltage held over each physics step (zero-order hold, as
    # the model applies ctrl): x_{k+1} = e^{F dt} x_k + F^-1 (e^{F dt} - I) G v_k, x = [w, I]
    from scipy.linalg import expm
    F = np.array([[-b / j, kt / j], [-ke / ind, -r / ind]])
    G = np.array([0.0, 1.0 / ind])
    E = expm(F * dt)
    H = np.linalg.solve(F, (E - np.eye(2)) @ G)
    y = np.zeros(2)
    ref = [y]
    for k in range(ts.size - 1):
        y = E @ y + H * volts(ts[k])
        ref.append(y)
    w_ref, i_ref = np.array(ref).T
    assert np.max(np.abs(np.array(w) - w_ref)) < tol * np.ptp(w_ref)
    skip = int(round(2e-3 / step_s))      # the first 2 ms: the current's rise is sampled once per step
    assert np.max(np.abs(np.array(I)[skip:] - i_ref[skip:])) < 2 * tol * np.ptp(i_ref)
    # the steady state exactly: I = (V - Ke w)/R and Kt I = b w  (closed form)
    if step_s < 1e-3:
        return
    m2 = _motor_only(model_nf)
    d2 = mujoco.MjData(m2)
    d2.ctrl[ix.actuator] = 10.0
    mujoco.mj_step(m2, d2, int(2.0 / m2.opt.timestep))
    w_ss = kt * 10.0 / (r * b + kt * ke)
    assert d2.qvel[ix.hinge_dof] == pytest.approx(w_ss, rel=1e-6)
    assert mm.motor_current_A(m2, d2, spec) == pytest.approx(b * w_ss / kt, rel=1e-6)
    mujoco.mj_forward(m2, d2)
    assert mm.motor_torque_N_m(m2, d2) == pytest.approx(kt * mm.motor_current_A(m2, d2, spec), rel=1e-6)  # Kt I


def test_friction_on_reproduces_the_table_6_2_fit(spec):
    # steady state of the Table 6.2 fit (rig spec [motor_friction]): Kt/R (V - Ke w) = b_f w + c_pos (w > 0),
    # b_f w - c_neg (w < 0); at rest below breakaway (closed form, written out here, not models.friction)
    m = _motor_only(mm.load_model(spec, friction=True))
    ix = mm.indices(m)
    mo, mf = spec.motor, spec.motor_friction
    kt, ke, r = mo.torque_constant_N_m_per_A, mo.back_emf_V_s_per_rad, mo.resistance_ohm
    bt = kt * ke / r + mf.viscous_N_m_s_per_rad
    for v in (1.0, 1.34, -1.34, 5.0, -5.0, 15.0, -15.0):
        d = mujoco.MjData(m)
        d.ctrl[ix.actuator] = v
        mujoco.mj_step(m, d, 3000)
        drive = kt / r * v
        w_ss = (max(0.0, drive - mf.coulomb_positive_N_m) + min(0.0, drive + mf.coulomb_negative_N_m)) / bt
        if w_ss == 0.0:
            # a deadbeat stick: below breakaway the soft constraint creeps at (1 - d) h tau/J: at the 0.25 ms
            # step 0.40 urad/s at 1 V, 0.54 at 1.34 V (measured; 1.6 urad/s at 1 V at 1 ms)
            assert abs(d.qvel[ix.hinge_dof]) < 1e-6, v
        else:
            assert d.qvel[ix.hinge_dof] == pytest.approx(w_ss, rel=1e-3), v


def test_twenty_seconds_of_random_input_raise_no_warning(spec):
    # menagerie test/model_test.py style: random controls within ctrlrange, a new one every step, no
    # data.warning; stepped by mujoco.rollout (the same mj_step with the same controls, in C: the Python
    # loop cost as much as the physics), which steps the MjData it is given, warnings included
    from mujoco import rollout

    for scene in (False, True):
        m = mm.load_model(spec, scene=scene)
        d = mujoco.MjData(m)
        mm.place_ball(m, d, 0.05, 0.0)
        n = int(20.0 / m.opt.timestep)
        lo, hi = m.actuator_ctrlrange[0]
        ctrl = np.random.default_rng(0).uniform(lo, hi, size=(n, m.nu))
        what = mujoco.mjtState.mjSTATE_FULLPHYSICS
        x0 = np.empty(mujoco.mj_stateSize(m, what))
        mujoco.mj_getState(m, d, x0, what)
        states, _ = rollout.rollout(m, d, x0[None], ctrl[None])
        assert d.time == pytest.approx(20.0) and states.shape[1] == n
        assert all(w.number == 0 for w in d.warning), [(i, w.number) for i, w in enumerate(d.warning) if w.number]
        assert np.all(np.isfinite(states)) and np.all(np.isfinite(d.qpos))


def test_few_contacts(spec):
    m = mm.load_model(spec)
    d = mujoco.MjData(m)
    mm.place_ball(m, d, 0.0, 0.0)
    assert d.ncon == 2          # the two rails, nothing else
    mm.place_ball(m, d, 0.34, 0.05)
    mujoco.mj_step(m, d, 200)
    assert d.ncon == 3          # and the stop at the end
