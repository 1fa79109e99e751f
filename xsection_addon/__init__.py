"""xsection — architectural sections straight from point clouds.

This package is both a Blender extension and a plain Python package:

* ``xsection_addon.core`` is pure NumPy + OpenCV (no bpy): readers, plane and
  slab, raster, morphology, hole fill, post-processing, calibration,
  evaluation and export.
* ``xsection_addon.blender`` is the only part that touches bpy.  It is
  imported by :func:`register`, never at package import, so
  ``python -m xsection_addon`` works without Blender.
"""

__version__ = "0.1.0"


def register():
    from . import blender
    blender.register()


def unregister():
    from . import blender
    blender.unregister()
