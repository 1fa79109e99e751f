"""Fixtures for the Blender layer tests: headless bpy (Blender as a module) from the venv.

* ``BLENDER_USER_RESOURCES`` points at a temp folder before bpy is imported,
  so the tests never read or write the user's Blender configuration.
* The add-on is registered once for the session and UNREGISTERED at
  teardown: in bpy 5.0 an Operator left registered at interpreter exit
  hangs the process.
* Every test starts from ``wm.read_factory_settings(use_empty=True)`` (an
  empty scene, the add-on's classes stay registered).
* Test modules start with ``pytest.importorskip("bpy")``, so the whole
  directory is skipped, with the reason, where bpy is not importable.

Clouds are generated here: the synthetic ruin of ``xsection_synth.ruins`` when it
is there, and a small box room of our own (walls scanned on both faces, a
door with its reveals, floor and outside ground).
"""
import os
import sys
import tempfile

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

_USER = tempfile.mkdtemp(prefix="xsection-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _USER          # before the first ``import bpy``
#: where operators write without a folder while the .blend is unsaved (never the home folder here)
OUTPUT_ROOT = tempfile.mkdtemp(prefix="xsection-blender-out-")
os.environ["XSECTION_OUTPUT"] = OUTPUT_ROOT

try:
    import bpy  # noqa: F401
    BPY_ERROR = ""
except Exception as exc:  # pragma: no cover - depends on the environment
    bpy = None
    BPY_ERROR = f"{type(exc).__name__}: {exc}"

SKIP_REASON = f"bpy (Blender as a Python module, bpy==5.0.1) is not importable: {BPY_ERROR}"


def pytest_collection_modifyitems(config, items):
    if bpy is not None:
        return
    mark = pytest.mark.skip(reason=SKIP_REASON)
    for item in items:
        if str(item.fspath).startswith(HERE):
            item.add_marker(mark)


@pytest.fixture(scope="session", autouse=True)
def addon():
    """The add-on, registered for the whole session and unregistered at its end."""
    if bpy is None:
        pytest.skip(SKIP_REASON)
    import xsection_addon
    from xsection_addon.blender import scene
    if not scene.is_registered():
        xsection_addon.register()
    yield xsection_addon
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if scene.is_registered():
        xsection_addon.unregister()


@pytest.fixture(autouse=True)
def empty_scene(addon):
    """Each test starts with an empty scene (factory settings, no objects)."""
    from xsection_addon.blender import scene
    if not scene.is_registered():  # a test unregistered and failed before re-registering
        addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context


# -- synthetic clouds ---------------------------------------------------------------------------
def box_room(seed=0, density=900.0, size=(4.0, 3.0), wall=0.3, height=2.5, noise=0.003,
             door=(1.5, 2.5, 2.1)):
    """A rectangular room of walls ``wall`` thick, both faces, tops, door reveals, floor, ground.

    Returns ``(xyz float64 (N, 3), rgb uint8 (N, 3), walls)`` with ``walls``
    the list of wall boxes ``(lo, hi)`` (the door is cut out of the first).
    """
    rng = np.random.default_rng(seed)
    W, D = size
    t = wall
    pts, cols = [], []

    def rect(p0, e1, e2, col):
        e1, e2 = np.asarray(e1, float), np.asarray(e2, float)
        n = rng.poisson(np.linalg.norm(e1) * np.linalg.norm(e2) * density)
        a, b = rng.random((n, 1)), rng.random((n, 1))
        pts.append(np.asarray(p0, float) + a * e1 + b * e2)
        cols.append(np.clip(np.asarray(col) + rng.normal(0, 10, (n, 3)), 0, 255))

    stone, floor, grass = (176, 164, 142), (120, 108, 94), (96, 112, 72)
    for p0, e1, e2 in [((-t, -t, 0), (W + 2 * t, 0, 0), (0, 0, height)), ((0, 0, 0), (W, 0, 0), (0, 0, height)),
                       ((-t, D + t, 0), (W + 2 * t, 0, 0), (0, 0, height)), ((0, D, 0), (W, 0, 0), (0, 0, height)),
                       ((-t, -t, 0), (0, D + 2 * t, 0), (0, 0, height)), ((0, 0, 0), (0, D, 0), (0, 0, height)),
                       ((W + t, -t, 0), (0, D + 2 * t, 0), (0, 0, height)), ((W, 0, 0), (0, D, 0), (0, 0, height))]:
        rect(p0, e1, e2, stone)
    rect((-t, -t, height), (W + 2 * t, 0, 0), (0, t, 0), stone)
    rect((-t, D, height), (W + 2 * t, 0, 0), (0, t, 0), stone)
    rect((-t, 0, height), (t, 0, 0), (0, D, 0), stone)
    rect((W, 0, height), (t, 0, 0), (0, D, 0), stone)
    d0, d1, dh = door
    rect((d0, -t, 0), (0, t, 0), (0, 0, dh), stone)
    rect((d1, -t, 0), (0, t, 0), (0, 0, dh), stone)
    rect((d0, -t, dh), (d1 - d0, 0, 0), (0, t, 0), stone)
    rect((0, 0, 0), (W, 0, 0), (0, D, 0), floor)
    rect((-t - 1.0, -t - 1.5, 0), (W + 2 * t + 2.0, 0, 0), (0, 1.5, 0), grass)
    p = np.concatenate(pts)
    c = np.concatenate(cols).astype(np.uint8)
    in_door = ((p[:, 0] > d0 + 1e-3) & (p[:, 0] < d1 - 1e-3) & (p[:, 2] > 1e-3) & (p[:, 2] < dh - 1e-3)
               & (p[:, 1] > -t - 1e-3) & (p[:, 1] < 1e-3))
    p, c = p[~in_door], c[~in_door]
    p = p + rng.normal(0.0, noise, p.shape)
    walls = [((-t, -t), (W + t, 0.0)), ((-t, D), (W + t, D + t)), ((-t, 0.0), (0.0, D)), ((W, 0.0), (W + t, D))]
    return p, c, walls


def in_walls(walls, x, y, door=(1.5, 2.5), z=1.0, door_head=2.1, t=0.3):
    """True where plan point (x, y) lies inside a wall at height z (door cut out)."""
    m = np.zeros(np.shape(x), bool)
    for (x0, y0), (x1, y1) in walls:
        m |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    if z < door_head:
        m &= ~((x > door[0]) & (x < door[1]) & (y > -t) & (y < 0.0))
    return m


def write(path, xyz, rgb=None, **kw):
    from xsection_addon.core.io.readers.ply import write_ply
    write_ply(str(path), xyz, rgb=rgb, **kw)
    return str(path)


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("clouds")


@pytest.fixture(scope="session")
def room(data_dir):
    """(path, xyz, rgb, walls) of the box room as binary PLY with an intensity field."""
    xyz, rgb, walls = box_room()
    intensity = (rgb[:, 0].astype(np.float32) / 255.0)
    path = write(data_dir / "room.ply", xyz, rgb, scalars={"intensity": intensity})
    return path, xyz, rgb, walls


#: a UTM-like offset: 6-7 digit coordinates
GEO_OFFSET = np.array([512345.678, 5401234.567, 250.0])


@pytest.fixture(scope="session")
def geo_room(data_dir):
    """The box room at UTM-sized coordinates, stored as doubles."""
    xyz, rgb, walls = box_room(seed=1)
    path = write(data_dir / "geo_room.ply", xyz + GEO_OFFSET, rgb, double=True)
    return path, xyz + GEO_OFFSET, rgb, walls


@pytest.fixture(scope="session")
def ruin(data_dir):
    """(path, ruin or None): the synthetic ruin (sparse, size 0.5) when xsection_synth.ruins exists."""
    try:
        from xsection_synth import ruins
    except ImportError:
        xyz, rgb, _ = box_room(seed=2)
        return write(data_dir / "ruin_fallback.ply", xyz, rgb), None
    r, cloud = ruins.sample_ruin("sparse", seed=0, size=0.5)
    path = str(data_dir / "ruin.ply")
    ruins.write_cloud(path, cloud)
    return path, r


# -- helpers ------------------------------------------------------------------------------------
def data_snapshot():
    """Names of every data-block an operator could create."""
    kinds = ("objects", "meshes", "materials", "images", "node_groups", "cameras", "collections",
             "lights", "worlds", "scenes")
    return {k: sorted(i.name for i in getattr(bpy.data, k)) for k in kinds}


def texture_lookup(obj, world):
    """RGBA (0..1) of an image quad's texture at world points, through the Blender mesh and its UVs
    (the points must lie on the quad)."""
    from xsection_addon.blender import coords
    bpy.context.view_layer.update()
    mw = coords.matrix_np(obj.matrix_world)
    v = np.array([list(p.co) for p in obj.data.vertices], np.float64) @ mw[:3, :3].T + mw[:3, 3]
    uv = np.empty(8, np.float32)
    obj.data.uv_layers["UVMap"].data.foreach_get("uv", uv)
    assert np.allclose(uv.reshape(4, 2), [[0, 0], [1, 0], [1, 1], [0, 1]])
    o, eu, ev = v[0], v[1] - v[0], v[3] - v[0]
    p = np.asarray(world, np.float64) - o
    s = p @ eu / (eu @ eu)
    t = p @ ev / (ev @ ev)
    n = np.cross(eu, ev)
    assert np.abs(p @ (n / np.linalg.norm(n))).max() < 1e-4, "the points do not lie on the quad"
    mat = obj.data.materials[0]
    img = next(nd.image for nd in mat.node_tree.nodes if nd.type == 'TEX_IMAGE')
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(h, w, 4)                                          # rows bottom-up
    col = np.clip(np.floor(s * w).astype(int), 0, w - 1)
    row = np.clip(np.floor(t * h).astype(int), 0, h - 1)
    return px[row, col]


def pixel_centres_world(cloud, meta, rows, cols, offset=0.0):
    """World points of pixel centres of a section (section.json ``meta``), ``offset`` along the normal."""
    from xsection_addon.blender import coords
    from xsection_addon.core.section.plane import Plane
    g = meta["geotransform"]
    u = g[0] + (np.asarray(cols) + 0.5) * g[1]
    v = g[3] + (np.asarray(rows) + 0.5) * g[5]
    return coords.file_to_world(cloud, Plane.from_dict(meta["plane"]).world(u, v, offset))


def box_grid(lo, hi, spacing):
    """Vertices and quads of a closed box whose six faces are grids of about ``spacing``
    (shared edges give exactly equal coordinates, so the core welds them watertight)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    axes = [np.linspace(lo[k], hi[k], max(2, int(round((hi[k] - lo[k]) / spacing)) + 1)) for k in range(3)]
    verts, quads = [], []
    for k in range(3):                       # faces normal to axis k, at lo and hi
        i, j = [a for a in range(3) if a != k]
        for side, val in ((0, lo[k]), (1, hi[k])):
            a, b = axes[i], axes[j]
            A, B = np.meshgrid(a, b, indexing="ij")
            p = np.empty(A.shape + (3,))
            p[..., i], p[..., j], p[..., k] = A, B, val
            base = sum(len(v) for v in verts)
            verts.append(p.reshape(-1, 3))
            na, nb = len(a), len(b)
            ia, ib = np.meshgrid(np.arange(na - 1), np.arange(nb - 1), indexing="ij")
            v00 = base + ia * nb + ib
            q = np.stack([v00, v00 + nb, v00 + nb + 1, v00 + 1], axis=-1).reshape(-1, 4)
            # outward normals: flip the winding on one side (and for the middle axis)
            if (side == 0) != (k == 1):
                q = q[:, ::-1]
            quads.append(q)
    return np.concatenate(verts), np.concatenate(quads)


def hollow_room(W=3.0, D=2.0, t=0.3, H=1.2, spacing=0.025):
    """A hollow box room: four closed wall boxes (overlapping at the corners), as
    ``(vertices, quads, walls)`` with walls the (lo, hi) plan boxes."""
    boxes = [((-t, -t, 0), (W + t, 0, H)), ((-t, D, 0), (W + t, D + t, H)),
             ((-t, 0, 0), (0, D, H)), ((W, 0, 0), (W + t, D, H))]
    verts, quads = [], []
    n = 0
    for lo, hi in boxes:
        v, q = box_grid(lo, hi, spacing)
        verts.append(v)
        quads.append(q + n)
        n += len(v)
    walls = [((lo[0], lo[1]), (hi[0], hi[1])) for lo, hi in boxes]
    return np.concatenate(verts), np.concatenate(quads), walls


def mesh_object(name, verts, faces):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, v)) for v in verts], [], [tuple(map(int, f)) for f in faces])
    me.update()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def write_las(path, xyz, rgb=None, compress=None, scale=0.001):
    """A LAS/LAZ 1.4 file written with laspy directly (point format 2 with rgb)."""
    import laspy
    h = laspy.LasHeader(point_format=2 if rgb is not None else 0, version="1.2")
    h.scales = np.array([scale] * 3)
    h.offsets = np.floor(np.asarray(xyz).min(axis=0))
    las = laspy.LasData(h)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        las.red, las.green, las.blue = (rgb[:, k].astype(np.uint16) * 257 for k in range(3))
    las.write(str(path), do_compress=str(path).endswith(".laz") if compress is None else compress)
    return str(path)


class _LabelLayout:
    """A stand-in panel layout that records the labels drawn."""

    def __init__(self, log):
        self.log = log
        self.active = self.enabled = True

    def _child(self, *a, **k):
        return _LabelLayout(self.log)

    row = column = box = split = _child

    def prop(self, *a, **k):
        pass

    prop_search = prop

    def operator(self, *a, **k):
        import types
        return types.SimpleNamespace()

    def label(self, **k):
        self.log.append(k.get("text", ""))

    def separator(self, **k):
        pass


def panel_labels(panel_cls, context=None):
    """The label texts a panel's draw() shows in ``context``."""
    import types
    out = []
    panel_cls.draw(types.SimpleNamespace(layout=_LabelLayout(out)), context or bpy.context)
    return out


def iou(a, b):
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


@pytest.fixture(scope="session")
def helpers():
    class H:
        snapshot = staticmethod(data_snapshot)
        iou = staticmethod(iou)
        in_walls = staticmethod(in_walls)
        texture_lookup = staticmethod(texture_lookup)
        pixel_centres_world = staticmethod(pixel_centres_world)
        mesh_object = staticmethod(mesh_object)
        write_las = staticmethod(write_las)
        hollow_room = staticmethod(hollow_room)
        panel_labels = staticmethod(panel_labels)
    return H
