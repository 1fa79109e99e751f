"""Binary morphology of the thesis: n dilations then n erosions with a
(2K+1) × (2K+1) rectangular structuring element.

Dilating n times by a (2K+1) square equals one dilation by a (2nK+1)
square, so the closing bridges gaps of up to 2·n·K empty pixels; K and n only
matter through their product, the *reach* r = n·K (pixels).

Pixels outside the image count as background for dilation and as
foreground for erosion (OpenCV's default border), so shapes touching the
frame are not eaten from the edge.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import XSectionError


def _element(k: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_RECT, (2 * k + 1, 2 * k + 1))


def _check(k: int, n: int) -> None:
    if int(k) != k or k < 0:
        raise XSectionError(f"K (element half-size) must be a whole number >= 0, got {k}")
    if int(n) != n or n < 0:
        raise XSectionError(f"depth n (number of dilations/erosions) must be a whole number >= 0, got {n}")


def dilate(img: np.ndarray, k: int, n: int) -> np.ndarray:
    """n dilations with a (2K+1)² square."""
    _check(k, n)
    if k == 0 or n == 0:
        return img.copy()
    return cv2.dilate(img, _element(int(k)), iterations=int(n))


def erode(img: np.ndarray, k: int, n: int) -> np.ndarray:
    """n erosions with a (2K+1)² square."""
    _check(k, n)
    if k == 0 or n == 0:
        return img.copy()
    return cv2.erode(img, _element(int(k)), iterations=int(n))


def close(img: np.ndarray, k: int, n: int) -> np.ndarray:
    """Closing: n dilations then n erosions (pure: returns a new image)."""
    return erode(dilate(img, k, n), k, n)


def extra_closing(img: np.ndarray, k: int) -> np.ndarray:
    """The thesis's extra closing round (Shift+C): one more closing of depth 1."""
    return close(img, k, 1)


def open_(img: np.ndarray, k: int, n: int = 1) -> np.ndarray:
    """Opening: n erosions then n dilations."""
    return dilate(erode(img, k, n), k, n)
