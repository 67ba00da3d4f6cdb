"""``nsim`` lever-arm twins (``layout = "lever_arm"``, Quanser's BB01) on one ``mujoco.batch.Batch``.

The batched counterpart of :class:`~ballbeam.twin.lever_plant.LeverPlant`, with the interface of
:class:`~ballbeam.twin.batch_rig.BatchRig` (``truth()``, ``step()``, ``nsim``, ``stop_x_m``,
``physics_dt_s``, ``nsub``, ``model``, ``ix``, ``batch``, ``mass_kg``), so that
:func:`~ballbeam.twin.batch_loop.run_loop` runs it unchanged; :func:`~ballbeam.twin.batch_loop.make_rig`
picks it by the spec's layout.

- The model is :func:`~ballbeam.models.lever_model.load_lever_model` at the spec's physics step (the
  BB01's 1 ms, what ``simulate --spec bb01`` runs) or ``LoopOptions.physics_dt_s``.
- The draws go in through :func:`~ballbeam.twin.batch_rig.apply_draws`, the thesis rig's mapping:
  the ball's mass and inertia, the beam's inertia, and on the servo's shaft (``LeverIndices.hinge_dof``)
  the armature ``Jeq``, the damping ``Beq`` and both Coulomb levels.
- Each simulation starts as ``LeverPlant.reset()``: at rest, the linkage closed at servo angle 0 and
  the ball at the beam's centre, sunk into its contacts (:func:`~ballbeam.models.lever_model.place`,
  :func:`~ballbeam.models.lever_model.contact_sink_m`); the end stop is
  :func:`~ballbeam.twin.lever_plant.end_stop_x_m`.
- :meth:`truth` gives the ball's position and the servo's angle (what the SRV02's encoder measures,
  the angle the controller is given), from :func:`~ballbeam.models.lever_model.true_state`.
"""

from __future__ import annotations

import numpy as np

from ballbeam.models import lever_model as lm

from .batch_rig import BatchRigBase, LoopOptions, RigDraws
from .lever_plant import end_stop_x_m

__all__ = ["LeverBatchRig"]


class LeverBatchRig(BatchRigBase):
    """``nsim`` lever-arm twins of ``spec``, each with its :class:`~ballbeam.twin.batch_rig.RigDraws`."""

    def __init__(self, spec, draws: RigDraws, control_dt_s: float, opts: LoopOptions, *, delay_substeps=None):
        if spec.layout != "lever_arm":
            raise ValueError(f"{spec.source}: LeverBatchRig needs a lever-arm spec (layout = {spec.layout!r})")
        model = lm.load_lever_model(spec, friction=opts.friction, physics_dt_s=opts.physics_dt_s)
        ix = lm.lever_indices(model)
        sink = lm.contact_sink_m(model, ix)
        self._setup(spec, model, ix, draws, control_dt_s, opts,
                    lambda d: lm.place(model, d, ix, 0.0, 0.0, voltage=0.0, sink_m=sink), delay_substeps)
        self.stop_x_m = end_stop_x_m(model, ix)

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """(ball position from the beam's centre m, servo load angle rad) of every simulation, now."""
        x, theta, _ = lm.true_state(self.qpos, self.ix, np)
        return x, theta
