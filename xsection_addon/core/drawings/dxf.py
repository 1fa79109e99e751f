"""DXF of a section outline, for CAD (ezdxf, imported lazily).

Units are metres (``$INSUNITS`` = 6, ``$MEASUREMENT`` = metric).  Layers:

============== =============================================================
SECTION_POCHE  one solid HATCH per region: an external boundary path and a
               path per hole (hatch style "normal", i.e. odd parity)
SECTION_OUTLINE one closed LWPOLYLINE per ring (lineweight 0.50 mm)
BACKDROP       an IMAGE referencing ``backdrop.png`` (the elevation behind
               the cut), placed pixel for pixel on the section's grid
CLUTTER        only when the drawing shows the clutter class (clutter and
               what lies beyond the cut): a grey HATCH per region and a thin
               closed LWPOLYLINE per ring, drawn before the poché
ANNOTATION     caption lines and a scale bar, sized for the drawing scale
============== =============================================================

Coordinates (``coords``):

* ``"world"`` — every entity lies **in the section plane at its true place in
  the survey's coordinate system** (file coordinates: the global shift is
  restored).  Hatches, polylines and texts are planar entities whose OCS
  extrusion is the plane's normal, and the image's pixel vectors are the
  plane's U and V, so a vertical section stands upright at its cut in a 3-D
  CAD model, and a plan lies flat at its cut height (for a plan the OCS is
  the WCS: plain x, y at elevation z).
* ``"plane"`` — the 2-D drawing: x = u, y = v in plane metres (the
  geotransform's numbers), z = 0.  For axis plans these are world x, y; for
  axis front/side sections y is the true elevation z and x is −X (front) or
  +Y (side).
* ``"both"`` (default) — the world version in model space and the 2-D
  version as a block definition ``SECTION_2D`` (not inserted), ready to be
  placed on a 2-D drawing sheet with INSERT.
"""
from __future__ import annotations

import math
import os
from typing import List, Optional, Sequence

import numpy as np

from ..errors import XSectionError
from ..io.outdir import atomic_path
from . import conventions as dw
from .vector import Outline, ring_world

LAYERS = {
    # name: (ACI colour, lineweight in 1/100 mm)
    "SECTION_POCHE": (250, 0),
    "SECTION_OUTLINE": (7, 50),
    "BACKDROP": (8, 0),
    "ANNOTATION": (7, 18),
}
#: the layer of the clutter class (made only when the drawing shows it): ACI 9, light grey, 0.13 mm
CLUTTER_LAYER = "CLUTTER"
CLUTTER_STYLE = (9, 13)
COORDS = ("world", "plane", "both")
BLOCK_2D = "SECTION_2D"


def _ezdxf():
    try:
        import ezdxf
    except ImportError as exc:  # pragma: no cover - pinned in requirements.txt
        raise XSectionError(f"DXF output needs the ezdxf package (pip install ezdxf): {exc}")
    return ezdxf


def _rgb(color: str):
    from ..section.params import parse_color
    return parse_color(color)


class _Mapper:
    """Plane metres (u, v) → entity coordinates for one coordinate mode."""

    def __init__(self, plane, world: bool):
        from ezdxf.math import OCS, Vec3
        self.plane = plane
        self.world = world
        if world:
            self.extrusion = tuple(float(x) for x in plane.normal)
            self.ocs = OCS(Vec3(self.extrusion))
            o = self.ocs.from_wcs(Vec3(*plane.world(0.0, 0.0)))
            self.elevation = float(o.z)
            # direction of the plane's u axis in the OCS, for text rotation
            ou = self.ocs.from_wcs(Vec3(*plane.u))
            self.u_angle = math.degrees(math.atan2(ou.y, ou.x))
        else:
            self.extrusion = (0.0, 0.0, 1.0)
            self.ocs = None
            self.elevation = 0.0
            self.u_angle = 0.0

    def xy(self, ring: np.ndarray) -> List[tuple]:
        if not self.world:
            return [(float(u), float(v)) for u, v in ring]
        w = ring_world(ring, self.plane)
        # OCS of the plane: (x, y) in the plane, z = elevation for every point
        x = w @ np.asarray(tuple(self.ocs.ux), dtype=np.float64)
        y = w @ np.asarray(tuple(self.ocs.uy), dtype=np.float64)
        return list(zip(x.tolist(), y.tolist()))

    def point(self, u: float, v: float) -> tuple:
        if not self.world:
            return (float(u), float(v), 0.0)
        from ezdxf.math import Vec3
        p = self.ocs.from_wcs(Vec3(*self.plane.world(u, v)))
        return (p.x, p.y, p.z)

    def wcs(self, u: float, v: float) -> tuple:
        if not self.world:
            return (float(u), float(v), 0.0)
        return tuple(float(x) for x in self.plane.world(u, v))

    def attribs(self, layer: str, flat: bool = True) -> dict:
        d = {"layer": layer}
        if self.world:
            d["extrusion"] = self.extrusion
            if flat:
                d["elevation"] = self.elevation
        return d


def _regions(space, outline: Outline, m: _Mapper, rgb, hatch_layer: str, line_layer: str) -> None:
    """One solid hatch per region (outer + holes) and a closed polyline per ring."""
    from ezdxf import const
    for reg in outline.regions:
        att = m.attribs(hatch_layer, flat=False)
        if m.world:
            att["elevation"] = (0.0, 0.0, m.elevation)
        h = space.add_hatch(color=256, dxfattribs=att)
        h.set_solid_fill(color=256, style=0)
        h.rgb = rgb
        h.paths.add_polyline_path(m.xy(reg.outer), is_closed=True,
                                  flags=const.BOUNDARY_PATH_EXTERNAL | const.BOUNDARY_PATH_POLYLINE)
        for hole in reg.holes:
            h.paths.add_polyline_path(m.xy(hole), is_closed=True, flags=const.BOUNDARY_PATH_POLYLINE)
        for ring in reg.rings():
            space.add_lwpolyline(m.xy(ring), format="xy", close=True, dxfattribs=m.attribs(line_layer))


def _draw(space, outline: Outline, m: _Mapper, scale: float, fill_rgb, backdrop_def,
          caption: Sequence[str], clutter: Optional[Outline] = None, clutter_rgb=None):
    from ezdxf import const
    if clutter is not None:            # first: the poché is drawn over it
        _regions(space, clutter, m, clutter_rgb, CLUTTER_LAYER, CLUTTER_LAYER)
    _regions(space, outline, m, fill_rgb, "SECTION_POCHE", "SECTION_OUTLINE")
    f = outline.frame
    if backdrop_def is not None:
        img = space.add_image(backdrop_def, insert=(0, 0), size_in_units=(f.width * f.pixel, f.height * f.pixel),
                              dxfattribs={"layer": "BACKDROP"})
        p = f.pixel
        # lower-left corner of the image, one pixel along U and along V
        img.dxf.insert = m.wcs(f.u0, f.v1)
        if m.world:
            img.dxf.u_pixel = tuple(float(x) * p for x in outline.plane.u)
            img.dxf.v_pixel = tuple(float(x) * p for x in outline.plane.v)
        else:
            img.dxf.u_pixel = (p, 0.0, 0.0)
            img.dxf.v_pixel = (0.0, p, 0.0)
    # annotation: caption and scale bar under the drawn extent, sized for 1:scale
    ext = dw.content_extent(outline.bounds(), f)
    k = scale / 1000.0                    # metres per paper millimetre
    th = dw.TEXT_MM * k
    u0, v = ext[0], ext[1] - 4.0 * k
    bar = dw.scale_bar(scale, target_mm=50.0)
    seg = bar.segment_m
    for i in range(bar.segments):
        rect = np.array([[u0 + i * seg, v - 1.5 * k], [u0 + (i + 1) * seg, v - 1.5 * k],
                         [u0 + (i + 1) * seg, v], [u0 + i * seg, v]])
        space.add_lwpolyline(m.xy(rect), format="xy", close=True, dxfattribs=m.attribs("ANNOTATION"))
        if i % 2 == 0:
            att = m.attribs("ANNOTATION", flat=False)
            if m.world:
                att["elevation"] = (0.0, 0.0, m.elevation)
            hb = space.add_hatch(color=256, dxfattribs=att)
            hb.set_solid_fill(color=256, style=0)
            hb.paths.add_polyline_path(m.xy(rect), is_closed=True,
                                       flags=const.BOUNDARY_PATH_EXTERNAL | const.BOUNDARY_PATH_POLYLINE)
    for i, lab in enumerate(bar.labels()):
        _text(space, m, lab + (" m" if i == bar.segments else ""), u0 + i * seg, v - 1.5 * k - 3.2 * k,
              0.8 * th)
    for j, line in enumerate(caption):
        _text(space, m, line, u0, v - 1.5 * k - (8.0 + 4.0 * j) * k, th)


def _text(space, m: _Mapper, s: str, u: float, v: float, height: float):
    att = m.attribs("ANNOTATION", flat=False)
    att["insert"] = m.point(u, v)
    space.add_text(s, height=height, rotation=m.u_angle, dxfattribs=att)


def dxf_document(outline: Outline, scale: float = 100.0, coords: str = "both",
                 backdrop_path: Optional[str] = None, fill: str = "#1e1e1e",
                 caption: Sequence[str] = (), clutter: Optional[Outline] = None,
                 clutter_fill: str = dw.CLUTTER_FILL):
    """An ezdxf ``Drawing`` of the outline (see the module docstring); ``clutter`` (the
    clutter class's outline on the same frame, or None: no layer ``CLUTTER``) is
    hatched in ``clutter_fill`` under the poché."""
    ezdxf = _ezdxf()
    if coords not in COORDS:
        raise XSectionError(f"unknown DXF coordinates '{coords}' (use {', '.join(COORDS)})")
    doc = ezdxf.new("R2010", setup=True, units=6)
    doc.header["$INSUNITS"] = 6
    doc.header["$MEASUREMENT"] = 1
    doc.header["$LUNITS"] = 2
    doc.header["$LUPREC"] = 4
    doc.header["$LWDISPLAY"] = 1
    for name, (aci, lw) in LAYERS.items():
        layer = doc.layers.add(name, color=aci)
        if lw:
            layer.dxf.lineweight = lw
    if clutter is not None:
        if clutter.frame.shape != outline.frame.shape:
            raise XSectionError("the clutter outline is not on the section's grid")
        layer = doc.layers.add(CLUTTER_LAYER, color=CLUTTER_STYLE[0])
        layer.dxf.lineweight = CLUTTER_STYLE[1]
    fill_rgb = _rgb(fill)
    cl = (clutter, _rgb(clutter_fill)) if clutter is not None else (None, None)
    bdef = None
    if backdrop_path is not None:
        from ..io.export import read_image
        img = read_image(backdrop_path)
        if img is None:
            raise XSectionError(f"cannot read the backdrop image {backdrop_path}")
        if img.shape[:2] != outline.frame.shape:
            raise XSectionError("the backdrop image is not on the section's grid")
        bdef = doc.add_image_def(filename=backdrop_path, size_in_pixel=(img.shape[1], img.shape[0]))
    caption = list(caption) or [f"SECTION {dw.describe_plane(outline.plane)}  {dw.scale_label(scale)}",
                                dw.view_description(outline.plane)]
    msp = doc.modelspace()
    if coords in ("world", "both"):
        _draw(msp, outline, _Mapper(outline.plane, True), scale, fill_rgb, bdef, caption, *cl)
    if coords == "plane":
        _draw(msp, outline, _Mapper(outline.plane, False), scale, fill_rgb, bdef, caption, *cl)
    if coords == "both":
        blk = doc.blocks.new(BLOCK_2D)
        _draw(blk, outline, _Mapper(outline.plane, False), scale, fill_rgb, bdef, caption, *cl)
    # drawing extents (model space), so viewers zoom to the section
    pts = [ring_world(r, outline.plane) if coords != "plane" else
           np.column_stack([r, np.zeros(len(r))])
           for r in outline.rings() + (clutter.rings() if clutter is not None else [])]
    if pts:
        allp = np.concatenate(pts)
        doc.header["$EXTMIN"] = tuple(float(x) for x in allp.min(axis=0))
        doc.header["$EXTMAX"] = tuple(float(x) for x in allp.max(axis=0))
    return doc


def write_dxf(outline: Outline, path: str, scale: float = 100.0, coords: str = "both",
              backdrop_path: Optional[str] = None, fill: str = "#1e1e1e",
              caption: Sequence[str] = (), clutter: Optional[Outline] = None,
              clutter_fill: str = dw.CLUTTER_FILL) -> str:
    """Write the DXF atomically; the backdrop is referenced relative to ``path``."""
    path = os.path.abspath(os.fspath(path))
    ref = None
    if backdrop_path is not None:
        bp = os.path.abspath(backdrop_path)
        try:
            ref = os.path.relpath(bp, os.path.dirname(path))
        except ValueError:  # pragma: no cover - other drive on Windows
            ref = bp
    doc = dxf_document(outline, scale, coords, backdrop_path, fill, caption, clutter, clutter_fill)
    if ref is not None:
        for idef in doc.objects.query("IMAGEDEF"):
            idef.dxf.filename = ref
    with atomic_path(path) as tmp:
        doc.saveas(tmp)
    return path


def read_dxf_regions(path: str, layer: str = "SECTION_POCHE", space: str = "model"):
    """Hatches of ``layer`` read back with ezdxf as ``[[rings (N, 3) WCS]]`` plus
    a flag per ring whether its boundary path is closed.  For tests and checks."""
    ezdxf = _ezdxf()
    from ezdxf.math import OCS, Vec3
    doc = ezdxf.readfile(path)
    container = doc.modelspace() if space == "model" else doc.blocks.get(space)
    out = []
    for h in container.query(f'HATCH[layer=="{layer}"]'):
        ocs = OCS(Vec3(h.dxf.extrusion))
        z = Vec3(h.dxf.elevation).z
        rings = []
        for p in h.paths:
            verts = [(v[0], v[1]) for v in p.vertices]
            w = np.array([tuple(ocs.to_wcs(Vec3(x, y, z))) for x, y in verts])
            rings.append((w, bool(p.is_closed), int(p.path_type_flags)))
        out.append(rings)
    return doc, out
