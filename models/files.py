"""The one reader of the project's input files: specs, run logs, design files, excitations.

Every input is a regular file (or ``-``, standard input) of at most the size its kind can need,
checked before a byte is parsed: a FIFO, a device (``/dev/zero``, ``/dev/urandom``), a folder
or a file over the limit is refused in one line (:class:`InputFileError`), so no reader blocks
on a pipe or fills the memory from a device. The file is opened non-blocking and checked on
the open descriptor (``fstat``), so a path swapped between a check and the read cannot slip
through; at most ``limit + 1`` bytes are ever read.

Limits (:data:`LIMITS`, bytes), each with its reason:

- ``spec`` 256 KiB: a spec is about a hundred fields with a source each; the bundled ones are
  under 10 KiB, so 256 KiB is 25 times that, and TOML that size parses in well under a second
  (a file of a million keys is refused by its size, not after parsing them);
- ``design`` 1 MiB: a design file is a handful of gains or weights (the largest shipped, an
  ARS policy, is under 1 KiB);
- ``meta`` 16 MiB: a log's sidecar holds the run's metadata (controller, spec, limits), a few KiB;
- ``log`` 2 GiB: a one-hour run at 1 kHz is 3.6 million rows; at 20-30 columns of up to 20
  characters that is 1.5-2 GB of text. Logs are streamed (:func:`ballbeam.models.runlog.read_log`),
  so the memory is the arrays', not the text's;
- ``excitation`` 256 MiB: one value per control sample of a one-hour 1 kHz run, 3.6 million
  values, is under 100 MB as text (29 MB as ``.npy``).

JSON is parsed with a nesting limit (:data:`MAX_JSON_DEPTH`): a design file is an object of
numbers and short lists, three levels deep.
"""

from __future__ import annotations

import json
import os
import stat
import sys
from pathlib import Path
from typing import BinaryIO

__all__ = ["InputFileError", "LIMITS", "MAX_JSON_DEPTH", "open_input", "read_bytes", "read_text", "read_json",
           "file_kind_problem"]

MiB = 1 << 20
#: kind -> the largest file of that kind read, in bytes (reasons in the module docstring)
LIMITS: dict[str, int] = {
    "spec": 256 * 1024,
    "design": 1 * MiB,
    "meta": 16 * MiB,
    "log": 2048 * MiB,
    "excitation": 256 * MiB,
}
#: deepest nesting of arrays and objects accepted in a JSON input (a design file is 3 deep)
MAX_JSON_DEPTH = 32

_WHAT = {"spec": "spec file", "design": "design file", "meta": "log metadata", "log": "log file",
         "excitation": "excitation file"}
_A = {"excitation": "an"}


class InputFileError(ValueError):
    """An input file that is not read: not a regular file, too large, unreadable. One line."""


def _size(n: int) -> str:
    return f"{n / MiB:.0f} MiB" if n >= MiB else f"{n // 1024} KiB"


def _mode_name(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def file_kind_problem(path: str | Path) -> str | None:
    """Why ``path`` is not read as an input (a FIFO, a device, a folder), or None; a missing path
    is None too (the reader says "not found")."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return None if stat.S_ISREG(st.st_mode) else f"is {_mode_name(st.st_mode)}, not a regular file"


def open_input(path: str | Path, kind: str) -> tuple[BinaryIO, int]:
    """(binary file, size in bytes) of a regular input file of ``kind`` within its limit.

    ``-`` is standard input (its size is not known up front: :func:`read_bytes` stops at the
    limit). Raises :class:`InputFileError` (one line naming the path) for a FIFO, a device, a
    folder, a file over the limit, or one that cannot be opened; FileNotFoundError is raised as
    an InputFileError too, saying "not found".
    """
    limit = LIMITS[kind]
    what = _WHAT[kind]
    if str(path) == "-":
        return sys.stdin.buffer, -1
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, not {_A.get(kind, 'a')} {what}") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot open the {what} ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{path}: is {_mode_name(st.st_mode)}, not a regular file: {_A.get(kind, 'a')} {what} is read "
                                 f"from a file (or '-' for standard input)")
        if st.st_size > limit:
            raise InputFileError(f"{path}: {_size(st.st_size)} is more than {_A.get(kind, 'a')} {what} can need "
                                 f"(at most {_size(limit)}; ballbeam.models.files.LIMITS says why)")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb"), int(st.st_size)
    except BaseException:
        os.close(fd)
        raise


#: standard input, once read (a verb may read its ``-`` spec twice: the layout check, then the run)
_stdin: dict[str, bytes] = {}


def read_bytes(path: str | Path, kind: str) -> bytes:
    """The whole of a regular input file of ``kind`` (or ``-``), at most its limit (InputFileError)."""
    if str(path) == "-" and "data" in _stdin:
        return _stdin["data"]
    fh, _ = open_input(path, kind)
    limit = LIMITS[kind]
    try:
        data = fh.read(limit + 1)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the {_WHAT[kind]} ({exc.strerror})") from None
    finally:
        if fh is not sys.stdin.buffer:
            fh.close()
    if len(data) > limit:
        raise InputFileError(f"{path}: more than {_A.get(kind, 'a')} {_WHAT[kind]} can need (at most {_size(limit)})")
    if str(path) == "-":
        _stdin["data"] = data
    return data


def read_text(path: str | Path, kind: str) -> str:
    """:func:`read_bytes` decoded as UTF-8 (InputFileError naming the byte where it is not)."""
    data = read_bytes(path, kind)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not UTF-8 text (byte {exc.start}): {_A.get(kind, 'a')} {_WHAT[kind]} is text") from None


def read_json(path: str | Path, kind: str = "design"):
    """The JSON value of a regular input file, nested at most :data:`MAX_JSON_DEPTH` deep.

    Raises InputFileError for the file problems above, a nesting too deep, or text that is not
    JSON (with the line of the fault).
    """
    text = read_text(path, kind)
    _check_depth(text, path, kind)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:   # unreachable after _check_depth; kept as the last line of defence
        raise InputFileError(f"{path}: JSON nested too deep") from None


def _check_depth(text: str, path, kind: str) -> None:
    """InputFileError where brackets outside strings nest deeper than MAX_JSON_DEPTH (a linear scan
    of the brackets and quotes only, before the recursive parser sees the text)."""
    if text.count("[") + text.count("{") <= MAX_JSON_DEPTH:
        return
    import re
    depth = 0
    in_str = False
    for m in re.finditer(r'\\.|["\[\]{}]', text):
        c = m.group()
        if c == '"':
            in_str = not in_str
        elif in_str or c[0] == "\\":
            continue
        elif c in "[{":
            depth += 1
            if depth > MAX_JSON_DEPTH:
                raise InputFileError(f"{path}: JSON nested more than {MAX_JSON_DEPTH} deep: a {_WHAT[kind]} "
                                     f"is an object of numbers and short lists")
        else:
            depth -= 1
