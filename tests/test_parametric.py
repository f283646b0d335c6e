"""Constants kept symbolic in the derivation cache (toc_cli.model.problem.Parametric): one
entry serves every value of the constants, and the bound functions evaluate as the ones
derived from the numeric dynamics."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from toc_cli import cache
from toc_cli.model import pmp
from toc_cli.model.flow import Flow
from toc_cli.model.problem import PARAM_PREFIX, Problem, load_problem, problem_from_text, read_problem_text
from toc_cli.loop.prepare import dynamics_funcs

ROOT = Path(__file__).resolve().parents[1]
WITH_CONSTANTS = [p for p in sorted((ROOT / "problems").glob("*.yaml")) if "\nconstants:" in p.read_text()]

BASE = """
name: p
states: [x, v]
controls: [u]
constants: {{a: {a}, b: {b}}}
dynamics:
  x: v
  v: {v}
bounds: {{u: [-1, 1]}}
initial: {{x: 1, v: 0}}
final: {{x: 0, v: 0}}
solver: {{tf0: 5}}
"""


def _text(v: str, a=2.0, b=0.5) -> str:
    return BASE.format(v=v, a=a, b=b)


def _numeric(problem: Problem) -> Problem:
    """The same problem without its Parametric dynamics (every derivation on the numbers)."""
    from dataclasses import replace

    return replace(problem, parametric=None)


@pytest.mark.parametrize("path", WITH_CONSTANTS, ids=lambda p: p.stem)
def test_the_values_substituted_give_the_parsed_dynamics(path):
    p = load_problem(path)
    if p.constrained or p.polar:
        assert p.params is None
        return
    par = p.params
    assert par is not None and par.of == p.cache_key[0]
    syms = {s for e in par.dynamics for s in e.free_symbols if str(s).startswith(PARAM_PREFIX)}
    assert syms and {str(s) for s in syms} == set(par.values)
    back = tuple(e.xreplace({s: par.values[str(s)] for s in syms}) for e in par.dynamics)
    for e, num in zip(back, p.dynamics):
        assert sp.simplify(e - num) == 0


@pytest.mark.parametrize("v, why", [
    ("u + a*u**2 - b*x", None),                 # generic: kept symbolic
    ("u - b*sign(v - a)", "a constant inside sign()"),
])
def test_parametric_is_made_where_nothing_depends_on_the_values(v, why):
    p = problem_from_text(_text(v))
    assert (p.params is None) == (why is not None), why


def test_a_value_that_changes_the_structure_keeps_the_numeric_derivation():
    # a = 0 makes f affine in u (a u² term vanishes); b = 0 removes x from v'
    assert problem_from_text(_text("u + a*u**2 - b*x", a=0)).params is None
    assert problem_from_text(_text("u + a*u**2 - b*x", b=0)).params is None
    assert problem_from_text(_text("u - b*x + a", a=1.5)).params is not None
    # a = 0 removes the drag term but not v: the template's second derivative of v*|v| has a
    # DiracDelta the numeric dynamics do not
    assert problem_from_text(_text("u - b*v - a*v*abs(v)", a=0)).params is None
    assert problem_from_text(_text("u - b*v - a*v*abs(v)", a=0.3)).params is not None
    # a constant exponent of a state: d/dv v**a is a*v**a/v in sympy, 0/0 at v = 0
    assert problem_from_text(_text("u - b*x + v**a", a=2)).params is None
    assert problem_from_text(_text("u - b*x + v**a", a=1)).params is None


def test_a_constant_exponent_solves_as_the_number(cold, tmp_path):
    """x' = v**p with p = 1 is the double integrator (tf = 2 from x = -1 at rest): it must not
    be solved through the template, whose Jacobian is 0/0 at the initial v = 0."""
    text = _text("u", a=1).replace("  x: v\n", "  x: v**a\n").replace("initial: {x: 1, v: 0}",
                                                                       "initial: {x: -1, v: 0}")
    assert "v**a" in text and problem_from_text(text).params is None
    f = tmp_path / "p.yaml"
    f.write_text(text)
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(f), "--json", "--quiet",
                        "-o", str(tmp_path / "r.h5"), "--time-limit", "60"], capture_output=True, text=True,
                       cwd=ROOT, timeout=300, env={**__import__("os").environ, "TOC_CACHE_DIR": str(cold)})
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["status"] == "converged" and abs(got["tf"] - 2.0) < 1e-9


def test_a_value_that_makes_f_affine_in_one_control_keeps_the_numeric_derivation():
    # f stays nonlinear in u1 either way; a = 0 makes it affine in u2 (bang or singular arcs of
    # u2 instead of an interior law)
    text = _text("u1**2 + u2 + a*u2**2 - b*x").replace("controls: [u]", "controls: [u1, u2]").replace(
        "bounds: {u: [-1, 1]}", "bounds: {u1: [-1, 1], u2: [-1, 1]}")
    assert problem_from_text(text).params is not None
    assert problem_from_text(text.replace("a: 2.0", "a: 0")).params is None


def _points(problem: Problem, k: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.5, 1.5, (k, problem.n)), rng.uniform(-1, 1, (k, problem.m))


@pytest.mark.parametrize("name, sets", [
    ("robot_arm", [[], ["constants.L=5.5"], ["constants.L=6.25"]]),
    ("double_spring_mass", [[], ["constants.mu=0.4", "constants.k1=1.3"]]),
    ("f8_aircraft", [[], ["constants.c13=0.05"], ["initial.x1=0.3"]]),
])
def test_one_entry_serves_every_value_and_evaluates_as_the_numeric_derivation(cold, monkeypatch, name, sets):
    """The PMP system, the flow, the replay's f and the finite check of each variant: after the
    first variant nothing more is built, and every function equals the one derived from that
    variant's numeric dynamics and numeric B of eq. 18 (with the cache off for it).  The F-8 is
    not affine in u, so its control law uses the linear model's B, which follows x̄ = (x0+x_f)/2."""
    text = read_problem_text(ROOT / "problems" / f"{name}.yaml")
    built = None
    for overrides in sets:
        p = problem_from_text(text, overrides)
        assert p.params is not None
        sys_, flow, orig, dyn = pmp.derive(p), Flow(p), pmp.original_dynamics(p), dynamics_funcs(p)
        if built is None:
            built = cache.stats["built"]
        else:
            assert cache.stats["built"] == built, overrides
        q = _numeric(p)
        cache._memory.clear()
        with monkeypatch.context() as mp:
            mp.setenv("TOC_CACHE", "off")
            mp.setattr(pmp, "_symbolic_B", lambda problem, lm: (repr(np.asarray(lm[1]).tolist()), {}))
            sys_n, flow_n, orig_n, dyn_n = pmp.derive(q), Flow(q), pmp.original_dynamics(q), dynamics_funcs(q)
        cache._memory.clear()
        X, U = _points(p, 5)
        R = tuple(float(r) for r in p.solver.R)
        for x, u in zip(X, U):
            y = np.concatenate([x, np.linspace(-1, 1, p.n)])
            np.testing.assert_allclose(sys_.rhs(y[:, None], R), sys_n.rhs(y[:, None], R), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(sys_.jac(y[:, None], R), sys_n.jac(y[:, None], R), rtol=1e-13, atol=1e-13)
            s = np.sign(flow.g(x)) if flow.ns else ()
            np.testing.assert_allclose(flow.f(x, u, s), flow_n.f(x, u, s), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(flow.f_fx(x, u, s)[1], flow_n.f_fx(x, u, s)[1], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(orig(*x, *u), orig_n(*x, *u), rtol=1e-13, atol=1e-13)
            for f, g in zip(dyn, dyn_n):
                np.testing.assert_allclose(f(*x, *u), g(*x, *u), rtol=1e-13, atol=1e-13)


def test_the_smoothed_model_binds_its_steepness(cold):
    """eq. 32's model for two κ: one entry, and each flow is (2/π)·atan(κ v) of its own κ."""
    from toc_cli.finish.smoothed import eq32_problem

    p = problem_from_text(read_problem_text(ROOT / "problems" / "double_spring_mass.yaml"))
    x, u = np.array([0.3, -0.2, 0.01, -0.02]), np.array([0.5, -0.25])
    vals = []
    for i, kappa in enumerate(([30.0, 50.0], [80.0, 5.0])):
        f = Flow(eq32_problem(p, kappa)).f(x, u, ())
        if i == 0:
            built = cache.stats["built"]
        else:
            assert cache.stats["built"] == built
        c = p.constants
        fric = [2 / np.pi * np.arctan(k * v) for k, v in zip(kappa, x[2:])]
        v1 = (-c["k1"] * x[0] + c["k2"] * (x[1] - x[0]) - c["mu"] * fric[0] + u[0]) / c["m1"]
        v2 = (-c["k2"] * (x[1] - x[0]) - c["mu"] * fric[1] + u[1]) / c["m2"]
        np.testing.assert_allclose(f, [x[2], x[3], v1, v2], rtol=1e-14)
        vals.append(f)
    assert not np.allclose(vals[0], vals[1])


def test_a_set_of_a_constant_reuses_the_derivations_and_gives_the_cache_off_answer(cold, tmp_path):
    """``toc solve --set constants.L=…`` after a solve of the file: no new compiled entry (only
    data: the parse snapshot and the linear model at the new values), and the tf of a solve
    with the cache off."""
    path = str(ROOT / "problems" / "robot_arm.yaml")

    def solve(extra, env_extra=None):
        import os
        env = {**os.environ, "TOC_CACHE_DIR": str(cold), **(env_extra or {})}
        r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", path, "--json", "--quiet",
                            "-o", str(tmp_path / "r.h5"), *extra], capture_output=True, text=True, env=env,
                           cwd=ROOT, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    def compiled_entries():
        return {f.name for f in cold.glob("*.json") if "items" in json.loads(f.read_text())}

    solve([])
    before = compiled_entries()
    got = solve(["--set", "constants.L=5.5"])
    assert compiled_entries() == before
    # the reference: the file with 5.5 written in place of L (no constant: the numeric derivation)
    text = re.sub(r"\bL\b", "5.5", re.sub(r"constants:\n  L: 5\n", "", Path(path).read_text()))
    inline = tmp_path / "inline.yaml"
    inline.write_text(text)
    assert problem_from_text(text).params is None
    path = str(inline)
    ref = solve([], {"TOC_CACHE": "off"})
    assert got["status"] == ref["status"] == "converged"
    assert abs(got["tf"] - ref["tf"]) <= 1e-12 * ref["tf"]
