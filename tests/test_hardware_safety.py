"""The safety layer: the board output stays within +-4.8 V whatever the controller returns.

Reference numbers: App. F.4.2 (4.8 V board limit, gain 5 -> 24 V; a low-pass on the command),
Table 3.1 (+-30 deg beam, +-0.35 m ball), Table C.1 (50 rpm top speed of the output shaft).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballbeam.hardware.board import Board
from ballbeam.hardware.safety import FLAG_CLIPPED, FLAG_RAMP, SafetyLayer

LIMIT_V = 4.8          # App. F.4.2
DT = 1e-3              # App. F.3.1: 1 kHz


class RecordingBoard(Board):
    name = "recording"

    def __init__(self):
        self.writes = []
        self._open = False

    def open(self):
        self._open = True

    def read(self):
        return 0, 4.5

    def write(self, board_V):
        self.writes.append(board_V)
        return board_V

    def close(self):
        self._open = False

    def zero_encoder(self, counts=0):
        pass


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None)
@given(st.lists(any_float, min_size=1, max_size=60), st.floats(0.0, 0.05), st.booleans())
def test_written_voltage_is_within_the_board_limit_for_any_request(spec, requests, ramp_s, low_pass):
    sl = SafetyLayer(spec, DT, ramp_s=ramp_s, low_pass=low_pass)
    b = RecordingBoard()
    for r in requests:
        sent = sl.send(b, r)
        assert math.isfinite(sent) and abs(sent) <= LIMIT_V
    assert all(math.isfinite(v) and abs(v) <= LIMIT_V for v in b.writes)
    first_bad = next((i for i, r in enumerate(requests) if not math.isfinite(r)), None)
    if first_bad is not None:
        # NaN or inf: 0 V from then on, and the layer is tripped
        assert sl.reason == "nonfinite_command"
        assert all(v == 0.0 for v in b.writes[first_bad:])
    else:
        assert sl.reason is None


def test_limit_is_the_spec_value(spec):
    assert SafetyLayer(spec, DT).limit_V == pytest.approx(LIMIT_V)
    assert LIMIT_V * spec.electronics.amplifier_gain == pytest.approx(24.0)  # App. F.4.2


def test_large_commands_are_clipped_and_flagged(spec):
    sl = SafetyLayer(spec, DT, ramp_s=0.0, low_pass=False)
    b = RecordingBoard()
    assert sl.send(b, 1e9) == pytest.approx(LIMIT_V)
    assert sl.flags & FLAG_CLIPPED
    assert sl.send(b, -1e9) == pytest.approx(-LIMIT_V)
    assert sl.send(b, 1.0) == pytest.approx(1.0)
    assert not sl.flags & FLAG_CLIPPED


def test_low_pass_takes_the_edge_off_a_step(spec):
    """App. F.4.2: no step voltage reaches the amplifier; the output rises monotonically to the request."""
    sl = SafetyLayer(spec, DT, ramp_s=0.0, low_pass=True)
    b = RecordingBoard()
    out = [sl.send(b, 4.0) for _ in range(200)]
    assert out[0] < 0.5 * 4.0
    assert all(b2 >= b1 for b1, b2 in zip(out, out[1:]))
    tau_s = 1.0 / (2 * math.pi * spec.electronics.command_filter_cutoff_Hz)
    k5 = int(math.ceil(5 * tau_s / DT))
    assert out[k5] == pytest.approx(4.0, rel=0.01)


def test_soft_start_ramps_the_command(spec):
    ramp_s = 0.1
    sl = SafetyLayer(spec, DT, ramp_s=ramp_s, low_pass=False)
    b = RecordingBoard()
    out = [sl.send(b, 4.0) for _ in range(200)]
    n = int(ramp_s / DT)
    for k in range(n):
        assert out[k] <= 4.0 * (k + 1) / n + 1e-12
    assert out[0] < 0.1
    assert out[n] == pytest.approx(4.0)
    assert sl.flags & FLAG_RAMP == 0


def test_dry_run_writes_zero_but_still_checks(spec):
    sl = SafetyLayer(spec, DT, dry_run=True)
    b = RecordingBoard()
    assert all(sl.send(b, v) == 0.0 for v in (1.0, -3.0, 10.0))
    assert sl.check(0, 4.5, 0.0, math.radians(31.0)) is False
    assert sl.reason == "beam_limit"


@pytest.mark.parametrize("theta_deg, ok", [(29.9, True), (-29.9, True), (30.1, False), (-30.1, False)])
def test_beam_angle_limit(spec, theta_deg, ok):
    """Table 3.1: the beam angle stays within +-30 deg."""
    sl = SafetyLayer(spec, DT)
    assert sl.check(0, 4.5, 0.0, math.radians(theta_deg)) is ok
    assert (sl.reason is None) is ok
    if not ok:
        assert sl.send(RecordingBoard(), 2.0) == 0.0


@pytest.mark.parametrize("x_m, ok", [(0.34, True), (-0.34, True), (0.35, False), (-0.36, False)])
def test_ball_travel_limit(spec, x_m, ok):
    """Table 3.1: the ball stays within +-0.35 m; at the end stop the run stops."""
    sl = SafetyLayer(spec, DT)
    assert sl.check(0, 4.5, x_m, 0.0) is ok
    assert (sl.reason == "ball_limit") is (not ok)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_readings_stop(spec, bad):
    sl = SafetyLayer(spec, DT)
    assert sl.check(0, bad, 0.0, 0.0) is False
    assert sl.reason == "nonfinite_measurement"


def test_encoder_jump_but_not_fast_motion(spec):
    """The fastest the beam can turn (Table C.1: 50 rpm) is not a jump; ten times that is."""
    per_rad = spec.counts_per_rev / (2 * math.pi)
    top = 50 * 2 * math.pi / 60 * DT * per_rad   # counts per period at 50 rpm
    sl = SafetyLayer(spec, DT)
    c = 0.0
    for _ in range(20):
        c += round(top)
        assert sl.check(int(c), 4.5, 0.0, 0.0)
    assert sl.check(int(c + 10 * top), 4.5, 0.0, 0.0) is False
    assert sl.reason == "encoder_jump"


def test_first_reason_is_kept(spec):
    sl = SafetyLayer(spec, DT)
    sl.check(0, 4.5, 0.0, math.radians(40))
    sl.send(RecordingBoard(), math.nan)
    assert sl.reason == "beam_limit"


def test_ramp_must_be_nonnegative(spec):
    with pytest.raises(ValueError):
        SafetyLayer(spec, DT, ramp_s=-1.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(any_float, min_size=5, max_size=40))
def test_whole_loop_writes_within_limit_for_any_controller_output(spec, outputs):
    """Through the whole bridge (calibration, polarity, safety, virtual board): within +-4.8 V."""
    from ballbeam.hardware.loop import LoopOptions, run_loop
    from ballbeam.twin.virtual import VirtualBoard

    class Wild:
        dt_s, voltage_limit_V = DT, 24.0

        def reset(self):
            self.k = 0

        def step(self, x_m, theta_rad, reference_m):
            v = outputs[self.k % len(outputs)]
            self.k += 1
            return v

        def estimate(self):
            return {}

    class Recording(VirtualBoard):
        def write(self, board_V):
            self.writes.append(board_V)
            return super().write(board_V)

    b = Recording(spec, DT, plant="linear", noise_samples=64)
    b.writes = []
    r = run_loop(b, Wild(), spec, reference_m=np.zeros(len(outputs)),
                 options=LoopOptions(realtime=False, ramp_s=0.0, handle_signals=False))
    assert b.writes and all(math.isfinite(v) and abs(v) <= LIMIT_V for v in b.writes)
    assert b.writes[-1] == 0.0
    if any(not math.isfinite(v) for v in outputs):
        assert r.stop_reason == "nonfinite_command"


def test_the_wiring_polarity_is_applied_at_the_write(spec):
    """The command path conditions in the model's sign (the twin chain's) and writes polarity x it: the same
    requests give mirrored writes, bit for bit (a symmetric clip and a linear filter); 0 V goes out as +0.0;
    a levelling hold's output, given as written, starts the blend where the board is."""
    reqs = [0.3, 2.0, 7.0, -9.0, 0.0, 1e-3] * 10
    plus, minus = (SafetyLayer(spec, DT, ramp_s=0.004, low_pass=True, polarity=p) for p in (1, -1))
    bp, bm = RecordingBoard(), RecordingBoard()
    clipped = 0
    for r in reqs:
        assert minus.send(bm, r) == -plus.send(bp, r)
        clipped += bool(minus.flags & FLAG_CLIPPED)
    assert bm.writes == [-v for v in bp.writes] and clipped == 20 and len(set(bp.writes)) > 50
    minus.trip("beam_limit")
    assert math.copysign(1.0, minus.send(bm, 1.0)) == 1.0
    sl = SafetyLayer(spec, DT, ramp_s=0.005, low_pass=False, polarity=-1)          # 5 periods
    held, v = 0.37, 2.0                         # the board at +0.37 V; the controller asks 2 V (model sign)
    sl.restart_ramp(from_V=held)
    got = [sl.send(RecordingBoard(), v) for _ in range(6)]
    assert got == pytest.approx([held + (-v - held) * (i + 1) / 5 for i in range(5)] + [-v], abs=1e-15)
    with pytest.raises(ValueError):
        SafetyLayer(spec, DT, polarity=0)


def test_a_safety_layer_of_the_other_polarity_is_refused_before_the_board_opens(spec):
    """A preconfigured safety layer must write with the spec's wiring sign, else the loop would drive the
    motor the wrong way: refused before anything touches the board."""
    from ballbeam.hardware.loop import LoopOptions, run_loop

    class Never(RecordingBoard):
        def open(self):
            raise AssertionError("opened")

    class Ctrl:
        dt_s = DT

        def reset(self):
            pass

        def step(self, x, th, r):
            return 0.0

    assert spec.motor_friction.polarity == -1
    with pytest.raises(ValueError, match="polarity"):
        run_loop(Never(), Ctrl(), spec, [0.0] * 3,
                 options=LoopOptions(realtime=False, handle_signals=False, safety=SafetyLayer(spec, DT)))
    r = run_loop(RecordingBoard(), Ctrl(), spec, [0.0] * 3, options=LoopOptions(
        realtime=False, handle_signals=False, safety=SafetyLayer(spec, DT, polarity=-1)))
    assert r.stop_reason == "completed" and r.samples == 3
