"""What the loop starts from: the warm start at tf0 (eqs 13–16), v⁺ of eq. 32, and
the finiteness checks of the dynamics where the solve will evaluate them."""

from __future__ import annotations

import numpy as np

from ..cache import compiled_set
from ..errors import SolveError
from ..lazy import sympy as sp
from ..model.pmp import linearize, sign_arguments, sign_functions
from ..model.problem import Problem
from ..settings import DEFAULT, LoopTuning
from .warmstart import WarmStart, minimum_energy, three_step


def warm_start(problem: Problem, linear_model=None, tune: LoopTuning = DEFAULT.loop,
               closed_form: bool = True) -> tuple[WarmStart, tuple, list[str]]:
    """The minimum-energy warm start of the linear model (eqs 13–16) at tf0, plus the bound
    check: in closed form where it is accurate (toc_cli.loop.warmstart.minimum_energy),
    or (``closed_form`` False, the paper's strategy) by the three-step Riccati sweep.

    Returns (warm start, (A, B) of the linear model, warnings).
    """
    A, B = linear_model if linear_model is not None else linearize(problem)
    cfg = problem.solver
    xf = [v if v is not None else 0.0 for v in problem.final]
    fixed = [v is not None for v in problem.final]
    try:
        ws = (minimum_energy if closed_form else three_step)((A, B), cfg.R, (problem.initial, xf), cfg.tf0,
                                                              fixed=fixed, rtol=tune.warm_rtol)
    except RuntimeError as exc:
        raise SolveError(f"warm start failed: {exc}; try another solver.tf0") from None
    if not np.all(np.isfinite(ws.x)) or not np.all(np.isfinite(ws.p)):
        raise SolveError("warm start produced non-finite values; check linear_model and solver.tf0")
    notes = []
    lo = [b[0] for b in problem.bounds]
    hi = [b[1] for b in problem.bounds]
    for c, r in zip(problem.controls, ws.bound_ratio(lo, hi)):
        if r > tune.bound_warn_ratio:
            notes.append(f"warm start: control {c} reaches {r:.1f}x its bound at tf0 = {cfg.tf0:g}; "
                         f"raise solver.tf0")
    return ws, (A, B), notes


def dynamics_funcs(problem: Problem) -> list:
    """One compiled function f_i(x, u) per dynamics expression (for :func:`check_finite`)."""
    key, dyn, values = problem.derivation

    def build():
        args = [*problem.x_syms, *problem.u_syms]
        return {str(i): (args, e, "numpy", False, {}) for i, e in enumerate(dyn)}

    funcs = compiled_set(["dynamics", *key], build, bind=values)
    return [funcs[str(i)][1] for i in range(problem.n)]


def check_finite(problem: Problem, t, X, U, where: str, funcs=None) -> None:
    """Raise a SolveError naming the first dynamics expression that is not finite.

    ``X`` (n, k) and ``U`` (m, k) are states and controls at the times ``t``
    (k,); ``where`` says what they are ("at the initial state", ...);
    ``funcs`` from :func:`dynamics_funcs` (compiled here when not given).
    """
    t = np.atleast_1d(np.asarray(t, float))
    X = np.asarray(X, float).reshape(problem.n, -1)
    U = np.asarray(U, float).reshape(problem.m, -1)
    for i, (name, f) in enumerate(zip(problem.states, funcs or dynamics_funcs(problem))):
        with np.errstate(all="ignore"):
            try:
                v = np.broadcast_to(np.asarray(f(*X, *U), dtype=complex), t.shape)
            except (ZeroDivisionError, OverflowError, ValueError):
                v = np.full(t.shape, np.nan, dtype=complex)
        # a value with an imaginary part beyond round-off is not real
        bad = ~np.isfinite(v) | (np.abs(v.imag) > 1e-12 * np.maximum(1.0, np.abs(v.real)))
        if bad.any():
            k = int(np.argmax(bad))
            xs = ", ".join(f"{a} = {b:.6g}" for a, b in zip(problem.states, X[:, k]))
            us = ", ".join(f"{a} = {b:.6g}" for a, b in zip(problem.controls, U[:, k]))
            raise SolveError(f"dynamics.{name} = {sp.sstr(problem.dynamics[i])} is not a finite real number {where}, "
                             f"t = {t[k]:.6g} ({xs}; {us}): the dynamics are singular there; "
                             f"move the initial state or regularize the expression")


def check_initial(problem: Problem, funcs) -> None:
    """The dynamics are finite at x0 with every control at its bounds and midpoint."""
    lo, hi = _bounds(problem)
    x0 = np.asarray(problem.initial, float)
    check_finite(problem, np.zeros(3), np.tile(x0[:, None], 3), np.stack([lo, hi, (lo + hi) / 2], axis=1),
                 "at the initial state", funcs)


def check_warm(problem: Problem, ws: WarmStart, funcs) -> None:
    """The dynamics are finite along the warm start with its control saturated (eq. 19)."""
    lo, hi = _bounds(problem)
    check_finite(problem, ws.t, ws.x, np.clip(ws.u, lo[:, None], hi[:, None]),
                 f"on the warm start at tf0 = {problem.solver.tf0:g}", funcs)


def _bounds(problem: Problem):
    return (np.array([b[0] for b in problem.bounds]), np.array([b[1] for b in problem.bounds]))


def sign_vplus(problem: Problem, ws: WarmStart) -> dict:
    """v⁺ = max_t |v(t)| over the warm start for every sign(v) (eq. 32)."""
    out = {}
    for a, g in zip(sign_arguments(problem), sign_functions(problem)["vec"]):
        v = np.broadcast_to(np.asarray(g(*ws.x), float), ws.t.shape)
        vp = float(np.max(np.abs(v)))
        out[a] = vp if vp > 0 else 1.0
    return out


def controllable(A: np.ndarray, B: np.ndarray, rtol: float = DEFAULT.direct.kalman_rtol) -> tuple[bool, int]:
    """Controllability of the linear model: Kalman's rank test, rank [B, AB, …, Aⁿ⁻¹B] = n,
    then, where that matrix is too ill-conditioned to show its rank (its columns grow like
    ‖A‖ᵏ: a chain of 40 states), the Popov–Belevitch–Hautus test, rank [A − λI, B] = n at
    every eigenvalue λ of A, on the balanced A.

    Singular values below ``rtol`` × the largest count as zero.  Returns (controllable,
    rank): the Kalman rank, or n when the PBH test shows what Kalman's could not.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n = A.shape[0]
    blocks, M = [B], B
    for _ in range(n - 1):
        M = A @ M
        blocks.append(M)
    sv = np.linalg.svd(np.hstack(blocks), compute_uv=False)
    rank = int(np.sum(sv > rtol * (sv[0] if sv.size and sv[0] > 0 else 1.0))) if sv.size else 0
    if rank == n or not np.isfinite(A).all() or not np.isfinite(B).all() or not B.any():
        return rank == n, rank
    return (True, n) if _pbh(A, B, rtol) else (False, rank)


def _pbh(A: np.ndarray, B: np.ndarray, rtol: float) -> bool:
    """rank [A − λI, B] = n at every eigenvalue λ of A (on the balanced A, scaled by
    ‖[A, B]‖).

    A controllable pair has full rank at every λ, so testing extra points never makes it
    look uncontrollable.  The test points are every computed eigenvalue and the mean of
    each cluster of them: a repeated eigenvalue of a Jordan block (a chain of integrators)
    is computed only to about ε^(1/k), and its cluster's mean is close to it."""
    from scipy.linalg import matrix_balance

    n = A.shape[0]
    Ab, T = matrix_balance(A, permute=False)
    Bb = np.linalg.solve(T, B)
    scale = max(np.linalg.norm(Ab, 2), np.linalg.norm(Bb, 2), 1e-300)
    lam = list(np.linalg.eigvals(Ab))
    radius = 4 * np.finfo(float).eps ** (1.0 / n) * scale
    points, left = list(lam), list(lam)
    while left:
        c = left.pop(0)
        group = [c] + [z for z in left if abs(z - c) <= radius]
        left = [z for z in left if abs(z - c) > radius]
        if len(group) > 1:
            points.append(np.mean(group))
    Bc = Bb.astype(complex)
    return all(np.linalg.svd(np.hstack([Ab - c * np.eye(n), Bc]), compute_uv=False)[-1] > rtol * scale
               for c in points)


def direct_warm_start(problem: Problem, system, d, tune=DEFAULT.direct) -> WarmStart:
    """A warm start for the loop from the direct candidate ``d`` (toc_cli.candidates.direct).

    The direct trajectory is stretched to tf0 = (1 + ``warm_margin``)·tf_direct
    (the loop needs a fixed tf above the minimum), and its time-optimal costate
    estimate is scaled so that the unbounded control law (eq. 18) reaches
    ``warm_gain`` times the bounds: the saturated law (eq. 19) then reproduces
    the direct candidate's bang-bang control.
    """
    tf0 = (1 + tune.warm_margin) * d.tf
    s = d.t / d.tf
    R = np.asarray(problem.solver.R, float)
    y = np.vstack([d.x, d.p])
    N = y.shape[1]
    uinf = system._uinf(*system._args(y, np.zeros((problem.m, N)), R))[:, 0, :]
    span = np.array([max(abs(lo), abs(hi)) for lo, hi in problem.bounds])[:, None]
    top = float(np.max(np.abs(uinf) / span)) if np.isfinite(uinf).all() else 0.0
    c = tune.warm_gain / top if top > 0 else 1.0
    p = c * d.p
    u = c * uinf
    return WarmStart(t=s * tf0, x=d.x.copy(), p=p, u=u, tf=tf0, source="direct")
