"""The thesis's shortcuts in the 3D view.

Ctrl+Z / Ctrl+Y / Ctrl+X: top / front / side section views; 1 / 2 / 4: slab /
behind / sparse-points display.  These shadow Blender's Undo, Redo, Delete and the
collection-visibility keys while the mouse is over a 3D view, so they are
registered *inactive*; ``WindowManager.xsection_thesis_keys`` (the
"Thesis Shortcuts" checkbox in the Presentation Render panel) switches them
on and off.  All items are removed on unregister.
"""
from __future__ import annotations

import bpy

#: (operator, key, modifiers, properties)
ITEMS = (
    ("xsection.view_preset", 'Z', {"ctrl": True}, {"view": 'TOP'}),
    ("xsection.view_preset", 'Y', {"ctrl": True}, {"view": 'FRONT'}),
    ("xsection.view_preset", 'X', {"ctrl": True}, {"view": 'SIDE'}),
    ("xsection.display_mode", 'ONE', {}, {"mode": 'SLAB'}),
    ("xsection.display_mode", 'TWO', {}, {"mode": 'BEHIND'}),
    ("xsection.display_mode", 'FOUR', {}, {"mode": 'SPARSE'}),
)

_items = []   # (keymap, keymap item)


def register():
    wm = bpy.context.window_manager
    kc = wm.keyconfigs.addon if wm is not None else None
    if kc is None:  # some headless sessions have no add-on key configuration
        return
    km = kc.keymaps.new(name="3D View", space_type='VIEW_3D')
    active = bool(getattr(wm, "xsection_thesis_keys", False))
    for idname, key, mods, props in ITEMS:
        kmi = km.keymap_items.new(idname, key, 'PRESS', **mods)
        for k, v in props.items():
            setattr(kmi.properties, k, v)
        kmi.active = active
        _items.append((km, kmi))


def unregister():
    for km, kmi in _items:
        try:
            km.keymap_items.remove(kmi)
        except (ReferenceError, RuntimeError):  # pragma: no cover - keyconfig already gone
            pass
    _items.clear()


def set_thesis_keys(active: bool) -> None:
    for _, kmi in _items:
        kmi.active = bool(active)


def registered_items():
    return list(_items)
