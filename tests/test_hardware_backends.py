"""Board backends are found by name: no side-effect import, and hardware still never imports twin.

``open_board("virtual", ...)`` used to fail unless something had imported ``ballbeam.twin.virtual``
first (which registered the backend as a side effect), and it took the virtual board's options
(plant, seed, x0, chain, push) as its own. Now :data:`~ballbeam.hardware.backends.BUILTIN_BACKENDS`
names each backend of ballbeam's own as ``"module:factory"``, imported when such a board is opened;
this file checks those addresses by the layers test's rules.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from ballbeam.hardware.backends import BUILTIN_BACKENDS, open_board, register_backend
from ballbeam.hardware.board import Board, BoardError
from ballbeam.models.spec import load_spec

sys.path.insert(0, str(Path(__file__).parent))
from test_layers import ORDER, ROOT, _packages, imported_packages  # noqa: E402


def test_the_virtual_board_opens_without_importing_twin_first(tmp_path):
    code = ("import sys\nfrom ballbeam.hardware.backends import open_board\nfrom ballbeam.models.spec import load_spec\n"
            "assert 'ballbeam.twin.virtual' not in sys.modules\n"
            "b = open_board('virtual', load_spec(), plant='nonlinear', seed=3, x0_m=0.05)\n"
            "print(type(b).__module__, b.seed, b.x0_m)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(tmp_path), timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["ballbeam.twin.virtual", "3", "0.05"]


@pytest.mark.parametrize("kind", sorted(BUILTIN_BACKENDS))
def test_each_builtin_backend_is_a_plugin_from_a_layer_above_hardware(kind):
    """The layers test's rules for a backend's address: it resolves to a factory of a Board, its module lives
    in a package above hardware (a plug-in from above), and no module of hardware imports it."""
    module, _, attr = BUILTIN_BACKENDS[kind].partition(":")
    pkg = module.split(".")[1]
    assert ORDER.index(pkg) > ORDER.index("hardware")
    factory = getattr(importlib.import_module(module), attr)
    b = factory(load_spec(), 1e-3)
    assert isinstance(b, Board)
    hw = _packages()["hardware"]
    for f in sorted(hw.rglob("*.py")):
        assert all(q in ORDER[:ORDER.index("hardware") + 1] for q, _ in imported_packages("hardware", hw, f)), f


def test_each_backend_takes_its_own_options_and_refuses_others():
    spec = load_spec()
    with pytest.raises(BoardError, match="plant"):
        open_board("q4", spec, plant="twin")          # a twin-only option is not a Quanser card's
    with pytest.raises(BoardError, match="card_id"):
        open_board("virtual", spec, card_id="1")      # nor a card's the virtual board's
    with pytest.raises(BoardError, match="plant"):
        open_board("virtual", spec, plant="nope")


def test_a_registered_backend_is_found_first():
    made = []

    class Fake(Board):
        name = "fake"

        def open(self):
            self._open = True

        def read(self):
            return 0, 0.0

        def write(self, v):
            return v

        def close(self):
            self._open = False

    def factory(spec, dt_s, **options):
        made.append(options)
        return Fake()
    register_backend("fake_board", factory)
    b = open_board("fake_board", load_spec(), color="red")
    assert isinstance(b, Fake) and made == [{"color": "red"}]


def test_hardware_has_no_import_cycle_between_board_and_quanser():
    """board.py is the base both import; open_board lives in backends.py, above them."""
    import ast

    def imports(name):
        tree = ast.parse((ROOT / "hardware" / f"{name}.py").read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1}
    assert imports("board") == set()
    assert "board" in imports("quanser") and "backends" not in imports("quanser")
    assert {"board", "quanser"} <= imports("backends")
