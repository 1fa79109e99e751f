#!/usr/bin/env python3
"""Big-data benchmarks: survey formats and clouds bigger than memory.

    .venv/bin/python benchmarks/bigdata.py prepare [--only 18m|100m|1b]   # data into bench_data/ (resumable)
    .venv/bin/python benchmarks/bigdata.py run [--only ...] [--no-doc]    # measure, print, update docs/benchmarks.md

Cases (every measurement runs in a fresh subprocess, so peak RSS — VmHWM —
is the section's own; bytes read come from /proc/self/io: ``rchar`` is what
the process asked the kernel for, ``read_bytes`` what came from the disk, which
is 0 when the page cache already held the file):

* **18m**: the 18M-point synthetic ruin (bench_data/ruin_18m.ply, made by
  ``sample``/the fidelity benchmark if missing) also written as LAZ with a
  2^-24 m scale, which holds every float32 coordinate of the PLY exactly —
  the two must give the same mask; times side by side.
* **100m**: a 100M-point LAS (six copies of the 18M ruin, each a random
  16.7M-point subset, on a 3 × 2 grid at UTM-like coordinates, rgb kept),
  written block by block with laspy: one section streamed (no index), then
  the first section with the automatic index (build + query) and a second
  one reading the index.
* **1b**: a billion points (64 copies of the ruin, random 15.6M-point
  subsets, on an 8 × 8 grid — a 256 × 208 m site) written straight into the
  ``.xsidx`` layout, streaming, never held in memory: a first plan section at
  z = 1.0 and a second one at z = 2.0, each in a fresh process.

Files are reused when present (delete bench_data/<name> to regenerate).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import BENCH_DATA, ROOT, machine, md_table, replace_block  # noqa: E402

ARLES = os.path.join(os.path.dirname(ROOT), "shared", "data", "arles_saint_blaise_5cm.ply")
ARLES_18M_PLY = os.path.join(BENCH_DATA, "arles_18m.ply")
ARLES_18M_LAZ = os.path.join(BENCH_DATA, "arles_18m.laz")
ARLES_110M_LAS = os.path.join(BENCH_DATA, "arles_110m.las")
ARLES_110M_PLY = os.path.join(BENCH_DATA, "arles_110m.ply")
#: the Arles plan: z = -1.5, t = 0.5 m, 2 cm pixels (a 2998 x 3216 px frame)
ARLES_PLANE, ARLES_T, ARLES_PIXEL = "z=-1.5", 0.5, 0.02
RUIN = os.path.join(BENCH_DATA, "ruin_18m.ply")
RUIN_LAZ = os.path.join(BENCH_DATA, "ruin_18m.laz")
IDX_1B = os.path.join(BENCH_DATA, "site_1b.xsidx")
UTM = np.array([512000.0, 5401000.0, 100.0])
PY = sys.executable


def log(msg):
    print(msg, flush=True)


def ruin_cloud():
    from xsection_addon.core.io.readers import open_cloud
    if not os.path.exists(RUIN):
        log("writing bench_data/ruin_18m.ply (synthetic ruin, dense, 18M points)")
        from xsection_synth import ruins
        _, cloud = ruins.sample_ruin("dense", seed=0, size=1.0, target_points=18_000_000)
        os.makedirs(BENCH_DATA, exist_ok=True)
        ruins.write_cloud(RUIN + ".partial", cloud)
        os.replace(RUIN + ".partial", RUIN)
    return open_cloud(RUIN).load()


# -- preparation -----------------------------------------------------------------
def arles_copies(copies: int, block: int = 4_000_000, seed: int = 10):
    """``(xyz float64, rgb uint8)`` blocks of ``copies`` copies of the shared Arles 5 cm
    cloud, in its own point order, copy after copy: copy 0 as it is, every other copy
    with its own Gaussian jitter of 1 cm on each coordinate."""
    from xsection_addon.core.io.readers import open_cloud
    if not os.path.exists(ARLES):
        raise SystemExit(f"missing {ARLES} (the shared data folder beside the repository)")
    cloud = open_cloud(ARLES).load()
    base = cloud.file_xyz
    rgb = cloud.attributes["rgb"]
    for c in range(copies):
        rng = np.random.default_rng(seed + c)
        for a in range(0, len(base), block):
            xyz = base[a:a + block]
            if c:
                xyz = xyz + rng.normal(0.0, 0.01, xyz.shape)
            yield xyz, rgb[a:a + block]


def write_las_fast(path: str, blocks, count: int, scale: float = 0.001) -> None:
    """An uncompressed LAS 1.2, point format 2, written with NumPy (a laspy header, the
    records straight from structured arrays): minutes faster than laspy for 100M points."""
    import laspy
    h = laspy.LasHeader(point_format=2, version="1.2")
    h.scales = np.full(3, scale)
    h.offsets = np.zeros(3)
    h.point_count = count
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    dt = h.point_format.dtype()
    tmp = path + ".partial"
    with open(tmp, "wb") as f:
        h.write_to(f)
        start = f.tell()
        n = 0
        for xyz, rgb in blocks:
            rec = np.zeros(len(xyz), dtype=dt)
            q = np.round(xyz / scale).astype(np.int32)
            rec["X"], rec["Y"], rec["Z"] = q[:, 0], q[:, 1], q[:, 2]
            rec["red"], rec["green"], rec["blue"] = (rgb.astype(np.uint16) * 257).T
            lo, hi = np.minimum(lo, q.min(axis=0) * scale), np.maximum(hi, q.max(axis=0) * scale)
            rec.tofile(f)
            n += len(xyz)
        assert n == count, (n, count)
        h.mins, h.maxs = lo, hi
        f.seek(0)
        h.write_to(f, ensure_same_size=True)
        assert f.tell() <= start
    os.replace(tmp, path)


def write_ply_blocks(path: str, blocks, count: int) -> None:
    """A binary PLY (float32 x y z, uchar rgb) written block by block (memory: one block)."""
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n"
            "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n").encode("ascii")
    n = 0
    with open(path + ".partial", "wb") as f:
        f.write(head)
        for xyz, rgb in blocks:
            rec = np.empty(len(xyz), dt)
            rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
            rec.tofile(f)
            n += len(xyz)
    assert n == count, (n, count)
    os.replace(path + ".partial", path)


def prepare_arles_110m_ply():
    """The 110M Arles replica also as binary PLY (what CloudCompare's Debian build can open)."""
    if not os.path.exists(ARLES_110M_PLY):
        t0 = time.perf_counter()
        write_ply_blocks(ARLES_110M_PLY, arles_copies(78), 78 * 1_417_080)
        log(f"wrote {ARLES_110M_PLY} ({os.path.getsize(ARLES_110M_PLY) / 1e9:.2f} GB) in "
            f"{time.perf_counter() - t0:.0f} s")


def prepare_arles():
    """The Arles cloud replicated: 18.4M points (13 copies) as PLY and LAZ, 110.5M (78 copies)
    as LAS; each copy but the first jittered by 1 cm."""
    from xsection_addon.core.io.readers.las import write_las
    from xsection_addon.core.io.readers.ply import write_ply
    os.makedirs(BENCH_DATA, exist_ok=True)
    n0 = 1_417_080
    if not os.path.exists(ARLES_18M_PLY):
        t0 = time.perf_counter()
        parts = list(arles_copies(13))
        xyz = np.concatenate([p[0] for p in parts])
        rgb = np.concatenate([p[1] for p in parts])
        del parts
        write_ply(ARLES_18M_PLY + ".partial", xyz, rgb=rgb)
        os.replace(ARLES_18M_PLY + ".partial", ARLES_18M_PLY)
        del xyz, rgb
        log(f"wrote {ARLES_18M_PLY} in {time.perf_counter() - t0:.0f} s")
    if not os.path.exists(ARLES_18M_LAZ):
        t0 = time.perf_counter()
        write_las(ARLES_18M_LAZ, ((x, {"rgb": c}) for x, c in arles_copies(13)), scale=0.001,
                  offset=(0, 0, 0), rgb=True)
        log(f"wrote {ARLES_18M_LAZ} ({os.path.getsize(ARLES_18M_LAZ) / 1e6:.0f} MB) in "
            f"{time.perf_counter() - t0:.0f} s")
    if not os.path.exists(ARLES_110M_LAS):
        t0 = time.perf_counter()
        write_las_fast(ARLES_110M_LAS, arles_copies(78), 78 * n0)
        log(f"wrote {ARLES_110M_LAS} ({os.path.getsize(ARLES_110M_LAS) / 1e9:.2f} GB) in "
            f"{time.perf_counter() - t0:.0f} s")


def prepare_18m():
    from xsection_addon.core.io.readers.las import write_las
    if os.path.exists(RUIN_LAZ):
        log(f"have {RUIN_LAZ}")
        return
    cloud = ruin_cloud()
    xyz = cloud.file_xyz
    rgb = cloud.attributes.get("rgb")
    t0 = time.perf_counter()
    step = 4_000_000

    def blocks():
        for a in range(0, len(xyz), step):
            yield xyz[a:a + step], {"rgb": rgb[a:a + step]} if rgb is not None else {}
    write_las(RUIN_LAZ, blocks(), scale=2.0 ** -24, offset=(0, 0, 0), rgb=rgb is not None)
    log(f"wrote {RUIN_LAZ} ({os.path.getsize(RUIN_LAZ) / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s")


def _tiles(cloud, nx, ny, per_tile, seed):
    """(file xyz float64, rgb) of nx × ny random-subset copies of the ruin, tile by tile."""
    loc = cloud.xyz
    rgb = cloud.attributes.get("rgb")
    lo, hi = loc.min(axis=0), loc.max(axis=0)
    pitch = np.ceil(hi[:2] - lo[:2]) + 2.0
    for j in range(ny):
        for i in range(nx):
            rng = np.random.default_rng(seed + j * nx + i)
            pick = np.sort(rng.choice(len(loc), per_tile, replace=False)) if per_tile < len(loc) else \
                np.arange(len(loc))
            off = UTM + np.array([i * pitch[0], j * pitch[1], 0.0])
            yield (i, j), pick, off, rgb


def prepare_1b(total=1_000_000_000):
    from xsection_addon.core.io import index as ix
    if os.path.exists(IDX_1B):
        log(f"have {IDX_1B}")
        return
    cloud = ruin_cloud()
    nx = ny = 8
    per = total // (nx * ny)
    shift = np.round((UTM + [128.0, 104.0, 0.0]) / 100.0) * 100.0
    sample = []
    for (i, j), pick, off, _ in _tiles(cloud, nx, ny, 16384, seed=7):
        sample.append(cloud.xyz[pick].astype(np.float64) + (off - shift))
    sample = np.concatenate(sample)
    t0 = time.perf_counter()

    def blocks():
        start = 0
        for k, ((i, j), pick, off, _) in enumerate(_tiles(cloud, nx, ny, per, seed=1000)):
            for a in range(0, len(pick), 4_000_000):
                p = pick[a:a + 4_000_000]
                loc = cloud.xyz[p].astype(np.float64) + (off - shift)
                yield start, loc, {}
                start += len(p)
            if (k + 1) % 8 == 0:
                log(f"  tiles {k + 1}/{nx * ny} spilled ({time.perf_counter() - t0:.0f} s)")
    grid = ix.choose_grid(sample, total)
    ix.build_index(None, IDX_1B, grid=grid, blocks=blocks(), count=total, shift=shift, sample=sample,
                   source_info={"synthetic": f"{nx}x{ny} copies of ruin_18m, {per} points each"})
    log(f"wrote {IDX_1B}: {os.path.getsize(IDX_1B) / 1e9:.1f} GB in {time.perf_counter() - t0:.0f} s")


# -- measurement -------------------------------------------------------------------
def _io():
    out = {}
    try:
        for line in open("/proc/self/io"):
            k, v = line.split(":")
            out[k.strip()] = int(v)
    except OSError:
        pass
    return out


def peak_rss_mb() -> int:
    """Peak resident memory of this process image (VmHWM): unlike ru_maxrss, which Linux carries
    over an exec, it does not include the memory of the process that started this one."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024)
    except OSError:
        pass
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def measure(a) -> dict:
    """One section in this process; prints a JSON line."""
    from xsection_addon.core.io.export import write_section
    from xsection_addon.core.io.readers import open_cloud
    from xsection_addon.core.section.params import SectionParams
    from xsection_addon.core.section.pipeline import run_section
    from xsection_addon.core.section.plane import parse_plane
    io0 = _io()
    t0 = time.perf_counter()
    src = open_cloud(a.cloud)
    params = SectionParams(thickness=a.thickness, pixel=a.pixel)
    res = run_section(src, parse_plane(a.plane), params)
    with tempfile.TemporaryDirectory() as tmp:
        write_section(res, os.path.join(tmp, "s"), stages=False)
    wall = time.perf_counter() - t0
    io1 = _io()
    mask = res.mask
    out = {"wall_s": round(wall, 2), "rss_mb": peak_rss_mb(),
           "rchar_mb": round((io1.get("rchar", 0) - io0.get("rchar", 0)) / 1e6),
           "disk_read_mb": round((io1.get("read_bytes", 0) - io0.get("read_bytes", 0)) / 1e6),
           "index_read_mb": None, "slab_points": int(res.slab_points), "points": int(res.source["points"]),
           "mask_sha1": hashlib.sha1(np.ascontiguousarray(mask).tobytes()).hexdigest()[:12],
           "mask_px": int(np.count_nonzero(mask)), "size": [res.frame.width, res.frame.height],
           "slab_s": res.timings.get("slab"), "format": res.source.get("format"),
           "timings": {k: round(v, 3) for k, v in res.timings.items()}}
    idx = src.spatial_index() or (src if hasattr(src, "bytes_read") else None)
    if idx is not None:
        out["index_read_mb"] = round(idx.bytes_read / 1e6)
    if hasattr(src, "chunks_scanned"):      # LAS/LAZ: chunks read or decoded, of all
        b = src.chunk_bounds()
        out["chunks"] = [int(src.chunks_scanned), len(b)]
    if a.save_mask:
        np.save(a.save_mask, mask)
    print("RESULT " + json.dumps(out), flush=True)
    return out


def measure_batch(a) -> dict:
    """The same plane through core.runs.batch (one process): memory O(pixels)."""
    from xsection_addon.core.io.export import write_section
    from xsection_addon.core.runs import batch
    from xsection_addon.core.section.params import SectionParams
    io0 = _io()
    t0 = time.perf_counter()
    jobs = batch.load_planes([{"name": "p", "plane": a.plane, "thickness": a.thickness}])
    res = batch.run_batch([a.cloud], jobs, SectionParams(thickness=a.thickness, pixel=a.pixel))
    r = res.results["p"]
    with tempfile.TemporaryDirectory() as tmp:
        write_section(r, os.path.join(tmp, "s"), stages=False)
    wall = time.perf_counter() - t0
    io1 = _io()
    src = batch._effective(batch._source(os.path.abspath(a.cloud)))
    out = {"wall_s": round(wall, 2), "rss_mb": peak_rss_mb(),
           "rchar_mb": round((io1.get("rchar", 0) - io0.get("rchar", 0)) / 1e6),
           "disk_read_mb": round((io1.get("read_bytes", 0) - io0.get("read_bytes", 0)) / 1e6),
           "index_read_mb": round(getattr(src, "bytes_read", 0) / 1e6), "slab_points": int(r.slab_points),
           "points": int(r.source["points"]), "tiles": res.tiles,
           "mask_sha1": hashlib.sha1(np.ascontiguousarray(r.mask).tobytes()).hexdigest()[:12],
           "size": [r.frame.width, r.frame.height], "slab_s": None, "format": r.source.get("format")}
    print("RESULT " + json.dumps(out), flush=True)
    return out


def run_case(cloud, plane, env=None, thickness=0.5, pixel=0.02, save_mask=None, drop_cache=False,
             mode="measure") -> dict:
    if drop_cache:
        _drop_caches()
    cmd = [PY, os.path.abspath(__file__), mode, "--cloud", cloud, "--plane", plane,
           "--thickness", str(thickness), "--pixel", str(pixel)]
    if save_mask:
        cmd += ["--save-mask", save_mask]
    e = dict(os.environ, PYTHONPATH=ROOT, XSECTION_QUIET="1", **(env or {}))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=e, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    process_s = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"measurement failed ({proc.returncode}):\n{proc.stdout[-4000:]}")
    r = json.loads(lines[-1][7:])
    r["process_s"] = round(process_s, 2)
    log(f"  {os.path.basename(cloud)} {plane} {env or ''}: {r}")
    return r


def _drop_caches() -> bool:
    try:
        subprocess.run(["sync"], check=False)
        with open("/proc/sys/vm/drop_caches", "w") as f:
            f.write("3\n")
        return True
    except OSError:
        return False


def run_18m():
    prepare_18m()
    rows = []
    masks = {}
    for name, path in (("PLY (float32, memory-mapped)", RUIN), ("LAZ (lazrs, scale 2^-24 m)", RUIN_LAZ)):
        m = os.path.join(tempfile.gettempdir(), f"xs_mask_{os.path.basename(path)}.npy")
        r = run_case(path, "z=1.0", env={"XSECTION_INDEX": "never"}, save_mask=m)
        masks[name] = np.load(m)
        os.remove(m)
        rows.append((name, f"{os.path.getsize(path) / 1e6:.0f} MB", f"{r['wall_s']:.2f}", f"{r['slab_s']:.2f}",
                     r["rss_mb"], r["slab_points"], r["mask_sha1"]))
    a, b = masks.values()
    same = a.shape == b.shape and np.array_equal(a, b)
    diff = "identical" if same else f"{int(np.count_nonzero(a != b)) if a.shape == b.shape else 'shape'} px differ"
    return rows, diff


IMAGE_STAGES = ("dilate", "erode", "bridges", "holes", "fill", "context", "denoise", "ground", "subpixel")


def _split(r):
    t = r["timings"]
    return (f"{t.get('slab', 0):.2f}", f"{t.get('raster', 0):.2f}",
            f"{sum(t.get(k, 0) for k in IMAGE_STAGES):.2f}")


def open_count(path: str) -> int:
    from xsection_addon.core.io.readers import open_cloud
    return open_cloud(path).count


def load_average() -> str:
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "?"


def run_110m():
    """The Arles 110M LAS: a section streamed without chunk bounds, a first section with an
    empty cache, the same plane again and another height, each in a fresh process."""
    prepare_arles()
    cache = tempfile.mkdtemp(prefix="xs-bench-cache-")
    args = dict(thickness=ARLES_T, pixel=ARLES_PIXEL)
    loads = [load_average()]
    try:
        r0 = run_case(ARLES_110M_LAS, ARLES_PLANE, env={"XSECTION_INDEX": "never"}, **args)
        r1 = run_case(ARLES_110M_LAS, ARLES_PLANE, env={"XSECTION_CACHE": cache}, **args)
        r2 = run_case(ARLES_110M_LAS, ARLES_PLANE, env={"XSECTION_CACHE": cache}, **args)
        r3 = run_case(ARLES_110M_LAS, "z=-1.0", env={"XSECTION_CACHE": cache}, **args)
        loads.append(load_average())
    finally:
        import shutil
        shutil.rmtree(cache, ignore_errors=True)
    return [("scan, no cache (`XSECTION_INDEX=never`)", r0), ("first section (empty cache)", r1),
            ("repeat, same plane", r2), ("repeat, z = -1.0", r3)], loads


def lazrs_full_decode(path: str) -> float:
    """Seconds for lazrs's own parallel decoder (ParLasZipDecompressor) to decode every point."""
    import laspy
    import lazrs
    with laspy.open(path) as r:
        h = r.header
        vlr = next(v for v in h.vlrs if v.record_id == 22204).record_data_bytes()
    with open(path, "rb") as f:
        t0 = time.perf_counter()
        f.seek(h.offset_to_point_data)
        d = lazrs.ParLasZipDecompressor(f, vlr)
        out = bytearray(h.point_count * h.point_format.size)
        d.decompress_many(out)
        return time.perf_counter() - t0


def run_laz(pairs: int = 3):
    """The Arles 18.4M LAZ: lazrs's own parallel full decode and our section (first with an
    empty cache, then repeats), in alternating fresh processes, so both see the same load."""
    prepare_arles()
    loads = [load_average()]
    code = (f"import sys; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r}); "
            f"import bigdata; print('RESULT', bigdata.lazrs_full_decode({ARLES_18M_LAZ!r}))")
    out = []
    cache = tempfile.mkdtemp(prefix="xs-bench-cache-")
    try:
        for _ in range(pairs):
            got = subprocess.run([PY, "-c", code], capture_output=True, text=True,
                                 env=dict(os.environ, PYTHONPATH=ROOT))
            dec = float(next(ln for ln in got.stdout.splitlines() if ln.startswith("RESULT")).split()[1])
            r = run_case(ARLES_18M_LAZ, ARLES_PLANE, env={"XSECTION_CACHE": cache}, thickness=ARLES_T,
                         pixel=ARLES_PIXEL)
            out.append((dec, r))
    finally:
        import shutil
        shutil.rmtree(cache, ignore_errors=True)
    loads.append(load_average())
    return out, loads


def run_1b():
    prepare_1b()
    dropped = _drop_caches()
    r1 = run_case(IDX_1B, "z=101.0", pixel=0.05, drop_cache=True)
    r2 = run_case(IDX_1B, "z=102.0", pixel=0.05, drop_cache=True)
    r3 = run_case(IDX_1B, "z=101.0", pixel=0.05, drop_cache=True, mode="measure-batch")
    r4 = run_case(IDX_1B, "z=102.0", pixel=0.05, drop_cache=True, mode="measure-batch")
    return [("first, `batch` (z = 101.0)", r3), ("second, `batch` (z = 102.0)", r4),
            ("first, `section` (z = 101.0)", r1), ("second, `section` (z = 102.0)", r2)], dropped


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("--only", choices=("18m", "110m", "1b"), action="append")
    p = sub.add_parser("run")
    p.add_argument("--only", choices=("18m", "110m", "laz", "1b"), action="append")
    p.add_argument("--no-doc", action="store_true")
    for name in ("measure", "measure-batch"):
        p = sub.add_parser(name)
        p.add_argument("--cloud", required=True)
        p.add_argument("--plane", required=True)
        p.add_argument("--thickness", type=float, default=0.5)
        p.add_argument("--pixel", type=float, default=0.02)
        p.add_argument("--save-mask")
    a = ap.parse_args(argv)
    sys.path.insert(0, ROOT)
    if a.cmd in ("measure", "measure-batch"):
        (measure if a.cmd == "measure" else measure_batch)(a)
        return 0
    if a.cmd == "prepare":
        for k in a.only or ["18m", "110m", "1b"]:
            {"18m": prepare_18m, "110m": prepare_arles, "1b": prepare_1b}[k]()
        return 0
    only = a.only or ["18m", "110m", "laz", "1b"]
    head = f"Machine: {machine()}; commit {__import__('common').git_rev()}."
    if "18m" in only:
        loads = [load_average()]
        rows, diff = run_18m()
        text = ("### Big data: the 18M-point ruin as PLY and as LAZ (`benchmarks/bigdata.py`)\n\n" + head +
                "\n\nSection z = 1.0 (t = 0.5 m, 0.02 m pixels) of the 18M-point ruin, streamed "
                "(no index), each in a fresh process:\n\n" +
                md_table(("file", "size", "wall s", "slab s", "peak RSS MB", "slab points", "mask sha1"), rows) +
                f"\n\nMasks: **{diff}**." + "\n\nThe LAZ stores every float32 coordinate of the PLY exactly (scale 2^-24 m), hence the same "
                "mask; such a fine scale compresses and decodes poorly (about 10 bytes a point); most of the LAZ "
                "time is lazrs decoding. The PLY's memory-mapped pages are let go as the scan moves on (they stay "
                "in the page cache), so its peak RSS is the process's own. Load average "
                f"{loads[0]} before, {load_average()} after (other processes shared the 2 cores).")
        print(text)
        if not a.no_doc:
            replace_block("bigdata-18m", text)
    if "110m" in only:
        rows, loads = run_110m()
        n = open_count(ARLES_110M_LAS)
        text = ("### Big data: a 110M-point LAS (`benchmarks/bigdata.py`)\n\n" + head +
                f" Load average {loads[0]} before, {loads[1]} after (other processes shared the 2 cores)."
                f"\n\n`{os.path.basename(ARLES_110M_LAS)}`: {n:,} points, "
                f"{os.path.getsize(ARLES_110M_LAS) / 1e9:.2f} GB LAS 1.2 point format 2: the shared Arles 5 cm "
                f"cloud 78 times, each copy but the first with 1 cm Gaussian jitter, copy after copy (so the file "
                f"order has no spatial locality). Plan {ARLES_PLANE}, t = {ARLES_T} m, {ARLES_PIXEL} m pixels; "
                "warm page cache; each row a fresh process; seconds.\n\n" +
                md_table(("section", "file → written", "process", "slab", "raster", "image stages",
                          "peak RSS MB", "rchar MB", "chunks read", "slab points", "raster px"),
                         [(nm, f"{r['wall_s']:.2f}", f"{r['process_s']:.2f}", *_split(r), r["rss_mb"],
                           r["rchar_mb"], "/".join(map(str, r.get("chunks") or [])) or "—", f"{r['slab_points']:,}",
                           "x".join(map(str, r["size"]))) for nm, r in rows]) +
                "\n\n*file → written*: open, slab, raster, every image stage and the section files, in the "
                "measuring process; *process*: the whole command, interpreter start and imports included; "
                "*image stages*: dilate … subpixel from `timings_s`; *rchar*: bytes the process read through the "
                "kernel (a memory map's pages are not counted there). The slab is a threaded scan of the memory-"
                "mapped Z column (4 bytes of every 26-byte record), tested as raw integers, the other coordinates "
                "gathered for the points that pass; pages are let go as the scan moves on. No `.xsidx` is built: "
                "the chunk bounds learnt in the same pass are the index, and they cannot skip chunks of a file "
                "whose order has no locality (all chunks read again).")
        print(text)
        if not a.no_doc:
            replace_block("bigdata-110m", text)
    if "laz" in only:
        pairs, loads = run_laz()
        first = pairs[0][1]
        ratios = sorted(r["slab_s"] / d for d, r in pairs)
        text = ("### Big data: an 18.4M-point LAZ against lazrs (`benchmarks/bigdata.py`)\n\n" + head +
                f" Load average {loads[0]} before, {loads[1]} after (other processes shared the 2 cores)."
                f"\n\n`{os.path.basename(ARLES_18M_LAZ)}`: {first['points']:,} points "
                f"({os.path.getsize(ARLES_18M_LAZ) / 1e6:.0f} MB; the Arles cloud 13 times with 1 cm jitter, "
                f"mm scale); plan {ARLES_PLANE}, t = {ARLES_T} m, {ARLES_PIXEL} m pixels. Each pair: lazrs's own "
                f"parallel decoder (`ParLasZipDecompressor.decompress_many`) decoding every point, then our "
                f"section, each in a fresh process, one after the other so both see the same load; the first "
                f"section starts from an empty cache.\n\n" +
                md_table(("run", "lazrs full decode s", "our slab s", "slab / decode", "file → written",
                          "image stages", "peak RSS MB", "chunks decoded", "slab points"),
                         [(k + 1, f"{d:.2f}", f"{r['slab_s']:.2f}", f"**{r['slab_s'] / d:.2f}×**", f"{r['wall_s']:.2f}",
                           _split(r)[2], r["rss_mb"], "/".join(map(str, r.get("chunks") or [])), f"{r['slab_points']:,}")
                          for k, (d, r) in enumerate(pairs)]) +
                f"\n\nMedian slab / decode: **{ratios[len(ratios) // 2]:.2f}×**. The slab stage decodes runs of "
                "LAZ chunks with lazrs (parallel over chunks; every chunk table entry and layered chunk header "
                "checked first) and tests each run while the next decodes; it learns each chunk's bounds, so on a "
                "file with spatial order a later slab decodes only the chunks that can hold it (this file's copies "
                "are not spatially ordered: every chunk is decoded each time).")
        print(text)
        if not a.no_doc:
            replace_block("bigdata-laz", text)
    if "1b" in only:
        rows, dropped = run_1b()
        text = ("### Big data: a billion points (`benchmarks/bigdata.py`)\n\n" + head +
                f"\n\n`{os.path.basename(IDX_1B)}`: 1,000,000,000 points, "
                f"{os.path.getsize(IDX_1B) / 1e9:.1f} GB; plan sections, t = 0.5 m, 0.05 m pixels; "
                f"page cache {'dropped before each run' if dropped else 'NOT dropped (no permission)'}.\n\n" +
                md_table(("section", "wall s", "slab s", "peak RSS MB", "index bytes read MB", "disk read MB",
                          "slab points", "raster"),
                         [(n, r["wall_s"], r["slab_s"], r["rss_mb"], r["index_read_mb"], r["disk_read_mb"],
                           r["slab_points"], "x".join(map(str, r["size"]))) for n, r in rows]) + "\n\n`batch` (core/runs/batch.py, one process, two threads) keeps per-pixel sums, not points: "
                "memory O(pixels). `section` (run_section through the index's slab hook) holds the "
                "slab's points (plane coordinates, ~20 bytes each) until it has reduced them to per-pixel "
                "sums, then runs the image stages on those. Frames differ by the extent rule (pixel "
                "histogram vs subsample), so the mask hashes of the two differ; index bytes read are the "
                f"xyz of the touched cells ({100 * max(r['index_read_mb'] for _, r in rows) * 1e6 / os.path.getsize(IDX_1B):.0f} % of the file at most).")
        print(text)
        if not a.no_doc:
            replace_block("bigdata-1b", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
