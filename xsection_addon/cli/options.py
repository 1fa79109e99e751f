"""Option groups and helpers shared by the commands: the section plane, the
section parameters, and a progress bar."""
from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from typing import Iterable, Iterator, List, Optional

from ..core.errors import XSectionError


def _floats(text: str, n: int, what: str) -> List[float]:
    try:
        vals = [float(t) for t in text.split(",")]
    except ValueError:
        raise XSectionError(f"{what} must be {n} comma-separated numbers, got '{text}'")
    if len(vals) != n:
        raise XSectionError(f"{what} must be {n} comma-separated numbers, got '{text}'")
    return vals


def add_section_command(sub, name: str, help: str, source: str = "cloud", source_help: str = "point file"):
    """A sub-command that sections a point file: the file, the plane and the section flags."""
    p = sub.add_parser(name, help=help)
    p.add_argument(source, help=source_help)
    add_plane_args(p)
    add_section_args(p)
    return p


def add_plane_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("section plane")
    g.add_argument("--plane", metavar="AXIS=VALUE",
                   help="axis plane: z=1.0 (top/plan), y=2.0 (front), x=-3 (side); also top=, front=, side=")
    g.add_argument("--origin", metavar="X,Y,Z", help="arbitrary plane: a point on it (file coordinates)")
    g.add_argument("--normal", metavar="NX,NY,NZ", help="arbitrary plane: its normal (towards the viewer)")
    g.add_argument("--up", metavar="UX,UY,UZ", help="arbitrary plane: image up direction (default +Z, or +Y for horizontal planes)")


def _flag(f, spec) -> str:
    return spec.flag or "--" + f.name.replace("_", "-")


def _help(f, spec, kind: str) -> str:
    """--help text of a section flag: the help, the unit spelled out, the default."""
    if kind in ("switch", "floats"):
        return spec.help
    if kind == "tristate":
        return f"{spec.help} (default: {spec.default_text})" if spec.default_text else spec.help
    default = spec.default_text or (f"{f.default:g}" if isinstance(f.default, float) else str(f.default))
    if kind == "choice":
        return f"{spec.help} (default {default}): " + "; ".join(f"{v}: {d}" for v, _, d in spec.choices)
    unit = {"m": ", metres", "m²": ", m²"}.get(spec.unit, "")
    return f"{spec.help}{unit} (default {default}{'; 0 = off' if spec.zero_off else ''})"


def add_section_args(p: argparse.ArgumentParser, params_cls=None) -> None:
    """The section flags, one per :class:`~xsection_addon.core.section.params.SectionParams`
    field (made from its metadata), in option groups."""
    from ..core.section.params import kind as kind_of
    from ..core.section.params import section_fields, spec_of
    groups = {}
    for f in section_fields(params_cls):
        spec = spec_of(f)
        if not spec.cli:
            continue
        g = groups.get(spec.group) or groups.setdefault(spec.group, p.add_argument_group(spec.group or None))
        kind = kind_of(f)
        names = [_flag(f, spec)] + ([spec.short] if spec.short else [])
        if kind == "switch" and f.default:
            g.add_argument(spec.flag or "--no-" + f.name.replace("_", "-"), dest=f.name, action="store_false",
                           help=spec.off_help or f"do not {spec.help}")
        elif kind == "switch":
            g.add_argument(*names, dest=f.name, action="store_true", help=_help(f, spec, kind))
        elif kind == "tristate":
            grp = g.add_mutually_exclusive_group()
            grp.add_argument(*names, dest=f.name, action="store_true", default=None, help=_help(f, spec, kind))
            grp.add_argument("--no-" + names[0][2:], dest=f.name, action="store_false")
        else:
            typ = {"integer": int, "number": float, "optional_number": float}.get(kind, str)
            if spec.cli_scale != 1.0:
                typ = float
            g.add_argument(*names, dest=f.name, type=typ, default=None, metavar=spec.metavar or None,
                           choices=[c[0] for c in spec.choices] or None, help=_help(f, spec, kind))


def params_from_args(a, params_cls=None):
    """The :class:`~xsection_addon.core.section.params.SectionParams` of parsed section
    flags (a flag not given keeps the field's default), validated."""
    from ..core.section.params import SectionParams
    from ..core.section.params import kind as kind_of
    from ..core.section.params import check_range, section_fields, spec_of
    kw = {}
    for f in section_fields(params_cls):
        spec = spec_of(f)
        val = getattr(a, f.name, None) if spec.cli else None
        if val is None:
            continue
        kind = kind_of(f)
        if kind == "floats":
            val = _floats(val, 4, _flag(f, spec))
        elif spec.cli_scale != 1.0:
            val = val * spec.cli_scale
            check_range(f, val)           # before the int(): NaN and inf have none
            val = int(val) if kind == "integer" else val
        kw[f.name] = val
    params = (params_cls or SectionParams)(**kw)
    params.validate()
    return params


def plane_from_args(a):
    from ..core.section.plane import parse_plane
    return parse_plane(a.plane, a.origin, a.normal, a.up)


class Progress:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, enabled: Optional[bool] = None):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.last = -1

    def __call__(self, fraction: float, message: str) -> None:
        if not self.enabled:
            return
        pct = int(fraction * 100)
        if pct == self.last:
            return
        self.last = pct
        bar = "#" * (pct // 4)
        sys.stderr.write(f"\r[{bar:<25}] {pct:3d}% {message:<24}")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled and self.last >= 0:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()


@contextmanager
def progress_bar(a) -> Iterator[Progress]:
    """A :class:`Progress` bar (off with ``--quiet``), cleared when the block ends."""
    bar = Progress(False if getattr(a, "quiet", False) else None)
    try:
        yield bar
    finally:
        bar.done()


def warn(a, warnings: Iterable[str], prefix: str = "") -> None:
    """``warning: ...`` lines on stderr (none with ``--quiet``)."""
    if not getattr(a, "quiet", False):
        for w in warnings:
            print(f"warning: {prefix}{w}", file=sys.stderr)
