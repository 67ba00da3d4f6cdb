"""The bridge end to end on the virtual rig: the twin's controller object, unchanged.

Short runs only (the 60 s figure is benchmarks/bench_rig_loop.py). Reference numbers:
App. F.3.1 (1 kHz loop), App. F.4.2 (4.8 V board limit).
"""

import math
import os
import signal
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ballbeam.control.presets import PRESETS, design
from ballbeam.control.runtime import make_controller
from ballbeam.hardware.loop import LoopOptions, LOG_COLUMNS, run_loop, run_scenario
from ballbeam.models.runlog import read_log
from ballbeam.hardware.safety import FLAG_STOPPED
from ballbeam.twin.virtual import VirtualBoard
from ballbeam.twin.scenario import Reference, Scenario
from ballbeam.twin.sim import simulate

sys.path.insert(0, str(Path(__file__).parent))
import warm  # noqa: E402

DT = 1e-3  # App. F.3.1


@pytest.fixture(scope="module")
def design_46(spec):
    return design(spec, PRESETS["4.6"], name="4.6")


def _ctrl(spec, d):
    return make_controller(d, DT, spec.motor_voltage_limit_V)


class Recording(VirtualBoard):
    def open(self):
        self.writes = []
        self.closed = False
        super().open()

    def write(self, board_V):
        self.writes.append(board_V)
        return super().write(board_V)

    def close(self):
        super().close()
        self.closed = True


@pytest.mark.parametrize("plant", ["nonlinear", "twin"])
def test_virtual_rig_reproduces_the_twin_run(spec, design_46, plant):
    """The same controller object on the virtual rig and in simulate() gives the same run
    (the loop advances the board's plant in its idle time, simulate() in the step: the same steps)."""
    T = 2.0
    n = int(T / DT)
    ctrl = _ctrl(spec, design_46)
    sim = simulate(spec, ctrl, Scenario(duration_s=T, reference=Reference(amplitude=0.2)), plant=plant, seed=3)
    b = VirtualBoard(spec, DT, plant=plant, seed=3, noise_samples=n)
    r = run_loop(b, ctrl, spec, reference_m=sim.data["reference"],
                 options=LoopOptions(realtime=False, ramp_s=0.0, handle_signals=False))
    assert r.completed and r.samples == n
    for col in ("x", "theta", "u", "command_V", "raw_counts", "raw_ai_V"):
        np.testing.assert_array_equal(r.data[col], sim.data[col], err_msg=col)
    # the board carries the wiring's polarity: its volts are the twin's with the sign flipped
    np.testing.assert_array_equal(r.data["board_V"], -sim.data["board_V"])
    assert np.max(np.abs(r.data["raw_counts"])) > 10   # it did move (29 counts with the Table 6.2 friction of issue 14)


class WhereAdvanced(VirtualBoard):
    """Counts the plant's advances made in the loop's idle time and those left to a read."""

    def open(self):
        super().open()
        self.in_idle = self.in_read = 0
        self.truths = []

    def between_samples(self):
        self.in_idle += self._owed
        super().between_samples()

    def read(self):
        self.in_read += self._owed
        out = super().read()
        self.truths.append(self.truth())
        return out


def test_the_loop_advances_the_plant_outside_the_sample(spec, design_46):
    """Every advance of a loop run happens in its idle time (none inside a read, which the
    computation time covers); the stepped tick, which has no idle hook, advances at the read;
    and the plant's true trajectory is the same either way."""
    from ballbeam.hardware.tick import Ticker

    n = 300
    ref = np.full(n, 0.1)
    a = WhereAdvanced(spec, DT, plant="twin", seed=2, noise_samples=n, theta0_rad=0.03)
    r = run_loop(a, _ctrl(spec, design_46), spec, reference_m=ref,
                 options=LoopOptions(realtime=False, ramp_s=0.0, handle_signals=False))
    assert r.completed and a.in_idle == n - 1 and a.in_read == 0
    b = WhereAdvanced(spec, DT, plant="twin", seed=2, noise_samples=n, theta0_rad=0.03)
    ctrl = _ctrl(spec, design_46)
    ctrl.reset()
    t = Ticker(b, spec, DT, LoopOptions(realtime=False, ramp_s=0.0))
    t.start()
    for k in range(n):
        smp = t.tick()
        t.send(ctrl.step(smp.x_m, smp.theta_rad, ref[k]), ref[k])
    t.stop()
    assert b.in_idle == 0 and b.in_read == n - 1
    np.testing.assert_array_equal(np.array(a.truths), np.array(b.truths))
    assert abs(a.truths[-1][0] - a.truths[0][0]) > 1e-3     # the ball did roll


def test_realtime_run_logs_every_sample(spec, design_46, tmp_path):
    log = tmp_path / "run.csv"
    b = Recording(spec, DT, plant="nonlinear")
    sc = Scenario(duration_s=0.3, reference=Reference(amplitude=0.1))
    r = run_scenario(b, _ctrl(spec, design_46), spec, sc,
                     options=LoopOptions(log_path=log, meta={"controller": design_46.to_json()}, handle_signals=False))
    assert r.completed and r.samples == 300
    assert r.pacing == "monotonic"
    # paced in real time: never faster than the clock (on a loaded machine, late ticks are skipped)
    assert r.period_mean_us >= 0.98 * DT * 1e6 and r.wall_time_s >= 0.29
    assert r.computation_p50_us > 0 and r.period_jitter_p99_us >= 0
    meta, data = read_log(log)
    assert len(data["t"]) == 300
    for c in LOG_COLUMNS + ("flags",):
        assert c in data
    assert any(c.startswith("est_") for c in data)
    for key in ("controller", "board", "software", "spec", "spec_values", "calibration", "safety", "dt_s"):
        assert key in meta
    assert meta["board"]["name"] == "virtual"
    np.testing.assert_allclose(data["board_V"], r.data["board_V"])
    assert b.writes[-1] == 0.0 and b.closed
    s = r.summary()
    for key in ("samples", "overruns", "period_jitter_p99_us", "stop_reason", "settling_time_2_s", "rms_voltage_V"):
        assert key in s


def test_dry_run_writes_zero_and_runs_the_controller(spec, design_46):
    b = Recording(spec, DT, plant="nonlinear", x0_m=0.1)
    r = run_loop(b, _ctrl(spec, design_46), spec, reference_m=np.full(200, 0.0),
                 options=LoopOptions(dry_run=True, realtime=False, handle_signals=False))
    assert r.completed and r.dry_run
    assert all(v == 0.0 for v in b.writes)
    assert np.max(np.abs(r.data["command_V"])) > 0.1


class Scripted:
    """A controller that does something odd at one sample."""

    dt_s, voltage_limit_V = DT, 24.0

    def __init__(self, at, action):
        self.at, self.action = at, action

    def reset(self):
        self.k = 0

    def step(self, x_m, theta_rad, reference_m):
        k = self.k
        self.k += 1
        if k == self.at:
            out = self.action()
            if out is not None:
                return out
        return 0.5

    def estimate(self):
        return {"k": float(self.k)}


class RealRecording(Recording):
    """The virtual rig posing as a real board: deadlines are fatal, missed ticks skipped."""

    real_hardware = True


def _run_fault(spec, ctrl, tmp_path, board_cls=None, **kw):
    log = tmp_path / "fault.csv"
    b = (board_cls or Recording)(spec, DT, plant="nonlinear")
    r = run_loop(b, ctrl, spec, reference_m=np.zeros(300), options=LoopOptions(log_path=log, **kw))
    assert b.writes[-1] == 0.0 and b.closed
    _, data = read_log(log)
    assert len(data["t"]) == r.samples
    if int(data["flags"][-1]) & FLAG_STOPPED:   # a stop the loop saw logs its 0 V sample
        assert data["board_V"][-1] == 0.0
    return r, data


def test_controller_exception_stops_with_zero(spec, tmp_path):
    def boom():
        raise RuntimeError("observer diverged")
    r, data = _run_fault(spec, Scripted(50, boom), tmp_path, realtime=False, handle_signals=False)
    assert r.stop_reason == "controller_error" and "observer diverged" in r.stop_detail
    assert r.samples == 51 and int(data["flags"][-1]) & FLAG_STOPPED


class FailsBetweenSamples(Scripted):
    """A controller whose idle-time work (between_samples, as the MPC's solve) fails once."""

    def between_samples(self):
        if self.k == self.at:
            raise RuntimeError("solver crashed")


def test_controller_idle_exception_stops_with_zero(spec, tmp_path):
    r, data = _run_fault(spec, FailsBetweenSamples(50, lambda: None), tmp_path, realtime=False, handle_signals=False)
    assert r.stop_reason == "controller_error" and "solver crashed" in r.stop_detail
    # the failure comes after sample 49's output; sample 50 is read and written at 0 V, then the loop ends
    assert r.samples == 51 and data["board_V"][-1] == 0.0 and data["board_V"][-2] != 0.0


def test_nan_command_stops_with_zero(spec, tmp_path):
    r, _ = _run_fault(spec, Scripted(40, lambda: math.nan), tmp_path, realtime=False, handle_signals=False)
    assert r.stop_reason == "nonfinite_command" and r.samples == 41


def test_ctrl_c_stops_with_zero(spec, tmp_path):
    def interrupt():
        raise KeyboardInterrupt
    r, _ = _run_fault(spec, Scripted(30, interrupt), tmp_path, realtime=False, handle_signals=False)
    assert r.stop_reason == "interrupted"


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or sys.platform.startswith("win"), reason="POSIX signal delivery")
def test_sigterm_stops_with_zero(spec, tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    r, _ = _run_fault(spec, Scripted(60, lambda: os.kill(os.getpid(), signal.SIGTERM)), tmp_path, realtime=True)
    assert r.stop_reason == "terminated"
    # the loop runs on a worker thread; the main thread's handler runs within a GIL switch
    # interval (5 ms) and the loop stops at its next sample: paced at 1 kHz, a handful of samples
    # on (unpaced, a loaded machine could finish all 300 before the handler ran)
    assert 60 < r.samples < 300 and r.data["board_V"][-1] == 0.0
    assert signal.getsignal(signal.SIGTERM) == before   # the handler is restored


class FakeClock:
    """A clock that moves 1 us per reading and by whatever sleep asks; a stall moves it more."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        self.t += 1e-6
        return self.t

    def sleep(self, s):
        self.t += s


def test_missed_deadline_stops_with_zero(spec, tmp_path):
    clk = FakeClock()

    def stall():
        clk.t += 0.05   # the controller takes 50 ms once

    r, data = _run_fault(spec, Scripted(100, stall), tmp_path, board_cls=RealRecording, realtime=True, clock=clk,
                         sleep=clk.sleep, deadline_s=0.02, handle_signals=False)
    assert r.stop_reason == "deadline_missed"
    assert r.samples == 102        # the stalled sample, then the late one that stops
    assert r.overruns >= 1


def test_missed_deadline_on_a_virtual_board_is_counted_and_no_tick_skipped(spec, tmp_path):
    clk = FakeClock()

    def stall():
        clk.t += 0.05   # the controller takes 50 ms once

    r, data = _run_fault(spec, Scripted(100, stall), tmp_path, realtime=True, clock=clk, sleep=clk.sleep,
                         deadline_s=0.02, handle_signals=False)
    assert r.completed and r.samples == 300 and len(data["t"]) == 300
    # after the 50 ms stall the loop serves the 50 owed ticks back to back: those served more
    # than 20 ms late are the misses (samples 101..130, 50 - 20 = 30 of them), none skipped
    assert r.deadline_misses == 30
    assert r.overruns >= r.deadline_misses


def test_fake_clock_paced_run_has_no_overruns(spec):
    clk = FakeClock()
    b = Recording(spec, DT, plant="nonlinear")
    r = run_loop(b, Scripted(-1, lambda: None), spec, reference_m=np.zeros(500),
                 options=LoopOptions(clock=clk, sleep=clk.sleep, handle_signals=False))
    assert r.completed and r.overruns == 0
    assert r.period_jitter_p99_us < 5.0


def test_short_overrun_is_counted_not_fatal(spec):
    clk = FakeClock()
    ctrl = Scripted(100, lambda: setattr(clk, "t", clk.t + 0.003))   # one 3 ms hiccup
    r = run_loop(Recording(spec, DT, plant="nonlinear"), ctrl, spec, reference_m=np.zeros(300),
                 options=LoopOptions(clock=clk, sleep=clk.sleep, handle_signals=False))
    assert r.completed and r.samples == 300
    assert r.overruns >= 1


def test_ball_leaving_stops_with_zero(spec, tmp_path):
    """Tilt the beam and keep it there: the ball rolls to the end, the run stops (Table 3.1)."""
    class Tilt(Scripted):
        def step(self, x_m, theta_rad, reference_m):
            return 30.0 * (0.15 - theta_rad)   # hold about 8.6 deg
    log = tmp_path / "leave.csv"
    b = Recording(spec, DT, plant="nonlinear")
    r = run_loop(b, Tilt(-1, None), spec, reference_m=np.zeros(3000),
                 options=LoopOptions(log_path=log, realtime=False, handle_signals=False))
    assert r.stop_reason == "ball_limit"
    assert b.writes[-1] == 0.0
    assert np.all(np.abs(r.data["board_V"]) <= 4.8)


@warm.GROUP
@pytest.mark.skipif(sys.platform.startswith("win"), reason="SIGKILL")
def test_killed_run_leaves_a_readable_log(tmp_path):
    """A run killed mid-way (SIGKILL: no cleanup at all) leaves a log up to the last 0.1 s."""
    log = tmp_path / "killed.csv"
    script = textwrap.dedent(f"""
        import numpy as np
        from ballbeam.models.spec import load_spec
        from ballbeam.control.presets import PRESETS, design
        from ballbeam.control.runtime import make_controller
        from ballbeam.twin.virtual import VirtualBoard
        from ballbeam.hardware.loop import LoopOptions, run_loop
        spec = load_spec()
        c = make_controller(design(spec, PRESETS["4.6"]), 1e-3, 24.0)
        run_loop(VirtualBoard(spec, 1e-3, plant="nonlinear"), c, spec, reference_m=np.zeros(20000),
                 options=LoopOptions(log_path={str(log)!r}))
    """)
    p = warm.start(script, tmp_path)        # a child forked from a warm Python (tests/warm.py)
    try:
        t0 = time.monotonic()
        rows = 0
        while time.monotonic() - t0 < 30:
            time.sleep(0.05)
            if log.exists():
                rows = log.read_text().count("\n") - 1   # the header is line 1
                if rows > 400:
                    break
        assert rows > 400, "the run did not start"
        time.sleep(0.3)
        p.kill()
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    meta, data = read_log(log)
    assert len(data["t"]) >= 400 + 100        # at least what was there before, plus 0.3 s less a flush
    np.testing.assert_allclose(np.diff(data["t"]), DT)
    assert meta["run_end"] is None            # killed: no stop record, unlike a run that stopped
    import csv
    with open(log, newline="") as fh:         # plain CSV, header on line 1
        head = next(csv.reader(fh))
    assert head[:3] == ["t", "reference", "e"]
