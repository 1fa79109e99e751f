"""Operators: gather settings, call :mod:`.scene`, report.  Nothing else.

Every operator is undoable (``{'REGISTER', 'UNDO'}``), runs its work inside
:func:`~.util.transaction` (a failure removes whatever it created), turns
:class:`~xsection_addon.core.errors.XSectionError` into one ``ERROR``
report and ``{'CANCELLED'}``, and replays the scene code's log as reports.
Optional settings left unset fall back to the plane's / scene's property
groups (``self.properties.is_property_set``).
"""

import os

from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, StringProperty)
from bpy.types import Operator, OperatorFileListElement
from bpy_extras.io_utils import ImportHelper

from ..core.errors import XSectionError
from ..core.plane import parse_vector
from ..core.readers import supported_extensions
from . import render as render_mod
from . import scene as xscene
from . import section as section_mod
from .props import DISPLAY_MODES, METHODS
from .util import Log, Progress, logger, transaction

VIEW_ITEMS = (('TOP', "Top", "plan: the plane z = c, looking down"),
              ('FRONT', "Front", "the plane y = c, looking along -Y"),
              ('SIDE', "Side", "the plane x = c, looking along -X"))


def extensions_glob() -> str:
    return ";".join(f"*.{e}" for e in supported_extensions())


class _XSOperator:
    """Shared execute(): transaction, progress, error reports, log replay."""

    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, log: Log, progress) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def option(self, name, fallback):
        return getattr(self, name) if self.properties.is_property_set(name) else fallback

    def execute(self, context):
        log = Log()
        try:
            with Progress(context) as bar, transaction():
                self.run(context, log, bar)
        except XSectionError as exc:
            log.replay(self)
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except Exception as exc:  # a bug: one line for the user, the traceback in the log
            logger.exception("xsection: %s failed", self.bl_idname)
            self.report({'ERROR'}, f"{self.bl_label} failed: {type(exc).__name__}: "
                                   f"{' '.join(str(exc).split())}")
            return {'CANCELLED'}
        log.replay(self)
        return {'FINISHED'}


class XSECTION_OT_import_cloud(_XSOperator, Operator, ImportHelper):
    """Import a point cloud (PLY, OBJ) as a vertex mesh drawn as points"""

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

    def invoke(self, context, event):
        return ImportHelper.invoke_popup(self, context)

    def paths(self):
        if self.files and self.directory and any(f.name for f in self.files):
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath]

    def run(self, context, log, progress):
        paths = self.paths()
        if not paths or not paths[0]:
            raise XSectionError("no file given to import")
        kw = self.as_keywords(ignore=("filter_glob", "directory", "files", "filepath"))
        for i, path in enumerate(paths):
            sub = progress.sub(i / len(paths), (i + 1) / len(paths))
            xscene.import_cloud(context, path, radius=kw["point_radius"],
                                display_ratio=kw["display_ratio"], auto_orient=kw["auto_orient"],
                                translate_to_origin=kw["translate_to_origin"], log=log, progress=sub)


class XSECTION_OT_add_section_plane(_XSOperator, Operator):
    """Add a section plane (local +Z = normal) to a point cloud"""

    bl_idname = "xsection.add_section_plane"
    bl_label = "Add Section Plane"

    axis: EnumProperty(name="Axis", items=VIEW_ITEMS + (
        ('CUSTOM', "Custom", "origin and normal (file coordinates)"),), default='TOP')
    plane: StringProperty(
        name="Plane", default="",
        description="File coordinates as in the CLI's --plane: z=1.0, y=-2.5, x=3 (float64; "
                    "empty: through the cloud's centre on Axis)")
    origin: StringProperty(name="Origin", default="", description="Custom plane: X,Y,Z in file coordinates")
    normal: StringProperty(name="Normal", default="", description="Custom plane: NX,NY,NZ (towards the viewer)")
    up: StringProperty(name="Up", default="", description="Custom plane: image up UX,UY,UZ (optional)")
    cloud: StringProperty(name="Cloud", default="", description="Cloud object (default: the active one)")
    plane_name: StringProperty(name="Name", default="", description="Name of the plane object")

    def run(self, context, log, progress):
        cloud_obj = xscene.find_cloud(context, self.cloud)
        if self.plane.strip():
            xscene.add_section_plane(context, cloud_obj, spec=self.plane, name=self.plane_name, log=log)
            return
        if self.axis == 'CUSTOM':
            if not self.normal:
                raise XSectionError("a custom plane needs a normal (NX,NY,NZ)")
            origin = parse_vector(self.origin, "origin") if self.origin else None
            up = parse_vector(self.up, "up") if self.up else None
            xscene.add_section_plane(context, cloud_obj, 'CUSTOM', origin=origin,
                                     normal=parse_vector(self.normal, "normal"), up=up,
                                     name=self.plane_name, log=log)
            return
        xscene.add_section_plane(context, cloud_obj, self.axis, name=self.plane_name, log=log)


class XSECTION_OT_section(_XSOperator, Operator):
    """Cut a filled section with the plane's settings, write its files and place it at the cut"""

    bl_idname = "xsection.section"
    bl_label = "Section"

    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")
    method: EnumProperty(name="Raster", items=METHODS, default='CORE',
                         description="How the raw raster is made (default: the plane's setting)")
    directory: StringProperty(name="Output Folder", subtype='DIR_PATH', default="",
                              description="Section folder (default: the plane's setting, or "
                                          "'xsection/<plane>' next to the .blend)")
    pack: BoolProperty(name="Pack Image", default=False,
                       description="Pack the section image into the .blend (default: the plane's setting)")
    show_cut: BoolProperty(name="Show Cut Model", default=True,
                           description="Show only the points behind the plane afterwards")
    stages: BoolProperty(name="Stage Images", default=True, description="Also write stage_*.png")

    def run(self, context, log, progress):
        plane_obj = xscene.find_plane(context, self.plane)
        s = plane_obj.xsection.section
        section_mod.run(context, plane_obj, method=self.option("method", s.method),
                        directory=self.directory, pack=self.option("pack", s.pack_image),
                        show_cut=self.option("show_cut", s.show_cut), stages=self.stages,
                        log=log, progress=progress)


class XSECTION_OT_render(_XSOperator, Operator):
    """Render the cut model with its section (orthographic drawing or perspective context)"""

    bl_idname = "xsection.render"
    bl_label = "Render Section"

    filepath: StringProperty(name="File", subtype='FILE_PATH', default="",
                             description="PNG to write (default: the scene's Render File)")
    view: EnumProperty(name="View", default='ORTHO', items=(
        ('ORTHO', "Orthographic", "the drawing"), ('PERSPECTIVE', "Perspective", "the context")))
    engine: EnumProperty(name="Engine", default='WORKBENCH', items=(
        ('WORKBENCH', "Workbench", ""), ('CYCLES', "Cycles", "")))
    resolution: IntProperty(name="Resolution", default=1600, min=64, max=16384)
    samples: IntProperty(name="Samples", default=32, min=1, description="Cycles samples")
    plane: StringProperty(name="Plane", default="", description="Section plane (default: the active one)")

    def run(self, context, log, progress):
        ps = context.scene.xsection
        plane_obj = xscene.find_plane(context, self.plane)
        path = self.filepath or ps.render_path
        if not path:
            raise XSectionError("no file to render to")
        render_mod.render_section(context, plane_obj, path, self.option("view", ps.render_view),
                                  self.option("engine", ps.render_engine),
                                  self.option("resolution", ps.render_resolution), self.samples, log=log)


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
    """Put the section plane and its camera on a thesis view (top / front / side)"""

    bl_idname = "xsection.view_preset"
    bl_label = "Section View"

    view: EnumProperty(name="View", items=VIEW_ITEMS, default='TOP')

    def run(self, context, log, progress):
        xscene.view_preset(context, self.view, log=log)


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
)
