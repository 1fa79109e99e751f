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

OWNED = ("density.json", "spacing_histogram.png", "spacing_map.png", "spacing_map.tif",
         "sparse_points.ply", "spacing.ply")


def ply_bytes(xyz, scalars=None, faces=None, comments=()) -> bytes:
    """A binary PLY file's bytes (written through a temporary file by write_ply)."""
    import tempfile
    from ..core.readers.ply import write_ply
    fd, tmp = tempfile.mkstemp(suffix=".ply")
    os.close(fd)
    try:
        write_ply(tmp, xyz, scalars=scalars, faces=faces, comments=comments)
        with open(tmp, "rb") as fh:
            return fh.read()
    finally:
        os.remove(tmp)


def cmd_density(a) -> int:
    import cv2
    import numpy as np
    from ..cli import Progress, params_from_args, plane_from_args
    from ..core import density as dn
    from ..core.errors import XSectionError
    from ..core.outdir import write_files
    from ..core.plot import encode_png
    t0 = time.perf_counter()
    if a.fraction <= 0 or a.fraction > 1:
        raise XSectionError(f"--fraction must be in (0, 1], got {a.fraction}")
    if a.sample is not None and a.sample < 2:
        raise XSectionError(f"--sample must be at least 2 points, got {a.sample}")
    plane = plane_from_args(a) if (a.plane or a.origin or a.normal) else None
    params = params_from_args(a)
    bar = Progress(False if a.quiet else None)
    try:
        rep = dn.analyse(a.cloud, plane, params, sample=a.sample, seed=a.seed, fraction=a.fraction,
                         progress=bar)
    finally:
        bar.done()
    files = {"spacing_histogram.png": encode_png(rep.histogram_image())}
    ps = rep.spacing
    sparse = dn.sparse_points(ps, a.fraction, a.rule)
    xyz, shift = rep.xyz, rep.shift
    note = ["xsection density: spacing = nearest-neighbour distance (m)"]
    files["sparse_points.ply"] = ply_bytes(xyz[sparse].astype(np.float64) + shift,
                                           {"spacing": ps.spacing[sparse]}, comments=note)
    if a.write_spacing:
        files["spacing.ply"] = ply_bytes(xyz.astype(np.float64) + shift,
                                         {"spacing": ps.spacing, "sparse": sparse.astype(np.float32)},
                                         comments=note)
    if rep.slice is not None:
        files["spacing_map.png"] = encode_png(rep.slice.image())
        ok, buf = cv2.imencode(".tif", rep.slice.spacing_map.astype(np.float32))
        if ok:
            files["spacing_map.tif"] = buf.tobytes()
    info = dict(rep.info)
    info["sparse"]["written_rule"] = a.rule
    info["files"] = sorted(list(files) + ["density.json"])
    files["density.json"] = info
    out = write_files(a.out, files, owned=OWNED)
    if not a.quiet:
        s = info["spacing"]["inliers"]
        pk = info["peak_density"]["robust"]
        msg = (f"density {info['name']}: {info['source']['points']:,} points, spacing median "
               f"{s['median_m'] * 100:.2f} cm, mode {s['mode_m'] * 100:.2f} cm, p75 {s['p75_m'] * 100:.2f} cm, "
               f"max {s['max_m']:.3g} m; peak {pk['peak_points_per_bin']:,} points/bin "
               f"({pk['peak_points_per_m3']:,.0f}/m³); {int(sparse.sum())} sparse points ({a.rule})")
        if rep.slice is not None:
            sl = info["slice"]
            msg += (f"; slice: {sl['free_ends']} free ends, {sl['share_over_bridge'] * 100:.2f} % of slab "
                    f"points beyond the {sl['bridge_m'] * 100:.0f} cm bridge")
        print(msg + f" -> {os.path.dirname(out['density.json'])} ({time.perf_counter() - t0:.2f} s)")
    return 0


def register(sub) -> None:
    from ..cli import add_plane_args, add_section_args
    p = sub.add_parser("density", help="peak density, point spacing (thesis Table 2) and a slice's spacing map")
    p.add_argument("cloud", help="point file")
    add_plane_args(p)
    add_section_args(p)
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
