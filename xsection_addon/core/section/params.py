"""Every parameter of a section, defined once: :class:`SectionParams`.

Each field carries a :class:`Spec` in its metadata (``param(default, help,
...)``): the help text, unit, range, option group and CLI flag.  The CLI's
section flags (:func:`xsection_addon.cli.options.add_section_args`) and the
Blender panel's property group (:mod:`xsection_addon.blender.props`) are made
from it, so a new parameter is one new field here.  :func:`kind` says how a
field is presented (a switch, a number, a choice, ...).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from ..errors import XSectionError
from .fill import FILL_RULES
from .raster import DEFAULT_PIXEL_BUDGET, MAX_PIXELS
from .slab import check_thickness

#: slab thickness (m) when none is given (and ``--auto`` does not choose one)
DEFAULT_THICKNESS = 0.5
#: the largest pixel budget (pixels): the hard limit of raster.make_frame
MAX_PIXEL_BUDGET = MAX_PIXELS
#: the largest magnitude of an explicit frame coordinate (metres)
MAX_FRAME_COORD = 1e9
#: the metadata key of a field's :class:`Spec`
SPEC = "xsection"


@dataclass(frozen=True)
class Spec:
    """How one section parameter is presented: on the command line and on the panel."""

    help: str                        # what it does, one line, lower case (the panel capitalises)
    label: str = ""                  # panel name (default: the field name in title case)
    group: str = ""                  # CLI option group
    unit: str = ""                   # "m", "m²" or "" (shown by the panel, spelled out by --help)
    flag: str = ""                   # CLI flag (default --field-name; for a switch on by default, --no-...)
    short: str = ""                  # short CLI flag, e.g. "-t"
    metavar: str = ""
    kind: str = ""                   # see kind(); "" = from the default
    choices: Tuple[Tuple[str, str, str], ...] = ()   # (value, label, description)
    min: Optional[float] = None      # range: the smallest value (CLI and panel)
    max: Optional[float] = None      # range: the largest physically sensible value (CLI and panel)
    soft_max: Optional[float] = None
    precision: Optional[int] = None
    zero_off: bool = False           # 0 switches it off
    default_text: str = ""           # the default as --help says it (default: the value)
    off_help: str = ""               # --no-... help of a switch that is on by default
    cli_scale: float = 1.0           # field value = CLI value x cli_scale
    cli: bool = True                 # a CLI flag
    panel: bool = True               # a panel property (else scripts and the CLI only)


def param(default, help: str, **spec):
    """A :class:`SectionParams` field: its default and its :class:`Spec`."""
    return dataclasses.field(default=default, metadata={SPEC: Spec(help=help, **spec)})


def spec_of(f: dataclasses.Field) -> Spec:
    return f.metadata[SPEC]


def kind(f: dataclasses.Field) -> str:
    """``switch`` (bool), ``tristate`` (None/True/False), ``choice``, ``integer``,
    ``number``, ``optional_number`` (None = automatic), ``floats`` or ``text``."""
    s = spec_of(f)
    if s.kind:
        return s.kind
    if s.choices:
        return "choice"
    d = f.default
    if isinstance(d, bool):
        return "switch"
    if isinstance(d, int):
        return "integer"
    if isinstance(d, float):
        return "number"
    if d is None:
        return "optional_number"
    return "text"


def section_fields(params_cls=None):
    """The fields of ``params_cls`` (default :class:`SectionParams`), in order."""
    return dataclasses.fields(params_cls or SectionParams)


SLAB, CLOSING, HOLES, POST = "slab and raster", "closing", "hole fill", "post-processing"


@dataclass
class SectionParams:
    """Every parameter of a section (the CLI flags and the Blender panel are made from these)."""

    thickness: Optional[float] = param(
        None, "slab thickness t", label="Thickness t", group=SLAB, unit="m", short="-t", min=0.001,
        max=50.0, soft_max=2.0, precision=3, default_text=f"{DEFAULT_THICKNESS:g}; with --auto, chosen from the spacing")
    pixel: float = param(0.02, "pixel size of the raster", label="Pixel Size", group=SLAB, unit="m", short="-p",
                         min=0.0005, max=10.0, soft_max=0.2, precision=4)
    k: int = param(1, "structuring element half-size K: a (2K+1)x(2K+1) square", label="K", group=CLOSING,
                   flag="--k", short="-k", min=0, max=50,
                   soft_max=10)
    depth: int = param(3, "n dilations, then n erosions", label="n", group=CLOSING, short="-n", min=0, max=100, soft_max=20)
    extra_closing: bool = param(False, "one more closing round of depth 1 after the n dilations and erosions",
                                group=CLOSING)
    fill_rule: str = param(
        "inscribed", "which enclosed holes are wall cavities and get filled", group=HOLES, choices=(
            ("inscribed", "Inscribed", "fill cavities narrower than the maximum wall thickness"),
            ("area", "Area", "fill holes smaller than the maximum hole area"),
            ("none", "None", "no hole filling")))
    max_wall: float = param(1.2, "widest wall cavity filled (inscribed rule)", label="Max Wall Thickness",
                            group=HOLES, unit="m", min=0.0, max=50.0)
    thick_wall: float = param(3.0, "widest wall core filled where the scan shows free space all around it and "
                                   "none in it (fortification walls, towers; plans); at or below the max wall thickness: off",
                              label="Max Thick Wall",
                              group=HOLES, unit="m", min=0.0, max=50.0, zero_off=True)
    max_hole_area: float = param(2.0, "largest hole filled (area rule)", group=HOLES, unit="m²", min=0.0,
                                 max=1e6)
    leak_gap: float = param(0.8, "also fill cavities whose outline has gaps up to this width", group=HOLES,
                            unit="m", min=0.0, max=20.0, zero_off=True)
    bridge_gap: float = param(2.5, "join facing free ends of broken outlines up to this gap", group=HOLES,
                              unit="m", min=0.0, max=50.0, zero_off=True)
    context: bool = param(False, "also fill cavities that the slabs just in front of and behind agree on, next "
                                 "to broken outlines (for patchy scans; see docs/pipeline.md)", group=HOLES)
    context_offset: Optional[float] = param(
        None, "offset of the neighbouring slabs of the context fill (0: the thickness)", group=HOLES,
        unit="m", min=0.0, max=50.0, default_text="the thickness")
    clutter: bool = param(True, "tell clutter (furniture, foliage, people, cars) from building fabric by the "
                                "points around the slab; clutter is drawn grey, never as poché", group=HOLES,
                          off_help="draw everything the slab holds as fabric, and read no points around the "
                                   "slab (no free-space veto, no thick wall cores)")
    normals: bool = param(True, "orient the traces by the points' normals where the file has them (else by "
                                "the raster's structure tensor)", group=HOLES,
                          off_help="orient the traces by the raster alone, even where the points have normals")
    denoise_area: float = param(0.01, "remove specks below this area", group=POST, unit="m²", min=0.0,
                                max=1e6, precision=4, zero_off=True)
    thesis_erosion: bool = param(False, "denoise by one erosion of depth 1 instead of removing specks by area",
                                 label="Erosion Denoise", group=POST)
    ground: Optional[bool] = param(
        None, "bridge ground gaps and form the ground base", group=POST, kind="tristate",
        default_text="vertical planes only", choices=(
            ("auto", "Auto", "ground line and base for vertical planes only"),
            ("on", "On", "always bridge ground gaps and form the base"),
            ("off", "Off", "never")))
    ground_gap: float = param(2.0, "widest ground gap bridged", group=POST, unit="m", min=0.0, max=100.0)
    subpixel: bool = param(True, "remove the half-pixel outward bias of the point splat", label="Sub-pixel",
                           group=POST, off_help="keep the half-pixel outward bias of the splat")
    margin: float = param(0.5, "frame margin around the slab", group=SLAB, unit="m", min=0.0, max=1000.0)
    frame: Optional[Sequence[float]] = param(
        None, "explicit frame in plane metres instead of the slab's extent", group=SLAB, kind="floats",
        metavar="UMIN,VMIN,UMAX,VMAX", panel=False)
    auto: bool = param(False, "choose K and n (and t, unless given) from the slab's point spacing", group=CLOSING)
    pixel_budget: int = param(DEFAULT_PIXEL_BUDGET, "largest raster in megapixels", group=SLAB, cli_scale=1e6, unit="Mpx",
                              min=1, max=MAX_PIXEL_BUDGET, default_text=f"{DEFAULT_PIXEL_BUDGET / 1e6:g}", panel=False)
    force: bool = param(False, "allow a raster over the pixel budget", group=SLAB, panel=False)
    color: str = param("#1e1e1e", "fill colour of the section (poché, section.png)", label="Colour", group=POST,
                       kind="color")
    clutter_color: str = param("#b4b4b4", "colour of clutter and of what lies beyond the cut (section.png)",
                               label="Clutter Colour", group=POST, kind="color")

    @property
    def slab_thickness(self) -> float:
        """The thickness the slab is selected with: the given one, else the default."""
        return self.thickness if self.thickness is not None else DEFAULT_THICKNESS

    def validate(self) -> None:
        if self.thickness is not None:
            check_thickness(self.thickness)
        if not np.isfinite(self.pixel) or self.pixel <= 0:
            raise XSectionError(f"pixel size must be > 0 metres, got {self.pixel}")
        if self.fill_rule not in FILL_RULES:
            raise XSectionError(f"unknown fill rule '{self.fill_rule}' (use {', '.join(FILL_RULES)})")
        for name in ("k", "depth"):
            val = getattr(self, name)
            if int(val) != val or val < 0:
                raise XSectionError(f"{name} must be a whole number >= 0, got {val}")
        if self.margin < 0:
            raise XSectionError(f"margin must be >= 0 metres, got {self.margin}")
        for f in section_fields(type(self)):
            check_range(f, getattr(self, f.name))
        parse_color(self.color)
        parse_color(self.clutter_color)

    def as_dict(self) -> dict:
        d = asdict(self)
        if d["frame"] is not None:
            d["frame"] = [float(x) for x in d["frame"]]
        return d


def check_range(f: dataclasses.Field, val) -> None:
    """A number of a field finite and within its :class:`Spec` range (``min``..``max``),
    an explicit frame four finite numbers in order; one-line :class:`XSectionError`
    naming the CLI flag otherwise.  Checked before any work."""
    s = spec_of(f)
    k = kind(f)
    flag = s.flag or "--" + f.name.replace("_", "-")
    if k == "floats" and val is not None:
        try:
            vals = [float(x) for x in val]
        except (TypeError, ValueError):
            raise XSectionError(f"{flag} must be numbers, got {val!r}")
        if len(vals) != 4 or not all(math.isfinite(x) and abs(x) <= MAX_FRAME_COORD for x in vals):
            raise XSectionError(f"{flag} must be four finite numbers within ±{MAX_FRAME_COORD:g} m, got {val!r}")
        if not (vals[2] > vals[0] and vals[3] > vals[1]):
            raise XSectionError(f"{flag} must have u_max > u_min and v_max > v_min, got {val!r}")
        return
    if k not in ("number", "optional_number", "integer") or val is None:
        return
    if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
        raise XSectionError(f"{flag} must be a number, got {val!r}")
    scale = s.cli_scale if s.cli else 1.0
    shown = val / scale
    unit = {"m": " m", "m²": " m²", "Mpx": " megapixels"}.get(s.unit, "")
    if not math.isfinite(val):
        raise XSectionError(f"{flag} must be a finite number, got {shown:g}")
    lo, hi = s.min, s.max
    if (lo is not None and val < lo) or (hi is not None and val > hi):
        rng = (f"between {lo / scale:g} and {hi / scale:g}{unit}" if lo is not None and hi is not None
               else f">= {lo / scale:g}{unit}" if lo is not None else f"<= {hi / scale:g}{unit}")
        raise XSectionError(f"{flag} must be {rng}, got {shown:g}")


def parse_color(text: str) -> tuple:
    t = str(text).strip().lstrip("#")
    if len(t) != 6:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")
    try:
        return tuple(int(t[i:i + 2], 16) for i in (0, 2, 4))
    except ValueError:
        raise XSectionError(f"colour must be #RRGGBB, got '{text}'")
