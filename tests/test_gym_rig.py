"""ballbeam/BallBeamRig-v0 over the virtual board (issue 16): checker, soft start, pacing, safety stop, 0 V at close."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

import ballbeam.gym as bg  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import warm  # noqa: E402


def _make(**kw):
    return gym.make(bg.RIG_ENV_ID, board="virtual", **kw)


def test_check_env_passes_on_the_virtual_board():
    from gymnasium.utils.env_checker import check_env
    env = _make(duration_s=0.5).unwrapped
    check_env(env, skip_render_check=True)
    env.close()


def test_reset_levels_through_the_soft_start_and_settles():
    env = _make(x0_range_m=0.1)
    obs, info = env.reset(seed=2)
    assert info["level"] and info["settled"]
    sl = env.unwrapped.link.safety
    assert sl.n_sent >= sl._ramp_n > 0             # the ramp ran to its end while levelling
    assert abs(info["theta_true_rad"]) < np.radians(1.0)
    assert abs(obs[0] - info["x_true_m"]) < 0.005      # sensed where the ball is (1 mm noise, filtered)
    env.close()


def test_safety_stop_terminates_and_leaves_0_V_and_close_ends_at_0_V():
    env = _make(duration_s=20.0)
    env.reset(seed=0)
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(np.array([1.0]))          # 24 V
        if term:
            break
    assert term and info["stop"] in ("ball_limit", "beam_limit") and not info["fault"]
    board = env.unwrapped.link.board
    assert board.board_V == 0.0                    # the safety layer wrote 0 V on the stop
    env.reset(seed=1)
    env.step(np.array([8.0 / 24]))
    board = env.unwrapped.link.board
    assert board.board_V != 0.0
    env.close()
    assert board.board_V == 0.0 and not board.is_open


class _Clock:
    """A fake monotonic clock: it moves by ``tick_s`` at every read and by what is slept, nothing else, so that
    pacing is checked by the time the loop asked to pass, not by the wall clock of a loaded machine."""

    def __init__(self, tick_s=1e-5):
        self.t, self.tick, self.slept = 100.0, tick_s, 0.0

    def now(self):
        self.t += self.tick
        return self.t

    def sleep(self, s):
        assert s >= 0
        self.slept += s
        self.t += s


@pytest.mark.parametrize("realtime", [True, False])
def test_realtime_pacing_holds_the_period(realtime):
    """20 steps of 10 ms on the loop's own clock (a fake one): paced, they take 0.2 s of it, each inner
    period ending on its tick; unpaced, only the clock's reads pass (a few microseconds each)."""
    clock = _Clock()
    env = _make(realtime=realtime, env_step_s=0.01, deadline_s=0.5, clock=clock.now, sleep=clock.sleep)
    env.reset(seed=0)
    env.step(np.array([0.0]))   # the first period's tick runs from the reset, part of it before t0
    t0 = clock.t
    ends = []
    for _ in range(20):
        env.step(np.array([0.0]))
        ends.append(clock.t - t0)
    env.close()
    if realtime:
        # each step ends within a few clock reads after its 10 ms tick: never early, never a tick late
        np.testing.assert_allclose(ends, 0.01 * np.arange(1, 21), atol=2e-4)
        assert all(e >= 0.01 * k - 1e-9 for k, e in zip(range(1, 21), ends))
    else:
        assert ends[-1] < 0.05 and clock.slept == 0.0        # as fast as it goes: nothing waited for


def test_a_quanser_board_without_its_driver_is_one_line_error():
    from ballbeam.hardware.board import BoardError
    env = gym.make(bg.RIG_ENV_ID, board="q4", place_ball=lambda x: None)
    with pytest.raises((BoardError, ModuleNotFoundError)) as ei:
        env.reset(seed=0)
    assert "\n" not in str(ei.value)
    env.close()


def test_a_quanser_board_asks_for_the_ball_is_watched_and_ends_at_0_V():
    """Over the fake quanser.hardware of the bridge's tests: the place-the-ball prompt, the board's
    watchdog reloaded every period, and 0 V, watchdog off and close on the way out."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from fake_quanser import FakeRig, install, uninstall

    rig = FakeRig()
    install(rig)
    placed = []
    try:
        env = gym.make(bg.RIG_ENV_ID, board="q4", place_ball=placed.append, ramp_s=0.05, level_s=0.1,
                       settle_hold_s=0.05, deadline_s=0.5)
        obs, info = env.reset(seed=0)
        assert placed == [0.0] and info["level"] and info["settled"]
        n0 = rig.names().count("watchdog_reload")
        for _ in range(3):
            env.step(np.array([5.0 / 24]))
        assert rig.names().count("watchdog_reload") - n0 == 30     # every 1 ms period of three 10 ms steps
        assert any(abs(v) > 0.5 for v in rig.writes[-10:])          # 5 V at the motor is -1 V at the board
        env.close()
        names = rig.names()
        assert rig.writes[-1] == 0.0 and "watchdog_stop" in names and names[-1] == "close"
    finally:
        uninstall()


def test_a_spec_above_the_hard_limits_is_refused_at_make_time(tmp_path):
    from ballbeam.hardware.limits import LimitError
    overlay = tmp_path / "wide.toml"
    from ballbeam.models.spec import spec_to_toml
    overlay.write_text(spec_to_toml({"electronics.board_command_limit_V": 6.0}))
    with pytest.raises(LimitError, match="widens"):
        gym.make(bg.RIG_ENV_ID, board="virtual", spec=str(overlay))
    with pytest.raises(LimitError, match="watchdog"):            # a real board without its watchdog
        gym.make(bg.RIG_ENV_ID, board="q4", watchdog_timeout_s=0.0)


def test_log_path_writes_the_run_log_and_refuses_to_clobber(tmp_path):
    from ballbeam.models.runlog import LogError, read_log
    log = tmp_path / "rig.csv"
    env = _make(log_path=str(log), duration_s=0.1)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([2.0 / 24]))
    n = env.unwrapped.link.ticker.k
    env.close()
    meta, data = read_log(log)
    # a row per period with the command sent after its sample: every period of the levelling and the
    # 10 steps but the last, whose command the agent has not sent
    assert len(data["t"]) == n - 1 > 100
    assert np.all(data["reference"][-100:] == 0.2)              # the steps' rows carry the reference
    assert meta["run_end"]["stop_reason"] == "completed" and meta["gym"]["env"] == bg.RIG_ENV_ID
    assert meta["run_end"]["samples"] == n - 1 and meta["limits_in_force"]["watchdog_timeout_s"] == 0.1
    with pytest.raises(LogError):
        _make(log_path=str(log))
    assert len(read_log(log)[1]["t"]) == n - 1                   # untouched


SIGNAL_CHILD = r"""
import os, signal, sys, threading, time
import numpy as np
import gymnasium as gym
import ballbeam.gym as bg
from ballbeam.twin.virtual import VirtualBoard

out = open(sys.argv[1], "w", buffering=1)
_w, _c = VirtualBoard.write, VirtualBoard.close
VirtualBoard.write = lambda self, v: (out.write(f"write {v!r}\n"), _w(self, v))[1]
VirtualBoard.close = lambda self: (out.write("close\n"), _c(self))[1]
env = gym.make(bg.RIG_ENV_ID, board="virtual", duration_s=60.0)
env.reset(seed=0)
for _ in range(5):
    env.step(np.array([6.0 / 24]))
out.write("running\n")
if sys.argv[2] == "between":
    os.kill(os.getpid(), signal.SIGTERM)       # while the program is not in step
else:
    threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
    for _ in range(100000):                     # in step nearly all the time
        env.step(np.array([6.0 / 24]))
out.write("not reached\n")
"""


@warm.GROUP
@pytest.mark.parametrize("when", ["between", "in_step"])
def test_sigterm_ends_the_program_at_0_V_with_the_board_closed(tmp_path, when):
    # a child forked from a warm Python (tests/warm.py), in tmp_path: not the repository, whose control/
    # folder would shadow python-control on the child's path
    p = warm.run(SIGNAL_CHILD, tmp_path, timeout=120, args=(tmp_path / "board.txt", when))
    rec = tmp_path / "board.txt"
    assert p.returncode == 128 + 15, p.stderr[-2000:]
    lines = rec.read_text().splitlines()
    assert "running" in lines and "not reached" not in lines
    after = lines[lines.index("running"):]
    assert any(ln.startswith("write") and float(ln.split()[1]) != 0.0 for ln in after) or when == "between"
    writes = [float(ln.split()[1]) for ln in lines if ln.startswith("write")]
    assert writes[-1] == 0.0 and lines[-1] == "close"      # 0 V, then closed, on the way out


HANG_CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
import numpy as np
import fake_quanser as fq
import gymnasium as gym
import ballbeam.gym as bg

rig = fq.FakeRig(pace=True)
fq.install(rig)
state = open(sys.argv[1], "w", buffering=1)
def script(r, k):
    if r.stall and k == min(r.stall) - 1:    # the last sample before the hang: what the card holds then
        state.write(json.dumps({"watchdog": r.watchdog_running, "timeout": r.watchdog_timeout,
                                "expiry": sorted(set(r.analog_expiry.values())), "n_expiry": len(r.analog_expiry),
                                "threads": len(r.threads)}) + "\n")
rig.script = script
env = gym.make(bg.RIG_ENV_ID, board="q4", place_ball=lambda x: None, ramp_s=0.05, level_s=0.1,
               settle_hold_s=0.05, deadline_s=0.5)
env.reset(seed=0)
rig.stall = {rig.samples + 25: 3600.0}          # a read inside the third step never returns
rig.stall_mark = sys.argv[1] + ".hung"           # created as that read blocks
for _ in range(10):
    env.step(np.array([-2.0]))
print("not reached")
"""


@warm.GROUP
def test_a_read_that_hangs_inside_step_cannot_hold_sigterm(tmp_path):
    """The env's board calls run on the supervisor's board thread: a task_read that never returns inside
    step no longer holds SIGTERM (it did, with -2 V on and the card open). The process ends with 128 + 15
    and one line; the card's watchdog, armed with 0 V expiry states on every output, zeroes the output."""
    import json
    import signal
    state = tmp_path / "card.json"
    p = warm.start(HANG_CHILD, tmp_path, args=(state, Path(__file__).parent))
    t0 = time.monotonic()
    hung = tmp_path / "card.json.hung"
    while not hung.exists():                        # the read is hung now, however loaded the machine
        assert p.poll() is None and time.monotonic() - t0 < 120, p.communicate()[1][-2000:]
        time.sleep(0.02)
    p.send_signal(signal.SIGTERM)
    try:
        out, err = p.communicate(timeout=30)     # a fail-safe: the hung process used to outlive any timeout
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + 15 and "not reached" not in out, err[-2000:]
    assert "watchdog" in err and "Traceback" not in err
    card = json.loads(state.read_text().splitlines()[0])
    assert card["watchdog"] and card["timeout"] == 0.1 and card["expiry"] == [0.0] and card["n_expiry"] == 4
    assert card["threads"] == 1


def test_randomisation_is_refused_rather_than_ignored():
    for board in ("virtual", "q4"):
        with pytest.raises(ValueError, match="randomisation"):
            gym.make(bg.RIG_ENV_ID, board=board, randomisation={"friction": 0.1})
        with pytest.raises(ValueError, match="randomisation"):
            gym.make(bg.RIG_ENV_ID, board=board, randomisation={"delay_s": (0.0, 0.005)})


def test_placing_the_ball_takes_as_long_as_it_takes_at_0_V_with_the_watchdog_off():
    """A person placing the ball takes seconds, not the watchdog's 0.1 s: reset pauses the board (0 V,
    watchdog off) for the prompt and arms the watchdog again after it (fake driver with a timed watchdog)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from fake_quanser import FakeRig, install, uninstall

    rig = FakeRig(watchdog_timing=True)
    install(rig)
    seen = []

    def place(x0):
        seen.append((rig.writes[-1], rig.watchdog_running))
        time.sleep(0.3)                              # three watchdog timeouts

    try:
        env = gym.make(bg.RIG_ENV_ID, board="q4", place_ball=place, ramp_s=0.05, level_s=0.1,
                       settle_hold_s=0.05, deadline_s=0.5)
        obs, info = env.reset(seed=0)
        assert seen == [(0.0, False)] and info["level"] and info["settled"]
        assert not rig.watchdog_expired and rig.watchdog_running
        names = rig.names()
        assert names.count("watchdog_start") == 2 and names.count("watchdog_stop") == 1
        env.step(np.array([1.0 / 24]))
        env.close()
        assert rig.writes[-1] == 0.0 and rig.names()[-1] == "close"
    finally:
        uninstall()


def test_a_bb01_on_a_card_is_levelled_from_rest_and_held_level_while_the_ball_is_placed():
    """A lever-arm rig's beam falls back to rest at 0 V, so reset levels it from rest (the ball limit off: the
    ball at rest lies beyond the travel) with the levelling law rig run uses, and holds it level, the
    watchdog reloaded, while place_ball runs (hardware.levelling.holds_while_placing); then settles with the
    ball limit on (fake Q2-USB, its servo carrying the beam's weight: tests/test_bb01_rig.py's)."""
    import math
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from fake_quanser import FakeRig, Servo, install, uninstall

    from ballbeam.hardware import calibration as calib
    from ballbeam.models.spec import load_spec

    cal = calib.calibration_from_spec(load_spec("bb01"))
    rig = FakeRig.card("q2_usb")
    rig.motor = Servo(-1.529 * 0.01 * 4096 / (2 * math.pi), -0.37)
    rig.analog_in[0] = 4.7                           # the ball at the low end: x = -0.20 m, beyond 0.19 m
    install(rig)
    seen = {}

    def place(x0):
        seen.update(theta=calib.counts_to_theta_rad(cal, rig.encoder[0]), board_V=rig.analog_out[0],
                    watchdog=rig.watchdog_running, reloads=rig.names().count("watchdog_reload"))
        time.sleep(0.2)
        seen["reloads_after"] = rig.names().count("watchdog_reload")
        rig.analog_in[0] = -10 * x0 / load_spec("bb01").beam.length_m     # placed at x0 (K_BS = -L/10 m/V)

    try:
        env = gym.make(bg.RIG_ENV_ID, spec="bb01", board="q2_usb", place_ball=place, ramp_s=0.0, deadline_s=0.5)
        obs, info = env.reset(seed=0)
        assert info["level"] and info["settled"] and abs(obs[2]) <= math.radians(1.0)
        assert abs(seen["theta"]) <= math.radians(1.0) and seen["board_V"] == pytest.approx(-0.37, abs=0.02)
        assert seen["watchdog"] and seen["reloads_after"] > seen["reloads"] + 10
        names = rig.names()
        assert names.count("watchdog_start") == 1 and "watchdog_stop" not in names    # held, never paused
        assert len(rig.threads) == 1                   # place_ball's thread made no driver call
        env.step(np.array([0.37 / 10]))
        env.close()
        assert rig.writes[-1] == 0.0 and rig.names()[-1] == "close"
    finally:
        uninstall()
