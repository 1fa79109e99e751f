"""``make demo``: a generated sample ruin → section images → a presentation render.

Everything lands in one folder (default ``out/``):

* ``sample_ruin.ply`` — the synthetic ruin (medium scan, 4 cm, ~0.9 M points);
* ``sections/<name>/`` — one folder per suggested section, in the public
  contract (mask.png, section.png, section.json, stage_*.png), cut with
  ``--auto``, plus ``truth_overlay.png`` against the ruin's exact solid;
* ``sections.png`` — a contact sheet of the sections with their IoU;
* ``render_*.png`` — Blender presentation renders (Workbench) of the cut model.
"""
from __future__ import annotations

import os
import sys
import time

import cv2
import numpy as np

from xsection_addon.core.analysis.evaluate import compare_masks, overlay
from xsection_addon.core.drawings.contact import GAP, contact_sheet
from xsection_addon.core.io.export import write_section
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_synth import ruins


def _say(quiet, *msg):
    if not quiet:
        print(*msg, flush=True)


def write_contact_sheet(items, path, columns=4, cell=420):
    """items: (label, RGB image); the core's contact sheet, ``columns`` cells of ``cell``
    pixels wide, as a PNG at ``path``."""
    columns = max(1, min(columns, len(items)))
    img = contact_sheet(items, width=GAP + columns * (cell + GAP), columns=columns)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cv2.imwrite(path, img[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def run_demo(out_dir: str = "out", render: bool = True, quiet: bool = False,
             variant: str = "medium", seed: int = 0) -> int:
    t0 = time.perf_counter()
    out_dir = os.path.abspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    ruin, cloud = ruins.sample_ruin(variant, seed=seed, size=1.0)
    ply = os.path.join(out_dir, "sample_ruin.ply")
    ruins.write_cloud(ply, cloud, comments=[f"xsection demo ruin variant={variant} seed={seed}"])
    _say(quiet, f"sample ruin: {len(cloud):,} points ({variant} scan) -> {ply}")

    sheet = []
    ious = []
    planes = ruin.suggested_sections()
    for name, plane in planes:
        res = run_section(ply, plane, SectionParams(pixel=0.02, auto=True))
        sec_dir = os.path.join(out_dir, "sections", name)
        truth = ruin.section_truth(plane, res.frame)
        m = compare_masks(res.mask, truth)
        ov = overlay(res.mask, truth)
        _, png = cv2.imencode(".png", ov[..., ::-1])
        write_section(res, sec_dir, extra_files={"truth_overlay.png": png.tobytes()})
        ious.append(m["iou"])
        sheet.append((f"{name}  IoU {m['iou']:.3f}", 255 - np.repeat(res.mask[..., None], 3, axis=2)))
        _say(quiet, f"  {name:22s} {res.frame.width}x{res.frame.height} px  IoU vs exact solid "
                    f"{m['iou']:.4f}  (K={res.params['k']} n={res.params['depth']} "
                    f"t={res.params['thickness']:.2f})  -> {sec_dir}")
    write_contact_sheet(sheet, os.path.join(out_dir, "sections.png"))
    _say(quiet, f"sections: mean IoU {np.mean(ious):.4f} over {len(ious)} -> "
                f"{os.path.join(out_dir, 'sections.png')}")

    if render:
        try:
            from xsection_addon.blender.scene import render_demo
        except ImportError as exc:
            print(f"error: the presentation render needs Blender as a Python module "
                  f"(pip install bpy==5.0.1): {exc}", file=sys.stderr)
            return 2
        chosen = [p for n, p in planes if n in ("plan_z1.0", "front_rooms_apse")] or [planes[0][1]]
        written = render_demo(ply, chosen, os.path.join(out_dir, "render.png"),
                              views=["ORTHO", "PERSPECTIVE"], params=SectionParams(pixel=0.02, auto=True),
                              section_dir=os.path.join(out_dir, "render_sections"),
                              blend_path=os.path.join(out_dir, "demo.blend"), quiet=True)
        for w in written:
            _say(quiet, f"render: {w}")
    _say(quiet, f"demo done in {time.perf_counter() - t0:.1f} s -> {out_dir}")
    return 0
