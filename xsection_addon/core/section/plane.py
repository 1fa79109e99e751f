"""Section planes and slabs.

A :class:`Plane` has an ``origin`` (float64, file coordinates), a unit
``normal`` n, and in-plane axes ``u`` (image right) and ``v`` (image up) with
``u × v = n``.  The viewer (Blender's section camera) sits on the +n side and
looks along −n, so "behind the cut" means signed distance < 0.

Axis planes follow the thesis:

========  =====================  ========  ======  =====
name      plane                  looks     u       v
========  =====================  ========  ======  =====
top       z = c (horizontal)     along −Z  +X      +Y
front     y = c                  along −Y  −X      +Z
side      x = c                  along −X  +Y      +Z
========  =====================  ========  ======  =====

For axis planes the origin is the point on the plane with the other two
coordinates zero, so a top section's (u, v) are world (x, y) and its
geotransform is a GIS geotransform.

The slab of thickness t is the set of points with ``|signed distance| <= t/2``
(both ends included).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from ..cloud import CloudSource, MemorySource, PointCloud
from ..errors import XSectionError

AXIS_NAMES = {"z": "top", "y": "front", "x": "side"}
_NAME_AXIS = {v: k for k, v in AXIS_NAMES.items()}


def _unit(vec, what="vector") -> np.ndarray:
    a = np.asarray(vec, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n < 1e-12:
        raise XSectionError(f"the {what} must be a non-zero finite 3-vector, got {a.tolist()}")
    return a / n


@dataclass(frozen=True)
class Plane:
    origin: np.ndarray
    normal: np.ndarray
    u: np.ndarray
    v: np.ndarray
    name: str = "custom"

    # -- construction -------------------------------------------------------
    @classmethod
    def from_normal(cls, origin: Sequence[float], normal: Sequence[float],
                    up: Optional[Sequence[float]] = None, name: str = "custom") -> "Plane":
        """Plane through ``origin`` with ``normal``; ``up`` picks the image's v axis.

        ``up`` defaults to +Z, or +Y when the plane is (nearly) horizontal.
        """
        o = np.asarray(origin, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(o)):
            raise XSectionError(f"the plane origin must be finite, got {o.tolist()}")
        n = _unit(normal, "plane normal")
        if up is None:
            up = (0.0, 1.0, 0.0) if abs(n[2]) > 0.9 else (0.0, 0.0, 1.0)
        up = _unit(up, "up vector")
        v = up - np.dot(up, n) * n
        if np.linalg.norm(v) < 1e-6:
            raise XSectionError("the up vector is parallel to the plane normal")
        v = v / np.linalg.norm(v)
        u = np.cross(v, n)
        u = u / np.linalg.norm(u)
        return cls(origin=o, normal=n, u=u, v=v, name=name)

    @classmethod
    def axis(cls, axis: str, value: float) -> "Plane":
        """Thesis axis plane: ``axis`` in x/y/z or side/front/top."""
        a = axis.lower()
        a = _NAME_AXIS.get(a, a)
        if a not in AXIS_NAMES:
            raise XSectionError(f"unknown plane axis '{axis}' (use x, y, z or side, front, top)")
        value = float(value)
        if not np.isfinite(value):
            raise XSectionError("the plane position must be finite")
        o = np.zeros(3)
        k = "xyz".index(a)
        o[k] = value
        n = np.zeros(3)
        n[k] = 1.0
        up = (0.0, 1.0, 0.0) if a == "z" else (0.0, 0.0, 1.0)
        return cls.from_normal(o, n, up, name=AXIS_NAMES[a])

    @classmethod
    def from_dict(cls, d: dict) -> "Plane":
        return cls(origin=np.asarray(d["origin"], float), normal=np.asarray(d["normal"], float),
                   u=np.asarray(d["u"], float), v=np.asarray(d["v"], float),
                   name=d.get("name", "custom"))

    def to_dict(self) -> dict:
        return {"name": self.name, "origin": [float(x) for x in self.origin],
                "normal": [float(x) for x in self.normal], "u": [float(x) for x in self.u],
                "v": [float(x) for x in self.v]}

    # -- geometry -----------------------------------------------------------
    @property
    def is_vertical(self) -> bool:
        """True when the plane contains the vertical (a section/elevation, not a plan)."""
        return abs(self.normal[2]) < 0.17 and self.v[2] > 0.98

    @property
    def axis_index(self) -> Optional[int]:
        """0/1/2 when the normal is a coordinate axis, else None."""
        k = int(np.argmax(np.abs(self.normal)))
        return k if abs(abs(self.normal[k]) - 1.0) < 1e-12 else None

    def shifted(self, distance: float) -> "Plane":
        """The same plane moved ``distance`` metres along its normal."""
        return Plane(self.origin + distance * self.normal, self.normal, self.u, self.v, self.name)

    def project(self, xyz_file: np.ndarray):
        """(u, v, d) of float64 file coordinates."""
        p = np.asarray(xyz_file, dtype=np.float64) - self.origin
        return p @ self.u, p @ self.v, p @ self.normal

    def world(self, u, v, d=0.0) -> np.ndarray:
        """File coordinates of plane coordinates (u, v[, d])."""
        u = np.asarray(u, dtype=np.float64)[..., None]
        v = np.asarray(v, dtype=np.float64)[..., None]
        d = np.asarray(d, dtype=np.float64)[..., None]
        return self.origin + u * self.u + v * self.v + d * self.normal


_AXIS_RE = re.compile(r"^\s*([xyz]|top|front|side)\s*[=:]\s*([-+0-9.eE]+)\s*$", re.I)


def parse_plane(spec: Optional[str] = None, origin: Optional[str] = None,
                normal: Optional[str] = None, up: Optional[str] = None) -> Plane:
    """Plane from CLI text: ``z=1.0`` / ``top=1.0``, or origin + normal [+ up]."""
    if spec and (origin or normal):
        raise XSectionError("give either --plane or --origin/--normal, not both")
    if spec:
        m = _AXIS_RE.match(spec)
        if not m:
            raise XSectionError(f"cannot read plane '{spec}' (expected e.g. z=1.0, y=-2.5, top=1.0)")
        try:
            value = float(m.group(2))
        except ValueError:
            raise XSectionError(f"cannot read plane position in '{spec}'")
        return Plane.axis(m.group(1), value)
    if origin is None or normal is None:
        raise XSectionError("a section needs --plane (e.g. z=1.0) or both --origin and --normal")
    return Plane.from_normal(parse_vector(origin, "--origin"), parse_vector(normal, "--normal"),
                             parse_vector(up, "--up") if up else None)


def parse_vector(text: str, what: str) -> np.ndarray:
    try:
        vals = [float(t) for t in str(text).replace(" ", "").split(",")]
    except ValueError:
        raise XSectionError(f"{what} must be three comma-separated numbers, got '{text}'")
    if len(vals) != 3 or not all(np.isfinite(vals)):
        raise XSectionError(f"{what} must be three comma-separated finite numbers, got '{text}'")
    return np.array(vals)


@dataclass
class Slab:
    """Points between two planes parallel to the section plane."""

    plane: Plane
    dmin: float
    dmax: float
    #: plane coordinates (metres, float64) and signed distance (float32)
    u: np.ndarray
    v: np.ndarray
    d: np.ndarray
    #: indices into the source's points
    index: np.ndarray
    #: points visited in the source, and of those, with a NaN/inf coordinate
    total_points: int = 0
    nonfinite: int = 0
    #: number of points, for a slab whose point arrays were let go (u, v, d = None)
    count: Optional[int] = None

    def __len__(self):
        return len(self.u) if self.u is not None else int(self.count or 0)

    @property
    def thickness(self) -> float:
        return self.dmax - self.dmin

    def subset(self, keep: np.ndarray) -> "Slab":
        return Slab(self.plane, self.dmin, self.dmax, self.u[keep], self.v[keep], self.d[keep],
                    None if self.index is None else self.index[keep], self.total_points, self.nonfinite)


ProgressFn = Optional[Callable[[float, str], None]]


def _as_source(cloud) -> CloudSource:
    if isinstance(cloud, CloudSource):
        return cloud
    if isinstance(cloud, PointCloud):
        return MemorySource(cloud)
    raise TypeError(f"expected a CloudSource or PointCloud, got {type(cloud).__name__}")


#: points per work item when scanning a source (fits the CPU cache)
SCAN_CHUNK = 1 << 18


def column_values(cols, shift, used, s0: int, e: int, bufs: dict) -> dict:
    """Local values (file − shift) of the columns ``used`` for points [s0, e).

    Each column chunk is copied into a small contiguous buffer (kept in
    ``bufs`` between calls): file records are often 15 or 27 bytes long, and
    NumPy is 3-4x slower on such unaligned strided data.  float32 columns stay
    float32 unless a shift applies (the arithmetic ``select_points`` uses, which
    other scans of the same slabs must repeat exactly)."""
    vals = {}
    for k in used:
        c = cols[k]
        dt = np.float64 if (c.dtype.itemsize > 4 or shift[k] != 0.0) else np.float32
        buf = bufs.get(k)
        if buf is None or buf.dtype != dt:
            buf = bufs[k] = np.empty(SCAN_CHUNK, dtype=dt)
        v = buf[:e - s0]
        np.copyto(v, c[s0:e], casting="unsafe")
        if shift[k] != 0.0:
            v -= shift[k]
        vals[k] = v
    return vals


def _scan_range(cols, shift, plane: Plane, dmin: float, dmax: float, a: int, b: int):
    """Indices in [a, b) whose signed distance lies in [dmin, dmax], and the
    number of non-finite coordinates seen."""
    n = plane.normal
    o_loc = plane.origin - shift
    axis = plane.axis_index
    used = [axis] if axis is not None else [k for k in range(3) if n[k] != 0.0]
    bufs = {}
    picked = []
    bad = 0
    for s0 in range(a, b, SCAN_CHUNK):
        e = min(b, s0 + SCAN_CHUNK)
        vals = column_values(cols, shift, used, s0, e, bufs)
        if axis is not None:
            v = vals[axis]
            # signed distance = sign * (c - o); the window in c:
            lo_c = o_loc[axis] + (dmin if n[axis] > 0 else -dmax)
            hi_c = o_loc[axis] + (dmax if n[axis] > 0 else -dmin)
            m = v >= lo_c
            m &= v <= hi_c
            bad += (e - s0) - int(np.count_nonzero(np.isfinite(v)))
        else:
            dist = None
            for k in used:
                term = vals[k] * n[k]
                dist = term if dist is None else dist + term
            dist -= float(np.dot(o_loc, n))
            m = dist >= dmin
            m &= dist <= dmax
            bad += (e - s0) - int(np.count_nonzero(np.isfinite(dist)))
        idx = np.flatnonzero(m)
        if len(idx):
            idx += s0
            picked.append(idx)
    return picked, bad


def select_points(cloud, plane: Plane, dmin: float, dmax: float,
                  progress: ProgressFn = None, workers: int = 2) -> Slab:
    """Points whose signed distance to ``plane`` lies in [dmin, dmax].

    The source is scanned in cache-sized chunks by ``workers`` threads (NumPy
    releases the GIL); for an axis plane only one coordinate column is read.
    Distances are computed in local coordinates (the source's float64 shift
    subtracted first), so UTM-sized numbers keep their precision.

    Points with a NaN/inf coordinate are left out and counted: every point's
    coordinates along the normal are checked, and for axis planes the other
    two coordinates of the points inside the slab window.

    A source with a ``select_points(plane, dmin, dmax, progress=None)`` method
    (an indexed or streamed file) answers the query itself and must return the
    same :class:`Slab`.
    """
    src = _as_source(cloud)
    if hasattr(src, "select_points"):
        # indexed / streamed sources answer slab queries themselves (reading only what they need)
        return src.select_points(plane, dmin, dmax, progress=progress)
    shift = src.shift
    cols = src.columns()
    total = len(cols[0])
    parts = max(1, min(4 * workers, total // SCAN_CHUNK + 1))
    bounds = np.linspace(0, total, parts + 1).astype(np.int64)
    ranges = [(int(bounds[i]), int(bounds[i + 1])) for i in range(parts)]
    results = []
    if workers > 1 and parts > 1:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(workers) as pool:
            futs = [pool.submit(_scan_range, cols, shift, plane, dmin, dmax, a, b) for a, b in ranges]
            for k, f in enumerate(futs):
                results.append(f.result())
                if progress is not None:
                    progress((k + 1) / parts, "selecting slab")
    else:
        for k, (a, b) in enumerate(ranges):
            results.append(_scan_range(cols, shift, plane, dmin, dmax, a, b))
            if progress is not None:
                progress((k + 1) / parts, "selecting slab")
    picked = [i for r in results for i in r[0]]
    nonfinite = sum(r[1] for r in results)
    index = np.concatenate(picked) if picked else np.zeros(0, dtype=np.int64)
    loc = src.local_xyz(index)
    if plane.axis_index is not None and len(loc):
        finite = np.isfinite(loc).all(axis=1)
        if not finite.all():
            nonfinite += int(len(finite) - finite.sum())
            index, loc = index[finite], loc[finite]
    # plane coordinates in float64, a few million points at a time (bounded temporaries)
    m = len(loc)
    u, v, d = np.empty(m), np.empty(m), np.empty(m, np.float32)
    o_loc = plane.origin - shift
    axes = [_axis_of(vec) for vec in (plane.u, plane.v, plane.normal)]
    for s0 in range(0, m, 4_000_000):
        blk = loc[s0:s0 + 4_000_000]
        e = s0 + len(blk)
        if all(a is not None for a in axes):
            # an axis plane: each plane coordinate is one column, ±, minus the origin's
            for out, (k, sgn) in zip((u, v, d), axes):
                col = blk[:, k].astype(np.float64)
                col -= o_loc[k]
                if sgn < 0:
                    np.negative(col, out=col)
                out[s0:e] = col
            continue
        blk = blk.astype(np.float64)
        blk -= o_loc
        u[s0:e] = blk @ plane.u
        v[s0:e] = blk @ plane.v
        d[s0:e] = blk @ plane.normal
    del loc
    return Slab(plane, float(dmin), float(dmax), u, v, d, index, total, nonfinite)


def _axis_of(vec: np.ndarray):
    """(k, sign) when ``vec`` is ±e_k exactly, else None."""
    k = int(np.argmax(np.abs(vec)))
    if abs(abs(vec[k]) - 1.0) < 1e-15 and np.count_nonzero(vec) == 1:
        return k, (1.0 if vec[k] > 0 else -1.0)
    return None


def select_slab(cloud, plane: Plane, thickness: float, progress: ProgressFn = None) -> Slab:
    """The thesis slab: points with |signed distance| <= thickness / 2."""
    check_thickness(thickness)
    h = thickness / 2.0
    return select_points(cloud, plane, -h, h, progress=progress)


def check_thickness(thickness: float) -> None:
    if not np.isfinite(thickness) or thickness <= 0:
        raise XSectionError(f"slab thickness must be > 0 metres, got {thickness}")
