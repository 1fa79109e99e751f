"""Building fabric or clutter: which part of the closed raster is poché.

Every pixel of the closed raster is evidence and stays in the output; this stage
only decides its class (:class:`~xsection_addon.core.section.evidence.Evidence`
gives the measurements):

* **Through** (plans).  A raw pixel is fabric when its structure runs up through
  the slab (to the ceiling, indoors).  Closed pixels take the majority class of the
  raw pixels within ``SMOOTH`` metres.  A *line piece* (a coherent run between
  corners) is one surface: when most of its raw pixels run through, all of it does
  (a patch missing above a face); when most do not, it is clutter — unless it joins
  two fabric pieces, as a face whose upper part was not scanned does (a shelf's
  side or a box against a wall joins at most one).  A structure standing on its own
  whose raw pixels mostly stop short of the ceiling (a sofa, a table) is clutter as a
  whole.
* **Foliage**.  Plans: raw pixels whose slab layers are mostly empty (continuity
  under 0.5) and whose points are scattered in 3D (at the scale of a few point
  spacings, finer than a thin wall: its two faces are flat one by one); a
  connected structure with FOLIAGE_SHARE of such pixels is clutter, unless it
  holds a straight line FOLIAGE_LINE long: a wall with foliage against it, or with
  window sills in the slab, stays whole, so its outline stays intact — all but its
  patches of foliage FOLIAGE_PATCH across and FOLIAGE_CLEAR away from its straight
  faces (a shrub grown into a window opening).  Other planes:
  pixels in an irregular texture (:func:`~xsection_addon.core.section.lines.line_like`)
  whose points are scattered in 3D.
* **Beyond the cut**.  Structures in the slab that do not reach the plane (a sill or a
  wall top below the cut, a wall parallel to a vertical cut beside it) are not fabric:
  they are drawn with the clutter, as what lies beyond.  They are told by a solid
  level patch (``BEYOND_PATCH`` across) of pixels whose raw points mostly miss the
  plane — the surface parallel to the plane — grown over the connected pixels that
  miss it too; a face merely interrupted at the plane (an occlusion) has no such patch,
  and the band of an oblique surface is not level.
* **Low objects outdoors** (plans).  Where no ceiling is seen every structure runs
  through, so a parked car would be fabric.  A structure standing on its own, of a
  vehicle's size (LOW_WIDTH to LOW_LENGTH across its box), none of whose raw pixels runs
  more than LOW_TOP above the slab, and that is roofed over its hollow inside (a surface
  within LOW_TOP above the slab over LOW_ROOF m², and LOW_ROOF_SHARE of its box, where
  the slab holds nothing, and wider there than ``max_wall``: a car's roof, a table's
  top) is clutter.  A wall's top lies over the wall and its cavity, no wider than a
  wall; a small ruined room is open to the sky.
* **Corners** (where lines lose their coherence) and wall ends stay with the
  fabric they join: a closing of the fabric by ``CORNER`` metres, within the closed
  raster.  Removing clutter never opens a wall's outline.
"""
from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

from .evidence import LOW_BINS, UNDER_CEILING, Evidence
from .fill import nonzero
from .lines import PixelNormals, line_like, line_pixels, straight_lines

#: window (m) of the raw pixels' majority vote, and of the foliage vote
SMOOTH, FOLIAGE_SMOOTH = 0.10, 0.20
#: a structure standing on its own whose raw pixels mostly (this share) stop short of the ceiling
#: is clutter as a whole (a sofa, a table: no fragments of them are left as fabric)
STANDALONE = 0.7
#: foliage: continuity below CONTINUOUS and scatter at least SCATTERED; a structure whose raw
#: pixels are such over FOLIAGE_SHARE is clutter
CONTINUOUS, SCATTERED, FOLIAGE_SHARE = 0.5, 0.05, 0.3
#: ... unless it holds a straight line at least this long (m); a patch of foliage at least
#: FOLIAGE_PATCH across and FOLIAGE_CLEAR from the straight lines is foliage even then
FOLIAGE_LINE, FOLIAGE_PATCH, FOLIAGE_CLEAR = 1.0, 0.2, 0.1
#: other planes: scatter at least this in an irregular texture is foliage
SCATTERED_TEXTURE = 0.2
#: corners and wall ends rejoin the fabric within this closing radius (m)
CORNER = 0.06
#: a solid patch (m across) of what does not reach the plane marks a structure beyond the cut
BEYOND_PATCH = 0.10
#: low objects outdoors: box sides (m), roof over the hollow inside (m², and share of the box);
#: at most LOW_INDOORS of their raw pixels under a ceiling
LOW_WIDTH, LOW_LENGTH, LOW_ROOF, LOW_ROOF_SHARE, LOW_INDOORS = 1.3, 6.5, 1.0, 0.25, 0.5
#: gaps in a roof's cells (m) closed before it is measured
LOW_ROOF_GAP = 0.14


def _rect_sums(ii: np.ndarray, y0, x0, y1, x1) -> np.ndarray:
    """Sums over the rectangles [y0, y1) x [x0, x1) from an integral image ``ii``."""
    return ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]


def _share(mask: np.ndarray, of: np.ndarray, size: float, pixel: float, at: np.ndarray) -> np.ndarray:
    """Share of the ``of`` pixels that are ``mask`` within a size x size window (-1: none),
    at the ``at`` pixels (-1 elsewhere): the window sums there from an integral image, the
    frame's edge reflected as the box filter does."""
    k = max(3, int(round(size / pixel)) | 1)
    out = np.full(mask.shape, -1.0, np.float32)
    r = k // 2
    if r >= min(mask.shape):                # too small to reflect: the box filter itself
        a = cv2.boxFilter((mask & of).view(np.uint8), cv2.CV_32F, (k, k), normalize=False)
        b = cv2.boxFilter(of.view(np.uint8), cv2.CV_32F, (k, k), normalize=False)
        return np.where(at, np.divide(a, b, out=out.copy(), where=b > 0), out)
    ys, xs = nonzero(at.view(np.uint8))

    def sums(img):
        ii = cv2.integral(cv2.copyMakeBorder(img.view(np.uint8), r, r, r, r, cv2.BORDER_REFLECT_101))
        return _rect_sums(ii, ys, xs, ys + k, xs + k).astype(np.float32)
    a, b = sums(mask & of), sums(of)
    out[ys, xs] = np.divide(a, b, out=np.full(len(a), -1.0, np.float32), where=b > 0)
    return out


def _majority(raw: np.ndarray, closed: np.ndarray, through: np.ndarray, pixel: float) -> np.ndarray:
    """Closed pixels whose nearby raw pixels mostly run through (a wider window where
    the closing reaches beyond the first one)."""
    share = _share(through, raw, SMOOTH, pixel, closed)
    fabric = closed & (share >= 0.5)
    rest = closed & (share < 0)
    if rest.any():
        wide = _share(through, raw, 5 * SMOOTH, pixel, rest)
        fabric |= rest & (wide >= 0.5)
    return fabric


def _mostly(raw, closed, flag, share) -> np.ndarray:
    """Closed pixels of the connected structures whose raw pixels are ``flag`` over ``share``."""
    n, lab = cv2.connectedComponents(closed.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    rl = lab[raw]
    tot = np.bincount(rl, minlength=n)
    hit = np.bincount(rl, flag[raw].astype(np.int64), minlength=n)
    out = hit >= share * np.maximum(tot, 1)
    out[0] = False
    return out[lab]


def _line_pieces(raw, lines, fabric, through, pixel) -> np.ndarray:
    """The fabric after the line-piece vote (see the module docstring); ``lines`` are the
    closed raster's line pixels."""
    n, lab = cv2.connectedComponents(lines.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return fabric
    rl = lab[raw]
    tot = np.bincount(rl, minlength=n)
    thr = np.bincount(rl, through[raw].astype(np.int64), minlength=n)
    good = thr >= 0.5 * np.maximum(tot, 1)
    good[0] = False
    bad = (tot > 0) & ~good
    bad[0] = False
    if bad.any():
        # count the distinct good pieces within reach of each bad piece
        r = max(2, int(round(0.04 / pixel)))
        near_bad = cv2.dilate(np.where(bad[lab], lab, 0).astype(np.float32),
                              np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(np.int64)
        sel = good[lab] & (near_bad > 0)
        pairs = np.unique(near_bad[sel] * (n + 1) + lab[sel])
        joins = np.bincount(pairs // (n + 1), minlength=n)
        bad &= joins < 2
    return (fabric | good[lab]) & ~bad[lab]


def _foliage(raw, closed, lines, fabric, ev: Evidence, pixel, vertical, normals=None) -> np.ndarray:
    """Fabric pixels that are foliage (or other volumetric clutter)."""
    scatter = ev.scatter if ev.scatter is not None else np.full(raw.shape, -1.0, np.float32)
    if vertical or ev.continuity is None:
        return fabric & ~line_like(fabric, pixel, normals=normals) & (scatter >= SCATTERED_TEXTURE)
    cont = ev.continuity
    loose = raw & (cont < CONTINUOUS) & (scatter >= SCATTERED)
    loose_share = _share(loose, raw, FOLIAGE_SMOOTH, pixel, closed | raw)
    loose_px = raw & (loose_share > 0.5)
    mostly = _mostly(raw, closed, loose_px, FOLIAGE_SHARE)
    # a structure holding a long straight line is built (a wall with a sill or a shrub)
    n, lab = cv2.connectedComponents(closed.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    straight = straight_lines(lines, pixel, FOLIAGE_LINE)
    built = np.zeros(n, bool)
    built[np.unique(lab[straight])] = True
    built[0] = False
    # ... but a patch of foliage (FOLIAGE_PATCH across) in it away from its straight faces (a
    # shrub in a window opening, ivy off a wall's face) is foliage all the same
    r = max(2, int(round(FOLIAGE_CLEAR / pixel)))
    near = cv2.dilate(straight.view(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    patch = (closed & (loose_share > 0.5) & (near == 0)).view(np.uint8)
    rp = max(1, int(round(FOLIAGE_PATCH / pixel / 2)))
    patch = cv2.morphologyEx(patch, cv2.MORPH_OPEN,
                             cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rp + 1, 2 * rp + 1))) > 0
    return fabric & ((mostly & ~built[lab]) | patch)


def _beyond(raw, closed, at_plane, level, pixel) -> np.ndarray:
    """Closed pixels of structures in the slab that do not reach the plane, grown from
    solid level patches: a surface parallel to the plane lies in the slab as a filled patch
    (a sill's top, a wall top, a wall parallel to a vertical cut), and the faces under
    it that stop below the plane go with it.  A face merely interrupted at the plane
    (an occlusion) holds no such patch, and the band of an oblique surface is not level
    (the boundary correction moves it to where the surface crosses the plane): both stay."""
    short = closed & ~_majority(raw, closed, at_plane & raw, pixel)
    if not short.any():
        return short
    r = max(1, int(round(BEYOND_PATCH / pixel / 2)))
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    patch = cv2.morphologyEx((short & level).astype(np.uint8), cv2.MORPH_OPEN, ker) > 0
    if not patch.any():
        return patch
    n, lab = cv2.connectedComponents(short.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    seeded = np.zeros(n, bool)
    seeded[np.unique(lab[patch])] = True
    seeded[0] = False
    return seeded[lab]


def _low_objects(raw, closed, ev: Evidence, pixel, max_wall) -> np.ndarray:
    """Closed pixels of low roofed objects standing on their own outdoors (see the module
    docstring): per structure from its box, the run heights of its raw pixels and the
    roof over its box (an integral image), no loop over structures."""
    n, lab, st, _ = cv2.connectedComponentsWithStats(closed.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    bw, bh = st[:, cv2.CC_STAT_WIDTH] * pixel, st[:, cv2.CC_STAT_HEIGHT] * pixel
    cand = (np.minimum(bw, bh) >= LOW_WIDTH) & (np.maximum(bw, bh) <= LOW_LENGTH)
    cand[0] = False
    if not cand.any():
        return np.zeros(closed.shape, bool)
    rl = lab[raw]
    top = ev.run_top[raw]
    indoors = top == UNDER_CEILING
    high = np.bincount(rl, weights=(top > LOW_BINS) & ~indoors, minlength=n)
    indoor = np.bincount(rl, weights=indoors, minlength=n)
    cand &= (high == 0) & (indoor <= LOW_INDOORS * np.maximum(np.bincount(rl, minlength=n), 1))
    # the roof over the hollow inside (its gaps of a few cells closed): roofed cells with no
    # closed pixel within two pixels, wider than a wall (the top of a wall lies over its cavity too)
    r = max(1, int(round(LOW_ROOF_GAP / pixel / 2)))
    roof = cv2.morphologyEx(ev.roof.view(np.uint8), cv2.MORPH_CLOSE, np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    hollow = roof & (cv2.dilate(closed.view(np.uint8), np.ones((5, 5), np.uint8)) == 0)
    wide = cv2.distanceTransform(hollow.view(np.uint8), cv2.DIST_L2, 5) >= (max_wall / pixel + 1) / 2
    x0, y0 = st[:, cv2.CC_STAT_LEFT], st[:, cv2.CC_STAT_TOP]
    x1, y1 = x0 + st[:, cv2.CC_STAT_WIDTH], y0 + st[:, cv2.CC_STAT_HEIGHT]

    def in_box(img):
        return _rect_sums(cv2.integral(img.view(np.uint8)), y0, x0, y1, x1).astype(np.float64)
    roofed = in_box(hollow)
    box = st[:, cv2.CC_STAT_WIDTH].astype(np.float64) * st[:, cv2.CC_STAT_HEIGHT]
    cand &= (roofed * pixel * pixel >= LOW_ROOF) & (roofed >= LOW_ROOF_SHARE * box) & (in_box(wide) > 0)
    return cand[lab]


def classify(raw: np.ndarray, closed: np.ndarray, ev: Optional[Evidence], pixel: float,
             vertical: bool, normals: Optional[PixelNormals] = None, max_wall: float = 1.2) -> tuple:
    """``(fabric, clutter)``: two 0/255 images that split the closed raster (the traces'
    orientation from the points' ``normals`` where they have them; ``max_wall`` bounds a
    wall's cavity, see the low objects)."""
    c = closed > 0
    if ev is None:
        return closed.copy(), np.zeros_like(closed)
    r = raw > 0
    lines = line_pixels(c, pixel, normals)
    if ev.through is not None and not vertical:
        fabric = _majority(r, c, ev.through, pixel)
        fabric = _line_pieces(r, lines, fabric, ev.through, pixel)
        fabric &= ~_mostly(r, c, ~ev.through, STANDALONE)
    else:
        fabric = c.copy()
    fabric &= ~_foliage(r, c, lines, fabric, ev, pixel, vertical, normals)
    rad = max(2, int(round(CORNER / pixel)))
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rad + 1, 2 * rad + 1))
    fabric = c & (cv2.morphologyEx(fabric.astype(np.uint8), cv2.MORPH_CLOSE, ker) > 0)
    if ev.at_plane is not None:
        fabric &= ~_beyond(r, c, ev.at_plane, ev.level, pixel)
    if ev.run_top is not None and not vertical:
        fabric &= ~_low_objects(r, c, ev, pixel, max_wall)
    u8 = lambda b: np.where(b, 255, 0).astype(np.uint8)
    return u8(fabric), u8(c & ~fabric)
