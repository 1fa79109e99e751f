"""Automatic orientation of a cloud: level the ground, square the walls.

Pure NumPy (no bpy), applied by the operator to the cloud
*object's* transform, never to its data, so it is undoable and the file
coordinates stay untouched.

Only the points inside the cloud's robust box count
(:func:`.extent.robust_box`: far outliers, such as
a scan's stray returns hundreds of metres away, would set the tolerances and pull
every fit).

1. **Up**: the normal of the dominant near-horizontal plane.  The starting
   guess is the smallest-variance axis of the points (PCA) unless the
   current +Z is already within 30° of some strong plane; a RANSAC search
   among the candidate planes whose normal is within 30° of the guess keeps
   the one with most inliers (the ground, a floor or a ceiling; tolerance
   0.5 % of the robust diagonal, 1–5 cm), refined by a least-squares fit of
   its inliers.  The sign: the file's +Z side when the normal is within 45°
   of ±Z (scanners write z up; an interior's ceiling is as strong a plane as
   its floor), otherwise the side with most points.
   Then **plumb**: the tilt (within 2°) that makes what stands above the
   ground stack into the sharpest plan-view histogram, i.e. walls vertical,
   is taken when it sharpens the plan by 3 % or more; on a sloping site the
   walls stand plumb rather than the ground level.
   **A level floor is never made worse**: the floor (:func:`.extent.floor_fit`, the
   lowest strong level along up, fitted as a plane through cell medians) is
   measured in the cloud's current orientation and in the new one; when it is
   level now (tilted under 1°) and the new up would tilt it more (by over
   0.1°), the floor's own normal is up instead.  A site that slopes by more
   (a square, a terrain) keeps the plumb or levelled result.
2. **Walls**: the rotation about up that aligns the dominant wall direction
   with X/Y.  With normals: the magnitude-weighted histogram of horizontal
   normal angles modulo 90°.  Without: the turn (searched over all 90°)
   that stacks the standing points into the sharpest X and Y histograms,
   since walls along the axes collapse onto a few bins.  Either way the
   angle is then sharpened to a few thousandths of a degree by that same
   histogram criterion, coarse to fine in angle and bin size together.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .extent import Floor, floor_fit, robust_box, rotation_to, unit

_RNG_SEED = 0


#: a floor tilted less than this (degrees) is a level floor, which auto-orient never tilts more
LEVEL_FLOOR_DEG = 1.0
#: ... by more than this (degrees): what a real floor's unevenness leaves undecided
FLOOR_SLACK_DEG = 0.1


@dataclass
class Orientation:
    rotation: np.ndarray       # 3x3: world = rotation @ local
    up_local: np.ndarray       # the up direction found, in local coordinates
    wall_angle_deg: float      # rotation applied about up
    ground_inliers: float      # share of the sample on the ground plane
    method: str
    #: the floor's tilt (degrees) and height spread (m) in the orientation before and after
    floor_tilt_before: Optional[float] = None
    floor_tilt_after: Optional[float] = None
    floor_spread_before: Optional[float] = None
    floor_spread_after: Optional[float] = None
    centre_local: Optional[np.ndarray] = None     # the robust centre of the points (local)


def _sample(xyz: np.ndarray, n: int, seed: int = _RNG_SEED) -> np.ndarray:
    xyz = np.asarray(xyz)
    if len(xyz) > n:
        idx = np.random.default_rng(seed).choice(len(xyz), size=n, replace=False)
        xyz = xyz[np.sort(idx)]
    s = np.asarray(xyz, dtype=np.float64)
    return s[np.isfinite(s).all(axis=1)]


def pca_axes(pts: np.ndarray):
    """Eigenvalues (ascending) and eigenvectors (columns) of the covariance."""
    c = pts - pts.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c / max(len(c) - 1, 1))
    return w, v


def ransac_tolerance(pts: np.ndarray) -> float:
    """Inlier band of the plane search: 0.5 % of the extent's diagonal, 1–5 cm."""
    ext = pts.max(axis=0) - pts.min(axis=0)
    return float(np.clip(0.005 * float(np.linalg.norm(ext)), 0.01, 0.05))


def find_up(pts: np.ndarray, tol: Optional[float] = None, iters: int = 400,
            max_angle_deg: float = 30.0, seed: int = _RNG_SEED):
    """Up vector and ground inlier share from RANSAC over near-horizontal planes
    (see the module docstring; ``pts`` should be the robust inliers)."""
    tol = tol if tol is not None else ransac_tolerance(pts)
    _, vecs = pca_axes(pts)
    guesses = [vecs[:, 0]]
    if abs(vecs[2, 0]) < np.cos(np.radians(max_angle_deg)):
        guesses.append(np.array([0.0, 0.0, 1.0]))
    rng = np.random.default_rng(seed)
    cos_max = np.cos(np.radians(max_angle_deg))
    best = (None, -1, None)
    n = len(pts)
    for guess in guesses:
        for _ in range(iters):
            a, b, c = pts[rng.integers(0, n, 3)]
            nrm = np.cross(b - a, c - a)
            ln = np.linalg.norm(nrm)
            if ln < 1e-12:
                continue
            nrm /= ln
            if abs(np.dot(nrm, guess)) < cos_max:
                continue
            count = int(np.count_nonzero(np.abs((pts - a) @ nrm) < tol))
            if count > best[1]:
                best = (nrm, count, a)
    if best[0] is None:
        up = vecs[:, 0]
        share = 0.0
    else:
        nrm, _, a = best
        inl = pts[np.abs((pts - a) @ nrm) < tol]
        if len(inl) >= 3:
            w, v = pca_axes(inl)
            nrm = v[:, 0] if abs(np.dot(v[:, 0], nrm)) > 0.9 else nrm
        up = unit(nrm)
        share = len(inl) / n
        if abs(up[2]) >= np.cos(np.radians(45.0)):
            up = up if up[2] > 0 else -up            # the file's own up
        else:
            centre = inl.mean(axis=0)
            above = np.count_nonzero((pts - centre) @ up > tol)
            below = np.count_nonzero((pts - centre) @ up < -tol)
            if below > above:
                up = -up
    return unit(up), float(share)


def _plan_sharpness(p: np.ndarray, cell: float) -> float:
    """Sum of squared counts of the points' plan-view (x, y) histogram."""
    ij = np.floor((p[:, :2] - p[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = np.sort(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1])
    edges = np.flatnonzero(np.diff(key)) + 1
    cnt = np.diff(np.concatenate(([0], edges, [len(key)])))
    return float(cnt @ cnt)


def _tilt(ax: float, ay: float) -> np.ndarray:
    cx, sx, cy, sy = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return rx @ ry


def plumb_up(pts: np.ndarray, up: np.ndarray, span_deg: float = 2.0, min_gain: float = 0.03):
    """Refine ``up`` so walls stand plumb: the small tilt that stacks the points above
    the ground into the sharpest plan-view histogram (a vertical wall collapses onto
    a line).  Returns ``(up, gain)``; ``up`` unchanged when the gain is under ``min_gain``
    (no walls, or already plumb).  A site on a slope keeps vertical walls vertical.
    Searched axis by axis, coarse to fine in angle and bin size together.
    """
    r0 = rotation_to(up, [0.0, 0.0, 1.0])
    p = pts @ r0.T
    z0 = np.percentile(p[:, 2], 5.0)
    p = p[p[:, 2] > z0 + 0.3]                     # above the ground: walls, columns
    if len(p) < 200:
        return up, 0.0
    if len(p) > 20_000:
        p = p[np.random.default_rng(_RNG_SEED).choice(len(p), 20_000, replace=False)]
    p = p - p.mean(axis=0)
    ext = float(np.abs(p).max()) or 1.0
    fine = float(np.clip(ext / 1500.0, 0.004, 0.03))
    best = [0.0, 0.0]
    base = _plan_sharpness(p, fine)
    for span, step, cell in ((span_deg, 0.2, 8 * fine), (0.4, 0.04, 3 * fine), (0.08, 0.01, fine)):
        for _ in range(1):
            for axis in (0, 1):
                cands = best[axis] + np.radians(np.arange(-span, span + step / 2, step))
                scores = []
                for a in cands:
                    t = list(best)
                    t[axis] = a
                    scores.append(_plan_sharpness(p @ _tilt(*t).T, cell))
                best[axis] = float(cands[int(np.argmax(scores))])
    gain = _plan_sharpness(p @ _tilt(*best).T, fine) / base - 1.0 if base > 0 else 0.0
    if gain < min_gain:
        return up, float(gain)
    # the refined up in the original frame: the tilt's inverse applied to +Z
    new_up = r0.T @ (_tilt(*best).T @ np.array([0.0, 0.0, 1.0]))
    return unit(new_up), float(gain)


def _dominant_angle(angles: np.ndarray, weights: np.ndarray) -> float:
    """Peak of a 90°-periodic angle histogram (radians), by circular mean near the peak."""
    a4 = np.mod(angles * 4.0, 2 * np.pi)
    hist, edges = np.histogram(a4, bins=180, range=(0, 2 * np.pi), weights=weights)
    hist = np.convolve(np.r_[hist[-3:], hist, hist[:3]], np.ones(5) / 5, mode="same")[3:-3]
    peak = (edges[np.argmax(hist)] + edges[1] / 2)
    near = np.abs(np.angle(np.exp(1j * (a4 - peak)))) < np.radians(20)
    if near.any():
        peak = np.angle(np.sum(weights[near] * np.exp(1j * a4[near])))
    return float(peak / 4.0)


def wall_angle(xy: np.ndarray, normals_xy: Optional[np.ndarray] = None):
    """Angle (radians) of the dominant wall direction in the plane, modulo 90°, and how."""
    if normals_xy is not None and len(normals_xy):
        mag = np.linalg.norm(normals_xy, axis=1)
        keep = mag > 0.7                       # near-horizontal normals: walls
        if np.count_nonzero(keep) > 50:
            ang = np.arctan2(normals_xy[keep, 1], normals_xy[keep, 0])
            return _dominant_angle(ang, mag[keep]), "normals"
    if len(xy) < 50:
        return _pca_angle(xy), "xy-pca"
    # no normals: the turn whose X / Y histograms are sharpest, over the whole 90°
    return refine_angle(xy, 0.0, span_deg=45.0, coarse_step=0.5), "projection-histograms"


def refine_angle(xy: np.ndarray, angle: float, span_deg: float = 3.0, coarse_step: float = 0.2) -> float:
    """Sharpen a wall angle: the turn that stacks the points into the fewest X and Y bins.

    Walls parallel to the axes put their points into a few narrow bins of
    the x (or y) histogram, so the sum of squared bin counts peaks at the
    right angle.  The peak is about (bin / wall length) wide, so the search
    goes coarse to fine in angle and in bin size together.
    """
    c = xy - xy.mean(axis=0)
    if len(c) > 40_000:
        c = c[np.random.default_rng(_RNG_SEED).choice(len(c), 40_000, replace=False)]
    ext = float(np.sqrt((c * c).sum(axis=1)).max()) or 1.0

    def score(a, b):
        ca, sa = np.cos(-a), np.sin(-a)
        x = c[:, 0] * ca - c[:, 1] * sa
        y = c[:, 0] * sa + c[:, 1] * ca
        hx = np.bincount(((x + ext) / b).astype(np.int64))
        hy = np.bincount(((y + ext) / b).astype(np.int64))
        return float(hx @ hx + hy @ hy)

    fine = max(ext / 2000.0, 0.004)
    best = angle
    stages = ((span_deg, coarse_step, 16 * fine), (2.5 * coarse_step, 0.04, 4 * fine),
              (0.1, 0.01, 1.5 * fine), (0.02, 0.002, fine))
    for span, step, cell in stages:
        cands = best + np.radians(np.arange(-span, span + step / 2, step))
        best = float(cands[int(np.argmax([score(a, cell) for a in cands]))])
    return best


def _pca_angle(xy: np.ndarray) -> float:
    c = xy - xy.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c)
    major = v[:, 1]
    return float(np.arctan2(major[1], major[0]))


def auto_orient(xyz: np.ndarray, normals: Optional[np.ndarray] = None, level: bool = True,
                align_walls: bool = True, plumb: bool = True, sample: int = 60_000,
                current: Optional[np.ndarray] = None, floor_sample: int = 400_000) -> Orientation:
    """The rotation that levels the cloud (walls plumb) and squares its walls to X/Y.

    ``current`` is the cloud's rotation now (world = current @ local; default the
    identity): the floor is measured in it and in the result, and plumbing that
    would tilt the floor more than it is tilted now is not taken (see the module
    docstring).
    """
    current = np.eye(3) if current is None else np.asarray(current, float)[:3, :3]
    pts = _sample(xyz, sample)
    if len(pts) < 10:
        return Orientation(np.eye(3), np.array([0, 0, 1.0]), 0.0, 0.0, "too few points")
    nrm = None
    if normals is not None:
        nrm = _sample(normals, sample)
        if len(nrm) != len(pts):
            nrm = None
    keep = _robust_mask(pts)
    pts = pts[keep]
    if nrm is not None:
        nrm = nrm[keep]
    centre = _robust_centre(pts)
    fpts = _sample(xyz, floor_sample, seed=_RNG_SEED + 1) if len(xyz) > len(pts) else pts
    fpts = fpts[_robust_mask(fpts)]
    rot = np.eye(3)
    up = np.array([0.0, 0.0, 1.0])
    share = 0.0
    method = ""
    floor = None
    if level:
        up, share = find_up(pts)
        floor = floor_fit(fpts, up)
        method = "level"
        if plumb:
            up_p, gain = plumb_up(pts, up)
            if gain >= 0.03:
                up, method = up_p, "plumb"
        if floor is not None and _worse(floor, up, current):
            up, method = floor.normal, "floor"          # never tilt a level floor
        rot = rotation_to(up, [0.0, 0.0, 1.0])
    angle = 0.0
    if align_walls:
        p = pts @ rot.T
        nxy = (nrm @ rot.T)[:, :2] if nrm is not None else None
        standing = p[:, 2] > np.percentile(p[:, 2], 5.0) + 0.3     # walls, not the ground
        if np.count_nonzero(standing) >= 200:
            p = p[standing]
            nxy = nxy[standing] if nxy is not None else None
        ang, how = wall_angle(p[:, :2], nxy)
        ang = refine_angle(p[:, :2], ang)
        ang = (ang + np.pi / 4) % (np.pi / 2) - np.pi / 4   # smallest turn, |ang| <= 45°
        c, s = np.cos(-ang), np.sin(-ang)
        rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        rot = rz @ rot
        angle = float(np.degrees(-ang))
        method = (method + "+" if method else "") + how
    ori = Orientation(rot, up, angle, share, method, centre_local=centre)
    if floor is None and not level:
        floor = floor_fit(fpts, current.T @ np.array([0.0, 0.0, 1.0]))
    if floor is not None:
        ori.floor_tilt_before, ori.floor_tilt_after = floor.tilt_deg(current), floor.tilt_deg(rot)
        ori.floor_spread_before, ori.floor_spread_after = floor.spread_m(current), floor.spread_m(rot)
    return ori


def _worse(floor: Floor, up: np.ndarray, current: np.ndarray) -> bool:
    """Is the floor level now (tilted under :data:`LEVEL_FLOOR_DEG`), and would levelling
    ``up`` tilt it more than ``current`` does, beyond :data:`FLOOR_SLACK_DEG`?  (A sloping
    site is not a level floor: there the walls decide.)"""
    before = floor.tilt_deg(current)
    return (before < LEVEL_FLOOR_DEG
            and floor.tilt_deg(rotation_to(up, [0.0, 0.0, 1.0])) > before + FLOOR_SLACK_DEG)


def _robust_mask(pts: np.ndarray) -> np.ndarray:
    """The points inside their robust box (:func:`.extent.robust_box`)."""
    if len(pts) < 50:
        return np.ones(len(pts), bool)
    lo, hi = robust_box(pts)
    keep = np.all((pts >= lo) & (pts <= hi), axis=1)
    return keep if np.count_nonzero(keep) >= 10 else np.ones(len(pts), bool)


def _robust_centre(pts: np.ndarray) -> np.ndarray:
    """Centre of the robust box of the (already robust) points."""
    return (pts.min(axis=0) + pts.max(axis=0)) / 2.0
