"""Control sets that are polytopes: the bounds and the path constraints affine in the controls.

Where f is affine in u, H = L + pᵀf is affine in u (time-optimal: L = 1), and the control
that minimizes it over a polytope U(x) = {u : lo ≤ u ≤ hi, a_j(x)·u + b_j(x) ≤ 0} is a
vertex of U(x), or a whole face where the switching function is orthogonal to it (a
singular or non-unique control); Pontryagin et al. 1962, ch. III, for the linear case,
Bryson & Ho §3.10 for controls bounded by mixed constraints.  A box alone has its
vertices at the bounds, which is what a bang-bang reading takes; with a constraint that
couples the controls (a shared drive u1 + u2 ≤ 1, a diamond |u1| + |u2| ≤ 1) a vertex has
controls inside their boxes, fixed by the constraints that are active there.

This module lists the vertices of U(x) at a state, each with the constraints that fix it.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..lazy import sympy as sp

#: Most controls and most candidate active sets (combinations of m rows out of the box
#: rows and the constraints) a vertex enumeration takes; beyond either it is not done.
MAX_CONTROLS = 4
MAX_COMBINATIONS = 5000


@dataclass(frozen=True)
class Vertex:
    """One vertex u of U(x): per control its box bound (``at_bound[i]`` the bound's value)
    or None where the constraints in ``riding`` (indices into problem.path_constraints)
    fix it; ``riding`` has as many entries as there are None's, and their gradients in
    those controls are independent."""

    u: tuple
    at_bound: tuple
    riding: tuple


def affine_control_constraints(problem) -> tuple[int, ...] | None:
    """The indices of the path constraints that involve a control, where each is affine in
    the controls (its coefficients may depend on the state: a power limit u·v ≤ P) and
    there are at most ``MAX_CONTROLS`` controls; None where there is none or one is not."""
    u = list(problem.u_syms)
    if not u or len(u) > MAX_CONTROLS:
        return None
    out = []
    for j, c in enumerate(problem.path_constraints):
        if c.equality or not c.uses(u):
            continue
        try:
            poly = sp.Poly(c.g, *u)
        except Exception:                    # not a polynomial in the controls
            return None
        if poly.total_degree() > 1:
            return None
        out.append(j)
    return tuple(out) or None


def rows_at(g, x, m: int, which) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with g_j(x, u) = A[j]·u + b[j] for the constraints ``which`` (affine in u),
    from g (x, u) -> all path constraints' values at u = 0 and at the unit vectors."""
    x = [float(v) for v in x]
    g0 = np.atleast_1d(np.asarray(g(*x, *([0.0] * m)), float))[list(which)]
    A = np.empty((len(which), m))
    for i in range(m):
        e = [0.0] * m
        e[i] = 1.0
        A[:, i] = np.atleast_1d(np.asarray(g(*x, *e), float))[list(which)] - g0
    return A, g0


def vertices(lo, hi, A, b, which, tol: float = 1e-9) -> list[Vertex]:
    """The vertices of {u : lo ≤ u ≤ hi, A u + b ≤ 0}; ``which[j]`` names row j's
    constraint.  Each vertex is the solution of m active rows that meets every row (to
    ``tol`` relative to the box); a vertex reached by several active sets is listed once,
    with its bounds first and then the constraints of lowest index that fix the rest.
    Empty where the combinations exceed ``MAX_COMBINATIONS`` or a bound is infinite."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = lo.size
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return []
    scale = np.maximum(hi - lo, 1e-12)
    # every half-space as (row, rhs): row·u <= rhs
    rows = [(-np.eye(m)[i], -lo[i]) for i in range(m)] + [(np.eye(m)[i], hi[i]) for i in range(m)]
    rows += [(A[j], -b[j]) for j in range(len(b))]
    R = np.array([r for r, _ in rows])
    s = np.array([v for _, v in rows])
    n_comb = _n_choose(len(rows), m)
    if n_comb > MAX_COMBINATIONS:
        return []
    out: list[Vertex] = []
    seen: list[np.ndarray] = []
    for act in combinations(range(len(rows)), m):
        M = R[list(act)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        u = np.linalg.solve(M, s[list(act)])
        slack = s - R @ u
        row_scale = np.abs(R) @ scale + 1.0
        if np.any(slack < -tol * row_scale):
            continue
        if any(np.max(np.abs(u - v) / scale) < 1e-9 for v in seen):
            continue
        vx = _vertex(u, lo, hi, A, slack[2 * m:], which, tol * (np.abs(A) @ scale + 1.0), scale)
        if vx is not None:
            seen.append(u)
            out.append(vx)
    return out


def _vertex(u, lo, hi, A, cslack, which, ctol, scale) -> Vertex | None:
    """The vertex u described by its bounds and a full-rank set of its active constraints."""
    m = u.size
    at = tuple(float(lo[i]) if abs(u[i] - lo[i]) <= 1e-9 * scale[i]
               else float(hi[i]) if abs(u[i] - hi[i]) <= 1e-9 * scale[i] else None for i in range(m))
    inside = [i for i in range(m) if at[i] is None]
    if not inside:
        return Vertex(tuple(float(v) for v in u), at, ())
    active = [j for j in range(len(cslack)) if abs(cslack[j]) <= ctol[j]]
    chosen: list[int] = []
    for j in active:                                   # greedy: lowest index first, full rank
        trial = chosen + [j]
        if np.linalg.matrix_rank(A[np.ix_(trial, inside)], tol=1e-10) == len(trial):
            chosen = trial
        if len(chosen) == len(inside):
            break
    if len(chosen) != len(inside):
        return None
    return Vertex(tuple(float(v) for v in u), at, tuple(sorted(int(which[j]) for j in chosen)))


def _n_choose(n: int, k: int) -> int:
    from math import comb

    return comb(n, k)


def nearest(vs: list[Vertex], u, lo, hi) -> tuple[Vertex | None, float]:
    """The vertex nearest to ``u`` in the largest control difference relative to its
    range, and that distance (None, inf without vertices)."""
    if not vs:
        return None, float("inf")
    scale = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 1e-12)
    u = np.asarray(u, float)
    dist = [float(np.max(np.abs(u - np.asarray(v.u)) / scale)) for v in vs]
    k = int(np.argmin(dist))
    return vs[k], dist[k]
