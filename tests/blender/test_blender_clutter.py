"""Show Clutter: the section plane's switch of the clutter class (the grey of section.png) on the
textured section at the cut, at once and without sectioning again; in renders and in the
SVG / DXF / sheet exports."""
import os

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import render as render_mod  # noqa: E402
from xsection_addon.blender import section as section_mod  # noqa: E402
from xsection_addon.blender.util import Log  # noqa: E402
from xsection_addon.core.drawings.dxf import CLUTTER_LAYER  # noqa: E402


@pytest.fixture(scope="module")
def furnished(tmp_path_factory):
    """A furnished room (tests/xs_scenes.py: a cupboard and a sofa) scanned from two stations, as PLY."""
    import xs_scenes as S
    return S.furnished_ply(tmp_path_factory.mktemp("furnished"))


def _sectioned(path, out, **kw):
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane="z=0.6") == {'FINISHED'}
    plane = bpy.context.active_object
    s = plane.xsection.section
    s.thickness, s.pixel = 0.4, 0.04
    for k, v in kw.items():
        setattr(s, k, v)
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(out)) == {'FINISHED'}
    clutter = cv2.imread(str(out / "stage_10_clutter.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert clutter.sum() > 50, "the furnished room's plan must have clutter (the sofa)"
    return cloud, plane, clutter


def _texture(obj):
    img = next(nd.image for nd in obj.data.materials[0].node_tree.nodes if nd.type == 'TEX_IMAGE')
    return img, section_mod.image_rgba(img)


def test_show_clutter_changes_the_texture_where_clutter_is_and_nowhere_else(furnished, tmp_path):
    cloud, plane, clutter = _sectioned(furnished, tmp_path / "s")
    s = plane.xsection.section
    assert s.show_clutter                                       # on by default
    obj = s.section_object
    stamp = os.stat(tmp_path / "s" / "section.json").st_mtime_ns
    img_on, on = _texture(obj)
    assert (on[clutter, 3] == 255).all()                        # the grey class is drawn ...
    mask = cv2.imread(str(tmp_path / "s" / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    s.show_clutter = False                                      # the update applies it at once
    img_off, off = _texture(obj)
    changed = np.any(on != off, axis=2)
    assert np.array_equal(changed, clutter)                     # ... where clutter is and nowhere else
    assert (off[clutter, 3] == 0).all() and np.array_equal(off[mask], on[mask])
    # no section was run: the same object, the same files; the quad keeps section.png
    assert s.section_object == obj and os.stat(tmp_path / "s" / "section.json").st_mtime_ns == stamp
    assert img_off != img_on and img_off.packed_file is not None
    assert obj[section_mod.FULL_IMAGE_KEY] == img_on
    s.show_clutter = True
    img_back, back = _texture(obj)
    assert img_back == img_on and np.array_equal(back, on)
    # sectioning again while hidden: the new section is placed hidden; the old images are gone
    s.show_clutter = False
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "s")) == {'FINISHED'}
    obj2 = s.section_object
    _, again = _texture(obj2)
    assert np.array_equal(np.any(again != on, axis=2), clutter)
    names = sorted(i.name for i in bpy.data.images)
    assert names == ["Section " + plane.name, "Section " + plane.name + section_mod.NO_CLUTTER]


def test_hiding_works_from_the_image_alone_when_the_folder_is_gone(furnished, tmp_path):
    """A packed section opened elsewhere: no section folder, the poché colour tells the classes apart."""
    cloud, plane, clutter = _sectioned(furnished, tmp_path / "s")
    obj = plane.xsection.section.section_object
    img, on = _texture(obj)
    img.pack()
    obj["xsection_section_json"] = str(tmp_path / "gone" / "section.json")
    plane.xsection.section.show_clutter = False
    _, off = _texture(obj)
    assert np.array_equal(np.any(on != off, axis=2), clutter)


def test_render_texture_follows_show_clutter(furnished, tmp_path):
    cloud, plane, clutter = _sectioned(furnished, tmp_path / "s")
    d = tmp_path / "s"
    shown = render_mod.render_texture(str(d / "section.png"), str(d / "mask.png"), (0.7, 0.15, 0.12), None)
    hidden = render_mod.render_texture(str(d / "section.png"), str(d / "mask.png"), (0.7, 0.15, 0.12), None,
                                       clutter=False)
    assert (shown[clutter, 3] == 255).all() and (hidden[clutter, 3] == 0).all()
    assert np.array_equal(np.any(shown != hidden, axis=2), clutter)
    # the render's own texture (what _render_poche swaps in) follows the plane's switch
    from xsection_addon.blender import coords
    n = coords.plane_from_object(plane, cloud).normal
    obj = plane.xsection.section.section_object
    for show in (True, False):
        plane.xsection.section.show_clutter = show
        keep = render_mod._Restore()
        img = render_mod._render_poche(bpy.context.scene, plane, obj, cloud, n, keep, Log())
        px = section_mod.image_rgba(img)
        keep.restore()
        bpy.data.images.remove(img)
        assert (px[clutter, 3] == (255 if show else 0)).all()


def test_exports_follow_show_clutter_unless_told(furnished, tmp_path):
    import ezdxf
    # a clutter colour found nowhere else on a sheet (#33cc66): the sheets draw the section's own
    cloud, plane, clutter = _sectioned(furnished, tmp_path / "s", clutter_color=(0.2, 0.8, 0.4))
    s = plane.xsection.section

    def svg(name, **kw):
        path = tmp_path / name
        assert bpy.ops.xsection.export_svg(filepath=str(path), plane=plane.name, backdrop=False, **kw) == {'FINISHED'}
        return path.read_text()

    def dxf_layers(name, **kw):
        path = tmp_path / name
        assert bpy.ops.xsection.export_dxf(filepath=str(path), plane=plane.name, backdrop=False,
                                           **kw) == {'FINISHED'}
        return {layer.dxf.name for layer in ezdxf.readfile(str(path)).layers}

    def sheet(name, **kw):
        path = tmp_path / name
        assert bpy.ops.xsection.export_sheet(filepath=str(path), plane=plane.name, backdrop=False, dpi=60,
                                             write_pdf=False, **kw) == {'FINISHED'}
        img = cv2.imread(str(path.with_suffix(".png")))[:, :, ::-1]
        return int(np.all(img == (0x33, 0xcc, 0x66), axis=2).sum())

    on = svg("on.svg")
    assert 'id="clutter"' in on and 'fill="#33cc66"' in on and CLUTTER_LAYER in dxf_layers("on.dxf")
    grey_on = sheet("on.pdf")
    assert grey_on > 100
    s.show_clutter = False
    assert 'id="clutter"' not in svg("off.svg") and CLUTTER_LAYER not in dxf_layers("off.dxf")
    assert sheet("off.pdf") == 0 < grey_on
    # an operator's own Clutter option wins over the plane's switch
    assert 'id="clutter"' in svg("forced.svg", clutter=True)
    s.show_clutter = True
    assert CLUTTER_LAYER not in dxf_layers("forced_off.dxf", clutter=False)
