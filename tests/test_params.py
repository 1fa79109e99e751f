"""Section parameters are defined once (SectionParams field metadata): the CLI's flags are made
from them, so a new field is a new flag without another edit (tests/blender checks the panel)."""
import argparse
import dataclasses

import pytest

from xsection_addon.cli.options import add_section_args, params_from_args
from xsection_addon.core.errors import XSectionError
from xsection_addon.core.section.params import SectionParams, kind, param, section_fields, spec_of


def extended():
    """SectionParams plus one new field, as a developer would add it."""
    return dataclasses.make_dataclass(
        "WithWobble", [("wobble", float, param(0.3, "how far the outline may wobble", group="hole fill",
                                               unit="m", min=0.0, zero_off=True))], bases=(SectionParams,))


def _parser(params_cls=None):
    p = argparse.ArgumentParser()
    add_section_args(p, params_cls)
    return p


def test_every_field_has_a_spec_and_a_flag():
    p = _parser()
    dests = {a.dest for a in p._actions}
    for f in section_fields():
        spec = spec_of(f)
        assert spec.help and kind(f), f.name
        if spec.cli:
            assert f.name in dests, f.name
    # flags not given: exactly the defaults
    assert params_from_args(p.parse_args([])) == SectionParams()


def test_flags_reach_the_parameters():
    a = _parser().parse_args(["-t", "0.3", "--pixel", "0.01", "-k", "2", "-n", "4", "--fill-rule", "area",
                              "--no-ground", "--no-subpixel", "--frame", "0,0,4,3", "--pixel-budget", "2.5",
                              "--context", "--context-offset", "0.4", "--color", "#102030"])
    got = params_from_args(a)
    assert (got.thickness, got.pixel, got.k, got.depth, got.fill_rule) == (0.3, 0.01, 2, 4, "area")
    assert got.ground is False and got.subpixel is False and got.frame == [0.0, 0.0, 4.0, 3.0]
    assert got.pixel_budget == 2_500_000 and got.context and got.context_offset == 0.4
    assert got.color == "#102030"
    assert params_from_args(_parser().parse_args(["--ground"])).ground is True
    with pytest.raises(XSectionError, match="--frame"):
        params_from_args(_parser().parse_args(["--frame", "0,0,1"]))
    with pytest.raises(XSectionError, match="colour"):
        params_from_args(_parser().parse_args(["--color", "red"]))


def test_a_new_field_is_a_new_flag():
    cls = extended()
    p = _parser(cls)
    action = next(a for a in p._actions if a.dest == "wobble")
    assert action.option_strings == ["--wobble"] and action.type is float
    assert "how far the outline may wobble, metres (default 0.3; 0 = off)" == action.help
    group = next(g for g in p._action_groups if action in g._group_actions)
    assert group.title == "hole fill"
    assert params_from_args(p.parse_args([]), cls).wobble == 0.3
    got = params_from_args(p.parse_args(["--wobble", "0.7", "-k", "2"]), cls)
    assert got.wobble == 0.7 and got.k == 2 and isinstance(got, SectionParams)
    assert got.as_dict()["wobble"] == 0.7
