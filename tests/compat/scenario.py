"""The compatibility scenario, run by one bpy version's own Python (not by pytest).

    <venv>/bin/python tests/compat/scenario.py '<json args>'

It does what a new user does, through the *installed* extension only:
install the zip with Blender's own installer into an empty user folder, enable
it, import a cloud, add a section plane, section, render (Workbench), export
SVG / DXF / a PDF+PNG sheet, and it notes which bundled modules load (and from
where).  It asserts nothing: it prints one line ``XSECTION_COMPAT <json>`` that
``tests/compat/test_compat.py`` judges.  The extension is always disabled
before exit (in bpy 4.5 / 5.0 an Operator still registered at interpreter exit
hangs the process).

Arguments (a JSON object): ``zip``, ``user`` (the empty user folder),
``cloud`` (a PLY), ``out`` (output folder), ``plane`` (e.g. ``"z=1.2"``).
The script must not be run from the checkout's root or with it on
``sys.path``: the test runs it from a temp folder, with ``-I`` (isolated mode).
"""
import glob
import importlib
import json
import os
import sys
import time
import traceback

ARGS = json.loads(sys.argv[1])
os.environ["BLENDER_USER_RESOURCES"] = ARGS["user"]          # before import bpy

RES = {"python": "%d.%d.%d" % sys.version_info[:3], "steps": [], "error": None, "times": {}}
MODULE = "bl_ext.user_default.xsection"
#: bundled modules: import name -> wheel distribution (for the report)
BUNDLED = ("cv2", "plyfile", "laspy", "lazrs", "pye57", "pyquaternion", "ezdxf", "matplotlib", "PIL",
           "kiwisolver", "contourpy", "fontTools", "pyparsing", "cycler", "dateutil", "packaging", "tzdata")


def step(name, t0):
    RES["steps"].append(name)
    RES["times"][name] = round(time.monotonic() - t0, 2)


def main():
    t0 = time.monotonic()
    import bpy
    RES["bpy"] = bpy.app.version_string
    RES["bpy_version"] = list(bpy.app.version)
    RES["numpy"] = importlib.import_module("numpy").__version__
    RES["checkout_on_path"] = [p for p in sys.path if os.path.isfile(os.path.join(p, "xsection_addon",
                                                                                   "__init__.py"))]
    # A new, empty scene (the startup file's cube, light and camera would be in the render).
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    step("import_bpy", t0)

    t0 = time.monotonic()
    ret = bpy.ops.extensions.package_install_files(filepath=ARGS["zip"], repo="user_default",
                                                   enable_on_install=True)
    RES["install"] = sorted(ret)
    RES["enabled"] = MODULE in bpy.context.preferences.addons
    if not RES["enabled"]:
        raise RuntimeError("installed but not enabled: " + MODULE)
    mod = sys.modules[MODULE]
    RES["module_file"] = mod.__file__
    RES["checkout_modules"] = sorted(k for k in sys.modules if k.split(".")[0] == "xsection_addon")
    step("install", t0)

    # Which bundled modules load, and from where (the wheels for this Python).
    t0 = time.monotonic()
    RES["modules"] = {}
    for name in BUNDLED:
        try:
            m = importlib.import_module(name)
            ver = getattr(m, "__version__", "")
            RES["modules"][name] = {"file": getattr(m, "__file__", None),
                                    "version": ver if isinstance(ver, str) else ""}
        except BaseException as exc:  # noqa: BLE001 - reported, judged by the test
            RES["modules"][name] = {"error": f"{type(exc).__name__}: {exc}"}
    ext_sp = glob.glob(os.path.join(ARGS["user"], "extensions", ".local", "lib", "python*", "site-packages"))
    RES["ext_site_packages"] = ext_sp
    # The wheels Blender unpacked for this Python: dist-info folder -> its WHEEL tags.
    RES["unpacked"] = {}
    for sp in ext_sp:
        for info in sorted(glob.glob(os.path.join(sp, "*.dist-info"))):
            tags = []
            try:
                with open(os.path.join(info, "WHEEL"), encoding="utf-8") as fh:
                    tags = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("Tag:")]
            except OSError:
                pass
            RES["unpacked"][os.path.basename(info)] = tags
    step("modules", t0)

    ops = bpy.ops.xsection
    t0 = time.monotonic()
    before = set(bpy.data.objects.keys())
    RES["import_cloud"] = sorted(ops.import_cloud(filepath=ARGS["cloud"]))
    RES["objects_after_import"] = sorted(set(bpy.data.objects.keys()) - before)
    step("import_cloud", t0)

    t0 = time.monotonic()
    RES["add_section_plane"] = sorted(ops.add_section_plane(plane=ARGS["plane"]))
    step("add_section_plane", t0)

    t0 = time.monotonic()
    sec_dir = os.path.join(ARGS["out"], "section")
    RES["section"] = sorted(ops.section(directory=sec_dir))
    RES["section_dir"] = sec_dir
    RES["section_objects"] = sorted(ob.name for ob in bpy.data.objects if ob.xsection.role == 'SECTION')
    textured = []
    for ob in bpy.data.objects:
        for slot in getattr(ob, "material_slots", []):
            mat = slot.material
            nt = mat.node_tree if mat is not None else None
            if nt is not None and any(n.type == 'TEX_IMAGE' and n.image is not None for n in nt.nodes):
                textured.append(ob.name)
    RES["textured_objects"] = sorted(set(textured))
    step("section", t0)

    t0 = time.monotonic()
    render_png = os.path.join(ARGS["out"], "render.png")
    RES["render"] = sorted(ops.render(filepath=render_png, engine='WORKBENCH', view='ORTHO',
                                      resolution=ARGS.get("resolution", 480)))
    RES["render_png"] = render_png
    RES["engine_after"] = bpy.context.scene.render.engine
    step("render", t0)

    t0 = time.monotonic()
    svg = os.path.join(ARGS["out"], "section.svg")
    RES["export_svg"] = sorted(ops.export_svg(filepath=svg, backdrop=False))
    RES["svg"] = svg
    dxf = os.path.join(ARGS["out"], "section.dxf")
    RES["export_dxf"] = sorted(ops.export_dxf(filepath=dxf, backdrop=False))
    RES["dxf"] = dxf
    step("export_svg_dxf", t0)

    t0 = time.monotonic()
    sheet = os.path.join(ARGS["out"], "sheet.pdf")
    RES["export_sheet"] = sorted(ops.export_sheet(filepath=sheet, paper='A4', landscape=True, fit_scale=True,
                                                  dpi=100, backdrop=False, title="compat"))
    RES["sheet_pdf"], RES["sheet_png"] = sheet, sheet[:-4] + ".png"
    step("export_sheet", t0)


if __name__ == "__main__":
    t_all = time.monotonic()
    try:
        main()
    except BaseException as exc:  # noqa: BLE001
        RES["error"] = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    finally:
        bpy = sys.modules.get("bpy")
        if bpy is not None and MODULE in bpy.context.preferences.addons:
            try:
                bpy.ops.preferences.addon_disable(module=MODULE)
            except BaseException as exc:  # noqa: BLE001
                RES["disable_error"] = repr(exc)
        RES["disabled"] = bpy is None or MODULE not in bpy.context.preferences.addons
        RES["times"]["total"] = round(time.monotonic() - t_all, 2)
        print("XSECTION_COMPAT " + json.dumps(RES), flush=True)
