"""``sample`` and ``demo``: generated ruins with exact ground truth.

The generators live in the ``xsection_synth`` package beside ``xsection_addon/``
in the source repository (the tests and benchmarks use them too); the Blender
extension does not ship them, so these two commands work from a checkout only.
"""
from __future__ import annotations

import importlib
import os

from ..core.errors import XSectionError


def synth(module: str):
    """``xsection_synth.<module>``, or a one-line error where the package is absent."""
    try:
        return importlib.import_module(f"xsection_synth.{module}")
    except ImportError as exc:
        if "xsection_synth" not in str(exc):
            raise
        raise XSectionError("the sample and demo commands need the xsection_synth package of the "
                            "source repository: run them from a checkout's root (make demo)")


def cmd_sample(a) -> int:
    from ..core.io.outdir import atomic_path
    from ..core.io.readers.ply import write_ply
    _, cloud = synth("ruins").sample_ruin(a.variant, seed=a.seed, size=a.size, target_points=a.points)
    out = os.path.abspath(a.out)
    attrs = cloud.attributes
    with atomic_path(out) as tmp:
        write_ply(tmp, cloud.file_xyz, rgb=attrs.get("rgb"), normals=attrs.get("normal"),
                  scalars={"label": attrs["label"]} if "label" in attrs else None,
                  comments=[f"xsection synthetic ruin variant={a.variant} seed={a.seed} size={a.size}"])
    print(f"wrote {len(cloud)} points ({a.variant}) to {out}")
    return 0


def cmd_demo(a) -> int:
    return synth("demo").run_demo(a.out, render=not a.no_render, quiet=a.quiet)


def register(sub) -> None:
    p = sub.add_parser("sample", help="write a synthetic ruin (with exact ground truth) as PLY")
    p.add_argument("--variant", default="medium", choices=("dense", "medium", "sparse", "patchy", "occluded"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=float, default=1.0, help="horizontal scale of the ruin")
    p.add_argument("--points", type=int, default=None, help="target point count (sets the spacing)")
    p.add_argument("--out", "-o", required=True, help="output .ply")
    p.set_defaults(func=cmd_sample)

    p = sub.add_parser("demo", help="sample ruin -> sections -> presentation render, into --out")
    p.add_argument("--out", "-o", default="out")
    p.add_argument("--no-render", action="store_true", help="skip the Blender render")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_demo)
