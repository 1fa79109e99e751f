"""The slab query: the points whose signed distance to a plane lies in [dmin, dmax].

A :class:`SlabWindow` is the query (plane, dmin, dmax; both ends included).
Every source answers it with ``source.select(window)`` and returns a
:class:`Slab` of plane coordinates; the sources differ only in how they read
points:

* in memory or memory-mapped (:class:`~xsection_addon.core.cloud.CloudSource`):
  :func:`select_from_columns`, a threaded pass over the coordinate columns in
  cache-sized chunks, reading only the coordinate along the normal for axis
  planes (:func:`column_pass`, which a section series also runs for all its
  planes at once);
* read block by block (LAS/LAZ, E57, text, COPC nodes, index cells):
  :meth:`LocalWindow.block` per block, :func:`scan_blocks` computing one block
  while the next is read, :meth:`LocalWindow.assemble` at the end.

What a point's membership and its plane coordinates are is decided here
once, by :class:`LocalWindow` (the window in a source's local coordinates,
file − shift):

* the test compares the *raw value* — the local coordinate along the normal
  for axis planes, else the sum of n_k · c_k — with thresholds in the raw
  value's own dtype: float32 for float32 data without a shift, float64
  otherwise (so every reader of the same data keeps the same points, bit for
  bit);
* points with a NaN/inf coordinate are left out and counted: every point's
  raw value is checked, and for axis planes the other two coordinates of the
  points inside the window;
* (u, v, d) come from the float32 local coordinates, in float64 (d stored as
  float32), so UTM-sized numbers keep their precision.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import XSectionError
from .plane import Plane

ProgressFn = Optional[Callable[[float, str], None]]

#: points per work item when scanning coordinate columns (fits the CPU cache)
SCAN_CHUNK = 1 << 18
#: threads of a column scan (NumPy releases the GIL)
SCAN_WORKERS = 2
#: points per block when plane coordinates are computed (bounded temporaries)
COORD_BLOCK = 4_000_000
#: a thinned window keeps every point within this margin (m) of its core: the core is split
#: from the rest on the sources' raw values, the slab later on the float32 distance
CORE_MARGIN = 1e-4


def check_thickness(thickness: float) -> None:
    if not np.isfinite(thickness) or thickness <= 0:
        raise XSectionError(f"slab thickness must be > 0 metres, got {thickness}")


@dataclass
class Slab:
    """Points between two planes parallel to the section plane."""

    plane: Plane
    dmin: float
    dmax: float
    #: plane coordinates (metres, float64) and signed distance (float32)
    u: np.ndarray
    v: np.ndarray
    d: np.ndarray
    #: indices into the source's points
    index: np.ndarray
    #: points visited in the source, and of those, with a NaN/inf coordinate
    total_points: int = 0
    nonfinite: int = 0
    #: number of points, for a slab whose point arrays were let go (u, v, d = None)
    count: Optional[int] = None
    #: the points beyond the window's core were thinned already (see :class:`SlabWindow`)
    thinned: bool = False

    def __len__(self):
        return len(self.u) if self.u is not None else int(self.count or 0)

    @property
    def thickness(self) -> float:
        return self.dmax - self.dmin

    def subset(self, keep: np.ndarray, dmin: Optional[float] = None, dmax: Optional[float] = None) -> "Slab":
        """The points ``keep`` (a mask or indices), optionally as a narrower window."""
        return Slab(self.plane, self.dmin if dmin is None else float(dmin), self.dmax if dmax is None else float(dmax),
                    self.u[keep], self.v[keep], self.d[keep], None if self.index is None else self.index[keep],
                    self.total_points, self.nonfinite)

    def without_points(self) -> "Slab":
        """The same slab with its point arrays let go (only the counts are kept)."""
        return Slab(self.plane, self.dmin, self.dmax, None, None, None, None, self.total_points,
                    self.nonfinite, count=len(self))


@dataclass(frozen=True)
class SlabWindow:
    """The slab query: points whose signed distance to ``plane`` lies in [dmin, dmax].

    A *thinned* window (``core`` and ``thin`` given) answers every point within ``core``
    ([lo, hi] inside [dmin, dmax], widened by :data:`CORE_MARGIN`) and, of the points beyond
    it, every ``step``-th in file order, ``step = thin(u, v, d, n_beyond)`` of the core's
    points and the number beyond.  Sources that test columns before they read points
    (:func:`select_from_columns`) read only those; the others read all and
    :func:`thin_beyond` thins their answer, to the same rule."""

    plane: Plane
    dmin: float
    dmax: float
    core: Optional[Tuple[float, float]] = None
    thin: Optional[Callable[[np.ndarray, np.ndarray, np.ndarray, int], int]] = field(default=None, compare=False)

    @property
    def thinned(self) -> bool:
        return self.core is not None and self.thin is not None

    def core_window(self) -> "SlabWindow":
        """The core, widened by :data:`CORE_MARGIN` (a plain window)."""
        return SlabWindow(self.plane, float(self.core[0]) - CORE_MARGIN, float(self.core[1]) + CORE_MARGIN)

    @classmethod
    def centred(cls, plane: Plane, thickness: float) -> "SlabWindow":
        """The slab of thickness t: |signed distance| <= t / 2."""
        check_thickness(thickness)
        return cls(plane, -thickness / 2.0, thickness / 2.0)

    def in_local(self, shift) -> "LocalWindow":
        return LocalWindow(self, shift)


def _axis_of(vec: np.ndarray):
    """(k, sign) when ``vec`` is ±e_k exactly, else None."""
    k = int(np.argmax(np.abs(vec)))
    if abs(abs(vec[k]) - 1.0) < 1e-15 and np.count_nonzero(vec) == 1:
        return k, (1.0 if vec[k] > 0 else -1.0)
    return None


class LocalWindow:
    """A :class:`SlabWindow` in a source's local coordinates (file − ``shift``):
    the membership test and the plane coordinates (see the module docstring)."""

    def __init__(self, window: SlabWindow, shift):
        self.window = window
        self.plane, self.dmin, self.dmax = window.plane, float(window.dmin), float(window.dmax)
        self.shift = np.asarray(shift, dtype=np.float64).reshape(3)
        n = self.plane.normal
        self.o_loc = self.plane.origin - self.shift
        self.axis = self.plane.axis_index
        #: the coordinate columns the raw value is made of
        self.columns = [self.axis] if self.axis is not None else [k for k in range(3) if n[k] != 0.0]
        if self.axis is not None:
            k = self.axis
            # signed distance = sign * (c - o); the window in c:
            self.lo = float(self.o_loc[k] + (self.dmin if n[k] > 0 else -self.dmax))
            self.hi = float(self.o_loc[k] + (self.dmax if n[k] > 0 else -self.dmin))
            self.offset = 0.0
        else:
            self.lo, self.hi = self.dmin, self.dmax
            self.offset = float(np.dot(self.o_loc, n))

    # -- the test ----------------------------------------------------------------------
    def raw_values(self, vals: dict):
        """The raw value of each point from its coordinate columns ``vals`` (k -> array)."""
        if self.axis is not None:
            return vals[self.axis]
        n = self.plane.normal
        raw = None
        for k in self.columns:
            term = vals[k] * n[k]
            raw = term if raw is None else raw + term
        return raw

    def inside(self, raw: np.ndarray) -> np.ndarray:
        """Which raw values lie in the window (compared in the values' own dtype)."""
        t = raw.dtype.type
        if self.axis is None:
            raw = raw - t(self.offset)
        m = raw >= t(self.lo)
        m &= raw <= t(self.hi)
        return m

    def interval(self, lo: np.ndarray, hi: np.ndarray):
        """Signed-distance range [a, b] of axis boxes (…, 3) given in local coordinates."""
        n = self.plane.normal
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        off = float(np.dot(self.o_loc, n))
        a = np.minimum(lo * n, hi * n).sum(axis=-1) - off
        b = np.maximum(lo * n, hi * n).sum(axis=-1) - off
        return a, b

    def touches(self, lo, hi, eps: float = 1e-6):
        """Which axis boxes (local coordinates) the window meets."""
        a, b = self.interval(lo, hi)
        return (b >= self.dmin - eps) & (a <= self.dmax + eps)

    # -- plane coordinates ---------------------------------------------------------------
    def coords(self, local: np.ndarray):
        """(u, v, d) of (n, 3) local coordinates (taken as float32, computed in float64)."""
        loc = np.asarray(local, dtype=np.float32)
        m = len(loc)
        u, v, d = np.empty(m), np.empty(m), np.empty(m, np.float32)
        plane = self.plane
        axes = [_axis_of(vec) for vec in (plane.u, plane.v, plane.normal)]
        for s0 in range(0, m, COORD_BLOCK):
            blk = loc[s0:s0 + COORD_BLOCK]
            e = s0 + len(blk)
            if all(a is not None for a in axes):
                # an axis plane: each plane coordinate is one column, ±, minus the origin's
                for out, (k, sgn) in zip((u, v, d), axes):
                    col = blk[:, k].astype(np.float64)
                    col -= self.o_loc[k]
                    if sgn < 0:
                        np.negative(col, out=col)
                    out[s0:e] = col
                continue
            blk = blk.astype(np.float64)
            blk -= self.o_loc
            u[s0:e] = blk @ plane.u
            v[s0:e] = blk @ plane.v
            d[s0:e] = blk @ plane.normal
        return u, v, d

    def from_index(self, source, index: np.ndarray, total: int, nonfinite: int) -> Slab:
        """The :class:`Slab` of the points ``index`` of ``source`` (they passed the test)."""
        loc = source.local_xyz(index)
        if self.axis is not None and len(loc):
            finite = np.isfinite(loc).all(axis=1)
            if not finite.all():
                nonfinite += int(len(finite) - finite.sum())
                index, loc = index[finite], loc[finite]
        u, v, d = self.coords(loc)
        del loc
        return Slab(self.plane, self.dmin, self.dmax, u, v, d, index, int(total), int(nonfinite))

    # -- stored integers (LAS/LAZ) ---------------------------------------------------------------
    def int_window(self, scale: float, offset: float):
        """For an axis plane over stored integers q (file value q × scale + offset in float64, as
        the LAS specification says, then − shift): the integers ``(a, b)`` whose value passes
        the test, or None when none does.  The value is a monotone function of q, so the test
        on the raw integers (a <= q <= b) keeps exactly the points the float64 test keeps."""
        k = self.axis
        s, o, sh = np.float64(scale), np.float64(offset), np.float64(self.shift[k])
        lo, hi = np.float64(self.lo), np.float64(self.hi)

        def f(q):
            return (np.float64(q) * s + o) - sh

        def first(pred):   # the smallest int32 q with pred(q), pred monotone; 2**31 if none
            a, b = -(1 << 31), 1 << 31
            while a < b:
                m = (a + b) // 2
                if pred(m):
                    b = m
                else:
                    a = m + 1
            return a
        if s > 0:
            qa, qb = first(lambda q: f(q) >= lo), first(lambda q: f(q) > hi) - 1
        else:
            qa, qb = first(lambda q: f(q) <= hi), first(lambda q: f(q) < lo) - 1
        return (qa, qb) if qa <= qb else None

    def slab_of_local(self, index: np.ndarray, local: np.ndarray, total: int, nonfinite: int = 0) -> Slab:
        """The :class:`Slab` of the points ``index`` with (n, 3) local coordinates ``local``
        (they passed the test)."""
        u, v, d = self.coords(local)
        return Slab(self.plane, self.dmin, self.dmax, u, v, d, index, int(total), int(nonfinite))

    # -- block by block ------------------------------------------------------------------------
    def _block_dtype(self, local):
        return np.float32 if (local.dtype == np.float32 and not np.any(self.shift)) else np.float64

    def block(self, start: int, local: np.ndarray, inside: bool = False):
        """The window's points of one block of (n, 3) local coordinates (float64 or float32)
        of the points ``start .. start + n``: ``(index, u, v, d, nonfinite)``.
        ``inside``: the whole block is known to lie in the window (skip the test)."""
        m = len(local)
        bad = 0
        if inside:
            idx = np.arange(m, dtype=np.int64)
            fin = np.isfinite(local).all(axis=1)
            if not fin.all():
                bad += int(m - fin.sum())
                idx = idx[fin]
        else:
            dt = self._block_dtype(local)
            raw = self.raw_values({k: np.asarray(local[:, k], dtype=dt) for k in self.columns})
            bad += m - int(np.count_nonzero(np.isfinite(raw)))
            idx = np.flatnonzero(self.inside(raw))
            if self.axis is not None and len(idx):
                fin = np.isfinite(local[idx]).all(axis=1)
                if not fin.all():
                    bad += int(len(fin) - fin.sum())
                    idx = idx[fin]
        u, v, d = self.coords(local[idx])
        return idx + int(start), u, v, d, bad

    def assemble(self, parts: list, total: int, extra_nonfinite: int = 0) -> Slab:
        """One :class:`Slab` of the :meth:`block` results ``parts`` (emptied on the way)."""
        parts[:] = [p for p in parts if p is not None]  # in place: the caller keeps no references
        # filled part by part, each part released once copied: peak memory is the slab
        # plus one part, not twice the slab (a billion-point site has ~50 M slab points)
        n = sum(len(p[0]) for p in parts)
        index = np.empty(n, np.int64)
        u = np.empty(n)
        v = np.empty(n)
        d = np.empty(n, np.float32)
        bad = 0
        pos = 0
        parts.reverse()
        while parts:
            p = parts.pop()
            m = len(p[0])
            index[pos:pos + m], u[pos:pos + m], v[pos:pos + m], d[pos:pos + m] = p[0], p[1], p[2], p[3]
            bad += p[4]
            pos += m
            del p
        return Slab(self.plane, self.dmin, self.dmax, u, v, d, index, int(total), int(bad + extra_nonfinite))


# -- stored integers ------------------------------------------------------------------------
def scaled_local(q: np.ndarray, scale: float, offset: float, shift: float) -> np.ndarray:
    """Local float64 values of stored integers: q × scale + offset in float64 (the LAS rule,
    the same operations as a reader's file coordinates), then − shift."""
    out = np.multiply(q, scale, dtype=np.float64)
    out += offset
    if shift != 0.0:
        out -= shift
    return out


class IntWindow:
    """A :class:`LocalWindow` over stored integer coordinates (LAS/LAZ records): which
    points of a chunk of records pass, tested on the raw integers for axis planes
    (:meth:`LocalWindow.int_window`) and on the float64 values otherwise."""

    def __init__(self, lw: LocalWindow, scales, offsets):
        self.lw = lw
        self.scales = [float(x) for x in scales]
        self.offsets = [float(x) for x in offsets]
        self.columns = lw.columns
        self.qwin = lw.int_window(self.scales[lw.axis], self.offsets[lw.axis]) if lw.axis is not None else None
        #: an axis plane whose window no stored integer can meet
        self.empty = lw.axis is not None and self.qwin is None

    def match(self, cols: dict) -> np.ndarray:
        """Positions (in the chunk) of the points whose integer columns ``cols`` (k -> array) pass."""
        lw = self.lw
        if lw.axis is not None:
            if self.qwin is None:
                return np.zeros(0, np.int64)
            v = cols[lw.axis]
            m = v >= self.qwin[0]
            m &= v <= self.qwin[1]
            return np.flatnonzero(m)
        vals = {k: scaled_local(cols[k], self.scales[k], self.offsets[k], lw.shift[k]) for k in self.columns}
        return np.flatnonzero(lw.inside(lw.raw_values(vals)))

    def local(self, q: np.ndarray) -> np.ndarray:
        """(n, 3) float64 local coordinates of (n, 3) stored integers."""
        out = np.empty(q.shape, dtype=np.float64)
        for k in range(3):
            out[:, k] = scaled_local(q[:, k], self.scales[k], self.offsets[k], self.lw.shift[k])
        return out

    def local_bounds(self, lo: np.ndarray, hi: np.ndarray):
        """Exact local bounds of chunks from the (…, 3) bounds of their stored integers."""
        a = self.local(np.asarray(lo, dtype=np.int64).reshape(-1, 3))
        b = self.local(np.asarray(hi, dtype=np.int64).reshape(-1, 3))
        return np.minimum(a, b), np.maximum(a, b)


# -- reading points ------------------------------------------------------------------------
def column_values(cols, shift, used, s0: int, e: int, bufs: dict) -> dict:
    """Local values (file − shift) of the columns ``used`` for points [s0, e).

    Each column chunk is copied into a small contiguous buffer (kept in
    ``bufs`` between calls): file records are often 15 or 27 bytes long, and
    NumPy is 3-4x slower on such unaligned strided data.  float32 columns stay
    float32 unless a shift applies."""
    vals = {}
    for k in used:
        c = cols[k]
        dt = np.float64 if (c.dtype.itemsize > 4 or shift[k] != 0.0) else np.float32
        buf = bufs.get(k)
        if buf is None or buf.dtype != dt:
            buf = bufs[k] = np.empty(SCAN_CHUNK, dtype=dt)
        v = buf[:e - s0]
        np.copyto(v, c[s0:e], casting="unsafe")
        if shift[k] != 0.0:
            v -= shift[k]
        vals[k] = v
    return vals


def column_pass(source, window: LocalWindow, keep: Callable[[np.ndarray, int], object],
                progress: ProgressFn = None, workers: Optional[int] = None, message: str = "selecting slab"):
    """One threaded pass over ``source``'s coordinate columns in chunks of
    :data:`SCAN_CHUNK` points: per chunk the raw values of ``window`` (the
    coordinate along the normal for axis planes) and ``keep(raw, start)``.

    Returns ``(results, total, nonfinite)``: for each range of the source, in
    file order, the list of what ``keep`` returned for its chunks; the number of
    points; the number of non-finite raw values."""
    workers = SCAN_WORKERS if workers is None else workers
    shift = source.shift
    cols = source.columns()
    total = len(cols[0])
    release = getattr(source, "release", None)

    def scan_range(a, b):
        bufs = {}
        out = []
        bad = 0
        for s0 in range(a, b, SCAN_CHUNK):
            e = min(b, s0 + SCAN_CHUNK)
            raw = window.raw_values(column_values(cols, shift, window.columns, s0, e, bufs))
            bad += (e - s0) - int(np.count_nonzero(np.isfinite(raw)))
            out.append(keep(raw, s0))
            if release is not None and (s0 // SCAN_CHUNK) % 8 == 7:
                release(max(a, s0 - 7 * SCAN_CHUNK), e)       # memory-mapped pages of 8 chunks
        if release is not None:
            release(a, b)
        return out, bad

    parts = max(1, min(4 * workers, total // SCAN_CHUNK + 1))
    bounds = np.linspace(0, total, parts + 1).astype(np.int64)
    ranges = [(int(bounds[i]), int(bounds[i + 1])) for i in range(parts)]
    results = []
    if workers > 1 and parts > 1:
        with ThreadPoolExecutor(workers) as pool:
            futs = [pool.submit(scan_range, a, b) for a, b in ranges]
            for k, f in enumerate(futs):
                results.append(f.result())
                if progress is not None:
                    progress((k + 1) / parts, message)
    else:
        for k, (a, b) in enumerate(ranges):
            results.append(scan_range(a, b))
            if progress is not None:
                progress((k + 1) / parts, message)
    return [r[0] for r in results], total, int(sum(r[1] for r in results))


def _joined(parts: list) -> np.ndarray:
    parts = [p for p in parts if len(p)]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def select_from_columns(source, window: SlabWindow, progress: ProgressFn = None) -> Slab:
    """The slab query on a source with coordinate columns (see the module docstring).
    Of a thinned window, only the core's points and the kept ones beyond are read."""
    lw = window.in_local(source.shift)
    core = window.core_window().in_local(source.shift) if window.thinned else None

    def keep(raw, start):
        m = lw.inside(raw)
        if core is None:
            return np.flatnonzero(m) + start
        c = core.inside(raw)
        return np.flatnonzero(m & c) + start, np.flatnonzero(m & ~c) + start

    results, total, bad = column_pass(source, lw, keep, progress)
    if core is None:
        slab = lw.from_index(source, _joined([i for r in results for i in r]), total, bad)
    else:
        inner = lw.from_index(source, _joined([i[0] for r in results for i in r]), total, bad)
        beyond = _joined([i[1] for r in results for i in r])
        step = int(window.thin(inner.u, inner.v, inner.d, len(beyond)))
        slab = joined_slabs(inner, lw.from_index(source, beyond[::max(1, step)], total, 0))
        slab.thinned = True
    release = getattr(source, "release", None)
    if release is not None:
        release(0, total)                 # the pages the gather touched
    return slab


def joined_slabs(a: Slab, b: Slab) -> Slab:
    """The points of two answers of the same window, ``a``'s then ``b``'s."""
    return Slab(a.plane, a.dmin, a.dmax, np.concatenate([a.u, b.u]), np.concatenate([a.v, b.v]),
                np.concatenate([a.d, b.d]), np.concatenate([a.index, b.index]), a.total_points,
                a.nonfinite + b.nonfinite)


def thin_beyond(slab: Slab, window: SlabWindow) -> Slab:
    """A thinned ``window``'s rule applied to ``slab``, the answer of a source that read every
    point of the window (a no-op when the source thinned it, or the window is plain)."""
    if not window.thinned or slab.thinned:
        return slab
    lo, hi = window.core[0] - CORE_MARGIN, window.core[1] + CORE_MARGIN
    inner = (slab.d >= lo) & (slab.d <= hi)
    beyond = np.flatnonzero(~inner)
    step = max(1, int(window.thin(slab.u[inner], slab.v[inner], slab.d[inner], len(beyond))))
    if step > 1:
        inner[beyond[::step]] = True
        slab = slab.subset(inner)
    slab.thinned = True
    return slab


def scan_blocks(blocks, part: Callable, total: int, progress: ProgressFn = None) -> list:
    """``part(key, local)`` over ``(key, local xyz)`` blocks, computing one block while
    the next is read (reading and decompressing release the GIL in laspy/lazrs/NumPy)."""
    parts = []
    with ThreadPoolExecutor(1) as pool:
        pending = None
        done = 0
        for key, local in blocks:
            fut = pool.submit(part, key, local)
            if pending is not None:
                parts.append(pending.result())
            pending = fut
            done += len(local)
            if progress is not None and total:
                progress(min(1.0, done / total), "selecting slab")
        if pending is not None:
            parts.append(pending.result())
    return parts


# -- the query ------------------------------------------------------------------------------
def select_points(cloud, plane: Plane, dmin: float, dmax: float, progress: ProgressFn = None) -> Slab:
    """Points of ``cloud`` (a source or a :class:`PointCloud`) whose signed distance to
    ``plane`` lies in [dmin, dmax]: ``cloud.select(SlabWindow(plane, dmin, dmax))``."""
    return cloud.select(SlabWindow(plane, float(dmin), float(dmax)), progress=progress)


def select_slab(cloud, plane: Plane, thickness: float, progress: ProgressFn = None) -> Slab:
    """The slab of thickness t: points with |signed distance| <= thickness / 2."""
    return cloud.select(SlabWindow.centred(plane, thickness), progress=progress)


def split_windows(big: Slab, planes: Sequence[Plane], half: float) -> List[Slab]:
    """Slabs |d| <= ``half`` of parallel ``planes`` from one slab ``big`` of the first
    plane that covers them all (offsets along its normal)."""
    p0 = big.plane
    out = []
    d64 = big.d.astype(np.float64)
    for p in planes:
        o = float(np.dot(p.origin - p0.origin, p0.normal))
        keep = np.abs(d64 - o) <= half
        shift_uv = p.origin - p0.origin
        du, dv = float(shift_uv @ p0.u), float(shift_uv @ p0.v)
        out.append(Slab(p, -half, half, big.u[keep] - du, big.v[keep] - dv, (d64[keep] - o).astype(np.float32),
                        big.index[keep], big.total_points, big.nonfinite))
    return out


def window_slab(slab: Slab, window: SlabWindow) -> Optional[Slab]:
    """``slab`` narrowed to ``window`` (same plane, a window inside the slab's), else None."""
    if window.dmin < slab.dmin or window.dmax > slab.dmax:
        return None
    keep = (slab.d >= window.dmin) & (slab.d <= window.dmax)
    return slab.subset(keep, window.dmin, window.dmax)
