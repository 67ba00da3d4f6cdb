"""``rig run --spec bb01``: the BB01's own hard limits, its calibration, the virtual board and the
SRV02 rigs' Quanser cards (q2_usb, q8_usb) behind the fake ``quanser.hardware``.

Reference numbers: bb01_spec.toml (Quanser's config_bb.m and config_servo.m, EE222's
run_matlab_ball_and_beam.m), Q2-USB data sheet (two analog inputs, outputs and encoders).
A real BB01's start (hardware/levelling.py) runs against the fake's :class:`Servo`, an SRV02 whose
beam's weight pulls it back to rest, arm down, where Quanser zeroes the encoder.
"""

import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import FakeRig, Servo, install, uninstall  # noqa: E402

from ballbeam.hardware import calibration as calib  # noqa: E402
from ballbeam.hardware.backends import open_board
from ballbeam.hardware.board import BoardError  # noqa: E402
from ballbeam.hardware.limits import LEVER_CEILING_FIELDS, LimitError, ceiling_spec, check_hard_limits  # noqa: E402
from ballbeam.hardware.loop import LoopOptions, run_loop  # noqa: E402
from ballbeam.hardware.safety import SafetyLayer  # noqa: E402
from ballbeam.models.runlog import read_log  # noqa: E402
from ballbeam.models.spec import load_spec  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def bb01():
    return load_spec("bb01")


#: the SRV02's load shaft at 100 Hz: K = 1.529 rad/s/V (docs/bb01.md, d_model_param.m) is
#: 1.529 x 0.01 x 4096 / (2 pi) = 9.97 encoder counts per volt per sample; negative: positive DAC volts turn
#: theta the negative way (Quanser's wiring, polarity -1)
SERVO_COUNTS_PER_V = -1.529 * 0.01 * 4096 / (2 * math.pi)
#: the DAC volts that hold the level beam: the model's +0.37 V at the motor (docs/bb01.md) through the polarity
#: -1, with the weight pulling the servo back to rest, arm down, where Quanser zeroes the encoder (THETA_OFF,
#: theta -56 deg)
HOLD_BOARD_V = -0.37
#: the ball at rest at the low end: x = K_BS V = -L/10 x 4.7 V = -0.20 m (config_bb.m:45), beyond the 0.19 m
BALL_AT_END_V = 4.7


def _servo():
    return Servo(SERVO_COUNTS_PER_V, HOLD_BOARD_V)


class _Terminal:
    """Standard input on a terminal, for an in-process ``rig run``: each line read is the person's Enter,
    after ``on_enter()`` (the test's look at the card then, and its placing of the ball)."""

    buffer = None

    def __init__(self, on_enter):
        self.on_enter, self.lines = on_enter, 0

    def isatty(self):
        return True

    def fileno(self):
        raise OSError("no descriptor")

    def readline(self):
        self.lines += 1
        self.on_enter()
        return "\n"


@pytest.fixture
def q2(request):
    rig = FakeRig.card("q2_usb")
    install(rig)
    yield rig
    uninstall()


# --- hard limits: the same rig's built-in spec is the ceiling ---------------------------------
def test_bb01_is_within_its_own_limits_and_they_are_its_own(bb01):
    lim = check_hard_limits(bb01, watchdog_timeout_s=0.1)
    e = bb01.electronics
    assert ceiling_spec(bb01).source == bb01.source and lim.ceiling == "bb01"
    assert lim.board_command_limit_V == e.board_command_limit_V
    assert lim.motor_command_limit_V == pytest.approx(e.board_command_limit_V * e.amplifier_gain)
    assert lim.motor_command_limit_V <= bb01.motor.rated_voltage_V
    assert lim.servo_angle_rad == bb01.lever_arm.servo_angle_limit_rad and not lim.widened
    assert "servo +-56.0 deg" in lim.describe()
    # against the thesis' rig the BB01 would widen (10 V > 4.8 V), and x gain 5 would be 50 V: a layout mismatch
    with pytest.raises(LimitError, match="lever_arm rig's limits"):
        check_hard_limits(bb01, watchdog_timeout_s=0.1, default=load_spec())


@pytest.mark.parametrize("field", ["electronics.board_command_limit_V", "limits.beam_angle_rad",
                                   "motor.peak_current_A", *LEVER_CEILING_FIELDS])
def test_widening_a_bb01_limit_needs_the_acknowledgement(bb01, field):
    v = bb01.value(field)
    tighter = bb01.with_values({field: v * 0.9})
    check_hard_limits(tighter, watchdog_timeout_s=0.1)
    if field == "electronics.board_command_limit_V":      # 11 V: beyond the rated 10 V even with the acknowledgement
        wider = bb01.with_values({field: v * 1.1, "electronics.board_ao_range_V": 12.0})
    else:
        wider = bb01.with_values({field: v * 1.1})
    with pytest.raises(LimitError, match=field.replace(".", r"\.")):
        check_hard_limits(wider, watchdog_timeout_s=0.1)
    if field != "electronics.board_command_limit_V":
        assert field in check_hard_limits(wider, watchdog_timeout_s=0.1, accept=True).widened[0]


def test_board_times_gain_stays_within_the_bb01_motor(bb01):
    # a gain of 2.5 on the BB01's 10 V board limit is 25 V on a motor rated 10 V: refused even when accepted
    loud = bb01.with_values({"electronics.amplifier_gain": 2.5})
    with pytest.raises(LimitError, match="rated 10 V"):
        check_hard_limits(loud, watchdog_timeout_s=0.1, accept=True)
    # a lower gain does not open room: the check uses the larger of the built-in's gain (1) and the spec's
    quiet = bb01.with_values({"electronics.amplifier_gain": 0.5, "motor.rated_voltage_V": 8.0})
    with pytest.raises(LimitError, match="x amplifier gain 1 ="):
        check_hard_limits(quiet, watchdog_timeout_s=0.1, accept=True)


def test_an_overlay_of_bb01_is_checked_against_bb01(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[overlay]\nbase = "bb01"\n\n[limits]\nball_travel_m = 0.15\n', encoding="utf-8")
    spec = load_spec(p)
    lim = check_hard_limits(spec, watchdog_timeout_s=0.1)
    assert lim.ceiling == "bb01" and lim.ball_travel_m == 0.15


# --- calibration and safety on the lever layout ------------------------------------------------
def test_bb01_calibration_is_k_bs_and_the_load_encoder(bb01):
    cal = calib.calibration_from_spec(bb01)
    L = bb01.beam.length_m
    for v in (-5.0, 0.0, 2.5):
        assert calib.volts_to_x_m(cal, v) == pytest.approx(-L / 10 * v)       # config_bb.m:45, K_BS = -L/10 m/V
    assert calib.counts_to_theta_rad(cal, 4096) == pytest.approx(2 * math.pi)   # 4 x 1024 counts on the load shaft


def test_the_safety_layer_limits_the_servo_angle(bb01):
    sl = SafetyLayer(bb01, 0.01)
    lim = bb01.lever_arm.servo_angle_limit_rad
    assert sl.theta_limit_rad == lim
    assert sl.check(0, 0.0, 0.0, 0.9 * lim)
    assert sl.check(0, 0.0, 0.0, 1.01 * lim) is False and sl.reason == "beam_limit"


# --- rig run on the virtual board --------------------------------------------------------------
def test_virtual_rig_reproduces_the_bb01_twin_run(bb01):
    """The lever-arm LQR on the virtual BB01 and in simulate() gives the same run, sample for sample."""
    from ballbeam.control.construct import ControllerOptions, build_controller
    from ballbeam.twin.scenario import Reference, Scenario
    from ballbeam.twin.sim import simulate
    from ballbeam.twin.virtual import VirtualBoard

    dt, T = 1.0 / bb01.sampling.control_rate_Hz, 2.0
    ref = Reference(amplitude=0.05)
    ctrl, _ = build_controller("lqr", bb01, dt, ControllerOptions(voltage_limit_V=bb01.motor_voltage_limit_V))
    sim = simulate(bb01, ctrl, Scenario(duration_s=T, reference=ref), seed=2)
    b = VirtualBoard(bb01, dt, seed=2, noise_samples=int(T / dt))
    r = run_loop(b, ctrl, bb01, reference_m=sim.data["reference"],
                 options=LoopOptions(realtime=False, ramp_s=0.0, handle_signals=False))
    assert r.completed and r.samples == int(T / dt)
    for col in ("x", "theta", "u", "raw_counts", "raw_ai_V"):
        np.testing.assert_array_equal(r.data[col], sim.data[col], err_msg=col)
    assert np.max(np.abs(r.data["theta"])) > 0.05 and r.data["x"].max() > 0.8 * 0.05   # the servo moved the ball up to r
    # the log's alpha, from the measured servo angle through the linkage in closed form, is the twin's true beam
    # angle to within the encoder's quantum and the soft linkage's give (1.5e-4 rad measured, |alpha| up to 0.02)
    assert np.max(np.abs(r.data["alpha"])) > 0.01
    np.testing.assert_allclose(r.data["alpha"], sim.data["alpha"], atol=3e-4)


def test_cli_rig_run_bb01_virtual(tmp_path, capsys):
    log = tmp_path / "bb" / "run.csv"
    rc = main(["rig", "run", "--spec", "bb01", "--board", "virtual", "--duration", "1", "--reference", "0.05",
               "--out", str(log.parent), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["controller"] == "lqr" and out["samples"] == 100     # 100 Hz, EE222's dt
    meta, data = read_log(log)
    assert meta["limits_in_force"]["ceiling"] == "bb01" and meta["controller"]["structure"] == "lever_lqr"
    assert "levelling" not in meta["run_end"] and "levelling" not in out    # its plant starts level
    assert "theta" in data and np.all(np.abs(data["theta"]) < load_spec("bb01").lever_arm.servo_angle_limit_rad)
    from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
    geo = lever_geometry(load_spec("bb01"))
    cols = list(data)
    assert cols.index("alpha") == cols.index("theta") + 1          # the beam angle right after the servo's
    np.testing.assert_allclose(data["alpha"], [beam_angle_rad(geo, v) for v in data["theta"]], rtol=1e-9, atol=1e-12)


def test_cli_rig_run_bb01_refuses_a_thesis_preset_in_one_line(capsys):
    assert main(["rig", "run", "--spec", "bb01", "--controller", "4.6", "--no-log", "--reference", "0.05"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "lqr, lqr-ee222" in err


# --- rig run on the SRV02 rigs' Quanser cards ---------------------------------------------------
def test_bb01_runs_on_a_q2_usb(q2, tmp_path, capsys):
    q2.motor = _servo()      # the servo as Quanser's code has it wired: positive DAC volts turn theta negative
    log = tmp_path / "q2" / "run.csv"
    rc = main(["rig", "run", "--spec", "bb01", "--board", "q2_usb", "--duration", "0.3", "--reference", "0.0",
               "--out", str(log.parent), "--json", "--ball-placed", "--deadline-ms", "1000"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["samples"] == 30 and out["board"] == "quanser:q2_usb:0"
    names = q2.names()
    assert q2.calls[0] == ("open", ("q2_usb", "0")) and names[-1] == "close" and q2.writes[-1] == 0.0
    # both analog outputs get a 0 V expiry state and 0 V at bring-up and exit; the rig's channels are the
    # card's first (0-based 0); the VoltPAQ's enable lines (digital outputs 0-3) go high only after the
    # watchdog is armed, with a low (disabling) expiry state, and low again before close
    assert set(q2.analog_expiry) == {0, 1}
    assert {tuple(c[1][0]) for c in q2.calls if c[0] == "write_analog"} == {(0,), (0, 1)}
    dig = [i for i, n in enumerate(names) if n == "write_digital"]
    assert [q2.calls[i][1][2] for i in dig][:1] == [[0, 0, 0, 0]] and q2.calls[dig[-1]][1][2] == [0, 0, 0, 0]
    first_high = next(i for i in dig if q2.calls[i][1][2] == [1, 1, 1, 1])
    assert names.index("watchdog_start") < first_high and q2.digital_expiry == {0: 0, 1: 0, 2: 0, 3: 0}
    assert q2.digital_out == {0: 0, 1: 0, 2: 0, 3: 0} and dig[-1] < len(names) - 1
    meta, _ = read_log(log)
    assert meta["board"]["card_type"] == "q2_usb"


def test_bb01_opens_the_q8_usb_it_names(tmp_path, capsys):
    rig = FakeRig.card("q8_usb")
    install(rig)
    try:
        assert main(["rig", "run", "--spec", "bb01", "--board", "q8_usb", "--card-id", "1", "--dry-run",
                     "--duration", "0.1", "--reference", "0.0", "--no-log"]) == 0
        assert rig.calls[0] == ("open", ("q8_usb", "1")) and all(v == 0.0 for v in rig.writes)
        capsys.readouterr()
        # the fake has no q2_usb attached: opening one is the card's own refusal, one line
        assert main(["rig", "check", "--spec", "bb01", "--board", "q2_usb", "--samples", "2"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "no q2_usb card" in err
    finally:
        uninstall()


def test_the_thesis_wiring_does_not_fit_a_q2_usb(q2, capsys):
    """The thesis' rig reads its encoder on channel 4: a Q2-USB has two. One line before anything opens."""
    assert main(["rig", "run", "--board", "q2_usb", "--duration", "0.1", "--no-log"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "encoders 1 to 2" in err and "encoder_channel is 4" in err
    assert "open" not in q2.names()
    with pytest.raises(BoardError, match="encoders 1 to 2"):
        open_board("q2_usb", load_spec())


def test_check_reads_the_q2_usbs_two_channels(q2, capsys):
    L = load_spec("bb01").beam.length_m
    q2.analog_in.update({0: -1.0, 1: 3.0})
    q2.encoder.update({0: 400})
    assert main(["rig", "check", "--spec", "bb01", "--board", "q2_usb", "--samples", "3", "--json",
                 "--skip-sign-check"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert set(rep["analog_V"]) == {"1", "2"} and set(rep["encoder_counts"]) == {"1", "2"}
    assert rep["x_m"] == pytest.approx(L / 10) and not rep["warnings"]
    # 400 4X counts read in the 4X mode the backend sets: 400 x 2 pi / 4096 rad
    assert rep["theta_deg"] == pytest.approx(math.degrees(400 * 2 * math.pi / 4096))
    # the beam's angle through the lever: L sin(alpha) = r sin(theta) to first order in the link's tilt
    bb = load_spec("bb01")
    n = bb.lever_arm.arm_radius_m / bb.beam.length_m
    assert math.radians(rep["alpha_deg"]) == pytest.approx(math.asin(n * math.sin(math.radians(rep["theta_deg"]))),
                                                           rel=0.01)


def test_closed_form_beam_angle_is_the_models_linkage():
    """models.build_lever.beam_angle_rad (no MuJoCo, what a rig's log can derive alpha from) closes the
    loop where the compiled model's Newton solution does, across the servo's range."""
    from ballbeam.models import lever_model as lm
    from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
    bb = load_spec("bb01")
    m = lm.load_lever_model(bb)
    ix, geo = lm.lever_indices(m), lever_geometry(bb)
    lim = bb.lever_arm.servo_angle_limit_rad
    for th in np.linspace(-lim, lim, 15):
        assert beam_angle_rad(geo, th) == pytest.approx(lm.solve_linkage(ix, th)[0], abs=1e-12)
    assert beam_angle_rad(geo, 0.0) == pytest.approx(0.0, abs=1e-15)
    # the spec's beam limit is the modelled linkage's at the servo limit, the larger of its two ends (+0.0482
    # rad at +56 deg, -0.0509 at -56: the link tilts), not the first-order asin(r sin(56 deg) / L) = 0.0495
    ends = [beam_angle_rad(geo, th) for th in (lim, -lim)]
    assert bb.limits.beam_angle_rad == pytest.approx(max(abs(a) for a in ends), rel=1e-12)
    assert ends[0] > 0 > ends[1] and abs(ends[0]) != pytest.approx(abs(ends[1]), rel=0.02)


def test_the_sign_check_on_the_virtual_bb01_sees_the_twins_servo_under_quanser_s_weight(bb01):
    """hardware/signcheck.py on the virtual BB01 (the twin, through the board's polarity and encoder) passes, and
    each half of its pulse moves theta as the analytic servo (control.lever_arm.physical_model at the loop's
    period, zero-order hold) does under the pulse and the beam's weight, the weight pulling towards Quanser's
    rest (THETA_OFF = -56 deg, config_bb.m:39: the magnitude of hold_voltage_V, the sign of THETA_OFF): it slows
    the positive half (1.39 deg) and drives the negative one (-1.14 deg). A twin whose weight pulled the other
    way would rise 3.3 deg, then on by 1.9 deg under the negative half."""
    import control as ct
    from ballbeam.control import lever_arm as la
    from ballbeam.hardware.signcheck import PULSE_FRACTION, PULSE_S, sign_check
    dt = 1.0 / bb01.sampling.control_rate_Hz
    b = open_board("virtual", bb01, dt_s=dt, plant="twin")
    b.open()
    try:
        sc = sign_check(b, bb01, dt, LoopOptions(realtime=False))
    finally:
        b.close()
    assert sc.ok, sc
    # the prediction: theta read before each period's command, the commands 0, +v x n, -v x n
    weight_V = math.copysign(abs(la.hold_voltage_V(bb01)), bb01.electronics.encoder_zero_angle_rad)
    lm_ = la.physical_model(bb01)
    d = ct.c2d(ct.ss(lm_.A, lm_.B, np.eye(4), np.zeros((4, 1))), dt)
    v, n = PULSE_FRACTION * bb01.motor_voltage_limit_V, int(round(PULSE_S / dt))
    x, th = np.zeros(4), [0.0]
    for u in [0.0] + [v] * n + [-v] * n:
        x = d.A @ x + d.B[:, 0] * (u + weight_V)
        th.append(x[2])
    rise, fall = th[n] - th[0], th[2 * n] - th[n]
    assert rise > 0 > fall
    count = bb01.rad_per_count        # each reading on the encoder's grid: a difference within a count
    assert sc.rise_rad == pytest.approx(rise, abs=1.5 * count) and sc.fall_rad == pytest.approx(fall, abs=1.5 * count)


# --- a real BB01's start: level, hold while the ball is placed, then the loop (hardware/levelling.py) ----
# a 1 s deadline: these tests are of the levelling and the hold, not of the host's scheduling (a loaded
# machine served a tick 22 ms late against the 20 ms default, a stop the deadline tests check themselves)
RUN_Q2 = ["rig", "run", "--spec", "bb01", "--board", "q2_usb", "--reference", "0.0", "--deadline-ms", "1000"]


def test_only_a_real_lever_arm_rig_levels_before_its_run(bb01):
    from ballbeam.hardware.levelling import holds_while_placing, levels_before_run
    assert levels_before_run(bb01, True) and not levels_before_run(bb01, False)   # the virtual BB01 starts level
    assert not levels_before_run(load_spec(), True) and not holds_while_placing(load_spec())  # the thesis' rig
    assert holds_while_placing(bb01)


def test_a_real_bb01_run_levels_holds_while_the_ball_is_placed_then_runs(q2, bb01, tmp_path, monkeypatch, capsys):
    """From rest (the ball at the low end, beyond the travel limit), the run levels the beam, holds it there with
    the watchdog reloaded while the person places the ball, and starts its loop from there on Enter."""
    q2.motor = _servo()
    q2.analog_in[0] = BALL_AT_END_V
    cal = calib.calibration_from_spec(bb01)
    assert abs(calib.volts_to_x_m(cal, BALL_AT_END_V)) > bb01.limits.ball_travel_m
    seen = {}

    def enter():
        seen.update(theta=calib.counts_to_theta_rad(cal, q2.encoder[0]), board_V=q2.analog_out[0],
                    watchdog=q2.watchdog_running, reloads=q2.names().count("watchdog_reload"))
        time.sleep(0.2)                   # the person takes a while; the board thread holds the beam meanwhile
        seen.update(reloads_after=q2.names().count("watchdog_reload"), board_V_after=q2.analog_out[0])
        q2.analog_in[0] = 0.0             # the ball placed at the centre

    term = _Terminal(enter)
    monkeypatch.setattr(sys, "stdin", term)
    log = tmp_path / "lv" / "run.csv"
    rc = main(RUN_Q2 + ["--duration", "1", "--out", str(log.parent), "--json"])
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert rc == 0 and out["stop_reason"] == "completed" and out["samples"] == 100, cap.err
    assert term.lines == 1
    # at Enter: level, the output holding the beam's weight, the watchdog armed and reloaded while waiting
    assert abs(seen["theta"]) <= math.radians(1.0)
    assert seen["board_V"] == pytest.approx(HOLD_BOARD_V, abs=0.02) and seen["board_V_after"] != 0.0
    assert seen["watchdog"] and seen["reloads_after"] > seen["reloads"] + 10
    lv = out["levelling"]
    assert lv["result"] == "placed" and lv["wait_s"] >= 0.2
    # 56 deg at the setpoint's 0.25 rad/s is 3.9 s, then the hold's 0.3 s (and the integral's settling)
    assert 3.9 < lv["level_s"] < 10.0
    # the integral found the hold the fake's weight needs (0.37 V at the motor) by the end of the wait, whatever
    # the model's sign (docs/bb01.md: the twin's weight pulls the other way)
    assert lv["hold_V"] == pytest.approx(HOLD_BOARD_V * bb01.motor_friction.polarity, abs=1e-3)
    from ballbeam.hardware.levelling import levelling_offset_V
    assert lv["model_hold_V"] == levelling_offset_V(bb01)
    # ... and it is the twin's: the fake is built Quanser's way (its rest at THETA_OFF), the twin in Quanser's
    # frames; the same sign, equal within the fake's 0.37 V rounded to 0.01 V
    assert lv["model_hold_V"] > 0 and lv["hold_V"] == pytest.approx(lv["model_hold_V"], abs=0.005)
    err = cap.err
    assert err.index("sign check passed") < err.index("the beam is level") < err.index("place the ball")
    # the loop starts from the levelled state: its first sample level, its soft start blending from the hold
    meta, data = read_log(log)
    assert meta["run_end"]["levelling"]["result"] == "placed"
    assert abs(data["theta"][0]) <= math.radians(1.0)
    assert data["board_V"][0] == pytest.approx(seen["board_V_after"], abs=0.05)
    assert np.all(np.abs(data["x"]) < 0.01)
    # one thread for every driver call (the prompt's thread makes none), 0 V and closed last
    assert len(q2.threads) == 1 and q2.names()[-1] == "close" and q2.writes[-1] == 0.0 and not q2.is_open


def test_off_a_terminal_a_real_bb01_run_refuses_in_one_line_before_the_board_opens(q2, monkeypatch, capsys):
    q2.motor = _servo()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(b"")))   # a pipe, not a terminal
    assert main(RUN_Q2 + ["--duration", "0.2", "--no-log"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--ball-placed" in err and "not a terminal" in err
    assert q2.names() == []                                   # the board was never opened
    # the thesis' rig and the virtual BB01 keep their start: no levelling, no need of a terminal
    assert main(["rig", "run", "--spec", "bb01", "--board", "virtual", "--duration", "0.05", "--no-log",
                 "--reference", "0.0"]) == 0


def test_ball_placed_starts_once_level_and_the_ball_limit_is_on_from_the_loops_first_sample(q2, tmp_path, capsys):
    """--ball-placed: no wait; a ball still at the low end (nobody placed it) stops the loop's first sample,
    at 0 V with the card closed, after the levelling ran with that reading (no ball limit then)."""
    q2.motor = _servo()
    q2.analog_in[0] = BALL_AT_END_V
    log = tmp_path / "end" / "run.csv"
    rc = main(RUN_Q2 + ["--duration", "1", "--out", str(log.parent), "--ball-placed", "--json"])
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert rc == 1 and out["stop_reason"] == "ball_limit" and out["samples"] == 1
    assert out["levelling"]["result"] == "placed" and "--ball-placed: the loop starts" in cap.err
    assert "place the ball" not in cap.err
    meta, data = read_log(log)
    assert meta["run_end"]["stop_reason"] == "ball_limit" and data["board_V"][-1] == 0.0
    assert abs(data["theta"][0]) <= math.radians(1.0)        # it stopped level, after the levelling
    assert q2.writes[-1] == 0.0 and q2.names()[-1] == "close" and not q2.is_open


def test_a_beam_that_does_not_follow_the_levelling_stops_it_at_0_V(q2, tmp_path, capsys):
    """The polarity the wrong way round and the sign check skipped: the levelling pushes the servo into its
    rest; once 15 deg behind the setpoint it stops (not_level, one line naming the field), 0 V, closed."""
    q2.motor = _servo()
    q2.analog_in[0] = BALL_AT_END_V
    p = tmp_path / "wrong.toml"
    p.write_text('[overlay]\nbase = "bb01"\n\n[motor_friction]\npolarity = 1\n', encoding="utf-8")
    rc = main(["rig", "run", "--spec", str(p), "--board", "q2_usb", "--reference", "0.0", "--duration", "1",
               "--deadline-ms", "1000", "--no-log", "--ball-placed", "--skip-sign-check", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["stop_reason"] == "not_level" and out["samples"] == 0
    assert "motor_friction.polarity" in out["stop_detail"] and "behind its setpoint" in out["stop_detail"]
    lv = out["levelling"]
    # the setpoint at 0.25 rad/s is 15 deg ahead after about 1 s
    assert lv["periods"] * 0.01 == pytest.approx(math.radians(15) / 0.25, abs=0.15)
    assert q2.writes[-1] == 0.0 and q2.names()[-1] == "close" and max(abs(v) for v in q2.writes) <= 2.5
