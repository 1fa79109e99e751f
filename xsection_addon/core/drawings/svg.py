"""SVG drawing of a section outline at true scale.

One SVG user unit is one millimetre on paper at the drawing scale 1:N
(``width``/``height`` are given in ``mm`` and the ``viewBox`` in the same
numbers), so the file prints or imports at scale: at 1:50 a metre of wall is
20 units long.  Plane metres map to the drawing as

    x_mm = (u − u_left) · 1000 / N        y_mm = (v_top − v) · 1000 / N

where (u_left, v_top) is the top-left corner of the drawn extent; the
``<metadata>`` element carries this transform and the plane as JSON, so a
point of the drawing can be taken back to plane metres and file coordinates.

Layers (``<g>`` with Inkscape layer attributes, bottom to top):
``BACKDROP`` (the elevation behind the cut, an embedded PNG),
``clutter`` (only when the drawing shows the clutter class: clutter and what
lies beyond the cut, one grey path per region, thinly outlined; label
``CLUTTER``), ``SECTION_POCHE`` (one path per region, ``fill-rule="evenodd"``, holes as
sub-paths), ``SECTION_OUTLINE`` (the same rings stroked, no fill) and
``ANNOTATION`` (scale bar and caption, in a strip under the drawing).
"""
from __future__ import annotations

import base64
import json
import math
from typing import Optional, Sequence

import cv2
import numpy as np

from ..errors import XSectionError
from ..io.outdir import write_file
from ..section.raster import Frame
from . import conventions as dw
from .vector import Outline

ANNOTATION_STRIP_MM = 16.0
FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"


def _f(x: float) -> str:
    s = f"{x:.3f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def snap_extent(extent, frame: Frame):
    """Extent (u_min, v_min, u_max, v_max) grown to whole pixels of ``frame``."""
    p = frame.pixel
    c0 = max(0, int(math.floor((extent[0] - frame.u0) / p + 1e-9)))
    c1 = min(frame.width, int(math.ceil((extent[2] - frame.u0) / p - 1e-9)))
    r0 = max(0, int(math.floor((frame.v0 - extent[3]) / p + 1e-9)))
    r1 = min(frame.height, int(math.ceil((frame.v0 - extent[1]) / p - 1e-9)))
    if c1 <= c0 or r1 <= r0:
        raise XSectionError("the drawing extent lies outside the section's frame")
    return (c0, r0, c1, r1), (frame.u0 + c0 * p, frame.v0 - r1 * p, frame.u0 + c1 * p, frame.v0 - r0 * p)


def path_data(rings: Sequence[np.ndarray], u_left: float, v_top: float, k: float) -> str:
    parts = []
    for ring in rings:
        x = (ring[:, 0] - u_left) * k
        y = (v_top - ring[:, 1]) * k
        pts = " ".join(f"{_f(a)},{_f(b)}" for a, b in zip(x, y))
        parts.append(f"M{pts}Z")
    return "".join(parts)


def _png_data_uri(rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover
        raise XSectionError("could not encode the backdrop image")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def svg_document(outline: Outline, scale: float = 100.0, extent=None,
                 backdrop: Optional[np.ndarray] = None, fill: str = "#1e1e1e",
                 stroke: str = "#000000", stroke_mm: float = dw.CUT_LINE_MM,
                 annotate: bool = True, caption: Optional[str] = None,
                 clutter: Optional[Outline] = None, clutter_fill: str = dw.CLUTTER_FILL) -> str:
    """The SVG text of ``outline`` at 1:``scale``.

    ``extent`` (plane metres, u_min, v_min, u_max, v_max) defaults to the
    cut and the backdrop plus 0.5 m (clipped to the frame); it is grown to
    whole pixels.
    ``backdrop`` is an RGB image on the outline's frame (``backdrop.png``).
    ``clutter`` (the outline of the clutter class on the same frame, or None: not
    drawn, no layer) goes in a layer ``clutter`` between the backdrop and the poché,
    filled ``clutter_fill``; it does not widen the drawn extent.
    """
    frame = outline.frame
    if clutter is not None and clutter.frame.shape != frame.shape:
        raise XSectionError("the clutter outline is not on the section's grid")
    if backdrop is not None and backdrop.shape[:2] != frame.shape:
        raise XSectionError(f"the backdrop ({backdrop.shape[1]}x{backdrop.shape[0]}) is not on the "
                            f"section's grid ({frame.width}x{frame.height})")
    if extent is None:
        bb = dw.backdrop_bounds(backdrop, frame) if backdrop is not None else None
        extent = dw.content_extent(outline.bounds(), frame, bb)
    (c0, r0, c1, r1), (eu0, ev0, eu1, ev1) = snap_extent(extent, frame)
    k = dw.mm_per_m(scale)
    w_mm = (eu1 - eu0) * k
    h_draw = (ev1 - ev0) * k
    strip = ANNOTATION_STRIP_MM if annotate else 0.0
    h_mm = h_draw + strip
    meta = {"format": "xsection-drawing", "scale": float(scale), "mm_per_m": k,
            "u_left": eu0, "v_top": ev1, "x_mm": "(u - u_left) * mm_per_m",
            "y_mm": "(v_top - v) * mm_per_m", "plane": outline.plane.to_dict(),
            "world": "origin + u * U + v * V (file coordinates)",
            "tolerance_m": outline.tolerance}
    out = [
        '<?xml version="1.0" encoding="UTF-8" standalone="no"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" '
        f'xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" '
        f'width="{_f(w_mm)}mm" height="{_f(h_mm)}mm" viewBox="0 0 {_f(w_mm)} {_f(h_mm)}" version="1.1">',
        f"<title>xsection {dw.describe_plane(outline.plane)} {dw.scale_label(scale)}</title>",
        f"<metadata><xsection>{json.dumps(meta)}</xsection></metadata>",
        f'<rect x="0" y="0" width="{_f(w_mm)}" height="{_f(h_mm)}" fill="#ffffff"/>',
    ]
    out.append('<g id="BACKDROP" inkscape:groupmode="layer" inkscape:label="BACKDROP">')
    if backdrop is not None:
        crop = backdrop[r0:r1, c0:c1]
        out.append(f'<image x="0" y="0" width="{_f(w_mm)}" height="{_f(h_draw)}" '
                   f'preserveAspectRatio="none" style="image-rendering:optimizeQuality" '
                   f'xlink:href="{_png_data_uri(crop)}"/>')
    out.append("</g>")
    if clutter is not None:
        out.append('<g id="clutter" inkscape:groupmode="layer" inkscape:label="CLUTTER">')
        for i, reg in enumerate(clutter.regions):
            out.append(f'<path id="clutter_{i}" d="{path_data(reg.rings(), eu0, ev1, k)}" fill="{clutter_fill}" '
                       f'fill-rule="evenodd" stroke="{dw.CLUTTER_EDGE}" stroke-width="{_f(dw.CLUTTER_LINE_MM)}"/>')
        out.append("</g>")
    data = [path_data(reg.rings(), eu0, ev1, k) for reg in outline.regions]
    out.append('<g id="SECTION_POCHE" inkscape:groupmode="layer" inkscape:label="SECTION_POCHE">')
    for i, d in enumerate(data):
        out.append(f'<path id="poche_{i}" d="{d}" fill="{fill}" fill-rule="evenodd" stroke="none"/>')
    out.append("</g>")
    out.append('<g id="SECTION_OUTLINE" inkscape:groupmode="layer" inkscape:label="SECTION_OUTLINE">')
    for i, d in enumerate(data):
        out.append(f'<path id="outline_{i}" d="{d}" fill="none" stroke="{stroke}" '
                   f'stroke-width="{_f(stroke_mm)}" stroke-linejoin="miter" stroke-miterlimit="4"/>')
    out.append("</g>")
    out.append('<g id="ANNOTATION" inkscape:groupmode="layer" inkscape:label="ANNOTATION">')
    if annotate:
        out.extend(_annotation(scale, outline, w_mm, h_draw, caption))
    out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _annotation(scale, outline, w_mm, y0, caption):
    bar = dw.scale_bar(scale, target_mm=min(60.0, max(15.0, 0.4 * w_mm)))
    k = dw.mm_per_m(scale)
    seg = bar.segment_m * k
    x0, y = 4.0, y0 + 4.0
    els = []
    for i in range(bar.segments):
        fillc = "#000000" if i % 2 == 0 else "#ffffff"
        els.append(f'<rect x="{_f(x0 + i * seg)}" y="{_f(y)}" width="{_f(seg)}" height="1.5" '
                   f'fill="{fillc}" stroke="#000000" stroke-width="{dw.THIN_LINE_MM}"/>')
    for i, lab in enumerate(bar.labels()):
        els.append(f'<text x="{_f(x0 + i * seg)}" y="{_f(y + 4.6)}" font-family="{FONT}" '
                   f'font-size="2.2" text-anchor="middle">{lab}</text>')
    xe = x0 + bar.segments * seg
    els.append(f'<text x="{_f(xe + 2.0)}" y="{_f(y + 1.6)}" font-family="{FONT}" font-size="2.2">m</text>')
    text = caption or f"{dw.describe_plane(outline.plane)} · {dw.view_description(outline.plane)}"
    els.append(f'<text x="{_f(x0)}" y="{_f(y + 10.0)}" font-family="{FONT}" font-size="{dw.TEXT_MM}" '
               f'font-weight="bold">{dw.scale_label(scale)}</text>')
    els.append(f'<text x="{_f(x0 + 14.0)}" y="{_f(y + 10.0)}" font-family="{FONT}" '
               f'font-size="2.2">{_esc(text)}</text>')
    return els


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def write_svg(outline: Outline, path: str, **kw) -> str:
    """Write :func:`svg_document` to ``path`` (atomically); returns the path."""
    return write_file(path, svg_document(outline, **kw))


def read_svg_rings(path: str):
    """Read back the poché rings of an SVG written here: (metadata, [[rings of region]]),
    rings in plane metres.  For tests and for tools that want the geometry."""
    import re
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    m = re.search(r"<xsection>(.*?)</xsection>", text, re.S)
    if not m:
        raise XSectionError(f"{path} is not an xsection drawing")
    meta = json.loads(m.group(1))
    k, u_left, v_top = meta["mm_per_m"], meta["u_left"], meta["v_top"]
    regions = []
    for d in re.findall(r'<path id="poche_\d+" d="([^"]*)"', text):
        rings = []
        for sub in d.split("Z"):
            sub = sub.strip().lstrip("M")
            if not sub:
                continue
            xy = np.array([[float(a) for a in p.split(",")] for p in sub.split()])
            rings.append(np.stack([u_left + xy[:, 0] / k, v_top - xy[:, 1] / k], axis=1))
        regions.append(rings)
    return meta, regions
