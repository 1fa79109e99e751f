"""Midpoint subdivision and the densification experiment."""
import json

import numpy as np
import pytest

from xs_cliutil import cli, one_line_error
from xsection_addon.core.analysis import meshsection as ms
from xsection_addon.core.analysis.subdivision import densify_experiment, subdivide, unique_edges
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.plane import Plane
from xsection_synth import meshes as mg

def area(v, f):
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()


def test_one_level_shares_midpoints_and_keeps_the_surface():
    v, f = mg.room_mesh()
    edges, _ = unique_edges(f)
    v2, f2, info = subdivide(v, f)
    assert len(v2) == len(v) + info["edges_split"]                      # one midpoint per split edge
    assert len(np.unique(v2, axis=0)) == len(v2)                         # no duplicated vertex
    e2, fe2 = unique_edges(f2)
    assert np.all(np.bincount(fe2.ravel(), minlength=len(e2)) == 2)      # still watertight, manifold
    assert area(v2, f2) == pytest.approx(area(v, f), rel=1e-12)
    lengths = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    assert info["edges_split"] == int((lengths > np.quantile(lengths, 0.01)).sum())
    assert len(f2) == 4 * info["faces_4"] + 3 * info["faces_3"] + 2 * info["faces_2"] + info["faces_kept"]
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).sum(axis=0)
    n2 = np.cross(v2[f2[:, 1]] - v2[f2[:, 0]], v2[f2[:, 2]] - v2[f2[:, 0]]).sum(axis=0)
    np.testing.assert_allclose(n, n2, atol=1e-9)                         # winding kept


def test_all_edges_split_gives_four_faces_per_face():
    v, f = mg.box_union_mesh([((0, 0, 0), (1, 2, 3))])
    v2, f2, info = subdivide(v, f, min_edge=0.0)
    assert len(f2) == 4 * len(f) and info["faces_4"] == len(f)
    sl = ms.slice_mesh(v2, f2, Plane.axis("z", 1.3))
    assert sl.stats["loops"] == 1 and sl.area == pytest.approx(2.0)


def test_partial_split_leaves_no_t_junction():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    f = np.array([[0, 1, 2], [1, 3, 2]])
    v2, f2, info = subdivide(v, f, min_edge=1.2)                         # only the diagonal (1.41) splits
    assert info["edges_split"] == 1 and info["faces_2"] == 2 and len(f2) == 4
    assert area(v2, f2) == pytest.approx(1.0)


def test_experiment_iou_rises_with_density():
    res = densify_experiment(mg.to_cloud(mg.room_mesh()), Plane.axis("z", 0.8),
                             SectionParams(k=1, depth=3, thickness=0.5), levels=4)
    rows = res.rows
    assert [r["level"] for r in rows] == [0, 1, 2, 3, 4]
    assert all(b["vertices"] > a["vertices"] for a, b in zip(rows, rows[1:]))
    assert rows[-1]["peak_per_bin"] > rows[0]["peak_per_bin"]
    assert rows[0]["iou"] < 0.2 and rows[-1]["iou"] > 0.9
    refs = {r["reference_pixels"] for r in rows}
    assert len(refs) == 1                                                # the mesh section never changes
    img = res.plot()
    assert img.ndim == 3 and img.shape[2] == 3
    assert "| 4 |" in res.table()


def test_a_level_without_vertices_near_the_plane_scores_zero():
    # a 2.5 m room cut at 1.25 m: the coarse mesh has vertices only at 0, 1.0, 2.0, 2.1, 2.5 m
    res = densify_experiment(mg.to_cloud(mg.room_mesh()), Plane.axis("z", 1.25),
                             SectionParams(k=1, depth=3, thickness=0.2), levels=2)
    assert res.rows[0]["iou"] == 0.0 and "empty slab" in res.rows[0]["note"] and res.evaluations[0] is None
    assert res.rows[-1]["iou"] > 0 and "(empty slab)" in res.table()


def test_experiment_stops_at_the_vertex_limit():
    res = densify_experiment(mg.to_cloud(mg.room_mesh()), Plane.axis("z", 0.8), levels=5, max_vertices=5000)
    assert len(res.rows) == 3 and "stopped before level 3" in res.warnings[0]


def test_densify_cli(tmp_path):
    mesh = tmp_path / "room.ply"
    v, f = mg.room_mesh()
    write_ply(str(mesh), v, faces=f)
    out = tmp_path / "dz"
    r = cli("densify", mesh, "--plane", "z=0.8", "--levels", "2", "--out", out, "--write-meshes")
    assert r.returncode == 0, r.stderr
    meta = json.load(open(out / "densify.json"))
    assert len(meta["rows"]) == 3 and all((out / n).exists() for n in meta["files"])
    assert {"iou_vs_density.png", "level_2.ply", "level_0_overlay.png", "densify.md"} <= set(meta["files"])
    from xsection_addon.core.io.readers import open_cloud
    assert open_cloud(str(out / "level_2.ply")).count == meta["rows"][2]["vertices"]
    r = cli("densify", mesh, "--plane", "z=0.8", "--levels", "-1", "--out", tmp_path / "bad")
    assert one_line_error(r, "--levels") and not (tmp_path / "bad").exists()
