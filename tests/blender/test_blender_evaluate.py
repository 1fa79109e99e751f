"""Mesh evaluation in the scene: a hollow box room mesh against its own vertices' point section."""
import json

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.core.analysis.meshsection import evaluate_mesh  # noqa: E402
from xsection_addon.core.cloud import PointCloud  # noqa: E402
from xsection_addon.core.section.plane import Plane  # noqa: E402


@pytest.fixture(scope="module")
def room_mesh(data_dir, helpers):
    """(vertices, quads, walls) of the hollow room and its vertices as a PLY cloud."""
    v, q, walls = helpers.hollow_room()
    from xsection_addon.core.io.readers.ply import write_ply
    path = str(data_dir / "mesh_room_vertices.ply")
    write_ply(path, v)
    return v, q, walls, path


def _scene(room_mesh, helpers, spec="z=0.6"):
    v, q, walls, path = room_mesh
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane=spec) == {'FINISHED'}
    plane = bpy.context.active_object
    s = plane.xsection.section
    s.thickness, s.pixel, s.k, s.depth = 0.1, 0.02, 1, 2
    mesh = helpers.mesh_object("room mesh", v, q)
    return cloud, plane, mesh


def test_evaluate_writes_files_reports_iou_and_shows_the_overlay(room_mesh, tmp_path, helpers):
    cloud, plane, mesh = _scene(room_mesh, helpers)
    plane.xsection.drawing.eval_mesh = mesh
    out = tmp_path / "ev"
    assert bpy.ops.xsection.evaluate(plane=plane.name, directory=str(out)) == {'FINISHED'}
    for name in ("evaluation.json", "point_mask.png", "mesh_mask.png", "overlay.png"):
        assert (out / name).is_file(), name
    meta = json.load(open(out / "evaluation.json"))
    ev = plane["xsection_evaluation"]
    assert ev["mesh"] == mesh.name and ev["iou"] == pytest.approx(meta["iou"])
    assert (ev["fp"], ev["fn"], ev["intersection"]) == (meta["fp"], meta["fn"], meta["intersection"])
    assert meta["iou"] > 0.9 and meta["reference"]["loops"] >= 1 and meta["reference"]["open_chains"] == 0
    assert meta["source"]["used"] == "mesh" and meta["source"]["blender_object"] == mesh.name
    # the same numbers as the core on the same mesh and plane
    v, q, _, _ = room_mesh
    tri = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    ref = evaluate_mesh(PointCloud(xyz=v, faces=tri), Plane.axis("z", 0.6), plane.xsection.section.to_params())
    assert ref.metrics["iou"] == pytest.approx(meta["iou"], abs=1e-9)
    # the mesh section is the wall ring: 4 walls 0.3 m thick around a 3 x 2 m room
    mesh_mask = cv2.imread(str(out / "mesh_mask.png"), cv2.IMREAD_GRAYSCALE)
    assert np.count_nonzero(mesh_mask) * 0.02 ** 2 == pytest.approx(3.6 * 2.6 - 3.0 * 2.0, rel=0.03)
    # the overlay at the cut, registered to the evaluation's frame
    obj = bpy.data.objects["Evaluation " + plane.name]
    assert obj.xsection.role == 'OVERLAY' and obj.parent == plane
    overlay = cv2.cvtColor(cv2.imread(str(out / "overlay.png")), cv2.COLOR_BGR2RGB)
    rng = np.random.default_rng(0)
    from xsection_addon.blender.analysis import _front_offset
    off = _front_offset(meta["frame"]["pixel"] if "pixel" in meta["frame"] else 0.02)
    for colour in ((0, 160, 0), (220, 0, 0), (0, 90, 255)):
        rows, cols = np.nonzero(np.all(np.abs(overlay.astype(int) - colour) < 60, axis=2))
        if not len(rows):
            continue
        pick = rng.choice(len(rows), size=min(200, len(rows)), replace=False)
        world = helpers.pixel_centres_world(cloud, meta, rows[pick], cols[pick], off)
        rgba = helpers.texture_lookup(obj, world)
        assert np.all(rgba[:, 3] == 1.0)
        assert np.allclose(rgba[:, :3] * 255, overlay[rows[pick], cols[pick]], atol=1.5)
    rows, cols = np.nonzero(np.all(overlay == 255, axis=2))
    pick = rng.choice(len(rows), size=200, replace=False)
    world = helpers.pixel_centres_world(cloud, meta, rows[pick], cols[pick], off)
    assert np.all(helpers.texture_lookup(obj, world)[:, 3] == 0.0)       # neither: transparent
    # the panel shows the numbers
    from xsection_addon.blender import ui
    drawn = helpers.panel_labels(ui.XSECTION_PT_evaluation)
    assert any(f"IoU {meta['iou']:.4f}" in t for t in drawn) and any("FP" in t and "FN" in t for t in drawn)


def test_default_folder_is_next_to_the_section_files(room_mesh, tmp_path, helpers):
    cloud, plane, mesh = _scene(room_mesh, helpers)
    plane.xsection.section.directory = str(tmp_path / "sec")
    assert bpy.ops.xsection.section(plane=plane.name) == {'FINISHED'}
    mesh.select_set(True)
    bpy.context.view_layer.objects.active = mesh                # the selected mesh, the only plane
    assert bpy.ops.xsection.evaluate(mesh_rule='EVENODD', show_overlay=False) == {'FINISHED'}
    assert (tmp_path / "sec" / "evaluation" / "evaluation.json").is_file()
    assert (tmp_path / "sec" / "section.json").is_file()              # the section's files stay
    meta = json.load(open(tmp_path / "sec" / "evaluation" / "evaluation.json"))
    assert meta["reference"]["rule"] == "evenodd"
    assert "Evaluation " + plane.name not in bpy.data.objects


@pytest.mark.parametrize("case", ["no_faces", "no_mesh", "empty_slab"])
def test_failed_evaluation_is_reported_and_changes_nothing(room_mesh, tmp_path, helpers, case):
    cloud, plane, mesh = _scene(room_mesh, helpers)
    kw = {"plane": plane.name, "directory": str(tmp_path / "ev"), "mesh": mesh.name}
    if case == "no_faces":
        kw["mesh"] = helpers.mesh_object("points only", room_mesh[0][:100], []).name
    elif case == "no_mesh":
        kw.pop("mesh")
        bpy.context.view_layer.objects.active = plane
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
    else:
        plane.location.z = 50.0
    before = helpers.snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.evaluate(**kw)
    msg = str(err.value)
    assert "Traceback" not in msg and len(msg.strip().splitlines()) == 1, msg
    assert {"no_faces": "has no faces", "no_mesh": "no mesh to evaluate", "empty_slab": "empty slab"}[case] in msg
    assert helpers.snapshot() == before
    assert "xsection_evaluation" not in plane and not (tmp_path / "ev").exists()


# -- Compare with Mesh: a cloud against a separate model --------------------------------------
def _interior_scan(helpers, W=3.0, D=2.0, H=1.2, spacing=0.01, seed=0):
    """Points on the room side of hollow_room()'s walls only (a scanner inside), and the floor."""
    rng = np.random.default_rng(seed)
    pts = []
    for axis, c, span in ((0, 0.0, D), (0, W, D), (1, 0.0, W), (1, D, W)):
        n = int(span * H / spacing ** 2)
        a, z = rng.uniform(0, span, n), rng.uniform(0, H, n)
        pts.append(np.c_[np.full(n, c), a, z] if axis == 0 else np.c_[a, np.full(n, c), z])
    n = int(W * D / spacing ** 2 / 4)
    pts.append(np.c_[rng.uniform(0, W, n), rng.uniform(0, D, n), np.zeros(n)])
    p = np.concatenate(pts)
    return p + rng.normal(0, 0.002, p.shape)


def test_compare_with_mesh_writes_files_and_reports_the_seen_boundary(tmp_path, helpers):
    from xsection_addon.core.io.readers.ply import write_ply
    path = str(tmp_path / "scan.ply")
    write_ply(path, _interior_scan(helpers))
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=0.6") == {'FINISHED'}
    plane = bpy.context.active_object
    plane.xsection.section.subpixel = False          # a face seen from one side is a 1-2 px line
    v, q, walls = helpers.hollow_room()
    model = helpers.mesh_object("room model", v, q)
    before = helpers.snapshot()
    out = tmp_path / "cmp"
    assert bpy.ops.xsection.compare_mesh(plane=plane.name, mesh=model.name, directory=str(out)) == {'FINISHED'}
    for name in ("evaluation.json", "point_mask.png", "mesh_mask.png", "overlay.png", "boundary.png",
                 "boundary_histogram.png"):
        assert (out / name).is_file(), name
    meta = json.load(open(out / "evaluation.json"))
    cmp = plane["xsection_comparison"]
    assert meta["mode"] == "model" and meta["reference"]["model"]["blender_object"] == model.name
    assert meta["source"]["used"] == "source" and cmp["iou"] == pytest.approx(meta["iou"])
    assert (cmp["fp"], cmp["fn"]) == (meta["fp"], meta["fn"]) and cmp["iou"] < 0.5
    b = meta["boundary_distance"]
    assert 0.3 < cmp["seen_share"] < 0.6 and cmp["median_m"] <= 0.021 and cmp["within_5cm"] > 0.9
    assert b["all_reference"]["p95_m"] > 0.25                  # the outer faces, 0.3 m away, unseen
    obj = bpy.data.objects["Comparison " + plane.name]
    assert obj.xsection.role == 'OVERLAY' and obj.parent == plane
    new = {k: sorted(set(v) - set(before[k])) for k, v in helpers.snapshot().items()}
    assert new["objects"] == ["Comparison " + plane.name]
    labels = helpers.panel_labels(__import__("xsection_addon.blender.ui", fromlist=["x"]).XSECTION_PT_evaluation)
    assert any("boundary where seen" in t for t in labels)


def test_compare_with_mesh_errors_change_nothing(tmp_path, helpers):
    from xsection_addon.core.io.readers.ply import write_ply
    path = str(tmp_path / "scan.ply")
    write_ply(path, _interior_scan(helpers))
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=0.6") == {'FINISHED'}
    plane = bpy.context.active_object
    flat = helpers.mesh_object("points only", np.random.default_rng(0).random((50, 3)), [])
    before = helpers.snapshot()
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.xsection.compare_mesh(plane=plane.name, mesh=flat.name, directory=str(tmp_path / "x"))
    with pytest.raises(RuntimeError, match="no mesh"):
        bpy.ops.xsection.compare_mesh(plane=plane.name, directory=str(tmp_path / "y"))
    assert helpers.snapshot() == before and not (tmp_path / "x").exists() and "xsection_comparison" not in plane


def test_compare_the_snack_scan_with_its_ifc_model(tmp_path):
    """The real interior scan and its IFC model, the model brought in with Blender's own PLY
    importer: the same numbers as the command line's evaluate --mesh."""
    import os
    from xsection_addon.core.analysis.meshsection import evaluate_model
    from xsection_addon.core.section.params import SectionParams
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    shared = os.path.normpath(os.path.join(root, "..", "shared", "data"))
    scan, model = (os.path.join(shared, n) for n in ("snack_ifc_scan_15mm.ply", "snack_ifc_model.ply"))
    if not (os.path.isfile(scan) and os.path.isfile(model)):
        pytest.skip(f"the snack scan and model are not in {shared} (../shared/data: only in the project's CI)")
    assert bpy.ops.wm.ply_import(filepath=model) == {'FINISHED'}
    mesh = bpy.context.active_object
    assert mesh.type == 'MESH' and len(mesh.data.polygons) > 10000
    assert bpy.ops.xsection.import_cloud(filepath=scan) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=2.5") == {'FINISHED'}
    plane = bpy.context.active_object
    assert bpy.ops.xsection.compare_mesh(plane=plane.name, mesh=mesh.name,
                                         directory=str(tmp_path / "cmp")) == {'FINISHED'}
    cmp = plane["xsection_comparison"]
    core = evaluate_model(scan, model, Plane.axis("z", 2.5), SectionParams(pixel=0.02))
    assert cmp["iou"] == pytest.approx(core.metrics["iou"], abs=0.002)
    assert cmp["median_m"] <= 0.05 and 0.2 < cmp["seen_share"] < 0.7
