"""The motor curve of a plant: its steady beam speed at each voltage of Table 6.2, beside the table.

Each row: the plant starts at rest, the row's voltage is held on the motor (no board, amplifier
or controller in between: the thesis measured the motor's own curve, Sec. 6.3), and the speed
is the mean over ``window_s`` once the motor has settled (its mechanical time constant
J_bm/(b + K Ke/R) is about 10 ms, its electrical one 0.34 ms). The beam turns freely: the
hinge has no range in the model, and the ball is taken out of the measurement so that neither
its torque on the beam nor the end stops distort it (the twin's contacts and the ball's
rolling-resistance tendon are switched off, so the ball falls clear of the beam; the nonlinear
plant's ball torque ``M g x cos(theta)`` is zeroed).

Voltages and speeds are reported in the rig's sign, as the table has them; the plant runs in
the model's (voltage ``polarity x V``, ``spec.motor_friction.polarity``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ballbeam.models.friction import row_tolerance
from ballbeam.models.spec import RigSpec

__all__ = ["MotorCurve", "motor_curve", "plot_motor_curve", "PLANTS"]

PLANTS = ("twin", "nonlinear")


@dataclass(frozen=True)
class MotorCurve:
    plant: str
    physics_dt_s: float
    voltage_V: np.ndarray          # rig sign, the table's first column
    speed_rad_s: np.ndarray        # the plant's steady speed, rig sign
    table_speed_rad_s: np.ndarray  # the table's second column

    @property
    def error_over_tolerance(self) -> np.ndarray:
        """|plant - table| over the row's tolerance max(10 %, 0.01 rad/s): < 1 passes."""
        return np.abs(self.speed_rad_s - self.table_speed_rad_s) / row_tolerance(self.table_speed_rad_s)

    def to_json(self) -> dict:
        e = self.error_over_tolerance
        return {"plant": self.plant, "physics_dt_s": self.physics_dt_s,
                "tolerance": "max(10 % of the table's speed, 0.01 rad/s)",
                "rows": [{"voltage_V": float(v), "speed_rad_s": float(w), "table_speed_rad_s": float(t),
                          "within_tolerance": bool(x < 1.0)}
                         for v, w, t, x in zip(self.voltage_V, self.speed_rad_s, self.table_speed_rad_s, e)],
                "max_error_over_tolerance": float(e.max()), "all_within_tolerance": bool(np.all(e < 1.0))}


def _free_plant(kind: str, spec: RigSpec, dt_s: float, physics_dt_s: float | None):
    from .sim import Chain, make_plant

    p = make_plant(kind, spec, dt_s, Chain(physics_dt_s=physics_dt_s))
    if kind == "twin":
        p.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        p.model.tendon_frictionloss[:] = 0.0    # the ball's rolling-resistance tendon ties it to the beam
    else:
        p.ball_torque_N = 0.0   # the ball's torque on the beam, M g x cos(theta), off
    return p


def motor_curve(spec: RigSpec, plant: str = "twin", *, table: np.ndarray | None = None,
                physics_dt_s: float | None = None, settle_s: float = 0.2, window_s: float = 0.2,
                progress=None) -> MotorCurve:
    """The plant's steady speed at each voltage of ``table`` (Table 6.2 by default); ``progress(done, total)``
    after each row."""
    from ballbeam.control.deadzone import load_table

    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r} ({', '.join(PLANTS)})")
    t = load_table() if table is None else np.asarray(table, dtype=float)
    dt = 1.0 / spec.sampling.control_rate_Hz
    p = _free_plant(plant, spec, dt, physics_dt_s)
    pol = spec.motor_friction.polarity
    n0, n1 = int(round(settle_s / dt)), int(round(window_s / dt))
    speeds = []
    for v in t[:, 0]:
        p.reset()
        u = pol * float(v)
        for _ in range(n0):
            p.step(u)
        th0 = p.full_state()[2]
        for _ in range(n1):
            p.step(u)
        speeds.append((p.full_state()[2] - th0) / (n1 * dt))
        if progress is not None:
            progress(len(speeds), t.shape[0])
    return MotorCurve(plant=plant, physics_dt_s=float(p.physics_dt_s), voltage_V=t[:, 0].copy(),
                      speed_rad_s=np.array(speeds), table_speed_rad_s=t[:, 1].copy())


def plot_motor_curve(curve: MotorCurve, path) -> None:
    """A PNG: the plant's curve over the table's, and each row's error against its tolerance."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    ax[0].plot(curve.voltage_V, curve.table_speed_rad_s, "ko", ms=4, label="Table 6.2")
    order = np.argsort(curve.voltage_V)
    ax[0].plot(curve.voltage_V[order], curve.speed_rad_s[order], "-", label=f"{curve.plant}")
    ax[0].set_xlabel("motor voltage (V, rig sign)")
    ax[0].set_ylabel("steady beam speed (rad/s)")
    ax[0].set_title("motor curve")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].bar(range(len(order)), curve.error_over_tolerance[order])
    ax[1].axhline(1.0, color="k", ls="--", lw=1, label="tolerance: max(10 %, 0.01 rad/s)")
    ax[1].set_xticks(range(len(order)), [f"{v:g}" for v in curve.voltage_V[order]], rotation=90, fontsize=6)
    ax[1].set_xlabel("row (V)")
    ax[1].set_ylabel("|error| / tolerance")
    ax[1].legend()
    fig.suptitle(f"{curve.plant} at a {curve.physics_dt_s * 1e3:g} ms physics step: largest error "
                 f"{curve.error_over_tolerance.max():.2f} of its tolerance")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
