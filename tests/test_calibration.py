"""Calibration tools (ballbeam.control.calibration) and 'ballbeam calibrate'."""

import json
import math

import numpy as np
import pytest

from ballbeam.control import calibration as cal
from ballbeam.control.deadzone import DeadZoneCompensator, load_table, steady_speed
from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main


def test_pendulum_gives_the_thesis_inertia():
    # Sec. 6.2.1, eq. 6.3 with rig-facts' reading: 0.381 kg, L = 0.364 m, T = 1.42 s -> 0.019 kg m^2
    r = cal.pendulum_inertia(mass_kg=0.381, pivot_to_com_m=0.364, period_s=1.42)
    assert r.inertia_centre_kg_m2 == pytest.approx(0.019, abs=5e-5)
    # the same from "14.2 s" as the time of 10 swings
    r10 = cal.pendulum_inertia(mass_kg=0.381, pivot_to_com_m=0.364, swings=10, total_time_s=14.2)
    assert r10.inertia_centre_kg_m2 == pytest.approx(r.inertia_centre_kg_m2)
    # closed form: I_pivot = T^2 m g L / (4 pi^2)
    assert r.inertia_pivot_kg_m2 == pytest.approx(1.42**2 * 0.381 * 9.81 * 0.364 / (4 * math.pi**2))


def test_pendulum_refuses_impossible_numbers():
    with pytest.raises(cal.CalibrationError, match="too short"):
        cal.pendulum_inertia(mass_kg=0.381, pivot_to_com_m=0.364, period_s=0.5)
    with pytest.raises(cal.CalibrationError):
        cal.pendulum_inertia(mass_kg=0.381, pivot_to_com_m=0.364)


def test_position_sensor_fit_recovers_a_line():
    v = np.linspace(0.5, 8.5, 15)
    x = -0.0778 * v + 0.35 + 1e-4 * np.random.default_rng(0).standard_normal(15)
    f = cal.position_sensor_fit(v, x)
    assert f.gain_m_per_V == pytest.approx(-0.0778, rel=5e-3)
    assert f.offset_m == pytest.approx(0.35, abs=1e-3)
    assert f.residual_std_m < 3e-4
    np.testing.assert_allclose(f(v), x, atol=5e-4)
    with pytest.raises(cal.CalibrationError):
        cal.position_sensor_fit([1, 1, 1], [0, 0.1, 0.2])


def test_divider_matches_eq_6_2():
    # Sec. 6.1.1: X = (1 - Vout/V) L, mid-beam 0, +-0.35 m at the ends of a 0.7 m wire
    x = cal.position_from_divider([9.0, 4.5, 0.0], supply_V=9.0, length_m=0.7)
    np.testing.assert_allclose(x, [-0.35, 0.0, 0.35])


def test_encoder_factor():
    # Sec. 6.1.2: 1000 lines x 4 x 100 = 400000 counts per output revolution
    assert cal.encoder_factor(lines=1000, decoding=4, gear_ratio=100) == pytest.approx(2 * math.pi / 400000)
    assert cal.encoder_factor_from_turn(400000, 2 * math.pi) == pytest.approx(2 * math.pi / 400000)


def _beam_run(b, tau_c, J=0.062, K=4.91, Ke=4.7746, R=4.7, dt=1e-3, T=6.0):
    n = int(T / dt)
    t = np.arange(n) * dt
    rng = np.random.default_rng(2)
    u = np.repeat(rng.uniform(-10, 10, n // 300 + 1), 300)[:n]
    th, w = 0.0, 0.0
    out = np.empty(n)
    for i in range(n):
        out[i] = th
        for _ in range(10):
            h = dt / 10
            acc = (K / R * u[i] - (K * Ke / R + b) * w - tau_c * math.tanh(w / 1e-3)) / J
            w += h * acc
            th += h * w
    return t, u, out


def test_damping_from_a_run():
    # closed form: the generating damping 1.5279 N m s/rad (Sec. 6.2.2) comes back
    t, u, th = _beam_run(1.5279, 0.0)
    r = cal.damping_from_run(t, u, th, inertia_kg_m2=0.062, torque_constant_N_m_per_A=4.91,
                             back_emf_V_s_per_rad=4.7746, resistance_ohm=4.7)
    assert r.damping_N_m_s_per_rad == pytest.approx(1.5279, rel=0.02)
    t, u, th = _beam_run(1.1418, 1.4073)
    r = cal.damping_from_run(t, u, th, inertia_kg_m2=0.062, torque_constant_N_m_per_A=4.91,
                             back_emf_V_s_per_rad=4.7746, resistance_ohm=4.7, coulomb=True)
    assert r.damping_N_m_s_per_rad == pytest.approx(1.1418, rel=0.05)
    assert r.coulomb_N_m == pytest.approx(1.4073, rel=0.05)


def test_deadzone_lookup_from_table_6_2():
    tab = load_table()
    r = cal.deadzone_from_sweep(tab[:, 0], tab[:, 1], K=4.91, Ke=4.7746, R=4.7)
    # eq. 6.4: 20 V / -3.199 rad/s = -6.251 V/(rad/s)
    assert r.slope_V_per_rad_s == pytest.approx(-6.251, abs=1e-3)
    # the third column of Table 6.2 comes back (rounded in the thesis to 0.01 V)
    order = np.argsort(-tab[:, 0])
    np.testing.assert_allclose(r.table[:, 2], tab[order, 2], atol=0.01)
    assert r.compensator.positive_edge_V == pytest.approx(1.2)
    assert r.viscous_N_m_s_per_rad is not None and r.coulomb_N_m > 1.0
    # the sweep's friction fit is the symmetric one of control.deadzone.fit_friction (relative speed error
    # over |V| > 2 V); the spec holds the asymmetric law fitted to every row (tests/test_friction.py), whose
    # mean Coulomb level lies within 15 % of it
    from ballbeam.control.deadzone import fit_friction
    spec = load_spec()
    b, tc = fit_friction(tab[:, 0], tab[:, 1], K=4.91, Ke=4.7746, R=4.7, polarity=-1)
    assert r.viscous_N_m_s_per_rad == pytest.approx(b, rel=1e-9)
    assert r.coulomb_N_m == pytest.approx(tc, rel=1e-9)
    mf = spec.motor_friction
    assert r.coulomb_N_m == pytest.approx(0.5 * (mf.coulomb_positive_N_m + mf.coulomb_negative_N_m), rel=0.15)


def test_deadzone_compensator_from_a_sweep_follows_the_polarity():
    """The sweep is in the rig's convention; the compensator takes the model's voltage."""
    tab = load_table()
    r = cal.deadzone_from_sweep(tab[:, 0], tab[:, 1], polarity=-1)
    ref = DeadZoneCompensator(polarity=-1)
    for u in (-8.0, -2.5, 0.7, 3.0, 12.0):   # the desired column is recomputed: rounding only
        assert r.compensator(u) == pytest.approx(ref(u), abs=0.02)
        assert r.compensator.table_inverse(u) == pytest.approx(ref.table_inverse(u), abs=0.02)
    # a rig wired the other way round (speeds of the opposite sign, polarity +1): the same
    # table inverse, now applied without the mirror; near the dead zone's uneven edges
    # (1.2 V and -1.4 V) the two differ, which catches a compensator built with the wrong sign
    r2 = cal.deadzone_from_sweep(tab[:, 0], -tab[:, 1], polarity=1)
    for u in (-8.0, -2.5, 0.7, 3.0, 12.0):
        assert r2.compensator(u) == pytest.approx(ref.table_inverse(u), abs=0.02), u
    assert abs(r2.compensator(0.7) - ref(0.7)) > 0.05


def test_sweep_speeds_from_a_stepped_run():
    K, Ke, R, b, tc = 4.91, 4.7746, 4.7, 1.1418, 1.4073
    levels = [20, 10, 5, 3, 1, -1, -3, -5, -10, -20]
    dt, hold = 1e-3, 2.0
    t = np.arange(int(len(levels) * hold / dt)) * dt
    u = np.repeat(levels, int(hold / dt)).astype(float)
    w = np.array([-steady_speed(v, K=K, Ke=Ke, R=R, b=b, tau_c=tc) for v in u])  # polarity -1
    th = np.cumsum(w) * dt
    v, s = cal.sweep_speeds(t, u, th)
    np.testing.assert_allclose(v, levels)
    exp = [-steady_speed(x, K=K, Ke=Ke, R=R, b=b, tau_c=tc) for x in levels]
    np.testing.assert_allclose(s, exp, atol=1e-6)


def test_cli_calibrate(capsys, tmp_path):
    assert main(["calibrate", "pendulum", "--period", "1.42", "--pivot-to-com", "0.364", "--mass", "0.381", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["inertia_centre_kg_m2"] == pytest.approx(0.019, abs=5e-5)
    assert main(["calibrate", "encoder", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["counts_per_rev"] == pytest.approx(400000)
    p = tmp_path / "pts.csv"
    p.write_text("voltage_V,position_m\n0,0.35\n4.5,0\n9,-0.35\n")
    assert main(["calibrate", "position-sensor", str(p), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gain_m_per_V"] == pytest.approx(-0.7 / 9)
    from ballbeam.models.spec import data_path
    out = tmp_path / "lookup.csv"
    assert main(["calibrate", "deadzone", str(data_path("table_6_2_motor_deadzone.csv")), "--save", str(out)]) == 0
    assert out.read_text().startswith("voltage_V,speed_rad_s,desired_voltage_V")
    assert main(["calibrate", "pendulum", "--period", "0.3", "--pivot-to-com", "0.364", "--mass", "0.381"]) == 2
