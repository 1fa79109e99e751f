"""Placement and framing where the data is (robust extent, floor), not the bounding box;
plane values in the scene's (oriented) axes; auto-orient never tilts a level floor.

Synthetic clouds always; the real scans of ../shared/data when they are there (skipped
with the reason otherwise)."""
import os

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import coords, extent, orient  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.normpath(os.path.join(ROOT, "..", "shared", "data"))


def _rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


@pytest.fixture(scope="module")
def outlier_room(tmp_path_factory):
    """The box room (floor at z = 0, walls to 2.5 m, 4 x 3 m) with 2 % of its points
    scattered up to 600 m away: its bounding box centre is hundreds of metres off."""
    from conftest import box_room, write
    xyz, rgb, walls = box_room(seed=4)
    rng = np.random.default_rng(5)
    n = int(0.02 * len(xyz))
    far = rng.uniform(-600, 600, (n, 3)) + np.array([400.0, -300.0, 150.0])
    pts = np.vstack([xyz, far])
    col = np.vstack([rgb, np.full((n, 3), 90, np.uint8)])
    path = write(tmp_path_factory.mktemp("outliers") / "room_outliers.ply", pts, col)
    return path, xyz, walls


def _wall_angle(mask):
    """Angle (degrees, -45..45) by which a mask's walls are turned from the image axes:
    the turn whose row and column histograms of the outline pixels are sharpest (sum of
    squared counts of 1-pixel bins): a straight wall face along an axis collapses onto a
    few bins, a round blob's outline does not."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    r, c = np.nonzero(m - cv2.erode(m, np.ones((3, 3), np.uint8)))
    if len(r) > 200_000:
        pick = np.random.default_rng(0).choice(len(r), 200_000, replace=False)
        r, c = r[pick], c[pick]
    x, y = c - c.mean(), r - r.mean()

    def score(deg):
        a = np.radians(deg)
        xr = np.rint(x * np.cos(a) + y * np.sin(a)).astype(np.int64)
        yr = np.rint(-x * np.sin(a) + y * np.cos(a)).astype(np.int64)
        hx, hy = np.bincount(xr - xr.min()), np.bincount(yr - yr.min())
        return float(hx @ hx + hy @ hy)

    best = 0.0
    for span, step in ((45.0, 0.5), (0.75, 0.05)):
        cands = best + np.arange(-span, span + step / 2, step)
        best = float(cands[int(np.argmax([score(d) for d in cands]))])
    return float((best + 45.0) % 90.0 - 45.0)


def test_extent_ignores_far_outliers_and_finds_the_floor(outlier_room):
    _, xyz, _ = outlier_room
    rng = np.random.default_rng(1)
    far = rng.uniform(-600, 600, (int(0.02 * len(xyz)), 3))
    e = extent.extent_of(np.vstack([xyz, far]))
    assert np.all(e.lo > xyz.min(axis=0) - 0.5) and np.all(e.hi < xyz.max(axis=0) + 0.5)
    assert np.allclose(e.centre[:2], np.median(xyz[:, :2], axis=0), atol=0.3)
    assert e.floor == pytest.approx(0.0, abs=0.02)
    assert e.plan_height() == pytest.approx(extent.PLAN_HEIGHT, abs=0.02)


def test_presets_cut_where_the_data_is(outlier_room, tmp_path):
    path, xyz, walls = outlier_room
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    bb_centre = coords.object_bounds_world(cloud).mean(axis=0)
    assert np.linalg.norm(bb_centre[:2] - [2.0, 1.5]) > 100          # what the old presets used
    assert bpy.ops.xsection.add_section_plane(axis='TOP') == {'FINISHED'}
    top = bpy.context.active_object
    m = coords.matrix_np(top.matrix_world)
    assert m[2, 3] == pytest.approx(extent.PLAN_HEIGHT, abs=0.03)      # 1.2 m above the floor
    assert np.allclose(m[:2, 3], [2.0, 1.5], atol=0.4)                # on the room
    assert top.name == f"{cloud.name} top"
    # the preview quad and the section camera cover the room, not the outliers
    quad = np.array([list(v.co) for v in top.data.vertices])
    assert np.ptp(quad[:, 0]) < 8.0 and np.ptp(quad[:, 1]) < 6.5      # 6.6 x 5.1 m with the ground
    cam = top.xsection.section.camera
    assert 6.0 < cam.data.ortho_scale < 9.0
    assert bpy.ops.xsection.section(plane=top.name, directory=str(tmp_path / "top")) == {'FINISHED'}
    res = cv2.imread(str(tmp_path / "top" / "mask.png"), cv2.IMREAD_GRAYSCALE)
    assert res.shape[0] * res.shape[1] < 1_000_000 and np.count_nonzero(res) > 0
    for view, k, want in (('FRONT', 1, 1.5), ('SIDE', 0, 2.0)):
        assert bpy.ops.xsection.add_section_plane(axis=view) == {'FINISHED'}
        p = bpy.context.active_object
        assert coords.matrix_np(p.matrix_world)[k, 3] == pytest.approx(want, abs=0.4)
        assert bpy.ops.xsection.section(plane=p.name, directory=str(tmp_path / view)) == {'FINISHED'}
    # the view preset of a new cloud's plane: the same heights
    assert bpy.ops.wm.read_factory_settings(use_empty=True) == {'FINISHED'}
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    assert bpy.ops.xsection.view_preset(view='TOP') == {'FINISHED'}
    assert bpy.context.active_object.matrix_world.translation.z == pytest.approx(1.2, abs=0.03)


def test_renders_frame_the_data(outlier_room, tmp_path):
    path, _, _ = outlier_room
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(axis='TOP') == {'FINISHED'}
    plane = bpy.context.active_object
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "sec")) == {'FINISHED'}
    for view in ('ORTHO', 'PERSPECTIVE'):
        png = tmp_path / f"{view}.png"
        assert bpy.ops.xsection.render(filepath=str(png), view=view, resolution=320,
                                       plane=plane.name) == {'FINISHED'}
        grey = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
        rows, cols = np.nonzero(grey < 200)
        # the room fills the picture (the outliers would make it a speck)
        assert np.ptp(cols) > 0.5 * grey.shape[1] and np.ptp(rows) > 0.4 * grey.shape[0], view


def test_plane_values_are_in_the_oriented_frame(room, tmp_path):
    """import -> auto_orient -> add_section_plane(plane="z=1.0") -> section: a squared plan
    at 1.0 m in the scene, whatever the file's turn; space='FILE' keeps the file's axes."""
    path, xyz, rgb, _ = room
    turn = _rot(2, 21.0) @ _rot(0, 1.5)
    from xsection_addon.core.io.readers.ply import write_ply
    p = str(tmp_path / "turned.ply")
    write_ply(p, xyz @ turn.T, rgb=rgb)
    assert bpy.ops.xsection.import_cloud(filepath=p) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.auto_orient() == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    m = coords.matrix_np(plane.matrix_world)
    assert np.allclose(m[:3, 2], [0, 0, 1], atol=1e-6) and np.allclose(m[:3, 0], [1, 0, 0], atol=1e-6)
    assert m[2, 3] == pytest.approx(1.0, abs=1e-5)
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "scene")) == {'FINISHED'}
    mask = cv2.imread(str(tmp_path / "scene" / "mask.png"), cv2.IMREAD_GRAYSCALE)
    assert abs(_wall_angle(mask)) < 0.5
    # the file's axes: the plan comes out turned by the file's 21°
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0", space='FILE', cloud=cloud.name) == {'FINISHED'}
    fplane = bpy.context.active_object
    assert coords.plane_from_object(fplane, cloud).name == "top"
    assert bpy.ops.xsection.section(plane=fplane.name, directory=str(tmp_path / "file")) == {'FINISHED'}
    mask = cv2.imread(str(tmp_path / "file" / "mask.png"), cv2.IMREAD_GRAYSCALE)
    assert abs(abs(_wall_angle(mask)) - 21.0) < 1.0


def test_scene_space_is_the_file_for_a_cloud_not_turned(geo_room):
    path = geo_room[0]
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane="z=251.0") == {'FINISHED'}
    p = coords.plane_from_object(bpy.context.active_object, cloud)
    assert p.name == "top" and p.origin[2] == 251.0


def test_auto_orient_pivots_on_the_data(outlier_room):
    path, xyz, _ = outlier_room
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    before = cloud_mod.cloud_extent(cloud).centre
    assert bpy.ops.xsection.auto_orient() == {'FINISHED'}
    after = cloud_mod.cloud_extent(cloud).centre
    assert np.linalg.norm(after - before) < 0.3        # the room stays where it was


def test_auto_orient_keeps_a_level_floor_level():
    """A level floor with walls leaning by 1.2° (a poor scan's registration, or battered walls):
    plumbing would tilt the floor; auto-orient keeps it level."""
    rng = np.random.default_rng(7)
    floor = np.c_[rng.uniform(0, 20, 20000), rng.uniform(0, 12, 20000), rng.normal(0, 0.004, 20000)]
    lean = np.tan(np.radians(1.2))
    walls = []
    for x0 in (0.0, 5.0, 10.0, 15.0, 20.0):
        z = rng.uniform(0, 3, 3000)
        walls.append(np.c_[x0 + lean * z + rng.normal(0, 0.004, 3000), rng.uniform(0, 12, 3000), z])
    pts = np.vstack([floor] + walls)
    o = orient.auto_orient(pts)
    assert o.floor_tilt_before < 0.05
    assert o.floor_tilt_after <= o.floor_tilt_before + orient.FLOOR_SLACK_DEG
    assert (o.rotation @ [0, 0, 1.0])[2] > np.cos(np.radians(0.15))
    # without the level floor the same walls are made plumb (the sloping-site behaviour)
    tilted = floor.copy()
    tilted[:, 2] += tilted[:, 0] * np.tan(np.radians(2.0))
    o2 = orient.auto_orient(np.vstack([tilted] + walls))
    assert o2.method.startswith("plumb")


# -- the real scans --------------------------------------------------------------------------
REAL = {  # file: (file z of the floor, what it is)
    "scan2bim_floor_sample3.ply": -0.86,
    "snack_ifc_scan_15mm.ply": 1.02,
    "arles_saint_blaise_5cm.ply": -3.15,
}


def _real(name):
    path = os.path.join(SHARED, name)
    if not os.path.isfile(path):
        pytest.skip(f"real scan {name} not present in {SHARED} (../shared/data: only in the project's CI)")
    return path


def floor_tilt(xyz_file, rotation, floor_z, cell=2.0):
    """The floor's tilt (degrees) and height spread (m, 5-95 % of its cells) after
    ``rotation``: the points within 0.25 m of the file's floor height, the median height
    of every 2 m cell, a plane fitted to the main level by trimmed least squares
    (independent of orient.floor_fit)."""
    sel = np.abs(xyz_file[:, 2] - floor_z) < 0.25
    q = xyz_file[sel] @ np.asarray(rotation).T
    ij = np.floor((q[:, :2] - q[:, :2].min(0)) / cell).astype(np.int64)
    key = ij[:, 0] * 100_000 + ij[:, 1]
    order = np.argsort(key, kind="stable")
    key, q = key[order], q[order]
    u, start, cnt = np.unique(key, return_index=True, return_counts=True)
    ok = cnt >= 20
    med = np.array([np.median(q[s:s + c, 2]) for s, c in zip(start[ok], cnt[ok])])
    xy = np.array([q[s:s + c, :2].mean(0) for s, c in zip(start[ok], cnt[ok])])
    A = np.c_[xy, np.ones(len(xy))]
    keep = np.abs(med - np.median(med)) < 0.05
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(A[keep], med[keep], rcond=None)
        keep = np.abs(med - A @ coef) < 0.03
    tilt = float(np.degrees(np.arctan(np.hypot(coef[0], coef[1]))))
    lo, hi = np.percentile(med[keep], (5, 95))
    return tilt, float(hi - lo)


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_scan_auto_orient_and_documented_session(name, tmp_path):
    """The documented session on a real scan: import -> auto_orient -> Top preset ->
    section -> render.  The floor is no more tilted than in the file (the floor scan
    was 0.05° in the file and 1.2° after the old auto-orient), the preset plan is 1.2 m
    above the floor, the plan is squared, the render frames the building."""
    path = _real(name)
    from xsection_addon.core.io.readers import open_cloud
    xyz = open_cloud(path).local_xyz().astype(np.float64)
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.auto_orient() == {'FINISHED'}
    rot = coords.matrix_np(cloud.matrix_world)[:3, :3]
    t0, s0 = floor_tilt(xyz, np.eye(3), REAL[name])
    t1, s1 = floor_tilt(xyz, rot, REAL[name])
    print(f"{name}: floor tilt {t0:.3f}° -> {t1:.3f}°, spread {s0:.3f} -> {s1:.3f} m")
    assert t1 <= t0 + 0.1 and s1 <= s0 + 0.02, (t0, t1, s0, s1)
    if name != "arles_saint_blaise_5cm.ply":           # interiors: level floors
        assert t1 < 0.2
    assert bpy.ops.xsection.add_section_plane(axis='TOP') == {'FINISHED'}
    plane = bpy.context.active_object
    ext = cloud_mod.cloud_extent(cloud)
    assert plane.matrix_world.translation.z == pytest.approx(ext.floor + 1.2, abs=0.01)
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "plan")) == {'FINISHED'}
    mask = cv2.imread(str(tmp_path / "plan" / "mask.png"), cv2.IMREAD_GRAYSCALE)
    assert np.count_nonzero(mask) > 1000
    if name != "arles_saint_blaise_5cm.ply":   # Arles: the square's long oblique facade leads the mask
        assert abs(_wall_angle(mask)) < 0.5, _wall_angle(mask)
    png = tmp_path / "persp.png"
    assert bpy.ops.xsection.render(filepath=str(png), view='PERSPECTIVE', resolution=320,
                                   plane=plane.name) == {'FINISHED'}
    grey = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    rows, cols = np.nonzero(grey < 200)
    assert np.ptp(cols) > 0.4 * grey.shape[1], "the building is a speck"
