"""The scene-level API behind the operators (and the headless entry points).

Every function takes the context (or objects) and plain values, raises
:class:`~xsection_addon.core.errors.XSectionError` with a one-line message
for anything the user can fix, and writes its messages into a
:class:`~.util.Log` for the operator to replay.  The operators in
:mod:`.operators` only gather settings, call these inside
:func:`~.util.transaction` and report.

Headless use (see docs/scripting.md)::

    from xsection_addon.blender import scene
    scene.render_demo("ruin.ply", ["z=1.0", "y=2.0"], "out/ruin.png")

:func:`render_demo` registers the add-on if needed, builds the scene in an
empty file, sections, renders and unregisters again before returning.
"""
from __future__ import annotations

import contextlib
import os
import time
from typing import List, Optional, Sequence, Union

import bpy
import numpy as np

from ..core.cloud import PointCloud
from ..core.errors import XSectionError
from ..core.io.readers import open_cloud
from ..core.section.params import SectionParams
from ..core.section.plane import AXIS_NAMES, Plane, parse_plane
from ..core.section.raster import make_frame
from . import camera as cam_mod
from . import cloud as cloud_mod
from . import coords, nodes, orient
from . import extent as extent_mod
from . import render as render_mod
from . import section as section_mod
from .props import PLANE_CHILD_ROLES
from .util import Log, abspath, collection_of

VIEWS = {"TOP": "z", "FRONT": "y", "SIDE": "x"}
#: world axes of the axis views (top, front, side): columns u, v, n
_VIEW_AXES = {
    "TOP": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "FRONT": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "SIDE": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
}


# -- finding things ---------------------------------------------------------------------------
def find_cloud(context, name: str = ""):
    """A cloud object by name, else the active object's cloud."""
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise XSectionError(f"no object named '{name}'")
    else:
        obj = context.active_object
    if obj is not None:
        role = obj.xsection.role
        if role == 'CLOUD':
            return obj
        if role == 'PLANE' and obj.xsection.section.cloud is not None:
            return obj.xsection.section.cloud
        if role in PLANE_CHILD_ROLES and obj.parent is not None and obj.parent.xsection.role == 'PLANE':
            return obj.parent.xsection.section.cloud
    if not name:
        clouds = [o for o in context.scene.objects if o.xsection.role == 'CLOUD']
        if len(clouds) == 1:
            return clouds[0]
    raise XSectionError("no point cloud: import one (File > Import > Point Cloud) or select it")


def find_plane(context, name: str = "", create: bool = False):
    """A section plane by name, else the active one, else the active cloud's."""
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.xsection.role != 'PLANE':
            raise XSectionError(f"no section plane named '{name}'")
        return obj
    obj = context.active_object
    if obj is not None:
        if obj.xsection.role == 'PLANE':
            return obj
        if (obj.xsection.role in PLANE_CHILD_ROLES and obj.parent is not None
                and obj.parent.xsection.role == 'PLANE'):
            return obj.parent
        if obj.xsection.role == 'CLOUD' and obj.xsection.cloud.plane is not None:
            return obj.xsection.cloud.plane
    planes = [o for o in context.scene.objects if o.xsection.role == 'PLANE']
    if len(planes) == 1:
        return planes[0]
    if create:
        return add_section_plane(context, find_cloud(context), "TOP")
    raise XSectionError("no section plane: add one (Section tab > Add Section Plane) or select it")


def _select_only(context, obj) -> None:
    for o in context.view_layer.objects:
        if o.select_get():
            o.select_set(False)
    try:
        obj.select_set(True)
        context.view_layer.objects.active = obj
    except RuntimeError:  # not in this view layer
        pass


# -- import ---------------------------------------------------------------------------------------
#: default display limit of an import: above it a random proxy is shown (sections use the file)
MAX_DISPLAY_POINTS = 3_000_000


def _memory_mapped(src) -> bool:
    """Sources whose coordinates are memory-mapped columns (PLY): the fast import path."""
    from ..core.io.index import IndexedSource
    from ..core.io.readers.stream import StreamSource
    return not isinstance(src, (StreamSource, IndexedSource))


def read_points(src) -> PointCloud:
    """All points of ``src`` without faces, reading the file once.

    Streamed formats (LAS/LAZ/COPC, E57, text, ``.xsidx``) are decoded in one
    pass by ``src.load()``.  Memory-mapped PLY keeps its fast path:
    ``CloudSource.load`` checks finiteness row by row (about 0.1 s on 5 M
    points) and triangulates faces the points-only import does not use, so one
    flat ``isfinite(...).all()`` decides whether that check is needed at all.
    """
    if not _memory_mapped(src):
        cloud = src.load()
        cloud.faces = None
        return cloud
    xyz = src.local_xyz()
    if not np.isfinite(xyz.reshape(-1)).all():
        cloud = src.load()
        cloud.faces = None
        return cloud
    attrs = {name: src.attribute(name) for name in src.attribute_names()}
    return PointCloud(xyz=xyz, shift=src.shift, attributes=attrs, source=src.path)


def import_cloud(context, filepath: str, radius: float = 0.0, display_ratio: float = 1.0,
                 auto_orient: bool = False, translate_to_origin: bool = False,
                 log: Optional[Log] = None, progress=None, max_points: int = MAX_DISPLAY_POINTS,
                 seed: int = 0):
    """A cloud object from a point file; returns the object (:func:`import_job`, run now).

    A file with more than ``max_points`` points (0: no limit) comes in as a
    *display proxy*: a uniform random subsample of ``max_points`` points
    (``core.io.index.proxy_points``), with each vertex's position in the file in
    the INT attribute ``xs_source_index`` and the file's point count in
    ``obj["xsection_proxy_of"]``.  Sections are computed from the file at
    full resolution (*Use Source File*).
    """
    job = import_job(context, [filepath], radius, display_ratio, auto_orient, translate_to_origin, log,
                     max_points, seed)
    job.listener = progress
    return job.run()[0]


def import_job(context, filepaths: Sequence[str], radius: float = 0.0, display_ratio: float = 1.0,
               auto_orient: bool = False, translate_to_origin: bool = False, log: Optional[Log] = None,
               max_points: int = MAX_DISPLAY_POINTS, seed: int = 0):
    """The import of one or more files as a :class:`~.util.Job`: reading the files in the
    compute part, the cloud objects (mesh, modifier, material, orientation) in the apply
    part; returns the objects."""
    from .util import Job
    log = log or Log()
    if max_points < 0:
        raise XSectionError(f"max display points must be >= 0 (0: no limit), got {max_points}")
    paths = [abspath(p) for p in filepaths]

    def compute(progress):
        read = []
        for i, path in enumerate(paths):
            at = i / len(paths)
            progress(at, f"reading {os.path.basename(path)}")
            t0 = time.perf_counter()
            src = open_cloud(path)
            total = int(src.count)
            index = None
            if max_points and total > max_points:
                from ..core.io.index import proxy_points
                cloud, index = proxy_points(src, int(max_points), seed=int(seed))
            else:
                cloud = read_points(src)
            if len(cloud) == 0:
                raise XSectionError(f"{os.path.basename(path)} holds no points")
            read.append((path, src, total, cloud, index, time.perf_counter() - t0))
            progress((i + 1) / len(paths), f"read {os.path.basename(path)}")
        return read

    def apply(read):              # bpy.context: the caller's context may be gone after a modal run
        return [_cloud_object(bpy.context, *r, radius, display_ratio, auto_orient, translate_to_origin, log,
                              max_points) for r in read]

    return Job("Import " + ", ".join(os.path.basename(p) for p in paths), compute, apply)


def _cloud_object(context, path, src, total, cloud, index, seconds, radius, display_ratio, auto_orient,
                  translate_to_origin, log, max_points):
    t0 = time.perf_counter()
    name = os.path.splitext(os.path.basename(path))[0] or "cloud"
    me = cloud_mod.build_mesh(name, cloud)
    obj = bpy.data.objects.new(name, me)
    coll = getattr(context, "collection", None) or context.scene.collection
    coll.objects.link(obj)
    coords.set_shift(obj, cloud.shift)
    obj[coords.SOURCE_KEY] = path
    if index is not None:
        obj[coords.PROXY_KEY] = float(total)
        if total < 2 ** 31:
            cloud_mod.set_int_attribute(me, cloud_mod.SOURCE_INDEX_ATTR, index)
    obj.xsection.role = 'CLOUD'
    r = float(radius) if radius > 0 else cloud_mod.auto_radius(cloud.xyz)
    nodes.ensure_modifier(obj, r)
    c = obj.xsection.cloud
    c.point_radius = r
    c.display_ratio = display_ratio
    if len(cloud) > cloud_mod.SOLID_COLOURS_MAX:  # the palette split would slow every preview update
        c["solid_colors"] = False                # (item access: no update callback, nothing to redo)
        log.info(f"Solid Colours is off for {len(cloud):,} points (on, Solid shading shows the colours "
                 f"through a 48-colour palette at about 0.3 s per preview update per million points)")
    else:
        nodes.apply_display(obj)             # the palette: colours in Solid shading too
    nodes.set_inputs(obj, Palette=bool(c.solid_colors))
    _select_only(context, obj)
    if cloud.dropped_nonfinite:
        log.warning(f"dropped {cloud.dropped_nonfinite} points with NaN/inf coordinates")
    if index is None and src.faces() is not None:
        log.info("the file's faces were left out (points only)")
    if auto_orient:
        auto_orient_object(obj, translate_to_origin=translate_to_origin, log=log)
    shift = "" if not np.any(cloud.shift) else f", shift {[round(float(x), 3) for x in cloud.shift]}"
    count = (f"a display proxy of {len(cloud)} of {total} points" if index is not None
             else f"{len(cloud)} points")
    log.info(f"imported {count} from {os.path.basename(path)} "
             f"({src.format}{shift}, attributes: {', '.join(cloud.attributes) or 'none'}) "
             f"in {seconds + time.perf_counter() - t0:.2f} s")
    if index is not None:
        log.info(f"sections use the file at full resolution ({total} points); the mesh shows "
                 f"{len(cloud)} (max display points {max_points})")
    return obj


# -- orientation -------------------------------------------------------------------------------------
def auto_orient_object(cloud_obj, level: bool = True, align_walls: bool = True,
                       translate_to_origin: bool = False, log: Optional[Log] = None,
                       plumb: bool = True):
    """Level (walls plumb) and square a cloud by its object transform (not its data)."""
    log = log or Log()
    me = cloud_obj.data
    xyz = cloud_mod.mesh_points(me)
    if len(xyz) < 10:
        raise XSectionError("auto-orient needs at least 10 points")
    normals = None
    if "normal" in me.attributes and me.attributes["normal"].data_type == 'FLOAT_VECTOR':
        normals = np.empty(len(xyz) * 3, np.float32)
        me.attributes["normal"].data.foreach_get("vector", normals)
        normals = normals.reshape(-1, 3)
    m_old = coords.matrix_np(cloud_obj.matrix_world)
    ori = orient.auto_orient(xyz, normals, level=level, align_walls=align_walls, plumb=plumb,
                             current=m_old[:3, :3])
    rot = ori.rotation
    centre_local = ori.centre_local if ori.centre_local is not None else xyz.mean(axis=0)
    m = np.eye(4)
    m[:3, :3] = rot
    if translate_to_origin:
        step = max(1, len(xyz) // 200_000)
        sample = xyz[::step].astype(np.float64)
        lo, hi = extent_mod.robust_box(sample)
        sample = sample[np.all((sample >= lo) & (sample <= hi), axis=1)]
        p = sample @ rot.T
        ground = float(np.percentile(p[:, 2], 1.0))
        cxy = (p[:, :2].min(axis=0) + p[:, :2].max(axis=0)) / 2.0
        m[:3, 3] = -np.array([cxy[0], cxy[1], ground])
    else:                          # turn about the robust centre: the building stays where it was
        centre_world = m_old[:3, :3] @ centre_local + m_old[:3, 3]
        m[:3, 3] = centre_world - rot @ centre_local
    cloud_obj.matrix_world = coords.matrix_bl(m)
    tilt = float(np.degrees(np.arccos(np.clip(abs(ori.up_local[2]), -1, 1))))
    floor = ""
    if ori.floor_tilt_before is not None:
        floor = (f"; floor tilt {ori.floor_tilt_before:.2f}° -> {ori.floor_tilt_after:.2f}°, "
                 f"height spread {ori.floor_spread_before:.3f} -> {ori.floor_spread_after:.3f} m")
    log.info(f"auto-orient ({ori.method}): up was {tilt:.2f}° off vertical, walls turned "
             f"{ori.wall_angle_deg:.2f}°, {100 * ori.ground_inliers:.0f}% of points on the ground plane"
             f"{floor}")
    return ori


# -- section planes -----------------------------------------------------------------------------------
#: how plane values are read: SCENE = the scene's axes plus the cloud's global shift (the file's
#: own coordinates until the cloud is oriented or moved), FILE = the file's axes, WORLD = world metres
SPACES = ("SCENE", "FILE", "WORLD")


def _plane_mesh(name: str, plane_obj_matrix: np.ndarray, cloud_obj, ext=None):
    """A quad covering the cloud's robust extent on the plane (in the plane object's local space)."""
    ext = ext or cloud_mod.cloud_extent(cloud_obj)
    x0, y0, x1, y1 = ext.on_frame(plane_obj_matrix)
    pad = 0.05 * max(x1 - x0, y1 - y0, 0.1)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    me = bpy.data.meshes.new(name)
    me.from_pydata([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)], [], [(0, 1, 2, 3)])
    me.update()
    return me


def _refresh_plane_mesh(plane_obj, cloud_obj, ext=None) -> None:
    old = plane_obj.data
    plane_obj.data = _plane_mesh(old.name, coords.matrix_np(plane_obj.matrix_world), cloud_obj, ext)
    if old.users == 0:
        bpy.data.meshes.remove(old)


def preview_frame(plane: Plane, cloud_obj, pixel: float, margin: float, ext=None):
    """A frame on the plane covering the cloud's robust extent (a sample of its points
    projected onto the plane; no file read)."""
    ext = ext or cloud_mod.cloud_extent(cloud_obj)
    u, v, _ = plane.project(coords.world_to_file(cloud_obj, ext.points))
    return make_frame(u, v, pixel, bounds=(u.min() - margin, v.min() - margin,
                                           u.max() + margin, v.max() + margin), force=True)


def fit_camera(context, plane_obj, set_scene_camera: bool = False, ext=None) -> object:
    """Fit the plane's section camera to the cloud's robust extent on the plane (preview)."""
    cloud_obj = section_mod.plane_cloud(plane_obj)
    s = plane_obj.xsection.section
    plane = coords.plane_from_object(plane_obj, cloud_obj)
    frame = preview_frame(plane, cloud_obj, s.pixel, s.margin, ext)
    cam = section_mod.ensure_section_camera(plane_obj)
    cam_mod.fit_section_camera(cam, plane, frame, float(s.thickness), cloud_obj,
                               scene=context.scene if set_scene_camera else None)
    if set_scene_camera:
        context.scene.camera = cam
        if cloud_obj.xsection.cloud.size_unit == 'PIXELS':   # a point size in pixels of this camera
            nodes.set_inputs(cloud_obj, Radius=cloud_mod.display_radius(cloud_obj, context.scene))
    return cam


def add_plane_object(context, cloud_obj, plane: Plane, name: str = "", ext=None):
    """A section plane object for a core plane (file coordinates) on a cloud."""
    ext = ext or cloud_mod.cloud_extent(cloud_obj)
    m = coords.plane_matrix_world(plane, cloud_obj, near_world=ext.centre)
    name = name or f"{cloud_obj.name} {_scene_view(m) or plane.name}"
    me = _plane_mesh(name, m, cloud_obj, ext)
    obj = bpy.data.objects.new(name, me)
    collection_of(cloud_obj, context.scene).objects.link(obj)
    obj.matrix_world = coords.matrix_bl(m)
    obj.display_type = 'WIRE'
    obj.show_axis = True
    obj.show_in_front = True
    obj.hide_render = True
    obj.xsection.role = 'PLANE'
    s = obj.xsection.section
    s.cloud = cloud_obj
    c = cloud_obj.xsection.cloud
    c.plane = obj
    fit_camera(context, obj, ext=ext)
    return obj


def _scene_view(m: np.ndarray) -> str:
    """'top', 'front' or 'side' when a plane matrix lies on those scene axes, else ''."""
    for view, axes in _VIEW_AXES.items():
        if all(np.allclose(m[:3, k], axes[k], atol=1e-6) for k in range(3)):
            return view.lower()
    return ""


def _axes_matrix(view: str, origin_world) -> np.ndarray:
    u, v, n = (np.array(a, float) for a in _VIEW_AXES[view])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n, origin_world
    return m


def preset_origin(view: str, ext, height: float = extent_mod.PLAN_HEIGHT) -> np.ndarray:
    """World point of an axis preset: a plan ``height`` above the floor, a vertical
    through the robust centre."""
    o = np.array(ext.centre, dtype=np.float64)
    if view == "TOP":
        o[2] = ext.plan_height(height)
    return o


def _in_space(plane: Plane, cloud_obj, space: str) -> Plane:
    """A plane whose numbers are in ``space`` (see :data:`SPACES`) as a core plane (file
    coordinates).  SCENE and FILE are the same for a cloud that was not turned."""
    if space == "FILE" or (space == "SCENE" and np.array_equal(coords.cloud_matrix(cloud_obj), np.eye(4))):
        return plane
    o = plane.origin - (coords.shift_of(cloud_obj) if space == "SCENE" else 0.0)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = plane.u, plane.v, plane.normal, o
    return _plane_from_matrix(m, cloud_obj)


def add_section_plane(context, cloud_obj, axis: str = "TOP", value: Optional[float] = None,
                      space: str = "SCENE", origin=None, normal=None, up=None, name: str = "",
                      spec: str = "", log: Optional[Log] = None, height: float = extent_mod.PLAN_HEIGHT):
    """A section plane on a cloud; see ``XSECTION_OT_add_section_plane``.

    ``spec`` is a CLI plane (``"z=1.0"``, float64) and ``value`` / ``origin`` /
    ``normal`` / ``up`` are read in ``space`` (:data:`SPACES`: by default the
    scene's axes plus the cloud's shift, which are the file's coordinates until
    the cloud is oriented).  Without ``spec`` or ``value``, ``axis`` (TOP / FRONT /
    SIDE) is a preset on the scene's axes where the data is: a plan ``height``
    above the detected floor, a vertical through the robust centre.  ``CUSTOM``
    takes ``origin`` (default the robust centre), ``normal`` and ``up``.
    """
    axis = axis.upper()
    space = space.upper()
    if space not in SPACES:
        raise XSectionError(f"unknown space '{space}' (use {', '.join(SPACES)})")
    ext = cloud_mod.cloud_extent(cloud_obj)
    if spec:
        plane = _in_space(parse_plane(spec), cloud_obj, space)
    elif axis in VIEWS:
        if value is None:
            plane = _plane_from_matrix(_axes_matrix(axis, preset_origin(axis, ext, height)), cloud_obj)
        else:
            plane = _in_space(Plane.axis(VIEWS[axis], float(value)), cloud_obj, space)
    elif axis == "CUSTOM":
        if normal is None:
            raise XSectionError("a custom plane needs a normal")
        if origin is None:                          # the robust centre, in ``space``
            origin = {"FILE": coords.world_to_file(cloud_obj, ext.centre[None])[0],
                      "SCENE": ext.centre + coords.shift_of(cloud_obj), "WORLD": ext.centre}[space]
        plane = _in_space(Plane.from_normal(origin, normal, up), cloud_obj, space)
    else:
        raise XSectionError(f"unknown plane axis '{axis}' (use TOP, FRONT, SIDE or CUSTOM)")
    obj = add_plane_object(context, cloud_obj, plane, name, ext)
    _select_only(context, obj)
    if log is not None:
        log.info(f"added section plane {obj.name} ({_describe(plane)})")
    return obj


class _FakeObj:
    def __init__(self, m):
        self.matrix_world = coords.matrix_bl(m)


def _plane_from_matrix(m: np.ndarray, cloud_obj) -> Plane:
    return coords.plane_from_object(_FakeObj(m), cloud_obj)


def _describe(plane: Plane) -> str:
    k = plane.axis_index
    if k is not None and plane.name in AXIS_NAMES.values():
        return f"{'xyz'[k]} = {plane.origin[k]:g}"
    return f"origin {np.round(plane.origin, 3).tolist()}, normal {np.round(plane.normal, 3).tolist()}"


def view_preset(context, view: str, obj=None, log: Optional[Log] = None,
                height: float = extent_mod.PLAN_HEIGHT):
    """Axis views: put the plane (and its camera) on the world axis plane for ``view``:
    through the data (a plan ``height`` above the floor, a vertical through the robust
    centre), or at the plane's own cut when it already had that orientation."""
    view = view.upper()
    if view not in VIEWS:
        raise XSectionError(f"unknown view '{view}' (use TOP, FRONT or SIDE)")
    obj = obj or context.active_object
    cloud_obj = find_cloud(context, obj.name if obj is not None and obj.xsection.role == 'CLOUD' else "")
    plane_obj = None
    if obj is not None and obj.xsection.role == 'PLANE':
        plane_obj = obj
    elif cloud_obj.xsection.cloud.plane is not None:
        plane_obj = cloud_obj.xsection.cloud.plane
    ext = cloud_mod.cloud_extent(cloud_obj)
    o = preset_origin(view, ext, height)
    n = np.array(_VIEW_AXES[view][2], float)
    if plane_obj is None:
        plane_obj = add_plane_object(context, cloud_obj, _plane_from_matrix(_axes_matrix(view, o), cloud_obj),
                                     ext=ext)
    else:
        cur = coords.matrix_np(plane_obj.matrix_world)
        if np.allclose(coords._unit(cur[:3, 2]), n, atol=1e-4):
            o = o + np.dot(cur[:3, 3] - o, n) * n                  # keep the cut
        plane_obj.matrix_world = coords.matrix_bl(_axes_matrix(view, o))
        _refresh_plane_mesh(plane_obj, cloud_obj, ext)
    context.view_layer.update()
    cam = fit_camera(context, plane_obj, set_scene_camera=True, ext=ext)
    space = getattr(context, "space_data", None)
    if space is not None and getattr(space, "type", "") == 'VIEW_3D':
        space.region_3d.view_perspective = 'CAMERA'
    _select_only(context, plane_obj)
    if log is not None:
        log.info(f"{view.lower()} view: {plane_obj.name} through camera {cam.name}")
    return plane_obj


def step_plane(plane_obj, direction: int = 1, distance: float = 0.0) -> float:
    """Move a plane along its normal by ``direction`` steps; returns the move (m)."""
    d = float(distance) if distance > 0 else float(plane_obj.xsection.section.step)
    m = coords.matrix_np(plane_obj.matrix_world)
    n = coords._unit(m[:3, 2])
    delta = d * (1 if direction >= 0 else -1)
    m[:3, 3] += delta * n
    plane_obj.matrix_world = coords.matrix_bl(m)
    return delta


def set_display(cloud_obj, mode: str, plane_obj=None) -> None:
    nodes.ensure_modifier(cloud_obj, cloud_obj.xsection.cloud.point_radius)   # upgrades an older one
    c = cloud_obj.xsection.cloud
    if plane_obj is not None:
        c.plane = plane_obj
    if mode == 'SPARSE':
        if nodes.SPARSE_ATTR not in cloud_obj.data.attributes:
            raise XSectionError(f"'{cloud_obj.name}' has no sparse-point attribute yet: run Density first")
    elif mode != 'ALL' and c.plane is None:
        raise XSectionError("the slab and behind displays need a section plane")
    c.display_mode = mode


# -- headless session ------------------------------------------------------------------------------
def is_registered() -> bool:
    return hasattr(bpy.types, "XSECTION_OT_section")


@contextlib.contextmanager
def addon_session(reset: bool = True):
    """Register the add-on if needed (and unregister on exit); optionally start an empty file.

    ``reset`` loads factory settings with an empty scene: only for headless
    use, it replaces the open file.
    """
    from .. import register, unregister
    was = is_registered()
    if not was:
        register()
    try:
        if reset:
            bpy.ops.wm.read_factory_settings(use_empty=True)
        yield bpy.context
    finally:
        if not was:
            unregister()


def render_demo(cloud_path: str, planes: Sequence[Union[str, Plane]], out_png: str,
                view: str = "ORTHO", engine: str = "WORKBENCH",
                params: Optional[SectionParams] = None, section_dir: Optional[str] = None,
                resolution: int = 1600, views: Optional[Sequence[str]] = None,
                blend_path: Optional[str] = None, method: str = "CORE", samples: int = 32,
                quiet: bool = True, show_clutter: bool = True) -> List[str]:
    """Cloud file -> sections -> presentation renders, headless; returns the PNGs written.

    ``planes`` are CLI plane specs (``"z=1.0"``, ``"y=2.5"``) or core
    planes.  One plane and one view write ``out_png``; otherwise
    ``<stem>_<plane>[_<view>].png`` beside it.  Section files go to
    ``section_dir/<plane>`` (default ``<stem>_sections/<plane>`` beside
    ``out_png``).  ``views`` renders several views (e.g. ``["ORTHO",
    "PERSPECTIVE"]``) instead of ``view``.  ``blend_path`` also saves the
    scene.  ``params`` (all of :class:`SectionParams`, including ``frame``
    and ``force``) are used as given and also shown on the planes' panels.
    ``method`` is the raster: CORE, CAMERA or RENDER.  ``show_clutter`` is the planes'
    *Show Clutter* (the clutter class on their sections' textures).  Registers and
    unregisters the add-on around the work.
    """
    planes = [parse_plane(p) if isinstance(p, str) else p for p in planes]
    if not planes:
        raise XSectionError("render_demo needs at least one plane")
    views = [v.upper() for v in (views or [view])]
    out_png = os.path.abspath(out_png)
    stem, _ = os.path.splitext(out_png)
    section_dir = os.path.abspath(section_dir) if section_dir else stem + "_sections"
    written: List[str] = []
    with addon_session(reset=True) as ctx:
        log = Log()
        cloud_obj = import_cloud(ctx, cloud_path, log=log)
        for plane in planes:
            plane_obj = add_plane_object(ctx, cloud_obj, plane)
            if params is not None:
                plane_obj.xsection.section.from_params(params)
            plane_obj.xsection.section.show_clutter = show_clutter
            out_dir = os.path.join(section_dir, section_mod.safe_name(plane_obj.name))
            section_mod.run(ctx, plane_obj, method=method, directory=out_dir, log=log, params=params)
            for vw in views:
                if len(planes) == 1 and len(views) == 1:
                    png = out_png
                else:
                    tag = f"_{plane.name}" if len(planes) > 1 else ""
                    tag += f"_{vw.lower()}" if len(views) > 1 else ""
                    png = f"{stem}{tag}.png"
                written.append(render_mod.render_section(ctx, plane_obj, png, vw, engine,
                                                         resolution, samples, log=log))
        if blend_path:
            bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(blend_path), check_existing=False)
        if not quiet:
            for level, msg in log.messages:
                print(("warning: " if level == "WARNING" else "") + msg)
    return written
