"""Orientation, view presets, plane stepping, the live preview (slab / behind) and the gizmos."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import coords, nodes, orient  # noqa: E402


def _rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _evaluated_counts(obj):
    """{material name: points} of the cloud's evaluated (Geometry Nodes) point clouds."""
    dg = bpy.context.evaluated_depsgraph_get()
    out = {}
    for inst in dg.object_instances:
        if inst.is_instance and inst.parent and inst.parent.original == obj:
            mats = [s.material.name for s in inst.object.material_slots if s.material]
            key = mats[0] if mats else ""
            if " palette " in key:               # the Solid colours' palette: the points material
                key = nodes.POINTS_MATERIAL
            out[key] = out.get(key, 0) + len(inst.object.data.points)
    return out


def test_auto_orient_levels_and_squares_a_tilted_room(tmp_path, room):
    path, xyz, rgb, _ = room
    tilt = _rot(2, 27.0) @ _rot(0, 4.0) @ _rot(1, -3.0)        # turn the walls, tip the ground
    from xsection_addon.core.io.readers.ply import write_ply
    p = str(tmp_path / "tilted.ply")
    write_ply(p, xyz @ tilt.T + [10.0, 20.0, 5.0], rgb=rgb)
    assert bpy.ops.xsection.import_cloud(filepath=p) == {'FINISHED'}
    obj = bpy.context.active_object
    before = cloud_mod.mesh_points(obj.data).copy()
    assert bpy.ops.xsection.auto_orient() == {'FINISHED'}
    m = coords.matrix_np(obj.matrix_world)[:3, :3]
    total = m @ tilt                                    # file axes of the room -> world
    # the room's up is world up; its walls lie along world X / Y (a multiple of 90°)
    assert np.degrees(np.arccos(min(1.0, total[2, 2]))) < 0.5
    yaw = np.degrees(np.arctan2(total[1, 0], total[0, 0]))
    assert abs((yaw + 45) % 90 - 45) < 0.5, yaw
    assert np.array_equal(cloud_mod.mesh_points(obj.data), before)    # the data is untouched
    assert np.allclose(np.linalg.det(m), 1.0)


def test_orient_module_on_normals_and_without():
    rng = np.random.default_rng(3)
    # ground plane + two wall directions, rotated
    g = np.c_[rng.uniform(0, 10, 4000), rng.uniform(0, 8, 4000), rng.normal(0, 0.005, 4000)]
    w1 = np.c_[rng.uniform(0, 10, 3000), np.full(3000, 0.0), rng.uniform(0, 3, 3000)]
    w2 = np.c_[np.full(3000, 10.0), rng.uniform(0, 8, 3000), rng.uniform(0, 3, 3000)]
    pts = np.vstack([g, w1, w2])
    nrm = np.vstack([np.tile([0, 0, 1.0], (4000, 1)), np.tile([0, -1.0, 0], (3000, 1)),
                     np.tile([1.0, 0, 0], (3000, 1))])
    rot = _rot(2, -33.0) @ _rot(1, 5.0)
    for normals in (None, nrm @ rot.T):
        o = orient.auto_orient(pts @ rot.T, normals)
        total = o.rotation @ rot
        assert abs(total[2, 2]) > np.cos(np.radians(0.3))
        yaw = np.degrees(np.arctan2(total[1, 0], total[0, 0]))
        assert abs((yaw + 45) % 90 - 45) < 0.5, (normals is None, yaw, o.method)


def test_auto_orient_translate_to_origin(room):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    obj = bpy.context.active_object
    assert bpy.ops.xsection.auto_orient(translate_to_origin=True) == {'FINISHED'}
    bpy.context.view_layer.update()
    bb = coords.object_bounds_world(obj)
    c = (bb.min(axis=0) + bb.max(axis=0)) / 2
    assert abs(c[0]) < 0.05 and abs(c[1]) < 0.05
    assert abs(bb[:, 2].min()) < 0.05                   # the ground at z = 0


@pytest.mark.parametrize("view,normal,u", [("TOP", (0, 0, 1), (1, 0, 0)), ("FRONT", (0, 1, 0), (-1, 0, 0)),
                                           ("SIDE", (1, 0, 0), (0, 1, 0))])
def test_view_presets_place_plane_and_camera(room, view, normal, u):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.view_preset(view=view) == {'FINISHED'}
    plane = bpy.context.active_object
    assert plane.xsection.role == 'PLANE' and plane.xsection.section.cloud == cloud
    m = coords.matrix_np(plane.matrix_world)
    assert np.allclose(m[:3, 2], normal, atol=1e-6) and np.allclose(m[:3, 0], u, atol=1e-6)
    p = coords.plane_from_object(plane, cloud)
    assert p.name == {"TOP": "top", "FRONT": "front", "SIDE": "side"}[view]
    cam = plane.xsection.section.camera
    assert bpy.context.scene.camera == cam and cam.data.type == 'ORTHO'
    bpy.context.view_layer.update()
    assert np.allclose(coords.matrix_np(cam.matrix_world)[:3, 2], normal, atol=1e-6)  # looks along -n
    # a second preset re-uses the plane
    assert bpy.ops.xsection.view_preset(view='TOP') == {'FINISHED'}
    assert [o.xsection.role for o in bpy.data.objects].count('PLANE') == 1


def test_step_forward_and_back(room):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="y=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    plane.xsection.section.step = 0.25
    y0 = plane.matrix_world.translation.y
    assert bpy.ops.xsection.step_plane(direction='FORWARD') == {'FINISHED'}
    assert plane.matrix_world.translation.y == pytest.approx(y0 + 0.25, abs=1e-6)
    assert bpy.ops.xsection.step_plane(direction='BACK', distance=1.0) == {'FINISHED'}
    assert plane.matrix_world.translation.y == pytest.approx(y0 - 0.75, abs=1e-6)
    assert coords.plane_from_object(plane, plane.xsection.section.cloud).origin[1] == pytest.approx(0.25)


def test_live_preview_slab_and_behind(room):
    path, xyz, _, _ = room
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    pts = cloud_mod.mesh_points(cloud.data)
    assert _evaluated_counts(cloud) == {nodes.POINTS_MATERIAL: len(pts)}
    assert bpy.ops.xsection.display_mode(mode='SLAB') == {'FINISHED'}
    got = _evaluated_counts(cloud)
    assert got[nodes.SLAB_MATERIAL] == np.count_nonzero(np.abs(pts[:, 2] - 1.0) <= 0.25)
    # driven by the plane object: thickness and position, no operator in between
    plane.xsection.section.thickness = 0.1
    plane.location.z = 1.6
    got = _evaluated_counts(cloud)
    assert got[nodes.SLAB_MATERIAL] == np.count_nonzero(np.abs(pts[:, 2] - 1.6) <= 0.05)
    assert bpy.ops.xsection.display_mode(mode='BEHIND') == {'FINISHED'}
    assert sum(_evaluated_counts(cloud).values()) == np.count_nonzero(pts[:, 2] <= 1.6)
    # a rotated plane: behind = negative signed distance along its normal
    from mathutils import Euler
    plane.rotation_euler = Euler((0.0, np.radians(90.0), 0.0))       # normal +X
    plane.location = (2.0, 1.0, 1.0)
    assert sum(_evaluated_counts(cloud).values()) == np.count_nonzero(pts[:, 0] <= 2.0)
    assert bpy.ops.xsection.display_mode(mode='ALL') == {'FINISHED'}
    assert sum(_evaluated_counts(cloud).values()) == len(pts)


def test_display_ratio_thins_the_drawing(room):
    assert bpy.ops.xsection.import_cloud(filepath=room[0], display_ratio=0.25) == {'FINISHED'}
    cloud = bpy.context.active_object
    n = sum(_evaluated_counts(cloud).values())
    assert abs(n / len(cloud.data.vertices) - 0.25) < 0.02


def test_display_modes_need_a_plane(room):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    with pytest.raises(RuntimeError, match="need a section plane"):
        bpy.ops.xsection.display_mode(mode='BEHIND')


def test_gizmo_group_polls_on_section_planes_only(room):
    from xsection_addon.blender.gizmos import XSECTION_GGT_section_plane as G
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert not G.poll(bpy.context)
    assert bpy.ops.xsection.add_section_plane() == {'FINISHED'}
    assert G.poll(bpy.context)
    plane = bpy.context.active_object
    # the thickness handle's get / set go through the plane's setting (and so the preview)
    G._set_half(0.2)
    assert plane.xsection.section.thickness == pytest.approx(0.4)
    assert G._get_half() == pytest.approx(0.2)
    cloud = plane.xsection.section.cloud
    assert nodes.get_input(cloud, "Thickness") == pytest.approx(0.4)
