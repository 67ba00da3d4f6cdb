"""The physics step apart from the control period (issue 14, item 3): --physics-dt and its report."""

import json

import pytest

from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main

#: the physics step of the bundled spec (sampling.physics_dt_s), every plant's default
PHYSICS_DT_S = load_spec().sampling.physics_dt_s


@pytest.mark.parametrize("plant", ["twin", "nonlinear"])
def test_simulate_reports_the_physics_step(plant, tmp_path, capsys):
    assert main(["simulate", "--plant", plant, "--duration", "0.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["physics_dt_s"] == PHYSICS_DT_S
    out = tmp_path / "o"
    assert main(["simulate", "--plant", plant, "--duration", "0.5", "--physics-dt", "0.0005", "--json",
                 "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["physics_dt_s"] == 0.0005
    from ballbeam.models.runlog import read_log
    meta, _ = read_log(out / "run.csv")
    assert meta["physics_dt_s"] == 0.0005


def test_the_plants_step_at_the_physics_dt(spec):
    from ballbeam.twin.sim import Chain, make_plant

    for plant in ("twin", "nonlinear"):
        p = make_plant(plant, spec, 1e-3, Chain(physics_dt_s=2e-4))
        assert p.physics_dt_s == pytest.approx(2e-4) and p.n == 5


@pytest.mark.parametrize("bad", ["0.0003", "0", "-0.001", "0.002"])
def test_a_step_that_does_not_divide_the_period_is_one_line(bad, tmp_path, capsys):
    assert main(["simulate", "--duration", "0.1", "--physics-dt", bad, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--physics-dt" in err[0]
    assert not (tmp_path / "x").exists()
