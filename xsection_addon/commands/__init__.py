"""More CLI commands, one module each.

Every module here defines ``register(subparsers)``, which adds its
sub-command(s) with ``set_defaults(func=...)``.  :func:`xsection_addon.cli.build_parser`
discovers the modules, so a new command needs no edit of ``cli.py``.  Modules
import heavy or optional dependencies (bpy, plotting) inside their functions,
never at import time: ``python -m xsection_addon --help`` must stay fast and
must work without bpy.  Shared option groups and helpers live in
:mod:`xsection_addon.cli` (``add_plane_args``, ``add_section_args``,
``params_from_args``, ``plane_from_args``, ``Progress``).
"""
import importlib
import pkgutil


def command_modules():
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{__name__}.{info.name}")
