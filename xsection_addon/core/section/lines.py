"""Line structure of a binary raster: the orientation of its traces and how line-like it is.

A scanned surface crossing the slab leaves a *trace* in the raster: a line a few
pixels wide.  Its orientation comes from the structure tensor (the smoothed outer
product of the image gradient): the dominant eigenvector is the trace's normal, and
the *coherence* ((l1 - l2) / (l1 + l2), 0..1) says how well one direction explains the
neighbourhood — near 1 along a wall's face, low at corners, in foliage, in blobs.

Where the points carry normals (:class:`PixelNormals`: per pixel, the sums of the outer
product of the normal projected on the plane), the same smoothing of that *normal tensor*
gives the orientation instead: a surface's own normal does not depend on how many pixels
wide its trace is, on the trace's ends or gaps, or on how sparsely it was sampled.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .raster import Frame, pixel_sums

#: a pixel is on a line when the coherence at LINE_RADIUS metres reaches this
LINE_COHERENCE, LINE_RADIUS = 0.6, 0.10
#: the structure tensor is computed in tiles of TILE pixels that hold traces
TILE = 128
#: the normal tensor stands in for the raster's where the normals near a pixel lie this much in
#: the plane (the mean squared length of their projection; 0.25: 30 degrees off the plane's normal)
MIN_IN_PLANE = 0.25


@dataclass
class PixelNormals:
    """Per-pixel sums of the slab points' unit normals projected on the section plane, in
    image axes (x right = +u, y down = -v): the count of points with a normal and the sums
    of nx², nx·ny, ny² (float32 images).  The outer product is sign-free (a flipped normal
    adds the same) and weighs each normal by how much it lies in the plane (a normal along
    the plane's own adds nothing).  Partial sums add up (chunks of a slab, tiles)."""

    count: np.ndarray
    sxx: np.ndarray
    sxy: np.ndarray
    syy: np.ndarray

    @classmethod
    def from_points(cls, frame: Frame, plane, u, v, normals) -> "PixelNormals":
        """The sums of the points at plane coordinates (u, v) with normals (n, 3) in file
        axes; points outside the frame and normals of zero length or NaN are left out."""
        col, row, inside = frame.pixel_of(u, v)
        n = np.asarray(normals, np.float64)
        ln = np.sqrt(np.einsum("ij,ij->i", n, n))
        ok = inside & np.isfinite(ln) & (ln > 1e-6)
        n, ln = n[ok], ln[ok]
        nx = (n @ np.asarray(plane.u, np.float64)) / ln
        ny = -(n @ np.asarray(plane.v, np.float64)) / ln
        flat = row[ok].astype(np.int64) * frame.width + col[ok]
        return cls(*pixel_sums(flat, frame.shape, nx * nx, nx * ny, ny * ny))

    @classmethod
    def empty(cls, shape) -> "PixelNormals":
        return cls(*(np.zeros(shape, np.float32) for _ in range(4)))

    def add(self, other: "PixelNormals") -> "PixelNormals":
        """Add ``other``'s sums to these, in place; returns self."""
        for a, b in ((self.count, other.count), (self.sxx, other.sxx), (self.sxy, other.sxy),
                     (self.syy, other.syy)):
            a += b
        return self

    def mean(self, y0, y1, x0, x1) -> np.ndarray:
        """The per-pixel mean outer product (h, w, 3) of a crop; zero where no normal."""
        c = np.maximum(self.count[y0:y1, x0:x1], 1.0)
        return cv2.merge([self.sxx[y0:y1, x0:x1] / c, self.sxy[y0:y1, x0:x1] / c,
                          self.syy[y0:y1, x0:x1] / c])


class Orientation:
    """The structure tensor of a binary raster, smoothed over ``radius`` metres, read at
    chosen pixels of the raster's traces (nonzero pixels) with :meth:`at`.  The gradients
    are taken at full resolution; where the smoothing is wide (sigma of 5 pixels and more)
    their products are averaged onto a grid ``step`` times coarser and smoothed there,
    which costs a fraction of the full-frame blur and differs from it by less than the
    blur's own spread.  Only the tiles of TILE pixels that hold traces are computed, each
    run of them along a row of tiles with a margin wider than the filters reach: the same
    values at the traces, at a cost of the occupied part of the frame.

    With ``normals`` (:class:`PixelNormals` on the raster's frame), the mean normal tensor of
    the trace pixels that hold normals is smoothed the same way, and :meth:`at` reads it
    wherever the normals around a pixel lie in the plane (:data:`MIN_IN_PLANE`); the raster's
    tensor elsewhere.  Without normals the values are those of the raster alone."""

    def __init__(self, img: np.ndarray, pixel: float, radius: float = 0.06,
                 normals: Optional[PixelNormals] = None):
        b = (img > 0).view(np.uint8)
        h, w = b.shape
        s = max(1.5, radius / pixel)
        self.step = step = max(1, int(s // 2.5))
        self.sigma = s
        tile = step * max(1, int(round(TILE / step)))
        margin = step * int(np.ceil((4 * s + 8) / step))
        th, tw = -(-h // tile), -(-w // tile)
        pad = np.zeros((th * tile, tw * tile), np.uint8)
        pad[:h, :w] = b
        occupied = pad.reshape(th, tile, tw, tile).max(axis=(1, 3)) > 0
        self.j = np.zeros((-(-h // step), -(-w // step), 3), np.float32)
        self.normals = normals
        if normals is not None:
            # the normal tensor (3) and the share of trace pixels that hold normals (1)
            self.nt = np.zeros(self.j.shape[:2] + (4,), np.float32)
        for r in range(th):
            row = np.flatnonzero(np.diff(np.concatenate([[0], occupied[r].view(np.int8), [0]])))
            for c0, c1 in zip(row[::2], row[1::2]):
                y0, y1, x0, x1 = r * tile, min(h, (r + 1) * tile), c0 * tile, min(w, c1 * tile)
                Y0, X0 = max(0, y0 - margin), max(0, x0 - margin)
                Y1, X1 = min(h, y1 + margin), min(w, x1 + margin)
                j = self._tensor(b[Y0:Y1, X0:X1])
                a0, a1 = (y0 - Y0) // step, -(-(y1 - Y0) // step)
                b0, b1 = (x0 - X0) // step, -(-(x1 - X0) // step)
                cells = np.s_[y0 // step:y0 // step + a1 - a0, x0 // step:x0 // step + b1 - b0]
                self.j[cells] = j[a0:a1, b0:b1]
                if normals is not None:
                    self.nt[cells] = self._normal_tensor(b, Y0, Y1, X0, X1)[a0:a1, b0:b1]

    def _tensor(self, b: np.ndarray) -> np.ndarray:
        """The smoothed tensor of one crop (its top-left corner on the ``step`` grid)."""
        g = cv2.GaussianBlur(b.astype(np.float32), (0, 0), 1.0)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
        j = cv2.merge([gx * gx, gx * gy, gy * gy])
        return self._smooth(j, b.shape)

    def _smooth(self, j: np.ndarray, shape) -> np.ndarray:
        """Per-pixel products of a crop averaged onto the ``step`` grid and smoothed."""
        step = self.step
        if step > 1:
            h, w = shape
            H, W = -(-h // step), -(-w // step)
            if (H * step, W * step) != (h, w):          # whole cells: pad the crop's far sides
                j = cv2.copyMakeBorder(j, 0, H * step - h, 0, W * step - w, cv2.BORDER_CONSTANT, value=0)
            j = cv2.resize(j, (W, H), interpolation=cv2.INTER_AREA)
        return cv2.GaussianBlur(j, (0, 0), self.sigma / step)

    def _normal_tensor(self, b, Y0, Y1, X0, X1) -> np.ndarray:
        """The smoothed mean normal tensor of the crop's trace pixels, and their share
        that holds normals (the weights it was smoothed with)."""
        nrm = self.normals
        has = (b[Y0:Y1, X0:X1] > 0) & (nrm.count[Y0:Y1, X0:X1] > 0)
        t = nrm.mean(Y0, Y1, X0, X1) * has[..., None]
        return self._smooth(np.dstack([t, has.astype(np.float32)]), has.shape)

    def tensor_at(self, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """The tensor (jxx, jxy, jyy) read at (ys, xs), (n, 3): the normals' where they lie in
        the plane, else the raster's."""
        cy, cx = ys // self.step, xs // self.step
        j = self.j[cy, cx]
        if self.normals is None:
            return j
        nt = self.nt[cy, cx]
        share = nt[:, 3]
        use = (share > 1e-3) & (nt[:, 0] + nt[:, 2] >= MIN_IN_PLANE * np.maximum(share, 1e-3))
        return np.where(use[:, None], nt[:, :3], j)

    def at(self, ys: np.ndarray, xs: np.ndarray):
        """Unit normals (nx, ny) of the traces (image axes, x right, y down) and the
        coherence at the pixels (ys, xs)."""
        jxx, jxy, jyy = self.tensor_at(ys, xs).T
        theta = 0.5 * np.arctan2(2 * jxy, jxx - jyy)
        tr = jxx + jyy
        coh = np.sqrt((jxx - jyy) ** 2 + 4 * jxy ** 2) / np.maximum(tr, 1e-6)
        coh[tr <= 1e-6] = 0.0
        return np.cos(theta), np.sin(theta), coh


def line_pixels(img: np.ndarray, pixel: float, normals: Optional[PixelNormals] = None) -> np.ndarray:
    """Pixels of ``img`` on a coherent line (see :data:`LINE_COHERENCE`; with the points'
    ``normals`` where they have them)."""
    c = img > 0
    ys, xs = np.nonzero(c)
    out = np.zeros(c.shape, bool)
    if len(ys):
        out[ys, xs] = Orientation(c, pixel, LINE_RADIUS, normals).at(ys, xs)[2] >= LINE_COHERENCE
    return out


def line_like(img: np.ndarray, pixel: float, window: float = 0.5, max_fill: float = 0.4,
              min_line: float = 0.25, normals: Optional[PixelNormals] = None) -> np.ndarray:
    """Pixels of ``img`` that are not in an irregular texture.

    Clutter such as foliage, rubble heaps or bicycles fills its neighbourhood
    irregularly: over ``max_fill`` of a ``window`` around it is covered and most of
    the covered pixels are not on a coherent line.  Walls, corners, steps and
    railings are line-like, and so is any coherent line ``min_line`` metres long."""
    c = img > 0
    line = line_pixels(c, pixel, normals).view(np.uint8)
    n, lab, st, _ = cv2.connectedComponentsWithStats(line, connectivity=8, ltype=cv2.CV_32S)
    long_ = np.hypot(st[:, cv2.CC_STAT_WIDTH], st[:, cv2.CC_STAT_HEIGHT]) * pixel >= min_line
    long_[0] = False
    k = max(3, int(round(window / pixel))) | 1
    on_line = cv2.boxFilter(line.astype(np.float32), -1, (k, k))
    cover = cv2.boxFilter(c.astype(np.float32), -1, (k, k))
    irregular = (cover >= max_fill) & (on_line < 0.5 * cover)
    return c & (long_[lab] | ~irregular)


def straight_lines(lines: np.ndarray, pixel: float, length: float, wobble: float = 0.05) -> np.ndarray:
    """Pixels of the coherent line pieces ``lines`` (:func:`line_pixels`) at least ``length``
    metres long that are straight: their spread across the piece's main axis is within
    ``wobble`` metres (a wall's face, or a 1 m stretch of an apse of 3 m radius; not the
    round outline of a shrub)."""
    n, lab = cv2.connectedComponents(lines.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return np.zeros(lines.shape, bool)
    ys, xs = np.nonzero(lab)
    L = lab[ys, xs]
    cnt = np.maximum(np.bincount(L, minlength=n).astype(np.float64), 1)
    mx, my = np.bincount(L, xs, minlength=n) / cnt, np.bincount(L, ys, minlength=n) / cnt
    dx, dy = xs - mx[L], ys - my[L]
    cxx = np.bincount(L, dx * dx, minlength=n) / cnt
    cyy = np.bincount(L, dy * dy, minlength=n) / cnt
    cxy = np.bincount(L, dx * dy, minlength=n) / cnt
    root = np.sqrt((cxx - cyy) ** 2 + 4 * cxy ** 2)
    major, minor = (cxx + cyy + root) / 2, np.maximum((cxx + cyy - root) / 2, 0)
    # a uniform segment of length l has variance l^2 / 12 along it
    keep = (np.sqrt(12 * major) * pixel >= length) & (np.sqrt(minor) * pixel <= wobble)
    keep[0] = False
    return keep[lab]
