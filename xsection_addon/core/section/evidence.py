"""Evidence around the slab: what the cloud shows beyond the cut and within it, per pixel.

The raw raster alone cannot tell a wall from a sofa, a hedge or a parked car: all
are lines and blobs of points.  The cloud can.  A section's points are taken from
a *window* wider than the slab — ``CONTEXT_BELOW`` metres below and
``CONTEXT_ABOVE`` above it for plans and oblique planes (any plane that is not vertical),
``SHAPE_MARGIN`` for vertical ones — and
reduced to a few images on the section's frame (:class:`Evidence`):

``through`` (plans)
    the structure runs up through the slab to the ceiling.  A *ceiling* is a
    surface parallel to the plane spanning most of a ``CEILING_WINDOW`` window
    above the slab (not the top of one wall: that covers only the wall's
    footprint).  Under a ceiling, a pixel's structure must reach it, within
    ``CEILING_SLACK``: walls do, furniture, doors and people do not — where the
    ceiling is seen over the structure itself (a wall carrying it hides it).  A ceiling
    covers open space (a floor is seen through the slab under much of it), so the
    tops of a ruin's walls are no ceiling, and open air lies under it, so a tree's
    canopy (its points fill the bins under its underside too) is none.  Where no
    ceiling is seen (outdoors, halls higher than the window) everything passes:
    ruined walls end at any height.  Occupancy is tested in a narrow cone
    (``CONE_SLOPE``, at most ``CONE_REACH``) so that battered or curved walls count.
``continuity`` (plans)
    the share of the slab's layers occupied around the pixel: a face crossing
    the slab fills all its layers, foliage and the tops of things below the cut
    fill a few.  Cells and layers follow the point spacing.
``scatter``
    the smallest over the largest eigenvalue of the covariance of the points
    around (a 3 x 3 x 3 block of voxels): surfaces are flat (near 0), foliage
    is scattered (0.1 and more).
``at_plane``
    the structure reaches the plane itself: a point lies within
    ``max(spacing, PLANE_TOLERANCE * t)`` of it, in a cell of 1.5 spacings or its
    neighbours.  A thick slab collects the points that make a face's trace
    continuous, but what lies in the slab without reaching the plane — a window
    sill below the cut, a wall whose top is below it, the far part of the band of
    an oblique surface, a wall parallel to a vertical cut inside the slab — is
    *beyond* the cut, not in it.
``free`` (plans)
    looking down out of the slab, the first surface seen is a floor: level with
    its neighbours and at least ``FREE_GAP`` below the slab.  The slab there is
    open space — a room, a street — never a wall's cavity, so no fill may cover it.

All passes are O(points) (bins are counting-sorted, not compared) plus
whole-image passes on grids no finer than the section's pixel.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .raster import Frame, pixel_sums

#: the window around a plan's slab (metres): below for the floor, above for the ceiling
CONTEXT_BELOW, CONTEXT_ABOVE = 3.0, 3.0
#: the window around a vertical slab, for the 3D shape of its points
SHAPE_MARGIN = 0.3
#: height bins above a plan's slab (metres), and the cell of the column test (metres)
BIN, CELL = 0.1, 0.04
#: a ceiling: cells of CEILING_CELL m; covered over CEILING_SHARE of a CEILING_WINDOW window,
#: CEILING_RATIO times the median bin's cover; a structure reaches it within CEILING_SLACK bins
CEILING_CELL, CEILING_WINDOW, CEILING_SHARE, CEILING_RATIO, CEILING_SLACK = 0.25, 2.0, 0.6, 1.5, 2
#: ... and has open air under it: CEILING_AIR_RATIO times the cover of each bin CEILING_AIR below it
CEILING_AIR, CEILING_AIR_RATIO = (2, 4), 2.0
#: ... and shows a floor through the slab over at least CEILING_OPEN of its window, at least
#: CEILING_HEIGHT m below it; it extends CEILING_SPREAD m into the cells around where it was found
CEILING_OPEN, CEILING_SPREAD, CEILING_HEIGHT = 0.3, 1.5, 1.9
#: empty bins tolerated in a structure's run up to the ceiling
RUN_GAP = 2
#: a low object's roof lies within LOW_TOP metres (LOW_BINS bins) above the slab
LOW_TOP = 0.8
LOW_BINS = int(round(LOW_TOP / BIN))
#: :attr:`Evidence.run_top` of a structure under a ceiling
UNDER_CEILING = 127
#: the cone of the column test: a bin at height h may be offset by h * CONE_SLOPE, at most CONE_REACH
CONE_SLOPE, CONE_REACH = 0.1, 0.12
#: free space: cells (m), bins below the slab (m), least gap (m), steepest level floor (rise/run)
FREE_CELL, FREE_BIN, FREE_GAP, FREE_SLOPE = 0.10, 0.05, 0.15, 0.5
#: 3D shape: the smallest voxel (m), voxels per spacing, fewest points of a block, points sampled
SHAPE_VOXEL, SHAPE_SPACINGS, SHAPE_MIN_POINTS, SHAPE_SAMPLE = 0.06, 2.5, 8, 1_000_000
#: the window's points beyond the slab are thinned to one per WINDOW_SPACING (m) on a surface,
#: and to at most WINDOW_POINTS; the point spacing of a big slab is measured in SPACING_TILES
#: tiles: of 0.5 m, 0.1 m in from their sides, else (sparser clouds) 2 m, 0.4 m in
WINDOW_SPACING, WINDOW_POINTS, SPACING_TILES = 0.01, 4_000_000, 24
SPACING_TILING = ((0.5, 0.1), (2.0, 0.4))
#: the window (m) over which a pixel's scatter is averaged
SHAPE_SMOOTH = 0.2
#: a structure reaches the plane when a point lies within max(spacing, PLANE_TOLERANCE * t) of it;
#: the slab's points lie level (parallel to the plane) where their mean distance changes by less
#: than LEVEL_SLOPE per metre
PLANE_TOLERANCE, LEVEL_SLOPE = 0.1, 0.3


@dataclass
class Evidence:
    """Per-pixel evidence on a section's frame (``None`` where not measured)."""

    spacing: float                        # median nearest-neighbour spacing of the slab (m)
    through: Optional[np.ndarray] = None  # bool
    continuity: Optional[np.ndarray] = None  # float32, 0..1
    scatter: Optional[np.ndarray] = None  # float32; -1 where too few points
    free: Optional[np.ndarray] = None     # bool
    at_plane: Optional[np.ndarray] = None  # bool
    level: Optional[np.ndarray] = None     # bool: the slab's points parallel to the plane
    ceiling_share: float = 0.0            # share of the slab's cells under a detected ceiling
    #: plans: bins of BIN the structure runs up above the slab (-1: no slab points,
    #: UNDER_CEILING: under a ceiling), and where a surface lies within LOW_TOP above the slab
    run_top: Optional[np.ndarray] = None  # int8
    roof: Optional[np.ndarray] = None     # bool

    def stats(self) -> dict:
        return {"spacing_m": round(float(self.spacing), 4) if np.isfinite(self.spacing) else None,
                "under_ceiling_share": round(float(self.ceiling_share), 3)}


def window_margins(vertical: bool):
    """(below, above) metres of the context window around a slab."""
    return (SHAPE_MARGIN, SHAPE_MARGIN) if vertical else (CONTEXT_BELOW, CONTEXT_ABOVE)


# -- helpers --------------------------------------------------------------------------------------
def _grid(frame: Frame, u, v, cell: float):
    """(factor, shape, flat cell index, inside mask) of points on a grid of ``cell`` metres
    aligned with the frame (a whole number of pixels per cell)."""
    f = max(1, int(round(cell / frame.pixel)))
    h, w = -(-frame.height // f), -(-frame.width // f)
    col = np.floor((u - frame.u0) / (frame.pixel * f)).astype(np.int64)
    row = np.floor((frame.v0 - v) / (frame.pixel * f)).astype(np.int64)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    return f, (h, w), row * w + col, ok


def _expand(img: np.ndarray, f: int, shape) -> np.ndarray:
    """A coarse grid image at frame resolution (each cell repeated f x f)."""
    if f == 1:
        return img[:shape[0], :shape[1]]
    return np.repeat(np.repeat(img, f, axis=0), f, axis=1)[:shape[0], :shape[1]]


def _bin_bits(flat: np.ndarray, k: np.ndarray, nbins: int, ncells: int, dtype=np.uint32) -> np.ndarray:
    """Per cell, bit i set when a point of bin i falls in it (bins counting-sorted: O(n))."""
    bits = np.zeros(ncells, dtype)
    if not len(k):
        return bits
    order = np.argsort(k.astype(np.uint8 if nbins <= 255 else np.uint16), kind="stable")
    ks, fs = k[order], flat[order]
    bounds = np.searchsorted(ks, np.arange(nbins + 1))
    for i in range(nbins):
        sel = fs[bounds[i]:bounds[i + 1]]
        if len(sel):
            bits[sel] |= dtype(1 << i)
    return bits


def _first_bin(flat: np.ndarray, k: np.ndarray, nbins: int, ncells: int) -> np.ndarray:
    """Per cell, the smallest bin of its points (-1: none); bins counting-sorted, written
    from the last to the first so that the first wins."""
    out = np.full(ncells, -1, np.int16)
    if not len(k):
        return out
    order = np.argsort(k.astype(np.uint8 if nbins <= 255 else np.uint16), kind="stable")
    ks, fs = k[order], flat[order]
    bounds = np.searchsorted(ks, np.arange(nbins + 1))
    for i in range(nbins - 1, -1, -1):
        out[fs[bounds[i]:bounds[i + 1]]] = i
    return out


def popcount(x: np.ndarray) -> np.ndarray:
    x = x.astype(np.uint32)
    x = x - ((x >> 1) & 0x55555555)
    x = (x & 0x33333333) + ((x >> 2) & 0x33333333)
    x = (x + (x >> 4)) & 0x0F0F0F0F
    return ((x * 0x01010101) & 0xFFFFFFFF) >> 24


def _or_neighbourhood(bits: np.ndarray, r: int) -> np.ndarray:
    """Bitwise OR over each cell's (2r+1)^2 neighbourhood."""
    out = bits.copy()
    if r <= 0:
        return out
    h, w = bits.shape
    pad = np.pad(bits, r)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy or dx:
                out |= pad[r + dy:r + dy + h, r + dx:r + dx + w]
    return out


def _or_at(bits: np.ndarray, r: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """:func:`_or_neighbourhood` at the cells (rows, cols) only: the cells holding slab points
    are a small share of a site's grid."""
    pad = np.pad(bits, r)
    out = pad[rows + r, cols + r].copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy or dx:
                out |= pad[rows + r + dy, cols + r + dx]
    return out


# -- the ceiling and the run up to it (plans) ---------------------------------------------------------
def ceiling_level(frame: Frame, u, v, d, hi: float, nbins: int, free: np.ndarray, depth: np.ndarray,
                  thickness: float) -> tuple:
    """First bin (1-based, counted up from the slab) holding a ceiling, per cell of
    CEILING_CELL metres; 0 = none.  A ceiling is a surface above open space: over the cells
    of a CEILING_WINDOW window where a floor is seen through the slab (``free``, at least
    CEILING_OPEN of the window), at least CEILING_SHARE hold points in that bin, and
    CEILING_RATIO times the median bin's share, and CEILING_AIR_RATIO times the share of each
    bin CEILING_AIR below it (open air under it: not a tree's canopy); and at least CEILING_HEIGHT above that
    floor (``depth`` below the slab, per cell of FREE_CELL; the slab is ``thickness``
    thick).  The top of a wall lies over the wall, where no floor is seen, so it is no
    ceiling; the roof of a parked car is too low.  Returns ``(levels, factor)``."""
    f, shape, flat, ok = _grid(frame, u, v, CEILING_CELL)
    k = np.floor((d - hi) / BIN).astype(np.int64)
    m = ok & (d > hi) & (k < nbins)
    bits = _bin_bits(flat[m], k[m], nbins, shape[0] * shape[1]).reshape(shape)
    size = max(1, int(round(CEILING_WINDOW / CEILING_CELL))) | 1
    fine = np.zeros((shape[0] * f, shape[1] * f), np.float32)
    fine[:free.shape[0], :free.shape[1]] = free
    open_ = cv2.resize(fine, (shape[1], shape[0]), interpolation=cv2.INTER_AREA) >= 0.5
    box = lambda a: cv2.boxFilter(a.astype(np.float32), -1, (size, size), normalize=False,
                                  borderType=cv2.BORDER_CONSTANT)
    n_open = box(open_)
    cover = np.empty((nbins,) + shape, np.float32)
    for i in range(nbins):
        cover[i] = box(((bits >> np.uint32(i)) & np.uint32(1)).astype(bool) & open_) / np.maximum(n_open, 1)
    med = np.median(cover, axis=0)
    level = np.zeros(shape, np.int16)
    enough = n_open >= CEILING_OPEN * size * size
    # the floor under each window: the mean depth of its open cells below the slab
    dz = cv2.resize(depth, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    seen = cv2.resize((depth > 0).astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    floor = box(dz) / np.maximum(box(seen), 1e-6)
    for i in range(nbins):
        high = thickness + i * BIN + floor >= CEILING_HEIGHT
        new = (level == 0) & enough & high & (cover[i] >= CEILING_SHARE) & (cover[i] >= CEILING_RATIO * med)
        if i >= CEILING_AIR[1]:
            # open air under it: a tree's canopy fills the bins below its underside too
            air = np.maximum.reduce([cover[i - k] for k in range(CEILING_AIR[0], CEILING_AIR[1] + 1)])
            new &= cover[i] >= CEILING_AIR_RATIO * air
        level[new] = i + 1
    # a ceiling is one surface: cells in its shadows (hidden from every station by a partition,
    # a beam) within CEILING_SPREAD of where it was found lie under it too
    r = max(1, int(round(CEILING_SPREAD / CEILING_CELL)))
    spread = cv2.dilate(level, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    level = np.where(level > 0, level, spread).astype(np.int16)
    return level, f


def through_map(frame: Frame, u, v, d, hi: float, raw: np.ndarray, free: np.ndarray,
                depth: np.ndarray, thickness: float) -> tuple:
    """Plans: True at raw pixels whose structure reaches the ceiling above (or where no
    ceiling is seen); ``depth``: the floor's depth below the slab (:func:`free_map`).
    Returns ``(through, share of raw cells under a ceiling, run heights, roof)``."""
    nbins = int(round(CONTEXT_ABOVE / BIN))
    ceil, fc = ceiling_level(frame, u, v, d, hi, nbins, free, depth, thickness)
    f, shape, flat, ok = _grid(frame, u, v, CELL)
    k = np.floor((d - hi) / BIN).astype(np.int64)
    m = ok & (d > hi) & (k < nbins)
    bits = _bin_bits(flat[m], k[m], nbins, shape[0] * shape[1]).reshape(shape)
    # the cells holding slab points, and their ceiling level
    rr, cc = np.nonzero(raw)
    cells = np.unique((rr // f) * shape[1] + cc // f)
    cy, cx = cells // shape[1], cells % shape[1]
    lev = ceil[np.minimum(cy * f // fc, ceil.shape[0] - 1), np.minimum(cx * f // fc, ceil.shape[1] - 1)]
    # the run of occupied bins from the slab upwards, each bin looked for in a cone
    reach = [int(round(1 + min(i * BIN * CONE_SLOPE, CONE_REACH) / (frame.pixel * f))) for i in range(1, nbins + 1)]
    ors = {r: _or_at(bits, r, cy, cx) for r in sorted(set(reach) | {1})}
    last = np.zeros(len(cells), np.int16)
    alive = np.ones(len(cells), bool)
    for i in range(1, nbins + 1):
        on = ((ors[reach[i - 1]] >> np.uint32(i - 1)) & np.uint32(1)).astype(bool)
        alive &= (i - last) <= RUN_GAP + 1
        last[alive & on] = i
    need = np.maximum(np.minimum(lev.astype(np.int16) - CEILING_SLACK, nbins - 1), 1)
    # clutter only where the ceiling is seen over the structure itself: a wall carrying it
    # hides it, a cupboard under it does not
    near = ors[1]
    li = np.clip(lev.astype(np.int64) - 1, 0, nbins - 1)
    band = np.zeros(len(cells), bool)
    for off in (-1, 0, 1):
        b = np.clip(li + off, 0, nbins - 1)
        band |= ((near >> b.astype(np.uint32)) & np.uint32(1)).astype(bool)
    ok_cell = np.where((lev > 0) & band, last >= need, True)
    grid = np.zeros(shape, bool)
    grid[cy, cx] = ok_cell
    under = float(np.mean(lev > 0)) if len(lev) else 0.0
    # how high each structure runs above the slab (bins; -1: no slab points, UNDER_CEILING:
    # under a ceiling), and where a surface lies within LOW_TOP above the slab (a low object's roof)
    top = np.full(shape, -1, np.int8)
    top[cy, cx] = np.where(lev > 0, UNDER_CEILING, np.minimum(last, UNDER_CEILING - 1)).astype(np.int8)
    roof = (bits & np.uint32((1 << LOW_BINS) - 1)) != 0
    return (_expand(grid, f, frame.shape) & raw, under, _expand(top, f, frame.shape),
            _expand(roof, f, frame.shape))


# -- continuity within the slab (plans) --------------------------------------------------------------
def continuity_map(frame: Frame, u, v, d, lo: float, hi: float, spacing: float) -> np.ndarray:
    """Share of the slab's layers occupied around each pixel (cells of 1.5 spacings,
    layers of one spacing, 3 to 12 of them)."""
    t = hi - lo
    nb = int(np.clip(round(t / max(spacing, t / 12.0)), 3, 12))
    m = (d >= lo) & (d <= hi)
    f, shape, flat, ok = _grid(frame, u[m], v[m], max(frame.pixel, 1.5 * spacing))
    k = np.clip(np.floor((d[m][ok] - lo) / t * nb).astype(np.int64), 0, nb - 1)
    bits = _bin_bits(flat[ok], k, nb, shape[0] * shape[1], np.uint16).reshape(shape)
    share = popcount(_or_neighbourhood(bits, 1)).astype(np.float32) / nb
    return _expand(share, f, frame.shape)


# -- does the structure reach the plane? ---------------------------------------------------------------
def plane_contact_map(frame: Frame, u, v, d, thickness: float, spacing: float) -> tuple:
    """``(at_plane, level)``: True where a slab point lies within max(spacing,
    PLANE_TOLERANCE * t) of the plane, in a cell of 1.5 spacings (at least a pixel) or one of
    its neighbours; and True where the slab's points lie at one distance from the plane
    (a surface parallel to it: the mean distance changes by less than LEVEL_SLOPE per metre
    between neighbouring cells)."""
    tol = max(spacing, PLANE_TOLERANCE * thickness)
    f, shape, flat, ok = _grid(frame, u, v, max(frame.pixel, 1.5 * spacing))
    n = shape[0] * shape[1]
    near = np.zeros(n, np.uint8)
    near[flat[ok & (np.abs(d) <= tol)]] = 1
    near = cv2.dilate(near.reshape(shape), np.ones((3, 3), np.uint8)) > 0
    cnt, tot = (a.ravel() for a in pixel_sums(flat[ok], shape, d[ok].astype(np.float64)))
    step = LEVEL_SLOPE * frame.pixel * f
    # over the cells that hold points only (a fine grid of a big frame is mostly empty)
    idx = np.flatnonzero(cnt)
    mean = tot[idx] / cnt[idx]
    rows, cols = np.divmod(idx, shape[1])
    flat_ok = np.ones(len(idx), bool)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        rr, cc = rows + dy, cols + dx
        inb = (rr >= 0) & (rr < shape[0]) & (cc >= 0) & (cc < shape[1])
        j = np.where(inb, rr * shape[1] + cc, 0)
        hn = inb & (cnt[j] > 0)
        flat_ok &= ~hn | (np.abs(tot[j] / np.maximum(cnt[j], 1) - mean) <= step)
    level = np.zeros(n, bool)
    level[idx[flat_ok]] = True
    return _expand(near, f, frame.shape), _expand(level.reshape(shape), f, frame.shape)


# -- 3D shape of the points ------------------------------------------------------------------------
def voxel_scatter(x, y, z, vox: float, min_points: int = SHAPE_MIN_POINTS):
    """Per point, l3 / l1 of the covariance of the points in its 3 x 3 x 3 block of voxels
    (NaN where fewer than ``min_points``).  Voxel moments are summed once (in each
    voxel's own coordinates, so the sums stay exact) and shifted to the neighbour's."""
    x, y, z = (np.asarray(a, np.float64) for a in (x, y, z))
    ijk = [np.floor(a / vox).astype(np.int64) for a in (x, y, z)]
    for a in ijk:
        a -= a.min() - 1
    ny_, nz_ = ijk[1].max() + 2, ijk[2].max() + 2
    key = (ijk[0] * ny_ + ijk[1]) * nz_ + ijk[2]
    uk, inv = np.unique(key, return_inverse=True)
    nv = len(uk)
    loc = [a - i * vox for a, i in zip((x, y, z), ijk)]
    cnt = np.bincount(inv, minlength=nv).astype(np.float64)
    s1 = [np.bincount(inv, a, minlength=nv) for a in loc]
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    s2 = [np.bincount(inv, loc[a] * loc[b], minlength=nv) for a, b in pairs]
    vx, vy, vz = uk // (ny_ * nz_), (uk // nz_) % ny_, uk % nz_
    n = np.zeros(nv)
    t1 = [np.zeros(nv) for _ in range(3)]
    t2 = [np.zeros(nv) for _ in range(6)]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                nk = ((vx + dx) * ny_ + (vy + dy)) * nz_ + (vz + dz)
                pos = np.minimum(np.searchsorted(uk, nk), nv - 1)
                hit = uk[pos] == nk
                j = pos[hit]
                off = (dx * vox, dy * vox, dz * vox)
                c = cnt[j]
                n[hit] += c
                for a in range(3):
                    t1[a][hit] += s1[a][j] + off[a] * c
                for q, (a, b) in enumerate(pairs):
                    t2[q][hit] += s2[q][j] + off[a] * s1[b][j] + off[b] * s1[a][j] + off[a] * off[b] * c
    nn = np.maximum(n, 1.0)
    mean = [t / nn for t in t1]
    cov = np.empty((nv, 3, 3))
    for q, (a, b) in enumerate(pairs):
        cov[:, a, b] = cov[:, b, a] = t2[q] / nn - mean[a] * mean[b]
    lam = np.linalg.eigvalsh(cov)
    scatter = np.where(n >= min_points, lam[:, 0] / np.maximum(lam[:, 2], 1e-12), np.nan)
    return scatter[inv]


def scatter_map(frame: Frame, u, v, d, lo: float, hi: float, spacing: float) -> np.ndarray:
    """Mean 3D scatter of the slab points around each pixel (-1: none measured)."""
    m = np.flatnonzero((d >= lo - SHAPE_MARGIN) & (d <= hi + SHAPE_MARGIN))
    if len(m) > SHAPE_SAMPLE:        # a statistic: an even subsample serves as well
        m = m[np.linspace(0, len(m) - 1, SHAPE_SAMPLE).astype(np.int64)]
    vox = max(SHAPE_VOXEL, SHAPE_SPACINGS * spacing)
    sc = voxel_scatter(u[m], v[m], d[m], vox)
    ins = (d[m] >= lo) & (d[m] <= hi) & np.isfinite(sc)
    col, row, inside = frame.pixel_of(u[m][ins], v[m][ins])
    flat = row[inside].astype(np.int64) * frame.width + col[inside]
    cnt, tot = pixel_sums(flat, frame.shape, sc[ins][inside])
    k = max(3, int(round(SHAPE_SMOOTH / frame.pixel))) | 1
    cb = cv2.boxFilter(cnt, -1, (k, k), normalize=False)
    tb = cv2.boxFilter(tot, -1, (k, k), normalize=False)
    return np.divide(tb, cb, out=np.full(cb.shape, -1.0, np.float32), where=cb > 0)


# -- free space below a plan's slab -----------------------------------------------------------------
def free_map(frame: Frame, u, v, d, lo: float) -> tuple:
    """Plans: True where, looking down out of the slab, the first surface is a level floor at
    least FREE_GAP below it (cells of FREE_CELL metres, expanded to the frame); and that
    floor's depth below the slab (m, per cell of FREE_CELL; 0 where not free)."""
    nbins = int(round(CONTEXT_BELOW / FREE_BIN))
    f, shape, flat, ok = _grid(frame, u, v, FREE_CELL)
    k = np.floor((lo - d) / FREE_BIN).astype(np.int64)
    m = ok & (d < lo) & (k < nbins)
    near = _first_bin(flat[m], k[m], nbins, shape[0] * shape[1]).reshape(shape)
    has = near >= 0
    z = near.astype(np.float32) * FREE_BIN
    step = FREE_SLOPE * FREE_CELL + FREE_BIN
    level = np.zeros(shape, np.int8)
    count = np.zeros(shape, np.int8)
    zp = np.pad(z, 1)
    hp = np.pad(has, 1)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        zn = zp[1 + dy:1 + dy + shape[0], 1 + dx:1 + dx + shape[1]]
        hn = hp[1 + dy:1 + dy + shape[0], 1 + dx:1 + dx + shape[1]]
        both = has & hn
        count += both
        level += both & (np.abs(zn - z) <= step)
    free = has & (z >= FREE_GAP) & (count > 0) & (2 * level >= count)
    return _expand(free, f, frame.shape), np.where(free, z, np.float32(0)).astype(np.float32)


# -- all of it -----------------------------------------------------------------------------------------
def point_spacing(u, v, d, sample: int = 4000, local: int = 400_000) -> float:
    """Median nearest-neighbour distance of (a sample of) the points.  Of a big slab, measured
    in SPACING_TILES tiles (:func:`_tile_spacing`): the same median, at the cost of those
    tiles' points."""
    from ..neighbours import nn_distance
    n = len(u)
    if n < 2:
        return float("nan")
    if n > local:
        for tile, edge in SPACING_TILING:
            got = _tile_spacing(u, v, d, sample, tile, edge)
            if got is not None:
                return got
    idx = np.unique(np.linspace(0, n - 1, min(n, sample)).astype(np.int64))
    xyz = np.stack([u, v, d.astype(np.float64)], axis=1)
    return float(np.median(nn_distance(xyz, idx)))


def _tile_spacing(u, v, d, sample: int, tile: float, edge: float) -> Optional[float]:
    """The median nearest-neighbour distance of the points at least ``edge`` inside the sides of
    SPACING_TILES tiles (``tile`` metres, spread over the slab), among those tiles' points; None
    when that median is not below ``edge``.  Below it, it is the slab's exact median for those
    queries: a point of another tile is at least ``edge`` away, so every distance under ``edge``
    is exact and none over it can fall under the median."""
    from ..neighbours import nn_distance
    n = len(u)
    gu, gv = u / tile, v / tile
    tu, tv = np.floor(gu).astype(np.int64), np.floor(gv).astype(np.int64)
    key = tu * 1_000_003 + tv
    picked = np.unique(key[np.linspace(0, n - 1, SPACING_TILES).astype(np.int64)])
    near = np.flatnonzero(np.isin(key, picked))
    fu, fv, e = gu[near] - tu[near], gv[near] - tv[near], edge / tile
    inner = np.flatnonzero((fu >= e) & (fu <= 1 - e) & (fv >= e) & (fv <= 1 - e))
    if len(inner) < 2:
        return None
    queries = inner[np.unique(np.linspace(0, len(inner) - 1, min(len(inner), sample)).astype(np.int64))]
    xyz = np.stack([u[near], v[near], d[near].astype(np.float64)], axis=1)
    med = float(np.median(nn_distance(xyz, queries)))
    return med if med < edge else None


def window_step(spacing: float, beyond: int) -> int:
    """Of the window's points beyond the slab, every how many to keep: about one per
    WINDOW_SPACING (at least the slab's ``spacing``) on a surface, and at most WINDOW_POINTS
    of them — the maps above and below are occupancies of cells of 4 cm and more, which a
    denser sample does not change, and they cost their points."""
    step = beyond / WINDOW_POINTS
    if np.isfinite(spacing):
        step = max(step, (WINDOW_SPACING / max(spacing, 1e-6)) ** 2)
    return max(1, int(np.ceil(step)))


class WindowThinning:
    """The ``thin`` rule of the evidence's window (a thinned :class:`~.slab.SlabWindow` whose core
    is the slab): measures the slab's point spacing on the way, for :func:`gather`."""

    def __init__(self, thickness: float):
        self.lo, self.hi = -thickness / 2.0, thickness / 2.0
        self.spacing = float("nan")

    def __call__(self, u, v, d, beyond: int) -> int:
        slab = (d >= self.lo) & (d <= self.hi)
        self.spacing = point_spacing(u[slab], v[slab], d[slab])
        return window_step(self.spacing, beyond)


def gather(frame: Frame, u, v, d, thickness: float, raw: np.ndarray, vertical: bool,
           spacing: Optional[float] = None) -> Evidence:
    """The :class:`Evidence` of a slab of ``thickness`` from the points of its window
    (plane coordinates u, v and signed distance d; see :func:`window_margins`), those
    beyond the slab thinned by :class:`WindowThinning` (which measured ``spacing``)."""
    lo, hi = -thickness / 2.0, thickness / 2.0
    slab = (d >= lo) & (d <= hi)
    if spacing is None:
        spacing = point_spacing(u[slab], v[slab], d[slab])
    if not np.isfinite(spacing):
        return Evidence(spacing)
    with ThreadPoolExecutor(1) as pool:
        # the 3D shape in a thread (NumPy and OpenCV let go of the GIL), the rest meanwhile
        scatter = pool.submit(scatter_map, frame, u, v, d, lo, hi, spacing)
        at_plane, level = plane_contact_map(frame, u[slab], v[slab], d[slab], thickness, spacing)
        ev = Evidence(spacing, at_plane=at_plane, level=level)
        if not vertical:
            ev.free, depth = free_map(frame, u, v, d, lo)
            ev.through, ev.ceiling_share, ev.run_top, ev.roof = through_map(frame, u, v, d, hi, raw > 0, ev.free,
                                                                            depth, hi - lo)
            ev.continuity = continuity_map(frame, u, v, d, lo, hi, spacing)
        ev.scatter = scatter.result()
    return ev
