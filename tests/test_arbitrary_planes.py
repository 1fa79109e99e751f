"""Sections on planes of any orientation, on a rotated copy of a synthetic ruin.

The ruin's points are rotated by 30° about the vertical through the site centre.
The rotated image of an axis plane (origin, normal and up rotated) cuts the
rotated cloud exactly where the axis plane cuts the original, and its plane
coordinates (u, v) are the same numbers, so on the same frame the two
sections must agree — through different code paths (the axis plane reads one
coordinate column, the rotated one the full dot product).  A plan on the
world-aligned grid of the rotated cloud (walls at 30° to the pixels) is
scored against the exact solid rotated the same way.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from xs_testutil import ROOT
from xsection_addon.core.analysis.evaluate import compare_masks
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_synth import ruins

ANGLE = np.radians(30.0)
R = np.array([[np.cos(ANGLE), -np.sin(ANGLE), 0.0], [np.sin(ANGLE), np.cos(ANGLE), 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def rotated():
    ruin, cloud = ruins.sample_ruin("medium", size=0.5)
    x0, y0, x1, y1 = ruin.site
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    rot = PointCloud.from_file_coordinates((cloud.file_xyz - centre) @ R.T + centre)
    return ruin, cloud, rot, centre


def rotate_plane(p: Plane, centre) -> Plane:
    return Plane.from_normal(centre + R @ (p.origin - centre), R @ p.normal, R @ p.v)


@pytest.mark.parametrize("name", ["front_rooms_apse", "side_courtyard_nave", "plan_z1.0"])
def test_rotated_section_matches_axis_section(rotated, name):
    ruin, cloud, rot, centre = rotated
    plane = dict(ruin.suggested_sections())[name]
    axis = run_section(cloud, plane, SectionParams())
    f = axis.frame
    p2 = rotate_plane(plane, centre)
    if not name.startswith("plan"):
        assert p2.axis_index is None                      # a genuinely oblique plane (full dot product)
    assert np.allclose(p2.u, R @ plane.u) and np.allclose(p2.v, R @ plane.v)
    r2 = run_section(rot, p2, SectionParams(frame=[f.u0, f.v1, f.u1, f.v0]))
    assert r2.frame == f
    m = compare_masks(r2.mask, axis.mask)
    assert m["iou"] >= 0.97, m
    truth = ruin.section_truth(plane, f)                  # the same solid, unrotated frame
    iou_axis = compare_masks(axis.mask, truth)["iou"]
    iou_rot = compare_masks(r2.mask, truth)["iou"]
    assert iou_rot >= iou_axis - 0.005 and iou_rot > 0.95, (iou_rot, iou_axis)
    # world-mapped pixel centres: the rotated section's lie on the rotated plane and map
    # back (inverse rotation) onto the axis section's
    g = r2.frame.geotransform
    cols = np.array([0, f.width // 2, f.width - 1])
    rows = np.array([0, f.height // 3, f.height - 1])
    u = g[0] + (cols + 0.5) * g[1]
    v = g[3] + (rows + 0.5) * g[5]
    w2 = p2.world(u, v)
    w1 = plane.world(u, v)
    assert np.allclose((w2 - centre) @ R + centre, w1, atol=1e-9)
    assert np.abs((w2 - p2.origin) @ p2.normal).max() < 1e-9


def test_plan_on_a_grid_oblique_to_the_walls(rotated):
    """The rotated cloud's plan on its default (world x, y) grid: walls run at 30° to the pixels."""
    ruin, cloud, rot, centre = rotated
    plane = Plane.axis("z", dict(ruin.suggested_sections())["plan_z1.0"].origin[2])
    axis = run_section(cloud, plane, SectionParams())
    iou_axis = compare_masks(axis.mask, ruin.section_truth(plane, axis.frame))["iou"]
    r3 = run_section(rot, plane, SectionParams())
    uc, vc = r3.frame.centres()
    world = np.stack([uc.ravel(), vc.ravel(), np.full(uc.size, plane.origin[2])], 1)
    truth = ruin.inside((world - centre) @ R + centre).reshape(r3.frame.shape).astype(np.uint8) * 255
    iou = compare_masks(r3.mask, truth)["iou"]
    # the boundary correction is exact for straight surfaces at any angle to the pixels:
    # walls at 30° score like axis-aligned ones (measured 0.996 vs 0.998 on the dense ruin)
    assert iou >= 0.98 and iou >= iou_axis - 0.01, (iou, iou_axis)


def test_cli_oblique_section_to_world_dxf(rotated, tmp_path):
    ezdxf = pytest.importorskip("ezdxf")
    ruin, cloud, rot, centre = rotated
    plane = rotate_plane(dict(ruin.suggested_sections())["front_rooms_apse"], centre)
    ply = tmp_path / "rot.ply"
    write_ply(str(ply), rot.file_xyz)
    sec = tmp_path / "sec"
    fmt = lambda a: ",".join(f"{x:.12f}" for x in a)
    run = lambda *a: subprocess.run([sys.executable, "-m", "xsection_addon", *map(str, a)], capture_output=True,
                                    text=True, cwd=ROOT, timeout=180)
    r = run("section", ply, f"--origin={fmt(plane.origin)}", f"--normal={fmt(plane.normal)}",
            f"--up={fmt(plane.v)}", "--out", sec, "--no-stages")
    assert r.returncode == 0, r.stderr
    meta = json.load(open(sec / "section.json"))
    assert np.allclose(meta["plane"]["u"], plane.u, atol=1e-9)
    r = run("vector", sec, "--dxf", tmp_path / "rot.dxf", "--dxf-coords", "world")
    assert r.returncode == 0, r.stderr
    from xsection_addon.core.drawings.dxf import read_dxf_regions
    _, hatches = read_dxf_regions(str(tmp_path / "rot.dxf"))
    assert hatches
    pts = np.concatenate([w for rings in hatches for w, _, _ in rings])
    assert np.abs((pts - plane.origin) @ plane.normal).max() < 1e-6   # standing in the rotated plane
    assert pts[:, 2].max() > 2.0                                       # upright: real heights
