"""The fake driver's fault matrix, and what the fake Q4 refuses as the card does.

Each fault runs the loop on the fake Q4 (tests/fake_quanser.py) and checks the way out: the
stop reason, nothing written beyond +-4.8 V, 0 V the last write to the motor output, the
card closed last, the log whole with its stop record. The refusals check that the backend
brings the card up as a Q4 needs (expiry states for every output, digital tristate, 4X,
the watchdog cleared after a crash), so that a backend that skipped a step fails here.
"""

from __future__ import annotations

import math
import sys
from array import array
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fake_quanser import HIL, FakeRig, HILError, fake_quanser, install, uninstall  # noqa: E402,F401

from ballbeam.hardware.backends import open_board
from ballbeam.hardware.board import BoardError  # noqa: E402
from ballbeam.hardware.loop import LoopOptions, run_loop  # noqa: E402
from ballbeam.models.runlog import read_log  # noqa: E402

DT = 1e-3
ENC, AI, AO = 3, 0, 0
LIMIT_V = 4.8   # App. F.4.2


class Hold:
    dt_s, voltage_limit_V = DT, 24.0

    def __init__(self, volts=50.0):   # asks for far more than the limit: clipped to 4.8 V
        self.volts = volts

    def reset(self):
        pass

    def step(self, x_m, theta_rad, reference_m):
        return self.volts

    def estimate(self):
        return {}


def _run(spec, tmp_path, n=200, **kw):
    log = tmp_path / "f.csv"
    r = run_loop(open_board("q4", spec), Hold(), spec, np.zeros(n),
                 options=LoopOptions(log_path=log, ramp_s=0.0, handle_signals=False, **kw))
    return r, log


def _safe_end(rig, r, log):
    assert rig.writes and all(abs(v) <= LIMIT_V for v in rig.writes)
    # every output at 0 V at the end: the last write, or an expired watchdog's expiry state
    assert all(v == 0.0 for v in rig.analog_out.values()) and set(rig.analog_out) == set(range(rig.n_ao))
    if not rig.watchdog_expired:
        assert rig.writes[-1] == 0.0
    assert rig.names()[-1] == "close" and not rig.is_open
    meta, data = read_log(log)
    assert len(data["t"]) == r.samples
    assert meta["run_end"]["stop_reason"] == r.stop_reason


class Boom(Exception):
    """Not an HILError: a driver that raises something else."""


FAULTS = {
    "read_error": (lambda rig: rig.fail.__setitem__("task_read", {50}), "board_error"),
    "write_error": (lambda rig: rig.fail.__setitem__("write_analog", {60}), "board_error"),
    "nan_reading": (lambda rig: setattr(rig, "script", lambda r, k: r.analog_in.__setitem__(AI, math.nan if k >= 40 else 4.5)),
                    "nonfinite_measurement"),
    "sensor_out_of_range": (lambda rig: setattr(rig, "script", lambda r, k: r.analog_in.__setitem__(AI, 9.5 if k >= 40 else 4.5)),
                            "ball_limit"),
    "encoder_jump": (lambda rig: setattr(rig, "script", lambda r, k: r.encoder.__setitem__(ENC, 80000 if k >= 40 else 0)),
                     "encoder_jump"),
    "slow_read": (lambda rig: (setattr(rig, "pace", True), rig.stall.__setitem__(40, 0.03)), "deadline_missed"),
    "watchdog_expiry": (lambda rig: setattr(rig, "script", lambda r, k: r.expire() if k == 40 else None),
                        "watchdog_expired"),
    "python_exception_in_read": (lambda rig: rig.raise_on.__setitem__("task_read", (40, Boom("driver bug"))),
                                 "board_error"),
    "python_exception_in_write": (lambda rig: rig.raise_on.__setitem__("write_analog", (40, RuntimeError("usb"))),
                                  "board_error"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_ends_at_zero_volts_with_the_board_closed(spec, fake_quanser, tmp_path, fault):
    setup, reason = FAULTS[fault]
    setup(fake_quanser)
    r, log = _run(spec, tmp_path)
    assert r.stop_reason == reason, r.stop_detail
    assert "\n" not in r.stop_detail
    _safe_end(fake_quanser, r, log)


@pytest.mark.parametrize("where", ["open", "task_start", "set_encoder_counts", "watchdog_start"])
def test_start_failure_is_one_board_error_and_the_card_is_closed(spec, fake_quanser, tmp_path, where):
    fake_quanser.fail[where] = "always"
    log = tmp_path / "s.csv"
    if where == "task_start":   # a refused hardware clock falls back to the monotonic clock
        r, log = _run(spec, tmp_path, n=20)
        assert r.completed and r.pacing == "monotonic" and "task_delete" in fake_quanser.names()
        _safe_end(fake_quanser, r, log)
        return
    with pytest.raises(BoardError) as e:
        _run(spec, tmp_path, n=20)
    assert "\n" not in str(e.value) and where.split("_")[0] in str(e.value)
    assert set(fake_quanser.writes) <= {0.0}
    if where != "open":
        assert fake_quanser.names()[-1] == "close" and not fake_quanser.is_open
        meta, _ = read_log(log) if log.exists() else ({"run_end": {"stop_reason": "not_started"}}, None)
        assert meta["run_end"]["stop_reason"] == "not_started"


def test_close_error_is_reported(spec, fake_quanser, tmp_path, capsys):
    fake_quanser.fail["close"] = "always"
    r, log = _run(spec, tmp_path, n=20)
    assert r.completed and any("close" in e for e in r.board_errors)
    assert fake_quanser.writes[-1] == 0.0


def test_close_error_is_a_nonzero_exit(fake_quanser, tmp_path, capsys):
    from ballbeam.tools.cli import main
    fake_quanser.fail["close"] = "always"
    rc = main(["rig", "run", "--board", "q4", "--duration", "0.05", "--out", str(tmp_path / "c"),
               "--skip-sign-check"])
    err = capsys.readouterr().err
    assert rc == 1 and "close" in err and "Traceback" not in err


def test_check_close_error_is_one_line_exit_2(fake_quanser, capsys):
    from ballbeam.tools.cli import main
    fake_quanser.fail["close"] = "always"
    rc = main(["rig", "check", "--board", "q4", "--samples", "3", "--skip-sign-check"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "clos" in err and "\n" not in err


def test_an_expired_watchdog_from_a_crash_is_cleared_at_open(spec, fake_quanser, tmp_path):
    rig = fake_quanser
    rig.analog_expiry = {c: 0.0 for c in range(4)}
    rig.expire()                       # the last process died with the watchdog running
    r, log = _run(spec, tmp_path, n=20)
    assert r.completed
    assert rig.names()[:2] == ["open", "watchdog_clear"]


def test_expiry_states_survive_close_and_reopen(spec, fake_quanser, tmp_path):
    r, log = _run(spec, tmp_path, n=10)
    assert fake_quanser.analog_expiry == {0: 0.0, 1: 0.0, 2: 0.0, 3: 0.0}
    hil = HIL("q4", "0")
    hil.close()
    assert fake_quanser.analog_expiry == {0: 0.0, 1: 0.0, 2: 0.0, 3: 0.0}


def test_the_fake_q4_refuses_a_partial_expiry_state(fake_quanser):
    hil = HIL("q4", "0")
    with pytest.raises(HILError) as e:
        hil.watchdog_set_analog_expiration_state(array("I", [0]), 1, array("d", [0.0]))
    assert "every analog output" in e.value.get_error_message()
    hil.watchdog_set_analog_expiration_state(array("I", range(4)), 4, array("d", [0.0] * 4))
    with pytest.raises(HILError) as e:                       # digital outputs not configured
        hil.watchdog_start(0.1)
    assert "tristate" in e.value.get_error_message()
    hil.close()


def test_the_fake_q4_without_4x_reads_a_quarter_of_the_counts(fake_quanser):
    fake_quanser.encoder[ENC] = 4000
    hil = HIL("q4", "0")
    buf = array("i", [0])
    hil.read_encoder(array("I", [ENC]), 1, buf)
    assert buf[0] == 1000                          # power-up X1: 4X counts / 4
    hil.close()


def test_the_backend_sets_4x_so_the_calibration_holds(spec, fake_quanser):
    fake_quanser.encoder[ENC] = 4000
    b = open_board("q4", spec)
    with b:
        counts, _ = b.read()
    assert counts == 4000


def test_watchdog_expires_on_its_own_when_the_loop_stalls(spec, tmp_path):
    rig = FakeRig(watchdog_timing=True, pace=True)
    rig.stall = {40: 0.15}             # longer than the 100 ms timeout
    install(rig)
    try:
        r, log = _run(spec, tmp_path, n=200, deadline_s=1.0)
    finally:
        uninstall()
    assert r.stop_reason == "watchdog_expired"
    assert rig.expiries and all(v == 0.0 for v in rig.expiries[0].values()) and len(rig.expiries[0]) == 4
    assert all(v == 0.0 for v in rig.analog_out.values()) and rig.names()[-1] == "close"
    assert "watchdog_clear" not in rig.names()[2:]       # the expiry is left for the next open to clear
