"""Start-up time of the command line: ``ballbeam --help``, ``ballbeam design --help``, a ``design`` that stops
at its first check, and a whole ``design --preset 4.6``, each a fresh process; beside them the floors every
process pays (the interpreter, numpy, python-control's own import).

    python benchmarks/bench_startup.py [--repeat 7]

Each figure is the best and the median wall time of ``--repeat`` runs, interleaved (so that a drift of the
machine's load hits every command alike), from a temporary folder (the checkout's control/ folder would
shadow python-control). The target (issue 28) is 2 s on a quiet machine for ``--help`` and ``design``; the
one-minute load average is printed with the figures, since on a shared machine they are slow.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

TARGET_S = 2.0

CASES = {
    "python -c pass": ["-c", "pass"],
    "import numpy": ["-c", "import numpy"],
    "import control (python-control)": ["-c", "import control"],
    "ballbeam --help": ["-m", "ballbeam.tools.cli", "--help"],
    "ballbeam design --help": ["-m", "ballbeam.tools.cli", "design", "--help"],
    "ballbeam design (its first check)": ["-m", "ballbeam.tools.cli", "design"],
    "ballbeam design --preset 4.6": ["-m", "ballbeam.tools.cli", "design", "--preset", "4.6"],
}
#: the commands the target is for (the others are floors)
TARGETED = ("ballbeam --help", "ballbeam design --help", "ballbeam design (its first check)",
            "ballbeam design --preset 4.6")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7, help="runs of each command")
    args = ap.parse_args(argv)
    times: dict[str, list[float]] = {k: [] for k in CASES}
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH")}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as cwd:
        for _ in range(args.repeat):
            for name, cmd in CASES.items():
                t0 = time.perf_counter()
                r = subprocess.run([sys.executable, *cmd], cwd=cwd, env=env, capture_output=True, text=True)
                times[name].append(time.perf_counter() - t0)
                if r.returncode not in (0, 2):
                    print(f"{name}: exit {r.returncode}: {r.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
                    return 1
    load1 = os.getloadavg()[0]
    print(f"start-up, {args.repeat} runs each, best / median wall time (load average {load0:.1f} -> {load1:.1f} "
          f"on {os.cpu_count()} CPUs)")
    for name, ts in times.items():
        best, med = min(ts), statistics.median(ts)
        mark = ""
        if name in TARGETED:
            mark = f"  target {TARGET_S:g} s: {'met' if med <= TARGET_S else 'NOT met'}"
        print(f"  {name:36s} {best:6.2f} s / {med:6.2f} s{mark}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
