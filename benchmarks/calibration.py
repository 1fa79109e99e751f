#!/usr/bin/env python3
"""Calibration benchmark: does ``--auto`` beat the thesis's fixed K=1, n=3, t=0.5?

For every scan variant of the synthetic ruin (dense, medium, sparse, patchy)
and every suggested section, the section is cut with

* ``thesis``  the method as published: K=1, n=3, t=0.5, area rule (< 2 m²), no
              leak-tolerant fill, no outline completion, no boundary correction
* ``fixed``   this pipeline at K=1, n=3, t=0.5
* ``auto``    this pipeline with ``--auto`` (reach and thickness chosen)
* ``auto@0.5`` ``--auto`` with t = 0.5 given, so only the reach is chosen
* ``thesis+auto`` the published method with the reach chosen by ``--auto`` (t = 0.5)
* sweeps: this pipeline and the published method at t = 0.5 with every
  closing reach r = n·K from 1 to 6 (K = r, n = 1; any n·K = r gives the same
  closing), plus the reach ``auto@0.5`` chose when it is above 6

and scored against the exact section of the solid (``Ruin.section_truth``).
It prints the tables, draws IoU against reach per variant
(docs/img/calibration_reach.png) and regenerates the ``calibration`` block
of docs/benchmarks.md.

    .venv/bin/python benchmarks/calibration.py [--variants dense,sparse] [--size 1] [--no-doc]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis import charts
from xsection_addon.core.analysis.evaluate import compare_masks
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_synth import ruins

VARIANTS = ("dense", "medium", "sparse", "patchy")
CONFIGS = {
    "thesis": dict(k=1, depth=3, thickness=0.5, fill_rule="area", max_hole_area=2.0, leak_gap=0.0,
                   bridge_gap=0.0, subpixel=False),
    "fixed": dict(k=1, depth=3, thickness=0.5),
    "auto": dict(auto=True),
    "auto@0.5": dict(auto=True, thickness=0.5),
}
CONFIGS["thesis+auto"] = dict(CONFIGS["thesis"], auto=True)
#: the two methods swept over the reach (both at t = 0.5)
SWEEPS = {"sweep": dict(thickness=0.5), "thesis_sweep": dict(CONFIGS["thesis"])}
REACHES = tuple(range(1, 7))


def score(cloud, plane, ruin, pixel, kw, truth_cache):
    res = run_section(cloud, plane, SectionParams(pixel=pixel, **kw))
    key = (res.frame.u0, res.frame.v0, res.frame.width, res.frame.height)
    if key not in truth_cache:
        truth_cache[key] = ruin.section_truth(plane, res.frame)
    m = compare_masks(res.mask, truth_cache[key])
    return {"iou": m["iou"], "fp": m["fp"], "fn": m["fn"], "k": res.params["k"], "n": res.params["depth"],
            "t": res.params["thickness"], "r": res.params["k"] * res.params["depth"]}


def run(variants, size, seed, pixel):
    rows = []
    for variant in variants:
        t0 = time.perf_counter()
        ruin, cloud = ruins.sample_ruin(variant, seed=seed, size=size)
        print(f"\n== {variant}: {len(cloud):,} points ({time.perf_counter() - t0:.1f} s)")
        for name, plane in ruin.suggested_sections():
            cache = {}
            row = {"variant": variant, "section": name}
            for cfg, kw in CONFIGS.items():
                row[cfg] = score(cloud, plane, ruin, pixel, kw, cache)
            reaches = sorted(set(REACHES) | {row["auto@0.5"]["r"], row["thesis+auto"]["r"]})
            for sw, base in SWEEPS.items():
                row[sw] = {r: score(cloud, plane, ruin, pixel, dict(base, k=r, depth=1), cache)["iou"]
                           for r in reaches}
            best_r = max(row["sweep"], key=lambda r: (round(row["sweep"][r], 6), -r))
            row["best_r"], row["best_iou"] = best_r, row["sweep"][best_r]
            tb = max(row["thesis_sweep"], key=lambda r: (round(row["thesis_sweep"][r], 6), -r))
            row["thesis_best_r"], row["thesis_best_iou"] = tb, row["thesis_sweep"][tb]
            rows.append(row)
            sw = " ".join(f"{row['sweep'][r]:.4f}" for r in REACHES)
            print(f"  {name:22s} thesis {row['thesis']['iou']:.4f} fixed {row['fixed']['iou']:.4f} "
                  f"auto {row['auto']['iou']:.4f} (r={row['auto']['r']}, t={row['auto']['t']:.2f}) "
                  f"auto@0.5 r={row['auto@0.5']['r']} | r=1..6: {sw} | best r={best_r} | thesis r=1..6: "
                  + " ".join(f"{row['thesis_sweep'][r]:.4f}" for r in REACHES)
                  + f" best r={tb}, thesis+auto r={row['thesis+auto']['r']} {row['thesis+auto']['iou']:.4f}")
    return rows


def mean(rows, f):
    return float(np.mean([f(r) for r in rows])) if rows else float("nan")


def summary_table(rows, variants):
    head = ["variant", "thesis (published)", "fixed K=1 n=3", "auto", "auto − fixed", "auto − thesis",
            "best fixed reach (mean IoU)", "auto@0.5 reach", "IoU at auto@0.5's reach", "gap to best reach"]
    body = []
    for v, rs in _groups(rows, variants):
        per_r = {r: mean(rs, lambda x, r=r: x["sweep"][r]) for r in REACHES}
        best_r = max(per_r, key=per_r.get)
        th, fx, au = (mean(rs, lambda x, c=c: x[c]["iou"]) for c in ("thesis", "fixed", "auto"))
        at = mean(rs, lambda x: x["sweep"][x["auto@0.5"]["r"]])
        reaches = sorted({x["auto@0.5"]["r"] for x in rs})
        body.append([v, f"{th:.4f}", f"{fx:.4f}", f"{au:.4f}", f"{au - fx:+.4f}", f"{au - th:+.4f}",
                     f"r={best_r} ({per_r[best_r]:.4f})", ",".join(map(str, reaches)), f"{at:.4f}",
                     f"{mean(rs, lambda x: x['best_iou'] - x['sweep'][x['auto@0.5']['r']]):.4f}"])
    return md_table(head, body)


def _groups(rows, variants):
    out = [(v, [r for r in rows if r["variant"] == v]) for v in variants] + [("**all**", rows)]
    return [(v, rs) for v, rs in out if rs]


def thesis_table(rows, variants):
    """The published method: where the reach matters, and what the automatic reach does for it."""
    head = ["variant", "thesis K=1 n=3 (r=3)"] + [f"r={r}" for r in REACHES] + \
        ["thesis + auto reach", "auto reaches", "gap to best reach"]
    body = []
    for v, rs in _groups(rows, variants):
        per_r = [mean(rs, lambda x, r=r: x["thesis_sweep"][r]) for r in REACHES]
        best = int(np.argmax(per_r))
        cells = [f"**{c:.4f}**" if i == best else f"{c:.4f}" for i, c in enumerate(per_r)]
        body.append([v, f"{mean(rs, lambda x: x['thesis']['iou']):.4f}"] + cells +
                    [f"{mean(rs, lambda x: x['thesis+auto']['iou']):.4f}",
                     ",".join(map(str, sorted({x['thesis+auto']['r'] for x in rs}))),
                     f"{mean(rs, lambda x: x['thesis_best_iou'] - x['thesis+auto']['iou']):.4f}"])
    return md_table(head, body)


def case_table(rows, variant):
    head = ["section", "thesis", "fixed", "auto (K×n, t)"] + [f"r={r}" for r in REACHES] + ["best r", "auto@0.5 r"]
    body = []
    for x in rows:
        if x["variant"] != variant:
            continue
        a = x["auto"]
        cells = []
        for r in REACHES:
            s = f"{x['sweep'][r]:.4f}"
            if r == x["best_r"]:
                s = f"**{s}**"
            cells.append(s)
        body.append([x["section"], f"{x['thesis']['iou']:.4f}", f"{x['fixed']['iou']:.4f}",
                     f"{a['iou']:.4f} ({a['k']}×{a['n']}, {a['t']:.2f})"] + cells +
                    [str(x["best_r"]), str(x["auto@0.5"]["r"])])
    return md_table(head, body)


def reach_plot(rows, variants, path):
    import cv2
    panels = []
    for sweep, auto_cfg, title, ylim in (("sweep", "auto@0.5", "this pipeline", (0.90, 1.0)),
                                          ("thesis_sweep", "thesis+auto", "the published method", (0.0, 1.0))):
        ax = charts.Axes(size=(620, 400), xlim=(0.5, 6.5), ylim=ylim,
                       title=f"{title}: mean IoU against reach (t = 0.5 m)",
                       xlabel="closing reach r = n*K (pixels); ring = the automatic reach", ylabel="mean IoU",
                       legend="bottom")
        for i, v in enumerate(variants):
            rs = [r for r in rows if r["variant"] == v]
            if not rs:
                continue
            ys = [mean(rs, lambda x, r=r: x[sweep][r]) for r in REACHES]
            col = charts.PALETTE[i % len(charts.PALETTE)]
            ax.line(REACHES, np.clip(ys, *ylim), col, v, row=i)
            for r in sorted({x[auto_cfg]["r"] for x in rs}):
                if r in REACHES:
                    cv2.circle(ax.img, ax.pt(r, float(np.clip(ys[r - 1], *ylim))), 9, col, 2, cv2.LINE_AA)
        panels.append(ax.img)
    cv2.imwrite(path, np.hstack(panels)[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def doc_block(rows, variants, size, seed, pixel, elapsed):
    out = [f"Generated by `benchmarks/calibration.py` (commit {git_rev()}, {machine()}, {elapsed:.0f} s). "
           f"Ruin seed {seed}, size {size}, pixel {pixel} m, sections from `ruin.suggested_sections()`; "
           "truth = pixel centre inside the exact solid. Mean IoU per variant:", ""]
    out.append(summary_table(rows, variants))
    out.append("")
    out.append("`thesis` = the method as published (K=1, n=3, t=0.5, area rule < 2 m², no leak fill, no outline "
               "completion, no boundary correction); `fixed` = this pipeline at K=1, n=3, t=0.5; `auto` = "
               "`--auto` (reach and thickness chosen); `auto@0.5` = `--auto --thickness 0.5` (reach only). "
               "The sweep runs this pipeline at t = 0.5 with K = r, n = 1 for r = 1..6 (only r = n·K matters). "
               "'Gap to best reach' = mean over sections of (best sweep IoU − sweep IoU at auto@0.5's reach).")
    out.append("")
    out.append("The published method (area rule, no leak fill, no outline completion) over the same reaches, "
               "and with the automatic reach:")
    out.append("")
    out.append(thesis_table(rows, variants))
    out.append("")
    out.append("![IoU against reach](img/calibration_reach.png)")
    for v in variants:
        out += ["", f"#### {v}", "", case_table(rows, v)]
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--size", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pixel", type=float, default=0.02)
    ap.add_argument("--no-doc", action="store_true", help="do not rewrite docs/benchmarks.md")
    ap.add_argument("--replot", action="store_true",
                    help="rebuild the tables and the figure from bench_out/calibration.json without rerunning")
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    store = os.path.join(ROOT, "bench_out", "calibration.json")
    if a.replot:
        with open(store) as fh:
            saved = json.load(fh)
        rows, elapsed = saved["rows"], saved["elapsed"]
        a.size, a.seed, a.pixel, variants = saved["size"], saved["seed"], saved["pixel"], saved["variants"]
        for x in rows:
            for sw in SWEEPS:
                x[sw] = {int(k): v for k, v in x[sw].items()}
    else:
        t0 = time.perf_counter()
        rows = run(variants, a.size, a.seed, a.pixel)
        elapsed = time.perf_counter() - t0
        os.makedirs(os.path.dirname(store), exist_ok=True)
        with open(store, "w") as fh:
            json.dump({"rows": rows, "elapsed": elapsed, "size": a.size, "seed": a.seed, "pixel": a.pixel,
                       "variants": variants}, fh)
    print("\n" + summary_table(rows, variants) + "\n\n" + thesis_table(rows, variants))
    if not a.no_doc:
        img = os.path.join(ROOT, "docs", "img", "calibration_reach.png")
        os.makedirs(os.path.dirname(img), exist_ok=True)
        reach_plot(rows, variants, img)
        replace_block("calibration", doc_block(rows, variants, a.size, a.seed, a.pixel, elapsed))
        print(f"\nwrote docs/benchmarks.md (calibration) and {os.path.relpath(img, ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
