"""Simulated terrestrial scanning of a scene of exact solids.

1. **Candidates.** Every face of every prism (sides, ends, top, exposed
   bottom, the jambs / sills / soffits of openings) and the terrain are sampled
   on a jittered stratified grid at the *cap* density (``spacing``: the spacing a
   registered, spatially subsampled scan has where it is densest) times an
   upper bound of what the stations can give that face.
2. **Exposure.** A sample p with outward normal n on solid S is kept only when
   S contains p − εn and *no* solid contains p + εn (ε = 1 mm): the scan sees
   only the boundary of the union, so walls meeting in a junction have no
   internal faces, faces inside openings vanish, reveals appear, and faces
   hidden by a cabinet pushed against them are gone.  Porous solids (bushes,
   canopies) are left out of this test.
3. **Line of sight.** Per scanner station, a 3-D ray test on height bands: the
   occluders (fabric, furniture, cars, people; bushes with a porosity) are
   rasterized per height band on a ``grid`` raster (bit b of a 64-bit mask =
   band b); per station the raster is resampled on a polar grid and a sparse
   table of ORs along each ray answers "is band b occupied between r0 and r1".
   A ray is split into ``segments`` pieces; each piece is tested in the band of
   its mid-point height, up to ``tol`` before the point.  The facing test
   (cos incidence > 0.05), the station's range and its vertical range (its
   storey) apply.
4. **Density.** Station k gives density cos(incidence)·(ref_range / r)² of the
   cap; a candidate is kept with probability min(1, Σ over the stations that
   see it); so surfaces far away or at grazing angles are sparser.
5. **Defects.** Faces of openings (jambs, sills, soffits) and wall ends are
   left unscanned with probabilities ``reveal_drop`` / ``end_drop``; occlusion
   gaps (discs and vertical strips up to ``gap_size`` across) are cut out of
   single faces; range noise along the beam; outliers; misregistered stations;
   ghost points (sparse air points, mixed-pixel edge ghosts, streaks of
   people walking through the scan).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import List, Optional, Tuple

import cv2
import numpy as np

from .geometry import FABRIC, GHOST, Ellipsoid, Face, Prism, Terrain, grid_samples, prism_faces

EPS = 1e-3
FACE_KINDS = ["side", "end", "top", "bottom", "jamb", "sill", "soffit", "terrain", "scatter", "ghost"]
_FK = {k: i for i, k in enumerate(FACE_KINDS)}


@dataclass
class Station:
    xyz: Tuple[float, float, float]
    zlo: float = -1e9          # the station sees only points in [zlo, zhi] (its storey)
    zhi: float = 1e9
    rmax: float = 30.0
    name: str = ""


@dataclass
class ScanConfig:
    spacing: float = 0.03           # cap spacing, metres
    ref_range: float = 10.0         # range at which a perpendicular face gets the cap
    min_range: float = 0.6
    noise: float = 0.003            # range noise σ at 0 m
    noise_per_10m: float = 0.002    # + σ per 10 m of range
    outlier_share: float = 0.0005   # points with 10× the noise
    reveal_drop: float = 0.3        # P(a jamb / sill / soffit face is not scanned)
    end_drop: float = 0.2           # P(an exposed wall end face is not scanned)
    gap_per_100m2: float = 1.0      # occlusion gaps per 100 m² of scanned fabric face
    gap_size: Tuple[float, float] = (0.2, 1.0)   # diameter / strip width range, m
    strip_share: float = 0.4
    ghost_per_m3: float = 0.005     # sparse points in the air
    edge_ghost_share: float = 0.001 # mixed pixels: points pushed along the beam
    streaks: int = 0                # people walking through the scan
    misreg: float = 0.0             # σ of a station's registration offset, m
    grid: float = 0.03              # line-of-sight raster cell, m
    n_theta: int = 2048
    segments: int = 3
    max_points: int = 2_000_000
    ground_density: float = 0.4     # terrain sampled at this share of the cap density (point budget)


@dataclass
class Scatter:
    """A porous volume scanned as a cloud of points (bush, canopy)."""
    solid: int                      # index of its Ellipsoid in the scene's solids
    count: int


@dataclass
class Scene:
    solids: list
    terrain: Optional[Terrain]
    stations: List[Station]
    scatters: List[Scatter] = field(default_factory=list)
    streak_paths: list = field(default_factory=list)   # [(x0, y0, x1, y1, z0)]

    def aabbs(self) -> np.ndarray:
        return np.array([s.aabb() for s in self.solids], float)


# ----------------------------------------------------------------------------
# candidates and exposure
# ----------------------------------------------------------------------------
def _terrain_faces(idx: int, t: Terrain, tile: float = 2.0) -> List[Face]:
    x0, y0, x1, y1 = t.rect
    out = []
    xs = np.arange(x0, x1, tile)
    ys = np.arange(y0, y1, tile)
    for a in xs:
        for b in ys:
            A, B = min(tile, x1 - a), min(tile, y1 - b)

            def smp(cell, rng, a=a, b=b, A=A, B=B):
                u, v = grid_samples(A, B, cell, rng)
                x, y = u + a, v + b
                z = t.height(x, y)
                gx, gy = t.gradient(x, y)
                n = np.column_stack([-gx, -gy, np.ones_like(x)])
                n /= np.linalg.norm(n, axis=1, keepdims=True)
                return np.column_stack([x, y, z]), n
            out.append(Face(idx, "terrain", smp, A * B))
    return out


def _density_bound(pts, nrm, cell, stations, cfg):
    """An upper bound (≈) of Σ_k min(1, cos·(ref/r)²) over a face, from coarse samples
    (all stations at once; the sum runs over the stations in order)."""
    if len(pts) == 0:
        return 0.0
    st = np.array([s.xyz for s in stations], float)                       # (k, 3)
    rmax = np.array([s.rmax for s in stations], float)
    zlo = np.array([s.zlo for s in stations], float)
    zhi = np.array([s.zhi for s in stations], float)
    d = st[None, :, :] - pts[:, None, :]                                  # (n, k, 3)
    r = np.sqrt((d * d).sum(2))
    z = pts[:, 2:3]
    ok = (r <= rmax + cell) & (z >= zlo - cell) & (z <= zhi + cell)
    cos = (d * nrm[:, None, :]).sum(2) / np.maximum(r, 1e-6) + cell / np.maximum(r, 0.5) + 0.05
    rr = np.maximum(r - 0.75 * cell, cfg.min_range)
    w = np.clip(cos, 0, 1) * (cfg.ref_range / rr) ** 2
    tot = np.add.accumulate(np.where(ok, np.minimum(w, 1.0), 0.0), axis=1)[:, -1]
    return float(min(1.0, tot.max()))


def sample_candidates(scene: Scene, cfg: ScanConfig, rng):
    """Face samples: xyz, normals, solid, face id, face kind, 1/bound, faces, spacing.

    Each face is sampled at the cap density times an upper bound of the density
    the stations can give it (faces no station faces are skipped), and the
    spacing is widened when the expected count would pass 1.25 × max_points."""
    zmin = scene.terrain.hrange()[0] - 0.05 if scene.terrain is not None else -1e9
    faces: List[Face] = []
    for i, s in enumerate(scene.solids):
        if isinstance(s, Prism):
            faces.extend(prism_faces(i, s, zmin))
    if scene.terrain is not None:
        ti = scene.solids.index(scene.terrain)
        faces.extend(_terrain_faces(ti, scene.terrain))
    crng = np.random.default_rng(int(rng.integers(1 << 62)))
    bounds = np.zeros(len(faces))
    scale = np.ones(len(faces))         # target density as a share of the cap
    for k, f in enumerate(faces):
        if f.area <= 0:
            continue
        cell = max(0.1, min(0.5, math.sqrt(f.area / 40.0)))
        p, n = f.sampler(cell, crng)
        if len(p) == 0:
            p, n = f.sampler(cell / 3, crng)
        bounds[k] = _density_bound(p, n, cell, scene.stations, cfg)
        if f.kind == "terrain":
            scale[k] = cfg.ground_density
            bounds[k] *= cfg.ground_density
    areas = np.array([f.area for f in faces])
    expect = float((areas * bounds).sum())
    spacing = max(cfg.spacing, math.sqrt(expect / (1.25 * cfg.max_points)))
    xyz, nrm, sol, fid, fk, inv = [], [], [], [], [], []
    for k, f in enumerate(faces):
        b = bounds[k]
        if b <= 0.0:
            continue
        p, n = f.sampler(spacing / math.sqrt(b), rng)
        if len(p) == 0:
            continue
        xyz.append(p)
        nrm.append(n)
        sol.append(np.full(len(p), f.solid, np.int32))
        fid.append(np.full(len(p), k, np.int32))
        fk.append(np.full(len(p), _FK[f.kind], np.int8))
        inv.append(np.full(len(p), scale[k] / b, np.float32))
    return (np.concatenate(xyz), np.concatenate(nrm), np.concatenate(sol), np.concatenate(fid),
            np.concatenate(fk), np.concatenate(inv), faces, spacing)


def exposed(scene: Scene, xyz, nrm, sol, cell: float = 2.0) -> np.ndarray:
    """Samples on the boundary of the union of the (non-porous) solids."""
    keep = np.ones(len(xyz), bool)
    qin = xyz - EPS * nrm
    qout = xyz + EPS * nrm
    # the owner contains p − εn (drops faces inside openings)
    order = np.argsort(sol, kind="stable")
    bounds = np.flatnonzero(np.diff(sol[order])) + 1
    for grp in np.split(order, bounds):
        s = scene.solids[sol[grp[0]]]
        if isinstance(s, Terrain):
            continue
        keep[grp] = s.inside(qin[grp, 0], qin[grp, 1], qin[grp, 2])
    # nothing contains p + εn
    solid_ids = [i for i, s in enumerate(scene.solids) if s.porosity == 0.0]
    bb = scene.aabbs()[solid_ids]
    idx = np.flatnonzero(keep)
    q = qout[idx]
    key = np.floor(q[:, 0] / cell).astype(np.int64) * 1_000_003 + np.floor(q[:, 1] / cell).astype(np.int64)
    o = np.argsort(key, kind="stable")
    ks = key[o]
    starts = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
    ends = np.r_[starts[1:], len(ks)]
    for a, b in zip(starts, ends):
        g = idx[o[a:b]]
        p = qout[g]
        lo = p.min(0) - 1e-6
        hi = p.max(0) + 1e-6
        cand = np.flatnonzero((bb[:, 0] <= hi[0]) & (bb[:, 3] >= lo[0]) & (bb[:, 1] <= hi[1]) &
                              (bb[:, 4] >= lo[1]) & (bb[:, 2] <= hi[2]) & (bb[:, 5] >= lo[2]))
        if len(cand) == 0:
            continue
        hit = np.zeros(len(g), bool)
        for c in cand:
            rest = ~hit
            if not rest.any():
                break
            s = scene.solids[solid_ids[c]]
            sub = np.flatnonzero(rest)
            hit[sub] = s.inside(p[sub, 0], p[sub, 1], p[sub, 2])
        keep[g[hit]] = False
    return keep


# ----------------------------------------------------------------------------
# line of sight
# ----------------------------------------------------------------------------
class Occupancy:
    """Occluders per height band as a 64-bit mask per cell of an xy raster."""

    def __init__(self, scene: Scene, cfg: ScanConfig, rng, extent):
        self.g = cfg.grid
        x0, y0, x1, y1 = extent
        self.x0, self.y0 = x0, y0
        self.W = int(math.ceil((x1 - x0) / self.g))
        self.H = int(math.ceil((y1 - y0) / self.g))
        occ = [s for s in scene.solids if s.occludes and not isinstance(s, Terrain)]
        ev = []
        for s in occ:
            a = s.aabb()
            ev += [a[2], a[5]]
            if isinstance(s, Prism):
                for o in s.openings:
                    ev += [o.z0, o.z1]
            if isinstance(s, Ellipsoid):
                ev += list(np.linspace(a[2], a[5], 5))
        zlo = scene.terrain.hrange()[0] - 0.5 if scene.terrain is not None else min(ev) - 0.5
        zhi = max(ev) + 0.5
        ev = np.unique(np.clip(np.array(ev + [zlo, zhi]), zlo, zhi))
        tol = 0.05
        while True:
            edges = [ev[0]]
            for z in ev[1:]:
                if z - edges[-1] >= tol:
                    edges.append(z)
            edges[-1] = max(edges[-1], ev[-1])
            fine = [edges[0]]
            for z in edges[1:]:
                n = int(math.ceil((z - fine[-1]) / 0.6))
                fine += list(np.linspace(fine[-1], z, n + 1)[1:])
            if len(fine) - 1 <= 40:
                break
            tol *= 1.3
        self.edges = np.array(fine)
        self.nb = len(self.edges) - 1
        mids = 0.5 * (self.edges[:-1] + self.edges[1:])
        self.mask = np.zeros((self.H, self.W), np.int64)
        canvas = np.zeros((self.H, self.W), np.uint8)
        porous = np.zeros((self.H, self.W), np.uint8)
        noise = rng.random((self.H, self.W)).astype(np.float32)
        for b, zm in enumerate(mids):
            canvas[:] = 0
            polys = []
            for s in occ:
                if s.porosity > 0:
                    continue
                if isinstance(s, Prism) and not (s.z0 <= zm <= s.z1):
                    continue
                polys += s.polygons_at(zm)
            self._fill(canvas, polys)
            for s in occ:
                if s.porosity <= 0:
                    continue
                pp = s.polygons_at(zm)
                if not pp:
                    continue
                porous[:] = 0
                self._fill(porous, pp)
                canvas |= porous & (noise >= s.porosity).astype(np.uint8)
            if canvas.any():
                self.mask |= canvas.astype(np.int64) << b
        self.flat = np.append(self.mask.ravel(), 0)   # index −1 → empty

    def _fill(self, img, polys):
        if not polys:
            return
        pts = [np.round(((p - [self.x0, self.y0]) / self.g - 0.5) * 8).astype(np.int32) for p in polys]
        cv2.fillPoly(img, pts, 1, lineType=cv2.LINE_8, shift=3)

    def band(self, z):
        return np.clip(np.searchsorted(self.edges, z, side="right") - 1, 0, self.nb - 1)


class StationView:
    """Per-station polar resampling of the occupancy, with a sparse table of
    range ORs along each ray: "is band b occupied anywhere in cells [k0, k1]
    of ray θ" is two gathers and a bit test."""

    _rays = {}      # (n_theta, n_r) -> integer cell offsets of the ray samples

    def __init__(self, occ: Occupancy, st: Station, cfg: ScanConfig):
        self.occ, self.st = occ, st
        self.nt = cfg.n_theta
        self.gr = occ.g
        self.nr = int(math.ceil(st.rmax / self.gr)) + 1
        key = (self.nt, self.nr)
        if key not in StationView._rays:
            th = (np.arange(self.nt) + 0.5) * (2 * math.pi / self.nt)
            rho = (np.arange(self.nr) + 0.5)
            StationView._rays[key] = (np.round(rho[None, :] * np.cos(th)[:, None]).astype(np.int32),
                                      np.round(rho[None, :] * np.sin(th)[:, None]).astype(np.int32))
        DC, DR = StationView._rays[key]
        # the station snapped to its cell centre (≤ half a cell of error)
        cs = int(math.floor((st.xyz[0] - occ.x0) / occ.g))
        rs = int(math.floor((st.xyz[1] - occ.y0) / occ.g))
        c = DC + cs
        r = DR + rs
        ok = (c >= 0) & (c < occ.W) & (r >= 0) & (r < occ.H)
        P = occ.flat[np.where(ok, r.astype(np.int64) * occ.W + c, -1)]
        L = max(1, int(math.floor(math.log2(self.nr))) + 1)
        self.table = np.empty((L, self.nt, self.nr), np.int64)
        self.table[0] = P
        span = 1
        for l in range(1, L):
            self.table[l] = self.table[l - 1]
            self.table[l, :, :-span] |= self.table[l - 1, :, span:]
            span *= 2
        self.flat = self.table.reshape(-1)

    def any_between(self, it, k0, k1):
        """Bitmask of the bands occupied in cells [k0, k1] (k0 ≤ k1) of rays it."""
        n = k1 - k0 + 1
        lv = np.floor(np.log2(np.maximum(n, 1).astype(np.float32))).astype(np.int64)
        base = lv * (self.nt * self.nr) + it.astype(np.int64) * self.nr
        return self.flat[base + k0] | self.flat[base + k1 - (np.int64(1) << lv) + 1]

    def visible(self, xyz, nrm, cfg: ScanConfig, tol: float, check_facing=True):
        """Boolean visibility, range and cos incidence of points (float32 arrays) from this station."""
        s = np.asarray(self.st.xyz, np.float32)
        dx = s[0] - xyz[:, 0]
        dy = s[1] - xyz[:, 1]
        dz = s[2] - xyz[:, 2]
        r3 = np.sqrt(dx * dx + dy * dy + dz * dz)
        cosi = (dx * nrm[:, 0] + dy * nrm[:, 1] + dz * nrm[:, 2]) / np.maximum(r3, 1e-6)
        ok = (r3 <= self.st.rmax) & (r3 >= cfg.min_range)
        ok &= (xyz[:, 2] >= self.st.zlo) & (xyz[:, 2] <= self.st.zhi)
        if check_facing:
            ok &= cosi > 0.05
        idx = np.flatnonzero(ok)
        vis = ok
        if len(idx) == 0:
            return vis, r3, cosi
        zq = xyz[idx, 2] + 0.03 * nrm[idx, 2] if check_facing else xyz[idx, 2]
        ddx, ddy = -dx[idx], -dy[idx]
        rh = np.sqrt(ddx * ddx + ddy * ddy)
        th = np.arctan2(ddy, ddx)
        th[th < 0] += 2 * math.pi
        it = np.minimum((th * (self.nt / (2 * math.pi))).astype(np.int32), self.nt - 1)
        J = cfg.segments
        kend = np.minimum(np.floor((rh - tol) / self.gr).astype(np.int64), self.nr - 1)
        blocked = np.zeros(len(idx), bool)
        for j in range(J):
            k0 = np.floor(rh * (j / J / self.gr)).astype(np.int64)
            k1 = np.minimum(np.floor(rh * ((j + 1) / J / self.gr)).astype(np.int64), kend)
            ai = np.flatnonzero((k1 >= k0) & ~blocked)
            if len(ai) == 0:
                continue
            zmid = s[2] + (zq[ai] - s[2]) * ((j + 0.5) / J)
            bands = self.occ.band(zmid).astype(np.int64)
            bits = self.any_between(it[ai], k0[ai], k1[ai])
            blocked[ai] = ((bits >> bands) & 1).astype(bool)
        vis[idx] = ~blocked
        return vis, r3, cosi


# ----------------------------------------------------------------------------
# the scan
# ----------------------------------------------------------------------------
@dataclass
class ScanResult:
    xyz: np.ndarray            # (N, 3) float64, site frame
    normals: np.ndarray        # (N, 3) float32, exact (random for scatter / ghosts)
    cls: np.ndarray            # (N,) uint8 GROUND / FABRIC / CLUTTER / VEGETATION / GHOST
    solid: np.ndarray          # (N,) int32 solid index (−1: ghost)
    face_kind: np.ndarray      # (N,) int8 index into FACE_KINDS
    station: np.ndarray        # (N,) int16 station that gave the point
    rng_dist: np.ndarray       # (N,) float32 range from that station
    cosi: np.ndarray           # (N,) float32 incidence cosine
    info: dict


def scan(scene: Scene, cfg: ScanConfig, rng: np.random.Generator) -> ScanResult:
    """The scan of ``scene`` (steps 1–5 of the module docstring), in the site frame."""
    t0 = time.perf_counter()
    info = {}
    xyz, nrm, sol, fid, fk, inv, faces, spacing = sample_candidates(scene, cfg, rng)
    info["spacing_requested"] = cfg.spacing
    info["spacing"] = spacing
    cfg = replace(cfg, spacing=spacing)
    info["candidates"] = len(xyz)
    keep = exposed(scene, xyz, nrm, sol)
    info["exposed"] = int(keep.sum())
    info["t_candidates"] = time.perf_counter() - t0
    # faces of openings and wall ends left unscanned
    cls_of = np.array([s.cls for s in scene.solids], np.uint8)
    drop_face = np.zeros(len(faces), bool)
    for k, f in enumerate(faces):
        if scene.solids[f.solid].cls != FABRIC:
            continue
        if f.kind in ("jamb", "sill", "soffit") and rng.random() < cfg.reveal_drop:
            drop_face[k] = True
        elif f.kind == "end" and rng.random() < cfg.end_drop:
            drop_face[k] = True
    keep &= ~drop_face[fid]
    xyz, nrm, sol, fid, fk, inv = xyz[keep], nrm[keep], sol[keep], fid[keep], fk[keep], inv[keep]

    # line of sight + density
    ext = _extent(scene)
    occ = Occupancy(scene, cfg, rng, ext)
    info["bands"] = occ.nb
    t1 = time.perf_counter()
    tol = 2.5 * cfg.grid
    # porous volumes (bushes, canopies): scattered points, tested in the same pass
    if scene.scatters:
        ps, sids = [], []
        for sc in scene.scatters:
            ps.append(scene.solids[sc.solid].scatter(sc.count, rng))
            sids.append(np.full(sc.count, sc.solid, np.int32))
        sp, sid = np.concatenate(ps), np.concatenate(sids)
        sn = rng.normal(size=sp.shape)
        sn /= np.linalg.norm(sn, axis=1, keepdims=True)
    else:
        sp, sid, sn = np.zeros((0, 3)), np.zeros(0, np.int32), np.zeros((0, 3))
    best = np.full(len(xyz), -1, np.int16)
    best_w = np.zeros(len(xyz))
    wsum = np.zeros(len(xyz))
    rr = np.zeros(len(xyz), np.float32)
    cc = np.zeros(len(xyz), np.float32)
    sbest = np.full(len(sp), -1, np.int16)
    sbw = np.zeros(len(sp))
    srr = np.zeros(len(sp), np.float32)
    views = []
    xyz32, nrm32 = xyz.astype(np.float32), nrm.astype(np.float32)
    sp32, sn32 = sp.astype(np.float32), sn.astype(np.float32)
    for k, st in enumerate(scene.stations):
        v = StationView(occ, st, cfg)
        views.append(v)
        vis, r3, cosi = v.visible(xyz32, nrm32, cfg, tol)
        w = np.where(vis, np.clip(cosi, 0, 1) * (cfg.ref_range / np.maximum(r3, 1e-3)) ** 2, 0.0)
        better = w > best_w
        best[better] = k
        best_w[better] = w[better]
        rr[better] = r3[better]
        cc[better] = cosi[better]
        wsum += w
        if len(sp):
            vis, r3, _ = v.visible(sp32, sn32, cfg, tol, check_facing=False)
            w = np.where(vis, (cfg.ref_range / np.maximum(r3, 1e-3)) ** 2, 0.0)
            better = w > sbw
            sbest[better], sbw[better], srr[better] = k, w[better], r3[better]
        v.table = v.flat = None
    info["t_visibility"] = time.perf_counter() - t1
    keep = (best >= 0) & (rng.random(len(xyz)) < np.minimum(1.0, wsum) * inv)
    xyz, nrm, sol, fid, fk = xyz[keep], nrm[keep], sol[keep], fid[keep], fk[keep]
    best, rr, cc = best[keep], rr[keep], cc[keep]
    cls = cls_of[sol]

    # occlusion gaps in single faces
    removed = _gaps(xyz, nrm, fid, cls, cfg, rng)
    info["gap_removed"] = int(removed.sum())
    k = ~removed
    xyz, nrm, sol, fid, fk, best, rr, cc, cls = (a[k] for a in (xyz, nrm, sol, fid, fk, best, rr, cc, cls))

    parts = [dict(xyz=xyz, nrm=nrm.astype(np.float32), cls=cls, solid=sol, fk=fk, st=best, r=rr, c=cc)]
    m = sbest >= 0
    if m.any():
        parts.append(dict(xyz=sp[m], nrm=sn[m].astype(np.float32), cls=cls_of[sid[m]], solid=sid[m],
                          fk=np.full(m.sum(), _FK["scatter"], np.int8), st=sbest[m], r=srr[m],
                          c=np.ones(m.sum(), np.float32)))
    # ghosts
    parts += _ghosts(scene, cfg, rng, ext, parts[0])
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    # range noise along the beam, outliers, misregistration
    st_xyz = np.array([s.xyz for s in scene.stations], float)
    sidx = np.maximum(out["st"], 0)
    beam = out["xyz"] - st_xyz[sidx]
    rng_d = np.linalg.norm(beam, axis=1)
    beam /= np.maximum(rng_d, 1e-9)[:, None]
    sigma = cfg.noise + cfg.noise_per_10m * rng_d / 10.0
    sigma = np.where(rng.random(len(sigma)) < cfg.outlier_share, 10 * sigma, sigma)
    out["xyz"] = out["xyz"] + beam * (rng.normal(size=len(sigma)) * sigma)[:, None]
    if cfg.misreg > 0:
        for k in range(len(scene.stations)):
            m = out["st"] == k
            if not m.any():
                continue
            dt = rng.normal(0, cfg.misreg, 3)
            dt[2] *= 0.5
            yaw = rng.normal(0, cfg.misreg / 20.0)
            c0 = st_xyz[k]
            q = out["xyz"][m] - c0
            ca, sa = math.cos(yaw), math.sin(yaw)
            q = np.column_stack([q[:, 0] * ca - q[:, 1] * sa, q[:, 0] * sa + q[:, 1] * ca, q[:, 2]])
            out["xyz"][m] = q + c0 + dt

    # point budget
    n = len(out["xyz"])
    if n > cfg.max_points:
        sel = np.sort(rng.choice(n, cfg.max_points, replace=False))
        out = {k: v[sel] for k, v in out.items()}
        info["thinned_from"] = n
    # ordered by station, as a scanner delivers them
    o = np.argsort(out["st"], kind="stable")
    out = {k: v[o] for k, v in out.items()}
    info["points"] = len(out["xyz"])
    info["t_scan"] = time.perf_counter() - t0
    return ScanResult(out["xyz"], out["nrm"], out["cls"], out["solid"], out["fk"], out["st"],
                      out["r"].astype(np.float32), out["c"].astype(np.float32), info)


def _extent(scene: Scene):
    bb = scene.aabbs()
    x0, y0 = bb[:, 0].min(), bb[:, 1].min()
    x1, y1 = bb[:, 3].max(), bb[:, 4].max()
    for s in scene.stations:
        x0, y0 = min(x0, s.xyz[0]), min(y0, s.xyz[1])
        x1, y1 = max(x1, s.xyz[0]), max(y1, s.xyz[1])
    return x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0


def _gaps(xyz, nrm, fid, cls, cfg, rng):
    """Occlusion gaps (discs and vertical strips) in single fabric faces."""
    removed = np.zeros(len(xyz), bool)
    fab = np.flatnonzero(cls == FABRIC)
    if len(fab) == 0 or cfg.gap_per_100m2 <= 0:
        return removed
    area = len(fab) * cfg.spacing ** 2 * 1.3   # scanned fabric area (≈, the cap density thinned)
    n = rng.poisson(cfg.gap_per_100m2 * area / 100.0)
    if n == 0:
        return removed
    order = fab[np.argsort(fid[fab], kind="stable")]
    f_sorted = fid[order]
    for c in rng.choice(fab, n):
        f = fid[c]
        a, b = np.searchsorted(f_sorted, f), np.searchsorted(f_sorted, f, side="right")
        g = order[a:b]
        size = rng.uniform(*cfg.gap_size)
        d = xyz[g] - xyz[c]
        if rng.random() < cfg.strip_share:
            # a vertical strip of width `size` (a pole, a person, a plant), part or all of the height
            nn = nrm[c].copy()
            nn[2] = 0.0
            if np.linalg.norm(nn) < 0.5:          # horizontal face: a disc instead
                m = np.linalg.norm(d, axis=1) <= size / 2
            else:
                nn /= np.linalg.norm(nn)
                tan = np.array([-nn[1], nn[0], 0.0])
                hz = rng.uniform(0.6, 3.0)
                m = (np.abs(d @ tan) <= size / 2) & (np.abs(d[:, 2]) <= hz)
        else:
            m = np.linalg.norm(d, axis=1) <= size / 2
        removed[g[m]] = True
    return removed


def _ghosts(scene, cfg, rng, ext, main):
    parts = []
    x0, y0, x1, y1 = ext
    zg = scene.terrain.hrange()[1] if scene.terrain is not None else 0.0

    def part(p, st):
        n = rng.normal(size=p.shape)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        k = len(p)
        return dict(xyz=p, nrm=n.astype(np.float32), cls=np.full(k, GHOST, np.uint8),
                    solid=np.full(k, -1, np.int32), fk=np.full(k, _FK["ghost"], np.int8),
                    st=st.astype(np.int16), r=np.zeros(k, np.float32), c=np.zeros(k, np.float32))
    # sparse points in the air near stations (dust, spray, reflections)
    vol = (x1 - x0) * (y1 - y0) * 3.0
    k = rng.poisson(cfg.ghost_per_m3 * vol)
    if k:
        p = np.column_stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k), zg + rng.uniform(0.05, 3.0, k)])
        parts.append(part(p, rng.integers(0, len(scene.stations), k)))
    # mixed pixels: points pushed along the beam behind an edge
    m = len(main["xyz"])
    k = rng.binomial(m, cfg.edge_ghost_share) if m else 0
    if k:
        sel = rng.choice(m, k, replace=False)
        st = main["st"][sel]
        s = np.array([scene.stations[i].xyz for i in st], float)
        d = main["xyz"][sel] - s
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        p = main["xyz"][sel] + d * rng.uniform(0.05, 1.5, k)[:, None]
        parts.append(part(p, st))
    # people walking through a scan: a smeared sheet along their path
    for (ax, ay, bx, by, z0) in scene.streak_paths[:cfg.streaks] if cfg.streaks else []:
        L = math.hypot(bx - ax, by - ay)
        u, v = grid_samples(L, 1.6, cfg.spacing * 1.5, rng)
        keep = rng.random(len(u)) < 0.45
        u, v = u[keep], v[keep]
        t = u / L
        p = np.column_stack([ax + t * (bx - ax) + rng.normal(0, 0.08, len(u)),
                             ay + t * (by - ay) + rng.normal(0, 0.08, len(u)), z0 + 0.1 + v])
        st_idx = int(np.argmin([math.hypot(s.xyz[0] - ax, s.xyz[1] - ay) for s in scene.stations]))
        parts.append(part(p, np.full(len(p), st_idx)))
    return parts
