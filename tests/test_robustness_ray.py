"""The Ray engine on a real local Ray instance (2 CPUs): the same rows as the local engine, a
worker killed mid-task retried with no simulation lost or counted twice, a bad --address."""

import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed")

from ballbeam.tools.cli import main  # noqa: E402
from ballbeam.twin.robustness.engines import KILL_MARKER_ENV  # noqa: E402
from ballbeam.twin.robustness.study import COLUMNS, StudyOptions, run_study  # noqa: E402

# 3 simulations of 1 s per controller and family: chunks of 2 leave a last chunk of one, a chunk of 3 is
# the whole set (the rows' equality and the retry do not need longer runs: a row is a function of its draws)
OPTS = dict(controllers=("4.6", "pid"), families=("noise", "all"), nsim=3, duration_s=1.0, seed=11)


def _key(rows):
    return [tuple(r[c] for c in COLUMNS if c != "wall_time_s") for r in rows]


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_rows(spec):
    return run_study(spec, StudyOptions(engine="local", workers=2, **OPTS)).rows


def test_ray_rows_equal_the_local_rows(spec, cluster, local_rows):
    # chunks of 2 on Ray (2 per controller and family, the last of one) against one batch of 3 locally
    res = run_study(spec, StudyOptions(engine="ray", workers=2, chunk_size=2, **OPTS))
    assert res.ntasks == 2 * 2 * 2
    assert _key(res.rows) == _key(local_rows)


def test_a_killed_worker_is_retried_and_no_simulation_is_lost_or_doubled(spec, cluster, local_rows, tmp_path,
                                                                        monkeypatch):
    marker = tmp_path / "killed"
    monkeypatch.setenv(KILL_MARKER_ENV, str(marker))
    res = run_study(spec, StudyOptions(engine="ray", workers=2, chunk_size=3, **OPTS))
    assert marker.exists()                 # one task did kill its worker
    keys = [(r["controller"], r["family"], r["sim"]) for r in res.rows]
    assert len(keys) == len(set(keys)) == 2 * 2 * 3
    assert _key(res.rows) == _key(local_rows)


def test_a_bad_address_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["robustness", "--controllers", "4.6", "--families", "noise", "--nsim", "2", "--duration", "1",
               "--engine", "ray", "--address", "127.0.0.1:1", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "127.0.0.1:1" in err, err
    assert not out.exists()


def test_montecarlo_on_ray_is_the_parameters_family(spec, cluster, capsys):
    import json

    from ballbeam.twin.robustness.study import as_monte_carlo

    rc = main(["montecarlo", "--controller", "4.6", "--nsim", "3", "--duration", "1.5", "--seed", "5",
               "--engine", "ray", "--workers", "2", "--json", "--no-progress"])
    got = json.loads(capsys.readouterr().out)
    loc = run_study(spec, StudyOptions(controllers=("4.6",), families=("parameters",), nsim=3, duration_s=1.5, seed=5,
                                       engine="local", workers=1))
    want = as_monte_carlo(loc, 1.5).summary()
    assert rc == 0 and got["nsim"] == 3
    for k in ("rms_voltage_V", "tilt_range_deg", "steady_state_error_m"):
        assert got[k]["median"] == want[k]["median"] and got[k]["max"] == want[k]["max"], k
