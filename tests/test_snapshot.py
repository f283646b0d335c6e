"""The parse snapshot (toc_cli.model.problem.Deferred) and a cached solve without sympy."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toc_cli import cache
from toc_cli.model.interior import angle_controls
from toc_cli.model.pmp import is_affine_in_u, sign_arguments
from toc_cli.model.problem import Deferred, DeferredConstraint, _snapshot_entry, load_problem, problem_from_text, read_problem_text

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "problems").glob("*.yaml"))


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
    assert isinstance(again.dynamics, Deferred) and not isinstance(first.dynamics, Deferred)
    for f in dataclasses.fields(parsed):
        if f.name in ("dynamics", "definitions", "path_constraints", "final_constraints"):
            continue
        assert _same(getattr(again, f.name), getattr(parsed, f.name)), f.name
    for part in ("path_constraints", "final_constraints"):
        read, full = getattr(again, part), getattr(parsed, part)
        assert len(read) == len(full)
        for a, b in zip(read, full):
            assert isinstance(a, DeferredConstraint)
            assert (a.key, a.text, a.equality, a.scale, a.names, a.sig) == (b.key, b.text, b.equality, b.scale,
                                                                           b.names, b.sig)
            assert a.g == b.g                                  # parsed when read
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
    env = {**os.environ, "TOC_CACHE_DIR": str(cold)}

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


@pytest.mark.parametrize("dynamics,states,controls,i", [
    ({"x": "cos(theta) + y", "y": "sin(theta)", "theta": "u"}, ["x", "y", "theta"], ["u"], 0),
    ({"x1": "u1 + u2*x2", "x2": "x1**2/2 + x2"}, ["x1", "x2"], ["u1", "u2"], 0),
])
def test_a_singular_law_read_without_sympy_evaluates_as_the_derived_one(cold, dynamics, states, controls, i):
    """The law, its derivatives and Kelley's GLC from the cache's texts (compiled from them)
    equal the derived law's functions at one point and on arrays of points."""
    from toc_cli.model import singular
    from toc_cli.model.problem import build_problem

    pr = build_problem({"name": "t", "states": states, "controls": controls, "dynamics": dynamics,
                        "bounds": {c: [-1, 1] for c in controls}, "initial": {s: 0.1 for s in states},
                        "final": {s: 1 for s in states}, "solver": {"tf0": 5}})
    derived = singular.singular_law(pr, i, seconds=60)          # writes the entry
    stored = singular._stored_law(pr, i)
    assert isinstance(stored.law, singular._StoredExpr) and str(stored.law) == str(derived.law)
    for f in singular._PLAIN_FIELDS:
        assert getattr(stored, f) == getattr(derived, f), f
    assert [str(o) for o in stored.others] == [str(o) for o in derived.others]
    rng = np.random.default_rng(3)
    n, k = len(states), len(derived.others)
    X, P, W = rng.uniform(-1, 1, (n, 7)), rng.uniform(0.5, 1.5, (n, 7)), rng.uniform(-1, 1, (k, 7))
    for name in ("law_fn", "derivatives_fn", "glc_fn"):
        a, b = getattr(derived, name), getattr(stored, name)
        np.testing.assert_allclose(b(X, P, W), a(X, P, W), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(b(X[:, 0], P[:, 0], W[:, 0]), a(X[:, 0], P[:, 0], W[:, 0]), rtol=1e-13,
                                   atol=1e-14)
    singular._LAWS.clear()
    assert isinstance(singular.cached_law(pr, i).law, singular._StoredExpr)


@pytest.mark.parametrize("name", ["dubins_car", "zermelo", "double_spring_mass", "double_integrator_speed_limit",
                                  "thrust_norm", "orbit_raising_circular"])
def test_a_cached_solve_with_laws_or_friction_imports_no_sympy(cold, name):
    """The Dubins car's straight segment is a singular arc (u = 0), Zermelo's heading an
    interior law, the spring-mass system has sign() friction (and its eq. 32 comparison),
    the speed limit a boundary arc, the thrust's norm bound a polar form, the circular orbit
    terminal constraints: their laws, sign arguments, smoothed model and constraint
    functions come from the cache on the second solve, which imports no sympy and gives the
    same answer.  Nor does it import importlib.metadata (the cache key's sympy version is
    read from the installed package's name) or yaml (the snapshot is keyed on the file's
    text, which is not parsed again).  The third solve runs the direct candidate's job in
    the same process (no fork): what its child does (the comparison, the evaluation)
    imports no sympy either."""
    path = str(ROOT / "problems" / f"{name}.yaml")
    env = {**os.environ, "TOC_CACHE_DIR": str(cold)}
    code = ("import json, sys; from toc_cli.scipy_import import install; install(); "    # as `toc` does
            "from toc_cli.model.problem import load_problem; "
            "from toc_cli.solve import pipeline; from toc_cli import background; "
            "one = sys.argv[2] == 'one'; "
            "background.forks = pipeline.forks = (lambda: False) if one else background.forks; "
            "o = pipeline.solve_problem(load_problem(sys.argv[1], snapshot=True)); "
            "print(json.dumps({'tf': o.tf, 'status': o.status.value, 'sympy': 'sympy' in sys.modules, "
            "'unused': [m for m in ('importlib.metadata', 'yaml') if m in sys.modules]}))")
    got = []
    for how in ("fork", "fork", "one"):
        r = subprocess.run([sys.executable, "-c", code, path, how], capture_output=True, text=True, env=env,
                           cwd=ROOT, timeout=300)
        assert r.returncode == 0, r.stderr
        got.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert got[0]["sympy"] and not got[1]["sympy"] and got[1]["unused"] == []
    assert got[1]["status"] == "converged" and got[1]["tf"] == got[0]["tf"]
    assert not got[2]["sympy"] and got[2]["status"] == "converged"


def test_a_snapshot_problem_crosses_a_process_boundary_as_the_parsed_one(cold):
    import pickle

    path = ROOT / "problems" / "double_spring_mass.yaml"
    load_problem(path, snapshot=True)
    p = load_problem(path, snapshot=True)
    q = pickle.loads(pickle.dumps(p))
    parsed = problem_from_text(read_problem_text(path), path=str(path))
    assert isinstance(p.dynamics, Deferred) and q.dynamics == parsed.dynamics
    assert q.cache_key == parsed.cache_key and q.uses_sign


def test_a_snapshot_constraint_crosses_a_process_boundary_as_the_parsed_one(cold):
    import pickle

    path = ROOT / "problems" / "keep_out.yaml"
    load_problem(path, snapshot=True)
    p = load_problem(path, snapshot=True)
    assert p.path_constraints and all(isinstance(c, DeferredConstraint) for c in p.path_constraints)
    q = pickle.loads(pickle.dumps(p))
    parsed = problem_from_text(read_problem_text(path), path=str(path))
    assert q.path_constraints == parsed.path_constraints and q.final_constraints == parsed.final_constraints


def test_a_sensitivity_function_the_cache_lacks_is_made_without_sympy(cold):
    """A cached solve that finishes a structure with a number of switches no earlier solve
    needed: Flow.sens_rhs for that nz is generated from the cached f and f_x (no sympy
    import) and equals [f; f_x S] computed from them, at random points."""
    path = str(ROOT / "problems" / "f8_aircraft.yaml")
    env = {**os.environ, "TOC_CACHE_DIR": str(cold)}
    code = ("import json, sys; import numpy as np; "
            "from toc_cli.model.problem import load_problem; from toc_cli.model.flow import Flow; "
            "p = load_problem(sys.argv[1], snapshot=True); fl = Flow(p); n, m = p.n, p.m; "
            "rng = np.random.default_rng(1); err = 0.0\n"
            "for nz in ((7, 11) if sys.argv[2] == 'check' else ()):\n"
            "    fn = fl.sens_rhs(nz)\n"
            "    for _ in range(5):\n"
            "        x, S, u = rng.uniform(-1, 1, n), rng.uniform(-1, 1, (n, nz)), rng.uniform(-1, 1, m)\n"
            "        f, fx = fl.f_fx(x, u, [])\n"
            "        want = np.concatenate([f, (fx @ S).ravel()])\n"
            "        err = max(err, float(np.max(np.abs(fn(*x, *S.ravel(), *u) - want)) / np.max(np.abs(want))))\n"
            "print(json.dumps({'sympy': 'sympy' in sys.modules, 'err': err}))")
    for how in ("prime", "check"):      # the first run parses the file and caches its flow only
        r = subprocess.run([sys.executable, "-c", code, path, how], capture_output=True, text=True, env=env,
                           cwd=ROOT, timeout=300)
        assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert not got["sympy"] and got["err"] < 1e-14
