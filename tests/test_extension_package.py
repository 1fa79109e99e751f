"""The Blender extension zip: build, validate, contents, headless install and the whole flow.

The linux-x64 zip is built once per session by ``tools/build_extension.py``
(wheels are reused from ``wheels/`` or downloaded from PyPI), then installed
into a throw-away Blender user folder by a subprocess running this venv's
Python with ``bpy``: ``BLENDER_USER_RESOURCES`` points at a temp folder before
``import bpy``, the cwd is a temp folder and the repository is not on
``sys.path``, so everything runs from the *installed* extension
(``bl_ext.user_default.xsection``), with the cv2/plyfile/matplotlib it bundles,
and ``HOME`` cannot be written (the extension must not need it).

Skips (with the reason) when bpy is not installed or PyPI cannot be reached
for a missing wheel.  The enable-and-run part skips while the checkout has no
``xsection_addon/blender/`` (the Blender layer that ``register()`` imports).
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import subprocess
import sys
import textwrap
import tomllib
import zipfile

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILD = os.path.join(REPO, "tools", "build_extension.py")
PLATFORM = "linux-x64"
ADDON_MODULE = "bl_ext.user_default.xsection"
INSTALL_TIMEOUT_S = 300

HAVE_BPY = importlib.util.find_spec("bpy") is not None  # finds without importing
needs_bpy = pytest.mark.skipif(not HAVE_BPY, reason="bpy (Blender as a Python module) is not installed")


def _read_manifest() -> dict:
    with open(os.path.join(REPO, "blender_manifest.toml"), "rb") as fh:
        return tomllib.load(fh)


def _package_version() -> str:
    with open(os.path.join(REPO, "xsection_addon", "__init__.py"), encoding="utf-8") as fh:
        return re.search(r'^__version__\s*=\s*"([^"]+)"', fh.read(), re.M).group(1)


def _requirement_pins() -> dict:
    pins = {}
    with open(os.path.join(REPO, "requirements.txt"), encoding="utf-8") as fh:
        for line in fh:
            m = re.match(r"^\s*([A-Za-z0-9_.-]+)==([^\s#]+)", line)
            if m:
                pins[m.group(1).lower().replace("_", "-")] = m.group(2)
    return pins


def _blender_ext() -> str:
    spec = importlib.util.find_spec("bpy")
    bpy_dir = os.path.dirname(spec.origin)
    for version in sorted(os.listdir(bpy_dir), reverse=True):
        path = os.path.join(bpy_dir, version, "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")
        if os.path.isfile(path):
            return path
    pytest.fail(f"blender_ext.py not found under {bpy_dir}")


def _run_build(out_dir: str, build_dir: str, epoch: str = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if epoch is not None:
        env["SOURCE_DATE_EPOCH"] = epoch
    proc = subprocess.run(
        [sys.executable, BUILD, "--platform", PLATFORM, "--output-dir", out_dir, "--build-dir", build_dir],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600, env=env)
    if proc.returncode == 3:
        pytest.skip("PyPI unreachable for the wheel download (wheels/ lacks them):\n" + proc.stdout[-2000:])
    assert proc.returncode == 0, f"build_extension.py failed ({proc.returncode}):\n{proc.stdout}"
    return proc


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> str:
    base = tmp_path_factory.mktemp("ext-build")
    _run_build(str(base / "dist"), str(base / "stage"))
    zips = sorted(os.listdir(base / "dist"))
    assert zips == [f"xsection-{_package_version()}-linux_x64.zip"], zips
    return str(base / "dist" / zips[0])


# -- the manifest as written (no bpy, no network) ----------------------------------
def test_manifest_fields():
    m = _read_manifest()
    assert m["schema_version"] == "1.0.0"
    assert m["id"] == "xsection" and m["name"] == "xsection" and m["type"] == "add-on"
    assert m["version"] == _package_version(), "manifest version must equal xsection_addon.__version__"
    assert 0 < len(m["tagline"]) <= 64 and m["tagline"][-1].isalnum()
    assert m["maintainer"]
    # the range tests/compat runs (bpy 4.2.23 ... 5.2.4); the max is exclusive
    assert m["blender_version_min"] == "4.2.23"
    assert m["blender_version_max"] == "5.3.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(m["permissions"]) == {"files"}, "only the files permission; no network"
    assert m["platforms"] == ["linux-x64", "windows-x64", "macos-x64", "macos-arm64"]


def test_manifest_wheels_match_requirements():
    m, pins = _read_manifest(), _requirement_pins()
    names = [w.split("/")[-1] for w in m["wheels"]]
    assert all(w.startswith("./wheels/") and w.endswith(".whl") for w in m["wheels"])
    assert not any(n.lower().startswith("numpy") for n in names), "numpy ships with Blender"
    cv2 = [n for n in names if n.startswith("opencv_contrib_python_headless-")]
    ver = pins["opencv-contrib-python-headless"]
    assert len(cv2) == 4 and all(n.startswith(f"opencv_contrib_python_headless-{ver}-cp37-abi3-") for n in cv2)
    tags = [n[:-4].split("-")[-1] for n in cv2]
    assert any("manylinux" in t and t.endswith("x86_64") for t in tags)
    assert "win_amd64" in tags
    assert any(t.startswith("macosx") and t.endswith("_x86_64") for t in tags)
    assert any(t.startswith("macosx") and t.endswith("_arm64") for t in tags)
    assert f"plyfile-{pins['plyfile']}-py3-none-any.whl" in names


# matplotlib (PDF/PNG sheets) and its runtime dependencies: native ones per platform and
# per Python (cp311 for Blender 4.2 - 5.0, cp313 for 5.1 and later).
_MPL_NATIVE = ("matplotlib", "contourpy", "kiwisolver", "pillow")
_PYTHONS = ("cp311", "cp313")
_MPL_PURE = ("cycler", "packaging", "python-dateutil", "tzdata", "fonttools", "pyparsing")


def _dist(name: str) -> str:
    return name.lower().replace("_", "-")


def test_manifest_bundles_matplotlib_for_every_platform():
    m, pins = _read_manifest(), _requirement_pins()
    names = [w.split("/")[-1] for w in m["wheels"]]
    by_dist = {}
    for n in names:
        by_dist.setdefault(_dist(n.split("-")[0]), []).append(n)
    for dist in _MPL_NATIVE:
        wheels = by_dist.get(dist, [])
        assert len(wheels) == 4 * len(_PYTHONS), (dist, wheels)
        for cp in _PYTHONS:
            mine = [n for n in wheels if n.startswith(f"{dist}-{pins[dist]}-{cp}-{cp}-")]
            assert len(mine) == 4, (dist, cp, pins.get(dist), wheels)
            tags = [n[:-4].split("-")[-1] for n in mine]
            assert any("manylinux" in t and t.endswith("x86_64") for t in tags), tags
            assert "win_amd64" in tags, tags
            # Blender 4.2 needs macOS 11 on both architectures: no wheel may ask for more.
            mac = [t for t in tags if t.startswith("macosx")]
            assert sorted("arm64" if t.endswith("_arm64") else "x86_64" if t.endswith("_x86_64") else t
                          for t in mac) == ["arm64", "x86_64"], tags
            assert all(tuple(int(x) for x in t.split("_")[1:3]) <= (11, 0) for t in mac), tags
    for dist in _MPL_PURE:
        wheels = by_dist.get(dist, [])
        assert len(wheels) == 1 and wheels[0].endswith("-none-any.whl"), (dist, wheels)
        assert wheels[0].split("-")[1] == pins[dist], (dist, pins.get(dist), wheels)
    assert "six" not in by_dist and "numpy" not in by_dist


def _build_module():
    spec = importlib.util.spec_from_file_location("xs_build_extension", BUILD)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_manifest_wheels_for_every_blender_python():
    """Each package compiled per CPython version has a wheel for Python 3.11 and 3.13 on
    every platform where it has one at all (pye57: no macOS x86_64 wheel on PyPI), and
    the build refuses a manifest where one is missing."""
    build = _build_module()
    m = _read_manifest()
    names = [w.split("/")[-1] for w in m["wheels"]]
    per_version = {}
    for n in names:
        ver = build.wheel_python_version(n)
        if ver is None:
            continue
        assert ver in ((3, 11), (3, 13)), n
        for p in build.wheel_platforms(n, m["platforms"]):
            per_version.setdefault((n.split("-")[0].lower(), p), set()).add(ver)
    assert {d for d, _ in per_version} == {"lazrs", "pye57", "matplotlib", "contourpy", "kiwisolver", "pillow"}
    for (dist, platform), vers in per_version.items():
        assert vers == {(3, 11), (3, 13)}, (dist, platform, vers)
    assert ("pye57", "macos-x64") not in per_version
    for dist in ("lazrs", "matplotlib", "contourpy", "kiwisolver", "pillow"):
        assert {p for d, p in per_version if d == dist} == set(m["platforms"]), dist
    # abi3 and pure wheels are for every Python; cp311-cp311 only for 3.11
    assert build.wheel_python_version("opencv_contrib_python_headless-4.11.0.86-cp37-abi3-win_amd64.whl") is None
    assert build.wheel_python_version("plyfile-1.1.3-py3-none-any.whl") is None
    assert build.wheel_python_version("lazrs-0.8.2-cp313-cp313-win_amd64.whl") == (3, 13)
    by_platform = {"linux-x64": [w for w in m["wheels"] if "linux" in w or w.endswith("-any.whl")]}
    build.check_python_coverage(by_platform)
    dropped = {"linux-x64": [w for w in by_platform["linux-x64"] if "lazrs-0.8.2-cp313" not in w]}
    with pytest.raises(build.BuildError, match="lazrs has no wheel for Python 3.13"):
        build.check_python_coverage(dropped)
    stray = {"linux-x64": by_platform["linux-x64"] + ["./wheels/lazrs-0.8.2-cp312-cp312-win_amd64.whl"]}
    with pytest.raises(build.BuildError, match="Python 3.12"):
        build.check_python_coverage(stray)


def test_bundled_wheels_cover_matplotlib_requirements():
    """Every runtime requirement of the venv's matplotlib, followed through its
    dependencies, is bundled, numpy (Blender's) apart."""
    from importlib import metadata
    from packaging.requirements import Requirement
    bundled = {_dist(w.split("/")[-1].split("-")[0]) for w in _read_manifest()["wheels"]}
    seen, todo = set(), ["matplotlib"]
    while todo:
        dist = todo.pop()
        if dist in seen:
            continue
        seen.add(dist)
        for line in metadata.requires(dist) or []:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(_dist(req.name))
    assert metadata.version("matplotlib") == _requirement_pins()["matplotlib"]
    assert seen - {"numpy"} <= bundled, f"not bundled: {sorted(seen - {'numpy'} - bundled)}"


# -- build, validate, contents -----------------------------------------------------
@needs_bpy
def test_zip_validates(built_zip):
    proc = subprocess.run([sys.executable, _blender_ext(), "validate", built_zip],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout
    assert "Success" in proc.stdout, proc.stdout


@needs_bpy
def test_zip_contents(built_zip):
    with zipfile.ZipFile(built_zip) as zf:
        names = zf.namelist()
        assert zf.testzip() is None
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode("utf-8"))
    assert "blender_manifest.toml" in names, "manifest must be at the top level"
    assert "__init__.py" in names and "core/__init__.py" in names and "LICENSE" in names
    # Every source file of the package is there, at the top level (not under xsection_addon/).
    src = os.path.join(REPO, "xsection_addon")
    for dirpath, dirnames, filenames in os.walk(src):
        dirnames[:] = [d for d in dirnames if d not in ("__pycache__", "tests") and not d.startswith(".")]
        for f in filenames:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(dirpath, f), src).replace(os.sep, "/")
                assert rel in names, f"{rel} missing from the zip"
    assert not any(n.startswith("xsection_addon/") for n in names)
    assert not any("__pycache__" in n or n.endswith((".pyc", ".pyo")) for n in names)
    assert not any(n.startswith("tests/") or "/tests/" in n for n in names)
    # The wheels the (per-platform) manifest lists are in the zip, and only those.
    wheels = manifest.get("build", {}).get("generated", {}).get("wheels", manifest["wheels"])
    assert manifest["platforms"] == [PLATFORM]
    assert sorted(w[2:] for w in wheels) == sorted(n for n in names if n.endswith(".whl"))
    assert any("manylinux" in w for w in wheels) and any(w.split("/")[-1].startswith("plyfile-") for w in wheels)
    assert not any("numpy" in n.lower() for n in names)
    # wheels for Blender's Python 3.11 and 3.13 alike, side by side (Blender unpacks its own)
    for dist in ("lazrs", "pye57", "matplotlib", "contourpy", "kiwisolver", "pillow"):
        for cp in _PYTHONS:
            assert any(w.split("/")[-1].startswith(f"{dist}-") and f"-{cp}-{cp}-" in w for w in wheels), (dist, cp)


@needs_bpy
def test_zip_holds_no_synthetic_or_test_code(built_zip):
    """The generated ruins, meshes and the demo (xsection_synth/) serve the tests and the
    benchmarks only: the zip holds none of their modules, nor any test code."""
    import ast
    synth = os.path.join(REPO, "xsection_synth")
    assert os.path.isfile(os.path.join(synth, "ruins.py")), "xsection_synth/ is the generators' home"
    entry_points = {"sample_ruin", "build_ruin", "box_union_mesh", "ruin_mesh", "run_demo"}
    with zipfile.ZipFile(built_zip) as zf:
        sources = {n: zf.read(n).decode("utf-8") for n in zf.namelist() if n.endswith(".py")}
    for name in os.listdir(synth):
        if name.endswith(".py") and name != "__init__.py":
            assert not any(os.path.basename(n) == name for n in sources), name
    for name, text in sources.items():
        base = os.path.basename(name)
        assert not base.startswith("test_") and base != "conftest.py", name
        assert not name.startswith(("xsection_synth/", "benchmarks/", "tests/")), name
        tree = ast.parse(text)
        defined = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        assert not defined & entry_points, (name, defined & entry_points)
        imports = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert "pytest" not in imports, name


@needs_bpy
def test_build_is_reproducible(built_zip, tmp_path):
    """Two builds give the same bytes (built back to back, so edits elsewhere in
    the tree between the fixture's build and this one cannot interfere; with one
    SOURCE_DATE_EPOCH, so a commit landing in between cannot either)."""
    zips = []
    for i in (1, 2):
        _run_build(str(tmp_path / f"dist{i}"), str(tmp_path / f"stage{i}"), epoch="1700000000")
        zips.append(str(tmp_path / f"dist{i}" / os.path.basename(built_zip)))

    def entries(p):
        with zipfile.ZipFile(p) as zf:
            return {i.filename: (i.date_time, i.external_attr, i.CRC, i.compress_type) for i in zf.infolist()}
    a, b = entries(zips[0]), entries(zips[1])
    differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    assert not differ, f"entries differ between two builds: {differ}"

    def digest(p):
        with open(p, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    assert digest(zips[0]) == digest(zips[1])
    assert len({i[0] for i in a.values()}) == 1, "one timestamp for every entry"
    assert list(a) == sorted(a), "entries sorted by name"


# -- headless install and the whole flow -------------------------------------------
def _write_room_ply(path: str) -> None:
    """A 5 m square room, 0.25 m walls, 3 m high, both faces of every wall sampled."""
    rng = np.random.default_rng(7)
    step, h = 0.04, 3.0
    pts = []
    for half in (2.5, 2.25):  # outer and inner faces
        s = np.arange(-half, half, step)
        z = np.arange(0.0, h, step)
        ss, zz = np.meshgrid(s, z)
        ss, zz = ss.ravel(), zz.ravel()
        for x, y in ((ss, np.full_like(ss, -half)), (ss, np.full_like(ss, half)),
                     (np.full_like(ss, -half), ss), (np.full_like(ss, half), ss)):
            pts.append(np.column_stack([x, y, zz]))
    xyz = np.concatenate(pts) + rng.normal(0.0, 0.003, (sum(len(p) for p in pts), 3))
    xyz = xyz.astype("<f4")
    header = ("ply\nformat binary_little_endian 1.0\ncomment xsection test room\n"
              f"element vertex {len(xyz)}\nproperty float x\nproperty float y\nproperty float z\n"
              "end_header\n").encode("ascii")
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(xyz.tobytes())


# Runs in a fresh interpreter (the venv Python), from a temp cwd.  Prints one
# "XSECTION_RESULT <json>" line; the tests below assert on it.
_INSTALL_SCRIPT = textwrap.dedent(r'''
    import glob, importlib.util, json, os, sys, traceback
    args = json.loads(sys.argv[1])
    res = {"steps": [], "error": None}
    os.environ["BLENDER_USER_RESOURCES"] = args["user_resources"]   # before import bpy
    # Blender puts the extensions' wheel folder ahead of site-packages at start-up
    # when it exists (any session after the first wheel install); in the very
    # first session it appends it instead, which in this venv (it has cv2 and
    # plyfile of its own) would let the venv's copies shadow the bundled ones.
    ext_sp = os.path.join(args["user_resources"], "extensions", ".local", "lib",
                          "python%d.%d" % sys.version_info[:2], "site-packages")
    if args["precreate_site_packages"]:
        os.makedirs(ext_sp, exist_ok=True)
    repo = os.path.realpath(args["repo"])
    res["repo_on_sys_path"] = [p for p in sys.path if p and os.path.realpath(p) == repo]
    res["checkout_importable"] = importlib.util.find_spec("xsection_addon") is not None

    import bpy
    addon = args["module"]
    try:
        res["user_default"] = bpy.utils.user_resource("EXTENSIONS", path="user_default")
        pkg_dir = os.path.join(res["user_default"], "xsection")
        try:
            # What Install from Disk does; enabling runs the extension's register().
            ret = bpy.ops.extensions.package_install_files(
                filepath=args["zip"], repo="user_default", enable_on_install=args["enable"])
            res["install"] = sorted(ret)
        finally:
            res["installed_files"] = sorted(
                os.path.relpath(os.path.join(d, f), pkg_dir) for d, _, fs in os.walk(pkg_dir) for f in fs)
        res["steps"].append("install")
        if not args["enable"]:
            raise SystemExit
        res["enabled"] = addon in bpy.context.preferences.addons
        if not res["enabled"]:
            raise RuntimeError("installed but not enabled: " + addon)
        res["steps"].append("enable")

        mod = sys.modules[addon]
        res["module_file"] = mod.__file__
        res["checkout_modules"] = sorted(k for k in sys.modules if k.split(".")[0] == "xsection_addon")
        res["bundled_cv2_extracted"] = os.path.isfile(os.path.join(ext_sp, "cv2", "__init__.py"))
        res["bundled_plyfile_extracted"] = os.path.isfile(os.path.join(ext_sp, "plyfile.py"))
        site = [os.path.realpath(p) for p in sys.path]
        res["ext_sp_before_site_packages"] = (
            os.path.realpath(ext_sp) in site and
            site.index(os.path.realpath(ext_sp)) < min(
                [i for i, p in enumerate(site) if p.endswith("site-packages") and p != os.path.realpath(ext_sp)]
                or [len(site)]))
        import cv2, plyfile
        res["cv2_file"], res["cv2_version"] = cv2.__file__, cv2.__version__
        res["plyfile_file"] = plyfile.__file__

        # The whole flow through the installed operators.
        ops = bpy.ops.xsection
        res["operators"] = sorted(dir(ops))
        before = set(bpy.data.objects.keys())
        res["import_cloud"] = sorted(ops.import_cloud(filepath=args["ply"]))
        res["objects_after_import"] = sorted(set(bpy.data.objects.keys()) - before)
        res["steps"].append("import_cloud")
        res["add_section_plane"] = sorted(ops.add_section_plane())
        res["steps"].append("add_section_plane")

        props = {p.identifier: p for p in ops.section.get_rna_type().properties if p.identifier != "rna_type"}
        res["section_props"] = sorted(props)
        out_dir = args["out_dir"]
        # The output folder: the section plane's "Output Folder" setting
        # (Object.xsection.section.directory) and/or an operator property.
        planes = [ob for ob in bpy.data.objects
                  if getattr(getattr(ob, "xsection", None), "role", None) == "PLANE"]
        res["planes"] = [ob.name for ob in planes]
        for ob in planes:
            if hasattr(ob.xsection.section, "directory"):
                ob.xsection.section.directory = out_dir
        kw = {}
        for name in ("directory", "output_dir", "out_dir", "output_directory", "outdir", "folder", "output"):
            if name in props:
                kw[name] = out_dir
                break
        else:
            dirs = [n for n, p in props.items() if getattr(p, "subtype", "") == "DIR_PATH"]
            if dirs:
                kw[dirs[0]] = out_dir
            elif not planes:
                raise RuntimeError("no way to set the section output folder: operator properties %r, "
                                   "no object with xsection.role == 'PLANE'" % sorted(props))
        res["section_kwargs"] = kw
        before = set(bpy.data.objects.keys())
        res["section"] = sorted(ops.section(**kw))
        res["objects_after_section"] = sorted(set(bpy.data.objects.keys()) - before)
        res["steps"].append("section")
        res["written"] = sorted(os.path.relpath(p, out_dir) for p in glob.glob(os.path.join(out_dir, "**", "*"),
                                                                                recursive=True))
        masks = glob.glob(os.path.join(out_dir, "**", "mask.png"), recursive=True)
        if masks:
            img = cv2.imread(masks[0], cv2.IMREAD_UNCHANGED)
            res["mask_shape"] = list(img.shape)
            res["mask_nonzero"] = int((img.reshape(img.shape[0], img.shape[1], -1).max(axis=2) > 0).sum())
        textured = []
        for ob in bpy.data.objects:
            for slot in getattr(ob, "material_slots", []):
                mat = slot.material
                if mat and mat.use_nodes and mat.node_tree:
                    if any(n.type == "TEX_IMAGE" and n.image is not None for n in mat.node_tree.nodes):
                        textured.append(ob.name)
        res["textured_objects"] = sorted(set(textured))
        res["section_role_objects"] = sorted(
            ob.name for ob in bpy.data.objects
            if getattr(getattr(ob, "xsection", None), "role", None) == "SECTION")

        res["render"] = sorted(ops.render(filepath=args["render_png"]))
        res["steps"].append("render")
        if os.path.isfile(args["render_png"]):
            with open(args["render_png"], "rb") as fh:
                res["render_head"] = fh.read(8).hex()
            res["render_size"] = os.path.getsize(args["render_png"])

        # A PDF + PNG sheet through the installed operator, drawn by the bundled matplotlib.
        stem = os.path.splitext(args["sheet_pdf"])[0]
        res["sheet"] = sorted(ops.export_sheet(filepath=args["sheet_pdf"], paper='A4', landscape=True,
                                               fit_scale=True, dpi=100, backdrop=False, title="test room"))
        res["steps"].append("export_sheet")
        for ext in ("pdf", "png"):
            if os.path.isfile(stem + "." + ext):
                with open(stem + "." + ext, "rb") as fh:
                    data = fh.read()
                res["sheet_" + ext] = {"size": len(data), "head": data[:8].hex(),
                                       "fonts": data.count(b"/FontFile") if ext == "pdf" else None}
        png = cv2.imread(stem + ".png", cv2.IMREAD_COLOR)
        if png is not None:
            res["sheet_png_shape"] = list(png.shape)
            res["sheet_png_dark"] = int((png.max(axis=2) < 64).sum())
        res["pyplot_imported"] = "matplotlib.pyplot" in sys.modules
        res["gui_modules"] = sorted(m for m in ("tkinter", "_tkinter", "PyQt5", "PyQt6", "PySide2", "PySide6",
                                                "gi", "wx") if m in sys.modules)
        import matplotlib
        res["mpl"] = {"file": matplotlib.__file__, "version": matplotlib.__version__,
                      "backend": matplotlib.get_backend(), "configdir": matplotlib.get_configdir(),
                      "cachedir": matplotlib.get_cachedir(), "env": os.environ.get("MPLCONFIGDIR")}
        res["mpl_font_cache"] = sorted(glob.glob(os.path.join(matplotlib.get_cachedir(), "fontlist-*.json")))
        res["mpl_dep_files"] = {}
        for name in ("PIL", "kiwisolver", "contourpy", "cycler", "dateutil", "packaging", "fontTools",
                     "pyparsing", "tzdata"):
            try:
                res["mpl_dep_files"][name] = importlib.import_module(name).__file__
            except Exception as exc:
                res["mpl_dep_files"][name] = "ERROR " + repr(exc)
    except SystemExit:
        pass
    except BaseException as exc:
        res["error"] = "".join(traceback.format_exception(exc))
    finally:
        # A registered operator left at exit hangs bpy 5.0: always disable first.
        if addon in bpy.context.preferences.addons:
            try:
                bpy.ops.preferences.addon_disable(module=addon)
            except Exception as exc:
                res["disable_error"] = repr(exc)
        res["disabled"] = addon not in bpy.context.preferences.addons
        print("XSECTION_RESULT " + json.dumps(res), flush=True)
''')


def _blender_layer_present() -> bool:
    return os.path.isfile(os.path.join(REPO, "xsection_addon", "blender", "__init__.py"))


def _install(built_zip: str, base, enable: bool) -> dict:
    work = base / "cwd"
    out_dir = base / "section_out"
    for d in (work, out_dir):
        d.mkdir()
    ply = base / "room.ply"
    _write_room_ply(str(ply))
    (work / "install_and_run.py").write_text(_INSTALL_SCRIPT)
    args = dict(zip=built_zip, user_resources=str(base / "blender_user"), repo=REPO, module=ADDON_MODULE,
                ply=str(ply), out_dir=str(out_dir), render_png=str(base / "render.png"), enable=enable,
                sheet_pdf=str(base / "sheet" / "room.pdf"), precreate_site_packages=True)
    env = {k: v for k, v in os.environ.items() if k not in (
        "PYTHONPATH", "PYTHONSTARTUP", "PYTHONHOME",
        "MPLCONFIGDIR", "MPLBACKEND", "XDG_CONFIG_HOME", "XDG_CACHE_HOME")}
    env["PYTHONNOUSERSITE"] = "1"
    # A home folder nothing can be written to, even as root (a file stands in its parent):
    # matplotlib's config/cache must go to the extension's user folder instead.
    (base / "home-is-a-file").write_text("")
    env["HOME"] = str(base / "home-is-a-file" / "home")
    try:
        proc = subprocess.run([sys.executable, "install_and_run.py", json.dumps(args)], cwd=str(work), env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              timeout=INSTALL_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"headless install/run did not finish in {INSTALL_TIMEOUT_S} s "
                    f"(an operator left registered at exit hangs bpy 5.0):\n{exc.stdout}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("XSECTION_RESULT ")]
    assert lines, f"no result from the install subprocess (status {proc.returncode}):\n{proc.stdout}"
    res = json.loads(lines[-1][len("XSECTION_RESULT "):])
    res["log"] = proc.stdout
    res["returncode"] = proc.returncode
    res["base"] = str(base)
    res["enable_requested"] = enable
    return res


@pytest.fixture(scope="module")
def installed(built_zip, tmp_path_factory) -> dict:
    return _install(built_zip, tmp_path_factory.mktemp("ext-install"), enable=_blender_layer_present())


@needs_bpy
def test_install_headless(installed):
    res = installed
    log = res["log"][-6000:]
    assert res["repo_on_sys_path"] == [] and not res["checkout_importable"], "the checkout leaked into sys.path"
    # With the Blender layer present the install also enables (and a failing
    # register() fails the operator); that part is judged by the test below.
    if not installed["enable_requested"]:
        assert res.get("install") == ["FINISHED"], f"install failed: {res['error']}\n{log}"
    files = set(res.get("installed_files", []))
    assert {"__init__.py", "blender_manifest.toml", "core/__init__.py", "LICENSE"} <= files, sorted(files)
    assert res["user_default"].startswith(res["base"]), "installed outside the temp user folder"
    assert res["returncode"] == 0 and res["disabled"], log


@needs_bpy
def test_enable_and_full_flow(installed):
    if not _blender_layer_present():
        pytest.skip("waits on the Blender layer: xsection_addon/blender/ is not in this checkout yet")
    res = installed
    log = res["log"][-8000:]
    assert "enable" in res["steps"] and res.get("enabled"), f"enable failed: {res['error']}\n{log}"
    assert res["module_file"].startswith(res["user_default"]), res["module_file"]
    assert res["checkout_modules"] == [], "the repo checkout was imported instead of the extension"
    # cv2 and plyfile come from the wheels Blender extracted for the extension,
    # not from the venv (which has its own cv2 too).
    assert res["bundled_cv2_extracted"] and res["bundled_plyfile_extracted"], "wheels were not extracted"
    assert res["ext_sp_before_site_packages"], "the extensions' wheel folder is not ahead of site-packages"
    ext_sp = os.path.join(res["base"], "blender_user", "extensions", ".local")
    assert res["cv2_file"].startswith(ext_sp), f"cv2 not from the bundled wheel: {res['cv2_file']}"
    assert res["plyfile_file"].startswith(ext_sp), f"plyfile not from the bundled wheel: {res['plyfile_file']}"
    assert res["error"] is None, f"flow failed after steps {res['steps']}:\n{res['error']}\n{log}"
    assert res["import_cloud"] == ["FINISHED"] and res["objects_after_import"], res
    assert res["add_section_plane"] == ["FINISHED"], res
    assert res["section"] == ["FINISHED"], res
    written = {os.path.basename(p) for p in res["written"]}
    assert {"mask.png", "section.json"} <= written, res["written"]
    assert res["mask_nonzero"] > 0, "mask.png is empty"
    assert res["textured_objects"], "no object with an image-textured material after section"
    assert res["render"] == ["FINISHED"], res
    assert res.get("render_head") == "89504e470d0a1a0a" and res["render_size"] > 0, "render did not write a PNG"
    assert res["disabled"] and res["returncode"] == 0, log


@needs_bpy
def test_sheet_through_installed_extension(installed):
    """export_sheet in the installed extension: the bundled matplotlib (not the
    venv's), the Agg backend, its config/cache in the extension's user folder."""
    if not _blender_layer_present():
        pytest.skip("waits on the Blender layer: xsection_addon/blender/ is not in this checkout yet")
    res = installed
    log = res["log"][-8000:]
    assert "export_sheet" in res["steps"], f"flow failed after steps {res['steps']}:\n{res['error']}\n{log}"
    assert res["sheet"] == ["FINISHED"], res
    pdf, png = res.get("sheet_pdf"), res.get("sheet_png")
    assert pdf and pdf["head"].startswith(b"%PDF-".hex()) and pdf["size"] > 10_000, pdf
    assert pdf["fonts"] >= 1, "no embedded font in the PDF sheet"
    assert png and png["head"] == "89504e470d0a1a0a" and png["size"] > 10_000, png
    h, w = res["sheet_png_shape"][:2]
    assert abs(w - 297 / 25.4 * 100) <= 2 and abs(h - 210 / 25.4 * 100) <= 2, "not A4 landscape at 100 dpi"
    assert res["sheet_png_dark"] > 2000, "the PNG sheet has next to no ink (no poché?)"
    ext_sp = os.path.join(res["base"], "blender_user", "extensions", ".local")
    mpl = res["mpl"]
    assert mpl["file"].startswith(ext_sp), f"matplotlib not from the bundled wheel: {mpl['file']}"
    assert mpl["version"] == _requirement_pins()["matplotlib"]
    for name, path in res["mpl_dep_files"].items():
        assert path and path.startswith(ext_sp), f"{name} not from the bundled wheel: {path}"
    assert mpl["backend"].lower() == "agg" and not res["pyplot_imported"] and res["gui_modules"] == [], res
    user_dir = os.path.join(res["base"], "blender_user", "extensions", ".user", "user_default", "xsection")
    assert mpl["configdir"] == mpl["cachedir"] == mpl["env"] == os.path.join(user_dir, "matplotlib"), mpl
    assert res["mpl_font_cache"], "no matplotlib font cache in the extension's user folder"
