"""``densify``: the thesis's densification experiment (Table 7, Figure 17).

    python -m xsection_addon densify MESH --plane z=0.8 --levels 4 --out DIR [section flags]

Midpoint subdivision of the mesh, levels 0..N; at every level the point
section of the vertices is scored against the exact mesh section.  Writes
``DIR/densify.json`` (one row per level), ``DIR/densify.md`` (the table),
``DIR/iou_vs_density.png`` and ``DIR/level_<i>_overlay.png``;
``--write-meshes`` adds ``DIR/level_<i>.ply``.  See docs/evaluation.md.
"""
from __future__ import annotations

import os
import time


def cmd_densify(a) -> int:
    from ..core.analysis.subdivision import densify_experiment, write_densify
    from ..core.errors import XSectionError
    from .options import params_from_args, plane_from_args, progress_bar, warn
    t0 = time.perf_counter()
    if a.levels < 0 or a.levels > 8:
        raise XSectionError(f"--levels must be between 0 and 8, got {a.levels}")
    if not 0 <= a.quantile < 1:
        raise XSectionError(f"--quantile must be in [0, 1), got {a.quantile}")
    plane = plane_from_args(a)
    params = params_from_args(a)
    with progress_bar(a) as bar:
        res = densify_experiment(a.mesh, plane, params, levels=a.levels, quantile=a.quantile,
                                 open_mode=a.open, max_vertices=a.max_vertices,
                                 keep_meshes=a.write_meshes, progress=bar)
    meta = {"mesh": os.path.abspath(a.mesh), "plane": plane.to_dict(), "levels": a.levels,
            "split_quantile": a.quantile, "open_mode": a.open, "parameters": params.as_dict()}
    out = write_densify(res, a.out, meta, f"IoU against peak density - {os.path.basename(a.mesh)}")
    warn(a, res.warnings)
    if not a.quiet:
        print(res.table())
        print(f"-> {os.path.dirname(out['densify.json'])} ({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_command
    p = add_section_command(sub, "densify", "densification experiment: IoU against point density over "
                            "subdivision levels", "mesh", "mesh file with faces (.ply, .obj)")
    g = p.add_argument_group("densification")
    g.add_argument("--levels", type=int, default=4, help="subdivision levels after the original (default 4)")
    g.add_argument("--quantile", type=float, default=0.01,
                   help="edges at or below this quantile of the edge lengths are not split (default 0.01)")
    g.add_argument("--max-vertices", type=int, default=12_000_000,
                   help="stop before a level exceeds this many vertices (default 12M)")
    g.add_argument("--open", choices=("closed", "join"), default="closed",
                   help="open borders of the mesh reference (see evaluate)")
    g.add_argument("--write-meshes", action="store_true", help="also write every level as level_<i>.ply")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_densify)
