"""What the cloud shows: its colours in Solid shading (the palette) and in the materials
(Material preview, Cycles), a scalar through a ramp, the point size in pixels; renders whose
poché stays distinct from dark points (colour chosen for contrast, outline, soft ground
shading), all settable."""
import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import nodes, render as render_mod  # noqa: E402


@pytest.fixture
def two_tone(tmp_path):
    """A 2 x 1 m sheet of points at z = 0: red where x < 0, blue where x > 0, intensity = x."""
    from xsection_addon.core.io.readers.ply import write_ply
    rng = np.random.default_rng(0)
    n = 40_000
    xyz = np.c_[rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n), rng.normal(0, 0.001, n)]
    rgb = np.where(xyz[:, :1] < 0, [[200, 30, 30]], [[30, 60, 210]]).astype(np.uint8)
    path = str(tmp_path / "two_tone.ply")
    write_ply(path, xyz, rgb=rgb, scalars={"intensity": ((xyz[:, 0] + 1) / 2).astype(np.float32)})
    return path


def _solid_render(tmp_path, name, color_type='MATERIAL', engine='BLENDER_WORKBENCH'):
    """A top view of the sheet as the viewport's Solid shading draws it (Workbench, colour by
    material: the viewport's default) or through the materials (Cycles)."""
    sc = bpy.context.scene
    cam = bpy.data.objects.get("test cam")
    if cam is None:
        cam = bpy.data.objects.new("test cam", bpy.data.cameras.new("test cam"))
        sc.collection.objects.link(cam)
    cam.data.type, cam.data.ortho_scale = 'ORTHO', 2.2
    cam.location = (0, 0, 3)
    sc.camera = cam
    sc.render.engine = engine
    sc.render.resolution_x, sc.render.resolution_y = 110, 60
    sc.view_settings.view_transform = 'Standard'
    if engine == 'BLENDER_WORKBENCH':
        sc.display.shading.color_type = color_type
        sc.display.shading.light = 'FLAT'
    else:
        sc.cycles.samples, sc.cycles.device = 4, 'CPU'
        w = bpy.data.worlds.new("white")
        w.color = (1, 1, 1)
        sc.world = w
    path = str(tmp_path / f"{name}.png")
    sc.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = cv2.imread(path)[:, :, ::-1].astype(int)          # RGB
    return img[20:40, 10:45].reshape(-1, 3).mean(0), img[20:40, 65:100].reshape(-1, 3).mean(0)


def test_the_file_colours_show_in_solid_shading(two_tone, tmp_path):
    assert bpy.ops.xsection.import_cloud(filepath=two_tone) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert cloud.xsection.cloud.solid_colors and nodes.get_input(cloud, "Palette")
    left, right = _solid_render(tmp_path, "solid")
    assert left[0] > left[2] + 80 and right[2] > right[0] + 80, (left, right)      # red | blue
    cloud.xsection.cloud.solid_colors = False            # one material colour: the old grey
    left, right = _solid_render(tmp_path, "grey")
    assert abs(left - right).max() < 10


def test_the_materials_read_the_colours_shown(two_tone, tmp_path):
    """Material preview and Cycles use the point materials, which read xs_color."""
    assert bpy.ops.xsection.import_cloud(filepath=two_tone) == {'FINISHED'}
    mat = bpy.data.materials[nodes.POINTS_MATERIAL]
    attrs = [n.attribute_name for n in mat.node_tree.nodes if n.type == 'ATTRIBUTE']
    assert attrs == [cloud_mod.DISPLAY_ATTR]
    left, right = _solid_render(tmp_path, "cycles", engine='CYCLES')
    assert left[0] > 2 * left[2] and right[2] > 2 * right[0], (left, right)         # red | blue


def test_colour_by_a_scalar_through_a_ramp(two_tone, tmp_path):
    assert bpy.ops.xsection.import_cloud(filepath=two_tone) == {'FINISHED'}
    cloud = bpy.context.active_object
    c = cloud.xsection.cloud
    c.color_ramp = 'GREY'
    c.color_by = "intensity"
    shown = cloud_mod.read_byte_colors(cloud.data, cloud_mod.DISPLAY_ATTR)
    x = cloud_mod.mesh_points(cloud.data)[:, 0]
    grey = shown[:, 0].astype(int)
    assert np.corrcoef(x, grey)[0, 1] > 0.99 and np.array_equal(shown[:, 0], shown[:, 2])   # grey, by x
    left, right = _solid_render(tmp_path, "ramp")
    assert right.mean() > left.mean() + 60 and abs(left[0] - left[2]) < 25        # dark grey | light grey
    c.color_auto_range = False
    c.color_min, c.color_max = 0.0, 0.25                 # everything above a quarter: the top of the ramp
    shown = cloud_mod.read_byte_colors(cloud.data, cloud_mod.DISPLAY_ATTR)
    assert np.all(shown[x > -0.4, 0] >= 234)
    c.color_by = ""                                      # back to the file's colours
    shown = cloud_mod.read_byte_colors(cloud.data, cloud_mod.DISPLAY_ATTR)
    assert np.array_equal(shown, cloud_mod.read_byte_colors(cloud.data, cloud_mod.COLOR_ATTR))


def test_point_size_in_pixels_of_the_camera(two_tone):
    assert bpy.ops.xsection.import_cloud(filepath=two_tone) == {'FINISHED'}
    cloud = bpy.context.active_object
    sc = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    sc.collection.objects.link(cam)
    cam.data.type, cam.data.ortho_scale = 'ORTHO', 10.0
    sc.camera = cam
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 500, 300, 100
    c = cloud.xsection.cloud
    c.point_pixels = 4.0
    c.size_unit = 'PIXELS'
    assert nodes.get_input(cloud, "Radius") == pytest.approx(0.5 * 4.0 * 10.0 / 500)
    c.size_unit = 'METRES'
    assert nodes.get_input(cloud, "Radius") == pytest.approx(c.point_radius)
    # a view preset makes the section camera the scene camera: the size follows it
    c.size_unit = 'PIXELS'
    assert bpy.ops.xsection.view_preset(view='TOP') == {'FINISHED'}
    cam = sc.camera
    res = max(sc.render.resolution_x, sc.render.resolution_y)
    assert nodes.get_input(cloud, "Radius") == pytest.approx(0.5 * 4.0 * cam.data.ortho_scale / res, rel=1e-4)


def test_renders_keep_the_poche_distinct_from_dark_points(tmp_path, helpers):
    """A room scanned in dark colours: the poché turns brick red (the dark default would
    vanish among the points), an outline runs round it, both settable."""
    from conftest import box_room, write
    xyz, rgb, _ = box_room(seed=3)
    dark = write(tmp_path / "dark_room.ply", xyz, (rgb * 0.25).astype(np.uint8))
    light = write(tmp_path / "light_room.ply", xyz, rgb)

    def render(path, tag, **settings):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        assert bpy.ops.xsection.import_cloud(filepath=path) == {'FINISHED'}
        assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
        plane = bpy.context.active_object
        assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / tag)) == {'FINISHED'}
        for k, v in settings.items():
            setattr(bpy.context.scene.xsection, k, v)
        png = str(tmp_path / f"{tag}.png")
        assert bpy.ops.xsection.render(plane=plane.name, filepath=png, resolution=400) == {'FINISHED'}
        mask = cv2.imread(str(tmp_path / tag / "mask.png"), cv2.IMREAD_GRAYSCALE)
        return cv2.imread(png)[:, :, ::-1].astype(int), mask, plane

    img, mask, plane = render(dark, "dark")
    h, w = img.shape[:2]
    wall = img[int(0.13 * h):int(0.17 * h), int(0.3 * w):int(0.7 * w)].reshape(-1, 3).mean(0)    # the north wall
    floor = img[int(0.4 * h):int(0.6 * h), int(0.3 * w):int(0.7 * w)].reshape(-1, 3).mean(0)     # the dark floor
    assert wall[0] > wall[2] + 60 and wall[0] > floor[0] + 60, (wall, floor)                      # red poché
    # the outline: light pixels where the poché meets the floor
    band = img[int(0.17 * h):int(0.22 * h), int(0.3 * w):int(0.7 * w)].mean(axis=2)
    assert (band > 150).mean() > 0.05
    img2, _, _ = render(light, "light")
    wall2 = img2[int(0.13 * h):int(0.17 * h), int(0.3 * w):int(0.7 * w)].reshape(-1, 3).mean(0)
    assert wall2.max() < 60                                                                         # dark poché
    img3, _, plane = render(dark, "custom", render_poche_auto=False, render_poche=(0.1, 0.3, 0.9),
                            render_outline=False)
    wall3 = img3[int(0.13 * h):int(0.17 * h), int(0.3 * w):int(0.7 * w)].reshape(-1, 3).mean(0)
    band3 = img3[int(0.17 * h):int(0.22 * h), int(0.3 * w):int(0.7 * w)].mean(axis=2)
    assert wall3[2] > wall3[0] + 60 and (band3 > 150).mean() < (band > 150).mean()
    # the section's own texture and material are back after the render
    sec = plane.xsection.section.section_object
    tex = next(n for n in sec.data.materials[0].node_tree.nodes if n.type == 'TEX_IMAGE')
    assert not tex.image.name.startswith("XS Render") and not [i for i in bpy.data.images
                                                               if i.name.startswith("XS Render")]


def test_render_texture_keeps_other_classes_of_the_section_image(tmp_path):
    """section.png may hold more than the poché (a grey clutter class): only the mask's
    pixels are recoloured."""
    sec = np.zeros((20, 20, 4), np.uint8)
    sec[5:15, 5:15] = (30, 30, 30, 255)          # the poché (BGRA on disk)
    sec[0:3, 0:3] = (150, 150, 150, 255)         # another class
    mask = np.zeros((20, 20), np.uint8)
    mask[5:15, 5:15] = 255
    cv2.imwrite(str(tmp_path / "section.png"), sec)
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    out = render_mod.render_texture(str(tmp_path / "section.png"), str(tmp_path / "mask.png"), (0.7, 0.15, 0.12),
                                    (1.0, 1.0, 1.0))
    assert tuple(out[10, 10]) == (178, 38, 31, 255) and tuple(out[5, 10]) == (255, 255, 255, 255)
    assert tuple(out[1, 1]) == (150, 150, 150, 255) and out[18, 18, 3] == 0
