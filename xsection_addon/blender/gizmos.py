"""Gizmos on the active section plane.

* a blue arrow along the normal pushes the plane (it runs
  ``transform.translate`` constrained to the plane's local Z, so the move is
  an ordinary undoable, snappable transform);
* a box handle at +t/2 sets the slab thickness t (the plane's
  ``xsection.section.thickness``, which drives the live slab preview).

Arbitrary planes are rotated with Blender's own rotate tool (R, or the
transform gizmo); the section follows the object's local axes.
"""

import bpy
from bpy.types import GizmoGroup


def _plane(context):
    obj = context.active_object
    if obj is not None and obj.xsection.role == 'PLANE':
        return obj
    return None


class XSECTION_GGT_section_plane(GizmoGroup):
    bl_idname = "XSECTION_GGT_section_plane"
    bl_label = "Section Plane"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'WINDOW'
    bl_options = {'3D', 'PERSISTENT'}

    @classmethod
    def poll(cls, context):
        return _plane(context) is not None and context.mode == 'OBJECT'

    def setup(self, context):
        push = self.gizmos.new("GIZMO_GT_arrow_3d")
        props = push.target_set_operator("transform.translate")
        props.constraint_axis = (False, False, True)
        props.orient_type = 'LOCAL'
        props.release_confirm = True
        push.color = 0.15, 0.45, 1.0
        push.alpha = 0.7
        push.color_highlight = 0.5, 0.75, 1.0
        push.alpha_highlight = 1.0
        push.scale_basis = 1.2
        self.push = push

        thick = self.gizmos.new("GIZMO_GT_arrow_3d")
        thick.draw_style = 'BOX'
        thick.target_set_handler("offset", get=self._get_half, set=self._set_half)
        thick.color = 1.0, 0.35, 0.1
        thick.alpha = 0.7
        thick.color_highlight = 1.0, 0.6, 0.3
        thick.alpha_highlight = 1.0
        thick.use_draw_value = True
        thick.scale_basis = 0.6
        self.thick = thick

    @staticmethod
    def _get_half():
        obj = _plane(bpy.context)
        return obj.xsection.section.thickness / 2.0 if obj else 0.0

    @staticmethod
    def _set_half(value):
        obj = _plane(bpy.context)
        if obj is not None:
            obj.xsection.section.thickness = max(2.0 * value, 0.001)

    def refresh(self, context):
        obj = _plane(context)
        if obj is None:
            return
        m = obj.matrix_world.normalized()
        self.push.matrix_basis = m
        self.thick.matrix_basis = m


classes = (XSECTION_GGT_section_plane,)
