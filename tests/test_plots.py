"""The run plots (run.png, the compare plots) and the robustness box plots: the command as a 50 ms mean over
the raw samples, the angle labelled from the rig's layout, an empty slot said to be empty."""

from __future__ import annotations

import numpy as np
import pytest

from ballbeam.twin import plots

DT = 1e-3


def _run(lever=False):
    t = np.arange(0, 2, DT)
    d = {"t": t, "reference": np.full_like(t, 0.1), "x": 0.1 * (1 - np.exp(-t)), "theta": 0.01 * np.sin(t),
         "u": np.sin(2 * t) + np.where(np.arange(t.size) % 2, 1.0, -1.0)}      # a slow command under a +-1 V dither
    if lever:
        d["alpha"] = 0.1 * d["theta"]
    return d


def test_running_mean_closed_forms():
    t = np.arange(0, 1, DT)
    tm, m = plots.running_mean(t, 3.0 + np.where(np.arange(t.size) % 2, 1.0, -1.0))   # an even window: the dither cancels
    assert tm[0] == pytest.approx(0.049) and m.size == t.size - 49
    assert np.allclose(m, 3.0, atol=1e-12)
    _, m = plots.running_mean(t, 2.0 * t)                 # a ramp's window mean is its value mid-window
    assert np.allclose(m, 2.0 * (t[49:] - 0.0245), atol=1e-12)
    assert plots.running_mean(t[:10], np.ones(10))[1].tolist() == [1.0]     # a run shorter than the window


def test_the_command_is_a_50_ms_mean_over_the_light_raw_trace():
    d = _run()
    fig = plots.figure([("a", d)])
    ax = fig.axes[2]
    raw, mean = ax.lines[0], ax.lines[1]
    assert raw.get_alpha() < 0.5 and np.array_equal(raw.get_ydata(), d["u"])
    tm, um = plots.running_mean(d["t"], d["u"])
    assert np.array_equal(mean.get_xdata(), tm) and np.array_equal(mean.get_ydata(), um)
    assert np.ptp(um) < 0.6 * np.ptp(d["u"])              # the mean shows the command, not the dither's band
    assert "50 ms mean" in ax.get_ylabel()


def test_the_angle_is_labelled_from_the_rigs_layout():
    fig = plots.figure([("ball", _run())])
    assert fig.axes[1].get_ylabel() == "beam angle theta (deg)"
    fig = plots.figure([("ball", _run(lever=True))])      # a BB01 log: theta is the servo's
    labels = [ln.get_label() for ln in fig.axes[1].lines]
    assert labels == ["servo theta", "beam alpha"] and "beam tilt" not in fig.axes[1].get_ylabel()
    fig = plots.figure([("ball", _run())], layout="lever_arm")
    assert fig.axes[1].get_ylabel() == "angle (deg)"


def test_an_empty_box_says_why(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from ballbeam.twin.robustness.plots import box_plots
    figs = []
    monkeypatch.setattr(plt, "close", figs.append)
    rows = [{"controller": c, "family": "noise", "settling_time_5_s": None if c == "pid" else 3.0 + i,
             "overshoot_percent": 1.0, "rms_voltage_V": 1.0, "steady_state_error_m": 0.0}
            for c in ("4.6", "pid") for i in range(3)]
    box_plots(rows, ["4.6", "pid"], ["noise"], tmp_path)
    ax = figs[0].axes[0]                                   # settling_time_5_s
    assert [t.get_text() for t in ax.get_xticklabels()] == ["4.6 3/3", "pid 0/3"]
    assert [t.get_text() for t in ax.texts] == ["none settles"]
    assert not figs[1].axes[0].texts                       # overshoot: defined for every run
