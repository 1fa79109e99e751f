"""Atomic output folders for the analysis commands (density, evaluate, densify).

Like :func:`xsection_addon.core.io.export.write_section`: every file is written
into a temporary folder beside the target and moved into place at the end,
so a failure leaves nothing half-written.  Writing into an existing folder
replaces the files named and removes files of an earlier run that this
command owns (``owned`` glob patterns) but did not write this time.
"""
from __future__ import annotations

import fnmatch
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from typing import Dict, Iterable, Iterator, Union

from ..errors import XSectionError

Blob = Union[bytes, str, dict]


def _bytes(name: str, data: Blob) -> bytes:
    if isinstance(data, dict):
        return (json.dumps(data, indent=1, default=_json_default) + "\n").encode()
    if isinstance(data, str):
        return data.encode()
    return bytes(data)


def _json_default(o):
    import numpy as np
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_files(out_dir: str, files: Dict[str, Blob], owned: Iterable[str] = ()) -> Dict[str, str]:
    """Write ``files`` (relative name → bytes / text / JSON dict) into ``out_dir``.

    Names may contain one level of sub-folder (``"level_1/overlay.png"``).
    Returns name → absolute path.
    """
    out_dir = os.path.abspath(os.fspath(out_dir))
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise XSectionError(f"output path exists and is not a directory: {out_dir}")
    parent = os.path.dirname(out_dir)
    try:
        os.makedirs(parent, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out_dir)}.partial-", dir=parent)
    except OSError as exc:
        raise XSectionError(f"cannot write to {parent}: {exc.strerror or exc}")
    try:
        for name, data in files.items():
            path = os.path.join(tmp, name)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as fh:
                fh.write(_bytes(name, data))
        if not os.path.exists(out_dir):
            os.rename(tmp, out_dir)
        else:
            owned = list(owned)
            for root, _, names in os.walk(out_dir):
                for n in names:
                    rel = os.path.relpath(os.path.join(root, n), out_dir).replace(os.sep, "/")
                    if rel not in files and any(fnmatch.fnmatch(rel, pat) for pat in owned):
                        os.remove(os.path.join(root, n))
            for name in files:
                dst = os.path.join(out_dir, name)
                os.makedirs(os.path.dirname(dst), exist_ok=True)
                os.replace(os.path.join(tmp, name), dst)
            shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise XSectionError(f"cannot write to {out_dir}: {exc.strerror or exc}")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {n: os.path.join(out_dir, n) for n in files}


@contextmanager
def atomic_path(path: str) -> Iterator[str]:
    """A temporary name beside ``path`` to write to; renamed to ``path`` when the
    block succeeds, removed when it fails (an OSError becomes a one-line
    :class:`XSectionError`).  Creates the parent folder."""
    path = os.path.abspath(os.fspath(path))
    tmp = path + ".partial"
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        if isinstance(exc, OSError):
            raise XSectionError(f"cannot write {path}: {exc.strerror or exc}")
        raise


def write_file(path: str, data: Blob) -> str:
    """Write one file (bytes / text / JSON dict) atomically; returns its absolute path."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(_bytes(os.path.basename(path), data))
    return os.path.abspath(os.fspath(path))


def ply_bytes(xyz, scalars=None, faces=None, comments=()) -> bytes:
    """The bytes of a binary PLY file (points in file coordinates, optional
    float scalars and triangles), via :func:`~xsection_addon.core.io.readers.ply.write_ply`."""
    from .readers.ply import write_ply
    fd, tmp = tempfile.mkstemp(suffix=".ply")
    os.close(fd)
    try:
        write_ply(tmp, xyz, scalars=scalars, faces=faces, comments=comments)
        with open(tmp, "rb") as fh:
            return fh.read()
    finally:
        os.remove(tmp)
