"""Vector outlines of a section mask: closed polygons in plane metres.

The boundary is traced **between pixel corners** (the crack boundary), so a
traced region covers exactly the pixels of the mask: its area is the pixel
count × p², and a point-in-polygon test at the pixel centres gives the mask
back pixel for pixel.  (``cv2.findContours`` traces the *centres* of the
boundary pixels instead, half a pixel inside the true edge; we keep OpenCV for
the connected-component labels and the Douglas–Peucker simplification.)

Conventions
-----------
* Pixel corner (x, y) — x = column edge 0..W, y = row edge 0..H, row 0 at the
  top — maps to plane metres ``u = u0 + x·p``, ``v = v0 − y·p`` (the
  geotransform of ``section.json``); ``world = origin + u·U + v·V``.
* The foreground is 8-connected and the background 4-connected, as in the
  hole fill: two section pixels touching at a corner are one region, two
  background pixels touching at a corner are two holes.
* A :class:`Region` is one 8-connected piece of the section: an ``outer``
  ring, counter-clockwise in (u, v), and its ``holes``, clockwise.  Rings are
  not closed explicitly (the last vertex is not repeated).  An island inside a
  hole is a region of its own, so even-odd filling of all rings and
  "outer minus holes" per region give the same area.

Simplification is Douglas–Peucker (``cv2.approxPolyDP``) on each ring with a
tolerance in metres (default half a pixel); vertices stay on pixel corners.
Tolerance 0 keeps every corner of the staircase (collinear runs merged).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..errors import XSectionError
from ..section.plane import Plane
from ..section.raster import Frame

#: default simplification tolerance, in pixels
DEFAULT_TOLERANCE_PX = 0.5

# edge directions in pixel coordinates (y down): east, south, west, north (clockwise on screen)
_E, _S, _W, _N = 0, 1, 2, 3


@dataclass
class Region:
    """One 8-connected piece of the section, in plane metres (u, v)."""

    outer: np.ndarray                      # (N, 2) float64, counter-clockwise
    holes: List[np.ndarray] = field(default_factory=list)   # (M, 2) float64, clockwise
    #: exact area of the traced pixels (m²): before simplification
    pixel_area: float = 0.0

    @property
    def area(self) -> float:
        """Area of the (simplified) polygon, outer minus holes, m²."""
        return ring_area(self.outer) + sum(ring_area(h) for h in self.holes)

    def rings(self) -> List[np.ndarray]:
        return [self.outer] + list(self.holes)

    @property
    def bounds(self) -> Tuple[float, float, float, float]:
        return (float(self.outer[:, 0].min()), float(self.outer[:, 1].min()),
                float(self.outer[:, 0].max()), float(self.outer[:, 1].max()))


@dataclass
class Outline:
    """All regions of a section with the plane and grid they came from."""

    regions: List[Region]
    plane: Plane
    frame: Frame
    tolerance: float                        # metres

    def __len__(self):
        return len(self.regions)

    def rings(self) -> List[np.ndarray]:
        return [r for reg in self.regions for r in reg.rings()]

    @property
    def hole_count(self) -> int:
        return sum(len(r.holes) for r in self.regions)

    @property
    def area(self) -> float:
        return float(sum(r.area for r in self.regions))

    @property
    def pixel_area(self) -> float:
        return float(sum(r.pixel_area for r in self.regions))

    @property
    def vertex_count(self) -> int:
        return int(sum(len(r) for r in self.rings()))

    def bounds(self) -> Optional[Tuple[float, float, float, float]]:
        """(u_min, v_min, u_max, v_max) of all regions, or None when empty."""
        if not self.regions:
            return None
        b = np.array([r.bounds for r in self.regions])
        return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))

    def world(self, shift: Optional[Sequence[float]] = None) -> List[Tuple[np.ndarray, List[np.ndarray]]]:
        """Every region as ``(outer, holes)`` of (N, 3) float64 3-D points.

        File coordinates (the survey's own system, global shift included) by
        default; pass the cloud's ``shift`` to get the local coordinates a
        Blender scene uses (``file − shift``).
        """
        return [(ring_world(reg.outer, self.plane, shift), [ring_world(h, self.plane, shift) for h in reg.holes])
                for reg in self.regions]

    def to_dict(self, world: bool = True) -> dict:
        """JSON-ready: plane, tolerance and every ring in plane metres (and world)."""
        out = {"plane": self.plane.to_dict(), "geotransform": self.frame.geotransform,
               "tolerance_m": float(self.tolerance), "regions": []}
        for reg in self.regions:
            d = {"outer": reg.outer.tolist(), "holes": [h.tolist() for h in reg.holes],
                 "area_m2": round(reg.area, 6), "pixel_area_m2": round(reg.pixel_area, 6)}
            if world:
                d["outer_world"] = ring_world(reg.outer, self.plane).tolist()
                d["holes_world"] = [ring_world(h, self.plane).tolist() for h in reg.holes]
            out["regions"].append(d)
        return out


def ring_area(ring: np.ndarray) -> float:
    """Signed shoelace area (positive = counter-clockwise in (u, v))."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ring_world(ring: np.ndarray, plane: Plane, shift: Optional[Sequence[float]] = None) -> np.ndarray:
    """(N, 3) file coordinates of a ring in plane metres (minus ``shift`` if given)."""
    w = plane.world(ring[:, 0], ring[:, 1])
    if shift is not None:
        w = w - np.asarray(shift, dtype=np.float64)
    return w


# ---------------------------------------------------------------------------
# tracing
# ---------------------------------------------------------------------------
def trace_mask(mask: np.ndarray) -> List[Tuple[np.ndarray, List[np.ndarray], int]]:
    """Crack boundaries of the non-zero pixels of ``mask``.

    Returns ``[(outer, holes, pixels)]`` per 8-connected component, rings as
    (N, 2) int64 pixel-corner coordinates (x = column edge, y = row edge; only
    the corners where the boundary turns), outer clockwise on screen (y down),
    holes counter-clockwise, and the component's pixel count.
    """
    m = np.asarray(mask) > 0
    if m.ndim != 2:
        raise XSectionError(f"a mask must be a 2-D image, got shape {m.shape}")
    H, W = m.shape
    if not m.any():
        return []
    P = np.pad(m, 1)
    stride = W + 3                       # corners of the padded grid: (W + 3) x (H + 3)
    sx, sy, dirs, pr, pc = [], [], [], [], []

    # each boundary edge keeps its section pixel on the right (screen coordinates)
    top = P[1:, :] & ~P[:-1, :]           # pixel (r+1, c) fg, (r, c) bg
    r, c = np.nonzero(top)
    sx.append(c); sy.append(r + 1); dirs.append(np.full(len(r), _E, np.int8)); pr.append(r + 1); pc.append(c)
    bot = P[:-1, :] & ~P[1:, :]           # pixel (r, c) fg, (r+1, c) bg
    r, c = np.nonzero(bot)
    sx.append(c + 1); sy.append(r + 1); dirs.append(np.full(len(r), _W, np.int8)); pr.append(r); pc.append(c)
    left = P[:, 1:] & ~P[:, :-1]          # pixel (r, c+1) fg, (r, c) bg
    r, c = np.nonzero(left)
    sx.append(c + 1); sy.append(r + 1); dirs.append(np.full(len(r), _N, np.int8)); pr.append(r); pc.append(c + 1)
    right = P[:, :-1] & ~P[:, 1:]         # pixel (r, c) fg, (r, c+1) bg
    r, c = np.nonzero(right)
    sx.append(c + 1); sy.append(r); dirs.append(np.full(len(r), _S, np.int8)); pr.append(r); pc.append(c)

    x0 = np.concatenate(sx).astype(np.int64)
    y0 = np.concatenate(sy).astype(np.int64)
    d = np.concatenate(dirs)
    prow = np.concatenate(pr) - 1         # unpadded pixel of each edge
    pcol = np.concatenate(pc) - 1
    step_x = np.array([1, 0, -1, 0], np.int64)
    step_y = np.array([0, 1, 0, -1], np.int64)
    x1 = x0 + step_x[d]
    y1 = y0 + step_y[d]
    start = y0 * stride + x0
    end = y1 * stride + x1
    ne = len(d)

    # successor of each edge: the out-edge at its end corner; at a saddle corner
    # (two out-edges) the left turn, which joins diagonal section pixels
    order = np.argsort(start, kind="stable")
    s_sorted = start[order]
    lo = np.searchsorted(s_sorted, end, "left")
    hi = np.searchsorted(s_sorted, end, "right")
    if np.any(hi - lo < 1) or np.any(hi - lo > 2):  # pragma: no cover - a crack graph is balanced
        raise RuntimeError("inconsistent boundary graph")
    succ = order[lo]
    two = np.flatnonzero(hi - lo == 2)
    if len(two):
        a, b = order[lo[two]], order[lo[two] + 1]
        want = (d[two] + 3) % 4
        succ[two] = np.where(d[a] == want, a, b)

    # cycles of the successor permutation, by pointer jumping: label = min edge id
    lab = np.arange(ne)
    jump = succ.copy()
    span = 1
    while span < ne:
        lab = np.minimum(lab, lab[jump])
        jump = jump[jump]
        span *= 2
    # rank along the cycle from its head (the edge whose id is the label)
    pred = np.empty(ne, np.int64)
    pred[succ] = np.arange(ne)
    nxt = succ.copy()
    head = lab == np.arange(ne)
    nxt[pred[head]] = -1                  # break each cycle before its head
    dist = np.where(nxt >= 0, 1, 0).astype(np.int64)
    ptr = nxt.copy()
    span = 1
    while span < ne:
        ok = ptr >= 0
        dist[ok] += dist[ptr[ok]]
        ptr[ok] = ptr[ptr[ok]]
        span *= 2
    rank = -dist                          # distance to the cycle's tail, reversed
    seq = np.lexsort((rank, lab))
    # keep only turning corners
    turn = d != d[pred]
    seq = seq[turn[seq]]
    labs = lab[seq]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(labs)) + 1])
    ends = np.append(starts[1:], len(seq))
    X = x0[seq] - 1
    Y = y0[seq] - 1
    nxt_pos = np.arange(1, len(seq) + 1)
    nxt_pos[ends - 1] = starts            # wrap each ring
    cross = X * Y[nxt_pos] - X[nxt_pos] * Y
    area2 = np.add.reduceat(cross, starts)
    ncomp, comp = cv2.connectedComponents(m.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    counts = np.bincount(comp.ravel(), minlength=ncomp)
    first = seq[starts]
    ring_comp = comp[prow[first], pcol[first]]
    XY = np.stack([X, Y], axis=1)
    outers = {}
    holes = {}
    for k, a0, a1, ar in zip(ring_comp.tolist(), starts.tolist(), ends.tolist(), area2.tolist()):
        if ar > 0:
            outers[k] = XY[a0:a1]
        else:
            holes.setdefault(k, []).append(XY[a0:a1])
    return [(outers[k], holes.get(k, []), int(counts[k])) for k in sorted(outers)]


def _simplify(ring: np.ndarray, eps_px: float) -> np.ndarray:
    if eps_px <= 0 or len(ring) <= 4:
        return ring
    s = cv2.approxPolyDP(ring.astype(np.int32).reshape(-1, 1, 2), float(eps_px), True).reshape(-1, 2)
    if len(s) < 3:
        return ring
    # approxPolyDP can keep the ring's orientation only if it stays a polygon of area
    x, y = s[:, 0].astype(np.int64), s[:, 1].astype(np.int64)
    a_new = np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)
    x, y = ring[:, 0], ring[:, 1]
    a_old = np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)
    if a_new == 0 or np.sign(a_new) != np.sign(a_old):
        return ring
    return s.astype(np.int64)


#: the largest outline simplification and smallest-piece area taken (metres, m²)
MAX_TOLERANCE = 100.0
MAX_MIN_AREA = 1e6


def check_tolerance(tolerance: Optional[float], min_area: float = 0.0) -> None:
    """``--tolerance`` (None or 0..100 m) and ``--min-area`` (0..1e6 m²), finite."""
    if tolerance is not None and not (np.isfinite(tolerance) and 0 <= tolerance <= MAX_TOLERANCE):
        raise XSectionError(f"the simplification tolerance must be between 0 and {MAX_TOLERANCE:g} metres, "
                            f"got {tolerance}")
    if not (np.isfinite(min_area) and 0 <= min_area <= MAX_MIN_AREA):
        raise XSectionError(f"--min-area must be between 0 and {MAX_MIN_AREA:g} m², got {min_area}")


def vectorize(mask: np.ndarray, frame: Frame, plane: Plane, tolerance: Optional[float] = None,
              min_area: float = 0.0) -> Outline:
    """Outline of a section mask in plane metres.

    ``tolerance`` (metres) is the Douglas–Peucker distance; ``None`` = half a
    pixel, 0 = the exact staircase.  Regions whose pixel area is below
    ``min_area`` m² are left out (holes are never dropped: they are the
    mask's own).
    """
    check_tolerance(tolerance, min_area)
    if mask.shape != frame.shape:
        raise XSectionError(f"mask {mask.shape[1]}x{mask.shape[0]} does not match the frame "
                            f"{frame.width}x{frame.height}")
    p = frame.pixel
    tol = DEFAULT_TOLERANCE_PX * p if tolerance is None else float(tolerance)
    if not np.isfinite(tol) or tol < 0:
        raise XSectionError(f"the simplification tolerance must be >= 0 metres, got {tolerance}")
    eps = tol / p
    regions = []
    for outer, holes, npx in trace_mask(mask):
        area = npx * p * p
        if area < min_area:
            continue
        rings = [_to_plane(_simplify(r, eps), frame) for r in [outer] + holes]
        regions.append(Region(outer=rings[0], holes=rings[1:], pixel_area=area))
    return Outline(regions=regions, plane=plane, frame=frame, tolerance=tol)


def _to_plane(ring_px: np.ndarray, frame: Frame) -> np.ndarray:
    """Pixel-corner ring (screen orientation) → plane metres (orientation flips with y)."""
    r = ring_px[::-1]
    u = frame.u0 + r[:, 0] * frame.pixel
    v = frame.v0 - r[:, 1] * frame.pixel
    return np.stack([u, v], axis=1)


def outline_from_section(section_dir: str, tolerance: Optional[float] = None,
                         min_area: float = 0.0) -> Tuple[Outline, dict]:
    """Read a section directory (mask.png + section.json) and vectorise it."""
    from ..io.export import read_section, section_geometry
    check_tolerance(tolerance, min_area)
    mask, meta = read_section(section_dir)
    frame, plane = section_geometry(meta)
    return vectorize(mask, frame, plane, tolerance, min_area), meta


def clutter_from_section(section_dir: str, outline: Outline, tolerance: Optional[float] = None,
                         min_area: float = 0.0) -> Optional[Outline]:
    """The outline of a section folder's clutter class (clutter and what lies beyond the cut:
    ``io.export.read_clutter``) on the frame of ``outline``, the folder's own cut; None when
    the folder holds no readable clutter image."""
    from ..io.export import read_clutter
    img = read_clutter(section_dir)
    if img is None or img.shape != outline.frame.shape:
        return None
    return vectorize(img, outline.frame, outline.plane, tolerance, min_area)


def to_pixel_corners(ring: np.ndarray, frame: Frame) -> np.ndarray:
    """Plane metres → (x, y) pixel-corner coordinates (floats)."""
    return np.stack([(ring[:, 0] - frame.u0) / frame.pixel, (frame.v0 - ring[:, 1]) / frame.pixel], axis=1)
