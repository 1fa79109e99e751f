"""The bad inputs that once crashed, hung, blew up memory or wrote what they should not,
as named cases: each runs the command line in its own process (4 GB cap, 30 s) and is
judged like a fuzz case (xsection_fuzz.runner.judge), plus the message it must give.

The LAS/LAZ/COPC and index cases (``LAS_CASES``) were expected failures until the readers'
validation landed; they pass now like the rest."""
import os

import pytest

from xs_testutil import ROOT  # noqa: F401  (the repository root on sys.path)

from xsection_fuzz import inputs
from xsection_fuzz.cases import Case
from xsection_fuzz.runner import Runner

PLY = inputs.base_file("ply")


@pytest.fixture(scope="module")
def runner():
    with Runner("fork") as r:
        yield r


def case(argv, files=None, outputs=("w",), protected=(), fmt="ply", command=None, dirs=()):
    return Case(command or argv[0], fmt, " ".join(argv)[:80], dict(files or {"in/c.ply": PLY}), list(dirs),
                list(argv), list(outputs), {}, list(protected))


def check(runner, c, status=2, fragment=""):
    out = runner.run(c)
    assert out.ok, (out.failures, out.stderr[-1500:])
    assert out.status == status, (out.status, out.stderr)
    if fragment:
        assert fragment in out.stderr, out.stderr
    return out


def section(*flags, src="in/c.ply"):
    return ["section", src, "--plane", "z=1.0", *flags, "--out", "w/out"]


# -- PLY headers ---------------------------------------------------------------------------
@pytest.mark.parametrize("count,fragment", [("1e30", "expected integer count"), ("-1", "negative count"),
                                            ("1000000000000", "more than its"),
                                            ("18446744073709551616", "more than its")])
@pytest.mark.parametrize("fmt", ["ply", "ply_ascii"])
def test_ply_vertex_counts_are_checked_against_the_file(runner, fmt, count, fragment):
    data = inputs.mutate(fmt, inputs.base_file(fmt), [("ply_count", "vertex", count)])
    check(runner, case(section(), {"in/c.ply": data}, fmt=fmt), fragment=fragment)


def test_ply_count_larger_than_the_file_says_so(runner):
    data = inputs.mutate("ply", PLY, [("truncate", 0.5)])
    check(runner, case(section(), {"in/c.ply": data}), fragment="truncated PLY")


# -- parameters ----------------------------------------------------------------------------
@pytest.mark.parametrize("flag,value", [
    ("--pixel", "1e308"), ("--pixel", "1e-320"), ("--pixel", "nan"), ("--margin", "nan"),
    ("--pixel-budget", "nan"), ("--max-wall", "inf"), ("--ground-gap", "nan"), ("--denoise-area", "inf"),
    ("--max-hole-area", "nan"), ("--bridge-gap", "inf"), ("--leak-gap", "nan"), ("--leak-gap", "1e308"),
    ("--max-wall", "1e9"), ("--bridge-gap", "1e6"), ("--thickness", "1e308"), ("--k", "1000000"),
    ("--depth", "-1"), ("--context-offset", "inf"), ("--frame", "0,0,1e308,1"), ("--frame", "nan,0,1,1")])
def test_every_number_is_finite_and_in_range_before_any_work(runner, flag, value):
    out = check(runner, case(section(flag, value)))
    assert flag.lstrip("-").split("-")[0] in out.stderr or "frame" in out.stderr or "pixel" in out.stderr


def test_an_obj_vertex_of_1e308(runner):
    data = inputs.mutate("obj", inputs.base_file("obj"), [("obj_all", "1e308")])
    out = runner.run(case(section(src="in/c.obj"), {"in/c.obj": data}, fmt="obj"))
    assert out.ok, out.failures


def test_an_obj_face_index_past_int64(runner):
    data = inputs.mutate("obj", inputs.base_file("obj", mesh=True), [("obj_face", 0.5, 3, "99999999999999999999", 0)])
    check(runner, case(["evaluate", "in/c.obj", "--plane", "z=0.6", "--out", "w/out"], {"in/c.obj": data},
                       fmt="obj"), fragment="malformed OBJ face")


def test_a_huge_point_count_line_in_a_text_file(runner):
    data = inputs.mutate("pts", inputs.base_file("pts"), [("txt_first_line", "9" * 5000)])
    check(runner, case(section(src="in/c.pts"), {"in/c.pts": data}, fmt="pts"), fragment="point count")


# -- batch plane files and series -------------------------------------------------------------
@pytest.mark.parametrize("planes,fragment", [
    (b'{"series": {"axis": "z", "from": 0.5, "to": 1.5, "step": 0}}', "--step must be"),
    (b'{"series": {"axis": "z", "from": "a", "to": 1.5, "step": 0.5}}', "from, to and step"),
    (b'[["z=1.0"]]', "expected an object"), (b'[{"plane": 5}]', "'plane' must be text"),
    (b'[{"name": "a\\u0000b", "plane": "z=1.0"}]', "not a folder name"),
    (b'[{"name": "a", "plane": "z=1.0"}, {"name": "' + b"b" * 300 + b'", "plane": "z=1.2"}]',
     "not a folder name"),
    (b'[{"name": "../escape", "plane": "z=1.0"}]', "not a folder name"),
    (b'[{"plane": "z=1.0", "frame": [0, 0, "x", 1]}]', "cannot read"),
    (b'[{"plane": "z=1.0", "thickness": NaN}]', "thickness"), (b"\xff\xfe", "not valid JSON")])
def test_batch_plane_files(runner, planes, fragment):
    c = case(["batch", "in/c.ply", "--planes", "in/planes.json", "--out", "w/out"],
             {"in/c.ply": PLY, "in/planes.json": planes})
    check(runner, c, fragment=fragment)


@pytest.mark.parametrize("step", ["0.7", "0.33", "0.3"])
def test_series_step_that_does_not_divide_the_range(runner, step):
    check(runner, case(["series", "in/c.ply", "--axis", "z", "--from", "0.5", "--to", "1.5", "--step", step,
                        "--out", "w/out"]), status=0)


@pytest.mark.parametrize("step,fragment", [("1e-320", "--step must be"), ("0", "--step must be"),
                                           ("nan", "finite")])
def test_series_impossible_steps(runner, step, fragment):
    check(runner, case(["series", "in/c.ply", "--axis", "z", "--from", "0.5", "--to", "1.5", "--step", step,
                        "--out", "w/out"]), fragment=fragment)


# -- damaged section folders --------------------------------------------------------------------
def _section_folder(name="sec", damage=()):
    from xsection_fuzz.cases import damage_section
    files = damage_section(inputs.base_section("z=1.0", backdrop=True), list(damage))
    return {f"{name}/{n}": d for n, d in files.items()}


DAMAGES = [[("json_truncate", 0.5)], [("json_replace", "\xff\xfe")], [("json_set", "geotransform.1", "__NaN__")],
           [("json_set", "width", "x")], [("json_set", "plane.normal", [0, 0, 0])], [("png", "mask.png", "garbage")],
           [("png", "mask.png", "truncate")], [("png", "mask.png", "big")], [("png", "mask.png", "16bit")],
           [("png", "backdrop.png", "garbage")], [("png", "backdrop.png", "flip")], [("bdjson", "x")],
           [("missing", "mask.png")], [("json_set", "stats", "x")], [("json_set", "parameters", [])],
           [("json_set", "plane", "x")], [("json_set", "source", 5)]]


@pytest.mark.parametrize("damage", DAMAGES, ids=lambda d: f"{d[0][0]}-{d[0][1]}"[:30])
@pytest.mark.parametrize("command", ["vector", "sheet", "backdrop", "report"])
def test_commands_on_a_damaged_section_folder(runner, command, damage):
    files = _section_folder(damage=damage)
    argv = {"vector": ["vector", "sec", "--svg", "w/o.svg", "--dxf", "w/o.dxf"],
            "sheet": ["sheet", "sec", "--png", "w/s.png", "--dpi", "50"],
            "backdrop": ["backdrop", "in/c.ply", "sec"], "report": ["report", "sec", "--out", "w/r.html"]}[command]
    out = runner.run(case(argv, {"in/c.ply": PLY, **files}, outputs=("w", "sec"), fmt="section"))
    assert out.ok, (out.failures, out.stderr[-800:])
    # what every command needs: the JSON itself, the geometry, the mask (a report shows a folder
    # without its image, and no command needs stats, source or parameters to be right)
    needed = damage[0][0] in ("json_truncate", "json_replace") or damage[0][1] in (
        "geotransform.1", "width", "plane.normal", "plane", "mask.png")
    if needed and command != "report":
        assert out.status == 2, out.stderr


@pytest.mark.parametrize("command", ["vector", "sheet", "backdrop"])
def test_a_section_folder_with_a_non_utf8_name(runner, command):
    name = os.fsdecode(b"sec\xff\xfe")
    argv = {"vector": ["vector", name], "sheet": ["sheet", name, "--dpi", "50"],
            "backdrop": ["backdrop", "in/c.ply", name]}[command]
    check(runner, case(argv, {"in/c.ply": PLY, **_section_folder(name)}, outputs=(name,), fmt="section"),
          status=0)


def test_vector_writes_nothing_when_one_of_its_files_fails(runner):
    c = case(["vector", "sec", "--svg", "w/o.svg", "--dxf", "w/" + "g" * 300 + ".dxf"],
             {"in/c.ply": PLY, **_section_folder()}, outputs=("w", "sec"), fmt="section")
    check(runner, c, fragment="longer than 255 bytes")


def test_drawing_with_scale_1e308_writes_nothing(runner):
    check(runner, case(["drawing", "in/c.ply", "--plane", "z=1.0", "--scale", "1e308", "--out", "w/out"]),
          fragment="scale")


def test_a_numpy_warning_never_reaches_stderr(runner):
    """NaN coordinates: dropped with one warning line (in section.json too), no RuntimeWarning."""
    data = inputs.mutate("ply", PLY, [("ply_values", 0.2, 200, "nan")])
    out = check(runner, case(section(), {"in/c.ply": data}), status=0)
    assert "RuntimeWarning" not in out.stderr and out.stderr.startswith("warning: ")


# -- LAS / LAZ / COPC / index ------------------------------------------------------------------
LONG = "c" * 236                          # with "in/" and ".ply": a legal 240-byte name
LAS_CASES = {
    "las-vlr-count-0xffffffff": ("las", [("las_field", "vlr_count", "4294967295")], "section"),
    "laz-chunk-table-asks-for-25-gb": ("laz", [("duplicate", 0.7614736291496094, 17), ("append", "deadbeef" * 8),
                                               ("duplicate", 0.7614736291496094, 17)], "density"),
    "laz-chunk-entry-past-int64": ("laz", [("laz_chunk_entries", 0, 1)], "info"),
    "copc-node-offset-past-the-file": ("copc", [("copc_node", 1, "offset", 2 ** 64 - 1)], "section"),
    "copc-header-bounds-1e308-indexed": ("copc", [("las_field", "max_x", "1e308")], "index"),
    "index-of-a-non-utf8-name": ("las", [], "index-nonutf8"),
    "xsidx-attributes-not-a-list": ("xsidx", [("xsidx_meta", "attributes", None)], "info"),
    "xsidx-attribute-width-object": ("xsidx", [("xsidx_meta", "attributes.0.width", {})], "section"),
    "xsidx-shift-too-short": ("xsidx", [("xsidx_meta", "shift", [1, 2])], "section"),
    "xsidx-page-block-offset-past-int64": ("xsidx", [("xsidx_pages", 0, 2, 2 ** 63 - 1)], "info"),
    "xsidx-point-count-the-data-cannot-hold": ("xsidx", [("xsidx_meta", "count", 2 ** 62)], "section"),
    "index-cache-of-a-legal-long-name": ("ply", [], "index-long"),
    "index-cache-of-a-legal-long-las-name": ("las", [], "index-long"),
    "index-out-of-a-legal-long-name": ("ply", [], "index-out-long"),
    "index-cache-that-is-a-file": ("ply", [], "index-cache-file"),
}


@pytest.mark.parametrize("name", sorted(LAS_CASES))
def test_las_laz_and_index_inputs(runner, name):
    fmt, ops, how = LAS_CASES[name]
    data = inputs.mutate(fmt, inputs.base_file(fmt), ops)
    ext = inputs.extension(fmt)
    src = "in/c." + ext
    files, outputs, protected = {}, ["w"], []
    if how == "index-nonutf8":
        src = os.fsdecode(b"in/c\xff." + ext.encode())
    if how == "index-long":
        src = f"in/{LONG[:240 - 4 - len(ext)]}.{ext}"
    if how == "index-cache-file":
        files["w/cache"] = b"not a folder"
        protected.append("w/cache")
    argv = {"info": ["info", src], "density": ["density", src, "--out", "w/out"],
            "index": ["index", src, "--cache", "w/cache"], "index-long": ["index", src, "--cache", "w/cache"],
            "index-nonutf8": ["index", src, "--cache", "w/cache"], "index-cache-file": ["index", src, "--cache", "w/cache"],
            "index-out-long": ["index", src, "--out", "w/a/" + "o" * 249 + ".xsidx"]}.get(
        how, ["section", src, "--plane", "z=1.0", "--out", "w/out"])
    runner.timeout = 10                  # a hang is one as well at 10 s; the slice keeps 30 s
    try:
        out = runner.run(case(argv, {src: data, **files}, outputs=outputs, protected=protected, fmt=fmt))
    finally:
        runner.timeout = 30.0
    assert out.ok, (out.failures, out.stderr[-1500:])
    want = {"index-long": 0, "index-nonutf8": 0, "index-out-long": 0, "index": 0}.get(how, 2)
    assert out.status == want, (out.status, out.stderr)


def test_index_cache_names_fit_the_file_system(tmp_path):
    """The cache names of any legal file name (UTF-8 or not) stay within 255 bytes, the
    temporary names used while writing them too, and differ for different paths."""
    from xsection_addon.core.io import index as ix
    names = ["c" * 251 + ".las", "\u00e9" * 125 + ".laz", os.fsdecode(b"c\xff" * 120 + b".ply"), "site.laz"]
    got = set()
    for n in names:
        p = ix.index_path_for(str(tmp_path / n), str(tmp_path / "cache"))
        chunks = ix.ChunkBounds.path_for(str(tmp_path / n), str(tmp_path / "cache"))
        for q in (p, chunks + ".4194304.partial"):
            assert len(os.fsencode(os.path.basename(q))) <= 255, q
        assert os.path.basename(p).endswith(".xsidx") and os.fsencode(os.path.basename(p)).startswith(
            os.fsencode(n)[:100])
        got.add(p)
    assert ix.index_path_for(str(tmp_path / "site.laz")) != ix.index_path_for(str(tmp_path / "b" / "site.laz"))
    assert os.path.basename(ix.index_path_for(str(tmp_path / "site.laz"))).startswith("site.laz-")
    assert len(got) == len(names)


@pytest.mark.parametrize("where", ["input", "out"])
def test_a_nul_in_a_path_argument(runner, where):
    """No shell passes a NUL, but a caller of main() can: one line, nothing written."""
    argv = section(src="in/c\0.ply") if where == "input" else ["section", "in/c.ply", "--plane", "z=1.0",
                                                                "--out", "w/o\0ut"]
    check(runner, case(argv), fragment="NUL")
