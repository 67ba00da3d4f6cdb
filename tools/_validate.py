"""Input validation shared by the subcommands: numbers with ranges that say why, output paths
checked before any side effect. Every failure is a :class:`~ballbeam.tools.cli.UserError`
(one line on stderr, exit 2). No heavy imports.

Ranges (the reason is in each message):

- sample rates: 1 Hz to 100 kHz (the rig runs at 1 kHz; above 100 kHz a Python step no longer
  fits a period, below 1 Hz the ball's dynamics, ~1 s, are not sampled);
- durations: > 0 and at most 1 h (:data:`MAX_DURATION_S`), and no more samples than
  :data:`MAX_SAMPLES` (a run's columns are kept in memory; the estimate is in the message);
- seeds: 0 to 2**32 - 1 (numpy's SeedSequence range for one word);
- delays: 0 to 1 s; noise levels: finite and non-negative;
- poles, weights and gains: finite, magnitude at most :data:`MAX_GAIN` (1e6: the presets'
  gains are below 1e3; beyond 1e6 a 1 mm error asks for kV, so the number is a typo).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

__all__ = ["number", "integer", "rate_Hz", "duration_s", "seed", "samples_budget", "gains", "check_output_file",
           "check_output_dir", "physics_dt", "add_overwrite_args", "REPLACING_COMMANDS", "MAX_DURATION_S", "MAX_SAMPLES", "MAX_GAIN", "MAX_RATE_HZ"]

MAX_DURATION_S = 3600.0
MAX_RATE_HZ = 1e5
MIN_RATE_HZ = 1.0
from ballbeam.models.budget import MAX_BYTES, RIG_BYTES_PER_SAMPLE, SIMULATE_BYTES_PER_SAMPLE  # noqa: E402

#: what one sample of a simulated run holds in memory (measured: models/budget.py); the most any verb
#: may hold is MAX_BYTES (4.8 GB, under the 8 GB of a small machine with room to spare)
BYTES_PER_SAMPLE = SIMULATE_BYTES_PER_SAMPLE
MAX_SAMPLES = int(MAX_BYTES // BYTES_PER_SAMPLE)
MAX_GAIN = 1e6
MAX_SEED = 2**32 - 1


def _err(msg: str):
    from ._errors import UserError
    return UserError(msg)


def number(name: str, v, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           why: str = "") -> float:
    """``v`` as a finite float within [lo, hi] (lo excluded with ``lo_open``), else UserError."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise _err(f"{name}: {v!r} is not a number") from None
    tail = f" ({why})" if why else ""
    if not math.isfinite(f):
        raise _err(f"{name} must be finite, got {v!r}{tail}")
    if lo is not None and (f <= lo if lo_open else f < lo):
        raise _err(f"{name} must be {'above' if lo_open else 'at least'} {lo:g}, got {f:g}{tail}")
    if hi is not None and f > hi:
        raise _err(f"{name} must be at most {hi:g}, got {f:g}{tail}")
    return f


def integer(name: str, v, *, lo: int | None = None, hi: int | None = None, why: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(f"{name}: {v!r} is not a whole number")
    tail = f" ({why})" if why else ""
    if lo is not None and v < lo:
        raise _err(f"{name} must be at least {lo}, got {v}{tail}")
    if hi is not None and v > hi:
        raise _err(f"{name} must be at most {hi}, got {v}{tail}")
    return v


def rate_Hz(name: str, v) -> float:
    return number(name, v, lo=MIN_RATE_HZ, hi=MAX_RATE_HZ,
                  why="1 Hz to 100 kHz: the rig runs at 1 kHz; a Python step does not fit a shorter period")


def duration_s(name: str, v) -> float:
    return number(name, v, lo=0.0, lo_open=True, hi=MAX_DURATION_S, why="a run is kept in memory; at most 1 h")


def seed(name: str, v) -> int:
    return integer(name, v, lo=0, hi=MAX_SEED, why="numpy seeds are 0 to 2**32-1")


def samples_budget(duration: float, dt_s: float, *, what: str = "the run", copies: int = 1,
                   bytes_per_sample: float = BYTES_PER_SAMPLE) -> int:
    """The sample count of ``duration / dt_s`` x ``copies``; UserError with the memory estimate
    when it would need more than :data:`MAX_BYTES`."""
    n = int(math.ceil(duration / dt_s)) * max(1, int(copies))
    need = n * float(bytes_per_sample)
    if need > MAX_BYTES:
        raise _err(f"{what} needs {n:.3g} samples (~{need / 1e9:.1f} GB in memory, at most {MAX_BYTES / 1e9:.1f} GB): "
                   f"shorten it or lower the rate")
    return n


def gains(name: str, values, *, limit: float = MAX_GAIN):
    """Every entry finite with magnitude at most ``limit`` (complex entries too)."""
    if values is None:
        return None
    for v in values:
        m = abs(v)
        if not math.isfinite(m):
            raise _err(f"{name}: {v!r} is not finite")
        if m > limit:
            raise _err(f"{name}: |{v}| is above {limit:g} (a gain or pole that large is a typo: "
                       f"a 1 mm error would ask for kV)")
    return values


def _writable_dir(d: Path, what: str, p: Path) -> None:
    from ballbeam.models.runlog import folder_problem

    problem = folder_problem(d)
    if problem:
        raise _err(f"{what} {p}: {problem}")


def check_output_file(path, what: str, *, overwrite: bool = False) -> Path:
    """A file that can be written (its folder exists or can be made, and is writable), nothing
    written yet; an existing one is refused unless ``overwrite``."""
    p = Path(path)
    if str(path) == "" or p.is_dir():
        raise _err(f"{what} {p}: is a folder, not a file")
    if p.exists() and not overwrite:
        raise _err(f"{what} {p}: exists; give another name or --overwrite")
    if p.exists() and not os.access(p, os.W_OK):
        raise _err(f"{what} {p}: is not writable")
    _writable_dir(p.parent if str(p.parent) else Path("."), what, p)
    return p


def check_output_dir(path, what: str, *, overwrite: bool = False) -> Path:
    """A folder that exists and is writable, or can be made; an existing one that holds anything is
    refused unless ``overwrite`` (the verb's files in it would be replaced)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise _err(f"{what} {p}: exists and is not a folder")
    if not overwrite and p.is_dir() and any(p.iterdir()):
        raise _err(f"{what} {p}: is not empty; give a new folder or --overwrite")
    _writable_dir(p, what, p)
    return p


# --- one check of every verb's common arguments, before any side effect ---------------------
#: attribute -> (lo, hi, lo_open, why) for plain numbers some verbs share
_RANGES = {
    "delay": (0.0, 1.0, False, "s; the rig's own delay is a few ms"),
    "dt": (1.0 / MAX_RATE_HZ, 1.0 / MIN_RATE_HZ, False, "s, the control period: 1 Hz to 100 kHz"),
    "voltage_limit": (0.0, 100.0, True, "V at the motor; the rig's is 24 V"),
    "reference": (-10.0, 10.0, False, "m"),
    "reference_offset": (-10.0, 10.0, False, "m"),
    "x0": (-10.0, 10.0, False, "m"),
    "period": (0.0, MAX_DURATION_S, True, "s"),
    "step_time": (0.0, MAX_DURATION_S, False, "s"),
    "spread": (0.0, 100.0, False, "multiples of the default perturbation"),
    "fps": (0.0, 1000.0, True, "frames per second"),
    "R": (0.0, MAX_GAIN, True, "an LQR weight"),
    "Qn": (0.0, MAX_GAIN, False, "a noise intensity"),
    "observer_scale": (0.0, 1e3, True, "observer poles as multiples of the controller's"),
    "resync": (0.0, MAX_DURATION_S, False, "s"),
    "physics_dt": (1e-6, 1.0, False, "s, the physics step: 1 us to 1 s, and a divisor of the control period"),
    "workers": (0, 1024, False, "threads or Ray CPUs; 0: all cores here"),
    "chunk_size": (1, 100000, False, "simulations per chunk"),
}
#: attribute -> (option, complex allowed) for comma lists of poles, weights and gains
_GAIN_LISTS = {"poles": ("--poles", True), "observer_poles": ("--observer-poles", True), "Q": ("--Q", False),
               "Rn": ("--Rn", False), "feedback": ("--feedback", False)}
#: attribute -> (option, kind) of output paths: every verb writes a folder with --out DIR, or its one
#: product with --save FILE (tests/test_cli_vocabulary.py holds every parser to it)
_OUTPUTS = {"out": ("--out", "dir"), "save": ("--save", "file")}


def check_args(args) -> None:
    """Check the arguments every verb shares, by name: all floats finite, the ranges above,
    seeds, poles/gains lists, ``--fix`` values, and every output path writable. Nothing is
    written; a failure is one UserError line. An output that exists (a file, or a folder that is
    not empty) is refused unless ``--overwrite`` (:func:`add_overwrite_args`): nothing is clobbered
    by default. ``regenerate-models`` is the one writer whose job is to replace its files."""
    from ._args import parse_numbers

    overwrite = bool(getattr(args, "overwrite", False)) or getattr(args, "command", None) in REPLACING_COMMANDS

    for name, v in sorted(vars(args).items()):
        if name.startswith("_") or isinstance(v, bool):
            continue
        opt = "--" + name.replace("_", "-")
        if isinstance(v, float) and not math.isfinite(v):
            raise _err(f"{opt} must be finite, got {v!r}")
        if name in _RANGES and v is not None and isinstance(v, (int, float)):
            lo, hi, lo_open, why = _RANGES[name]
            number(opt, v, lo=lo, hi=hi, lo_open=lo_open, why=why)
        if name == "duration" and v is not None:
            duration_s("--duration", v)
        if name == "seed" and v is not None:
            seed("--seed", v)
        if name == "G" and v is not None and not isinstance(v, str):
            gains("--G", [v])
        if name in _GAIN_LISTS and isinstance(v, str):
            o, cplx = _GAIN_LISTS[name]
            gains(o, parse_numbers(v, o, complex_ok=cplx))
        if name == "fix" and v:
            for item in v:
                k, _, val = str(item).partition("=")
                try:
                    f = float(val)
                except ValueError:
                    continue   # the verb's own parser says what is wrong with it
                if not math.isfinite(f) or f < 0 or f > MAX_GAIN:
                    raise _err(f"--fix {k}: {val} must be a finite, non-negative physical value at most {MAX_GAIN:g}")
        if name in _OUTPUTS and v:
            o, kind = _OUTPUTS[name]
            if kind == "dir":
                check_output_dir(v, o, overwrite=overwrite)
            else:
                check_output_file(v, o, overwrite=overwrite)


#: the verbs whose outputs replace files by design (the model files regenerated from the spec)
REPLACING_COMMANDS = ("regenerate-models",)


def add_overwrite_args(parser) -> None:
    """``--overwrite`` on every subcommand that writes an output path (``--out DIR``, ``--save FILE``)
    and has no ``--overwrite`` of its own."""
    from ._args import all_parsers

    for name, p in all_parsers(parser):
        dests = {a.dest for a in p._actions}
        if "overwrite" in dests or not dests & set(_OUTPUTS) or name.split()[-1] in REPLACING_COMMANDS:
            continue
        p.add_argument("--overwrite", action="store_true",
                       help="replace an existing output file, or write into a non-empty output folder "
                            "(default: refuse)")


def physics_dt(h, dt_s: float) -> float | None:
    """``--physics-dt`` (None: the spec's ``sampling.physics_dt_s``) as a float that divides the control period
    ``dt_s`` a whole number of times; else UserError."""
    if h is None:
        return None
    f = number("--physics-dt", h, lo=1e-6, hi=dt_s, why=f"s, a divisor of the control period {dt_s:g} s")
    n = dt_s / f
    if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
        raise _err(f"--physics-dt must be a divisor of the control period {dt_s:g} s, got {f:g} ({n:.4g} steps)")
    return f


def check_spec_rate(spec, dt_s: float | None = None, duration: float | None = None, *, copies: int = 1,
                    bytes_per_sample: float = BYTES_PER_SAMPLE) -> float:
    """The spec's (or ``dt_s``'s) control rate within 1 Hz..100 kHz, and the run's sample count
    within the memory budget; returns dt."""
    dt = float(dt_s) if dt_s is not None else 1.0 / float(spec.sampling.control_rate_Hz)
    rate_Hz("the control rate (sampling.control_rate_Hz or 1/--dt)", 1.0 / dt)
    if duration is not None:
        samples_budget(duration, dt, copies=copies, bytes_per_sample=bytes_per_sample)
    return dt
