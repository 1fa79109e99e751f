"""World files for raster outputs of plan views.

A world file (``.pgw`` beside a ``.png``) is the six-line GIS format

    A   x size of a pixel (x change per column)
    D   y change per column (rotation)
    B   x change per row (rotation)
    E   y change per row (negative: rows go south)
    C   x of the CENTRE of the upper-left pixel
    F   y of the CENTRE of the upper-left pixel

Note C/F: the *centre* of pixel (0, 0), not its corner (the geotransform in
``section.json`` gives corners).  Only horizontal planes get one: for a
vertical section the image is not a map.
"""
from __future__ import annotations

import os
from typing import Optional

import numpy as np

from ..section.plane import Plane
from ..section.raster import Frame

#: |normal_z| above which a plane counts as horizontal for a world file
HORIZONTAL = 1.0 - 1e-9


def world_file_lines(plane: Plane, u0: float, v0: float, du_col: float, dv_row: float) -> Optional[list]:
    """Six world-file numbers for an image whose pixel corner (0, 0) is at plane
    (u0, v0) and whose columns / rows step by ``du_col`` in u and ``dv_row`` in v
    (``dv_row`` < 0 for a north-up image); None unless the plane is horizontal."""
    if abs(float(plane.normal[2])) < HORIZONTAL:
        return None
    U, V = plane.u, plane.v
    A, D = du_col * U[0], du_col * U[1]
    B, E = dv_row * V[0], dv_row * V[1]
    c = plane.world(u0 + 0.5 * du_col, v0 + 0.5 * dv_row)
    return [float(A), float(D), float(B), float(E), float(c[0]), float(c[1])]


def frame_world_file(plane: Plane, frame: Frame) -> Optional[list]:
    """World file of an image on ``frame`` (mask.png, section.png, backdrop.png)."""
    return world_file_lines(plane, frame.u0, frame.v0, frame.pixel, -frame.pixel)


def world_file_text(lines) -> str:
    return "".join(f"{x:.10f}\n" for x in lines)


def world_file_path(image_path: str) -> str:
    """``x.png`` → ``x.pgw`` (``.jpg`` → ``.jgw``, ``.tif`` → ``.tfw``)."""
    base, ext = os.path.splitext(image_path)
    ext = ext.lower().lstrip(".")
    wf = {"png": "pgw", "jpg": "jgw", "jpeg": "jgw", "tif": "tfw", "tiff": "tfw"}.get(ext, ext[:1] + ext[-1:] + "w")
    return f"{base}.{wf}"


def read_world_file(path: str) -> np.ndarray:
    return np.array([float(x) for x in open(path).read().split()])
