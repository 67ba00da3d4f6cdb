"""Designed controllers as policies: ``policy_from_controller(name_or_design, env)``.

The runtime controllers take the *measured* ball position and beam angle every inner period
(1 kHz) and compute their own rates and estimates. The observation carries exactly those
measurements (``obs[0]`` and ``obs[2]``, the calibrated readings of the sample), so the
policy feeds them to the same controller object ``ballbeam simulate --controller`` builds
(:func:`ballbeam.control.construct.build_controller`: a thesis preset, ``pid``, ``mpc``,
``feedback-linearisation``, ``sliding-mode``, any registered structure, or a design JSON of
any of them; or a :class:`~ballbeam.control.presets.Design`), with the env's reference at
that sample.

Design choice: a controller runs at its own period, so the policy needs an env that steps
at that period, ``env_step_s = 0.001`` (``gym.make("ballbeam/BallBeam-v0", env_step_s=0.001)``);
with a longer env step the controller would see one sample in ten and not be the controller
``simulate`` runs, so that is refused with a one-line ValueError rather than silently
resampled. The controller's reset follows the env's: the policy resets it whenever the env
is at its first sample. Dead-zone compensation is on where the env's plant has the motor's
friction (as ``--deadzone-comp auto``).

The action is the controller's volts over the env's scale ``v_max``
(:func:`~ballbeam.gym.spaces.action_from_volts`), in float64 rather than the space's float32, so that
the env applies the controller's volts to the last place (a float32 action would move them by up to
7e-7 V, enough to flip a 12-bit output code now and then and part the env from ``simulate``).

For a vector env the policy holds one controller per sub-env (the scalar objects; the
batched controller of ``control.batch`` would be the fast path).
"""

from __future__ import annotations

import numpy as np

from . import _backend as B
from .spaces import action_from_volts

__all__ = ["ControllerPolicy", "policy_from_controller"]


class ControllerPolicy:
    """``policy(obs) -> action`` running one runtime controller per (sub-)env."""

    def __init__(self, name_or_design, env, *, deadzone_comp: bool | None = None, anti_windup: bool = True):
        u = env.unwrapped
        self.env = u
        self.vector = hasattr(u, "num_envs")
        o = u.options
        if abs(o.env_step_s - u.inner_dt_s) > 1e-12:
            raise ValueError(f"a runtime controller runs every {u.inner_dt_s} s: make the env with "
                             f"env_step_s={u.inner_dt_s} (it has {o.env_step_s})")
        comp = o.friction if deadzone_comp is None else bool(deadzone_comp)
        n = u.num_envs if self.vector else 1
        made = [B.make_controller(name_or_design, u.rig_spec, u.inner_dt_s, deadzone_comp=comp,
                                  anti_windup=anti_windup, plant_has_friction=o.friction) for _ in range(n)]
        self.controllers = [c for c, _ in made]
        self.description = made[0][1]

    def __call__(self, obs):
        u = self.env
        if not self.vector:
            c = self.controllers[0]
            if u.sample_index == 0:
                c.reset()
            return action_from_volts([c.step(float(obs[0]), float(obs[2]), float(u.reference_m))], u.v_max)
        obs = np.asarray(obs)
        out = np.empty((len(self.controllers), 1))
        for i, c in enumerate(self.controllers):
            if u.sample_index[i] == 0:
                c.reset()
            out[i, 0] = c.step(float(obs[i, 0]), float(obs[i, 2]), float(u.reference_m[i]))
        return action_from_volts(out, u.v_max)


def policy_from_controller(name_or_design, env, *, deadzone_comp: bool | None = None,
                           anti_windup: bool = True) -> ControllerPolicy:
    """A thesis preset (``"4.6"``, ...), a registered structure (``"pid"``, ``"mpc"``,
    ``"feedback-linearisation"``, ``"sliding-mode"``), a design JSON or a ``Design`` as a policy for ``env``.

    Raises
    ------
    ValueError
        When the env's step is not the controller's period (see the module docstring).
    """
    return ControllerPolicy(name_or_design, env, deadzone_comp=deadzone_comp, anti_windup=anti_windup)
