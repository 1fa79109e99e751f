"""Density and evaluation in the scene: the analysis half of the core, wired to objects.

* :func:`density` — the thesis's density analysis of a cloud object
  (``core.analysis.density.analyse``): spacing statistics and peak density on the
  object as ``obj["xsection_density"]`` (shown in the panel), and two POINT
  attributes on its mesh: ``xs_spacing`` (FLOAT, each vertex's
  nearest-neighbour distance in metres, NaN where not measured) and
  ``xs_sparse`` (BOOLEAN, spacing above ``fraction`` × the maximum: the
  thesis's key 4), which the *Sparse* display mode colours.  A display proxy
  is measured against its full-resolution source file: the statistics are
  the file's, and each shown point's spacing is its distance to the nearest
  point of the file.  Optionally the density files (``core.analysis.density.write_density``)
  and, with a section plane, the per-pixel spacing map of the slice as an
  image at the cut.
* :func:`compare` — *Compare with Mesh*: the cloud's point section against the exact
  cut of a separate mesh object (a model) on the same grid, with the boundary
  distances where the scan saw it (``core.analysis.meshsection.evaluate_model``);
* :func:`evaluate` — a mesh object (with faces) against a section plane
  (``core.analysis.meshsection.evaluate_mesh``: the point section of its vertices
  against the exact section of its faces, on the same grid), the evaluation
  files (``write_evaluation``) next to the plane's section files, IoU/FP/FN
  on the plane (``plane["xsection_evaluation"]``) and the Figure 7 overlay as
  an image at the cut.
"""
from __future__ import annotations

import os
from typing import Optional

import bpy
import numpy as np

from ..core.analysis import density as dn
from ..core.cloud import MemorySource, PointCloud
from ..core.errors import XSectionError
from ..core.io.readers import open_cloud
from . import cloud as cloud_mod
from . import coords, nodes
from . import section as section_mod
from .util import Job, Log, abspath

DENSITY_KEY = "xsection_density"
EVALUATION_KEY = "xsection_evaluation"
OVERLAY_PREFIX = "Evaluation "
COMPARISON_KEY = "xsection_comparison"
COMPARISON_PREFIX = "Comparison "
SPACING_PREFIX = "Spacing "
RULES = {'ROBUST': "robust", 'THESIS': "thesis"}


# -- density ---------------------------------------------------------------------------------------
def _density_source(cloud_obj, use_source: bool, log: Log):
    """(source to analyse, index of the mesh's vertices in it, label)."""
    total = coords.proxy_of(cloud_obj)
    me = cloud_obj.data
    path = abspath(coords.source_of(cloud_obj))
    if total and use_source:
        index = cloud_mod.get_point_attribute(me, cloud_mod.SOURCE_INDEX_ATTR, np.int64)
        if index is None:
            log.warning("the display proxy has no link to its file's points (xs_source_index): "
                        "measuring the shown points")
        elif not os.path.isfile(path):
            log.warning(f"source file {path} not found: measuring the display proxy's points")
        else:
            src = open_cloud(path)
            if src.count != total:
                raise XSectionError(f"{os.path.basename(path)} has {src.count} points, the proxy was made "
                                    f"from {total}: import it again")
            return src, index, "source"
    if len(me.vertices) < 2:
        raise XSectionError(f"cloud '{cloud_obj.name}' has fewer than 2 points")
    cloud = PointCloud(xyz=cloud_mod.mesh_points(me), shift=coords.shift_of(cloud_obj),
                       source=coords.source_of(cloud_obj))
    return MemorySource(cloud), None, ("proxy" if total else "mesh")


def density(context, cloud_obj, fraction: float = dn.SPARSE_FRACTION, rule: str = 'ROBUST',
            sample: int = 0, use_source: bool = True, directory: str = "", slice_plane=None,
            log: Optional[Log] = None, progress=None) -> dict:
    """Spacing statistics, peak density and the key-4 highlight of a cloud object
    (see the module docstring); returns the summary stored on the object
    (:func:`density_job`, run now)."""
    job = density_job(context, cloud_obj, fraction, rule, sample, use_source, directory, slice_plane, log)
    job.listener = progress
    return job.run()


def density_job(context, cloud_obj, fraction: float = dn.SPARSE_FRACTION, rule: str = 'ROBUST',
                sample: int = 0, use_source: bool = True, directory: str = "", slice_plane=None,
                log: Optional[Log] = None) -> Job:
    """The density analysis as a :class:`~.util.Job`: the analysis and every shown point's
    spacing in the compute part; the files, the slice image and the attributes in the
    apply part."""
    log = log or Log()
    if not 0.0 < fraction <= 1.0:
        raise XSectionError(f"the sparse fraction must be in (0, 1], got {fraction}")
    if rule not in RULES:
        raise XSectionError(f"unknown sparse rule '{rule}' (use ROBUST or THESIS)")
    if sample and sample < 2:
        raise XSectionError(f"the spacing sample must be at least 2 points, got {sample}")
    core_rule = RULES[rule]
    src, index, used = _density_source(cloud_obj, use_source, log)
    plane = params = None
    if slice_plane is not None:
        if section_mod.plane_cloud(slice_plane) != cloud_obj:
            raise XSectionError(f"section plane '{slice_plane.name}' belongs to another cloud")
        plane = coords.plane_from_object(slice_plane, cloud_obj)
        params = slice_plane.xsection.section.to_params()
    me = cloud_obj.data
    n_vertices = len(me.vertices)
    out_dir = abspath(directory) if directory else ""

    def compute(progress):
        rep = dn.analyse(src, plane, params, sample=sample or None, fraction=fraction,
                         progress=lambda f, m: progress(0.85 * f, m), name=cloud_obj.name)
        ps = rep.spacing
        thr = dn.sparse_threshold(ps, fraction, core_rule)
        # every shown point's spacing, in the mesh's vertex order
        if index is None:
            spacing = ps.spacing
        else:
            spacing = ps.spacing[index].astype(np.float32)
            todo = ~np.isfinite(spacing)
            if todo.any():       # sampled out of the statistics: measure those against the whole file
                from ..core.neighbours import nn_distance
                progress(0.9, "spacing of the shown points")
                spacing[todo] = nn_distance(rep.xyz, index[todo])
        with np.errstate(invalid="ignore"):
            sparse = spacing > thr
        return rep, thr, spacing, sparse

    def apply(computed):
        rep, thr, spacing, sparse = computed
        if len(spacing) != n_vertices or len(me.vertices) != n_vertices:  # pragma: no cover - mesh edited
            raise XSectionError(f"the mesh has {len(me.vertices)} vertices, the analysis {len(spacing)}")
        info = rep.info
        st = info["spacing"]["inliers" if core_rule == "robust" else "all"]
        pk = info["peak_density"]["robust"]
        summary = {"used": used, "points": int(info["source"]["points"]),
                   "measured": int(info["spacing"]["measured_points"]),
                   "sampled": bool(info["spacing"]["sampled"]), "rule": core_rule, "fraction": float(fraction),
                   "mode_m": float(st["mode_m"]), "median_m": float(st["median_m"]),
                   "mean_m": float(st["mean_m"]), "p75_m": float(st["p75_m"]), "max_m": float(st["max_m"]),
                   "threshold_m": float(thr), "sparse_shown": int(np.count_nonzero(sparse)),
                   "sparse_points": int(info["sparse"][core_rule]["points"]),
                   "peak_points_per_bin": int(pk["peak_points_per_bin"]),
                   "peak_points_per_m3": float(pk["peak_points_per_m3"]),
                   "bin_size_m": [float(x) for x in pk["bin_size_m"]], "directory": ""}
        # what can fail (files, the slice image) before the cloud is touched
        if out_dir:
            files = dn.write_density(rep, out_dir, fraction, core_rule)
            summary["directory"] = os.path.dirname(files["density.json"])
        if rep.slice is not None:
            _place_spacing_map(slice_plane, cloud_obj, plane, rep.slice)
            summary["slice_free_ends"] = int(rep.slice.info["free_ends"])
            summary["slice_bridge_m"] = float(rep.slice.info["bridge_m"])
        cloud_mod.set_point_attribute(me, nodes.SPACING_ATTR, spacing, 'FLOAT')
        cloud_mod.set_point_attribute(me, nodes.SPARSE_ATTR, sparse, 'BOOLEAN')
        cloud_obj[DENSITY_KEY] = summary
        me.update()
        cloud_obj.update_tag()
        what = {"source": "the source file", "proxy": "the display proxy", "mesh": "the mesh"}[used]
        log.info(f"density {cloud_obj.name} ({what}, {summary['points']:,} points"
                 f"{', spacing of a sample' if summary['sampled'] else ''}): spacing mode "
                 f"{summary['mode_m'] * 100:.2f} cm, median {summary['median_m'] * 100:.2f} cm, "
                 f"mean {summary['mean_m'] * 100:.2f} cm, p75 {summary['p75_m'] * 100:.2f} cm, "
                 f"max {summary['max_m'] * 100:.2f} cm; peak {summary['peak_points_per_m3']:,.0f} points/m³; "
                 f"{summary['sparse_shown']} shown points sparse (> {thr * 100:.2f} cm)"
                 + (f" -> {summary['directory']}" if summary["directory"] else ""))
        return summary

    return Job(f"Density {cloud_obj.name}", compute, apply)


def spacing_rgba(sl) -> np.ndarray:
    """(H, W, 4) sRGB image of a slice's spacing map on its frame: pixels with points
    coloured by spacing / the closing's bridge (green ... red), the final section
    light grey, the rest transparent."""
    from ..core.analysis import charts
    h, w = sl.frame.shape
    out = np.zeros((h, w, 4), np.uint8)
    out[sl.final > 0] = (226, 226, 226, 200)
    has = np.isfinite(sl.spacing_map)
    if has.any():
        t = (sl.spacing_map[has] / sl.bridge_m).astype(np.float32)
        out[has, :3] = charts.colour_ramp(t)
        out[has, 3] = 255
    return out


def _place_spacing_map(plane_obj, cloud_obj, plane, sl):
    name = SPACING_PREFIX + plane_obj.name
    old = bpy.data.objects.get(name)
    image = section_mod.image_from_rgba(name + " (new)", spacing_rgba(sl))
    obj = section_mod.image_object(name + " (new)", plane_obj, cloud_obj, plane, sl.frame, image, 'OVERLAY',
                                   offset=_front_offset(sl.frame.pixel, 2))
    section_mod.swap_in(old, obj, name)
    return obj


def _front_offset(pixel: float, k: int = 1) -> float:
    """How far in front of the cut an overlay sits (no z-fighting with the section)."""
    return k * max(0.001, 0.25 * float(pixel))


# -- evaluation ------------------------------------------------------------------------------------
def mesh_cloud(mesh_obj, cloud_obj, depsgraph=None) -> PointCloud:
    """A mesh object's evaluated vertices and triangles as a core PointCloud in the
    file coordinates of ``cloud_obj`` (its shift and transform)."""
    if mesh_obj is None or mesh_obj.type != 'MESH':
        raise XSectionError("no mesh to evaluate: select a mesh object with faces (or name it)")
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = mesh_obj.evaluated_get(dg)
    me = ev.to_mesh()
    try:
        if len(me.polygons) == 0:
            raise XSectionError(f"mesh '{mesh_obj.name}' has no faces: the evaluation needs a mesh "
                                f"with faces (a surface to cut)")
        me.calc_loop_triangles()
        n = len(me.vertices)
        v = np.empty(n * 3, np.float32)
        me.attributes["position"].data.foreach_get("vector", v)
        tri = np.empty(len(me.loop_triangles) * 3, np.int32)
        me.loop_triangles.foreach_get("vertices", tri)
        mw = coords.matrix_np(ev.matrix_world)
    finally:
        ev.to_mesh_clear()
    world = v.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
    file_xyz = coords.world_to_file(cloud_obj, world)
    shift = coords.shift_of(cloud_obj)
    return PointCloud(xyz=(file_xyz - shift).astype(np.float32), shift=shift,
                      faces=tri.reshape(-1, 3).astype(np.int64), source=f"blender:{mesh_obj.name}")


def evaluation_dir(plane_obj, directory: str = "", log: Optional[Log] = None) -> str:
    """``directory``, else ``evaluation/`` inside the plane's section folder."""
    if directory:
        return abspath(directory)
    return os.path.join(section_mod.output_dir(plane_obj, "", log), "evaluation")


def evaluate(context, plane_obj, mesh_obj, open_mode: str = 'CLOSED', rule: str = 'NONZERO',
             directory: str = "", show_overlay: bool = True, log: Optional[Log] = None, progress=None):
    """Evaluate ``mesh_obj`` on ``plane_obj``'s section (see the module docstring);
    returns the core ``MeshEvaluation``."""
    from ..core.analysis.meshsection import evaluate_mesh, write_evaluation
    log = log or Log()
    say = progress or (lambda f, m="": None)
    cloud_obj = section_mod.plane_cloud(plane_obj)
    if mesh_obj is None:
        raise XSectionError("no mesh to evaluate: choose one (Evaluation > Mesh) or select it")
    if mesh_obj.xsection.role != 'NONE':
        raise XSectionError(f"'{mesh_obj.name}' is an xsection {mesh_obj.xsection.role.lower()}, "
                            f"not a mesh to evaluate")
    open_mode, rule = open_mode.lower(), rule.lower()
    plane = coords.plane_from_object(plane_obj, cloud_obj)
    params = plane_obj.xsection.section.to_params()
    cloud = mesh_cloud(mesh_obj, cloud_obj)
    say(0.1, "sectioning")
    ev = evaluate_mesh(cloud, plane, params, open_mode=open_mode, rule=rule,
                       progress=lambda f, m: say(0.1 + 0.7 * f, m))
    ev.section.source.update({"used": "mesh", "blender_object": mesh_obj.name,
                              "display_points": len(cloud), "points_used": len(cloud)})
    out = evaluation_dir(plane_obj, directory, log)
    files = write_evaluation(ev, out)
    say(0.9, "placing the overlay")
    if show_overlay:
        place_overlay(plane_obj, cloud_obj, ev)
    m = ev.metrics
    plane_obj[EVALUATION_KEY] = {"mesh": mesh_obj.name, "iou": float(m["iou"]), "fp": int(m["fp"]),
                                 "fn": int(m["fn"]), "intersection": int(m["intersection"]),
                                 "precision": float(m["precision"]), "recall": float(m["recall"]),
                                 "open_mode": open_mode, "rule": rule,
                                 "directory": os.path.dirname(files["evaluation.json"])}
    for w in ev.to_dict()["warnings"]:
        log.warning(w)
    p = ev.section.params
    log.info(f"evaluation {mesh_obj.name} on {plane_obj.name}: IoU {m['iou']:.4f} "
             f"(intersection {m['intersection']}, FP {m['fp']}, FN {m['fn']} px; K={p['k']} n={p['depth']} "
             f"t={p['thickness']:g}) -> {os.path.dirname(files['evaluation.json'])}")
    say(1.0, "done")
    return ev


def comparison_dir(plane_obj, directory: str = "", log: Optional[Log] = None) -> str:
    """``directory``, else ``comparison/`` inside the plane's section folder."""
    if directory:
        return abspath(directory)
    return os.path.join(section_mod.output_dir(plane_obj, "", log), "comparison")


def _check_mesh(mesh_obj) -> None:
    if mesh_obj is None:
        raise XSectionError("no mesh to compare with: choose one (Mesh Evaluation > Mesh) or select it")
    if mesh_obj.xsection.role != 'NONE':
        raise XSectionError(f"'{mesh_obj.name}' is an xsection {mesh_obj.xsection.role.lower()}, "
                            f"not a mesh to compare with")


def compare(context, plane_obj, mesh_obj, open_mode: str = 'CLOSED', rule: str = 'NONZERO',
            seen: float = 0.05, directory: str = "", show_overlay: bool = True, log: Optional[Log] = None,
            progress=None):
    """*Compare with Mesh*: the point section of the plane's cloud (its source file at full
    resolution) against the exact cut of any triangle mesh object (an IFC-derived, CAD or
    photogrammetry model in the cloud's coordinates), on one grid
    (``core.analysis.meshsection.evaluate_model``): IoU, FP/FN, the boundary distances
    where the scan saw the model, the files (``write_evaluation``) in ``comparison/`` of
    the section folder, the result on the plane (``plane["xsection_comparison"]``) and
    the overlay at the cut (*Comparison <plane>*).  Returns the core ``MeshEvaluation``."""
    from ..core.analysis.meshsection import evaluate_model, write_evaluation
    log = log or Log()
    say = progress or (lambda f, m="": None)
    cloud_obj = section_mod.plane_cloud(plane_obj)
    _check_mesh(mesh_obj)
    plane = coords.plane_from_object(plane_obj, cloud_obj)
    params = plane_obj.xsection.section.to_params()
    model = mesh_cloud(mesh_obj, cloud_obj)
    src = section_mod.source_for(cloud_obj, log)
    say(0.05, "sectioning")
    ev = evaluate_model(src, model, plane, params, open_mode=open_mode.lower(), rule=rule.lower(),
                        seen_m=float(seen), progress=lambda f, m: say(0.05 + 0.75 * f, m))
    ev.section.source.update(section_mod.describe_source(cloud_obj, src))
    ev.model["blender_object"] = mesh_obj.name
    out = comparison_dir(plane_obj, directory, log)
    files = write_evaluation(ev, out)
    say(0.9, "placing the overlay")
    if show_overlay:
        place_overlay(plane_obj, cloud_obj, ev, COMPARISON_PREFIX)
    m = ev.metrics
    bd = ev.boundary.to_dict()
    seen_d = bd["seen"]
    plane_obj[COMPARISON_KEY] = {
        "mesh": mesh_obj.name, "iou": float(m["iou"]), "fp": int(m["fp"]), "fn": int(m["fn"]),
        "intersection": int(m["intersection"]), "precision": float(m["precision"]),
        "recall": float(m["recall"]), "seen_share": float(bd["seen_share"]),
        "seen_pixels": int(seen_d["pixels"]), "median_m": float(seen_d.get("median_m", float("nan"))),
        "p95_m": float(seen_d.get("p95_m", float("nan"))), "within_5cm": float(seen_d.get("within_5cm", 0.0)),
        "open_mode": open_mode.lower(), "rule": rule.lower(), "directory": os.path.dirname(files["evaluation.json"])}
    for w in ev.to_dict()["warnings"]:
        log.warning(w)
    where = (f"boundary where the scan saw the mesh ({100 * bd['seen_share']:.0f}% of it): median "
             f"{seen_d['median_m'] * 100:.1f} cm, p95 {seen_d['p95_m'] * 100:.1f} cm, "
             f"{100 * seen_d['within_5cm']:.0f}% within 5 cm" if seen_d["pixels"] else
             "the scan saw none of the mesh's boundary")
    log.info(f"comparison {cloud_obj.name} / {mesh_obj.name} on {plane_obj.name}: IoU {m['iou']:.4f} "
             f"(FP {m['fp']}, FN {m['fn']} px); {where} -> {os.path.dirname(files['evaluation.json'])}")
    say(1.0, "done")
    return ev


def overlay_rgba(ev) -> np.ndarray:
    """The Figure 7 overlay (green both, red point-only, blue mesh-only) with the
    pixels in neither transparent."""
    rgb = ev.overlay()
    alpha = ((ev.mask > 0) | (ev.reference > 0)).astype(np.uint8) * 255
    return np.dstack([rgb, alpha])


def place_overlay(plane_obj, cloud_obj, ev, prefix: str = OVERLAY_PREFIX):
    """The overlay as an image quad on the evaluation's frame, just in front of the cut."""
    name = prefix + plane_obj.name
    old = bpy.data.objects.get(name)
    image = section_mod.image_from_rgba(name + " (new)", overlay_rgba(ev))
    f = ev.section.frame
    obj = section_mod.image_object(name + " (new)", plane_obj, cloud_obj, ev.section.plane, f, image,
                                   'OVERLAY', offset=_front_offset(f.pixel))
    section_mod.swap_in(old, obj, name)
    return obj
