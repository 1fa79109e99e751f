"""Writing a section to disk: the public output contract.

``DIR/mask.png``        8-bit, one channel, 255 = section, 0 = not
``DIR/section.png``     RGBA: the fill colour where the section is, the clutter colour where
                        clutter or what lies beyond the cut is, transparent elsewhere
``DIR/section.json``    plane, geotransform, size, parameters, counts, timings
``DIR/stage_<i>_<name>.png``  every pipeline stage (see ``pipeline.STAGES``), 1-bit PNG
``DIR/mask.pgw``, ``DIR/section.pgw``  world files (plan views only)

Everything is written into a temporary directory beside ``DIR`` and then
swapped into place (:mod:`outdir`), so a failure leaves no partial output.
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
#: the kind of result in the folder's marker (outdir.MARKER)
KIND = "section"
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

    Everything goes into a temporary folder beside ``out_dir`` first and takes
    its place in one exchange (:func:`outdir.write_files`): a rewrite replaces
    the whole earlier section (its marker says it is one), so no stage image
    or drawing of an earlier run stays behind.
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
    return write_files(out_dir, blobs, kind=KIND)


#: the largest raster side read back from a section folder (pixels)
MAX_SIDE = 200_000
#: the largest coordinate magnitude of a plane or frame read back (metres)
MAX_COORD = 1e9


def _quiet_opencv() -> None:
    """No OpenCV log lines on stderr: an unreadable image is reported once, as an error."""
    if hasattr(cv2, "setLogLevel"):
        cv2.setLogLevel(0)                    # LOG_LEVEL_SILENT


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_intact(data: bytes) -> bool:
    """Whether ``data`` is a whole PNG: the signature, then chunks whose checksums
    match, IHDR first and IEND last.  (A damaged PNG is refused here, before libpng
    would print its complaint on stderr.)"""
    import zlib
    if not data.startswith(_PNG_SIGNATURE):
        return False
    pos, first = len(_PNG_SIGNATURE), True
    while pos + 12 <= len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        end = pos + 12 + n
        if end > len(data) or (first and kind != b"IHDR"):
            return False
        crc = int.from_bytes(data[end - 4:end], "big")
        if zlib.crc32(data[pos + 4:end - 4]) != crc:
            return False
        if kind == b"IEND":
            return True
        pos, first = end, False
    return False


def read_image(path: str, flags: int = cv2.IMREAD_UNCHANGED) -> Optional[np.ndarray]:
    """A PNG file decoded, or None when it is missing, damaged (:func:`png_intact`) or
    cannot be decoded.  The file is read by Python and decoded from memory, so any file
    name works (OpenCV's own reader takes no name that is not UTF-8)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    if not png_intact(data):
        return None
    _quiet_opencv()
    try:
        return cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error:
        return None


def read_json(path: str, what: str = "") -> dict:
    """A JSON object from ``path``, strictly: one-line :class:`XSectionError` when it
    is unreadable, not UTF-8, truncated, holds NaN/Infinity or is not an object."""
    name = what or os.path.basename(path)

    def bad_constant(token):
        raise ValueError(f"non-standard number {token}")
    try:
        with open(path, "rb") as fh:
            doc = json.loads(fh.read().decode("utf-8"), parse_constant=bad_constant)
    except OSError as exc:
        raise XSectionError(f"cannot read {name}: {exc.strerror or exc}")
    except (UnicodeDecodeError, ValueError) as exc:
        raise XSectionError(f"{name} is damaged (not valid JSON: {str(exc)[:80]})")
    if not isinstance(doc, dict):
        raise XSectionError(f"{name} is damaged (not a JSON object)")
    return doc


def _vector3(v, what: str) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or len(v) != 3 or \
            not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise XSectionError(f"section.json is damaged: {what} is not three numbers")
    arr = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_COORD):
        raise XSectionError(f"section.json is damaged: {what} is not finite")
    return arr


def section_geometry(meta: dict):
    """The ``(Frame, Plane)`` of a section's metadata, checked: a geotransform of six
    finite numbers with a positive pixel, a size in pixels, a plane of finite unit
    vectors.  One-line :class:`XSectionError` on anything else."""
    from ..section.plane import Plane
    from ..section.raster import Frame
    g = meta.get("geotransform")
    if not isinstance(g, list) or len(g) != 6 or \
            not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in g):
        raise XSectionError("section.json is damaged: geotransform is not six numbers")
    if not all(np.isfinite(g)) or not (0 < g[1] <= 1e3) or abs(g[0]) > MAX_COORD or abs(g[3]) > MAX_COORD:
        raise XSectionError("section.json is damaged: geotransform is not finite or its pixel is not > 0")
    w, h = meta.get("width"), meta.get("height")
    if not all(isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= MAX_SIDE for x in (w, h)):
        raise XSectionError(f"section.json is damaged: width and height must be whole numbers 1..{MAX_SIDE}")
    pl = meta.get("plane")
    if not isinstance(pl, dict):
        raise XSectionError("section.json is damaged: no plane")
    vec = {k: _vector3(pl.get(k), f"plane.{k}") for k in ("origin", "normal", "u", "v")}
    for k in ("normal", "u", "v"):
        if abs(np.linalg.norm(vec[k]) - 1.0) > 1e-3:
            raise XSectionError(f"section.json is damaged: plane.{k} is not a unit vector")
    name = pl.get("name", "custom")
    plane = Plane.from_dict({**vec, "name": name if isinstance(name, str) else "custom"})
    return Frame.from_geotransform(g, w, h), plane


def read_section(out_dir: str):
    """Read back ``(mask, metadata)`` from a section directory, checked: section.json
    strict JSON with a valid geometry (:func:`section_geometry`), mask.png an 8-bit
    one-channel image of the size it gives; one-line :class:`XSectionError` else."""
    meta_path = os.path.join(out_dir, "section.json")
    mask_path = os.path.join(out_dir, "mask.png")
    if not os.path.isfile(meta_path) or not os.path.isfile(mask_path):
        raise XSectionError(f"{out_dir} does not hold a section (mask.png + section.json)")
    meta = read_json(meta_path, "section.json")
    frame, _ = section_geometry(meta)
    params = meta.get("parameters", {})
    if not isinstance(params, dict):
        raise XSectionError("section.json is damaged: parameters is not an object")
    if "color" in params:
        parse_color(params["color"])
    mask = read_image(mask_path, cv2.IMREAD_UNCHANGED)
    if mask is None:
        raise XSectionError(f"mask.png in {out_dir} cannot be read (damaged PNG)")
    if mask.ndim != 2 or mask.dtype != np.uint8:
        raise XSectionError(f"mask.png in {out_dir} is not an 8-bit one-channel image")
    if mask.shape != frame.shape:
        raise XSectionError(f"mask.png in {out_dir} is {mask.shape[1]} x {mask.shape[0]} pixels, "
                            f"section.json says {frame.width} x {frame.height}")
    return mask, meta


def read_clutter(out_dir: str, mask: Optional[np.ndarray] = None) -> Optional[np.ndarray]:
    """The clutter class of a section folder (clutter and what lies beyond the cut), 0/255 on
    the mask's grid and never on the mask: ``stage_10_clutter.png``, or where the folder has
    no stage images (``--no-stages``) the pixels ``section.png`` shows outside ``mask.png``.
    None when neither can be read (or ``mask`` is None and ``mask.png`` cannot be)."""
    if mask is None:
        mask = read_image(os.path.join(out_dir, "mask.png"), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            return None
    img = read_image(os.path.join(out_dir, stage_filename("clutter")), cv2.IMREAD_GRAYSCALE)
    if img is not None and img.shape == mask.shape:
        clutter = img > 0
    else:
        rgba = read_image(os.path.join(out_dir, "section.png"), cv2.IMREAD_UNCHANGED)
        if rgba is None or rgba.shape[:2] != mask.shape or rgba.ndim != 3 or rgba.shape[2] != 4:
            return None
        clutter = rgba[:, :, 3] > 0
    return np.where(clutter & (mask == 0), 255, 0).astype(np.uint8)
