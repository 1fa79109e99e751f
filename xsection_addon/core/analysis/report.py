"""A self-contained HTML report of sections, evaluations and density analyses.

One file, images inline (base64 PNG), no scripts, no external resources: what
a conservation practitioner can mail or archive.  Items come from

* existing output folders (:func:`load_dir`): ``section`` (section.json +
  mask.png), ``evaluate`` (evaluation.json + overlay.png), ``density``
  (density.json + images) and ``densify`` (densify.json + plot), found in the
  folder itself or its direct sub-folders;
* or a run (:func:`run_items`): sections of one cloud by a list of planes,
  with the mesh reference when the input has faces and, on request, the
  density analysis with a spacing map per plane.

:func:`build_html` turns the items into the page.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import os
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import cv2
import numpy as np

from ... import __version__
from ..errors import XSectionError

#: widest image in the page (pixels); larger ones are scaled down
MAX_IMAGE_WIDTH = 1100


@dataclass
class Item:
    kind: str                       # section | evaluation | density | densify
    title: str
    data: dict
    images: Dict[str, np.ndarray] = field(default_factory=dict)   # caption -> RGB
    source: str = ""                # folder it came from, or "run"


# -- images ------------------------------------------------------------------------
def mask_image(mask: np.ndarray, color=(30, 30, 30)) -> np.ndarray:
    """RGB picture of a section mask: fill colour on white, thin frame."""
    img = np.full(mask.shape + (3,), 255, np.uint8)
    img[mask > 0] = color
    cv2.rectangle(img, (0, 0), (img.shape[1] - 1, img.shape[0] - 1), (200, 200, 200), 1)
    return img


def shrink(img: np.ndarray, width: int = MAX_IMAGE_WIDTH) -> np.ndarray:
    h, w = img.shape[:2]
    if w <= width:
        return img
    s = width / w
    return cv2.resize(img, (width, max(1, int(round(h * s)))), interpolation=cv2.INTER_AREA)


def data_uri(img: np.ndarray, width: int = MAX_IMAGE_WIDTH) -> str:
    small = shrink(img, width)
    bgr = small[..., ::-1] if small.ndim == 3 else small
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(bgr), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:  # pragma: no cover - OpenCV failure
        raise XSectionError("could not encode an image for the report")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _read_rgb(path: str) -> Optional[np.ndarray]:
    if not os.path.exists(path):
        return None
    from ..io.export import read_image
    img = read_image(path, cv2.IMREAD_COLOR)
    return None if img is None else img[..., ::-1].copy()


# -- items from folders -----------------------------------------------------------------
def _load_json(path):
    from ..io.export import read_json
    return read_json(path, path)


def _one_dir(d: str) -> List[Item]:
    items = []
    name = os.path.basename(os.path.normpath(d))
    if os.path.exists(os.path.join(d, "evaluation.json")):
        meta = _load_json(os.path.join(d, "evaluation.json"))
        imgs = {}
        for cap, fn in (("overlay (green both, red point-only, blue mesh-only)", "overlay.png"),):
            im = _read_rgb(os.path.join(d, fn))
            if im is not None:
                imgs[cap] = im
        items.append(Item("evaluation", name, meta, imgs, d))
    elif os.path.exists(os.path.join(d, "section.json")) and os.path.exists(os.path.join(d, "mask.png")):
        meta = _load_json(os.path.join(d, "section.json"))
        from ..io.export import read_image
        mask = read_image(os.path.join(d, "mask.png"), cv2.IMREAD_GRAYSCALE)
        imgs = {"section": mask_image(mask)} if mask is not None else {}
        items.append(Item("section", name, meta, imgs, d))
    if os.path.exists(os.path.join(d, "density.json")):
        meta = _load_json(os.path.join(d, "density.json"))
        imgs = {}
        for cap, fn in (("nearest-neighbour spacing", "spacing_histogram.png"),
                        ("spacing map of the slice", "spacing_map.png")):
            im = _read_rgb(os.path.join(d, fn))
            if im is not None:
                imgs[cap] = im
        items.append(Item("density", name, meta, imgs, d))
    if os.path.exists(os.path.join(d, "densify.json")):
        meta = _load_json(os.path.join(d, "densify.json"))
        imgs = {}
        im = _read_rgb(os.path.join(d, "iou_vs_density.png"))
        if im is not None:
            imgs["IoU against peak density"] = im
        items.append(Item("densify", name, meta, imgs, d))
    return items


def load_dir(path: str) -> List[Item]:
    """Items of an output folder, or of its direct sub-folders (sorted)."""
    if not os.path.isdir(path):
        raise XSectionError(f"not a folder: {path}")
    items = _one_dir(path)
    if not items:
        for sub in sorted(os.listdir(path)):
            full = os.path.join(path, sub)
            if os.path.isdir(full) and not sub.startswith("."):
                items += _one_dir(full)
    if not items:
        raise XSectionError(f"{path} holds no section, evaluation, density or densify output")
    return items


# -- items from a run ---------------------------------------------------------------------------
#: the kind of the --save folder in its marker
SAVE_KIND = "report-sections"


def plane_label(plane) -> str:
    k = plane.axis_index
    if k is not None:
        return f"{plane.name} {'xyz'[k]}={plane.origin[k] * np.sign(plane.normal[k]):g}"
    return f"custom n={np.round(plane.normal, 3).tolist()}"


def run_items(cloud, planes: Sequence, params=None, density: bool = False, mesh: Optional[bool] = None,
              open_mode: str = "closed", save_dir: Optional[str] = None,
              progress: Optional[Callable[[float, str], None]] = None) -> List[Item]:
    """Section ``cloud`` by every plane (with the mesh reference when it has
    faces, unless ``mesh`` is False) and optionally analyse its density.
    ``save_dir`` also writes each result's files as the commands would."""
    from ..io.export import write_section
    from ..section.params import SectionParams
    from ..section.pipeline import as_source, run_section
    from .density import analyse, slice_spacing
    from .meshsection import evaluate_mesh
    say = progress or (lambda f, m: None)
    src = as_source(cloud)
    params = params or SectionParams()
    faces = src.faces()
    has_mesh = faces is not None and len(faces) > 0
    if mesh and not has_mesh:
        raise XSectionError(f"{src.path or 'the input'} has no faces: no mesh reference possible")
    use_mesh = has_mesh if mesh is None else bool(mesh)
    items: List[Item] = []
    saved = []
    name = os.path.basename(src.path or "cloud")
    dens = None
    if density:
        say(0.0, "density")
        dens = analyse(src, None, params, name=name)
        items.append(Item("density", name, dens.info,
                          {"nearest-neighbour spacing": dens.histogram_image()}, "run"))
    for i, plane in enumerate(planes):
        say((i + 0.2) / max(len(planes), 1), f"section {i + 1}/{len(planes)}")
        label = plane_label(plane)
        p = SectionParams(**params.as_dict())
        if use_mesh:
            ev = evaluate_mesh(src, plane, p, open_mode=open_mode)
            res = ev.section
            data = ev.to_dict()
            data["parameters"] = res.params
            imgs = {"point section": mask_image(res.mask),
                    "overlay (green both, red point-only, blue mesh-only)": ev.overlay()}
            items.append(Item("evaluation", label, data, imgs, "run"))
        else:
            res = run_section(src, plane, p)
            from ..io.export import section_metadata
            items.append(Item("section", label, section_metadata(res, {}),
                              {"section": mask_image(res.mask)}, "run"))
        if save_dir:
            saved.append((_slug(label), res))
        if dens is not None:
            sl = slice_spacing(src, plane, p, section=res, spacing=dens.spacing.spacing, xyz=dens.xyz)
            items.append(Item("density", label, {"slice": sl.info, "name": name},
                              {"spacing map of the slice": sl.image()}, "run"))
    if save_dir:            # every section folder at once: all of them or none
        from ..io.outdir import staged_folder
        with staged_folder(save_dir, SAVE_KIND) as tmp:
            for slug, res in saved:
                write_section(res, os.path.join(tmp, slug), stages=False)
    say(1.0, "done")
    return items


def _slug(s: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_.=" else "_" for c in s)
    return keep.strip("_") or "section"


# -- HTML ----------------------------------------------------------------------------------------------
CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:2em auto;max-width:1180px;
color:#222;padding:0 1em;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em}h2{margin-top:2em;border-bottom:2px solid #ddd;padding-bottom:.2em}
h3{margin-top:1.5em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}
.meta{color:#666;font-size:.9em}.warn{color:#a24;font-size:.9em}
.key span{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 .3em 0 1em}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _fmt(v, nd=4):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, float):
        if not np.isfinite(v):
            return "–"
        if abs(v) >= 1000:
            return f"{v:,.0f}"
        return f"{v:.{nd}g}"
    return _e(v)


def _table(head, rows, left=1) -> str:
    th = "".join(f"<th class='{'l' if i < left else ''}'>{_e(h)}</th>" for i, h in enumerate(head))
    body = "".join("<tr>" + "".join(f"<td class='{'l' if i < left else ''}'>{c}</td>" for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _facts(rows) -> str:
    body = "".join(f"<tr><th class='l'>{_e(k)}</th><td class='l'>{v}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def _figures(item: Item) -> str:
    out = []
    for cap, img in item.images.items():
        out.append(f"<figure><img alt='{_e(cap)}' src='{data_uri(img)}'>"
                   f"<figcaption>{_e(item.title)} — {_e(cap)}</figcaption></figure>")
    return "".join(out)


def _params_of(d: dict) -> dict:
    return d.get("parameters") or d.get("point_section", {}).get("parameters") or {}


def _plane_text(d: dict) -> str:
    pl = d.get("plane") or {}
    if not pl:
        return "–"
    n = np.asarray(pl.get("normal", [0, 0, 1]), float)
    o = np.asarray(pl.get("origin", [0, 0, 0]), float)
    k = int(np.argmax(np.abs(n)))
    if abs(abs(n[k]) - 1) < 1e-9:
        return f"{pl.get('name', '')} {'xyz'[k]} = {o[k] * np.sign(n[k]):g}"
    return f"origin {np.round(o, 3).tolist()}, normal {np.round(n, 3).tolist()}"


def _section_row(it: Item) -> list:
    d = it.data
    p = _params_of(d)
    iou = d.get("iou")
    area = d.get("stats", {}).get("section_area_m2") if it.kind == "section" else \
        d.get("point_section", {}).get("area_m2")
    ref = d.get("reference", {}).get("area_m2") if it.kind == "evaluation" else None
    auto = d.get("auto") if it.kind == "section" else d.get("point_section", {}).get("auto")
    return [_e(it.title), _e(_plane_text(d)), _fmt(p.get("thickness")), _fmt(p.get("pixel")),
            f"{p.get('k', '–')} × {p.get('depth', '–')}", "auto" if auto else "fixed",
            _fmt(area), _fmt(ref), _fmt(iou) if iou is not None else "–",
            _fmt(d.get("fp")), _fmt(d.get("fn"))]


def _density_block(it: Item) -> str:
    d = it.data
    out = []
    if "peak_density" in d:
        pk = d["peak_density"]
        rows = []
        for e in ("bbox", "robust"):
            if e not in pk:
                continue
            x = pk[e]
            rows.append([e, " × ".join(f"{b:.3g}" for b in x["bin_size_m"]), _fmt(x["peak_points_per_bin"]),
                         _fmt(x["peak_points_per_m3"]), _fmt(x["occupied_bins"]), _fmt(x["points_outside"])])
        out.append("<h4>Peak density (100 bins per bounding-box dimension)</h4>")
        out.append(_table(["extent", "bin (m)", "peak points / bin", "peak points / m³", "occupied bins",
                           "points left out"], rows))
        sp = d["spacing"]
        rows = []
        for which in ("all", "inliers"):
            s = sp[which]
            rows.append([which, _fmt(s["points"]), _fmt(s["mode_m"] * 100), _fmt(s["median_m"] * 100),
                         _fmt(s["mean_m"] * 100), _fmt(s["p75_m"] * 100), _fmt(s["max_m"] * 100)])
        out.append("<h4>Nearest-neighbour spacing (cm; mode in 1.25 cm bins)</h4>")
        out.append(_table(["points", "count", "mode", "median", "mean", "75th pct", "max"], rows))
        sparse = d.get("sparse", {})
        if sparse:
            rows = [[r, _fmt(sparse[r]["max_spacing_m"]), _fmt(sparse[r]["threshold_m"]),
                     _fmt(sparse[r]["points"])] for r in ("thesis", "robust") if r in sparse]
            out.append(f"<h4>Sparse points (spacing &gt; {sparse.get('fraction_of_max', 0.75):g} × max)</h4>")
            out.append(_table(["rule", "max (m)", "threshold (m)", "points"], rows))
    if "slice" in d:
        s = d["slice"]
        ips = s["slab_spacing"]
        out.append(_table(["slice", "t (m)", "K × n", "bridge (cm)", "median spacing of slab points (cm)",
                           "points over bridge", "free ends"],
                          [[_e(_plane_text(s)), _fmt(s["thickness_m"]), f"{s['k']} × {s['n']}",
                            _fmt(s["bridge_m"] * 100), _fmt(ips.get("median_m", float("nan")) * 100),
                            f"{s['points_over_bridge']:,} ({s['share_over_bridge'] * 100:.2f} %)",
                            _fmt(s["free_ends"])]]))
    return "".join(out)


def _densify_block(it: Item) -> str:
    rows = [[_fmt(r["level"]), _fmt(r["vertices"]), _fmt(r["peak_per_bin"]), _fmt(r["peak_per_m3"]),
             _fmt(r["median_spacing_m"] * 100), _fmt(r["t"]), f"{r['k']} × {r['n']}", _fmt(r["iou"])]
            for r in it.data.get("rows", [])]
    return _table(["level", "vertices", "peak / bin", "peak / m³", "median spacing (cm)", "t (m)", "K × n", "IoU"],
                  rows)


def _item_parts(it: Item) -> List[str]:
    """The HTML of one item below the tables."""
    parts: List[str] = []
    if it.kind in ("section", "evaluation"):
        d = it.data
        parts.append(f"<h3>{_e(it.title)}</h3>")
        p = _params_of(d)
        facts = [["plane", _e(_plane_text(d))],
                 ["raster", f"{_fmt(d.get('width'))} × {_fmt(d.get('height'))} px at {_fmt(p.get('pixel'))} m"],
                 ["slab", f"t = {_fmt(p.get('thickness'))} m, "
                          f"{_fmt(d.get('points_in_slab') or d.get('point_section', {}).get('slab_points'))} points"],
                 ["closing", f"K = {p.get('k')}, n = {p.get('depth')} (reach {p.get('k', 0) * p.get('depth', 0)} px)"],
                 ["hole fill", f"{_e(p.get('fill_rule'))}, max wall {_fmt(p.get('max_wall'))} m"]]
        if it.kind == "evaluation":
            ref = d.get("reference", {})
            facts.append(["mesh reference", f"{_fmt(ref.get('loops'))} closed loops, "
                                             f"{_fmt(ref.get('open_chains'))} open chains "
                                             f"({_fmt(ref.get('open_length_m'))} m), mode {_e(ref.get('open_mode'))}"])
            facts.append(["IoU", f"<b>{_fmt(d.get('iou'))}</b> (intersection {_fmt(d.get('intersection'))}, "
                                 f"FP {_fmt(d.get('fp'))}, FN {_fmt(d.get('fn'))} px)"])
            if d.get("alternative"):
                a = d["alternative"]
                facts.append(["IoU, open chains " + _e(a["open_mode"]), _fmt(a["iou"])])
        parts.append(_facts(facts))
        for w in d.get("warnings", []) or []:
            parts.append(f"<p class='warn'>warning: {_e(w)}</p>")
        parts.append(_figures(it))
    elif it.kind == "density":
        if "peak_density" in it.data:
            parts.append(f"<h2>Density — {_e(it.title)}</h2>")
        else:       # a slice analysis: belongs to the section above it
            parts.append(f"<h4>Spacing in the slice — {_e(it.title)}</h4>")
        parts.append(_density_block(it))
        parts.append(_figures(it))
    elif it.kind == "densify":
        parts.append(f"<h2>Densification — {_e(it.title)}</h2>")
        parts.append(_densify_block(it))
        parts.append(_figures(it))
    return parts


def _from_folder(it: Item, render):
    """``render(it)``; for an item read from a folder, metadata of the wrong shape (a
    damaged or foreign JSON file) is one line naming the folder, not a traceback."""
    if it.source == "run":
        return render(it)
    try:
        return render(it)
    except (TypeError, AttributeError, KeyError, ValueError, IndexError) as exc:
        raise XSectionError(f"the {it.kind} metadata in {it.source} is damaged ({type(exc).__name__}: {exc})")


def build_html(items: List[Item], title: str = "Sections", note: str = "",
               command: str = "") -> str:
    """The report page (a string of HTML)."""
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{_e(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{_e(title)}</h1>"
             f"<p class='meta'>xsection {__version__} — {now}"
             + (f" — <code>{_e(command)}</code>" if command else "") + "</p>"]
    if note:
        parts.append(f"<p>{_e(note)}</p>")
    secs = [it for it in items if it.kind in ("section", "evaluation")]
    if secs:
        parts.append("<h2>Sections</h2>")
        parts.append(_table(["section", "plane", "t (m)", "pixel (m)", "K × n", "closing", "area (m²)",
                             "mesh area (m²)", "IoU", "FP px", "FN px"],
                            [_from_folder(it, _section_row) for it in secs], 2))
        if any(it.kind == "evaluation" for it in secs):
            parts.append("<p class='key'>IoU against the exact mesh section on the same grid "
                         "(no registration). Overlay:<span style='background:#28a03c'></span>both"
                         "<span style='background:#dc2828'></span>point section only (FP)"
                         "<span style='background:#2850dc'></span>mesh only (FN, the thesis's “TN”)</p>")
    for it in items:
        parts += _from_folder(it, _item_parts)
    parts.append("<hr><p class='meta'>Section method after the thesis: slab of thickness t → orthographic "
                 "binary raster → closing with a (2K+1)² square, n dilations then n erosions → cavity hole "
                 "fill → clean-up. Peak density: 100 bins per bounding-box dimension. Spacing: exact "
                 "nearest-neighbour distance per point.</p></body></html>")
    return "".join(parts)
