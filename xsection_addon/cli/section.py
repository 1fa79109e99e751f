"""``section``, ``info`` and ``render``: one section of a cloud, a point file's summary,
and the cut model rendered with Blender."""
from __future__ import annotations

import os
import time

from ..core.errors import XSectionError
from .options import add_section_command, params_from_args, plane_from_args, progress_bar, warn


def cmd_section(a) -> int:
    from ..core.io.export import write_section
    from ..core.section.pipeline import run_section
    t0 = time.perf_counter()
    plane = plane_from_args(a)
    params = params_from_args(a)
    with progress_bar(a) as bar:
        result = run_section(a.cloud, plane, params, progress=bar)
    files = write_section(result, a.out, stages=not a.no_stages)
    warn(a, result.warnings)
    if not a.quiet:
        f = result.frame
        print(f"section {result.plane.name}: {f.width}x{f.height} px at {f.pixel} m, "
              f"{result.slab_points} slab points, {result.stats['section_area_m2']:.2f} m² filled, "
              f"K={result.params['k']} n={result.params['depth']} t={result.params['thickness']:g} "
              f"-> {os.path.dirname(files['mask.png'])} ({time.perf_counter() - t0:.2f} s)")
    return 0


def cmd_info(a) -> int:
    import numpy as np
    from ..core.io.readers import open_cloud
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
        from ..blender import scene as bscene
    except ImportError as exc:
        raise XSectionError(f"the render command needs Blender as a Python module "
                            f"(pip install bpy==5.0.1): {exc}")
    written = bscene.render_demo(a.cloud, [plane], a.out, view=a.view.upper(),
                                 engine=a.engine.upper(), params=params,
                                 section_dir=a.sections, resolution=a.resolution,
                                 samples=a.samples, method=a.raster.upper(),
                                 blend_path=a.blend, quiet=a.quiet,
                                 show_clutter=a.clutter_mode == "show")
    if not a.quiet:
        print(f"rendered {plane.name} ({a.view}, {a.engine}) -> {written[0]} "
              f"({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    p = add_section_command(sub, "section", "cut a filled section through a cloud",
                            source_help="point file (see `info` for the formats)")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--no-stages", action="store_true", help="do not write the stage_*.png images")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_section)

    p = sub.add_parser("info", help="count, bounds and attributes of a point file")
    p.add_argument("cloud")
    p.set_defaults(func=cmd_info)

    p = add_section_command(sub, "render", "section a cloud and render the cut model with Blender (needs bpy)")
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
    p.add_argument("--clutter", dest="clutter_mode", choices=("show", "hide"), default="show",
                   help="the clutter class (furniture, vegetation, what lies beyond the cut) on the "
                        "section's texture: shown grey (default) or hidden, as Show Clutter in Blender")
    p.add_argument("--sections", metavar="DIR", help="section files folder (default: <out>_sections/)")
    p.add_argument("--blend", metavar="FILE", help="also save the scene as a .blend")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_render)
