"""Elevation backdrop: z-buffer, depth window, shading, splatting, alignment, CLI."""
import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from xs_testutil import ROOT, room_cloud
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.drawings.backdrop import make_backdrop, render_backdrop
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io import georef
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame


def _wall(y, x0, x1, z0, z1, step, rgb):
    xs, zs = np.meshgrid(np.arange(x0, x1, step), np.arange(z0, z1, step))
    p = np.stack([xs.ravel(), np.full(xs.size, y), zs.ravel()], 1)
    return p, np.tile(np.array(rgb, np.uint8), (len(p), 1))


def test_nearest_point_wins_and_depth_window():
    # plane y = 0 looking along -Y: behind is y < 0
    near, c1 = _wall(-1.0, 0.0, 1.0, 0.0, 1.0, 0.02, (200, 0, 0))
    far, c2 = _wall(-3.0, 0.0, 2.0, 0.0, 1.0, 0.02, (0, 0, 200))
    front, c3 = _wall(+0.5, 0.0, 2.0, 0.0, 1.0, 0.02, (0, 200, 0))     # cut away
    deep, c4 = _wall(-12.0, 0.0, 2.0, 0.0, 1.0, 0.02, (9, 9, 9))      # beyond the limit
    xyz = np.concatenate([near, far, front, deep])
    rgb = np.concatenate([c1, c2, c3, c4])
    cloud = PointCloud(xyz=xyz, attributes={"rgb": rgb})
    plane = Plane.axis("y", 0.0)                                        # u = -x, v = z
    frame = Frame(-2.2, 1.2, 0.04, 60, 40)
    bd = make_backdrop(cloud, plane, frame, depth_limit=10.0, shade="depth", gap_fill=0)
    col_near = int((-(0.5) - frame.u0) / 0.04)      # x = 0.5: both walls behind
    col_far = int((-(1.5) - frame.u0) / 0.04)       # x = 1.5: only the far wall
    row = int((1.2 - 0.5) / 0.04)
    assert bd.depth[row, col_near] == pytest.approx(1.0, abs=1e-4)
    assert bd.depth[row, col_far] == pytest.approx(3.0, abs=1e-4)
    assert bd.image[row, col_near, 0] < bd.image[row, col_far, 0]      # near is darker
    assert np.nanmax(bd.depth) <= 10.0                                   # the deep wall is out
    rgbd = make_backdrop(cloud, plane, frame, depth_limit=10.0, shade="rgb", fade=0.0, gap_fill=0)
    assert tuple(rgbd.image[row, col_near]) == (200, 0, 0)
    assert tuple(rgbd.image[row, col_far]) == (0, 0, 200)
    assert not np.any(np.all(rgbd.image == (0, 200, 0), axis=2))       # nothing in front is drawn
    with pytest.raises(XSectionError, match="rgb"):
        make_backdrop(PointCloud(xyz=xyz), plane, frame, shade="rgb")
    with pytest.raises(XSectionError):
        make_backdrop(cloud, plane, frame, depth_limit=0)


def test_splat_hides_far_surface_behind_sparse_near_one():
    frame = Frame(0.0, 2.0, 0.02, 100, 100)
    plane = Plane.axis("z", 0.0)
    rng = np.random.default_rng(0)
    # a near surface sampled every 2 pixels, a dense far one
    g = np.arange(0.01, 2.0, 0.04)
    nu, nv = [a.ravel() for a in np.meshgrid(g, g)]
    fu, fv = [a.ravel() for a in np.meshgrid(np.arange(0.01, 2.0, 0.02), np.arange(0.01, 2.0, 0.02))]
    u = np.concatenate([nu, fu])
    v = np.concatenate([nv, fv])
    depth = np.concatenate([np.full(len(nu), 1.0), np.full(len(fu), 5.0)]).astype(np.float32)
    raw = render_backdrop(frame, plane, u, v, depth, gap_fill=0)
    assert np.nanmean(raw.depth) > 3.0                # the far surface shows through the gaps
    spl = render_backdrop(frame, plane, u, v, depth, gap_fill=1)
    assert np.nanmax(spl.depth[2:-2, 2:-2]) == pytest.approx(1.0)   # hidden behind the near one


def test_backdrop_cli_alignment_and_world_file(tmp_path):
    xyz, _ = room_cloud(spacing=0.04)
    ply = tmp_path / "room.ply"
    write_ply(str(ply), xyz)
    sec = tmp_path / "sec"
    run = lambda *a: subprocess.run([sys.executable, "-m", "xsection_addon", *map(str, a)], capture_output=True,
                                    text=True, cwd=ROOT, timeout=120)
    r = run("section", ply, "--plane", "z=1.0", "--pixel", "0.04", "--out", sec, "--no-stages")
    assert r.returncode == 0, r.stderr
    r = run("backdrop", ply, sec, "--depth-limit", "5")
    assert r.returncode == 0, r.stderr
    mask = cv2.imread(str(sec / "mask.png"), cv2.IMREAD_UNCHANGED)
    bd = cv2.imread(str(sec / "backdrop.png"))
    assert bd.shape[:2] == mask.shape
    info = json.load(open(sec / "backdrop.json"))
    assert info["depth_limit"] == 5.0 and info["pixels_covered"] > 0
    meta = json.load(open(sec / "section.json"))
    wf = georef.read_world_file(str(sec / "backdrop.pgw"))
    g = meta["geotransform"]
    assert wf[0] == pytest.approx(g[1]) and wf[3] == pytest.approx(g[5])
    assert wf[4] == pytest.approx(g[0] + g[1] / 2) and wf[5] == pytest.approx(g[3] + g[5] / 2)   # pixel centre
    # a side section through the room sees the inner face of the west wall 2 m behind the cut
    side = tmp_path / "side"
    assert run("section", ply, "--plane", "x=2.0", "--pixel", "0.04", "--out", side, "--no-stages").returncode == 0
    assert run("backdrop", ply, side, "--depth-limit", "5", "--gap-fill", "0").returncode == 0
    sm = json.load(open(side / "section.json"))
    img = cv2.imread(str(side / "backdrop.png"))
    g = sm["geotransform"]
    col = int((1.5 - g[0]) / g[1])                       # u = +Y for a side section
    row = int((1.25 - g[3]) / g[5])                      # v = z
    assert img[row, col].max() < 250                     # seen
    assert not os.path.exists(side / "backdrop.pgw")     # no world file for a vertical section
    r = run("backdrop", ply, sec, "--shade", "rgb")
    assert r.returncode == 2 and "rgb" in r.stderr


def test_drawing_frames_the_elevation_behind_the_cut(tmp_path):
    """A low wall at the cut, a tall one behind it: the drawing's frame holds the tall one."""
    low, _ = _wall(0.0, 0.0, 4.0, 0.0, 1.0, 0.03, (0, 0, 0))
    low2, _ = _wall(0.1, 0.0, 4.0, 0.0, 1.0, 0.03, (0, 0, 0))
    tall, _ = _wall(-2.0, 0.0, 4.0, 0.0, 4.0, 0.03, (0, 0, 0))
    ply = tmp_path / "walls.ply"
    write_ply(str(ply), np.concatenate([low, low2, tall]))
    out = tmp_path / "d"
    r = subprocess.run([sys.executable, "-m", "xsection_addon", "drawing", str(ply), "--plane", "y=0.05",
                        "--pixel", "0.03", "--no-ground", "--formats", "svg", "--out", str(out), "--no-stages"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    meta = json.load(open(out / "section.json"))
    assert meta["frame"]["v_max"] >= 4.0                   # the slab alone reaches 1 m
    img = cv2.imread(str(out / "backdrop.png"))
    rows = np.nonzero(np.any(img < 250, axis=2))[0]
    assert rows.min() >= 3                                 # not cut off at the top edge
    assert (out / "drawing.svg").exists() and not (out / "sheet.pdf").exists()
