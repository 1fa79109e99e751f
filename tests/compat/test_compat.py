"""The extension in every supported Blender: install the linux zip into each bpy version and
run the whole scenario there (``tests/compat/scenario.py``), then judge what it wrote.

Each bpy version has its own venv, ``.venv-compat/<version>/``, made by
``tests/compat/venv.sh`` from ``tests/compat/requirements-bpy-<version>.txt`` (only bpy
and its numpy: the extension brings the rest).  Which versions run:

* ``XSECTION_COMPAT="4.2.23 5.2.4"`` (``make test``: the oldest and the newest) or all
  four (``make test-compat``); a version named there whose venv is missing fails;
* unset (plain ``pytest tests``): the versions whose venv is there, the rest skip.

The zip is ``XSECTION_COMPAT_ZIP`` when set (``make test-compat`` builds ``dist/`` with
``make extension`` first), else the linux-x64 zip built here into a temp folder with
``tools/build_extension.py`` (wheels reused from ``wheels/``).

Every scenario runs in a fresh temp folder with an empty Blender user folder
(``BLENDER_USER_RESOURCES``), Python's isolated mode (``-I``: no checkout on
``sys.path``, no ``PYTHON*`` variables, no user site) and a ``HOME`` that cannot be
written; the scenario disables the extension before it exits.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
SCENARIO = os.path.join(HERE, "scenario.py")
BUILD = os.path.join(REPO, "tools", "build_extension.py")
COMPAT_DIR = os.environ.get("COMPAT_DIR") or os.path.join(REPO, ".venv-compat")
ALL_VERSIONS = sorted((m.group(1) for m in (re.match(r"requirements-bpy-(.+)\.txt$", f) for f in os.listdir(HERE))
                       if m), key=lambda v: tuple(int(x) for x in v.split(".")))
REQUESTED = os.environ.get("XSECTION_COMPAT", "").split()
VERSIONS = REQUESTED or ALL_VERSIONS
RUN_TIMEOUT_S = 300
#: the scenario's plan: walls are 0.25 m thick, outer faces at +-2.5 m (a 5 m room)
PLANE_Z, OUTER, INNER = 1.2, 2.5, 2.25
WALL_AREA = (2 * OUTER) ** 2 - (2 * INNER) ** 2          # 4.75 m²


def _pins(version: str) -> dict:
    pins = {}
    with open(os.path.join(HERE, f"requirements-bpy-{version}.txt"), encoding="utf-8") as fh:
        text = fh.read()
    for m in re.finditer(r"^([A-Za-z0-9_.-]+)==(\S+)", text, re.M):
        pins[m.group(1).lower()] = m.group(2)
    pins["python"] = re.match(r"# python: *([0-9.]+)", text).group(1)
    return pins


def _venv_python(version: str) -> str:
    return os.path.join(COMPAT_DIR, version, "bin", "python")


def _write_room(path: str) -> None:
    """A 5 m square room of 0.25 m walls, 3 m high, both faces of every wall sampled, stone-coloured."""
    rng = np.random.default_rng(11)
    step, h = 0.04, 3.0
    pts = []
    for half in (OUTER, INNER):
        s = np.arange(-half, half, step)
        z = np.arange(0.0, h, step)
        ss, zz = (a.ravel() for a in np.meshgrid(s, z))
        for x, y in ((ss, np.full_like(ss, -half)), (ss, np.full_like(ss, half)),
                     (np.full_like(ss, -half), ss), (np.full_like(ss, half), ss)):
            pts.append(np.column_stack([x, y, zz]))
    xyz = np.concatenate(pts)
    xyz = (xyz + rng.normal(0.0, 0.003, xyz.shape)).astype("<f4")
    rgb = np.clip(np.array([176.0, 164.0, 142.0]) + rng.normal(0.0, 12.0, (len(xyz), 1)), 0, 255).astype("u1")
    rec = np.empty(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["red"], rec["green"], rec["blue"] = rgb.T
    header = ("ply\nformat binary_little_endian 1.0\ncomment xsection compat room\n"
              f"element vertex {len(rec)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n").encode("ascii")
    with open(path, "wb") as fh:
        fh.write(header + rec.tobytes())


@pytest.fixture(scope="module")
def compat_zip(tmp_path_factory) -> str:
    given = os.environ.get("XSECTION_COMPAT_ZIP")
    if given:
        assert os.path.isfile(given), f"XSECTION_COMPAT_ZIP={given} does not exist (make extension first)"
        return os.path.abspath(given)
    import importlib.util
    if importlib.util.find_spec("bpy") is None:
        pytest.skip("bpy is not installed in this venv: tools/build_extension.py needs its blender_ext.py")
    base = tmp_path_factory.mktemp("compat-build")
    proc = subprocess.run([sys.executable, BUILD, "--platform", "linux-x64", "--output-dir", str(base / "dist"),
                           "--build-dir", str(base / "stage")], cwd=REPO, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=900)
    if proc.returncode == 3:
        pytest.skip("PyPI unreachable for the wheel download (wheels/ lacks them):\n" + proc.stdout[-2000:])
    assert proc.returncode == 0, f"build_extension.py failed ({proc.returncode}):\n{proc.stdout}"
    zips = sorted(os.listdir(base / "dist"))
    assert len(zips) == 1 and zips[0].endswith("-linux_x64.zip"), zips
    return str(base / "dist" / zips[0])


@pytest.fixture(scope="module")
def room_ply(tmp_path_factory) -> str:
    path = str(tmp_path_factory.mktemp("compat-cloud") / "room.ply")
    _write_room(path)
    return path


def _run_scenario(version: str, zip_path: str, cloud: str, base) -> dict:
    py = _venv_python(version)
    if not os.path.isfile(os.path.join(COMPAT_DIR, version, ".installed")) or not os.access(py, os.X_OK):
        msg = f"no venv for bpy {version} in {COMPAT_DIR}/{version} (make it with: tests/compat/venv.sh {version})"
        if version in REQUESTED:
            pytest.fail(msg)
        pytest.skip(msg)
    work, user, out = base / "cwd", base / "user", base / "out"
    for d in (work, user, out):
        d.mkdir()
    (base / "home-is-a-file").write_text("")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "MPL", "XDG_", "BLENDER_"))
           and k not in ("VIRTUAL_ENV",)}
    env["HOME"] = str(base / "home-is-a-file" / "home")        # nothing can be written there
    args = dict(zip=zip_path, user=str(user), cloud=cloud, out=str(out), plane=f"z={PLANE_Z}", resolution=480)
    try:
        proc = subprocess.run([py, "-I", SCENARIO, json.dumps(args)], cwd=str(work), env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"bpy {version}: the scenario did not finish in {RUN_TIMEOUT_S} s (an Operator left "
                    f"registered at exit hangs bpy 4.5 / 5.0):\n{(exc.stdout or '')[-4000:]}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("XSECTION_COMPAT ")]
    assert lines, f"bpy {version}: no result from the scenario (status {proc.returncode}):\n{proc.stdout[-6000:]}"
    res = json.loads(lines[-1][len("XSECTION_COMPAT "):])
    res.update(log=proc.stdout, returncode=proc.returncode, user=str(user))
    return res


def _check_section(res: dict) -> None:
    import cv2
    sec = res["section_dir"]
    with open(os.path.join(sec, "section.json"), encoding="utf-8") as fh:
        meta = json.load(fh)
    mask = cv2.imread(os.path.join(sec, "mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask is not None and mask.ndim == 2 and mask.shape == (meta["height"], meta["width"])
    g = meta["geotransform"]
    o, u, v = (np.asarray(meta["plane"][k], float) for k in ("origin", "u", "v"))
    assert np.allclose(meta["plane"]["normal"], [0, 0, 1]) and abs(o[2] - PLANE_Z) < 1e-9, meta["plane"]
    rows, cols = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
    pu = g[0] + (cols + 0.5) * g[1] + (rows + 0.5) * g[2]
    pv = g[3] + (cols + 0.5) * g[4] + (rows + 0.5) * g[5]
    world = o + pu[..., None] * u + pv[..., None] * v
    r = np.maximum(np.abs(world[..., 0]), np.abs(world[..., 1]))       # square "radius" of a pixel centre
    px = float(meta["pixel"])
    filled = mask > 0
    in_wall = (r > INNER + 1.5 * px) & (r < OUTER - 1.5 * px)
    room = r < INNER - 5 * px
    outside = r > OUTER + 5 * px
    assert in_wall.sum() > 1000, "the frame does not hold the walls"
    wall_cover = float(filled[in_wall].mean())
    assert wall_cover > 0.97, f"only {wall_cover:.1%} of the wall pixels are section"
    assert not filled[room].any(), f"{int(filled[room].sum())} section pixels inside the room"
    assert not filled[outside].any(), f"{int(filled[outside].sum())} section pixels outside the walls"
    area = float(filled.sum()) * px * px
    assert abs(area - WALL_AREA) < 0.08 * WALL_AREA, f"section area {area:.2f} m², walls {WALL_AREA:.2f} m²"
    assert res["textured_objects"], "no object with an image-textured material after section"


def _check_render(path: str) -> None:
    import cv2
    assert os.path.isfile(path), f"the render did not write {path}"
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (480, 480), None if img is None else img.shape
    grey = img.astype(np.float64).mean(axis=2)
    assert grey.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50, "the render is blank"
    dark = grey < 60
    # the poché ring: dark pixels, a good part of the image, none in the middle of the room
    assert 0.04 < dark.mean() < 0.5, f"{dark.mean():.1%} of the render is poché-dark"
    h, w = grey.shape
    assert not dark[h // 3: 2 * h // 3, w // 3: 2 * w // 3].any(), "poché in the middle of the room"
    # the ring is closed: every side of the image has dark pixels near its edge
    ys, xs = np.nonzero(dark)
    assert xs.min() < w * 0.2 and xs.max() > w * 0.8 and ys.min() < h * 0.2 and ys.max() > h * 0.8


def _check_exports(res: dict) -> None:
    import cv2
    # SVG: parses, true-scale paper size in mm, a filled path
    root = ET.parse(res["svg"]).getroot()
    assert root.tag.endswith("svg"), root.tag
    width_mm = float(root.get("width").removesuffix("mm"))
    assert 50 <= width_mm <= 80, f"SVG {root.get('width')} wide for a 5 m room at 1:100"
    paths = [el for el in root.iter() if el.tag.endswith("path") and el.get("d")]
    assert paths, "no path in the SVG"
    # DXF: ezdxf reads it back, with the section's hatch / outline
    import ezdxf
    doc = ezdxf.readfile(res["dxf"])
    kinds = {e.dxftype() for e in doc.modelspace()}
    assert kinds & {"HATCH", "LWPOLYLINE", "POLYLINE"}, kinds
    # the sheet: a PDF and an A4 landscape PNG at 100 dpi, with ink
    with open(res["sheet_pdf"], "rb") as fh:
        pdf = fh.read()
    assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-1024:] and len(pdf) > 10_000, len(pdf)
    assert pdf.count(b"/FontFile") >= 1, "no embedded font in the PDF sheet"
    png = cv2.imread(res["sheet_png"], cv2.IMREAD_COLOR)
    assert png is not None, res["sheet_png"]
    h, w = png.shape[:2]
    assert abs(w - 297 / 25.4 * 100) <= 2 and abs(h - 210 / 25.4 * 100) <= 2, (w, h)
    assert int((png.max(axis=2) < 64).sum()) > 2000, "the PNG sheet has next to no ink"


@pytest.mark.parametrize("version", VERSIONS)
def test_scenario(version, compat_zip, room_ply, tmp_path):
    assert version in ALL_VERSIONS, f"no tests/compat/requirements-bpy-{version}.txt (known: {ALL_VERSIONS})"
    pins = _pins(version)
    res = _run_scenario(version, compat_zip, room_ply, tmp_path)
    log = res["log"][-8000:]
    where = f"bpy {version}, steps {res['steps']}"
    assert res["error"] is None, f"{where}:\n{res['error']}\n{log}"
    assert res["bpy"].split()[0] == version, res["bpy"]
    assert res["python"].rsplit(".", 1)[0] == pins["python"], res["python"]
    assert res["numpy"] == pins["numpy"], f"Blender's numpy is {res['numpy']}, pinned {pins['numpy']}"
    # installed with Blender's own installer into the empty user folder, run from there
    assert res["install"] == ["FINISHED"] and res["enabled"], res.get("install")
    assert res["module_file"].startswith(res["user"]), res["module_file"]
    assert res["checkout_modules"] == [] and res["checkout_on_path"] == [], "the checkout leaked in"
    # every bundled module loads, from the wheels Blender unpacked for this Python
    pyver = pins["python"]
    ext_sp = os.path.join(res["user"], "extensions", ".local", "lib", f"python{pyver}", "site-packages")
    for name, info in res["modules"].items():
        assert "error" not in info, f"{where}: bundled {name} does not load: {info['error']}"
        assert info["file"].startswith(ext_sp), f"{where}: {name} from {info['file']}, not the bundled wheel"
    cp = "cp" + pyver.replace(".", "")
    unpacked = res["unpacked"]
    assert not any(k.lower().startswith("numpy") for k in unpacked), "numpy was unpacked: Blender ships it"
    for info_dir, tags in unpacked.items():
        interp = {t.split("-")[0] for t in tags}
        abis = {t.split("-")[1] for t in tags}
        assert interp <= {cp, "py3", "py2", "cp37"} and (abis <= {"none", "abi3"} or cp in interp), \
            f"{where}: {info_dir} is a wheel for {sorted(tags)}, not Python {pyver}"
    for dist in ("lazrs", "pye57", "matplotlib", "contourpy", "kiwisolver", "pillow"):
        tags = next((t for k, t in unpacked.items() if k.lower().startswith(dist + "-")), None)
        assert tags and all(t.startswith(f"{cp}-{cp}-") for t in tags), f"{where}: {dist} unpacked as {tags}"
    # the flow
    assert res["import_cloud"] == ["FINISHED"] and res["objects_after_import"], res["import_cloud"]
    assert res["add_section_plane"] == ["FINISHED"], res["add_section_plane"]
    assert res["section"] == ["FINISHED"] and res["section_objects"], res["section"]
    _check_section(res)
    assert res["render"] == ["FINISHED"], res["render"]
    _check_render(res["render_png"])
    assert res["export_svg"] == ["FINISHED"] and res["export_dxf"] == ["FINISHED"], (res["export_svg"],
                                                                                     res["export_dxf"])
    assert res["export_sheet"] == ["FINISHED"], res["export_sheet"]
    _check_exports(res)
    # and it leaves cleanly
    assert res["disabled"] and res["returncode"] == 0, f"{where}: exit status {res['returncode']}\n{log}"
    print(f"bpy {version} (Python {res['python']}, numpy {res['numpy']}): {res['times']}")
