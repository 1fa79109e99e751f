"""Auto-orient never tilts a level floor and turns the cloud about its data.

Synthetic clouds always; the real scans of ../shared/data when they are there (skipped
with the reason otherwise)."""
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import coords, orient  # noqa: E402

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
def test_real_scan_auto_orient_keeps_the_floor_level(name, tmp_path):
    """The floor is no more tilted than in the file (the floor scan: 0.04° in the file,
    0.52° after the old auto-orient)."""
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
