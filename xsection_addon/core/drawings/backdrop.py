"""Elevation backdrop: the cloud behind the cut, seen on the section's grid.

An architect's section-elevation shows the cut solid (the poché) over what one
sees beyond it.  Here that is every point **behind the plane** (signed
distance ``-depth_limit <= d < 0``; the viewer is on the +n side) projected
orthographically on the section's own frame, so ``backdrop.png`` lies pixel
for pixel under ``mask.png``.

* **z-buffer**: per pixel the nearest point (smallest depth −d) wins;
* **splatting**: every point covers the pixels within ``gap_fill`` pixels
  (default 1): an empty pixel takes its nearest neighbour, and a pixel whose
  own point lies more than 0.3 m behind a neighbour's is hidden by it, so a
  scan a little sparser than the pixel reads as surfaces, not as dust, and a
  far wall does not shine through the gaps between the samples of a near one;
* **shading**: ``"depth"`` — grey from dark (near) to light (far);
  ``"rgb"`` — the points' own colours, faded towards white with depth by
  ``fade`` (0 = not at all, 1 = white at the depth limit).  Empty pixels are
  white.

``backdrop.png`` (RGB, 8 bit) and ``backdrop.json`` (depth limit, shading,
counts) go into the section directory, plus ``backdrop.pgw`` for plans.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np

from ..errors import XSectionError
from ..io import georef
from ..io.outdir import blob_bytes, write_file
from ..section.plane import Plane
from ..section.raster import Frame
from ..section.slab import select_points

SHADES = ("depth", "rgb")
DEFAULT_DEPTH_LIMIT = 10.0
#: grey of the nearest and of the farthest points (depth shading)
NEAR_GREY, FAR_GREY = 70.0, 228.0
BACKGROUND = 255
#: a pixel's own point is hidden by a neighbour's nearer by more than this (m)
OCCLUSION = 0.3


@dataclass
class Backdrop:
    image: np.ndarray                 # (H, W, 3) uint8 RGB
    depth: np.ndarray                 # (H, W) float32 metres behind the plane; NaN = empty
    frame: Frame
    plane: Plane
    depth_limit: float
    shade: str
    info: dict = field(default_factory=dict)

    @property
    def covered(self) -> np.ndarray:
        return np.isfinite(self.depth)

    def bounds(self):
        """(u_min, v_min, u_max, v_max) of the covered pixels, or None."""
        rows = np.flatnonzero(self.covered.any(axis=1))
        cols = np.flatnonzero(self.covered.any(axis=0))
        if not len(rows):
            return None
        f = self.frame
        return (f.u0 + cols[0] * f.pixel, f.v0 - (rows[-1] + 1) * f.pixel,
                f.u0 + (cols[-1] + 1) * f.pixel, f.v0 - rows[0] * f.pixel)

    def to_dict(self) -> dict:
        return {"format": "xsection-backdrop", "format_version": 1,
                "depth_limit": float(self.depth_limit), "shade": self.shade,
                "plane": self.plane.to_dict(), "geotransform": self.frame.geotransform,
                "width": int(self.frame.width), "height": int(self.frame.height), **self.info}


def check_backdrop_args(depth_limit: float, shade: str, fade: float = 0.0, gap_fill: int = 1) -> None:
    if not np.isfinite(depth_limit) or depth_limit <= 0:
        raise XSectionError(f"the backdrop depth limit must be > 0 metres, got {depth_limit}")
    if shade not in SHADES:
        raise XSectionError(f"unknown backdrop shading '{shade}' (use {', '.join(SHADES)})")
    if not (0.0 <= fade <= 1.0):
        raise XSectionError(f"--fade must be between 0 and 1, got {fade}")
    if int(gap_fill) != gap_fill or gap_fill < 0 or gap_fill > 5:
        raise XSectionError(f"--gap-fill must be a whole number of pixels 0..5, got {gap_fill}")


def zbuffer(frame: Frame, u: np.ndarray, v: np.ndarray, depth: np.ndarray):
    """Nearest point per pixel: ``(depth image (NaN = empty), winner index image (-1))``."""
    col, row, inside = frame.pixel_of(u, v)
    idx = np.flatnonzero(inside)
    pix = row[idx] * frame.width + col[idx]
    dep = np.asarray(depth, dtype=np.float32)[idx]
    z = np.full(frame.width * frame.height, np.inf, dtype=np.float32)
    np.minimum.at(z, pix, dep)
    win = dep == z[pix]
    who = np.full(frame.width * frame.height, -1, dtype=np.int64)
    who[pix[win]] = idx[win]
    z[~np.isfinite(z)] = np.nan
    return z.reshape(frame.shape), who.reshape(frame.shape)


def _splat(depth: np.ndarray, who: np.ndarray, radius: int, occlusion: float = OCCLUSION):
    """Screen-space splatting: each point covers the pixels within ``radius``.

    A pixel takes the nearest point of its (2r+1)² neighbourhood when it is
    empty, or when its own point lies more than ``occlusion`` metres behind
    that one (a far surface seen through the gaps between the samples of a
    nearer one is hidden, as it would be behind a solid surface).
    """
    if radius <= 0:
        return depth, who
    H, W = depth.shape
    own = np.where(np.isfinite(depth), depth, np.inf).astype(np.float32)
    best = own.copy()
    bwho = who.copy()
    pad_d = np.pad(own, radius, constant_values=np.inf)
    pad_w = np.pad(who, radius, constant_values=-1)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dy == 0 and dx == 0:
                continue
            sd = pad_d[radius + dy:radius + dy + H, radius + dx:radius + dx + W]
            upd = sd < best
            if upd.any():
                best[upd] = sd[upd]
                bwho[upd] = pad_w[radius + dy:radius + dy + H, radius + dx:radius + dx + W][upd]
    keep = own <= best + occlusion            # own point visible (or nothing nearer)
    out_d = np.where(keep, own, best)
    out_w = np.where(keep, who, bwho)
    out_d[~np.isfinite(out_d)] = np.nan
    return out_d.astype(np.float32), out_w


def shade_image(depth: np.ndarray, who: np.ndarray, depth_limit: float, shade: str = "depth",
                rgb: Optional[np.ndarray] = None, fade: float = 0.4) -> np.ndarray:
    """RGB image of a z-buffer (see the module docstring)."""
    H, W = depth.shape
    img = np.full((H, W, 3), BACKGROUND, dtype=np.uint8)
    ok = np.isfinite(depth)
    t = np.clip(np.nan_to_num(depth, nan=depth_limit) / depth_limit, 0.0, 1.0)
    if shade == "depth":
        g = NEAR_GREY + (FAR_GREY - NEAR_GREY) * np.sqrt(t)
        img[ok] = np.round(g[ok]).astype(np.uint8)[:, None]
    else:
        if rgb is None:
            raise XSectionError("rgb shading needs point colours (the cloud has no rgb attribute)")
        c = rgb[who[ok]].astype(np.float32)
        f = (fade * t[ok])[:, None]
        img[ok] = np.round(c * (1.0 - f) + 255.0 * f).astype(np.uint8)
    return img


def render_backdrop(frame: Frame, plane: Plane, u: np.ndarray, v: np.ndarray, depth: np.ndarray,
                    depth_limit: float = DEFAULT_DEPTH_LIMIT, shade: str = "depth",
                    rgb: Optional[np.ndarray] = None, fade: float = 0.4, gap_fill: int = 1) -> Backdrop:
    """Backdrop of points given by plane coordinates ``u, v`` and ``depth`` (= −d > 0).

    ``rgb`` (N, 3) uint8 are the same points' colours (for ``shade="rgb"``).
    """
    check_backdrop_args(depth_limit, shade, fade, gap_fill)
    z, who = zbuffer(frame, u, v, depth)
    hits = int(np.count_nonzero(np.isfinite(z)))
    z, who = _splat(z, who, int(gap_fill))
    img = shade_image(z, who, depth_limit, shade, rgb, fade)
    info = {"points": int(len(u)), "pixels_hit": hits,
            "pixels_covered": int(np.count_nonzero(np.isfinite(z))), "gap_fill": int(gap_fill),
            "fade": float(fade) if shade == "rgb" else None}
    return Backdrop(img, z, frame, plane, float(depth_limit), shade, info)


def make_backdrop(cloud, plane: Plane, frame: Frame, depth_limit: float = DEFAULT_DEPTH_LIMIT,
                  shade: str = "depth", fade: float = 0.4, gap_fill: int = 1,
                  progress=None) -> Backdrop:
    """Scan ``cloud`` (a path, CloudSource or PointCloud) for the points behind
    ``plane`` and render them on ``frame``."""
    from ..cloud import CloudSource, MemorySource, PointCloud
    from ..io.readers import open_cloud
    check_backdrop_args(depth_limit, shade, fade, gap_fill)
    t0 = time.perf_counter()
    if isinstance(cloud, PointCloud):
        src = MemorySource(cloud)
    elif isinstance(cloud, CloudSource):
        src = cloud
    else:
        src = open_cloud(cloud)
    if shade == "rgb" and "rgb" not in src.attribute_names():
        raise XSectionError(f"rgb shading needs point colours, and {os.path.basename(src.path) or 'the cloud'} "
                            f"has none (attributes: {', '.join(src.attribute_names()) or 'none'}); "
                            f"use --shade depth")
    # behind the plane: -limit <= d < 0 (a point exactly on the plane is cut, not seen)
    sl = select_points(src, plane, -float(depth_limit), 0.0, progress=progress)
    keep = sl.d < 0
    u, v, dep = sl.u[keep], sl.v[keep], -sl.d[keep].astype(np.float32)
    rgb = src.attribute("rgb", sl.index[keep]) if shade == "rgb" else None
    bd = render_backdrop(frame, plane, u, v, dep, depth_limit, shade, rgb, fade, gap_fill)
    bd.info["seconds"] = round(time.perf_counter() - t0, 3)
    return bd


def backdrop_files(bd: Backdrop) -> dict:
    """name → bytes of backdrop.png, backdrop.json and (plans) backdrop.pgw."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(bd.image, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover
        raise XSectionError("could not encode backdrop.png")
    files = {"backdrop.png": png.tobytes(), "backdrop.json": blob_bytes("backdrop.json", bd.to_dict())}
    wf = georef.frame_world_file(bd.plane, bd.frame)
    if wf is not None:
        files["backdrop.pgw"] = georef.world_file_text(wf).encode()
    return files


def write_backdrop(bd: Backdrop, section_dir: str) -> dict:
    """Write the backdrop files into ``section_dir`` (each atomically); name → path."""
    section_dir = os.path.abspath(section_dir)
    return {name: write_file(os.path.join(section_dir, name), data)
            for name, data in backdrop_files(bd).items()}


def read_backdrop(section_dir: str) -> Optional[np.ndarray]:
    """RGB backdrop image of a section directory, or None when it has none."""
    from ..io.export import read_image
    path = os.path.join(section_dir, "backdrop.png")
    if not os.path.exists(path):
        return None
    img = read_image(path, cv2.IMREAD_COLOR)
    if img is None:
        raise XSectionError(f"cannot read {path} (damaged PNG)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_backdrop_info(section_dir: str) -> Optional[dict]:
    """backdrop.json of a section directory (its settings and grid), or None when it has none."""
    from ..io.export import read_json
    path = os.path.join(section_dir, "backdrop.json")
    if not os.path.isfile(path):
        return None
    return read_json(path, "backdrop.json")
