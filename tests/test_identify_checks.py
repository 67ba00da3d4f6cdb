"""No silent wrong answer (control/identify/checks.py): what identify did with a real lab's log, and what it does now.

The log is the shape of the public PID trial the issue tried (YasiruFernando95/ball-and-beam-sim-to-real: a
ball under a PID loop on the beam angle, 1500 samples at 50 Hz, 1 mm noise, quantised, no voltage), forced into
the whole-plant methods the way a user without a voltage column would: the beam angle as both u and theta
(tests/_idsim.simulate_ball: a 25 mm ball of gain 5.5 m/s^2/rad; 12 s, 600 samples, to keep it quick). Before
these checks the grey box returned a rolling factor of 53 and a fit of -152 % with no warning, the structured
and black box raised numpy's "SVD did not converge", and the coherence of two independent noises of 1000
samples was 1.000.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _idsim import simulate_ball  # noqa: E402

from ballbeam.control.identify import IdentificationError, coherence, identify  # noqa: E402
from ballbeam.control.identify.checks import entry_warnings, log_warnings  # noqa: E402
from ballbeam.control.identify.data import coherence_segment  # noqa: E402
from ballbeam.models.runlog import write_log  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def forced():
    d = simulate_ball(5.5, 12.0, c=1.0, dt_log=0.02, seed=2)
    return d["t"], d["alpha"], d["x"], d["alpha"]


def test_grey_box_on_a_forced_lab_log_is_flagged(forced):
    t, u, x, th = forced
    r = identify(t, u, x, th, method="grey")
    w = " ".join(r.warnings)
    assert "rolling factor" in w and "outside the physical range" in w, r.warnings
    assert "under 50 %" in w, r.warnings
    assert "too slow for the beam's dynamics" in w, r.warnings


@pytest.fixture(scope="module")
def forced_log(forced, tmp_path_factory):
    """The forced log as a CSV, as a user without a voltage column would write it."""
    t, u, x, th = forced
    log = tmp_path_factory.mktemp("forced") / "forced.csv"
    write_log(log, {"t": t, "u": u, "x": x, "theta": th}, {"source": "forced"})
    return log


@pytest.mark.parametrize("method", ["structured", "black"])
def test_structured_and_black_box_on_it_give_no_traceback(forced_log, method, capsys):
    """identify through the CLI: a numerical failure is one line and exit 2 (never exit 1, the CLI's last resort
    for an exception it did not expect), else a result whose warnings say that the model does not reproduce the
    log, each also on stderr."""
    rc = main(["identify", str(forced_log), "--method", method, "--json"])
    cap = capsys.readouterr()
    assert rc in (0, 2), cap.err
    if rc == 2:
        assert cap.err.count("\n") == 1 and cap.err.startswith("ballbeam identify: error: "), cap.err
        return
    out = json.loads(cap.out)
    w = out["warnings"]
    assert w and any("diverges" in m or "under 50 %" in m for m in w), w
    assert all(f"warning: {m}" in cap.err for m in w)
    assert out["method"] == method and out["n_samples"] == 600 and out["duration_s"] == pytest.approx(11.98, abs=1e-6)


def test_the_cli_on_it_exits_with_warnings(forced_log, capsys):
    """The grey box's warnings (test_grey_box_on_a_forced_lab_log_is_flagged) in the CLI's JSON and on stderr, and
    its human-readable output says not to trust the result (the other methods: the test above)."""
    assert main(["identify", str(forced_log), "--method", "grey", "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert any("rolling factor" in m for m in out["warnings"]), out["warnings"]
    assert all(f"warning: {m}" in cap.err for m in out["warnings"])
    assert out["n_samples"] == 600 and out["duration_s"] == pytest.approx(11.98, abs=1e-6)
    assert main(["identify", str(forced_log)]) == 0
    cap = capsys.readouterr()
    assert "600 samples at 50 Hz, 11.980 s of log" in cap.out and "do not trust" in cap.out


def test_a_numerical_failure_inside_a_method_is_one_line(forced, monkeypatch):
    from ballbeam.control.identify import methods

    def broken(*a, **k):
        raise np.linalg.LinAlgError("SVD did not converge")
    monkeypatch.setattr(methods, "_structured", broken)
    t, u, x, th = forced
    with pytest.raises(IdentificationError, match="numerical failure"):
        identify(t, u, x, th, method="structured")


def test_coherence_needs_enough_welch_averages():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(1000), rng.standard_normal(1000)
    f, c = coherence(a, b, 0.02)
    # one 1024-sample segment made this 1.000 whatever the signals; now 12 averages of 256 samples
    assert coherence_segment(1000) == 256 and c.mean() < 0.3
    assert coherence(a[:100], b[:100], 0.02) == (None, None)
    assert coherence_segment(8192) == 1024
    _, c_self = coherence(a, 2 * a, 0.02)
    np.testing.assert_allclose(c_self, 1.0, rtol=1e-9)


def test_an_imported_log_takes_no_chain(tmp_path, capsys):
    d = simulate_ball(5.5, 12.0, dt_log=0.02, seed=3)
    log = tmp_path / "imp.csv"
    n = len(d["t"])
    write_log(log, {"t": d["t"], "u": d["alpha"], "x": d["x"], "theta": d["alpha"]},
              {"source": "imported", "chain": None, "chain_applies": False})
    assert n >= 500
    assert main(["identify", str(log), "--chain", "spec"]) == 2
    assert "imported from another rig" in capsys.readouterr().err


def test_the_range_and_rate_checks_themselves():
    spec = load_spec()
    from ballbeam.control.linear import PHYSICAL, matrices
    A, B, _, _ = matrices(spec, PHYSICAL)
    assert entry_warnings(A, B, spec) == []
    A2 = A.copy()
    A2[1, 2] = spec.environment.gravity_m_s2 / 22.0
    assert any("rolling factor 22" in w for w in entry_warnings(A2, B, spec))
    assert log_warnings(1e-3, 20000, spec, "grey") == []
    assert log_warnings(0.1, 600, spec, "grey") and log_warnings(0.1, 600, spec, "ball") == []
