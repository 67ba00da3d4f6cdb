"""The leaderboard: a robustness score per controller and family, and overall.

Success criterion of one simulation: the ball settles into the 5 % band around the reference
(and stays there 1 s before the run ends, :data:`~ballbeam.control.metrics.HOLD_S`) and never
reaches an end stop. The score of a controller on a family is the fraction of its simulations
that succeed; the overall score is the mean over the families of the study. This is the
scoring of the DFKI underactuated lab's RealAIGym double-pendulum robustness leaderboards
(https://dfki-ric-underactuated-lab.github.io/real_ai_gym_leaderboard/, e.g. the pendubot
simulation robustness leaderboard: a percentage of successful runs per category - model,
velocity noise, torque noise, torque step response, time delay - and an overall robustness
score, their mean). Ties are broken by the median settling
time over the successful runs.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["success", "leaderboard", "leaderboard_markdown"]


def success(row: dict) -> bool:
    ts = row.get("settling_time_5_s")
    return ts is not None and math.isfinite(float(ts)) and not bool(row.get("left_beam"))


def leaderboard(rows: list[dict], controllers, families, physics_dt_s: float | None = None,
                notes: list[str] | None = None) -> dict:
    """``{"criterion", "families", "entries": [{controller, rank, overall, scores{family}, nsim,
    median_settling_time_5_s}]}``, best first; with ``physics_dt_s``, the study's physics step too;
    with ``notes`` (one-line caveats, e.g. :func:`~.families.family_note`), a ``notes`` list."""
    entries = []
    for c in controllers:
        scores, n, ts = {}, 0, []
        for f in families:
            sel = [r for r in rows if r["controller"] == c and r["family"] == f]
            ok = [success(r) for r in sel]
            scores[f] = float(np.mean(ok)) if sel else None
            n += len(sel)
            ts += [float(r["settling_time_5_s"]) for r, s in zip(sel, ok) if s]
        vals = [v for v in scores.values() if v is not None]
        entries.append({"controller": c, "overall": float(np.mean(vals)) if vals else None, "scores": scores,
                        "nsim": n, "median_settling_time_5_s": float(np.median(ts)) if ts else None})
    entries.sort(key=lambda e: (-(e["overall"] or 0.0), e["median_settling_time_5_s"] or math.inf))
    for i, e in enumerate(entries):
        e["rank"] = i + 1
    board = {"criterion": "settles to 5 % (held 1 s) and never reaches an end stop; score = fraction of runs",
             "families": list(families), "entries": entries}
    if physics_dt_s is not None:
        board["physics_dt_s"] = float(physics_dt_s)
    if notes:
        board["notes"] = list(notes)
    return board


def leaderboard_markdown(board: dict) -> str:
    fams = board["families"]
    head = "| rank | controller | overall | " + " | ".join(fams) + " | median t_s 5 % (s) |"
    sep = "|---:|---|---:|" + "---:|" * len(fams) + "---:|"
    lines = [head, sep]

    def pct(v):
        return "-" if v is None else f"{100 * v:.0f} %"

    for e in board["entries"]:
        ts = e["median_settling_time_5_s"]
        lines.append(f"| {e['rank']} | {e['controller']} | {pct(e['overall'])} | "
                     + " | ".join(pct(e["scores"][f]) for f in fams)
                     + f" | {'-' if ts is None else f'{ts:.2f}'} |")
    step = f" Physics step {1e3 * board['physics_dt_s']:g} ms." if "physics_dt_s" in board else ""
    notes = "".join(f"\nNote: {n}.\n" for n in board.get("notes", ()))
    return ("\n".join(lines) + "\n\nScore: the fraction of runs whose ball " + board["criterion"].split(";")[0] + "."
            + step + "\n" + notes)
