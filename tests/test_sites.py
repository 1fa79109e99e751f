"""The hostile site generator (xsection_synth.sites): its conventions, geometry, scan and
exact truth, and the hazards each variant promises (junctions, one-sided and thick walls,
curved walls, open cavities, bushes, furniture, people and cars, occlusion)."""
import json
import math

import numpy as np
import pytest

from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_synth import sites
from xsection_synth.sites.geometry import (CLUTTER, FABRIC, VEGETATION, Arc, Disc, Ellipsoid, Opening,
                                           Prism, RoundRect, Seg)
from xsection_synth.sites.scan import (FACE_KINDS, Occupancy, ScanConfig, Scene, Station, StationView,
                                       exposed, sample_candidates)

#: a coarse, fast scan (the generator's own checks need its topology, not its density)
COARSE = dict(spacing=0.15, grid=0.1, n_theta=512, max_points=60000)
PIXEL = 0.02


@pytest.fixture(scope="module")
def coarse():
    """Every variant, seed 0, scanned coarsely."""
    return {v: sites.make_site(v, 0, **COARSE) for v in sites.VARIANTS}


def _plane(spec):
    if spec.axis in ("x", "y", "z"):
        return Plane.axis(spec.axis, spec.value)
    return Plane.from_normal(spec.origin, spec.normal, spec.up)


def _fabric_at(site, x, y, z):
    """Whether fabric holds each site-frame point."""
    x, y, z = (np.atleast_1d(np.asarray(a, float)) for a in (x, y, z))
    m = np.zeros(x.shape, bool)
    for s in site.solids:
        if s.cls == FABRIC:
            m |= s.inside(x, y, z)
    return m


def _floor_rects(site):
    """The footprints of the houses (their ground-floor slabs), site frame."""
    return [s.shape.bbox() for s in site.solids if isinstance(s, Prism) and s.kind == "floor"]


# -- conventions ---------------------------------------------------------------------------------
@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_axis_planes_are_xsections(axis):
    """The copied conventions give the axes xsection's own Plane.axis gives."""
    o, n, u, v = sites.PlaneSpec("p", axis, 2.5).axes()
    p = Plane.axis(axis, 2.5)
    for a, b in ((o, p.origin), (n, p.normal), (u, p.u), (v, p.v)):
        assert np.allclose(a, b)


def test_custom_vertical_plane_is_xsections():
    s = sites.PlaneSpec("c", "custom", origin=(3.0, 4.0, 0.0), normal=(0.6, 0.8, 0.0))
    o, n, u, v = s.axes()
    p = Plane.from_normal(s.origin, s.normal)
    assert np.allclose(u, p.u) and np.allclose(v, p.v) and np.allclose(v, (0, 0, 1))
    assert s.cli_args()[0].startswith("--origin=") and s.cli_args()[1].startswith("--normal=")


def test_frame_from_section_json(tmp_path):
    meta = {"plane": {"origin": [0, 0, 1.0], "normal": [0, 0, 1], "u": [1, 0, 0], "v": [0, 1, 0]},
            "geotransform": [-1.0, 0.02, 0.0, 2.0, 0.0, -0.02], "width": 100, "height": 150}
    (tmp_path / "section.json").write_text(json.dumps(meta))
    f = sites.SectionFrame.from_section_json(tmp_path)
    u, v = f.centres_uv(np.array([0]), np.array([0]))
    assert np.isclose(u[0], -0.99) and np.isclose(v[0], 1.99)          # the upper-left pixel's centre
    c, r, d = f.to_pixel(np.array([[-0.995, 1.995, 1.3]]))
    assert (c[0], r[0]) == (0, 0) and np.isclose(d[0], 0.3)


# -- geometry ------------------------------------------------------------------------------------
def test_shapes_contain():
    s = Seg((0, 0), (4, 0), 0.4)
    assert s.contains(np.array([2.0]), np.array([0.19]))[0] and not s.contains(np.array([2.0]), np.array([0.21]))[0]
    a = Arc((0, 0), 3.0, 0.5, 0.0, math.pi / 2)
    assert a.contains(np.array([0.0]), np.array([3.2]))[0] and not a.contains(np.array([-0.1]), np.array([3.0]))[0]
    assert Disc((1, 1), 0.5).contains(np.array([1.4]), np.array([1.0]))[0]
    rr = RoundRect((0, 0), 4.0, 2.0, 0.5, 0.0)
    assert rr.contains(np.array([1.9]), np.array([0.0]))[0] and not rr.contains(np.array([1.95]), np.array([0.95]))[0]


def test_opening_cuts_prism():
    p = Prism(Seg((0, 0), (5, 0), 0.3), 0.0, 3.0, [Opening(2.0, 3.0, 0.9, 2.0, "window")])
    x, y = np.array([2.5, 2.5, 2.5, 1.5]), np.zeros(4)
    z = np.array([0.5, 1.5, 2.5, 1.5])
    assert p.inside(x, y, z).tolist() == [True, False, True, True]


def test_junction_has_no_internal_faces():
    """A T junction: every kept sample lies on the boundary of the union (solid 1 cm behind
    it, free 1 cm in front), so the stem's buried end face and the hidden strip are gone."""
    walls = [Prism(Seg((0, 0), (6, 0), 0.4), 0.0, 3.0), Prism(Seg((3, 0), (3, 4), 0.2), 0.0, 3.0)]
    sc = Scene(walls, None, [Station((1.5, 2.0, 1.5))])
    cfg = ScanConfig(spacing=0.05, ref_range=1e3)
    xyz, nrm, sol, fid, fk, inv, faces, sp = sample_candidates(sc, cfg, np.random.default_rng(0))
    keep = exposed(sc, xyz, nrm, sol)
    assert 0 < keep.sum() < len(keep)
    probe = xyz[keep] - 0.01 * nrm[keep]
    assert (walls[0].inside(*probe.T) | walls[1].inside(*probe.T)).all()
    probe = xyz[keep] + 0.01 * nrm[keep]
    assert not (walls[0].inside(*probe.T) | walls[1].inside(*probe.T)).any()


def test_line_of_sight_blocks_behind_wall():
    """Occlusion: the near face is seen, the far face and what lies behind the wall are not."""
    wall = Prism(Seg((0, 0), (6, 0), 0.3), -0.5, 3.0)
    st = Station((3.0, -3.0, 1.5))
    sc = Scene([wall], None, [st])
    cfg = ScanConfig()
    v = StationView(Occupancy(sc, cfg, np.random.default_rng(0), (-2, -5, 8, 5)), st, cfg)
    pts = np.array([[3.0, -0.15, 1.0], [3.0, 0.15, 1.0], [3.0, 2.0, 1.0]], np.float32)
    nrm = np.array([[0, -1, 0], [0, 1, 0], [0, -1, 0]], np.float32)
    vis, _, _ = v.visible(pts, nrm, cfg, 2.5 * cfg.grid)
    assert vis.tolist() == [True, False, False]


# -- truth ---------------------------------------------------------------------------------------
def test_plan_truth_of_a_known_wall_is_its_width():
    """sanity_box: one 6 × 0.4 m wall; every column of the plan crossing it holds 20 truth
    pixels (0.4 m), every row 300 (6 m), and nothing is clutter."""
    site = sites.make_site("sanity_box", 0, scan=False)
    fabric, clutter = site.truth("plan_1.5", pixel=PIXEL)
    cols = fabric.sum(axis=0)
    rows = fabric.sum(axis=1)
    assert set(np.unique(cols[cols > 0])) <= {19, 20, 21} and (cols == 20).sum() >= 290
    assert set(np.unique(rows[rows > 0])) <= {299, 300, 301} and (rows == 300).sum() >= 18
    assert clutter.sum() == 0


def test_vertical_truth_holds_the_earth():
    """vert_x of the box: the wall (0.4 m wide, up to 3 m) stands on the earth, which fills
    the frame below the terrain."""
    site = sites.make_site("sanity_box", 0, scan=False)
    frame = site.default_frame(site.sections["vert_x"], PIXEL)
    layers = site.truth_layers(frame)
    assert layers["ground"][-1].all()                      # the bottom row is earth
    wall = layers["fabric"] & ~layers["ground"]
    assert abs(wall.sum(axis=1).max() - 20) <= 1          # 0.4 m across
    assert abs(wall.any(axis=1).sum() - 150) <= 3         # 3 m above the ground (flat at 0)


def test_truth_on_rotated_site_is_invariant():
    """The same wall at a bearing and an offset has the same section area."""
    a = sites.make_site("sanity_box", 0, scan=False)
    b = sites.make_site("sanity_box", 0, scan=False, theta=0.6, offset=(312.5, -148.25, 10.0))
    assert b.sections["vert_x"].axis == "custom"
    for name in ("vert_x", "plan_1.5"):
        fa = a.truth_layers(a.default_frame(a.sections[name], 0.01))["fabric"]
        fb = b.truth_layers(b.default_frame(b.sections[name], 0.01))["fabric"]
        assert abs(int(fa.sum()) - int(fb.sum())) < 0.01 * fa.sum()


def test_thick_curtain_truth_is_its_thickness():
    """thick_walls: the 1.5–3 m curtain, cut in plan where nothing else meets it, is its
    full thickness in the truth."""
    site = sites.make_site("thick_walls", 0, scan=False)
    curtain = [s for s in site.solids if getattr(s, "kind", "") == "curtain"]
    t, yc = curtain[0].shape.t, float(curtain[0].shape.a[1])
    assert 1.5 <= t <= 3.0
    spec = site.sections["plan_1.0"]
    x0 = min(s.shape.a[0] for s in curtain)
    x1 = max(s.shape.b[0] for s in curtain)
    cut = [x for x in np.linspace(x0, x1, 200)
           if _fabric_at(site, x, yc, spec.value)[0] and not _fabric_at(site, [x, x], [yc - t / 2 - 0.1, yc + t / 2 + 0.1],
                                                                        [spec.value] * 2).any()]
    assert len(cut) > 50
    frame = site.default_frame(spec, PIXEL)
    fabric = site.truth_layers(frame)["fabric"]
    _, v = frame.centres_uv(np.arange(frame.height), np.zeros(frame.height))
    near = np.abs(v - yc) <= t
    for x in cut[::10]:
        col = int((x - frame.geotransform[0]) // PIXEL)
        assert abs(int(fabric[near, col].sum()) - t / PIXEL) <= 1


def test_round_tower_truth_is_the_ring_less_its_door():
    """curved: the tower ring's plan truth below its window is the annulus less the door's
    0.5 rad, within a pixel's rim."""
    site = sites.make_site("curved", 0, scan=False)
    tower = next(s for s in site.solids if getattr(s, "kind", "") == "tower")
    ring = tower.shape
    assert ring.full and isinstance(ring, Arc)
    frame = site.default_frame(site.sections["plan_0.5"], PIXEL)
    rows, cols = np.mgrid[0:frame.height, 0:frame.width]
    u, v = frame.centres_uv(rows, cols)
    r = np.hypot(u - ring.c[0], v - ring.c[1])
    band = (r >= ring.ri - 2 * PIXEL) & (r <= ring.ro + 2 * PIXEL)
    got = (site.truth_layers(frame)["fabric"] & band).sum() * PIXEL ** 2
    want = 0.5 * (2 * math.pi - 0.5) * (ring.ro ** 2 - ring.ri ** 2)
    assert abs(got - want) <= 2 * math.pi * (ring.ro + ring.ri) * PIXEL


def test_clutter_truth_is_kept_apart():
    """Furniture, cars, people and bushes are clutter truth, never fabric truth."""
    for variant, name in (("furniture", "plan_0.5"), ("people_cars", "plan_0.5"), ("bushes", "plan_0.5")):
        site = sites.make_site(variant, 0, scan=False)
        frame = site.default_frame(site.sections[name], 0.05)
        layers = site.truth_layers(frame)
        fabric, clutter = site.truth(name, frame=frame)
        assert (layers["clutter"] | layers["vegetation"]).sum() > 0.5 / 0.05 ** 2, variant
        assert np.array_equal(clutter, layers["clutter"] | layers["vegetation"])
        assert np.array_equal(fabric, layers["fabric"] | layers["ground"])


# -- determinism and every variant ---------------------------------------------------------------
def test_layouts_are_deterministic_and_seeds_differ(coarse):
    """A layout depends on (variant, seed) only: not on the scan settings, nor on scanning."""
    for v, a in coarse.items():
        b = sites.make_site(v, 0, scan=False)
        assert [p.to_dict() for p in a.sections.values()] == [p.to_dict() for p in b.sections.values()], v
        assert a.notes == b.notes and len(a.solids) == len(b.solids)
        assert len(a.sections) >= (3 if v == "sanity_box" else 5)
        c = sites.make_site(v, 1, scan=False)
        assert [p.to_dict() for p in a.sections.values()] != [p.to_dict() for p in c.sections.values()], v


def test_scan_is_deterministic_and_labelled():
    a = sites.make_site("sanity_box", 1, **dict(COARSE, spacing=0.08))
    b = sites.make_site("sanity_box", 1, **dict(COARSE, spacing=0.08))
    assert np.array_equal(a.points, b.points) and np.array_equal(a.colors, b.colors)
    assert a.points.dtype == np.float64 and a.normals.shape == a.points.shape
    assert set(np.unique(a.labels)) == {sites.GROUND, sites.FABRIC}
    assert not a.with_normals and sites.make_site("sanity_box", 0, scan=False).with_normals


def test_every_variant_generates(coarse):
    for v, site in coarse.items():
        n = len(site.points)
        assert n > 3000, v
        assert site.colors.shape == (n, 3) and site.intensity.shape == (n,) and site.labels.shape == (n,)
        assert np.isfinite(site.points).all() and (site.labels == sites.FABRIC).sum() > 1000, v
        for name in site.sections:
            assert site.truth(name, pixel=0.05)[0].any(), (v, name)


def test_write_ply(tmp_path, coarse):
    from plyfile import PlyData
    s = coarse["sanity_box"]
    s.write_ply(tmp_path / "a.ply", normals=False)
    d = PlyData.read(str(tmp_path / "a.ply"))
    assert d["vertex"].data.dtype.names == ("x", "y", "z", "red", "green", "blue", "intensity")
    assert len(d["vertex"].data) == len(s.points)


# -- the hazards ---------------------------------------------------------------------------------
def _junction_kinds(site, z=0.5, d=0.3):
    """X / T / L / I junctions and free ends, from the geometry: at every crossing of the
    walls' and partitions' centre lines, the arms that hold fabric ``d`` from it."""
    xs, ys = set(), set()
    for s in site.solids:
        if isinstance(s, Prism) and s.kind in ("wall", "partition") and isinstance(s.shape, Seg):
            a, b = s.shape.a, s.shape.b
            (xs if abs(a[0] - b[0]) < 1e-9 else ys).add(round(float(a[0] if abs(a[0] - b[0]) < 1e-9 else a[1]), 9))
    out = {}
    for x in xs:
        for y in ys:
            arms = _fabric_at(site, [x + d, x - d, x, x], [y, y, y + d, y - d], [z] * 4)
            k = int(arms.sum())
            kind = {4: "X", 3: "T", 1: "free_end"}.get(k)
            if k == 2:
                kind = "I" if (arms[0] and arms[1]) or (arms[2] and arms[3]) else "L"
            if kind:
                out[kind] = out.get(kind, 0) + 1
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_junctions_hold_x_t_and_l(seed):
    """The junctions variant has X, T and L junctions in its geometry, as many as it notes
    (and at least one interior L besides the four corners)."""
    site = sites.make_site("junctions", seed, scan=False)
    got = _junction_kinds(site)
    assert got.get("X", 0) >= 1 and got.get("T", 0) >= 1 and got.get("L", 0) >= 5
    for kind in ("X", "T", "L", "free_end"):     # (the notes leave out the I of a missing partition's stub)
        assert got.get(kind, 0) == site.notes.get(f"junction_{kind}", 0), kind


def test_open_cavities_leave_ends_and_reveals_unscanned():
    """open_cavities: wall ends and the jambs, sills and soffits of openings are mostly
    unscanned (against the same site scanned without that defect), and gaps are cut."""
    def reveal_share(site):
        fk = site.scan_result.face_kind[site.labels == sites.FABRIC]
        rev = np.isin(fk, [FACE_KINDS.index(k) for k in ("end", "jamb", "sill", "soffit")])
        return rev.mean()
    hostile = sites.make_site("open_cavities", 0, **COARSE)
    clean = sites.make_site("open_cavities", 0, **COARSE, reveal_drop=0.0, end_drop=0.0)
    assert reveal_share(hostile) < 0.3 * reveal_share(clean)
    assert hostile.scan_result.info["gap_removed"] > 0


def test_one_sided_shells_are_scanned_from_outside_only(coarse):
    """one_sided: no station stands in a shell, so the faces looking into the shells are
    seen only through openings and over the broken wall tops: far fewer points than the
    faces looking out (bushes, scanned in and out, has about as many of each)."""
    def faces(site):
        p, n = site.to_local(site.points), site.normals
        fab, vert = site.labels == sites.FABRIC, np.abs(n[:, 2]) < 0.5
        inward, outward = np.zeros(len(p), bool), np.zeros(len(p), bool)
        for x0, y0, x1, y1 in _floor_rects(site):
            inside = (p[:, 0] > x0 + 0.02) & (p[:, 0] < x1 - 0.02) & (p[:, 1] > y0 + 0.02) & (p[:, 1] < y1 - 0.02)
            near = (p[:, 0] > x0 - 0.05) & (p[:, 0] < x1 + 0.05) & (p[:, 1] > y0 - 0.05) & (p[:, 1] < y1 + 0.05)
            towards = (((x0 + x1) / 2 - p[:, 0]) * n[:, 0] + ((y0 + y1) / 2 - p[:, 1]) * n[:, 1]) > 0
            inward |= inside & towards & vert & fab
            outward |= near & ~towards & vert & fab
        return inward.sum(), outward.sum()
    site = coarse["one_sided"]
    assert site.theta == 0.0 and len(_floor_rects(site)) >= 2
    for st in site.stations:
        x, y, _ = st.xyz
        assert not any(r[0] <= x <= r[2] and r[1] <= y <= r[3] for r in _floor_rects(site))
    inward, outward = faces(site)
    assert inward < 0.5 * outward
    inward, outward = faces(coarse["bushes"])
    assert inward > 0.5 * outward


def test_interior_only_never_sees_an_outer_face(coarse):
    site = coarse["interior_only"]
    (x0, y0, x1, y1), = _floor_rects(site)
    assert all(x0 < st.xyz[0] < x1 and y0 < st.xyz[1] < y1 for st in site.stations)
    p, n = site.to_local(site.points), site.normals
    fab = site.labels == sites.FABRIC
    outer = (((p[:, 0] < x0 + 0.05) & (n[:, 0] < -0.9)) | ((p[:, 0] > x1 - 0.05) & (n[:, 0] > 0.9))
             | ((p[:, 1] < y0 + 0.05) & (n[:, 1] < -0.9)) | ((p[:, 1] > y1 - 0.05) & (n[:, 1] > 0.9)))
    assert fab.sum() > 5000 and (outer & fab).sum() == 0


def test_thick_walls_and_towers():
    site = sites.make_site("thick_walls", 0, scan=False)
    fab = [s for s in site.solids if isinstance(s, Prism) and s.cls == FABRIC]
    assert any(isinstance(s.shape, Seg) and s.kind == "curtain" and s.shape.t >= 1.5 for s in fab)
    assert any(isinstance(s.shape, Arc) and s.shape.full and s.shape.t >= 1.5 for s in fab)
    assert sum(1 for s in fab if s.kind == "tower" and isinstance(s.shape, Seg) and s.shape.t >= 1.2) == 4
    assert any(s.kind == "wall" and s.shape.t >= 0.6 for s in fab)


def test_curved_walls_and_round_columns():
    site = sites.make_site("curved", 0, scan=False)
    arcs = {s.kind for s in site.solids if isinstance(s, Prism) and isinstance(s.shape, Arc)}
    assert {"apse", "curved_partition", "tower", "garden_wall"} <= arcs
    assert sum(1 for s in site.solids if isinstance(s, Prism) and s.kind == "column"
               and isinstance(s.shape, Disc)) >= 3


def test_bushes_stand_against_walls(coarse):
    site = coarse["bushes"]
    bushes = [s for s in site.solids if isinstance(s, Ellipsoid) and s.kind == "bush"]
    assert len(bushes) >= 28
    phi = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    near = 0
    for b in bushes:
        r = max(b.r[0], b.r[1]) + 0.35
        near += bool(_fabric_at(site, b.c[0] + r * np.cos(phi), b.c[1] + r * np.sin(phi),
                                np.full(len(phi), b.c[2])).any())
    assert near >= 10
    assert (site.labels == VEGETATION).sum() > 0.3 * len(site.points)


def test_furniture_against_walls_and_on_two_storeys(coarse):
    site = coarse["furniture"]
    items = [s for s in site.solids if isinstance(s, Prism) and s.cls == CLUTTER]
    tall = [s for s in items if s.kind in ("wardrobe", "bookshelf") and s.z1 - s.z0 >= 1.8]
    assert len(tall) >= 2 and any(s.kind == "stair" for s in items) and any(s.kind == "person" for s in items)
    # the tall items stand within 5 cm of a wall face
    flush = 0
    for s in tall:
        x0, y0, x1, y1 = s.shape.bbox()
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        probes = [(x0 - 0.06, cy), (x1 + 0.06, cy), (cx, y0 - 0.06), (cx, y1 + 0.06)]
        flush += bool(_fabric_at(site, *zip(*probes), [s.z0 + 0.5] * 4).any())
    assert flush >= 0.8 * len(tall)
    assert "plan_up_1.0" in site.sections and (site.labels == CLUTTER).sum() > 1000


def test_people_cars_and_ghosts(coarse):
    site = coarse["people_cars"]
    kinds = [s.kind for s in site.solids if s.cls == CLUTTER]
    assert len({s.obj for s in site.solids if getattr(s, "kind", "") == "car"}) >= 2
    assert len({s.obj for s in site.solids if getattr(s, "kind", "") == "person"}) >= 8
    assert "car" in kinds and (site.labels == CLUTTER).sum() > 500
    assert (site.labels == sites.GHOST).sum() > 100


def test_sparse_and_rotated_variants():
    assert 0.05 <= sites.make_site("sparse", 0, scan=False).config.spacing <= 0.06
    for v in ("combined", "oblique"):
        site = sites.make_site(v, 0, scan=False)
        assert math.radians(10) <= site.theta <= math.radians(40)
        assert any(s.axis == "custom" for s in site.sections.values())


# -- against the pipeline ------------------------------------------------------------------------
def test_truth_matches_a_complete_section():
    """A box wall at a bearing and an offset, scanned densely and completely: xsection's
    section matches the truth on the section's own frame (IoU > 0.99)."""
    site = sites.make_site("sanity_box", 0, theta=0.6, offset=(312.5, -148.25, 10.0), spacing=0.012)
    cloud = PointCloud.from_file_coordinates(site.points, attributes={"rgb": site.colors})
    for name in ("plan_1.5", "vert_x"):
        res = run_section(cloud, _plane(site.sections[name]), SectionParams(pixel=PIXEL))
        fabric, _ = site.truth(name, frame=sites.SectionFrame.from_result(res))
        mask = res.mask > 0
        assert (mask & fabric).sum() / (mask | fabric).sum() > 0.99, name
