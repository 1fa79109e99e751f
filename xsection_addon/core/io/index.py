"""Spatial index for clouds bigger than memory: a ``.xsidx`` file, built once, read per slab.

Layout (little endian; see ``docs/bigdata.md``)::

    header   64 bytes: b"XSIDX001", table offset/count, page-table offset/count,
             metadata offset/length (uint64 each)
    pages    per page (a run of consecutive cells): float32 local x y z of its
             points (n × 12 bytes), then each stored attribute (rgb n × 3 uint8,
             intensity n × float32, normal n × 3 float32), then, for an index of another file, each
             point's position in that file (n × int64)
    tables   cells: key, first point, point count, page, and the cell's exact
             float32 bounds (min, max) of its points; pages: first point, count,
             byte offset of every block
    metadata JSON: shift (float64), cell size, grid origin, attributes, the
             source file's path/size/mtime, counts

Points are grouped into the cells of a regular 3-D grid (edges proportional to
the cloud's extent, so a flat site gets flat cells) and stored cell after cell
in Morton (Z-order) order; coordinates are float32 *local* coordinates with the
float64 ``shift`` kept in the metadata, as everywhere in xsection.

A slab query (:meth:`IndexedSource.select`, the index's answer to the
:class:`~xsection_addon.core.section.slab.SlabWindow` query) computes, for every cell, the
signed-distance interval of its bounding box — exact for any plane, axis or
oblique — and reads only the cells that intersect the slab, with two threads.
Bytes read are counted in :attr:`IndexedSource.bytes_read`.

Building is out of core with bounded memory: a sample fixes the cell size and
splits the Morton key range into partitions of about :data:`PARTITION_BYTES`;
one pass over the source spills every point to its partition's temporary file;
each partition is then sorted by key in memory and written as one page.  The
source is read twice (sample + spill; formats with random access sample
without a full pass) and the temporary files take about the size of the index.

The cache (:func:`cached_index`): the index of ``site.laz`` lives in the cache
directory (``--cache DIR``, else ``$XSECTION_CACHE``, else
``$XDG_CACHE_HOME/xsection`` or ``~/.cache/xsection``) under a name made of the
file's name and a hash of its absolute path; it records the source's size and
mtime and is rebuilt when either changes; a damaged one is never trusted
(:class:`DamagedIndex`: reported, removed, rebuilt or the source read).
:func:`auto_index` is the policy streamed sources use: ``$XSECTION_INDEX`` =
``auto`` (default: index E57/text files of at least
``$XSECTION_INDEX_MIN_POINTS`` = 50 M points; LAS/LAZ learn
:class:`ChunkBounds` in the same pass as a section instead), ``always`` or
``never``.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import struct
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, List, Optional, Sequence

import numpy as np

from ..cloud import CHUNK, BlockSource, CloudSource, PointCloud
from ..errors import XSectionError
from ..section.slab import Slab, SlabWindow

log = logging.getLogger("xsection")

EXT = "xsidx"
MAGIC = b"XSIDX001"
VERSION = 1
HEADER = struct.Struct("<8s6Q")
HEADER_SIZE = 64
#: target points per (non-empty) cell
TARGET_CELL_POINTS = 1 << 18
#: bytes of spilled records per partition (one partition is sorted in memory)
PARTITION_BYTES = 384 << 20
#: points sampled to choose the cell size and the partitions
SAMPLE_POINTS = 1 << 20
#: cells read together in one request (points)
READ_RUN_POINTS = 1 << 21
#: files with at least this many points are indexed automatically (policy "auto")
AUTO_MIN_POINTS = 50_000_000
#: attributes an index keeps when the source has them: name -> (dtype, width)
ATTRIBUTES = {"rgb": ("u1", 3), "intensity": ("<f4", 1), "normal": ("<f4", 3)}
_BITS = 21
_OFF = 1 << 20

CELL_DTYPE = np.dtype([("key", "<i8"), ("start", "<i8"), ("count", "<i8"), ("page", "<i8"),
                       ("lo", "<f4", (3,)), ("hi", "<f4", (3,))])

ProgressFn = Optional[Callable[[float, str], None]]


# -- Morton keys ---------------------------------------------------------------------
def _part1by2(a: np.ndarray) -> np.ndarray:
    x = a.astype(np.uint64) & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def morton(ijk: np.ndarray) -> np.ndarray:
    """63-bit Morton keys of (n, 3) non-negative cell coordinates (< 2**21)."""
    k = _part1by2(ijk[:, 0]) | (_part1by2(ijk[:, 1]) << np.uint64(1)) | (_part1by2(ijk[:, 2]) << np.uint64(2))
    return k.astype(np.int64)


class Grid:
    """Cell coordinates of local points: ``floor((p - origin) / cell)``, clamped."""

    def __init__(self, origin, cell):
        self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
        self.cell = np.asarray(cell, dtype=np.float64).reshape(3)

    def keys(self, local: np.ndarray) -> np.ndarray:
        ijk = np.floor((np.asarray(local, dtype=np.float64) - self.origin) / self.cell)
        ijk = np.nan_to_num(ijk, nan=0.0, posinf=0.0, neginf=0.0)
        ijk = np.clip(ijk + _OFF, 0, (1 << _BITS) - 1).astype(np.int64)
        return morton(ijk)

    def to_dict(self):
        return {"origin": self.origin.tolist(), "cell": self.cell.tolist()}


def choose_grid(sample_local: np.ndarray, total: int, target: int = TARGET_CELL_POINTS) -> Grid:
    """Cells with edges proportional to the sample's extent, as fine as possible
    while a non-empty cell holds about ``target`` points on average."""
    s = np.asarray(sample_local, dtype=np.float64)
    s = s[np.isfinite(s).all(axis=1)]
    if len(s) == 0:
        return Grid(np.zeros(3), np.ones(3))
    lo, hi = s.min(axis=0), s.max(axis=0)
    ext = np.maximum(hi - lo, 1e-3)
    # keep cells from getting more than 64:1 elongated on very flat or thin clouds
    ext = np.maximum(ext, ext.max() / 64.0)
    best = Grid(lo, ext * 1.000001)
    g = 1
    while g <= (1 << 16):
        grid = Grid(lo, ext / g)
        cells = len(np.unique(grid.keys(s)))
        if total / cells < target or len(s) / cells < 8:
            break
        best = grid
        g *= 2
    return best


# -- building ----------------------------------------------------------------------
def file_signature(path: str) -> dict:
    st = os.stat(path)
    return {"path": os.path.abspath(path), "size": int(st.st_size), "mtime_ns": int(st.st_mtime_ns)}


def _make_dirs(folder: str) -> List[str]:
    """Create ``folder`` and its missing parents (an OSError as ``os.makedirs``); the folders
    made, deepest first, so a build that fails leaves none behind."""
    made = []
    p = folder
    while not os.path.isdir(p):
        made.append(p)
        p = os.path.dirname(p)
    try:
        for d in reversed(made):
            os.mkdir(d)
    except BaseException:
        _remove_dirs(made)
        raise
    return made


def _remove_dirs(made: List[str]) -> None:
    for d in made:  # deepest first; one that is not empty (someone else's) stays
        try:
            os.rmdir(d)
        except OSError:
            pass


def build_index(src, out_path: str, grid: Optional[Grid] = None, attributes: Optional[Sequence[str]] = None,
                keep_order: bool = False, progress: ProgressFn = None, source_info: Optional[dict] = None,
                blocks=None, count: Optional[int] = None, shift=None, sample=None) -> str:
    """Write the ``.xsidx`` index of ``src`` (a :class:`CloudSource`) to ``out_path``.

    ``attributes``: which of :data:`ATTRIBUTES` to keep (default: those the
    source has).  ``keep_order``: also store every point's position in the
    source, so slab queries can answer with the source's own indices (the
    cache does this).  Instead of a source, a generator can be given as
    ``blocks`` (``(start, local float64 (n,3), attrs)``, in order) with
    ``count``, ``shift`` and ``sample`` (local points) — how the benchmarks
    write a billion synthetic points without ever holding them.
    """
    say = progress or (lambda f, m: None)
    t0 = time.perf_counter()
    if blocks is None:
        count = src.count
        shift = src.shift
        have = set(src.attribute_names())
        attributes = [a for a in (ATTRIBUTES if attributes is None else attributes) if a in have]
        say(0.0, "sampling")
        sample = src.sample_local(SAMPLE_POINTS)
        blocks = src.local_blocks_with(attributes)
    else:
        attributes = list(attributes or ())
    shift = np.asarray(shift, dtype=np.float64).reshape(3)
    if grid is None:
        grid = choose_grid(sample, count)
    # record layout of the spill files
    fields = [("key", "<i8"), ("xyz", "<f4", (3,))]
    for a in attributes:
        dt, w = ATTRIBUTES[a]
        fields.append((a, dt, (w,)) if w > 1 else (a, dt))
    if keep_order:
        fields.append(("orig", "<i8"))
    rec = np.dtype(fields)
    nparts = max(1, int(np.ceil(count * rec.itemsize / PARTITION_BYTES)))
    skeys = np.sort(grid.keys(sample)) if len(sample) else np.zeros(1, np.int64)
    bounds = np.unique(skeys[(np.arange(1, nparts) * len(skeys)) // nparts]) if nparts > 1 else np.zeros(0, np.int64)
    nparts = len(bounds) + 1
    out_path = os.path.abspath(out_path)
    made = _make_dirs(os.path.dirname(out_path))
    try:
        tmp_dir = tempfile.mkdtemp(prefix=".xsidx-", dir=os.path.dirname(out_path))
    except BaseException:
        _remove_dirs(made)
        raise
    # written inside the temporary folder (a short name: any legal out_path works), then
    # renamed into place in one step
    partial = os.path.join(tmp_dir, "index.partial")
    done = False
    try:
        files = [open(os.path.join(tmp_dir, f"p{i:05d}.bin"), "wb", buffering=1 << 20) for i in range(nparts)]
        seen = 0
        nonfinite = 0
        try:
            for st, loc, attrs in blocks:
                # float32 local coordinates, as a loaded cloud keeps them: a point beyond
                # float32's range is dropped as non-finite there too (never an index whose
                # cells have infinite bounds)
                with np.errstate(over="ignore", invalid="ignore"):
                    loc32 = np.asarray(loc, dtype=np.float32)
                fin = np.isfinite(loc32).all(axis=1)
                if not fin.all():
                    nonfinite += int(len(fin) - fin.sum())
                r = np.empty(int(fin.sum()), dtype=rec)
                r["key"] = grid.keys(loc[fin])
                r["xyz"] = loc32[fin]
                for a in attributes:
                    r[a] = np.asarray(attrs[a])[fin]
                if keep_order:
                    r["orig"] = np.arange(st, st + len(loc), dtype=np.int64)[fin]
                pid = np.searchsorted(bounds, r["key"], side="right")
                order = np.argsort(pid, kind="stable")
                r = r[order]
                cuts = np.searchsorted(pid[order], np.arange(nparts + 1))
                for p in range(nparts):
                    if cuts[p + 1] > cuts[p]:
                        r[cuts[p]:cuts[p + 1]].tofile(files[p])
                seen += len(loc)
                say(0.05 + 0.55 * min(1.0, seen / max(count, 1)), "indexing: spilling")
        finally:
            for f in files:
                f.close()
        cells: List[np.ndarray] = []
        pages = []
        start = 0
        with open(partial, "wb") as out:
            out.write(b"\0" * HEADER_SIZE)
            for p in range(nparts):
                path = os.path.join(tmp_dir, f"p{p:05d}.bin")
                r = np.fromfile(path, dtype=rec)
                os.remove(path)
                if len(r) == 0:
                    continue
                r = r[np.argsort(r["key"], kind="stable")]
                keys = r["key"]
                cut = np.flatnonzero(np.diff(keys)) + 1
                first = np.concatenate([[0], cut])
                xyz = np.ascontiguousarray(r["xyz"])
                c = np.empty(len(first), dtype=CELL_DTYPE)
                c["key"] = keys[first]
                c["start"] = start + first
                c["count"] = np.diff(np.concatenate([first, [len(r)]]))
                c["page"] = len(pages)
                c["lo"] = np.minimum.reduceat(xyz, first, axis=0)
                c["hi"] = np.maximum.reduceat(xyz, first, axis=0)
                cells.append(c)
                page = {"start": int(start), "count": int(len(r)), "blocks": {}}
                page["blocks"]["xyz"] = out.tell()
                out.write(xyz.tobytes())
                for a in attributes:
                    page["blocks"][a] = out.tell()
                    out.write(np.ascontiguousarray(r[a]).tobytes())
                if keep_order:
                    page["blocks"]["orig"] = out.tell()
                    out.write(np.ascontiguousarray(r["orig"]).tobytes())
                pages.append(page)
                start += len(r)
                del r, xyz
                say(0.6 + 0.4 * (p + 1) / nparts, "indexing: sorting")
            table = np.concatenate(cells) if cells else np.zeros(0, CELL_DTYPE)
            table_off = out.tell()
            out.write(table.tobytes())
            blocks_names = ["xyz"] + list(attributes) + (["orig"] if keep_order else [])
            ptab = np.array([[pg["start"], pg["count"]] + [pg["blocks"][b] for b in blocks_names]
                             for pg in pages], dtype="<i8").reshape(len(pages), 2 + len(blocks_names))
            ptab_off = out.tell()
            out.write(ptab.tobytes())
            meta = {
                "format": "xsection-index", "version": VERSION, "count": int(start),
                "nonfinite_dropped": int(nonfinite), "shift": shift.tolist(), "grid": grid.to_dict(),
                "attributes": [{"name": a, "dtype": ATTRIBUTES[a][0], "width": ATTRIBUTES[a][1]}
                               for a in attributes],
                "blocks": blocks_names, "source_order": bool(keep_order),
                "cells": int(len(table)), "pages": int(len(pages)),
                "source": source_info or {}, "build_seconds": round(time.perf_counter() - t0, 3),
                "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
            mbytes = json.dumps(meta, indent=1).encode("utf-8")
            meta_off = out.tell()
            out.write(mbytes)
            out.seek(0)
            out.write(HEADER.pack(MAGIC, table_off, len(table), ptab_off, len(pages), meta_off, len(mbytes)))
        try:                      # never put in place an index that its reader refuses
            IndexedSource(partial)
        except XSectionError as exc:
            raise XSectionError(f"cannot index {os.path.basename(getattr(src, 'path', '') or out_path)}: "
                                f"the index built does not read back ({exc})")
        os.replace(partial, out_path)
        done = True
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        if not done:
            _remove_dirs(made)
    say(1.0, "indexed")
    return out_path


# -- reading -----------------------------------------------------------------------
class DamagedIndex(XSectionError):
    """An ``.xsidx`` whose structure or data does not add up: never trusted (a cached one is
    rebuilt from its source, a given one is a one-line error)."""


class IndexedSource(BlockSource):
    """A ``.xsidx`` file as a source that answers slab queries from the cells they touch."""

    format = "xsidx"

    def __init__(self, path: str):
        super().__init__(path)
        self.bytes_read = 0
        self._lock = threading.Lock()
        try:
            self._fd = os.open(path, os.O_RDONLY)
        except OSError as exc:
            raise XSectionError(f"cannot read {os.path.basename(path)}: {exc.strerror}")
        try:
            self._open()
        except Exception:
            # closed here, and forgotten: the half-built source's __del__ still runs, and a
            # second close would close whatever file has since been given the same number
            fd, self._fd = self._fd, -1
            os.close(fd)
            raise

    def _damaged(self, what: str) -> DamagedIndex:
        return DamagedIndex(f"damaged xsection index {os.path.basename(self.path)}: {what} "
                            f"(delete it and index again)")

    def _open(self) -> None:
        """Read and check the header, the metadata and both tables against the file's size
        and each other, before anything is trusted (see :class:`DamagedIndex`)."""
        name = os.path.basename(self.path)
        size = os.fstat(self._fd).st_size
        head = os.pread(self._fd, HEADER_SIZE, 0)
        if len(head) < HEADER.size or head[:8] != MAGIC:
            raise XSectionError(f"{name} is not an xsection index (bad magic)")
        _, toff, tcount, poff, pcount, moff, mlen = HEADER.unpack(head[:HEADER.size])
        if toff == 0 or moff == 0:
            raise XSectionError(f"truncated xsection index {name} (an interrupted build?): "
                                f"delete it and index again")
        for what, off, n in (("cell table", toff, tcount * CELL_DTYPE.itemsize), ("metadata", moff, mlen)):
            if off < HEADER_SIZE or n > size or off + n > size:
                raise XSectionError(f"truncated xsection index {name} (its {what} lies past the end "
                                    f"of the file): delete it and index again")
        if mlen > (64 << 20):
            raise self._damaged(f"{mlen} bytes of metadata")
        try:
            meta = json.loads(os.pread(self._fd, mlen, moff).decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise XSectionError(f"corrupt metadata in {name}: {exc}")
        self.meta = meta = self._check_meta(meta, tcount, pcount)
        nb = len(meta["blocks"])
        if poff < HEADER_SIZE or pcount * (2 + nb) * 8 > size or poff + pcount * (2 + nb) * 8 > size:
            raise self._damaged("the page table lies past the end of the file")
        self.cells = np.frombuffer(os.pread(self._fd, tcount * CELL_DTYPE.itemsize, toff), dtype=CELL_DTYPE)
        self.pages = np.frombuffer(os.pread(self._fd, pcount * (2 + nb) * 8, poff),
                                   dtype="<i8").reshape(pcount, 2 + nb)
        self._shift = np.asarray(meta["shift"], dtype=np.float64)
        self._attrs = {a["name"]: (np.dtype(a["dtype"]), int(a["width"])) for a in meta["attributes"]}
        self._block_col = {b: 2 + i for i, b in enumerate(meta["blocks"])}
        self._check_tables(min(toff, poff, moff))
        self._cols = None
        self._nonfinite = int(meta["nonfinite_dropped"])
        src = meta.get("source") or {}
        self._source_count = src.get("count") if isinstance(src.get("count"), int) else None

    def _check_meta(self, meta, tcount: int, pcount: int) -> dict:
        def num(x):
            return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)
        if not isinstance(meta, dict):
            raise self._damaged("its metadata is not an object")
        want = {"version": int, "count": int, "nonfinite_dropped": int, "shift": list, "attributes": list,
                "blocks": list, "source_order": bool, "cells": int, "pages": int}
        for k, t in want.items():
            if not isinstance(meta.get(k), t) or (t is int and isinstance(meta.get(k), bool)):
                raise self._damaged(f"metadata '{k}' is {meta.get(k)!r}")
        if meta["version"] != VERSION:
            raise XSectionError(f"{os.path.basename(self.path)} is an xsection index of version "
                                f"{meta['version']}, this xsection reads version {VERSION}: index again")
        if meta["count"] < 0 or meta["nonfinite_dropped"] < 0 or meta["cells"] != tcount or meta["pages"] != pcount:
            raise self._damaged(f"counts {meta['count']} points, {meta['cells']} cells, {meta['pages']} pages "
                                f"(the header says {tcount} cells, {pcount} pages)")
        if len(meta["shift"]) != 3 or not all(num(x) for x in meta["shift"]):
            raise self._damaged(f"shift {meta['shift']!r}")
        names = []
        for a in meta["attributes"]:
            if not (isinstance(a, dict) and a.get("name") in ATTRIBUTES
                    and (a.get("dtype"), a.get("width")) == ATTRIBUTES[a["name"]]):
                raise self._damaged(f"attribute {a!r}")
            names.append(a["name"])
        blocks = ["xyz"] + names + (["orig"] if meta["source_order"] else [])
        if meta["blocks"] != blocks or len(set(names)) != len(names):
            raise self._damaged(f"blocks {meta['blocks']!r}")
        if not isinstance(meta.get("source", {}), dict):
            raise self._damaged("metadata 'source'")
        return meta

    def _item(self, name: str) -> int:
        if name == "xyz":
            return 12
        if name == "orig":
            return 8
        dt, w = self._attrs[name]
        return dt.itemsize * w

    def _check_tables(self, data_end: int) -> None:
        """Cells tile the pages, pages tile the points, every block lies inside the file."""
        c, pg, n = self.cells, self.pages, self.count
        npg = len(pg)
        # every point has its xyz (and each stored block) in the point data: a count the data
        # cannot hold is damage, and bounds every sum below far from int64 overflow
        per_point = sum(self._item(b) for b in self._block_col)
        if n * per_point > data_end - HEADER_SIZE:
            raise self._damaged(f"{n} points of {per_point} bytes do not fit in its "
                                f"{max(data_end - HEADER_SIZE, 0)} bytes of point data")
        if npg:
            st, cnt = pg[:, 0], pg[:, 1]
            if (np.any(st < 0) or np.any(st > n) or np.any(cnt < 0) or np.any(cnt > n) or st[0] != 0
                    or np.any(st[1:] != st[:-1] + cnt[:-1]) or int(st[-1] + cnt[-1]) != n):
                raise self._damaged("its page table does not tile its points")
            for b, col in self._block_col.items():
                off = pg[:, col]
                if (np.any(off < HEADER_SIZE) or np.any(off > data_end)
                        or np.any(off + cnt * self._item(b) > data_end)):
                    raise self._damaged(f"a '{b}' block lies outside the point data")
        elif n:
            raise self._damaged(f"{n} points but no pages")
        if len(c):
            cs, cc, cp = c["start"], c["count"], c["page"]
            if (np.any(cs < 0) or np.any(cs > n) or np.any(cc <= 0) or np.any(cc > n) or cs[0] != 0
                    or np.any(cs[1:] != cs[:-1] + cc[:-1]) or int(cs[-1] + cc[-1]) != n
                    or np.any(cp < 0) or np.any(cp >= npg) or np.any(np.diff(cp) < 0)):
                raise self._damaged("its cell table does not tile its points")
            if np.any(cs < pg[cp, 0]) or np.any(cs + cc > pg[cp, 0] + pg[cp, 1]):
                raise self._damaged("a cell lies outside its page")
            lo, hi = c["lo"], c["hi"]
            if not (np.isfinite(lo).all() and np.isfinite(hi).all() and np.all(lo <= hi)):
                raise self._damaged("a cell has no finite bounds")
        elif n:
            raise self._damaged(f"{n} points but no cells")

    def __del__(self):
        fd, self._fd = getattr(self, "_fd", -1), -1
        if fd >= 0:
            try:
                os.close(fd)
            except OSError:
                pass

    def __getstate__(self):  # picklable (Dask workers reopen the file)
        return {"path": self.path}

    def __setstate__(self, state):
        self.__init__(state["path"])

    # -- raw reads --------------------------------------------------------------------
    def _pread(self, nbytes: int, offset: int) -> bytes:
        buf = bytearray(nbytes)
        view = memoryview(buf)
        got = 0
        while got < nbytes:
            n = os.preadv(self._fd, [view[got:]], offset + got)
            if n <= 0:
                raise XSectionError(f"truncated xsection index {os.path.basename(self.path)}: "
                                f"delete it and index again")
            got += n
        with self._lock:
            self.bytes_read += nbytes
        return buf

    def read_block(self, name: str, start: int, count: int) -> np.ndarray:
        """Points ``start .. start+count`` (global order, within one page) of block ``name``."""
        if name not in self._block_col:
            raise KeyError(name)
        pg = int(np.searchsorted(self.pages[:, 0], start, side="right") - 1)
        pstart = int(self.pages[pg, 0])
        if name == "xyz":
            dt, w = np.dtype("<f4"), 3
        elif name == "orig":
            dt, w = np.dtype("<i8"), 1
        else:
            dt, w = self._attrs[name]
        item = dt.itemsize * w
        off = int(self.pages[pg, self._block_col[name]]) + (start - pstart) * item
        arr = np.frombuffer(self._pread(count * item, off), dtype=dt)
        if name == "xyz" and count:
            self._check_xyz(start, arr.reshape(count, 3))
        if name == "orig" and len(arr) and (arr.min() < 0 or (self._source_count is not None
                                                              and arr.max() >= self._source_count)):
            raise self._damaged("a point's position in its source lies outside the source")
        return arr.reshape(count, w) if w > 1 else arr

    def _check_xyz(self, start: int, loc: np.ndarray) -> None:
        """Points ``start ..`` must lie in the bounds of their cells (a damaged block does not)."""
        c = self.cells
        first = int(np.searchsorted(c["start"], start, side="right") - 1)
        last = int(np.searchsorted(c["start"], start + len(loc), side="left"))
        ids = np.arange(first, last)
        cuts = np.maximum(c["start"][ids] - start, 0).astype(np.int64)
        with np.errstate(invalid="ignore"):
            lo = np.minimum.reduceat(loc, cuts, axis=0)
            hi = np.maximum.reduceat(loc, cuts, axis=0)
        if not (np.all(lo >= c["lo"][ids]) and np.all(hi <= c["hi"][ids])):
            raise self._damaged(f"points of cells {ids[:3].tolist()} lie outside their bounds")

    def runs(self, cell_ids: np.ndarray, max_points: int = READ_RUN_POINTS):
        """Group cells (sorted) into runs contiguous in the file, within one page."""
        runs = []
        c = self.cells
        for i in cell_ids.tolist():
            st, n, pg = int(c["start"][i]), int(c["count"][i]), int(c["page"][i])
            if runs and runs[-1][2] == pg and runs[-1][0] + runs[-1][1] == st and runs[-1][1] + n <= max_points:
                runs[-1][1] += n
                runs[-1][3].append(i)
            else:
                runs.append([st, n, pg, [i]])
        return runs

    # -- CloudSource -----------------------------------------------------------------
    @property
    def count(self) -> int:
        return int(self.meta["count"])

    @property
    def shift(self) -> np.ndarray:
        return self._shift

    def attribute_names(self):
        return tuple(self._attrs)

    def _page_ranges(self, size: int = CHUNK):
        for pg in range(len(self.pages)):
            st, n = int(self.pages[pg, 0]), int(self.pages[pg, 1])
            for a in range(0, n, size):
                yield st + a, min(size, n - a)

    def local_blocks(self, start: int = 0, stop: Optional[int] = None):
        for st, n in self._page_ranges():
            yield st, self.read_block("xyz", st, n)

    def chunks(self, size: int = CHUNK):
        for st, n in self._page_ranges(size):
            loc = self.read_block("xyz", st, n).astype(np.float64)
            loc += self._shift
            yield st, loc[:, 0], loc[:, 1], loc[:, 2]

    def _columns(self):
        if self._cols is None:
            xyz = self.local_xyz().astype(np.float64) + self._shift
            self._cols = (xyz[:, 0], xyz[:, 1], xyz[:, 2])
        return self._cols

    def _gather(self, name: str, index) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if len(index) and (index.min() < 0 or index.max() >= self.count):
            raise IndexError("point index out of range")
        order = np.argsort(index, kind="stable")
        srt = index[order]
        cell_of = np.searchsorted(self.cells["start"], srt, side="right") - 1
        out = None
        for run in self.runs(np.unique(cell_of)):
            st, n = run[0], run[1]
            i0, i1 = np.searchsorted(srt, [st, st + n])
            block = self.read_block(name, st, n)
            if out is None:
                out = np.empty((len(index),) + block.shape[1:], dtype=block.dtype)
            out[order[i0:i1]] = block[srt[i0:i1] - st]
        if out is None:
            dt, w = (np.dtype("<f4"), 3) if name == "xyz" else self._attrs[name]
            out = np.zeros((0, w) if w > 1 else 0, dtype=dt)
        return out

    def _gather_local(self, index) -> np.ndarray:
        return np.asarray(self._gather("xyz", index), dtype=np.float32)

    def local_blocks_with(self, attrs: Sequence[str] = ()):
        for st, n in self._page_ranges():
            yield st, self.read_block("xyz", st, n), {a: self.read_block(a, st, n) for a in attrs}

    def attribute(self, name: str, index=None) -> np.ndarray:
        if name not in self._attrs:
            raise KeyError(name)
        if index is None:
            parts = [self.read_block(name, st, n) for st, n in self._page_ranges()]
            arr = np.concatenate(parts) if parts else self._gather(name, [])
        else:
            arr = self._gather(name, index)
        return arr if name == "rgb" else arr.astype(np.float32)

    def load(self) -> PointCloud:
        xyz = self.local_xyz()
        attrs = {a: self.attribute(a) for a in self._attrs}
        return PointCloud(xyz=xyz, shift=self._shift, attributes=attrs, source=self.path,
                          dropped_nonfinite=self._nonfinite)

    @property
    def bounds_local(self):
        c = self.cells
        if len(c) == 0:
            return np.zeros(3), np.zeros(3)
        return c["lo"].min(axis=0).astype(np.float64), c["hi"].max(axis=0).astype(np.float64)

    # -- slab queries ---------------------------------------------------------------
    def spatial_index(self):
        return self

    def cells_for(self, window: SlabWindow) -> np.ndarray:
        """Ids of the cells whose bounds meet the slab window."""
        return np.flatnonzero(window.in_local(self._shift).touches(self.cells["lo"], self.cells["hi"]))

    def select(self, window: SlabWindow, progress=None, source_order: bool = False,
               cells: Optional[np.ndarray] = None) -> Slab:
        """The slab, reading only the cells it touches.  ``source_order``: answer
        with positions in the indexed file (an index built with ``keep_order``)."""
        lw = window.in_local(self._shift)
        ids = self.cells_for(window) if cells is None else np.asarray(cells)
        a, b = lw.interval(self.cells["lo"][ids], self.cells["hi"][ids])
        inside = (a >= lw.dmin) & (b <= lw.dmax)
        runs = self.runs(ids)
        inside_of = dict(zip(ids.tolist(), inside.tolist()))
        want_orig = source_order and "orig" in self._block_col
        total_pts = sum(r[1] for r in runs)

        def job(run):
            st, n = run[0], run[1]
            loc = self.read_block("xyz", st, n)
            part = lw.block(st, loc, inside=all(inside_of[i] for i in run[3]))
            if want_orig and len(part[0]):
                orig = self.read_block("orig", st, n)
                part = (orig[part[0] - st],) + part[1:]
            return part, n

        parts = []
        done = 0
        with ThreadPoolExecutor(2) as pool:
            for part, n in pool.map(job, runs):
                parts.append(part)
                done += n
                if progress is not None and total_pts:
                    progress(done / total_pts, "selecting slab")
        return lw.assemble(parts, self.count + self._nonfinite, self._nonfinite)


# -- the cache ----------------------------------------------------------------------
def cache_dir(explicit: Optional[str] = None) -> str:
    if explicit:
        return os.path.abspath(os.path.expanduser(explicit))
    env = os.environ.get("XSECTION_CACHE")
    if env:
        return os.path.abspath(os.path.expanduser(env))
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "xsection")


#: the longest part of a source's file name kept in its cache names (bytes): the name, a
#: hash, an extension and a temporary suffix stay within a file system's 255 bytes
CACHE_STEM_BYTES = 160


def cache_stem(name: str) -> str:
    """``name`` (a file name, UTF-8 or not) cut to at most :data:`CACHE_STEM_BYTES` bytes,
    at a character boundary (the hash of the absolute path beside it tells files apart)."""
    if len(os.fsencode(name)) <= CACHE_STEM_BYTES:
        return name
    out, n = [], 0
    for ch in name:
        k = len(os.fsencode(ch))
        if n + k > CACHE_STEM_BYTES:
            break
        out.append(ch)
        n += k
    return "".join(out)


def index_path_for(path: str, cache: Optional[str] = None) -> str:
    """The cached index of ``path``: ``<name>-<sha1 of the absolute path, 12 hex>.xsidx``,
    the name cut to :data:`CACHE_STEM_BYTES` bytes (so any legal file name has one)."""
    ap = os.path.abspath(path)
    h = hashlib.sha1(os.fsencode(ap)).hexdigest()[:12]     # any file name, UTF-8 or not
    return os.path.join(cache_dir(cache), f"{cache_stem(os.path.basename(ap))}-{h}.{EXT}")


# -- chunk bounds: the index of LAS/LAZ files, built in the same pass as a section ------------
CHUNKS_EXT = "xschunks"
CHUNKS_MAGIC = b"XSCHUNK1"


class ChunkBounds:
    """Bounds of the stored integer coordinates of each chunk of a LAS/LAZ file (LAZ: its
    compression chunks; LAS: runs of points in file order), per coordinate, learnt by the
    scans that read them: a later slab query reads or decodes only the chunks whose bounds
    meet its window.  ``lo``/``hi`` (n, 3) int64; ``known`` (n, 3) bool."""

    def __init__(self, n: int):
        self.lo = np.zeros((n, 3), np.int64)
        self.hi = np.zeros((n, 3), np.int64)
        self.known = np.zeros((n, 3), bool)
        self.dirty = False

    def __len__(self):
        return len(self.lo)

    def learn(self, ids, k: int, lo, hi) -> None:
        """Bounds of column ``k`` of the chunks ``ids``."""
        ids = np.asarray(ids, np.int64)
        self.lo[ids, k], self.hi[ids, k] = lo, hi
        if not self.known[ids, k].all():
            self.dirty = True
        self.known[ids, k] = True

    def candidates(self, iw) -> np.ndarray:
        """Ids of the chunks that can hold points of ``iw`` (a slab.IntWindow): every chunk
        whose bounds are unknown in a coordinate the window tests, and those that meet it."""
        if iw.empty:
            return np.zeros(0, np.int64)
        cols = iw.columns
        full = self.known[:, cols].all(axis=1)
        keep = ~full
        if full.any():
            lo, hi = iw.local_bounds(self.lo[full], self.hi[full])
            big = 1e300                                # unknown columns: no limit (times n_k = 0)
            for k in range(3):
                if k not in cols:
                    lo[:, k], hi[:, k] = -big, big
            keep[np.flatnonzero(full)] = iw.lw.touches(lo, hi)
        return np.flatnonzero(keep)

    # -- in the cache ---------------------------------------------------------------------
    @staticmethod
    def path_for(path: str, cache: Optional[str] = None) -> str:
        return index_path_for(path, cache)[:-len(EXT)] + CHUNKS_EXT

    @classmethod
    def load(cls, path: str, sig: dict, cache: Optional[str] = None) -> Optional["ChunkBounds"]:
        """The stored bounds of the file ``path`` when they match ``sig`` (its size, mtime,
        count, chunking), else None; anything damaged is None (the next scan learns again)."""
        p = cls.path_for(path, cache)
        try:
            with open(p, "rb") as f:
                data = f.read(64 << 20)
        except OSError:
            return None
        try:
            if data[:8] != CHUNKS_MAGIC or len(data) < 16:
                return None
            mlen = struct.unpack_from("<Q", data, 8)[0]
            if mlen > len(data) - 16:
                return None
            meta = json.loads(data[16:16 + mlen].decode("utf-8"))
            if not isinstance(meta, dict) or meta.get("signature") != sig:
                return None
            n = meta.get("chunks")
            if not isinstance(n, int) or n < 0 or len(data) != 16 + mlen + n * 51:
                return None
            out = cls(n)
            o = 16 + mlen
            out.lo[:] = np.frombuffer(data, "<i8", n * 3, o).reshape(n, 3)
            out.hi[:] = np.frombuffer(data, "<i8", n * 3, o + 24 * n).reshape(n, 3)
            out.known[:] = np.frombuffer(data, "u1", n * 3, o + 48 * n).reshape(n, 3) == 1
            if np.any(out.known & (out.lo > out.hi)):
                return None
            return out
        except (ValueError, UnicodeDecodeError, struct.error):
            return None

    def save(self, path: str, sig: dict, cache: Optional[str] = None) -> None:
        """Write (atomically) into the cache; a cache that cannot be written is left alone."""
        p = self.path_for(path, cache)
        meta = json.dumps({"format": "xsection-chunk-bounds", "signature": sig,
                           "chunks": len(self)}).encode("utf-8")
        try:
            os.makedirs(os.path.dirname(p), exist_ok=True)
            tmp = f"{p}.{os.getpid()}.partial"
            with open(tmp, "wb") as f:
                f.write(CHUNKS_MAGIC + struct.pack("<Q", len(meta)) + meta)
                f.write(self.lo.astype("<i8").tobytes() + self.hi.astype("<i8").tobytes())
                f.write(self.known.astype("u1").tobytes())
            os.replace(tmp, p)
            self.dirty = False
        except OSError:
            try:
                os.remove(tmp)
            except (OSError, UnboundLocalError):
                pass


def _valid_for(idx_path: str, sig: dict) -> Optional[IndexedSource]:
    """The cached index at ``idx_path`` when it is sound and of the file ``sig``; a damaged one
    is reported and removed (it is a cache: the caller rebuilds it from the source)."""
    if not os.path.isfile(idx_path):
        return None
    try:
        idx = IndexedSource(idx_path)
    except XSectionError as exc:
        drop_cached(idx_path, str(exc))
        return None
    src = idx.meta.get("source", {})
    if src.get("size") == sig["size"] and src.get("mtime_ns") == sig["mtime_ns"] and idx.meta.get("source_order") \
            and set(sig.get("attributes", ())) <= set(idx.attribute_names()):
        return idx
    # (an index built before it kept an attribute the file has, normals say, is built again)
    return None


def drop_cached(idx_path: str, why: str) -> None:
    """Remove a damaged cached index, saying so on stderr (``XSECTION_QUIET=1`` silences it)."""
    if os.environ.get("XSECTION_QUIET") != "1":
        what = why.replace(" (delete it and index again)", "").split(": delete it")[0]
        print(f"warning: {what}; removed from the cache (the file is read, the index rebuilt when "
              f"the policy builds one)", file=sys.stderr)
    try:
        os.remove(idx_path)
    except OSError:
        pass


def cached_index(src: CloudSource, cache: Optional[str] = None, build: bool = True,
                 progress: ProgressFn = None) -> Optional[IndexedSource]:
    """The cached index of ``src``'s file: reused while the file's size and mtime
    are unchanged, else (re)built when ``build``."""
    sig = file_signature(src.path)
    sig["format"] = src.format
    sig["count"] = int(src.count)
    sig["attributes"] = [a for a in src.attribute_names() if a in ATTRIBUTES]
    target = index_path_for(src.path, cache)
    idx = _valid_for(target, sig)
    if idx is not None or not build:
        return idx
    log.info("indexing %s (%d points) into %s", src.path, sig["count"], target)
    if os.environ.get("XSECTION_QUIET") != "1":
        print(f"warning: indexing {os.path.basename(src.path)} ({sig['count']:,} points) once into "
              f"{target}; later sections read only the cells they need", file=sys.stderr)
    build_index(src, target, keep_order=True, progress=progress, source_info=sig)
    return IndexedSource(target)


def index_mode() -> str:
    """``$XSECTION_INDEX``: ``auto`` (default), ``always`` or ``never``."""
    mode = os.environ.get("XSECTION_INDEX", "auto").strip().lower()
    if mode in ("never", "off", "0", "no"):
        return "never"
    return "always" if mode == "always" else "auto"


def auto_index(src: CloudSource) -> Optional[IndexedSource]:
    """Policy for streamed sources: the index to use for slab queries, or None.

    ``auto`` builds an index on the first slab query of a file of at least
    ``$XSECTION_INDEX_MIN_POINTS`` points whose source allows it (``src.auto_build``:
    E57, text; not LAS/LAZ, whose chunk bounds are learnt in the same pass as a section);
    otherwise an index built already is used."""
    mode = index_mode()
    if mode == "never":
        return None
    try:
        min_pts = int(float(os.environ.get("XSECTION_INDEX_MIN_POINTS", AUTO_MIN_POINTS)))
    except ValueError:
        min_pts = AUTO_MIN_POINTS
    if mode != "always" and (src.count < min_pts or not getattr(src, "auto_build", True)):
        # still use an index someone built already
        try:
            return cached_index(src, build=False)
        except OSError:
            return None
    try:
        return cached_index(src, build=True)
    except OSError as exc:
        print(f"warning: cannot write the index cache ({exc}); streaming the file instead",
              file=sys.stderr)
        return None


# -- display proxies ------------------------------------------------------------
def proxy_points(src: CloudSource, max_points: int = 2_000_000, seed: int = 0):
    """A uniform random subsample of at most ``max_points`` points, for display.

    Streams the source once with bounded memory.  Returns ``(cloud, index)``:
    a :class:`PointCloud` (float32 local coordinates, the source's shift, its
    rgb/intensity when present) and the int64 positions of those points in
    the source, so a display proxy stays linked to the full-resolution source
    (sections are computed from the source, never from the proxy).
    """
    mapped = None
    if src.indexable:
        try:  # an index built already is faster to sample than the file (LAZ, text)
            mapped = cached_index(src, build=False)
        except OSError:
            mapped = None
    if mapped is not None:
        shift = src.shift
        src = mapped
    n = src.count
    rng = np.random.default_rng(seed)
    p = min(1.0, max_points / max(n, 1))
    keep_attrs = [a for a in src.attribute_names() if a in ("rgb", "intensity")]
    xs, ids, at = [], [], {a: [] for a in keep_attrs}
    for st, loc, attrs in src.local_blocks_with(keep_attrs):
        m = rng.random(len(loc)) < p if p < 1.0 else np.ones(len(loc), bool)
        sel = np.flatnonzero(m)
        xs.append(np.asarray(loc[sel], dtype=np.float32))
        ids.append(sel + st)
        for a in keep_attrs:
            at[a].append(np.asarray(attrs[a])[sel])
    xyz = np.concatenate(xs) if xs else np.zeros((0, 3), np.float32)
    index = np.concatenate(ids).astype(np.int64) if ids else np.zeros(0, np.int64)
    attrs = {a: np.concatenate(v) for a, v in at.items() if v}
    if len(index) > max_points:
        pick = np.sort(rng.choice(len(index), max_points, replace=False))
        xyz, index = xyz[pick], index[pick]
        attrs = {a: v[pick] for a, v in attrs.items()}
    if mapped is not None and len(index):
        index = mapped._gather("orig", index)  # positions in the indexed file
    fin = np.isfinite(xyz).all(axis=1)
    if not fin.all():
        xyz, index = xyz[fin], index[fin]
        attrs = {a: v[fin] for a, v in attrs.items()}
    if mapped is not None and np.any(src.shift != shift):
        xyz = (xyz.astype(np.float64) + (src.shift - shift)).astype(np.float32)
    else:
        shift = src.shift
    cloud = PointCloud(xyz=xyz, shift=shift, attributes=attrs,
                       source=mapped.meta["source"].get("path", "") if mapped is not None else src.path)
    return cloud, index
