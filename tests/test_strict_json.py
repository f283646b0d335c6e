"""Every JSON toc writes parses with a strict parser: a non-finite number (a candidate's
terminal miss when it was not replayed, a spread that was not computed) is null, never
the bare word NaN or Infinity that JSON does not have."""

import json
import math
import subprocess
import sys

import h5py
import numpy as np
import pytest
from inproc import toc
from conftest import PROBLEMS

from toc_cli.jsonout import dumps, strict


def _reject(word):
    raise ValueError(f"not JSON: {word}")


def strict_loads(text):
    """json.loads that refuses NaN, Infinity and -Infinity (as JSON.parse does)."""
    return json.loads(text, parse_constant=_reject)


def _toc(*args, timeout=300):
    return toc(*args, timeout=timeout)


def test_strict_replaces_every_non_finite_float_by_null():
    obj = {"a": float("nan"), "b": [1.5, float("inf"), -float("inf")], "c": (np.float64("nan"), np.int64(3)),
           "d": np.array([1.0, np.nan]), "e": {"f": np.bool_(True), "g": "NaN"}, "h": None}
    assert strict(obj) == {"a": None, "b": [1.5, None, None], "c": [None, 3], "d": [1.0, None],
                           "e": {"f": True, "g": "NaN"}, "h": None}
    text = dumps(obj)
    assert strict_loads(text)["b"] == [1.5, None, None]
    json.dumps(strict(obj), allow_nan=False)           # nothing non-finite is left


@pytest.fixture(scope="module")
def robot_arm_batch(tmp_path_factory):
    """The robot arm solved by toc batch: its candidates include one whose terminal miss is
    not a number (the direct candidate, not replayed: same structure as the answer)."""
    out = tmp_path_factory.mktemp("batch")
    r = _toc("batch", PROBLEMS / "robot_arm.yaml", "-o", out, "--workers", "1")
    assert r.returncode == 0, r.stderr
    return out


def test_solve_json_is_strict(tmp_path):
    r = _toc("solve", PROBLEMS / "robot_arm.yaml", "--json", "-o", tmp_path / "ra.h5")
    assert r.returncode == 0, r.stderr
    s = strict_loads(r.stdout)
    # the value that was NaN: a candidate row without a replay
    assert any(c["terminal_miss"] is None for c in s["candidates"])
    assert all(c["terminal_miss"] is None or math.isfinite(c["terminal_miss"]) for c in s["candidates"])
    with h5py.File(tmp_path / "ra.h5", "r") as h5:
        for key in ("summary", "settings"):
            strict_loads(h5.attrs[key])


def test_batch_summary_json_and_stored_summaries_are_strict(robot_arm_batch):
    doc = strict_loads((robot_arm_batch / "summary.json").read_text())
    assert doc["problems"][0]["status"] == "converged"
    with h5py.File(robot_arm_batch / "robot_arm.h5", "r") as h5:
        strict_loads(h5.attrs["summary"])


def test_compare_json_is_strict(robot_arm_batch):
    r = _toc("compare", PROBLEMS / "robot_arm.yaml", "--results", robot_arm_batch)
    assert r.returncode == 0, r.stderr
    doc = strict_loads((robot_arm_batch / "compare.json").read_text())
    assert doc["rows"]
