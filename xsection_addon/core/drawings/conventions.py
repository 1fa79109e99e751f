"""Shared pieces of the drawing outputs (SVG, DXF, sheets): scales, paper
sizes, scale bars, grid steps, axis labels, view descriptions, title fields.

Pure Python + NumPy (no plotting library): the SVG and DXF writers and the
sheet renderer all draw from these, so a 1:50 scale bar is the same bar in
every output.
"""
from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..errors import XSectionError
from ..section.plane import Plane

#: ISO 216 paper sizes, portrait (width, height) in mm
PAPER = {"A0": (841.0, 1189.0), "A1": (594.0, 841.0), "A2": (420.0, 594.0),
         "A3": (297.0, 420.0), "A4": (210.0, 297.0)}
#: the usual architectural / survey scales (1:N)
STANDARD_SCALES = (1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 2500, 5000, 10000)
#: pen widths in mm (ISO 128: thick lines for the cut)
CUT_LINE_MM = 0.5
THIN_LINE_MM = 0.18
TEXT_MM = 2.5
#: the clutter class (clutter and what lies beyond the cut): light grey under the poché,
#: outlined with the thinnest pen; its fill is the section's ``clutter_color`` when known
CLUTTER_FILL = "#b4b4b4"
CLUTTER_EDGE = "#8c8c8c"
CLUTTER_LINE_MM = 0.13
#: whether a drawing shows the clutter class: ``--clutter show|hide`` (default show)
CLUTTER_MODES = ("show", "hide")


def clutter_color(meta: dict) -> str:
    """The clutter colour of a section (its ``section.json``'s ``clutter_color``), else the
    default; one-line :class:`XSectionError` when it is not a colour."""
    from ..section.params import parse_color
    params = meta.get("parameters")
    c = params.get("clutter_color") if isinstance(params, dict) else None
    if c is None:
        return CLUTTER_FILL
    try:
        rgb = parse_color(c if isinstance(c, str) else "")
    except XSectionError:
        raise XSectionError(f"section.json is damaged: clutter_color {str(c)[:20]!r} is not a #RRGGBB colour")
    return "#%02x%02x%02x" % rgb


#: the range of drawing scales 1:N (N from a 100:1 detail to a 1:1,000,000 map)
MIN_SCALE = 0.01
MAX_SCALE = 1_000_000


def parse_scale(text) -> float:
    """``50``, ``1:50``, ``1/50`` → 50.0 (the N of 1:N)."""
    t = str(text).strip().replace(" ", "")
    for sep in (":", "/"):
        if sep in t:
            a, b = t.split(sep, 1)
            try:
                num, den = float(a), float(b)
            except ValueError:
                raise XSectionError(f"cannot read scale '{text}' (expected e.g. 50 or 1:50)")
            if num <= 0:
                raise XSectionError(f"cannot read scale '{text}' (expected e.g. 50 or 1:50)")
            t = str(den / num)
            break
    try:
        s = float(t)
    except ValueError:
        raise XSectionError(f"cannot read scale '{text}' (expected e.g. 50 or 1:50)")
    if not math.isfinite(s) or s <= 0:
        raise XSectionError(f"the drawing scale must be a positive 1:N, got '{text}'")
    if not MIN_SCALE <= s <= MAX_SCALE:
        raise XSectionError(f"the drawing scale must be between 1:{MIN_SCALE:g} and 1:{MAX_SCALE:g}, got '{text}'")
    return s


def scale_label(scale: float) -> str:
    return f"1:{scale:g}"


def paper_size(name: str, landscape: bool = False) -> Tuple[float, float]:
    """(width, height) in mm of an ISO A paper, portrait or landscape."""
    key = str(name).upper()
    if key not in PAPER:
        raise XSectionError(f"unknown paper size '{name}' (use {', '.join(PAPER)})")
    w, h = PAPER[key]
    return (h, w) if landscape else (w, h)


def mm_per_m(scale: float) -> float:
    """Millimetres on paper per metre in the world at 1:scale."""
    return 1000.0 / float(scale)


def fitting_scale(extent_m: Tuple[float, float], area_mm: Tuple[float, float]) -> Optional[int]:
    """Largest standard scale (smallest N) at which ``extent_m`` fits ``area_mm``."""
    w, h = extent_m
    for s in STANDARD_SCALES:
        if w * mm_per_m(s) <= area_mm[0] + 1e-9 and h * mm_per_m(s) <= area_mm[1] + 1e-9:
            return s
    return None


def nice_step(span: float, target: int = 6) -> float:
    """A 1-2-5 step that divides ``span`` into about ``target`` parts."""
    if span <= 0 or not math.isfinite(span):
        return 1.0
    raw = span / max(1, target)
    e = math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        step = m * 10 ** e
        if step >= raw * 0.999:
            return float(step)
    return float(10 ** (e + 1))


@dataclass
class ScaleBar:
    segment_m: float     # length of one segment, metres
    segments: int

    @property
    def length_m(self) -> float:
        return self.segment_m * self.segments

    def labels(self) -> List[str]:
        return [_fmt_len(i * self.segment_m) for i in range(self.segments + 1)]


def scale_bar(scale: float, target_mm: float = 60.0) -> ScaleBar:
    """Scale bar of 4–5 segments, about ``target_mm`` long on paper."""
    k = mm_per_m(scale)
    best = None
    for e in range(-3, 6):
        for m in (1, 2, 5):
            seg = m * 10.0 ** e
            for n in (5, 4):
                length = seg * n * k
                score = abs(math.log(length / target_mm))
                if best is None or score < best[0] - 1e-12:
                    best = (score, seg, n)
    return ScaleBar(best[1], best[2])


def _fmt_len(x: float) -> str:
    return f"{x:g}"


# ---------------------------------------------------------------------------
# axes and views
# ---------------------------------------------------------------------------
_AXES = ("X", "Y", "Z")


def axis_label(plane: Plane, which: str):
    """How to label the grid along the plane's ``u`` or ``v`` axis.

    Returns ``(name, f)`` where ``f(coordinate)`` gives the value to print:
    when the axis is a world axis (±X, ±Y, ±Z) the world coordinate (file
    coordinates, so survey numbers), else the plane coordinate itself.
    """
    vec = plane.u if which == "u" else plane.v
    other = plane.v if which == "u" else plane.u
    k = int(np.argmax(np.abs(vec)))
    if abs(abs(vec[k]) - 1.0) < 1e-9 and abs(other[k]) < 1e-9:
        sign = float(np.sign(vec[k]))
        # world_k = origin_k + c·vec_k along this axis (the other axis adds nothing to k)
        o = float(plane.origin[k])
        return _AXES[k], (lambda c, o=o, s=sign: o + s * c)
    return which, (lambda c: c)


def azimuth_deg(vec: Sequence[float]) -> Optional[float]:
    """Bearing of a vector's horizontal part: 0 = +Y (grid north), 90 = +X (east)."""
    x, y = float(vec[0]), float(vec[1])
    if math.hypot(x, y) < 1e-9:
        return None
    return math.degrees(math.atan2(x, y)) % 360.0


_POINTS = ("north", "north-east", "east", "south-east", "south", "south-west", "west", "north-west")


def compass_word(az: float) -> str:
    return _POINTS[int(((az + 22.5) % 360) // 45)]


def is_plan(plane: Plane) -> bool:
    """A horizontal cut (plan): the normal is within ~10° of vertical."""
    return abs(float(plane.normal[2])) > 0.985


def view_description(plane: Plane) -> str:
    """One line: what the drawing shows and which way it looks."""
    if is_plan(plane):
        return "plan, looking down" if plane.normal[2] > 0 else "plan, looking up"
    az = azimuth_deg(-plane.normal)
    if az is None:  # pragma: no cover - covered by is_plan
        return "section"
    kind = "section" if plane.is_vertical else "oblique section"
    return f"{kind}, looking {compass_word(az)} (azimuth {az:.0f}°)"


def north_in_drawing(plane: Plane) -> Optional[Tuple[float, float]]:
    """Direction of grid north (+Y) in drawing coordinates (u, v), for plans."""
    if not is_plan(plane):
        return None
    y = np.array([0.0, 1.0, 0.0])
    du, dv = float(y @ plane.u), float(y @ plane.v)
    n = math.hypot(du, dv)
    return (du / n, dv / n) if n > 1e-9 else None


def view_in_plan(plane: Plane) -> Optional[Tuple[Tuple[float, float], Tuple[float, float]]]:
    """For a vertical section: (view direction, cut trace) as plan (x, y) unit vectors."""
    if is_plan(plane):
        return None
    view = -plane.normal[:2]
    trace = plane.u[:2]
    nv, nt = np.linalg.norm(view), np.linalg.norm(trace)
    if nv < 1e-9 or nt < 1e-9:
        return None
    return (tuple(view / nv), tuple(trace / nt))


def describe_plane(plane: Plane) -> str:
    """Short plane text for title blocks, e.g. ``z = 1.000 (top)``."""
    k = plane.axis_index
    if k is not None:
        return f"{'xyz'[k]} = {float(plane.origin[k] * np.sign(plane.normal[k])):.3f} ({plane.name})"
    o = ", ".join(f"{x:.3f}" for x in plane.origin)
    n = ", ".join(f"{x:.4f}" for x in plane.normal)
    return f"origin ({o}), normal ({n})"


def printable(text) -> str:
    """``text`` as it can be drawn: a file name that is not UTF-8 shows U+FFFD where its
    odd bytes are, control characters become spaces."""
    t = str(text).encode("utf-8", "surrogateescape").decode("utf-8", "replace")
    return "".join(c if c.isprintable() else " " for c in t)


def _number(v, fmt: str, scale: float = 1.0, default: str = "-") -> str:
    """A metadata value formatted, or ``default`` when it is not a finite number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return default
    return format(v * scale, fmt)


def _unit(text: str, unit: str) -> str:
    return text if text == "-" else f"{text} {unit}"


def title_fields(meta: dict, scale: float, paper: str = "", title: Optional[str] = None) -> List[Tuple[str, str]]:
    """(label, value) pairs of a title block, from a ``section.json`` (any value of the
    wrong type shows as "-": the metadata of a damaged folder does not stop a sheet)."""
    plane = Plane.from_dict(meta["plane"])
    par = meta.get("parameters") if isinstance(meta.get("parameters"), dict) else {}
    src = meta.get("source") if isinstance(meta.get("source"), dict) else {}
    path = src.get("path") if isinstance(src.get("path"), str) else ""
    site = title or (os.path.splitext(os.path.basename(path))[0] if path else "section")
    created = meta.get("created") if isinstance(meta.get("created"), str) else ""
    try:
        date = _dt.datetime.fromisoformat(created).date().isoformat() if created else ""
    except ValueError:
        date = created[:10]
    if not date:
        date = _dt.date.today().isoformat()
    stats = meta.get("stats") if isinstance(meta.get("stats"), dict) else {}
    t = meta.get("thickness", par.get("thickness"))
    fields = [
        ("site / file", site),
        ("source", os.path.basename(path) if path else "-"),
        ("plane", describe_plane(plane)),
        ("view", view_description(plane)),
        ("slab t", _unit(_number(t, "g"), "m")),
        ("closing", f"K = {_number(par.get('k'), 'g', default='?')}, n = {_number(par.get('depth'), 'g', default='?')}"),
        ("pixel", _unit(_number(meta.get("pixel"), "g", 1000), "mm")),
        ("scale", scale_label(scale) + (f"  ({paper})" if paper else "")),
        ("points in slab", _number(meta.get("points_in_slab"), ",.0f")),
        ("cut area", _unit(_number(stats.get("section_area_m2"), ".2f"), "m²")),
        ("date", date),
        ("software", f"xsection {meta.get('xsection_version', '')}".strip()),
    ]
    return [(label, printable(value)) for label, value in fields]


def content_extent(outline_bounds, frame, backdrop_bounds=None, margin: float = 0.5):
    """(u_min, v_min, u_max, v_max) to draw: the cut (and backdrop) plus ``margin``,
    clipped to the frame; the whole frame when nothing was cut."""
    boxes = [b for b in (outline_bounds, backdrop_bounds) if b is not None]
    if not boxes:
        return (frame.u0, frame.v1, frame.u1, frame.v0)
    b = np.array(boxes, dtype=float)
    u0, v0 = b[:, 0].min() - margin, b[:, 1].min() - margin
    u1, v1 = b[:, 2].max() + margin, b[:, 3].max() + margin
    return (max(u0, frame.u0), max(v0, frame.v1), min(u1, frame.u1), min(v1, frame.v0))


def backdrop_bounds(image: np.ndarray, frame, white: int = 250):
    """(u_min, v_min, u_max, v_max) of the non-white pixels of a backdrop image on
    ``frame`` (0.2 / 99.8 percentiles, so a few stray far points do not stretch the
    drawing), or None when it is empty."""
    rows, cols = np.nonzero(np.any(np.asarray(image) < white, axis=2))
    if len(rows) <= 20:
        return None
    r0, r1 = np.percentile(rows, (0.2, 99.8))
    c0, c1 = np.percentile(cols, (0.2, 99.8))
    return (frame.u0 + c0 * frame.pixel, frame.v0 - (r1 + 1) * frame.pixel,
            frame.u0 + (c1 + 1) * frame.pixel, frame.v0 - r0 * frame.pixel)
