"""hardware.tick.Ticker: the loop's period, one at a time (for the rig env).

The strongest check: a controller stepped by hand through a Ticker on the virtual rig is
run_loop's run of it, sample for sample and bit for bit (the same pacer, calibration, checks
and safety layer). Then the refusals before any side effect (hard limits, log path), the
trips (0 V at once), the stop request, the log, and the Q4 bring-up and way out over the
fake driver of the bridge's tests.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ballbeam.hardware.limits import LimitError
from ballbeam.hardware.loop import LOG_COLUMNS, LoopOptions, run_loop
from ballbeam.hardware.loop_types import LoopOptions
from ballbeam.hardware.tick import Ticker
from ballbeam.models.runlog import LogError, read_log
from ballbeam.twin.virtual import VirtualBoard

DT = 1e-3


class Recording(VirtualBoard):
    def open(self):
        self.writes = []
        super().open()

    def write(self, board_V):
        self.writes.append(board_V)
        return super().write(board_V)


def _ctrl(spec):
    from ballbeam.control.construct import ControllerOptions, build_controller
    return build_controller("4.6", spec, DT, ControllerOptions(spec.motor_voltage_limit_V, deadzone_comp="on"))[0]


def test_stepping_a_ticker_is_run_loop_bit_for_bit(spec):
    n = 1500
    ref = np.full(n, 0.15)
    loop = run_loop(VirtualBoard(spec, DT, plant="nonlinear", seed=5, noise_samples=n), _ctrl(spec), spec, ref,
                    options=LoopOptions(realtime=False, ramp_s=0.2, handle_signals=False))
    assert loop.completed
    ctrl = _ctrl(spec)
    ctrl.reset()
    t = Ticker(VirtualBoard(spec, DT, plant="nonlinear", seed=5, noise_samples=n), spec, DT,
               LoopOptions(realtime=False, ramp_s=0.2))
    t.start()
    xs, ths, sent = [], [], []
    for k in range(n):
        s = t.tick()
        assert s.ok and s.k == k
        xs.append(s.x_m)
        ths.append(s.theta_rad)
        sent.append(t.send(ctrl.step(s.x_m, s.theta_rad, ref[k]), ref[k]))
    assert t.close() == []
    np.testing.assert_array_equal(xs, loop.data["x"])
    np.testing.assert_array_equal(ths, loop.data["theta"])
    np.testing.assert_array_equal(sent, loop.data["board_V"])
    assert np.ptp(ths) > math.radians(0.3)         # the beam tilted to start the step (0.43 deg measured)


def test_hard_limits_and_log_path_are_refused_before_the_board_is_touched(spec, tmp_path):
    wide = spec.with_values({"electronics.board_command_limit_V": 6.0})
    b = Recording(spec, DT)
    with pytest.raises(LimitError, match="widens"):
        Ticker(b, wide, DT)
    assert b.plant is None                         # never opened
    existing = tmp_path / "run.csv"
    existing.write_text("t,u,x,theta\n")
    with pytest.raises(LogError):
        Ticker(b, spec, DT, LoopOptions(log_path=existing))
    assert b.plant is None and existing.read_text() == "t,u,x,theta\n"


def test_a_trip_writes_0_V_at_once_and_keeps_it(spec):
    b = Recording(spec, DT, plant="nonlinear", x0_m=0.3)
    t = Ticker(b, spec, DT, LoopOptions(realtime=False, ramp_s=0.0))
    t.start()
    s = t.tick()
    t.send(20.0)
    assert s.ok and b.writes[-1] != 0.0
    for _ in range(2000):                          # 20 V tilts the beam past its limit (or the ball to its end)
        s = t.tick()
        if not s.ok:
            break
        t.send(-20.0)
    assert t.tripped in ("ball_limit", "beam_limit") and b.writes[-1] == 0.0
    assert t.send(-20.0) == 0.0 and b.writes[-1] == 0.0          # and 0 V from then on
    t.close()


def test_a_stop_request_trips_at_the_next_period(spec):
    b = Recording(spec, DT, plant="nonlinear")
    t = Ticker(b, spec, DT, LoopOptions(realtime=False, ramp_s=0.0))
    t.start()
    t.tick()
    t.send(3.0)
    t.request_stop("terminated")
    assert b.writes[-1] != 0.0                      # the request itself touches nothing
    s = t.tick()
    assert not s.ok and t.tripped == "terminated" and b.writes[-1] == 0.0
    t.close()
    assert not b.is_open


def test_the_log_is_the_loops_format_with_its_stop_record(spec, tmp_path):
    log = tmp_path / "gym.csv"
    t = Ticker(Recording(spec, DT, plant="nonlinear"), spec, DT, LoopOptions(realtime=False, log_path=log))
    t.start()
    for k in range(50):
        s = t.tick()
        t.send(1.0, 0.1)
    t.close("completed")
    meta, data = read_log(log)
    assert len(data["t"]) == 50 and all(c in data for c in LOG_COLUMNS + ("flags",))
    np.testing.assert_allclose(data["t"], np.arange(50) * DT)
    assert np.all(data["reference"] == 0.1) and data["x"][-1] == s.x_m
    assert meta["run_end"]["stop_reason"] == "completed" and meta["run_end"]["samples"] == 50
    assert meta["limits_in_force"]["board_command_limit_V"] == 4.8


def test_q4_bring_up_watchdog_and_way_out_over_the_fake_driver(spec):
    sys.path.insert(0, str(Path(__file__).parent))
    from fake_quanser import FakeRig, install, uninstall

    from ballbeam.hardware.backends import open_board

    rig = FakeRig()
    install(rig)
    try:
        with pytest.raises(LimitError, match="watchdog"):      # no watchdog on a real board: refused
            Ticker(open_board("q4", spec), spec, DT, LoopOptions(watchdog_timeout_s=0.0))
        assert "open" not in rig.names()
        t = Ticker(open_board("q4", spec, use_hardware_clock=False), spec, DT, LoopOptions(deadline_s=0.5, ramp_s=0.0))
        t.start()
        names = rig.names()
        assert names.index("watchdog_start") > names.index("set_encoder_counts")   # armed last
        n0 = names.count("watchdog_reload")
        for _ in range(20):
            t.tick()
            t.send(5.0)
        assert rig.names().count("watchdog_reload") - n0 == 20
        assert any(abs(v) > 0.1 for v in rig.writes[-5:])
        assert t.close() == []
        names = rig.names()
        assert rig.writes[-1] == 0.0 and "watchdog_stop" in names and names[-1] == "close"
    finally:
        uninstall()


def test_bad_options_are_one_line_errors():
    with pytest.raises(ValueError, match="deadline_s"):
        LoopOptions(deadline_s=0.0)
    with pytest.raises(ValueError, match="ramp_s"):
        LoopOptions(ramp_s=math.nan)
    with pytest.raises(ValueError, match="encoder_sign"):
        LoopOptions(encoder_sign=2)
