"""Panels (3D View > N panel > "Section"), the import menu entry, the file handler."""

import bpy
from bpy.types import FileHandler, Panel
from bpy_extras.io_utils import poll_file_object_drop

from ..core.io.readers import supported_extensions
from . import coords, props


def _active(context, role):
    obj = context.active_object
    if obj is None:
        return None
    if obj.xsection.role == role:
        return obj
    child = (obj.xsection.role in props.PLANE_CHILD_ROLES and obj.parent is not None
             and obj.parent.xsection.role == 'PLANE')
    if role == 'PLANE':
        if obj.xsection.role == 'CLOUD':
            return obj.xsection.cloud.plane
        if child:
            return obj.parent
    if role == 'CLOUD':
        if obj.xsection.role == 'PLANE':
            return obj.xsection.section.cloud
        if child:
            return obj.parent.xsection.section.cloud
    return None


class _SectionTab:
    """The "Section" tab of the 3D View's sidebar (a panel's bl_idname is its class name)."""

    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Section"
    #: the role of the object the panel is about (shown only when there is one), or None
    needs = None

    @classmethod
    def poll(cls, context):
        return cls.needs is None or _active(context, cls.needs) is not None


class _ClosedTab(_SectionTab):
    bl_options = {'DEFAULT_CLOSED'}


class _PlaneTab(_ClosedTab):
    needs = 'PLANE'


class _CloudTab(_ClosedTab):
    needs = 'CLOUD'


class XSECTION_PT_cloud(_SectionTab, Panel):
    bl_label = "Point Cloud"

    def draw(self, context):
        layout = self.layout
        layout.operator("xsection.import_cloud", icon='IMPORT')
        cloud = _active(context, 'CLOUD')
        if cloud is None:
            layout.label(text="Select or import a cloud", icon='INFO')
            return
        c = cloud.xsection.cloud
        box = layout.box()
        box.label(text=f"{cloud.name}: {len(cloud.data.vertices):,} points", icon='POINTCLOUD_DATA')
        total = coords.proxy_of(cloud)
        if total:
            box.label(text=f"display proxy of {total:,} points (sections: the file)", icon='INFO')
        shift = coords.shift_of(cloud)
        if shift.any():
            box.label(text="shift " + ", ".join(f"{x:.1f}" for x in shift))
        col = layout.column(align=True)
        col.prop(c, "size_unit", expand=True)
        col.prop(c, "point_pixels" if c.size_unit == 'PIXELS' else "point_radius")
        col.prop(c, "display_ratio")
        col.prop(c, "use_source")
        col = layout.column(align=True)
        col.prop_search(c, "color_by", cloud.data, "attributes", text="Colour By")
        if c.color_by not in ("", "Col"):
            row = col.row(align=True)
            row.prop(c, "color_ramp", text="")
            row.prop(c, "color_auto_range")
            if not c.color_auto_range:
                row = col.row(align=True)
                row.prop(c, "color_min")
                row.prop(c, "color_max")
        col.prop(c, "solid_colors")
        layout.prop(c, "plane")
        row = layout.row(align=True)
        row.prop(c, "display_mode", expand=True)
        layout.operator("xsection.auto_orient", icon='ORIENTATION_GIMBAL')
        layout.label(text="Views")
        row = layout.row(align=True)
        for view, icon in (('TOP', 'AXIS_TOP'), ('FRONT', 'AXIS_FRONT'), ('SIDE', 'AXIS_SIDE')):
            row.operator("xsection.view_preset", text=view.title(), icon=icon).view = view
        layout.operator("xsection.add_section_plane", icon='MESH_PLANE')


#: section parameters the plane panel lays out itself; every other one follows them
LAID_OUT = ("thickness", "pixel", "k", "depth", "extra_closing", "auto", "fill_rule", "max_wall", "leak_gap",
            "max_hole_area", "denoise_area", "thesis_erosion", "ground", "ground_gap", "subpixel", "margin",
            "color", "clutter_color")


def more_params(params_cls=None):
    """The panel's section parameters that :data:`LAID_OUT` does not place, in field order."""
    return [f.name for f in props.panel_fields(params_cls) if f.name not in LAID_OUT]


class XSECTION_PT_plane(_SectionTab, Panel):
    bl_label = "Section Plane"
    needs = 'PLANE'

    def draw(self, context):
        layout, plane = self.layout, _active(context, 'PLANE')
        s = plane.xsection.section
        layout.label(text=plane.name, icon='MESH_PLANE')
        row = layout.row(align=True)
        row.operator("xsection.step_plane", text="Back", icon='TRIA_DOWN').direction = 'BACK'
        row.prop(s, "step", text="")
        row.operator("xsection.step_plane", text="Forward", icon='TRIA_UP').direction = 'FORWARD'
        col = layout.column(align=True)
        col.prop(s, "thickness")
        col.prop(s, "pixel")
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(s, "k")
        row.prop(s, "depth")
        col.prop(s, "extra_closing")
        row = col.row(align=True)
        row.prop(s, "auto")
        sub = row.row()
        sub.active = s.auto
        sub.prop(s, "auto_thickness")
        col = layout.column(align=True)
        col.prop(s, "fill_rule")
        if s.fill_rule == 'INSCRIBED':
            col.prop(s, "max_wall")
            col.prop(s, "leak_gap")
        elif s.fill_rule == 'AREA':
            col.prop(s, "max_hole_area")
        col = layout.column(align=True)
        col.prop(s, "denoise_area")
        col.prop(s, "thesis_erosion")
        col.prop(s, "ground")
        col.prop(s, "ground_gap")
        col.prop(s, "subpixel")
        col.prop(s, "margin")
        more = more_params()
        if more:
            col = layout.column(align=True)
            for name in more:
                col.prop(s, name)
        col = layout.column(align=True)
        col.prop(s, "color")
        col.prop(s, "clutter_color")
        col.prop(s, "show_clutter")
        layout.prop(s, "method")
        layout.prop(s, "directory")
        row = layout.row()
        row.prop(s, "pack_image")
        row.prop(s, "show_cut")
        layout.operator("xsection.section", icon='MOD_BOOLEAN').plane = plane.name
        layout.operator("xsection.fit_camera", icon='VIEW_CAMERA').plane = plane.name
        if s.last_output:
            layout.label(text=s.last_output, icon='FILE_FOLDER')
        if s.last_source:
            layout.label(text=f"sectioned: {s.last_source}", icon='POINTCLOUD_DATA')


class XSECTION_PT_density(_CloudTab, Panel):
    bl_label = "Density"

    def draw(self, context):
        layout, cloud = self.layout, _active(context, 'CLOUD')
        c = cloud.xsection.cloud
        row = layout.row(align=True)
        row.prop(c, "density_fraction")
        row.prop(c, "density_rule", text="")
        op = layout.operator("xsection.density", icon='STICKY_UVS_DISABLE')
        op.cloud = cloud.name
        info = cloud.get("xsection_density")
        if info is None:
            layout.label(text="Spacing statistics: run Density", icon='INFO')
            return
        box = layout.box()
        col = box.column(align=True)
        used = {"source": "source file", "proxy": "display proxy", "mesh": "mesh"}.get(info.get("used"), "")
        col.label(text=f"{int(info['points']):,} points ({used}"
                       f"{', sampled' if info.get('sampled') else ''})")
        for key, label in (("mode_m", "mode"), ("median_m", "median"), ("mean_m", "mean"), ("p75_m", "p75"),
                           ("max_m", "max")):
            col.label(text=f"{label}: {float(info[key]) * 100:.2f} cm")
        col.label(text=f"peak density: {float(info['peak_points_per_m3']):,.0f} points/m³")
        col.label(text=f"sparse (> {float(info['threshold_m']) * 100:.2f} cm): "
                       f"{int(info['sparse_shown']):,} shown points")
        row = layout.row()
        row.prop(c, "display_mode", expand=True)


class XSECTION_PT_drawings(_PlaneTab, Panel):
    bl_label = "Drawings"

    def draw(self, context):
        layout, plane = self.layout, _active(context, 'PLANE')
        d = plane.xsection.drawing
        has = bool(plane.xsection.section.last_output)
        col = layout.column(align=True)
        col.prop(d, "scale")
        col.prop(d, "tolerance_px")
        layout.operator("xsection.section_curve", icon='CURVE_NCIRCLE').plane = plane.name
        box = layout.box()
        box.prop(d, "use_backdrop")
        col = box.column(align=True)
        col.prop(d, "backdrop_depth")
        col.prop(d, "backdrop_shade")
        if d.backdrop_shade == 'RGB':
            col.prop(d, "backdrop_fade")
        col.prop(d, "backdrop_gap_fill")
        box.operator("xsection.backdrop", icon='IMAGE_BACKGROUND').plane = plane.name
        box = layout.box()
        box.label(text="Export", icon='EXPORT')
        box.prop(d, "dxf_coords")
        row = box.row(align=True)
        row.prop(d, "paper", text="")
        row.prop(d, "orientation", text="")
        row.prop(d, "fit_scale")
        row = box.row(align=True)
        row.prop(d, "dpi")
        row.prop(d, "grid")
        box.prop(d, "title")
        row = box.row(align=True)
        row.enabled = has
        row.operator("xsection.export_svg", text="SVG").plane = plane.name
        row.operator("xsection.export_dxf", text="DXF").plane = plane.name
        row.operator("xsection.export_sheet", text="Sheet").plane = plane.name
        box = layout.box()
        box.label(text="Series", icon='MOD_ARRAY')
        row = box.row(align=True)
        row.prop(d, "series_start")
        row.prop(d, "series_stop")
        row.prop(d, "series_step")
        row = box.row(align=True)
        row.prop(d, "series_frame", text="")
        row.prop(d, "series_place", text="")
        row.prop(d, "series_backdrop")
        box.prop(d, "series_directory")
        box.operator("xsection.series", icon='MOD_ARRAY').plane = plane.name


class XSECTION_PT_evaluation(_PlaneTab, Panel):
    bl_label = "Mesh Evaluation"

    def draw(self, context):
        layout, plane = self.layout, _active(context, 'PLANE')
        d = plane.xsection.drawing
        layout.prop(d, "eval_mesh")
        row = layout.row(align=True)
        row.prop(d, "eval_open", text="")
        row.prop(d, "eval_rule", text="")
        layout.prop(d, "compare_seen")
        row = layout.row(align=True)
        row.operator("xsection.compare_mesh", icon='MOD_MESHDEFORM').plane = plane.name
        row.operator("xsection.evaluate", text="Mesh Vertices", icon='CHECKMARK').plane = plane.name
        cmp = plane.get("xsection_comparison")
        if cmp is not None:
            box = layout.box()
            col = box.column(align=True)
            col.label(text=f"cloud vs {cmp['mesh']}: IoU {float(cmp['iou']):.4f}")
            col.label(text=f"FP {int(cmp['fp']):,} px (scan only), FN {int(cmp['fn']):,} px (mesh only)")
            if int(cmp["seen_pixels"]):
                col.label(text=f"boundary where seen ({100 * float(cmp['seen_share']):.0f}%): median "
                               f"{100 * float(cmp['median_m']):.1f} cm, p95 {100 * float(cmp['p95_m']):.1f} cm")
                col.label(text=f"{100 * float(cmp['within_5cm']):.0f}% within 5 cm")
            col.label(text=str(cmp["directory"]), icon='FILE_FOLDER')
        ev = plane.get("xsection_evaluation")
        if ev is not None:
            box = layout.box()
            col = box.column(align=True)
            col.label(text=f"{ev['mesh']} vertices: IoU {float(ev['iou']):.4f}")
            col.label(text=f"FP {int(ev['fp']):,} px (point only), FN {int(ev['fn']):,} px (mesh only)")
            col.label(text=str(ev["directory"]), icon='FILE_FOLDER')


class XSECTION_PT_render(_ClosedTab, Panel):
    bl_label = "Presentation Render"

    def draw(self, context):
        layout = self.layout
        ps = context.scene.xsection
        layout.prop(ps, "render_view", expand=True)
        layout.prop(ps, "render_engine", expand=True)
        layout.prop(ps, "render_resolution")
        layout.prop(ps, "render_path")
        layout.prop(ps, "render_backdrop")
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(ps, "render_poche_auto")
        sub = row.row(align=True)
        sub.active = not ps.render_poche_auto
        sub.prop(ps, "render_poche", text="")
        row = col.row(align=True)
        row.prop(ps, "render_outline")
        sub = row.row(align=True)
        sub.active = ps.render_outline
        sub.prop(ps, "render_outline_color", text="")
        col.prop(ps, "render_cavity")
        op = layout.operator("xsection.render", icon='RENDER_STILL')
        op.view, op.engine, op.resolution = ps.render_view, ps.render_engine, ps.render_resolution
        op.filepath = ps.render_path
        op.backdrop = ps.render_backdrop
        layout.prop(context.window_manager, "xsection_thesis_keys")


def menu_import(self, context):
    self.layout.operator("xsection.import_cloud", text="Point Cloud (xsection)")


class XSECTION_FH_import_cloud(FileHandler):
    bl_idname = "XSECTION_FH_import_cloud"
    bl_label = "Point Cloud (xsection)"
    bl_import_operator = "xsection.import_cloud"
    bl_file_extensions = ";".join("." + e for e in supported_extensions())

    @classmethod
    def poll_drop(cls, context):
        return poll_file_object_drop(context)


panels = (XSECTION_PT_cloud, XSECTION_PT_plane, XSECTION_PT_density, XSECTION_PT_drawings,
          XSECTION_PT_evaluation, XSECTION_PT_render)
classes = panels + (XSECTION_FH_import_cloud,)


def refresh_formats() -> None:
    """The file handler's formats from the core readers as they are at registration
    (so later readers plug in)."""
    XSECTION_FH_import_cloud.bl_file_extensions = ";".join("." + e for e in supported_extensions())


def add_menus():
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def remove_menus():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
