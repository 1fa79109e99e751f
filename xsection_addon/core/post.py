"""Post-processing of the filled section: denoise, ground line, ground base,
and the sub-pixel boundary correction of the one-pixel splat.
"""
from __future__ import annotations

import cv2
import numpy as np

from .raster import Frame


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
def subpixel_trim(img: np.ndarray, frame: Frame, u: np.ndarray, v: np.ndarray,
                  col: np.ndarray = None, row: np.ndarray = None) -> tuple:
    """Undo the half-pixel outward bias of the one-pixel-per-point splat.

    A point on a surface marks its whole pixel, so a boundary pixel is on even
    when the surface passes between its centre and the interior: on average
    every boundary sits half a pixel too far out.  For each boundary pixel,
    the mean offset of the points in the boundary pixels of its 5 × 5
    neighbourhood (so rows without a point follow their neighbours and
    range noise averages out) from their pixel centres along the outward
    normal (minus the 5 × 5 Sobel gradient of the mask) says on which side of
    the surface the pixel centre lies; pixels whose centre lies outside are
    cleared.  ``col``/``row`` (the points' pixels, from :func:`rasterize`)
    save recomputing them.  Returns ``(image, pixels_cleared)``.
    """
    fg = cv2.compare(img, 0, cv2.CMP_GT)
    interior = cv2.erode(fg, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    boundary = cv2.subtract(fg, interior)
    if len(u) == 0 or not boundary.any():
        return img.copy(), 0
    if col is None or row is None:
        col, row, inside = frame.pixel_of(u, v)
    else:
        inside = (col >= 0) & (col < frame.width) & (row >= 0) & (row < frame.height)
    w, h = frame.width, frame.height
    by, bx = np.nonzero(boundary)
    nb = len(by)
    ids = np.full(h * w, -1, dtype=np.int32)
    ids[by * w + bx] = np.arange(nb, dtype=np.int32)
    sel = np.flatnonzero(inside)
    pid = ids[row[sel] * w + col[sel]]
    on_b = pid >= 0          # only points in boundary pixels speak for the surface
    sel, pid = sel[on_b], pid[on_b]
    if len(sel) == 0:
        return img.copy(), 0
    # mean offset of each boundary pixel's points from its centre (pixels, x right, y down);
    # the offset along the normal is linear, so averaging first is exact
    dx = (u[sel] - frame.u0) / frame.pixel - (col[sel] + 0.5)
    dy = (frame.v0 - v[sel]) / frame.pixel - (row[sel] + 0.5)
    cnt = np.bincount(pid, minlength=nb).astype(np.float32)
    sx = np.bincount(pid, weights=dx, minlength=nb)
    sy = np.bincount(pid, weights=dy, minlength=nb)
    gx = cv2.Sobel(fg, cv2.CV_32F, 1, 0, ksize=5)[by, bx]
    gy = cv2.Sobel(fg, cv2.CV_32F, 0, 1, ksize=5)[by, bx]
    norm = np.hypot(gx, gy)
    ok = norm > 1e-3
    # summed outward offsets per pixel: -(d . grad) / |grad|
    soff = np.where(ok, -(sx * gx + sy * gy) / np.where(ok, norm, 1.0), 0.0).astype(np.float32)
    cnt = np.where(ok, cnt, 0).astype(np.float32)
    sums = np.zeros((h, w), np.float32)
    counts = np.zeros((h, w), np.float32)
    sums[by, bx] = soff
    counts[by, bx] = cnt
    sums = cv2.boxFilter(sums, -1, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT)[by, bx]
    counts = cv2.boxFilter(counts, -1, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT)[by, bx]
    clear = (counts > 0) & (sums < 0)
    out = img.copy()
    out[by[clear], bx[clear]] = 0
    return out, int(clear.sum())
