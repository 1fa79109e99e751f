"""``series``: many parallel sections from one pass over a cloud.

    python -m xsection_addon series CLOUD --axis y --from 2 --to 20 --step 0.5 --out DIR [section flags]
    python -m xsection_addon series CLOUD --origin X,Y,Z --normal NX,NY,NZ --from -5 --to 5 --step 1 --out DIR

Each section is written like ``section`` (``DIR/<nnn>_<axis><value>/``), plus
``DIR/index.json`` and ``DIR/contact.png``.
"""
from __future__ import annotations

import time

from ..core.errors import XSectionError


def cmd_series(a) -> int:
    from ..core.drawings import conventions as dw
    from ..core.runs.series import BackdropSpec, axis_series, offset_series, run_series
    from ..core.section.plane import parse_vector, Plane
    from .options import params_from_args, progress_bar, warn
    t0 = time.perf_counter()
    if a.axis and (a.origin or a.normal):
        raise XSectionError("give either --axis or --origin/--normal, not both")
    if a.axis:
        planes = axis_series(a.axis, a.start, a.stop, a.step)
        describe = {"axis": a.axis, "from": a.start, "to": a.stop, "step": a.step}
    elif a.origin and a.normal:
        base = Plane.from_normal(parse_vector(a.origin, "--origin"), parse_vector(a.normal, "--normal"),
                                 parse_vector(a.up, "--up") if a.up else None)
        planes = offset_series(base, a.start, a.stop, a.step)
        describe = {"origin": base.origin.tolist(), "normal": base.normal.tolist(), "from": a.start,
                    "to": a.stop, "step": a.step, "offsets_along": "normal"}
    else:
        raise XSectionError("a series needs --axis (x, y or z) or --origin and --normal")
    params = params_from_args(a)
    backdrop = None
    if a.backdrop:
        backdrop = BackdropSpec(a.depth_limit, a.shade, a.fade, a.gap_fill)
    vectors = None
    if a.svg or a.dxf:
        from ..core.drawings.vector import check_tolerance
        check_tolerance(a.tolerance)
        vectors = {"svg": a.svg, "dxf": a.dxf, "scale": dw.parse_scale(a.scale), "tolerance": a.tolerance,
                   "dxf_coords": a.dxf_coords, "clutter": a.clutter_mode == "show"}
    with progress_bar(a) as bar:
        res = run_series(a.cloud, planes, a.out, params, frame_mode=a.frame_mode, backdrop=backdrop,
                         stages=not a.no_stages, vectors=vectors, progress=bar, describe=describe)
    warn(a, res.warnings)
    if not a.quiet:
        n = len(res.sections)
        empty = sum(1 for s in res.sections if s["empty"])
        tm = res.index["timings_s"]
        print(f"series: {n} sections ({empty} empty), one scan {tm.get('scan', 0):.2f} s, "
              f"frame {a.frame_mode} -> {res.out_dir} (index.json, contact.png) "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_args
    p = sub.add_parser("series", help="many parallel sections from one pass over the cloud")
    p.add_argument("cloud", help="point file")
    g = p.add_argument_group("series planes")
    g.add_argument("--axis", choices=("x", "y", "z"), help="axis planes: --from/--to are coordinates on this axis")
    g.add_argument("--origin", metavar="X,Y,Z", help="arbitrary planes: a point of the base plane")
    g.add_argument("--normal", metavar="NX,NY,NZ", help="arbitrary planes: the normal (--from/--to are offsets along it)")
    g.add_argument("--up", metavar="UX,UY,UZ", help="arbitrary planes: image up direction")
    g.add_argument("--from", dest="start", type=float, required=True, help="first plane (coordinate or offset, m)")
    g.add_argument("--to", dest="stop", type=float, required=True, help="last plane (included when on the step)")
    g.add_argument("--step", type=float, required=True, help="distance between planes, metres")
    g.add_argument("--frame-mode", choices=("common", "own"), default="common",
                   help="common: one frame for the whole series, masks stack pixel for pixel (default); "
                        "own: each section its own extent")
    add_section_args(p)
    g = p.add_argument_group("drawings")
    g.add_argument("--backdrop", action="store_true", help="backdrop.png behind every cut (same pass)")
    g.add_argument("--depth-limit", type=float, default=10.0, help="backdrop depth limit, metres (default 10)")
    g.add_argument("--shade", choices=("depth", "rgb"), default="depth", help="backdrop shading (default depth)")
    g.add_argument("--fade", type=float, default=0.4, help="rgb backdrop fade with depth, 0..1 (default 0.4)")
    g.add_argument("--gap-fill", type=int, default=1, help="backdrop splat radius, pixels (default 1)")
    g.add_argument("--svg", action="store_true", help="outline.svg in every section folder")
    g.add_argument("--dxf", action="store_true", help="outline.dxf in every section folder")
    g.add_argument("--scale", default="100", help="drawing scale 1:N for --svg/--dxf (default 100)")
    g.add_argument("--tolerance", type=float, default=None, help="outline simplification, metres")
    g.add_argument("--dxf-coords", choices=("both", "world", "plane"), default="both")
    g.add_argument("--clutter", dest="clutter_mode", choices=("show", "hide"), default="show",
                   help="--svg/--dxf: draw the clutter class (clutter and what lies beyond the cut) light grey "
                        "under the poché (show, default) or leave it out (hide)")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--no-stages", action="store_true", help="do not write the stage_*.png images")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_series)
