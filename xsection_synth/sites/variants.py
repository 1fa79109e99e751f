"""The variants: one hazard each (so failures are attributable), and
``combined``, a whole site with everything at once.

=================  ==========================================================
variant            what it stresses
=================  ==========================================================
open_cavities      jambs, reveals and wall ends unscanned (cavities open at
                   their ends) and occlusion gaps up to ~1.5 m in faces
junctions          partition grids: X, T and L junctions, thin walls, dense
one_sided          roofless shells scanned from outside only (street scan)
interior_only      a roofed house scanned from inside only
thick_walls        fortification: curtain 1.5–3 m, square and round towers,
                   a gate; a house with 0.6–0.8 m walls
curved             apse, round tower, curved garden wall, curved partition,
                   round columns
bushes             bushes against walls and in the open, trees
furniture          a furnished two-storey house with stairs (scanned inside and out)
people_cars        a street: parked cars, people, ghost points and streaks
                   (houses scanned inside and from the street)
sparse             a compound scanned at 5–6 cm with 1–2 cm range noise
combined           all of it, rotated to an arbitrary bearing, misregistered
oblique            (extra) the junctions layout at an arbitrary bearing
=================  ==========================================================
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Dict

import numpy as np

from .conventions import PlaneSpec
from .geometry import FABRIC, Disc, Opening, Prism, Seg
from .layout import SiteBuilder
from .scan import ScanConfig
from .site import choose_offset, horizontal_clearance

VARIANTS: Dict[str, Callable] = {}
PLAN_HEIGHTS = (0.5, 1.0, 1.5)


def variant(fn):
    VARIANTS[fn.__name__.replace("build_", "")] = fn
    return fn


class Cuts:
    """Collects the named section planes of a site (in site coordinates first)."""

    def __init__(self, b: SiteBuilder):
        self.b = b
        self.items = []   # (name, kind, value, meta); kind 'z' or ('v', N2)

    def plans(self, level, prefix="plan", heights=PLAN_HEIGHTS):
        zmin = self.b.terrain.hrange()[0] - 0.05 if self.b.terrain else -1e9
        for h in heights:
            z = level + h + self.b.rng.uniform(0.0, 0.05)
            hc, hk = horizontal_clearance(self.b.solids, z, zmin)
            self.items.append((f"{prefix}_{h:.1f}", "z", z, {"above_floor": h, "hclear": round(hc, 3),
                                                                "hclear_kind": hk}))

    def vertical(self, name, axis, target, search=1.5):
        N2 = np.array([1.0, 0.0]) if axis == "x" else np.array([0.0, 1.0])
        c, clr = choose_offset(self.b.solids, N2, target, search)
        self.items.append((name, ("v", N2), c, {"clearance": round(clr, 3)}))


def _specs(cuts: Cuts, theta, offset):
    out = {}
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    for name, kind, value, meta in cuts.items:
        if kind == "z":
            out[name] = PlaneSpec(name, "z", float(value + offset[2]), meta=meta)
            continue
        N2 = kind[1]
        if abs(theta) < 1e-12:
            ax = "x" if abs(N2[0]) > 0.5 else "y"
            k = 0 if ax == "x" else 1
            out[name] = PlaneSpec(name, ax, float(value + offset[k]), meta=meta)
        else:
            nw = R @ N2
            ow = R @ (N2 * value) + np.asarray(offset[:2])
            out[name] = PlaneSpec(name, "custom", origin=(float(ow[0]), float(ow[1]), float(offset[2])),
                                  normal=(float(nw[0]), float(nw[1]), 0.0), meta=meta)
    return out


# ----------------------------------------------------------------------------
# variants
# ----------------------------------------------------------------------------
@variant
def build_open_cavities(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(10, 14), r.uniform(8, 11)
    b.set_terrain(-8, -8, W + 8, D + 8)
    h = b.house(0, 0, W, D, H=(2.8, 3.2), t_ext=(0.3, 0.6), t_int=(0.15, 0.3), nx=(1, 2), ny=(1, 1),
                remove=0.1, roof=False)
    b.stations_in_rooms(extra_p=0.0)
    b.stations_around(h.rect, step=7.0)
    cfg = replace(cfg, spacing=r.uniform(0.02, 0.03), reveal_drop=0.9, end_drop=0.9, gap_per_100m2=3.0,
                  gap_size=(0.5, 1.5), strip_share=0.5, noise=r.uniform(0.002, 0.005))
    c = Cuts(b)
    c.plans(h.floors[0])
    c.vertical("vert_x", "x", W * r.uniform(0.3, 0.45))
    c.vertical("vert_y", "y", D * r.uniform(0.55, 0.7))
    return cfg, c


@variant
def build_junctions(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(9, 12), r.uniform(7.5, 10)
    b.set_terrain(-7, -7, W + 7, D + 7)
    h = b.house(0, 0, W, D, H=(2.7, 3.0), t_ext=(0.25, 0.45), t_int=(0.1, 0.2), nx=(2, 2), ny=(2, 2),
                remove=0.3, roof=False, min_room=2.2, want={"X", "T", "L"})
    b.stations_in_rooms(extra_p=0.5)
    b.stations_around(h.rect, step=6.0)
    cfg = replace(cfg, spacing=r.uniform(0.012, 0.02), reveal_drop=0.3, end_drop=0.2, gap_per_100m2=0.5,
                  gap_size=(0.2, 0.6), noise=r.uniform(0.002, 0.004))
    c = Cuts(b)
    c.plans(h.floors[0])
    c.vertical("vert_x", "x", W * r.uniform(0.3, 0.7))
    c.vertical("vert_y", "y", D * r.uniform(0.3, 0.7))
    return cfg, c


@variant
def build_oblique(b: SiteBuilder, cfg: ScanConfig):
    cfg, c = build_junctions(b, cfg)
    return cfg, c


@variant
def build_one_sided(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    x = 0.0
    rects = []
    for k in range(int(r.integers(2, 4))):
        W, D = r.uniform(7, 11), r.uniform(6.5, 9)
        b.house(x, 0, W, D, H=(3.0, 4.0), t_ext=(0.35, 0.8), partitions=False, roof=False,
                ruin=(0.6, 1.6, 3.0, 1.5, 4.0), ext_doors=1, name=f"shell{k}")
        rects.append((x, 0, x + W, D))
        x += W + r.uniform(2.0, 5.0)
    X = x - 2.0
    b.set_terrain(-7, -8, X + 7, 16)
    for rc in rects:
        b.stations_around(rc, dist=(2.5, 6.0), step=6.0, sides="SNWE")
    cfg = replace(cfg, spacing=r.uniform(0.02, 0.04), reveal_drop=0.5, end_drop=0.3, gap_per_100m2=1.0,
                  noise=r.uniform(0.003, 0.008))
    c = Cuts(b)
    c.plans(b.houses[0].floors[0])
    c.vertical("vert_x", "x", (rects[0][0] + rects[0][2]) / 2 + r.uniform(-1, 1))
    c.vertical("vert_y", "y", rects[0][3] * r.uniform(0.4, 0.6))
    return cfg, c


@variant
def build_interior_only(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(10, 14), r.uniform(8, 11)
    b.set_terrain(-4, -4, W + 4, D + 4)
    h = b.house(0, 0, W, D, H=(2.6, 3.1), t_ext=(0.3, 0.6), t_int=(0.12, 0.25), nx=(1, 2), ny=(1, 2),
                remove=0.2, roof=True)
    b.stations_in_rooms(extra_p=0.4)
    cfg = replace(cfg, spacing=r.uniform(0.015, 0.025), reveal_drop=0.3, end_drop=0.2, gap_per_100m2=0.8,
                  noise=r.uniform(0.002, 0.004))
    c = Cuts(b)
    c.plans(h.floors[0])
    c.vertical("vert_x", "x", W * r.uniform(0.3, 0.7))
    c.vertical("vert_y", "y", D * r.uniform(0.3, 0.7))
    return cfg, c


@variant
def build_thick_walls(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    L = r.uniform(18, 26)
    t = r.uniform(1.5, 3.0)
    Hc = r.uniform(4.0, 6.5)
    yc = 0.0
    gw = r.uniform(2.5, 3.8)
    gs = r.uniform(0.35, 0.6) * L
    gate = Opening(gs, gs + gw, 0.0, r.uniform(3.0, min(4.5, Hc - 0.6)), "gate")
    # square tower at the west end (hollow), round tower at the east end
    ts = r.uniform(1.2, 2.0)
    S = r.uniform(5.5, 7.0)
    tx0, ty0 = ts - S, -S / 2          # the tower's east wall spans x in [0, ts]: the curtain starts inside it
    Ht = Hc + r.uniform(0.8, 2.0)
    b.wall((0.0, yc), (L, yc), t, -0.5, Hc, [gate], "curtain", "stone", ruin=(0.5, 2.5, Hc, 3.0, 6.0))
    door = lambda Lw: [Opening(Lw / 2 - 0.5, Lw / 2 + 0.5, 0.0, 2.2, "door")]
    b.wall((tx0, ty0 + ts / 2), (tx0 + S, ty0 + ts / 2), ts, -0.5, Ht, [], "tower", "stone")
    b.wall((tx0 + S, ty0 + S - ts / 2), (tx0, ty0 + S - ts / 2), ts, -0.5, Ht, door(S), "tower", "stone")
    b.wall((tx0 + ts / 2, ty0 + S), (tx0 + ts / 2, ty0), ts, -0.5, Ht, [], "tower", "stone")
    b.wall((tx0 + S - ts / 2, ty0), (tx0 + S - ts / 2, ty0 + S), ts, -0.5, Ht, [], "tower", "stone")
    b.notes["towers_square"] += 1
    Rt = r.uniform(2.6, 3.5)
    tr = r.uniform(1.5, 2.2)
    cxr = L + Rt - tr / 2 + 0.3
    a0 = math.pi / 2 + 0.35
    sd = ((math.radians(70) - a0) % (2 * math.pi)) * Rt          # door towards the bailey (north-east)
    b.arc_wall((cxr, yc), Rt, tr, a0, 2 * math.pi, -0.5, Ht,
               [Opening(sd - 0.5, sd + 0.5, 0.0, 2.2, "door")], "tower", "stone")
    b.notes["towers_round"] += 1
    # a house in the bailey (north) with thick walls
    hx0, hy0 = r.uniform(3, 6), t / 2 + r.uniform(4.0, 6.0)
    hw, hd = r.uniform(8, 10), r.uniform(6, 8)
    h = b.house(hx0, hy0, hw, hd, H=(2.8, 3.2), t_ext=(0.6, 0.8), t_int=(0.3, 0.5), nx=(1, 1), ny=(0, 0),
                roof=False, floor_top=0.1, name="keep_house")
    X0, X1 = tx0 - 8, cxr + Rt + tr + 8
    b.set_terrain(X0, -S - 8, X1, hy0 + hd + 8)
    # stations: field side (south), bailey (north), inside towers and house
    for x in np.linspace(tx0, cxr + Rt, 4):
        b.station_at(x + r.uniform(-1, 1), yc - t / 2 - r.uniform(4, 7), 1.6)
    for x in np.linspace(2, L - 2, 3):
        b.station_at(x + r.uniform(-1, 1), yc + t / 2 + r.uniform(1.5, 3.0), 1.6)
    b.station_at(tx0 + S / 2, ty0 + S / 2, 1.5)
    b.station_at(cxr, yc, 1.5)
    b.stations_in_rooms(extra_p=0.0)
    b.stations_around(h.rect, dist=(1.5, 3.0), step=8, sides="NWE")
    cfg = replace(cfg, spacing=r.uniform(0.03, 0.04), reveal_drop=0.4, end_drop=0.3, gap_per_100m2=1.0,
                  noise=r.uniform(0.003, 0.006))
    c = Cuts(b)
    c.plans(0.0)
    c.vertical("vert_x_curtain", "x", r.uniform(0.15, 0.3) * L if gs > 0.4 * L else r.uniform(0.7, 0.85) * L)
    c.vertical("vert_x_tower", "x", tx0 + S / 2 + r.uniform(-0.5, 0.5))
    c.vertical("vert_y_house", "y", hy0 + hd * r.uniform(0.3, 0.7))
    return cfg, c


@variant
def build_curved(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(10, 14), r.uniform(7, 9)
    t = r.uniform(0.5, 0.7)
    H = r.uniform(3.0, 4.0)
    x0, y0 = 0.0, 0.0
    yc = D / 2
    Ra = D / 2 - t / 2
    # hall: south, north and west walls; the apse closes it to the east
    ops_s = [Opening(W * 0.3, W * 0.3 + 1.2, 1.0, 2.3, "window"), Opening(W * 0.65, W * 0.65 + 1.2, 1.0, 2.3, "window")]
    b.wall((x0, y0 + t / 2), (x0 + W, y0 + t / 2), t, -0.5, H, ops_s, "wall", "stone")
    b.wall((x0 + W, y0 + D - t / 2), (x0, y0 + D - t / 2), t, -0.5, H,
           [Opening(W * 0.4, W * 0.4 + 1.3, 1.0, 2.3, "window")], "wall", "stone")
    b.wall((x0 + t / 2, y0 + D), (x0 + t / 2, y0), t, -0.5, H,
           [Opening(D / 2 - 0.7, D / 2 + 0.7, 0.1, 2.5, "door")], "wall", "stone")
    b.slab((x0, y0, x0 + W, y0 + D), -0.4, 0.1, kind="floor")
    b.arc_wall((x0 + W, yc), Ra, t, -math.pi / 2, math.pi, -0.5, H * r.uniform(0.8, 1.0),
               [Opening(Ra * math.pi * 0.5 - 0.5, Ra * math.pi * 0.5 + 0.5, 1.2, 2.4, "window")], "apse", "stone")
    b.notes["apses"] += 1
    # a curved partition closing the north-west corner (quarter circle, thin)
    ix0, iy1 = x0 + t, y0 + D - t
    Rp = r.uniform(2.0, 2.8)
    tp = r.uniform(0.12, 0.2)
    b.arc_wall((ix0 - tp / 2 * 0, iy1), Rp, tp, -math.pi / 2, math.pi / 2, 0.08, H,
               [Opening(Rp * math.pi / 4 - 0.45, Rp * math.pi / 4 + 0.45, 0.0, 2.05, "door")], "curved_partition", "plaster")
    # round columns in the hall
    ncol = int(r.integers(3, 6))
    for xx in np.linspace(x0 + 3.2, x0 + W - 1.5, ncol):
        b.column(xx, y0 + t + r.uniform(1.4, 1.8), 0.1, H - 0.3, r.uniform(0.35, 0.6), True, "stone", plinth=True)
    # a round tower (thin ring) and a curved garden wall, south
    Rt = r.uniform(2.0, 3.0)
    tt = r.uniform(0.35, 0.5)
    tcx, tcy = x0 + r.uniform(2, W - 4), y0 - r.uniform(6, 8)
    b.arc_wall((tcx, tcy), Rt, tt, math.pi / 2 - 0.25, 2 * math.pi, -0.5, r.uniform(3.0, 5.0),
               [Opening(0.0, 0.5 * Rt, 0.0, 2.1, "door"), Opening(Rt * 2.5, Rt * 2.5 + 0.8, 1.0, 1.9, "window")], "tower", "stone")
    Rg = r.uniform(6, 12)
    tg = r.uniform(0.3, 0.5)
    span = math.radians(r.uniform(50, 100))
    gcx, gcy = x0 + W + r.uniform(3, 5), y0 - r.uniform(1, 3) + Rg
    b.arc_wall((gcx, gcy), Rg, tg, -math.pi / 2 - span / 2 + 0.3, span, -0.5, 2.3, [], "garden_wall", "stone",
               ruin=(0.5, 1.2, 2.3, 1.0, 3.0))
    b.set_terrain(x0 - 8, tcy - Rt - 7, x0 + W + Ra + t + 10, y0 + D + 7)
    b.station_at(x0 + W * 0.5, yc + r.uniform(-0.5, 0.5), 1.6, rmax=25)
    b.station_at(x0 + W + Ra * 0.3, yc, 1.6, rmax=25)
    b.station_at(ix0 + Rp * 0.35, iy1 - Rp * 0.35, 1.5, rmax=25)
    b.station_at(tcx, tcy, 1.5, rmax=25)
    b.stations_around((x0, y0, x0 + W + Ra + t, y0 + D), dist=(2.0, 4.0), step=6)
    b.station_at(tcx - Rt - 3, tcy, 1.6)
    b.station_at(gcx, gcy - Rg + 2.5, 1.6)
    cfg = replace(cfg, spacing=r.uniform(0.02, 0.03), reveal_drop=0.4, end_drop=0.3, gap_per_100m2=1.0,
                  noise=r.uniform(0.002, 0.005))
    c = Cuts(b)
    c.plans(0.1)
    c.vertical("vert_y_apse", "y", yc + r.uniform(-0.3, 0.3), search=0.8)
    c.vertical("vert_x_tower", "x", tcx + r.uniform(-0.3, 0.3), search=0.6)
    return cfg, c


def _bushes_near_walls(b: SiteBuilder, n, gap=(0.02, 0.3)):
    r = b.rng
    walls = [s for s in b.solids if isinstance(s, Prism) and s.cls == FABRIC and isinstance(s.shape, Seg)
             and s.kind in ("wall", "partition", "enclosure") and s.shape.L > 1.5]
    done = 0
    for _ in range(n * 30):
        if done >= n or not walls:
            break
        w = walls[int(r.integers(len(walls)))]
        size = r.uniform(0.7, 1.3)
        side = 1 if r.random() < 0.5 else -1
        s = r.uniform(0.5, w.shape.L - 0.5)
        off = w.shape.t / 2 + r.uniform(*gap) + size / 2
        x, y = w.shape.point(s, side * off)
        if b.terrain is not None:
            x0, y0, x1, y1 = b.terrain.rect
            if not (x0 + 1 < x < x1 - 1 and y0 + 1 < y < y1 - 1):
                continue
        z = b.ground(x, y)
        if not b._free(Disc((x, y), size / 2), z + 0.02, z + 0.9, 0.03):
            continue
        b.bush(x, y, size)
        done += 1
    return done


@variant
def build_bushes(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(9, 12), r.uniform(7, 9)
    m = r.uniform(4, 6)
    b.set_terrain(-m - 7, -m - 7, W + m + 7, D + m + 7)
    h = b.house(0, 0, W, D, H=(2.7, 3.0), t_ext=(0.35, 0.55), t_int=(0.15, 0.25), nx=(1, 1), ny=(0, 1),
                roof=False, ruin=(0.6, 1.5, 3.0, 1.5, 4.0))
    te = r.uniform(0.4, 0.6)
    He = r.uniform(1.8, 2.5)
    X0, Y0, X1, Y1 = -m, -m, W + m, D + m
    gate = lambda L: [Opening(L / 2 - 1.2, L / 2 + 1.2, -0.6, 3.0, "gate")]
    rz = (0.5, 1.0, He, 1.5, 4.0)
    b.wall((X0, Y0 + te / 2), (X1, Y0 + te / 2), te, -0.5, He, gate(X1 - X0), "enclosure", "stone", rz)
    b.wall((X1, Y1 - te / 2), (X0, Y1 - te / 2), te, -0.5, He, [], "enclosure", "stone", rz)
    b.wall((X0 + te / 2, Y1), (X0 + te / 2, Y0), te, -0.5, He, [], "enclosure", "stone", rz)
    b.wall((X1 - te / 2, Y0), (X1 - te / 2, Y1), te, -0.5, He, [], "enclosure", "stone", rz)
    n_near = int(r.integers(14, 24))
    _bushes_near_walls(b, n_near)
    b.place(lambda x, y, hd: b.bush(x, y), (X0 + te, Y0 + te, X1 - te, Y1 - te), int(r.integers(8, 16)),
            lambda x, y, hd: (Disc((x, y), 0.6), 0.9))
    b.place(lambda x, y, hd: b.bush(x, y), (X0 - 6, Y0 - 6, X1 + 6, Y1 + 6), int(r.integers(6, 12)),
            lambda x, y, hd: (Disc((x, y), 0.6), 0.9))
    b.place(lambda x, y, hd: b.tree(x, y), (X0 + 1.5, Y0 + 1.5, X1 - 1.5, Y1 - 1.5), int(r.integers(2, 4)),
            lambda x, y, hd: (Disc((x, y), 0.5), 2.0), margin=0.8)
    b.stations_in_rooms(extra_p=0.0)
    b.stations_around(h.rect, dist=(1.5, m - 1.0), step=6.0)
    b.stations_around((X0, Y0, X1, Y1), dist=(2.0, 4.0), step=9.0)
    cfg = replace(cfg, spacing=r.uniform(0.02, 0.03), reveal_drop=0.3, end_drop=0.2, gap_per_100m2=0.5,
                  noise=r.uniform(0.002, 0.005))
    c = Cuts(b)
    c.plans(0.0, heights=(0.5, 1.0, 1.5))
    # vertical cuts through bushes that stand near walls
    bushes = [s for s in b.solids if getattr(s, "kind", "") == "bush"]
    if bushes:
        bx = bushes[int(r.integers(len(bushes)))]
        c.vertical("vert_x_bush", "x", float(bx.c[0]), search=0.3)
        by = bushes[int(r.integers(len(bushes)))]
        c.vertical("vert_y_bush", "y", float(by.c[1]), search=0.3)
    return cfg, c


@variant
def build_sparse(b: SiteBuilder, cfg: ScanConfig):
    """A compound (house with partitions, enclosure, columns) scanned sparsely
    (5–6 cm) with 1–2 cm of range noise."""
    r = b.rng
    W, D = r.uniform(10, 13), r.uniform(8, 10)
    m = r.uniform(4, 6)
    b.set_terrain(-m - 6, -m - 6, W + m + 6, D + m + 6)
    h = b.house(0, 0, W, D, H=(2.8, 3.2), t_ext=(0.35, 0.6), t_int=(0.15, 0.3), nx=(1, 2), ny=(1, 1),
                roof=False, ruin=(0.6, 1.5, 3.2, 1.5, 4.0))
    te = r.uniform(0.4, 0.7)
    X0, Y0, X1, Y1 = -m, -m, W + m, D + m
    rz = (0.5, 1.0, 2.4, 1.5, 4.0)
    b.wall((X0, Y0 + te / 2), (X1, Y0 + te / 2), te, -0.5, 2.4,
           [Opening((X1 - X0) / 2 - 1.2, (X1 - X0) / 2 + 1.2, -0.6, 3.0, "gate")], "enclosure", "stone", rz)
    b.wall((X1, Y1 - te / 2), (X0, Y1 - te / 2), te, -0.5, 2.4, [], "enclosure", "stone", rz)
    b.wall((X0 + te / 2, Y1), (X0 + te / 2, Y0), te, -0.5, 2.4, [], "enclosure", "stone", rz)
    b.wall((X1 - te / 2, Y0), (X1 - te / 2, Y1), te, -0.5, 2.4, [], "enclosure", "stone", rz)
    for k, xx in enumerate(np.linspace(1.5, W - 1.5, int(r.integers(3, 5)))):
        b.column(xx, Y0 + te + r.uniform(1.5, 2.5), 0.0, r.uniform(2.0, 3.5), r.uniform(0.4, 0.7), k % 2 == 0)
    b.stations_in_rooms(extra_p=0.0)
    b.stations_around(h.rect, dist=(1.5, m - 1.0), step=6.0)
    b.stations_around((X0, Y0, X1, Y1), dist=(2.0, 4.0), step=9.0)
    cfg = replace(cfg, spacing=r.uniform(0.05, 0.06), ref_range=8.0, noise=r.uniform(0.01, 0.02),
                  noise_per_10m=0.004, reveal_drop=0.3, end_drop=0.2, gap_per_100m2=0.5)
    c = Cuts(b)
    c.plans(h.floors[0])
    c.vertical("vert_x", "x", W * r.uniform(0.3, 0.7))
    c.vertical("vert_y", "y", D * r.uniform(0.3, 0.7))
    return cfg, c


@variant
def build_furniture(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    W, D = r.uniform(11, 14), r.uniform(9, 11)
    b.set_terrain(-4, -4, W + 4, D + 4)
    h = b.house(0, 0, W, D, storeys=2, H=(2.6, 3.0), t_ext=(0.3, 0.5), t_int=(0.1, 0.2), nx=(1, 2), ny=(1, 1),
                remove=0.15, roof=True, stairs=True, min_room=2.6)
    for rm in h.rooms:
        b.furnish(rm, density=1.2)
    for k, rm in enumerate(r.permutation(len(h.rooms))[:3]):
        room = h.rooms[rm]
        x0, y0, x1, y1 = room.rect
        b.place(lambda x, y, hd, f=room.floor: b.person(x, y, f, hd), (x0 + 0.4, y0 + 0.4, x1 - 0.4, y1 - 0.4), 1,
                lambda x, y, hd: (Disc((x, y), 0.3), 1.8), z_of=lambda x, y, f=room.floor: f, margin=0.1)
    b.stations_in_rooms(extra_p=0.5)
    b.stations_around(h.rect, dist=(1.5, 3.5), step=7.0)     # both faces of the perimeter walls are scanned
    cfg = replace(cfg, spacing=r.uniform(0.015, 0.025), reveal_drop=0.3, end_drop=0.2, gap_per_100m2=0.5,
                  noise=r.uniform(0.002, 0.004))
    c = Cuts(b)
    c.plans(h.floors[0])
    c.plans(h.floors[1], prefix="plan_up", heights=(1.0,))
    c.vertical("vert_x", "x", W * r.uniform(0.3, 0.7))
    c.vertical("vert_y", "y", D * r.uniform(0.3, 0.7))
    return cfg, c


@variant
def build_people_cars(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    walk = r.uniform(1.5, 2.5)
    street_w = 2 * (walk + r.uniform(3.2, 4.5))
    x = 0.0
    north, south = [], []
    while x < 26:
        W, D = r.uniform(7, 10), r.uniform(6.5, 9)
        b.house(x, street_w / 2, W, D, H=(2.8, 3.2), t_ext=(0.3, 0.5), t_int=(0.12, 0.2), nx=(0, 1), ny=(0, 1),
                roof=True, name=f"north{len(north)}")
        north.append((x, street_w / 2, x + W, street_w / 2 + D))
        x += W + r.uniform(0.0, 3.0)
    X = x
    x = r.uniform(-2, 2)
    while x < X - 6:
        W, D = r.uniform(7, 12), r.uniform(6, 8)
        b.house(x, -street_w / 2 - D, W, D, H=(2.8, 3.4), t_ext=(0.3, 0.6), partitions=False, roof=False,
                ruin=(0.7, 1.8, 3.4, 2.0, 4.0), name=f"south{len(south)}")
        south.append((x, -street_w / 2 - D, x + W, -street_w / 2))
        x += W + r.uniform(1.0, 4.0)
    b.set_terrain(-6, -street_w / 2 - 14, X + 6, street_w / 2 + 14)
    # parked cars along both kerbs (bumper to bumper, some gaps), people on the walks and in the street
    for side in (1, -1):
        yk = side * (street_w / 2 - walk - 1.0)
        xx = r.uniform(-1, 2)
        while xx < X - 3:
            if r.random() < 0.8:
                b.car(xx + 2.3, yk + r.uniform(-0.15, 0.15), 0.0 if r.random() < 0.5 else math.pi)
            xx += r.uniform(5.0, 6.5)
    npeople = int(r.integers(8, 15))
    b.place(lambda x, y, hd: b.person(x, y, b.ground(x, y) - 0.02, hd),
            (0, street_w / 2 - walk, X, street_w / 2 - 0.2), npeople // 3, lambda x, y, hd: (Disc((x, y), 0.3), 1.8),
            margin=0.15)
    b.place(lambda x, y, hd: b.person(x, y, b.ground(x, y) - 0.02, hd),
            (0, -street_w / 2 + 0.2, X, -street_w / 2 + walk), npeople // 3, lambda x, y, hd: (Disc((x, y), 0.3), 1.8),
            margin=0.15)
    b.place(lambda x, y, hd: b.person(x, y, b.ground(x, y) - 0.02, hd),
            (0, -street_w / 2 + walk, X, street_w / 2 - walk), npeople - 2 * (npeople // 3),
            lambda x, y, hd: (Disc((x, y), 0.3), 1.8), margin=0.3)
    for k, xx in enumerate(np.arange(1.0, X - 0.5, r.uniform(4.0, 5.0))):
        for _ in range(20):
            y = (1 if k % 2 else -1) * r.uniform(0.3, 1.5)
            z = b.ground(xx, y)
            if b._free(Disc((xx, y), 0.3), z + 0.05, z + 1.9, 0.05):
                b.station_at(xx, y, z + r.uniform(1.5, 1.9))
                break
    for k in range(3):
        a = r.uniform(0, X - 6)
        b.streaks.append((a, r.uniform(-2, 2), a + r.uniform(3, 8), r.uniform(-2, 2), b.ground(a, 0)))
    b.stations_in_rooms(extra_p=0.0)     # every house scanned inside too: walls are seen from both faces
    b.stations_around((0, -street_w / 2 - 9, X, street_w / 2 + 9), dist=(2.0, 4.0), step=9.0, sides="SN")
    cfg = replace(cfg, spacing=r.uniform(0.025, 0.04), reveal_drop=0.4, end_drop=0.3, gap_per_100m2=1.0,
                  ghost_per_m3=0.02, edge_ghost_share=0.003, streaks=3, noise=r.uniform(0.003, 0.008))
    c = Cuts(b)
    c.plans(0.0)
    nr = north[0]
    c.vertical("vert_x_across", "x", (nr[0] + nr[2]) / 2 + r.uniform(-1, 1))
    c.vertical("vert_y_north", "y", nr[1] + (nr[3] - nr[1]) * r.uniform(0.35, 0.65))
    return cfg, c


@variant
def build_combined(b: SiteBuilder, cfg: ScanConfig):
    r = b.rng
    # the house: two storeys, furnished, stairs, roof
    W, D = r.uniform(10, 13), r.uniform(8, 10)
    h = b.house(0, 0, W, D, storeys=2, H=(2.6, 3.0), t_ext=(0.3, 0.55), t_int=(0.1, 0.2), nx=(1, 2), ny=(1, 1),
                remove=0.2, roof=True, stairs=True, min_room=2.6)
    for rm in h.rooms:
        b.furnish(rm, density=1.0)
    # a ruined compound east of it: enclosure, columns, an apse, a curtain wall with a round tower
    cx0, cy0 = W, -r.uniform(2, 4)
    CW, CD = r.uniform(16, 22), D + r.uniform(4, 8)
    te = r.uniform(0.5, 0.8)
    rz = (0.45, 1.0, 3.0, 1.5, 4.0)
    tc = r.uniform(1.8, 2.6)
    Rt, tr = r.uniform(2.5, 3.2), r.uniform(1.5, 2.0)
    tcx, tcy = cx0 + CW + Rt - tr / 2 + 0.2, cy0 + tc / 2          # round tower at the curtain's east end
    Ra = r.uniform(2.5, 3.5)
    ta = r.uniform(0.6, 0.9)
    acx = cx0 + CW * 0.5                                            # apse off the north enclosure wall
    ri = Ra - ta / 2
    b.wall((cx0, cy0 + CD - te / 2), (tcx + te / 2, cy0 + CD - te / 2), te, -0.5, 3.0,
           [Opening(CW * 0.15, CW * 0.15 + 1.4, -0.6, 2.4, "gate"),
            Opening(acx - ri - cx0, acx + ri - cx0, -0.6, 4.0, "apse_arch")], "enclosure", "stone", rz)
    b.wall((cx0 - 0.01, cy0 + tc / 2), (cx0 + CW, cy0 + tc / 2), tc, -0.5, r.uniform(4.5, 6.0),
           [Opening(CW * 0.55, CW * 0.55 + 3.0, -0.6, 3.5, "gate")], "curtain", "stone", (0.5, 2.5, 5.0, 3.0, 6.0))
    a0 = math.pi / 2 + 0.4
    sd = ((math.radians(135) - a0) % (2 * math.pi)) * Rt
    b.arc_wall((tcx, tcy), Rt, tr, a0, 2 * math.pi, -0.5, 6.5,
               [Opening(sd - 0.5, sd + 0.5, 0.0, 2.2, "door")], "tower", "stone")
    b.wall((tcx, tcy + Rt), (tcx, cy0 + CD), te, -0.5, 3.0, [], "enclosure", "stone", rz)
    b.arc_wall((acx, cy0 + CD), Ra, ta, 0.0, math.pi, -0.5, 3.2, [], "apse", "stone", (0.5, 1.2, 3.2, 1.0, 2.5))
    ncol = int(r.integers(4, 7))
    for k, xx in enumerate(np.linspace(cx0 + 2.5, cx0 + CW - 2.5, ncol)):
        b.column(xx, cy0 + CD * r.uniform(0.45, 0.55), 0.0, r.uniform(1.2, 3.5), r.uniform(0.35, 0.7), k % 2 == 0)
    X0, Y0, X1, Y1 = -14, cy0 - 12, cx0 + CW + 2 * Rt + 8, cy0 + CD + Ra + 8
    b.set_terrain(X0, Y0, X1, Y1)
    # vegetation, cars on a road west of the house, people
    _bushes_near_walls(b, int(r.integers(10, 18)))
    b.place(lambda x, y, hd: b.bush(x, y), (cx0 + te, cy0 + tc, cx0 + CW - te, cy0 + CD - te), int(r.integers(5, 10)),
            lambda x, y, hd: (Disc((x, y), 0.6), 0.9))
    b.place(lambda x, y, hd: b.tree(x, y), (X0 + 2, Y0 + 2, X1 - 2, Y1 - 2), int(r.integers(3, 6)),
            lambda x, y, hd: (Disc((x, y), 0.5), 2.0), margin=0.8)
    for yy in np.arange(cy0 - 1, D + 3, r.uniform(5.0, 6.0)):
        if r.random() < 0.8:
            b.car(-r.uniform(5.5, 7.0), yy + 2.3, math.pi / 2 + (math.pi if r.random() < 0.5 else 0.0))
    b.place(lambda x, y, hd: b.person(x, y, b.ground(x, y) - 0.02, hd), (X0 + 3, Y0 + 3, X1 - 3, Y1 - 3),
            int(r.integers(6, 11)), lambda x, y, hd: (Disc((x, y), 0.3), 1.8), margin=0.3)
    for k in range(2):
        a = r.uniform(cx0 + 2, cx0 + CW - 8)
        b.streaks.append((a, cy0 + tc + 1.5, a + r.uniform(3, 6), cy0 + tc + 2.5, b.ground(a, cy0 + tc + 2)))
    # stations: rooms, courtyard, around
    b.stations_in_rooms(extra_p=0.3)
    for k in range(int(r.integers(4, 7))):
        for _ in range(40):
            x, y = r.uniform(cx0 + 1.5, cx0 + CW - 1.5), r.uniform(cy0 + tc + 1.0, cy0 + CD - 1.0)
            z = b.ground(x, y)
            if b._free(Disc((x, y), 0.4), z + 0.05, z + 1.9, 0.1):
                b.station_at(x, y, z + r.uniform(1.4, 1.8))
                break
    b.stations_around((0, cy0, cx0 + CW + 2 * Rt, cy0 + CD + Ra), dist=(2.5, 6.0), step=10.0)
    b.station_at(tcx, tcy, 1.5)
    cfg = replace(cfg, spacing=r.uniform(0.03, 0.045), reveal_drop=0.5, end_drop=0.4, gap_per_100m2=1.5,
                  gap_size=(0.3, 1.4), ghost_per_m3=0.01, edge_ghost_share=0.002, streaks=2, misreg=0.003,
                  noise=r.uniform(0.003, 0.008))
    c = Cuts(b)
    c.plans(h.floors[0])
    c.plans(h.floors[1], prefix="plan_up", heights=(1.0,))
    c.vertical("vert_x_house", "x", W * r.uniform(0.3, 0.7))
    c.vertical("vert_x_compound", "x", cx0 + CW * r.uniform(0.2, 0.4))
    c.vertical("vert_y_compound", "y", cy0 + CD * r.uniform(0.4, 0.6))
    return cfg, c


@variant
def build_sanity_box(b: SiteBuilder, cfg: ScanConfig):
    """Truth check (not a benchmark variant): one box wall 6 × 0.4 × 3 m on flat
    ground, dense noise-free points, every face scanned, no defects."""
    r = b.rng
    x0, y0 = r.uniform(-0.3, 0.3), r.uniform(-0.3, 0.3)
    b.terrain = None
    b.set_terrain(x0 - 4, y0 - 4, x0 + 10, y0 + 4.4, slope=0.0, wave=0.0)
    b.wall((x0, y0 + 0.2), (x0 + 6, y0 + 0.2), 0.4, -0.5, 3.0, [], "wall", "plaster")
    for (x, y) in ((x0 - 2, y0 - 2), (x0 + 8, y0 - 2), (x0 + 8, y0 + 2.4), (x0 - 2, y0 + 2.4), (x0 + 3, y0 - 2.5),
                   (x0 + 3, y0 + 2.9)):
        b.station_at(x, y, 1.6)
    b.station_at(x0 + 1.5, y0 - 2.5, 5.0)       # elevated stations see the top
    b.station_at(x0 + 4.5, y0 + 2.9, 5.0)
    cfg = replace(cfg, spacing=0.008, ref_range=100.0, noise=0.0, noise_per_10m=0.0, outlier_share=0.0,
                  reveal_drop=0.0, end_drop=0.0, gap_per_100m2=0.0, ghost_per_m3=0.0, edge_ghost_share=0.0)
    c = Cuts(b)
    c.plans(0.0, heights=(1.5,))
    c.vertical("vert_x", "x", x0 + 3.0, search=0.1)
    c.vertical("vert_y", "y", y0 + 0.2, search=0.01)
    return cfg, c
