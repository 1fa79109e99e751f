"""Coordinates between Blender and the core: shift, object transforms, planes.

Three systems meet here:

* **file** coordinates (float64): what the point file holds and what every
  output reports (``section.json`` plane, geotransform);
* **local** coordinates (float32): a cloud mesh's vertices,
  ``local = file - shift`` with the float64 ``shift`` stored on the object as
  ``obj["xsection_shift"]`` (an IDProperty double array);
* **world** coordinates: ``world = M @ local`` with ``M`` the cloud object's
  ``matrix_world`` (identity after import; a rotation after auto-orient).

A section plane object's local +Z is the plane normal n, its local X the
image right u and its local Y the image up v (``u × v = n``), exactly the
core :class:`~xsection_addon.core.section.plane.Plane` convention, so the section
camera can look along the object's -Z.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from mathutils import Matrix

from ..core.section.plane import Plane
from .util import clean_float

SHIFT_KEY = "xsection_shift"
SOURCE_KEY = "xsection_source"
#: on display proxies: the point count of the full-resolution source (a double: counts pass 2^31)
PROXY_KEY = "xsection_proxy_of"

#: direction tolerance for recognising axis planes
_AXIS_TOL = 1e-6


def shift_of(obj) -> np.ndarray:
    """The float64 global shift of a cloud object (zeros when it has none)."""
    if obj is None or SHIFT_KEY not in obj:
        return np.zeros(3)
    return np.array([float(x) for x in obj[SHIFT_KEY]], dtype=np.float64)


def set_shift(obj, shift) -> None:
    obj[SHIFT_KEY] = [float(x) for x in np.asarray(shift, dtype=np.float64).reshape(3)]


def source_of(obj) -> str:
    return str(obj.get(SOURCE_KEY, "")) if obj is not None else ""


def proxy_of(obj) -> int:
    """Point count of the full source when ``obj`` is a display proxy, else 0."""
    if obj is None or PROXY_KEY not in obj:
        return 0
    return int(obj[PROXY_KEY])


def matrix_np(mat) -> np.ndarray:
    """A mathutils 4x4 matrix as float64 NumPy."""
    return np.array([list(row) for row in mat], dtype=np.float64)


def matrix_bl(a: np.ndarray) -> Matrix:
    return Matrix([list(map(float, row)) for row in np.asarray(a, dtype=np.float64)])


def cloud_matrix(cloud_obj) -> np.ndarray:
    if cloud_obj is None:
        return np.eye(4)
    return matrix_np(cloud_obj.matrix_world)


def _is_identity(m: np.ndarray) -> bool:
    return bool(np.array_equal(m, np.eye(4)))


def file_to_world(cloud_obj, xyz_file) -> np.ndarray:
    """(N, 3) file coordinates to world coordinates (float64)."""
    m = cloud_matrix(cloud_obj)
    loc = np.asarray(xyz_file, dtype=np.float64).reshape(-1, 3) - shift_of(cloud_obj)
    if _is_identity(m):
        return loc
    return loc @ m[:3, :3].T + m[:3, 3]


def world_to_file(cloud_obj, xyz_world) -> np.ndarray:
    m = cloud_matrix(cloud_obj)
    w = np.asarray(xyz_world, dtype=np.float64).reshape(-1, 3)
    if not _is_identity(m):
        inv = np.linalg.inv(m)
        w = w @ inv[:3, :3].T + inv[:3, 3]
    return w + shift_of(cloud_obj)


def _unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    n = np.linalg.norm(a)
    return a / n if n > 0 else a


def _frame_axes(rot3: np.ndarray):
    """Orthonormal (u, v, n) from a 3x3 whose columns are roughly x, y, z axes."""
    n = _unit(rot3[:, 2])
    v = rot3[:, 1] - np.dot(rot3[:, 1], n) * n
    v = _unit(v)
    u = _unit(np.cross(v, n))
    return u, v, n


def plane_from_object(plane_obj, cloud_obj=None) -> Plane:
    """The core plane (file coordinates) of a section plane object.

    Axis-aligned planes that match the axis-plane conventions of the core come back as
    :meth:`Plane.axis` (origin on the axis), so a plan's geotransform is a
    GIS geotransform, exactly as the CLI's ``--plane z=...`` gives it.
    """
    w = matrix_np(plane_obj.matrix_world)
    u_w, v_w, n_w = _frame_axes(w[:3, :3])
    m = cloud_matrix(cloud_obj)
    shift = shift_of(cloud_obj)
    if _is_identity(m):
        o_loc = np.array([clean_float(x) for x in w[:3, 3]])
        u_f, v_f, n_f = u_w, v_w, n_w
    else:
        inv = np.linalg.inv(m)
        o_loc = inv[:3, :3] @ w[:3, 3] + inv[:3, 3]
        lin = m[:3, :3]
        n_f = _unit(lin.T @ n_w)
        v_f = np.linalg.solve(lin, v_w)
        v_f = _unit(v_f - np.dot(v_f, n_f) * n_f)
        u_f = _unit(np.cross(v_f, n_f))
    origin = o_loc + shift
    for axis in "zyx":
        ref = Plane.axis(axis, 0.0)
        if (np.allclose(n_f, ref.normal, atol=_AXIS_TOL) and np.allclose(u_f, ref.u, atol=_AXIS_TOL)
                and np.allclose(v_f, ref.v, atol=_AXIS_TOL)):
            k = "xyz".index(axis)
            return Plane.axis(axis, float(origin[k]))
    return Plane(origin=origin, normal=n_f, u=u_f, v=v_f, name="custom")


def plane_world_axes(plane: Plane, cloud_obj=None):
    """(u, v, n) of a core plane in world space."""
    lin = cloud_matrix(cloud_obj)[:3, :3]
    u = _unit(lin @ plane.u)
    v = _unit(lin @ plane.v)
    n = _unit(np.cross(u, v))
    return u, v, n


def plane_matrix_world(plane: Plane, cloud_obj=None, near_world: Optional[np.ndarray] = None) -> np.ndarray:
    """4x4 world matrix of a section plane object for a core plane.

    The object's location is the point of the plane nearest ``near_world``
    (e.g. the cloud's centre), so an axis plane ``z = 1`` of a
    georeferenced cloud sits on the cloud, not at the file's (0, 0).
    """
    u, v, n = plane_world_axes(plane, cloud_obj)
    o = file_to_world(cloud_obj, plane.origin[None])[0]
    if near_world is not None:
        c = np.asarray(near_world, dtype=np.float64)
        o = c - np.dot(c - o, n) * n
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n, o
    return m


def object_bounds_world(obj) -> np.ndarray:
    """(8, 3) world corners of an object's bounding box."""
    m = matrix_np(obj.matrix_world)
    corners = np.array([list(c) for c in obj.bound_box], dtype=np.float64)
    return corners @ m[:3, :3].T + m[:3, 3]


def frame_corners_world(plane: Plane, frame, cloud_obj=None) -> np.ndarray:
    """World corners (TL, TR, BR, BL) of a raster frame on its plane."""
    us = np.array([frame.u0, frame.u1, frame.u1, frame.u0])
    vs = np.array([frame.v0, frame.v0, frame.v1, frame.v1])
    return file_to_world(cloud_obj, plane.world(us, vs))
