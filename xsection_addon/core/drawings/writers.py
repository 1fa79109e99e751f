"""The drawing files of a section, assembled once for every caller.

The CLI (``vector``, ``sheet``, ``drawing``, ``series --svg/--dxf``) and the
Blender exports write a section's drawings through these functions, so an SVG,
a DXF or a sheet of the same section is the same file whoever asked for it:

* :func:`write_outline` — the outline as SVG (true scale, the backdrop and the
  clutter class under the poché), DXF (with its caption and, when shown, the
  ``CLUTTER`` layer), GeoJSON (plans) and/or JSON;
* :func:`pick_scale` — a scale 1:N, or ``"fit"``: the largest standard scale at
  which the drawing fits the sheet's drawing area (:func:`.sheet.pick_layout`
  also chooses the orientation);
* :func:`check_sheet` — the paper and resolution of a sheet, checked before
  any work is done.

The writers themselves are :mod:`.svg`, :mod:`.dxf` and :mod:`.sheet`.
"""
from __future__ import annotations

import os
from typing import List, Optional

import numpy as np

from ..errors import XSectionError
from . import conventions as dw
from .vector import Outline

#: the sheet resolutions accepted (dots per inch)
DPI_RANGE = (50, 1200)


def check_sheet(paper: str, dpi: int) -> None:
    dw.paper_size(paper)
    if dpi < DPI_RANGE[0] or dpi > DPI_RANGE[1]:
        raise XSectionError(f"the sheet resolution must be between {DPI_RANGE[0]} and {DPI_RANGE[1]} dpi, "
                            f"got {dpi}")


def pick_scale(scale, outline: Outline, paper: str, landscape: bool, backdrop=None) -> float:
    """``scale`` (the N of 1:N), or for ``"fit"`` the largest standard scale at which
    the drawing (the cut, and ``backdrop`` when it is drawn) fits the drawing area of
    the sheet."""
    from .sheet import pick_layout
    return pick_layout(scale, outline, paper, landscape, backdrop)[0]


def dxf_caption(meta: dict, scale: float) -> List[str]:
    """The two caption lines of a DXF drawing (site, plane, scale; view, slab, closing, date)."""
    fields = dict(dw.title_fields(meta, scale))
    return [f"{fields['site / file']}  -  SECTION {fields['plane']}  {dw.scale_label(scale)}",
            f"{fields['view']}  -  t {fields['slab t']}  {fields['closing']}  pixel {fields['pixel']}  "
            f"-  {fields['date']}"]


def outline_geojson(outline: Outline) -> dict:
    """GeoJSON FeatureCollection of a plan's regions in world x, y (file coordinates)."""
    from ..io import georef
    plane = outline.plane
    if abs(float(plane.normal[2])) < georef.HORIZONTAL:
        raise XSectionError("GeoJSON is for plans (horizontal planes); use --dxf or --json for this section")
    feats = []
    for i, (outer, holes) in enumerate(outline.world()):
        coords = []
        for r in [outer] + holes:
            xy = r[:, :2]
            # GeoJSON (RFC 7946): exterior counter-clockwise, holes clockwise, closed
            x, y = xy[:, 0], xy[:, 1]
            ccw = (np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 0
            if ccw != (r is outer):
                xy = xy[::-1]
            coords.append(np.vstack([xy, xy[:1]]).tolist())
        feats.append({"type": "Feature", "properties": {"region": i, "z": float(outer[0, 2]),
                                                       "area_m2": round(outline.regions[i].area, 6)},
                      "geometry": {"type": "Polygon", "coordinates": coords}})
    return {"type": "FeatureCollection", "features": feats,
            "xsection": {"plane": plane.to_dict(), "crs": "the point file's own (file coordinates)"}}


def write_outline(outline: Outline, meta: dict, section_dir: Optional[str], svg: Optional[str] = None,
                  dxf: Optional[str] = None, geojson: Optional[str] = None, json_path: Optional[str] = None,
                  scale: float = 100.0, dxf_coords: str = "both", use_backdrop: bool = True,
                  caption: bool = True, clutter: Optional[Outline] = None) -> List[str]:
    """Write the requested files of ``outline`` (``meta`` = its section.json); the
    section folder's ``backdrop.png``, when there is one and ``use_backdrop``, goes
    under the poché (SVG) or is referenced (DXF); ``clutter`` (the clutter class's
    outline, :func:`.vector.clutter_from_section`; None: not drawn) goes under the
    poché in the section's clutter colour (SVG layer ``clutter``, DXF layer
    ``CLUTTER``).  Returns the paths written."""
    from ..io.outdir import transaction, write_file
    from .backdrop import read_backdrop
    with transaction():     # every file asked for, or none
        return _write_outline(outline, meta, section_dir, svg, dxf, geojson, json_path, scale, dxf_coords,
                              use_backdrop, caption, clutter, write_file, read_backdrop)


def _write_outline(outline, meta, section_dir, svg, dxf, geojson, json_path, scale, dxf_coords, use_backdrop,
                   caption, clutter, write_file, read_backdrop) -> List[str]:
    out = []
    bd_path = os.path.join(section_dir, "backdrop.png") if section_dir else None
    has_bd = use_backdrop and bd_path is not None and os.path.exists(bd_path)
    fill = meta.get("parameters", {}).get("color", "#1e1e1e")
    grey = dw.clutter_color(meta) if clutter is not None else dw.CLUTTER_FILL
    if svg:
        from .svg import write_svg
        out.append(write_svg(outline, svg, scale=scale, backdrop=read_backdrop(section_dir) if has_bd else None,
                             fill=fill, clutter=clutter, clutter_fill=grey))
    if dxf:
        from .dxf import write_dxf
        out.append(write_dxf(outline, dxf, scale=scale, coords=dxf_coords, backdrop_path=bd_path if has_bd else None,
                             fill=fill, caption=dxf_caption(meta, scale) if caption else (), clutter=clutter,
                             clutter_fill=grey))
    if geojson:
        out.append(write_file(geojson, outline_geojson(outline)))
    if json_path:
        out.append(write_file(json_path, outline.to_dict()))
    return out
