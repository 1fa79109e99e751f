"""``evaluate``: a point section against the exact section of a mesh, on one grid.

    python -m xsection_addon evaluate CLOUD --mesh MODEL --plane z=2.5 --out DIR
    python -m xsection_addon evaluate MESH --plane z=0.8 --thickness 0.5 --pixel 0.02 --out DIR

With ``--mesh``, the point section of CLOUD (any point file) is compared with the
cut of MODEL (any triangle mesh: IFC-derived, CAD, photogrammetry; PLY or OBJ with
faces, in the same coordinates); without, MESH's own vertices are sectioned as the
point cloud (the thesis's experiment).  Writes ``DIR/evaluation.json`` (iou, fp,
fn, intersection in pixels, both areas, the mesh's loops and open chains, the
boundary distances), ``DIR/point_mask.png``, ``DIR/mesh_mask.png``,
``DIR/overlay.png`` (green both, red point-only, blue mesh-only; the thesis's
Figure 7), ``DIR/boundary.png`` (the model's boundary coloured by its distance to
the point section where the scan saw it) and ``DIR/boundary_histogram.png``; with
open chains also ``DIR/mesh_mask_<other mode>.png``.  See docs/evaluation.md.
"""
from __future__ import annotations

import os
import time


def cmd_evaluate(a) -> int:
    from ..core.analysis.meshsection import evaluate_mesh, evaluate_model, write_evaluation
    from .options import params_from_args, plane_from_args, progress_bar, warn
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    with progress_bar(a) as bar:
        if a.mesh_file:
            ev = evaluate_model(a.cloud, a.mesh_file, plane, params, open_mode=a.open, rule=a.mesh_rule,
                                seen_m=a.seen, progress=bar)
        else:
            ev = evaluate_mesh(a.cloud, plane, params, open_mode=a.open, rule=a.mesh_rule, progress=bar)
    out = write_evaluation(ev, a.out)
    meta = ev.to_dict()
    warn(a, meta["warnings"])
    if not a.quiet:
        p = ev.section.params
        alt = meta.get("alternative")
        bd = meta["boundary_distance"]["seen"]
        seen = (f"; boundary where the scan saw the model: median {bd['median_m'] * 100:.1f} cm, "
                f"p95 {bd['p95_m'] * 100:.1f} cm, {100 * bd['within_5cm']:.0f}% within 5 cm "
                f"({meta['boundary_distance']['seen_share'] * 100:.0f}% of the model's boundary seen)"
                if bd["pixels"] else "; the scan saw none of the model's boundary")
        print(f"evaluate {plane.name}: IoU {ev.metrics['iou']:.4f} (intersection {ev.metrics['intersection']}, "
              f"fp {ev.metrics['fp']}, fn {ev.metrics['fn']} px)"
              + (f"; with open chains {alt['open_mode']}: IoU {alt['iou']:.4f}" if alt else "")
              + seen
              + f"; K={p['k']} n={p['depth']} t={p['thickness']:g}, {ev.slice.stats['loops']} loops, "
              f"{ev.slice.stats['open_chains']} open chains -> {os.path.dirname(out['evaluation.json'])} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_command
    p = add_section_command(sub, "evaluate", "IoU, FP/FN and boundary distances of a point section against "
                            "the exact section of a mesh (a separate model with --mesh, else the file's own "
                            "faces)", "cloud", "the point file to section (with --mesh), or a mesh file with faces "
                            "whose vertices are sectioned (.ply, .obj)")
    g = p.add_argument_group("mesh reference")
    g.add_argument("--mesh", dest="mesh_file", metavar="MODEL", default=None,
                   help="a triangle mesh (PLY/OBJ with faces; IFC-derived, CAD, photogrammetry) in the cloud's "
                        "coordinates: the reference the cloud's point section is compared with")
    g.add_argument("--seen", type=float, default=0.05,
                   help="with --mesh: a model boundary pixel counts as seen by the scan when slab points lie "
                        "within this many metres (default 0.05)")
    g.add_argument("--open", choices=("closed", "join"), default="closed",
                   help="open borders of a non-watertight mesh: closed = fill the closed loops only (default); "
                        "join = join open chains end to end, nearest first, and close the rest by its chord")
    g.add_argument("--mesh-rule", choices=("nonzero", "evenodd"), default="nonzero",
                   help="polygon fill rule of the mesh section (default nonzero: union of overlapping parts)")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_evaluate)
