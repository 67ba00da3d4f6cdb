"""The batched lever-arm twins (``--spec bb01``) behind ``robustness`` and ``montecarlo``: the batch is
the scalar ``simulate --spec bb01`` run, the draws reach the compiled batch, the study's rows do not
depend on their chunk, and the friction family's caveat on a spec without Coulomb friction."""

import csv
import json

import numpy as np
import pytest

from ballbeam.control.construct import ControllerOptions, build_controller
from ballbeam.models.chain import BatchChain, Chain, ChainConstants
from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main
from ballbeam.twin.batch_loop import LoopOptions, RigDraws, make_rig, run_loop, scalar_bank, split_delay
from ballbeam.twin.montecarlo import Perturbation, monte_carlo
from ballbeam.twin.robustness.chunk import ChunkTask, run_chunk
from ballbeam.twin.robustness.families import PARAMETERS, draw_sim, family_note
from ballbeam.twin.scenario import Reference, Scenario
from ballbeam.twin.sim import simulate

DT = 0.01           # the BB01's 100 Hz loop (EE222's sample time)
NONE = Perturbation(0, 0, 0, 0, 0, 0)


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


def _scalar(bb01, ref_m, duration_s, delay_s=0.0):
    ref = Reference(amplitude=ref_m)
    ctrl, _ = build_controller("lqr", bb01, DT, ControllerOptions(voltage_limit_V=bb01.motor_voltage_limit_V,
                                                                  reference=ref))
    return simulate(bb01, ctrl, Scenario(duration_s=duration_s, reference=ref), chain=Chain(noise=False, delay_s=delay_s))


def _nominal(n):
    one, zero = np.ones(n), np.zeros(n)
    return RigDraws(one, one, one, one, zero, zero)


def test_the_unperturbed_batch_is_the_scalar_lever_twin(bb01):
    # no perturbation, no noise: every twin of the batch (the first controller built, the others its
    # copies) is simulate's LeverPlant run of the same LQR, bit for bit (measured: difference 0)
    res = monte_carlo(bb01, "lqr", nsim=2, duration_s=4.0, reference_m=0.1, perturbation=NONE, noise=False,
                      nthread=1, record_every=1, keep_traces=True)
    run = _scalar(bb01, 0.1, 4.0)
    assert res.physics_dt_s == run.meta["physics_dt_s"] == 1e-3
    for k, col in (("x", "x_true"), ("theta", "theta_true"), ("u", "u")):
        for i in range(2):
            assert np.array_equal(res.traces[k][:, i], run.data[col]), (k, i)
    m = run.metrics()
    for k in ("tilt_max_deg", "overshoot_percent", "rms_voltage_V"):       # tilt: the servo angle, as simulate's
        assert np.array_equal(res.metrics[k], np.full(2, m[k])), k
    assert m["tilt_max_deg"] > 20          # the servo swings tens of degrees; the beam (alpha) a few


def test_a_sub_period_delay_is_simulates_delay(bb01):
    # 0, 3 and 5 ms of computation delay in a 10 ms period: the first physics steps of each period keep
    # the previous output in the batch as in LeverPlant (each twin against its own scalar run, exact)
    delays = np.array([0.0, 3e-3, 5e-3])
    periods, held = split_delay(delays, DT, 1e-3)
    assert periods.tolist() == [0, 0, 0] and held.tolist() == [0, 3, 5]
    opts = LoopOptions(duration_s=2.0, reference_m=0.1, record_every=1)
    rig = make_rig(bb01, _nominal(3), DT, opts, delay_substeps=held)
    bc = BatchChain(ChainConstants.from_spec(bb01, DT, Chain(noise=False)), 3, np.random.default_rng(0))
    rec = run_loop(rig, bc, scalar_bank("lqr", bb01, 3, DT, 0.1), DT, opts, delay_periods=periods)
    for i, d in enumerate(delays):
        assert np.array_equal(rec.x[:, i], _scalar(bb01, 0.1, 2.0, delay_s=d).data["x_true"]), d
    assert not np.array_equal(rec.x[:, 0], rec.x[:, 2])
    with pytest.raises(ValueError, match="whole number of physics steps"):
        split_delay([1.5e-3], DT, 1e-3)


def test_the_draws_reach_the_compiled_lever_batch(bb01):
    f = np.array([1.0, 1.2])
    cp, cn = np.array([0.0, 0.03]), np.array([0.0, 0.01])
    rig = make_rig(bb01, RigDraws(f, 1.0 + 0.5 * (f - 1), f ** 2, 2 * f - 1, cp, cn), DT, LoopOptions(duration_s=1.0))
    m, ix, b = rig.model, rig.ix, rig.batch
    assert ix.hinge_dof == ix.servo_dof
    np.testing.assert_array_equal(b.expand("body_mass")[:, ix.ball_body], m.body_mass[ix.ball_body] * f)
    np.testing.assert_array_equal(b.expand("body_inertia")[:, ix.ball_body, 0], m.body_inertia[ix.ball_body, 0] * f)
    np.testing.assert_array_equal(b.expand("body_inertia")[:, ix.beam_body, 1],
                                  m.body_inertia[ix.beam_body, 1] * np.array([1.0, 1.1]))
    np.testing.assert_array_equal(b.expand("dof_armature")[:, ix.servo_dof], m.dof_armature[ix.servo_dof] * f ** 2)
    np.testing.assert_array_equal(b.expand("dof_damping")[:, ix.servo_dof], m.dof_damping[ix.servo_dof] * (2 * f - 1))
    # Coulomb levels at the servo's shaft through asymmetric_friction: loss (c+ + c-)/2, torque -(c+ - c-)/2
    np.testing.assert_allclose(b.expand("dof_frictionloss")[:, ix.servo_dof], [0.0, 0.02], rtol=1e-15)
    np.testing.assert_allclose(b.bind("qfrc_applied")[:, ix.servo_dof], [0.0, -0.01], rtol=1e-15)
    np.testing.assert_array_equal(rig.mass_kg, m.body_mass[ix.ball_body] * f)
    # and they act: the same voltage for 0.3 s turns the heavier, damped, rubbing servo less far
    for _ in range(30):
        rig.step(np.full(2, 2.0))
    _, th = rig.truth()
    assert 0 < th[1] < th[0]


def test_a_simulation_does_not_depend_on_its_chunk(bb01):
    kw = dict(spec=bb01, controller="lqr", family="all", seed=4, duration_s=1.0, reference_m=0.1)
    whole = run_chunk(ChunkTask(start=0, stop=4, nthread=2, **kw))
    parts = run_chunk(ChunkTask(start=1, stop=3, **kw)) + run_chunk(ChunkTask(start=3, stop=4, **kw))
    for a, b in zip(whole[1:], parts):
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b
    assert len({r["rms_voltage_V"] for r in whole}) == 4
    assert {r["delay_s"] for r in whole} <= {k * 1e-3 for k in range(6)}


def test_the_friction_family_on_a_spec_without_coulomb_friction_is_the_nominal_rig(bb01):
    assert bb01.motor_friction.coulomb_positive_N_m == bb01.motor_friction.coulomb_negative_N_m == 0
    for i in range(10):
        _, p, _ = draw_sim(bb01, "friction", 0, i)
        assert p["coulomb_pos_N_m"] == p["coulomb_neg_N_m"] == 0.0
    assert "no Coulomb friction" in family_note(bb01, "friction") and family_note(bb01, "noise") is None
    # a spec with Coulomb levels (an overlay) gets them drawn, +-50 % each way apart
    rubbing = bb01.with_values({"motor_friction.coulomb_positive_N_m": 0.02, "motor_friction.coulomb_negative_N_m": 0.02})
    assert family_note(rubbing, "friction") is None
    got = [draw_sim(rubbing, "friction", 0, i)[1] for i in range(20)]
    cps, cns = [p["coulomb_pos_N_m"] for p in got], [p["coulomb_neg_N_m"] for p in got]
    assert all(0.01 <= c <= 0.03 for c in cps + cns) and cps != cns
    rows = run_chunk(ChunkTask(spec=rubbing, controller="lqr", family="friction", seed=0, start=0, stop=2,
                               duration_s=0.5, reference_m=0.1))
    assert [r["coulomb_pos_N_m"] for r in rows] == cps[:2]


def test_robustness_on_bb01_writes_runs_and_leaderboard(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["robustness", "--spec", "bb01", "--nsim", "2", "--duration", "1", "--families", "friction,delay",
               "--workers", "1", "--no-plots", "--no-progress", "--json", "--out", str(out)])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["physics_dt_s"] == 1e-3
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert [(r["controller"], r["family"], r["sim"]) for r in rows] == [
        (c, f, str(i)) for c in ("lqr", "lqr-ee222") for f in ("friction", "delay") for i in range(2)]
    assert set(PARAMETERS) <= set(rows[0])
    md = (out / "leaderboard.md").read_text()
    assert "| friction | delay |" in md and "no Coulomb friction" in md
    assert any("no Coulomb friction" in n for n in d["leaderboard"]["notes"])


@pytest.mark.parametrize("argv, words", [
    (["robustness", "--controllers", "4.6"], "direct-drive beam"),
    (["robustness", "--controllers", "pid"], "direct-drive beam"),
    (["robustness", "--physics-dt", "0.002"], "divides 1 ms"),
    (["robustness", "--reference", "0.2"], "travel"),
    (["montecarlo", "--deadzone-comp", "off"], "dead-zone"),
    (["montecarlo", "--controller", "4.4.2"], "direct-drive beam"),
])
def test_what_does_not_apply_to_bb01_is_one_line_and_exit_2(tmp_path, capsys, argv, words):
    out = tmp_path / "o"
    extra = ["--out", str(out)] if argv[0] == "robustness" else []
    rc = main(argv + ["--spec", "bb01", "--nsim", "2", "--duration", "1"] + extra)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()
