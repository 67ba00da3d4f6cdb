"""Plots of runs in the manner of the thesis' Figs. 4.6-4.26: ball position, the measured angle, the command.

The command panel draws the motor voltage as the README's controller figure draws the board command: a
:data:`MEAN_S` (50 ms) running mean, with the raw samples as a light trace behind it. The raw command
dithers with the sensor noise through the dead-zone lookup, so drawn alone it is a solid band.

The angle panel is labelled from the rig's layout: the thesis' rig measures the beam's angle; a lever-arm
rig (Quanser's BB01, whose logs carry the beam's angle ``alpha`` beside ``theta``) measures the servo's,
and the beam's is drawn beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

__all__ = ["plot_run", "plot_runs", "figure", "running_mean", "MEAN_S"]

#: Window of the command's running mean (s): the README's controller figure's 50 ms.
MEAN_S = 0.05


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def running_mean(t: np.ndarray, v: np.ndarray, window_s: float = MEAN_S) -> tuple[np.ndarray, np.ndarray]:
    """The mean of ``v`` over each ``window_s`` of samples, at the window's last sample: ``(t, mean)``.

    The whole run if it is shorter than the window; the samples themselves if the window is one sample.
    """
    t, v = np.asarray(t, float), np.asarray(v, float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else window_s
    w = int(min(max(1, round(window_s / dt)), t.size))
    c = np.concatenate(([0.0], np.cumsum(v)))
    return t[w - 1:], (c[w:] - c[:-w]) / w


def plot_runs(runs: Sequence[tuple[str, Mapping[str, np.ndarray]]], path: str | Path, title: str = "",
              layout: str | None = None) -> Path:
    """Ball position (with its reference), the measured angle (deg) and the motor voltage of several runs.

    Parameters
    ----------
    runs : sequence of (label, data)
        ``data`` holds the run-log columns t, reference, x, theta, u (and on a lever-arm rig alpha).
    path : str or Path
        PNG to write.
    layout : "direct", "lever_arm" or None
        The rig's layout (``spec.layout``), for the angle's label; None: a lever arm where the runs
        carry ``alpha``.
    """
    fig = figure(runs, title, layout)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def figure(runs: Sequence[tuple[str, Mapping[str, np.ndarray]]], title: str = "", layout: str | None = None):
    """The matplotlib figure of :func:`plot_runs` (three panels: position, angle, command)."""
    plt = _plt()
    lever = (layout == "lever_arm") if layout is not None else any("alpha" in d for _, d in runs)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, d) in enumerate(runs):
        c = colours[i % len(colours)]
        who = "" if len(runs) == 1 else f"{label} "
        axes[0].plot(d["t"], d["x"], lw=1.2, color=c, label=label)
        axes[1].plot(d["t"], np.degrees(d["theta"]), lw=1.0, color=c, label=f"{who}servo theta" if lever else label)
        if lever and "alpha" in d:
            axes[1].plot(d["t"], np.degrees(d["alpha"]), lw=1.0, color=c, ls="--", label=f"{who}beam alpha")
        axes[2].plot(d["t"], d["u"], lw=0.5, color=c, alpha=0.25)
        tm, um = running_mean(d["t"], d["u"])
        axes[2].plot(tm, um, lw=1.2, color=c, label=label)
        if i == 0:
            axes[0].plot(d["t"], d["reference"], "k--", lw=1.0, label="reference")
    axes[0].set_ylabel("ball position x (m)")
    axes[1].set_ylabel("angle (deg)" if lever else "beam angle theta (deg)")
    axes[2].set_ylabel(f"motor voltage (V): {1000 * MEAN_S:g} ms mean,\nraw samples light")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    if lever:
        axes[1].legend(loc="best", fontsize=8)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def plot_run(data: Mapping[str, np.ndarray], path: str | Path, title: str = "", layout: str | None = None) -> Path:
    """:func:`plot_runs` of one run."""
    return plot_runs([("ball", data)], path, title, layout=layout)
