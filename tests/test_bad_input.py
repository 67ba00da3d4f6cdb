"""The bad-input suite: every verb, table-driven.

Each case runs ``ballbeam`` in this process and checks what the standards promise for bad
input: exit status 2, exactly one line on stderr that names the problem, no traceback,
nothing clobbered (a sentinel file at every output path a case names is byte-for-byte
unchanged, and no new file appears in the case's folder). On the rig (the fake Q4 of
tests/fake_quanser.py) the card is never opened by a refused run, so nothing is written at all.
The cases are the hostile-user tries of issue 12 and their neighbours.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import fake_quanser  # noqa: E402,F401  (the fake Q4 fixture)

from ballbeam.models.spec import spec_to_toml  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402

SENTINEL = "do not clobber me\n"


def _files(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in d.rglob("*") if p.is_file()}


def _setup(d: Path) -> None:
    """Files the cases point at: sentinels, broken specs and logs, overlays that widen limits."""
    for name in ("exists.csv", "exists.meta.json", "exists.json", "exists.rrd", "exists.toml", "exists.png", "exists.mp4"):
        (d / name).write_text(SENTINEL)
    (d / "notdir").write_text(SENTINEL)
    (d / "adir").mkdir()
    (d / "full").mkdir()
    (d / "full" / "run.csv").write_text(SENTINEL)
    (d / "sidecar_only").mkdir()
    (d / "sidecar_only" / "run.meta.json").write_text(SENTINEL)
    (d / "rrddir").mkdir()
    (d / "rrddir" / "run.rrd").mkdir()
    (d / "sidecar.rrd").write_text(SENTINEL)
    (d / "ro").mkdir()
    (d / "notutf8.toml").write_bytes(b"[overlay]\nbase = \"default\"\n# \xff\xfe\xfa\n")
    (d / "notoml.toml").write_text("this is [ not toml\n")
    (d / "badmeta.csv").write_text('# ballbeam run log v1\n# meta [1, 2, 3]\nt,u,x,theta\n0,0,0,0\n0.001,0,0,0\n')
    (d / "badjson.csv").write_text('# ballbeam run log v1\n# meta {"a": \nt,u,x,theta\n0,0,0,0\n')
    (d / "nocols.csv").write_text("a,b\n1,2\n")
    (d / "norows.csv").write_text("t,u,x,theta\n")
    (d / "text.csv").write_text("t,u,x,theta\n0,0,zero,0\n")
    (d / "sidecar.csv").write_text("t,u,x,theta\n0,0,0,0\n0.001,0,0,0\n")
    (d / "sidecar.meta.json").write_text("[1, 2]")
    (d / "binary.csv").write_bytes(b"\x00\xff\xfe\x01" * 100)

    def overlay(name, values):
        (d / name).write_text(spec_to_toml(values))
    overlay("board10.toml", {"electronics.board_command_limit_V": 10.0})
    overlay("beam45.toml", {"limits.beam_angle_rad": 0.785})
    overlay("travel.toml", {"limits.ball_travel_m": 0.349999 + 0.0})   # tighter: allowed (control case below)
    overlay("motor48.toml", {"motor.rated_voltage_V": 48.0})
    overlay("gain2.toml", {"electronics.amplifier_gain": 2.0, "electronics.board_command_limit_V": 10.0})
    overlay("amp48.toml", {"electronics.amplifier_max_V": 48.0})
    overlay("fast.toml", {"sampling.control_rate_Hz": 1e9})
    overlay("slow.toml", {"sampling.control_rate_Hz": 0.01})


def _chmod_ro(d: Path):
    os.chmod(d / "ro", 0o555)


Q4 = ["rig", "run", "--board", "q4", "--duration", "0.05"]
VR = ["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.05"]

CASES = [
    # --- rig run: hard limits ------------------------------------------------------------
    ("rig_board_limit_widened", Q4 + ["--spec", "board10.toml", "--no-log"], "board_command_limit_V"),
    ("rig_beam_limit_widened", Q4 + ["--spec", "beam45.toml", "--no-log"], "beam_angle_rad"),
    ("rig_motor_rating_widened", Q4 + ["--spec", "motor48.toml", "--no-log"], "rated_voltage_V"),
    ("rig_amp_rating_widened", Q4 + ["--spec", "amp48.toml", "--no-log"], "amplifier_max_V"),
    ("rig_low_gain_loophole", Q4 + ["--spec", "gain2.toml", "--no-log", "--accept-spec-limits"], "rated"),
    ("rig_board_10V_even_accepted", Q4 + ["--spec", "board10.toml", "--no-log", "--accept-spec-limits"], "rated"),
    ("rig_virtual_board_widened", VR + ["--spec", "board10.toml", "--no-log"], "accept-spec-limits"),
    ("rig_watchdog_off", Q4 + ["--watchdog-ms", "0", "--no-log"], "accept-spec-limits"),
    ("rig_watchdog_long", Q4 + ["--watchdog-ms", "500", "--no-log"], "100 ms"),
    ("rig_watchdog_negative", Q4 + ["--watchdog-ms", "-1", "--no-log"], "watchdog"),
    ("rig_watchdog_nan", Q4 + ["--watchdog-ms", "nan", "--no-log"], "finite"),
    # --- rig run: logs and outputs ---------------------------------------------------------
    ("rig_log_exists", Q4 + ["--out", "full"], "not empty"),               # full/run.csv is there
    ("rig_log_sidecar_exists", Q4 + ["--out", "sidecar_only"], "not empty"),   # its run.meta.json is there
    ("rig_out_is_a_file", Q4 + ["--out", "notdir"], "not a folder"),
    ("rig_log_under_a_file", Q4 + ["--out", "notdir/run"], "not a folder"),
    ("rig_log_read_only_dir", Q4 + ["--out", "ro/run"], "not writable"),
    ("rig_rrd_exists_dir", VR + ["--no-log", "--rerun", "save", "--out", "rrddir", "--overwrite"], "folder"),
    ("rig_rrd_under_a_file", VR + ["--no-log", "--rerun", "save", "--out", "notdir/x"], "not a folder"),
    # --- rig run: numbers -------------------------------------------------------------------
    ("rig_deadline_zero", Q4 + ["--deadline-ms", "0", "--no-log"], "deadline"),
    ("rig_deadline_huge", Q4 + ["--deadline-ms", "1e9", "--no-log"], "deadline"),
    ("rig_ramp_negative", Q4 + ["--ramp", "-1", "--no-log"], "ramp"),
    ("rig_ramp_inf", Q4 + ["--ramp", "inf", "--no-log"], "finite"),
    ("rig_delay", Q4 + ["--delay", "0.01", "--no-log"], "delay"),
    ("rig_seed_negative", VR + ["--seed", "-5", "--no-log"], "seed"),
    ("rig_duration_huge", Q4 + ["--duration", "1e7", "--no-log"], "duration"),
    ("rig_dt_tiny", Q4 + ["--dt", "1e-9", "--no-log"], "dt"),
    ("rig_fast_spec", Q4 + ["--spec", "fast.toml", "--no-log"], "rate"),
    ("rig_voltage_limit_neg", Q4 + ["--voltage-limit", "-3", "--no-log"], "voltage-limit"),
    ("rig_x0_on_q4", Q4 + ["--x0", "0.1", "--no-log"], "virtual"),
    ("rig_command_limit_off", Q4 + ["--no-command-limit", "--no-log"], "safety"),
    ("rig_cpu_bad", Q4 + ["--cpu", "99999", "--no-log"], "cpu"),
    ("rig_spec_not_utf8", Q4 + ["--spec", "notutf8.toml", "--no-log"], "UTF-8"),
    ("rig_spec_not_toml", Q4 + ["--spec", "notoml.toml", "--no-log"], "TOML"),
    ("rig_spec_missing", Q4 + ["--spec", "nope.toml", "--no-log"], "not found"),
    ("rig_controller_unknown", Q4 + ["--controller", "nope", "--no-log"], "nope"),
    ("rig_rerun_rate_zero", VR + ["--no-log", "--rerun", "--rerun-rate", "0"], "rerun-rate"),
    ("rig_check_samples_zero", ["rig", "check", "--board", "q4", "--samples", "0"], "samples"),
    ("rig_check_samples_huge", ["rig", "check", "--board", "q4", "--samples", "100000000"], "samples"),
    ("rig_check_spec_not_utf8", ["rig", "check", "--board", "q4", "--spec", "notutf8.toml"], "UTF-8"),
    # --- simulate -----------------------------------------------------------------------------
    ("sim_seed_negative", ["simulate", "--plant", "linear", "--seed", "-5"], "seed"),
    ("sim_delay_negative", ["simulate", "--plant", "linear", "--delay", "-0.1"], "delay"),
    ("sim_delay_huge", ["simulate", "--plant", "linear", "--delay", "100"], "delay"),
    ("sim_fast_spec", ["simulate", "--plant", "linear", "--spec", "fast.toml"], "rate"),
    ("sim_slow_spec", ["simulate", "--plant", "linear", "--spec", "slow.toml"], "rate"),
    ("sim_dt_huge", ["simulate", "--plant", "linear", "--dt", "1e9"], "dt"),
    ("sim_duration_nan", ["simulate", "--plant", "linear", "--duration", "nan"], "finite"),
    ("sim_memory", ["simulate", "--plant", "linear", "--duration", "3600", "--dt", "1e-5"], "GB"),
    ("sim_out_is_file", ["simulate", "--plant", "linear", "--out", "notdir"], "not a folder"),
    ("sim_out_read_only", ["simulate", "--plant", "linear", "--out", "ro/sub"], "not writable"),
    ("sim_reference_inf", ["simulate", "--plant", "linear", "--reference", "inf"], "finite"),
    ("sim_spec_not_utf8", ["simulate", "--plant", "linear", "--spec", "notutf8.toml"], "UTF-8"),
    ("sim_excitation_bad_meta", ["simulate", "--plant", "linear", "--excitation", "badmeta.csv"], "JSON object"),
    # --- design -------------------------------------------------------------------------------
    ("design_dt_huge", ["design", "--preset", "4.6", "--dt", "1e9"], "dt"),
    ("design_dt_zero", ["design", "--preset", "4.6", "--dt", "0"], "dt"),
    ("design_poles_huge", ["design", "--method", "place", "--poles", "-1e308,-2,-3,-4,-5"], "typo"),
    ("design_poles_nan", ["design", "--method", "place", "--poles", "nan,-2,-3,-4,-5"], "finite"),
    ("design_Q_inf", ["design", "--method", "lqr", "--Q", "1,inf,1,1,1"], "finite"),
    ("design_R_zero", ["design", "--method", "lqr", "--Q", "1,1,1,1,1", "--R", "0"], "R"),
    ("design_R_huge", ["design", "--method", "lqr", "--Q", "1,1,1,1,1", "--R", "1e308"], "R"),
    ("design_save_is_dir", ["design", "--preset", "4.6", "--save", "adir"], "folder"),
    ("design_save_under_file", ["design", "--preset", "4.6", "--save", "notdir/d.json"], "not a folder"),
    ("design_observer_scale_neg", ["design", "--method", "place", "--poles", "-1,-2,-3,-4,-5",
                                   "--observer-scale", "-1"], "observer-scale"),
    # --- compare, montecarlo, validate -----------------------------------------------------------
    ("compare_seed_negative", ["compare", "--seed", "-1"], "seed"),
    ("compare_out_is_file", ["compare", "--out", "notdir"], "not a folder"),
    ("compare_fast_spec", ["compare", "--spec", "fast.toml"], "rate"),
    ("mc_memory", ["montecarlo", "--nsim", "100000", "--duration", "3600"], "GB"),
    ("mc_workers_negative", ["montecarlo", "--workers", "-2"], "workers"),
    ("mc_spread_nan", ["montecarlo", "--spread", "nan"], "finite"),
    ("rb_family", ["robustness", "--families", "gravity", "--out", "o"], "unknown gravity"),
    ("rb_out_file", ["robustness", "--out", "notdir"], "not a folder"),
    ("rb_nsim", ["robustness", "--nsim", "0", "--out", "o"], "--nsim"),
    ("rb_address", ["robustness", "--engine", "ray", "--address", "127.0.0.1:1", "--out", "o"], "no Ray head"),
    ("rb_address_local", ["robustness", "--address", "127.0.0.1:1", "--out", "o"], "needs --engine ray"),
    ("mc_ray_address", ["montecarlo", "--engine", "ray", "--address", "nonsense"], "HOST:PORT"),
    ("validate_plot_is_dir", ["validate-linearisation", "--save", "adir"], "folder"),
    ("validate_plot_under_file", ["validate-linearisation", "--save", "notdir/p.png"], "not a folder"),
    # --- identify, overlay, calibrate, render, regenerate ----------------------------------------
    ("identify_meta_not_object", ["identify", "badmeta.csv"], "JSON object"),
    ("identify_meta_not_json", ["identify", "badjson.csv"], "JSON"),
    ("identify_sidecar_not_object", ["identify", "sidecar.csv"], "JSON object"),
    ("identify_no_columns", ["identify", "nocols.csv"], "missing column"),
    ("identify_no_rows", ["identify", "norows.csv"], "no data rows"),
    ("identify_text_cell", ["identify", "text.csv"], "not a number"),
    ("identify_binary", ["identify", "binary.csv"], "cannot read"),
    ("identify_log_is_dir", ["identify", "adir"], "folder"),
    ("identify_fix_negative", ["identify", "sidecar.csv", "--fix", "R=-4.7"], "fix"),
    ("identify_fix_nan", ["identify", "sidecar.csv", "--fix", "R=nan"], "fix"),
    ("identify_feedback_huge", ["identify", "sidecar.csv", "--feedback", "1e308,1,1,1"], "typo"),
    ("identify_write_spec_dir", ["identify", "sidecar.csv", "--write-spec", "--out", "notdir"], "folder"),
    ("identify_out_is_file", ["identify", "sidecar.csv", "--out", "notdir"], "not a folder"),
    ("overlay_meta_not_object", ["overlay", "badmeta.csv", "--save", "o.rrd"], "JSON object"),
    ("overlay_save_is_dir", ["overlay", "sidecar.csv", "--save", "adir"], "folder"),
    ("overlay_resync_negative", ["overlay", "sidecar.csv", "--save", "o.rrd", "--resync", "-1"], "resync"),
    ("calibrate_sweep_out_dir", ["calibrate", "deadzone", "badmeta.csv", "--save", "adir"], "folder"),
    ("calibrate_gravity_nan", ["calibrate", "pendulum", "--period", "1.4", "--pivot-to-com", "0.3",
                               "--mass", "1", "--gravity", "nan"], "finite"),
    ("render_output_is_dir", ["render", "--save", "adir"], "folder"),
    ("render_output_under_file", ["render", "--save", "notdir/v.mp4"], "not a folder"),
    ("render_fps_inf", ["render", "--fps", "inf"], "finite"),
    ("regenerate_out_is_file", ["regenerate-models", "--out", "notdir"], "not a folder"),
    # --- nothing is clobbered without --overwrite --------------------------------------------------
    ("design_save_exists", ["design", "--preset", "4.6", "--save", "exists.json"], "--overwrite"),
    ("sim_out_not_empty", ["simulate", "--plant", "linear", "--out", "full"], "--overwrite"),
    ("compare_out_not_empty", ["compare", "--out", "full"], "--overwrite"),
    ("identify_write_spec_exists", ["identify", "sidecar.csv", "--write-spec", "--out", "full"], "--overwrite"),
    ("identify_out_not_empty", ["identify", "sidecar.csv", "--out", "full"], "--overwrite"),
    ("validate_plot_exists", ["validate-linearisation", "--save", "exists.png"], "--overwrite"),
    ("motor_curve_plot_exists", ["motor-curve", "--save", "exists.png"], "--overwrite"),
    ("overlay_save_exists", ["overlay", "sidecar.csv", "--save", "exists.rrd"], "--overwrite"),
    ("overlay_default_rrd_exists", ["overlay", "sidecar.csv"], "--overwrite"),
    ("calibrate_out_exists", ["calibrate", "deadzone", "badmeta.csv", "--save", "exists.csv"], "--overwrite"),
    ("render_output_exists", ["render", "--save", "exists.mp4"], "--overwrite"),
    ("render_stereo_output_exists", ["render", "--stereo", "--save", "exists.csv"], "--overwrite"),
    # --- the BB01 (--spec bb01, the lever-arm layout): what its layout has no model of stays refused ---
    ("bb01_thesis_preset", ["simulate", "--spec", "bb01", "--controller", "4.6", "--reference", "0.05"],
     "lqr, lqr-ee222"),
    ("bb01_pid", ["rig", "run", "--spec", "bb01", "--controller", "pid", "--reference", "0.05", "--out", "full",
                  "--overwrite"], "direct-drive"),
    ("bb01_default_reference", ["simulate", "--spec", "bb01"], "travel"),
    ("bb01_design_poles", ["design", "--spec", "bb01", "--poles", "-1,-2,-3,-4,-5", "--save", "new.json"],
     "thesis' designs"),
    ("bb01_design_thesis_preset", ["design", "--spec", "bb01", "--preset", "4.6", "--save", "new.json"], "lqr"),
    ("bb01_design_weights", ["design", "--spec", "bb01", "--Q", "1,2,3"], "q_x[,q_i]"),
    ("bb01_identify_fix", ["identify", "sidecar.csv", "--spec", "bb01", "--fix", "rolling_factor=1.4"], "grey box"),
    ("bb01_identify_write_spec", ["identify", "sidecar.csv", "--spec", "bb01", "--write-spec", "--out", "new"],
     "grey box"),
    ("bb01_identify_grey", ["identify", "sidecar.csv", "--spec", "bb01", "--method", "grey"], "structured or black"),
    ("q2_usb_thesis_wiring", ["rig", "run", "--board", "q2_usb", "--duration", "0.1", "--out", "full",
                              "--overwrite"], "encoders 1 to 2"),
]


@pytest.mark.parametrize("name,argv,words", CASES, ids=[c[0] for c in CASES])
def test_bad_input(name, argv, words, tmp_path, monkeypatch, capsys, fake_quanser):
    if "read_only" in name and hasattr(os, "geteuid") and os.geteuid() == 0:
        pytest.skip("root may write to a read-only folder")
    _setup(tmp_path)
    _chmod_ro(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = _files(tmp_path)
    try:
        rc = main(list(argv))
    except SystemExit as e:    # argparse's own refusals
        rc = e.code
    finally:
        os.chmod(tmp_path / "ro", 0o755)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, err)
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert words.lower() in lines[0].lower(), lines[0]
    assert _files(tmp_path) == before            # nothing clobbered, nothing new
    assert fake_quanser.calls == [] and fake_quanser.writes == []    # the rig was never touched


def test_the_suite_is_big_enough():
    assert len(CASES) >= 60 and len({c[0] for c in CASES}) == len(CASES)
    assert len({c[1][0] for c in CASES}) >= 10   # every verb


def test_tighter_limits_are_accepted_and_printed(tmp_path, monkeypatch, capsys, fake_quanser):
    """A control case: a spec that tightens a limit runs, and the limits are printed and logged."""
    from ballbeam.models.runlog import read_log
    (tmp_path / "tight.toml").write_text(spec_to_toml({"limits.ball_travel_m": 0.3,
                                                       "electronics.board_command_limit_V": 3.0}))
    monkeypatch.chdir(tmp_path)
    rc = main(Q4 + ["--spec", "tight.toml", "--out", "t", "--deadline-ms", "1000"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "board +-3 V" in err and "ball +-0.3 m" in err
    meta, _ = read_log(tmp_path / "t" / "run.csv")
    assert meta["limits_in_force"]["board_command_limit_V"] == 3.0 and meta["run_end"]["stop_reason"] == "completed"
    assert max(abs(v) for v in fake_quanser.writes) <= 3.0 and fake_quanser.writes[-1] == 0.0


def test_widened_limits_with_the_acknowledgement_run_and_say_so(tmp_path, monkeypatch, capsys, fake_quanser):
    (tmp_path / "beam.toml").write_text(spec_to_toml({"limits.beam_angle_rad": 0.6}))
    monkeypatch.chdir(tmp_path)
    rc = main(Q4 + ["--spec", "beam.toml", "--out", "w", "--accept-spec-limits", "--deadline-ms", "1000"])
    err = capsys.readouterr().err
    assert rc == 0 and "WIDENED" in err and "beam_angle_rad" in err
    assert max(abs(v) for v in fake_quanser.writes) <= 4.8


def test_default_log_names_never_collide(tmp_path, monkeypatch, capsys, fake_quanser):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert main(Q4 + ["--deadline-ms", "1000"]) == 0
    logs = sorted(p.parent.name for p in tmp_path.glob("out/rig-run-*/run.csv"))
    assert len(logs) == 2 and len(list(tmp_path.glob("out/rig-run-*/run.meta.json"))) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]       # nothing in the current folder


def test_overwrite_replaces_a_log_on_purpose(tmp_path, monkeypatch, capsys, fake_quanser):
    from ballbeam.models.runlog import read_log
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "run.csv").write_text(SENTINEL)
    assert main(Q4 + ["--out", "r", "--overwrite", "--deadline-ms", "1000"]) == 0
    meta, data = read_log(tmp_path / "r" / "run.csv")
    assert len(data["t"]) == 50 and meta["run_end"]["samples"] == 50


def test_a_run_that_fails_at_its_first_read_keeps_the_old_log(tmp_path, monkeypatch, capsys, fake_quanser):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "run.csv").write_text(SENTINEL)
    fake_quanser.fail["task_read"] = "always"
    rc = main(Q4 + ["--out", "r"])
    assert rc == 2 and (tmp_path / "r" / "run.csv").read_text() == SENTINEL and fake_quanser.calls == []


def test_overwrite_replaces_an_output_on_purpose(tmp_path, monkeypatch, capsys):
    """The refusal above is a default, not a wall: with --overwrite the same command replaces the file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.json").write_text(SENTINEL)
    assert main(["design", "--preset", "4.6", "--save", "d.json"]) == 2
    assert (tmp_path / "d.json").read_text() == SENTINEL
    assert main(["design", "--preset", "4.6", "--save", "d.json", "--overwrite"]) == 0
    assert (tmp_path / "d.json").read_text() != SENTINEL and '"structure"' in (tmp_path / "d.json").read_text()
