"""The gym's domain randomisation draws the robustness families' friction (issue 16 item 3): Coulomb
levels c+ and c- apart (``coulomb_spread``, the friction family) or by one factor (``friction``, the
parameters family), put into the model through twin.batch_loop.asymmetric_friction, in the single and
the vector env alike, on the thesis' rig and on a lever arm."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402
from ballbeam.gym._layout import ModelDraws  # noqa: E402
from ballbeam.models.friction import FrictionLaw  # noqa: E402
from ballbeam.models.spec import load_spec, spec_to_toml  # noqa: E402

SPREAD = {"coulomb_spread": 0.5}        # the robustness friction family's 0.5-1.5 x nominal


@pytest.fixture(scope="module")
def lever_with_friction(tmp_path_factory):
    """bb01 (whose spec has no Coulomb friction) with a symmetric 4 mN m at the servo, so that a drawn
    c+ != c- shows on the lever arm's model too."""
    f = tmp_path_factory.mktemp("spec") / "bb01_friction.toml"
    f.write_text(spec_to_toml({"motor_friction.coulomb_positive_N_m": 0.004,
                               "motor_friction.coulomb_negative_N_m": 0.004}, base="bb01"))
    return str(f)


def _levels(env):
    """The drawn (c+, c-) of a single env's episode, from the spec's levels and the episode's factors."""
    u = env.unwrapped
    mf = u.rig_spec.motor_friction
    f = u.episode.factors
    return mf.coulomb_positive_N_m * f["coulomb_pos"], mf.coulomb_negative_N_m * f["coulomb_neg"]


def _hinge(env):
    tw = env.unwrapped.twin
    h = tw.draws.hinge_dof
    return float(tw.plant.model.dof_frictionloss[h]), float(tw.plant.data.qfrc_applied[h])


@pytest.mark.parametrize("spec", [None, "lever"])
def test_a_drawn_asymmetric_friction_is_the_hinge_band_minus_c_neg_to_c_pos(spec, lever_with_friction):
    """The model then holds the hinge in [-c-, c+]: frictionloss (c+ + c-)/2 and a constant torque,
    the compiled one (the thesis' dcmotor cogging, the spec's -(c+ - c-)/2) plus the applied one, of
    -(c+ - c-)/2; read back from the MjModel and the MjData after the reset and after steps."""
    path = lever_with_friction if spec == "lever" else None
    env = gym.make(bg.ENV_ID, spec=path, duration_s=1.0, randomisation=SPREAD)
    law0 = FrictionLaw.from_spec(load_spec(path))
    for seed in range(3):
        env.reset(seed=seed)
        cp, cn = _levels(env)
        nominal = (law0.coulomb_positive_N_m, law0.coulomb_negative_N_m)
        assert cp != cn and 0.5 <= cp / nominal[0] <= 1.5 and 0.5 <= cn / nominal[1] <= 1.5
        for _ in range(2):
            loss, applied = _hinge(env)
            const = law0.bias_N_m + applied
            # the compiled frictionloss is the spec's mean (%g keeps it): measured within 4e-16 relative
            assert loss - const == pytest.approx(cp, rel=1e-14) and loss + const == pytest.approx(cn, rel=1e-14)
            for _ in range(5):
                env.step([3.0 / env.unwrapped.v_max])   # 3 V; the applied torque stays on while the env steps
    env.close()


def test_the_spec_levels_give_the_compiled_model_and_no_friction_stays_none():
    spec = load_spec()
    tw = gym.make(bg.ENV_ID).unwrapped.twin
    d = tw.draws
    assert d.friction({"coulomb_pos": 1.0, "coulomb_neg": 1.0}) == (d.frictionloss0, 0.0)
    assert d.friction(None) == (d.frictionloss0, 0.0)
    # the parameters family's one factor f scales both levels, so the constant part too: (f - 1) tau_0 applied
    loss, applied = d.friction({"coulomb_pos": 1.2, "coulomb_neg": 1.2})
    assert loss == pytest.approx(1.2 * d.frictionloss0, rel=1e-12)
    assert applied == pytest.approx(0.2 * FrictionLaw.from_spec(spec).bias_N_m, rel=1e-12)
    off = ModelDraws(tw.plant.model, tw.plant.ix, spec, friction=False)
    assert off.friction({"coulomb_pos": 1.4, "coulomb_neg": 0.6}) == (0.0, 0.0)
    bb01 = gym.make(bg.ENV_ID, spec="bb01", randomisation=SPREAD)
    bb01.reset(seed=0)
    assert _hinge(bb01) == (0.0, 0.0)          # bb01's spec has no Coulomb friction: a factor of none is none


@pytest.mark.parametrize("spec", [None, "lever"])
def test_vector_env_applies_each_sub_envs_draw_as_the_single_env(spec, lever_with_friction):
    """The batch's per-sim frictionloss and applied hinge torque are the single envs', bit for bit, and
    so are the observations (sub-env i of seed s is the single env of seed s + i)."""
    path = lever_with_friction if spec == "lever" else None
    kw = dict(spec=path, duration_s=0.5, randomisation={**SPREAD, "ball_mass": 0.1, "damping": 0.2})
    n = 3
    venv = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(bg.ENV_ID, **kw) for _ in range(n)]
    vo, _ = venv.reset(seed=20)
    so = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    tw = venv.unwrapped.twin
    h = tw.draws.hinge_dof
    acts = np.random.default_rng(0).uniform(-3.0, 3.0, (30, n, 1)) / venv.unwrapped.v_max   # +-3 V
    for k in range(30):
        assert np.array_equal(vo, np.array(so)), k
        loss = tw.batch.expand("dof_frictionloss")[:, h]
        applied = tw.batch.bind("qfrc_applied")[:, h]
        assert [(loss[i], applied[i]) for i in range(n)] == [_hinge(e) for e in singles]
        vo, *_ = venv.step(acts[k])
        so = [e.step(acts[k, i])[0] for i, e in enumerate(singles)]
    assert len({_levels(e) for e in singles}) == n          # three different draws
    venv.close()


def test_same_seed_same_episode_and_another_seed_another_draw():
    kw = dict(duration_s=0.3, randomisation={**SPREAD, "beam_inertia": 0.1, "noise": 0.2, "delay_s": (0.0, 0.003)})
    env = gym.make(bg.ENV_ID, **kw)

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        ep = env.unwrapped.episode
        rows = [obs] + [env.step([2.0 / env.unwrapped.v_max])[0] for _ in range(30)]
        return ep, np.array(rows), _hinge(env)

    a, b, c = episode(5), episode(5), episode(6)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and a[2] == b[2]
    assert a[0].factors != c[0].factors and not np.array_equal(a[1], c[1])
    env.close()


def test_coulomb_spread_out_of_range_is_one_line():
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="coulomb_spread"):
            gym.make(bg.ENV_ID, randomisation={"coulomb_spread": bad})


@pytest.mark.parametrize("spec", [None, "bb01"])
def test_quantisation_draws_the_family_and_the_readings_sit_on_its_grid(spec):
    """The quantisation family: DAC 8 to the spec's bits, ADC 10 to the spec's, the encoder's counts over
    2^(0..6); every observation is then on the coarser grid it is calibrated for (theta a whole number
    of encoder steps, x a whole number of ADC codes) and every board output a whole DAC code."""
    s = load_spec(spec)
    e = s.electronics
    env = gym.make(bg.ENV_ID, spec=spec, duration_s=0.5, reference="random_step",
                   randomisation={"quantisation": True})
    u = env.unwrapped
    seen = set()
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        dac, adc, cpr = u.episode.resolution
        seen.add((dac, adc, cpr))
        assert 8 <= dac <= e.board_ao_bits and 10 <= adc <= e.board_ai_bits
        assert s.counts_per_rev % cpr == 0 and (s.counts_per_rev // cpr).bit_length() - 1 <= 6
        gain, lsb_ai, lsb_ao = e.sensor_amplifier_gain * e.sensor_supply_V, 2 * e.board_ai_range_V / 2 ** adc, \
            2 * e.board_ao_range_V / 2 ** dac
        for _ in range(20):
            obs, _, term, _, info = env.step([(3.0 if seed % 2 else -3.0) / u.v_max])
            steps = obs[2] * cpr / (2 * np.pi)
            codes = (e.sensor_centre_fraction - obs[0] / s.beam.length_m) * gain / lsb_ai
            assert abs(steps - round(steps)) < 1e-6 and abs(codes - round(codes)) < 1e-6
            assert abs(info["board_V"] / lsb_ao - round(info["board_V"] / lsb_ao)) < 1e-9
            if term:
                break
    assert len(seen) == 4                          # four seeds, four resolutions
    env.close()


def test_a_sensor_gain_off_its_nominal_reads_the_ball_off_by_that_factor():
    """The plant's sensor reads f times the nominal span, its calibration the nominal: a ball at rest at
    x0 reads L (c - f (c - x0/L)), to within one ADC code (noise off)."""
    s = load_spec()
    e = s.electronics
    L, c = s.beam.length_m, e.sensor_centre_fraction
    lsb_x = 2 * e.board_ai_range_V / 2 ** e.board_ai_bits / (e.sensor_amplifier_gain * e.sensor_supply_V) * L
    env = gym.make(bg.ENV_ID, noise=False, x0_range_m=0.15, randomisation={"sensor_gain": 0.1})
    off = []
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        f = env.unwrapped.episode.sensor_gain
        x0 = info["x_true_m"]
        assert abs(obs[0] - L * (c - f * (c - x0 / L))) <= lsb_x
        off.append(abs(f - 1.0))
    assert max(off) > 0.05                  # the draws moved the gain by more than the quantisation shows
    env.close()


def test_the_new_draws_leave_the_earlier_options_episodes_as_they_were():
    """coulomb_spread, sensor_gain and quantisation draw after everything else: with them on, an episode's
    other draws (target, start, factors, noise seed, delay) are those of the options without them."""
    from ballbeam.gym.episode import draw_episode
    from ballbeam.gym.options import EnvOptions, Randomisation

    base = dict(ball_mass=0.1, damping=0.2, friction=0.2, noise=0.3, delay_s=(0.0, 0.005))
    old = EnvOptions(reference="random_step", x0_range_m=0.05, randomisation=Randomisation(**base)).for_travel(0.35)
    new = EnvOptions(reference="random_step", x0_range_m=0.05, randomisation=Randomisation(
        **base, coulomb_spread=0.5, sensor_gain=0.02, quantisation=True)).for_travel(0.35)
    for seed in range(5):
        a = draw_episode(np.random.default_rng(seed), old, 0.001, (12, 14, 400000))
        b = draw_episode(np.random.default_rng(seed), new, 0.001, (12, 14, 400000))
        keep = ("ball_mass", "beam_inertia", "motor_inertia", "damping")
        assert (a.target_m, a.x0_m, a.noise_scale, a.chain_seed, a.delay_steps) == \
            (b.target_m, b.x0_m, b.noise_scale, b.chain_seed, b.delay_steps)
        assert all(a.factors[k] == b.factors[k] for k in keep)
        assert a.factors["coulomb_pos"] == a.factors["coulomb_neg"] != b.factors["coulomb_pos"]
        assert a.sensor_gain == 1.0 != b.sensor_gain and a.resolution is None and b.resolution is not None


def test_noise_levels_draw_the_noise_family_in_single_and_vector_envs():
    """noise_levels=(1, 3, 10): each episode's noise is one of the family's scales, drawn after every
    other choice (the rest of the episode is that of the options without it), and the vector env's
    sub-envs are the single envs of the same seeds, bit for bit; noise and noise_levels together are
    one ValueError."""
    from ballbeam.gym.episode import draw_episode
    from ballbeam.gym.options import EnvOptions, Randomisation
    from ballbeam.twin.robustness.families import NOISE_LEVELS

    base = dict(ball_mass=0.1, delay_s=(0.0, 0.003))
    old = EnvOptions(randomisation=Randomisation(**base)).for_travel(0.35)
    new = EnvOptions(randomisation=Randomisation(**base, noise_levels=NOISE_LEVELS)).for_travel(0.35)
    scales = []
    for seed in range(30):
        a = draw_episode(np.random.default_rng(seed), old, 0.001, (12, 14, 400000))
        b = draw_episode(np.random.default_rng(seed), new, 0.001, (12, 14, 400000))
        assert (a.target_m, a.x0_m, a.factors, a.chain_seed, a.delay_steps) == \
            (b.target_m, b.x0_m, b.factors, b.chain_seed, b.delay_steps)
        assert a.noise_scale == 1.0
        scales.append(b.noise_scale)
    assert set(scales) == set(NOISE_LEVELS)

    n, kw = 3, dict(duration_s=0.2, randomisation={"noise_levels": [1, 3, 10]})
    venv = gym.make_vec(bg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(bg.ENV_ID, **kw) for _ in range(n)]
    vo, _ = venv.reset(seed=11)
    so = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    acts = np.random.default_rng(0).uniform(-3, 3, size=(15, n, 1)) / venv.unwrapped.v_max
    for k in range(15):
        assert np.array_equal(vo, np.array(so)), k
        vo, *_ = venv.step(acts[k])
        so = [e.step(acts[k, i])[0] for i, e in enumerate(singles)]
    for e in singles:     # the drawn scale is the chain's: its noise levels are the spec's times it
        tw, sc = e.unwrapped.twin, e.unwrapped.episode.noise_scale
        assert sc in NOISE_LEVELS
        assert tw.rig.sc.constants.position_noise_V == pytest.approx(tw.constants.position_noise_V * sc, rel=1e-12)
        assert tw.rig.sc.constants.input_noise_V == pytest.approx(tw.constants.input_noise_V * sc, rel=1e-12)
    venv.close()
    for e in singles:
        e.close()
    with pytest.raises(ValueError, match="not both"):
        gym.make(bg.ENV_ID, randomisation={"noise": 0.2, "noise_levels": (1, 3)})
    with pytest.raises(ValueError, match="noise_levels"):
        gym.make(bg.ENV_ID, randomisation={"noise_levels": (1, -3)})
