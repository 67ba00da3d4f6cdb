"""What the MPC, feedback-linearising and sliding-mode controllers share, and their one entry point.

:func:`make_nonlinear_controller` builds any of the three from a name (``mpc``,
``feedback-linearisation``, ``sliding-mode``: the default design of each, one that works on
the thesis' rig), a design dataclass, or a JSON file written by ``ballbeam design
--structure ... --save``. :mod:`ballbeam.control.construct` registers the three names and their design files
(``build_mpc``, ``build_feedback_linearisation``, ``build_sliding_mode``, ``build_from_file``);
``ballbeam design`` calls :func:`design_command`.

Shared pieces
-------------
:class:`RateObserver`
    The ball and beam rates from the measured ``[x, theta]``: the reduced-order (Gopinath)
    observer of Sec. 4.2.3 with the Kalman gain of the thesis' Sec. 4.6 design (process
    noise through ``A_ba``, ``Qn = 10``, ``Rn = diag(1, 0.01)``), computed on the physical
    model and discretised by exact zero-order hold. It is fed the linear voltage (before
    the dead-zone compensation), as the runtime observers are.
:func:`steady_input_V`
    The motor voltage that holds the ball at rest at ``x`` on the level beam (the physical
    model's ball torque, ``-A[3,0] x / B[3]``).
:func:`motor_limit_V`
    Board limit x amplifier gain, read from the spec (24 V on the thesis' rig), capped by
    the loop's own limit.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from pathlib import Path
from typing import Callable

import numpy as np

from ballbeam.models.spec import RigSpec

from . import design as dz
from .linear import PHYSICAL, ModelVariant, matrices

__all__ = [
    "STRUCTURES", "CLI_NAMES", "RateObserver", "ObservedLaw", "steady_input_V", "motor_limit_V",
    "default_design", "design_from_dict", "load_nonlinear_design", "save_design",
    "make_nonlinear_controller", "build_mpc", "build_feedback_linearisation",
    "build_sliding_mode", "build_from_file", "check_finite", "design_from_args", "design_command",
]

#: structure names (as ``ballbeam design --structure`` spells them) and the --controller names
STRUCTURES = ("mpc", "feedback_linearisation", "sliding_mode")
CLI_NAMES = {"mpc": "mpc", "feedback-linearisation": "feedback_linearisation", "sliding-mode": "sliding_mode"}

_REDUCED = ModelVariant("physical", "KKe", "reduced")


def check_finite(x_m: float, theta_rad: float, reference_m: float) -> None:
    """The runtime controllers' check (MeasurementError on a non-finite input)."""
    if not (math.isfinite(x_m) and math.isfinite(theta_rad) and math.isfinite(reference_m)):
        from .runtime import MeasurementError
        raise MeasurementError(f"non-finite input to the controller: x={x_m!r}, theta={theta_rad!r}, "
                               f"reference={reference_m!r}")


def motor_limit_V(spec: RigSpec, voltage_limit_V: float) -> float:
    """The input limit at the motor: the board's command limit x the amplifier's gain (spec), capped by the loop's."""
    e = spec.electronics
    return min(e.board_command_limit_V * e.amplifier_gain, float(voltage_limit_V))


def steady_input_V(spec: RigSpec, x_m: float) -> float:
    """Voltage holding the ball at rest at ``x_m`` on the level beam (physical model)."""
    A, B, _, _ = matrices(spec, PHYSICAL)
    return -A[3, 0] * x_m / B[3, 0]


class RateObserver:
    """Reduced-order observer of ``[x_dot, theta_dot, d]`` from ``[x, theta]`` and the voltage.

    The model is the physical one with a constant input disturbance ``d`` (V) added to the
    motor voltage, ``theta'' = A[3,0] x + A[3,3] theta' + B[3] (u + d)``, ``d' = 0``, in the
    reduced order ``[x, theta | x_dot, theta_dot, d]``. The gain is the reduced-order Kalman
    gain (:func:`~ballbeam.control.design.reduced_observer_lqe`) with Sec. 4.6's noise on the
    rates (process noise through ``A_ba``, ``Qn = 10``; ``Rn = diag(1, 0.01)``) plus a random
    walk of intensity ``Qd`` on ``d``. ``z+ = Fd z + Gd [x, theta, u]`` and
    ``[x_dot, theta_dot, d] = z + L [x, theta]`` (the pseudo-state of
    :func:`~ballbeam.control.design.reduced_observer_matrices`), started with zero rates and
    disturbance at the first measurement. The disturbance estimate is what makes the
    controllers' tracking offset-free: it takes up the dead zone's residue and any constant
    model error in the motor's torque.
    """

    def __init__(self, spec: RigSpec, dt_s: float, *, Qn: float = 10.0, Rn: tuple[float, float] = (1.0, 0.01),
                 Qd: float = 100.0):
        A4, B4, _, _ = matrices(spec, _REDUCED)
        A = np.zeros((5, 5))
        A[:4, :4] = A4
        A[:4, 4:] = B4                    # d enters as the voltage does
        B = np.vstack([B4, [[0.0]]])
        _, _, Aba, _, _, _ = dz.partition(A, B, 2)
        G = np.zeros((3, 3))
        G[:, :2] = Aba
        G[2, 2] = 1.0
        L = dz.reduced_observer_lqe(A, B, G, np.diag([Qn, Qn, Qd]), np.diag(Rn), 2)
        F, Gm = dz.reduced_observer_matrices(A, B, L, 2)
        Fd, Gd = dz.discretize(F, Gm, dt_s)
        self.L = [[float(v) for v in r] for r in L]
        self.Fd = [[float(v) for v in r] for r in Fd]
        self.Gd = [[float(v) for v in r] for r in Gd]
        self.poles = np.linalg.eigvals(F)
        self.reset()

    def reset(self) -> None:
        self.z: list[float] | None = None
        self.x_dot = 0.0
        self.theta_dot = 0.0
        self.disturbance_V = 0.0

    def rates(self, x_m: float, theta_rad: float) -> tuple[float, float, float]:
        """``(x_dot, theta_dot, d)`` at this sample (call once per sample, before :meth:`update`)."""
        L = self.L
        if self.z is None:
            self.z = [-(Li[0] * x_m + Li[1] * theta_rad) for Li in L]
        z = self.z
        self.x_dot = z[0] + L[0][0] * x_m + L[0][1] * theta_rad
        self.theta_dot = z[1] + L[1][0] * x_m + L[1][1] * theta_rad
        self.disturbance_V = z[2] + L[2][0] * x_m + L[2][1] * theta_rad
        return self.x_dot, self.theta_dot, self.disturbance_V

    def update(self, x_m: float, theta_rad: float, u_V: float) -> None:
        """Advance one sample with the voltage the controller put out (linear, before compensation)."""
        z, F, G = self.z, self.Fd, self.Gd
        self.z = [F[i][0] * z[0] + F[i][1] * z[1] + F[i][2] * z[2]
                  + G[i][0] * x_m + G[i][1] * theta_rad + G[i][2] * u_V for i in range(3)]


class ObservedLaw:
    """What the feedback-linearising and sliding-mode controllers share: a continuous-time law
    ``u = law(x, x', theta, theta', r, d)`` evaluated on the :class:`RateObserver`'s rates and
    input-disturbance estimate, limited to ``voltage_limit_V``, fed back to the observer and then
    dead-zone compensated.

    A subclass sets ``observer``, ``voltage_limit_V``, ``deadzone``, defines :meth:`law` and
    :meth:`describe`, and names its own diagnostic (``extra_estimate``, an attribute that
    :meth:`law` updates), which is logged after the observer's three estimates.
    """

    extra_estimate = ""

    @property
    def estimate_names(self) -> tuple[str, ...]:
        return ("x_dot", "theta_dot", "disturbance_V", self.extra_estimate)

    def law(self, x: float, xd: float, th: float, thd: float, r: float, d: float = 0.0) -> float:
        raise NotImplementedError

    def step(self, x_m: float, theta_rad: float, reference_m: float) -> float:
        check_finite(x_m, theta_rad, reference_m)
        xd, thd, dist = self.observer.rates(x_m, theta_rad)
        u = self.law(x_m, xd, theta_rad, thd, reference_m, dist)
        lim = self.voltage_limit_V
        u = lim if u > lim else (-lim if u < -lim else u)
        self.u_lin = u
        self.observer.update(x_m, theta_rad, u)
        return compensate(u, lim, self.deadzone)

    def estimate_values(self) -> tuple[float, ...]:
        o = self.observer
        return o.x_dot, o.theta_dot, o.disturbance_V, getattr(self, self.extra_estimate)

    def estimate(self) -> dict[str, float]:
        return dict(zip(self.estimate_names, self.estimate_values()))


def compensate(u_V: float, limit_V: float, deadzone: Callable[[float], float] | None) -> float:
    """Dead-zone compensation of the limited linear voltage, limited again (as the presets do)."""
    if deadzone is None or u_V == 0.0:
        return u_V
    out = deadzone(u_V)
    return limit_V if out > limit_V else (-limit_V if out < -limit_V else out)


# -- designs: defaults, JSON, the factory ---------------------------------------------------------

_CLASSES = {"mpc": ("mpc", "MPCDesign"), "feedback_linearisation": ("feedback_linearisation", "FLDesign"),
            "sliding_mode": ("sliding_mode", "SMCDesign")}


def design_class(structure: str):
    """The design dataclass of a structure (imported on demand)."""
    from importlib import import_module
    mod, cls = _CLASSES[structure]
    return getattr(import_module(f"{__package__}.{mod}"), cls)


def default_design(structure: str):
    """The default design of a structure (``mpc``, ``feedback_linearisation``, ``sliding_mode``)."""
    return design_class(CLI_NAMES.get(structure, structure))()


def design_from_dict(data: dict):
    """A design dataclass from its JSON dict (``structure`` plus any of its fields)."""
    from .presets import DesignError

    data = dict(data)
    structure = data.pop("structure", None)
    if structure not in _CLASSES:
        raise DesignError(f"unknown structure {structure!r} (one of {', '.join(STRUCTURES)})")
    cls = design_class(structure)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise DesignError(f"{structure}: unknown keys {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    for k, v in data.items():
        if isinstance(v, list):
            data[k] = tuple(v)
    try:
        return cls(**data)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{structure}: {exc}") from None


def save_design(d, path: str | Path) -> None:
    """Write a design as JSON (its structure and fields), for ``--controller FILE``."""
    out = {"structure": d.structure, **asdict(d)}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")


def _read_json(path: str | Path):
    from ballbeam.models.files import read_json

    try:
        return read_json(path, "design")
    except (OSError, ValueError):
        return None


def load_nonlinear_design(path: str | Path):
    """The design in a JSON file written by ``ballbeam design --structure mpc|... --save``."""
    from .presets import DesignError

    data = _read_json(path)
    if not isinstance(data, dict):
        raise DesignError(f"{path}: not a readable JSON design")
    return design_from_dict(data)


def make_nonlinear_controller(name_or_design, spec: RigSpec, dt_s: float, voltage_limit_V: float, *,
                              deadzone: Callable[[float], float] | None = None, anti_windup: bool = True):
    """(controller, description dict) for a name, a design dataclass or a saved design file.

    Parameters
    ----------
    name_or_design : str, Path or design
        ``mpc``, ``feedback-linearisation``, ``sliding-mode`` (their defaults), a design
        dataclass, or a JSON file of one.
    spec : RigSpec
    dt_s : float
        The loop's period (the MPC solves every ``round(1 / (rate_Hz dt_s))`` samples).
    voltage_limit_V : float
        The loop's limit at the motor; the controllers use the smaller of it and the
        board's limit x the amplifier gain.
    deadzone : callable, optional
        The dead-zone compensator, applied to the limited linear voltage.
    anti_windup : bool
        Conditional integration while saturated.
    """
    from .presets import DesignError

    d = name_or_design
    label = None
    if isinstance(d, (str, Path)):
        if str(d) in CLI_NAMES:
            label = str(d)
            d = default_design(str(d))
        else:
            label = Path(d).stem
            d = load_nonlinear_design(d)
    try:
        ctrl = d.build(spec, dt_s, voltage_limit_V, deadzone=deadzone, anti_windup=anti_windup)
    except ImportError as exc:           # OSQP missing: one line, not a traceback
        raise DesignError(str(exc)) from None
    except ValueError as exc:
        raise DesignError(f"{d.structure}: {exc}") from None
    desc = {"name": label or d.structure, "structure": d.structure, "design": asdict(d),
            "deadzone_comp": deadzone is not None, "anti_windup": anti_windup, **ctrl.describe()}
    return ctrl, desc


def _build(source, spec, dt_s: float, options, deadzone):
    return make_nonlinear_controller(source, spec, dt_s, options.voltage_limit_V, deadzone=deadzone,
                                     anti_windup=options.anti_windup)


def build_mpc(spec, dt_s: float, options, deadzone):
    """The default MPC, as :func:`ballbeam.control.construct.build_controller` builds ``"mpc"``."""
    return _build("mpc", spec, dt_s, options, deadzone)


def build_feedback_linearisation(spec, dt_s: float, options, deadzone):
    """The default feedback-linearising controller (``"feedback-linearisation"``)."""
    return _build("feedback-linearisation", spec, dt_s, options, deadzone)


def build_sliding_mode(spec, dt_s: float, options, deadzone):
    """The default sliding-mode controller (``"sliding-mode"``)."""
    return _build("sliding-mode", spec, dt_s, options, deadzone)


def build_from_file(path, spec, dt_s: float, options, deadzone):
    """A design file of one of these structures, written by ``ballbeam design --save``."""
    return _build(path, spec, dt_s, options, deadzone)


def design_from_args(args):
    """The design that ``ballbeam design --structure mpc|feedback_linearisation|sliding_mode`` asks for.

    The default design of the structure, with ``--poles`` (feedback_linearisation: error
    dynamics; sliding_mode: the sliding motion), ``--Q``/``--R`` (mpc's weights; the
    linear fallback's for feedback_linearisation), ``--horizon``, ``--mpc-rate`` and
    ``--eta`` replacing its fields.
    """
    from dataclasses import replace

    from .presets import DesignError

    def parse_numbers(text, what, complex_ok=False):       # no tools import: control sits below tools
        if text is None:
            return None
        try:
            vals = [complex(v) if (complex_ok and "j" in v) else float(v) for v in text.replace(" ", "").split(",")]
        except ValueError:
            raise DesignError(f"{what}: {text!r} is not a list of numbers") from None
        return tuple(v.real if isinstance(v, complex) and v.imag == 0 else v for v in vals)

    st = args.structure
    d = default_design(st)
    over: dict = {}
    poles = parse_numbers(getattr(args, "poles", None), "--poles", complex_ok=True)
    Q = parse_numbers(getattr(args, "Q", None), "--Q")
    R = getattr(args, "R", None)
    extra = {"horizon": getattr(args, "horizon", None), "rate_Hz": getattr(args, "mpc_rate", None),
             "eta_V": getattr(args, "eta", None)}
    allowed = {"mpc": {"Q", "R", "horizon", "rate_Hz"}, "feedback_linearisation": {"poles", "Q", "R"},
               "sliding_mode": {"poles", "eta_V"}}[st]
    given = {k: v for k, v in {"poles": poles, "Q": Q, "R": R, **extra}.items() if v is not None}
    bad = sorted(set(given) - allowed)
    if bad:
        flags = {"poles": "--poles", "Q": "--Q", "R": "--R", "horizon": "--horizon", "rate_Hz": "--mpc-rate",
                 "eta_V": "--eta"}
        raise DesignError(f"{st} takes no {', '.join(flags[b] for b in bad)}")
    if st == "mpc":
        over = {k: given[k] for k in ("Q", "R", "horizon", "rate_Hz") if k in given}
    elif st == "feedback_linearisation":
        over = {"poles": given.get("poles"), "linear_Q": given.get("Q"), "linear_R": given.get("R")}
    else:
        over = {"sliding_poles": given.get("poles"), "eta_V": given.get("eta_V")}
    over = {k: v for k, v in over.items() if v is not None}
    try:
        return replace(d, **over)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{st}: {exc}") from None


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(x):.5g}" for x in v) + "]"


def _diag(v) -> str:
    return "diag(" + ", ".join(f"{float(x):g}" for x in v) + ")"


def design_text(d, desc: dict, dt_s: float) -> list[str]:
    """The lines ``ballbeam design`` prints for one of the three structures: what the controller does, with
    its numbers and units (``desc`` is :func:`make_nonlinear_controller`'s description)."""
    lim = f"|u| <= {desc['u_limit_V']:g} V at the motor (the board's limit x the amplifier's gain)"
    if d.structure == "mpc":
        period = 1.0 / desc["mpc_rate_Hz"]
        tl = "no time limit" if d.time_limit_s is None else f"at most {1e3 * d.time_limit_s:g} ms"
        return [
            f"design mpc: linear MPC on the physical model, ZOH at {desc['mpc_rate_Hz']:g} Hz, in a loop of "
            f"{1 / dt_s:g} Hz",
            f"  horizon       {desc['horizon']} MPC periods ({desc['horizon'] * period:g} s)",
            f"  weights       Q = {_diag(d.Q)} on [x - r, x', theta, theta'], R = {d.R:g} on u (V^-2); "
            f"terminal cost: the discrete Riccati solution",
            f"  limits        {lim}, hard; |theta| <= {math.degrees(desc['theta_limit_rad']):.4g} deg and "
            f"|x| <= {desc['travel_limit_m']:g} m, soft (slack weights {d.slack_quadratic:g} quadratic, "
            f"{d.slack_linear:g} linear)",
            f"  timing        a move every {desc['hold_samples']} samples, applied {desc['applied_after_samples']} "
            f"sample after its measurement and held {desc['hold_samples']} samples",
            f"  QP            {desc['qp_variables']} variables, {desc['qp_constraints']} constraints; OSQP to "
            f"{d.eps:g}, at most {d.max_iter} iterations, {tl}",
            f"  fallback      the discrete LQR, K = {_vec(desc['K_lqr'])} (u = -K x), where a solve fails",
        ]
    if d.structure == "feedback_linearisation":
        lo, hi = desc["handover_rad"]
        return [
            f"design feedback_linearisation: approximate input-output linearisation (Hauser, Sastry and "
            f"Kokotovic), {1 / dt_s:g} Hz",
            f"  error poles   {_vec(d.poles)} (1/s): error gains {_vec(desc['error_gains'])}",
            f"  handover      to the LQR between {lo:g} and {hi:g} rad of tilt ({math.degrees(lo):.3g}-"
            f"{math.degrees(hi):.3g} deg)",
            f"  LQR           Q = {_diag(d.linear_Q)}, R = {d.linear_R:g}: K = {_vec(desc['K_linear'])} (u = -K x)",
            f"  limits        {lim}",
        ]
    return [
        f"design sliding_mode: sliding surface by Ackermann's formula (S B = 1), {1 / dt_s:g} Hz",
        f"  sliding poles {_vec(d.sliding_poles)} (1/s): S = {_vec(desc['S'])}",
        f"  switching     eta = {desc['eta_V']:g} V inside a boundary layer of {desc['phi_V_s']:g} V s "
        f"(eta / {d.layer_rate_rad_s:g} 1/s)",
        f"  limits        {lim}",
    ]


def design_command(args) -> int:
    """``ballbeam design`` for the three structures: validate, build on the spec, print, then save."""
    from ballbeam.models.spec import load_spec

    from .presets import DesignError

    spec = load_spec(args.spec)
    if getattr(args, "preset", None) or getattr(args, "method", None):
        raise DesignError(f"--structure {args.structure} takes no --preset or --method")
    d = design_from_args(args)
    dt = args.dt if args.dt is not None else 1.0 / spec.sampling.control_rate_Hz
    if not dt > 0:
        raise DesignError("--dt must be positive")
    _, desc = make_nonlinear_controller(d, spec, dt, spec.motor_voltage_limit_V)
    if args.save:
        save_design(d, args.save)
    if args.json:
        print(json.dumps(desc, default=float))
        return 0
    print("\n".join(design_text(d, desc, dt)))
    if args.save:
        print(f"  saved to {args.save} (use --controller {args.save})")
    return 0
