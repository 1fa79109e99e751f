"""Wall cavities from face pairs: fill between two faces that face away from each other.

An enclosed hole is a wall's cavity only when the scan closed its outline; real
scans leave cavities open at their ends (jambs not scanned, walls running into
each other).  What marks a cavity is local: two traces, parallel, at most a wall's
thickness apart, with the space between them narrower than the space beyond each
(or free space seen beyond each, and none between: :mod:`evidence`).

From every trace pixel with a clear orientation (coherence at least ``MIN_COHERENCE``)
the raster is walked along its normal, both ways: out of its own trace, across the
gap, to the first trace met.  The gap is a cavity stroke when

* the trace met is parallel (within ``MAX_ANGLE``) and coherent too;
* the gap is at most ``max_wall`` and narrower than the gaps beyond both faces;
* little free space lies in it (a witnessed floor: at most ``WITNESS_SHARE`` of it,
  for gaps as wide as a room can be: see :func:`~xsection_addon.core.section.fill.veto_free`);
* the neighbours along the face agree: strokes of about the same length start at
  ``AGREE`` of the four pixels 2 and 4 steps along the face either way (a pair of
  faces overlaps over a stretch; a fan of strokes from a post does not).

The strokes are drawn and closed by one pixel; their connected regions are kept
when they are longer along the faces than across them (``MIN_ELONGATION``): a
wall's cavity is, a doorway between two wall ends or a window between sill and
lintel (faces that face *each other*) is not.
"""
from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

from .fill import FREE_MIN_WIDTH
from .lines import Orientation, PixelNormals

MIN_COHERENCE, MAX_ANGLE, WITNESS_SHARE, AGREE, MIN_ELONGATION = 0.7, 25.0, 0.25, 3, 1.5
#: the orientation's smoothing radius (m)
RADIUS = 0.06


def _walk(F, ys, xs, dx, dy, free, smax):
    """Walk every start (ys, xs) along (dx, dy): first step off the trace (exit), first
    step back on a trace (hit; -1 none within smax, -2 left the frame), free pixels
    crossed between."""
    h, w = F.shape
    e = len(ys)
    exit_s = np.full(e, -1, np.int32)
    hit_s = np.full(e, -1, np.int32)
    wit = np.zeros(e, np.int32)
    todo = np.ones(e, bool)
    for s in range(1, smax + 1):
        idx = np.flatnonzero(todo)
        if not len(idx):
            break
        px = np.rint(xs[idx] + s * dx[idx]).astype(np.int32)
        py = np.rint(ys[idx] + s * dy[idx]).astype(np.int32)
        inb = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        hit_s[idx[~inb]] = -2
        todo[idx[~inb]] = False
        idx, px, py = idx[inb], px[inb], py[inb]
        on = F[py, px]
        first_off = (exit_s[idx] < 0) & ~on
        exit_s[idx[first_off]] = s
        away = exit_s[idx] >= 0
        if free is not None:
            wit[idx[away & ~on]] += free[py[away & ~on], px[away & ~on]]
        back = away & on
        hit_s[idx[back]] = s
        todo[idx[back]] = False
    return exit_s, hit_s, wit


def pair_cavities(fabric: np.ndarray, pixel: float, max_wall: float,
                  free: Optional[np.ndarray] = None, normals: Optional[PixelNormals] = None) -> np.ndarray:
    """Cavity strokes between facing-away face pairs of ``fabric`` (bool image); the faces'
    orientation from the points' ``normals`` where they have them."""
    F = fabric > 0
    h, w = F.shape
    out = np.zeros((h, w), bool)
    ys, xs = np.nonzero(F)
    if not len(ys):
        return out
    orient = Orientation(F, pixel, RADIUS, normals)
    nx, ny, coh = orient.at(ys, xs)
    keep = coh >= MIN_COHERENCE
    ys, xs, nx, ny = ys[keep], xs[keep], nx[keep], ny[keep]
    if not len(ys):
        return out
    smax = int(np.ceil(max_wall / pixel)) + 3
    cos_tol = np.cos(np.radians(MAX_ANGLE))
    fn = [nx, ny]
    runs = {}
    gap_img = {}
    for sgn in (1, -1):
        ex, hit, wit = _walk(F, ys, xs, sgn * fn[0], sgn * fn[1], free, smax)
        hx = np.clip(np.rint(xs + np.maximum(hit, 0) * sgn * fn[0]).astype(np.int32), 0, w - 1)
        hy = np.clip(np.rint(ys + np.maximum(hit, 0) * sgn * fn[1]).astype(np.int32), 0, h - 1)
        gap = np.where(hit > 0, hit - ex, 1 << 20)
        runs[sgn] = (ex, hit, wit, hx, hy, gap)
        gap_img[sgn] = np.full((h, w), 1 << 20, np.int32)
        gap_img[sgn][ys, xs] = gap
    dsum = np.zeros((h, w, 2), np.float32)
    for sgn in (1, -1):
        ex, hit, wit, hx, hy, gap = runs[sgn]
        qx, qy, qcoh = orient.at(hy, hx)
        dot = fn[0] * qx + fn[1] * qy
        ok = (hit > 0) & (np.abs(dot) >= cos_tol) & (qcoh >= MIN_COHERENCE)
        # the gap beyond each face: ours on the other side, the partner's beyond it
        beyond_q = np.where(dot >= 0, gap_img[sgn][hy, hx], gap_img[-sgn][hy, hx])
        ok &= (gap <= max_wall / pixel) & (gap < runs[-sgn][5]) & (gap < beyond_q)
        ok &= (wit <= WITNESS_SHARE * np.maximum(gap, 1)) | (gap * pixel < FREE_MIN_WIDTH)
        ok &= _agree(ys, xs, fn, ok, gap, h, w)
        _draw(dsum, ys[ok], xs[ok], sgn * fn[0][ok], sgn * fn[1][ok], ex[ok], hit[ok])
    strokes = (dsum[..., 0] != 0) | (dsum[..., 1] != 0)
    strokes = cv2.morphologyEx(strokes.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
    return _elongated(strokes & ~F, dsum)


def _agree(ys, xs, fn, ok, gap, h, w):
    """Strokes whose neighbours along the face hold strokes of about the same length."""
    G = np.zeros((h, w), np.int32)
    G[ys[ok], xs[ok]] = gap[ok]
    tx, ty = -fn[1], fn[0]
    agree = np.zeros(len(ys), np.int32)
    tol = np.maximum(2, 0.2 * gap)
    for t in (-4, -2, 2, 4):
        qx = np.rint(xs + t * tx).astype(np.int32)
        qy = np.rint(ys + t * ty).astype(np.int32)
        best = np.zeros(len(ys), bool)
        for ox, oy in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
            gq = G[np.clip(qy + oy, 0, h - 1), np.clip(qx + ox, 0, w - 1)]
            best |= (gq > 0) & (np.abs(gq - gap) <= tol)
        agree += best
    return agree >= AGREE


def _draw(dsum, ys, xs, dx, dy, ex, hit):
    """Mark the strokes' pixels with the doubled angle of their direction."""
    h, w = dsum.shape[:2]
    c2, s2 = dx * dx - dy * dy, 2 * dx * dy
    steps = hit - ex
    for t in range(int(steps.max()) if len(steps) else 0):
        sel = np.flatnonzero(t < steps)
        st = ex[sel] + t
        px = np.clip(np.rint(xs[sel] + st * dx[sel]).astype(np.int32), 0, w - 1)
        py = np.clip(np.rint(ys[sel] + st * dy[sel]).astype(np.int32), 0, h - 1)
        dsum[py, px, 0] = c2[sel] + 1e-3 * (c2[sel] == 0)
        dsum[py, px, 1] = s2[sel]


def _elongated(strokes, dsum):
    """Stroke regions longer along the faces than across them."""
    n, lab = cv2.connectedComponents(strokes.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return strokes
    ys, xs = np.nonzero(lab)
    L = lab[ys, xs]
    cnt = np.maximum(np.bincount(L, minlength=n).astype(np.float64), 1)
    ang = 0.5 * np.arctan2(np.bincount(L, dsum[ys, xs, 1], minlength=n),
                           np.bincount(L, dsum[ys, xs, 0], minlength=n))
    dx = xs - (np.bincount(L, xs, minlength=n) / cnt)[L]
    dy = ys - (np.bincount(L, ys, minlength=n) / cnt)[L]
    cn, sn = np.cos(ang)[L], np.sin(ang)[L]
    across = np.bincount(L, (dx * cn + dy * sn) ** 2, minlength=n) / cnt
    along = np.bincount(L, (-dx * sn + dy * cn) ** 2, minlength=n) / cnt
    keep = along >= MIN_ELONGATION ** 2 * np.maximum(across, 0.25)
    keep[0] = False
    return keep[lab]


def hidden_faces(solid: np.ndarray, clutter: np.ndarray, free: Optional[np.ndarray], pixel: float,
                 max_wall: float, reach: float, normals: Optional[PixelNormals] = None) -> np.ndarray:
    """The cores of walls whose face on one side is hidden behind clutter in the slab (a
    cupboard, a bookcase, a parked car against the wall): stroke pixels.

    Where a cupboard stands against a wall, the slab holds the wall's other face as a
    single line and the cupboard, but not the face between them.  The wall's thickness is
    known where both faces were seen: ``solid`` (the fabric and the cavities found so far)
    runs across the wall from the line for that thickness.  A one-pixel line on a straight
    face (coherence at least ``MIN_COHERENCE``) with clutter on one side within ``max_wall``
    takes the thickness the solid has across it on that side at the nearest places along
    the line where it is thicker, within ``reach`` metres, on *both* sides (a hidden stretch
    between two seen ones, or one that ends at a wall across: a run there at least as long),
    and is drawn that thick — through pixels where no free space was seen only.  The line's
    orientation comes from the points' ``normals`` where they have them.
    """
    F = solid > 0
    C = clutter > 0
    out = np.zeros(F.shape, bool)
    if not C.any():
        return out
    wmax = int(np.ceil(max_wall / pixel))
    near_c = cv2.distanceTransform((~C).view(np.uint8), cv2.DIST_L2, 5) <= wmax
    ys, xs = np.nonzero(F & (cv2.erode(F.view(np.uint8), np.ones((3, 3), np.uint8)) == 0) & near_c)
    if not len(ys):
        return out
    nx, ny, coh = Orientation(F, pixel, RADIUS, normals).at(ys, xs)
    keep = coh >= MIN_COHERENCE
    ys, xs, nx, ny = ys[keep], xs[keep], nx[keep], ny[keep]
    walk = _Walk(F, wmax)
    ks = np.arange(2, max(2, int(round(reach / pixel))) + 1, 2)
    for sgn in (1.0, -1.0):
        dx, dy = sgn * nx, sgn * ny
        # the hidden side: nothing solid right across, clutter within max_wall
        cand = (walk.run(xs, ys, dx, dy) == 0) & walk.meets(C, xs, ys, dx, dy)
        idx = np.flatnonzero(cand)
        if not len(idx):
            continue
        thick = _thickness_along(walk, xs[idx], ys[idx], dx[idx], dy[idx], ks)
        good = np.isfinite(thick) & (thick <= wmax)
        idx, thick = idx[good], thick[good].astype(np.int64)
        if len(idx):
            walk.draw(out, xs[idx], ys[idx], dx[idx], dy[idx], thick, free)
    out = cv2.morphologyEx(out.view(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
    return out & ~F & (~free if free is not None else True)


class _Walk:
    """Steps of 1 to ``wmax + 1`` pixels from pixels along directions, on ``solid``."""

    def __init__(self, solid: np.ndarray, wmax: int):
        self.F, self.steps = solid, np.arange(1, wmax + 2)
        self.h, self.w = solid.shape

    def _at(self, px, py, dx, dy):
        qx = np.rint(px[..., None] + self.steps * dx[..., None]).astype(np.int64)
        qy = np.rint(py[..., None] + self.steps * dy[..., None]).astype(np.int64)
        return qx, qy, (qx >= 0) & (qx < self.w) & (qy >= 0) & (qy < self.h)

    def _look(self, img, px, py, dx, dy):
        qx, qy, ok = self._at(px, py, dx, dy)
        on = np.zeros(qx.shape, bool)
        on[ok] = img[qy[ok], qx[ok]]
        return on

    def run(self, px, py, dx, dy):
        """Solid pixels in a row from (px, py) along (dx, dy)."""
        on = self._look(self.F, px, py, dx, dy)
        return np.argmin(np.concatenate([on, np.zeros(on.shape[:-1] + (1,), bool)], axis=-1), axis=-1)

    def meets(self, img, px, py, dx, dy):
        """Does the walk cross a pixel of ``img``?"""
        return self._look(img, px, py, dx, dy).any(axis=-1)

    def draw(self, out, px, py, dx, dy, length, free):
        """Strokes of ``length`` steps into ``out``, those crossing no ``free`` pixel."""
        qx, qy, ok = self._at(px, py, dx, dy)
        use = ok & (self.steps[None, :] <= length[:, None])
        if free is not None:
            crossed = np.zeros(use.shape, bool)
            crossed[use] = free[qy[use], qx[use]]
            use &= ~crossed.any(axis=1)[:, None]
        out[qy[use], qx[use]] = True


def _thickness_along(walk: _Walk, xs, ys, dx, dy, ks) -> np.ndarray:
    """Per pixel: the solid's run across (along (dx, dy)) at the nearest place along the line
    (steps ``ks``, each way) where it is 3 pixels or more; the smaller of the two ways, or
    inf where either way finds none."""
    tx, ty = -dy, dx
    thick = np.full(len(xs), np.inf)
    both = np.ones(len(xs), bool)
    for along in (1.0, -1.0):
        px = xs[:, None] + along * ks[None, :] * tx[:, None]
        py = ys[:, None] + along * ks[None, :] * ty[:, None]
        r = walk.run(px, py, np.broadcast_to(dx[:, None], px.shape), np.broadcast_to(dy[:, None], px.shape))
        seen = r >= 3
        found = seen.any(axis=1)
        both &= found
        thick = np.minimum(thick, np.where(found, r[np.arange(len(xs)), np.argmax(seen, axis=1)], np.inf))
    return np.where(both, thick, np.inf)
