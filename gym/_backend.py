"""The one adapter between the Gymnasium environments and the rest of ballbeam.

Every use of a twin, hardware or control internal by :mod:`ballbeam.gym` goes through this
module (the twins in :mod:`._twin`, the rig link in :mod:`._rig`, rendering in :mod:`._render`,
re-exported here). None of it holds arithmetic of the rig's own: it calls the single implementations.

- :func:`load_spec`, :func:`inner_dt_s`: the rig spec and the 1 kHz period;
- :class:`ScalarTwin`: the twin (``twin.sim.make_plant``) behind
  :class:`~ballbeam.control.closed_loop.ChainedPlant` (its ``sense``, ``actuate``, ``advance``),
  the command path :class:`~ballbeam.models.chain.CommandConditioner` and the calibration
  :meth:`~ballbeam.models.chain.ChainConstants.calibrate`, one inner tick at a time;
- :class:`BatchTwin`: ``mujoco.batch.Batch`` over the same plant's model and
  :class:`~ballbeam.models.chain.BatchChain` (condition, actuate, sense) on the same
  :class:`~ballbeam.models.chain.ChainConstants`, with each sub-env's noise the one its
  :class:`~ballbeam.models.chain.SignalChain` draws for its seed;
- :func:`make_controller`: ``control.construct.build_controller`` (every registered structure,
  preset and design file, as ``simulate --controller``), or a ``Design`` object;
- :func:`design_from_gains`: state-feedback gains as a design JSON ``simulate --controller`` loads;
- :class:`RigLink`: :class:`ballbeam.hardware.tick.Ticker` (one period of the 1 kHz loop) on a
  board, with the rate filter of the observation;
- :class:`Renderer`, :class:`HumanViewer`: ``twin.render.OffscreenRenderer`` and
  ``mujoco.viewer`` on the scene model.
"""

from __future__ import annotations

import numpy as np

from ._render import HumanViewer, Renderer
from ._rig import RigLink
from ._chain_draws import nominal_resolution
from ._twin import RATE_CUTOFF_HZ, BatchTwin, RateFilter, ScalarTwin, _cores, noise_spec

__all__ = ["load_spec", "inner_dt_s", "ScalarTwin", "BatchTwin", "make_controller", "design_from_gains",
           "RigLink", "Renderer", "HumanViewer", "RateFilter",
           "deadzone_many", "noise_spec", "nominal_resolution", "RATE_CUTOFF_HZ", "_cores"]


def load_spec(path: str | None):
    from ballbeam.models.spec import load_spec as _load
    return _load(path)


def inner_dt_s(spec) -> float:
    return 1.0 / spec.sampling.control_rate_Hz


# --- controllers ------------------------------------------------------------------------------
def make_controller(name_or_design, spec, dt_s: float, *, deadzone_comp: bool, anti_windup: bool = True,
                    plant_has_friction: bool = True):
    """(runtime controller, description) for a name ``build_controller`` knows (a registered structure:
    ``pid``, ``mpc``, ``feedback-linearisation``, ``sliding-mode``; a thesis preset; a design JSON)
    or a :class:`~ballbeam.control.presets.Design`: the controller ``ballbeam simulate --controller``
    builds, with the motor's voltage limit."""
    from ballbeam.control.construct import ControllerOptions, build_controller
    from ballbeam.control.presets import Design

    opts = ControllerOptions(voltage_limit_V=spec.motor_voltage_limit_V, anti_windup=anti_windup,
                             deadzone_comp="on" if deadzone_comp else "off", plant_has_friction=plant_has_friction)
    if isinstance(name_or_design, Design):
        from ballbeam.control.deadzone import DeadZoneCompensator
        from ballbeam.control.runtime import make_controller as _make

        d = name_or_design
        comp = DeadZoneCompensator(polarity=spec.motor_friction.polarity) if opts.wants_deadzone() else None
        ctrl = _make(d, dt_s, opts.voltage_limit_V, anti_windup=anti_windup, deadzone=comp)
        return ctrl, {**d.to_json(), "deadzone_comp": comp is not None, "anti_windup": anti_windup}
    return build_controller(str(name_or_design), spec, dt_s, opts)


def design_from_gains(spec, K, ki: float, *, label: str = "", variant: str = "physical") -> dict:
    """A design JSON (``DesignSpec`` keys) whose design is the state feedback ``u = -K x - ki x_I``.

    A single-input state feedback is fixed by its closed-loop poles (Ackermann), so the file
    holds the poles of ``[K, ki]`` on the spec's linear model of ``variant``, and
    ``ballbeam simulate --controller FILE`` recomputes the same gains from them. Raises
    ValueError where the gains do not stabilise that model (acker needs left-half-plane poles).
    """
    from ballbeam.control import design as dz
    from ballbeam.control.linear import ModelVariant, matrices
    from ballbeam.control.presets import DesignSpec, design

    v = ModelVariant(variant, "KKe", "standard")
    A, B, C, _ = matrices(spec, v)
    Aa, Ba = dz.integral_augment(A, B, C[:1])
    Kf = np.r_[np.asarray(K, dtype=float).ravel(), float(ki)][None, :]
    poles = np.linalg.eigvals(Aa - Ba @ Kf)
    if np.any(poles.real >= 0):
        raise ValueError(f"the gains do not stabilise the linear model (poles {np.round(poles, 3).tolist()})")
    # LAPACK gives a real matrix's complex eigenvalues as exact conjugate pairs, as design() requires
    fixed = [float(p.real) if p.imag == 0 else complex(p) for p in np.sort_complex(poles)]
    ds = DesignSpec("state_feedback", v, "acker", poles=tuple(fixed), integral=True, label=label)
    d = design(spec, ds, name="ars")
    err = np.max(np.abs(np.r_[d.K.ravel(), d.ki] - Kf.ravel()) / np.maximum(np.abs(Kf.ravel()), 1e-9))
    if err > 1e-5:
        raise ValueError(f"the poles do not give the gains back (relative error {err:.2e})")
    poles_json = [p if isinstance(p, float) else f"{p.real!r}{p.imag:+.17g}j" for p in fixed]
    return {"structure": "state_feedback", "variant": {"coupling": variant, "back_emf": "KKe", "order": "standard"},
            "method": "acker", "poles": poles_json, "integral": True, "label": label}


def deadzone_many(spec):
    """The vectorised dead-zone compensation the runtime controllers apply (Table 6.2 lookup)."""
    from ballbeam.control.deadzone import DeadZoneCompensator
    return DeadZoneCompensator(polarity=spec.motor_friction.polarity).many
