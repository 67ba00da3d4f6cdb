"""The Quanser HIL backend against a fake ``quanser.hardware`` that records every call.

It checks that the backend calls the API as Quanser documents it (0-based channels from
the spec's 1-based terminal-board numbers, App. F.4.1: encoder 4, analog input 1, analog
output 1), and that every fault ends with 0 V written, the board closed and the log intact.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import HIL, FakeRig, HILError, fake_quanser, install, uninstall  # noqa: E402,F401

from ballbeam.hardware.backends import open_board
from ballbeam.hardware.board import BoardError  # noqa: E402
from ballbeam.hardware.limits import LimitError  # noqa: E402
from ballbeam.hardware.loop import LoopOptions, run_loop  # noqa: E402
from ballbeam.hardware.quanser import INSTALL_HINT  # noqa: E402
from ballbeam.models.runlog import read_log  # noqa: E402

DT = 1e-3           # App. F.3.1: 1 kHz
ENC, AI, AO = 3, 0, 0   # App. F.4.1 channels 4, 1, 1 on the terminal board, 0-based in the API


class Hold:
    """A controller asking for a steady motor voltage (model sign)."""

    dt_s, voltage_limit_V = DT, 24.0

    def __init__(self, volts=5.0, fail_at=None, exc=None):
        self.volts, self.fail_at, self.exc = volts, fail_at, exc

    def reset(self):
        self.k = 0

    def step(self, x_m, theta_rad, reference_m):
        k = self.k
        self.k += 1
        if k == self.fail_at:
            raise self.exc
        return self.volts

    def estimate(self):
        return {"k": float(self.k)}


def _run(spec, rig, tmp_path, n=100, ctrl=None, **kw):
    board = open_board("q4", spec)
    log = tmp_path / "q4.csv"
    r = run_loop(board, ctrl or Hold(), spec, reference_m=np.zeros(n),
                 options=LoopOptions(log_path=log, ramp_s=0.0, handle_signals=False, **kw))
    return r, log


def _assert_safe_end(rig, r, log):
    """Every output is at 0 V at the end (the last write, or an expired watchdog's expiry state), the
    card is closed last, the log is whole."""
    assert all(v == 0.0 for v in rig.analog_out.values()) and set(rig.analog_out) == set(range(rig.n_ao))
    assert rig.names()[-1] == "close" and rig.closed == 1 and not rig.is_open
    if not rig.watchdog_expired:
        assert rig.writes[-1] == 0.0
        last_write = max(i for i, (nm, _) in enumerate(rig.calls) if nm == "write_analog")
        chans, _, volts = rig.calls[last_write][1]
        assert AO in chans and all(v == 0.0 for v in volts)
    _, data = read_log(log)
    assert len(data["t"]) == r.samples


def test_missing_api_is_one_line_on_how_to_install(spec):
    uninstall()
    board = open_board("q4", spec)
    with pytest.raises(BoardError) as e:
        board.open()
    msg = str(e.value)
    assert msg == INSTALL_HINT and "\n" not in msg
    assert "pip install" in msg and "quanser" in msg.lower() and "QUARC" in msg


def test_calls_the_api_as_documented(spec, fake_quanser, tmp_path):
    rig = fake_quanser
    n = 50
    r, log = _run(spec, rig, tmp_path, n=n)
    assert r.completed and r.samples == n
    names = rig.names()
    calls = rig.calls
    # the bring-up of QUARC's generated code (docs/rig.md): open, clear the watchdog (nothing to
    # clear: nothing happens), +-10 V output ranges, 0 V on EVERY output, 4X quadrature
    assert names[:5] == ["open", "watchdog_clear", "set_analog_output_ranges", "write_analog",
                         "set_encoder_quadrature_mode"]
    assert calls[0] == ("open", ("q4", "0"))
    assert calls[2][1] == ([0, 1, 2, 3], 4, [-10.0] * 4, [10.0] * 4) and rig.ao_ranges[AO] == (-10.0, 10.0)
    assert calls[3] == ("write_analog", ([0, 1, 2, 3], 4, [0.0] * 4))
    assert calls[4][1] == ([ENC], 1, [4]) and rig.encoder_mode[ENC].name == "X4"
    # the encoder set to its zero count (0 on the thesis' rig) before the task starts
    assert ("set_encoder_counts", ([ENC], 1, [0])) in calls
    assert names.index("set_encoder_counts") < names.index("task_start")
    # the watchdog: 0 V on expiry on all four outputs, every digital output tristate, then started
    # with the 100 ms timeout, reloaded every period
    i_exp = names.index("watchdog_set_analog_expiration_state")
    assert calls[i_exp][1] == ([0, 1, 2, 3], 4, [0.0] * 4)
    i_dig = names.index("watchdog_set_digital_expiration_state")
    assert calls[i_dig][1] == (list(range(16)), 16, [2] * 16)
    assert i_exp < i_dig < names.index("watchdog_start") and calls[names.index("watchdog_start")][1] == (0.1,)
    assert names.count("watchdog_reload") == n
    # a hardware-clocked reader task on the rig's two inputs paces the loop
    tcr = calls[names.index("task_create_reader")][1]
    assert tcr == (1000, [AI], 1, [ENC], 1, None, 0, None, 0)
    ts = calls[names.index("task_start")][1]
    assert int(ts[1]) == 0 and ts[1].name == "HARDWARE_CLOCK_0" and ts[2] == 1000.0 and ts[3] == HIL.INFINITE
    reads = [c for c in calls if c[0] == "task_read"]
    assert len(reads) == n and all(c[1][1] == 1 for c in reads)
    assert r.pacing == "hardware_clock" and r.watchdog
    # while running, only the motor output is written, within +-4.8 V (App. F.4.2); 5 V at the motor is
    # -1 V at the board; the other outputs only ever get 0 V (bring-up and exit)
    first_read, last_read = names.index("task_read"), len(names) - 1 - names[::-1].index("task_read")
    assert {tuple(c[1][0]) for c in calls[first_read:last_read] if c[0] == "write_analog"} == {(AO,)}
    assert all(v == 0.0 for c in calls if c[0] == "write_analog" and c[1][0] != [AO] for v in c[1][2])
    assert all(abs(v) <= 4.8 for v in rig.writes)
    assert -1.0 in [round(v, 12) for v in rig.writes]
    # the way out: task stopped and deleted, 0 V on every output, watchdog stopped (after the 0 V), close;
    # no watchdog_clear at the end
    tail = names[names.index("task_stop"):]
    assert tail[:2] == ["task_stop", "task_delete"]
    i_zero = names.index("write_analog", names.index("task_delete"))
    assert calls[i_zero][1] == ([0, 1, 2, 3], 4, [0.0] * 4) and i_zero < names.index("watchdog_stop")
    assert "watchdog_clear" not in tail
    _assert_safe_end(rig, r, log)
    meta, _ = read_log(log)
    assert meta["board"]["card_type"] == "q4" and meta["pacing_requested"] == "hardware_clock"


def test_card_type_id_and_channels_are_selectable(spec, fake_quanser, tmp_path):
    spec2 = spec.with_values({"electronics.encoder_channel": 2, "electronics.position_input_channel": 3,
                              "electronics.motor_output_channel": 2})
    rig = FakeRig.card("q8_usb")
    install(rig)
    fake_quanser = rig
    board = open_board("q8_usb", spec2, card_id="1")
    run_loop(board, Hold(), spec2, reference_m=np.zeros(10), options=LoopOptions(ramp_s=0.0, handle_signals=False))
    calls = fake_quanser.calls
    assert calls[0] == ("open", ("q8_usb", "1"))
    tcr = calls[fake_quanser.names().index("task_create_reader")][1]
    assert tcr[1] == [2] and tcr[3] == [1]
    assert {tuple(c[1][0]) for c in calls if c[0] == "write_analog"} == {(1,), tuple(range(8))}


def test_falls_back_to_the_monotonic_clock(spec, tmp_path):
    rig = FakeRig(hardware_clock_supported=False)
    install(rig)
    try:
        r, log = _run(spec, rig, tmp_path, n=30)
    finally:
        uninstall()
    assert r.completed and r.pacing == "monotonic" and r.watchdog
    assert rig.names().count("read_encoder") == 30 and rig.names().count("read_analog") == 30
    assert "task_start" not in rig.names()
    _assert_safe_end(rig, r, log)
    assert any("hardware-clocked" in note for note in r.board["notes"])


def test_a_watchdog_that_cannot_be_armed_stops_the_run_before_it_starts(spec, tmp_path):
    rig = FakeRig(watchdog_supported=False)
    install(rig)
    try:
        with pytest.raises(BoardError, match="watchdog"):
            _run(spec, rig, tmp_path, n=30)
        assert rig.writes and set(rig.writes) == {0.0} and rig.names()[-1] == "close"
        # the opt-out needs the acknowledgement
        n_calls = len(rig.calls)
        with pytest.raises(LimitError, match="accept-spec-limits"):
            _run(spec, rig, tmp_path / "b", n=30, watchdog_timeout_s=0.0)
        assert len(rig.calls) == n_calls           # refused before the board was touched
        rig.closed = 0
        r, log = _run(spec, rig, tmp_path / "c", n=30, watchdog_timeout_s=0.0, accept_spec_limits=True)
    finally:
        uninstall()
    assert r.completed and not r.watchdog
    _assert_safe_end(rig, r, log)


FAULTS = {
    # name: (setup(rig), controller, expected stop reason)
    "nan_reading": (lambda rig: setattr(rig, "script", lambda r, k: r.analog_in.__setitem__(AI, math.nan if k >= 20 else 4.5)),
                    None, "nonfinite_measurement"),
    "sensor_out_of_range": (lambda rig: setattr(rig, "script", lambda r, k: r.analog_in.__setitem__(AI, 0.0 if k >= 20 else 4.5)),
                            None, "ball_limit"),
    "encoder_jump": (lambda rig: setattr(rig, "script", lambda r, k: r.encoder.__setitem__(ENC, 50000 if k >= 20 else 0)),
                     None, "encoder_jump"),
    "beam_limit": (lambda rig: setattr(rig, "script", lambda r, k: r.encoder.__setitem__(ENC, 400 * k)),  # 400 counts/ms
                   None, "beam_limit"),
    "controller_exception": (lambda rig: None, Hold(fail_at=20, exc=ZeroDivisionError("gain")), "controller_error"),
    "hil_error_on_read": (lambda rig: rig.fail.__setitem__("task_read", {20}), None, "board_error"),
    "hil_error_on_write": (lambda rig: rig.fail.__setitem__("write_analog", {20}), None, "board_error"),
    "ctrl_c": (lambda rig: rig.raise_on.__setitem__("task_read", (20, KeyboardInterrupt())), None, "interrupted"),
    "missed_deadline": (lambda rig: (setattr(rig, "pace", True), rig.stall.__setitem__(20, 0.05)), None,
                        "deadline_missed"),
    "watchdog_expired": (lambda rig: setattr(rig, "script", lambda r, k: r.expire() if k == 20 else None),
                         None, "watchdog_expired"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_every_fault_ends_with_zero_volts_and_the_board_closed(spec, fake_quanser, tmp_path, fault):
    setup, ctrl, reason = FAULTS[fault]
    rig = fake_quanser
    setup(rig)
    r, log = _run(spec, rig, tmp_path, n=200, ctrl=ctrl)
    assert r.stop_reason == reason, r.stop_detail
    assert r.samples < 200
    _assert_safe_end(rig, r, log)
    if fault == "watchdog_expired":   # the expiry put the outputs to 0 V; the way out does not clear it
        names = rig.names()
        assert "watchdog_clear" not in names[2:] and rig.watchdog_expired


def test_board_that_cannot_be_written_is_still_closed(spec, fake_quanser, tmp_path):
    rig = fake_quanser
    rig.fail["write_analog"] = set(range(5, 10**6))   # from the 6th write on, every write fails
    r, log = _run(spec, rig, tmp_path, n=100)
    assert r.stop_reason == "board_error"
    assert r.board_errors                      # the failed 0 V writes are reported
    assert rig.names()[-1] == "close" and rig.closed == 1
    _, data = read_log(log)
    assert len(data["t"]) == r.samples


def test_open_failure_is_a_board_error(spec, fake_quanser):
    fake_quanser.fail["open"] = "always"
    with pytest.raises(BoardError, match="cannot open"):
        run_loop(open_board("q4", spec), Hold(), spec, reference_m=np.zeros(5),
                 options=LoopOptions(handle_signals=False))


def test_dry_run_writes_only_zero(spec, fake_quanser, tmp_path):
    r, log = _run(spec, fake_quanser, tmp_path, n=50, dry_run=True)
    assert r.completed and all(v == 0.0 for v in fake_quanser.writes)
    assert np.all(r.data["command_V"] == 5.0)


def test_check_reads_every_channel(spec, fake_quanser, capsys):
    from ballbeam.tools.cli import main
    fake_quanser.analog_in.update({0: 4.5, 1: 1.0, 2: 2.0, 3: 3.0})
    fake_quanser.encoder.update({3: 1234})
    rc = main(["rig", "check", "--board", "q4", "--samples", "5", "--json", "--skip-sign-check"])
    import json
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(rep["analog_V"]) == {"1", "2", "3", "4"} and set(rep["encoder_counts"]) == {"1", "2", "3", "4"}
    assert rep["analog_V"]["2"]["mean"] == 1.0 and rep["encoder_counts"]["4"]["mean"] == 1234
    assert rep["x_m"] == pytest.approx(0.0) and rep["motor_output_V"] == 0.0
    assert fake_quanser.writes[-1] == 0.0 and fake_quanser.names()[-1] == "close"
