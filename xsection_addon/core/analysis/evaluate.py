"""Comparing a section mask with a reference on the same grid.

Counts follow the thesis (Tables 3–6): ``intersection`` (pixels in both),
``fp`` (section only: red in the overlay), ``fn`` (reference only — the
thesis calls it "TN": blue), ``iou`` = intersection / union.
"""
from __future__ import annotations

import numpy as np

#: overlay colours (RGB): both, extra (section only), missed (reference only), neither
GREEN, RED, BLUE, WHITE = (40, 160, 60), (220, 40, 40), (40, 80, 220), (255, 255, 255)


def compare_masks(mask: np.ndarray, reference: np.ndarray) -> dict:
    if mask.shape != reference.shape:
        raise ValueError(f"mask {mask.shape} and reference {reference.shape} differ in size")
    a, b = mask > 0, reference > 0
    inter = int(np.count_nonzero(a & b))
    fp = int(np.count_nonzero(a & ~b))
    fn = int(np.count_nonzero(~a & b))
    union = inter + fp + fn
    return {"intersection": inter, "fp": fp, "fn": fn, "union": union,
            "iou": inter / union if union else 1.0,
            "precision": inter / (inter + fp) if inter + fp else 1.0,
            "recall": inter / (inter + fn) if inter + fn else 1.0}


def overlay(mask: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """RGB overlay: green both, red section only, blue reference only, white neither."""
    a, b = mask > 0, reference > 0
    out = np.empty(mask.shape + (3,), dtype=np.uint8)
    out[...] = WHITE
    out[a & b] = GREEN
    out[a & ~b] = RED
    out[~a & b] = BLUE
    return out
