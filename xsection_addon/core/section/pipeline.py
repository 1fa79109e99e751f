"""The section pipeline: cloud + plane → filled section, every stage kept.

Stages (each a pure function of the previous image, see the modules named):

1. ``raw``       one point marks its pixel                     (raster)
2. ``dilated``   n dilations by a (2K+1)² square               (morphology)
3. ``closed``    then n erosions [+ the extra closing round]   (morphology)
4. ``holes``     enclosed background holes that are cavities   (fill)
5. ``filled``    closed ∪ holes                                (fill)
6. ``denoised``  specks below the minimum area removed         (post)
7. ``ground``    vertical sections: ground gaps bridged, base,  (post, fill)
                 and the cavities the base closes filled
8. ``final``     splat and slab biases removed, pinholes filled (post)

:func:`run_section` does the whole job from a file or cloud;
:func:`process_raster` runs stages 2–8 on any raw raster, e.g. one that
Blender's section camera produced.
"""
from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import cv2
import numpy as np

from ..cloud import CloudSource, MemorySource, PointCloud
from ..errors import XSectionError
from ..io.readers import open_cloud
from . import auto as auto_mod
from .bridges import bridges, supported
from .bridges import draw as draw_segments
from .fill import FILL_RULES, fill_holes, find_holes
from .morphology import dilate, erode, extra_closing
from .plane import Plane
from .post import PixelStats, denoise, fill_pinholes, ground_base, ground_profile, subpixel_trim
from .raster import DEFAULT_PIXEL_BUDGET, Frame, make_frame, rasterize
from .slab import Slab, check_thickness, select_points, select_slab

#: stage names in order, with their fixed file numbers (stage_<n>_<name>.png)
STAGES = ("raw", "dilated", "closed", "holes", "filled", "denoised", "ground", "final")
DEFAULT_THICKNESS = 0.5

ProgressFn = Optional[Callable[[float, str], None]]


@dataclass
class SectionParams:
    """Every parameter of a section (the CLI flags and the Blender panel)."""

    thickness: Optional[float] = None   # metres; None = 0.5, or chosen by auto
    pixel: float = 0.02                 # metres per pixel
    k: int = 1                          # element half-size K: (2K+1)² square
    depth: int = 3                      # n dilations then n erosions
    extra_closing: bool = False         # the thesis's Shift+C
    fill_rule: str = "inscribed"        # inscribed | area | none
    max_wall: float = 1.2               # inscribed rule: widest cavity (m)
    max_hole_area: float = 2.0          # area rule: largest hole filled (m²)
    leak_gap: float = 0.8               # inscribed rule: tolerated outline gaps (m); 0 = off
    bridge_gap: float = 2.5             # join facing free ends of outlines up to this (m); 0 = off
    context: bool = False               # fill cavities both neighbouring slabs agree on
    context_offset: Optional[float] = None  # offset of those slabs (m); None = thickness
    denoise_area: float = 0.01          # specks below this (m²) removed; 0 = off
    thesis_erosion: bool = False        # the thesis's denoise (erosion of depth 1)
    ground: Optional[bool] = None       # ground line + base; None = vertical planes only
    ground_gap: float = 2.0             # widest ground gap bridged (m)
    subpixel: bool = True               # remove the half-pixel splat bias
    margin: float = 0.5                 # frame margin around the slab (m)
    frame: Optional[Sequence[float]] = None  # explicit (u_min, v_min, u_max, v_max)
    auto: bool = False                  # choose K, n (and t) from the slab
    pixel_budget: int = DEFAULT_PIXEL_BUDGET
    force: bool = False                 # allow rasters over the budget
    color: str = "#1e1e1e"              # fill colour of section.png

    def validate(self) -> None:
        if self.thickness is not None:
            check_thickness(self.thickness)
        if not np.isfinite(self.pixel) or self.pixel <= 0:
            raise XSectionError(f"pixel size must be > 0 metres, got {self.pixel}")
        if self.fill_rule not in FILL_RULES:
            raise XSectionError(f"unknown fill rule '{self.fill_rule}' (use {', '.join(FILL_RULES)})")
        for name in ("k", "depth"):
            val = getattr(self, name)
            if int(val) != val or val < 0:
                raise XSectionError(f"{name} must be a whole number >= 0, got {val}")
        if self.margin < 0:
            raise XSectionError(f"margin must be >= 0 metres, got {self.margin}")
        parse_color(self.color)

    def as_dict(self) -> dict:
        d = asdict(self)
        if d["frame"] is not None:
            d["frame"] = [float(x) for x in d["frame"]]
        return d


def parse_color(text: str) -> tuple:
    t = str(text).strip().lstrip("#")
    if len(t) != 6:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")
    try:
        return tuple(int(t[i:i + 2], 16) for i in (0, 2, 4))
    except ValueError:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")


@dataclass
class SectionResult:
    plane: Plane
    frame: Frame
    params: dict                       # effective parameters (auto choices applied)
    stages: "OrderedDict[str, np.ndarray]"
    slab_points: int
    stats: dict = field(default_factory=dict)
    timings: Dict[str, float] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    auto: Optional[dict] = None
    source: dict = field(default_factory=dict)

    @property
    def mask(self) -> np.ndarray:
        return self.stages["final"]


class _Clock:
    def __init__(self, timings):
        self.timings = timings
        self.t = time.perf_counter()

    def lap(self, name):
        now = time.perf_counter()
        self.timings[name] = round(self.timings.get(name, 0.0) + now - self.t, 6)
        self.t = now


def process_raster(raw: np.ndarray, frame: Frame, k: int, n: int, params: SectionParams,
                   vertical: bool, pixel_stats: Optional[PixelStats] = None,
                   timings: Optional[dict] = None, thickness: Optional[float] = None,
                   context: Optional[Callable[[], Sequence[np.ndarray]]] = None):
    """Stages 2–8 on a raw 0/255 raster.  Returns ``(stages, stats)``.

    ``pixel_stats`` (per-pixel sums of the points behind ``raw``, see
    :class:`~xsection_addon.core.section.post.PixelStats`) enables the boundary
    correction; with their signed distances and ``thickness`` it also corrects
    oblique surfaces.  Without them the final stage equals the ground stage.
    ``context`` returns the filled sections of the slabs just in front of and
    behind this one; it is called only when outlines stay broken (see
    :func:`context_fill`).
    """
    timings = {} if timings is None else timings
    clock = _Clock(timings)
    p = frame.pixel
    stages: "OrderedDict[str, np.ndarray]" = OrderedDict(raw=raw)
    stats: dict = {}
    stages["dilated"] = dilate(raw, k, n)
    clock.lap("dilate")
    closed = erode(stages["dilated"], k, n)
    if params.extra_closing:
        closed = extra_closing(closed, k)
    stages["closed"] = closed
    clock.lap("erode")
    outline = closed
    loose = np.zeros((0, 2))
    if params.bridge_gap > 0 and params.fill_rule != "none":
        segments, loose = bridges(closed, p, params.bridge_gap, min(params.bridge_gap, params.max_wall / 2),
                                  params.max_wall)
        stats["bridges"] = len(segments)
        stats["free_ends_left"] = int(len(loose))
        if segments:
            outline = np.maximum(closed, draw_segments(segments, closed.shape))
        clock.lap("bridges")
    holes, report = find_holes(outline, p, params.fill_rule, params.max_wall,
                               params.max_hole_area, params.leak_gap)
    if outline is not closed:
        guessed = [sg for sg in segments if getattr(sg, "kind", "") in ("corner", "side")]
        if guessed:
            holes, dropped = drop_invented_holes(holes, closed, draw_segments(guessed, closed.shape),
                                                 reach=params.max_wall / p)
            stats["holes_dropped_mostly_extensions"] = dropped
    stages["holes"] = holes
    stats["holes"] = report.to_dict()
    clock.lap("holes")
    filled = fill_holes(closed, holes)
    if outline is not closed:
        # keep only the extensions that close a filled cavity
        used = supported(segments, holes)
        stats["bridges_used_px"] = int(np.count_nonzero(used))
        filled = np.maximum(filled, used)
    if context is not None and len(loose):
        clock.lap("fill")
        added = context_fill(filled, context(), loose)
        stats["context_filled_m2"] = round(float(np.count_nonzero(added)) * p * p, 4)
        filled = np.maximum(filled, added)
        clock.lap("context")
    stages["filled"] = filled
    clock.lap("fill")
    img, specks = denoise(stages["filled"], p, params.denoise_area, params.thesis_erosion)
    stages["denoised"] = img
    stats["specks_removed"] = specks
    clock.lap("denoise")
    use_ground = vertical if params.ground is None else bool(params.ground)
    if use_ground:
        rows, bridged = ground_profile(img, p, params.ground_gap)
        img = ground_base(img, rows)
        # walls and columns standing on the ground are open at their feet (no ground was
        # scanned under them) until the base closes them: fill the cavities that closes
        holes2, report2 = find_holes(img, p, params.fill_rule, params.max_wall,
                                     params.max_hole_area, params.leak_gap)
        img = fill_holes(img, holes2)
        stages["ground"] = img
        stats["ground_columns"] = int((rows >= 0).sum())
        stats["ground_bridged_columns"] = int(bridged)
        stats["ground_holes"] = report2.to_dict()
        clock.lap("ground")
    if params.subpixel and pixel_stats is not None:
        final, cleared = subpixel_trim(img, frame, pixel_stats, thickness, band=closed)
        # the correction moves boundaries; it must not open holes inside the solid
        final, restored = restore_enclosed(final, img)
        stats["subpixel_cleared"] = cleared - restored
    else:
        final = img.copy()
    if params.denoise_area > 0:
        # pinholes: enclosed background specks below the speck area (left by the trim
        # or by the fill) are filled, as section specks were removed above
        final, pinholes = fill_pinholes(final, p, params.denoise_area)
        stats["pinholes_filled"] = pinholes
    stages["final"] = final
    clock.lap("subpixel")
    stats["section_pixels"] = int(np.count_nonzero(final))
    stats["section_area_m2"] = round(stats["section_pixels"] * p * p, 4)
    return stages, stats


def restore_enclosed(final: np.ndarray, before: np.ndarray) -> tuple:
    """Refill enclosed holes of ``final`` that were solid in ``before`` throughout.
    Returns ``(image, pixels_restored)``."""
    bg = cv2.compare(final, 0, cv2.CMP_EQ)
    n, lab = cv2.connectedComponents(bg, connectivity=4, ltype=cv2.CV_32S)
    if n <= 2:
        return final, 0
    was_bg = np.bincount(lab[before == 0], minlength=n)[:n] > 0
    edge = np.concatenate([lab[0, :], lab[-1, :], lab[:, 0], lab[:, -1]])
    touches = np.bincount(edge, minlength=n)[:n] > 0
    fix = ~was_bg & ~touches
    fix[0] = False
    if not fix.any():
        return final, 0
    out = final.copy()
    sel = fix[lab]
    out[sel] = 255
    return out, int(np.count_nonzero(sel))


def drop_invented_holes(holes: np.ndarray, closed: np.ndarray, extensions: np.ndarray,
                        reach: int, share: float = 0.5) -> tuple:
    """Holes more than ``share`` of whose rim is guessed extension, not scanned outline.

    Completion may only *close* a cavity the scan outlined; a region enclosed
    mostly by corner or side-on extensions (two of them meeting off a
    buttress, say) was invented by them.  Returns the holes without those, and
    how many were dropped."""
    n, lab = cv2.connectedComponents(holes, connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return holes, 0
    # the hole label beside each pixel (its 4 neighbours; 0 = none)
    pad = np.pad(lab, 1)
    beside = np.maximum.reduce([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
    rim = (holes == 0) & (beside > 0)
    ext = rim & (extensions > 0)
    scanned = rim & (closed > 0) & ~ext
    n_ext = np.bincount(beside[ext], minlength=n)
    n_scan = np.bincount(beside[scanned], minlength=n)
    suspect = n_ext > share * (n_ext + n_scan)
    suspect[0] = False
    if not suspect.any():
        return holes, 0
    # a bite out of the scanned solid (an occlusion in a thick band) lies inside the solid's
    # closing by the extensions' reach (pixels); a region off a convex corner does not
    reach = max(3, int(reach))
    h, w = holes.shape
    out = holes.copy()
    dropped = 0
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    for lb in np.flatnonzero(suspect):
        ys, xs = np.nonzero(lab == lb)
        y0, y1 = max(0, ys.min() - 2 * reach), min(h, ys.max() + 2 * reach + 1)
        x0, x1 = max(0, xs.min() - 2 * reach), min(w, xs.max() + 2 * reach + 1)
        solid = cv2.morphologyEx(closed[y0:y1, x0:x1], cv2.MORPH_CLOSE, ker)
        inside = np.count_nonzero(solid[ys - y0, xs - x0])
        if inside < 0.5 * len(ys):
            out[ys, xs] = 0
            dropped += 1
    return out, dropped


def context_fill(filled: np.ndarray, neighbours: Sequence[np.ndarray], loose: np.ndarray,
                 reach: int = 3) -> np.ndarray:
    """Cavity pixels that the slabs in front of and behind the cut agree on.

    An occlusion can take a whole stretch of a wall's face out of the slab,
    too long to bridge; the same face is usually there a little above and
    below (or in front and behind).  A background pixel of the cut that both
    neighbouring sections fill is taken as solid — but only in connected
    pieces touched by two free ends of broken outlines (within ``reach``
    pixels: the two ends of the broken face), so an opening whose reveals were
    scanned (a window narrower than the slab offset, say) stays open.
    """
    if len(neighbours) < 2 or not len(loose):
        return np.zeros_like(filled)
    both = neighbours[0].copy()
    for other in neighbours[1:]:
        both = cv2.bitwise_and(both, other)
    cand = cv2.bitwise_and(both, cv2.compare(filled, 0, cv2.CMP_EQ))
    n, lab = cv2.connectedComponents(cand, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return np.zeros_like(filled)
    h, w = filled.shape
    xy = np.round(loose).astype(np.int64)
    xs, ys = np.clip(xy[:, 0], 0, w - 1), np.clip(xy[:, 1], 0, h - 1)
    # which pieces each free end touches (its (2·reach+1)² neighbourhood)
    touched = np.zeros(n, np.int64)
    for x, y in zip(xs, ys):
        win = lab[max(0, y - reach):y + reach + 1, max(0, x - reach):x + reach + 1]
        ids = np.unique(win)
        touched[ids[ids > 0]] += 1
    # a face broken by an occlusion leaves two free ends on the piece behind it
    hit = touched >= 2
    return np.where(hit, 255, 0).astype(np.uint8)[lab]


def frame_for_slab(slab: Slab, params: SectionParams) -> Frame:
    """The raster frame of a slab: its robust extent plus the margin, which is at
    least the closing reach + 3 pixels (so closing never runs into the edge), or
    ``params.frame``; refuses rasters over the pixel budget unless forced."""
    reach = (auto_mod.MAX_BRIDGE / params.pixel / 2.0) if params.auto else params.k * params.depth
    margin = max(params.margin, (reach + 3) * params.pixel)
    return make_frame(slab.u, slab.v, params.pixel, margin, bounds=params.frame,
                      pixel_budget=params.pixel_budget, force=params.force)


def check_slab(slab: Slab, plane: Plane, thickness: float) -> None:
    if len(slab) == 0:
        raise XSectionError(
            f"empty slab: no points within ±{thickness / 2:g} m of the plane "
            f"({_describe_plane(plane)}; the cloud has {slab.total_points} points)")


def section_from_raster(src: CloudSource, plane: Plane, params: SectionParams, slab: Slab,
                        frame: Frame, raw: np.ndarray, thickness: float, k: int, n: int,
                        u=None, v=None, d=None, col=None, row=None,
                        timings: Optional[dict] = None, warnings: Optional[List[str]] = None,
                        auto_info: Optional[dict] = None, source_extra: Optional[dict] = None,
                        context: bool = True,
                        pixel_stats: Optional[PixelStats] = None) -> SectionResult:
    """Stages 2–8 on a raw raster of ``slab`` and the :class:`SectionResult`.

    ``u``/``v``/``d``/``col``/``row`` are the points behind ``raw`` (default: the
    slab's, rasterised on ``frame``).  The Blender layer passes the raster its
    section camera produced.  ``context`` allows the neighbour-slab context
    fill when ``params.context`` asks for it.  The points are reduced to
    per-pixel sums (:class:`PixelStats`) right away; a caller that made them
    itself passes ``pixel_stats`` (and may have dropped the points).
    """
    timings = {} if timings is None else timings
    warnings = [] if warnings is None else warnings
    n_slab = len(slab) if u is None else len(u)
    if pixel_stats is None:
        if u is None:
            u, v, d = slab.u, slab.v, slab.d
        pixel_stats = PixelStats.from_points(frame, u, v, d, col, row)
    del u, v, d, col, row
    outside = n_slab - int(round(float(pixel_stats.count.sum(dtype=np.float64))))
    if outside >= n_slab:
        raise XSectionError("no slab points fall inside the frame")
    if outside:
        warnings.append(f"{outside} slab points lie outside the frame (far outliers or an "
                        f"explicit --frame) and were left out")
    eff = SectionParams(**{**params.as_dict(), "thickness": thickness, "k": k, "depth": n})

    def neighbours():
        """Filled sections of the two slabs offset by ±context_offset (same frame)."""
        off = eff.context_offset if eff.context_offset else thickness
        quiet = SectionParams(**{**eff.as_dict(), "subpixel": False, "context": False})
        out = []
        for sign in (-1.0, 1.0):
            lo, hi = sorted((sign * (off - thickness / 2), sign * (off + thickness / 2)))
            nb = select_points(src, plane, lo, hi)
            nraw = rasterize(frame, nb.u, nb.v)[0]
            st, _ = process_raster(nraw, frame, k, n, quiet, plane.is_vertical)
            out.append(st["ground"] if "ground" in st else st["filled"])
        return out

    stages, stats = process_raster(raw, frame, k, n, eff, plane.is_vertical, pixel_stats,
                                   timings=timings, thickness=thickness,
                                   context=neighbours if (eff.context and context) else None)
    stats["points_outside_frame"] = outside
    stats["nonfinite_dropped"] = slab.nonfinite
    src_info = {"path": getattr(src, "path", ""), "format": getattr(src, "format", ""),
                "points": int(slab.total_points), "shift": [float(x) for x in src.shift]}
    src_info.update(source_extra or {})
    return SectionResult(plane=plane, frame=frame, params=eff.as_dict(), stages=stages,
                         slab_points=n_slab, stats=stats, timings=timings,
                         warnings=warnings, auto=auto_info, source=src_info)


def as_source(cloud) -> CloudSource:
    """A :class:`CloudSource` for a path, a source or a :class:`PointCloud`."""
    if isinstance(cloud, PointCloud):
        return MemorySource(cloud)
    if isinstance(cloud, CloudSource):
        return cloud
    return open_cloud(cloud)


def run_section(cloud, plane: Plane, params: Optional[SectionParams] = None,
                progress: ProgressFn = None) -> SectionResult:
    """Section ``cloud`` (path, :class:`CloudSource` or :class:`PointCloud`) by ``plane``."""
    params = params or SectionParams()
    params.validate()
    timings: Dict[str, float] = {}
    clock = _Clock(timings)
    say = progress or (lambda f, m: None)
    say(0.0, "opening")
    src = as_source(cloud)
    clock.lap("open")
    t_given = params.thickness
    t_select = t_given if t_given is not None else DEFAULT_THICKNESS
    slab = select_slab(src, plane, t_select, progress=lambda f, m: say(0.05 + 0.45 * f, m))
    slab.index = None           # which points of the file: not needed here (memory on huge slabs)
    clock.lap("slab")
    warnings: List[str] = []
    if slab.nonfinite:
        warnings.append(f"dropped {slab.nonfinite} points with NaN/inf coordinates")
    check_slab(slab, plane, t_select)
    say(0.5, "rasterizing")
    frame = frame_for_slab(slab, params)
    raw, col, row, inside = rasterize(frame, slab.u, slab.v)
    clock.lap("raster")
    k, n = params.k, params.depth
    auto_info = None
    thickness = t_select
    if params.auto:
        choice = auto_mod.calibrate(raw, col, row, inside, params.pixel, t_select, frame.width,
                                    user_thickness=t_given)
        if t_given is None and choice.thickness_advice[1] < t_select:
            thickness = choice.thickness_advice[1]
            slab = slab.subset(np.abs(slab.d) <= thickness / 2.0)
            check_slab(slab, plane, thickness)
            raw, col, row, inside = rasterize(frame, slab.u, slab.v)
            choice = auto_mod.calibrate(raw, col, row, inside, params.pixel, thickness,
                                        frame.width, user_thickness=thickness)
        k, n = choice.k, choice.n
        auto_info = choice.to_dict()
        warnings.extend(choice.warnings)
        clock.lap("auto")
    say(0.6, "closing")
    # reduce the points to per-pixel sums, then let them go before the image stages
    pixel_stats = PixelStats.from_points(frame, slab.u, slab.v, slab.d, col, row)
    slab = Slab(slab.plane, slab.dmin, slab.dmax, None, None, None, None, slab.total_points,
                slab.nonfinite, count=len(slab))
    del col, row, inside
    result = section_from_raster(src, plane, params, slab, frame, raw, thickness, k, n,
                                 timings=timings, warnings=warnings, auto_info=auto_info,
                                 pixel_stats=pixel_stats)
    say(1.0, "done")
    return result


def _describe_plane(plane: Plane) -> str:
    k = plane.axis_index
    if k is not None:
        return f"{'xyz'[k]} = {plane.origin[k] * np.sign(plane.normal[k]):g}"
    return f"origin {np.round(plane.origin, 3).tolist()}, normal {np.round(plane.normal, 3).tolist()}"
