"""Import: counts, attributes, shift, the points modifier, errors that leave the scene as it was."""
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import coords, nodes  # noqa: E402
from xsection_addon.core.io.readers import open_cloud  # noqa: E402


def _import(path, **kw):
    assert bpy.ops.xsection.import_cloud(filepath=path, **kw) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj is not None and obj.xsection.role == 'CLOUD'
    return obj


def test_import_counts_positions_and_attributes(room):
    path, xyz, rgb, _ = room
    obj = _import(path)
    me = obj.data
    assert obj.type == 'MESH' and len(me.vertices) == len(xyz)
    assert len(me.edges) == 0 and len(me.polygons) == 0
    pos = cloud_mod.mesh_points(me)
    assert np.abs(pos - xyz).max() < 1e-5             # small coordinates: no shift
    col = me.color_attributes["Col"]
    assert (col.data_type, col.domain) == ('BYTE_COLOR', 'POINT')
    assert me.color_attributes.active_color_name == "Col"
    assert np.array_equal(cloud_mod.read_byte_colors(me), rgb)
    inten = me.attributes["intensity"]
    assert (inten.data_type, inten.domain) == ('FLOAT', 'POINT')
    vals = np.empty(len(xyz), np.float32)
    inten.data.foreach_get("value", vals)
    assert np.allclose(vals, rgb[:, 0] / 255.0, atol=1e-6)
    assert list(obj[coords.SHIFT_KEY]) == [0.0, 0.0, 0.0]
    assert obj[coords.SOURCE_KEY] == os.path.abspath(path)
    # drawn as points: the Geometry Nodes Mesh-to-Points modifier with a radius and material
    mod = nodes.get_modifier(obj)
    assert mod is not None and any(n.type == 'MESH_TO_POINTS' for n in mod.node_group.nodes)
    assert nodes.get_input(obj, "Radius") == pytest.approx(obj.xsection.cloud.point_radius)
    assert 0.001 <= obj.xsection.cloud.point_radius <= 0.05
    assert nodes.get_input(obj, "Material").name == nodes.POINTS_MATERIAL


def test_evaluated_cloud_is_a_point_cloud(room):
    obj = _import(room[0])
    dg = bpy.context.evaluated_depsgraph_get()
    clouds = [i.object.data for i in dg.object_instances
              if i.is_instance and i.parent and i.parent.original == obj]
    assert clouds and all(type(c).__name__ == "PointCloud" for c in clouds)
    assert sum(len(c.points) for c in clouds) == len(obj.data.vertices)


def test_normals_and_scalars_from_the_ruin(ruin):
    path, r = ruin
    obj = _import(path)
    src = open_cloud(path)
    me = obj.data
    names = set(me.attributes.keys())
    if "normal" in src.attribute_names():
        assert me.attributes["normal"].data_type == 'FLOAT_VECTOR'
        got = np.empty(len(me.vertices) * 3, np.float32)
        me.attributes["normal"].data.foreach_get("vector", got)
        assert np.allclose(got.reshape(-1, 3), src.attribute("normal"), atol=1e-6)
    for name in src.attribute_names():
        if name not in ("rgb", "normal"):
            assert name in names, (name, names)


def test_byte_colour_fast_copy_equals_the_rna_path(room, monkeypatch):
    me = bpy.data.meshes.new("t")
    me.vertices.add(1000)
    rgb = np.random.default_rng(0).integers(0, 256, (1000, 3)).astype(np.uint8)
    cloud_mod.set_byte_colors(me, "fast", rgb)
    monkeypatch.setenv("XSECTION_NO_FASTCOPY", "1")
    cloud_mod.set_byte_colors(me, "slow", rgb)
    assert np.array_equal(cloud_mod.read_byte_colors(me, "slow"), rgb)
    monkeypatch.delenv("XSECTION_NO_FASTCOPY")
    assert np.array_equal(cloud_mod.read_byte_colors(me, "fast"), rgb)


def test_georeferenced_shift_is_float64_on_the_object(geo_room):
    path, xyz, _, _ = geo_room
    obj = _import(path)
    prop = obj[coords.SHIFT_KEY]
    assert prop.typecode == 'd'                       # an IDProperty double array
    shift = np.array(list(prop))
    assert np.array_equal(shift, open_cloud(path).shift)
    assert np.abs(shift - xyz.mean(axis=0)).max() < 200
    local = cloud_mod.mesh_points(obj.data).astype(np.float64)
    assert np.abs(local.max(axis=0)).max() < 1e3      # float32 local coordinates stay small
    assert np.abs(local + shift - xyz).max() < 5e-4   # file = local + shift, to well under 1 mm


def test_import_of_several_files_and_options(room, ruin):
    d = os.path.dirname(room[0])
    files = [{"name": os.path.basename(room[0])}]
    assert bpy.ops.xsection.import_cloud(directory=d, files=files, point_radius=0.02,
                                         display_ratio=0.5) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.xsection.cloud.point_radius == pytest.approx(0.02)
    assert nodes.get_input(obj, "Display Ratio") == pytest.approx(0.5)


@pytest.mark.parametrize("kind", ["missing", "truncated", "empty", "extension", "garbage"])
def test_bad_file_is_cancelled_and_leaves_the_scene_unchanged(tmp_path, room, helpers, kind):
    _import(room[0])                                  # something already in the scene
    before = helpers.snapshot()
    path = tmp_path / f"bad_{kind}.ply"
    if kind == "truncated":
        data = open(room[0], "rb").read()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "extension":
        path = tmp_path / "cloud.foo"          # no reader for .foo
        path.write_text("0 0 0\n")
    elif kind == "garbage":
        path.write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.import_cloud(filepath=str(path))
    msg = str(err.value)
    assert "Error" in msg and "Traceback" not in msg and len(msg.strip().splitlines()) == 1, msg
    assert helpers.snapshot() == before


def test_failure_after_the_mesh_is_built_removes_it(room, helpers, monkeypatch):
    from xsection_addon.blender import scene as xscene
    before = helpers.snapshot()

    def boom(*a, **k):
        raise RuntimeError("simulated failure")
    monkeypatch.setattr(xscene.nodes, "ensure_modifier", boom)
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.import_cloud(filepath=room[0])
    assert "simulated failure" in str(err.value)
    assert helpers.snapshot() == before


def test_section_json_keeps_millimetres_of_a_georeferenced_file(geo_room, tmp_path):
    """A plane placed in Blender (float32 local) comes out in file coordinates to < 1 mm."""
    path, xyz, _, _ = geo_room
    obj = _import(path)
    shift = coords.shift_of(obj)
    assert bpy.ops.xsection.add_section_plane(plane="z=251.234") == {'FINISHED'}
    plane = bpy.context.active_object
    assert plane.matrix_world.translation.z == pytest.approx(251.234 - shift[2], abs=1e-5)
    out = tmp_path / "sec"
    assert bpy.ops.xsection.section(directory=str(out)) == {'FINISHED'}
    meta = json.load(open(out / "section.json"))
    assert meta["plane"]["normal"] == [0.0, 0.0, 1.0]
    assert abs(meta["plane"]["origin"][2] - 251.234) < 1e-6
    assert meta["source"]["shift"] == list(shift)
    g = meta["geotransform"]
    # a plan's geotransform is GIS-like: u = x, v = y in file coordinates, snapped to the pixel
    assert abs(g[0] / g[1] - round(g[0] / g[1])) < 1e-6 and abs(g[3] / g[1] - round(g[3] / g[1])) < 1e-6
    from xsection_addon.core.io.export import read_section
    # the left wall (x in [-0.3, 0] + offset) sits where the geotransform says, in file metres
    GEO = (512345.678, 5401234.567, 250.0)         # conftest.GEO_OFFSET
    mask, _ = read_section(str(out))
    row = int((g[3] - (GEO[1] + 1.5)) / -g[5])
    col = lambda x: int((GEO[0] + x - g[0]) / g[1])
    assert mask[row, col(-0.15)] == 255 and mask[row, col(-0.04)] == 255
    assert mask[row, col(-0.36)] == 0 and mask[row, col(0.06)] == 0
    # the same section straight from the core (float64 all the way) is identical
    from xsection_addon.core.section.pipeline import run_section
    from xsection_addon.core.section.plane import Plane
    res = run_section(path, Plane.axis("z", 251.234), plane.xsection.section.to_params())
    assert res.frame.geotransform == g
    assert np.array_equal(mask, res.mask)


def test_obj_import_plugs_in_through_the_readers(tmp_path):
    rng = np.random.default_rng(5)
    xyz = rng.uniform(0, 3, (500, 3))
    rgb = rng.uniform(0, 1, (500, 3))
    path = tmp_path / "cloud.obj"
    with open(path, "w") as fh:
        for p, c in zip(xyz, rgb):
            fh.write(f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {c[0]:.4f} {c[1]:.4f} {c[2]:.4f}\n")
    obj = _import(str(path))
    assert len(obj.data.vertices) == 500
    assert np.abs(cloud_mod.mesh_points(obj.data) - xyz).max() < 1e-5
    src = open_cloud(str(path))
    if "rgb" in src.attribute_names():
        assert np.array_equal(cloud_mod.read_byte_colors(obj.data), src.attribute("rgb"))


def test_nan_points_are_dropped_with_a_warning(tmp_path, room):
    from xsection_addon.blender import scene as xscene
    from xsection_addon.blender.util import Log
    xyz = room[1][:2000].copy()
    xyz[[3, 50, 700]] = np.nan
    from xsection_addon.core.io.readers.ply import write_ply
    path = tmp_path / "nan.ply"
    write_ply(str(path), xyz, rgb=room[2][:2000])
    log = Log()
    obj = xscene.import_cloud(bpy.context, str(path), log=log)
    assert len(obj.data.vertices) == 1997
    assert any(level == "WARNING" and "3 points" in msg for level, msg in log.messages), log.messages
    assert np.isfinite(cloud_mod.mesh_points(obj.data)).all()


def test_saved_blend_reopens_and_sections_again(room, tmp_path):
    obj = _import(room[0])
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    plane.xsection.section.thickness = 0.35
    assert bpy.ops.xsection.section(directory=str(tmp_path / "a")) == {'FINISHED'}
    cloud_name, plane_name = obj.name, plane.name
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=blend)
    cloud = bpy.data.objects[cloud_name]
    plane = bpy.data.objects[plane_name]
    assert cloud.xsection.role == 'CLOUD' and list(cloud[coords.SHIFT_KEY]) == [0.0, 0.0, 0.0]
    assert plane.xsection.section.thickness == pytest.approx(0.35)
    assert plane.xsection.section.section_object.parent == plane
    assert cloud.xsection.cloud.display_mode == 'BEHIND'
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "b")) == {'FINISHED'}
    assert json.load(open(tmp_path / "b" / "section.json"))["parameters"]["thickness"] == 0.35
