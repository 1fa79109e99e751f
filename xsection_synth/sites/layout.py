"""Layout builders: houses with rooms, ruins, fortifications, curved walls,
furniture, vegetation, cars, people, scanner stations.

All in the site frame, axis-aligned per building (a site's rotation is applied
to the output only).  A :class:`SiteBuilder` collects the solids and the
notes that name what the site holds (junction counts, thicknesses, ...).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .geometry import (CLUTTER, FABRIC, VEGETATION, Arc, Disc, Ellipsoid, Opening, Prism,
                       RoundRect, Seg, Shape2D, Terrain)
from .scan import Scatter, Scene, Station

Rect = Tuple[float, float, float, float]      # x0, y0, x1, y1


def _overlap(a: Rect, b: Rect, m: float = 0.0) -> bool:
    return a[0] < b[2] + m and b[0] < a[2] + m and a[1] < b[3] + m and b[1] < a[3] + m


@dataclass
class Room:
    rect: Rect                  # between the wall faces
    floor: float
    ceiling: Optional[float]    # None: open to the sky
    house: str
    storey: int
    group: int = 0              # rooms joined by a removed partition share a group
    furniture: list = field(default_factory=list)    # footprints (Rect) of placed items


@dataclass
class HouseInfo:
    name: str
    rect: Rect
    floors: List[float]
    ceilings: List[Optional[float]]
    rooms: List[Room]
    t_ext: float
    xs: List[float]
    ys: List[float]


class SiteBuilder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.solids: list = []
        self.stations: List[Station] = []
        self.scatters: List[Scatter] = []
        self.streaks: list = []
        self.rooms: List[Room] = []
        self.houses: List[HouseInfo] = []
        self.keepout: List[Rect] = []        # door swings, stairs: no furniture, no stations
        self.notes = Counter()
        self.terrain: Optional[Terrain] = None
        self._obj = 0

    # -- basics ---------------------------------------------------------------
    def add(self, s) -> int:
        self.solids.append(s)
        return len(self.solids) - 1

    def new_obj(self) -> int:
        self._obj += 1
        return self._obj

    def scene(self) -> Scene:
        return Scene(self.solids, self.terrain, self.stations, self.scatters, self.streaks)

    def set_terrain(self, x0, y0, x1, y1, h0=0.0, slope=0.002, wave=0.02):
        r = self.rng
        ang = r.uniform(0, 2 * math.pi)
        waves = [(r.uniform(0.3, 1.0) * wave, r.uniform(0.2, 0.8) * math.cos(a), r.uniform(0.2, 0.8) * math.sin(a),
                  r.uniform(0, 6.3)) for a in r.uniform(0, 2 * math.pi, 3)]
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        g = (slope * math.cos(ang), slope * math.sin(ang))
        self.terrain = Terrain(x0, y0, x1, y1, h0 - g[0] * cx - g[1] * cy, g, waves)
        self.add(self.terrain)

    def ground(self, x, y) -> float:
        return float(self.terrain.height(np.array(x), np.array(y))) if self.terrain else 0.0

    # -- walls ----------------------------------------------------------------
    def wall(self, a, b, t, z0, z1, openings=(), kind="wall", material="plaster", ruin=None):
        """A straight wall a→b (centre line), thickness t, from z0 to z1.

        ``ruin`` = (p_full, lo, hi, piece_lo, piece_hi): the wall is cut into
        pieces piece_lo..piece_hi m long whose tops are z1 with probability
        p_full, else uniform in [lo, hi] (absolute heights)."""
        self.notes["walls"] += 1
        self.notes[f"t_{_tbin(t)}"] += 1
        a, b = np.asarray(a, float), np.asarray(b, float)
        L = float(np.linalg.norm(b - a))
        if ruin is None or L < 1e-6:
            return [self.add(Prism(Seg(a, b, t), z0, z1, openings, FABRIC, kind, material))]
        p_full, lo, hi, plo, phi = ruin
        cuts = [0.0]
        while cuts[-1] < L:
            cuts.append(cuts[-1] + self.rng.uniform(plo, phi))
        cuts[-1] = L
        if len(cuts) > 2 and cuts[-1] - cuts[-2] < 0.5:
            cuts.pop(-2)
        ids = []
        d = (b - a) / L
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            top = z1 if self.rng.random() < p_full else self.rng.uniform(lo, hi)
            ops = [Opening(max(o.s0, s0) - s0, min(o.s1, s1) - s0, o.z0, o.z1, o.kind)
                   for o in openings if o.s1 > s0 and o.s0 < s1]
            ids.append(self.add(Prism(Seg(a + d * s0, a + d * s1, t), z0, top, ops, FABRIC, kind, material)))
            self.notes["ruin_pieces"] += 1
        return ids

    def arc_wall(self, c, R, t, a0, span, z0, z1, openings=(), kind="curved", material="stone", ruin=None):
        self.notes["curved_walls"] += 1
        self.notes[f"t_{_tbin(t)}"] += 1
        if ruin is None:
            return [self.add(Prism(Arc(c, R, t, a0, span), z0, z1, openings, FABRIC, kind, material))]
        p_full, lo, hi, plo, phi = ruin
        L = R * span
        cuts = [0.0]
        while cuts[-1] < L:
            cuts.append(cuts[-1] + self.rng.uniform(plo, phi))
        cuts[-1] = L
        ids = []
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            if s1 - s0 < 1e-3:
                continue
            top = z1 if self.rng.random() < p_full else self.rng.uniform(lo, hi)
            ops = [Opening(max(o.s0, s0) - s0, min(o.s1, s1) - s0, o.z0, o.z1, o.kind)
                   for o in openings if o.s1 > s0 and o.s0 < s1]
            ids.append(self.add(Prism(Arc(c, R, t, a0 + s0 / R, (s1 - s0) / R), z0, top, ops, FABRIC, kind, material)))
        return ids

    def column(self, x, y, z0, z1, size, round_=True, material="stone", plinth=True):
        self.notes["columns_round" if round_ else "columns_square"] += 1
        shape = Disc((x, y), size / 2) if round_ else Seg.box(x, y, size, size)
        ids = [self.add(Prism(shape, z0, z1, (), FABRIC, "column", material))]
        if plinth:
            ps = size * 1.35
            ids.append(self.add(Prism(Seg.box(x, y, ps, ps), z0, z0 + 0.3 + (0.3 if z0 < 0 else 0), (),
                                      FABRIC, "plinth", material)))
        return ids

    def slab(self, rect: Rect, z0, z1, holes: Sequence[Rect] = (), kind="slab", material="concrete"):
        """A horizontal slab over ``rect`` minus rectangular ``holes`` (as rectangles)."""
        for r in _rect_minus(rect, holes):
            x0, y0, x1, y1 = r
            if x1 - x0 > 1e-3 and y1 - y0 > 1e-3:
                self.add(Prism(Seg.box((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0), z0, z1, (), FABRIC, kind, material))

    # -- houses ---------------------------------------------------------------
    def house(self, x0, y0, W, D, *, storeys=1, H=(2.6, 3.2), t_ext=(0.3, 0.6), t_int=(0.1, 0.25),
              nx=(1, 2), ny=(1, 2), remove=0.25, floor_top=0.15, slab_t=(0.2, 0.3), roof=False,
              ruin=None, window_p=0.8, ext_doors=2, name="house", stairs=False, min_room=2.3,
              partitions=True, material="plaster", want=None) -> HouseInfo:
        """A rectangular house [x0, x0+W] × [y0, y0+D] with a grid of
        partitions (some segments removed, which turns X junctions into T / L
        junctions and leaves free ends), doors, windows, floor and storey
        slabs, optional stairs and roof.  ``ruin``: see :meth:`wall` (tops
        are relative to the storey floor here).  ``want``: junction kinds that
        must occur (e.g. {"X", "T", "L"}); the partition pattern is redrawn
        until they do."""
        r = self.rng
        te = r.uniform(*t_ext)
        f = [floor_top]
        Hs = []
        slabs = []
        for k in range(storeys):
            Hs.append(r.uniform(*H))
            st = r.uniform(*slab_t)
            slabs.append(st)
            f.append(f[-1] + Hs[-1] + st)
        ceilings = [f[k] + Hs[k] if (k < storeys - 1 or roof) else None for k in range(storeys)]
        top = f[storeys] if roof else f[storeys - 1] + Hs[-1]
        parapet = r.uniform(0.0, 0.6) if roof else 0.0
        ix0, iy0, ix1, iy1 = x0 + te, y0 + te, x0 + W - te, y0 + D - te

        def lines(lo, hi, nrange):
            n = int(r.integers(nrange[0], nrange[1] + 1)) if partitions else 0
            for _ in range(50):
                if n == 0:
                    return []
                pos = np.sort(r.uniform(lo + min_room, hi - min_room, n))
                gaps = np.diff(np.r_[lo, pos, hi])
                if gaps.min() >= min_room:
                    return list(pos)
            return lines(lo, hi, (max(0, n - 1), max(0, n - 1))) if n > 0 else []
        xs = lines(ix0, ix1, nx)
        ys = lines(iy0, iy1, ny)
        tx = [r.uniform(*t_int) for _ in xs]
        ty = [r.uniform(*t_int) for _ in ys]
        # rails: the centre lines that segments run between (perimeter centre lines outside)
        xr = [x0 + te / 2] + xs + [x0 + W - te / 2]
        yr = [y0 + te / 2] + ys + [y0 + D - te / 2]
        xt = [te] + tx + [te]
        yt = [te] + ty + [te]
        info = HouseInfo(name, (x0, y0, x0 + W, y0 + D), f[:storeys], ceilings, [], te, xs, ys)

        # ground floor slab (under the walls too) and storey slabs / roof
        self.slab((x0, y0, x0 + W, y0 + D), -0.4, floor_top, kind="floor")
        stair_rect = None
        stair_parts = None
        if stairs and storeys >= 2:
            stair_parts, stair_rect, hole = self._stairs(xr, yr, xt, yt, f[0], f[1])
        for k in range(storeys):
            if ceilings[k] is None:
                continue
            holes = [hole] if (k == 0 and stair_rect is not None) else []
            self.slab((x0 + te / 2, y0 + te / 2, x0 + W - te / 2, y0 + D - te / 2), ceilings[k], f[k + 1],
                      holes, kind="roof" if k == storeys - 1 else "slab")

        # perimeter walls with windows and doors
        sides = {"S": ((x0, y0 + te / 2), (x0 + W, y0 + te / 2), xr, xt),
                 "N": ((x0 + W, y0 + D - te / 2), (x0, y0 + D - te / 2), xr[::-1], xt[::-1]),
                 "W": ((x0 + te / 2, y0 + D), (x0 + te / 2, y0), yr[::-1], yt[::-1]),
                 "E": ((x0 + W - te / 2, y0), (x0 + W - te / 2, y0 + D), yr, yt)}
        door_sides = list(r.choice(list(sides), size=min(ext_doors, 4), replace=False)) if ext_doors else []
        for side, (a, b, rails, rt) in sides.items():
            a, b = np.asarray(a), np.asarray(b)
            L = float(np.linalg.norm(b - a))
            d = (b - a) / L
            # rail positions along this side (s from a)
            if side in "SN":
                spos = [abs(x - a[0]) for x in rails]
            else:
                spos = [abs(y - a[1]) for y in rails]
            ops = []
            door_span = int(r.integers(0, len(spos) - 1)) if side in door_sides else -1
            for k in range(storeys):
                for j in range(len(spos) - 1):
                    s_lo = spos[j] + rt[j] / 2 + 0.35
                    s_hi = spos[j + 1] - rt[j + 1] / 2 - 0.35
                    if j == 0:
                        s_lo = max(s_lo, te + 0.35)
                    if j == len(spos) - 2:
                        s_hi = min(s_hi, L - te - 0.35)
                    room = s_hi - s_lo
                    if k == 0 and j == door_span and room >= 1.0:
                        w = r.uniform(0.9, min(1.3, room))
                        s0 = r.uniform(s_lo, s_hi - w)
                        ops.append(Opening(s0, s0 + w, f[0], f[0] + r.uniform(2.1, 2.3), "door"))
                        self.notes["doors_ext"] += 1
                        self._keepout_door(a, d, s0, s0 + w, te)
                        continue
                    if room >= 0.8 and r.random() < window_p:
                        w = r.uniform(0.8, min(1.6, room))
                        s0 = r.uniform(s_lo, s_hi - w)
                        sill = f[k] + r.uniform(0.8, 0.92)
                        head = f[k] + min(r.uniform(1.95, 2.15), Hs[k] - 0.25)
                        ops.append(Opening(s0, s0 + w, sill, head, "window"))
                        self.notes["windows"] += 1
            rz = None
            if ruin is not None:
                p_full, lo, hi, plo, phi = ruin
                rz = (p_full, f[0] + lo, f[0] + hi, plo, phi)
            self.wall(a, b, te, -0.5, top + parapet, ops, "wall", material, rz)
        # partitions, per storey
        pattern_tries = 0
        while True:
            keeps = []
            for k in range(storeys):
                kv = [[r.random() >= remove for _ in range(len(yr) - 1)] for _ in xs]
                kh = [[r.random() >= remove for _ in range(len(xr) - 1)] for _ in ys]
                keeps.append((kv, kh))
            junc = _junctions(xs, ys, keeps[0][0], keeps[0][1])
            pattern_tries += 1
            if not want or want <= set(junc) or pattern_tries > 200:
                break
        for kind, n in _junctions_all(xs, ys, keeps).items():
            self.notes[f"junction_{kind}"] += n
        for k in range(storeys):
            kv, kh = keeps[k]
            zb = f[k] - 0.02
            zt = (ceilings[k] + 0.02) if ceilings[k] is not None else f[k] + Hs[k]
            rz = None
            if ruin is not None:
                p_full, lo, hi, plo, phi = ruin
                rz = (p_full, f[k] + lo, f[k] + hi, plo, phi)
            for i, x in enumerate(xs):
                for j in range(len(yr) - 1):
                    if not kv[i][j]:
                        continue
                    a, b = (x, yr[j]), (x, yr[j + 1])
                    ops = self._doors(a, b, yt[j], yt[j + 1], tx[i], f[k], zb)
                    self.wall(a, b, tx[i], zb, zt, ops, "partition", material, rz)
            for j, y in enumerate(ys):
                for i in range(len(xr) - 1):
                    if not kh[j][i]:
                        continue
                    a, b = (xr[i], y), (xr[i + 1], y)
                    ops = self._doors(a, b, xt[i], xt[i + 1], ty[j], f[k], zb)
                    self.wall(a, b, ty[j], zb, zt, ops, "partition", material, rz)
            # rooms: grid cells between wall faces, grouped where a partition is missing
            parent = {}

            def find(c):
                while parent.setdefault(c, c) != c:
                    c = parent[c]
                return c
            for i in range(len(xr) - 1):
                for j in range(len(yr) - 1):
                    find((i, j))
                    if i > 0 and not kv[i - 1][j]:
                        parent[find((i, j))] = find((i - 1, j))
                    if j > 0 and not kh[j - 1][i]:
                        parent[find((i, j))] = find((i, j - 1))
            groups = {}
            for i in range(len(xr) - 1):
                for j in range(len(yr) - 1):
                    rect = (xr[i] + xt[i] / 2, yr[j] + yt[j] / 2, xr[i + 1] - xt[i + 1] / 2, yr[j + 1] - yt[j + 1] / 2)
                    g = groups.setdefault(find((i, j)), len(groups) + 1000 * len(self.houses) + 100 * k)
                    room = Room(rect, f[k], ceilings[k], name, k, g)
                    if stair_rect is not None and k in (0, 1) and _overlap(rect, stair_rect):
                        room.furniture.append(stair_rect)
                    info.rooms.append(room)
                    self.rooms.append(room)
        if stair_parts is not None:
            for shape, z0, z1 in stair_parts:
                self.add(Prism(shape, z0, z1, (), CLUTTER, "stair", "wood", obj=self._stair_obj))
        self.houses.append(info)
        self.notes["storeys"] = max(self.notes["storeys"], storeys)
        return info

    def _doors(self, a, b, ta, tb, t, floor, zb):
        """0 or 1 door in a partition a→b (keeping clear of the junctions)."""
        r = self.rng
        a, b = np.asarray(a, float), np.asarray(b, float)
        L = float(np.linalg.norm(b - a))
        s_lo, s_hi = ta / 2 + 0.3, L - tb / 2 - 0.3
        if s_hi - s_lo < 0.85 or r.random() > 0.75:
            return []
        w = r.uniform(0.8, min(0.95, s_hi - s_lo))
        s0 = r.uniform(s_lo, s_hi - w)
        self.notes["doors"] += 1
        d = (b - a) / L
        self._keepout_door(a, d, s0, s0 + w, t)
        return [Opening(s0, s0 + w, zb - 0.01, floor + r.uniform(2.0, 2.1), "door")]

    def _keepout_door(self, a, d, s0, s1, t, depth=1.0):
        p0 = a + d * (s0 - 0.15)
        p1 = a + d * (s1 + 0.15)
        n = np.array([-d[1], d[0]])
        q = np.array([p0 + n * depth, p0 - n * depth, p1 + n * depth, p1 - n * depth])
        self.keepout.append((q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max()))

    def _stairs(self, xr, yr, xt, yt, f0, f1):
        """A straight solid flight against a cell wall from f0 to f1; returns its
        parts, footprint and the stairwell hole of the slab above."""
        r = self.rng
        rise_total = f1 - f0
        n = int(math.ceil(rise_total / 0.19))
        rise = rise_total / n
        going = r.uniform(0.24, 0.27)
        run = n * going
        width = r.uniform(0.9, 1.1)
        cells = []
        for i in range(len(xr) - 1):
            for j in range(len(yr) - 1):
                rx0, ry0 = xr[i] + xt[i] / 2, yr[j] + yt[j] / 2
                rx1, ry1 = xr[i + 1] - xt[i + 1] / 2, yr[j + 1] - yt[j + 1] / 2
                if rx1 - rx0 >= run + 1.0 and ry1 - ry0 >= 2.2:
                    cells.append((rx0, ry0, rx1, ry1, "x"))
                if ry1 - ry0 >= run + 1.0 and rx1 - rx0 >= 2.2:
                    cells.append((rx0, ry0, rx1, ry1, "y"))
        if not cells:
            return None, None, None
        rx0, ry0, rx1, ry1, ax = cells[int(r.integers(len(cells)))]
        gap = 0.02
        self._stair_obj = self.new_obj()
        parts = []
        s_start = r.uniform(0.3, max(0.31, (rx1 - rx0 if ax == "x" else ry1 - ry0) - run - 0.3))
        for i in range(n):
            a0, a1 = s_start + i * going, s_start + (i + 1) * going
            if ax == "x":
                shape = Seg.box(rx0 + (a0 + a1) / 2, ry0 + gap + width / 2, a1 - a0 + 1e-4, width)
            else:
                shape = Seg.box(rx0 + gap + width / 2, ry0 + (a0 + a1) / 2, width, a1 - a0 + 1e-4)
            parts.append((shape, f0, f0 + (i + 1) * rise))
        if ax == "x":
            foot = (rx0 + s_start, ry0, rx0 + s_start + run, ry0 + gap + width)
            hole = (rx0 + s_start + run - 2.8, ry0 - 0.3, rx0 + s_start + run, ry0 + gap + width + 0.05)
        else:
            foot = (rx0, ry0 + s_start, rx0 + gap + width, ry0 + s_start + run)
            hole = (rx0 - 0.3, ry0 + s_start + run - 2.8, rx0 + gap + width + 0.05, ry0 + s_start + run)
        self.keepout.append((foot[0] - 0.3, foot[1] - 0.3, foot[2] + 0.3, foot[3] + 0.3))
        self.notes["stairs"] += 1
        return parts, foot, hole

    # -- clutter ---------------------------------------------------------------
    def _free(self, shape: Shape2D, z0, z1, margin=0.05) -> bool:
        """No solid but the terrain within ``margin`` of the footprint over [z0, z1], and the
        footprint inside the terrain rectangle."""
        x0, y0, x1, y1 = shape.bbox()
        x0, y0, x1, y1 = x0 - margin, y0 - margin, x1 + margin, y1 + margin
        xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, 0.04), np.arange(y0, y1 + 1e-9, 0.04))
        xs, ys = xs.ravel(), ys.ravel()
        # points of the footprint grown by the margin (approximately: within the bbox and near the shape)
        near = shape.contains(xs, ys)
        if margin > 0:
            for dx, dy in ((margin, 0), (-margin, 0), (0, margin), (0, -margin),
                           (margin * .7, margin * .7), (-margin * .7, margin * .7),
                           (margin * .7, -margin * .7), (-margin * .7, -margin * .7)):
                near |= shape.contains(xs + dx, ys + dy)
        xs, ys = xs[near], ys[near]
        if self.terrain is not None and not (
                (xs >= self.terrain.rect[0]).all() and (xs <= self.terrain.rect[2]).all()
                and (ys >= self.terrain.rect[1]).all() and (ys <= self.terrain.rect[3]).all()):
            return False
        zs = np.linspace(z0 + 0.02, z1 - 0.02, max(2, int((z1 - z0) / 0.25) + 1))
        for s in self.solids:
            if isinstance(s, Terrain):
                continue
            a = s.aabb()
            if a[0] > x1 or a[3] < x0 or a[1] > y1 or a[4] < y0 or a[2] > z1 or a[5] < z0:
                continue
            for z in zs:
                if s.inside(xs, ys, np.full(len(xs), z)).any():
                    return False
        return True

    def item(self, parts, o, eu, ev, cls=CLUTTER, kind="furniture", material="wood"):
        """Boxes (u0, u1, v0, v1, z0, z1) in an item frame: origin o, axes eu (width), ev (depth)."""
        obj = self.new_obj()
        o, eu, ev = np.asarray(o, float), np.asarray(eu, float), np.asarray(ev, float)
        ang = math.atan2(eu[1], eu[0])
        for (u0, u1, v0, v1, z0, z1) in parts:
            c = o + eu * (u0 + u1) / 2 + ev * (v0 + v1) / 2
            self.add(Prism(Seg.box(c[0], c[1], u1 - u0, v1 - v0, ang), z0, z1, (), cls, kind, material, obj))
        self.notes[f"item_{kind}"] += 1
        return obj

    def furnish(self, room: Room, density=1.0):
        """Furniture against the walls and free-standing in one room."""
        r = self.rng
        x0, y0, x1, y1 = room.rect
        f = room.floor
        ceil = room.ceiling if room.ceiling is not None else f + 3.0
        against = [("wardrobe", (1.0, 2.0), (0.55, 0.62), (1.9, min(2.2, ceil - f - 0.05))),
                   ("bookshelf", (0.8, 1.2), (0.28, 0.36), (1.8, min(2.2, ceil - f - 0.05))),
                   ("sofa", (1.8, 2.4), (0.85, 0.95), (0.78, 0.85)),
                   ("bed", (1.4, 1.8), (2.0, 2.1), (0.45, 0.55)),
                   ("desk", (1.2, 1.6), (0.6, 0.7), (0.73, 0.76)),
                   ("cabinet", (0.8, 1.2), (0.42, 0.5), (0.8, 1.2)),
                   ("counter", (1.8, 3.0), (0.6, 0.62), (0.88, 0.92)),
                   ("sideboard", (1.4, 1.8), (0.42, 0.48), (0.7, 0.8))]
        n_against = int(round(r.uniform(1.5, 3.5) * density * min(1.5, (x1 - x0) * (y1 - y0) / 12.0)))
        placed = 0
        for _ in range(n_against * 12):
            if placed >= n_against:
                break
            kind, wr, dr, hr = against[int(r.integers(len(against)))]
            w, d, h = r.uniform(*wr), r.uniform(*dr), r.uniform(*hr)
            side = int(r.integers(4))
            gap = r.uniform(0.005, 0.05)
            if side == 0:     # against the south face, facing +y
                L = x1 - x0
                if L < w + 0.1:
                    continue
                s = r.uniform(x0 + 0.02, x1 - w - 0.02)
                o, eu, ev = (s, y0 + gap), (1, 0), (0, 1)
            elif side == 1:   # north face, facing −y
                L = x1 - x0
                if L < w + 0.1:
                    continue
                s = r.uniform(x0 + w + 0.02, x1 - 0.02)
                o, eu, ev = (s, y1 - gap), (-1, 0), (0, -1)
            elif side == 2:   # west face, facing +x
                L = y1 - y0
                if L < w + 0.1:
                    continue
                s = r.uniform(y0 + w + 0.02, y1 - 0.02)
                o, eu, ev = (x0 + gap, s), (0, -1), (1, 0)
            else:             # east face, facing −x
                L = y1 - y0
                if L < w + 0.1:
                    continue
                s = r.uniform(y0 + 0.02, y1 - w - 0.02)
                o, eu, ev = (x1 - gap, s), (0, 1), (-1, 0)
            o, eu, ev = np.array(o, float), np.array(eu, float), np.array(ev, float)
            q = np.array([o, o + eu * w, o + ev * d, o + eu * w + ev * d])
            fr = (q[:, 0].min(), q[:, 1].min(), q[:, 0].max(), q[:, 1].max())
            if fr[0] < x0 - 1e-6 or fr[2] > x1 + 1e-6 or fr[1] < y0 - 1e-6 or fr[3] > y1 + 1e-6:
                continue
            if any(_overlap(fr, k, 0.0) for k in self.keepout) or any(_overlap(fr, k, 0.08) for k in room.furniture):
                continue
            c = (fr[0] + fr[2]) / 2, (fr[1] + fr[3]) / 2
            if not self._free(Seg.box(c[0], c[1], fr[2] - fr[0], fr[3] - fr[1]), f + 0.01, f + h, 0.0):
                continue      # a window sill or a wall stub in the way
            self.item(_parts(kind, w, d, h, f), o, eu, ev, kind=kind,
                      material={"sofa": "fabric", "bed": "fabric"}.get(kind, "wood"))
            room.furniture.append(fr)
            placed += 1
        # a table with chairs, or a coffee table, in the middle
        cx0, cy0, cx1, cy1 = x0 + 0.9, y0 + 0.9, x1 - 0.9, y1 - 0.9
        if cx1 - cx0 > 1.4 and cy1 - cy0 > 1.0 and r.random() < 0.8 * density + 0.2:
            big = r.random() < 0.6
            w, d = (r.uniform(1.2, 1.8), r.uniform(0.8, 1.0)) if big else (r.uniform(0.9, 1.1), r.uniform(0.5, 0.65))
            h = r.uniform(0.72, 0.76) if big else r.uniform(0.38, 0.45)
            for _ in range(20):
                tx, ty = r.uniform(cx0, max(cx0, cx1 - w)), r.uniform(cy0, max(cy0, cy1 - d))
                fr = (tx, ty, tx + w, ty + d)
                if any(_overlap(fr, k, 0.5) for k in room.furniture) or any(_overlap(fr, k) for k in self.keepout):
                    continue
                self.item(_parts("table", w, d, h, f), (tx, ty), (1, 0), (0, 1), kind="table")
                room.furniture.append(fr)
                if big:
                    for (ox, oy, eu, ev) in _chair_spots(fr, r):
                        cw = 0.45
                        q = np.array([ox, oy]) + np.array(eu) * cw + np.array(ev) * cw
                        cf = (min(ox, q[0]), min(oy, q[1]), max(ox, q[0]), max(oy, q[1]))
                        if cf[0] < x0 + 0.05 or cf[2] > x1 - 0.05 or cf[1] < y0 + 0.05 or cf[3] > y1 - 0.05:
                            continue
                        if any(_overlap(cf, k) for k in self.keepout):
                            continue
                        self.item(_parts("chair", cw, cw, 0.9, f), (ox, oy), eu, ev, kind="chair")
                        room.furniture.append(cf)
                break

    def person(self, x, y, z0, heading=0.0, height=None):
        """Legs, torso, arms, head as rounded prisms (~0.5 m wide, 1.6–1.9 m)."""
        r = self.rng
        h = height or r.uniform(1.6, 1.9)
        k = h / 1.75
        obj = self.new_obj()
        ca, sa = math.cos(heading), math.sin(heading)
        g = lambda u, v: (x + u * ca - v * sa, y + u * sa + v * ca)
        parts = [(RoundRect(g(0, 0.1), 0.15, 0.15, 0.07, heading), z0, z0 + 0.85 * k),
                 (RoundRect(g(0, -0.1), 0.15, 0.15, 0.07, heading), z0, z0 + 0.85 * k),
                 (RoundRect(g(0, 0), 0.25, 0.42, 0.11, heading), z0 + 0.82 * k, z0 + 1.45 * k),
                 (RoundRect(g(0.02, 0.25), 0.1, 0.09, 0.04, heading), z0 + 0.8 * k, z0 + 1.42 * k),
                 (RoundRect(g(0.02, -0.25), 0.1, 0.09, 0.04, heading), z0 + 0.8 * k, z0 + 1.42 * k),
                 (Disc(g(0, 0), 0.1 * k), z0 + 1.45 * k, h + z0)]
        for shape, a, b in parts:
            self.add(Prism(shape, a, b, (), CLUTTER, "person", "cloth", obj))
        self.notes["people"] += 1
        return obj

    def car(self, x, y, heading):
        """A parked car: rounded body, cabin and wheels (~4.5 × 1.8 × 1.5 m)."""
        r = self.rng
        L, Wd = r.uniform(4.2, 4.8), r.uniform(1.75, 1.9)
        z0 = self.ground(x, y) - 0.03
        obj = self.new_obj()
        ca, sa = math.cos(heading), math.sin(heading)
        g = lambda u, v: (x + u * ca - v * sa, y + u * sa + v * ca)
        hb = r.uniform(0.85, 1.0)
        ht = r.uniform(1.4, 1.55)
        parts = [(RoundRect((x, y), L, Wd, 0.35, heading), z0 + 0.32, z0 + hb),
                 (RoundRect(g(-0.15 * L / 4.5, 0), L * 0.55, Wd * 0.9, 0.3, heading), z0 + hb - 0.01, z0 + ht)]
        for su in (-1, 1):
            for sv in (-1, 1):
                parts.append((Seg.box(*g(su * L * 0.33, sv * (Wd / 2 - 0.13)), 0.62, 0.22, heading), z0, z0 + 0.62))
        for shape, a, b in parts:
            self.add(Prism(shape, a, b, (), CLUTTER, "car", "paint", obj))
        self.notes["cars"] += 1
        return obj

    def bush(self, x, y, size=None, height=None, count=None):
        r = self.rng
        a = (size or r.uniform(0.7, 1.3)) / 2
        b = a * r.uniform(0.7, 1.0)
        h = height or r.uniform(0.3, 0.8)
        z0 = self.ground(x, y)
        e = Ellipsoid((x, y, z0 + h * 0.42), (a, b, h * 0.55), r.uniform(0, math.pi), VEGETATION,
                      "bush", "leaf", self.new_obj(), porosity=r.uniform(0.35, 0.6))
        i = self.add(e)
        self.scatters.append(Scatter(i, int(count or r.integers(700, 3200))))
        self.notes["bushes"] += 1
        return i

    def tree(self, x, y):
        r = self.rng
        z0 = self.ground(x, y) - 0.05
        obj = self.new_obj()
        rt = r.uniform(0.1, 0.25)
        ht = r.uniform(2.2, 3.5)
        self.add(Prism(Disc((x, y), rt), z0, z0 + ht + 0.5, (), VEGETATION, "trunk", "bark", obj))
        R = r.uniform(1.5, 3.0)
        hc = r.uniform(1.2, 2.2)
        e = Ellipsoid((x, y, z0 + ht + hc * 0.8), (R, R * r.uniform(0.8, 1.0), hc), r.uniform(0, 3), VEGETATION,
                      "canopy", "leaf", obj, porosity=0.7)
        i = self.add(e)
        self.scatters.append(Scatter(i, int(R * R * hc * 900)))
        self.notes["trees"] += 1

    def place(self, fn, region: Rect, n, fp, z_of=None, tries=60, margin=0.1):
        """Place up to n items ``fn(x, y, heading)`` whose footprint ``fp(x, y, heading)``
        is free within region."""
        r = self.rng
        done = 0
        for _ in range(n * tries):
            if done >= n:
                break
            x, y = r.uniform(region[0], region[2]), r.uniform(region[1], region[3])
            hd = r.uniform(0, 2 * math.pi)
            shape, h = fp(x, y, hd)
            z = self.ground(x, y) if z_of is None else z_of(x, y)
            if not self._free(shape, z + 0.02, z + h, margin):
                continue
            if any(_overlap(shape.bbox(), k) for k in self.keepout):
                continue
            fn(x, y, hd)
            done += 1
        return done

    # -- stations ---------------------------------------------------------------
    def station_at(self, x, y, z, zlo=-1e9, zhi=1e9, rmax=30.0, name=""):
        self.stations.append(Station((float(x), float(y), float(z)), zlo, zhi, rmax, name))

    def stations_in_rooms(self, rooms=None, per_group=1, extra_p=0.3, rmax=25.0):
        r = self.rng
        rooms = self.rooms if rooms is None else rooms
        groups = {}
        for rm in rooms:
            groups.setdefault(rm.group, []).append(rm)
        for g, rms in groups.items():
            n = per_group + (1 if (len(rms) > 1 or r.random() < extra_p) else 0)
            cand = sorted(rms, key=lambda q: -(q.rect[2] - q.rect[0]) * (q.rect[3] - q.rect[1]))
            for k in range(n):
                rm = cand[k % len(cand)]
                self._station_in(rm, rmax)

    def _station_in(self, rm: Room, rmax):
        r = self.rng
        x0, y0, x1, y1 = rm.rect
        for _ in range(200):
            x, y = r.uniform(x0 + 0.5, x1 - 0.5), r.uniform(y0 + 0.5, y1 - 0.5)
            pt = (x - 0.25, y - 0.25, x + 0.25, y + 0.25)
            if any(_overlap(pt, k, 0.2) for k in rm.furniture):
                continue
            z = rm.floor + r.uniform(1.3, 1.7)
            if not self._free(Disc((x, y), 0.2), rm.floor + 0.05, z + 0.2, 0.05):
                continue
            zhi = rm.ceiling + 0.05 if rm.ceiling is not None else 1e9
            self.station_at(x, y, z, rm.floor - 0.05, zhi, rmax, f"{rm.house}_s{rm.storey}")
            return True
        return False

    def stations_around(self, rect: Rect, dist=(2.0, 5.0), step=8.0, rmax=30.0, sides="SNWE"):
        """Exterior stations on a ring around ``rect``."""
        r = self.rng
        x0, y0, x1, y1 = rect
        made = 0
        for side in sides:
            if side in "SN":
                L = x1 - x0
            else:
                L = y1 - y0
            n = max(1, int(round(L / step)))
            for k in range(n):
                s = (k + 0.5) / n * L + r.uniform(-0.2, 0.2) * L / n
                off = r.uniform(*dist)
                for _ in range(30):
                    if side == "S":
                        x, y = x0 + s, y0 - off
                    elif side == "N":
                        x, y = x1 - s, y1 + off
                    elif side == "W":
                        x, y = x0 - off, y1 - s
                    else:
                        x, y = x1 + off, y0 + s
                    z = self.ground(x, y)
                    if self._free(Disc((x, y), 0.3), z + 0.05, z + 1.9, 0.05):
                        self.station_at(x, y, z + r.uniform(1.4, 1.8), rmax=rmax, name=f"out_{side}")
                        made += 1
                        break
                    off = r.uniform(*dist)
                    s = r.uniform(0, L)
        return made


def _tbin(t):
    for lim, name in ((0.15, "lt0.15"), (0.6, "0.15-0.6"), (1.5, "0.6-1.5")):
        if t < lim:
            return name
    return "ge1.5"


def _rect_minus(rect: Rect, holes: Sequence[Rect]) -> List[Rect]:
    out = [rect]
    for h in holes:
        nxt = []
        for r in out:
            if not _overlap(r, h):
                nxt.append(r)
                continue
            x0, y0, x1, y1 = r
            hx0, hy0, hx1, hy1 = max(h[0], x0), max(h[1], y0), min(h[2], x1), min(h[3], y1)
            nxt += [(x0, y0, x1, hy0), (x0, hy1, x1, y1), (x0, hy0, hx0, hy1), (hx1, hy0, x1, hy1)]
        out = [r for r in nxt if r[2] - r[0] > 1e-6 and r[3] - r[1] > 1e-6]
    return out


def _junctions(xs, ys, kv, kh):
    """Junction kinds at the interior grid crossings (and partition ends on the perimeter)."""
    out = Counter()
    nyr = len(ys) + 2
    for i in range(len(xs)):
        for j in range(1, nyr - 1):           # interior rail crossings
            up = kv[i][j] if j < len(kv[i]) else False
            dn = kv[i][j - 1]
            lf = kh[j - 1][i]
            rt = kh[j - 1][i + 1]
            arms = [dn, up, lf, rt]
            k = sum(arms)
            if k == 4:
                out["X"] += 1
            elif k == 3:
                out["T"] += 1
            elif k == 2:
                out["I" if (dn and up) or (lf and rt) else "L"] += 1
            elif k == 1:
                out["free_end"] += 1
        if kv[i][0]:
            out["T"] += 1                     # against the perimeter
        if kv[i][-1]:
            out["T"] += 1
    for j in range(len(ys)):
        if kh[j][0]:
            out["T"] += 1
        if kh[j][-1]:
            out["T"] += 1
    # free ends of horizontals where no vertical line exists are impossible (all crossings are on xs)
    return out


def _junctions_all(xs, ys, keeps):
    out = Counter()
    for kv, kh in keeps:
        out.update(_junctions(xs, ys, kv, kh))
    out["L"] += 4 * len(keeps)                # the perimeter corners
    return out


def _parts(kind, w, d, h, f):
    """Boxes (u0, u1, v0, v1, z0, z1) of an item of furniture, back at v = 0."""
    if kind == "sofa":
        return [(0, w, 0.2, d, f, f + 0.44), (0, w, 0, 0.2, f, f + h),
                (0, 0.18, 0.2, d, f, f + 0.62), (w - 0.18, w, 0.2, d, f, f + 0.62)]
    if kind == "bed":
        return [(0, w, 0.06, d, f, f + h), (0, w, 0, 0.06, f, f + 1.0)]
    if kind == "desk":
        return [(0, w, 0, d, f + h - 0.03, f + h), (0, 0.03, 0, d, f, f + h - 0.03), (w - 0.03, w, 0, d, f, f + h - 0.03)]
    if kind == "counter":
        return [(0, w, 0, d, f, f + h), (0, w, 0, 0.35, f + 1.45, f + 2.15)]
    if kind == "table":
        lg = 0.06
        parts = [(0, w, 0, d, f + h - 0.035, f + h)]
        for u in (0.05, w - 0.05 - lg):
            for v in (0.05, d - 0.05 - lg):
                parts.append((u, u + lg, v, v + lg, f, f + h - 0.035))
        return parts
    if kind == "chair":
        lg = 0.035
        parts = [(0, w, 0, d, f + 0.43, f + 0.46), (0, w, 0, 0.03, f + 0.46, f + h)]
        for u in (0.0, w - lg):
            for v in (0.0, d - lg):
                parts.append((u, u + lg, v, v + lg, f, f + 0.43))
        return parts
    return [(0, w, 0, d, f, f + h)]           # wardrobe, bookshelf, cabinet, sideboard


def _chair_spots(fr, r):
    """(origin, eu, ev) of chairs around a table footprint (back away from the table)."""
    x0, y0, x1, y1 = fr
    out = []
    cw = 0.45
    gap = r.uniform(0.05, 0.25)
    for u in np.linspace(x0 + 0.1, x1 - 0.1 - cw, max(1, int((x1 - x0) / 0.6))):
        out.append((u, y0 - gap - cw, (1, 0), (0, 1)))           # south side, back to the south
        out.append((u + cw, y1 + gap + cw, (-1, 0), (0, -1)))    # north side, back to the north
    keep = [o for o in out if r.random() < 0.75]
    return keep
