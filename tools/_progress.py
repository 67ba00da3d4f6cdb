"""Progress of a long command on stderr: a tqdm bar on a terminal, one plain line every few seconds off one.

Every command that can run for more than about 10 s (``compare``, ``validate-linearisation``,
``montecarlo``, ``robustness``, ``render``) reports through :func:`progress_bar`. On a terminal it is a
tqdm bar, closed when the work ends. Off a terminal (a log, a pipe, CI) there is no carriage-return
noise: a line such as ``montecarlo: 40 % (400/1000 sim), 12 s, about 18 s left`` at most every
:data:`LINE_EVERY_S` seconds, and a last one at the end if any was printed, so work that ends within
the interval prints nothing.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

__all__ = ["progress_bar", "stderr_is_terminal", "LINE_EVERY_S"]

#: Seconds between two progress lines off a terminal.
LINE_EVERY_S = 5.0


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):   # replaced or closed stderr
        return False


class _Lines:
    """``update(done, total)`` printing a line every ``every_s`` seconds of ``clock``, and one at the end."""

    def __init__(self, desc: str, unit: str, every_s: float, clock):
        self.desc, self.unit, self.every_s, self.clock = desc, unit, every_s, clock
        self.t0 = self.last = clock()
        self.printed = self.ended = False

    def _line(self, done: int, total: int, now: float) -> None:
        el = now - self.t0
        pct = 100.0 * done / total if total else 100.0
        left = f", about {el * (total - done) / done:.0f} s left" if 0 < done < total else ""
        print(f"{self.desc}: {pct:.0f} % ({done}/{total} {self.unit}), {el:.0f} s{left}", file=sys.stderr, flush=True)
        self.printed, self.last = True, now

    def __call__(self, done: int, total: int) -> None:
        if self.ended:
            return
        now = self.clock()
        if total and done >= total:
            self.ended = True
            if self.printed:                  # the end, where the start was reported
                self._line(done, total, now)
        elif now - self.last >= self.every_s:
            self._line(done, total, now)


@contextmanager
def progress_bar(desc: str, *, unit: str = "it", enabled: bool = True, every_s: float = LINE_EVERY_S,
                 clock=time.monotonic):
    """A callable ``bar(done, total)`` reporting progress on stderr (module docstring).

    ``enabled`` false (``--no-progress``): the callable does nothing. On a terminal a tqdm bar,
    closed on the way out; otherwise plain lines every ``every_s`` seconds of ``clock``.
    """
    if not enabled:
        yield lambda done, total: None
        return
    if not stderr_is_terminal():
        yield _Lines(desc, unit, every_s, clock)
        return
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)

    def update(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        bar.close()
