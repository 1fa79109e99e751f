"""LAS/LAZ/COPC and the .xsidx: the memory-mapped and chunk-parallel slab queries equal the
streamed one, chunk bounds are learnt in the same pass, and damaged files of every kind are
one-line errors (validated before laspy or lazrs allocate or decode anything)."""
import json
import os
import struct
import subprocess
import sys

import laspy
import numpy as np
import pytest

from xs_cliutil import NO_BPY, cli, one_line_error
from xs_testutil import ROOT
from xsection_addon.core.cloud import MemorySource, PointCloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io import index as ix
from xsection_addon.core.io.readers import las as las_mod
from xsection_addon.core.io.readers import open_cloud
from xsection_addon.core.io.readers.las import write_las
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.slab import SlabWindow, select_points

UTM = np.array([512345.0, 5401234.0, 212.0])
WINDOWS = [SlabWindow(Plane.axis("z", UTM[2] + 1.0), -0.25, 0.25),
           SlabWindow(Plane.axis("x", UTM[0] + 3.3), -0.1, 0.3),
           SlabWindow(Plane.from_normal(UTM + [2.0, 1.5, 1.0], (1.0, 0.7, 0.2)), -0.1, 0.1)]


@pytest.fixture
def pts():
    rng = np.random.default_rng(5)
    return rng.random((90_000, 3)) * [8.0, 6.0, 3.0] + UTM


def _streamed(src, window):
    """The generic block-by-block answer (StreamSource's scan), the reference."""
    lw = window.in_local(src.shift)
    parts = [lw.block(st, loc) for st, loc in src.local_blocks()]
    return lw.assemble(parts, src.count)


def _same(a, b):
    o = np.argsort(a.index)
    assert np.array_equal(a.index[o], b.index)
    assert np.array_equal(a.u[o], b.u) and np.array_equal(a.v[o], b.v) and np.array_equal(a.d[o], b.d)


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("XSECTION_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("XSECTION_QUIET", "1")
    monkeypatch.delenv("XSECTION_INDEX", raising=False)
    return tmp_path


# -- the slab queries --------------------------------------------------------------------
@pytest.mark.parametrize("ext", ["las", "laz"])
def test_mapped_and_chunked_slabs_equal_the_streamed_scan(env, pts, ext, monkeypatch):
    monkeypatch.setattr(las_mod, "SCAN_CHUNK", 4096)          # many LAS chunks
    monkeypatch.setattr(las_mod, "BLOCK", 30_000)             # LAZ: several runs of chunks
    path = str(env / f"r.{ext}")
    write_las(path, [(pts, {})], scale=0.001)
    for window in WINDOWS:
        src = open_cloud(path)
        got = src.select(window)
        ref = _streamed(open_cloud(path), window)
        assert len(ref) > 100
        _same(got, ref)
        assert got.total_points == len(pts) and got.nonfinite == 0


def test_integer_window_is_the_float_test():
    """The raw-integer window keeps exactly the integers whose float64 value passes."""
    rng = np.random.default_rng(1)
    for scale, offset, shift in ((0.001, 200.0, 0.0), (2.0 ** -20, 0.0, 0.0), (0.01, 5401000.0, 5401200.0),
                                 (-0.001, 10.0, 0.0), (1e-4, -3.3, 100.0)):
        q = rng.integers(-3_000_000, 3_000_000, 200_000).astype(np.int32)
        val = (q.astype(np.float64) * scale + offset) - shift
        lo, hi = np.quantile(val, [0.3, 0.31])
        sh = np.array([0.0, 0.0, shift])
        lw = SlabWindow(Plane.axis("z", 0.0 + shift), float(lo), float(hi)).in_local(sh)
        a, b = lw.int_window(scale, offset)
        assert np.array_equal((q >= a) & (q <= b), (val >= lw.lo) & (val <= lw.hi))


def test_las_chunk_bounds_learnt_in_the_same_pass_and_cached(env, pts, monkeypatch):
    monkeypatch.setattr(las_mod, "SCAN_CHUNK", 2048)
    path = str(env / "sorted.las")
    write_las(path, [(pts[np.argsort(pts[:, 2])], {})], scale=0.001)     # z-ordered: chunks have z ranges
    w1, w2 = WINDOWS[0], SlabWindow(Plane.axis("z", UTM[2] + 2.0), -0.25, 0.25)
    src = open_cloud(path)
    nchunks = -(-len(pts) // 2048)
    first = src.select(w1)
    assert src.chunks_scanned == nchunks                     # the first pass reads every chunk
    assert os.path.isfile(ix.ChunkBounds.path_for(path))
    again = open_cloud(path)                                  # a new process would do the same
    second = again.select(w2)
    assert 0 < again.chunks_scanned < nchunks / 3             # only the chunks that can hold it
    _same(first, _streamed(open_cloud(path), w1))
    _same(second, _streamed(open_cloud(path), w2))
    x_plane = WINDOWS[1]                                      # x was never scanned: every chunk
    again.chunks_scanned = 0
    _same(again.select(x_plane), _streamed(open_cloud(path), x_plane))
    assert again.chunks_scanned == nchunks


def test_damaged_chunk_bounds_are_not_trusted(env, pts, monkeypatch):
    monkeypatch.setattr(las_mod, "SCAN_CHUNK", 2048)
    path = str(env / "sorted.las")
    write_las(path, [(pts[np.argsort(pts[:, 2])], {})], scale=0.001)
    open_cloud(path).select(WINDOWS[0])
    cached = ix.ChunkBounds.path_for(path)
    raw = bytearray(open(cached, "rb").read())
    for cut in (len(raw) - 7, 20, 9):
        open(cached, "wb").write(bytes(raw[:cut]) + b"\x07" * (len(raw) - cut))
        src = open_cloud(path)
        _same(src.select(WINDOWS[0]), _streamed(open_cloud(path), WINDOWS[0]))


def test_laz_chunk_bounds_decode_only_touched_chunks(env, pts):
    path = str(env / "sorted.laz")
    write_las(path, [(pts[np.argsort(pts[:, 2])], {})], scale=0.001)   # laspy: 50,000-point chunks
    src = open_cloud(path)
    assert len(src.laz_chunks) == 2
    src.select(WINDOWS[0])
    src2 = open_cloud(path)
    got = src2.select(SlabWindow(Plane.axis("z", UTM[2] + 0.3), -0.1, 0.1))
    assert src2._decoder.chunks_decoded == 1
    _same(got, _streamed(open_cloud(path), SlabWindow(Plane.axis("z", UTM[2] + 0.3), -0.1, 0.1)))


def _mapped_kb(path: str) -> int:
    """Resident kB of this process's mappings of ``path`` (from /proc/self/smaps)."""
    total, cur = 0, False
    with open("/proc/self/smaps") as f:
        for line in f:
            head = line.split()
            if head and "-" in head[0] and len(head) >= 5 and not head[0].endswith(":"):
                cur = line.rstrip().endswith(os.path.basename(path))
            elif cur and line.startswith("Rss:"):
                total += int(head[1])
    return total


def test_las_pages_let_go_after_a_scan(env, pts):
    """The scan keeps no mapped pages of the file (peak memory: buffers, not the file)."""
    if not os.path.exists("/proc/self/smaps"):
        pytest.skip("no /proc/self/smaps")
    path = str(env / "big.las")
    write_las(path, [(np.tile(pts, (8, 1)), {})], scale=0.001)
    src = open_cloud(path)
    src.select(WINDOWS[0])
    assert src._mm is not None
    assert _mapped_kb(path) < 0.1 * os.path.getsize(path) / 1024
    np.asarray(src.records()["Z"]).sum()                     # touching every page maps them all
    assert _mapped_kb(path) > 0.2 * os.path.getsize(path) / 1024


def test_ply_pages_let_go_after_the_shift_and_a_scan(env, pts):
    """Binary PLY columns are memory maps too: the shift's sample, the column scan and the
    slab's gather let their pages go (they used to stay mapped: a 110M-point PLY peaked at
    1.6 GB)."""
    if not os.path.exists("/proc/self/smaps"):
        pytest.skip("no /proc/self/smaps")
    from xsection_addon.core.io.readers.ply import write_ply
    path = str(env / "big.ply")
    write_ply(path, np.tile(pts, (8, 1)))
    src = open_cloud(path)
    assert np.all(src.shift == [512300.0, 5401200.0, 200.0])
    assert _mapped_kb(path) < 0.1 * os.path.getsize(path) / 1024
    slab = src.select(WINDOWS[0])
    assert len(slab) > 1000
    assert _mapped_kb(path) < 0.1 * os.path.getsize(path) / 1024


# -- validated LAS/LAZ headers ---------------------------------------------------------------
def _las(env, n=20_000, name="r.las", **kw):
    rng = np.random.default_rng(2)
    path = str(env / name)
    write_las(path, [(rng.random((n, 3)) * [5, 5, 2] + UTM, {})], scale=0.001, **kw)
    return path


def _patch(path, offset, fmt, *values, out=None):
    raw = bytearray(open(path, "rb").read())
    struct.pack_into(fmt, raw, offset, *values)
    stem, ext = os.path.splitext(path)
    out = out or f"{stem}_bad{ext}"
    open(out, "wb").write(raw)
    return out


def _refused(path, fragment):
    with pytest.raises(XSectionError, match=fragment):
        src = open_cloud(path)
        src.select(WINDOWS[0])
        src.load()


def test_las_header_with_0xffffffff_vlrs_is_refused(env):
    bad = _patch(_las(env), 100, "<I", 0xFFFFFFFF)
    _refused(bad, "4294967295 VLRs cannot fit")
    r = cli("info", bad)
    assert one_line_error(r, "VLRs cannot fit"), r.stderr


def test_las_vlr_running_into_the_points_is_refused(env):
    path = _las(env, name="v.laz")                       # LAZ has one VLR (LASzip) before the points
    hsize = struct.unpack_from("<H", open(path, "rb").read(), 94)[0]
    _refused(_patch(path, hsize + 20, "<H", 60000), "runs into the point data")


def test_las_point_count_larger_than_the_file(env):
    _refused(_patch(_las(env), 107, "<I", 20_001), "truncated LAS: the header declares 20001 points")
    _refused(_patch(_las(env), 107, "<I", 0xFFFFFFFF), "truncated LAS")


def test_las14_point_count_and_evlrs_checked(env):
    h = laspy.LasHeader(point_format=6, version="1.4")
    h.scales, h.offsets = [0.001] * 3, UTM
    las = laspy.LasData(h)
    las.x, las.y, las.z = (np.random.default_rng(0).random((5000, 3)) * 3 + UTM).T
    path = str(env / "r14.las")
    las.write(path)
    _refused(_patch(path, 247, "<Q", 1 << 62), "a point count of")
    _refused(_patch(path, 243, "<I", 0xFFFFFFFF), "extended VLRs")


def test_las_offset_to_points_outside_the_file(env):
    path = _las(env)
    _refused(_patch(path, 96, "<I", os.path.getsize(path) + 10), "offset to the point data")
    _refused(_patch(path, 94, "<H", 100), "header size 100")


def test_las_scale_zero_or_huge_refused(env):
    _refused(_patch(_las(env), 139, "<d", 0.0), "scale factors")
    _refused(_patch(_las(env), 131, "<d", 1e300), "scale factors")


def test_las_absurd_header_bounds_not_trusted(env):
    """A min z of -1e308 (no stored integer reaches it): the shift comes from the data."""
    path = _las(env)
    bad = _patch(path, 226 - 7, "<d", -1e308)             # min z
    src = open_cloud(bad)
    assert src._bounds() is None
    assert np.all(src.shift == open_cloud(path).shift)
    _same(src.select(WINDOWS[0]), _streamed(open_cloud(path), WINDOWS[0]))


def test_laz_chunk_table_offset_outside_the_file(env):
    path = _las(env, name="r.laz")
    start = struct.unpack_from("<I", open(path, "rb").read(), 96)[0]
    _refused(_patch(path, start, "<q", 1 << 40), "chunk table offset")
    _refused(_patch(path, start, "<q", start + 2), "chunk table")


def test_laz_chunk_count_and_sizes_checked(env):
    path = _las(env, n=120_000, name="r.laz")              # 3 chunks
    raw = open(path, "rb").read()
    start = struct.unpack_from("<I", raw, 96)[0]
    table = struct.unpack_from("<q", raw, start)[0]
    _refused(_patch(path, table + 4, "<I", 0x7FFFFFFF), "chunks")
    _refused(_patch(path, table + 4, "<I", 2), "chunks")
    # a damaged entry of the (compressed) table: its sizes no longer add up
    bad = bytearray(raw)
    bad[table + 8 + 3] ^= 0x5A
    out = path.replace(".laz", "_e.laz")
    open(out, "wb").write(bytes(bad))
    _refused(out, "corrupt LAZ data")


def test_laz_chunk_size_zero_is_refused_before_decoding(env):
    """lazrs divides by the chunk size: 0 would panic (divide by zero)."""
    path = _las(env, name="r.laz")
    raw = open(path, "rb").read()
    vlr = raw.index(b"laszip encoded") - 2 + 54              # the VLR's data
    _refused(_patch(path, vlr + 12, "<I", 0), "chunk size of 0")
    _refused(_patch(path, vlr + 32, "<H", 40), "LASzip VLR of")        # item count vs length
    _refused(_patch(path, vlr + 34 + 2, "<H", 7), "do not make")         # item size vs the record


def test_laz_layered_chunk_layer_size_checked_before_lazrs_allocates(env):
    """A LAS 1.4 (layered) chunk's layer sizes are what lazrs allocates: a damaged one used to
    abort the process (exit 134 asking for gigabytes); now it is a one-line error."""
    h = laspy.LasHeader(point_format=7, version="1.4")
    h.scales, h.offsets = [0.001] * 3, UTM
    las = laspy.LasData(h)
    rng = np.random.default_rng(0)
    las.x, las.y, las.z = (rng.random((60_000, 3)) * 3 + UTM).T
    las.red = rng.integers(0, 65535, 60_000)
    path = str(env / "p7.laz")
    las.write(path)
    start = struct.unpack_from("<I", open(path, "rb").read(), 96)[0]
    layer0 = start + 8 + 36 + 4                                # first chunk: first point, count, layers
    bad = _patch(path, layer0 + 4, "<I", 0xFFFFFFF0)
    _refused(bad, "bytes of layers")
    r = cli("section", bad, "--plane", f"z={UTM[2] + 1}", "--out", str(env / "o"))
    assert one_line_error(r, "corrupt LAZ data"), (r.returncode, r.stderr[-500:])
    assert not (env / "o").exists()
    cnt = _patch(path, layer0 - 4, "<I", 7)                   # the chunk's own point count
    _refused(cnt, "says 7 points")


def test_lazrs_panic_becomes_a_one_line_error(env):
    """Whatever the checks miss: a panic inside lazrs (pyo3's PanicException, a BaseException)
    is caught and becomes an XSectionError."""
    path = _las(env, n=60_000, name="r.laz")
    src = open_cloud(path)
    ch = src.laz_chunks
    wrong = [(int(ch.offsets[1] - ch.offsets[0]), int(ch.counts[0]) + 5)]   # more points than the chunk has
    with pytest.raises(XSectionError, match="corrupt LAZ data"):
        src._decoder.decode(int(ch.offsets[0]), wrong)


def test_las_with_a_non_utf8_name_is_indexed_and_sectioned(env, monkeypatch):
    path = _las(env)
    odd = os.path.join(str(env), os.fsdecode(b"caf\xe9-\xff.las"))
    os.rename(path, odd)
    monkeypatch.setenv("XSECTION_INDEX", "always")
    src = open_cloud(odd)
    slab = src.select(WINDOWS[0])
    assert isinstance(src.spatial_index(), ix.IndexedSource) and len(slab) > 0
    for args in (("index", odd, "--cache", str(env / "c2")),
                 ("section", odd, "--plane", f"z={UTM[2] + 1}", "--out", str(env / "o"), "-q")):
        r = subprocess.run([sys.executable, "-c", NO_BPY, *args], capture_output=True, cwd=ROOT, timeout=180)
        assert r.returncode == 0, r.stderr.decode("utf-8", "replace")
        assert b"Traceback" not in r.stderr
    assert os.path.isfile(env / "o" / "mask.png")


def test_mutated_las_and_laz_never_crash(env):
    """Random damage to headers, VLRs, chunk tables and points: open + section give the
    points or an XSectionError, nothing else (fixed seed)."""
    rng = np.random.default_rng(12)
    files = [_las(env, n=60_000, name="m.las"), _las(env, n=60_000, name="m.laz")]
    for path in files:
        raw = open(path, "rb").read()
        for case in range(25):
            b = bytearray(raw)
            for _ in range(1 + case % 4):
                at = int(rng.integers(0, 400)) if case % 3 == 0 else int(rng.integers(0, len(b)))
                b[at] = int(rng.integers(0, 256))
            if case % 5 == 4:
                b = b[:int(rng.integers(0, len(b)))]
            out = path + f".{case}" + os.path.splitext(path)[1]
            open(out, "wb").write(bytes(b))
            try:
                src = open_cloud(out)
                src.select(WINDOWS[0])
            except XSectionError:
                pass
            os.remove(out)


# -- the .xsidx -----------------------------------------------------------------------------
@pytest.fixture
def index_file(tmp_path):
    rng = np.random.default_rng(3)
    xyz = rng.random((40_000, 3)) * [10, 8, 3] + UTM
    cloud = PointCloud.from_file_coordinates(xyz, attributes={"rgb": rng.integers(0, 256, (40_000, 3)).astype(np.uint8)})
    grid = ix.choose_grid(cloud.xyz, len(cloud), target=2000)
    path = ix.build_index(MemorySource(cloud), str(tmp_path / "a.xsidx"), grid=grid, keep_order=True,
                          source_info={"count": len(cloud)})
    return path


def _rewrite(path, out, header=None, meta=None, at=None, data=None):
    raw = bytearray(open(path, "rb").read())
    h = list(struct.unpack_from("<8s6Q", raw))
    if meta is not None:
        mb = json.dumps(meta).encode()
        raw = raw[:h[5]] + mb
        h[6] = len(mb)
    if header:
        for k, v in header.items():
            h[k] = v
    struct.pack_into("<8s6Q", raw, 0, *h)
    if at is not None:
        raw[at:at + len(data)] = data
    open(out, "wb").write(bytes(raw))
    return out


def _meta(path):
    raw = open(path, "rb").read()
    h = struct.unpack_from("<8s6Q", raw)
    return json.loads(raw[h[5]:h[5] + h[6]]), h


DAMAGED_INDEX = {
    # the tracebacks these gave: OverflowError, OSError EINVAL, KeyError, TypeError, IndexError
    "cell count 2**63 (OverflowError)": lambda p, m, h: dict(header={2: 1 << 63}),
    "metadata offset past the end (OSError EINVAL)": lambda p, m, h: dict(header={5: 1 << 62}),
    "page count 2**60": lambda p, m, h: dict(header={4: 1 << 60}),
    "no 'blocks' (KeyError)": lambda p, m, h: dict(meta={k: v for k, v in m.items() if k != "blocks"}),
    "shift is a string (TypeError)": lambda p, m, h: dict(meta={**m, "shift": "0,0,0"}),
    "count is null (TypeError)": lambda p, m, h: dict(meta={**m, "count": None}),
    "attribute of unknown dtype": lambda p, m, h: dict(meta={**m, "attributes": [{"name": "rgb", "dtype": "<f16", "width": 3}]}),
    "more points than pages hold": lambda p, m, h: dict(meta={**m, "count": m["count"] + 1}),
    "cells != header (IndexError)": lambda p, m, h: dict(meta={**m, "cells": m["cells"] + 5}),
    "metadata is a list": lambda p, m, h: dict(meta=[1, 2]),
    "cell table garbage": lambda p, m, h: dict(at=h[1], data=b"\xff" * 200),
    "page table garbage (negative offsets)": lambda p, m, h: dict(at=h[3] + 16, data=b"\xff" * 8),
    "xyz block garbage": lambda p, m, h: dict(at=200, data=b"\x7f\x7f\x7f\x7f" * 64),
}


@pytest.mark.parametrize("case", sorted(DAMAGED_INDEX))
def test_damaged_index_is_a_one_line_error(index_file, tmp_path, case):
    meta, h = _meta(index_file)
    bad = _rewrite(index_file, str(tmp_path / "bad.xsidx"), **DAMAGED_INDEX[case](index_file, meta, h))
    with pytest.raises(XSectionError):
        src = open_cloud(bad)
        for w in WINDOWS:
            src.select(w)
        src.load()


def test_damaged_index_via_the_cli(index_file, tmp_path):
    meta, h = _meta(index_file)
    bad = _rewrite(index_file, str(tmp_path / "bad.xsidx"), meta={**meta, "shift": None})
    r = cli("section", bad, "--plane", f"z={UTM[2] + 1}", "--out", str(tmp_path / "o"))
    assert one_line_error(r, "damaged xsection index bad.xsidx"), r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("damage", ["header", "points"])
def test_damaged_cached_index_is_rebuilt_from_its_source(env, pts, monkeypatch, capfd, damage):
    path = str(env / "r.laz")
    write_las(path, [(pts, {})], scale=0.001)
    monkeypatch.setenv("XSECTION_INDEX", "always")
    open_cloud(path).select(WINDOWS[0])
    cached = ix.index_path_for(path)
    raw = bytearray(open(cached, "rb").read())
    if damage == "header":
        raw[16:24] = b"\xff" * 8                              # the cell count
    else:
        raw[64:64 + 4000] = b"\x7f" * 4000                    # points far outside every cell
    open(cached, "wb").write(bytes(raw))
    monkeypatch.setenv("XSECTION_QUIET", "0")
    capfd.readouterr()
    src = open_cloud(path)
    got = src.select(WINDOWS[0])
    assert "removed from the cache" in capfd.readouterr().err
    monkeypatch.setenv("XSECTION_INDEX", "never")
    _same(got, open_cloud(path).select(WINDOWS[0]))
    if damage == "header":             # found at open: rebuilt from the LAZ at once
        assert ix.IndexedSource(cached).count == len(pts)
    else:                              # found by a query: removed, the file read instead
        assert not os.path.exists(cached) and src.spatial_index() is None
