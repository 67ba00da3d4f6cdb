"""What both MJCF generators share: number formatting, contact faces and classes, the physics step.

:mod:`ballbeam.models.build` (the thesis' direct-drive rig) and :mod:`ballbeam.models.build_lever`
(the lever-arm layout, Quanser's BB01) both import this module; neither imports the other's
helpers.

- :func:`fmt`, :func:`vec`, :func:`quat_x`, :func:`lookat`: every number of the generated files
  in one fixed format (deterministic bytes);
- :func:`contact_face`, :func:`contact_defaults`: what the ball touches and the contact settings
  validated for rolling (models/README.md, "Contact"), for the thesis' rails and the BB01's track;
- the physics step: :func:`physics_dt_s_for` (the run's step: the one asked for, else the spec's
  ``sampling.physics_dt_s``, which the MJCF's ``<option timestep>`` is written from) and
  :func:`friction_solref` (the deadbeat friction constraint's time constant, 2 of those steps).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fmt", "vec", "quat_x", "lookat", "contact_face", "contact_defaults", "physics_dt_s_for",
           "friction_solref", "CONTACT_SOLREF", "CONTACT_FRICTION", "FRICTION_SOLIMP", "FRICTION_TIMECONST_STEPS"]

#: Contact settings that roll right (models/README.md, "Contact"): measured, not derived.
CONTACT_SOLREF = (0.002, 1.0)
CONTACT_FRICTION = 1.0
#: impedance of the Coulomb friction constraints (the hinge's, the rolling resistance's): MuJoCo's largest
#: (0.9999). Below breakaway the soft constraint lets the shaft creep at (1 - d)/d x (torque/J)/b_ref
#: (models/README.md, "Friction")
FRICTION_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: time constant of the friction constraint, in physics steps: 2 steps, the smallest MuJoCo allows
#: (refsafe), gives the reference damping b_ref = 2/(d timeconst) = 1/h, i.e. a deadbeat stick: a
#: shaft below breakaway is brought to rest in one step (:func:`friction_solref`)
FRICTION_TIMECONST_STEPS = 2.0


def physics_dt_s_for(spec, physics_dt_s: float | None = None) -> float:
    """The physics step of a run (s): ``physics_dt_s`` where one is asked for, else the spec's
    ``sampling.physics_dt_s`` (the one default: the MJCF's timestep, the plants', the batch's, the gym's)."""
    return float(spec.sampling.physics_dt_s if physics_dt_s is None else physics_dt_s)


def friction_solref(physics_dt_s: float) -> tuple[float, float]:
    """``solreffriction`` of the friction constraints for a physics step (time constant, damping ratio)."""
    return (FRICTION_TIMECONST_STEPS * physics_dt_s, 1.0)


def fmt(v: float) -> str:
    """A float in the fixed format of every number in the generated files (12 significant digits)."""
    s = f"{float(v):.12g}"
    return "0" if s == "-0" else s


def vec(*vals: float) -> str:
    """Numbers in :func:`fmt`'s format, space-separated (an MJCF vector attribute)."""
    return " ".join(fmt(v) for v in vals)


def quat_x(angle: float) -> str:
    """The quaternion of a rotation by ``angle`` about x."""
    return vec(math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


def lookat(pos, target, up=(0.0, 0.0, 1.0)) -> str:
    """``xyaxes`` of a camera at ``pos`` looking at ``target``."""
    p, tg, u = (np.asarray(a, dtype=float) for a in (pos, target, up))
    fwd = tg - p
    fwd /= np.linalg.norm(fwd)
    x = np.cross(fwd, u)
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return vec(*x, *y)


def contact_face(cls: str, side: int, phi: float, contact_y: float, contact_z: float, *, x: float,
                 half_length: float, thickness: float, width: float) -> str:
    """A contact face of class ``cls`` (named ``<cls>_left``/``_right``): a thin box along the beam whose
    top face is tangent to the ball at its contact (``side contact_y``, ``contact_z``), its normal ``side phi``
    from the vertical; centred at ``x`` along the beam. The thesis' rails and the BB01's track alike."""
    ang = side * phi
    nrm = (0.0, -math.sin(ang), math.cos(ang))
    cy = side * contact_y - nrm[1] * thickness / 2
    cz = contact_z - nrm[2] * thickness / 2
    name = f"{cls}_left" if side > 0 else f"{cls}_right"
    return (f'<geom name="{name}" class="{cls}" size="{vec(half_length, width / 2, thickness / 2)}" '
            f'pos="{vec(x, cy, cz)}" quat="{quat_x(ang)}"/>')


def contact_defaults(cls: str) -> str:
    """The default classes of what the ball touches (``cls``, with its ``stop`` child) and of the ball:
    the contact settings validated for rolling (README, "Contact"), for the thesis' rails and the BB01's track."""
    return f"""      <!-- everything the ball touches: condim 3, friction 1, solref 2 ms critically damped, no margin -->
      <default class="{cls}">
        <geom type="box" group="3" contype="0" conaffinity="1" condim="3" friction="{fmt(CONTACT_FRICTION)} 0 0"
              solref="{vec(*CONTACT_SOLREF)}" margin="0" gap="0" rgba="0.9 0.3 0.2 0.4"/>
        <default class="stop">
          <!-- rgba back to MuJoCo's default so the material's colour shows, not {cls}'s -->
          <geom group="2" material="aluminium" rgba="0.5 0.5 0.5 1"/>
        </default>
      </default>
      <default class="ball">
        <geom type="sphere" group="2" contype="1" conaffinity="0" condim="3" friction="{fmt(CONTACT_FRICTION)} 0 0"
              solref="{vec(*CONTACT_SOLREF)}" margin="0" gap="0" material="steel"/>
      </default>"""
