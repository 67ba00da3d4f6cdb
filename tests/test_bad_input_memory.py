"""The memory estimates the budgets use (models/budget.py) against what a run really holds.

For simulate and the virtual rig, tracemalloc's peak over a run of 1 s and of 3 s at 1 kHz: the
slope is a sample's cost. For the gym's vector env, whose MuJoCo data tracemalloc does not see,
the resident set's growth between two batch sizes, in a fresh process. Each estimate must be at
least what is measured (the budget never lets through a run that does not fit) and at most 1.5x
it (the budget does not refuse runs that would fit).
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tracemalloc

import pytest

from ballbeam.models import budget
from ballbeam.tools.cli import main


def _peak(argv) -> int:
    gc.collect()
    tracemalloc.start()
    try:
        assert main(argv) == 0
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _per_sample(make, capsys) -> float:
    main(make(0.5))                      # imports and caches first
    a, b = _peak(make(1.0)), _peak(make(3.0))
    capsys.readouterr()
    return (b - a) / 2000.0


def test_simulate_bytes_per_sample(capsys):
    m = _per_sample(lambda d: ["simulate", "--duration", str(d), "--json"], capsys)
    assert m <= budget.SIMULATE_BYTES_PER_SAMPLE <= 1.5 * m, m


def test_virtual_rig_bytes_per_sample(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    m = _per_sample(lambda d: ["rig", "run", "--board", "virtual", "--duration", str(d), "--no-log", "--json",
                               "--deadline-ms", "1000"], capsys)
    assert m <= budget.RIG_BYTES_PER_SAMPLE <= 1.5 * m, m


_GYM = """
import gc, json, sys
from ballbeam.gym.vector import BallBeamVectorEnv
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096
e = BallBeamVectorEnv(4, duration_s=2.0); e.reset(seed=0); del e; gc.collect()
a = BallBeamVectorEnv(16, duration_s=2.0); a.reset(seed=0); r1 = rss()
b = BallBeamVectorEnv(144, duration_s=2.0); b.reset(seed=0); r2 = rss()
print(json.dumps({"per_env": (r2 - r1) / 144, "ticks": a.max_steps * a.ticks_per_step + 1}))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads the resident set from /proc (Linux)")
def test_gym_bytes_per_env(tmp_path):
    pytest.importorskip("gymnasium")
    # cwd: not the repository root, whose control/ folder would shadow python-control on the child's path
    r = subprocess.run([sys.executable, "-c", _GYM], capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MUJOCO_GL": "egl"}, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads(r.stdout.strip().splitlines()[-1])
    est = budget.GYM_BYTES_PER_ENV + m["ticks"] * budget.GYM_BYTES_PER_ENV_SAMPLE
    assert m["per_env"] <= est <= 1.5 * m["per_env"], (m, est)


def test_a_run_the_budget_allows_fits_and_one_it_refuses_would_not():
    """An hour at 1 kHz is allowed for simulate and the rig (3.2 and 3.6 GB by the estimates), and
    the largest allowed sample count times the measured cost stays within the 4.8 GB budget."""
    from ballbeam.tools import _validate as V
    assert V.samples_budget(3600.0, 1e-3) == 3_600_000
    assert V.samples_budget(3600.0, 1e-3, bytes_per_sample=V.RIG_BYTES_PER_SAMPLE) == 3_600_000
    with pytest.raises(Exception, match="GB"):
        V.samples_budget(3600.0, 1e-4)
    assert V.MAX_SAMPLES * budget.SIMULATE_BYTES_PER_SAMPLE <= budget.MAX_BYTES
