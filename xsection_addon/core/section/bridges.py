"""Outline completion: extend broken wall faces until they meet something.

A wall scanned from both sides is, after closing, a closed outline around its
cavity.  Where something hid part of a face (a bush, a ladder, the scanner's
shadow) the outline breaks; the cavity then opens into the room or the
outside and hole filling leaves the wall hollow.  A break shows as *free
ends*: the face line simply stops.  A doorway or a window does not — there
the face turns into the scanned reveal and the outline stays closed.

The closed raster is thinned to a one-pixel skeleton (Zhang–Suen, from
opencv-contrib), spurs of a few pixels are pruned, and each free end gets a
direction from the last pixels of its skeleton line.  Every free end is then
*extended* along its direction — as a draughtsman extends a line in CAD —
stopping where it first meets the outline or another extension (a corner
whose vertex was not scanned).  It may run up to ``max_gap`` only when it
lands on the other piece of a broken face (a free end facing it), up to a
wall thickness to meet another extension at a corner, and otherwise only
half of that.  Extensions that meet nothing are dropped.  Two free ends side by side (a
wall's two faces whose end face was hidden) are joined by a cap first, so a
doorway whose reveals were missed is capped on both sides rather than
bridged.  Extensions only help find holes:
the pipeline runs :func:`xsection_addon.core.section.fill.find_holes` on the extended
outline and keeps just the extensions that border a filled cavity, so one
that crosses, say, a doorway of a wall scanned from one side only (which
encloses a room, not a cavity) is dropped again, and a hole enclosed mostly by
guessed extensions is not filled (:func:`drop_invented_holes`).
"""
from __future__ import annotations

import cv2
import numpy as np

from .fill import nonzero

#: spur length pruned from the skeleton, and skeleton pixels traced back from a
#: free end for its direction (pixels)
PRUNE, TAIL = 3, 10
#: images larger than this many pixels are thinned at half resolution
THIN_FULL = 3_000_000
#: two free ends pointing the same way within this angle (degrees) may be capped, when their
#: lines run side by side (over CAP_SHARE of) CAP_PARALLEL metres behind them
CAP_ANGLE, CAP_PARALLEL, CAP_SHARE = 20.0, 0.5, 0.5
#: a free end extended side-on or to a corner must end a line straight over this length (m)
STRAIGHT = 0.25
#: two extensions meet at a corner only at 60 to 120 degrees (a hidden corner of walls, not a wedge)
CORNER_SIN = 0.87
_OFFSETS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _neighbours(sk: np.ndarray) -> np.ndarray:
    return cv2.filter2D((sk > 0).astype(np.uint8), cv2.CV_8U, np.ones((3, 3), np.uint8),
                        borderType=cv2.BORDER_CONSTANT)


def free_ends(closed: np.ndarray, min_length: int, straight_px: int = 0):
    """Free ends of the outline skeleton: (x, y) positions, unit directions pointing
    out of their line, and whether the line is straight over its last ``straight_px``
    pixels (within a pixel of a fitted line), for skeleton parts of ``min_length``
    pixels or more.

    The outline is thinned at full and at half resolution and the ends of both
    are kept (an end found by both, once): the coarse
    skeleton merges one-pixel gaps and ragged spurs, so it finds ends and
    directions the fine one misses at broken corners, and vice versa.  Above
    ``THIN_FULL`` pixels only the half-resolution skeleton is made (cost)."""
    if closed.size > THIN_FULL:
        return _free_ends(closed, min_length, 2, straight_px)
    pos, dirs, st = _free_ends(closed, min_length, 1, straight_px)
    p2, d2, s2 = _free_ends(closed, min_length, 2, straight_px)
    if len(pos) and len(p2):
        # the same end seen twice: the coarse one sits up to 2·PRUNE + 2 pixels further back
        dist = np.hypot(*(p2[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        same = (dist <= 2 * PRUNE + 4) & (d2 @ dirs.T > 0.7)
        keep = ~same.any(axis=1)
        p2, d2, s2 = p2[keep], d2[keep], s2[keep]
    return np.concatenate([pos, p2]), np.concatenate([dirs, d2]), np.concatenate([st, s2])


def _free_ends(closed: np.ndarray, min_length: int, scale: int, straight_px: int = 0):
    if scale > 1:
        h, w = closed.shape
        small = cv2.resize(closed, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
        closed = cv2.compare(small, 0, cv2.CMP_GT)
    sk = cv2.ximgproc.thinning(closed)
    for _ in range(PRUNE):          # prune spurs: remove end pixels a few times
        sk[(sk > 0) & (_neighbours(sk) == 2)] = 0
    n, lab, stats, _ = cv2.connectedComponentsWithStats(sk, connectivity=8, ltype=cv2.CV_32S)
    big = stats[:, cv2.CC_STAT_AREA] >= max(4, min_length // scale)
    big[0] = False
    ey, ex = np.nonzero((sk > 0) & (_neighbours(sk) == 2) & big[lab])
    if len(ey) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool)
    tail = max(4, TAIL // scale)
    long_ = max(tail, straight_px // scale)
    path = _trace(sk > 0, ey, ex, long_)   # (E, steps + 1, 2) y, x; NaN after a stop
    near = path[:, :tail + 1]
    steps = np.sum(np.isfinite(near[:, :, 0]), axis=1)
    mean = np.nanmean(near, axis=1)
    vec = np.stack([ex - mean[:, 1], ey - mean[:, 0]], axis=1)
    norm = np.hypot(vec[:, 0], vec[:, 1])
    ok = (steps >= 4) & (norm > 1e-6)
    pos = np.stack([ex, ey], axis=1).astype(np.float64) * scale + (scale - 1) / 2.0
    return pos[ok], vec[ok] / norm[ok, None], _straight(path, long_, scale)[ok]


def _straight(path: np.ndarray, steps: int, scale: int) -> np.ndarray:
    """Traced paths that run their whole length (80 %) within a pixel of a straight line."""
    n = np.sum(np.isfinite(path[:, :, 0]), axis=1)
    with np.errstate(invalid="ignore"):
        d = path - np.nanmean(path, axis=1)[:, None, :]
        cyy = np.nanmean(d[..., 0] ** 2, axis=1)
        cxx = np.nanmean(d[..., 1] ** 2, axis=1)
        cxy = np.nanmean(d[..., 0] * d[..., 1], axis=1)
    minor = 0.5 * (cxx + cyy - np.sqrt((cxx - cyy) ** 2 + 4 * cxy ** 2))
    return (n >= 0.8 * (steps + 1)) & (minor <= (1.0 / scale) ** 2)


_OFF = np.array(_OFFSETS)                            # (8, 2) dy, dx
_ORTHO = (np.abs(_OFF).sum(axis=1) == 1)


def _trace(on: np.ndarray, ey: np.ndarray, ex: np.ndarray, steps: int) -> np.ndarray:
    """Walk every free end back along its one-pixel line, all ends at once.

    At each step an end moves to its single unvisited skeleton neighbour; at a
    staircase (two candidates that touch each other) it takes the orthogonal
    one; anything else (a junction, the line's other end) stops it.
    """
    h, w = on.shape
    e = len(ey)
    out = np.full((e, steps + 1, 2), np.nan)
    cur = np.stack([ey, ex], axis=1).astype(np.int64)
    prev = cur.copy()
    prev2 = cur.copy()
    out[:, 0] = cur
    alive = np.ones(e, bool)
    for k in range(1, steps + 1):
        nb = cur[:, None, :] + _OFF[None, :, :]                     # (E, 8, 2)
        inb = (nb[..., 0] >= 0) & (nb[..., 0] < h) & (nb[..., 1] >= 0) & (nb[..., 1] < w)
        cand = np.zeros((e, 8), bool)
        cand[inb] = on[nb[..., 0][inb], nb[..., 1][inb]]
        for old in (prev, prev2):
            cand &= ~np.all(nb == old[:, None, :], axis=2)
        count = cand.sum(axis=1)
        pick = np.argmax(cand, axis=1)
        two = count == 2
        if two.any():
            # a staircase: the two candidates are neighbours of each other -> the orthogonal one
            idx = np.flatnonzero(two)
            c2 = np.argsort(~cand[idx], axis=1, kind="stable")[:, :2]
            a, b = _OFF[c2[:, 0]], _OFF[c2[:, 1]]
            touching = np.abs(a - b).max(axis=1) == 1
            ortho_first = _ORTHO[c2[:, 0]]
            choice = np.where(ortho_first, c2[:, 0], c2[:, 1])
            ok2 = touching & (_ORTHO[c2[:, 0]] ^ _ORTHO[c2[:, 1]])
            pick[idx[ok2]] = choice[ok2]
            count[idx[ok2]] = 1
        move = alive & (count == 1)
        alive = move
        if not alive.any():
            break
        nxt = cur + _OFF[pick]
        prev2 = np.where(move[:, None], prev, prev2)
        prev = np.where(move[:, None], cur, prev)
        cur = np.where(move[:, None], nxt, cur)
        out[move, k] = cur[move]
    return out


def bridges(closed: np.ndarray, pixel: float, max_gap: float = 2.5, max_side: float = 0.6,
            max_cap: float = 1.2, min_length: float = 0.3):
    """Extensions of the free ends, as a list of segments ((x0, y0), (x1, y1)), and
    the (x, y) of the free ends whose extension met nothing.

    An extension may run up to ``max_gap`` when it ends at the other piece of a
    broken face (a free end facing it, near where the ray meets the outline);
    one that meets anything else (a reveal, a wall, furniture) may run only
    ``max_side``, and two extensions meeting at a corner only ``max_cap``.
    Two free ends left side by side, pointing the same way and less than
    ``max_cap`` apart (a wall's two faces whose end was not scanned) are
    joined by a cap.
    """
    if max_gap <= 0:
        return [], np.zeros((0, 2))
    pos, dirs, straight = free_ends(closed, max(4, int(round(min_length / pixel))),
                                    int(round(STRAIGHT / pixel)))
    m = len(pos)
    if m == 0:
        return [], pos
    h, w = closed.shape
    L = max(2, int(round(max_gap / pixel)))
    side = max(2, int(round(max_side / pixel)))
    cap_px = max(2, int(round(max_cap / pixel)))
    segs = []
    near_px = cv2.distanceTransform(cv2.compare(closed, 0, cv2.CMP_EQ), cv2.DIST_L2, 5)
    capped = _caps(pos, dirs, cap_px, segs, straight, near_px, max(4, int(round(CAP_PARALLEL / pixel))))
    ks = np.arange(2, L + 6, dtype=np.float64)
    # first outline pixel along each ray (a 3-pixel-wide probe, so a parallel offset of a
    # pixel still counts as meeting the other piece of the face)
    fg = cv2.dilate(closed, np.ones((3, 3), np.uint8)) > 0
    xs = pos[:, None, 0] + ks[None, :] * dirs[:, None, 0]
    ys = pos[:, None, 1] + ks[None, :] * dirs[:, None, 1]
    xi, yi = np.round(xs).astype(np.int64), np.round(ys).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    hit = np.zeros_like(inside)
    hit[inside] = fg[yi[inside], xi[inside]]
    # the line's own pixels right behind the end are not a hit: require a miss first
    miss_seen = np.cumsum(~hit, axis=1) > 0
    hit &= miss_seen
    k_first = np.argmax(hit, axis=1)
    first = np.where(hit.any(axis=1), ks[k_first], np.inf)
    # a long extension must end at the other piece of a broken face: another free end
    # that faces it (pointing back along the ray) close to where the ray meets the outline
    hit_xy = pos + np.where(np.isfinite(first), first, 0.0)[:, None] * dirs
    gap_dist = np.hypot(*(hit_xy[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    facing = (dirs @ dirs.T) <= -np.cos(np.radians(30))
    np.fill_diagonal(facing, False)
    tol = np.maximum(4.0, 0.08 * first)[:, None]
    meets_end = (facing & (gap_dist <= tol) & ~capped[None, :]).any(axis=1)
    # a side-on or corner extension continues a straight face (not a spur, a corner's
    # rounding or the edge of a blob): otherwise it draws a wedge
    first = np.where((meets_end | ((first <= side) & straight)) & ~capped, first, np.inf)
    # crossings of two extensions: p_i + s d_i = p_j + t d_j with 0 < s, t
    cross = dirs[:, None, 0] * dirs[None, :, 1] - dirs[:, None, 1] * dirs[None, :, 0]
    rel = pos[None, :, :] - pos[:, None, :]
    with np.errstate(all="ignore"):
        s = (rel[..., 0] * dirs[None, :, 1] - rel[..., 1] * dirs[None, :, 0]) / cross
        t = (rel[..., 0] * dirs[:, None, 1] - rel[..., 1] * dirs[:, None, 0]) / cross
        meet = (np.abs(cross) > CORNER_SIN) & (s > 0) & (t > 0) & (s <= cap_px) & (t <= cap_px) & \
               (s <= first[:, None]) & (t <= first[None, :])
    meet &= ~capped[:, None] & ~capped[None, :] & straight[:, None] & straight[None, :]
    np.fill_diagonal(meet, False)
    s_meet = np.where(meet, s, np.inf).min(axis=1) if m > 1 else np.full(m, np.inf)
    stop = np.minimum(first, s_meet)
    ok = np.isfinite(stop) & (stop <= L)
    for i in np.flatnonzero(ok):
        a = (int(round(pos[i, 0])), int(round(pos[i, 1])))
        b = (int(round(pos[i, 0] + stop[i] * dirs[i, 0])), int(round(pos[i, 1] + stop[i] * dirs[i, 1])))
        kind = "corner" if s_meet[i] < first[i] else ("gap" if meets_end[i] else "side")
        segs.append(Segment(a, b, kind))
    return segs, pos[~(ok | capped)]


class Segment(tuple):
    """An extension (a, b) with its kind: ``gap`` (lands on the facing piece of
    a broken face), ``side`` (meets a line side-on), ``corner`` (meets another
    extension) or ``cap`` (closes a wall end)."""

    def __new__(cls, a, b, kind):
        seg = super().__new__(cls, (a, b))
        seg.kind = kind
        return seg


def _caps(pos, dirs, cap_px, segs, straight, near_px, parallel_px):
    """Wall ends: two free ends of straight lines (``straight``) side by side, pointing
    the same way, less than a wall thickness apart, whose lines run side by side at that
    distance for ``parallel_px`` behind the ends (a wall's two faces whose end face or
    reveal was not scanned; ``near_px``: distance of every pixel to the outline) get a
    cap, appended to ``segs``.  They are matched before any extension: at a doorway whose
    reveals were missed the faces on either side are capped, not run across the opening.
    The end of an arc, a door leaf or a cupboard's side beside a wall is no second face:
    capping it draws a wedge.  Returns the mask of capped ends."""
    m = len(pos)
    capped = np.zeros(m, bool)
    if m < 2:
        return capped
    same = (dirs @ dirs.T >= np.cos(np.radians(CAP_ANGLE))) & straight[:, None] & straight[None, :]
    rel = pos[None, :, :] - pos[:, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    along = np.einsum("ik,ijk->ij", dirs, rel)          # how far j is ahead of i
    lateral = np.sqrt(np.maximum(dist ** 2 - along ** 2, 0.0))
    cap = same & (lateral >= 2) & (lateral <= cap_px) & (np.abs(along) <= lateral)
    ia, ib = np.nonzero(cap)
    if len(ia):
        # behind end a, offset across to b's line: b's face must be there (CAP_SHARE of the way)
        h, w = near_px.shape
        off = rel[ia, ib] - along[ia, ib][:, None] * dirs[ia]
        # from the nearer of the two ends back (b may stop short of a)
        t = np.maximum(0.0, -along[ia, ib])[:, None] + np.linspace(0.0, parallel_px, 9)[None, :]
        px = pos[ia, None, 0] + off[:, None, 0] - t * dirs[ia, None, 0]
        py = pos[ia, None, 1] + off[:, None, 1] - t * dirs[ia, None, 1]
        xi = np.clip(np.round(px).astype(np.int64), 0, w - 1)
        yi = np.clip(np.round(py).astype(np.int64), 0, h - 1)
        beside = (near_px[yi, xi] <= 2.0).mean(axis=1) >= CAP_SHARE
        cap[ia[~beside], ib[~beside]] = False
        cap &= cap.T

    for a, b in zip(*np.unravel_index(np.argsort(np.where(cap, dist, np.inf), axis=None), dist.shape)):
        if not cap[a, b]:
            break
        if capped[a] or capped[b] or a > b:
            continue
        capped[a] = capped[b] = True
        back, front = (a, b) if along[a, b] >= 0 else (b, a)
        q = pos[back] + abs(along[a, b]) * dirs[back]
        pb, qq, pf = (tuple(int(round(c)) for c in v) for v in (pos[back], q, pos[front]))
        segs.append(Segment(pb, qq, "cap"))
        segs.append(Segment(qq, pf, "cap"))
    return capped


def draw(segments, shape) -> np.ndarray:
    out = np.zeros(shape, np.uint8)
    for a, b in segments:
        cv2.line(out, a, b, 255, 1, cv2.LINE_8)
    return out


def _segment_pixels(a, b):
    """Integer (x, y) pixels of the segment a-b (sampled every half pixel)."""
    (x0, y0), (x1, y1) = a, b
    n = int(2 * max(abs(x1 - x0), abs(y1 - y0))) + 1
    t = np.linspace(0.0, 1.0, n + 1)
    xy = np.unique(np.stack([np.round(x0 + t * (x1 - x0)), np.round(y0 + t * (y1 - y0))], axis=1)
                   .astype(np.int64), axis=0)
    return xy[:, 0], xy[:, 1]


def supported(segments, holes: np.ndarray, share: float = 0.5) -> np.ndarray:
    """The extensions with a filled cavity right behind at least ``share`` of
    their length (0/255 image): an extension that closes a wall's face has
    the cavity all along it; one that only grazes a hole does not."""
    near = cv2.dilate(holes, np.ones((3, 3), np.uint8)) > 0
    h, w = holes.shape
    keep = []
    for a, b in segments:
        x, y = _segment_pixels(a, b)
        inb = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        x, y = x[inb], y[inb]
        if len(x) and np.count_nonzero(near[y, x]) >= share * len(x):
            keep.append((a, b))
    return draw(keep, holes.shape)


def drop_invented_holes(holes: np.ndarray, closed: np.ndarray, extensions: np.ndarray,
                        reach: int, share: float = 0.5) -> tuple:
    """Holes more than ``share`` of whose rim is guessed extension, not scanned outline.

    Completion may only *close* a cavity the scan outlined; a region enclosed
    mostly by corner or side-on extensions (two of them meeting off a
    buttress, say) was invented by them.  Returns the holes without those, and
    how many were dropped."""
    n, lab = cv2.connectedComponents(holes, connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return holes, 0
    h, w = holes.shape
    hy, hx = nonzero(holes)
    lh = lab[hy, hx]
    # the rim: pixels outside the holes beside one (of its 4 neighbours), with the hole label
    # beside it (the largest, 0 = none); looked up around the hole pixels only
    ny = np.concatenate([hy - 1, hy + 1, hy, hy])
    nx = np.concatenate([hx, hx, hx - 1, hx + 1])
    on = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
    flat = np.unique(ny[on] * w + nx[on])
    ry, rx = np.divmod(flat, w)
    out_of_hole = holes[ry, rx] == 0
    ry, rx = ry[out_of_hole], rx[out_of_hole]
    beside = np.zeros(len(ry), lab.dtype)
    for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        y, x = ry + dy, rx + dx
        inb = (y >= 0) & (y < h) & (x >= 0) & (x < w)
        beside[inb] = np.maximum(beside[inb], lab[y[inb], x[inb]])
    ext = extensions[ry, rx] > 0
    scanned = (closed[ry, rx] > 0) & ~ext
    n_ext = np.bincount(beside[ext], minlength=n)
    n_scan = np.bincount(beside[scanned], minlength=n)
    suspect = n_ext > share * (n_ext + n_scan)
    suspect[0] = False
    if not suspect.any():
        return holes, 0
    # a bite out of the scanned solid (an occlusion in a thick band) lies inside the solid's
    # closing by the extensions' reach (pixels); a region off a convex corner does not
    reach = max(3, int(reach))
    out = holes.copy()
    dropped = 0
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    for lb in np.flatnonzero(suspect):
        ys, xs = hy[lh == lb], hx[lh == lb]
        y0, y1 = max(0, ys.min() - 2 * reach), min(h, ys.max() + 2 * reach + 1)
        x0, x1 = max(0, xs.min() - 2 * reach), min(w, xs.max() + 2 * reach + 1)
        solid = cv2.morphologyEx(closed[y0:y1, x0:x1], cv2.MORPH_CLOSE, ker)
        inside = np.count_nonzero(solid[ys - y0, xs - x0])
        if inside < 0.5 * len(ys):
            out[ys, xs] = 0
            dropped += 1
    return out, dropped
