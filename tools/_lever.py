"""The lever-arm layout's (``--spec bb01``) ``validate-linearisation`` report and ``design``, and the
one-line refusal of the commands that do not know that layout yet (``simulate``, ``render`` and ``rig``
run it through the shared paths)."""

from __future__ import annotations

import json


def run_validate(args, spec) -> int:
    import numpy as np

    from ballbeam.twin.lever_validate import lever_report

    rep = lever_report(spec)
    if args.json:
        print(json.dumps(rep))
        return 0
    np.set_printoptions(precision=5, suppress=True)
    print("lever-arm MuJoCo model linearised about the level beam (friction off), state [x, x_dot, theta, theta_dot]:")
    print("A_mujoco =\n", np.array(rep["A_mujoco"]))
    print("B_mujoco =", np.array(rep["B_mujoco"]).ravel())
    print("A_analytic =\n", np.array(rep["A_analytic"]))
    print("B_analytic =", np.array(rep["B_analytic"]).ravel())
    for k, v in rep["entry_errors"].items():
        print(f"  entry {k}: {100 * v:7.3f} %")
    print(f"ball gain A[1,2]: MuJoCo {rep['mujoco_a']:.5f}, EE222's 5 g r/(7 L) {rep['ee222_a']:.5f}")
    return 0


#: ``design`` options that are the thesis' linear designs' only (a lever-arm spec refuses them in one line)
_THESIS_DESIGN_OPTIONS = ("poles", "observer", "observer_poles", "observer_scale", "G", "Qn", "Rn", "coupling",
                          "back_emf", "horizon", "mpc_rate", "eta")


def run_design(args, spec) -> int:
    """``design --spec bb01``: the lever-arm LQR (``--preset lqr`` or ``lqr-ee222``, ``--Q q_x[,q_i]``, ``--R``)."""
    from ballbeam.control.lever_arm import LEVER_DESIGNS
    from ballbeam.control.lever_design import LeverDesignRequest, design_report
    from ballbeam.control.presets import DesignError

    from ._args import parse_numbers

    if args.structure != "state_feedback" or args.method not in (None, "lqr") or args.no_integral:
        raise DesignError(f"a lever-arm spec ({spec.source}) designs its LQR with integral action only "
                          f"(--preset {' or '.join(LEVER_DESIGNS)}, --Q q_x[,q_i], --R r_u)")
    given = [f"--{o.replace('_', '-')}" for o in _THESIS_DESIGN_OPTIONS if getattr(args, o, None) is not None]
    if given:
        raise DesignError(f"{given[0]} is an option of the thesis' designs; a lever-arm spec takes --preset "
                          f"{' or '.join(LEVER_DESIGNS)}, --Q q_x[,q_i], --R r_u, --dt")
    kw = {}
    if args.preset is not None:
        if args.preset not in LEVER_DESIGNS:
            raise DesignError(f"--preset {args.preset}: a lever-arm spec's designs are {', '.join(LEVER_DESIGNS)}")
        kw["preset"] = args.preset
    q = parse_numbers(args.Q, "--Q")
    if q is not None:
        if len(q) not in (1, 2):
            raise DesignError(f"--Q: a lever-arm LQR weighs x and the integral of its error: q_x[,q_i], got {len(q)} values")
        kw["q_x"] = q[0]
        if len(q) == 2:
            kw["q_i"] = q[1]
    if args.R is not None:
        kw["r_u"] = args.R
    if args.dt is not None and not (args.dt > 0):
        raise DesignError("--dt must be positive")
    req = LeverDesignRequest(**kw)
    rep = design_report(spec, req, args.dt)
    if args.save:
        from pathlib import Path
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)   # checked creatable by check_args
        Path(args.save).write_text(json.dumps(req.to_json(), indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(rep))
        if args.save:
            import sys
            print(f"design: saved to {args.save} (use --controller {args.save})", file=sys.stderr)
        return 0
    import numpy as np
    np.set_printoptions(precision=5, suppress=True)
    c = rep["controllability"]
    print(f"design {req.preset}: LQR with integral action on the {req.model} model of {spec.source} "
          f"(q_x {req.q_x:g}, r_u {req.r_u:g}, q_i {req.q_i:g}), dt {rep['dt_s']:g} s")
    print(f"  state {rep['state_order']}; controllability rank {c['rank']} (condition {c['condition']:.3g})")
    print(f"  K  = {np.array(rep['K'])}   (u = u0 - K [x - r, x_dot, theta, theta_dot, integral])")
    print(f"  u0 = {rep['u0_V']:.4f} V (holds the level beam)")
    mags = [abs(complex(*z)) for z in rep["poles_z"]]
    print(f"  closed-loop poles |z|: {np.array(sorted(mags))} (all inside the unit circle: {max(mags) < 1})")
    if args.save:
        print(f"  saved to {args.save} (use --controller {args.save})")
    return 0


#: the commands that know the lever-arm layout so far
LEVER_COMMANDS = ("simulate", "validate-linearisation", "render", "rig", "design", "regenerate-models", "identify",
                  "robustness", "montecarlo")


def require_supported(args) -> None:
    """One line and exit 2 (not a traceback deep in the thesis rig's code) for a lever-arm spec given to a
    command that does not know that layout yet."""
    spec_arg = getattr(args, "spec", None)
    if spec_arg is None or args.command in LEVER_COMMANDS:
        return
    from ballbeam.models.spec import load_spec

    from ._errors import UserError

    spec = load_spec(spec_arg)
    if spec.layout != "direct":
        raise UserError(f"--spec {spec_arg}: the {spec.layout} layout runs in {' and '.join(LEVER_COMMANDS)} so far, "
                        f"not in {args.command}")
