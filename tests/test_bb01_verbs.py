"""``identify``, ``design``, ``regenerate-models`` and the default controller on ``--spec bb01``
(the lever-arm layout), and their one-line refusals of what that layout has no model of."""

import json

import numpy as np
import pytest

from ballbeam.control import lever_arm as la
from ballbeam.models.spec import load_spec
from ballbeam.tools.cli import main


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


@pytest.fixture(scope="module")
def excited_log(tmp_path_factory):
    """30 s of the lever-arm LQR holding the ball at the centre with 1 V rms noise added to its output (over 20 s
    the ball's gain A[1,2] comes out 2.3 % off, 0.4 % over 30 s and 0.2 % over 40 s)."""
    out = tmp_path_factory.mktemp("bbid")
    assert main(["simulate", "--spec", "bb01", "--reference", "0", "--duration", "30", "--excitation",
                 "noise:rms=1,cutoff=10", "--no-noise", "--out", str(out)]) == 0
    return out / "run.csv"


# --- identify ------------------------------------------------------------------------------
def test_identify_structured_recovers_the_lever_model(bb01, excited_log, capsys):
    capsys.readouterr()
    assert main(["identify", str(excited_log), "--spec", "bb01", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    ref = la.physical_model(bb01)
    A, B = np.array(res["A"]), np.array(res["B"]).ravel()
    assert res["method"] == "structured"                   # the lever layout's default
    # the entries the run excites best: the ball's gain per servo radian, the servo's damping and volts
    # (measured: 0.4 %, 1.0 %, 0.14 % off the analytic model, whose MuJoCo twin made the log)
    assert A[1, 2] == pytest.approx(ref.A[1, 2], rel=0.02)
    assert A[3, 3] == pytest.approx(ref.A[3, 3], rel=0.02)
    assert B[3] == pytest.approx(ref.B[3, 0], rel=0.01)
    assert res["fit_percent"]["x"] > 90 and res["fit_percent"]["theta"] > 90


@pytest.mark.parametrize("extra, what", [
    (["--method", "grey"], "structured or black"),
    (["--fix", "rolling_factor=1.4"], "--fix needs the grey box"),
    (["--friction"], "--friction needs the grey box"),
    (["--ball-model", "exact"], "--ball-model linear"),
])
def test_identify_refuses_the_thesis_only_parts_in_one_line(excited_log, extra, what, capsys, tmp_path):
    spec_out = tmp_path / "o" / "spec.toml"
    assert main(["identify", str(excited_log), "--spec", "bb01", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and what in err
    assert main(["identify", str(excited_log), "--spec", "bb01", "--write-spec", "--out", str(spec_out.parent)]) == 2
    assert not spec_out.exists()


# --- design --------------------------------------------------------------------------------
def test_design_bb01_is_the_controllers_lqr(bb01, capsys):
    assert main(["design", "--spec", "bb01", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    d = la.design_lqr(bb01)
    assert rep["name"] == "lqr" and rep["dt_s"] == d.dt_s
    np.testing.assert_array_equal(rep["K"], d.K.ravel())
    assert max(abs(complex(*z)) for z in rep["poles_z"]) < 1.0          # the loop as run is stable
    assert rep["controllability"]["rank"] == 4
    assert rep["u0_V"] == pytest.approx(la.hold_voltage_V(bb01))


def test_design_bb01_save_runs_as_a_controller(bb01, tmp_path, capsys):
    f = tmp_path / "mine.json"
    assert main(["design", "--spec", "bb01", "--preset", "lqr-ee222", "--Q", "900,500", "--R", "3",
                 "--save", str(f)]) == 0
    req = json.loads(f.read_text())
    assert req["structure"] == "lever_lqr" and (req["q_x"], req["q_i"], req["r_u"]) == (900.0, 500.0, 3.0)
    from ballbeam.control.construct import ControllerOptions, build_controller
    ctrl, desc = build_controller(str(f), bb01, 0.01, ControllerOptions(voltage_limit_V=10.0))
    ref = la.design_lqr(bb01, 0.01, q_x=900, r_u=3, q_i=500, model="ee222")
    np.testing.assert_array_equal(ctrl.d.K, ref.K)
    assert desc["name"] == "mine" and desc["model"] == "ee222"
    # a lever-arm design file on the thesis' rig, and a thesis design file on the BB01: one line each
    assert main(["simulate", "--controller", str(f), "--duration", "1"]) == 2
    assert "lever-arm design" in capsys.readouterr().err
    g = tmp_path / "thesis.json"
    assert main(["design", "--preset", "4.6", "--save", str(g)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--spec", "bb01", "--controller", str(g), "--reference", "0.05", "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a lever-arm design" in err


@pytest.mark.parametrize("extra", [["--poles", "-1,-2,-3,-4,-5"], ["--structure", "mpc"], ["--preset", "4.6"],
                                   ["--Q", "1,2,3"], ["--R", "0"], ["--method", "acker"], ["--no-integral"]])
def test_design_bb01_bad_input_is_one_line(extra, capsys, tmp_path):
    f = tmp_path / "d.json"
    assert main(["design", "--spec", "bb01", *extra, "--save", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "error" in err and not f.exists()


# --- the default controller per layout --------------------------------------------------------
def test_default_controller_is_the_rigs_own(capsys):
    from ballbeam.control.construct import DEFAULT_CONTROLLER, default_controller
    assert default_controller(load_spec()) == DEFAULT_CONTROLLER["direct"] == "4.6"
    assert default_controller(load_spec("bb01")) == "lqr"
    assert main(["simulate", "--spec", "bb01", "--reference", "0.05", "--duration", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "lqr"
    assert main(["simulate", "--plant", "linear", "--duration", "0.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "4.6"


@pytest.mark.parametrize("name", ["4.6", "5.3.1", "pid", "mpc", "sliding-mode"])
def test_thesis_controllers_on_bb01_name_what_is_there(name, capsys):
    assert main(["simulate", "--spec", "bb01", "--controller", name, "--reference", "0.05", "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "lqr, lqr-ee222, constant:V" in err


def test_constant_voltage_runs_on_bb01(capsys):
    assert main(["simulate", "--spec", "bb01", "--controller", "constant:0", "--reference", "0", "--duration", "0.5",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "constant:0"


# --- regenerate-models --------------------------------------------------------------------------
def test_regenerate_models_bb01_writes_its_mjcf(bb01, tmp_path, capsys):
    from ballbeam.models import build
    from ballbeam.models.build_lever import build_lever_mjcf
    assert main(["regenerate-models", "--spec", "bb01", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [build.LEVER_MODEL_FILE]
    text = (tmp_path / build.LEVER_MODEL_FILE).read_text(encoding="utf-8")
    assert text == build_lever_mjcf(bb01, friction=True)[0]
    import mujoco
    m = mujoco.MjModel.from_xml_path(str(tmp_path / build.LEVER_MODEL_FILE))
    assert m.neq == 1 and m.nu == 1                      # the loop-closing connect, the SRV02's dcmotor
    capsys.readouterr()
    assert main(["regenerate-models", "--spec", "bb01", "--out", str(tmp_path), "--check"]) == 0
    assert "all 1 up to date" in capsys.readouterr().out


def test_committed_bb01_model_matches_a_regeneration(bb01):
    from ballbeam.models import build
    from ballbeam.models.model import model_path
    committed = model_path().parent / build.LEVER_MODEL_FILE
    assert committed.read_bytes() == build.build_all(bb01)[build.LEVER_MODEL_FILE], (
        "models/bb01.xml differs from a regeneration: run `ballbeam regenerate-models --spec bb01`")
