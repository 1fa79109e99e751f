"""``python -m xsection_addon`` — the headless command line (never imports bpy)."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
