"""Small charts drawn with OpenCV (histograms, line plots, colour bars).

The extension bundles OpenCV already; a plotting library would be one more
wheel per platform for a few figures.  Images are RGB uint8 arrays; write
them with :func:`encode_png`.  Text uses OpenCV's Hershey font, anti-aliased.
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..io import png

FONT = cv2.FONT_HERSHEY_SIMPLEX
INK = (30, 30, 30)
GRID = (225, 225, 225)
#: marker colours (RGB) used by the histogram's statistic lines, in order
PALETTE = [(214, 39, 40), (31, 119, 180), (44, 160, 44), (148, 103, 189), (255, 127, 14),
           (140, 86, 75), (23, 190, 207)]


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an RGB (or RGBA) uint8 image."""
    if rgb.ndim == 2:
        return png.encode_gray(rgb, 6)
    if rgb.shape[2] == 3:
        rgb = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    return png.encode_rgba(rgb, 6)


def nice_ticks(lo: float, hi: float, n: int = 6) -> List[float]:
    """Round tick values covering [lo, hi]."""
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + i * step, 12) for i in range(int((hi - first) / step + 1e-9) + 1)]


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1e5 or a < 1e-3:
        m, e = f"{v:.1e}".split("e")
        m = m.rstrip("0").rstrip(".")
        return f"{m}e{int(e)}"
    if a >= 100:
        return f"{v:.0f}"
    return f"{v:.3g}"


_ASCII = {"³": "^3", "²": "^2", "×": "x", "—": "-", "–": "-", "·": ".", "μ": "u", "±": "+/-", "°": " deg"}


def ascii_text(s: str) -> str:
    """OpenCV's Hershey font has ASCII only."""
    s = "".join(_ASCII.get(c, c) for c in str(s))
    return s.encode("ascii", "replace").decode("ascii")


def text(img, s, xy, scale=0.45, color=INK, thick=1, anchor="left"):
    s = ascii_text(s)
    (w, h), _ = cv2.getTextSize(s, FONT, scale, thick)
    x, y = xy
    if anchor == "center":
        x -= w // 2
    elif anchor == "right":
        x -= w
    cv2.putText(img, s, (int(x), int(y)), FONT, scale, color, thick, cv2.LINE_AA)
    return w, h


class Axes:
    """A plot area with linear (or log-x) axes on a white canvas."""

    def __init__(self, size=(760, 420), xlim=(0, 1), ylim=(0, 1), title="", xlabel="", ylabel="",
                 logx=False, margins=(70, 20, 40, 55), legend="top"):
        self.W, self.H = size
        self.legend = legend
        self.img = np.full((self.H, self.W, 3), 255, np.uint8)
        self.l, self.r, self.t, self.b = margins
        self.logx = logx
        self.xlim = tuple(float(v) for v in xlim)
        self.ylim = tuple(float(v) for v in ylim)
        if title:
            text(self.img, title, (self.W // 2, 24), 0.55, anchor="center")
        if xlabel:
            text(self.img, xlabel, (self.l + (self.W - self.l - self.r) // 2, self.H - 10), 0.45,
                 anchor="center")
        if ylabel:
            ylabel = ascii_text(ylabel)
            (tw, th), _ = cv2.getTextSize(ylabel, FONT, 0.45, 1)
            lab = np.full((th + 8, tw + 4, 3), 255, np.uint8)
            text(lab, ylabel, (2, th + 2), 0.45)
            lab = cv2.rotate(lab, cv2.ROTATE_90_COUNTERCLOCKWISE)
            y0 = max(0, self.t + (self.H - self.t - self.b) // 2 - lab.shape[0] // 2)
            self.img[y0:y0 + lab.shape[0], 2:2 + lab.shape[1]] = lab[:self.H - y0]
        self._frame()

    def _tx(self, x):
        x = np.asarray(x, dtype=np.float64)
        lo, hi = self.xlim
        if self.logx:
            x, lo, hi = np.log10(np.maximum(x, 1e-300)), math.log10(lo), math.log10(hi)
        return self.l + (x - lo) / (hi - lo) * (self.W - self.l - self.r)

    def _ty(self, y):
        y = np.asarray(y, dtype=np.float64)
        lo, hi = self.ylim
        return self.H - self.b - (y - lo) / (hi - lo) * (self.H - self.t - self.b)

    def pt(self, x, y) -> Tuple[int, int]:
        return int(round(float(self._tx(x)))), int(round(float(self._ty(y))))

    def _frame(self):
        img = self.img
        x0, x1 = self.l, self.W - self.r
        y0, y1 = self.t, self.H - self.b
        if self.logx:
            lo, hi = math.floor(math.log10(self.xlim[0])), math.ceil(math.log10(self.xlim[1]))
            xt = [10.0 ** e for e in range(lo, hi + 1) if self.xlim[0] <= 10.0 ** e <= self.xlim[1]]
        else:
            xt = [v for v in nice_ticks(*self.xlim) if self.xlim[0] <= v <= self.xlim[1]]
        for v in xt:
            x = int(round(float(self._tx(v))))
            cv2.line(img, (x, y0), (x, y1), GRID, 1)
            text(img, _fmt(v), (x, y1 + 16), 0.4, anchor="center")
        for v in [v for v in nice_ticks(*self.ylim) if self.ylim[0] <= v <= self.ylim[1]]:
            y = int(round(float(self._ty(v))))
            cv2.line(img, (x0, y), (x1, y), GRID, 1)
            text(img, _fmt(v), (x0 - 6, y + 4), 0.4, anchor="right")
        cv2.rectangle(img, (x0, y0), (x1, y1), INK, 1)

    def bars(self, left: np.ndarray, width: float, heights: np.ndarray, color=(120, 144, 176)):
        for a, h in zip(left, heights):
            if h <= self.ylim[0]:
                continue
            p0 = self.pt(a, self.ylim[0])
            p1 = self.pt(a + width, min(h, self.ylim[1]))
            cv2.rectangle(self.img, (p0[0], p1[1]), (max(p0[0], p1[0] - 1), p0[1]), color, -1)
        self._outline()

    def vline(self, x, color, label=None, row=0):
        if not (self.xlim[0] <= x <= self.xlim[1]):
            return
        px = self.pt(x, self.ylim[0])[0]
        y0, y1 = self.t, self.H - self.b
        for y in range(y0, y1, 8):   # dashed
            cv2.line(self.img, (px, y), (px, min(y + 4, y1)), color, 2, cv2.LINE_AA)
        if label:
            self.legend_item(label, color, row)

    def line(self, xs, ys, color, label=None, row=0, marker=True):
        pts = [self.pt(x, y) for x, y in zip(xs, ys) if np.isfinite(x) and np.isfinite(y)]
        for a, b in zip(pts[:-1], pts[1:]):
            cv2.line(self.img, a, b, color, 2, cv2.LINE_AA)
        if marker:
            for p in pts:
                cv2.circle(self.img, p, 4, color, -1, cv2.LINE_AA)
        if label:
            self.legend_item(label, color, row)

    def annotate(self, x, y, s, color=INK, dx=6, dy=-6):
        p = self.pt(x, y)
        text(self.img, s, (p[0] + dx, p[1] + dy), 0.38, color)

    def legend_item(self, label, color, row):
        x = self.W - self.r - 10
        y = self.t + 18 + 18 * row if self.legend == "top" else self.H - self.b - 10 - 18 * row
        w, _ = text(self.img, label, (x, y), 0.42, INK, anchor="right")
        cv2.line(self.img, (x - w - 26, y - 4), (x - w - 8, y - 4), color, 3, cv2.LINE_AA)

    def _outline(self):
        cv2.rectangle(self.img, (self.l, self.t), (self.W - self.r, self.H - self.b), INK, 1)


#: the most bins a histogram draws
MAX_BINS = 2000


def histogram(values: np.ndarray, bin_width: float, xmax: float, title: str, xlabel: str,
              markers: Optional[Dict[str, float]] = None, note: str = "") -> np.ndarray:
    """Histogram of ``values`` in bins of ``bin_width`` from 0 to ``xmax`` (values
    beyond it are counted in the note), with dashed lines at ``markers``.  At most
    :data:`MAX_BINS` bins (a whole multiple of ``bin_width`` when the range needs more:
    a chart is a few hundred pixels wide, and a cloud with far outliers asked for 10⁸)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    nb = max(1, int(math.ceil(xmax / bin_width)))
    if nb > MAX_BINS:
        bin_width *= math.ceil(nb / MAX_BINS)
        nb = max(1, int(math.ceil(xmax / bin_width)))
    counts = np.bincount(np.minimum((v / bin_width).astype(np.int64), nb), minlength=nb + 1)
    over = int(counts[nb])
    counts = counts[:nb]
    top = max(1, int(counts.max()) if len(counts) else 1)
    ax = Axes(xlim=(0, nb * bin_width), ylim=(0, top * 1.08), title=title, xlabel=xlabel,
              ylabel="points")
    ax.bars(np.arange(nb) * bin_width, bin_width, counts)
    for i, (name, x) in enumerate((markers or {}).items()):
        ax.vline(x, PALETTE[i % len(PALETTE)], f"{name} {x * 100:.2f} cm", row=i)
    foot = note or ""
    if over:
        foot = (foot + "  " if foot else "") + f"{over:,} points beyond {xmax * 100:.1f} cm not shown"
    if foot:
        img = np.full((ax.H + 22, ax.W, 3), 255, np.uint8)
        img[:ax.H] = ax.img
        text(img, foot, (ax.l, ax.H + 12), 0.38, (90, 90, 90))
        return img
    return ax.img


def colour_ramp(t: np.ndarray) -> np.ndarray:
    """Green → yellow → red for t in [0, 1] (RGB uint8, shape t.shape + (3,))."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    stops = np.array([[26, 150, 65], [166, 217, 106], [254, 224, 139], [253, 174, 97], [215, 25, 28]],
                     dtype=np.float64)
    x = t * (len(stops) - 1)
    i = np.minimum(x.astype(np.int64), len(stops) - 2)
    f = (x - i)[..., None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).round().astype(np.uint8)


def colour_bar(width: int, vmax: float, label: str, ticks: Sequence[float]) -> np.ndarray:
    """A horizontal colour bar for :func:`colour_ramp` from 0 to ``vmax``."""
    h = 54
    img = np.full((h, width, 3), 255, np.uint8)
    x0, x1 = 20, width - 20
    ramp = colour_ramp(np.linspace(0, 1, x1 - x0))[None, :, :]
    img[8:22, x0:x1] = np.repeat(ramp, 14, axis=0)
    cv2.rectangle(img, (x0, 8), (x1 - 1, 21), INK, 1)
    for v in ticks:
        x = int(round(x0 + v / vmax * (x1 - x0 - 1)))
        cv2.line(img, (x, 22), (x, 26), INK, 1)
        text(img, _fmt(v), (x, 38), 0.38, anchor="center")
    text(img, label, (width // 2, 52), 0.4, anchor="center")
    return img

