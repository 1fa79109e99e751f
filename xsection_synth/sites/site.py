"""A generated site: its solids, its scan, its named section planes and the
exact truth of any section.

Coordinates: the layout and the scan live in the *site frame*; file (world)
coordinates are ``world = Rz(theta) · p + offset``.  Points are kept in
float64 and written as float32 (exact to ~10 µm within the few hundred metres
of the offsets used; ``write_ply(float64=True)`` writes doubles).  The PLY
header carries the generator, variant, seed and this transform as comments.

Truth: a pixel is truth when its **centre** on the section plane lies inside
the solid (closed sets; the same rule as xsection's own benchmark).  Layers:

* ``fabric``  — walls, columns, slabs, floors (class FABRIC);
* ``ground``  — the earth below the terrain within the terrain rectangle
  (it shows in vertical sections, where xsection fills the ground base down to
  the frame);
* ``clutter`` — furniture, stairs, cars, people (class CLUTTER);
* ``vegetation`` — bush and canopy ellipsoids, tree trunks (class VEGETATION).

:meth:`Site.truth` returns (fabric ∪ ground, clutter ∪ vegetation).
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from .conventions import PlaneSpec, SectionFrame
from .geometry import CLUTTER, FABRIC, GHOST, GROUND, VEGETATION, LineEdge, Prism, Terrain
from .scan import ScanConfig, ScanResult, scan

MATERIALS = {  # base colour, reflectance
    "plaster": ((226, 220, 204), 0.75), "stone": ((176, 160, 134), 0.55), "brick": ((164, 86, 64), 0.45),
    "concrete": ((186, 186, 180), 0.60), "wood": ((140, 100, 62), 0.45), "fabric": ((120, 110, 140), 0.35),
    "paint": ((150, 40, 40), 0.50), "cloth": ((70, 80, 110), 0.30), "leaf": ((72, 112, 46), 0.35),
    "bark": ((92, 72, 52), 0.30), "soil": ((128, 112, 86), 0.40),
}


@dataclass
class Site:
    variant: str
    seed: int
    solids: list
    stations: list
    sections: Dict[str, PlaneSpec]
    theta: float = 0.0                       # rotation about z, radians
    offset: tuple = (0.0, 0.0, 0.0)
    notes: dict = field(default_factory=dict)
    config: Optional[ScanConfig] = None
    with_normals: bool = True
    scan_result: Optional[ScanResult] = None
    points: Optional[np.ndarray] = None      # (N, 3) float64 world
    normals: Optional[np.ndarray] = None     # (N, 3) float32 world, exact
    colors: Optional[np.ndarray] = None      # (N, 3) uint8
    intensity: Optional[np.ndarray] = None   # (N,) float32 in [0, 1]
    labels: Optional[np.ndarray] = None      # (N,) uint8 class (geometry.CLASS_NAMES)

    # -- frames -----------------------------------------------------------------
    @property
    def R(self) -> np.ndarray:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_world(self, p) -> np.ndarray:
        return np.asarray(p, float) @ self.R.T + np.asarray(self.offset, float)

    def to_local(self, p) -> np.ndarray:
        return (np.asarray(p, float) - np.asarray(self.offset, float)) @ self.R

    # -- truth ------------------------------------------------------------------
    def truth_layers(self, frame: SectionFrame) -> Dict[str, np.ndarray]:
        """Boolean (height, width) masks per layer on ``frame`` (pixel-centre rule)."""
        layers = {k: np.zeros((frame.height, frame.width), bool) for k in ("fabric", "ground", "clutter", "vegetation")}
        name = {FABRIC: "fabric", GROUND: "ground", CLUTTER: "clutter", VEGETATION: "vegetation"}
        o, U, V, N = frame.origin, frame.u, frame.v, frame.normal
        g = frame.geotransform
        assert abs(g[2]) < 1e-12 and abs(g[4]) < 1e-12, "only north-up geotransforms"
        for s in self.solids:
            if s.cls not in name:
                continue
            a = s.aabb()
            if isinstance(s, Terrain):
                a = (a[0], a[1], -1e3, a[3], a[4], a[5])
            corners = np.array([[x, y, z] for x in (a[0], a[3]) for y in (a[1], a[4]) for z in (a[2], a[5])])
            w = self.to_world(corners) - o
            dd = w @ N
            if dd.min() > 1e-9 or dd.max() < -1e-9:
                continue
            uu, vv = w @ U, w @ V
            c0 = int(math.floor((uu.min() - g[0]) / g[1])) - 1
            c1 = int(math.ceil((uu.max() - g[0]) / g[1])) + 1
            r0 = int(math.floor((vv.max() - g[3]) / g[5])) - 1
            r1 = int(math.ceil((vv.min() - g[3]) / g[5])) + 1
            c0, c1 = max(c0, 0), min(c1, frame.width)
            r0, r1 = max(r0, 0), min(r1, frame.height)
            if c1 <= c0 or r1 <= r0:
                continue
            rows, cols = np.mgrid[r0:r1, c0:c1]
            pu, pv = frame.centres_uv(rows, cols)
            pw = frame.world(pu, pv)
            pl = self.to_local(pw.reshape(-1, 3))
            m = s.inside(pl[:, 0], pl[:, 1], pl[:, 2]).reshape(rows.shape)
            layers[name[s.cls]][r0:r1, c0:c1] |= m
        return layers

    def truth(self, plane=None, frame=None, pixel: float = 0.02, margin: float = 0.5):
        """(fabric_mask, clutter_mask) of a section, booleans on ``frame``.

        ``frame``: a :class:`SectionFrame`, a section folder / its section.json,
        or None (then a frame around the site's extent on ``plane``, a
        PlaneSpec or the name of one of ``self.sections``)."""
        if frame is None:
            spec = self.sections[plane] if isinstance(plane, str) else plane
            frame = self.default_frame(spec, pixel, margin)
        elif not isinstance(frame, SectionFrame):
            frame = SectionFrame.from_section_json(frame)
        L = self.truth_layers(frame)
        return L["fabric"] | L["ground"], L["clutter"] | L["vegetation"]

    def default_frame(self, spec: PlaneSpec, pixel=0.02, margin=0.5) -> SectionFrame:
        """A frame over the projection of every non-terrain solid crossing the plane."""
        o, n, u, v = spec.axes()
        us, vs = [], []
        for s in self.solids:
            a = s.aabb()
            if isinstance(s, Terrain):
                continue
            c = np.array([[x, y, z] for x in (a[0], a[3]) for y in (a[1], a[4]) for z in (a[2], a[5])])
            w = self.to_world(c) - o
            d = w @ n
            if d.min() > 0 or d.max() < 0:
                continue
            us += list(w @ u)
            vs += list(w @ v)
        if spec.is_horizontal is False:
            vs.append(min(vs) - 0.5)
        return SectionFrame.around(spec, min(us) - margin, min(vs) - margin, max(us) + margin,
                                   max(vs) + margin, pixel)

    # -- scan ---------------------------------------------------------------------
    def run_scan(self, scene, rng):
        res = scan(scene, self.config, rng)
        self.scan_result = res
        self.points = self.to_world(res.xyz)
        self.normals = (res.normals.astype(np.float64) @ self.R.T).astype(np.float32)
        self.labels = res.cls.copy()
        self._paint(res, rng)
        return res

    def _paint(self, res: ScanResult, rng):
        n = len(res.xyz)
        base = np.zeros((n, 3))
        refl = np.zeros(n)
        mats = [getattr(s, "material", "stone") for s in self.solids]
        tone_rng = np.random.default_rng(zlib.crc32(f"{self.variant}/{self.seed}/tone".encode()))
        tones = tone_rng.uniform(0.85, 1.12, len(self.solids) + 1)
        obj_col = tone_rng.integers(30, 220, (4096, 3))
        ids = res.solid
        for k, mname in enumerate(mats):
            m = ids == k
            if not m.any():
                continue
            col, rf = MATERIALS.get(mname, ((150, 150, 150), 0.5))
            s = self.solids[k]
            if mname in ("paint", "fabric", "cloth") and getattr(s, "obj", -1) >= 0:
                col = obj_col[s.obj % 4096]
            if isinstance(s, Terrain):
                # grass and soil patches
                x, y = res.xyz[m, 0], res.xyz[m, 1]
                g = 0.5 + 0.5 * np.sin(0.7 * x + 1.3) * np.sin(0.5 * y + 0.4)
                col = np.outer(1 - g, (128, 112, 86)) + np.outer(g, (92, 124, 60))
            base[m] = np.asarray(col, float) * tones[k]
            refl[m] = rf
        g = res.cls == GHOST
        base[g] = rng.uniform(60, 200, (g.sum(), 1))
        refl[g] = 0.2
        shade = 0.72 + 0.28 * np.clip(np.abs(res.cosi), 0, 1)
        shade[g] = 1.0
        col = base * shade[:, None] + rng.normal(0, 6, (n, 3))
        # darker near the ground (damp, dirt)
        z = res.xyz[:, 2]
        col *= (0.85 + 0.15 * np.clip(z / 0.6, 0, 1))[:, None]
        self.colors = np.clip(col, 0, 255).astype(np.uint8)
        it = refl * (0.35 + 0.65 * np.clip(np.abs(res.cosi), 0, 1)) * np.exp(-res.rng_dist / 80.0)
        self.intensity = np.clip(it + rng.normal(0, 0.02, n), 0, 1).astype(np.float32)

    # -- output -------------------------------------------------------------------
    def write_ply(self, path, normals: Optional[bool] = None, float64: bool = False):
        """Binary little-endian PLY: x y z (float32, or float64), [nx ny nz],
        red green blue, intensity."""
        from plyfile import PlyData, PlyElement
        normals = self.with_normals if normals is None else normals
        n = len(self.points)
        fdt = "f8" if float64 else "f4"
        dt = [("x", fdt), ("y", fdt), ("z", fdt)]
        if normals:
            dt += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
        dt += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("intensity", "f4")]
        a = np.empty(n, dtype=dt)
        a["x"], a["y"], a["z"] = self.points[:, 0], self.points[:, 1], self.points[:, 2]
        if normals:
            a["nx"], a["ny"], a["nz"] = self.normals[:, 0], self.normals[:, 1], self.normals[:, 2]
        a["red"], a["green"], a["blue"] = self.colors[:, 0], self.colors[:, 1], self.colors[:, 2]
        a["intensity"] = self.intensity
        el = PlyElement.describe(a, "vertex")
        comments = [f"xsection_synth.sites variant={self.variant} seed={self.seed}",
                    f"world = Rz({self.theta:.12f}) * site + ({self.offset[0]:.6f}, {self.offset[1]:.6f}, "
                    f"{self.offset[2]:.6f})",
                    "coordinates are file coordinates (no further offset)"]
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.ply")
        PlyData([el], byte_order="<", comments=comments).write(str(tmp))
        tmp.replace(path)


# ------------------------------------------------------------------------------
# where to cut
# ------------------------------------------------------------------------------
def parallel_offsets(solids, N2, cos_lim=math.cos(math.radians(30))):
    """Offsets (along the unit 2-D normal N2) of every vertical fabric face that is
    within 30° of parallel to a vertical plane with that normal: [(lo, hi), ...]."""
    N2 = np.asarray(N2, float)
    out = []
    for s in solids:
        if not isinstance(s, Prism) or s.cls != FABRIC:
            continue
        edges = list(s.shape.edges())
        if s.shape.has_axis:
            for o in s.openings:
                for sv in (o.s0, o.s1):
                    if 0 < sv < s.shape.L:
                        edges.append(s.shape.jamb(sv, 1.0))
        for e in edges:
            if isinstance(e, LineEdge):
                if abs(float(e.normal @ N2)) >= cos_lim:
                    a, b = float(e.p0 @ N2), float(e.p1 @ N2)
                    out.append((min(a, b), max(a, b)))
            else:
                phi = e.a0 + np.linspace(0, e.span, max(8, int(math.degrees(e.span) * 2)))
                nrm = np.stack([np.cos(phi), np.sin(phi)], 1)
                m = np.abs(nrm @ N2) >= cos_lim
                if m.any():
                    off = (e.c[None, :] + e.r * nrm[m]) @ N2
                    out += [(float(x), float(x)) for x in off]
    return out


def choose_offset(solids, N2, target, search=1.5, clear=0.35):
    """Offset near ``target`` whose clearance to parallel faces is largest (capped
    at ``clear``); returns (offset, clearance)."""
    iv = np.array(parallel_offsets(solids, N2)) if solids else np.zeros((0, 2))
    cand = np.arange(target - search, target + search + 1e-9, 0.01)
    if len(iv) == 0:
        return float(target), 9.9
    lo, hi = iv[:, 0][None, :], iv[:, 1][None, :]
    c = cand[:, None]
    dist = np.where(c < lo, lo - c, np.where(c > hi, c - hi, 0.0)).min(axis=1)
    score = np.minimum(dist, clear) - 0.02 * np.abs(cand - target)
    k = int(np.argmax(score))
    return float(cand[k]), float(dist[k])


def horizontal_clearance(solids, z, zmin):
    """Distance from height z to the nearest horizontal fabric face, and its kind."""
    best, kind = 9.9, ""
    for s in solids:
        if not isinstance(s, Prism) or s.cls != FABRIC:
            continue
        cands = [(s.z1, "top" if s.kind not in ("slab", "floor", "roof") else s.kind)]
        if s.z0 > zmin:
            cands.append((s.z0, "ceiling" if s.kind in ("slab", "roof") else "bottom"))
        for o in s.openings:
            if s.z0 < o.z0 < s.z1:
                cands.append((o.z0, "sill"))
            if s.z0 < o.z1 < s.z1:
                cands.append((o.z1, "soffit"))
        for zz, k in cands:
            if abs(zz - z) < best:
                best, kind = abs(zz - z), k
    return best, kind
