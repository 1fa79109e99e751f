"""Headless command line: ``python -m xsection_addon <command> ...``.

Never imports bpy (commands that need Blender import it themselves, lazily).
A user error prints ``error: <one line>`` on stderr and exits with status 2;
nothing is written.

Every module of this package except :mod:`.options` is a command module: it
defines ``register(subparsers)``, which adds its sub-command(s) with
``set_defaults(func=...)``.  :func:`build_parser` discovers the modules, so a
new command is a new module and needs no edit here.  Modules import heavy or
optional dependencies (bpy, plotting) inside their functions, never at import
time: ``python -m xsection_addon --help`` must stay fast and must work without
bpy.  Shared option groups and helpers live in :mod:`.options`.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings
from typing import List, Optional

from .. import __version__
from ..core.errors import XSectionError

#: command modules listed first in ``--help`` (the rest follow by name)
FIRST = ("section", "samples")
#: modules of this package that hold no commands
NOT_COMMANDS = ("options",)


def command_modules():
    names = sorted(m.name for m in pkgutil.iter_modules(__path__)
                   if not m.name.startswith("_") and m.name not in NOT_COMMANDS)
    names.sort(key=lambda n: FIRST.index(n) if n in FIRST else len(FIRST))
    for name in names:
        yield importlib.import_module(f"{__name__}.{name}")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are the one ``error:`` line of every
    other user error (status 2), not the usage text and a message."""

    def error(self, message):
        print(f"error: {' '.join(message.split())} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _streams() -> None:
    """stdout writes file names that are not UTF-8 back as their bytes (as stderr
    escapes them) instead of failing on them."""
    for stream in (sys.stdout,):
        if hasattr(stream, "reconfigure") and stream.errors == "strict":
            stream.reconfigure(errors="surrogateescape")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m xsection_addon",
                 description="Architectural sections straight from point clouds.")
    ap.add_argument("--version", action="version", version=f"xsection {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for mod in command_modules():
        mod.register(sub)
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    _streams()
    ap = build_parser()
    args = list(sys.argv[1:] if argv is None else argv)
    bad = next((x for x in args if "\0" in x), None)
    if bad is not None:
        print(f"error: an argument holds a NUL character: {bad!r}", file=sys.stderr)
        return 2
    a = ap.parse_args(args)
    if not getattr(a, "command", None):
        ap.print_help()
        return 2
    try:
        with warnings.catch_warnings():
            # NumPy's floating-point RuntimeWarnings on bad data are not messages for
            # the user: the problems they hint at are checked and reported as one line
            warnings.simplefilter("ignore", RuntimeWarning)
            return a.func(a)
    except XSectionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("error: out of memory (try a larger --pixel or a thinner slab)", file=sys.stderr)
        return 2
