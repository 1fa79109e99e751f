"""Vector outlines: exact crack tracing, holes, simplification, world coordinates,
and the SVG / DXF round trips (polygons rasterised back on the mask's grid)."""
import json
import os
import re

import cv2
import numpy as np
import pytest

import xs_testutil  # noqa: F401  (puts the repository on sys.path)
from xsection_addon.core.analysis.evaluate import compare_masks
from xsection_addon.core.drawings.dxf import LAYERS, read_dxf_regions, write_dxf
from xsection_addon.core.drawings.svg import read_svg_rings, svg_document, write_svg
from xsection_addon.core.drawings.vector import ring_area, trace_mask, vectorize
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.raster import Frame
from xsection_synth import ruins


def raster_rings(rings, frame):
    """Independent oracle: even-odd fill of rings (plane metres) sampled at pixel centres."""
    H, W = frame.shape
    acc = np.zeros((H, W + 1), np.int64)
    for ring in rings:
        x = (ring[:, 0] - frame.u0) / frame.pixel
        y = (frame.v0 - ring[:, 1]) / frame.pixel
        x2, y2 = np.roll(x, -1), np.roll(y, -1)
        for a, b, c, d in zip(x, y, x2, y2):
            if b == d:
                continue
            lo, hi = min(b, d), max(b, d)
            r0, r1 = int(np.ceil(lo - 0.5)), int(np.ceil(hi - 0.5))
            rows = np.arange(max(r0, 0), min(r1, H))
            if not len(rows):
                continue
            yc = rows + 0.5
            xc = a + (yc - b) * (c - a) / (d - b)
            col = np.clip(np.floor(xc - 0.5).astype(np.int64) + 1, 0, W)
            np.add.at(acc, (rows, col), 1)
    return ((np.cumsum(acc, axis=1)[:, :W] % 2) * 255).astype(np.uint8)


def test_oracle_fills_a_square_by_pixel_centres():
    f = Frame(0.0, 1.0, 0.1, 10, 10)
    sq = np.array([[0.2, 0.3], [0.53, 0.3], [0.53, 0.8], [0.2, 0.8]])   # corners in metres
    img = raster_rings([sq], f)
    # centres inside: u in (0.2, 0.53) -> cols 2..4 ; v in (0.3, 0.8) -> rows 2..6
    exp = np.zeros((10, 10), np.uint8)
    exp[2:7, 2:5] = 255
    assert np.array_equal(img, exp)


def _tricky_mask():
    """Rooms with holes, an island in a hole, diagonal (saddle) contacts, edge contact, noise."""
    m = np.zeros((90, 120), np.uint8)
    m[10:70, 10:90] = 255
    m[20:60, 20:80] = 0              # a hole
    m[30:50, 35:60] = 255            # an island in it
    m[38:42, 45:50] = 0              # a hole in the island
    m[0:5, 100:120] = 255            # touches the frame edge
    m[75, 100] = m[76, 101] = m[77, 102] = 255      # diagonal chain: one 8-connected region
    m[80, 10] = m[81, 11] = 255
    m[80, 11] = 0
    # two holes touching at a corner (4-connected background: two holes)
    m[62:66, 40:44] = 0
    m[62:64, 40:42] = 255
    m[64:66, 42:44] = 255
    rng = np.random.default_rng(3)
    m[rng.random(m.shape) < 0.01] ^= 255
    return m


def test_trace_is_exact_and_matches_opencv_topology():
    m = _tricky_mask()
    regions = trace_mask(m)
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    outer_cv = int(np.count_nonzero(hier[0][:, 3] < 0))
    holes_cv = len(contours) - outer_cv
    assert len(regions) == outer_cv
    assert sum(len(h) for _, h, _ in regions) == holes_cv
    n_cc = cv2.connectedComponents(m, connectivity=8)[0] - 1
    assert len(regions) == n_cc
    for outer, holes, npx in regions:
        a = lambda r: 0.5 * (np.dot(r[:, 0], np.roll(r[:, 1], -1)) - np.dot(np.roll(r[:, 0], -1), r[:, 1]))
        assert a(outer) > 0 and all(a(h) < 0 for h in holes)
        assert a(outer) + sum(a(h) for h in holes) == npx        # crack boundary: exact pixel area
        # vertices are pixel corners, and consecutive vertices differ along one axis only
        for r in [outer] + holes:
            step = np.roll(r, -1, axis=0) - r
            assert np.all((step[:, 0] == 0) != (step[:, 1] == 0))


def test_exact_round_trip_and_orientation():
    m = _tricky_mask()
    f = Frame(100.0, 50.0, 0.02, m.shape[1], m.shape[0])
    o = vectorize(m, f, Plane.axis("z", 1.0), tolerance=0.0)
    back = raster_rings(o.rings(), f)
    assert np.array_equal(back, m)
    assert o.area == pytest.approx(np.count_nonzero(m) * 0.02 ** 2, rel=1e-9)
    assert all(ring_area(r.outer) > 0 for r in o.regions)
    assert all(ring_area(h) < 0 for r in o.regions for h in r.holes)


@pytest.fixture(scope="module")
def ruin_sections():
    ruin, cloud = ruins.sample_ruin("medium", size=0.5)
    out = {}
    for name, plane in ruin.suggested_sections():
        if name in ("plan_z1.0", "front_rooms_apse", "side_courtyard_nave"):
            out[name] = run_section(cloud, plane, SectionParams())
    return out


def test_simplified_round_trip_iou(ruin_sections):
    for name, res in ruin_sections.items():
        o = vectorize(res.mask, res.frame, res.plane)          # default: half a pixel
        full = vectorize(res.mask, res.frame, res.plane, tolerance=0)
        back = raster_rings(o.rings(), res.frame)
        m = compare_masks(back, res.mask)
        assert m["iou"] >= 0.99, (name, m)
        assert abs(o.area - o.pixel_area) <= 0.01 * o.pixel_area, name
        assert o.vertex_count < full.vertex_count, name       # simplification did something
        # a coarse tolerance must visibly lose fidelity (the test can fail)
        coarse = vectorize(res.mask, res.frame, res.plane, tolerance=0.3)
        assert compare_masks(raster_rings(coarse.rings(), res.frame), res.mask)["iou"] < m["iou"]


def test_world_rings_lie_on_the_plane(ruin_sections):
    res = ruin_sections["front_rooms_apse"]
    o = vectorize(res.mask, res.frame, res.plane)
    shift = np.array([1000.0, 2000.0, 0.0])
    for (outer, holes), reg in zip(o.world(), o.regions):
        d = (outer - res.plane.origin) @ res.plane.normal
        assert np.abs(d).max() < 1e-9
        uv = np.stack([(outer - res.plane.origin) @ res.plane.u, (outer - res.plane.origin) @ res.plane.v], 1)
        assert np.allclose(uv, reg.outer, atol=1e-9)
    local = o.world(shift=shift)[0][0]
    assert np.allclose(local + shift, o.world()[0][0])


def test_svg_true_scale_and_round_trip(ruin_sections, tmp_path):
    res = ruin_sections["plan_z1.0"]
    o = vectorize(res.mask, res.frame, res.plane)
    f = res.frame
    full = (f.u0, f.v1, f.u1, f.v0)
    path = write_svg(o, tmp_path / "plan.svg", scale=50, extent=full)
    text = open(path).read()
    w_mm = f.width * f.pixel * 1000 / 50
    m = re.search(r'width="([\d.]+)mm" height="([\d.]+)mm" viewBox="0 0 ([\d.]+) ([\d.]+)"', text)
    assert m and float(m.group(1)) == pytest.approx(w_mm, abs=1e-3)
    assert float(m.group(3)) == pytest.approx(w_mm, abs=1e-3)
    for layer in ("BACKDROP", "SECTION_POCHE", "SECTION_OUTLINE", "ANNOTATION"):
        assert f'id="{layer}"' in text
    assert text.count('fill-rule="evenodd"') == len(o.regions)
    meta, regions = read_svg_rings(path)
    assert meta["scale"] == 50 and len(regions) == len(o.regions)
    back = raster_rings([r for reg in regions for r in reg], f)
    assert compare_masks(back, res.mask)["iou"] >= 0.99
    # 1:100 halves every paper length
    t100 = svg_document(o, scale=100, extent=full)
    w100 = float(re.search(r'width="([\d.]+)mm"', t100).group(1))
    assert w100 == pytest.approx(w_mm / 2, abs=1e-3)


@pytest.mark.parametrize("name", ["plan_z1.0", "front_rooms_apse"])
def test_dxf_round_trip(ruin_sections, tmp_path, name):
    import ezdxf
    res = ruin_sections[name]
    o = vectorize(res.mask, res.frame, res.plane)
    bd = np.full(res.frame.shape + (3,), 200, np.uint8)
    cv2.imwrite(str(tmp_path / "backdrop.png"), bd)
    path = write_dxf(o, tmp_path / "sec.dxf", scale=50, coords="both",
                     backdrop_path=str(tmp_path / "backdrop.png"))
    doc, hatches = read_dxf_regions(path)
    assert doc.header["$INSUNITS"] == 6
    names = {l.dxf.name for l in doc.layers}
    assert set(LAYERS) <= names
    assert len(hatches) == len(o.regions)
    assert len(doc.modelspace().query('LWPOLYLINE[layer=="SECTION_OUTLINE"]')) == len(o.rings())
    img = doc.modelspace().query("IMAGE")
    assert len(img) == 1 and img[0].dxf.layer == "BACKDROP"
    assert doc.objects.query("IMAGEDEF")[0].dxf.filename == "backdrop.png"
    rings_uv = []
    for rings in hatches:
        assert all(closed for _, closed, _ in rings)
        assert rings[0][2] & ezdxf.const.BOUNDARY_PATH_EXTERNAL
        for w, _, _ in rings:
            rel = w - res.plane.origin
            assert np.abs(rel @ res.plane.normal).max() < 1e-6       # true place: in the plane
            rings_uv.append(np.stack([rel @ res.plane.u, rel @ res.plane.v], 1))
    back = raster_rings(rings_uv, res.frame)
    assert compare_masks(back, res.mask)["iou"] >= 0.99
    # the 2-D block carries plane coordinates
    _, flat = read_dxf_regions(path, space="SECTION_2D")
    assert len(flat) == len(o.regions)
    uv = flat[0][0][0]
    assert np.allclose(uv[:, 2], 0) and np.allclose(uv[:, :2], o.regions[0].outer, atol=1e-9)
