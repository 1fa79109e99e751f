"""Helpers shared by the core tests (imported as ``xs_testutil``; a unique name, because
tests/blender has a conftest of its own)."""
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

SHARED_DATA = os.path.normpath(os.path.join(ROOT, "..", "shared", "data"))


def box_surface(lo, hi, spacing, rng, faces="all"):
    """Jittered-grid samples on the faces of an axis box (outward normals)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        na = max(1, int(round((hi[a] - lo[a]) / spacing)))
        nb = max(1, int(round((hi[b] - lo[b]) / spacing)))
        ga, gb = np.meshgrid((np.arange(na) + rng.random(na)) / na, (np.arange(nb) + rng.random(nb)) / nb)
        for side in (lo[axis], hi[axis]):
            p = np.empty((ga.size, 3))
            p[:, a] = lo[a] + ga.ravel() * (hi[a] - lo[a])
            p[:, b] = lo[b] + gb.ravel() * (hi[b] - lo[b])
            p[:, axis] = side
            pts.append(p)
    return np.concatenate(pts)


def room_cloud(spacing=0.03, wall=0.4, inner=(4.0, 3.0), height=2.5, seed=0, offset=(0.0, 0.0, 0.0)):
    """A square room: four walls of thickness ``wall`` around ``inner`` metres,
    both faces scanned, plus a floor.  Returns (xyz float64, truth(u, v) for a plan cut)."""
    rng = np.random.default_rng(seed)
    ix, iy = inner
    w = wall
    boxes = [((-w, -w, 0), (ix + w, 0, height)), ((-w, iy, 0), (ix + w, iy + w, height)),
             ((-w, 0, 0), (0, iy, height)), ((ix, 0, 0), (ix + w, iy, height))]
    pts = [box_surface(lo, hi, spacing, rng) for lo, hi in boxes]
    xyz = np.concatenate(pts)

    # keep only samples on the outer surface of the union (drop faces inside neighbours)
    def inside(p):
        m = np.zeros(len(p), bool)
        for lo, hi in boxes:
            m |= np.all((p > np.add(lo, 1e-6)) & (p < np.subtract(hi, 1e-6)), axis=1)
        return m

    eps = 1e-3
    keep = np.ones(len(xyz), bool)
    for d in np.eye(3):
        keep &= ~(inside(xyz + eps * d) & inside(xyz - eps * d))
    xyz = xyz[keep]

    def truth(x, y):
        m = np.zeros(np.shape(x), bool)
        for lo, hi in boxes:
            m |= (x >= lo[0]) & (x < hi[0]) & (y >= lo[1]) & (y < hi[1])
        return m
    return xyz + np.asarray(offset), truth




def write_e57_with_normals(path, scans):
    """An E57 file of cartesian scans with normals in the surface-normals extension
    (``nor:normalX/Y/Z``), which pye57's writer does not write: ``scans`` are
    ``(xyz, normals, rotation (w, x, y, z), translation)``, one pose per scan."""
    import uuid
    import pye57
    from pye57 import libe57
    e = pye57.E57(path, mode="w")
    f = e.image_file
    f.extensionsAdd("nor", "http://www.libe57.org/E57_EXT_surface_normals.txt")
    names = ["cartesianX", "cartesianY", "cartesianZ", "nor:normalX", "nor:normalY", "nor:normalZ"]
    for k, (xyz, nrm, rot, tr) in enumerate(scans):
        scan = libe57.StructureNode(f)
        scan.set("guid", libe57.StringNode(f, "{%s}" % uuid.uuid4()))
        scan.set("name", libe57.StringNode(f, f"scan {k}"))
        pose = libe57.StructureNode(f)
        scan.set("pose", pose)
        for part, keys, vals in (("rotation", "wxyz", rot), ("translation", "xyz", tr)):
            node = libe57.StructureNode(f)
            for key, val in zip(keys, vals):
                node.set(key, libe57.FloatNode(f, float(val)))
            pose.set(part, node)
        cols = [np.ascontiguousarray(c, np.float64) for c in (*np.asarray(xyz).T, *np.asarray(nrm).T)]
        proto = libe57.StructureNode(f)
        for name, c in zip(names, cols):
            proto.set(name, libe57.FloatNode(f, 0.0, libe57.E57_DOUBLE, min(float(c.min()), -1.0),
                                             max(float(c.max()), 1.0)))
        points = libe57.CompressedVectorNode(f, proto, libe57.VectorNode(f, True))
        scan.set("points", points)
        e.data3d.append(scan)
        bufs = libe57.VectorSourceDestBuffer()
        for name, c in zip(names, cols):
            bufs.append(libe57.SourceDestBuffer(f, name, c, len(c), True, True))
        writer = points.writer(bufs)
        writer.write(len(cols[0]))
        writer.close()
    e.close()
