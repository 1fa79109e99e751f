"""The evidence's bit maps: what is computed at a few cells equals the whole-grid pass."""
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
