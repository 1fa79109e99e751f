"""Drawing commands: ``vector``, ``backdrop``, ``sheet`` and ``drawing``.

* ``vector SECTION_DIR --svg out.svg --dxf out.dxf --scale 50`` — outlines of a
  section as true-scale SVG, DXF (metres, world coordinates), GeoJSON (plans)
  or JSON;
* ``backdrop CLOUD SECTION_DIR --depth-limit 10`` — the elevation behind the
  cut on the section's grid (``backdrop.png``);
* ``sheet SECTION_DIR --pdf sheet.pdf --png sheet.png --paper A3 [--scale 50]`` —
  a drawing sheet with scale bar, north arrow / view key, grid, title block; by
  default at the largest standard scale that fits the paper, in the orientation
  that holds it larger;
* ``drawing CLOUD --plane ... --out DIR`` — all of it in one go: the section
  files, the backdrop, drawing.svg, drawing.dxf, sheet.pdf and sheet.png.

``vector``, ``sheet`` and ``drawing`` draw the section's clutter class (clutter
and what lies beyond the cut: ``stage_10_clutter.png``, else the grey of
``section.png``) light grey under the poché by default; ``--clutter hide``
leaves it out (no SVG layer ``clutter``, no DXF layer ``CLUTTER``).

Heavy libraries (ezdxf, matplotlib) are imported inside the functions.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ..core.errors import XSectionError
from .options import add_section_command, params_from_args, plane_from_args, progress_bar, warn

FORMATS = ("svg", "dxf", "pdf", "png")
_FITTED = " (the largest standard scale that fits)"


def _scale_arg(p, default="100"):
    if default == "fit":
        p.add_argument("--scale", default="fit",
                       help="drawing scale 1:N, e.g. 50 or 1:50, or fit (default): the largest standard "
                            "scale at which the drawing fits the paper (a given scale that does not fit is "
                            "drawn cropped, with a warning)")
        return
    p.add_argument("--scale", default=default,
                   help=f"drawing scale 1:N, e.g. 50 or 1:50 (default {default})")


def _vector_args(p):
    g = p.add_argument_group("vector outline")
    g.add_argument("--tolerance", type=float, default=None,
                   help="outline simplification in metres (default half a pixel; 0 = exact pixel staircase)")
    g.add_argument("--min-area", type=float, default=0.0, help="leave out pieces smaller than this, m² (default 0)")
    g.add_argument("--dxf-coords", choices=("both", "world", "plane"), default="both",
                   help="DXF coordinates: world (in the plane at its true 3-D place), plane (2-D u, v), "
                        "both (world in model space + a 2-D block SECTION_2D; default)")


def _clutter_arg(p):
    # dest clutter_mode: the section flag --no-clutter (the classification itself) is dest clutter
    p.add_argument("--clutter", dest="clutter_mode", choices=("show", "hide"), default="show",
                   help="the clutter class (clutter and what lies beyond the cut, grey in section.png): show "
                        "it light grey under the poché (default; SVG layer 'clutter', DXF layer CLUTTER) or "
                        "hide it")


def _section_clutter(a, section_dir, outline, tolerance, min_area=0.0):
    """The clutter outline of a section folder when ``--clutter show``, else None."""
    from ..core.drawings.vector import clutter_from_section
    return clutter_from_section(section_dir, outline, tolerance, min_area) if a.clutter_mode == "show" else None


def _sheet_args(p):
    g = p.add_argument_group("sheet")
    g.add_argument("--paper", default="A3", help="A4, A3, A2, A1 or A0 (default A3)")
    o = g.add_mutually_exclusive_group()
    o.add_argument("--landscape", dest="landscape", action="store_true", default=None,
                   help="landscape sheet (default: landscape or portrait, whichever holds the drawing at the "
                        "larger scale; landscape when both do)")
    o.add_argument("--portrait", dest="landscape", action="store_false", help="portrait sheet")
    g.add_argument("--dpi", type=int, default=200, help="PNG sheet resolution (default 200)")
    g.add_argument("--title", default=None, help="site name for the title block (default: the file name)")
    g.add_argument("--no-grid", action="store_true", help="no metre grid")


def _backdrop_args(g, with_switch=False):
    if with_switch:
        g.add_argument("--backdrop", action="store_true",
                       help="also render the elevation behind the cut (backdrop.png) and draw it under the poché")
    g.add_argument("--depth-limit", type=float, default=10.0,
                   help="backdrop: points up to this far behind the plane, metres (default 10)")
    g.add_argument("--shade", choices=("depth", "rgb"), default="depth",
                   help="backdrop: grey by depth (near dark, far light; default) or the scan's colours")
    g.add_argument("--fade", type=float, default=0.4,
                   help="backdrop, rgb shading: fade towards white at the depth limit, 0..1 (default 0.4)")
    g.add_argument("--gap-fill", type=int, default=1,
                   help="backdrop: fill empty pixels from neighbours within this many pixels (default 1)")


def _resolve_scale(text, allow_fit=False):
    from ..core.drawings import conventions as dw
    if allow_fit and str(text).strip().lower() == "fit":
        return "fit"
    return dw.parse_scale(text)


def _say(a, msg):
    if not getattr(a, "quiet", False):
        print(msg)


def cmd_vector(a) -> int:
    from ..core.drawings.vector import outline_from_section
    from ..core.drawings.writers import outline_geojson, write_outline
    scale = _resolve_scale(a.scale)
    t0 = time.perf_counter()
    outline, meta = outline_from_section(a.section, a.tolerance, a.min_area)
    if a.geojson:
        outline_geojson(outline)           # refuse before anything is written
    svg, dxf = a.svg, a.dxf
    if not (a.svg or a.dxf or a.geojson or a.json):
        svg, dxf = os.path.join(a.section, "outline.svg"), os.path.join(a.section, "outline.dxf")
    files = write_outline(outline, meta, a.section, svg, dxf, a.geojson, a.json, scale, a.dxf_coords,
                          use_backdrop=not a.no_backdrop,
                          clutter=_section_clutter(a, a.section, outline, a.tolerance, a.min_area)
                          if (svg or dxf) else None)
    _say(a, f"outline: {len(outline)} regions, {outline.hole_count} holes, {outline.vertex_count} vertices, "
            f"{outline.area:.2f} m² (pixels {outline.pixel_area:.2f} m², tolerance {outline.tolerance * 1000:g} mm) "
            f"-> {', '.join(files)} ({time.perf_counter() - t0:.2f} s)")
    return 0


# -- backdrop ------------------------------------------------------------------------
def cmd_backdrop(a) -> int:
    from ..core.drawings.backdrop import check_backdrop_args, make_backdrop, write_backdrop
    from ..core.io.export import read_section, section_geometry
    check_backdrop_args(a.depth_limit, a.shade, a.fade, a.gap_fill)
    t0 = time.perf_counter()
    _, meta = read_section(a.section)
    frame, plane = section_geometry(meta)
    bd = make_backdrop(a.cloud, plane, frame, a.depth_limit, a.shade, a.fade, a.gap_fill)
    files = write_backdrop(bd, a.section)
    _say(a, f"backdrop: {bd.info['points']} points up to {a.depth_limit:g} m behind the cut, "
            f"{bd.info['pixels_covered']} pixels ({a.shade}) -> {files['backdrop.png']} "
            f"({time.perf_counter() - t0:.2f} s)")
    return 0


# -- sheet ---------------------------------------------------------------------------
def cmd_sheet(a) -> int:
    from ..core.drawings.backdrop import read_backdrop, read_backdrop_info
    from ..core.drawings.sheet import render_sheet
    from ..core.drawings.vector import outline_from_section
    from ..core.drawings.sheet import pick_layout
    from ..core.drawings.conventions import CLUTTER_FILL, clutter_color
    from ..core.drawings.writers import check_sheet
    from ..core.io.outdir import transaction
    check_sheet(a.paper, a.dpi)
    scale = _resolve_scale(a.scale, allow_fit=True)
    t0 = time.perf_counter()
    outline, meta = outline_from_section(a.section, a.tolerance)
    pdf, png = a.pdf, a.png
    if not (pdf or png):
        pdf, png = os.path.join(a.section, "sheet.pdf"), os.path.join(a.section, "sheet.png")
    bd = read_backdrop(a.section) if not a.no_backdrop else None
    clutter = _section_clutter(a, a.section, outline, a.tolerance)
    fitted = scale == "fit"
    scale, landscape = pick_layout(scale, outline, a.paper, a.landscape, bd)
    with transaction():     # the PDF, the PNG and its world file: all or none
        res = render_sheet(outline, meta, pdf=pdf, png=png, paper=a.paper, landscape=landscape, scale=scale,
                           backdrop=bd, backdrop_info=read_backdrop_info(a.section) if bd is not None else None,
                           grid=not a.no_grid, title=a.title, dpi=a.dpi,
                           fill=meta.get("parameters", {}).get("color", "#1e1e1e"),
                           clutter=clutter, clutter_fill=clutter_color(meta) if clutter is not None else CLUTTER_FILL)
    warn(a, res.warnings)
    _say(a, f"sheet {res.paper} at 1:{res.scale:g}{_FITTED if fitted else ''} -> {', '.join(res.files)} "
            f"({time.perf_counter() - t0:.2f} s)")
    return 0


# -- drawing -------------------------------------------------------------------------
def cmd_drawing(a) -> int:
    from ..core.drawings.backdrop import backdrop_files, check_backdrop_args, make_backdrop
    from ..core.drawings.vector import check_tolerance
    from ..core.drawings.writers import check_sheet
    from ..core.io.export import KIND
    from ..core.io.outdir import check_target, staged_folder
    from ..core.section.pipeline import as_source, run_section
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    out_dir = check_target(a.out, KIND)
    formats = [f.strip().lower() for f in a.formats.split(",") if f.strip()]
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise XSectionError(f"unknown drawing format(s) {', '.join(bad)} (use {', '.join(FORMATS)})")
    scale = _resolve_scale(a.scale, allow_fit=True)
    check_sheet(a.paper, a.dpi)
    use_bd = not a.no_backdrop
    if use_bd:
        check_backdrop_args(a.depth_limit, a.shade, a.fade, a.gap_fill)
    check_tolerance(a.tolerance, a.min_area)
    src = as_source(a.cloud)
    if use_bd and params.frame is None:
        params = _frame_with_backdrop(src, plane, params, a.depth_limit)
    with progress_bar(a) as bar:
        result = run_section(src, plane, params, progress=bar)
    extra = {}
    bd = None
    if use_bd:
        bd = make_backdrop(src, plane, result.frame, a.depth_limit, a.shade, a.fade, a.gap_fill)
        extra.update(backdrop_files(bd))
    # the section, its backdrop and every drawing go into --out at once: all or none
    with staged_folder(out_dir, KIND) as tmp:
        fitted = scale == "fit"
        written, res, outline, scale, landscape = _drawing_files(a, result, plane, params, bd, extra, formats,
                                                                 scale, use_bd, tmp)
    written = [os.path.join(out_dir, os.path.relpath(p, tmp)) for p in written]
    if res is not None:
        warn(a, res.warnings)
    warn(a, result.warnings)
    on = f" on {a.paper.upper()} {'landscape' if landscape else 'portrait'}" if {"pdf", "png"} & set(formats) else ""
    _say(a, f"drawing {plane.name} at 1:{scale:g}{_FITTED if fitted else ''}{on}: {len(outline)} regions, "
            f"{outline.area:.2f} m² cut{', backdrop %d px' % bd.info['pixels_covered'] if bd is not None else ''} "
            f"-> {out_dir} [{', '.join(os.path.basename(p) for p in written)}] ({time.perf_counter() - t0:.2f} s)")
    return 0


def _drawing_files(a, result, plane, params, bd, extra, formats, scale, use_bd, out_dir):
    """Write the section files and the drawings of ``drawing`` into ``out_dir``."""
    from ..core.drawings.sheet import pick_layout, render_sheet
    from ..core.drawings.vector import vectorize
    from ..core.drawings.writers import write_outline
    from ..core.io.export import read_json, write_section
    files = write_section(result, out_dir, stages=not a.no_stages, extra_files=extra)
    meta = read_json(files["section.json"], "section.json")
    outline = vectorize(result.mask, result.frame, plane, a.tolerance, a.min_area)
    clutter = None
    if a.clutter_mode == "show" and result.clutter is not None:
        clutter = vectorize(result.clutter, result.frame, plane, a.tolerance, a.min_area)
    scale, landscape = pick_layout(scale, outline, a.paper, a.landscape, bd.image if bd is not None else None)
    written = write_outline(outline, meta, out_dir,
                            svg=os.path.join(out_dir, "drawing.svg") if "svg" in formats else None,
                            dxf=os.path.join(out_dir, "drawing.dxf") if "dxf" in formats else None,
                            scale=scale, dxf_coords=a.dxf_coords, use_backdrop=use_bd, clutter=clutter)
    res = None
    if "pdf" in formats or "png" in formats:
        res = render_sheet(outline, meta,
                           pdf=os.path.join(out_dir, "sheet.pdf") if "pdf" in formats else None,
                           png=os.path.join(out_dir, "sheet.png") if "png" in formats else None,
                           paper=a.paper, landscape=landscape, scale=scale,
                           backdrop=bd.image if bd is not None else None,
                           backdrop_info=bd.to_dict() if bd is not None else None, grid=not a.no_grid,
                           title=a.title, dpi=a.dpi, fill=params.color, clutter=clutter,
                           clutter_fill=params.clutter_color)
        written += res.files
    return written, res, outline, scale, landscape


def _frame_with_backdrop(src, plane, params, depth_limit):
    """Params whose explicit frame covers the slab AND what is seen behind it (the
    section's own margin rule and robust extent), so the elevation is not cut off at
    the edge of the slab's extent."""
    from ..core.section.params import SectionParams
    from ..core.section.pipeline import frame_for_slab
    from ..core.section.slab import select_points
    t = params.slab_thickness
    sl = select_points(src, plane, -float(depth_limit), t / 2.0)
    if len(sl) == 0 or not np.any(np.abs(sl.d) <= t / 2.0):
        return params                      # let run_section report the empty slab
    f = frame_for_slab(sl, params)
    return SectionParams(**{**params.as_dict(), "frame": [f.u0, f.v1, f.u1, f.v0]})


def register(sub) -> None:
    p = sub.add_parser("vector", help="section outlines as true-scale SVG / DXF / GeoJSON / JSON")
    p.add_argument("section", help="section directory (mask.png + section.json)")
    p.add_argument("--svg", metavar="PATH", help="SVG at true scale (1 unit = 1 mm on paper)")
    p.add_argument("--dxf", metavar="PATH",
                   help="DXF in metres, layers SECTION_POCHE/SECTION_OUTLINE/BACKDROP/ANNOTATION (and CLUTTER)")
    p.add_argument("--geojson", metavar="PATH", help="GeoJSON polygons in world x, y (plans only)")
    p.add_argument("--json", metavar="PATH", help="rings in plane metres and world coordinates")
    _scale_arg(p)
    _vector_args(p)
    _clutter_arg(p)
    p.add_argument("--no-backdrop", action="store_true", help="do not include the section's backdrop.png")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_vector)

    p = sub.add_parser("backdrop", help="render the cloud behind a section's cut on its grid (backdrop.png)")
    p.add_argument("cloud", help="the point file the section was cut from")
    p.add_argument("section", help="section directory (mask.png + section.json)")
    _backdrop_args(p)
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_backdrop)

    p = sub.add_parser("sheet", help="a drawing sheet (PDF/PNG) of a section at true scale")
    p.add_argument("section", help="section directory (mask.png + section.json)")
    p.add_argument("--pdf", metavar="PATH", help="PDF sheet (default SECTION/sheet.pdf when no output is named)")
    p.add_argument("--png", metavar="PATH", help="PNG sheet (plans also get a .pgw world file)")
    _scale_arg(p, "fit")
    p.add_argument("--tolerance", type=float, default=None, help="outline simplification, metres")
    _sheet_args(p)
    _clutter_arg(p)
    p.add_argument("--no-backdrop", action="store_true", help="leave out the section's backdrop.png")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_sheet)

    p = add_section_command(sub, "drawing", "section + backdrop + SVG + DXF + PDF/PNG sheet, in one go")
    p.add_argument("--out", "-o", required=True, help="output directory (the section files and the drawings)")
    p.add_argument("--no-stages", action="store_true", help="do not write the stage_*.png images")
    p.add_argument("--formats", default="svg,dxf,pdf,png", help="drawings to write (default svg,dxf,pdf,png)")
    _scale_arg(p, "fit")
    _vector_args(p)
    _sheet_args(p)
    _clutter_arg(p)
    g = p.add_argument_group("backdrop")
    g.add_argument("--no-backdrop", action="store_true", help="no elevation behind the cut")
    _backdrop_args(g)
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_drawing)
