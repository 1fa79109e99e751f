"""``index``: build (or refresh) the spatial index of a point file."""
from __future__ import annotations

import os
import time


def register(sub) -> None:
    p = sub.add_parser("index", help="build the spatial index (.xsidx) of a point file, for sections of big clouds")
    p.add_argument("cloud")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cache", metavar="DIR", help="cache directory (default $XSECTION_CACHE or ~/.cache/xsection)")
    g.add_argument("--out", "-o", metavar="FILE.xsidx",
                   help="write a standalone index here instead (then section FILE.xsidx directly)")
    p.add_argument("--cell", type=float, default=None, metavar="M", help="cell edge in metres (default: automatic)")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_index)


def cmd_index(a) -> int:
    import numpy as np
    from ..core.errors import XSectionError
    from ..core.io import index as ix
    from ..core.io.readers import open_cloud
    from .options import Progress
    from ..core.io.outdir import check_name
    t0 = time.perf_counter()
    if a.out:
        check_name(a.out)
    if a.cache:
        check_name(a.cache, "cache")
    src = open_cloud(a.cloud)
    if isinstance(src, ix.IndexedSource):
        raise XSectionError(f"{os.path.basename(a.cloud)} is an index already")
    if a.cell is not None and (not np.isfinite(a.cell) or a.cell <= 0):
        raise XSectionError("--cell must be > 0 metres")
    bar = Progress(False if a.quiet else None)
    grid = None
    try:
        if a.cell is not None:
            sample = src.sample_local(ix.SAMPLE_POINTS)
            grid = ix.Grid(sample.min(axis=0) if len(sample) else np.zeros(3), np.full(3, a.cell))
        sig = dict(ix.file_signature(src.path), format=src.format, count=int(src.count))
        target = os.path.abspath(a.out) if a.out else ix.index_path_for(src.path, a.cache)
        if a.out and not target.endswith("." + ix.EXT):
            raise XSectionError(f"--out must end in .{ix.EXT}")
        reused = not a.out and a.cell is None and ix._valid_for(target, sig) is not None
        if not reused:
            if os.path.isdir(target):
                raise XSectionError(f"cannot write the index {target}: it is a directory")
            try:
                ix.build_index(src, target, grid=grid, keep_order=not a.out, progress=bar, source_info=sig)
            except OSError as exc:       # the cache or --out folder cannot be written
                raise XSectionError(f"cannot write the index {target}: {exc.strerror or exc}")
    finally:
        bar.done()
    idx = ix.IndexedSource(target)
    if not a.quiet:
        what = "up to date" if reused else f"built in {time.perf_counter() - t0:.1f} s"
        print(f"{target}: {idx.count} points, {len(idx.cells)} cells, "
              f"{os.path.getsize(target) / 1e6:.1f} MB ({what})")
    return 0
