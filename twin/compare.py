"""The five control structures of Ch. 4 on the three plants, beside the thesis' figures.

Conditions:

- ``linear``: the physically signed linear model as the thesis simulated it (Sec. 4.4):
  the controller's output saturated at 4.5 V, no other element of the chain, and no noise
  (the thesis' noise powers have no absolute level, rig-facts; ``ballbeam simulate`` runs
  any of these with noise).
- ``nonlinear`` and ``twin``: the rig as built, the whole signal chain on (friction, the
  converters, the encoder, the 4.8 V board limit, noise), the motor's 24 V, and the dead-zone
  compensation of Sec. 6.3 that the thesis' experiments used.

The thesis' reported behaviour is quoted from rig-facts' table "Results the thesis reports".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ballbeam.control.deadzone import DeadZoneCompensator
from ballbeam.control.presets import preset
from ballbeam.control.runtime import make_controller
from ballbeam.models.spec import RigSpec

from .scenario import Reference, Scenario
from .sim import IDEAL, Chain, Run, simulate

__all__ = ["CH4_DESIGNS", "THESIS_RESULTS", "THESIS_TILT_DEG", "THESIS_ROCKS", "compare", "summarise", "Comparison",
           "flags", "rocks"]

#: design -> reference step (m); Sec. 4.5.1 used 0.1 m, the others 0.2 m (rig-facts)
CH4_DESIGNS = {"4.4.1": 0.2, "4.4.2": 0.2, "4.5.1": 0.1, "4.5.2": 0.2, "4.6": 0.2}

#: rig-facts, "Results the thesis reports (Ch. 4, reference step of the ball)"
THESIS_RESULTS = {
    "4.4.1": ("full state feedback, pole placement", "tilt about +-4 deg, settles in about 5 s to 0.2 m",
              "tilt -3..4 deg, settles about 5 s, oscillates about 0.2 m"),
    "4.4.2": ("full state feedback, LQR", "tilt about +-1 deg, settles within 4 s",
              "tilt +-1 deg, spikes from wire defects"),
    "4.5.1": ("full-order observer, pole placement (0.1 m)", "tilt +-4 deg, poor, ball rocks about the target",
              "settles about 5 s with a small offset (static friction)"),
    "4.5.2": ("full-order observer, LQR + LQG", "tilt about +-1 deg",
              "tilt +-0.5 deg, 80 % settling about 8 s, reaches 0.2 m"),
    "4.6": ("reduced-order observer, LQR + LQG", "tilt about +-2 deg, settles about 6 s, no overshoot",
            "settles in under 8 s, slight steady-state error (static friction)"),
}

PLANTS = ("linear", "nonlinear", "twin")

#: the thesis' reported tilt (deg, (min, max)) per design: simulation, experiment (rig-facts); None: not reported
THESIS_TILT_DEG = {
    "4.4.1": ((-4.0, 4.0), (-3.0, 4.0)),
    "4.4.2": ((-1.0, 1.0), (-1.0, 1.0)),
    "4.5.1": ((-4.0, 4.0), None),
    "4.5.2": ((-1.0, 1.0), (-0.5, 0.5)),
    "4.6": ((-2.0, 2.0), None),
}
#: designs whose ball the thesis reports rocking (simulation) or oscillating (experiment) about the target
THESIS_ROCKS = {"4.5.1": "simulation: 'poor, ball rocks about the target'",
                "4.4.1": "experiment: 'oscillates about 0.2 m'"}


#: what is known about a disagreement (checked, not guessed)
KNOWN_WHY = {
    ("4.5.1", "rocks"): "not the thesis' printed sign of A[3,0] nor the noise: a linear plant with either still "
                        "settles in 4.5-4.7 s (checked); the cause is not known",
}


def rocks(run: Run, *, after_s: float = 5.0, band_m: float = 0.005) -> bool:
    """Whether the ball rocks about the target: after ``after_s`` it crosses the reference at least 4
    times, each swing leaving a ``band_m`` band around it."""
    t, x, r = run.data["t"], run.data["x_true"], run.data["reference"]
    e = (x - r)[t >= after_s]
    side = np.where(e > band_m, 1, np.where(e < -band_m, -1, 0))
    side = side[side != 0]
    return bool(side.size and np.count_nonzero(np.diff(side)) >= 4)


def flags(row: dict, run: Run) -> list[str]:
    """Where the plant disagrees with what the thesis reports for the design, and why where it is known.

    The linear plant is held to the thesis' simulations, the nonlinear plant and the twin (the rig as
    built) to its experiments where it reports one, else to its simulations.
    """
    d, plant = row["design"], row["plant"]
    out = []
    tilt = THESIS_TILT_DEG.get(d)
    if tilt is not None:
        ref, what = (tilt[0], "simulation") if plant == "linear" or tilt[1] is None else (tilt[1], "experiment")
        span = ref[1] - ref[0]
        got = row["tilt_max_deg"] - row["tilt_min_deg"]
        if got > 2.0 * span or got < 0.5 * span:
            # no cause is given: the thesis' printed sign of A[3,0] and the noise levels were tried on the
            # linear plant and change the tilt by less than 0.1 deg, so neither explains it
            out.append(f"tilt {row['tilt_min_deg']:+.1f}..{row['tilt_max_deg']:+.1f} deg against the thesis' "
                       f"{what} {ref[0]:+g}..{ref[1]:+g} deg")
    claim = THESIS_ROCKS.get(d)
    if claim is not None:
        sim = claim.startswith("simulation")
        if (plant == "linear") == sim:
            r = rocks(run)
            if not r:
                why = KNOWN_WHY.get((d, "rocks"), "")
                out.append(f"the ball does not rock about the target (thesis {claim})" + (f"; {why}" if why else ""))
    return out


@dataclass
class Comparison:
    rows: list[dict]
    runs: dict[tuple[str, str], Run]
    summary: list[str]


def conditions(spec: RigSpec, plant: str) -> tuple[Chain, float, bool]:
    """(chain, controller voltage limit V, dead-zone compensation) for a plant of the table."""
    if plant == "linear":
        return IDEAL, spec.limits.thesis_simulation_voltage_V, False
    return Chain(), spec.motor_voltage_limit_V, True


def compare(spec: RigSpec, *, designs=tuple(CH4_DESIGNS), plants=PLANTS, duration_s: float = 20.0,
            seed: int = 0, dt_s: float | None = None, physics_dt_s: float | None = None,
            progress=None) -> Comparison:
    """Run every design on every plant; return the table rows, the runs and a summary.

    ``progress(done, total)`` after each run (``total`` = designs x plants).
    """
    dt = dt_s if dt_s is not None else 1.0 / spec.sampling.control_rate_Hz
    rows, runs = [], {}
    comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity)
    for name in designs:
        d = preset(spec, name)
        sc = Scenario(duration_s=duration_s, reference=Reference(amplitude=CH4_DESIGNS.get(name, 0.2)))
        for plant in plants:
            chain, vlim, use_comp = conditions(spec, plant)
            chain = replace(chain, physics_dt_s=physics_dt_s)
            ctrl = make_controller(d, dt, vlim, deadzone=comp if use_comp else None)
            r = simulate(spec, ctrl, sc, plant=plant, chain=chain, seed=seed)
            runs[(name, plant)] = r
            row = {"design": name, "structure": THESIS_RESULTS.get(name, ("",))[0], "plant": plant,
                   "reference_m": CH4_DESIGNS.get(name, 0.2), **r.metrics()}
            row["rocks"] = rocks(r)
            row["flags"] = flags(row, r)
            rows.append(row)
            if progress is not None:
                progress(len(rows), len(designs) * len(plants))
    return Comparison(rows=rows, runs=runs, summary=summarise(rows))


def _get(rows, design, plant):
    return next((r for r in rows if r["design"] == design and r["plant"] == plant), None)


def _ts(v) -> str:
    return "does not settle" if v is None else f"{v:.1f} s"


def summarise(rows: list[dict]) -> list[str]:
    """One sentence per design on what the nonlinearities change, from the numbers."""
    out = []
    for design in dict.fromkeys(r["design"] for r in rows):
        lin, nl, tw = (_get(rows, design, p) for p in PLANTS)
        if lin is None:
            continue
        parts = [f"{design}: the linear model {'settles to 5 % in ' + _ts(lin['settling_time_5_s']) if lin['settling_time_5_s'] is not None else 'does not settle to 5 %'} with "
                 f"{lin['overshoot_percent']:.0f} % overshoot and {lin['tilt_range_deg']:.1f} deg of tilt"]
        for label, r in (("the nonlinear equations", nl), ("the twin", tw)):
            if r is None:
                continue
            plural = label.endswith("s")
            if r["settling_time_5_s"] is None:
                s = f"{label} {'do' if plural else 'does'} not settle within the run"
            else:
                s = f"{label} {'settle' if plural else 'settles'} in {r['settling_time_5_s']:.1f} s"
            notes = []
            if r["left_beam"]:
                notes.append("the ball reaches the end stop")
            if abs(r["steady_state_error_m"]) > 0.002:
                notes.append(f"a steady-state offset of {1000 * r['steady_state_error_m']:+.0f} mm (static friction)")
            if r["settling_time_5_s"] is None and not r["left_beam"]:
                notes.append("the ball hunts around the target (stick-slip in the motor's dead zone)")
            if r["overshoot_percent"] > lin["overshoot_percent"] + 5:
                notes.append(f"{r['overshoot_percent']:.0f} % overshoot")
            if r["tilt_range_deg"] > 1.5 * lin["tilt_range_deg"] + 0.2:
                notes.append(f"{r['tilt_range_deg']:.1f} deg of tilt")
            if r["rms_voltage_V"] > 3 * lin["rms_voltage_V"]:
                notes.append(f"{r['rms_voltage_V']:.1f} V rms to push through the dead zone")
            if notes:
                s += ", with " + ", ".join(notes)
            parts.append(s)
        out.append("; ".join(parts) + ".")
    return out


def table_markdown(rows: list[dict]) -> str:
    """The comparison as a Markdown table, with the thesis' figures beside each design."""
    head = ("| design | plant | 5 % settling (s) | 2 % settling (s) | overshoot (%) | steady-state error (mm) "
            "| tilt (deg) | rms V | thesis simulation | thesis experiment | disagrees with the thesis |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        th = THESIS_RESULTS.get(r["design"], ("", "", ""))
        sim, exp = (th[1], th[2]) if r["plant"] == "linear" else ("", "")
        f = lambda v: "-" if v is None else f"{v:.2f}"
        lines.append(f"| {r['design']} | {r['plant']} | {f(r['settling_time_5_s'])} | {f(r['settling_time_2_s'])} "
                     f"| {r['overshoot_percent']:.1f} | {1000 * r['steady_state_error_m']:+.1f} "
                     f"| {r['tilt_min_deg']:+.1f}..{r['tilt_max_deg']:+.1f} | {r['rms_voltage_V']:.2f} "
                     f"| {sim} | {exp} | {'; '.join(r.get('flags', [])) or '-'} |")
    return "\n".join(lines)
