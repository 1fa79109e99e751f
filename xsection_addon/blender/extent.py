"""Where a cloud's data is: its robust extent, centre and floor.

Pure NumPy (no bpy): the Blender layer hands in a sample of the cloud's points in
world coordinates (:func:`.cloud.cloud_extent`) and places section planes,
section cameras and render cameras from the :class:`Extent` it gets back, never
from the bounding box.  A real scan has stray returns hundreds of metres away
(the floor scan's reach ±600 m around a 35 × 55 m building): its bounding box
centre lies outside the building and its bounding box frames the building as
a speck.

* **The robust box** is the density analysis' gap rule
  (:func:`~xsection_addon.core.analysis.density.robust_extent`) with a wider core:
  per axis the 5 %–95 % quantile range (the density analysis takes 1 %–99 %; a
  scan with 2 % of its points scattered to one side would put its 99 % quantile
  among them), extended through the sorted coordinates up to the
  first gap wider than 5 % of that range (at least 0.5 m); then again on the
  points inside, up to three times, since an outlier far away along one axis can
  bridge the gaps along another.  A wing or a tower joined to the core stays in,
  a stray return does not.  (The section raster's
  own rule, :func:`~xsection_addon.core.section.raster.robust_bounds`, trims
  0.1 % a side: right for a slab, not enough for a whole cloud, 0.8 % of whose
  points can lie far away.)
* **The centre** is the median of the points inside the robust box: it lies in
  the mass of the data, also for an L-shaped building whose box centre is in
  the courtyard.
* **The floor** is :func:`floor_fit` along world +Z: the lowest strong
  level of the points (the floor, or the ground outside), its height the median
  of its points.  A preset plan cuts :data:`PLAN_HEIGHT` above it: the usual
  plan cut, through walls, doors and windows, under the furniture's tops.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..core.analysis.density import robust_extent

#: a preset plan cuts this far above the detected floor (metres)
PLAN_HEIGHT = 1.2
#: points sampled for the extent (an even stride of the cloud)
SAMPLE = 200_000
#: the gap rule's core: the 5 %–95 % quantile range (up to 5 % outliers on a side)
CORE_QUANTILE = 0.05


def unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a / max(float(np.linalg.norm(a)), 1e-300)


def rotation_to(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    a, b = unit(a), unit(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:
        axis = unit(np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0]))
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def robust_box(points: np.ndarray):
    """(lo, hi) of the robust box of (N, 3) points (see the module docstring)."""
    q = np.asarray(points, dtype=np.float64)
    lo, hi = q.min(axis=0), q.max(axis=0)
    for _ in range(3):             # again on the points inside: an outlier far along y or z
        lo, hi = robust_extent(q, core=CORE_QUANTILE)   # no longer bridges the gaps along x
        inside = np.all((q >= lo) & (q <= hi), axis=1)
        if np.count_nonzero(inside) < 10 or inside.all():
            break
        q = q[inside]
    return np.asarray(lo, float), np.asarray(hi, float)


@dataclass
class Floor:
    """A floor (or the ground) as a plane: local coordinates."""

    normal: np.ndarray         # unit, pointing up
    point: np.ndarray          # a point on it (the inliers' centroid)
    inliers: np.ndarray        # (M, 3) the points within the band of the plane

    def tilt_deg(self, rotation: np.ndarray) -> float:
        """Angle between the floor's normal and +Z after ``rotation`` (world = rotation @ local)."""
        n = np.asarray(rotation, float) @ self.normal
        return float(np.degrees(np.arccos(np.clip(n[2] / np.linalg.norm(n), -1.0, 1.0))))

    def spread_m(self, rotation: np.ndarray) -> float:
        """The 1 %–99 % range of the floor points' heights after ``rotation`` (m)."""
        z = self.inliers @ np.asarray(rotation, float)[2]
        lo, hi = np.percentile(z, (1.0, 99.0))
        return float(hi - lo)


def floor_fit(pts: np.ndarray, up, bin_m: float = 0.02, strong: float = 0.25, cell: Optional[float] = None,
              band: float = 0.03) -> Optional[Floor]:
    """The floor: the lowest strong level of the points along ``up``, as a plane.

    Heights ``pts @ up`` in ``bin_m`` bins; the floor level is the lowest bin
    with at least ``strong`` × the fullest bin's count, moved to the top of its
    peak.  The points within 0.25 m of that level are binned into square cells
    (``cell`` m, default 1/40 of the extent, 0.5–2 m) and each cell of 20 points
    or more gives its median height: furniture, a kerb or a stray return do not
    move a median.  The plane through the most cell medians (within ``band``;
    RANSAC over the cells, planes within 10° of level) is refitted by least
    squares to its cells, so a floor in parts at slightly different heights is
    measured on its main part.  None when there is no such
    level or too few cells.
    """
    up = unit(up)
    if len(pts) < 100:
        return None
    h = pts @ up
    lo, hi = np.percentile(h, (0.2, 99.8))
    if not hi > lo + 2 * bin_m:
        return None
    cnt, edges = np.histogram(h, np.arange(lo, hi + bin_m, bin_m))
    i = int(np.flatnonzero(cnt >= strong * cnt.max())[0])
    while i + 1 < len(cnt) and cnt[i + 1] > cnt[i]:
        i += 1                                       # climb to the peak
    level = (edges[i] + edges[i + 1]) / 2.0
    r = rotation_to(up, [0.0, 0.0, 1.0])
    q = pts[np.abs(h - level) < 0.25] @ r.T           # the floor band, up = +Z
    if len(q) < 100:
        return None
    ext = q[:, :2].max(axis=0) - q[:, :2].min(axis=0)
    cell = cell or float(np.clip(max(ext) / 40.0, 0.5, 2.0))
    ij = np.floor((q[:, :2] - q[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.lexsort((q[:, 2], key))
    key, qs = key[order], q[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[first, len(key)])
    ok = counts >= 20
    if np.count_nonzero(ok) < 4:
        return None
    med = qs[first[ok] + counts[ok] // 2, 2]
    sums = np.add.reduceat(qs[:, :2], first, axis=0)[ok]
    xy = sums / counts[ok][:, None]
    A = np.c_[xy, np.ones(len(xy))]
    # the plane through most cell medians (RANSAC over the cells), then least squares
    rng = np.random.default_rng(0)
    best, keep = -1, None
    for _ in range(400):
        tri = rng.choice(len(med), 3, replace=False)
        try:
            c = np.linalg.solve(A[tri], med[tri])
        except np.linalg.LinAlgError:
            continue
        if np.hypot(c[0], c[1]) > np.tan(np.radians(10.0)):
            continue
        inside = np.abs(med - A @ c) < band
        if np.count_nonzero(inside) > best:
            best, keep = int(np.count_nonzero(inside)), inside
    if keep is None or best < 4:
        return None
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(A[keep], med[keep], rcond=None)
        new = np.abs(med - A @ coef) < band
        if np.count_nonzero(new) < 4:
            break
        keep = new
    normal = unit(r.T @ unit([-coef[0], -coef[1], 1.0]))
    res = q[:, 2] - (coef[0] * q[:, 0] + coef[1] * q[:, 1] + coef[2])
    inl = q[np.abs(res) < band] @ r                    # back to the input frame
    if len(inl) < 30:
        return None
    return Floor(normal, inl.mean(axis=0), inl)


@dataclass
class Extent:
    """A cloud's robust extent in world coordinates (see the module docstring)."""

    lo: np.ndarray              # (3,) the robust box
    hi: np.ndarray
    centre: np.ndarray          # (3,) median of the points inside the box
    floor: Optional[float]      # world z of the floor, None when there is none
    points: np.ndarray          # (M, 3) the sample's points inside the box

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.hi - self.lo))

    def corners(self) -> np.ndarray:
        """(8, 3) corners of the robust box."""
        lo, hi = self.lo, self.hi
        return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                         for z in (lo[2], hi[2])], dtype=np.float64)

    def plan_height(self, height: float = PLAN_HEIGHT) -> float:
        """World z of a preset plan: ``height`` above the floor (the centre without one),
        kept inside the robust box."""
        z = self.floor + float(height) if self.floor is not None else float(self.centre[2])
        return float(np.clip(z, self.lo[2], self.hi[2]))

    def on_frame(self, matrix: np.ndarray) -> Tuple[float, float, float, float]:
        """(x0, y0, x1, y1): the points' extent in the local x / y of a 4x4 world matrix
        (a plane object's, whose local XY is the plane)."""
        inv = np.linalg.inv(np.asarray(matrix, dtype=np.float64))
        q = self.points @ inv[:3, :3].T + inv[:3, 3]
        return (float(q[:, 0].min()), float(q[:, 1].min()), float(q[:, 0].max()), float(q[:, 1].max()))

    def cut_away(self, origin, normal) -> np.ndarray:
        """The corners of the robust box with the part in front of a plane (+normal side)
        pushed back onto the plane: what a render of the cut model has to frame."""
        c = self.corners()
        n = np.asarray(normal, dtype=np.float64)
        d = (c - np.asarray(origin, dtype=np.float64)) @ n
        return c - np.maximum(d, 0.0)[:, None] * n


def extent_of(world_points: np.ndarray) -> Extent:
    """The :class:`Extent` of (N, 3) world points (a sample of the cloud)."""
    p = np.asarray(world_points, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) == 0:
        z = np.zeros(3)
        return Extent(z, z.copy(), z.copy(), None, np.zeros((1, 3)))
    lo, hi = robust_box(p)
    inside = np.all((p >= lo) & (p <= hi), axis=1)
    q = p[inside] if np.count_nonzero(inside) >= 10 else p
    centre = np.median(q, axis=0)
    floor = None
    fl = floor_fit(q, [0.0, 0.0, 1.0]) if len(q) >= 100 else None
    if fl is not None:
        floor = float(np.median(fl.inliers[:, 2]))
    return Extent(np.asarray(lo, float), np.asarray(hi, float), centre, floor, q)
