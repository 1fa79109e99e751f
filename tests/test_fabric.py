"""Fabric or clutter, cavities from face pairs, and evidence kept: scanned box scenes
(tests/xs_scenes.py) with line of sight, so pockets behind furniture, one-sided walls and
unscanned jambs come out as in real scans."""
import cv2
import numpy as np
import pytest

import xs_scenes as S
from xs_testutil import box_surface
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane

K3 = np.ones((3, 3), np.uint8)


def section(pts, z, **kw):
    return run_section(PointCloud.from_file_coordinates(pts), Plane.axis("z", z),
                       SectionParams(**{"thickness": 0.4, **kw}))


def near(mask, r=1):
    return cv2.dilate((mask > 0).astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0


def evidence_kept(res):
    """Share of the raw pixels (specks aside) within one pixel of the mask or the clutter."""
    raw = res.stages["raw"] > 0
    n, lab, st, _ = cv2.connectedComponentsWithStats(near(raw, 2).astype(np.uint8), connectivity=8)
    big = st[:, cv2.CC_STAT_AREA] * res.frame.pixel ** 2 >= res.params["denoise_area"]
    raw &= big[lab]
    held = near(res.mask) | near(res.clutter)
    return (raw & held).sum() / max(1, raw.sum())


@pytest.fixture(scope="module")
def furnished():
    return S.room(window_sill=1.1, outside_station=True)


def test_cupboard_against_a_wall_is_clutter_not_poche(furnished):
    pts, fabric, clutter = furnished
    res = section(pts, 1.2)
    cup = near(S.plan_truth(clutter, res.frame, 1.2), 2) & ~near(S.plan_truth(fabric, res.frame, 1.2), 2)
    raw = res.stages["raw"] > 0
    assert (raw & cup).sum() > 100                                   # the scan saw the cupboard
    assert ((res.clutter > 0) & raw & cup).sum() >= 0.9 * (raw & cup).sum()
    assert ((res.mask > 0) & cup).sum() <= 0.05 * cup.sum()          # no pocket filled behind it
    assert res.stats["clutter_area_m2"] > 0


def test_sofa_in_a_low_plan_is_clutter(furnished):
    pts, fabric, clutter = furnished
    res = section(pts, 0.6)
    sofa = S.plan_truth(clutter[1:], res.frame, 0.6)
    assert ((res.mask > 0) & sofa).sum() <= 0.05 * sofa.sum()
    assert ((res.clutter > 0) & near(sofa, 2)).sum() > 0


def test_window_sill_inside_the_slab_is_beyond_not_a_wall(furnished):
    pts, fabric, clutter = furnished
    res = section(pts, 1.2)                                         # the slab reaches down to the 1.1 m sill
    uc, vc = res.frame.centres()
    opening = (uc > 6.0) & (uc < 6.3) & (vc > 2.05) & (vc < 2.95)
    assert ((res.mask > 0) & opening).sum() <= 0.05 * opening.sum()
    assert ((res.clutter > 0) & opening).sum() > 0.3 * opening.sum()  # drawn as what lies beyond


def test_wall_scanned_from_both_sides_is_filled(furnished):
    pts, fabric, clutter = furnished
    res = section(pts, 1.2)
    south = S.plan_truth([fabric[1]], res.frame, 1.2)               # east of the door, seen from outside too
    assert ((res.mask > 0) & south).sum() >= 0.9 * south.sum()


def test_evidence_is_never_deleted(furnished):
    pts, fabric, clutter = furnished
    for z in (0.6, 1.2):
        assert evidence_kept(section(pts, z)) >= 0.99


def test_wall_seen_from_one_side_is_its_measured_line_and_is_reported():
    pts, fabric, clutter = S.room(cupboard=False, sofa=False)       # stations inside only
    res = section(pts, 1.2)
    west = S.plan_truth([fabric[4]], res.frame, 1.2)                # the west wall, seen from the room
    raw = res.stages["raw"] > 0
    face = raw & near(west, 2)
    assert face.sum() > 200 and (face & near(res.mask)).sum() >= 0.99 * face.sum()
    assert res.stats["one_sided_evidence_share"] > 0.5
    assert any("one side only" in w for w in res.warnings)


@pytest.mark.parametrize("thick", [0.4, 0.9])
def test_wall_cavity_open_at_its_ends_is_filled_from_its_faces(thick):
    """Both faces of a wall scanned, its ends (jambs) never: no closed outline, and at 0.9 m
    the open ends are wider than the leak gap of the hole fill."""
    rng = np.random.default_rng(3)
    pts = box_surface((0, 0, 0), (8, thick, 3), 0.02, rng)
    pts = pts[(pts[:, 0] > 1e-6) & (pts[:, 0] < 8 - 1e-6) & (pts[:, 2] > 1e-6)]   # no end faces, no foot
    ground = np.c_[rng.uniform(-2, 10, 60000), rng.uniform(-3, 3 + thick, 60000), np.zeros(60000)]
    ground = ground[(ground[:, 1] < 0) | (ground[:, 1] > thick)]
    res = section(np.concatenate([pts, ground]), 1.5)
    uc, vc = res.frame.centres()
    core = (uc > 0.5) & (uc < 7.5) & (vc > 0.05) & (vc < thick - 0.05)
    assert ((res.mask > 0) & core).sum() >= 0.95 * core.sum()


def test_floor_seen_between_two_walls_is_never_filled():
    """Two thin walls 0.9 m apart, scanned from between them: a passage, not a wall's cavity,
    although it is narrower than the widest wall cavity filled."""
    walls = [((0, 0, 0), (6, 0.12, 2.8)), ((0, 1.02, 0), (6, 1.14, 2.8)), ((-1, -1, -0.2), (7, 2.2, 0))]
    pts = S.scan(walls, [(1.0, 0.57, 1.5), (5.0, 0.57, 1.5)], spacing=0.03)
    res = section(pts, 1.2)
    uc, vc = res.frame.centres()
    passage = (uc > 0.5) & (uc < 5.5) & (vc > 0.3) & (vc < 0.85)
    assert ((res.mask > 0) & passage).sum() == 0


def test_a_shrub_against_a_wall_outdoors_is_clutter():
    rng = np.random.default_rng(5)
    wall = S.scan([((0, 0, 0), (6, 0.3, 2.5)), ((-3, -4, -0.2), (9, 4, 0))],
                  [(3, -3, 1.5), (3, 3.3, 1.5)], spacing=0.02)
    # a shrub: scattered leaves in an ellipsoid 1.2 m across, 1.4 m high, 0.5 m from the wall
    n = 6000
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    e *= rng.random(n)[:, None] ** (1 / 3)
    shrub = e * (0.6, 0.6, 0.7) + (2.0, -1.1, 0.7)
    res = section(np.concatenate([wall, shrub]), 1.0)
    uc, vc = res.frame.centres()
    bush = (uc - 2.0) ** 2 / 0.36 + (vc + 1.1) ** 2 / 0.36 <= 1.0
    assert ((res.mask > 0) & bush).sum() <= 0.1 * bush.sum()
    assert ((res.clutter > 0) & bush).sum() > 0.1 * bush.sum()
    assert evidence_kept(res) >= 0.99


def test_without_clutter_everything_is_fabric(furnished):
    pts, fabric, clutter = furnished
    res = section(pts, 1.2, clutter=False)
    assert np.array_equal(res.stages["fabric"], res.stages["closed"])
    assert "evidence" not in res.stats and not any("not told" in w for w in res.warnings)


def test_a_thick_curtain_wall_is_filled_and_a_closed_room_is_not():
    """A 2.4 m thick wall scanned from both sides (its core far wider than the widest
    cavity filled between two faces) is a wall: free ground is seen beyond both faces and
    none within.  A 2.8 m square room that no station looked into, walled by thin walls,
    is no wall: it is as wide as it is long."""
    solids = [((0, 0, 0), (12, 2.4, 4)), ((-3, -4, -0.2), (15, 9, 0)),
              ((3, 5, 0), (6.2, 5.2, 3)), ((3, 8.0, 0), (6.2, 8.2, 3)),
              ((3, 5.2, 0), (3.2, 8.0, 3)), ((6.0, 5.2, 0), (6.2, 8.0, 3))]
    pts = S.scan(solids, [(6, -3, 1.6), (6, 4.0, 1.6), (1, 6.6, 1.6), (8, 6.6, 1.6)], spacing=0.03)
    res = section(pts, 1.2)
    uc, vc = res.frame.centres()
    core = (uc > 1) & (uc < 11) & (vc > 0.2) & (vc < 2.2)
    room = (uc > 3.4) & (uc < 5.8) & (vc > 5.4) & (vc < 7.8)
    assert ((res.mask > 0) & core).sum() >= 0.95 * core.sum()
    assert res.stats["thick_wall_m2"] > 10
    assert ((res.mask > 0) & room).sum() <= 0.02 * room.sum()
    assert section(pts, 1.2, thick_wall=0.0).stats["thick_wall_m2"] == 0


def test_wall_behind_a_cupboard_keeps_its_thickness():
    """The north wall scanned from both sides, a cupboard hiding its inner face over 1.4 m:
    the wall is drawn its full 0.3 m thick behind the cupboard (its thickness from where both
    faces were seen), the cupboard is not poché."""
    _, fabric, clutter = S.room(sofa=False)
    pts = S.scan(fabric + clutter, [(4.5, 3.0, 1.5), (1.5, 1.5, 1.4), (1.7, 8.0, 1.5), (5.0, 8.0, 1.5)])
    res = section(pts, 1.2)
    uc, vc = res.frame.centres()
    behind = (uc > 1.1) & (uc < 2.3) & (vc > 5.04) & (vc < 5.26)     # the wall's core behind it
    cupboard = (uc > 1.1) & (uc < 2.3) & (vc > 4.5) & (vc < 4.9)
    mask = res.mask > 0
    assert (mask & behind).sum() >= 0.9 * behind.sum()
    assert (mask & cupboard).sum() <= 0.05 * cupboard.sum()
    assert res.stats["hidden_face_m2"] > 0.1


def test_a_parked_car_outdoors_is_clutter_and_a_low_ruined_corner_is_not():
    # a street: ground, a tall wall, a parked car (body and cabin), a ruined corner 1.6 m high
    car = [((2.0, -3.0, 0.3), (6.5, -1.2, 0.95)), ((3.0, -2.9, 0.95), (5.5, -1.3, 1.5))]
    corner = [((9.0, -4.0, 0), (11.5, -3.5, 1.6)), ((9.0, -3.5, 0), (9.5, -1.5, 1.6))]
    solids = [((-1, 0, 0), (13, 0.4, 4.0)), ((-3, -8, -0.2), (15, 4, 0))] + car + corner
    pts = S.scan(solids, [(4.2, -5.5, 2.0), (1.0, -0.8, 2.0), (7.5, -0.8, 2.0), (12.5, -2.5, 2.0)], spacing=0.02)
    res = section(pts, 1.2)
    uc, vc = res.frame.centres()
    inside = lambda box: (uc >= box[0][0]) & (uc <= box[1][0]) & (vc >= box[0][1]) & (vc <= box[1][1])
    cabin = inside(car[1])
    assert ((res.mask > 0) & cabin).sum() <= 0.02 * cabin.sum()          # the car is no poché
    assert ((res.clutter > 0) & cabin).sum() > 0                           # ... but grey
    assert res.stats["evidence"]["under_ceiling_share"] < 0.05             # its roof is no ceiling
    for box in corner:
        b = inside(box)
        assert ((res.mask > 0) & b).sum() >= 0.9 * b.sum(), box            # the ruin is fabric
    face = (res.stages["raw"] > 0) & (vc > -0.1) & (vc < 0.1) & (uc > 0) & (uc < 12)
    assert (near(res.mask) & face).sum() >= 0.95 * face.sum()             # and the wall's face
    assert evidence_kept(res) >= 0.99


def test_a_room_seen_through_its_door_from_outside_is_not_a_thick_wall():
    """A 10 m house seen from the street only, one station looking in through its open door:
    the floor is seen in the fan through the door, nothing else inside.  The unseen margin
    along the inner walls lies between one face and that free space, not between two faces:
    it is no thick wall's core (it used to be filled as one, 44 m²)."""
    w, side = 0.3, 10.0
    half = side / 2
    walls = [((0, 0, 0), (side, w, 3)), ((0, side - w, 0), (side, side, 3)), ((side - w, w, 0), (side, side - w, 3)),
             ((0, w, 0), (w, half - 0.6, 3)), ((0, half + 0.6, 0), (w, side - w, 3)),   # the door
             ((0, half - 0.6, 2.1), (w, half + 0.6, 3))]
    solids = walls + [((-8, -5, -0.2), (side + 5, side + 5, 0))]
    stations = [(-4.0, half, 1.6), (half, -3, 1.6), (half, side + 3, 1.6), (side + 3, half, 1.6)]
    pts = S.scan(solids, stations, spacing=0.03)
    res = section(pts, 1.2)
    uc, vc = res.frame.centres()
    room = (uc > 0.5) & (uc < side - 0.5) & (vc > 0.5) & (vc < side - 0.5)
    assert ((res.mask > 0) & room).sum() <= 0.02 * room.sum()
    assert res.stats["thick_wall_m2"] == 0
    assert evidence_kept(res) >= 0.99


def test_a_garden_wall_under_a_tree_canopy_is_fabric():
    """A tree's canopy over a 1.5 m garden wall is no ceiling: its points fill the bins under
    its underside as well (no open air below it), so the wall need not reach it.  Taken as a
    ceiling, it made the whole wall clutter."""
    rng = np.random.default_rng(0)
    wall = ((0, 0, 0), (6, 0.4, 1.5))
    ground = ((-6, -6, -0.2), (12, 6, 0))
    pts = S.scan([wall, ground], [(3, -3, 1.6), (3, 3.5, 1.6), (-3, 0.2, 1.6), (9, 0.2, 1.6)], spacing=0.03)
    n = 60000                                   # the canopy: a flattened ellipsoid 2.2 .. 4.4 m, 60 % in its shell
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.where(rng.random(n) < 0.6, rng.uniform(0.85, 1.0, n), rng.uniform(0, 1, n) ** (1 / 3))
    canopy = np.array([3.0, 0.2, 3.3]) + d * np.array([3.5, 3.0, 1.1]) * r[:, None]
    res = section(np.concatenate([pts, canopy]), 1.0, thickness=0.5)
    uc, vc = res.frame.centres()
    core = (uc > 0.2) & (uc < 5.8) & (vc > 0.05) & (vc < 0.35)
    assert res.stats["evidence"]["under_ceiling_share"] < 0.05
    assert ((res.mask > 0) & core).sum() >= 0.95 * core.sum()
