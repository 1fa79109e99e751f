"""Point clouds in memory and on disk.

Two views of the same data:

* :class:`CloudSource` — an opened file.  Coordinates stay in the file (a
  read-only memory map where the format allows it) and are visited in chunks,
  so a section of a large file touches only the columns it needs and never
  copies the whole cloud.
* :class:`PointCloud` — points loaded into memory as float32 *local*
  coordinates plus a float64 global ``shift``: ``file = xyz + shift``.

Both answer the slab query of :mod:`.section.slab` with ``select(window)``:
a source with coordinate columns scans them (the default here), one read in
blocks (:class:`BlockSource`) or from a spatial index overrides it.

Georeferenced data (6–7 digit UTM metres) keeps millimetre precision because
the shift is subtracted in float64 before anything is stored as float32.
Every output of the add-on reports coordinates in the file's own system, i.e.
with the shift added back.
"""
from __future__ import annotations

import mmap
from dataclasses import dataclass, field
from typing import Dict, Iterator, Optional, Sequence

import numpy as np

from .section.slab import Slab, SlabWindow, select_from_columns

#: Coordinates whose magnitude stays below this need no shift: float32 keeps
#: better than 1 mm up to 10 km from the origin.
SHIFT_THRESHOLD = 1.0e4
#: A chosen shift is rounded to this many metres, so shifted coordinates stay
#: readable (e.g. 512300.0, 5401200.0).
SHIFT_ROUNDING = 100.0
#: Points per chunk when a source is visited in pieces.
CHUNK = 4_000_000
#: Points per block of :meth:`CloudSource.local_blocks`.
BLOCK = 2_000_000
#: slab points gathered per piece by :meth:`CloudSource.local_xyz`
GATHER_PIECE = 250_000


def choose_shift(sample_xyz: np.ndarray) -> np.ndarray:
    """Global shift for a cloud, from a sample of its file coordinates.

    Zero when every coordinate is small (local data keeps its own numbers in
    Blender); otherwise the centre of the sample's bounding box rounded to
    :data:`SHIFT_ROUNDING` metres.
    """
    pts = np.asarray(sample_xyz, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return np.zeros(3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if max(np.abs(lo).max(), np.abs(hi).max()) < SHIFT_THRESHOLD:
        return np.zeros(3)
    centre = lo / 2.0 + hi / 2.0          # not (lo + hi) / 2: no overflow near 1e308
    return np.round(centre / SHIFT_ROUNDING) * SHIFT_ROUNDING


@dataclass
class PointCloud:
    """Points in memory.

    ``xyz`` is (N, 3) float32 in local coordinates; ``shift`` (float64) turns
    them back into file coordinates.  ``attributes`` holds optional per-point
    arrays: ``"rgb"`` (N, 3) uint8, ``"normal"`` (N, 3) float32, and scalar
    fields such as ``"intensity"`` (N,) float32.  ``faces`` (M, 3) int64 holds
    triangles when the file had faces (polygons are fan-triangulated).
    """

    xyz: np.ndarray
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    attributes: Dict[str, np.ndarray] = field(default_factory=dict)
    faces: Optional[np.ndarray] = None
    source: str = ""
    #: points dropped on load because a coordinate was NaN or infinite
    dropped_nonfinite: int = 0

    def __post_init__(self):
        self.xyz = np.ascontiguousarray(self.xyz, dtype=np.float32).reshape(-1, 3)
        self.shift = np.asarray(self.shift, dtype=np.float64).reshape(3)

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def file_xyz(self) -> np.ndarray:
        """(N, 3) float64 coordinates in the file's own system."""
        return self.xyz.astype(np.float64) + self.shift

    @classmethod
    def from_file_coordinates(cls, xyz, shift=None, **kw) -> "PointCloud":
        """Build from float64 file coordinates, choosing a shift if none given."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if shift is None:
            step = max(1, len(xyz) // 65536)
            shift = choose_shift(xyz[::step])
        shift = np.asarray(shift, dtype=np.float64)
        return cls(xyz=(xyz - shift).astype(np.float32), shift=shift, **kw)

    def select(self, window: SlabWindow, progress=None) -> Slab:
        """The slab query on the points in memory (see :mod:`.section.slab`)."""
        return MemorySource(self).select(window, progress)


class CloudSource:
    """An opened point file, visited in chunks of raw file coordinates.

    Subclasses provide :meth:`_columns` (x, y, z arrays in the file's dtype,
    possibly memory-mapped) and optionally attributes and faces.
    """

    path: str = ""
    format: str = ""
    #: whether a spatial index may stand in for this file (see core.io.index.auto_index)
    indexable: bool = False

    def __init__(self, path: str = ""):
        self.path = path
        self._shift = None

    # -- to implement -------------------------------------------------------
    def _columns(self):  # pragma: no cover - interface
        """Return the (x, y, z) arrays, in file coordinates and file dtype."""
        raise NotImplementedError

    def attribute_names(self) -> Sequence[str]:
        return ()

    def attribute(self, name: str, index=None) -> np.ndarray:
        raise KeyError(name)

    def faces(self) -> Optional[np.ndarray]:
        return None

    # -- shared behaviour -----------------------------------------------------
    @property
    def count(self) -> int:
        return len(self._columns()[0])

    @property
    def shift(self) -> np.ndarray:
        """Global shift, chosen once from an evenly spaced sample of points."""
        if self._shift is None:
            x, y, z = self._columns()
            step = max(1, len(x) // 65536)
            # every step-th point, read in pieces whose memory-mapped pages are let go at once
            # (the sample touches pages all over the file)
            n = len(x)
            cols = [[] for _ in range(3)]
            piece = step * 1024
            for a in range(0, n, piece):
                b = min(n, a + piece)
                for k, c in enumerate((x, y, z)):
                    cols[k].append(np.asarray(c[a:b:step], dtype=np.float64))
                self.release(a, b)
            sample = np.stack([np.concatenate(c) if c else np.zeros(0) for c in cols], axis=1)
            self._shift = choose_shift(sample)
        return self._shift

    def chunks(self, size: int = CHUNK) -> Iterator[tuple]:
        """Yield ``(start, x, y, z)`` views of at most ``size`` points."""
        x, y, z = self._columns()
        n = len(x)
        for start in range(0, n, size):
            stop = min(n, start + size)
            yield start, x[start:stop], y[start:stop], z[start:stop]

    def columns(self):
        """The (x, y, z) arrays in file coordinates and the file's dtype
        (memory-mapped, possibly strided views: read them in chunks)."""
        return self._columns()

    def _gather_columns(self, index) -> tuple:
        """(x, y, z) of the points ``index``, as arrays.  Sources whose points
        are records (PLY) override this to copy whole records in one pass."""
        return tuple(c[index] for c in self._columns())

    def local_xyz(self, index=None) -> np.ndarray:
        """(N, 3) float32 local coordinates (all points, or ``index``)."""
        s = self.shift
        if index is None:
            cols = self._columns()
        else:
            index = np.asarray(index, dtype=np.int64)
            if len(index) > 200_000:
                # two threads (fancy indexing releases the GIL), in pieces of the file: the pieces of
                # an ascending index (a slab's) span parts of the file whose mapped pages are let go
                # once gathered, so a slab spread over a file bigger than memory stays bounded
                parts = np.array_split(index, max(2, len(index) // GATHER_PIECE))
                ascending = bool(np.all(index[1:] >= index[:-1]))

                def gather(part):
                    got = self._gather_columns(part)
                    if ascending and len(part):
                        self.release(int(part[0]), int(part[-1]) + 1)
                    return got
                from concurrent.futures import ThreadPoolExecutor
                with ThreadPoolExecutor(2) as pool:
                    got = list(pool.map(gather, parts))
                cols = tuple(np.concatenate([g[k] for g in got]) for k in range(3))
            else:
                cols = self._gather_columns(index)
        n = len(cols[0])
        out = np.empty((n, 3), dtype=np.float32)
        for k, c in enumerate(cols):
            if s[k] != 0.0:
                c = np.asarray(c, dtype=np.float64) - s[k]
            out[:, k] = c
        return out

    def local_blocks(self, start: int = 0, stop: Optional[int] = None):
        """``(start, local xyz)`` blocks of the points ``start .. stop``: float32 for
        float32 columns without a shift, else float64."""
        cols = self.columns()
        s = self.shift
        stop = len(cols[0]) if stop is None else min(int(stop), len(cols[0]))
        single = not np.any(s) and all(np.asarray(c[:1]).dtype == np.float32 for c in cols)
        for s0 in range(int(start), stop, BLOCK):
            e = min(stop, s0 + BLOCK)
            loc = np.empty((e - s0, 3), dtype=np.float64)
            for k in range(3):
                loc[:, k] = np.asarray(cols[k][s0:e], dtype=np.float64) - s[k]
            yield s0, (loc.astype(np.float32) if single else loc)

    def local_blocks_with(self, attrs: Sequence[str] = ()):
        """``(start, local float64 (n, 3), {attribute: array})`` blocks of every point."""
        s = self.shift
        for st, x, y, z in self.chunks():
            loc = np.empty((len(x), 3), dtype=np.float64)
            loc[:, 0], loc[:, 1], loc[:, 2] = x, y, z
            if np.any(s != 0):
                loc -= s
            idx = np.arange(st, st + len(x))
            yield st, loc, {a: self.attribute(a, idx) for a in attrs}

    def sample_local(self, n: int) -> np.ndarray:
        """About ``n`` local points spread over the whole source."""
        step = max(1, self.count // n)
        parts = [loc[::step].copy() for _, loc, _ in self.local_blocks_with(())]
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def release(self, start: int, stop: int) -> None:
        """Let the memory-mapped pages holding points ``start .. stop`` go from this process
        (they stay in the page cache): a scan of a file bigger than memory keeps its resident
        memory to the chunks in flight.  Only read-only maps; a no-op elsewhere."""
        if getattr(self, "_maps", None) is None:
            self._maps = _read_only_maps(self._columns())
        for mm, addr, stride, page in self._maps:
            a = -(-(addr + start * stride) // page) * page
            b = (addr + stop * stride) // page * page
            if b > a:
                try:
                    mm.madvise(mmap.MADV_DONTNEED, a, b - a)
                except (OSError, ValueError):
                    pass

    def spatial_index(self):
        """The spatial index (:class:`~xsection_addon.core.io.index.IndexedSource`) that
        answers this source's slab queries, or None."""
        return None

    def select(self, window: SlabWindow, progress=None) -> Slab:
        """The slab query (see :mod:`.section.slab`): here a scan of the coordinate columns."""
        return select_from_columns(self, window, progress)

    def load(self, faces: bool = True) -> PointCloud:
        """Read everything into a :class:`PointCloud`; non-finite points dropped.
        ``faces=False`` skips reading and triangulating faces (imports of big meshes)."""
        xyz = self.local_xyz()
        if np.isfinite(xyz).all():      # the common case: one flat pass, no per-row mask
            keep, dropped = None, 0
        else:
            keep = np.isfinite(xyz).all(axis=1)
            dropped = int(len(xyz) - np.count_nonzero(keep))
        attrs = {}
        for name in self.attribute_names():
            a = self.attribute(name)
            attrs[name] = a[keep] if dropped else a
        faces = self.faces() if faces else None
        if dropped:
            xyz = xyz[keep]
            if faces is not None:
                # renumber faces; faces touching a dropped vertex go away
                new_index = np.cumsum(keep) - 1
                ok = keep[faces].all(axis=1)
                faces = new_index[faces[ok]]
        return PointCloud(xyz=xyz, shift=self.shift, attributes=attrs, faces=faces,
                          source=self.path, dropped_nonfinite=dropped)


def _read_only_maps(cols) -> list:
    """``(mmap, offset of the column's first value in it, stride, page size)`` for each distinct
    read-only memory map behind the columns ``cols`` (np.memmap mode 'r')."""
    out, seen = [], set()
    if not hasattr(mmap, "MADV_DONTNEED"):
        return out
    for c in cols:
        base, mode = c, None
        while base is not None and not isinstance(base, mmap.mmap):
            if isinstance(base, np.memmap):
                mode = base.mode
            base = getattr(base, "base", None)
        if base is None or mode != "r" or id(base) in seen or base.closed:
            continue
        seen.add(id(base))
        start = np.frombuffer(base, np.uint8, count=1).ctypes.data
        out.append((base, int(c.ctypes.data - start), int(c.strides[0]), mmap.PAGESIZE))
    return out


class BlockSource(CloudSource):
    """A source read block by block (compressed, parsed or indexed files), not as columns.

    Subclasses implement :meth:`local_blocks` and :meth:`_gather_local` (float32
    local coordinates of the points ``index``)."""

    def _gather_local(self, index) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def local_xyz(self, index=None) -> np.ndarray:
        if index is None:
            out = np.empty((self.count, 3), dtype=np.float32)
            for st, loc in self.local_blocks():
                out[st:st + len(loc)] = loc
            return out
        return self._gather_local(index)


class MemorySource(CloudSource):
    """A :class:`CloudSource` over a :class:`PointCloud` already in memory."""

    format = "memory"

    def __init__(self, cloud: PointCloud):
        super().__init__(cloud.source)
        self.cloud = cloud
        self._shift = cloud.shift.copy()
        if np.any(self._shift != 0):
            self._cols = tuple(cloud.xyz[:, k].astype(np.float64) + self._shift[k] for k in range(3))
        else:
            self._cols = tuple(cloud.xyz[:, k] for k in range(3))

    def _columns(self):
        return self._cols

    def attribute_names(self):
        return tuple(self.cloud.attributes)

    def attribute(self, name, index=None):
        a = self.cloud.attributes[name]
        return a if index is None else a[index]

    def faces(self):
        return self.cloud.faces

    def load(self, faces: bool = True) -> PointCloud:
        return self.cloud
