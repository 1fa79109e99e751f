"""Drawings: the outline curve at the cut, SVG / DXF / sheet exports, series, the elevation backdrop."""
import json
import os
import sys

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import coords  # noqa: E402
from xsection_addon.blender import drawings as draw_mod  # noqa: E402
from xsection_addon.core.io.export import read_section  # noqa: E402
from xsection_addon.core.drawings.vector import outline_from_section  # noqa: E402


def _sectioned(path, spec, out, **kw):
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane=spec) == {'FINISHED'}
    plane = bpy.context.active_object
    for k, v in kw.items():
        setattr(plane.xsection.section, k, v)
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(out)) == {'FINISHED'}
    return cloud, plane


def _polygon_area(obj):
    """Area of an object's evaluated mesh (a filled curve becomes triangles)."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    try:
        return sum(p.area for p in me.polygons)
    finally:
        ev.to_mesh_clear()


def test_section_curve_is_the_filled_outline_at_the_cut(room, tmp_path):
    """z = 2.3 (above the door head): the walls are a closed ring, one region with one hole."""
    from mathutils import Euler, Matrix
    cloud, plane = _sectioned(room[0], "z=2.3", tmp_path / "s")
    cloud.matrix_world = Matrix.Translation((3.0, -2.0, 0.5)) @ Euler((0.0, 0.0, 0.6)).to_matrix().to_4x4()
    plane.matrix_world = cloud.matrix_world @ Matrix.Translation((2.0, 1.5, 2.3))
    bpy.context.view_layer.update()
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "s")) == {'FINISHED'}
    assert bpy.ops.xsection.section_curve(plane=plane.name, tolerance_px=0.0) == {'FINISHED'}
    obj = bpy.data.objects["Outline " + plane.name]
    assert obj.type == 'CURVE' and obj.xsection.role == 'OUTLINE' and obj.parent == plane
    cu = obj.data
    assert cu.dimensions == '2D' and cu.fill_mode == 'BOTH'
    outline, meta = outline_from_section(str(tmp_path / "s"), tolerance=0.0)
    assert len(outline.regions) == 1 and outline.hole_count == 1
    assert len(cu.splines) == 2 and all(sp.use_cyclic_u and sp.type == 'POLY' for sp in cu.splines)
    # every spline point lies at its outline vertex in world space (file - shift, then the cloud's transform)
    bpy.context.view_layer.update()
    mw = coords.matrix_np(obj.matrix_world)
    want = [r for outer, holes in outline.world() for r in [outer] + holes]
    for sp, ring in zip(cu.splines, want):
        co = np.array([p.co[:3] for p in sp.points], np.float64)
        got = co @ mw[:3, :3].T + mw[:3, 3]
        assert np.abs(got - coords.file_to_world(cloud, ring)).max() < 1e-4
    # filled with the hole as a hole: the area of the wall ring, not of the whole room
    area = _polygon_area(obj)
    assert area == pytest.approx(outline.area, rel=1e-3)
    assert area < 0.5 * 4.6 * 3.6
    # again: replaced, not duplicated
    assert bpy.ops.xsection.section_curve(plane=plane.name) == {'FINISHED'}
    assert [o.name for o in bpy.data.objects if o.xsection.role == 'OUTLINE'] == ["Outline " + plane.name]
    assert len([c for c in bpy.data.curves]) == 1


def test_svg_and_dxf_exports_of_the_current_section(room, tmp_path):
    cloud, plane = _sectioned(room[0], "y=1.5", tmp_path / "s")
    svg, dxf = tmp_path / "out" / "front.svg", tmp_path / "out" / "front.dxf"
    assert bpy.ops.xsection.export_svg(filepath=str(svg), plane=plane.name, scale=50) == {'FINISHED'}
    assert bpy.ops.xsection.export_dxf(filepath=str(dxf), plane=plane.name, scale=50,
                                       dxf_coords='WORLD') == {'FINISHED'}
    outline, meta = outline_from_section(str(tmp_path / "s"))
    text = svg.read_text()
    assert 'id="SECTION_POCHE"' in text or "SECTION_POCHE" in text
    assert "BACKDROP" in text and "data:image/png;base64" in text          # the backdrop, made on the way
    from xsection_addon.core.drawings.svg import read_svg_rings
    md, rings = read_svg_rings(str(svg))
    assert md["mm_per_m"] == pytest.approx(20.0)                            # 1:50
    assert len(rings) == len(outline.regions) and sum(map(len, rings)) == len(outline.rings())
    from xsection_addon.core.drawings.dxf import read_dxf_regions
    doc, regions = read_dxf_regions(str(dxf))
    assert len(regions) == len(outline.regions)
    for rings in regions:                                   # world coordinates: in the plane y = 1.5
        for w, closed, _ in rings:
            assert closed and np.abs(w[:, 1] - 1.5).max() < 1e-6
    imgs = [e for e in doc.modelspace() if e.dxftype() == "IMAGE"]
    assert len(imgs) == 1 and (tmp_path / "s" / "backdrop.png").is_file()
    # without the backdrop
    assert bpy.ops.xsection.export_svg(filepath=str(tmp_path / "plain.svg"), plane=plane.name,
                                       backdrop=False) == {'FINISHED'}
    assert "data:image/png;base64" not in (tmp_path / "plain.svg").read_text()


def test_sheet_export_and_the_message_without_matplotlib(room, tmp_path, helpers, monkeypatch):
    cloud, plane = _sectioned(room[0], "z=1.0", tmp_path / "s")
    plane.xsection.drawing.paper = 'A4'
    assert bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "sheet.pdf"), plane=plane.name, dpi=60,
                                         fit_scale=True, backdrop=False) == {'FINISHED'}
    assert (tmp_path / "sheet.pdf").read_bytes()[:5] == b"%PDF-"
    png = cv2.imread(str(tmp_path / "sheet.png"))
    assert png is not None and png.shape[1] > png.shape[0]                 # A4 landscape
    assert (tmp_path / "sheet.pgw").is_file()                               # a plan: world file
    # no matplotlib (the extension does not bundle it): one line saying how to get sheets
    for name in [m for m in list(sys.modules) if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    before = helpers.snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "none.pdf"), plane=plane.name)
    msg = str(err.value)
    assert len(msg.strip().splitlines()) == 1 and "Traceback" not in msg
    assert "matplotlib" in msg and "python -m xsection_addon sheet" in msg
    assert not (tmp_path / "none.pdf").exists() and helpers.snapshot() == before


def test_sheet_defaults_to_the_largest_scale_that_fits_and_an_explicit_scale_wins(room, tmp_path, capfd):
    """The 5 m room on A4: 1:50 is the largest standard scale that fits (landscape, 112 x 92 mm);
    scale=20 given explicitly is kept, cropped and warned about."""
    cloud, plane = _sectioned(room[0], "z=1.0", tmp_path / "s")
    plane.xsection.drawing.paper = 'A4'
    assert plane.xsection.drawing.fit_scale and plane.xsection.drawing.orientation == 'AUTO'
    capfd.readouterr()
    assert bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "fit.pdf"), plane=plane.name, dpi=50,
                                         write_pdf=False, backdrop=False) == {'FINISHED'}
    out = capfd.readouterr().out
    assert "A4 landscape at 1:50 (the largest standard scale that fits)" in out and "cropped" not in out
    assert bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "s20.pdf"), plane=plane.name, dpi=50, scale=20,
                                         write_pdf=False, backdrop=False) == {'FINISHED'}
    out = capfd.readouterr().out
    assert "at 1:20 ->" in out and "cropped" in out
    plane.xsection.drawing.fit_scale = False                  # the plane's Scale then
    plane.xsection.drawing.scale = 200
    assert bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "s200.pdf"), plane=plane.name, dpi=50,
                                         write_pdf=False, backdrop=False) == {'FINISHED'}
    assert "at 1:200 ->" in capfd.readouterr().out
    plane.xsection.drawing.orientation = 'PORTRAIT'
    assert bpy.ops.xsection.export_sheet(filepath=str(tmp_path / "p.pdf"), plane=plane.name, dpi=50,
                                         write_pdf=False, backdrop=False) == {'FINISHED'}
    png = cv2.imread(str(tmp_path / "p.png"))
    assert png.shape[0] > png.shape[1]


@pytest.mark.parametrize("op", ["section_curve", "export_svg", "export_dxf", "backdrop"])
def test_drawings_need_a_section_first(room, tmp_path, helpers, op):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    before = helpers.snapshot()
    kw = {"filepath": str(tmp_path / "x.svg")} if op.startswith("export") else {}
    with pytest.raises(RuntimeError, match="has no section yet: run Section first"):
        getattr(bpy.ops.xsection, op)(**kw)
    assert helpers.snapshot() == before and not os.listdir(tmp_path)


def test_series_places_every_section_at_its_cut(room, tmp_path, helpers):
    cloud, plane = _sectioned(room[0], "y=1.5", tmp_path / "s", thickness=0.3)
    d = plane.xsection.drawing
    d.series_start, d.series_stop, d.series_step = -0.5, 0.5, 0.5
    out = tmp_path / "series"
    assert bpy.ops.xsection.series(plane=plane.name, directory=str(out)) == {'FINISHED'}
    index = json.load(open(out / "index.json"))
    assert index["count"] == 3 and index["empty"] == 0 and (out / "contact.png").is_file()
    names = [e["name"] for e in index["sections"]]
    assert names == ["000_y+1.000", "001_y+1.500", "002_y+2.000"]
    coll = bpy.data.collections["Series " + plane.name]
    objs = sorted(coll.objects, key=lambda o: o.name)
    assert [o.name for o in objs] == [f"Series {plane.name} {n}" for n in names]
    bpy.context.view_layer.update()
    for o, e in zip(objs, index["sections"]):
        assert o.xsection.role == 'SERIES' and o.parent == plane
        mask, meta = read_section(str(out / e["dir"]))
        mw = coords.matrix_np(o.matrix_world)
        w = np.array([list(p.co) for p in o.data.vertices]) @ mw[:3, :3].T + mw[:3, 3]
        assert np.allclose(w[:, 1], meta["plane"]["origin"][1], atol=1e-5)     # at its own cut
        inner = cv2.erode(mask, np.ones((5, 5), np.uint8)) > 0
        rows, cols = np.nonzero(inner)
        world = helpers.pixel_centres_world(cloud, meta, rows[::40], cols[::40])
        assert np.all(helpers.texture_lookup(o, world)[:, 3] == 1.0)
    # again: replaced, not duplicated; files only: nothing placed
    first = sorted(o.name for o in objs)
    assert bpy.ops.xsection.series(plane=plane.name, directory=str(out)) == {'FINISHED'}
    assert sorted(o.name for o in bpy.data.collections["Series " + plane.name].objects) == first
    assert len([c for c in bpy.data.collections if c.name.startswith("Series ")]) == 1
    n_obj = len(bpy.data.objects)
    assert bpy.ops.xsection.series(plane=plane.name, directory=str(tmp_path / "files"), place='FILES',
                                   backdrop=True, start=0.0, stop=0.0) == {'FINISHED'}
    assert len(bpy.data.objects) == n_obj
    assert (tmp_path / "files" / "000_y+1.500" / "backdrop.png").is_file()


def test_failed_series_is_reported_and_changes_nothing(room, tmp_path, helpers):
    cloud, plane = _sectioned(room[0], "y=1.5", tmp_path / "s")
    before = helpers.snapshot()
    with pytest.raises(RuntimeError) as err:
        bpy.ops.xsection.series(plane=plane.name, directory=str(tmp_path / "far"), start=50, stop=60, step=5)
    assert "empty" in str(err.value) and len(str(err.value).strip().splitlines()) == 1
    assert helpers.snapshot() == before and not (tmp_path / "far").exists()
    with pytest.raises(RuntimeError, match="must not be below"):
        bpy.ops.xsection.series(plane=plane.name, directory=str(tmp_path / "bad"), start=1, stop=0)
    assert helpers.snapshot() == before


def test_backdrop_plane_is_registered_to_the_frame_and_changes_the_render(room, tmp_path, helpers):
    cloud, plane = _sectioned(room[0], "y=1.5", tmp_path / "s")
    sc = bpy.context.scene
    no_bd = tmp_path / "plain.png"
    assert bpy.ops.xsection.render(filepath=str(no_bd), resolution=320, plane=plane.name) == {'FINISHED'}
    with_bd = tmp_path / "backdrop.png"
    assert bpy.ops.xsection.render(filepath=str(with_bd), resolution=320, plane=plane.name,
                                   backdrop=True) == {'FINISHED'}
    a, b = cv2.imread(str(no_bd)), cv2.imread(str(with_bd))
    assert a.shape == b.shape and np.mean(np.abs(a.astype(int) - b).max(axis=2) > 30) > 0.05
    obj = bpy.data.objects["Backdrop " + plane.name]
    assert obj.xsection.role == 'BACKDROP' and obj.parent == plane and not obj.hide_render is None
    # registration: pixel centres (just behind the cut) look up the backdrop's own pixels
    mask, meta = read_section(str(tmp_path / "s"))
    bd = cv2.cvtColor(cv2.imread(str(tmp_path / "s" / "backdrop.png")), cv2.COLOR_BGR2RGB)
    assert bd.shape[:2] == mask.shape
    info = json.load(open(tmp_path / "s" / "backdrop.json"))
    assert info["geotransform"] == meta["geotransform"]
    rng = np.random.default_rng(1)
    covered = bd.min(axis=2) < 250
    rows, cols = np.nonzero(covered)
    pick = rng.choice(len(rows), size=400, replace=False)
    off = -draw_mod.backdrop_offset(meta["pixel"])
    world = helpers.pixel_centres_world(cloud, meta, rows[pick], cols[pick], off)
    rgba = helpers.texture_lookup(obj, world)
    assert np.allclose(rgba[:, :3] * 255, bd[rows[pick], cols[pick]], atol=1.5) and np.all(rgba[:, 3] == 1.0)
    rows, cols = np.nonzero(np.all(bd == 255, axis=2))                      # nothing seen: transparent
    pick = rng.choice(len(rows), size=min(200, len(rows)), replace=False)
    world = helpers.pixel_centres_world(cloud, meta, rows[pick], cols[pick], off)
    assert np.all(helpers.texture_lookup(obj, world)[:, 3] == 0.0)
    # the backdrop sits behind the section quad and covers its frame exactly
    sec = plane.xsection.section.section_object
    ms, mb = coords.matrix_np(sec.matrix_world), coords.matrix_np(obj.matrix_world)
    vs = np.array([list(p.co) for p in sec.data.vertices]) @ ms[:3, :3].T + ms[:3, 3]
    vb = np.array([list(p.co) for p in obj.data.vertices]) @ mb[:3, :3].T + mb[:3, 3]
    n = np.array(meta["plane"]["normal"])
    assert np.allclose(vb - vs, off * n, atol=1e-5)
    # a render without the option hides it again; a perspective render leaves it out with a warning
    assert bpy.ops.xsection.render(filepath=str(tmp_path / "again.png"), resolution=320, plane=plane.name) == \
        {'FINISHED'}
    assert np.array_equal(cv2.imread(str(tmp_path / "again.png")), a)
    from xsection_addon.blender import render as render_mod
    from xsection_addon.blender.util import Log
    log = Log()
    render_mod.render_section(bpy.context, plane, str(tmp_path / "p.png"), 'PERSPECTIVE', resolution=200,
                              backdrop=True, log=log)
    assert any(lvl == "WARNING" and "orthographic" in m for lvl, m in log.messages)
    assert sc.xsection.render_backdrop is False
