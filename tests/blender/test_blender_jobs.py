"""Long work as jobs: modal in the UI (a worker thread, progress, Esc), at once from scripts.
A cancelled job leaves no file, no folder and no data-block, and the scene as it was."""
import os
import threading

import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import analysis, render as render_mod, scene as xscene  # noqa: E402
from xsection_addon.blender import drawings as draw_mod, section as section_mod  # noqa: E402
from xsection_addon.blender.util import Cancelled, Job, Log  # noqa: E402


def _files(folder):
    return sorted(os.path.join(d, n) for d, _, ns in os.walk(folder) for n in ns) if os.path.isdir(folder) else []


def test_a_job_cancelled_from_another_thread_stops_and_applies_nothing():
    started, applied, discarded = threading.Event(), [], []

    def compute(progress):
        started.set()
        for i in range(10_000):
            progress(i / 10_000, f"step {i}")
            threading.Event().wait(0.001)
        return "result"

    job = Job("test", compute, applied.append, discard=lambda: discarded.append(1))
    job.start()
    assert started.wait(5)
    job.cancel()
    assert job.wait(5) and job.done
    with pytest.raises(Cancelled):
        job.finish()
    assert applied == [] and discarded == [1] and job.fraction < 1.0
    ok = Job("ok", lambda progress: progress(0.5, "half") or 42, lambda r: r + 1)
    assert ok.run() == 43 and ok.message == "half"


def _cancel_at(job, fraction):
    job.listener = lambda f, m: job.cancel() if f >= fraction else None
    return job


def _scene(room, helpers):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    cloud = bpy.context.active_object
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    return cloud, bpy.context.active_object


def test_a_cancelled_section_leaves_nothing(room, tmp_path, helpers):
    cloud, plane = _scene(room, helpers)
    before, mode = helpers.snapshot(), cloud.xsection.cloud.display_mode
    out = tmp_path / "sec"
    job = _cancel_at(section_mod.section_job(bpy.context, plane, directory=str(out)), 0.1)
    with pytest.raises(Cancelled):
        job.run()
    assert helpers.snapshot() == before and _files(tmp_path) == []
    assert plane.xsection.section.last_output == "" and cloud.xsection.cloud.display_mode == mode


def test_a_cancelled_series_leaves_nothing_in_a_worker_thread(room, tmp_path, helpers):
    cloud, plane = _scene(room, helpers)
    before = helpers.snapshot()
    out = tmp_path / "series"
    job = _cancel_at(draw_mod.series_job(bpy.context, plane, -0.5, 0.5, 0.1, directory=str(out)), 0.3)
    job.start()                                          # as the modal operator runs it
    assert job.wait(60)
    with pytest.raises(Cancelled):
        job.finish()
    assert helpers.snapshot() == before
    assert _files(tmp_path) == [] and os.listdir(tmp_path) == []     # no series, no staged ".partial-" folder
    # the same series, not cancelled: the folder and the scene's sections
    res = draw_mod.series_job(bpy.context, plane, -0.5, 0.5, 0.1, directory=str(out)).run()
    assert len(res.sections) == 11 and os.path.isfile(out / "index.json")


def test_a_cancelled_density_and_import_change_nothing(room, tmp_path, helpers):
    cloud, plane = _scene(room, helpers)
    before = helpers.snapshot()
    job = _cancel_at(analysis.density_job(bpy.context, cloud, directory=str(tmp_path / "dens")), 0.2)
    with pytest.raises(Cancelled):
        job.run()
    assert "xs_spacing" not in cloud.data.attributes and "xsection_density" not in cloud
    assert helpers.snapshot() == before and _files(tmp_path) == []
    job = _cancel_at(xscene.import_job(bpy.context, [room[0], room[0]]), 0.5)
    with pytest.raises(Cancelled):
        job.run()
    assert helpers.snapshot() == before


def test_operators_invoked_without_a_window_run_at_once(room, tmp_path, helpers):
    """Headless (no window), INVOKE_DEFAULT does the work at once, as execute does."""
    cloud, plane = _scene(room, helpers)
    assert bpy.ops.xsection.section('INVOKE_DEFAULT', plane=plane.name, directory=str(tmp_path / "s")) == {'FINISHED'}
    assert os.path.isfile(tmp_path / "s" / "mask.png")
    assert bpy.ops.xsection.series('INVOKE_DEFAULT', plane=plane.name, start=-0.2, stop=0.2, step=0.2,
                                   place='FILES', directory=str(tmp_path / "ser")) == {'FINISHED'}
    assert bpy.ops.xsection.render('INVOKE_DEFAULT', plane=plane.name, resolution=120,
                                   filepath=str(tmp_path / "r.png")) == {'FINISHED'}


def test_a_render_session_puts_the_scene_back(room, tmp_path, helpers):
    """What the modal render does when Blender's render job is cancelled: the session's
    end() restores every setting and removes its helpers; nothing is written."""
    cloud, plane = _scene(room, helpers)
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "s")) == {'FINISHED'}
    sc = bpy.context.scene
    before = (sc.render.engine, sc.camera, sc.render.resolution_x, sc.world, sc.render.filepath,
              sc.display.shading.light)
    data = helpers.snapshot()
    s = render_mod.begin_render(bpy.context, plane, str(tmp_path / "x.png"), 'ORTHO', 'CYCLES', 200, log=Log())
    assert sc.render.engine == 'CYCLES' and any(o.name.startswith("XS Sun") for o in bpy.data.objects)
    s.end()
    s.end()                                               # once only
    after = (sc.render.engine, sc.camera, sc.render.resolution_x, sc.world, sc.render.filepath,
             sc.display.shading.light)
    assert after == before and not any(o.name.startswith("XS Sun") for o in bpy.data.objects)
    new = {k: sorted(set(v) - set(data[k])) for k, v in helpers.snapshot().items()}
    assert not new["objects"] or new["objects"] == [f"XS Ortho {plane.name}"]   # the camera stays
    assert not (tmp_path / "x.png").exists()
