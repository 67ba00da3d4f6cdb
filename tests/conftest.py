"""Shared fixtures. The tests import the installed ``ballbeam`` package.

The suite runs in parallel (pytest-xdist, ``-n auto --dist loadgroup`` in pyproject.toml). A session
fixture is computed once per worker: the tests that use an expensive one carry the same
``xdist_group`` mark, so that they run on one worker and it is computed once in the run. A module
fixture likewise: every test that uses one is put in its module's group here (a Ray cluster, a
twin's log, an identification), unless it has a group of its own.
"""

import os

# One BLAS thread a process: xdist already runs a worker on every core, and OpenBLAS's helper threads
# spin between the many small products of the fits and the controllers (with two a worker the
# identification tests took twice the CPU). Set before numpy is first imported here (python-control
# imports it); the tests' child processes inherit it. Results are the same either way (checked).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import control  # noqa: E402
import pytest  # noqa: E402

# The repository's control/ folder must never shadow python-control.
assert hasattr(control, "StateSpace"), f"'import control' resolved to {control.__file__}, not python-control"


@pytest.fixture(scope="session")
def spec():
    from ballbeam.models.spec import load_spec
    return load_spec()


@pytest.fixture(scope="session")
def linearisation_report(spec):
    """``validate.report(spec, with_traces=True)`` (a minute of MuJoCo sweeps) once a session, with the
    ``(done, total)`` progress calls it made: (report, calls). Tests must not change it."""
    from ballbeam.twin import validate
    calls = []
    rep = validate.report(spec, with_traces=True, progress=lambda done, n: calls.append((done, n)))
    return rep, tuple(calls)


def pytest_collection_modifyitems(config, items):
    """The tests of a module that share a module-scoped fixture run on one worker (see above)."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or item.get_closest_marker("xdist_group"):
            continue
        if any(defs and defs[-1].scope == "module" for defs in info.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
