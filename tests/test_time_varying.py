"""`t` in the dynamics: the clock state t' = 1 that makes the problem autonomous."""

import math

import pytest
from inproc import toc

from toc_cli.model.problem import problem_from_text
from toc_cli.solve.pipeline import solve_problem

DRIFT = """name: drift
states: [x]
controls: [u]
constants: {a: 0.5}
dynamics:
  x: u + a*t
bounds: {u: [-1, 1]}
initial: {x: -3}
final: {x: 0}
solver: {tf0: 4}
"""


def test_t_in_the_dynamics_adds_a_free_clock_state():
    p = problem_from_text(DRIFT)
    assert p.time_varying and p.states == ("x", "t") and p.initial == (-3.0, 0.0) and p.final == (0.0, None)
    assert str(p.dynamics[1]) == "1"


def test_without_t_no_clock():
    p = problem_from_text(DRIFT.replace("u + a*t", "u + a"))
    assert not p.time_varying and p.states == ("x",)


def test_a_state_named_t_is_that_state():
    text = DRIFT.replace("states: [x]", "states: [x, t]").replace("x: u + a*t", "x: u + a*t\n  t: u")
    p = problem_from_text(text.replace("{x: -3}", "{x: -3, t: 1}"))
    assert not p.time_varying and p.states == ("x", "t") and p.initial == (-3.0, 1.0)


def test_a_given_linear_model_gets_the_clock_row():
    p = problem_from_text(DRIFT + "linear_model: {A: [[0]], B: [[1]]}\n")
    A, B = p.linear_model
    assert A.shape == (2, 2) and B.shape == (2, 1) and A.sum() == 0 and B[0, 0] == 1 and B[1, 0] == 0


def test_drift_that_grows_with_time_closed_form():
    """x' = u + a t, |u| <= 1, from -L to 0: u = 1 throughout, -L + tf + a tf²/2 = 0."""
    for a, L in ((0.5, 3.0), (2.0, 1.0)):
        out = solve_problem(problem_from_text(DRIFT.replace("a: 0.5", f"a: {a}").replace("x: -3", f"x: {-L}")))
        tf = (-1 + math.sqrt(1 + 2 * a * L)) / a
        assert str(out.status) == "converged", out.message
        assert out.final.tf == pytest.approx(tf, rel=1e-9)


def test_check_says_the_hamiltonian_is_not_constant(tmp_path):
    f = tmp_path / "drift.yaml"
    f.write_text(DRIFT)
    r = toc("check", f, "--no-singular")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "t appears in the dynamics" in text and "H(tf) = 0 the transversality condition" in text


def test_unknown_names_still_refused_and_t_is_listed(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text(DRIFT.replace("u + a*t", "u + b*t"))
    r = toc("solve", f, "-o", tmp_path / "x.h5")
    assert r.returncode == 2 and "dynamics.x" in r.stderr and "unknown name 'b'" in r.stderr
    assert "time: t" in r.stderr
