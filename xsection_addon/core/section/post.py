"""Post-processing of the filled section: denoise, ground line, ground base,
and the sub-pixel boundary correction of the one-pixel splat.

The boundary correction (:func:`subpixel_trim`) works from :class:`PixelStats`
(per-pixel sums of the points), so it costs O(pixels) whatever the number of
points; :func:`restore_enclosed` keeps it from opening holes in the solid.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .raster import Frame, pixel_sums


# -- denoise ------------------------------------------------------------------
def denoise(img: np.ndarray, pixel: float, min_area: float = 0.01,
            thesis_erosion: bool = False) -> tuple:
    """Remove specks: 8-connected section parts smaller than ``min_area`` m².

    ``thesis_erosion`` applies the thesis's denoise instead, one erosion of
    depth 1 with a 3 × 3 element (it also thins every wall by one pixel).
    Returns ``(image, specks_removed)``.
    """
    out = img
    removed = 0
    if min_area > 0:
        n, labels, stats, _ = cv2.connectedComponentsWithStats((img > 0).astype(np.uint8),
                                                               connectivity=8, ltype=cv2.CV_32S)
        small = stats[:, cv2.CC_STAT_AREA] * pixel * pixel < min_area
        small[0] = False
        removed = int(small.sum())
        if removed:
            out = img.copy()
            out[small[labels]] = 0
    if thesis_erosion:
        out = cv2.erode(out, np.ones((3, 3), np.uint8))
    return (out if out is not img else img.copy()), removed


def fill_pinholes(img: np.ndarray, pixel: float, max_area: float) -> tuple:
    """Fill enclosed background holes smaller than ``max_area`` m² (4-connected,
    not touching the frame).  Returns ``(image, holes_filled)``."""
    bg = cv2.compare(img, 0, cv2.CMP_EQ)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bg, connectivity=4, ltype=cv2.CV_32S)
    small = stats[:, cv2.CC_STAT_AREA] * pixel * pixel < max_area
    small[0] = False
    edge = np.concatenate([labels[0, :], labels[-1, :], labels[:, 0], labels[:, -1]])
    small[np.unique(edge)] = False
    count = int(small.sum())
    if not count:
        return img, 0
    out = img.copy()
    out[small[labels]] = 255
    return out, count


# -- ground ---------------------------------------------------------------------
def ground_profile(img: np.ndarray, pixel: float, max_gap: float = 2.0,
                   outlier: float = 0.2) -> tuple:
    """The ground line of a vertical section, one row per column (−1 = none).

    The ground is the lowest section pixel of each column.  Columns whose
    lowest pixel sits more than ``outlier`` metres above the running median of
    their neighbours (±1.5·``max_gap``) are taken as occluded ground seen
    through vegetation; empty and occluded runs up to ``max_gap`` metres are
    bridged by linear interpolation between the ground on either side
    (the thesis's closing of horizontal ground gaps).  Returns
    ``(rows, bridged_columns)``.
    """
    h, w = img.shape
    fg = img > 0
    anyfg = fg.any(axis=0)
    low = np.where(anyfg, h - 1 - np.argmax(fg[::-1, :], axis=0), -1)
    valid = low >= 0
    if valid.sum() < 2:
        return low, 0
    # a window three gaps wide: an occluded run (<= max_gap) is at most a third of it
    win = max(3, int(round(3 * max_gap / pixel)) | 1)
    half = win // 2
    # running median of the valid columns' ground rows
    vals = np.where(valid, low, np.nan).astype(np.float64)
    padded = np.pad(vals, half, mode="constant", constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, win)
    step = max(1, win // 64)  # subsample wide windows: the median needs few samples
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(windows[:, ::step], axis=1)
    tol = outlier / pixel
    occluded = valid & np.isfinite(med) & (low < med - tol)
    good = valid & ~occluded
    rows = np.where(good, low, -1)
    idx = np.flatnonzero(good)
    if len(idx) < 2:
        return rows, 0
    gaps = np.diff(idx)
    max_cols = int(round(max_gap / pixel))
    bridged = 0
    for k in np.flatnonzero((gaps > 1) & (gaps <= max_cols + 1)):
        a, b = idx[k], idx[k + 1]
        span = np.arange(a + 1, b)
        rows[span] = np.round(low[a] + (low[b] - low[a]) * (span - a) / (b - a)).astype(rows.dtype)
        bridged += len(span)
    return rows, bridged


def ground_base(img: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Fill every column from its ground row down to the bottom of the frame."""
    h, _ = img.shape
    r = np.arange(h)[:, None]
    base = (r >= rows[None, :]) & (rows[None, :] >= 0)
    out = img.copy()
    out[base] = 255
    return out


# -- sub-pixel correction ----------------------------------------------------------
#: oblique-surface correction: the widest band walked (metres), the shortest run of
#: pixels with points (pixels) and the least change of d along it (share of the slab)
BAND_MAX, BAND_MIN_RUN, BAND_MIN_SPAN, BAND_MIN_R2 = 0.3, 3, 0.25, 0.8
#: a cleared band is a line (a thin wall seen from one side) when no pixel of it lies more than
#: THIN_BAND pixels from its side
THIN_BAND = 2.0


@dataclass
class PixelStats:
    """Per-pixel sums of the points behind a raster, on its frame (float32 images).

    Everything the boundary correction needs is linear in the points, so these
    sums replace the points themselves: memory is O(pixels) however many points
    a slab holds, and partial rasters of tiles simply add up (batch sections).
    """

    count: np.ndarray     # points per pixel
    sum_dx: np.ndarray    # Σ offsets from the pixel centre, pixels, x right
    sum_dy: np.ndarray    # Σ offsets from the pixel centre, pixels, y down
    sum_d: Optional[np.ndarray] = None  # Σ signed distances to the plane (m)

    @classmethod
    def from_points(cls, frame: Frame, u, v, d=None, col=None, row=None) -> "PixelStats":
        imgs = None
        step = 4_000_000          # chunks: the temporaries stay small however big the slab
        for s0 in range(0, len(u), step):
            cu, cv = u[s0:s0 + step], v[s0:s0 + step]
            cc, cr, inside = frame.pixel_of(cu, cv) if col is None or row is None else (
                col[s0:s0 + step], row[s0:s0 + step], None)
            if inside is None:
                inside = (cc >= 0) & (cc < frame.width) & (cr >= 0) & (cr < frame.height)
            cd = None if d is None else d[s0:s0 + step]
            if not inside.all():
                cu, cv, cc, cr = cu[inside], cv[inside], cc[inside], cr[inside]
                cd = None if cd is None else cd[inside]
            flat = cr.astype(np.int64) * frame.width + cc
            weights = [(cu - frame.u0) / frame.pixel - (cc + 0.5), (frame.v0 - cv) / frame.pixel - (cr + 0.5)]
            if cd is not None:
                weights.append(cd.astype(np.float64))
            part = pixel_sums(flat, frame.shape, *weights)
            imgs = part if imgs is None else [a + b for a, b in zip(imgs, part)]
        if imgs is None:
            imgs = [np.zeros(frame.shape, np.float32) for _ in range(3 if d is None else 4)]
        return cls(*imgs) if d is not None else cls(*imgs, None)

    @classmethod
    def from_sums(cls, frame: Frame, col, row, n, sdx, sdy, sd=None) -> "PixelStats":
        """From per-pixel sums already made (pixels col/row on ``frame``)."""
        out = [np.zeros(frame.shape, np.float32) for _ in range(4 if sd is not None else 3)]
        for im, val in zip(out, (n, sdx, sdy, sd)):
            im[row, col] = val
        return cls(*out)


def subpixel_trim(img: np.ndarray, frame: Frame, stats: PixelStats, thickness: float = None,
                  band: np.ndarray = None) -> tuple:
    """Move the boundary to where the surfaces cross the plane: ``(image, cleared)``.

    *Splat bias.*  A point on a surface marks its whole pixel, so a boundary
    pixel is on even when the surface passes between its centre and the
    interior: on average every boundary sits half a pixel too far out.  For
    each boundary pixel, the points in the boundary pixels of its 5 × 5
    neighbourhood give the mean position s0 of the surface relative to *its*
    centre along its outward normal (minus the 5 × 5 Sobel gradient of the
    mask) — exact for a straight surface at any angle to the pixel grid; the
    pixel is cleared when s0 < 0 (its centre lies outside).  Rows without a
    point of their own follow their neighbours.

    *Slab bias* (needs the points' signed distances in ``stats`` and
    ``thickness``).  A surface crossing the slab obliquely (a curved apse, a
    sloping ground, a splayed reveal) projects as a band of points as wide as
    its excursion over the slab, and only the place where its points have
    d = 0 is the section at the plane.  From each boundary pixel the band is
    walked inward along the normal (up to 0.3 m) while it stays on the band
    (``band``: the closed raster before hole filling; without it, while pixels
    hold points); when the mean d of the band's pixels with points changes by
    at least a quarter of the slab thickness over three or more pixels and a
    line fits it (R² ≥ 0.8), the line gives k*, the distance at which d = 0
    (smoothed over 5 × 5 neighbouring boundary pixels), and every pixel of
    the band closer than k* to that boundary pixel is cleared.
    """
    fg = cv2.compare(img, 0, cv2.CMP_GT)
    interior = cv2.erode(fg, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    boundary = cv2.subtract(fg, interior)
    h, w = frame.height, frame.width
    by, bx = np.nonzero(boundary)
    if len(by) == 0 or not stats.count[by, bx].any():
        return img.copy(), 0
    gx = cv2.Sobel(fg, cv2.CV_32F, 1, 0, ksize=5)[by, bx]
    gy = cv2.Sobel(fg, cv2.CV_32F, 0, 1, ksize=5)[by, bx]
    norm = np.hypot(gx, gy)
    ok = norm > 1e-3
    nx = np.where(ok, -gx / np.where(ok, norm, 1.0), 0.0)   # outward normal, image axes
    ny = np.where(ok, -gy / np.where(ok, norm, 1.0), 0.0)
    # splat: where the surface crosses each boundary pixel's normal line.  The points of the
    # boundary pixels q around b lie at (x_q + 0.5 + dx, y_q + 0.5 + dy); relative to b's centre
    # that is (x_q - x_b + dx, y_q - y_b + dy), and projected on b's normal it is the same for
    # every point of a straight surface, whatever the staircase of the pixels.  All linear in the
    # points, so box filters of the per-pixel sums give the mean exactly.
    cnt = np.where(ok, stats.count[by, bx], 0.0).astype(np.float64)
    sdx = np.where(ok, stats.sum_dx[by, bx], 0.0)
    sdy = np.where(ok, stats.sum_dy[by, bx], 0.0)
    n_b = _pool(cnt, by, bx, h, w)
    sx = _pool(sdx, by, bx, h, w) + _pool(cnt * bx, by, bx, h, w) - bx * n_b
    sy = _pool(sdy, by, bx, h, w) + _pool(cnt * by, by, bx, h, w) - by * n_b
    s_b = sx * nx + sy * ny
    depth = np.where(n_b > 0, -s_b / np.maximum(n_b, 1.0), -1.0)   # centre-to-surface, inward (px)
    if stats.sum_d is not None and thickness:
        kstar = _band_crossing(stats.count, stats.sum_d, by, bx, nx, ny, h, w, frame.pixel, thickness,
                               band)
        depth = np.where(np.isfinite(kstar), np.maximum(kstar, depth), depth)
    depth = np.minimum(depth, BAND_MAX / frame.pixel)
    out = img.copy()
    deep = depth > 1.0
    shallow = (depth > 0) & ~deep
    out[by[shallow], bx[shallow]] = 0
    cleared = int(shallow.sum())
    if deep.any():
        # a pixel within distance D of a boundary pixel whose surface lies D pixels inward is
        # outside the section: one distance transform to the deep boundary pixels, each
        # pixel labelled with its nearest one (labels count zero pixels in raster order)
        sites = np.full((h, w), 255, np.uint8)
        sites[by[deep], bx[deep]] = 0
        dist, lab = cv2.distanceTransformWithLabels(sites, cv2.DIST_L2, 5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
        site_depth = np.concatenate([[0.0], depth[deep]]).astype(np.float32)
        peel = (dist < site_depth[lab]) & (out > 0)
        if band is not None:
            # only the band of projected points is peeled: never the filled core behind it
            # or a ground base below it (a deep site at a wall's foot would bite into both)
            peel &= band > 0
        cleared += int(np.count_nonzero(peel))
        out[peel] = 0
    return out, cleared


def _pool(values, by, bx, h, w, size=5):
    """Sum of per-boundary-pixel ``values`` over each one's size × size neighbourhood
    (float64: the position sums are differences of large numbers)."""
    im = np.zeros((h, w), np.float64)
    im[by, bx] = values
    out = np.zeros(len(by), np.float64)
    r = size // 2
    for dy in range(-r, r + 1):       # size² look-ups at the boundary pixels, not a frame pass
        yy = by + dy
        in_y = (yy >= 0) & (yy < h)
        for dx in range(-r, r + 1):
            xx = bx + dx
            ok = in_y & (xx >= 0) & (xx < w)
            out[ok] += im[yy[ok], xx[ok]]
    return out


def _band_crossing(cnt, sumd, by, bx, nx, ny, h, w, pixel, thickness, band=None):
    """Per boundary pixel: pixels inward to where an oblique band's d crosses 0 (NaN = none)."""
    kmax = max(BAND_MIN_RUN, int(BAND_MAX / pixel))
    ks = np.arange(kmax + 1)
    ry = np.clip(np.round(by[:, None] - ks[None, :] * ny[:, None]).astype(np.int64), 0, h - 1)
    rx = np.clip(np.round(bx[:, None] - ks[None, :] * nx[:, None]).astype(np.int64), 0, w - 1)
    c = cnt[ry, rx]
    md = np.where(c > 0, sumd[ry, rx] / np.maximum(c, 1), 0.0)
    # the run of band pixels that starts at the boundary pixel; its pixels with points fit
    on = (band[ry, rx] > 0) if band is not None else (c > 0)
    run = np.argmin(np.c_[on, np.zeros(len(c), bool)], axis=1)
    use = (ks[None, :] < run[:, None]) & (c > 0)
    nk = use.sum(axis=1).astype(np.float64)
    sk = (ks[None, :] * use).sum(axis=1)
    skk = (ks[None, :] ** 2 * use).sum(axis=1)
    sd = (md * use).sum(axis=1)
    skd = (ks[None, :] * md * use).sum(axis=1)
    den = nk * skk - sk * sk
    valid = (run >= BAND_MIN_RUN) & (nk >= BAND_MIN_RUN) & (den > 0)
    beta = np.where(valid, (nk * skd - sk * sd) / np.where(valid, den, 1.0), 0.0)
    alpha = np.where(valid, (sd - beta * sk) / np.maximum(nk, 1.0), 0.0)
    span = np.abs(beta) * np.maximum(run - 1, 0)
    valid &= span >= BAND_MIN_SPAN * thickness
    # and d must follow the line (R² >= 0.8): a band whose d does not change steadily
    # (both sides of a thin column, a step) is no single oblique surface
    sdd = (md * md * use).sum(axis=1)
    var_d = sdd / np.maximum(nk, 1.0) - (sd / np.maximum(nk, 1.0)) ** 2
    var_fit = beta ** 2 * (skk / np.maximum(nk, 1.0) - (sk / np.maximum(nk, 1.0)) ** 2)
    valid &= var_fit >= BAND_MIN_R2 * np.maximum(var_d, 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        kstar = np.where(valid & (beta != 0), -alpha / beta, np.nan)
    # the crossing must lie on the band (between its first pixel and one past its last)
    kstar = np.where((kstar >= 0) & (kstar <= run), kstar, np.nan)
    # smooth over neighbouring boundary pixels (mean of the valid estimates around)
    good = np.isfinite(kstar)
    tot = _pool(np.where(good, kstar, 0.0), by, bx, h, w)
    num = _pool(good.astype(np.float64), by, bx, h, w)
    return np.where(good & (num > 0), tot / np.maximum(num, 1.0), np.nan)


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


def keep_evidence(trimmed: np.ndarray, before: np.ndarray, evidence: np.ndarray,
                  at_plane: Optional[np.ndarray] = None) -> tuple:
    """The boundary correction bounded: it moves edges, it never removes evidence.

    * A structure (8-connected part of ``before``) that the trim would remove for
      the most part is no band of projected points but a thin structure (a wall
      seen from one side): it stays as it was.
    * What the trim cleared more than one pixel away from what it kept is the band
      of an oblique surface projected from off the plane: it is returned as
      *beyond* (drawn grey, like clutter), not dropped — but not where its points
      reach the plane itself (``at_plane``): a thin wall seen from one side that
      joins a bigger structure is a structure in the cut, not a band beyond it.
    * A pixel of ``evidence`` (the slab's points) with no section within one pixel
      comes back.

    Returns ``(final, beyond)``: 0/255 and bool images."""
    n, lab = cv2.connectedComponents((before > 0).astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    total = np.bincount(lab.ravel(), minlength=n)
    kept = np.bincount(lab[trimmed > 0], minlength=n)
    gone = kept < 0.5 * total
    gone[0] = False
    out = np.where((trimmed > 0) | (gone[lab] & (before > 0)), 255, 0).astype(np.uint8)
    k3 = np.ones((3, 3), np.uint8)
    beyond = (before > 0) & (out == 0) & (cv2.dilate(out, k3) == 0)
    lost = (evidence > 0) & (cv2.dilate(out, k3) == 0)
    back = lost & ~beyond
    if at_plane is not None:
        # thin bands (a line: nowhere more than THIN_BAND px from their side) that reach the
        # plane, joined to what the trim kept through the pixel it moved
        n, lab = cv2.connectedComponents(beyond.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
        wide = np.zeros(n, bool)
        wide[np.unique(lab[cv2.distanceTransform(beyond.view(np.uint8), cv2.DIST_L2, 3) > THIN_BAND])] = True
        reach = lost & beyond & at_plane & ~wide[lab]
        reach |= (evidence > 0) & at_plane & (out == 0) & (cv2.dilate(reach.view(np.uint8), k3) > 0)
        back |= reach
    out[back] = 255
    if at_plane is not None:
        beyond &= cv2.dilate(out, k3) == 0
    return out, beyond
