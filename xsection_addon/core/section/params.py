"""Every parameter of a section: :class:`SectionParams`."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional, Sequence

import numpy as np

from ..errors import XSectionError
from .fill import FILL_RULES
from .raster import DEFAULT_PIXEL_BUDGET
from .slab import check_thickness

#: slab thickness (m) when none is given (and ``--auto`` does not choose one)
DEFAULT_THICKNESS = 0.5


@dataclass
class SectionParams:
    """Every parameter of a section (the CLI flags and the Blender panel)."""

    thickness: Optional[float] = None   # metres; None = 0.5, or chosen by auto
    pixel: float = 0.02                 # metres per pixel
    k: int = 1                          # element half-size K: (2K+1)² square
    depth: int = 3                      # n dilations then n erosions
    extra_closing: bool = False         # the thesis's Shift+C
    fill_rule: str = "inscribed"        # inscribed | area | none
    max_wall: float = 1.2               # inscribed rule: widest cavity (m)
    max_hole_area: float = 2.0          # area rule: largest hole filled (m²)
    leak_gap: float = 0.8               # inscribed rule: tolerated outline gaps (m); 0 = off
    bridge_gap: float = 2.5             # join facing free ends of outlines up to this (m); 0 = off
    context: bool = False               # fill cavities both neighbouring slabs agree on
    context_offset: Optional[float] = None  # offset of those slabs (m); None = thickness
    denoise_area: float = 0.01          # specks below this (m²) removed; 0 = off
    thesis_erosion: bool = False        # the thesis's denoise (erosion of depth 1)
    ground: Optional[bool] = None       # ground line + base; None = vertical planes only
    ground_gap: float = 2.0             # widest ground gap bridged (m)
    subpixel: bool = True               # remove the half-pixel splat bias
    margin: float = 0.5                 # frame margin around the slab (m)
    frame: Optional[Sequence[float]] = None  # explicit (u_min, v_min, u_max, v_max)
    auto: bool = False                  # choose K, n (and t) from the slab
    pixel_budget: int = DEFAULT_PIXEL_BUDGET
    force: bool = False                 # allow rasters over the budget
    color: str = "#1e1e1e"              # fill colour of section.png

    def validate(self) -> None:
        if self.thickness is not None:
            check_thickness(self.thickness)
        if not np.isfinite(self.pixel) or self.pixel <= 0:
            raise XSectionError(f"pixel size must be > 0 metres, got {self.pixel}")
        if self.fill_rule not in FILL_RULES:
            raise XSectionError(f"unknown fill rule '{self.fill_rule}' (use {', '.join(FILL_RULES)})")
        for name in ("k", "depth"):
            val = getattr(self, name)
            if int(val) != val or val < 0:
                raise XSectionError(f"{name} must be a whole number >= 0, got {val}")
        if self.margin < 0:
            raise XSectionError(f"margin must be >= 0 metres, got {self.margin}")
        parse_color(self.color)

    def as_dict(self) -> dict:
        d = asdict(self)
        if d["frame"] is not None:
            d["frame"] = [float(x) for x in d["frame"]]
        return d


def parse_color(text: str) -> tuple:
    t = str(text).strip().lstrip("#")
    if len(t) != 6:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")
    try:
        return tuple(int(t[i:i + 2], 16) for i in (0, 2, 4))
    except ValueError:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")
