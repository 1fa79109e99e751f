"""The synthetic ruin: exact solid, ground truth, and the scan built from it."""
import itertools
import math
import time
from dataclasses import replace

import numpy as np
import pytest

from xsection_addon.core.errors import XSectionError
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame
from xsection_synth import ruins as sy


@pytest.fixture(scope="module")
def ruin():
    return sy.build_ruin(seed=0, size=0.5)


@pytest.fixture(scope="module")
def medium(ruin):
    return sy.scan(ruin, "medium", seed=0)


@pytest.fixture(scope="module")
def dense(ruin):
    return sy.scan(ruin, "dense", seed=0)


def _pixel(frame, img, u, v):
    col, row, ok = frame.pixel_of(np.atleast_1d(u), np.atleast_1d(v))
    assert ok.all()
    return img[row, col]


def _brute_inside(ruin, xyz):
    """Membership straight from the definition: every primitive, no prefilter."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    pos = np.zeros(len(x), bool)
    for p in ruin.solids:
        pos |= p.contains(x, y, z)
    neg = np.zeros(len(x), bool)
    for o in ruin.openings:
        neg |= o.contains(x, y, z)
    x0, y0, x1, y1 = ruin.site
    earth = (z < ruin.terrain(x, y)) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return (pos & ~neg) | earth


# -- the solid ------------------------------------------------------------------

@pytest.mark.parametrize("seed,size", [(0, 0.5), (1, 1.0), (7, 0.8)])
def test_layout_follows_the_brief(seed, size):
    r = sy.build_ruin(seed, size)
    d = r.describe()
    assert d["doors"] >= 3 and d["windows"] >= 4 and d["columns"] >= 4 and d["piers"] == 4
    assert d["apse_sectors"] >= 1 and d["buttresses"] >= 4
    thick = lambda w: w.hi[1 - w.run] - w.lo[1 - w.run]
    for w in r.walls:
        assert 0.8 - 1e-9 <= thick(w) < 1.1
        assert sy.TOP_RANGE[0] <= w.top <= sy.TOP_RANGE[1]
        assert w.lo[2] < r.terrain_min - 0.4
    for w in r.partitions:
        assert 0.5 - 1e-9 <= thick(w) <= 0.6 + 1e-9
    # segments 1-3 m long (a whole wall shorter than that is one piece)
    for w in r.walls + r.partitions:
        assert w.hi[w.run] - w.lo[w.run] <= 3.0 + 1e-6
    a = r.apse[0]
    assert 0.8 - 1e-9 <= a.r1 - a.r0 < 1.1
    for dr in r.doors:
        width = dr.hi[1 - dr.through] - dr.lo[1 - dr.through]
        assert 1.0 <= width <= 1.4 and dr.hi[2] == pytest.approx(2.2) and dr.lo[2] < r.terrain_min
    for wn in r.windows:
        width = wn.hi[1 - wn.through] - wn.lo[1 - wn.through]
        assert width == pytest.approx(0.8) and 1.4 <= wn.lo[2] <= 1.6 and 2.4 <= wn.hi[2] <= 2.8
    for c in r.columns:
        assert 0.2 <= c.r <= 0.3 and 3.0 <= c.top <= 4.0
    for p in r.piers:
        assert np.allclose(p.hi[:2] - p.lo[:2], 0.6)
    L = r.layout
    assert L["xp"] - L["ix0"] >= 2.5 and L["xn1"] - L["xn0"] >= 2.5
    if not math.isnan(L["yp"]):
        assert L["yp"] - L["iy0"] >= 2.5
    assert 0.0 < L["court_x0"] and L["court_x1"] < r.site[2]
    # terrain: gentle and near zero
    x = np.linspace(r.site[0], r.site[2], 200)
    X, Y = np.meshgrid(x, np.linspace(r.site[1], r.site[3], 150))
    Z = r.terrain(X, Y)
    assert np.abs(Z).max() < 0.8 and r.terrain_min <= Z.min() and Z.max() <= r.terrain_max
    gx, gy = r.terrain_gradient(X, Y)
    assert np.hypot(gx, gy).max() < 0.1


def test_build_is_deterministic_and_seeded():
    a, b, c = sy.build_ruin(3, 0.5), sy.build_ruin(3, 0.5), sy.build_ruin(4, 0.5)
    assert [repr(p) for p in a.solids + a.openings] == [repr(p) for p in b.solids + b.openings]
    assert [repr(p) for p in a.solids] != [repr(p) for p in c.solids]


def test_bad_arguments():
    with pytest.raises(XSectionError):
        sy.build_ruin(0, 0.1)
    with pytest.raises(XSectionError):
        sy.scan(sy.build_ruin(0, 0.5), "blurry")


def test_fast_inside_matches_the_definition(ruin):
    rng = np.random.default_rng(5)
    lo = np.array(ruin.bounds[:3]) - 0.5
    hi = np.array(ruin.bounds[3:]) + 0.5
    pts = lo + rng.random((300_000, 3)) * (hi - lo)
    fast = ruin.inside(pts)
    assert np.array_equal(fast, _brute_inside(ruin, pts))
    assert 0.05 < fast.mean() < 0.6
    small = pts[:1000]   # the direct (small batch) path too
    assert np.array_equal(ruin.inside(small), fast[:1000])
    bad = np.array([[np.nan, 1.0, 0.0], [1.0, 1.0, np.inf]])
    assert not ruin.inside(bad).any()


# -- ground truth ----------------------------------------------------------------

def _union_area(boxes, holes):
    """Exact plan area of a union of rectangles minus other rectangles."""
    xs = np.unique(np.concatenate([[b[0], b[2]] for b in boxes + holes]))
    ys = np.unique(np.concatenate([[b[1], b[3]] for b in boxes + holes]))
    cx, cy = np.meshgrid((xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2)
    wx, wy = np.meshgrid(np.diff(xs), np.diff(ys))
    inn = np.zeros(cx.shape, bool)
    for b in boxes:
        inn |= (cx > b[0]) & (cx < b[2]) & (cy > b[1]) & (cy < b[3])
    for b in holes:
        inn &= ~((cx > b[0]) & (cx < b[2]) & (cy > b[1]) & (cy < b[3]))
    return float((wx * wy * inn).sum())


def test_plan_truth_area_matches_the_analytic_area(ruin):
    z = 1.0
    plane = Plane.axis("z", z)
    frame = ruin.frame_for(plane, pixel=0.02, margin=0.2)
    truth = ruin.section_truth(plane, frame)
    assert truth.dtype == np.uint8 and set(np.unique(truth)) <= {0, 255}
    area_truth = np.count_nonzero(truth) * frame.pixel ** 2
    boxes = [(p.lo[0], p.lo[1], p.hi[0], p.hi[1]) for p in ruin.solids
             if isinstance(p, sy.Box) and p.lo[2] <= z <= p.hi[2]]
    holes = [(o.lo[0], o.lo[1], o.hi[0], o.hi[1]) for o in ruin.openings if o.lo[2] <= z <= o.hi[2]]
    area = _union_area(boxes, holes)
    area += sum(p.plan_area() for p in ruin.solids if not isinstance(p, sy.Box) and p.z0 <= z <= p.top)
    assert ruin.terrain_max < z            # no earth in this cut
    assert area_truth == pytest.approx(area, rel=0.01)
    # a share of the site that a plan of a ruin should have
    x0, y0, x1, y1 = ruin.site
    assert 0.08 < area / ((x1 - x0) * (y1 - y0)) < 0.35
    # brute-force point-in-solid on random pixels
    rng = np.random.default_rng(2)
    rows, cols = rng.integers(0, frame.height, 5000), rng.integers(0, frame.width, 5000)
    u = frame.u0 + (cols + 0.5) * frame.pixel
    v = frame.v0 - (rows + 0.5) * frame.pixel
    assert np.array_equal(truth[rows, cols] > 0, _brute_inside(ruin, plane.world(u, v)))


def test_doors_are_open_at_1m_and_windows_at_2_5m(ruin):
    for z, kinds in ((1.0, ruin.doors), (2.5, ruin.windows)):
        plane = Plane.axis("z", z)
        frame = ruin.frame_for(plane, pixel=0.02, margin=0.2)
        truth = ruin.section_truth(plane, frame)
        for o in kinds:
            if z >= o.hi[2]:
                continue
            c = (o.lo + o.hi) / 2
            assert _pixel(frame, truth, c[0], c[1])[0] == 0, o
            # the wall right beside the opening is solid
            along = 1 - o.through
            for s in (-1, 1):
                q = c.copy()
                q[along] = (o.hi if s > 0 else o.lo)[along] + s * 0.1
                assert _pixel(frame, truth, q[0], q[1])[0] == 255, (o, s)
    # at 1.0 m the windows are walled (below the sill)
    plane = Plane.axis("z", 1.0)
    frame = ruin.frame_for(plane, pixel=0.02, margin=0.2)
    truth = ruin.section_truth(plane, frame)
    for o in ruin.windows:
        c = (o.lo + o.hi) / 2
        assert _pixel(frame, truth, c[0], c[1])[0] == 255, o


def test_vertical_truth_is_solid_below_the_terrain(ruin):
    for name, plane in ruin.suggested_sections():
        if not plane.is_vertical:
            continue
        frame = ruin.frame_for(plane, pixel=0.02)
        truth = ruin.section_truth(plane, frame)
        U, V = frame.centres()
        P = plane.world(U, V)
        t = ruin.terrain(P[..., 0], P[..., 1])
        x0, y0, x1, y1 = ruin.site
        in_site = (P[..., 0] >= x0) & (P[..., 0] <= x1) & (P[..., 1] >= y0) & (P[..., 1] <= y1)
        below = in_site & (P[..., 2] < t - 1e-6)
        assert below.sum() > 1000 and (truth[below] == 255).all(), name
        above_all = P[..., 2] > ruin.bounds[5] + 1e-6
        assert (truth[above_all] == 0).all()
        # open ground just above the terrain: empty somewhere, walls solid elsewhere
        just_above = in_site & (P[..., 2] > t + 0.05) & (P[..., 2] < t + 0.1)
        frac = (truth[just_above] > 0).mean()
        assert 0.0 < frac < 0.6, name


def test_section_truth_is_fast():
    r = sy.build_ruin(0, 1.0)
    frame = Frame(-0.5, 24.5, 0.02, 1500, 1200)
    t = time.perf_counter()
    img = r.section_truth(Plane.axis("z", 1.0), frame)
    assert time.perf_counter() - t < 2.0
    assert img.shape == (1200, 1500) and 0.05 < (img > 0).mean() < 0.3


@pytest.mark.parametrize("seed,size", [(0, 0.5), (0, 1.0), (1, 0.5), (2, 1.0), (3, 0.7), (4, 1.3)])
def test_suggested_sections_keep_clear_of_parallel_faces(seed, size):
    r = sy.build_ruin(seed, size)
    secs = r.suggested_sections()
    axes = [p.axis_index for _, p in secs]
    assert axes.count(2) >= 2 and axes.count(1) >= 2 and axes.count(0) >= 2
    assert len({n for n, _ in secs}) == len(secs)
    tol = 1e-6
    for name, p in secs:
        k = p.axis_index
        c = p.origin[k]
        assert r.cut_clearance(k, c) >= -tol, name
        # independent check of the main rule: faces parallel to the plane
        for b in r.solids + r.openings:
            if not isinstance(b, sy.Box) or b.through == k:
                continue
            thr = 0.28 if b.kind == "pier" else 0.4
            for side in (b.lo[k], b.hi[k]):
                if k == 2 and side < r.terrain_max:
                    continue
                assert abs(c - side) >= thr - tol, (name, b)
    # what the vertical cuts cross
    vert = [(n, p.axis_index, p.origin[p.axis_index]) for n, p in secs if p.axis_index != 2]

    def crosses(items, k, c, lo=lambda o: o.lo, hi=lambda o: o.hi):
        return [o for o in items if lo(o)[k] < c < hi(o)[k]]

    door_cuts = [n for n, k, c in vert if crosses(r.doors, k, c)]
    assert len(door_cuts) >= 2
    assert any(crosses(r.windows, k, c) for _, k, c in vert)
    assert any(crosses(r.columns, k, c, lambda o: o.bbox()[0], lambda o: o.bbox()[1]) for _, k, c in vert)
    assert any(crosses(r.apse, k, c, lambda o: o.bbox()[0], lambda o: o.bbox()[1]) for _, k, c in vert)
    L = r.layout
    assert any((k == 0 and L["court_x0"] < c < L["court_x1"]) or (k == 1 and L["court_y0"] <= c <= L["court_y1"])
               for _, k, c in vert)


# -- the scan ---------------------------------------------------------------------

def test_cloud_attributes(medium):
    c = medium
    n = len(c)
    assert 200_000 < n < 800_000
    assert c.xyz.dtype == np.float32 and np.all(c.shift == 0)
    assert c.attributes["rgb"].shape == (n, 3) and c.attributes["rgb"].dtype == np.uint8
    nrm = c.attributes["normal"]
    assert nrm.shape == (n, 3) and nrm.dtype == np.float32
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-4)
    lab = c.attributes["label"]
    assert lab.dtype == np.float32 and set(np.unique(lab)) == {0.0, 1.0, 2.0}
    # stone is lighter than earth; vegetation is green
    rgb = c.attributes["rgb"].astype(float)
    stone, earth, veg = (rgb[lab == k].mean(axis=0) for k in (1, 0, 2))
    assert stone.sum() > earth.sum() + 100
    assert veg[1] > veg[0] and veg[1] > veg[2]


def test_scan_is_deterministic(ruin):
    a = sy.scan(ruin, "sparse", seed=3)
    b = sy.scan(ruin, "sparse", seed=3)
    c = sy.scan(ruin, "sparse", seed=4)
    assert np.array_equal(a.xyz, b.xyz)
    for k in ("rgb", "normal", "label"):
        assert np.array_equal(a.attributes[k], b.attributes[k])
    assert len(a) != len(c) or not np.array_equal(a.xyz, c.xyz)


def test_samples_lie_on_the_boundary_with_outward_normals(ruin, medium):
    spec = sy.VARIANTS["medium"]
    delta = 4 * spec.noise + 1e-3
    p = medium.xyz.astype(np.float64)
    n = medium.attributes["normal"].astype(np.float64)
    lab = medium.attributes["label"]
    rng = np.random.default_rng(1)
    for k in (sy.LABEL_STRUCTURE, sy.LABEL_GROUND):
        idx = rng.choice(np.flatnonzero(lab == k), 40_000, replace=False)
        back = ruin.inside(p[idx] - delta * n[idx])
        front = ruin.inside(p[idx] + delta * n[idx])
        ok = back & ~front
        assert ok.mean() > 0.999, (k, ok.mean())
    # noise along the normal is about the requested sigma: distance to the face
    walls = np.flatnonzero((lab == 1) & (np.abs(n[:, 0]) > 0.999))
    off = []
    for w in ruin.walls + ruin.partitions:
        for side in (w.lo[0], w.hi[0]):
            m = (np.abs(p[walls, 0] - side) < 0.02) & (p[walls, 1] > w.lo[1] + 0.05) & \
                (p[walls, 1] < w.hi[1] - 0.05) & (p[walls, 2] < w.top - 0.05)
            off.append(p[walls[m], 0] - side)
    off = np.concatenate(off)
    assert len(off) > 1000
    assert np.std(off) == pytest.approx(spec.noise, rel=0.2)


def test_no_samples_in_wall_cavities(ruin, dense):
    """Every surface sample has air within 3 cm: nothing lies deep in the solid."""
    p = dense.xyz.astype(np.float64)
    lab = dense.attributes["label"]
    rng = np.random.default_rng(3)
    idx = np.flatnonzero(lab != sy.LABEL_VEGETATION)
    idx = rng.choice(idx, min(len(idx), 250_000), replace=False)
    deep = np.ones(len(idx), bool)
    for d in itertools.product((-1, 0, 1), repeat=3):
        if not any(d):
            continue
        d = np.array(d, float) / np.linalg.norm(d)
        deep &= ruin.inside(p[idx] + 0.03 * d)
    assert deep.sum() == 0
    # and the wall interiors (midway between the faces) hold no points at all,
    # except the reveals of openings
    free = np.ones(len(p), bool)
    for o in ruin.openings:
        free &= ~np.all((p >= o.lo - 0.02) & (p <= o.hi + 0.02), axis=1)
    for w in ruin.walls + ruin.partitions:
        k = 1 - w.run          # thickness axis
        mid = (w.lo[k] + w.hi[k]) / 2
        m = free & (np.abs(p[:, k] - mid) < 0.15) & (p[:, w.run] > w.lo[w.run] + 0.05) & \
            (p[:, w.run] < w.hi[w.run] - 0.05) & (p[:, 2] > ruin.terrain_max + 0.1) & (p[:, 2] < w.top - 0.05)
        assert m.sum() == 0, w


def test_every_exposed_face_is_scanned(ruin, medium):
    """Reveals, soffits, sills, column sides and tops, the apse faces: all present."""
    p = medium.xyz.astype(np.float64)
    n = medium.attributes["normal"]
    lab = medium.attributes["label"]
    st = lab == sy.LABEL_STRUCTURE
    for o in ruin.windows[:3] + ruin.doors[:2]:
        k = 1 - o.through
        # jamb (reveal) faces, normals pointing into the opening
        for side, sgn in ((o.lo[k], 1.0), (o.hi[k], -1.0)):
            m = st & (np.abs(p[:, k] - side) < 0.01) & (n[:, k] * sgn > 0.99) & \
                (p[:, 2] > max(o.lo[2], ruin.terrain_max) + 0.05) & (p[:, 2] < o.hi[2] - 0.05)
            assert m.sum() > 20, (o, side)
        # soffit, normal down
        m = st & (np.abs(p[:, 2] - o.hi[2]) < 0.01) & (n[:, 2] < -0.99)
        m &= (p[:, k] > o.lo[k]) & (p[:, k] < o.hi[k])
        assert m.sum() > 10, o
    for c in ruin.columns[:3]:
        r = np.hypot(p[:, 0] - c.cx, p[:, 1] - c.cy)
        assert (st & (np.abs(r - c.r) < 0.01) & (p[:, 2] > 1.0)).sum() > 100
        assert (st & (r < c.r) & (np.abs(p[:, 2] - c.top) < 0.01) & (n[:, 2] > 0.99)).sum() > 5
    a = ruin.apse[0]
    r = np.hypot(p[:, 0] - a.cx, p[:, 1] - a.cy)
    for rad in (a.r0, a.r1):
        assert (st & (np.abs(r - rad) < 0.01) & (p[:, 2] > 1.0)).sum() > 500
    # ground in the rooms and the courtyard, none under the walls
    g = lab == sy.LABEL_GROUND
    w = ruin.walls[0]
    under = g & (p[:, 0] > w.lo[0] + 0.02) & (p[:, 0] < w.hi[0] - 0.02) & \
        (p[:, 1] > w.lo[1] + 0.02) & (p[:, 1] < w.hi[1] - 0.02)
    assert under.sum() == 0
    L = ruin.layout
    inroom = g & (p[:, 0] > L["xn0"] + 0.3) & (p[:, 0] < L["xn1"] - 0.3) & \
        (p[:, 1] > L["iy0"] + 0.3) & (p[:, 1] < L["iy1"] - 0.3)
    assert inroom.sum() > 1000


def test_vegetation_is_never_inside_the_solid(ruin, medium):
    p = medium.xyz.astype(np.float64)
    lab = medium.attributes["label"]
    veg = p[lab == sy.LABEL_VEGETATION]
    assert len(veg) > 200
    assert not ruin.inside(veg).any()
    h = veg[:, 2] - ruin.terrain(veg[:, 0], veg[:, 1])
    assert h.min() > 0 and h.max() <= 0.8 + 1e-6
    assert (h <= 0.08).sum() > 50          # grass tufts
    assert (h > 0.15).sum() > 50           # bushes


def test_dense_spacing_is_about_2cm(dense):
    p = dense.xyz.astype(np.float64)
    n = dense.attributes["normal"]
    lab = dense.attributes["label"]
    rng = np.random.default_rng(4)
    cand = np.flatnonzero((lab == sy.LABEL_STRUCTURE) & (np.abs(n[:, 1]) > 0.999) & (p[:, 2] > 0.6))
    nn_med, dens_sp = [], []
    for i in rng.choice(cand, 12, replace=False):
        q = p[i]
        m = (lab == 1) & (np.abs(p[:, 1] - q[1]) < 0.01) & (n[:, 1] * n[i, 1] > 0.99) & \
            (np.abs(p[:, 0] - q[0]) < 0.25) & (np.abs(p[:, 2] - q[2]) < 0.25)
        P = p[m][:, [0, 2]]
        if len(P) < 100:
            continue
        d = np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(-1))
        np.fill_diagonal(d, np.inf)
        nn_med.append(np.median(d.min(axis=1)))
        # density spacing from a fully covered inner square
        inner = (np.abs(P[:, 0] - q[0]) < 0.1) & (np.abs(P[:, 1] - q[2]) < 0.1)
        dens_sp.append(math.sqrt(0.04 / max(inner.sum(), 1)))
    assert len(nn_med) >= 6
    assert 0.013 < np.median(nn_med) < 0.021
    assert 0.017 < np.median(dens_sp) < 0.024


def test_variants_scale_the_point_count(ruin, medium):
    sparse = sy.scan(ruin, "sparse", seed=0)
    ratio = len(medium) / len(sparse)
    assert ratio == pytest.approx((0.07 / 0.04) ** 2, rel=0.12)


def test_occlusion_removes_the_requested_area(ruin):
    base = replace(sy.VARIANTS["patchy"], spacing=0.05)
    full = sy.scan(ruin, replace(base, occlusion_fraction=0.0, big_holes=0.0), seed=2)
    holed = sy.scan(ruin, base, seed=2)
    s_full = np.count_nonzero(full.attributes["label"] == 1)
    s_holed = np.count_nonzero(holed.attributes["label"] == 1)
    assert s_holed / s_full == pytest.approx(1 - base.occlusion_fraction, abs=0.03)
    g_full = np.count_nonzero(full.attributes["label"] == 0)
    g_holed = np.count_nonzero(holed.attributes["label"] == 0)
    assert g_holed / g_full == pytest.approx(1.0, abs=0.03)   # ground keeps its points


def test_target_points_sets_the_spacing(ruin):
    c = sy.scan(ruin, "sparse", seed=1, target_points=250_000)
    assert abs(len(c) - 250_000) <= 25_000


def test_sample_ruin_and_ply_round_trip(tmp_path):
    from xsection_addon.core.io.readers.ply import PlySource
    ruin, cloud = sy.sample_ruin("sparse", seed=1, size=0.5)
    assert isinstance(ruin, sy.Ruin) and len(cloud) > 50_000
    path = str(tmp_path / "ruin.ply")
    sy.write_cloud(path, cloud)
    back = PlySource(path).load()
    assert np.array_equal(back.xyz, cloud.xyz)
    assert np.array_equal(back.attributes["rgb"], cloud.attributes["rgb"])
