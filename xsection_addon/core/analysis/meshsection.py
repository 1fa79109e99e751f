"""The mesh-based reference section, in the same system as the point section.

The thesis compared its point-based sections with sections of a mesh cut in
MeshLab and registered by hand in GIMP (2–5 % estimated registration error).
Here the mesh is cut exactly and rasterised on the very same
:class:`~xsection_addon.core.section.raster.Frame` as the point section, so there is
no registration step at all.

1. **Cut** (:func:`slice_mesh`).  Every triangle that crosses the plane gives
   one segment.  Vertices exactly on the plane are handled by *symbolic
   perturbation*: a vertex counts as above when its signed distance is ≥ 0,
   so a triangle crosses when its vertices are not all on one side and then
   has exactly two crossing edges; no special cases, no tolerance.  Crossing
   points are computed once per mesh *edge* (keyed by its two vertex ids), so
   the two triangles sharing an edge share the identical point, and segments
   chain into loops by edge id, not by comparing floats.  Exact duplicate
   vertices are welded first (meshes exported per face have them).
2. **Chain** segments into closed loops and open chains.  A watertight,
   manifold mesh gives only loops.  An open chain means the plane passes
   through a hole or an open border of the surface; nodes where more than two
   segments meet (non-manifold edges) are counted.
3. **Orient**: a segment runs from its triangle's + → − edge to its − → +
   edge, which puts the solid on the left for outward normals (outer outlines
   counter-clockwise in (u, v), holes clockwise).  Each loop takes the
   direction most of its segments agree with, so a few flipped triangles do
   not spoil it.
4. **Fill** (:func:`fill_polygons`): a pixel is in the reference when its
   *centre* is inside — scanline crossings at every row's centre line
   (half-open in v, so a vertex on a scanline is counted once), accumulated
   along the row.  ``rule="nonzero"`` (default) fills the union of
   overlapping closed parts; ``"evenodd"`` ignores orientation.

Open borders (``open_mode``): ``"closed"`` fills the closed loops only (open
chains are reported, not filled); ``"join"`` joins the open chains end to end,
nearest ends first, and closes what is left by its chord — as a draughtsman
would close a broken outline.  ``evaluate_mesh`` reports both when open chains
exist.  See ``docs/evaluation.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from ..errors import XSectionError
from ..section.plane import Plane
from ..section.raster import Frame

OPEN_MODES = ("closed", "join")
RULES = ("nonzero", "evenodd")
#: joining open chains compares every pair of ends up to this many ends; above, chords only
JOIN_MAX_ENDS = 4000


# -- mesh clean-up ---------------------------------------------------------------------
def weld(vertices: np.ndarray, faces: np.ndarray):
    """Merge exactly coincident vertices; drop faces that become degenerate or
    touch a NaN/inf vertex.  Returns ``(vertices, faces, merged_count)``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    finite = np.isfinite(v).all(axis=1)
    if len(f):
        f = f[finite[f].all(axis=1)]
    # exact duplicates: sort rows lexicographically, mark where a row differs from the previous
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    sv = v[order]
    new = np.ones(len(v), bool)
    if len(v) > 1:
        new[1:] = np.any(sv[1:] != sv[:-1], axis=1) | ~np.isfinite(sv[1:]).all(axis=1)
    group = np.cumsum(new) - 1
    inv = np.empty(len(v), np.int64)
    inv[order] = group
    uniq = sv[new]
    merged = len(v) - len(uniq)
    f = inv[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, f[keep], int(merged)


# -- the cut -----------------------------------------------------------------------------------
@dataclass
class MeshSlice:
    """The exact section of a mesh by a plane, in plane coordinates (u, v)."""

    plane: Plane
    loops: List[np.ndarray]          # closed polygons (m, 2), oriented (solid on the left)
    chains: List[np.ndarray]         # open chains (m, 2), end points included
    stats: dict = field(default_factory=dict)
    joins: List[tuple] = field(default_factory=list)  # filled by polygons("join")

    @property
    def loop_areas(self) -> np.ndarray:
        return np.array([signed_area(p) for p in self.loops])

    @property
    def area(self) -> float:
        """Signed sum of the loop areas: the section's area for a consistently
        oriented watertight mesh (holes subtract)."""
        return float(self.loop_areas.sum()) if self.loops else 0.0

    def polygons(self, open_mode: str = "closed") -> List[np.ndarray]:
        if open_mode not in OPEN_MODES:
            raise XSectionError(f"unknown open-border mode '{open_mode}' (use {', '.join(OPEN_MODES)})")
        if open_mode == "closed" or not self.chains:
            return list(self.loops)
        joined, self.joins = join_chains(self.chains)
        return list(self.loops) + joined

    def to_dict(self) -> dict:
        return dict(self.stats)


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _length(poly: np.ndarray, closed: bool) -> float:
    d = np.diff(np.vstack([poly, poly[:1]]) if closed else poly, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


def slice_mesh(vertices: np.ndarray, faces: np.ndarray, plane: Plane,
               shift: Optional[np.ndarray] = None) -> MeshSlice:
    """Cut a triangle mesh by ``plane`` (see module doc).

    ``vertices`` are float64 local coordinates (file = local + ``shift``);
    ``faces`` (M, 3) vertex indices.  Returns loops and open chains in the
    plane's (u, v) metres.
    """
    shift = np.zeros(3) if shift is None else np.asarray(shift, dtype=np.float64)
    v, f, merged = weld(vertices, faces)
    o = plane.origin - shift
    d = (v - o) @ plane.normal
    pos = d >= 0.0                                   # symbolic perturbation: on-plane = above
    s = pos[f]
    n_pos = s.sum(axis=1)
    cut = (n_pos == 1) | (n_pos == 2)
    fc = f[cut]
    sc = s[cut]
    stats = {"vertices": int(len(v)), "faces": int(len(f)), "welded_vertices": merged,
             "faces_cut": int(len(fc))}
    if len(fc) == 0:
        stats.update(segments=0, loops=0, open_chains=0, open_length_m=0.0, nonmanifold_nodes=0)
        return MeshSlice(plane, [], [], stats)
    # for each cut triangle: the edge traversed + -> - (segment start) and - -> + (end)
    a, b = fc, np.roll(fc, -1, axis=1)               # edges (a_i -> b_i), i = 0, 1, 2
    sa, sb = sc, np.roll(sc, -1, axis=1)
    down = sa & ~sb                                  # + -> -
    up = ~sa & sb                                    # - -> +
    i_down = np.argmax(down, axis=1)
    i_up = np.argmax(up, axis=1)
    rows = np.arange(len(fc))
    e_start = np.stack([a[rows, i_down], b[rows, i_down]], axis=1)
    e_end = np.stack([a[rows, i_up], b[rows, i_up]], axis=1)
    edges = np.concatenate([e_start, e_end])
    edges.sort(axis=1)
    nv = np.int64(len(v))
    ukey, node = np.unique(edges[:, 0] * nv + edges[:, 1], return_inverse=True)
    uedges = np.stack([ukey // nv, ukey % nv], axis=1)
    node = node.reshape(-1)
    seg = np.stack([node[:len(fc)], node[len(fc):]], axis=1)
    # crossing point per unique edge: p = positive vertex, q = negative one
    e0, e1 = uedges[:, 0], uedges[:, 1]
    p_is0 = pos[e0]
    p = np.where(p_is0, e0, e1)
    q = np.where(p_is0, e1, e0)
    dp, dq = d[p], d[q]
    t = dq / (dq - dp)                               # dp >= 0 > dq, so 0 < t <= 1
    pts = v[q] + (v[p] - v[q]) * t[:, None]
    pts -= o
    uv = np.stack([pts @ plane.u, pts @ plane.v], axis=1)
    loops, chains, nonmanifold = _chain(seg, uv)
    stats.update(segments=int(len(seg)), loops=len(loops), open_chains=len(chains),
                 open_length_m=round(sum(_length(c, False) for c in chains), 4),
                 open_chain_lengths_m=[round(_length(c, False), 4) for c in chains[:50]],
                 nonmanifold_nodes=int(nonmanifold))
    sl = MeshSlice(plane, loops, chains, stats)
    stats["loop_area_m2"] = round(sl.area, 6)
    return sl


def _chain(seg: np.ndarray, uv: np.ndarray):
    """Walk segments (node pairs) into loops and open chains; orient each by the
    majority of its segments.  Returns (loops, chains, non-manifold nodes)."""
    S = len(seg)
    nn = len(uv)
    ends = seg.ravel()
    deg = np.bincount(ends, minlength=nn)
    order = np.argsort(ends, kind="stable")
    start = np.concatenate([[0], np.cumsum(deg)])
    inc = (order // 2).tolist()                      # incident segment ids, grouped by node
    start = start.tolist()
    seg_l = seg.tolist()
    used = [False] * S
    loops, chains = [], []

    def walk(n0, closed_ok):
        nodes, agree = [n0], 0
        cur = n0
        while True:
            nxt = None
            for k in range(start[cur], start[cur + 1]):
                sid = inc[k]
                if not used[sid]:
                    nxt = sid
                    break
            if nxt is None:
                return nodes, agree, False
            used[nxt] = True
            a, b = seg_l[nxt]
            if a == cur:
                agree += 1
                cur = b
            else:
                agree -= 1
                cur = a
            if cur == n0 and closed_ok:
                return nodes, agree, True
            nodes.append(cur)

    odd = np.flatnonzero(deg % 2 == 1).tolist()
    for n0 in odd:                                   # open chains start at odd nodes
        if all(used[inc[k]] for k in range(start[n0], start[n0 + 1])):
            continue
        nodes, agree, _ = walk(n0, False)
        if len(nodes) > 1:
            c = uv[nodes]
            chains.append(c if agree >= 0 else c[::-1])
    for sid in range(S):
        if used[sid]:
            continue
        nodes, agree, closed = walk(seg_l[sid][0], True)
        c = uv[nodes]
        if agree < 0:
            c = c[::-1]
        if closed:
            if len(nodes) >= 3:          # two segments between the same two nodes enclose nothing
                loops.append(c)
        elif len(nodes) > 1:
            chains.append(c)
    return loops, chains, int(np.count_nonzero(deg > 2))


def join_chains(chains: List[np.ndarray]):
    """Close open chains: join ends nearest first (each end once), then close
    what is still open by its chord.  Returns (polygons, joins) where joins
    lists (length_m, kind) of every connecting segment added."""
    C = len(chains)
    E = np.array([c[[0, -1]] for c in chains]).reshape(-1, 2)   # end 2i = start, 2i+1 = end
    partner = np.full(2 * C, -1)
    joins = []
    if 2 * C <= JOIN_MAX_ENDS:
        D = np.hypot(E[:, None, 0] - E[None, :, 0], E[:, None, 1] - E[None, :, 1])
        iu = np.triu_indices(2 * C, 1)
        for k in np.argsort(D[iu], kind="stable"):
            a, b = iu[0][k], iu[1][k]
            if partner[a] < 0 and partner[b] < 0:
                partner[a], partner[b] = b, a
    seen = np.zeros(C, bool)
    polys = []

    def run(e):
        """Walk from end e across chains and joins; returns (points, last end)."""
        parts = []
        while True:
            c = e // 2
            seen[c] = True
            pts = chains[c] if e % 2 == 0 else chains[c][::-1]
            parts.append(pts)
            other = e ^ 1
            nxt = partner[other]
            if nxt < 0 or seen[nxt // 2]:
                return parts, other, nxt
            joins.append((float(np.hypot(*(E[other] - E[nxt]))), "join"))
            e = nxt

    for e0 in np.flatnonzero(partner < 0).tolist():     # paths: start at a free end
        if seen[e0 // 2]:
            continue
        parts, last, _ = run(e0)
        joins.append((float(np.hypot(*(E[last] - E[e0]))), "chord"))
        polys.append(np.vstack(parts))
    for c in range(C):                                  # the rest are cycles of joins
        if seen[c]:
            continue
        parts, last, nxt = run(2 * c)
        joins.append((float(np.hypot(*(E[last] - E[2 * c]))), "join"))
        polys.append(np.vstack(parts))
    return polys, joins


# -- filling ----------------------------------------------------------------------------------------
def fill_polygons(polys: List[np.ndarray], frame: Frame, rule: str = "nonzero") -> np.ndarray:
    """0/255 mask of the pixels whose centre lies inside the polygons.

    Scanline at every row's centre: an edge crosses row r when
    min(v) ≤ v_r < max(v); the crossing toggles (even-odd) or adds the edge's
    winding (nonzero) at the first column whose centre is at or right of it.
    """
    if rule not in RULES:
        raise XSectionError(f"unknown fill rule '{rule}' (use {', '.join(RULES)})")
    H, W = frame.shape
    out = np.zeros((H, W), np.uint8)
    polys = [np.asarray(p, dtype=np.float64) for p in polys if len(p) >= 3]
    if not polys:
        return out
    a = np.concatenate(polys)
    b = np.concatenate([np.roll(p, -1, axis=0) for p in polys])
    p = frame.pixel
    # rows as continuous coordinates: y = (v0 - v) / p; row r's centre is y = r + 0.5
    ya, yb = (frame.v0 - a[:, 1]) / p, (frame.v0 - b[:, 1]) / p
    xa, xb = (a[:, 0] - frame.u0) / p, (b[:, 0] - frame.u0) / p
    wind = np.where(yb < ya, 1, -1)                  # v increasing = up the image
    lo, hi = np.minimum(ya, yb), np.maximum(ya, yb)
    # rows r with lo < r + 0.5 <= hi  (half-open in v: min(v) <= v_r < max(v))
    r0 = np.floor(lo - 0.5).astype(np.int64) + 1
    r1 = np.floor(hi - 0.5).astype(np.int64)
    r0 = np.maximum(r0, 0)
    r1 = np.minimum(r1, H - 1)
    cnt = np.maximum(r1 - r0 + 1, 0)
    keep = cnt > 0
    if not keep.any():
        return out
    xa, ya, xb, yb, wind, r0, cnt = (z[keep] for z in (xa, ya, xb, yb, wind, r0, cnt))
    total = int(cnt.sum())
    e = np.repeat(np.arange(len(cnt)), cnt)
    r = np.repeat(r0 - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
    yc = r + 0.5
    x = xa[e] + (yc - ya[e]) * (xb[e] - xa[e]) / (yb[e] - ya[e])
    c0 = np.clip(np.ceil(x - 0.5), 0, W).astype(np.int64)  # first centre at or right of x
    w = np.ones(total) if rule == "evenodd" else wind[e].astype(np.float64)
    acc = np.bincount(r * (W + 1) + c0, weights=w, minlength=H * (W + 1)).reshape(H, W + 1)
    run = np.cumsum(acc[:, :W], axis=1)
    inside = (np.rint(run).astype(np.int64) % 2 == 1) if rule == "evenodd" else (np.abs(run) > 0.5)
    out[inside] = 255
    return out


# -- evaluation ---------------------------------------------------------------------------------------
@dataclass
class MeshEvaluation:
    """Point section of a mesh's vertices against the exact section of its faces."""

    section: "object"                 # SectionResult of the vertices
    reference: np.ndarray             # 0/255 mesh section on section.frame
    metrics: dict                     # compare_masks(section.mask, reference)
    slice: MeshSlice
    open_mode: str
    rule: str
    alternative: Optional[dict] = None          # metrics with the other open mode
    reference_alternative: Optional[np.ndarray] = None
    warnings: List[str] = field(default_factory=list)
    boundary: Optional[object] = None           # evaluate.BoundaryDistances
    mode: str = "vertices"                      # "vertices": the mesh's own; "model": a cloud against it
    model: dict = field(default_factory=dict)   # the model's file, vertices, faces, shift (mode "model")

    @property
    def mask(self) -> np.ndarray:
        return self.section.mask

    def boundary_map(self) -> np.ndarray:
        from .evaluate import boundary_map
        return boundary_map(self.boundary, self.section.mask, self.reference)

    def boundary_histogram(self) -> np.ndarray:
        from .evaluate import boundary_histogram
        return boundary_histogram(self.boundary)

    def overlay(self) -> np.ndarray:
        from .evaluate import overlay
        return overlay(self.section.mask, self.reference)

    def to_dict(self) -> dict:
        f = self.section.frame
        p = f.pixel
        ref_px = int(np.count_nonzero(self.reference))
        d = {"iou": self.metrics["iou"], "intersection": self.metrics["intersection"],
             "fp": self.metrics["fp"], "fn": self.metrics["fn"], "union": self.metrics["union"],
             "precision": self.metrics["precision"], "recall": self.metrics["recall"],
             "counts_note": "pixels; fp = point section only (red), fn = mesh only (blue, the "
                            "thesis's 'TN'), intersection = both (green)",
             "reference": {"open_mode": self.open_mode, "rule": self.rule,
                           "pixels": ref_px, "area_m2": round(ref_px * p * p, 4),
                           "polygon_area_m2": round(self.slice.area, 4), **self.slice.to_dict()},
             "point_section": {"pixels": int(np.count_nonzero(self.section.mask)),
                               "area_m2": self.section.stats.get("section_area_m2"),
                               "slab_points": int(self.section.slab_points),
                               "parameters": self.section.params, "auto": self.section.auto,
                               "stats": self.section.stats},
             "mode": self.mode,
             "plane": self.section.plane.to_dict(), "geotransform": f.geotransform,
             "width": int(f.width), "height": int(f.height), "frame": f.to_dict(),
             "warnings": list(self.section.warnings) + list(self.warnings)}
        if self.model:
            d["reference"]["model"] = dict(self.model)
        if self.boundary is not None:
            d["boundary_distance"] = self.boundary.to_dict()
        joins = None
        if self.slice.joins:
            lens = [j[0] for j in self.slice.joins]
            joins = {"count": len(lens), "max_m": round(max(lens), 4), "total_m": round(sum(lens), 4)}
        if self.open_mode == "join" and joins:
            d["reference"]["joins"] = joins
        if self.alternative is not None:
            other = "join" if self.open_mode == "closed" else "closed"
            d["alternative"] = {"open_mode": other, **{k: self.alternative[k] for k in
                                                       ("iou", "intersection", "fp", "fn")}}
            if other == "join" and joins:
                d["alternative"]["joins"] = joins
        return d


#: files the evaluation writer owns in its output folder
EVALUATION_FILES = ("evaluation.json", "point_mask.png", "mesh_mask.png", "mesh_mask_*.png", "overlay.png",
                    "boundary.png", "boundary_histogram.png")


def write_evaluation(ev: MeshEvaluation, out_dir: str) -> Dict[str, str]:
    """Write ``evaluation.json``, both masks and the overlay into ``out_dir``
    atomically (docs/evaluation.md).  Returns name → path."""
    from ..io import png
    from ..io.outdir import write_files
    from .charts import encode_png
    d = ev.to_dict()
    files = {"point_mask.png": png.encode_gray(ev.mask), "mesh_mask.png": png.encode_gray(ev.reference),
             "overlay.png": encode_png(ev.overlay())}
    if ev.reference_alternative is not None:
        files[f"mesh_mask_{d['alternative']['open_mode']}.png"] = png.encode_gray(ev.reference_alternative)
    if ev.boundary is not None:
        files["boundary.png"] = encode_png(ev.boundary_map())
        files["boundary_histogram.png"] = encode_png(ev.boundary_histogram())
    files["evaluation.json"] = {"format": "xsection-evaluation", "format_version": 1,
                                "source": ev.section.source, **d,
                                "files": sorted(list(files) + ["evaluation.json"])}
    return write_files(out_dir, files, kind="evaluation")


def mesh_arrays(src):
    """(vertices float64 local, faces) of a source; XSectionError without faces."""
    faces = src.faces()
    if faces is None or len(faces) == 0:
        raise XSectionError(f"{src.path or 'the input'} has no faces: the mesh reference needs a "
                            f"mesh (PLY or OBJ with faces)")
    shift = src.shift
    cols = src.columns()
    verts = np.empty((len(cols[0]), 3), np.float64)
    for k in range(3):
        verts[:, k] = np.asarray(cols[k], dtype=np.float64) - shift[k]
    return verts, np.asarray(faces, dtype=np.int64)


def mesh_reference(src, plane: Plane, frame: Frame, open_mode: str = "closed",
                   rule: str = "nonzero"):
    """``(mask, MeshSlice)``: the mesh section of ``src`` on ``frame``."""
    verts, faces = mesh_arrays(src)
    sl = slice_mesh(verts, faces, plane, src.shift)
    return fill_polygons(sl.polygons(open_mode), frame, rule), sl


def evaluate_mesh(cloud, plane: Plane, params=None, open_mode: str = "closed",
                  rule: str = "nonzero", progress=None) -> MeshEvaluation:
    """Section a mesh's vertices (the point method) and cut its faces (the
    reference) on the same frame, and compare.

    ``cloud``: a path (PLY/OBJ with faces), a CloudSource or a PointCloud with
    ``faces`` (e.g. a Blender mesh object's vertices and triangles).
    ``params``: :class:`~xsection_addon.core.section.pipeline.SectionParams`.
    """
    from ..section.pipeline import as_source, run_section
    if open_mode not in OPEN_MODES:
        raise XSectionError(f"unknown open-border mode '{open_mode}' (use {', '.join(OPEN_MODES)})")
    if rule not in RULES:
        raise XSectionError(f"unknown fill rule '{rule}' (use {', '.join(RULES)})")
    src = as_source(cloud)
    verts, faces = mesh_arrays(src)
    res = run_section(src, plane, params, progress=progress)
    sl = slice_mesh(verts, faces, plane, src.shift)
    ref = fill_polygons(sl.polygons(open_mode), res.frame, rule)
    warnings = _cut_warnings(sl, res.frame, open_mode)
    return _evaluation(res, sl, ref, open_mode, rule, warnings)


def _cut_warnings(sl: MeshSlice, f: Frame, open_mode: str) -> List[str]:
    warnings = []
    if sl.stats["faces_cut"] == 0:
        warnings.append("the plane does not cut the mesh: the reference is empty")
    if sl.chains:
        warnings.append(f"the mesh is open along the cut: {len(sl.chains)} open chains, "
                        f"{sl.stats['open_length_m']:.3f} m (reference: open_mode={open_mode})")
    if sl.stats["nonmanifold_nodes"]:
        warnings.append(f"{sl.stats['nonmanifold_nodes']} non-manifold edges on the cut")
    allpts = np.concatenate(sl.loops + sl.chains) if (sl.loops or sl.chains) else np.zeros((0, 2))
    if len(allpts) and (allpts[:, 0].min() < f.u0 or allpts[:, 0].max() > f.u1
                        or allpts[:, 1].min() < f.v1 or allpts[:, 1].max() > f.v0):
        warnings.append("the mesh section extends beyond the point section's frame and is clipped")
    return warnings


def evaluate_model(cloud, mesh, plane: Plane, params=None, open_mode: str = "closed", rule: str = "nonzero",
                   seen_m: Optional[float] = None, progress=None) -> MeshEvaluation:
    """The point section of ``cloud`` against the exact cut of a separate triangle mesh
    ``mesh`` (IFC-derived, CAD, photogrammetry: any mesh with faces), on the same grid.

    ``cloud``: a point file, a CloudSource or a PointCloud; ``mesh``: a mesh file (PLY
    or OBJ with faces), a CloudSource or a PointCloud with ``faces``; both in the same
    coordinates (each with its own global shift).  The frame is the point section's
    own (the slab's robust extent plus the margin) widened to hold the model's cut, so
    neither is clipped, unless ``params.frame`` is given.  ``seen_m``: a model boundary
    pixel counts as seen when slab points lie within this many metres
    (:data:`.evaluate.SEEN_M`, 5 cm).  ``mode`` of the result is ``"model"``.
    """
    from ..section.params import SectionParams
    from ..section.pipeline import as_source, run_section
    if open_mode not in OPEN_MODES:
        raise XSectionError(f"unknown open-border mode '{open_mode}' (use {', '.join(OPEN_MODES)})")
    if rule not in RULES:
        raise XSectionError(f"unknown fill rule '{rule}' (use {', '.join(RULES)})")
    if seen_m is not None and not (np.isfinite(seen_m) and seen_m >= 0):
        raise XSectionError(f"the 'seen' distance must be >= 0 metres, got {seen_m}")
    msrc = as_source(mesh)
    verts, faces = mesh_arrays(msrc)
    sl = slice_mesh(verts, faces, plane, msrc.shift)
    polys = sl.polygons(open_mode)
    src = as_source(cloud)
    params = SectionParams() if params is None else params
    if params.frame is None:
        params = _frame_with_model(src, plane, params, polys)
    res = run_section(src, plane, params, progress=progress)
    ref = fill_polygons(polys, res.frame, rule)
    model = {"path": msrc.path or "", "format": getattr(msrc, "format", ""), "vertices": int(len(verts)),
             "faces": int(len(faces)), "shift": [float(x) for x in msrc.shift]}
    return _evaluation(res, sl, ref, open_mode, rule, _cut_warnings(sl, res.frame, open_mode), seen_m,
                       "model", model)


def _frame_with_model(src, plane: Plane, params, polys: List[np.ndarray]):
    """Params whose explicit frame holds the slab's own frame (robust extent + margin)
    and the model's cut (+ the margin)."""
    from ..section.params import SectionParams
    from ..section.pipeline import frame_for_slab
    from ..section.raster import make_frame
    from ..section.slab import select_points
    t = params.slab_thickness
    slab = select_points(src, plane, -t / 2.0, t / 2.0)
    if len(slab) == 0:
        return params                      # let run_section report the empty slab
    f = frame_for_slab(slab, params)
    b = [f.u0, f.v1, f.u1, f.v0]
    pts = [p for p in polys if len(p)]
    if pts:
        a = np.concatenate(pts)
        m = float(params.margin)
        b = [min(b[0], a[:, 0].min() - m), min(b[1], a[:, 1].min() - m),
             max(b[2], a[:, 0].max() + m), max(b[3], a[:, 1].max() + m)]
    g = make_frame(np.zeros(1), np.zeros(1), params.pixel, bounds=b, pixel_budget=params.pixel_budget,
                   force=params.force)
    return SectionParams(**{**params.as_dict(), "frame": [g.u0, g.v1, g.u1, g.v0]})


def _evaluation(res, sl: MeshSlice, ref: np.ndarray, open_mode: str, rule: str, warnings: List[str],
                seen_m: Optional[float] = None, mode: str = "vertices", model: Optional[dict] = None):
    """The :class:`MeshEvaluation` of a point section ``res`` against the mesh cut ``sl``
    filled as ``ref``: metrics, the other open mode's, boundary distances."""
    from .evaluate import SEEN_M, boundary_distances, compare_masks
    f = res.frame
    alt = alt_ref = None
    if sl.chains:
        other = "join" if open_mode == "closed" else "closed"
        alt_ref = fill_polygons(sl.polygons(other), f, rule)
        alt = compare_masks(res.mask, alt_ref)
    bd = boundary_distances(res.mask, ref, f.pixel, res.stages["raw"], SEEN_M if seen_m is None else seen_m)
    return MeshEvaluation(res, ref, compare_masks(res.mask, ref), sl, open_mode, rule, alt, alt_ref, warnings,
                          bd, mode, dict(model or {}))
