"""Synthetic heritage ruins with exact ground truth.

:func:`build_ruin` makes a deterministic (seeded) ruin of a small
Romanesque-like complex as an exact CSG solid:

    solid = (walls ∪ partitions ∪ apse ∪ buttresses ∪ piers ∪ columns − openings)
            ∪ earth below the terrain (inside the site rectangle)

:meth:`Ruin.section_truth` rasterises that solid on any section plane (a pixel
is solid when its centre on the plane lies inside the solid), and
:func:`scan` turns the ruin into a point cloud the way a scanner sees it:
every exposed surface of the solid, and only those, sampled on a jittered
grid, with range noise, per-face density changes, occlusion holes and
vegetation that is *not* part of the solid.  Wall interiors are never sampled,
so every wall is a cavity between its two scanned faces.

Coordinates are small local metres (the cloud's shift is zero).  See
``docs/synthetic.md`` for the layout, the variants and the known limits.
Pure NumPy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame, make_frame

__all__ = ["Box", "Cylinder", "Sector", "Ruin", "build_ruin", "ScanSpec", "VARIANTS",
           "scan", "sample_ruin", "write_cloud", "LABEL_GROUND", "LABEL_STRUCTURE",
           "LABEL_VEGETATION"]

LABEL_GROUND, LABEL_STRUCTURE, LABEL_VEGETATION = 0, 1, 2

#: offset of the two probes of the exposed-surface test (m)
SURFACE_EPS = 1.0e-3
#: grid cells per tile side when a face is sampled (bounds memory per step)
TILE_CELLS = 128
#: jitter of a grid sample inside its cell, as a fraction of the cell
JITTER = 0.4
#: side of the terrain patches that get their own density factor (m)
TERRAIN_PATCH = 4.0
#: points per block when ``inside`` is evaluated on many points
INSIDE_CHUNK = 1 << 20
#: clearances the suggested sections keep (m): from faces parallel to the
#: plane, from other exposed planar faces crossing it (wall-top steps), and
#: from piers (a cut through the middle of a 0.6 m pier is 0.3 m from its faces)
CLEAR_PARALLEL = 0.4
CLEAR_STEP = 0.3
CLEAR_PIER = 0.28
#: a slanted face counts as parallel to the plane within 30°
PARALLEL_COS = math.cos(math.radians(30.0))
#: numerical slack of the clearance checks (cuts through a 0.8 m window's
#: centre are exactly 0.4 m from its jambs)
CLEAR_TOL = 1e-6

# fixed architectural dimensions (m); they do not scale with ``size``
DOOR_HEAD = 2.2
DOOR_WIDTH = (1.0, 1.4)
WINDOW_WIDTH = 0.8
WINDOW_SILL = 1.4
WINDOW_HEAD = (2.6, 2.8)
OUTER_WALL = (0.8, 1.0)
PARTITION = (0.5, 0.6)
MIN_ROOM = 2.5
TOP_RANGE = (2.5, 6.0)
PARTITION_TOP = (2.5, 4.5)
SEGMENT_LENGTH = (1.0, 3.0)
COLUMN_RADIUS = (0.2, 0.3)
COLUMN_HEIGHT = (3.0, 4.0)
PIER_SIDE = 0.6
PIER_HEIGHT = (2.5, 4.0)
BUTTRESS_HALF = 0.6


# ---------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------

class Box:
    """Axis-aligned box ``lo <= p <= hi`` (closed).

    ``through`` (openings only) is the axis the opening passes through its
    wall; the two faces across that axis lie outside the wall and are never
    part of the solid's boundary.  ``run`` (wall segments only) is the axis
    the wall runs along (its thickness is across the other horizontal axis).
    """

    def __init__(self, lo, hi, kind: str, name: str = "", through: Optional[int] = None,
                 run: Optional[int] = None):
        self.lo = np.asarray(lo, dtype=np.float64).reshape(3).copy()
        self.hi = np.asarray(hi, dtype=np.float64).reshape(3).copy()
        if np.any(self.hi <= self.lo):
            raise ValueError(f"degenerate box {name}: {self.lo} {self.hi}")
        self.kind, self.name, self.through, self.run = kind, name, through, run

    @property
    def top(self) -> float:
        return float(self.hi[2])

    def bbox(self):
        return self.lo, self.hi

    def contains(self, x, y, z) -> np.ndarray:
        lo, hi = self.lo, self.hi
        m = (x >= lo[0]) & (x <= hi[0])
        m &= (y >= lo[1]) & (y <= hi[1])
        m &= (z >= lo[2]) & (z <= hi[2])
        return m

    def plan_area(self) -> float:
        return float((self.hi[0] - self.lo[0]) * (self.hi[1] - self.lo[1]))

    def faces(self, zclip: float) -> List["_Face"]:
        out = []
        lo, hi = self.lo, self.hi
        for k in range(3):
            if self.through is not None and k == self.through:
                continue
            for side, val in ((-1.0, lo[k]), (1.0, hi[k])):
                n = np.zeros(3)
                n[k] = side
                if k == 2:
                    if side < 0 and val < zclip:
                        continue  # buried bottom
                    o = np.array([lo[0], lo[1], val])
                    out.append(_RectFace(o, np.array([1.0, 0, 0]), hi[0] - lo[0],
                                         np.array([0, 1.0, 0]), hi[1] - lo[1], n))
                else:
                    z0 = max(lo[2], zclip)
                    if hi[2] <= z0:
                        continue
                    a = 1 - k  # the other horizontal axis
                    o = np.zeros(3)
                    o[k] = val
                    o[a] = lo[a]
                    o[2] = z0
                    av = np.zeros(3)
                    av[a] = 1.0
                    out.append(_RectFace(o, av, hi[a] - lo[a], np.array([0, 0, 1.0]), hi[2] - z0, n))
        return out

    def __repr__(self):
        return (f"Box({self.kind} {self.name!r} x {self.lo[0]:.2f}..{self.hi[0]:.2f} "
                f"y {self.lo[1]:.2f}..{self.hi[1]:.2f} z {self.lo[2]:.2f}..{self.hi[2]:.2f})")


class Cylinder:
    """Vertical round column: ``(x-cx)² + (y-cy)² <= r²``, ``z0 <= z <= z1``."""

    def __init__(self, cx, cy, r, z0, z1, kind="column", name=""):
        self.cx, self.cy, self.r, self.z0, self.z1 = map(float, (cx, cy, r, z0, z1))
        self.kind, self.name = kind, name

    @property
    def top(self) -> float:
        return self.z1

    def bbox(self):
        return (np.array([self.cx - self.r, self.cy - self.r, self.z0]),
                np.array([self.cx + self.r, self.cy + self.r, self.z1]))

    def contains(self, x, y, z) -> np.ndarray:
        dx = x - self.cx
        dy = y - self.cy
        m = (dx * dx + dy * dy) <= self.r * self.r
        m &= (z >= self.z0) & (z <= self.z1)
        return m

    def plan_area(self) -> float:
        return math.pi * self.r ** 2

    def faces(self, zclip: float) -> List["_Face"]:
        z0 = max(self.z0, zclip)
        return [_CylFace(self.cx, self.cy, self.r, 0.0, 2 * math.pi, z0, self.z1),
                _PolarFace(self.cx, self.cy, 0.0, self.r, 0.0, 2 * math.pi, self.z1, full=True)]

    def __repr__(self):
        return f"Cylinder({self.name!r} c=({self.cx:.2f},{self.cy:.2f}) r={self.r:.2f} top={self.z1:.2f})"


class Sector:
    """Piece of a vertical annulus (the apse wall): ``r0 <= r <= r1``,
    ``a0 <= atan2(y-cy, x-cx) <= a1`` (radians, within [-pi, pi]), ``z0 <= z <= z1``."""

    def __init__(self, cx, cy, r0, r1, a0, a1, z0, z1, kind="apse", name=""):
        self.cx, self.cy, self.r0, self.r1 = map(float, (cx, cy, r0, r1))
        self.a0, self.a1, self.z0, self.z1 = map(float, (a0, a1, z0, z1))
        self.kind, self.name = kind, name

    @property
    def top(self) -> float:
        return self.z1

    def _extreme_angles(self):
        angs = [self.a0, self.a1]
        for a in (-math.pi, -math.pi / 2, 0.0, math.pi / 2, math.pi):
            if self.a0 < a < self.a1:
                angs.append(a)
        return np.array(angs)

    def bbox(self):
        a = self._extreme_angles()
        xs = self.cx + np.outer([self.r0, self.r1], np.cos(a))
        ys = self.cy + np.outer([self.r0, self.r1], np.sin(a))
        return (np.array([xs.min(), ys.min(), self.z0]), np.array([xs.max(), ys.max(), self.z1]))

    def contains(self, x, y, z) -> np.ndarray:
        dx = x - self.cx
        dy = y - self.cy
        r2 = dx * dx + dy * dy
        m = (r2 >= self.r0 * self.r0) & (r2 <= self.r1 * self.r1)
        m &= (z >= self.z0) & (z <= self.z1)
        if m.any():
            idx = np.flatnonzero(m)
            ang = np.arctan2(dy[idx], dx[idx])
            m[idx] = (ang >= self.a0) & (ang <= self.a1)
        return m

    def plan_area(self) -> float:
        return 0.5 * (self.a1 - self.a0) * (self.r1 ** 2 - self.r0 ** 2)

    def end_face(self, a):
        """(origin, radial unit vector) of the end face at angle ``a``."""
        d = np.array([math.cos(a), math.sin(a), 0.0])
        return np.array([self.cx, self.cy, 0.0]) + self.r0 * d, d

    def faces(self, zclip: float) -> List["_Face"]:
        z0 = max(self.z0, zclip)
        out = [_CylFace(self.cx, self.cy, self.r0, self.a0, self.a1, z0, self.z1),
               _CylFace(self.cx, self.cy, self.r1, self.a0, self.a1, z0, self.z1),
               _PolarFace(self.cx, self.cy, self.r0, self.r1, self.a0, self.a1, self.z1)]
        for a in (self.a0, self.a1):
            o, d = self.end_face(a)
            o[2] = z0
            n = np.array([-math.sin(a), math.cos(a), 0.0])
            out.append(_RectFace(o, d, self.r1 - self.r0, np.array([0, 0, 1.0]), self.z1 - z0, n))
        return out

    def __repr__(self):
        return (f"Sector({self.name!r} r {self.r0:.2f}..{self.r1:.2f} "
                f"a {math.degrees(self.a0):.1f}..{math.degrees(self.a1):.1f} top={self.z1:.2f})")


Primitive = Union[Box, Cylinder, Sector]


# ---------------------------------------------------------------------------
# faces and their stratified jittered-grid sampling
# ---------------------------------------------------------------------------

def _ncells(length: float, step: float, rng) -> int:
    """Cells along ``length``: floor(L/s + U) keeps the expected density exact."""
    return int(math.floor(length / step + rng.random()))


def _grid_tiles(La, Lb, s, rng):
    """Yield (ua, ub, cell_area) of a jittered grid on [0, La] x [0, Lb], tile by tile."""
    na, nb = _ncells(La, s, rng), _ncells(Lb, s, rng)
    if na <= 0 or nb <= 0:
        return
    ca, cb = La / na, Lb / nb
    for i0 in range(0, na, TILE_CELLS):
        ia = np.arange(i0, min(na, i0 + TILE_CELLS), dtype=np.float64)
        for j0 in range(0, nb, TILE_CELLS):
            jb = np.arange(j0, min(nb, j0 + TILE_CELLS), dtype=np.float64)
            I, J = np.meshgrid(ia, jb, indexing="ij")
            m = I.size
            ua = (I.ravel() + 0.5 + JITTER * (rng.random(m) - 0.5)) * ca
            ub = (J.ravel() + 0.5 + JITTER * (rng.random(m) - 0.5)) * cb
            yield ua, ub, ca * cb


class _Face:
    label = LABEL_STRUCTURE

    def tiles(self, s, rng) -> Iterator[Tuple[np.ndarray, np.ndarray, float]]:  # pragma: no cover
        raise NotImplementedError


class _RectFace(_Face):
    def __init__(self, o, a, La, b, Lb, n):
        self.o, self.a, self.La, self.b, self.Lb = np.asarray(o, float), np.asarray(a, float), \
            float(La), np.asarray(b, float), float(Lb)
        self.n = np.asarray(n, float)

    def tiles(self, s, rng):
        for ua, ub, w in _grid_tiles(self.La, self.Lb, s, rng):
            p = self.o + ua[:, None] * self.a + ub[:, None] * self.b
            yield p, np.broadcast_to(self.n, p.shape), w


class _CylFace(_Face):
    def __init__(self, cx, cy, r, a0, a1, z0, z1):
        self.cx, self.cy, self.r, self.a0, self.a1, self.z0, self.z1 = cx, cy, r, a0, a1, z0, z1

    def tiles(self, s, rng):
        if self.z1 <= self.z0:
            return
        for ua, ub, w in _grid_tiles(self.r * (self.a1 - self.a0), self.z1 - self.z0, s, rng):
            ang = self.a0 + ua / self.r
            c, sn = np.cos(ang), np.sin(ang)
            p = np.column_stack([self.cx + self.r * c, self.cy + self.r * sn, self.z0 + ub])
            n = np.column_stack([c, sn, np.zeros_like(c)])
            yield p, n, w


class _PolarFace(_Face):
    """Horizontal disc / annular-sector top (normal +z), sampled on its bbox grid."""

    def __init__(self, cx, cy, r0, r1, a0, a1, z, full=False):
        self.cx, self.cy, self.r0, self.r1, self.a0, self.a1, self.z = cx, cy, r0, r1, a0, a1, z
        self.full = full

    def tiles(self, s, rng):
        if self.full:
            x0, y0, x1, y1 = self.cx - self.r1, self.cy - self.r1, self.cx + self.r1, self.cy + self.r1
        else:
            lo, hi = Sector(self.cx, self.cy, self.r0, self.r1, self.a0, self.a1, 0, 1).bbox()
            x0, y0, x1, y1 = lo[0], lo[1], hi[0], hi[1]
        for ua, ub, w in _grid_tiles(x1 - x0, y1 - y0, s, rng):
            x, y = x0 + ua, y0 + ub
            dx, dy = x - self.cx, y - self.cy
            r2 = dx * dx + dy * dy
            m = (r2 >= self.r0 ** 2) & (r2 <= self.r1 ** 2)
            if not self.full:
                ang = np.arctan2(dy, dx)
                m &= (ang >= self.a0) & (ang <= self.a1)
            if not m.any():
                continue
            p = np.column_stack([x[m], y[m], np.full(int(m.sum()), self.z)])
            yield p, np.broadcast_to(np.array([0, 0, 1.0]), p.shape), w


class _TerrainFace(_Face):
    label = LABEL_GROUND

    def __init__(self, ruin, x0, y0, x1, y1):
        self.ruin, self.x0, self.y0, self.x1, self.y1 = ruin, x0, y0, x1, y1

    def tiles(self, s, rng):
        for ua, ub, w in _grid_tiles(self.x1 - self.x0, self.y1 - self.y0, s, rng):
            x, y = self.x0 + ua, self.y0 + ub
            z = self.ruin.terrain(x, y)
            gx, gy = self.ruin.terrain_gradient(x, y)
            n = np.column_stack([-gx, -gy, np.ones_like(gx)])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            yield np.column_stack([x, y, z]), n, w


# ---------------------------------------------------------------------------
# the ruin
# ---------------------------------------------------------------------------

@dataclass
class _Terrain:
    grad: np.ndarray            # planar slope (dz/dx, dz/dy)
    centre: np.ndarray          # where the planar part is zero
    waves: np.ndarray           # (K, 4): amplitude, kx, ky, phase

    def __call__(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = self.grad[0] * (x - self.centre[0]) + self.grad[1] * (y - self.centre[1])
        for A, kx, ky, ph in self.waves:
            z = z + A * np.cos(kx * x + ky * y + ph)
        return z

    def gradient(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        gx = np.full(x.shape, self.grad[0])
        gy = np.full(x.shape, self.grad[1])
        for A, kx, ky, ph in self.waves:
            s = -A * np.sin(kx * x + ky * y + ph)
            gx = gx + s * kx
            gy = gy + s * ky
        return gx, gy


class Ruin:
    """An exact CSG solid plus its terrain.  Build one with :func:`build_ruin`.

    Attributes: ``solids`` (positive primitives), ``openings`` (subtracted
    boxes), typed views ``walls`` (outer wall segments), ``partitions``,
    ``apse`` (sectors), ``buttresses``, ``piers``, ``columns``, ``doors``,
    ``windows``; ``site`` = (xmin, ymin, xmax, ymax) and ``bounds`` =
    (xmin, ymin, zmin, xmax, ymax, zmax); ``layout`` holds the key
    coordinates of the plan (building, rooms, courtyard, apse).
    """

    def __init__(self, seed, size, site, terrain: _Terrain, solids, openings, layout, cuts):
        self.seed, self.size = int(seed), float(size)
        self.site = tuple(float(v) for v in site)
        self._terrain = terrain
        self.solids: List[Primitive] = list(solids)
        self.openings: List[Box] = list(openings)
        self.layout: Dict[str, float] = dict(layout)
        self._cuts = list(cuts)
        self._sections = None
        by = lambda kinds, seq: [p for p in seq if p.kind in kinds]
        self.walls = by(("wall",), self.solids)
        self.partitions = by(("partition",), self.solids)
        self.apse = by(("apse",), self.solids)
        self.buttresses = by(("buttress",), self.solids)
        self.piers = by(("pier",), self.solids)
        self.columns = by(("column",), self.solids)
        self.doors = by(("door",), self.openings)
        self.windows = by(("window",), self.openings)
        self._slo = np.array([p.bbox()[0] for p in self.solids]).reshape(-1, 3)
        self._shi = np.array([p.bbox()[1] for p in self.solids]).reshape(-1, 3)
        self._olo = np.array([p.lo for p in self.openings]).reshape(-1, 3)
        self._ohi = np.array([p.hi for p in self.openings]).reshape(-1, 3)
        # terrain range over the site (planar extremes at the corners ± waves)
        x0, y0, x1, y1 = self.site
        cx, cy = np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1])
        corners = terrain.grad[0] * (cx - terrain.centre[0]) + terrain.grad[1] * (cy - terrain.centre[1])
        amp = float(np.abs(terrain.waves[:, 0]).sum())
        self.terrain_min = float(corners.min() - amp)
        self.terrain_max = float(corners.max() + amp)
        self.base = float(layout["base"])
        zmax = max(p.top for p in self.solids)
        self.bounds = (x0, y0, self.base, x1, y1, float(zmax))

    # -- terrain ----------------------------------------------------------------
    def terrain(self, x, y) -> np.ndarray:
        """Height of the ground at (x, y)."""
        return self._terrain(x, y)

    def terrain_gradient(self, x, y):
        return self._terrain.gradient(x, y)

    # -- point membership --------------------------------------------------------
    def _earth(self, x, y, z) -> np.ndarray:
        x0, y0, x1, y1 = self.site
        m = (z < self.terrain_max) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if m.any():
            idx = np.flatnonzero(m)
            m[idx] = z[idx] < self._terrain(x[idx], y[idx])
        return m

    def _candidates(self, lo, hi):
        """Indices of solids and openings whose boxes overlap [lo, hi]."""
        s = np.flatnonzero(np.all(self._slo <= hi, axis=1) & np.all(self._shi >= lo, axis=1))
        if len(self._olo):
            o = np.flatnonzero(np.all(self._olo <= hi, axis=1) & np.all(self._ohi >= lo, axis=1))
        else:
            o = np.zeros(0, dtype=np.int64)
        return s, o

    def _inside_direct(self, x, y, z, sidx, oidx, earth=True) -> np.ndarray:
        res = np.zeros(len(x), dtype=bool)
        for i in sidx:
            res |= self.solids[i].contains(x, y, z)
        if len(oidx) and res.any():
            sel = np.flatnonzero(res)
            xs, ys, zs = x[sel], y[sel], z[sel]
            neg = np.zeros(len(sel), dtype=bool)
            for j in oidx:
                neg |= self.openings[j].contains(xs, ys, zs)
            res[sel[neg]] = False
        if earth:
            res |= self._earth(x, y, z)
        return res

    def _inside_sorted(self, x, y, z, sidx, oidx) -> np.ndarray:
        """Membership of many points: sorted by x, each primitive tests only
        the points inside its x range."""
        order = np.argsort(x, kind="stable")
        xs, ys, zs = x[order], y[order], z[order]
        pos = np.zeros(len(x), dtype=bool)
        for i in sidx:
            a = np.searchsorted(xs, self._slo[i, 0], side="left")
            b = np.searchsorted(xs, self._shi[i, 0], side="right")
            if b > a:
                pos[a:b] |= self.solids[i].contains(xs[a:b], ys[a:b], zs[a:b])
        if pos.any():
            for j in oidx:
                a = np.searchsorted(xs, self._olo[j, 0], side="left")
                b = np.searchsorted(xs, self._ohi[j, 0], side="right")
                if b > a:
                    seg = pos[a:b]
                    if seg.any():
                        seg &= ~self.openings[j].contains(xs[a:b], ys[a:b], zs[a:b])
        res = np.empty(len(x), dtype=bool)
        res[order] = pos
        res |= self._earth(x, y, z)
        return res

    def _inside_cols(self, x, y, z) -> np.ndarray:
        """Membership of finite float64 columns (one block)."""
        if len(x) == 0:
            return np.zeros(0, dtype=bool)
        lo = np.array([x.min(), y.min(), z.min()])
        hi = np.array([x.max(), y.max(), z.max()])
        sidx, oidx = self._candidates(lo, hi)
        if len(x) < 4096:
            return self._inside_direct(x, y, z, sidx, oidx)
        return self._inside_sorted(x, y, z, sidx, oidx)

    def inside(self, xyz) -> np.ndarray:
        """Bool (N,): which points (float64 (N, 3) world coordinates) lie in the solid.

        NaN/inf points are outside."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(xyz), dtype=bool)
        for s in range(0, len(xyz), INSIDE_CHUNK):
            blk = xyz[s:s + INSIDE_CHUNK]
            fin = np.isfinite(blk).all(axis=1)
            if fin.all():
                out[s:s + len(blk)] = self._inside_cols(blk[:, 0], blk[:, 1], blk[:, 2])
            elif fin.any():
                idx = np.flatnonzero(fin)
                b = blk[idx]
                out[s + idx] = self._inside_cols(b[:, 0], b[:, 1], b[:, 2])
        return out

    def _surface_test(self, p, n):
        """Keep mask and flip mask of samples ``p`` with normals ``n``: kept where
        exactly one of p ± eps·n is inside; flipped where the +n probe is inside."""
        e = SURFACE_EPS
        lo = p.min(axis=0) - 2 * e
        hi = p.max(axis=0) + 2 * e
        sidx, oidx = self._candidates(lo, hi)
        earth = lo[2] < self.terrain_max
        pm = p - e * n
        pp = p + e * n
        a = self._inside_direct(pm[:, 0], pm[:, 1], pm[:, 2], sidx, oidx, earth)
        b = self._inside_direct(pp[:, 0], pp[:, 1], pp[:, 2], sidx, oidx, earth)
        return a ^ b, b

    # -- ground truth --------------------------------------------------------------
    def section_truth(self, plane: Plane, frame: Frame) -> np.ndarray:
        """uint8 (height, width) image, 255 where the pixel centre on ``plane`` is solid."""
        out = np.zeros(frame.shape, dtype=np.uint8)
        H, W = frame.shape
        uc = frame.u0 + (np.arange(W) + 0.5) * frame.pixel
        rows = max(1, INSIDE_CHUNK // max(W, 1))
        o, pu, pv = plane.origin, plane.u, plane.v
        for r0 in range(0, H, rows):
            r1 = min(H, r0 + rows)
            vc = frame.v0 - (np.arange(r0, r1) + 0.5) * frame.pixel
            cols = []
            for k in range(3):
                c = (o[k] + vc[:, None] * pv[k]) + uc[None, :] * pu[k]
                cols.append(c.ravel())
            out[r0:r1] = self._inside_cols(*cols).reshape(r1 - r0, W).view(np.uint8) * np.uint8(255)
        return out

    def frame_for(self, plane: Plane, pixel: float = 0.02, margin: float = 0.5) -> Frame:
        """A frame covering the site's bounds seen on ``plane`` (plus ``margin``)."""
        x0, y0, z0, x1, y1, z1 = self.bounds
        corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])
        u, v, _ = plane.project(corners)
        return make_frame(u, v, pixel, bounds=(u.min() - margin, v.min() - margin,
                                               u.max() + margin, v.max() + margin), force=True)

    # -- suggested sections ------------------------------------------------------------
    def cut_clearance(self, axis: int, value: float) -> float:
        """Worst margin (m) of an axis cut against the clearance rules; >= 0 is fine.

        Rules: faces parallel to the plane stay >= 0.4 m away (piers 0.28 m);
        planar faces crossing the plane at a slant (apse steps) >= 0.3 m from it
        (0.4 m when within 30° of parallel); a column is cut through its middle
        third or cleared by 0.25 m; the apse's curved faces are not cut within
        0.3 m of tangency.  Buried horizontal faces are ignored.
        """
        c = float(value)
        m = [np.inf]
        for p in self.solids + self.openings:
            if isinstance(p, Box):
                if p.through is not None and axis == p.through:
                    continue
                thr = CLEAR_PIER if p.kind == "pier" else CLEAR_PARALLEL
                for side in (p.lo[axis], p.hi[axis]):
                    if axis == 2 and side < self.terrain_max:
                        continue
                    m.append(abs(c - side) - thr)
            elif isinstance(p, Cylinder):
                if axis == 2:
                    m.append(abs(c - p.z1) - CLEAR_PARALLEL)
                else:
                    d = abs(c - (p.cx if axis == 0 else p.cy))
                    m.append(max(p.r / 3.0 - d, d - (p.r + 0.25)))
            else:  # Sector
                if axis == 2:
                    m.append(abs(c - p.z1) - CLEAR_PARALLEL)
                    continue
                for a in (p.a0, p.a1):
                    o, d = p.end_face(a)
                    lo_k, hi_k = sorted((o[axis], o[axis] + (p.r1 - p.r0) * d[axis]))
                    dist = max(lo_k - c, c - hi_k, 0.0)
                    n_k = abs(-math.sin(a) if axis == 0 else math.cos(a))
                    m.append(dist - (CLEAR_PARALLEL if n_k > PARALLEL_COS else CLEAR_STEP))
                for a, sgn in ((0.0, 1), (math.pi, -1), (math.pi / 2, 1), (-math.pi / 2, -1)):
                    if not (p.a0 < a < p.a1):
                        continue
                    if (axis == 0) != (a in (0.0, math.pi)):
                        continue
                    centre = p.cx if axis == 0 else p.cy
                    for r in (p.r0, p.r1):
                        m.append(abs(c - (centre + sgn * r)) - CLEAR_STEP)
        return float(min(m))

    def _best_cut(self, axis, target, window):
        offs = np.arange(0.0, window + 1e-9, 0.005)
        offs = np.concatenate([[0.0], np.ravel(np.column_stack([offs[1:], -offs[1:]]))])
        best, best_m = target, -np.inf
        for o in offs:
            c = target + o
            mg = self.cut_clearance(axis, c)
            if mg >= -CLEAR_TOL:
                return float(c), mg
            if mg > best_m:
                best, best_m = c, mg
        return float(best), best_m

    def suggested_sections(self) -> List[Tuple[str, Plane]]:
        """[(name, Plane)]: two plan cuts and front/side cuts through rooms, doors,
        windows, the apse, the courtyard and the portico; each satisfies
        :meth:`cut_clearance` (searched near a designed position)."""
        if self._sections is None:
            out = []
            for name, axis, target, window in self._cuts:
                c, _ = self._best_cut(axis, target, window)
                out.append((name, Plane.axis("xyz"[axis], c)))
            self._sections = out
        return list(self._sections)

    # -- scanning support ------------------------------------------------------------------
    def scan_faces(self) -> List[_Face]:
        """Every candidate surface: primitives' faces (unburied parts) and terrain patches."""
        zclip = self.terrain_min - 0.01
        faces: List[_Face] = []
        for p in self.solids:
            faces += p.faces(zclip)
        for o in self.openings:
            faces += o.faces(zclip)
        x0, y0, x1, y1 = self.site
        nx = max(1, int(round((x1 - x0) / TERRAIN_PATCH)))
        ny = max(1, int(round((y1 - y0) / TERRAIN_PATCH)))
        xs = np.linspace(x0, x1, nx + 1)
        ys = np.linspace(y0, y1, ny + 1)
        for i in range(nx):
            for j in range(ny):
                faces.append(_TerrainFace(self, xs[i], ys[j], xs[i + 1], ys[j + 1]))
        return faces

    def describe(self) -> dict:
        return {"seed": self.seed, "size": self.size, "site": self.site, "bounds": self.bounds,
                "walls": len(self.walls), "partitions": len(self.partitions),
                "apse_sectors": len(self.apse), "buttresses": len(self.buttresses),
                "piers": len(self.piers), "columns": len(self.columns),
                "doors": len(self.doors), "windows": len(self.windows)}


# ---------------------------------------------------------------------------
# layout
# ---------------------------------------------------------------------------

def _breaks(total, allowed, rng, lmin=SEGMENT_LENGTH[0], lmax=SEGMENT_LENGTH[1]):
    """Positions 0 = b0 < b1 < ... = total with gaps in [lmin, lmax] and every
    inner break where ``allowed`` (vectorised; or a list of them, the most
    demanding first) says so.  A random path through the allowed positions
    (found backwards, drawn forwards); ``lmax`` is relaxed, with the last rule,
    only when no such path exists."""
    if total <= lmax:
        return [0.0, float(total)]
    rules = allowed if isinstance(allowed, (list, tuple)) else [allowed]
    n = int(max(600, math.ceil(total / 0.02)))
    grid = np.linspace(0.0, total, n + 1)
    dx = total / n
    kmin = int(math.ceil(lmin / dx))
    tries = [(rule, 1.0) for rule in rules] + [(rules[-1], r) for r in (1.2, 1.4, 1.7, 2.0, 3.0)]
    for rule, relax in tries:
        ok = np.asarray(rule(grid), dtype=bool)
        ok[0] = ok[-1] = True
        kmax = int(math.floor(lmax * relax / dx + 1e-9))
        good = np.zeros(n + 1, dtype=bool)
        good[n] = True
        csum = np.zeros(n + 2, dtype=np.int64)   # csum[i] = good[i:].sum()
        csum[n] = 1
        for i in range(n - 1, -1, -1):
            if ok[i]:
                j0, j1 = i + kmin, min(n, i + kmax)
                if j0 <= j1 and csum[j0] - csum[j1 + 1] > 0:
                    good[i] = True
            csum[i] = csum[i + 1] + good[i]
        if not good[0]:
            continue
        cuts, i = [0.0], 0
        while i < n:
            js = np.flatnonzero(good[i + kmin:min(n, i + kmax) + 1]) + i + kmin
            i = int(js[rng.integers(len(js))])
            cuts.append(float(grid[i]))
        cuts[-1] = float(total)
        return cuts
    # nothing satisfies the rules: plain random lengths
    cuts, pos = [0.0], 0.0
    while total - pos > lmax:
        pos = float(rng.uniform(pos + lmin, min(pos + lmax, total - lmin)))
        cuts.append(pos)
    return cuts + [float(total)]


def _tops(n, rng, lo, hi):
    h = [float(rng.uniform(lo + 0.5, hi - 0.5))]
    for _ in range(n - 1):
        step = rng.uniform(0.3, 1.5) * rng.choice([-1.0, 1.0])
        v = h[-1] + step
        if v < lo or v > hi:
            v = h[-1] - step
        h.append(float(np.clip(v, lo, hi)))
    return h


class _Wall:
    """A straight wall in plan: runs along ``axis`` over [a0, a1], spans
    [c0, c1] across it."""

    def __init__(self, name, kind, axis, a0, a1, c0, c1, top_range):
        self.name, self.kind, self.axis = name, kind, axis
        self.a0, self.a1, self.c0, self.c1 = a0, a1, c0, c1
        self.top_range = top_range
        self.junctions: List[Tuple[float, float]] = []
        self.openings: List[tuple] = []   # (centre, width, kind, sill, head)

    def free(self, lo, hi, gap=0.3):
        if lo < self.a0 + gap or hi > self.a1 - gap:
            return False
        for a, b in self.junctions:
            if lo < b + gap and hi > a - gap:
                return False
        for c, w, *_ in self.openings:
            if lo < c + w / 2 + gap and hi > c - w / 2 - gap:
                return False
        return True

    def add_opening(self, centre, width, kind, sill, head) -> bool:
        if not self.free(centre - width / 2, centre + width / 2):
            return False
        self.openings.append((centre, width, kind, sill, head))
        return True


def build_ruin(seed: int = 0, size: float = 1.0) -> Ruin:
    """The ruin for ``seed``; ``size`` scales the plan (1.0: a ~30 x 24 m site).

    Thicknesses, openings, columns and heights keep their real sizes at any
    ``size``; below ``size`` 1 the plan is clamped so rooms stay >= 2.5 m wide
    and the partition that would make narrower rooms is left out.
    """
    S = float(size)
    if not np.isfinite(S) or S < 0.5 or S > 4.0:
        raise XSectionError(f"the ruin size must be between 0.5 and 4, got {size}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5EC7])
    J = lambda a=0.08: float(rng.uniform(-a, a))

    # building shell
    Lb, Wb = max(16.0 * S, 9.6), max(10.0 * S, 6.2)
    bx0, by0 = 5.0 * S + J(), 11.0 * S + J()
    bx1, by1 = bx0 + Lb + J(), by0 + Wb + J()
    tS, tN, tW, tE = rng.uniform(*OUTER_WALL, 4)
    ix0, ix1, iy0, iy1 = bx0 + tW, bx1 - tE, by0 + tS, by1 - tN
    intw = iy1 - iy0
    # west block (partition P1 across the building) and the nave
    room_w = max(3.8 * S, 2.6) + J()
    tp1 = float(rng.uniform(*PARTITION))
    xp = ix0 + room_w
    xn0, xn1 = xp + tp1, ix1
    # P2 splits the west block into two rooms when both stay >= MIN_ROOM
    tp2 = float(rng.uniform(*PARTITION))
    has_p2 = intw - tp2 >= 2 * MIN_ROOM + 0.2
    if has_p2:
        south_w = max(MIN_ROOM + 0.05, 0.45 * (intw - tp2)) + J(0.05)
        yp = iy0 + south_w
    # apse on the east wall
    acx, acy = bx1, 0.5 * (iy0 + iy1) + J(0.05)
    r0 = min(2.8 * S, intw / 2 - 0.4)
    r1 = min(r0 + float(rng.uniform(*OUTER_WALL)), acy - (by0 + BUTTRESS_HALF + 0.1),
             (by1 - BUTTRESS_HALF - 0.1) - acy)
    # site
    X = max(30.0 * S, acx + r1 + 2.0)
    Y = max(24.0 * S, by1 + BUTTRESS_HALF + 1.5)
    site = (0.0, 0.0, X, Y)

    # terrain: gentle planar slope centred on the building plus undulation
    slope = float(rng.uniform(0.005, 0.02)) / max(1.0, S)   # keeps the site within ~±0.5 m
    ang = float(rng.uniform(0, 2 * math.pi))
    waves = []
    for _ in range(3):
        lam = float(rng.uniform(6.0, 14.0))
        th = float(rng.uniform(0, 2 * math.pi))
        k = 2 * math.pi / lam
        waves.append((float(rng.uniform(0.02, 0.04)), k * math.cos(th), k * math.sin(th),
                      float(rng.uniform(0, 2 * math.pi))))
    terrain = _Terrain(np.array([slope * math.cos(ang), slope * math.sin(ang)]),
                       np.array([(bx0 + bx1) / 2, (by0 + by1) / 2]), np.array(waves))
    corners = terrain.grad[0] * (np.array([0, X, 0, X]) - terrain.centre[0]) + \
        terrain.grad[1] * (np.array([0, 0, Y, Y]) - terrain.centre[1])
    base = float(corners.min() - terrain.waves[:, 0].sum() - 0.5)

    # designed cut lines (refined by Ruin.suggested_sections)
    if has_p2:
        F1 = yp + tp2 + 0.5 * (iy1 - yp - tp2)        # middle of the north-west room
    else:
        F1 = acy + 0.9
    S2 = ix0 + room_w / 2                              # middle of the west block
    wd_s = float(rng.uniform(*DOOR_WIDTH))
    x_sd = min(max(xn0 + max(0.3 * (xn1 - xn0), 1.3), xn0 + wd_s / 2 + 0.45), xn1 - wd_s / 2 - 0.45)
    S1 = x_sd                                           # through the south door
    # across the apse, clear of the corner buttresses; only where the apse is
    # large enough for such a cut to cross its curved wall well away from steps
    S3 = acx + 0.45 * r0 if 0.45 * r0 >= BUTTRESS_HALF + 0.45 else None
    # courtyard south of the building, centred on the south door
    cw, cd, gap = max(8.0 * S, 4.4), max(6.0 * S, 3.2), max(2.0 * S, 1.2)
    cx0, cx1 = x_sd - cw / 2, x_sd + cw / 2
    cy1 = by0 - gap
    cy0 = cy1 - cd
    F2 = cy0                                            # along the south portico

    # walls
    W = {}
    W["S"] = _Wall("south", "wall", 0, bx0, bx1, by0, by0 + tS, TOP_RANGE)
    W["N"] = _Wall("north", "wall", 0, bx0, bx1, by1 - tN, by1, TOP_RANGE)
    W["W"] = _Wall("west", "wall", 1, iy0, iy1, bx0, ix0, TOP_RANGE)
    W["E1"] = _Wall("east-south", "wall", 1, iy0, acy - r0, ix1, bx1, TOP_RANGE)
    W["E2"] = _Wall("east-north", "wall", 1, acy + r0, iy1, ix1, bx1, TOP_RANGE)
    W["P1"] = _Wall("partition-1", "partition", 1, iy0, iy1, xp, xp + tp1, PARTITION_TOP)
    for k in ("S", "N"):
        W[k].junctions += [(bx0, ix0), (xp, xp + tp1), (ix1, bx1)]
    if has_p2:
        W["P2"] = _Wall("partition-2", "partition", 0, ix0, xp, yp, yp + tp2, PARTITION_TOP)
        W["W"].junctions.append((yp, yp + tp2))
        W["P1"].junctions.append((yp, yp + tp2))

    def head():
        return float(rng.uniform(*WINDOW_HEAD))

    def door(wall, c):
        return W[wall].add_opening(c, float(rng.uniform(*DOOR_WIDTH)), "door", None, DOOR_HEAD)

    def window(wall, c):
        return W[wall].add_opening(c, WINDOW_WIDTH, "window", WINDOW_SILL, head())

    door("W", F1)
    door("P1", F1)
    W["S"].add_opening(x_sd, wd_s, "door", None, DOOR_HEAD)
    if has_p2:
        door("P2", S2)
        door("P1", iy0 + south_w / 2)
        window("W", iy0 + south_w / 2)
    else:
        window("W", F1 - 1.8)
    window("S", S2)
    window("N", S2)
    step = max(3.0 * S, 2.2)
    for k in range(-3, 4):
        window("N", x_sd + k * step)
    for k in (1, 2, 3):
        window("S", x_sd + k * step)

    cuts_x = [S1, S2] + ([S3] if S3 is not None else [])
    cuts_y = [F1, F2]
    solids: List[Primitive] = []
    openings: List[Box] = []
    for key, w in W.items():
        if w.a1 - w.a0 <= 1e-6:
            continue
        cuts = cuts_x if w.axis == 0 else cuts_y
        spans = [(c - wd / 2, c + wd / 2) for c, wd, *_ in w.openings]

        def clear_of_cuts(t, w=w, cuts=cuts):
            q = w.a0 + np.asarray(t)
            ok = np.ones(q.shape, dtype=bool)
            for c in cuts:
                ok &= np.abs(q - c) >= CLEAR_PARALLEL + 0.1
            return ok

        def clear_of_openings(t, spans=spans, base_rule=clear_of_cuts, w=w):
            q = w.a0 + np.asarray(t)
            ok = base_rule(t)
            for a, b in spans:
                ok &= (q < a - 0.15) | (q > b + 0.15)
            return ok

        br = [w.a0 + b for b in _breaks(w.a1 - w.a0, [clear_of_openings, clear_of_cuts], rng)]
        tops = _tops(len(br) - 1, rng, *w.top_range)
        for i in range(len(br) - 1):
            s0, s1 = br[i], br[i + 1]
            t = tops[i]
            for c, wd, kind, sill, hd in w.openings:
                if c + wd / 2 > s0 and c - wd / 2 < s1:
                    t = max(t, hd + (0.6 if kind == "door" else 0.5))
            lo = [0.0, 0.0, base]
            hi = [0.0, 0.0, t]
            lo[w.axis], hi[w.axis] = s0, s1
            lo[1 - w.axis], hi[1 - w.axis] = w.c0, w.c1
            solids.append(Box(lo, hi, w.kind, f"{w.name}/{i}", run=w.axis))
        for j, (c, wd, kind, sill, hd) in enumerate(w.openings):
            lo = [0.0, 0.0, base - 0.5 if kind == "door" else sill]
            hi = [0.0, 0.0, hd]
            lo[w.axis], hi[w.axis] = c - wd / 2, c + wd / 2
            lo[1 - w.axis], hi[1 - w.axis] = w.c0 - 0.1, w.c1 + 0.1
            openings.append(Box(lo, hi, kind, f"{kind}:{w.name}/{j}", through=1 - w.axis))

    # apse: sectors of 1-3 m (arc at mid radius) with stepped tops
    rm = 0.5 * (r0 + r1)
    apse_head = head()
    angs = np.linspace(-math.pi / 2, math.pi / 2, 3601)

    def apse_ok(a):
        a = np.asarray(a, dtype=np.float64)
        ok = np.abs(a) > (WINDOW_WIDTH / 2 + 0.2) / r0
        o_x, o_y = acx + r0 * np.cos(a), acy + r0 * np.sin(a)
        e_x, e_y = acx + r1 * np.cos(a), acy + r1 * np.sin(a)
        for c in cuts_y:
            lo, hi = np.minimum(o_y, e_y), np.maximum(o_y, e_y)
            dist = np.maximum(np.maximum(lo - c, c - hi), 0)
            ok &= dist >= np.where(np.abs(np.cos(a)) > PARALLEL_COS, CLEAR_PARALLEL, CLEAR_STEP) + 0.05
        for c in cuts_x:
            lo, hi = np.minimum(o_x, e_x), np.maximum(o_x, e_x)
            dist = np.maximum(np.maximum(lo - c, c - hi), 0)
            ok &= dist >= np.where(np.abs(np.sin(a)) > PARALLEL_COS, CLEAR_PARALLEL, CLEAR_STEP) + 0.05
        return ok

    allowed_a = apse_ok(angs)
    abr = _breaks(math.pi * rm, lambda t: np.interp(-math.pi / 2 + np.asarray(t) / rm, angs,
                                                      allowed_a.astype(float)) > 0.999, rng)
    abr = [-math.pi / 2 + b / rm for b in abr]
    abr[-1] = math.pi / 2
    atops = _tops(len(abr) - 1, rng, *TOP_RANGE)
    for i in range(len(abr) - 1):
        t = atops[i]
        if abr[i] < 0.0 < abr[i + 1]:
            t = max(t, apse_head + 0.5)
        solids.append(Sector(acx, acy, r0, r1, abr[i], abr[i + 1], base, t, "apse", f"apse/{i}"))
    openings.append(Box([acx + r0 - 0.25, acy - WINDOW_WIDTH / 2, WINDOW_SILL],
                        [acx + r1 + 0.1, acy + WINDOW_WIDTH / 2, apse_head],
                        "window", "window:apse", through=0))

    # buttresses: the four corners, and on the north face between windows
    bh = BUTTRESS_HALF
    for i, (cx, cy) in enumerate(((bx0, by0), (bx1, by0), (bx0, by1), (bx1, by1))):
        solids.append(Box([cx - bh, cy - bh, base], [cx + bh, cy + bh, float(rng.uniform(2.8, 4.8))],
                          "buttress", f"buttress/corner{i}"))
    nwin = sorted(c for c, wd, kind, *_ in W["N"].openings if kind == "window" and c > xn0)
    for a, b in zip(nwin[:-1], nwin[1:]):
        xb = 0.5 * (a + b)
        half = 0.45
        if (xb - half - 0.2 < a + WINDOW_WIDTH / 2 or xb + half + 0.2 > b - WINDOW_WIDTH / 2
                or xb + half > bx1 - bh - 0.3 or any(abs(xb - c) < half + CLEAR_PARALLEL + 0.05 for c in cuts_x)):
            continue
        solids.append(Box([xb - half, by1 - 0.2, base], [xb + half, by1 + 0.7, float(rng.uniform(3.0, 5.0))],
                          "buttress", f"buttress/north{len(solids)}"))

    # courtyard portico: square piers at the corners, round columns between
    ps = PIER_SIDE / 2
    for i, (cx, cy) in enumerate(((cx0, cy0), (cx1, cy0), (cx0, cy1), (cx1, cy1))):
        solids.append(Box([cx - ps, cy - ps, base], [cx + ps, cy + ps, float(rng.uniform(*PIER_HEIGHT))],
                          "pier", f"pier/{i}"))
    bay = max(2.0 * S, 1.1)
    nb = 2 * max(1, int(round(cw / (2 * bay))))
    nbs = max(1, int(round(cd / bay)))
    col_pos = [(cx0 + k * cw / nb, cy0) for k in range(1, nb)]
    col_pos += [(x, cy0 + k * cd / nbs) for x in (cx0, cx1) for k in range(1, nbs)]
    for i, (cx, cy) in enumerate(col_pos):
        solids.append(Cylinder(cx, cy, float(rng.uniform(*COLUMN_RADIUS)), base,
                               float(rng.uniform(*COLUMN_HEIGHT)), "column", f"column/{i}"))

    layout = dict(base=base, bx0=bx0, bx1=bx1, by0=by0, by1=by1, ix0=ix0, ix1=ix1, iy0=iy0, iy1=iy1,
                  xp=xp, xn0=xn0, xn1=xn1, yp=(yp if has_p2 else float("nan")),
                  apse_cx=acx, apse_cy=acy, apse_r0=r0, apse_r1=r1,
                  court_x0=cx0, court_x1=cx1, court_y0=cy0, court_y1=cy1)
    cuts = [("plan_z1.0", 2, 1.0, 0.05), ("plan_z1.8", 2, 1.8, 0.05),
            ("front_rooms_apse", 1, F1, 0.6), ("front_portico", 1, F2, 0.1),
            ("side_courtyard_nave", 0, S1, 0.1), ("side_west_rooms", 0, S2, 0.6),
            ] + ([("side_apse", 0, S3, 0.5)] if S3 is not None else [])
    return Ruin(seed, S, site, terrain, solids, openings, layout, cuts)


# ---------------------------------------------------------------------------
# scanning
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ScanSpec:
    """How a variant is scanned (one per variant)."""

    spacing: float              # mean sample spacing on surfaces (m)
    noise: float                # Gaussian range noise sigma along the surface normal (m)
    density_jitter: float       # per-face density multiplier drawn in [1-j, 1+j]
    occlusion_fraction: float   # fraction of wall/column surface area removed as holes
    occlusion_radius: tuple     # (min, max) radius of occlusion discs (m)
    vegetation: float           # bushes per 100 m² of open ground
    big_holes: float = 0.0      # extra large holes per 100 m² of structure
    big_hole_radius: tuple = (0.4, 0.8)  # (min, max) radius of those (m)


VARIANTS: Dict[str, ScanSpec] = {
    "dense": ScanSpec(0.02, 0.002, 0.3, 0.02, (0.05, 0.15), 1.0),
    "medium": ScanSpec(0.04, 0.003, 0.3, 0.03, (0.05, 0.2), 1.0),
    "sparse": ScanSpec(0.07, 0.004, 0.3, 0.03, (0.05, 0.2), 1.0),
    "patchy": ScanSpec(0.03, 0.003, 0.5, 0.15, (0.1, 0.4), 1.5, big_holes=1.0),
    # a stress case outside the fidelity target: faces missing over up to 2.4 m
    "occluded": ScanSpec(0.03, 0.003, 0.5, 0.15, (0.1, 0.4), 1.5, big_holes=1.0,
                         big_hole_radius=(0.6, 1.2)),
}
#: grass tufts per bush
TUFTS_PER_BUSH = 25


def _spec(variant) -> ScanSpec:
    if isinstance(variant, ScanSpec):
        return variant
    try:
        return VARIANTS[str(variant)]
    except KeyError:
        raise XSectionError(f"unknown synthetic variant '{variant}' (use {', '.join(VARIANTS)})")


class _Tile:
    __slots__ = ("p", "n", "label", "face", "k", "w", "tone", "removed")

    def __init__(self, p, n, label, face, k, w, tone):
        self.p = p.astype(np.float32)
        self.n = n.astype(np.float32)
        self.label, self.face, self.k, self.w, self.tone = label, face, k, w, tone
        self.removed = None


def _sample_surfaces(ruin: Ruin, spec: ScanSpec, seed: int, spacing: float) -> List[_Tile]:
    tiles = []
    j = spec.density_jitter
    for fi, face in enumerate(ruin.scan_faces()):
        rng = np.random.default_rng([seed & 0xFFFFFFFF, fi, 1])
        dens = rng.uniform(1.0 - j, 1.0 + j)
        tone = rng.uniform(0.86, 1.08)
        sf = spacing / math.sqrt(dens)
        for k, (p, n, w) in enumerate(face.tiles(sf, rng)):
            keep, flip = ruin._surface_test(p, n)
            if not keep.any():
                continue
            n = np.array(n[keep])
            n[flip[keep]] *= -1.0
            tiles.append(_Tile(p[keep], n, face.label, fi, k, w, tone))
    return tiles


def _occlude(tiles: List[_Tile], spec: ScanSpec, seed: int, ruin: Ruin) -> None:
    """Mark samples on structure inside random occlusion balls until the
    requested fraction of the structure's area is gone."""
    st = [t for t in tiles if t.label == LABEL_STRUCTURE]
    if not st or spec.occlusion_fraction <= 0:
        return
    rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x0CC1])
    areas = np.array([t.w * len(t.p) for t in st])
    total = float(areas.sum())
    target = spec.occlusion_fraction * total
    cum = np.cumsum(areas) / total
    lo_b = np.array([t.p.min(axis=0) for t in st], dtype=np.float64)
    hi_b = np.array([t.p.max(axis=0) for t in st], dtype=np.float64)
    for t in st:
        t.removed = np.zeros(len(t.p), dtype=bool)

    def centres(k):
        ti = np.minimum(np.searchsorted(cum, rng.random(k)), len(st) - 1)
        return np.array([st[i].p[rng.integers(len(st[i].p))] for i in ti], dtype=np.float64)

    def apply(c, r):
        gone = 0.0
        for i, t in enumerate(st):
            d = np.maximum(np.maximum(lo_b[i] - c, c - hi_b[i]), 0.0)
            near = np.flatnonzero((d * d).sum(axis=1) <= r * r)
            if not len(near):
                continue
            p = t.p.astype(np.float64)
            new = np.zeros(len(p), dtype=bool)
            for q in near:
                dd = p - c[q]
                new |= np.einsum("ij,ij->i", dd, dd) <= r[q] * r[q]
            new &= ~t.removed
            t.removed |= new
            gone += t.w * int(new.sum())
        return gone

    removed = 0.0
    if spec.big_holes > 0:
        k = max(2, int(round(spec.big_holes * total / 100.0)))
        r = rng.uniform(*spec.big_hole_radius, k)
        removed += apply(centres(k), r)
    r_lo, r_hi = spec.occlusion_radius
    mean_area = math.pi * (r_hi ** 3 - r_lo ** 3) / (3.0 * max(r_hi - r_lo, 1e-9)) if r_hi > r_lo \
        else math.pi * r_lo ** 2
    for _ in range(12):
        need = target - removed
        if need <= 0.01 * target:
            break
        k = max(1, int(math.ceil(need / mean_area * 1.1)))
        k = min(k, 20000)
        removed += apply(centres(k), rng.uniform(r_lo, r_hi, k))


def _vegetation(ruin: Ruin, spec: ScanSpec, seed: int, open_area: float):
    """Bushes (volumetric scatter in ellipsoids) and grass tufts on open ground.
    Returns (points, normals, per-point tint, bush footprints (cx, cy, ax, by))."""
    rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x7E6E])
    x0, y0, x1, y1 = ruin.site
    nb = int(round(spec.vegetation * open_area / 100.0))
    if spec.vegetation > 0 and nb == 0:
        nb = 1
    slo, shi = ruin._slo, ruin._shi

    def clear_of_structure(cx, cy, rad):
        dx = np.maximum(np.maximum(slo[:, 0] - cx, cx - shi[:, 0]), 0.0)
        dy = np.maximum(np.maximum(slo[:, 1] - cy, cy - shi[:, 1]), 0.0)
        return bool(np.all(dx * dx + dy * dy > rad * rad))

    pts, nrm, tint, feet = [], [], [], []
    tries = 0
    while len(feet) < nb and tries < 400 * max(nb, 1):
        tries += 1
        ax, by = rng.uniform(0.15, 0.45, 2)
        h = float(rng.uniform(0.25, 0.8))
        cx = float(rng.uniform(x0 + 0.6, x1 - 0.6))
        cy = float(rng.uniform(y0 + 0.6, y1 - 0.6))
        if not clear_of_structure(cx, cy, max(ax, by) + 0.15):
            continue
        if any((cx - f[0]) ** 2 + (cy - f[1]) ** 2 < (max(ax, by) + max(f[2], f[3])) ** 2 for f in feet):
            continue
        cz = float(ruin.terrain(cx, cy)) + h / 2 - 0.05
        c = h / 2
        sv = float(rng.uniform(0.05, 0.08))
        gx = np.arange(cx - ax, cx + ax, sv)
        gy = np.arange(cy - by, cy + by, sv)
        gz = np.arange(cz - c, cz + c, sv)
        G = np.stack(np.meshgrid(gx, gy, gz, indexing="ij"), axis=-1).reshape(-1, 3)
        G = G + (rng.random(G.shape) - 0.5) * 0.8 * sv
        e = ((G[:, 0] - cx) / ax) ** 2 + ((G[:, 1] - cy) / by) ** 2 + ((G[:, 2] - cz) / c) ** 2
        G = G[e <= 1.0]
        G = G[G[:, 2] > ruin.terrain(G[:, 0], G[:, 1]) + 0.02]
        if len(G) == 0:
            continue
        n = (G - [cx, cy, cz]) / [ax * ax, by * by, c * c]
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        pts.append(G)
        nrm.append(n)
        tint.append(np.full(len(G), rng.uniform(0.8, 1.15)))
        feet.append((cx, cy, float(ax), float(by)))
    # grass tufts
    nt = TUFTS_PER_BUSH * nb
    made, tries = 0, 0
    while made < nt and tries < 20 * max(nt, 1):
        tries += 1
        cx = float(rng.uniform(x0 + 0.2, x1 - 0.2))
        cy = float(rng.uniform(y0 + 0.2, y1 - 0.2))
        if not clear_of_structure(cx, cy, 0.12):
            continue
        m = int(rng.integers(6, 17))
        ht = float(rng.uniform(0.03, 0.08))
        rr = 0.04 * np.sqrt(rng.random(m))
        th = rng.uniform(0, 2 * math.pi, m)
        x, y = cx + rr * np.cos(th), cy + rr * np.sin(th)
        z = ruin.terrain(x, y) + rng.uniform(0.005, ht, m)
        n = np.column_stack([rng.normal(0, 0.4, m), rng.normal(0, 0.4, m), np.ones(m)])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        pts.append(np.column_stack([x, y, z]))
        nrm.append(n)
        tint.append(np.full(m, rng.uniform(0.9, 1.3)))
        made += 1
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), feet
    P, N, T = np.concatenate(pts), np.concatenate(nrm), np.concatenate(tint)
    ok = ~ruin.inside(P)      # never inside the solid (nor the earth)
    return P[ok], N[ok], T[ok], feet


def _smooth_noise(x, y, z, seed_phase):
    """Cheap smooth pseudo-noise in [-1, 1] (sum of a few sines)."""
    a = np.sin(1.7 * x + 2.3 * y + 0.9 * z + seed_phase)
    b = np.sin(0.6 * x - 1.1 * y + 2.9 * z + 2.0 * seed_phase)
    c = np.sin(4.1 * x + 3.3 * y - 3.7 * z + 3.0 * seed_phase)
    return (0.5 * a + 0.3 * b + 0.2 * c)


_STONE = np.array([198.0, 184.0, 152.0])
_EARTH = np.array([118.0, 94.0, 66.0])
_OLIVE = np.array([106.0, 108.0, 62.0])
_LEAF = np.array([64.0, 118.0, 48.0])


def _colours(p, label, tone, rng, ruin, phase):
    n = len(p)
    x, y, z = p[:, 0].astype(np.float64), p[:, 1].astype(np.float64), p[:, 2].astype(np.float64)
    if label == LABEL_STRUCTURE:
        damp = 1.0 - 0.18 * np.exp(-np.maximum(z - ruin.terrain(x, y), 0.0) / 0.6)
        f = tone * damp * (1.0 + 0.06 * _smooth_noise(x, y, z, phase))
        rgb = f[:, None] * _STONE + rng.normal(0, 7.0, (n, 1)) + rng.normal(0, 3.0, (n, 3))
    else:
        m = 0.5 + 0.5 * _smooth_noise(0.7 * x, 0.7 * y, 0.0, phase + 1.0)
        rgb = (1 - m)[:, None] * _EARTH + m[:, None] * _OLIVE + rng.normal(0, 9.0, (n, 1)) + \
            rng.normal(0, 4.0, (n, 3))
    return np.clip(rgb, 0, 255).astype(np.uint8)


def _scan(ruin: Ruin, spec: ScanSpec, seed: int, spacing: float) -> PointCloud:
    if not np.isfinite(spacing) or spacing <= 0:
        raise XSectionError(f"the sample spacing must be > 0 metres, got {spacing}")
    tiles = _sample_surfaces(ruin, spec, seed, spacing)
    open_area = sum(t.w * len(t.p) for t in tiles if t.label == LABEL_GROUND)
    vp, vn, vt, feet = _vegetation(ruin, spec, seed, open_area)
    # the ground under each bush is hidden
    if feet:
        F = np.array(feet)
        for t in tiles:
            if t.label != LABEL_GROUND:
                continue
            lo, hi = t.p.min(axis=0), t.p.max(axis=0)
            near = np.flatnonzero((F[:, 0] + F[:, 2] >= lo[0]) & (F[:, 0] - F[:, 2] <= hi[0]) &
                                  (F[:, 1] + F[:, 3] >= lo[1]) & (F[:, 1] - F[:, 3] <= hi[1]))
            if not len(near):
                continue
            gone = np.zeros(len(t.p), dtype=bool)
            for q in near:
                cx, cy, ax, by = F[q]
                gone |= ((t.p[:, 0] - cx) / (0.9 * ax)) ** 2 + ((t.p[:, 1] - cy) / (0.9 * by)) ** 2 <= 1.0
            t.removed = gone
    _occlude(tiles, spec, seed, ruin)

    counts = [len(t.p) - (int(t.removed.sum()) if t.removed is not None else 0) for t in tiles]
    N = int(sum(counts)) + len(vp)
    xyz = np.empty((N, 3), dtype=np.float32)
    nrm = np.empty((N, 3), dtype=np.float32)
    rgb = np.empty((N, 3), dtype=np.uint8)
    lab = np.empty(N, dtype=np.float32)
    phase = float(np.random.default_rng([seed & 0xFFFFFFFF, 0xC010]).uniform(0, 2 * math.pi))
    at = 0
    for i, t in enumerate(tiles):
        p, n = t.p, t.n
        if t.removed is not None:
            keep = ~t.removed
            p, n = p[keep], n[keep]
        m = len(p)
        tiles[i] = None
        if m == 0:
            continue
        rng = np.random.default_rng([seed & 0xFFFFFFFF, t.face, t.k, 2])
        pn = p.astype(np.float64) + rng.normal(0.0, spec.noise, (m, 1)) * n
        xyz[at:at + m] = pn
        nrm[at:at + m] = n
        rgb[at:at + m] = _colours(pn, t.label, t.tone, rng, ruin, phase)
        lab[at:at + m] = t.label
        at += m
    if len(vp):
        m = len(vp)
        rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x7E6F])
        xyz[at:] = vp
        nrm[at:] = vn
        shade = vt[:, None] * (0.85 + 0.3 * rng.random((m, 1)))
        rgb[at:] = np.clip(shade * _LEAF + rng.normal(0, 6.0, (m, 3)), 0, 255).astype(np.uint8)
        lab[at:] = LABEL_VEGETATION
    return PointCloud(xyz=xyz, shift=np.zeros(3),
                      attributes={"rgb": rgb, "normal": nrm, "label": lab},
                      source=f"synthetic:seed={ruin.seed}:size={ruin.size:g}:spacing={spacing:.4g}")


def scan(ruin: Ruin, variant="dense", seed: int = 0, spacing: Optional[float] = None,
         target_points: Optional[int] = None) -> PointCloud:
    """Scan ``ruin`` as ``variant`` (a name in :data:`VARIANTS` or a ScanSpec).

    ``spacing`` overrides the variant's spacing; ``target_points`` sets the
    spacing so the total count lands within ±10 % of it (a coarse calibration
    scan is run first).  Same arguments → identical arrays.
    """
    spec = _spec(variant)
    if target_points is not None:
        target = int(target_points)
        if target <= 0:
            raise XSectionError(f"target_points must be > 0, got {target_points}")
        s0 = max(0.06, spec.spacing)
        cal = _scan(ruin, spec, seed, s0)
        lab = cal.attributes["label"]
        n_surf = int(np.count_nonzero(lab != LABEL_VEGETATION))
        n_veg = len(cal) - n_surf
        if target - n_veg <= 0:
            raise XSectionError(f"target_points={target} is below the vegetation alone ({n_veg} points)")
        spacing = s0 * math.sqrt(n_surf / (target - n_veg))
    elif spacing is None:
        spacing = spec.spacing
    return _scan(ruin, spec, seed, float(spacing))


def sample_ruin(variant="dense", seed: int = 0, size: float = 1.0, **kw) -> Tuple[Ruin, PointCloud]:
    """``build_ruin(seed, size)`` and its ``scan(..., variant, seed, **kw)``."""
    ruin = build_ruin(seed=seed, size=size)
    return ruin, scan(ruin, variant, seed=seed, **kw)


def write_cloud(path: str, cloud: PointCloud, comments: Sequence[str] = ()) -> None:
    """Write a scanned ruin as binary PLY (xyz, normals, rgb, label)."""
    from xsection_addon.core.io.readers.ply import write_ply
    a = cloud.attributes
    write_ply(path, cloud.file_xyz, rgb=a.get("rgb"), normals=a.get("normal"),
              scalars={"label": a["label"]} if "label" in a else None, comments=comments)
