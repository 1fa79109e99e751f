"""The section pipeline: cloud + plane → filled section, every stage kept.

Stages (each a pure function of the previous image, see the modules named):

1. ``raw``       one point marks its pixel                     (raster)
2. ``dilated``   n dilations by a (2K+1)² square               (morphology)
3. ``closed``    then n erosions [+ the extra closing round]   (morphology)
4. ``fabric``    the closed pixels that are building fabric,    (evidence, classify)
                 not clutter (furniture, foliage, people)
5. ``holes``     wall cavities: enclosed or leaky holes of the  (bridges, fill, pairs)
                 fabric, and gaps between facing-away faces
6. ``filled``    fabric ∪ holes                                (fill)
7. ``denoised``  specks below the minimum area removed         (post)
8. ``ground``    vertical sections: ground gaps bridged, base,  (post, fill)
                 and the cavities the base closes filled
9. ``final``     splat and slab biases removed (an edge moves   (post)
                 one pixel at most; no structure is removed),
                 pinholes filled
10. ``clutter``  what is not fabric: clutter, and the bands of  (classify, post)
                 oblique surfaces projected from beyond the cut

:func:`section` is the one orchestration: a :class:`SectionRequest` (cloud,
plane, parameters) → slab → frame → raw raster → ``--auto`` → stages 2–10 →
:class:`SectionResult`.  Everything that makes a section calls it:
:func:`run_section` (the CLI, drawings, reports, series), the Blender layer
(whose section camera makes the raw raster: a :data:`Projector` in the
request), and batch (which combines the raw raster from tiles: a
:class:`SlabRaster` in the request).  :func:`process_raster` is stages 2–10 on
any raw raster.
"""
from __future__ import annotations

import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import cv2
import numpy as np

from ..cloud import CloudSource, MemorySource, PointCloud
from ..errors import XSectionError
from ..io.readers import open_cloud
from . import auto as auto_mod
from . import evidence as evidence_mod
from .bridges import bridges, drop_invented_holes, supported
from .bridges import draw as draw_segments
from .classify import classify
from .lines import PixelNormals
from .evidence import Evidence
from .fill import context_fill, fill_holes, find_holes, thick_cavities, veto_free
from .morphology import dilate, erode, extra_closing
from .params import SectionParams
from .plane import Plane
from .pairs import hidden_faces, pair_cavities
from .post import (PixelStats, denoise, fill_pinholes, ground_base, ground_profile, keep_evidence,
                   restore_enclosed, subpixel_trim)
from .raster import Frame, make_frame, rasterize
from .slab import Slab, SlabWindow, select_points, thin_beyond

#: stage names in order, with their fixed file numbers (stage_<n>_<name>.png)
STAGES = ("raw", "dilated", "closed", "fabric", "holes", "filled", "denoised", "ground", "final",
          "clutter")

ProgressFn = Optional[Callable[[float, str], None]]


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

    @property
    def clutter(self) -> Optional[np.ndarray]:
        """Clutter and what lies beyond the cut (0/255), when the section tells them apart."""
        return self.stages.get("clutter")


@dataclass
class Projection:
    """A raw raster of a slab on a frame and the points behind it: their plane
    coordinates (u, v, d) and pixels (col, row)."""

    raw: np.ndarray
    u: np.ndarray
    v: np.ndarray
    d: np.ndarray
    col: np.ndarray
    row: np.ndarray
    #: which raster made it (``section.json``'s ``source.raster``); "" for the core's
    label: str = ""
    #: the core's raster: the in-frame mask of ``col``/``row``, which are then the slab's pixels
    inside: Optional[np.ndarray] = None


#: ``projector(slab, frame, thickness) -> Projection``: how the raw raster is made
Projector = Callable[[Slab, Frame, float], Projection]


def splat(slab: Slab, frame: Frame, thickness: float) -> Projection:
    """The core's raw raster: one point marks its pixel (orthographic)."""
    raw, col, row, inside = rasterize(frame, slab.u, slab.v)
    return Projection(raw, slab.u, slab.v, slab.d, col, row, inside=inside)


@dataclass
class SlabRaster:
    """Stage 1 and what stages 2–10 need besides it (made by :func:`section` from
    the slab, or by batch from tiles)."""

    frame: Frame
    raw: np.ndarray
    pixel_stats: Optional[PixelStats]
    thickness: float
    k: int
    n: int
    points: int                        # slab points behind the raster
    source: dict                       # section.json's "source"
    outside: int = 0                   # of the points, outside the frame
    nonfinite: int = 0
    auto: Optional[dict] = None
    stats: dict = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    timings: Dict[str, float] = field(default_factory=dict)
    #: filled sections of the slabs in front of and behind (the context fill), or None
    neighbours: Optional[Callable[[], Sequence[np.ndarray]]] = None
    #: what the points around the slab show (fabric or clutter, free space), or None
    evidence: Optional[Evidence] = None
    #: per-pixel sums of the slab points' normals (the traces' orientation), or None
    normals: Optional[PixelNormals] = None


@dataclass
class SectionRequest:
    """What to section, and how: the one argument of :func:`section`."""

    cloud: object                      # a path, a CloudSource or a PointCloud (None with ``raster``)
    plane: Plane
    params: SectionParams = field(default_factory=SectionParams)
    #: how the raw raster is made from the slab (default :func:`splat`)
    projector: Optional[Projector] = None
    #: allow the context fill (``params.context``)
    context_fill: bool = True
    #: a raw raster made elsewhere (batch): skips the slab
    raster: Optional[SlabRaster] = None
    progress: ProgressFn = None


class _Clock:
    def __init__(self, timings):
        self.timings = timings
        self.t = time.perf_counter()

    def lap(self, name):
        now = time.perf_counter()
        self.timings[name] = round(self.timings.get(name, 0.0) + now - self.t, 6)
        self.t = now


# -- stages 2-10---------------------------------------------------------------------------------
class _Stages:
    """The stage images of one raster (by name, in order), their statistics and timings."""

    def __init__(self, raw: np.ndarray, frame: Frame, params: SectionParams, timings: dict,
                 normals: Optional[PixelNormals] = None):
        self.frame, self.p, self.params = frame, frame.pixel, params
        self.normals = normals if params.normals else None
        self.images: "OrderedDict[str, np.ndarray]" = OrderedDict(raw=raw)
        self.stats: dict = {}
        self.clock = _Clock(timings)

    def close(self, k: int, n: int) -> np.ndarray:
        """Stages 2–3: n dilations, n erosions [, the extra closing round]."""
        self.images["dilated"] = dilate(self.images["raw"], k, n)
        self.clock.lap("dilate")
        closed = erode(self.images["dilated"], k, n)
        if self.params.extra_closing:
            closed = extra_closing(closed, k)
        self.images["closed"] = closed
        self.clock.lap("erode")
        return closed

    def classify(self, closed: np.ndarray, evidence: Optional[Evidence], vertical: bool) -> np.ndarray:
        """Stage 4: the closed pixels that are fabric; the rest is clutter (kept for stage 10)."""
        ev = evidence if self.params.clutter else None
        fabric, self.clutter = classify(self.images["raw"], closed, ev, self.p, vertical, self.normals,
                                        self.params.max_wall)
        self.images["fabric"] = fabric
        self.free = ev.free if ev is not None else None
        # plans: what reaches the plane is no band beyond it (the boundary correction keeps it)
        self.at_plane = ev.at_plane if ev is not None and not vertical else None
        if ev is not None:
            self.stats["evidence"] = ev.stats()
        self.clock.lap("classify")
        return fabric

    def fill(self, fabric: np.ndarray, context) -> np.ndarray:
        """Stages 5–6: broken outlines completed, cavities found and filled."""
        with ThreadPoolExecutor(1) as pool:
            # the face-pair cavities need the fabric only: found while the outline is completed
            pairs = None
            if self.params.fill_rule == "inscribed":
                pairs = pool.submit(pair_cavities, fabric, self.p, self.params.max_wall, self.free, self.normals)
            return self._fill(fabric, context, pairs)

    def _fill(self, fabric: np.ndarray, context, pairs_job) -> np.ndarray:
        p, params, stats = self.p, self.params, self.stats
        outline = fabric
        loose = np.zeros((0, 2))
        if params.bridge_gap > 0 and params.fill_rule != "none":
            segments, loose = bridges(fabric, p, params.bridge_gap, min(params.bridge_gap, params.max_wall / 2),
                                      params.max_wall)
            stats["bridges"] = len(segments)
            stats["free_ends_left"] = int(len(loose))
            if segments:
                outline = np.maximum(fabric, draw_segments(segments, fabric.shape))
            self.clock.lap("bridges")
        holes, report = find_holes(outline, p, params.fill_rule, params.max_wall,
                                   params.max_hole_area, params.leak_gap)
        if outline is not fabric:
            guessed = [sg for sg in segments if getattr(sg, "kind", "") in ("corner", "side")]
            if guessed:
                holes, dropped = drop_invented_holes(holes, fabric, draw_segments(guessed, fabric.shape),
                                                     reach=params.max_wall / p)
                stats["holes_dropped_mostly_extensions"] = dropped
        holes, stats["holes_vetoed_free"] = veto_free(holes, self.free, p)
        if params.fill_rule == "inscribed" and self.free is not None:
            thick = thick_cavities(outline, self.free, p, params.max_wall, params.thick_wall)
            stats["thick_wall_m2"] = round(float(np.count_nonzero(thick)) * p * p, 4)
            holes = np.maximum(holes, thick)
        if params.fill_rule == "inscribed":
            pairs = pairs_job.result()
            stats["face_pair_m2"] = round(float(np.count_nonzero(pairs & (holes == 0))) * p * p, 4)
            holes = np.where(pairs, 255, holes).astype(np.uint8)
            hidden = hidden_faces(np.maximum(fabric, holes), self.clutter, self.free, p, params.max_wall,
                                  params.bridge_gap, self.normals)
            stats["hidden_face_m2"] = round(float(np.count_nonzero(hidden & (holes == 0))) * p * p, 4)
            holes = np.where(hidden, 255, holes).astype(np.uint8)
        self.images["holes"] = holes
        stats["holes"] = report.to_dict()
        self.clock.lap("holes")
        filled = fill_holes(fabric, holes)
        if outline is not fabric:
            # keep only the extensions that close a filled cavity
            used = supported(segments, holes)
            stats["bridges_used_px"] = int(np.count_nonzero(used))
            filled = np.maximum(filled, used)
        filled = self._junctions(filled)
        if context is not None and len(loose):
            self.clock.lap("fill")
            added = context_fill(filled, context(), loose)
            stats["context_filled_m2"] = round(float(np.count_nonzero(added)) * p * p, 4)
            filled = np.maximum(filled, added)
            self.clock.lap("context")
        self.images["filled"] = filled
        self.clock.lap("fill")
        return filled

    def _junctions(self, filled: np.ndarray) -> np.ndarray:
        """Holes the filled walls now enclose (the square where walls meet in a T or X,
        open until both arms were filled), free space vetoed."""
        params = self.params
        if params.fill_rule != "inscribed":
            return filled
        more, _ = find_holes(filled, self.p, "inscribed", params.max_wall, params.max_hole_area, 0.0)
        more, _ = veto_free(more, self.free, self.p)
        return np.maximum(filled, more)

    def clean(self, filled: np.ndarray, vertical: bool) -> np.ndarray:
        """Stages 7–8: specks removed; for vertical planes the ground line and base."""
        p, params, stats = self.p, self.params, self.stats
        img, specks = denoise(filled, p, params.denoise_area, params.thesis_erosion)
        self.images["denoised"] = img
        stats["specks_removed"] = specks
        self.clock.lap("denoise")
        use_ground = vertical if params.ground is None else bool(params.ground)
        if use_ground:
            rows, bridged = ground_profile(img, p, params.ground_gap)
            img = ground_base(img, rows)
            # walls and columns standing on the ground are open at their feet (no ground was
            # scanned under them) until the base closes them: fill the cavities that closes
            holes2, report2 = find_holes(img, p, params.fill_rule, params.max_wall,
                                         params.max_hole_area, params.leak_gap)
            holes2, _ = veto_free(holes2, self.free, p)
            img = fill_holes(img, holes2)
            self.images["ground"] = img
            stats["ground_columns"] = int((rows >= 0).sum())
            stats["ground_bridged_columns"] = int(bridged)
            stats["ground_holes"] = report2.to_dict()
            self.clock.lap("ground")
        return img

    def trim(self, img: np.ndarray, closed: np.ndarray, pixel_stats: Optional[PixelStats],
             thickness: Optional[float]) -> np.ndarray:
        """Stages 9–10: the splat and slab biases removed (bounded), pinholes filled; clutter."""
        p, params, stats = self.p, self.params, self.stats
        beyond = None
        if params.subpixel and pixel_stats is not None:
            final, cleared = subpixel_trim(img, self.frame, pixel_stats, thickness, band=closed)
            # the correction moves boundaries; it must not open holes inside the solid
            final, restored = restore_enclosed(final, img)
            evidence = np.where(self.images["fabric"] > 0, self.images["raw"], 0)
            final, beyond = keep_evidence(final, img, evidence, self.at_plane)
            stats["subpixel_cleared"] = int(np.count_nonzero((img > 0) & (final == 0)))
            stats["beyond_px"] = int(np.count_nonzero(beyond))
        else:
            final = img.copy()
        if params.denoise_area > 0:
            # pinholes: enclosed background specks below the speck area (left by the trim
            # or by the fill) are filled, as section specks were removed above
            final, pinholes = fill_pinholes(final, p, params.denoise_area)
            stats["pinholes_filled"] = pinholes
        self.images["final"] = final
        clutter = self.clutter > 0 if beyond is None else (self.clutter > 0) | beyond
        self.images["clutter"] = np.where(clutter & (final == 0), 255, 0).astype(np.uint8)
        self.clock.lap("subpixel")
        self._report(final)
        return final

    def _report(self, final: np.ndarray) -> None:
        """Areas of the section, of clutter and of walls seen from one side only."""
        p, stats = self.p, self.stats
        px2 = p * p
        stats["section_pixels"] = int(np.count_nonzero(final))
        stats["section_area_m2"] = round(stats["section_pixels"] * px2, 4)
        stats["clutter_area_m2"] = round(float(np.count_nonzero(self.images["clutter"])) * px2, 4)
        one = one_sided(final, self.images["holes"], self.images["raw"], p)
        evid = np.count_nonzero((self.images["raw"] > 0) & (final > 0))
        stats["one_sided_area_m2"] = round(float(np.count_nonzero(one)) * px2, 4)
        stats["one_sided_evidence_share"] = round(float(np.count_nonzero(one & (self.images["raw"] > 0)))
                                                  / max(evid, 1), 3)


def one_sided(final: np.ndarray, holes: np.ndarray, raw: np.ndarray, pixel: float) -> np.ndarray:
    """Section pixels of structures drawn as the measured line of a face seen from one side:
    thin (gone after an erosion of 2 pixels) and not next to a filled cavity."""
    k = np.ones((3, 3), np.uint8)
    thick = cv2.dilate(cv2.erode(final, k, iterations=2), k, iterations=3) > 0
    near_cavity = cv2.dilate(holes, k, iterations=2) > 0
    return (final > 0) & ~thick & ~near_cavity


def process_raster(raw: np.ndarray, frame: Frame, k: int, n: int, params: SectionParams,
                   vertical: bool, pixel_stats: Optional[PixelStats] = None,
                   timings: Optional[dict] = None, thickness: Optional[float] = None,
                   context: Optional[Callable[[], Sequence[np.ndarray]]] = None,
                   evidence: Optional[Evidence] = None, normals: Optional[PixelNormals] = None):
    """Stages 2–10 on a raw 0/255 raster.  Returns ``(stages, stats)``.

    ``pixel_stats`` (per-pixel sums of the points behind ``raw``, see
    :class:`~xsection_addon.core.section.post.PixelStats`) enables the boundary
    correction; with their signed distances and ``thickness`` it also corrects
    oblique surfaces.  Without them the final stage equals the ground stage.
    ``context`` returns the filled sections of the slabs just in front of and
    behind this one; it is called only when outlines stay broken (see
    :func:`~xsection_addon.core.section.fill.context_fill`).  ``evidence`` (what
    the points around the slab show) tells fabric from clutter; without it every
    closed pixel is fabric.  ``normals`` (per-pixel sums of the slab points' normals,
    :class:`~xsection_addon.core.section.lines.PixelNormals`) orient the traces where the
    points have them (``params.normals``); without them the raster's structure tensor does.
    """
    st = _Stages(raw, frame, params, {} if timings is None else timings, normals)
    closed = st.close(k, n)
    fabric = st.classify(closed, evidence, vertical)
    filled = st.fill(fabric, context)
    img = st.clean(filled, vertical)
    st.trim(img, closed, pixel_stats, thickness)
    return st.images, st.stats


# -- slab, frame, raw raster ------------------------------------------------------------------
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


def as_source(cloud) -> CloudSource:
    """A :class:`CloudSource` for a path, a source or a :class:`PointCloud`."""
    if isinstance(cloud, PointCloud):
        return MemorySource(cloud)
    if isinstance(cloud, CloudSource):
        return cloud
    return open_cloud(cloud)


def _slab_pixels(proj: Projection, slab: Slab, frame: Frame):
    """(col, row, inside) of the slab's points on the frame (what ``--auto`` counts)."""
    if proj.inside is not None:
        return proj.col, proj.row, proj.inside
    return frame.pixel_of(slab.u, slab.v)


def _calibrate(plane, slab, frame, proj, thickness, params, project):
    """``--auto``: K and n from the raw raster; without a given thickness, a thinner
    slab when the point spacing asks for one (then projected again)."""
    t_given = params.thickness
    col, row, inside = _slab_pixels(proj, slab, frame)
    choice = auto_mod.calibrate(proj.raw, col, row, inside, params.pixel, thickness, frame.width,
                                user_thickness=t_given)
    if t_given is None and choice.thickness_advice[1] < thickness:
        thickness = choice.thickness_advice[1]
        slab = slab.subset(np.abs(slab.d) <= thickness / 2.0)
        check_slab(slab, plane, thickness)
        proj = project(slab, frame, thickness)
        col, row, inside = _slab_pixels(proj, slab, frame)
        choice = auto_mod.calibrate(proj.raw, col, row, inside, params.pixel, thickness,
                                    frame.width, user_thickness=thickness)
    return choice, slab, proj, thickness


def _neighbours(src, plane: Plane, frame: Frame, params: SectionParams):
    """The context fill's neighbours: filled sections of the two slabs offset by
    ±context_offset (default: the thickness), on the same frame."""
    thickness, k, n = params.thickness, params.k, params.depth

    def neighbours():
        off = params.context_offset if params.context_offset else thickness
        quiet = SectionParams(**{**params.as_dict(), "subpixel": False, "context": False})
        out = []
        for sign in (-1.0, 1.0):
            lo, hi = sorted((sign * (off - thickness / 2), sign * (off + thickness / 2)))
            nb = select_points(src, plane, lo, hi)
            nraw = rasterize(frame, nb.u, nb.v)[0]
            st, _ = process_raster(nraw, frame, k, n, quiet, plane.is_vertical)
            out.append(st["ground"] if "ground" in st else st["filled"])
        return out
    return neighbours


def slab_normals(src: CloudSource, slab: Slab, frame: Frame, step: int = 2_000_000) -> Optional[PixelNormals]:
    """The per-pixel sums of the normals of the slab's points (the core, not the evidence
    window), read from ``src`` in chunks of ``step`` points (memory: the frame's pixels and a
    chunk, not the slab); None when the slab's points are unknown or none has a normal."""
    if slab.index is None or not len(slab):
        return None
    total = PixelNormals.empty(frame.shape)
    for s0 in range(0, len(slab), step):
        sl = slice(s0, s0 + step)
        total.add(PixelNormals.from_points(frame, slab.plane, slab.u[sl], slab.v[sl],
                                           src.attribute("normal", slab.index[sl])))
    return total if total.count.any() else None


def rasterize_slab(req: SectionRequest) -> SlabRaster:
    """Stage 1 from the cloud: the slab, its frame, the raw raster, ``--auto``, and the
    points reduced to per-pixel sums (then let go: memory is the slab, once)."""
    params = req.params
    timings: Dict[str, float] = {}
    clock = _Clock(timings)
    say = req.progress or (lambda f, m: None)
    say(0.0, "opening")
    src = as_source(req.cloud)
    clock.lap("open")
    thickness = params.slab_thickness
    vertical = req.plane.is_vertical
    # with clutter told apart, the points around the slab too (the window of the evidence)
    # (those beyond the slab thinned: the evidence's maps are of cells of centimetres)
    below, above = evidence_mod.window_margins(vertical) if params.clutter else (0.0, 0.0)
    thinning = evidence_mod.WindowThinning(thickness) if (below or above) else None
    query = SlabWindow(req.plane, -thickness / 2.0 - below, thickness / 2.0 + above,
                       core=(-thickness / 2.0, thickness / 2.0) if thinning else None, thin=thinning)
    window = thin_beyond(src.select(query, progress=lambda f, m: say(0.05 + 0.45 * f, m)), query)
    # which points of the file: needed only for the slab's normals (memory on huge slabs)
    with_normals = params.normals and "normal" in src.attribute_names()
    if not with_normals:
        window.index = None
    slab = window
    if below or above:
        slab = window.subset(np.abs(window.d) <= thickness / 2.0, -thickness / 2.0, thickness / 2.0)
        window.index = None
    clock.lap("slab")
    warnings: List[str] = []
    if slab.nonfinite:
        warnings.append(f"dropped {slab.nonfinite} points with NaN/inf coordinates")
    check_slab(slab, req.plane, thickness)
    say(0.5, "rasterizing")
    frame = frame_for_slab(slab, params)
    project = req.projector or splat
    proj = project(slab, frame, thickness)
    clock.lap("raster")
    k, n, auto_info = params.k, params.depth, None
    if params.auto:
        choice, slab, proj, thickness = _calibrate(req.plane, slab, frame, proj, thickness, params, project)
        k, n, auto_info = choice.k, choice.n, choice.to_dict()
        warnings.extend(choice.warnings)
        clock.lap("auto")
    normals = None
    if with_normals:
        normals = slab_normals(src, slab, frame)
        clock.lap("normals")
    evidence = None
    if params.clutter:
        say(0.55, "reading the points around the slab")
        # the spacing measured while thinning, unless --auto chose a thinner slab since
        spacing = thinning.spacing if thinning is not None and thinning.hi == thickness / 2.0 else None
        evidence = evidence_mod.gather(frame, window.u, window.v, window.d, thickness, proj.raw, vertical,
                                       spacing=spacing)
        clock.lap("evidence")
    del window
    say(0.6, "closing")
    # reduce the points to per-pixel sums, then let them go before the image stages
    pixel_stats = PixelStats.from_points(frame, proj.u, proj.v, proj.d, proj.col, proj.row)
    points, raw, label = len(proj.u), proj.raw, proj.label
    del proj
    slab = slab.without_points()
    outside = points - int(round(float(pixel_stats.count.sum(dtype=np.float64))))
    if outside >= points:
        raise XSectionError("no slab points fall inside the frame")
    if outside:
        warnings.append(f"{outside} slab points lie outside the frame (far outliers or an "
                        f"explicit --frame) and were left out")
    source = {"path": src.path, "format": src.format, "points": int(slab.total_points),
              "shift": [float(x) for x in src.shift]}
    if label:
        source["raster"] = label
    eff = SectionParams(**{**params.as_dict(), "thickness": thickness, "k": k, "depth": n})
    return SlabRaster(frame, raw, pixel_stats, thickness, k, n, points, source, outside, slab.nonfinite,
                      auto_info, {"raster": label} if label else {}, warnings, timings,
                      _neighbours(src, req.plane, frame, eff) if req.context_fill else None, evidence,
                      normals)


# -- the one orchestration ---------------------------------------------------------------------
def section(req: SectionRequest) -> SectionResult:
    """Section ``req.cloud`` by ``req.plane`` with ``req.params`` (see the module docstring)."""
    params = req.params
    params.validate()
    r = req.raster if req.raster is not None else rasterize_slab(req)
    eff = SectionParams(**{**params.as_dict(), "thickness": r.thickness, "k": r.k, "depth": r.n})
    context = r.neighbours if (eff.context and req.context_fill) else None
    stages, stats = process_raster(r.raw, r.frame, r.k, r.n, eff, req.plane.is_vertical, r.pixel_stats,
                                   timings=r.timings, thickness=r.thickness, context=context,
                                   evidence=r.evidence, normals=r.normals)
    if eff.clutter and r.evidence is None:
        r.warnings.append("clutter was not told from fabric: no points around the slab were available")
    share = stats.get("one_sided_evidence_share", 0.0)
    if share > 0.5:
        r.warnings.append(f"{share:.0%} of the section's evidence is walls seen from one side only: they are "
                          f"drawn as the measured line of their face, their thickness is unknown")
    stats["points_outside_frame"] = r.outside
    stats["nonfinite_dropped"] = r.nonfinite
    stats.update(r.stats)
    result = SectionResult(plane=req.plane, frame=r.frame, params=eff.as_dict(), stages=stages,
                           slab_points=r.points, stats=stats, timings=r.timings, warnings=r.warnings,
                           auto=r.auto, source=r.source)
    if req.progress is not None:
        req.progress(1.0, "done")
    return result


def run_section(cloud, plane: Plane, params: Optional[SectionParams] = None,
                progress: ProgressFn = None) -> SectionResult:
    """Section ``cloud`` (path, :class:`CloudSource` or :class:`PointCloud`) by ``plane``."""
    return section(SectionRequest(cloud, plane, params or SectionParams(), progress=progress))


def _describe_plane(plane: Plane) -> str:
    k = plane.axis_index
    if k is not None:
        return f"{'xyz'[k]} = {plane.origin[k] * np.sign(plane.normal[k]):g}"
    return f"origin {np.round(plane.origin, 3).tolist()}, normal {np.round(plane.normal, 3).tolist()}"
