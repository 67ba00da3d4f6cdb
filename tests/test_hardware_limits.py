"""Hard limits: the default rig's values are the ceiling; widening needs the acknowledgement."""

from __future__ import annotations

import math

import pytest

from ballbeam.hardware.limits import CEILING_FIELDS, MAX_WATCHDOG_S, LimitError, check_hard_limits
from ballbeam.models.spec import load_spec


@pytest.fixture(scope="module")
def default():
    return load_spec()


def test_the_default_rig_is_within_its_own_limits(default):
    lim = check_hard_limits(default, watchdog_timeout_s=0.1, default=default)
    assert lim.board_command_limit_V == 4.8 and lim.motor_command_limit_V == pytest.approx(24.0)   # App. F.4.2
    assert lim.beam_angle_rad == pytest.approx(math.pi / 6) and lim.ball_travel_m == 0.35      # Table 3.1
    assert not lim.widened and not lim.accepted
    assert "board +-4.8 V" in lim.describe() and "watchdog 100 ms" in lim.describe()


@pytest.mark.parametrize("field", CEILING_FIELDS)
def test_tightening_is_free_and_widening_needs_the_acknowledgement(default, field):
    sec, name = field.split(".")
    v = float(getattr(getattr(default, sec), name))
    # a lower rating must bring the board limit down with it (board x gain <= rating)
    extra = {"electronics.board_command_limit_V": 4.8 * 0.9} if field in ("motor.rated_voltage_V",
                                                                        "electronics.amplifier_max_V") else {}
    tighter = default.with_values({field: v * 0.9, **extra})
    check_hard_limits(tighter, watchdog_timeout_s=0.1, default=default)
    if field == "limits.ball_travel_m":   # the spec itself refuses a travel beyond the beam's half length
        default = default.with_values({"beam.length_m": 0.8})
    wider = default.with_values({field: v * 1.1})
    with pytest.raises(LimitError, match=field.replace(".", r"\.")):
        check_hard_limits(wider, watchdog_timeout_s=0.1, default=default)


def test_board_limit_times_gain_is_capped_even_when_accepted(default):
    # 4.8 V x 5 = 24 V: exactly the motor's rating (Table C.1) passes; 5 V x 5 = 25 V does not
    with pytest.raises(LimitError, match="rated"):
        check_hard_limits(default.with_values({"electronics.board_command_limit_V": 5.0}), watchdog_timeout_s=0.1,
                          accept=True, default=default)
    # an overlay lowering the gain to 2 cannot let the board run 10 V: checked with the default gain 5
    low_gain = default.with_values({"electronics.amplifier_gain": 2.0, "electronics.board_command_limit_V": 10.0})
    with pytest.raises(LimitError, match="rated"):
        check_hard_limits(low_gain, watchdog_timeout_s=0.1, accept=True, default=default)
    # a higher gain counts too: 4.8 V x 6 = 28.8 V > 24 V
    with pytest.raises(LimitError, match="rated"):
        check_hard_limits(default.with_values({"electronics.amplifier_gain": 6.0}), watchdog_timeout_s=0.1,
                          accept=True, default=default)
    # an overlay claiming a motor rated 48 V and an amplifier rail to match cannot lift the cap either, even
    # acknowledged: the built-in rig's motor is rated 24 V (Table C.1), and 9.6 V x 5 = 48 V would be twice it
    big = default.with_values({"motor.rated_voltage_V": 48.0, "electronics.amplifier_max_V": 48.0,
                               "electronics.board_command_limit_V": 9.6})
    with pytest.raises(LimitError, match="rated 24 V"):
        check_hard_limits(big, watchdog_timeout_s=0.1, accept=True, default=default)
    # what the flag does widen, within that cap: the beam's angle limit and the rail
    wide = default.with_values({"limits.beam_angle_rad": 0.7, "electronics.amplifier_max_V": 48.0})
    lim = check_hard_limits(wide, watchdog_timeout_s=0.1, accept=True, default=default)
    assert lim.motor_command_limit_V == pytest.approx(24.0) and len(lim.widened) == 2 and "WIDENED" in lim.describe()


@pytest.mark.parametrize("wd,ok", [(0.0, False), (0.001, True), (MAX_WATCHDOG_S, True), (0.1001, False), (1.0, False)])
def test_watchdog_off_or_long_needs_the_acknowledgement(default, wd, ok):
    if ok:
        check_hard_limits(default, watchdog_timeout_s=wd, default=default)
    else:
        with pytest.raises(LimitError, match="accept-spec-limits"):
            check_hard_limits(default, watchdog_timeout_s=wd, default=default)
        check_hard_limits(default, watchdog_timeout_s=wd, accept=True, default=default)
    # a simulated board has no watchdog: its clauses do not apply
    check_hard_limits(default, watchdog_timeout_s=wd, real_board=False, default=default)


def test_a_widened_spec_cannot_reach_the_board_through_the_loop(default):
    """The loop refuses before opening the board, whatever the caller checked."""
    import numpy as np

    from ballbeam.hardware.loop import LoopOptions, run_loop
    from ballbeam.twin.virtual import VirtualBoard

    wide = default.with_values({"limits.beam_angle_rad": 0.8})

    class C:
        dt_s, voltage_limit_V = 1e-3, 24.0

        def reset(self):
            pass

        def step(self, *a):
            return 0.0
    b = VirtualBoard(wide, 1e-3, plant="linear")
    with pytest.raises(LimitError):
        run_loop(b, C(), wide, np.zeros(10), options=LoopOptions(handle_signals=False, realtime=False))
    assert not b.is_open
