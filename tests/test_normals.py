"""The traces' orientation from the points' normals (lines.PixelNormals, lines.Orientation):
where the raster's structure tensor is ambiguous (a sparsely sampled wall, a corner) the
normals give the surface's orientation; flipped normals give the same; without normals
everything is as the raster alone makes it."""
import cv2
import laspy
import numpy as np
import pytest

import xs_testutil  # noqa: F401  (the repository root on sys.path)
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.io.readers import open_cloud
from xsection_addon.core.section import lines as lines_mod
from xsection_addon.core.section import pipeline as pipeline_mod
from xsection_addon.core.section.lines import Orientation, PixelNormals, line_pixels
from xsection_addon.core.section.pairs import pair_cavities
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame, rasterize

P = 0.02
FRAME = Frame(u0=0.0, v0=4.0, pixel=P, width=200, height=200)
TOP = Plane.axis("z", 0.0)


def _reference_orientation(img, pixel, radius):
    """The raster's structure tensor as Orientation computed it before normals (whole frame,
    no tiles): the values at the traces must be the same."""
    b = (img > 0).astype(np.float32)
    s = max(1.5, radius / pixel)
    step = max(1, int(s // 2.5))
    g = cv2.GaussianBlur(b, (0, 0), 1.0)
    gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    j = cv2.merge([gx * gx, gx * gy, gy * gy])
    if step > 1:
        h, w = b.shape
        H, W = -(-h // step), -(-w // step)
        j = cv2.copyMakeBorder(j, 0, H * step - h, 0, W * step - w, cv2.BORDER_CONSTANT, value=0)
        j = cv2.resize(j, (W, H), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(j, (0, 0), s / step), step


def _sparse_wall(angle_deg=30.0, spacing=0.08, length=3.0, flip=None, z=0.0):
    """Points every ``spacing`` metres along a straight wall face through (0.5, 0.5) at
    ``angle_deg`` to +u, with the face's normal (optionally flipped per point) and a slope
    of ``z`` out of the plane."""
    a = np.radians(angle_deg)
    t = np.arange(0.0, length, spacing)
    u, v = 0.5 + t * np.cos(a), 0.5 + t * np.sin(a)
    n = np.tile([-np.sin(a), np.cos(a), z], (len(t), 1))
    if flip is not None:
        n *= flip(len(t))[:, None]
    return u, v, n


def _image_angle(nx, ny):
    return np.degrees(np.arctan2(ny, nx)) % 180.0


def test_without_normals_the_raster_tensor_is_unchanged():
    rng = np.random.default_rng(3)
    img = np.zeros((300, 420), np.uint8)
    cv2.line(img, (10, 20), (400, 200), 255, 2)
    cv2.rectangle(img, (60, 150), (200, 280), 255, 1)
    img[rng.random(img.shape) < 0.01] = 255
    ys, xs = np.nonzero(img)
    for pixel, radius in ((0.02, 0.06), (0.02, 0.10), (0.01, 0.10), (0.005, 0.06)):
        j, step = _reference_orientation(img, pixel, radius)
        for o in (Orientation(img, pixel, radius), Orientation(img, pixel, radius, None)):
            assert o.step == step
            np.testing.assert_allclose(o.j[ys // step, xs // step], j[ys // step, xs // step],
                                       rtol=1e-5, atol=1e-7)
        a, b = Orientation(img, pixel, radius).at(ys, xs), Orientation(img, pixel, radius, None).at(ys, xs)
        for x, y in zip(a, b):
            assert np.array_equal(x, y)


def test_sparse_wall_takes_the_normals_orientation():
    """A wall sampled every 8 cm on 2 cm pixels is a row of dots: the raster's tensor is
    ambiguous (coherence about 0.4, under the line threshold), the normals are not."""
    u, v, n = _sparse_wall()
    img = rasterize(FRAME, u, v)[0]
    pn = PixelNormals.from_points(FRAME, TOP, u, v, n)
    ys, xs = np.nonzero(img)
    inner = (xs > xs.min() + 10) & (xs < xs.max() - 10)        # away from the wall's ends
    ys, xs = ys[inner], xs[inner]
    expect = _image_angle(-np.sin(np.radians(30)), -np.cos(np.radians(30)))   # image y is -v
    for radius in (0.06, 0.10):
        _, _, coh_r = Orientation(img, P, radius).at(ys, xs)
        nx, ny, coh = Orientation(img, P, radius, pn).at(ys, xs)
        assert np.median(coh_r) < 0.6
        assert coh.min() > 0.99
        assert np.abs(_image_angle(nx, ny) - expect).max() < 0.5
    assert line_pixels(img, P).sum() < 0.3 * (img > 0).sum()
    assert line_pixels(img, P, pn).sum() == (img > 0).sum()


def test_corner_arms_keep_their_own_orientation():
    """Near the vertex of an L the raster's tensor tilts towards the other arm; the
    normals of the arm's points give its own orientation."""
    t = np.arange(0.0, 1.5, 0.01)
    u = np.concatenate([1 + t, np.full_like(t, 1.0)])
    v = np.concatenate([np.full_like(t, 1.0), 1 + t])
    n = np.concatenate([np.tile([0.0, 1.0, 0.0], (len(t), 1)), np.tile([1.0, 0.0, 0.0], (len(t), 1))])
    img = rasterize(FRAME, u, v)[0]
    pn = PixelNormals.from_points(FRAME, TOP, u, v, n)
    c, r, _ = FRAME.pixel_of(np.array([1.06, 1.0]), np.array([1.0, 1.06]))
    nx, ny, _ = Orientation(img, P, 0.06, pn).at(r, c)
    got = _image_angle(nx, ny)
    assert abs(got[0] - 90.0) < 0.5 and min(got[1], 180 - got[1]) < 0.5    # x arm: normal along y
    rx, ry, _ = Orientation(img, P, 0.06).at(r, c)
    assert abs(_image_angle(rx, ry)[0] - 90.0) > 3.0                          # the raster's is tilted


def test_flipped_normals_give_the_same_result():
    rng = np.random.default_rng(0)
    u, v, n = _sparse_wall(z=0.4)
    _, _, nf = _sparse_wall(z=0.4, flip=lambda k: rng.choice([-1.0, 1.0], k))
    img = rasterize(FRAME, u, v)[0]
    a = PixelNormals.from_points(FRAME, TOP, u, v, n)
    b = PixelNormals.from_points(FRAME, TOP, u, v, nf)
    c = PixelNormals.from_points(FRAME, TOP, u, v, 3.0 * nf)          # not of unit length
    for x, y in ((a.sxx, b.sxx), (a.sxy, b.sxy), (a.syy, b.syy)):
        assert np.array_equal(x, y)
    np.testing.assert_allclose(c.sxy, a.sxy, atol=1e-6)
    ys, xs = np.nonzero(img)
    for got, want in zip(Orientation(img, P, 0.06, b).at(ys, xs), Orientation(img, P, 0.06, a).at(ys, xs)):
        assert np.array_equal(got, want)


def test_normals_along_the_plane_normal_leave_the_raster_tensor():
    """A surface facing the cut (its normal along the plane's) says nothing about the
    trace's orientation: the raster's tensor is read there; bad normals add nothing."""
    u, v, _ = _sparse_wall(spacing=0.01)
    n = np.tile([0.0, 0.05, 1.0], (len(u), 1))
    n[::7] = np.nan
    n[1::7] = 0.0
    img = rasterize(FRAME, u, v)[0]
    pn = PixelNormals.from_points(FRAME, TOP, u, v, n)
    assert pn.count.sum() == len(u) - len(n[::7]) - len(n[1::7])
    ys, xs = np.nonzero(img)
    for got, want in zip(Orientation(img, P, 0.06, pn).at(ys, xs), Orientation(img, P, 0.06).at(ys, xs)):
        assert np.array_equal(got, want)


def test_face_pairs_of_a_sparse_wall_need_the_normals():
    """Two sparsely sampled faces of a wall 0.3 m thick, open at both ends (no enclosed
    hole): the face pairs find its cavity only with the normals."""
    ua, va, na = _sparse_wall(angle_deg=0.0, spacing=0.05)
    ub, vb, nb = _sparse_wall(angle_deg=0.0, spacing=0.05)
    vb = vb + 0.3
    u, v, n = np.concatenate([ua, ub]), np.concatenate([va, vb]), np.concatenate([na, -nb])
    img = rasterize(FRAME, u, v)[0]
    pn = PixelNormals.from_points(FRAME, TOP, u, v, n)
    without = pair_cavities(img, P, 1.2)
    with_n = pair_cavities(img, P, 1.2, normals=pn)
    c0, r0, _ = FRAME.pixel_of(np.array([0.6]), np.array([0.5]))
    core = np.zeros(img.shape, bool)
    core[r0[0] - 12:r0[0] - 3, c0[0] + 20:c0[0] + 120] = True           # inside the wall
    assert with_n[core].mean() > 0.9
    assert without[core].mean() < 0.3


def _walls_with_normals(spacing=0.03, seed=0):
    """Four walls 0.3 m thick round a 3 x 2.5 m room, both faces sampled, with their
    outward normals (vertical faces only: the plan sees no floor here)."""
    rng = np.random.default_rng(seed)
    boxes = [((-0.3, -0.3), (3.3, 0.0)), ((-0.3, 2.5), (3.3, 2.8)), ((-0.3, 0.0), (0.0, 2.5)),
             ((3.0, 0.0), (3.3, 2.5))]
    pts, nrm = [], []
    z = rng.uniform(0.0, 2.0, 10 ** 6)
    for (x0, y0), (x1, y1) in boxes:
        for axis, lo, hi, side, sgn in ((0, y0, y1, x0, -1), (0, y0, y1, x1, 1), (1, x0, x1, y0, -1),
                                        (1, x0, x1, y1, 1)):
            k = int((hi - lo) * 2.0 / spacing ** 2)
            t = rng.uniform(lo, hi, k)
            p = np.column_stack([np.full(k, side), t, z[:k]]) if axis == 0 else \
                np.column_stack([t, np.full(k, side), z[:k]])
            nn = np.zeros((k, 3))
            nn[:, axis] = sgn
            pts.append(p)
            nrm.append(nn)
    return np.concatenate(pts), np.concatenate(nrm).astype(np.float32)


@pytest.fixture(scope="module")
def walls():
    return _walls_with_normals()


def test_pipeline_without_normals_is_the_raster_alone(walls):
    xyz, nrm = walls
    plane = Plane.axis("z", 1.0)
    params = SectionParams(thickness=0.3)
    bare = run_section(PointCloud.from_file_coordinates(xyz), plane, params)
    off = run_section(PointCloud.from_file_coordinates(xyz, attributes={"normal": nrm}), plane,
                      SectionParams(thickness=0.3, normals=False))
    assert "normals" not in bare.timings and "normals" not in off.timings
    for name, img in bare.stages.items():
        assert np.array_equal(img, off.stages[name]), name
    assert {k: v for k, v in bare.stats.items()} == {k: v for k, v in off.stats.items()}


def test_pipeline_hands_the_normals_to_the_orientation(walls, monkeypatch):
    xyz, nrm = walls
    seen = []
    real = lines_mod.Orientation.__init__

    def spy(self, img, pixel, radius=0.06, normals=None):
        seen.append(normals)
        real(self, img, pixel, radius, normals)
    monkeypatch.setattr(lines_mod.Orientation, "__init__", spy)
    flipped = nrm * np.where(np.arange(len(nrm)) % 3 == 0, -1.0, 1.0)[:, None].astype(np.float32)
    res = [run_section(PointCloud.from_file_coordinates(xyz, attributes={"normal": n}), Plane.axis("z", 1.0),
                       SectionParams(thickness=0.3)) for n in (nrm, flipped)]
    # classify (line pixels) and the face pairs each build one (the hidden faces: with clutter)
    assert len(seen) >= 2 * 2 and all(isinstance(s, PixelNormals) for s in seen)
    assert "normals" in res[0].timings
    total = seen[0].count.sum()
    slab = int(np.count_nonzero(np.abs(xyz[:, 2] - 1.0) <= 0.15))
    assert total == slab                       # the slab's core only, not the evidence window
    for name, img in res[0].stages.items():
        assert np.array_equal(img, res[1].stages[name]), name


def test_slab_normals_in_chunks_add_up(walls):
    xyz, nrm = walls
    cloud = PointCloud.from_file_coordinates(xyz, attributes={"normal": nrm})
    src = pipeline_mod.as_source(cloud)
    from xsection_addon.core.section.slab import SlabWindow
    slab = src.select(SlabWindow(Plane.axis("z", 1.0), -0.15, 0.15))
    frame = pipeline_mod.frame_for_slab(slab, SectionParams())
    one = pipeline_mod.slab_normals(src, slab, frame)
    many = pipeline_mod.slab_normals(src, slab, frame, step=999)
    assert one.count.sum() == len(slab)
    for a, b in ((one.count, many.count), (one.sxx, many.sxx), (one.syy, many.syy)):
        np.testing.assert_allclose(a, b, atol=1e-4)


def test_las_extra_dimensions_are_read_as_normals(tmp_path):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(0, 10, (500, 3))
    nrm = rng.normal(size=(500, 3)).astype(np.float32)
    for names in (("NormalX", "NormalY", "NormalZ"), ("nx", "ny", "nz")):
        h = laspy.LasHeader(point_format=0, version="1.2")
        h.scales, h.offsets = [0.001] * 3, [0.0] * 3
        h.add_extra_dims([laspy.ExtraBytesParams(name=n, type=np.float32) for n in names])
        las = laspy.LasData(h)
        las.x, las.y, las.z = xyz.T
        for k, n in enumerate(names):
            las[n] = nrm[:, k]
        path = str(tmp_path / f"n_{names[0]}.las")
        las.write(path)
        src = open_cloud(path)
        assert "normal" in src.attribute_names()
        assert not {n.lower() for n in names} & set(src.attribute_names())
        np.testing.assert_array_equal(src.attribute("normal"), nrm)
        np.testing.assert_array_equal(src.attribute("normal", np.array([4, 2, 400])), nrm[[4, 2, 400]])


def test_e57_normals_are_read_and_turned_with_the_scan_pose(tmp_path):
    """The surface-normals extension's fields of each scan, turned by the scan's pose like its
    points; a scan without them gets zero normals (no orientation there)."""
    from xs_testutil import write_e57_with_normals
    rng = np.random.default_rng(2)
    xyz = rng.uniform(0, 5, (300, 3))
    nrm = rng.normal(size=(300, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    quarter = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))          # 90 degrees about z
    path = str(tmp_path / "n.e57")
    write_e57_with_normals(path, [(xyz, nrm, quarter, (10.0, 0.0, 0.0)), (xyz, nrm, (1, 0, 0, 0), (0, 0, 0))])
    src = open_cloud(path)
    assert "normal" in src.attribute_names()
    got = src.attribute("normal")
    turned = np.column_stack([-nrm[:, 1], nrm[:, 0], nrm[:, 2]])
    np.testing.assert_allclose(got[:300], turned, atol=1e-6)
    np.testing.assert_allclose(got[300:], nrm, atol=1e-6)
    np.testing.assert_allclose(src.local_xyz()[:300] + src.shift,
                               np.column_stack([10 - xyz[:, 1], xyz[:, 0], xyz[:, 2]]), atol=1e-6)


@pytest.mark.parametrize("ext", ["ply", "txt", "las", "e57", "xsidx"])
def test_files_with_normals_give_the_slab_its_normals(tmp_path, walls, ext):
    """The slab's points find their normals in the file by their index: memory-mapped PLY,
    streamed text, LAS extra bytes, E57's surface-normals extension, the spatial index."""
    xyz, nrm = walls
    sub = slice(0, None, 7)
    xyz, nrm = xyz[sub], nrm[sub]
    path = str(tmp_path / f"walls.{ext}")
    if ext == "ply":
        from xsection_addon.core.io.readers.ply import write_ply
        write_ply(path, xyz, normals=nrm)
    elif ext == "txt":
        np.savetxt(path, np.column_stack([xyz, nrm]), fmt="%.6f")
    elif ext == "e57":
        from xs_testutil import write_e57_with_normals
        write_e57_with_normals(path, [(xyz, nrm, (1, 0, 0, 0), (0, 0, 0))])
    elif ext == "xsidx":
        from xsection_addon.core.io import index as ix
        from xsection_addon.core.io.readers.ply import write_ply
        write_ply(str(tmp_path / "walls.ply"), xyz, normals=nrm)
        ix.build_index(open_cloud(str(tmp_path / "walls.ply")), path)
        assert "normal" in open_cloud(path).attribute_names()
    else:
        h = laspy.LasHeader(point_format=0, version="1.2")
        h.scales, h.offsets = [0.0001] * 3, [0.0] * 3
        h.add_extra_dims([laspy.ExtraBytesParams(name=n, type=np.float32) for n in ("nx", "ny", "nz")])
        las = laspy.LasData(h)
        las.x, las.y, las.z = xyz.T
        for k, n in enumerate(("nx", "ny", "nz")):
            las[n] = nrm[:, k]
        las.write(path)
    req = pipeline_mod.SectionRequest(path, Plane.axis("z", 1.0), SectionParams(thickness=0.3))
    r = pipeline_mod.rasterize_slab(req)
    assert r.normals is not None
    assert int(r.normals.count.sum()) == r.points
    # the walls' faces are along x or y: every pixel's tensor is diagonal
    assert np.abs(r.normals.sxy).max() < 1e-3 * max(1.0, float(r.normals.count.max()))
    off = pipeline_mod.rasterize_slab(pipeline_mod.SectionRequest(path, Plane.axis("z", 1.0),
                                                                  SectionParams(thickness=0.3, normals=False)))
    assert off.normals is None
