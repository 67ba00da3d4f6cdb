"""Bad input, round three: every case of the hostile run that failed, one line and exit 2.

Each case runs ``ballbeam`` in this process (as tests/test_bad_input.py does) and checks what the
standards promise: exit 2, one line on stderr naming the problem, no traceback, nothing
clobbered or left behind, and the (fake) Q4 never touched. The inputs are the ones the run
used: an integer of 400 digits, a gear ratio of 1e-9, 5000-bit converters, JSON nested 100000
deep, an MPC of a million-step horizon or 1e12 iterations, logs with absurd time axes, devices
and FIFOs as inputs, a spec of a million keys, options that would do nothing.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import fake_quanser  # noqa: E402,F401  (the fake Q4 fixture)

from ballbeam.models.runlog import write_log  # noqa: E402
from ballbeam.models.spec import spec_to_toml  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402

SENTINEL = "do not clobber me\n"
BIG = "1" + "0" * 400     # 10**400: an integer no float holds


def _files(d: Path) -> dict:
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else "special")
            for p in d.rglob("*") if not p.is_dir()}


def _log(path: Path, t, meta=None):
    n = len(t)
    write_log(path, {"t": np.asarray(t, dtype=float), "u": np.zeros(n), "x": np.zeros(n), "theta": np.zeros(n),
                     "e": np.zeros(n)}, meta or {})


def _setup(d: Path) -> None:
    def overlay(name, body):
        (d / name).write_text('[overlay]\nbase = "default"\n' + body)
    overlay("bigint.toml", f"[motor]\nencoder_lines = {BIG}\n")
    overlay("bigfloat.toml", f"[motor]\nresistance_ohm = {BIG}\n")
    (d / "gear.toml").write_text(spec_to_toml({"motor.gear_ratio": 1e-9}))
    overlay("aobits.toml", "[electronics]\nboard_ao_bits = 5000\n")
    overlay("tiny.toml", "[motor]\ninductance_H = 1e-300\n")
    with open(d / "million.toml", "w") as fh:     # a million keys: refused by its size before parsing
        fh.write('[overlay]\nbase = "default"\n[motor]\n')
        fh.writelines(f"k{i} = 1\n" for i in range(1_000_000))
    overlay("manykeys.toml", "[motor]\n" + "".join(f"k{i} = 1\n" for i in range(300)))   # small, many keys
    (d / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (d / "deepobj.json").write_text('{"structure": "mpc", "Q": ' + "[" * 100_000 + "]" * 100_000 + "}")
    (d / "mpc_iter.json").write_text(json.dumps({"structure": "mpc", "max_iter": 1e12}))
    (d / "mpc_horizon.json").write_text(json.dumps({"structure": "mpc", "horizon": 1_000_000}))
    (d / "obs.json").write_text(json.dumps({"structure": "full_observer", "method": "acker",
                                            "poles": [-2, -2, -5, -1, -10], "observer_method": "place",
                                            "observer_poles": [-1e308, -44, -110, -22]}))
    (d / "smc.json").write_text(json.dumps({"structure": "sliding_mode", "eta_V": 1e300}))
    t = np.arange(600) * 1e-3
    _log(d / "dtmeta.csv", t, {"dt_s": 1e-9})
    _log(d / "tworows.csv", [0.0, 1e9])
    _log(d / "tinystep.csv", np.arange(600) * 1e-12)
    _log(d / "back.csv", np.r_[t[:300], t[:300]])
    _log(d / "ok.csv", t)
    for name in ("fifo.toml", "fifo.csv", "fifo.json", "fifo.txt"):
        os.mkfifo(d / name)
    (d / "exists.rrd").write_text(SENTINEL)
    (d / "exists.csv").write_text(SENTINEL)
    (d / "rrdfull").mkdir()
    (d / "rrdfull" / "run.rrd").write_text(SENTINEL)


Q4 = ["rig", "run", "--board", "q4", "--duration", "0.05", "--no-log"]
VR = ["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.05", "--no-log"]
SIM = ["simulate", "--plant", "linear", "--duration", "0.2"]

CASES = [
    # --- numbers of a spec: integers before float conversion, ranges with reasons -----------------
    ("spec_int_10e400_simulate", SIM + ["--spec", "bigint.toml"], "2**53"),
    ("spec_int_10e400_design", ["design", "--preset", "4.6", "--spec", "bigint.toml"], "2**53"),
    ("spec_int_10e400_identify", ["identify", "ok.csv", "--spec", "bigint.toml"], "2**53"),
    ("spec_int_10e400_rig", Q4 + ["--spec", "bigint.toml"], "2**53"),
    ("spec_int_10e400_float_field", SIM + ["--spec", "bigfloat.toml"], "2**53"),
    ("spec_gear_ratio_1e-9_rig", Q4 + ["--spec", "gear.toml"], "gear_ratio"),
    ("spec_gear_ratio_1e-9_virtual", VR + ["--spec", "gear.toml"], "gear_ratio"),
    ("spec_ao_bits_5000", SIM + ["--spec", "aobits.toml"], "board_ao_bits"),
    ("spec_ao_bits_5000_rig", Q4 + ["--spec", "aobits.toml"], "board_ao_bits"),
    ("spec_tiny_number", SIM + ["--spec", "tiny.toml"], "1e-12"),
    ("spec_million_keys", SIM + ["--spec", "million.toml"], "more than a spec file can need"),
    ("spec_many_keys_small_file", SIM + ["--spec", "manykeys.toml"], "keys"),
    # --- inputs that are not regular files ------------------------------------------------------
    ("spec_dev_zero", SIM + ["--spec", "/dev/zero"], "device"),
    ("spec_dev_urandom", SIM + ["--spec", "/dev/urandom"], "device"),
    ("spec_fifo", SIM + ["--spec", "fifo.toml"], "FIFO"),
    ("spec_folder", SIM + ["--spec", "."], "folder"),
    ("log_dev_zero_identify", ["identify", "/dev/zero"], "device"),
    ("log_dev_zero_overlay", ["overlay", "/dev/zero", "--save", "o.rrd"], "device"),
    ("log_fifo_identify", ["identify", "fifo.csv"], "FIFO"),
    ("log_fifo_render", ["render", "--log", "fifo.csv", "--save", "v.mp4"], "FIFO"),
    ("excitation_dev_zero", SIM + ["--excitation", "/dev/zero"], "device"),
    ("excitation_fifo", SIM + ["--excitation", "fifo.txt"], "FIFO"),
    ("controller_dev_zero", SIM + ["--controller", "/dev/zero"], "device"),
    ("controller_fifo", SIM + ["--controller", "fifo.json"], "FIFO"),
    ("controller_dev_zero_rig", Q4 + ["--controller", "/dev/zero"], "device"),
    ("controller_fifo_montecarlo", ["montecarlo", "--nsim", "2", "--duration", "0.2", "--controller", "fifo.json"],
     "FIFO"),
    # --- design files ----------------------------------------------------------------------------
    ("design_nested_100000_montecarlo", ["montecarlo", "--nsim", "2", "--duration", "0.2", "--controller",
                                         "deep.json"], "nested"),
    ("design_nested_100000_simulate", SIM + ["--controller", "deepobj.json"], "nested"),
    ("design_nested_100000_robustness", ["robustness", "--controllers", "deep.json", "--nsim", "2",
                                         "--duration", "0.2", "--out", "rb"], "nested"),
    ("mpc_max_iter_1e12", SIM + ["--controller", "mpc_iter.json"], "max_iter"),
    ("mpc_horizon_1e6_design", ["design", "--structure", "mpc", "--horizon", "1000000"], "horizon"),
    ("mpc_horizon_1e6_simulate", SIM + ["--controller", "mpc_horizon.json"], "horizon"),
    ("mpc_horizon_1e6_rig", Q4 + ["--controller", "mpc_horizon.json"], "horizon"),
    ("mpc_horizon_1e6_robustness", ["robustness", "--controllers", "mpc_horizon.json", "--nsim", "2",
                                    "--duration", "0.2", "--out", "rb"], "horizon"),
    ("observer_poles_1e308_file", VR + ["--controller", "obs.json"], "rad/s"),
    ("observer_poles_1e308_file_simulate", SIM + ["--controller", "obs.json"], "rad/s"),
    ("sliding_mode_eta_1e300", ["design", "--structure", "sliding_mode", "--eta", "1e300"], "eta"),
    ("sliding_mode_eta_1e300_file", SIM + ["--controller", "smc.json"], "eta"),
    # --- logs and their time axes ------------------------------------------------------------------
    ("overlay_meta_dt_1e-9", ["overlay", "dtmeta.csv", "--save", "o.rrd"], "dt_s"),
    ("overlay_rows_0_and_1e9", ["overlay", "tworows.csv", "--save", "o.rrd"], "step"),
    ("render_rows_0_and_1e9", ["render", "--log", "tworows.csv", "--save", "v.mp4"], "step"),
    ("identify_step_1e-12", ["identify", "tinystep.csv"], "step"),
    ("overlay_step_1e-12", ["overlay", "tinystep.csv", "--save", "o.rrd"], "step"),
    ("identify_time_goes_back", ["identify", "back.csv"], "goes back"),
    # --- scenario -------------------------------------------------------------------------------------
    ("simulate_delay_0.00037", ["simulate", "--duration", "0.2", "--delay", "0.00037"], "physics step"),
    # --- options that would do nothing, outputs checked before anything opens ------------------------
    ("montecarlo_address_without_ray", ["montecarlo", "--nsim", "2", "--duration", "0.2", "--address",
                                        "127.0.0.1:1"], "--engine ray"),
    ("rig_q4_physics_dt", Q4 + ["--physics-dt", "0.00025"], "physics-dt"),
    ("rig_q4_log_in_proc", ["rig", "run", "--board", "q4", "--duration", "0.05", "--out", "/proc/nope/run"],
     "cannot be made"),
    ("rig_rerun_rrd_exists", VR + ["--rerun", "save", "--out", "rrdfull"], "--overwrite"),
    ("simulate_out_in_proc", SIM + ["--out", "/proc/nope"], "cannot be made"),
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("round3")
    _setup(d)
    return d


def _run(argv, capsys):
    try:
        rc = main(list(argv))
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, [ln for ln in err.splitlines() if ln.strip()]


@pytest.mark.parametrize("name,argv,words", CASES, ids=[c[0] for c in CASES])
def test_round3(name, argv, words, inputs, monkeypatch, capsys, fake_quanser):
    if "mpc" in name:
        pytest.importorskip("osqp", reason="the mpc extra (osqp) is not installed")
    monkeypatch.chdir(inputs)
    before = _files(inputs)
    rc, lines = _run(argv, capsys)
    assert rc == 2, (rc, lines)
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert words.lower() in lines[0].lower(), lines[0]
    assert _files(inputs) == before              # nothing clobbered, nothing new (no partial file)
    assert fake_quanser.calls == [] and fake_quanser.writes == []    # the rig was never touched


def test_the_default_rrd_beside_an_overwritten_log_is_checked_too(inputs, monkeypatch, capsys):
    """``--rerun`` with a log: the .rrd goes beside it as DIR/run.rrd, and an existing one is refused
    unless --overwrite, which the log's own --overwrite gives (one check, off by default)."""
    monkeypatch.chdir(inputs)
    (inputs / "keep").mkdir()
    (inputs / "keep" / "run.rrd").write_text(SENTINEL)
    rc, lines = _run(["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.05",
                      "--out", "keep", "--rerun"], capsys)
    assert rc == 2 and "--overwrite" in lines[0] and len(lines) == 1
    assert (inputs / "keep" / "run.rrd").read_text() == SENTINEL and not (inputs / "keep" / "run.csv").exists()


def test_the_suite_covers_every_verb_named():
    verbs = {c[1][0] for c in CASES}
    assert {"simulate", "design", "identify", "rig", "montecarlo", "robustness", "overlay", "render"} <= verbs
    assert len({c[0] for c in CASES}) == len(CASES)


# --- what works on the other side of each bound -------------------------------------------------

def test_a_delay_of_whole_physics_steps_still_runs(capsys):
    assert main(["simulate", "--duration", "0.2", "--delay", "0.0005", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["physics_dt_s"] == 0.00025


def test_the_spec_bounds_pass_both_shipped_specs():
    from ballbeam.models.spec import load_spec
    for name in ("thesis", "bb01"):
        s = load_spec(name)
        assert s.counts_per_rev >= 1


def test_a_spec_at_its_bounds_loads_and_one_past_is_refused(tmp_path):
    from ballbeam.models.spec import SpecError, load_spec
    ok = tmp_path / "ok.toml"
    ok.write_text(spec_to_toml({"electronics.board_ao_bits": 32, "motor.gear_ratio": 0.01,
                                "motor.encoder_lines": 1_000_000}))
    s = load_spec(ok)
    assert s.electronics.board_ao_bits == 32 and s.motor.gear_ratio == 0.01
    for field, v in (("electronics.board_ao_bits", 33), ("motor.gear_ratio", 0.0099),
                     ("motor.encoder_lines", 1_000_001), ("motor.resistance_ohm", 1.1e6)):
        bad = tmp_path / "bad.toml"
        bad.write_text(spec_to_toml({field: v}))
        with pytest.raises(SpecError, match=field.split(".")[1]):
            load_spec(bad)


def test_a_spec_from_standard_input(monkeypatch):
    import io
    from ballbeam.models.spec import load_spec
    text = spec_to_toml({"motor.resistance_ohm": 5.0})
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(text.encode())))
    assert load_spec("-").motor.resistance_ohm == 5.0


def test_mpc_bounds_are_where_the_design_is_made():
    from ballbeam.control.mpc import MAX_HORIZON, MAX_ITER, MPCDesign
    MPCDesign(horizon=MAX_HORIZON, max_iter=MAX_ITER)            # the bounds themselves are allowed
    for kw in ({"horizon": MAX_HORIZON + 1}, {"max_iter": 1e12}, {"max_iter": MAX_ITER + 1}, {"horizon": True},
               {"eps": 0.0}, {"R": 1e300}, {"rate_Hz": 1e9}):
        with pytest.raises(ValueError):
            MPCDesign(**kw)


def test_a_raising_solver_is_one_line_in_simulate_and_a_stop_on_the_rig(tmp_path, monkeypatch, capsys):
    """OSQP raising inside a solve: simulate ends with one line (exit 2), rig run stops the board
    cleanly with stop reason controller_error (as before), and neither prints a traceback."""
    pytest.importorskip("osqp")
    from ballbeam.control import mpc

    def boom(self, *a, **k):
        raise TypeError("incompatible function arguments (the solver's own error)")
    monkeypatch.setattr(mpc.MPCProblem, "solve", boom)
    rc, lines = _run(SIM + ["--controller", "mpc"], capsys)
    assert rc == 2 and len(lines) == 1 and "QP solver failed" in lines[0] and "TypeError" in lines[0], lines
    monkeypatch.chdir(tmp_path)
    rc = main(["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.2", "--controller", "mpc",
               "--out", "r", "--deadline-ms", "1000"])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    from ballbeam.models.runlog import read_meta
    assert read_meta(tmp_path / "r" / "run.csv")["run_end"]["stop_reason"] == "controller_error"


def test_the_last_resort_handler_is_one_line_naming_the_input(monkeypatch, capsys):
    import ballbeam.tools.cmd_design as cd

    def broken(args):
        raise KeyError("an internal slip")
    monkeypatch.setattr(cd, "run", broken)
    rc, lines = _run(["design", "--preset", "4.6"], capsys)
    assert rc == 1 and len(lines) == 1, lines
    assert "internal error: KeyError" in lines[0] and "ballbeam design --preset 4.6" in lines[0]
    assert "bug" in lines[0]


def test_the_last_resort_can_show_the_traceback(monkeypatch, capsys):
    import ballbeam.tools.cmd_design as cd
    monkeypatch.setattr(cd, "run", lambda args: 1 / 0)
    monkeypatch.setenv("BALLBEAM_TRACEBACK", "1")
    rc, lines = _run(["design", "--preset", "4.6"], capsys)
    assert rc == 1 and any("Traceback" in ln for ln in lines) and "ZeroDivisionError" in lines[-1]


def test_a_full_disk_at_the_start_leaves_no_empty_sidecar(tmp_path, monkeypatch):
    """The sidecar is created exclusively, then written through a temporary file: when that write
    fails (ENOSPC), the empty sidecar it created is removed, and no CSV is made."""
    import errno

    import ballbeam.models.runlog as rl

    def full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(rl, "atomic_write_text", full)
    w = rl.RunLogWriter(tmp_path / "run.csv", ["t", "u", "x", "theta"])
    with pytest.raises(rl.LogError, match="No space left"):
        w.open()
    assert list(tmp_path.iterdir()) == []


def test_gym_duration_and_num_envs_are_bounded_before_anything_is_allocated():
    pytest.importorskip("gymnasium")
    import tracemalloc

    from ballbeam.gym.options import EnvOptions
    from ballbeam.gym.vector import BallBeamVectorEnv
    with pytest.raises(ValueError, match="duration_s"):
        EnvOptions(duration_s=1e12).validate(0.35, 1e-3)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="num_envs=10000"):
            BallBeamVectorEnv(10000)               # 20 s episodes: ~5.1 GB by the estimate
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50e6                             # refused before the batch is built


def test_a_rerun_worker_that_ignores_sigterm_is_killed_and_reported(monkeypatch):
    import subprocess

    from ballbeam.twin import rerun_live
    monkeypatch.setattr(rerun_live, "TERM_GRACE_S", 0.5)
    code = "import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"up"
    msg = rerun_live._stop(p, "did not end within 30 s of the run's end")
    assert p.poll() is not None and p.returncode == -9
    assert "killed" in msg and "SIGTERM" in msg


def test_memory_of_a_refused_input_stays_bounded_under_rlimit(tmp_path):
    """In a process limited to 1.5 GiB of address space, /dev/zero as a spec and a log of two rows
    at 0 and 1e9 s are refused in one line (before: 6-7 GB and a 447 GiB allocation)."""
    import resource
    import subprocess
    _log(tmp_path / "tworows.csv", [0.0, 1e9])
    code = ("import sys; from ballbeam.tools.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    lim = 3 << 29

    def limited():
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    for argv, words in ((["simulate", "--plant", "linear", "--spec", "/dev/zero"], "device"),
                        (["overlay", "tworows.csv", "--save", "o.rrd"], "step")):
        r = subprocess.run([sys.executable, "-c", code, *argv], cwd=tmp_path, capture_output=True, text=True,
                           preexec_fn=limited, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=300)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and words in lines[0], r.stderr[-2000:]
