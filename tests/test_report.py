"""The HTML report: from output folders and from a run; self-contained."""
import base64
import os
import re

import pytest

from xs_cliutil import cli, one_line_error
from xs_testutil import room_cloud
from xsection_addon.core.analysis.subdivision import subdivide
from xsection_addon.core.io.readers.ply import write_ply
from xsection_synth import meshes as mg


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("rep")
    v, f = mg.room_mesh()
    for _ in range(4):
        v, f, _ = subdivide(v, f)
    write_ply(str(d / "room_mesh.ply"), v, faces=f)
    xyz, _ = room_cloud(spacing=0.04)
    write_ply(str(d / "room.ply"), xyz)
    return d


def images(page):
    return re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)


def test_report_from_output_folders(data, tmp_path):
    assert cli("section", data / "room.ply", "--plane", "z=1.0", "--out", tmp_path / "s1").returncode == 0
    assert cli("evaluate", data / "room_mesh.ply", "--plane", "z=0.8", "--out", tmp_path / "ev").returncode == 0
    assert cli("density", data / "room.ply", "--plane", "z=1.0", "--out", tmp_path / "dn").returncode == 0
    out = tmp_path / "r.html"
    r = cli("report", tmp_path / "s1", tmp_path / "ev", tmp_path / "dn", "--title", "Room", "--out", out)
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    import json
    ev = json.load(open(tmp_path / "ev" / "evaluation.json"))
    assert f"{ev['iou']:.4g}" in page and "<h1>Room</h1>" in page
    imgs = images(page)
    assert len(imgs) == 4                       # section, overlay, spacing histogram, spacing map
    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in imgs)
    assert "http://" not in page and "https://" not in page and "<script" not in page
    # a folder of folders works too
    r = cli("report", tmp_path, "--out", tmp_path / "all.html")
    assert r.returncode == 0 and len(images((tmp_path / "all.html").read_text())) == len(imgs)


def test_report_runs_sections_itself(data, tmp_path):
    out = tmp_path / "run.html"
    r = cli("report", "--cloud", data / "room_mesh.ply", "--plane", "z=0.8", "--plane", "x=2.0", "--no-ground",
            "--density", "--save", tmp_path / "saved", "--out", out)
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    assert page.count("<h3>") == 2 and "IoU" in page and "Spacing in the slice" in page
    assert (tmp_path / "saved" / "top_z=0.8" / "mask.png").exists()
    assert (tmp_path / "saved" / "side_x=2" / "section.json").exists()


@pytest.mark.parametrize("args, fragment", [
    ([], "needs output folders"),
    (["--cloud", "{room}"], "at least one --plane"),
    (["--plane", "z=1"], "need --cloud"),
    (["{nowhere}"], "not a folder"),
])
def test_report_bad_input(data, tmp_path, args, fragment):
    args = [a.format(room=data / "room.ply", nowhere=tmp_path / "nope") for a in args]
    out = tmp_path / "r.html"
    r = cli("report", *args, "--out", out)
    assert one_line_error(r, fragment), r.stderr
    assert not out.exists()


def test_report_on_the_real_floor_scan(shared_data, tmp_path):
    out = tmp_path / "floor.html"
    r = cli("report", "--cloud", os.path.join(shared_data, "scan2bim_floor_sample3.ply"), "--plane", "z=0.3",
            "--frame", "30,60,45,75", "--density", "--out", out)
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    assert "Density — scan2bim_floor_sample3.ply" in page and "Spacing in the slice" in page
    assert "points left out" in page and len(images(page)) == 3     # histogram, section, spacing map
