"""PMP derivation: hand-derived equations and finite-difference Jacobians."""

import numpy as np
import pytest
import sympy as sp

from toc_cli.model.pmp import derive, linearize
from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import sign_vplus, warm_start

SEEDS = ["harmonic_oscillator", "robot_arm", "double_spring_mass", "f8_aircraft", "f8_aircraft_garrard"]


def test_harmonic_oscillator_by_hand(problems_dir):
    """H = r u² + p1 x2 + p2 (−x1 + u); ṗ1 = p2, ṗ2 = −p1; u∞ = −p2/(2r)."""
    p = load_problem(problems_dir / "harmonic_oscillator.yaml")
    s = derive(p)
    x1, x2 = p.x_syms
    (u,) = p.u_syms
    p1, p2 = s.p
    (r,) = s.r
    assert sp.simplify(s.H_sym - (r * u**2 + p1 * x2 + p2 * (-x1 + u))) == 0
    assert sp.simplify(s.pdot_sym[0] - p2) == 0
    assert sp.simplify(s.pdot_sym[1] + p1) == 0
    assert sp.simplify(s.uinf_sym[0] + p2 / (2 * r)) == 0
    assert s.affine
    # numeric: saturation (eq. 19)
    y = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-1.0, 10.0]])
    u_num, free = s.control(y, [1.0])
    np.testing.assert_allclose(u_num[0], [0.5, -1.0])
    assert list(free[0]) == [True, False]


def test_robot_costate_matches_eq17(problems_dir):
    """Form (1): ṗ_ρ = −p·(∂B/∂ρ)u; the unbounded law uses B(x)."""
    p = load_problem(problems_dir / "robot_arm.yaml")
    s = derive(p)
    rho, th, ph, rd, thd, phd = p.x_syms
    u1, u2, u3 = p.u_syms
    P = s.p
    Iphi = ((5 - rho) ** 3 + rho**3) / 3
    Ith = Iphi * sp.sin(ph) ** 2
    f = [rd, thd, phd, u1 / 5, u2 / Ith, u3 / Iphi]
    H = sum(pi * fi for pi, fi in zip(P, f))
    for k, xk in enumerate(p.x_syms):
        assert sp.simplify(s.pdot_sym[k] + sp.diff(H, xk)) == 0
    assert sp.simplify(s.uinf_sym[1] + P[4] / Ith / (2 * s.r[1])) == 0


def test_f8_uses_linear_model_B(problems_dir):
    """F-8 is not affine in u: eq. 18 uses B of eq. 37 (§4.4)."""
    p = load_problem(problems_dir / "f8_aircraft.yaml")
    s = derive(p, linear_model=linearize(p))
    assert not s.affine
    P = s.p
    expected = -(-0.424 * P[0] - 20.895 * P[2]) / (2 * s.r[0])
    assert sp.simplify(s.uinf_sym[0] - expected) == 0


def test_auto_linear_model_spring_mass(problems_dir):
    """auto: Jacobian at the boundary midpoint with sign() of zero slope."""
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    A, B = linearize(p)
    m1, m2, k1, k2 = 1.1, 1.2, 0.95, 0.85
    A_ref = np.array([[0, 0, 1, 0], [0, 0, 0, 1],
                      [-(k1 + k2) / m1, k2 / m1, 0, 0], [k2 / m2, -k2 / m2, 0, 0]])
    np.testing.assert_allclose(A, A_ref, atol=1e-14)
    np.testing.assert_allclose(B, [[0, 0], [0, 0], [1 / m1, 0], [0, 1 / m2]], atol=1e-14)


@pytest.mark.parametrize("name", SEEDS)
def test_jacobian_matches_finite_differences(problems_dir, name):
    p = load_problem(problems_dir / f"{name}.yaml")
    ws, lm, _ = warm_start(p)
    s = derive(p, vplus=sign_vplus(p, ws), linear_model=lm)
    rng = np.random.default_rng(0)
    y = np.vstack([ws.x, ws.p])[:, ::20]
    y = y * (1 + 0.3 * rng.standard_normal(y.shape)) + 0.05 * rng.standard_normal(y.shape)
    R = np.array(p.solver.R) * rng.uniform(0.2, 2.0, p.m)
    for scale in (1.0, 30.0):          # unsaturated and saturated regimes
        ys = y.copy()
        ys[p.n:] *= scale
        fun, jac = s.bvp_functions(3.0, R)
        J = jac(None, ys)
        eps = 1e-6
        _, free0 = s.control(ys, R)
        for j in range(2 * p.n):
            d = np.zeros_like(ys)
            d[j] = eps * (1 + np.abs(ys[j]))
            _, fp = s.control(ys + d, R)
            _, fm = s.control(ys - d, R)
            ok = np.all(fp == free0, axis=0) & np.all(fm == free0, axis=0)   # no kink crossed
            fd = (fun(None, ys + d) - fun(None, ys - d)) / (2 * d[j])
            err = np.abs(J[:, j, ok] - fd[:, ok])
            tol = 1e-5 * (1 + np.abs(fd[:, ok]))
            assert np.all(err <= tol), (name, j, float(np.max(err - tol)))
        # both regimes were exercised
    _, free = s.control(y * np.r_[np.ones(p.n), 30 * np.ones(p.n)][:, None], R)
    assert not free.all()


def test_sign_smoothing_eq32(problems_dir):
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    v1 = p.x_syms[2]
    s = derive(p, vplus={v1: 2.0, p.x_syms[3]: 1.0})
    np.testing.assert_allclose(s.kappa, [200.0, 100.0])
    y = np.zeros((8, 1))
    y[2] = 0.01
    f = s.rhs(y, [1.0, 1.0])
    expected = (-(2 / np.pi) * np.arctan(200 * 0.01)) / 1.1
    np.testing.assert_allclose(f[2, 0], expected, rtol=1e-12)


def test_bvp_attempt_names_the_non_finite_equation():
    """A Newton iterate where log(x1 + 2) is undefined ends the attempt at once, and
    the message names the expression's state and the time (the BVP path of the
    report; the warm-start path is in tests/data/bad/nan_on_warm_start.yaml)."""
    from toc_cli.loop.fig1 import TPBVP
    from toc_cli.model.problem import build_problem

    p = build_problem({"name": "nan", "states": ["x1", "x2"], "controls": ["u"],
                       "dynamics": {"x1": "x2", "x2": "u + 0.1*log(x1 + 2)"}, "bounds": {"u": [-1, 1]},
                       "initial": {"x1": 0, "x2": 0}, "final": {"x1": 1, "x2": 0}, "solver": {"tf0": 5}})
    s = derive(p)
    eta = np.linspace(0.0, 1.0, 51)
    y = np.zeros((4, eta.size))
    y[0] = np.where(eta > 0.5, -2.5, 0.0)          # x1 < -2 on the second half: log of a negative
    sol, nodes, resid, msg = TPBVP(p).solve(s, 5.0, [1.0], (eta, y), (1e-3, 1000, None))
    assert sol is None
    assert msg.startswith("non-finite right-hand side of dynamics.x2 at t = ")
    t_bad = float(msg.split("at t = ")[1].split()[0])
    assert 2.5 <= t_bad <= 5.0 and "x1 = -2.5" in msg


def test_scalar_function_matches_numpy_and_gives_nan_on_domain_errors():
    """The integrators' scalar right-hand sides (math module) agree with numpy's lambdify;
    a function without a math counterpart falls back to numpy; sqrt(-1) gives NaN, not an error."""
    from toc_cli.model.pmp import scalar_function

    x, y = sp.symbols("x y", real=True)
    exprs = [sp.sin(x) * y + sp.atan(100 * x), sp.sign(y) * sp.Abs(x), sp.Min(x, y) + sp.Max(x, 2 * y),
             sp.exp(x) * sp.cos(y) / (1 + y**2), sp.atan2(y, x), sp.tanh(x) * sp.sqrt(1 + y**2)]
    f = scalar_function([x, y], exprs)
    ref = sp.lambdify([x, y], exprs, modules="numpy")
    rng = np.random.default_rng(3)
    for a, b in rng.uniform(-2, 2, (50, 2)):
        assert np.allclose(f(float(a), float(b)), np.array(ref(a, b), float), rtol=1e-14, atol=1e-15)
    h = scalar_function([x], [sp.Heaviside(x), x])                 # numpy fallback
    assert np.allclose(h(0.5), [1.0, 0.5]) and np.allclose(h(-0.5), [0.0, -0.5])
    g = scalar_function([x], [sp.sqrt(x), sp.exp(x)])
    assert np.all(np.isnan(g(-1.0))) and np.all(np.isnan(g(1e4)))
    assert np.allclose(g(4.0), [2.0, np.exp(4.0)])


DRAG = """
name: drag
states: [x, v]
controls: [u]
constants: {k: 0.1, cd: 0.3}
dynamics:
  x: v
  v: "u - k*v - cd*v*abs(v)"
bounds: {u: [-1, 1]}
initial: {x: -1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 3}
"""


def _drag_shooting():
    """tf of the one-switch bang-bang move under linear and quadratic drag, by shooting on
    the switch and final times with scipy (independent of toc)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve

    def f(t, y, u):
        return [y[1], u - 0.1 * y[1] - 0.3 * y[1] * abs(y[1])]

    def miss(z):
        a = solve_ivp(f, (0, z[0]), [-1, 0], args=(1,), rtol=1e-12, atol=1e-13).y[:, -1]
        return solve_ivp(f, (z[0], z[1]), a, args=(-1,), rtol=1e-12, atol=1e-13).y[:, -1]

    return fsolve(miss, [1.0, 2.0], xtol=1e-13)[1]


def test_abs_of_a_state_solves_to_the_shooting_answer(tmp_path, monkeypatch):
    """|v| in f puts sign(v) in f_x and DiracDelta(v) in the PMP Jacobian, which the
    compiled Jacobian takes as 0 (it raised NameError before); the answer is the one of an
    independent shooting."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from toc_cli.model.problem import problem_from_text

    s = derive(problem_from_text(DRAG))
    y = np.array([[-0.5], [0.0], [0.3], [-0.7]])
    assert np.all(np.isfinite(s.jac(y, [1.0])))
    f = tmp_path / "drag.yaml"
    f.write_text(DRAG)
    monkeypatch.setenv("TOC_CACHE_DIR", str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "toc_cli.commands.cli", "solve", str(f), "--json", "--quiet",
                        "-o", str(tmp_path / "r.h5"), "--time-limit", "60"], capture_output=True, text=True,
                       timeout=300, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["status"] == "converged"
    assert abs(got["tf"] - _drag_shooting()) < 1e-8
