"""Identification (ballbeam.control.identify) on test data of the nonlinear equations.

The data come from tests/_idsim.py (test data only): the physical model's nonlinear
equations under the Sec. 5.3.1 feedback at 1 kHz, with rig-facts' assumed noise levels
(1 mm on x, the encoder's 2 pi/400000 quantisation, 0.1 V on the input). Reference numbers
are the generating plant's own entries (closed form, ``Plant.entries``).
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _idsim import Plant, simulate  # noqa: E402

from ballbeam.control.excitation import bandlimited_noise
from ballbeam.control.identify import (IdentificationError, coherence, fit_ceiling_percent, fit_percent, identify,
                                       moesp, overlay_text, prepare_data, simulate_closed_loop, validate)
from ballbeam.control.linear import PHYSICAL, matrices
from ballbeam.control.presets import preset
from ballbeam.models.runlog import write_log
from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main

ENTRIES = {"A12": "A[1,2]", "A30": "A[3,0]", "A33": "A[3,3]", "B3": "B[3]"}
DT = 1e-3


def _excitation(seed, duration=20.0):
    # Sec. 5.3.1: band-limited white noise through an 8th-order 12 Hz Butterworth
    return bandlimited_noise(duration, DT, cutoff_Hz=12.0, order=8, rms_V=1.0, seed=seed)


def _errors(res, plant):
    true = plant.entries
    return {k: res.entry(v) / true[k] - 1.0 for k, v in ENTRIES.items()}


@pytest.fixture(scope="module")
def nominal():
    spec = load_spec()
    plant = Plant.from_spec(spec)
    K = preset(spec, "5.3.1").K_standard.ravel()
    # 10 s to fit (every error below measured within 0.2 %, as over 20 s), 20 s to validate on
    fit_run = simulate(plant, _excitation(1, 10.0), DT, K=K, seed=11)
    val_run = simulate(plant, _excitation(2), DT, K=K, seed=12)
    return spec, plant, K, fit_run, val_run


def _id(run, method, K, spec, **kw):
    return identify(run["t"], run["u"], run["x"], run["theta"], run["e"], method=method, feedback=K, spec=spec, **kw)


@pytest.fixture(scope="module")
def nominal_id(nominal):
    """``nominal_id(method)``: the identification of the nominal fit run by that method, computed once for the
    module's tests (which must not change it)."""
    spec, _, K, run, _ = nominal
    done = {}

    def get(method):
        if method not in done:
            done[method] = _id(run, method, K, spec)
        return done[method]
    return get


def test_grey_box_recovers_closed_loop_plant(nominal, nominal_id):
    spec, plant, K, run, val = nominal
    res = nominal_id("grey")
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.02 and abs(err["A33"]) < 0.02 and abs(err["B3"]) < 0.02, err
    assert abs(err["A30"]) < 0.10, err
    fit, kind, _ = validate(res.A, res.B, val["t"], val["u"], val["x"], val["theta"], val["e"], feedback=K)
    assert kind == "closed-loop simulation"
    assert fit["x"] > 90 and fit["theta"] > 90, fit
    # the standard errors are honest: every entry within 4 of them of the truth
    for k, v in ENTRIES.items():
        assert abs(res.entry(v) - plant.entries[k]) < 4 * res.stderr[v] + 1e-3 * abs(plant.entries[k]), (k, res.stderr)
    assert set(res.parameters) == {"rolling_factor", "J_bm_kg_m2", "damping_N_m_s_per_rad", "K_over_R_N_m_per_V",
                                   "coupling_length_m"}
    # this plant's ball sits on the hinge axis: no coupling length
    c, se = res.parameters["coupling_length_m"], res.stderr["coupling_length_m"]
    assert abs(c) < 4 * se + 5e-4, (c, se)


@pytest.mark.parametrize("method", ["structured", "black"])
def test_structured_and_black_box_on_the_same_data(nominal, nominal_id, method):
    spec, plant, K, run, val = nominal
    res = nominal_id(method)
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.03 and abs(err["A33"]) < 0.03 and abs(err["B3"]) < 0.03, err
    assert abs(err["A30"]) < 0.15, err
    # kinematic rows in the physical basis
    np.testing.assert_allclose(res.A[0], [0, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(res.A[2], [0, 0, 0, 1], atol=1e-12)
    fit, _, _ = validate(res.A, res.B, val["t"], val["u"], val["x"], val["theta"], val["e"], feedback=K)
    assert fit["x"] > 88 and fit["theta"] > 88, fit
    if method == "black":
        assert "subspace" in res.details


def test_grey_box_identifies_a_perturbed_rig():
    """J_bm +20 %, b -30 %, contact depth 5 -> 6 mm (rf 2.6 -> 2.11): the estimate follows the rig."""
    nominal_spec = load_spec()
    m = nominal_spec.motor
    rig = nominal_spec.with_values({
        "beam.inertia_kg_m2": nominal_spec.inertia_total_kg_m2 * 1.2 - m.inertia_kg_m2,
        "motor.damping_N_m_s_per_rad": m.damping_N_m_s_per_rad * 0.7,
        "ball.contact_depth_m": 0.006,
    })
    plant = Plant.from_spec(rig)
    K = preset(nominal_spec, "5.3.1").K_standard.ravel()
    # 10 s: the errors below measured within 0.4 % (0.1 % over 20 s)
    run = simulate(plant, _excitation(3, 10.0), DT, K=K, seed=13)
    res = _id(run, "grey", K, nominal_spec)
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.02 and abs(err["A33"]) < 0.02 and abs(err["B3"]) < 0.02, err
    assert abs(err["A30"]) < 0.10, err
    nominal_entries = Plant.from_spec(nominal_spec).entries
    for k in ("A12", "A33", "B3"):  # the nominal values are far outside the tolerance
        assert abs(nominal_entries[k] / plant.entries[k] - 1) > 0.1
    # with K/R held at the datasheet value, J_bm comes from B[3]: tight physical parameters
    kr = m.torque_constant_N_m_per_A / m.resistance_ohm
    res2 = _id(run, "grey", K, nominal_spec, fixed={"K_over_R_N_m_per_V": kr})
    p = res2.parameters
    assert p["J_bm_kg_m2"] == pytest.approx(rig.inertia_total_kg_m2, rel=0.02)
    assert p["damping_N_m_s_per_rad"] == pytest.approx(rig.motor.damping_N_m_s_per_rad, rel=0.03)
    assert p["rolling_factor"] == pytest.approx(rig.rolling_factor, rel=0.02)
    assert abs(p["J_bm_kg_m2"] / nominal_spec.inertia_total_kg_m2 - 1) > 0.15
    assert abs(p["rolling_factor"] / nominal_spec.rolling_factor - 1) > 0.15


def test_grey_box_with_unmeasured_input_noise(nominal):
    """The logged u is the controller's command; the 0.1 V input noise is process noise. 20 s: over 10 s the
    unmeasured noise's torque moves A[3,0] by 20 % (0.8 % over 20 s)."""
    spec, plant, K, _, _ = nominal
    run = simulate(plant, _excitation(1), DT, K=K, seed=11, u_logged="command")
    res = _id(run, "grey", K, spec)
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.02 and abs(err["A33"]) < 0.02 and abs(err["B3"]) < 0.02, err
    assert abs(err["A30"]) < 0.10, err
    # output error (no disturbance model) is visibly worse on A[3,3] here? at least still bounded
    res_oe = _id(run, "grey", K, spec, noise="oe")
    assert abs(_errors(res_oe, plant)["A12"]) < 0.02


def test_reduced_order_observer_loop(nominal):
    """Sec. 5.5.1 loop (reduced-order observer), the project's runtime controller in the loop."""
    from ballbeam.control.runtime import make_controller
    spec, plant, _, _, _ = nominal
    d = preset(spec, "5.5.1")
    ctrl = make_controller(d, DT, 24.0)
    e = bandlimited_noise(10.0, DT, cutoff_Hz=50.0, order=8, rms_V=1.0, seed=5)  # Sec. 5.5.1: 50 Hz; 10 s
    run = simulate(plant, e, DT, controller=ctrl, seed=15)
    res = identify(run["t"], run["u"], run["x"], run["theta"], run["e"], method="grey", spec=spec,
                   controller=make_controller(d, DT, 24.0))
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.02 and abs(err["A33"]) < 0.02 and abs(err["B3"]) < 0.02, err
    assert abs(err["A30"]) < 0.10, err
    assert res.fit_kind == "closed-loop simulation with the controller"
    # the fit is bounded by the 1 mm noise on a small ball motion: compare with the true model's
    A, B, _, _ = matrices(spec, PHYSICAL)
    ref, _, _ = validate(A, B, run["t"], run["u"], run["x"], run["theta"], run["e"],
                         controller=make_controller(d, DT, 24.0))
    assert res.fit_percent["x"] > ref["x"] - 2 and res.fit_percent["theta"] > ref["theta"] - 2, (res.fit_percent, ref)
    assert res.fit_percent["theta"] > 80, res.fit_percent       # measured 86 % (10 s; 88 % over 20 s)


def test_open_loop_twin_run():
    """Open loop (twin only, Sec. 5.2): 100 Hz order-36 Butterworth noise, 3 s, unstable plant."""
    spec = load_spec()
    plant = Plant.from_spec(spec)
    e = bandlimited_noise(3.0, DT, cutoff_Hz=100.0, order=36, rms_V=2.0, seed=7)
    run = simulate(plant, e, DT, seed=17)
    res = identify(run["t"], run["u"], run["x"], run["theta"], method="grey", spec=spec)
    err = _errors(res, plant)
    assert abs(err["A12"]) < 0.02 and abs(err["A33"]) < 0.02 and abs(err["B3"]) < 0.02, err
    assert res.fit_kind == "decoupled simulation"


# ---- closed forms and conventions --------------------------------------------------------
def test_fit_percent_closed_forms():
    y = np.sin(np.linspace(0, 10, 500)) + 0.3
    assert fit_percent(y, y) == pytest.approx(100.0)
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, y + 0.1 * (y - y.mean())) == pytest.approx(90.0)


def test_coherence_uses_mscohere_conventions():
    from scipy import signal
    rng = np.random.default_rng(0)
    u = rng.standard_normal(8192)
    y = signal.lfilter([0.2], [1, -0.8], u) + 0.1 * rng.standard_normal(8192)
    f, c = coherence(u, y, 1e-3)
    f2, c2 = signal.coherence(u, y, fs=1000.0, window=signal.windows.hann(1024, sym=True), nperseg=1024,
                              noverlap=768, detrend=False)
    np.testing.assert_allclose(c, c2)
    assert f[1] - f[0] == pytest.approx(1000.0 / 1024)
    _, c_self = coherence(u, 3 * u, 1e-3)
    np.testing.assert_allclose(c_self, 1.0, rtol=1e-9)


def test_moesp_recovers_a_known_system():
    from scipy import signal
    Ad = np.array([[0.9, 0.2], [-0.2, 0.9]])
    Bd = np.array([[1.0], [0.5]])
    Cd = np.array([[1.0, 0.0]])
    u = np.random.default_rng(1).standard_normal(3000)
    _, y, _ = signal.dlsim((Ad, Bd, Cd, np.zeros((1, 1)), 1.0), u)
    A2, B2, C2, D2, _ = moesp(u[:, None], y, 2, horizon=8)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A2)), np.sort_complex(np.linalg.eigvals(Ad)), atol=1e-8)
    # same Markov parameters C A^k B
    for k in range(4):
        assert (C2 @ np.linalg.matrix_power(A2, k) @ B2).item() == pytest.approx((Cd @ np.linalg.matrix_power(Ad, k) @ Bd).item(), rel=1e-6)
    assert abs(D2.item()) < 1e-8


def test_closed_loop_simulation_matches_dlsim(spec):
    from scipy import signal
    A, B, C, _ = matrices(spec, PHYSICAL)
    K = preset(spec, "5.3.1").K_standard
    e = _excitation(4, 2.0)
    y, u = simulate_closed_loop(A, B, K, e, DT)
    sysd = signal.cont2discrete((A - B @ K, B, C, np.zeros((2, 1))), DT, method="zoh")
    _, y2, _ = signal.dlsim(sysd[:4] + (DT,), e)
    np.testing.assert_allclose(y, y2, atol=1e-12)


def test_discretisation_matches_scipy():
    import warnings

    from scipy import signal

    from ballbeam.control.identify import _c2d
    den = np.array([1.0, 107.0, 0.0])
    for num in ([16.85], [5.17, 3.0]):
        for method in ("zoh", "foh"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                nd, dd, _ = signal.cont2discrete((num, den), DT, method=method)
            np.testing.assert_allclose(_c2d(num, den, DT, method), np.ravel(nd) / dd[0], rtol=1e-9, atol=1e-15)


# ---- bad input ------------------------------------------------------------------------------
def _clean(n=2000):
    t = np.arange(n) * DT
    rng = np.random.default_rng(0)
    return t, rng.standard_normal(n), rng.standard_normal(n) * 0.01, rng.standard_normal(n) * 0.01


@pytest.mark.parametrize("case,message", [
    ("uneven", "uneven sampling"), ("nan", "NaN"), ("few", "too few samples"), ("constant", "constant"),
])
def test_bad_input_is_refused(case, message, tmp_path):
    t, u, x, th = _clean()
    if case == "uneven":
        t = t.copy()
        t[1000:] += 0.0004
    elif case == "nan":
        x = x.copy()
        x[123] = np.nan
    elif case == "few":
        t, u, x, th = t[:100], u[:100], x[:100], th[:100]
    elif case == "constant":
        u = np.full_like(u, 1.5)
    with pytest.raises(IdentificationError, match=message):
        identify(t, u, x, th)
    p = tmp_path / "bad.csv"
    with open(p, "w") as fh:
        fh.write("t,u,x,theta\n")
        for row in zip(t, u, x, th):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    assert main(["identify", str(p)]) == 2


def test_prepare_data_checks_feedback_and_lengths():
    t, u, x, th = _clean()
    with pytest.raises(IdentificationError, match="unequal length"):
        prepare_data(t, u, x[:-1], th)
    with pytest.raises(IdentificationError, match="4 finite gains"):
        identify(t, u, x, th, u, feedback=[1, 2, 3])
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(t, u, x, th, feedback=[1, 2, 3, 4])
    with pytest.raises(IdentificationError, match="unknown method"):
        identify(t, u, x, th, method="white")


# ---- the CLI and the loop back to the twin ---------------------------------------------------
def test_cli_json_out_and_write_spec(nominal, tmp_path, capsys):
    """The CLI's own part, on the fit run's first 5 s (the fit's numbers are the API tests'): --method and
    --feedback reach identify (the same result as identify with them), --json, --out's result.json and coherence
    plot, --write-spec's overlay, and the human-readable output."""
    spec, plant, K, run, _ = nominal
    n = 5000
    short = {k: run[k][:n] for k in ("t", "u", "x", "theta", "e")}
    log = tmp_path / "run.csv"
    write_log(log, short, meta={"source": "tests/_idsim"})
    out = tmp_path / "out"
    overlay = out / "spec.toml"
    kstr = ",".join(f"{v:.10g}" for v in K)
    rc = main(["identify", str(log), "--method", "grey", "--feedback", kstr, "--json", "--write-spec",
               "--out", str(out)])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    for key in ("A", "B", "parameters", "stderr", "fit_percent"):
        assert key in obj
    A = np.array(obj["A"])
    B = np.array(obj["B"])
    assert A.shape == (4, 4) and B.shape == (4, 1)
    ref = _id(short, "grey", [float(v) for v in kstr.split(",")], spec)
    np.testing.assert_allclose(A, ref.A, rtol=1e-9)
    np.testing.assert_allclose(B, ref.B, rtol=1e-9)
    assert obj["fit_kind"] == ref.fit_kind == "closed-loop simulation"
    assert obj["fit_percent"] == pytest.approx(ref.fit_percent, rel=1e-9)
    assert (out / "coherence.png").stat().st_size > 1000
    assert json.loads((out / "result.json").read_text())["method"] == "grey"
    # the overlay loads and its linear model is the identified one
    s2 = load_spec(overlay)
    A2, B2, _, _ = matrices(s2, PHYSICAL)
    for (i, j) in ((1, 2), (3, 0), (3, 3)):
        assert A2[i, j] == pytest.approx(A[i, j], rel=1e-9)
    assert B2[3, 0] == pytest.approx(B[3, 0], rel=1e-9)
    assert "identified from run.csv by grey" in s2.sources["motor.damping_N_m_s_per_rad"]
    # human-readable output too
    assert main(["identify", str(log), "--feedback", kstr]) == 0
    text = capsys.readouterr().out
    assert "fit (closed-loop simulation)" in text and "+-" in text


def test_overlay_text_round_trip_for_structured(nominal_id, spec):
    res = nominal_id("structured")
    s2 = load_spec_from_text(overlay_text(res, spec, log_name="x.csv"))
    A2, B2, _, _ = matrices(s2, PHYSICAL)
    assert A2[1, 2] == pytest.approx(res.A[1, 2], rel=1e-9)
    assert A2[3, 0] == pytest.approx(res.A[3, 0], rel=1e-9)
    assert B2[3, 0] == pytest.approx(res.B[3, 0], rel=1e-9)


def load_spec_from_text(text):
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(text)
    try:
        return load_spec(fh.name)
    finally:
        Path(fh.name).unlink()


def test_json_is_plain(nominal):
    spec, plant, K, run, _ = nominal
    res = identify(run["t"][:4000], run["u"][:4000], run["x"][:4000], run["theta"][:4000], run["e"][:4000],
                   feedback=K, spec=spec)
    text = json.dumps(res.to_json())
    assert "NaN" not in text
    assert math.isfinite(res.elapsed_s)


# ---- data from the MuJoCo twin (ballbeam.twin) ----------------------------------------------
# The acceptance test of the issue: the MuJoCo plant with the full signal chain and noise
# (sensor low-pass, converters, encoder, command limit and low-pass, inductance, 1 mm / 0.1 V
# noise), the project's StateFeedback controller with the Sec. 5.3.1 gains, 20 s at 1 kHz,
# the thesis' 12 Hz order-8 band-limited excitation at 1 V rms (the ball stays within
# +-35 mm). The motor's friction is OFF: the reference is the twin's own linearisation,
# which exists for the friction-free model only (a Coulomb dead zone has no linearisation;
# with it on and the Table 6.2 compensation the plant's damping is the friction fit's
# viscous 1.287 instead of b = 1.528, so A[3,3] is another number), and the thesis' Ch. 5
# identification was itself done in simulation without friction.
TWIN_ENTRIES = ("A[1,2]", "A[3,0]", "A[3,3]", "B[3]")


@pytest.fixture(scope="module")
def twin():
    from ballbeam.control.identify import LoopChain
    from ballbeam.control.runtime import make_controller
    from ballbeam.twin.scenario import Scenario
    from ballbeam.twin.sim import Chain
    from ballbeam.twin.sim import simulate as twin_simulate
    from ballbeam.twin.validate import linearise
    spec = load_spec()
    d = preset(spec, "5.3.1")
    lin = linearise(spec)

    def ctrl():
        return make_controller(d, DT, spec.motor_voltage_limit_V)

    def run(exc_seed, noise_seed, duration_s):
        r = twin_simulate(spec, ctrl(), Scenario(duration_s=duration_s, excitation_V=_excitation(exc_seed, duration_s)),
                          plant="twin", chain=Chain(friction=False), seed=noise_seed)
        assert not r.left_beam
        return r
    # the validation run 10 s: the fits on it below measured within 0.4 points of a 20 s run's (x 96.4 % against
    # 96.1 % for the acceptance test's model, the fit ceiling of x 97.5 % against 97.3 %)
    return {"spec": spec, "ctrl": ctrl, "lin": lin, "fit": run(1, 11, 20.0), "val": run(2, 12, 10.0),
            "chain": LoopChain.from_spec(spec)}


def _twin_id(tw, method, n=None, with_fit=False, **kw):
    """The fit run's identification (its first ``n`` samples where given) with the run's chain. The controller
    enters only the result's own fit, a closed-loop simulation of the identification data: passed with
    ``with_fit`` (the other tests check the model by its fit on the validation run, :func:`_twin_val`)."""
    D = {k: v[:n] for k, v in tw["fit"].data.items()}
    return identify(D["t"], D["u"], D["x"], D["theta"], D["e"], method=method, spec=tw["spec"],
                    controller=tw["ctrl"]() if with_fit else None, chain=tw["chain"], **kw)


def _twin_val(tw, res):
    V = tw["val"].data
    return validate(res.A, res.B, V["t"], V["u"], V["x"], V["theta"], V["e"], controller=tw["ctrl"](),
                    chain=tw["chain"])


def _twin_errors(tw, res):
    A, B = tw["lin"].A, tw["lin"].B
    true = {"A[1,2]": A[1, 2], "A[3,0]": A[3, 0], "A[3,3]": A[3, 3], "B[3]": B[3, 0]}
    return {k: res.entry(k) / v - 1 for k, v in true.items()}


def test_grey_box_on_mujoco_twin_meets_the_acceptance_numbers(twin):
    """K/R held at the datasheet's (Table C.1), so J_bm and with it A[3,0] = M g/J_bm follow
    from B[3]; with every parameter free A[3,0] is not determined to 10 % by 20 s of data
    (next test). On the twin the datasheet K/R is exact; on the rig A[3,0] inherits its error."""
    m = twin["spec"].motor
    res = _twin_id(twin, "grey", fixed={"K_over_R_N_m_per_V": m.torque_constant_N_m_per_A / m.resistance_ohm})
    err = _twin_errors(twin, res)
    assert abs(err["A[1,2]"]) < 0.02 and abs(err["A[3,3]"]) < 0.02 and abs(err["B[3]"]) < 0.02, err
    assert abs(err["A[3,0]"]) < 0.10, err
    fit, kind, _ = _twin_val(twin, res)
    assert kind == "closed-loop simulation with the controller and the signal chain"
    assert fit["x"] > 90 and fit["theta"] > 90, fit
    # the coupling length: the twin's A[1,3] = -c A[3,3]/rf gives c = d + 2/5 Rb^2/a1 = 13.9 mm
    A = twin["lin"].A
    c_twin = -A[1, 3] / A[3, 3] * twin["spec"].environment.gravity_m_s2 / A[1, 2]
    c, se = res.parameters["coupling_length_m"], res.stderr["coupling_length_m"]
    assert c == pytest.approx(c_twin, rel=0.10) and 0 < se < 0.1 * c, (c, se, c_twin)
    for k in ("A[1,3]", "B[1]"):
        i, j = (1, 3) if k == "A[1,3]" else (1, None)
        ref = A[i, j] if j is not None else twin["lin"].B[1, 0]
        assert res.entry(k) == pytest.approx(ref, rel=0.10), k
    # the honest fit ceiling of x from the 1 mm noise through the sensor's low-pass
    a = twin["chain"].sensor_alpha(DT)
    ceiling = fit_ceiling_percent(twin["val"].data["x"], 1e-3 * math.sqrt((1 - a) / (1 + a)))
    assert fit["x"] < ceiling + 0.2 and ceiling < 99


def test_grey_box_on_mujoco_twin_all_parameters_free(twin):
    """All five free: A[1,2], A[3,3], B[3] still within 2 %, but A[3,0] only within its standard
    error, which is about 25 % of it: the ball's torque on the beam (M g x, ~5 mN m) is a
    twentieth of the unmeasured 0.1 V input noise's (~0.1 N m), so 20 s do not pin it down
    (over excitation seeds 1-6 its error ran from -42 % to +45 %)."""
    res = _twin_id(twin, "grey")
    err = _twin_errors(twin, res)
    assert abs(err["A[1,2]"]) < 0.02 and abs(err["A[3,3]"]) < 0.02 and abs(err["B[3]"]) < 0.02, err
    a30, se = res.entry("A[3,0]"), res.stderr["A[3,0]"]
    assert abs(a30 - twin["lin"].A[3, 0]) < 3 * se and 0.1 < se / a30 < 0.6, (a30, se)
    fit, _, _ = _twin_val(twin, res)
    assert fit["x"] > 90 and fit["theta"] > 90, fit


def test_thesis_structure_on_mujoco_twin_is_biased(twin):
    """c fixed at 0 and the linear ball row: the thesis' grey box misses the twin's A[1,2]."""
    res = _twin_id(twin, "grey", fixed={"coupling_length_m": 0.0}, ball_model="linear")
    assert res.entry("A[1,3]") == 0.0 and res.entry("B[1]") == 0.0
    assert abs(_twin_errors(twin, res)["A[1,2]"]) > 0.015


@pytest.mark.parametrize("method", ["structured", "black"])
def test_structured_and_black_box_on_mujoco_twin(twin, method):
    res = _twin_id(twin, method)
    assert np.all(np.isfinite(res.A)) and np.all(np.isfinite(res.B))
    err = _twin_errors(twin, res)
    assert all(math.isfinite(v) for v in err.values())
    fit, _, _ = _twin_val(twin, res)
    assert all(math.isfinite(v) for v in fit.values()), fit
    # reliable on this data: the entries the thesis' model has that dominate its response
    assert abs(err["A[3,3]"]) < 0.03 and abs(err["B[3]"]) < 0.03, err
    assert fit["theta"] > 85, fit


def test_cli_on_a_twin_log(twin, tmp_path, capsys):
    """The twin's run log through the CLI, the controller named: the chain comes from the log's meta. On the log's
    first 5 s (the fit's numbers are the tests above'): the result is identify's with the controller and the chain."""
    n = 5000
    log = write_log(tmp_path / "twin.csv", {k: v[:n] for k, v in twin["fit"].data.items()}, twin["fit"].meta)
    assert main(["identify", str(log), "--controller", "5.3.1", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["fit_kind"] == "closed-loop simulation with the controller and the signal chain"
    assert obj["chain"]["sensor_filter_Hz"] == twin["spec"].electronics.sensor_filter_cutoff_Hz
    res = _twin_id(twin, "grey", n, with_fit=True)
    assert obj["A"][1][2] == pytest.approx(res.A[1, 2], rel=1e-6)
    assert obj["parameters"]["coupling_length_m"] == pytest.approx(res.parameters["coupling_length_m"], rel=1e-6)
    assert obj["fit_percent"] == pytest.approx(res.fit_percent, rel=1e-6)
