"""`ballbeam motor-curve`: each plant's steady speed at every Table 6.2 voltage, beside the table."""

import json

import numpy as np
import pytest

from ballbeam.control.deadzone import load_table
from ballbeam.tools.cli import main


@pytest.mark.parametrize("plant", ["twin", "nonlinear"])
def test_every_row_within_tolerance(plant, capsys):
    assert main(["motor-curve", "--plant", plant, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    rows = obj["rows"]
    t = load_table()
    assert len(rows) == 57
    # the rig's sign, exactly as the table (its first column is each row's voltage)
    assert [r["voltage_V"] for r in rows] == t[:, 0].tolist()
    assert [r["table_speed_rad_s"] for r in rows] == t[:, 1].tolist()
    for r in rows:   # Done-when (issue 14): within 10 % or 0.01 rad/s
        assert abs(r["speed_rad_s"] - r["table_speed_rad_s"]) <= max(0.1 * abs(r["table_speed_rad_s"]), 0.01), r
    assert obj["all_within_tolerance"] and obj["max_error_over_tolerance"] < 0.9


def test_plant_speed_is_the_law_steady_state(spec):
    # independent of the table: the measured speed is the closed-form steady state of the spec's law
    from ballbeam.twin.motor_curve import motor_curve

    m, f = spec.motor, spec.motor_friction
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    bt = f.viscous_N_m_s_per_rad + kr * m.back_emf_V_s_per_rad
    tab = np.array([[20.0, 0, 0], [-5.0, 0, 0], [1.3, 0, 0], [-1.3, 0, 0], [2.0, 0, 0]])
    c = motor_curve(spec, "twin", table=tab)
    for v, w in zip(c.voltage_V, c.speed_rad_s):
        drive = kr * spec.motor_friction.polarity * v
        expect = (max(drive - f.coulomb_positive_N_m, 0) + min(drive + f.coulomb_negative_N_m, 0)) / bt
        # at rest the soft friction constraint creeps at (1 - d) h tau/J: 2.2 urad/s at 1.3 V
        assert w == pytest.approx(expect, rel=1e-3, abs=3e-6), v


def test_bad_plot_path_is_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["motor-curve", "--save", str(tmp_path / "file" / "x.png")]) == 2    # under a file: no folder
    assert main(["motor-curve", "--physics-dt", "0.0003"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("ballbeam motor-curve: error:") for e in err)
