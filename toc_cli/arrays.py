"""Small array helpers shared across toc."""

from __future__ import annotations

import numpy as np


def sorted_union(*parts) -> np.ndarray:
    """The sorted distinct values of the concatenated ``parts`` (``np.union1d`` for any
    number of 1-d arrays, without NaNs).

    numpy >= 2.3's ``unique`` asks ``numpy.ma`` whether its argument is masked, and that
    first access imports ``numpy.ma`` (about 20 ms of a process that has no other use
    for it); time grids and row indices need only the sort."""
    x = np.sort(np.concatenate([np.asarray(p).ravel() for p in parts]))
    if x.size < 2:
        return x
    return x[np.concatenate(([True], x[1:] != x[:-1]))]


def median(values) -> float:
    """``np.median`` of a 1-d array (NaN where it holds a NaN or is empty), without the
    ``numpy.ma`` import that numpy's median makes on its first call (see :func:`sorted_union`)."""
    x = np.sort(np.asarray(values, float).ravel())
    if x.size == 0 or np.isnan(x[-1]):
        return float("nan")
    return float((x[(x.size - 1) // 2] + x[x.size // 2]) / 2)
