"""Densification experiment (the thesis's Table 7 and Figure 17).

The thesis densified a mesh in MeshLab (midpoint subdivision), sectioned its
vertices at every level and plotted IoU against peak point density.  Here:

* :func:`subdivide` — one level of midpoint subdivision: every edge longer
  than the ``quantile`` (default 1 %) shortest edges is split once at its
  midpoint; the midpoint is created once per edge, so two faces sharing an
  edge share it (no duplicated vertices, no cracks).  A face with all three
  edges split becomes four faces.  A face with only one or two edges split
  (it has a very short edge) becomes two or three faces, so no T-junction
  is left and the mesh stays watertight.  The surface itself does not
  change: midpoints lie on the flat faces.
* :func:`densify_experiment` — levels 0..N: subdivide, section the vertices
  with the point method and the faces with the exact mesh cut, on the same
  frame (:func:`~xsection_addon.core.analysis.meshsection.evaluate_mesh`), and record
  vertices, peak density, t, K, n and IoU.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

from ..cloud import PointCloud
from ..errors import XSectionError

#: edges at or below this quantile of the edge lengths are not split
SPLIT_QUANTILE = 0.01
#: the experiment stops before a level would exceed this many vertices
MAX_VERTICES = 12_000_000


def unique_edges(faces: np.ndarray):
    """(edges (E, 2) sorted vertex pairs, face_edge (F, 3) edge index of a→b, b→c, c→a)."""
    f = np.asarray(faces, dtype=np.int64)
    a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(hi.max()) + 1 if len(hi) else 1
    key, inv = np.unique(lo * n + hi, return_inverse=True)     # one int64 key per edge: fast
    return np.stack([key // n, key % n], axis=1), inv.reshape(-1, 3)


def subdivide(vertices: np.ndarray, faces: np.ndarray, min_edge: Optional[float] = None,
              quantile: float = SPLIT_QUANTILE):
    """One level of midpoint subdivision (see module doc).

    Returns ``(vertices, faces, info)``; ``info`` has the threshold used and
    how many edges and faces were split.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    edges, fe = unique_edges(f)
    length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    thr = float(np.quantile(length, quantile)) if min_edge is None else float(min_edge)
    split = length > thr
    mid_id = np.full(len(edges), -1, np.int64)
    mid_id[split] = len(v) + np.arange(int(split.sum()))
    v2 = np.vstack([v, 0.5 * (v[edges[split, 0]] + v[edges[split, 1]])])
    s = split[fe]                                # (F, 3): edges ab, bc, ca split?
    m = mid_id[fe]
    ns = s.sum(axis=1)
    out = [f[ns == 0]]
    # three splits: four faces
    t = ns == 3
    a, b, c = f[t, 0], f[t, 1], f[t, 2]
    mab, mbc, mca = m[t, 0], m[t, 1], m[t, 2]
    out += [np.stack(x, 1) for x in ((a, mab, mca), (b, mbc, mab), (c, mca, mbc), (mab, mbc, mca))]
    # one split: rotate so the split edge is a->b, then two faces
    t = ns == 1
    rot = np.argmax(s[t], axis=1)
    ff, mm = _rotate(f[t], rot), _rotate(m[t], rot)
    a, b, c, mab = ff[:, 0], ff[:, 1], ff[:, 2], mm[:, 0]
    out += [np.stack((a, mab, c), 1), np.stack((mab, b, c), 1)]
    # two splits: rotate so the unsplit edge is c->a (edge 2), then three faces
    t = ns == 2
    rot = (np.argmin(s[t], axis=1) + 1) % 3
    ff, mm = _rotate(f[t], rot), _rotate(m[t], rot)
    a, b, c, mab, mbc = ff[:, 0], ff[:, 1], ff[:, 2], mm[:, 0], mm[:, 1]
    out += [np.stack((mab, b, mbc), 1), np.stack((a, mab, mbc), 1), np.stack((a, mbc, c), 1)]
    f2 = np.concatenate([o for o in out if len(o)]).astype(np.int64)
    info = {"threshold_m": thr, "edges": int(len(edges)), "edges_split": int(split.sum()),
            "faces_4": int((ns == 3).sum()), "faces_3": int((ns == 2).sum()),
            "faces_2": int((ns == 1).sum()), "faces_kept": int((ns == 0).sum())}
    return v2, f2, info


def refine(vertices: np.ndarray, faces: np.ndarray, max_edge: float, max_rounds: int = 30):
    """Split every edge longer than ``max_edge`` at its midpoint, repeatedly,
    until none is left: a mesh whose vertices are spaced like a scan at about
    ``max_edge`` (what :func:`subdivide` does with ``min_edge=max_edge``, in
    rounds).  Returns ``(vertices, faces, rounds)``."""
    if not np.isfinite(max_edge) or max_edge <= 0:
        raise XSectionError(f"max_edge must be > 0 metres, got {max_edge}")
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    for k in range(max_rounds):
        v, f, info = subdivide(v, f, min_edge=max_edge)
        if info["edges_split"] == 0:
            return v, f, k
    return v, f, max_rounds


def _rotate(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotate each row of (n, 3) ``x`` left by ``r`` (keeps the winding)."""
    idx = (np.arange(3)[None, :] + r[:, None]) % 3
    return np.take_along_axis(x, idx, axis=1)


@dataclass
class DensifyResult:
    rows: List[dict]
    evaluations: list = field(default_factory=list)   # MeshEvaluation per level (None: empty slab)
    warnings: List[str] = field(default_factory=list)
    meshes: list = field(default_factory=list)        # (vertices local, faces) per level, if kept
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))   # file = local + shift

    def table(self) -> str:
        head = "| level | vertices | faces | peak pts/bin | peak pts/m³ | median spacing (cm) | t (m) | K | n | IoU |"
        out = [head, "|" + "---|" * 10]
        for r in self.rows:
            iou = f"{r['iou']:.4f}" + (" (empty slab)" if r.get("note") else "")
            out.append(f"| {r['level']} | {r['vertices']:,} | {r['faces']:,} | {r['peak_per_bin']:,} | "
                       f"{r['peak_per_m3']:,.0f} | {r['median_spacing_m'] * 100:.2f} | {r['t']:.2f} | "
                       f"{r['k']} | {r['n']} | {iou} |")
        return "\n".join(out)

    def plot(self, title: str = "IoU against peak density") -> np.ndarray:
        from . import charts
        x = np.array([r["peak_per_m3"] for r in self.rows], float)
        y = np.array([r["iou"] for r in self.rows], float)
        lo, hi = x.min(), x.max()
        logx = hi / max(lo, 1e-9) > 20
        if logx:
            xl = (10 ** math.floor(math.log10(lo)), 10 ** math.ceil(math.log10(hi)))
        else:
            pad = 0.08 * (hi - lo or hi or 1.0)
            xl = (max(0.0, lo - pad), hi + pad)
        ax = charts.Axes(xlim=xl, ylim=(0, 1.0), title=title, xlabel="peak density (points / m^3)"
                       + (", log scale" if logx else ""), ylabel="IoU", logx=logx)
        ax.line(x, y, charts.PALETTE[1], "IoU")
        for r, xi, yi in zip(self.rows, x, y):
            ax.annotate(xi, yi, f"L{r['level']} K{r['k']}n{r['n']}", dy=-8)
        return ax.img


#: files the densify writer owns in its output folder
DENSIFY_FILES = ("densify.json", "densify.md", "iou_vs_density.png", "level_*_overlay.png", "level_*.ply")


def write_densify(res: DensifyResult, out_dir: str, meta: Optional[dict] = None, title: str = "") -> Dict[str, str]:
    """Write the experiment into ``out_dir`` atomically: densify.json (``meta``
    plus the rows), densify.md, iou_vs_density.png, level_<i>_overlay.png and,
    when the meshes were kept, level_<i>.ply."""
    from ..io.outdir import ply_bytes, write_files
    from .charts import encode_png
    files = {"iou_vs_density.png": encode_png(res.plot(title or "IoU against peak density")),
             "densify.md": res.table() + "\n"}
    for r, ev in zip(res.rows, res.evaluations):
        if ev is not None:
            files[f"level_{r['level']}_overlay.png"] = encode_png(ev.overlay())
    for r, (v, f) in zip(res.rows, res.meshes):
        files[f"level_{r['level']}.ply"] = ply_bytes(v + res.shift, faces=f)
    files["densify.json"] = {"format": "xsection-densify", "format_version": 1, **(meta or {}),
                             "rows": res.rows, "warnings": res.warnings,
                             "files": sorted(list(files) + ["densify.json"])}
    return write_files(out_dir, files, kind="densify")


def densify_experiment(cloud, plane, params=None, levels: int = 4, quantile: float = SPLIT_QUANTILE,
                       open_mode: str = "closed", rule: str = "nonzero",
                       max_vertices: int = MAX_VERTICES, keep_meshes: bool = False,
                       progress: Optional[Callable[[float, str], None]] = None) -> DensifyResult:
    """Levels 0..``levels`` of :func:`subdivide`, each evaluated (see module doc)."""
    from ..section.params import SectionParams
    from ..section.pipeline import as_source
    from .density import peak_density
    from .meshsection import evaluate_mesh, mesh_arrays
    from ..neighbours import nn_distance
    if int(levels) != levels or levels < 0:
        raise XSectionError(f"levels must be a whole number >= 0, got {levels}")
    say = progress or (lambda f, m: None)
    src = as_source(cloud)
    v, f = mesh_arrays(src)
    shift = src.shift
    rows, evals, warnings, meshes = [], [], [], []
    for level in range(int(levels) + 1):
        t0 = time.perf_counter()
        info = {}
        if level:
            edges = len(unique_edges(f)[0])
            if len(v) + edges > max_vertices:
                warnings.append(f"stopped before level {level}: it would have about {len(v) + edges:,} "
                                f"vertices (limit {max_vertices:,}; --max-vertices)")
                break
            v, f, info = subdivide(v, f, quantile=quantile)
        say(level / (levels + 1), f"level {level}: {len(v):,} vertices")
        pc = PointCloud(xyz=v.astype(np.float32), shift=shift, faces=f, source=f"{src.path}#level{level}")
        pk = peak_density(v, extent="robust")
        step = max(1, len(v) // 200_000)
        sp = nn_distance(v.astype(np.float32), np.arange(0, len(v), step))
        row = {"level": level, "vertices": int(len(v)), "faces": int(len(f)),
               "peak_per_bin": int(pk.peak), "peak_per_m3": float(pk.peak_per_m3),
               "bin_size_m": [float(b) for b in pk.bin_size], "median_spacing_m": float(np.nanmedian(sp))}
        try:
            ev = evaluate_mesh(pc, plane, params, open_mode=open_mode, rule=rule)
        except XSectionError as exc:
            if "empty slab" not in str(exc):
                raise
            # no vertex near the plane yet: no point section at all, IoU 0
            given = params or SectionParams()
            ev = None
            row.update(t=float(given.slab_thickness),
                       k=int(given.k), n=int(given.depth), iou=0.0, intersection=0, fp=0, fn=None,
                       reference_pixels=None, note="empty slab: no vertex within t/2 of the plane")
        else:
            p = ev.section.params
            row.update(t=float(p["thickness"]), k=int(p["k"]), n=int(p["depth"]),
                       iou=float(ev.metrics["iou"]), intersection=ev.metrics["intersection"],
                       fp=ev.metrics["fp"], fn=ev.metrics["fn"],
                       reference_pixels=int(np.count_nonzero(ev.reference)))
        row.update(split=info, seconds=round(time.perf_counter() - t0, 3))
        rows.append(row)
        evals.append(ev)
        if keep_meshes:
            meshes.append((v, f))
    say(1.0, "done")
    return DensifyResult(rows, evals, warnings, meshes, np.asarray(shift, float))
