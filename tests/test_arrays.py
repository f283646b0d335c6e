"""toc_cli.arrays against numpy's own set routines."""

import numpy as np

from toc_cli.arrays import median, sorted_union


def test_sorted_union_is_numpys_union_of_floats_and_ints_with_repeats():
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = np.round(rng.uniform(0, 5, rng.integers(0, 40)), 1)       # repeats within and across
        b = np.round(rng.uniform(0, 5, rng.integers(0, 40)), 1)
        got = sorted_union(a, b)
        np.testing.assert_array_equal(got, np.union1d(a, b))
        assert got.dtype == np.union1d(a, b).dtype
        ints = rng.integers(0, 9, 20)
        np.testing.assert_array_equal(sorted_union(ints, ints[:5]), np.unique(ints))
    np.testing.assert_array_equal(sorted_union([0.0], [1.0, 0.5], [1.0]), [0.0, 0.5, 1.0])
    assert sorted_union([]).size == 0 and sorted_union([2.0]).tolist() == [2.0]


def test_median_is_numpys_median():
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 10, 11):
        a = rng.normal(size=n)
        assert median(a) == float(np.median(a))
    assert np.isnan(median([])) and np.isnan(median([1.0, np.nan, 2.0]))
