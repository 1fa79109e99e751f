"""Presentation renders (Workbench), the headless render_demo and the CLI render command."""
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _sectioned(path, spec, out):
    assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane=spec) == {'FINISHED'}
    plane = bpy.context.active_object
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(out)) == {'FINISHED'}
    return plane


def _looks_like_a_section(png, min_dark=0.01, background=True):
    img = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert img is not None
    h, w = img.shape[:2]
    grey = img.mean(axis=2)
    if background:          # (a plan of a whole site is ground from edge to edge)
        corners = [grey[:5, :5].mean(), grey[:5, -5:].mean(), grey[-5:, :5].mean(), grey[-5:, -5:].mean()]
        assert max(corners) > 200, corners                     # a light background
    dark = np.mean(grey < 50)                                  # the poché
    drawn = np.mean((grey > 50) & (grey < 200))                # points behind the cut, shaded
    sat = img.max(axis=2).astype(int) - img.min(axis=2)
    coloured = np.mean((sat > 12) & (grey > 50) & (grey < 230))
    assert dark > min_dark and drawn > 0.05 and coloured > 0.01, (dark, drawn, coloured)
    return img


@pytest.mark.parametrize("view", ["ORTHO", "PERSPECTIVE"])
def test_render_operator_writes_a_section_picture(room, tmp_path, helpers, view):
    plane = _sectioned(room[0], "y=1.5", tmp_path / "sec")
    sc = bpy.context.scene
    settings = (sc.render.engine, sc.camera, sc.render.resolution_x, sc.world, sc.render.filepath)
    png = tmp_path / f"render_{view.lower()}.png"
    assert bpy.ops.xsection.render(filepath=str(png), view=view, engine='WORKBENCH', resolution=480,
                                   plane=plane.name) == {'FINISHED'}
    img = _looks_like_a_section(png)
    assert max(img.shape[:2]) == 480
    # the scene's own render settings are put back; the presentation camera stays
    assert (sc.render.engine, sc.camera, sc.render.resolution_x, sc.world, sc.render.filepath) == settings
    label = "Ortho" if view == "ORTHO" else "Perspective"
    assert f"XS {label} {plane.name}" in bpy.data.objects
    assert not [o for o in bpy.data.objects if o.name.startswith("XS Sun")]


def test_render_uses_the_scene_settings_and_reports_errors(room, tmp_path):
    plane = _sectioned(room[0], "z=1.0", tmp_path / "sec")
    ps = bpy.context.scene.xsection
    ps.render_resolution = 300
    ps.render_path = str(tmp_path / "scene.png")
    assert bpy.ops.xsection.render() == {'FINISHED'}
    assert cv2.imread(ps.render_path).shape[1] == 300
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RuntimeError, match="cannot write"):
        bpy.ops.xsection.render(filepath=str(blocker / "a.png"))


def test_render_demo_headless(ruin, tmp_path):
    from xsection_addon.blender import scene as xscene
    path, r = ruin
    out = tmp_path / "demo.png"
    planes = ["z=1.0", "y=6.0"]
    if r is not None:
        cuts = dict(r.suggested_sections())
        planes = [cuts["plan_z1.0"], cuts["front_rooms_apse"]]
    # render_demo registers / unregisters itself only when needed: here the session has it
    pngs = xscene.render_demo(path, planes, str(out), views=["ORTHO", "PERSPECTIVE"],
                              resolution=400, blend_path=str(tmp_path / "demo.blend"))
    assert [os.path.basename(p) for p in pngs] == ["demo_top_ortho.png", "demo_top_perspective.png",
                                                   "demo_front_ortho.png", "demo_front_perspective.png"]
    for p in pngs:
        _looks_like_a_section(p, min_dark=0.005, background="top_ortho" not in p)
    assert (tmp_path / "demo_sections" / "ruin_top" / "section.json").is_file()
    assert (tmp_path / "demo.blend").is_file()
    assert xscene.is_registered()


def _run_cli(args, tmp_path):
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "blender_user")
    env["PYTHONPATH"] = ROOT
    return subprocess.run([sys.executable, "-m", "xsection_addon", *args], cwd=str(tmp_path), env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=180)


def test_cli_render_shows_or_hides_the_clutter(tmp_path):
    """`render --clutter hide` renders the section without its clutter class (the sofa of the
    furnished room, drawn in a colour of its own here so that it can be counted)."""
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import xs_scenes
    cloud = xs_scenes.furnished_ply(tmp_path)
    green = {}
    for mode in ("show", "hide"):
        out = tmp_path / f"{mode}.png"
        proc = _run_cli(["render", cloud, "--plane", "z=0.6", "--thickness", "0.4", "--out", str(out),
                         "--clutter-color", "#00ff00", "--clutter", mode, "--resolution", "400"], tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
        bgr = cv2.imread(str(out)).astype(int)
        green[mode] = int(((bgr[..., 1] > 150) & (bgr[..., 0] < 100) & (bgr[..., 2] < 100)).sum())
    assert green["show"] > 200 and green["hide"] <= 0.02 * green["show"], green


def test_cli_render_command(room, tmp_path):
    out = tmp_path / "cli.png"
    proc = _run_cli(["render", room[0], "--plane", "z=1.0", "--thickness", "0.4", "--out", str(out),
                     "--view", "perspective", "--resolution", "360"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _looks_like_a_section(out)
    assert (tmp_path / "cli_sections" / "room_top" / "mask.png").is_file()
    import json
    meta = json.load(open(tmp_path / "cli_sections" / "room_top" / "section.json"))
    assert meta["parameters"]["thickness"] == 0.4
    # a user error: one line on stderr, status 2, nothing hangs
    bad = _run_cli(["render", room[0], "--plane", "q=1", "--out", str(tmp_path / "x.png")], tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error:"), bad.stderr
