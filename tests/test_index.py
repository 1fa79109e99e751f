"""The .xsidx spatial index: slabs equal the full scan, only touched cells are read, the cache."""
import os
import subprocess
import sys

import numpy as np
import pytest

from xs_testutil import ROOT, room_cloud
from xsection_addon.core.cloud import MemorySource, PointCloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io import index as ix
from xsection_addon.core.io.readers import open_cloud
from xsection_addon.core.io.readers.las import LasSource, write_las
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.slab import SlabWindow, select_points

UTM = np.array([512345.0, 5401234.0, 212.0])


@pytest.fixture
def cloud():
    rng = np.random.default_rng(4)
    xyz = rng.random((120_000, 3)) * [40, 30, 6] + UTM
    xyz[17] = np.nan
    rgb = rng.integers(0, 256, (len(xyz), 3)).astype(np.uint8)
    return PointCloud.from_file_coordinates(xyz, attributes={"rgb": rgb})


PLANES = [(Plane.axis("z", UTM[2] + 2.0), -0.25, 0.25),
          (Plane.axis("x", UTM[0] + 10.3), -0.1, 0.1),
          (Plane.from_normal(UTM + [20, 15, 3], (1.0, 0.4, 0.3)), -0.15, 0.05)]


def test_index_slabs_equal_full_scan_and_read_less(cloud, tmp_path, monkeypatch):
    monkeypatch.setattr(ix, "PARTITION_BYTES", 200_000)     # many partitions / pages
    src = MemorySource(cloud)
    grid = ix.choose_grid(cloud.xyz[::4], len(cloud), target=1000)
    path = ix.build_index(src, str(tmp_path / "c.xsidx"), grid=grid, keep_order=True)
    idx = open_cloud(path)
    assert isinstance(idx, ix.IndexedSource)
    assert idx.count == len(cloud) - 1 and idx.meta["nonfinite_dropped"] == 1
    assert len(idx.pages) > 5 and len(idx.cells) > 60
    assert np.array_equal(idx.shift, cloud.shift)
    full = os.path.getsize(path)
    for plane, a, b in PLANES:
        ref = select_points(src, plane, a, b)
        idx.bytes_read = 0
        got = idx.select(SlabWindow(plane, a, b), source_order=True)  # positions in the source
        order = np.argsort(got.index)
        assert np.array_equal(got.index[order], ref.index)
        assert np.array_equal(got.u[order], ref.u) and np.array_equal(got.d[order], ref.d)
        assert got.nonfinite == ref.nonfinite == 1
        assert idx.bytes_read < 0.6 * full
        assert len(idx.cells_for(SlabWindow(plane, a, b))) < len(idx.cells)
        own = select_points(idx, plane, a, b)                          # its own order
        loc = idx.local_xyz(own.index).astype(np.float64) - (plane.origin - idx.shift)
        assert np.allclose(loc @ plane.normal, own.d, atol=1e-5)
    keep = np.isfinite(cloud.xyz).all(axis=1)
    orig = idx._gather("orig", np.arange(idx.count))
    assert np.array_equal(idx.attribute("rgb", np.arange(idx.count)), cloud.attributes["rgb"][orig])
    assert np.array_equal(np.sort(orig), np.flatnonzero(keep))


def test_section_from_index_equals_section_from_file(tmp_path):
    xyz, _ = room_cloud(spacing=0.02, offset=UTM)
    las = str(tmp_path / "room.las")
    write_las(las, [(xyz, {})], scale=0.001)
    plane = Plane.axis("z", UTM[2] + 1.0)
    direct = run_section(LasSource(las), plane, SectionParams(thickness=0.5))
    path = ix.build_index(open_cloud(las), str(tmp_path / "room.xsidx"))
    via = run_section(path, plane, SectionParams(thickness=0.5))
    assert via.source["format"] == "xsidx"
    for name in direct.stages:
        assert np.array_equal(direct.stages[name], via.stages[name]), name


def test_cache_reused_and_invalidated(tmp_path, monkeypatch):
    xyz, _ = room_cloud(spacing=0.03)
    las = str(tmp_path / "room.laz")
    write_las(las, [(xyz, {})], scale=0.001)
    cache = tmp_path / "cache"
    monkeypatch.setenv("XSECTION_CACHE", str(cache))
    monkeypatch.setenv("XSECTION_INDEX", "always")
    monkeypatch.setenv("XSECTION_QUIET", "1")
    reads = []
    real = LasSource._blocks

    def counting(self, start=0, stop=None, attrs=()):
        for blk in real(self, start, stop, attrs):
            reads.append(len(blk[1]))
            yield blk
    monkeypatch.setattr(LasSource, "_blocks", counting)
    plane = Plane.axis("z", 1.0)
    s1 = select_points(open_cloud(las), plane, -0.25, 0.25)
    built = [f for f in os.listdir(cache) if f.endswith(".xsidx")]
    assert len(built) == 1 and sum(reads) >= len(xyz)           # read to build the index
    reads.clear()
    src = open_cloud(las)
    s2 = select_points(src, Plane.axis("z", 2.0), -0.25, 0.25)   # a second section: the index only
    assert sum(reads) == 0 and len(s2) > 0
    assert src.spatial_index().path == str(cache / built[0])
    # positions are the LAS file's own
    assert np.allclose(src.local_xyz(s1.index)[:, 2], xyz[s1.index, 2], atol=1e-3)
    # the file changes: the index is rebuilt
    write_las(las, [(xyz[: len(xyz) // 2], {})], scale=0.001)
    os.utime(las, ns=(1, 1))
    s3 = select_points(open_cloud(las), plane, -0.25, 0.25)
    assert sum(reads) >= len(xyz) // 2 and np.all(s3.index < len(xyz) // 2)
    monkeypatch.setenv("XSECTION_INDEX", "never")
    src = open_cloud(las)
    select_points(src, plane, -0.25, 0.25)
    assert src.spatial_index() is None                           # scanned: every LAZ chunk decoded
    assert src.chunks_scanned == len(src.laz_chunks) == src._decoder.chunks_decoded > 0


def test_proxy_points(cloud, tmp_path):
    src = MemorySource(cloud)
    p1, i1 = ix.proxy_points(src, 5000, seed=3)
    p2, i2 = ix.proxy_points(src, 5000, seed=3)
    assert len(p1) <= 5000 and len(p1) > 4000 and np.array_equal(i1, i2)
    assert np.allclose(p1.file_xyz, cloud.file_xyz[i1])
    assert np.array_equal(p1.attributes["rgb"], cloud.attributes["rgb"][i1])
    path = ix.build_index(src, str(tmp_path / "p.xsidx"))
    idx = ix.IndexedSource(path)
    p3, i3 = ix.proxy_points(idx, 1000, seed=1)
    assert len(p3) <= 1000 and np.allclose(p3.xyz, idx.local_xyz(i3))


def test_truncated_or_foreign_index(cloud, tmp_path):
    path = ix.build_index(MemorySource(cloud), str(tmp_path / "t.xsidx"))
    data = open(path, "rb").read()
    cut = str(tmp_path / "cut.xsidx")
    open(cut, "wb").write(data[: len(data) // 2])
    with pytest.raises(XSectionError, match="truncated xsection index"):
        open_cloud(cut)
    other = str(tmp_path / "x.xsidx")
    open(other, "wb").write(b"not an index" * 10)
    with pytest.raises(XSectionError, match="not an xsection index"):
        open_cloud(other)


def test_index_cli(tmp_path):
    xyz, _ = room_cloud(spacing=0.03)
    las = str(tmp_path / "r.las")
    write_las(las, [(xyz, {})])
    env = dict(os.environ, PYTHONPATH=ROOT)
    out = str(tmp_path / "r.xsidx")

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "xsection_addon", *args], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)
    p = cli("index", las, "--out", out, "--cell", "1.0")
    assert p.returncode == 0, p.stderr
    assert f"{len(xyz)} points" in p.stdout
    p = cli("section", out, "--plane", "z=1.0", "--out", str(tmp_path / "s"), "-q")
    assert p.returncode == 0, p.stderr
    p = cli("index", las, "--cache", str(tmp_path / "c"))
    assert p.returncode == 0 and "built" in p.stdout
    p = cli("index", las, "--cache", str(tmp_path / "c"))
    assert p.returncode == 0 and "up to date" in p.stdout


def test_a_damaged_index_closes_its_file_once(tmp_path):
    """A damaged index is refused and its file closed; the half-built source, collected
    later, must not close the same descriptor number again — by then another file (the
    next cloud read, in a Blender session) may hold it."""
    import gc
    bad = tmp_path / "b.xsidx"
    bad.write_bytes(b"XSIDX" + bytes(10))
    other = tmp_path / "other.txt"
    other.write_text("still readable")
    try:
        ix.IndexedSource(str(bad))
    except XSectionError as exc:
        err = exc
    else:
        pytest.fail("a damaged index was accepted")
    with open(other) as fh:              # takes the lowest free descriptor: the one just closed
        del err
        gc.collect()                     # the half-built source (held by the traceback) goes
        assert fh.read() == "still readable"


def test_a_cached_index_without_an_attribute_the_file_has_is_built_again(tmp_path, monkeypatch):
    """An index cached before the index kept normals (or built with fewer attributes) would
    give cached sections no normals while the file has them: it is built again, once."""
    from xsection_addon.core.io.readers.ply import write_ply
    monkeypatch.setenv("XSECTION_QUIET", "1")
    xyz, _ = room_cloud(spacing=0.05)
    ply = str(tmp_path / "room.ply")
    write_ply(ply, xyz, normals=np.tile(np.float32([1, 0, 0]), (len(xyz), 1)))
    src = open_cloud(ply)
    cache = str(tmp_path / "cache")
    target = ix.index_path_for(ply, cache)
    sig = ix.file_signature(ply)
    sig.update(format=src.format, count=int(src.count))
    ix.build_index(src, target, keep_order=True, attributes=(), source_info=sig)   # an old cache
    assert "normal" not in ix.IndexedSource(target).attribute_names()
    idx = ix.cached_index(src, cache, build=False)
    assert idx is None                                   # not reused ...
    idx = ix.cached_index(src, cache)
    assert "normal" in idx.attribute_names()             # ... but built again, with the normals
    assert ix.cached_index(open_cloud(ply), cache, build=False) is not None   # then reused
