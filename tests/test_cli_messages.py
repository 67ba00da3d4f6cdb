"""What the commands tell a newcomer: where they wrote, what they checked, that long work started."""

from __future__ import annotations

import json
from pathlib import Path

from ballbeam.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_design_save_confirms_and_makes_its_folder(tmp_path, capsys):
    f = tmp_path / "new" / "my.json"          # the folder does not exist yet, as out/ in a fresh clone
    assert main(["design", "--method", "lqr", "--Q", "10,1,10,1,10", "--R", "0.05", "--save", str(f)]) == 0
    out = capsys.readouterr().out
    assert f"saved to {f}" in out and json.loads(f.read_text())["method"] == "lqr"
    g = tmp_path / "other" / "j.json"
    assert main(["design", "--method", "lqr", "--Q", "10,1,10,1,10", "--R", "0.05", "--json", "--save", str(g)]) == 0
    cap = capsys.readouterr()
    json.loads(cap.out)                       # stdout stays one JSON object
    assert f"saved to {g}" in cap.err and g.is_file()


def test_design_save_of_a_nonlinear_structure_makes_its_folder(tmp_path, capsys):
    f = tmp_path / "new" / "smc.json"
    assert main(["design", "--structure", "sliding_mode", "--poles=-1.5,-2,-2.5", "--eta", "3", "--save", str(f)]) == 0
    assert f"saved to {f}" in capsys.readouterr().out
    assert json.loads(f.read_text())["structure"] == "sliding_mode"


def test_regenerate_check_checks_the_checkout_and_says_so(monkeypatch, capsys):
    monkeypatch.chdir(ROOT / "tests")            # anywhere inside the checkout
    assert main(["regenerate-models", "--check"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("checked ") and "up to date" in line
    assert f"{ROOT / 'models'} (the checkout)" in line and str(ROOT / "models" / "rig_spec.toml") in line


def test_regenerate_check_lists_a_stale_file(tmp_path, capsys):
    out = tmp_path / "models"
    assert main(["regenerate-models", "--out", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"wrote 5 generated files in {out} (--out)")
    stale = sorted(p for p in out.rglob("*") if p.is_file())[0]
    stale.write_bytes(stale.read_bytes() + b" ")
    assert main(["regenerate-models", "--check", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert f"differs: {stale}" in text and "1 of" in text and "(--out)" in text


def test_montecarlo_says_it_started_when_stderr_is_not_a_terminal(capsys):
    assert main(["montecarlo", "--nsim", "2", "--duration", "1", "--json"]) == 0
    cap = capsys.readouterr()
    assert "running 2 twins x 1 s under 4.6" in cap.err
    json.loads(cap.out)


def test_montecarlo_out_writes_one_row_per_twin_and_the_summary(tmp_path, capsys):
    import csv
    out = tmp_path / "mc"
    assert main(["montecarlo", "--nsim", "3", "--duration", "1", "--workers", "1", "--no-progress", "--json",
                 "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert json.loads((out / "summary.json").read_text()) == summary
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert [r["sim"] for r in rows] == ["0", "1", "2"]
    assert {"rms_voltage_V", "settling_time_5_s"} <= set(rows[0])
    import numpy as np
    med = float(np.median([float(r["rms_voltage_V"]) for r in rows]))
    assert med == summary["rms_voltage_V"]["median"]        # the rows are the runs the summary summarises


def test_rig_run_without_out_writes_a_new_folder_under_out(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.05", "--deadline-ms", "1000",
            "--skip-sign-check", "--json"]
    assert main(argv) == 0
    log = json.loads(capsys.readouterr().out)["log"]
    folders = sorted(p for p in (tmp_path / "out").iterdir())
    assert len(folders) == 1 and folders[0].name.startswith("rig-run-")
    assert sorted(p.name for p in folders[0].iterdir()) == ["run.csv", "run.meta.json"]
    assert Path(log) == Path("out") / folders[0].name / "run.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]          # nothing in the current folder
    assert main(argv) == 0                                                   # a second one: its own folder
    assert len(list((tmp_path / "out").iterdir())) == 2


def test_rig_run_out_holds_the_log_and_the_recording(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["rig", "run", "--board", "virtual", "--plant", "linear", "--duration", "0.2", "--deadline-ms", "1000",
               "--skip-sign-check", "--json", "--out", str(out), "--rerun", "save", "--rerun-twin", "none"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["run.csv", "run.meta.json", "run.rrd"]
    assert main(["rig", "run", "--board", "virtual", "--duration", "0.05", "--out", str(out)]) == 2   # not empty
    assert "--overwrite" in capsys.readouterr().err


def test_identify_write_spec_goes_into_out(tmp_path, capsys):
    from ballbeam.models.spec import load_spec
    log = tmp_path / "id" / "run.csv"
    assert main(["simulate", "--controller", "5.3.1", "--reference", "0", "--no-friction", "--duration", "4",
                 "--excitation", "thesis:5.3.1,rms=1", "--out", str(log.parent)]) == 0
    capsys.readouterr()
    out = tmp_path / "ident"
    assert main(["identify", str(log), "--controller", "5.3.1", "--out", str(out), "--write-spec", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["spec_overlay"] == str(out / "spec.toml")
    assert {"result.json", "spec.toml"} <= {p.name for p in out.iterdir()}
    load_spec(out / "spec.toml")                      # the overlay loads as a spec


def test_an_address_that_answers_but_is_not_ray_is_one_line_at_once(tmp_path, capsys):
    """A port that accepts connections but is no Ray head (here an HTTP server): Ray itself would retry for
    minutes, printing its own log lines; the check says so in one line first."""
    import http.server
    import threading
    import time

    import pytest
    pytest.importorskip("ray")
    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):       # the server's own request log is not the command's stderr
            pass
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        t0 = time.monotonic()
        rc = main(["robustness", "--controllers", "4.6", "--nsim", "2", "--duration", "1", "--engine", "ray",
                   "--address", f"127.0.0.1:{srv.server_address[1]}", "--out", str(tmp_path / "r")])
        took = time.monotonic() - t0
    finally:
        srv.shutdown()
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "not a Ray head" in err, err
    assert took < 60            # not Ray's minutes of retries (a bound 10x the check's 3 s timeout, loaded)
    assert not (tmp_path / "r").exists()


def test_a_grpc_server_passes_the_address_check():
    """The check's HTTP/2 probe accepts what Ray's GCS is, a gRPC server."""
    from concurrent import futures

    import pytest
    grpc = pytest.importorskip("grpc")
    from ballbeam.twin.robustness.engines import check_address
    g = grpc.server(futures.ThreadPoolExecutor(1))
    port = g.add_insecure_port("127.0.0.1:0")
    g.start()
    try:
        check_address(f"127.0.0.1:{port}")
    finally:
        g.stop(0)
