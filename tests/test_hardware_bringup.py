"""Real boards by the maker's conventions: each failure found against Quanser's own code, on the fake driver.

The fake (tests/fake_quanser.py) refuses what a card would (per card: its channels, modes, buffer
types, a closed handle, a stopped task). Each test below is one of the failures a review of the
bridge against QUARC-generated model code and Quanser's ``hil.py`` found (docs/rig.md cites them):
the BB01's polarity and encoder zero, a refused 4X mode, the amplifier's enable lines, 0 V on every
output, no ``watchdog_clear`` at shutdown, calibration fields that widened the stops, the built-in
rating's cap, a write that keeps failing, one thread for every driver call, the BB01's Jeq and
beam-angle limit; and the sign check that would have caught a wrong polarity.
"""

from __future__ import annotations

import math
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import HIL, EncoderQuadratureMode, FakeRig, HILError, fake_quanser, install, uninstall  # noqa: E402,F401

from ballbeam.hardware.backends import open_board  # noqa: E402
from ballbeam.hardware.board import BoardError  # noqa: E402
from ballbeam.hardware.loop import LoopOptions, run_loop  # noqa: E402
from ballbeam.models.runlog import read_log  # noqa: E402
from ballbeam.models.spec import load_spec, spec_to_toml  # noqa: E402
from ballbeam.tools.cli import main  # noqa: E402

BB01_CARDS = ("q2_usb", "q8_usb", "qpid_e")


class Hold:
    """A controller asking for a steady motor voltage (model sign: positive raises theta)."""

    voltage_limit_V = 24.0

    def __init__(self, volts, dt_s):
        self.volts, self.dt_s = volts, dt_s

    def reset(self):
        pass

    def step(self, x_m, theta_rad, reference_m):
        return self.volts

    def estimate(self):
        return {}


@pytest.fixture
def card(request):
    rig = FakeRig.card(request.param)
    install(rig)
    yield rig
    uninstall()


def _run(spec, kind, volts=0.0, n=20, **kw):
    dt = 1.0 / spec.sampling.control_rate_Hz
    # a 1 s deadline unless a test gives one: these are of bring-up and the way out, not of the host's
    # scheduling (on a loaded machine a tick served over 20 ms late stopped a run before its fault)
    opts = dict(ramp_s=0.0, handle_signals=False, low_pass=False, deadline_s=1.0)
    opts.update(kw)
    return run_loop(open_board(kind, spec), Hold(volts, dt), spec, np.zeros(n), options=LoopOptions(**opts))


def _all_zero(rig):
    return set(rig.analog_out) == set(range(rig.n_ao)) and all(v == 0.0 for v in rig.analog_out.values())


# --- the BB01 by Quanser's files -----------------------------------------------------------------
@pytest.mark.parametrize("card", ["q2_usb"], indirect=True)
def test_bb01_positive_volts_raise_the_servo_wired_as_quanser_wires_it(card):
    """Quanser's SRV02 models put the command through a 'Direction Convention' gain of -1 before the DAC,
    the encoder's gain being positive: positive DAC volts turn the servo the negative way. A BB01 spec
    with polarity +1 makes the first closed loop positive feedback; with the spec's -1, a positive motor
    command raises theta."""
    bb = load_spec("bb01")
    assert bb.motor_friction.polarity == -1 and "Direction Convention" in bb.sources["motor_friction.polarity"]
    card.motor = (0, -4.0)                 # counts per DAC volt per sample: the wiring of Quanser's models
    r = _run(bb, "q2_usb", volts=+1.0, n=20)
    assert r.completed, r.stop_detail
    assert r.data["theta"][-1] - r.data["theta"][0] > 0.0
    assert np.all(r.data["board_V"][1:] < 0.0)      # -1 V at the DAC for +1 V at the motor, gain 1


@pytest.mark.parametrize("card", ["q2_usb"], indirect=True)
def test_bb01_encoder_is_zeroed_at_rest_to_theta_off(card):
    """config_bb.m: THETA_OFF = -56 deg, the servo's angle at rest where its encoder is zeroed; Quanser's
    model adds it after the encoder's gain. The bridge sets the count there to THETA_OFF in counts."""
    bb = load_spec("bb01")
    assert "THETA_OFF" in bb.sources["electronics.encoder_zero_angle_rad"]
    r = _run(bb, "q2_usb", n=5)
    want = round(math.radians(-56.0) * 4096 / (2 * math.pi))          # -637 counts of 2 pi / 4096
    assert ("set_encoder_counts", ([0], 1, [want])) in card.calls
    assert r.data["theta"][0] == pytest.approx(math.radians(-56.0), abs=2 * math.pi / 4096)


def test_bb01_jeq_time_constant_and_beam_limit_follow_the_cited_files():
    """setup_simulink_experiment.m sets TACH_OPTION = 'NO': Jm is the rotor's 5.523e-5 oz in s^2 alone
    (config_servo.m), so Jeq = Kg^2 Jm eta_g + Jg; Quanser's first-order servo (d_model_param.m) then has
    tau = Jeq / Beq_v. Recomputed here from the files' constants, not the spec's numbers."""
    from ballbeam.control.lever_arm import servo_constants
    from ballbeam.models.build_lever import beam_angle_rad, lever_geometry
    bb = load_spec("bb01")
    oz_in = 0.2780139 * 0.0254                                    # calc_conversion_constants.m
    jm = 5.523e-5 * oz_in
    kg, eta_g, eta_m, rm, beq = 70.0, 0.90, 0.69, 2.6, 15e-3
    kt, km = 1.088 * oz_in, 0.804e-3 * 60 / (2 * math.pi)
    jg = 0.005 * (0.5 / 2 * 0.0254) ** 2 / 2 + 2 * 0.030 * (1.5 / 2 * 0.0254) ** 2 / 2 + 0.083 * (2.5 / 2 * 0.0254) ** 2 / 2
    jeq = kg ** 2 * jm * eta_g + jg
    beq_v = (beq * rm + eta_g * eta_m * km * kt * kg ** 2) / rm
    assert bb.motor.inertia_kg_m2 + bb.lever_arm.gear_inertia_kg_m2 == pytest.approx(jeq, rel=1e-6)
    assert jeq == pytest.approx(1.773e-3, abs=5e-7) and "TACH_OPTION = 'NO'" in bb.sources["motor.inertia_kg_m2"]
    sc = servo_constants(bb)
    assert sc["tau"] == pytest.approx(jeq / beq_v, rel=1e-6) and sc["tau"] == pytest.approx(0.0211, abs=1e-4)
    geo, lim = lever_geometry(bb), bb.lever_arm.servo_angle_limit_rad
    assert bb.limits.beam_angle_rad == pytest.approx(max(abs(beam_angle_rad(geo, t)) for t in (lim, -lim)), rel=1e-12)


# --- bring-up and shutdown as QUARC's generated code does it ----------------------------------------
@pytest.mark.parametrize("card", ["q4", "q2_usb", "q8_usb", "qpid_e"], indirect=True)
def test_a_refused_4x_quadrature_is_fatal_on_every_card(card):
    """QUARC's start-up code stops at a refused hil_set_encoder_quadrature_mode; a card left in 1X would read
    a quarter of the counts, so the angle limit would never trip."""
    card.quadrature_modes = {EncoderQuadratureMode.X1}
    spec = load_spec("bb01" if card.card_type != "q4" else "thesis")
    with pytest.raises(BoardError, match="quadrature"):
        open_board(card.card_type, spec).open()
    assert not card.is_open and card.names()[-1] == "close" and set(card.writes) <= {0.0}


@pytest.mark.parametrize("card", ["q4", *BB01_CARDS], indirect=True)
def test_every_analog_output_is_0_V_at_bring_up_and_exit(card):
    """QUARC's HIL Initialize writes the initial 0 V to every analog output, and the final 0 V to every one
    at terminate; the bridge used to zero the motor output only."""
    spec = load_spec("bb01" if card.card_type != "q4" else "thesis")
    if spec.layout == "lever_arm":
        card.motor = (0, -4.0)
    r = _run(spec, card.card_type, volts=0.5, n=10)
    assert r.completed
    writes = [c[1] for c in card.calls if c[0] == "write_analog"]
    assert writes[0] == (list(range(card.n_ao)), card.n_ao, [0.0] * card.n_ao)
    assert writes[-1] == (list(range(card.n_ao)), card.n_ao, [0.0] * card.n_ao)
    assert _all_zero(card)


@pytest.mark.parametrize("card", BB01_CARDS, indirect=True)
def test_the_amplifier_is_enabled_only_once_the_watchdog_is_armed(card):
    """Quanser's SRV02 models write 'Enable VoltPAQ-X2,X4' high to digital outputs 0-3 (the spec's
    amplifier_enable_lines): the bridge sets them as outputs and low at bring-up, high only after the
    watchdog is armed (with a disabling expiry state: low, or tristate on a Q8-series card), low before close."""
    card.motor = (0, -4.0)
    r = _run(load_spec("bb01"), card.card_type, n=10)
    assert r.completed
    names, calls = card.names(), card.calls
    assert ("set_digital_directions", (None, 0, [0, 1, 2, 3], 4)) in calls
    dig = [i for i, n in enumerate(names) if n == "write_digital"]
    levels = [calls[i][1][2] for i in dig]
    high = [i for i, lv in zip(dig, levels) if lv == [1, 1, 1, 1]]
    assert levels[0] == [0, 0, 0, 0] and levels[-1] == [0, 0, 0, 0] and len(high) == 1
    assert names.index("watchdog_start") < high[0] < names.index("task_read") and dig[-1] < names.index("close")
    want = 2 if card.q_series else 0                            # tristate (Q8 series) or low
    assert all(card.digital_expiry[k] == want for k in range(4)) and card.digital_out == {k: 0 for k in range(4)}


@pytest.mark.parametrize("card", ["q4"], indirect=True)
def test_no_watchdog_clear_at_shutdown_after_an_expiry(card):
    """hil.py: watchdog_clear 'restores the hardware to its state prior to the watchdog timer expiring'; the
    way out used to clear an expired watchdog to write 0 V. QUARC's terminate does not: the expiry has put
    the outputs to their 0 V states already, and the next open clears it."""
    card.script = lambda r, k: r.expire() if k == 8 else None
    r = _run(load_spec(), "q4", volts=5.0, n=30)
    assert r.stop_reason == "watchdog_expired"
    assert "watchdog_clear" not in card.names()[2:] and card.watchdog_expired and _all_zero(card)


def test_a_write_that_keeps_failing_leaves_the_watchdog_armed_to_expire(tmp_path):
    """Every write_analog failing from the 300th: the way out used to stop the watchdog and close the card
    with the last applied output still on. Now the watchdog stays armed and expires to its 0 V states,
    and the errors say so."""
    rig = FakeRig(watchdog_timing=True)
    install(rig)
    try:
        rig.fail["write_analog"] = range(300, 10 ** 6)
        r = _run(load_spec(), "q4", volts=5.0, n=600)
    finally:
        uninstall()
    assert r.stop_reason == "board_error"
    i_fail = [i for i, (n, _) in enumerate(rig.calls) if n == "write_analog"][300]
    assert "watchdog_stop" not in rig.names()[i_fail:]
    assert rig.expiries and _all_zero(rig) and rig.names()[-1] == "close"
    assert any("left armed to expire" in e for e in r.board_errors)


def test_every_driver_call_is_made_on_one_thread(tmp_path, capsys):
    """rig run opened the card and brought it up on the main thread, then ran the loop on another; Quanser
    documents no thread safety for a card handle. Now one thread, the supervisor's, makes every call."""
    rig = FakeRig()
    rig.motor = (0, -100.0)            # the thesis' wiring (Table 6.2), for the sign check's pulse
    install(rig)
    try:
        assert main(["rig", "run", "--board", "q4", "--duration", "0.05", "--no-log", "--ramp", "0",
                     "--deadline-ms", "1000"]) == 0
    finally:
        uninstall()
    assert len(rig.threads) == 1 and threading.get_ident() not in rig.threads
    assert "sign check passed" in capsys.readouterr().err


def test_a_call_from_another_thread_is_refused(fake_quanser):
    b = open_board("q4", load_spec())
    b.open()
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("e", _catch(b.read)))
    t.start()
    t.join()
    assert isinstance(box["e"], BoardError) and "thread" in str(box["e"])
    b.close()


def _catch(fn):
    try:
        fn()
    except BoardError as exc:
        return exc
    return None


# --- calibration is part of the safety case -----------------------------------------------------------
@pytest.mark.parametrize("base,field,value", [
    ("default", "motor.encoder_lines", 10000),          # the beam turns 104 deg while the log says 10.4
    ("default", "motor.gear_ratio", 1000.0),
    ("default", "motor.encoder_decoding", 1),
    ("default", "motor.max_speed_rad_s", 50.0),         # a larger credible encoder step per period
    ("default", "electronics.sensor_supply_V", 18.0),
    ("bb01", "motor.encoder_lines", 10240),             # the servo would turn 562 deg
])
def test_a_calibration_field_changed_needs_the_acknowledgement(tmp_path, capsys, base, field, value):
    overlay = tmp_path / "cal.toml"
    overlay.write_text(spec_to_toml({field: value}, base=base))
    rig = FakeRig.card("q4" if base == "default" else "q2_usb")
    install(rig)
    try:
        rc = main(["rig", "run", "--board", rig.card_type, "--spec", str(overlay), "--duration", "0.05",
                   "--reference", "0.05", "--no-log", "--skip-sign-check"])
    finally:
        uninstall()
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and field in err and "--accept-spec-limits" in err
    assert rig.calls == []                                   # refused before the card was opened


def test_the_built_in_rating_caps_board_times_gain_even_when_accepted(tmp_path, capsys):
    """An overlay raising the motor's rating, the amplifier's rail and the board limit, with
    --accept-spec-limits, wrote 10 V on the board (50 V at the motor through gain 5)."""
    overlay = tmp_path / "fifty.toml"
    overlay.write_text(spec_to_toml({"motor.rated_voltage_V": 50.0, "electronics.amplifier_max_V": 50.0,
                                     "electronics.board_command_limit_V": 10.0}))
    rig = FakeRig()
    install(rig)
    try:
        rc = main(["rig", "run", "--board", "q4", "--spec", str(overlay), "--accept-spec-limits", "--duration",
                   "0.05", "--no-log", "--skip-sign-check", "--controller", "constant:24"])
    finally:
        uninstall()
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "rated 24 V" in err and rig.calls == []


# --- the sign check -------------------------------------------------------------------------------------
@pytest.mark.parametrize("spec_name", ["thesis", "bb01"])
def test_the_virtual_board_passes_the_sign_check(spec_name):
    from ballbeam.hardware.signcheck import sign_check
    spec = load_spec(spec_name)
    dt = 1.0 / spec.sampling.control_rate_Hz
    b = open_board("virtual", spec, dt_s=dt, plant="nonlinear" if spec.layout == "direct" else "twin")
    b.open()
    try:
        sc = sign_check(b, spec, dt, LoopOptions(realtime=False))
        assert sc.ok and sc.net_rad > sc.needed_rad, sc
        assert b.is_open and b.board_V == 0.0            # left open, at 0 V, for the run that follows
    finally:
        b.close()


@pytest.mark.parametrize("base", ["default", "bb01"])
def test_a_polarity_the_wrong_way_round_fails_the_sign_check_in_one_line(tmp_path, capsys, base):
    """The virtual board is wired as the rig is built (the built-in spec's polarity): an overlay that flips
    motor_friction.polarity makes the bridge's calibration wrong for it, as it would on the rig."""
    spec = load_spec(base if base != "default" else None)
    overlay = tmp_path / "flip.toml"
    overlay.write_text(spec_to_toml({"motor_friction.polarity": -spec.motor_friction.polarity}, base=base))
    log = tmp_path / "never" / "run.csv"
    plant = "nonlinear" if spec.layout == "direct" else "twin"
    rc = main(["rig", "run", "--board", "virtual", "--spec", str(overlay), "--plant", plant, "--reference", "0.05",
               "--duration", "1", "--out", str(log.parent)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "motor_friction.polarity" in err[-1] and "sign check failed" in err[-1]
    assert not log.exists()
    assert main(["rig", "check", "--board", "virtual", "--spec", str(overlay), "--plant", plant,
                 "--samples", "3"]) == 2
    assert "motor_friction.polarity" in capsys.readouterr().err


@pytest.mark.parametrize("wiring,result", [(-100.0, "pass"), (+100.0, "mismatch"), (0.0, "no_motion")])
def test_the_sign_check_on_a_card(fake_quanser, wiring, result):
    """The thesis' rig on the fake Q4: wired as Table 6.2 says (positive board volts turn the beam the
    negative way) it passes, the other way round it is a mismatch, with the amplifier off no answer; the
    motor ends at 0 V with the board open and disarmed either way."""
    from ballbeam.hardware.signcheck import sign_check
    fake_quanser.motor = (0, wiring)
    spec = load_spec()
    b = open_board("q4", spec)
    b.open()
    try:
        sc = sign_check(b, spec, 1e-3, LoopOptions(deadline_s=1.0))     # a loaded test machine stalls
    finally:
        b.close()
    assert sc.result == result, sc
    assert _all_zero(fake_quanser) and fake_quanser.names()[-1] == "close"


# --- the fake refuses what a card would ------------------------------------------------------------------
def test_the_fake_refuses_what_a_card_would(fake_quanser):
    from array import array
    hil = HIL("q4", "0")
    for bad in (lambda: hil.write_analog(array("i", [0]), 1, array("d", [0.0])),       # channels not uint32
                lambda: hil.write_analog(array("I", [0]), 1, array("f", [0.0])),       # volts not double
                lambda: hil.write_analog(array("I", [0, 1]), 2, array("d", [0.0])),    # too short
                lambda: hil.write_analog(array("I", [4]), 1, array("d", [0.0])),       # a Q4 has outputs 0-3
                lambda: hil.read_encoder(array("I", [0]), 1, array("d", [0.0])),       # counts are int32
                lambda: hil.write_digital(array("I", [0]), 1, array("b", [1]))):      # not yet an output
        with pytest.raises(HILError):
            bad()
    task = hil.task_create_reader(10, array("I", [0]), 1, array("I", [3]), 1, None, 0, None, 0)
    hil.task_start(task, 0, 1000.0, HIL.INFINITE)
    hil.task_stop(task)
    assert hil.task_read(task, 1, array("d", [0.0]), array("i", [0]), None, None) == 0     # stopped: no sample
    hil.task_delete(task)
    with pytest.raises(HILError):
        hil.task_read(task, 1, array("d", [0.0]), array("i", [0]), None, None)
    hil.watchdog_clear()                                  # nothing to clear: nothing happens (hil.py)
    hil.close()
    with pytest.raises(HILError) as ei:
        hil.read_analog(array("I", [0]), 1, array("d", [0.0]))
    assert "not open" in ei.value.get_error_message()


def test_a_card_without_a_watchdog_clear_is_noted_not_fatal():
    """QUARC's start-up code lets -QERR_HIL_WATCHDOG_CLEAR (not supported by this card) pass, and nothing else."""
    rig = FakeRig(watchdog_supported=False)
    install(rig)
    try:
        b = open_board("q4", load_spec())
        b.open()
        assert any("watchdog_clear not supported" in n for n in b.notes)
        b.close()
        rig.watchdog_supported = True
        rig.fail["watchdog_clear"] = "always"             # any other error is fatal
        with pytest.raises(BoardError, match="watchdog_clear"):
            open_board("q4", load_spec()).open()
    finally:
        uninstall()
