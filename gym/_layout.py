"""What the gym twins need of a rig layout, and the randomised model fields, in one place.

Both twins (:class:`~ballbeam.gym._twin.ScalarTwin`, :class:`~ballbeam.gym._twin.BatchTwin`) build
the plant of ``twin.sim.make_plant`` (the thesis' :class:`~ballbeam.twin.mujoco_plant.MujocoPlant`, or
for ``layout = "lever_arm"`` the BB01's :class:`~ballbeam.twin.lever_plant.LeverPlant`) and take from
it the model, its indices, the physics steps a period, the contact sink and the end stops'
position. A batch places each sub-env's ball through that same plant's ``reset`` and copies the
state out, so the one layout-specific piece left is :class:`Layout`'s ``truth`` over a batch's
``qpos``: ``twin.batch_loop.true_state`` on the thesis' beam, ``models.lever_model.true_state``
(ball, servo angle, beam angle alpha) on the lever arm.

:class:`ModelDraws` maps an episode's randomisation factors to model fields: the ball's mass and
inertia, the beam's inertia, the motor's armature and damping scaled from the compiled values
(the index names are the same on both layouts: a lever arm's ``hinge_dof`` is its servo's), and
the Coulomb levels ``c+ = f+ c+_spec``, ``c- = f- c-_spec`` through the studies' one mapping
``twin.batch_loop.asymmetric_friction`` (a symmetric ``frictionloss`` of the mean plus a constant
hinge torque of minus half the difference), relative to the compiled model, which carries the
spec's law (the frictionloss, and on the thesis' rig the dcmotor's cogging), as
``twin.batch_loop.BatchRig`` applies a robustness study's draws.
"""

from __future__ import annotations

import numpy as np

from ballbeam.twin.batch_loop import hinge_friction, true_state

__all__ = ["Layout", "ModelDraws", "SCALED_FIELDS", "MODEL_FIELDS"]

#: Model fields scaled by a factor: (MjModel field, index name in the layout's indices, factor name).
SCALED_FIELDS = (("body_mass", "ball_body", "ball_mass"), ("body_inertia", "ball_body", "ball_mass"),
                 ("body_inertia", "beam_body", "beam_inertia"), ("dof_armature", "hinge_dof", "motor_inertia"),
                 ("dof_damping", "hinge_dof", "damping"))
#: Every model field a draw writes (the friction's ``frictionloss`` last).
MODEL_FIELDS = tuple(dict.fromkeys(f for f, _, _ in SCALED_FIELDS)) + ("dof_frictionloss",)


class Layout:
    """The layout of ``spec`` as the batched twin reads it, from the scalar twin's ``plant``."""

    def __init__(self, spec, plant):
        self.lever = getattr(spec, "layout", "direct") == "lever_arm"
        ix = self.ix = plant.ix
        if self.lever:
            from ballbeam.models.lever_model import true_state as lever_true_state
            self._truth = lambda q: lever_true_state(q, ix, np)
        else:
            from ballbeam.models.model import hinge_origin_m
            origin = hinge_origin_m(plant.model, ix).tolist()
            self._truth = lambda q: (*true_state(q, ix, origin), None)

    def truth(self, qpos: np.ndarray):
        """(ball position along the beam m, measured angle rad, beam angle alpha rad or None) from
        ``qpos`` of shape (..., nq): the measured angle is the beam's on the thesis' rig, the servo's
        on a lever arm (whose alpha follows from the linkage; None on the thesis' rig, where it is theta)."""
        return self._truth(qpos)


class ModelDraws:
    """An episode's randomisation factors as model fields of ``model`` (compiled from ``spec`` with
    or without the motor's ``friction``)."""

    def __init__(self, model, ix, spec, friction: bool):
        from ballbeam.models.friction import FrictionLaw

        self.hinge_dof = int(ix.hinge_dof)
        self._scaled = [(f, getattr(ix, i), name, np.array(getattr(model, f)[getattr(ix, i)]))
                        for f, i, name in SCALED_FIELDS]
        self.law = FrictionLaw.from_spec(spec, friction)
        self.frictionloss0 = float(model.dof_frictionloss[self.hinge_dof])

    def coulomb_N_m(self, factors: dict) -> tuple[float, float]:
        """The drawn Coulomb levels (c+, c-) (N m at the hinge, model sign)."""
        return (self.law.coulomb_positive_N_m * factors["coulomb_pos"],
                self.law.coulomb_negative_N_m * factors["coulomb_neg"])

    def friction(self, factors: dict | None) -> tuple[float, float]:
        """(hinge ``frictionloss``, applied hinge torque N m) of a draw; (compiled, 0) for None."""
        if factors is None:
            return self.frictionloss0, 0.0
        loss, bias = hinge_friction(self.frictionloss0, self.law, *self.coulomb_N_m(factors))
        return float(loss), float(bias)

    def fields(self, factors: dict | None) -> list[tuple[str, int, np.ndarray | float]]:
        """(MjModel field, index, value) of every field a draw sets (the nominal ones for None)."""
        out = [(f, i, nom if factors is None else nom * factors[name]) for f, i, name, nom in self._scaled]
        out.append(("dof_frictionloss", self.hinge_dof, self.friction(factors)[0]))
        return out
