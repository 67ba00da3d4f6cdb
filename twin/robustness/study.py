"""A robustness study: controllers x families x simulations, on an engine; and ``runs.csv``."""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field

from ballbeam.twin.montecarlo import Perturbation

from .chunk import METRICS, ChunkTask
from .families import FAMILIES, PARAMETERS

__all__ = ["StudyOptions", "StudyResult", "run_study", "plan", "write_runs_csv", "as_monte_carlo", "COLUMNS", "ENGINES",
           "default_reference_m", "default_controllers", "DEFAULT_REFERENCE_M", "DEFAULT_CONTROLLERS"]

ENGINES = ("local", "ray")
COLUMNS = ("controller", "family", "sim", "seed") + PARAMETERS + METRICS + ("wall_time_s",)


#: the step a study runs when none is given (m), per layout: the thesis' 0.2 m; on the BB01 0.1 m, about
#: half of the EE222 safety bound of 0.19 m (its lever-arm LQR takes a 0.15 m step to the end stop)
DEFAULT_REFERENCE_M = {"direct": 0.2, "lever_arm": 0.1}
#: the controllers a study compares when none are named, per layout
DEFAULT_CONTROLLERS = {"direct": ("4.4.2", "4.6", "pid"), "lever_arm": ("lqr", "lqr-ee222")}


def default_reference_m(spec) -> float:
    """:data:`DEFAULT_REFERENCE_M` of ``spec``'s layout."""
    return DEFAULT_REFERENCE_M[getattr(spec, "layout", "direct")]


def default_controllers(spec) -> tuple[str, ...]:
    """:data:`DEFAULT_CONTROLLERS` of ``spec``'s layout."""
    return DEFAULT_CONTROLLERS[getattr(spec, "layout", "direct")]


@dataclass(frozen=True)
class StudyOptions:
    """What a study runs and where.

    controllers : names build_controller knows (presets, ``pid``, design files, new structures)
    families : of :data:`~.families.FAMILIES`
    nsim : simulations per controller and family
    chunk_size : simulations per chunk (None: all of a controller and family locally,
        ``ceil(nsim / workers)`` on Ray)
    """

    controllers: tuple[str, ...]
    families: tuple[str, ...] = FAMILIES
    nsim: int = 100
    duration_s: float = 20.0
    seed: int = 0
    reference_m: float = 0.2
    engine: str = "local"
    workers: int = 1
    address: str | None = None
    chunk_size: int | None = None
    #: the physics step (s), a divisor of the control period; None: the spec's ``sampling.physics_dt_s``
    physics_dt_s: float | None = None
    perturbation: Perturbation = field(default_factory=Perturbation)

    def chunk(self) -> int:
        if self.chunk_size:
            return int(self.chunk_size)
        if self.engine == "ray":
            return max(1, math.ceil(self.nsim / max(1, self.workers)))
        return self.nsim


@dataclass
class StudyResult:
    rows: list[dict]
    wall_time_s: float
    engine: str
    chunk_size: int
    ntasks: int
    timing: dict
    physics_dt_s: float = 0.0


def plan(spec, opts: StudyOptions) -> list[ChunkTask]:
    """The chunks of a study, controller by controller, family by family."""
    size = opts.chunk()
    return [ChunkTask(spec=spec, controller=c, family=f, seed=opts.seed, start=a, stop=min(a + size, opts.nsim),
                      duration_s=opts.duration_s, reference_m=opts.reference_m, perturbation=opts.perturbation,
                      physics_dt_s=opts.physics_dt_s)
            for c in opts.controllers for f in opts.families for a in range(0, opts.nsim, size)]


def run_study(spec, opts: StudyOptions, progress=None) -> StudyResult:
    """Run every chunk of the study on its engine; rows in (controller, family, sim) order."""
    from .engines import run_local, run_ray

    tasks = plan(spec, opts)
    t0 = time.perf_counter()
    if opts.engine == "local":
        parts, timing = run_local(tasks, opts.workers, progress=progress)
    elif opts.engine == "ray":
        parts, timing = run_ray(tasks, opts.workers, opts.address, progress=progress)
    else:
        raise ValueError(f"unknown engine {opts.engine!r}; engines: {', '.join(ENGINES)}")
    rows = [r for part in parts for r in part]
    corder = {c: i for i, c in enumerate(opts.controllers)}
    forder = {f: i for i, f in enumerate(opts.families)}
    rows.sort(key=lambda r: (corder[r["controller"]], forder[r["family"]], r["sim"]))
    from ballbeam.models.mjcf import physics_dt_s_for
    return StudyResult(rows=rows, wall_time_s=time.perf_counter() - t0, engine=opts.engine, chunk_size=opts.chunk(),
                       ntasks=len(tasks), timing=timing, physics_dt_s=physics_dt_s_for(spec, opts.physics_dt_s))


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return format(v, ".12g")
    try:
        import numpy as np
        if isinstance(v, np.integer):
            return str(int(v))
        if isinstance(v, np.floating):
            return format(float(v), ".12g")
    except ImportError:  # pragma: no cover
        pass
    return str(v)


def write_runs_csv(path, rows: list[dict]) -> None:
    """One row per simulation, :data:`COLUMNS` in order; floats with 12 significant digits, an
    undefined metric (a run that never settles) empty."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([_fmt(r[c]) for c in COLUMNS])


def as_monte_carlo(res: StudyResult, duration_s: float):
    """The rows of a one-controller, one-family study as a
    :class:`~ballbeam.twin.montecarlo.MonteCarloResult` (for ``ballbeam montecarlo --engine ray``)."""
    import numpy as np

    from ballbeam.twin.montecarlo import MonteCarloResult

    def arr(k):
        return np.array([np.nan if r[k] is None else float(r[k]) for r in res.rows])

    return MonteCarloResult(parameters={k: arr(k) for k in PARAMETERS}, metrics={k: arr(k) for k in METRICS},
                            wall_time_s=res.wall_time_s, nsim=len(res.rows), duration_s=duration_s,
                            physics_dt_s=res.physics_dt_s)
