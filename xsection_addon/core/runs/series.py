"""Section series: many parallel sections from ONE pass over the data.

``run_series(cloud, planes, params, out_dir)`` cuts every plane of a family
of parallel planes (same normal and in-plane axes, e.g. ``y = 2.0, 2.5, …``):

1. **one chunked scan** of the source (:func:`slab.column_pass`, the scan of
   every slab query on coordinate columns: 2 threads, cache-sized chunks,
   only the coordinate along the normal for axis planes) assigns each point
   to every slab it falls in; slabs overlap when the step is smaller than the
   thickness.  Membership is the test of :class:`slab.LocalWindow`, so a series
   section holds the same points, bit for bit, as a ``section`` run on that
   plane;
2. every section then runs through the normal pipeline
   (:func:`pipeline.run_section` on a source that answers its slab query from
   step 1 — auto, context fill and every parameter behave as in ``section``);
3. each section is written with :func:`export.write_section` into
   ``OUT/<nnn>_<axis><value>/`` (the same output contract), plus an
   ``index.json`` (every plane, its files and stats) and a ``contact.png``
   contact sheet.

**Frames.**  By default the series shares **one frame** (``frame_mode=
"common"``): the robust extent of all slabs together plus the margin, so the
masks stack pixel for pixel and compare directly (a practitioner flipping
through a series wants walls to stay put).  The frame is recorded as the
explicit ``--frame`` of every section's parameters, so ``section --frame``
reproduces any one of them.  ``frame_mode="own"`` gives each section its own
extent, as separate ``section`` runs would.

**Backdrops** (optional) are computed in the same pass: with a common frame,
a sweep along the normal keeps, per pixel, the nearest point behind each plane
in turn (O(points + sections × pixels)), so a backdrop costs little more per
section than its image.

Sources read block by block (indexed or streamed files) get one slab query
for the union of all slabs instead of the column scan.
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..cloud import BlockSource, CloudSource
from ..drawings.contact import SectionThumbnail, contact_sheet
from ..errors import XSectionError
from ..io.outdir import check_target, staged_folder, write_file
from ..section.evidence import window_margins
from ..section.plane import Plane
from ..section.raster import Frame
from ..section.slab import (LocalWindow, Slab, SlabWindow, check_thickness, column_pass,
                            split_windows, window_slab)

FORMAT = "xsection-series"
FORMAT_VERSION = 1
#: the kind of result in the output folder's marker (outdir.MARKER)
KIND = "series"
MAX_SECTIONS = 5000
#: the smallest distance between two planes of a series (metres)
MIN_STEP = 1e-6
FRAME_MODES = ("common", "own")
ProgressFn = Optional[Callable[[float, str], None]]


# ---------------------------------------------------------------------------
# planes
# ---------------------------------------------------------------------------
def series_values(start: float, stop: float, step: float) -> List[float]:
    """start, start + step, … up to and including ``stop`` (within 1e-9 of a step)."""
    for name, x in (("--from", start), ("--to", stop), ("--step", step)):
        if not np.isfinite(x):
            raise XSectionError(f"{name} must be finite, got {x}")
    if step < MIN_STEP:
        raise XSectionError(f"--step must be at least {MIN_STEP:g} metres, got {step}")
    if stop < start:
        raise XSectionError(f"--to ({stop:g}) must not be below --from ({start:g})")
    span = (stop - start) / step
    if span > MAX_SECTIONS:
        raise XSectionError(f"the series would have over {MAX_SECTIONS} sections; use a larger --step")
    n = int(math.floor(span + 1e-9)) + 1
    if n > MAX_SECTIONS:
        raise XSectionError(f"the series would have {n} sections (at most {MAX_SECTIONS}); use a larger --step")
    vals = [round(start + i * step, 9) for i in range(n)]
    if any(b <= a for a, b in zip(vals, vals[1:])):
        raise XSectionError(f"--step {step:g} is too small for planes at {start:g}: two planes would coincide")
    return vals


def axis_series(axis: str, start: float, stop: float, step: float) -> List[Tuple[str, Plane]]:
    """``[(name, Plane)]`` of axis planes ``axis = start … stop``."""
    out = []
    vals = series_values(start, stop, step)
    for i, c in enumerate(vals):
        p = Plane.axis(axis, c)
        a = "xyz"[p.axis_index]
        out.append((f"{i:03d}_{a}{c:+.3f}", p))
    return out


def offset_series(base: Plane, start: float, stop: float, step: float) -> List[Tuple[str, Plane]]:
    """``[(name, Plane)]`` of ``base`` moved start … stop metres along its normal."""
    return [(f"{i:03d}_d{c:+.3f}", base.shifted(c)) for i, c in enumerate(series_values(start, stop, step))]


def check_parallel(planes: Sequence[Plane]) -> None:
    if not planes:
        raise XSectionError("a series needs at least one plane")
    p0 = planes[0]
    for p in planes[1:]:
        if not (np.allclose(p.normal, p0.normal, atol=1e-12) and np.allclose(p.u, p0.u, atol=1e-12)
                and np.allclose(p.v, p0.v, atol=1e-12)):
            raise XSectionError("the planes of a series must be parallel with the same image axes")


# ---------------------------------------------------------------------------
# the one pass
# ---------------------------------------------------------------------------
@dataclass
class Near:
    """Points near one plane: their indices and the raw values the slab test compares."""

    index: np.ndarray
    raw: np.ndarray          # axis planes: the local coordinate; else n · local (see LocalWindow)


@dataclass
class ScanResult:
    near: List[Near]         # per plane, the points within ±half
    total: int
    bad: int                 # non-finite raw values
    half: float              # half-width of each stored window (m)
    backdrop: Optional[dict] = None
    seconds: float = 0.0


class _PlaneSorter:
    """Per chunk of raw values: the points of every plane's window ±half (the test of
    :class:`LocalWindow`, plane by plane), and those just behind the planes for the
    backdrops.  Candidate planes come from the value's position first (planes sorted
    along the normal, with a 1 mm margin), then the exact test."""

    def __init__(self, windows: Sequence[LocalWindow], backdrop_depth: Optional[float]):
        self.axis = windows[0].axis
        self.lo = np.array([w.lo for w in windows])
        self.hi = np.array([w.hi for w in windows])
        self.off = np.array([w.offset for w in windows])
        self.nplanes = len(windows)
        if self.nplanes > 65535:  # pragma: no cover - MAX_SECTIONS is lower
            raise XSectionError("too many planes in one series")
        centre = (self.lo + self.hi) / 2 + self.off
        self.order = np.argsort(centre, kind="stable")
        self.c_sorted = centre[self.order]
        self.width = float(np.max(self.hi - self.lo)) / 2 if len(self.lo) else 0.0
        gaps = np.diff(self.c_sorted)
        self.uniform = self.nplanes == 1 or (gaps.min() > 0 and np.allclose(gaps, gaps.mean(), rtol=1e-9,
                                                                             atol=1e-12))
        self.c0 = float(self.c_sorted[0])
        self.inv_step = 1.0 / float(gaps.mean()) if self.nplanes > 1 else 0.0
        self.backdrop = backdrop_depth is not None
        if self.backdrop:
            # behind a plane (d in [-depth, 0)) in raw values: below its centre along +n
            n = windows[0].plane.normal
            cs = self.c_sorted
            if self.axis is None or n[self.axis] > 0:
                self.lo_b, self.hi_b = cs[0] - backdrop_depth - 1e-3, cs[-1] + 1e-3
            else:
                self.lo_b, self.hi_b = cs[0] - 1e-3, cs[-1] + backdrop_depth + 1e-3
        self.typed = {}

    def _candidates(self, val):
        """(first candidate plane rank, number of candidates) of each value."""
        if self.uniform:
            first = np.ceil((val - (self.c0 + self.width + 1e-3)) * self.inv_step)
            last = np.floor((val - (self.c0 - self.width - 1e-3)) * self.inv_step)
            with np.errstate(invalid="ignore"):
                np.clip(first, 0, self.nplanes, out=first)
                np.clip(last, -1, self.nplanes - 1, out=last)
                cnt = last - first + 1
                bad_v = ~np.isfinite(cnt)
                cnt[bad_v] = 0
                first[bad_v] = 0
            return first.astype(np.int64), cnt.astype(np.int64)
        vv = val.astype(np.float64)
        first = np.searchsorted(self.c_sorted, vv - self.width - 1e-3, "left")
        cnt = np.searchsorted(self.c_sorted, vv + self.width + 1e-3, "right") - first
        return first, cnt

    def __call__(self, val, s0):
        # the window test compares in the values' dtype (a Python float is cast to it)
        if val.dtype not in self.typed:
            self.typed[val.dtype] = tuple(x.astype(val.dtype) for x in (self.lo, self.hi, self.off))
        lo_t, hi_t, off_t = self.typed[val.dtype]
        first, cnt = self._candidates(val)
        bd = None
        if self.backdrop:
            with np.errstate(invalid="ignore"):
                bsel = np.flatnonzero((val >= self.lo_b) & (val <= self.hi_b))
            bd = bsel + s0 if len(bsel) else None
        kmax = int(cnt.max()) if len(cnt) else 0
        chunk_p, chunk_i, chunk_v = [], [], []
        for kk in range(kmax):
            pt = np.flatnonzero(cnt > kk)
            pl = self.order[first[pt] + kk]
            v_sel = val[pt]
            d = v_sel if self.axis is not None else v_sel - off_t[pl]
            ok = (d >= lo_t[pl]) & (d <= hi_t[pl])
            chunk_p.append(pl[ok].astype(np.uint16))
            chunk_i.append(pt[ok] + s0)
            chunk_v.append(v_sel[ok])
        return self._by_plane(chunk_p, chunk_i, chunk_v, kmax), bd

    def _by_plane(self, chunk_p, chunk_i, chunk_v, kmax):
        """``[(plane, indices, raw values)]`` of one chunk, file order kept per plane."""
        if not chunk_p:
            return []
        P = np.concatenate(chunk_p)
        I = np.concatenate(chunk_i)
        V = np.concatenate(chunk_v)
        if kmax > 1:                            # passes are sorted runs: timsort merges them
            srt = np.argsort(I, kind="stable")
            P, I, V = P[srt], I[srt], V[srt]
        srt = np.argsort(P, kind="stable")      # radix sort (uint16): file order kept per plane
        P, I, V = P[srt], I[srt], V[srt]
        cuts = np.searchsorted(P, np.arange(self.nplanes + 1))
        return [(int(pi), I[cuts[pi]:cuts[pi + 1]], V[cuts[pi]:cuts[pi + 1]]) for pi in np.flatnonzero(np.diff(cuts))]


def scan_series(src: CloudSource, planes: Sequence[Plane], half: float, backdrop_depth: Optional[float],
                progress: ProgressFn, workers: int = 2) -> ScanResult:
    """One threaded chunked pass over the columns (:func:`slab.column_pass`): for each
    plane the points with |d| <= half, and (optionally) every point within
    ``backdrop_depth`` behind some plane."""
    t0 = time.perf_counter()
    windows = [SlabWindow(p, -half, half).in_local(src.shift) for p in planes]
    sorter = _PlaneSorter(windows, backdrop_depth)
    results, total, bad = column_pass(src, windows[0], sorter, progress, workers, "scanning")
    per_i = [[] for _ in planes]
    per_v = [[] for _ in planes]
    vdt = np.float32
    for chunks in results:                    # ranges in file order: indices stay sorted
        for pairs, _ in chunks:
            for pi, ii, vv in pairs:
                per_i[pi].append(ii)
                per_v[pi].append(vv)
                vdt = vv.dtype
    near = [Near(np.concatenate(per_i[i]) if per_i[i] else np.zeros(0, np.int64),
                 np.concatenate(per_v[i]) if per_v[i] else np.zeros(0, vdt)) for i in range(len(planes))]
    bd = None
    if backdrop_depth is not None:
        got = [b for chunks in results for _, b in chunks if b is not None]
        bd = {"index": np.concatenate(got or [np.zeros(0, np.int64)])}
    return ScanResult(near, total, bad, half, bd, round(time.perf_counter() - t0, 4))


class SeriesSource(CloudSource):
    """A source that answers the slab queries of the series' planes from the one pass
    (``scan``, or ``slabs`` of one query of the union) and passes everything else to
    the real source."""

    def __init__(self, base: CloudSource, planes: Sequence[Plane], scan: Optional[ScanResult],
                 slabs: Optional[List[Slab]] = None):
        super().__init__(base.path)
        self.base = base
        self.planes = list(planes)
        self.scan = scan
        self.slabs = slabs
        self.format = base.format
        self._shift = base.shift

    def _columns(self):
        return self.base.columns()

    def attribute_names(self):
        return self.base.attribute_names()

    def attribute(self, name, index=None):
        return self.base.attribute(name, index)

    def local_xyz(self, index=None):
        return self.base.local_xyz(index)

    def _find(self, plane) -> Optional[int]:
        for i, p in enumerate(self.planes):
            if plane is p:
                return i
        for i, p in enumerate(self.planes):
            if np.array_equal(plane.origin, p.origin) and np.array_equal(plane.normal, p.normal):
                return i
        return None

    def select(self, window: SlabWindow, progress=None) -> Slab:
        i = self._find(window.plane)
        if i is not None and self.scan is not None and -self.scan.half <= window.dmin \
                and window.dmax <= self.scan.half:
            lw = SlabWindow(self.planes[i], window.dmin, window.dmax).in_local(self.base.shift)
            near = self.scan.near[i]
            return lw.from_index(self.base, near.index[lw.inside(near.raw)], self.scan.total, self.scan.bad)
        if i is not None and self.slabs is not None:
            got = window_slab(self.slabs[i], window)
            if got is not None:
                return got
        return self.base.select(window, progress)


# ---------------------------------------------------------------------------
# the series
# ---------------------------------------------------------------------------
@dataclass
class BackdropSpec:
    depth_limit: float = 10.0
    shade: str = "depth"
    fade: float = 0.4
    gap_fill: int = 1


@dataclass
class SeriesResult:
    out_dir: str
    index: dict
    sections: List[dict] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)
    timings: Dict[str, float] = field(default_factory=dict)


def iter_series(cloud, planes: Sequence[Tuple[str, Plane]], params=None, frame_mode: str = "common",
                backdrop: Optional[BackdropSpec] = None, progress: ProgressFn = None,
                timings: Optional[dict] = None, workers: int = 2) -> Iterator[Tuple[int, str, Plane, object, object]]:
    """Yield ``(i, name, plane, result, backdrop)`` for each plane, in order, after
    one pass over ``cloud``: ``result`` is a :class:`SectionResult`, or a
    :class:`SeriesEmpty` (with its ``reason``) when the slab held no points;
    ``backdrop`` a :class:`Backdrop` or None.  Every section is on the common
    frame unless ``frame_mode="own"``.  ``workers`` sections are processed at a
    time (threads; OpenCV and NumPy release the GIL)."""
    from ..section.params import SectionParams
    from ..section.pipeline import as_source, frame_for_slab, run_section
    params = params or SectionParams()
    params.validate()
    if frame_mode not in FRAME_MODES:
        raise XSectionError(f"unknown frame mode '{frame_mode}' (use {', '.join(FRAME_MODES)})")
    names = [n for n, _ in planes]
    pls = [p for _, p in planes]
    check_parallel(pls)
    if backdrop is not None:
        from ..drawings.backdrop import check_backdrop_args
        check_backdrop_args(backdrop.depth_limit, backdrop.shade, backdrop.fade, backdrop.gap_fill)
    timings = {} if timings is None else timings
    say = progress or (lambda f, m: None)
    t0 = time.perf_counter()
    src = as_source(cloud)
    if backdrop is not None and backdrop.shade == "rgb" and "rgb" not in src.attribute_names():
        raise XSectionError("rgb shading needs point colours, and the cloud has none; use --shade depth")
    t = params.slab_thickness
    check_thickness(t)
    half = t / 2.0
    if params.context:
        half = (params.context_offset or t) + t / 2.0
    if params.clutter:
        # each section reads the points around its slab too (the evidence of clutter)
        half = max(half, t / 2.0 + max(window_margins(pls[0].is_vertical)))
    timings["open"] = round(time.perf_counter() - t0, 4)
    scan = None
    slabs = None
    t1 = time.perf_counter()
    if isinstance(src, BlockSource):
        # read block by block (or from an index): one query for the union of the slabs
        p0 = pls[0]
        offs = np.array([float(np.dot(p.origin - p0.origin, p0.normal)) for p in pls])
        big = src.select(SlabWindow(p0, float(offs.min() - half), float(offs.max() + half)),
                         progress=lambda f, m: say(0.3 * f, m))
        slabs = split_windows(big, pls, half)
    else:
        scan = scan_series(src, pls, half, backdrop.depth_limit if backdrop else None,
                           lambda f, m: say(0.3 * f, m))
    timings["scan"] = round(time.perf_counter() - t1, 4)
    sseries = SeriesSource(src, pls, scan, slabs)

    # the common frame: all slabs together (an even subsample), the section margin rule
    frame = None
    eff_params = params
    if frame_mode == "common" and params.frame is None:
        t2 = time.perf_counter()
        us, vs = [], []
        for i, p in enumerate(pls):
            sl = sseries.select(SlabWindow(p, -t / 2, t / 2))
            step = max(1, len(sl) // max(1, 2_000_000 // len(pls)))
            us.append(sl.u[::step])
            vs.append(sl.v[::step])
        if backdrop is not None and scan is not None and len(scan.backdrop["index"]):
            # the elevation behind the cuts is part of the drawing: frame it too
            bi = scan.backdrop["index"]
            bi = bi[:: max(1, len(bi) // 1_000_000)]
            loc = src.local_xyz(bi).astype(np.float64)
            loc = loc[np.isfinite(loc).all(axis=1)] - (pls[0].origin - src.shift)
            us.append(loc @ pls[0].u)
            vs.append(loc @ pls[0].v)
        u_all, v_all = np.concatenate(us), np.concatenate(vs)
        if not len(u_all):
            raise XSectionError(f"every slab of the series is empty (no points within ±{t / 2:g} m "
                                f"of any of its {len(pls)} planes)")
        fake = Slab(pls[0], -t / 2, t / 2, u_all, v_all, np.zeros(len(u_all), np.float32),
                    np.zeros(len(u_all), np.int64))
        frame = frame_for_slab(fake, params)
        eff_params = SectionParams(**{**params.as_dict(),
                                      "frame": [frame.u0, frame.v1, frame.u1, frame.v0]})
        timings["frame"] = round(time.perf_counter() - t2, 4)
    elif params.frame is not None:
        from ..section.raster import make_frame
        frame = make_frame(None, None, params.pixel, bounds=params.frame, pixel_budget=params.pixel_budget,
                           force=params.force)

    bd_sweep = None
    if backdrop is not None and frame is not None and scan is not None:
        bd_sweep = _BackdropSweep(src, pls, scan, frame, backdrop)

    def one(i):
        t3 = time.perf_counter()
        try:
            res = run_section(sseries, pls[i], SectionParams(**eff_params.as_dict()))
        except XSectionError as exc:
            if "empty slab" not in str(exc) and "no slab points fall inside" not in str(exc):
                raise
            res = SeriesEmpty(str(exc))
        return res, time.perf_counter() - t3

    # sections run `workers` at a time (OpenCV and NumPy release the GIL); results come in order
    workers = max(1, int(workers))
    pool = ThreadPoolExecutor(workers) if workers > 1 and len(pls) > 1 else None
    try:
        ahead = {}
        nxt = 0
        for i, (name, p) in enumerate(zip(names, pls)):
            while pool is not None and nxt < len(pls) and nxt <= i + workers:
                ahead[nxt] = pool.submit(one, nxt)
                nxt += 1
            say(0.3 + 0.7 * i / len(pls), f"section {i + 1}/{len(pls)}")
            res, dt = ahead.pop(i).result() if pool is not None else one(i)
            t4 = time.perf_counter()
            bd = None
            if backdrop is not None:
                fr = frame if frame is not None else (None if isinstance(res, SeriesEmpty) else res.frame)
                if fr is not None:
                    if bd_sweep is not None:
                        bd = bd_sweep.at(i)
                    else:
                        from ..drawings.backdrop import make_backdrop
                        bd = make_backdrop(src, p, fr, backdrop.depth_limit, backdrop.shade, backdrop.fade,
                                           backdrop.gap_fill)
            timings[f"section_{i}"] = round(dt + time.perf_counter() - t4, 4)
            yield i, name, p, res, bd
    finally:
        if pool is not None:
            for f in ahead.values():
                f.cancel()
            pool.shutdown(wait=True)
    say(1.0, "done")


class SeriesEmpty:
    """Placeholder for a series plane whose slab held no points."""

    def __init__(self, reason: str):
        self.reason = reason


class _BackdropSweep:
    """Backdrops of all planes of a series on a common frame, by one sweep along
    the normal: per pixel the largest distance value below each plane in turn."""

    def __init__(self, src, planes, scan: ScanResult, frame: Frame, spec: BackdropSpec):
        self.planes, self.frame, self.spec = planes, frame, spec
        idx = scan.backdrop["index"]
        p0 = planes[0]
        loc = src.local_xyz(idx).astype(np.float64)
        fin = np.isfinite(loc).all(axis=1)
        idx, loc = idx[fin], loc[fin]
        loc -= p0.origin - src.shift
        u, v = loc @ p0.u, loc @ p0.v
        d0 = loc @ p0.normal                      # distance from the first plane
        col, row, inside = frame.pixel_of(u, v)
        self.c = np.array([float(np.dot(p.origin - p0.origin, p0.normal)) for p in planes])
        self.order = np.argsort(self.c, kind="stable")
        cs = self.c[self.order]
        keep = inside & (d0 >= cs[0] - spec.depth_limit) & (d0 < cs[-1])
        self.idx, self.pix, self.d0 = idx[keep], (row * frame.width + col)[keep], d0[keep]
        # bucket b holds cs[b-1] <= d0 < cs[b] (bucket 0: below the first plane)
        b = np.searchsorted(cs, self.d0, "right")
        srt = np.argsort(b, kind="stable")
        self.idx, self.pix, self.d0, b = self.idx[srt], self.pix[srt], self.d0[srt], b[srt]
        self.cuts = np.searchsorted(b, np.arange(len(cs) + 1))
        self.rgb = src.attribute("rgb") if spec.shade == "rgb" else None
        self.z = np.full(frame.width * frame.height, -np.inf)
        self.who = np.full(frame.width * frame.height, -1, np.int64)
        self.done = -1
        self.cache = {}

    def _advance(self, j):
        """Add the buckets up to rank j (planes sorted along the normal)."""
        while self.done < j:
            self.done += 1
            a, b = self.cuts[self.done], self.cuts[self.done + 1]
            if b > a:
                pix, d0 = self.pix[a:b], self.d0[a:b]
                np.maximum.at(self.z, pix, d0)
                w = d0 == self.z[pix]
                self.who[pix[w]] = self.idx[a:b][w]

    def at(self, i):
        from ..drawings.backdrop import Backdrop, _splat, shade_image
        rank = int(np.flatnonzero(self.order == i)[0])
        if rank < self.done:                  # planes asked out of order: start the sweep again
            self.z[:] = -np.inf
            self.who[:] = -1
            self.done = -1
        self._advance(rank)
        s = self.spec
        depth = (self.c[i] - self.z).astype(np.float32)
        ok = np.isfinite(depth) & (depth <= s.depth_limit) & (depth > 0)
        depth = np.where(ok, depth, np.nan).reshape(self.frame.shape)
        who = np.where(ok, self.who, -1).reshape(self.frame.shape)
        hits = int(np.count_nonzero(ok))
        depth, who = _splat(depth, who, int(s.gap_fill))
        rgb = None
        if self.rgb is not None:
            rgb = self.rgb
        img = shade_image(depth, who, s.depth_limit, s.shade, rgb, s.fade)
        info = {"points": None, "pixels_hit": hits, "pixels_covered": int(np.count_nonzero(np.isfinite(depth))),
                "gap_fill": int(s.gap_fill), "fade": float(s.fade) if s.shade == "rgb" else None,
                "series_sweep": True}
        return Backdrop(img, depth, self.frame, self.planes[i], float(s.depth_limit), s.shade, info)


def run_series(cloud, planes: Sequence[Tuple[str, Plane]], out_dir: str, params=None,
               frame_mode: str = "common", backdrop: Optional[BackdropSpec] = None,
               stages: bool = True, vectors: Optional[dict] = None, progress: ProgressFn = None,
               describe: Optional[dict] = None) -> SeriesResult:
    """Cut and write a whole series into ``out_dir`` (see the module docstring).

    ``vectors`` = ``{"svg": bool, "dxf": bool, "scale": N, "tolerance": m,
    "dxf_coords": ..., "clutter": bool}`` also writes ``outline.svg`` /
    ``outline.dxf`` into every section directory (with the clutter class in grey
    under the poché unless ``clutter`` is False).  Everything goes into a temporary directory
    beside ``out_dir`` first and is moved into place at the end; a failure
    leaves nothing behind.
    """
    from ..drawings.backdrop import backdrop_files
    from ..io.export import write_section
    t0 = time.perf_counter()
    timings: Dict[str, float] = {}
    # an earlier series here is replaced as a whole (its marker says it is one); names
    # read from its index.json are never followed
    out_dir = check_target(out_dir, KIND)
    entries: List[dict] = []
    warnings: List[str] = []
    thumbs = []
    frame_info = None
    with staged_folder(out_dir, KIND) as tmp:
        for i, name, plane, res, bd in iter_series(cloud, planes, params, frame_mode, backdrop,
                                                   progress, timings):
            entry = {"name": name, "dir": name, "plane": plane.to_dict(),
                     "offset": float(np.dot(plane.origin - planes[0][1].origin, planes[0][1].normal))}
            entries.append(entry)
            if isinstance(res, SeriesEmpty):
                entry.update(empty=True, reason=res.reason, files={})
                warnings.append(f"{name}: {res.reason}")
                thumbs.append((name, None))
                continue
            files = write_section(res, os.path.join(tmp, name), stages=stages,
                                  extra_files=backdrop_files(bd) if bd is not None else {})
            if vectors and (vectors.get("svg") or vectors.get("dxf")):
                files.update(_write_vectors(res, os.path.join(tmp, name), bd is not None, vectors))
            frame_info = frame_info or {"geotransform": res.frame.geotransform, **res.frame.to_dict()}
            entry.update(_section_entry(res, name, files))
            thumbs.append((name, SectionThumbnail(res.mask, bd.image if bd is not None else None)))
        if not any(not e["empty"] for e in entries):
            raise XSectionError(f"every slab of the series is empty ({len(entries)} planes)")
        t1 = time.perf_counter()
        ok, png = cv2.imencode(".png", cv2.cvtColor(contact_sheet(thumbs), cv2.COLOR_RGB2BGR))
        write_file(os.path.join(tmp, "contact.png"), png.tobytes())
        timings["contact"] = round(time.perf_counter() - t1, 4)
        timings["total"] = round(time.perf_counter() - t0, 4)
        index = _series_index(cloud, entries, warnings, timings, frame_mode, frame_info, backdrop, describe)
        write_file(os.path.join(tmp, "index.json"), index)
    return SeriesResult(out_dir, index, entries, warnings, timings)


def _section_entry(res, name: str, files: dict) -> dict:
    """index.json's record of one written section."""
    return dict(empty=False, files={k: os.path.join(name, os.path.basename(v)) for k, v in files.items()},
                points_in_slab=int(res.slab_points), frame=res.frame.to_dict(),
                stats={k: res.stats.get(k) for k in ("section_area_m2", "section_pixels",
                                                     "points_outside_frame", "nonfinite_dropped")},
                k=res.params["k"], depth=res.params["depth"], thickness=res.params["thickness"],
                warnings=list(res.warnings))


def _series_index(cloud, entries, warnings, timings, frame_mode, frame_info, backdrop, describe) -> dict:
    import datetime as _dt
    from ... import __version__
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "xsection_version": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "source": _source_info(cloud), "frame_mode": frame_mode,
            "common_frame": frame_info if frame_mode == "common" else None,
            "series": describe or {}, "count": len(entries),
            "empty": sum(1 for e in entries if e["empty"]),
            "backdrop": vars(backdrop) if backdrop is not None else None,
            "contact_sheet": "contact.png", "sections": entries, "warnings": warnings,
            "timings_s": {k: v for k, v in timings.items() if not k.startswith("section_")},
            "section_seconds": [timings.get(f"section_{i}") for i in range(len(entries))]}


def _source_info(cloud) -> dict:
    if isinstance(cloud, (str, os.PathLike)):
        return {"path": os.path.abspath(os.fspath(cloud))}
    return {"path": getattr(cloud, "path", "") or getattr(cloud, "source", "")}


def _write_vectors(res, sdir, has_bd, vec) -> dict:
    """outline.svg / outline.dxf of a written section (no DXF caption)."""
    from ..drawings.vector import vectorize
    from ..drawings.writers import write_outline
    outline = vectorize(res.mask, res.frame, res.plane, vec.get("tolerance"))
    clutter = None
    if vec.get("clutter", True) and res.clutter is not None:
        clutter = vectorize(res.clutter, res.frame, res.plane, vec.get("tolerance"))
    names = [n for n in ("outline.svg", "outline.dxf") if vec.get(n[-3:])]
    paths = write_outline(outline, {"parameters": res.params}, sdir,
                          svg=os.path.join(sdir, "outline.svg") if vec.get("svg") else None,
                          dxf=os.path.join(sdir, "outline.dxf") if vec.get("dxf") else None,
                          scale=float(vec.get("scale", 100.0)), dxf_coords=vec.get("dxf_coords", "both"),
                          use_backdrop=has_bd, caption=False, clutter=clutter)
    return dict(zip(names, paths))
