"""Small scanned scenes of axis boxes for the fabric/clutter tests: solids are sampled on
their faces where a scanner station sees them (line of sight through the other boxes),
so occlusion, one-sided walls and pockets behind furniture come out as in a real scan.
Imported as ``xs_scenes``."""
import numpy as np

from xs_testutil import box_surface


def _hits(p, s, boxes, eps=1e-4):
    """Per point: does the segment station s -> point p pass through any box's interior?"""
    d = p - s
    blocked = np.zeros(len(p), bool)
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float) + eps, np.asarray(hi, float) - eps
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - s) / d, (hi - s) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        blocked |= (tmax > np.maximum(tmin, 0)) & (tmin < 1 - 1e-6)
    return blocked


def scan(solids, stations, spacing=0.02, seed=0, noise=0.002, keep=None):
    """Points on the faces of ``solids`` ((lo, hi) boxes) seen from any station."""
    rng = np.random.default_rng(seed)
    pts = np.concatenate([box_surface(lo, hi, spacing, rng) for lo, hi in solids])
    # drop samples inside another box (faces where boxes touch or overlap)
    inside = np.zeros(len(pts), bool)
    for lo, hi in solids:
        inside |= np.all((pts > np.add(lo, 1e-6)) & (pts < np.subtract(hi, 1e-6)), axis=1)
    pts = pts[~inside]
    seen = np.zeros(len(pts), bool)
    for s in stations:
        seen |= ~_hits(pts, np.asarray(s, float), solids)
    pts = pts[seen]
    if keep is not None:
        pts = pts[keep(pts)]
    return pts + rng.normal(0, noise, pts.shape)


def plan_truth(boxes, frame, z):
    """Pixels whose centre on the plan z lies inside one of ``boxes``."""
    uc, vc = frame.centres()
    m = np.zeros(frame.shape, bool)
    for lo, hi in boxes:
        if lo[2] <= z < hi[2]:
            m |= (uc >= lo[0]) & (uc < hi[0]) & (vc >= lo[1]) & (vc < hi[1])
    return m


def room(window_sill=None, cupboard=True, sofa=True, outside_station=False, ceiling=2.6):
    """A 6 x 5 m room, walls 0.3 m thick, a door in the south wall, a partition 0.12 m
    thick with a gap; optionally a window in the east wall from ``window_sill`` to 2.1 m,
    a cupboard (2.0 m tall) against the north wall and a sofa (0.8 m) in the room.
    Returns ``(points, fabric boxes, clutter boxes)``."""
    w = 0.3
    fabric = [((-w, -w, -0.2), (6 + w, 0, ceiling)),            # south wall ...
              ((-w, 5, -0.2), (6 + w, 5 + w, ceiling)),         # north
              ((-w, 0, -0.2), (0, 5, ceiling)),                 # west
              ((3.0, 0, -0.2), (3.12, 3.0, ceiling)),           # partition, open to the north
              ((-w, -w, -0.2), (6 + w, 5 + w, 0.0)),            # floor slab
              ((-w, -w, ceiling), (6 + w, 5 + w, ceiling + 0.2))]  # ceiling slab
    # the south wall has a door 1.0 m wide at x 1.0..2.0: split it
    fabric[0:1] = [((-w, -w, -0.2), (1.0, 0, ceiling)), ((2.0, -w, -0.2), (6 + w, 0, ceiling)),
                   ((1.0, -w, 2.1), (2.0, 0, ceiling))]
    if window_sill is None:
        fabric.append(((6, 0, -0.2), (6 + w, 5, ceiling)))
    else:                                                       # a window at y 2..3
        fabric += [((6, 0, -0.2), (6 + w, 2.0, ceiling)), ((6, 3.0, -0.2), (6 + w, 5, ceiling)),
                   ((6, 2.0, -0.2), (6 + w, 3.0, window_sill)), ((6, 2.0, 2.1), (6 + w, 3.0, ceiling))]
    clutter = []
    if cupboard:
        clutter.append(((1.0, 4.4, 0.0), (2.4, 5.0, 2.0)))
    if sofa:
        clutter.append(((4.0, 1.0, 0.0), (5.6, 1.9, 0.8)))
    stations = [(4.5, 3.0, 1.5), (1.5, 1.5, 1.4)]
    if outside_station:
        stations.append((1.5, -4.0, 1.5))
    pts = scan(fabric + clutter, stations)
    return pts, fabric, clutter


def furnished_ply(directory) -> str:
    """The furnished room (:func:`room`: a cupboard and a sofa) scanned from two stations
    inside, 4 cm samples, written as binary PLY into ``directory``; returns its path."""
    import os
    from xsection_addon.core.io.readers.ply import write_ply
    _, fabric, clutter = room(cupboard=True, sofa=True)
    pts = scan(fabric + clutter, [(4.5, 3.0, 1.5), (1.5, 1.5, 1.4)], spacing=0.04)
    path = os.path.join(str(directory), "room.ply")
    write_ply(path, pts)
    return path
