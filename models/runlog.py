"""The run-log format shared by the twin, the hardware bridge, identification and overlays.

A run log is two files side by side:

- ``run.csv``: plain CSV in SI units, the header on line 1, one row per control sample
  (``pandas.read_csv`` and ``csv.reader`` read it with no options)::

      t,reference,u,x,theta,...
      0.0,0.2,1.234,0.0,0.0,...

- ``run.meta.json`` (:func:`meta_path`): one JSON object, the run's metadata (controller,
  gains, rig spec, board, limits in force, software version) and, under ``"run_end"``, how
  the run ended: ``{"stop_reason", "stop_detail", "time", "samples"}``. The sidecar is
  written before the first row with ``"run_end": null`` and rewritten atomically (a
  temporary file, then ``os.replace``) when the run ends, so a run that was killed (no
  record: ``run_end`` stays null) can be told apart from one that stopped.

Required columns: ``t`` (s), ``u`` (V, the voltage into the plant, i.e. at the motor),
``x`` (m), ``theta`` (rad). Common optional ones: ``reference`` (m), ``e`` (V, excitation
added to the controller's output), ``command_V`` (controller output), ``board_V`` (board
analog output), ``raw_counts``, ``raw_ai_V``, ``xhat_*`` estimated states, ``flags``.

:class:`RunLogWriter` flushes at least every ``flush_every_s`` of wall time, so a run killed
mid-way (even by ``kill -9``) leaves a readable CSV up to the last flush. It never replaces
an existing log unless told to (``overwrite=True``): the CSV is created exclusively.
:func:`read_log` reads both this format and the earlier one-file format (``# ballbeam run
log v1`` and a ``# meta {json}`` line before the header) and refuses a broken log with
:class:`LogError`.
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

__all__ = ["LogError", "RunLogWriter", "read_log", "read_meta", "write_log", "meta_path", "atomic_write_text", "folder_problem",
           "check_log_path", "REQUIRED", "MAGIC", "FORMAT"]

MAGIC = "# ballbeam run log v1"      #: first line of the earlier one-file format (still read)
FORMAT = "ballbeam run log v2"       #: the sidecar's ``format`` value
REQUIRED = ("t", "u", "x", "theta")


class LogError(ValueError):
    """A run log that cannot be used or written: the message says what is wrong and where."""


def meta_path(path: str | Path) -> Path:
    """The sidecar of a log: ``run.csv`` -> ``run.meta.json`` (``run`` -> ``run.meta.json``)."""
    p = Path(path)
    return p.with_name((p.stem if p.suffix else p.name) + ".meta.json")


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(p.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def check_log_path(path: str | Path, *, overwrite: bool = False) -> Path:
    """Refuse (LogError) a log path that cannot be written, or that exists without ``overwrite``.

    Checks the CSV and its sidecar, and that the folder exists (or can be made) and is
    writable; writes nothing. Call it before any side effect of a run.
    """
    p = Path(path)
    for q in (p, meta_path(p)):
        if q.is_dir():
            raise LogError(f"{q}: is a folder, not a log file")
        if q.exists() and not overwrite:
            raise LogError(f"{q}: exists; give another --log or --overwrite to replace it")
    problem = folder_problem(p.parent if str(p.parent) else Path("."))
    if problem:
        raise LogError(f"{p}: {problem}")
    return p


def folder_problem(folder: str | Path) -> str | None:
    """Why files cannot be written in ``folder`` (or the folders that would be made for it),
    or None: its nearest existing ancestor must be a writable folder."""
    d = Path(folder)
    while not d.exists():
        if d.parent == d:
            break
        d = d.parent
    if not d.is_dir():
        return f"{d} is not a folder"
    if not os.access(d, os.W_OK | os.X_OK):
        return f"folder {d} is not writable"
    return None


class RunLogWriter:
    """Write a run log (CSV + sidecar), flushing at least every ``flush_every_s`` seconds.

    Use as a context manager, or :meth:`open`, :meth:`write_row`, :meth:`finish`. Rows are
    sequences in the order of ``columns``. :meth:`finish` records how the run ended in the
    sidecar; :meth:`close` without it leaves ``run_end`` null (as a killed run does).
    """

    def __init__(self, path: str | Path, columns: Sequence[str], meta: Mapping | None = None,
                 flush_every_s: float = 0.1, *, overwrite: bool = False, required: Sequence[str] = REQUIRED):
        self.path = Path(path)
        self.meta_path = meta_path(self.path)
        self.columns = list(columns)
        missing = [c for c in required if c not in self.columns]
        if missing:
            raise LogError(f"{self.path}: a run log needs the columns {', '.join(missing)}")
        self.meta = dict(meta or {})
        self.flush_every_s = float(flush_every_s)
        self.overwrite = bool(overwrite)
        self._fh = None
        self._last_flush = 0.0
        self.rows = 0
        self.run_end: dict | None = None

    def __enter__(self) -> "RunLogWriter":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None and self.run_end is None:
            self.finish("completed")
        else:
            self.close()

    def _sidecar(self) -> str:
        doc = {"format": FORMAT, "csv": self.path.name, "columns": self.columns, **self.meta,
               "run_end": self.run_end}
        return json.dumps(doc, default=_json_default, sort_keys=True, indent=1) + "\n"

    def open(self) -> None:
        """Check the paths, write the sidecar (``run_end`` null), then create the CSV and its header."""
        check_log_path(self.path, overwrite=self.overwrite)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            text = self._sidecar()
            if not self.overwrite:   # exclusive: never replace a file that appeared since the check
                with open(self.meta_path, "x", encoding="utf-8"):
                    pass
            atomic_write_text(self.meta_path, text)
            self._fh = open(self.path, "w" if self.overwrite else "x", encoding="utf-8", newline="")
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()
        except FileExistsError as exc:
            raise LogError(f"{exc.filename}: exists; give another --log or --overwrite to replace it") from None
        except (OSError, ValueError) as exc:
            raise LogError(f"{self.path}: cannot write the log ({getattr(exc, 'strerror', None) or exc})") from None
        self._last_flush = time.monotonic()

    def write_row(self, row: Sequence[float]) -> None:
        """Write one sample; flushes when ``flush_every_s`` has passed since the last flush."""
        self._fh.write(",".join(_fmt(v) for v in row) + "\n")
        self.rows += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_every_s:
            self._fh.flush()
            self._last_flush = now

    def write_rows(self, rows: Iterable[Sequence[float]]) -> None:
        for r in rows:
            self.write_row(r)

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        """Flush and close the CSV (the sidecar is left as it is)."""
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.flush()
                os.fsync(fh.fileno())
            except (OSError, ValueError):
                pass
            finally:
                fh.close()

    def finish(self, stop_reason: str, stop_detail: str = "", *, samples: int | None = None,
               extra: Mapping | None = None) -> None:
        """Close the CSV and record how the run ended in the sidecar (atomically)."""
        self.close()
        self.run_end = {"stop_reason": str(stop_reason), "stop_detail": str(stop_detail),
                        "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
                        "samples": int(self.rows if samples is None else samples)}
        if extra:
            self.run_end.update(dict(extra))
        atomic_write_text(self.meta_path, self._sidecar())


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return repr(float(v))


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, complex):
        return [o.real, o.imag]
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_log(path: str | Path, data: Mapping[str, np.ndarray], meta: Mapping | None = None, *,
              overwrite: bool = True, required: Sequence[str] = REQUIRED) -> Path:
    """Write a whole run (columns of equal length) as a run log (CSV + sidecar, ``run_end`` completed).
    ``required``: the columns it must have (an imported log may have no motor voltage: ``("t", "x")``)."""
    cols = list(data)
    n = {len(np.asarray(v)) for v in data.values()}
    if len(n) != 1:
        raise LogError(f"{path}: columns of unequal length")
    arrays = [np.asarray(data[c]) for c in cols]
    with RunLogWriter(path, cols, meta, flush_every_s=math.inf, overwrite=overwrite, required=required) as w:
        for i in range(n.pop()):
            w.write_row([a[i] for a in arrays])
    return Path(path)


def read_meta(path: str | Path) -> dict | None:
    """The sidecar of the log at ``path`` as a dict; None when there is none. LogError if broken."""
    mp = meta_path(path)
    try:
        text = mp.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{mp}: cannot read the log's metadata ({exc})") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LogError(f"{mp}: metadata is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(meta, dict):
        raise LogError(f"{mp}: metadata is not a JSON object")
    return meta


def read_log(path: str | Path, *, require: Sequence[str] = REQUIRED) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a run log (this format, the earlier one-file format, or any CSV with the required columns).

    Returns
    -------
    meta : dict
        The sidecar's JSON object, else the ``# meta`` line's ({} for a plain CSV with neither).
    data : dict of str -> ndarray
        One float array per column (a truncated last line from a killed run is dropped).

    Raises
    ------
    LogError
        For a missing file, no header, missing columns, non-numeric cells, no rows, or
        metadata that is not one JSON object.
    """
    p = Path(path)
    if p.is_dir():
        raise LogError(f"{p}: is a folder, not a log file")
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{p}: log file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{p}: cannot read log ({exc})") from None
    meta: dict = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        line = lines[i]
        if line.startswith("# meta "):
            try:
                meta = json.loads(line[len("# meta "):])
            except json.JSONDecodeError as exc:
                raise LogError(f"{p}: line {i + 1}: metadata is not valid JSON ({exc.msg})") from None
            if not isinstance(meta, dict):
                raise LogError(f"{p}: line {i + 1}: metadata is not a JSON object")
        i += 1
    side = read_meta(p)
    if side is not None:
        meta = side
    if i >= len(lines):
        raise LogError(f"{p}: no header row (expected columns {', '.join(require)})")
    header = [h.strip() for h in next(csv.reader([lines[i]]))]
    missing = [c for c in require if c not in header]
    if missing:
        raise LogError(f"{p}: missing column(s) {', '.join(missing)}; found {', '.join(header)}")
    body = lines[i + 1:]
    # a run killed mid-write may leave a partial last line: drop it if it is short
    if body and not text.endswith("\n") and len(body[-1].split(",")) != len(header):
        body = body[:-1]
    rows = []
    for j, line in enumerate(body):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise LogError(f"{p}: line {i + 2 + j}: {len(cells)} cells, header has {len(header)}")
        rows.append(cells)
    if not rows:
        raise LogError(f"{p}: no data rows")
    data: dict[str, np.ndarray] = {}
    for k, name in enumerate(header):
        col = [r[k] for r in rows]
        try:
            data[name] = np.array([float(c) for c in col])
        except ValueError:
            if name == "flags":
                data[name] = np.array(col, dtype=object)
                continue
            bad = next(n for n, c in enumerate(col) if not _is_float(c))
            raise LogError(f"{p}: line {i + 2 + bad}: column {name!r} is not a number: {col[bad]!r}") from None
    return meta, data


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
