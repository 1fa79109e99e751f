"""Hole filling: wall cavities become solid, rooms and courtyards stay open.

A scan samples the two faces of a wall, never its core, so after closing a
wall's section is an outline around an empty cavity.  The background is split
into 4-connected components (the foreground is 8-connected); components that
touch the frame are the outside and are never filled.  Of the enclosed
components ("holes"), a rule decides which are cavities:

``inscribed`` (default, scale-aware)
    fill a hole when its largest inscribed circle is narrower than
    ``max_wall`` metres (default 1.2 m).  A long wall cavity is narrow however
    long it is; a room or courtyard is wide however small its area.
``area`` (the thesis)
    fill holes whose area is below ``max_area`` m²; larger holes are rooms.

The inscribed diameter of a hole is ``(2·max(DT) − 1)·pixel`` where DT is the
Euclidean distance (in pixels) from each hole pixel to the nearest section
pixel: a one-pixel hole has diameter one pixel.

``leak_gap`` (metres, 0 = off) extends the ``inscribed`` rule to cavities whose
outline is broken by occlusion gaps up to that width: see :func:`leaky_cavities`.
:func:`context_fill` (``--context``) fills what the slabs in front of and behind
the cut agree on next to broken outlines.

Whatever proposes a fill, :func:`veto_free` has the last word: a hole at least
``FREE_MIN_WIDTH`` wide in which the scan saw open space through the slab (a
floor, see :mod:`~xsection_addon.core.section.evidence`) over more than
``FREE_SHARE`` of its area is a room, a courtyard or the space between a wall and
a cupboard, never a wall's cavity.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..errors import XSectionError

FILL_RULES = ("inscribed", "area", "none")
#: a hole at least FREE_MIN_WIDTH m wide with free space seen over more than FREE_SHARE of it
#: is not filled
FREE_SHARE, FREE_MIN_WIDTH = 0.2, 0.5
#: thick walls: free space seen within THICK_BEYOND m beyond the outline over THICK_SHARE of it
THICK_BEYOND, THICK_SHARE = 0.3, 0.5
#: ... and walled by the outline over THICK_WALLED of its rim (faces on both sides)
THICK_WALLED = 0.6
#: ... and long: its area at least THICK_ELONGATION squares of its width
THICK_ELONGATION = 3.0
#: ... and with faces across it: THICK_ACROSS of its area nearer a face than free space or shadow
THICK_ACROSS = 0.75
#: ratio between successive levels of the leaky-cavity sweep
LEVEL_STEP = 2 ** 0.5
#: up to this many filled holes (leaky cores) are painted (grown) within their boxes rather than
#: over the whole frame: a bounded loop, so a site with many stays whole-frame passes
FEW_HOLES = 256


@dataclass
class HoleReport:
    enclosed: int = 0       # background components not touching the frame
    filled: int = 0         # of those, filled as cavities
    kept: int = 0           # of those, kept open (rooms, courtyards)
    filled_area_m2: float = 0.0
    leaky_filled_area_m2: float = 0.0
    kept_examples: list = field(default_factory=list)

    def to_dict(self):
        return {"enclosed": self.enclosed, "filled": self.filled, "kept": self.kept,
                "filled_area_m2": round(self.filled_area_m2, 4),
                "leaky_filled_area_m2": round(self.leaky_filled_area_m2, 4)}


def distance(img: np.ndarray) -> np.ndarray:
    """Euclidean distance of every nonzero pixel of ``img`` to the nearest zero pixel, by
    the 5 x 5 chamfer (steps 1, 1.4, 2.1969: within 2 % of the exact distance, which the
    thresholds here do not resolve, at a seventh of the exact transform's cost)."""
    return cv2.distanceTransform(img, cv2.DIST_L2, 5)


def dt_peaks(dist: np.ndarray):
    """Rows, columns and values of the local maxima of a distance map
    (3 × 3, plateaus included).  A connected part of any super-level set
    {DT > h} attains its maximum at one of these, so per-component maxima
    only need these few pixels, not the whole image."""
    dil = cv2.dilate(dist, np.ones((3, 3), np.uint8))
    m = cv2.compare(dist, dil, cv2.CMP_GE) & cv2.compare(dist, 0, cv2.CMP_GT)
    r, c = nonzero(m)
    return r, c, dist[r, c]


def nonzero(mask: np.ndarray):
    """``np.nonzero`` of a 2-D one-byte image (same order), fast when few pixels are set:
    the image is scanned eight pixels at a time as 64-bit words and only the nonzero
    words are looked into."""
    flat = np.ascontiguousarray(mask).view(np.uint8).reshape(-1)
    k = flat.size // 8 * 8
    words = np.flatnonzero(flat[:k].view(np.uint64))
    cand = (words[:, None] * 8 + np.arange(8)).ravel()
    idx = np.concatenate([cand[flat[cand] != 0], k + np.flatnonzero(flat[k:])])
    return np.divmod(idx, mask.shape[1])


def max_per_label(labels: np.ndarray, peaks, n: int) -> np.ndarray:
    """Per label, the largest value of a distance map on it, from the map's ``peaks``
    (:func:`dt_peaks`)."""
    pr, pc, pv = peaks
    out = np.zeros(n, np.float32)
    np.maximum.at(out, labels[pr, pc], pv)
    return out


def labels_of(labels: np.ndarray, rows: np.ndarray, cols: np.ndarray, n: int) -> np.ndarray:
    """Boolean per label: does any of the pixels (rows, cols) carry it?"""
    return np.bincount(labels[rows, cols], minlength=n)[:n] > 0


def border_labels(labels: np.ndarray, n: int) -> np.ndarray:
    """Boolean per label: does the component touch the image edge?"""
    edge = np.concatenate([labels[0, :], labels[-1, :], labels[:, 0], labels[:, -1]])
    return np.bincount(edge, minlength=n)[:n] > 0


def _background_components(closed: np.ndarray):
    bg = cv2.compare(closed, 0, cv2.CMP_EQ)          # 255 where background
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bg, connectivity=4, ltype=cv2.CV_32S)
    border = border_labels(labels, n)
    border[0] = True  # label 0 is the foreground itself
    return bg, n, labels, stats, border


def find_holes(closed: np.ndarray, pixel: float, rule: str = "inscribed",
               max_wall: float = 1.2, max_area: float = 2.0, leak_gap: float = 0.0):
    """Holes of ``closed`` that are wall cavities, as a 0/255 image, plus a report."""
    if rule not in FILL_RULES:
        raise XSectionError(f"unknown fill rule '{rule}' (use one of: {', '.join(FILL_RULES)})")
    report = HoleReport()
    holes = np.zeros_like(closed)
    if rule == "none":
        return holes, report
    bg, n, labels, stats, border = _background_components(closed)
    enclosed = ~border
    report.enclosed = int(enclosed.sum())
    fill = np.zeros(n, dtype=bool)
    dist = None
    if rule == "area":
        if max_area <= 0:
            raise XSectionError(f"--max-hole-area must be > 0 m², got {max_area}")
        area_m2 = stats[:, cv2.CC_STAT_AREA] * pixel * pixel
        fill = enclosed & (area_m2 < max_area)
    else:
        if max_wall <= 0:
            raise XSectionError(f"--max-wall must be > 0 metres, got {max_wall}")
        dist = distance(bg)
        peaks = dt_peaks(dist)
        # keep a hole when its inscribed diameter (2·maxDT − 1) px reaches max_wall
        wide_level = (max_wall / pixel + 1.0) / 2.0
        w = peaks[2] >= wide_level
        wide = labels_of(labels, peaks[0][w], peaks[1][w], n)
        fill = enclosed & ~wide
    report.filled = int(fill.sum())
    report.kept = report.enclosed - report.filled
    ids = np.flatnonzero(fill)
    box = stats[ids, cv2.CC_STAT_WIDTH] * stats[ids, cv2.CC_STAT_HEIGHT]
    if len(ids) <= FEW_HOLES and box.sum() <= labels.size // 4:
        # a few holes in a large frame: painted within their boxes
        for i in ids:
            x, y, w, h = stats[i, :4]
            win = holes[y:y + h, x:x + w]
            win[labels[y:y + h, x:x + w] == i] = 255
    else:
        holes = np.where(fill, 255, 0).astype(np.uint8)[labels]
    report.filled_area_m2 = float(stats[fill, cv2.CC_STAT_AREA].sum() * pixel * pixel)
    if rule == "inscribed" and leak_gap > 0:
        leaky = leaky_cavities(closed, pixel, max_wall, leak_gap, dist=dist, peaks=peaks)
        add = (leaky > 0) & (holes == 0)
        report.leaky_filled_area_m2 = float(np.count_nonzero(add) * pixel * pixel)
        holes[add] = 255
    return holes, report


def leaky_cavities(closed: np.ndarray, pixel: float, max_wall: float, leak_gap: float,
                   prominence: float = 0.75, dist=None, peaks=None) -> np.ndarray:
    """Cavities whose outline is broken by gaps narrower than ``leak_gap``.

    An occlusion hole in one face of a wall (or a corner the scan did not
    reach) joins the wall's cavity to the room beside it, so the cavity is
    no longer an enclosed hole.  In the distance map DT of the background
    such a cavity is still a *basin*: a region whose DT peaks at half the
    wall thickness and that joins the room only through a pass (saddle) of
    DT = gap / 2.  At levels h = 1, √2, 2, ... pixels up to ``leak_gap / 2``,
    the parts of {DT > h} that hold no wide pixel (DT ≥ half of
    ``max_wall``), do not touch the frame, and peak at ``h / prominence`` or
    more are cavity cores; each core grown back by h (within the
    background) is filled.  Doorways, niches and room corners are not
    basins (DT rises from them into the room), so they stay open.
    """
    bg = cv2.compare(closed, 0, cv2.CMP_EQ)
    if dist is None:
        dist = distance(bg)
    pr, pc, pv = dt_peaks(dist) if peaks is None else peaks
    wide_peak = pv >= (max_wall / pixel + 1.0) / 2.0
    h_max = leak_gap / pixel / 2.0
    # each core pixel remembers the lowest level it was found at: that is how far it grows
    # (levels run from high to low, so a lower level overwrites)
    radius = np.zeros(closed.shape, np.float32)
    boxes = []                                  # (x, y, w, h) of every core
    flood = 8 | cv2.FLOODFILL_MASK_ONLY | (255 << 8)
    levels = []
    h = 1.0
    while h <= h_max + 1e-9:
        levels.append(h)
        h *= LEVEL_STEP
    for h in reversed(levels):
        core = cv2.compare(dist, h, cv2.CMP_GT)
        n, lab = cv2.connectedComponents(core, connectivity=8, ltype=cv2.CV_32S)
        if n > 1:
            bad = labels_of(lab, pr[wide_peak], pc[wide_peak], n) | border_labels(lab, n)
            bad[0] = True
            high = pv >= h / prominence
            good = ~bad & labels_of(lab, pr[high], pc[high], n)
            if good.any():
                hr, hc = pr[high], pc[high]
                on = good[lab[hr, hc]]
                _, first = np.unique(lab[hr[on], hc[on]], return_index=True)
                if boxes is not None and len(boxes) + len(first) <= FEW_HOLES:
                    # a few cores: each flooded from one of its peaks, not looked up in the frame
                    mask = np.zeros((closed.shape[0] + 2, closed.shape[1] + 2), np.uint8)
                    for y, x in zip(hr[on][first], hc[on][first]):
                        _, _, _, (bx, by, bw, bh) = cv2.floodFill(core, mask, (int(x), int(y)), 0, 0, 0, flood)
                        radius[by:by + bh, bx:bx + bw][mask[by + 1:by + bh + 1, bx + 1:bx + bw + 1] > 0] = h
                        boxes.append((bx, by, bw, bh))
                else:
                    # many: one lookup over the frame, and grown over the frame below
                    np.putmask(radius, np.take(good, lab), h)
                    boxes = None
    if boxes is None:
        return _grow(radius, bg)
    out = np.zeros_like(closed)
    if not boxes:
        return out
    # a pixel within m of a core's box (m above the largest level) is grown the same in a window
    # reaching 2·m around the box as in the whole frame: chamfer paths of length r stay within
    # r of both ends, so no core outside the window comes within reach.  A box inside another
    # is covered by it.
    m = int(np.ceil(levels[-1])) + 1
    rows, cols = closed.shape
    kept = []
    for bx, by, bw, bh in sorted(set(boxes), key=lambda b: -b[2] * b[3]):
        if any(kx <= bx and ky <= by and bx + bw <= kx + kw and by + bh <= ky + kh for kx, ky, kw, kh in kept):
            continue
        kept.append((bx, by, bw, bh))
        y0, y1 = max(0, by - 2 * m), min(rows, by + bh + 2 * m)
        x0, x1 = max(0, bx - 2 * m), min(cols, bx + bw + 2 * m)
        grown = _grow(radius[y0:y1, x0:x1], bg[y0:y1, x0:x1]) > 0
        # only the part within m of the box is exact
        oy0, ox0 = max(0, by - m) - y0, max(0, bx - m) - x0
        oy1, ox1 = min(rows, by + bh + m) - y0, min(cols, bx + bw + m) - x0
        sub = out[y0 + oy0:y0 + oy1, x0 + ox0:x0 + ox1]
        sub[grown[oy0:oy1, ox0:ox1]] = 255
    return out


def _grow(radius: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """Every core pixel (``radius`` > 0) grown by its radius within the background, at once:
    the distance to the nearest core pixel, labelled."""
    seeds = np.where(radius > 0, 0, 255).astype(np.uint8)
    d2, lab = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    r_of = np.concatenate([[0.0], radius[radius > 0]]).astype(np.float32)
    return np.where((d2 <= r_of[lab]) & (bg > 0), 255, 0).astype(np.uint8)


def fill_holes(closed: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """The closed section with its cavity holes filled."""
    return np.maximum(closed, holes)


def context_fill(filled: np.ndarray, neighbours: Sequence[np.ndarray], loose: np.ndarray,
                 reach: int = 3) -> np.ndarray:
    """Cavity pixels that the slabs in front of and behind the cut agree on.

    An occlusion can take a whole stretch of a wall's face out of the slab,
    too long to bridge; the same face is usually there a little above and
    below (or in front and behind).  A background pixel of the cut that both
    neighbouring sections fill is taken as solid — but only in connected
    pieces touched by two free ends of broken outlines (within ``reach``
    pixels: the two ends of the broken face), so an opening whose reveals were
    scanned (a window narrower than the slab offset, say) stays open.
    """
    if len(neighbours) < 2 or not len(loose):
        return np.zeros_like(filled)
    both = neighbours[0].copy()
    for other in neighbours[1:]:
        both = cv2.bitwise_and(both, other)
    cand = cv2.bitwise_and(both, cv2.compare(filled, 0, cv2.CMP_EQ))
    n, lab = cv2.connectedComponents(cand, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return np.zeros_like(filled)
    h, w = filled.shape
    xy = np.round(loose).astype(np.int64)
    xs, ys = np.clip(xy[:, 0], 0, w - 1), np.clip(xy[:, 1], 0, h - 1)
    # which pieces each free end touches (its (2·reach+1)² neighbourhood), each piece once per end
    oy, ox = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    ids = lab[np.clip(ys[:, None] + oy.ravel(), 0, h - 1), np.clip(xs[:, None] + ox.ravel(), 0, w - 1)]
    end_piece = np.unique(np.arange(len(xs), dtype=np.int64)[:, None] * n + ids)
    touched = np.bincount(end_piece % n, minlength=n)
    touched[0] = 0
    # a face broken by an occlusion leaves two free ends on the piece behind it
    hit = touched >= 2
    return np.where(hit, 255, 0).astype(np.uint8)[lab]


def veto_free(holes: np.ndarray, free, pixel: float, share: float = FREE_SHARE,
              min_width: float = FREE_MIN_WIDTH) -> tuple:
    """``holes`` without the connected holes at least ``min_width`` wide in which free
    space was seen over more than ``share`` of their area (``free``: bool image or None).
    Narrower holes are left alone: no room is that narrow, and a cloud without occlusion
    (mesh vertices, generated solids) shows a wall's underside through its cavity.
    Returns ``(holes, vetoed)``."""
    if free is None or not holes.any() or not free.any():
        return holes, 0
    h8 = (holes > 0).astype(np.uint8)
    n, lab = cv2.connectedComponents(h8, connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return holes, 0
    # counted over the hole pixels only (label 0, the rest, is never vetoed)
    r, c = nonzero(h8)
    lh = lab[r, c]
    area = np.bincount(lh, minlength=n)
    seen = np.bincount(lh[free[r, c]], minlength=n)
    # the largest distance of each hole: a 4-connected hole's largest pixel is a 3 x 3 peak
    # (one touching another hole diagonally is 1 from the outline), so this is max_per_label
    half = np.zeros(n, np.float32)
    np.maximum.at(half, lh, distance(h8)[r, c])
    bad = (seen > share * area) & (2 * half * pixel >= min_width)
    bad[0] = False
    if not bad.any():
        return holes, 0
    out = holes.copy()
    drop = bad[lh]
    out[r[drop], c[drop]] = 0
    return out, int(bad.sum())


def thick_cavities(outline: np.ndarray, free, pixel: float, max_wall: float, thick_wall: float,
                   beyond: float = THICK_BEYOND) -> np.ndarray:
    """The cores of thick walls (fortification curtains, towers), enclosed or not.

    Where the scan saw neither a surface nor free space (no floor through the slab) it
    *knows nothing*; a connected region of that, nearer the faces than the free space
    (a core opens at an unscanned end into the shadow behind it, which borders free
    space), wider than ``max_wall`` and at most ``thick_wall`` inscribed, is a wall's core
    when it is walled by the outline over THICK_WALLED of its rim (faces on both sides),
    free space is seen around it (within ``beyond`` metres of the core, outside the faces)
    over THICK_SHARE of that ring, it is long (a curtain, the ring of a tower:
    THICK_ELONGATION squares of its width), and faces lie across it (THICK_ACROSS of its
    area is nearer a face than anything else it borders).  A room looked into through a
    door is not: the unseen margin along its walls is half nearer the free space seen
    inside.  A room nobody looked into is walled by thin walls whose cavities, not free
    space, lie beyond (and a room seen only from outside is no longer than it is wide); the
    shadow behind a column is bounded by free space, not by the outline; the unscanned
    inside of a building seen from the street is wider than any wall.

    The candidates (by width, away from the frame's edge, long) come from whole-frame
    passes; the other tests look only as far as ``beyond`` and ``thick_wall`` around them,
    so up to FEW_HOLES candidates are tested each in a window around its box, more over the
    whole frame."""
    if free is None or thick_wall <= max_wall:
        return np.zeros_like(outline)
    fab = outline > 0
    # what the scan knows nothing of, and of that the part nearer the faces than the free space:
    # a core opens at an unscanned end into the shadow behind it, which borders free space
    d_fab = distance((~fab).view(np.uint8))
    d_free = distance((~free).view(np.uint8))
    unknown = (~fab & ~free & (d_fab <= d_free)).astype(np.uint8)
    n, lab, st, _ = cv2.connectedComponentsWithStats(unknown, connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return np.zeros_like(outline)
    dist = distance(unknown)
    pr, pc, pv = dt_peaks(dist)
    lo, hi = (max_wall / pixel + 1) / 2, (thick_wall / pixel + 1) / 2
    cand = labels_of(lab, pr[pv >= lo], pc[pv >= lo], n) & ~labels_of(lab, pr[pv >= hi], pc[pv >= hi], n)
    cand &= ~border_labels(lab, n)
    cand[0] = False
    # long: a wall's core is (a curtain, a tower's ring), a room seen only from outside is not
    # (the short ones still take their rims and rings from the others)
    width = max_per_label(lab, (pr, pc, pv), n)
    ids = np.flatnonzero(cand & (st[:, cv2.CC_STAT_AREA] >= THICK_ELONGATION * (2 * width) ** 2))
    if not len(ids):
        return np.zeros_like(outline)
    r = max(2, int(round(beyond / pixel)))
    tested, cand = cand, np.zeros(n, bool)
    if len(ids) > FEW_HOLES:
        cand[ids] = _thick_tests(lab, tested, fab, free, unknown, dist, r, n)[ids]
    else:
        # a window around each box: a ring pixel's nearest candidate is exact within 2r + 2
        # of the box, the distance across within the widest core
        m = max(2 * r + 2, int(np.ceil(hi)) + 2)
        rows, cols = lab.shape
        for i in ids:
            x, y, w, h = st[i, :4]
            win = np.s_[max(0, y - m):min(rows, y + h + m), max(0, x - m):min(cols, x + w + m)]
            cand[i] = _thick_tests(lab[win], tested, fab[win], free[win], unknown[win], dist[win], r, n)[i]
    return np.where(cand[lab], 255, 0).astype(np.uint8)


def _thick_tests(lab, cand, fab, free, unknown, dist, r: int, n: int) -> np.ndarray:
    """Per label, whether a thick-wall candidate (``cand``) of ``lab`` passes the tests that
    look around it (:func:`thick_cavities`): walled, free space seen in its ring, faces
    across it."""
    lab_c = np.where(cand[lab], lab, 0).astype(np.float32)
    # the rim: pixels just outside each candidate, by what they are
    rim_lab = cv2.dilate(lab_c, np.ones((3, 3), np.uint8)).astype(np.int32)
    rim = (rim_lab > 0) & (lab_c == 0)
    walled = np.bincount(rim_lab[rim & fab], minlength=n) >= THICK_WALLED * np.bincount(rim_lab[rim], minlength=n)
    # the ring beyond the outline, within ``r`` pixels of a candidate (each pixel going with
    # its nearest candidate): free space seen there
    d_c, near = cv2.distanceTransformWithLabels(np.where(lab_c > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, 5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    cy, cx = np.nonzero(lab_c > 0)              # zero pixels in raster order: label k is the k-th
    ring_lab = np.concatenate([[0], lab[cy, cx]]).astype(np.int32)[near]
    ring = (d_c <= r) & (lab_c == 0) & ~fab
    tot = np.bincount(ring_lab[ring], minlength=n)
    seen = np.bincount(ring_lab[ring & free], minlength=n)
    # walled across: a core's pixels are nearest a face, while the unseen margin of a room
    # looked into through a door is half nearer the free space seen inside it
    inside = (lab_c > 0) & (unknown > 0)
    d_other = distance((fab | (unknown > 0)).view(np.uint8))   # to what is neither face nor core
    by_face = inside & (d_other > dist + 0.5)
    across = np.bincount(lab[by_face], minlength=n) >= THICK_ACROSS * np.bincount(lab[inside], minlength=n)
    return walled & (tot > 0) & (seen >= THICK_SHARE * tot) & across
