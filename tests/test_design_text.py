"""``ballbeam design --structure mpc|feedback_linearisation|sliding_mode`` prints a readable design (no raw
Python dict), whose numbers are the --json description's."""

from __future__ import annotations

import json

import pytest

from ballbeam.tools.cli import main


@pytest.mark.parametrize("argv, shown", [
    (["--structure", "mpc", "--horizon", "20", "--Q", "10,1,10,1", "--R", "0.05"],
     lambda d: [f"{d['horizon']} MPC periods (0.4 s)", "Q = diag(10, 1, 10, 1)", f"{d['qp_variables']} variables",
                f"K = [{d['K_lqr'][0]:.5g}, ", "|theta| <= 30 deg"]),
    (["--structure", "sliding_mode"], lambda d: [f"S = [{d['S'][0]:.5g}, ", "eta = 3 V"]),
    (["--structure", "feedback_linearisation"],
     lambda d: [f"error gains [{d['error_gains'][0]:.5g}, ", f"K = [{d['K_linear'][0]:.5g}, ", "0.35 and 0.45 rad"]),
])
def test_the_design_is_readable_and_its_numbers_are_the_descriptions(argv, shown, capsys):
    pytest.importorskip("osqp", reason="the mpc extra (osqp) is not installed") if argv[1] == "mpc" else None
    assert main(["design", *argv, "--json"]) == 0
    desc = json.loads(capsys.readouterr().out)
    assert main(["design", *argv]) == 0
    text = capsys.readouterr().out
    assert "{" not in text and "':" not in text and "None" not in text       # no repr of a dict or a None
    assert text.startswith(f"design {argv[1]}:")
    for s in shown(desc):
        assert s in text, (s, text)
