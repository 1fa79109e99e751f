"""Writing a section to disk: the public output contract.

``DIR/mask.png``        8-bit, one channel, 255 = section, 0 = not
``DIR/section.png``     RGBA: the fill colour where the section is, the clutter colour where
                        clutter or what lies beyond the cut is, transparent elsewhere
``DIR/section.json``    plane, geotransform, size, parameters, counts, timings
``DIR/stage_<i>_<name>.png``  every pipeline stage (see ``pipeline.STAGES``), 1-bit PNG
``DIR/mask.pgw``, ``DIR/section.pgw``  world files (plan views only)

Everything is written into a temporary directory beside ``DIR`` and then
renamed into place (:mod:`outdir`), so a failure leaves no partial output.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Dict, Optional

import cv2
import numpy as np

from ... import __version__
from ..errors import XSectionError
from ..section.params import parse_color
from ..section.pipeline import STAGES, SectionResult
from . import png
from .georef import frame_world_file, world_file_text
from .outdir import write_files

FORMAT = "xsection-section"
FORMAT_VERSION = 2
#: zlib level for PNGs (see png.py): level 1, filter none
PNG_LEVEL = 1


def stage_filename(name: str) -> str:
    return f"stage_{STAGES.index(name) + 1}_{name}.png"


def section_rgba(mask: np.ndarray, color: str, clutter: Optional[np.ndarray] = None,
                 clutter_color: str = "#b4b4b4") -> np.ndarray:
    """RGBA image of the mask in ``color``, of ``clutter`` (clutter and what lies beyond the
    cut) in ``clutter_color``, transparent elsewhere."""
    out = np.zeros(mask.shape + (4,), dtype=np.uint8)
    if clutter is not None:
        out[clutter > 0] = parse_color(clutter_color) + (255,)
    out[mask > 0] = parse_color(color) + (255,)
    return out


def section_metadata(result: SectionResult, files: Dict[str, str]) -> dict:
    f = result.frame
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "xsection_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "source": result.source,
        "plane": result.plane.to_dict(),
        "geotransform": f.geotransform,
        "width": int(f.width),
        "height": int(f.height),
        "frame": f.to_dict(),
        "thickness": float(result.params["thickness"]),
        "pixel": float(f.pixel),
        "parameters": result.params,
        "auto": result.auto,
        "points_in_slab": int(result.slab_points),
        "stats": result.stats,
        "warnings": list(result.warnings),
        "timings_s": dict(result.timings),
        "files": files,
    }


def _encode(item) -> bytes:
    kind, img = item
    if kind == "rgba":
        return png.encode_rgba(img, PNG_LEVEL)
    if kind == "bilevel":
        return png.encode_bilevel(img, PNG_LEVEL)
    return png.encode_gray(img, PNG_LEVEL)


def write_section(result: SectionResult, out_dir: str, stages: bool = True,
                  extra_files: Optional[Dict[str, bytes]] = None) -> Dict[str, str]:
    """Write the contract files into ``out_dir`` atomically; returns name → path.

    Everything goes into a temporary folder beside ``out_dir`` first and is
    renamed into place (:func:`outdir.write_files`); a rewrite removes the
    stage images of an earlier run that this one did not write.
    """
    t0 = time.perf_counter()
    images = {"mask.png": ("gray", result.mask),
              "section.png": ("rgba", section_rgba(result.mask, result.params.get("color", "#1e1e1e"),
                                                   result.clutter, result.params.get("clutter_color", "#b4b4b4")))}
    if stages:
        for name, img in result.stages.items():
            images[stage_filename(name)] = ("bilevel", img)
    with ThreadPoolExecutor(max_workers=2) as pool:
        blobs = dict(zip(images, pool.map(_encode, images.values())))
    world = frame_world_file(result.plane, result.frame)
    if world is not None:   # plan views are maps: GIS world files beside the images
        text = world_file_text(world).encode("ascii")
        blobs["mask.pgw"] = blobs["section.pgw"] = text
    blobs.update(extra_files or {})
    result.timings["write"] = round(time.perf_counter() - t0, 6)
    names = sorted(blobs) + ["section.json"]
    blobs["section.json"] = section_metadata(result, {n: n for n in names})
    return write_files(out_dir, blobs, owned=("stage_*_*.png",))


def read_section(out_dir: str):
    """Read back ``(mask, metadata)`` from a section directory."""
    meta_path = os.path.join(out_dir, "section.json")
    mask_path = os.path.join(out_dir, "mask.png")
    if not os.path.exists(meta_path) or not os.path.exists(mask_path):
        raise XSectionError(f"{out_dir} does not hold a section (mask.png + section.json)")
    with open(meta_path) as fh:
        meta = json.load(fh)
    mask = cv2.imread(mask_path, cv2.IMREAD_UNCHANGED)
    return mask, meta
