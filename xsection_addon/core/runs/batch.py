"""Batch sections — many planes, many tiles of a site — on one process or a Dask cluster.

The work splits into **tiles** (a run of cells of a ``.xsidx`` index, a range
of points of any other file; several files are the tiles of one site).  A tile
task reads its points once and, for every plane whose slab it touches, returns
a *partial raster*: a sparse per-pixel table on the plane's global pixel
lattice (``col = floor(u / p)``, ``row = floor(−v / p)``) holding, per pixel,
the point count and the sums of the points' in-pixel offsets and signed
distances.  Those sums are additive, so the partial rasters of all tiles are
combined per plane (OR for the raw raster, + for the sums) in a fixed tile
order, and the result does not depend on how the site was cut or how many
workers ran it.

**Why the image pipeline runs once per plane, after the combine.** Closing,
hole filling, ground bridging and the sub-pixel trim look at neighbourhoods
(up to metres wide): a tile boundary would need halos of unknown width, and a
cavity crossing two tiles would be filled by neither.  So only the raw raster
(stage 1) is tiled; stages 2–8 run once per plane on the combined raster,
exactly as :func:`core.section.pipeline.run_section` runs them.  The boundary
correction works on per-pixel sums of the points (count, offsets from the
pixel centre, signed distance: :class:`core.section.post.PixelStats`), which is what
the tiles add up, so it is exact without ever holding the points: memory is
O(pixels), not O(points).

The frame of a plane is its explicit ``frame`` or the robust extent of the
combined raster (the 0.1 %/99.9 % rule of :func:`core.section.raster.robust_bounds`,
on the pixel histogram), plus the margin.

``--auto`` and the context fill need the slab's points and are not supported
here (a one-line error says so).
"""
from __future__ import annotations

import json
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..cloud import CloudSource
from ..errors import XSectionError
from ..io.readers.stream import BLOCK
from ..section.plane import Plane, parse_plane, parse_vector
from ..section.raster import EXTENT_TRIM, EXTENT_WIDEN, make_frame
from ..section.slab import SlabWindow

#: points per tile task (other than index cells, which group to about this)
TILE_POINTS = 8_000_000


@dataclass
class PlaneJob:
    name: str
    plane: Plane
    thickness: float
    frame: Optional[Tuple[float, float, float, float]] = None


def load_planes(spec, default_thickness: float = 0.5) -> List[PlaneJob]:
    """Planes from a JSON file or an already parsed list.

    ``[{"name": "plan_1m", "plane": "z=1.0"}, {"origin": [x, y, z], "normal": [..], "up": [..]},
    {"plane": "y=3", "thickness": 0.3, "frame": [umin, vmin, umax, vmax]}]`` or
    ``{"planes": [...]}``; also ``{"series": {"axis": "z", "from": 0.5, "to": 3.0, "step": 0.5}}``.
    """
    if isinstance(spec, (str, os.PathLike)):
        try:
            with open(spec) as f:
                spec = json.load(f)
        except OSError as exc:
            raise XSectionError(f"cannot read the planes file: {exc}")
        except ValueError as exc:
            raise XSectionError(f"the planes file is not valid JSON: {exc}")
    if not isinstance(spec, (dict, list)):
        raise XSectionError("the planes file must hold a list of planes or an object with 'planes'/'series'")
    entries = spec.get("planes", []) if isinstance(spec, dict) else spec
    if isinstance(spec, dict) and "series" in spec:
        entries = list(entries) + _series_entries(spec["series"])
    if not isinstance(entries, list) or not entries:
        raise XSectionError("the planes file lists no planes")
    jobs = []
    names = set()
    for i, e in enumerate(entries):
        try:
            job = _job(i, e, default_thickness)
        except (TypeError, ValueError, OverflowError) as exc:
            raise XSectionError(f"plane {i + 1}: cannot read {_short(e)}: {exc}")
        if job.name in names:
            raise XSectionError(f"plane {i + 1}: the name '{job.name}' is repeated")
        names.add(job.name)
        jobs.append(job)
    return jobs


def _short(e) -> str:
    text = json.dumps(e, default=str)
    return text if len(text) < 80 else text[:77] + "..."


def _series_entries(s) -> list:
    """The planes of a planes file's ``series`` (checked as ``series --from/--to/--step``)."""
    from .series import series_values
    if not isinstance(s, dict):
        raise XSectionError("the planes file's series must be an object with axis, from, to and step")
    try:
        start, stop, step = float(s["from"]), float(s["to"]), float(s["step"])
    except (KeyError, ValueError, TypeError):
        raise XSectionError("a series needs axis, from, to and step (numbers)")
    axis = s.get("axis", "z")
    if axis not in ("x", "y", "z"):
        raise XSectionError(f"a series axis must be x, y or z, got {axis!r}")
    extra = {"thickness": s["thickness"]} if "thickness" in s else {}
    return [{"plane": f"{axis}={v!r}", **extra} for v in series_values(start, stop, step)]


def _vec(v, what):
    if isinstance(v, str):
        return parse_vector(v, what)
    if not isinstance(v, (list, tuple)):
        raise XSectionError(f"{what} must be three numbers, got {v!r}")
    return parse_vector(",".join(str(float(x)) for x in v), what)


def _job(i: int, e, default_thickness: float) -> PlaneJob:
    """One entry of a planes file, checked: plane, thickness, folder name, frame."""
    from ..io.outdir import check_member
    if isinstance(e, str):
        e = {"plane": e}
    if not isinstance(e, dict):
        raise XSectionError(f"plane {i + 1}: expected an object or 'axis=value', got {_short(e)}")
    if "plane" in e:
        if not isinstance(e["plane"], str):
            raise XSectionError(f"plane {i + 1}: 'plane' must be text such as \"z=1.0\", got {_short(e['plane'])}")
        plane = parse_plane(e["plane"])
    elif "origin" in e and "normal" in e:
        plane = Plane.from_normal(_vec(e["origin"], "origin"), _vec(e["normal"], "normal"),
                                  _vec(e["up"], "up") if e.get("up") is not None else None)
    else:
        raise XSectionError(f"plane {i + 1}: give 'plane' (e.g. \"z=1.0\") or 'origin' and 'normal'")
    t = e.get("thickness", default_thickness)
    if isinstance(t, bool) or not isinstance(t, (int, float, str)):
        raise XSectionError(f"plane {i + 1}: thickness must be a number, got {_short(t)}")
    t = float(t)
    if not np.isfinite(t) or t <= 0:
        raise XSectionError(f"plane {i + 1}: thickness must be > 0")
    raw = e.get("name")
    if raw is not None and not isinstance(raw, str):
        raise XSectionError(f"plane {i + 1}: name must be text, got {_short(raw)}")
    name = raw or f"{i + 1:03d}_{plane.name}"
    if name.startswith(".") or "/" in name or "\\" in name:
        raise XSectionError(f"plane {i + 1}: name '{name}' is not a folder name")
    try:
        os.fsencode(name)
        check_member(name)
    except (XSectionError, UnicodeError):
        raise XSectionError(f"plane {i + 1}: name {name[:40]!r} is not a folder name "
                            f"(no NUL, '/', '..', at most 255 bytes)")
    fr = e.get("frame")
    frame = None
    if fr:
        if not isinstance(fr, (list, tuple)) or len(fr) != 4:
            raise XSectionError(f"plane {i + 1}: frame must be [umin, vmin, umax, vmax], got {_short(fr)}")
        frame = tuple(float(x) for x in fr)
        if not all(np.isfinite(frame)) or not (frame[2] > frame[0] and frame[3] > frame[1]):
            raise XSectionError(f"plane {i + 1}: frame must be finite with umax > umin and vmax > vmin")
    return PlaneJob(name, plane, t, frame)


# -- tiles ------------------------------------------------------------------------
_OPEN: Dict[str, CloudSource] = {}


def _source(path: str) -> CloudSource:
    """Open (once per process) a source for tile work; big streamed files use their index."""
    src = _OPEN.get(path)
    if src is None:
        from ..io.readers import open_cloud
        src = open_cloud(path)
        _OPEN[path] = src
    return src


def _effective(src):
    """The source tiles read: the spatial index standing in for a big file, or the file."""
    return src.spatial_index() or src


def plan_tiles(paths: Sequence[str], jobs: Sequence[PlaneJob], tile_points: int = TILE_POINTS) -> List[dict]:
    """The tile tasks of a site (only index cells some slab touches)."""
    tiles = []
    for path in paths:
        src = _source(path)
        idx = src.spatial_index()
        if idx is not None:
            touch = np.zeros(len(idx.cells), bool)
            for j in jobs:
                touch[idx.cells_for(SlabWindow.centred(j.plane, j.thickness))] = True
            ids = np.flatnonzero(touch)
            cur, n = [], 0
            for i in ids.tolist():
                c = int(idx.cells["count"][i])
                if cur and n + c > tile_points:
                    tiles.append({"path": path, "cells": cur})
                    cur, n = [], 0
                cur.append(i)
                n += c
            if cur:
                tiles.append({"path": path, "cells": cur})
        else:
            total = src.count
            step = max(BLOCK, (tile_points // BLOCK) * BLOCK)
            for a in range(0, total, step):
                tiles.append({"path": path, "range": [a, min(total, a + step)]})
    return tiles


def _tile_blocks(tile):
    """``(local xyz, shift, cell bounds or None)`` pieces of a tile."""
    src = _effective(_source(tile["path"]))
    if "cells" in tile:
        for run in src.runs(np.asarray(tile["cells"])):
            ids = run[3]
            lo = src.cells["lo"][ids].min(axis=0)
            hi = src.cells["hi"][ids].max(axis=0)
            yield src.read_block("xyz", run[0], run[1]), src.shift, (lo, hi)
        return
    a, b = tile["range"]
    for _, loc in src.local_blocks(a, b):
        yield loc, src.shift, None


def tile_partials(tile: dict, planes: List[dict]) -> List[Optional[dict]]:
    """The partial rasters of one tile, one per plane (None where the tile has no slab point).

    ``planes``: ``{"plane": Plane.to_dict(), "dmin", "dmax", "pixel"}``.  Runs on a worker.
    """
    jobs = [(Plane.from_dict(p["plane"]), float(p["dmin"]), float(p["dmax"]), float(p["pixel"])) for p in planes]
    acc: List[list] = [[] for _ in jobs]
    stats = [[0, 0] for _ in jobs]
    windows = {}
    for loc, shift, bounds in _tile_blocks(tile):
        key = tuple(shift)
        for j, (plane, a, b, p) in enumerate(jobs):
            lw = windows.get((j, key))
            if lw is None:
                lw = windows[(j, key)] = SlabWindow(plane, a, b).in_local(shift)
            if bounds is not None and not lw.touches(bounds[0][None], bounds[1][None])[0]:
                continue
            _, u, v, d, bad = lw.block(0, loc)
            stats[j][1] += bad
            if len(u) == 0:
                continue
            stats[j][0] += len(u)
            acc[j].append(_aggregate(u, v, d, p))
    out = []
    for j in range(len(jobs)):
        if not acc[j]:
            out.append({"points": 0, "nonfinite": stats[j][1], "table": None} if stats[j][1] else None)
            continue
        out.append({"points": stats[j][0], "nonfinite": stats[j][1], "table": _merge(acc[j])})
    return out


def _aggregate(u, v, d, p):
    """Per-pixel count and sums of one batch of slab points (sparse, sorted by key)."""
    fu = u / p
    fv = -v / p
    cu = np.floor(fu)
    cv = np.floor(fv)
    iu = cu.astype(np.int64)
    iv = cv.astype(np.int64)
    u0, v0 = int(iu.min()), int(iv.min())
    wu, wv = int(iu.max()) - u0 + 1, int(iv.max()) - v0 + 1
    if wu * wv <= max(4 * len(u), 1 << 20):
        # dense bins over the points' pixel box: O(n), no sort
        flat = (iu - u0) * wv + (iv - v0)
        n = np.bincount(flat, minlength=wu * wv)
        occ = np.flatnonzero(n)
        key = ((occ // wv + u0) << 32) | ((occ % wv + v0) & 0xFFFFFFFF)
        inv = None
    else:
        key, inv = np.unique((iu << 32) | (iv & 0xFFFFFFFF), return_inverse=True)
    if inv is None:
        def s(w):
            return np.bincount(flat, weights=w, minlength=wu * wv)[occ]
        return {"key": key, "n": n[occ].astype(np.int64), "sdx": s(fu - cu - 0.5), "sdy": s(fv - cv - 0.5),
                "sd": s(d.astype(np.float64))}
    m = len(key)
    return {"key": key, "n": np.bincount(inv, minlength=m).astype(np.int64),
            "sdx": np.bincount(inv, weights=fu - cu - 0.5, minlength=m),
            "sdy": np.bincount(inv, weights=fv - cv - 0.5, minlength=m),
            "sd": np.bincount(inv, weights=d.astype(np.float64), minlength=m)}


def _merge(tables: Sequence[dict]) -> dict:
    tables = [t for t in tables if t is not None]
    if len(tables) == 1:
        return tables[0]
    key = np.concatenate([t["key"] for t in tables])
    uk, inv = np.unique(key, return_inverse=True)
    m = len(uk)
    out = {"key": uk}
    for f in ("n", "sdx", "sdy", "sd"):
        w = np.concatenate([t[f] for t in tables]).astype(np.float64)
        out[f] = np.bincount(inv, weights=w, minlength=m)
    out["n"] = np.round(out["n"]).astype(np.int64)
    return out


def combine(partials: Sequence[Optional[dict]]) -> Optional[dict]:
    """Combine one plane's partial rasters (in the given, fixed, order)."""
    got = [p for p in partials if p is not None]
    if not got:
        return None
    tables = [p["table"] for p in got if p["table"] is not None]
    return {"points": sum(p["points"] for p in got), "nonfinite": sum(p["nonfinite"] for p in got),
            "table": _merge(tables) if tables else None}


# -- one plane from its combined raster ------------------------------------------------
def _robust(idx: np.ndarray, w: np.ndarray) -> Tuple[float, float]:
    """Pixel-index extent by the rule of raster.robust_bounds, on a weighted histogram."""
    order = np.argsort(idx, kind="stable")
    idx, w = idx[order], w[order]
    lo, hi = float(idx[0]), float(idx[-1] + 1)
    n = int(w.sum())
    if n < 200:
        return lo, hi
    cw = np.cumsum(w)
    k = max(1, int(n * EXTENT_TRIM))
    qlo = float(idx[np.searchsorted(cw, k + 1)]) + 0.5
    qhi = float(idx[np.searchsorted(cw, n - k)]) + 0.5
    span = max(qhi - qlo, 1e-9)
    return max(lo, qlo - EXTENT_WIDEN * span), min(hi, qhi + EXTENT_WIDEN * span)


def finish_plane(job: PlaneJob, combined: Optional[dict], params, sources: Sequence[dict]):
    """One plane from its combined partial raster: the pipeline's :func:`section`
    from stage 2 on → SectionResult."""
    from ..section.params import SectionParams
    from ..section.pipeline import SectionRequest, SlabRaster, section
    from ..section.post import PixelStats
    t0 = time.perf_counter()
    p = params.pixel
    if combined is None or combined["table"] is None:
        total = sum(s["points"] for s in sources)
        raise XSectionError(f"empty slab for plane '{job.name}': no points within ±{job.thickness / 2:g} m "
                            f"(the site has {total} points)")
    tab = combined["table"]
    ku = (tab["key"] >> 32).astype(np.int64)
    kv = (tab["key"] & 0xFFFFFFFF).astype(np.int64)
    kv = np.where(kv >= 1 << 31, kv - (1 << 32), kv)
    n = tab["n"]
    reach = params.k * params.depth
    margin = max(params.margin, (reach + 3) * p)
    bounds = job.frame or params.frame
    if bounds is None:
        u_lo, u_hi = _robust(ku, n)
        r_lo, r_hi = _robust(kv, n)
        # pixel indices -> plane metres (rows grow downwards: v = -row * p)
        frame = make_frame(np.array([u_lo * p, u_hi * p]), np.array([-r_hi * p, -r_lo * p]), p, margin,
                           pixel_budget=params.pixel_budget, force=params.force)
    else:
        frame = make_frame(None, None, p, bounds=bounds, pixel_budget=params.pixel_budget, force=params.force)
    c0 = int(round(frame.u0 / p))
    r0 = int(round(-frame.v0 / p))
    col, row = ku - c0, kv - r0
    inside = (col >= 0) & (col < frame.width) & (row >= 0) & (row < frame.height)
    warnings = []
    if not inside.any():
        raise XSectionError(f"plane '{job.name}': no slab points fall inside the frame")
    out_pts = int(n[~inside].sum())
    if out_pts:
        warnings.append(f"{out_pts} slab points lie outside the frame (far outliers or an explicit "
                        f"frame) and were left out")
    if combined["nonfinite"]:
        warnings.append(f"dropped {combined['nonfinite']} points with NaN/inf coordinates")
    col, row, n_in = col[inside], row[inside], n[inside]
    raw = np.zeros(frame.shape, np.uint8)
    raw[row, col] = 255
    timings: Dict[str, float] = {"raster": round(time.perf_counter() - t0, 6)}
    # the trim works on per-pixel sums, which is exactly what the tiles added up
    pstats = PixelStats.from_sums(frame, col, row, n_in, tab["sdx"][inside], tab["sdy"][inside],
                                  tab["sd"][inside]) if params.subpixel else None
    src_info = {"path": ";".join(s["path"] for s in sources), "format": ",".join(sorted({s["format"] for s in sources})),
                "points": int(sum(s["points"] for s in sources)),
                "shift": sources[0]["shift"] if len(sources) == 1 else None, "batch": True}
    raster = SlabRaster(frame, raw, pstats, job.thickness, params.k, params.depth, int(combined["points"]),
                        src_info, outside=out_pts, nonfinite=int(combined["nonfinite"]),
                        stats={"occupied_pixels": int(len(col))}, warnings=warnings, timings=timings)
    eff = SectionParams(**{**params.as_dict(), "thickness": job.thickness,
                           "frame": [frame.u0, frame.v1, frame.u1, frame.v0]})
    return section(SectionRequest(None, job.plane, eff, context_fill=False, raster=raster))


# -- the whole batch -----------------------------------------------------------------
@dataclass
class BatchResult:
    results: "OrderedDict[str, object]"
    tiles: int
    seconds: float
    workers: str
    written: Dict[str, str] = field(default_factory=dict)


def run_batch(paths: Sequence[str], jobs: Sequence[PlaneJob], params, out_dir: Optional[str] = None,
              scheduler: Optional[str] = None, workers: int = 0, tile_points: int = TILE_POINTS,
              client=None, progress=None) -> BatchResult:
    """Section every plane of ``jobs`` through the site made of the files ``paths``.

    ``workers`` = 0 and no ``scheduler``/``client``: one process (the reference).
    ``workers`` = N: a local Dask cluster of N worker processes.  ``scheduler``:
    the address of a running Dask scheduler (``tcp://host:8786``), whose workers
    must import xsection_addon and see ``paths`` at the same locations.
    """
    if params.auto:
        raise XSectionError("--auto is not supported by batch (it needs every slab point); give K and n")
    if params.context:
        raise XSectionError("the context fill is not supported by batch")
    params.validate()
    t0 = time.perf_counter()
    paths = [os.path.abspath(p) for p in paths]
    for p in paths:
        _source(p)  # errors early, in this process
    tiles = plan_tiles(paths, jobs, tile_points)
    payload = [{"plane": j.plane.to_dict(), "dmin": -j.thickness / 2, "dmax": j.thickness / 2,
                "pixel": params.pixel} for j in jobs]
    sources = []
    for p in paths:
        s = _source(p)
        sources.append({"path": p, "format": s.format, "points": int(s.count),
                        "shift": [float(x) for x in s.shift]})
    own_cluster = None
    label = "1 process"
    if client is None and (scheduler or workers):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - environment problem
            raise XSectionError(f"batch on a cluster needs dask.distributed (pip install distributed): {exc}")
        if scheduler:
            try:
                client = Client(scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise XSectionError(f"cannot reach the Dask scheduler at {scheduler}: {exc}")
            label = f"Dask scheduler {scheduler}"
        else:
            import logging
            own_cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(own_cluster)
            label = f"local Dask cluster, {workers} worker processes"
    elif client is not None:
        label = "Dask client"
    try:
        if client is not None:
            futs = client.map(tile_partials, tiles, planes=payload, pure=False)
            results = []
            for k, f in enumerate(futs):
                results.append(f.result())
                if progress is not None:
                    progress((k + 1) / max(1, len(futs)) * 0.8, "tiles")
        else:
            # one process: two threads (reads and NumPy release the GIL); results in tile order
            from concurrent.futures import ThreadPoolExecutor
            results = []
            with ThreadPoolExecutor(2) as pool:
                for k, r in enumerate(pool.map(lambda t: tile_partials(t, payload), tiles)):
                    results.append(r)
                    if progress is not None:
                        progress((k + 1) / max(1, len(tiles)) * 0.8, "tiles")
    finally:
        if own_cluster is not None:
            client.close()
            own_cluster.close()
    out = OrderedDict()
    written = {}
    for j, job in enumerate(jobs):
        res = finish_plane(job, combine([r[j] for r in results]), params, sources)
        res.timings["tiles_s"] = round(time.perf_counter() - t0, 3)
        out[job.name] = res
        if out_dir is not None:
            from ..io.export import write_section
            files = write_section(res, os.path.join(out_dir, job.name), stages=True)
            written[job.name] = os.path.dirname(files["mask.png"])
            out[job.name] = _Light(res)  # keep only what the summary needs
        if progress is not None:
            progress(0.8 + 0.2 * (j + 1) / len(jobs), "planes")
    return BatchResult(out, len(tiles), round(time.perf_counter() - t0, 3), label, written)


class _Light:
    """What is left of a written SectionResult: its numbers, not its images."""

    def __init__(self, res):
        self.plane, self.frame, self.stats, self.slab_points = res.plane, res.frame, res.stats, res.slab_points
        self.warnings = res.warnings
        self.mask = None
