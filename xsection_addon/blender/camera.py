"""The section camera: Blender's camera view frames exactly what gets sectioned.

:func:`fit_section_camera` makes an orthographic camera look along the
plane's -n from the +n side, centred on a core
:class:`~xsection_addon.core.section.raster.Frame`: ``ortho_scale`` = frame width in
metres (sensor fit horizontal), resolution = raster width x height, no
shift, and the clip range = the slab (``clip_start`` = standoff - t/2 ...
``clip_end`` = standoff + t/2 from a camera ``standoff`` metres in front of
the plane).

Two rasters through that camera:

* :func:`projection_raster` projects points with the camera's own matrices
  (``calc_matrix_camera`` and ``matrix_world``): exact, fast, no GPU.
* :func:`render_raster` is the thesis's way: renders the slab with Workbench
  (flat, white on black, no anti-aliasing, clipping = slab) and thresholds
  the image.
"""
from __future__ import annotations

import os
import tempfile
from typing import Iterable, Optional

import bpy
import numpy as np

from ..core.errors import XSectionError
from ..core.section.plane import Plane
from ..core.section.raster import Frame
from . import coords, nodes
from .util import output_root

#: the camera sits this far in front of the slab's near face (metres)
STANDOFF = 1.0
#: Blender's largest render resolution
MAX_RESOLUTION = 65536


def ensure_camera(name: str, collection, parent=None):
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != 'CAMERA':
        cam = bpy.data.cameras.new(name)
        obj = bpy.data.objects.new(name, cam)
        collection.objects.link(obj)
    if parent is not None and obj.parent != parent:
        obj.parent = parent
        obj.matrix_parent_inverse.identity()
    return obj


def section_camera_matrix(plane: Plane, frame: Frame, cloud_obj, distance: float) -> np.ndarray:
    """World matrix of a camera on the frame's centre line, ``distance`` in front of the plane."""
    uc = frame.u0 + frame.width * frame.pixel / 2.0
    vc = frame.v0 - frame.height * frame.pixel / 2.0
    centre = coords.file_to_world(cloud_obj, plane.world(uc, vc, distance)[None])[0]
    u, v, n = coords.plane_world_axes(plane, cloud_obj)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n, centre
    return m


def fit_section_camera(cam_obj, plane: Plane, frame: Frame, thickness: float, cloud_obj,
                       scene=None, standoff: float = STANDOFF) -> None:
    """Fit an orthographic camera to a frame and slab (see module docstring)."""
    if frame.width > MAX_RESOLUTION or frame.height > MAX_RESOLUTION:
        raise XSectionError(f"the raster ({frame.width} x {frame.height}) is larger than Blender's "
                            f"largest render ({MAX_RESOLUTION} px a side); use a larger pixel size")
    h = thickness / 2.0
    cam = cam_obj.data
    cam.type = 'ORTHO'
    cam.sensor_fit = 'HORIZONTAL'
    cam.ortho_scale = frame.width * frame.pixel
    cam.shift_x = cam.shift_y = 0.0
    cam.clip_start = standoff
    cam.clip_end = standoff + thickness
    cam["xsection_resolution"] = [int(frame.width), int(frame.height)]
    cam["xsection_frame"] = [float(frame.u0), float(frame.v0), float(frame.pixel)]
    cam_obj.matrix_world = coords.matrix_bl(section_camera_matrix(plane, frame, cloud_obj, h + standoff))
    if scene is not None:
        set_render_size(scene, frame.width, frame.height)


def set_render_size(scene, width: int, height: int) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y = int(width), int(height)
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0


def camera_matrices(cam_obj, width: int, height: int, depsgraph=None) -> np.ndarray:
    """The 4x4 world-to-clip matrix of a camera at ``width`` x ``height`` pixels."""
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    proj = coords.matrix_np(cam_obj.calc_matrix_camera(dg, x=int(width), y=int(height),
                                                       scale_x=1.0, scale_y=1.0))
    view = np.linalg.inv(coords.matrix_np(cam_obj.matrix_world))
    return proj @ view


def project_points(pv: np.ndarray, world: np.ndarray, width: int, height: int):
    """Pixel (col, row), in-view mask and NDC (x, y) of world points under ``pv``."""
    w = np.asarray(world, dtype=np.float64)
    clip = w @ pv[:3, :3].T + pv[:3, 3]
    wc = w @ pv[3, :3] + pv[3, 3]
    ndc = clip / wc[:, None]
    col = np.floor((ndc[:, 0] + 1.0) * 0.5 * width)
    row = np.floor((1.0 - ndc[:, 1]) * 0.5 * height)
    inside = ((ndc[:, 2] >= -1.0) & (ndc[:, 2] <= 1.0) & (col >= 0) & (col < width)
              & (row >= 0) & (row < height))
    return col.astype(np.int64), row.astype(np.int64), inside, ndc


def projection_raster(cam_obj, width: int, height: int, chunks: Iterable[np.ndarray], depsgraph=None):
    """Raw 0/255 raster of world points seen by the camera inside its clip range.

    ``chunks`` yields (N, 3) float64 world coordinates.  Returns
    ``(raw, ndc, col, row)``: the raster and, for the points that marked it,
    their (N, 3) normalised device coordinates and pixels (for the core's
    sub-pixel and oblique-surface stages).
    """
    pv = camera_matrices(cam_obj, width, height, depsgraph)
    raw = np.zeros((height, width), dtype=np.uint8)
    flat = raw.reshape(-1)
    ndcs, cols, rows = [], [], []
    for world in chunks:
        col, row, inside, ndc = project_points(pv, world, width, height)
        flat[row[inside] * width + col[inside]] = 255
        ndcs.append(ndc[inside])
        cols.append(col[inside])
        rows.append(row[inside])
    if not ndcs:
        return raw, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return raw, np.concatenate(ndcs), np.concatenate(cols), np.concatenate(rows)


def render_raster(cloud_obj, cam_obj, width: int, height: int, size: float,
                  local_points: Optional[np.ndarray] = None) -> np.ndarray:
    """Raw 0/255 raster from a Workbench render of the cloud through the camera.

    Renders in a temporary scene holding only the points and the camera:
    each point a camera-facing square of side ``size`` (one pixel: the
    thesis's point size 1.0, see :func:`.nodes.raster_group`), flat white
    on black, anti-aliasing off, Standard view transform, the camera's clip
    range cutting the slab.  ``local_points`` (cloud-local coordinates)
    replaces the cloud's own vertices, e.g. only the points near the slab,
    which keeps software GL fast.
    """
    made = []
    scene = bpy.data.scenes.new("XS Raster")
    made.append(("scenes", scene))
    try:
        if local_points is not None:
            me = bpy.data.meshes.new("XS Raster Points")
            made.append(("meshes", me))
            me.vertices.add(len(local_points))
            if len(local_points):
                me.attributes["position"].data.foreach_set(
                    "vector", np.ascontiguousarray(local_points, np.float32).reshape(-1))
        else:
            me = cloud_obj.data
        obj = bpy.data.objects.new("XS Raster Points", me)
        made.insert(0, ("objects", obj))
        obj.matrix_world = cloud_obj.matrix_world.copy()
        scene.collection.objects.link(obj)
        # an unparented copy: the section camera's parent (the plane) is not in this scene
        cam = bpy.data.objects.new("XS Raster Camera", cam_obj.data)
        made.insert(0, ("objects", cam))
        cam.matrix_world = cam_obj.matrix_world.copy()
        scene.collection.objects.link(cam)
        scene.camera = cam
        mod = obj.modifiers.new("points", 'NODES')
        mod.node_group = nodes.raster_group()
        ids = nodes._identifiers(mod.node_group)
        nodes.set_modifier_input(mod, ids["Size"], float(size))
        nodes.set_modifier_input(mod, ids["Camera"], cam)
        world = bpy.data.worlds.new("XS Raster World")
        made.append(("worlds", world))
        world.color = (0.0, 0.0, 0.0)
        scene.world = world
        r = scene.render
        r.engine = 'BLENDER_WORKBENCH'
        set_render_size(scene, width, height)
        r.film_transparent = False
        r.dither_intensity = 0.0
        r.use_compositing = False
        r.use_sequencer = False
        r.image_settings.file_format = 'PNG'
        r.image_settings.color_mode = 'BW'
        r.image_settings.color_depth = '8'
        scene.display.render_aa = 'OFF'
        sh = scene.display.shading
        sh.light = 'FLAT'
        sh.color_type = 'SINGLE'
        sh.single_color = (1.0, 1.0, 1.0)
        sh.show_cavity = sh.show_shadows = sh.show_object_outline = False
        sh.show_specular_highlight = False
        sh.show_xray = False
        vs = scene.view_settings
        vs.view_transform = 'Standard'
        vs.look = 'None'
        vs.exposure, vs.gamma = 0.0, 1.0
        root = output_root()                   # a transient file, removed below
        os.makedirs(root, exist_ok=True)
        fd, path = tempfile.mkstemp(prefix=".xsection_raster_", suffix=".png", dir=root)
        os.close(fd)
        try:
            r.filepath = path
            bpy.ops.render.render(write_still=True, scene=scene.name)
            import cv2
            img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        finally:
            os.remove(path)
        if img is None or img.shape != (height, width):
            raise XSectionError("the Workbench raster render produced no image")
        return np.where(img > 127, 255, 0).astype(np.uint8)
    finally:
        for kind, idb in made:
            getattr(bpy.data, kind).remove(idb)
        nodes.remove_group_if_unused(bpy.data.node_groups.get(nodes.RASTER_GROUP))
