"""validate-linearisation: the MuJoCo model linearises to the physically signed 4-state model.

Reference numbers: "thesis eq. 3.18 / rig-facts 'Models'" (the analytic A, B via control.linear),
"issue 3" (the 2 % and 5 % criteria).
"""

import json

import numpy as np
import pytest

from ballbeam.control.linear import PHYSICAL, THESIS_CH4, matrices
from ballbeam.twin import validate


# the report (a minute of sweeps) is computed once a session (conftest.linearisation_report) and shared with
# test_progress and the CLI test below
pytestmark = pytest.mark.xdist_group("linearisation_report")


@pytest.fixture(scope="module")
def rep(linearisation_report):
    return linearisation_report[0]


# issue 3 asked for 2 %; measured: 0.027 % on A (2.73e-4, A[3,0]), 0.0045 % on B, 0.022 % on the
# poles (this machine, mujoco 4.x). The tolerance is about 4x the measured value.
TOL = 1e-3


def test_nonzero_entries_agree_with_the_physical_model(rep, spec):
    A, B, _, _ = matrices(spec, PHYSICAL)          # thesis eq. 3.18 with the physical sign (rig-facts)
    Am, Bm = np.array(rep["A_mujoco"]), np.array(rep["B_mujoco"])
    nz = A != 0
    np.testing.assert_allclose(Am[nz], A[nz], rtol=TOL)
    np.testing.assert_allclose(Bm[B != 0], B[B != 0], rtol=TOL)
    assert rep["max_relative_error"] < TOL


def test_the_thesis_sign_is_the_odd_one(rep, spec):
    At, _, _, _ = matrices(spec, THESIS_CH4)
    assert rep["A_mujoco"][3][0] > 0 > At[3, 0]
    assert rep["relative_error_thesis"]["A"][3][0] == pytest.approx(2.0, abs=0.02)   # |(+a) - (-a)| / a
    assert rep["max_relative_error_thesis"] > 1.0 > 50 * rep["max_relative_error"]


def test_poles_match(rep, spec):
    A, _, _, _ = matrices(spec, PHYSICAL)
    lin = np.sort_complex(np.linalg.eigvals(A))
    mj = np.sort_complex(np.array([complex(*p) for p in rep["poles_mujoco"]]))
    np.testing.assert_allclose(mj, lin, rtol=TOL)


def test_report_shape_and_sweep(rep):
    for key in ("A_mujoco", "B_mujoco", "A_linear", "B_linear", "relative_error", "amplitudes"):
        assert key in rep
    assert np.array(rep["A_mujoco"]).shape == (4, 4) and np.array(rep["B_mujoco"]).shape == (4, 1)
    amps = [r["amplitude_deg"] for r in rep["amplitudes"]]
    assert amps == [5.0, 10.0, 20.0, 30.0, 40.0]
    ol = [r["open_loop_error"] for r in rep["amplitudes"]]
    assert ol == sorted(ol)                     # the error grows with the amplitude
    # closed form: on a held beam the only nonlinearity is sin(A) against A; the error of x is about
    # 1 - sin(A)/A: 0.13 % at 5 deg, 4.5 % at 30 deg, 8.1 % at 40 deg
    for r in rep["amplitudes"]:
        a = np.radians(r["amplitude_deg"])
        assert r["open_loop_error"] == pytest.approx(1 - np.sin(a) / a, abs=0.005)
    assert rep["open_loop_passes_5pct_at_deg"] == 40.0
    assert rep["wall_time_s"] > 0                # reported; its speed is a benchmark figure, not a test


def test_plot_and_json(rep, tmp_path):
    out = tmp_path / "v.png"
    validate.plot(rep, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    clean = {k: v for k, v in rep.items() if k != "_traces"}
    json.loads(json.dumps(clean))


def test_cli(capsys, tmp_path, monkeypatch, spec, linearisation_report):
    """The command prints the report of validate.report for the spec, the preset and the physics step it was
    given, and plots it. validate.report is deterministic: a call with the arguments of the session's report
    (the bundled spec, preset 5.3.1, the default physics step, traces) is answered with a copy of it; any
    other is computed, and the arguments are checked."""
    import copy

    from ballbeam.tools.cli import main
    rep, calls = linearisation_report
    real, seen = validate.report, []

    def report(spec_, *, preset_name="5.3.1", with_traces=False, physics_dt_s=None, progress=None):
        seen.append((spec_, preset_name, with_traces, physics_dt_s))
        if (spec_, preset_name, physics_dt_s) != (spec, "5.3.1", None) or not with_traces:
            return real(spec_, preset_name=preset_name, with_traces=with_traces, physics_dt_s=physics_dt_s,
                        progress=progress)
        for c in calls:
            progress(*c)
        return copy.deepcopy(rep)

    monkeypatch.setattr(validate, "report", report)
    png = tmp_path / "p.png"
    assert main(["validate-linearisation", "--json", "--save", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert seen == [(spec, "5.3.1", True, None)]
    assert out["max_relative_error"] < TOL and "_traces" not in out
    assert out == json.loads(json.dumps({k: v for k, v in rep.items() if k != "_traces"}))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["validate-linearisation", "--preset", "4.6"]) == 2     # not a state-feedback preset
    assert len(seen) == 1


def test_as_run_within_two_percent_at_the_default_physics_step(spec):
    # issue 14, item 7: the twin's discrete map over one control period, as a continuous-time model
    from ballbeam.twin.validate import linearise, linearise_as_run, significant_errors

    lin = linearise(spec)
    run = linearise_as_run(spec)
    assert run.physics_dt_s == spec.sampling.physics_dt_s
    errs = np.concatenate([significant_errors(run.A, lin.A).ravel(), significant_errors(run.B, lin.B).ravel()])
    assert np.count_nonzero(np.isfinite(errs)) >= 6      # A[0,1] A[1,2] A[2,3] A[3,0] A[3,3] B[3] at least
    assert np.nanmax(errs) < 0.02                          # measured 1.35 % at 0.25 ms
    # closed form of the cause: implicitfast's implicit damping maps the motor pole -l to
    # ln(1 / (1 + h l)) / h; at 1 ms that is -99.9 for l = 105.1, 4.9 % off
    lam = -np.max(np.abs(lin.poles.real))
    for h in (spec.sampling.physics_dt_s, 1e-3):
        r = linearise_as_run(spec, physics_dt_s=h)
        fast = r.poles.real.min()
        assert fast == pytest.approx(np.log(1.0 / (1.0 - h * lam)) / h, rel=2e-3), h
    e1 = significant_errors(linearise_as_run(spec, physics_dt_s=1e-3).A, lin.A)
    assert np.nanmax(e1) > 0.04                            # the check can fail: 1 ms is 4.9 % off
