#!/usr/bin/env python3
"""Fidelity benchmark: sections of synthetic ruins and hostile synthetic sites scored
against the exact solid.

**Ruins** (``xsection_synth.ruins``). For every scan variant (dense 2 cm, medium 4 cm,
sparse 7 cm, patchy, and the occluded stress test) of the generated ruin, every
suggested top/front/side section is cut with three configurations and compared with
``Ruin.section_truth`` on the same grid:

* ``thesis``  the published method: K=1, n=3, t=0.5, area rule (best
              threshold per section), no leak-tolerant fill, no outline
              completion, no boundary correction
* ``fixed``   this pipeline with the thesis's fixed K=1, n=3, t=0.5
* ``auto``    this pipeline with ``--auto``

It prints the thesis-style tables (intersection, FP, FN, IoU), writes the colour
overlays (green both, red extra, blue missed) into ``--out`` and a contact sheet into
docs/img/, and regenerates the fidelity block of docs/benchmarks.md.

**Sites** (``xsection_synth.sites``, docs/synthetic.md). For every site variant (open
cavities, junctions, one-sided walls, thick and curved walls, bushes, furniture, people
and cars, ...) and seed, every section the site suggests is cut with ``fixed`` and
``auto`` (``--auto`` is the main one) and scored against the site's exact truth
(fabric ∪ earth below the terrain, pixel-centre rule) on the section's own frame:
IoU, IoU above ground, IoU seen (truth more than 1 m from every pixel holding fabric or
ground slab points is "don't care"), FP / FN in m², fabric coverage, evidence kept (the
share of pixels holding fabric or ground slab points that are in the mask within one
pixel), and where the clutter truth (furniture, stairs, cars, people, vegetation)
went: into the mask (drawn as poché) or into the section's clutter layer (drawn grey).
It prints per-variant tables (means, worst section), writes overlays into
``--out``/sites and regenerates the fidelity-sites block of docs/benchmarks.md.

    .venv/bin/python benchmarks/fidelity.py [--variants dense,junctions,site:sparse] [--no-doc]
    .venv/bin/python benchmarks/fidelity.py --sites-only --site-seeds 0,1 --no-doc

``--variants`` takes ruin and site variant names; ``sparse`` is both, and bare it means
the ruin's (write ``site:sparse`` for the site's, ``ruin:NAME`` / ``site:NAME`` always
work).
"""
import argparse
import math
import os
import sys
import time

import cv2
import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis.evaluate import compare_masks, overlay
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_synth import ruins, sites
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
#: the hostile site variants, in the order of their table (sanity_box is the generator's own truth check)
SITE_VARIANTS = ("open_cavities", "junctions", "one_sided", "interior_only", "thick_walls", "curved",
                 "bushes", "furniture", "people_cars", "sparse", "combined", "oblique")
#: the configurations the sites are cut with: the command line's defaults (K=1, n=3, t=0.5) and --auto
SITE_CONFIGS = ("fixed", "auto")
#: a truth pixel is "seen" when it lies within this distance (m) of a pixel holding fabric / ground slab points
SEEN_RADIUS = 1.0
#: the per-variant site metrics: (key, column title, format)
SITE_METRICS = (("iou", "IoU", ".3f"), ("iou_ag", "IoU above ground", ".3f"), ("iou_seen", "IoU seen", ".3f"),
                ("fp_m2", "FP m²", ".2f"), ("fn_m2", "FN m²", ".2f"), ("clutter_in_mask", "clutter→mask", ".3f"),
                ("clutter_grey", "clutter→grey", ".3f"), ("fabric_cov", "fabric cov", ".3f"),
                ("evidence_kept", "evidence kept", ".3f"))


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
               "(see docs/synthetic.md).")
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


# -- hostile sites -----------------------------------------------------------------------------
def site_cloud(site) -> PointCloud:
    """The site's scan as ``Site.write_ply`` writes it: xyz, rgb, intensity, and the exact
    normals where the site has them (even seeds)."""
    attributes = {"rgb": site.colors, "intensity": site.intensity}
    if site.with_normals:
        attributes["normal"] = site.normals
    return PointCloud.from_file_coordinates(site.points, attributes=attributes)


def site_plane(spec) -> Plane:
    """xsection's plane for a site's section, as ``section`` makes it from ``spec.cli_args()``."""
    if spec.axis in ("x", "y", "z"):
        return Plane.axis(spec.axis, spec.value)
    return Plane.from_normal(spec.origin, spec.normal, spec.up)


def score_site(site, res, evidence_xyz):
    """The metrics of one section of a site (see the module docstring) and its RGB overlay:
    green = mask ∩ truth, red = mask outside the truth, dark red = clutter truth drawn as
    poché, blue = truth missed (dark blue where the slab has points), light grey = clutter
    truth not drawn as poché, dark grey = raw slab pixels outside everything."""
    frame = sites.SectionFrame.from_result(res)
    mask = res.mask > 0
    layers = site.truth_layers(frame)
    fabric, ground = layers["fabric"], layers["ground"]
    truth = fabric | ground
    clutter = (layers["clutter"] | layers["vegetation"]) & ~truth
    grey = (res.clutter > 0) & ~mask if res.clutter is not None else np.zeros_like(mask)
    a = frame.pixel ** 2
    inter = int((mask & truth).sum())
    m_ag, f_ag = mask & ~ground, fabric & ~ground
    # evidence: the pixels holding slab points of fabric or ground
    t = float(res.params["thickness"])
    col, row, d = frame.to_pixel(evidence_xyz)
    ins = (np.abs(d) <= t / 2) & (col >= 0) & (col < frame.width) & (row >= 0) & (row < frame.height)
    ev = np.zeros(mask.shape, bool)
    ev[row[ins], col[ins]] = True
    near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    if ev.any():
        dist = cv2.distanceTransform((~ev).astype(np.uint8), cv2.DIST_L2, 5) * frame.pixel
        seen = truth & (dist <= SEEN_RADIUS)
    else:
        seen = np.zeros_like(truth)
    dont_care = truth & ~seen
    n_clutter = int(clutter.sum())
    m = {
        "iou": inter / max(int((mask | truth).sum()), 1),
        "iou_ag": int((m_ag & f_ag).sum()) / max(int((m_ag | f_ag).sum()), 1),
        "iou_seen": int((mask & seen).sum()) / max(int(((mask & ~dont_care) | seen).sum()), 1),
        "fp_m2": float((mask & ~truth).sum() * a),
        "fn_m2": float((truth & ~mask).sum() * a),
        "clutter_in_mask": (mask & clutter).sum() / n_clutter if n_clutter else math.nan,
        "clutter_grey": (grey & clutter).sum() / n_clutter if n_clutter else math.nan,
        "fabric_cov": inter / max(int(truth.sum()), 1),
        "evidence_kept": (ev & near).sum() / ev.sum() if ev.any() else math.nan,
    }
    raw = res.stages["raw"] > 0
    img = np.full(mask.shape + (3,), 255, np.uint8)
    img[clutter & ~mask] = (185, 185, 185)
    img[truth & ~mask] = (20, 120, 235)
    img[mask & truth] = (40, 170, 40)
    img[mask & ~truth] = (230, 40, 40)
    img[mask & clutter] = (140, 20, 20)
    img[raw & ~mask & ~truth & ~clutter] = (60, 60, 60)
    img[raw & truth & ~mask] = (0, 60, 150)
    return m, img


def run_sites(variants, seeds, pixel, out_dir, write_doc):
    """Cut and score every section of every site variant and seed with SITE_CONFIGS."""
    configs = [c for c in SITE_CONFIGS if c in CONFIGS]
    out_dir = os.path.join(out_dir, "sites")
    os.makedirs(out_dir, exist_ok=True)
    rows = {c: [] for c in configs}
    sheet = []
    t_all = time.perf_counter()
    for variant in variants:
        for seed in seeds:
            t0 = time.perf_counter()
            site = sites.make_site(variant, seed)
            cloud = site_cloud(site)
            keep = (site.labels == sites.FABRIC) | (site.labels == sites.GROUND)
            evidence_xyz = site.points[keep]
            print(f"\n== site {variant} s{seed}: {len(cloud):,} points "
                  f"({time.perf_counter() - t0:.1f} s to generate)")
            for name, spec in site.sections.items():
                plane = site_plane(spec)
                for cfg in configs:
                    res = run_section(cloud, plane, SectionParams(pixel=pixel, **CONFIGS[cfg]))
                    m, img = score_site(site, res, evidence_xyz)
                    rows[cfg].append(dict(variant=variant, seed=seed, section=name, view=plane.name, **m,
                                          k=res.params["k"], n=res.params["depth"],
                                          t=res.params["thickness"]))
                    if cfg == configs[-1]:
                        cv2.imwrite(os.path.join(out_dir, f"{variant}_s{seed}_{name}.png"), img[..., ::-1])
                        if seed == seeds[0] and name == "plan_1.0":
                            sheet.append((f"{variant} s{seed} {name}", img))
                    print(f"  {cfg:5s} {name:16s} IoU {m['iou']:.3f}  above ground {m['iou_ag']:.3f}  "
                          f"seen {m['iou_seen']:.3f}  FP {m['fp_m2']:6.2f} m²  FN {m['fn_m2']:6.2f} m²  "
                          f"clutter→mask {_fmt(m['clutter_in_mask'], '.3f')}  "
                          f"evidence {_fmt(m['evidence_kept'], '.3f')}  "
                          f"K={res.params['k']} n={res.params['depth']} t={res.params['thickness']:.2f}",
                          flush=True)
    elapsed = time.perf_counter() - t_all
    for cfg in configs:
        print(f"\nsites, {cfg}: per variant (means; worst IoU and its section)\n")
        print(site_table(rows[cfg], variants))
    if write_doc:
        sheet_path = os.path.join(ROOT, "docs", "img", "fidelity_sites_overlays.png")
        write_contact_sheet(sheet, sheet_path, columns=4, cell=420)
        replace_block("fidelity-sites", site_doc_block(rows, variants, seeds, pixel, elapsed))
        print(f"\nwrote docs/benchmarks.md (fidelity-sites) and {os.path.relpath(sheet_path, ROOT)}")
    return rows


def _fmt(x, spec):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def site_summary(rows, variant=None):
    """Per-variant means of SITE_METRICS (NaN-aware), n, and the worst IoU and where (variant=None: all)."""
    rr = [r for r in rows if variant is None or r["variant"] == variant]
    if not rr:
        return None
    s = {}
    for key, _, _ in SITE_METRICS:
        x = np.array([r[key] for r in rr], float)
        s[key] = float(np.nanmean(x)) if np.any(~np.isnan(x)) else math.nan
    w = min(rr, key=lambda r: r["iou"])
    s.update(n=len(rr), worst=w["iou"], where=f"{w['variant']} s{w['seed']} {w['section']}")
    return s


def site_table(rows, variants):
    """The per-variant table of one configuration: means, and the worst IoU and its section."""
    head = ["variant", "n"] + [title for _, title, _ in SITE_METRICS] + ["worst IoU"]
    body = []
    for v in list(variants) + [None]:
        s = site_summary(rows, v)
        if s is None:
            continue
        body.append([v or "**all**", s["n"]] + [_fmt(s[k], f) for k, _, f in SITE_METRICS]
                    + [f"{s['worst']:.3f} ({s['where']})"])
    return md_table(head, body)


def site_doc_block(rows, variants, seeds, pixel, elapsed):
    configs = list(rows)
    n = len(next(iter(rows.values())))
    out = [f"Generated by `benchmarks/fidelity.py` (commit {git_rev()}, {machine()}, {elapsed:.0f} s). "
           f"Site variants of `xsection_synth.sites` (docs/synthetic.md), seeds {', '.join(map(str, seeds))}, "
           f"{n} sections per configuration, pixel {pixel} m; truth = pixel centre inside the exact solid "
           "(fabric ∪ earth below the terrain) on each section's own frame.", ""]
    titles = {"auto": "`--auto`", "fixed": "`fixed` (K=1, n=3, t=0.5: the command line's defaults)"}
    for cfg in sorted(configs, key=lambda c: c != "auto"):
        out += [f"#### {titles[cfg]}: per variant (means; worst IoU and its section)", "",
                site_table(rows[cfg], variants), ""]
    out.append("IoU above ground: the earth left out of both (vertical sections). IoU seen: truth farther than "
               f"{SEEN_RADIUS:g} m from every pixel holding fabric or ground slab points is \"don't care\". "
               "clutter→mask: share of the clutter truth (furniture, stairs, cars, people, vegetation) drawn "
               "as poché; clutter→grey: share in the section's clutter layer. fabric cov: share of the truth "
               "in the mask. evidence kept: share of the pixels holding fabric or ground slab points that are "
               "in the mask within one pixel.")
    out.append("")
    if "auto" in rows:
        fixed = {(r["variant"], r["seed"], r["section"]): r for r in rows.get("fixed", [])}
        body = []
        for r in rows["auto"]:
            f = fixed.get((r["variant"], r["seed"], r["section"]))
            body.append([r["variant"], r["seed"], r["section"], f"{r['iou']:.3f}", f"{r['iou_ag']:.3f}",
                         f"{r['fp_m2']:.2f}", f"{r['fn_m2']:.2f}", _fmt(r["clutter_in_mask"], ".3f"),
                         _fmt(r["clutter_grey"], ".3f"), f"{r['k']}×{r['n']}", f"{r['t']:.2f}",
                         f"{f['iou']:.3f}" if f else "–"])
        out += ["#### `--auto`, per section", "",
                md_table(["variant", "seed", "section", "IoU", "IoU above ground", "FP m²", "FN m²",
                          "clutter→mask", "clutter→grey", "K×n", "t (m)", "fixed IoU"], body), ""]
    out.append("![site overlays](img/fidelity_sites_overlays.png)")
    out.append("")
    out.append(f"Overlays (`plan_1.0` of each variant, seed {seeds[0]}, `{configs[-1]}`): green = both, red = "
               "extra, dark red = clutter drawn as poché, blue = missed (dark blue where the slab has points), "
               "light grey = clutter not drawn as poché, dark grey = slab pixels outside everything.")
    return "\n".join(out)


def select_variants(names, ruins_only=False, sites_only=False):
    """(ruin variants, site variants) named by --variants (None: all of them)."""
    if names is None:
        names = [] if sites_only else list(ruins.VARIANTS)
        names += [] if ruins_only else [f"site:{v}" for v in SITE_VARIANTS]
    ruin, site = [], []
    for item in names:
        kind, _, name = item.rpartition(":")
        if kind in ("", "ruin") and name in ruins.VARIANTS:
            ruin.append(name)
        elif kind in ("", "site") and name in SITE_VARIANTS:
            site.append(name)
        else:
            raise SystemExit(f"unknown variant {item!r}: ruins {', '.join(ruins.VARIANTS)}; "
                             f"sites {', '.join(SITE_VARIANTS)}")
    return ([] if sites_only else ruin), ([] if ruins_only else site)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default=None,
                    help="comma-separated ruin and site variants (default: all; site:NAME / ruin:NAME "
                         "where a name is both)")
    sel = ap.add_mutually_exclusive_group()
    sel.add_argument("--ruins-only", action="store_true", help="only the ruin variants")
    sel.add_argument("--sites-only", action="store_true", help="only the site variants")
    ap.add_argument("--size", type=float, default=1.0, help="ruin size")
    ap.add_argument("--seed", type=int, default=0, help="ruin seed")
    ap.add_argument("--site-seeds", default="0", help="comma-separated seeds of the site variants")
    ap.add_argument("--pixel", type=float, default=0.02)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench_out", "fidelity"))
    ap.add_argument("--no-doc", action="store_true", help="do not rewrite docs/benchmarks.md")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="subset of: " + ", ".join(CONFIGS))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a SectionParams field in every config (experiments)")
    a = ap.parse_args(argv)
    names = [v.strip() for v in a.variants.split(",") if v.strip()] if a.variants else None
    ruin_variants, site_variants = select_variants(names, a.ruins_only, a.sites_only)
    seeds = [int(s) for s in a.site_seeds.split(",") if s.strip()]
    keep = [c.strip() for c in a.configs.split(",")]
    for name in list(CONFIGS):
        if name not in keep:
            del CONFIGS[name]
    for item in a.set:
        key, val = item.split("=", 1)
        default = getattr(SectionParams(), key)
        if isinstance(default, bool):
            if val.strip().lower() not in ("1", "0", "true", "false", "on", "off", "yes", "no"):
                ap.error(f"--set {key}: a switch takes true or false, not {val!r}")
            value = val.strip().lower() in ("1", "true", "on", "yes")
        else:
            value = type(default if default is not None else 0.0)(val)
        for kw in CONFIGS.values():
            kw[key] = value
    if (a.set or len(CONFIGS) < 3) and not a.no_doc:
        print("experiment run: docs/benchmarks.md is left alone")
        a.no_doc = True
    if ruin_variants:
        run(ruin_variants, a.size, a.seed, a.pixel, a.out, not a.no_doc)
    if site_variants and any(c in CONFIGS for c in SITE_CONFIGS):
        run_sites(site_variants, seeds, a.pixel, a.out, not a.no_doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
