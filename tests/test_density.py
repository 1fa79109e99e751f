"""Density analysis: exact nearest neighbours, peak density, robust extents, key 4, the slice map, CLI."""
import json
import os

import numpy as np
import pytest

from xs_cliutil import cli, one_line_error
from xs_testutil import room_cloud
from xsection_addon.core.analysis import density as dn
from xsection_addon.core.neighbours import nn_distance
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.plane import Plane

def brute(p, q=None):
    q = np.arange(len(p)) if q is None else q
    d = np.sqrt(((p[q][:, None, :] - p[None, :, :]) ** 2).sum(-1))
    d[np.arange(len(q)), q] = np.inf
    return d.min(axis=1)


@pytest.mark.parametrize("dim", [2, 3])
def test_nn_is_exact_with_outliers_duplicates_and_clusters(dim):
    rng = np.random.default_rng(dim)
    p = np.concatenate([rng.random((1500, dim)) * 4,                    # a volume
                        rng.normal(10, 0.01, (400, dim)),               # a tight cluster
                        rng.random((3, dim)) * 900 - 450])              # far outliers
    p[7] = p[8]                                                         # an exact duplicate
    d = nn_distance(p)
    ref = brute(p)
    assert d[7] == 0 and d[8] == 0
    np.testing.assert_allclose(d, ref, rtol=1e-5, atol=2e-4)


def test_nn_on_a_surface_subset_and_bad_points():
    rng = np.random.default_rng(5)
    t = rng.random((3000, 2)) * [20, 3]
    p = np.column_stack([t[:, 0], np.zeros(3000), t[:, 1]])            # a wall, as scans are
    p[10] = np.nan
    q = np.array([0, 10, 11, 2999, 11])
    d = nn_distance(p, q)
    ok = np.isfinite(p).all(axis=1)
    ref = brute(p[ok], np.array([0, 10, 2998, 10]))                    # indices shift past the NaN row
    assert np.isnan(d[1])
    np.testing.assert_allclose(d[[0, 2, 3, 4]], ref, rtol=1e-5, atol=1e-6)
    assert np.isinf(nn_distance(np.zeros((1, 3)))[0])


def test_peak_density_counts_the_fullest_bin():
    rng = np.random.default_rng(0)
    p = rng.random((2000, 3)) * 10                                      # 10 m cube
    p[:50] = [3.03, 4.04, 5.05]                                         # 50 points in one 0.1 m bin
    pk = dn.peak_density(p, bins=100, extent="bbox")
    assert pk.peak >= 50 and pk.peak <= 52
    np.testing.assert_allclose(pk.bin_size, (p.max(0) - p.min(0)) / 100)
    assert pk.peak_per_m3 == pytest.approx(pk.peak / np.prod(pk.bin_size))
    assert np.all(np.abs(pk.peak_bin_centre - [3.03, 4.04, 5.05]) <= pk.bin_size)
    assert pk.points_counted == 2000 and pk.points_outside == 0         # the max corner is counted


def test_robust_extent_drops_far_outliers_but_keeps_a_wing():
    rng = np.random.default_rng(1)
    core = rng.random((20000, 3)) * [30, 20, 5]
    wing = rng.random((150, 3)) * [4, 4, 5] + [30, 0, 0]               # 0.7 % of points, contiguous
    far = rng.random((300, 3)) * 600 - 300                              # 1.5 % of points, far
    far[:, 0] = np.where(far[:, 0] > 0, far[:, 0] + 300, far[:, 0] - 300)
    p = np.concatenate([core, wing, far])
    lo, hi = dn.robust_extent(p)
    assert hi[0] >= 33.5 and hi[0] < 40                                 # the wing stays in
    assert lo[0] > -5 and hi[1] < 40 and lo[2] > -5 and hi[2] < 10
    pk_bbox = dn.peak_density(p, extent="bbox")
    pk_rob = dn.peak_density(p, extent="robust")
    assert pk_rob.points_outside >= 280                                 # most far points left out
    assert pk_bbox.bin_volume > 1000 * pk_rob.bin_volume


def test_spacing_stats_and_key_4_rules():
    d = np.array([0.01, 0.011, 0.013, 0.02, 0.02, 0.021, 0.05, 0.3, 600.0])
    s = dn.spacing_stats(d)
    assert s["mode_bin_m"] == [0.0125, 0.025] and s["mode_bin_points"] == 4
    assert s["median_m"] == pytest.approx(0.02) and s["max_m"] == pytest.approx(600.0)
    assert s["p75_m"] == pytest.approx(np.percentile(d, 75), rel=1e-4)
    ps = dn.PointSpacing(d.astype(np.float32), np.array([True] * 8 + [False]), False)
    assert dn.sparse_points(ps, 0.75, "thesis").tolist() == [False] * 8 + [True]
    robust = dn.sparse_points(ps, 0.75, "robust")                        # max over inliers: 0.3 m
    assert robust.tolist() == [False] * 7 + [True, True]
    assert dn.sparse_threshold(ps, 0.75, "robust") == pytest.approx(0.225, rel=1e-5)


def test_highlight_sparse_is_per_point_in_order():
    xyz, _ = room_cloud(spacing=0.05)
    xyz = np.concatenate([xyz, [[50.0, 50.0, 1.0]], [[2.0, 1.5, 1.2]]])   # an outlier, a lone point inside
    spacing, sparse, thr = dn.highlight_sparse(xyz.astype(np.float32))
    assert spacing.shape == (len(xyz),) and sparse.shape == (len(xyz),) and sparse.dtype == bool
    np.testing.assert_allclose(spacing, nn_distance(xyz.astype(np.float32)), rtol=1e-6)
    assert sparse[-1] and not sparse[:-2].any()                         # robust rule: the lone point
    assert thr == pytest.approx(0.75 * spacing[-1], rel=1e-5)


def test_sampled_spacing_is_measured_against_all_points():
    xyz, _ = room_cloud(spacing=0.05)
    xyz = xyz.astype(np.float32)
    full = nn_distance(xyz)
    ps = dn.point_spacing(xyz, sample=400, seed=3)
    got = np.isfinite(ps.spacing)
    assert ps.sampled and got.sum() == 400
    np.testing.assert_allclose(ps.spacing[got], full[got], rtol=1e-6)
    assert ps.stats()["points"] == 400


def test_slice_spacing_marks_the_gap_the_closing_leaves(tmp_path):
    xyz, _ = room_cloud(spacing=0.03)
    # a 40 cm occlusion in both faces of the west wall (x in [-0.4, 0]) around y = 1.5
    keep = ~((xyz[:, 0] < 0.05) & (np.abs(xyz[:, 1] - 1.5) < 0.2))
    from xsection_addon.core.cloud import PointCloud
    cloud = PointCloud(xyz=xyz[keep])
    sl = dn.slice_spacing(cloud, Plane.axis("z", 1.0), SectionParams(k=1, depth=3))
    assert sl.bridge_m == pytest.approx(0.14)
    u = sl.frame.u0 + (sl.ends[:, 0] + 0.5) * sl.frame.pixel
    v = sl.frame.v0 - (sl.ends[:, 1] + 0.5) * sl.frame.pixel
    near_gap = (u < 0.1) & (u > -0.5) & (np.abs(np.abs(v - 1.5) - 0.2) < 0.1)
    assert near_gap.sum() >= 2                                          # both ends of a broken face
    assert sl.info["free_ends"] == len(sl.ends)
    img = sl.image()
    assert img.shape[1] >= sl.frame.width and img.dtype == np.uint8
    # the spacing map: mean 3-D spacing of the pixel's points, about the 3 cm sampling
    assert 0.015 < np.nanmedian(sl.spacing_map) < 0.04 and np.isnan(sl.spacing_map).mean() > 0.5
    assert sl.info["points_over_bridge"] == 0


@pytest.fixture(scope="module")
def room_ply(tmp_path_factory):
    xyz, _ = room_cloud(spacing=0.04)
    xyz = np.concatenate([xyz, [[400.0, -300.0, 2.0], [-350.0, 500.0, -100.0]]])
    p = tmp_path_factory.mktemp("dens") / "room.ply"
    write_ply(str(p), xyz)
    return p


def test_density_cli_writes_everything(room_ply, tmp_path):
    out = tmp_path / "d"
    r = cli("density", room_ply, "--plane", "z=1.0", "--pixel", "0.04", "--out", out, "--write-spacing")
    assert r.returncode == 0, r.stderr
    meta = json.load(open(out / "density.json"))
    assert set(meta["files"]) == {"density.json", "spacing_histogram.png", "sparse_points.ply", "spacing.ply",
                                  "spacing_map.png", "spacing_map.tif"}
    assert all((out / f).exists() for f in meta["files"])
    assert meta["peak_density"]["robust"]["points_outside"] == 2
    assert meta["sparse"]["thesis"]["points"] >= 1
    assert meta["spacing"]["all"]["points"] == meta["source"]["points"]
    import cv2
    tif = cv2.imread(str(out / "spacing_map.tif"), cv2.IMREAD_UNCHANGED)
    assert tif.dtype == np.float32 and tif.shape == (meta["slice"]["height"], meta["slice"]["width"])
    from xsection_addon.core.io.readers import open_cloud
    sp = open_cloud(str(out / "spacing.ply"))
    assert sp.count == meta["source"]["points"] and "spacing" in sp.attribute_names()


@pytest.mark.parametrize("args, fragment", [
    (["--fraction", "1.5"], "--fraction"),
    (["--plane", "q=1"], "cannot read plane"),
    (["--plane", "z=40"], "empty slab"),
])
def test_density_cli_bad_input(room_ply, tmp_path, args, fragment):
    out = tmp_path / "bad"
    r = cli("density", room_ply, *args, "--out", out)
    assert one_line_error(r, fragment), r.stderr
    assert not out.exists() and not any(n.startswith(".bad.partial") for n in os.listdir(tmp_path))


def test_real_floor_scan_spacing_is_exact_and_outliers_are_found(shared_data):
    from xsection_addon.core.io.readers import open_cloud
    src = open_cloud(os.path.join(shared_data, "scan2bim_floor_sample3.ply"))
    xyz = src.local_xyz()
    ps = dn.point_spacing(xyz)
    rng = np.random.default_rng(0)
    q = rng.choice(len(xyz), 80, replace=False)
    ref = np.array([np.sqrt(np.delete(((xyz - xyz[i]) ** 2).sum(1), i).min()) for i in q])
    np.testing.assert_allclose(ps.spacing[q], ref, rtol=1e-4, atol=1e-4)
    bbox = dn.peak_density(xyz, extent="bbox")
    rob = dn.peak_density(xyz, extent="robust")
    assert bbox.bin_size.max() > 5.0                     # the ±600 m outliers blow the raw bins up
    assert rob.bin_size.max() < 1.0 and rob.points_outside > 100
    assert dn.sparse_points(ps, rule="thesis").sum() < dn.sparse_points(ps, rule="robust").sum() + 10
