"""End-to-end section of a synthetic room: correctness and the file contract."""
import json
import os

import cv2
import numpy as np
import pytest

from xs_testutil import room_cloud
from xsection_addon.core.cloud import PointCloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io.export import read_section, write_section
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import STAGES, process_raster, run_section
from xsection_addon.core.section.plane import Plane


def iou(a, b):
    a, b = a > 0, b > 0
    return (a & b).sum() / max(1, (a | b).sum())


def truth_on_frame(truth, result, offset=(0, 0)):
    uc, vc = result.frame.centres()
    return truth(uc - offset[0], vc - offset[1])


def test_plan_section_of_room_matches_truth(room):
    xyz, truth = room
    res = run_section(PointCloud(xyz=xyz), Plane.axis("z", 1.0), SectionParams(pixel=0.02))
    assert list(res.stages) == [s for s in STAGES if s != "ground"]
    t = truth_on_frame(truth, res)
    assert iou(res.mask, t) > 0.97
    # the room itself stays open, the wall cavities are filled
    holes = res.stats["holes"]
    assert holes["kept"] == 1                                         # the room
    assert holes["filled_area_m2"] + holes["leaky_filled_area_m2"] > 5.0  # wall cavities (6.1 m²)
    assert res.slab_points > 1000


def test_subpixel_correction_removes_outward_bias(room):
    xyz, truth = room
    plane = Plane.axis("z", 1.0)
    on = run_section(PointCloud(xyz=xyz), plane, SectionParams(pixel=0.05))
    off = run_section(PointCloud(xyz=xyz), plane, SectionParams(pixel=0.05, subpixel=False))
    t = truth_on_frame(truth, on)
    fp_on = ((on.mask > 0) & ~t).sum()
    fp_off = ((off.mask > 0) & ~t).sum()
    assert fp_on < 0.6 * fp_off
    assert iou(on.mask, t) > iou(off.mask, t)


def test_vertical_section_gets_ground_base():
    xyz, _ = room_cloud(spacing=0.04)
    rng = np.random.default_rng(0)
    ground = np.c_[rng.random((20000, 2)) * [6, 5] - 0.5, np.zeros(20000)]
    res = run_section(PointCloud(xyz=np.r_[xyz, ground]), Plane.axis("y", 1.5),
                      SectionParams(pixel=0.04))
    assert "ground" in res.stages
    m = res.mask
    # below the ground line (z < 0) everything is solid, above it the room is open
    uc, vc = res.frame.centres()
    below = (vc < -0.1) & (uc > -3.5) & (uc < -0.5)
    room_air = (vc > 0.3) & (vc < 2.0) & (uc > -3.5) & (uc < -0.5)  # u = -x on a front view
    assert (m[below] > 0).mean() > 0.99
    assert (m[room_air] > 0).mean() < 0.01


def test_auto_picks_reach_and_thickness(room):
    xyz, truth = room
    res = run_section(PointCloud(xyz=xyz), Plane.axis("z", 1.0), SectionParams(pixel=0.02, auto=True))
    a = res.auto
    assert a is not None and a["reach_px"] >= 1 and res.params["k"] * res.params["depth"] == a["reach_px"]
    assert 0.02 < a["spacing_m"] < 0.06          # the room is sampled at 3 cm
    assert 0.1 <= res.params["thickness"] <= 0.5
    assert iou(res.mask, truth_on_frame(truth, res)) > 0.97


def test_auto_warns_about_thin_slab(room):
    xyz, _ = room
    res = run_section(PointCloud(xyz=xyz), Plane.axis("z", 1.0),
                      SectionParams(pixel=0.02, auto=True, thickness=0.04))
    assert any("under 3x the point spacing" in w for w in res.warnings)


def test_empty_slab_is_an_error(room):
    xyz, _ = room
    with pytest.raises(XSectionError, match="empty slab"):
        run_section(PointCloud(xyz=xyz), Plane.axis("z", 10.0), SectionParams())


def test_process_raster_is_pure():
    raw = np.zeros((60, 60), np.uint8)
    raw[10, 10:50] = raw[50, 10:50] = raw[10:51, 10] = raw[10:51, 50] = 255
    raw[10, 20:22] = 0
    keep = raw.copy()
    from xsection_addon.core.section.raster import Frame
    stages, stats = process_raster(raw, Frame(0, 1.2, 0.02, 60, 60), 1, 3, SectionParams(), False)
    assert np.array_equal(raw, keep)
    assert stages["final"][30, 30] == 255     # 0.78 m cavity: filled
    assert all(img.dtype == np.uint8 and img.shape == raw.shape for img in stages.values())


def test_write_contract_and_georeference(tmp_path):
    off = np.array([512300.0, 5401200.0, 231.0])
    xyz, truth = room_cloud(spacing=0.04)
    p = tmp_path / "geo.ply"
    write_ply(str(p), xyz + off, double=True)
    out = tmp_path / "sec"
    res = run_section(str(p), Plane.axis("z", off[2] + 1.0), SectionParams(pixel=0.04))
    files = write_section(res, str(out))
    assert set(files) >= {"mask.png", "section.png", "section.json"}
    mask, meta = read_section(str(out))
    assert mask.dtype == np.uint8 and mask.ndim == 2 and set(np.unique(mask)) <= {0, 255}
    assert (meta["height"], meta["width"]) == mask.shape
    rgba = cv2.imread(str(out / "section.png"), cv2.IMREAD_UNCHANGED)
    assert rgba.shape == mask.shape + (4,) and np.array_equal(rgba[..., 3] > 0, mask > 0)
    for name in ("raw", "dilated", "closed", "holes", "filled", "final"):
        assert any(f.endswith(f"_{name}.png") for f in os.listdir(out))
    # geotransform maps filled pixel centres back onto the walls in FILE coordinates
    g, pl = meta["geotransform"], meta["plane"]
    rows, cols = np.nonzero(mask)
    u = g[0] + (cols + 0.5) * g[1] + (rows + 0.5) * g[2]
    v = g[3] + (cols + 0.5) * g[4] + (rows + 0.5) * g[5]
    world = np.array(pl["origin"]) + u[:, None] * np.array(pl["u"]) + v[:, None] * np.array(pl["v"])
    assert np.allclose(world[:, 2], off[2] + 1.0)
    on_wall = truth(world[:, 0] - off[0], world[:, 1] - off[1])
    assert on_wall.mean() > 0.97
    assert meta["source"]["shift"][0] != 0 and meta["points_in_slab"] > 0
    assert {"slab", "raster", "dilate", "erode", "holes", "write"} <= set(meta["timings_s"])
    assert meta["parameters"]["k"] == 1 and meta["thickness"] == 0.5


def test_write_is_atomic_on_failure(tmp_path, monkeypatch, room):
    xyz, _ = room
    res = run_section(PointCloud(xyz=xyz), Plane.axis("z", 1.0), SectionParams(pixel=0.05))
    import xsection_addon.core.io.outdir as od
    real = od.blob_bytes

    def boom(name, data):          # the disk fills up at the last file
        if name == "section.json":
            raise OSError(28, "No space left on device")
        return real(name, data)
    monkeypatch.setattr(od, "blob_bytes", boom)
    with pytest.raises(XSectionError, match="No space left"):
        write_section(res, str(tmp_path / "out"))
    assert os.listdir(tmp_path) == []


def test_rewrite_removes_stale_stage_files(tmp_path):
    xyz, _ = room_cloud(spacing=0.05)
    ground = np.c_[np.random.default_rng(0).random((5000, 2)) * 5, np.zeros(5000)]
    cloud = PointCloud(xyz=np.r_[xyz, ground])
    out = str(tmp_path / "o")
    write_section(run_section(cloud, Plane.axis("y", 1.5), SectionParams(pixel=0.05)), out)
    assert any("ground" in f for f in os.listdir(out))
    write_section(run_section(cloud, Plane.axis("z", 1.0), SectionParams(pixel=0.05)), out)
    assert not any("ground" in f for f in os.listdir(out))
    assert json.load(open(os.path.join(out, "section.json")))["plane"]["name"] == "top"


def test_plan_sections_get_world_files(tmp_path, room):
    xyz, truth = room
    res = run_section(PointCloud(xyz=xyz), Plane.axis("z", 1.0), SectionParams(pixel=0.05))
    write_section(res, str(tmp_path / "plan"))
    lines = [float(x) for x in open(tmp_path / "plan" / "mask.pgw").read().split()]
    g = res.frame.geotransform
    assert lines[:4] == [0.05, 0.0, 0.0, -0.05]
    assert np.isclose(lines[4], g[0] + 0.025) and np.isclose(lines[5], g[3] - 0.025)  # pixel centre
    front = run_section(PointCloud(xyz=xyz), Plane.axis("y", 1.5), SectionParams(pixel=0.05))
    write_section(front, str(tmp_path / "front"))
    assert not (tmp_path / "front" / "mask.pgw").exists()      # a section is not a map
