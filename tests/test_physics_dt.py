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


def test_one_default_in_the_spec_read_everywhere(tmp_path):
    """sampling.physics_dt_s is the step of the MJCF, load_model, the scalar plants, the batch rigs and the
    gym envs, on both rigs; a spec of another step moves all of them (and the friction's solref with it)."""
    import numpy as np

    from ballbeam.models import model as mm
    from ballbeam.models.build import build_mjcf
    from ballbeam.models.lever_model import load_lever_model
    from ballbeam.models.spec import spec_to_toml
    from ballbeam.twin.batch_loop import LoopOptions, RigDraws, make_rig
    from ballbeam.twin.sim import Chain, make_plant

    assert load_spec().sampling.physics_dt_s == 2.5e-4 and load_spec("bb01").sampling.physics_dt_s == 1e-3
    other = tmp_path / "step.toml"
    other.write_text(spec_to_toml({"sampling.physics_dt_s": 5e-4}))
    gym = None
    try:
        import gymnasium as gym
        import ballbeam.gym as bg
    except ImportError:
        pass
    for spec in (load_spec(), load_spec("bb01"), load_spec(str(other))):
        h = spec.sampling.physics_dt_s
        dt = 1.0 / spec.sampling.control_rate_Hz
        xml, _ = build_mjcf(spec)
        assert f'<option timestep="{h:.12g}"' in xml
        lever = spec.layout == "lever_arm"
        m = load_lever_model(spec) if lever else mm.load_model(spec)
        assert m.opt.timestep == h
        if not lever:
            assert f'solreffriction="{2 * h:.12g} 1"' in xml
            np.testing.assert_array_equal(m.dof_solref[mm.indices(m).hinge_dof], [2 * h, 1.0])
            assert make_plant("nonlinear", spec, dt, Chain()).physics_dt_s == h
        assert make_plant("twin", spec, dt, Chain()).physics_dt_s == h
        one = np.ones(2)
        rig = make_rig(spec, RigDraws(one, one, one, one, 0 * one, 0 * one), dt, LoopOptions(duration_s=0.1))
        assert rig.physics_dt_s == h and rig.nsub == round(dt / h)
        if gym is not None:
            env = gym.make(bg.ENV_ID, spec=spec.source, duration_s=0.1).unwrapped
            venv = gym.make_vec(bg.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", spec=spec.source,
                                duration_s=0.1)
            assert env.physics_dt_s == venv.unwrapped.physics_dt_s == h
            venv.close()
    # and a run asks for another: load_model's friction time constant follows it
    m = mm.load_model(load_spec(), physics_dt_s=1e-3)
    assert m.opt.timestep == 1e-3
    np.testing.assert_array_equal(m.tendon_solref_fri[0], [2e-3, 1.0])
