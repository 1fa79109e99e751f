"""Hostile synthetic sites with exact ground truth, for judging sections on what
real scans do: open wall cavities, one-sided walls, T/X/L junctions, thick and
curved walls, furniture, bushes, cars, people and ghost points.

API::

    from xsection_synth.sites import make_site, VARIANTS
    site = make_site("junctions", seed=0)          # layout + scan (seconds)
    site.points, site.normals, site.colors, site.intensity, site.labels
    site.sections                                  # name -> PlaneSpec
    site.write_ply("cloud.ply")                    # x y z [nx ny nz] red green blue intensity
    fabric, clutter = site.truth("plan_1.0", frame="out/dir")            # on a section's own frame
    fabric, clutter = site.truth("plan_1.0", frame=SectionFrame.from_result(result))
    fabric, clutter = site.truth(site.sections["plan_1.0"], pixel=0.02)  # on a default frame

    layout_only = make_site("junctions", 0, scan=False)   # fast: the solids, sections, truth

Everything is deterministic in (variant, seed).  The package does not import
xsection_addon: its plane and frame conventions are copied (``conventions``),
so the truth does not depend on the code it judges.  See docs/synthetic.md.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import replace

import numpy as np

from .conventions import PlaneSpec, SectionFrame, plane_axes
from .geometry import CLASS_NAMES, CLUTTER, FABRIC, GHOST, GROUND, VEGETATION
from .layout import SiteBuilder
from .scan import ScanConfig
from .site import Site
from .variants import VARIANTS, _specs

#: variants laid out at an arbitrary bearing and offset (custom vertical planes)
ROTATED = {"combined", "oblique"}

__all__ = ["make_site", "VARIANTS", "Site", "PlaneSpec", "SectionFrame", "ScanConfig", "plane_axes",
           "CLASS_NAMES", "FABRIC", "GROUND", "CLUTTER", "VEGETATION", "GHOST"]


def make_site(variant: str, seed: int = 0, *, scan: bool = True, normals=None, theta=None, offset=None,
              **config) -> Site:
    """Build (and by default scan) one site.

    ``normals``: write exact normals (default: even seeds yes, odd seeds no).
    ``theta`` (radians) / ``offset`` (x, y, z): the site-to-file transform
    (default: identity, except ``combined`` and ``oblique``, which get a
    bearing of 10–40° and an offset of a few hundred metres).
    ``config``: overrides of :class:`ScanConfig` fields (e.g. ``spacing=0.05``)."""
    if variant not in VARIANTS:
        raise KeyError(f"unknown variant {variant!r}; one of {sorted(VARIANTS)}")
    key = zlib.crc32(variant.encode())
    rng = np.random.default_rng([int(seed), key, 0])
    b = SiteBuilder(rng)
    cfg, cuts = VARIANTS[variant](b, ScanConfig())
    cfg = replace(cfg, **config)
    rot = variant in ROTATED
    if theta is None:
        theta = math.radians(rng.uniform(10, 40)) if rot else 0.0
    if offset is None:
        offset = (float(rng.uniform(200, 600)), float(rng.uniform(100, 500)), 0.0) if rot else (0.0, 0.0, 0.0)
    sections = _specs(cuts, theta, offset)
    notes = {k: int(v) for k, v in b.notes.items()}
    site = Site(variant, int(seed), b.solids, b.stations, sections, float(theta), tuple(offset), notes, cfg,
                with_normals=(seed % 2 == 0) if normals is None else bool(normals))
    if scan:
        site.run_scan(b.scene(), np.random.default_rng([int(seed), key, 1]))
    return site
