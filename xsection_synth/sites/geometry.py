"""Exact solids of a synthetic site: 2-D footprints extruded in z (prisms, with
rectangular openings through them), ellipsoids, and the terrain.

Everything here is in the *site frame* (metres, z up).  A site's rigid
transform to file coordinates is applied only to the output points and to the
truth queries (see ``site.py``), so the solids never move.

Every solid answers ``inside(x, y, z)`` exactly (closed sets), which defines
both the scan (a surface sample is kept only where it lies on the boundary of
the *union* of all solids, so walls that meet have no internal faces) and the
truth (a pixel is truth when its centre is inside).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

TAU = 2.0 * math.pi

# semantic classes (per point, per solid)
GROUND, FABRIC, CLUTTER, VEGETATION, GHOST = 0, 1, 2, 3, 4
CLASS_NAMES = {GROUND: "ground", FABRIC: "fabric", CLUTTER: "clutter",
               VEGETATION: "vegetation", GHOST: "ghost"}


# --------------------------------------------------------------------------
# stratified sampling of a rectangle of parameters
# --------------------------------------------------------------------------
def grid_samples(A: float, B: float, cell: float, rng: np.random.Generator, jitter: float = 0.4):
    """Jittered stratified samples of [0, A] × [0, B] with ~1 sample per cell².

    The cell counts per side are ``floor(L / cell + U)`` so the expected
    density is right on faces smaller than a cell, too."""
    na = int(math.floor(A / cell + rng.random()))
    nb = int(math.floor(B / cell + rng.random()))
    if na <= 0 or nb <= 0:
        return np.zeros(0), np.zeros(0)
    ia, ib = np.meshgrid(np.arange(na), np.arange(nb), indexing="ij")
    ia = ia.ravel().astype(np.float64)
    ib = ib.ravel().astype(np.float64)
    ja = (ia + 0.5 + rng.uniform(-jitter, jitter, ia.size)) * (A / na)
    jb = (ib + 0.5 + rng.uniform(-jitter, jitter, ib.size)) * (B / nb)
    return ja, jb


# --------------------------------------------------------------------------
# boundary curves of footprints (for the vertical faces)
# --------------------------------------------------------------------------
@dataclass
class LineEdge:
    p0: np.ndarray
    p1: np.ndarray
    normal: np.ndarray          # outward, unit, 2-D
    tag: str = "side"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def at(self, a: np.ndarray):
        d = (self.p1 - self.p0) / max(self.length, 1e-12)
        xy = self.p0[None, :] + a[:, None] * d[None, :]
        return xy, np.broadcast_to(self.normal, xy.shape).copy()


@dataclass
class ArcEdge:
    c: np.ndarray
    r: float
    a0: float
    span: float
    outward: float = 1.0        # +1: normal points away from the centre
    tag: str = "side"

    @property
    def length(self) -> float:
        return self.r * self.span

    def at(self, a: np.ndarray):
        phi = self.a0 + a / self.r
        cs = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        return self.c[None, :] + self.r * cs, self.outward * cs


# --------------------------------------------------------------------------
# footprints
# --------------------------------------------------------------------------
class Shape2D:
    """A closed 2-D footprint."""
    has_axis = False            # True when openings can be cut (local s, w)

    def contains(self, x, y) -> np.ndarray:
        raise NotImplementedError

    def bbox(self) -> Tuple[float, float, float, float]:
        raise NotImplementedError

    def edges(self) -> list:
        raise NotImplementedError

    def polygon(self, s0=None, s1=None) -> np.ndarray:
        """(k, 2) outline for rasterizing (the part with s in [s0, s1])."""
        raise NotImplementedError

    def sample_area(self, cell, rng, s0=None, s1=None):
        """Uniform stratified (x, y) over the footprint (or its s-range)."""
        raise NotImplementedError

    @property
    def area(self) -> float:
        raise NotImplementedError


class Seg(Shape2D):
    """A rectangle around the centre line a→b, ``t`` wide (a straight wall,
    or any box footprint).  Local coordinates: s along a→b (0..L), w to the
    left (−t/2..t/2)."""
    has_axis = True

    def __init__(self, a, b, t):
        self.a = np.asarray(a, float)
        self.b = np.asarray(b, float)
        self.t = float(t)
        self.L = float(np.linalg.norm(self.b - self.a))
        self.d = (self.b - self.a) / self.L
        self.n = np.array([-self.d[1], self.d[0]])

    @classmethod
    def box(cls, cx, cy, lx, ly, angle=0.0):
        """Rectangle lx × ly centred on (cx, cy), its lx side at ``angle``."""
        d = np.array([math.cos(angle), math.sin(angle)])
        c = np.array([cx, cy], float)
        return cls(c - d * lx / 2, c + d * lx / 2, ly)

    def local(self, x, y):
        px = x - self.a[0]
        py = y - self.a[1]
        return px * self.d[0] + py * self.d[1], px * self.n[0] + py * self.n[1]

    def point(self, s, w):
        return self.a[0] + s * self.d[0] + w * self.n[0], self.a[1] + s * self.d[1] + w * self.n[1]

    def contains(self, x, y):
        s, w = self.local(x, y)
        return (s >= 0) & (s <= self.L) & (np.abs(w) <= self.t / 2)

    def corners(self, s0=0.0, s1=None):
        s1 = self.L if s1 is None else s1
        h = self.t / 2
        pts = [self.point(s0, -h), self.point(s1, -h), self.point(s1, h), self.point(s0, h)]
        return np.array(pts)

    def bbox(self):
        c = self.corners()
        return c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()

    @property
    def area(self):
        return self.L * self.t

    def edges(self):
        h = self.t / 2
        p = lambda s, w: np.array(self.point(s, w))
        return [LineEdge(p(0, h), p(self.L, h), self.n.copy(), "side"),
                LineEdge(p(self.L, -h), p(0, -h), -self.n, "side"),
                LineEdge(p(0, -h), p(0, h), -self.d, "end"),
                LineEdge(p(self.L, h), p(self.L, -h), self.d.copy(), "end")]

    def jamb(self, s, facing: float):
        """Edge across the thickness at s; normal ``facing``·d (into the opening)."""
        h = self.t / 2
        return LineEdge(np.array(self.point(s, -h)), np.array(self.point(s, h)), facing * self.d, "jamb")

    def polygon(self, s0=None, s1=None):
        return self.corners(0.0 if s0 is None else s0, s1)

    def sample_area(self, cell, rng, s0=None, s1=None):
        s0 = 0.0 if s0 is None else max(0.0, s0)
        s1 = self.L if s1 is None else min(self.L, s1)
        if s1 <= s0:
            return np.zeros(0), np.zeros(0)
        a, b = grid_samples(s1 - s0, self.t, cell, rng)
        return self.point(a + s0, b - self.t / 2)


class Arc(Shape2D):
    """An annulus sector: mid radius R, thickness t, from angle a0 over
    ``span`` (counter-clockwise; span = 2π is a full ring).  Local
    coordinates: s = arc length at the mid radius from a0, w = r − R."""
    has_axis = True

    def __init__(self, c, R, t, a0, span):
        self.c = np.asarray(c, float)
        self.R = float(R)
        self.t = float(t)
        self.a0 = float(a0) % TAU
        self.span = float(min(span, TAU))
        self.full = self.span >= TAU - 1e-9
        self.L = self.R * self.span
        self.ri = max(self.R - self.t / 2, 0.0)
        self.ro = self.R + self.t / 2

    def local(self, x, y):
        dx = x - self.c[0]
        dy = y - self.c[1]
        r = np.hypot(dx, dy)
        rel = (np.arctan2(dy, dx) - self.a0) % TAU
        return rel * self.R, r - self.R

    def contains(self, x, y):
        s, w = self.local(x, y)
        m = np.abs(w) <= self.t / 2
        if not self.full:
            m &= s <= self.L + 1e-12
        return m

    def _angles(self, s0, s1, step=0.02):
        a = self.a0 + s0 / self.R
        b = self.a0 + s1 / self.R
        n = max(2, int(math.ceil((b - a) * self.ro / step)) + 1)
        return np.linspace(a, b, n)

    def bbox(self):
        if self.full:
            return self.c[0] - self.ro, self.c[1] - self.ro, self.c[0] + self.ro, self.c[1] + self.ro
        p = self.polygon()
        return p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()

    @property
    def area(self):
        return 0.5 * self.span * (self.ro ** 2 - self.ri ** 2)

    def edges(self):
        e = [ArcEdge(self.c, self.ro, self.a0, self.span, 1.0, "side")]
        if self.ri > 1e-6:
            e.append(ArcEdge(self.c, self.ri, self.a0, self.span, -1.0, "side"))
        if not self.full:
            e.append(self.jamb(0.0, -1.0, "end"))
            e.append(self.jamb(self.L, 1.0, "end"))
        return e

    def jamb(self, s, facing: float, tag="jamb"):
        phi = self.a0 + s / self.R
        cs = np.array([math.cos(phi), math.sin(phi)])
        tan = np.array([-math.sin(phi), math.cos(phi)])
        return LineEdge(self.c + self.ri * cs, self.c + self.ro * cs, facing * tan, tag)

    def polygon(self, s0=None, s1=None):
        s0 = 0.0 if s0 is None else s0
        s1 = self.L if s1 is None else s1
        ang = self._angles(s0, s1)
        outer = self.c + self.ro * np.stack([np.cos(ang), np.sin(ang)], 1)
        inner = self.c + self.ri * np.stack([np.cos(ang[::-1]), np.sin(ang[::-1])], 1)
        return np.vstack([outer, inner])

    def sample_area(self, cell, rng, s0=None, s1=None):
        s0 = 0.0 if s0 is None else max(0.0, s0)
        s1 = self.L if s1 is None else min(self.L, s1)
        if s1 <= s0:
            return np.zeros(0), np.zeros(0)
        # grid in (s at mid radius, w) refined so the outer rim gets the density, then thinned
        k = math.sqrt(self.R / self.ro) if self.R > 0 else 1.0
        a, b = grid_samples(s1 - s0, self.t, cell * k, rng)
        r = self.R + b - self.t / 2
        keep = rng.random(a.size) < r / self.ro
        a, r = a[keep], r[keep]
        phi = self.a0 + (a + s0) / self.R
        return self.c[0] + r * np.cos(phi), self.c[1] + r * np.sin(phi)


class Disc(Shape2D):
    def __init__(self, c, r):
        self.c = np.asarray(c, float)
        self.r = float(r)

    def contains(self, x, y):
        return (x - self.c[0]) ** 2 + (y - self.c[1]) ** 2 <= self.r ** 2

    def bbox(self):
        return self.c[0] - self.r, self.c[1] - self.r, self.c[0] + self.r, self.c[1] + self.r

    @property
    def area(self):
        return math.pi * self.r ** 2

    def edges(self):
        return [ArcEdge(self.c, self.r, 0.0, TAU, 1.0, "side")]

    def polygon(self, s0=None, s1=None):
        n = max(12, int(TAU * self.r / 0.02))
        a = np.linspace(0, TAU, n, endpoint=False)
        return self.c + self.r * np.stack([np.cos(a), np.sin(a)], 1)

    def sample_area(self, cell, rng, s0=None, s1=None):
        a, b = grid_samples(2 * self.r, 2 * self.r, cell, rng)
        x, y = a + self.c[0] - self.r, b + self.c[1] - self.r
        m = self.contains(x, y)
        return x[m], y[m]


class RoundRect(Shape2D):
    """Rectangle lx × ly centred on c, rotated by ``angle``, corners rounded
    by ``rad`` (≤ half the shorter side)."""

    def __init__(self, c, lx, ly, rad, angle=0.0):
        self.c = np.asarray(c, float)
        self.hx, self.hy = lx / 2.0, ly / 2.0
        self.rad = float(min(rad, self.hx, self.hy))
        self.ang = float(angle)
        self.ca, self.sa = math.cos(angle), math.sin(angle)
        self._outline = self._make_outline()

    def _loc(self, x, y):
        dx, dy = x - self.c[0], y - self.c[1]
        return dx * self.ca + dy * self.sa, -dx * self.sa + dy * self.ca

    def _glob(self, u, v):
        return self.c[0] + u * self.ca - v * self.sa, self.c[1] + u * self.sa + v * self.ca

    def _gvec(self, u, v):
        return np.array([u * self.ca - v * self.sa, u * self.sa + v * self.ca])

    def contains(self, x, y):
        u, v = self._loc(x, y)
        qx = np.abs(u) - (self.hx - self.rad)
        qy = np.abs(v) - (self.hy - self.rad)
        out = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        return out <= self.rad

    def bbox(self):
        p = self._outline
        return p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()

    @property
    def area(self):
        return 4 * self.hx * self.hy - (4 - math.pi) * self.rad ** 2

    def edges(self):
        ix, iy, r = self.hx - self.rad, self.hy - self.rad, self.rad
        g = lambda u, v: np.array(self._glob(u, v))
        e = []
        if ix > 1e-9:
            e.append(LineEdge(g(-ix, self.hy), g(ix, self.hy), self._gvec(0, 1), "side"))
            e.append(LineEdge(g(ix, -self.hy), g(-ix, -self.hy), self._gvec(0, -1), "side"))
        if iy > 1e-9:
            e.append(LineEdge(g(self.hx, -iy), g(self.hx, iy), self._gvec(1, 0), "side"))
            e.append(LineEdge(g(-self.hx, iy), g(-self.hx, -iy), self._gvec(-1, 0), "side"))
        if r > 1e-9:
            for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
                cc = g(sx * ix, sy * iy)
                e.append(ArcEdge(cc, r, self.ang + k * math.pi / 2, math.pi / 2, 1.0, "side"))
        return e

    def polygon(self, s0=None, s1=None):
        return self._outline

    def _make_outline(self):
        ix, iy, r = self.hx - self.rad, self.hy - self.rad, self.rad
        pts = []
        for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
            a = np.linspace(k * math.pi / 2, (k + 1) * math.pi / 2, 8)
            pts.append(np.stack([sx * ix + r * np.cos(a), sy * iy + r * np.sin(a)], 1))
        p = np.vstack(pts)
        x, y = self._glob(p[:, 0], p[:, 1])
        return np.stack([x, y], 1)

    def sample_area(self, cell, rng, s0=None, s1=None):
        a, b = grid_samples(2 * self.hx, 2 * self.hy, cell, rng)
        x, y = self._glob(a - self.hx, b - self.hy)
        m = self.contains(x, y)
        return x[m], y[m]


# --------------------------------------------------------------------------
# solids
# --------------------------------------------------------------------------
@dataclass
class Opening:
    """A rectangular hole through a prism: s in [s0, s1], z in [z0, z1]
    (a door, a window, a gate); ``kind`` names it."""
    s0: float
    s1: float
    z0: float
    z1: float
    kind: str = "door"


class Solid:
    cls: int = FABRIC
    kind: str = "solid"
    material: str = "stone"
    occludes: bool = True       # blocks lines of sight
    porosity: float = 0.0       # share of its footprint cells that do not block
    obj: int = -1               # object id (an item of furniture, a car, ...)

    def inside(self, x, y, z) -> np.ndarray:
        raise NotImplementedError

    def aabb(self) -> Tuple[float, ...]:
        raise NotImplementedError


class Prism(Solid):
    """A footprint extruded over [z0, z1], minus its openings."""

    def __init__(self, shape: Shape2D, z0: float, z1: float, openings: Sequence[Opening] = (),
                 cls: int = FABRIC, kind: str = "wall", material: str = "stone", obj: int = -1,
                 occludes: bool = True):
        self.shape = shape
        self.z0, self.z1 = float(z0), float(z1)
        self.openings = [o for o in openings]
        if self.openings and not shape.has_axis:
            raise ValueError("openings need a Seg or Arc footprint")
        self.cls, self.kind, self.material, self.obj, self.occludes = cls, kind, material, obj, occludes

    def inside(self, x, y, z):
        m = (z >= self.z0) & (z <= self.z1)
        if not m.any():
            return m
        m &= self.shape.contains(x, y)
        if self.openings and m.any():
            s, _ = self.shape.local(x, y)
            for o in self.openings:
                m &= ~((s >= o.s0) & (s <= o.s1) & (z >= o.z0) & (z <= o.z1))
        return m

    def aabb(self):
        x0, y0, x1, y1 = self.shape.bbox()
        return (x0, y0, self.z0, x1, y1, self.z1)

    def solid_intervals(self, z: float):
        """s-intervals of the footprint that are solid at height z (None: all)."""
        act = [o for o in self.openings if o.z0 <= z <= o.z1]
        if not act:
            return None
        L = self.shape.L
        iv = [(0.0, L)]
        for o in sorted(act, key=lambda o: o.s0):
            nxt = []
            for a, b in iv:
                if o.s1 <= a or o.s0 >= b:
                    nxt.append((a, b))
                    continue
                if o.s0 > a:
                    nxt.append((a, o.s0))
                if o.s1 < b:
                    nxt.append((o.s1, b))
            iv = nxt
        return iv

    def polygons_at(self, z: float):
        if not (self.z0 <= z <= self.z1):
            return []
        iv = self.solid_intervals(z)
        if iv is None:
            return [self.shape.polygon()]
        return [self.shape.polygon(a, b) for a, b in iv if b - a > 1e-6]


class Ellipsoid(Solid):
    """An ellipsoid (a bush, a tree canopy): centre, semi-axes (a, b, c), yaw."""

    def __init__(self, c, radii, yaw=0.0, cls=VEGETATION, kind="bush", material="leaf",
                 obj=-1, porosity=0.5):
        self.c = np.asarray(c, float)
        self.r = np.asarray(radii, float)
        self.yaw = float(yaw)
        self.ca, self.sa = math.cos(yaw), math.sin(yaw)
        self.cls, self.kind, self.material, self.obj = cls, kind, material, obj
        self.occludes = True
        self.porosity = porosity

    def _loc(self, x, y, z):
        dx, dy, dz = x - self.c[0], y - self.c[1], z - self.c[2]
        return (dx * self.ca + dy * self.sa) / self.r[0], (-dx * self.sa + dy * self.ca) / self.r[1], dz / self.r[2]

    def inside(self, x, y, z):
        u, v, w = self._loc(x, y, z)
        return u * u + v * v + w * w <= 1.0

    def aabb(self):
        R = max(self.r[0], self.r[1])
        return (self.c[0] - R, self.c[1] - R, self.c[2] - self.r[2], self.c[0] + R, self.c[1] + R, self.c[2] + self.r[2])

    def ellipse_at(self, z: float):
        """(centre, (a, b), angle) of the horizontal cross-section at z, or None."""
        k = 1.0 - ((z - self.c[2]) / self.r[2]) ** 2
        if k <= 0:
            return None
        s = math.sqrt(k)
        return self.c[:2], (self.r[0] * s, self.r[1] * s), self.yaw

    def polygons_at(self, z: float):
        e = self.ellipse_at(z)
        if e is None:
            return []
        (cx, cy), (a, b), ang = e
        t = np.linspace(0, TAU, max(12, int(TAU * max(a, b) / 0.03)), endpoint=False)
        u, v = a * np.cos(t), b * np.sin(t)
        return [np.stack([cx + u * self.ca - v * self.sa, cy + u * self.sa + v * self.ca], 1)]

    def scatter(self, n: int, rng, shell: float = 0.6):
        """n points inside: a share ``shell`` in the outer 25 % (leaves), the rest
        anywhere inside (branches)."""
        ns = int(n * shell)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rad = np.empty(n)
        rad[:ns] = rng.uniform(0.75, 1.0, ns)
        rad[ns:] = rng.random(n - ns) ** (1 / 3)
        u, v, w = d[:, 0] * rad * self.r[0], d[:, 1] * rad * self.r[1], d[:, 2] * rad * self.r[2]
        x = self.c[0] + u * self.ca - v * self.sa
        y = self.c[1] + u * self.sa + v * self.ca
        return np.stack([x, y, self.c[2] + w], 1)


class Terrain(Solid):
    """Earth: z ≤ h(x, y) over the rectangle [x0, x1] × [y0, y1].

    h = h0 + gx·x + gy·y + Σ a_k sin(kx_k x + ky_k y + φ_k): a gentle slope and
    a few centimetres of undulation."""
    cls = GROUND
    kind = "terrain"
    material = "soil"

    def __init__(self, x0, y0, x1, y1, h0=0.0, grad=(0.0, 0.0), waves=(), zbottom=-5.0):
        self.rect = (float(x0), float(y0), float(x1), float(y1))
        self.h0 = float(h0)
        self.grad = (float(grad[0]), float(grad[1]))
        self.waves = [tuple(map(float, w)) for w in waves]   # (amp, kx, ky, phase)
        self.zbottom = zbottom
        self.occludes = True

    def height(self, x, y):
        h = self.h0 + self.grad[0] * x + self.grad[1] * y
        for a, kx, ky, ph in self.waves:
            h = h + a * np.sin(kx * x + ky * y + ph)
        return h

    def gradient(self, x, y):
        gx = np.full(np.shape(x), self.grad[0], float)
        gy = np.full(np.shape(x), self.grad[1], float)
        for a, kx, ky, ph in self.waves:
            c = a * np.cos(kx * x + ky * y + ph)
            gx = gx + c * kx
            gy = gy + c * ky
        return gx, gy

    def inside(self, x, y, z):
        x0, y0, x1, y1 = self.rect
        m = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        return m & (z <= self.height(x, y))

    def hrange(self):
        x0, y0, x1, y1 = self.rect
        xs, ys = np.meshgrid(np.linspace(x0, x1, 60), np.linspace(y0, y1, 60))
        h = self.height(xs, ys)
        amp = sum(abs(w[0]) for w in self.waves)
        return float(h.min()) - amp * 0.1, float(h.max()) + amp * 0.1

    def aabb(self):
        x0, y0, x1, y1 = self.rect
        lo, hi = self.hrange()
        return (x0, y0, self.zbottom, x1, y1, hi)


# --------------------------------------------------------------------------
# faces to sample
# --------------------------------------------------------------------------
@dataclass
class Face:
    """One surface of one solid, to be sampled and kept where it is exposed.

    ``kind``: side / end / top / bottom / jamb / sill / soffit / terrain."""
    solid: int
    kind: str
    sampler: object          # callable(cell, rng) -> (xyz (n,3), normals (n,3))
    area: float


def vertical_face(edge, z0: float, z1: float):
    def sample(cell, rng):
        a, b = grid_samples(edge.length, z1 - z0, cell, rng)
        xy, nxy = edge.at(a)
        xyz = np.column_stack([xy, z0 + b])
        nrm = np.column_stack([nxy, np.zeros(len(a))])
        return xyz, nrm
    return sample, edge.length * max(z1 - z0, 0.0)


def horizontal_face(shape: Shape2D, z: float, up: bool, s0=None, s1=None):
    def sample(cell, rng):
        x, y = shape.sample_area(cell, rng, s0, s1)
        xyz = np.column_stack([x, y, np.full(len(x), z)])
        nrm = np.zeros_like(xyz)
        nrm[:, 2] = 1.0 if up else -1.0
        return xyz, nrm
    if s0 is None:
        area = shape.area
    else:
        area = (min(s1, shape.L) - max(s0, 0.0)) * shape.t
    return sample, max(area, 0.0)


def prism_faces(idx: int, p: Prism, zmin_sample: float) -> List[Face]:
    """Every face of a prism: sides, top, bottom (when not buried), and the
    jambs, sills and soffits of its openings."""
    out = []
    z0 = max(p.z0, zmin_sample)
    if p.z1 > z0:
        for e in p.shape.edges():
            smp, area = vertical_face(e, z0, p.z1)
            out.append(Face(idx, e.tag, smp, area))
    smp, area = horizontal_face(p.shape, p.z1, True)
    out.append(Face(idx, "top", smp, area))
    if p.z0 > zmin_sample:
        smp, area = horizontal_face(p.shape, p.z0, False)
        out.append(Face(idx, "bottom", smp, area))
    for o in p.openings:
        lo, hi = max(o.z0, z0), min(o.z1, p.z1)
        if hi > lo:
            for s, facing in ((o.s0, 1.0), (o.s1, -1.0)):
                if 0.0 < s < p.shape.L or getattr(p.shape, "full", False):
                    smp, area = vertical_face(p.shape.jamb(s, facing), lo, hi)
                    out.append(Face(idx, "jamb", smp, area))
        if p.z0 < o.z0 < p.z1:
            smp, area = horizontal_face(p.shape, o.z0, True, o.s0, o.s1)
            out.append(Face(idx, "sill", smp, area))
        if p.z0 < o.z1 < p.z1:
            smp, area = horizontal_face(p.shape, o.z1, False, o.s0, o.s1)
            out.append(Face(idx, "soffit", smp, area))
    return out
