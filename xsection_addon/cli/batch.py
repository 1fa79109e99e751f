"""``batch``: many planes through a site (one or many files), optionally on Dask."""
from __future__ import annotations

import os
import time

#: the kind of result in the output folder's marker
KIND = "batch"


def register(sub) -> None:
    from .options import add_section_args
    p = sub.add_parser("batch", help="many section planes through a site (files = tiles), optionally on a Dask cluster")
    p.add_argument("clouds", nargs="+", metavar="CLOUD", help="point file(s); several files are the tiles of one site")
    p.add_argument("--planes", required=True, metavar="JSON",
                   help='planes file: [{"name": "plan", "plane": "z=1.0"}, {"origin": [..], "normal": [..]}, ...]')
    p.add_argument("--out", "-o", required=True, help="output directory (one sub-folder per plane)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786")
    g.add_argument("--workers", type=int, default=0, help="start a local Dask cluster of N worker processes (0: no Dask)")
    p.add_argument("--tile-points", type=int, default=None, help="points per tile task (default 8M)")
    add_section_args(p)
    p.add_argument("--no-stages", action="store_true", help="do not write the stage_*.png images")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_batch)


def cmd_batch(a) -> int:
    from ..core.errors import XSectionError
    from ..core.io.export import write_section
    from ..core.io.outdir import check_target, staged_folder, write_file
    from ..core.runs import batch
    from .options import params_from_args, progress_bar, warn
    t0 = time.perf_counter()
    params = params_from_args(a)
    jobs = batch.load_planes(a.planes, params.slab_thickness)
    if a.workers < 0:
        raise XSectionError("--workers must be >= 0")
    if a.tile_points is not None and a.tile_points < 1:
        raise XSectionError(f"--tile-points must be at least 1, got {a.tile_points}")
    out = check_target(a.out, KIND)
    with progress_bar(a) as bar:
        res = batch.run_batch(a.clouds, jobs, params, out_dir=None, scheduler=a.scheduler, workers=a.workers,
                              tile_points=a.tile_points or batch.TILE_POINTS, progress=bar)
    summary = {"format": "xsection-batch", "clouds": [os.path.abspath(c) for c in a.clouds],
               "workers": res.workers, "tiles": res.tiles, "planes": []}
    lines = []
    # every plane's folder and batch.json go into --out at once: all of them or none
    with staged_folder(out, KIND) as tmp:
        for name, r in res.results.items():
            write_section(r, os.path.join(tmp, name), stages=not a.no_stages)
            summary["planes"].append({"name": name, "plane": r.plane.to_dict(), "folder": name,
                                      "points_in_slab": int(r.slab_points),
                                      "section_area_m2": r.stats["section_area_m2"], "warnings": r.warnings})
            lines.append(f"{name}: {r.frame.width}x{r.frame.height} px, {r.slab_points} slab points, "
                         f"{r.stats['section_area_m2']:.2f} m² -> {os.path.join(out, name)}")
        summary["seconds"] = round(time.perf_counter() - t0, 3)
        write_file(os.path.join(tmp, "batch.json"), summary)
    for name, r in res.results.items():
        warn(a, r.warnings, prefix=f"{name}: ")
    if not a.quiet:
        print("\n".join(lines))
        print(f"{len(jobs)} planes, {res.tiles} tiles, {res.workers} ({summary['seconds']:.2f} s)")
    return 0
