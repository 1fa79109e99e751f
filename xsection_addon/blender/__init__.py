"""The Blender layer of xsection: the only package that imports bpy.

Registration follows Blender's bundled add-ons (node_wrangler): a ``classes``
tuple registered in order and unregistered in reverse, then the import menu,
the file handler and the keymap items, all removed again by
:func:`unregister` so register / unregister / register cycles are clean.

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

classes = operators.classes + gizmos.classes


def register():
    props.register()
    operators.refresh_formats()
    for cls in classes:
        bpy.utils.register_class(cls)
    ui.register()
    keymaps.register()


def unregister():
    keymaps.unregister()
    ui.unregister()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    props.unregister()
