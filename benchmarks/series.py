#!/usr/bin/env python3
"""Series benchmark: 50 parallel sections in one pass vs 50 separate ``section`` runs.

On the 18M-point synthetic ruin (``sample_ruin("dense", target_points=18_000_000)``,
written once as binary PLY to bench_data/ruin_18m.ply and reused), 50 front
sections y = 0.5, 0.95, … 22.55 (t = 0.5 m, pixel 0.02 m, every stage image
written, as a user runs it):

* ``separate``: 50 fresh ``python -m xsection_addon section CLOUD --plane y=c``
  processes, one after the other (interpreter, imports, open, scan, pipeline,
  write — each);
* ``series own``: one ``python -m xsection_addon series CLOUD --axis y ...
  --frame-mode own`` process (each section on its own extent, exactly as the
  separate runs: the script checks that every mask is identical);
* ``series common``: the same with the default common frame (all masks on one
  grid), and ``series common + backdrop``: with a 10 m depth backdrop per
  section from the same pass.

Prints the table and regenerates the ``series`` block of docs/benchmarks.md.

    .venv/bin/python benchmarks/series.py [--sections 50] [--no-doc]
"""
import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from common import BENCH_DATA, ROOT, git_rev, machine, md_table, replace_block

RUIN = os.path.join(BENCH_DATA, "ruin_18m.ply")
PY = sys.executable


def ensure_cloud():
    if os.path.exists(RUIN):
        return RUIN
    from xsection_synth import ruins
    print("writing bench_data/ruin_18m.ply (synthetic ruin, dense, 18M points) ...", flush=True)
    _, cloud = ruins.sample_ruin("dense", seed=0, size=1.0, target_points=18_000_000)
    os.makedirs(BENCH_DATA, exist_ok=True)
    ruins.write_cloud(RUIN + ".partial", cloud)
    os.replace(RUIN + ".partial", RUIN)
    return RUIN


CPU = [0.0]


def run(cmd):
    """Wall seconds of a child process (its CPU seconds are added to CPU[0])."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU[0] += (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr}")
    return dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sections", type=int, default=50)
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--keep", help="keep the outputs in this folder")
    a = ap.parse_args()
    cloud = ensure_cloud()
    n = a.sections
    start, step = 0.5, 0.45
    values = [round(start + i * step, 9) for i in range(n)]
    stop = values[-1]
    work = a.keep or tempfile.mkdtemp(prefix="xs-series-bench-")
    os.makedirs(work, exist_ok=True)
    # warm the page cache (both sides read the same file)
    with open(cloud, "rb") as fh:
        while fh.read(1 << 24):
            pass
    print(f"{n} sections y = {start} .. {stop} step {step} of {cloud}", flush=True)

    load0 = os.getloadavg()[0]
    t_sep = []
    CPU[0] = 0.0
    for i, c in enumerate(values):
        out = os.path.join(work, "separate", f"{i:03d}")
        t_sep.append(run([PY, "-m", "xsection_addon", "section", cloud, "--plane", f"y={c}",
                          "--thickness", "0.5", "--pixel", "0.02", "--out", out, "--quiet"]))
        if (i + 1) % 10 == 0:
            print(f"  separate: {i + 1}/{n}, {sum(t_sep):.1f} s", flush=True)
    total_sep = sum(t_sep)
    cpu_sep = CPU[0]
    base = [PY, "-m", "xsection_addon", "series", cloud, "--axis", "y", "--from", str(start), "--to",
            str(stop), "--step", str(step), "--thickness", "0.5", "--pixel", "0.02", "--quiet"]
    rows = []
    results = {}
    for label, extra in (("series own", ["--frame-mode", "own"]), ("series common", []),
                         ("series common + backdrop", ["--backdrop", "--depth-limit", "10"])):
        out = os.path.join(work, label.replace(" ", "_").replace("+", "p"))
        CPU[0] = 0.0
        dt = run(base + extra + ["--out", out])
        with open(os.path.join(out, "index.json")) as fh:
            idx = json.load(fh)
        results[label] = (dt, idx, out, CPU[0])
        print(f"  {label}: {dt:.1f} s (scan {idx['timings_s']['scan']:.2f} s)", flush=True)

    # the own-frame series must reproduce the separate runs pixel for pixel
    _, idx_own, out_own, _ = results["series own"]
    same = 0
    for i, e in enumerate(idx_own["sections"]):
        m1 = cv2.imread(os.path.join(work, "separate", f"{i:03d}", "mask.png"), cv2.IMREAD_UNCHANGED)
        m2 = cv2.imread(os.path.join(out_own, e["dir"], "mask.png"), cv2.IMREAD_UNCHANGED)
        same += int(m1 is not None and m2 is not None and m1.shape == m2.shape and np.array_equal(m1, m2))
    rows.append([f"{n} separate `section` runs", f"{total_sep:.1f}", f"{cpu_sep:.1f}", f"{total_sep / n:.2f}",
                 "1.0×", "1.0×", f"{n} scans"])
    for label, (dt, idx, _, cpu) in results.items():
        rows.append([f"`series` ({label[7:]})", f"{dt:.1f}", f"{cpu:.1f}", f"{dt / n:.2f}", f"{total_sep / dt:.1f}×",
                     f"{cpu_sep / cpu:.1f}×", f"1 scan, {idx['timings_s']['scan']:.2f} s"])
    load1 = os.getloadavg()[0]
    print()
    table = md_table(["run", "wall s", "CPU s", "wall s / section", "speed-up (wall)", "speed-up (CPU)", "reads"],
                     rows)
    print(table)
    print(f"\nmasks identical to the separate runs (own frames): {same}/{n}")
    common = results["series common"][1]["common_frame"]
    print(f"load average {load0:.1f} at the start, {load1:.1f} at the end")
    text = (f"### Section series (benchmarks/series.py)\n\n"
            f"{n} front sections y = {start} … {stop} m (step {step} m, t = 0.5 m, pixel 2 cm, every stage "
            f"image written) of the 18M-point synthetic ruin (`bench_data/ruin_18m.ply`), warm page cache; "
            f"each row is wall time of whole CLI processes.\n\n{table}\n\n"
            f"The own-frame series reproduces the separate runs pixel for pixel ({same}/{n} masks identical). "
            f"The common frame is {common['width']} × {common['height']} px for every section "
            f"(own frames are smaller: the series' extent is the union of all slabs). "
            f"CPU s = user + system time of the processes; the machine is shared (load average "
            f"{load0:.1f} at the start, {load1:.1f} at the end), so the CPU ratio is the steadier figure. "
            f"Machine: {machine()}, commit {git_rev()}.")
    if not a.no_doc:
        replace_block("series", text)
        print("updated docs/benchmarks.md (block series)")
    if not a.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
