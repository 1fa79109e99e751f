"""Sources that are read in blocks: compressed or parsed formats, and files bigger than memory.

LAS/LAZ, E57 and text clouds cannot be memory-mapped as float columns (LAS
stores scaled integers, LAZ is compressed, E57 is a compressed binary XML
container, text must be parsed), so they derive from :class:`StreamSource`:
a subclass yields *blocks* of points in file order (float64 file coordinates
plus the attributes asked for) and everything else is generic (LAS/LAZ answer
the slab query with their own scans of records and chunks, see ``las.py``):

* ``count``, ``shift`` (from the header bounds where the format has them),
  ``chunks()`` and ``local_xyz()`` stream the blocks, with bounded memory;
* :meth:`StreamSource.select` answers the slab query of
  :mod:`xsection_addon.core.section.slab` with a streaming scan that keeps only
  the slab's points (or, for big files, with the spatial index of
  :mod:`xsection_addon.core.io.index`, built once and cached);
* ``load()`` reads coordinates and attributes in one pass.

The slab returned is the one the column scan of an in-memory cloud returns:
the same window test (:class:`~xsection_addon.core.section.slab.LocalWindow`),
in float64 local coordinates here, and (u, v, d) from the float32 local
coordinates.
"""
from __future__ import annotations

import os
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from ...cloud import CHUNK, BlockSource, PointCloud, choose_shift
from ...errors import XSectionError
from ...section.slab import Slab, SlabWindow, scan_blocks

#: points per block read from a streamed file
BLOCK = 2_000_000


class StreamSource(BlockSource):
    """A :class:`CloudSource` read block by block (see the module docstring).

    Subclasses implement :meth:`_count`, :meth:`_blocks` and optionally
    :meth:`_bounds` (file-coordinate bounding box from a header) and
    :meth:`attribute_names`.
    """

    #: the spatial index may be used for this source (see core.io.index.auto_index)
    indexable = True

    def __init__(self, path: str = ""):
        super().__init__(path)
        self._cols = None
        self._index = None
        self._index_checked = False

    # -- to implement ----------------------------------------------------------
    def _count(self) -> int:  # pragma: no cover - interface
        raise NotImplementedError

    def _bounds(self) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        return None

    def _blocks(self, start: int = 0, stop: Optional[int] = None,
                attrs: Sequence[str] = ()) -> Iterator[Tuple[int, np.ndarray, Dict[str, np.ndarray]]]:
        """Yield ``(start, xyz, attributes)``: (n, 3) float64 file coordinates of
        points ``start .. start + n`` (in file order) and the named attributes."""
        raise NotImplementedError  # pragma: no cover

    # -- CloudSource ----------------------------------------------------------------
    @property
    def count(self) -> int:
        return int(self._count())

    @property
    def shift(self) -> np.ndarray:
        if self._shift is None:
            b = self._bounds()
            if b is not None and np.all(np.isfinite(b[0])) and np.all(np.isfinite(b[1])) \
                    and np.all(np.asarray(b[1]) >= np.asarray(b[0])):
                self._shift = choose_shift(np.array([b[0], b[1]], dtype=np.float64))
            else:
                self._shift = self._sample_shift()
        return self._shift

    def _sample_shift(self) -> np.ndarray:
        """Shift from an evenly spaced sample of the first block(s)."""
        for _, xyz, _ in self._blocks(0, min(self.count, BLOCK)):
            step = max(1, len(xyz) // 65536)
            return choose_shift(xyz[::step])
        return np.zeros(3)

    def _columns(self):
        """All coordinates as float64 file-coordinate columns (read once, kept).
        Only for code that insists on whole columns: everything in xsection streams."""
        if self._cols is None:
            n = self.count
            cols = tuple(np.empty(n, dtype=np.float64) for _ in range(3))
            for start, xyz, _ in self._blocks():
                for k in range(3):
                    cols[k][start:start + len(xyz)] = xyz[:, k]
            self._cols = cols
        return self._cols

    def chunks(self, size: int = CHUNK):
        for start, xyz, _ in self._blocks():
            for a in range(0, len(xyz), size):
                b = min(len(xyz), a + size)
                yield start + a, xyz[a:b, 0], xyz[a:b, 1], xyz[a:b, 2]

    def _local(self, xyz) -> np.ndarray:
        s = self.shift
        if np.any(s != 0):
            xyz = xyz - s
        return xyz

    def local_blocks(self, start: int = 0, stop: Optional[int] = None):
        """``(start, local float64 xyz)`` blocks, for scans and the index builder."""
        for st, xyz, _ in self._blocks(start, stop):
            yield st, self._local(xyz)

    def local_blocks_with(self, attrs: Sequence[str] = ()):
        for st, xyz, a in self._blocks(0, None, attrs):
            yield st, self._local(xyz), a

    def _gather(self, index: np.ndarray, attrs: Sequence[str] = ()):
        """xyz (float64 file coordinates) and attributes of the points ``index``
        (any order), reading only the blocks that hold them."""
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        n = self.count
        if len(index) and (index.min() < 0 or index.max() >= n):
            raise IndexError("point index out of range")
        order = np.argsort(index, kind="stable")
        srt = index[order]
        xyz = np.empty((len(index), 3), dtype=np.float64)
        out_attrs: Dict[str, np.ndarray] = {}
        if len(index) == 0:
            for a in attrs:
                out_attrs[a] = self._empty_attr(a)
            return xyz, out_attrs
        # windows of BLOCK points holding at least one wanted point, merged when adjacent
        w = srt // BLOCK
        starts = np.unique(w)
        runs: List[Tuple[int, int]] = []
        for s in starts.tolist():
            if runs and runs[-1][1] == s:
                runs[-1] = (runs[-1][0], s + 1)
            else:
                runs.append((s, s + 1))
        for a0, a1 in runs:
            lo, hi = a0 * BLOCK, min(n, a1 * BLOCK)
            i0, i1 = np.searchsorted(srt, [lo, hi])
            for st, bxyz, battrs in self._blocks(lo, hi, attrs):
                j0, j1 = np.searchsorted(srt[i0:i1], [st, st + len(bxyz)])
                sel = srt[i0 + j0:i0 + j1] - st
                dst = order[i0 + j0:i0 + j1]
                xyz[dst] = bxyz[sel]
                for a in attrs:
                    arr = battrs[a]
                    if a not in out_attrs:
                        out_attrs[a] = np.empty((len(index),) + arr.shape[1:], dtype=arr.dtype)
                    out_attrs[a][dst] = arr[sel]
        return xyz, out_attrs

    def _empty_attr(self, name):
        return np.zeros((0, 3) if name in ("rgb", "normal") else 0,
                        dtype=np.uint8 if name == "rgb" else np.float32)

    def _gather_local(self, index) -> np.ndarray:
        xyz, _ = self._gather(index)
        return self._local(xyz).astype(np.float32)

    def attribute(self, name: str, index=None) -> np.ndarray:
        if name not in self.attribute_names():
            raise KeyError(name)
        if index is None:
            parts = [a[name] for _, _, a in self._blocks(0, None, (name,))]
            return np.concatenate(parts) if parts else self._empty_attr(name)
        _, attrs = self._gather(index, (name,))
        return attrs[name]

    def load(self) -> PointCloud:
        names = tuple(self.attribute_names())
        n = self.count
        xyz = np.empty((n, 3), dtype=np.float32)
        parts: Dict[str, list] = {a: [] for a in names}
        got = 0
        for st, bxyz, battrs in self._blocks(0, None, names):
            xyz[st:st + len(bxyz)] = self._local(bxyz)
            got = st + len(bxyz)
            for a in names:
                parts[a].append(battrs[a])
        xyz = xyz[:got]
        attrs = {a: (np.concatenate(p) if p else self._empty_attr(a)) for a, p in parts.items()}
        keep = np.isfinite(xyz).all(axis=1)
        dropped = int(len(xyz) - np.count_nonzero(keep))
        if dropped:
            xyz = xyz[keep]
            attrs = {a: v[keep] for a, v in attrs.items()}
        return PointCloud(xyz=xyz, shift=self.shift, attributes=attrs, source=self.path,
                          dropped_nonfinite=dropped)

    # -- slab queries --------------------------------------------------------------
    def spatial_index(self):
        """The spatial index standing in for this file (built or reused per
        :func:`core.io.index.auto_index`), or None to stream."""
        if not self._index_checked:
            self._index_checked = True
            if self.indexable:
                from .. import index as index_mod
                self._index = index_mod.auto_index(self)
        return self._index

    def slab_from_index(self, window: SlabWindow, progress=None) -> Optional[Slab]:
        """The cached index's answer to the slab query, or None (no index, or a damaged one:
        reported, removed, and the file read instead)."""
        idx = self.spatial_index()
        if idx is None:
            return None
        from .. import index as index_mod
        try:
            return idx.select(window, progress=progress, source_order=True)
        except index_mod.DamagedIndex as exc:
            index_mod.drop_cached(idx.path, str(exc))
            self._index = None
            return None

    def select(self, window: SlabWindow, progress=None) -> Slab:
        """A streaming scan that keeps only the window's points, or the cached index's answer."""
        got = self.slab_from_index(window, progress)
        if got is not None:
            return got
        lw = window.in_local(self.shift)
        parts = scan_blocks(self.local_blocks(), lw.block, self.count, progress)
        return lw.assemble(parts, self.count)


def wrap_errors(path: str, what: str):
    """Decorator-free helper: a one-line XSectionError for a library exception."""
    def make(exc):
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return XSectionError(f"{what} {os.path.basename(path)}: {msg}")
    return make
