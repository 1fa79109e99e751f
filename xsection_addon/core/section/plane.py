"""Section planes.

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

The slab of thickness t around a plane (the points with ``|signed distance| <=
t/2``, both ends included) is the query of :mod:`.slab`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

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
        """The axis plane ``axis`` = ``value``: ``axis`` in x/y/z or side/front/top."""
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
