"""Interior arcs (toc_cli.model.interior, toc_cli.check.interior): the law against brute-force
minimization of H, its derivatives against finite differences, the check refuting a wrong
costate, and the solves of the interior-arc problems against independent answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from toc_cli.model.interior import _horner, _stationary, _wrapped, interior_law, interior_laws
from toc_cli.model.problem import build_problem, load_problem

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def _problem(dynamics: dict, bounds: dict, states=("x", "y", "v")):
    return build_problem({"name": "t", "states": list(states), "controls": list(bounds),
                          "dynamics": dynamics, "bounds": bounds,
                          "initial": {s: 0.1 for s in states}, "final": {states[0]: 1.0}, "solver": {"tf0": 3}})


def _brute(law, x, p, others=()):
    """The minimum of H over the bounds by brute force: a grid, then a bounded search between
    the best point's neighbours (independent of the law's closed form)."""
    from scipy.optimize import minimize_scalar

    grid = np.linspace(*law.bounds, 2001)
    h = np.array([law.H(x, p, g, others) for g in grid])
    k = int(np.argmin(h))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(lambda v: law.H(x, p, v, others), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12})
    return (res.x, float(res.fun)) if res.fun < h[k] else (grid[k], float(h[k]))


@pytest.mark.parametrize("name, kind, angle", [("brachistochrone", "trig", True), ("zermelo", "trig", True),
                                               ("particle_steering", "trig", False)])
def test_the_laws_of_the_problem_files(name, kind, angle):
    p = load_problem(PROBLEMS / f"{name}.yaml")
    laws = interior_laws(p)
    assert list(laws) == [0]
    assert (laws[0].kind, laws[0].angle) == (kind, angle)


@pytest.mark.parametrize("seed", range(6))
def test_trig_law_is_the_minimizer_of_H(seed):
    """The atan2 law against a fine grid over the bounds, for an angle and for a control whose
    bounds cut the circle (the minimum may then be at a bound)."""
    rng = np.random.default_rng(seed)
    for bounds in ([-math.pi, math.pi], [-math.pi / 2, math.pi / 2], [0.0, 1.0]):
        p = _problem({"x": "v*sin(th)", "y": "-v*cos(th)", "v": "9.8*cos(th)"}, {"th": bounds})
        law = interior_law(p, 0)
        x, q = rng.normal(size=3), rng.normal(size=3)
        u = law.law_fn(x, q)
        g, hmin = _brute(law, x, q)
        assert bounds[0] - 1e-12 <= u <= bounds[1] + 1e-12
        assert law.H(x, q, u) <= hmin + 1e-9, (bounds, u, g)


@pytest.mark.parametrize("seed", range(4))
def test_polynomial_law_is_the_minimizer_of_H(seed):
    """H cubic in u (a cubic control effectiveness, as in the F-8's model): the roots of ∂H/∂u."""
    rng = np.random.default_rng(seed)
    p = _problem({"x": "v + 0.6*u**3 - 0.2*u", "y": "u**2 - x", "v": "-x + u"}, {"u": [-0.5, 0.8]})
    law = interior_law(p, 0)
    assert law.kind == "polynomial"
    x, q = rng.normal(size=3), rng.normal(size=3)
    u = law.law_fn(x, q)
    _, hmin = _brute(law, x, q)
    assert law.H(x, q, u) <= hmin + 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_a_quartic_law_is_the_minimizer_of_H(seed):
    """A derivative of degree 3 takes numpy's companion-matrix roots (past the closed form)."""
    rng = np.random.default_rng(seed)
    p = _problem({"x": "v + u**4 - 0.3*u**2", "y": "u**3 - x", "v": "-x + u"}, {"u": [-0.9, 0.7]})
    law = interior_law(p, 0)
    x, q = rng.normal(size=3), rng.normal(size=3)
    _, hmin = _brute(law, x, q)
    assert law.H(x, q, law.law_fn(x, q)) <= hmin + 1e-9


def _numpy_stationary(c):
    d = np.polyder(np.asarray(c, float))
    roots = np.roots(d) if np.any(d != 0) else np.zeros(0)
    return sorted(float(r.real) for r in roots if abs(r.imag) < 1e-12)


@pytest.mark.parametrize("c", [
    [2.0, -3.0, 0.5, 1.0],                # two real stationary points
    [1.0, 0.0, 1.0, 0.0],                 # none (u**3 + u)
    [0.313, 0.159, 0.0269, 0.0],          # nearly a double root (b² − 3ac ≈ 1e-4 of b²)
    [1.0, -3e-9, 3e-18, 0.0],             # the same near zero
    [1e-3, 1e8, -1.0, 0.0],               # widely spread roots (the cancellation-free formula)
    [0.0, 2.0, -1.0, 4.0],                # a leading zero: a quadratic
    [0.0, 0.0, 3.0, 1.0],                 # affine: no stationary point
    [5.0, 1.0],                           # linear
    [1.0, -2.0, 0.3, 0.4, -0.1],          # quartic: numpy's roots
])
def test_stationary_points_match_numpy_roots(c):
    got, want = sorted(_stationary(list(c))), _numpy_stationary(c)
    assert len(got) == len(want), (got, want)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12 * max(1.0, *np.abs(want)) if want else 0.0)
    v = 0.37
    assert _horner(list(c), v) == pytest.approx(float(np.polyval(c, v)), rel=1e-14)


def test_derivatives_against_finite_differences():
    p = load_problem(PROBLEMS / "brachistochrone.yaml")
    law = interior_law(p, 0)
    x, q, u, h = np.array([1.0, 7.0, 3.0]), np.array([0.2, -0.4, 0.1]), 0.7, 1e-5
    d1, d2 = law.derivatives(x, q, u)
    fd1 = (law.H(x, q, u + h) - law.H(x, q, u - h)) / (2 * h)
    fd2 = (law.H(x, q, u + h) - 2 * law.H(x, q, u) + law.H(x, q, u - h)) / h**2
    assert d1 == pytest.approx(fd1, rel=1e-8)
    assert d2 == pytest.approx(fd2, rel=1e-4)
    assert abs(law.derivatives(x, q, law.law_fn(x, q))[0]) < 1e-12      # stationary at the law


def test_affine_controls_have_no_interior_law():
    p = _problem({"x": "v", "y": "x", "v": "u"}, {"u": [-1, 1]})
    assert interior_law(p, 0) is None and interior_laws(p) == {}


def test_wrapping_of_angles():
    assert _wrapped(3.5, -math.pi, math.pi) == pytest.approx(3.5 - 2 * math.pi)
    assert _wrapped(-0.2, 0.0, 1.0) == -0.2                # outside a range that cuts the circle: as is
    assert _wrapped(0.5 - 2 * math.pi, 0.0, 1.0) == pytest.approx(0.5)


def test_the_check_refutes_a_costate_off_the_law():
    """The interior check on the Zermelo answer holds; with its costate turned by 0.1 rad,
    ∂H/∂u ≠ 0 along the arc and the check says so."""
    from toc_cli.check.interior import interior_conditions
    from toc_cli.model.flow import Flow
    from toc_cli.model.structure import BangBang
    from toc_cli.settings import DEFAULT

    p = load_problem(PROBLEMS / "zermelo.yaml")
    laws, flow = interior_laws(p), Flow(p)
    st = BangBang(values=[np.array([np.nan])], switches=[np.zeros(0)], tf=5.0)
    t = np.linspace(0, 5.0, 201)
    x = np.vstack([np.linspace(3.5, 0, t.size), np.linspace(-1.8, 0, t.size)])
    q = np.vstack([np.full(t.size, 0.5), np.linspace(-1.8, 0.8, t.size)])
    U = np.array([[laws[0].law_fn(x[:, k], q[:, k]) for k in range(t.size)]])
    ok = interior_conditions(p, flow, st, (t, x, q, U), laws, DEFAULT.verify)
    assert ok.interior_gradient < 1e-12 and ok.legendre_clebsch > 0
    R = np.array([[math.cos(0.1), -math.sin(0.1)], [math.sin(0.1), math.cos(0.1)]])
    bad = interior_conditions(p, flow, st, (t, x, R @ q, U), laws, DEFAULT.verify)
    assert not bad.consistent and any("∂H/∂u" in f for f in bad.failures)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["brachistochrone", "zermelo", "particle_steering", "orbit_raising"])
def test_interior_answer_is_replayed_and_checked(name, tmp_path):
    """converged, replayed to 1e-8, ∂H/∂u and the H spread below 1e-8, and ``toc verify``
    of the stored (unwrapped) control agrees."""
    import json
    import subprocess
    import sys

    out = tmp_path / "r.h5"
    r = subprocess.run([sys.executable, "-m", "toc_cli", "solve", str(PROBLEMS / f"{name}.yaml"), "-o", str(out),
                        "--json"], capture_output=True, text=True, timeout=300)
    s = json.loads(r.stdout)
    assert s["status"] == "converged", s["message"]
    assert s["terminal_miss"] < 1e-8 and s["interior_gradient"] < 1e-8 and s["hamiltonian_spread"] < 1e-8
    assert s["arc_kinds"][next(iter(s["arc_kinds"]))] == ["interior"]
    v = subprocess.run([sys.executable, "-m", "toc_cli", "verify", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert v.returncode == 0, v.stdout + v.stderr


@pytest.mark.slow
def test_an_interior_control_near_its_bound_is_not_read_as_a_bang_arc():
    """Particle steering to y = 8, ẋ = 20: the linear tangent law comes within 8% of ±π/2
    without reaching it.  Read with the 5% bang band, its ends became bang arcs and the
    shooting failed ('failed'); the answer is the independent shooting's."""
    from analytic import steering_optimum
    from toc_cli.solve.pipeline import solve_problem

    tf, _ = steering_optimum(target=(8.0, 20.0, 0.0))
    out = solve_problem(load_problem(PROBLEMS / "particle_steering.yaml", ["final.y=8", "final.vx=20"]))
    assert str(out.status) == "converged", out.message
    assert out.final.tf == pytest.approx(tf, rel=1e-9)


@pytest.mark.slow
def test_a_saturating_interior_control_has_bound_arcs():
    """|u| <= 0.9 cuts the linear tangent law: the answer rides the bounds at both ends, with
    junctions where ∂H/∂u = 0 at the bound, and cannot be faster than the unbounded 0.5546."""
    from toc_cli.solve.pipeline import solve_problem

    out = solve_problem(load_problem(PROBLEMS / "particle_steering.yaml", ["bounds.u=[-0.9, 0.9]"]))
    assert str(out.status) == "converged", out.message
    assert out.final.answer.arc_kinds(out.problem) == [["upper", "interior", "lower"]]
    assert out.final.tf > 0.5545708783346032 and out.final.replay.terminal_miss < 1e-8
    assert out.final.necessary.interior_gradient < 1e-8


@pytest.mark.slow
def test_a_candidate_that_reached_the_target_is_never_dropped(monkeypatch):
    """With the necessary-conditions check forced to refute every interior answer, the
    brachistochrone's finished control still replays to the target: the answer is that
    control, ``unverified`` and named by its source, never ``failed`` (the loop has no
    solution on this problem)."""
    from dataclasses import replace

    import toc_cli.finish.singular_finish as sf
    from toc_cli.solve.pipeline import solve_problem

    real = sf.check_singular

    def refuting(*args, **kw):
        return replace(real(*args, **kw), consistent=False, failures=("refuted by the test",))
    monkeypatch.setattr(sf, "check_singular", refuting)
    out = solve_problem(load_problem(PROBLEMS / "brachistochrone.yaml"))
    assert str(out.status) == "unverified", (out.status, out.message)
    assert out.final.source.startswith("direct")
    assert out.final.replay.terminal_miss < 1e-8
    assert out.final.tf == pytest.approx(1.8016031224530815, rel=1e-9)
