"""The section plane's settings are made from SectionParams' field metadata: every parameter
is a property, and a new field is a new property (on the panel too) without another edit."""
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed")

from xsection_addon.blender import props, ui  # noqa: E402
from xsection_addon.core.section.params import SectionParams, section_fields, spec_of  # noqa: E402
from xsection_addon.core.section.pipeline import run_section  # noqa: E402
from xsection_addon.core.section.plane import Plane  # noqa: E402

from test_params import extended  # noqa: E402  (tests/ is on the path: the core tests' helper)


def test_every_panel_parameter_is_a_property_with_its_metadata():
    rna = props.XSECTION_PG_section.bl_rna.properties
    for f in section_fields():
        spec = spec_of(f)
        if not spec.panel:
            assert f.name not in rna, f.name
            continue
        assert f.name in rna, f.name
        assert rna[f.name].description.lower().startswith(spec.help[:20].lower()), f.name
    assert rna["pixel"].unit == 'LENGTH' and rna["denoise_area"].unit == 'AREA'
    assert rna["max_wall"].hard_min == 0.0 and rna["k"].soft_max == 10


def test_panel_round_trip_of_every_parameter():
    bpy.ops.mesh.primitive_plane_add()
    s = bpy.context.active_object.xsection.section
    assert s.to_params() == SectionParams(thickness=0.5)
    want = SectionParams(thickness=0.3, pixel=0.01, k=2, depth=4, extra_closing=True, fill_rule="area",
                         max_wall=0.9, leak_gap=0.0, bridge_gap=1.5, context=True, context_offset=0.4,
                         thesis_erosion=True, ground=False, subpixel=False, margin=0.25, auto=True,
                         color="#102030")
    s.from_params(want)
    assert s.to_params() == SectionParams(**{**want.as_dict(), "thickness": 0.3})
    s.from_params(SectionParams(auto=True))                 # no thickness: the spacing chooses it
    assert s.auto_thickness and s.to_params().thickness is None


def test_a_new_field_is_a_new_property_and_on_the_panel():
    cls = extended()
    annotations = props.section_properties(cls)
    assert "wobble" in annotations and set(props.section_properties()) < set(annotations)
    group = type("XSECTION_PG_wobble_test", (bpy.types.PropertyGroup,),
                 {"__annotations__": {**annotations, "auto_thickness": bpy.props.BoolProperty(default=True)}})
    bpy.utils.register_class(group)
    bpy.types.Scene.xsection_wobble_test = bpy.props.PointerProperty(type=group)
    try:
        g = bpy.context.scene.xsection_wobble_test
        rna = group.bl_rna.properties["wobble"]
        assert rna.name == "Wobble" and rna.unit == 'LENGTH' and rna.hard_min == 0.0
        assert g.wobble == pytest.approx(0.3)
        g.wobble = 0.7
        got = props.params_of(g, cls)
        assert got.wobble == 0.7 and got.k == 1
        props.set_params(g, cls(wobble=0.1, k=3), cls)
        assert g.wobble == pytest.approx(0.1) and g.k == 3
    finally:
        del bpy.types.Scene.xsection_wobble_test
        bpy.utils.unregister_class(group)
    assert "wobble" in ui.more_params(cls) and "wobble" not in ui.more_params()


def test_the_panel_parameters_section_like_the_core(room):
    assert bpy.ops.xsection.import_cloud(filepath=room[0]) == {'FINISHED'}
    assert bpy.ops.xsection.add_section_plane() == {'FINISHED'}
    s = bpy.context.active_object.xsection.section
    s.pixel, s.bridge_gap, s.context_offset = 0.04, 1.0, 0.0
    p = s.to_params()
    assert p.bridge_gap == 1.0 and p.context_offset is None and p.pixel == 0.04
    res = run_section(room[0], Plane.axis("z", 1.0), p)
    assert res.params["bridge_gap"] == 1.0 and res.mask.any()
