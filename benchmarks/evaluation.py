#!/usr/bin/env python3
"""In-system evaluation (thesis RQ1) and the densification experiment (Table 7, Figure 17).

1. **Reference check.**  The synthetic ruin's box primitives and columns
   (walls, partitions, buttresses, piers minus doors and windows;
   :func:`xsection_synth.meshes.ruin_mesh`) are meshed watertight; the
   exact mesh section of every suggested plane is compared with the analytic
   membership of the same primitives at the pixel centres.  Any pixel that
   differs is a bug of the mesh cut or its fill.
2. **Point section vs mesh section.**  The mesh is refined until no edge is
   longer than s (a scan-like vertex spacing); its vertices are sectioned by
   the point method (K=1 n=3 t=0.5, and ``--auto``) and scored against the
   exact section of its faces on the same grid — no registration.  The mesh
   has no terrain, so the ground stage is off.
3. **Densification.**  Midpoint subdivision of the coarse mesh, levels 0..N;
   IoU against peak density (``densify_experiment``), fixed and auto.

Writes the ``evaluation`` and ``densify`` blocks of docs/benchmarks.md and
docs/img/densify_iou.png, docs/img/evaluation_overlays.png.

    .venv/bin/python benchmarks/evaluation.py [--size 1] [--spacings 0.04,0.07] [--levels 4] [--no-doc]
"""
import argparse
import os
import sys
import time

import cv2
import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis import meshsection as ms
from xsection_addon.core.analysis import charts
from xsection_addon.core.analysis.subdivision import densify_experiment, refine
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.plane import Plane
from xsection_synth.demo import write_contact_sheet
from xsection_synth import meshes as mg
from xsection_synth import ruins

FIXED = dict(k=1, depth=3, thickness=0.5, ground=False)
AUTO = dict(auto=True, ground=False)


def reference_check(ruin, mesh, pixel):
    solids, openings, columns = mg.ruin_boxes(ruin)
    rows = []
    for name, plane in ruin.suggested_sections():
        t0 = time.perf_counter()
        sl = ms.slice_mesh(*mesh, plane)
        frame = ruin.frame_for(plane, pixel=pixel)
        ref = ms.fill_polygons(sl.polygons(), frame)
        U, V = frame.centres()
        truth = mg.boxes_truth(plane.world(U.ravel(), V.ravel()), solids, openings,
                               [c + (48,) for c in columns]).reshape(U.shape)
        rows.append([name, f"{sl.stats['faces_cut']:,}", sl.stats["loops"], sl.stats["open_chains"],
                     f"{np.count_nonzero(ref):,}", f"{sl.area:.3f}", f"{np.count_nonzero(ref) * pixel * pixel:.3f}",
                     int(np.count_nonzero((ref > 0) != truth)), f"{time.perf_counter() - t0:.2f}"])
        print(f"  reference {name}: {rows[-1][7]} pixels differ from the analytic truth")
    return rows


def point_vs_mesh(ruin, coarse, spacings, pixel):
    rows, sheet = [], []
    for s in spacings:
        t0 = time.perf_counter()
        v, f, rounds = refine(*coarse, s)
        cloud = mg.to_cloud((v, f), source=f"ruin mesh refined to {s} m")
        print(f"  mesh refined to {s} m: {len(v):,} vertices, {len(f):,} faces ({time.perf_counter() - t0:.1f} s)")
        for name, plane in ruin.suggested_sections():
            if not ms.slice_mesh(v, f, plane).stats["faces_cut"]:
                print(f"    {name:22s} skipped: the plane misses the mesh (it cuts only the apse, not meshed)")
                continue
            out = {"spacing": s, "vertices": len(v), "section": name}
            for cfg, kw in (("fixed", FIXED), ("auto", AUTO)):
                ev = ms.evaluate_mesh(cloud, plane, SectionParams(pixel=pixel, **kw))
                p = ev.section.params
                out[cfg] = dict(ev.metrics, k=p["k"], n=p["depth"], t=p["thickness"])
                if cfg == "auto" and s == spacings[0]:
                    sheet.append((f"{name} (s={s})", ev.overlay()))
            rows.append(out)
            print(f"    {name:22s} fixed IoU {out['fixed']['iou']:.4f}  auto IoU {out['auto']['iou']:.4f} "
                  f"(K={out['auto']['k']} n={out['auto']['n']} t={out['auto']['t']:.2f})")
    return rows, sheet


def densify_rows(name, mesh, plane, levels, pixel):
    out = {}
    for cfg, kw in (("fixed", FIXED), ("auto", AUTO)):
        t0 = time.perf_counter()
        res = densify_experiment(mg.to_cloud(mesh), plane, SectionParams(pixel=pixel, **kw), levels=levels)
        out[cfg] = res
        print(f"  densify {name} {cfg} ({time.perf_counter() - t0:.1f} s)\n" + res.table())
    return out


def densify_plot(cases, path):
    panels = []
    for title, results in cases:
        x_all = [r["peak_per_m3"] for res in results.values() for r in res.rows]
        lo, hi = min(x_all), max(x_all)
        ax = charts.Axes(size=(620, 400), xlim=(10 ** np.floor(np.log10(lo)), 10 ** np.ceil(np.log10(hi))),
                       ylim=(0, 1.0), title=f"Densification: {title}",
                       xlabel="peak density (points / m^3), log scale", ylabel="IoU", logx=True, legend="bottom")
        for i, (cfg, res) in enumerate(results.items()):
            xs = [r["peak_per_m3"] for r in res.rows]
            ys = [r["iou"] for r in res.rows]
            ax.line(xs, ys, charts.PALETTE[i], "K=1 n=3 t=0.5" if cfg == "fixed" else "--auto", row=i)
            for r in res.rows:
                ax.annotate(r["peak_per_m3"], r["iou"], f"L{r['level']}", charts.PALETTE[i], dy=-8 if i else 14)
        panels.append(ax.img)
    cv2.imwrite(path, np.hstack(panels)[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=float, default=1.0, help="ruin size for the reference check and IoU table")
    ap.add_argument("--densify-size", type=float, default=0.5, help="ruin size for the densification")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--spacings", default="0.04,0.07", help="refined mesh edge lengths (m)")
    ap.add_argument("--levels", type=int, default=4)
    ap.add_argument("--pixel", type=float, default=0.02)
    ap.add_argument("--room-levels", type=int, default=5)
    ap.add_argument("--only-densify", action="store_true", help="rerun the densification only")
    ap.add_argument("--no-doc", action="store_true")
    a = ap.parse_args(argv)
    spacings = [float(s) for s in a.spacings.split(",")]
    t_all = time.perf_counter()
    img_dir = os.path.join(ROOT, "docs", "img")
    os.makedirs(img_dir, exist_ok=True)
    if not a.only_densify:
        ruin = ruins.build_ruin(seed=a.seed, size=a.size)
        coarse = mg.ruin_mesh(ruin)
        print(f"ruin mesh (size {a.size}): {len(coarse[0]):,} vertices, {len(coarse[1]):,} faces")
        ref_rows = reference_check(ruin, coarse, a.pixel)
        iou_rows, sheet = point_vs_mesh(ruin, coarse, spacings, a.pixel)
    t_eval = time.perf_counter() - t_all
    t0 = time.perf_counter()
    room = mg.room_mesh()
    room_plane = Plane.axis("z", 0.8)
    small = ruins.build_ruin(seed=a.seed, size=a.densify_size)
    dname, dplane = small.suggested_sections()[0]
    cases = [("room", room, room_plane, a.room_levels), (f"ruin {dname}", mg.ruin_mesh(small), dplane, a.levels)]
    dres = [(name, mesh, densify_rows(name, mesh, plane, lv, a.pixel)) for name, mesh, plane, lv in cases]
    t_dens = time.perf_counter() - t0
    if a.no_doc:
        return 0
    densify_plot([(f"{name} ({len(mesh[0]):,} vertices at level 0)", r) for name, mesh, r in dres],
                 os.path.join(img_dir, "densify_iou.png"))
    head = f"Generated by `benchmarks/evaluation.py` (commit {git_rev()}, {machine()}"
    if not a.only_densify:
        write_contact_sheet(sheet, os.path.join(img_dir, "evaluation_overlays.png"))
        out = [f"{head}, {t_eval:.0f} s). Ruin seed {a.seed}, size {a.size}, pixel {a.pixel} m. The mesh is the ruin's "
               f"box primitives and columns (no terrain, no apse): {len(coarse[0]):,} vertices, {len(coarse[1]):,} "
               "faces, watertight.", "",
               "**Reference check** — exact mesh section vs the analytic membership of the same primitives at "
               "the pixel centres (any differing pixel would be a bug):", "",
               md_table(["section", "faces cut", "loops", "open chains", "pixels", "polygon area (m²)",
                         "pixel area (m²)", "pixels differing", "seconds"], ref_rows), "",
               "**Point section of the mesh's vertices vs the exact section of its faces** (same frame, no "
               "registration; ground stage off, the mesh has no terrain). The mesh is refined until no edge is "
               "longer than s:", ""]
        body = []
        for r in iou_rows:
            f_, a_ = r["fixed"], r["auto"]
            body.append([f"{r['spacing']:.2f}", f"{r['vertices']:,}", r["section"], f"{f_['intersection']:,}",
                         f"{f_['fp']:,}", f"{f_['fn']:,}", f"{f_['iou']:.4f}", f"{a_['iou']:.4f}",
                         f"{a_['k']}×{a_['n']}, {a_['t']:.2f}"])
        out.append(md_table(["s (m)", "vertices", "section", "intersection", "FP", "FN (thesis 'TN')",
                             "IoU K=1 n=3 t=0.5", "IoU --auto", "auto K×n, t"], body))
        out.append("\n`side_apse` cuts only the apse, which the mesh leaves out (its sectors are not meshed): skipped.")
        for s in spacings:
            rs = [r for r in iou_rows if r["spacing"] == s]
            out.append(f"\ns = {s} m: mean IoU fixed {np.mean([r['fixed']['iou'] for r in rs]):.4f}, "
                       f"auto {np.mean([r['auto']['iou'] for r in rs]):.4f}.")
        out += ["", "![overlays](img/evaluation_overlays.png)", "",
                f"Overlays (`--auto`, s = {spacings[0]} m): green both, red point section only, blue mesh only."]
        replace_block("evaluation", "\n".join(out))
    out = [f"{head}, {t_dens:.0f} s). Midpoint subdivision: every edge longer than the 1 % shortest split "
           "once, a face with three split edges becomes four; peak density = largest count in a 100³ grid over "
           "the vertices' bounding box (also per m³ with the bin size); median vertex spacing from up to 200k "
           f"vertices; pixel {a.pixel} m. Cases: the hollow room of `meshgen.room_mesh` (4 × 3 m inside, 0.4 m "
           f"walls, a door and a window; {len(room[0])} vertices, only its corners) cut at z = 0.8, and the box primitives "
           f"and columns of the seed-{a.seed} ruin at size {a.densify_size} cut at `{dname}`. A level whose slab "
           "holds no vertex has no point section (IoU 0, 'empty slab').", ""]
    for name, mesh, results in dres:
        for cfg, res in results.items():
            out += [f"**{name}, {'K=1 n=3 t=0.5' if cfg == 'fixed' else '--auto'}**", "", res.table(), ""]
    out += ["![IoU against peak density](img/densify_iou.png)"]
    replace_block("densify", "\n".join(out))
    print("wrote docs/benchmarks.md (evaluation, densify), docs/img/evaluation_overlays.png, docs/img/densify_iou.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
