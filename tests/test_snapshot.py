"""The parse snapshot (toc_cli.model.problem.Deferred) and a cached solve without sympy."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toc_cli import cache
from toc_cli.model.interior import angle_controls
from toc_cli.model.pmp import is_affine_in_u, sign_arguments
from toc_cli.model.problem import Deferred, _snapshot_entry, load_problem, problem_from_text, read_problem_text

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "problems").glob("*.yaml"))


@pytest.fixture
def cold(tmp_path, monkeypatch):
    monkeypatch.setenv("TOC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("TOC_CACHE", raising=False)
    cache._memory.clear()
    yield tmp_path / "cache"
    cache._memory.clear()


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a, float), np.asarray(b, float))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("path", PROBLEMS, ids=lambda p: p.stem)
def test_a_problem_read_back_from_its_snapshot_is_the_parsed_one(cold, path):
    """Every field equals the full parse's; the deferred expressions, when read, are the
    parsed ones; the key and the recorded facts are what the expressions give."""
    first = load_problem(path, snapshot=True)
    again = load_problem(path, snapshot=True)
    parsed = problem_from_text(read_problem_text(path), path=str(path))
    if parsed.constrained or parsed.polar:
        assert not isinstance(again.dynamics, Deferred)        # not snapshotted
        return
    assert isinstance(again.dynamics, Deferred) and not isinstance(first.dynamics, Deferred)
    for f in dataclasses.fields(parsed):
        if f.name in ("dynamics", "definitions"):
            continue
        assert _same(getattr(again, f.name), getattr(parsed, f.name)), f.name
    assert again.cache_key == parsed.cache_key
    assert again.known("affine") == is_affine_in_u(parsed)
    assert again.known("sign_count") == len(sign_arguments(parsed))
    assert tuple(again.known("angle_controls")) == angle_controls(parsed)
    assert again.uses_sign == parsed.uses_sign
    assert len(again.dynamics) == len(parsed.dynamics) and tuple(again.dynamics) == parsed.dynamics
    assert tuple(again.definitions) == parsed.definitions


def test_overrides_are_part_of_the_snapshot_key(cold):
    path = ROOT / "problems" / "harmonic_oscillator.yaml"
    a = load_problem(path, ["initial.x1=2"], snapshot=True)
    b = load_problem(path, ["initial.x1=3"], snapshot=True)
    a2 = load_problem(path, ["initial.x1=2"], snapshot=True)
    assert a.initial[0] == 2 and b.initial[0] == 3 and a2.initial[0] == 2
    assert isinstance(a2.dynamics, Deferred) and not isinstance(b.dynamics, Deferred)


@pytest.mark.parametrize("damage", ["truncated", "checksum", "layout"])
def test_a_damaged_snapshot_is_parsed_again_and_rewritten(cold, damage):
    path = ROOT / "problems" / "robot_arm.yaml"
    load_problem(path, snapshot=True)
    entry_path, read, _ = _snapshot_entry(read_problem_text(path), [])
    text = entry_path.read_text()
    entry = json.loads(text)
    if damage == "truncated":
        entry_path.write_text(text[: len(text) // 3])
    elif damage == "checksum":
        entry["payload"]["initial"][0] += 1.0           # a changed number without its checksum
        entry_path.write_text(json.dumps(entry))
    else:                                               # a valid checksum over a foreign layout
        entry["payload"].pop("solver")
        entry["checksum"] = cache._checksum(json.dumps(entry["payload"], sort_keys=True), {}, "data")
        entry_path.write_text(json.dumps(entry))
    got = load_problem(path, snapshot=True)
    parsed = problem_from_text(read_problem_text(path), path=str(path))
    assert not isinstance(got.dynamics, Deferred) and got.initial == parsed.initial
    assert read() is not None and read()["initial"] == list(parsed.initial)   # rewritten
    assert isinstance(load_problem(path, snapshot=True).dynamics, Deferred)


_WARM = """
import json, sys
from toc_cli.commands import cli
from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import solve_problem
from toc_cli.candidates.direct import dynamics_function
p = load_problem(sys.argv[1], snapshot=True)
out = solve_problem(p)
f = dynamics_function(p, {})                       # the direct candidate's CasADi dynamics
print(json.dumps({"tf": out.tf, "status": out.status.value, "sympy": "sympy" in sys.modules,
                  "casadi_f": [float(v) for v in f([0.5, -0.25], [1.0]).full().ravel()]}))
"""


def test_a_cached_solve_imports_no_sympy(cold):
    """The second solve of a file reads its problem and every derivation from the cache:
    its process never imports sympy, and its answer is the first one's to the bit."""
    path = str(ROOT / "problems" / "harmonic_oscillator.yaml")
    env = {**__import__("os").environ, "TOC_CACHE_DIR": str(cold)}

    def run():
        r = subprocess.run([sys.executable, "-c", _WARM, path], capture_output=True, text=True, env=env,
                           cwd=ROOT, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    assert first["sympy"] and not second["sympy"]
    assert second["status"] == "converged" and second["tf"] == first["tf"]
    # x1' = x2, x2' = -x1 + u at (0.5, -0.25), u = 1
    assert second["casadi_f"] == first["casadi_f"] == [-0.25, 0.5]
