"""Section-plane and raster-frame conventions of xsection, copied so that the
generator and its truth do not import the package under test.

Source: ``xsection_addon/core/section/plane.py`` (``Plane.from_normal`` /
``Plane.axis``), ``xsection_addon/core/section/raster.py`` (``Frame``) and
``docs/output-contract.md`` (``section.json``).  If xsection changes these
conventions, this file is the only one to update; the truth of a finished
section is always rasterized from the frame the section states, its
``section.json`` (:meth:`SectionFrame.from_section_json`) or its in-memory
result (:meth:`SectionFrame.from_result`), which give the plane's origin, u, v
and the geotransform explicitly, so only :func:`plane_axes` (used before a
section exists) depends on the copied rules.

Planes (``--plane``):

=========  =====================  ======  =====
spec       plane                  u       v
=========  =====================  ======  =====
``z=c``    horizontal, z = c      +X      +Y
``y=c``    y = c                  −X      +Z
``x=c``    x = c                  +Y      +Z
custom     origin, normal [, up]  v × n   up ⟂ n
=========  =====================  ======  =====

For axis planes the origin is the point of the plane whose other two
coordinates are zero.  For custom planes ``up`` defaults to +Z, or +Y when
|n_z| > 0.9; v = up made orthogonal to n, u = v × n (so u × v = n).

Frame: ``u0`` left edge, ``v0`` top edge, pixel p, width × height; row 0 is the
top (largest v).  Geotransform ``[u0, p, 0, v0, 0, −p]`` maps a pixel *corner*
(col, row) to plane metres; pixel centres are at (col + ½, row + ½);
``world = origin + u·U + v·V``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

def _unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(3)
    return a / np.linalg.norm(a)


def plane_axes(origin, normal, up=None) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(origin, n, u, v) of a plane, as xsection's ``Plane.from_normal`` makes them."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    n = _unit(normal)
    if up is None:
        up = (0.0, 1.0, 0.0) if abs(n[2]) > 0.9 else (0.0, 0.0, 1.0)
    up = _unit(up)
    v = up - np.dot(up, n) * n
    v = v / np.linalg.norm(v)
    u = np.cross(v, n)
    u = u / np.linalg.norm(u)
    return o, n, u, v


@dataclass(frozen=True)
class PlaneSpec:
    """A named section plane, in file (world) coordinates.

    ``axis`` is ``"x"``, ``"y"``, ``"z"`` (then ``value`` is the coordinate) or
    ``"custom"`` (then ``origin``/``normal`` [/``up``]).  ``meta`` holds the
    generator's notes (clearance to parallel faces, what the cut crosses)."""
    name: str
    axis: str
    value: float = 0.0
    origin: Optional[Tuple[float, float, float]] = None
    normal: Optional[Tuple[float, float, float]] = None
    up: Optional[Tuple[float, float, float]] = None
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def is_horizontal(self) -> bool:
        if self.axis == "z":
            return True
        if self.axis == "custom":
            return abs(_unit(self.normal)[2]) > 0.9
        return False

    def axes(self):
        """(origin, n, u, v) exactly as xsection builds the plane."""
        if self.axis in ("x", "y", "z"):
            k = "xyz".index(self.axis)
            o = np.zeros(3)
            o[k] = self.value
            n = np.zeros(3)
            n[k] = 1.0
            up = (0.0, 1.0, 0.0) if self.axis == "z" else (0.0, 0.0, 1.0)
            return plane_axes(o, n, up)
        return plane_axes(self.origin, self.normal, self.up)

    def cli_args(self) -> list:
        """The ``section`` command-line arguments that select this plane."""
        # "--flag=value": argparse would take a leading minus sign for an option
        if self.axis in ("x", "y", "z"):
            return [f"--plane={self.axis}={self.value:.6f}"]
        args = ["--origin=" + ",".join(f"{c:.6f}" for c in self.origin),
                "--normal=" + ",".join(f"{c:.9f}" for c in self.normal)]
        if self.up is not None:
            args += ["--up=" + ",".join(f"{c:.9f}" for c in self.up)]
        return args

    def to_dict(self) -> dict:
        d = {"name": self.name, "axis": self.axis, "value": self.value,
             "origin": self.origin, "normal": self.normal, "up": self.up, "meta": self.meta}
        return d


@dataclass(frozen=True)
class SectionFrame:
    """A section raster: plane (origin, u, v, normal) + geotransform + size."""
    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    geotransform: Tuple[float, ...]
    width: int
    height: int

    @property
    def pixel(self) -> float:
        return float(self.geotransform[1])

    @classmethod
    def from_section_json(cls, path) -> "SectionFrame":
        """The frame of a finished section folder (or its section.json)."""
        p = Path(path)
        if p.is_dir():
            p = p / "section.json"
        meta = json.loads(p.read_text())
        pl = meta["plane"]
        return cls(np.asarray(pl["origin"], float), np.asarray(pl["u"], float),
                   np.asarray(pl["v"], float), np.asarray(pl["normal"], float),
                   tuple(float(g) for g in meta["geotransform"]), int(meta["width"]), int(meta["height"]))

    @classmethod
    def from_result(cls, result) -> "SectionFrame":
        """The frame of an in-memory section (xsection's ``SectionResult``: its
        ``plane`` origin, u, v, normal and its ``frame`` geotransform and size),
        the same numbers its section.json states."""
        pl, f = result.plane, result.frame
        return cls(np.asarray(pl.origin, float), np.asarray(pl.u, float), np.asarray(pl.v, float),
                   np.asarray(pl.normal, float), tuple(float(g) for g in f.geotransform), int(f.width),
                   int(f.height))

    @classmethod
    def around(cls, spec: PlaneSpec, umin: float, vmin: float, umax: float, vmax: float,
               pixel: float) -> "SectionFrame":
        """A frame over explicit plane bounds, snapped to multiples of the pixel
        as xsection's ``make_frame`` (with ``--frame``) snaps it."""
        o, n, u, v = spec.axes()
        u0 = math.floor(umin / pixel + 1e-9) * pixel
        v0 = math.ceil(vmax / pixel - 1e-9) * pixel
        w = max(1, int(math.ceil((umax - u0) / pixel - 1e-9)))
        h = max(1, int(math.ceil((v0 - vmin) / pixel - 1e-9)))
        return cls(o, u, v, n, (u0, pixel, 0.0, v0, 0.0, -pixel), w, h)

    def centres_uv(self, rows: np.ndarray, cols: np.ndarray):
        """Plane (u, v) of pixel centres (rows, cols broadcast)."""
        g = self.geotransform
        c = cols + 0.5
        r = rows + 0.5
        return g[0] + c * g[1] + r * g[2], g[3] + c * g[4] + r * g[5]

    def world(self, u, v) -> np.ndarray:
        u = np.asarray(u, float)[..., None]
        v = np.asarray(v, float)[..., None]
        return self.origin + u * self.u + v * self.v

    def to_pixel(self, xyz: np.ndarray):
        """(col, row, d) of world points: the pixel holding each point's
        projection (floor, as xsection's ``Frame.pixel_of``) and its signed
        distance to the plane.  Only for an axis-aligned geotransform."""
        g = self.geotransform
        p = np.asarray(xyz, float) - self.origin
        uu, vv, dd = p @ self.u, p @ self.v, p @ self.normal
        col = np.floor((uu - g[0]) / g[1]).astype(np.int64)
        row = np.floor((g[3] - vv) / -g[5]).astype(np.int64)
        return col, row, dd
