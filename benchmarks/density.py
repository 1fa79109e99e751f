#!/usr/bin/env python3
"""Density statistics and sections of the two real scans in ../shared/data.

For ``scan2bim_floor_sample3.ply`` (multi-room floor, outliers ±600 m) and
``arles_saint_blaise_5cm.ply`` (church and square, 1.42 M points):

* peak density (100 bins per bounding-box dimension; raw bbox and robust
  extent), nearest-neighbour spacing (thesis Table 2), key-4 sparse points
  under both rules, with the wall and CPU time of the spacing;
* sections (K=1 n=3 t=0.5 and ``--auto``) with the slice spacing analysis;
* small figures under docs/img/ (each < 300 kB) and a full HTML report in
  bench_out/real_report.html (not committed: it embeds the real data's images).

Regenerates the ``density_real`` block of docs/benchmarks.md.  Skips (exit 0)
when ../shared/data is absent.

    .venv/bin/python benchmarks/density.py [--no-doc]
"""
import argparse
import os
import sys
import time

import cv2
import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis import density as dn
from xsection_addon.core.analysis import report as rp
from xsection_addon.core.neighbours import nn_distance
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import as_source, run_section
from xsection_addon.core.section.plane import parse_plane

DATA = os.path.normpath(os.path.join(ROOT, "..", "shared", "data"))
SCANS = {
    "floor": ("scan2bim_floor_sample3.ply", ["z=0.3"]),
    "arles": ("arles_saint_blaise_5cm.ply", ["z=-2.0", "x=0.0"]),
}
FIXED = dict(k=1, depth=3, thickness=0.5)
AUTO = dict(auto=True)
MAX_PNG = 300_000


def save_small(img, path, width=900):
    """Write ``img`` (RGB) as PNG no larger than MAX_PNG bytes (shrinking if needed)."""
    w = width
    while True:
        small = rp.shrink(img, w)
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(small[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if len(buf) <= MAX_PNG or w < 200:
            with open(path, "wb") as fh:
                fh.write(buf.tobytes())
            return len(buf)
        w = int(w * 0.8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-doc", action="store_true")
    a = ap.parse_args(argv)
    if not os.path.isdir(DATA):
        print(f"skipped: {DATA} is not present")
        return 0
    img_dir = os.path.join(ROOT, "docs", "img")
    os.makedirs(img_dir, exist_ok=True)
    dens_rows, speed_rows, sec_rows, items = [], [], [], []
    t_all = time.perf_counter()
    for key, (fname, planes) in SCANS.items():
        path = os.path.join(DATA, fname)
        src = as_source(path)
        t0 = time.perf_counter()
        rep = dn.analyse(src, None, name=fname)
        info = rep.info
        # the spacing alone, wall and CPU time
        xyz = rep.xyz
        c0, w0 = time.process_time(), time.perf_counter()
        nn_distance(xyz)
        speed_rows.append([fname, f"{len(xyz):,}", f"{time.perf_counter() - w0:.2f}", f"{time.process_time() - c0:.2f}"])
        save_small(rep.histogram_image(), os.path.join(img_dir, f"density_{key}_hist.png"), 760)
        items.append(rp.Item("density", fname, info, {"nearest-neighbour spacing": rep.histogram_image()}, "run"))
        for ext in ("bbox", "robust"):
            pk = info["peak_density"][ext]
            dens_rows.append([fname, ext, " × ".join(f"{b:.3g}" for b in pk["bin_size_m"]),
                              f"{pk['peak_points_per_bin']:,}", f"{pk['peak_points_per_m3']:,.0f}",
                              f"{pk['occupied_bins']:,}", f"{pk['points_outside']:,}"])
        for which in ("all", "inliers"):
            s = info["spacing"][which]
            dens_rows.append([fname, f"spacing ({which}, {s['points']:,} pts)",
                              f"mode {s['mode_m'] * 100:.2f}", f"median {s['median_m'] * 100:.2f}",
                              f"mean {s['mean_m'] * 100:.2f}", f"p75 {s['p75_m'] * 100:.2f}",
                              f"max {s['max_m'] * 100:,.1f}"])
        sp = info["sparse"]
        dens_rows.append([fname, "sparse (> 0.75 × max)",
                          f"thesis: max {sp['thesis']['max_spacing_m']:.3g} m", f"{sp['thesis']['points']:,} pts",
                          f"robust: max {sp['robust']['max_spacing_m']:.3g} m", f"{sp['robust']['points']:,} pts", ""])
        print(f"{fname}: density in {time.perf_counter() - t0:.1f} s")
        for spec in planes:
            plane = parse_plane(spec)
            for cfg, kw in (("fixed", FIXED), ("auto", AUTO)):
                t1 = time.perf_counter()
                res = run_section(src, plane, SectionParams(**kw))
                ts = time.perf_counter() - t1
                sl = dn.slice_spacing(src, plane, section=res, spacing=rep.spacing.spacing, xyz=xyz)
                si = sl.info
                p = res.params
                sec_rows.append([fname, spec, cfg, f"{p['k']}×{p['depth']}", f"{p['thickness']:.2f}",
                                 f"{res.frame.width}×{res.frame.height}", f"{res.slab_points:,}",
                                 f"{res.stats['section_area_m2']:.2f}", f"{si['bridge_m'] * 100:.0f}",
                                 f"{si['slab_spacing']['median_m'] * 100:.2f}",
                                 f"{si['share_over_bridge'] * 100:.2f}", si["free_ends"], f"{ts:.1f}"])
                tag = f"{key}_{spec.replace('=', '').replace('.', '_').replace('-', 'm')}_{cfg}"
                if cfg == "auto":
                    save_small(rp.mask_image(res.mask), os.path.join(img_dir, f"real_{tag}_section.png"))
                    save_small(sl.image(), os.path.join(img_dir, f"real_{tag}_spacing.png"))
                from xsection_addon.core.io.export import section_metadata
                items.append(rp.Item("section", f"{fname} {spec} ({cfg})", section_metadata(res, {}),
                                     {"section": rp.mask_image(res.mask)}, "run"))
                items.append(rp.Item("density", f"{fname} {spec} ({cfg})", {"slice": si, "name": fname},
                                     {"spacing map of the slice": sl.image()}, "run"))
                print(f"  {spec} {cfg}: K={p['k']} n={p['depth']} t={p['thickness']:.2f}, "
                      f"{si['free_ends']} free ends, {si['share_over_bridge'] * 100:.2f} % over bridge ({ts:.1f} s)")
    elapsed = time.perf_counter() - t_all
    out = os.path.join(ROOT, "bench_out", "real_report.html")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        fh.write(rp.build_html(items, title="Real scans: density and sections"))
    print(f"wrote {os.path.relpath(out, ROOT)} ({os.path.getsize(out) / 1e6:.1f} MB)")
    if a.no_doc:
        return 0
    doc = [f"Generated by `benchmarks/density.py` (commit {git_rev()}, {machine()}, {elapsed:.0f} s) on "
           "`../shared/data`. Peak density: 100 bins per bounding-box dimension, over the raw bounding box "
           "(`bbox`, the thesis) and over the robust extent (`robust`: per axis the 1 %–99 % core extended up to "
           "the first empty gap wider than 5 % of its span, see docs/density.md). Spacing = exact nearest-"
           "neighbour distance of every point, in cm; `inliers` = points inside the robust extent.", "",
           md_table(["scan", "extent / statistic", "bin (m) / …", "peak pts/bin / …", "peak pts/m³ / …",
                     "occupied bins / …", "points left out / …"], dens_rows), "",
           "Nearest-neighbour spacing of every point (grid hash, 2 threads; wall and CPU seconds):", "",
           md_table(["scan", "points", "wall s", "CPU s"], speed_rows), "",
           "Sections (pixel 0.02 m) with the slice analysis: `bridge` = the gap the closing spans, "
           "(2·n·K + 1) pixels; `over bridge` = slab points whose spacing exceeds it; `free ends` = where the "
           "closed outline stops (an unbridged gap, or a real end such as a wall scanned from one side):", "",
           md_table(["scan", "plane", "config", "K×n", "t (m)", "raster", "slab points", "area (m²)",
                     "bridge (cm)", "median slab spacing (cm)", "over bridge (%)", "free ends", "section s"],
                    sec_rows), ""]
    for key, (fname, planes) in SCANS.items():
        doc.append(f"![{fname} spacing](img/density_{key}_hist.png)")
        for spec in planes:
            tag = f"{key}_{spec.replace('=', '').replace('.', '_').replace('-', 'm')}_auto"
            doc.append(f"![{fname} {spec} section](img/real_{tag}_section.png) "
                       f"![{fname} {spec} spacing map](img/real_{tag}_spacing.png)")
        doc.append("")
    doc.append("Spacing maps: grey = the section, darker grey = the closed profile, each point pixel coloured by "
               "spacing / bridge (green ≪ 1, red ≥ 1), blue rings = free ends of the closed outline.")
    replace_block("density_real", "\n".join(doc))
    print("wrote docs/benchmarks.md (density_real) and docs/img/density_*, real_*")
    return 0


if __name__ == "__main__":
    sys.exit(main())
