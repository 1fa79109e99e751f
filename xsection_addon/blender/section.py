"""Sections in the scene: run the core, write the files, place the textured cut.

:func:`run` is what ``bpy.ops.xsection.section`` does:

1. the core plane of the section plane object (file coordinates, see
   :mod:`.coords`) and the core parameters from its settings;
2. the section: :func:`core.section.pipeline.section` on the source file at
   full resolution (or the mesh's vertices when there is no file); the raw
   raster is the core's (``CORE``), or comes through the section camera
   fitted to the slab's frame (:func:`camera_projector`): ``CAMERA``
   projects every point with the camera's matrices, ``RENDER`` renders the
   slab through it with Workbench;
3. :func:`core.io.export.write_section` writes the CLI's files;
4. the filled section comes back as a plane mesh textured with
   ``section.png`` (alpha), exactly at the cut, parented to the plane object.

*Show Clutter* (the plane's ``show_clutter``) switches the section's clutter class
(the grey of ``section.png``) on and off at once, without sectioning again: the
quad keeps ``section.png`` as its image (``obj["xsection_image"]``) and, while the
switch is off, shows a packed copy without the clutter pixels
(:func:`set_show_clutter`).
"""
from __future__ import annotations

import os
import re
from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, Optional

import bpy
import numpy as np

from ..core.cloud import CloudSource, MemorySource
from ..core.errors import XSectionError
from ..core.io.export import write_section
from ..core.io.readers import open_cloud
from ..core.section.params import SectionParams
from ..core.section.pipeline import (Projection, Projector, SectionRequest, SectionResult, run_section,
                                     section)
from ..core.section.plane import Plane
from ..core.section.slab import Slab, select_points
from . import camera as cam_mod
from . import cloud as cloud_mod
from . import coords
from .util import OUTPUT_ENV, Job, Log, abspath, collection_of, node_tree, output_root

SECTION_PREFIX = "Section "
CAMERA_PREFIX = "XS Camera "


@dataclass
class Outcome:
    result: SectionResult
    files: Dict[str, str]
    section_obj: object
    directory: str


def safe_name(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z._-]+", "_", name).strip("._") or "section"


def plane_cloud(plane_obj):
    if plane_obj is None or plane_obj.xsection.role != 'PLANE':
        raise XSectionError("no section plane: select a Section Plane (or add one to a cloud)")
    cloud_obj = plane_obj.xsection.section.cloud
    if cloud_obj is None or cloud_obj.xsection.role != 'CLOUD':
        raise XSectionError(f"section plane '{plane_obj.name}' has no cloud")
    return cloud_obj


def describe_source(cloud_obj, src: CloudSource) -> dict:
    """What a section of ``cloud_obj`` reads: ``used`` is ``"source"`` (the file at full
    resolution), ``"proxy"`` (the mesh, a display proxy of the file) or ``"mesh"``
    (the mesh's vertices), with the point counts; goes into section.json's ``source``."""
    shown = len(cloud_obj.data.vertices)
    total = coords.proxy_of(cloud_obj)
    if isinstance(src, MemorySource):
        used = "proxy" if total else "mesh"
    else:
        used = "source"
    info = {"used": used, "blender_object": cloud_obj.name, "display_points": int(shown),
            "points_used": int(src.count)}
    if total:
        info["source_points"] = int(total)
    return info


def source_label(info: dict) -> str:
    """One line for the panel: what was sectioned and how many points."""
    n = info["points_used"]
    if info["used"] == "source":
        return f"full source: {n:,} points"
    if info["used"] == "proxy":
        return f"display proxy: {n:,} of {info.get('source_points', 0):,} points"
    return f"mesh vertices: {n:,} points"


#: sources kept open between sections (abs path -> ((size, mtime_ns), source)): a second
#: section reuses the open file with what it learnt (its index, chunk bounds, parsed points)
_OPEN: "OrderedDict[str, tuple]" = OrderedDict()
_OPEN_MAX = 4
#: per plane object: (plane family, frame, source path) of its last CORE section
_LAST: Dict[tuple, tuple] = {}


def _open_source(full: str):
    """``(source, reused)``: the source of ``full``, the one kept open when the file is unchanged."""
    st = os.stat(full)
    sig = (st.st_size, st.st_mtime_ns)
    got = _OPEN.get(full)
    if got is not None and got[0] == sig:
        _OPEN.move_to_end(full)
        return got[1], True
    src = open_cloud(full)
    _OPEN[full] = (sig, src)
    while len(_OPEN) > _OPEN_MAX:
        _OPEN.popitem(last=False)
    return src, False


def source_for(cloud_obj, log: Optional[Log] = None, reused: Optional[list] = None) -> CloudSource:
    """The cloud's source file when it is there (and wanted), else its mesh's points.
    ``reused`` collects what was kept from an earlier section (the open file)."""
    path = coords.source_of(cloud_obj)
    proxy = coords.proxy_of(cloud_obj)
    if cloud_obj.xsection.cloud.use_source and path:
        full = abspath(path)
        if os.path.isfile(full):
            src, again = _open_source(os.path.abspath(full))
            if again and reused is not None:
                reused.append("the open file")
            if log is not None and not proxy and src.count != len(cloud_obj.data.vertices):
                log.warning(f"the source file has {src.count} points, the mesh "
                            f"{len(cloud_obj.data.vertices)}: sectioning the file")
            return src
        if log is not None:
            what = "the display proxy's" if proxy else "the mesh's"
            log.warning(f"source file {full} not found: sectioning {what} points")
    elif log is not None and proxy:
        log.warning(f"Use Source File is off: sectioning the display proxy "
                    f"({len(cloud_obj.data.vertices)} of {proxy} points)")
    if len(cloud_obj.data.vertices) == 0:
        raise XSectionError(f"cloud '{cloud_obj.name}' has no points")
    return MemorySource(cloud_mod.cloud_from_object(cloud_obj))


def output_dir(plane_obj, directory: str = "", log: Optional[Log] = None) -> str:
    """The folder the section files go into: ``directory``, the plane's *Output Folder*, else
    ``<output root>/<plane>`` (:func:`.util.output_root`: ``xsection/`` next to the saved .blend,
    ``$XSECTION_OUTPUT`` or ``~/xsection`` while it is unsaved)."""
    d = directory or plane_obj.xsection.section.directory
    if d:
        return abspath(d)
    root = output_root()
    if not bpy.data.filepath and log is not None:
        log.warning(f"the .blend is not saved: files go to {root} (save it, set the plane's Output Folder "
                    f"or ${OUTPUT_ENV})")
    return os.path.join(root, safe_name(plane_obj.name))


def ensure_section_camera(plane_obj):
    s = plane_obj.xsection.section
    cam = s.camera
    if cam is None or cam.type != 'CAMERA' or cam.name not in bpy.data.objects:
        cam = cam_mod.ensure_camera(CAMERA_PREFIX + plane_obj.name,
                                    collection_of(plane_obj, bpy.context.scene), parent=plane_obj)
        s.camera = cam
    return cam


def _world_chunks(src: CloudSource, cloud_obj):
    for _, x, y, z in src.chunks():
        xyz = np.empty((len(x), 3), dtype=np.float64)
        xyz[:, 0], xyz[:, 1], xyz[:, 2] = x, y, z
        yield coords.file_to_world(cloud_obj, xyz)


def camera_projector(src: CloudSource, cloud_obj, cam_obj, method: str = 'CAMERA') -> Projector:
    """The raw raster through the section camera, fitted to the slab's frame and thickness
    (see the module docstring): a :data:`~xsection_addon.core.section.pipeline.Projector`."""
    if method not in ('CAMERA', 'RENDER'):
        raise XSectionError(f"unknown raster method '{method}' (use CORE, CAMERA or RENDER)")

    def project(slab: Slab, frame, thickness: float) -> Projection:
        cam_mod.fit_section_camera(cam_obj, slab.plane, frame, thickness, cloud_obj)
        bpy.context.view_layer.update()
        w, h, p = frame.width, frame.height, frame.pixel
        if method == 'CAMERA':
            raw, ndc, col, row = cam_mod.projection_raster(cam_obj, w, h, _world_chunks(src, cloud_obj))
            # plane coordinates of the points, back from the camera's normalised device coordinates
            # (orthographic: x, y linear over the frame; z from +t/2 at clip_start to -t/2 at clip_end)
            u = frame.u0 + (ndc[:, 0] + 1.0) * 0.5 * w * p
            v = frame.v0 - (1.0 - ndc[:, 1]) * 0.5 * h * p
            d = (-ndc[:, 2] * thickness / 2.0).astype(np.float32)
            proj = Projection(raw, u, v, d, col, row, label="camera-projection")
        else:
            near = select_points(src, slab.plane, -thickness / 2 - p, thickness / 2 + p)
            local = src.local_xyz(near.index).astype(np.float64) + (src.shift - coords.shift_of(cloud_obj))
            raw = cam_mod.render_raster(cloud_obj, cam_obj, w, h, p, local_points=local)
            # the rendered slab points, for the sub-pixel and oblique-surface stages
            col, row, inside = frame.pixel_of(slab.u, slab.v)
            proj = Projection(raw, slab.u[inside], slab.v[inside], slab.d[inside], col[inside], row[inside],
                              label="workbench-render")
        if not raw.any():
            raise XSectionError("no slab points fall inside the section camera's view")
        return proj
    return project


def camera_section(src: CloudSource, plane: Plane, params: SectionParams, cloud_obj, cam_obj,
                   method: str = 'CAMERA', progress=None) -> SectionResult:
    """A section whose raw raster comes through the section camera (see module docstring):
    the core's one orchestration with the camera as its projector (no context fill)."""
    return section(SectionRequest(src, plane, params, projector=camera_projector(src, cloud_obj, cam_obj, method),
                                  context_fill=False, progress=progress))


# -- the textured section in the scene ----------------------------------------------------------
def _section_material(name: str, image, color_hex: str, emit: bool = False):
    """An image material: a diffuse surface (the poché), or with ``emit`` the image's own
    colours unlit (Emission, transparent where the image is; Cycles / EEVEE; Workbench
    shows the texture either way)."""
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
    nt = node_tree(mat)
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (400, 0)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.location = (-300, 0)
    tex.image = image
    tex.interpolation = 'Closest'
    tex.extension = 'CLIP'
    if emit:
        em = nt.nodes.new("ShaderNodeEmission")
        em.location = (0, -100)
        em.inputs["Strength"].default_value = 1.0
        tr = nt.nodes.new("ShaderNodeBsdfTransparent")
        tr.location = (0, 100)
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.location = (200, 0)
        nt.links.new(tex.outputs["Color"], em.inputs["Color"])
        nt.links.new(tex.outputs["Alpha"], mix.inputs["Fac"])
        nt.links.new(tr.outputs[0], mix.inputs[1])
        nt.links.new(em.outputs[0], mix.inputs[2])
        nt.links.new(mix.outputs[0], out.inputs["Surface"])
    else:
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.location = (100, 0)
        nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        nt.links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
        nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
        bsdf.inputs["Roughness"].default_value = 1.0
        if "Specular IOR Level" in bsdf.inputs:
            bsdf.inputs["Specular IOR Level"].default_value = 0.0
    nt.nodes.active = tex
    c = color_hex.lstrip("#")
    from .util import srgb_to_linear
    lin = srgb_to_linear([int(c[i:i + 2], 16) / 255 for i in (0, 2, 4)])
    mat.diffuse_color = (*map(float, lin), 1.0)
    for attr, val in (("blend_method", 'CLIP'), ("surface_render_method", 'DITHERED')):
        try:
            setattr(mat, attr, val)
        except (AttributeError, TypeError):  # pragma: no cover - API differences
            pass
    return mat


def frame_quad(name: str, plane_obj, cloud_obj, plane: Plane, frame, offset: float = 0.0):
    """A mesh quad covering ``frame`` on ``plane`` (file coordinates), ``offset``
    metres along the normal, in ``plane_obj``'s local space; UVs (0, 0)..(1, 1)
    with image row 0 at the top (v = 1)."""
    corners = coords.frame_corners_world(plane.shifted(offset) if offset else plane, frame, cloud_obj)
    inv = np.linalg.inv(coords.matrix_np(plane_obj.matrix_world))
    local = corners @ inv[:3, :3].T + inv[:3, 3]                        # TL TR BR BL
    bl, br, tr, tl = local[3], local[2], local[1], local[0]
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(bl), tuple(br), tuple(tr), tuple(tl)], [], [(0, 1, 2, 3)])
    uv = me.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    me.update()
    return me


def load_image(name: str, png_path: str, pack: bool = False):
    image = bpy.data.images.load(png_path, check_existing=False)
    image.name = name
    image.alpha_mode = 'STRAIGHT'
    if bpy.data.filepath:
        try:
            image.filepath = bpy.path.relpath(png_path)
        except ValueError:  # pragma: no cover - other drive on Windows
            pass
    if pack:
        image.pack()
    return image


def image_from_rgba(name: str, rgba: np.ndarray):
    """A packed Blender image from (H, W, 4) uint8 sRGB (row 0 at the top)."""
    h, w = rgba.shape[:2]
    image = bpy.data.images.new(name, w, h, alpha=True)
    px = np.ascontiguousarray(rgba[::-1], dtype=np.float32).reshape(-1) * np.float32(1 / 255)
    image.pixels.foreach_set(px)
    image.alpha_mode = 'STRAIGHT'
    image.pack()
    return image


def image_object(name: str, plane_obj, cloud_obj, plane: Plane, frame, image, role: str,
                 color_hex: str = "#1e1e1e", offset: float = 0.0, collection=None, emit: bool = False):
    """A textured quad (see :func:`frame_quad`) showing ``image``, parented to ``plane_obj``
    (``emit``: the image's colours unlit, see :func:`_section_material`)."""
    me = frame_quad(name, plane_obj, cloud_obj, plane, frame, offset)
    mat = _section_material(name, image, color_hex, emit)
    me.materials.append(mat)
    obj = bpy.data.objects.new(name, me)
    (collection or collection_of(plane_obj, bpy.context.scene)).objects.link(obj)
    obj.parent = plane_obj
    obj.matrix_parent_inverse.identity()
    obj.xsection.role = role
    return obj


# -- the clutter class on and off ---------------------------------------------------------------
#: the object's own image (section.png) and, while its clutter is hidden, the copy shown
FULL_IMAGE_KEY, HIDDEN_IMAGE_KEY = "xsection_image", "xsection_image_no_clutter"
NO_CLUTTER = " (no clutter)"


def _textures(obj) -> list:
    mats = [m for m in getattr(obj.data, "materials", []) if m is not None and m.node_tree is not None]
    return [nd for m in mats for nd in m.node_tree.nodes if nd.type == 'TEX_IMAGE']


def _own_images(obj) -> list:
    """The images an image quad uses: its textures' and the two it keeps (see :func:`set_show_clutter`)."""
    imgs = [nd.image for nd in _textures(obj) if nd.image is not None] if obj.data is not None else []
    for key in (FULL_IMAGE_KEY, HIDDEN_IMAGE_KEY):
        im = obj.get(key)
        if isinstance(im, bpy.types.Image) and im not in imgs:
            imgs.append(im)
    return imgs


def without_clutter(rgba: np.ndarray, folder: str, poche_hex: str) -> np.ndarray:
    """(H, W, 4) uint8 RGBA of a section image (row 0 at the top) with its clutter class
    transparent: the clutter of the section folder (``core.io.export.read_clutter``), or
    where the folder cannot be read every pixel not of the poché colour ``poche_hex``."""
    from ..core.io.export import read_clutter
    clutter = read_clutter(folder) if folder else None
    if clutter is None or clutter.shape != rgba.shape[:2]:
        c = poche_hex.lstrip("#")
        poche = np.array([int(c[i:i + 2], 16) for i in (0, 2, 4)], np.int16)
        clutter = (rgba[:, :, 3] > 0) & np.any(np.abs(rgba[:, :, :3].astype(np.int16) - poche) > 1, axis=2)
    out = rgba.copy()
    out[clutter > 0] = 0
    return out


def image_rgba(image) -> np.ndarray:
    """(H, W, 4) uint8 of a byte image's pixels, row 0 at the top (as the PNG)."""
    w, h = image.size
    px = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(px)
    return np.rint(px.reshape(h, w, 4)[::-1] * 255).astype(np.uint8)


def set_show_clutter(obj, show: bool) -> bool:
    """Show or hide the clutter class on an image quad made from ``section.png`` (a section or a
    series section) at once: its textures get back ``section.png`` (kept as
    ``obj["xsection_image"]``), or a packed copy without the clutter pixels, made once and
    kept (``obj["xsection_image_no_clutter"]``).  False when ``obj`` is no such quad."""
    if obj is None or obj.data is None or obj.xsection.role not in ('SECTION', 'SERIES'):
        return False
    tex = _textures(obj)
    full = obj.get(FULL_IMAGE_KEY)
    if not isinstance(full, bpy.types.Image):
        full = next((nd.image for nd in tex if nd.image is not None), None)
        if full is None:
            return False
        obj[FULL_IMAGE_KEY] = full
    want = full
    if not show:
        want = obj.get(HIDDEN_IMAGE_KEY)
        if not isinstance(want, bpy.types.Image) or tuple(want.size) != tuple(full.size):
            folder = os.path.dirname(str(obj.get("xsection_section_json", "")))
            rgba = None
            png = os.path.join(folder, "section.png") if folder else ""
            if png and os.path.isfile(png):
                from ..core.io.export import read_image
                bgra = read_image(png)
                if bgra is not None and bgra.ndim == 3 and bgra.shape[2] == 4 and \
                        bgra.shape[1::-1] == tuple(full.size):
                    rgba = bgra[:, :, [2, 1, 0, 3]]
            if rgba is None:                       # the folder is gone: the image's own pixels
                if 0 in tuple(full.size):          # ... and the image with it (not packed): nothing to show
                    return False
                rgba = image_rgba(full)
            want = image_from_rgba(full.name + NO_CLUTTER,
                                   without_clutter(rgba, folder, str(obj.get("xsection_color", "#1e1e1e"))))
            obj[HIDDEN_IMAGE_KEY] = want
    for nd in tex:
        if nd.image != want:
            nd.image = want
    return True


def apply_show_clutter(plane_obj) -> int:
    """The plane's *Show Clutter* on its section and its series sections; how many were set."""
    show = bool(plane_obj.xsection.section.show_clutter)
    objs = [plane_obj.xsection.section.section_object] + [o for o in plane_obj.children
                                                          if o.xsection.role == 'SERIES']
    done = 0
    for obj in dict.fromkeys(o for o in objs if o is not None):
        done += set_show_clutter(obj, show)
    return done


def remove_with_data(obj) -> None:
    """Remove an object with its mesh/curve, materials and images when nothing else uses them."""
    if obj is None or obj.name not in bpy.data.objects:
        return
    data = obj.data
    mats = [m for m in getattr(data, "materials", []) if m is not None] if data is not None else []
    imgs = _own_images(obj)
    bpy.data.objects.remove(obj, do_unlink=True)
    if data is not None and data.users == 0:
        if isinstance(data, bpy.types.Mesh):
            bpy.data.meshes.remove(data)
        elif isinstance(data, bpy.types.Curve):
            bpy.data.curves.remove(data)
    for m in mats:
        if m.users == 0:
            bpy.data.materials.remove(m)
    for im in imgs:
        if im.users == 0:
            bpy.data.images.remove(im)


def place_section(plane_obj, cloud_obj, result: SectionResult, png_path: str, pack: bool = False):
    """The textured section quad at the cut, parented to the plane object."""
    name = SECTION_PREFIX + plane_obj.name
    s = plane_obj.xsection.section
    old = s.section_object
    image = load_image(name, png_path, pack)
    obj = image_object(name + " (new)", plane_obj, cloud_obj, result.plane, result.frame, image, 'SECTION',
                       result.params.get("color", "#1e1e1e"))
    obj["xsection_section_json"] = os.path.join(os.path.dirname(png_path), "section.json")
    obj["xsection_color"] = str(result.params.get("color", "#1e1e1e"))
    obj[FULL_IMAGE_KEY] = image
    set_show_clutter(obj, s.show_clutter)
    swap_in(old, obj, name)
    s.section_object = obj
    return obj


def swap_in(old, new, name: str) -> None:
    """Replace ``old`` (may be None) by ``new`` (built completely first) and give ``new``,
    its data, material and image the name ``name``."""
    if old is not None and old.name in bpy.data.objects and old != new:
        remove_with_data(old)
    ids = [new, new.data] + [m for m in getattr(new.data, "materials", []) if m is not None]
    for idb in ids:
        idb.name = name
    hidden = new.get(HIDDEN_IMAGE_KEY)
    for im in _own_images(new):
        im.name = name + NO_CLUTTER if im == hidden else name


_CAMERA_FIELDS = ("type", "sensor_fit", "ortho_scale", "shift_x", "shift_y", "clip_start", "clip_end")


def _camera_state(cam):
    return cam.matrix_world.copy(), {k: getattr(cam.data, k) for k in _CAMERA_FIELDS}


def _restore_camera(cam, state) -> None:
    try:
        cam.matrix_world = state[0]
        for k, v in state[1].items():
            setattr(cam.data, k, v)
    except ReferenceError:  # removed with the failed transaction
        pass


def _learnt(src) -> list:
    """What an open source already holds for its next slab query."""
    out = []
    idx = getattr(src, "_index", None) if getattr(src, "_index_checked", False) else None
    if idx is not None:
        out.append(f"its spatial index ({len(idx.cells)} cells)")
    b = getattr(src, "_bounds_cache", None)
    if b is not None and b.known.any():
        out.append(f"its chunk bounds ({len(b)} chunks)")
    return out


def _family(plane: Plane, params: SectionParams) -> tuple:
    return (tuple(np.round(plane.normal, 9)), tuple(np.round(plane.u, 9)), tuple(np.round(plane.v, 9)),
            float(params.pixel), float(params.margin), bool(params.auto))


def _core_section(plane_obj, src, plane: Plane, params: SectionParams, reused: list, progress):
    """The core's section; a plane moved along its normal (same family, same pixel) keeps the
    previous frame when the new slab fills it snugly (same image size and registration,
    drawings that stack), else gets its own."""
    key = (plane_obj.name, plane_obj.as_pointer())
    fam = _family(plane, params)
    prev = _LAST.get(key)
    result = None
    if params.frame is None and prev is not None and prev[0] == fam and prev[2] == src.path:
        f = prev[1]
        trial = SectionParams(**{**params.as_dict(), "frame": [f.u0, f.v1, f.u1, f.v0]})
        try:
            result = run_section(src, plane, trial, progress=progress)
        except XSectionError:              # e.g. the slab moved out of the old frame: a fresh one
            result = None
    if result is not None:
        f = prev[1]
        raw = result.stages["raw"]
        rows, cols = np.flatnonzero(raw.any(axis=1)), np.flatnonzero(raw.any(axis=0))
        pad = 2 * (params.k * params.depth + 3)
        snug = (len(rows) and result.stats.get("points_outside_frame", 0) <= 0.004 * result.slab_points
                and rows[-1] - rows[0] + pad >= 0.8 * f.height and cols[-1] - cols[0] + pad >= 0.8 * f.width)
        if snug:
            result.params["frame"] = None
            reused.append(f"the frame ({f.width}x{f.height} px)")
        else:
            result = None
    if result is None:
        result = run_section(src, plane, params, progress=progress)
    _LAST[key] = (fam, result.frame, src.path)
    return result


def run(context, plane_obj, method: Optional[str] = None, directory: str = "",
        pack: Optional[bool] = None, show_cut: Optional[bool] = None, stages: bool = True,
        log: Optional[Log] = None, progress=None, params: Optional[SectionParams] = None) -> Outcome:
    """Section a plane object's cloud; see the module docstring (:func:`section_job`, run now).

    ``params`` overrides the plane's settings (headless use: every core
    parameter, including the ones the panel has no field for).
    """
    job = section_job(context, plane_obj, method, directory, pack, show_cut, stages, log, params)
    job.listener = progress
    return job.run()


def section_job(context, plane_obj, method: Optional[str] = None, directory: str = "",
                pack: Optional[bool] = None, show_cut: Optional[bool] = None, stages: bool = True,
                log: Optional[Log] = None, params: Optional[SectionParams] = None) -> Job:
    """The section as a :class:`~.util.Job`: the core section and its files in the compute
    part (``CORE``; the camera rasters need bpy and run in the apply part), the camera, the
    textured section and the display in the apply part."""
    log = log or Log()
    cloud_obj = plane_cloud(plane_obj)
    s = plane_obj.xsection.section
    method = method or s.method
    pack = s.pack_image if pack is None else pack
    show_cut = s.show_cut if show_cut is None else show_cut
    plane = coords.plane_from_object(plane_obj, cloud_obj)
    params = s.to_params() if params is None else SectionParams(**params.as_dict())
    reused: list = []
    src = source_for(cloud_obj, log, reused)
    if reused:
        reused += _learnt(src)
    used = describe_source(cloud_obj, src)
    out = output_dir(plane_obj, directory, log)

    def compute(progress):
        if method != 'CORE':
            return None
        result = _core_section(plane_obj, src, plane, params, reused, lambda f, m: progress(0.9 * f, m))
        result.source.update(used)
        return result, write_section(result, out, stages=stages)

    def apply(computed):
        cam = ensure_section_camera(plane_obj)
        saved = _camera_state(cam)
        try:
            if computed is None:             # through the section camera: bpy, on this thread
                result = camera_section(src, plane, params, cloud_obj, cam, method)
                result.source.update(used)
                files = write_section(result, out, stages=stages)
            else:
                result, files = computed
            cam_mod.fit_section_camera(cam, result.plane, result.frame,
                                       float(result.params["thickness"]), cloud_obj)
            obj = place_section(plane_obj, cloud_obj, result, files["section.png"], pack)
        except BaseException:
            _restore_camera(cam, saved)
            raise
        for w in result.warnings:
            log.warning(w)
        s.last_output = out
        s.last_source = source_label(used)
        if show_cut:
            c = cloud_obj.xsection.cloud
            c.plane = plane_obj
            c.display_mode = 'BEHIND'
        f = result.frame
        log.info(f"section {plane_obj.name}: {f.width}x{f.height} px at {f.pixel:g} m, "
                 f"{result.slab_points} slab points, {result.stats['section_area_m2']:.2f} m² filled, "
                 f"K={result.params['k']} n={result.params['depth']} t={result.params['thickness']:g} "
                 f"from the {source_label(used)} -> {out}")
        if reused:
            log.info("reused " + ", ".join(reused))
        return Outcome(result, files, obj, out)

    return Job(f"Section {plane_obj.name}", compute, apply, threaded=(method == 'CORE'))
