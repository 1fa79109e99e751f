"""The command line: success output, and every bad input fails cleanly."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from xs_testutil import ROOT, SHARED_DATA, room_cloud
from xsection_addon.core.io.readers.ply import write_ply

# Blocks bpy: any import of it inside the CLI fails loudly.
NO_BPY = "import sys; sys.modules['bpy'] = None; from xsection_addon.cli import main; sys.exit(main(sys.argv[1:]))"


def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-c", NO_BPY, *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def room_ply(tmp_path_factory):
    xyz, _ = room_cloud(spacing=0.04)
    p = tmp_path_factory.mktemp("data") / "room.ply"
    write_ply(str(p), xyz)
    return p


def test_section_succeeds_without_bpy(room_ply, tmp_path):
    out = tmp_path / "out"
    r = cli("section", room_ply, "--plane", "z=1.0", "--pixel", "0.04", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "section top:" in r.stdout
    meta = json.load(open(out / "section.json"))
    assert meta["plane"]["name"] == "top" and meta["width"] > 0
    assert (out / "mask.png").exists() and (out / "section.png").exists()


def test_arbitrary_plane_from_cli(room_ply, tmp_path):
    r = cli("section", room_ply, "--origin", "2,1.5,1", "--normal", "0.3,1,0", "--pixel", "0.04",
            "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    meta = json.load(open(tmp_path / "o" / "section.json"))
    assert np.allclose(np.array(meta["plane"]["normal"]), np.array([0.3, 1, 0]) / np.hypot(0.3, 1))


def _bad(r, out, fragment):
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert fragment in lines[0], lines[0]
    assert not os.path.exists(out)
    assert not any(n.startswith(".out.partial") for n in os.listdir(os.path.dirname(out)))


def test_missing_file(tmp_path):
    out = tmp_path / "out"
    _bad(cli("section", tmp_path / "nope.ply", "--plane", "z=0", "--out", out), out, "not found")


def test_unknown_extension(tmp_path):
    f = tmp_path / "cloud.foo"
    f.write_text("1 2 3\n")
    out = tmp_path / "out"
    _bad(cli("section", f, "--plane", "z=0", "--out", out), out, "unknown point file extension")


def test_malformed_ply(tmp_path):
    f = tmp_path / "bad.ply"
    f.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty floot x\nend_header\n")
    out = tmp_path / "out"
    _bad(cli("section", f, "--plane", "z=0", "--out", out), out, "malformed PLY")


def test_truncated_ply(tmp_path, room_ply):
    f = tmp_path / "trunc.ply"
    f.write_bytes(room_ply.read_bytes()[:-5000])
    out = tmp_path / "out"
    _bad(cli("section", f, "--plane", "z=1", "--out", out), out, "truncated PLY")


def test_nan_points_dropped_and_counted(tmp_path):
    xyz, _ = room_cloud(spacing=0.04)
    xyz[:7, 0] = np.nan
    xyz[7:10, 2] = np.inf
    xyz[:10, 2] = 1.0   # in the slab, so the NaN x matters
    xyz[7:10, 2] = np.inf
    f = tmp_path / "nan.ply"
    write_ply(str(f), xyz)
    r = cli("section", f, "--plane", "z=1", "--pixel", "0.04", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "dropped 10 points with NaN/inf coordinates" in r.stderr
    assert json.load(open(tmp_path / "o" / "section.json"))["stats"]["nonfinite_dropped"] == 10


def test_all_nan_is_empty_slab(tmp_path):
    f = tmp_path / "nan.ply"
    write_ply(str(f), np.full((50, 3), np.nan))
    out = tmp_path / "out"
    _bad(cli("section", f, "--plane", "z=1", "--out", out), out, "empty slab")


def test_empty_slab(room_ply, tmp_path):
    out = tmp_path / "out"
    _bad(cli("section", room_ply, "--plane", "z=50", "--out", out), out, "empty slab")


@pytest.mark.parametrize("t", ["0", "-0.5"])
def test_bad_thickness(room_ply, tmp_path, t):
    out = tmp_path / "out"
    _bad(cli("section", room_ply, "--plane", "z=1", "--thickness", t, "--out", out), out, "thickness")


def test_pixel_budget_refused_then_forced(room_ply, tmp_path):
    out = tmp_path / "out"
    _bad(cli("section", room_ply, "--plane", "z=1", "--pixel", "0.002", "--pixel-budget", "1",
             "--out", out), out, "pixel budget")
    r = cli("section", room_ply, "--plane", "z=1", "--pixel", "0.002", "--pixel-budget", "1",
            "--force", "--no-stages", "--out", out)
    assert r.returncode == 0, r.stderr


def test_bad_plane_and_frame(room_ply, tmp_path):
    out = tmp_path / "out"
    _bad(cli("section", room_ply, "--plane", "q=1", "--out", out), out, "cannot read plane")
    _bad(cli("section", room_ply, "--origin", "0,0", "--normal", "0,0,1", "--out", out), out, "--origin")
    _bad(cli("section", room_ply, "--plane", "z=1", "--frame", "0,0,1", "--out", out), out, "--frame")


def test_info(room_ply):
    r = cli("info", room_ply)
    assert r.returncode == 0 and "points" in r.stdout and "bounds" in r.stdout


def test_contract_on_real_floor_scan():
    tool = os.path.join(ROOT, "..", "shared", "tools", "check_contract.py")
    if not os.path.exists(tool) or not os.path.isdir(SHARED_DATA):
        pytest.skip("../shared (contract tool and real scans) not present: only in the project's CI")
    r = subprocess.run([sys.executable, tool], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "contract holds" in r.stdout
