"""Section series: one pass, exact slab membership, same sections as `section`, files."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from xs_testutil import ROOT
from xsection_addon.core.cloud import MemorySource, PointCloud
from xsection_addon.core.drawings.backdrop import make_backdrop
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.runs.series import (BackdropSpec, SeriesSource, axis_series, iter_series,
                                             offset_series, run_series, scan_series, series_values)
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section
from xsection_addon.core.section.plane import Plane
from xsection_addon.core.section.slab import SlabWindow, select_points
from xsection_synth import ruins


@pytest.fixture(scope="module")
def ruin():
    return ruins.sample_ruin("medium", size=0.5)


class CountingSource(MemorySource):
    """Counts full column reads; refuses slab queries (the series must not ask for one per plane)."""

    def __init__(self, cloud):
        super().__init__(cloud)
        self.column_reads = 0

    def columns(self):
        self.column_reads += 1
        return super().columns()


def test_series_values():
    assert series_values(1.0, 2.0, 0.5) == [1.0, 1.5, 2.0]
    assert series_values(0.0, 1.0, 0.3) == [0.0, 0.3, 0.6, 0.9]
    names = [n for n, _ in axis_series("y", -1.0, 0.0, 0.5)]
    assert names == ["000_y-1.000", "001_y-0.500", "002_y+0.000"]
    for bad in ((0, 1, 0), (1, 0, 0.5), (0, 1, -1)):
        with pytest.raises(XSectionError):
            series_values(*bad)


@pytest.mark.parametrize("shifted", [False, True])
def test_slab_membership_is_bitwise_that_of_select_points(shifted):
    """Points exactly on the slab boundaries (and one float32 ulp either side)."""
    rng = np.random.default_rng(0)
    planes = axis_series("y", 0.0, 3.0, 0.25)                 # step < t: slabs overlap
    t = 0.5
    edges = np.array([p.origin[1] + s * t / 2 for _, p in planes for s in (-1, 1)], np.float32)
    ys = np.concatenate([edges, np.nextafter(edges, np.float32(10)), np.nextafter(edges, np.float32(-10)),
                         rng.uniform(-0.5, 3.5, 20000).astype(np.float32)])
    xyz = np.stack([rng.uniform(0, 5, len(ys)), ys, rng.uniform(0, 3, len(ys))], 1).astype(np.float32)
    xyz[5, 0] = np.nan                                          # a non-finite point is dropped and counted
    shift = np.array([500000.0, 5400000.0, 300.0]) if shifted else np.zeros(3)
    cloud = PointCloud(xyz=xyz, shift=shift)
    src = MemorySource(cloud)
    planes = [(n, Plane.axis("y", p.origin[1] + shift[1])) for n, p in planes]
    oblique = offset_series(Plane.from_normal(shift + (1.0, 1.0, 0.0), (0.6, 0.8, 0.0)), -1.0, 1.0, 0.2)
    for fam in (planes, oblique):
        pls = [p for _, p in fam]
        scan = scan_series(src, pls, t / 2, None, None)
        ss = SeriesSource(src, pls, scan)
        for i, p in enumerate(pls):
            got = ss.select(SlabWindow(p, -t / 2, t / 2))
            ref = select_points(src, p, -t / 2, t / 2)
            assert np.array_equal(got.index, ref.index), i
            assert np.array_equal(got.u, ref.u) and np.array_equal(got.d, ref.d)
            assert got.nonfinite == ref.nonfinite and got.total_points == ref.total_points


def test_series_equals_separate_sections_in_one_pass(ruin):
    _, cloud = ruin
    src = CountingSource(cloud)
    planes = axis_series("y", 2.0, 9.0, 0.7)
    items = list(iter_series(src, planes, SectionParams()))
    assert src.column_reads == 1                       # ONE scan for all 11 planes
    frames = {it[3].frame for it in items}
    assert len(frames) == 1                            # one common frame
    fr = frames.pop()
    for i in (0, 4, 10):
        _, name, plane, res, _ = items[i]
        single = run_section(MemorySource(cloud), plane, SectionParams(frame=[fr.u0, fr.v1, fr.u1, fr.v0]))
        assert np.array_equal(res.mask, single.mask), name
        assert res.slab_points == single.slab_points
        assert res.params["frame"] == single.params["frame"]


def test_oblique_series_and_own_frames(ruin):
    _, cloud = ruin
    base = Plane.from_normal((6.0, 6.0, 0.0), (np.cos(0.5), np.sin(0.5), 0.0))
    planes = offset_series(base, -1.0, 1.0, 1.0)
    items = list(iter_series(cloud, planes, SectionParams(), frame_mode="own"))
    for _, name, plane, res, _ in items:
        single = run_section(cloud, plane, SectionParams())
        assert res.frame == single.frame and np.array_equal(res.mask, single.mask), name


def test_run_series_files_index_and_empty_slabs(ruin, tmp_path):
    _, cloud = ruin
    planes = axis_series("x", 4.0, 30.0, 6.5)          # the last planes are beyond the site: empty
    out = tmp_path / "ser"
    res = run_series(cloud, planes, out, SectionParams(), backdrop=BackdropSpec(depth_limit=5.0),
                     stages=False, vectors={"svg": True, "dxf": False, "scale": 100})
    idx = json.load(open(out / "index.json"))
    assert idx["format"] == "xsection-series" and idx["count"] == len(planes)
    assert idx["empty"] >= 1 and any("empty slab" in w for w in idx["warnings"])
    g = idx["common_frame"]["geotransform"]
    full = [e for e in idx["sections"] if not e["empty"]]
    assert len(full) >= 2
    for e in full:
        meta = json.load(open(out / e["dir"] / "section.json"))
        assert meta["geotransform"] == g                        # they stack
        assert meta["plane"] == e["plane"]
        for f in ("mask.png", "section.png", "backdrop.png", "outline.svg"):
            assert os.path.exists(out / e["dir"] / f), f
    assert (out / "contact.png").stat().st_size > 1000
    assert not [p for p in os.listdir(tmp_path) if "partial" in p]
    # the sweep backdrop equals the single-section backdrop
    e = full[1]
    plane = Plane.from_dict(e["plane"])
    from xsection_addon.core.section.raster import Frame
    import cv2
    fr = Frame.from_geotransform(g, idx["common_frame"]["width"], idx["common_frame"]["height"])
    one = make_backdrop(cloud, plane, fr, depth_limit=5.0)
    got = cv2.cvtColor(cv2.imread(str(out / e["dir"] / "backdrop.png")), cv2.COLOR_BGR2RGB)
    assert np.mean(np.all(got == one.image, axis=2)) > 0.999


def test_all_empty_series_writes_nothing(ruin, tmp_path):
    _, cloud = ruin
    with pytest.raises(XSectionError, match="empty"):
        run_series(cloud, axis_series("x", 100.0, 101.0, 0.5), tmp_path / "none", SectionParams())
    assert os.listdir(tmp_path) == []


def test_series_cli(tmp_path):
    rng = np.random.default_rng(1)
    from xs_testutil import room_cloud
    xyz, _ = room_cloud(spacing=0.05)
    ply = tmp_path / "room.ply"
    write_ply(str(ply), xyz)
    out = tmp_path / "s"
    r = subprocess.run([sys.executable, "-m", "xsection_addon", "series", str(ply), "--axis", "z", "--from", "0.5",
                        "--to", "2.0", "--step", "0.5", "--pixel", "0.05", "--out", str(out), "--no-stages"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "series: 4 sections" in r.stdout
    idx = json.load(open(out / "index.json"))
    assert [e["name"] for e in idx["sections"]] == ["000_z+0.500", "001_z+1.000", "002_z+1.500", "003_z+2.000"]
    assert os.path.exists(out / "000_z+0.500" / "mask.pgw")      # plans get world files
    r = subprocess.run([sys.executable, "-m", "xsection_addon", "series", str(ply), "--axis", "z", "--from", "1",
                        "--to", "0", "--step", "0.5", "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("error:") and "Traceback" not in r.stderr
    assert not os.path.exists(tmp_path / "bad")
