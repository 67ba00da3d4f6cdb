"""The vector env on mujoco.batch (issue 16): sub-env i of reset(seed=s) is the single env of seed s + i,
bit for bit (the same draws, the same arithmetic in numpy as in plain floats, MuJoCo's own step in both)."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402


def _pair(n, **kw):
    venv = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(bg.ENV_ID, **kw).unwrapped for _ in range(n)]
    return venv, singles


@pytest.mark.parametrize("kw", [
    dict(duration_s=0.4, reference="random_step", x0_range_m=0.05),
    dict(duration_s=0.3, reference="square", square_period_s=0.2, env_step_s=0.005,
         randomisation={"ball_mass": 0.1, "beam_inertia": 0.1, "motor_inertia": 0.1, "damping": 0.2,
                        "friction": 0.2, "noise": 0.3, "delay_s": (0.0, 0.005)}),
    dict(duration_s=0.3, env_step_s=0.01, randomisation={"delay_s": (0.002, 0.004)}),
    dict(duration_s=0.3, reference="random_step", randomisation={"coulomb_spread": 0.5, "friction": 0.2}),
    dict(duration_s=0.3, reference="random_step", randomisation={"sensor_gain": 0.05, "quantisation": True}),
])
def test_vector_equals_single_envs_bit_for_bit(kw):
    n, steps = 3, 100
    venv, singles = _pair(n, **kw)
    acts = np.random.default_rng(1).uniform(-0.5, 0.5, (steps, n, 1))    # +-12 V of the 24 V scale
    vo, vi = venv.reset(seed=10)
    so = np.array([e.reset(seed=10 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(vo, so)
    done = [False] * n
    resets = 0
    for k in range(steps):
        vo, vr, vt, vtr, vi = venv.step(acts[k])
        rows = []
        for i, e in enumerate(singles):
            if done[i]:                 # Gymnasium's NEXT_STEP autoreset, by hand
                o, info = e.reset()
                rows.append((o, 0.0, False, False, info))
                done[i] = False
                resets += 1
            else:
                o, r, t, tr, info = e.step(acts[k, i])
                rows.append((o, r, t, tr, info))
                done[i] = t or tr
        assert np.array_equal(vo, np.array([r[0] for r in rows])), k
        assert np.array_equal(vr, np.array([r[1] for r in rows])), k
        assert list(vt) == [r[2] for r in rows] and list(vtr) == [r[3] for r in rows]
        assert np.array_equal(vi["x_true_m"], [r[4]["x_true_m"] for r in rows])
        assert np.array_equal(vi["reference_m"], [r[4]["reference_m"] for r in rows])
    assert resets >= n            # the comparison went through at least one autoreset of each
    venv.close()


def test_vector_equals_single_at_two_physics_steps_a_period(tmp_path):
    """A 500 Hz loop over the default physics step: n physics steps a period, so a delay of more than
    a period and not a whole number of them is whole periods and some physics steps of the plant's own
    hold (MujocoPlant.delay_steps in the single env, the per-step controls of the batch)."""
    from ballbeam.models.spec import spec_to_toml
    f = tmp_path / "500Hz.toml"
    f.write_text(spec_to_toml({"sampling.control_rate_Hz": 500.0}))
    kw = dict(spec=str(f), duration_s=0.4, env_step_s=0.01, reference="random_step",
              randomisation={"delay_s": (0.0, 0.005), "noise": 0.2})
    venv, singles = _pair(3, **kw)
    n = round(2e-3 / singles[0].physics_dt_s)
    assert n >= 2 and venv.unwrapped.twin.nsub == n and singles[0].twin.substeps == n
    acts = np.random.default_rng(2).uniform(-0.5, 0.5, (30, 3, 1))
    for seed in range(20, 60, 3):   # a seed whose draws include more than a period, not a whole number of them
        so = np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
        delays = [e.episode.delay_steps for e in singles]
        if any(d > n and d % n for d in delays):
            break
    assert any(d > n and d % n for d in delays), delays
    vo, _ = venv.reset(seed=seed)
    assert np.array_equal(vo, so)
    for k in range(30):
        vo, vr, vt, vtr, vi = venv.step(acts[k])
        rows = [e.step(acts[k, i]) for i, e in enumerate(singles)]
        assert not any(r[2] or r[3] for r in rows)
        assert np.array_equal(vo, np.array([r[0] for r in rows])), k
        assert np.array_equal(vi["theta_true_rad"], [r[4]["theta_true_rad"] for r in rows]), k
    venv.close()


def test_vector_spaces_and_seeds_list():
    venv = gym.make_vec(bg.ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", duration_s=1.0)
    assert venv.observation_space.shape == (4, 4) and venv.action_space.shape == (4, 1)
    obs, info = venv.reset(seed=[3, 3, 4, 4])
    assert np.array_equal(obs[0], obs[1]) and venv.observation_space.contains(obs)
    obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert obs.shape == (4, 4) and r.shape == (4,) and info["t_s"].shape == (4,)
    venv.close()
