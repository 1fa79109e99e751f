"""Exact nearest-neighbour distances with a grid hash, in NumPy.

No KD-tree (SciPy is not among the extension's bundled wheels): points are
binned into cubic cells of side ``h``, sorted by cell, and each query looks at
the 3^D cells around its own.  Every point closer than ``h`` lies in one of
them, so a distance found ≤ ``h`` is exact.  Queries whose best candidate is
farther (isolated points, far outliers) are resolved again with cells four
times larger, until every query has its exact nearest neighbour.

The work is vectorised per *cell*, not per point: the 3^D neighbour look-ups
are done once for every occupied cell and shared by the points inside it, and
candidate pairs are expanded in chunks of at most :data:`PAIR_BUDGET`, so the
memory stays bounded.  ``h`` is chosen so that an occupied cell holds about
:data:`TARGET_OCCUPANCY` points.

Times for the two real scans (138 k and 1.42 M points) are measured by
``benchmarks/density.py`` (``density_real`` block of docs/benchmarks.md).
"""
from __future__ import annotations

import itertools
from typing import Optional

import numpy as np

#: candidate pairs expanded at once (memory: ~24 bytes each)
PAIR_BUDGET = 1_000_000
#: points per occupied cell the cell size aims at
TARGET_OCCUPANCY = 3.0
#: growth of the cell size for the queries left unresolved
GROWTH = 4.0
#: below this many query x point comparisons, the rest is done by brute force
BRUTE_PAIRS = 40_000_000


def _cell_keys(ci: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Integer key per cell index row.  Exact (linear) when the grid's cell count
    fits in int64; otherwise a multiplicative hash — a collision only adds
    candidates, it never loses one, so results stay exact."""
    if float(np.prod(dims.astype(np.float64))) < 2.0 ** 62:
        key = ci[:, 0].astype(np.int64)
        stride = np.int64(1)
        for k in range(1, ci.shape[1]):
            stride = stride * np.int64(dims[k - 1])
            key = key + ci[:, k].astype(np.int64) * stride
        return key
    mult = (np.int64(-7046029254386353131), np.int64(-4658895280553007687), np.int64(-7723592293110705685))
    with np.errstate(over="ignore"):
        key = np.zeros(len(ci), np.int64)
        for k in range(ci.shape[1]):
            key = (key ^ ci[:, k].astype(np.int64)) * mult[k]
    return key


def choose_cell(xyz: np.ndarray, target: float = TARGET_OCCUPANCY) -> float:
    """A cell size at which occupied cells hold about ``target`` points.

    Starts from the robust volume per point and corrects twice, assuming the
    points lie on surfaces (occupancy ∝ h²), which is what scans are.
    """
    from .section.raster import robust_bounds
    n, dim = xyz.shape
    span = np.array([np.subtract(*robust_bounds(xyz[:, k])[::-1]) for k in range(dim)])
    span = np.maximum(span, 1e-6 * max(span.max(), 1e-9) + 1e-12)
    h = float(np.prod(span) / n) ** (1.0 / dim)
    step = max(1, n // 400_000)
    sub = xyz[::step]
    lo = sub.min(axis=0)
    for _ in range(3):
        ci = np.floor((sub - lo) / h).astype(np.int64)
        dims = ci.max(axis=0) + 1
        occ = len(sub) / len(np.unique(_cell_keys(ci, dims)))
        occ *= step ** (2.0 / dim) if step > 1 else 1.0   # a subsample is sparser
        h *= float(np.sqrt(target / max(occ, 1e-9)))
    return h


def nn_distance(xyz: np.ndarray, index: Optional[np.ndarray] = None,
                cell: Optional[float] = None) -> np.ndarray:
    """Distance from each point (or each point in ``index``) to its nearest
    *other* point of ``xyz`` ((N, D) array, D = 2 or 3).

    Exact.  A duplicate point has distance 0.  Points with a NaN/inf
    coordinate are not neighbours of anything and get NaN.  A cloud of one
    point gets inf.
    """
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] not in (2, 3):
        raise ValueError(f"expected (N, 2) or (N, 3) points, got {xyz.shape}")
    n, dim = xyz.shape
    queries = np.arange(n) if index is None else np.asarray(index, dtype=np.int64)
    out = np.full(len(queries), np.nan)
    finite = np.isfinite(xyz).all(axis=1)
    ref = np.flatnonzero(finite)
    if len(ref) == 0 or len(queries) == 0:
        return out
    pts = xyz[ref].astype(np.float64)
    lo = pts.min(axis=0)
    pts = (pts - lo).astype(np.float32)
    # position of each query in the finite reference set (-1: not finite)
    pos_of = np.full(n, -1, np.int64)
    pos_of[ref] = np.arange(len(ref))
    qpos = pos_of[queries]
    todo = np.flatnonzero(qpos >= 0)
    if len(ref) == 1:
        out[todo] = np.inf
        return out
    h = float(cell) if cell else choose_cell(pts)
    extent = float(pts.max()) + 1.0
    while len(todo):
        if len(todo) * len(pts) <= BRUTE_PAIRS:      # a few isolated points left: compare with all
            out[todo] = np.sqrt(_nn_brute(pts, qpos[todo]).astype(np.float64))
            break
        best = _nn_level(pts, qpos[todo], h)
        done = best <= h * h
        last = h > extent * 2        # one cell spans everything: the answer is final
        if last:
            done[:] = True
        out[todo[done]] = np.sqrt(best[done].astype(np.float64))
        todo = todo[~done]
        h *= GROWTH
    return out


def _nn_brute(pts: np.ndarray, qpos: np.ndarray) -> np.ndarray:
    """Squared distance from pts[qpos] to the nearest other point, by comparing with all."""
    best = np.full(len(qpos), np.inf, np.float32)
    step = max(1, PAIR_BUDGET // max(len(qpos), 1))
    for s in range(0, len(pts), step):
        blk = pts[s:s + step]
        d2 = ((blk[None, :, :] - pts[qpos][:, None, :]) ** 2).sum(axis=2)
        own = (qpos >= s) & (qpos < s + len(blk))
        d2[np.flatnonzero(own), qpos[own] - s] = np.inf
        np.minimum(best, d2.min(axis=1), out=best)
    return best


def _nn_level(pts: np.ndarray, qpos: np.ndarray, h: float, workers: int = 2) -> np.ndarray:
    """Squared distance from pts[qpos] to the nearest other point among the
    3^D cells of side h around it (inf when there is none)."""
    n, dim = pts.shape
    ci = np.floor(pts / np.float32(h)).astype(np.int64)
    dims = ci.max(axis=0) + 3                    # room for the -1 / +1 neighbours
    ci += 1
    keys = _cell_keys(ci, dims)
    order = np.argsort(keys, kind="stable")
    skeys = keys[order]
    cols = [np.ascontiguousarray(pts[order, k]) for k in range(dim)]
    ucells, cstart, ccount = np.unique(skeys, return_index=True, return_counts=True)
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    # queries grouped by cell, in sorted-reference order
    qsp = np.sort(rank[qpos])                    # each query's own position in the sorted cloud
    qorder = np.argsort(rank[qpos], kind="stable")
    qcell = np.searchsorted(ucells, skeys[qsp])  # the cell row of each query
    cells, q_cell = np.unique(qcell, return_inverse=True)
    cci = ci[order[cstart[cells]]]               # cell index rows of the query cells
    offsets = np.array(list(itertools.product((-1, 0, 1), repeat=dim)), dtype=np.int64)
    j0 = len(offsets) // 2                       # the (0, 0, 0) offset
    # (offsets, cells) tables of the neighbour cells' first sorted position and size
    nb_start = np.zeros((len(offsets), len(cells)), np.int64)
    nb_count = np.zeros((len(offsets), len(cells)), np.int64)
    ckeys = ucells[cells]
    linear = float(np.prod(dims.astype(np.float64))) < 2.0 ** 62
    strides = np.cumprod(np.concatenate([[1], dims[:-1]])).astype(np.int64)
    for j, off in enumerate(offsets):
        nk = ckeys + int(off @ strides) if linear else _cell_keys(cci + off, dims)
        at = np.searchsorted(ucells, nk)
        np.minimum(at, len(ucells) - 1, out=at)
        hit = ucells[at] == nk
        np.multiply(cstart[at], hit, out=nb_start[j])
        np.multiply(ccount[at], hit, out=nb_count[j])
    per_cell = nb_count.sum(axis=0)
    per_query = per_cell[q_cell]                 # candidates per query
    # where each query's own pair sits inside its candidate list
    before_self = nb_count[:j0].sum(axis=0)[q_cell] + (qsp - cstart[cells][q_cell])
    csum = np.cumsum(per_query)
    bounds = [0]
    while bounds[-1] < len(qsp):
        a = bounds[-1]
        base = csum[a - 1] if a else 0
        bounds.append(max(a + 1, int(np.searchsorted(csum, base + PAIR_BUDGET, side="right"))))
    best = np.full(len(qsp), np.inf, np.float32)

    def chunk(a, b):
        rows = q_cell[a:b]
        cn = nb_count[:, rows].T.ravel()
        total = int(cn.sum())
        if not total:
            return
        st = nb_start[:, rows].T.ravel()
        cand = np.repeat((st - (np.cumsum(cn) - cn)).astype(np.int32), cn)
        cand += np.arange(total, dtype=np.int32)
        counts = per_query[a:b]
        d2 = None
        for c in cols:
            dq = np.repeat(c[qsp[a:b]], counts)
            dq -= c[cand]
            dq *= dq
            d2 = dq if d2 is None else np.add(d2, dq, out=d2)
        first = np.cumsum(counts) - counts
        d2[first + before_self[a:b]] = np.inf    # not its own neighbour
        nz = counts > 0
        out = np.full(b - a, np.inf, np.float32)
        out[nz] = np.minimum.reduceat(d2, first[nz])
        best[a:b] = out

    spans = list(zip(bounds[:-1], bounds[1:]))
    if workers > 1 and len(spans) > 1:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda s: chunk(*s), spans))
    else:
        for s in spans:
            chunk(*s)
    res = np.empty(len(qpos), np.float32)
    res[qorder] = best
    return res
