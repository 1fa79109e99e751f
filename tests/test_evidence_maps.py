"""The evidence's bit maps and the clutter vote's shares: what is computed at a few cells
or pixels equals the whole-grid pass."""
import numpy as np
import pytest

from xsection_addon.core.section import evidence as E


@pytest.mark.parametrize("seed", range(6))
def test_or_at_the_slab_cells_equals_the_whole_grid_or(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 120, 2)
    bits = (rng.integers(0, 2 ** 30, (h, w)) * (rng.random((h, w)) < 0.3)).astype(np.uint32)
    cells = rng.choice(h * w, rng.integers(1, h * w + 1), replace=False)
    rows, cols = cells // w, cells % w                     # edges and corners included
    for r in (0, 1, 2, 4):
        got = E._or_at(bits, r, rows, cols)
        assert got.dtype == bits.dtype
        assert np.array_equal(got, E._or_neighbourhood(bits, r)[rows, cols]), r


@pytest.mark.parametrize("seed", range(8))
def test_share_at_some_pixels_equals_the_box_filter(seed):
    """The clutter vote's windowed share, from an integral image at the pixels asked for,
    equals the whole-frame box filter's there, edges reflected alike (and tiny frames)."""
    import cv2
    from xsection_addon.core.section.classify import _share
    rng = np.random.default_rng(seed)
    h, w = rng.integers(2, 90, 2)
    of = rng.random((h, w)) < rng.uniform(0.05, 0.9)
    mask = rng.random((h, w)) < 0.5
    at = rng.random((h, w)) < 0.3
    for size in (0.06, 0.1, 0.5, 2.0):
        k = max(3, int(round(size / 0.02)) | 1)
        a = cv2.boxFilter((mask & of).view(np.uint8), cv2.CV_32F, (k, k), normalize=False)
        b = cv2.boxFilter(of.view(np.uint8), cv2.CV_32F, (k, k), normalize=False)
        ref = np.divide(a, b, out=np.full(a.shape, -1.0, np.float32), where=b > 0)
        got = _share(mask, of, size, 0.02, at)
        assert got.dtype == np.float32
        assert np.array_equal(got[at], ref[at]) and (got[~at] == -1).all(), size
