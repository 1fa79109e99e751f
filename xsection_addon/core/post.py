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
def subpixel_trim(img: np.ndarray, frame: Frame, u: np.ndarray, v: np.ndarray) -> tuple:
    """Undo the half-pixel outward bias of the one-pixel-per-point splat.

    A point on a surface marks its whole pixel, so a boundary pixel is on even
    when the surface passes between its centre and the interior: on average
    every boundary sits half a pixel too far out.  For each boundary pixel that
    holds points, the points' mean offset from the pixel centre along the
    outward normal (from the mask's smoothed gradient) says on which side of
    the surface the centre lies; pixels whose centre lies outside are cleared.
    Offsets are pooled over the 3 × 3 (else 7 × 7) neighbourhood along the
    boundary, so rows without a point of their own follow their neighbours.
    Returns ``(image, pixels_cleared)``.
    """
    fg = (img > 0).astype(np.uint8)
    interior = cv2.erode(fg, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    boundary = (fg > 0) & (interior == 0)
    if not boundary.any() or len(u) == 0:
        return img.copy(), 0
    col, row, inside = frame.pixel_of(u, v)
    flat = row[inside] * frame.width + col[inside]
    on_b = boundary.reshape(-1)[flat]
    if not on_b.any():
        return img.copy(), 0
    sel = np.flatnonzero(inside)[on_b]
    flat = flat[on_b]
    # outward normal: minus the gradient of the smoothed mask
    f = cv2.GaussianBlur(fg.astype(np.float32), (0, 0), 1.5)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3).reshape(-1)[flat]
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3).reshape(-1)[flat]
    norm = np.hypot(gx, gy)
    ok = norm > 1e-3
    # point offset from its pixel centre, in pixels, image axes (x right, y down)
    dx = (u[sel] - frame.u0) / frame.pixel - (col[sel] + 0.5)
    dy = (frame.v0 - v[sel]) / frame.pixel - (row[sel] + 0.5)
    s = np.where(ok, -(dx * gx + dy * gy) / np.where(ok, norm, 1.0), 0.0)
    n = frame.width * frame.height
    shape = (frame.height, frame.width)
    sums = np.bincount(flat[ok], weights=s[ok], minlength=n).reshape(shape).astype(np.float32)
    counts = np.bincount(flat[ok], minlength=n).reshape(shape).astype(np.float32)
    # pool along the boundary: a boundary pixel without points of its own takes the
    # verdict of its neighbours (3x3, else 7x7), which also averages out range noise
    s3 = cv2.boxFilter(sums, -1, (3, 3), normalize=False)
    c3 = cv2.boxFilter(counts, -1, (3, 3), normalize=False)
    s7 = cv2.boxFilter(sums, -1, (7, 7), normalize=False)
    c7 = cv2.boxFilter(counts, -1, (7, 7), normalize=False)
    mean = np.where(c3 > 0, s3 / np.maximum(c3, 1), np.where(c7 > 0, s7 / np.maximum(c7, 1), 0.0))
    clear = boundary & ((c3 > 0) | (c7 > 0)) & (mean < 0)
    out = img.copy()
    out[clear] = 0
    return out, int(clear.sum())
