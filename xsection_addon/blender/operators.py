"""Operators: gather settings, call :mod:`.scene`, report.  Nothing else.

Every operator is undoable (``{'REGISTER', 'UNDO'}``), runs its work inside
:func:`~.util.transaction` (a failure removes whatever it created), turns
:class:`~xsection_addon.core.errors.XSectionError` into one ``ERROR``
report and ``{'CANCELLED'}``, and replays the scene code's log as reports.
Optional settings left unset fall back to the plane's / scene's property
groups (``self.properties.is_property_set``).
"""

import os

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, StringProperty)
from bpy.types import Operator, OperatorFileListElement
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.errors import XSectionError
from ..core.io.readers import supported_extensions
from ..core.section.plane import parse_vector
from . import analysis
from . import drawings as draw_mod
from . import render as render_mod
from . import scene as xscene
from . import section as section_mod
from .props import (DISPLAY_MODES, DXF_COORDS, FRAME_MODES, LANDSCAPE, MESH_RULES, METHODS, OPEN_MODES,
                    PAPERS, SERIES_PLACE, SHADES, SPARSE_RULES)
from .extent import PLAN_HEIGHT
from .util import Cancelled, Log, Progress, logger, transaction

VIEW_ITEMS = (('TOP', "Top", "plan: the plane z = c, looking down (preset: 1.2 m above the floor)"),
              ('FRONT', "Front", "the plane y = c, looking along -Y (preset: through the robust centre)"),
              ('SIDE', "Side", "the plane x = c, looking along -X (preset: through the robust centre)"))
PLANE_SPACES = (('SCENE', "Scene", "the scene's axes plus the cloud's global shift: the file's own "
                 "coordinates until the cloud is oriented or moved, the oriented frame after Auto Orient"),
                ('FILE', "File", "the point file's own axes, also after Auto Orient (then the plane is tilted "
                 "or turned in the scene)"))


def extensions_glob() -> str:
    return ";".join(f"*.{e}" for e in supported_extensions())


def refresh_formats() -> None:
    """The import filter from the core readers as they are at registration (a reader
    added later plugs in, as for the file handler)."""
    XSECTION_OT_import_cloud.__annotations__["filter_glob"] = StringProperty(
        default=extensions_glob(), options={'HIDDEN'})


def can_run_modal(context) -> bool:
    """A window to run in (a modal operator needs one; headless runs do the work at once)."""
    return (not bpy.app.background and getattr(context, "window", None) is not None
            and getattr(context, "window_manager", None) is not None)


def _status(context, text) -> None:
    ws = getattr(context, "workspace", None)
    if ws is not None:
        try:
            ws.status_text_set(text)
        except (AttributeError, RuntimeError, TypeError):  # pragma: no cover - no status bar
            pass


class _XSOperator:
    """Shared execute(): transaction, progress, error reports, log replay.

    Long operators define :meth:`job` (a :class:`~.util.Job`) instead of :meth:`run`:
    called from a script (``execute``) the job runs at once; invoked from the UI it runs
    modally (:meth:`invoke`): the compute part in a worker thread, a progress bar and a
    status line ("… 40 % — Esc to cancel") driven by a timer, Esc cancelling it, and the
    apply part on the main thread at the end, so a cancelled job changes nothing.
    """

    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, log: Log, progress) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    job = None     # long operators: def job(self, context, log) -> Job
    _job = _timer = _log = None

    def option(self, name, fallback):
        return getattr(self, name) if self.properties.is_property_set(name) else fallback

    def _fail(self, log, exc):
        log.replay(self)
        if isinstance(exc, XSectionError):
            self.report({'ERROR'}, str(exc))
        else:                    # a bug: one line for the user, the traceback in the log
            logger.error("xsection: %s failed", self.bl_idname, exc_info=exc)
            self.report({'ERROR'}, f"{self.bl_label} failed: {type(exc).__name__}: "
                                   f"{' '.join(str(exc).split())}")
        return {'CANCELLED'}

    def execute(self, context):
        log = Log()
        try:
            with Progress(context) as bar, transaction():
                if self.job is not None:
                    job = self.job(context, log)
                    job.listener = bar
                    job.run()
                else:
                    self.run(context, log, bar)
        except Exception as exc:
            return self._fail(log, exc)
        log.replay(self)
        return {'FINISHED'}

    def invoke(self, context, event):
        if self.job is None or not can_run_modal(context):
            return self.execute(context)
        return self.start_modal(context)

    def start_modal(self, context):
        """Prepare the job here, run its compute part in a thread, poll it from a timer."""
        self._log = log = Log()
        try:
            with transaction():
                job = self.job(context, log)
        except Exception as exc:
            return self._fail(log, exc)
        if not job.threaded:             # needs bpy throughout: at once, with its progress bar
            try:
                with Progress(context) as bar, transaction():
                    job.listener = bar
                    job.run()
            except Exception as exc:
                return self._fail(log, exc)
            log.replay(self)
            return {'FINISHED'}
        self._job = job
        job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 1000)
        _status(context, f"{job.label}: starting — Esc to cancel")
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS' and not job.done:
            job.cancel()
            _status(context, f"{job.label}: cancelling…")
            return {'RUNNING_MODAL'}
        if event.type == 'TIMER':
            if job.done:
                return self._end_modal(context)
            context.window_manager.progress_update(int(1000 * job.fraction))
            if not job.cancelled:
                _status(context, f"{job.label}: {job.message or 'working'} {100 * job.fraction:.0f} % "
                                 f"— Esc to cancel")
        return {'PASS_THROUGH'}

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        _status(context, None)
        log = self._log
        try:
            with transaction():
                self._job.finish()
        except Cancelled:
            log.replay(self)
            self.report({'WARNING'}, f"{self._job.label} cancelled: nothing was changed")
            return {'CANCELLED'}
        except Exception as exc:
            return self._fail(log, exc)
        log.replay(self)
        return {'FINISHED'}


#: the options of operators that only write files: no undo step
FILE_ONLY = {'REGISTER'}


class XSECTION_OT_import_cloud(_XSOperator, Operator, ImportHelper):
    """Import a point cloud (PLY, OBJ, LAS/LAZ/COPC, E57, PTS/XYZ/TXT/CSV, .xsidx) as a vertex mesh drawn as points"""

    bl_idname = "xsection.import_cloud"
    bl_label = "Import Point Cloud"

    filter_glob: StringProperty(default=extensions_glob(), options={'HIDDEN'})
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    files: CollectionProperty(type=OperatorFileListElement, options={'HIDDEN', 'SKIP_SAVE'})
    point_radius: FloatProperty(name="Point Radius", default=0.0, min=0.0, precision=4, unit='LENGTH',
                                description="Display radius of the points (0: from the point spacing)")
    display_ratio: FloatProperty(name="Display Ratio", default=1.0, min=0.0, max=1.0, subtype='FACTOR',
                                 description="Share of the points drawn")
    auto_orient: BoolProperty(name="Auto Orient", default=False,
                              description="Level the ground and square the walls to X/Y (object transform)")
    translate_to_origin: BoolProperty(name="Move to Origin", default=False,
                                      description="With Auto Orient: put the ground centre at the origin")
    max_points: IntProperty(
        name="Max Display Points", default=xscene.MAX_DISPLAY_POINTS, min=0,
        description="A file with more points comes in as a random display proxy of this many "
                    "(sections still use the file at full resolution); 0 = no limit")
    proxy_seed: IntProperty(name="Proxy Seed", default=0, min=0,
                            description="Random seed of the display proxy's subsample")

    modal_run: BoolProperty(options={'HIDDEN', 'SKIP_SAVE'},
                            description="Set by invoke: run modally once the file browser returns")

    def invoke(self, context, event):
        self.modal_run = can_run_modal(context)
        return ImportHelper.invoke_popup(self, context)

    def execute(self, context):
        if self.modal_run and can_run_modal(context):       # from the file browser or a drop
            return self.start_modal(context)
        return _XSOperator.execute(self, context)

    def paths(self):
        if self.files and self.directory and any(f.name for f in self.files):
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath]

    def job(self, context, log):
        paths = self.paths()
        if not paths or not paths[0]:
            raise XSectionError("no file given to import")
        return xscene.import_job(context, paths, radius=self.point_radius, display_ratio=self.display_ratio,
                                 auto_orient=self.auto_orient, translate_to_origin=self.translate_to_origin,
                                 log=log, max_points=self.max_points, seed=self.proxy_seed)


class XSECTION_OT_add_section_plane(_XSOperator, Operator):
    """Add a section plane (local +Z = normal) to a point cloud"""

    bl_idname = "xsection.add_section_plane"
    bl_label = "Add Section Plane"

    axis: EnumProperty(name="Axis", items=VIEW_ITEMS + (
        ('CUSTOM', "Custom", "origin and normal (file coordinates)"),), default='TOP')
    plane: StringProperty(
        name="Plane", default="",
        description="As the CLI's --plane: z=1.0, y=-2.5, x=3 (float64, in Space; empty: the Axis "
                    "preset where the data is)")
    space: EnumProperty(name="Space", items=PLANE_SPACES, default='SCENE',
                        description="How Plane, Origin and Normal are read")
    height: FloatProperty(name="Plan Height", default=PLAN_HEIGHT, unit='LENGTH',
                          description="Top preset: the plan's height above the detected floor")
    origin: StringProperty(name="Origin", default="",
                           description="Custom plane: X,Y,Z in Space (default: the cloud's robust centre)")
    normal: StringProperty(name="Normal", default="", description="Custom plane: NX,NY,NZ (towards the viewer)")
    up: StringProperty(name="Up", default="", description="Custom plane: image up UX,UY,UZ (optional)")
    cloud: StringProperty(name="Cloud", default="", description="Cloud object (default: the active one)")
    plane_name: StringProperty(name="Name", default="", description="Name of the plane object")

    def run(self, context, log, progress):
        cloud_obj = xscene.find_cloud(context, self.cloud)
        kw = dict(space=self.space, name=self.plane_name, log=log)
        if self.plane.strip():
            xscene.add_section_plane(context, cloud_obj, spec=self.plane, **kw)
            return
        if self.axis == 'CUSTOM':
            if not self.normal:
                raise XSectionError("a custom plane needs a normal (NX,NY,NZ)")
            origin = parse_vector(self.origin, "origin") if self.origin else None
            up = parse_vector(self.up, "up") if self.up else None
            xscene.add_section_plane(context, cloud_obj, 'CUSTOM', origin=origin,
                                     normal=parse_vector(self.normal, "normal"), up=up, **kw)
            return
        xscene.add_section_plane(context, cloud_obj, self.axis, height=self.height, **kw)


class XSECTION_OT_section(_XSOperator, Operator):
    """Cut a filled section with the plane's settings, write its files and place it at the cut"""

    bl_idname = "xsection.section"
    bl_label = "Section"

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    method: EnumProperty(name="Raster", items=METHODS, default='CORE',
                         description="How the raw raster is made (default: the plane's setting)")
    directory: StringProperty(name="Output Folder", subtype='DIR_PATH', default="",
                              description="Section folder (default: the plane's setting, or "
                                          "'<plane>' in the output root: 'xsection' next to the .blend, "
                                          "~/xsection or $XSECTION_OUTPUT while it is unsaved)")
    pack: BoolProperty(name="Pack Image", default=False,
                       description="Pack the section image into the .blend (default: the plane's setting)")
    show_cut: BoolProperty(name="Show Cut Model", default=True,
                           description="Show only the points behind the plane afterwards")
    stages: BoolProperty(name="Stage Images", default=True, description="Also write stage_*.png")

    def job(self, context, log):
        plane_obj = xscene.find_plane(context, self.plane)
        s = plane_obj.xsection.section
        return section_mod.section_job(context, plane_obj, method=self.option("method", s.method),
                                       directory=self.directory, pack=self.option("pack", s.pack_image),
                                       show_cut=self.option("show_cut", s.show_cut), stages=self.stages, log=log)


class XSECTION_OT_render(_XSOperator, Operator):
    """Render the cut model with its section (orthographic drawing or perspective context)"""

    bl_idname = "xsection.render"
    bl_label = "Render Section"
    bl_options = FILE_ONLY          # writes files only: no undo step

    filepath: StringProperty(name="File", subtype='FILE_PATH', default="",
                             description="PNG to write (default: the scene's Render File)")
    view: EnumProperty(name="View", default='ORTHO', items=(
        ('ORTHO', "Orthographic", "the drawing"), ('PERSPECTIVE', "Perspective", "the context")))
    engine: EnumProperty(name="Engine", default='WORKBENCH', items=(
        ('WORKBENCH', "Workbench", ""), ('CYCLES', "Cycles", "")))
    resolution: IntProperty(name="Resolution", default=1600, min=64, max=16384)
    samples: IntProperty(name="Samples", default=32, min=1, description="Cycles samples")
    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    backdrop: BoolProperty(name="Elevation Backdrop", default=False,
                           description="Orthographic view: the elevation behind the cut as an image just "
                                       "behind the section (default: the scene's setting)")

    _session = None
    _handlers = ()

    def _args(self, context):
        ps = context.scene.xsection
        plane_obj = xscene.find_plane(context, self.plane)
        path = self.filepath or ps.render_path or "//xsection_render.png"
        return (context, plane_obj, path, self.option("view", ps.render_view), self.option("engine", ps.render_engine),
                self.option("resolution", ps.render_resolution), self.samples)

    def run(self, context, log, progress):
        render_mod.render_section(*self._args(context), log=log,
                                  backdrop=self.option("backdrop", context.scene.xsection.render_backdrop))

    def invoke(self, context, event):
        """From the UI: Blender's own render job (its window, progress and Esc), the scene put
        back when it completes or is cancelled."""
        if not can_run_modal(context):
            return self.execute(context)
        self._log = log = Log()
        try:
            with transaction():
                self._session = render_mod.begin_render(
                    *self._args(context), log=log,
                    backdrop=self.option("backdrop", context.scene.xsection.render_backdrop))
        except Exception as exc:
            return self._fail(log, exc)
        self._state = []
        done = lambda *a: self._state.append("done")          # noqa: E731
        cancelled = lambda *a: self._state.append("cancelled")  # noqa: E731
        self._handlers = ((bpy.app.handlers.render_complete, done), (bpy.app.handlers.render_cancel, cancelled))
        for lst, fn in self._handlers:
            lst.append(fn)
        if 'RUNNING_MODAL' not in bpy.ops.render.render('INVOKE_DEFAULT', write_still=True):
            self._unhook()
            self._session.end()
            return self._fail(log, XSectionError("the render could not start"))
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _unhook(self):
        for lst, fn in self._handlers:
            if fn in lst:
                lst.remove(fn)
        self._handlers = ()

    def modal(self, context, event):
        if event.type != 'TIMER' or not self._state or bpy.app.is_job_running('RENDER'):
            return {'PASS_THROUGH'}
        context.window_manager.event_timer_remove(self._timer)
        self._unhook()
        self._session.end()
        log = self._log
        if self._state[-1] == "cancelled":
            log.replay(self)
            self.report({'WARNING'}, "render cancelled: nothing was written")
            return {'CANCELLED'}
        try:
            self._session.check(log)
        except Exception as exc:
            return self._fail(log, exc)
        log.replay(self)
        return {'FINISHED'}


class XSECTION_OT_auto_orient(_XSOperator, Operator):
    """Level the ground and square the walls to X/Y by the cloud's transform (not its data)"""

    bl_idname = "xsection.auto_orient"
    bl_label = "Auto Orient"

    level: BoolProperty(name="Level", default=True, description="Make the ground horizontal")
    plumb: BoolProperty(name="Plumb Walls", default=True,
                        description="Refine the level so walls stand vertical (a site on a slope)")
    align_walls: BoolProperty(name="Align Walls", default=True, description="Turn the walls onto X/Y")
    translate_to_origin: BoolProperty(name="Move to Origin", default=False,
                                      description="Put the ground centre at the world origin")
    cloud: StringProperty(name="Cloud", default="")

    def run(self, context, log, progress):
        cloud_obj = xscene.find_cloud(context, self.cloud)
        xscene.auto_orient_object(cloud_obj, self.level, self.align_walls, self.translate_to_origin, log,
                                  plumb=self.plumb)


class XSECTION_OT_view_preset(_XSOperator, Operator):
    """Put the section plane and its camera on an axis view (top / front / side)"""

    bl_idname = "xsection.view_preset"
    bl_label = "Section View"

    view: EnumProperty(name="View", items=VIEW_ITEMS, default='TOP')
    height: FloatProperty(name="Plan Height", default=PLAN_HEIGHT, unit='LENGTH',
                          description="Top, for a new cut: the plan's height above the detected floor")

    def run(self, context, log, progress):
        xscene.view_preset(context, self.view, log=log, height=self.height)


class XSECTION_OT_step_plane(_XSOperator, Operator):
    """Move the section plane one step along its normal"""

    bl_idname = "xsection.step_plane"
    bl_label = "Step Section Plane"

    direction: EnumProperty(name="Direction", default='FORWARD', items=(
        ('FORWARD', "Forward", "along +n, towards the viewer"), ('BACK', "Back", "along -n")))
    distance: FloatProperty(name="Distance", default=0.0, min=0.0, unit='LENGTH',
                            description="Step length (0: the plane's Step setting)")
    plane: StringProperty(name="Plane", default="")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        xscene.step_plane(plane_obj, 1 if self.direction == 'FORWARD' else -1, self.distance)


class XSECTION_OT_display_mode(_XSOperator, Operator):
    """Preview: all points, the slab highlighted (key 1) or only the points behind the plane (key 2)"""

    bl_idname = "xsection.display_mode"
    bl_label = "Section Display"

    mode: EnumProperty(name="Mode", items=DISPLAY_MODES, default='SLAB')
    cloud: StringProperty(name="Cloud", default="")

    def run(self, context, log, progress):
        cloud_obj = xscene.find_cloud(context, self.cloud)
        plane_obj = None
        act = context.active_object
        if act is not None and act.xsection.role == 'PLANE' and act.xsection.section.cloud == cloud_obj:
            plane_obj = act
        xscene.set_display(cloud_obj, self.mode, plane_obj)


class XSECTION_OT_fit_camera(_XSOperator, Operator):
    """Fit the plane's orthographic section camera to the cloud and make it the scene camera"""

    bl_idname = "xsection.fit_camera"
    bl_label = "Fit Section Camera"

    plane: StringProperty(name="Plane", default="")
    set_scene_camera: BoolProperty(name="Scene Camera", default=True,
                                   description="Make it the scene camera and use its resolution")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        xscene.fit_camera(context, plane_obj, self.set_scene_camera)


# -- density and evaluation ---------------------------------------------------------------------
class XSECTION_OT_density(_XSOperator, Operator):
    """Point spacing statistics and peak density of the cloud; mark the sparse points (spacing above 75 % of the maximum)"""

    bl_idname = "xsection.density"
    bl_label = "Density"

    cloud: StringProperty(name="Cloud", default="", description="Cloud object (default: the active one)")
    fraction: FloatProperty(name="Sparse Fraction", default=0.75, min=0.01, max=1.0, subtype='FACTOR',
                            description="Sparse: spacing above this share of the maximum "
                                        "(default: the cloud's setting)")
    rule: EnumProperty(name="Maximum", items=SPARSE_RULES, default='ROBUST',
                       description="Which maximum (default: the cloud's setting)")
    sample: IntProperty(name="Sample", default=0, min=0,
                        description="Spacing statistics of a random sample of this many points "
                                    "(0: every point up to 3 M, 1 M above)")
    use_source: BoolProperty(name="Use Source File", default=True,
                             description="A display proxy is measured against its full-resolution file")
    directory: StringProperty(name="Output Folder", subtype='DIR_PATH', default="",
                              description="Also write density.json, the histogram and sparse_points.ply here")
    slice_map: BoolProperty(name="Slice Spacing Map", default=False,
                            description="Also map the spacing of the section plane's slab, as an image at the cut")
    plane: StringProperty(name="Plane", default="",
                          description="Section plane of the slice map (default: the cloud's preview plane)")

    def job(self, context, log):
        cloud_obj = xscene.find_cloud(context, self.cloud)
        c = cloud_obj.xsection.cloud
        plane_obj = None
        if self.slice_map:
            plane_obj = (xscene.find_plane(context, self.plane) if self.plane
                         else c.plane or xscene.find_plane(context))
        return analysis.density_job(context, cloud_obj, fraction=self.option("fraction", c.density_fraction),
                                    rule=self.option("rule", c.density_rule), sample=self.sample,
                                    use_source=self.use_source, directory=self.directory, slice_plane=plane_obj,
                                    log=log)


class _MeshSectionOptions:
    """The options of an exact mesh section, shared by the evaluation operators."""

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    open_mode: EnumProperty(name="Open Borders", items=OPEN_MODES, default='CLOSED',
                            description="Open borders of the mesh section (default: the plane's setting)")
    mesh_rule: EnumProperty(name="Fill Rule", items=MESH_RULES, default='NONZERO',
                            description="Polygon fill rule of the mesh section (default: the plane's setting)")
    show_overlay: BoolProperty(name="Show Overlay", default=True,
                               description="Show the overlay (green both, red point-only, blue mesh-only) at the cut")


class XSECTION_OT_evaluate(_MeshSectionOptions, _XSOperator, Operator):
    """Evaluate a mesh: the point section of its vertices against the exact section of its faces (IoU, FP, FN)"""

    bl_idname = "xsection.evaluate"
    bl_label = "Evaluate Mesh"

    mesh: StringProperty(name="Mesh", default="",
                         description="Mesh object with faces (default: the plane's Evaluation Mesh, "
                                     "else the selected mesh)")
    directory: StringProperty(name="Output Folder", subtype='DIR_PATH', default="",
                              description="Evaluation files (default: 'evaluation' in the plane's section folder)")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        d = plane_obj.xsection.drawing
        mesh_obj = _mesh_option(context, self.mesh, d)
        analysis.evaluate(context, plane_obj, mesh_obj, self.option("open_mode", d.eval_open),
                          self.option("mesh_rule", d.eval_rule), self.directory, self.show_overlay,
                          log=log, progress=progress)


class XSECTION_OT_compare_mesh(_MeshSectionOptions, _XSOperator, Operator):
    """Compare the cloud's point section with the exact section of a mesh model (IFC, CAD, photogrammetry) on the same grid: IoU, FP/FN, boundary distances where the scan saw the model"""

    bl_idname = "xsection.compare_mesh"
    bl_label = "Compare with Mesh"

    mesh: StringProperty(name="Mesh", default="",
                         description="Mesh object with faces, in the cloud's coordinates (default: the plane's "
                                     "Mesh, else the selected mesh)")
    seen: FloatProperty(name="Seen Within", default=0.05, min=0.0, unit='LENGTH',
                        description="A mesh boundary pixel counts as seen by the scan when slab points lie within "
                                    "this distance (default: the plane's setting)")
    directory: StringProperty(name="Output Folder", subtype='DIR_PATH', default="",
                              description="Comparison files (default: 'comparison' in the plane's section folder)")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        d = plane_obj.xsection.drawing
        analysis.compare(context, plane_obj, _mesh_option(context, self.mesh, d),
                         self.option("open_mode", d.eval_open), self.option("mesh_rule", d.eval_rule),
                         self.option("seen", d.compare_seen), self.directory, self.show_overlay,
                         log=log, progress=progress)


def _mesh_option(context, name, d):
    if name:
        mesh_obj = bpy.data.objects.get(name)
        if mesh_obj is None:
            raise XSectionError(f"no object named '{name}'")
        return mesh_obj
    return d.eval_mesh or _selected_mesh(context)


def _selected_mesh(context):
    act = context.active_object
    cands = ([act] if act is not None else []) + list(getattr(context, "selected_objects", []) or [])
    for ob in cands:
        if ob is not None and ob.type == 'MESH' and ob.xsection.role == 'NONE':
            return ob
    return None


# -- drawings -----------------------------------------------------------------------------------
class _DrawingOptions:
    """Settings shared by the drawing operators; unset ones come from the plane's drawing settings."""

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    scale: IntProperty(name="Scale 1:", default=100, min=1, max=100000,
                       description="Drawing scale 1:N (default: the plane's setting)")
    tolerance_px: FloatProperty(name="Tolerance (px)", default=0.5, min=0.0,
                                description="Outline simplification in pixels; 0 = the exact staircase")
    backdrop: BoolProperty(name="Backdrop", default=True,
                           description="Draw the elevation behind the cut (made when missing)")
    depth_limit: FloatProperty(name="Depth Limit", default=10.0, min=0.01, unit='LENGTH',
                               description="Backdrop: points up to this far behind the plane")
    shade: EnumProperty(name="Shading", items=SHADES, default='DEPTH')
    clutter: BoolProperty(name="Clutter", default=True,
                          description="Draw the clutter class (clutter and what lies beyond the cut) light grey "
                                      "under the poché (default: the plane's Show Clutter)")

    def plane_obj(self, context):
        return xscene.find_plane(context, self.plane)

    def show_clutter(self, plane_obj) -> bool:
        return bool(self.option("clutter", plane_obj.xsection.section.show_clutter))

    def settings(self, plane_obj):
        d = plane_obj.xsection.drawing
        spec = draw_mod.backdrop_spec(plane_obj, self.option("depth_limit", d.backdrop_depth),
                                      self.option("shade", d.backdrop_shade))
        return (self.option("scale", d.scale), self.option("tolerance_px", d.tolerance_px),
                self.option("backdrop", d.use_backdrop), spec)


class XSECTION_OT_section_curve(_XSOperator, Operator):
    """The current section's outline as a filled 2-D curve at the cut (holes as holes)"""

    bl_idname = "xsection.section_curve"
    bl_label = "Section Curve"

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    tolerance_px: FloatProperty(name="Tolerance (px)", default=0.5, min=0.0,
                                description="Outline simplification in pixels; 0 = the exact staircase "
                                            "(default: the plane's setting)")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        draw_mod.section_curve(context, plane_obj,
                               self.option("tolerance_px", plane_obj.xsection.drawing.tolerance_px), log=log)


class XSECTION_OT_export_svg(_DrawingOptions, _XSOperator, Operator, ExportHelper):
    """Export the current section as a true-scale SVG (1 unit = 1 mm on paper)"""

    bl_idname = "xsection.export_svg"
    bl_label = "Export SVG"
    bl_options = FILE_ONLY          # writes files only: no undo step

    filename_ext = ".svg"
    filter_glob: StringProperty(default="*.svg", options={'HIDDEN'})

    def run(self, context, log, progress):
        plane_obj = self.plane_obj(context)
        scale, tol, bd, spec = self.settings(plane_obj)
        draw_mod.export_svg(context, plane_obj, self.filepath, scale, tol, bd, spec, log=log,
                            clutter=self.show_clutter(plane_obj))


class XSECTION_OT_export_dxf(_DrawingOptions, _XSOperator, Operator, ExportHelper):
    """Export the current section as DXF in metres (hatch, outline, backdrop image, caption)"""

    bl_idname = "xsection.export_dxf"
    bl_label = "Export DXF"
    bl_options = FILE_ONLY          # writes files only: no undo step

    filename_ext = ".dxf"
    filter_glob: StringProperty(default="*.dxf", options={'HIDDEN'})
    dxf_coords: EnumProperty(name="Coordinates", items=DXF_COORDS, default='BOTH',
                             description="DXF coordinates (default: the plane's setting)")

    def run(self, context, log, progress):
        plane_obj = self.plane_obj(context)
        scale, tol, bd, spec = self.settings(plane_obj)
        draw_mod.export_dxf(context, plane_obj, self.filepath, scale, tol,
                            self.option("dxf_coords", plane_obj.xsection.drawing.dxf_coords), bd, spec, log=log,
                            clutter=self.show_clutter(plane_obj))


class XSECTION_OT_export_sheet(_DrawingOptions, _XSOperator, Operator, ExportHelper):
    """Export a PDF and/or PNG drawing sheet of the current section"""

    bl_idname = "xsection.export_sheet"
    bl_label = "Export Sheet"
    bl_options = FILE_ONLY          # writes files only: no undo step

    filename_ext = ".pdf"
    filter_glob: StringProperty(default="*.pdf;*.png", options={'HIDDEN'})
    paper: EnumProperty(name="Paper", items=PAPERS, default='A3')
    landscape: BoolProperty(name="Landscape", default=True,
                            description="Landscape (on) or portrait (off); default: the plane's Orientation, "
                                        "Auto: whichever holds the drawing larger")
    fit_scale: BoolProperty(name="Fit Scale", default=True,
                            description="The largest standard scale at which the drawing fits the paper "
                                        "(default: the plane's setting, on; a Scale given here wins)")
    dpi: IntProperty(name="DPI", default=200, min=50, max=1200)
    title: StringProperty(name="Title", default="")
    grid: BoolProperty(name="Grid", default=True)
    write_pdf: BoolProperty(name="PDF", default=True, description="Write <file>.pdf")
    write_png: BoolProperty(name="PNG", default=True, description="Write <file>.png beside the PDF")

    def run(self, context, log, progress):
        plane_obj = self.plane_obj(context)
        d = plane_obj.xsection.drawing
        scale, tol, bd, spec = self.settings(plane_obj)
        # an explicit Scale wins over fitting; else the plane's Fit Scale (on by default)
        fit = False if self.properties.is_property_set("scale") else self.option("fit_scale", d.fit_scale)
        draw_mod.export_sheet(context, plane_obj, self.filepath, scale, fit,
                              self.option("paper", d.paper), self.option("landscape", LANDSCAPE[d.orientation]),
                              self.option("dpi", d.dpi), self.option("title", d.title),
                              self.option("grid", d.grid), bd, self.write_pdf, self.write_png, tol, spec, log=log,
                              clutter=self.show_clutter(plane_obj))


class XSECTION_OT_backdrop(_XSOperator, Operator):
    """The elevation behind the cut, on the section's grid: backdrop.png and an image just behind the section"""

    bl_idname = "xsection.backdrop"
    bl_label = "Elevation Backdrop"

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    depth_limit: FloatProperty(name="Depth Limit", default=10.0, min=0.01, unit='LENGTH',
                               description="Points up to this far behind the plane (default: the plane's setting)")
    shade: EnumProperty(name="Shading", items=SHADES, default='DEPTH')
    fade: FloatProperty(name="Fade", default=0.4, min=0.0, max=1.0, subtype='FACTOR')
    gap_fill: IntProperty(name="Gap Fill", default=1, min=0, max=5)

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        d = plane_obj.xsection.drawing
        spec = draw_mod.backdrop_spec(plane_obj, self.option("depth_limit", d.backdrop_depth),
                                      self.option("shade", d.backdrop_shade), self.option("fade", d.backdrop_fade),
                                      self.option("gap_fill", d.backdrop_gap_fill))
        draw_mod.place_backdrop(context, plane_obj, spec, log=log, progress=progress)


class XSECTION_OT_series(_XSOperator, Operator):
    """Many parallel sections along the plane's normal from one pass over the cloud"""

    bl_idname = "xsection.series"
    bl_label = "Section Series"

    plane: StringProperty(name="Plane", default="", description="Base section plane (default: the active one)")
    start: FloatProperty(name="From", default=-1.0, unit='LENGTH',
                         description="First offset along the normal (default: the plane's setting)")
    stop: FloatProperty(name="To", default=1.0, unit='LENGTH', description="Last offset along the normal")
    step: FloatProperty(name="Step", default=0.5, min=0.001, unit='LENGTH')
    frame_mode: EnumProperty(name="Frame", items=FRAME_MODES, default='COMMON')
    place: EnumProperty(name="Result", items=SERIES_PLACE, default='SCENE')
    backdrop: BoolProperty(name="Backdrops", default=False, description="A backdrop behind every cut")
    directory: StringProperty(name="Series Folder", subtype='DIR_PATH', default="",
                              description="Default: the plane's setting, else '<section folder>_series'")
    stages: BoolProperty(name="Stage Images", default=False, description="Also write stage_*.png")

    def job(self, context, log):
        plane_obj = xscene.find_plane(context, self.plane)
        d = plane_obj.xsection.drawing
        return draw_mod.series_job(context, plane_obj, self.option("start", d.series_start),
                                   self.option("stop", d.series_stop), self.option("step", d.series_step),
                                   self.option("frame_mode", d.series_frame), self.option("place", d.series_place),
                                   self.option("backdrop", d.series_backdrop), self.directory, self.stages, log=log)


classes = (
    XSECTION_OT_import_cloud,
    XSECTION_OT_add_section_plane,
    XSECTION_OT_section,
    XSECTION_OT_render,
    XSECTION_OT_auto_orient,
    XSECTION_OT_view_preset,
    XSECTION_OT_step_plane,
    XSECTION_OT_display_mode,
    XSECTION_OT_fit_camera,
    XSECTION_OT_density,
    XSECTION_OT_evaluate,
    XSECTION_OT_compare_mesh,
    XSECTION_OT_section_curve,
    XSECTION_OT_export_svg,
    XSECTION_OT_export_dxf,
    XSECTION_OT_export_sheet,
    XSECTION_OT_backdrop,
    XSECTION_OT_series,
)
