"""The vector env on mujoco.batch with ``spec="bb01"`` (the lever-arm layout, issue 19 item 4): each
sub-env is the single env of its seed, against Gymnasium's own SyncVectorEnv of single envs, bit for
bit (the same draws, the plant's own placing, models.lever_model.true_state over the batch's qpos);
theta is the servo's angle and info carries the beam's alpha; a designed LQR drives it."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402

INFO_KEYS = ("t_s", "x_true_m", "theta_true_rad", "alpha_true_rad", "board_V", "motor_V", "reference_m")


def _pair(n, **kw):
    venv = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", spec="bb01", **kw)
    sync = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="sync", spec="bb01", **kw)
    return venv, sync


def _compare(venv, sync, acts, seed):
    """Step both with ``acts`` (steps, n, 1); the largest |difference| of the observations and of the
    infos' values, and how many sub-env episodes ended."""
    vo, vi = venv.reset(seed=seed)
    so, si = sync.reset(seed=seed)
    d_obs = np.abs(vo - so).max()
    d_info = max(np.abs(vi[k] - si[k]).max() for k in INFO_KEYS)
    ended = 0
    for a in acts:
        vo, vr, vt, vtr, vi = venv.step(a)
        so, sr, st, str_, si = sync.step(a)
        assert venv.observation_space.contains(vo)
        assert list(vt) == list(st) and list(vtr) == list(str_)
        d_obs = max(d_obs, np.abs(vo - so).max(), np.abs(vr - sr).max())
        d_info = max(d_info, max(np.abs(vi[k] - si[k]).max() for k in INFO_KEYS))
        ended += int(np.sum(vt | vtr))
    return d_obs, d_info, ended


@pytest.mark.parametrize("kw", [
    dict(duration_s=0.3, reference="random_step", x0_range_m=0.05),
    dict(duration_s=0.3, reference="square", square_period_s=0.2, noise=False),
    dict(duration_s=0.3, randomisation={"ball_mass": 0.1, "beam_inertia": 0.1, "motor_inertia": 0.1,
                                        "damping": 0.2, "coulomb_spread": 0.5, "noise": 0.3,
                                        "delay_s": (0.0, 0.03), "sensor_gain": 0.05, "quantisation": True}),
])
def test_vector_equals_gymnasiums_sync_vector_of_single_envs(kw):
    """Measured: no difference at all (the same MuJoCo steps, the same arithmetic), through the
    NEXT_STEP autoreset of every sub-env (each resets on its own when its episode ends)."""
    n = 3
    venv, sync = _pair(n, **kw)
    acts = np.random.default_rng(4).uniform(-0.4, 0.4, (70, n, 1))   # +-4 V of the 10 V scale
    d_obs, d_info, ended = _compare(venv, sync, acts, seed=7)
    assert d_obs == 0.0 and d_info == 0.0
    assert ended >= 2 * n            # two episodes of each went by: autoresets compared too
    venv.close()
    sync.close()


def test_one_sub_env_resets_alone_and_the_others_run_on():
    """A sub-env driven into the servo's limit terminates and autoresets while the others carry on:
    still the single envs', and only its step counter starts over."""
    n = 3
    venv, sync = _pair(n, duration_s=2.0, noise=False)
    acts = np.zeros((60, n, 1))
    acts[:, 1, 0] = 1.0             # sub-env 1 only: full volts until the servo passes its limit
    vo, _ = venv.reset(seed=3)
    sync.reset(seed=3)
    u = venv.unwrapped
    terminated_at = None
    for k, a in enumerate(acts):
        vo, vr, vt, vtr, vi = venv.step(a)
        so, sr, st, _, si = sync.step(a)
        assert np.array_equal(vo, so) and np.array_equal(vi["alpha_true_rad"], si["alpha_true_rad"]), k
        if terminated_at is None and vt.any():
            assert list(vt) == [False, True, False]
            terminated_at = k
        if terminated_at is not None and k == terminated_at + 1:     # the NEXT_STEP autoreset of sub-env 1
            assert list(u.steps) == [k + 1, 0, k + 1]
            assert vr[1] == 0.0 and vi["t_s"][1] == 0.0
    assert terminated_at is not None and terminated_at + 1 < len(acts)
    venv.close()
    sync.close()


def test_theta_is_the_servo_angle_and_alpha_the_beam_angle():
    """The measured theta is the servo's (its limit ends the episode), and alpha is the linkage's beam
    angle, which models.lever_model.solve_linkage closes from theta."""
    from ballbeam.models.lever_model import solve_linkage

    venv = gym.make_vec(bg.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", spec="bb01",
                        duration_s=1.0, noise=False)
    u = venv.unwrapped
    assert u.theta_limit_rad == load_spec("bb01").lever_arm.servo_angle_limit_rad
    venv.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = venv.step(np.array([[0.2], [-0.2]]))          # +-2 V
    th, al = info["theta_true_rad"], info["alpha_true_rad"]
    assert th[0] > 0.05 and th[1] < -0.05                   # the servo turned both ways
    ix = u.twin.ix
    closed = np.array([solve_linkage(ix, t)[0] for t in th])
    # the equality constraint holds the linkage closed to within its softness: measured 9.5e-5 rad
    # (0.3 % of alpha) with the servo turning under 2 V
    assert np.abs(al - closed).max() < 1.5e-4 and np.all(np.sign(al) == np.sign(th))
    assert np.all(np.abs(al) < np.abs(th))          # the arm is shorter than the pivot-to-link distance
    venv.close()


def test_spaces_and_returned_arrays_are_fresh():
    """Gymnasium's checks that apply to a vector env: batched spaces, observations inside them, the
    autoreset mode declared, and returned arrays not reused by the next step."""
    n = 4
    venv = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", spec="bb01", duration_s=0.5)
    single = gym.make(bg.ENV_ID, spec="bb01")
    assert venv.single_observation_space == single.observation_space
    assert venv.single_action_space == single.action_space
    assert venv.observation_space.shape == (n, 4) and venv.action_space.shape == (n, 1)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=1)
    assert venv.observation_space.contains(obs) and info["alpha_true_rad"].shape == (n,)
    venv.action_space.seed(0)
    o1, *_ = venv.step(venv.action_space.sample())
    keep = o1.copy()
    o2, *_ = venv.step(venv.action_space.sample())
    assert np.array_equal(o1, keep) and not np.shares_memory(o1, o2)
    venv.close()
    single.close()


def test_lever_lqr_policy_takes_every_sub_env_to_the_reference():
    """policy_from_controller('lqr', venv) (bb01's default design, one runtime controller a sub-env)
    through the vector env: each of three seeds holds the ball and settles at the reference."""
    venv = gym.make_vec(bg.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", spec="bb01", duration_s=8.0)
    pol = bg.policy_from_controller("lqr", venv)
    assert pol.description["structure"] == "lever_lqr"
    obs, _ = venv.reset(seed=0)
    xs, ended = [], np.zeros(3, dtype=bool)
    for _ in range(venv.unwrapped.max_steps):
        obs, _, term, trunc, info = venv.step(pol(obs))
        assert not term.any()                       # on the beam, within the servo's limits
        xs.append(info["x_true_m"])
        ended |= trunc
    assert ended.all()
    ref = info["reference_m"]
    tail = np.array(xs[-100:])                      # the last second, within 0.5 % of the reference
    assert np.all(np.abs(tail - ref).max(axis=0) < 0.005 * ref)   # measured: at most 0.15 % (seeds 0-2)
    venv.close()
