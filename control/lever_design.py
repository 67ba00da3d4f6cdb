"""The lever-arm layout's designs as requests: what ``ballbeam design --spec bb01`` computes and saves.

A :class:`LeverDesignRequest` names the model an LQR is designed on (``physical`` or EE222's
``ee222``, :data:`~ballbeam.control.lever_arm.LEVER_DESIGNS`) and its weights;
:func:`design_report` computes it (:func:`~ballbeam.control.lever_arm.design_lqr`) and says what
it is (gains, closed-loop poles, controllability); ``--save`` writes the request as JSON
(structure ``lever_lqr``), which ``--controller FILE`` builds again on the spec it is run with
(:func:`build_from_file`), as a thesis design file is.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import lever_arm as la

__all__ = ["LeverDesignRequest", "design_report", "build_from_file", "STRUCTURE"]

#: the ``structure`` of a lever-arm design file (control.construct registers its loader)
STRUCTURE = "lever_lqr"


@dataclass(frozen=True)
class LeverDesignRequest:
    """An LQR with integral action for a lever-arm rig: the model and the weights on x^2, u^2 and the
    integral of the x error (default the EE222 score's 1800 and 5, :func:`~ballbeam.control.lever_arm.design_lqr`)."""

    preset: str = "lqr"
    q_x: float = la.EE222_Q_TRACKING
    r_u: float = la.EE222_R_INPUT
    q_i: float = 2000.0

    def __post_init__(self):
        from .presets import DesignError

        if self.preset not in la.LEVER_DESIGNS:
            raise DesignError(f"unknown lever-arm design {self.preset!r}: {', '.join(la.LEVER_DESIGNS)}")
        for name in ("q_x", "r_u", "q_i"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and (v > 0 if name == "r_u" else v >= 0)):
                raise DesignError(f"lever-arm design: {name} must be a {'positive' if name == 'r_u' else 'non-negative'} "
                                  f"number, got {v!r}")

    @property
    def model(self) -> str:
        return la.LEVER_DESIGNS[self.preset]

    def to_json(self) -> dict:
        return {"structure": STRUCTURE, **asdict(self)}

    @classmethod
    def from_json(cls, data, where: str = "design file") -> "LeverDesignRequest":
        from .presets import DesignError

        if not isinstance(data, dict) or data.get("structure") != STRUCTURE:
            raise DesignError(f"{where}: not a lever-arm design (structure {STRUCTURE!r})")
        keys = set(data) - {"structure"}
        known = set(asdict(cls()))
        if keys - known:
            raise DesignError(f"{where}: unknown field {sorted(keys - known)[0]!r}")
        return cls(**{k: data[k] for k in keys})

    def design(self, spec, dt_s: float | None = None, voltage_limit_V: float | None = None) -> la.LeverLQR:
        return la.design_lqr(spec, dt_s, q_x=self.q_x, r_u=self.r_u, q_i=self.q_i, model=self.model,
                             voltage_limit_V=voltage_limit_V)


def design_report(spec, request: LeverDesignRequest, dt_s: float | None = None) -> dict:
    """What ``design --spec bb01`` prints: the request, the model's A and B, the gains and the
    closed-loop poles (z-plane, of the integral-augmented loop) at the sample time."""
    from .linear import controllability

    d = request.design(spec, dt_s)
    lm = la.physical_model(spec) if request.model == "physical" else la.ee222_model(spec)
    n = d.Ad.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = d.Ad
    Aa[n, 0] = d.dt_s          # the integral of the x error, forward Euler as the controller sums it
    Aa[n, n] = 1.0
    Ba = np.vstack([d.Bd, [[0.0]]])
    zp = np.linalg.eigvals(Aa - Ba @ d.K)
    ctr = controllability(lm.A, lm.B)
    return {"name": request.preset, "structure": STRUCTURE, "request": request.to_json(),
            "state_order": ["x", "x_dot", "theta", "theta_dot", "x_integral"],
            "model": {"name": request.model, "A": lm.A.tolist(), "B": lm.B.ravel().tolist()},
            "dt_s": d.dt_s, "K": d.K.ravel().tolist(), "L": d.L.tolist(), "u0_V": d.u0_V,
            "poles_z": [[float(z.real), float(z.imag)] for z in zp],
            "controllability": ctr._asdict()}


def build_from_file(path, spec, dt_s, options, deadzone):
    """``--controller FILE`` for a lever-arm design file (control.construct's loader for ``lever_lqr``)."""
    from .presets import DesignError

    from ballbeam.models.files import InputFileError, read_json

    try:
        data = read_json(path, "design")
    except InputFileError as exc:
        raise DesignError(str(exc)) from None
    req = LeverDesignRequest.from_json(data, str(path))
    if spec.layout != "lever_arm":
        raise DesignError(f"{path} is a lever-arm design (layout = \"lever_arm\", e.g. --spec bb01); "
                          f"{spec.source} is a {spec.layout} rig")
    ctrl, desc = la.build_lever(req.preset, spec, dt_s, options, design=req.design(spec, dt_s, options.voltage_limit_V))
    return ctrl, {**desc, "name": Path(path).stem, "request": req.to_json()}
