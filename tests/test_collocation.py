"""The loop's banded collocation solver (toc_cli.loop.collocation).

Checked three ways: against scipy's solve_bvp, whose algorithm it follows (same mesh,
same solution up to round-off), against analytic solutions at points off the mesh, and
its banded Newton step against a dense solve with a finite-difference Jacobian.
"""

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from toc_cli.loop.collocation import _Band, _blocks, _collocation, solve_separated


def bratu(x, y):
    return np.vstack([y[1], -np.exp(y[0])])


def bratu_jac(x, y):
    J = np.zeros((2, 2, x.size))
    J[0, 1] = 1.0
    J[1, 0] = -np.exp(y[0])
    return J


def ends(ya, yb):
    return np.array([ya[0], yb[0]])


def ends_jac(ya, yb):
    return np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [1.0, 0.0]])


@pytest.mark.parametrize("start", [0.0, 3.0])
def test_same_answer_as_solve_bvp(start):
    """Bratu's problem has two solutions; each guess picks one, as in solve_bvp, on the
    same refined mesh, with the same solution and residuals up to round-off."""
    x = np.linspace(0, 1, 5)
    y = np.full((2, 5), start)
    ref = solve_bvp(bratu, ends, x, y.copy(), fun_jac=bratu_jac, bc_jac=ends_jac, tol=1e-6)
    got = solve_separated(bratu, ends, x, y.copy(), fun_jac=bratu_jac, bc_jac=ends_jac, na=1, tol=1e-6)
    assert got.status == ref.status == 0 and got.success
    assert got.niter == ref.niter
    np.testing.assert_array_equal(got.x, ref.x)
    np.testing.assert_allclose(got.y, ref.y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.rms_residuals, ref.rms_residuals, rtol=1e-6, atol=1e-15)
    xs = np.linspace(0, 1, 37)
    np.testing.assert_allclose(got.sol(xs), ref.sol(xs), rtol=0, atol=1e-12)


def test_analytic_off_the_mesh():
    """y'' = -y, y(0) = 0, y(π/2) = 1: y = sin x, y' = cos x, checked between the nodes."""
    def fun(x, y):
        return np.vstack([y[1], -y[0]])

    def jac(x, y):
        J = np.zeros((2, 2, x.size))
        J[0, 1], J[1, 0] = 1.0, -1.0
        return J

    def bc(ya, yb):
        return np.array([ya[0], yb[0] - 1.0])

    x = np.linspace(0, np.pi / 2, 4)
    res = solve_separated(fun, bc, x, np.zeros((2, 4)), fun_jac=jac, bc_jac=lambda a, b: ends_jac(a, b),
                          na=1, tol=1e-8)
    assert res.success
    xs = np.linspace(0, np.pi / 2, 101)
    # atol, not rtol: sin x passes through 0 at the left end
    np.testing.assert_allclose(res.sol(xs)[0], np.sin(xs), atol=1e-7)
    np.testing.assert_allclose(res.sol(xs)[1], np.cos(xs), atol=1e-6)
    assert np.max(res.rms_residuals) < 1e-8


def _residual_vector(fun, bc, x, y, na):
    """The equations in the band's row order: conditions at a, intervals, conditions at b."""
    h = np.diff(x)
    res, *_ = _collocation(fun, x, h, y)
    b = bc(y[:, 0], y[:, -1])
    return np.concatenate([b[:na], res.ravel(order="F"), b[na:]])


def test_banded_step_against_finite_differences():
    """A nonlinear 3-state system with two conditions at a and one at b: the banded
    Newton correction equals a dense solve with the central-difference Jacobian."""
    def fun(x, y):
        return np.vstack([y[1] * y[2], np.sin(y[0]) + x, -y[0] * y[1] ** 2])

    def jac(x, y):
        J = np.zeros((3, 3, x.size))
        J[0, 1], J[0, 2] = y[2], y[1]
        J[1, 0] = np.cos(y[0])
        J[2, 0], J[2, 1] = -y[1] ** 2, -2 * y[0] * y[1]
        return J

    def bc(ya, yb):
        return np.array([ya[0] - 0.3, ya[1] + 0.2 * ya[2], yb[2] - 1.0])

    def bc_jac(ya, yb):
        ja = np.array([[1.0, 0, 0], [0, 1.0, 0.2], [0, 0, 0]])
        jb = np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 1.0]])
        return ja, jb

    rng = np.random.default_rng(3)
    x = np.sort(np.concatenate([[0.0, 1.3], rng.uniform(0, 1.3, 5)]))
    m, n, na = x.size, 3, 2
    y = rng.normal(size=(n, m))
    h = np.diff(x)
    res, y_mid, f, f_mid = _collocation(fun, x, h, y)
    band = _Band(n, na, m)
    left, right = _blocks(jac, x, h, y, y_mid, f, f_mid)
    ja, jb = bc_jac(y[:, 0], y[:, -1])
    lu = band.factor(left, right, ja[:na], jb[na:])
    b = bc(y[:, 0], y[:, -1])
    step = band.solve(lu, res, b[:na], b[na:])
    r0 = _residual_vector(fun, bc, x, y, na)
    J = np.empty((r0.size, y.size))
    eps = 1e-6
    for k in range(y.size):
        d = np.zeros(y.size)
        d[k] = eps
        dy = d.reshape(m, n).T                       # unknowns ordered node by node
        J[:, k] = (_residual_vector(fun, bc, x, y + dy, na) - _residual_vector(fun, bc, x, y - dy, na)) / (2 * eps)
    dense = np.linalg.solve(J, r0).reshape(m, n).T
    np.testing.assert_allclose(step, dense, rtol=1e-7, atol=1e-9)


def test_statuses_and_bad_arguments():
    x = np.linspace(0, 1, 5)
    y = np.zeros((2, 5))
    few = solve_separated(bratu, ends, x, y, fun_jac=bratu_jac, bc_jac=ends_jac, na=1, tol=1e-10,
                          max_nodes=8)
    assert few.status == 1 and not few.success and "mesh nodes" in few.message

    def flat(x, y):
        return np.zeros_like(y)

    def flat_jac(x, y):
        return np.zeros((2, 2, x.size))

    # nothing fixes y2: the collocation Jacobian is singular
    lone = solve_separated(flat, lambda a, b: np.array([a[0], b[0] - 1.0]), x, y, fun_jac=flat_jac,
                           bc_jac=ends_jac, na=1)
    assert lone.status == 2 and "singular" in lone.message.lower()

    with pytest.raises(ValueError, match="strictly increasing"):
        solve_separated(bratu, ends, x[::-1], y, fun_jac=bratu_jac, bc_jac=ends_jac, na=1)
    with pytest.raises(ValueError, match="not separated"):
        solve_separated(bratu, ends, x, y, fun_jac=bratu_jac, bc_jac=ends_jac, na=2)
    with pytest.raises(ValueError, match="shape"):
        solve_separated(bratu, ends, x, np.zeros((2, 4)), fun_jac=bratu_jac, bc_jac=ends_jac, na=1)


def test_spline_matches_scipy_hermite():
    """The solution's cubic equals scipy's Hermite cubic (CubicHermiteSpline) in value and
    slope, between the nodes, at them, outside the interval, and for a scalar time."""
    from scipy.interpolate import CubicHermiteSpline

    from toc_cli.loop.collocation import Spline

    rng = np.random.default_rng(7)
    x = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 9)]))
    y, yp = rng.normal(size=(3, x.size)), rng.normal(size=(3, x.size))
    ours, ref = Spline(x, y, yp), CubicHermiteSpline(x, y, yp, axis=1)
    ts = np.concatenate([np.linspace(-0.1, 1.1, 301), x])
    np.testing.assert_allclose(ours(ts), ref(ts), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours(ts, 1), ref(ts, 1), rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(ours(x), y, rtol=0, atol=1e-13)
    assert ours(0.37).shape == (3,)
    np.testing.assert_allclose(ours(0.37), ref(0.37), rtol=1e-12)


def test_prune_mesh_is_the_greedy_chord_test():
    """prune_mesh against the rule written out with arrays: a node goes when every component
    is within prune_rel (of its range) of the chord between the last node kept and the next
    one; meshes with steps, flat components and noise, keeping the same nodes."""
    from toc_cli.loop.fig1 import prune_mesh
    from toc_cli.settings import DEFAULT

    tune = DEFAULT.loop

    def reference(eta, y):
        if eta.size <= tune.prune_keep_min:
            return eta, y
        scale = np.ptp(y, axis=1)[:, None]
        ys = y / np.where(scale > 0, scale, 1.0)
        keep = [0]
        for k in range(1, eta.size - 1):
            a, b = keep[-1], k + 1
            w = (eta[k] - eta[a]) / (eta[b] - eta[a])
            if np.max(np.abs(ys[:, k] - (ys[:, a] * (1 - w) + ys[:, b] * w))) > tune.prune_rel:
                keep.append(k)
        keep.append(eta.size - 1)
        if len(keep) < tune.prune_keep_min:
            return eta, y
        return eta[keep], y[:, keep]

    rng = np.random.default_rng(5)
    dropped = 0
    for trial in range(60):
        eta = np.unique(np.concatenate([[0.0, 1.0], rng.random(int(rng.integers(3, 400)))]))
        n = int(rng.integers(1, 9))
        y = np.vstack([np.sin((k + 1) * 3 * eta) * rng.random() + (rng.random() < 0.3) * np.round(3 * eta) / 3
                       for k in range(n)])
        if trial % 3 == 0:
            y[int(rng.integers(n))] = 0.0
        if trial % 4 == 0:
            y = y + 1e-6 * rng.standard_normal(y.shape)
        got, want = prune_mesh(eta, y, tune), reference(eta, y)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        dropped += eta.size - got[0].size
    assert dropped > 0                                   # the meshes did have nodes to drop
