"""ballbeam/BallBeam-v0 (issue 16): the Gymnasium checker, seeding, the chain against simulate, a designed policy."""

from __future__ import annotations

import os

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402
from ballbeam.gym import EnvOptions, Randomisation, policy_from_controller  # noqa: E402


V_MAX = 24.0      # the action's scale on the thesis' rig: the board's 4.8 V limit x the amplifier's gain 5


def _make(**kw):
    return gym.make(bg.ENV_ID, **kw)


def _volts(*v):
    """The action of motor volts ``v`` (the env's scale: volts = action * v_max)."""
    return np.array(v) / V_MAX


@pytest.mark.egl
@pytest.mark.parametrize("env_id, kw", [(bg.ENV_ID, {}), (bg.ENV_ID, {"spec": "bb01"}),
                                        (bg.RIG_ENV_ID, {"board": "virtual", "level_s": 0.2, "ramp_s": 0.1,
                                                          "settle_hold_s": 0.1})])
def test_check_env_passes_with_no_flag(env_id, kw):
    """Gymnasium's own checker, as a user runs it, on the twin (both rigs) and the rig env: every check, the
    render of each declared mode included (rgb_array by EGL; "human" is declared only where a display can be
    opened), and no warning at all (the float32 action space normalised to [-1, 1] draws none). The rig env
    levels 0.2 s and settles over 0.1 s windows at each of the checker's 13 resets, not 1.5 s and 0.3 s
    (0.4 s of periods a reset, not 2.1 s)."""
    import warnings

    from gymnasium.utils.env_checker import check_env
    why = _gl_problem()
    if why:
        pytest.skip(f"no offscreen OpenGL for the rgb_array check: {why}")
    env = gym.make(env_id, duration_s=1.0, **kw)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert not caught, [str(w.message) for w in caught]


def test_check_env_passes_without_rendering():
    from gymnasium.utils.env_checker import check_env
    check_env(_make(duration_s=1.0).unwrapped, skip_render_check=True)


def test_human_is_declared_only_where_a_display_can_be_opened(monkeypatch):
    from ballbeam.gym.env import BallBeamEnv
    assert "human" in BallBeamEnv.metadata["render_modes"]          # what the env can do, for gym.make
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    import sys
    if sys.platform.startswith("linux"):
        assert _make().unwrapped.metadata["render_modes"] == ["rgb_array"]
    monkeypatch.setenv("DISPLAY", ":fake")
    assert _make().unwrapped.metadata["render_modes"] == ["rgb_array", "human"]


def test_spaces_and_info():
    env = _make()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.observation_space.shape == (4,)
    assert env.unwrapped.v_max == V_MAX                        # volts = action * v_max
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) >= {"t_s", "x_true_m", "theta_true_rad", "board_V", "reference_m"}
    obs, r, term, trunc, info = env.step(_volts(3.0))
    assert info["t_s"] == pytest.approx(0.01)                    # default env step: ten 1 ms ticks
    assert info["reference_m"] == 0.2 and r < 0


def test_same_seed_same_episode_and_other_seed_differs():
    kw = dict(reference="random_step", x0_range_m=0.1, randomisation={"friction": 0.2, "noise": 0.2}, duration_s=0.3)
    acts = np.random.default_rng(0).uniform(-10, 10, (30, 1)) / V_MAX

    def run(seed):
        env = _make(**kw)
        obs, info = env.reset(seed=seed)
        out = [obs]
        for a in acts:
            out.append(env.step(a)[0])
        return np.array(out), info["reference_m"]

    a, ra = run(5)
    b, rb = run(5)
    c, rc = run(6)
    assert np.array_equal(a, b) and ra == rb
    assert not np.array_equal(a, c) and ra != rc


@pytest.mark.parametrize("name", ["4.6", "sliding-mode", "feedback-linearisation", "mpc"])
def test_env_is_simulate_bit_for_bit(name):
    """The env at a 1 ms step under a controller (a thesis preset, and the nonlinear and constrained
    structures of control.construct) is `simulate` with that controller (noise off: simulate draws
    its noise for its own run length), sample for sample, exactly."""
    from ballbeam.gym import _backend as B
    from ballbeam.models.chain import Chain
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    if name == "mpc":
        pytest.importorskip("osqp", reason="the mpc extra (osqp) is not installed")
    spec = B.load_spec(None)
    ctrl, _ = B.make_controller(name, spec, 0.001, deadzone_comp=True)
    run = simulate(spec, ctrl, Scenario(duration_s=2.0, reference=Reference("step", 0.2)), chain=Chain(noise=False))
    env = _make(env_step_s=0.001, duration_s=2.0, noise=False)
    pol = policy_from_controller(name, env)
    obs, info = env.reset(seed=0)
    xs, xt, us = [obs[0]], [info["x_true_m"]], []
    for _ in range(1999):
        a = pol(obs)
        us.append(a[0] * V_MAX)            # the env's volts (gym/spaces.action_volts)
        obs, _, _, _, info = env.step(a)
        xs.append(obs[0])
        xt.append(info["x_true_m"])
    assert np.array_equal(xs, run.data["x"]) and np.array_equal(xt, run.data["x_true"])
    # the volts through the scale and back: within one unit in the last place, so the same output codes
    u_sim = run.data["command_V"][:1999]
    assert np.all(np.abs(np.array(us) - u_sim) <= np.spacing(np.abs(u_sim)))


def test_env_with_noise_is_simulate_bit_for_bit():
    """With the noise on, the env is `simulate` too: the same period (control.closed_loop.period's chain
    steps), the same noise when simulate draws it for the env's number of samples (max_steps ticks + 1)
    from the env's chain seed."""
    from ballbeam.gym import _backend as B
    from ballbeam.models.chain import Chain
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate

    spec = B.load_spec(None)
    env = _make(env_step_s=0.001, duration_s=1.0)
    obs, info = env.reset(seed=0)
    n = env.unwrapped.max_steps * env.unwrapped.ticks_per_step + 1
    ctrl, _ = B.make_controller("4.6", spec, 0.001, deadzone_comp=True)
    run = simulate(spec, ctrl, Scenario(duration_s=n * 1e-3, reference=Reference("step", 0.2)), chain=Chain(),
                   seed=env.unwrapped.episode.chain_seed)
    assert run.data["x"].size == n
    pol = policy_from_controller("4.6", env)
    xs, ths, us = [obs[0]], [obs[2]], []
    for _ in range(n - 2):
        a = pol(obs)
        us.append(a[0] * V_MAX)            # the env's volts (gym/spaces.action_volts)
        obs, _, _, _, info = env.step(a)
        xs.append(obs[0])
        ths.append(obs[2])
    m = len(xs)
    assert np.array_equal(xs, run.data["x"][:m]) and np.array_equal(ths, run.data["theta"][:m])
    # the volts through the scale and back: within one unit in the last place, so the same output codes
    u_sim = run.data["command_V"][:m - 1]
    assert np.all(np.abs(np.array(us) - u_sim) <= np.spacing(np.abs(u_sim)))
    assert info["x_true_m"] == run.data["x_true"][m - 1]
    # the noise is in it: the same run without noise measures other positions
    ctrl.reset()
    quiet = simulate(spec, ctrl, Scenario(duration_s=n * 1e-3, reference=Reference("step", 0.2)),
                     chain=Chain(noise=False))
    assert np.count_nonzero(quiet.data["x"][:m] != run.data["x"][:m]) > m // 2


def test_computation_delay_is_the_undelayed_env_under_the_shifted_actions():
    """A delay of q periods between a sample and its output: the plant under actions a is the
    undelayed plant under q zeros then a (the command path is time-invariant from rest, so delaying
    its output is delaying its input; the input noise belongs to the period, not the command)."""
    acts = np.random.default_rng(3).uniform(-15, 15, 300) / V_MAX
    for q in (1, 3, 5):
        delayed = _make(env_step_s=0.001, duration_s=0.3, randomisation={"delay_s": (q * 1e-3, q * 1e-3)}).unwrapped
        plain = _make(env_step_s=0.001, duration_s=0.3).unwrapped
        delayed.reset(seed=4)
        plain.reset(seed=4)
        per_ms = round(1e-3 / delayed.physics_dt_s)        # physics steps a 1 ms period
        assert delayed.episode.delay_steps == q * per_ms and plain.episode.delay_steps == 0
        assert delayed.episode.chain_seed == plain.episode.chain_seed   # the delay is drawn last: the same noise
        td, tp = [], []
        for a, b in zip(acts, np.r_[np.zeros(q), acts[:-q]]):
            td.append(delayed.step(np.array([a]))[4]["theta_true_rad"])
            tp.append(plain.step(np.array([b]))[4]["theta_true_rad"])
        assert np.array_equal(td, tp), q
        assert np.ptp(td) > np.radians(0.5)                  # the beam really moved under the actions (0.68 deg)
        # and the delay is not nothing: the same actions undelayed give another motion
        plain.reset(seed=4)
        t0 = [plain.step(np.array([a]))[4]["theta_true_rad"] for a in acts]
        assert not np.array_equal(td, t0)


def test_delay_draws_cover_whole_physics_steps_in_the_range():
    # 0.1 s episodes: the draws do not depend on the length (the same ones as of 20 s episodes), a reset
    # then draws its noise tracks in 1 ms, not 10
    env = _make(randomisation={"delay_s": (0.0, 0.005)}, duration_s=0.1).unwrapped
    env.reset(seed=0)
    seen = set()
    for _ in range(200):
        env.reset()
        seen.add(env.episode.delay_steps)
    # whole physics steps from 0 to 5 ms
    assert seen == set(range(round(0.005 / env.physics_dt_s) + 1))
    with pytest.raises(ValueError, match="delay_s"):
        _make(randomisation={"delay_s": (0.004, 0.002)})
    with pytest.raises(ValueError, match="delay_s"):
        _make(randomisation={"delay_s": (0.0, 1.0)})


def test_policy_4_6_takes_the_ball_to_0_2_m():
    # 12 s: the ball is within the band for good from 7.8 s (measured; 1.1 mm off at most over the last 2 s)
    env = _make(env_step_s=0.001, reference_m=0.2, duration_s=12.0)
    pol = policy_from_controller("4.6", env)
    obs, info = env.reset(seed=1)
    x = []
    while True:
        obs, r, term, trunc, info = env.step(pol(obs))
        x.append(info["x_true_m"])
        if term or trunc:
            break
    assert not term and info["t_s"] == pytest.approx(12.0)
    tail = np.array(x[-2000:])                                   # the last 2 s
    assert np.all(np.abs(tail - 0.2) < 0.01), (tail.min(), tail.max())   # within 5 % of the step


def test_policy_refuses_an_env_step_that_is_not_the_controllers():
    with pytest.raises(ValueError, match="env_step_s=0.001"):
        policy_from_controller("4.6", _make())


def test_terminates_at_an_end_stop_with_the_cost_of_the_rest():
    env = _make(duration_s=20.0)
    env.reset(seed=0)
    for k in range(2000):
        obs, r, term, trunc, info = env.step(np.array([1.0]))    # full tilt one way
        if term:
            break
    assert term and not trunc and info["stop"] in ("end_stop", "beam_limit")
    left_s = 20.0 - info["t_s"]
    assert r < -left_s * 10.0        # the rest of the episode at a large error, so ending early never pays


def test_bad_options_are_one_line_errors():
    with pytest.raises(ValueError, match="whole number"):
        _make(env_step_s=0.0015)
    with pytest.raises(ValueError, match="travel"):
        _make(reference_m=0.5)
    with pytest.raises(TypeError, match="unknown option"):
        _make(colour="red")
    with pytest.raises(ValueError, match="randomisation"):
        EnvOptions(randomisation=Randomisation(friction=0.5)).validate(0.35, 0.001)


# --- rendering: EGL as tests/test_render.py ---------------------------------------------------
os.environ.setdefault("MUJOCO_GL", "egl")


def _gl_problem() -> str:
    from ballbeam.twin import render as R
    try:
        R.check_gl()
    except R.RenderError as exc:
        return str(exc)
    return ""


@pytest.mark.egl
def test_render_rgb_array_frames():
    why = _gl_problem()
    if why:
        pytest.skip(f"no offscreen OpenGL: {why}")
    env = _make(render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(150):
        env.step(_volts(-10.0))
    f1 = env.render()
    env.close()
    assert f0.shape == (120, 160, 3) and f0.dtype == np.uint8
    assert f0.std() > 5                            # a scene, not a blank frame
    assert np.mean(f0 != f1) > 0.001               # the beam and ball moved


@pytest.mark.display
def test_render_human_opens_the_viewer():
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        pytest.skip("no display")
    env = _make(render_mode="human")
    env.reset(seed=0)
    env.step(_volts(1.0))
    assert env.unwrapped._viewer._v.is_running()
    env.close()


@pytest.mark.parametrize("cost", ["squared", "absolute"])
def test_reward_is_the_documented_tracking_cost(cost):
    env = _make(tracking_cost=cost, reference="square", reference_m=0.1, square_period_s=0.4)
    env.reset(seed=0)
    for a in (3.0, -7.0, 20.0, 0.0, -24.0) * 6:
        obs, r, term, trunc, info = env.step(_volts(a))
        e = (obs[0] - info["reference_m"]) / 0.1
        c = e * e if cost == "squared" else abs(e)
        assert r == pytest.approx(-0.01 * (c + 0.01 * (a / 24.0) ** 2), rel=1e-12)
    assert info["reference_m"] in (0.1, -0.1)


class _FakeHandle:
    """mujoco.viewer's passive handle, recording what the env does with it."""

    def __init__(self, model, data):
        self.data, self.events, self.locked = data, [], False

    def is_running(self):
        return True

    def lock(self):
        import contextlib
        h = self

        @contextlib.contextmanager
        def cm():
            h.locked = True
            h.events.append("lock")
            yield
            h.locked = False
        return cm()

    def sync(self):
        assert not self.locked
        self.events.append(("sync", float(self.data.qpos[0]), __import__("time").perf_counter()))

    def close(self):
        self.events.append("close")


class _Clock:
    """time.perf_counter and time.sleep replaced: the clock moves by what is slept and ``work_s`` a read."""

    def __init__(self, work_s=0.0):
        self.t, self.work, self.sleeps = 50.0, work_s, []

    def now(self):
        self.t += self.work
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s


@pytest.mark.parametrize("work_s", [0.0, 0.03])
def test_human_mode_poses_under_the_viewer_lock_in_real_time(monkeypatch, work_s):
    """The human path without a display: mujoco.viewer.launch_passive replaced by a recorder, the clock by a
    fake one. The pose is written under the viewer's lock, every step syncs, and the frames keep to the
    simulated time: with no cost per frame each waits its 10 ms, frame k shown at k x 10 ms; with a frame
    costing more than a step (30 ms a clock read) none waits, as the simulated time never runs ahead."""
    import time

    import mujoco.viewer
    handles = []
    monkeypatch.setenv("DISPLAY", ":fake")
    monkeypatch.setattr(mujoco.viewer, "launch_passive", lambda m, d: handles.append(_FakeHandle(m, d)) or handles[-1])
    env = _make(render_mode="human", duration_s=1.0)
    clock = _Clock(work_s)
    monkeypatch.setattr(time, "perf_counter", clock.now)
    monkeypatch.setattr(time, "sleep", clock.sleep)
    env.reset(seed=0)
    for _ in range(20):
        env.step(_volts(-10.0))
    monkeypatch.undo()
    env.close()
    ev = handles[0].events
    syncs = [e for e in ev if isinstance(e, tuple)]
    assert len(syncs) == 21 and ev.count("lock") == 21 and ev[-1] == "close"
    shown = np.array([s[2] for s in syncs]) - syncs[0][2]
    if work_s == 0.0:
        np.testing.assert_allclose(shown, 0.01 * np.arange(21), atol=1e-9)    # 20 steps of 10 ms in real time
        np.testing.assert_allclose(clock.sleeps, 0.01, atol=1e-9)
        assert len(clock.sleeps) == 20
    else:
        assert clock.sleeps == [] and np.all(np.diff(shown) >= 0.01)         # late frames are not waited for
    assert syncs[0][1] != syncs[-1][1]        # the pose moved


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="the display check is Linux's")
def test_human_mode_without_a_display_is_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = _make(render_mode="human")
    with pytest.raises(RuntimeError, match="needs a display"):
        env.reset(seed=0)
    env.close()
