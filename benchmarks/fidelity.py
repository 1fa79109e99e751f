#!/usr/bin/env python3
"""Fidelity benchmark: sections of synthetic ruins scored against the exact solid.

For every scan variant (dense 2 cm, medium 4 cm, sparse 7 cm, patchy) of the
generated ruin, every suggested top/front/side section is cut with three
configurations and compared with ``Ruin.section_truth`` on the same grid:

* ``thesis``  the published method: K=1, n=3, t=0.5, area rule (best
              threshold per section), no leak-tolerant fill, no outline
              completion, no boundary correction
* ``fixed``   this pipeline with the thesis's fixed K=1, n=3, t=0.5
* ``auto``    this pipeline with ``--auto``

It prints the thesis-style tables (intersection, FP, FN, IoU), writes the
colour overlays (green both, red extra, blue missed) into ``--out`` and a
contact sheet into docs/img/, and regenerates the fidelity block of
docs/benchmarks.md.

    .venv/bin/python benchmarks/fidelity.py [--variants dense,sparse] [--no-doc]
"""
import argparse
import os
import sys
import time

import cv2
import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis.evaluate import compare_masks, overlay
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_synth import ruins
from xsection_synth.demo import write_contact_sheet

CONFIGS = {
    "thesis": dict(k=1, depth=3, thickness=0.5, fill_rule="area", leak_gap=0.0, bridge_gap=0.0,
                   subpixel=False),
    "fixed": dict(k=1, depth=3, thickness=0.5),
    "auto": dict(auto=True),
}
#: the thesis's area rule needs a threshold per section; it gets the best of these (m²) per case
THESIS_AREAS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
#: variants the fidelity target applies to; the others are stress tests reported beside them
TARGET = ("dense", "medium", "sparse", "patchy")


def run(variants, size, seed, pixel, out_dir, write_doc):
    os.makedirs(out_dir, exist_ok=True)
    rows = {c: [] for c in CONFIGS}
    sheet = []
    t_all = time.perf_counter()
    for variant in variants:
        t0 = time.perf_counter()
        ruin, cloud = ruins.sample_ruin(variant, seed=seed, size=size)
        print(f"\n== {variant}: {len(cloud):,} points ({time.perf_counter() - t0:.1f} s to generate)")
        for name, plane in ruin.suggested_sections():
            truth = None
            for cfg, kw in CONFIGS.items():
                tries = [dict(kw, max_hole_area=a) for a in THESIS_AREAS] if cfg == "thesis" else [kw]
                best = None
                for kw_try in tries:
                    res_try = run_section(cloud, plane, SectionParams(pixel=pixel, **kw_try))
                    if truth is None or truth.shape != res_try.mask.shape:
                        truth = ruin.section_truth(plane, res_try.frame)
                    m_try = compare_masks(res_try.mask, truth)
                    if best is None or m_try["iou"] > best[1]["iou"]:
                        best = (res_try, m_try)
                res, m = best
                rows[cfg].append(dict(variant=variant, section=name, view=plane.name, **m,
                                      k=res.params["k"], n=res.params["depth"],
                                      t=res.params["thickness"]))
                if cfg == "auto" or len(CONFIGS) == 1:
                    img = overlay(res.mask, truth)
                    cv2.imwrite(os.path.join(out_dir, f"{variant}_{name}.png"), img[..., ::-1])
                    sheet.append((f"{variant} {name}", img))
                    print(f"  {name:22s} IoU {m['iou']:.4f}  FP {m['fp']:7d}  FN {m['fn']:7d}  "
                          f"K={res.params['k']} n={res.params['depth']} t={res.params['thickness']:.2f}")
    elapsed = time.perf_counter() - t_all
    print_summary(rows)
    if write_doc:
        sheet_path = os.path.join(ROOT, "docs", "img", "fidelity_overlays.png")
        write_contact_sheet(sheet, sheet_path, columns=7, cell=360)
        replace_block("fidelity", doc_block(rows, variants, size, seed, pixel, elapsed))
        print(f"\nwrote docs/benchmarks.md (fidelity) and {os.path.relpath(sheet_path, ROOT)}")
    return rows


def summary(rows, cfg, variant=None):
    """(mean, min) IoU of one variant, or of all the target variants (variant=None)."""
    r = [x for x in rows[cfg] if (x["variant"] == variant if variant else x["variant"] in TARGET)]
    ious = np.array([x["iou"] for x in r]) if r else np.array([np.nan])
    return ious.mean(), ious.min()


def print_summary(rows):
    variants = sorted({r["variant"] for r in next(iter(rows.values()))}, key=list(ruins.VARIANTS).index)
    print("\nmean / min IoU")
    for cfg in CONFIGS:
        cells = [f"{v}: {summary(rows, cfg, v)[0]:.4f}/{summary(rows, cfg, v)[1]:.4f}" for v in variants]
        mean, lo = summary(rows, cfg)
        print(f"  {cfg:7s} target: {mean:.4f}/{lo:.4f}   " + "  ".join(cells))


def doc_block(rows, variants, size, seed, pixel, elapsed):
    out = [f"Generated by `benchmarks/fidelity.py` (commit {git_rev()}, {machine()}, "
           f"{elapsed:.0f} s). Ruin seed {seed}, size {size}, pixel {pixel} m; truth = pixel centre "
           "inside the exact solid (earth solid below the terrain). Counts are pixels.", ""]
    head = ["variant"] + [f"{c} mean IoU" for c in CONFIGS] + [f"{c} min IoU" for c in CONFIGS]
    body = []
    for v in variants:
        body.append([v] + [f"{summary(rows, c, v)[0]:.4f}" for c in CONFIGS]
                    + [f"{summary(rows, c, v)[1]:.4f}" for c in CONFIGS])
    body.insert(sum(1 for v in variants if v in TARGET),
                ["**target variants**"] + [f"**{summary(rows, c)[0]:.4f}**" for c in CONFIGS]
                + [f"**{summary(rows, c)[1]:.4f}**" for c in CONFIGS])
    out += [md_table(head, body), ""]
    out.append("`thesis` = the published method: K=1, n=3, t=0.5, the area rule with the best of "
               f"{', '.join(f'{a:g}' for a in THESIS_AREAS)} m² chosen per section (an upper bound: the "
               "thesis tuned it by hand), no leak-tolerant fill, no outline completion, no boundary "
               "correction; `fixed` = this pipeline at the thesis's K=1, n=3, t=0.5; `auto` = `--auto`. "
               f"The target (mean ≥ 0.97, every case ≥ 0.93) applies to {', '.join(TARGET)}; "
               + ", ".join(v for v in variants if v not in TARGET) + " is a stress test beside it "
               "(see docs/ruins.md).")
    out.append("")
    for v in variants:
        out.append(f"#### {v} — `--auto` (thesis Tables 3–6 layout)")
        out.append("")
        body = []
        for r in rows["auto"]:
            if r["variant"] != v:
                continue
            fixed = next(x for x in rows["fixed"] if x["variant"] == v and x["section"] == r["section"])
            thesis = next(x for x in rows["thesis"] if x["variant"] == v and x["section"] == r["section"])
            body.append([r["section"], r["view"], f"{r['intersection']:,}", f"{r['fp']:,}", f"{r['fn']:,}",
                         f"{r['iou']:.4f}", f"{r['k']}×{r['n']}", f"{r['t']:.2f}",
                         f"{fixed['iou']:.4f}", f"{thesis['iou']:.4f}"])
        out.append(md_table(["section", "view", "intersection", "FP", "FN (thesis 'TN')", "IoU",
                             "K×n", "t (m)", "fixed IoU", "thesis IoU"], body))
        out.append("")
    out.append("![overlays](img/fidelity_overlays.png)")
    out.append("")
    out.append("Overlays (`--auto`): green = both, red = extra (FP), blue = missed (FN).")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default=",".join(ruins.VARIANTS))
    ap.add_argument("--size", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pixel", type=float, default=0.02)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out", "fidelity"))
    ap.add_argument("--no-doc", action="store_true", help="do not rewrite docs/benchmarks.md")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="subset of: " + ", ".join(CONFIGS))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a SectionParams field in every config (experiments)")
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    keep = [c.strip() for c in a.configs.split(",")]
    for name in list(CONFIGS):
        if name not in keep:
            del CONFIGS[name]
    for item in a.set:
        key, val = item.split("=", 1)
        for kw in CONFIGS.values():
            kw[key] = type(getattr(SectionParams(), key) if getattr(SectionParams(), key) is not None else 0.0)(val)
    if (a.set or len(CONFIGS) < 3) and not a.no_doc:
        print("experiment run: docs/benchmarks.md is left alone")
        a.no_doc = True
    run(variants, a.size, a.seed, a.pixel, a.out, not a.no_doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
