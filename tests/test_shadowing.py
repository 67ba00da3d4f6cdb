"""A python-control shadowed by the checkout's control/ folder (or any other 'control') is one line with
the fix, from the command line and from 'import ballbeam...'; the fix it names works."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]          # the checkout, with its control/ folder


def _run(args, cwd, **env):
    e = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH")}
    e.update(env)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=e, capture_output=True, text=True, timeout=300)


def test_import_from_the_checkout_names_the_cause_and_the_fix():
    p = _run(["-c", "import ballbeam.control"], ROOT)
    assert p.returncode != 0
    last = p.stderr.strip().splitlines()[-1]
    assert "ShadowedControlError" in last and str(ROOT / "control") in last
    assert "not python-control" in last and "python -P" in last
    # importing the folder as python-control itself says the same
    p = _run(["-c", "import control"], ROOT)
    assert "not python-control" in p.stderr.strip().splitlines()[-1]


def test_cli_from_the_checkout_is_one_line_and_the_fix_works():
    p = _run(["-m", "ballbeam.tools.cli", "design", "--preset", "4.6"], ROOT)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1, p.stderr
    assert err[0].startswith("ballbeam design: error:") and "python -P" in err[0]
    assert p.stdout == ""
    ok = _run(["-P", "-m", "ballbeam.tools.cli", "design", "--preset", "4.6"], ROOT)
    assert ok.returncode == 0 and "design 4.6" in ok.stdout
    # PYTHONSAFEPATH=1 is -P's environment form: from the checkout it finds python-control, not the
    # checkout's control/ (found, not imported: the import is the 4 s the -P run above already paid)
    where = "import importlib.util; print(importlib.util.find_spec('control').origin)"
    ok = _run(["-c", where], ROOT, PYTHONSAFEPATH="1")
    assert ok.returncode == 0 and Path(ok.stdout.strip()).parent.name == "control", ok.stderr
    assert Path(ok.stdout.strip()).parent != ROOT / "control"
    shadowed = _run(["-c", where], ROOT)          # without it, the checkout's is found first
    assert Path(shadowed.stdout.strip()).parent == ROOT / "control"


def test_any_other_control_module_first_on_the_path(tmp_path):
    (tmp_path / "control.py").write_text("lqr = None\n")
    p = _run(["-c", "import ballbeam.control"], tmp_path)
    last = p.stderr.strip().splitlines()[-1]
    assert p.returncode != 0 and str(tmp_path / "control.py") in last and "not python-control" in last
    p = _run(["-c", "import ballbeam.control"], tmp_path.parent)   # elsewhere: python-control, no error
    assert p.returncode == 0, p.stderr
