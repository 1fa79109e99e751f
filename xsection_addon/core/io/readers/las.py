"""LAS, LAZ and COPC: headers through laspy, LAS records memory-mapped, LAZ chunks through lazrs.

* **Validated first** (:func:`read_layout`, :func:`read_chunk_table`): the header, the VLRs,
  the LASzip VLR and the chunk table are checked against the file's size and the format's
  limits before laspy or lazrs are given the file; layered chunk headers before lazrs
  allocates their layers (:class:`LazDecoder`); any decoder exception or panic becomes a
  one-line :class:`XSectionError`.
* **LAS/LAZ** (:class:`LasSource`): file coordinates are the stored integers × scale +
  offset, computed in float64 exactly as the LAS specification says, before the float64
  global shift is subtracted; the shift comes from the header's bounding box (when a stored
  integer can reach it).  A slab query on LAS is a threaded scan of the memory-mapped
  column(s) along the plane's normal, tested as stored integers
  (:class:`~xsection_addon.core.section.slab.IntWindow`), pages let go as it goes; on LAZ,
  runs of chunks decoded by lazrs (parallel over chunks) and tested while the next run
  decodes.  Both learn every chunk's bounds in the same pass
  (:class:`~xsection_addon.core.io.index.ChunkBounds`, cached) and later skip the chunks that
  cannot hold a slab.  An ``.xsidx`` built for the file is used when there is one.
* **COPC** (:class:`CopcSource`, a ``.laz``/``.copc.laz`` whose first VLR is
  the COPC info VLR) is already an octree of independently compressed LAZ
  chunks: a slab query walks the hierarchy, keeps the nodes whose voxel
  intersects the slab (exactly, for any plane) and decompresses only those.

Attributes: ``rgb`` (uint8; 16-bit LAS colours are scaled down when the
first block holds values above 255), ``intensity`` and ``classification``
(float32), ``normal`` (float32, from extra-bytes dimensions nx/ny/nz, NormalX/Y/Z or
normal_x/y/z), and the other extra-bytes dimensions by their lower-cased names.

:func:`write_las` and :func:`write_copc` write files block by block for the
benchmarks and tests; the COPC writer builds a level-of-detail octree with
one LAZ chunk per node (point format 6/7, LAS 1.4).
"""
from __future__ import annotations

import io
import mmap
import os
import struct
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Sequence, Tuple

import numpy as np

from ...errors import XSectionError
from ...cloud import GATHER_PIECE
from ...section.slab import SCAN_CHUNK, SCAN_WORKERS, IntWindow, Slab, SlabWindow, joined_slabs, scan_blocks
from .stream import BLOCK, StreamSource

try:
    import laspy
    import lazrs
except ImportError as exc:  # pragma: no cover - environment problem
    raise ImportError("xsection needs 'laspy' and 'lazrs' to read LAS/LAZ/COPC files") from exc

_LAS_ERRORS = (laspy.errors.LaspyException, lazrs.LazrsError, ValueError, struct.error, EOFError,
               IndexError, KeyError, OverflowError)
_STD_DIMS = {"X", "Y", "Z", "intensity", "classification", "red", "green", "blue"}


def _first_line(exc) -> str:
    s = str(exc).strip()
    return s.splitlines()[0] if s else type(exc).__name__


def is_copc(path: str) -> bool:
    """True when the file's first VLR is the COPC info VLR (user id 'copc', record 1)."""
    try:
        with open(path, "rb") as f:
            head = f.read(375)
            if len(head) < 100 or head[:4] != b"LASF":
                return False
            header_size = struct.unpack_from("<H", head, 94)[0]
            f.seek(header_size)
            vlr = f.read(54)
            return len(vlr) == 54 and vlr[2:18].rstrip(b"\0") == b"copc" and \
                struct.unpack_from("<H", vlr, 18)[0] == 1
    except OSError:
        return False


def copc_hierarchy_root(path: str) -> Tuple[int, int]:
    """(offset, size) of the root hierarchy page named by the COPC info VLR."""
    with open(path, "rb") as f:
        head = f.read(375)
        header_size = struct.unpack_from("<H", head, 94)[0]
        f.seek(header_size + 54)
        data = f.read(160)
    if len(data) < 72:
        return 0, 0
    return struct.unpack_from("<2Q", data, 40)


#: extra-bytes dimensions (lower-cased) read as the ``normal`` attribute
_NORMAL_DIMS = (("nx", "ny", "nz"), ("normalx", "normaly", "normalz"), ("normal_x", "normal_y", "normal_z"))


class _LasAttributes:
    """Attribute naming shared by LAS and COPC sources."""

    def _init_attributes(self, point_format):
        dims = list(point_format.dimension_names)
        self._dims = set(dims)
        names = []
        if {"red", "green", "blue"} <= self._dims:
            names.append("rgb")
        if "intensity" in self._dims:
            names.append("intensity")
        if "classification" in self._dims:
            names.append("classification")
        self._extra = {}
        extra = {d.lower(): d for d in point_format.extra_dimension_names}
        self._normal = None
        for trio in _NORMAL_DIMS:
            if all(k in extra for k in trio):
                self._normal = tuple(extra.pop(k) for k in trio)
                names.append("normal")
                break
        for key, d in extra.items():
            if key not in names:
                names.append(key)
                self._extra[key] = d
        self._attr_names = tuple(names)
        self._rgb16 = None

    def attribute_names(self):
        return self._attr_names

    def _rgb_is_16bit(self, rec) -> bool:
        if self._rgb16 is None:
            if len(rec) == 0:
                return False
            m = max(int(np.max(rec[c])) for c in ("red", "green", "blue"))
            self._rgb16 = m > 255
        return self._rgb16

    def _attrs_of(self, rec, attrs) -> Dict[str, np.ndarray]:
        out = {}
        for a in attrs:
            if a == "rgb":
                cols = np.stack([np.asarray(rec[c]) for c in ("red", "green", "blue")], axis=1)
                if self._rgb_is_16bit(rec):
                    cols = cols >> 8
                out[a] = cols.astype(np.uint8)
            elif a in ("intensity", "classification"):
                out[a] = np.asarray(rec[a]).astype(np.float32)
            elif a == "normal":
                out[a] = np.stack([np.asarray(rec[d]) for d in self._normal], axis=1).astype(np.float32)
            else:
                out[a] = np.asarray(rec[self._extra[a]]).astype(np.float32)
        return out

    def _xyz_of(self, rec) -> np.ndarray:
        """float64 file coordinates: stored integer × scale + offset."""
        h = self.header
        xyz = np.empty((len(rec), 3), dtype=np.float64)
        for k, c in enumerate("XYZ"):
            col = xyz[:, k]
            np.multiply(np.asarray(rec[c]), h.scales[k], out=col, dtype=np.float64, casting="unsafe")
            col += h.offsets[k]
        return xyz


# -- the header, validated before anything is allocated or decoded ----------------------
#: (major, minor) -> the smallest public header of that version
_MIN_HEADER = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}
#: point format -> the size of its standard fields (a record may add extra bytes)
_POINT_SIZES = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}
#: more points than this in a header is damage, not data (a 13 TB LAS)
MAX_POINTS = 1 << 39
_PUBLIC = struct.Struct("<4sHH16sBB32s32sHHHIIBHI5I3d3d6d")   # LAS 1.0-1.2: 227 bytes
_VLR = struct.Struct("<H16sHH32s")                              # 54 bytes
_LASZIP = struct.Struct("<HHBBHIIqqH")                         # 34 bytes, then 6 per item
_LASZIP_USER, _LASZIP_RECORD = b"laszip encoded", 22204
#: LAZ item types of the layered (LAS 1.4) compressor -> layers per chunk (Byte14: one per byte)
_LAYERS = {10: 9, 11: 1, 12: 2, 13: 1}
_ITEMS = {0, 6, 7, 8, 9, 10, 11, 12, 13, 14}


@dataclass
class LasLayout:
    """What the public header, the VLRs and (LAZ) the LASzip VLR say, checked against the
    file's size and the format's limits (:func:`read_layout`)."""

    path: str
    size: int
    version: Tuple[int, int]
    header_size: int
    offset: int               # of the point data
    point_format: int
    compressed: bool
    record: int               # bytes per point record
    count: int
    scales: np.ndarray
    offsets: np.ndarray
    mins: np.ndarray
    maxs: np.ndarray
    laszip: Optional[bytes] = None
    #: (compressor, chunk size, [(item type, size)]) of the LASzip VLR
    laz: Optional[tuple] = None


def _bad(name: str, what: str) -> XSectionError:
    return XSectionError(f"malformed LAS header in {name}: {what}")


def read_layout(path: str) -> LasLayout:
    """The header of a LAS/LAZ file, validated: every count, offset and length is checked
    against the file's size (and LAZ's LASzip VLR against the point format) before
    laspy or lazrs are given the file, so a damaged header is a one-line error, not a
    loop over 4 billion VLRs or an allocation of gigabytes."""
    name = os.path.basename(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(375)
        if len(head) < _PUBLIC.size or head[:4] != b"LASF":
            raise _bad(name, "not a LAS file (no LASF signature)" if head[:4] != b"LASF"
                       else f"the file ends inside the header ({len(head)} bytes)")
        h = _PUBLIC.unpack_from(head)
        major, minor, hsize, offset, nvlr, pf_raw, rec_len, legacy = h[4], h[5], *h[10:16]
        scales, offsets = np.array(h[21:24]), np.array(h[24:27])
        mx = np.array(h[27:33])
        maxs, mins = mx[0::2], mx[1::2]
        if major != 1 or minor not in _MIN_HEADER:
            raise _bad(name, f"unsupported LAS version {major}.{minor}")
        if hsize < _MIN_HEADER[minor] or hsize > size:
            raise _bad(name, f"header size {hsize} (LAS {major}.{minor} needs {_MIN_HEADER[minor]}, "
                             f"the file has {size} bytes)")
        if offset < hsize or offset > size:
            raise _bad(name, f"offset to the point data {offset} lies outside the file ({size} bytes) "
                             f"or inside the header ({hsize} bytes)")
        if nvlr > (offset - hsize) // _VLR.size:
            raise _bad(name, f"{nvlr} VLRs cannot fit in the {offset - hsize} bytes before the point data")
        pf = pf_raw & 0x3F
        compressed = bool(pf_raw & 0xC0)
        if pf not in _POINT_SIZES:
            raise _bad(name, f"unknown point format {pf}")
        if rec_len < _POINT_SIZES[pf]:
            raise _bad(name, f"point records of {rec_len} bytes are shorter than point format {pf} "
                             f"({_POINT_SIZES[pf]} bytes)")
        count = legacy
        if minor >= 4:
            evlr_start, nevlr, count14 = struct.unpack_from("<QIQ", head, 235)
            count = count14 or legacy
            if evlr_start and (evlr_start < offset or evlr_start > size or nevlr > (size - evlr_start) // 60):
                raise _bad(name, f"{nevlr} extended VLRs at byte {evlr_start} do not fit in the file "
                                 f"({size} bytes)")
            if not evlr_start and nevlr:
                raise _bad(name, f"{nevlr} extended VLRs but no offset to them")
        if count > MAX_POINTS:
            raise _bad(name, f"a point count of {count}")
        # beyond these, stored integers give coordinates no survey has (and float overflow)
        if not (np.all(np.isfinite(scales)) and np.all(np.abs(scales) >= 1e-12) and np.all(np.abs(scales) <= 1e6)
                and np.all(np.isfinite(offsets)) and np.all(np.abs(offsets) <= 1e15)):
            raise _bad(name, f"scale factors {scales.tolist()}, offsets {offsets.tolist()}")
        laszip = None
        pos = hsize
        for i in range(nvlr):
            f.seek(pos)
            raw = f.read(_VLR.size)
            if len(raw) < _VLR.size:
                raise _bad(name, f"VLR {i + 1} of {nvlr} runs past the end of the file")
            _, user, rid, length, _ = _VLR.unpack(raw)
            if pos + _VLR.size + length > offset:
                raise _bad(name, f"VLR {i + 1} of {nvlr} ({length} bytes) runs into the point data")
            if user.rstrip(b"\0") == _LASZIP_USER and rid == _LASZIP_RECORD:
                laszip = f.read(length)
            pos += _VLR.size + length
    if not compressed:
        need = offset + count * rec_len
        if need > size:
            found = max(0, (size - offset) // rec_len)
            raise XSectionError(f"truncated LAS: the header declares {count} points but the data "
                                f"ends after {found}")
    layout = LasLayout(path, size, (major, minor), hsize, offset, pf, compressed, rec_len, int(count),
                       scales, offsets, mins, maxs, laszip)
    if compressed:
        layout.laz = _check_laszip(name, layout)
    return layout


def _check_laszip(name: str, L: LasLayout) -> tuple:
    """The LASzip VLR, checked against the point format (what lazrs sizes its buffers by)."""
    v = L.laszip
    if v is None:
        raise XSectionError(f"malformed LAZ file {name}: no LASzip VLR (compressed points, but no "
                            f"description of their compression)")
    if len(v) < _LASZIP.size:
        raise XSectionError(f"malformed LAZ file {name}: a LASzip VLR of {len(v)} bytes")
    compressor, _, _, _, _, _, chunk, _, _, nitems = _LASZIP.unpack_from(v)
    if len(v) != _LASZIP.size + 6 * nitems or not 1 <= nitems <= 16:
        raise XSectionError(f"malformed LAZ file {name}: a LASzip VLR of {len(v)} bytes for {nitems} items")
    items = [struct.unpack_from("<HHH", v, _LASZIP.size + 6 * i)[:2] for i in range(nitems)]
    if any(t not in _ITEMS for t, _ in items) or sum(s for _, s in items) != L.record:
        raise XSectionError(f"malformed LAZ file {name}: LASzip items {items} do not make the "
                            f"{L.record}-byte point records")
    layered = L.point_format >= 6
    if compressor != (3 if layered else 2):
        raise XSectionError(f"unsupported LAZ compressor {compressor} in {name} (point format "
                            f"{L.point_format} needs the {'layered' if layered else 'pointwise'} chunked one)")
    if chunk == 0:
        raise XSectionError(f"malformed LAZ file {name}: a chunk size of 0 points")
    return compressor, chunk, items


@dataclass
class LazChunks:
    """The chunk table of a LAZ file: byte offset and point count of every chunk, checked
    against the file's size and the header's point count."""

    offsets: np.ndarray       # int64, n + 1 (the last is the end of the last chunk)
    counts: np.ndarray        # int64, n
    starts: np.ndarray        # int64, n + 1 (first point of each chunk)

    def __len__(self):
        return len(self.counts)


def read_chunk_table(f, L: LasLayout) -> LazChunks:
    """Read and check the chunk table of ``L``'s LAZ file (open as ``f``)."""
    name = os.path.basename(L.path)
    data0 = L.offset + 8

    def damaged(what):
        return XSectionError(f"corrupt LAZ data in {name}: {what} (a damaged chunk table)")
    f.seek(L.offset)
    raw = f.read(8)
    if len(raw) < 8:
        raise damaged("the file ends before its chunk table offset")
    table = struct.unpack("<q", raw)[0]
    if table == -1 and L.size >= data0 + 8:           # a writer that put the offset at the end
        f.seek(L.size - 8)
        table = struct.unpack("<q", f.read(8))[0]
    if not data0 <= table <= L.size - 8:
        raise damaged(f"the chunk table offset {table} lies outside the point data "
                      f"(bytes {data0}..{L.size})")
    f.seek(table)
    version, n = struct.unpack("<II", f.read(8))
    _, chunk, _ = L.laz
    variable = chunk == 0xFFFFFFFF
    want = None if variable else -(-L.count // chunk)
    if version != 0 or n > table - data0 or (want is not None and n != want) or (L.count and not n):
        raise damaged(f"{n} chunks (version {version}) for {L.count} points in {table - data0} bytes")
    if n == 0:
        return LazChunks(np.full(1, data0, np.int64), np.zeros(0, np.int64), np.zeros(1, np.int64))
    f.seek(L.offset)
    try:
        entries = lazrs.read_chunk_table(f, lazrs.LazVlr(L.laszip))
    except Exception as exc:
        raise damaged(_first_line(exc))
    except BaseException as exc:                 # a Rust panic (pyo3 PanicException)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        raise damaged(_first_line(exc))
    if len(entries) != n:
        raise damaged(f"{len(entries)} of {n} chunk entries")
    # entries are unsigned 64-bit (point count, bytes): checked before int64 arithmetic
    most = L.count if variable else max(L.count, chunk)
    bad = next((e for e in entries if len(e) != 2 or not (0 <= int(e[0]) <= most and 0 <= int(e[1]) <= L.size)),
               None)
    if bad is not None:
        raise damaged(f"a chunk entry of {int(bad[0]) if len(bad) else '?'} points, "
                      f"{int(bad[1]) if len(bad) > 1 else '?'} bytes")
    arr = np.array(entries, dtype=np.int64).reshape(-1, 2)
    counts, nbytes = arr[:, 0], arr[:, 1]
    if not variable:
        counts = np.full(n, chunk, np.int64)
        counts[-1] = L.count - chunk * (n - 1)
    if np.any(nbytes <= 0) or int(nbytes.sum()) != table - data0:
        raise damaged(f"chunk sizes that add up to {int(nbytes.sum())} bytes, not {table - data0}")
    if np.any(counts <= 0) or int(counts.sum()) != L.count:
        raise damaged(f"chunks that hold {int(counts.sum())} points, not {L.count}")
    offsets = np.concatenate([[data0], data0 + np.cumsum(nbytes)]).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return LazChunks(offsets, counts, starts)


def _check_layers(name: str, buf, parts, L: LasLayout) -> None:
    """Layered (LAS 1.4) chunks start with the first point, their point count and the byte
    size of every layer; lazrs allocates those sizes as they are, so they are checked
    against the chunk's bytes first."""
    _, _, items = L.laz
    nlayers = sum(_LAYERS.get(t, s) if t != 0 else 0 for t, s in items)
    head = L.record + 4 + 4 * nlayers
    pos = 0
    for nbytes, npts in parts:
        if nbytes < head:
            raise XSectionError(f"corrupt LAZ data in {name}: a chunk of {nbytes} bytes")
        cnt = struct.unpack_from("<I", buf, pos + L.record)[0]
        sizes = struct.unpack_from(f"<{nlayers}I", buf, pos + L.record + 4)
        if cnt != npts or sum(sizes) > nbytes - head:
            raise XSectionError(f"corrupt LAZ data in {name}: a chunk says {cnt} points and "
                                f"{sum(sizes)} bytes of layers, its table entry {npts} points and {nbytes} bytes")
        pos += nbytes


def _header_bounds(L: LasLayout):
    """The header's bounding box when it can be trusted for the shift, else None (the shift
    then comes from a sample of the points)."""
    lo, hi = np.asarray(L.mins, float), np.asarray(L.maxs, float)
    if L.count and np.all(lo == 0) and np.all(hi == 0):
        return None  # writers that leave the bounds empty
    # a box no stored integer can reach (or upside down) is damage: not trusted
    reach = np.abs(L.scales) * 2.0 ** 31 + np.abs(L.offsets) + 1.0
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)
            and np.all(np.abs(lo) <= reach) and np.all(np.abs(hi) <= reach)):
        return None
    return lo, hi


class LazDecoder:
    """Decodes runs of LAZ chunks (or COPC nodes) with lazrs, in parallel, bounded: only
    chunks whose table entries and (layered) chunk headers were checked; any decoder
    exception or panic becomes a one-line error."""

    def __init__(self, L: LasLayout, point_format):
        self.L = L
        self.dtype = point_format.dtype()
        self._f = open(L.path, "rb")
        self._lock = threading.Lock()
        self.bytes_read = 0
        self.chunks_decoded = 0

    def close(self):
        self._f.close()

    def read(self, offset: int, nbytes: int) -> bytearray:
        buf = bytearray(nbytes)
        with self._lock:
            self._f.seek(offset)
            got = self._f.readinto(buf)
            self.bytes_read += nbytes
        if got != nbytes:
            raise XSectionError(f"truncated LAZ: {os.path.basename(self.L.path)} ends inside its point data")
        return buf

    def decode(self, offset: int, parts: Sequence[Tuple[int, int]], out: Optional[np.ndarray] = None) -> np.ndarray:
        """The records of consecutive chunks starting at byte ``offset``: ``parts`` = their
        (bytes, points).  ``out``: a uint8 buffer to decode into when it is big enough."""
        name = os.path.basename(self.L.path)
        total = int(sum(p for _, p in parts))
        data = self.read(offset, int(sum(b for b, _ in parts)))
        if self.L.point_format >= 6:
            _check_layers(name, data, parts, self.L)
        need = total * self.L.record
        try:
            out = out[:need] if out is not None and len(out) >= need else np.empty(need, np.uint8)
        except MemoryError:
            raise XSectionError(f"corrupt LAZ data in {name}: chunks of {total} points do not fit in memory")
        try:
            lazrs.decompress_points_with_chunk_table(data, self.L.laszip, out,
                                                     [(int(p), int(b)) for b, p in parts])
        except Exception as exc:
            raise XSectionError(f"corrupt LAZ data in {name}: {_first_line(exc)}")
        except BaseException as exc:             # a Rust panic (pyo3 PanicException)
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            raise XSectionError(f"corrupt LAZ data in {name}: {_first_line(exc)}")
        self.chunks_decoded += len(parts)
        return out.view(self.dtype)


class LasSource(_LasAttributes, StreamSource):
    """A LAS or LAZ file (see the module docstring): LAS memory-mapped, LAZ decoded chunk by chunk."""

    #: the automatic policy builds no .xsidx for it: its chunk bounds, learnt in the same pass
    #: as a section, are its index (an .xsidx is used when one was built)
    auto_build = False

    def __init__(self, path: str, layout: Optional[LasLayout] = None):
        super().__init__(path)
        name = os.path.basename(path)
        self.layout = L = layout or read_layout(path)
        try:
            with laspy.open(path) as r:
                self.header = r.header
        except _LAS_ERRORS as exc:
            raise XSectionError(f"malformed LAS/LAZ header in {name}: {_first_line(exc)}")
        h = self.header
        self.format = "laz" if L.compressed else "las"
        if h.point_format.size != L.record:
            raise _bad(name, f"point records of {L.record} bytes, point format {L.point_format} "
                             f"with its extra bytes makes {h.point_format.size}")
        self._init_attributes(h.point_format)
        self._rec = None
        self._mm = None
        self._decoder = None
        self._chunk_points = SCAN_CHUNK
        if L.compressed:
            with open(path, "rb") as f:
                self.laz_chunks = read_chunk_table(f, L)
            self._decoder = LazDecoder(L, h.point_format)
        else:
            self.laz_chunks = None
        self._bounds_cache = None
        self._bounds_sig = None
        #: chunks read (LAS) or decoded (LAZ) by slab queries, for the tests and benchmarks
        self.chunks_scanned = 0

    def __del__(self):
        try:
            if self._decoder is not None:
                self._decoder.close()
        except Exception:
            pass

    def _count(self):
        return int(self.layout.count)

    def _bounds(self):
        return _header_bounds(self.layout)

    # -- LAS: the point records as a memory map ------------------------------------------
    def records(self) -> np.ndarray:
        """The point records of an uncompressed LAS, a read-only memory-mapped structured array."""
        if self._rec is None:
            L = self.layout
            if L.count == 0:
                self._rec = np.zeros(0, dtype=self.header.point_format.dtype())
            else:
                with open(self.path, "rb") as f:
                    self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
                self._rec = np.ndarray((L.count,), dtype=self.header.point_format.dtype(), buffer=self._mm,
                                       offset=L.offset)
        return self._rec

    def release(self, start: int, stop: int) -> None:
        """Let the pages of records ``start .. stop`` go from this process (they stay in the
        page cache): a scan of a file bigger than memory keeps its memory bounded."""
        mm = self._mm
        if mm is None or not hasattr(mm, "madvise"):
            return
        ps = mmap.PAGESIZE
        a = -(-(self.layout.offset + start * self.layout.record) // ps) * ps
        b = (self.layout.offset + stop * self.layout.record) // ps * ps
        if b > a:
            try:
                mm.madvise(mmap.MADV_DONTNEED, a, b - a)
            except (OSError, ValueError):
                pass

    def _packed(self, rec) -> "laspy.PackedPointRecord":
        return laspy.PackedPointRecord(rec, self.header.point_format)

    def _blocks(self, start=0, stop=None, attrs=()):
        n = self.count
        stop = n if stop is None else min(int(stop), n)
        pos = int(start)
        if pos >= stop:
            return
        if not self.layout.compressed:
            rec = self.records()
            while pos < stop:
                e = min(stop, pos + BLOCK)
                sub = self._packed(np.array(rec[pos:e]))
                self.release(pos, e)
                yield pos, self._xyz_of(sub), self._attrs_of(sub, attrs)
                pos = e
            return
        ch = self.laz_chunks
        first = int(np.searchsorted(ch.starts, pos, side="right") - 1)
        last = int(np.searchsorted(ch.starts, stop, side="left"))
        check = self._bounds()
        for a, b in self._groups(range(first, last)):
            rec = self._decode(a, b)
            c0 = int(ch.starts[a])
            lo, hi = max(pos, c0) - c0, min(stop, int(ch.starts[b])) - c0
            sub = self._packed(rec[lo:hi])
            xyz = self._xyz_of(sub)
            if check is not None:
                self._check_bounds(xyz, c0 + lo, check)
            yield c0 + lo, xyz, self._attrs_of(sub, attrs)

    # -- LAZ: chunks ---------------------------------------------------------------------
    def _groups(self, ids, max_points: int = None):
        """Runs ``(a, b)`` of consecutive chunk ids (of ``ids``, sorted) of at most
        ``max_points`` points (:data:`BLOCK`), or one chunk when it is bigger."""
        max_points = BLOCK if max_points is None else max_points
        counts = self.laz_chunks.counts
        a = b = None
        n = 0
        for i in ids:
            i = int(i)
            if a is not None and (i != b or n + counts[i] > max_points):
                yield a, b
                a = None
            if a is None:
                a, b, n = i, i, 0
            b += 1
            n += int(counts[i])
        if a is not None:
            yield a, b

    def _decode(self, a: int, b: int, out: Optional[np.ndarray] = None) -> np.ndarray:
        ch = self.laz_chunks
        parts = [(int(ch.offsets[i + 1] - ch.offsets[i]), int(ch.counts[i])) for i in range(a, b)]
        return self._decoder.decode(int(ch.offsets[a]), parts, out)

    def _check_bounds(self, xyz, pos, bounds):
        lo, hi = bounds
        tol = 1.5 * np.abs(np.asarray(self.layout.scales, float)) + 1e-9 * np.maximum(np.abs(lo), np.abs(hi))
        if len(xyz) and (np.any(xyz.min(axis=0) < lo - tol) or np.any(xyz.max(axis=0) > hi + tol)):
            raise XSectionError(f"corrupt LAZ data in {os.path.basename(self.path)}: points "
                                f"{pos}..{pos + len(xyz)} decode outside the header's bounding box "
                                f"(a damaged chunk)")

    def _gather(self, index, attrs=()):
        if self.layout.compressed:
            return super()._gather(index, attrs)
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if len(index) and (index.min() < 0 or index.max() >= self.count):
            raise IndexError("point index out of range")
        sub = self._packed(self.records()[index])
        self.release(0, self.count)
        return self._xyz_of(sub), self._attrs_of(sub, attrs)

    def sample_local(self, n: int) -> np.ndarray:
        """About ``n`` local points from 64 windows spread over the file."""
        total = self.count
        if total <= n:
            return np.concatenate([loc for _, loc in self.local_blocks()] or [np.zeros((0, 3))])
        k = 64
        w = max(1, n // k)
        parts = []
        for s in np.linspace(0, total - w, k).astype(np.int64).tolist():
            for _, loc in self.local_blocks(s, s + w):
                parts.append(loc)
        return np.concatenate(parts)

    # -- slab queries ------------------------------------------------------------------
    def _signature(self) -> dict:
        from .. import index as index_mod
        sig = index_mod.file_signature(self.path)
        sig.update(format=self.format, count=self.count,
                   chunks=len(self.laz_chunks) if self.laz_chunks is not None else -(-self.count // self._chunk_points),
                   chunk_points=0 if self.laz_chunks is not None else self._chunk_points)
        return sig

    def chunk_bounds(self):
        """The bounds of every chunk (:class:`~xsection_addon.core.io.index.ChunkBounds`): kept
        with the open source, loaded from the cache, learnt by the scans."""
        if self._bounds_cache is None:
            from .. import index as index_mod
            sig = self._signature()
            got = None
            if index_mod.index_mode() != "never":
                got = index_mod.ChunkBounds.load(self.path, sig)
            self._bounds_sig = sig
            self._bounds_cache = got or index_mod.ChunkBounds(sig["chunks"])
        return self._bounds_cache

    def _keep_bounds(self) -> None:
        b = self._bounds_cache
        if b is not None and b.dirty:
            from .. import index as index_mod
            if index_mod.index_mode() != "never":
                b.save(self.path, self._bounds_sig)

    def select(self, window: SlabWindow, progress=None) -> Slab:
        """The slab query: the cached ``.xsidx`` when there is one, else a parallel scan of the
        chunks that can hold the slab — LAS: the memory-mapped column along the normal; LAZ:
        the chunks decoded by lazrs — learning every chunk's bounds on the way."""
        got = self.slab_from_index(window, progress)
        if got is not None:
            return got
        lw = window.in_local(self.shift)
        iw = IntWindow(lw, self.layout.scales, self.layout.offsets)
        bounds = self.chunk_bounds()
        ids = bounds.candidates(iw)
        core = None
        if window.thinned:
            core = IntWindow(window.core_window().in_local(self.shift), self.layout.scales, self.layout.offsets)
        if self.layout.compressed:
            parts = self._scan_laz(iw, ids, bounds, progress)
        else:
            parts = self._scan_las(iw, ids, bounds, progress, core)
        self._keep_bounds()
        self.chunks_scanned += len(ids)
        parts = [p for p in parts if len(p[0]) or (len(p) > 2 and len(p[2]))]
        index = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        q = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, 3), np.int32)
        if core is None:
            return lw.slab_of_local(index, iw.local(q), self.count)
        qb = None
        if self.layout.compressed:
            # every point of the window was decoded: the core's and those beyond apart
            inner = np.zeros(len(index), bool)
            inner[core.match({k: q[:, k] for k in core.columns})] = True
            beyond, qb, index, q = index[~inner], q[~inner], index[inner], q[inner]
        else:
            # the core's points were gathered; of those beyond, the positions only
            beyond = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0, np.int64)
        del parts
        near = lw.slab_of_local(index, iw.local(q), self.count)
        step = max(1, int(window.thin(near.u, near.v, near.d, len(beyond))))
        keep = beyond[::step]
        qk = qb[::step] if qb is not None else self._stored(keep)
        slab = joined_slabs(near, lw.slab_of_local(keep, iw.local(qk), self.count))
        slab.thinned = True
        return slab

    def _stored(self, index: np.ndarray) -> np.ndarray:
        """(n, 3) stored integers of the points ``index`` (ascending) of the uncompressed records."""
        rec = self.records()
        q = np.empty((len(index), 3), np.int32)
        for a in range(0, len(index), GATHER_PIECE):
            part = index[a:a + GATHER_PIECE]
            for k, name in enumerate(("X", "Y", "Z")):
                q[a:a + len(part), k] = rec[name][part]
            self.release(int(part[0]), int(part[-1]) + 1)      # the mapped pages, piece by piece
        return q

    def _scan_las(self, iw, ids, bounds, progress, core: Optional[IntWindow] = None):
        """Threads over the memory-mapped records: per chunk the column(s) the window tests,
        copied to a small buffer, tested; the other columns of the points that pass gathered
        while their pages are in memory; the pages let go.  With a ``core`` (a thinned
        window's), only the core's points are gathered, and the positions of those beyond."""
        rec = self.records()
        cols = [rec["X"], rec["Y"], rec["Z"]]
        n, size = self.count, self._chunk_points
        tested = iw.columns

        def run(chunk_ids):
            bufs = {k: np.empty(size, np.int32) for k in tested}
            out = []
            for c in chunk_ids.tolist():
                s0, e = c * size, min(n, (c + 1) * size)
                vals = {}
                for k in tested:
                    v = bufs[k][:e - s0]
                    np.copyto(v, cols[k][s0:e])
                    vals[k] = v
                    bounds.learn([c], k, v.min(), v.max())
                idx = iw.match(vals)
                far = None
                if core is not None:
                    m = np.zeros(e - s0, bool)
                    m[idx] = True
                    c_in = np.zeros(e - s0, bool)
                    c_in[core.match(vals)] = True
                    idx, far = np.flatnonzero(m & c_in), np.flatnonzero(m & ~c_in) + s0
                q = np.empty((len(idx), 3), np.int32)
                for k in range(3):
                    q[:, k] = vals[k][idx] if k in vals else cols[k][s0:e][idx]
                self.release(s0, e)
                out.append((idx + s0, q) if far is None else (idx + s0, q, far))
            return out
        return _threaded(ids, run, progress)

    def _scan_laz(self, iw, ids, bounds, progress):
        """The chunks ``ids`` decoded in runs (lazrs, parallel over chunks), each run tested
        while the next is decoded; every chunk's bounds learnt, the damage check applied."""
        ch = self.laz_chunks
        check = self._bounds()
        total = int(ch.counts[ids].sum()) if len(ids) else 0

        def blocks():
            # two buffers in turn: scan_blocks tests one run while the next decodes into the other
            bufs = [None, None]
            for k, (a, b) in enumerate(self._groups(ids)):
                rec = self._decode(a, b, bufs[k % 2])
                bufs[k % 2] = rec.view(np.uint8) if bufs[k % 2] is None or len(rec.view(np.uint8)) > len(bufs[k % 2]) \
                    else bufs[k % 2]
                yield (a, b), rec

        def part(key, rec):
            a, b = key
            q3 = [rec["X"], rec["Y"], rec["Z"]]
            cuts = (ch.starts[a:b] - ch.starts[a]).astype(np.int64)
            for k in range(3):
                bounds.learn(np.arange(a, b), k, np.minimum.reduceat(q3[k], cuts), np.maximum.reduceat(q3[k], cuts))
            if check is not None:
                lo = iw.local(bounds.lo[a:b]) + self.shift
                hi = iw.local(bounds.hi[a:b]) + self.shift
                self._check_bounds(np.concatenate([lo, hi]), int(ch.starts[a]), check)
            idx = iw.match({k: q3[k] for k in iw.columns})
            q = np.stack([q3[k][idx] for k in range(3)], axis=1)
            return idx + int(ch.starts[a]), q
        return scan_blocks(blocks(), part, total, progress)


def _threaded(ids: np.ndarray, run, progress, workers: int = SCAN_WORKERS):
    """``run(chunk ids)`` over contiguous shares of ``ids`` on ``workers`` threads, results in order."""
    if len(ids) == 0:
        return []
    shares = [s for s in np.array_split(ids, min(len(ids), 4 * workers)) if len(s)]
    out = []
    with ThreadPoolExecutor(workers) as pool:
        for k, got in enumerate(pool.map(run, shares)):
            out.extend(got)
            if progress is not None:
                progress((k + 1) / len(shares), "selecting slab")
    return out


# -- COPC ---------------------------------------------------------------------------
class CopcSource(_LasAttributes, StreamSource):
    """A COPC file: slab queries decompress only the octree nodes the slab touches."""

    format = "copc"
    indexable = False  # it is an index already

    def __init__(self, path: str, layout: Optional[LasLayout] = None):
        super().__init__(path)
        self.bytes_read = 0
        name = os.path.basename(path)
        self.layout = layout or read_layout(path)
        root_off, root_size = copc_hierarchy_root(path)
        if root_size == 0 or root_off == 0 or root_off + root_size > os.path.getsize(path):
            raise XSectionError(f"COPC file {name} has no octree hierarchy (the COPC info VLR points to "
                                f"no hierarchy page): cannot read it as COPC")
        try:
            self._reader = laspy.CopcReader.open(path)
        except _LAS_ERRORS as exc:
            raise XSectionError(f"malformed COPC file {name}: {_first_line(exc)}")
        except OSError as exc:
            raise XSectionError(f"cannot read {name}: {exc}")
        r = self._reader
        self.header = r.header
        info = r.copc_info
        size = os.path.getsize(path)
        root = laspy.copc.VoxelKey()
        root.level = 0
        if (info.hierarchy_root_size <= 0 or info.hierarchy_root_offset <= 0
                or info.hierarchy_root_offset + info.hierarchy_root_size > size
                or root not in r.root_page.entries):
            r.source.close()
            raise XSectionError(f"COPC file {name} has no octree hierarchy (the hierarchy EVLR is "
                                f"missing or empty): cannot read it as COPC")
        try:
            self._load_hierarchy()
        except _LAS_ERRORS as exc:
            r.source.close()
            raise XSectionError(f"malformed COPC hierarchy in {name}: {_first_line(exc)}")
        if self._count() != self.layout.count:
            r.source.close()
            raise XSectionError(f"COPC file {name}: its octree nodes hold {self._count()} points, "
                                f"its header says {self.layout.count}")
        self._init_attributes(self.header.point_format)
        self._decoder = LazDecoder(self.layout, self.header.point_format)

    def _load_hierarchy(self):
        """Every node (all hierarchy pages), sorted by file offset."""
        r = self._reader
        name = os.path.basename(self.path)
        entries = dict(r.root_page.entries)
        pages = [e for e in entries.values() if e.point_count == -1]
        seen = set()
        size = os.path.getsize(self.path)
        while pages:
            e = pages.pop()
            if (e.offset, e.byte_size) in seen:
                continue
            seen.add((e.offset, e.byte_size))
            if e.offset + e.byte_size > size or e.byte_size <= 0:
                raise XSectionError(f"COPC file {name}: a hierarchy page lies outside the file")
            r.source.seek(e.offset)
            page = laspy.copc.HierarchyPage.from_bytes(r.source.read(e.byte_size))
            for k, v in page.entries.items():
                entries[k] = v
                if v.point_count == -1:
                    pages.append(v)
        nodes = [e for e in entries.values() if e.point_count > 0]
        nodes.sort(key=lambda e: e.offset)
        info = r.copc_info
        if not (np.all(np.isfinite(info.center)) and np.isfinite(info.halfsize) and info.halfsize > 0):
            raise XSectionError(f"COPC file {name}: an octree cube of centre {list(info.center)}, "
                                f"half size {info.halfsize}")
        for e in nodes:
            if e.offset + e.byte_size > size or e.byte_size <= 0 or e.offset < self.layout.offset:
                raise XSectionError(f"COPC file {name}: octree node {e.key} points outside the file")
            k = e.key
            if not (0 <= k.level <= 30 and all(0 <= c < (1 << k.level) for c in (k.x, k.y, k.z))):
                raise XSectionError(f"COPC file {name}: an octree node key {k} outside the octree")
        self._nodes = nodes
        counts = np.array([e.point_count for e in nodes], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        lo = np.empty((len(nodes), 3))
        hi = np.empty((len(nodes), 3))
        root_min = info.center - info.halfsize
        for i, e in enumerate(nodes):
            side = 2.0 * info.halfsize / (2 ** e.key.level)
            k = np.array([e.key.x, e.key.y, e.key.z], dtype=np.float64)
            lo[i] = root_min + k * side
            hi[i] = root_min + (k + 1) * side
        pad = np.asarray(self.header.scales, float)  # points may sit on a voxel face
        self._node_lo, self._node_hi = lo - pad, hi + pad

    @property
    def nodes(self):
        return len(self._nodes)

    def _count(self):
        return int(self._starts[-1])

    def _bounds(self):
        return _header_bounds(self.layout)

    def _decompress(self, ids: Sequence[int]):
        """Points of the nodes ``ids`` (sorted by offset), in that order: runs of nodes adjacent
        in the file decoded together (checked and bounded, see :class:`LazDecoder`)."""
        parts = []
        for i in ids:
            e = self._nodes[i]
            self.bytes_read += e.byte_size
            if parts and parts[-1][0] + parts[-1][1] == e.offset:
                parts[-1][1] += e.byte_size
                parts[-1][2].append((e.byte_size, e.point_count))
            else:
                parts.append([e.offset, e.byte_size, [(e.byte_size, e.point_count)]])
        recs = [self._decoder.decode(off, chunks) for off, _, chunks in parts]
        rec = recs[0] if len(recs) == 1 else np.concatenate(recs)
        return laspy.PackedPointRecord(rec, self.header.point_format)

    def _batches(self, ids: Sequence[int], max_points: int = BLOCK):
        batch, n = [], 0
        for i in ids:
            c = int(self._nodes[i].point_count)
            if batch and n + c > max_points:
                yield batch
                batch, n = [], 0
            batch.append(i)
            n += c
        if batch:
            yield batch

    def _blocks(self, start=0, stop=None, attrs=()):
        total = self.count
        stop = total if stop is None else min(int(stop), total)
        if start >= stop:
            return
        first = int(np.searchsorted(self._starts, start, side="right") - 1)
        last = int(np.searchsorted(self._starts, stop, side="left"))
        for batch in self._batches(range(first, last)):
            rec = self._decompress(batch)
            b0 = int(self._starts[batch[0]])
            lo, hi = max(start, b0) - b0, min(stop, b0 + len(rec)) - b0
            if hi <= lo:
                continue
            sub = rec[lo:hi]
            yield b0 + lo, self._xyz_of(sub), self._attrs_of(sub, attrs)

    def nodes_for(self, window: SlabWindow) -> np.ndarray:
        """Ids of the octree nodes whose bounds meet the slab window."""
        lw = window.in_local(self.shift)
        return np.flatnonzero(lw.touches(self._node_lo - self.shift, self._node_hi - self.shift))

    def select(self, window: SlabWindow, progress=None) -> Slab:
        """The slab query, decompressing only the nodes the slab touches."""
        lw = window.in_local(self.shift)
        ids = self.nodes_for(window)
        total = int(sum(self._nodes[i].point_count for i in ids))

        def blocks():
            for batch in self._batches(ids.tolist()):
                rec = self._decompress(batch)
                loc = self._local(self._xyz_of(rec))
                # node-ordered points -> global positions
                gidx = np.concatenate([np.arange(self._starts[i], self._starts[i + 1]) for i in batch])
                yield gidx, loc

        def part(gidx, loc):
            idx, u, v, d, bad = lw.block(0, loc)
            return gidx[idx], u, v, d, bad

        return lw.assemble(scan_blocks(blocks(), part, total, progress), self.count)


def open_las(path: str):
    """A ``.las``/``.laz`` file: a :class:`CopcSource` when it is COPC, else a :class:`LasSource`
    (the header validated first, :func:`read_layout`)."""
    layout = read_layout(path)
    return CopcSource(path, layout) if is_copc(path) else LasSource(path, layout)


# -- writers ---------------------------------------------------------------------------
def _header(point_format: int, scales, offsets, version="1.4"):
    h = laspy.LasHeader(point_format=point_format, version=version)
    h.scales = np.asarray(scales, dtype=np.float64)
    h.offsets = np.asarray(offsets, dtype=np.float64)
    return h


def _quantize(xyz, h):
    q = np.round((np.asarray(xyz, dtype=np.float64) - h.offsets) / h.scales)
    if np.any(np.abs(q) > 2 ** 31 - 1):
        raise XSectionError("coordinates do not fit LAS int32 with this scale/offset")
    return q.astype(np.int32)


def write_las(path: str, blocks: Iterable, scale=0.001, offset=None, rgb: bool = False,
              intensity: bool = False, compress: Optional[bool] = None) -> int:
    """Write LAS/LAZ 1.2 (point format 0, or 2 with ``rgb``) from ``blocks`` of
    ``(xyz float64 file coords, {"rgb": …, "intensity": …})``, one block at a
    time.  Compressed when ``compress`` or the name ends in .laz.  ``offset``
    defaults to the first block's minimum rounded down to 100 m.  Returns the
    point count."""
    if compress is None:
        compress = path.lower().endswith(".laz")
    blocks = iter(blocks)
    first = next(blocks, None)
    if offset is None:
        offset = (np.floor(np.asarray(first[0], float).min(axis=0) / 100.0) * 100.0
                  if first is not None and len(first[0]) else np.zeros(3))
    import itertools
    blocks = itertools.chain([first] if first is not None else [], blocks)
    pf = 2 if rgb else 0
    h = _header(pf, [scale] * 3 if np.isscalar(scale) else scale, offset, version="1.2")
    n = 0
    tmp = path + ".partial"
    try:
        with laspy.open(tmp, mode="w", header=h, do_compress=compress,
                        laz_backend=laspy.LazBackend.LazrsParallel if compress else None) as w:
            for xyz, attrs in blocks:
                xyz = np.asarray(xyz, dtype=np.float64)
                rec = laspy.ScaleAwarePointRecord.zeros(len(xyz), header=h)
                q = _quantize(xyz, h)
                rec.X, rec.Y, rec.Z = q[:, 0], q[:, 1], q[:, 2]
                if rgb and "rgb" in attrs:
                    c = np.asarray(attrs["rgb"]).astype(np.uint16)
                    rec.red, rec.green, rec.blue = c[:, 0] * 257, c[:, 1] * 257, c[:, 2] * 257
                if intensity and "intensity" in attrs:
                    rec.intensity = np.clip(np.asarray(attrs["intensity"]), 0, 65535).astype(np.uint16)
                w.write_points(rec)
                n += len(xyz)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return n


def _copc_info_bytes(center, halfsize, spacing, root_off, root_size):
    return struct.pack("<5d2Q2d", *center, halfsize, spacing, root_off, root_size, 0.0, 0.0) + b"\0" * 88


def write_copc(path: str, xyz, rgb=None, intensity=None, scale=0.001, offset=None,
               node_points: int = 20000, max_depth: int = 8, seed: int = 0,
               hierarchy: bool = True) -> dict:
    """Write a small COPC file (LAS 1.4, point format 6/7, one LAZ chunk per octree node).

    Levels of detail: each node keeps at most ``node_points`` randomly chosen
    points of its voxel and passes the rest to its children (down to
    ``max_depth``).  ``hierarchy=False`` leaves the hierarchy out (a broken
    file, for tests).  Returns a summary (nodes, depth, counts).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    if offset is None:
        offset = np.floor(lo)
    center = (lo + hi) / 2.0
    halfsize = float(np.max(hi - lo)) / 2.0 * 1.001 + 1e-6
    pf = 7 if rgb is not None else 6
    h = _header(pf, [scale] * 3, offset)
    rec = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    q = _quantize(xyz, h)
    rec.X, rec.Y, rec.Z = q[:, 0], q[:, 1], q[:, 2]
    if rgb is not None:
        c = np.asarray(rgb).astype(np.uint16) * 257
        rec.red, rec.green, rec.blue = c[:, 0], c[:, 1], c[:, 2]
    if intensity is not None:
        rec.intensity = np.clip(np.asarray(intensity), 0, 65535).astype(np.uint16)
    # level-of-detail assignment
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    root_min = center - halfsize
    level = np.full(n, -1, dtype=np.int64)
    remaining = order
    for lev in range(max_depth + 1):
        if len(remaining) == 0:
            break
        side = 2 * halfsize / 2 ** lev
        k = np.clip(np.floor((xyz[remaining] - root_min) / side), 0, 2 ** lev - 1).astype(np.int64)
        key = (k[:, 0] * (2 ** lev) + k[:, 1]) * (2 ** lev) + k[:, 2]
        srt = np.argsort(key, kind="stable")
        ks = key[srt]
        first = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
        rank = np.arange(len(ks)) - np.repeat(first, np.diff(np.r_[first, len(ks)]))
        keep = rank < node_points if lev < max_depth else np.ones(len(ks), bool)
        level[remaining[srt[keep]]] = lev
        remaining = remaining[srt[~keep]]
    nodes = {}
    for lev in range(max_depth + 1):
        sel = np.flatnonzero(level == lev)
        if len(sel) == 0:
            continue
        side = 2 * halfsize / 2 ** lev
        k = np.clip(np.floor((xyz[sel] - root_min) / side), 0, 2 ** lev - 1).astype(np.int64)
        uk, inv = np.unique(k, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        grp = np.argsort(inv, kind="stable")
        cuts = np.r_[0, np.cumsum(np.bincount(inv, minlength=len(uk)))]
        for j, kk in enumerate(uk):
            nodes[(lev, int(kk[0]), int(kk[1]), int(kk[2]))] = sel[grp[cuts[j]:cuts[j + 1]]]
    # every ancestor of a node must be in the hierarchy (with 0 points if it has none)
    for key in list(nodes):
        lev, x, y, z = key
        while lev > 0:
            lev, x, y, z = lev - 1, x >> 1, y >> 1, z >> 1
            nodes.setdefault((lev, x, y, z), np.zeros(0, np.int64))
    vlr = lazrs.LazVlr.new_for_compression(pf, 0, True)
    h.vlrs.append(laspy.VLR("copc", 1, "copc info", _copc_info_bytes(center, halfsize, 1.0, 0, 0)))
    h.vlrs.append(laspy.vlrs.known.LasZipVlr(vlr.record_data()))
    h.point_count = n
    h.mins, h.maxs = lo, hi
    tmp = path + ".partial"
    entries = []
    with open(tmp, "w+b") as f:
        h.are_points_compressed = True
        h.write_to(f)
        comp = lazrs.LasZipCompressor(f, vlr)
        comp.reserve_offset_to_chunk_table()  # the 8 bytes before the first chunk
        for key in sorted(nodes):
            ids = nodes[key]
            if len(ids) == 0:
                entries.append((key, 0, 0, 0))
                continue
            f.flush()
            start = f.tell()
            comp.compress_many(np.frombuffer(rec.array[ids].tobytes(), np.uint8))
            comp.finish_current_chunk()
            f.flush()
            entries.append((key, start, f.tell() - start, len(ids)))
        comp.done()
        f.flush()
        f.seek(0, io.SEEK_END)
        evlr_start = f.tell()
        data = b"".join(struct.pack("<4iQii", *key, off, size, cnt) for key, off, size, cnt in entries)
        if hierarchy:
            f.write(struct.pack("<H16sHQ32s", 0, b"copc", 1000, len(data), b"EPT hierarchy"))
            root_off = f.tell()
            f.write(data)
            h.start_of_first_evlr, h.number_of_evlrs = evlr_start, 1
        else:
            root_off, data = 0, b""
        spacing = 2 * halfsize / max(1.0, np.sqrt(node_points))
        h.vlrs[0] = laspy.VLR("copc", 1, "copc info", _copc_info_bytes(center, halfsize, spacing,
                                                                      root_off, len(data)))
        f.seek(0)
        h.write_to(f, ensure_same_size=True)
    os.replace(tmp, path)
    return {"nodes": sum(1 for e in entries if e[3] > 0), "entries": len(entries),
            "depth": max(k[0] for k in nodes), "points": n}
