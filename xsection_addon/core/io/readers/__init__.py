"""Open point files by extension.

``open_cloud(path)`` returns a lazy :class:`~xsection_addon.core.cloud.CloudSource`;
``read_cloud(path)`` loads it into a :class:`~xsection_addon.core.cloud.PointCloud`.
New formats register a reader class in :data:`READERS`.
"""
from __future__ import annotations

import os
from typing import Callable, Dict

from ...cloud import CloudSource, PointCloud
from ...errors import XSectionError

READERS: Dict[str, Callable[[str], CloudSource]] = {}


def register_reader(ext: str, factory: Callable[[str], CloudSource]) -> None:
    READERS[ext.lower().lstrip(".")] = factory


def _ply(path):
    from .ply import PlySource
    return PlySource(path)


def _obj(path):
    from .obj import ObjSource
    return ObjSource(path)


register_reader("ply", _ply)
register_reader("obj", _obj)


def _las(path):
    from .las import CopcSource, LasSource, is_copc
    return CopcSource(path) if is_copc(path) else LasSource(path)


def _e57(path):
    from .e57 import E57Source
    return E57Source(path)


def _text(path):
    from .text import TextSource
    return TextSource(path)


def _xsidx(path):
    from ..index import IndexedSource
    return IndexedSource(path)


register_reader("las", _las)
register_reader("laz", _las)
register_reader("e57", _e57)
for _ext in ("pts", "xyz", "txt", "csv"):
    register_reader(_ext, _text)
register_reader("xsidx", _xsidx)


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
