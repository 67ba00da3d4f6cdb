"""``ballbeam regenerate-models``: rewrite (or check) every generated model file from the rig spec.

Run from a checkout of the repository (the current folder or one above it holds ``pyproject.toml``
of ``ballbeam`` and ``models/rig_spec.toml``), it works on that checkout's ``models/`` and its
``rig_spec.toml``; elsewhere on the installed package's. It always says which folder it used.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers, name: str) -> argparse.ArgumentParser:
    p = subparsers.add_parser(name, help="regenerate models/ballbeam.xml, scene.xml and assets/* from the rig spec "
                                         "(models/bb01.xml for --spec bb01)",
                              description="Regenerate the MJCF model, the scene and the meshes from a rig spec "
                                          "(or, with --check, compare them with a regeneration and write nothing). "
                                          "A lever-arm spec (--spec bb01) has one file, bb01.xml.")
    from ._args import add_spec_arg
    add_spec_arg(p, extra="a built-in name means the models folder's own copy of that spec",
                 default_text="the models folder's rig_spec.toml: the checkout's models/rig_spec.toml when run from a "
                              "checkout, else the installed package's")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="the models folder to write (default: the checkout's models/ when run from a checkout of the "
                        "repository, else the installed ballbeam.models package)")
    p.add_argument("--check", action="store_true",
                   help="write nothing; list the files that differ from a regeneration, exit 1 if any does")
    return p


def find_checkout(start: Path | None = None) -> Path | None:
    """The root of the ballbeam checkout holding ``start`` (default the current folder), or None."""
    here = (start or Path.cwd()).resolve()
    for d in (here, *here.parents):
        pp = d / "pyproject.toml"
        if (d / "models" / "rig_spec.toml").is_file() and pp.is_file():
            try:
                text = pp.read_text(encoding="utf-8")
            except OSError:
                continue
            if 'name = "ballbeam"' in text:
                return d
    return None


def run(args) -> int:
    from ballbeam.models import build
    from ballbeam.models.spec import BUILTIN_SPECS, load_spec

    from ._validate import check_args
    check_args(args)
    if args.out:
        out, where = Path(args.out), "--out"
    else:
        root = find_checkout()
        if root is not None:
            out, where = root / "models", "the checkout"
        else:
            out, where = Path(build.__file__).resolve().parent, "the installed package"
    spec_path = args.spec
    if spec_path is None and (out / "rig_spec.toml").is_file():
        spec_path = out / "rig_spec.toml"
    elif spec_path in BUILTIN_SPECS and not Path(spec_path).exists() and (out / BUILTIN_SPECS[spec_path]).is_file():
        spec_path = out / BUILTIN_SPECS[spec_path]       # a built-in name: the folder's own copy of that spec
    spec = load_spec(spec_path)
    spec_name = spec_path if spec_path is not None else "the bundled spec"
    files = build.build_all(spec)
    if args.check:
        stale = [rel for rel, data in files.items()
                 if not (out / rel).is_file() or (out / rel).read_bytes() != data]
        for rel in stale:
            print(f"differs: {out / rel}")
        verdict = f"{len(stale)} of {len(files)} differ" if stale else f"all {len(files)} up to date"
        print(f"checked {len(files)} generated files in {out} ({where}) against {spec_name}: {verdict}")
        return 1 if stale else 0
    for p in build.write_models(out, spec):
        print(p)
    print(f"wrote {len(files)} generated files in {out} ({where}) from {spec_name}")
    return 0
