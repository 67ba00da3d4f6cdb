"""ballbeam import-log (models/foreign_log.py): another lab's log as a run log, and the project's own logs unchanged.

The synthetic files take the shapes of the two public logs the issue names: YasiruFernando95/ball-and-beam-
sim-to-real's PID trials (a header, then '#' comment lines, uneven 8-33 ms steps, x in m, theta in rad, no
voltage) and jesus-mastrogiacomo/ball-and-beam-nonlinear's sine runs (no header, two comma-separated columns t,
pos, 50 Hz); and a headerless whitespace file in mm and degrees with no time column. The real files are read
where BALLBEAM_PUBLIC_LOGS names a folder holding them (see docs/identification.md for where they come from).
"""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ballbeam.control.identify import LoopChain
from ballbeam.models.foreign_log import ForeignLogError, ImportOptions, import_log, parse_map, parse_scale, read_table
from ballbeam.models.runlog import read_log, read_meta, write_log
from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main

PUBLIC = os.environ.get("BALLBEAM_PUBLIC_LOGS")


def _yasiru_like(path: Path, n=400, seed=0) -> dict:
    """Rows as the STM32 logger writes them: alternating ~9 ms and ~31 ms steps, extra columns, '#' lines after
    the header."""
    rng = np.random.default_rng(seed)
    steps = np.where(np.arange(n) % 2 == 0, 0.0088, 0.0312) + rng.uniform(-0.002, 0.002, n)
    t = 0.0216 + np.r_[0.0, np.cumsum(steps[:-1])]
    x = np.round(0.09 * np.cos(0.9 * t) / 1.5e-4) * 1.5e-4
    th = np.round(np.round(np.radians(10 * np.sin(0.9 * t)) / 1.745e-4) * 1.745e-4, 6)
    x, t = np.round(x, 6), np.round(t, 6)
    with open(path, "w") as fh:
        fh.write("time,time_rel,dt,x,xdot,theta,theta_deg\n# Run: trial_1\n# Controller: PID\n"
                 "# Distance scale: 0.15 m per unit\n")
        for i in range(n):
            fh.write(f"{1.7e9 + t[i]:.6f},{t[i]:.6f},{steps[i - 1] if i else 0.01:.6f},{x[i]:.6f},0.0,{th[i]:.6f},"
                     f"{math.degrees(th[i]):.4f}\n")
    return {"t": t, "x": x, "theta": th}


def test_a_yasiru_shaped_log_is_mapped_resampled_and_marked_imported(tmp_path):
    src = tmp_path / "PID_trial_1.csv"
    ref = _yasiru_like(src)
    out = tmp_path / "imp" / "run.csv"
    res = import_log(src, out, ImportOptions(mapping=parse_map("t=time_rel,x=x,beam_angle=theta")))
    meta, data = read_log(out, require=("t", "x", "beam_angle"))
    assert list(data) == ["t", "x", "beam_angle"]
    t = data["t"]
    # a uniform grid from 0 at the source's mean step, every value the linear interpolation of the source's
    step = (ref["t"][-1] - ref["t"][0]) / (len(ref["t"]) - 1)
    assert res.resampled and res.dt_s == pytest.approx(step, rel=1e-12)
    np.testing.assert_allclose(np.diff(t), step, rtol=1e-9)
    np.testing.assert_allclose(data["x"], np.interp(t + ref["t"][0], ref["t"], ref["x"]), atol=1e-15)
    np.testing.assert_allclose(data["beam_angle"], np.interp(t + ref["t"][0], ref["t"], ref["theta"]), atol=1e-15)
    assert res.largest_gap_s == pytest.approx(np.diff(ref["t"]).max(), abs=1e-9)
    imp = meta["imported"]
    assert meta["source"] == "imported" and meta["chain"] is None and meta["chain_applies"] is False
    assert meta["input"] == "beam_angle" and imp["inputs"] == ["beam_angle"]
    assert imp["map"] == {"t": "time_rel", "x": "x", "beam_angle": "theta"}
    assert imp["comments"] == ["Run: trial_1", "Controller: PID", "Distance scale: 0.15 m per unit"]
    assert imp["header"] and imp["delimiter"] == "," and imp["rows"] == len(ref["t"])
    assert imp["t_offset_s"] == pytest.approx(ref["t"][0]) and len(imp["sha256"]) == 64
    assert read_meta(out)["dt_s"] == pytest.approx(step)
    # no chain applies: none in auto, and the spec's refused in one line
    spec = load_spec()
    assert LoopChain.from_log(spec, meta, "auto") is None
    with pytest.raises(ValueError, match="imported from another rig"):
        LoopChain.from_log(spec, meta, "spec")


def test_a_headerless_whitespace_log_in_mm_and_degrees_with_a_given_step(tmp_path):
    src = tmp_path / "log.txt"
    x_mm = np.array([12.0, 13.5, 15.0, 16.0, 16.5, 16.0])
    a_deg = np.array([1.0, 0.5, 0.0, -0.5, -1.0, -1.5])
    src.write_text("# logger v2\n" + "\n".join(f"  {a}\t {b}   7" for a, b in zip(x_mm, a_deg)) + "\n")
    names, arr, comments, info = read_table(src)
    assert names == ["col0", "col1", "col2"] and not info["header"] and info["delimiter"] == "whitespace"
    out = tmp_path / "o" / "run.csv"
    res = import_log(src, out, ImportOptions(mapping={"x": "col0", "beam_angle": "col1"},
                                             scale=parse_scale("x=mm,beam_angle=deg"), dt_s=0.02))
    _, data = read_log(out, require=("t", "x"))
    np.testing.assert_allclose(data["t"], np.arange(6) * 0.02)
    np.testing.assert_allclose(data["x"], x_mm * 1e-3, rtol=1e-15)
    np.testing.assert_allclose(data["beam_angle"], np.radians(a_deg), rtol=1e-15)
    assert not res.resampled and res.meta["imported"]["scale"] == {"x": 1e-3, "beam_angle": math.pi / 180}
    # the same with spaces only
    src2 = tmp_path / "log2.txt"
    src2.write_text("\n".join(f"{a} {b}" for a, b in zip(x_mm, a_deg)) + "\n")
    assert read_table(src2)[3]["delimiter"] == "whitespace"


def test_a_position_only_log_imports_and_identify_says_it_has_no_input(tmp_path, capsys):
    src = tmp_path / "sin_10.csv"
    t = np.arange(300) * 0.02
    src.write_text("\n".join(f"{a:g},{0.1 * math.sin(a):.15g}" for a in t) + "\n")
    out = tmp_path / "m"
    assert main(["import-log", str(src), "--out", str(out), "--map", "t=col0,x=col1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["input"] is None and summary["samples"] == 300 and not summary["resampled"]
    for method in ("ball", "grey"):
        assert main(["identify", str(out / "run.csv"), "--method", method]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("needs the beam angle" in err or "needs the motor voltage" in err), err


def test_the_projects_own_logs_round_trip_unchanged(tmp_path):
    """A twin run's log (every column, its flags, its sidecar) copied through import-log with no options."""
    from ballbeam.control.presets import preset
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import simulate

    spec = load_spec()
    run = simulate(spec, make_controller(preset(spec, "4.4.2"), 1e-3, spec.motor_voltage_limit_V),
                   Scenario(duration_s=0.3), plant="twin", seed=3)
    src = run.write_log(tmp_path / "twin.csv")
    out = tmp_path / "copy" / "run.csv"
    res = import_log(src, out)
    assert res.identical_copy
    m0, d0 = read_log(src)
    m1, d1 = read_log(out)
    assert list(d0) == list(d1)
    for k in d0:
        assert np.array_equal(d0[k], d1[k]), k
    # the text is the same row for row
    assert src.read_text().splitlines() == out.read_text().splitlines()
    imported = m1.pop("imported")
    assert imported["identical_copy"] and imported["sha256"]
    m0.pop("csv"), m1.pop("csv")
    assert m0 == m1
    assert LoopChain.from_log(spec, m1, "auto") == LoopChain.from_log(spec, m0, "auto") is not None
    # transformed (resampled), the copy is a new log: no chain applies any more, the original meta kept
    res2 = import_log(src, tmp_path / "re" / "run.csv", ImportOptions(resample_dt_s=0.01))
    assert res2.meta["source"] == "imported" and res2.meta["imported"]["original_meta"]["source"] == "twin"
    _, d2 = read_log(tmp_path / "re" / "run.csv", require=("t", "x"))
    np.testing.assert_allclose(d2["x"], np.interp(d2["t"], d0["t"], d0["x"]))


@pytest.mark.parametrize("case,message", [
    ("gap", "gap of"), ("backwards", "not increasing"), ("column", "no column"), ("nan", "NaN"),
    ("no_x", "no ball position"), ("no_time", "no time column"), ("cells", "cells"), ("text", "not a number"),
    ("field", "unknown field"), ("missing", "not found"), ("scale", "neither a number nor a unit"),
])
def test_bad_foreign_logs_are_refused_in_one_line(case, message, tmp_path, capsys):
    src = tmp_path / "in.csv"
    rows = [(0.01 * i, 0.001 * i, 0.0001 * i) for i in range(50)]
    args = ["--map", "t=t,x=x,beam_angle=a"]
    if case == "gap":
        rows = rows[:20] + [(r[0] + 1.0, r[1], r[2]) for r in rows[20:]]
    elif case == "backwards":
        rows[10], rows[11] = rows[11], rows[10]
    elif case == "column":
        args = ["--map", "t=t,x=pos"]
    elif case == "no_x":
        args = ["--map", "t=t,beam_angle=a"]
    elif case == "no_time":
        args = ["--map", "x=x"]
    elif case == "field":
        args = ["--map", "t=t,volts=x"]
    elif case == "scale":
        args += ["--scale", "x=inch"]
    text = "t,x,a\n" + "\n".join(",".join(f"{v:g}" for v in r) for r in rows) + "\n"
    if case == "nan":
        text = text.replace("\n0.2,", "\nnan,")
    elif case == "cells":
        text = text.replace("\n0.2,0.02,0.002\n", "\n0.2,0.02\n")
    elif case == "text":
        text = text.replace("\n0.2,", "\nabc,")
    src.write_text(text)
    if case == "missing":
        src = tmp_path / "nope.csv"
    out = tmp_path / "o"
    assert main(["import-log", str(src), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (out / "run.csv").exists()


def test_an_existing_output_is_not_clobbered(tmp_path, capsys):
    src = tmp_path / "in.csv"
    src.write_text("t,x\n" + "\n".join(f"{0.01 * i},{0.001 * i}" for i in range(20)) + "\n")
    out = tmp_path / "o"
    assert main(["import-log", str(src), "--out", str(out)]) == 0
    before = (out / "run.csv").read_text()
    src.write_text("t,x\n" + "\n".join(f"{0.01 * i},{0.002 * i}" for i in range(20)) + "\n")
    assert main(["import-log", str(src), "--out", str(out)]) == 2
    assert (out / "run.csv").read_text() == before
    assert main(["import-log", str(src), "--out", str(out), "--overwrite"]) == 0
    assert (out / "run.csv").read_text() != before
    capsys.readouterr()


def test_a_written_log_keeps_its_required_columns(tmp_path):
    from ballbeam.models.runlog import LogError
    with pytest.raises(LogError, match="needs the columns"):
        write_log(tmp_path / "never.csv", {"t": [0.0], "x": [0.0]})
    assert not (tmp_path / "never.csv").exists()


# ---- the public logs themselves, where they are here ------------------------------------------------------
def _public(*parts) -> Path:
    if not PUBLIC:
        pytest.skip("BALLBEAM_PUBLIC_LOGS is not set (a folder with yasiru/ and mastrogiacomo/, "
                    "docs/identification.md)")
    p = Path(PUBLIC, *parts)
    if not p.exists():
        pytest.skip(f"{p} is not there")
    return p


@pytest.mark.parametrize("trial", ["PID_trial_11", "PID_trial_12"])
def test_the_yasiru_pid_trials_import(trial, tmp_path, capsys):
    src = _public("yasiru", "experiment_b", f"{trial}.csv")
    out = tmp_path / trial
    assert main(["import-log", str(src), "--out", str(out), "--map", "t=time_rel,x=x,beam_angle=theta",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["resampled"] and s["input"] == "beam_angle" and 1400 < s["samples"] < 1600
    assert 0.019 < s["dt_s"] < 0.021 and s["largest_gap_s"] < 0.04 and 29 < s["duration_s"] < 31


@pytest.mark.parametrize("name", ["sin_08", "sin_10", "sin_12"])
def test_the_mastrogiacomo_sine_runs_import(name, tmp_path, capsys):
    src = _public("mastrogiacomo", f"{name}.csv")
    out = tmp_path / name
    assert main(["import-log", str(src), "--out", str(out), "--map", "t=col0,x=col1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["input"] is None and s["dt_s"] == pytest.approx(0.02, rel=1e-6) and s["samples"] > 1000


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="a FIFO needs POSIX")
def test_a_fifo_or_a_device_is_one_line_and_nothing_is_written(tmp_path, capsys):
    """import-log reads its source through models.files.open_input, as every other input: a FIFO would block
    and /dev/zero would never end; both are refused before any read, exit 2, one line, no output folder."""
    from ballbeam.tools.cli import main
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    for src, words in ((fifo, "FIFO"), ("/dev/zero", "device")):
        out = tmp_path / f"out_{words}"
        rc = main(["import-log", str(src), "--out", str(out), "--map", "t=col0,x=col1,beam_angle=col2"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
        assert not out.exists()
