"""``report``: one self-contained HTML page of sections, evaluations and density figures.

    python -m xsection_addon report DIR [DIR ...] --out report.html
    python -m xsection_addon report --cloud CLOUD --plane z=0.3 --plane y=50 [--density] --out report.html
    python -m xsection_addon report --cloud MESH.ply --plane z=0.8 --out report.html     # with IoU

``DIR`` is any output folder of ``section``, ``evaluate``, ``density`` or
``densify`` (or a folder of such folders).  With ``--cloud`` the sections are
run here (``--plane`` repeated, or ``--origin/--normal`` for one arbitrary
plane); a mesh input is also scored against its exact mesh section;
``--density`` adds the density analysis and a spacing map per plane;
``--save DIR`` keeps the section files.  See docs/report.md.
"""
from __future__ import annotations

import os
import sys
import time


def cmd_report(a) -> int:
    from ..core.analysis import report as rp
    from ..core.errors import XSectionError
    from ..core.io.outdir import check_name, check_target, write_file
    from ..core.section.plane import parse_plane
    from .options import params_from_args, progress_bar
    t0 = time.perf_counter()
    if not a.cloud and (a.plane or a.origin or a.normal or a.density or a.save):
        raise XSectionError("--plane, --origin/--normal, --density and --save need --cloud")
    if not a.dirs and not a.cloud:
        raise XSectionError("a report needs output folders (DIR ...) and/or --cloud with --plane")
    out = check_name(a.out)
    if os.path.isdir(out):
        raise XSectionError(f"--out must be a file (report.html), not a folder: {out}")
    if a.save:
        check_target(a.save, rp.SAVE_KIND)
    items = []
    for d in a.dirs:
        items += rp.load_dir(d)
    if a.cloud:
        planes = [parse_plane(s) for s in (a.plane or [])]
        if a.origin or a.normal:
            planes.append(parse_plane(None, a.origin, a.normal, a.up))
        if not planes:
            raise XSectionError("--cloud needs at least one --plane (e.g. z=1.0) or --origin/--normal")
        params = params_from_args(a)
        with progress_bar(a) as bar:
            items += rp.run_items(a.cloud, planes, params, density=a.density,
                                  mesh=False if a.no_mesh else None, open_mode=a.open,
                                  save_dir=a.save, progress=bar)
    title = a.title or (os.path.basename(a.cloud) if a.cloud else "Sections")
    page = rp.build_html(items, title=title, note=a.note or "",
                         command="python -m xsection_addon " + " ".join(sys.argv[1:]) if a.show_command else "")
    write_file(out, page)
    if not a.quiet:
        kinds = {}
        for it in items:
            kinds[it.kind] = kinds.get(it.kind, 0) + 1
        print(f"report: {', '.join(f'{v} {k}' for k, v in kinds.items())} -> {out} "
              f"({os.path.getsize(out) / 1024:.0f} kB, {time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_args
    p = sub.add_parser("report", help="self-contained HTML report of sections, IoU, overlays and density")
    p.add_argument("dirs", nargs="*", metavar="DIR",
                   help="output folders of section / evaluate / density / densify (or folders of them)")
    g = p.add_argument_group("run sections for the report")
    g.add_argument("--cloud", help="point or mesh file to section here")
    g.add_argument("--plane", action="append", metavar="AXIS=VALUE",
                   help="axis plane (repeat for several): z=1.0, y=2.0, x=-3; also top=, front=, side=")
    g.add_argument("--origin", metavar="X,Y,Z", help="one arbitrary plane: a point on it")
    g.add_argument("--normal", metavar="NX,NY,NZ", help="one arbitrary plane: its normal")
    g.add_argument("--up", metavar="UX,UY,UZ", help="arbitrary plane: image up direction")
    g.add_argument("--density", action="store_true", help="add the density analysis and a spacing map per plane")
    g.add_argument("--no-mesh", action="store_true", help="do not score a mesh input against its mesh section")
    g.add_argument("--open", choices=("closed", "join"), default="closed",
                   help="open borders of the mesh reference (see evaluate)")
    g.add_argument("--save", metavar="DIR", help="also write each section's files into DIR/<plane>/")
    add_section_args(p)
    g = p.add_argument_group("page")
    g.add_argument("--title", help="page title (default: the cloud's file name)")
    g.add_argument("--note", help="a paragraph under the title (site, date, operator)")
    g.add_argument("--show-command", action="store_true", help="print the command line on the page")
    p.add_argument("--out", "-o", required=True, help="HTML file to write")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_report)
