"""The closed forms of analytic.py against independent shooting (scipy only, no toc).

Each closed form's control is integrated with solve_ivp and must reach the target;
and the shortest bang-bang control with at most one switch that reaches the target,
found by root finding on the integrated flow from a grid of guesses, must have the
closed form's tf (for the double integrator the costate p2 is linear, so one
switch at most is all PMP allows).
"""

import numpy as np
import pytest
import analytic
from analytic import (brachistochrone_time, double_integrator_optimum, friction_optimum, steering_optimum,
                      zermelo_optimum)
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve


def _integrate(x0, v0, values, switches, tf, mu=0.0):
    """x'' = u − μ·sign(v) with piecewise-constant u; friction events located, |u| > μ."""
    y, t = np.array([x0, v0], float), 0.0
    for u, end in zip(values, [*switches, tf]):
        while t < end:
            s = np.sign(y[1]) if y[1] != 0 else np.sign(u)      # |u| > μ: it starts moving along u

            def crossing(t, y):
                return y[1]
            crossing.terminal = True
            r = solve_ivp(lambda t, y, s=s: [y[1], u - mu * s], (t, end), y, method="DOP853", rtol=1e-12,
                          atol=1e-13, events=crossing if mu else None)
            t, y = r.t[-1], r.y[:, -1].copy()
            if r.status == 1:                                   # v = 0: friction flips
                y[1] = 0.0
                r = solve_ivp(lambda t, y, s=s: [y[1], u + mu * s], (t, min(t + 1e-9, end)), y,
                              method="DOP853", rtol=1e-12, atol=1e-13)
                t, y = r.t[-1], r.y[:, -1].copy()
    return y


def _shortest_one_switch(x0, v0, lo, hi, mu=0.0):
    best = np.inf
    for first, second in ((lo, hi), (hi, lo)):
        for guess in ([0.5, 0.5], [2.0, 1.0], [1.0, 3.0]):
            def F(z):
                return _integrate(x0, v0, [first, second], [z[0]], z[0] + z[1], mu)
            z, _, ier, _ = fsolve(F, guess, full_output=True, xtol=1e-13)
            if ier == 1 and min(z) >= 0 and np.max(np.abs(F(z))) < 1e-9:
                best = min(best, z[0] + z[1])
    return best


@pytest.mark.parametrize("lo, hi", [(-1.0, 1.0), (-2.0, 1.0)])
@pytest.mark.parametrize("x0, v0", [(1.0, 0.0), (-1.0, 0.0), (2.0, 1.0), (-1.5, 0.5), (0.5, -2.0)])
def test_double_integrator_closed_form_by_shooting(x0, v0, lo, hi):
    tf, sw, first = double_integrator_optimum(x0, v0, lo, hi)
    assert len(sw) == 1 and first in (lo, hi)
    values = [first, hi if first == lo else lo]
    np.testing.assert_allclose(_integrate(x0, v0, values, sw, tf), [0, 0], atol=1e-10)
    assert abs(_shortest_one_switch(x0, v0, lo, hi) - tf) < 1e-10 * tf


def test_double_integrator_on_the_switching_curve():
    # from (x, v) = (−v²/(2·2), v) with u = −2 the origin is reached without a switch
    tf, sw, first = double_integrator_optimum(-0.25, 1.0, -2.0, 1.0)
    assert sw == [] and first == -2.0 and tf == pytest.approx(0.5, rel=1e-15)
    tf, sw, first = double_integrator_optimum(0.5, -1.0, -2.0, 1.0)
    assert sw == [] and first == 1.0 and tf == pytest.approx(1.0, rel=1e-15)


def test_symmetric_double_integrator_textbook_form():
    """|u| <= 1: tf = v0 + 2·sqrt(x0 + v0²/2) above the switching curve."""
    for x0, v0 in [(1.0, 0.0), (2.0, 1.0), (2.0, 0.0)]:
        assert double_integrator_optimum(x0, v0)[0] == pytest.approx(v0 + 2 * np.sqrt(x0 + v0**2 / 2),
                                                                     rel=1e-15)


def test_friction_closed_form_by_shooting():
    tf, ts = friction_optimum(1.0, 0.5, 0.3)
    np.testing.assert_allclose(_integrate(1.0, 0.5, [-1.0, 1.0], [ts], tf, mu=0.3), [0, 0], atol=1e-9)
    assert abs(_shortest_one_switch(1.0, 0.5, -1.0, 1.0, mu=0.3) - tf) < 1e-9 * tf


def test_brachistochrone_cycloid_reaches_the_end_point():
    """The cycloid's time: the bead on x = r(φ − sin φ), drop r(1 − cos φ) at φ(t) = t √(g/r)
    is at (10, 5) at T; and T is below the straight chute's time (a sanity bound)."""
    g = 9.80665
    T, phi, r = brachistochrone_time(5.0, 10.0, g)
    assert r * (phi - np.sin(phi)) == pytest.approx(10.0, rel=1e-13)
    assert r * (1 - np.cos(phi)) == pytest.approx(5.0, rel=1e-13)
    assert T == pytest.approx(phi * np.sqrt(r / g), rel=1e-15)
    chute = np.sqrt(2 * (10.0**2 + 5.0**2) / (g * 5.0 / np.hypot(10.0, 5.0)))
    assert T < chute


def _reference(name):
    import json
    from pathlib import Path

    return json.loads((Path(__file__).parent / "data" / "references.json").read_text())[name]["tf"]


@pytest.mark.slow
def test_zermelo_reference_is_the_shooting_of_the_textbook_conditions():
    """references.json's Zermelo tf is what the independent shooting gives (7 s: a scan of
    costate directions), and its control, replayed from the found costate, reaches the origin."""
    tf, px, py0, resid = zermelo_optimum()
    assert resid < 1e-12 and tf == pytest.approx(_reference("zermelo"), rel=1e-12)

    def rhs(t, y):
        a = np.arctan2(-(py0 + px * t), -px)
        return [np.cos(a) - y[1], np.sin(a)]
    end = solve_ivp(rhs, (0, tf), [3.5, -1.8], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(end, [0, 0], atol=1e-10)


@pytest.mark.slow
def test_orbit_raising_reference_is_the_shooting_of_the_textbook_conditions():
    """references.json's orbit-raising tf is the independent shooting's (5 s: a scan of p(0))."""
    from analytic import orbit_raising_optimum

    tf, resid = orbit_raising_optimum()
    assert resid < 1e-12 and tf == pytest.approx(_reference("orbit_raising"), rel=1e-12)


def test_steering_reference_is_the_shooting_of_the_textbook_conditions():
    tf, resid = steering_optimum()
    assert resid < 1e-12 and tf == pytest.approx(_reference("particle_steering"), rel=1e-12)


def _chain_final_state(n, tf, switches, u0, d=1.0, digits=60):
    """x(tf) and its n − 1 derivatives of x⁽ⁿ⁾ = u from (d, 0, ..., 0), exactly (piecewise
    polynomial, in ``digits``-digit arithmetic), for the float switch times given."""
    import mpmath as mp

    with mp.workdps(digits):
        pts = [mp.mpf(0)] + [mp.mpf(s) for s in switches] + [mp.mpf(tf)]
        T = mp.mpf(tf)
        out = []
        for k in range(1, n + 1):            # the k-th integral of u, at tf
            acc, u = mp.mpf(0), mp.mpf(u0)
            for a, b in zip(pts[:-1], pts[1:]):
                acc += u * ((T - a) ** k - (T - b) ** k) / mp.factorial(k)
                u = -u
            out.append(acc)
        out[-1] += d
        return [float(v) for v in out]


@pytest.mark.parametrize("n", [2, 3, 5, 8, 12])
def test_chain_of_integrators_closed_form_reaches_rest(n):
    """The Chebyshev switch times bring the chain to rest: an exact polynomial replay of the
    float answer misses by no more than the rounding of those floats allows."""
    tf, sw, u0 = analytic.chain_of_integrators_optimum(n)
    assert len(sw) == n - 1 and all(0 < a < b < tf for a, b in zip(sw, sw[1:]))
    assert max(abs(v) for v in _chain_final_state(n, tf, sw, u0)) < 1e-10
    # a shorter horizon with the same shape does not reach rest
    assert max(abs(v) for v in _chain_final_state(n, tf * (1 - 1e-6), [s * (1 - 1e-6) for s in sw], u0)) > 1e-9


def test_chain_of_integrators_known_cases():
    assert analytic.chain_of_integrators_optimum(2)[0] == pytest.approx(2.0, rel=1e-15)
    assert analytic.chain_of_integrators_optimum(3)[0] == pytest.approx(32 ** (1 / 3), rel=1e-15)
    assert analytic.chain_of_integrators_optimum(1)[0] == pytest.approx(1.0, rel=1e-15)
