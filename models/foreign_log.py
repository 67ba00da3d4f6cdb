"""Another lab's log as a ballbeam run log: reading, column mapping, unit scaling, resampling.

A foreign log is a text table: comma, semicolon or whitespace (spaces, tabs) separated, with a header
row of column names or none (then the columns are ``col0``, ``col1``, ...), and any number of
comment lines starting with ``#`` (before or after the header; they are kept in the metadata).
:func:`import_log` maps its columns onto the run-log fields (:data:`FIELDS`), scales them to SI
units, puts the samples on a uniform time grid and writes a run log through
:func:`~ballbeam.models.runlog.write_log` (CSV plus ``run.meta.json``).

The metadata says what the log is: ``source = "imported"``, the original file (path, size,
SHA-256), the mapping and the scales, which input it has (``beam_angle``, ``theta`` or ``u``,
see :data:`INPUT_FIELDS`), how it was resampled and its largest gap, and ``chain_applies =
false`` with ``chain = null``: none of this project's rig chain (sensor and command filters,
calibrations) lies between that rig's plant and its log.

A ballbeam run log given as the source with no mapping, scale or resampling is copied as it is
(every column and the metadata unchanged, an ``imported`` record added), so the project's own
logs round-trip exactly.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from .files import InputFileError, open_input
from .runlog import FORMAT, MAGIC, LogError, _is_float, check_log_path, non_finite, read_log, read_meta, write_log

__all__ = ["FIELDS", "INPUT_FIELDS", "UNIT_FACTORS", "ForeignLogError", "ImportOptions", "ImportResult", "read_table",
           "parse_map", "parse_scale", "import_log"]

#: the run-log fields a foreign column can be mapped to (SI units after ``--scale``)
FIELDS = ("t", "x", "theta", "beam_angle", "u", "reference")
#: what each field is, for the messages and the help
FIELD_MEANING = {"t": "time (s)", "x": "ball position (m)", "theta": "motor-side angle (rad)",
                 "beam_angle": "beam angle (rad)", "u": "motor voltage (V)", "reference": "ball reference (m)"}
#: the inputs identification can use, in the order they are named as the log's input
INPUT_FIELDS = ("beam_angle", "theta", "u")
#: named unit factors for ``--scale FIELD=NAME`` (the factor to SI)
UNIT_FACTORS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "rad": 1.0, "deg": math.pi / 180.0,
                "mrad": 1e-3, "s": 1.0, "ms": 1e-3, "us": 1e-6, "V": 1.0, "mV": 1e-3}
#: the most rows a foreign table may have (a day at 100 Hz is 8.6e6)
MAX_ROWS = 20_000_000


class ForeignLogError(LogError):
    """A foreign log or an import request that cannot be used; the message says why and where."""


@dataclass(frozen=True)
class ImportOptions:
    """How to read a foreign log.

    ``mapping``: field -> column (a header name or ``colN``); None: the columns named like the
    fields are taken. ``scale``: field -> factor to SI. ``dt_s``: the sample step where the log
    has no time column. ``resample_dt_s``: the uniform grid's step (None: the log's own step when
    its steps are even, else its mean step). ``max_gap_s``: the largest step tolerated (None: 5 x
    the grid step). ``rel_tol``: steps within this fraction of the median count as even.
    """

    mapping: Mapping[str, str] | None = None
    scale: Mapping[str, float] = field(default_factory=dict)
    dt_s: float | None = None
    resample_dt_s: float | None = None
    max_gap_s: float | None = None
    rel_tol: float = 1e-3


@dataclass
class ImportResult:
    path: Path
    meta: dict
    n_samples: int
    dt_s: float
    duration_s: float
    largest_gap_s: float
    resampled: bool
    identical_copy: bool = False


# --------------------------------------------------------------------------------------------
# option parsing (shared by the CLI and the tests)
# --------------------------------------------------------------------------------------------
def _pairs(text: str, what: str) -> list[tuple[str, str]]:
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        k, eq, v = part.partition("=")
        if not eq or not k.strip() or not v.strip():
            raise ForeignLogError(f"{what}: {part!r} is not FIELD=VALUE")
        k = k.strip()
        if k not in FIELDS:
            raise ForeignLogError(f"{what}: unknown field {k!r}; the fields are {', '.join(FIELDS)}")
        out.append((k, v.strip()))
    return out


def parse_map(texts) -> dict[str, str] | None:
    """``["t=time_rel,x=x", "beam_angle=theta"]`` -> ``{"t": "time_rel", ...}``; None for none given."""
    if not texts:
        return None
    out: dict[str, str] = {}
    for text in ([texts] if isinstance(texts, str) else texts):
        for k, v in _pairs(text, "--map"):
            if k in out:
                raise ForeignLogError(f"--map: field {k!r} given twice")
            out[k] = v
    return out


def parse_scale(texts) -> dict[str, float]:
    """``["x=mm", "beam_angle=0.0174533"]`` -> field -> factor (a number or a unit of :data:`UNIT_FACTORS`)."""
    out: dict[str, float] = {}
    for text in ([texts] if isinstance(texts, str) else (texts or [])):
        for k, v in _pairs(text, "--scale"):
            if v in UNIT_FACTORS:
                f = UNIT_FACTORS[v]
            else:
                try:
                    f = float(v)
                except ValueError:
                    raise ForeignLogError(f"--scale {k}: {v!r} is neither a number nor a unit "
                                          f"({', '.join(UNIT_FACTORS)})") from None
            if not (math.isfinite(f) and f != 0.0):
                raise ForeignLogError(f"--scale {k}: the factor must be finite and non-zero, got {v!r}")
            out[k] = float(f)
    return out


# --------------------------------------------------------------------------------------------
# reading a foreign table
# --------------------------------------------------------------------------------------------
def _splitter(line: str):
    """The delimiter of a data line: comma, semicolon, else whitespace (None: spaces and tabs alike)."""
    for d in (",", ";"):
        if d in line:
            return d
    return None


def _split(line: str, delim) -> list[str]:
    if delim is None:
        return line.split()
    return [c.strip() for c in next(csv.reader([line], delimiter=delim))]


def read_table(path: str | Path) -> tuple[list[str], np.ndarray, list[str], dict]:
    """Read a foreign text table.

    Returns
    -------
    names : list of str
        The header's column names, or ``col0``, ``col1``, ... without a header.
    data : (rows, columns) ndarray of float
    comments : list of str
        The ``#`` lines, without the ``#``.
    info : dict
        ``delimiter`` ("," ";" "whitespace"), ``header`` (bool), ``rows``, ``first_data_line``.

    Raises
    ------
    ForeignLogError
        For a missing or unreadable file, no data rows, a row with another number of cells than
        the first, or a cell that is not a number (the line and column are named).
    """
    p = Path(path)
    try:
        raw, _ = open_input(p, "log")      # a regular file within the log limit: no FIFO, device or folder
    except InputFileError as exc:
        raise ForeignLogError(str(exc)) from None
    fh = io.TextIOWrapper(raw, encoding="utf-8-sig", newline="")
    comments: list[str] = []
    names: list[str] | None = None
    delim = "unset"
    rows: list[list[float]] = []
    first_data = None
    with fh:
        try:
            for lineno, raw in enumerate(fh, start=1):
                line = raw.strip()
                if not line:
                    continue
                if line.startswith("#"):
                    comments.append(line[1:].strip())
                    continue
                if delim == "unset":
                    delim = _splitter(line)
                cells = _split(line, delim)
                if names is None:
                    if not all(_is_float(c) for c in cells):
                        names = [c if c else f"col{i}" for i, c in enumerate(cells)]
                        continue
                    names = [f"col{i}" for i in range(len(cells))]
                if len(cells) != len(names):
                    raise ForeignLogError(f"{p}: line {lineno}: {len(cells)} cells, the "
                                          f"{'header' if first_data is None else 'first row'} has {len(names)}")
                try:
                    rows.append([float(c) for c in cells])
                except ValueError:
                    bad = next(i for i, c in enumerate(cells) if not _is_float(c))
                    raise ForeignLogError(f"{p}: line {lineno}: column {names[bad]!r} is not a number: "
                                          f"{cells[bad]!r}") from None
                if first_data is None:
                    first_data = lineno
                if len(rows) > MAX_ROWS:
                    raise ForeignLogError(f"{p}: more than {MAX_ROWS} rows; split the log first")
        except UnicodeDecodeError as exc:
            raise ForeignLogError(f"{p}: not a text file ({exc.reason})") from None
    if not rows:
        raise ForeignLogError(f"{p}: no data rows")
    has_header = not all(n == f"col{i}" for i, n in enumerate(names))
    dname = {",": ",", ";": ";", None: "whitespace"}[delim]
    return names, np.array(rows, dtype=float), comments, {"delimiter": dname, "header": has_header,
                                                           "rows": len(rows), "first_data_line": first_data}


# --------------------------------------------------------------------------------------------
# the import
# --------------------------------------------------------------------------------------------
def _is_run_log(path: Path) -> bool:
    try:
        side = read_meta(path)
    except LogError:
        return False
    if isinstance(side, dict) and side.get("format") == FORMAT:
        return True
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().rstrip("\n") == MAGIC
    except (OSError, UnicodeDecodeError):
        return False


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _columns(names, data, opts: ImportOptions, src: Path) -> dict[str, np.ndarray]:
    mapping = dict(opts.mapping) if opts.mapping is not None else {f: f for f in FIELDS if f in names}
    if opts.mapping is not None:
        for f, col in mapping.items():
            if col not in names:
                raise ForeignLogError(f"{src}: --map {f}={col}: no column {col!r}; the columns are "
                                      f"{', '.join(names)}")
    cols = {f: data[:, names.index(c)].copy() for f, c in mapping.items()}
    for f in opts.scale:
        if f not in cols:
            raise ForeignLogError(f"--scale {f}: the field {f!r} is not mapped (--map {f}=COLUMN)")
        cols[f] = cols[f] * opts.scale[f]
    if "x" not in cols:
        raise ForeignLogError(f"{src}: no ball position: map a column to x (--map x=COLUMN, in m after --scale); "
                              f"the columns are {', '.join(names)}")
    for f, v in cols.items():
        bad = non_finite(v)
        if bad:
            raise ForeignLogError(f"{src}: field {f} (column {mapping[f]!r}) has {bad[0]} NaN or infinite "
                                  f"value(s), the first in data row {bad[1] + 1}; remove or fill them first")
    return cols


def _time(cols, opts: ImportOptions, src: Path, n: int) -> np.ndarray:
    if "t" in cols:
        if opts.dt_s is not None:
            raise ForeignLogError("--dt is for a log without a time column; this one has t mapped")
        return cols.pop("t")
    if opts.dt_s is None:
        raise ForeignLogError(f"{src}: no time column: map one (--map t=COLUMN) or give the sample step (--dt S)")
    return np.arange(n, dtype=float) * float(opts.dt_s)


def _grid(t: np.ndarray, opts: ImportOptions, src: Path) -> tuple[np.ndarray, float, float, bool, dict]:
    """The uniform grid (relative to t[0]) and its step, the largest gap, whether it is a resampling."""
    if len(t) < 2:
        raise ForeignLogError(f"{src}: a log needs at least two samples, this one has {len(t)}")
    d = np.diff(t)
    if not np.all(d > 0):
        i = int(np.argmax(~(d > 0)))
        raise ForeignLogError(f"{src}: time is not increasing at data row {i + 2} (t = {t[i]:.9g} then "
                              f"{t[i + 1]:.9g} s); sort the log or drop the repeated rows first")
    med = float(np.median(d))
    even = bool(np.max(np.abs(d - med)) <= opts.rel_tol * med)
    mean_step = float((t[-1] - t[0]) / (len(t) - 1))
    if opts.resample_dt_s is not None:
        step = float(opts.resample_dt_s)
    else:
        step = med if even else mean_step
    if not (math.isfinite(step) and step > 0):
        raise ForeignLogError(f"the grid step must be positive and finite, got {step!r}")
    gap = float(d.max())
    limit = float(opts.max_gap_s) if opts.max_gap_s is not None else 5.0 * step
    if gap > limit:
        i = int(np.argmax(d))
        raise ForeignLogError(f"{src}: a gap of {gap:.6g} s at t = {t[i]:.6g} s, more than the largest allowed "
                              f"{limit:.6g} s (--max-gap); cut the log there or allow the gap")
    resample = not (even and opts.resample_dt_s is None)
    if resample:
        n = int(math.floor((t[-1] - t[0]) / step * (1 + 1e-12))) + 1
        grid = np.arange(n, dtype=float) * step
    else:
        grid = t - t[0]
    info = {"median_step_s": med, "mean_step_s": mean_step, "min_step_s": float(d.min()), "max_step_s": gap,
            "even_steps": even, "max_gap_allowed_s": limit}
    return grid, step, gap, resample, info


def import_log(src: str | Path, out_path: str | Path, options: ImportOptions = ImportOptions(), *,
               overwrite: bool = False) -> ImportResult:
    """Read a foreign log (or a ballbeam run log) and write it as a ballbeam run log at ``out_path``.

    Everything is checked (the source, the mapping, the grid, that ``out_path`` and its sidecar
    can be written) before anything is written.

    Raises
    ------
    ForeignLogError, LogError
    """
    src = Path(src)
    out = Path(out_path)
    check_log_path(out, overwrite=overwrite)
    if src.exists() and out.exists() and src.resolve() == out.resolve():
        raise ForeignLogError(f"{out}: is the source itself; write the import elsewhere")
    plain = opts_plain(options)
    if src.is_file() and _is_run_log(src):
        return _import_run_log(src, out, options, plain, overwrite)
    names, data, comments, info = read_table(src)
    mapping = dict(options.mapping) if options.mapping is not None else {f: f for f in FIELDS if f in names}
    out_cols, rec = _on_grid(names, data, options, src, mapping)
    rec.update(columns=names, delimiter=info["delimiter"], header=info["header"], rows=info["rows"],
               comments=comments,
               resample="linear interpolation onto the uniform grid" if rec["resampled"] else None,
               note="no part of this project's rig chain (sensor and command filters, calibrations) applies")
    meta = _imported_meta(rec)
    grid, step, gap, resample = out_cols["t"], rec["step_s"], rec["largest_gap_s"], rec["resampled"]
    write_log(out, out_cols, meta, overwrite=overwrite, required=("t", "x"))
    n = len(grid)
    return ImportResult(out, meta, n, step, float(grid[-1]) if n else 0.0, gap, resample)


def _on_grid(names, data, options: ImportOptions, src: Path, mapping: dict) -> tuple[dict, dict]:
    """The mapped, scaled columns of a table on its uniform time grid (``t`` from 0), and the ``imported``
    record's facts about them (the source file, the mapping, the grid, the input)."""
    cols = _columns(names, data, options, src)
    t = _time(cols, options, src, len(data))
    grid, step, gap, resample, ginfo = _grid(t, options, src)
    t0 = float(t[0])
    if resample:
        cols = {f: np.interp(grid + t0, t, v) for f, v in cols.items()}
    inputs = [f for f in INPUT_FIELDS if f in cols]
    out_cols = {"t": grid, **{f: cols[f] for f in FIELDS if f in cols}}
    rec = {"file": str(src.resolve()), "bytes": src.stat().st_size, "sha256": _sha256(src), "map": mapping,
           "scale": dict(options.scale), "inputs": inputs, "t_offset_s": t0, "resampled": resample,
           "step_s": step, "largest_gap_s": gap, **ginfo}
    return out_cols, rec


def _imported_meta(rec: dict) -> dict:
    """The sidecar of an imported log: no chain applies; its ``imported`` record."""
    inputs = rec["inputs"]
    return {"source": "imported", "dt_s": rec["step_s"], "chain": None, "chain_applies": False,
            "input": inputs[0] if inputs else None, "imported": rec}


def opts_plain(o: ImportOptions) -> bool:
    return o.mapping is None and not o.scale and o.dt_s is None and o.resample_dt_s is None


def _import_run_log(src: Path, out: Path, options: ImportOptions, plain: bool, overwrite: bool) -> ImportResult:
    meta, data = read_log(src, require=("t", "x"))
    t = np.asarray(data["t"], float)
    if plain:
        # the CSV byte for byte, the sidecar as it was with an ``imported`` record: the same log under another name
        import json

        from .runlog import atomic_write_text, meta_path
        d = np.diff(t)
        rec = {"file": str(src.resolve()), "bytes": src.stat().st_size, "sha256": _sha256(src),
               "identical_copy": True, "note": "a ballbeam run log, copied as it is (its CSV and its metadata)"}
        side = read_meta(src)
        new_meta = dict(side if side is not None else meta)
        new_meta["imported"] = rec
        if side is not None:
            new_meta["csv"] = out.name
        body = src.read_bytes()
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(out, "wb" if overwrite else "xb") as fh:
                fh.write(body)
        except FileExistsError:
            raise ForeignLogError(f"{out}: exists; give another --out or --overwrite to replace it") from None
        if side is not None:
            atomic_write_text(meta_path(out), json.dumps(new_meta, sort_keys=True, indent=1) + "\n")
        step = float(np.median(d)) if len(d) else 0.0
        return ImportResult(out, new_meta, len(t), step, float(t[-1] - t[0]) if len(t) else 0.0,
                            float(d.max()) if len(d) else 0.0, False, identical_copy=True)
    # a transformed copy: the same path as a foreign table (the original metadata kept alongside)
    names = list(data)
    arr = np.column_stack([np.asarray(data[k], float) if data[k].dtype != object else np.zeros(len(t))
                           for k in names])
    opts = options if options.mapping is not None else ImportOptions(
        mapping={f: f for f in FIELDS if f in names}, scale=options.scale, dt_s=options.dt_s,
        resample_dt_s=options.resample_dt_s, max_gap_s=options.max_gap_s, rel_tol=options.rel_tol)
    out_cols, rec = _on_grid(names, arr, opts, src, dict(opts.mapping))
    rec.update(columns=names, original_meta=meta,
               note="a ballbeam run log transformed (mapped, scaled or resampled): its chain record no longer "
                    "describes these samples")
    new_meta = _imported_meta(rec)
    write_log(out, out_cols, new_meta, overwrite=overwrite, required=("t", "x"))
    grid, step, gap, resample = out_cols["t"], rec["step_s"], rec["largest_gap_s"], rec["resampled"]
    return ImportResult(out, new_meta, len(grid), step, float(grid[-1]), gap, resample)
