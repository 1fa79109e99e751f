"""E57 (ASTM E2807) through pye57 / libE57Format.

Every scan (``data3D`` entry) is read with its pose applied — the rotation
quaternion and translation take the scan's own coordinates into the file's
common frame — and the scans are merged, in file order, into one cloud.
Cartesian and spherical scans both work; points flagged invalid
(``cartesianInvalidState`` / ``sphericalInvalidState``) are left out.

Attributes: ``intensity`` (float32, as stored), ``rgb`` (uint8; scaled down
when the scan's colour limits exceed 255) and ``normal`` (float32, from the
surface-normals extension's ``normalX/Y/Z`` fields, e.g. ``nor:normalX``, turned
by the scan's pose like its points).  A scan without a field that other scans
have gets 0 colour / NaN intensity / zero normals (no orientation) there.

Poses: the E57 standard makes a pose optional, and a file holding a single
scan without one is read in that scan's own coordinates.  With several scans,
a scan without a pose (or a pose missing its rotation or translation) cannot
be placed with the others: that is an error, not a silent identity.

Scans are read one at a time (libE57 reads a scan in one go); clouds up to
:data:`KEEP_POINTS` points stay in memory after the first pass, bigger ones
are re-read scan by scan.
"""
from __future__ import annotations

import os
from typing import List

import numpy as np

from ...errors import XSectionError
from .stream import StreamSource

try:
    import pye57
    from pye57 import libe57
    _IMPORT_ERROR = None
except ImportError as exc:  # pragma: no cover - e.g. the macOS x86_64 extension has no pye57 wheel
    pye57 = libe57 = None
    _IMPORT_ERROR = exc

KEEP_POINTS = 60_000_000


def _msg(exc) -> str:
    s = str(exc).strip()
    return s.splitlines()[0] if s else type(exc).__name__


def _normal_fields(fields):
    """The names of a scan's normal fields (the surface-normals extension: ``<prefix>:normalX``
    and its Y, Z), or None."""
    names = []
    for axis in "XYZ":
        hit = sorted(f for f in fields if f.split(":")[-1] == "normal" + axis and ":" in f)
        if not hit:
            return None
        names.append(hit[0])
    return tuple(names)


class E57Source(StreamSource):
    format = "e57"

    def __init__(self, path: str):
        super().__init__(path)
        name = os.path.basename(path)
        if pye57 is None:  # pragma: no cover - platform without a pye57 wheel
            raise XSectionError(f"cannot read {name}: E57 needs the 'pye57' package, which is not installed "
                                f"here ({_IMPORT_ERROR})")
        try:
            os.fsencode(path).decode("utf-8")
        except UnicodeDecodeError:
            raise XSectionError(f"cannot read {name}: the E57 library takes only UTF-8 file names; "
                                f"rename the file")
        try:
            self._e57 = pye57.E57(path)
            n = self._e57.scan_count
            headers = [self._e57.get_header(i) for i in range(n)]
        except (libe57.E57Exception, RuntimeError, ValueError, KeyError) as exc:
            raise XSectionError(f"malformed E57 file {name}: {_msg(exc)}")
        if n == 0:
            raise XSectionError(f"E57 file {name} holds no scans")
        self._headers = headers
        self._fields = []
        for i, h in enumerate(headers):
            node = h.node
            if node.isDefined("pose"):
                pose = node["pose"]
                for part in ("rotation", "translation"):
                    if not pose.isDefined(part):
                        raise XSectionError(f"E57 file {name}: scan {i + 1} of {n} has a pose without a "
                                            f"{part}; cannot place it")
            elif n > 1:
                raise XSectionError(f"E57 file {name}: scan {i + 1} of {n} has no pose; cannot merge the "
                                    f"scans into one coordinate system")
            f = set(h.point_fields)
            if not ({"cartesianX", "cartesianY", "cartesianZ"} <= f or
                    {"sphericalRange", "sphericalAzimuth", "sphericalElevation"} <= f):
                raise XSectionError(f"E57 file {name}: scan {i + 1} has neither cartesian nor spherical "
                                    f"coordinates")
            self._fields.append(f)
        self._has_rgb = any({"colorRed", "colorGreen", "colorBlue"} <= f for f in self._fields)
        self._has_int = any("intensity" in f for f in self._fields)
        self._normals = [_normal_fields(f) for f in self._fields]
        self._has_normal = any(nf is not None for nf in self._normals)
        self._counts = None
        self._kept = None

    def attribute_names(self):
        return tuple(a for a, ok in (("rgb", self._has_rgb), ("intensity", self._has_int),
                                     ("normal", self._has_normal)) if ok)

    def _read_normals(self, i: int, n: int) -> np.ndarray:
        """The scan's normals (a second pass over its points, which pye57 does not read), its
        invalid points left out as :meth:`_read` leaves them, turned into the file's frame."""
        h, f = self._headers[i], self._fields[i]
        image = self._e57.image_file
        cols = [np.empty(h.point_count, np.float64) for _ in range(3)]
        bufs = libe57.VectorSourceDestBuffer()
        for name, col in zip(self._normals[i], cols):
            bufs.append(libe57.SourceDestBuffer(image, name, col, h.point_count, True, True))
        state = "cartesianInvalidState" if "cartesianX" in f else "sphericalInvalidState"
        flags = None
        if state in f:
            flags = np.empty(h.point_count, np.int8)
            bufs.append(libe57.SourceDestBuffer(image, state, flags, h.point_count, True, True))
        try:
            reader = h.points.reader(bufs)
            reader.read()
            reader.close()
        except (libe57.E57Exception, RuntimeError, ValueError) as exc:
            raise XSectionError(f"cannot read the normals of scan {i + 1} of E57 file "
                                f"{os.path.basename(self.path)}: {_msg(exc)}")
        nrm = np.column_stack(cols)
        if flags is not None:
            nrm = nrm[~flags.astype(bool)]
        if h.has_pose():
            nrm = nrm @ np.asarray(h.rotation_matrix, np.float64).T
        if len(nrm) != n:
            raise XSectionError(f"E57 file {os.path.basename(self.path)}: scan {i + 1} has {len(nrm)} "
                                f"normals for {n} points")
        return nrm.astype(np.float32)

    def _read(self, i: int):
        h = self._headers[i]
        f = self._fields[i]
        try:
            d = self._e57.read_scan(i, intensity="intensity" in f,
                                    colors={"colorRed", "colorGreen", "colorBlue"} <= f,
                                    transform=True, ignore_missing_fields=True)
        except (libe57.E57Exception, RuntimeError, ValueError, KeyError) as exc:
            raise XSectionError(f"cannot read scan {i + 1} of E57 file {os.path.basename(self.path)}: "
                                f"{_msg(exc)}")
        xyz = np.column_stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]]).astype(np.float64)
        attrs = {}
        if self._has_rgb:
            if "colorRed" in d:
                rgb = np.column_stack([d["colorRed"], d["colorGreen"], d["colorBlue"]]).astype(np.float64)
                top = 255.0
                try:
                    lim = h.node["colorLimits"]
                    top = max(float(lim["colorRedMaximum"].value()), 1.0)
                except (libe57.E57Exception, KeyError):
                    top = 255.0 if rgb.size == 0 or rgb.max() <= 255 else 65535.0
                if top > 255.0:
                    rgb = rgb * (255.0 / top)
                attrs["rgb"] = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
            else:
                attrs["rgb"] = np.zeros((len(xyz), 3), np.uint8)
        if self._has_int:
            attrs["intensity"] = (np.asarray(d["intensity"], dtype=np.float32) if "intensity" in d
                                  else np.full(len(xyz), np.nan, np.float32))
        if self._has_normal:
            attrs["normal"] = (self._read_normals(i, len(xyz)) if self._normals[i] is not None
                               else np.zeros((len(xyz), 3), np.float32))
        return xyz, attrs

    def _ensure(self):
        if self._counts is not None:
            return
        counts: List[int] = []
        kept = []
        total = 0
        for i in range(len(self._headers)):
            xyz, attrs = self._read(i)
            counts.append(len(xyz))
            total += len(xyz)
            if kept is not None:
                kept.append((xyz, attrs))
                if total > KEEP_POINTS:
                    kept = None
        self._counts = counts
        self._kept = kept
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def _count(self):
        self._ensure()
        return int(self._starts[-1])

    @property
    def scans(self) -> int:
        return len(self._headers)

    def _blocks(self, start=0, stop=None, attrs=()):
        self._ensure()
        n = self._count()
        stop = n if stop is None else min(int(stop), n)
        for i in range(len(self._headers)):
            s0, s1 = int(self._starts[i]), int(self._starts[i + 1])
            if s1 <= start or s0 >= stop or s1 == s0:
                continue
            xyz, at = self._kept[i] if self._kept is not None else self._read(i)
            a, b = max(start, s0) - s0, min(stop, s1) - s0
            yield s0 + a, xyz[a:b], {k: at[k][a:b] for k in attrs}
