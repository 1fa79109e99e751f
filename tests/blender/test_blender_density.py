"""Density analysis in the scene: spacing attributes, statistics, the Sparse display, the slice map."""
import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import nodes  # noqa: E402
from xsection_addon.core.analysis import density as dn  # noqa: E402
from xsection_addon.core.neighbours import nn_distance  # noqa: E402


def _import(path, **kw):
    assert bpy.ops.xsection.import_cloud(filepath=path, **kw) == {'FINISHED'}
    return bpy.context.active_object


def _evaluated_points(cloud):
    """{material name: point count} of the cloud's evaluated point instances."""
    dg = bpy.context.evaluated_depsgraph_get()
    out = {}
    for inst in dg.object_instances:
        if inst.is_instance and inst.parent and inst.parent.original == cloud:
            d = inst.object.data
            if type(d).__name__ == "PointCloud" and len(d.points):
                name = d.materials[0].name if len(d.materials) and d.materials[0] else ""
                if " palette " in name:          # the Solid colours' palette: the points material
                    name = nodes.POINTS_MATERIAL
                out[name] = out.get(name, 0) + len(d.points)
    return out


def test_density_writes_spacing_attributes_and_statistics(room, helpers):
    path, xyz, _, _ = room
    cloud = _import(path)
    assert bpy.ops.xsection.density() == {'FINISHED'}
    me = cloud.data
    sp = me.attributes[nodes.SPACING_ATTR]
    sparse = me.attributes[nodes.SPARSE_ATTR]
    assert (sp.data_type, sp.domain, len(sp.data)) == ('FLOAT', 'POINT', len(xyz))
    assert (sparse.data_type, sparse.domain, len(sparse.data)) == ('BOOLEAN', 'POINT', len(xyz))
    got = cloud_mod.get_point_attribute(me, nodes.SPACING_ATTR)
    flags = cloud_mod.get_point_attribute(me, nodes.SPARSE_ATTR, bool)
    # the core's nearest-neighbour spacing of the same points, and its key-4 rule
    want, want_sparse, thr = dn.highlight_sparse(cloud_mod.mesh_points(me))
    assert np.allclose(got, want, atol=1e-7)
    assert np.array_equal(flags, want_sparse) and flags.any() and not flags.all()
    info = cloud["xsection_density"]
    assert info["used"] == "mesh" and info["points"] == len(xyz) and not info["sampled"]
    assert info["threshold_m"] == pytest.approx(thr, rel=1e-6)
    assert info["threshold_m"] == pytest.approx(0.75 * info["max_m"], rel=1e-4)
    assert info["sparse_shown"] == int(flags.sum())
    assert 0.005 < info["median_m"] < 0.05 and info["mode_m"] <= info["p75_m"] <= info["max_m"]
    assert info["peak_points_per_m3"] > 0
    # the panel shows them
    from xsection_addon.blender import ui
    labels = helpers.panel_labels(ui.XSECTION_PT_density)
    for key, label in (("mode_m", "mode"), ("median_m", "median"), ("mean_m", "mean"), ("p75_m", "p75"),
                       ("max_m", "max")):
        assert f"{label}: {info[key] * 100:.2f} cm" in labels, labels
    assert any(t.startswith("peak density:") and "points/m³" in t for t in labels)


def test_sparse_display_colours_exactly_the_sparse_points(room):
    cloud = _import(room[0])
    with pytest.raises(RuntimeError, match="run Density first"):
        bpy.ops.xsection.display_mode(mode='SPARSE')
    assert bpy.ops.xsection.density(fraction=0.5) == {'FINISHED'}
    n_sparse = cloud["xsection_density"]["sparse_shown"]
    assert cloud["xsection_density"]["fraction"] == pytest.approx(0.5)
    assert bpy.ops.xsection.display_mode(mode='SPARSE') == {'FINISHED'}
    assert nodes.get_input(cloud, "Mode") == nodes.MODES['SPARSE']
    pts = _evaluated_points(cloud)
    assert pts.get(nodes.SPARSE_MATERIAL) == n_sparse > 0
    assert pts.get(nodes.POINTS_MATERIAL) == len(cloud.data.vertices) - n_sparse
    assert bpy.ops.xsection.display_mode(mode='ALL') == {'FINISHED'}
    assert nodes.SPARSE_MATERIAL not in _evaluated_points(cloud)


def test_an_older_points_modifier_is_upgraded_for_the_sparse_display(room):
    cloud = _import(room[0], point_radius=0.013)
    ng = nodes.get_modifier(cloud).node_group
    ng.interface.remove(next(i for i in ng.interface.items_tree if i.name == "Sparse Material"))
    assert "Sparse Material" not in nodes._identifiers(ng)         # as saved by an earlier version
    assert bpy.ops.xsection.density() == {'FINISHED'}
    assert bpy.ops.xsection.display_mode(mode='SPARSE') == {'FINISHED'}
    assert "Sparse Material" in nodes._identifiers(nodes.get_modifier(cloud).node_group)
    assert nodes.get_input(cloud, "Radius") == pytest.approx(0.013)
    assert _evaluated_points(cloud).get(nodes.SPARSE_MATERIAL) == cloud["xsection_density"]["sparse_shown"]
    assert len([g for g in bpy.data.node_groups if g.name.startswith("XSection " + cloud.name)]) == 1


def test_density_of_a_proxy_is_measured_against_its_file(room, tmp_path):
    path, xyz, _, _ = room
    cloud = _import(path, max_points=20000)
    assert 18000 < len(cloud.data.vertices) <= 20000         # a Bernoulli sample, at most max_points
    assert bpy.ops.xsection.density(directory=str(tmp_path / "d")) == {'FINISHED'}
    info = cloud["xsection_density"]
    assert info["used"] == "source" and info["points"] == len(xyz)
    idx = cloud_mod.get_point_attribute(cloud.data, cloud_mod.SOURCE_INDEX_ATTR, np.int64)
    got = cloud_mod.get_point_attribute(cloud.data, nodes.SPACING_ATTR)
    from xsection_addon.core.io.readers import open_cloud
    full = open_cloud(path).local_xyz()
    assert np.allclose(got, nn_distance(full, idx), atol=1e-7)   # the file's spacing, not the proxy's
    # the proxy's own spacing is much larger
    assert np.median(nn_distance(cloud_mod.mesh_points(cloud.data))) > 1.5 * np.median(got)
    meta = json.load(open(tmp_path / "d" / "density.json"))
    assert meta["source"]["points"] == len(xyz)
    for name in ("spacing_histogram.png", "sparse_points.ply"):
        assert (tmp_path / "d" / name).is_file()


def test_slice_spacing_map_at_the_cut(room, tmp_path, helpers):
    cloud = _import(room[0])
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    assert bpy.ops.xsection.density(slice_map=True, plane=plane.name) == {'FINISHED'}
    obj = bpy.data.objects["Spacing " + plane.name]
    assert obj.xsection.role == 'OVERLAY' and obj.parent == plane
    info = cloud["xsection_density"]
    assert info["slice_bridge_m"] > 0 and "slice_free_ends" in info
    img = next(n.image for n in obj.data.materials[0].node_tree.nodes if n.type == 'TEX_IMAGE')
    assert img.packed_file is not None
    # the map's opaque texels are where the slab has points: the walls at z = 1
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    alpha = px.reshape(img.size[1], img.size[0], 4)[::-1, :, 3]
    assert 0.02 < np.mean(alpha == 1.0) < 0.6


@pytest.mark.parametrize("case", ["sample", "no_cloud", "tiny", "bad_folder"])
def test_failed_density_is_reported_and_changes_nothing(room, tmp_path, helpers, case):
    kw = {}
    if case == "sample":
        _import(room[0])
        kw = {"sample": 1}
    elif case == "bad_folder":
        _import(room[0])
        (tmp_path / "file").write_text("not a folder")
        kw = {"directory": str(tmp_path / "file" / "sub")}
    elif case == "tiny":
        from xsection_addon.core.io.readers.ply import write_ply
        write_ply(str(tmp_path / "one.ply"), np.zeros((1, 3)))
        _import(str(tmp_path / "one.ply"))
    before = helpers.snapshot()
    attrs = {o.name: sorted(o.data.attributes.keys()) for o in bpy.data.objects if o.type == 'MESH'}
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.density(**kw)
    msg = str(err.value)
    assert "Traceback" not in msg and len(msg.strip().splitlines()) == 1, msg
    assert {"sample": "at least 2 points", "no_cloud": "no point cloud", "tiny": "fewer than 2",
            "bad_folder": "cannot write"}[case] in msg
    assert helpers.snapshot() == before
    assert {o.name: sorted(o.data.attributes.keys()) for o in bpy.data.objects if o.type == 'MESH'} == attrs
    assert not any("xsection_density" in o for o in bpy.data.objects)
