"""Survey formats: LAS/LAZ, COPC, E57, PTS/XYZ/TXT/CSV — values, slabs, bad input."""
import os
import subprocess
import sys

import laspy
import numpy as np
import pye57
import pytest

from xs_testutil import ROOT, room_cloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io.readers import open_cloud, read_cloud
from xsection_addon.core.io.readers import las as las_mod
from xsection_addon.core.io.readers import stream as stream_mod
from xsection_addon.core.io.readers.las import write_copc
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.slab import SlabWindow, select_points

UTM = np.array([512345.0, 5401234.0, 212.0])


def _laspy_write(path, xyz, rgb16=None, intensity=None, scale=(0.001, 0.001, 0.001), offset=(512000, 5401000, 200)):
    """An independent writer: laspy's own LasData."""
    h = laspy.LasHeader(point_format=3 if rgb16 is not None else 1, version="1.2")
    h.scales = np.array(scale)
    h.offsets = np.array(offset, dtype=float)
    las = laspy.LasData(h)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb16 is not None:
        las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    if intensity is not None:
        las.intensity = intensity
    las.write(path)
    return laspy.read(path)


def _brute(xyz, plane, a, b):
    d = (np.asarray(xyz, float) - plane.origin) @ plane.normal
    return np.flatnonzero((d >= a) & (d <= b))


PLANES = [(Plane.axis("z", UTM[2] + 1.0), -0.25, 0.25),
          (Plane.from_normal(UTM + [2.0, 1.5, 1.0], (1.0, 0.7, 0.2)), -0.1, 0.1),
          (Plane.axis("y", UTM[1] + 1.0), -0.3, 0.1)]


@pytest.fixture
def room_utm():
    xyz, _ = room_cloud(spacing=0.05, offset=UTM)
    return xyz


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_scale_offset_exact_and_slabs(tmp_path, room_utm, ext, monkeypatch):
    rng = np.random.default_rng(3)
    rgb16 = rng.integers(0, 65536, (len(room_utm), 3)).astype(np.uint16)
    inten = rng.integers(0, 4000, len(room_utm)).astype(np.uint16)
    path = str(tmp_path / f"room.{ext}")
    ref = _laspy_write(path, room_utm, rgb16, inten)
    monkeypatch.setattr(las_mod, "BLOCK", 7000)   # several blocks, gathers across them
    monkeypatch.setattr(stream_mod, "BLOCK", 7000)
    src = open_cloud(path)
    assert src.format == ext and src.count == len(room_utm)
    assert set(src.attribute_names()) >= {"rgb", "intensity", "classification"}
    # integer x scale + offset in float64, then the shift
    want = np.stack([ref.X * 0.001 + 512000, ref.Y * 0.001 + 5401000, ref.Z * 0.001 + 200], axis=1)
    assert np.array_equal(np.stack([ref.x, ref.y, ref.z], 1), want)
    got = np.concatenate([np.stack([x, y, z], 1) for _, x, y, z in src.chunks()])
    assert np.array_equal(got, want)
    assert np.all(src.shift == np.array([512300.0, 5401200.0, 200.0]))
    cloud = src.load()
    assert np.allclose(cloud.file_xyz, want, atol=2e-6)   # float32 local: micrometres
    assert np.array_equal(cloud.attributes["rgb"], (rgb16 >> 8).astype(np.uint8))
    assert np.array_equal(cloud.attributes["intensity"], inten.astype(np.float32))
    for plane, a, b in PLANES:
        slab = select_points(src, plane, a, b)
        assert np.array_equal(np.sort(slab.index), _brute(want, plane, a, b))
        loc = want[slab.index] - src.shift
        assert np.allclose(slab.d, (loc - (plane.origin - src.shift)) @ plane.normal, atol=1e-5)
        assert np.allclose(slab.u, (loc - (plane.origin - src.shift)) @ plane.u, atol=1e-5)
    idx = np.array([5, len(room_utm) - 1, 7001, 3])
    assert np.allclose(src.local_xyz(idx), want[idx] - src.shift, atol=1e-5)
    assert np.array_equal(src.attribute("rgb", idx), (rgb16[idx] >> 8).astype(np.uint8))


def test_las_8bit_colours_kept(tmp_path, room_utm):
    rgb = np.random.default_rng(0).integers(0, 256, (len(room_utm), 3)).astype(np.uint16)
    path = str(tmp_path / "c8.las")
    _laspy_write(path, room_utm, rgb)
    assert np.array_equal(read_cloud(path).attributes["rgb"], rgb.astype(np.uint8))


def test_las_and_laz_and_ply_same_section(tmp_path):
    from xsection_addon.core.io.readers.ply import write_ply
    from xsection_addon.core.section.params import SectionParams
    from xsection_addon.core.section.pipeline import run_section
    xyz, _ = room_cloud(spacing=0.03)
    q = np.round(xyz / 2.0 ** -20) * 2.0 ** -20          # exactly representable in all three
    write_ply(str(tmp_path / "r.ply"), q)
    for ext in ("las", "laz"):
        las_mod.write_las(str(tmp_path / f"r.{ext}"), [(q, {})], scale=2.0 ** -20, offset=(0, 0, 0))
    masks = [run_section(str(tmp_path / f"r.{e}"), Plane.axis("z", 1.0), SectionParams(thickness=0.5)).mask
             for e in ("ply", "las", "laz")]
    assert masks[0].any()
    assert np.array_equal(masks[0], masks[1]) and np.array_equal(masks[0], masks[2])


def test_copc_reads_only_touched_nodes(tmp_path, room_utm):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (len(room_utm), 3))
    path = str(tmp_path / "room.copc.laz")
    info = write_copc(path, room_utm, rgb=rgb, node_points=2000)
    assert info["nodes"] > 8 and info["depth"] >= 2
    # laspy's own COPC reader accepts the file and sees every point
    with laspy.CopcReader.open(path) as r:
        everything = r.query()
        assert len(everything) == len(room_utm)
    src = open_cloud(path)
    assert src.format == "copc" and src.count == len(room_utm)
    cloud = src.load()
    file_xyz = cloud.file_xyz
    assert np.allclose(np.sort(file_xyz[:, 0]), np.sort(room_utm[:, 0]), atol=6e-4)
    full = os.path.getsize(path)
    for plane, a, b in PLANES:
        src.bytes_read = 0
        slab = select_points(src, plane, a, b)
        assert np.array_equal(np.sort(slab.index), _brute(file_xyz, plane, a, b))
        assert len(src.nodes_for(SlabWindow(plane, a, b))) < src.nodes
        assert 0 < src.bytes_read < full
    # attributes follow the points
    def rows(x, c):
        r = np.column_stack([np.round((x - UTM) * 1000).astype(np.int64), c.astype(np.int64)])
        return r[np.lexsort(r.T[::-1])]
    assert np.array_equal(rows(file_xyz, cloud.attributes["rgb"]), rows(room_utm, rgb))


def test_copc_without_hierarchy_is_an_error(tmp_path, room_utm):
    path = str(tmp_path / "broken.copc.laz")
    write_copc(path, room_utm, node_points=2000, hierarchy=False)
    with pytest.raises(XSectionError, match="no octree hierarchy"):
        open_cloud(path)


def _write_e57(path, scans):
    e = pye57.E57(path, mode="w")
    for data, rot, tr in scans:
        if rot is None:
            # pye57 always writes a pose unless the scan header it copies has none
            class H:
                rotation = translation = None
                name = "no pose"
                temperature = relativeHumidity = atmosphericPressure = 0.0
                lo, hi = np.min([data["cartesian" + c] for c in "XYZ"], 1), np.max(
                    [data["cartesian" + c] for c in "XYZ"], 1)
                xMinimum, yMinimum, zMinimum = lo
                xMaximum, yMaximum, zMaximum = hi
                intensityMinimum, intensityMaximum = 0.0, 1.0
            e.write_scan_raw(data, scan_header=H())
        else:
            e.write_scan_raw(data, rotation=np.array(rot, float), translation=np.array(tr, float))
    e.close()


def _scan(n, seed, colour=True):
    rng = np.random.default_rng(seed)
    d = {"cartesianX": rng.random(n) * 4, "cartesianY": rng.random(n) * 3, "cartesianZ": rng.random(n) * 2,
         "intensity": rng.random(n).astype(np.float32)}
    if colour:
        for c in ("colorRed", "colorGreen", "colorBlue"):
            d[c] = rng.integers(0, 256, n).astype(np.uint8)
    return d


def test_e57_scans_merged_with_poses(tmp_path):
    a, b = _scan(3000, 1), _scan(2000, 2)
    q = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]          # 90 degrees about +Z
    path = str(tmp_path / "two.e57")
    _write_e57(path, [(a, q, [512000.0, 5401000.0, 100.0]), (b, [1, 0, 0, 0], [512010.0, 5401000.0, 100.0])])
    src = open_cloud(path)
    assert src.format == "e57" and src.count == 5000 and src.scans == 2
    c = src.load()
    xa = np.stack([-a["cartesianY"] + 512000, a["cartesianX"] + 5401000, a["cartesianZ"] + 100], 1)
    xb = np.stack([b["cartesianX"] + 512010, b["cartesianY"] + 5401000, b["cartesianZ"] + 100], 1)
    want = np.concatenate([xa, xb])
    assert np.all(src.shift != 0)
    assert np.allclose(c.file_xyz, want, atol=1e-4)
    assert np.allclose(c.attributes["intensity"], np.concatenate([a["intensity"], b["intensity"]]))
    assert np.array_equal(c.attributes["rgb"][:3000, 0], a["colorRed"])
    plane = Plane.axis("z", 101.0)
    slab = select_points(src, plane, -0.2, 0.2)
    assert np.array_equal(np.sort(slab.index), _brute(want, plane, -0.2, 0.2))


def test_e57_missing_pose(tmp_path):
    one = str(tmp_path / "one.e57")
    _write_e57(one, [(_scan(500, 3), None, None)])
    c = read_cloud(one)                     # a lone scan: its own frame is the file's
    assert len(c) == 500
    two = str(tmp_path / "two.e57")
    _write_e57(two, [(_scan(500, 3), [1, 0, 0, 0], [0, 0, 0]), (_scan(400, 4), None, None)])
    with pytest.raises(XSectionError, match="scan 2 of 2 has no pose"):
        open_cloud(two)


def _pts_line_fmt(ncol):
    return " ".join(["%.4f"] * 3 + ["%d"] * (ncol - 3))


@pytest.mark.parametrize("case", ["pts7", "pts4", "xyz3", "xyz6rgb", "xyz6normals", "csv_header",
                                  "semicolon", "cc_comment_header", "tabs_comments"])
def test_text_columns_detected(tmp_path, case):
    rng = np.random.default_rng(5)
    n = 1200
    xyz = rng.random((n, 3)) * [20, 10, 5] + [300000, 4000000, 50]
    inten = rng.integers(-2048, 2048, n)
    rgb = rng.integers(0, 256, (n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    ext, header, cols, fmt, delim = {
        "pts7": ("pts", f"{n}\n", np.column_stack([xyz, inten, rgb]), "%.4f %.4f %.4f %d %d %d %d", " "),
        "pts4": ("pts", f"{n}\n", np.column_stack([xyz, inten]), "%.4f %.4f %.4f %d", " "),
        "xyz3": ("xyz", "", xyz, "%.4f", " "),
        "xyz6rgb": ("xyz", "", np.column_stack([xyz, rgb]), "%.4f %.4f %.4f %d %d %d", " "),
        "xyz6normals": ("txt", "", np.column_stack([xyz, nrm]), "%.6f", " "),
        "csv_header": ("csv", "x,y,z,intensity,red,green,blue\n", np.column_stack([xyz, inten, rgb]),
                       "%.4f,%.4f,%.4f,%d,%d,%d,%d", ","),
        "semicolon": ("txt", "", np.column_stack([xyz, rgb]), "%.4f;%.4f;%.4f;%d;%d;%d", ";"),
        "cc_comment_header": ("txt", "//X,Y,Z,R,G,B\n", np.column_stack([xyz, rgb]), "%.4f,%.4f,%.4f,%d,%d,%d", ","),
        "tabs_comments": ("xyz", "# exported by a scanner\n# units: m\n", xyz, "%.4f\t%.4f\t%.4f", "\t"),
    }[case]
    path = str(tmp_path / f"c.{ext}")
    with open(path, "w") as f:
        f.write(header)
        np.savetxt(f, cols, fmt=fmt, delimiter=delim)
        if case == "tabs_comments":
            f.write("\n# trailing comment\n\n")
    src = open_cloud(path)
    assert src.count == n
    c = src.load()
    assert np.allclose(c.file_xyz, xyz, atol=6e-5)
    names = src.attribute_names()
    if case in ("pts7", "csv_header"):
        assert np.array_equal(c.attributes["rgb"], rgb.astype(np.uint8))
        assert np.array_equal(c.attributes["intensity"], inten.astype(np.float32))
    if case in ("xyz6rgb", "semicolon", "cc_comment_header"):
        assert names == ("rgb",) and np.array_equal(c.attributes["rgb"], rgb.astype(np.uint8))
    if case == "pts4":
        assert names == ("intensity",)
    if case == "xyz6normals":
        assert names == ("normal",) and np.allclose(c.attributes["normal"], nrm, atol=1e-5)
    if case in ("xyz3", "tabs_comments"):
        assert names == ()


def test_pts_several_scans_and_streaming(tmp_path, monkeypatch):
    from xsection_addon.core.io.readers import text as text_mod
    monkeypatch.setattr(text_mod, "SLICE_BYTES", 4096)    # many slices, counts inside them
    monkeypatch.setattr(text_mod, "KEEP_BYTES", 0)        # stream: nothing kept in memory
    rng = np.random.default_rng(2)
    parts = [rng.random((k, 3)) * 5 for k in (700, 1, 450)]
    path = str(tmp_path / "multi.pts")
    with open(path, "w") as f:
        for p in parts:
            f.write(f"{len(p)}\n")
            np.savetxt(f, p, fmt="%.5f")
    src = open_cloud(path)
    allp = np.concatenate(parts)
    assert src.count == len(allp)
    assert np.allclose(src.load().file_xyz, allp, atol=1e-5)
    idx = np.array([1150, 0, 700, 701, 699])
    assert np.allclose(src.local_xyz(idx), allp[idx] - src.shift, atol=1e-5)
    plane = Plane.axis("x", 2.5)
    assert np.array_equal(np.sort(select_points(src, plane, -0.1, 0.1).index), _brute(allp, plane, -0.1, 0.1))


@pytest.mark.parametrize("content,match", [
    ("3\n1 2 3 4 5\n1 2 3 4 5\n1 2 3 4 5\n", "wrong PTS column count: 5"),
    ("3\n1 2 3 4 5 6 7\n1 2 3 4 5 6\n1 2 3 4 5 6 7\n", "data line 2 has 6 columns, expected 7"),
    ("5\n1 2 3\n4 5 6\n", "truncated: a point count says 5 points, but 2"),
    ("2\n1 2 3\n4 5 6\n7 8 9\n", "says 2 points, but 3"),
])
def test_bad_pts(tmp_path, content, match):
    path = str(tmp_path / "bad.pts")
    with open(path, "w") as f:
        f.write(content)
    with pytest.raises(XSectionError, match=match):
        open_cloud(path).load()


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "xsection_addon", *args], cwd=ROOT, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)


def test_corrupt_laz_chunk_is_one_line_error(tmp_path):
    xyz, _ = room_cloud(spacing=0.02)
    path = str(tmp_path / "room.laz")
    las_mod.write_las(path, [(xyz, {})], scale=0.001)
    good = _cli("section", path, "--plane", "z=1.0", "--out", str(tmp_path / "ok"), "-q")
    assert good.returncode == 0, good.stderr
    raw = bytearray(open(path, "rb").read())
    start = open_cloud(path).header.offset_to_point_data
    mid = start + (len(raw) - start) // 2
    raw[mid:mid + 4000] = bytes(4000)
    bad = str(tmp_path / "bad.laz")
    open(bad, "wb").write(raw)
    out = tmp_path / "bad_out"
    proc = _cli("section", bad, "--plane", "z=1.0", "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: corrupt LAZ data in bad.laz"), proc.stderr
    assert not out.exists()


def test_cli_info_and_section_every_format(tmp_path):
    xyz, _ = room_cloud(spacing=0.04, offset=UTM)
    files = {}
    files["las"] = str(tmp_path / "r.las")
    las_mod.write_las(files["las"], [(xyz, {})])
    files["copc"] = str(tmp_path / "r.copc.laz")
    write_copc(files["copc"], xyz, node_points=3000)
    files["pts"] = str(tmp_path / "r.pts")
    with open(files["pts"], "w") as f:
        f.write(f"{len(xyz)}\n")
        np.savetxt(f, xyz, fmt="%.4f")
    files["e57"] = str(tmp_path / "r.e57")
    loc = xyz - UTM   # scanners store scan coordinates (pye57: float32) and put the georeference in the pose
    _write_e57(files["e57"], [({"cartesianX": loc[:, 0], "cartesianY": loc[:, 1], "cartesianZ": loc[:, 2]},
                               [1, 0, 0, 0], UTM)])
    areas = []
    for kind, path in files.items():
        info = _cli("info", path)
        assert info.returncode == 0, info.stderr
        assert f"{len(xyz)} points" in info.stdout and "shift: [512300.0, 5401200.0" in info.stdout
        out = tmp_path / f"out_{kind}"
        sec = _cli("section", path, "--plane", f"z={UTM[2] + 1.0}", "--out", str(out), "-q", "--no-stages")
        assert sec.returncode == 0, sec.stderr
        import json
        meta = json.load(open(out / "section.json"))
        assert meta["source"]["points"] == len(xyz)
        areas.append(meta["stats"]["section_area_m2"])
    assert max(areas) - min(areas) < 0.02 * max(areas)


def test_a_thinned_window_keeps_its_core_and_every_nth_point_beyond(tmp_path):
    """The evidence's window: every point of the core, every step-th beyond it in file order,
    the same points whether the reader tests columns first (PLY, LAS), decodes chunks (LAZ) or
    reads blocks (XYZ text)."""
    from xsection_addon.core.io.readers.ply import write_ply
    from xsection_addon.core.section.slab import thin_beyond
    xyz, _ = room_cloud(spacing=0.04)
    q = np.round(xyz / 2.0 ** -10) * 2.0 ** -10           # the same float32 values in both files
    write_ply(str(tmp_path / "r.ply"), q)
    np.savetxt(str(tmp_path / "r.xyz"), q, fmt="%.10f")
    for ext in ("las", "laz"):
        las_mod.write_las(str(tmp_path / f"r.{ext}"), [(q, {})], scale=2.0 ** -20, offset=(0, 0, 0))
    plane = Plane.axis("z", 1.0)
    seen = []

    def thin(u, v, d, beyond):
        seen.append((len(u), beyond))
        return 3
    window = SlabWindow(plane, -1.5, 1.5, core=(-0.25, 0.25), thin=thin)
    core = _brute(q, plane, -0.25 - 1e-4, 0.25 + 1e-4)
    beyond = np.setdiff1d(_brute(q, plane, -1.5, 1.5), core)
    want = np.union1d(core, beyond[::3])
    for ext in ("ply", "xyz", "las", "laz"):
        src = open_cloud(str(tmp_path / f"r.{ext}"))
        got = src.select(window)
        assert got.thinned == (ext != "xyz")      # these readers thinned before the coordinates
        slab = thin_beyond(got, window)
        assert slab.thinned
        assert np.array_equal(np.sort(slab.index), want), ext
        assert seen[-1] == (len(core), len(beyond))
        assert np.allclose(slab.d, (q[slab.index] - plane.origin) @ plane.normal, atol=1e-5)
    # a plain window is not thinned
    plain = SlabWindow(plane, -1.5, 1.5)
    assert len(thin_beyond(open_cloud(str(tmp_path / "r.ply")).select(plain), plain)) == len(core) + len(beyond)
