"""The clutter class in the drawings: read back from a section folder, an SVG layer ``clutter``
and a DXF layer ``CLUTTER`` under the poché, a sheet legend entry, and the CLI's
``--clutter show|hide`` on vector, sheet, drawing and series."""
import re
from collections import OrderedDict

import cv2
import numpy as np
import pytest

from xs_cliutil import cli, one_line_error
from xsection_addon.core.analysis.evaluate import compare_masks
from xsection_addon.core.drawings.dxf import CLUTTER_LAYER, read_dxf_regions, write_dxf
from xsection_addon.core.drawings.svg import svg_document
from xsection_addon.core.drawings.vector import clutter_from_section, outline_from_section, vectorize
from xsection_addon.core.io.export import read_clutter, write_section
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import STAGES, SectionResult
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame

PIXEL = 0.05
GREY = "#a0b0c0"          # not the default: the drawings must take the section's own clutter colour


def synthetic_result():
    """A 4 x 3 m plan at 5 cm: a wall ring (the poché) with a 'sofa' and a 'cupboard' inside
    (clutter), and a third grey patch outside the ring."""
    frame = Frame(0.0, 3.0, PIXEL, 80, 60)
    mask = np.zeros(frame.shape, np.uint8)
    mask[4:56, 4:76] = 255
    mask[10:50, 10:70] = 0
    clutter = np.zeros(frame.shape, np.uint8)
    clutter[20:30, 20:40] = 255                 # sofa
    clutter[11:16, 50:69] = 255                 # cupboard against the north wall
    clutter[57:60, 30:50] = 255                 # outside the ring
    stages = OrderedDict((name, np.zeros(frame.shape, np.uint8)) for name in STAGES)
    stages["final"], stages["clutter"] = mask, clutter
    params = SectionParams(pixel=PIXEL, clutter_color=GREY).as_dict()
    params["thickness"] = 0.5
    res = SectionResult(plane=Plane.axis("z", 1.0), frame=frame, params=params, stages=stages, slab_points=1000,
                        stats={"section_area_m2": float((mask > 0).sum()) * PIXEL ** 2},
                        source={"path": "synthetic.ply", "format": "ply", "points": 1000})
    return res


@pytest.fixture()
def section_dir(tmp_path):
    res = synthetic_result()
    write_section(res, str(tmp_path / "sec"))
    return tmp_path / "sec", res


def svg_paths(text, prefix):
    return re.findall(rf'<path id="{prefix}_\d+" d="([^"]*)" fill="([^"]*)"', text)


def raster_svg_paths(paths, meta, frame):
    """Pixels of ``frame`` whose centre lies inside the SVG paths (even-odd, test_vector's oracle)."""
    from test_vector import raster_rings
    k, u_left, v_top = meta["mm_per_m"], meta["u_left"], meta["v_top"]
    rings = []
    for d, _ in paths:
        for sub in d.split("Z"):
            sub = sub.strip().lstrip("M")
            if sub:
                xy = np.array([[float(a) for a in p.split(",")] for p in sub.split()])
                rings.append(np.stack([u_left + xy[:, 0] / k, v_top - xy[:, 1] / k], 1))
    return raster_rings(rings, frame)


def test_read_clutter_from_the_stage_image_and_without_stages_from_section_png(tmp_path):
    res = synthetic_result()
    write_section(res, str(tmp_path / "a"))
    write_section(res, str(tmp_path / "b"), stages=False)
    assert not (tmp_path / "b" / "stage_10_clutter.png").exists()
    for d in ("a", "b"):
        got = read_clutter(str(tmp_path / d))
        assert got is not None and np.array_equal(got > 0, res.clutter > 0), d
    assert read_clutter(str(tmp_path / "missing")) is None


def test_svg_clutter_layer_under_the_poche_round_trips(section_dir):
    d, res = section_dir
    outline, meta = outline_from_section(str(d), tolerance=0.0)
    clutter = clutter_from_section(str(d), outline, 0.0)
    assert len(clutter.regions) == 3
    f = res.frame
    full = (f.u0, f.v1, f.u1, f.v0)
    text = svg_document(outline, scale=50, extent=full, clutter=clutter, clutter_fill=GREY)
    # the layer sits between the backdrop and the poché
    pos = [text.index(f'<g id="{g}"') for g in ("BACKDROP", "clutter", "SECTION_POCHE", "SECTION_OUTLINE")]
    assert pos == sorted(pos)
    paths = svg_paths(text, "clutter")
    assert len(paths) == 3 and {fill for _, fill in paths} == {GREY}
    md = json_meta(text)
    back = raster_svg_paths(paths, md, f)
    assert compare_masks(back, res.clutter)["iou"] == pytest.approx(1.0)
    # not asked for: no layer, no grey path; the poché is the same either way
    plain = svg_document(outline, scale=50, extent=full)
    assert 'id="clutter"' not in plain and not svg_paths(plain, "clutter")
    assert svg_paths(plain, "poche") == svg_paths(text, "poche")


def json_meta(text):
    import json
    return json.loads(re.search(r"<xsection>(.*?)</xsection>", text, re.S).group(1))


def test_dxf_clutter_layer_hatches_before_the_poche(section_dir, tmp_path):
    d, res = section_dir
    outline, meta = outline_from_section(str(d), tolerance=0.0)
    clutter = clutter_from_section(str(d), outline, 0.0)
    path = write_dxf(outline, tmp_path / "c.dxf", scale=50, coords="both", clutter=clutter, clutter_fill=GREY)
    doc, hatches = read_dxf_regions(path, layer=CLUTTER_LAYER)
    assert CLUTTER_LAYER in {layer.dxf.name for layer in doc.layers}
    assert len(hatches) == 3
    _, flat = read_dxf_regions(path, layer=CLUTTER_LAYER, space="SECTION_2D")
    assert len(flat) == 3
    msp = doc.modelspace()
    grey = msp.query(f'HATCH[layer=="{CLUTTER_LAYER}"]')
    assert all(h.rgb == (0xa0, 0xb0, 0xc0) for h in grey)
    assert len(msp.query(f'LWPOLYLINE[layer=="{CLUTTER_LAYER}"]')) == len(clutter.rings())
    order = [e.dxf.layer for e in msp if e.dxftype() == "HATCH"]
    assert order.index("SECTION_POCHE") > max(i for i, n in enumerate(order) if n == CLUTTER_LAYER)
    # the hatches lie in the plan z = 1 at the clutter's place
    for rings in hatches:
        for w, closed, _ in rings:
            assert closed and np.abs(w[:, 2] - 1.0).max() < 1e-9
    plain = write_dxf(outline, tmp_path / "p.dxf", scale=50)
    doc2, none = read_dxf_regions(plain, layer=CLUTTER_LAYER)
    assert CLUTTER_LAYER not in {layer.dxf.name for layer in doc2.layers} and none == []


def _grey_pixels(png, rgb):
    img = cv2.imread(str(png))[:, :, ::-1]
    return int(np.all(img == rgb, axis=2).sum())


def test_cli_vector_and_sheet_show_clutter_by_default_and_hide_it_on_request(section_dir, tmp_path):
    d, res = section_dir
    r = cli("vector", d, "--svg", tmp_path / "show.svg", "--dxf", tmp_path / "show.dxf", "--quiet")
    assert r.returncode == 0, r.stderr
    r = cli("vector", d, "--svg", tmp_path / "hide.svg", "--dxf", tmp_path / "hide.dxf", "--clutter", "hide", "-q")
    assert r.returncode == 0, r.stderr
    show, hide = (tmp_path / "show.svg").read_text(), (tmp_path / "hide.svg").read_text()
    assert 'id="clutter"' in show and len(svg_paths(show, "clutter")) == 3
    assert 'id="clutter"' not in hide and not svg_paths(hide, "clutter")
    assert {f for _, f in svg_paths(show, "clutter")} == {GREY}          # the section's clutter colour
    import ezdxf
    layers = lambda p: {layer.dxf.name for layer in ezdxf.readfile(str(p)).layers}
    assert CLUTTER_LAYER in layers(tmp_path / "show.dxf") and CLUTTER_LAYER not in layers(tmp_path / "hide.dxf")
    # the sheet: the clutter's grey (and its legend swatch) only when shown
    for mode in ("show", "hide"):
        r = cli("sheet", d, "--png", tmp_path / f"{mode}.png", "--dpi", "60", "--paper", "A4", "--clutter", mode)
        assert r.returncode == 0, r.stderr
    rgb = (0xa0, 0xb0, 0xc0)
    assert _grey_pixels(tmp_path / "show.png", rgb) > 200 and _grey_pixels(tmp_path / "hide.png", rgb) == 0
    r = cli("vector", d, "--svg", tmp_path / "x.svg", "--clutter", "maybe")
    assert one_line_error(r, "--clutter") and not (tmp_path / "x.svg").exists()


def test_cli_vector_finds_the_clutter_of_a_section_without_stage_images(tmp_path):
    res = synthetic_result()
    write_section(res, str(tmp_path / "s"), stages=False)
    r = cli("vector", tmp_path / "s", "--svg", tmp_path / "o.svg", "-q")
    assert r.returncode == 0, r.stderr
    assert len(svg_paths((tmp_path / "o.svg").read_text(), "clutter")) == 3


@pytest.fixture(scope="module")
def furnished_ply(tmp_path_factory):
    """A small furnished room (tests/xs_scenes.py) scanned from two stations inside, 4 cm samples."""
    import xs_scenes as S
    return S.furnished_ply(tmp_path_factory.mktemp("furnished"))


def test_cli_drawing_end_to_end_clutter_show_and_hide(furnished_ply, tmp_path):
    """The whole pipeline on a furnished room: the section's own clutter (the sofa, the cupboard)
    comes out as the SVG's grey layer and the DXF's CLUTTER hatches, or not at all with hide."""
    common = ("--plane", "z=0.6", "--thickness", "0.4", "--pixel", "0.04", "--formats", "svg,dxf",
              "--no-backdrop", "-q")
    r = cli("drawing", furnished_ply, *common, "--out", tmp_path / "show")
    assert r.returncode == 0, r.stderr
    r = cli("drawing", furnished_ply, *common, "--clutter", "hide", "--out", tmp_path / "hide")
    assert r.returncode == 0, r.stderr
    stage = cv2.imread(str(tmp_path / "show" / "stage_10_clutter.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert stage.sum() > 50                                      # the sofa at least
    n = cv2.connectedComponents(stage.astype(np.uint8), connectivity=8)[0] - 1
    show = (tmp_path / "show" / "drawing.svg").read_text()
    assert len(svg_paths(show, "clutter")) == n
    assert 'id="clutter"' not in (tmp_path / "hide" / "drawing.svg").read_text()
    doc, hatches = read_dxf_regions(str(tmp_path / "show" / "drawing.dxf"), layer=CLUTTER_LAYER)
    assert len(hatches) == n
    doc2, none = read_dxf_regions(str(tmp_path / "hide" / "drawing.dxf"), layer=CLUTTER_LAYER)
    assert none == [] and CLUTTER_LAYER not in {layer.dxf.name for layer in doc2.layers}
    # the poché is the same drawing either way
    _, a = read_dxf_regions(str(tmp_path / "show" / "drawing.dxf"))
    _, b = read_dxf_regions(str(tmp_path / "hide" / "drawing.dxf"))
    assert len(a) == len(b) and all(np.allclose(x[0][0], y[0][0]) for x, y in zip(a, b))


def test_cli_series_svg_follows_the_clutter_flag(furnished_ply, tmp_path):
    common = ("--axis", "z", "--from", "0.6", "--to", "0.6", "--step", "1", "--thickness", "0.4", "--pixel", "0.04",
              "--svg", "--dxf", "--no-stages", "-q")
    r = cli("series", furnished_ply, *common, "--out", tmp_path / "show")
    assert r.returncode == 0, r.stderr
    r = cli("series", furnished_ply, *common, "--clutter", "hide", "--out", tmp_path / "hide")
    assert r.returncode == 0, r.stderr
    (show,), (hide,) = (list((tmp_path / m).glob("*/outline.svg")) for m in ("show", "hide"))
    assert svg_paths(show.read_text(), "clutter") and 'id="clutter"' not in hide.read_text()
