"""Cloud objects: a vertex-only mesh holding a core PointCloud.

The mesh's vertices are the cloud's float32 *local* coordinates; the float64
shift and the source path are IDProperties on the object (see
:mod:`.coords`).  Attributes (POINT domain):

* ``Col``      BYTE_COLOR, sRGB (from rgb; from intensity when there is no
               colour; a stone grey when there is neither), the active and
               render colour attribute: the file's colours
* ``xs_color`` BYTE_COLOR, the colours shown: ``Col``, or a scalar attribute
               through a colour ramp (:func:`.nodes.apply_display`)
* ``normal``   FLOAT_VECTOR (when the file has normals)
* ``intensity`` and every other scalar field: FLOAT

Speed: positions go in through ``attributes["position"].data.foreach_set``
(about 30x faster than ``vertices.foreach_set("co")``).  Byte colours have no
byte-level Python setter (``color_srgb`` takes floats and converts them one
by one), so :func:`set_byte_colors` copies the RGBA bytes straight into the
attribute array when its elements are verified to be one contiguous
4-byte-per-point block, checks samples back through RNA, and otherwise
falls back to ``foreach_set("color_srgb")``.  ``XSECTION_NO_FASTCOPY=1``
forces the fallback.
"""
from __future__ import annotations

import ctypes
import os
import re
from typing import Optional

import bpy
import numpy as np

from ..core.cloud import PointCloud
from . import coords

COLOR_ATTR = "Col"
#: the colours shown (BYTE_COLOR): the file's ``Col``, or a scalar attribute through a ramp;
#: what the point materials read (Material preview, Cycles) and the Solid palette is made from
DISPLAY_ATTR = "xs_color"
PALETTE_ATTR = "xs_palette"
#: display proxies: each vertex's position in the full-resolution source file (INT)
SOURCE_INDEX_ATTR = "xs_source_index"
#: names the add-on writes itself (a file's scalar field of that name is renamed src_<name>)
_RESERVED = ("position", COLOR_ATTR, DISPLAY_ATTR, PALETTE_ATTR, SOURCE_INDEX_ATTR, "xs_spacing", "xs_sparse")
#: a neutral stone colour for clouds with neither rgb nor intensity
STONE = (178, 170, 156)


# -- attribute writing -----------------------------------------------------------
def _contiguous_block(data, itemsize: int) -> Optional[int]:
    """Address of an attribute's element array if it is one contiguous block."""
    n = len(data)
    if n < 2:
        return None
    try:
        p0 = data[0].as_pointer()
        p1 = data[1].as_pointer()
        pl = data[n - 1].as_pointer()
    except (AttributeError, IndexError, TypeError):  # pragma: no cover - API change
        return None
    if p0 == 0 or p1 - p0 != itemsize or pl - p0 != itemsize * (n - 1):
        return None
    return p0


def _fast_enabled() -> bool:
    return os.environ.get("XSECTION_NO_FASTCOPY", "") in ("", "0")


def set_byte_colors(mesh, name: str, rgb: np.ndarray):
    """A BYTE_COLOR POINT attribute from (N, 3) uint8 sRGB (replacing one of that name); returns it."""
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 3)
    n = len(rgb)
    old = mesh.color_attributes.get(name)
    if old is not None and (old.data_type != 'BYTE_COLOR' or old.domain != 'POINT'):
        mesh.color_attributes.remove(old)
        old = None
    attr = old if old is not None else mesh.color_attributes.new(name, 'BYTE_COLOR', 'POINT')
    rgba = np.empty((n, 4), dtype=np.uint8)
    rgba[:, :3] = rgb
    rgba[:, 3] = 255
    done = False
    if _fast_enabled():
        addr = _contiguous_block(attr.data, 4)
        if addr is not None:
            ctypes.memmove(addr, rgba.ctypes.data, rgba.nbytes)
            done = _verify_bytes(attr.data, rgba)
    if not done:
        attr.data.foreach_set("color_srgb", (rgba.astype(np.float32) * np.float32(1 / 255)).ravel())
    return attr


def _verify_bytes(data, rgba: np.ndarray) -> bool:
    n = len(rgba)
    for i in np.unique(np.linspace(0, n - 1, 17).astype(np.int64)):
        got = np.array(data[int(i)].color_srgb[:])
        if np.abs(got * 255.0 - rgba[i]).max() > 0.6:  # pragma: no cover - layout differs
            return False
    return True


def read_byte_colors(mesh, name: str = COLOR_ATTR) -> Optional[np.ndarray]:
    """(N, 3) uint8 sRGB of a colour attribute, or None."""
    attr = mesh.color_attributes.get(name)
    if attr is None or attr.domain != 'POINT':
        return None
    n = len(attr.data)
    if attr.data_type == 'BYTE_COLOR' and _fast_enabled():
        addr = _contiguous_block(attr.data, 4)
        if addr is not None:
            buf = (ctypes.c_uint8 * (4 * n)).from_address(addr)
            out = np.frombuffer(buf, dtype=np.uint8).reshape(n, 4)[:, :3].copy()
            if _verify_bytes(attr.data, np.c_[out, np.full(n, 255, np.uint8)]):
                return out
    vals = np.empty(n * 4, dtype=np.float32)
    attr.data.foreach_get("color_srgb", vals)
    return np.clip(np.rint(vals.reshape(n, 4)[:, :3] * 255.0), 0, 255).astype(np.uint8)


def _attr_name(name: str) -> str:
    name = re.sub(r"[^0-9A-Za-z_]+", "_", name).strip("_") or "field"
    return name if name not in _RESERVED else "src_" + name


def _intensity_rgb(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=np.float32)
    fin = np.isfinite(v)
    if not fin.any():
        return np.tile(np.array(STONE, np.uint8), (len(v), 1))
    step = max(1, len(v) // 100_000)
    lo, hi = np.percentile(v[::step][fin[::step]], (1, 99)) if fin[::step].any() else (0, 1)
    g = np.clip((np.nan_to_num(v, nan=lo) - lo) / max(hi - lo, 1e-9), 0, 1)
    g = (40 + 200 * g).astype(np.uint8)
    return np.repeat(g[:, None], 3, axis=1)


# -- the cloud mesh -----------------------------------------------------------------
def build_mesh(name: str, cloud: PointCloud):
    """A vertex-only mesh with the cloud's positions and attributes."""
    n = len(cloud)
    me = bpy.data.meshes.new(name)
    try:
        me.vertices.add(n)
        if n:
            me.attributes["position"].data.foreach_set("vector", cloud.xyz.reshape(-1))
        attrs = cloud.attributes
        if "rgb" in attrs:
            rgb = attrs["rgb"]
        elif "intensity" in attrs:
            rgb = _intensity_rgb(attrs["intensity"])
        else:
            rgb = np.empty((n, 3), np.uint8)
            rgb[:] = STONE
        col = set_byte_colors(me, COLOR_ATTR, rgb) if n else me.color_attributes.new(
            COLOR_ATTR, 'BYTE_COLOR', 'POINT')
        if n:
            set_byte_colors(me, DISPLAY_ATTR, rgb)
        else:
            me.color_attributes.new(DISPLAY_ATTR, 'BYTE_COLOR', 'POINT')
        me.color_attributes.active_color = col
        me.color_attributes.render_color_index = me.color_attributes.active_color_index
        for key, arr in attrs.items():
            if key == "rgb":
                continue
            arr = np.asarray(arr)
            if key == "normal" and arr.ndim == 2 and arr.shape[1] == 3:
                a = me.attributes.new("normal", 'FLOAT_VECTOR', 'POINT')
                a.data.foreach_set("vector", np.ascontiguousarray(arr, np.float32).reshape(-1))
            elif arr.ndim == 1 and len(arr) == n:
                a = me.attributes.new(_attr_name(key), 'FLOAT', 'POINT')
                a.data.foreach_set("value", np.ascontiguousarray(arr, np.float32))
        me.update()
    except BaseException:
        bpy.data.meshes.remove(me)
        raise
    return me


def mesh_points(mesh) -> np.ndarray:
    """(N, 3) float32 local coordinates of a mesh's vertices."""
    n = len(mesh.vertices)
    out = np.empty(n * 3, dtype=np.float32)
    if n:
        mesh.attributes["position"].data.foreach_get("vector", out)
    return out.reshape(n, 3)


def world_sample(obj, n: int = 200_000) -> np.ndarray:
    """(M, 3) float64 world coordinates of an even stride of about ``n`` of the object's
    vertices (its evaluated transform)."""
    xyz = mesh_points(obj.data)
    step = max(1, len(xyz) // max(int(n), 1))
    m = coords.matrix_np(obj.matrix_world)
    return xyz[::step].astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def cloud_extent(obj):
    """The robust :class:`~.extent.Extent` of a cloud object in world coordinates
    (see :mod:`.extent`): where presets, section cameras and renders look, never the
    bounding box."""
    from .extent import SAMPLE, extent_of
    return extent_of(world_sample(obj, SAMPLE))


def cloud_from_object(obj) -> PointCloud:
    """The object's points as a core PointCloud (local xyz + its shift)."""
    return PointCloud(xyz=mesh_points(obj.data), shift=coords.shift_of(obj),
                      source=coords.source_of(obj))


def estimate_spacing(xyz: np.ndarray, sample: int = 50_000) -> float:
    """Typical distance between neighbouring points on the scanned surfaces (m)."""
    n = len(xyz)
    if n < 10:
        return 0.01
    step = max(1, n // sample)
    s = np.asarray(xyz[::step], dtype=np.float64)
    s = s[np.isfinite(s).all(axis=1)]
    if len(s) < 10:
        return 0.01
    lo = s.min(axis=0)
    ext = float((s.max(axis=0) - lo).max())
    voxel = max(ext / 100.0, 1e-3)
    keys = np.floor((s - lo) / voxel).astype(np.int64)
    flat = (keys[:, 0] * 1_000_003 + keys[:, 1]) * 1_000_003 + keys[:, 2]
    _, counts = np.unique(flat, return_counts=True)
    per_voxel = float(np.median(counts)) * step
    return float(voxel / np.sqrt(max(per_voxel, 1.0)))


def auto_radius(xyz: np.ndarray) -> float:
    """Display radius: about 0.9 of the point spacing (closed surfaces), 1 mm .. 5 cm."""
    return float(np.clip(0.9 * estimate_spacing(xyz), 0.001, 0.05))


# -- Workbench colour palette -----------------------------------------------------------
def compute_palette(rgb: np.ndarray, size: int = 48, seed: int = 0):
    """An adaptive palette (k-means) and each point's palette index.

    Workbench draws a point cloud in one material colour, so presentation
    renders split the cloud by palette index, one material per colour
    (:mod:`.nodes`).  Returns ``(centres (K, 3) uint8, index (N,) int32)``.
    """
    import cv2
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 3)
    n = len(rgb)
    if n == 0:
        return np.zeros((1, 3), np.uint8), np.zeros(0, np.int32)
    rng = np.random.default_rng(seed)
    pick = rng.choice(n, size=min(n, 20_000), replace=False)
    sample = rgb[pick].astype(np.float32)
    k = int(max(1, min(size, len(np.unique(rgb[pick], axis=0)))))
    if k == 1:
        centres = sample[:1]
    else:
        cv2.setRNGSeed(seed)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.5)
        _, _, centres = cv2.kmeans(sample, k, None, crit, 1, cv2.KMEANS_PP_CENTERS)
    centres = np.clip(np.rint(centres), 0, 255).astype(np.uint8)
    # nearest centre through a 32^3 lookup table of 5-bit colours
    g = (np.arange(32, dtype=np.float32) * 8 + 4)
    cells = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    d = ((cells[:, None, :] - centres[None].astype(np.float32)) ** 2).sum(axis=2)
    lut = np.argmin(d, axis=1).astype(np.int32).reshape(32, 32, 32)
    q = rgb >> 3
    index = lut[q[:, 0], q[:, 1], q[:, 2]]
    return centres, index


def set_point_attribute(mesh, name: str, values: np.ndarray, data_type: str):
    """A POINT attribute of ``data_type`` ('INT', 'FLOAT', 'BOOLEAN') set from ``values``
    (an existing attribute of another type or domain is replaced)."""
    dtype = {'INT': np.int32, 'FLOAT': np.float32, 'BOOLEAN': bool}[data_type]
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.data_type != data_type or attr.domain != 'POINT'):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, data_type, 'POINT')
    attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=dtype))
    mesh.update()
    return attr


def set_int_attribute(mesh, name: str, values: np.ndarray):
    return set_point_attribute(mesh, name, values, 'INT')


def get_point_attribute(mesh, name: str, dtype=np.float32) -> Optional[np.ndarray]:
    """The values of a POINT attribute (None when the mesh has none of that name)."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.domain != 'POINT':
        return None
    out = np.empty(len(attr.data), dtype=dtype)
    attr.data.foreach_get("value", out)
    return out


# -- what is shown: colours, ramps, sizes ---------------------------------------------------------
#: colour ramps (sRGB anchor colours, evenly spaced from low to high)
RAMPS = {
    "VIRIDIS": ((68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)),
    "GREY": ((25, 25, 25), (235, 235, 235)),
    "HEAT": ((20, 10, 30), (150, 20, 20), (235, 120, 20), (250, 230, 120), (255, 255, 245)),
    "RAINBOW": ((48, 18, 160), (30, 130, 230), (40, 190, 110), (240, 220, 40), (220, 50, 30)),
}
#: the automatic range of a scalar: these percentiles (a few far values do not wash the ramp out)
AUTO_RANGE = (2.0, 98.0)
#: Solid shading draws a point cloud in one material colour: this many palette colours
PALETTE_SIZE = 48
#: an import turns Solid Colours on up to this many shown points (the palette split costs
#: about 0.3 s per preview update per million points)
SOLID_COLOURS_MAX = 1_500_000
#: what a palette was made from (recomputed when it changes)
PALETTE_KEY = "xsection_palette"
PALETTE_OF_KEY = "xsection_palette_of"


def ramp(t: np.ndarray, name: str = "VIRIDIS") -> np.ndarray:
    """(N, 3) uint8 sRGB of ``t`` in 0..1 (clipped; NaN: mid grey) through a ramp of :data:`RAMPS`."""
    anchors = np.asarray(RAMPS[name], dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    bad = ~np.isfinite(t)
    x = np.clip(np.nan_to_num(t, nan=0.5), 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(x.astype(np.int64), len(anchors) - 2)
    f = (x - i)[:, None]
    out = anchors[i] * (1 - f) + anchors[i + 1] * f
    out[bad] = (128, 128, 128)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def scalar_range(values: np.ndarray, pct=AUTO_RANGE):
    """(lo, hi) of the finite values at the ``pct`` percentiles (of a 200 k sample)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[:: max(1, len(v) // 200_000)]
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(v, pct)
    return float(lo), float(hi if hi > lo else lo + 1e-6)


def scalar_attributes(mesh) -> list:
    """The names of a mesh's FLOAT / INT POINT attributes a cloud can be coloured by."""
    skip = {"position", PALETTE_ATTR, SOURCE_INDEX_ATTR}
    return [a.name for a in mesh.attributes if a.domain == 'POINT' and a.data_type in ('FLOAT', 'INT')
            and a.name not in skip and not a.name.startswith(".")]


def display_rgb(obj):
    """``(rgb (N, 3) uint8, palette_index or None, centres or None, key)`` of what the cloud
    shows (its ``color_by``: ``Col``, or a scalar through ``color_ramp``)."""
    c = obj.xsection.cloud
    me = obj.data
    name = c.color_by
    if name in ("", "COL") or name not in me.attributes:
        rgb = read_byte_colors(me, COLOR_ATTR)
        if rgb is None:
            rgb = np.tile(np.array(STONE, np.uint8), (len(me.vertices), 1))
        return rgb, None, None, "COL"
    v = get_point_attribute(me, name, np.float64 if me.attributes[name].data_type == 'FLOAT' else np.int64)
    v = np.asarray(v, dtype=np.float64)
    lo, hi = scalar_range(v) if c.color_auto_range else (float(c.color_min), float(c.color_max))
    hi = hi if hi > lo else lo + 1e-9
    t = (v - lo) / (hi - lo)
    # the palette of a ramp is exact: PALETTE_SIZE steps of it
    k = PALETTE_SIZE
    index = np.clip(np.floor(np.nan_to_num(t, nan=0.5) * k), 0, k - 1).astype(np.int32)
    centres = ramp((np.arange(k) + 0.5) / k, c.color_ramp)
    key = f"{name}:{c.color_ramp}:{lo:.9g}:{hi:.9g}"
    return ramp(t, c.color_ramp), index, centres, key


def pixel_size(scene, ext_centre=None) -> float:
    """Metres per pixel of the scene camera's view at its resolution (orthographic: its
    scale; perspective: at ``ext_centre``, world), or 0 without a camera."""
    cam = scene.camera if scene is not None else None
    if cam is None or cam.type != 'CAMERA':
        return 0.0
    r = scene.render
    res = max(r.resolution_x, r.resolution_y) * r.resolution_percentage / 100.0
    if res <= 0:
        return 0.0
    if cam.data.type == 'ORTHO':
        return float(cam.data.ortho_scale) / res
    import math
    d = 10.0
    if ext_centre is not None:
        d = max(float(np.linalg.norm(np.asarray(ext_centre) - np.array(cam.matrix_world.translation))), 0.01)
    fov = cam.data.angle
    return 2.0 * d * math.tan(fov / 2.0) / res


def display_radius(obj, scene=None, metres_per_pixel: Optional[float] = None) -> float:
    """The points' radius in metres: *Point Radius*, or with *Size* in pixels half of
    *Point Size (px)* pixels of the scene camera's view (or of ``metres_per_pixel``)."""
    c = obj.xsection.cloud
    if c.size_unit != 'PIXELS':
        return float(c.point_radius)
    px = metres_per_pixel if metres_per_pixel is not None else pixel_size(scene or bpy.context.scene)
    return float(c.point_radius) if px <= 0 else 0.5 * float(c.point_pixels) * px
