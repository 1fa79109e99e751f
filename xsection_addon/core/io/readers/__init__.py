"""Open point files by extension.

``open_cloud(path)`` returns a lazy :class:`~xsection_addon.core.cloud.CloudSource`;
``read_cloud(path)`` loads it into a :class:`~xsection_addon.core.cloud.PointCloud`.
New formats register a reader class in :data:`READERS`.
"""
from __future__ import annotations

import importlib
import os
from typing import Callable, Dict

from ...cloud import CloudSource, PointCloud
from ...errors import XSectionError

READERS: Dict[str, Callable[[str], CloudSource]] = {}


def register_reader(ext: str, factory: Callable[[str], CloudSource]) -> None:
    READERS[ext.lower().lstrip(".")] = factory


def _lazy(module: str, name: str) -> Callable[[str], CloudSource]:
    """A factory that imports ``module`` (of this package) only when a file is opened."""
    def open_path(path):
        return getattr(importlib.import_module(module, __package__), name)(path)
    return open_path


#: the built-in readers: extension -> (module, factory); a format's libraries load on first use
BUILT_IN = {"ply": (".ply", "PlySource"), "obj": (".obj", "ObjSource"),
            "las": (".las", "open_las"), "laz": (".las", "open_las"), "e57": (".e57", "E57Source"),
            "pts": (".text", "TextSource"), "xyz": (".text", "TextSource"), "txt": (".text", "TextSource"),
            "csv": (".text", "TextSource"), "xsidx": ("..index", "IndexedSource")}
for _ext, (_module, _name) in BUILT_IN.items():
    register_reader(_ext, _lazy(_module, _name))


def supported_extensions():
    return sorted(READERS)


def open_cloud(path: str) -> CloudSource:
    """Open ``path`` for reading; one-line :class:`XSectionError` on any problem."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise XSectionError(f"input file not found: {path}")
    if os.path.isdir(path):
        raise XSectionError(f"input is a directory, not a point file: {path}")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in READERS:
        known = ", ".join("." + e for e in supported_extensions())
        raise XSectionError(f"unknown point file extension '.{ext}' for {os.path.basename(path)} "
                            f"(supported: {known})")
    if os.path.getsize(path) == 0:
        raise XSectionError(f"input file is empty: {path}")
    try:
        return READERS[ext](path)
    except XSectionError:
        raise
    except (OSError, MemoryError) as exc:
        raise XSectionError(f"cannot read {os.path.basename(path)}: {exc}")


def read_cloud(path: str) -> PointCloud:
    return open_cloud(path).load()
