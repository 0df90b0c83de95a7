"""The histogram-threshold selection against a plain sort: the same indices, ties lowest index first."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lfnet.synthesis.threshold_select import select_above, select_largest

VALUES = st.sampled_from([0.0, 1.0, 2.5, -1.0, 2.0**-100, -(2.0**-100), 2.0**127, np.inf, -np.inf, np.nan]) | st.floats(
    -1e6, 1e6, width=32
)


def _reference(score, k, skip):
    N = score.shape[1]
    flat = score.reshape(-1)
    cand = np.array([i for i in range(flat.size) if i // N not in set(skip)], dtype=np.int64)
    if cand.size == 0:
        return cand, cand, flat[cand]
    vals = np.where(np.isnan(flat[cand]), -np.inf, flat[cand])
    order = cand[np.lexsort((cand, -vals))]  # descending value, then ascending index
    return np.sort(order[: min(k, cand.size)]), cand, vals


@settings(max_examples=200, deadline=None)
@given(
    score=st.integers(1, 4).flatmap(lambda v: arrays(np.float32, (v, 9), elements=VALUES)),
    k=st.integers(0, 40),
    data=st.data(),
)
def test_select_largest_equals_a_sort(score, k, data):
    skip = data.draw(st.lists(st.integers(0, score.shape[0] - 1), unique=True))
    want, cand, vals = _reference(score, k, skip)
    got = select_largest(score, k, skip)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(select_above(score, 1.0, skip), np.sort(cand[vals >= 1.0]))


def test_negative_zero_ties_with_zero():
    score = np.array([[-0.0, 0.0, -0.0]], np.float32)
    np.testing.assert_array_equal(select_largest(score, 2), [0, 1])


def test_many_ties_fill_in_index_order():
    score = np.zeros((3, 1000), np.float32)
    score[1, 500:] = 0.5
    got = select_largest(score, 700, skip_views=[2])
    # the 500 positive scores, then the first 200 zeros of view 0
    np.testing.assert_array_equal(got, np.concatenate([np.arange(200), 1000 + np.arange(500, 1000)]))
