"""The Blender layer of xsection: the only package that imports bpy.

Registration follows Blender's bundled add-ons (node_wrangler): every module
with bpy classes exports ``classes``; :func:`register` registers them all in
one loop (property groups first), then adds the properties on Blender's types,
the import menu and the keymap items; :func:`unregister` removes them and
unregisters the classes in reverse, so register / unregister / register cycles
are clean.

Modules:

* :mod:`.scene`      the scene-level API the operators call (and headless use)
* :mod:`.operators`  the thin operators (``xsection.*``)
* :mod:`.props`      property groups (``Object.xsection``, ``Scene.xsection``)
* :mod:`.ui`         the "Section" N-panel tab, import menu, file handler
* :mod:`.gizmos`     the section plane's push / thickness gizmos
* :mod:`.keymaps`    the thesis's shortcuts
* :mod:`.analysis`   density (spacing attributes, sparse points) and mesh evaluation
* :mod:`.drawings`   outline curve, SVG / DXF / sheet exports, backdrop, series
* :mod:`.cloud`, :mod:`.nodes`, :mod:`.coords`, :mod:`.camera`,
  :mod:`.section`, :mod:`.render`, :mod:`.orient`, :mod:`.util`  the machinery
"""
from __future__ import annotations

import bpy

from . import gizmos, keymaps, operators, props, ui

#: every class of the add-on, in registration order (property groups first: the
#: operators and panels refer to them); each module lists its own in ``classes``
classes = props.classes + operators.classes + gizmos.classes + ui.classes


def register():
    operators.refresh_formats()
    ui.refresh_formats()
    for cls in classes:
        bpy.utils.register_class(cls)
    props.add_type_properties()
    ui.add_menus()
    keymaps.register()


def unregister():
    keymaps.unregister()
    ui.remove_menus()
    props.remove_type_properties()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
