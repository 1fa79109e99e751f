"""Fuzz cases: what to run (a command line) on what (files in a sandbox).

A :class:`Case` is fully materialised — the bytes of every input file, the argv,
the outputs it may write — so a failing case is stored as it is and replayed
without the generators (:mod:`.corpus`).  :func:`cases` is the Hypothesis strategy
that draws one for a given set of commands and formats: a command, an input (a
base file of :mod:`.inputs` with 0-3 mutations, or a damaged section folder),
section flags and the command's own flags from ranges that mix sane values with
extremes (NaN, inf, 1e308, 1e-320, negatives, huge integers, junk text), and path
shapes (nested missing folders, 240/250/300-character names, non-UTF-8 bytes,
an existing file, a folder of someone else's files, an earlier result).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

from hypothesis import strategies as st

from . import inputs as inp

#: every command the fuzzer drives, and the input kind it takes
COMMANDS = {
    "section": "cloud", "info": "cloud", "drawing": "cloud", "series": "cloud", "batch": "cloud",
    "index": "cloud", "density": "cloud", "backdrop": "cloud+section", "vector": "section",
    "sheet": "section", "evaluate": "mesh", "densify": "mesh", "report": "section|cloud",
}
#: pseudo-format of the commands that read a section folder only
SECTION = "section"


@dataclass
class Case:
    command: str
    fmt: str
    label: str                                       # the mutations and odd choices, for humans
    files: Dict[str, bytes] = field(default_factory=dict)   # sandbox-relative path -> bytes
    dirs: List[str] = field(default_factory=list)           # empty folders to create
    argv: List[str] = field(default_factory=list)
    outputs: List[str] = field(default_factory=list)        # paths it may write when it succeeds
    env: Dict[str, str] = field(default_factory=dict)
    protected: List[str] = field(default_factory=list)      # paths that must survive even a success

    def to_json(self) -> dict:
        import base64
        import zlib

        def p(s):
            b = os.fsencode(s)
            try:
                return {"s": b.decode("ascii")}
            except UnicodeDecodeError:
                return {"b": base64.b64encode(b).decode()}
        return {"command": self.command, "fmt": self.fmt, "label": self.label,
                "files": [{"path": p(k), "zlib": base64.b64encode(zlib.compress(v, 9)).decode()}
                          for k, v in self.files.items()],
                "dirs": [p(d) for d in self.dirs], "argv": [p(a) for a in self.argv],
                "outputs": [p(o) for o in self.outputs], "env": self.env,
                "protected": [p(x) for x in self.protected]}

    @classmethod
    def from_json(cls, d: dict) -> "Case":
        import base64
        import zlib

        def p(x):
            return x["s"] if "s" in x else os.fsdecode(base64.b64decode(x["b"]))
        return cls(d["command"], d["fmt"], d["label"],
                   {p(f["path"]): zlib.decompress(base64.b64decode(f["zlib"])) for f in d["files"]},
                   [p(x) for x in d["dirs"]], [p(x) for x in d["argv"]], [p(x) for x in d["outputs"]],
                   dict(d.get("env", {})), [p(x) for x in d.get("protected", [])])


# -- values ------------------------------------------------------------------------
FLOATS_BAD = ("nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "-1", "0", "1e30", "-0.0", "1e12", "abc", "")
INTS_BAD = ("-1", "0", "2147483648", "99999999999999999999", "-9999999999", "1.5", "x", "1e3")


def _num(default: Optional[float], sane: Sequence[str]):
    """A flag value: mostly a sane one, sometimes an extreme."""
    return st.one_of(st.sampled_from(list(sane)), st.sampled_from(FLOATS_BAD))


def _int(sane: Sequence[str]):
    return st.one_of(st.sampled_from(list(sane)), st.sampled_from(INTS_BAD))


#: the section flags and their sane values (the extremes are common to all)
SECTION_FLAGS = {
    "--thickness": ("0.3", "0.5", "1.0", "0.05"), "--pixel": ("0.02", "0.03", "0.05", "0.01"),
    "--margin": ("0.5", "0", "2"), "--k": ("1", "2", "0"), "--depth": ("3", "1", "5"),
    "--max-wall": ("1.2", "0.5", "3"), "--max-hole-area": ("2", "0.5"), "--leak-gap": ("0.8", "0", "1.5"),
    "--bridge-gap": ("2.5", "0", "1"), "--context-offset": ("0.5", "0"), "--denoise-area": ("0.01", "0", "0.1"),
    "--ground-gap": ("2", "0.5"), "--pixel-budget": ("50", "1", "0.5"),
    "--frame": ("-1,-1,5,4", "0,0,1,1", "5,4,-1,-1", "nan,0,1,1", "-1e308,-1,1e308,4", "1,2,3"),
    "--fill-rule": ("inscribed", "area", "none", "bogus"), "--color": ("#ff0000", "#1e1e1e", "red", "#12345"),
}
SWITCHES = ("--auto", "--extra-closing", "--context", "--thesis-erosion", "--ground", "--no-ground",
            "--no-subpixel", "--force")
PLANES = ("z=1.0", "z=1.2", "z=0.5", "y=1.5", "x=2.0", "top=1.0", "z=50", "z=nan", "z=1e308", "w=1", "z=",
          "z=-1e-320")
ODD_PLANES = (["--origin", "2,1.5,1", "--normal", "0,0,1"], ["--origin", "2,1.5,1", "--normal", "1,1,0"],
              ["--origin", "2,1.5,1", "--normal", "0,0,0"], ["--origin", "nan,0,0", "--normal", "0,0,1"],
              ["--origin", "2,1.5,1", "--normal", "1e308,1e308,0"], ["--origin", "1,2", "--normal", "0,0,1"],
              ["--origin", "2,1.5,1", "--normal", "0,0,1", "--up", "0,0,1"],
              ["--origin", "2,1.5,1", "--normal", "1e-320,0,1e-320"])


@st.composite
def section_flags(draw, few: bool = False) -> List[str]:
    out: List[str] = []
    names = draw(st.lists(st.sampled_from(sorted(SECTION_FLAGS)), max_size=1 if few else 3, unique=True))
    for n in names:
        if n in ("--k", "--depth"):
            val = draw(_int(SECTION_FLAGS[n]))
        elif n in ("--fill-rule", "--color", "--frame"):
            val = draw(st.sampled_from(SECTION_FLAGS[n]))
        else:
            val = draw(_num(None, SECTION_FLAGS[n]))
        out += [n, val]
    if draw(st.integers(0, 3)) == 0:
        out.append(draw(st.sampled_from(SWITCHES)))
    return out


@st.composite
def plane_args(draw) -> List[str]:
    if draw(st.integers(0, 5)) == 0:
        return list(draw(st.sampled_from(ODD_PLANES)))
    if draw(st.integers(0, 3)) == 0:
        return ["--plane", draw(st.sampled_from(PLANES))]
    return ["--plane", draw(st.sampled_from(("z=1.0", "z=1.2", "y=1.5", "x=2.0")))]


# -- mutations ------------------------------------------------------------------------
def _frac():
    return st.floats(0.0, 1.0, allow_nan=False)


def _hex():
    return st.sampled_from(("00", "ff", "0a", "00000000", "ffffffffffffffff", "7f454c46", "deadbeef" * 8,
                            "0a0a0a", "efbbbf", "c3"))


def generic_op():
    return st.one_of(
        st.tuples(st.just("truncate"), _frac()),
        st.tuples(st.just("truncate_at"), st.sampled_from((0, 1, 7, 8, 16, 64, 100, 200, 227, 375, 600, 1024))),
        st.tuples(st.just("flip"), _frac(), st.integers(1, 16), st.integers(0, 255)),
        st.tuples(st.just("zero"), _frac(), st.integers(1, 4096)),
        st.tuples(st.just("insert"), _frac(), _hex()),
        st.tuples(st.just("append"), _hex()),
        st.tuples(st.just("duplicate"), _frac(), st.integers(1, 2000)),
        st.just(("empty",)),
    )


COUNTS = ("0", "-1", "-5", "1e30", "1000000000000", "18446744073709551616", "9223372036854775807",
          "2147483648", "abc", "12", "999999", "1", "-9223372036854775808")


def format_op(fmt: str):
    if fmt in ("ply", "ply_ascii"):
        return st.one_of(
            st.tuples(st.just("ply_count"), st.sampled_from(("vertex", "face")), st.sampled_from(COUNTS)),
            st.tuples(st.just("ply_type"), st.sampled_from(("x", "y", "z", "red", "vertex_indices")),
                      st.sampled_from(("double", "uchar", "int", "list uchar int", "float128", "char", ""))),
            st.tuples(st.just("ply_format"), st.sampled_from(("ascii 1.0", "binary_big_endian 1.0",
                                                              "binary_little_endian 1.0", "binary 2.0", "x"))),
            st.just(("ply_no_end",)),
            st.tuples(st.just("ply_extra_header"), st.sampled_from(("element extra 1e30", "property float w",
                                                                    "element vertex 5", "comment \xff\xfe",
                                                                    "obj_info x" * 5000))),
            st.tuples(st.just("ply_values"), _frac(), st.integers(1, 200), st.sampled_from(inp.SPECIAL)),
        )
    if fmt == "obj":
        return st.one_of(
            st.tuples(st.just("obj_value"), _frac(), st.integers(1, 50), st.sampled_from(inp.SPECIAL + ("x", "")),
                      st.integers(0, 2)),
            st.tuples(st.just("obj_all"), st.sampled_from(("1e308", "-1e308", "nan", "inf", "1e30"))),
            st.tuples(st.just("obj_face"), _frac(), st.integers(1, 20),
                      st.sampled_from(("0", "-999999", "99999999999999999999", "a/b", "1//", "-1", "3.5")),
                      st.integers(0, 2)),
            st.tuples(st.just("obj_short"), st.integers(1, 5)),
            st.tuples(st.just("obj_line"), _frac(), st.sampled_from(("v", "v 1 2", "f 1", "f", "v 1e308 1e308 1e308",
                                                                     "\xff\xfe", "v " + "9" * 400 + " 0 0"))),
        )
    if fmt in ("xyz", "pts", "csv", "txt"):
        return st.one_of(
            st.tuples(st.just("txt_value"), _frac(), st.integers(1, 50),
                      st.sampled_from(inp.SPECIAL + ("x", "", "1,5", "0x10")), st.integers(0, 5)),
            st.tuples(st.just("txt_line"), _frac(), st.sampled_from(
                ("1 2", "1 2 3 4 5 6 7 8 9 10 11", "99999999999", "-5", "1e30", "\xff\xfe\x00", "# c", "",
                 "1;2;3", "1,5;2,5;3,5", "9" * 5000))),
            st.tuples(st.just("txt_first_line"), st.sampled_from(
                ("1e30", "-3", "18446744073709551616", "x,y", "x y z nx ny nz", "//X,Y,Z,R,G,B,A,B,C",
                 "0", "5"))),
            st.tuples(st.just("txt_prepend"), st.sampled_from(("99999999999999", "\xef\xbb\xbf", "x y z i r g b",
                                                               "2"))),
        )
    if fmt in ("las", "laz", "copc"):
        big = ("0", "1", "4294967295", "65535", "255", "1e308", "-1e308", "nan", "inf", "1e-320",
               "-1", "9999999999", "227", "375")
        ops = [st.tuples(st.just("las_field"), st.sampled_from(sorted(inp.LAS_FIELDS)), st.sampled_from(big)),
               st.tuples(st.just("las_vlr_length"), st.sampled_from(("0", "65535", "1", "54")))]
        if fmt in ("laz", "copc"):
            ops += [st.tuples(st.just("laz_chunk_table"), st.sampled_from(
                        ("0", "-1", "8", "9223372036854775807", "1000", "227", "4294967295"))),
                    st.tuples(st.just("chunk_bytes"), _frac(), st.integers(1, 64)),
                    st.tuples(st.just("laz_chunk_entries"), st.integers(0, 24), st.integers(1, 8))]
        if fmt == "copc":
            ops.append(st.tuples(st.just("copc_info"), st.sampled_from(
                ("center_x", "halfsize", "spacing", "root_offset", "root_size")),
                st.sampled_from(("0", "-1", "nan", "1e308", "18446744073709551615", "1", "100000000"))))
            ops.append(st.tuples(st.just("copc_node"), st.integers(0, 8), st.sampled_from(
                ("level", "x", "offset", "byte_size", "point_count")),
                st.sampled_from((0, -1, 1, 31, 2 ** 31 - 1, 2 ** 64 - 1, 7461))))
        return st.one_of(*ops)
    if fmt == "xsidx":
        return st.one_of(
            st.tuples(st.just("xsidx_header"), st.integers(0, 5), st.sampled_from(
                ("0", "1", "64", "18446744073709551615", "9223372036854775807", "4294967296", "100"))),
            st.tuples(st.just("xsidx_meta"), st.sampled_from(
                ("shift", "blocks", "attributes", "count", "cell", "origin", "attributes.0.dtype",
                 "attributes.0.width", "source", "shift.0", "nonfinite_dropped")),
                st.sampled_from((None, "x", -1, 1e308, [], {}, [1, 2], 2 ** 70, "f8", [0, 0, 0]))),
            st.tuples(st.just("xsidx_cells"), st.integers(0, 50), st.sampled_from(("start", "count", "page", "lo")),
                      st.sampled_from(("-1", "9223372036854775807", "1000000000", "0", "nan"))),
            st.tuples(st.just("xsidx_pages"), st.integers(0, 8), st.integers(0, 4),
                      st.sampled_from((-1, 0, 2 ** 63 - 1, -2 ** 63, 10 ** 9))),
        )
    if fmt == "e57":
        return st.one_of(
            st.tuples(st.just("e57_header"), st.integers(0, 3), st.sampled_from(
                ("0", "1", "1024", "18446744073709551615", "4294967296", "48"))),
            st.tuples(st.just("e57_xml"), st.sampled_from(('recordCount', 'cartesianX', 'fileOffset', 'Float',
                                                           'precision', 'pose', 'data3D')),
                      st.sampled_from(('x', 'recordCoun', '9' * 10, 'Integer', 'Vector', ''))),
        )
    return st.nothing()


# -- section folders ----------------------------------------------------------------
JSON_KEYS = ("width", "height", "geotransform", "geotransform.1", "geotransform.0", "plane", "plane.normal",
             "plane.origin", "plane.u", "plane.name", "frame", "frame.pixel", "pixel", "parameters",
             "parameters.color", "source", "source.path", "format", "thickness", "files")
JSON_VALUES = (None, "x", -1, 0, 1e308, -1e308, "__NaN__", "__Infinity__", [], {}, 2 ** 64, [0, 0, 0],
               [1e308, 1e308, 1e308], "__delete__", 1, [0, 0, 1], 100000, "\u00ff\ud7ff")


def section_op():
    return st.one_of(
        st.tuples(st.just("json_set"), st.sampled_from(JSON_KEYS), st.sampled_from(JSON_VALUES)),
        st.tuples(st.just("json_truncate"), _frac()),
        st.tuples(st.just("json_replace"), st.sampled_from(("", "{", "[]", "null", "\xff\xfe", "NaN", '{"a": 1}'))),
        st.tuples(st.just("png"), st.sampled_from(("mask.png", "section.png", "backdrop.png")),
                  st.sampled_from(("truncate", "garbage", "empty", "big", "rgba", "16bit", "small", "missing",
                                   "flip"))),
        st.tuples(st.just("missing"), st.sampled_from(("section.json", "mask.png", "backdrop.json"))),
        st.tuples(st.just("bdjson"), st.sampled_from(("x", "{}", '{"depth_limit": NaN}', ""))),
    )


def damage_section(files: Dict[str, bytes], ops) -> Dict[str, bytes]:
    import cv2
    import numpy as np
    files = dict(files)
    for op in ops:
        name = op[0]
        if name == "json_set":
            files["section.json"] = inp.json_with(files.get("section.json", b"{}"), op[1], op[2])
        elif name == "json_truncate":
            d = files.get("section.json", b"")
            files["section.json"] = d[:int(len(d) * op[1])]
        elif name == "json_replace":
            files["section.json"] = op[1].encode("latin-1")
        elif name == "missing":
            files.pop(op[1], None)
        elif name == "bdjson":
            files["backdrop.json"] = op[1].encode()
        elif name == "png":
            target, how = op[1], op[2]
            d = files.get(target)
            if d is None and how != "missing":
                continue
            if how == "truncate":
                files[target] = d[:len(d) // 2]
            elif how == "garbage":
                files[target] = b"\x89PNG\r\n\x1a\n" + b"\x00garbage" * 50
            elif how == "empty":
                files[target] = b""
            elif how == "flip":
                b = bytearray(d)
                for k in range(40, len(b), 97):
                    b[k] ^= 0xFF
                files[target] = bytes(b)
            elif how == "missing":
                files.pop(target, None)
            else:
                img = cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_UNCHANGED) if d else None
                if img is None:             # an earlier damage left nothing to resize
                    continue
                if how == "big":
                    img = cv2.resize(img, (img.shape[1] * 2 + 1, img.shape[0] + 3), interpolation=cv2.INTER_NEAREST)
                elif how == "small":
                    img = img[:3, :2]
                elif how == "rgba":
                    img = cv2.cvtColor(img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR),
                                       cv2.COLOR_BGR2BGRA)
                elif how == "16bit":
                    img = img.astype(np.uint16) * 257
                ok, enc = cv2.imencode(".png", img)
                files[target] = enc.tobytes()
    return files


# -- paths ----------------------------------------------------------------------------
OUT_SHAPES = ("plain", "plain", "plain", "nested", "long240", "long250", "long300", "nonutf8", "unicode",
              "file", "foreign", "previous", "empty_dir")
IN_SHAPES = ("plain", "plain", "plain", "plain", "nonutf8", "long240", "missing", "dir", "spaces")


def out_path(shape: str, is_file: bool = False, ext: str = "") -> str:
    base = {"plain": "w/out", "nested": "w/a/b/c/out", "long240": "w/" + "d" * 240,
            "long250": "w/a/b/c/" + "e" * 250, "long300": "w/a/b/c/" + "f" * 300,
            "nonutf8": os.fsdecode(b"w/out\xff\xfe"), "unicode": "w/Secci\u00f3n \u00fc \u7a7a",
            "file": "w/out", "foreign": "w/out", "previous": "w/out", "empty_dir": "w/out"}[shape]
    if is_file and shape in ("long240", "long250"):
        base = base[:-len(ext)] if len(ext) < len(base) else base
    return base + ext


def place_out(case: Case, shape: str, path: str, previous: Optional[Dict[str, bytes]] = None) -> None:
    """Prepare what is at ``path`` before the run, for the shapes that need it."""
    if shape == "file":
        case.files[path] = b"a file the user keeps\n"
        case.protected.append(path)
    elif shape == "foreign":
        for n in ("notes.txt", "stage_1_mine.png", "mask.png"):
            case.files[f"{path}/{n}"] = b"user data\n"
            case.protected.append(f"{path}/{n}")
    elif shape == "empty_dir":
        case.dirs.append(path)
    elif shape == "previous" and previous:
        for n, d in previous.items():
            case.files[f"{path}/{n}"] = d


def in_name(shape: str, ext: str) -> str:
    return {"plain": f"in/cloud.{ext}", "nonutf8": os.fsdecode(b"in/cl\xffoud.") + ext,
            "long240": "in/" + "c" * (240 - len(ext) - 1) + "." + ext, "missing": f"in/missing.{ext}",
            "dir": f"in/adir.{ext}", "spaces": f"in/my cloud \u00e9.{ext}"}[shape]


# -- the strategy ---------------------------------------------------------------------
@st.composite
def cloud_input(draw, case: Case, fmts: Sequence[str], mesh: bool = False) -> str:
    fmt = draw(st.sampled_from(list(fmts)))
    case.fmt = fmt
    variant = draw(st.sampled_from(("local", "local", "local", "utm"))) if fmt not in ("e57",) else "local"
    data = inp.base_file(fmt, variant, mesh)
    ops = draw(st.lists(st.one_of(format_op(fmt), format_op(fmt), generic_op()), max_size=3)) \
        if draw(st.integers(0, 4)) else []
    data = inp.mutate(fmt, data, ops)
    shape = draw(st.sampled_from(IN_SHAPES))
    path = in_name(shape, inp.extension(fmt))
    if shape == "dir":
        case.dirs.append(path)
    elif shape != "missing":
        case.files[path] = data
    case.label += f"{fmt}/{variant} {ops} in:{shape} "
    return path


@st.composite
def section_input(draw, case: Case, backdrop: bool = False) -> str:
    plane = draw(st.sampled_from(("z=1.0", "y=1.5")))
    files = inp.base_section(plane, backdrop or plane != "z=1.0")
    ops = draw(st.lists(section_op(), max_size=3)) if draw(st.integers(0, 4)) else []
    files = damage_section(files, ops)
    name = draw(st.sampled_from(("sec", "sec", "sec", os.fsdecode(b"sec\xff\xfe"), "s" * 240)))
    for n, d in files.items():
        case.files[f"{name}/{n}"] = d
    if not files:
        case.dirs.append(name)
    case.label += f"section {plane} {ops} dir:{name[:12]!r} "
    return name


@st.composite
def extra(draw, options, most: int = 2) -> List[str]:
    """0..``most`` of a command's own option groups (each a list of argv words), together."""
    picked = draw(st.lists(st.sampled_from(list(options)), max_size=most))
    return [w for group in picked for w in group]


def _scale():
    return st.sampled_from(("100", "50", "1:50", "fit", "1e308", "0", "-5", "nan", "inf", "1:0", "abc", "1e-320",
                            "200", "1/20"))


@st.composite
def cases(draw, commands: Sequence[str] = tuple(COMMANDS), formats: Sequence[str] = inp.CLOUD_FORMATS) -> Case:
    """One fuzz case for one of ``commands`` on one of ``formats`` (a section folder is
    the input of vector/sheet, whatever the formats)."""
    cmd = draw(st.sampled_from(list(commands)))
    case = Case(cmd, "", "")
    cloud_fmts = [f for f in formats if f in inp.CLOUD_FORMATS] or ["ply"]
    mesh_fmts = [f for f in cloud_fmts if f in inp.MESH_FORMATS] or ["ply"]
    a: List[str] = [cmd]
    shape = draw(st.sampled_from(OUT_SHAPES))
    if cmd in ("section", "drawing", "density", "evaluate", "densify", "series", "batch"):
        src = draw(cloud_input(case, mesh_fmts if cmd in ("evaluate", "densify") else cloud_fmts,
                               mesh=cmd in ("evaluate", "densify")))
        a.append(src)
    out = out_path(shape)
    if cmd in ("section", "drawing", "evaluate", "densify", "density"):
        if cmd != "density" or draw(st.booleans()):
            a += draw(plane_args())
        a += draw(section_flags(few=cmd != "section"))
        if cmd == "density":
            a += draw(extra(([], ["--sample", "500"], ["--sample", "1"], ["--fraction", "0"],
                                       ["--fraction", "nan"], ["--fraction", "0.5"], ["--seed", "-1"],
                                       ["--sample", "99999999999"], ["--rule", "thesis"])))
        if cmd == "densify":
            a += ["--levels", draw(st.sampled_from(("0", "1", "1", "-1", "9", "x")))]
            a += draw(extra(([], ["--quantile", "nan"], ["--quantile", "1"], ["--max-vertices", "0"],
                                       ["--max-vertices", "-5"], ["--open", "join"])))
        if cmd == "drawing":
            a += ["--scale", draw(_scale())]
            a += ["--formats", draw(st.sampled_from(("svg,dxf", "svg", "dxf", "svg,dxf,png", "pdf", "bogus", "")))]
            a += ["--dpi", draw(st.sampled_from(("50", "50", "0", "-1", "100000", "72")))]
            a += draw(extra(([], ["--no-backdrop"], ["--depth-limit", "nan"], ["--depth-limit", "1e308"],
                                       ["--fade", "2"], ["--gap-fill", "99"], ["--tolerance", "-1"],
                                       ["--tolerance", "1e308"], ["--min-area", "nan"], ["--paper", "A9"],
                                       ["--shade", "rgb"], ["--depth-limit", "1e-320"], ["--tolerance", "nan"])))
        if cmd == "section" and draw(st.booleans()):
            a.append("--no-stages")
        a += ["--out", out]
        case.outputs.append(out)
    elif cmd == "series":
        a += ["--axis", draw(st.sampled_from(("z", "z", "y", "x")))]
        start = draw(st.sampled_from(("0.5", "1.0", "nan", "-1e308", "0")))
        stop = draw(st.sampled_from(("1.5", "1.0", "2.3", "inf", "0.5", "1e308")))
        step = draw(st.sampled_from(("0.5", "0.7", "0.3", "0", "-0.5", "1e-320", "nan", "1e-9", "0.33")))
        a += ["--from", start, "--to", stop, "--step", step]
        a += draw(section_flags(few=True))
        a += draw(extra(([], ["--backdrop"], ["--svg"], ["--frame-mode", "own"], ["--dxf", "--scale", "0"],
                                   ["--backdrop", "--depth-limit", "nan"])))
        a += ["--out", out]
        case.outputs.append(out)
        if shape == "previous":
            # an earlier series' index.json naming folders outside --out: they must survive
            victim = {"sections": [{"dir": "../victim"}, {"dir": "{SANDBOX}/victim2"}, {"dir": "../../in"}]}
            case.files[f"{out}/index.json"] = json.dumps(victim).encode()
            for v in ("w/victim/section.json", "victim2/section.json", "w/victim/keep.txt"):
                case.files[v] = b"{}"
                case.protected.append(v)
            shape = "plain"
    elif cmd == "batch":
        planes = draw(st.sampled_from((
            [{"name": "plan", "plane": "z=1.0"}, {"name": "front", "plane": "y=1.5"}],
            [{"name": "a", "plane": "z=1.0"}, {"name": "b" * 300, "plane": "z=1.2"}],
            [{"name": "a\u0000b", "plane": "z=1.0"}],
            [{"name": "../escape", "plane": "z=1.0"}],
            [{"name": "/abs", "plane": "z=1.0"}],
            {"series": {"axis": "z", "from": 0.5, "to": 1.5, "step": 0}},
            {"series": {"axis": "z", "from": "a", "to": 1.5, "step": 0.5}},
            {"series": {"axis": "z", "from": 0.5, "to": 1e308, "step": 1e-300}},
            {"series": {"axis": "z", "from": 0.5, "to": 1.5, "step": -0.5}},
            [["z=1.0"]], [1, 2], "z=1.0", [{"plane": 5}], [{"origin": [1, 2], "normal": [0, 0, 1]}],
            [{"origin": "1,2,3", "normal": [0, 0, 0]}], [{"plane": "z=1.0", "thickness": "nan"}],
            [{"plane": "z=1.0", "thickness": -1}], [{"plane": "z=1.0", "frame": [0, 0, "x", 1]}],
            [{"name": "a", "plane": "z=1.0"}, {"name": "a", "plane": "z=1.2"}],
            [{"name": "", "plane": "z=1.0"}], [{"name": os.fsdecode(b"\xff\xfe"), "plane": "z=1.0"}],
            [{"name": "x", "plane": "z=1.0", "frame": [1e308, -1e308, 0, 0]}], [],
            {"planes": [{"plane": "z=1.0"}], "series": {"axis": "q", "from": 0, "to": 1, "step": 0.5}},
        )))
        text = json.dumps(planes, ensure_ascii=False).encode("utf-8", "surrogateescape") \
            if draw(st.integers(0, 5)) else draw(st.sampled_from((b"[", b"\xff\xfe", b"", b"NaN", b"[{\"plane\": NaN}]")))
        case.files["in/planes.json"] = text
        a += ["--planes", "in/planes.json"]
        a += draw(section_flags(few=True))
        a += draw(extra(([], ["--workers", "-1"], ["--tile-points", "0"], ["--tile-points", "-5"],
                                   ["--tile-points", "1000"])))
        a += ["--out", out]
        case.outputs.append(out)
        case.label += f"planes={planes!r:.60} "
    elif cmd == "info":
        a.append(draw(cloud_input(case, cloud_fmts)))
        shape = "none"
    elif cmd == "index":
        a.append(draw(cloud_input(case, [f for f in cloud_fmts if f != "xsidx"] or ["ply"])))
        if draw(st.booleans()):
            o = out_path(shape, True, ".xsidx")
            a += ["--out", o]
            case.outputs.append(o)
            shape = shape if shape in ("file", "plain") else "none"
            if shape == "file":
                case.protected.clear()
        else:
            a += ["--cache", "w/cache"]
            case.outputs.append("w/cache")
            shape = "none"
        a += draw(extra(([], ["--cell", "0.5"], ["--cell", "nan"], ["--cell", "1e-320"], ["--cell", "1e308"],
                                   ["--cell", "0.001"])))
    elif cmd in ("vector", "sheet", "backdrop", "report"):
        if cmd == "backdrop" or (cmd == "report" and draw(st.booleans())):
            src = draw(cloud_input(case, cloud_fmts))
        else:
            src = None
            case.fmt = SECTION
        sec = draw(section_input(case, backdrop=cmd == "sheet"))
        if cmd == "backdrop":
            a += [src, sec]
            a += draw(extra(([], ["--depth-limit", "nan"], ["--depth-limit", "1e308"], ["--fade", "-1"],
                                       ["--gap-fill", "-1"], ["--shade", "rgb"], ["--depth-limit", "1e-320"],
                                       ["--depth-limit", "3"])))
            case.outputs.append(sec)
        elif cmd == "vector":
            a.append(sec)
            a += ["--scale", draw(_scale())]
            a += draw(extra(([], ["--svg", "w/o.svg"], ["--dxf", "w/o.dxf", "--json", "w/o.json"],
                                       ["--geojson", "w/o.geojson"], ["--svg", "w/a/b/" + "g" * 300 + ".svg"],
                                       ["--tolerance", "nan"], ["--tolerance", "1e308"], ["--min-area", "-1"],
                                       ["--svg", "w/o.svg", "--dxf", os.fsdecode(b"w/o\xff.dxf")],
                                       ["--svg", "w/" + "h" * 236 + ".svg"])))
            case.outputs += ["w", sec]
        elif cmd == "sheet":
            a.append(sec)
            a += ["--scale", draw(_scale()), "--dpi", draw(st.sampled_from(("50", "50", "0", "10000000", "-3")))]
            a += draw(st.sampled_from((["--png", "w/s.png"], ["--pdf", "w/s.pdf"], [], ["--paper", "B7"],
                                       ["--png", "w/s.png", "--tolerance", "nan"], ["--no-backdrop", "--png", "w/s.png"])))
            case.outputs += ["w", sec]
        else:
            o = out_path(shape, True, ".html") if shape in ("plain", "long240", "long300", "nonutf8") else "w/r.html"
            a += [sec] if draw(st.booleans()) or src is None else []
            if src is not None:
                a += ["--cloud", src] + draw(st.sampled_from((["--plane", "z=1.0"], ["--plane", "z=nan"], [],
                                                              ["--plane", "z=1.0", "--density"])))
            a += ["--out", o]
            case.outputs.append(o)
            shape = "none"
        if cmd != "report":
            shape = "none"
    if shape not in ("none",):
        prev = inp.base_section() if shape == "previous" and cmd in ("section", "drawing") else None
        if shape == "previous" and prev is None:
            shape = "plain"
        place_out(case, shape, out, prev)
        case.label += f"out:{shape} "
    case.argv = a
    case.label = case.label.strip()
    return case
