"""Property groups: every panel setting lives here (or on an operator).

``Object.xsection`` (:class:`XSECTION_PG_object`) holds the role of an
object (cloud, section plane, section) and, by role, the cloud's display
settings (:class:`XSECTION_PG_cloud`) or the section plane's section
settings (:class:`XSECTION_PG_section`, one field per
:class:`~xsection_addon.core.section.pipeline.SectionParams` parameter).
``Scene.xsection`` (:class:`XSECTION_PG_scene`) holds the render settings.
"""

import dataclasses

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)
from bpy.types import PropertyGroup

from ..core.section.params import SectionParams
from . import nodes
from .util import clean_float, hex_color

_D = SectionParams()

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
SPARSE_RULES = (('ROBUST', "Robust", "maximum over the points inside the robust extent (far outliers "
                 "do not set it)"),
                ('THESIS', "Thesis", "maximum over all points, as in the thesis"))
SCALE_HELP = "Drawing scale 1:N"
PAPERS = tuple((p, p, f"ISO {p}") for p in ("A4", "A3", "A2", "A1", "A0"))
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
    values = {"Radius": float(self.point_radius), "Display Ratio": float(self.display_ratio),
              "Mode": nodes.MODES[self.display_mode], "Plane": plane}
    if plane is not None:
        values["Thickness"] = float(plane.xsection.section.thickness)
    nodes.set_inputs(obj, **values)


def _thickness_update(self, context):
    plane = self.id_data
    cloud = self.cloud
    if cloud is not None and cloud.xsection.cloud.plane == plane:
        nodes.set_inputs(cloud, Thickness=float(self.thickness))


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


class XSECTION_PG_section(PropertyGroup):
    thickness: FloatProperty(name="Thickness t", description="Slab thickness t",
                             default=0.5, min=0.001, soft_max=2.0, precision=3, unit='LENGTH',
                             update=_thickness_update)
    auto_thickness: BoolProperty(
        name="Auto Thickness", default=True,
        description="With Auto, let the point spacing choose t (otherwise t is kept)")
    pixel: FloatProperty(name="Pixel Size", description="Metres per raster pixel",
                         default=_D.pixel, min=0.0005, soft_max=0.2, precision=4, unit='LENGTH')
    k: IntProperty(name="K", description="Structuring element half-size: a (2K+1)² square",
                   default=_D.k, min=0, soft_max=10)
    depth: IntProperty(name="n", description="n dilations, then n erosions",
                       default=_D.depth, min=0, soft_max=20)
    extra_closing: BoolProperty(name="Extra Closing", default=_D.extra_closing,
                                description="One more closing of depth 1 (the thesis's Shift+C)")
    auto: BoolProperty(name="Auto", default=_D.auto,
                       description="Choose K and n (and t) from the slab's point spacing")
    fill_rule: EnumProperty(name="Fill Rule", default='INSCRIBED', items=(
        ('INSCRIBED', "Inscribed", "fill cavities narrower than the maximum wall thickness"),
        ('AREA', "Area", "the thesis's rule: fill holes below an area"),
        ('NONE', "None", "no hole filling")))
    max_wall: FloatProperty(name="Max Wall Thickness", default=_D.max_wall, min=0.0, unit='LENGTH',
                            description="Widest wall cavity filled (inscribed rule)")
    max_hole_area: FloatProperty(name="Max Hole Area", default=_D.max_hole_area, min=0.0,
                                 unit='AREA', description="Largest hole filled (area rule)")
    leak_gap: FloatProperty(name="Leak Gap", default=_D.leak_gap, min=0.0, unit='LENGTH',
                            description="Fill cavities whose outline has gaps up to this width")
    denoise_area: FloatProperty(name="Denoise Area", default=_D.denoise_area, min=0.0, unit='AREA',
                                precision=4, description="Specks below this area are removed (0 = off)")
    thesis_erosion: BoolProperty(name="Thesis Erosion", default=_D.thesis_erosion,
                                 description="The thesis's denoise: one erosion of depth 1")
    ground: EnumProperty(name="Ground", default='AUTO', items=(
        ('AUTO', "Auto", "ground line and base for vertical planes only"),
        ('ON', "On", "always bridge ground gaps and form the base"),
        ('OFF', "Off", "never")))
    ground_gap: FloatProperty(name="Ground Gap", default=_D.ground_gap, min=0.0, unit='LENGTH',
                              description="Widest ground gap bridged")
    subpixel: BoolProperty(name="Sub-pixel", default=_D.subpixel,
                           description="Remove the half-pixel outward bias of the point splat")
    margin: FloatProperty(name="Margin", default=_D.margin, min=0.0, unit='LENGTH',
                          description="Frame margin around the slab")
    color: FloatVectorProperty(name="Colour", subtype='COLOR_GAMMA', size=3, min=0.0, max=1.0,
                               default=tuple(int(_D.color[i:i + 2], 16) / 255 for i in (1, 3, 5)),
                               description="Fill colour of the section (poché)")
    step: FloatProperty(name="Step", default=0.1, min=0.0001, unit='LENGTH',
                        description="Distance moved by Step Forward / Step Back")
    method: EnumProperty(name="Raster", items=METHODS, default='CORE')
    directory: StringProperty(
        name="Output Folder", subtype='DIR_PATH', default="",
        description="Where the section files go (empty: an 'xsection' folder next to the .blend)")
    pack_image: BoolProperty(name="Pack Image", default=False,
                             description="Pack the section image into the .blend")
    show_cut: BoolProperty(name="Show Cut Model", default=True,
                           description="After sectioning, show only the points behind the plane")
    cloud: PointerProperty(name="Cloud", type=bpy.types.Object, poll=_is_cloud)
    camera: PointerProperty(name="Section Camera", type=bpy.types.Object)
    section_object: PointerProperty(name="Section", type=bpy.types.Object)
    last_output: StringProperty(name="Last Output", subtype='DIR_PATH', default="")
    last_source: StringProperty(name="Sectioned", default="",
                                description="What the last section was computed from, and how many points")

    def to_params(self) -> SectionParams:
        """The core parameters (floats cleaned of their float32 noise)."""
        thickness = None if (self.auto and self.auto_thickness) else clean_float(self.thickness)
        ground = {'AUTO': None, 'ON': True, 'OFF': False}[self.ground]
        extra = {}
        for name, default in EXTRA_PARAMS.items():
            val = getattr(self, name)
            if isinstance(default, bool):
                extra[name] = bool(val)
            elif isinstance(default, int):
                extra[name] = int(val)
            else:
                val = clean_float(val)
                extra[name] = None if (default is None and val == 0.0) else val
        return SectionParams(**extra,
            thickness=thickness, pixel=clean_float(self.pixel), k=int(self.k), depth=int(self.depth),
            extra_closing=bool(self.extra_closing), fill_rule=self.fill_rule.lower(),
            max_wall=clean_float(self.max_wall), max_hole_area=clean_float(self.max_hole_area),
            leak_gap=clean_float(self.leak_gap), denoise_area=clean_float(self.denoise_area),
            thesis_erosion=bool(self.thesis_erosion), ground=ground,
            ground_gap=clean_float(self.ground_gap), subpixel=bool(self.subpixel),
            margin=clean_float(self.margin), auto=bool(self.auto), color=hex_color(self.color))

    def from_params(self, p: SectionParams) -> None:
        if p.thickness is not None:
            self.thickness = p.thickness
        self.auto_thickness = p.thickness is None
        self.pixel, self.k, self.depth = p.pixel, p.k, p.depth
        self.extra_closing, self.fill_rule = p.extra_closing, p.fill_rule.upper()
        self.max_wall, self.max_hole_area, self.leak_gap = p.max_wall, p.max_hole_area, p.leak_gap
        self.denoise_area, self.thesis_erosion = p.denoise_area, p.thesis_erosion
        self.ground = {None: 'AUTO', True: 'ON', False: 'OFF'}[p.ground]
        self.ground_gap, self.subpixel, self.margin, self.auto = p.ground_gap, p.subpixel, p.margin, p.auto
        c = p.color.lstrip("#")
        self.color = tuple(int(c[i:i + 2], 16) / 255 for i in (0, 2, 4))
        for name in EXTRA_PARAMS:
            val = getattr(p, name)
            setattr(self, name, 0.0 if val is None else val)


#: SectionParams fields with a hand-made property above, and those without a panel field
_PANEL_PARAMS = {"thickness", "pixel", "k", "depth", "extra_closing", "fill_rule", "max_wall",
                 "max_hole_area", "leak_gap", "denoise_area", "thesis_erosion", "ground",
                 "ground_gap", "subpixel", "margin", "auto", "color"}
_HEADLESS_PARAMS = {"frame", "pixel_budget", "force"}


def _extra_params() -> dict:
    """Core parameters added since this panel was written: name -> default.

    Each gets a generated property (bool, int or float; a ``None`` default
    becomes a float where 0 means None), so a new core parameter is on the
    panel and in scripts without a change here.
    """
    out = {}
    for f in dataclasses.fields(SectionParams):
        if f.name in _PANEL_PARAMS or f.name in _HEADLESS_PARAMS:
            continue
        default = getattr(_D, f.name)
        if default is None or isinstance(default, (bool, int, float)):
            out[f.name] = default
    return out


EXTRA_PARAMS = _extra_params()
for _name, _default in EXTRA_PARAMS.items():
    _label = _name.replace("_", " ").title()
    if isinstance(_default, bool):
        _prop = BoolProperty(name=_label, default=_default)
    elif isinstance(_default, int):
        _prop = IntProperty(name=_label, default=_default)
    elif _default is None:
        _prop = FloatProperty(name=_label, default=0.0, min=0.0, description="0: automatic")
    else:
        _prop = FloatProperty(name=_label, default=float(_default), min=0.0 if _default >= 0 else -1e9)
    XSECTION_PG_section.__annotations__[_name] = _prop


class XSECTION_PG_drawing(PropertyGroup):
    """A section plane's drawing, backdrop, series and evaluation settings."""

    scale: IntProperty(name="Scale 1:", default=100, min=1, max=100000, description=SCALE_HELP)
    tolerance_px: FloatProperty(
        name="Tolerance (px)", default=0.5, min=0.0, soft_max=5.0,
        description="Outline simplification in pixels (Douglas-Peucker; 0 = the exact pixel staircase)")
    dxf_coords: EnumProperty(name="DXF Coordinates", items=DXF_COORDS, default='BOTH')
    paper: EnumProperty(name="Paper", items=PAPERS, default='A3')
    landscape: BoolProperty(name="Landscape", default=True)
    fit_scale: BoolProperty(name="Fit Scale", default=False,
                            description="Sheet: the largest standard scale at which the drawing fits the paper")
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
    render_backdrop: BoolProperty(
        name="Elevation Backdrop", default=False,
        description="Orthographic render: the elevation behind the cut (the plane's backdrop settings) "
                    "as an image just behind the section")


classes = (XSECTION_PG_cloud, XSECTION_PG_section, XSECTION_PG_drawing, XSECTION_PG_object,
           XSECTION_PG_scene)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.xsection = PointerProperty(type=XSECTION_PG_object)
    bpy.types.Scene.xsection = PointerProperty(type=XSECTION_PG_scene)
    bpy.types.WindowManager.xsection_thesis_keys = BoolProperty(
        name="Thesis Shortcuts", default=False, update=_keys_update,
        description="Ctrl+Z / Ctrl+Y / Ctrl+X for the top / front / side views and 1 / 2 / 4 for the "
                    "slab / behind / sparse display in the 3D view (they override Undo, Redo and Delete there)")


def unregister():
    del bpy.types.WindowManager.xsection_thesis_keys
    del bpy.types.Scene.xsection
    del bpy.types.Object.xsection
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
