"""Property groups: every panel setting lives here (or on an operator).

``Object.xsection`` (:class:`XSECTION_PG_object`) holds the role of an
object (cloud, section plane, section) and, by role, the cloud's display
settings (:class:`XSECTION_PG_cloud`) or the section plane's section
settings (:class:`XSECTION_PG_section`: one property per
:class:`~xsection_addon.core.section.params.SectionParams` parameter, made from
its field metadata by :func:`section_properties`, plus the panel's own).
``Scene.xsection`` (:class:`XSECTION_PG_scene`) holds the render settings.
"""

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from ..core.section.params import DEFAULT_THICKNESS, SectionParams, section_fields, spec_of
from ..core.section.params import kind as kind_of
from . import nodes
from .util import clean_float, hex_color

ROLES = (('NONE', "None", ""), ('CLOUD', "Cloud", "a point cloud"),
         ('PLANE', "Section Plane", "a section plane (local +Z is the normal)"),
         ('SECTION', "Section", "a filled section placed at its cut"),
         ('OUTLINE', "Section Outline", "the section's outline as a filled 2-D curve at the cut"),
         ('OVERLAY', "Overlay", "an analysis image at the cut (evaluation overlay, spacing map)"),
         ('BACKDROP', "Backdrop", "the elevation behind the cut, as an image just behind it"),
         ('SERIES', "Series Section", "one section of a series, placed at its cut"))
#: roles of the objects a section plane makes (each parented to its plane)
PLANE_CHILD_ROLES = ('SECTION', 'OUTLINE', 'OVERLAY', 'BACKDROP', 'SERIES')
DISPLAY_MODES = (('ALL', "All Points", "show every point"),
                 ('SLAB', "Slab", "highlight the points in the section slab (key 1)"),
                 ('BEHIND', "Behind", "show only the points behind the plane: the cut model (key 2)"),
                 ('SPARSE', "Sparse", "highlight the points whose spacing exceeds the sparse threshold "
                  "(75 % of the maximum; key 4; run Density first)"))
RAMP_ITEMS = (('VIRIDIS', "Viridis", "dark blue - green - yellow (perceptually even)"),
              ('GREY', "Grey", "dark - light"), ('HEAT', "Heat", "black - red - yellow - white"),
              ('RAINBOW', "Rainbow", "blue - green - yellow - red"))
SPARSE_RULES = (('ROBUST', "Robust", "maximum over the points inside the robust extent (far outliers "
                 "do not set it)"),
                ('THESIS', "Thesis", "maximum over all points, as in the thesis"))
SCALE_HELP = "Drawing scale 1:N"
PAPERS = tuple((p, p, f"ISO {p}") for p in ("A4", "A3", "A2", "A1", "A0"))
ORIENTATIONS = (('AUTO', "Auto", "landscape or portrait, whichever holds the drawing at the larger scale "
                 "(landscape when both do)"),
                ('LANDSCAPE', "Landscape", ""), ('PORTRAIT', "Portrait", ""))
#: a sheet orientation setting -> the ``landscape`` argument of the drawing code (None: choose)
LANDSCAPE = {'AUTO': None, 'LANDSCAPE': True, 'PORTRAIT': False}
SHADES = (('DEPTH', "Depth", "grey by depth: near dark, far light"),
          ('RGB', "Colour", "the scan's colours, faded towards white with depth"))
DXF_COORDS = (('BOTH', "Both", "world in model space and the 2-D drawing as block SECTION_2D"),
              ('WORLD', "World", "in the section plane at its true 3-D place (file coordinates)"),
              ('PLANE', "Plane", "the 2-D drawing: x = u, y = v in plane metres"))
FRAME_MODES = (('COMMON', "Common", "one frame for the whole series: the masks stack pixel for pixel"),
               ('OWN', "Own", "each section its own extent, as separate sections"))
SERIES_PLACE = (('SCENE', "Scene", "write the files and place every section at its cut"),
                ('FILES', "Files Only", "only write the section folders, index.json and contact.png"))
OPEN_MODES = (('CLOSED', "Closed", "fill the closed loops of the mesh section only"),
              ('JOIN', "Join", "join open chains end to end, close the rest by its chord"))
MESH_RULES = (('NONZERO', "Non-zero", "union of overlapping parts"),
              ('EVENODD', "Even-odd", "ignore the orientation"))
METHODS = (('CORE', "Core", "section the cloud (its source file at full resolution when it has one)"),
           ('CAMERA', "Camera Projection",
            "project the points with the section camera's own matrices, then close and fill"),
           ('RENDER', "Workbench Render",
            "render the slab through the section camera (the thesis's way), threshold, close and fill"))


def _is_cloud(_self, obj):
    return obj.xsection.role == 'CLOUD'


def _is_plane(_self, obj):
    return obj.xsection.role == 'PLANE'


def _is_mesh(_self, obj):
    return obj.type == 'MESH' and obj.xsection.role == 'NONE'


# -- update callbacks: keep the points modifier in step ------------------------------------------
def _cloud_update(self, context):
    obj = self.id_data
    if not isinstance(obj, bpy.types.Object) or nodes.get_modifier(obj) is None:
        return
    plane = self.plane
    from . import cloud as cloud_mod
    values = {"Radius": cloud_mod.display_radius(obj, getattr(context, "scene", None)),
              "Display Ratio": float(self.display_ratio), "Mode": nodes.MODES[self.display_mode], "Plane": plane,
              "Palette": bool(self.solid_colors and nodes.has_palette_branch(obj))}
    if plane is not None:
        values["Thickness"] = float(plane.xsection.section.thickness)
    nodes.set_inputs(obj, **values)


def _display_update(self, context):
    """Colours, palette and point size: what the cloud shows (see nodes.apply_display)."""
    obj = self.id_data
    if not isinstance(obj, bpy.types.Object) or nodes.get_modifier(obj) is None:
        return
    from . import cloud as cloud_mod
    nodes.apply_display(obj)
    _cloud_update(self, context)


def _thickness_update(self, context):
    plane = self.id_data
    cloud = self.cloud
    if cloud is not None and cloud.xsection.cloud.plane == plane:
        nodes.set_inputs(cloud, Thickness=float(self.thickness))


def _show_clutter_update(self, context):
    plane = self.id_data
    if isinstance(plane, bpy.types.Object) and plane.xsection.role == 'PLANE':
        from . import section
        section.apply_show_clutter(plane)


class XSECTION_PG_cloud(PropertyGroup):
    point_radius: FloatProperty(
        name="Point Radius", description="Radius of the points in the viewport and in renders",
        default=0.01, min=0.0001, soft_max=0.1, precision=4, unit='LENGTH', update=_cloud_update)
    display_mode: EnumProperty(name="Display", items=DISPLAY_MODES, default='ALL', update=_cloud_update)
    display_ratio: FloatProperty(
        name="Display Ratio", description="Share of the points drawn (viewport and renders; "
        "sections always use every point)", default=1.0, min=0.0, max=1.0, subtype='FACTOR',
        update=_cloud_update)
    plane: PointerProperty(name="Section Plane", type=bpy.types.Object, poll=_is_plane,
                           description="The plane the preview modes refer to", update=_cloud_update)
    use_source: BoolProperty(
        name="Use Source File", default=True,
        description="Section the source file at full resolution when it is still there "
                    "(otherwise the mesh's vertices)")
    density_fraction: FloatProperty(
        name="Sparse Fraction", default=0.75, min=0.01, max=1.0, subtype='FACTOR',
        description="Sparse points: spacing above this share of the maximum spacing (the thesis: 0.75)")
    density_rule: EnumProperty(name="Maximum", items=SPARSE_RULES, default='ROBUST',
                               description="Which maximum the sparse threshold is a share of")
    color_by: StringProperty(
        name="Colour By", default="", update=_display_update,
        description="What the points show: empty or Col = the file's colours; the name of a scalar "
                    "attribute (intensity, label, xs_spacing, ...) = its values through the Ramp")
    color_ramp: EnumProperty(name="Ramp", items=RAMP_ITEMS, default='VIRIDIS', update=_display_update)
    color_auto_range: BoolProperty(name="Auto Range", default=True, update=_display_update,
                                   description="The ramp spans the 2 %-98 % percentiles of the values "
                                               "(off: From / To)")
    color_min: FloatProperty(name="From", default=0.0, update=_display_update,
                             description="The value at the ramp's low end (Auto Range off)")
    color_max: FloatProperty(name="To", default=1.0, update=_display_update,
                             description="The value at the ramp's high end (Auto Range off)")
    solid_colors: BoolProperty(
        name="Solid Colours", default=True, update=_display_update,
        description="Show the colours in Solid shading too (a palette of 48 colours, one material each; "
                    "costs about 0.3 s per preview update at 1.6 M points: switch off for a faster live preview)")
    size_unit: EnumProperty(name="Size", default='METRES', update=_cloud_update, items=(
        ('METRES', "Metres", "Point Radius in metres"),
        ('PIXELS', "Pixels", "Point Size in pixels of the scene camera's view and of renders")))
    point_pixels: FloatProperty(name="Point Size (px)", default=2.0, min=0.1, soft_max=20.0,
                                update=_cloud_update,
                                description="Size unit Pixels: the points' diameter in pixels")


# -- the section parameters: made from SectionParams' field metadata ------------------------------
UNITS = {"m": 'LENGTH', "m²": 'AREA'}


def _label(f) -> str:
    return spec_of(f).label or f.name.replace("_", " ").title()


def _description(f) -> str:
    spec = spec_of(f)
    text = spec.help[:1].upper() + spec.help[1:]
    return text + (" (0 = off)" if spec.zero_off else "")


def _rgb(hex_text: str) -> tuple:
    c = hex_text.lstrip("#")
    return tuple(int(c[i:i + 2], 16) / 255 for i in (0, 2, 4))


def param_property(f, update=None):
    """The Blender property of one :class:`SectionParams` field (see core.section.params)."""
    spec, kind = spec_of(f), kind_of(f)
    common = dict(name=_label(f), description=_description(f))
    if update is not None:
        common["update"] = update
    if kind == "switch":
        return BoolProperty(default=f.default, **common)
    if kind in ("choice", "tristate"):
        items = tuple((v.upper(), label, desc) for v, label, desc in spec.choices)
        default = 'AUTO' if kind == "tristate" else f.default.upper()
        return EnumProperty(items=items, default=default, **common)
    if kind == "color":
        return FloatVectorProperty(subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0, default=_rgb(f.default),
                                   **common)
    rng = {k: v for k, v in (("min", spec.min), ("max", spec.max), ("soft_max", spec.soft_max)) if v is not None}
    if kind == "integer":
        return IntProperty(default=f.default, **rng, **common)
    if spec.precision is not None:
        rng["precision"] = spec.precision
    if spec.unit in UNITS:
        rng["unit"] = UNITS[spec.unit]
    # an automatic value (None) is 0 on the panel; the thickness has its own Auto switch
    default = DEFAULT_THICKNESS if f.name == "thickness" else float(f.default or 0.0)
    return FloatProperty(default=default, **rng, **common)


def panel_fields(params_cls=None):
    return [f for f in section_fields(params_cls) if spec_of(f).panel]


def section_properties(params_cls=None, updates=None) -> dict:
    """name -> property of every panel field of ``params_cls`` (default SectionParams)."""
    updates = updates or {}
    return {f.name: param_property(f, updates.get(f.name)) for f in panel_fields(params_cls)}


def params_of(group, params_cls=None) -> SectionParams:
    """The core parameters of a property group made by :func:`section_properties`
    (floats cleaned of their float32 noise; fields without a panel property keep
    their defaults)."""
    kw = {}
    for f in panel_fields(params_cls):
        val, kind = getattr(group, f.name), kind_of(f)
        if f.name == "thickness":
            val = None if (group.auto and group.auto_thickness) else clean_float(val)
        elif kind == "switch":
            val = bool(val)
        elif kind == "integer":
            val = int(val)
        elif kind == "choice":
            val = val.lower()
        elif kind == "tristate":
            val = {'AUTO': None, 'ON': True, 'OFF': False}[val]
        elif kind == "color":
            val = hex_color(val)
        else:
            val = clean_float(val)
            val = None if (f.default is None and val == 0.0) else val
        kw[f.name] = val
    return (params_cls or SectionParams)(**kw)


def set_params(group, p, params_cls=None) -> None:
    """Set a property group made by :func:`section_properties` from core parameters ``p``."""
    for f in panel_fields(params_cls):
        val, kind = getattr(p, f.name), kind_of(f)
        if f.name == "thickness":
            group.auto_thickness = val is None
            if val is None:
                continue
        elif kind == "choice":
            val = val.upper()
        elif kind == "tristate":
            val = {None: 'AUTO', True: 'ON', False: 'OFF'}[val]
        elif kind == "color":
            val = _rgb(val)
        elif val is None:
            val = 0.0
        setattr(group, f.name, val)


class XSECTION_PG_section(PropertyGroup):
    """A section plane's settings: one property per :class:`SectionParams` parameter
    (added below, from its metadata) and the panel's own."""

    auto_thickness: BoolProperty(
        name="Auto Thickness", default=True,
        description="With Auto, let the point spacing choose t (otherwise t is kept)")
    step: FloatProperty(name="Step", default=0.1, min=0.0001, unit='LENGTH',
                        description="Distance moved by Step Forward / Step Back")
    method: EnumProperty(name="Raster", items=METHODS, default='CORE')
    directory: StringProperty(
        name="Output Folder", subtype='DIR_PATH', default="",
        description="Where the section files go (empty: '<plane>' in an 'xsection' folder next to the .blend; "
                    "~/xsection or $XSECTION_OUTPUT while it is unsaved)")
    pack_image: BoolProperty(name="Pack Image", default=False,
                             description="Pack the section image into the .blend")
    show_cut: BoolProperty(name="Show Cut Model", default=True,
                           description="After sectioning, show only the points behind the plane")
    show_clutter: BoolProperty(
        name="Show Clutter", default=True, update=_show_clutter_update,
        description="Show the clutter class (furniture, vegetation, cars, what lies beyond the cut: grey in "
                    "section.png) on the section at the cut, in renders and in the SVG / DXF / sheet exports; "
                    "applies at once, without sectioning again")
    cloud: PointerProperty(name="Cloud", type=bpy.types.Object, poll=_is_cloud)
    camera: PointerProperty(name="Section Camera", type=bpy.types.Object)
    section_object: PointerProperty(name="Section", type=bpy.types.Object)
    last_output: StringProperty(name="Last Output", subtype='DIR_PATH', default="")
    last_source: StringProperty(name="Sectioned", default="",
                                description="What the last section was computed from, and how many points")

    def to_params(self) -> SectionParams:
        """The core parameters (floats cleaned of their float32 noise)."""
        return params_of(self)

    def from_params(self, p: SectionParams) -> None:
        set_params(self, p)


XSECTION_PG_section.__annotations__.update(section_properties(updates={"thickness": _thickness_update}))


class XSECTION_PG_drawing(PropertyGroup):
    """A section plane's drawing, backdrop, series and evaluation settings."""

    scale: IntProperty(name="Scale 1:", default=100, min=1, max=100000, description=SCALE_HELP)
    tolerance_px: FloatProperty(
        name="Tolerance (px)", default=0.5, min=0.0, soft_max=5.0,
        description="Outline simplification in pixels (Douglas-Peucker; 0 = the exact pixel staircase)")
    dxf_coords: EnumProperty(name="DXF Coordinates", items=DXF_COORDS, default='BOTH')
    paper: EnumProperty(name="Paper", items=PAPERS, default='A3')
    orientation: EnumProperty(name="Orientation", items=ORIENTATIONS, default='AUTO')
    fit_scale: BoolProperty(name="Fit Scale", default=True,
                            description="Sheet: the largest standard scale at which the drawing fits the paper "
                                        "(off: Scale, cropped with a warning when it does not fit)")
    dpi: IntProperty(name="DPI", default=200, min=50, max=1200, description="PNG sheet resolution")
    grid: BoolProperty(name="Grid", default=True, description="Metre grid on the sheet")
    title: StringProperty(name="Title", default="", description="Site name for the title block "
                                                               "(default: the file name)")
    use_backdrop: BoolProperty(name="Backdrop", default=True,
                               description="Draw the elevation behind the cut under the poché")
    backdrop_depth: FloatProperty(name="Depth Limit", default=10.0, min=0.01, unit='LENGTH',
                                  description="Backdrop: points up to this far behind the plane")
    backdrop_shade: EnumProperty(name="Shading", items=SHADES, default='DEPTH')
    backdrop_fade: FloatProperty(name="Fade", default=0.4, min=0.0, max=1.0, subtype='FACTOR',
                                 description="Colour shading: fade towards white at the depth limit")
    backdrop_gap_fill: IntProperty(name="Gap Fill", default=1, min=0, max=5,
                                   description="Fill empty pixels from neighbours within this many pixels")
    series_start: FloatProperty(name="From", default=-1.0, unit='LENGTH',
                                description="First section: offset from the plane along its normal")
    series_stop: FloatProperty(name="To", default=1.0, unit='LENGTH',
                               description="Last section: offset from the plane along its normal")
    series_step: FloatProperty(name="Step", default=0.5, min=0.001, unit='LENGTH',
                               description="Distance between the sections")
    series_frame: EnumProperty(name="Frame", items=FRAME_MODES, default='COMMON')
    series_place: EnumProperty(name="Result", items=SERIES_PLACE, default='SCENE')
    series_backdrop: BoolProperty(name="Backdrops", default=False,
                                  description="A backdrop behind every cut of the series (same pass)")
    series_directory: StringProperty(
        name="Series Folder", subtype='DIR_PATH', default="",
        description="Where the series goes (empty: '<plane>_series' beside the section folder)")
    eval_mesh: PointerProperty(name="Mesh", type=bpy.types.Object, poll=_is_mesh,
                               description="The mesh (with faces) to evaluate the point section against")
    eval_open: EnumProperty(name="Open Borders", items=OPEN_MODES, default='CLOSED')
    eval_rule: EnumProperty(name="Fill Rule", items=MESH_RULES, default='NONZERO')
    compare_seen: FloatProperty(
        name="Seen Within", default=0.05, min=0.0, soft_max=0.5, unit='LENGTH',
        description="Compare with Mesh: a mesh boundary pixel counts as seen by the scan when slab points lie "
                    "within this distance (a scan from inside sees the room side of the walls only)")


class XSECTION_PG_object(PropertyGroup):
    role: EnumProperty(name="Role", items=ROLES, default='NONE')
    cloud: PointerProperty(type=XSECTION_PG_cloud)
    section: PointerProperty(type=XSECTION_PG_section)
    drawing: PointerProperty(type=XSECTION_PG_drawing)


def _keys_update(self, context):
    from . import keymaps
    keymaps.set_thesis_keys(self.xsection_thesis_keys)


class XSECTION_PG_scene(PropertyGroup):
    render_view: EnumProperty(name="View", default='ORTHO', items=(
        ('ORTHO', "Orthographic", "the drawing: looking straight at the cut"),
        ('PERSPECTIVE', "Perspective", "the context: the cut model seen at an angle")))
    render_engine: EnumProperty(name="Engine", default='WORKBENCH', items=(
        ('WORKBENCH', "Workbench", "fast, flat studio shading"),
        ('CYCLES', "Cycles", "path traced (slow on a CPU)")))
    render_resolution: IntProperty(name="Resolution", default=1600, min=64, max=16384,
                                   description="Longest side of the render in pixels")
    render_path: StringProperty(name="Render File", subtype='FILE_PATH', default="//xsection_render.png")
    render_poche_auto: BoolProperty(
        name="Auto Poché", default=True,
        description="Choose the poché for contrast with the points behind the cut: dark on light points, "
                    "brick red on dark ones (off: Poché)")
    render_poche: FloatVectorProperty(name="Poché", subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                                      default=(0.118, 0.118, 0.118),
                                      description="The poché colour of renders with Auto Poché off")
    render_outline: BoolProperty(name="Outline", default=True,
                                 description="Outline the poché in renders, so it stays distinct from dark points")
    render_outline_color: FloatVectorProperty(name="Outline Colour", subtype='COLOR_GAMMA', size=3, min=0.0,
                                              max=1.0, default=(1.0, 1.0, 1.0))
    render_cavity: FloatProperty(
        name="Ground Shading", default=0.35, min=0.0, max=2.5, subtype='FACTOR',
        description="Workbench cavity shading of the points (0: none; Blender's default 1.0 turns floors "
                    "into a dark lace close to the poché)")
    render_backdrop: BoolProperty(
        name="Elevation Backdrop", default=False,
        description="Orthographic render: the elevation behind the cut (the plane's backdrop settings) "
                    "as an image just behind the section")


classes = (XSECTION_PG_cloud, XSECTION_PG_section, XSECTION_PG_drawing, XSECTION_PG_object,
           XSECTION_PG_scene)


def add_type_properties():
    """The add-on's properties on Blender's types (after its classes are registered)."""
    bpy.types.Object.xsection = PointerProperty(type=XSECTION_PG_object)
    bpy.types.Scene.xsection = PointerProperty(type=XSECTION_PG_scene)
    bpy.types.WindowManager.xsection_thesis_keys = BoolProperty(
        name="Thesis Shortcuts", default=False, update=_keys_update,
        description="Ctrl+Z / Ctrl+Y / Ctrl+X for the top / front / side views and 1 / 2 / 4 for the "
                    "slab / behind / sparse display in the 3D view (they override Undo, Redo and Delete there)")


def remove_type_properties():
    del bpy.types.WindowManager.xsection_thesis_keys
    del bpy.types.Scene.xsection
    del bpy.types.Object.xsection
