"""ARS on the vector env (issue 16): a few iterations improve on the zero policy; the saved design
gives its gains back through the path `simulate --controller FILE` loads."""

from __future__ import annotations

import json

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402
from ballbeam.gym import _backend as B  # noqa: E402
from ballbeam.gym.ars import ARSConfig, ars, evaluate, save_design  # noqa: E402


def test_a_few_ars_iterations_improve_on_the_zero_policy(tmp_path):
    # 1.5 s episodes: the zero policy's cost is a closed form for any length, and three iterations over
    # three directions already gain a third of it back (measured: -3.91 against -6.0, at the spec's
    # 0.25 ms physics step as at the 1 ms one used here, the MJCF's own, a quarter of the MuJoCo steps;
    # four directions gave -3.94; with 3 s episodes, -6.9 against -12)
    from ballbeam.models.spec import spec_to_toml

    f = tmp_path / "1ms.toml"
    f.write_text(spec_to_toml({"sampling.physics_dt_s": 1e-3}))
    cfg = ARSConfig(n_directions=3, top=2, iterations=3, seed=0)
    venv = gym.make_vec(bg.ENV_ID, num_envs=6, vectorization_mode="vector_entry_point", duration_s=1.5, spec=str(f))
    assert venv.unwrapped.physics_dt_s == 1e-3
    res = ars(venv, cfg)
    # one evaluation: the zero policy on sub-envs 0-2, the learned one on 3-5, the same three episodes
    seeds = list(range(100, 103))
    ret = evaluate(venv, np.r_[np.zeros((3, 5)), np.tile(res.params, (3, 1))], seeds + seeds)
    zero, learned = ret[:3], ret[3:]
    # the zero policy leaves the ball at the pivot: 1.5 s at 0.2 m off, cost (0.2 / 0.1)^2 per s
    assert np.allclose(zero, -6.0, rtol=0.05)
    assert learned.mean() > zero.mean() + 1.0, (learned.mean(), zero.mean(), res.params)
    venv.close()


def test_saved_design_loads_back_to_the_same_gains(tmp_path):
    from ballbeam.control.linear import PHYSICAL
    from ballbeam.control.presets import DesignSpec, design

    spec = B.load_spec(None)
    d = design(spec, DesignSpec("state_feedback", PHYSICAL, "lqr", Q=(10, 1, 10, 1, 10), R=0.05))
    params = np.r_[d.K_standard.ravel(), d.ki]
    p = save_design(tmp_path / "ars.json", params, spec)
    assert json.loads(p.read_text())["structure"] == "state_feedback"
    ctrl, desc = B.make_controller(str(p), spec, 0.001, deadzone_comp=True)   # the loader simulate uses
    assert np.allclose(ctrl.K, params[:4], rtol=1e-6) and ctrl.ki == pytest.approx(params[4], rel=1e-6)
    with pytest.raises(FileExistsError):
        save_design(p, params, spec)
    with pytest.raises(ValueError, match="stabilise"):
        save_design(tmp_path / "bad.json", -params, spec)
