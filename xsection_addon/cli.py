"""Headless command line: ``python -m xsection_addon <command> ...``.

Never imports bpy (commands that need Blender import it themselves, lazily).
A user error prints ``error: <one line>`` on stderr and exits with status 2;
nothing is written.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import List, Optional

from . import __version__
from .core.errors import XSectionError


# -- shared option groups -------------------------------------------------------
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
    from .core.pipeline import SectionParams
    from .core.raster import DEFAULT_PIXEL_BUDGET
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
    from .core.plane import parse_plane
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


# -- commands ----------------------------------------------------------------------
def cmd_section(a) -> int:
    from .core.export import write_section
    from .core.pipeline import run_section
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    bar = Progress(False if a.quiet else None)
    try:
        result = run_section(a.cloud, plane, params, progress=bar)
    finally:
        bar.done()
    files = write_section(result, a.out, stages=not a.no_stages)
    if not a.quiet:
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
        f = result.frame
        print(f"section {result.plane.name}: {f.width}x{f.height} px at {f.pixel} m, "
              f"{result.slab_points} slab points, {result.stats['section_area_m2']:.2f} m² filled, "
              f"K={result.params['k']} n={result.params['depth']} t={result.params['thickness']:g} "
              f"-> {os.path.dirname(files['mask.png'])} ({time.perf_counter() - t0:.2f} s)")
    return 0


def cmd_info(a) -> int:
    import numpy as np
    from .core.readers import open_cloud
    src = open_cloud(a.cloud)
    n = src.count
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    bad = 0
    for _, x, y, z in src.chunks():
        for k, c in enumerate((x, y, z)):
            c = np.asarray(c, dtype=np.float64)
            fin = np.isfinite(c)
            bad += int(len(c) - fin.sum()) if k == 0 else 0
            if fin.any():
                lo[k] = min(lo[k], c[fin].min())
                hi[k] = max(hi[k], c[fin].max())
    faces = src.faces()
    print(f"{os.path.basename(src.path)}: {src.format}, {n} points"
          f"{'' if faces is None else f', {len(faces)} triangles'}")
    print(f"bounds: x {lo[0]:.3f}..{hi[0]:.3f}  y {lo[1]:.3f}..{hi[1]:.3f}  z {lo[2]:.3f}..{hi[2]:.3f}")
    print(f"shift: {src.shift.tolist()}   attributes: {', '.join(src.attribute_names()) or 'none'}")
    return 0


def cmd_sample(a) -> int:
    from .core import synthetic
    from .core.readers.ply import write_ply
    _, cloud = synthetic.sample_ruin(a.variant, seed=a.seed, size=a.size,
                                     target_points=a.points)
    from .core.outdir import atomic_path
    out = os.path.abspath(a.out)
    attrs = cloud.attributes
    with atomic_path(out) as tmp:
        write_ply(tmp, cloud.file_xyz, rgb=attrs.get("rgb"), normals=attrs.get("normal"),
                  scalars={"label": attrs["label"]} if "label" in attrs else None,
                  comments=[f"xsection synthetic ruin variant={a.variant} seed={a.seed} size={a.size}"])
    print(f"wrote {len(cloud)} points ({a.variant}) to {out}")
    return 0


def cmd_demo(a) -> int:
    from .demo import run_demo
    return run_demo(a.out, render=not a.no_render, quiet=a.quiet)


def cmd_render(a) -> int:
    """Section CLOUD and render the cut model with Blender (bpy is imported here, lazily).

    Registers the add-on, builds the scene in an empty file, sections,
    renders and unregisters again before returning (an operator left
    registered at exit hangs bpy 5.0).
    """
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    try:
        from .blender import scene as bscene
    except ImportError as exc:
        raise XSectionError(f"the render command needs Blender as a Python module "
                            f"(pip install bpy==5.0.1): {exc}")
    written = bscene.render_demo(a.cloud, [plane], a.out, view=a.view.upper(),
                                 engine=a.engine.upper(), params=params,
                                 section_dir=a.sections, resolution=a.resolution,
                                 samples=a.samples, method=a.raster.upper(),
                                 blend_path=a.blend, quiet=a.quiet)
    if not a.quiet:
        print(f"rendered {plane.name} ({a.view}, {a.engine}) -> {written[0]} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m xsection_addon",
                                 description="Architectural sections straight from point clouds.")
    ap.add_argument("--version", action="version", version=f"xsection {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("section", help="cut a filled section through a cloud")
    p.add_argument("cloud", help="point file (see `info` for the formats)")
    add_plane_args(p)
    add_section_args(p)
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--no-stages", action="store_true", help="do not write the stage_*.png images")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_section)

    p = sub.add_parser("info", help="count, bounds and attributes of a point file")
    p.add_argument("cloud")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("sample", help="write a synthetic ruin (with exact ground truth) as PLY")
    p.add_argument("--variant", default="medium", choices=("dense", "medium", "sparse", "patchy", "occluded"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=float, default=1.0, help="horizontal scale of the ruin")
    p.add_argument("--points", type=int, default=None, help="target point count (sets the spacing)")
    p.add_argument("--out", "-o", required=True, help="output .ply")
    p.set_defaults(func=cmd_sample)

    p = sub.add_parser("render", help="section a cloud and render the cut model with Blender (needs bpy)")
    p.add_argument("cloud", help="point file (.ply, .obj)")
    add_plane_args(p)
    add_section_args(p)
    p.add_argument("--out", "-o", required=True, help="PNG to write")
    p.add_argument("--view", choices=("ortho", "perspective"), default="ortho",
                   help="ortho: the drawing, looking at the cut; perspective: the cut model in context")
    p.add_argument("--engine", choices=("workbench", "cycles"), default="workbench",
                   help="workbench (default, fast) or cycles (CPU path tracing, slow)")
    p.add_argument("--resolution", type=int, default=1600, help="longest image side in pixels (default 1600)")
    p.add_argument("--samples", type=int, default=32, help="cycles samples (default 32)")
    p.add_argument("--raster", choices=("core", "camera", "render"), default="core",
                   help="raw raster: core (default), camera (projected through the section camera), "
                        "render (Workbench render of the slab)")
    p.add_argument("--sections", metavar="DIR", help="section files folder (default: <out>_sections/)")
    p.add_argument("--blend", metavar="FILE", help="also save the scene as a .blend")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="sample ruin -> sections -> presentation render, into --out")
    p.add_argument("--out", "-o", default="out")
    p.add_argument("--no-render", action="store_true", help="skip the Blender render")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_demo)

    from .commands import command_modules
    for mod in command_modules():
        mod.register(sub)
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    if not getattr(a, "command", None):
        ap.print_help()
        return 2
    try:
        return a.func(a)
    except XSectionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("error: out of memory (try a larger --pixel or a thinner slab)", file=sys.stderr)
        return 2
