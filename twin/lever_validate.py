"""``validate-linearisation --spec bb01``: the lever-arm MuJoCo model against its analytic linear model.

The method of :mod:`ballbeam.twin.validate`, on the closed-chain model: ``mjd_transitionFD`` at a
reduced step (Richardson over h and 2h) at the level equilibrium (beam level, ball at rest at its
centre, the hold voltage ``u0``), the motor current residualised, and the four slow modes that the
readout ``[x, x_dot, theta, theta_dot]`` sees kept (the contact and loop-closure modes are faster
than ``slow_cut_per_s``). The result is set entry by entry against
:func:`ballbeam.control.lever_arm.physical_model`, and, for information, the EE222 model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ballbeam.control.lever_arm import ee222_model, hold_voltage_V, physical_model
from ballbeam.models import lever_model as lm
from ballbeam.models.spec import RigSpec

from .validate import readout_jacobian, relative_errors, slow_model

__all__ = ["linearise_lever", "lever_report"]


def linearise_lever(spec: RigSpec, *, step_s: float = 1e-5, slow_cut_per_s: float = 300.0):
    """Continuous A (4x4), B (4x1) of the lever-arm MuJoCo model (friction off) about the level beam, and its
    four slow poles (:func:`ballbeam.twin.validate.slow_model`, the thesis rig's method)."""
    model = lm.load_lever_model(spec, friction=False)
    ix = lm.lever_indices(model)
    data = mujoco.MjData(model)
    sink = lm.contact_sink_m(model, ix)
    lm.place(model, data, ix, 0.0, 0.0, voltage=hold_voltage_V(spec), sink_m=sink)
    P = readout_jacobian(model, data.qpos.copy(), data.qvel.copy(), lambda probe: lm.state5(model, probe, ix)[:4])
    A4, B4, poles, _, _ = slow_model(model, data, ix.actuator, P, step_s=step_s, slow_cut_per_s=slow_cut_per_s)
    return A4, B4, poles


def lever_report(spec: RigSpec) -> dict:
    A, B, poles = linearise_lever(spec)
    phys = physical_model(spec)
    ee = ee222_model(spec)
    M = np.hstack([A, B])
    ref = np.hstack([phys.A, phys.B])
    err = relative_errors(M, ref)
    # entries that are structurally 1 or 0 carry no information; the dynamic rows are 1 and 3
    dyn = np.zeros_like(err, dtype=bool)
    dyn[[1, 3], :] = True
    dyn &= ref != 0
    return {"A_mujoco": A.tolist(), "B_mujoco": B.tolist(), "A_analytic": phys.A.tolist(), "B_analytic": phys.B.tolist(),
            "max_relative_error": float(np.nanmax(err[dyn])),
            "entry_errors": {f"[{i},{j}]": float(err[i, j]) for i, j in zip(*np.nonzero(dyn))},
            "ee222_a": float(ee.A[1, 2]), "mujoco_a": float(A[1, 2]),
            "ee222_servo_pole": float(ee.A[3, 3]), "poles": [complex(p).real for p in poles]}
