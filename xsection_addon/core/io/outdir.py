"""Atomic output: every file xsection writes goes through here.

* :func:`staged_folder` — a temporary folder beside the target, moved into
  place when the writing succeeds, so a failure leaves nothing half-written.
  Writing into an existing folder replaces the files named and removes files
  of an earlier run that the writer owns (``owned`` glob patterns) but did not
  write this time.  Sections (:func:`~xsection_addon.core.io.export.write_section`),
  series, batches and the analysis commands write through it;
* :func:`write_files` — a dict of files into a folder that way;
* :func:`atomic_path` / :func:`write_file` — one file (SVG, DXF, sheets, JSON),
  written beside its target and renamed into place.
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


@contextmanager
def staged_folder(out_dir: str, owned: Iterable[str] = ()) -> Iterator[str]:
    """A temporary folder beside ``out_dir`` to write into.

    When the block succeeds, every file written there is moved into ``out_dir``
    (replacing a file of the same name); files of an earlier run that match an
    ``owned`` glob pattern (relative, ``/``-separated) and were not written again
    are removed, and so are the folders that leaves empty.  When it fails, the
    temporary folder is removed and ``out_dir`` is untouched.  An OSError
    becomes a one-line :class:`XSectionError`."""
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
        yield tmp
        _move_into(tmp, out_dir, list(owned))
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise XSectionError(f"cannot write to {out_dir}: {exc.strerror or exc}")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _files_under(root: str) -> list:
    return [os.path.relpath(os.path.join(d, n), root).replace(os.sep, "/")
            for d, _, names in os.walk(root) for n in names]


def _move_into(tmp: str, out_dir: str, owned: list) -> None:
    if not os.path.exists(out_dir):
        os.rename(tmp, out_dir)
        return
    written = set(_files_under(tmp))
    for rel in _files_under(out_dir):
        if rel not in written and any(fnmatch.fnmatch(rel, pat) for pat in owned):
            os.remove(os.path.join(out_dir, rel))
            _remove_empty_parents(os.path.dirname(os.path.join(out_dir, rel)), out_dir)
    for rel in sorted(written):
        dst = os.path.join(out_dir, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        os.replace(os.path.join(tmp, rel), dst)
    shutil.rmtree(tmp, ignore_errors=True)


def _remove_empty_parents(folder: str, root: str) -> None:
    while os.path.abspath(folder) != os.path.abspath(root) and not os.listdir(folder):
        os.rmdir(folder)
        folder = os.path.dirname(folder)


def write_files(out_dir: str, files: Dict[str, Blob], owned: Iterable[str] = ()) -> Dict[str, str]:
    """Write ``files`` (relative name → bytes / text / JSON dict) into ``out_dir``
    atomically (:func:`staged_folder`).

    Names may contain one level of sub-folder (``"level_1/overlay.png"``).
    Returns name → absolute path.
    """
    out_dir = os.path.abspath(os.fspath(out_dir))
    with staged_folder(out_dir, owned) as tmp:
        for name, data in files.items():
            path = os.path.join(tmp, name)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as fh:
                fh.write(_bytes(name, data))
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
