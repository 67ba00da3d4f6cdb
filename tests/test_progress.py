"""Progress of the long commands: a bar on a terminal, a plain line every few seconds off one, nothing with
--no-progress; compare, validate-linearisation, motor-curve and render report through it."""

from __future__ import annotations

import pytest

from ballbeam.tools import _progress


class _Clock:
    def __init__(self, step_s):
        self.t, self.step_s = 0.0, step_s

    def __call__(self):
        self.t += self.step_s
        return self.t


def _feed(bar, total=100, every=10):
    for k in range(0, total + 1, every):
        bar(k, total)


def test_off_a_terminal_one_line_every_few_seconds_and_one_at_the_end(monkeypatch, capsys):
    monkeypatch.setattr(_progress, "stderr_is_terminal", lambda: False)
    # 2 s of (fake) time between calls: a line every 5 s, then the end's
    with _progress.progress_bar("work", unit="sim", clock=_Clock(2.0)) as bar:
        _feed(bar)
    lines = capsys.readouterr().err.splitlines()
    assert lines[-1].startswith("work: 100 % (100/100 sim)")
    assert len(lines) == 4 and all("\r" not in ln for ln in lines)     # at 20, 50, 80 % and the end
    assert lines[0] == "work: 20 % (20/100 sim), 6 s, about 24 s left"
    # work that ends within the interval says nothing
    with _progress.progress_bar("work", clock=_Clock(0.01)) as bar:
        _feed(bar)
    assert capsys.readouterr().err == ""


def test_on_a_terminal_a_bar_and_never_with_no_progress(monkeypatch, capsys):
    monkeypatch.setattr(_progress, "stderr_is_terminal", lambda: True)
    with _progress.progress_bar("work") as bar:
        _feed(bar)
    assert "work" in capsys.readouterr().err
    for term in (True, False):
        monkeypatch.setattr(_progress, "stderr_is_terminal", lambda: term)
        with _progress.progress_bar("work", enabled=False, clock=_Clock(100.0)) as bar:      # --no-progress
            _feed(bar)
        assert capsys.readouterr().err == ""


@pytest.mark.xdist_group("linearisation_report")      # the report is computed once a session (conftest)
def test_compare_and_validate_report_each_part(spec, linearisation_report):
    from ballbeam.twin.compare import compare
    from ballbeam.twin.validate import AMPLITUDES_DEG

    calls = []
    compare(spec, designs=("4.4.2", "4.6"), plants=("linear",), duration_s=1.0, progress=lambda d, n: calls.append((d, n)))
    assert calls == [(1, 2), (2, 2)]
    calls = linearisation_report[1]         # what validate.report(spec, progress=...) called
    n = len(AMPLITUDES_DEG) + 2
    assert calls == tuple((k, n) for k in range(n + 1))
    import numpy as np

    from ballbeam.twin.motor_curve import motor_curve
    calls = []
    motor_curve(spec, "nonlinear", table=np.array([[5.0, 1.0], [-5.0, -1.0], [10.0, 2.0]]),
                progress=lambda d, n: calls.append((d, n)))
    assert calls == [(1, 3), (2, 3), (3, 3)]


@pytest.mark.parametrize("verb", [["compare", "--designs", "4.6", "--plants", "linear", "--duration", "1"]])
def test_the_command_line_takes_no_progress(verb, capsys):
    from ballbeam.tools.cli import main
    assert main([*verb, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
