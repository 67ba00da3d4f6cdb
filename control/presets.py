"""Designs: the thesis' gain presets and free designs, computed from the rig spec.

A :class:`DesignSpec` says what to design (structure, method, poles or weights, model
variant); :func:`design` computes it on the spec's linear model and returns a
:class:`Design` holding the gains and the poles. The presets of rig-facts' gain table are
``DesignSpec`` values named after the thesis' sections; nothing about them is typed in
except the design inputs the thesis states.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from ballbeam.models.spec import RigSpec

from . import design as dz
from .linear import STATES, STATES_REDUCED, ModelVariant, matrices

__all__ = ["DesignSpec", "Design", "design", "PRESETS", "preset", "DesignError", "load_design_spec"]

Structure = Literal["state_feedback", "full_observer", "reduced_observer"]


class DesignError(ValueError):
    """A design request that cannot be met (bad poles, wrong sizes, unknown preset)."""


@dataclass(frozen=True)
class DesignSpec:
    """What to design.

    Attributes
    ----------
    structure : "state_feedback", "full_observer" or "reduced_observer"
    variant : ModelVariant
        The model the gains are computed on. Reduced-order designs need ``order="reduced"``.
    method : "acker", "place" or "lqr"
        Gain method of the state feedback.
    poles : sequence of complex, optional
        Closed-loop poles (with the integral pole last when ``integral``).
    Q, R : optional
        LQR weights (Q over the augmented state when ``integral``).
    integral : bool
        Augment with the integral of the ball position error.
    observer_method : "place", "diagonal", "lqe" or None
        ``diagonal`` (reduced order only): L = (A_bb - diag(poles)) A_ab^-1, which gives each
        estimated state its own pole.
    observer_poles : optional
    observer_scale : float, optional
        Observer poles as this multiple of the feedback's poles (the thesis' "22 x").
    G, Qn, Rn : optional
        LQG: process noise input (``"B"``, ``"A_ba"`` or a matrix), its intensity, and the
        measurement noise covariance.
    label : str
        Human-readable description.
    """

    structure: Structure
    variant: ModelVariant
    method: Literal["acker", "place", "lqr"] = "lqr"
    poles: tuple | None = None
    Q: tuple | None = None
    R: float | tuple | None = None
    integral: bool = True
    observer_method: Literal["place", "diagonal", "lqe"] | None = None
    observer_poles: tuple | None = None
    observer_scale: float | None = None
    G: str | tuple | None = None
    Qn: float | tuple | None = None
    Rn: tuple | None = None
    label: str = ""


@dataclass(frozen=True)
class Design:
    """Gains and poles of a design (``u = -K x - ki x_I``).

    ``K`` is in the state order of ``variant.order`` (``state_names``); for the reduced-order
    structure ``K = [ka, kb]`` with ``ka`` on the measured ``[x, theta]``.
    """

    name: str
    spec: DesignSpec = field(repr=False)
    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    C: np.ndarray = field(repr=False)
    K: np.ndarray
    ki: float | None
    L: np.ndarray | None
    poles: np.ndarray
    observer_poles: np.ndarray | None

    @property
    def structure(self) -> str:
        return self.spec.structure

    @property
    def variant(self) -> ModelVariant:
        return self.spec.variant

    @property
    def state_names(self) -> tuple[str, ...]:
        return STATES if self.variant.order == "standard" else STATES_REDUCED

    @property
    def K_standard(self) -> np.ndarray:
        """K in the standard order [x, x_dot, theta, theta_dot]."""
        if self.variant.order == "standard":
            return self.K.copy()
        k = self.K.ravel()
        return np.array([[k[0], k[2], k[1], k[3]]])

    def to_json(self) -> dict:
        """A JSON-ready dict: K, ki, L, poles, observer_poles, model and the rest."""
        def cplx(v):
            return [float(z.real) if abs(z.imag) < 1e-9 else [float(z.real), float(z.imag)] for z in v]
        out = {
            "name": self.name,
            "label": self.spec.label,
            "structure": self.structure,
            "method": self.spec.method,
            "model": {"coupling": self.variant.coupling, "back_emf": self.variant.back_emf,
                      "order": self.variant.order, "A": self.A.tolist(), "B": self.B.ravel().tolist()},
            "state_order": list(self.state_names),
            "K": self.K.ravel().tolist(),
            "ki": self.ki,
            "L": None if self.L is None else self.L.tolist(),
            "poles": cplx(self.poles),
            "observer_poles": None if self.observer_poles is None else cplx(self.observer_poles),
        }
        if self.structure == "reduced_observer":
            out["ka"] = self.K.ravel()[:2].tolist()
            out["kb"] = self.K.ravel()[2:].tolist()
        return out


def _sorted(e: np.ndarray) -> np.ndarray:
    e = np.asarray(e, dtype=complex)
    return e[np.lexsort((e.imag, e.real))]


def _poles(p, n: int, what: str) -> np.ndarray:
    if p is None:
        raise DesignError(f"{what}: poles are required")
    arr = np.asarray(p, dtype=complex).ravel()
    if arr.size != n:
        raise DesignError(f"{what}: expected {n} poles, got {arr.size}")
    try:
        dz.check_poles(arr, what)    # finite, at most 1e6 rad/s (control/design.py says why)
    except ValueError as exc:
        raise DesignError(str(exc)) from None
    if np.any(arr.real >= 0):
        raise DesignError(f"{what}: poles must have negative real parts, got {p}")
    # complex poles must come in conjugate pairs
    if not np.allclose(np.sort_complex(arr), np.sort_complex(arr.conj())):
        raise DesignError(f"{what}: complex poles must come in conjugate pairs")
    return arr


def _matrix(M, n: int, what: str) -> np.ndarray:
    arr = np.asarray(M, dtype=float)
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise DesignError(f"{what}: expected a {n}x{n} matrix or {n} diagonal entries, got shape {arr.shape}")
    return arr


def design(spec: RigSpec, ds: DesignSpec, name: str = "custom") -> Design:
    """Compute a design on the linear model of ``spec``.

    Parameters
    ----------
    spec : RigSpec
    ds : DesignSpec
    name : str

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Wrong sizes, poles in the right half plane, a reduced-order design on the standard
        state order, or an uncontrollable request.
    """
    if ds.structure == "reduced_observer" and ds.variant.order != "reduced":
        raise DesignError("a reduced-order design needs the state order [x, theta, x_dot, theta_dot] (order='reduced')")
    A, B, C, _ = matrices(spec, ds.variant)
    n = A.shape[0]
    Ct = C[:1]  # the tracked output: ball position
    Aa, Ba = dz.integral_augment(A, B, Ct) if ds.integral else (A, B)
    na = Aa.shape[0]
    try:
        if ds.method in ("acker", "place"):
            p = _poles(ds.poles, na, "feedback")
            Kfull = dz.acker(Aa, Ba, p) if ds.method == "acker" else dz.place(Aa, Ba, p)
        elif ds.method == "lqr":
            if ds.Q is None or ds.R is None:
                raise DesignError("lqr: Q and R are required")
            Q = _matrix(ds.Q, na, "Q")
            R = np.atleast_2d(np.asarray(ds.R, dtype=float))
            if np.any(np.linalg.eigvalsh((Q + Q.T) / 2) < -1e-12) or np.any(np.linalg.eigvalsh(R) <= 0):
                raise DesignError("lqr: Q must be positive semidefinite and R positive definite")
            Kfull, _, _ = dz.lqr(Aa, Ba, Q, R)
        else:
            raise DesignError(f"unknown method {ds.method!r} (acker, place, lqr)")
    except DesignError:
        raise
    except Exception as exc:  # python-control's own complaints (uncontrollable, multiplicity)
        raise DesignError(f"{ds.method}: {exc}") from None
    K = Kfull[:, :n]
    ki = float(Kfull[0, n]) if ds.integral else None
    poles = _sorted(dz.closed_loop_poles(Aa, Ba, Kfull))

    L = None
    obs_poles = None
    if ds.structure == "state_feedback":
        if ds.observer_method is not None:
            raise DesignError("state_feedback has no observer")
    else:
        reduced = ds.structure == "reduced_observer"
        nb = 2 if reduced else n
        if ds.observer_method in ("place", "diagonal"):
            if ds.observer_scale is not None:
                base = np.asarray(ds.poles if ds.poles is not None else [], dtype=complex)
                if not ds.integral:
                    op = ds.observer_scale * base
                else:
                    op = ds.observer_scale * base[:n]
                if op.size != nb:
                    raise DesignError(f"observer_scale needs {nb} feedback poles to scale")
                op = _poles(op, nb, "observer (observer_scale x the feedback's)")
            else:
                op = _poles(ds.observer_poles, nb, "observer")
            try:
                if reduced:
                    if ds.observer_method == "diagonal":
                        _, Aab, _, Abb, _, _ = dz.partition(A, B, 2)
                        L = (Abb - np.diag(op.real)) @ np.linalg.inv(Aab)
                    else:
                        L = dz.reduced_observer_place(A, B, op, 2)
                else:
                    if ds.observer_method == "diagonal":
                        raise DesignError("the diagonal observer is for the reduced-order structure")
                    L = dz.observer_place(A, C, op)
            except DesignError:
                raise
            except Exception as exc:
                raise DesignError(f"observer {ds.observer_method}: {exc}") from None
        elif ds.observer_method == "lqe":
            if ds.Qn is None or ds.Rn is None:
                raise DesignError("lqe: Qn and Rn are required")
            Aaa, Aab, Aba, Abb, Bav, Bbv = dz.partition(A, B, 2)
            if isinstance(ds.G, str):
                G = {"B": Bbv if reduced else B, "A_ba": Aba}.get(ds.G)
                if G is None or (ds.G == "A_ba" and not reduced):
                    raise DesignError(f"unknown process noise input G={ds.G!r}")
            elif ds.G is None:
                G = np.eye(nb)
            else:
                G = np.atleast_2d(np.asarray(ds.G, dtype=float))
            Rn = _matrix(ds.Rn, 2, "Rn")
            try:
                L = (dz.reduced_observer_lqe(A, B, G, ds.Qn, Rn, 2) if reduced
                     else dz.observer_lqe(A, G, C, ds.Qn, Rn))
            except Exception as exc:
                raise DesignError(f"lqe: {exc}") from None
        else:
            raise DesignError(f"{ds.structure} needs observer_method 'place', 'diagonal' or 'lqe'")
        if reduced:
            _, Aab, _, Abb, _, _ = dz.partition(A, B, 2)
            obs_poles = _sorted(np.linalg.eigvals(Abb - L @ Aab))
        else:
            obs_poles = _sorted(np.linalg.eigvals(A - L @ C))
    return Design(name=name, spec=ds, A=A, B=B, C=C, K=K, ki=ki, L=L, poles=poles, observer_poles=obs_poles)


_CH4 = ModelVariant("thesis", "KKe", "standard")
_CH5 = ModelVariant("thesis", "K2", "standard")
_RED = ModelVariant("thesis", "K2", "reduced")

#: The thesis' designs (rig-facts' gain table), by section.
PRESETS: dict[str, DesignSpec] = {
    "4.4.1": DesignSpec("state_feedback", _CH4, "acker", poles=(-2, -2, -5, -1, -10),
                        label="full state feedback, pole placement + integral (Sec. 4.4.1)"),
    "4.4.2": DesignSpec("state_feedback", _CH4, "lqr", Q=(10, 1, 10, 1, 10), R=0.05,
                        label="full state feedback, LQR + integral (Sec. 4.4.2)"),
    "4.5.1": DesignSpec("full_observer", _CH4, "acker", poles=(-2, -2, -5, -1, -10),
                        observer_method="place", observer_poles=(-44, -44, -110, -22),
                        label="full-order observer by poles, 22 x [-2,-2,-5,-1] (Sec. 4.5.1)"),
    "4.5.2": DesignSpec("full_observer", _CH4, "lqr", Q=(10, 1, 10, 1, 10), R=0.05,
                        observer_method="lqe", G="B", Qn=1000.0, Rn=(5e-4, 1e-6),
                        label="LQR + LQG full-order observer (Sec. 4.5.2)"),
    "4.6": DesignSpec("reduced_observer", _RED, "lqr", Q=(10, 10, 10, 10, 2), R=0.05,
                      observer_method="lqe", G="A_ba", Qn=10.0, Rn=(1.0, 0.01),
                      label="reduced-order LQR + LQG (Sec. 4.6), the thesis' best design"),
    "5.3.1": DesignSpec("state_feedback", _CH5, "acker", poles=(-5, -5, -5, -8), integral=False,
                        label="closed-loop identification feedback (Sec. 5.3.1)"),
    "5.4.1": DesignSpec("full_observer", _CH5, "acker", poles=(-3, -3, -8, -5), integral=False,
                        observer_method="place", observer_scale=20.0,
                        label="full-order observer identification loop, observer 20 x (Sec. 5.4.1)"),
    "5.5.1": DesignSpec("reduced_observer", _RED, "acker", poles=(-5, -5, -5, -8), integral=False,
                        observer_method="diagonal", observer_poles=(-150, -240),
                        label="reduced-order identification loop (Sec. 5.5.1)"),
}


def preset(spec: RigSpec, name: str, *, coupling: str | None = None) -> Design:
    """The design of a thesis preset, optionally on the other coupling sign.

    Raises
    ------
    DesignError
        For an unknown preset name.
    """
    if name not in PRESETS:
        raise DesignError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    ds = PRESETS[name]
    if coupling is not None:
        ds = replace(ds, variant=replace(ds.variant, coupling=coupling))
    return design(spec, ds, name=name)


def load_design_spec(path: str | Path) -> DesignSpec:
    """A :class:`DesignSpec` from a JSON file (the keys of DesignSpec; ``variant`` as a dict).

    Raises
    ------
    DesignError
        For a missing file, bad JSON or unknown keys.
    """
    from ballbeam.models.files import InputFileError, read_json

    p = Path(path)
    try:
        data = read_json(p, "design")     # a regular file, at most 1 MiB, nested at most 32 deep
    except InputFileError as exc:
        raise DesignError(str(exc).replace("design file not found", "controller file not found")) from None
    if not isinstance(data, dict):
        raise DesignError(f"{p}: expected a JSON object")
    try:
        v = data.pop("variant", {})
        variant = ModelVariant(**v)
        for key in ("poles", "Q", "observer_poles", "Rn", "G"):
            if isinstance(data.get(key), list):
                data[key] = tuple(tuple(r) if isinstance(r, list) else (complex(r) if isinstance(r, str) else r)
                                  for r in data[key])
        if isinstance(data.get("R"), list):
            data["R"] = tuple(data["R"])
        return DesignSpec(variant=variant, **data)
    except TypeError as exc:
        raise DesignError(f"{p}: {exc}") from None
    except ValueError as exc:
        raise DesignError(f"{p}: {exc}") from None
