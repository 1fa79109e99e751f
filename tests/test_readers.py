import numpy as np
import plyfile
import pytest

from xsection_addon.core.cloud import PointCloud, choose_shift
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io.readers import open_cloud, read_cloud
from xsection_addon.core.io.readers.ply import write_ply


@pytest.fixture
def pts():
    rng = np.random.default_rng(1)
    return rng.random((500, 3)) * [10, 8, 3]


@pytest.mark.parametrize("binary,order,double", [(True, "<", False), (True, ">", False),
                                                 (True, "<", True), (True, ">", True),
                                                 (False, "<", False), (False, "<", True)])
def test_ply_variants_read_same_points(tmp_path, pts, binary, order, double):
    rgb = (pts * 20).astype(np.uint8)
    nrm = np.tile([0, 0, 1.0], (len(pts), 1))
    p = tmp_path / "c.ply"
    write_ply(str(p), pts, rgb=rgb, normals=nrm, scalars={"scalar_Intensity": pts[:, 0]},
              binary=binary, byte_order=order, double=double)
    # an independent reader agrees on the header
    assert plyfile.PlyData.read(str(p))["vertex"].count == len(pts)
    c = read_cloud(str(p))
    assert len(c) == len(pts)
    tol = 1e-12 if double else 1e-5
    assert np.allclose(c.file_xyz, pts, atol=tol * 10 + 1e-6)
    assert np.array_equal(c.attributes["rgb"], rgb)
    assert np.allclose(c.attributes["normal"], nrm)
    assert np.allclose(c.attributes["intensity"], pts[:, 0], atol=1e-5)


def test_ply_faces_kept_and_triangulated(tmp_path, pts):
    p = tmp_path / "m.ply"
    write_ply(str(p), pts[:6], faces=np.array([[0, 1, 2, 3], [3, 4, 5, 0]]))
    c = read_cloud(str(p))
    assert c.faces.tolist() == [[0, 1, 2], [0, 2, 3], [3, 4, 5], [3, 5, 0]]
    write_ply(str(p), pts[:6], faces=np.array([[0, 1, 2], [3, 4, 5]]), binary=False)
    assert read_cloud(str(p)).faces.tolist() == [[0, 1, 2], [3, 4, 5]]


def test_ply_mixed_polygons_fall_back(tmp_path, pts):
    # triangles and quads in one face element: not memory-mappable
    v = np.empty(5, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    for k, c in enumerate("xyz"):
        v[c] = pts[:5, k]
    f = np.empty(2, dtype=[("vertex_indices", "O")])
    f["vertex_indices"] = [np.array([0, 1, 2], "i4"), np.array([1, 2, 3, 4], "i4")]
    p = tmp_path / "mixed.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"),
                     plyfile.PlyElement.describe(f, "face")]).write(str(p))
    assert read_cloud(str(p)).faces.tolist() == [[0, 1, 2], [1, 2, 3], [1, 3, 4]]


def test_ply_truncated_binary(tmp_path, pts):
    p = tmp_path / "t.ply"
    write_ply(str(p), pts)
    data = p.read_bytes()
    p.write_bytes(data[:-100])
    with pytest.raises(XSectionError, match="truncated PLY.*500 'vertex'"):
        open_cloud(str(p))


def test_ply_truncated_ascii(tmp_path, pts):
    p = tmp_path / "t.ply"
    write_ply(str(p), pts, binary=False)
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:-10]) + "\n")
    with pytest.raises(XSectionError, match="truncated PLY"):
        open_cloud(str(p))


@pytest.mark.parametrize("text", ["ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n",
                                  "plx\nformat ascii 1.0\nend_header\n",
                                  "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nend_header\n1 2\n3 4\n"])
def test_ply_malformed_header(tmp_path, text):
    p = tmp_path / "bad.ply"
    p.write_text(text)
    with pytest.raises(XSectionError):
        open_cloud(str(p))


def test_obj_vertices_faces_colours(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("# test\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nv 0 1 0 1 1 1\n"
                 "vn 0 0 1\nf 1//1 2//1 3//1 4//1\nf -4 -3 -2\n")
    c = read_cloud(str(p))
    assert len(c) == 4
    assert c.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    assert c.attributes["rgb"][0].tolist() == [255, 0, 0]


def test_obj_bad_face_index(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    with pytest.raises(XSectionError, match="vertex that does not exist"):
        read_cloud(str(p))


def test_missing_unknown_empty(tmp_path):
    with pytest.raises(XSectionError, match="not found"):
        open_cloud(str(tmp_path / "nope.ply"))
    (tmp_path / "a.xyzw").write_text("1 2 3\n")
    with pytest.raises(XSectionError, match="unknown point file extension"):
        open_cloud(str(tmp_path / "a.xyzw"))
    (tmp_path / "e.ply").write_bytes(b"")
    with pytest.raises(XSectionError, match="empty"):
        open_cloud(str(tmp_path / "e.ply"))


def test_nonfinite_dropped_on_load(tmp_path, pts):
    pts = pts.copy()
    pts[3, 0] = np.nan
    pts[7, 2] = np.inf
    p = tmp_path / "n.ply"
    write_ply(str(p), pts, faces=np.array([[0, 1, 3], [0, 1, 2]]))
    c = read_cloud(str(p))
    assert c.dropped_nonfinite == 2 and len(c) == len(pts) - 2
    assert c.faces.tolist() == [[0, 1, 2]]


def test_georeferenced_shift_keeps_millimetres(tmp_path):
    rng = np.random.default_rng(5)
    utm = np.array([512345.0, 5401234.0, 231.0]) + rng.random((2000, 3)) * [40, 30, 10]
    utm = np.round(utm, 4)
    p = tmp_path / "geo.ply"
    write_ply(str(p), utm, double=True)
    src = open_cloud(str(p))
    assert np.all(src.shift != 0) or src.shift[2] == 0
    assert src.shift[0] == 512400.0 or abs(src.shift[0] - 512365) < 100
    c = src.load()
    assert c.xyz.dtype == np.float32
    assert np.abs(c.file_xyz - utm).max() < 1e-3   # float32 without a shift would be off by ~0.25 m
    naive = utm.astype(np.float32).astype(np.float64)
    assert np.abs(naive - utm).max() > 0.05


def test_choose_shift_small_coordinates_is_zero():
    assert choose_shift(np.array([[1.0, 2, 3], [500, -300, 20]])).tolist() == [0, 0, 0]
    s = choose_shift(np.array([[700010.0, 10, 3], [700050, 60, 20]]))
    assert s[0] == 700000.0


def test_pointcloud_from_file_coordinates():
    xyz = np.array([[600000.123, 5000000.456, 100.789]])
    c = PointCloud.from_file_coordinates(xyz)
    assert np.abs(c.file_xyz - xyz).max() < 1e-3
