#!/usr/bin/env python3
"""Real-scan fidelity: plan sections of the shared real scans measured against the scans
themselves and, for the snack studio, against its IFC model.

The scans in ../shared/data have no exact solid; what a plan should show is measured
from the points around it instead:

* **storey-height wall evidence** — a pixel is *wall* when the points of its column
  occupy at least 30 % of the 10 cm height bins of a band and the pixel itself holds
  points of the band; the column is the window around the pixel at least as wide as the
  band's point spacing (at least 3 × 3 pixels).  The band runs floor to ceiling for the
  interiors (found from the z histogram, see :func:`storey_band`), from the street to
  street + 6 m for the exterior church (no ceiling: the band is fixed).  Walls run floor
  to ceiling, furniture and people do not.  A pixel is *between faces* when it lies
  between two wall pixels at most 0.7 m apart along x or along y (a wall's cavity, seen
  from both sides).  Per section: **wall recall** (wall pixels within one pixel of
  mask.png; also counted over the wall pixels the slab itself saw), **cavity fill**
  (between-faces pixels in the mask), **non-wall poché** (mask pixels that are neither
  wall, dilated by one pixel, nor between faces);
* **evidence kept** — pixels holding slab points (stage 1) within one pixel of the mask
  or of the clutter image (as ../shared/tools/real_check.py counts it), and in the mask
  alone; the clutter area and the one-sided evidence share of section.json's stats;
* **IFC faces** (snack only) — the IFC mesh cut at the same plane on the section's
  frame; its room-side faces (boundary pixels next to the enclosed interior) where the
  scan saw them (slab points within 3 cm, and within 10 cm): the share of that length
  with the mask's boundary within 2 pixels and the median distance.  The same for the
  slab's own points (``raw slab``: the distance to the nearest point pixel) gives the
  floor set by registration and by the model's own error.

Every section is cut through the public API (``run_section``) with the defaults and
with ``auto=True``; a 2 cm pixel for the floor and the studio, the default pixel for
Arles.  Overlays (``<scan>_<plane>_<config>.png``: green = wall in the mask, red =
non-wall poché, blue = wall missed, dark grey = other poché, pale orange = a
between-faces pixel left empty, light grey = clutter; ``..._ifc.png``: the model's
faces, green within 2 px of the mask's boundary, red further, pale blue unseen) go into
``--out`` (default: a new temporary folder), and a small contact sheet into
docs/img/real_fidelity.png.  Regenerates the ``real`` block of docs/benchmarks.md.

    .venv/bin/python benchmarks/real.py [--out DIR] [--scans floor,snack] [--no-doc]

Needs ../shared/data (read only; nothing from it is copied into the repository).
"""
import argparse
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import cv2
import numpy as np

from common import ROOT, git_rev, machine, md_table, replace_block

from xsection_addon.core.analysis.evaluate import boundary, distance_to, seen_pixels
from xsection_addon.core.analysis.meshsection import mesh_reference
from xsection_addon.core.drawings.contact import contact_sheet
from xsection_addon.core.neighbours import nn_distance
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import as_source, run_section
from xsection_addon.core.section.plane import parse_plane

DATA = os.path.normpath(os.path.join(ROOT, "..", "shared", "data"))


@dataclass(frozen=True)
class Scan:
    key: str
    file: str
    planes: Tuple[str, ...]
    pixel: Optional[float]           # None: the SectionParams default
    band: str                        # "storey": floor to ceiling; "street": street to street + STREET_BAND
    model: Optional[str] = None      # a mesh in the same coordinates (IFC faces measure)
    note: str = ""


SCANS = (
    Scan("floor", "scan2bim_floor_sample3.ply", ("z=0.3",), 0.02, "storey",
         note="multi-room floor, partitions scanned on both faces, far outliers"),
    # exterior: no ceiling, walls seen from the street only; the evidence band is fixed
    Scan("arles", "arles_saint_blaise_5cm.ply", ("z=-1.5",), None, "street",
         note="church exterior, one-sided walls, trees"),
    Scan("snack", "snack_ifc_scan_15mm.ply", ("z=2.5", "z=3.7"), 0.02, "storey", "snack_ifc_model.ply",
         note="interior studio scanned from inside; IFC model mesh"),
)
CONFIGS = {"defaults": {}, "auto": {"auto": True}}

#: wall evidence: 10 cm height bins, a column is wall when >= 30 % of them hold points
BIN_M, WALL_SHARE = 0.10, 0.30
#: "between faces": two wall pixels at most this far apart along x or y
GAP_M = 0.7
#: the band of the exterior scan: street level (+ SLAB_CLEAR_M) to street level + this
STREET_BAND_M = 6.0
#: floor/ceiling search: the z histogram (5 cm bins) within this distance of the cut, the
#: strongest bin more than SEARCH_GAP_M below (floor) and above (ceiling) the cut
SEARCH_M, SEARCH_GAP_M, HIST_M = 4.0, 0.3, 0.05
#: the band leaves out this much next to each slab, so floor and ceiling never count
SLAB_CLEAR_M = 0.10
#: IFC faces: "seen" when slab points lie within these distances; "matched" within 2 px
SEEN_M = (0.03, 0.10)
MATCH_PX = 2.0
MAX_PNG = 300_000
SHEET = os.path.join(ROOT, "docs", "img", "real_fidelity.png")

# overlay colours (RGB)
WHITE, CLUTTER, EMPTY_CAVITY, POCHE = (255, 255, 255), (205, 205, 205), (255, 222, 185), (85, 85, 85)
GREEN, RED, BLUE = (40, 160, 60), (220, 40, 40), (40, 80, 220)
MODEL, UNSEEN = (226, 234, 248), (150, 175, 220)


# -- storey-height wall evidence ------------------------------------------------------------
def storey_band(z: np.ndarray, cut: float, kind: str):
    """(low, high, text) of the height band the wall evidence counts.

    ``storey``: floor and ceiling are the strongest 5 cm bins of the z histogram more
    than 0.3 m below and above the cut (within 4 m: far outliers never matter); the band
    runs from 10 cm above the floor's bin to 10 cm below the ceiling's.  ``street``
    (exterior): from 10 cm above the strongest bin below the cut (the street) to the
    street + 6 m."""
    edges = np.arange(cut - SEARCH_M, cut + SEARCH_M + HIST_M / 2, HIST_M)
    h, _ = np.histogram(z, edges)
    centre = (edges[:-1] + edges[1:]) / 2
    below = np.flatnonzero(edges[1:] <= cut - SEARCH_GAP_M)
    lo_peak = float(centre[below[np.argmax(h[below])]])
    if kind == "street":
        return lo_peak + SLAB_CLEAR_M, lo_peak + STREET_BAND_M, f"street {lo_peak:.2f} → +{STREET_BAND_M:g} m"
    above = np.flatnonzero(edges[:-1] >= cut + SEARCH_GAP_M)
    hi_peak = float(centre[above[np.argmax(h[above])]])
    return lo_peak + SLAB_CLEAR_M, hi_peak - SLAB_CLEAR_M, f"floor {lo_peak:.2f}, ceiling {hi_peak:.2f}"


def band_spacing(xyz: np.ndarray, low: float, high: float, queries: int = 50_000) -> float:
    """Median nearest-neighbour spacing (m) of the points in the band (exact, for a fixed
    random sample of them)."""
    z = xyz[:, 2]
    pts = xyz[(z >= low) & (z < high)]
    rng = np.random.default_rng(0)
    idx = rng.choice(len(pts), min(queries, len(pts)), replace=False) if len(pts) else None
    return float(np.nanmedian(nn_distance(pts, idx))) if len(pts) > 1 else float("nan")


def column_radius(spacing: float, pixel: float) -> int:
    """r of the (2r+1)² pixel window a column counts its points in: at least as wide as
    the point spacing, at least 3 pixels (a scan sampled every 10 cm cannot fill the bins
    of a 2 cm column, and scan noise spreads a face over neighbouring pixels)."""
    return max(1, int(round((spacing / pixel - 1) / 2))) if np.isfinite(spacing) else 1


def wall_evidence(xyz: np.ndarray, plane, frame, low: float, high: float, r: int):
    """(wall, between) boolean images on the section's ``frame`` (a plan).

    Wall: the points in the (2r+1)² window around the pixel occupy >= WALL_SHARE of the
    BIN_M bins from ``low`` to ``high``, and the pixel itself holds points of the band
    (the wall stays as thin as the scan draws it)."""
    nb = max(1, int(round((high - low) / BIN_M)))
    z = xyz[:, 2]
    m = (z >= low) & (z < low + nb * BIN_M)
    u, v, _ = plane.project(xyz[m])
    col, row, inside = frame.pixel_of(u, v)
    col, row = col[inside], row[inside]
    b = np.floor((z[m][inside] - low) / BIN_M).astype(np.int64)
    own = np.zeros(frame.shape, bool)
    own[row, col] = True
    count = np.zeros(frame.shape, np.int32)
    kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    order = np.argsort(b, kind="stable")
    starts = np.searchsorted(b[order], np.arange(nb + 1))
    occ = np.zeros(frame.shape, np.uint8)
    for i in range(nb):
        sel = order[starts[i]:starts[i + 1]]
        if not len(sel):
            continue
        occ[:] = 0
        occ[row[sel], col[sel]] = 1
        count += cv2.dilate(occ, kernel)
    wall = own & (count >= WALL_SHARE * nb)
    return wall, between(wall, frame.pixel)


def between(wall: np.ndarray, pixel: float, gap: float = GAP_M) -> np.ndarray:
    """Pixels (not wall) strictly between two wall pixels at most ``gap`` apart along a row
    or a column."""
    g = int(round(gap / pixel))
    far = 10 ** 9
    out = np.zeros(wall.shape, bool)
    for transposed in (False, True):
        w = wall.T if transposed else wall
        h, n = w.shape
        idx = np.broadcast_to(np.arange(n), w.shape)
        last = np.maximum.accumulate(np.where(w, idx, -far), axis=1)
        nxt = np.minimum.accumulate(np.where(w, idx, far)[:, ::-1], axis=1)[:, ::-1]
        prev_ = np.concatenate([np.full((h, 1), -far), last[:, :-1]], axis=1)
        next_ = np.concatenate([nxt[:, 1:], np.full((h, 1), far)], axis=1)
        bet = ~w & (next_ - prev_ <= g)
        out |= bet.T if transposed else bet
    return out


def dilate1(img: np.ndarray) -> np.ndarray:
    return cv2.dilate((img > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def storey_measures(mask, raw, wall, bet) -> dict:
    m = mask > 0
    near_m = dilate1(m)
    ok = dilate1(wall | bet)
    seen = wall & dilate1(raw)
    return dict(recall=(wall & near_m).sum() / max(1, wall.sum()),
                recall_seen=(seen & near_m).sum() / max(1, seen.sum()),
                cavity=(bet & m).sum() / max(1, bet.sum()),
                non_wall=(m & ~ok).sum() / max(1, m.sum()),
                wall_px=int(wall.sum()), between_px=int(bet.sum()), mask_px=int(m.sum()))


def evidence_kept(raw, mask, clutter) -> Tuple[float, float]:
    """(kept, in mask): shares of slab-occupied pixels within one pixel of the mask or the
    clutter image, and of the mask alone (../shared/tools/real_check.py's count)."""
    occ = raw > 0
    near = dilate1(mask)
    held = near | (dilate1(clutter) if clutter is not None else False)
    n = max(1, int(occ.sum()))
    return (held & occ).sum() / n, (near & occ).sum() / n


def storey_overlay(mask, clutter, wall, bet) -> np.ndarray:
    m = mask > 0
    near_m = dilate1(m)
    ok = dilate1(wall | bet)
    out = np.full(mask.shape + (3,), WHITE, np.uint8)
    if clutter is not None:
        out[clutter > 0] = CLUTTER
    out[bet & ~m] = EMPTY_CAVITY
    out[m] = POCHE
    out[m & ~ok] = RED
    out[wall & near_m] = GREEN
    out[wall & ~near_m] = BLUE
    return out


# -- the IFC model's faces ----------------------------------------------------------------
def room_faces(ref: np.ndarray) -> np.ndarray:
    """The model section's room-side faces: its boundary pixels next to background that the
    model encloses (not connected to the frame's border)."""
    bg = (ref == 0).astype(np.uint8)
    _, lab = cv2.connectedComponents(bg, connectivity=4)
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    inside = (bg > 0) & ~np.isin(lab, edge)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    return boundary(ref) & (cv2.dilate(inside.astype(np.uint8), cross) > 0)


def face_stats(d_px: np.ndarray, pixel: float) -> dict:
    if not len(d_px):
        return dict(px=0, length_m=0.0, within=float("nan"), median_cm=float("nan"), mean_cm=float("nan"))
    return dict(px=int(len(d_px)), length_m=len(d_px) * pixel, within=float(np.mean(d_px <= MATCH_PX + 1e-6)),
                median_cm=float(np.median(d_px)) * pixel * 100, mean_cm=float(np.mean(d_px)) * pixel * 100)


def ifc_measures(res, ref):
    """Per seen-window: the mask's and the raw slab's distances at the seen room-side faces."""
    raw, mask, p = res.stages["raw"], res.mask, res.frame.pixel
    faces = room_faces(ref)
    to_mask = distance_to(boundary(mask))
    to_raw = distance_to(raw > 0)
    out = {}
    for s in SEEN_M:
        seen = faces & seen_pixels(raw, p, s)
        out[s] = dict(mask=face_stats(to_mask[seen], p), raw=face_stats(to_raw[seen], p),
                      faces_px=int(faces.sum()))
    return out, faces, to_mask


def ifc_overlay(res, ref, faces, to_mask) -> np.ndarray:
    raw, mask, p = res.stages["raw"], res.mask, res.frame.pixel
    out = np.full(mask.shape + (3,), WHITE, np.uint8)
    out[ref > 0] = MODEL
    if res.clutter is not None:
        out[res.clutter > 0] = CLUTTER
    out[mask > 0] = POCHE
    seen = faces & seen_pixels(raw, p, SEEN_M[0])
    out[faces & ~seen] = UNSEEN
    close = to_mask <= MATCH_PX + 1e-6
    out[seen & close] = GREEN
    out[seen & ~close] = RED
    return out


# -- the run --------------------------------------------------------------------------------
def tag(spec: str) -> str:
    return spec.replace("=", "").replace(".", "_").replace("-", "m")


def run(scans, data, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    rows, face_rows, bands, sheet = [], [], [], []
    for sc in scans:
        path = os.path.join(data, sc.file)
        xyz = as_source(path).load(faces=False).file_xyz
        model = as_source(os.path.join(data, sc.model)) if sc.model else None
        print(f"\n== {sc.file}: {len(xyz):,} points", flush=True)
        for spec in sc.planes:
            plane = parse_plane(spec)
            if plane.axis_index != 2:
                raise SystemExit(f"{spec}: the storey-height measures need a plan (z=...)")
            low, high, how = storey_band(xyz[:, 2], float(plane.origin[2]), sc.band)
            spacing = band_spacing(xyz, low, high)
            print(f"  {spec}: band {low:.2f} … {high:.2f} m ({how}), spacing {spacing * 100:.1f} cm", flush=True)
            evidence = {}
            for cfg, kw in CONFIGS.items():
                params = SectionParams(**kw) if sc.pixel is None else SectionParams(pixel=sc.pixel, **kw)
                t0 = time.perf_counter()
                res = run_section(path, plane, params)
                dt = time.perf_counter() - t0
                f = res.frame
                fk = (f.u0, f.v0, f.pixel, f.width, f.height)
                r = column_radius(spacing, f.pixel)
                if fk not in evidence:
                    evidence[fk] = wall_evidence(xyz, plane, f, low, high, r)
                    bands.append([sc.file, spec, how, f"{low:.2f} … {high:.2f}",
                                  int(round((high - low) / BIN_M)), f"{spacing * 100:.1f}", f"{f.pixel:g}",
                                  f"{2 * r + 1}×{2 * r + 1}"])
                wall, bet = evidence[fk]
                ms = storey_measures(res.mask, res.stages["raw"], wall, bet)
                kept, in_mask = evidence_kept(res.stages["raw"], res.mask, res.clutter)
                st, pr = res.stats, res.params
                row = dict(scan=sc.key, file=sc.file, plane=spec, config=cfg, pixel=f.pixel,
                           kn=f"{pr['k']}×{pr['depth']}", t=pr["thickness"], raster=f"{f.width}×{f.height}",
                           time=dt, kept=kept, in_mask=in_mask, clutter=st.get("clutter_area_m2", 0.0),
                           one_sided=st.get("one_sided_evidence_share", float("nan")), **ms)
                rows.append(row)
                name = f"{sc.key}_{tag(spec)}_{cfg}"
                img = storey_overlay(res.mask, res.clutter, wall, bet)
                cv2.imwrite(os.path.join(out_dir, name + ".png"), img[..., ::-1])
                if cfg == "auto":
                    sheet.append((f"{sc.key} {spec} auto", img))
                line = (f"  {spec} {cfg:8s} {dt:6.1f} s  K×n {row['kn']} t {row['t']:.2f}  "
                        f"recall {ms['recall']:.3f} cavity {ms['cavity']:.3f} non-wall {ms['non_wall']:.3f}  "
                        f"kept {kept:.3f} (mask {in_mask:.3f})  clutter {row['clutter']:.2f} m²  "
                        f"one-sided {row['one_sided']:.3f}")
                if model is not None:
                    ref, _ = mesh_reference(model, plane, f)
                    fm, faces, to_mask = ifc_measures(res, ref)
                    fimg = ifc_overlay(res, ref, faces, to_mask)
                    cv2.imwrite(os.path.join(out_dir, name + "_ifc.png"), fimg[..., ::-1])
                    if cfg == "auto":
                        sheet.append((f"{sc.key} {spec} auto vs IFC", fimg))
                    if cfg == next(iter(CONFIGS)):
                        face_rows.append(face_row(sc, spec, "raw slab", fm, "raw"))
                    face_rows.append(face_row(sc, spec, cfg, fm, "mask"))
                    a = fm[SEEN_M[0]]["mask"]
                    line += f"  IFC faces ≤{MATCH_PX:g}px {a['within']:.3f} median {a['median_cm']:.1f} cm"
                print(line, flush=True)
    return rows, face_rows, bands, sheet


def face_row(sc, spec, what, fm, which):
    r = [sc.file, spec, what]
    for s in SEEN_M:
        d = fm[s][which]
        r += [f"{d['length_m']:.1f}", f"{d['within']:.3f}", f"{d['median_cm']:.1f}", f"{d['mean_cm']:.1f}"]
    return r


def print_table(rows):
    print()
    print(md_table(HEAD, [table_row(r) for r in rows]))


HEAD = ["scan", "plane", "config", "pixel (m)", "K×n", "t (m)", "raster", "wall recall", "recall (slab saw)",
        "cavity fill", "non-wall poché", "evidence kept", "kept in mask", "clutter (m²)", "one-sided share",
        "section s"]


def table_row(r):
    return [r["file"], r["plane"], r["config"], f"{r['pixel']:g}", r["kn"], f"{r['t']:.2f}", r["raster"],
            f"{r['recall']:.3f}", f"{r['recall_seen']:.3f}", f"{r['cavity']:.3f}", f"{r['non_wall']:.3f}",
            f"{r['kept']:.3f}", f"{r['in_mask']:.3f}", f"{r['clutter']:.2f}", f"{r['one_sided']:.3f}",
            f"{r['time']:.1f}"]


FACE_HEAD = ["scan", "plane", "section"] + [h for s in SEEN_M for h in (
    f"seen ≤ {s * 100:g} cm (m)", f"within {MATCH_PX:g} px", "median (cm)", "mean (cm)")]


def crop(img: np.ndarray, margin: int = 10) -> np.ndarray:
    """``img`` cut to the bounding box of its non-white pixels (for the contact sheet)."""
    ys, xs = np.nonzero((img != 255).any(axis=2))
    if not len(ys):
        return img
    return img[max(0, ys.min() - margin):ys.max() + margin + 1, max(0, xs.min() - margin):xs.max() + margin + 1]


def write_sheet(items) -> Optional[int]:
    """The contact sheet at docs/img/real_fidelity.png, two columns: the scans with one image
    side by side, then one group of rows for each scan with several (cells take their group's
    proportions); shrunk until it is under MAX_PNG bytes; None (and no file) when it cannot be
    made small enough."""
    per_scan = {}
    for label, im in items:
        per_scan.setdefault(label.split()[0], []).append((label, crop(im)))
    groups = {"": [g[0] for g in per_scan.values() if len(g) == 1]}
    groups.update({k: g for k, g in per_scan.items() if len(g) > 1})
    groups = {k: g for k, g in groups.items() if g}
    for width in (1300, 1100, 900, 700):
        parts = [contact_sheet(g, width=width, columns=2) for g in groups.values()]
        w = max(p.shape[1] for p in parts)
        img = np.vstack([np.pad(p, ((0, 0), (0, w - p.shape[1]), (0, 0)), constant_values=255) for p in parts])
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if ok and len(buf) <= MAX_PNG:
            os.makedirs(os.path.dirname(SHEET), exist_ok=True)
            with open(SHEET, "wb") as fh:
                fh.write(buf.tobytes())
            return len(buf)
    return None


def doc_block(rows, face_rows, bands, elapsed, sheet_bytes):
    out = [f"Generated by `benchmarks/real.py` (commit {git_rev()}, {machine()}, {elapsed:.0f} s) on "
           "`../shared/data`. Plans cut through `run_section` with the defaults (`defaults`) and with "
           "`auto=True` (`auto`); pixel 2 cm for the floor and the studio, the default pixel for Arles. "
           "There is no exact solid: the measures compare each section with the scan's own storey-height "
           "evidence and, for the studio, with its IFC model.", ""]
    out += ["Height bands of the wall evidence (10 cm bins; a pixel is wall when the points of its column "
            f"occupy ≥ {WALL_SHARE:.0%} of them and the pixel itself holds points of the band). The column is "
            "the window around the pixel at least as wide as the band's median nearest-neighbour spacing and at "
            "least 3 × 3 pixels: the floor scan is sampled every 10 cm and cannot fill the bins of a 2 cm "
            "column, and scan noise spreads a face over neighbouring pixels. Interiors: floor and ceiling are "
            f"the strongest 5 cm bins of the z histogram more than {SEARCH_GAP_M:g} m below and above the cut "
            f"(within ±{SEARCH_M:g} m, so the floor scan's far outliers do not matter); the band leaves "
            f"{SLAB_CLEAR_M * 100:g} cm next to each. Arles is an exterior: no ceiling, so the band is fixed, "
            "from the street (the strongest bin "
            f"below the cut) to +{STREET_BAND_M:g} m: the church's walls fill it; benches, cars, people and "
            f"the low walls along the square (under {WALL_SHARE * STREET_BAND_M:g} m) do not.", "",
            md_table(["scan", "plane", "found", "band (m)", "bins", "spacing (cm)", "pixel (m)", "column (px)"],
                     bands), ""]
    out += [md_table(HEAD, [table_row(r) for r in rows]), ""]
    out.append(f"`wall recall` = wall pixels within one pixel of mask.png (`recall (slab saw)`: over the wall "
               "pixels with slab points within one pixel, the walls the section could show); `cavity fill` = "
               f"pixels between two wall pixels ≤ {GAP_M:g} m apart along x or y that the mask fills; "
               "`non-wall poché` = mask pixels neither wall (dilated by one pixel) nor between faces, over all "
               "mask pixels (furniture, "
               "trees, but also real structure lower than 30 % of the band: low walls, sills, parapets, and the "
               "corner wedges a fill adds); "
               "`evidence kept` = slab-occupied pixels within one pixel of the mask or of the clutter image "
               "(`kept in mask`: of the mask alone); `clutter` and `one-sided share` (evidence in walls seen "
               "from one side only) are section.json's `clutter_area_m2` and `one_sided_evidence_share`; "
               "`section s` = file → section in one process. Arles: walls are seen from the street only, so "
               "there are few between-faces pixels and cavity fill means little; its wall recall is the "
               "measure.")
    if face_rows:
        out += ["", "Studio against its IFC model (the mesh cut at the same plane on the section's frame). Faces "
                "= the model section's boundary pixels next to the interior it encloses, where the scan saw "
                "them (slab points within 3 cm, or within 10 cm); length ≈ pixels × pixel. For each, the share "
                f"with the section's boundary within {MATCH_PX:g} px, the median and the mean distance (pixel "
                "centre to pixel centre: 0, 1, 1.41, 2 … px, so the median is coarse). `raw slab`: the "
                "same for the nearest slab point pixel — the floor set by the registration and the model's "
                "own error (within 3 cm it is ≤ 1.5 px by construction; the 10 cm column shows how much of "
                "the model's face lies 3–10 cm from the scan). The model holds beams and ducts besides walls.",
                "", md_table(FACE_HEAD, face_rows)]
    if sheet_bytes:
        out += ["", "![real-scan overlays](img/real_fidelity.png)", "",
                "Overlays (`auto`): green = wall in the mask, blue = wall missed, red = non-wall poché, dark "
                "grey = other poché (between faces, next to a wall), pale orange = a between-faces pixel left "
                "empty, light grey = clutter; against IFC: pale blue = the model section, its faces seen within "
                f"3 cm green (the section's boundary within {MATCH_PX:g} px) or red, unseen faces blue-grey, the "
                "section dark grey. Full-size overlays of every configuration: `benchmarks/real.py --out DIR`."]
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=DATA, help="folder of the real scans (default ../shared/data)")
    ap.add_argument("--out", help="folder for the overlays (default: a new temporary folder)")
    ap.add_argument("--scans", default=",".join(s.key for s in SCANS),
                    help="subset of: " + ", ".join(s.key for s in SCANS) + " (a subset leaves the doc alone)")
    ap.add_argument("--no-doc", action="store_true", help="do not rewrite docs/benchmarks.md")
    a = ap.parse_args(argv)
    if not os.path.isdir(a.data):
        print(f"benchmarks/real.py: the real scans are not there: {a.data} is missing "
              "(see ../shared/README.md); nothing measured", file=sys.stderr)
        return 0
    keys = [k.strip() for k in a.scans.split(",") if k.strip()]
    unknown = [k for k in keys if k not in {s.key for s in SCANS}]
    if unknown:
        ap.error(f"unknown scan {', '.join(unknown)}")
    scans = [s for s in SCANS if s.key in keys]
    missing = [os.path.join(a.data, f) for s in scans for f in (s.file, s.model) if f
               and not os.path.exists(os.path.join(a.data, f))]
    if missing:
        print("benchmarks/real.py: missing " + ", ".join(missing), file=sys.stderr)
        return 1
    out_dir = os.path.abspath(a.out) if a.out else tempfile.mkdtemp(prefix="xs_real_bench_")
    write_doc = not a.no_doc and len(scans) == len(SCANS)
    if not a.no_doc and not write_doc:
        print("a subset of the scans: docs/benchmarks.md is left alone")
    t0 = time.perf_counter()
    rows, face_rows, bands, sheet = run(scans, a.data, out_dir)
    elapsed = time.perf_counter() - t0
    print_table(rows)
    if face_rows:
        print()
        print(md_table(FACE_HEAD, face_rows))
    print(f"\noverlays in {out_dir}")
    if write_doc:
        size = write_sheet(sheet)
        if size is None:
            print(f"contact sheet over {MAX_PNG // 1000} kB: not written")
        else:
            print(f"wrote {os.path.relpath(SHEET, ROOT)} ({size / 1000:.0f} kB)")
        replace_block("real", doc_block(rows, face_rows, bands, elapsed, size))
        print("wrote docs/benchmarks.md (real)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
