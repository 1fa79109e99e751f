"""Mesh reference section: exact cut, chaining, scanline fill, open borders, evaluate_mesh and the CLI."""
import json

import cv2
import numpy as np
import pytest

from xs_cliutil import cli, one_line_error
from xsection_addon.core.analysis import meshsection as ms
from xsection_addon.core.analysis.subdivision import subdivide
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame
from xsection_synth import meshes as mg

def centres_xyz(frame, plane):
    U, V = frame.centres()
    return plane.world(U.ravel(), V.ravel()), U.shape


def truth_on(frame, plane, solids, openings=(), prisms=()):
    xyz, shape = centres_xyz(frame, plane)
    return mg.boxes_truth(xyz, solids, openings, prisms).reshape(shape)


def dense(mesh, levels):
    v, f = mesh
    for _ in range(levels):
        v, f, _ = subdivide(v, f)
    return v, f


def test_box_section_is_exact_rectangle():
    solids = [((0.013, 0.027, 0.0), (2.011, 1.033, 1.5))]
    v, f = mg.box_union_mesh(solids)
    plane = Plane.axis("z", 0.8)
    sl = ms.slice_mesh(v, f, plane)
    assert sl.stats["loops"] == 1 and sl.stats["open_chains"] == 0
    assert sl.area == pytest.approx(1.998 * 1.006, abs=1e-12)      # counter-clockwise: positive
    frame = Frame(-0.5, 1.5, 0.02, 150, 100)
    ref = ms.fill_polygons(sl.polygons(), frame)
    assert np.array_equal(ref > 0, truth_on(frame, plane, solids))


@pytest.mark.parametrize("z", [0.8, 1.0, 1.5, 2.1, 2.5, 0.0])
def test_room_with_door_and_window_incl_cuts_through_vertices(z):
    """z = 1.0 (window sill), 2.1 (door head), 2.5 (top) and 0.0 (bottom) put mesh
    vertices exactly on the plane: a horizontal face counts as in the solid when
    it is the top of the part cut, not when it is the bottom ((lo, hi] in z)."""
    solids, openings = mg.room_boxes()
    v, f = mg.box_union_mesh(solids, openings)
    plane = Plane.axis("z", z)
    sl = ms.slice_mesh(v, f, plane)
    assert sl.stats["open_chains"] == 0 and sl.stats["nonmanifold_nodes"] == 0
    frame = Frame(-1.0, 4.0, 0.02, 320, 270)
    ref = ms.fill_polygons(sl.polygons(), frame)
    assert np.array_equal(ref > 0, truth_on(frame, plane, solids, openings))
    assert np.count_nonzero(ref) * 4e-4 == pytest.approx(sl.area, abs=0.05)


def test_vertical_and_oblique_cuts_of_the_room():
    solids, openings = mg.room_boxes()
    mesh = mg.box_union_mesh(solids, openings)
    for plane in (Plane.axis("y", 1.0), Plane.axis("x", 1.1),
                  Plane.from_normal((2.0, 1.5, 1.0), (0.3, 1.0, 0.2))):
        sl = ms.slice_mesh(*mesh, plane)
        assert sl.stats["open_chains"] == 0 and sl.stats["loops"] >= 2
        frame = Frame(-3.5, 3.5, 0.02, 400, 220)
        ref = ms.fill_polygons(sl.polygons(), frame)
        truth = truth_on(frame, plane, solids, openings)
        # pixel centres can only disagree within float rounding of a face: none here
        assert np.count_nonzero((ref > 0) != truth) == 0, plane


def test_cylinder_matches_an_independent_point_in_polygon_test():
    v, f = mg.cylinder_mesh(0.3, -0.2, 0.5, 0.0, 3.0, 256)
    sl = ms.slice_mesh(v, f, Plane.axis("z", 1.0))
    assert sl.stats["loops"] == 1
    frame = Frame(-0.5, 0.5, 0.01, 160, 160)
    ref = ms.fill_polygons(sl.polygons(), frame) > 0
    U, V = frame.centres()
    poly = sl.loops[0].astype(np.float32)
    other = np.array([[cv2.pointPolygonTest(poly, (float(a), float(b)), False) > 0 for a, b in zip(ur, vr)]
                      for ur, vr in zip(U, V)])
    assert np.count_nonzero(ref != other) == 0
    n = 256
    assert sl.area == pytest.approx(0.5 * n * 0.25 * np.sin(2 * np.pi / n), rel=1e-9)   # regular 256-gon
    assert np.count_nonzero(ref) * 1e-4 == pytest.approx(np.pi * 0.25, rel=0.01)


def test_fill_polygons_concave_random_against_opencv():
    rng = np.random.default_rng(3)
    frame = Frame(0.0, 10.0, 0.05, 200, 200)
    U, V = frame.centres()
    for _ in range(5):
        a = np.sort(rng.uniform(0, 2 * np.pi, 14))
        r = rng.uniform(1.5, 4.5, 14)
        poly = np.stack([5 + r * np.cos(a), 5 + r * np.sin(a)], 1)       # star-shaped, concave
        ref = ms.fill_polygons([poly], frame, "evenodd") > 0
        p32 = poly.astype(np.float32)
        dist = np.array([[cv2.pointPolygonTest(p32, (float(x), float(y)), True) for x, y in zip(ur, vr)]
                         for ur, vr in zip(U, V)])
        clear = np.abs(dist) > 1e-4                                     # away from the outline
        assert np.array_equal(ref[clear], dist[clear] > 0)
        assert np.array_equal(ref, ms.fill_polygons([poly[::-1]], frame, "nonzero") > 0)


def test_nonzero_unites_overlapping_parts_evenodd_does_not():
    a = mg.box_union_mesh([((0, 0, 0), (2, 1, 1))])
    b = mg.box_union_mesh([((1, 0.5, 0), (3, 2, 1))])
    v, f = mg.merge(a, b)
    plane = Plane.axis("z", 0.5)
    sl = ms.slice_mesh(v, f, plane)
    frame = Frame(-0.5, 2.5, 0.05, 80, 60)
    union = truth_on(frame, plane, [((0, 0, 0), (2, 1, 1)), ((1, 0.5, 0), (3, 2, 1))])
    both = truth_on(frame, plane, [((1, 0.5, 0), (2, 1, 1))])
    assert np.array_equal(ms.fill_polygons(sl.polygons(), frame, "nonzero") > 0, union)
    assert np.array_equal(ms.fill_polygons(sl.polygons(), frame, "evenodd") > 0, union & ~both)


def test_flipped_triangles_and_duplicated_vertices():
    v, f = mg.room_mesh()
    # per-face vertices (as some exporters write them), and a few triangles flipped
    v2 = v[f].reshape(-1, 3)
    f2 = np.arange(len(v2)).reshape(-1, 3)
    f2[::7] = f2[::7, ::-1]
    plane = Plane.axis("z", 0.8)
    sl = ms.slice_mesh(v2, f2, plane)
    assert sl.stats["welded_vertices"] == len(v2) - len(v)
    assert sl.stats["loops"] == 1 and sl.stats["open_chains"] == 0
    ref = ms.slice_mesh(v, f, plane)
    assert sl.area == pytest.approx(ref.area, abs=1e-9)


def test_open_mesh_reports_chains_and_join_closes_them():
    v, f = dense(mg.room_mesh(), 3)
    c = v[f].mean(axis=1)
    hole = (np.abs(c[:, 0] - 4.4) < 1e-6) & (np.abs(c[:, 1] - 1.5) < 0.2) & (np.abs(c[:, 2] - 0.8) < 0.3)
    f_open = f[~hole]
    plane = Plane.axis("z", 0.8)
    sl = ms.slice_mesh(v, f_open, plane)
    assert sl.stats["loops"] == 0 and sl.stats["open_chains"] == 1
    full = ms.slice_mesh(v, f, plane)
    frame = Frame(-1.0, 4.0, 0.02, 320, 270)
    assert not ms.fill_polygons(sl.polygons("closed"), frame).any()
    joined = ms.fill_polygons(sl.polygons("join"), frame)
    whole = ms.fill_polygons(full.polygons(), frame)
    assert len(sl.joins) == 1 and 0.3 < sl.joins[0][0] < 0.5             # the hole's width along the cut
    assert np.array_equal(joined, whole)                                 # a straight face: the chord is exact


def test_join_pairs_nearest_ends_of_several_chains():
    # a square outline broken in two places -> two chains; joining must restore the square
    sq = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    c1 = np.array([[0.2, 0.0], [4, 0], [4, 1.8]])
    c2 = np.array([[4, 2.2], [4, 4], [0, 4], [0, 0], [0.1, 0.0]])
    polys, joins = ms.join_chains([c1, c2])
    assert len(polys) == 1 and sorted(round(j[0], 3) for j in joins) == [0.1, 0.4]
    frame = Frame(-1, 5, 0.05, 120, 120)
    assert np.array_equal(ms.fill_polygons(polys, frame), ms.fill_polygons([sq], frame))


def test_evaluate_mesh_on_the_same_frame():
    mesh = dense(mg.room_mesh(), 4)
    cloud = mg.to_cloud(mesh)
    ev = ms.evaluate_mesh(cloud, Plane.axis("z", 0.8), SectionParams(k=1, depth=3, thickness=0.5))
    assert ev.reference.shape == ev.mask.shape == ev.section.frame.shape
    assert ev.metrics["iou"] > 0.9
    assert ev.metrics["intersection"] + ev.metrics["fp"] == np.count_nonzero(ev.mask)
    assert ev.metrics["intersection"] + ev.metrics["fn"] == np.count_nonzero(ev.reference)
    truth = truth_on(ev.section.frame, Plane.axis("z", 0.8), *mg.room_boxes())
    assert np.array_equal(ev.reference > 0, truth)
    d = ev.to_dict()
    assert d["reference"]["loops"] == 1 and "alternative" not in d
    ov = ev.overlay()
    assert (ov == (40, 160, 60)).all(axis=2).sum() == ev.metrics["intersection"]


def test_evaluate_mesh_needs_faces():
    from xsection_addon.core.cloud import PointCloud
    with pytest.raises(XSectionError, match="no faces"):
        ms.evaluate_mesh(PointCloud(xyz=np.random.rand(100, 3)), Plane.axis("z", 0.5))


def test_ruin_mesh_section_equals_the_synthetic_truth_of_its_parts():
    from xsection_synth import ruins as sy
    ruin = sy.build_ruin(seed=0, size=0.5)
    solids, openings, columns = mg.ruin_boxes(ruin)
    v, f = mg.ruin_mesh(ruin, column_segments=48)
    for name, plane in ruin.suggested_sections()[:4]:
        sl = ms.slice_mesh(v, f, plane)
        assert sl.stats["open_chains"] == 0, name
        frame = ruin.frame_for(plane, pixel=0.05)
        ref = ms.fill_polygons(sl.polygons(), frame)
        truth = truth_on(frame, plane, solids, openings, [c + (48,) for c in columns])
        assert np.count_nonzero((ref > 0) != truth) == 0, name
        # and it agrees with the ruin's own exact truth wherever only these parts are present
        full = ruin.section_truth(plane, frame) > 0
        assert np.count_nonzero(truth & ~full) <= 0.02 * max(1, truth.sum()), name


@pytest.fixture(scope="module")
def room_mesh_ply(tmp_path_factory):
    d = tmp_path_factory.mktemp("mesh")
    v, f = dense(mg.room_mesh(), 4)
    write_ply(str(d / "room.ply"), v, faces=f)
    with open(d / "room.obj", "w") as fh:
        fh.write("".join(f"v {a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in v))
        fh.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    return d


@pytest.mark.parametrize("name", ["room.ply", "room.obj"])
def test_evaluate_cli(room_mesh_ply, tmp_path, name):
    out = tmp_path / "ev"
    r = cli("evaluate", room_mesh_ply / name, "--plane", "z=0.8", "--thickness", "0.5", "--pixel", "0.02",
            "--out", out)
    assert r.returncode == 0, r.stderr
    meta = json.load(open(out / "evaluation.json"))
    for k in ("iou", "fp", "fn", "intersection"):
        assert k in meta
    assert meta["iou"] > 0.9 and meta["reference"]["open_chains"] == 0
    mask = cv2.imread(str(out / "point_mask.png"), cv2.IMREAD_UNCHANGED)
    ref = cv2.imread(str(out / "mesh_mask.png"), cv2.IMREAD_UNCHANGED)
    ov = cv2.imread(str(out / "overlay.png"))
    assert mask.shape == ref.shape == ov.shape[:2] == (meta["height"], meta["width"])
    assert np.count_nonzero((mask > 0) & (ref > 0)) == meta["intersection"]
    assert np.count_nonzero((mask > 0) & (ref == 0)) == meta["fp"]
    assert f"IoU {meta['iou']:.4f}" in r.stdout


def test_evaluate_cli_rejects_a_point_cloud(tmp_path):
    pts = tmp_path / "pts.ply"
    write_ply(str(pts), np.random.default_rng(0).random((500, 3)))
    out = tmp_path / "bad"
    r = cli("evaluate", pts, "--plane", "z=0.5", "--out", out)
    assert one_line_error(r, "no faces"), r.stderr
    assert not out.exists()


# -- a cloud against a separate model ---------------------------------------------------------
def test_boundary_distances_of_shifted_squares():
    from xsection_addon.core.analysis.evaluate import boundary, boundary_distances
    ref = np.zeros((60, 60), np.uint8)
    ref[10:40, 10:40] = 255
    sec = np.zeros_like(ref)
    sec[13:43, 10:40] = 255                          # the section 3 rows lower
    raw = sec.copy()
    bd = boundary_distances(sec, ref, 0.02, raw, seen_m=0.07)     # the top edge is 6 cm from the points
    assert np.count_nonzero(boundary(ref)) == 4 * 29
    d = bd.to_dict()
    assert d["seen_share"] > 0.9                     # the section's points cover the reference's outline
    s = d["seen"]
    assert np.all(bd.ref_to_sec[13:40, 10] == 0) and np.all(bd.ref_to_sec[13:40, 39] == 0)   # the sides coincide
    top = bd.ref_to_sec[10, 15:35]                   # the top edge: 3 px short of it
    assert np.allclose(top, -0.06, atol=1e-6)
    bottom = bd.ref_to_sec[39, 15:35]                # the bottom edge: inside the section, 3 px from its edge
    assert np.allclose(bottom, 0.06, atol=1e-6)
    assert sum(s["counts"]) == s["pixels"] and s["counts"][3] >= 40
    # nothing seen when the slab's points are far away
    far = np.zeros_like(ref)
    far[55:, 55:] = 255
    assert boundary_distances(sec, ref, 0.02, far).to_dict()["seen"]["pixels"] == 0


def _interior_scan(inset=0.0, spacing=0.01, noise=0.002, seed=0):
    """Points on the room side of room_mesh()'s walls only (what a scanner inside sees),
    ``inset`` metres into the room, plus the floor."""
    rng = np.random.default_rng(seed)
    solids, openings = mg.room_boxes()
    ix, iy, h = 4.0, 3.0, 2.5
    pts = []
    for axis, c, lo, hi in ((0, 0.0 + inset, 0, iy), (0, ix - inset, 0, iy), (1, 0.0 + inset, 0, ix),
                            (1, iy - inset, 0, ix)):
        n = int((hi - lo) * h / spacing ** 2)
        a, z = rng.uniform(lo, hi, n), rng.uniform(0, h, n)
        p = np.c_[np.full(n, c), a, z] if axis == 0 else np.c_[a, np.full(n, c), z]
        pts.append(p)
    n = int(ix * iy / spacing ** 2 / 4)
    pts.append(np.c_[rng.uniform(0, ix, n), rng.uniform(0, iy, n), np.zeros(n)])
    p = np.concatenate(pts) + rng.normal(0, noise, (sum(len(q) for q in pts), 3))
    keep = np.ones(len(p), bool)
    for lo, hi in openings:
        keep &= ~np.all((p >= np.array(lo) - 0.02) & (p <= np.array(hi) + 0.02), axis=1)
    return p[keep]


@pytest.mark.parametrize("inset", [0.0, 0.04])
def test_evaluate_model_interior_scan_against_the_room_model(inset):
    """A scan from inside sees only the room side of the walls: the point section is a
    thin line along the inner faces, the model's walls are 0.4 m thick.  IoU is small,
    the seen boundary is the inner faces (under half of the model's boundary) and its
    distance is the scan's offset."""
    from xsection_addon.core.cloud import PointCloud
    mesh = mg.room_mesh()
    scan = PointCloud.from_file_coordinates(_interior_scan(inset))
    # (without the sub-pixel stage: it trims a face scanned from one side, whose points lie
    # within millimetres of a pixel edge, down to nothing)
    ev = ms.evaluate_model(scan, _mesh_cloud(mesh), Plane.axis("z", 0.8), SectionParams(pixel=0.02, subpixel=False))
    d = ev.to_dict()
    assert d["mode"] == "model" and d["reference"]["model"]["faces"] == len(mesh[1])
    assert not [w for w in d["warnings"] if "clipped" in w]           # the frame holds the model
    assert ev.metrics["iou"] < 0.3
    b = d["boundary_distance"]
    assert 0.3 < b["seen_share"] < 0.6
    assert b["seen"]["median_m"] == pytest.approx(inset, abs=0.021)
    assert np.count_nonzero(ev.mask) > 1000
    assert b["seen"]["within_5cm"] > 0.9
    assert b["all_reference"]["p95_m"] > 0.3                         # the outer faces: the wall thickness
    if inset:
        assert b["seen"]["signed_mean_m"] < 0                         # the scan falls short of the faces
    assert ev.boundary_map().shape == ev.mask.shape + (3,)


def _mesh_cloud(mesh):
    from xsection_addon.core.cloud import PointCloud
    c = PointCloud.from_file_coordinates(np.asarray(mesh[0], float))
    c.faces = np.asarray(mesh[1], np.int64)
    return c


def test_evaluate_cli_with_a_separate_model(tmp_path):
    v, f = mg.room_mesh()
    write_ply(str(tmp_path / "model.ply"), v, faces=f)
    write_ply(str(tmp_path / "scan.ply"), _interior_scan(0.0))
    out = tmp_path / "ev"
    r = cli("evaluate", tmp_path / "scan.ply", "--mesh", tmp_path / "model.ply", "--plane", "z=0.8",
            "--pixel", "0.02", "--no-subpixel", "--out", out)
    assert r.returncode == 0, r.stderr
    meta = json.load(open(out / "evaluation.json"))
    assert meta["mode"] == "model" and meta["source"]["path"].endswith("scan.ply")
    assert meta["reference"]["model"]["path"].endswith("model.ply")
    b = meta["boundary_distance"]
    assert b["seen"]["pixels"] > 0 and len(b["seen"]["counts"]) + 1 == len(b["seen"]["bin_edges_m"])
    for name in ("point_mask.png", "mesh_mask.png", "overlay.png", "boundary.png", "boundary_histogram.png"):
        assert (out / name).is_file(), name
    assert "boundary where the scan saw the model: median" in r.stdout
    hist = cv2.imread(str(out / "boundary_histogram.png"))
    assert hist is not None and hist.shape[1] > 500
    # the model must have faces; the cloud may be anything
    r = cli("evaluate", tmp_path / "scan.ply", "--mesh", tmp_path / "scan.ply", "--plane", "z=0.8",
            "--out", tmp_path / "bad")
    assert one_line_error(r, "no faces"), r.stderr


def test_snack_scan_against_its_ifc_model(shared_data, tmp_path):
    """The real interior scan against its IFC model (same coordinates): a plan at 2.5 m.
    The scanner stood inside: the model's walls are 0.2 m thick, the scan saw their room
    side, so IoU is low and the boundary distance where the scan saw the wall is what
    measures the section."""
    import os
    scan = os.path.join(shared_data, "snack_ifc_scan_15mm.ply")
    model = os.path.join(shared_data, "snack_ifc_model.ply")
    ev = ms.evaluate_model(scan, model, Plane.axis("z", 2.5), SectionParams(pixel=0.02))
    files = ms.write_evaluation(ev, str(tmp_path / "snack"))
    d = ev.to_dict()
    b = d["boundary_distance"]
    print(f"snack z=2.5: IoU {d['iou']:.4f}, FP {d['fp']}, FN {d['fn']}; seen {b['seen_share']:.2f} of the "
          f"model boundary, median {b['seen']['median_m']:.3f} m, p95 {b['seen']['p95_m']:.3f} m, "
          f"within 5 cm {b['seen']['within_5cm']:.2f}; counts {b['seen']['counts']}")
    assert not [w for w in d["warnings"] if "clipped" in w]
    assert 0.2 < b["seen_share"] < 0.7                 # the room side of the walls
    assert b["seen"]["median_m"] <= 0.05 and b["seen"]["within_10cm"] > 0.75
    assert b["all_reference"]["median_m"] > b["seen"]["median_m"]
    assert os.path.isfile(files["boundary_histogram.png"])
