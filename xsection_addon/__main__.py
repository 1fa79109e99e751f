"""``python -m xsection_addon`` — the headless command line (never imports bpy)."""
import os
import sys

from .cli import main

if __name__ == "__main__":
    rc = main()
    if "bpy" in sys.modules:
        sys.exit(rc)          # Blender has exit handlers of its own: leave normally
    # Everything is written and closed by now; skip the interpreter's teardown of the
    # slab arrays and memory maps (tens of milliseconds on big files).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc if isinstance(rc, int) else 1)
