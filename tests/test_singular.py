"""toc_cli.model.singular against hand derivations, an integrated singular arc, and the Dubins closed form.

Every expected law below is derived by hand in the test's docstring (H = 1 + pᵀf,
ṗ = −∂H/∂x), not by toc.
"""

import json

import numpy as np
import pytest
import sympy as sp
from analytic import _dubins_words, dubins_length
from conftest import PROBLEMS
from scipy.integrate import solve_ivp

from toc_cli.model.problem import build_problem, load_problem
from toc_cli.model.singular import NotControlAffine, singular_law, switching_functions

ARC_TOL = 1e-8                           # |σ|, |σ̇| along an integrated singular arc
REPLAY_TOL = 1e-9                        # Dubins word replay: distance to q1
DUBINS_LSR = 5.405609387                 # the brief's values, 10 digits
DUBINS_RLR = 6.470961057


def _problem(dynamics, states, controls, bounds=None):
    return build_problem({"name": "t", "states": states, "controls": controls, "dynamics": dynamics,
                          "bounds": bounds or {c: [-1, 1] for c in controls},
                          "initial": {s: 0.1 for s in states}, "final": {s: 1 for s in states},
                          "solver": {"tf0": 5}})


def _sym(name):
    return sp.Symbol(name, real=True)


def _same(a, b):
    return sp.simplify(a - b) == 0


# --------------------------------------------------------------------------- Dubins: u = 0


def test_dubins_car_singular_arc_is_the_straight_line():
    """H = 1 + px cosθ + py sinθ + pθ u; ṗx = ṗy = 0, ṗθ = px sinθ − py cosθ.
    σ = pθ, σ̇ = px sinθ − py cosθ, σ̈ = (px cosθ + py sinθ)·u: order 1, u = 0,
    GLC = (−1)¹(px cosθ + py sinθ)."""
    arc = singular_law(load_problem(PROBLEMS / "dubins_car.yaml"), "u")
    th, px, py, pth = _sym("theta"), _sym("p_x"), _sym("p_y"), _sym("p_theta")
    assert arc.exists and arc.reason == ""
    assert arc.order == 1 and arc.constant and arc.constant_value == 0.0 and arc.law == 0
    assert _same(arc.switching, pth)
    assert len(arc.derivatives) == 2 and _same(arc.derivatives[1], px * sp.sin(th) - py * sp.cos(th))
    assert _same(arc.glc, -(px * sp.cos(th) + py * sp.sin(th)))
    # numbers: at θ = 0.7, p = (0.3, −1.2, 0.5): GLC = −(0.3 cos 0.7 − 1.2 sin 0.7)
    x, p = np.array([0.0, 0.0, 0.7]), np.array([0.3, -1.2, 0.5])
    assert arc.glc_fn(x, p) == pytest.approx(-(0.3 * np.cos(0.7) - 1.2 * np.sin(0.7)), rel=1e-14)
    assert arc.law_fn(x, p) == 0.0
    np.testing.assert_allclose(arc.derivatives_fn(x, p), [0.5, 0.3 * np.sin(0.7) + 1.2 * np.cos(0.7)],
                               rtol=1e-14)
    # on the arc σ = σ̇ = 0 and H = 0 give p = −(cos θ, sin θ, 0): GLC = 1 > 0 (Kelley holds strictly)
    assert arc.glc_fn(x, np.array([-np.cos(0.7), -np.sin(0.7), 0.0])) == pytest.approx(1.0, rel=1e-14)


def test_switching_functions():
    assert [str(s) for s in switching_functions(load_problem(PROBLEMS / "dubins_car.yaml"))] == ["p_theta"]
    pr = _problem({"x": "v", "v": "u1 + 2*u2*x"}, ["x", "v"], ["u1", "u2"])
    s1, s2 = switching_functions(pr)
    assert _same(s1, _sym("p_v")) and _same(s2, 2 * _sym("x") * _sym("p_v"))


# --------------------------------------------------------------------------- a non-constant law

#: Dubins car in a shear current: x' = cos θ + y, y' = sin θ, θ' = u.
SHEAR = {"x": "cos(theta) + y", "y": "sin(theta)", "theta": "u"}


def _shear_arc():
    return singular_law(_problem(SHEAR, ["x", "y", "theta"], ["u"]), 0)


def test_shear_current_law_by_hand():
    """H = 1 + px(cosθ + y) + py sinθ + pθ u; ṗx = 0, ṗy = −px, ṗθ = px sinθ − py cosθ.
    σ = pθ, σ̇ = px sinθ − py cosθ,
    σ̈ = px cosθ·u − ṗy cosθ + py sinθ·u = (px cosθ + py sinθ)·u + px cosθ:
    order 1, u^s = −px cosθ / (px cosθ + py sinθ), GLC = −(px cosθ + py sinθ)."""
    arc = _shear_arc()
    th, px, py = _sym("theta"), _sym("p_x"), _sym("p_y")
    b = px * sp.cos(th) + py * sp.sin(th)
    assert arc.exists and arc.order == 1 and not arc.constant and arc.constant_value is None
    assert _same(arc.law, -px * sp.cos(th) / b)
    assert _same(arc.glc, -b)


def _shear_rhs(law_fn, t, z):
    x, p = z[:3], z[3:]
    u = law_fn(x, p) if law_fn is not None else 0.0
    th = x[2]
    xdot = [np.cos(th) + x[1], np.sin(th), u]
    pdot = [0.0, -p[0], p[0] * np.sin(th) - p[1] * np.cos(th)]          # −f_xᵀp, by hand
    return [*xdot, *pdot]


def _sigma_along(law_fn):
    th0, c = 0.4, 1.3                      # σ = pθ = 0, σ̇ = 0 ⇔ (px, py) ∥ (cos θ0, sin θ0); c > 0: GLC = c
    z0 = [0.0, 0.2, th0, -c * np.cos(th0), -c * np.sin(th0), 0.0]
    sol = solve_ivp(lambda t, z: _shear_rhs(law_fn, t, z), (0.0, 1.0), z0, method="DOP853",
                    rtol=1e-12, atol=1e-13, dense_output=True)
    t = np.linspace(0.0, 1.0, 201)
    z = sol.sol(t)
    return z


def test_shear_current_arc_keeps_sigma_zero():
    """Independent check of the law: integrated with u = u^s(x, p) from a point where σ = σ̇ = 0,
    σ and σ̇ stay zero over unit time; with u = 0 instead they do not."""
    arc = _shear_arc()
    z = _sigma_along(arc.law_fn)
    sig = arc.derivatives_fn(z[:3], z[3:])                              # (2, N): σ, σ̇
    np.testing.assert_allclose(sig[0], z[5], atol=1e-15)                # σ = pθ
    assert np.max(np.abs(sig)) < ARC_TOL
    assert np.max(np.abs(arc.law_fn(z[:3], z[3:]))) > 0.1               # not a trivial arc
    assert np.min(arc.glc_fn(z[:3], z[3:])) > 0                          # Kelley holds along it
    z0 = _sigma_along(None)
    assert np.max(np.abs(z0[5])) > 1e-2                                  # the test can fail


def test_order_two_law_by_hand():
    """x1' = x2, x2' = u, x3' = x1²/2: ṗ1 = −p3 x1, ṗ2 = −p1, ṗ3 = 0.
    σ = p2, σ̇ = −p1, σ̈ = p3 x1, σ⃛ = p3 x2, σ⁗ = p3 u: order 2, u = 0, GLC = (+1)·p3."""
    arc = singular_law(_problem({"x1": "x2", "x2": "u", "x3": "x1**2/2"}, ["x1", "x2", "x3"], ["u"]), "u")
    p1, p2, p3, x1, x2 = (_sym(s) for s in ("p_x1", "p_x2", "p_x3", "x1", "x2"))
    assert arc.order == 2 and arc.constant and arc.law == 0
    assert all(_same(a, b) for a, b in zip(arc.derivatives, (p2, -p1, p3 * x1, p3 * x2), strict=True))
    assert _same(arc.glc, p3)


def test_other_controls_stay_symbols_and_can_be_fixed():
    """x' = v, v' = u1, w' = u2·x... here x1' = u1 + u2·x2, x2' = x1²/2 + x2 (σ1 = p1):
    ṗ1 = −p2 x1, ṗ2 = −p1 u2 − p2; σ̇1 = −p2 x1,
    σ̈1 = −ṗ2 x1 − p2 (u1 + u2 x2) = (p1 u2 + p2) x1 − p2 u1 − p2 u2 x2:
    order 1, u1^s = ((p1 u2 + p2) x1 − p2 u2 x2) / p2, GLC = −(−p2) = p2."""
    pr = _problem({"x1": "u1 + u2*x2", "x2": "x1**2/2 + x2"}, ["x1", "x2"], ["u1", "u2"])
    p1, p2, x1, x2, u2 = (_sym(s) for s in ("p_x1", "p_x2", "x1", "x2", "u2"))
    arc = singular_law(pr, "u1")
    assert arc.order == 1 and arc.others == (u2,)
    assert _same(arc.law, ((p1 * u2 + p2) * x1 - p2 * u2 * x2) / p2) and _same(arc.glc, p2)
    x, p = np.array([0.3, -0.4]), np.array([0.7, 1.1])
    expect = ((0.7 * -1 + 1.1) * 0.3 - 1.1 * -1 * -0.4) / 1.1
    assert arc.law_fn(x, p, [-1.0]) == pytest.approx(expect, rel=1e-13)
    fixed = singular_law(pr, "u1", fixed={"u2": -1.0})
    assert fixed.others == () and fixed.law_fn(x, p) == pytest.approx(expect, rel=1e-13)


# --------------------------------------------------------------------------- no singular arc


def test_double_integrator_has_no_singular_arc():
    """σ = pv, σ̇ = −px, σ̈ ≡ 0: u never appears; σ = σ̇ = 0 is p = 0, then H = 1 ≠ 0."""
    arc = singular_law(load_problem(PROBLEMS.parent / "tests" / "data" / "double_integrator.yaml"), 0)
    assert not arc.exists and arc.law is None and arc.order is None and arc.law_fn is None
    assert arc.reason.startswith("no singular arc possible")
    assert "p = 0" in arc.reason and "H = 1" in arc.reason and "never appears" in arc.reason
    assert [str(e) for e in arc.derivatives] == ["p_v", "-p_x"]


def test_rank_drop_is_not_ruled_out():
    """x1' = u, x2' = 1 + x1²: σ = p1, σ̇ = −2 p2 x1, σ̈ = −2 p2 u (ṗ2 = 0): order 1, u = 0.
    σ, σ̇ span R² at generic x, but on x1 = 0 the arc x1 = 0, u = 0, p2 = −1 has H = 0:
    the H = 0 test must not rule it out."""
    arc = singular_law(_problem({"x1": "u", "x2": "1 + x1**2"}, ["x1", "x2"], ["u"]), 0)
    assert arc.exists and arc.order == 1 and arc.law == 0
    assert _same(arc.glc, 2 * _sym("p_x2"))


def test_harmonic_oscillator_no_singular_arc():
    arc = singular_law(load_problem(PROBLEMS / "harmonic_oscillator.yaml"), 0)
    assert not arc.exists and "no singular arc possible" in arc.reason and arc.law is None


def test_time_bound_gives_a_result_not_a_hang(monkeypatch):
    """The bound is on the sympy work: with the derivation cache off the derivation runs and
    hits it; a law already in the cache needs no sympy work and comes back whatever the bound."""
    monkeypatch.setenv("TOC_CACHE", "off")
    arc = singular_law(load_problem(PROBLEMS / "dubins_car.yaml"), 0, seconds=1e-6)
    assert not arc.exists and arc.reason.startswith("no singular law (sympy exceeded the time bound")
    monkeypatch.setenv("TOC_CACHE", "on")
    derived = singular_law(load_problem(PROBLEMS / "dubins_car.yaml"), 0)
    assert singular_law(load_problem(PROBLEMS / "dubins_car.yaml"), 0, seconds=1e-6) == derived


def test_not_control_affine_is_refused():
    with pytest.raises(NotControlAffine, match="not affine"):
        singular_law(_problem({"x": "u**3"}, ["x"], ["u"]), 0)


# --------------------------------------------------------------------------- Dubins closed form


def _replay(q0, word, segments, radius=1.0):
    """Integrate x' = cos θ, y' = sin θ, θ' = u/radius through the word's arcs (L: +1, S: 0, R: −1)."""
    q = np.array(q0, dtype=float)
    for letter, length in zip(word, segments):
        u = {"L": 1.0, "S": 0.0, "R": -1.0}[letter]
        if length > 0:
            r = solve_ivp(lambda t, z: [np.cos(z[2]), np.sin(z[2]), u / radius], (0.0, length), q,
                          method="DOP853", rtol=1e-13, atol=1e-13)
            q = r.y[:, -1]
    return q


def _close(q, q1):
    dth = (q[2] - q1[2] + np.pi) % (2 * np.pi) - np.pi
    return np.hypot(q[0] - q1[0], q[1] - q1[1]) + abs(dth)


def test_dubins_values():
    L, word, _ = dubins_length((0, 0, 0), (5, 2, 0))
    assert word == "LSR" and L == pytest.approx(DUBINS_LSR, abs=1e-9)
    L, word, _ = dubins_length((0, 0, 0), (1, 0.5, np.pi))
    assert word == "RLR" and L == pytest.approx(DUBINS_RLR, abs=1e-9)
    refs = json.loads((PROBLEMS.parent / "tests" / "data" / "references.json").read_text())
    for name, value in (("dubins_car", DUBINS_LSR), ("dubins_car_ccc", DUBINS_RLR)):
        assert load_problem(PROBLEMS / f"{name}.yaml").expected["tf"] == pytest.approx(value, abs=1e-9)
        assert refs[name]["tf"] == pytest.approx(value, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_dubins_words_replay(seed):
    rng = np.random.default_rng(seed)
    radius = [1.0, 0.5, 2.0][seed % 3]
    q0 = (*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
    q1 = (*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
    L, word, seg = dubins_length(q0, q1, radius)
    assert sum(seg) == pytest.approx(L, rel=1e-14)
    assert _close(_replay(q0, word, seg, radius), q1) < REPLAY_TOL
    # every feasible word reaches q1 too (each closed form is right), and none is shorter
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    phi = np.arctan2(dy, dx)
    for w, s in _dubins_words(np.hypot(dx, dy) / radius, (q0[2] - phi) % (2 * np.pi), (q1[2] - phi) % (2 * np.pi)):
        seg_w = [radius * v for v in s]
        assert _close(_replay(q0, w, seg_w, radius), q1) < REPLAY_TOL, w
        assert sum(seg_w) >= L - 1e-12


@pytest.mark.parametrize("seed", range(6))
def test_dubins_exact_heading_reference(seed):
    """The reference for a problem whose state is θ itself: its path replays to q1 with
    the heading exact (not modulo 2π), and it is the closed form whenever the closed
    form's own word already turns by exactly that much."""
    from analytic import dubins_length_exact_heading

    rng = np.random.default_rng(100 + seed)
    q1 = (*rng.uniform(-4, 4, 2), rng.uniform(-np.pi, np.pi))
    L, word, seg, k = dubins_length_exact_heading((0, 0, 0), q1)
    seg = list(seg)
    if k:                                   # the whole turns go on the first arc turning the right way
        j = next(i for i, c in enumerate(word) if {"L": 1, "R": -1, "S": 0}[c] == -np.sign(k))
        seg[j] += 2 * np.pi * abs(k)
    assert sum(seg) == pytest.approx(L, rel=1e-14)
    q = _replay((0, 0, 0), word, seg)
    assert np.hypot(q[0] - q1[0], q[1] - q1[1]) + abs(q[2] - q1[2]) < REPLAY_TOL
    L0, word0, seg0 = dubins_length((0, 0, 0), q1)
    assert L >= L0 - 1e-12
    net0 = sum({"L": 1, "R": -1, "S": 0}[c] * s for c, s in zip(word0, seg0))
    if abs(net0 - q1[2]) < 1e-9:
        assert L == pytest.approx(L0, rel=1e-14)
