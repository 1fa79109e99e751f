"""The Blender operators on fuzz inputs: each reports one error and leaves the scene as it
was — the names of every object, mesh, image, material, collection, camera, node group,
texture, world and curve are compared before and after.  The undo history cannot be read
in Blender as a module (there is no undo stack without a window: print_undo_steps
crashes), so it is covered by what Blender guarantees: an operator that ends CANCELLED —
as each one here does, by its error report — pushes no undo step.

The inputs are a sample of the fuzz corpus (tests/fuzz_corpus/: every regression case
that carries a point file) and damaged files of every format made by the fuzzer's
mutators; a damaged section folder goes through the drawing exports."""
import json
import os

import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_fuzz import corpus, inputs  # noqa: E402

#: damaged files of every reader format: (format, mutations)
DAMAGED = [
    ("ply", [("ply_count", "vertex", "1000000000000")]), ("ply", [("ply_count", "vertex", "-5")]),
    ("ply", [("truncate", 0.4)]), ("ply_ascii", [("ply_values", 0.3, 40, "x")]),
    ("obj", [("obj_all", "1e308")]), ("obj", [("obj_face", 0.5, 5, "99999999999999999999", 0)]),
    ("xyz", [("txt_line", 0.5, "1 2")]), ("pts", [("txt_first_line", "18446744073709551616")]),
    ("csv", [("txt_value", 0.2, 30, "x", 1)]), ("txt", [("empty",)]),
    ("e57", [("flip", 0.3, 8, 255)]), ("e57", [("truncate", 0.5)]),
    ("las", [("las_field", "legacy_count", "4294967295")]), ("laz", [("chunk_bytes", 0.4, 32)]),
    ("copc", [("copc_info", "root_offset", "0")]), ("xsidx", [("truncate", 0.6)]),
]
CLOUD_COMMANDS = ("section", "info", "drawing", "density", "series", "backdrop")


def _corpus_sample(limit=12):
    """(name, file name, bytes, owner) of the point files of regression cases that failed on one."""
    got = []
    for name, case, doc in corpus.load():
        if case.command not in CLOUD_COMMANDS or doc.get("owner"):
            # a case marked pending (none is since the LAS/LAZ/index validation landed) could
            # hang or abort: in Blender's own process nothing would stop it
            continue
        for rel, data in case.files.items():
            ext = rel.rsplit(".", 1)[-1].lower()
            if rel.startswith("in/") and ext in ("ply", "obj", "xyz", "pts", "csv", "txt", "e57", "las", "laz",
                                                 "xsidx"):
                got.append((name, "c." + ("copc.laz" if rel.endswith(".copc.laz") else ext), data,
                            doc.get("owner", "")))
                break
        if len(got) >= limit:
            break
    return got


def _scene_state():
    names = ("objects", "meshes", "images", "materials", "collections", "cameras", "node_groups", "textures",
             "worlds", "curves")
    return {n: sorted(i.name for i in getattr(bpy.data, n)) for n in names}


def _inputs():
    """Damaged files of every format and the corpus sample."""
    out = [(f"{fmt}:{ops}", "c." + inputs.extension(fmt), inputs.mutate(fmt, inputs.base_file(fmt), ops), "")
           for fmt, ops in DAMAGED]
    return [pytest.param(label, name, data, id=label) for label, name, data, _ in out + _corpus_sample()]


def _one_error(exc):
    text = str(exc).strip()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), text
    assert "failed: " not in lines[0], f"a bug, not a user error: {text}"   # the operator's catch-all


@pytest.mark.parametrize("label,name,data", _inputs())
def test_import_of_a_damaged_file_reports_one_error_and_changes_nothing(tmp_path, label, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    before = _scene_state()
    try:
        res = bpy.ops.xsection.import_cloud(filepath=str(path))
    except RuntimeError as exc:           # the operator reported an error: it was cancelled
        _one_error(exc)
        assert _scene_state() == before
        return
    assert res == {'FINISHED'}            # a damage the reader tolerates: a cloud came in
    assert len(bpy.data.objects) == len(before["objects"]) + 1


@pytest.mark.parametrize("fmt,ops", [("ply", [("ply_count", "vertex", "1000000000000")]),
                                     ("obj", [("obj_all", "nan")]), ("xyz", [("txt_line", 0.5, "1 2")])])
def test_section_of_a_damaged_source_file_changes_nothing(tmp_path, fmt, ops):
    """A cloud imported from a good file whose file is then damaged: Section reads the
    source file and fails; the plane, the cloud and everything else stay."""
    path = tmp_path / ("c." + inputs.extension(fmt))
    path.write_bytes(inputs.base_file(fmt))
    assert bpy.ops.xsection.import_cloud(filepath=str(path)) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    path.write_bytes(inputs.mutate(fmt, inputs.base_file(fmt), ops))
    before = _scene_state()
    with pytest.raises(RuntimeError) as exc:
        bpy.ops.xsection.section(plane=plane.name, directory=str(tmp_path / "out"))
    _one_error(exc.value)
    assert _scene_state() == before and not (tmp_path / "out").exists()


@pytest.mark.parametrize("damage", ["truncated-json", "nan-json", "corrupt-png", "wrong-size"])
def test_exports_of_a_damaged_section_folder_change_nothing(tmp_path, damage):
    path = tmp_path / "c.ply"
    path.write_bytes(inputs.base_file("ply"))
    assert bpy.ops.xsection.import_cloud(filepath=str(path)) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane(plane="z=1.0") == {'FINISHED'}
    plane = bpy.context.active_object
    out = tmp_path / "sec"
    assert bpy.ops.xsection.section(plane=plane.name, directory=str(out)) == {'FINISHED'}
    meta = (out / "section.json").read_bytes()
    if damage == "truncated-json":
        (out / "section.json").write_bytes(meta[:len(meta) // 2])
    elif damage == "nan-json":
        doc = json.loads(meta)
        doc["geotransform"][1] = "__nan__"
        (out / "section.json").write_text(json.dumps(doc).replace('"__nan__"', "NaN"))
    elif damage == "corrupt-png":
        (out / "mask.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    else:
        doc = json.loads(meta)
        doc["width"] += 7
        (out / "section.json").write_text(json.dumps(doc))
    before = _scene_state()
    files = sorted(os.listdir(out))
    for op, target in ((bpy.ops.xsection.export_svg, tmp_path / "o.svg"),
                       (bpy.ops.xsection.export_dxf, tmp_path / "o.dxf")):
        with pytest.raises(RuntimeError) as exc:
            op(plane=plane.name, filepath=str(target))
        _one_error(exc.value)
        assert not target.exists()
    assert _scene_state() == before and sorted(os.listdir(out)) == files
