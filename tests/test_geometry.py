"""Plane, slab and raster: conventions and exactness."""
import numpy as np
import pytest

from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.section.plane import Plane, parse_plane
from xsection_addon.core.section.raster import Frame, make_frame, rasterize, robust_bounds
from xsection_addon.core.section.slab import select_points, select_slab


def _orthonormal(p):
    M = np.stack([p.u, p.v, p.normal])
    return np.allclose(M @ M.T, np.eye(3)) and np.allclose(np.cross(p.u, p.v), p.normal)


@pytest.mark.parametrize("spec,name,normal,u,v", [
    ("z=1.0", "top", [0, 0, 1], [1, 0, 0], [0, 1, 0]),
    ("y=2", "front", [0, 1, 0], [-1, 0, 0], [0, 0, 1]),
    ("x=-3", "side", [1, 0, 0], [0, 1, 0], [0, 0, 1]),
    ("top=1.5", "top", [0, 0, 1], [1, 0, 0], [0, 1, 0]),
])
def test_axis_planes_follow_the_thesis(spec, name, normal, u, v):
    p = parse_plane(spec)
    assert p.name == name
    assert np.allclose(p.normal, normal) and np.allclose(p.u, u) and np.allclose(p.v, v)
    assert _orthonormal(p)
    value = float(spec.split("=")[1])
    assert np.isclose(p.origin @ p.normal, value)


def test_arbitrary_plane_frame_and_up():
    p = parse_plane(None, "1,2,3", "1,1,0")
    assert _orthonormal(p) and np.allclose(p.v, [0, 0, 1])
    q = parse_plane(None, "0,0,0", "0,0,1", "1,0,0")
    assert np.allclose(q.v, [1, 0, 0]) and _orthonormal(q)
    with pytest.raises(XSectionError):
        parse_plane(None, "0,0,0", "0,0,0")
    with pytest.raises(XSectionError):
        parse_plane(None, "0,0,0", "0,0,1", "0,0,2")
    with pytest.raises(XSectionError):
        parse_plane("w=3")
    with pytest.raises(XSectionError):
        parse_plane("z=1", "0,0,0", "0,0,1")


def test_world_roundtrip():
    p = Plane.from_normal([5, -2, 1], [0.3, 0.9, 0.1])
    pts = np.random.default_rng(0).random((50, 3)) * 10
    u, v, d = p.project(pts)
    assert np.allclose(p.world(u, v, d), pts)


@pytest.mark.parametrize("plane", [Plane.axis("z", 1.0), Plane.axis("y", 0.4),
                                   Plane.from_normal([1, 1, 1], [0.2, -0.5, 0.8])])
def test_slab_matches_brute_force(plane):
    rng = np.random.default_rng(3)
    xyz = rng.random((20000, 3)) * [6, 5, 3]
    xyz[5] = np.nan
    cloud = PointCloud(xyz=xyz)
    slab = select_slab(cloud, plane, 0.3)
    d = (xyz - plane.origin) @ plane.normal
    want = np.flatnonzero(np.abs(d) <= 0.15)
    assert np.array_equal(np.sort(slab.index), want)
    assert slab.nonfinite == 1
    assert np.allclose(slab.d, d[slab.index], atol=1e-5)
    assert np.allclose(slab.u, (xyz[slab.index] - plane.origin) @ plane.u, atol=1e-5)


def test_slab_chunks_and_threads_give_same_result(monkeypatch):
    import xsection_addon.core.section.slab as sl
    xyz = np.random.default_rng(4).random((10000, 3))
    xyz[::97, 1] = np.nan
    for plane in (Plane.axis("x", 0.5), Plane.from_normal([0.5, 0.5, 0.5], [1, 2, 3])):
        monkeypatch.setattr(sl, "SCAN_WORKERS", 1)
        a = select_points(PointCloud(xyz=xyz), plane, -0.1, 0.1)
        monkeypatch.setattr(sl, "SCAN_WORKERS", 2)
        monkeypatch.setattr(sl, "SCAN_CHUNK", 777)
        b = select_points(PointCloud(xyz=xyz), plane, -0.1, 0.1)
        monkeypatch.undo()
        assert np.array_equal(a.index, b.index) and a.nonfinite == b.nonfinite > 0


def test_slab_on_georeferenced_coordinates():
    rng = np.random.default_rng(2)
    base = np.array([512345.0, 5401234.0, 231.0])
    xyz = base + rng.random((5000, 3)) * [20, 20, 5]
    cloud = PointCloud.from_file_coordinates(xyz)
    plane = Plane.from_normal(base + [10, 10, 2.5], [0.6, 0.8, 0.0])
    slab = select_slab(cloud, plane, 0.2)
    d = (xyz - plane.origin) @ plane.normal
    want = set(np.flatnonzero(np.abs(d) <= 0.1))
    got = set(slab.index.tolist())
    # float32 local coordinates: at most boundary points within 0.1 mm may differ
    assert len(want ^ got) <= np.count_nonzero(np.abs(np.abs(d) - 0.1) < 1e-4)


def test_thickness_must_be_positive():
    with pytest.raises(XSectionError, match="thickness"):
        select_slab(PointCloud(xyz=np.zeros((3, 3))), Plane.axis("z", 0), 0.0)


def test_frame_geotransform_maps_pixel_corners():
    u = np.array([0.0, 9.99])
    v = np.array([0.0, 4.99])
    f = make_frame(u, v, 0.05, margin=0.5)
    g = f.geotransform
    assert g[2] == 0 and g[4] == 0 and g[1] == 0.05 and g[5] == -0.05
    assert f.u0 <= -0.5 + 1e-9 and f.u1 >= 10.49 and f.v0 >= 5.49 and f.v1 <= -0.5 + 1e-9
    img, col, row, inside = rasterize(f, u, v)
    # the pixel holding a point contains it: corner <= point < corner + p
    uc = g[0] + col * g[1]
    vc = g[3] + row * g[5]
    assert np.all((u >= uc - 1e-12) & (u < uc + 0.05)) and np.all((v <= vc + 1e-12) & (v > vc - 0.05))
    assert img[row, col].tolist() == [255, 255] and img.sum() == 2 * 255


def test_frame_snaps_to_pixel_multiples():
    f = make_frame(np.array([0.013, 3.3]), np.array([1.7, 2.2]), 0.02, margin=0.1)
    assert abs(f.u0 / 0.02 - round(f.u0 / 0.02)) < 1e-6 and abs(f.v0 / 0.02 - round(f.v0 / 0.02)) < 1e-6


def test_robust_bounds_ignore_far_outliers():
    a = np.concatenate([np.random.default_rng(0).random(100000) * 30, [600.0, -550.0]])
    lo, hi = robust_bounds(a)
    assert -4 < lo <= 0.1 and 29.9 <= hi < 34


def test_pixel_budget_refused_unless_forced():
    u = np.array([0.0, 100.0])
    with pytest.raises(XSectionError, match="pixel budget"):
        make_frame(u, u, 0.01, pixel_budget=10_000_000)
    f = make_frame(u, u, 0.01, pixel_budget=10_000_000, force=True)
    assert f.width * f.height > 10_000_000


def test_explicit_frame():
    f = make_frame(np.zeros(1), np.zeros(1), 0.1, bounds=(-1, -2, 3, 4))
    assert (f.u0, f.v0, f.width, f.height) == (-1.0, 4.0, 40, 60)
    with pytest.raises(XSectionError):
        make_frame(np.zeros(1), np.zeros(1), 0.1, bounds=(1, 0, 0, 1))


def test_frame_from_geotransform_roundtrip():
    f = Frame(1.0, 2.0, 0.05, 30, 20)
    assert Frame.from_geotransform(f.geotransform, 30, 20) == f
