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
import io
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

__all__ = ["LogError", "RunLogWriter", "read_log", "read_meta", "write_log", "meta_path", "atomic_write_text", "folder_problem", "non_finite",
           "check_log_path", "check_time_axis", "REQUIRED", "MAGIC", "FORMAT", "MIN_STEP_S", "MAX_STEP_S"]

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
            raise LogError(f"{q}: exists; give another output or --overwrite to replace it")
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
    # access() says yes to root everywhere, /proc and read-only mounts included: try it (a temporary
    # file, removed at once), so that a run is refused before it starts, not when its log is opened
    try:
        fd, probe = tempfile.mkstemp(prefix=".ballbeam-probe-", dir=str(d))
    except OSError as exc:
        return f"files cannot be made in {d} ({exc.strerror or exc})"
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass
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
        made: list[Path] = []        # files this open created: removed again if it fails (a full disk)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            text = self._sidecar()
            existed = self.meta_path.exists()
            if not self.overwrite:   # exclusive: never replace a file that appeared since the check
                with open(self.meta_path, "x", encoding="utf-8"):
                    pass
            if not existed:
                made.append(self.meta_path)
            atomic_write_text(self.meta_path, text)
            existed = self.path.exists()
            self._fh = open(self.path, "w" if self.overwrite else "x", encoding="utf-8", newline="")
            if not existed:
                made.append(self.path)
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()
        except FileExistsError as exc:
            self._remove_partial(made)
            raise LogError(f"{exc.filename}: exists; give another output or --overwrite to replace it") from None
        except (OSError, ValueError) as exc:
            self._remove_partial(made)
            raise LogError(f"{self.path}: cannot write the log ({getattr(exc, 'strerror', None) or exc})") from None
        self._last_flush = time.monotonic()

    def _remove_partial(self, made: list[Path]) -> None:
        """Close the CSV and remove the files a failed :meth:`open` created (an empty sidecar, a CSV
        without its header): a failed start leaves nothing behind."""
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()
            except OSError:
                pass
        for q in made:
            try:
                q.unlink()
            except OSError:
                pass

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
    from .files import InputFileError, read_json

    mp = meta_path(path)
    if not mp.exists() and not mp.is_symlink():
        return None
    try:
        meta = read_json(mp, "meta")      # a regular file, at most 16 MiB, nested at most 32 deep
    except InputFileError as exc:
        msg = str(exc)
        if "not valid JSON" in msg:
            raise LogError(f"{mp}: metadata is {msg.split(': ', 1)[1]}") from None
        raise LogError(f"{mp}: cannot read the log's metadata ({msg.split(': ', 1)[-1]})") from None
    if not isinstance(meta, dict):
        raise LogError(f"{mp}: metadata is not a JSON object")
    return meta


#: the time axis a log may have (:func:`check_time_axis`): every step within the control periods the
#: project runs at, 10 us (100 kHz) to 1 s (1 Hz), with a relative slack for the printed digits
MIN_STEP_S, MAX_STEP_S = 1e-5, 1.0
#: a log spans at most this: a run is at most an hour (tools/_validate.MAX_DURATION_S), plus one step
MAX_SPAN_S = 3600.0 + MAX_STEP_S
_STEP_SLACK = 1e-6
#: bytes of text parsed at a time: the memory a read needs beyond its arrays is about this, whatever the log's size
_BLOCK_BYTES = 8 << 20


def non_finite(values) -> tuple[int, int] | None:
    """(how many, the index of the first) of the NaN or infinite entries of ``values``; None where every entry
    is finite. The one check of a column before it is used (a run log's time axis, a foreign table's column,
    an identification's input), each caller saying it in its own words."""
    bad = ~np.isfinite(np.asarray(values, dtype=float))
    return (int(bad.sum()), int(np.argmax(bad))) if bad.any() else None


def check_time_axis(path, t: np.ndarray, meta: Mapping | None = None) -> None:
    """LogError unless ``t`` is a log's time axis: finite, strictly increasing, every step within
    :data:`MIN_STEP_S`..:data:`MAX_STEP_S` (the control periods the project runs at), at most
    :data:`MAX_SPAN_S` long; and the metadata's ``dt_s``, where given, a period in that range within
    1 % of the median step. Whatever is sized from the time axis afterwards (a video's frames, a
    replay's samples, an identification's grid) is bounded by these."""
    t = np.asarray(t, dtype=float)
    bad = non_finite(t)
    if bad:
        k = bad[1]
        raise LogError(f"{path}: row {k + 1}: time t = {t[k]!r} is not finite")
    if t.size >= 2:
        d = np.diff(t)
        lo, hi = MIN_STEP_S * (1 - _STEP_SLACK), MAX_STEP_S * (1 + _STEP_SLACK)
        bad = np.flatnonzero(~((d >= lo) & (d <= hi)))
        if bad.size:
            k = int(bad[0])
            why = ("the time goes back" if d[k] < 0 else "the time repeats" if d[k] == 0 else
                   f"a step of {d[k]:.3g} s")
            raise LogError(f"{path}: rows {k + 1}-{k + 2} (t = {t[k]:.9g} s, {t[k + 1]:.9g} s): {why}; a log's "
                           f"time steps lie within {MIN_STEP_S:g} s to {MAX_STEP_S:g} s (control rates of 1 Hz to 100 kHz)")
        if t[-1] - t[0] > MAX_SPAN_S:
            raise LogError(f"{path}: spans {t[-1] - t[0]:.6g} s; a run is at most an hour")
        med = float(np.median(d))
    else:
        med = None
    dt = (meta or {}).get("dt_s")
    if dt is not None:
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) \
                or not (MIN_STEP_S * (1 - _STEP_SLACK) <= dt <= MAX_STEP_S * (1 + _STEP_SLACK)):
            raise LogError(f"{path}: metadata dt_s = {dt!r}: a control period is {MIN_STEP_S:g} s to {MAX_STEP_S:g} s")
        if med is not None and abs(dt - med) > 0.01 * med:
            raise LogError(f"{path}: metadata dt_s = {dt:g} s, but the rows are {med:g} s apart")


def read_log(path: str | Path, *, require: Sequence[str] = REQUIRED) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a run log (this format, the earlier one-file format, or any CSV with the required columns).

    The file is a regular file of at most 2 GiB (:mod:`ballbeam.models.files`); it is streamed:
    the rows are counted, one float64 array a column is allocated, and the text is parsed
    :data:`_BLOCK_BYTES` at a time into it, so a read needs the arrays and a few tens of MB
    beyond them (a one-hour 1 kHz log of 13 columns: 370 MB). The time axis is then checked
    (:func:`check_time_axis`).

    Returns
    -------
    meta : dict
        The sidecar's JSON object, else the ``# meta`` line's ({} for a plain CSV with neither).
    data : dict of str -> ndarray
        One float array per column (a truncated last line from a killed run is dropped).

    Raises
    ------
    LogError
        For a missing file, one that is not a regular file or is too large, no header, missing
        columns, non-numeric cells, no rows, a time axis out of range, or metadata that is not
        one JSON object.
    """
    from .files import InputFileError, open_input

    p = Path(path)
    try:
        fh, _ = open_input(p, "log")
    except InputFileError as exc:
        raise LogError(str(exc)) from None
    try:
        meta, header, lineno, rest = _read_head(p, fh, require)
        side = read_meta(p) if str(p) != "-" else None
        if side is not None:
            meta = side
        data = _read_body(p, fh, header, lineno, rest)
    except UnicodeDecodeError as exc:
        raise LogError(f"{p}: cannot read log (not UTF-8 text: {exc.reason})") from None
    except OSError as exc:
        raise LogError(f"{p}: cannot read log ({exc.strerror or exc})") from None
    finally:
        if fh is not sys.stdin.buffer:
            fh.close()
    if "t" in data:
        check_time_axis(p, data["t"], meta)
    return meta, data


def _read_head(p: Path, fh, require) -> tuple[dict, list[str], int, bytes]:
    """(meta of a ``# meta`` line, header, line number of the header, the bytes read past it)."""
    meta: dict = {}
    buf = b""
    lineno = 0
    while True:
        nl = buf.find(b"\n")
        if nl < 0:
            chunk = fh.read(1 << 16)
            if not chunk:
                if not buf.strip():
                    raise LogError(f"{p}: no header row (expected columns {', '.join(require)})")
                nl = len(buf)
                buf += b"\n"
            else:
                buf += chunk
                if len(buf) > (16 << 20):
                    raise LogError(f"{p}: no header row in the first 16 MiB")
                continue
        line = buf[:nl].decode("utf-8").rstrip("\r")
        buf = buf[nl + 1:]
        lineno += 1
        if line.startswith("#") or not line.strip():
            if line.startswith("# meta "):
                try:
                    meta = json.loads(line[len("# meta "):])
                except json.JSONDecodeError as exc:
                    raise LogError(f"{p}: line {lineno}: metadata is not valid JSON ({exc.msg})") from None
                except RecursionError:
                    raise LogError(f"{p}: line {lineno}: metadata nested too deep") from None
                if not isinstance(meta, dict):
                    raise LogError(f"{p}: line {lineno}: metadata is not a JSON object")
            continue
        header = [h.strip() for h in next(csv.reader([line]))]
        missing = [c for c in require if c not in header]
        if missing:
            raise LogError(f"{p}: missing column(s) {', '.join(missing)}; found {', '.join(header)[:200]}")
        return meta, header, lineno, buf


def _read_body(p: Path, fh, header: list[str], lineno: int, rest: bytes) -> dict[str, np.ndarray]:
    """The rows after the header, parsed a block at a time into one preallocated array a column."""
    ncol = len(header)
    start = fh.tell() if hasattr(fh, "seekable") and fh.seekable() else None
    if start is not None:          # count the rows first: one allocation, no growing lists
        rows_max = rest.count(b"\n") + 1
        while True:
            chunk = fh.read(_BLOCK_BYTES)
            if not chunk:
                break
            rows_max += chunk.count(b"\n")
        fh.seek(start)
        blocks = _blocks(rest, fh)
    else:                          # standard input: read it whole (it is bounded by the same limit)
        from .files import LIMITS
        body = rest + fh.read(LIMITS["log"] + 1 - len(rest))
        if len(body) > LIMITS["log"]:
            raise LogError(f"{p}: more than a log file can need")
        rows_max = body.count(b"\n") + 1
        blocks = iter([body])
    out = np.empty((ncol, rows_max))
    flags: list | None = None
    n = 0
    line_at = lineno + 1           # file line number of the block's first line
    tail = b""
    for block, last in _with_last(blocks):
        block = tail + block
        if last:
            cut = len(block)
            if block and not block.endswith(b"\n"):
                final = block[block.rfind(b"\n") + 1:]
                if final.count(b",") != ncol - 1:    # a run killed mid-write: its partial last line
                    cut = len(block) - len(final)
            block, tail = block[:cut], b""
        else:
            cut = block.rfind(b"\n") + 1
            block, tail = block[:cut], block[cut:]
        if not block:
            continue
        nlines = block.count(b"\n") + (0 if block.endswith(b"\n") else 1)
        arr, fl = _parse_fast(block, ncol, nlines), None
        if arr is None:
            arr, fl = _parse_slow(p, block, header, line_at)
        if fl is not None and flags is None:     # a text flag: the column is kept as objects from here on
            flags = out[header.index("flags"), :n].tolist()
        if flags is not None:
            flags.extend(fl if fl is not None else arr[:, header.index("flags")].tolist())
        out[:, n:n + arr.shape[0]] = arr.T
        n += arr.shape[0]
        line_at += nlines
    if n == 0:
        raise LogError(f"{p}: no data rows")
    data = {name: out[k, :n] for k, name in enumerate(header)}
    if flags is not None:
        data["flags"] = np.array(flags, dtype=object)
    return data


def _blocks(rest: bytes, fh):
    if rest:
        yield rest
    while True:
        chunk = fh.read(_BLOCK_BYTES)
        if not chunk:
            return
        yield chunk


def _with_last(it):
    """(item, is_last) for each item of ``it``."""
    it = iter(it)
    try:
        prev = next(it)
    except StopIteration:
        return
    for x in it:
        yield prev, False
        prev = x
    yield prev, True


#: blocks at least this large are parsed by pandas' C reader where pandas is installed (the test extra): it
#: gives the same float64 bits as numpy.loadtxt (tests/test_bad_input_logs.py) about four times faster; a
#: small log does not pay pandas' import
_PANDAS_FROM_BYTES = 1 << 20


def _pandas():
    try:
        import pandas
    except ImportError:
        return None
    return pandas


def _parse_fast(block: bytes, ncol: int, nlines: int) -> np.ndarray | None:
    """The block's rows as a (rows, ncol) array, or None where it is not plain: a blank line, a cell
    that is not a number, a row of another length (then :func:`_parse_slow` says where)."""
    if block.count(b",") != nlines * (ncol - 1):
        return None
    pd = _pandas() if len(block) >= _PANDAS_FROM_BYTES else None
    try:
        if pd is not None:
            arr = pd.read_csv(io.BytesIO(block), header=None, names=list(range(ncol)), dtype=np.float64, engine="c",
                              keep_default_na=False, na_values=["nan", "NaN", "-nan"]).to_numpy()
        else:
            arr = np.loadtxt(io.BytesIO(block), delimiter=",", dtype=float, ndmin=2, comments=None, quotechar=None,
                             encoding="utf-8")
    except ValueError:   # pandas' ParserError is one too
        return None
    if arr.shape != (nlines, ncol):
        return None
    return arr


def _parse_slow(p: Path, block: bytes, header: list[str], line_at: int) -> tuple[np.ndarray, list | None]:
    """A block line by line: the rows (blank lines skipped), and the ``flags`` column as text where
    it is not numbers; LogError naming the first bad line."""
    ncol = len(header)
    fk = header.index("flags") if "flags" in header else -1
    rows: list[list[float]] = []
    flags: list | None = None
    for j, raw in enumerate(block.decode("utf-8").split("\n")):
        line = raw.rstrip("\r")
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != ncol:
            raise LogError(f"{p}: line {line_at + j}: {len(cells)} cells, header has {ncol}")
        row = []
        for k, c in enumerate(cells):
            try:
                row.append(float(c))
            except ValueError:
                if k == fk:
                    if flags is None:
                        flags = [r[fk] for r in rows]
                    row.append(0.0)
                    continue
                raise LogError(f"{p}: line {line_at + j}: column {header[k]!r} is not a number: {c[:40]!r}") from None
        if flags is not None:
            flags.append(cells[fk] if not _is_float(cells[fk]) else float(cells[fk]))
        rows.append(row)
    return (np.array(rows, dtype=float).reshape(-1, ncol), flags)


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
