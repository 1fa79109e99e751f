"""Fast PNG encoding for section images.

OpenCV's encoder runs libpng's adaptive row filters, which costs 160 ms for a
3.3 Mpx RGBA section (measured here).  Section images are flat colours on
transparency, so filter "none" plus zlib level 1 compresses them as well in
a third of the time; stage images are binary and are written as 1-bit
greyscale (8× less data to compress).  Every decoder reads these files
(they are plain PNG: colour types 0 and 6), and OpenCV reads a 1-bit
greyscale PNG back as uint8 0/255.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

_SIG = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png(width: int, height: int, bit_depth: int, colour_type: int, rows: np.ndarray, level: int) -> bytes:
    """``rows``: (height, bytes_per_row) uint8 scanlines, filter byte added here."""
    raw = np.empty((height, rows.shape[1] + 1), dtype=np.uint8)
    raw[:, 0] = 0  # filter type "none"
    raw[:, 1:] = rows
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return b"".join([_SIG, _chunk(b"IHDR", ihdr), _chunk(b"IDAT", zlib.compress(raw, level)),
                     _chunk(b"IEND", b"")])


def encode_gray(img: np.ndarray, level: int = 1) -> bytes:
    """8-bit greyscale PNG of a (H, W) uint8 image."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w = img.shape
    return _png(w, h, 8, 0, img, level)


def encode_bilevel(img: np.ndarray, level: int = 1) -> bytes:
    """1-bit greyscale PNG of a binary (H, W) image (non-zero = white)."""
    h, w = img.shape
    return _png(w, h, 1, 0, np.packbits(img > 0, axis=1), level)


def encode_rgba(rgba: np.ndarray, level: int = 1) -> bytes:
    """8-bit RGBA PNG of a (H, W, 4) uint8 image in R, G, B, A order."""
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    h, w, c = rgba.shape
    assert c == 4
    return _png(w, h, 8, 6, rgba.reshape(h, w * 4), level)
