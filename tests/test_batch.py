"""Batch sections: tiles OR-combined per plane equal the single-file section; Dask equals one process."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from xs_testutil import ROOT, room_cloud
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.io import index as ix
from xsection_addon.core.io.readers.las import write_las
from xsection_addon.core.io.readers.ply import write_ply
from xsection_addon.core.runs import batch
from xsection_addon.core.section.params import SectionParams
from xsection_addon.core.section.pipeline import run_section

PLANES = [{"name": "plan", "plane": "z=1.0"},
          {"name": "side", "plane": "x=2.0"},
          {"name": "oblique", "origin": [2.0, 1.5, 1.0], "normal": [1.0, 1.0, 0.2], "thickness": 0.3}]
FRAMES = {"plan": [-1, -1, 5, 4], "side": [-1, -1, 4, 3.5], "oblique": [-3, -1, 3, 3.5]}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Two rooms side by side: one PLY holding both, and each room as its own file (two tiles)."""
    base = tmp_path_factory.mktemp("site")
    rng = np.random.default_rng(0)
    a, _ = room_cloud(spacing=0.025, seed=1)
    b, _ = room_cloud(spacing=0.025, seed=2, offset=(5.4, 0.0, 0.0))
    a = a + rng.normal(0, 0.004, a.shape)
    b = b + rng.normal(0, 0.004, b.shape)
    whole = str(base / "site.ply")
    write_ply(whole, np.concatenate([a, b]))
    pa, pb = str(base / "a.las"), str(base / "b.ply")
    write_las(pa, [(a, {})], scale=2.0 ** -20, offset=(0, 0, 0))   # lossless for float32 values
    write_ply(pb, b)
    return {"whole": whole, "parts": [pa, pb], "base": base}


def _jobs(frames=True):
    entries = [dict(e, frame=FRAMES[e["name"]]) if frames else dict(e) for e in PLANES]
    return batch.load_planes(entries)


def test_batch_equals_run_section_every_stage(site, monkeypatch):
    monkeypatch.setattr(batch, "BLOCK", 40_000)   # many tiles of one file
    params = SectionParams(pixel=0.02)
    res = batch.run_batch([site["whole"]], _jobs(), params, tile_points=40_000)
    assert res.tiles >= 5
    for job in _jobs():
        ref = run_section(site["whole"], job.plane, SectionParams(pixel=0.02, thickness=job.thickness,
                                                                  frame=job.frame))
        got = res.results[job.name]
        assert list(got.stages) == list(ref.stages)
        for name, img in ref.stages.items():
            assert np.array_equal(img, got.stages[name]), (job.name, name)
        assert got.slab_points == ref.slab_points
        assert ref.stats.get("subpixel_cleared", 0) > 0     # the trim had work to do, and matched


def test_tiles_as_files_and_index_match_one_file(site, tmp_path):
    params = SectionParams(pixel=0.02)
    one = batch.run_batch([site["whole"]], _jobs(), params)
    two = batch.run_batch(site["parts"], _jobs(), params)
    # the site indexed (small cells, several partitions) and read cell group by cell group
    src = batch._source(site["whole"])
    grid = ix.choose_grid(src.local_xyz()[::5], src.count, target=4000)
    idx = ix.build_index(src, str(tmp_path / "site.xsidx"), grid=grid)
    three = batch.run_batch([idx], _jobs(), params, tile_points=20_000)
    assert three.tiles >= 3
    for job in _jobs():
        a = one.results[job.name].stages
        for other in (two, three):
            b = other.results[job.name].stages
            for name in a:
                assert np.array_equal(a[name], b[name]), (job.name, name)


def test_dask_two_workers_equals_one_process(site, tmp_path):
    pytest.importorskip("distributed")
    params = SectionParams(pixel=0.02)
    jobs = _jobs(frames=False)    # frames from the combined rasters
    ref = batch.run_batch(site["parts"], jobs, params, tile_points=60_000)
    got = batch.run_batch(site["parts"], jobs, params, workers=2, tile_points=60_000,
                          out_dir=str(tmp_path / "out"))
    assert got.workers == "local Dask cluster, 2 worker processes"
    import cv2
    for job in jobs:
        r = ref.results[job.name]
        folder = got.written[job.name]
        mask = cv2.imread(os.path.join(folder, "mask.png"), cv2.IMREAD_UNCHANGED)
        assert mask.shape == r.mask.shape and np.array_equal(mask > 0, r.mask > 0), job.name
        meta = json.load(open(os.path.join(folder, "section.json")))
        assert meta["geotransform"] == r.frame.geotransform
        assert meta["points_in_slab"] == r.slab_points
        raw = cv2.imread(os.path.join(folder, "stage_1_raw.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(raw > 0, r.stages["raw"] > 0)


def test_batch_bad_input(site, tmp_path):
    with pytest.raises(XSectionError, match="--auto is not supported"):
        batch.run_batch([site["whole"]], _jobs(), SectionParams(auto=True))
    with pytest.raises(XSectionError, match="lists no planes"):
        batch.load_planes([])
    with pytest.raises(XSectionError, match="repeated"):
        batch.load_planes([{"name": "a", "plane": "z=1"}, {"name": "a", "plane": "z=2"}])
    with pytest.raises(XSectionError, match="empty slab for plane 'high'"):
        batch.run_batch([site["whole"]], batch.load_planes([{"name": "high", "plane": "z=50"}]), SectionParams())
    series = batch.load_planes({"series": {"axis": "z", "from": 0.5, "to": 2.0, "step": 0.5}})
    assert [j.plane.origin[2] for j in series] == [0.5, 1.0, 1.5, 2.0]


def test_batch_cli(site, tmp_path):
    planes = tmp_path / "planes.json"
    planes.write_text(json.dumps({"planes": PLANES[:2]}))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.run([sys.executable, "-m", "xsection_addon", "batch", *site["parts"], "--planes", str(planes),
                           "--out", str(out), "--no-stages"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (out / "plan" / "mask.png").exists() and (out / "side" / "section.json").exists()
    summary = json.load(open(out / "batch.json"))
    assert [p["name"] for p in summary["planes"]] == ["plan", "side"]
    bad = subprocess.run([sys.executable, "-m", "xsection_addon", "batch", site["whole"], "--planes",
                          str(tmp_path / "missing.json"), "--out", str(tmp_path / "o2")], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.startswith("error: cannot read the planes file")
    assert not (tmp_path / "o2").exists()


