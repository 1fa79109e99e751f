"""Owned output folders (core/io/outdir.py): a command writes only what it created,
inside --out; replaces only a result of its own kind; never follows names read from
files inside --out; and a process killed with SIGKILL at any step of the write
sequence leaves the old result or the new one, and the next run leaves no temporary
folder behind."""
import json
import os
import subprocess
import sys

import pytest

from xs_cliutil import NO_BPY, one_line_error
from xs_testutil import ROOT

from xsection_fuzz import inputs


def run(*args, env=None, cwd=None):
    e = {k: v for k, v in os.environ.items() if not k.startswith("XSECTION_TEST_")}
    e.update(env or {})
    return subprocess.run([sys.executable, "-c", NO_BPY, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=dict(e, PYTHONPATH=ROOT), timeout=180)


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    p = tmp_path_factory.mktemp("cloud") / "room.ply"
    p.write_bytes(inputs.base_file("ply"))
    return str(p)


def tree(root):
    """relative path -> bytes of every file under root (the marker parsed, not its bytes)."""
    out = {}
    for d, _, names in os.walk(root):
        for n in names:
            p = os.path.join(d, n)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = fh.read()
    return out


def leftovers(parent):
    return [n for n in os.listdir(parent) if n.startswith(".xs-") or ".partial" in n]


def is_complete(folder, new):
    """A whole result of one run: the marker lists exactly the files there, and ``new``
    (given the files) says it is the new run's."""
    files = tree(folder)
    marker = json.loads(files.pop(".xsection"))
    return sorted(files) == marker["files"] and new(files)


#: old run, new run, "is it the new one" of each kind of result
KINDS = {
    "section": (lambda c, o: ["section", c, "--plane", "z=1.0", "--pixel", "0.04", "--out", o],
                lambda c, o: ["section", c, "--plane", "z=1.0", "--pixel", "0.05", "--no-stages", "--out", o],
                lambda f: json.loads(f["section.json"])["pixel"] == 0.05),
    "series": (lambda c, o: ["series", c, "--axis", "z", "--from", "0.8", "--to", "1.2", "--step", "0.4",
                             "--no-stages", "--out", o],
               lambda c, o: ["series", c, "--axis", "z", "--from", "0.8", "--to", "1.2", "--step", "0.2",
                             "--no-stages", "--out", o],
               lambda f: json.loads(f["index.json"])["count"] == 3),
}


# -- kill -9 at every step -------------------------------------------------------------------
@pytest.mark.parametrize("kind,exchange", [("section", True), ("section", False), ("series", True)],
                         ids=["section-exchange", "section-move-aside", "series-exchange"])
def test_kill9_at_every_step_leaves_old_or_new(tmp_path, cloud, kind, exchange):
    old_args, new_args, is_new = KINDS[kind]
    out = tmp_path / "out"
    env = {} if exchange else {"XSECTION_TEST_NO_EXCHANGE": "1"}
    r = run(*old_args(cloud, out), env=env)
    assert r.returncode == 0, r.stderr
    old = tree(out)
    steps = 0
    for k in range(1, 80):
        r = run(*new_args(cloud, out), env=dict(env, XSECTION_TEST_KILL_AT=str(k)))
        if r.returncode == 0:
            steps = k - 1
            break
        assert r.returncode == -9, (k, r.returncode, r.stderr)
        if not exchange and not out.exists():
            # without an exchange the old folder was moved aside: the next run puts it back
            from xsection_addon.core.io.outdir import recover
            recover(str(out))
        assert tree(out) == old or is_complete(out, is_new), f"a mix after a kill at step {k}"
        # the next run (any write beside it) removes what the killed one left
        r2 = run(*old_args(cloud, out), env=env)
        assert r2.returncode == 0, r2.stderr
        assert not leftovers(tmp_path), (k, leftovers(tmp_path))
        old = tree(out)
    assert steps >= 4                     # files, marker, exchange/rename, clean-up: each one was hit
    assert is_complete(out, is_new) and not leftovers(tmp_path)


def test_kill9_of_a_new_folder_leaves_nothing_after_the_next_run(tmp_path, cloud):
    out = tmp_path / "new"
    r = run("section", cloud, "--plane", "z=1.0", "--out", out, env={"XSECTION_TEST_KILL_AT": "3"})
    assert r.returncode == -9
    assert not out.exists() and leftovers(tmp_path)          # the temporary folder of the killed run
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)
    assert r.returncode == 0 and not leftovers(tmp_path)


# -- ownership -------------------------------------------------------------------------------
def test_refuses_a_folder_of_user_files(tmp_path, cloud):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "stage_1_mine.png").write_bytes(b"user")
    (out / "notes.txt").write_text("keep")
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)
    assert one_line_error(r, "not an xsection result")
    assert sorted(os.listdir(out)) == ["notes.txt", "stage_1_mine.png"] and not leftovers(tmp_path)


def test_refuses_a_result_with_a_file_added_by_the_user(tmp_path, cloud):
    out = tmp_path / "out"
    assert run("section", cloud, "--plane", "z=1.0", "--out", out).returncode == 0
    (out / "stage_9_user.png").write_bytes(b"user")
    r = run("section", cloud, "--plane", "z=1.0", "--no-stages", "--out", out)
    assert one_line_error(r, "did not write (stage_9_user.png)")
    assert (out / "stage_9_user.png").read_bytes() == b"user"


def test_rewrite_removes_only_its_own_stage_images(tmp_path, cloud):
    out = tmp_path / "out"
    assert run("section", cloud, "--plane", "z=1.0", "--out", out).returncode == 0
    assert any(n.startswith("stage_") for n in os.listdir(out))
    assert run("vector", out).returncode == 0                      # drawings join the section's marker
    assert run("section", cloud, "--plane", "z=1.0", "--no-stages", "--out", out).returncode == 0
    assert not any(n.startswith("stage_") or n.startswith("outline") for n in os.listdir(out))


def test_refuses_a_result_of_another_kind(tmp_path, cloud):
    out = tmp_path / "out"
    assert run("series", cloud, "--axis", "z", "--from", "0.8", "--to", "1.2", "--step", "0.4",
               "--out", out).returncode == 0
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)
    assert one_line_error(r, "holds a series result")


def test_series_never_follows_names_from_index_json(tmp_path, cloud):
    """A series folder whose index.json names folders outside it (relative or absolute)."""
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "section.json").write_text("{}")
    out = tmp_path / "series"
    assert run("series", cloud, "--axis", "z", "--from", "0.8", "--to", "1.2", "--step", "0.4",
               "--out", out).returncode == 0
    (out / "index.json").write_text(json.dumps({"sections": [{"dir": "../victim"}, {"dir": str(victim)}]}))
    r = run("series", cloud, "--axis", "z", "--from", "0.8", "--to", "1.2", "--step", "0.4", "--out", out)
    assert r.returncode == 0, r.stderr
    assert (victim / "section.json").read_text() == "{}"


def test_batch_with_a_bad_second_name_leaves_nothing(tmp_path, cloud):
    planes = tmp_path / "planes.json"
    planes.write_text(json.dumps([{"name": "a", "plane": "z=1.0"}, {"name": "b" * 300, "plane": "z=1.2"}]))
    r = run("batch", cloud, "--planes", planes, "--out", tmp_path / "out")
    assert one_line_error(r, "not a folder name")
    assert not (tmp_path / "out").exists()


# -- names -----------------------------------------------------------------------------------
def test_a_legal_240_character_name_works(tmp_path, cloud):
    out = tmp_path / ("d" * 240)
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)
    assert r.returncode == 0, r.stderr
    assert (out / "section.json").exists() and not leftovers(tmp_path)
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)   # and its rewrite
    assert r.returncode == 0, r.stderr


def test_a_too_long_name_under_missing_folders_leaves_nothing(tmp_path, cloud):
    r = run("section", cloud, "--plane", "z=1.0", "--out", tmp_path / "a" / "b" / "c" / ("f" * 300))
    assert one_line_error(r, "longer than 255 bytes")
    assert os.listdir(tmp_path) == []


def test_drawing_with_an_impossible_scale_leaves_nothing(tmp_path, cloud):
    r = run("drawing", cloud, "--plane", "z=1.0", "--scale", "1e308", "--out", tmp_path / "d")
    assert one_line_error(r, "scale")
    assert os.listdir(tmp_path) == []


def test_temporaries_of_a_killed_drawing_are_not_foreign(tmp_path, cloud):
    """vector killed while writing into a section folder leaves its temporary file; the
    next section run replaces the folder anyway (the temporary is xsection's own)."""
    out = tmp_path / "out"
    assert run("section", cloud, "--plane", "z=1.0", "--out", out).returncode == 0
    r = run("vector", out, env={"XSECTION_TEST_KILL_AT": "1"})
    assert r.returncode == -9
    assert any(n.startswith(".xs-") for n in os.listdir(out))
    r = run("section", cloud, "--plane", "z=1.0", "--out", out)
    assert r.returncode == 0, r.stderr
    assert not any(n.startswith(".xs-") for n in os.listdir(out)) and not leftovers(tmp_path)
