"""Every CSV the project writes opens with no options in pandas and in the csv module.

The logs come from the command line itself: ``simulate --out`` (a plain run and an
identification run with an excitation), ``rig run --out`` on the virtual board and
``calibrate deadzone --out``. Each must have its header on line 1, one row per sample, and
numbers only below it, so that pandas, polars, MATLAB's readtable and a spreadsheet agree.
"""

from __future__ import annotations

import csv
import json
import math

import pytest

pd = pytest.importorskip("pandas", reason="pandas is in the test extra: pip install '.[test]'")

from ballbeam.models.spec import data_path  # noqa: E402
from ballbeam.models.runlog import meta_path, read_log  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402


def _check_plain_csv(path, *, rows: int | None = None) -> list[str]:
    with open(path, newline="", encoding="utf-8") as fh:
        table = list(csv.reader(fh))
    header, body = table[0], table[1:]
    assert header and all(h and not h.startswith("#") for h in header), header
    assert all(len(r) == len(header) for r in body)
    assert all(math.isfinite(float(v)) or v.lower() == "nan" for r in body for v in r)   # numbers only
    df = pd.read_csv(path)
    assert list(df.columns) == header
    assert len(df) == len(body)
    assert all(pd.api.types.is_numeric_dtype(df[c]) for c in df.columns)
    if rows is not None:
        assert len(body) == rows
    return header


def test_simulate_out_log(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", "--plant", "linear", "--duration", "1", "--out", str(out)]) == 0
    header = _check_plain_csv(out / "run.csv", rows=1000)
    meta, data = read_log(out / "run.csv")
    assert {"t", "u", "x", "theta", "reference"} <= set(header)
    df = pd.read_csv(out / "run.csv")
    assert df["x"].to_numpy().tolist() == data["x"].tolist()     # the same numbers as the project's reader
    assert json.loads(meta_path(out / "run.csv").read_text())["format"] == "ballbeam run log v2"


def test_identification_run_log(tmp_path):
    out = tmp_path / "id"
    assert main(["simulate", "--controller", "5.3.1", "--reference", "0", "--no-friction", "--duration", "1",
                 "--excitation", "thesis:5.3.1,rms=1", "--out", str(out)]) == 0
    header = _check_plain_csv(out / "run.csv", rows=1000)
    assert "e" in header
    assert pd.read_csv(out / "run.csv")["e"].abs().max() > 0      # the excitation is in the log


def test_rig_run_log(tmp_path):
    log = tmp_path / "rig" / "run.csv"
    assert main(["rig", "run", "--board", "virtual", "--plant", "nonlinear", "--duration", "0.3",
                 "--deadline-ms", "1000", "--out", str(log.parent), "--json"]) == 0
    header = _check_plain_csv(log, rows=300)
    assert {"t", "u", "board_V", "command_V", "x", "theta", "flags"} <= set(header)
    assert json.loads(meta_path(log).read_text())["run_end"]["stop_reason"] == "completed"


def test_deadzone_table(tmp_path):
    out = tmp_path / "lookup.csv"
    assert main(["calibrate", "deadzone", str(data_path("table_6_2_motor_deadzone.csv")), "--save", str(out)]) == 0
    assert _check_plain_csv(out) == ["voltage_V", "speed_rad_s", "desired_voltage_V"]
