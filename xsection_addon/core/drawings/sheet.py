"""Drawing sheets: a section at true scale on ISO paper, as PDF and/or PNG.

Rendered with matplotlib's PDF and Agg backends (imported lazily, no pyplot
and no GUI): the same figure gives a vector PDF (poché and outline as paths,
backdrop as an embedded image, TrueType text) and a raster PNG.

Layout (all in paper millimetres): a border 20 mm from the left edge (filing
margin) and 10 mm from the others; an information strip along the bottom with
the scale bar, the north arrow (plans: grid north = +Y of the file's
coordinate system) or the view key (sections: the cut trace and the viewing
direction in plan), a legend, and the title block (site/file, plane, view,
t, K, n, pixel, scale, points, area, date); the drawing area above it holds
the section at exactly 1:N with a metre grid labelled in world coordinates
where the drawing axes are world axes (X/Y for plans, elevations Z for
vertical sections).

When the drawing does not fit the drawing area at 1:N it is drawn centred and
cropped, a red note says so on the sheet, and :attr:`SheetResult.warnings`
names the size needed and a scale that would fit.

PNG sheets of plans get a world file (``.pgw``) mapping sheet pixels to world
x, y (see :mod:`.georef`).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from ..errors import XSectionError
from ..io import georef
from ..io.outdir import atomic_path, write_file
from ..section.plane import Plane
from . import conventions as dw
from .svg import snap_extent
from .vector import Outline

MARGIN_LEFT, MARGIN = 20.0, 10.0
STRIP_H = 46.0              # information strip height (mm)
TITLE_W = 180.0             # title block width (mm), ISO 7200
PAD = 4.0                   # padding inside the drawing area (mm)
PT_PER_MM = 72.0 / 25.4
INK = "#111111"
GRID = "#8fa3b8"
NOTE = "#c0262d"


@dataclass
class SheetResult:
    files: List[str] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)
    fits: bool = True
    scale: float = 100.0
    paper: str = "A3"
    drawing_mm: Tuple[float, float] = (0.0, 0.0)       # size of the drawing at scale
    area_mm: Tuple[float, float] = (0.0, 0.0)          # drawing area of the sheet
    suggested_scale: Optional[int] = None
    world_file: Optional[str] = None


def _mpl():
    try:
        import matplotlib
        from matplotlib.figure import Figure
        from matplotlib.patches import PathPatch, Rectangle, Polygon, Circle, FancyArrow
        from matplotlib.path import Path
    except ImportError as exc:  # pragma: no cover - pinned in requirements.txt
        raise XSectionError(f"sheets need matplotlib (pip install matplotlib): {exc}")
    return matplotlib, Figure, Path, PathPatch, Rectangle, Polygon, Circle, FancyArrow


def _region_path(Path, rings):
    verts, codes = [], []
    for r in rings:
        n = len(r)
        verts.extend(r.tolist())
        verts.append(r[0].tolist())
        codes.extend([Path.MOVETO] + [Path.LINETO] * (n - 1) + [Path.CLOSEPOLY])
    return Path(np.asarray(verts, float), codes)


def sheet_layout(paper: str, landscape: bool):
    """Paper size and the rectangles (x, y, w, h in mm, origin bottom-left) of the
    drawing area, the title block and the legend strip."""
    W, H = dw.paper_size(paper, landscape)
    x0, y0, x1, y1 = MARGIN_LEFT, MARGIN, W - MARGIN, H - MARGIN
    inner_w = x1 - x0
    if inner_w >= TITLE_W + 110:
        title = (x1 - TITLE_W, y0, TITLE_W, STRIP_H)
        legend = (x0, y0, inner_w - TITLE_W, STRIP_H)
        draw = (x0, y0 + STRIP_H, inner_w, y1 - y0 - STRIP_H)
    else:                       # narrow paper: title block full width, legend strip above
        tw = inner_w
        title = (x0, y0, tw, STRIP_H)
        legend = (x0, y0 + STRIP_H, inner_w, 26.0)
        draw = (x0, y0 + STRIP_H + 26.0, inner_w, y1 - y0 - STRIP_H - 26.0)
    return (W, H), draw, title, legend


def pick_layout(scale, outline: Outline, paper: str, landscape: Optional[bool] = None,
                backdrop=None) -> Tuple[float, bool]:
    """``(scale, landscape)`` of a sheet.

    ``scale`` is a number (kept: a drawing too big for the paper at it is drawn
    cropped, with a warning) or ``"fit"``: the largest standard scale at which the
    drawing's content (the cut plus 0.5 m, and the non-white part of ``backdrop``,
    the RGB elevation on the outline's frame, as :func:`render_sheet` frames it) fits the drawing area.  ``landscape`` None chooses the orientation: the one
    whose fitting scale is larger (a tall plan goes on a portrait sheet), landscape
    when both fit the same; with a number scale, the one the drawing fits at that
    scale, landscape when both or neither do.
    """
    bd = dw.backdrop_bounds(backdrop, outline.frame) if backdrop is not None else None
    ext = dw.content_extent(outline.bounds(), outline.frame, bd)
    size = (ext[2] - ext[0], ext[3] - ext[1])

    def area(ls):
        _, draw, _, _ = sheet_layout(paper, ls)
        return draw[2] - 2 * PAD, draw[3] - 2 * PAD

    options = [True, False] if landscape is None else [bool(landscape)]
    if scale != "fit":
        s = float(scale)
        fits = [ls for ls in options if all(size[k] * dw.mm_per_m(s) <= area(ls)[k] + 1e-6 for k in (0, 1))]
        return s, (fits[0] if fits else options[0])
    best = None
    for ls in options:                       # landscape first: it wins a tie
        s = dw.fitting_scale(size, area(ls))
        if s is not None and (best is None or s < best[0]):
            best = (s, ls)
    if best is None:
        raise XSectionError(f"no standard scale up to 1:10000 fits the section on {paper}")
    return float(best[0]), best[1]


def render_sheet(outline: Outline, meta: dict, pdf: Optional[str] = None, png: Optional[str] = None,
                 paper: str = "A3", landscape: bool = True, scale: float = 100.0,
                 backdrop: Optional[np.ndarray] = None, backdrop_info: Optional[dict] = None,
                 grid: bool = True, title: Optional[str] = None, dpi: int = 200,
                 fill: str = "#1e1e1e", extent=None, clutter: Optional[Outline] = None,
                 clutter_fill: str = dw.CLUTTER_FILL) -> SheetResult:
    """Draw ``outline`` (with ``meta`` = its ``section.json``) on a sheet.

    ``backdrop`` is the RGB elevation on the outline's frame; ``extent`` (plane
    metres) defaults to the cut and backdrop plus 0.5 m.  ``clutter`` (the outline
    of the clutter class on the same frame; None: not drawn) is filled
    ``clutter_fill`` over the backdrop and under the poché, and has a legend entry;
    it does not widen the extent.
    """
    if pdf is None and png is None:
        raise XSectionError("give a PDF and/or a PNG path for the sheet")
    if dpi < 50 or dpi > 1200:
        raise XSectionError(f"--dpi must be between 50 and 1200, got {dpi}")
    matplotlib, Figure, Path, PathPatch, Rectangle, Polygon, Circle, FancyArrow = _mpl()
    plane, frame = outline.plane, outline.frame
    k = dw.mm_per_m(scale)
    (W, H), draw, tb, lg = sheet_layout(paper, landscape)
    res = SheetResult(scale=float(scale), paper=f"{paper.upper()} {'landscape' if landscape else 'portrait'}")
    if backdrop is not None and backdrop.shape[:2] != frame.shape:
        raise XSectionError("the backdrop image is not on the section's grid")
    if clutter is not None and clutter.frame.shape != frame.shape:
        raise XSectionError("the clutter outline is not on the section's grid")

    bd_bounds = None
    if backdrop is not None:
        bd_bounds = dw.backdrop_bounds(backdrop, frame)
    if extent is None:
        extent = dw.content_extent(outline.bounds(), frame, bd_bounds)
    eu0, ev0, eu1, ev1 = extent
    need = ((eu1 - eu0) * k, (ev1 - ev0) * k)
    area = (draw[2] - 2 * PAD, draw[3] - 2 * PAD)
    res.drawing_mm, res.area_mm = need, area
    res.suggested_scale = dw.fitting_scale((eu1 - eu0, ev1 - ev0), area)
    if need[0] > area[0] + 1e-6 or need[1] > area[1] + 1e-6:
        res.fits = False
        alt = (f"1:{res.suggested_scale} fits this paper" if res.suggested_scale else
               "no standard scale up to 1:10000 fits")
        bigger = _paper_that_fits(need, landscape)
        res.warnings.append(
            f"the drawing is {need[0]:.0f} x {need[1]:.0f} mm at {dw.scale_label(scale)} but the "
            f"{res.paper} drawing area is {area[0]:.0f} x {area[1]:.0f} mm: it is cropped "
            f"({alt}{'; ' + bigger + ' holds it at ' + dw.scale_label(scale) if bigger else ''})")
    # drawing axes: centred on the content, exactly k mm per metre
    uc, vc = (eu0 + eu1) / 2, (ev0 + ev1) / 2
    half_u, half_v = draw[2] / 2 / k, draw[3] / 2 / k
    xlim = (uc - half_u, uc + half_u)
    ylim = (vc - half_v, vc + half_v)

    rc = {"pdf.fonttype": 42, "font.family": "DejaVu Sans", "svg.fonttype": "none",
          "path.simplify": False, "image.resample": False}
    with matplotlib.rc_context(rc):
        fig = Figure(figsize=(W / 25.4, H / 25.4))
        fig.patch.set_facecolor("white")
        ax = fig.add_axes([draw[0] / W, draw[1] / H, draw[2] / W, draw[3] / H])
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_axis_off()
        ax.set_aspect("auto")
        if backdrop is not None:
            (c0, r0, c1, r1), (bu0, bv0, bu1, bv1) = snap_extent(
                (max(xlim[0], frame.u0), max(ylim[0], frame.v1), min(xlim[1], frame.u1),
                 min(ylim[1], frame.v0)), frame)
            ax.imshow(backdrop[r0:r1, c0:c1], extent=(bu0, bu1, bv0, bv1), origin="upper",
                      interpolation="nearest", zorder=1, aspect="auto")
        if grid:
            _grid(ax, plane, xlim, ylim, k)
        lw = dw.CUT_LINE_MM * PT_PER_MM
        for reg in (clutter.regions if clutter is not None else []):   # over the grid, under the poché
            ax.add_patch(PathPatch(_region_path(Path, reg.rings()), facecolor=clutter_fill,
                                   edgecolor=dw.CLUTTER_EDGE, linewidth=dw.CLUTTER_LINE_MM * PT_PER_MM,
                                   joinstyle="miter", zorder=2.5))
        for reg in outline.regions:
            ax.add_patch(PathPatch(_region_path(Path, reg.rings()), facecolor=fill, edgecolor=INK,
                                   linewidth=lw, joinstyle="miter", zorder=3))
        if not res.fits:
            ax.text(0.01, 0.99, f"CROPPED: the drawing does not fit at {dw.scale_label(scale)}",
                    transform=ax.transAxes, ha="left", va="top", color=NOTE, fontsize=8, zorder=6,
                    bbox=dict(facecolor="white", edgecolor=NOTE, linewidth=0.6, pad=2))
        pa = fig.add_axes([0, 0, 1, 1], zorder=-1)
        pa.set_xlim(0, W)
        pa.set_ylim(0, H)
        pa.set_axis_off()
        pa.patch.set_alpha(0)
        top = fig.add_axes([0, 0, 1, 1], zorder=5)
        top.set_xlim(0, W)
        top.set_ylim(0, H)
        top.set_axis_off()
        top.patch.set_alpha(0)
        # border and strip frames
        top.add_patch(Rectangle((MARGIN_LEFT, MARGIN), W - MARGIN - MARGIN_LEFT, H - 2 * MARGIN,
                                fill=False, linewidth=0.7 * PT_PER_MM, edgecolor=INK))
        top.plot([draw[0], draw[0] + draw[2]], [draw[1], draw[1]], color=INK, linewidth=0.35 * PT_PER_MM)
        fields = dw.title_fields(meta, scale, res.paper, title)
        _title_block(top, tb, fields, meta, plane, scale, backdrop_info, grid_step=_grid_step(k) if grid else None,
                     Rectangle=Rectangle)
        _legend(top, lg, plane, scale, k, backdrop is not None, backdrop_info, Rectangle, Polygon, Circle, fill,
                clutter_fill if clutter is not None and clutter.regions else None)

        if pdf:
            pdf = os.path.abspath(pdf)
            _save(fig, pdf, "pdf", dpi)
            res.files.append(pdf)
        if png:
            png = os.path.abspath(png)
            _save(fig, png, "png", dpi)
            res.files.append(png)
            wf = _sheet_world_file(fig, ax, plane, dpi)
            if wf is not None:
                res.world_file = georef.world_file_path(png)
                write_file(res.world_file, georef.world_file_text(wf))
                res.files.append(res.world_file)
    return res


def _paper_that_fits(need, landscape) -> Optional[str]:
    for name in ("A4", "A3", "A2", "A1", "A0"):
        for land in (landscape, not landscape):
            _, draw, _, _ = sheet_layout(name, land)
            if need[0] <= draw[2] - 2 * PAD and need[1] <= draw[3] - 2 * PAD:
                return f"{name} {'landscape' if land else 'portrait'}"
    return None


def _save(fig, path, fmt, dpi):
    with atomic_path(path) as tmp:
        if fmt == "pdf":
            from matplotlib.backends.backend_pdf import FigureCanvasPdf
            FigureCanvasPdf(fig)
            fig.savefig(tmp, format="pdf", dpi=dpi, metadata={"Creator": "xsection"})
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            FigureCanvasAgg(fig)
            fig.savefig(tmp, format="png", dpi=dpi)


def _sheet_world_file(fig, ax, plane: Plane, dpi: int):
    """World file of the PNG sheet: sheet pixel → world x, y (plans only)."""
    if abs(float(plane.normal[2])) < georef.HORIZONTAL:
        return None
    fig.set_dpi(dpi)
    h_px = int(fig.bbox.height)           # Agg renders int(height) rows, row 0 at the top
    inv = ax.transData.inverted()
    (ua, va), (ub, vb) = inv.transform([(0.0, h_px), (1.0, h_px - 1.0)])
    return georef.world_file_lines(plane, ua, va, ub - ua, vb - va)


def _grid_step(k: float) -> float:
    for s in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000):
        if s * k >= 18.0:
            return float(s)
    return 1000.0


def _grid(ax, plane, xlim, ylim, k):
    step = _grid_step(k)
    name_u, fu = dw.axis_label(plane, "u")
    name_v, fv = dw.axis_label(plane, "v")
    lw = 0.13 * PT_PER_MM
    dx = (xlim[1] - xlim[0]) * 0.004
    dy = (ylim[1] - ylim[0]) * 0.006
    box = dict(facecolor="white", edgecolor="none", pad=0.6, alpha=0.85)
    # grid lines at round world coordinates where the axis is a world axis
    for lim, f, vertical in ((xlim, fu, True), (ylim, fv, False)):
        vals = _grid_values(lim, f, step)
        for c, w in vals:
            if vertical:
                ax.plot([c, c], ylim, color=GRID, linewidth=lw, zorder=2, linestyle=(0, (6, 3)))
                ax.text(c + dx, ylim[0] + dy, f"{name_u} {_fmt(w, step)}", fontsize=5, color="#40566e",
                        ha="left", va="bottom", zorder=4, bbox=box, clip_on=True)
            else:
                ax.plot(xlim, [c, c], color=GRID, linewidth=lw, zorder=2, linestyle=(0, (6, 3)))
                ax.text(xlim[0] + dx, c + dy, f"{name_v} {_fmt(w, step, name_v == 'Z')}", fontsize=5,
                        color="#40566e", ha="left", va="bottom", zorder=4, bbox=box, clip_on=True)


def _grid_values(lim, f, step):
    """Plane coordinates c within ``lim`` where the labelled value f(c) is a multiple of step."""
    a, b = f(lim[0]), f(lim[1])
    lo, hi = min(a, b), max(a, b)
    out = []
    w = math.ceil(lo / step - 1e-9) * step
    sign = 1.0 if b >= a else -1.0
    while w <= hi + 1e-9:
        c = lim[0] + (w - a) * sign
        out.append((c, w))
        w += step
    return out


def _fmt(w, step, signed=False):
    dec = max(0, -int(math.floor(math.log10(step)))) if step < 1 else 0
    s = f"{w:+.{max(dec, 2)}f}" if signed else f"{w:.{dec}f}"
    return s.replace("-", "−")


def _title_block(ax, rect, fields, meta, plane, scale, bd_info, grid_step, Rectangle):
    x, y, w, h = rect
    lw = 0.35 * PT_PER_MM
    ax.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor=INK, linewidth=0.5 * PT_PER_MM))
    f = dict(fields)
    head_h = 13.0
    # head row: site (large), what the drawing is, the scale
    ax.plot([x, x + w], [y + h - head_h, y + h - head_h], color=INK, linewidth=lw)
    ax.plot([x + w - 34, x + w - 34], [y + h - head_h, y + h], color=INK, linewidth=lw)
    ax.text(x + 2.5, y + h - 4.2, f["site / file"], fontsize=11, weight="bold", va="center", ha="left",
            color=INK, clip_on=False)
    kind = "PLAN" if dw.is_plan(plane) else "SECTION"
    ax.text(x + 2.5, y + h - 10.0, f"{kind}  {f['plane']}  ·  {f['view']}", fontsize=6.2, va="center",
            ha="left", color=INK)
    ax.text(x + w - 17, y + h - 5.3, dw.scale_label(scale), fontsize=13, weight="bold", ha="center",
            va="center", color=INK)
    ax.text(x + w - 17, y + h - 10.6, f["scale"].split("(")[-1].rstrip(")") if "(" in f["scale"] else "",
            fontsize=5.5, ha="center", va="center", color="#444444")
    depth = f"{bd_info['depth_limit']:g} m, {bd_info['shade']}" if bd_info else "none"
    cells = [("source file", f["source"]), ("slab thickness t", f["slab t"]), ("closing", f["closing"]),
             ("pixel", f["pixel"]), ("points in slab", f["points in slab"]), ("cut area", f["cut area"]),
             ("backdrop", depth), ("grid", f"{grid_step:g} m" if grid_step else "none"),
             ("date", f["date"]), ("software", f["software"]),
             ("coordinates", "file (survey) CRS, metres"), ("drawing no.", meta.get("_sheet_no", "1"))]
    ncol, nrow = 3, 4
    cw, ch = w / ncol, (h - head_h) / nrow
    for i, (lab, val) in enumerate(cells):
        r, c = divmod(i, ncol)
        cx, cy = x + c * cw, y + h - head_h - (r + 1) * ch
        ax.add_patch(Rectangle((cx, cy), cw, ch, fill=False, edgecolor=INK, linewidth=0.18 * PT_PER_MM))
        ax.text(cx + 1.5, cy + ch - 1.6, lab.upper(), fontsize=4.2, color="#666666", va="top", ha="left")
        ax.text(cx + 1.5, cy + 2.0, _clip(str(val), 38), fontsize=6.3, color=INK, va="bottom", ha="left")


def _clip(s, n):
    return s if len(s) <= n else s[: n - 1] + "…"


def _legend(ax, rect, plane, scale, k, has_backdrop, bd_info, Rectangle, Polygon, Circle, fill,
            clutter_fill=None):
    x, y, w, h = rect
    ax.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor=INK, linewidth=0.5 * PT_PER_MM))
    # scale bar
    bar = dw.scale_bar(scale, target_mm=min(70.0, max(30.0, w * 0.38)))
    seg = bar.segment_m * k
    bx, by = x + 6.0, y + h - 16.0
    for i in range(bar.segments):
        ax.add_patch(Rectangle((bx + i * seg, by), seg, 2.2, facecolor=INK if i % 2 == 0 else "white",
                               edgecolor=INK, linewidth=0.18 * PT_PER_MM))
    for i, lab in enumerate(bar.labels()):
        ax.text(bx + i * seg, by - 1.4, lab, fontsize=5.5, ha="center", va="top", color=INK)
    ax.text(bx + bar.segments * seg + 2.0, by + 1.1, "m", fontsize=5.5, va="center", color=INK)
    ax.text(bx, by + 5.0, f"SCALE {dw.scale_label(scale)}", fontsize=7, weight="bold", va="bottom", color=INK)
    # legend swatches: under the scale bar, or beside it in a low strip (narrow paper), where
    # under it they would run into the bar's labels
    low = h < 40.0
    lx, ly = (bx + bar.segments * seg + 12.0, by) if low else (bx, y + 5.0)
    ax.add_patch(Rectangle((lx, ly), 6, 3.5, facecolor=fill, edgecolor=INK, linewidth=0.35 * PT_PER_MM))
    ax.text(lx + 8, ly + 1.75, "cut (poché)", fontsize=5.5, va="center", color=INK)
    if clutter_fill is not None:       # beside the poché in a low strip, else above it
        cx2, cy2 = (lx + 32, ly) if low else (lx, ly + 6.0)
        ax.add_patch(Rectangle((cx2, cy2), 6, 3.5, facecolor=clutter_fill, edgecolor=dw.CLUTTER_EDGE,
                               linewidth=dw.CLUTTER_LINE_MM * PT_PER_MM))
        ax.text(cx2 + 8, cy2 + 1.75, "clutter, beyond the cut", fontsize=5.5, va="center", color=INK)
    if has_backdrop:
        bx2, by2 = (lx, ly - 6.0) if low else (lx + 32, ly)
        for j, g in enumerate(("#464646", "#8c8c8c", "#d2d2d2")):
            ax.add_patch(Rectangle((bx2 + j * 2.2, by2), 2.2, 3.5, facecolor=g, edgecolor="none"))
        lim = f"{bd_info['depth_limit']:g} m" if bd_info else ""
        ax.text(bx2 + 8, by2 + 1.75, f"beyond the cut, to {lim} ({'near dark, far light' if (bd_info or {}).get('shade') != 'rgb' else 'scan colours'})",
                fontsize=5.5, va="center", color=INK)
    # orientation symbol at the right end of the strip (smaller in a low strip: the N inside it)
    r = 9.0 if not low else min(9.0, (h - 8.0) / 2.6)
    cx, cy = x + w - 17.0, y + h / 2 + (1.0 if not low else -1.0)
    if dw.is_plan(plane):
        north = dw.north_in_drawing(plane) or (0.0, 1.0)
        _north_arrow(ax, cx, cy, r, north, Polygon, Circle)
    else:
        _view_key(ax, cx, cy, r, plane, Polygon, Circle)


def _north_arrow(ax, cx, cy, r, d, Polygon, Circle):
    dx, dy = d
    px, py = -dy, dx
    tip = (cx + dx * r, cy + dy * r)
    tail = (cx - dx * r * 0.75, cy - dy * r * 0.75)
    left = (tail[0] + px * r * 0.45, tail[1] + py * r * 0.45)
    right = (tail[0] - px * r * 0.45, tail[1] - py * r * 0.45)
    mid = (cx - dx * r * 0.35, cy - dy * r * 0.35)
    ax.add_patch(Circle((cx, cy), r * 0.8, fill=False, edgecolor=INK, linewidth=0.25 * PT_PER_MM))
    ax.add_patch(Polygon([tip, left, mid], closed=True, facecolor=INK, edgecolor=INK, linewidth=0.3))
    ax.add_patch(Polygon([tip, right, mid], closed=True, facecolor="white", edgecolor=INK, linewidth=0.5))
    ax.text(cx + dx * (r + 2.6), cy + dy * (r + 2.6), "N", fontsize=8, weight="bold", ha="center",
            va="center", color=INK)
    ax.text(cx, cy - r - 3.2, "grid north (+Y)", fontsize=4.5, ha="center", va="center", color="#444444")


def _view_key(ax, cx, cy, r, plane, Polygon, Circle):
    """Plan key of a vertical section: north up, the cut trace, the viewing direction."""
    info = dw.view_in_plan(plane)
    ax.add_patch(Circle((cx, cy), r * 0.8, fill=False, edgecolor="#777777", linewidth=0.2 * PT_PER_MM))
    ax.text(cx, cy + r * 0.8 + 1.8, "N", fontsize=6.5, weight="bold", ha="center", va="center", color=INK)
    ax.plot([cx, cx], [cy + r * 0.55, cy + r * 0.8], color=INK, linewidth=0.3 * PT_PER_MM)
    if info is None:
        return
    (vx, vy), (tx, ty) = info
    L = r * 0.95
    ax.plot([cx - tx * L, cx + tx * L], [cy - ty * L, cy + ty * L], color=INK,
            linewidth=0.7 * PT_PER_MM, linestyle=(0, (5, 1.5, 1, 1.5)))
    for s in (-0.6, 0.6):
        bx, by = cx + tx * L * s, cy + ty * L * s
        tip = (bx + vx * r * 0.55, by + vy * r * 0.55)
        px, py = -vy, vx
        base = (bx + vx * r * 0.1, by + vy * r * 0.1)
        ax.add_patch(Polygon([tip, (base[0] + px * 1.6, base[1] + py * 1.6),
                              (base[0] - px * 1.6, base[1] - py * 1.6)], closed=True,
                             facecolor=INK, edgecolor=INK, linewidth=0.3))
    az = dw.azimuth_deg(-plane.normal)
    ax.text(cx, cy - r - 3.2, f"looking {dw.compass_word(az)} ({az:.0f}°)", fontsize=4.8,
            ha="center", va="center", color="#444444")


def sheet_from_section(section_dir: str, pdf: Optional[str] = None, png: Optional[str] = None,
                       tolerance: Optional[float] = None, use_backdrop: bool = True, clutter: bool = True,
                       **kw) -> SheetResult:
    """Sheet of a section directory (its ``backdrop.png`` under the poché if present, its clutter
    class in grey with ``clutter``); ``scale`` and ``landscape`` as :func:`pick_layout`
    (default: the largest fitting scale, either way)."""
    from .backdrop import read_backdrop, read_backdrop_info
    from .vector import clutter_from_section, outline_from_section
    outline, meta = outline_from_section(section_dir, tolerance)
    if clutter:
        kw.setdefault("clutter", clutter_from_section(section_dir, outline, tolerance))
        kw.setdefault("clutter_fill", dw.clutter_color(meta))
    bd = read_backdrop(section_dir) if use_backdrop else None
    info = read_backdrop_info(section_dir) if bd is not None else None
    kw["scale"], kw["landscape"] = pick_layout(kw.get("scale", "fit"), outline, kw.get("paper", "A3"),
                                               kw.get("landscape"), bd)
    return render_sheet(outline, meta, pdf=pdf, png=png, backdrop=bd, backdrop_info=info, **kw)
