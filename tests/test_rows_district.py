"""District rows (corral.cspace.rows.district_rows): the rows [G, 0, 0] <= e of a convex
district, memoised, read-only, the same bits as halfplanes stacked with zeros."""

from __future__ import annotations

import numpy as np
import pytest

from corral.cspace import rows
from corral.cspace.rows import clear_row_cache, district_rows
from corral.geometry.polygon import halfplanes


@pytest.mark.parametrize("V", [
    [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]],
    [[-3.0, -0.0], [2.0, -0.0], [2.0, 1.0], [-3.0, 1.0]],
    [[1e5, 2e5], [1e5 + 0.5, 2e5], [1e5 + 0.7, 2e5 + 0.3], [1e5 + 0.1, 2e5 + 0.6]],
    [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]],
])
def test_district_rows_are_halfplanes_with_zero_shape_columns(V):
    clear_row_cache()
    A, e = district_rows(np.array(V))
    G, e0 = halfplanes(np.array(V))
    ref = np.column_stack([G, np.zeros((len(G), 2))])
    assert A.shape == ref.shape and A.tobytes() == ref.tobytes()
    assert e.shape == e0.shape and e.tobytes() == e0.tobytes()
    for a in (A, e):
        assert a.dtype == np.float64 and a.flags.c_contiguous
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
    # memoised on the values: another array of the same values, the same arrays
    again = district_rows(np.array(V, dtype=float).copy())
    assert again[0] is A and again[1] is e
    clear_row_cache()
    assert not rows._DISTRICT_CACHE
    assert district_rows(np.array(V))[0] is not A
