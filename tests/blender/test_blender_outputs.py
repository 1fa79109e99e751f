"""Where files go: with an unsaved .blend every operator writes under one default folder
($XSECTION_OUTPUT, else ~/xsection) and says so; nothing goes into the working directory or
the system temp; a saved .blend puts it all in xsection/ beside it."""
import os
import tempfile

import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import util  # noqa: E402


def _listing(folder):
    out = []
    for d, _, names in os.walk(folder):
        out += [os.path.relpath(os.path.join(d, n), folder) for n in names]
    return sorted(out)


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """An empty working directory, an empty system temp and an empty default output folder."""
    cwd, tmp, root = tmp_path / "cwd", tmp_path / "systemp", tmp_path / "root"
    for d in (cwd, tmp, root):
        d.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setenv("XSECTION_OUTPUT", str(root))
    return cwd, tmp, root


@pytest.mark.filterwarnings("ignore:.*blend relative")      # Blender's note on a "//" file path
def test_an_unsaved_blend_writes_under_the_default_folder(room, isolated, capfd):
    cwd, tmp, root = isolated
    assert not bpy.data.filepath and util.output_root() == str(root)
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    capfd.readouterr()
    assert bpy.ops.xsection.section() == {'FINISHED'}
    out = capfd.readouterr().out
    sec = os.path.join(str(root), plane.name.replace(" ", "_"))
    assert plane.xsection.section.last_output == sec and os.path.isfile(os.path.join(sec, "mask.png"))
    assert f"files go to {root}" in out and f"-> {sec}" in out                 # said, with the path
    assert bpy.ops.xsection.section(method='RENDER') == {'FINISHED'}         # its transient raster too
    assert bpy.ops.xsection.render(resolution=200) == {'FINISHED'}           # the scene's //xsection_render.png
    assert os.path.isfile(root / "xsection_render.png")
    assert f"-> {root / 'xsection_render.png'}" in capfd.readouterr().out
    assert bpy.ops.xsection.export_svg() == {'FINISHED'}
    assert bpy.ops.xsection.export_dxf() == {'FINISHED'}
    assert os.path.isfile(os.path.join(sec, "outline.svg")) and os.path.isfile(os.path.join(sec, "outline.dxf"))
    assert bpy.ops.xsection.export_svg(filepath="//plan.svg") == {'FINISHED'}
    assert os.path.isfile(root / "plan.svg")
    assert bpy.ops.xsection.series(start=-0.2, stop=0.2, step=0.2, place='FILES') == {'FINISHED'}
    assert os.path.isfile(os.path.join(sec + "_series", "index.json"))
    assert bpy.ops.xsection.backdrop() == {'FINISHED'}
    assert os.path.isfile(os.path.join(sec, "backdrop.png"))
    assert _listing(cwd) == [] and _listing(tmp) == []
    assert not [n for n in _listing(root) if os.path.basename(n).startswith(".xsection_raster_")]


def test_a_saved_blend_writes_beside_it(room, tmp_path, isolated):
    cwd, tmp, root = isolated
    blend = tmp_path / "project" / "site.blend"
    blend.parent.mkdir()
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert util.output_root() == str(blend.parent / "xsection")
    assert bpy.ops.xsection.section(plane=plane.name) == {'FINISHED'}
    assert plane.xsection.section.last_output.startswith(str(blend.parent / "xsection"))
    assert bpy.ops.xsection.render(plane=plane.name, resolution=160) == {'FINISHED'}
    assert (blend.parent / "xsection_render.png").is_file()
    assert _listing(cwd) == [] and _listing(root) == [] and _listing(tmp) == []
