"""``density``: peak density, nearest-neighbour spacing and the spacing map of a slice.

    python -m xsection_addon density CLOUD --out DIR [--plane z=0.3 [section flags]]

Writes ``DIR/density.json``, ``DIR/spacing_histogram.png``, ``DIR/sparse_points.ply``
(the points whose spacing exceeds 75 % of the maximum, with their spacing), and
with a plane ``DIR/spacing_map.png`` and ``DIR/spacing_map.tif`` (float32 metres,
NaN where no point; the geotransform is in density.json).  See docs/density.md.
"""
from __future__ import annotations

import os
import time


def cmd_density(a) -> int:
    from ..core.analysis import density as dn
    from ..core.errors import XSectionError
    from .options import params_from_args, plane_from_args, progress_bar
    t0 = time.perf_counter()
    if not 0 < a.fraction <= 1:                      # NaN too
        raise XSectionError(f"--fraction must be in (0, 1], got {a.fraction}")
    if a.sample is not None and a.sample < 2:
        raise XSectionError(f"--sample must be at least 2 points, got {a.sample}")
    if a.seed < 0:
        raise XSectionError(f"--seed must be a whole number >= 0, got {a.seed}")
    plane = plane_from_args(a) if (a.plane or a.origin or a.normal) else None
    params = params_from_args(a)
    with progress_bar(a) as bar:
        rep = dn.analyse(a.cloud, plane, params, sample=a.sample, seed=a.seed, fraction=a.fraction,
                         progress=bar)
    out = dn.write_density(rep, a.out, a.fraction, a.rule, a.write_spacing)
    info = rep.info
    n_sparse = int(dn.sparse_points(rep.spacing, a.fraction, a.rule).sum())
    if not a.quiet:
        s = info["spacing"]["inliers"]
        pk = info["peak_density"]["robust"]
        msg = (f"density {info['name']}: {info['source']['points']:,} points, spacing median "
               f"{s['median_m'] * 100:.2f} cm, mode {s['mode_m'] * 100:.2f} cm, p75 {s['p75_m'] * 100:.2f} cm, "
               f"max {s['max_m']:.3g} m; peak {pk['peak_points_per_bin']:,} points/bin "
               f"({pk['peak_points_per_m3']:,.0f}/m³); {n_sparse} sparse points ({a.rule})")
        if rep.slice is not None:
            sl = info["slice"]
            msg += (f"; slice: {sl['free_ends']} free ends, {sl['share_over_bridge'] * 100:.2f} % of slab "
                    f"points beyond the {sl['bridge_m'] * 100:.0f} cm bridge")
        print(msg + f" -> {os.path.dirname(out['density.json'])} ({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from .options import add_section_command
    p = add_section_command(sub, "density", "peak density, point spacing (the thesis's Table 2) and a "
                            "slice's spacing map")
    g = p.add_argument_group("density")
    g.add_argument("--sample", type=int, default=None,
                   help="measure the spacing of a random sample of this many points (each against all "
                        "points); default: every point up to 3M points, 1M above")
    g.add_argument("--seed", type=int, default=0, help="random seed of the sample (default 0)")
    g.add_argument("--fraction", type=float, default=0.75,
                   help="sparse points: spacing above this share of the maximum (default 0.75, the thesis)")
    g.add_argument("--rule", choices=("robust", "thesis"), default="robust",
                   help="maximum for sparse_points.ply: robust (points inside the robust extent, default) "
                        "or thesis (all points; a far outlier sets it)")
    g.add_argument("--write-spacing", action="store_true",
                   help="also write spacing.ply: every point with its spacing and sparse flag")
    p.add_argument("--out", "-o", required=True, help="output directory")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_density)
