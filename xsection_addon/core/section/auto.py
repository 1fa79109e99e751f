"""Automatic calibration (``--auto``): closing reach from the slab itself.

The thesis chose K and n by hand and named their automatic choice as future
work.  Closing with n dilations by a (2K+1)² square bridges gaps of up to
2·n·K pixels, so what matters is the reach r = n·K.  Too small and the wall
outlines stay broken (cavities leak, nothing gets filled); too large and
detail is lost (openings narrow, corners round off).

The rule measures how the slab's raster *fragments*: dilating the raw raster
by r merges marks closer than about 2r + 1 pixels, and the number of
8-connected fragments N(r) falls steeply while r is below the sampling gaps
of the surfaces, then flattens once every surface is one continuous line
(what remains are separate objects and specks, which only merge at far larger
r).  The chosen reach is the smallest r at which 95 % of the merging seen up to
``r_cap`` has happened, plus one pixel of safety for the gaps the percentile
leaves out.  K = r and n = 1 are reported (any n·K = r gives the same image).

Slab thickness advice comes from the point spacing the slab implies: a
surface crossing the slab at right angles leaves about t·p/s² points in each
pixel it marks, so the median points per marked pixel m gives s ≈ √(t·p/m).
A slab thinner than 3·s breaks lines; one much thicker than needed projects
features from away from the cut (sloping ground, stepped wall tops) onto it.
When ``--auto`` runs without an explicit ``--thickness`` it uses
t = clamp(12·s, 0.2 m, 0.5 m).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import cv2
import numpy as np

#: share of the fragment merging (up to r_cap) that the chosen reach must reach
MERGE_SHARE = 0.95
#: a fragment is counted when it holds this many raw pixels (stray points are not)
FRAGMENT_MIN = 3
#: the largest gap (metres) the automatic closing will bridge
MAX_BRIDGE = 0.30
#: thickness rule
T_FACTOR, T_MIN, T_MAX = 12.0, 0.20, 0.50


@dataclass
class AutoChoice:
    reach: int
    k: int
    n: int
    spacing: float                 # estimated surface sample spacing (m)
    points_per_pixel: float
    thickness_advice: tuple        # (min, suggested) metres
    fragments: List[int] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)

    def to_dict(self):
        return {"reach_px": self.reach, "k": self.k, "n": self.n,
                "spacing_m": round(self.spacing, 4),
                "points_per_marked_pixel": round(self.points_per_pixel, 3),
                "thickness_min_m": round(self.thickness_advice[0], 3),
                "thickness_suggested_m": round(self.thickness_advice[1], 3),
                "fragments_by_reach": self.fragments, "warnings": list(self.warnings)}


def fragments_by_reach(raw: np.ndarray, r_cap: int) -> List[int]:
    """N(r): 8-connected fragments of the raw raster dilated by r = 0..r_cap that hold at
    least FRAGMENT_MIN raw pixels.  Stray points (ghosts, mixed pixels at depth edges,
    dust) are no surface: counted, their merging into walls would go on at every reach
    and drive the closing to its cap."""
    counts = []
    fg = (raw > 0).astype(np.uint8)
    for r in range(r_cap + 1):
        img = fg if r == 0 else cv2.dilate(fg, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        n, lab = cv2.connectedComponents(img, connectivity=8, ltype=cv2.CV_32S)
        size = np.bincount(lab[fg > 0], minlength=n)
        counts.append(int(np.count_nonzero(size[1:] >= FRAGMENT_MIN)))
    return counts


def choose_reach(counts: List[int]) -> int:
    n0, ncap = counts[0], counts[-1]
    merged = n0 - ncap
    if merged <= 0:
        return 1
    for r, c in enumerate(counts):
        if n0 - c >= MERGE_SHARE * merged:
            return r + 1
    return len(counts)


def spacing_from_counts(points_per_pixel: float, pixel: float, thickness: float) -> float:
    return float(np.sqrt(thickness * pixel / max(points_per_pixel, 1e-9)))


def calibrate(raw: np.ndarray, col: np.ndarray, row: np.ndarray, inside: np.ndarray,
              pixel: float, thickness: float, width: int,
              user_thickness: Optional[float] = None) -> AutoChoice:
    """Choose the closing reach for a raw slab raster (see module docstring)."""
    r_cap = max(2, int(np.ceil(MAX_BRIDGE / pixel / 2.0)))
    counts = fragments_by_reach(raw, r_cap)
    reach = min(choose_reach(counts), r_cap)
    flat = row[inside] * width + col[inside]
    per_pixel = np.bincount(flat) if len(flat) else np.zeros(1)
    per_pixel = per_pixel[per_pixel > 0]
    m = float(np.median(per_pixel)) if len(per_pixel) else 0.0
    s = spacing_from_counts(m, pixel, thickness) if m > 0 else float("nan")
    t_min = 3.0 * s
    t_sug = float(np.clip(T_FACTOR * s, T_MIN, T_MAX)) if np.isfinite(s) else T_MAX
    warnings = []
    t_used = user_thickness if user_thickness is not None else thickness
    if np.isfinite(s) and t_used < t_min:
        warnings.append(f"slab thickness {t_used:g} m is under 3x the point spacing "
                        f"({s:.3f} m): lines may break; try --thickness {t_sug:.2f}")
    if np.isfinite(s) and t_used > 2.5 * t_sug and t_used > T_MIN:
        warnings.append(f"slab thickness {t_used:g} m is much thicker than the spacing needs "
                        f"({s:.3f} m): features away from the cut get projected onto it; "
                        f"--thickness {t_sug:.2f} would do")
    if counts[-1] > 0 and reach >= r_cap:
        warnings.append(f"the raster still fragments at the largest automatic reach "
                        f"({r_cap} px = {2 * r_cap * pixel:.2f} m gaps): the scan may be too sparse "
                        f"for {pixel} m pixels")
    return AutoChoice(reach=reach, k=reach, n=1, spacing=s, points_per_pixel=m,
                      thickness_advice=(t_min, t_sug), fragments=counts, warnings=warnings)
