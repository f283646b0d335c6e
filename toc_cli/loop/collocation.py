"""A collocation solver for two-point BVPs with separated boundary conditions.

The algorithm is that of scipy's ``solve_bvp`` (Kierzenka & Shampine, "A BVP solver
based on residual control and the MATLAB PSE", ACM TOMS 27, 2001): the 4th-order
Lobatto IIIA collocation (a cubic C¹ spline through the nodes, the ODE met at the
nodes and the interval midpoints), a damped Newton method on the collocation
equations whose step test is affine invariant, and mesh refinement from the
residual's RMS over each interval.  The same constants and the same stop rules
are kept, so the iterates are those of ``solve_bvp`` up to round-off.

What differs is the linear algebra.  Every TPBVP of the Fig. 1 loop has separated
boundary conditions (eqs 4–5: x(0) = x0 at one end, the target or p_i(tf) = 0 at the
other).  With the conditions at a placed first and those at b last, the collocation
Jacobian is *banded*: interval i's equations involve y_i and y_{i+1} only.  Its
LU factorization with partial pivoting (LAPACK ``dgbtrf``) keeps the fill inside
the band and costs O(m·n³) with no sparse-matrix bookkeeping, where ``solve_bvp``
assembles a general sparse matrix and factors it with SuperLU (a few times slower
on the loop's meshes, ``make bench``).  The Jacobian blocks are assembled in one
vectorized product per Newton step.

:func:`solve_separated` returns a :class:`Result` with the fields of ``solve_bvp``'s
result that toc reads; non-convergence is a status, not an exception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgbtrf, dgbtrs

__all__ = ["Result", "Spline", "solve_separated", "MESSAGES"]

EPS = np.finfo(float).eps

MESSAGES = {
    0: "The algorithm converged to the desired accuracy.",
    1: "The maximum number of mesh nodes is exceeded.",
    2: "A singular Jacobian encountered when solving the collocation system.",
    3: "The solver was unable to satisfy boundary conditions tolerance on iteration 10.",
}

#: Newton: Jacobians per mesh, iterations per mesh, the Armijo constant σ, the step
#: reduction τ and the number of reductions (Kierzenka & Shampine 2001, §4)
_MAX_NJEV, _MAX_ITER, _SIGMA, _TAU, _N_TRIAL = 4, 8, 0.2, 0.5, 4
#: meshes (Newton solves followed by a residual estimate) before giving up on the
#: boundary-condition tolerance
_MAX_MESHES = 10


@dataclass
class Result:
    """x : (m,) final mesh; y, yp : (n, m) solution and its derivative there; sol : the
    cubic :class:`Spline` (sol(x) and sol(x, 1)); rms_residuals : (m-1,)
    RMS of the relative residual on each interval; niter : meshes solved;
    status : 0 converged, 1 too many nodes, 2 singular Jacobian, 3 boundary tolerance."""

    x: np.ndarray
    y: np.ndarray
    yp: np.ndarray
    sol: "Spline"
    rms_residuals: np.ndarray
    niter: int
    status: int

    @property
    def message(self) -> str:
        return MESSAGES[self.status]

    @property
    def success(self) -> bool:
        return self.status == 0


# ---- collocation residual and its Jacobian --------------------------------------------------


def _collocation(fun, x, h, y):
    """Residuals of the Lobatto IIIA equations on every interval, shape (n, m-1),
    with the midpoint values y_mid, the nodal slopes f (n, m) and f_mid (n, m-1):

        y_mid = (y_i + y_{i+1})/2 − h/8 (f_{i+1} − f_i)
        r_i   = y_{i+1} − y_i − h/6 (f_i + 4 f_mid + f_{i+1})
    """
    f = fun(x, y)
    y_mid = 0.5 * (y[:, 1:] + y[:, :-1]) - 0.125 * h * (f[:, 1:] - f[:, :-1])
    f_mid = fun(x[:-1] + 0.5 * h, y_mid)
    res = y[:, 1:] - y[:, :-1] - h / 6 * (f[:, :-1] + f[:, 1:] + 4 * f_mid)
    return res, y_mid, f, f_mid


class _Band:
    """The collocation Jacobian in LAPACK band storage, for one mesh of m nodes.

    Rows: the ``na`` conditions at a, then the n equations of each interval, then the
    n − na conditions at b.  Columns: y_0, …, y_{m−1} (n each).  Interval i's rows
    start at na + i·n; its blocks ∂r_i/∂y_i and ∂r_i/∂y_{i+1} sit at columns i·n and
    (i+1)·n, so row − column ranges over [na − 2n + 1, na + n − 1]: kl = na + n − 1,
    ku = 2n − 1 − na.
    """

    def __init__(self, n: int, na: int, m: int):
        self.n, self.na, self.m = n, na, m
        self.kl, self.ku = na + n - 1, 2 * n - 1 - na
        d = self.kl + self.ku                       # ab[d + r − c, c] = A[r, c]
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        starts = (np.arange(m - 1) * n)[:, None, None]
        ra, rb = a[:na], a[: n - na]
        rows = 2 * self.kl + self.ku + 1
        self.shape = (rows, m * n)
        # (row, column) of every entry the blocks fill, in the order of
        # concatenate(left, right, dbc_a, dbc_b) raveled; as one index into the
        # Fortran-ordered storage (column·rows + row): the blocks never overlap
        places = ((d + na + a - b, starts + b), (d + na + a - b - n, starts + n + b),
                  (d + ra - b[:na], b[:na]), (d + na + rb - b[: n - na], (m - 1) * n + b[: n - na]))
        self._flat = np.concatenate([(np.broadcast_to(c, np.broadcast_shapes(np.shape(r), np.shape(c))) * rows
                                      + r).ravel() for r, c in places])

    def factor(self, left, right, dbc_a, dbc_b):
        """LU of the matrix with interval blocks ``left``, ``right`` (m−1, n, n) and the
        boundary rows ``dbc_a`` (na, n) on y_0, ``dbc_b`` (n − na, n) on y_{m−1};
        None where it is singular."""
        flat = np.zeros(self.shape[0] * self.shape[1])
        flat[self._flat] = np.concatenate([left.ravel(), right.ravel(), dbc_a.ravel(), dbc_b.ravel()])
        ab = flat.reshape(self.shape[::-1]).T                # Fortran order, as dgbtrf wants it
        lu, piv, info = dgbtrf(ab, self.kl, self.ku, overwrite_ab=True)
        return None if info != 0 else (lu, piv)

    def solve(self, lu, res_col, res_a, res_b):
        """J⁻¹ r for r ordered as the rows; returned as (n, m), one column per node."""
        rhs = np.concatenate([res_a, res_col.ravel(order="F"), res_b])
        x, info = dgbtrs(lu[0], self.kl, self.ku, rhs, lu[1])
        return x.reshape(self.m, self.n).T


def _blocks(fun_jac, x, h, y, y_mid, f, f_mid):
    """∂r_i/∂y_i and ∂r_i/∂y_{i+1}, shape (m−1, n, n) each, by the chain rule through
    y_mid: with J = ∂f/∂y at the nodes and J_mid at the midpoints,

        ∂r_i/∂y_i     = −I − h/6 J_i     − h/3 J_mid − h²/12 J_mid J_i
        ∂r_i/∂y_{i+1} =  I − h/6 J_{i+1} − h/3 J_mid + h²/12 J_mid J_{i+1}
    """
    n = y.shape[0]
    J = np.moveaxis(fun_jac(x, y), 2, 0)
    Jm = np.moveaxis(fun_jac(x[:-1] + 0.5 * h, y_mid), 2, 0)
    hh = h[:, None, None]
    eye = np.eye(n)
    common = hh / 3 * Jm
    left = -eye - hh / 6 * J[:-1] - common - hh ** 2 / 12 * (Jm @ J[:-1])
    right = eye - hh / 6 * J[1:] - common + hh ** 2 / 12 * (Jm @ J[1:])
    return left, right


# ---- Newton on one mesh ---------------------------------------------------------------------


def _newton(fun, fun_jac, bc, dbc, band: _Band, x, h, y, tol, bc_tol):
    """Damped Newton on the collocation equations of one mesh; returns (y, singular).

    A step is taken at α = 1, ½, ¼, … while the Newton correction of the new residual,
    under the Jacobian factored last, does not fall by the Armijo factor (1 − 2ασ): the
    test is affine invariant.  After a full step the same factorization is kept.  It
    stops after _MAX_NJEV factorizations, _MAX_ITER steps, or once every collocation
    residual is below 2/3·h·0.05·tol·(1 + |f_mid|) and every boundary residual below
    ``bc_tol``.
    """
    na = band.na
    tol_r = 2 / 3 * h * 5e-2 * tol
    res, y_mid, f, f_mid = _collocation(fun, x, h, y)
    bres = bc(y[:, 0], y[:, -1])
    njev, recompute, lu = 0, True, None
    step = cost = None
    for _ in range(_MAX_ITER):
        if recompute:
            left, right = _blocks(fun_jac, x, h, y, y_mid, f, f_mid)
            dya, dyb = dbc(y[:, 0], y[:, -1])
            njev += 1
            lu = band.factor(left, right, dya[:na], dyb[na:])
            if lu is None:
                return y, True
            step = band.solve(lu, res, bres[:na], bres[na:])
            cost = float(np.sum(step * step))
        alpha = 1.0
        for trial in range(_N_TRIAL + 1):
            y_new = y - alpha * step
            res, y_mid, f, f_mid = _collocation(fun, x, h, y_new)
            bres = bc(y_new[:, 0], y_new[:, -1])
            step_new = band.solve(lu, res, bres[:na], bres[na:])
            cost_new = float(np.sum(step_new * step_new))
            if cost_new < (1 - 2 * alpha * _SIGMA) * cost:
                break
            if trial < _N_TRIAL:
                alpha *= _TAU
        y = y_new
        if njev == _MAX_NJEV:
            break
        if np.all(np.abs(res) < tol_r * (1 + np.abs(f_mid))) and np.all(np.abs(bres) < bc_tol):
            break
        if alpha == 1.0:
            step, cost, recompute = step_new, cost_new, False
        else:
            recompute = True
    return y, False


# ---- residual estimate and mesh refinement --------------------------------------------------


class Spline:
    """The C¹ piecewise cubic of a collocation solution: on [x_i, x_{i+1}] the cubic with
    values y_i, y_{i+1} and slopes yp_i, yp_{i+1} (Hermite).  ``sol(t)`` has shape
    (n,) + shape(t), ``sol(t, 1)`` is its derivative; t outside [x_0, x_{m−1}] extends
    the end cubics.  (scipy's PPoly does the same; this one needs no scipy.interpolate,
    whose import pulls scipy.special and scipy.spatial into every run.)"""

    def __init__(self, x, y, yp):
        h = np.diff(x)
        slope = (y[:, 1:] - y[:, :-1]) / h
        t = (yp[:, :-1] + yp[:, 1:] - 2 * slope) / h
        # coefficients of (s − x_i)³, ², ¹, ⁰ on each interval: shape (4, n, m−1)
        self.x = np.asarray(x, float)
        self.c = np.stack([t / h, (slope - yp[:, :-1]) / h - t, yp[:, :-1], y[:, :-1]])

    def __call__(self, t, nu: int = 0):
        t = np.asarray(t, float)
        s = t.reshape(-1)
        i = np.clip(np.searchsorted(self.x, s, side="right") - 1, 0, self.x.size - 2)
        d = s - self.x[i]
        c3, c2, c1, c0 = (self.c[k][:, i] for k in range(4))
        if nu == 0:
            v = ((c3 * d + c2) * d + c1) * d + c0
        elif nu == 1:
            v = (3 * c3 * d + 2 * c2) * d + c1
        else:
            raise ValueError(f"nu must be 0 or 1, not {nu}")
        return v.reshape((v.shape[0],) + t.shape)


def _rms_residuals(fun, sol, x, h, r_mid, f_mid):
    """RMS over each interval of the relative residual (y′ − f)/(1 + |f|), by the
    5-point Lobatto rule; at the ends the residual is 0 and at the midpoint it is
    1.5·r_i/h, so two more points x_mid ± h/2·√(3/7) suffice."""
    x_mid = x[:-1] + 0.5 * h
    s = 0.5 * h * (3 / 7) ** 0.5
    x1, x2 = x_mid + s, x_mid - s
    terms = [(r_mid / (1 + np.abs(f_mid))) ** 2]
    for xs in (x1, x2):
        fs = fun(xs, sol(xs))
        terms.append(((sol(xs, 1) - fs) / (1 + np.abs(fs))) ** 2)
    r_mid2, r1, r2 = (np.sum(t, axis=0) for t in terms)
    return (0.5 * (32 / 45 * r_mid2 + 49 / 90 * (r1 + r2))) ** 0.5


def solve_separated(fun, bc, x, y, *, fun_jac, bc_jac, na: int, tol: float = 1e-3,
                    max_nodes: int = 1000, bc_tol: float | None = None) -> Result:
    """Solve y′ = fun(x, y), bc(y(a), y(b)) = 0 from the guess ``y`` on the mesh ``x``.

    Parameters
    ----------
    fun : callable ``fun(x, y)`` -> (n, m), vectorized over the m columns.
    fun_jac : callable ``fun_jac(x, y)`` -> (n, n, m), ∂fun/∂y.
    bc : callable ``bc(ya, yb)`` -> (n,); its first ``na`` entries depend on ya only, the
        others on yb only (separated conditions).
    bc_jac : callable ``bc_jac(ya, yb)`` -> (∂bc/∂ya, ∂bc/∂yb), each (n, n).
    x : (m,) strictly increasing; y : (n, m).
    tol : the RMS relative residual required on every interval; bc_tol (default tol)
        the boundary residual.  max_nodes : the mesh may not grow beyond it.
    """
    x = np.asarray(x, float)
    y = np.array(y, float)
    n = y.shape[0]
    if x.ndim != 1 or y.shape != (n, x.size) or x.size < 2:
        raise ValueError(f"`y` must have shape (n, {x.size}) for {x.size} nodes, not {y.shape}")
    h = np.diff(x)
    if np.any(h <= 0):
        raise ValueError("`x` must be strictly increasing")
    if not 0 <= na <= n:
        raise ValueError(f"`na` must be in [0, {n}], not {na}")
    ja, jb = (np.asarray(j, float) for j in bc_jac(y[:, 0], y[:, -1]))
    if np.any(jb[:na]) or np.any(ja[na:]):
        raise ValueError(f"the boundary conditions are not separated at row {na}")
    tol = max(tol, 100 * EPS)
    bc_tol = tol if bc_tol is None else bc_tol
    status, meshes = 0, 0
    while True:
        band = _Band(n, na, x.size)
        y, singular = _newton(fun, fun_jac, bc, bc_jac, band, x, h, y, tol, bc_tol)
        meshes += 1
        res, _, f, f_mid = _collocation(fun, x, h, y)
        max_bc = float(np.max(np.abs(bc(y[:, 0], y[:, -1]))))
        sol = Spline(x, y, f)
        rms = _rms_residuals(fun, sol, x, h, 1.5 * res / h, f_mid)
        if singular:
            status = 2
            break
        one = np.nonzero((rms > tol) & (rms < 100 * tol))[0]
        two = np.nonzero(rms >= 100 * tol)[0]
        if x.size + one.size + 2 * two.size > max_nodes:
            status = 1
            break
        if one.size or two.size:
            x = np.sort(np.concatenate([x, 0.5 * (x[one] + x[one + 1]),
                                        (2 * x[two] + x[two + 1]) / 3, (x[two] + 2 * x[two + 1]) / 3]))
            h = np.diff(x)
            y = sol(x)
        elif max_bc <= bc_tol:
            status = 0
            break
        elif meshes >= _MAX_MESHES:
            status = 3
            break
    return Result(x=x, y=y, yp=f, sol=sol, rms_residuals=rms, niter=meshes, status=status)
