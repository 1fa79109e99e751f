"""Orthographic raster of a slab on its plane.

A :class:`Frame` is a pixel grid on the plane: ``u0`` is the left edge, ``v0``
the top edge (metres, plane coordinates), ``pixel`` the pixel size, and
``width`` × ``height`` pixels.  Row 0 is the top of the image (largest v).
The ``geotransform`` maps a pixel corner (col, row) to plane metres:

    u = g[0] + col * g[1] + row * g[2]
    v = g[3] + col * g[4] + row * g[5]

and ``world = plane.origin + u * plane.u + v * plane.v``.  Pixel centres are
at (col + 0.5, row + 0.5).

Frame edges are snapped to multiples of the pixel size, so sections of the
same plane family share one grid.  The automatic extent is robust to far
outliers: per axis the 0.1 % / 99.9 % quantiles, widened by 10 % of their
span, clipped to the data, plus ``margin`` metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from ..errors import XSectionError

#: rasters larger than this many pixels are refused unless forced
DEFAULT_PIXEL_BUDGET = 50_000_000
#: the hard limits of a raster, with --force too: its side and its pixels
MAX_SIDE = 200_000
MAX_PIXELS = 200_000_000
#: the largest distance of a framed point from the plane's origin (metres)
MAX_EXTENT = 1e9
#: robust extent: quantile trimmed on each side, and widening of the span
EXTENT_TRIM = 0.001
EXTENT_WIDEN = 0.10


@dataclass(frozen=True)
class Frame:
    u0: float
    v0: float
    pixel: float
    width: int
    height: int

    @property
    def geotransform(self) -> list:
        return [float(self.u0), float(self.pixel), 0.0, float(self.v0), 0.0, -float(self.pixel)]

    @property
    def u1(self) -> float:
        return self.u0 + self.width * self.pixel

    @property
    def v1(self) -> float:
        """Bottom edge (smallest v)."""
        return self.v0 - self.height * self.pixel

    @property
    def shape(self) -> Tuple[int, int]:
        return (self.height, self.width)

    def to_dict(self) -> dict:
        return {"u_min": float(self.u0), "u_max": float(self.u1), "v_min": float(self.v1),
                "v_max": float(self.v0), "pixel": float(self.pixel),
                "width": int(self.width), "height": int(self.height)}

    @classmethod
    def from_geotransform(cls, g: Sequence[float], width: int, height: int) -> "Frame":
        return cls(float(g[0]), float(g[3]), float(g[1]), int(width), int(height))

    def pixel_of(self, u: np.ndarray, v: np.ndarray):
        """Integer (col, row) of the pixels holding (u, v), and an in-frame mask.

        Indices are int32 (clipped to just outside the frame, so far outliers
        cannot overflow): half the memory of int64 on slabs of tens of millions
        of points."""
        u, v = np.asarray(u), np.asarray(v)
        col = np.empty(u.shape, np.int32)
        row = np.empty(u.shape, np.int32)
        step = 4_000_000            # chunks: float64 temporaries stay small on huge slabs
        for s0 in range(0, max(len(u), 1), step):
            c = np.floor((u[s0:s0 + step] - self.u0) / self.pixel)
            r = np.floor((self.v0 - v[s0:s0 + step]) / self.pixel)
            np.clip(c, -1, self.width, out=c)
            np.clip(r, -1, self.height, out=r)
            col[s0:s0 + step] = c
            row[s0:s0 + step] = r
        inside = (col >= 0) & (col < self.width) & (row >= 0) & (row < self.height)
        return col, row, inside

    def centres(self):
        """(u, v) of every pixel centre, as two (height, width) arrays."""
        uc = self.u0 + (np.arange(self.width) + 0.5) * self.pixel
        vc = self.v0 - (np.arange(self.height) + 0.5) * self.pixel
        return np.meshgrid(uc, vc)


def robust_bounds(a: np.ndarray) -> Tuple[float, float]:
    """Extent of ``a`` that ignores far outliers (see module docstring)."""
    a = np.asarray(a)
    if len(a) == 0:
        raise XSectionError("no points to frame")
    lo, hi = float(a.min()), float(a.max())
    if len(a) < 200:
        return lo, hi
    if len(a) > 200_000:  # quantiles of an even subsample are as good and 20x cheaper
        a = a[:: len(a) // 100_000]
    k = max(1, int(len(a) * EXTENT_TRIM))
    part = np.partition(a, (k, len(a) - 1 - k))
    qlo, qhi = float(part[k]), float(part[len(a) - 1 - k])
    span = max(qhi - qlo, 1e-9)
    return max(lo, qlo - EXTENT_WIDEN * span), min(hi, qhi + EXTENT_WIDEN * span)


def make_frame(u: np.ndarray, v: np.ndarray, pixel: float, margin: float = 0.5,
               bounds: Optional[Sequence[float]] = None,
               pixel_budget: int = DEFAULT_PIXEL_BUDGET, force: bool = False) -> Frame:
    """Frame around the points (robust extent + margin) or around ``bounds``.

    ``bounds`` = (u_min, v_min, u_max, v_max) in plane metres gives an explicit
    frame (no margin added).  Refuses rasters above ``pixel_budget`` pixels
    unless ``force``.
    """
    if not np.isfinite(pixel) or pixel <= 0:
        raise XSectionError(f"pixel size must be > 0 metres, got {pixel}")
    if bounds is not None:
        umin, vmin, umax, vmax = (float(b) for b in bounds)
        if not (umax > umin and vmax > vmin):
            raise XSectionError(f"frame must have u_max > u_min and v_max > v_min, got {list(bounds)}")
        m = 0.0
    else:
        umin, umax = robust_bounds(u)
        vmin, vmax = robust_bounds(v)
        m = float(margin)
    cols, rows = (umax - umin + 2 * m) / pixel, (vmax - vmin + 2 * m) / pixel
    if not all(math.isfinite(x) and abs(x) < MAX_EXTENT for x in (umin, umax, vmin, vmax)):
        raise XSectionError(f"the slab's points lie {max(abs(umin), abs(umax), abs(vmin), abs(vmax)):.3g} m "
                            f"from the plane's origin, beyond {MAX_EXTENT:g} m: check the coordinates")
    if not all(math.isfinite(x) for x in (cols, rows)) or max(cols, rows) > MAX_SIDE or cols * rows > MAX_PIXELS:
        raise XSectionError(
            f"the raster of a {umax - umin:.3g} x {vmax - vmin:.3g} m extent at {pixel:g} m pixels would be "
            f"{cols:.3g} x {rows:.3g} px, beyond what any section takes (at most {MAX_SIDE} px a side and "
            f"{MAX_PIXELS / 1e6:g} Mpx, even with --force); check the coordinates or use a larger --pixel")
    u0 = math.floor((umin - m) / pixel + 1e-9) * pixel
    v0 = math.ceil((vmax + m) / pixel - 1e-9) * pixel
    width = max(1, int(math.ceil((umax + m - u0) / pixel - 1e-9)))
    height = max(1, int(math.ceil((v0 - (vmin - m)) / pixel - 1e-9)))
    npx = width * height
    if npx > pixel_budget and not force:
        raise XSectionError(
            f"the raster would be {width} x {height} = {npx / 1e6:.1f} Mpx, over the pixel budget of "
            f"{pixel_budget / 1e6:.0f} Mpx ({(umax - umin):.1f} x {(vmax - vmin):.1f} m at "
            f"{pixel} m); use a larger --pixel, a --frame, or --force")
    return Frame(u0, v0, float(pixel), width, height)


def rasterize(frame: Frame, u: np.ndarray, v: np.ndarray):
    """One point marks its pixel (the thesis's point size 1.0).

    Returns ``(image, col, row, inside)``: the uint8 0/255 image and each
    point's pixel with the mask of points inside the frame.
    """
    col, row, inside = frame.pixel_of(u, v)
    img = np.zeros(frame.shape, dtype=np.uint8)
    img[row[inside], col[inside]] = 255
    return img, col, row, inside


def pixel_sums(flat: np.ndarray, shape: Tuple[int, int], *weights) -> list:
    """Per pixel of an image of ``shape``: the count of the flat pixel indices ``flat``
    and the sums of each of ``weights`` over them, as float32 images.  Few points on a big
    frame are summed over their distinct pixels (a sort of the points), many points over
    the whole frame (a pass over its pixels): either way the cost is the smaller of the two."""
    n = shape[0] * shape[1]
    if len(flat) >= n // 8:
        return [np.bincount(flat, w, minlength=n).astype(np.float32).reshape(shape)
                for w in (None,) + weights]
    uniq, inv = np.unique(flat, return_inverse=True)
    out = []
    for w in (None,) + weights:
        img = np.zeros(shape, np.float32)
        img.ravel()[uniq] = np.bincount(inv, w, minlength=len(uniq))
        out.append(img)
    return out
