"""Strict JSON for everything toc writes (``--json``, ``summary.json``, ``compare.json``,
the JSON attributes of the HDF5 files, the benchmark's files).

JSON has no NaN or infinity: Python's ``json`` writes them as the bare words
``NaN`` and ``Infinity``, which strict parsers (JavaScript's ``JSON.parse``, jq,
Python's own with ``parse_constant`` raising) reject.  Every non-finite float is
written as ``null`` instead, and the encoder refuses any that slips through
(``allow_nan=False``).
"""

from __future__ import annotations

import json
import math

import numpy as np


def strict(obj):
    """``obj`` with every non-finite float (NaN, ±inf) replaced by None, recursively
    through dicts, lists and tuples; numpy scalars and arrays become Python values."""
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def dumps(obj, **kw) -> str:
    """``json.dumps`` of :func:`strict` (obj): non-finite floats as null, never NaN."""
    return json.dumps(strict(obj), allow_nan=False, **kw)
