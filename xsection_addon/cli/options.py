"""Option groups and helpers shared by the commands: the section plane, the
section parameters, and a progress bar."""
from __future__ import annotations

import argparse
import sys
from typing import List, Optional

from ..core.errors import XSectionError


def _floats(text: str, n: int, what: str) -> List[float]:
    try:
        vals = [float(t) for t in text.split(",")]
    except ValueError:
        raise XSectionError(f"{what} must be {n} comma-separated numbers, got '{text}'")
    if len(vals) != n:
        raise XSectionError(f"{what} must be {n} comma-separated numbers, got '{text}'")
    return vals


def add_plane_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("section plane")
    g.add_argument("--plane", metavar="AXIS=VALUE",
                   help="axis plane: z=1.0 (top/plan), y=2.0 (front), x=-3 (side); also top=, front=, side=")
    g.add_argument("--origin", metavar="X,Y,Z", help="arbitrary plane: a point on it (file coordinates)")
    g.add_argument("--normal", metavar="NX,NY,NZ", help="arbitrary plane: its normal (towards the viewer)")
    g.add_argument("--up", metavar="UX,UY,UZ", help="arbitrary plane: image up direction (default +Z, or +Y for horizontal planes)")


def add_section_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("slab and raster")
    g.add_argument("--thickness", "-t", type=float, default=None,
                   help="slab thickness t in metres (default 0.5; with --auto, chosen from the spacing)")
    g.add_argument("--pixel", "-p", type=float, default=0.02, help="pixel size in metres (default 0.02)")
    g.add_argument("--margin", type=float, default=0.5, help="frame margin around the slab in metres (default 0.5)")
    g.add_argument("--frame", metavar="UMIN,VMIN,UMAX,VMAX",
                   help="explicit frame in plane metres instead of the slab's extent")
    g.add_argument("--pixel-budget", type=float, default=None,
                   help="largest raster in megapixels (default 50)")
    g.add_argument("--force", action="store_true", help="allow a raster over the pixel budget")
    g = p.add_argument_group("closing")
    g.add_argument("--k", "-k", type=int, default=1, help="element half-size K: a (2K+1)x(2K+1) square (default 1)")
    g.add_argument("--depth", "-n", type=int, default=3, help="n dilations then n erosions (default 3)")
    g.add_argument("--extra-closing", action="store_true", help="one more closing of depth 1 (the thesis's Shift+C)")
    g.add_argument("--auto", action="store_true",
                   help="choose K and n (and t, unless given) from the slab's point spacing")
    g = p.add_argument_group("hole fill")
    g.add_argument("--fill-rule", choices=("inscribed", "area", "none"), default="inscribed",
                   help="inscribed: fill holes narrower than --max-wall (default); area: the thesis's area threshold")
    g.add_argument("--max-wall", type=float, default=1.2, help="widest wall cavity filled, metres (default 1.2)")
    g.add_argument("--max-hole-area", type=float, default=2.0, help="area rule: largest hole filled, m² (default 2)")
    g.add_argument("--leak-gap", type=float, default=None,
                   help="also fill cavities whose outline has gaps up to this width, metres (default 0.8; 0 = off)")
    g.add_argument("--bridge-gap", type=float, default=2.5,
                   help="join facing free ends of broken outlines up to this gap, metres (default 2.5; 0 = off)")
    g.add_argument("--context", action="store_true",
                   help="also fill cavities that the slabs just in front of and behind agree on, next to "
                        "broken outlines (for patchy scans; see docs/pipeline.md)")
    g = p.add_argument_group("post-processing")
    g.add_argument("--denoise-area", type=float, default=0.01, help="remove specks below this area, m² (default 0.01; 0 = off)")
    g.add_argument("--thesis-erosion", action="store_true", help="the thesis's denoise: one erosion of depth 1")
    grp = g.add_mutually_exclusive_group()
    grp.add_argument("--ground", dest="ground", action="store_true", default=None,
                     help="bridge ground gaps and form the ground base (default: vertical planes only)")
    grp.add_argument("--no-ground", dest="ground", action="store_false")
    g.add_argument("--ground-gap", type=float, default=2.0, help="widest ground gap bridged, metres (default 2)")
    g.add_argument("--no-subpixel", action="store_true", help="keep the half-pixel outward bias of the splat")
    g.add_argument("--color", default="#1e1e1e", help="fill colour of section.png (default #1e1e1e)")


def params_from_args(a):
    from ..core.section.params import SectionParams
    from ..core.section.raster import DEFAULT_PIXEL_BUDGET
    kw = dict(thickness=a.thickness, pixel=a.pixel, k=a.k, depth=a.depth,
              extra_closing=a.extra_closing, fill_rule=a.fill_rule, max_wall=a.max_wall,
              max_hole_area=a.max_hole_area, bridge_gap=a.bridge_gap, context=a.context,
              denoise_area=a.denoise_area,
              thesis_erosion=a.thesis_erosion, ground=a.ground, ground_gap=a.ground_gap,
              subpixel=not a.no_subpixel, margin=a.margin, auto=a.auto, force=a.force,
              color=a.color,
              pixel_budget=int(a.pixel_budget * 1e6) if a.pixel_budget else DEFAULT_PIXEL_BUDGET)
    if a.leak_gap is not None:
        kw["leak_gap"] = a.leak_gap
    if a.frame:
        kw["frame"] = _floats(a.frame, 4, "--frame")
    p = SectionParams(**kw)
    p.validate()
    return p


def plane_from_args(a):
    from ..core.section.plane import parse_plane
    return parse_plane(a.plane, a.origin, a.normal, a.up)


class Progress:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, enabled: Optional[bool] = None):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.last = -1

    def __call__(self, fraction: float, message: str) -> None:
        if not self.enabled:
            return
        pct = int(fraction * 100)
        if pct == self.last:
            return
        self.last = pct
        bar = "#" * (pct // 4)
        sys.stderr.write(f"\r[{bar:<25}] {pct:3d}% {message:<24}")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled and self.last >= 0:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()
