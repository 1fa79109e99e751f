"""Import speed: ``bpy.ops.xsection.import_cloud`` vs Blender's ``bpy.ops.wm.ply_import``.

Writes a binary PLY of N points (x, y, z float + red, green, blue uchar: a
wavy synthetic surface with noise, default 5 M points) and imports it with
both, alternating, several times in one headless session; prints each
run, the medians and the ratio ours / Blender's (target <= 1.0).

Both start from an empty scene and end with a mesh object holding the
points and a colour attribute.  Ours also sets up what the add-on needs
(global shift, the points modifier and material, attributes for every PLY
property, a display radius from the point spacing).

    .venv/bin/python benchmarks/blender_import.py [--points 5000000] [--runs 3]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def write_cloud(path: str, n: int, seed: int = 0) -> None:
    import numpy as np
    from xsection_addon.core.io.readers.ply import write_ply
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 40.0, (n, 2))
    z = 0.6 * np.sin(xy[:, 0] / 3.0) * np.cos(xy[:, 1] / 5.0) + rng.normal(0, 0.003, n)
    xyz = np.column_stack([xy, z]).astype(np.float32)
    rgb = np.empty((n, 3), np.uint8)
    rgb[:, 0] = np.clip(150 + 60 * np.sin(xy[:, 0] / 7.0), 0, 255)
    rgb[:, 1] = np.clip(130 + 50 * np.cos(xy[:, 1] / 6.0), 0, 255)
    rgb[:, 2] = rng.integers(80, 120, n)
    write_ply(path, xyz, rgb=rgb, comments=["xsection import benchmark"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=5_000_000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--keep", help="PLY path to reuse / keep (default: a temp file)")
    a = ap.parse_args(argv)

    tmp = tempfile.mkdtemp(prefix="xsection_bench_")
    os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(tmp, "blender_user"))
    path = a.keep or os.path.join(tmp, f"cloud_{a.points}.ply")
    if not os.path.exists(path):
        t = time.perf_counter()
        write_cloud(path, a.points)
        print(f"wrote {a.points:,} points to {path} ({os.path.getsize(path) / 1e6:.0f} MB) "
              f"in {time.perf_counter() - t:.1f} s")

    import bpy
    import xsection_addon
    xsection_addon.register()
    try:
        ours, theirs = [], []
        for run in range(a.runs):
            for label, times in (("xsection.import_cloud", ours), ("wm.ply_import", theirs)):
                bpy.ops.wm.read_factory_settings(use_empty=True)
                # the page cache is warm for both: the file was just written / read
                t = time.perf_counter()
                if label == "wm.ply_import":
                    res = bpy.ops.wm.ply_import(filepath=path)
                else:
                    # every point, as wm.ply_import does (no display proxy)
                    res = bpy.ops.xsection.import_cloud(filepath=path, max_points=a.points)
                dt = time.perf_counter() - t
                obj = bpy.context.active_object or (bpy.context.selected_objects or [None])[0]
                n = len(obj.data.vertices) if obj is not None else 0
                assert res == {'FINISHED'} and n == a.points, (label, res, n)
                times.append(dt)
                print(f"run {run + 1}: {label:<22} {dt:6.3f} s  ({n:,} points)")
        mo, mt = statistics.median(ours), statistics.median(theirs)
        print(f"median: xsection.import_cloud {mo:.3f} s, wm.ply_import {mt:.3f} s, "
              f"ratio {mo / mt:.2f} (target <= 1.0)")
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        xsection_addon.unregister()
        if not a.keep:
            for f in os.listdir(tmp):
                p = os.path.join(tmp, f)
                if os.path.isfile(p):
                    os.remove(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
