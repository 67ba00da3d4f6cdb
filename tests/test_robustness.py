"""Robustness studies: per-simulation draws, chunk independence, the friction mapping, the
leaderboard's arithmetic, runs.csv and the command line's checks (no Ray here: test_robustness_ray)."""

import csv
import json
import math

import numpy as np
import pytest

from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main
from ballbeam.twin.robustness.chunk import ChunkTask, run_chunk
from ballbeam.twin.robustness.families import (FAMILIES, MAX_DELAY_STEPS, PARAMETERS, asymmetric_friction, draw_sim,
                                               nominal, sim_seed)
from ballbeam.twin.robustness.leaderboard import leaderboard, leaderboard_markdown
from ballbeam.twin.robustness.study import COLUMNS, write_runs_csv

#: the physics step of the bundled spec (sampling.physics_dt_s), every plant's default
PHYSICS_DT_S = load_spec().sampling.physics_dt_s

DT = 1e-3


def test_each_simulation_has_its_own_seed():
    seeds = {sim_seed(7, f, i) for f in FAMILIES for i in range(200)}
    assert len(seeds) == len(FAMILIES) * 200
    assert sim_seed(7, "noise", 3) == sim_seed(7, "noise", 3) != sim_seed(8, "noise", 3)


@pytest.mark.parametrize("family", FAMILIES)
def test_a_family_draws_its_own_columns_within_their_ranges(spec, family):
    nom = nominal(spec)
    own = {"parameters": {"ball_mass_factor", "beam_inertia_factor", "motor_inertia_factor", "damping_factor",
                          "sensor_gain_factor", "coulomb_pos_N_m", "coulomb_neg_N_m"},
           "noise": {"noise_factor"}, "delay": {"delay_s"},
           "quantisation": {"dac_bits", "adc_bits", "encoder_counts_per_rev"},
           "friction": {"coulomb_pos_N_m", "coulomb_neg_N_m"}, "all": set(PARAMETERS)}[family]
    cp0, cn0 = float(spec.motor_friction.coulomb_positive_N_m), float(spec.motor_friction.coulomb_negative_N_m)
    changed = set()
    for i in range(60):
        s, p, _ = draw_sim(spec, family, 0, i)
        assert s == sim_seed(0, family, i)
        changed |= {k for k in PARAMETERS if p[k] != nom[k]}
        assert set(p) == set(PARAMETERS)
        assert p["noise_factor"] in (1.0, 3.0, 10.0)
        steps = p["delay_s"] / DT
        assert 0 <= steps <= MAX_DELAY_STEPS and abs(steps - round(steps)) < 1e-9
        assert 8 <= p["dac_bits"] <= 12 and 10 <= p["adc_bits"] <= 14
        assert 400000 % p["encoder_counts_per_rev"] == 0 and p["encoder_counts_per_rev"] >= 400000 // 64
        if family in ("friction", "all"):
            assert 0.5 * cp0 <= p["coulomb_pos_N_m"] <= 1.5 * cp0 and 0.5 * cn0 <= p["coulomb_neg_N_m"] <= 1.5 * cn0
        if family == "parameters":       # both levels by one factor, Gaussian factors truncated at 3 sigma
            assert p["coulomb_pos_N_m"] / cp0 == pytest.approx(p["coulomb_neg_N_m"] / cn0, rel=1e-15)
            assert abs(p["ball_mass_factor"] - 1) <= 3 * 0.05 + 1e-12
    # every own column varies over 60 draws (noise: 3 levels; delay: 6 values), no other does
    assert changed == own, (family, changed ^ own)


def test_asymmetric_friction_is_minus_c_plus_forward_and_c_minus_backward():
    cp, cm = np.array([1.0, 2.0, 0.7]), np.array([1.0, 0.5, 1.9])
    loss, bias = asymmetric_friction(cp, cm)
    # MuJoCo's frictionloss opposes the motion with the loss; the bias is constant
    assert np.allclose(-loss + bias, -cp)        # positive velocity
    assert np.allclose(+loss + bias, cm)         # negative velocity
    assert bias[0] == 0 and loss[0] == 1.0       # symmetric: today's law, no torque


@pytest.mark.parametrize("controller", ["4.6", "pid"])
def test_a_simulation_does_not_depend_on_its_chunk(spec, controller):
    # the vectorised design (4.6) and the scalar-per-simulation path (pid) alike; family "all" draws
    # everything, so every per-simulation array (bits, delay, noise, friction torque) is exercised
    kw = dict(spec=spec, controller=controller, family="all", seed=3, duration_s=1.0)
    whole = run_chunk(ChunkTask(start=0, stop=4, nthread=2, **kw))
    parts = run_chunk(ChunkTask(start=1, stop=2, **kw)) + run_chunk(ChunkTask(start=2, stop=4, **kw))
    for a, b in zip(whole[1:], parts):
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b
    assert [r["sim"] for r in whole] == [0, 1, 2, 3]
    assert len({r["rms_voltage_V"] for r in whole}) == 4        # different rigs, different runs


def test_more_noise_costs_more_voltage(spec):
    # the same sims with the noise family's factor: the noisier runs have the larger RMS voltage on average
    rows = run_chunk(ChunkTask(spec=spec, controller="4.4.2", family="noise", seed=0, start=0, stop=12, duration_s=1.0))
    by = {}
    for r in rows:
        by.setdefault(r["noise_factor"], []).append(r["rms_voltage_V"])
    lv = sorted(by)
    assert len(lv) >= 2
    assert np.mean(by[lv[0]]) < np.mean(by[lv[-1]])


def _row(c, f, sim, ts, left=False):
    return {"controller": c, "family": f, "sim": sim, "settling_time_5_s": ts, "left_beam": left}


def test_leaderboard_scores_are_fractions_and_rank_by_the_mean():
    rows = [_row("a", "noise", i, 2.0 if i < 3 else None) for i in range(4)]          # 3/4
    rows += [_row("a", "delay", i, 2.0, left=(i == 0)) for i in range(4)]              # 3/4 (one left the beam)
    rows += [_row("b", "noise", i, 1.0) for i in range(4)]                             # 4/4
    rows += [_row("b", "delay", i, 1.0 if i < 2 else math.nan) for i in range(4)]      # 2/4
    board = leaderboard(rows, ["a", "b"], ["noise", "delay"])
    e = {x["controller"]: x for x in board["entries"]}
    assert e["a"]["scores"] == {"noise": 0.75, "delay": 0.75} and e["a"]["overall"] == 0.75
    assert e["b"]["scores"] == {"noise": 1.0, "delay": 0.5} and e["b"]["overall"] == 0.75
    # a tie on the score: the faster median settling time ranks first
    assert [x["controller"] for x in board["entries"]] == ["b", "a"] and e["b"]["median_settling_time_5_s"] == 1.0
    md = leaderboard_markdown(board)
    assert "| 1 | b | 75 % | 100 % | 50 % | 1.00 |" in md


def test_runs_csv_has_twelve_significant_digits(tmp_path):
    r = {c: None for c in COLUMNS}
    r.update(controller="4.6", family="noise", sim=0, seed=12, ball_mass_factor=1 / 3, left_beam=True, step_count=1)
    write_runs_csv(tmp_path / "r.csv", [r])
    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert list(rows[0]) == list(COLUMNS)
    assert rows[0]["ball_mass_factor"] == "0.333333333333" and rows[0]["left_beam"] == "1"
    assert rows[0]["settling_time_5_s"] == ""


BASE = ["robustness", "--controllers", "4.6", "--families", "noise", "--nsim", "2", "--duration", "1",
        "--no-progress"]


@pytest.mark.parametrize("extra, words", [
    (["--families", "gravity"], "unknown gravity"),
    (["--controllers", "9.9"], "unknown controller"),
    (["--nsim", "0"], "--nsim"),
    (["--address", "127.0.0.1:6379"], "needs --engine ray"),
    (["--workers", "-1"], "--workers"),
    (["--duration", "nan"], "finite"),
    (["--physics-dt", "0.0003"], "divisor of the control period"),
    (["--physics-dt", "0"], "--physics-dt"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, words):
    out = tmp_path / "o"
    rc = main(BASE + extra + ["--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()


def test_a_non_empty_out_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "runs.csv").write_text("mine")
    assert main(BASE + ["--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err and (out / "runs.csv").read_text() == "mine"
    assert main(BASE + ["--out", str(out), "--overwrite", "--no-plots", "--json"]) == 0
    assert (out / "runs.csv").read_text() != "mine"


def test_the_command_writes_runs_leaderboard_and_plots(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(BASE + ["--controllers", "4.6,pid", "--families", "noise,delay", "--out", str(out), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["engine"] == "local" and d["wall_time_s"] > 0
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert [(r["controller"], r["family"], r["sim"]) for r in rows] == [
        (c, f, str(i)) for c in ("4.6", "pid") for f in ("noise", "delay") for i in range(2)]
    assert {e["controller"] for e in d["leaderboard"]["entries"]} == {"4.6", "pid"}
    md = (out / "leaderboard.md").read_text()
    assert "| noise | delay |" in md
    assert d["physics_dt_s"] == d["leaderboard"]["physics_dt_s"] == PHYSICS_DT_S   # the plants' step
    assert f"Physics step {1e3 * PHYSICS_DT_S:g} ms." in md
    assert len(d["plots"]) == 4 and all((out / p.split("/")[-1]).stat().st_size > 1000 for p in d["plots"])


def test_the_physics_step_changes_the_physics_not_the_draws(spec, tmp_path, capsys):
    kw = dict(spec=spec, controller="4.6", family="all", seed=1, start=0, stop=3, duration_s=1.0)
    fine, coarse = run_chunk(ChunkTask(**kw)), run_chunk(ChunkTask(physics_dt_s=1e-3, **kw))
    for a, b in zip(fine, coarse):
        assert {k: a[k] for k in ("seed",) + PARAMETERS} == {k: b[k] for k in ("seed",) + PARAMETERS}
        assert a["rms_voltage_V"] != b["rms_voltage_V"]
    rc = main(BASE + ["--physics-dt", "0.0005", "--no-plots", "--json", "--out", str(tmp_path / "o")])
    assert rc == 0 and json.loads(capsys.readouterr().out)["physics_dt_s"] == 0.0005
