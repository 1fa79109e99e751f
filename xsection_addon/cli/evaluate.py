"""``evaluate``: the point section of a mesh's vertices against the exact section of its faces.

    python -m xsection_addon evaluate MESH --plane z=0.8 --thickness 0.5 --pixel 0.02 --out DIR

Writes ``DIR/evaluation.json`` (iou, fp, fn, intersection in pixels, both
areas, the mesh's loops and open chains), ``DIR/point_mask.png``,
``DIR/mesh_mask.png`` and ``DIR/overlay.png`` (green both, red point-only,
blue mesh-only; the thesis's Figure 7); with open chains also
``DIR/mesh_mask_<other mode>.png``.  See docs/evaluation.md.
"""
from __future__ import annotations

import os
import time


def cmd_evaluate(a) -> int:
    from ..core.analysis.meshsection import evaluate_mesh, write_evaluation
    from .options import params_from_args, plane_from_args, progress_bar, warn
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    with progress_bar(a) as bar:
        ev = evaluate_mesh(a.mesh, plane, params, open_mode=a.open, rule=a.mesh_rule, progress=bar)
    out = write_evaluation(ev, a.out)
    meta = ev.to_dict()
    warn(a, meta["warnings"])
    if not a.quiet:
        p = ev.section.params
        alt = meta.get("alternative")
        print(f"evaluate {plane.name}: IoU {ev.metrics['iou']:.4f} (intersection {ev.metrics['intersection']}, "
              f"fp {ev.metrics['fp']}, fn {ev.metrics['fn']} px)"
              + (f"; with open chains {alt['open_mode']}: IoU {alt['iou']:.4f}" if alt else "")
              + f"; K={p['k']} n={p['depth']} t={p['thickness']:g}, {ev.slice.stats['loops']} loops, "
              f"{ev.slice.stats['open_chains']} open chains -> {os.path.dirname(out['evaluation.json'])} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_command
    p = add_section_command(sub, "evaluate", "IoU of the point section of a mesh's vertices against its exact "
                            "mesh section", "mesh", "mesh file with faces (.ply, .obj)")
    g = p.add_argument_group("mesh reference")
    g.add_argument("--open", choices=("closed", "join"), default="closed",
                   help="open borders of a non-watertight mesh: closed = fill the closed loops only (default); "
                        "join = join open chains end to end, nearest first, and close the rest by its chord")
    g.add_argument("--mesh-rule", choices=("nonzero", "evenodd"), default="nonzero",
                   help="polygon fill rule of the mesh section (default nonzero: union of overlapping parts)")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_evaluate)
