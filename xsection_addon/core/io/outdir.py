"""Owned, atomic output: every file xsection writes goes through here.

An output folder (``--out``) is **owned**: the command that writes it leaves a marker
file, ``.xsection`` (strict JSON: the kind of result and every file it wrote), and

* it writes only files it created, inside the folder;
* it replaces an earlier result only when that folder carries a marker of the same
  kind and holds nothing the marker does not list (else it refuses, before any
  work: :func:`check_target`); names read from files inside the folder are never
  followed;
* the new result is written into a temporary sibling folder and swapped in with
  **one atomic exchange of the two folders** (``renameat2(RENAME_EXCHANGE)`` on
  Linux, ``renamex_np(RENAME_SWAP)`` on macOS), then the old one is deleted.  A
  process killed at any point leaves the old result or the new one at ``--out``,
  never a mix; its temporary folder is removed by the next run into the same
  parent (:func:`recover`).  Where the system has no exchange the old folder is
  moved aside first and :func:`recover` puts it back if the new one never arrived;
* a failure removes the temporary folder and the parent folders it created, so
  ``section --out a/b/c/<300 characters>`` failing leaves no ``a/b/c``;
* temporary names are short (``.xs-<hash>-<pid>-<random>``), so any legal name
  (up to 255 bytes) works as ``--out``.

:func:`staged_folder` / :func:`write_files` write a folder that way;
:func:`atomic_path` / :func:`write_file` write one file (SVG, DXF, a sheet, a
report) beside its target and rename it into place, and a file written into an
owned folder is added to its marker.

``XSECTION_TEST_KILL_AT=k`` (tests only) kills the process with SIGKILL at the
k-th step of the write sequence (:func:`_step`), to show what an interruption
leaves.
"""
from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import os
import secrets
import shutil
import signal
import sys
import tempfile
import threading
from contextlib import contextmanager
from typing import Dict, Iterable, Iterator, List, Optional, Union

from ..errors import XSectionError

Blob = Union[bytes, str, dict]
#: the marker file of an owned output folder
MARKER = ".xsection"
MARKER_FORMAT = "xsection-output"
#: the longest file or folder name (bytes) and path most file systems take
NAME_MAX = 255
PATH_MAX = 4096
_TMP_PREFIX = ".xs-"


# -- the test hook ---------------------------------------------------------------------
_steps = 0


def _step(name: str) -> None:
    """One step of the write sequence; ``XSECTION_TEST_KILL_AT=k`` kills the process
    at the k-th (tests show what an interruption at each step leaves)."""
    global _steps
    at = os.environ.get("XSECTION_TEST_KILL_AT")
    if not at:
        return
    _steps += 1
    if _steps == int(at):
        sys.stdout.flush()
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGKILL)


# -- bytes ---------------------------------------------------------------------------
def blob_bytes(name: str, data: Blob) -> bytes:
    """The bytes written for ``data``: JSON (strict, NaN as null) for a dict, UTF-8 for text."""
    if isinstance(data, dict):
        # strict JSON: a measurement that could not be made (NaN) is written as null
        return (json.dumps(strict_json(data), indent=1, default=_json_default, allow_nan=False) + "\n").encode()
    if isinstance(data, str):
        return data.encode("utf-8", "replace")   # a file name that is not UTF-8 shows as U+FFFD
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


def strict_json(doc) -> dict:
    """``doc`` with every non-finite float replaced by None (strict JSON has no NaN
    or Infinity): for metadata that may carry a measurement that could not be made."""
    import math

    import numpy as np

    def fix(o):
        if isinstance(o, dict):
            return {k: fix(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [fix(v) for v in o]
        if isinstance(o, np.ndarray):
            return fix(o.tolist())
        if isinstance(o, (float, np.floating)):
            return float(o) if math.isfinite(o) else None
        if isinstance(o, np.integer):
            return int(o)
        return o
    return fix(doc)


# -- names ---------------------------------------------------------------------------
def check_name(path: str, what: str = "output") -> str:
    """The absolute form of ``path``, refused (one line) when it holds a NUL or a
    component or the whole is longer than the file system takes."""
    path = os.fspath(path)
    if "\0" in path:
        raise XSectionError(f"the {what} path holds a NUL character: {path!r}")
    if not path:
        raise XSectionError(f"the {what} path is empty")
    full = os.path.abspath(path)
    raw = os.fsencode(full)
    if len(raw) >= PATH_MAX:
        raise XSectionError(f"the {what} path is too long ({len(raw)} bytes): {path!r}")
    for part in raw.split(b"/"):
        if len(part) > NAME_MAX:
            raise XSectionError(f"the {what} path has a name longer than {NAME_MAX} bytes "
                                f"({len(part)}): {os.fsdecode(part)[:40]!r}...")
    return full


def check_member(name: str) -> str:
    """A file name inside an output folder: relative, no ``..``, no NUL."""
    n = str(name).replace(os.sep, "/")
    parts = n.split("/")
    if not n or "\0" in n or n.startswith("/") or any(p in ("", ".", "..") for p in parts) \
            or any(len(os.fsencode(p)) > NAME_MAX for p in parts):
        raise XSectionError(f"not a file name inside the output folder: {name!r}")
    return n


def _tmp_tag(target: str) -> str:
    return _TMP_PREFIX + hashlib.sha1(os.fsencode(os.path.basename(target))).hexdigest()[:8] + "-"


def _new_tmp_name(target: str, suffix: str) -> str:
    return os.path.join(os.path.dirname(target),
                        f"{_tmp_tag(target)}{os.getpid()}-{secrets.token_hex(3)}{suffix}")


# -- the marker ----------------------------------------------------------------------
def read_marker(folder: str) -> Optional[dict]:
    """The marker of ``folder`` (None when it has none or a damaged one)."""
    try:
        with open(os.path.join(folder, MARKER), "rb") as fh:
            doc = json.loads(fh.read().decode("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != MARKER_FORMAT or not isinstance(doc.get("files"), list) \
            or not all(isinstance(f, str) for f in doc["files"]):
        return None
    return doc


def _files_under(root: str) -> List[str]:
    out = []
    for d, dirs, names in os.walk(root):
        for n in names:
            out.append(os.path.relpath(os.path.join(d, n), root).replace(os.sep, "/"))
    return sorted(out)


def _write_marker(folder: str, kind: str, files: Iterable[str]) -> None:
    from ... import __version__
    doc = {"format": MARKER_FORMAT, "kind": kind, "xsection_version": __version__,
           "files": sorted(f for f in set(files) if f != MARKER)}
    tmp = os.path.join(folder, MARKER + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, os.path.join(folder, MARKER))


def check_target(out_dir: str, kind: str) -> str:
    """Refuse (one line) an output folder this command may not write: a bad name, a
    file in its place, or an existing folder that is not empty and is not a result
    of the same kind whose marker lists everything in it.  Returns the absolute path.
    Commands call it before any work; :func:`staged_folder` again before the swap."""
    target = check_name(out_dir)
    if os.path.lexists(target) and not os.path.isdir(target):
        raise XSectionError(f"output path exists and is not a directory: {target}")
    if os.path.isdir(target):
        try:
            # the marker and temporaries of xsection's own interrupted writes are not foreign
            present = [f for f in _files_under(target)
                       if f not in (MARKER, MARKER + ".tmp") and not os.path.basename(f).startswith(_TMP_PREFIX)]
            empty = not os.listdir(target)
        except OSError as exc:
            raise XSectionError(f"cannot read the output folder {target}: {exc.strerror or exc}")
        if empty:
            return target
        marker = read_marker(target)
        if marker is None:
            raise XSectionError(f"{target} exists and is not an xsection result (no {MARKER} marker): "
                                f"choose a new or empty --out")
        if marker.get("kind") != kind:
            raise XSectionError(f"{target} holds a {marker.get('kind')} result, not a {kind}: "
                                f"choose a new or empty --out")
        foreign = sorted(set(present) - set(marker["files"]))
        if foreign:
            raise XSectionError(f"{target} holds files xsection did not write ({foreign[0]}"
                                f"{f' and {len(foreign) - 1} more' if len(foreign) > 1 else ''}): "
                                f"move them or choose a new --out")
    return target


# -- the exchange ----------------------------------------------------------------------
def _exchange(a: str, b: str) -> bool:
    """Swap the folders ``a`` and ``b`` atomically; False where the system cannot."""
    if os.environ.get("XSECTION_TEST_NO_EXCHANGE"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:  # pragma: no cover
        return False
    fa, fb = os.fsencode(a), os.fsencode(b)
    if hasattr(libc, "renameat2"):                    # Linux (glibc 2.28+)
        r = libc.renameat2(-100, fa, -100, fb, 2)     # AT_FDCWD, RENAME_EXCHANGE
    elif hasattr(libc, "renamex_np"):                 # pragma: no cover - macOS
        r = libc.renamex_np(fa, fb, 0x2)              # RENAME_SWAP
    else:                                             # pragma: no cover
        return False
    if r == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(e, os.strerror(e), b)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    return True


def recover(target: str) -> None:
    """Clean up after an interrupted write into ``target``: remove the temporary
    folders and files of dead processes beside it, and put an old result that was
    moved aside back where no new one arrived (systems without an exchange)."""
    target = os.path.abspath(target)
    parent = os.path.dirname(target)
    tag = _tmp_tag(target)
    try:
        names = [n for n in os.listdir(parent) if n.startswith(tag)]
    except OSError:
        return
    for n in sorted(names, key=lambda x: not x.endswith(".old")):
        try:
            pid = int(n[len(tag):].split("-", 1)[0])
        except ValueError:
            continue
        if _pid_alive(pid):
            continue
        path = os.path.join(parent, n)
        if n.endswith(".old") and not os.path.lexists(target):
            os.rename(path, target)
        elif os.path.isdir(path):
            _remove_tree(path)
        else:
            try:
                os.remove(path)
            except OSError:
                pass


def _remove_tree(path: str) -> None:
    """Remove a folder (or a link to one, not what it points to)."""
    if os.path.islink(path):
        os.unlink(path)
    else:
        shutil.rmtree(path, ignore_errors=True)


def _make_parents(folder: str) -> List[str]:
    """Create ``folder`` and its missing parents; the ones created, deepest first."""
    made = []
    p = folder
    while not os.path.isdir(p):
        if os.path.lexists(p):
            raise XSectionError(f"cannot write below {p}: it is not a directory")
        made.append(p)
        p = os.path.dirname(p)
    for d in reversed(made):
        os.mkdir(d)
    return made


def _remove_made(made: List[str]) -> None:
    for d in made:  # deepest first
        try:
            os.rmdir(d)
        except OSError:
            break


def _oserror(target: str, exc: OSError) -> XSectionError:
    return XSectionError(f"cannot write to {target}: {exc.strerror or exc}")


@contextmanager
def staged_folder(out_dir: str, kind: str = "files") -> Iterator[str]:
    """A temporary folder beside ``out_dir`` to write the whole result into.

    When the block succeeds the folder gets its marker (``kind``, every file in it)
    and takes ``out_dir``'s place in one exchange (see the module docstring); the
    earlier result is deleted.  When it fails, the temporary folder and any parent
    folders made for it are removed and ``out_dir`` is untouched.  An OSError
    becomes a one-line :class:`XSectionError`."""
    target = check_target(out_dir, kind)
    parent = os.path.dirname(target)
    try:
        made = _make_parents(parent)
    except OSError as exc:
        raise _oserror(target, exc)
    tmp = None
    try:
        recover(target)
        tmp = _new_tmp_name(target, "")
        os.mkdir(tmp)
        yield tmp
        _write_marker(tmp, kind, _files_under(tmp))
        _step("marked")
        _commit(tmp, target, kind)
        tmp = None
    except OSError as exc:
        raise _oserror(target, exc)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            _remove_made(made)


def _commit(tmp: str, target: str, kind: str) -> None:
    if not os.path.lexists(target):
        os.rename(tmp, target)
        _step("renamed")
        return
    check_target(target, kind)                   # nothing foreign arrived meanwhile
    if _exchange(tmp, target):
        _step("exchanged")
        _remove_tree(tmp)                        # tmp now holds the old result
        _step("cleaned")
        return
    old = _new_tmp_name(target, ".old")
    os.rename(target, old)
    _step("moved-aside")
    os.rename(tmp, target)
    _step("renamed")
    _remove_tree(old)
    _step("cleaned")


def write_files(out_dir: str, files: Dict[str, Blob], kind: str = "files") -> Dict[str, str]:
    """Write ``files`` (relative name → bytes / text / JSON dict) as the whole content
    of ``out_dir``, atomically (:func:`staged_folder`).

    Names may contain sub-folders (``"level_1/overlay.png"``).  Returns name →
    absolute path.
    """
    names = {check_member(n): n for n in files}
    target = check_target(out_dir, kind)
    with staged_folder(target, kind) as tmp:
        for rel, name in names.items():
            path = os.path.join(tmp, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as fh:
                fh.write(blob_bytes(name, files[name]))
            _step("file")
    return {n: os.path.join(target, rel) for rel, n in names.items()}


_pending = threading.local()


@contextmanager
def transaction() -> Iterator[None]:
    """Files written with :func:`atomic_path` / :func:`write_file` inside the block
    are renamed into place together when it ends well, and none of them when it fails
    (a command that writes several named files — SVG and DXF, PDF and PNG — writes
    all of them or nothing).  Nested blocks join the outer one."""
    if getattr(_pending, "items", None) is not None:
        yield
        return
    _pending.items = []
    try:
        yield
        items, _pending.items = _pending.items, None
        for tmp, path, made in items:
            _finish(tmp, path)
    except BaseException:
        items, _pending.items = _pending.items or [], None
        for tmp, path, made in reversed(items):
            if os.path.lexists(tmp):
                os.remove(tmp)
            if not os.path.exists(path):
                _remove_made(made)
        raise
    finally:
        _pending.items = None


def _finish(tmp: str, path: str) -> None:
    os.replace(tmp, path)
    _step("replaced")
    folder = os.path.dirname(path)
    marker = read_marker(folder)
    if marker is not None and os.path.basename(path) not in marker["files"]:
        _write_marker(folder, marker.get("kind", "files"), marker["files"] + [os.path.basename(path)])


@contextmanager
def atomic_path(path: str) -> Iterator[str]:
    """A temporary name beside ``path`` to write to; renamed to ``path`` when the
    block succeeds, removed (with the parent folders made for it) when it fails; an
    OSError becomes a one-line :class:`XSectionError`.  A file written into an owned
    folder is added to its marker."""
    path = check_name(path)
    if os.path.isdir(path):
        raise XSectionError(f"cannot write {path}: it is a directory")
    folder = os.path.dirname(path)
    try:
        made = _make_parents(folder)
    except OSError as exc:
        raise XSectionError(f"cannot write {path}: {exc.strerror or exc}")
    recover(path)
    tmp = _new_tmp_name(path, ".tmp")
    try:
        yield tmp
        _step("written")
        pending = getattr(_pending, "items", None)
        if pending is not None:
            pending.append((tmp, path, made))
        else:
            _finish(tmp, path)
    except BaseException as exc:
        if os.path.lexists(tmp):
            os.remove(tmp)
        if not os.path.exists(path):
            _remove_made(made)
        if isinstance(exc, OSError):
            raise XSectionError(f"cannot write {path}: {exc.strerror or exc}")
        raise


def write_file(path: str, data: Blob) -> str:
    """Write one file (bytes / text / JSON dict) atomically; returns its absolute path."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(blob_bytes(os.path.basename(path), data))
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
