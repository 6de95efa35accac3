"""The vectorised kernels against plain per-cell definitions, on random small grids."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from slopemap.core import ops, stages


def _line_pair(valid, r, c, max_cells, axis):
    """Nearest valid cells before and after (r, c) along ``axis`` within ``max_cells``: (d_before, d_after) or None."""
    rows, cols = valid.shape
    found = []
    for step in (-1, 1):
        for d in range(1, max_cells + 1):
            rr, cc = (r, c + step * d) if axis == 1 else (r + step * d, c)
            if not (0 <= rr < rows and 0 <= cc < cols):
                break
            if valid[rr, cc]:
                found.append(d)
                break
        else:
            return None
        if len(found) < (1 if step == -1 else 2):
            return None
    return tuple(found)


def reference_fill(values, valid, max_cells, passes):
    """The paper's line fill written out cell by cell (the definition ``fill_holes`` implements)."""
    values = values.astype(np.float64).copy()
    valid = valid.copy()
    rows, cols = valid.shape
    for _ in range(passes):
        new_values, new_valid = values.copy(), valid.copy()
        for r in range(rows):
            for c in range(cols):
                if valid[r, c]:
                    continue
                num = den = 0.0
                for axis in (1, 0):
                    pair = _line_pair(valid, r, c, max_cells, axis)
                    if pair is None:
                        continue
                    db, da = pair
                    if axis == 1:
                        vb, va = values[r, c - db], values[r, c + da]
                    else:
                        vb, va = values[r - db, c], values[r + da, c]
                    span = db + da
                    num += (vb + (va - vb) * db / span) / span
                    den += 1.0 / span
                if den > 0:
                    new_values[r, c], new_valid[r, c] = num / den, True
        values, valid = new_values, new_valid
    return values, valid


@settings(max_examples=200, deadline=None)
@given(shape=st.tuples(st.integers(1, 14), st.integers(1, 14)), data=st.data(),
       max_cells=st.integers(0, 6), passes=st.integers(0, 3))
def test_fill_holes_matches_the_cell_by_cell_definition(shape, data, max_cells, passes):
    valid = data.draw(hnp.arrays(bool, shape))
    values = data.draw(hnp.arrays(np.float32, shape, elements=st.floats(-100, 100, width=32)))
    values[~valid] = np.nan  # never read
    out, out_valid = stages.fill_holes(np.stack([values, -2 * values]), valid, max_cells=max_cells, passes=passes)
    want, want_valid = reference_fill(values, valid, max_cells, passes)
    np.testing.assert_array_equal(out_valid, want_valid)
    np.testing.assert_allclose(out[0][want_valid], want[want_valid], rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(out[1][want_valid], -2 * want[want_valid], rtol=1e-4, atol=2e-3)
    np.testing.assert_array_equal(out[0][valid], values[valid])  # observed cells bit-exact


@settings(max_examples=50, deadline=None)
@given(shape=st.tuples(st.integers(1, 40), st.integers(1, 40)), offset=st.integers(0, 7), data=st.data())
def test_elementwise_kernels_equal_numpy_wherever_the_array_sits_in_memory(shape, offset, data):
    floats = st.floats(-1e3, 1e3, width=32) | st.just(np.float32("nan"))
    a = data.draw(hnp.arrays(np.float32, shape, elements=floats))
    b = data.draw(hnp.arrays(np.float32, shape, elements=floats))
    mask = data.draw(hnp.arrays(bool, shape))
    n = a.size
    # The same values at another alignment: OpenCV's vector loops start on aligned addresses.
    buf = np.empty(n + 8, np.float32)
    shifted = buf[offset:offset + n].reshape(shape)
    shifted[...] = a
    want = np.sqrt(a * a + b * b)
    for x in (a, shifted):
        np.testing.assert_array_equal(ops.hypot(x, b), want)
        np.testing.assert_array_equal(ops.select(mask, x, b), np.where(mask, a, b))
        np.testing.assert_array_equal(ops.lerp(x, b, b), a + b * (b - a))
        out = b.copy()
        ops.put(mask, x, out)
        np.testing.assert_array_equal(out, np.where(mask, a, b))
    s, d = stages.slope_and_direction(a, b)
    np.testing.assert_array_equal(s, np.arctan(want))
    np.testing.assert_array_equal(d, np.arctan2(b, a))


@settings(max_examples=50, deadline=None)
@given(angles=hnp.arrays(np.float64, st.integers(1, 50), elements=st.floats(-30.0, 30.0)))
def test_wrap_angle_lands_in_the_half_open_turn_and_keeps_the_direction(angles):
    from slopemap.core.fusion import wrap_angle

    for dtype, tol in ((np.float64, 1e-9), (np.float32, 1e-5)):
        w = wrap_angle(angles.astype(dtype))
        assert w.dtype == dtype and w.shape == angles.shape
        assert ((w > -np.pi) & (w <= np.float32(np.pi) if dtype == np.float32 else w <= np.pi)).all()
        np.testing.assert_allclose(np.cos(w), np.cos(angles), atol=tol * 10)
        np.testing.assert_allclose(np.sin(w), np.sin(angles), atol=tol * 10)
