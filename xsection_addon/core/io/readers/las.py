"""LAS, LAZ and COPC, through laspy (LAZ with the lazrs backend).

* **LAS/LAZ** (:class:`LasSource`) is streamed in blocks of points: file
  coordinates are the stored integers × scale + offset, computed in float64
  exactly as the LAS specification says, before the float64 global shift is
  subtracted.  The shift comes from the header's bounding box.  A LAZ file is
  decompressed block by block (lazrs, both cores); memory stays bounded
  whatever the file size.  Files of 50 M points or more are indexed once
  (:mod:`xsection_addon.core.io.index`) so later sections read only what they need.
* **COPC** (:class:`CopcSource`, a ``.laz``/``.copc.laz`` whose first VLR is
  the COPC info VLR) is already an octree of independently compressed LAZ
  chunks: a slab query walks the hierarchy, keeps the nodes whose voxel
  intersects the slab (exactly, for any plane) and decompresses only those.

Attributes: ``rgb`` (uint8; 16-bit LAS colours are scaled down when the
first block holds values above 255), ``intensity`` and ``classification``
(float32), and extra-bytes dimensions by their lower-cased names.

:func:`write_las` and :func:`write_copc` write files block by block for the
benchmarks and tests; the COPC writer builds a level-of-detail octree with
one LAZ chunk per node (point format 6/7, LAS 1.4).
"""
from __future__ import annotations

import io
import os
import struct
from typing import Dict, Iterable, Optional, Sequence, Tuple

import numpy as np

from ...errors import XSectionError
from ...section.slab import Slab, SlabWindow, scan_blocks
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
        for d in point_format.extra_dimension_names:
            key = d.lower()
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


class LasSource(_LasAttributes, StreamSource):
    """A LAS or LAZ file, read block by block."""

    def __init__(self, path: str):
        super().__init__(path)
        name = os.path.basename(path)
        try:
            with laspy.open(path) as r:
                self.header = r.header
        except _LAS_ERRORS as exc:
            raise XSectionError(f"malformed LAS/LAZ header in {name}: {_first_line(exc)}")
        h = self.header
        self.format = "laz" if h.are_points_compressed else "las"
        if h.point_count < 0:  # pragma: no cover - laspy validates
            raise XSectionError(f"malformed LAS header in {name}: negative point count")
        if not np.all(np.isfinite(h.scales)) or np.any(np.asarray(h.scales) == 0):
            raise XSectionError(f"malformed LAS header in {name}: scale factors {list(h.scales)}")
        if not h.are_points_compressed:
            need = h.offset_to_point_data + h.point_count * h.point_format.size
            have = os.path.getsize(path)
            if have < need:
                found = max(0, (have - h.offset_to_point_data) // h.point_format.size)
                raise XSectionError(f"truncated LAS: the header declares {h.point_count} points "
                                    f"but the data ends after {found}")
        self._init_attributes(h.point_format)

    def _count(self):
        return int(self.header.point_count)

    def _bounds(self):
        h = self.header
        lo, hi = np.asarray(h.mins, float), np.asarray(h.maxs, float)
        if self.count and np.all(lo == 0) and np.all(hi == 0):
            return None  # writers that leave the bounds empty
        return lo, hi

    def _blocks(self, start=0, stop=None, attrs=()):
        n = self.count
        stop = n if stop is None else min(int(stop), n)
        pos = int(start)
        if pos >= stop:
            return
        name = os.path.basename(self.path)
        # LAZ decodes damaged chunks into garbage without complaint: points outside the
        # header's bounding box are the tell-tale (not checked for LAS, whose data is raw)
        check = self._bounds() if self.format == "laz" else None
        try:
            with laspy.open(self.path) as r:
                if pos:
                    r.seek(pos)
                while pos < stop:
                    want = min(BLOCK, stop - pos)
                    try:
                        rec = r.read_points(want)
                    except _LAS_ERRORS as exc:
                        raise XSectionError(f"corrupt {self.format.upper()} data in {name} in the block "
                                            f"of points {pos}..{pos + want}: {_first_line(exc)}")
                    if len(rec) == 0:
                        raise XSectionError(f"truncated {self.format.upper()}: the header declares {n} "
                                            f"points but the data ends after {pos}")
                    xyz = self._xyz_of(rec)
                    if check is not None:
                        self._check_bounds(xyz, pos, check)
                    yield pos, xyz, self._attrs_of(rec, attrs)
                    pos += len(rec)
        except _LAS_ERRORS as exc:
            raise XSectionError(f"corrupt {self.format.upper()} data in {name}: {_first_line(exc)}")

    def _check_bounds(self, xyz, pos, bounds):
        lo, hi = bounds
        tol = 1.5 * np.abs(np.asarray(self.header.scales, float)) + 1e-9 * np.maximum(np.abs(lo), np.abs(hi))
        if len(xyz) and (np.any(xyz.min(axis=0) < lo - tol) or np.any(xyz.max(axis=0) > hi + tol)):
            raise XSectionError(f"corrupt LAZ data in {os.path.basename(self.path)}: points "
                                f"{pos}..{pos + len(xyz)} decode outside the header's bounding box "
                                f"(a damaged chunk)")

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


# -- COPC ---------------------------------------------------------------------------
class CopcSource(_LasAttributes, StreamSource):
    """A COPC file: slab queries decompress only the octree nodes the slab touches."""

    format = "copc"
    indexable = False  # it is an index already

    def __init__(self, path: str):
        super().__init__(path)
        self.bytes_read = 0
        name = os.path.basename(path)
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
        self._load_hierarchy()
        self._init_attributes(self.header.point_format)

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
        for e in nodes:
            if e.offset + e.byte_size > size or e.byte_size <= 0:
                raise XSectionError(f"COPC file {name}: octree node {e.key} points outside the file")
        self._nodes = nodes
        counts = np.array([e.point_count for e in nodes], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        info = r.copc_info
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
        h = self.header
        return np.asarray(h.mins, float), np.asarray(h.maxs, float)

    def _decompress(self, ids: Sequence[int]):
        """Points of the nodes ``ids`` (sorted by offset), in that order."""
        nodes = []
        for i in ids:
            e = self._nodes[i]
            nd = laspy.copc.OctreeNode()
            nd.key, nd.offset, nd.byte_size, nd.point_count = e.key, e.offset, e.byte_size, e.point_count
            nodes.append(nd)
            self.bytes_read += e.byte_size
        try:
            return self._reader._fetch_and_decompress_points_of_nodes(nodes)
        except _LAS_ERRORS as exc:
            raise XSectionError(f"corrupt COPC data in {os.path.basename(self.path)} (octree nodes "
                                f"{[str(self._nodes[i].key) for i in ids[:3]]}…): {_first_line(exc)}")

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
    """A ``.las``/``.laz`` file: a :class:`CopcSource` when it is COPC, else a :class:`LasSource`."""
    return CopcSource(path) if is_copc(path) else LasSource(path)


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
