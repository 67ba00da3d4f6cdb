"""``ballbeam rig run`` and ``rig check``: JSON output, one-line errors with exit code 2."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import fake_quanser, uninstall  # noqa: E402,F401

from ballbeam.models.runlog import read_log  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402


def test_help_touches_no_board(tmp_path):
    code = ("import sys\nfrom ballbeam.tools.cli import main\n"
            "try:\n    main(['rig', 'run', '--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
            "heavy = [m for m in ('ballbeam.hardware.loop', 'ballbeam.hardware.quanser', 'ballbeam.twin.virtual',"
            " 'quanser', 'mujoco') if m in sys.modules]\nprint('HEAVY', heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=str(tmp_path), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout
    assert "--dry-run" in out.stdout and "--board" in out.stdout


def test_run_virtual_json(tmp_path, capsys):
    log = tmp_path / "r" / "run.csv"
    rc = main(["rig", "run", "--board", "virtual", "--plant", "nonlinear", "--duration", "0.2", "--json",
               "--out", str(log.parent)])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("samples", "overruns", "period_jitter_p99_us", "stop_reason", "settling_time_2_s", "tilt_max_deg",
                "rms_voltage_V", "computation_p99_us"):
        assert key in out
    assert out["samples"] == 200 and out["stop_reason"] == "completed"
    meta, data = read_log(log)
    assert len(data["t"]) == 200 and meta["controller_name"] == "4.6"


def test_run_virtual_live_rerun(tmp_path, capsys):
    # the bridge's loop streaming live, the shadow twin re-synced: one row per streamed sample of
    # the rig, the twin and their residuals, read back from the .rrd (100 rows/s of a 0.5 s run)
    from rerun.chunk import RrdReader

    log, rrd = tmp_path / "r" / "run.csv", tmp_path / "r" / "run.rrd"
    rc = main(["rig", "run", "--board", "virtual", "--duration", "0.5", "--json", "--out", str(log.parent),
               "--rerun", "save", "--rerun-resync", "0.2"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["samples"] == 500
    rows = {}
    for ch in RrdReader(str(rrd)).stream().to_chunks():
        if not ch.is_static:
            p = str(ch.entity_path).lstrip("/")
            rows[p] = rows.get(p, 0) + ch.num_rows
    for p in ("rig/x", "twin/x", "residual/x", "twin/model/ball"):
        assert rows[p] == 50, p


def test_missing_quanser_api_is_exit_2_one_line(capsys):
    uninstall()
    rc = main(["rig", "run", "--board", "q4", "--duration", "0.1", "--no-log"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "pip install" in err


@pytest.mark.parametrize("argv", [
    ["rig", "run", "--board", "virtual", "--reference", "0.5"],          # beyond the travel (Table 3.1)
    ["rig", "run", "--board", "virtual", "--duration", "-1"],
    ["rig", "run", "--board", "virtual", "--no-command-limit"],
    ["rig", "run", "--board", "Not A Board"],
    ["rig", "run", "--board", "q4", "--x0", "0.1"],
    ["rig", "run", "--board", "virtual", "--controller", "nope"],
    ["rig", "run", "--board", "virtual", "--rerun", "--rerun-resync", "-1"],
    ["rig", "run", "--board", "virtual", "--rerun", "--rerun-rate", "0"],
    ["rig", "run", "--board", "virtual", "--cpu", "100000"],
])
def test_bad_input_is_exit_2_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "error" in err
    assert not (tmp_path / "rig-run.csv").exists()


def test_check_virtual(capsys):
    rc = main(["rig", "check", "--board", "virtual", "--plant", "nonlinear", "--samples", "10"])
    out = capsys.readouterr().out
    assert rc == 0 and "encoder 4" in out and "analog input 1" in out


def test_dry_run_on_fake_q4(fake_quanser, tmp_path, capsys):
    rc = main(["rig", "run", "--board", "q4", "--dry-run", "--duration", "0.1", "--json", "--out", str(tmp_path / "d"),
               "--deadline-ms", "1000"])      # a loaded test machine can stall 20 ms
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["dry_run"] and out["samples"] == 100
    assert all(v == 0.0 for v in fake_quanser.writes)
    assert fake_quanser.names()[0] == "open" and fake_quanser.names()[-1] == "close"
