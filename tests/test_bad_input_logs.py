"""Logs read in bounded memory: the streamed reader against a plain line-by-line parse, its two
parsers (pandas' C reader and numpy.loadtxt) bit for bit, the memory it needs beyond its arrays,
and the time axis it checks before anything is sized from it."""

from __future__ import annotations

import csv
import tracemalloc

import numpy as np
import pytest

import ballbeam.models.runlog as rl
from ballbeam.models.runlog import LogError, check_time_axis, read_log


def _write(path, n, ncol=8, seed=0, trailer=""):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, ncol)) * 10.0 ** rng.integers(-5, 5, size=(n, ncol))
    a[:, 0] = np.arange(n) * 1e-3
    names = ["t", "u", "x", "theta"] + [f"c{k}" for k in range(ncol - 4)]
    with open(path, "w") as fh:
        fh.write(",".join(names) + "\n")
        fh.writelines(",".join(repr(float(v)) for v in row) + "\n" for row in a)
        fh.write(trailer)
    return names, a


def _plain(path):
    """An independent parse: csv.reader and float(), the whole file in memory."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(c) for c in r] for r in rows[1:] if r], dtype=float)


@pytest.mark.parametrize("block", [1 << 12, 1 << 23])
def test_streamed_blocks_read_what_a_plain_parse_reads(tmp_path, monkeypatch, block):
    """Small blocks (many boundaries, lines cut between blocks) and the default one give the same
    arrays as a plain parse, bit for bit."""
    monkeypatch.setattr(rl, "_BLOCK_BYTES", block)
    p = tmp_path / "r.csv"
    names, a = _write(p, 3000)
    _, d = read_log(p)
    hdr, b = _plain(p)
    assert list(d) == hdr == names
    got = np.stack([d[k] for k in names], axis=1)
    assert np.array_equal(got.view(np.int64), b.view(np.int64)) and np.array_equal(got, a)


def test_pandas_and_numpy_parse_the_same_bits(tmp_path, monkeypatch):
    pytest.importorskip("pandas")
    p = tmp_path / "r.csv"
    names, a = _write(p, 20000, seed=3)
    monkeypatch.setattr(rl, "_PANDAS_FROM_BYTES", 0)         # pandas for every block
    _, d_pd = read_log(p)
    monkeypatch.setattr(rl, "_pandas", lambda: None)          # numpy only
    _, d_np = read_log(p)
    for k in names:
        assert np.array_equal(d_pd[k].view(np.int64), d_np[k].view(np.int64))


def test_nan_and_inf_cells_and_the_cut_last_line(tmp_path, monkeypatch):
    monkeypatch.setattr(rl, "_PANDAS_FROM_BYTES", 0)
    p = tmp_path / "r.csv"
    p.write_text("t,u,x,theta\n0.0,nan,inf,-inf\n0.001,1.5,2.5,3.5\n0.002,1")    # killed mid-write
    _, d = read_log(p)
    assert d["t"].tolist() == [0.0, 0.001] and np.isnan(d["u"][0]) and d["x"][0] == np.inf


def test_blank_lines_and_text_flags_take_the_careful_path(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("t,u,x,theta,flags\n0,0,0,0,1\n\n0.001,0,0,0,ok\n0.002,0,0,0,3\n")
    _, d = read_log(p)
    assert d["t"].tolist() == [0, 0.001, 0.002] and d["flags"].tolist() == [1.0, "ok", 3.0]


@pytest.mark.parametrize("body,words", [
    ("0,0,0,0\n0.001,0,0\n", "line 3: 3 cells"),
    ("0,0,0,0\n0.001,0,zero,0\n", "line 3: column 'x' is not a number"),
])
def test_a_bad_row_is_named_by_its_line(tmp_path, monkeypatch, body, words):
    monkeypatch.setattr(rl, "_BLOCK_BYTES", 8)
    p = tmp_path / "r.csv"
    p.write_text("t,u,x,theta\n" + body)
    with pytest.raises(LogError, match=words):
        read_log(p)


def test_memory_beyond_the_arrays_is_under_100_bytes_a_row(tmp_path, monkeypatch):
    """tracemalloc's peak over reads of 10000 and 60000 rows of 13 columns (a rig log's count), less
    the arrays returned: the slope between the two, the memory a row costs beyond its 104 B of
    arrays, is within the issue's ~100 B (before: about 2 kB; measured now: under 10 B); what does not
    grow with the rows is one block of text and its parse (256 KiB blocks here, 10 and more a file, 8 MiB
    by default; measured: 1.2 MB, under 5 blocks)."""
    block = 1 << 18
    monkeypatch.setattr(rl, "_BLOCK_BYTES", block)
    beyond = []
    for n in (10_000, 60_000):
        p = tmp_path / f"r{n}.csv"
        _write(p, n, ncol=13)
        tracemalloc.start()
        try:
            _, d = read_log(p)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert d["t"].size == n
        beyond.append(peak - 13 * n * 8)
        del d
    per_row = (beyond[1] - beyond[0]) / 50_000
    assert per_row < 100, per_row
    assert beyond[0] < 16 * block, beyond      # the constant part: a block and its parse


@pytest.mark.parametrize("t,meta,words", [
    ([0.0, 1e9], {}, r"a step of 1e\+09 s"),
    ([0.0, 1e-12, 2e-12], {}, "a step of 1e-12 s"),
    ([0.0, 0.001, 0.001], {}, "repeats"),
    ([0.0, 0.002, 0.001], {}, "goes back"),
    ([0.0, np.nan], {}, "not finite"),
    (np.arange(3) * 1e-3, {"dt_s": 1e-9}, "dt_s"),
    (np.arange(3) * 1e-3, {"dt_s": 0.002}, "apart"),
    (np.arange(3700) * 1.0, {}, "spans"),
])
def test_the_time_axis_is_checked(t, meta, words):
    with pytest.raises(LogError, match=words):
        check_time_axis("r.csv", np.asarray(t, dtype=float), meta)


def test_the_time_axis_accepts_every_rate_the_project_runs_at():
    for dt in (1e-5, 1e-3, 0.25, 1.0):
        check_time_axis("r.csv", np.arange(1000) * dt if dt < 1 else np.arange(3601) * dt, {"dt_s": dt})


def test_non_finite_counts_and_finds_the_first():
    """models.runlog.non_finite, the one check of a column that the log reader, import-log and identify use."""
    from ballbeam.models.runlog import non_finite
    assert non_finite([1.0, 2.0, 3.0]) is None
    assert non_finite([]) is None
    assert non_finite([0.0, float("nan"), 1.0, float("-inf"), float("inf")]) == (3, 1)
    assert non_finite(np.array([float("inf")])) == (1, 0)
