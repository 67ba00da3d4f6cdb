"""Co-simulation: a runtime controller in discrete time, the rig's signal chain, a plant.

One control period (``dt_s``, 1 kHz on the rig) does what the rig does:

1. sensors: the ball position through the resistive-wire sensor (eq. 6.1: ``(L - X)/L``
   of the 9 V supply), its noise, the analog low-pass and the 14-bit converter, back to
   metres by the calibration (eq. 6.2); the beam angle as encoder counts from zero at start;
2. the controller's ``step(x, theta, reference)`` -> motor voltage, plus any excitation;
3. the board: motor volts / amplifier gain, the +-4.8 V command limit, the command low-pass
   (App. F.4.2), the 12-bit converter; the amplifier: gain 5 and its 24 V rail; input noise;
4. the plant advances one period with that voltage held (plus the computation delay, if any).

That period is :class:`~ballbeam.control.closed_loop.ClosedLoop`'s step, the one the
closed-loop twin and identification's closed-loop fit take too.

Each element of the chain can be switched off (:class:`Chain`), so a user sees what each
costs. Noise is drawn up front from ``numpy.random.default_rng(seed)``: the same seed gives
the same run, bit for bit.
"""

from __future__ import annotations

import gc
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ballbeam.models.spec import RigSpec

from ballbeam.control.closed_loop import ChainedPlant, ClosedLoop
from ballbeam.models.chain import IDEAL, Chain
from .scenario import Scenario, ScenarioError

__all__ = ["Chain", "Run", "simulate", "make_plant", "PLANTS", "IDEAL"]

PLANTS = ("twin", "nonlinear", "linear")


@dataclass
class Run:
    """The time series of a run (one row per control sample, SI units) and its metadata."""

    data: dict[str, np.ndarray]
    meta: dict
    wall_time_s: float
    left_beam: bool

    def metrics(self) -> dict:
        """The run's metrics (:func:`~ballbeam.control.metrics.run_metrics`) on the true ball
        position and beam angle (a simulation knows them; the sensor noise would otherwise
        count as tracking error), plus ``wall_time_s``."""
        from ballbeam.control.metrics import run_metrics
        m = run_metrics(self.data["t"], self.data["reference"], self.data["x_true"], self.data["theta_true"],
                        self.data["u"], voltage_limit_V=self.meta["voltage_limit_V"],
                        travel_m=self.meta["travel_m"], left_beam=self.left_beam)
        m["wall_time_s"] = self.wall_time_s
        return m

    def write_log(self, path: str | Path) -> Path:
        from ballbeam.models.runlog import write_log
        return write_log(path, self.data, self.meta)


def make_plant(kind: str, spec: RigSpec, dt_s: float, chain: Chain, **kwargs):
    """A plant of ``kind`` (twin, nonlinear, linear) for the chain's friction and inductance; for a
    lever-arm spec (``layout = "lever_arm"``) the twin is :class:`~ballbeam.twin.lever_plant.LeverPlant`.
    A period, physics step or delay the plant cannot take (a delay that is not a whole number of
    physics steps) is a ScenarioError, one line."""
    try:
        return _make_plant(kind, spec, dt_s, chain, **kwargs)
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def _make_plant(kind: str, spec: RigSpec, dt_s: float, chain: Chain, **kwargs):
    if getattr(spec, "layout", "direct") == "lever_arm":
        if kind != "twin":
            raise ScenarioError(f"{spec.source}: the lever-arm layout has the MuJoCo twin only (plant twin), not {kind!r}")
        from .lever_plant import LeverPlant
        return LeverPlant(spec, dt_s, friction=chain.friction, inductance=chain.inductance,
                          delay_s=chain.delay_s, physics_dt_s=chain.physics_dt_s, **kwargs)
    if kind == "linear":
        from .plants import LinearPlant
        return LinearPlant(spec, dt_s, delay_s=chain.delay_s)
    if kind == "nonlinear":
        from .plants import NonlinearPlant
        return NonlinearPlant(spec, dt_s, friction=chain.friction, inductance=chain.inductance,
                              delay_s=chain.delay_s, physics_dt_s=chain.physics_dt_s, **kwargs)
    if kind == "twin":
        from .mujoco_plant import MujocoPlant
        return MujocoPlant(spec, dt_s, friction=chain.friction, inductance=chain.inductance,
                           delay_s=chain.delay_s, physics_dt_s=chain.physics_dt_s, **kwargs)
    raise ScenarioError(f"unknown plant {kind!r} (twin, nonlinear, linear)")


def simulate(spec: RigSpec, controller, scenario: Scenario, *, plant: str | object = "twin",
             chain: Chain = Chain(), seed: int = 0, dt_s: float | None = None,
             record_estimates: bool = True) -> Run:
    """Run a scenario in closed loop.

    Parameters
    ----------
    spec : RigSpec
    controller : Controller
        Anything with ``reset()``, ``step(x_m, theta_rad, reference_m) -> V`` and ``dt_s``.
    scenario : Scenario
    plant : "twin", "nonlinear", "linear" or a plant object
    chain : Chain
    seed : int
        Seed of the noise.
    dt_s : float, optional
        Control period; default the controller's ``dt_s``.
    record_estimates : bool
        Record the controller's ``estimate()`` every sample (columns ``est_*``).

    A plant with ``extras()`` and ``extra_names`` (the lever-arm twin: ``alpha``, the beam angle)
    has those recorded as further columns, sampled with ``x_true`` and ``theta_true``.

    Returns
    -------
    Run

    Raises
    ------
    ScenarioError
        For an impossible scenario (checked before anything runs).
    """
    dt = float(dt_s if dt_s is not None else controller.dt_s)
    scenario.validate(spec, dt)
    if abs(getattr(controller, "dt_s", dt) - dt) > 1e-12:
        raise ScenarioError(f"controller sample time {controller.dt_s} s differs from the loop's {dt} s")
    n = scenario.n_samples(dt)
    p = make_plant(plant, spec, dt, chain) if isinstance(plant, str) else plant
    plant_name = plant if isinstance(plant, str) else getattr(p, "name", type(p).__name__)

    lim = spec.limits
    t = np.arange(n) * dt
    ref = scenario.reference.sample(t)
    exc = np.zeros(n)
    if scenario.excitation_V is not None:
        ex = np.asarray(scenario.excitation_V, dtype=float)
        m = min(n, ex.size)
        exc[:m] = ex[:m]
    push = np.zeros(n)
    if scenario.push is not None:
        pu = scenario.push
        push[(t >= pu.time_s) & (t < pu.time_s + pu.duration_s)] = pu.force_N
    loop = ClosedLoop(controller, ChainedPlant(spec, p, dt, chain, seed, noise_samples=n))

    # a plant's extra columns (the lever-arm twin's beam angle alpha), read before each step like x_true
    extras = getattr(p, "extras", None)
    extra_names = tuple(getattr(p, "extra_names", ())) if extras is not None else ()
    extra_rows: list[tuple] = []
    est_names: list[str] = []
    est_rows: list[list[float]] = []
    loop.reset(scenario.x0_m, scenario.theta0_rad)
    ref_l, exc_l, push_l = ref.tolist(), exc.tolist(), push.tolist()
    cx, cth, cxt, ctht, ccmd, cb, cu, cai, ccnt = [[0.0] * n for _ in range(9)]
    # a controller's estimates: the cheap tuple form where it has one, else the dict
    est_values = getattr(controller, "estimate_values", None) if record_estimates else None
    estimate = getattr(controller, "estimate", None) if (record_estimates and est_values is None) else None
    if est_values is not None:
        est_names = list(controller.estimate_names)
    elif estimate is not None:
        est_values = lambda: list(estimate().values())      # noqa: E731 - names read after the run
    run = loop.stepper(ref_l, exc_l, push_l, [cxt, ctht, cx, cth, ccmd, cb, cu, cai, ccnt],
                       estimates=(est_values, est_rows) if est_values is not None else None,
                       extras=(extras, extra_rows) if extras is not None else None)

    gc_was = gc.isenabled()
    gc.disable()   # the loop allocates only floats and tuples; collections would only add pauses
    try:
        t0 = time.perf_counter()
        run(0, n)
        wall = time.perf_counter() - t0
        if estimate is not None and est_rows:
            est_names = list(estimate())
    finally:
        if gc_was:
            gc.enable()

    data = {"t": t, "reference": ref, "u": np.array(cu), "x": np.array(cx), "theta": np.array(cth),
            "e": exc, "command_V": np.array(ccmd), "board_V": np.array(cb), "x_true": np.array(cxt),
            "theta_true": np.array(ctht), "raw_ai_V": np.array(cai), "raw_counts": np.array(ccnt)}
    if extra_rows:
        arr = np.array(extra_rows, dtype=float).reshape(n, len(extra_names))
        for i, name in enumerate(extra_names):
            data[name] = arr[:, i]
    if est_rows:
        arr = np.array(est_rows)
        for i, name in enumerate(est_names):
            data[f"est_{name}"] = arr[:, i]
    meta = {
        "source": "twin" if plant_name == "twin" else f"simulation:{plant_name}",
        "plant": plant_name,
        "dt_s": dt,
        "physics_dt_s": float(getattr(p, "physics_dt_s", dt)),
        "seed": seed,
        "chain": chain.describe(),
        "scenario": {"duration_s": scenario.duration_s, "reference": asdict(scenario.reference),
                     "x0_m": scenario.x0_m, "theta0_rad": scenario.theta0_rad,
                     "push": None if scenario.push is None else asdict(scenario.push),
                     "excitation": scenario.excitation_V is not None},
        "voltage_limit_V": float(getattr(controller, "voltage_limit_V", spec.motor_voltage_limit_V)),
        "travel_m": lim.ball_travel_m,
        "spec": spec.source,
    }
    if extra_names:
        meta["layout"] = spec.layout
        meta["extra_columns"] = list(extra_names)
    return Run(data=data, meta=meta, wall_time_s=wall, left_beam=bool(p.left_beam))
