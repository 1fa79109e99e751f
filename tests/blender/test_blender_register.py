"""Registration: classes, names, flags, menus, file handler, keymaps; repeated cycles."""
import types

import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

import xsection_addon  # noqa: E402
from xsection_addon.blender import gizmos, keymaps, operators, props, ui  # noqa: E402
from xsection_addon.blender import scene as xscene  # noqa: E402
from xsection_addon.core.io.readers import supported_extensions  # noqa: E402


def _import_menu_funcs():
    return [f for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize() if f is ui.menu_import]


def _addon_keymap_items():
    kc = bpy.context.window_manager.keyconfigs.addon
    km = kc.keymaps.get("3D View") if kc else None
    return [k for k in km.keymap_items if k.idname.startswith("xsection.")] if km else []


def _state():
    return {
        "operators": [c.is_registered for c in operators.classes],
        "gizmo": "bl_rna" in vars(gizmos.XSECTION_GGT_section_plane),
        "panels": [c.is_registered for c in ui.panels],
        "props": [c.is_registered for c in props.classes],
        "file_handler": ui.XSECTION_FH_import_cloud.is_registered,
        "object_prop": hasattr(bpy.types.Object, "xsection"),
        "scene_prop": hasattr(bpy.types.Scene, "xsection"),
        "menu": len(_import_menu_funcs()),
        "keys": len(_addon_keymap_items()),
    }


def test_names_follow_the_conventions():
    for cls in operators.classes:
        assert cls.__name__.startswith("XSECTION_OT_")
        assert cls.bl_idname.startswith("xsection.")
        assert cls.bl_idname == "xsection." + cls.__name__[len("XSECTION_OT_"):], cls
    for cls in ui.panels:
        assert cls.__name__.startswith("XSECTION_PT_") and cls.bl_category == "Section"
        assert cls.bl_space_type == 'VIEW_3D' and cls.bl_region_type == 'UI'
    for cls in gizmos.classes:
        assert cls.__name__.startswith("XSECTION_GGT_")
    for cls in props.classes:
        assert cls.__name__.startswith("XSECTION_PG_")


def test_every_class_is_registered_in_the_one_loop():
    """Each module lists its bpy classes in ``classes``; blender/__init__ registers them all."""
    import importlib
    import inspect
    import pkgutil
    from xsection_addon import blender
    bases = (bpy.types.Operator, bpy.types.Panel, bpy.types.PropertyGroup, bpy.types.GizmoGroup,
             bpy.types.FileHandler, bpy.types.Menu)
    found = []
    for info in pkgutil.iter_modules(blender.__path__):
        mod = importlib.import_module(f"{blender.__name__}.{info.name}")
        for obj in vars(mod).values():
            if inspect.isclass(obj) and obj.__module__ == mod.__name__ and issubclass(obj, bases):
                found.append(obj)
                assert obj in getattr(mod, "classes", ()), f"{obj.__name__} is not in {mod.__name__}.classes"
    assert sorted(found, key=lambda c: c.__name__) == sorted(blender.classes, key=lambda c: c.__name__)
    assert len(set(blender.classes)) == len(blender.classes)
    assert blender.classes.index(props.XSECTION_PG_object) < blender.classes.index(operators.classes[0])


#: operators that only write files (and leave the presentation cameras): no undo step
FILE_ONLY = {"xsection.render", "xsection.export_svg", "xsection.export_dxf", "xsection.export_sheet"}


def test_operators_that_change_the_scene_are_undoable_and_file_writers_are_not():
    for cls in operators.classes:
        if cls.bl_idname in FILE_ONLY:
            assert set(cls.bl_options) == {'REGISTER'}, cls.bl_idname
        else:
            assert {'REGISTER', 'UNDO'} <= set(cls.bl_options), cls.bl_idname
    long = {cls.bl_idname for cls in operators.classes if getattr(cls, "job", None) is not None}
    assert long == {"xsection.import_cloud", "xsection.section", "xsection.density", "xsection.series"}


def test_stable_scripting_api_is_there():
    for name in ("import_cloud", "add_section_plane", "section", "render", "auto_orient",
                 "view_preset", "step_plane", "display_mode", "fit_camera", "density", "evaluate",
                 "section_curve", "export_svg", "export_dxf", "export_sheet", "backdrop", "series",
                 "compare_mesh"):
        assert hasattr(bpy.ops.xsection, name), name
    rna = bpy.ops.xsection.render.get_rna_type().properties
    assert {"filepath", "view", "engine", "backdrop"} <= set(rna.keys())
    want = {"import_cloud": {"max_points", "proxy_seed"},
            "density": {"cloud", "fraction", "rule", "sample", "use_source", "directory", "slice_map", "plane"},
            "evaluate": {"plane", "mesh", "open_mode", "mesh_rule", "directory", "show_overlay"},
            "compare_mesh": {"plane", "mesh", "open_mode", "mesh_rule", "seen", "directory", "show_overlay"},
            "add_section_plane": {"plane", "space", "height", "axis", "origin", "normal", "up", "cloud"},
            "section_curve": {"plane", "tolerance_px"},
            "export_svg": {"filepath", "plane", "scale", "tolerance_px", "backdrop", "depth_limit", "shade"},
            "export_dxf": {"filepath", "plane", "scale", "dxf_coords", "backdrop"},
            "export_sheet": {"filepath", "plane", "scale", "fit_scale", "paper", "landscape", "dpi", "title",
                             "grid", "backdrop", "write_pdf", "write_png"},
            "backdrop": {"plane", "depth_limit", "shade", "fade", "gap_fill"},
            "series": {"plane", "start", "stop", "step", "frame_mode", "place", "backdrop", "directory",
                       "stages"}}
    for op, names in want.items():
        got = set(getattr(bpy.ops.xsection, op).get_rna_type().properties.keys())
        assert names <= got, (op, names - got)


def test_file_handler_and_menu_take_their_formats_from_the_readers():
    exts = bpy.types.XSECTION_FH_import_cloud.bl_file_extensions.split(";")
    assert sorted(e.lstrip(".") for e in exts) == supported_extensions()
    assert bpy.types.XSECTION_FH_import_cloud.bl_import_operator == "xsection.import_cloud"
    assert len(_import_menu_funcs()) == 1


def test_keymap_items_are_the_thesis_shortcuts_inactive_by_default():
    items = _addon_keymap_items()
    got = sorted((k.type, k.ctrl, k.idname) for k in items)
    assert got == sorted([('Z', True, "xsection.view_preset"), ('Y', True, "xsection.view_preset"),
                          ('X', True, "xsection.view_preset"), ('ONE', False, "xsection.display_mode"),
                          ('TWO', False, "xsection.display_mode"), ('FOUR', False, "xsection.display_mode")])
    assert not any(k.active for k in items)        # they shadow Undo/Redo/Delete until switched on
    bpy.context.window_manager.xsection_thesis_keys = True
    try:
        assert all(k.active for k in _addon_keymap_items())
        views = {k.type: k.properties.view for k in _addon_keymap_items() if k.idname.endswith("view_preset")}
        assert views == {'Z': 'TOP', 'Y': 'FRONT', 'X': 'SIDE'}
        modes = {k.type: k.properties.mode for k in _addon_keymap_items() if k.idname.endswith("display_mode")}
        assert modes == {'ONE': 'SLAB', 'TWO': 'BEHIND', 'FOUR': 'SPARSE'}
    finally:
        bpy.context.window_manager.xsection_thesis_keys = False


def test_register_unregister_cycles_leave_nothing_behind():
    registered = _state()
    assert all(registered["operators"]) and all(registered["panels"])
    assert registered["gizmo"] and registered["file_handler"] and registered["object_prop"]
    assert registered["menu"] == 1 and registered["keys"] == len(keymaps.ITEMS)
    try:
        for _ in range(3):
            xsection_addon.unregister()
            gone = _state()
            assert not any(gone["operators"]) and not any(gone["panels"]), gone
            assert not any(gone["props"]), gone
            assert not gone["gizmo"] and not gone["file_handler"], gone
            assert not gone["object_prop"] and not gone["scene_prop"], gone
            assert gone["menu"] == 0 and gone["keys"] == 0, gone
            assert keymaps.registered_items() == []
            xsection_addon.register()
            assert _state() == registered
    finally:
        if not xscene.is_registered():
            xsection_addon.register()


def test_register_survives_factory_reset_and_works(room):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert _state()["keys"] == len(keymaps.ITEMS)
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}


class _Layout:
    """Records what a panel draws; checks every property it shows exists."""

    def __init__(self, log):
        self.log = log
        self.active = True
        self.enabled = True
        self.scale_y = 1.0

    def _child(self, *a, **k):
        return _Layout(self.log)

    row = column = box = split = _child

    def prop(self, data, name, **k):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name}"
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **k):
        self.prop(data, name)
        assert search_name in search_data.bl_rna.properties, search_name

    def operator(self, idname, **k):
        mod, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, mod), op), idname
        self.log.append(("operator", idname))

        class _Props:
            pass
        return _Props()

    def label(self, **k):
        self.log.append(("label", k.get("text", "")))

    def separator(self, **k):
        pass


@pytest.mark.parametrize("select", ["none", "cloud", "plane"])
def test_panels_draw_every_setting(room, select):
    if select != "none":
        bpy.ops.xsection.import_cloud(filepath=room[0])
    if select == "plane":
        bpy.ops.xsection.add_section_plane()
    ctx = bpy.context
    drawn = []
    for cls in ui.panels:
        if hasattr(cls, "poll") and not cls.poll(ctx):
            continue
        panel = types.SimpleNamespace(layout=_Layout(drawn))
        cls.draw(panel, ctx)
    props_drawn = {n for kind, n in drawn if kind == "prop"}
    if select == "plane":
        for name in ("thickness", "pixel", "k", "depth", "extra_closing", "auto", "fill_rule",
                     "max_wall", "color", "step", "method", "directory", "pack_image", "show_cut"):
            assert name in props_drawn, name
        assert ("operator", "xsection.section") in drawn
    if select == "cloud":
        assert {"point_radius", "display_mode", "display_ratio", "plane", "size_unit", "color_by",
                "solid_colors"} <= props_drawn
