#!/usr/bin/env python3
"""Speed benchmark: file -> filled section written, against CloudCompare 2.11, by frame size
and by point count.

Cases (each a plan section, t = 0.5 m; warm page cache; one fresh process per run):

* **by point count**: the synthetic ruin at 1M and 18M points (binary PLY, z = 1.0, 2 cm
  pixels: a 1 Mpx frame); the Arles frame (z = -1.5, 2 cm pixels: about 3000 x 3250 px, 10 Mpx)
  from the shared 5 cm cloud (1.4M points), from its 18.4M-point replica (13 copies, 1 cm
  jitter, PLY) and from its 110M-point replica (78 copies) as LAS and as PLY (CloudCompare's
  Debian build opens no LAS);
* **by frame size**: the 18.4M Arles replica at about 1, 10 and 50 Mpx (pixels of 6.2, 2
  and 0.88 cm; the 50 Mpx frame with ``--force``, over the default pixel budget).

For each: ``ours`` = ``python -m xsection_addon section FILE --plane … --out DIR`` end to
end (interpreter start, imports, read, slab, raster, every stage, all files written), the
median of ``--runs``, with the stage times of ``section.json`` (``timings_s``);
``CloudCompare`` = ``CloudCompare -SILENT -AUTO_SAVE OFF -O FILE -CROP … -RASTERIZE
-GRID_STEP p -VERT_DIR 2 -PROJ MAX -EMPTY_FILL EMPTY -OUTPUT_RASTER_Z`` on the same slab
(crop = the file's x/y extent and the slab's z range), median of ``--cc-runs``, run side
by side in the same script. It prints the tables and regenerates the ``speed`` block of
docs/benchmarks.md (not with ``--quick``).

Data: the ruins are generated into bench_data/ on first use; the Arles replicas come from
``benchmarks/bigdata.py prepare --only 110m`` (run here when missing; needs the shared
data folder beside the repository). CloudCompare: ``apt-get install cloudcompare``, or
``--install-cloudcompare`` (needs root).

    .venv/bin/python benchmarks/speed.py                 # everything, on a quiet machine
    .venv/bin/python benchmarks/speed.py --quick         # two small cases, 1 run each, no doc
    .venv/bin/python benchmarks/speed.py --cases arles-5cm,ruin-1m --runs 3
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
from dataclasses import dataclass

import numpy as np

from common import BENCH_DATA, ROOT, git_rev, machine, md_table, replace_block

import bigdata
from xsection_addon.core.io.readers import open_cloud
from xsection_synth import ruins


@dataclass
class Case:
    name: str
    axis: str            # "points" or "frame"
    path: callable       # -> the file (made on first use)
    z: float
    pixel: float
    force: bool = False
    thickness: float = 0.5


def ruin_file(millions: int) -> str:
    path = os.path.join(BENCH_DATA, f"ruin_{millions}m.ply")
    if not os.path.exists(path):
        os.makedirs(BENCH_DATA, exist_ok=True)
        t0 = time.perf_counter()
        _, cloud = ruins.sample_ruin("dense", seed=0, size=1.0, target_points=millions * 1_000_000)
        ruins.write_cloud(path + ".partial", cloud)
        os.replace(path + ".partial", path)
        print(f"generated {path}: {len(cloud):,} points in {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def arles(which: str):
    def path():
        if which == "5cm":
            if not os.path.exists(bigdata.ARLES):
                raise SystemExit(f"missing {bigdata.ARLES} (the shared data folder beside the repository)")
            return bigdata.ARLES
        p = {"18m": bigdata.ARLES_18M_PLY, "110m": bigdata.ARLES_110M_LAS, "110m-ply": bigdata.ARLES_110M_PLY}[which]
        if not os.path.exists(p):
            bigdata.prepare_arles()
            bigdata.prepare_arles_110m_ply() if which == "110m-ply" else None
        return p
    return path


CASES = [
    Case("ruin-1m", "points", lambda: ruin_file(1), 1.0, 0.02),
    Case("ruin-18m", "points", lambda: ruin_file(18), 1.0, 0.02),
    Case("arles-5cm", "points", arles("5cm"), -1.5, 0.02),
    Case("arles-18m", "points", arles("18m"), -1.5, 0.02),
    Case("arles-110m", "points", arles("110m"), -1.5, 0.02),
    Case("arles-110m-ply", "points", arles("110m-ply"), -1.5, 0.02),
    Case("arles-18m-1mpx", "frame", arles("18m"), -1.5, 0.062),
    Case("arles-18m-50mpx", "frame", arles("18m"), -1.5, 0.0088, force=True),
]
QUICK = ("ruin-1m", "arles-5cm")
STAGE_KEYS = ("slab", "raster", "auto", "evidence", "dilate", "erode", "classify", "bridges", "holes", "fill",
              "denoise", "ground", "subpixel", "write")


def warm(path: str) -> None:
    with open(path, "rb") as fh:
        while fh.read(1 << 24):
            pass


def ours(case: Case, path: str, runs: int):
    out = tempfile.mkdtemp(prefix="xs_speed_")
    cmd = [sys.executable, "-m", "xsection_addon", "section", path, "--plane", f"z={case.z}",
           "--thickness", str(case.thickness), "--pixel", str(case.pixel), "--out", out, "-q"]
    if case.force:
        cmd.append("--force")
    env = dict(os.environ, XSECTION_QUIET="1")
    times = []
    try:
        for _ in range(runs + 1):           # the first run only warms the interpreter's files
            t0 = time.perf_counter()
            r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
            times.append(time.perf_counter() - t0)
            if r.returncode != 0:
                raise SystemExit(f"section failed ({case.name}): {r.stderr}")
        meta = json.load(open(os.path.join(out, "section.json")))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return statistics.median(times[1:]), meta


def bounds(path: str):
    """x/y/z extent of the file (header box for LAS, the coordinate columns otherwise)."""
    src = open_cloud(path)
    b = src._bounds() if hasattr(src, "_bounds") else None
    if b is not None:
        return np.asarray(b[0], float), np.asarray(b[1], float)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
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


def cloudcompare(exe: str, case: Case, path: str, runs: int):
    """(median seconds, grid line) or (nan, why) when CloudCompare cannot do it."""
    lo, hi = bounds(path)
    h = case.thickness / 2
    box = f"{lo[0]}:{lo[1]}:{case.z - h}:{hi[0]}:{hi[1]}:{case.z + h}"
    work = tempfile.mkdtemp(prefix="xs_cc_")
    cmd = [exe, "-SILENT", "-AUTO_SAVE", "OFF", "-O", path, "-CROP", box, "-RASTERIZE",
           "-GRID_STEP", str(case.pixel), "-VERT_DIR", "2", "-PROJ", "MAX", "-EMPTY_FILL", "EMPTY",
           "-OUTPUT_RASTER_Z"]
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    times, log = [], ""
    try:
        for _ in range(runs):
            t0 = time.perf_counter()
            r = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=1800)
            times.append(time.perf_counter() - t0)
            log = r.stdout + r.stderr
            if "Raster grid" not in log:
                why = next((ln.strip() for ln in log.splitlines() if "rror" in ln or "Can't" in ln),
                           f"rc={r.returncode}")
                print(f"  CloudCompare did not rasterize {case.name}: {why}", file=sys.stderr)
                return float("nan"), f"no raster ({why[:80]})"
    finally:
        shutil.rmtree(work, ignore_errors=True)
    grid = next((ln.strip() for ln in log.splitlines() if "Grid size" in ln), "")
    return statistics.median(times), grid


def run(cases, runs: int, cc_runs: int, exe):
    rows = []
    for c in cases:
        path = c.path()
        warm(path)
        n = open_cloud(path).count
        t_ours, meta = ours(c, path, runs)
        t_cc, grid = cloudcompare(exe, c, path, cc_runs) if exe else (float("nan"), "")
        rows.append((c, path, n, t_ours, meta, t_cc, grid))
        print(f"{c.name:>16}: {n:>12,} points, {meta['width']}x{meta['height']} px, ours {t_ours:.2f} s"
              + (f", CloudCompare {t_cc:.2f} s, ratio {t_ours / t_cc:.3f}" if exe and t_cc == t_cc else ""),
              flush=True)
    return rows


def tables(rows, exe):
    head = ["case", "points", "file", "frame", "Mpx", "slab points", "ours (s)", "CloudCompare (s)", "ours / CC"]
    split_head = ["case", "Mpx"] + list(STAGE_KEYS) + ["Σ stages", "process"]
    out = {}
    for axis in ("points", "frame"):
        main, split = [], []
        for c, path, n, t, meta, tcc, grid in rows:
            if c.axis != axis and not (axis == "frame" and c.name == "arles-18m"):
                continue
            mpx = meta["width"] * meta["height"] / 1e6
            ok = tcc == tcc
            main.append([c.name, f"{n / 1e6:.1f}M", f"{os.path.splitext(path)[1][1:].upper()} "
                         f"{os.path.getsize(path) / 1e6:,.0f} MB", f"{meta['width']}×{meta['height']}",
                         f"{mpx:.1f}", f"{meta['points_in_slab']:,}", f"**{t:.2f}**",
                         f"{tcc:.2f}" if ok else "—", f"**{t / tcc:.2f}×**" if ok else "—"])
            tm = meta["timings_s"]
            split.append([c.name, f"{mpx:.1f}"] + [f"{tm.get(k, 0.0) * 1000:.0f}" for k in STAGE_KEYS]
                         + [f"{sum(tm.values()) * 1000:.0f}", f"{t * 1000:.0f}"])
        if main:
            out[axis] = (md_table(head, main), md_table(split_head, split))
    return out


def load_average() -> str:
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", help="comma-separated case names (default: all): " +
                    ", ".join(c.name for c in CASES))
    ap.add_argument("--quick", action="store_true",
                    help=f"only {', '.join(QUICK)}, 1 run each, docs untouched: checks the script end to end")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cc-runs", type=int, default=3)
    ap.add_argument("--no-cloudcompare", action="store_true")
    ap.add_argument("--install-cloudcompare", action="store_true")
    ap.add_argument("--no-doc", action="store_true")
    a = ap.parse_args(argv)
    names = QUICK if a.quick else (a.cases.split(",") if a.cases else [c.name for c in CASES])
    unknown = set(names) - {c.name for c in CASES}
    if unknown:
        ap.error(f"unknown cases {sorted(unknown)}")
    cases = [c for c in CASES if c.name in names]
    runs, cc_runs = (1, 1) if a.quick else (a.runs, a.cc_runs)
    exe = None if a.no_cloudcompare else cloudcompare_binary(a.install_cloudcompare)
    if not a.no_cloudcompare and not exe:
        print("CloudCompare not found: apt-get install cloudcompare (or --install-cloudcompare); "
              "running without it", file=sys.stderr)
    load0 = load_average()
    t0 = time.perf_counter()
    rows = run(cases, runs, cc_runs, exe)
    load1 = load_average()
    grids = {c.name: g for c, _, _, _, _, _, g in rows if g}
    tab = tables(rows, exe)
    text = [f"Generated by `benchmarks/speed.py` (commit {git_rev()}, {machine()}, {time.perf_counter() - t0:.0f} s; "
            f"load average {load0} at the start, {load1} at the end). Plan sections, t = 0.5 m, warm page cache; "
            f"medians of {runs} runs (ours) and {cc_runs} (CloudCompare), one process per run, side by side in "
            "one script. Ruin: the synthetic dense ruin (binary PLY), z = 1.0, 2 cm pixels. Arles: z = -1.5 "
            "from the shared 5 cm cloud (`arles-5cm`), its 13× replica with 1 cm jitter (`arles-18m`, PLY) and "
            "its 78× replica (`arles-110m` LAS, `arles-110m-ply` PLY: the Debian CloudCompare opens no LAS), 2 cm "
            "pixels unless the case says otherwise.", ""]
    for axis, title in (("points", "By point count"), ("frame", "By frame size (the 18.4M Arles replica)")):
        if axis in tab:
            text += [f"**{title}**", "", tab[axis][0], "",
                     "Where the time goes (ms, `section.json` → `timings_s` of the last run; \"process\" is the "
                     "whole command, interpreter start, imports and writing every stage image included):", "",
                     tab[axis][1], ""]
    if exe:
        text.append("CloudCompare 2.11 command: `-SILENT -AUTO_SAVE OFF -O FILE -CROP xmin:ymin:z0:xmax:ymax:z1 "
                    "-RASTERIZE -GRID_STEP p -VERT_DIR 2 -PROJ MAX -EMPTY_FILL EMPTY -OUTPUT_RASTER_Z` (grid "
                    "sizes: " + "; ".join(f"{k}: {v.lower()}" for k, v in grids.items()) + "). The Debian build has "
                    "no GDAL, so it computes the raster and prints \"GDAL not supported … Can't generate a raster\" "
                    "instead of writing it: the time shown is open + crop + rasterize without the file write. It "
                    "also warns that `EMPTY` is an unknown fill strategy and leaves cells empty, as asked. A dash: "
                    "CloudCompare made no raster of that file (its message is printed by the script).")
    block = "\n".join(text)
    print(block)
    if not (a.no_doc or a.quick):
        replace_block("speed", block)
        print("wrote docs/benchmarks.md (speed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
