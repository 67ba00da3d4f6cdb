"""The Gymnasium environments on ``spec="bb01"`` (the lever-arm layout): the twin env, the rig env on
the virtual board, the defaults scaled to the BB01's travel (the vector env: tests/test_gym_lever_vector.py)."""

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import ballbeam.gym  # noqa: E402,F401
from ballbeam.gym import ENV_ID, RIG_ENV_ID, EnvOptions, policy_from_controller  # noqa: E402
from ballbeam.gym.options import DEFAULT_REFERENCES_M, THESIS_TRAVEL_M  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


def test_default_references_are_the_same_fractions_of_the_travel(bb01):
    thesis = EnvOptions().for_travel(load_spec().limits.ball_travel_m)
    assert (thesis.reference_m, thesis.reference_range_m) == (0.2, 0.25)   # the thesis' rig: unchanged
    o = EnvOptions().for_travel(bb01.limits.ball_travel_m)
    for name, v in DEFAULT_REFERENCES_M.items():
        assert getattr(o, name) == pytest.approx(v * bb01.limits.ball_travel_m / THESIS_TRAVEL_M)
        assert getattr(o, name) < bb01.limits.ball_travel_m
    assert EnvOptions(reference_m=0.05).for_travel(0.19).reference_m == 0.05      # a given value stays


def test_twin_env_on_bb01_tracks_with_the_lever_lqr(bb01):
    env = gym.make(ENV_ID, spec="bb01", duration_s=8.0)
    u = env.unwrapped
    assert u.theta_limit_rad == bb01.lever_arm.servo_angle_limit_rad      # theta is the servo's angle
    assert u.inner_dt_s == 1.0 / bb01.sampling.control_rate_Hz
    pol = policy_from_controller("lqr", env)
    assert pol.description["structure"] == "lever_lqr"
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs[0] == pytest.approx(0.0, abs=1e-3)
    done, xs = False, []
    while not done:
        obs, r, term, trunc, info = env.step(pol(obs))
        assert env.observation_space.contains(obs)
        xs.append(obs[0])
        done = term or trunc
    assert trunc and not term                       # held on the beam for the whole episode
    ref = info["reference_m"]
    assert abs(np.mean(xs[-100:]) - ref) < 0.05 * ref     # at the reference over the last second
    env.close()


def test_twin_env_on_bb01_terminates_at_the_servo_limit(bb01):
    env = gym.make(ENV_ID, spec="bb01", duration_s=5.0, noise=False)
    env.reset(seed=1)
    term, k = False, 0
    while not term and k < 500:
        _, _, term, _, info = env.step([1.0])          # the full 10 V
        k += 1
    assert term and info["stop"] in ("beam_limit", "end_stop")
    if info["stop"] == "beam_limit":
        assert abs(info["theta_true_rad"]) > bb01.lever_arm.servo_angle_limit_rad
    env.close()


def test_twin_env_on_bb01_renders_the_linkage():
    env = gym.make(ENV_ID, spec="bb01", render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(40):
        env.step([2.0])
    f1 = env.render()
    assert f0.shape == (120, 160, 3) and np.abs(f1.astype(int) - f0.astype(int)).mean() > 0.1   # the beam moved
    env.close()


def test_rig_env_on_the_virtual_bb01_levels_and_steps(bb01):
    from ballbeam.hardware.levelling import levelling_gain_V_per_rad, levelling_offset_V
    from ballbeam.control.lever_arm import hold_voltage_V
    assert levelling_offset_V(bb01) == hold_voltage_V(bb01) and levelling_offset_V(load_spec()) == 0.0
    assert levelling_gain_V_per_rad(bb01) > 0
    # the soft start holds the command near 0 V, under which the servo sags and the ball already on the
    # virtual beam rolls away: the virtual BB01 levels without it
    env = gym.make(RIG_ENV_ID, spec="bb01", board="virtual", ramp_s=0.0, duration_s=0.5)
    obs, info = env.reset(seed=0)
    assert info["level"] and info["settled"] and abs(obs[2]) < math.radians(1.0)
    for _ in range(20):
        obs, r, term, trunc, info = env.step([levelling_offset_V(bb01)])
    assert not term and math.isfinite(r)
    env.close()

