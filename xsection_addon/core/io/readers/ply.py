"""PLY reader (binary little/big endian and ASCII) built on ``plyfile``.

Binary vertex data is memory-mapped read-only, so opening an 18M-point file
costs a header parse and a section reads only the columns it needs.  ASCII
vertex data (plyfile parses ASCII in a Python loop) is read with NumPy's C
text parser instead: 14× faster on a 300k-point xyz+rgb file (5.4 s against
0.38 s, measured here), same values.

Faces (``vertex_indices`` or ``vertex_index`` lists) are kept and
fan-triangulated; they serve the mesh-based evaluation.
"""
from __future__ import annotations

import io
import os
from typing import Dict, List, Optional, Tuple

import numpy as np

from ...cloud import CloudSource
from ...errors import XSectionError

try:  # plyfile is a pure-Python dependency, bundled with the extension
    import plyfile
except ImportError as exc:  # pragma: no cover - environment problem
    raise ImportError("xsection needs the 'plyfile' package to read PLY files") from exc

#: how attribute arrays are recognised from PLY property names
_COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"),
                 ("diffuse_red", "diffuse_green", "diffuse_blue"))
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_INTENSITY_NAMES = ("intensity", "scalar_intensity", "scalar_Intensity", "Intensity")
_FACE_LISTS = ("vertex_indices", "vertex_index")


def _truncated(elt_name: str, declared: int, found: int) -> XSectionError:
    return XSectionError(
        f"truncated PLY: the header declares {declared} '{elt_name}' records "
        f"but the data ends after {found}")


class PlySource(CloudSource):
    format = "ply"

    def __init__(self, path: str):
        super().__init__(path)
        with open(path, "rb") as f:
            try:
                header = plyfile.PlyData._parse_header(f)
            except plyfile.PlyHeaderParseError as exc:
                raise XSectionError(f"malformed PLY header in {os.path.basename(path)}: {exc}")
            except (UnicodeDecodeError, ValueError) as exc:
                raise XSectionError(f"malformed PLY header in {os.path.basename(path)}: {exc}")
            data_offset = f.tell()
        self.text = header.text
        self.byte_order = header.byte_order
        names = [e.name for e in header.elements]
        if "vertex" not in names:
            raise XSectionError(f"PLY file {os.path.basename(path)} has no 'vertex' element")
        vprops = [p.name for p in header["vertex"].properties]
        for c in "xyz":
            if c not in vprops:
                raise XSectionError(f"PLY vertex element has no '{c}' property "
                                    f"(properties: {', '.join(vprops)})")
        self._check_counts(header, os.path.getsize(path) - data_offset)
        self._faces: Optional[np.ndarray] = None
        self._face_raw = None
        if self.text:
            self._vertex, self._face_raw = self._read_ascii(header, data_offset)
        else:
            self._vertex, self._face_raw = self._read_binary()
        self._cols = (self._vertex["x"], self._vertex["y"], self._vertex["z"])
        self._attr_map = self._map_attributes(vprops)

    def _check_counts(self, header, data_bytes: int) -> None:
        """Every element count of the header against the bytes that follow it, before
        anything is allocated: a negative count or more records than the file can hold
        is one line (binary: the records' size; ASCII: two characters a value)."""
        need = 0
        for elt in header.elements:
            if elt.count < 0:
                raise XSectionError(f"malformed PLY header in {os.path.basename(self.path)}: "
                                    f"element '{elt.name}' has a negative count ({elt.count})")
            if self.text:
                per = 2 * max(1, len(elt.properties))
            else:
                per = sum(np.dtype(p.len_dtype).itemsize if isinstance(p, plyfile.PlyListProperty)
                          else np.dtype(p.val_dtype).itemsize for p in elt.properties)
            need += elt.count * max(per, 1)
            if need > data_bytes:
                raise XSectionError(
                    f"truncated PLY: the header of {os.path.basename(self.path)} declares {elt.count} "
                    f"'{elt.name}' records, more than its {data_bytes} bytes of data can hold")

    # -- reading --------------------------------------------------------------
    def _read_binary(self):
        attempts = ({"face": {n: 3 for n in _FACE_LISTS}},
                    {"face": {n: 4 for n in _FACE_LISTS}}, {})
        last = None
        for known in attempts:
            try:
                ply = plyfile.PlyData.read(self.path, mmap="r", known_list_len=known)
                break
            except plyfile.PlyElementParseError as exc:
                # with assumed list lengths a face element may fail either way: try the next layout
                if known and exc.element is not None and exc.element.name == "face":
                    last = exc
                    continue
                if "early end-of-file" in str(exc.message):
                    raise _truncated(exc.element.name, exc.element.count, exc.row or 0)
                raise XSectionError(f"malformed PLY data in {os.path.basename(self.path)}: {exc}")
            except (ValueError, TypeError) as exc:
                raise XSectionError(f"malformed PLY data in {os.path.basename(self.path)}: {exc}")
        else:  # pragma: no cover - the last attempt has no known lengths
            raise XSectionError(f"malformed PLY data: {last}")
        face = None
        if "face" in [e.name for e in ply.elements]:
            face = ply["face"].data
        return ply["vertex"].data, face

    def _read_ascii(self, header, data_offset):
        vertex = None
        face = None
        with open(self.path, "rb") as fb:
            fb.seek(data_offset)
            f = io.TextIOWrapper(fb, "ascii", errors="replace")
            for elt in header.elements:
                has_list = any(isinstance(p, plyfile.PlyListProperty) for p in elt.properties)
                if not has_list:
                    dtype = elt.dtype("=")
                    if elt.count == 0:
                        arr = np.zeros(0, dtype=dtype)
                    else:
                        try:
                            vals = np.loadtxt(f, dtype=np.float64, max_rows=elt.count, ndmin=2,
                                              comments=None)
                        except ValueError as exc:
                            raise XSectionError(f"malformed ASCII PLY '{elt.name}' data: {exc}")
                        if len(vals) < elt.count:
                            raise _truncated(elt.name, elt.count, len(vals))
                        if vals.shape[1] != len(elt.properties):
                            raise XSectionError(
                                f"malformed ASCII PLY: '{elt.name}' rows have {vals.shape[1]} "
                                f"values, the header declares {len(elt.properties)}")
                        arr = np.empty(elt.count, dtype=dtype)
                        for k, p in enumerate(elt.properties):
                            arr[p.name] = vals[:, k]
                else:
                    arr = self._read_ascii_lists(f, elt)
                if elt.name == "vertex":
                    vertex = arr
                elif elt.name == "face":
                    face = arr
        return vertex, face

    @staticmethod
    def _read_ascii_lists(f, elt):
        rows: List[list] = []
        for k in range(elt.count):
            line = f.readline()
            if not line:
                raise _truncated(elt.name, elt.count, k)
            tokens = line.split()
            rec = []
            pos = 0
            try:
                for p in elt.properties:
                    if isinstance(p, plyfile.PlyListProperty):
                        n = int(tokens[pos])
                        rec.append(np.array(tokens[pos + 1:pos + 1 + n], dtype=np.int64))
                        if len(rec[-1]) != n:
                            raise IndexError
                        pos += 1 + n
                    else:
                        rec.append(float(tokens[pos]))
                        pos += 1
            except (IndexError, ValueError):
                raise XSectionError(f"malformed ASCII PLY: '{elt.name}' record {k} does not match the header")
            rows.append(rec)
        names = [p.name for p in elt.properties]
        out = {n: [r[i] for r in rows] for i, n in enumerate(names)}
        return out

    # -- attributes -------------------------------------------------------------
    def _map_attributes(self, vprops) -> Dict[str, Tuple[str, ...]]:
        present = set(vprops)
        amap: Dict[str, Tuple[str, ...]] = {}
        for names in _COLOUR_NAMES:
            if set(names) <= present:
                amap["rgb"] = names
                break
        for names in _NORMAL_NAMES:
            if set(names) <= present:
                amap["normal"] = names
                break
        for n in _INTENSITY_NAMES:
            if n in present:
                amap["intensity"] = (n,)
                break
        used = {"x", "y", "z", "alpha", "a"} | {n for v in amap.values() for n in v}
        for n in vprops:
            if n in used:
                continue
            key = n[len("scalar_"):] if n.startswith("scalar_") else n
            key = key.lower()
            if key not in amap:
                amap[key] = (n,)
        return amap

    def _columns(self):
        return self._cols

    def _gather_columns(self, index):
        rec = np.take(self._vertex, index)  # whole records: one pass over the file
        return rec["x"], rec["y"], rec["z"]

    def attribute_names(self):
        return tuple(self._attr_map)

    def attribute(self, name, index=None):
        props = self._attr_map[name]
        v = self._vertex
        cols = [np.asarray(v[p] if index is None else v[p][index]) for p in props]
        if name == "rgb":
            arr = np.stack(cols, axis=1)
            if arr.dtype.kind == "f":
                scale = 255.0 if np.nanmax(arr, initial=0) <= 1.0 else 1.0
                arr = np.clip(arr * scale, 0, 255)
            elif arr.dtype.itemsize > 1:
                arr = arr >> (8 * (arr.dtype.itemsize - 1))
            return arr.astype(np.uint8)
        if name == "normal":
            return np.stack(cols, axis=1).astype(np.float32)
        return cols[0].astype(np.float32)

    def faces(self):
        if self._faces is None and self._face_raw is not None:
            faces = _triangulate(self._face_raw)
            n = len(self._cols[0])
            if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= n):
                raise XSectionError(f"malformed PLY {os.path.basename(self.path)}: a face refers to a vertex "
                                    f"that does not exist (the file has {n})")
            self._faces = faces
        return self._faces


def fan(polys: np.ndarray) -> np.ndarray:
    """Fan-triangulate (F, k) polygons into (F·(k−2), 3) triangles, face by face."""
    k = polys.shape[1]
    j = np.arange(1, k - 1)
    tri = np.stack([np.repeat(polys[:, :1], k - 2, axis=1), polys[:, j], polys[:, j + 1]], axis=2)
    return tri.reshape(-1, 3)


def _triangulate(face) -> Optional[np.ndarray]:
    """Fan-triangulate a PLY face element into (M, 3) int64 triangles."""
    names = face.dtype.names if hasattr(face, "dtype") else tuple(face)
    name = next((n for n in _FACE_LISTS if n in names), None)
    if name is None:
        return None
    lists = face[name]
    if isinstance(lists, np.ndarray) and lists.dtype != object and lists.ndim == 2:
        polys = [np.asarray(lists, dtype=np.int64)]  # fixed-length (memory-mapped)
    else:
        by_len: Dict[int, list] = {}
        for poly in lists:
            by_len.setdefault(len(poly), []).append(poly)
        polys = [np.asarray(v, dtype=np.int64) for n, v in sorted(by_len.items()) if n >= 3]
    tris = []
    for p in polys:
        if p.size == 0:
            continue
        tris.append(fan(p))
    if not tris:
        return np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(tris, axis=0)


_PLY_TYPES = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int", "u4": "uint",
              "i2": "short", "u2": "ushort"}


def write_ply(path: str, xyz, rgb=None, normals=None, scalars=None, faces=None,
              binary: bool = True, byte_order: str = "<", double: bool = False,
              comments=()) -> None:
    """Write points (and optional polygons) as PLY.

    Used by the synthetic generators and the benchmarks; the header and the
    layout are the common ones (``vertex`` x/y/z, nx/ny/nz, red/green/blue,
    extra float scalars; ``face`` ``vertex_indices`` as ``list uchar int``),
    which plyfile, CloudCompare and Blender all read.
    """
    xyz = np.asarray(xyz)
    n = len(xyz)
    bo = "<" if byte_order in ("<", "little") else ">"
    ct = "f8" if double else "f4"
    fields = [("x", ct), ("y", ct), ("z", ct)]
    if normals is not None:
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    for name in (scalars or {}):
        fields.append((name, "f4"))
    v = np.empty(n, dtype=[(nm, bo + t) for nm, t in fields])
    v["x"], v["y"], v["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if normals is not None:
        v["nx"], v["ny"], v["nz"] = normals[:, 0], normals[:, 1], normals[:, 2]
    if rgb is not None:
        v["red"], v["green"], v["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    for name, arr in (scalars or {}).items():
        v[name] = arr
    fmt = ("binary_little_endian" if bo == "<" else "binary_big_endian") if binary else "ascii"
    lines = ["ply", f"format {fmt} 1.0"] + [f"comment {c}" for c in comments]
    lines.append(f"element vertex {n}")
    lines += [f"property {_PLY_TYPES[t]} {nm}" for nm, t in fields]
    if faces is not None:
        faces = np.asarray(faces, dtype=np.int64)
        lines += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")
    with open(path, "wb") as f:
        f.write(header)
        if binary:
            f.write(v.tobytes())
            if faces is not None:
                k = faces.shape[1]
                fa = np.empty(len(faces), dtype=[("n", "u1"), ("i", bo + "i4", (k,))])
                fa["n"] = k
                fa["i"] = faces
                f.write(fa.tobytes())
        else:
            cols = [v[nm] for nm, _ in fields]
            fmts = ["%.9g" if t.startswith("f") else "%d" for _, t in fields]
            np.savetxt(f, np.column_stack([c.astype(np.float64) for c in cols]) if n else
                       np.zeros((0, len(fields))), fmt=fmts)
            if faces is not None:
                k = faces.shape[1]
                np.savetxt(f, np.column_stack([np.full(len(faces), k), faces]), fmt="%d")
