"""Sections: files, the textured cut in the scene (registration), camera and Workbench rasters."""
import json
import os

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import camera as cam_mod  # noqa: E402
from xsection_addon.blender import coords  # noqa: E402
from xsection_addon.core.io.export import read_section  # noqa: E402
from xsection_addon.core.section.pipeline import run_section  # noqa: E402
from xsection_addon.core.section.slab import select_slab  # noqa: E402
from xsection_addon.core.section.raster import rasterize  # noqa: E402


def _cloud_and_plane(path, spec):
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane=spec) == {'FINISHED'}
    return cloud, bpy.context.active_object


def _section(plane, out, **kw):
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(out), **kw) == {'FINISHED'}
    return read_section(str(out))


def test_section_writes_the_cli_files_and_places_the_textured_cut(room, tmp_path):
    path, xyz, rgb, walls = room
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    out = tmp_path / "top"
    mask, meta = _section(plane, out)
    for name in ("mask.png", "section.png", "section.json", "stage_1_raw.png", "stage_9_final.png"):
        assert (out / name).is_file(), name
    assert mask.dtype == np.uint8 and mask.max() == 255
    rgba = cv2.imread(str(out / "section.png"), cv2.IMREAD_UNCHANGED)
    assert rgba.shape == mask.shape + (4,) and np.array_equal(rgba[..., 3] > 0, mask > 0)
    # the same as the CLI / core on the same plane
    res = run_section(path, coords.plane_from_object(plane, cloud), plane.xsection.section.to_params())
    assert np.array_equal(res.mask, mask) and res.frame.geotransform == meta["geotransform"]
    # the section object: a quad at the cut, parented to the plane, textured with section.png
    sec = plane.xsection.section.section_object
    assert sec is not None and sec.parent == plane and sec.xsection.role == 'SECTION'
    assert len(sec.data.vertices) == 4 and len(sec.data.polygons) == 1
    img = next(n.image for n in sec.data.materials[0].node_tree.nodes if n.type == 'TEX_IMAGE')
    assert tuple(img.size) == (mask.shape[1], mask.shape[0])
    assert os.path.samefile(bpy.path.abspath(img.filepath), out / "section.png")
    # corners: exactly the frame's on the plane
    bpy.context.view_layer.update()
    mw = coords.matrix_np(sec.matrix_world)
    got = np.array([list(p.co) for p in sec.data.vertices]) @ mw[:3, :3].T + mw[:3, 3]
    from xsection_addon.core.section.raster import Frame
    frame = Frame.from_geotransform(meta["geotransform"], meta["width"], meta["height"])
    want = coords.frame_corners_world(coords.plane_from_object(plane, cloud), frame, cloud)
    assert np.abs(got - want[[3, 2, 1, 0]]).max() < 1e-4
    # the cut model: only the points behind the plane
    assert cloud.xsection.cloud.display_mode == 'BEHIND' and cloud.xsection.cloud.plane == plane
    assert plane.xsection.section.last_output == str(out)


def _pixel_centres_world(plane, cloud, meta, rows, cols):
    g = meta["geotransform"]
    u = g[0] + (cols + 0.5) * g[1]
    v = g[3] + (rows + 0.5) * g[5]
    from xsection_addon.core.section.plane import Plane
    p = Plane.from_dict(meta["plane"])
    return coords.file_to_world(cloud, p.world(u, v))


def test_registration_world_points_hit_their_texels(ruin, tmp_path, helpers):
    """A world point inside a wall maps to a filled texel, one outside to a transparent one."""
    path, r = ruin
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    mask, meta = _section(plane, tmp_path / "reg")
    sec = plane.xsection.section.section_object
    k = np.ones((5, 5), np.uint8)                     # 2 px either way: "to within a pixel" and then some
    inner = cv2.erode(mask, k) > 0
    outer = cv2.dilate(mask, k) == 0
    rng = np.random.default_rng(0)
    for sel, want in ((inner, 1.0), (outer, 0.0)):
        rows, cols = np.nonzero(sel)
        pick = rng.choice(len(rows), size=min(400, len(rows)), replace=False)
        world = _pixel_centres_world(plane, cloud, meta, rows[pick], cols[pick])
        alpha = helpers.texture_lookup(sec, world)[:, 3]
        assert np.all(alpha == want), (want, np.unique(alpha, return_counts=True))
    if r is not None:                                 # exact ground truth: deep inside the walls
        from xsection_addon.core.section.plane import Plane
        from xsection_addon.core.section.raster import Frame
        frame = Frame.from_geotransform(meta["geotransform"], meta["width"], meta["height"])
        truth = r.section_truth(Plane.from_dict(meta["plane"]), frame)
        deep = cv2.erode(truth, np.ones((7, 7), np.uint8)) > 0
        rows, cols = np.nonzero(deep)
        pick = rng.choice(len(rows), size=min(400, len(rows)), replace=False)
        alpha = helpers.texture_lookup(sec, _pixel_centres_world(plane, cloud, meta, rows[pick], cols[pick]))[:, 3]
        assert np.mean(alpha == 1.0) > 0.99


def test_registration_of_an_oriented_cloud_and_a_rotated_plane(room, tmp_path, helpers):
    """Object transforms on both sides: the texture still sits where the file coordinates say."""
    path, xyz, rgb, walls = room
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    from mathutils import Euler, Matrix
    cloud.matrix_world = Matrix.Translation((3.0, -2.0, 0.5)) @ Euler((0.03, -0.02, 0.6)).to_matrix().to_4x4()
    plane.matrix_world = (cloud.matrix_world @ Matrix.Translation((2.0, 1.5, 1.0))
                          @ Euler((0.0, 0.0, 0.3)).to_matrix().to_4x4())
    mask, meta = _section(plane, tmp_path / "rot")
    pl = coords.plane_from_object(plane, cloud)
    assert abs(pl.normal[2] - 1.0) < 1e-9 and abs(meta["plane"]["origin"][2] - 1.0) < 1e-4
    sec = plane.xsection.section.section_object
    inner = cv2.erode(mask, np.ones((5, 5), np.uint8)) > 0
    rows, cols = np.nonzero(inner)
    world = _pixel_centres_world(plane, cloud, meta, rows[::50], cols[::50])
    assert np.all(helpers.texture_lookup(sec, world)[:, 3] == 1.0)
    # and those points are inside the room's walls in file coordinates
    f = coords.world_to_file(cloud, world)
    assert np.mean(helpers.in_walls(walls, f[:, 0], f[:, 1])) > 0.97


def test_camera_is_fitted_to_the_frame_and_projection_equals_the_core_raster(ruin, tmp_path, helpers):
    path, _ = ruin
    cloud, plane = _cloud_and_plane(path, "y=6.0")
    mask, meta = _section(plane, tmp_path / "cam", method='CAMERA')
    cam = plane.xsection.section.camera
    d = cam.data
    w, h, p = meta["width"], meta["height"], meta["pixel"]
    t = meta["thickness"]
    assert d.type == 'ORTHO' and d.sensor_fit == 'HORIZONTAL'
    assert d.ortho_scale == pytest.approx(w * p, rel=1e-6)
    assert list(d["xsection_resolution"]) == [w, h] and d.shift_x == 0 and d.shift_y == 0
    assert d.clip_end - d.clip_start == pytest.approx(t, abs=1e-5)
    assert meta["source"]["raster"] == "camera-projection"
    # the raw raster through the camera's own matrices vs the core's rasterize on the same frame
    raw_cam = cv2.imread(str(tmp_path / "cam" / "stage_1_raw.png"), cv2.IMREAD_UNCHANGED)
    src_plane = coords.plane_from_object(plane, cloud)
    from xsection_addon.core.io.readers import open_cloud
    from xsection_addon.core.section.raster import Frame
    frame = Frame.from_geotransform(meta["geotransform"], w, h)
    slab = select_slab(open_cloud(path), src_plane, t)
    raw_core = rasterize(frame, slab.u, slab.v)[0]
    score = helpers.iou(raw_cam, raw_core)
    print(f"camera projection vs core raw raster IoU = {score:.6f}")
    assert score >= 0.999
    core = run_section(path, src_plane, plane.xsection.section.to_params())
    assert helpers.iou(mask, core.mask) >= 0.999


def test_workbench_render_raster_agrees_with_the_projection(ruin, tmp_path, helpers):
    path, _ = ruin
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    _section(plane, tmp_path / "proj", method='CAMERA')
    mask_r, meta_r = _section(plane, tmp_path / "rend", method='RENDER')
    assert meta_r["source"]["raster"] == "workbench-render"
    raw_p = cv2.imread(str(tmp_path / "proj" / "stage_1_raw.png"), cv2.IMREAD_UNCHANGED)
    raw_r = cv2.imread(str(tmp_path / "rend" / "stage_1_raw.png"), cv2.IMREAD_UNCHANGED)
    mask_p = cv2.imread(str(tmp_path / "proj" / "mask.png"), cv2.IMREAD_UNCHANGED)
    raw_iou, mask_iou = helpers.iou(raw_p, raw_r), helpers.iou(mask_p, mask_r)
    print(f"Workbench render vs projection IoU: raw {raw_iou:.4f}, final {mask_iou:.4f}")
    assert raw_iou >= 0.98 and mask_iou >= 0.98
    # the temporary raster scene is gone
    assert [s.name for s in bpy.data.scenes] == [bpy.context.scene.name]
    assert not [o for o in bpy.data.objects if o.name.startswith("XS Raster")]


def test_section_of_the_mesh_when_the_source_file_is_gone(room, tmp_path):
    path = tmp_path / "moved.ply"
    path.write_bytes(open(room[0], "rb").read())
    cloud, plane = _cloud_and_plane(str(path), "z=1.0")
    os.remove(path)
    res = bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "m"))
    assert res == {'FINISHED'}
    meta = json.load(open(tmp_path / "m" / "section.json"))
    assert meta["source"]["format"] == "memory" and meta["points_in_slab"] > 0


def test_section_of_a_cloud_without_file(room, tmp_path, helpers):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    cloud.xsection.cloud.use_source = False
    mask, meta = _section(plane, tmp_path / "mesh")
    ref = run_section(room[0], coords.plane_from_object(plane, cloud), plane.xsection.section.to_params())
    assert helpers.iou(mask, ref.mask) > 0.999                # float32 mesh vs file: the same section


def test_panel_settings_reach_the_core(room, tmp_path):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    s = plane.xsection.section
    s.thickness, s.pixel, s.k, s.depth, s.fill_rule = 0.3, 0.025, 2, 2, 'AREA'
    s.max_hole_area = 6.0                              # the wall cavity (~4 m²), not the room (12 m²)
    s.color = (1.0, 0.0, 0.0)
    mask, meta = _section(plane, tmp_path / "p")
    prm = meta["parameters"]
    assert (prm["thickness"], prm["pixel"], prm["k"], prm["depth"], prm["fill_rule"]) == (0.3, 0.025, 2, 2, "area")
    assert prm["max_hole_area"] == 6.0 and 3.5 < meta["stats"]["section_area_m2"] < 5.5
    assert prm["color"] == "#ff0000"
    rgba = cv2.imread(str(tmp_path / "p" / "section.png"), cv2.IMREAD_UNCHANGED)
    assert tuple(rgba[mask > 0][0]) == (0, 0, 255, 255)           # BGRA


def test_resectioning_replaces_the_section_object(room, tmp_path):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    _section(plane, tmp_path / "a")
    _section(plane, tmp_path / "b")
    secs = [o for o in bpy.data.objects if o.xsection.role == 'SECTION']
    assert len(secs) == 1 and secs[0].name == "Section " + plane.name
    assert len([i for i in bpy.data.images if i.name.startswith("Section ")]) == 1


def test_pack_image(room, tmp_path):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    _section(plane, tmp_path / "pk", pack=True)
    sec = plane.xsection.section.section_object
    img = next(n.image for n in sec.data.materials[0].node_tree.nodes if n.type == 'TEX_IMAGE')
    assert img.packed_file is not None


@pytest.mark.parametrize("case", ["empty_slab", "bad_folder", "no_plane"])
def test_failed_section_is_reported_and_changes_nothing(room, tmp_path, helpers, case):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    cam = plane.xsection.section.camera
    kw = {"plane": plane.name, "directory": str(tmp_path / "x")}
    if case == "empty_slab":
        plane.location.z = 100.0
    elif case == "bad_folder":
        blocker = tmp_path / "file"
        blocker.write_text("not a folder")
        kw["directory"] = str(blocker / "sub")
    else:
        kw["plane"] = "no such plane"
    mode = cloud.xsection.cloud.display_mode
    bpy.context.view_layer.update()                   # the camera follows its plane
    cam_before = (cam.matrix_world.copy(), cam.data.ortho_scale)
    before = helpers.snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.section(**kw)
    msg = str(err.value)
    assert "Traceback" not in msg and len(msg.strip().splitlines()) == 1, msg
    assert {"empty_slab": "empty slab", "bad_folder": "cannot write",
            "no_plane": "no section plane"}[case] in msg
    assert helpers.snapshot() == before
    assert cloud.xsection.cloud.display_mode == mode
    assert plane.xsection.section.section_object is None
    assert cam.matrix_world == cam_before[0] and cam.data.ortho_scale == cam_before[1]


def test_section_through_a_custom_plane(room, tmp_path):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(axis='CUSTOM', origin="2,1.5,1", normal="1,1,0") == {'FINISHED'}
    plane = bpy.context.active_object
    mask, meta = _section(plane, tmp_path / "c")
    n = np.array(meta["plane"]["normal"])
    assert np.allclose(n, [2 ** -0.5, 2 ** -0.5, 0], atol=1e-6)
    assert mask.any()


def test_fit_camera_operator_frames_the_cloud(room):
    cloud, plane = _cloud_and_plane(room[0], "z=1.0")
    assert bpy.ops.xsection.fit_camera(plane=plane.name) == {'FINISHED'}
    sc = bpy.context.scene
    cam = plane.xsection.section.camera
    assert sc.camera == cam
    w, h = list(cam.data["xsection_resolution"])
    assert (sc.render.resolution_x, sc.render.resolution_y) == (w, h)
    # every cloud corner projects inside the camera view
    bpy.context.view_layer.update()
    pv = cam_mod.camera_matrices(cam, w, h)
    bb = coords.object_bounds_world(cloud)
    bb[:, 2] = 1.0                                    # on the plane, inside the clip range
    col, row, inside, _ = cam_mod.project_points(pv, bb, w, h)
    assert inside.all()


@pytest.mark.parametrize("method", ["CORE", "CAMERA"])
def test_auto_parameters_through_the_panel(ruin, tmp_path, method):
    path, _ = ruin
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    s = plane.xsection.section
    s.auto = True
    s.auto_thickness = method == "CORE"
    mask, meta = _section(plane, tmp_path / method, method=method)
    assert meta["auto"] is not None and meta["parameters"]["auto"] is True
    assert meta["parameters"]["k"] >= 1 and mask.any()
    if method == "CAMERA":
        assert meta["parameters"]["thickness"] == pytest.approx(s.thickness)


def test_second_section_of_the_family_reuses_the_source_and_the_frame(room, tmp_path, monkeypatch):
    """Moving the plane along its normal and sectioning again: the open file (with what it
    learnt) and the frame are kept, and the operator report says so; the result is the
    core's section on that frame."""
    from xsection_addon.blender import section as sec_mod
    from xsection_addon.core.section.params import SectionParams
    from collections import OrderedDict
    monkeypatch.setattr(sec_mod, "_OPEN", OrderedDict())       # nothing kept from other tests
    monkeypatch.setattr(sec_mod, "_LAST", {})
    path = room[0]
    cloud, plane = _cloud_and_plane(path, "z=1.0")
    opened = []
    real = sec_mod.open_cloud
    monkeypatch.setattr(sec_mod, "open_cloud", lambda p: opened.append(p) or real(p))
    reports = []
    monkeypatch.setattr(sec_mod.Log, "info", lambda self, m: reports.append(m) or self.messages.append(("INFO", m)))
    mask1, meta1 = _section(plane, tmp_path / "a")
    assert not any(m.startswith("reused") for m in reports)
    plane.location.z += 0.2                                   # the same family, moved
    bpy.context.view_layer.update()
    reports.clear()
    mask2, meta2 = _section(plane, tmp_path / "b")
    assert len(opened) == 1                                   # the file was opened once
    said = [m for m in reports if m.startswith("reused")]
    assert len(said) == 1 and "the open file" in said[0] and "the frame" in said[0], reports
    assert meta2["geotransform"] == meta1["geotransform"] and mask2.shape == mask1.shape
    assert meta2["parameters"]["frame"] is None
    p = plane.xsection.section.to_params()
    want = run_section(path, coords.plane_from_object(plane, cloud),
                       SectionParams(**{**p.as_dict(), "frame": [meta1["frame"][k] for k in
                                                                 ("u_min", "v_min", "u_max", "v_max")]}))
    assert np.array_equal(want.mask, mask2)
    # another family (a vertical plane): a frame of its own
    reports.clear()
    assert bpy.ops.xsection.add_section_plane(plane="x=2.0") == {'FINISHED'}
    other = bpy.context.active_object
    _, meta3 = _section(other, tmp_path / "c")
    said = [m for m in reports if m.startswith("reused")]
    assert said and "the open file" in said[0] and "the frame" not in said[0]
