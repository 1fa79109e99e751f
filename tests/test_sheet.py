"""Drawing sheets: paper size, true scale, world file, does-not-fit warning, CLI."""
import json
import os
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from xs_testutil import ROOT, room_cloud
from xsection_addon.core.drawings import conventions as dw
from xsection_addon.core.drawings.sheet import render_sheet
from xsection_addon.core.drawings.vector import vectorize
from xsection_addon.core.io import georef
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane


@pytest.fixture(scope="module")
def plan():
    xyz, _ = room_cloud(spacing=0.03, offset=(512300.0, 5401200.0, 250.0))   # UTM-sized numbers
    plane = Plane.axis("z", 251.0)
    res = run_section(xyz_cloud(xyz), plane, SectionParams(pixel=0.02))
    meta = {"plane": plane.to_dict(), "parameters": res.params, "source": {"path": "room.ply"},
            "thickness": 0.5, "pixel": 0.02, "points_in_slab": res.slab_points, "stats": res.stats,
            "xsection_version": "test", "created": "2026-01-02T03:04:05+00:00"}
    return res, vectorize(res.mask, res.frame, plane), meta


def xyz_cloud(xyz):
    from xsection_addon.core.cloud import PointCloud
    return PointCloud.from_file_coordinates(xyz)


def test_scales_and_papers():
    assert dw.parse_scale("1:50") == 50 and dw.parse_scale("100") == 100 and dw.parse_scale("1/20") == 20
    assert dw.paper_size("a3", landscape=True) == (420.0, 297.0)
    bar = dw.scale_bar(50)
    assert 40 <= bar.length_m * dw.mm_per_m(50) <= 90
    assert dw.fitting_scale((30.0, 20.0), (380.0, 220.0)) == 100
    assert dw.fitting_scale((30.0, 25.0), (380.0, 220.0)) == 200
    for bad in ("0", "1:0", "abc", "-5"):
        with pytest.raises(Exception):
            dw.parse_scale(bad)


def test_pdf_page_size_png_world_file_and_true_scale(plan, tmp_path):
    res, outline, meta = plan
    r = render_sheet(outline, meta, pdf=str(tmp_path / "s.pdf"), png=str(tmp_path / "s.png"), paper="A3",
                     landscape=True, scale=50, dpi=100)
    assert r.fits and not r.warnings
    pdf = open(tmp_path / "s.pdf", "rb").read()
    assert pdf.startswith(b"%PDF")
    box = [float(x) for x in re.search(rb"/MediaBox \[ *([\d. ]+)\]", pdf).group(1).split()]
    assert box[2] == pytest.approx(420 / 25.4 * 72, abs=0.5) and box[3] == pytest.approx(297 / 25.4 * 72, abs=0.5)
    img = cv2.imread(str(tmp_path / "s.png"))
    assert img.shape[1] == int(420 / 25.4 * 100) and abs(img.shape[0] - 297 / 25.4 * 100) <= 1
    wf = georef.read_world_file(r.world_file)
    assert wf[0] == pytest.approx(25.4 / 100 * 50 / 1000, rel=1e-6)     # one sheet pixel in metres at 1:50
    assert wf[3] == pytest.approx(-wf[0]) and wf[1] == 0 and wf[2] == 0
    # the world file puts the sheet's poché pixels (inside the drawing area) on the section's poché
    from xsection_addon.core.drawings.sheet import sheet_layout
    (W, H), draw, _, _ = sheet_layout("A3", True)
    px = 100 / 25.4
    c0, c1 = int((draw[0] + 2) * px), int((draw[0] + draw[2] - 2) * px)
    r0, r1 = int((H - draw[1] - draw[3] + 2) * px), int((H - draw[1] - 2) * px)
    dark = np.zeros(img.shape[:2], bool)
    dark[r0:r1, c0:c1] = np.all(img[r0:r1, c0:c1] < 45, axis=2)
    rows, cols = np.nonzero(dark)
    assert len(rows) > 1000
    x = wf[4] + cols * wf[0]
    y = wf[5] + rows * wf[3]
    f = res.frame
    c = np.floor((x - f.u0) / f.pixel).astype(int)
    rr = np.floor((f.v0 - y) / f.pixel).astype(int)
    ok = (c >= 0) & (c < f.width) & (rr >= 0) & (rr < f.height)
    assert ok.mean() > 0.99
    # ink on the sheet lies on the cut (the 0.5 mm outline stroke reaches < 1 section pixel out) ...
    grown = cv2.dilate(res.mask, np.ones((3, 3), np.uint8))
    hit = grown[rr[ok], c[ok]] > 0
    assert hit.mean() > 0.995
    # ... and the cut's interior is inked on the sheet where the world file says
    core = cv2.erode(res.mask, np.ones((3, 3), np.uint8))
    mr, mc = np.nonzero(core)
    xs, ys = f.u0 + (mc + 0.5) * f.pixel, f.v0 - (mr + 0.5) * f.pixel
    sc = np.round((xs - wf[4]) / wf[0]).astype(int)
    sr = np.round((ys - wf[5]) / wf[3]).astype(int)
    assert np.all(img[sr, sc] < 45, axis=1).mean() > 0.99
    # and the drawing's size on the sheet is the true size: the cut is 4.8 m wide -> 96 mm at 1:50
    b = outline.bounds()
    u0, u1 = b[0], b[2]
    on = cols[ok][hit]
    width_mm = (on.max() - on.min() + 1) * 25.4 / 100
    assert width_mm == pytest.approx((u1 - u0) * 1000 / 50, abs=1.0)


def test_does_not_fit_warning(plan, tmp_path):
    res, outline, meta = plan
    r = render_sheet(outline, meta, png=str(tmp_path / "a4.png"), paper="A4", landscape=False, scale=10, dpi=60)
    assert not r.fits
    assert "cropped" in r.warnings[0] and "1:" in r.warnings[0]
    assert r.suggested_scale is not None and r.suggested_scale > 10
    ok = render_sheet(outline, meta, png=str(tmp_path / "ok.png"), paper="A4", landscape=False,
                      scale=r.suggested_scale, dpi=60)
    assert ok.fits and not ok.warnings


def test_vertical_section_has_no_world_file_and_view_key(tmp_path):
    xyz, _ = room_cloud(spacing=0.04)
    plane = Plane.axis("x", 2.0)
    res = run_section(xyz_cloud(xyz), plane, SectionParams(pixel=0.04))
    meta = {"plane": plane.to_dict(), "parameters": res.params, "source": {}, "thickness": 0.5,
            "pixel": 0.04, "stats": res.stats}
    r = render_sheet(vectorize(res.mask, res.frame, plane), meta, png=str(tmp_path / "v.png"), scale=50, dpi=60)
    assert r.world_file is None and not os.path.exists(tmp_path / "v.pgw")
    assert dw.view_description(plane).startswith("section, looking west")


def test_drawing_and_sheet_cli(tmp_path):
    xyz, _ = room_cloud(spacing=0.04)
    ply = tmp_path / "room.ply"
    write_ply(str(ply), xyz)
    run = lambda *a: subprocess.run([sys.executable, "-m", "xsection_addon", *map(str, a)], capture_output=True,
                                    text=True, cwd=ROOT, timeout=180)
    out = tmp_path / "d"
    r = run("drawing", ply, "--plane", "y=1.5", "--pixel", "0.04", "--out", out, "--scale", "fit",
            "--paper", "A4", "--portrait", "--dpi", "80", "--no-stages")
    assert r.returncode == 0, r.stderr
    for f in ("mask.png", "section.json", "backdrop.png", "drawing.svg", "drawing.dxf", "sheet.pdf", "sheet.png"):
        assert (out / f).exists(), f
    assert "warning" not in r.stderr
    r = run("sheet", out, "--png", tmp_path / "too_big.png", "--scale", "5", "--paper", "A4", "--dpi", "60")
    assert r.returncode == 0 and "warning:" in r.stderr and "cropped" in r.stderr
    r = run("sheet", out, "--paper", "B7")
    assert r.returncode == 2 and r.stderr.startswith("error:")
    r = run("vector", out, "--json", tmp_path / "o.json", "--geojson", tmp_path / "o.geojson")
    assert r.returncode == 2 and "GeoJSON is for plans" in r.stderr
    assert not (tmp_path / "o.json").exists()                     # nothing written on error


def _outline_of(w, h, pixel=0.05, pad=1.0):
    """The outline of a solid w x h m rectangle (a plan) in a frame ``pad`` m wider a side."""
    from xsection_addon.core.section.raster import Frame
    n = int(round(pad / pixel))
    frame = Frame(-pad, h + pad, pixel, int(round(w / pixel)) + 2 * n, int(round(h / pixel)) + 2 * n)
    mask = np.zeros(frame.shape, np.uint8)
    mask[n:frame.height - n, n:frame.width - n] = 255
    return vectorize(mask, frame, Plane.axis("z", 1.0)), frame


def test_pick_layout_fits_the_largest_standard_scale_and_orientation():
    from xsection_addon.core.drawings.sheet import pick_layout
    from xsection_addon.core.drawings.writers import pick_scale
    # A3 drawing area: landscape 382 x 223 mm, portrait 259 x 346 mm; content = the cut + 0.5 m a side
    wide, _ = _outline_of(70.0, 40.0)
    assert pick_layout("fit", wide, "A3") == (200.0, True)            # 71 x 41 m: 355 x 205 mm
    tall, _ = _outline_of(60.0, 72.0)
    assert pick_layout("fit", tall, "A3") == (250.0, False)           # 61 x 73 m: 244 x 292 mm portrait
    assert pick_layout("fit", tall, "A3", True) == (500.0, True)      # landscape only at 1:500
    assert pick_scale("fit", tall, "A3", True) == 500.0
    sq, _ = _outline_of(20.0, 20.0)
    assert pick_layout("fit", sq, "A3") == (100.0, True)              # both fit 1:100: landscape
    # an explicit scale wins; the orientation is the one the drawing fits at it
    assert pick_layout(100, tall, "A3") == (100.0, True)              # fits neither: landscape, cropped
    assert pick_layout(250, tall, "A3") == (250.0, False)
    assert pick_layout(50, sq, "A3", False) == (50.0, False)
    # a backdrop seen beyond the cut counts, as the sheet frames it
    cut, frame = _outline_of(20.0, 20.0, pad=10.0)
    bd = np.full(frame.shape + (3,), 120, np.uint8)                   # seen across the 40 m frame
    assert pick_layout("fit", cut, "A3") == (100.0, True)
    assert pick_layout("fit", cut, "A3", None, bd) == (200.0, True)


def test_drawing_defaults_fit_the_sample_ruin_and_an_explicit_scale_still_wins(tmp_path):
    """The sample ruin's plan: at the old default 1:100 it is cropped on A3 (309 x 249 mm);
    the default now picks 1:200 and nothing is cropped; --scale 100 still crops and warns."""
    from xsection_synth import ruins
    _, cloud = ruins.sample_ruin("sparse", seed=0, size=1.0)
    ply = str(tmp_path / "ruin.ply")
    write_ply(ply, cloud.file_xyz, rgb=cloud.attributes.get("rgb"))
    run = lambda *a: subprocess.run([sys.executable, "-m", "xsection_addon", *map(str, a)], capture_output=True,
                                    text=True, cwd=ROOT, timeout=300)
    out = tmp_path / "d"
    r = run("drawing", ply, "--plane", "z=1.0", "--out", out, "--formats", "svg,png", "--no-stages", "--dpi", "50")
    assert r.returncode == 0, r.stderr
    assert "cropped" not in r.stderr and "at 1:200 (the largest standard scale that fits) on A3 landscape" in r.stdout
    svg = open(out / "drawing.svg").read()
    w_mm = float(re.search(r'width="([\d.]+)mm"', svg).group(1))
    assert 100 < w_mm < 200                                   # the SVG at the same 1:200
    img = cv2.imread(str(out / "sheet.png"))
    assert img.shape[1] > img.shape[0]                        # A3 landscape
    r = run("sheet", out, "--png", tmp_path / "s100.png", "--scale", "100", "--dpi", "50")
    assert r.returncode == 0 and "cropped" in r.stderr and "at 1:100 ->" in r.stdout
    r = run("sheet", out, "--png", tmp_path / "fit.png", "--dpi", "50")
    assert r.returncode == 0 and "cropped" not in r.stderr and "1:200 (the largest" in r.stdout
    r = run("sheet", out, "--png", tmp_path / "a4p.png", "--dpi", "50", "--paper", "A4", "--portrait")
    assert r.returncode == 0 and "A4 portrait at 1:200 (the largest" in r.stdout, r.stdout   # 155 x 125 mm
