#!/usr/bin/env python3
"""Speed benchmark: file -> filled section written, against CloudCompare 2.11.

For synthetic ruins of 1M, 5M and 18M points (binary PLY, generated into
bench_data/ on first use), with a warm page cache:

* ``ours``: the CLI end to end as a user runs it — a fresh
  ``python -m xsection_addon section FILE --plane z=1.0 --thickness 0.5
  --pixel 0.02 --out DIR`` process (interpreter start, imports, read, slab,
  raster, every stage, all files written); the median of ``--runs`` runs,
  and the per-stage split from section.json;
* ``CloudCompare``: ``CloudCompare -SILENT -AUTO_SAVE OFF -O FILE -CROP ...
  -RASTERIZE -GRID_STEP 0.02 -VERT_DIR 2 -PROJ MAX -EMPTY_FILL EMPTY
  -OUTPUT_RASTER_Z`` on the same slab (crop = the file's x/y extent, z in
  [0.75, 1.25]), run side by side in the same script.

It prints a table and regenerates the ``speed`` block of docs/benchmarks.md.
CloudCompare comes from Debian (``apt-get install cloudcompare``); pass
``--install-cloudcompare`` to let the script install it (needs root).

    .venv/bin/python benchmarks/speed.py [--sizes 1,5,18] [--runs 5] [--no-doc]
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from common import BENCH_DATA, ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.io.readers import open_cloud
from xsection_synth import ruins

PLANE_Z, THICKNESS, PIXEL = 1.0, 0.5, 0.02


def cloud_file(millions: int) -> str:
    path = os.path.join(BENCH_DATA, f"ruin_{millions}m.ply")
    if not os.path.exists(path):
        os.makedirs(BENCH_DATA, exist_ok=True)
        t0 = time.perf_counter()
        _, cloud = ruins.sample_ruin("dense", seed=0, size=1.0, target_points=millions * 1_000_000)
        ruins.write_cloud(path + ".partial", cloud)
        os.replace(path + ".partial", path)
        print(f"generated {path}: {len(cloud):,} points in {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def warm(path: str) -> None:
    with open(path, "rb") as fh:
        while fh.read(1 << 24):
            pass


def ours(path: str, runs: int):
    out = tempfile.mkdtemp(prefix="xs_speed_")
    cmd = [sys.executable, "-m", "xsection_addon", "section", path, "--plane", f"z={PLANE_Z}",
           "--thickness", str(THICKNESS), "--pixel", str(PIXEL), "--out", out, "-q"]
    times = []
    for _ in range(runs + 1):           # the first run only warms the interpreter's files
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if r.returncode != 0:
            raise SystemExit(f"section failed: {r.stderr}")
    meta = json.load(open(os.path.join(out, "section.json")))
    shutil.rmtree(out, ignore_errors=True)
    return statistics.median(times[1:]), meta


def bounds(path: str):
    src = open_cloud(path)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for _, x, y, z in src.chunks():
        for k, c in enumerate((x, y, z)):
            lo[k] = min(lo[k], float(np.nanmin(c)))
            hi[k] = max(hi[k], float(np.nanmax(c)))
    return lo, hi


def cloudcompare_binary(install: bool):
    exe = shutil.which("CloudCompare")
    if exe or not install:
        return exe
    subprocess.run(["apt-get", "install", "-y", "-q", "cloudcompare"], check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return shutil.which("CloudCompare")


def cloudcompare(exe: str, path: str, runs: int):
    lo, hi = bounds(path)
    h = THICKNESS / 2
    box = f"{lo[0]}:{lo[1]}:{PLANE_Z - h}:{hi[0]}:{hi[1]}:{PLANE_Z + h}"
    work = tempfile.mkdtemp(prefix="xs_cc_")
    cmd = [exe, "-SILENT", "-AUTO_SAVE", "OFF", "-O", path, "-CROP", box, "-RASTERIZE",
           "-GRID_STEP", str(PIXEL), "-VERT_DIR", "2", "-PROJ", "MAX", "-EMPTY_FILL", "EMPTY",
           "-OUTPUT_RASTER_Z"]
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    times, log = [], ""
    for _ in range(runs):
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=900)
        times.append(time.perf_counter() - t0)
        log = r.stdout + r.stderr
        if "Raster grid" not in log:
            raise SystemExit(f"CloudCompare did not rasterize (rc={r.returncode}):\n{log[-2000:]}")
    shutil.rmtree(work, ignore_errors=True)
    grid = next((ln.strip() for ln in log.splitlines() if "Grid size" in ln), "")
    return statistics.median(times), grid, log


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1,5,18", help="millions of points (default 1,5,18)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--cc-runs", type=int, default=3)
    ap.add_argument("--no-cloudcompare", action="store_true")
    ap.add_argument("--install-cloudcompare", action="store_true")
    ap.add_argument("--no-doc", action="store_true")
    a = ap.parse_args(argv)
    exe = None if a.no_cloudcompare else cloudcompare_binary(a.install_cloudcompare)
    if not a.no_cloudcompare and not exe:
        print("CloudCompare not found: apt-get install cloudcompare (or --install-cloudcompare); "
              "running without it", file=sys.stderr)
    rows, split_rows = [], []
    cc_note = ""
    for m in [int(s) for s in a.sizes.split(",")]:
        path = cloud_file(m)
        warm(path)
        n = open_cloud(path).count
        t_ours, meta = ours(path, a.runs)
        t_cc, grid, log = cloudcompare(exe, path, a.cc_runs) if exe else (float("nan"), "", "")
        if grid:
            cc_note = grid
        ratio = t_ours / t_cc if exe else float("nan")
        size_mb = os.path.getsize(path) / 1e6
        rows.append([f"{n / 1e6:.1f}M", f"{size_mb:.0f} MB", f"{meta['width']}×{meta['height']}",
                     f"{meta['points_in_slab']:,}", f"**{t_ours:.2f}**",
                     f"{t_cc:.2f}" if exe else "—", f"**{ratio:.2f}×**" if exe else "—"])
        tm = meta["timings_s"]
        split_rows.append([f"{n / 1e6:.1f}M"] + [f"{tm.get(k, 0.0) * 1000:.0f}" for k in
                          ("slab", "raster", "dilate", "erode", "bridges", "holes", "denoise", "subpixel",
                           "write")] + [f"{sum(tm.values()) * 1000:.0f}", f"{t_ours * 1000:.0f}"])
        print(f"{n:>12,} points: ours {t_ours:.3f} s"
              + (f", CloudCompare {t_cc:.3f} s, ratio {ratio:.3f}" if exe else ""), flush=True)
    head = ["points", "file", "raster", "slab points", "ours (s)", "CloudCompare (s)", "ours / CC"]
    split_head = ["points", "slab", "raster", "dilate", "erode", "bridges", "holes", "denoise",
                  "subpixel", "write", "Σ stages", "process"]
    print(md_table(head, rows))
    print(md_table(split_head, split_rows))
    if not a.no_doc:
        text = [f"Generated by `benchmarks/speed.py` (commit {git_rev()}, {machine()}). Synthetic ruin "
                f"(dense scan) as binary PLY, warm page cache; plan section z = {PLANE_Z}, t = {THICKNESS}, "
                f"pixel {PIXEL} m; medians of {a.runs} runs (ours) and {a.cc_runs} (CloudCompare), one "
                "process per run, measured side by side in one script.", "",
                md_table(head, rows), "",
                "Where the time goes (ms, from `section.json` → `timings_s` of the last run; "
                "\"process\" is the whole command, interpreter start and imports included):", "",
                md_table(split_head, split_rows), ""]
        if exe:
            text.append(f"CloudCompare 2.11 command: `-SILENT -AUTO_SAVE OFF -O FILE -CROP "
                        f"xmin:ymin:{PLANE_Z - THICKNESS / 2}:xmax:ymax:{PLANE_Z + THICKNESS / 2} -RASTERIZE "
                        f"-GRID_STEP {PIXEL} -VERT_DIR 2 -PROJ MAX -EMPTY_FILL EMPTY -OUTPUT_RASTER_Z` "
                        f"({cc_note.lower()}). The Debian build has no GDAL, so it computes the raster and "
                        "prints \"GDAL not supported … Can't generate a raster\" instead of writing it: the "
                        "time shown is open + crop + rasterize without the file write. It also warns that "
                        "`EMPTY` is an unknown fill strategy and leaves cells empty, as asked.")
        replace_block("speed", "\n".join(text))
        print("wrote docs/benchmarks.md (speed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
