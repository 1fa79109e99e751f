"""Survey formats and big clouds: the import filter, one-pass LAS/LAZ/text imports, display proxies."""
import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import cloud as cloud_mod  # noqa: E402
from xsection_addon.blender import coords, ui  # noqa: E402
from xsection_addon.core.section.pipeline import run_section  # noqa: E402
from xsection_addon.core.section.plane import Plane  # noqa: E402
from xsection_addon.core.io.readers import open_cloud, supported_extensions  # noqa: E402


@pytest.fixture(scope="module")
def las_files(room, tmp_path_factory, helpers):
    """The box room as LAS and LAZ written with laspy (mm quantised)."""
    _, xyz, rgb, _ = room
    d = tmp_path_factory.mktemp("las")
    return {ext: helpers.write_las(d / f"room.{ext}", xyz, rgb) for ext in ("las", "laz")}


def _import(path, **kw):
    assert bpy.ops.xsection.import_cloud(filepath=path, **kw) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.xsection.role == 'CLOUD'
    return obj


def test_import_filter_lists_every_reader_format():
    glob = bpy.ops.xsection.import_cloud.get_rna_type().properties["filter_glob"].default
    assert sorted(g[2:] for g in glob.split(";")) == supported_extensions()
    assert {"las", "laz", "e57", "pts", "xyz", "txt", "csv", "xsidx", "ply", "obj"} <= set(supported_extensions())
    exts = bpy.types.XSECTION_FH_import_cloud.bl_file_extensions.split(";")
    assert sorted(e.lstrip(".") for e in exts) == supported_extensions()


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_and_laz_import_in_one_pass(las_files, room, monkeypatch, ext):
    from xsection_addon.core.io.readers import las as las_mod
    passes = []
    orig = las_mod.LasSource._blocks

    def counting(self, start=0, stop=None, attrs=()):
        passes.append((start, stop, tuple(attrs)))
        return orig(self, start, stop, attrs)
    monkeypatch.setattr(las_mod.LasSource, "_blocks", counting)
    obj = _import(las_files[ext])
    _, xyz, rgb, _ = room
    assert len(passes) == 1 and passes[0][0] == 0 and passes[0][1] is None, passes
    assert set(passes[0][2]) >= {"rgb"}
    assert len(obj.data.vertices) == len(xyz)
    src = open_cloud(las_files[ext])
    assert src.format == ext
    got = cloud_mod.mesh_points(obj.data).astype(np.float64) + coords.shift_of(obj)
    assert np.abs(got - xyz).max() < 0.0006                  # mm quantisation
    assert np.array_equal(cloud_mod.read_byte_colors(obj.data), rgb)
    assert coords.proxy_of(obj) == 0 and cloud_mod.SOURCE_INDEX_ATTR not in obj.data.attributes


def test_e57_import_merges_scans_in_one_pass(tmp_path, monkeypatch):
    pye57 = pytest.importorskip("pye57")
    rng = np.random.default_rng(4)
    path = str(tmp_path / "two.e57")
    e = pye57.E57(path, mode="w")
    scans = []
    for n, tx in ((3000, 0.0), (2000, 10.0)):
        d = {"cartesianX": rng.random(n) * 4, "cartesianY": rng.random(n) * 3, "cartesianZ": rng.random(n) * 2,
             "intensity": rng.random(n).astype(np.float32)}
        e.write_scan_raw(d, rotation=np.array([1.0, 0, 0, 0]), translation=np.array([tx, 0.0, 0.0]))
        scans.append(np.c_[d["cartesianX"] + tx, d["cartesianY"], d["cartesianZ"]])
    e.close()
    from xsection_addon.core.io.readers import e57 as e57_mod
    passes = []
    orig = e57_mod.E57Source._blocks

    def counting(self, start=0, stop=None, attrs=()):
        passes.append((start, stop))
        return orig(self, start, stop, attrs)
    monkeypatch.setattr(e57_mod.E57Source, "_blocks", counting)
    obj = _import(path)
    from xsection_addon.core.io.readers.stream import BLOCK
    # one full pass (load); the core's shift looks at the first block only (E57 has no header bounds)
    assert passes.count((0, None)) == 1
    assert all(p == (0, None) or (p[0] == 0 and p[1] <= BLOCK) for p in passes), passes
    assert len(obj.data.vertices) == 5000 and "intensity" in obj.data.attributes
    got = cloud_mod.mesh_points(obj.data).astype(np.float64) + coords.shift_of(obj)
    assert np.abs(got - np.concatenate(scans)).max() < 1e-4            # both poses applied


def test_text_cloud_imports(tmp_path, room):
    _, xyz, rgb, _ = room
    path = tmp_path / "room.xyz"
    np.savetxt(path, np.c_[xyz[:3000], rgb[:3000]], fmt="%.4f %.4f %.4f %d %d %d")
    obj = _import(str(path))
    assert len(obj.data.vertices) == 3000
    assert np.abs(cloud_mod.mesh_points(obj.data) - xyz[:3000]).max() < 1e-4


def test_big_las_comes_in_as_a_display_proxy_and_sections_use_the_file(las_files, room, tmp_path, helpers):
    _, xyz, _, _ = room
    path = las_files["las"]
    obj = _import(path, max_points=5000, proxy_seed=3)
    n = len(obj.data.vertices)
    assert 4000 < n <= 5000 and coords.proxy_of(obj) == len(xyz)
    # every proxy vertex is the file's point at its stored index
    idx = cloud_mod.get_point_attribute(obj.data, cloud_mod.SOURCE_INDEX_ATTR, np.int64)
    src = open_cloud(path)
    assert len(idx) == n and len(np.unique(idx)) == n and idx.max() < len(xyz)
    assert np.array_equal(cloud_mod.mesh_points(obj.data), src.local_xyz(idx))
    assert np.array_equal(coords.shift_of(obj), src.shift)
    # the panel says what is shown
    drawn = helpers.panel_labels(ui.XSECTION_PT_cloud)
    assert any("display proxy of" in t and f"{len(xyz):,}" in t for t in drawn), drawn
    # the section reads the file at full resolution
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "s")) == {'FINISHED'}
    meta = json.load(open(tmp_path / "s" / "section.json"))
    assert meta["source"]["used"] == "source" and meta["source"]["points"] == len(xyz)
    assert meta["source"]["source_points"] == len(xyz) and meta["source"]["display_points"] == n
    assert meta["source"]["format"] == "las"
    assert plane.xsection.section.last_source == f"full source: {len(xyz):,} points"
    from xsection_addon.core.io.export import read_section
    mask, _ = read_section(str(tmp_path / "s"))
    ref = run_section(path, Plane.axis("z", 1.0), plane.xsection.section.to_params())
    assert np.array_equal(mask, ref.mask)
    drawn = helpers.panel_labels(ui.XSECTION_PT_plane)
    assert f"sectioned: full source: {len(xyz):,} points" in drawn
    # without the file: the proxy, and section.json says so
    obj.xsection.cloud.use_source = False
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "p")) == {'FINISHED'}
    meta = json.load(open(tmp_path / "p" / "section.json"))
    assert meta["source"]["used"] == "proxy" and meta["source"]["points"] == n
    assert plane.xsection.section.last_source.startswith("display proxy:")


def test_small_file_is_not_a_proxy_and_bad_max_points_is_an_error(room, helpers):
    obj = _import(room[0], max_points=len(room[1]))
    assert coords.proxy_of(obj) == 0 and len(obj.data.vertices) == len(room[1])
    from xsection_addon.blender import scene as xscene
    before = helpers.snapshot()
    with pytest.raises(Exception, match="max display points"):
        xscene.import_cloud(bpy.context, room[0], max_points=-1)
    assert helpers.snapshot() == before
