"""Watertight triangle meshes with known sections, for tests and benchmarks.

* :func:`box_union_mesh` — the boundary of a union of axis-aligned boxes minus
  openings (also boxes), built on the rectilinear grid of all box faces: a
  cell is solid when its centre is in a box and in no opening, and every
  face between a solid and an empty cell becomes two triangles, outward.
  Vertices are the grid points, shared, so the mesh is watertight and
  manifold (unless two solid cells touch only along an edge).  Rooms with
  walls of a thickness, doors and windows are just boxes.
* :func:`cylinder_mesh` — a closed prism over a regular polygon (side faces
  and two capped fans).
* :func:`room_mesh` — a hollow rectangular room (four walls of thickness
  ``wall``) with an optional door and window.
* :func:`ruin_mesh` — the box primitives of a synthetic ruin
  (:mod:`xsection_synth.ruins`: walls, partitions, buttresses, piers
  minus doors and windows) plus its columns as prisms.  Terrain and the
  curved apse are left out.
* :func:`boxes_truth` — the exact membership of those solids, to check a
  section against.

Meshes are ``(vertices float64 (V, 3), faces int64 (F, 3))``;
:func:`to_cloud` wraps one as a :class:`~xsection_addon.core.cloud.PointCloud`
with faces (what :func:`~xsection_addon.core.analysis.meshsection.evaluate_mesh` takes).
"""
from __future__ import annotations

from typing import Sequence, Tuple

import numpy as np

from xsection_addon.core.cloud import PointCloud

Box = Tuple[Sequence[float], Sequence[float]]
Mesh = Tuple[np.ndarray, np.ndarray]


def box_union_mesh(solids: Sequence[Box], openings: Sequence[Box] = ()) -> Mesh:
    """Boundary mesh of (∪ solids) − (∪ openings); boxes are (lo, hi) corners."""
    boxes = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in list(solids) + list(openings)]
    if not solids:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    lines = [np.unique(np.concatenate([[b[0][k], b[1][k]] for b in boxes])) for k in range(3)]
    occ = np.zeros(tuple(len(g) - 1 for g in lines), bool)

    def span(lo, hi):
        return tuple(slice(int(np.searchsorted(lines[k], lo[k])), int(np.searchsorted(lines[k], hi[k])))
                     for k in range(3))

    for lo, hi in boxes[:len(solids)]:
        occ[span(lo, hi)] = True
    for lo, hi in boxes[len(solids):]:
        occ[span(lo, hi)] = False
    dims = np.array([len(g) for g in lines])
    quads = []
    for a in range(3):
        pad = [(0, 0)] * 3
        pad[a] = (1, 1)
        P = np.pad(occ, pad)
        lo_cell = np.take(P, range(0, P.shape[a] - 1), axis=a)   # cell before grid plane i
        hi_cell = np.take(P, range(1, P.shape[a]), axis=a)       # cell after it
        face = lo_cell != hi_cell
        idx = np.argwhere(face)                                  # (i, j, k) in grid-plane coords
        if not len(idx):
            continue
        outward_pos = lo_cell[face]                              # solid before -> normal +axis
        b, c = (a + 1) % 3, (a + 2) % 3                          # right-handed in-plane axes
        corners = []
        for db, dc in ((0, 0), (1, 0), (1, 1), (0, 1)):
            g = idx.copy()
            g[:, b] += db
            g[:, c] += dc
            corners.append((g[:, 0] * dims[1] + g[:, 1]) * dims[2] + g[:, 2])
        q = np.stack(corners, axis=1)
        q[~outward_pos] = q[~outward_pos][:, ::-1]
        quads.append(q)
    q = np.concatenate(quads)
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    used, faces = np.unique(tris, return_inverse=True)
    i = used // (dims[1] * dims[2])
    j = (used // dims[2]) % dims[1]
    k = used % dims[2]
    verts = np.stack([lines[0][i], lines[1][j], lines[2][k]], axis=1)
    return verts, faces.reshape(-1, 3).astype(np.int64)


def cylinder_mesh(cx: float, cy: float, r: float, z0: float, z1: float, segments: int = 64) -> Mesh:
    """Closed prism over a regular ``segments``-gon of circumradius ``r``."""
    a = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)
    verts = np.vstack([np.column_stack([ring, np.full(segments, z0)]),
                       np.column_stack([ring, np.full(segments, z1)]),
                       [[cx, cy, z0], [cx, cy, z1]]])
    i = np.arange(segments)
    j = (i + 1) % segments
    bc, tc = 2 * segments, 2 * segments + 1
    side = np.concatenate([np.stack([i, j, j + segments], 1), np.stack([i, j + segments, i + segments], 1)])
    bottom = np.stack([np.full(segments, bc), j, i], 1)
    top = np.stack([np.full(segments, tc), i + segments, j + segments], 1)
    return verts, np.concatenate([side, bottom, top]).astype(np.int64)


def merge(*meshes: Mesh) -> Mesh:
    vs, fs, off = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(np.asarray(f) + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs).astype(np.int64)


def room_boxes(inner=(4.0, 3.0), wall=0.4, height=2.5, origin=(0.0, 0.0, 0.0), door=True, window=True):
    """(solids, openings) of a hollow room: walls of thickness ``wall`` around
    ``inner`` metres, a 1.0 × 2.1 m door in the south wall and a 1.2 × 1.0 m
    window (sill 1.0 m) in the north wall."""
    ox, oy, oz = origin
    ix, iy = inner
    w = wall
    solids = [((ox - w, oy - w, oz), (ox + ix + w, oy, oz + height)),
              ((ox - w, oy + iy, oz), (ox + ix + w, oy + iy + w, oz + height)),
              ((ox - w, oy, oz), (ox, oy + iy, oz + height)),
              ((ox + ix, oy, oz), (ox + ix + w, oy + iy, oz + height))]
    openings = []
    if door:
        openings.append(((ox + 0.6, oy - w - 0.1, oz - 0.1), (ox + 1.6, oy + 0.1, oz + 2.1)))
    if window:
        openings.append(((ox + ix / 2 - 0.6, oy + iy - 0.1, oz + 1.0), (ox + ix / 2 + 0.6, oy + iy + w + 0.1, oz + 2.0)))
    return solids, openings


def room_mesh(**kw) -> Mesh:
    return box_union_mesh(*room_boxes(**kw))


def ruin_boxes(ruin):
    """(solids, openings, columns) of a synthetic ruin's box primitives and columns."""
    solids = [(p.lo, p.hi) for p in ruin.walls + ruin.partitions + ruin.buttresses + ruin.piers]
    openings = [(p.lo, p.hi) for p in ruin.doors + ruin.windows]
    columns = [(c.cx, c.cy, c.r, c.z0, c.z1) for c in ruin.columns]
    return solids, openings, columns


def ruin_mesh(ruin, column_segments: int = 48) -> Mesh:
    solids, openings, columns = ruin_boxes(ruin)
    parts = [box_union_mesh(solids, openings)]
    parts += [cylinder_mesh(*c, segments=column_segments) for c in columns]
    return merge(*parts)


def boxes_truth(xyz: np.ndarray, solids: Sequence[Box], openings: Sequence[Box] = (),
                prisms: Sequence[Tuple[float, float, float, float, float, int]] = ()) -> np.ndarray:
    """Exact membership of points in (∪ solids − ∪ openings) ∪ prisms, with the
    mesh's conventions: boxes half-open [lo, hi) in x and y as the section's
    pixel centres see them, and (lo, hi] in z as the symbolic perturbation
    cuts a horizontal face (see docs/evaluation.md).  Prisms are
    (cx, cy, r, z0, z1, segments) regular polygons as :func:`cylinder_mesh`."""
    x, y, z = (np.asarray(xyz, float)[:, k] for k in range(3))

    def inbox(lo, hi):
        return (x >= lo[0]) & (x < hi[0]) & (y >= lo[1]) & (y < hi[1]) & (z > lo[2]) & (z <= hi[2])

    m = np.zeros(len(x), bool)
    for lo, hi in solids:
        m |= inbox(lo, hi)
    for lo, hi in openings:
        m &= ~inbox(lo, hi)
    for cx, cy, r, z0, z1, seg in prisms:
        m |= (z > z0) & (z <= z1) & _in_regular_polygon(x - cx, y - cy, r, seg)
    return m


def _in_regular_polygon(dx, dy, r, seg):
    a = 2 * np.pi * np.arange(seg + 1) / seg
    px, py = r * np.cos(a), r * np.sin(a)
    inside = np.ones(len(dx), bool)
    for k in range(seg):   # convex, counter-clockwise: left of every edge
        ex, ey = px[k + 1] - px[k], py[k + 1] - py[k]
        inside &= ex * (dy - py[k]) - ey * (dx - px[k]) > 0
    return inside


def to_cloud(mesh: Mesh, source: str = "mesh") -> PointCloud:
    v, f = mesh
    return PointCloud(xyz=np.asarray(v, np.float32), faces=np.asarray(f, np.int64), source=source)
