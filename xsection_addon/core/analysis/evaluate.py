"""Comparing a section mask with a reference on the same grid.

Counts follow the thesis (Tables 3–6): ``intersection`` (pixels in both),
``fp`` (section only: red in the overlay), ``fn`` (reference only — the
thesis calls it "TN": blue), ``iou`` = intersection / union.

Boundary distances (:func:`boundary_distances`): how far the point section's
outline lies from the reference's, pixel centre to pixel centre, both ways; the
reference's boundary is split into the part the scan *saw* (slab points within
:data:`SEEN_M`) and the rest, because a scan from inside a building sees only the
room side of its walls, and the far side's distance measures the wall thickness
the scan could not know, not the section's accuracy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: overlay colours (RGB): both, extra (section only), missed (reference only), neither
GREEN, RED, BLUE, WHITE = (40, 160, 60), (220, 40, 40), (40, 80, 220), (255, 255, 255)


def compare_masks(mask: np.ndarray, reference: np.ndarray) -> dict:
    if mask.shape != reference.shape:
        raise ValueError(f"mask {mask.shape} and reference {reference.shape} differ in size")
    a, b = mask > 0, reference > 0
    inter = int(np.count_nonzero(a & b))
    fp = int(np.count_nonzero(a & ~b))
    fn = int(np.count_nonzero(~a & b))
    union = inter + fp + fn
    return {"intersection": inter, "fp": fp, "fn": fn, "union": union,
            "iou": inter / union if union else 1.0,
            "precision": inter / (inter + fp) if inter + fp else 1.0,
            "recall": inter / (inter + fn) if inter + fn else 1.0}


def overlay(mask: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """RGB overlay: green both, red section only, blue reference only, white neither."""
    a, b = mask > 0, reference > 0
    out = np.empty(mask.shape + (3,), dtype=np.uint8)
    out[...] = WHITE
    out[a & b] = GREEN
    out[a & ~b] = RED
    out[~a & b] = BLUE
    return out


# -- boundary distances ---------------------------------------------------------------------
#: histogram bins of the boundary distances, in pixels: [0, 0.5), [0.5, 1.5), ... (k = k pixels)
HIST_PIXELS = 25
#: a model boundary pixel is "seen" when slab points lie within this many metres of it
SEEN_M = 0.05


def boundary(mask: np.ndarray) -> np.ndarray:
    """The inner boundary of a mask: its pixels with a 4-neighbour outside it (or at the edge)."""
    import cv2
    m = (np.asarray(mask) > 0).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    inner = cv2.erode(m, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (m > 0) & (inner == 0)


def distance_to(pixels: np.ndarray) -> np.ndarray:
    """Euclidean distance (in pixels, centre to centre) from every pixel to the nearest of
    ``pixels`` (a boolean image); inf everywhere when there is none."""
    import cv2
    if not pixels.any():
        return np.full(pixels.shape, np.inf, np.float32)
    return cv2.distanceTransform((~pixels).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def seen_pixels(raw: np.ndarray, pixel: float, within_m: float = SEEN_M) -> np.ndarray:
    """Pixels within ``within_m`` metres of a pixel holding slab points (``raw``, stage 1)."""
    return distance_to(np.asarray(raw) > 0) * float(pixel) <= float(within_m) + 1e-9


def distance_stats(d_m: np.ndarray, pixel: float) -> dict:
    """Count, mean, median, p90, p95, max, shares within 1 px / 2 / 5 / 10 cm, and the
    histogram (bins of one pixel, the first [0, 0.5 px), the last open) of distances in metres."""
    d = np.asarray(d_m, dtype=np.float64)
    d = d[np.isfinite(d)]
    edges = np.r_[0.0, (np.arange(HIST_PIXELS) + 0.5) * pixel, np.inf]
    counts = np.histogram(d, edges)[0] if len(d) else np.zeros(len(edges) - 1, np.int64)
    out = {"pixels": int(len(d)), "bin_edges_m": [round(float(e), 6) for e in edges[:-1]] + ["inf"],
           "counts": [int(c) for c in counts]}
    if len(d):
        q = np.percentile(d, (50, 90, 95))
        out.update(mean_m=round(float(d.mean()), 5), median_m=round(float(q[0]), 5),
                   p90_m=round(float(q[1]), 5), p95_m=round(float(q[2]), 5), max_m=round(float(d.max()), 5),
                   within_1px=round(float(np.mean(d <= pixel * 1.0001)), 4),
                   within_2cm=round(float(np.mean(d <= 0.02 + 1e-9)), 4),
                   within_5cm=round(float(np.mean(d <= 0.05 + 1e-9)), 4),
                   within_10cm=round(float(np.mean(d <= 0.10 + 1e-9)), 4))
    return out


@dataclass
class BoundaryDistances:
    """Distances between the boundaries of a section and its reference on one grid.

    ``reference_to_section`` (m): from every boundary pixel of the reference (the model's
    wall faces) to the nearest boundary pixel of the point section, signed + where the
    point section covers the reference's boundary pixel (it reaches beyond the face), −
    where it falls short; ``seen`` marks the reference boundary pixels with slab points
    within :data:`SEEN_M` (the faces the scan saw: an interior scan sees only the room
    side of a wall).  ``section_to_reference``: from every boundary pixel of the point
    section to the nearest reference boundary pixel.
    """

    pixel: float
    ref_boundary: np.ndarray           # (H, W) bool
    sec_boundary: np.ndarray           # (H, W) bool
    seen: np.ndarray                   # (H, W) bool: pixels near slab points
    ref_to_sec: np.ndarray             # (H, W) float32 m at reference boundary pixels (NaN elsewhere)
    sec_to_ref: np.ndarray             # (N,) m, one per section boundary pixel
    seen_m: float = SEEN_M

    @property
    def seen_boundary(self) -> np.ndarray:
        return self.ref_boundary & self.seen

    def to_dict(self) -> dict:
        d_seen = np.abs(self.ref_to_sec[self.seen_boundary])
        d_all = np.abs(self.ref_to_sec[self.ref_boundary])
        signed = self.ref_to_sec[self.seen_boundary]
        n_ref = int(np.count_nonzero(self.ref_boundary))
        out = {"seen_within_m": self.seen_m,
               "reference_boundary_pixels": n_ref,
               "seen_reference_boundary_pixels": int(np.count_nonzero(self.seen_boundary)),
               "seen_share": round(float(np.count_nonzero(self.seen_boundary)) / n_ref, 4) if n_ref else 0.0,
               "seen": distance_stats(d_seen, self.pixel),
               "all_reference": distance_stats(d_all, self.pixel),
               "section_to_reference": distance_stats(self.sec_to_ref, self.pixel),
               "note": "metres; 'seen': the reference (model) boundary pixels with slab points within "
                       "seen_within_m, each to the nearest point-section boundary pixel; 'all_reference': "
                       "every model boundary pixel (faces the scan never saw included); "
                       "'section_to_reference': every point-section boundary pixel to the nearest model "
                       "boundary pixel"}
        if len(signed):
            out["seen"]["signed_mean_m"] = round(float(signed.mean()), 5)
            out["seen"]["beyond_share"] = round(float(np.mean(signed > 0)), 4)
        return out


def boundary_distances(mask: np.ndarray, reference: np.ndarray, pixel: float, raw: np.ndarray,
                       seen_m: float = SEEN_M) -> BoundaryDistances:
    """:class:`BoundaryDistances` of a point section ``mask`` against ``reference`` (same
    grid, ``pixel`` metres), with the slab's raw raster ``raw`` deciding what was seen."""
    if mask.shape != reference.shape or raw.shape != mask.shape:
        raise ValueError("the section, the reference and the raw raster differ in size")
    bs, br = boundary(mask), boundary(reference)
    to_sec = distance_to(bs) * float(pixel)
    to_ref = distance_to(br) * float(pixel)
    ref_to_sec = np.full(mask.shape, np.nan, np.float32)
    sign = np.where(np.asarray(mask)[br] > 0, 1.0, -1.0)
    ref_to_sec[br] = (to_sec[br] * sign).astype(np.float32)
    return BoundaryDistances(float(pixel), br, bs, seen_pixels(raw, pixel, seen_m), ref_to_sec,
                             to_ref[bs].astype(np.float64), float(seen_m))


def boundary_map(bd: BoundaryDistances, mask: np.ndarray, reference: np.ndarray, vmax: float = 0.10) -> np.ndarray:
    """RGB picture of the boundary distances: the point section light grey, the model's
    section outlined in pale blue where the scan did not see it, and its seen boundary
    coloured by the distance to the point section's boundary (green 0 … red ``vmax`` and
    beyond)."""
    from .charts import colour_ramp
    out = np.full(mask.shape + (3,), 255, np.uint8)
    out[np.asarray(reference) > 0] = (236, 240, 248)
    out[np.asarray(mask) > 0] = (200, 200, 200)
    out[bd.ref_boundary & ~bd.seen] = (150, 175, 220)
    s = bd.seen_boundary
    if s.any():
        out[s] = colour_ramp(np.clip(np.abs(bd.ref_to_sec[s]) / vmax, 0, 1).astype(np.float32))
    return out


def boundary_histogram(bd: BoundaryDistances, title: str = "boundary distance where the scan saw the model") -> np.ndarray:
    """RGB chart: histogram of the seen model boundary's distances to the point section (cm)."""
    from . import charts
    d = np.abs(bd.ref_to_sec[bd.seen_boundary])
    st = distance_stats(d, bd.pixel)
    counts = np.array(st["counts"], dtype=np.float64)
    p = bd.pixel
    nb = len(counts) - 1                      # the last bin is open: shown in the note
    top = max(1.0, float(counts[:nb].max()) if nb else 1.0)
    xs = np.r_[0.0, (np.arange(nb - 1) + 0.5) * p]
    widths = np.r_[0.5 * p, np.full(nb - 1, p)]
    ax = charts.Axes(xlim=(0, (nb - 0.5) * p * 100), ylim=(0, top * 1.08), title=title,
                     xlabel="distance to the point section's boundary (cm)", ylabel="model boundary pixels")
    for x, w, c in zip(xs, widths, counts[:nb]):
        ax.bars(np.array([x * 100]), w * 100, np.array([c]))
    if st["pixels"]:
        ax.vline(st["median_m"] * 100, charts.PALETTE[0], f"median {st['median_m'] * 100:.1f} cm", row=0)
        ax.vline(st["p95_m"] * 100, charts.PALETTE[1], f"p95 {st['p95_m'] * 100:.1f} cm", row=1)
    over = int(counts[nb]) if len(counts) > nb else 0
    note = (f"{st['pixels']:,} seen pixels ({p * 100:g} cm); {over:,} beyond {(nb - 0.5) * p * 100:.0f} cm"
            if st["pixels"] else "no model boundary pixel was seen by the scan")
    img = np.full((ax.H + 22, ax.W, 3), 255, np.uint8)
    img[:ax.H] = ax.img
    charts.text(img, note, (ax.l, ax.H + 12), 0.38, (90, 90, 90))
    return img
