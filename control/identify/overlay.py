"""The spec overlay of an identified plant."""

from __future__ import annotations

import math

from .blocks import _spec_constants
from .data import IdentificationError
from .result import IdentificationResult

__all__ = ["overlay_values", "overlay_text", "ball_overlay_text"]


# --------------------------------------------------------------------------------------
# spec overlay
# --------------------------------------------------------------------------------------
def overlay_values(result: IdentificationResult, spec) -> dict[str, float]:
    """Spec fields that make ``matrices(spec', PHYSICAL)`` reproduce the identified model.

    Mapping (K, Ke, M, g, Rb and J_motor are kept from ``spec``)::

        rolling factor rf = g / A[1,2]   -> ball.contact_depth_m = Rb sqrt(0.4 / (rf - 1))
        J_bm = M g / A[3,0]              -> beam.inertia_kg_m2 = J_bm - J_motor
        K/R  = B[3] J_bm                 -> motor.resistance_ohm = K / (K/R)
        b    = -A[3,3] J_bm - (K/R) Ke   -> motor.damping_N_m_s_per_rad, or with the grey box's
                                            friction (--friction) motor_friction.viscous_N_m_s_per_rad,
                                            beside its coulomb_positive_N_m, coulomb_negative_N_m

    So A[1,2], A[3,0], A[3,3] and B[3] come back exactly; the other free entries of a
    structured or black-box model have no place in the physical model and are dropped, and
    so has the grey box's coupling length ``c`` (A[1,0], A[1,3], B[1]): the spec has no field
    for it (the model builder derives the ball's height above the hinge from the beam's
    geometry), so it is reported (:func:`overlay_text` names it in the note), not written.

    Raises
    ------
    IdentificationError
        When the estimate has no physical counterpart (rf <= 1.4, i.e. contact depth beyond
        the ball radius, J_bm below J_motor, K/R or b negative, A[3,0] <= 0).
    """
    c = _spec_constants(spec)
    a12, a30, a33, b3 = (result.entry(k) for k in ("A[1,2]", "A[3,0]", "A[3,3]", "B[3]"))
    if not a12 > 0:
        raise IdentificationError(f"A[1,2] = {a12:.4g} <= 0 has no physical rolling factor")
    rf = c["g"] / a12
    if not rf > 1.4:
        raise IdentificationError(f"rolling factor {rf:.4g} <= 1.4 would put the rail contact beyond the ball radius")
    if not a30 > 0:
        raise IdentificationError(f"A[3,0] = {a30:.4g}: the physical coupling (+M g / J_bm) must be positive")
    J = c["M"] * c["g"] / a30
    if not J > c["J_motor"]:
        raise IdentificationError(f"J_bm = {J:.4g} kg m^2 is below the motor's own inertia {c['J_motor']:.4g}")
    kr = b3 * J
    if not kr > 0:
        raise IdentificationError(f"K/R = {kr:.4g} must be positive")
    b = -a33 * J - kr * c["Ke"]
    if b < 0:
        raise IdentificationError(f"damping b = {b:.4g} N m s/rad is negative")
    out = {
        "ball.contact_depth_m": c["Rb"] * math.sqrt(0.4 / (rf - 1.0)),
        "beam.inertia_kg_m2": J - c["J_motor"],
        "motor.resistance_ohm": c["K"] / kr,
    }
    p = result.parameters
    if "coulomb_positive_N_m" in p:
        # identify --friction: b is the friction law's viscous part (models/friction.py), with both Coulomb levels
        for k in ("coulomb_positive_N_m", "coulomb_negative_N_m"):
            if not p[k] >= 0:
                raise IdentificationError(f"{k} = {p[k]:.4g} N m must not be negative")
        out["motor_friction.viscous_N_m_s_per_rad"] = b
        out["motor_friction.coulomb_positive_N_m"] = float(p["coulomb_positive_N_m"])
        out["motor_friction.coulomb_negative_N_m"] = float(p["coulomb_negative_N_m"])
    if "rolling_resistance_coefficient" in p:
        if not p["rolling_resistance_coefficient"] >= 0:
            raise IdentificationError("the rolling resistance coefficient must not be negative")
        out["ball.rolling_resistance_coefficient"] = float(p["rolling_resistance_coefficient"])
    else:
        out["motor.damping_N_m_s_per_rad"] = b
    return out


def overlay_text(result: IdentificationResult, spec, *, log_name: str = "LOG", base: str = "default") -> str:
    """A spec overlay (TOML text) of :func:`overlay_values`, for ``ballbeam simulate --spec``."""
    from ballbeam.models.spec import spec_to_toml
    vals = overlay_values(result, spec)
    src = f"identified from {log_name} by {result.method}"
    note = (f"{src}: fit x {result.fit_percent['x']:.1f} %, theta {result.fit_percent['theta']:.1f} % "
            f"({result.fit_kind}); K, Ke, M, g, Rb, J_motor kept from the base spec")
    c = result.parameters.get("coupling_length_m")
    if c is not None:
        se = result.stderr.get("coupling_length_m")
        note += (f"; coupling length c = {c:.5g} m" + (f" +- {se:.2g}" if se is not None else "")
                 + " identified but not written (no spec field)")
    return spec_to_toml(vals, base=base, note=note, sources={k: src for k in vals})


def ball_overlay_text(rolling_factor: float, stderr: float, spec, *, log_name: str = "LOG", base: str = "default",
                      prediction_fit_pct: float | None = None) -> str:
    """A spec overlay of the rolling factor from ``identify --method ball``: the contact depth that gives it,
    ``ball.contact_depth_m = Rb sqrt(0.4 / (rf - 1))`` (the spec's rolling factor ``1 + 0.4 (Rb / a1)^2`` solved
    for the rolling radius a1), the ball's radius kept from ``spec``.

    Raises
    ------
    IdentificationError
        For a rolling factor of 1.4 or less (the contact would lie beyond the ball's radius).
    """
    from ballbeam.models.spec import spec_to_toml
    rf = float(rolling_factor)
    if not rf > 1.4:
        raise IdentificationError(f"rolling factor {rf:.4g} <= 1.4 would put the rail contact beyond the ball radius; "
                                  f"no contact depth gives it")
    Rb = spec.ball.radius_m
    src = f"identified from {log_name} by the ball row: rolling factor {rf:.5g} +- {stderr:.2g}"
    note = src + (f", 10-step prediction fit {prediction_fit_pct:.1f} % on the held-out part"
                  if prediction_fit_pct is not None and math.isfinite(prediction_fit_pct) else "")
    return spec_to_toml({"ball.contact_depth_m": Rb * math.sqrt(0.4 / (rf - 1.0))}, base=base, note=note,
                        sources={"ball.contact_depth_m": src})
