"""Drawings of a section plane's current section: outline curve, SVG/DXF/sheet, backdrop, series.

The *current section* of a plane is the one ``xsection.section`` wrote last
(``plane.xsection.section.last_output``: ``mask.png`` + ``section.json``).
Everything here reads it back through the core, exactly as the CLI's
``vector``, ``sheet`` and ``backdrop`` commands do on a section folder:

* :func:`section_curve` — the outline (``core.drawings.vector.vectorize``) as a 2-D
  curve object with fill (holes as holes), at the cut: its local X/Y are the
  plane's U/V, placed in the cloud's local frame (file − shift), parented to
  the plane like the textured section;
* :func:`export_svg`, :func:`export_dxf`, :func:`export_sheet` — the core's
  drawing writers (``drawings.writers.write_outline``, ``sheet.render_sheet``),
  as the CLI's ``vector`` and ``sheet`` use them; the clutter class is drawn
  grey under the poché when the plane's *Show Clutter* is on (the CLI's
  ``--clutter show|hide``);
  sheets use the matplotlib the extension bundles, with the Agg backend and
  its config/cache folder in the extension's user folder (a one-line error
  says what to do where it cannot be loaded);
* :func:`ensure_backdrop` / :func:`place_backdrop` — the elevation behind the
  cut (``backdrop.make_backdrop``) on the section's grid: ``backdrop.png`` in
  the section folder and an image quad just behind the cut;
* :func:`series` — many parallel sections in one pass (``series.run_series``,
  which runs ``iter_series``), each written like a section and optionally
  placed at its cut.
"""
from __future__ import annotations

import atexit
import json
import os
import shutil
import sys
import tempfile
from typing import List, Optional

import bpy
import numpy as np

from ..core.drawings.conventions import CLUTTER_FILL, clutter_color
from ..core.drawings.sheet import pick_layout
from ..core.drawings.writers import check_sheet, write_outline
from ..core.errors import XSectionError
from ..core.io.export import read_section
from ..core.section.plane import AXIS_NAMES, Plane
from ..core.section.raster import Frame
from . import coords
from . import section as section_mod
from .util import Job, Log, abspath, collection_of, node_tree

OUTLINE_PREFIX = "Outline "
BACKDROP_PREFIX = "Backdrop "
SERIES_PREFIX = "Series "
SHADES = {'DEPTH': "depth", 'RGB': "rgb"}
DXF_COORDS = {'BOTH': "both", 'WORLD': "world", 'PLANE': "plane"}
SHEET_HELP = ("PDF/PNG sheets need matplotlib, which could not be loaded here ({reason}): "
              "make the sheet with the command line (python -m xsection_addon sheet SECTION_FOLDER "
              "--pdf sheet.pdf), or export SVG / DXF here")


class Current:
    """A plane's current section read back from its folder."""

    def __init__(self, plane_obj):
        s = plane_obj.xsection.section
        d = s.last_output
        if not d or not os.path.isfile(os.path.join(d, "section.json")):
            raise XSectionError(f"'{plane_obj.name}' has no section yet: run Section first")
        self.plane_obj = plane_obj
        self.cloud_obj = section_mod.plane_cloud(plane_obj)
        self.dir = d
        self.mask, self.meta = read_section(d)
        self.frame = Frame.from_geotransform(self.meta["geotransform"], self.meta["width"], self.meta["height"])
        self.plane = Plane.from_dict(self.meta["plane"])
        self.fill = self.meta.get("parameters", {}).get("color", "#1e1e1e")

    def outline(self, tolerance_px: float = 0.5, min_area: float = 0.0):
        from ..core.drawings.vector import vectorize
        if not np.isfinite(tolerance_px) or tolerance_px < 0:
            raise XSectionError(f"the outline tolerance must be >= 0 pixels, got {tolerance_px}")
        return vectorize(self.mask, self.frame, self.plane, tolerance_px * self.frame.pixel, min_area)

    def clutter(self, outline, show: bool):
        """The clutter class's outline (on ``outline``'s frame and tolerance) when ``show``, else None."""
        from ..core.drawings.vector import clutter_from_section
        return clutter_from_section(self.dir, outline, outline.tolerance) if show else None

    def backdrop_image(self):
        from ..core.drawings.backdrop import read_backdrop
        return read_backdrop(self.dir) if self._backdrop_current() else None

    def backdrop_info(self) -> Optional[dict]:
        from ..core.drawings.backdrop import read_backdrop_info
        return read_backdrop_info(self.dir)

    def _backdrop_current(self, spec: Optional[dict] = None) -> bool:
        """backdrop.png exists, lies on this section's grid and (given ``spec``) has its settings."""
        info = self.backdrop_info()
        if info is None or not os.path.isfile(os.path.join(self.dir, "backdrop.png")):
            return False
        if (info.get("geotransform") != self.meta["geotransform"] or info.get("width") != self.meta["width"]
                or info.get("height") != self.meta["height"] or info.get("plane") != self.meta["plane"]):
            return False
        if spec is None:
            return True
        return (abs(float(info.get("depth_limit", -1)) - spec["depth_limit"]) < 1e-9
                and info.get("shade") == spec["shade"] and int(info.get("gap_fill", -1)) == spec["gap_fill"]
                and (spec["shade"] != "rgb" or abs(float(info.get("fade") or 0) - spec["fade"]) < 1e-9))


def backdrop_spec(plane_obj, depth_limit=None, shade=None, fade=None, gap_fill=None) -> dict:
    """Backdrop settings: the arguments given, else the plane's drawing settings."""
    d = plane_obj.xsection.drawing
    spec = {"depth_limit": float(d.backdrop_depth if depth_limit is None else depth_limit),
            "shade": SHADES.get(shade or d.backdrop_shade, str(shade or "").lower()),
            "fade": float(d.backdrop_fade if fade is None else fade),
            "gap_fill": int(d.backdrop_gap_fill if gap_fill is None else gap_fill)}
    from ..core.drawings.backdrop import check_backdrop_args
    check_backdrop_args(spec["depth_limit"], spec["shade"], spec["fade"], spec["gap_fill"])
    return spec


# -- outline curve -------------------------------------------------------------------------------
def section_curve(context, plane_obj, tolerance_px: float = 0.5, log: Optional[Log] = None):
    """The current section's outline as a filled 2-D curve at the cut (see module doc)."""
    log = log or Log()
    cur = Current(plane_obj)
    outline = cur.outline(tolerance_px)
    if not outline.regions:
        raise XSectionError(f"the section of '{plane_obj.name}' is empty: no outline to draw")
    name = OUTLINE_PREFIX + plane_obj.name
    old = bpy.data.objects.get(name)
    b = outline.bounds()
    uc, vc = (b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0
    cu = bpy.data.curves.new(name + " (new)", 'CURVE')
    cu.dimensions = '2D'
    cu.fill_mode = 'BOTH'
    for ring in outline.rings():
        sp = cu.splines.new('POLY')
        sp.points.add(len(ring) - 1)
        co = np.zeros((len(ring), 4), np.float32)
        co[:, 0] = ring[:, 0] - uc
        co[:, 1] = ring[:, 1] - vc
        co[:, 3] = 1.0
        sp.points.foreach_set("co", co.reshape(-1))
        sp.use_cyclic_u = True
    mat = bpy.data.materials.new(name + " (new)")
    c = cur.fill.lstrip("#")
    from .util import srgb_to_linear
    lin = srgb_to_linear([int(c[i:i + 2], 16) / 255 for i in (0, 2, 4)])
    mat.diffuse_color = (*map(float, lin), 1.0)
    nt = node_tree(mat)
    bsdf = nt.nodes.get("Principled BSDF") if nt is not None else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*map(float, lin), 1.0)
    cu.materials.append(mat)
    obj = bpy.data.objects.new(name + " (new)", cu)
    collection_of(plane_obj, context.scene).objects.link(obj)
    obj.xsection.role = 'OUTLINE'
    obj.parent = plane_obj
    obj.matrix_parent_inverse.identity()
    # local frame: x = U, y = V, z = n, origin at the outline's centre on the plane (local = file - shift)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = cur.plane.u, cur.plane.v, cur.plane.normal
    m[:3, 3] = cur.plane.world(uc, vc) - coords.shift_of(cur.cloud_obj)
    world = coords.cloud_matrix(cur.cloud_obj) @ m
    obj.matrix_basis = coords.matrix_bl(np.linalg.inv(coords.matrix_np(plane_obj.matrix_world)) @ world)
    obj["xsection_section_json"] = os.path.join(cur.dir, "section.json")
    obj["xsection_outline_centre_uv"] = [float(uc), float(vc)]
    section_mod.swap_in(old, obj, name)
    log.info(f"outline {plane_obj.name}: {len(outline)} regions, {outline.hole_count} holes, "
             f"{outline.vertex_count} vertices, {outline.area:.2f} m² (tolerance "
             f"{outline.tolerance * 1000:g} mm) -> {obj.name}")
    return obj


# -- exports ------------------------------------------------------------------------------------
def _out_path(filepath: str, ext: str, default: str) -> str:
    """``filepath`` made absolute (``//``: the .blend's folder, see :func:`.util.abspath`),
    else ``default`` (in the section folder)."""
    path = abspath(filepath) if filepath else default
    if os.path.isdir(path):
        raise XSectionError(f"{path} is a folder: give a {ext} file")
    return path


def _drawing_outline(cur: Current, tolerance_px: float, backdrop: bool, spec: Optional[dict], log: Log):
    """The current outline for a drawing, its backdrop made (or brought up to date) first
    when the drawing shows one."""
    if backdrop:
        ensure_backdrop(cur, spec, log)
    return cur.outline(tolerance_px)


def _show_clutter(plane_obj, clutter: Optional[bool]) -> bool:
    """Whether a drawing shows the clutter class: ``clutter``, else the plane's *Show Clutter*."""
    return bool(plane_obj.xsection.section.show_clutter if clutter is None else clutter)


def _clutter_note(clutter) -> str:
    return f", clutter {len(clutter)} regions" if clutter is not None else ", clutter hidden"


def export_svg(context, plane_obj, filepath: str, scale: float = 100.0, tolerance_px: float = 0.5,
               backdrop: bool = True, spec: Optional[dict] = None, log: Optional[Log] = None,
               clutter: Optional[bool] = None) -> str:
    """SVG of the current section; ``clutter`` None: the plane's *Show Clutter*."""
    log = log or Log()
    cur = Current(plane_obj)
    path = _out_path(filepath, ".svg", os.path.join(cur.dir, "outline.svg"))
    scale = _check_scale(scale)
    outline = _drawing_outline(cur, tolerance_px, backdrop, spec, log)
    grey = cur.clutter(outline, _show_clutter(plane_obj, clutter))
    out = write_outline(outline, cur.meta, cur.dir, svg=path, scale=scale, use_backdrop=backdrop, clutter=grey)[0]
    log.info(f"SVG {plane_obj.name} at 1:{scale:g}: {len(outline)} regions{_clutter_note(grey)}"
             f"{', with the backdrop' if backdrop else ''} -> {out}")
    return out


def export_dxf(context, plane_obj, filepath: str, scale: float = 100.0, tolerance_px: float = 0.5,
               dxf_coords: str = 'BOTH', backdrop: bool = True, spec: Optional[dict] = None,
               log: Optional[Log] = None, clutter: Optional[bool] = None) -> str:
    """DXF of the current section; ``clutter`` None: the plane's *Show Clutter*."""
    log = log or Log()
    cur = Current(plane_obj)
    path = _out_path(filepath, ".dxf", os.path.join(cur.dir, "outline.dxf"))
    scale = _check_scale(scale)
    coords_mode = DXF_COORDS.get(dxf_coords, str(dxf_coords).lower())
    outline = _drawing_outline(cur, tolerance_px, backdrop, spec, log)
    grey = cur.clutter(outline, _show_clutter(plane_obj, clutter))
    out = write_outline(outline, cur.meta, cur.dir, dxf=path, scale=scale, dxf_coords=coords_mode,
                        use_backdrop=backdrop, clutter=grey)[0]
    log.info(f"DXF {plane_obj.name} at 1:{scale:g} ({coords_mode} coordinates): {len(outline)} regions"
             f"{_clutter_note(grey)}{', backdrop referenced' if backdrop else ''} -> {out}")
    return out


def _matplotlib_config_dir() -> str:
    """A writable folder for matplotlib's config and font cache: the extension's
    user folder (kept between sessions, so the font list is built once), else a
    temp folder; never the home folder, which may not be writable."""
    path = ""
    try:  # "bl_ext.<repo>.xsection"; raises when not run as an extension
        path = bpy.utils.extension_path_user(__package__.rpartition(".")[0], path="matplotlib", create=True)
    except Exception:
        path = ""
    if not path or not os.access(path, os.W_OK):
        path = tempfile.mkdtemp(prefix="xsection-matplotlib-")
        atexit.register(shutil.rmtree, path, True)
    return path


def need_matplotlib() -> None:
    """Import matplotlib (bundled with the extension) for a sheet, or raise one line.

    Only the first import in the session can be set up: then MPLCONFIGDIR (unless
    set) goes to :func:`_matplotlib_config_dir` and the backend to Agg (unless
    MPLBACKEND is set); Blender can host no interactive backend.
    """
    first = "matplotlib" not in sys.modules
    if first and not os.environ.get("MPLCONFIGDIR"):
        os.environ["MPLCONFIGDIR"] = _matplotlib_config_dir()
    try:
        import matplotlib
        from matplotlib.figure import Figure  # noqa: F401
    except Exception as exc:  # ImportError (e.g. a wheel that does not load here), or a broken install
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise XSectionError(SHEET_HELP.format(reason=reason))
    if first and not os.environ.get("MPLBACKEND") and "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("agg")


def export_sheet(context, plane_obj, filepath: str, scale: float = 100.0, fit_scale: bool = True,
                 paper: str = "A3", landscape: Optional[bool] = None, dpi: int = 200, title: str = "",
                 grid: bool = True, backdrop: bool = True, write_pdf: bool = True, write_png: bool = True,
                 tolerance_px: float = 0.5, spec: Optional[dict] = None,
                 log: Optional[Log] = None, clutter: Optional[bool] = None) -> List[str]:
    """A PDF and/or PNG sheet of the current section (``filepath``'s stem for both), its
    clutter class grey under the poché when ``clutter`` (None: the plane's *Show Clutter*).

    ``fit_scale``: the largest standard scale at which the drawing (and its backdrop)
    fits the paper, else ``scale`` (drawn cropped, with a warning, when it does not
    fit).  ``landscape`` None: the orientation that holds the drawing larger
    (:func:`~xsection_addon.core.drawings.sheet.pick_layout`)."""
    from ..core.drawings import sheet as sh
    log = log or Log()
    if not (write_pdf or write_png):
        raise XSectionError("choose PDF and/or PNG for the sheet")
    check_sheet(paper, dpi)
    cur = Current(plane_obj)
    path = _out_path(filepath, ".pdf", os.path.join(cur.dir, "sheet.pdf"))
    stem = os.path.splitext(path)[0]
    need_matplotlib()
    outline = _drawing_outline(cur, tolerance_px, backdrop, spec, log)
    bd = cur.backdrop_image() if backdrop else None
    grey = cur.clutter(outline, _show_clutter(plane_obj, clutter))
    scale, landscape = pick_layout("fit" if fit_scale else _check_scale(scale), outline, paper, landscape, bd)
    res = sh.render_sheet(outline, cur.meta, pdf=stem + ".pdf" if write_pdf else None,
                          png=stem + ".png" if write_png else None, paper=paper, landscape=landscape,
                          scale=scale, backdrop=bd, backdrop_info=cur.backdrop_info() if bd is not None else None,
                          grid=grid, title=title or None, dpi=dpi, fill=cur.fill, clutter=grey,
                          clutter_fill=clutter_color(cur.meta) if grey is not None else CLUTTER_FILL)
    for w in res.warnings:
        log.warning(w)
    log.info(f"sheet {plane_obj.name}: {res.paper} at 1:{res.scale:g}"
             f"{' (the largest standard scale that fits)' if fit_scale else ''} -> {', '.join(res.files)}")
    return list(res.files)


def _check_scale(scale) -> float:
    s = float(scale)
    if not np.isfinite(s) or s <= 0:
        raise XSectionError(f"the drawing scale 1:N needs N > 0, got {scale}")
    return s


# -- backdrop --------------------------------------------------------------------------------------
def ensure_backdrop(cur: Current, spec: Optional[dict] = None, log: Optional[Log] = None, progress=None):
    """``backdrop.png`` of the current section with ``spec`` (made from the cloud's
    source when missing, stale or made with other settings); returns its path."""
    from ..core.drawings.backdrop import make_backdrop, write_backdrop
    spec = spec or backdrop_spec(cur.plane_obj)
    path = os.path.join(cur.dir, "backdrop.png")
    if cur._backdrop_current(spec):
        return path
    src = section_mod.source_for(cur.cloud_obj, log)
    bd = make_backdrop(src, cur.plane, cur.frame, spec["depth_limit"], spec["shade"], spec["fade"],
                       spec["gap_fill"], progress=progress)
    write_backdrop(bd, cur.dir)
    if log is not None:
        log.info(f"backdrop {cur.plane_obj.name}: {bd.info['points']} points up to {spec['depth_limit']:g} m "
                 f"behind the cut, {bd.info['pixels_covered']} pixels ({spec['shade']}) -> {path}")
    return path


def backdrop_rgba(rgb: np.ndarray) -> np.ndarray:
    """The backdrop image with its empty (white) pixels transparent."""
    alpha = np.where(np.all(rgb == 255, axis=2), 0, 255).astype(np.uint8)
    return np.dstack([rgb, alpha])


def backdrop_offset(pixel: float) -> float:
    """How far behind the cut the backdrop image sits (clear of the section quad)."""
    return max(0.002, 0.5 * float(pixel))


def place_backdrop(context, plane_obj, spec: Optional[dict] = None, log: Optional[Log] = None, progress=None):
    """The backdrop of the current section as an image quad just behind the cut (on
    the section's frame, so it lies pixel for pixel under the poché)."""
    cur = Current(plane_obj)
    path = ensure_backdrop(cur, spec, log, progress)
    name = BACKDROP_PREFIX + plane_obj.name
    old = bpy.data.objects.get(name)
    with open(os.path.join(cur.dir, "backdrop.json")) as fh:
        stamp = f"{path}\n{fh.read()}"
    if old is not None and old.parent == plane_obj and old.get("xsection_backdrop") == stamp:
        return old                                   # already showing this backdrop
    image = section_mod.image_from_rgba(name + " (new)", backdrop_rgba(cur.backdrop_image()))
    obj = section_mod.image_object(name + " (new)", plane_obj, cur.cloud_obj, cur.plane, cur.frame, image,
                                   'BACKDROP', offset=-backdrop_offset(cur.frame.pixel), emit=True)
    obj["xsection_section_json"] = os.path.join(cur.dir, "section.json")
    obj["xsection_backdrop"] = stamp
    section_mod.swap_in(old, obj, name)
    return obj


# -- series ----------------------------------------------------------------------------------------
def series_planes(base: Plane, start: float, stop: float, step: float):
    """``[(name, Plane)]``: axis planes named by their coordinate, others by their offset."""
    from ..core.runs.series import axis_series, offset_series
    k = base.axis_index
    if k is not None and base.name in AXIS_NAMES.values() and base.normal[k] > 0:
        c = float(base.origin[k])
        return axis_series("xyz"[k], c + start, c + stop, step)
    return offset_series(base, start, stop, step)


def series_dir(plane_obj, directory: str = "", log: Optional[Log] = None) -> str:
    d = directory or plane_obj.xsection.drawing.series_directory
    if d:
        return abspath(d)
    return section_mod.output_dir(plane_obj, "", log) + "_series"


def series(context, plane_obj, start: float, stop: float, step: float, frame_mode: str = 'COMMON',
           place: str = 'SCENE', backdrop: bool = False, directory: str = "", stages: bool = True,
           spec: Optional[dict] = None, log: Optional[Log] = None, progress=None):
    """Parallel sections along the plane's normal from ``start`` to ``stop`` (offsets
    in metres) every ``step``, from one pass over the cloud (``core.runs.series.run_series``);
    with ``place='SCENE'`` each section is placed at its cut (a collection
    ``Series <plane>``).  Returns the core ``SeriesResult`` (:func:`series_job`, run now)."""
    job = series_job(context, plane_obj, start, stop, step, frame_mode, place, backdrop, directory, stages,
                     spec, log)
    job.listener = progress
    return job.run()


def series_job(context, plane_obj, start: float, stop: float, step: float, frame_mode: str = 'COMMON',
               place: str = 'SCENE', backdrop: bool = False, directory: str = "", stages: bool = True,
               spec: Optional[dict] = None, log: Optional[Log] = None) -> Job:
    """The series as a :class:`~.util.Job`: the pass over the cloud and the files (written
    into a staged folder, moved into place at the end: a cancelled series leaves nothing) in
    the compute part, the sections placed in the scene in the apply part."""
    from ..core.runs.series import BackdropSpec, run_series
    log = log or Log()
    cloud_obj = section_mod.plane_cloud(plane_obj)
    base = coords.plane_from_object(plane_obj, cloud_obj)
    planes = series_planes(base, float(start), float(stop), float(step))
    params = plane_obj.xsection.section.to_params()
    bspec = None
    if backdrop:
        spec = spec or backdrop_spec(plane_obj)
        bspec = BackdropSpec(spec["depth_limit"], spec["shade"], spec["fade"], spec["gap_fill"])
    out = series_dir(plane_obj, directory, log)
    src = section_mod.source_for(cloud_obj, log)
    used = section_mod.describe_source(cloud_obj, src)
    describe = {"blender_plane": plane_obj.name, "from": float(start), "to": float(stop), "step": float(step),
                "offsets_along": "normal", "origin": base.origin.tolist(), "normal": base.normal.tolist(),
                "sectioned": used}

    def compute(progress):
        return run_series(src, planes, out, params, frame_mode=frame_mode.lower(), backdrop=bspec,
                          stages=stages, progress=progress, describe=describe)

    def apply(res):
        for w in res.warnings:
            log.warning(w)
        placed = place_series(bpy.context, plane_obj, cloud_obj, res) if place == 'SCENE' else []
        n = len(res.sections)
        empty = sum(1 for e in res.sections if e["empty"])
        log.info(f"series {plane_obj.name}: {n} sections ({empty} empty) from the "
                 f"{section_mod.source_label(used)}, one scan {res.index['timings_s'].get('scan', 0):.2f} s, "
                 f"frame {frame_mode.lower()}{', placed in the scene' if placed else ''} -> {res.out_dir}")
        return res

    return Job(f"Series {plane_obj.name}", compute, apply)


def place_series(context, plane_obj, cloud_obj, res) -> list:
    """Every non-empty series section as a textured quad at its cut, in a collection
    ``Series <plane>`` (replacing an earlier one), each parented to the plane."""
    cname = SERIES_PREFIX + plane_obj.name
    old = bpy.data.collections.get(cname)
    parent = collection_of(plane_obj, context.scene)
    coll = bpy.data.collections.new(cname + " (new)")
    parent.children.link(coll)
    built = []
    for e in res.sections:
        if e["empty"]:
            continue
        d = os.path.join(res.out_dir, e["dir"])
        with open(os.path.join(d, "section.json")) as fh:
            meta = json.load(fh)
        frame = Frame.from_geotransform(meta["geotransform"], meta["width"], meta["height"])
        plane = Plane.from_dict(meta["plane"])
        name = f"{SERIES_PREFIX}{plane_obj.name} {e['name']}"
        image = section_mod.load_image(name + " (new)", os.path.join(d, "section.png"))
        obj = section_mod.image_object(name + " (new)", plane_obj, cloud_obj, plane, frame, image, 'SERIES',
                                       meta.get("parameters", {}).get("color", "#1e1e1e"), collection=coll)
        obj["xsection_section_json"] = os.path.join(d, "section.json")
        obj["xsection_color"] = str(meta.get("parameters", {}).get("color", "#1e1e1e"))
        obj[section_mod.FULL_IMAGE_KEY] = image
        section_mod.set_show_clutter(obj, plane_obj.xsection.section.show_clutter)
        built.append((obj, name))
    if old is not None:             # the new series is complete: now the old one goes
        for ob in list(old.objects):
            section_mod.remove_with_data(ob)
        bpy.data.collections.remove(old)
    for obj, name in built:
        section_mod.swap_in(None, obj, name)
    coll.name = cname
    return [o for o, _ in built]
