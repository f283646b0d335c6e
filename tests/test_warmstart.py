"""Three-step warm start (eqs 13–16) against closed forms."""

import numpy as np
import pytest
from analytic import double_integrator_soft_lq

from toc_cli.loop.warmstart import three_step
from toc_cli.model.problem import load_problem
from toc_cli.solve.pipeline import sign_vplus, warm_start

A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])


@pytest.mark.parametrize("x0, xf, tf, r", [
    ((1.0, 0.0), (0.0, 0.0), 2.0, 1.0),
    ((-3.0, 2.0), (1.0, -1.0), 5.0, 0.3),
    ((0.5, -0.5), (2.0, 0.0), 1.0, 4.0),
])
def test_double_integrator_closed_form(x0, xf, tf, r):
    ws = three_step((A, B), [r], (x0, xf), tf)
    x, P, u = double_integrator_soft_lq(x0, xf, tf, r, ws.t)
    np.testing.assert_allclose(ws.x, x, atol=1e-8)
    np.testing.assert_allclose(ws.p, 2 * P, atol=1e-8)      # BVP scaling of eq. 11
    np.testing.assert_allclose(ws.u[0], u, atol=1e-8)
    # it satisfies its own optimality conditions: P(tf) = X(tf) - Xf (eq. 15)
    np.testing.assert_allclose(ws.p[:, -1] / 2, ws.x[:, -1] - np.asarray(xf), atol=1e-8)


def test_free_final_state_has_zero_costate():
    ws = three_step((A, B), [1.0], ((1.0, 0.0), (0.0, 0.0)), 3.0, fixed=[True, False])
    assert abs(ws.p[1, -1]) < 1e-10


def test_spring_mass_vplus(problems_dir):
    """v⁺ of eq. 32 is max|v| over the warm start."""
    p = load_problem(problems_dir / "double_spring_mass.yaml")
    ws, _, notes = warm_start(p)
    vp = sign_vplus(p, ws)
    vals = list(vp.values())
    np.testing.assert_allclose(vals, np.max(np.abs(ws.x[2:]), axis=1))
    assert notes == []


def test_bound_warning(problems_dir):
    p = load_problem(problems_dir / "harmonic_oscillator.yaml", ["solver.tf0=2"])
    _, _, notes = warm_start(p)
    assert notes and "raise solver.tf0" in notes[0]


def test_the_hamiltonian_solution_is_the_riccati_one():
    """eqs 13–16 two ways: the Riccati sweep and the linear Hamiltonian system (the fallback
    where the sweep fails) agree on the oscillator and on chains, free final states included."""
    from toc_cli.loop.warmstart import linear_hamiltonian

    def chain(n):
        A, B = np.diag(np.ones(n - 1), 1), np.zeros((n, 1))
        B[-1] = 1.0
        return A, B

    cases = [((np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[0.0], [1.0]])), [3.0, 2.0], [0.0, 0.0], None, 5.0),
             (chain(6), [1.0, 0, 0, 0, 0, 0], [0.0] * 6, None, 10.0),
             (chain(4), [1.0, 0.5, 0, 0], [0.0] * 4, [True, True, False, True], 6.0)]
    for model, x0, xf, fixed, tf in cases:
        R = np.ones(model[1].shape[1])
        a = three_step(model, R, (x0, xf), tf, fixed=fixed, rtol=1e-11)
        b = linear_hamiltonian(model, R, (x0, xf), tf, fixed=fixed)
        for got, ref in ((b.x, a.x), (b.p, a.p), (b.u, a.u)):
            assert np.max(np.abs(got - ref)) <= 1e-7 * np.max(np.abs(ref))


def test_a_chain_of_40_integrators_gets_a_warm_start():
    """The Riccati sweep of a 40-state chain fails (its step size underflows); the warm start
    comes from the Hamiltonian system instead, finite and near the target."""
    n = 40
    A, B = np.diag(np.ones(n - 1), 1), np.zeros((n, 1))
    B[-1] = 1.0
    x0 = np.zeros(n)
    x0[0] = 1.0
    ws = three_step((A, B), [1.0], (x0, np.zeros(n)), 30.0, rtol=1e-8)
    assert np.isfinite(ws.x).all() and np.isfinite(ws.u).all()
    assert np.max(np.abs(ws.x[:, -1])) < 0.2 and np.max(np.abs(ws.u)) < 1.0


def _chain(n):
    A, B = np.diag(np.ones(n - 1), 1), np.zeros((n, 1))
    B[-1] = 1.0
    return A, B


def test_the_closed_form_is_taken_where_it_is_accurate_and_the_sweep_elsewhere(monkeypatch):
    """minimum_energy: the oscillator's closed form meets its terminal condition to round-off
    and is taken (no Riccati sweep runs); a chain of 12 integrators over tf = 30 has an ill
    conditioned Gramian, its closed form misses the condition by far more than rtol, and
    the sweep's solution is returned.  Both equal the sweep's to its tolerance."""
    import toc_cli.loop.warmstart as w

    osc = (np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[0.0], [1.0]]))
    ends = ((-5.0, 5.0), (0.0, 0.0))
    closed = w.linear_hamiltonian(osc, [1.0], ends, 20.0)
    assert w.terminal_residual(closed, osc, [1.0], ends) < 1e-12
    sweep = w.three_step(osc, [1.0], ends, 20.0, rtol=1e-11)
    calls = []
    monkeypatch.setattr(w, "three_step", lambda *a, **k: calls.append(a) or sweep)
    got = w.minimum_energy(osc, [1.0], ends, 20.0, rtol=1e-8)
    assert not calls and got is not sweep
    for a, b in ((got.x, sweep.x), (got.p, sweep.p), (got.u, sweep.u)):
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b))
    monkeypatch.undo()

    n = 12
    x0 = np.zeros(n)
    x0[0] = 1.0
    ends = (x0, np.zeros(n))
    assert w.terminal_residual(w.linear_hamiltonian(_chain(n), [1.0], ends, 30.0), _chain(n), [1.0], ends) > 1e-6
    got = w.minimum_energy(_chain(n), [1.0], ends, 30.0, rtol=1e-8)
    ref = w.three_step(_chain(n), [1.0], ends, 30.0, rtol=1e-8)
    np.testing.assert_array_equal(got.x, ref.x)


def test_the_terminal_residual_sees_a_solution_that_misses_its_condition():
    """terminal_residual is P(tf) − F(X(tf) − X_f) over the solution's scale: zero-ish for the
    exact double integrator, the size of the error for a costate shifted at tf; free final
    states (F = 0 there) ask P_i(tf) = 0."""
    from dataclasses import replace

    import toc_cli.loop.warmstart as w

    ends = ((1.0, 0.0), (0.0, 0.0))
    ws = w.linear_hamiltonian((A, B), [1.0], ends, 2.0)
    assert w.terminal_residual(ws, (A, B), [1.0], ends) < 1e-13
    p = ws.p.copy()
    p[0, -1] += 2e-3 * np.max(np.abs(ws.x))                 # P = p/2 off by 1e-3 of the scale
    assert w.terminal_residual(replace(ws, p=p), (A, B), [1.0], ends) == pytest.approx(1e-3, rel=0.05)
    free = w.linear_hamiltonian((A, B), [1.0], ends, 3.0, fixed=[True, False])
    assert w.terminal_residual(free, (A, B), [1.0], ends, fixed=[True, False]) < 1e-13
    assert w.terminal_residual(free, (A, B), [1.0], ends) > 1e-3    # read as fixed, x2(tf) != 0 misses
