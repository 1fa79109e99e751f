"""Point density and spacing: the thesis's density analysis, automated.

* :func:`peak_density` — the thesis's peak density: a 3-D grid of 100 bins per
  bounding-box dimension, points counted per bin, the peak is the largest
  count (also per m³ from the bin size).  Two extents: ``bbox`` (the raw
  bounding box, as the thesis; far outliers make its bins huge) and
  ``robust`` (:func:`robust_extent`: the 1 %–99 % core of each axis, extended
  through the data up to the first empty gap wider than 5 % of the core span;
  points outside are left out and counted).  On a cloud without outliers both are the same box.
* :func:`point_spacing` — every point's nearest-neighbour distance (exact,
  grid hash: :mod:`xsection_addon.core.neighbours`), and :func:`spacing_stats`, the
  thesis's Table 2 (mode in 1.25 cm bins, median, mean, 75th percentile,
  maximum).
* :func:`sparse_points` — the thesis's key 4: points whose spacing exceeds
  75 % of the maximum.  ``rule="thesis"`` takes the maximum over all points;
  ``rule="robust"`` over the points inside the robust extent (a far outlier's
  600 m spacing would otherwise be the maximum, and only outliers would be
  highlighted).  :func:`highlight_sparse` gives the per-point arrays for
  Blender.
* :func:`slice_spacing` — the thesis's Figure 18 analysis: for one section,
  the spacing of the slab points per pixel, compared with what the closing
  can bridge, and the places where the closed profile still stops (free ends
  of its outline).

Pure NumPy + OpenCV; never imports bpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Dict, Optional

import cv2
import numpy as np

from ..section.raster import Frame
from . import charts
from ..neighbours import nn_distance

#: bins per bounding-box dimension (the thesis)
BINS = 100
#: the thesis's histogram bin for the mode of the spacing (m)
MODE_BIN = 0.0125
#: highlight points whose spacing exceeds this share of the maximum (the thesis's key 4)
SPARSE_FRACTION = 0.75
#: clouds above this many points get their spacing statistics from a random sample
SAMPLE_ABOVE = 3_000_000
SAMPLE_SIZE = 1_000_000
#: robust extent: core quantile, and the gap (share of the core span, at least GAP_MIN m) that ends it
CORE_QUANTILE = 0.01
GAP_SHARE, GAP_MIN = 0.05, 0.5

ProgressFn = Optional[Callable[[float, str], None]]


# -- peak density ------------------------------------------------------------------
@dataclass
class PeakDensity:
    extent: str                 # "bbox" or "robust"
    bins: int
    lo: np.ndarray              # grid corner (local coordinates)
    hi: np.ndarray
    bin_size: np.ndarray        # metres per bin along x, y, z
    peak: int                   # points in the fullest bin
    peak_bin_centre: np.ndarray  # local coordinates
    occupied_bins: int
    points_counted: int
    points_outside: int         # robust extent: points left out

    @property
    def bin_volume(self) -> float:
        return float(np.prod(self.bin_size))

    @property
    def peak_per_m3(self) -> float:
        return self.peak / self.bin_volume if self.bin_volume > 0 else float("inf")

    @property
    def mean_occupied(self) -> float:
        return self.points_counted / max(self.occupied_bins, 1)

    def to_dict(self, shift=None) -> dict:
        s = np.zeros(3) if shift is None else np.asarray(shift, float)
        return {"extent": self.extent, "bins_per_axis": self.bins,
                "min": _r(self.lo + s, 4), "max": _r(self.hi + s, 4),
                "bin_size_m": _r(self.bin_size, 5), "bin_volume_m3": _sig(self.bin_volume),
                "peak_points_per_bin": int(self.peak), "peak_points_per_m3": _sig(self.peak_per_m3),
                "peak_bin_centre": _r(self.peak_bin_centre + s, 3),
                "occupied_bins": int(self.occupied_bins),
                "mean_points_per_occupied_bin": round(self.mean_occupied, 2),
                "points_counted": int(self.points_counted), "points_outside": int(self.points_outside)}


def robust_extent(xyz: np.ndarray, core: float = CORE_QUANTILE):
    """(lo, hi) per axis that leave out far outliers: the gap rule.

    Per axis, start from the ``core``–(1 − ``core``) quantile range and extend
    each side through the sorted coordinates until two consecutive values are
    more than G = max(5 % of the core span, 0.5 m) apart; points beyond that
    first gap are outliers.  A building's wing or a tower is contiguous with
    the core and stays in; a stray return hundreds of metres away does not.
    (The raster frame's rule — a 0.1 % quantile trim — is not enough for a
    whole cloud: 0.8 % of the floor scan's points lie far outside the building.)
    """
    xyz = np.asarray(xyz)
    lo, hi = np.zeros(3), np.zeros(3)
    for k in range(xyz.shape[1]):
        a = np.sort(xyz[:, k].astype(np.float64))
        a = a[np.isfinite(a)]
        n = len(a)
        if n == 0:
            lo[k] = hi[k] = np.nan
            continue
        i0, i1 = int(core * (n - 1)), int(round((1.0 - core) * (n - 1)))
        gap = max(GAP_SHARE * (a[i1] - a[i0]), GAP_MIN)
        d = np.diff(a)
        up = np.flatnonzero(d[i1:] > gap)
        dn = np.flatnonzero(d[:i0] > gap)
        hi[k] = a[i1 + up[0]] if len(up) else a[-1]
        lo[k] = a[dn[-1] + 1] if len(dn) else a[0]
    return lo, hi


def peak_density(xyz: np.ndarray, bins: int = BINS, extent: str = "robust") -> PeakDensity:
    """Peak point density on a ``bins``³ grid over the bounding box (see module doc)."""
    xyz = np.asarray(xyz)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if len(xyz) == 0:
        from ..errors import XSectionError
        raise XSectionError("no finite points to measure the density of")
    if extent == "bbox":
        lo, hi = xyz.min(axis=0).astype(np.float64), xyz.max(axis=0).astype(np.float64)
    elif extent == "robust":
        lo, hi = robust_extent(xyz)
    else:
        raise ValueError(f"extent must be 'bbox' or 'robust', got {extent!r}")
    size = np.maximum(hi - lo, 1e-9) / bins
    idx = np.floor((xyz - lo) / size).astype(np.int64)
    # the max face belongs to the last bin
    idx = np.where((xyz == hi) | (idx == bins), bins - 1, idx)
    ok = ((idx >= 0) & (idx < bins)).all(axis=1)
    flat = (idx[ok, 0] * bins + idx[ok, 1]) * bins + idx[ok, 2]
    counts = np.bincount(flat, minlength=bins ** 3)
    k = int(np.argmax(counts))
    ijk = np.array([k // (bins * bins), (k // bins) % bins, k % bins])
    return PeakDensity(extent, bins, lo, hi, size, int(counts[k]), lo + (ijk + 0.5) * size,
                       int(np.count_nonzero(counts)), int(ok.sum()), int(len(xyz) - ok.sum()))


# -- spacing -----------------------------------------------------------------------------
def spacing_stats(dist: np.ndarray, mode_bin: float = MODE_BIN) -> dict:
    """The thesis's Table 2 of nearest-neighbour distances (metres)."""
    d = np.asarray(dist, dtype=np.float64)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return {"points": 0}
    counts = np.bincount((d / mode_bin).astype(np.int64))
    m = int(np.argmax(counts))
    q = np.percentile(d, [25, 50, 75, 95, 99])
    return {"points": int(len(d)),
            "mode_m": round((m + 0.5) * mode_bin, 5), "mode_bin_m": [round(m * mode_bin, 5),
                                                                    round((m + 1) * mode_bin, 5)],
            "mode_bin_points": int(counts[m]),
            "median_m": _sig(q[1]), "mean_m": _sig(d.mean()), "p25_m": _sig(q[0]),
            "p75_m": _sig(q[2]), "p95_m": _sig(q[3]), "p99_m": _sig(q[4]), "max_m": _sig(d.max()),
            "duplicates": int(np.count_nonzero(d == 0))}


@dataclass
class PointSpacing:
    """Nearest-neighbour distance per point, in the source's point order."""

    spacing: np.ndarray          # (N,) float32, NaN where not measured (sampled out / NaN point)
    inlier: np.ndarray           # (N,) bool: inside the robust extent
    sampled: bool                # only a random sample of points was measured
    seconds: float = 0.0

    def stats(self, which: str = "all") -> dict:
        d = self.spacing if which == "all" else self.spacing[self.inlier]
        return spacing_stats(d)


def point_spacing(xyz: np.ndarray, sample: Optional[int] = None, seed: int = 0) -> PointSpacing:
    """Nearest-neighbour spacing of every point (or of a random ``sample`` of
    them, each against all points: the distribution stays unbiased)."""
    import time
    t0 = time.perf_counter()
    xyz = np.asarray(xyz)
    n = len(xyz)
    index = None
    if sample is not None and sample < n:
        index = np.sort(np.random.default_rng(seed).choice(n, int(sample), replace=False))
    d = nn_distance(xyz, index)
    spacing = np.full(n, np.nan, np.float32)
    spacing[index if index is not None else slice(None)] = d
    fin = np.isfinite(xyz).all(axis=1)
    lo, hi = robust_extent(xyz[fin]) if fin.any() else (np.zeros(3), np.zeros(3))
    inlier = fin & ((xyz >= lo) & (xyz <= hi)).all(axis=1)
    return PointSpacing(spacing, inlier, index is not None, time.perf_counter() - t0)


def sparse_threshold(ps: PointSpacing, fraction: float = SPARSE_FRACTION, rule: str = "robust") -> float:
    """``fraction`` × the maximum spacing (over all points, or the robust inliers)."""
    d = ps.spacing if rule == "thesis" else ps.spacing[ps.inlier]
    d = d[np.isfinite(d)]
    if rule not in ("thesis", "robust"):
        raise ValueError(f"rule must be 'thesis' or 'robust', got {rule!r}")
    return float(fraction * d.max()) if len(d) else float("inf")


def sparse_points(ps: PointSpacing, fraction: float = SPARSE_FRACTION, rule: str = "robust") -> np.ndarray:
    """(N,) bool: points whose spacing exceeds ``fraction`` × the maximum (key 4)."""
    thr = sparse_threshold(ps, fraction, rule)
    with np.errstate(invalid="ignore"):
        return ps.spacing > thr


def highlight_sparse(cloud, fraction: float = SPARSE_FRACTION, rule: str = "robust"):
    """For the Blender layer: ``(spacing, sparse, threshold)`` for every point of
    ``cloud`` (path, CloudSource, PointCloud or (N, 3) array), in point order.

    ``spacing`` is float32 metres (NaN for points with NaN/inf coordinates),
    ``sparse`` a bool array (the thesis's key 4), ``threshold`` the spacing
    above which a point counts as sparse.
    """
    xyz = cloud if isinstance(cloud, np.ndarray) else _local_xyz(cloud)
    ps = point_spacing(xyz)
    return ps.spacing, sparse_points(ps, fraction, rule), sparse_threshold(ps, fraction, rule)


def _local_xyz(cloud) -> np.ndarray:
    from ..section.pipeline import as_source
    return as_source(cloud).local_xyz()


# -- the slice: point spacing against the closing's reach -----------------------------------
@dataclass
class SliceSpacing:
    frame: Frame
    spacing_map: np.ndarray     # (H, W) float32, mean spacing of the pixel's points (m); NaN = none
    closed: np.ndarray          # the closed stage of the section
    final: np.ndarray           # the final section
    bridge_m: float             # gap the closing bridges, about (2·n·K + 1)·p
    reach_px: int
    ends: np.ndarray            # (M, 2) free ends of the closed outline, (col, row) pixels
    info: dict = field(default_factory=dict)

    def image(self) -> np.ndarray:
        return spacing_map_image(self)


def slice_spacing(cloud, plane, params=None, progress: ProgressFn = None, section=None,
                  spacing: Optional[np.ndarray] = None, xyz: Optional[np.ndarray] = None) -> SliceSpacing:
    """Run the section (or reuse ``section``, a SectionResult of this plane) and
    map the spacing of its slab points (see module doc).

    A slab point's spacing is its nearest-neighbour distance in the whole
    cloud (3-D; a neighbour just outside the slab counts), averaged per
    pixel.  Stacked points of a wall project onto each other, so distances
    between the *projected* points say little; the cloud's own spacing along
    the cut is what the closing has to bridge.  ``spacing`` (per point of the
    cloud, NaN = not measured) and ``xyz`` (its local coordinates) reuse an
    earlier :func:`point_spacing`.
    """
    from ..section.bridges import free_ends
    from ..section.params import SectionParams
    from ..section.pipeline import as_source, run_section
    from ..section.slab import select_slab
    src = as_source(cloud)
    params = params or SectionParams()
    res = section if section is not None else run_section(src, plane, params, progress=progress)
    frame = res.frame
    t = float(res.params["thickness"])
    slab = select_slab(src, plane, t)
    col, row, inside = frame.pixel_of(slab.u, slab.v)
    idx = slab.index[inside]
    if spacing is not None:
        d = np.asarray(spacing, dtype=np.float64)[idx]
        todo = ~np.isfinite(d)
    else:
        d = np.full(len(idx), np.nan)
        todo = np.ones(len(idx), bool)
    if todo.any():
        pts = xyz if xyz is not None else src.local_xyz()
        d[todo] = nn_distance(pts, idx[todo])
    flat = row[inside] * frame.width + col[inside]
    fin = np.isfinite(d)
    cnt = np.bincount(flat[fin], minlength=frame.width * frame.height)
    tot = np.bincount(flat[fin], weights=d[fin], minlength=frame.width * frame.height)
    with np.errstate(invalid="ignore", divide="ignore"):
        smap = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan).astype(np.float32).reshape(frame.shape)
    r = int(res.params["k"]) * int(res.params["depth"])
    p = frame.pixel
    bridge = (2 * r + 1) * p
    closed = res.stages["closed"]
    ends, _, _ = free_ends(closed, max(4, int(round(0.3 / p))))
    over = d[fin] > bridge
    gaps = []
    for x, y in ends:
        u = frame.u0 + (x + 0.5) * p
        v = frame.v0 - (y + 0.5) * p
        others = np.hypot(ends[:, 0] - x, ends[:, 1] - y)
        others = others[others > 0]
        y0, y1 = int(max(0, y - 3)), int(min(frame.height, y + 4))
        x0, x1 = int(max(0, x - 3)), int(min(frame.width, x + 4))
        local = smap[y0:y1, x0:x1]
        gaps.append({"col": int(x), "row": int(y), "u": round(u, 3), "v": round(v, 3),
                     "xyz": _r(plane.world(u, v), 3),
                     "nearest_end_m": round(float(others.min()) * p, 3) if len(others) else None,
                     "local_spacing_m": _sig(np.nanmax(local)) if np.isfinite(local).any() else None})
    info = {"plane": plane.to_dict(), "thickness_m": t, "pixel_m": p,
            "k": int(res.params["k"]), "n": int(res.params["depth"]), "reach_px": r,
            "bridge_m": round(bridge, 4), "slab_points": int(len(slab)),
            "slab_spacing": spacing_stats(d),
            "points_over_bridge": int(over.sum()),
            "share_over_bridge": round(float(over.mean()), 5) if len(over) else 0.0,
            "pixels_with_points": int(np.count_nonzero(cnt)),
            "free_ends": len(gaps), "ends": gaps,
            "geotransform": frame.geotransform, "width": frame.width, "height": frame.height}
    return SliceSpacing(frame, smap, closed, res.mask, bridge, r, ends, info)


def spacing_map_image(s: SliceSpacing) -> np.ndarray:
    """RGB picture of the slice analysis: the final section in light grey, the
    closed profile in mid grey, each pixel with points coloured by their
    spacing (green ≪ bridgeable … red ≥ the closing's bridge), and a blue ring
    around every free end of the closed outline (where the profile stops)."""
    h, w = s.frame.shape
    img = np.full((h, w, 3), 255, np.uint8)
    img[s.final > 0] = (226, 226, 226)
    img[s.closed > 0] = (190, 190, 190)
    has = np.isfinite(s.spacing_map)
    # draw every point pixel as a 3x3 dot so the map survives down-scaling
    t = np.where(has, s.spacing_map / s.bridge_m, -1.0).astype(np.float32)
    big = cv2.dilate(t, np.ones((3, 3), np.uint8)) if max(h, w) > 800 else t
    on = big >= 0
    img[on] = charts.colour_ramp(big[on])
    rad = max(6, int(round(max(h, w) / 250)))
    for x, y in s.ends:
        cv2.circle(img, (int(x), int(y)), rad, (30, 90, 220), max(2, rad // 4), cv2.LINE_AA)
    bar = charts.colour_bar(520, 1.0, f"point spacing / bridge ({s.bridge_m * 100:.0f} cm = (2nK+1) px)",
                          [0, 0.25, 0.5, 0.75, 1.0])
    if w > 1040:      # keep the legend legible on big sections
        bar = cv2.resize(bar, (w // 2, bar.shape[0] * w // 1040), interpolation=cv2.INTER_LINEAR)
    if bar.shape[1] > w:
        img = np.hstack([img, np.full((h, bar.shape[1] - w, 3), 255, np.uint8)])
    pad = np.full((bar.shape[0], img.shape[1], 3), 255, np.uint8)
    pad[:, :bar.shape[1]] = bar
    return np.vstack([img, pad])


# -- the whole analysis ------------------------------------------------------------------------
@dataclass
class DensityReport:
    info: dict
    spacing: PointSpacing
    slice: Optional[SliceSpacing] = None
    xyz: Optional[np.ndarray] = None        # the cloud's local coordinates (float32)
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def histogram_image(self) -> np.ndarray:
        st = self.info["spacing"]["inliers"]
        d = self.spacing.spacing[self.spacing.inlier]
        xmax = max(4 * MODE_BIN, math.ceil(1.25 * st["p99_m"] / MODE_BIN) * MODE_BIN)
        markers = {"mode": st["mode_m"], "median": st["median_m"], "mean": st["mean_m"],
                   "p75": st["p75_m"]}
        note = f"max {st['max_m'] * 100:.1f} cm (inliers), {self.info['spacing']['all']['max_m']:.3g} m (all)"
        return charts.histogram(d, MODE_BIN / 5, xmax, f"Nearest-neighbour spacing - {self.info['name']}",
                              "spacing (m)", markers, note)


def analyse(cloud, plane=None, params=None, sample: Optional[int] = None, seed: int = 0,
            fraction: float = SPARSE_FRACTION, progress: ProgressFn = None,
            name: Optional[str] = None) -> DensityReport:
    """Peak density (both extents), spacing statistics (all points and robust
    inliers), the key-4 highlight under both rules, and with a ``plane`` the
    slice analysis.  ``sample=None`` measures every point up to
    :data:`SAMPLE_ABOVE` points and a random :data:`SAMPLE_SIZE` above."""
    import os
    import time
    from ..section.pipeline import as_source
    say = progress or (lambda f, m: None)
    t0 = time.perf_counter()
    src = as_source(cloud)
    section = None
    if plane is not None:      # first, so that a bad plane or an empty slab fails at once
        from ..section.params import SectionParams
        from ..section.pipeline import run_section
        say(0.0, "section")
        section = run_section(src, plane, params or SectionParams())
    say(0.3, "reading")
    xyz = src.local_xyz()
    n = len(xyz)
    fin = np.isfinite(xyz).all(axis=1)
    if fin.sum() < 2:
        from ..errors import XSectionError
        raise XSectionError(f"the density analysis needs at least 2 points with finite coordinates, "
                            f"the cloud has {int(fin.sum())}")
    if sample is None and n > SAMPLE_ABOVE:
        sample = SAMPLE_SIZE
    say(0.4, "peak density")
    peaks = {e: peak_density(xyz[fin], extent=e) for e in ("bbox", "robust")}
    say(0.5, "spacing")
    ps = point_spacing(xyz, sample=sample, seed=seed)
    highlight = {}
    for rule in ("thesis", "robust"):
        thr = sparse_threshold(ps, fraction, rule)
        mx = thr / fraction
        highlight[rule] = {"max_spacing_m": _sig(mx), "threshold_m": _sig(thr),
                           "points": int(np.count_nonzero(sparse_points(ps, fraction, rule)))}
    info = {"format": "xsection-density", "format_version": 1,
            "name": name or os.path.basename(getattr(src, "path", "") or "cloud"),
            "source": {"path": getattr(src, "path", ""), "format": getattr(src, "format", ""),
                       "points": int(n), "shift": [float(v) for v in src.shift]},
            "finite_points": int(fin.sum()),
            "peak_density": {e: p.to_dict(src.shift) for e, p in peaks.items()},
            "spacing": {"sampled": bool(ps.sampled), "measured_points": int(np.isfinite(ps.spacing).sum()),
                        "sample_seed": seed if ps.sampled else None,
                        "seconds": round(ps.seconds, 3),
                        "all": ps.stats("all"), "inliers": ps.stats("inliers"),
                        "inlier_points": int(ps.inlier.sum())},
            "sparse": {"fraction_of_max": fraction, **highlight}}
    sl = None
    if plane is not None:
        say(0.9, "slice")
        sl = slice_spacing(src, plane, params, section=section, spacing=ps.spacing, xyz=xyz)
        info["slice"] = sl.info
    info["seconds"] = round(time.perf_counter() - t0, 3)
    say(1.0, "done")
    return DensityReport(info, ps, sl, xyz, np.asarray(src.shift, float))


#: files the density writer owns in its output folder (stale ones are removed)
DENSITY_FILES = ("density.json", "spacing_histogram.png", "spacing_map.png", "spacing_map.tif",
                 "sparse_points.ply", "spacing.ply")


def write_density(rep: DensityReport, out_dir: str, fraction: float = SPARSE_FRACTION, rule: str = "robust",
                  write_spacing: bool = False) -> Dict[str, str]:
    """Write an :func:`analyse` result into ``out_dir`` atomically (see
    docs/density.md for the files).  Returns name → path."""
    from ..io.outdir import ply_bytes, write_files
    files = {"spacing_histogram.png": charts.encode_png(rep.histogram_image())}
    ps = rep.spacing
    sparse = sparse_points(ps, fraction, rule)
    xyz = rep.xyz.astype(np.float64) + rep.shift
    note = ["xsection density: spacing = nearest-neighbour distance (m)"]
    files["sparse_points.ply"] = ply_bytes(xyz[sparse], {"spacing": ps.spacing[sparse]}, comments=note)
    if write_spacing:
        files["spacing.ply"] = ply_bytes(xyz, {"spacing": ps.spacing, "sparse": sparse.astype(np.float32)},
                                         comments=note)
    if rep.slice is not None:
        files["spacing_map.png"] = charts.encode_png(rep.slice.image())
        ok, buf = cv2.imencode(".tif", rep.slice.spacing_map.astype(np.float32))
        if ok:
            files["spacing_map.tif"] = buf.tobytes()
    info = dict(rep.info)
    info["sparse"] = dict(info["sparse"], written_rule=rule, written_points=int(sparse.sum()))
    info["files"] = sorted(list(files) + ["density.json"])
    files["density.json"] = info
    return write_files(out_dir, files, kind="density")


def _r(a, nd):
    return [round(float(x), nd) for x in np.asarray(a).ravel()]


def _sig(x, digits=5):
    x = float(x)
    if not np.isfinite(x) or x == 0:
        return x if np.isfinite(x) else None
    return float(f"{x:.{digits}g}")
