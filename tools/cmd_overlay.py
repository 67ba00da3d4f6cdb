"""``ballbeam overlay``: a recorded rig run and its twin in the same Rerun views, with the residuals.

``ballbeam overlay LOG.csv`` replays the log's measured ball position, beam angle and motor
voltage under ``rig/...`` and the twin's under ``twin/...`` (``--twin shadow``: the twin fed
the log's voltage; ``--twin closed-loop``: the twin running the logged controller on the
logged reference), the 3D rig with the twin's ghost over it, and the residuals rig minus twin
under ``residual/...``, whose RMS it prints. ``ballbeam overlay A.csv B.csv`` overlays two
recorded runs (e.g. two twin runs) instead, ``B`` in the twin's place.

Headless by default: without ``--serve`` or ``--spawn`` it writes ``LOG.rrd`` beside the log
(``--save`` names the file). Open an .rrd with ``rerun FILE.rrd``.
"""

from __future__ import annotations

import argparse
import json

from ._args import add_spec_arg


def add_parser(sub, name: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help="a rig run and its twin side by side in Rerun, with the residuals",
                       description="Replay a run log (the rig's or the virtual rig's) through the Rerun views of "
                                   "the twin and the rig: the same plots hold both, the 3D rig shows the twin's "
                                   "ghost over the measured pose, and the residuals (rig - twin) are plotted; "
                                   "their RMS is printed. Headless by default: writes LOG.rrd.")
    p.add_argument("log", metavar="LOG.csv", help="the input: a run log (DIR/run.csv of ballbeam rig run --out DIR, or "
                                                  "of ballbeam simulate --out DIR)")
    p.add_argument("other", metavar="OTHER.csv", nargs="?", default=None,
                   help="a second run log to overlay in the twin's place (e.g. two twin runs) instead of a twin replay "
                        "(default: none, the twin replay of --twin)")
    p.add_argument("--twin", choices=["shadow", "closed-loop"], default="shadow",
                   help="shadow: the twin fed the log's motor voltage (the gap is model error); closed-loop: the "
                        "twin running the logged controller on the logged reference (the gap is performance); "
                        "default shadow")
    p.add_argument("--plant", choices=["twin", "nonlinear"], default="twin",
                   help="the model replayed (default the MuJoCo twin)")
    p.add_argument("--resync", type=float, default=0.0, metavar="S",
                   help="shadow twin: put it back on the rig's measured state every S seconds, so the residuals "
                        "measure the model's error over that horizon (the open loop is unstable: left alone, the "
                        "shadow drifts); default 0, never")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", metavar="FILE.rrd", help="write the recording here (default: LOG.rrd beside the log)")
    out.add_argument("--serve", action="store_true", help="serve a web viewer on localhost until Ctrl-C")
    out.add_argument("--spawn", action="store_true", help="open the native Rerun viewer (needs a display)")
    p.add_argument("--web-port", type=int, default=None, help="web viewer port for --serve (default 9090)")
    p.add_argument("--json", action="store_true", help="print the residuals' RMS as one JSON object")
    add_spec_arg(p)
    return p


def _display_available() -> bool:
    import os
    import sys
    if sys.platform.startswith(("win", "darwin")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args) -> int:
    from pathlib import Path

    from ._validate import check_args, check_output_file
    check_args(args)
    if not (args.serve or args.spawn) and not args.save:      # the default LOG.rrd beside the log
        check_output_file(Path(args.log).with_suffix(".rrd"), "the recording (LOG.rrd; --save names another)",
                          overwrite=args.overwrite)

    import numpy as np

    from ballbeam.models.runlog import read_log
    from ballbeam.models.spec import load_spec

    from .cli import UserError

    meta, data = read_log(args.log)
    if data["t"].size < 2:
        raise UserError(f"{args.log}: fewer than two samples")
    if args.spawn and not _display_available():
        raise UserError("--spawn needs a display (none found): use --save FILE.rrd or --serve")
    if args.web_port is not None and not (0 < args.web_port < 65536):
        raise UserError(f"--web-port must be a TCP port, got {args.web_port}")
    spec = load_spec(args.spec)

    from ballbeam.twin import rerun_layer as rl

    rig = {"t": data["t"], "x": data["x"], "theta": data["theta"], "u": data["u"]}
    if args.other is not None:
        _, od = read_log(args.other)
        n = min(rig["t"].size, od["t"].size)
        if n < 2:
            raise UserError(f"{args.other}: fewer than two samples")
        if abs(float(np.median(np.diff(od["t"][:n]))) - float(np.median(np.diff(rig["t"][:n])))) > 1e-9:
            raise UserError(f"{args.log} and {args.other} have different sample times")
        rig = {k: v[:n] for k, v in rig.items()}
        twin = {"t": rig["t"], "x": od["x"][:n], "theta": od["theta"][:n], "u": od["u"][:n]}
        label = Path(args.other).stem
        what = f"{args.other}"
    elif args.twin == "shadow":
        from ballbeam.twin.shadow import shadow_replay
        twin = shadow_replay(spec, meta, data, plant=args.plant, resync_s=args.resync)
        label = "shadow twin"
        what = "the shadow twin (fed the log's motor voltage" + (f", re-synced every {args.resync:g} s)" if args.resync else ")")
    else:
        from ballbeam.twin.shadow import closed_loop_replay
        twin = closed_loop_replay(spec, meta, data, plant=args.plant)
        n = twin["t"].size
        rig = {k: v[:n] for k, v in rig.items()}
        label = "closed-loop twin"
        what = "the closed-loop twin (the logged controller and reference)"
    res, rms = rl.residual_rms(rig, twin)

    from ballbeam.models.model import load_model

    rec = rl.make_recording()
    bp = rl.blueprint(twin_label=label)
    save = None
    try:
        if args.serve:
            url = rl.attach_sink(rec, "serve", web_port=args.web_port, blueprint_=bp)
        elif args.spawn:
            url = rl.attach_sink(rec, "spawn", blueprint_=bp)
        else:
            save = Path(args.save) if args.save else Path(args.log).with_suffix(".rrd")
            save.parent.mkdir(parents=True, exist_ok=True)
            url = rl.attach_sink(rec, "save", save_path=save, blueprint_=bp)
    except (RuntimeError, OSError, ValueError) as exc:
        raise UserError(f"Rerun: {exc}") from None
    pose = rl.log_scene(rec, load_model(spec), twin=True, twin_label=label)
    rl.send_run(rec, pose, "rig", rig)
    rl.send_run(rec, pose, "twin", twin)
    rl.send_signals(rec, "reference", rig["t"], {"x": data["reference"][:rig["t"].size]} if "reference" in data
                    else {"x": np.zeros(rig["t"].size)})
    rl.send_residuals(rec, rig["t"], res)
    rec.flush()

    units = {k: u for k, (_, u) in rl.SIGNALS.items()}
    if args.json:
        print(json.dumps({"log": str(args.log), "twin": label, "samples": int(rig["t"].size),
                          "rms": rms, "rrd": None if save is None else str(save), "url": url}))
    else:
        print(f"{args.log}: {rig['t'].size} samples against {what}")
        for k, v in rms.items():
            print(f"  RMS residual {k:6s} {v:12.6g} {units[k]}")
        if save is not None:
            print(f"  wrote {save}")
    if save is not None:
        rec.disconnect()
        return 0
    if args.serve:
        import time
        print(f"  web viewer at {url} (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0
