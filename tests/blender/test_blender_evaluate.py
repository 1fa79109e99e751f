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
