"""Valid inputs of every format, and the mutators that damage them.

Every base input is made here, deterministically (fixed seeds), once per process
(:func:`base_file`): a small room cloud (four walls and a floor, a few thousand
points) written as PLY binary/ASCII, OBJ, XYZ/PTS/CSV/TXT, E57, LAS, LAZ, COPC and
a ``.xsidx`` index, a box mesh with faces (PLY/OBJ) for ``evaluate``/``densify``,
and a section folder (``section`` run in-process) for ``vector``/``sheet``/
``backdrop``.

A mutation is a small JSON-able tuple, ``(op, *args)``, drawn by the strategies
of :mod:`.cases` and applied by :func:`mutate` — byte-level (truncate, flip,
insert, zero, append) for every format, and structure-aware for each one (PLY
header counts and types, OBJ/text values, LAS/LAZ/COPC header and VLR fields,
``.xsidx`` header and metadata, section.json keys, damaged PNGs).
"""
from __future__ import annotations

import json
import os
import re
import struct
import tempfile
from functools import lru_cache
from typing import Dict, List, Sequence, Tuple

import numpy as np

#: the formats a cloud can be given in (the extension is the format)
CLOUD_FORMATS = ("ply", "ply_ascii", "obj", "xyz", "pts", "csv", "txt", "e57", "las", "laz", "copc", "xsidx")
#: the formats owned by the LAS/LAZ/index readers
LAS_FORMATS = ("las", "laz", "copc", "xsidx")
#: mesh formats (faces kept) for evaluate / densify
MESH_FORMATS = ("ply", "ply_ascii", "obj")

#: special numbers every value mutator picks from
SPECIAL = ("nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-1", "1e30", "-0", "1e9", "3.4e38")


def extension(fmt: str) -> str:
    return {"ply_ascii": "ply", "copc": "copc.laz"}.get(fmt, fmt)


# -- base data -----------------------------------------------------------------------
def room_points(seed: int = 0, spacing: float = 0.1, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Jittered samples on the four walls (0.3 m thick, around 4 x 3 m) and the floor
    of a 2.4 m high room: a section at z=1 has closed wall outlines."""
    rng = np.random.default_rng(seed)
    pts = []
    walls = [((-0.3, -0.3), (4.3, 0.0)), ((-0.3, 3.0), (4.3, 3.3)), ((-0.3, 0.0), (0.0, 3.0)),
             ((4.0, 0.0), (4.3, 3.0))]
    for (x0, y0), (x1, y1) in walls:
        for fixed, lo, hi, axis in ((y0, x0, x1, 0), (y1, x0, x1, 0), (x0, y0, y1, 1), (x1, y0, y1, 1)):
            n = max(2, int((hi - lo) / spacing))
            m = int(2.4 / spacing)
            a = lo + (np.arange(n)[:, None] + rng.random((n, m))) * (hi - lo) / n
            z = (np.arange(m)[None, :] + rng.random((n, m))) * 2.4 / m
            p = np.empty((n * m, 3))
            p[:, axis] = a.ravel()
            p[:, 1 - axis] = fixed
            p[:, 2] = z.ravel()
            pts.append(p)
    fx, fy = np.meshgrid(np.arange(-0.3, 4.3, spacing * 3), np.arange(-0.3, 3.3, spacing * 3))
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], axis=1)
    pts.append(floor + rng.normal(0, 0.003, floor.shape))
    return np.concatenate(pts) + np.asarray(offset, float)


def box_mesh(n: int = 12) -> Tuple[np.ndarray, np.ndarray]:
    """A closed, triangulated box (2 x 1.5 x 1.2 m), ``n`` x ``n`` quads per face:
    vertices dense enough for a point section, faces for the exact one."""
    verts: List[np.ndarray] = []
    faces: List[np.ndarray] = []
    size = np.array([2.0, 1.5, 1.2])
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        g = np.linspace(0, 1, n + 1)
        ga, gb = np.meshgrid(g, g, indexing="ij")
        for side in (0.0, 1.0):
            p = np.zeros(((n + 1) ** 2, 3))
            p[:, a], p[:, b], p[:, axis] = ga.ravel(), gb.ravel(), side
            base = sum(len(v) for v in verts)
            ij = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
            q = np.stack([ij[:-1, :-1].ravel(), ij[1:, :-1].ravel(), ij[1:, 1:].ravel(), ij[:-1, 1:].ravel()], 1)
            if (side == 1.0) == (axis == 1):
                q = q[:, ::-1]
            faces.append(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]) + base)
            verts.append(p * size)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int64)


def _tmpfile(suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix, prefix="xsfuzz-")
    os.close(fd)
    return path


def _read_and_remove(path: str) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        if os.path.exists(path):
            os.remove(path)


def _text_cloud(xyz: np.ndarray, fmt: str, rgb: np.ndarray) -> bytes:
    if fmt == "pts":
        inten = (np.arange(len(xyz)) % 4096 - 2048).astype(float)
        body = np.column_stack([xyz, inten, rgb])
        lines = [f"{len(xyz)}"] + ["%.4f %.4f %.4f %d %d %d %d" % tuple(r) for r in body]
    elif fmt == "csv":
        lines = ["x,y,z,red,green,blue"] + ["%.4f,%.4f,%.4f,%d,%d,%d" % (*p, *c) for p, c in zip(xyz, rgb)]
    elif fmt == "txt":
        lines = ["//X Y Z R G B"] + ["%.4f %.4f %.4f %d %d %d" % (*p, *c) for p, c in zip(xyz, rgb)]
    else:
        lines = ["%.4f %.4f %.4f" % tuple(p) for p in xyz]
    return ("\n".join(lines) + "\n").encode()


@lru_cache(maxsize=None)
def base_file(fmt: str, variant: str = "local", mesh: bool = False) -> bytes:
    """The bytes of a valid file of ``fmt``: the room cloud (``variant`` ``local`` or
    ``utm``: the same room at UTM coordinates), or the box mesh (``mesh``)."""
    offset = (512000.0, 5401000.0, 200.0) if variant == "utm" else (0.0, 0.0, 0.0)
    if mesh:
        xyz, faces = box_mesh()
        xyz = xyz + np.asarray(offset)
    else:
        xyz, faces = room_points(offset=offset), None
    rgb = (np.abs(np.sin(np.arange(len(xyz))[:, None] * [0.1, 0.2, 0.3])) * 255).astype(np.uint8)
    if fmt in ("ply", "ply_ascii"):
        from xsection_addon.core.io.readers.ply import write_ply
        path = _tmpfile(".ply")
        write_ply(path, xyz, rgb=rgb, faces=faces, binary=fmt == "ply", double=variant == "utm")
        return _read_and_remove(path)
    if fmt == "obj":
        lines = ["# xsection fuzz"] + ["v %.6f %.6f %.6f" % tuple(p) for p in xyz]
        if faces is not None:
            lines += ["f %d %d %d" % tuple(f + 1) for f in faces]
        return ("\n".join(lines) + "\n").encode()
    if fmt in ("xyz", "pts", "csv", "txt"):
        return _text_cloud(xyz, fmt, rgb)
    if fmt == "e57":
        import pye57
        path = _tmpfile(".e57")
        os.remove(path)
        e = pye57.E57(path, mode="w")
        e.write_scan_raw({"cartesianX": xyz[:, 0] - offset[0], "cartesianY": xyz[:, 1] - offset[1],
                          "cartesianZ": xyz[:, 2] - offset[2],
                          "intensity": np.linspace(0, 1, len(xyz)).astype(np.float32)},
                         rotation=np.array([1.0, 0, 0, 0]), translation=np.asarray(offset, float))
        e.close()
        return _read_and_remove(path)
    if fmt in ("las", "laz"):
        from xsection_addon.core.io.readers.las import write_las
        path = _tmpfile("." + fmt)
        write_las(path, [(xyz, {"rgb": rgb})], rgb=True)
        return _read_and_remove(path)
    if fmt == "copc":
        from xsection_addon.core.io.readers.las import write_copc
        path = _tmpfile(".copc.laz")
        write_copc(path, xyz, rgb=rgb, node_points=1500, max_depth=3)
        return _read_and_remove(path)
    if fmt == "xsidx":
        from xsection_addon.core.io import index as ix
        from xsection_addon.core.io.readers import open_cloud
        src_path = _tmpfile(".ply")
        with open(src_path, "wb") as fh:
            fh.write(base_file("ply", variant))
        out = _tmpfile(".xsidx")
        os.remove(out)
        try:
            ix.build_index(open_cloud(src_path), out, keep_order=False)
        finally:
            os.remove(src_path)
        return _read_and_remove(out)
    raise ValueError(f"unknown fuzz format {fmt}")


@lru_cache(maxsize=None)
def base_section(plane: str = "z=1.0", backdrop: bool = False) -> Dict[str, bytes]:
    """The files of a valid section folder of the room cloud (no stage images), made
    in-process; with ``backdrop`` also backdrop.png/json (a vertical section)."""
    from xsection_addon.core.drawings.backdrop import backdrop_files, make_backdrop
    from xsection_addon.core.io.export import write_section
    from xsection_addon.core.section.params import SectionParams
    from xsection_addon.core.section.pipeline import run_section
    from xsection_addon.core.section.plane import parse_plane
    src = _tmpfile(".ply")
    with open(src, "wb") as fh:
        fh.write(base_file("ply"))
    out = tempfile.mkdtemp(prefix="xsfuzz-sec-")
    try:
        p = parse_plane(plane)
        res = run_section(src, p, SectionParams(pixel=0.04))
        extra = backdrop_files(make_backdrop(src, p, res.frame, 5.0, "depth", 0.4, 1)) if backdrop else {}
        write_section(res, os.path.join(out, "s"), stages=False, extra_files=extra)
        files = {}
        for name in sorted(os.listdir(os.path.join(out, "s"))):
            with open(os.path.join(out, "s", name), "rb") as fh:
                files[name] = fh.read()
        return files
    finally:
        os.remove(src)
        import shutil
        shutil.rmtree(out, ignore_errors=True)


# -- mutators ------------------------------------------------------------------------
def _frac_pos(data: bytes, frac: float) -> int:
    return int(min(max(frac, 0.0), 1.0) * max(len(data) - 1, 0))


def _generic(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "truncate":
        return data[:_frac_pos(data, args[0])]
    if op == "truncate_at":
        return data[:int(args[0])]
    if op == "flip":
        out = bytearray(data)
        if not out:
            return data
        for k in range(int(args[1])):
            pos = (_frac_pos(data, args[0]) + k * 7919) % len(out)
            out[pos] ^= int(args[2]) or 0xFF
        return bytes(out)
    if op == "zero":
        p = _frac_pos(data, args[0])
        n = int(args[1])
        return data[:p] + b"\0" * n + data[p + n:]
    if op == "insert":
        p = _frac_pos(data, args[0])
        return data[:p] + bytes.fromhex(args[1]) + data[p:]
    if op == "append":
        return data + bytes.fromhex(args[0])
    if op == "empty":
        return b""
    if op == "duplicate":
        p = _frac_pos(data, args[0])
        return data[:p] + data[p:p + int(args[1])] * 3 + data[p:]
    raise KeyError(op)


GENERIC_OPS = ("truncate", "truncate_at", "flip", "zero", "insert", "append", "empty", "duplicate")


def _ply_header(data: bytes):
    end = data.find(b"end_header")
    if end < 0:
        return None, data, b""
    nl = data.find(b"\n", end)
    nl = len(data) if nl < 0 else nl + 1
    return data[:nl].decode("latin-1"), data[:nl], data[nl:]


def _ply(data: bytes, op: str, args: Sequence) -> bytes:
    text, head, body = _ply_header(data)
    if text is None:
        return data
    if op == "ply_count":
        elt = args[0]
        text = re.sub(rf"element {elt} \S+", f"element {elt} {args[1]}", text, count=1)
    elif op == "ply_type":
        text = re.sub(rf"property \w+ {args[0]}\b", f"property {args[1]} {args[0]}", text, count=1)
    elif op == "ply_format":
        text = re.sub(r"format \S+ \S+", f"format {args[0]}", text, count=1)
    elif op == "ply_no_end":
        text = text.replace("end_header", "end_heade")
    elif op == "ply_extra_header":
        text = text.replace("end_header", f"{args[0]}\nend_header")
    elif op == "ply_values":
        if "ascii" in text.split("\n")[1]:
            lines = body.split(b"\n")
            for k in range(int(args[1])):
                i = (int(args[0] * len(lines)) + k * 31) % max(len(lines), 1)
                toks = lines[i].split()
                if toks:
                    toks[(k + i) % min(3, len(toks))] = args[2].encode()
                    lines[i] = b" ".join(toks)
            body = b"\n".join(lines)
        else:
            width = 8 if "double x" in text else 4
            val = float(args[2]) if args[2] not in ("-0",) else -0.0
            try:
                packed = struct.pack("<d" if width == 8 else "<f", val)
            except OverflowError:
                packed = struct.pack("<f", float("inf"))
            b = bytearray(body)
            for k in range(int(args[1])):
                pos = (int(args[0] * len(b)) + k * 4099) // width * width % max(len(b) - width, 1)
                b[pos:pos + width] = packed
            body = bytes(b)
    else:
        raise KeyError(op)
    return text.encode("latin-1") + body


def _lines_value(data: bytes, prefix: bytes, frac: float, count: int, value: str, col: int) -> bytes:
    lines = data.split(b"\n")
    idx = [i for i, ln in enumerate(lines) if ln.startswith(prefix) and ln.strip()]
    if not idx:
        return data
    for k in range(count):
        i = idx[(int(frac * len(idx)) + k * 37) % len(idx)]
        sep = b"," if b"," in lines[i] else None
        toks = lines[i].split(sep)
        start = 1 if prefix else 0
        j = start + col % max(len(toks) - start, 1)
        if j < len(toks):
            toks[j] = value.encode("latin-1")
            lines[i] = (sep or b" ").join(toks)
    return b"\n".join(lines)


def _obj(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "obj_value":
        return _lines_value(data, b"v ", args[0], int(args[1]), args[2], int(args[3]))
    if op == "obj_all":
        return re.sub(rb"^v (\S+) (\S+) (\S+)", lambda m: b"v " + args[0].encode() + b" " + m.group(2) + b" "
                      + m.group(3), data, flags=re.M)
    if op == "obj_face":
        return _lines_value(data, b"f ", args[0], int(args[1]), args[2], int(args[3]))
    if op == "obj_short":
        return re.sub(rb"^v (\S+) (\S+) (\S+)$", rb"v \1 \2", data, count=int(args[0]), flags=re.M)
    if op == "obj_line":
        p = _frac_pos(data, args[0])
        nl = data.find(b"\n", p)
        nl = len(data) if nl < 0 else nl + 1
        return data[:nl] + args[1].encode("latin-1") + b"\n" + data[nl:]
    raise KeyError(op)


def _text(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "txt_value":
        return _lines_value(data, b"", args[0], int(args[1]), args[2], int(args[3]))
    if op == "txt_line":
        p = _frac_pos(data, args[0])
        nl = data.find(b"\n", p)
        nl = len(data) if nl < 0 else nl + 1
        return data[:nl] + args[1].encode("latin-1") + b"\n" + data[nl:]
    if op == "txt_first_line":
        lines = data.split(b"\n", 1)
        return args[0].encode("latin-1") + b"\n" + (lines[1] if len(lines) > 1 else b"")
    if op == "txt_prepend":
        return args[0].encode("latin-1") + b"\n" + data
    raise KeyError(op)


#: LAS header fields: name -> (offset, struct format)
LAS_FIELDS = {"version_minor": (25, "<B"), "header_size": (94, "<H"), "point_offset": (96, "<I"),
              "vlr_count": (100, "<I"), "point_format": (104, "<B"), "record_length": (105, "<H"),
              "legacy_count": (107, "<I"), "scale_x": (131, "<d"), "scale_z": (147, "<d"),
              "offset_x": (155, "<d"), "max_x": (179, "<d"), "min_x": (187, "<d"), "max_z": (203, "<d"),
              "min_z": (211, "<d"), "count_14": (247, "<Q"), "evlr_offset": (235, "<Q"),
              "evlr_count": (243, "<I")}


def _put(data: bytes, off: int, fmt: str, value) -> bytes:
    size = struct.calcsize(fmt)
    if off + size > len(data):
        return data
    try:
        if fmt[-1] in "df":
            packed = struct.pack(fmt, float(value))
        else:
            v = int(float(value)) if not isinstance(value, int) else value
            bits = 8 * size
            v %= 1 << bits
            if fmt[-1].islower() and v >= 1 << (bits - 1):   # a signed field: wrap around
                v -= 1 << bits
            packed = struct.pack(fmt, v)
    except (OverflowError, ValueError, struct.error):
        packed = b"\xff" * size
    return data[:off] + packed + data[off + size:]


def _las(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "las_field":
        off, fmt = LAS_FIELDS[args[0]]
        return _put(data, off, fmt, args[1])
    if op == "laz_chunk_table":
        # the LAZ chunk table offset: the first 8 bytes of the point data
        if len(data) < 100:
            return data
        (start,) = struct.unpack_from("<I", data, 96)
        return _put(data, start, "<q", args[0])
    if op == "las_vlr_length":
        # the record length of the first VLR (after the public header)
        if len(data) < 96:
            return data
        (hs,) = struct.unpack_from("<H", data, 94)
        return _put(data, hs + 20, "<H", args[0])
    if op == "copc_info":
        # the COPC info VLR payload: centre x/y/z, halfsize, spacing, root offset, root size
        fields = {"center_x": (0, "<d"), "halfsize": (24, "<d"), "spacing": (32, "<d"),
                  "root_offset": (40, "<Q"), "root_size": (48, "<Q")}
        if len(data) < 96:
            return data
        (hs,) = struct.unpack_from("<H", data, 94)
        off, fmt = fields[args[0]]
        return _put(data, hs + 54 + off, fmt, args[1])
    if op == "laz_chunk_entries":
        # damage the chunk table itself (its compressed entries, after version and count)
        if len(data) < 100:
            return data
        (start,) = struct.unpack_from("<I", data, 96)
        if start + 8 > len(data):
            return data
        (table,) = struct.unpack_from("<q", data, start)
        b = bytearray(data)
        for k in range(int(args[1])):
            p = table + 8 + int(args[0]) + k
            if 0 <= table and p < len(b):
                b[p] ^= 0xFF
        return bytes(b)
    if op == "copc_node":
        # a field of an entry of the root hierarchy page: key level/x/y/z (int32),
        # offset (uint64), byte size and point count (int32)
        if len(data) < 96:
            return data
        (hs,) = struct.unpack_from("<H", data, 94)
        if hs + 54 + 56 > len(data):
            return data
        root, size = struct.unpack_from("<2Q", data, hs + 54 + 40)
        if size < 32 or root + size > len(data):
            return data
        off, fmt = {"level": (0, "<i"), "x": (4, "<i"), "offset": (16, "<Q"), "byte_size": (24, "<i"),
                    "point_count": (28, "<i")}[args[1]]
        return _put(data, root + 32 * (int(args[0]) % (size // 32)) + off, fmt, args[2])
    if op == "chunk_bytes":
        # damage the compressed point data after the chunk table offset
        (start,) = struct.unpack_from("<I", data, 96) if len(data) >= 100 else (0,)
        p = start + 8 + int(args[0] * max(len(data) - start - 8, 1))
        b = bytearray(data)
        for k in range(int(args[1])):
            if p + k < len(b):
                b[p + k] ^= 0x5A
        return bytes(b)
    raise KeyError(op)


def _xsidx(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "xsidx_header":
        # header: magic, table offset/count, page-table offset/count, metadata offset/length
        return _put(data, 8 + 8 * int(args[0]), "<Q", args[1])
    if op == "xsidx_meta":
        if len(data) < 64:
            return data
        moff, mlen = struct.unpack_from("<2Q", data, 40)
        try:
            meta = json.loads(data[moff:moff + mlen])
        except (ValueError, UnicodeDecodeError):
            return data
        _set_path(meta, args[0], args[1])
        new = json.dumps(meta).encode()
        out = data[:moff] + new
        return _put(out, 48, "<Q", len(new))
    if op == "xsidx_pages":
        # overwrite a field of a page-table row: first point, count, then each block's offset
        if len(data) < 64:
            return data
        poff, pcount, moff, mlen = struct.unpack_from("<4Q", data, 24)
        if pcount == 0 or poff >= len(data) or moff + mlen > len(data):
            return data
        try:
            ncol = 2 + len(json.loads(data[moff:moff + mlen])["blocks"])
        except (ValueError, UnicodeDecodeError, KeyError, TypeError):
            return data
        row, col = int(args[0]) % pcount, int(args[1]) % ncol
        return _put(data, poff + (row * ncol + col) * 8, "<q", args[2])
    if op == "xsidx_cells":
        # overwrite a cell's fields (count / start / page) in the cell table
        if len(data) < 64:
            return data
        toff, tcount = struct.unpack_from("<2Q", data, 8)
        if tcount == 0:
            return data
        cell = int(args[0]) % tcount
        field = {"key": 0, "start": 8, "count": 16, "page": 24, "lo": 32}[args[1]]
        fmt = "<f" if args[1] == "lo" else "<q"
        return _put(data, toff + cell * 56 + field, fmt, args[2])
    raise KeyError(op)


def _e57(data: bytes, op: str, args: Sequence) -> bytes:
    if op == "e57_header":
        # file header (in page 0): physical length, xml offset, xml length, page size (uint64)
        out = _put(data, 16 + 8 * int(args[0]), "<Q", args[1])
        return _e57_fix_crc(out, 0)
    if op == "e57_xml":
        # edit the XML section and recompute the page checksums (a well-formed file with odd contents)
        return _e57_edit_xml(data, args[0], args[1])
    raise KeyError(op)


_CRC32C = []


def _crc32c(buf: bytes) -> int:
    if not _CRC32C:
        for i in range(256):
            c = i
            for _ in range(8):
                c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
            _CRC32C.append(c)
    crc = 0xFFFFFFFF
    for b in buf:
        crc = _CRC32C[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def _e57_fix_crc(data: bytes, page: int) -> bytes:
    start = page * 1024
    if start + 1024 > len(data):
        return data
    body = data[start:start + 1020]
    return data[:start + 1020] + struct.pack(">I", _crc32c(body)) + data[start + 1024:]


def _e57_logical(data: bytes) -> bytes:
    return b"".join(data[p:p + 1020] for p in range(0, len(data) - len(data) % 1024, 1024))


def _e57_edit_xml(data: bytes, pattern: str, repl: str) -> bytes:
    """Replace ``pattern`` by ``repl`` (same length, padded with spaces, so no offset
    moves) in the logical bytes and rewrite the checksums of the pages touched."""
    logical = bytearray(_e57_logical(data))
    pat = pattern.encode()
    pos = logical.find(pat)
    if pos < 0:
        return data
    new = repl.encode()[:len(pat)].ljust(len(pat))
    logical[pos:pos + len(pat)] = new
    out = bytearray(data)
    first, last = pos // 1020, (pos + len(pat)) // 1020
    for page in range(first, last + 1):
        out[page * 1024:page * 1024 + 1020] = logical[page * 1020:(page + 1) * 1020]
        out = bytearray(_e57_fix_crc(bytes(out), page))
    return bytes(out)


def _set_path(obj, path: str, value) -> None:
    """Set ``a.b.0`` in nested dicts/lists (``value`` "__delete__" removes the key)."""
    parts = path.split(".")
    for p in parts[:-1]:
        if isinstance(obj, list):
            if not obj:
                return
            obj = obj[int(p) % len(obj)]
        elif isinstance(obj, dict) and p in obj:
            obj = obj[p]
        else:
            return
    last = parts[-1]
    if isinstance(obj, dict):
        if value == "__delete__":
            obj.pop(last, None)
        else:
            obj[last] = value
    elif isinstance(obj, list) and obj:
        obj[int(last) % len(obj)] = value


def json_with(data: bytes, path: str, value) -> bytes:
    """``data`` (a JSON document) with ``path`` set to ``value``; the special string
    values ``"NaN"``/``"Infinity"`` are written as the non-standard tokens."""
    try:
        doc = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return data
    _set_path(doc, path, value)
    text = json.dumps(doc, indent=1)
    return text.replace('"__NaN__"', "NaN").replace('"__Infinity__"', "Infinity").encode()


def mutate(fmt: str, data: bytes, ops: Sequence[Sequence]) -> bytes:
    """``data`` of ``fmt`` with the mutations ``ops`` applied in order."""
    for op in ops:
        name, args = op[0], list(op[1:])
        if name in GENERIC_OPS:
            data = _generic(data, name, args)
        elif name.startswith("ply_"):
            data = _ply(data, name, args)
        elif name.startswith("obj_"):
            data = _obj(data, name, args)
        elif name.startswith("txt_"):
            data = _text(data, name, args)
        elif name.startswith(("las_", "laz_", "copc_", "chunk_")):
            data = _las(data, name, args)
        elif name.startswith("xsidx_"):
            data = _xsidx(data, name, args)
        elif name.startswith("e57_"):
            data = _e57(data, name, args)
        elif name == "json_set":
            data = json_with(data, args[0], args[1])
        else:
            raise KeyError(name)
    return data
