"""Presentation renders: the cut model with its section.

:func:`render_section` renders one section plane's cut model: the points
behind the plane (coloured, studio-shaded) and the filled section at the
cut, on a light background, through

* ``ORTHO``: an orthographic camera looking straight at the cut, framing the
  section (the drawing), or
* ``PERSPECTIVE``: a 35 mm camera looking at the cut from in front, above
  and to the side (the context).

Workbench (default) draws point clouds in one material colour, so the
cloud's colours go through an adaptive palette (see :mod:`.nodes`); Cycles
reads the colour attribute directly.  Every scene setting touched is put
back afterwards; the cameras stay (``XS Ortho <plane>`` / ``XS Perspective
<plane>``) so the render can be repeated or adjusted by hand.
"""
from __future__ import annotations

import math
import os
from typing import Optional

import bpy
import numpy as np

from ..core.errors import XSectionError
from . import cloud as cloud_mod
from . import coords, nodes
from .camera import ensure_camera
from .util import Log, abspath, collection_of, hex_color, node_tree, srgb_to_linear

BACKGROUND = (0.93, 0.93, 0.91)     # linear; a warm paper white
PALETTE_KEY = cloud_mod.PALETTE_KEY
#: points drawn at most in a presentation render (display ratio lowered above)
MAX_RENDER_POINTS = 1_500_000


class _Restore:
    """Remember attributes and put them back on exit."""

    def __init__(self):
        self.saved = []

    def set(self, owner, attr, value):
        old = getattr(owner, attr)
        if type(old).__name__ in ("Vector", "Color", "Euler", "Quaternion", "Matrix"):
            old = old.copy()                   # mathutils values are live views of the property
        elif type(old).__name__ == "bpy_prop_array":
            old = tuple(old)
        self.saved.append((owner, attr, old))
        setattr(owner, attr, value)

    def restore(self):
        for owner, attr, value in reversed(self.saved):
            try:
                setattr(owner, attr, value)
            except (ReferenceError, AttributeError, TypeError):  # pragma: no cover
                pass
        self.saved.clear()


def ensure_palette(cloud_obj, size: int = 48, log: Optional[Log] = None) -> None:
    """Palette index attribute + materials for Workbench colour renders (cached; see
    :func:`.nodes.apply_display`)."""
    nodes.apply_display(cloud_obj, palette=True)


#: the poché a render chooses for contrast: dark on light points, brick red on dark ones
POCHE_DARK, POCHE_RED = (0.118, 0.118, 0.118), (0.70, 0.15, 0.12)
#: points darker than this (median luminance, 0..1) get the red poché
DARK_POINTS = 0.30


def points_luminance(cloud_obj, plane_origin, n, depth: float = 3.0, sample: int = 100_000) -> float:
    """Median luminance (0..1, Rec. 709 of the sRGB values) of the colours shown of the points
    up to ``depth`` metres behind the cut: what the poché is seen against."""
    me = cloud_obj.data
    rgb = cloud_mod.read_byte_colors(me, cloud_mod.DISPLAY_ATTR)
    if rgb is None:
        rgb = cloud_mod.read_byte_colors(me, cloud_mod.COLOR_ATTR)
    if rgb is None or len(rgb) == 0:
        return 0.5
    step = max(1, len(rgb) // sample)
    w = cloud_mod.world_sample(cloud_obj, len(rgb) // step)
    c = rgb[::step][:len(w)].astype(np.float64) / 255.0
    d = (w[:len(c)] - np.asarray(plane_origin, float)) @ np.asarray(n, float)
    near = (d <= 0) & (d >= -depth)
    c = c[near] if np.count_nonzero(near) >= 50 else c
    return float(np.median(c @ np.array([0.2126, 0.7152, 0.0722])))


def poche_color(scene, luminance: float):
    """sRGB poché of a render: the scene's *Poché* when *Auto Poché* is off, else dark
    (:data:`POCHE_DARK`) on light points and brick red (:data:`POCHE_RED`) on dark ones."""
    ps = getattr(scene, "xsection", None)
    if ps is not None and not ps.render_poche_auto:
        return tuple(float(x) for x in ps.render_poche)
    return POCHE_RED if luminance < DARK_POINTS else POCHE_DARK


def render_texture(section_png: str, mask_png: str, poche, outline, clutter: bool = True) -> np.ndarray:
    """(H, W, 4) uint8 of the section for a render: the poché class (``mask.png``) in
    ``poche`` (sRGB 0..1), its boundary pixels in ``outline`` (None: none), every other
    visible pixel of ``section.png`` (a class the pipeline may add, such as clutter) kept,
    or with ``clutter`` False made transparent (the plane's *Show Clutter* off)."""
    import cv2
    from ..core.analysis.evaluate import boundary
    rgba = cv2.imread(section_png, cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(mask_png, cv2.IMREAD_GRAYSCALE)
    if rgba is None or mask is None or rgba.shape[:2] != mask.shape:
        raise XSectionError(f"cannot read the section images of {os.path.dirname(section_png)}")
    if rgba.ndim == 2:
        rgba = cv2.cvtColor(rgba, cv2.COLOR_GRAY2BGRA)
    elif rgba.shape[2] == 3:
        rgba = cv2.cvtColor(rgba, cv2.COLOR_BGR2BGRA)
    out = rgba[:, :, [2, 1, 0, 3]].copy()                   # RGBA
    m = mask > 0
    if not clutter:
        out[~m] = 0
    out[m, :3] = np.rint(np.asarray(poche, float)[:3] * 255).astype(np.uint8)
    out[m, 3] = 255
    if outline is not None:
        b = boundary(m)
        out[b, :3] = np.rint(np.asarray(outline, float)[:3] * 255).astype(np.uint8)
    return out


def _render_poche(scene, plane_obj, section_obj, cloud_obj, n, keep: _Restore, log: Log):
    """Give the section quad a render texture for the render (poché chosen for contrast,
    outlined; put back by ``keep``); returns the image (removed at the end)."""
    from .section import image_from_rgba
    folder = os.path.dirname(str(section_obj.get("xsection_section_json", "")))
    sec_png, mask_png = os.path.join(folder, "section.png"), os.path.join(folder, "mask.png")
    mats = [m for m in section_obj.data.materials if m is not None and m.node_tree is not None]
    tex = [nd for m in mats for nd in m.node_tree.nodes if nd.type == 'TEX_IMAGE']
    if not tex or not (os.path.isfile(sec_png) and os.path.isfile(mask_png)):
        return None
    o = coords.matrix_np(plane_obj.matrix_world)[:3, 3]
    lum = points_luminance(cloud_obj, o, n)
    poche = poche_color(scene, lum)
    ps = scene.xsection
    outline = tuple(ps.render_outline_color) if ps.render_outline else None
    show = bool(plane_obj.xsection.section.show_clutter)
    img = image_from_rgba(f"XS Render {section_obj.name}", render_texture(sec_png, mask_png, poche, outline, show))
    for nd in tex:
        keep.set(nd, "image", img)
    lin = srgb_to_linear(poche)
    for m in mats:
        keep.set(m, "diffuse_color", (*map(float, lin), 1.0))
    log.info(f"render poché {hex_color(poche)} (points behind the cut: median luminance {lum:.2f})"
             f"{', outlined ' + hex_color(outline) if outline else ''}")
    return img


def _presentation_world():
    w = bpy.data.worlds.get("XS Presentation World")
    if w is None:
        w = bpy.data.worlds.new("XS Presentation World")
    w.color = BACKGROUND
    nt = node_tree(w)
    if nt is not None:
        bg = next((n for n in nt.nodes if n.type == 'BACKGROUND'), None)
        if bg is not None:
            bg.inputs["Color"].default_value = (*BACKGROUND, 1.0)
            bg.inputs["Strength"].default_value = 1.0
    return w


def _look_at(cam_pos, target, up_hint):
    f = coords._unit(np.asarray(target, float) - np.asarray(cam_pos, float))
    up = np.asarray(up_hint, float)
    if abs(np.dot(f, coords._unit(up))) > 0.98:
        up = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = coords._unit(np.cross(f, up))
    cam_up = np.cross(right, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, cam_up, -f, cam_pos
    return m


def fit_presentation_camera(cam_obj, corners_world: np.ndarray, u, v, n, view: str,
                            depth: float, aspect: float, content: Optional[np.ndarray] = None) -> None:
    """Frame the section rectangle (world corners TL TR BR BL) for an ortho or perspective view.

    ``content`` (world points, e.g. the cut model's bounding box) is also
    kept in a perspective view, which is framed tightly by its lens and shift
    from a fixed viewpoint.
    """
    centre = corners_world.mean(axis=0)
    width = float(np.linalg.norm(corners_world[1] - corners_world[0]))
    height = float(np.linalg.norm(corners_world[3] - corners_world[0]))
    cam = cam_obj.data
    cam.shift_x = cam.shift_y = 0.0
    if view == 'ORTHO':
        cam.type = 'ORTHO'
        cam.sensor_fit = 'AUTO'
        # ortho_scale spans the larger image side
        if aspect >= 1:
            cam.ortho_scale = 1.04 * max(width, height * aspect)
        else:
            cam.ortho_scale = 1.04 * max(height, width / aspect)
        standoff = max(1.0, 0.02 * depth)
        cam.clip_start = 0.05
        cam.clip_end = standoff + 2.5 * depth
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n, centre + standoff * n
        cam_obj.matrix_world = coords.matrix_bl(m)
        return
    cam.type = 'PERSP'
    cam.sensor_fit = 'AUTO'
    cam.sensor_width = 36.0
    if abs(n[2]) < 0.5:                        # a section: from the front, right and above
        az, el = math.radians(32.0), math.radians(24.0)
        up = np.array([0.0, 0.0, 1.0])
        d = math.cos(el) * (math.cos(az) * n + math.sin(az) * u) + math.sin(el) * up
    else:                                      # a plan: from above, tilted towards -v
        tilt, az = math.radians(40.0), math.radians(25.0)
        d = math.cos(tilt) * n + math.sin(tilt) * (-math.cos(az) * v + math.sin(az) * u)
        up = v
    d = coords._unit(d)
    pts = corners_world if content is None else np.vstack([corners_world, content])
    radius = float(np.linalg.norm(pts - pts.mean(axis=0), axis=1).max())
    target = pts.mean(axis=0)
    pos = target + 1.7 * radius * d
    m = _look_at(pos, target, up)
    inv = np.linalg.inv(m)
    q = pts @ inv[:3, :3].T + inv[:3, 3]
    z = np.minimum(q[:, 2], -1e-3)
    tx, ty = q[:, 0] / -z, q[:, 1] / -z
    cx, cy = (tx.min() + tx.max()) / 2, (ty.min() + ty.max()) / 2
    hx, hy = (tx.max() - tx.min()) / 2, (ty.max() - ty.min()) / 2
    if aspect >= 1:
        tan_big = 1.05 * max(hx, hy * aspect)
    else:
        tan_big = 1.05 * max(hy, hx / aspect)
    cam.lens = float(np.clip(18.0 / max(tan_big, 1e-6), 8.0, 300.0))
    tan_big = 18.0 / cam.lens
    cam.shift_x = float(cx / (2 * tan_big))
    cam.shift_y = float(cy / (2 * tan_big))
    cam.clip_start = max(0.01, 0.002 * radius)
    cam.clip_end = 4.0 * radius + 2.0 * depth
    cam_obj.matrix_world = coords.matrix_bl(m)


def begin_render(context, plane_obj, filepath: str, view: str = 'ORTHO',
                   engine: str = 'WORKBENCH', resolution: int = 1600, samples: int = 32,
                   point_scale: float = 1.4, antialias: str = 'FXAA',
                   log: Optional[Log] = None, backdrop: bool = False,
                   backdrop_spec: Optional[dict] = None) -> "RenderSession":
    """Set the scene up to render one plane's cut model and section to ``filepath`` (PNG);
    :meth:`RenderSession.end` puts it back.  The arguments are :func:`render_section`'s."""
    log = log or Log()
    scene = context.scene
    if plane_obj is None or plane_obj.xsection.role != 'PLANE':
        raise XSectionError("no section plane to render")
    s = plane_obj.xsection.section
    cloud_obj = s.cloud
    if cloud_obj is None:
        raise XSectionError(f"section plane '{plane_obj.name}' has no cloud")
    section_obj = s.section_object
    if section_obj is None or section_obj.name not in bpy.data.objects:
        section_obj = None
        log.warning(f"'{plane_obj.name}' has no section yet: rendering the cut model only "
                    f"(run Section first)")
    view = view.upper()
    engine = engine.upper()
    if view not in ('ORTHO', 'PERSPECTIVE'):
        raise XSectionError(f"unknown view '{view}' (use ORTHO or PERSPECTIVE)")
    if engine not in ('WORKBENCH', 'CYCLES'):
        raise XSectionError(f"unknown engine '{engine}' (use WORKBENCH or CYCLES)")
    if backdrop and view != 'ORTHO':
        log.warning("the elevation backdrop is for the orthographic drawing: left out of the perspective render")
        backdrop = False
    if backdrop and section_obj is None:
        raise XSectionError(f"the elevation backdrop needs a section: run Section on '{plane_obj.name}' first")
    path = abspath(filepath)
    folder = os.path.dirname(path)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise XSectionError(f"cannot write to {folder}: {exc.strerror or exc}")
    if not os.access(folder, os.W_OK):
        raise XSectionError(f"cannot write to {folder}")
    backdrop_obj = None
    if backdrop:
        from .drawings import place_backdrop
        backdrop_obj = place_backdrop(context, plane_obj, backdrop_spec, log)
    context.view_layer.update()      # matrices of objects created since the last evaluation
    # geometry of the view
    plane = coords.plane_from_object(plane_obj, cloud_obj)
    u, v, n = coords.plane_world_axes(plane, cloud_obj)
    ext = cloud_mod.cloud_extent(cloud_obj)          # the robust extent, never the bounding box
    o = coords.matrix_np(plane_obj.matrix_world)[:3, 3]
    if section_obj is not None:
        mw = coords.matrix_np(section_obj.matrix_world)
        vl = np.array([list(vt.co) for vt in section_obj.data.vertices], dtype=np.float64)
        w = vl @ mw[:3, :3].T + mw[:3, 3]
        corners = np.array([w[3], w[2], w[1], w[0]])     # TL TR BR BL
    else:
        pu, pv = (ext.points - o) @ u, (ext.points - o) @ v
        corners = np.array([o + pu.min() * u + pv.max() * v, o + pu.max() * u + pv.max() * v,
                            o + pu.max() * u + pv.min() * v, o + pu.min() * u + pv.min() * v])
    depth = ext.diagonal
    width = float(np.linalg.norm(corners[1] - corners[0]))
    height = float(np.linalg.norm(corners[3] - corners[0]))
    aspect = (4.0 / 3.0) if view == 'PERSPECTIVE' else max(0.25, min(4.0, width / max(height, 1e-9)))
    if aspect >= 1:
        res_x, res_y = int(resolution), max(16, int(round(resolution / aspect)))
    else:
        res_x, res_y = max(16, int(round(resolution * aspect))), int(resolution)
    label = "Ortho" if view == 'ORTHO' else "Perspective"
    cam_obj = ensure_camera(f"XS {label} {plane_obj.name}", collection_of(plane_obj, scene))
    fit_presentation_camera(cam_obj, corners, u, v, n, view, depth, res_x / res_y,
                            content=ext.cut_away(o, n))
    if engine == 'WORKBENCH':
        ensure_palette(cloud_obj, log=log)
    keep = _Restore()
    c = cloud_obj.xsection.cloud
    old_inputs = {k: nodes.get_input(cloud_obj, k) for k in
                  ("Plane", "Mode", "Palette", "Display Ratio", "Radius", "Thickness")}
    poche = None
    if section_obj is not None:
        poche = _render_poche(scene, plane_obj, section_obj, cloud_obj, n, keep, log)
    session = RenderSession(keep, [], cloud_obj, old_inputs, path,
                            f"rendered {plane_obj.name} ({view.lower()}, {engine.lower()}, {res_x}x{res_y}"
                            f"{', with the elevation backdrop' if backdrop_obj is not None else ''}) -> {path}")
    made = session.made
    if poche is not None:
        session.images.append(poche)
    try:
        # the cut model: only the points behind this plane; other sections hidden
        npts = len(cloud_obj.data.vertices)
        ratio = min(float(c.display_ratio), MAX_RENDER_POINTS / max(npts, 1))
        if view == 'ORTHO':
            px = cam_obj.data.ortho_scale / max(res_x, res_y)
        else:                                   # at the cut model's centre
            dist = float(np.linalg.norm(ext.centre - np.array(cam_obj.matrix_world.translation)))
            px = 2.0 * dist * math.tan(cam_obj.data.angle / 2.0) / max(res_x, res_y)
        if c.size_unit == 'PIXELS':
            radius = cloud_mod.display_radius(cloud_obj, metres_per_pixel=px)
        else:
            radius = max(float(c.point_radius) * point_scale, 0.75 * px if view == 'ORTHO' else 0.0)
        nodes.set_inputs(cloud_obj, Plane=plane_obj, Mode=nodes.MODES['BEHIND'],
                         Palette=(engine == 'WORKBENCH'), **{"Display Ratio": ratio, "Radius": radius})
        if section_obj is not None:   # points just behind the cut would poke through the poché by their radius
            loc = section_obj.location.copy()
            loc.z += 1.05 * radius
            keep.set(section_obj, "location", loc)
        for ob in scene.objects:
            role = ob.xsection.role
            if ob == backdrop_obj:
                keep.set(ob, "hide_render", False)
            elif (role == 'SECTION' and ob != section_obj) or role in ('PLANE', 'OUTLINE', 'OVERLAY',
                                                                       'BACKDROP', 'SERIES'):
                keep.set(ob, "hide_render", True)
        keep.set(scene, "camera", cam_obj)
        keep.set(scene, "world", _presentation_world())
        r = scene.render
        keep.set(r, "resolution_x", res_x)
        keep.set(r, "resolution_y", res_y)
        keep.set(r, "resolution_percentage", 100)
        keep.set(r, "film_transparent", False)
        keep.set(r, "filepath", path)
        keep.set(r, "use_compositing", False)
        keep.set(r.image_settings, "file_format", 'PNG')
        keep.set(r.image_settings, "color_mode", 'RGB')
        keep.set(r.image_settings, "color_depth", '8')
        vs = scene.view_settings
        keep.set(vs, "view_transform", 'Standard')
        keep.set(vs, "look", 'None')
        keep.set(vs, "exposure", 0.0)
        keep.set(vs, "gamma", 1.0)
        if engine == 'WORKBENCH':
            keep.set(r, "engine", 'BLENDER_WORKBENCH')
            keep.set(scene.display, "render_aa", antialias)
            sh = scene.display.shading
            # the backdrop is a drawing: its own colours, unlit (the points behind it are hidden)
            keep.set(sh, "light", 'FLAT' if backdrop_obj is not None else 'STUDIO')
            keep.set(sh, "color_type", 'TEXTURE')
            cav = float(getattr(scene.xsection, "render_cavity", 0.35))
            keep.set(sh, "show_cavity", cav > 0)         # ground shading: soft, never a black lace
            keep.set(sh, "cavity_type", 'WORLD')
            keep.set(sh, "cavity_valley_factor", cav)
            keep.set(sh, "cavity_ridge_factor", cav)
            keep.set(sh, "show_shadows", False)
            keep.set(sh, "show_object_outline", False)
            keep.set(sh, "show_specular_highlight", False)
            keep.set(sh, "show_xray", False)
        else:
            keep.set(r, "engine", 'CYCLES')
            keep.set(scene.cycles, "device", 'CPU')
            keep.set(scene.cycles, "samples", int(samples))
            keep.set(scene.cycles, "use_denoising", False)
            sun_data = bpy.data.lights.new("XS Sun", 'SUN')
            sun_data.energy = 2.2
            sun_data.angle = math.radians(8.0)
            sun = bpy.data.objects.new("XS Sun", sun_data)
            made.append(sun)
            scene.collection.objects.link(sun)
            light_dir = coords._unit(0.6 * n + 0.5 * u + 0.8 * np.array([0.0, 0.0, 1.0]))
            sun.matrix_world = coords.matrix_bl(_look_at(light_dir * 10.0, np.zeros(3), [0, 0, 1]))
    except BaseException:
        session.end()
        raise
    return session


def render_section(context, plane_obj, filepath: str, view: str = 'ORTHO',
                   engine: str = 'WORKBENCH', resolution: int = 1600, samples: int = 32,
                   point_scale: float = 1.4, antialias: str = 'FXAA',
                   log: Optional[Log] = None, backdrop: bool = False,
                   backdrop_spec: Optional[dict] = None) -> str:
    """Render one plane's cut model and section to ``filepath`` (PNG); returns the path.

    ``point_scale`` enlarges the points for the render (closed surfaces from
    the display radius); ``antialias`` is Workbench's ``render_aa`` ('FXAA'
    is fast; '8' or '16' are smoother and several times slower here).
    ``backdrop`` (orthographic view): the elevation behind the cut
    (:func:`.drawings.place_backdrop`, settings ``backdrop_spec`` or the
    plane's) as an image just behind the section, so the drawing shows the
    section-elevation; the *Backdrop <plane>* object stays in the scene.
    The render runs at once (the operator's modal run hands the same session to
    Blender's render job instead, see :class:`RenderSession`).
    """
    log = log or Log()
    session = begin_render(context, plane_obj, filepath, view, engine, resolution, samples, point_scale,
                           antialias, log, backdrop, backdrop_spec)
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        session.end()
    return session.check(log)


class RenderSession:
    """The scene set up for one presentation render: every setting changed is remembered
    (``keep``), helper objects made (``made``: the Cycles sun) are listed; :meth:`end`
    puts it all back, once; :meth:`check` reports the file written."""

    def __init__(self, keep: _Restore, made: list, cloud_obj, old_inputs: dict, path: str, message: str):
        self.keep, self.made, self.cloud_obj, self.old_inputs = keep, made, cloud_obj, old_inputs
        self.path, self.message = path, message
        self.images: list = []          # the render's own section texture (poché and outline)
        self.ended = False

    def end(self) -> None:
        if self.ended:
            return
        self.ended = True
        self.keep.restore()
        for ob in self.made:
            try:
                data = ob.data
                bpy.data.objects.remove(ob, do_unlink=True)
                if data is not None and data.users == 0:
                    bpy.data.lights.remove(data)
            except ReferenceError:  # pragma: no cover - removed by the user meanwhile
                pass
        for im in self.images:
            try:
                if im.users == 0:
                    bpy.data.images.remove(im)
            except ReferenceError:  # pragma: no cover
                pass
        restore = {k: v for k, v in self.old_inputs.items() if v is not None or k == "Plane"}
        try:
            nodes.set_inputs(self.cloud_obj, **restore)
        except ReferenceError:  # pragma: no cover
            pass

    def check(self, log: Log) -> str:
        if not os.path.isfile(self.path):
            raise XSectionError(f"the render did not write {self.path}")
        log.info(self.message)
        return self.path
