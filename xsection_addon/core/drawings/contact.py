"""Contact sheets: many images on one page, each under its name (a series' contact.png,
the demo's sections.png)."""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
#: label band above each cell (pixels) and the gap around cells
LABEL_H, GAP = 22, 10


def contact_sheet(items: Sequence[Tuple[str, Optional[np.ndarray]]], width: int = 1800,
                  columns: Optional[int] = None) -> np.ndarray:
    """RGB sheet of ``items`` = ``(label, RGB image, SectionThumbnail or None)``: a grid ``columns`` wide
    (default: about 1.6 times as many columns as rows) in ``width`` pixels; all cells
    share the largest image's proportions; None shows as "empty"."""
    n = len(items)
    cols = columns or max(1, min(n, int(math.ceil(math.sqrt(n * 1.6)))))
    rows = int(math.ceil(n / cols))
    shapes = [img.shape for _, img in items if img is not None]
    if not shapes:
        return np.full((60, 200, 3), 255, np.uint8)
    h0 = max(s[0] for s in shapes)
    w0 = max(s[1] for s in shapes)
    cell_w = max(60, (width - GAP) // cols - GAP)
    cell_h = max(20, int(round(h0 * cell_w / w0)))
    out = np.full((GAP + rows * (cell_h + LABEL_H + GAP), GAP + cols * (cell_w + GAP), 3), 255, np.uint8)
    for k, (label, img) in enumerate(items):
        r, c = divmod(k, cols)
        x, y = GAP + c * (cell_w + GAP), GAP + r * (cell_h + LABEL_H + GAP)
        cv2.putText(out, label, (x, y + 15), FONT, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
        y += LABEL_H
        cv2.rectangle(out, (x - 1, y - 1), (x + cell_w, y + cell_h), (190, 190, 190), 1)
        if img is None:
            cv2.putText(out, "empty", (x + 5, y + cell_h // 2), FONT, 0.45, (200, 60, 60), 1, cv2.LINE_AA)
            continue
        s = min(cell_w / img.shape[1], cell_h / img.shape[0])
        tw, th = max(1, int(round(img.shape[1] * s))), max(1, int(round(img.shape[0] * s)))
        out[y:y + th, x:x + tw] = cv2.resize(np.asarray(img), (tw, th), interpolation=cv2.INTER_AREA)
    return out


class SectionThumbnail:
    """A section's poché (dark grey) over its backdrop, or over white, as an RGB image:
    made only when the sheet draws it (``np.asarray``), so a long series keeps masks,
    not images."""

    def __init__(self, mask: np.ndarray, backdrop: Optional[np.ndarray] = None):
        self.mask, self.backdrop = mask, backdrop

    @property
    def shape(self):
        return self.mask.shape + (3,)

    def __array__(self, dtype=None):
        comp = self.backdrop.copy() if self.backdrop is not None else np.full(self.shape, 255, np.uint8)
        comp[self.mask > 0] = (30, 30, 30)
        return comp if dtype is None else comp.astype(dtype)
