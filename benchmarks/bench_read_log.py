"""Benchmark: reading back a one-hour 1 kHz rig log (3.6 million rows) with ``read_log``.

A 20 s virtual-rig run (``ballbeam rig run --board virtual``, its 16 logged columns) is tiled to an
hour with the time column continued, written to a temporary folder (about 800 MB), and read back
in a fresh process. Prints the wall and CPU time of the read, the peak resident set, the arrays'
size and the memory a row costs beyond them (issue 26: under ~100 B a row, well under a gigabyte
in all, a few seconds).

    python benchmarks/bench_read_log.py [--hours 1.0] [--keep DIR] [--numpy]

``--numpy`` reads with numpy.loadtxt only (as where pandas is not installed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_READ = r"""
import json, resource, sys, time
import ballbeam.models.runlog as rl
if sys.argv[2] == "numpy":
    rl._pandas = lambda: None
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0, c0 = time.perf_counter(), time.process_time()
meta, d = rl.read_log(sys.argv[1])
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
r1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
n = d["t"].size
arrays = sum(v.nbytes for v in d.values())
print(json.dumps({"rows": n, "columns": len(d), "wall_s": wall, "cpu_s": cpu, "peak_rss_MiB": r1 / 1024,
                  "arrays_MiB": arrays / 2**20, "beyond_arrays_B_per_row": ((r1 - r0) * 1024 - arrays) / n}))
"""


def make_log(folder: Path, hours: float) -> Path:
    short = folder / "short" / "run.csv"
    # run from the folder: in the repository root its control/ would shadow python-control
    subprocess.run([sys.executable, "-m", "ballbeam.tools.cli", "rig", "run", "--board", "virtual", "--duration", "20",
                    "--out", str(short.parent), "--deadline-ms", "1000", "--json"], check=True, capture_output=True, cwd=folder,
                   env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    lines = short.read_text().splitlines()
    header, body = lines[0], [ln.split(",", 1)[1] for ln in lines[1:]]
    n_rows = int(round(hours * 3600 * 1000))
    out = folder / "hour.csv"
    with open(out, "w") as fh:
        fh.write(header + "\n")
        k = 0
        while k < n_rows:
            m = min(len(body), n_rows - k)
            fh.write("".join(f"{(k + i) * 0.001!r},{body[i]}\n" for i in range(m)))
            k += m
    (folder / "hour.meta.json").write_text((short.parent / "run.meta.json").read_text())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--keep", metavar="DIR", help="make (or reuse) the log in DIR instead of a temporary folder")
    ap.add_argument("--numpy", action="store_true", help="numpy.loadtxt only")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(a.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        log = folder / "hour.csv"
        if not log.exists():
            log = make_log(folder, a.hours)
        r = subprocess.run([sys.executable, "-c", _READ, str(log), "numpy" if a.numpy else "auto"],
                           check=True, capture_output=True, text=True, cwd=folder)   # not the repo: control/ shadows python-control
        res = json.loads(r.stdout)
        res["file_MB"] = log.stat().st_size / 1e6
        print(json.dumps(res))
        print(f"read_log of {res['rows']} rows x {res['columns']} columns ({res['file_MB']:.0f} MB): "
              f"{res['wall_s']:.1f} s wall, {res['cpu_s']:.1f} s CPU; peak RSS {res['peak_rss_MiB']:.0f} MiB, "
              f"arrays {res['arrays_MiB']:.0f} MiB, {res['beyond_arrays_B_per_row']:.0f} B a row beyond them")
    return 0


if __name__ == "__main__":
    sys.exit(main())
